//! The daemon: builds the topology's threads, runs them until the duration or a signal, then stops every rover.
//!
//! Two schedules. Real time: every thread ticks on one wall-clock schedule. Lockstep: a
//! coordinator tells every thread to sample, then to act, then advances the world with
//! `World,step(n)`, so a run is a pure function of the config and the seed.
pub mod doorbell;
pub mod link;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};
use tracing::{error, info, warn};

use crate::board::Board;
use crate::config::{Config, RoverId, SimMode, Threading};
use crate::metrics::{FollowerMetrics, Registry};
use crate::record::{self, RecordError, Recorder, SummaryRow};
use crate::sim::{self, SimOptions, PHYSICS_STEP_S};
use crate::supervisor::{Clock, LeaderObserver, RunClock, StepClock, Supervisor, TickError};
use crate::wire::{Action, Request, WORLD_INSTANCE};
use doorbell::Doorbells;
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
    #[error("lockstep: the simulator's reply to {0} carries no time")]
    BadTime(&'static str),
    #[error("{0}")]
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

/// Stack of every daemon thread. Set explicitly so that 257 threads stay small: a tick
/// needs a few KiB, the default would reserve 2 MiB each.
pub const THREAD_STACK_BYTES: usize = 256 * 1024;

/// In step, a Supervisor waits for its leader's pose of this tick at most this share of a
/// period past the tick instant, then acts on the latest pose it has.
pub const IN_STEP_WAIT_SHARE: f64 = 0.2;

/// One thing a thread drives on its socket. Few exist and they live for the whole run,
/// so the size difference between the variants does not matter.
#[allow(clippy::large_enum_variant)]
enum Unit {
    Observer(LeaderObserver),
    Supervisor(Supervisor),
}

/// What one thread owns: its units (one, or all of them in sequential mode) and its socket.
struct Worker {
    units: Vec<Unit>,
    link: Option<Link>,
    addr: SocketAddr,
}

impl Worker {
    fn sample(&mut self, clock: &dyn Clock) {
        for u in self.units.iter_mut() {
            with_link(&mut self.link, self.addr, &mut |l| match u {
                Unit::Observer(o) => o.tick(l, clock),
                Unit::Supervisor(s) => s.sample(l, clock),
            });
        }
    }

    fn act(&mut self, clock: &dyn Clock) {
        for u in self.units.iter_mut() {
            if let Unit::Supervisor(s) = u {
                with_link(&mut self.link, self.addr, &mut |l| s.act(l, clock));
            }
        }
    }

    /// Real time: each unit samples and acts in turn, as the original did.
    fn tick(&mut self, clock: &dyn Clock) {
        for u in self.units.iter_mut() {
            with_link(&mut self.link, self.addr, &mut |l| match u {
                Unit::Observer(o) => o.tick(l, clock),
                Unit::Supervisor(s) => s.tick(l, clock),
            });
        }
    }

    /// Real time, threaded: sample at the tick instant and ring this rover's doorbell, then
    /// wait (at most `IN_STEP_WAIT_SHARE` of a period past the tick) until the leader's
    /// slot holds a pose sampled in this tick, and act on it. Every thread of a chain
    /// samples at the same instant, so Supervisor[i+1] acts on Follower[i]'s pose of this
    /// tick as soon as it is published: no wave that waits hop by hop, no pose a period old.
    fn tick_in_step(&mut self, clock: &RunClock, k: u64, bells: &Doorbells) {
        let tick_ns = clock.tick_ns(k);
        let deadline = clock.tick_at(k) + clock.period_wall().mul_f64(IN_STEP_WAIT_SHARE);
        for u in self.units.iter_mut() {
            match u {
                Unit::Observer(o) => {
                    with_link(&mut self.link, self.addr, &mut |l| o.tick(l, clock));
                    // The Leader is always slot 0.
                    bells.ring(RoverId(0));
                }
                Unit::Supervisor(s) => {
                    let metrics = s.metrics().cloned();
                    let mut sampled = false;
                    with_link_noting(&mut self.link, self.addr, metrics.as_ref(), &mut |l| {
                        let r = s.sample(l, clock);
                        sampled = r.is_ok();
                        r
                    });
                    bells.ring(s.id());
                    if !sampled {
                        continue;
                    }
                    bells.wait_until(s.leader(), deadline, || {
                        s.leader_pose().is_some_and(|p| p.sampled_ns >= tick_ns)
                    });
                    with_link_noting(&mut self.link, self.addr, metrics.as_ref(), &mut |l| {
                        s.act(l, clock)
                    });
                }
            }
        }
    }

    /// Returns once the simulator has applied every line this worker sent.
    fn fence(&mut self) {
        let time = Request::call(WORLD_INSTANCE, Action::Time);
        with_link(&mut self.link, self.addr, &mut |l| {
            l.request(&time).map(|_| ()).map_err(TickError::from)
        });
    }

    /// Sends `setLRPower(0,0)` to every follower and hands the Supervisors back.
    fn finish(mut self) -> Vec<Supervisor> {
        let mut out = Vec::new();
        for u in self.units.drain(..) {
            if let Unit::Supervisor(mut s) = u {
                match self.link.as_mut() {
                    Some(l) => {
                        if let Err(e) = s.stop(l) {
                            error!(rover = s.name(), error = %e, "could not stop the rover");
                        }
                    }
                    None => error!(rover = s.name(), "no connection: could not stop the rover"),
                }
                out.push(s);
            }
        }
        out
    }
}

/// A lockstep phase, with the world's time.
#[derive(Debug, Clone, Copy)]
enum Phase {
    Sample(f64),
    Act(f64),
}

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
        supervisors.push((
            spec.id,
            Supervisor::new(cfg, spec.id, writer, Some(recorder)),
        ));
    }
    let registry = Arc::new(Registry::attach(
        cfg,
        supervisors.iter_mut().map(|(_, s)| s),
    ));
    // Lives until the run returns; dropping it stops the endpoint.
    let _metrics = start_metrics(cfg, &registry)?;

    let mut observer = LeaderObserver::new(cfg, leader_writer);
    let leader_addr = addr_of(RoverId(0));
    let mut leader_link = connect(leader_addr)?;
    observer.start(&mut leader_link)?;

    let mut workers: Vec<(String, Worker)> = Vec::new();
    match cfg.daemon.threading {
        Threading::Threaded => {
            workers.push((
                "leader-observer".into(),
                Worker {
                    units: vec![Unit::Observer(observer)],
                    link: Some(leader_link),
                    addr: leader_addr,
                },
            ));
            for (id, sup) in supervisors {
                let addr = addr_of(id);
                workers.push((
                    format!("supervisor-{}", sup.name()),
                    Worker {
                        units: vec![Unit::Supervisor(sup)],
                        link: Some(connect(addr)?),
                        addr,
                    },
                ));
            }
        }
        Threading::Sequential => {
            let mut units = vec![Unit::Observer(observer)];
            units.extend(supervisors.into_iter().map(|(_, s)| Unit::Supervisor(s)));
            workers.push((
                "sequential".into(),
                Worker {
                    units,
                    link: Some(leader_link),
                    addr: leader_addr,
                },
            ));
        }
    }
    info!(
        followers = cfg.topology.rovers.len() - 1,
        threading = ?cfg.daemon.threading,
        lockstep = cfg.simulator.lockstep,
        time_scale = cfg.simulator.time_scale,
        "convoy running"
    );

    let outcome = if cfg.simulator.lockstep {
        run_lockstep(cfg, workers, &shutdown, connect(leader_addr)?)
    } else {
        run_real_time(cfg, workers, &shutdown)
    };
    if let Some(h) = embedded {
        h.stop();
    }
    let (finished, sim_seconds) = outcome?;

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

