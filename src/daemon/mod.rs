//! The daemon: builds the topology's units and worker threads, runs them until the duration
//! or a signal, then stops every rover.
//!
//! - [`unit`](mod@unit): what a worker drives (the Leader's observer, a Supervisor), one lifecycle.
//! - `worker`: one thread's units, socket and reconnects.
//! - `schedule`: real time (in step, or sequential as the original) and lockstep.
//! - [`doorbell`]: a rover's "my pose of this tick is on the board".
//! - `hosted`: one host's share of a convoy spread over several ([`run_hosted`]).
//! - [`roster`]: join and leave while a served convoy runs.
//! - `watch`: the rovers it polls but does not drive (`[watch]`), kept clear of by every filter.
pub mod doorbell;
mod hosted;
pub mod roster;
mod schedule;
pub mod unit;
mod watch;
mod worker;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use tracing::{info, warn};

use crate::board::Board;
use crate::config::{Config, RoverId, SimMode, Threading};
use crate::link::{Link, LinkError};
use crate::metrics::Registry;
use crate::record::{self, RecordError, Recorder, SummaryRow};
use crate::sim::{self, SimOptions};
use crate::supervisor::maneuver::Orders;
use crate::supervisor::{EstopFlag, LeaderObserver, Retune, Supervisor};
pub use hosted::{run_hosted, BoardNet};
use roster::Roster;
use unit::Unit;
use watch::Watching;
use worker::{Connector, Worker};

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error(transparent)]
    Sim(#[from] sim::server::SimError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("cannot start thread {name}: {cause}")]
    Thread { name: String, cause: std::io::Error },
    #[error("thread {0} panicked")]
    Panicked(String),
    #[error("lockstep: the simulator's reply to {0} carries no time")]
    BadTime(&'static str),
    #[error(
        "lockstep: the simulator's time did not advance on `World,step` ({from} s, then {to} s)"
    )]
    TimeStood { from: f64, to: f64 },
    #[error(transparent)]
    Metrics(#[from] crate::metrics::http::MetricsError),
}

/// What a finished run leaves behind.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub rows: Vec<SummaryRow>,
    pub out_dir: PathBuf,
    /// Simulated seconds the run lasted.
    pub sim_seconds: f64,
}

/// How long to keep trying to reach an external simulator at start-up.
const CONNECT_FOR: Duration = Duration::from_secs(5);

/// In step, a Supervisor waits for its leader's pose of this tick at most this share of a
/// period past the tick instant, then acts on the latest pose it has. With 256 followers and
/// a 10 ms message gap, 512 threads on 2 cores do not all publish within 20 % (the p99
/// leader-pose age was 125 ms, a tick old, against 21 ms for 2 followers); 30 % keeps it
/// within 1.23x of 2 followers' with the command interval p99 under 107 ms
/// (docs/performance.md, "256 followers, 10 ms gap").
pub const IN_STEP_WAIT_SHARE: f64 = 0.3;

/// Runs the convoy until `cfg.run.duration_s` of simulated time has passed or `shutdown` is set.
pub fn run(cfg: &Config, shutdown: Arc<AtomicBool>) -> Result<RunReport, DaemonError> {
    run_observed(cfg, shutdown, |_| {})
}

/// As [`run`], handing `on_start` the run's per-follower metrics once every follower has
/// them (the CLI's live status line reads them while the run goes on).
pub fn run_observed(
    cfg: &Config,
    shutdown: Arc<AtomicBool>,
    on_start: impl FnOnce(&Arc<Registry>),
) -> Result<RunReport, DaemonError> {
    run_latched(cfg, shutdown, None, on_start)
}

/// What `convoy serve` holds of a running convoy besides its stop flag.
#[derive(Debug, Clone, Default)]
pub struct Controls {
    /// While set, every Supervisor sends STOP; its law starts from a reset on release.
    pub estop: EstopFlag,
    /// Gains and band of a reloaded config, taken by every Supervisor at its next tick.
    pub retune: Arc<Retune>,
    /// The run's pose board, once it exists: what the live view (`/live`) reads the
    /// rovers' poses from, lock-free, without a word to the Supervisors.
    pub board: Arc<OnceLock<Arc<Board>>>,
    /// Join and leave: set once the run drives (real time, threaded runs only).
    pub roster: Arc<OnceLock<Arc<Roster>>>,
}

