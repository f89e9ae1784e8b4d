//! The raw flags: clap's structs as the user typed them, before any check (that is `cli::validate`).
//!
//! Numbers that a user may type negative (`--duration -5`) take `allow_negative_numbers`,
//! so that our own check answers, not clap's advice to write `-- -5`; whole numbers go
//! through [`unsigned`] for the same reason.
use std::path::PathBuf;

use clap::{Parser, Subcommand};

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

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the convoy daemon (with the embedded simulator unless the config says external).
    Run(RunArgs),
    /// Run only the headless simulator, until SIGINT/SIGTERM.
    Sim(SimArgs),
    /// Run as a service holding any number of convoys, controlled through `convoy ctl`,
    /// until SIGINT/SIGTERM; SIGHUP reloads CONFIG.
    Serve(ServeArgs),
    /// Talk to a running `convoy serve`: exits 2 on a refused request, 1 when the daemon
    /// cannot be reached.
    Ctl(CtlArgs),
    /// Run the Supervisors of the named rovers on this host (the Leader's observer if
    /// "Leader" is named), against an external simulator; the other rovers' poses come
    /// over Zenoh (`[zenoh]`) from the hosts that run them.
    Supervise(SuperviseArgs),
    /// Validate a config and print the law and the resolved topology.
    Check {
        /// Config file [default: config/convoy.toml].
        config: Option<PathBuf>,
    },
    /// Run in-process episodes (no sockets) over a range of seeds, on all cores.
    Eval(EvalArgs),
    /// Search the control law's gains on in-process episodes (random, grid or CMA-ES).
    Tune(TuneArgs),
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
    Referee(RefereeArgs),
    /// Replay Unity records through the rover model and compare; measure the Leader.
    Calibrate(CalibrateArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Print a shell completion script (for example `convoy completions bash > /etc/bash_completion.d/convoy`).
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the manual page in roff (`convoy man | man -l -`).
    Man,
    /// Drive one rover of a running simulator from the terminal: arrow keys (or WASD)
    /// speed up, slow down and turn, space stops, q quits.
    Drive {
        /// The rover to drive, as the config names it.
        rover: String,
        /// The config the simulator was started with [default: config/convoy.toml].
        config: Option<PathBuf>,
    },
}

/// Overrides shared by `run` and `sim`.
#[derive(Debug, clap::Args)]
pub struct Overrides {
    /// Simulated seconds per wall-clock second.
    #[arg(long, allow_negative_numbers = true)]
    pub time_scale: Option<f64>,
    /// Seed of every random source.
    #[arg(long, allow_negative_numbers = true, value_parser = unsigned::<u64>)]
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

/// `convoy run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Config file [default: config/convoy.toml].
    pub config: Option<PathBuf>,
    /// Simulated seconds to run; 0 runs until SIGINT/SIGTERM.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Replace the topology with a chain of N followers.
    #[arg(long, allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub followers: Option<usize>,
    /// Output directory for records/ and summary.csv.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Serve /metrics and /status on this loopback address (overrides `[daemon] metrics_addr`).
    #[arg(long)]
    pub metrics_addr: Option<String>,
    /// Do not write replay.html, paths.svg and deviation.svg at the end.
    #[arg(long)]
    pub no_replay: bool,
    /// Print the summary as one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// No live status line on a terminal.
    #[arg(long)]
    pub quiet: bool,
    /// How Supervisors are scheduled (overrides `[daemon] threading`): a thread and socket
    /// each, or all on one in turn as the original convoy did.
    #[arg(long, value_enum)]
    pub threading: Option<ThreadingArg>,
    #[command(flatten)]
    pub overrides: Overrides,
}

/// `--threading`: the values of `[daemon] threading`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ThreadingArg {
    Threaded,
    Sequential,
}

/// `convoy sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Config file [default: config/convoy.toml].
    pub config: Option<PathBuf>,
    /// Write every wheel command received to this CSV file.
    #[arg(long)]
    pub command_log: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: Overrides,
}

/// `convoy serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// A convoy to start at once (named after the file); its `[daemon] deadman_ms` arms the
    /// dead man's switch, and SIGHUP reloads it.
    pub config: Option<PathBuf>,
    /// The control socket [default: $XDG_RUNTIME_DIR/convoy/control.sock].
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Also listen on this loopback TCP address (port 0 picks one), every request with the
    /// bearer token of --token-file.
    #[arg(long)]
    pub tcp: Option<String>,
    /// Where the TCP listener's token is written, mode 0600 [default: next to the socket].
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Each convoy's records go to OUT/NAME.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Serve `/metrics` and `/status` of every convoy here, loopback only (port 0 picks
    /// one) [default: the config's `[daemon] metrics_addr`, else none].
    #[arg(long)]
    pub metrics_addr: Option<String>,
}

