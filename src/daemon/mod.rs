//! The daemon: builds the topology's threads, runs them until the duration or a signal, then stops every rover.
//!
//! Two schedules. Real time: every thread ticks on one wall-clock schedule. Lockstep: a
//! coordinator tells every thread to sample, then to act, then advances the world with
//! `World,step(n)`, so a run is a pure function of the config and the seed.
pub mod doorbell;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};
use tracing::{debug, error, info, warn};

use crate::board::Board;
use crate::clock::{Clock, RunClock, StepClock};
use crate::config::{Config, RoverId, SimMode, Threading};
use crate::link::{Link, LinkError};
use crate::metrics::Registry;
use crate::record::{self, RecordError, Recorder, SummaryRow};
use crate::sim::{self, SimOptions, PHYSICS_STEP_S};
use crate::supervisor::{LeaderObserver, Supervisor, TickError};
use crate::wire::{Action, LogBudget, Request, WORLD_INSTANCE};
use doorbell::Doorbells;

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
/// period past the tick instant, then acts on the latest pose it has.
pub const IN_STEP_WAIT_SHARE: f64 = 0.2;

/// One thing a thread drives on its socket. Few exist and they live for the whole run,
/// so the size difference between the variants does not matter.
#[allow(clippy::large_enum_variant)]
enum Unit {
    Observer(LeaderObserver),
    Supervisor(Supervisor),
}

/// How a worker reaches its channel, and when it may try again after losing it.
#[derive(Debug, Clone)]
struct Connector {
    addr: SocketAddr,
    io_timeout: Duration,
    min_gap: Duration,
    backoff_min: Duration,
    backoff_max: Duration,
    /// Wait before the next attempt; doubles after each failure up to `backoff_max`.
    backoff: Duration,
    next_attempt: Instant,
    /// Failed attempts since the link was lost: only the first is a warning.
    failures: u32,
}

impl Connector {
    fn new(cfg: &Config, addr: SocketAddr) -> Self {
        Self {
            addr,
            io_timeout: cfg.daemon.io_timeout,
            min_gap: cfg.simulator.min_message_gap,
            backoff_min: cfg.daemon.reconnect_min,
            backoff_max: cfg.daemon.reconnect_max,
            backoff: cfg.daemon.reconnect_min,
            next_attempt: Instant::now(),
            failures: 0,
        }
    }

    /// The link was lost now: the first attempt comes after the shortest wait.
    fn lost(&mut self) {
        self.backoff = self.backoff_min;
        self.next_attempt = Instant::now() + self.backoff;
        self.failures = 0;
    }

    fn failed(&mut self) {
        self.failures += 1;
        self.backoff = (self.backoff * 2).min(self.backoff_max);
        self.next_attempt = Instant::now() + self.backoff;
    }
}

/// One unit's part of a phase, given the worker's link if it has one.
type UnitStep<'a> = dyn FnMut(&mut Unit, Option<&mut Link>) -> Result<(), TickError> + 'a;

/// What one thread owns: its units (one, or all of them in sequential mode) and its socket.
struct Worker {
    name: String,
    units: Vec<Unit>,
    /// `None` while the connection is lost; every tick still runs (and records) without it.
    link: Option<Link>,
    connector: Connector,
    /// Warnings about skipped ticks get a budget, or a dead reply path logs every period.
    log_budget: LogBudget,
    /// Set when the run is ending: a sequential pass leaves its remaining turns to the
    /// final stop instead of taking them.
    stop: Option<Arc<AtomicBool>>,
}

impl Worker {
    fn new(name: String, units: Vec<Unit>, link: Link, connector: Connector) -> Self {
        Self {
            name,
            units,
            link: Some(link),
            connector,
            log_budget: LogBudget::default(),
            stop: None,
        }
    }

