//! The `convoy` command line: flags parsed into one struct, turned into a validated config, dispatched.
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use crate::config::{self, Config, ConfigError, SimMode};
use crate::daemon;
use crate::record;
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
            apply(&mut cfg, &overrides, &config)?;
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
            if let Some(health) = record::health_table(&report.rows) {
                print!("watchdog and connections:\n{health}");
            }
            Ok(())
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