/// `convoy ctl`.
#[derive(Debug, clap::Args)]
pub struct CtlArgs {
    /// The daemon's control socket [default: $XDG_RUNTIME_DIR/convoy/control.sock].
    #[arg(long, global = true)]
    pub socket: Option<PathBuf>,
    /// Talk over the daemon's loopback TCP address instead, with the token of --token-file.
    #[arg(long, global = true)]
    pub tcp: Option<String>,
    /// The bearer token's file for --tcp [default: $XDG_RUNTIME_DIR/convoy/token].
    #[arg(long, global = true)]
    pub token_file: Option<PathBuf>,
    #[command(subcommand)]
    pub what: CtlCommand,
}

#[derive(Debug, Subcommand)]
pub enum CtlCommand {
    /// Every convoy the daemon holds.
    List {
        #[arg(long)]
        json: bool,
    },
    /// Start the convoy of a config file.
    Start {
        config: PathBuf,
        /// Its name [default: the file's stem].
        #[arg(long)]
        name: Option<String>,
    },
    /// Stop a convoy: every rover stopped, its records and summary written.
    Stop { name: String },
    /// A convoy's state and every follower's live figures.
    Status {
        name: String,
        #[arg(long)]
        json: bool,
        /// Refresh each second (q or Ctrl-C leaves); not at a terminal, one line a second.
        #[arg(long, conflicts_with = "json")]
        watch: bool,
    },
    /// New gains of the running law or a new band, taken at the next tick: `band.too_far=16`,
    /// `control.predictive.k_e=0.6` (or short: `too_far=16`, `k_e=0.6`), validated as the
    /// config file is.
    Set {
        name: String,
        #[arg(value_name = "KEY=VALUE", required = true, num_args = 1..)]
        pairs: Vec<String>,
    },
    /// Stop every rover of a convoy (or of all), latched until `release`.
    Estop { name: Option<String> },
    /// Release a convoy's e-stop (or all); the law starts again from a reset.
    Release { name: Option<String> },
    /// A standby rover (`[[rover]] standby = true`) joins the convoy at the back, closing
    /// the gap no faster than it can stop, or behind R (the rover that followed R makes room).
    Join {
        name: String,
        rover: String,
        #[arg(long, value_name = "R")]
        after: Option<String>,
    },
    /// A rover leaves: it pulls out to the right and stops; the one behind re-links to its leader.
    Leave { name: String, rover: String },
}

/// `convoy supervise`.
#[derive(Debug, clap::Args)]
pub struct SuperviseArgs {
    /// Config file: the whole convoy's, the same on every host.
    pub config: PathBuf,
    /// A rover this host runs (repeatable, or several after one --rover).
    #[arg(long = "rover", value_name = "NAME", required = true, num_args = 1..)]
    pub rovers: Vec<String>,
    /// Simulated seconds to run; 0 runs until SIGINT/SIGTERM.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Output directory for this host's records/ and summary.csv.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: Overrides,
}

/// `convoy eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    pub config: PathBuf,
    /// Seeds, inclusive: `A..B` or one number.
    #[arg(long, default_value = "1..100", allow_hyphen_values = true, value_parser = parse_seeds)]
    pub seeds: (u64, u64),
    /// A scripted Leader (see `run --scenario`).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Replace the topology with a chain of N followers.
    #[arg(long, allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub followers: Option<usize>,
    /// Run in the `perturbed` world: every follower on a plant of its own, noisy GPS and
    /// compasses, a jittered Leader GPS (`[simulator] world = "perturbed"`; the robustness
    /// check).
    #[arg(long)]
    pub perturb: bool,
    /// Draw each episode's Leader drive within +-F of the config's `[leader]` (0 <= F < 1).
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub leader_spread: Option<f64>,
    /// Seconds per episode (default: the config's duration, or 60).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Join/leave episodes instead (`tune::maneuvers`): the config's first standby rover
    /// joins at the back at 3 s, its second behind the Leader's first follower at 6 s, and
    /// the rover that made room leaves at 110 s, in 150 s episodes.
    #[arg(long, conflicts_with_all = ["scenario", "followers", "leader_spread", "duration"])]
    pub join_leave: bool,
}

