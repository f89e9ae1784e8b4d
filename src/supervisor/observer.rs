//! The Leader's observer: polls the Leader's GPS and publishes its pose to the board, with
//! heading and speed worked out from its motion (the Leader has no compass to ask).
use tracing::{info, warn};

use super::exchange::TickError;
use super::poller::{GpsPoller, Polled};
use crate::board::{Pose, SlotWriter};
use crate::clock::{Clock, Stamp};
use crate::config::{Config, RoverId};
use crate::link::{Link, LinkError};
use crate::wire::Request;

/// Polls the Leader's GPS and publishes its pose, heading and speed derived from motion.
pub struct LeaderObserver {
    poller: GpsPoller,
}

impl LeaderObserver {
    pub fn new(cfg: &Config, writer: SlotWriter) -> Self {
        let leader = cfg.topology.leader();
        Self {
            poller: GpsPoller::new(leader.name.clone(), writer, leader.start.heading_deg),
        }
    }

    pub fn name(&self) -> &str {
        self.poller.name()
    }

    /// Sends `ready` (the Leader starts driving) and waits briefly for its confirmation.
    pub fn start(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&Request::Ready)?;
        match link.read_raw_line()? {
            Some(line) => info!(leader = %self.name(), confirmation = %line, "Leader started"),
            None => warn!(leader = %self.name(), "no confirmation of `ready`; going on"),
        }
        Ok(())
    }

    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.poller.tick(link, clock).map(drop)
    }

    /// A tick without a socket: observe a GPS fix and publish the pose.
    pub fn feed(&mut self, x: f64, z: f64, now: Stamp) {
        self.poller.feed(x, z, now);
    }

    /// The pure part of a tick: a GPS fix in, the Leader's pose out.
    pub fn observe(&mut self, x: f64, z: f64, now: Stamp) -> Pose {
        self.poller.observe(x, z, now)
    }
}

impl Polled for LeaderObserver {
    fn poller(&self) -> &GpsPoller {
        &self.poller
    }

    fn poller_mut(&mut self) -> &mut GpsPoller {
        &mut self.poller
    }

    fn slot(&self) -> RoverId {
        RoverId::LEADER
    }

    fn greet(&mut self, link: &mut Link) -> Result<(), LinkError> {
        // A restarted simulator waits for `ready` again before the Leader drives.
        self.start(link)
    }

    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.tick(link, clock)
    }

    fn channel(&self) -> &'static str {
        "the Leader's channel"
    }
}
