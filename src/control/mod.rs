//! Control laws: pure `step(observation) -> command` functions, no I/O and no clocks.
pub mod detour;
pub mod frame;
pub mod law;
pub mod path;
pub mod predictive;
pub mod seed;
pub mod slot;
pub mod trail;

pub use frame::{leader_in_follower_frame, FrameView};
pub use law::{LawConfig, SeedGains};
pub use path::PathHistory;
pub use predictive::{PredictiveGains, PredictiveLaw};
pub use seed::SeedLaw;
pub use slot::{Slot, SlotError, SlotPoint};

/// What a Supervisor knows at one tick (on [`crate::real::Lanes`]: four episodes' worth,
/// at one instant and in one topology).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation<R = f64> {
    pub follower_x: R,
    pub follower_z: R,
    /// Compass heading, degrees clockwise from +z.
    pub follower_heading_deg: R,
    /// From successive GPS fixes, units/s.
    pub follower_speed: R,
    pub leader_x: R,
    pub leader_z: R,
    /// The leader's heading as the board has it (for the Leader: derived from its motion).
    pub leader_heading_deg: R,
    pub leader_speed: R,
    /// How old the leader's pose is, s.
    pub leader_age_s: f64,
    /// Simulated time of this tick, s.
    pub now_s: f64,
    /// The leader followed is itself a follower: its pose carries a compass heading and a
    /// per-tick speed, rather than the head Leader's 4 Hz GPS.
    pub leader_is_follower: bool,
    /// The acceleration the leader's own controller last asked for (0 when unknown).
    pub leader_intent_accel: R,
    /// Where to steer, when not at the leader: a follower in a slot steers toward a point
    /// of its slot's path a little ahead (`control::slot`); `None` steers at the leader.
    pub steer: Option<(R, R)>,
}

/// What the board carries of one rover, as a law reads it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Seen<R = f64> {
    pub x: R,
    pub z: R,
    pub heading_deg: R,
    pub speed: R,
    pub intent_accel: R,
}

impl<R: crate::real::Real> Observation<R> {
    /// A follower's observation from its own sample and its leader's, as the Supervisor
    /// and the tuner's episodes both build it.
    pub fn of(
        own: Seen<R>,
        leader: Seen<R>,
        leader_age_s: f64,
        now_s: f64,
        leader_is_follower: bool,
    ) -> Self {
        Observation {
            follower_x: own.x,
            follower_z: own.z,
            follower_heading_deg: own.heading_deg,
            follower_speed: own.speed,
            leader_x: leader.x,
            leader_z: leader.z,
            leader_heading_deg: leader.heading_deg,
            leader_speed: leader.speed,
            leader_age_s,
            now_s,
            leader_is_follower,
            leader_intent_accel: leader.intent_accel,
            steer: None,
        }
    }
}

/// What a follower's wheels are told in one tick: wheel powers for `setLRPower`, integers
/// in [-100, 100], or, when `brake` is set, SimGen's `break(x)` (power off, brake with
/// strength x in 0..=100; `break(0)` releases a brake) instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    pub left: i32,
    pub right: i32,
    /// `Some(x)`: send `break(x)` rather than the powers (which are then 0).
    pub brake: Option<i32>,
}

impl Command {
    pub const STOP: Command = Command::power(0, 0);

    /// Wheel powers, no brake.
    pub const fn power(left: i32, right: i32) -> Command {
        Command {
            left,
            right,
            brake: None,
        }
    }
}

/// What a law over lanes tells the wheels: integral powers in [-100, 100], and a brake
/// strength, as [`Command`] has them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Powers<R> {
    pub left: R,
    pub right: R,
    /// [`NO_BRAKE`]: `setLRPower`; 0..=100: `break(x)`, the powers then being 0.
    pub brake: R,
}

/// [`Powers::brake`] when the powers are sent, not a brake.
pub const NO_BRAKE: f64 = -1.0;

impl<R: crate::real::Real> Powers<R> {
    /// The brake strength as the simulator's wheels take it: 0 when not braking.
    pub fn brake_strength(&self) -> R {
        self.brake.max(R::splat(0.0))
    }
}

impl Powers<f64> {
    pub fn command(self) -> Command {
        // Integral and within +-100 already (see `power_of`).
        Command {
            left: self.left as i32,
            right: self.right as i32,
            brake: (self.brake >= 0.0).then_some(self.brake as i32),
        }
    }
}

/// [`to_power`] on lanes, kept as a number.
fn power_of<R: crate::real::Real>(x: R) -> R {
    let p = x.clamp(R::splat(-100.0), R::splat(100.0)).round_ties_even();
    R::select(x.is_nan(), R::splat(0.0), p)
}

/// What a law over lanes decides in one step.
#[derive(Debug, Clone, Copy)]
pub struct LawOutput<R> {
    pub powers: Powers<R>,
    pub diag: Diagnostics<R>,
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
pub struct Diagnostics<R = f64> {
    /// Leader position in the follower's frame: x to the right, z forward.
    pub leader_follower_x: R,
    pub leader_follower_z: R,
    /// Angle of the leader in the follower's frame, radians, clockwise positive, in (-pi, pi].
    pub theta_rad: R,
    pub distance: R,
    /// distance - optimal.
    pub linear_error: R,
    pub v_without_angle: R,
    pub v: R,
    pub omega: R,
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
            Controller::Predictive(law) => {
                let out = law.step(obs);
                Output {
                    command: out.powers.command(),
                    diag: out.diag,
                }
            }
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

    /// The speed published on the board for the rover behind: the law's own estimate
    /// where it has one, else `measured` (the speed over the last tick's fixes).
    pub fn published_speed(&self, measured: f64) -> f64 {
        match self {
            Controller::Seed(_) => measured,
            Controller::Predictive(law) => law.published_speed(measured),
        }
    }

    /// The safety filter sent `sent` instead of this tick's command: the law's integrals
    /// stay as they were before the tick (no wind-up while it is overridden) and its model
    /// of the powers in effect takes the ones really sent.
    pub fn overridden(&mut self, sent: Command) {
        match self {
            Controller::Seed(law) => law.overridden(),
            Controller::Predictive(law) => law.overridden(
                Powers {
                    left: f64::from(sent.left),
                    right: f64::from(sent.right),
                    brake: NO_BRAKE,
                },
                true,
            ),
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
