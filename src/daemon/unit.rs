//! What a worker thread drives on its socket: a unit with a lifecycle (copper-rs's task
//! shape: connected, sample, act, finish), so the worker and the schedulers need not know
//! whether it is the Leader's observer or a Supervisor.
use tracing::{error, info};

use crate::clock::Clock;
use crate::config::RoverId;
use crate::link::{Link, LinkError};
use crate::record::{RecordError, SummaryRow};
use crate::supervisor::{Polled, Supervisor, TickError};

/// A Supervisor's row of the run summary, and whether its records were flushed.
pub type Finished = (SummaryRow, Result<(), RecordError>);

/// One thing a worker ticks. Every phase is given the worker's link if it has one: a
/// unit still runs (and records) without a connection.
pub trait Unit: Send {
    /// The rover it reads and publishes, for logs and thread names.
    fn name(&self) -> &str;
    /// The board slot it publishes each tick (and whose doorbell it rings).
    fn slot(&self) -> RoverId;
    /// The slot whose pose of this tick it waits for before acting, if any.
    fn waits_for(&self) -> Option<RoverId> {
        None
    }
    /// Whether the slot it waits for holds a pose sampled at `tick_ns` or later.
    fn leader_fresh(&self, _tick_ns: u64) -> bool {
        true
    }
    /// A new connection was made for it (after a loss): counted, and whatever the
    /// simulator needs to hear again said on it.
    fn connected(&mut self, link: &mut Link) -> Result<(), LinkError>;
    /// Forget the motion samples so far (the priming sample, a gap of unknown length).
    fn forget_motion(&mut self);
    /// Phase 1: read and publish.
    fn sample(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError>;
    /// Phase 2: decide, command, record.
    fn act(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError>;
    /// It has nothing more to do (a Supervisor whose rover left the convoy): its worker
    /// ends, and `finish` stops the rover.
    fn done(&self) -> bool {
        false
    }
    /// The end of the run: stop the rover, and hand back the summary row if it has one.
    fn finish(self: Box<Self>, link: Option<&mut Link>) -> Option<Finished>;
}

/// A rover it only polls (the Leader's observer, a watched rover's poller): it samples,
/// never acts, and drives nothing it must stop.
impl<P: Polled> Unit for P {
    fn name(&self) -> &str {
        self.poller().name()
    }

    fn slot(&self) -> RoverId {
        Polled::slot(self)
    }

    fn connected(&mut self, link: &mut Link) -> Result<(), LinkError> {
        self.poller_mut().reconnected();
        self.greet(link)
    }

    fn forget_motion(&mut self) {
        self.poller_mut().forget_motion();
    }

    fn sample(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        match link {
            Some(l) => self.poll(l, clock),
            None => Ok(()),
        }
    }

    fn act(&mut self, _: Option<&mut Link>, _: &dyn Clock) -> Result<(), TickError> {
        Ok(())
    }

    fn finish(self: Box<Self>, _: Option<&mut Link>) -> Option<Finished> {
        let h = self.poller().health();
        if !h.is_clean() {
            info!(
                rover = self.name(),
                bad_replies = h.bad_replies,
                timeouts = h.timeouts,
                reconnects = h.reconnects,
                "{} had trouble",
                self.channel()
            );
        }
        None
    }
}

impl Unit for Supervisor {
    fn name(&self) -> &str {
        Supervisor::name(self)
    }

    fn slot(&self) -> RoverId {
        self.id()
    }

    fn waits_for(&self) -> Option<RoverId> {
        Some(self.leader())
    }

    fn leader_fresh(&self, tick_ns: u64) -> bool {
        self.leader_pose().is_some_and(|p| p.sampled_ns >= tick_ns)
    }

    fn done(&self) -> bool {
        self.left()
    }

    fn connected(&mut self, _: &mut Link) -> Result<(), LinkError> {
        self.reconnected();
        if let Some(m) = self.metrics() {
            m.on_reconnect();
        }
        Ok(())
    }

    fn forget_motion(&mut self) {
        Supervisor::forget_motion(self);
    }

    fn sample(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        match link {
            Some(l) => Supervisor::sample(self, l, clock),
            None => {
                self.mark_disconnected();
                Ok(())
            }
        }
    }

    fn act(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        Supervisor::act(self, link, clock)
    }

    fn finish(mut self: Box<Self>, link: Option<&mut Link>) -> Option<Finished> {
        match link {
            Some(l) => {
                if let Err(e) = self.stop(l) {
                    error!(rover = self.name(), error = %e, "could not stop the rover");
                }
            }
            None => error!(
                rover = self.name(),
                "no connection: could not stop the rover"
            ),
        }
        Some(Supervisor::finish(*self))
    }
}
