//! One host's part of a convoy spread over several (`convoy supervise`): the units of the
//! rovers named for this host, on the board shared with the other hosts by whatever
//! [`BoardNet`] the caller gives (the Zenoh backend), ticking in real time from a start
//! instant every host agrees on.
use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::info;

use super::doorbell::Doorbells;
use super::unit::Unit;
use super::worker::{Connector, Worker};
use super::{schedule, DaemonError, RunReport, CONNECT_FOR};
use crate::board::{Board, PoseTap, SlotWriter};
use crate::config::{Config, RoverId};
use crate::link::Link;
use crate::record::{self, Recorder};
use crate::supervisor::{LeaderObserver, Supervisor};

/// What carries the board between hosts.
pub trait BoardNet {
    /// The tap that sends a local rover's poses to the other hosts.
    fn tap(&self, id: RoverId) -> Arc<dyn PoseTap>;
    /// Takes the writers of every slot this host does not drive; poses arriving for them
    /// are written there and their doorbells rung.
    fn feed(&self, remote: Vec<SlotWriter>, bells: Arc<Doorbells>);
    /// Which rovers' hosts are there, for `[zenoh] relink`; `None`: not known.
    fn liveness(&self) -> Option<Arc<dyn crate::supervisor::Liveness>> {
        None
    }
}

/// Runs the units of `local` (the Leader's observer if the Leader is among them) against
/// the external simulator at `[simulator] host`, in real time from `start`, until the
/// duration or `shutdown`. Records and the summary cover this host's followers only.
pub fn run_hosted(
    cfg: &Config,
    local: &[RoverId],
    start: Instant,
    net: &dyn BoardNet,
    shutdown: Arc<AtomicBool>,
) -> Result<RunReport, DaemonError> {
    let addr_of = |id: RoverId| SocketAddr::new(cfg.simulator.host, cfg.topology.get(id).port);
    let connect = |addr: SocketAddr| {
        Link::connect(
            addr,
            cfg.daemon.io_timeout,
            cfg.simulator.min_message_gap,
            CONNECT_FOR,
        )
    };
    let (_board, writers) = Board::new(cfg.topology.rovers.len());
    let bells = Arc::new(Doorbells::new(cfg.topology.rovers.len()));
    let out_dir = cfg.run.out.clone();
    let mut remote = Vec::new();
    let mut workers = Vec::new();
    let mut observer = None;
    // Each host polls the watched rovers itself: its filters read them without the network.
    let mut watching = super::watch::Watching::new(cfg);
    for writer in writers {
        let id = writer.id();
        if !local.contains(&id) {
            remote.push(writer);
            continue;
        }
        let writer = writer.with_tap(net.tap(id));
        let addr = addr_of(id);
        let link = connect(addr)?;
        if id == RoverId::LEADER {
            observer = Some((LeaderObserver::new(cfg, writer), link, addr));
            continue;
        }
        let name = &cfg.topology.get(id).name;
        let recorder = Recorder::create(&out_dir, name)?;
        let mut sup = Supervisor::new(cfg, id, writer, Some(recorder));
        sup.set_obstacles(crate::supervisor::known_obstacles(cfg));
        watching.attach(&mut sup);
        if cfg.zenoh.predict_to_now {
            sup.predict_to_now(cfg);
        }
        if let (true, Some(l)) = (cfg.zenoh.relink, net.liveness()) {
            sup.attach_relink(cfg, l);
        }
        workers.push(Worker::new(
            format!("supervisor-{name}"),
            vec![Box::new(sup) as Box<dyn Unit>],
            link,
            Connector::new(cfg, addr),
        ));
    }
    if let Some((mut observer, mut link, addr)) = observer {
        // The Leader drives from `ready` on: said just before the common start, so that
        // it does not leave while the other hosts' Supervisors have not begun.
        let half = Duration::from_secs_f64(cfg.control.period_s / cfg.simulator.time_scale / 2.0);
        if let Some(wait) = start
            .checked_sub(half)
            .and_then(|t| t.checked_duration_since(Instant::now()))
        {
            std::thread::sleep(wait);
        }
        observer.start(&mut link)?;
        workers.push(Worker::new(
            "leader-observer".into(),
            vec![Box::new(observer)],
            link,
            Connector::new(cfg, addr),
        ));
    }
    // A host with no Supervisor of its own (only the Leader's observer, pushed below, or
    // nothing) has no filter that needs them.
    if !workers.is_empty() {
        workers.extend(watching.workers(cfg, addr_of(RoverId::LEADER), connect)?);
    }
    net.feed(remote, Arc::clone(&bells));
    info!(
        rovers = ?local.iter().map(|&id| cfg.topology.get(id).name.as_str()).collect::<Vec<_>>(),
        time_scale = cfg.simulator.time_scale,
        "convoy supervising this host's rovers"
    );
    let (finished, sim_seconds) =
        schedule::run_real_time(cfg, workers, &shutdown, Some(start), bells, None)?;
    let mut rows = Vec::new();
    let mut flush_error = None;
    for (row, flushed) in finished {
        if let Err(e) = flushed {
            flush_error = Some(e);
        }
        rows.push(row);
    }
    rows.sort_by_key(|r| {
        cfg.topology
            .by_name(&r.rover)
            .map_or(usize::MAX, |s| s.id.0)
    });
    record::write_summary(&out_dir.join("summary.csv"), &rows)?;
    watching.write_tracks(&out_dir)?;
    if let Some(e) = flush_error {
        return Err(e.into());
    }
    Ok(RunReport {
        rows,
        out_dir,
        sim_seconds,
    })
}