/// As [`run_observed`], with the Supervisors under `controls` (a convoy held by
/// `convoy serve`).
pub fn run_latched(
    cfg: &Config,
    shutdown: Arc<AtomicBool>,
    controls: Option<Controls>,
    on_start: impl FnOnce(&Arc<Registry>),
) -> Result<RunReport, DaemonError> {
    let embedded = match cfg.simulator.mode {
        SimMode::Embedded => Some(sim::server::start(cfg, &SimOptions::default())?),
        SimMode::External => None,
    };
    let addr_of = |id: RoverId| -> SocketAddr {
        match &embedded {
            Some(h) => h.addr(id),
            None => SocketAddr::new(cfg.simulator.host, cfg.topology.get(id).port),
        }
    };
    let connect = |addr: SocketAddr| {
        Link::connect(
            addr,
            cfg.daemon.io_timeout,
            cfg.simulator.min_message_gap,
            CONNECT_FOR,
        )
    };

    let (board, writers) = Board::new(cfg.topology.rovers.len());
    if let Some(c) = &controls {
        let _ = c.board.set(Arc::clone(&board));
    }
    let mut writers = writers.into_iter();
    let Some(leader_writer) = writers.next() else {
        unreachable!("a validated topology has a Leader");
    };
    let out_dir = cfg.run.out.clone();
    // Beside the records, what they drove among (the replay draws it); the CSVs are unchanged.
    record::scene::SceneFile::write_for(cfg, &out_dir)?;
    let mut supervisors = Vec::new();
    let followers = cfg.topology.followers().count();
    let follower_writers: Vec<_> = writers.by_ref().take(followers).collect();
    // Standby rovers come last in the topology: the slots left are theirs.
    let standby_writers: Vec<_> = writers.collect();
    let orders: Vec<Arc<Orders>> = cfg.topology.rovers.iter().map(|_| Arc::default()).collect();
    for (spec, writer) in cfg.topology.followers().zip(follower_writers) {
        // `[records]`: rotated, or none at all (the summary is written either way).
        let recorder = Recorder::for_config(&out_dir, &spec.name, &cfg.records)?;
        supervisors.push((spec.id, Supervisor::new(cfg, spec.id, writer, recorder)));
    }
    let registry = Arc::new(Registry::new(cfg));
    let rocks = crate::supervisor::known_obstacles(cfg);
    for ((_, s), m) in supervisors.iter_mut().zip(&registry.followers) {
        s.set_obstacles(rocks.clone());
        s.attach_metrics(Arc::clone(m));
        if let Some(c) = &controls {
            s.attach_estop(Arc::clone(&c.estop));
            s.attach_retune(Arc::clone(&c.retune));
            s.attach_orders(Arc::clone(&orders[s.id().0]));
        }
    }
    // Rovers in the simulator that nobody here drives: every filter keeps clear of them.
    let mut watching = Watching::new(cfg);
    for (_, s) in supervisors.iter_mut() {
        watching.attach(s);
    }
    // Lives until the run returns; dropping it stops the endpoint.
    let _metrics = start_metrics(cfg, &registry)?;
    on_start(&registry);

    let mut observer = LeaderObserver::new(cfg, leader_writer);
    let leader_addr = addr_of(RoverId::LEADER);
    let mut leader_link = connect(leader_addr)?;
    observer.start(&mut leader_link)?;

    let mut workers: Vec<Worker> = Vec::new();
    match cfg.daemon.threading {
        Threading::Threaded => {
            workers.push(Worker::new(
                "leader-observer".into(),
                vec![Box::new(observer)],
                leader_link,
                Connector::new(cfg, leader_addr),
            ));
            for (id, sup) in supervisors {
                let addr = addr_of(id);
                workers.push(Worker::new(
                    format!("supervisor-{}", sup.name()),
                    vec![Box::new(sup)],
                    connect(addr)?,
                    Connector::new(cfg, addr),
                ));
            }
            workers.extend(watching.workers(cfg, leader_addr, connect)?);
        }
        Threading::Sequential => {
            let mut units: Vec<Box<dyn Unit>> = vec![Box::new(observer)];
            units.extend(
                supervisors
                    .into_iter()
                    .map(|(_, s)| Box::new(s) as Box<dyn Unit>),
            );
            // Last in the pass: a watched rover that does not answer costs a timeout,
            // which must not shorten the Supervisors' turns; they see its pose a tick later.
            units.extend(watching.units());
            workers.push(Worker::new(
                "sequential".into(),
                units,
                leader_link,
                Connector::new(cfg, leader_addr),
            ));
        }
    }
    if !cfg.simulator.host.is_loopback() {
        warn!(host = %cfg.simulator.host, "the simulator is reached over the network, not loopback: nothing on this link is authenticated");
    }
    info!(
        followers = cfg.topology.rovers.len() - 1,
        threading = ?cfg.daemon.threading,
        lockstep = cfg.simulator.lockstep,
        time_scale = cfg.simulator.time_scale,
        "convoy running"
    );

    // Rovers join a served convoy on threads of their own, so only a threaded real-time
    // run takes them.
    let (joiners_tx, joiners) = crossbeam_channel::unbounded();
    if let Some(c) = controls
        .as_ref()
        .filter(|_| cfg.daemon.threading == Threading::Threaded && !cfg.simulator.lockstep)
    {
        let addrs = cfg.topology.rovers.iter().map(|r| addr_of(r.id)).collect();
        let roster = Roster::new(
            cfg,
            addrs,
            standby_writers,
            orders,
            (Arc::clone(&c.estop), Arc::clone(&c.retune)),
            Arc::clone(&registry),
            joiners_tx,
        )
        .with_watched(watching.watched().cloned());
        let _ = c.roster.set(Arc::new(roster));
    }
    let outcome = if cfg.simulator.lockstep {
        schedule::run_lockstep(cfg, workers, &shutdown, connect(leader_addr)?)
    } else {
        let bells = Arc::new(doorbell::Doorbells::new(cfg.topology.rovers.len()));
        schedule::run_real_time(cfg, workers, &shutdown, None, bells, Some(&joiners))
            .map(|(f, t)| (f, t, None))
    };
    if let Some(h) = embedded {
        h.stop();
    }
    // A lockstep run that lost its simulator still writes what it recorded, then fails.
    let (finished, sim_seconds, failure) = outcome?;

    let mut rows = Vec::new();
    let mut flush_error = None;
    for (row, flushed) in finished {
        if let Err(e) = flushed {
            flush_error = Some(e);
        }
        rows.push(row);
    }
    let order = |r: &SummaryRow| {
        cfg.topology
            .by_name(&r.rover)
            .map_or(usize::MAX, |s| s.id.0)
    };
    rows.sort_by_key(order);
    record::write_summary(&out_dir.join("summary.csv"), &rows)?;
    watching.write_tracks(&out_dir)?;
    if let Some(e) = failure {
        return Err(e);
    }
    if let Some(e) = flush_error {
        return Err(e.into());
    }
    Ok(RunReport {
        rows,
        out_dir,
        sim_seconds,
    })
}

/// Starts the metrics endpoint if `[daemon] metrics_addr` asks for one, and says where on
/// stdout (`metrics http://ADDR/metrics`): with port 0 that is the only way to know.
fn start_metrics(
    cfg: &Config,
    registry: &Arc<Registry>,
) -> Result<Option<crate::metrics::http::MetricsServer>, DaemonError> {
    let Some(addr) = cfg.daemon.metrics_addr else {
        return Ok(None);
    };
    let server = crate::metrics::http::MetricsServer::start(addr, Arc::clone(registry))?;
    println!("metrics http://{}/metrics", server.addr());
    use std::io::Write;
    let _ = std::io::stdout().flush();
    Ok(Some(server))
}
