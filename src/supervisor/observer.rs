//! The Leader's observer: polls the Leader's GPS and publishes its pose to the board, with
//! heading and speed worked out from its motion (the Leader has no compass to ask).
use tracing::{info, warn};

use super::exchange::{count, values, TickError};
use crate::board::{Pose, SlotWriter};
use crate::clock::{Clock, Stamp};
use crate::config::Config;
use crate::link::{Link, LinkError};
use crate::motion::MotionEstimate;
use crate::record::Health;
use crate::wire::{Action, Request};

/// Polls the Leader's GPS and publishes its pose, heading and speed derived from motion.
pub struct LeaderObserver {
    name: String,
    writer: SlotWriter,
    motion: MotionEstimate,
    start_heading_deg: f64,
    gps: Request,
    health: Health,
}

impl LeaderObserver {
    pub fn new(cfg: &Config, writer: SlotWriter) -> Self {
        let leader = cfg.topology.leader();
        Self {
            name: leader.name.clone(),
            writer,
            motion: MotionEstimate::default(),
            start_heading_deg: leader.start.heading_deg,
            gps: Request::call(leader.name.clone(), Action::Gps),
            health: Health::default(),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bad replies, timeouts and reconnects of the Leader's channel.
    pub fn health(&self) -> Health {
        self.health
    }

    /// A new connection: the simulator may have restarted, so motion starts afresh.
    pub fn reconnected(&mut self) {
        self.health.reconnects += 1;
        self.motion = MotionEstimate::default();
    }

    /// Forgets the samples so far, so the next speed is not taken over a gap of unknown
    /// length (the priming sample before the run's clock starts).
    pub fn forget_motion(&mut self) {
        self.motion = MotionEstimate::default();
    }

    /// Sends `ready` (the Leader starts driving) and waits briefly for its confirmation.
    pub fn start(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&Request::Ready)?;
        match link.read_raw_line()? {
            Some(line) => info!(leader = %self.name, confirmation = %line, "Leader started"),
            None => warn!(leader = %self.name, "no confirmation of `ready`; going on"),
        }
        Ok(())
    }

    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        let result = self.poll(link, clock);
        count(&mut self.health, link, &result);
        result
    }

    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        let reply = link.request(&self.gps)?;
        let now = clock.now();
        let [x, z] = values::<2>(&reply.values, "GPS()")?;
        self.feed(x, z, now);
        Ok(())
    }

    /// A tick without a socket: observe a GPS fix and publish the pose.
    pub fn feed(&mut self, x: f64, z: f64, now: Stamp) {
        let pose = self.observe(x, z, now);
        self.writer.publish(pose);
    }

    /// The pure part of a tick: a GPS fix in, the Leader's pose out.
    pub fn observe(&mut self, x: f64, z: f64, now: Stamp) -> Pose {
        self.motion.update(x, z, now.sim_s);
        Pose {
            x,
            z,
            heading_deg: self.motion.heading_deg().unwrap_or(self.start_heading_deg),
            speed: self.motion.speed,
            sampled_ns: now.ns,
            intent_accel: 0.0,
        }
    }
}