    fn stopping(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst))
    }

    /// The instant by which this tick's exchanges must be over.
    fn tick_deadline(&self) -> Instant {
        Instant::now() + self.connector.io_timeout
    }

    /// Reconnects when the backoff allows; a new link to the Leader's channel says `ready`
    /// again, since a restarted simulator waits for it.
    fn reconnect_if_due(&mut self, deadline: Instant) {
        let now = Instant::now();
        if self.link.is_some() || now < self.connector.next_attempt {
            return;
        }
        let c = &self.connector;
        let wait = deadline.saturating_duration_since(now).min(c.io_timeout);
        let mut link = match Link::connect_once(c.addr, c.io_timeout, c.min_gap, wait) {
            Ok(l) => l,
            Err(e) => {
                self.connector.failed();
                let c = &self.connector;
                if c.failures == 1 {
                    warn!(worker = %self.name, error = %e, retry_in = ?c.backoff, "cannot reconnect yet; retrying with backoff");
                } else {
                    debug!(worker = %self.name, error = %e, failures = c.failures, retry_in = ?c.backoff, "still cannot reconnect");
                }
                return;
            }
        };
        info!(worker = %self.name, addr = %self.connector.addr, failed_attempts = self.connector.failures, "reconnected");
        link.set_deadline(Some(deadline));
        for u in self.units.iter_mut() {
            match u {
                Unit::Observer(o) => {
                    o.reconnected();
                    if let Err(e) = o.start(&mut link) {
                        warn!(worker = %self.name, error = %e, "`ready` failed on the new connection");
                        self.connector.lost();
                        return;
                    }
                }
                Unit::Supervisor(s) => {
                    s.reconnected();
                    if let Some(m) = s.metrics() {
                        m.on_reconnect();
                    }
                }
            }
        }
        self.connector.failures = 0;
        self.link = Some(link);
    }

    /// What a unit's exchange left behind: a timeout or a bad reply skips the tick; any
    /// other link failure drops the link until a reconnect.
    fn settle(&mut self, unit: &str, result: Result<(), TickError>) {
        let e = match result {
            Ok(()) => return,
            Err(e) => e,
        };
        match e {
            TickError::Link(LinkError::Timeout { .. })
            | TickError::Shape { .. }
            | TickError::OutOfRange { .. } => {
                if let Some(left_out) = self.log_budget.admit(Instant::now()) {
                    warn!(rover = unit, error = %e, left_out, "tick skipped");
                }
            }
            TickError::Link(e) => {
                if self.link.take().is_some() {
                    warn!(worker = %self.name, rover = unit, error = %e, "connection lost; reconnecting with backoff");
                    self.connector.lost();
                }
            }
            TickError::Record(e) => error!(rover = unit, error = %e, "cannot write the records"),
        }
    }

    /// Runs `body` on every unit in turn with the link (if any) and settles the result.
    ///
    /// Each unit gets the link's timeout from its own start, as the original convoy's
    /// Supervisors did one after another: a long sequential chain is slow, never cut short.
    /// Once one unit has timed out (a stalled simulator), the rest of the pass only has
    /// what is left of `deadline`, so a stall costs one timeout per pass, not one per unit.
    fn each(&mut self, deadline: Instant, body: &mut UnitStep<'_>) {
        let mut stalled = false;
        for i in 0..self.units.len() {
            if self.stopping() {
                // `finish` stops every follower; a long pass must not hold up the end.
                break;
            }
            let deadline = if stalled {
                deadline
            } else {
                deadline.max(self.tick_deadline())
            };
            self.reconnect_if_due(deadline);
            if let Some(l) = self.link.as_mut() {
                l.set_deadline(Some(deadline));
            }
            let result = body(&mut self.units[i], self.link.as_mut());
            stalled |= matches!(result, Err(TickError::Link(LinkError::Timeout { .. })));
            let name = match &self.units[i] {
                Unit::Observer(o) => o.name().to_string(),
                Unit::Supervisor(s) => s.name().to_string(),
            };
            self.settle(&name, result);
        }
    }

    fn forget_motion(&mut self) {
        for u in self.units.iter_mut() {
            match u {
                Unit::Observer(o) => o.forget_motion(),
                Unit::Supervisor(s) => s.forget_motion(),
            }
        }
    }

    /// Lockstep phase 1 (and the start of real time): every unit samples.
    fn sample(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, link| match (u, link) {
            (Unit::Observer(o), Some(l)) => o.tick(l, clock),
            (Unit::Observer(_), None) => Ok(()),
            (Unit::Supervisor(s), Some(l)) => s.sample(l, clock),
            (Unit::Supervisor(s), None) => {
                s.mark_disconnected();
                Ok(())
            }
        });
    }

    /// Lockstep phase 2: every Supervisor decides, commands and records.
    fn act(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, link| match u {
            Unit::Observer(_) => Ok(()),
            Unit::Supervisor(s) => s.act(link, clock),
        });
    }

    /// Real time: each unit samples and acts in turn, as the original did.
    fn tick(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, link| match (u, link) {
            (Unit::Observer(o), Some(l)) => o.tick(l, clock),
            (Unit::Observer(_), None) => Ok(()),
            (Unit::Supervisor(s), link) => s.tick(link, clock),
        });
    }

    /// Real time, threaded: sample at the tick instant and ring this rover's doorbell, then
    /// wait (at most `IN_STEP_WAIT_SHARE` of a period past the tick) until the leader's
    /// slot holds a pose sampled in this tick, and act on it. Every thread of a chain
    /// samples at the same instant, so Supervisor[i+1] acts on Follower[i]'s pose of this
    /// tick as soon as it is published: no wave that waits hop by hop, no pose a period old.
    fn tick_in_step(&mut self, clock: &RunClock, k: u64, bells: &Doorbells) {
        let tick_ns = clock.tick_ns(k);
        let wait_until = clock.tick_at(k) + clock.period_wall().mul_f64(IN_STEP_WAIT_SHARE);
        let deadline = self.tick_deadline();
        for i in 0..self.units.len() {
            self.reconnect_if_due(deadline);
            if let Some(l) = self.link.as_mut() {
                l.set_deadline(Some(deadline));
            }
            match &mut self.units[i] {
                Unit::Observer(o) => {
                    let result = match self.link.as_mut() {
                        Some(l) => o.tick(l, clock),
                        None => Ok(()),
                    };
                    // The Leader is always slot 0.
                    bells.ring(RoverId::LEADER);
                    let name = o.name().to_string();
                    self.settle(&name, result);
                }
                Unit::Supervisor(s) => {
                    let result = match self.link.as_mut() {
                        Some(l) => s.sample(l, clock),
                        None => {
                            s.mark_disconnected();
                            Ok(())
                        }
                    };
                    bells.ring(s.id());
                    if result.is_ok() {
                        bells.wait_until(s.leader(), wait_until, || {
                            s.leader_pose().is_some_and(|p| p.sampled_ns >= tick_ns)
                        });
                    }
                    let acted = s.act(self.link.as_mut(), clock);
                    let name = s.name().to_string();
                    self.settle(&name, result.and(acted));
                }
            }
        }
    }

    /// Returns once the simulator has applied every line this worker sent.
    fn fence(&mut self) {
        let time = Request::call(WORLD_INSTANCE, Action::Time);
        if let Some(l) = self.link.as_mut() {
            l.set_deadline(None);
            let result = l.request(&time).map(|_| ()).map_err(TickError::from);
            self.settle(WORLD_INSTANCE, result);
        }
    }

    /// Sends `setLRPower(0,0)` to every follower and hands the Supervisors back. A lost
    /// link gets one more attempt, so a simulator that has just come back hears the stop.
    fn finish(mut self) -> Vec<Supervisor> {
        if self.link.is_none() {
            let c = &self.connector;
            self.link = Link::connect_once(c.addr, c.io_timeout, c.min_gap, c.io_timeout).ok();
        }
        let mut out = Vec::new();
        for u in self.units.drain(..) {
            match u {
                Unit::Supervisor(mut s) => {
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
                Unit::Observer(o) => {
                    let h = o.health();
                    if !h.is_clean() {
                        info!(
                            leader = o.name(),
                            bad_replies = h.bad_replies,
                            timeouts = h.timeouts,
                            reconnects = h.reconnects,
                            "the Leader's channel had trouble"
                        );
                    }
                }
            }
        }
        // The simulator has handled every line once it closes its side: the stops are
        // applied before the daemon exits.
        if let Some(l) = self.link.take() {
            l.close(Duration::from_millis(200));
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
    run_observed(cfg, shutdown, |_| {})
}

/// As [`run`], handing `on_start` the run's per-follower metrics once every follower has
/// them (the CLI's live status line reads them while the run goes on).
pub fn run_observed(
    cfg: &Config,
    shutdown: Arc<AtomicBool>,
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
    let registry = Arc::new(Registry::new(cfg));
    for ((_, s), m) in supervisors.iter_mut().zip(&registry.followers) {
        s.attach_metrics(Arc::clone(m));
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
                vec![Unit::Observer(observer)],
                leader_link,
                Connector::new(cfg, leader_addr),
            ));
            for (id, sup) in supervisors {
                let addr = addr_of(id);
                workers.push(Worker::new(
                    format!("supervisor-{}", sup.name()),
                    vec![Unit::Supervisor(sup)],
                    connect(addr)?,
                    Connector::new(cfg, addr),
                ));
            }
        }
        Threading::Sequential => {
            let mut units = vec![Unit::Observer(observer)];
            units.extend(supervisors.into_iter().map(|(_, s)| Unit::Supervisor(s)));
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

    let outcome = if cfg.simulator.lockstep {
        run_lockstep(cfg, workers, &shutdown, connect(leader_addr)?)
    } else {
        run_real_time(cfg, workers, &shutdown).map(|(f, t)| (f, t, None))
    };
    if let Some(h) = embedded {
        h.stop();
    }
    // A lockstep run that lost its simulator still writes what it recorded, then fails.
    let (finished, sim_seconds, failure) = outcome?;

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

fn spawn<T: Send + 'static>(
    name: String,
    body: impl FnOnce() -> T + Send + 'static,
) -> Result<(String, JoinHandle<T>), DaemonError> {
    crate::thread::spawn_named(name.clone(), body)
        .map(|h| (name.clone(), h))
        .map_err(|cause| DaemonError::Thread { name, cause })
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
    mut workers: Vec<Worker>,
    shutdown: &AtomicBool,
) -> Result<(Vec<Supervisor>, f64), DaemonError> {
    // One sample of everything first, so that no Supervisor's first tick finds its
    // leader's slot empty only because the threads started in some order. It runs on
    // this thread, one worker after the other (with a message gap: 10 ms per worker), so
    // it is stamped as the run's instant 0 and the run's clock starts after it: started
    // before, the ticks it took would be skipped (26 of them for 256 followers at 10 ms).
    for w in workers.iter_mut() {
        w.sample(&StepClock { sim_s: 0.0 });
        // The priming took an unknown time: no speed is to be taken across it.
        w.forget_motion();
    }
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
    for mut worker in workers {
        let s = Arc::clone(&stop);
        worker.stop = Some(Arc::clone(&stop));
        let bells = Arc::clone(&bells);
        threads.push(spawn(worker.name.clone(), move || {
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
    workers: Vec<Worker>,
    shutdown: &AtomicBool,
    mut world: Link,
) -> Result<(Vec<Supervisor>, f64, Option<DaemonError>), DaemonError> {
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    let (done_tx, done_rx) = crossbeam_channel::unbounded::<()>();
    let mut phase_txs: Vec<Sender<Phase>> = Vec::new();
    let mut threads = Vec::new();
    for mut worker in workers {
        let (tx, rx): (Sender<Phase>, Receiver<Phase>) = crossbeam_channel::bounded(1);
        phase_txs.push(tx);
        let done = done_tx.clone();
        threads.push(spawn(worker.name.clone(), move || {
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
    let mut t = match time_of(
        &mut world,
        &Request::call(WORLD_INSTANCE, Action::Time),
        "time()",
    ) {
        Ok(t) => t,
        Err(e) => {
            drop(phase_txs);
            return Ok((join_all(threads)?, 0.0, Some(e)));
        }
    };
    let t0 = t;
    // A sequential worker takes its units' turns one after another, each within the link's
    // timeout, so its phase can last that many timeouts.
    let units = cfg.topology.rovers.len() as u32;
    let wait = cfg.daemon.io_timeout
        * 8
        * if cfg.daemon.threading == Threading::Sequential {
            units
        } else {
            1
        };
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
        // A lockstep run is a function of its world: one that restarted (or went away)
        // cannot be continued, so the run ends here, keeping what it recorded.
        match time_of(&mut world, &step, "step()") {
            Ok(next) if next > t => t = next,
            Ok(next) => {
                let e = DaemonError::TimeStood { from: t, to: next };
                error!(error = %e, "lockstep: ending the run");
                break Err(e);
            }
            Err(e) => {
                error!(error = %e, "lockstep: lost the simulator; ending the run");
                break Err(e);
            }
        }
    };
    drop(phase_txs);
    let finished = join_all(threads)?;
    Ok((finished, t - t0, result.err()))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconnect_backoff_doubles_up_to_its_cap_and_restarts_when_lost() {
        let cfg = crate::config::default_config();
        let mut c = Connector::new(&cfg, "127.0.0.1:1".parse().unwrap());
        c.lost();
        let ms = |c: &Connector| c.backoff.as_millis();
        assert_eq!(ms(&c), 100);
        let mut waits = Vec::new();
        for _ in 0..5 {
            c.failed();
            waits.push(ms(&c));
        }
        assert_eq!(waits, vec![200, 250, 250, 250, 250]);
        assert_eq!(c.failures, 5);
        let before = Instant::now();
        c.lost();
        assert_eq!((ms(&c), c.failures), (100, 0));
        assert!(c.next_attempt >= before + Duration::from_millis(100));
    }
}
