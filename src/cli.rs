//! The `convoy` command line: flags parsed into one struct, turned into a validated config, dispatched.
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use crate::calibrate;
use crate::config::{self, Config, ConfigError, SimMode};
use crate::daemon;
use crate::record;
use crate::sim::rover::RoverParams;
use crate::sim::{self, SimOptions};

#[derive(Debug, Parser)]
#[command(
    name = "convoy",
    version,
    about = "Drives convoys of rovers over the SimGen protocol"
)]
pub struct Cli {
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
    /// Replay Unity records through the rover model and compare; measure the Leader.
    Calibrate(CalibrateArgs),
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
    init_tracing();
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

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_thread_names(true)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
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

fn apply(cfg: &mut Config, o: &Overrides) -> Result<(), Failure> {
    if let Some(ts) = o.time_scale {
        if !(ts > 0.0 && ts.is_finite()) {
            return Err(Failure::BadInput(anyhow::anyhow!(
                "--time-scale {ts}: must be a finite number greater than 0"
            )));
        }
        cfg.simulator.time_scale = ts;
    }
    if let Some(seed) = o.seed {
        cfg.run.seed = seed;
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
            overrides,
        } => {
            let mut cfg = load(&config)?;
            apply(&mut cfg, &overrides)?;
            if let Some(d) = duration {
                if !(d >= 0.0 && d.is_finite()) {
                    return Err(Failure::BadInput(anyhow::anyhow!(
                        "--duration {d}: must be a finite number, 0 or more"
                    )));
                }
                cfg.run.duration_s = (d > 0.0).then_some(d);
            }
            if let Some(out) = out {
                cfg.run.out = out;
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
            Ok(())
        }
        Command::Sim {
            config,
            command_log,
            overrides,
        } => {
            let mut cfg = load(&config)?;
            apply(&mut cfg, &overrides)?;
            let shutdown = install_signals()?;
            let handle = sim::server::start(
                &cfg,
                &SimOptions {
                    time_scale: None,
                    command_log,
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
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&out).map_err(|e| Failure::Runtime(e.into()))?
            );
        } else {
            print!("{}", out.text());
        }
        return Ok(());
    }
    if args.fit {
        let out = calibrate::fit::run(&prepared, &RoverParams::FIRST_GUESS);
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&out).map_err(|e| Failure::Runtime(e.into()))?
            );
        } else {
            print!("{}", out.text());
        }
        return Ok(());
    }
    let report = calibrate::Report::build(&prepared, skipped, &RoverParams::UNITY, &leader);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| Failure::Runtime(e.into()))?
        );
    } else {
        print!("{}", report.text());
    }
    Ok(())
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