/// `convoy tune`.
#[derive(Debug, Clone, clap::Args)]
pub struct TuneArgs {
    pub config: PathBuf,
    /// Evaluations of the workload (each: every seed, random Leader and every scenario).
    #[arg(long, default_value_t = 200, allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub budget: usize,
    /// Seeds to tune on, inclusive.
    #[arg(long, default_value = "1..20", allow_hyphen_values = true, value_parser = parse_seeds)]
    pub seeds: (u64, u64),
    /// Seeds to report on afterwards, never tuned on.
    #[arg(long, default_value = "10001..10200", allow_hyphen_values = true, value_parser = parse_seeds)]
    pub holdout: (u64, u64),
    /// Scripted scenarios besides the random Leader, comma-separated ("none" for none).
    #[arg(
        long,
        default_value = "straight,sharp-turns,brake-and-go,zigzag,slalom-slow"
    )]
    pub scenarios: String,
    #[arg(long, value_enum, default_value = "cmaes")]
    pub method: MethodArg,
    /// Seed of the search itself.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true, value_parser = unsigned::<u64>)]
    pub seed: u64,
    /// Replace the topology with a chain of N followers.
    #[arg(long, allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub followers: Option<usize>,
    /// Also tune on a pair in the `perturbed` world (one episode per seed).
    #[arg(long)]
    pub perturb: bool,
    /// Write the best gains as a config snippet that `convoy run` accepts.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    Random,
    Grid,
    Cmaes,
}

/// `convoy referee`.
#[derive(Debug, clap::Args)]
pub struct RefereeArgs {
    pub config: PathBuf,
    /// Verdict JSON file [default: <[run] out>/referee.json].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Polls per simulated second.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub rate: f64,
    /// Also write every sample (time, every rover's GPS) to this CSV file.
    #[arg(long)]
    pub samples: Option<PathBuf>,
}

/// `convoy calibrate [FILES or DIR...] [--set NAME] [--rover NAME] [--json] [--fit [--from NAME]]`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Record files or directories of them, one set replayed with --rover [default: the
    /// scenes' sets, pair = ../shared/unity-records/master with rover unity and convoy =
    /// ../shared/unity-records/convoy with rover unity-convoy].
    pub paths: Vec<PathBuf>,
    /// Only these scenes' sets (pair, convoy; repeatable) [default: both]; not with PATHS.
    #[arg(long = "set", value_name = "NAME")]
    pub sets: Vec<String>,
    /// The rover model PATHS are replayed with: unity or unity-convoy [default: unity].
    #[arg(long)]
    pub rover: Option<String>,
    /// Where --fit starts: first-guess, unity or unity-convoy [default: first-guess].
    #[arg(long)]
    pub from: Option<String>,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Fit the rover constants on the odd-numbered runs of every set pooled, report on the
    /// even ones and the delta_time 0.25 ones, set by set.
    #[arg(long)]
    pub fit: bool,
    /// Fit the [leader] settings to the records' Leader statistics.
    #[arg(long)]
    pub fit_leader: bool,
    /// Take the Leader's [leader] settings from this config instead of the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Replay every set as if each row's command reached the rover this many seconds after
    /// the row's sample [default: each scene's own, 0 for PATHS].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub command_delay: Option<f64>,
    /// ... plus this fraction (0 to 1) of the tick that follows the row.
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub command_delay_ticks: Option<f64>,
    /// Start each prediction's yaw rate from the model run over the second before it
    /// (on: `on`, off: `off`) [default: each scene's own].
    #[arg(long, value_name = "on|off")]
    pub warm_yaw: Option<OnOff>,
}