fn spawn<T: Send + 'static>(
    name: String,
    body: impl FnOnce() -> T + Send + 'static,
) -> Result<(String, JoinHandle<T>), DaemonError> {
    std::thread::Builder::new()
        .name(name.clone())
        .stack_size(THREAD_STACK_BYTES)
        .spawn(body)
        .map(|h| (name.clone(), h))
        .map_err(|source| DaemonError::Thread { name, source })
}

fn join_all(
    threads: Vec<(String, JoinHandle<Vec<Supervisor>>)>,
) -> Result<Vec<Supervisor>, DaemonError> {
    let mut finished = Vec::new();
    let mut panicked = None;
    for (name, h) in threads {
        match h.join() {
            Ok(sups) => finished.extend(sups),
            Err(_) => panicked = Some(name),
        }
    }
    match panicked {
        Some(name) => Err(DaemonError::Panicked(name)),
        None => Ok(finished),
    }
}

/// Every thread ticks on one wall-clock schedule until the duration or a signal.
fn run_real_time(
    cfg: &Config,
    workers: Vec<(String, Worker)>,
    shutdown: &AtomicBool,
) -> Result<(Vec<Supervisor>, f64), DaemonError> {
    let clock = RunClock {
        start: Instant::now(),
        time_scale: cfg.simulator.time_scale,
        period_s: cfg.control.period_s,
    };
    let stop = Arc::new(AtomicBool::new(false));
    // Threaded Supervisors sample in step; the sequential baseline ticks as the original did.
    let in_step = cfg.daemon.threading == Threading::Threaded;
    let bells = Arc::new(Doorbells::new(cfg.topology.rovers.len()));
    let mut threads = Vec::new();
    for (name, mut worker) in workers {
        let s = Arc::clone(&stop);
        let bells = Arc::clone(&bells);
        threads.push(spawn(name, move || {
            tick_loop(&clock, &s, |k| {
                if in_step {
                    worker.tick_in_step(&clock, k, &bells)
                } else {
                    worker.tick(&clock)
                }
            });
            worker.finish()
        })?);
    }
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
    Ok((join_all(threads)?, sim_seconds))
}

