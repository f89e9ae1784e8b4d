//! A rover the daemon only polls (the Leader, a watched rover): its GPS asked each period
//! and its pose published to a board slot, with heading and speed worked out from its
//! motion (the Leader has no compass to ask; a watched rover is not ours to ask).
use super::exchange::{count, values, TickError};
use crate::board::{Pose, SlotWriter};
use crate::clock::{Clock, Stamp};
use crate::config::RoverId;
use crate::link::{Link, LinkError};
use crate::motion::MotionEstimate;
use crate::record::Health;
use crate::wire::{Action, Request};

/// Polls one rover's GPS and publishes its pose, heading and speed derived from motion.
pub struct GpsPoller {
    name: String,
    writer: SlotWriter,
    motion: MotionEstimate,
    /// The heading published until its motion gives one (before it has moved).
    rest_heading_deg: f64,
    gps: Request,
    health: Health,
}

impl GpsPoller {
    pub fn new(name: String, writer: SlotWriter, rest_heading_deg: f64) -> Self {
        Self {
            gps: Request::call(name.clone(), Action::Gps),
            name,
            writer,
            motion: MotionEstimate::default(),
            rest_heading_deg,
            health: Health::default(),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bad replies, timeouts and reconnects of its channel.
    pub fn health(&self) -> Health {
        self.health
    }

    /// A new connection: the simulator may have restarted, so motion starts afresh.
    pub fn reconnected(&mut self) {
        self.health.reconnects += 1;
        self.motion = MotionEstimate::default();
    }

    /// Forgets the samples so far, so the next speed is not taken over a gap of unknown
    /// length (the priming sample before the run's clock starts, a fix that failed).
    pub fn forget_motion(&mut self) {
        self.motion = MotionEstimate::default();
    }

    /// One poll: the GPS asked, the pose published, and what the exchange went through
    /// counted. Gives the pose and when it was taken.
    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(Pose, Stamp), TickError> {
        let result = self.poll(link, clock);
        count(&mut self.health, link, &result);
        result
    }

    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(Pose, Stamp), TickError> {
        let reply = link.request(&self.gps)?;
        let now = clock.now();
        let [x, z] = values::<2>(&reply.values, "GPS()")?;
        Ok((self.feed(x, z, now), now))
    }

    /// A tick without a socket: observe a GPS fix and publish the pose.
    pub fn feed(&mut self, x: f64, z: f64, now: Stamp) -> Pose {
        let pose = self.observe(x, z, now);
        self.writer.publish(pose);
        pose
    }

    /// The pure part of a tick: a GPS fix in, the pose out.
    pub fn observe(&mut self, x: f64, z: f64, now: Stamp) -> Pose {
        self.motion.update(x, z, now.sim_s);
        Pose {
            x,
            z,
            heading_deg: self.motion.heading_deg().unwrap_or(self.rest_heading_deg),
            speed: self.motion.speed,
            sampled_ns: now.ns,
            intent_accel: 0.0,
        }
    }
}

/// What a worker drives of a rover it only polls (`daemon::unit` makes each a unit that
/// samples and never acts): its [`GpsPoller`] and what it does besides.
pub trait Polled: Send {
    fn poller(&self) -> &GpsPoller;
    fn poller_mut(&mut self) -> &mut GpsPoller;
    /// The board slot it publishes (and whose doorbell it rings).
    fn slot(&self) -> RoverId;
    /// What the simulator must hear again on a new connection, if anything.
    fn greet(&mut self, _link: &mut Link) -> Result<(), LinkError> {
        Ok(())
    }
    /// One period's poll.
    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError>;
    /// Its channel, as the end of a run's log names it when it had trouble.
    fn channel(&self) -> &'static str;
}
