//! The `convoy` command line, in ripgrep's shape: flags parsed into clap's structs
//! ([`args`]), turned into validated jobs (each command's `Job::new`, with the shared checks
//! in [`validate`]), then one small function per command runs the job.
//!
//! - [`args`]: the raw flags.
//! - [`validate`]: checks and defaults shared by several commands.
//! - [`daemon`]: `run`, `sim`, `check`; [`status`] is the live line of a run on a terminal.
//! - [`serve`]: `serve`, the service; [`ctl`]: its client.
//! - [`supervise`]: `supervise`, one host's share of a convoy over Zenoh.
//! - [`episodes`]: `eval`, `tune`, `bench episodes`.
//! - [`bench`]: `bench chain`, `bench sim`, `bench zenoh`.
//! - [`analysis`]: `replay`, `report`, `referee`, `calibrate`.
//! - [`docs`]: `completions`, `man`.
pub mod analysis;
pub mod args;
pub mod bench;
pub mod ctl;
pub mod daemon;
pub mod docs;
pub mod drive;
pub mod episodes;
pub mod serve;
pub mod status;
pub mod supervise;
pub mod validate;
pub mod watch;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use clap::Parser;

pub use args::Cli;
use args::{BenchCommand, Command};

use crate::analysis::AnalysisError;
use crate::config::ConfigError;

/// Bad input (exit 2) versus a failure at run time (exit 1).
#[derive(Debug)]
pub enum Failure {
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

/// Bad input with this message (exit 2).
pub fn bad(message: impl Into<String>) -> Failure {
    Failure::BadInput(anyhow::anyhow!(message.into()))
}

/// A failure at run time with this context over its cause (exit 1).
pub fn runtime<E>(context: impl Into<String>) -> impl FnOnce(E) -> Failure
where
    E: std::error::Error + Send + Sync + 'static,
{
    let context = context.into();
    move |e| Failure::Runtime(anyhow::Error::new(e).context(context))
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
    match dispatch(cli.command) {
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

/// Validates the command's flags into a job and runs it.
fn dispatch(command: Command) -> Result<(), Failure> {
    match command {
        Command::Run(a) => daemon::RunJob::new(a)?.run(),
        Command::Sim(a) => daemon::SimJob::new(a)?.run(),
        Command::Serve(a) => serve::ServeJob::new(a)?.run(),
        Command::Ctl(a) => ctl::run(a),
        Command::Supervise(a) => supervise::SuperviseJob::new(a)?.run(),
        Command::Check { config } => daemon::check(config),
        Command::Eval(a) => episodes::EvalJob::new(a)?.run(),
        Command::Tune(a) => episodes::TuneJob::new(a)?.run(),
        Command::Replay { dir } => Ok(crate::analysis::command::replay(&dir)?),
        Command::Report { inputs, json } => Ok(crate::analysis::command::report(&inputs, json)?),
        Command::Referee(a) => analysis::referee(a),
        Command::Calibrate(a) => analysis::CalibrateJob::new(a)?.run(),
        Command::Bench { what } => match what {
            BenchCommand::Episodes {
                config,
                seconds,
                json,
            } => episodes::BenchEpisodesJob::new(config, seconds, json)?.run(),
            BenchCommand::Chain(a) => bench::ChainJob::new(a)?.run(),
            BenchCommand::Fleet {
                convoys,
                followers,
                gap_ms,
                period_ms,
                duration,
                json,
            } => bench::fleet(convoys, followers, gap_ms, period_ms, duration, json),
            BenchCommand::Sim {
                clients,
                seconds,
                json,
            } => bench::sim(clients, seconds, json),
            BenchCommand::Zenoh(a) => bench::zenoh(a),
            BenchCommand::ZenohEcho { listen } => bench::zenoh_echo(listen),
        },
        Command::Completions { shell } => docs::completions(shell),
        Command::Man => docs::man(),
        Command::Drive { rover, config } => drive::DriveJob::new(rover, config)?.run(),
    }
}

fn init_tracing(json: bool) {
    let mut filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Zenoh prints its whole config at debug when a session opens, the password of
    // `[zenoh.auth]` with it: that line is never let through, whatever RUST_LOG says.
    if let Ok(quiet) = "zenoh::api::session=info".parse() {
        filter = filter.add_directive(quiet);
    }
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // A log line that cannot be written (stderr a terminal that hung up, a closed pipe)
        // is lost, and nothing else: tracing-subscriber would report it with `eprintln!`,
        // which panics on the same broken stderr, and a panic in `convoy drive` left its
        // rover at the last powers it was given.
        .log_internal_errors(false)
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
    .map_err(runtime("cannot install the signal handler"))?;
    Ok(flag)
}

/// Prints `value` as one pretty JSON object, or else the text `table` makes of it.
fn print_out<T: serde::Serialize>(
    json: bool,
    value: &T,
    table: impl FnOnce() -> String,
) -> Result<(), Failure> {
    if json {
        let text = serde_json::to_string_pretty(value).map_err(runtime("cannot encode JSON"))?;
        emit(&format!("{text}\n"));
    } else {
        emit(&table());
    }
    Ok(())
}

/// Writes to stdout and flushes; a closed stdout (`| head`) is not worth a panic.
fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}
