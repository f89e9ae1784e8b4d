//! Control laws: pure `step(observation) -> command` functions, no I/O and no clocks.
pub mod frame;
pub mod predictive;
pub mod seed;

use crate::config::LawConfig;

pub use frame::{leader_in_follower_frame, FrameView};
pub use predictive::{PredictiveGains, PredictiveLaw};
pub use seed::SeedLaw;

/// What a Supervisor knows at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    pub follower_x: f64,
    pub follower_z: f64,
    /// Compass heading, degrees clockwise from +z.
    pub follower_heading_deg: f64,
    /// From successive GPS fixes, units/s.
    pub follower_speed: f64,
    pub leader_x: f64,
    pub leader_z: f64,
    /// The leader's heading as the board has it (for the Leader: derived from its motion).
    pub leader_heading_deg: f64,
    pub leader_speed: f64,
    /// How old the leader's pose is, s.
    pub leader_age_s: f64,
    /// Simulated time of this tick, s.
    pub now_s: f64,
    /// The leader followed is itself a follower: its pose carries a compass heading and a
    /// per-tick speed, rather than the head Leader's 4 Hz GPS.
    pub leader_is_follower: bool,
    /// The acceleration the leader's own controller last asked for (0 when unknown).
    pub leader_intent_accel: f64,
}

/// Wheel powers for `setLRPower`, integers in [-100, 100].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    pub left: i32,
    pub right: i32,
}

impl Command {
    pub const STOP: Command = Command { left: 0, right: 0 };
}

/// A wheel power as `setLRPower` takes it: clamped to [-100, 100], rounded half to even
/// (Python's `round`, as the original controller did); NaN gives 0.
fn to_power(x: f64) -> i32 {
    if x.is_nan() {
        return 0;
    }
    x.clamp(-100.0, 100.0).round_ties_even() as i32
}

/// The intermediate values of one step, recorded per tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Diagnostics {
    /// Leader position in the follower's frame: x to the right, z forward.
    pub leader_follower_x: f64,
    pub leader_follower_z: f64,
    /// Angle of the leader in the follower's frame, radians, clockwise positive, in (-pi, pi].
    pub theta_rad: f64,
    pub distance: f64,
    /// distance - optimal.
    pub linear_error: f64,
    pub v_without_angle: f64,
    pub v: f64,
    pub omega: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    pub command: Command,
    pub diag: Diagnostics,
}

/// A control law chosen by the config. One lives per Supervisor and the tuner steps it in
/// a hot loop, so the laws are stored inline rather than boxed.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Controller {
    Seed(SeedLaw),
    Predictive(PredictiveLaw),
}

impl Controller {
    /// `optimal` is the band's optimal distance, `period_s` the control period.
    pub fn new(law: &LawConfig, optimal: f64, period_s: f64) -> Self {
        match law {
            LawConfig::Seed(g) => Controller::Seed(SeedLaw::new(*g, optimal, period_s)),
            LawConfig::Predictive(g) => {
                Controller::Predictive(PredictiveLaw::new(*g, optimal, period_s))
            }
        }
    }

    /// One pure control tick.
    pub fn step(&mut self, obs: &Observation) -> Output {
        match self {
            Controller::Seed(law) => law.step(obs),
            Controller::Predictive(law) => law.step(obs),
        }
    }

    /// The acceleration this law last asked for, units/s^2, published on the board for
    /// the rover behind (0 for laws that do not think in accelerations).
    pub fn intent_accel(&self) -> f64 {
        match self {
            Controller::Seed(_) => 0.0,
            Controller::Predictive(law) => law.intent_accel(),
        }
    }

    /// Forgets integral and derivative memory, as when the controller starts afresh.
    pub fn reset(&mut self) {
        match self {
            Controller::Seed(law) => law.reset(),
            Controller::Predictive(law) => law.reset(),
        }
    }
}
