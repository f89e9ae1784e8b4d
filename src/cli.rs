//! The `convoy` command line: flags parsed into one struct, turned into a validated config, dispatched.
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use crate::analysis::{self, AnalysisError};
use crate::calibrate;
use crate::config::{self, Config, ConfigError, SimMode};
use crate::daemon;
use crate::plant::RoverParams;
use crate::record;
use crate::sim::{self, SimOptions};
use crate::tune;

#[derive(Debug, Parser)]
#[command(
    name = "convoy",
    version,
    about = "Drives convoys of rovers over the SimGen protocol"
)]
pub struct Cli {
    /// Log as JSON lines (one object per event) instead of human-readable text; the level
    /// still comes from RUST_LOG (default info).
    #[arg(long, global = true)]
    pub log_json: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// Overrides shared by `run` and `sim`.
#[derive(Debug, clap::Args)]
pub struct Overrides {
    /// Simulated seconds per wall-clock second.
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Seed of every random source.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Lockstep: the world advances only on `World,step(n)`, one control period at a
    /// time, so a run is a pure function of config and seed.
    #[arg(long)]
    pub lockstep: bool,
    /// A scripted Leader: a name under config/scenarios/ (straight, sharp-turns,
    /// brake-and-go, zigzag, slalom-slow) or a path to a scenario file.
    #[arg(long)]
    pub scenario: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the convoy daemon (with the embedded simulator unless the config says external).
    Run {
        /// Config file.
        #[arg(default_value = "config/convoy.toml")]
        config: PathBuf,
        /// Simulated seconds to run; 0 runs until SIGINT/SIGTERM.
        #[arg(long)]
        duration: Option<f64>,
        /// Output directory for records/ and summary.csv.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Serve /metrics and /status on this loopback address (overrides `[daemon] metrics_addr`).
        #[arg(long)]
        metrics_addr: Option<String>,
        /// Do not write replay.html, paths.svg and deviation.svg at the end.
        #[arg(long)]
        no_replay: bool,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Run only the headless simulator, until SIGINT/SIGTERM.
    Sim {
        #[arg(default_value = "config/convoy.toml")]
        config: PathBuf,
        /// Write every wheel command received to this CSV file.
        #[arg(long)]
        command_log: Option<PathBuf>,

        #[command(flatten)]
        overrides: Overrides,
    },
    /// Validate a config and print the resolved topology.
    Check { config: PathBuf },
    /// Run in-process episodes (no sockets) over a range of seeds, on all cores.
    Eval {
        config: PathBuf,
        /// Seeds, inclusive: `A..B` or one number.
        #[arg(long, default_value = "1..100", value_parser = parse_seeds)]
        seeds: (u64, u64),
        /// A scripted Leader (see `run --scenario`).
        #[arg(long)]
        scenario: Option<String>,
        /// Replace the topology with a chain of N followers.
        #[arg(long)]
        followers: Option<usize>,
        /// Perturb the plant per episode and add GPS noise (the robustness check).
        #[arg(long)]
        perturb: bool,
        /// Seconds per episode (default: the config's duration, or 60).
        #[arg(long)]
        duration: Option<f64>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Search the control law's gains on in-process episodes (random, grid or CMA-ES).
    Tune {
        config: PathBuf,
        /// Evaluations of the workload (each: every seed, random Leader and every scenario).
        #[arg(long, default_value_t = 200)]
        budget: usize,
        /// Seeds to tune on, inclusive.
        #[arg(long, default_value = "1..20", value_parser = parse_seeds)]
        seeds: (u64, u64),
        /// Seeds to report on afterwards, never tuned on.
        #[arg(long, default_value = "10001..10200", value_parser = parse_seeds)]
        holdout: (u64, u64),
        /// Scripted scenarios besides the random Leader, comma-separated ("none" for none).
        #[arg(
            long,
            default_value = "straight,sharp-turns,brake-and-go,zigzag,slalom-slow"
        )]
        scenarios: String,
        #[arg(long, value_enum, default_value = "cmaes")]
        method: MethodArg,
        /// Seed of the search itself.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Replace the topology with a chain of N followers.
        #[arg(long)]
        followers: Option<usize>,
        /// Also tune on a perturbed plant with noisy GPS (one episode per seed).
        #[arg(long)]
        perturb: bool,
        /// Write the best gains as a config snippet that `convoy run` accepts.
        #[arg(long)]
        out: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Write replay.html, paths.svg and deviation.svg into a run directory.
    Replay {
        /// A directory written by `convoy run --out DIR`.
        dir: PathBuf,
    },
    /// Statistics across runs, per position in the chain.
    Report {
        /// Run directories or summary.csv files.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Watch a running simulator from outside and judge the run.
    Referee {
        config: PathBuf,
        /// Verdict JSON file [default: <[run] out>/referee.json].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Polls per simulated second.
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
        /// Also write every sample (time, every rover's GPS) to this CSV file.
        #[arg(long)]
        samples: Option<PathBuf>,
    },
    /// Replay Unity records through the rover model and compare; measure the Leader.
    Calibrate(CalibrateArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Episodes per second and the real-time factor of a 60 s pair episode, on one core and on all.
    Episodes {
        /// Config (default: the built-in pair, once with the predictive law, once with the
        /// seed law).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seconds of wall time per measurement.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
    /// The chain run on the embedded simulator in real time, threaded and sequential side by
    /// side: per N, gap and mode the last follower's command interval, leader-pose age and
    /// tick latency, deadline misses, CPU time, peak RSS, and the sequential/threaded ratios.
    Chain {
        /// Chain lengths.
        #[arg(long, value_delimiter = ',', default_value = "2,4,8,16,32,64")]
        followers: Vec<usize>,
        /// Minimum gaps between two messages on one socket, ms (10 is real Unity's).
        #[arg(long, value_delimiter = ',', default_value = "0,10")]
        gap_ms: Vec<f64>,
        /// Which modes to run.
        #[arg(long, value_delimiter = ',', default_value = "threaded,sequential")]
        modes: Vec<String>,
        /// Wall seconds per run (time scale 1): 10 s is 100 commands, so the p99 is not
        /// simply the worst one.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Sequential runs are lengthened to six ticks, but to at most this many seconds.
        #[arg(long, default_value_t = 15.0)]
        max_sequential: f64,
        /// Control period, ms.
        #[arg(long, default_value_t = 100.0)]
        period_ms: f64,
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// GPS requests per second the simulator serves on loopback, closed loop, per client count.
    Sim {
        #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
        clients: Vec<usize>,
        /// Wall seconds per client count.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum MethodArg {
    Random,
    Grid,
    Cmaes,
}

/// `A..B` (inclusive) or `N`.
/// Longest wall time of one benchmark measurement, s (a day).
const MAX_BENCH_S: f64 = 86_400.0;
/// Most evaluations of one tuning run (each is every seed and scenario of the workload).
const MAX_BUDGET: usize = 1_000_000;
/// Most seeds in one range: an episode each.
const MAX_SEEDS: u64 = 10_000_000;

fn parse_seeds(s: &str) -> Result<(u64, u64), String> {
    let bad = || format!("{s:?}: expected a seed range A..B (inclusive) or one seed N");
    let (a, b) = match s.split_once("..") {
        Some((a, b)) => (a.trim(), b.trim()),
        None => (s.trim(), s.trim()),
    };
    let a: u64 = a.parse().map_err(|_| bad())?;
    let b: u64 = b.parse().map_err(|_| bad())?;
    if a > b {
        return Err(format!("{s:?}: the range is empty (A > B)"));
    }
    if b - a >= MAX_SEEDS {
        return Err(format!("{s:?}: at most {MAX_SEEDS} seeds in one range"));
    }
    Ok((a, b))
}

/// Prints `value` as one pretty JSON object, or else the text `table` makes of it.
fn print_out<T: serde::Serialize>(
    json: bool,
    value: &T,
    table: impl FnOnce() -> String,
) -> Result<(), Failure> {
    if json {
        let text = serde_json::to_string_pretty(value).map_err(|e| Failure::Runtime(e.into()))?;
        println!("{text}");
    } else {
        print!("{}", table());
    }
    Ok(())
}

/// Replaces the topology with a chain of `n` followers with the default names.
fn chain_of(cfg: &mut Config, n: usize) -> Result<(), Failure> {
    let t = config::parse(
        &format!("[simulator]\nbase_port = 0\n[convoy]\nfollowers = {n}\n"),
        "--followers",
    )?;
    cfg.topology = t.topology;
    Ok(())
}

/// `convoy calibrate [FILES or DIR...] [--json] [--fit]`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Record files or directories of them [default: ../shared/unity-records/master].
    pub paths: Vec<PathBuf>,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Fit the rover constants on the odd-numbered runs, report on the even ones.
    #[arg(long)]
    pub fit: bool,
    /// Fit the [leader] settings to the records' Leader statistics.
    #[arg(long)]
    pub fit_leader: bool,
    /// Take the Leader's [leader] settings from this config instead of the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Bad input (exit 2) versus a failure at run time (exit 1).
enum Failure {
    BadInput(anyhow::Error),
    Runtime(anyhow::Error),
}

impl From<AnalysisError> for Failure {
    fn from(e: AnalysisError) -> Self {
        if e.is_bad_input() {
            Failure::BadInput(e.into())
        } else {
            Failure::Runtime(e.into())
        }
    }
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure::BadInput(e.into())
    }
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    init_tracing(cli.log_json);
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::BadInput(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn init_tracing(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_thread_names(true);
    let _ = if json {
        fmt.json().try_init()
    } else {
        fmt.with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .try_init()
    };
}

/// One flag set by the first SIGINT/SIGTERM; a second signal exits at once with 130.
fn install_signals() -> Result<Arc<AtomicBool>, Failure> {
    let flag = Arc::new(AtomicBool::new(false));
    let count = AtomicUsize::new(0);
    let f = Arc::clone(&flag);
    ctrlc::set_handler(move || {
        if count.fetch_add(1, Ordering::SeqCst) >= 1 {
            std::process::exit(130);
        }
        f.store(true, Ordering::SeqCst);
    })
    .map_err(|e| Failure::Runtime(anyhow::anyhow!("cannot install the signal handler: {e}")))?;
    Ok(flag)
}

fn apply(cfg: &mut Config, o: &Overrides, config_path: &Path) -> Result<(), Failure> {
    if let Some(name) = &o.scenario {
        cfg.scenario = Some(config::load_scenario(name, Some(config_path))?);
    }
    if let Some(ts) = o.time_scale {
        config::time_scale("--time-scale", Some(ts)).map_err(|invalid| {
            Failure::BadInput(anyhow::anyhow!("--time-scale {ts}: {}", invalid.reason))
        })?;
        cfg.simulator.time_scale = ts;
    }
    if let Some(seed) = o.seed {
        cfg.run.seed = seed;
    }
    if o.lockstep {
        cfg.simulator.lockstep = true;
        let steps = cfg.control.period_s / crate::sim::PHYSICS_STEP_S;
        if (steps.round() - steps).abs() > 1e-9 {
            return Err(Failure::BadInput(anyhow::anyhow!(
                "--lockstep: control.period_ms = {} must be a multiple of the 20 ms physics step",
                cfg.control.period_s * 1000.0
            )));
        }
    }
    Ok(())
}

fn load(path: &Path) -> Result<Config, Failure> {
    Ok(config::load(path)?)
}

fn dispatch(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Calibrate(args) => calibrate(args),
        Command::Check { config } => {
            let cfg = load(&config)?;
            print!("{}", describe(&cfg));
            Ok(())
        }
        Command::Run {
            config,
            duration,
            out,
            metrics_addr,
            no_replay,
            overrides,
        } => {
            let mut cfg = load(&config)?;
            apply(&mut cfg, &overrides, &config)?;
            if let Some(d) = duration {
                if !(0.0..=config::MAX_DURATION_S).contains(&d) {
                    return Err(Failure::BadInput(anyhow::anyhow!(
                        "--duration {d}: must be from 0 to {} (s)",
                        config::MAX_DURATION_S
                    )));
                }
                cfg.run.duration_s = (d > 0.0).then_some(d);
            }
            if let Some(out) = out {
                cfg.run.out = out;
            }
            if let Some(a) = metrics_addr {
                cfg.daemon.metrics_addr = Some(
                    config::metrics_addr("--metrics-addr", &a)
                        .map_err(|e| Failure::BadInput(anyhow::anyhow!("{e}")))?,
                );
            }
            let shutdown = install_signals()?;
            let report = daemon::run(&cfg, shutdown)
                .context("the run failed")
                .map_err(Failure::Runtime)?;
            println!(
                "{:.1} s simulated; records in {}",
                report.sim_seconds,
                report.out_dir.join("records").display()
            );
            print!("{}", record::summary_table(&report.rows));
            print!("{}", record::timing_table(&report.rows));
            if let Some(health) = record::health_table(&report.rows) {
                print!("watchdog and connections:\n{health}");
            }
            if !no_replay {
                let written = analysis::command::write_views_after_run(&report.out_dir)
                    .context("cannot write the replay and plots")
                    .map_err(Failure::Runtime)?;
                for p in written {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Eval {
            config,
            seeds,
            scenario,
            followers,
            perturb,
            duration,
            json,
        } => {
            let mut cfg = load(&config)?;
            if let Some(name) = &scenario {
                cfg.scenario = Some(config::load_scenario(name, Some(&config))?);
            }
            if let Some(n) = followers {
                chain_of(&mut cfg, n)?;
            }
            if let Some(d) = duration {
                if !(d > 0.0 && d <= config::MAX_DURATION_S) {
                    return Err(Failure::BadInput(anyhow::anyhow!(
                        "--duration {d}: must be greater than 0 and at most {} (s)",
                        config::MAX_DURATION_S
                    )));
                }
                cfg.run.duration_s = Some(d);
            }
            let plant = |seed: u64| {
                if perturb {
                    tune::perturb::plant(seed)
                } else {
                    tune::Plant::default()
                }
            };
            let results = tune::eval::evaluate(&cfg, seeds, &plant);
            let e = tune::eval::summarize(&cfg, seeds, &results, perturb);
            print_out(json, &e, || tune::eval::table(&e))?;
            Ok(())
        }
        Command::Tune {
            config,
            budget,
            seeds,
            holdout,
            scenarios,
            method,
            seed,
            followers,
            perturb,
            out,
            quiet,
        } => {
            let mut cfg = load(&config)?;
            if let Some(n) = followers {
                chain_of(&mut cfg, n)?;
            }
            if cfg.run.duration_s.is_none() {
                cfg.run.duration_s = Some(60.0);
            }
            let mut drives = vec![None];
            for name in scenarios
                .split(',')
                .map(str::trim)
                .filter(|n| !n.is_empty() && *n != "none")
            {
                drives.push(Some(config::load_scenario(name, Some(&config))?));
            }
            let method = match method {
                MethodArg::Random => tune::search::Method::Random,
                MethodArg::Grid => tune::search::Method::Grid,
                MethodArg::Cmaes => tune::search::Method::Cmaes,
            };
            let workload = tune::search::Workload {
                seeds,
                drives: drives.clone(),
                perturb,
            };
            if !(1..=MAX_BUDGET).contains(&budget) {
                return Err(Failure::BadInput(anyhow::anyhow!(
                    "--budget {budget}: must be from 1 to {MAX_BUDGET}"
                )));
            }
            let r = tune::search::tune(&cfg, method, budget, seed, &workload, !quiet);
            let held = tune::search::Workload {
                seeds: holdout,
                drives,
                perturb,
            };
            let before =
                tune::search::score(&tune::search::episodes(&cfg, &cfg.control.law, &held));
            let after = tune::search::score(&tune::search::episodes(&cfg, &r.law, &held));
            let line = |name: &str, s: &tune::search::Score| {
                format!(
                    "{name:<24} objective {:.4}  in band {:.2} % (worst group {:.2} %)  too close {:.3} %  min distance {:.2}  worst RMS ratio {:.3}",
                    s.objective,
                    100.0 * s.in_band,
                    100.0 * s.worst_group_in_band,
                    100.0 * s.too_close,
                    s.min_distance,
                    s.worst_rms_ratio
                )
            };
            let report = format!(
                "{} evaluations ({:?}), tuned on seeds {}..{} with {} drive(s)\n{}\n{}\nheld-out seeds {}..{}:\n{}\n{}\n",
                r.trials,
                r.method,
                seeds.0,
                seeds.1,
                workload.drives.len(),
                line("start (tuning seeds)", &r.start),
                line("best (tuning seeds)", &r.best.score),
                holdout.0,
                holdout.1,
                line("start (held-out seeds)", &before),
                line("best (held-out seeds)", &after),
            );
            print!("{report}");
            let text = tune::search::snippet(
                &r.law,
                &format!("convoy tune {} --method {:?} --budget {budget} --seeds {}..{} --seed {seed}\n{report}", config.display(), r.method, seeds.0, seeds.1),
            );
            match out {
                Some(path) => std::fs::write(&path, &text)
                    .with_context(|| format!("cannot write {}", path.display()))
                    .map_err(Failure::Runtime)?,
                None => print!("{text}"),
            }
            Ok(())
        }
        Command::Bench { what } => match what {
            BenchCommand::Sim {
                clients,
                seconds,
                json,
            } => {
                if let Some(c) = clients.iter().find(|c| !(1..=1024).contains(*c)) {
                    return Err(bad(format!("--clients {c}: must be from 1 to 1024")));
                }
                if !(seconds > 0.0 && seconds <= MAX_BENCH_S) {
                    return Err(bad(format!(
                        "--seconds {seconds}: must be greater than 0 and at most {MAX_BENCH_S}"
                    )));
                }
                let rows = crate::bench::sim::run(&clients, seconds)
                    .context("the simulator benchmark failed")
                    .map_err(Failure::Runtime)?;
                if json {
                    let text = serde_json::to_string_pretty(&rows)
                        .map_err(|e| Failure::Runtime(e.into()))?;
                    emit(&format!("{text}\n"));
                } else {
                    emit(&crate::bench::sim::table(&rows));
                }
                Ok(())
            }
            BenchCommand::Chain {
                followers,
                gap_ms,
                modes,
                duration,
                max_sequential,
                period_ms,
                json,
            } => bench_chain(
                followers,
                gap_ms,
                &modes,
                duration,
                max_sequential,
                period_ms,
                json,
            ),
            BenchCommand::Episodes {
                config,
                seconds,
                json,
            } => {
                // Without a config: the built-in pair with the shipped law, then the seed law.
                let cfgs = match config {
                    Some(p) => vec![load(&p)?],
                    None => {
                        use crate::control::{LawConfig, PredictiveGains, SeedGains};
                        vec![
                            config::pair(LawConfig::Predictive(PredictiveGains::default())),
                            config::pair(LawConfig::Seed(SeedGains::default())),
                        ]
                    }
                };
                if !(seconds > 0.0 && seconds <= MAX_BENCH_S) {
                    return Err(Failure::BadInput(anyhow::anyhow!(
                        "--seconds {seconds}: must be greater than 0 and at most {MAX_BENCH_S}"
                    )));
                }
                let wall = std::time::Duration::from_secs_f64(seconds);
                let rows: Vec<_> = cfgs
                    .iter()
                    .flat_map(|c| tune::bench::bench_episodes(c, wall))
                    .collect();
                print_out(json, &rows, || tune::bench::table(&rows))?;
                Ok(())
            }
        },
        Command::Replay { dir } => Ok(analysis::command::replay(&dir)?),
        Command::Report { inputs, json } => Ok(analysis::command::report(&inputs, json)?),
        Command::Referee {
            config,
            out,
            rate,
            samples,
        } => {
            let shutdown = install_signals()?;
            Ok(analysis::command::referee(
                &config, out, rate, samples, &shutdown,
            )?)
        }
        Command::Sim {
            config,
            command_log,
            overrides,
        } => {
            let mut cfg = load(&config)?;
            apply(&mut cfg, &overrides, &config)?;
            let shutdown = install_signals()?;
            let handle = sim::server::start(
                &cfg,
                &SimOptions {
                    time_scale: None,
                    command_log,
                    lockstep: None,
                },
            )
            .context("cannot start the simulator")
            .map_err(Failure::Runtime)?;
            for r in &cfg.topology.rovers {
                println!("listening {} {}", r.name, handle.addr(r.id));
            }
            use std::io::Write;
            let _ = std::io::stdout().flush();
            handle.run_until(&shutdown);
            Ok(())
        }
    }
}

fn bad(message: String) -> Failure {
    Failure::BadInput(anyhow::anyhow!(message))
}

fn bench_chain(
    followers: Vec<usize>,
    gaps_ms: Vec<f64>,
    modes: &[String],
    duration_s: f64,
    max_sequential_s: f64,
    period_ms: f64,
    json: bool,
) -> Result<(), Failure> {
    use crate::bench::chain;
    use crate::config::Threading;
    if let Some(n) = followers.iter().find(|n| !(1..=1024).contains(*n)) {
        return Err(bad(format!("--followers {n}: must be from 1 to 1024")));
    }
    if let Some(g) = gaps_ms.iter().find(|g| !(**g >= 0.0 && g.is_finite())) {
        return Err(bad(format!(
            "--gap-ms {g}: must be a finite number, 0 or more"
        )));
    }
    for (flag, v, max) in [
        ("--duration", duration_s, MAX_BENCH_S),
        ("--max-sequential", max_sequential_s, MAX_BENCH_S),
        ("--period-ms", period_ms, 10_000.0),
    ] {
        if !(v > 0.0 && v <= max) {
            return Err(bad(format!(
                "{flag} {v}: must be greater than 0 and at most {max}"
            )));
        }
    }
    let modes = modes
        .iter()
        .map(|m| match m.as_str() {
            "threaded" => Ok(Threading::Threaded),
            "sequential" => Ok(Threading::Sequential),
            other => Err(bad(format!(
                "--modes {other:?}: must be \"threaded\" or \"sequential\""
            ))),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let exe = std::env::current_exe()
        .context("cannot find the convoy binary to run")
        .map_err(Failure::Runtime)?;
    let opts = chain::ChainOptions {
        exe,
        followers,
        gaps_ms,
        modes,
        duration_s,
        max_sequential_s,
        period_ms,
        scratch: std::env::temp_dir().join(format!("convoy-bench-chain-{}", std::process::id())),
    };
    if !json {
        emit(&chain::case_header());
    }
    let report = chain::run(&opts, |c| {
        if !json {
            emit(&chain::case_line(c));
        }
    })
    .context("the chain benchmark failed")
    .map_err(Failure::Runtime)?;
    if json {
        let text = serde_json::to_string_pretty(&report).map_err(|e| Failure::Runtime(e.into()))?;
        emit(&format!("{text}\n"));
    } else {
        emit(&chain::tail(&report));
    }
    Ok(())
}

fn calibrate(args: CalibrateArgs) -> Result<(), Failure> {
    let leader = match &args.config {
        Some(p) => load(p)?.leader,
        None => config::LeaderConfig::default(),
    };
    let paths = if args.paths.is_empty() {
        vec![PathBuf::from(calibrate::DEFAULT_RECORDS)]
    } else {
        args.paths
    };
    let (prepared, skipped) = calibrate::load_all(&paths)
        .context("cannot read the records")
        .map_err(Failure::BadInput)?;
    if prepared.is_empty() {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "no usable record under {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    if args.fit_leader {
        let (records, period) = calibrate::report::record_leader_stats(&prepared);
        let Some(records) = records else {
            return Err(Failure::BadInput(anyhow::anyhow!(
                "no record with delta_time <= 0.1 to measure the Leader on"
            )));
        };
        let out = calibrate::leader_fit::run(&records, &leader, period);
        print_out(args.json, &out, || out.text())?;
        return Ok(());
    }
    if args.fit {
        let (train, test) = calibrate::fit::split(&prepared);
        if train.is_empty() || test.is_empty() {
            return Err(Failure::BadInput(anyhow::anyhow!(
                "--fit trains on odd-numbered records (a name ending in -N.csv) and checks on \
                 the others, all with delta_time <= 0.1: {} to train on, {} to check on",
                train.len(),
                test.len()
            )));
        }
        let out = calibrate::fit::run(&prepared, &RoverParams::FIRST_GUESS);
        print_out(args.json, &out, || out.text())?;
        return Ok(());
    }
    let report = calibrate::Report::build(&prepared, skipped, &RoverParams::UNITY, &leader);
    print_out(args.json, &report, || report.text())?;
    Ok(())
}

/// Writes to stdout and flushes; a closed stdout (`| head`) is not worth a panic.
fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}

/// The resolved topology, as `check` prints it.
pub fn describe(cfg: &Config) -> String {
    let mut s = format!(
        "simulator: {} at {} (time scale {}, min gap {} ms)\n",
        match cfg.simulator.mode {
            SimMode::Embedded => "embedded",
            SimMode::External => "external",
        },
        cfg.simulator.host,
        cfg.simulator.time_scale,
        cfg.simulator.min_message_gap.as_millis()
    );
    s.push_str(&format!(
        "band: {} .. {} (optimal {}); control period {} ms; threading {:?}\n",
        cfg.band.too_close,
        cfg.band.too_far,
        cfg.band.optimal(),
        cfg.control.period_s * 1000.0,
        cfg.daemon.threading
    ));
    s.push_str(&format!(
        "law: {}{}\n",
        cfg.control.law.name(),
        match &cfg.control.law {
            crate::control::LawConfig::Predictive(g) => format!(
                " (time gap {} s around {} u/s, at most {} units)",
                g.headway_s, g.headway_v_ref, g.headway_max
            ),
            crate::control::LawConfig::Seed(_) => " (the original controller)".to_string(),
        }
    ));
    s.push_str(&format!(
        "watchdog: stop a follower when its leader's pose is older than {} ms; replies wait at most {} ms; reconnect after {}..{} ms\n",
        cfg.daemon.stale_after_s * 1000.0,
        cfg.daemon.io_timeout.as_millis(),
        cfg.daemon.reconnect_min.as_millis(),
        cfg.daemon.reconnect_max.as_millis()
    ));
    s.push_str(&format!(
        "run: {}; seed {}; out {}\n",
        match cfg.run.duration_s {
            Some(d) => format!("{d} s"),
            None => "until a signal".to_string(),
        },
        cfg.run.seed,
        cfg.run.out.display()
    ));
    s.push_str("topology:\n");
    for r in &cfg.topology.rovers {
        let indent = "  ".repeat(cfg.topology.depth(r.id) + 1);
        let follows = r
            .follows
            .map(|p| format!(" follows {}", cfg.topology.get(p).name))
            .unwrap_or_else(|| " (leader)".into());
        s.push_str(&format!(
            "{indent}{}{follows}  port {}  start ({:.2}, {:.2}) heading {:.1}\n",
            r.name, r.port, r.start.x, r.start.z, r.start.heading_deg
        ));
    }
    s
}
