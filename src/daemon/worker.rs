//! One worker thread's state: its units (one, or every one in sequential mode), its socket,
//! and the reconnects with backoff when the socket is lost. The schedulers
//! (`schedule.rs`) say when it samples and acts.
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::{debug, error, info, warn};

use super::doorbell::Doorbells;
use super::unit::{Finished, Unit};
use super::IN_STEP_WAIT_SHARE;
use crate::clock::{Clock, RunClock};
use crate::config::Config;
use crate::link::{Link, LinkError};
use crate::supervisor::TickError;
use crate::wire::{Action, LogBudget, Request, WORLD_INSTANCE};

/// How a worker reaches its channel, and when it may try again after losing it.
#[derive(Debug, Clone)]
pub(super) struct Connector {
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
    pub(super) fn new(cfg: &Config, addr: SocketAddr) -> Self {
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
type UnitStep<'a> = dyn FnMut(&mut dyn Unit, Option<&mut Link>) -> Result<(), TickError> + 'a;

/// What one thread owns: its units and its socket.
pub(super) struct Worker {
    pub(super) name: String,
    units: Vec<Box<dyn Unit>>,
    /// `None` while the connection is lost; every tick still runs (and records) without it.
    link: Option<Link>,
    connector: Connector,
    /// Warnings about skipped ticks get a budget, or a dead reply path logs every period.
    log_budget: LogBudget,
    /// Set when the run is ending: a sequential pass leaves its remaining turns to the
    /// final stop instead of taking them.
    pub(super) stop: Option<Arc<AtomicBool>>,
}

impl Worker {
    pub(super) fn new(
        name: String,
        units: Vec<Box<dyn Unit>>,
        link: Link,
        connector: Connector,
    ) -> Self {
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

    /// Reconnects when the backoff allows; every unit hears of the new link (the
    /// observer says `ready` again, since a restarted simulator waits for it).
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
            if let Err(e) = u.connected(&mut link) {
                warn!(worker = %self.name, rover = u.name(), error = %e, "the new connection failed at once");
                self.connector.lost();
                return;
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

    /// Unit `i`'s turn: reconnect if due, give the link this turn's deadline.
    fn begin_turn(&mut self, deadline: Instant) {
        self.reconnect_if_due(deadline);
        if let Some(l) = self.link.as_mut() {
            l.set_deadline(Some(deadline));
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
            self.begin_turn(deadline);
            let result = body(self.units[i].as_mut(), self.link.as_mut());
            stalled |= matches!(result, Err(TickError::Link(LinkError::Timeout { .. })));
            let name = self.units[i].name().to_string();
            self.settle(&name, result);
        }
    }

    pub(super) fn forget_motion(&mut self) {
        for u in self.units.iter_mut() {
            u.forget_motion();
        }
    }

    /// Lockstep phase 1 (and the start of real time): every unit samples.
    pub(super) fn sample(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, link| u.sample(link, clock));
    }

    /// Lockstep phase 2: every unit acts.
    pub(super) fn act(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, link| u.act(link, clock));
    }

    /// Real time, sequential: each unit samples and acts in turn, as the original did.
    pub(super) fn tick(&mut self, clock: &dyn Clock) {
        let deadline = self.tick_deadline();
        self.each(deadline, &mut |u, mut link| {
            let sampled = u.sample(link.as_deref_mut(), clock);
            let acted = u.act(link, clock);
            sampled.and(acted)
        });
    }

    /// Real time, threaded: sample at the tick instant and ring this unit's doorbell, then
    /// wait (at most `IN_STEP_WAIT_SHARE` of a period past the tick) until the slot it
    /// follows holds a pose sampled in this tick, and act on it. Every thread of a chain
    /// samples at the same instant, so Supervisor[i+1] acts on Follower[i]'s pose of this
    /// tick as soon as it is published: no wave that waits hop by hop, no pose a period old.
    /// Returns false once every unit is done (a Supervisor whose rover left).
    pub(super) fn tick_in_step(&mut self, clock: &RunClock, k: u64, bells: &Doorbells) -> bool {
        let tick_ns = clock.tick_ns(k);
        let wait_until = clock.tick_at(k) + clock.period_wall().mul_f64(IN_STEP_WAIT_SHARE);
        let deadline = self.tick_deadline();
        for i in 0..self.units.len() {
            self.begin_turn(deadline);
            let unit = self.units[i].as_mut();
            let sampled = unit.sample(self.link.as_mut(), clock);
            bells.ring(unit.slot());
            if let (Ok(()), Some(leader)) = (&sampled, unit.waits_for()) {
                bells.wait_until(leader, wait_until, || unit.leader_fresh(tick_ns));
            }
            let acted = unit.act(self.link.as_mut(), clock);
            let name = unit.name().to_string();
            self.settle(&name, sampled.and(acted));
        }
        !self.units.iter().all(|u| u.done())
    }

    /// Returns once the simulator has applied every line this worker sent.
    pub(super) fn fence(&mut self) {
        let time = Request::call(WORLD_INSTANCE, Action::Time);
        if let Some(l) = self.link.as_mut() {
            l.set_deadline(None);
            let result = l.request(&time).map(|_| ()).map_err(TickError::from);
            self.settle(WORLD_INSTANCE, result);
        }
    }

    /// Stops every rover (`setLRPower(0,0)`) and hands back the summary rows. A lost link
    /// gets one more attempt, so a simulator that has just come back hears the stop.
    pub(super) fn finish(mut self) -> Vec<Finished> {
        if self.link.is_none() {
            let c = &self.connector;
            self.link = Link::connect_once(c.addr, c.io_timeout, c.min_gap, c.io_timeout).ok();
        }
        let mut out = Vec::new();
        for u in self.units.drain(..) {
            out.extend(u.finish(self.link.as_mut()));
        }
        // The simulator has handled every line once it closes its side: the stops are
        // applied before the daemon exits.
        if let Some(l) = self.link.take() {
            l.close(Duration::from_millis(200));
        }
        out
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