/// A switch given on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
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
        #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
    /// The chain run on the embedded simulator in real time, threaded and sequential side by
    /// side: per N, gap and mode the last follower's command interval, leader-pose age and
    /// tick latency, deadline misses, CPU time, peak RSS, and the sequential/threaded ratios.
    Chain(ChainArgs),
    /// Many convoys in one service (as `convoy serve` holds them), each on its own embedded
    /// simulator in real time, beside one convoy alone measured just before in the same run:
    /// deadline misses, each convoy's last follower's p99 leader-pose age, and their ratio.
    Fleet {
        #[arg(long, default_value_t = 16, value_parser = unsigned::<usize>)]
        convoys: usize,
        /// Followers per convoy.
        #[arg(long, default_value_t = 16, value_parser = unsigned::<usize>)]
        followers: usize,
        /// Minimum gap between two messages on one socket, ms (10 is real Unity's).
        #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
        gap_ms: f64,
        /// Control period, ms.
        #[arg(long, default_value_t = 100.0, allow_negative_numbers = true)]
        period_ms: f64,
        /// Wall seconds each phase drives.
        #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
        duration: f64,
        #[arg(long)]
        json: bool,
    },
    /// GPS requests per second the simulator serves on loopback, closed loop, per client count.
    Sim {
        #[arg(long, value_delimiter = ',', default_value = "1,8,64", allow_negative_numbers = true, value_parser = unsigned::<usize>)]
        clients: Vec<usize>,
        /// Wall seconds per client count.
        #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
    /// A pose's round trip and throughput between two hosts over Zenoh (two network
    /// namespaces when root with `ip`, else two processes on loopback), beside the
    /// in-process board's; round trips with the convoy's QoS and with each of its choices
    /// undone, the bytes on the wire per pose, and the CPU per pose.
    Zenoh(ZenohArgs),
    /// The far host of `convoy bench zenoh` (started by it): sends every ping back.
    #[command(hide = true)]
    ZenohEcho {
        #[arg(long)]
        listen: std::net::SocketAddr,
    },
}

/// `convoy bench zenoh`.
#[derive(Debug, clap::Args)]
pub struct ZenohArgs {
    /// Round trips per QoS setting.
    #[arg(long, default_value_t = 2000, allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub pings: usize,
    /// Pause between two pings, ms (a convoy sends a pose per period, not back to back).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub interval_ms: f64,
    /// Wall seconds per throughput measurement.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

/// `convoy bench chain`.
#[derive(Debug, clap::Args)]
pub struct ChainArgs {
    /// Chain lengths.
    #[arg(long, value_delimiter = ',', default_value = "2,4,8,16,32,64", allow_negative_numbers = true, value_parser = unsigned::<usize>)]
    pub followers: Vec<usize>,
    /// Minimum gaps between two messages on one socket, ms (10 is real Unity's).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,10",
        allow_negative_numbers = true
    )]
    pub gap_ms: Vec<f64>,
    /// Which modes to run.
    #[arg(long, value_delimiter = ',', default_value = "threaded,sequential")]
    pub modes: Vec<String>,
    /// Wall seconds per run (time scale 1): 10 s is 100 commands, so the p99 is not
    /// simply the worst one.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Sequential runs are lengthened to six ticks, but to at most this many seconds.
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true)]
    pub max_sequential: f64,
    /// Control period, ms.
    #[arg(long, default_value_t = 100.0, allow_negative_numbers = true)]
    pub period_ms: f64,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

/// Most seeds in one range: an episode each.
const MAX_SEEDS: u64 = 10_000_000;

/// A whole number 0 or more, with our message for a negative one (clap's own parser would
/// say "invalid digit").
pub fn unsigned<T: std::str::FromStr>(s: &str) -> Result<T, String> {
    if s.trim_start().starts_with('-') {
        return Err(format!("must be >= 0, got {s}"));
    }
    s.trim()
        .parse()
        .map_err(|_| format!("expected a whole number, got {s:?}"))
}

/// `A..B` (inclusive) or `N`.
pub fn parse_seeds(s: &str) -> Result<(u64, u64), String> {
    let bad = || format!("{s:?}: expected a seed range A..B (inclusive) or one seed N");
    let (a, b) = match s.split_once("..") {
        Some((a, b)) => (a.trim(), b.trim()),
        None => (s.trim(), s.trim()),
    };
    if a.starts_with('-') || b.starts_with('-') {
        return Err(format!("{s:?}: seeds must be >= 0"));
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn clap_definitions_are_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn seeds_ranges_and_single_seeds() {
        assert_eq!(parse_seeds("3..7"), Ok((3, 7)));
        assert_eq!(parse_seeds("5"), Ok((5, 5)));
        assert!(parse_seeds("7..3").unwrap_err().contains("empty"));
        assert!(parse_seeds("-1..3").unwrap_err().contains(">= 0"));
        assert!(parse_seeds("x")
            .unwrap_err()
            .contains("expected a seed range"));
    }

    #[test]
    fn negative_whole_numbers_get_our_message() {
        assert_eq!(unsigned::<usize>("-5").unwrap_err(), "must be >= 0, got -5");
        assert_eq!(unsigned::<usize>("12"), Ok(12));
        assert!(unsigned::<u64>("1.5").unwrap_err().contains("whole number"));
    }
}