/// The coordinator: sample, act, then `World,step(n)`, one control period at a time.
fn run_lockstep(
    cfg: &Config,
    workers: Vec<(String, Worker)>,
    shutdown: &AtomicBool,
    mut world: Link,
) -> Result<(Vec<Supervisor>, f64), DaemonError> {
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    let (done_tx, done_rx) = crossbeam_channel::unbounded::<()>();
    let mut phase_txs: Vec<Sender<Phase>> = Vec::new();
    let mut threads = Vec::new();
    for (name, mut worker) in workers {
        let (tx, rx): (Sender<Phase>, Receiver<Phase>) = crossbeam_channel::bounded(1);
        phase_txs.push(tx);
        let done = done_tx.clone();
        threads.push(spawn(name, move || {
            // Ends when the coordinator drops its sender.
            while let Ok(phase) = rx.recv() {
                match phase {
                    Phase::Sample(t) => worker.sample(&StepClock { sim_s: t }),
                    Phase::Act(t) => {
                        worker.act(&StepClock { sim_s: t });
                        worker.fence();
                    }
                }
                if done.send(()).is_err() {
                    break;
                }
            }
            worker.finish()
        })?);
    }
    drop(done_tx);
    let time_of =
        |link: &mut Link, req: &Request, what: &'static str| -> Result<f64, DaemonError> {
            let reply = link.request(req)?;
            match reply.values[..] {
                [t] => Ok(t),
                _ => Err(DaemonError::BadTime(what)),
            }
        };
    let step = Request::call(WORLD_INSTANCE, Action::Step(steps));
    let mut t = time_of(
        &mut world,
        &Request::call(WORLD_INSTANCE, Action::Time),
        "time()",
    )?;
    let t0 = t;
    let wait = cfg.daemon.io_timeout * 8;
    let result = loop {
        if shutdown.load(Ordering::SeqCst) {
            info!("signal received: stopping every rover");
            break Ok(());
        }
        if cfg.run.duration_s.is_some_and(|d| t - t0 >= d - 1e-9) {
            break Ok(());
        }
        for phase in [Phase::Sample(t - t0), Phase::Act(t - t0)] {
            for tx in &phase_txs {
                let _ = tx.send(phase);
            }
            for _ in 0..phase_txs.len() {
                match done_rx.recv_timeout(wait) {
                    Ok(()) => {}
                    Err(RecvTimeoutError::Timeout) => warn!(?phase, "a worker missed its phase"),
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            }
        }
        match time_of(&mut world, &step, "step()") {
            Ok(next) => t = next,
            Err(e) => break Err(e),
        }
    };
    drop(phase_txs);
    let finished = join_all(threads)?;
    result.map(|()| (finished, t - t0))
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

/// `with_link`, counting a reconnection into the follower's metrics.
fn with_link_noting(
    link: &mut Option<Link>,
    addr: SocketAddr,
    metrics: Option<&Arc<FollowerMetrics>>,
    body: &mut dyn FnMut(&mut Link) -> Result<(), TickError>,
) {
    let was_down = link.is_none();
    let mut ran = false;
    with_link(link, addr, &mut |l| {
        ran = true;
        body(l)
    });
    if was_down && ran {
        if let Some(m) = metrics {
            m.on_reconnect();
        }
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
