//! The daemon: builds the topology's threads, runs them until the duration or a signal, then stops every rover.
pub mod link;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{error, info, warn};

use crate::board::Board;
use crate::config::{Config, RoverId, SimMode, Threading};
use crate::record::{self, RecordError, Recorder, SummaryRow};
use crate::sim::{self, SimOptions};
use crate::supervisor::{LeaderObserver, RunClock, Supervisor, TickError};
use link::{Link, LinkError};

#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("embedded simulator: {0}")]
    Sim(#[from] sim::server::SimError),
    #[error("{0}")]
    Link(#[from] LinkError),
    #[error("{0}")]
    Record(#[from] RecordError),
    #[error("cannot start thread {name}: {source}")]
    Thread {
        name: String,
        source: std::io::Error,
    },
    #[error("thread {0} panicked")]
    Panicked(String),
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

/// Runs the convoy until `cfg.run.duration_s` of simulated time has passed or `shutdown` is set.
pub fn run(cfg: &Config, shutdown: Arc<AtomicBool>) -> Result<RunReport, DaemonError> {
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

    let (_board, writers) = Board::new(cfg.topology.rovers.len());
    let mut writers = writers.into_iter();
    let Some(leader_writer) = writers.next() else {
        unreachable!("a validated topology has a Leader");
    };
    let out_dir = cfg.run.out.clone();
    let mut supervisors = Vec::new();
    for (spec, writer) in cfg.topology.followers().zip(writers) {
        let recorder = Recorder::create(&out_dir, &spec.name)?;
        supervisors.push(Supervisor::new(cfg, spec.id, writer, recorder));
    }

    let mut observer = LeaderObserver::new(cfg, leader_writer);
    let mut leader_link = connect(addr_of(RoverId(0)))?;
    let clock = RunClock {
        start: Instant::now(),
        time_scale: cfg.simulator.time_scale,
        period_s: cfg.control.period_s,
    };
    observer.start(&mut leader_link)?;
    if let Err(e) = observer.tick(&mut leader_link, &clock) {
        warn!(error = %e, "first Leader GPS failed");
    }
    let clock = RunClock {
        start: Instant::now(),
        ..clock
    };
    info!(
        followers = supervisors.len(),
        threading = ?cfg.daemon.threading,
        time_scale = clock.time_scale,
        "convoy running"
    );

    let stop = Arc::new(AtomicBool::new(false));
    let mut threads: Vec<(String, JoinHandle<Vec<Supervisor>>)> = Vec::new();
    let spawn = |name: String, body: Box<dyn FnOnce() -> Vec<Supervisor> + Send>| {
        std::thread::Builder::new()
            .name(name.clone())
            .spawn(body)
            .map(|h| (name.clone(), h))
            .map_err(|source| DaemonError::Thread { name, source })
    };
    match cfg.daemon.threading {
        Threading::Threaded => {
            let s = Arc::clone(&stop);
            let addr = leader_link.addr();
            threads.push(spawn(
                "leader-observer".into(),
                Box::new(move || {
                    let mut link = Some(leader_link);
                    tick_loop(&clock, &s, |_| {
                        with_link(&mut link, addr, &mut |l| observer.tick(l, &clock));
                    });
                    Vec::new()
                }),
            )?);
            for mut sup in supervisors {
                let addr = addr_of(
                    cfg.topology
                        .by_name(sup.name())
                        .map_or(RoverId(0), |r| r.id),
                );
                let mut link = Some(connect(addr)?);
                let s = Arc::clone(&stop);
                threads.push(spawn(
                    format!("supervisor-{}", sup.name()),
                    Box::new(move || {
                        tick_loop(&clock, &s, |_| {
                            with_link(&mut link, addr, &mut |l| sup.tick(l, &clock));
                        });
                        if let Some(l) = link.as_mut() {
                            if let Err(e) = sup.stop(l) {
                                error!(rover = sup.name(), error = %e, "could not stop the rover");
                            }
                        }
                        vec![sup]
                    }),
                )?);
            }
        }
        Threading::Sequential => {
            let s = Arc::clone(&stop);
            let addr = leader_link.addr();
            threads.push(spawn(
                "sequential".into(),
                Box::new(move || {
                    let mut link = Some(leader_link);
                    tick_loop(&clock, &s, |_| {
                        with_link(&mut link, addr, &mut |l| observer.tick(l, &clock));
                        for sup in supervisors.iter_mut() {
                            with_link(&mut link, addr, &mut |l| sup.tick(l, &clock));
                        }
                    });
                    for sup in supervisors.iter_mut() {
                        if let Some(l) = link.as_mut() {
                            if let Err(e) = sup.stop(l) {
                                error!(rover = sup.name(), error = %e, "could not stop the rover");
                            }
                        }
                    }
                    supervisors
                }),
            )?);
        }
    }

    // Wait for the duration or a signal.
    loop {
        if shutdown.load(Ordering::SeqCst) {
            info!("signal received: stopping every rover");
            break;
        }
        if let Some(d) = cfg.run.duration_s {
            if clock.sim_time(Instant::now()) >= d {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    stop.store(true, Ordering::SeqCst);
    let sim_seconds = clock.sim_time(Instant::now());

    let mut finished: Vec<Supervisor> = Vec::new();
    let mut panicked = None;
    for (name, h) in threads {
        match h.join() {
            Ok(sups) => finished.extend(sups),
            Err(_) => panicked = Some(name),
        }
    }
    if let Some(h) = embedded {
        h.stop();
    }
    if let Some(name) = panicked {
        return Err(DaemonError::Panicked(name));
    }
    let mut rows = Vec::new();
    let mut flush_error = None;
    for sup in finished {
        let (row, flushed) = sup.finish();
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
    if let Some(e) = flush_error {
        return Err(e.into());
    }
    Ok(RunReport {
        rows,
        out_dir,
        sim_seconds,
    })
}

/// Runs `body` on the link, reconnecting first if an earlier failure dropped it.
fn with_link(
    link: &mut Option<Link>,
    addr: SocketAddr,
    body: &mut dyn FnMut(&mut Link) -> Result<(), TickError>,
) {
    if link.is_none() {
        match Link::connect(
            addr,
            Duration::from_millis(100),
            Duration::ZERO,
            Duration::ZERO,
        ) {
            Ok(l) => {
                info!(%addr, "reconnected");
                *link = Some(l);
            }
            Err(_) => return,
        }
    }
    let Some(l) = link.as_mut() else { return };
    match body(l) {
        Ok(()) => {}
        Err(TickError::Link(e @ LinkError::Timeout { .. })) => warn!(error = %e, "tick skipped"),
        Err(TickError::Link(e)) => {
            warn!(error = %e, "connection lost; will reconnect");
            *link = None;
        }
        Err(e) => warn!(error = %e, "tick skipped"),
    }
}

/// Calls `tick` at every control period until `stop`; a tick that overruns skips the ticks it missed.
fn tick_loop(clock: &RunClock, stop: &AtomicBool, mut tick: impl FnMut(u64)) {
    let mut k: u64 = 0;
    let period = clock.period_wall();
    while !stop.load(Ordering::SeqCst) {
        let due = clock.tick_at(k);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        if stop.load(Ordering::SeqCst) {
            break;
        }
        tick(k);
        let elapsed = Instant::now().saturating_duration_since(clock.start);
        let latest_due = (elapsed.as_secs_f64() / period.as_secs_f64()) as u64;
        k = (k + 1).max(latest_due);
    }
}
