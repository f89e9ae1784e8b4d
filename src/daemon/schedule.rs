//! The two schedules. Real time: every worker ticks on one wall-clock schedule (threaded
//! workers in step, the sequential one as the original did). Lockstep: a coordinator tells
//! every worker to sample, then to act, then advances the world with `World,step(n)`, so a
//! run is a pure function of the config and the seed.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};
use tracing::{error, info, warn};

use super::doorbell::Doorbells;
use super::unit::Finished;
use super::worker::Worker;
use super::DaemonError;
use crate::clock::{RunClock, StepClock};
use crate::config::{Config, Threading};
use crate::link::Link;
use crate::sim::PHYSICS_STEP_S;
use crate::wire::{Action, Request, WORLD_INSTANCE};

/// A lockstep phase, with the world's time.
#[derive(Debug, Clone, Copy)]
enum Phase {
    Sample(f64),
    Act(f64),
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
    threads: Vec<(String, JoinHandle<Vec<Finished>>)>,
) -> Result<Vec<Finished>, DaemonError> {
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

/// Every thread ticks on one wall-clock schedule until the duration or a signal. The
/// schedule starts when the priming is over, or at `start` if given (`convoy supervise`
/// starts every host on the same instants of the wall clock); `bells` are rung by whoever
/// writes a slot, this host's threads or the network.
///
/// `joiners` brings workers added while the run goes on (a rover joining through
/// `convoy serve`): each gets a thread of its own on the same schedule from the next tick.
pub(super) fn run_real_time(
    cfg: &Config,
    mut workers: Vec<Worker>,
    shutdown: &AtomicBool,
    start: Option<Instant>,
    bells: Arc<Doorbells>,
    joiners: Option<&Receiver<Worker>>,
) -> Result<(Vec<Finished>, f64), DaemonError> {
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
        start: start.unwrap_or_else(Instant::now),
        time_scale: cfg.simulator.time_scale,
        period_s: cfg.control.period_s,
    };
    let stop = Arc::new(AtomicBool::new(false));
    // Threaded Supervisors sample in step; the sequential baseline ticks as the original did.
    let in_step = cfg.daemon.threading == Threading::Threaded;
    let mut threads = Vec::new();
    let start_worker = |mut worker: Worker, first_tick: u64| {
        let s = Arc::clone(&stop);
        worker.stop = Some(Arc::clone(&stop));
        let bells = Arc::clone(&bells);
        spawn(worker.name.clone(), move || {
            tick_loop(&clock, &s, first_tick, |k| {
                if in_step {
                    worker.tick_in_step(&clock, k, &bells)
                } else {
                    worker.tick(&clock);
                    true
                }
            });
            worker.finish()
        })
    };
    for worker in workers {
        threads.push(start_worker(worker, 0)?);
    }
    loop {
        while let Some(worker) = joiners.and_then(|j| j.try_recv().ok()) {
            let elapsed = Instant::now().saturating_duration_since(clock.start);
            let next = (elapsed.as_secs_f64() / clock.period_wall().as_secs_f64()) as u64 + 1;
            info!(worker = %worker.name, tick = next, "a unit joins the run");
            threads.push(start_worker(worker, next)?);
        }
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
pub(super) fn run_lockstep(
    cfg: &Config,
    workers: Vec<Worker>,
    shutdown: &AtomicBool,
    mut world: Link,
) -> Result<(Vec<Finished>, f64, Option<DaemonError>), DaemonError> {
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

/// Calls `tick` at every control period from tick `first` until `stop` (or until `tick`
/// says it is done); a tick that overruns skips the ticks it missed.
fn tick_loop(clock: &RunClock, stop: &AtomicBool, first: u64, mut tick: impl FnMut(u64) -> bool) {
    let mut k: u64 = first;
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
        if !tick(k) {
            break;
        }
        let elapsed = Instant::now().saturating_duration_since(clock.start);
        let latest_due = (elapsed.as_secs_f64() / period.as_secs_f64()) as u64;
        k = (k + 1).max(latest_due);
    }
}
