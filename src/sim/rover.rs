//! The follower rover's dynamics: differential drive with Unity's heavy momentum and dead time.
use std::collections::VecDeque;

use crate::plant::{ParamLanes, RoverParams, YawResponse};
use crate::real::{Mask, Real};

/// Kinematic state of a rover on the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoverState<R = f64> {
    pub x: R,
    pub z: R,
    /// Compass heading, degrees clockwise from +z, in [0, 360).
    pub heading_deg: R,
    /// Signed speed along the heading, units/s.
    pub speed: R,
    pub yaw_rate_dps: R,
}

impl<R: Real> RoverState<R> {
    /// Lane i from `states[i]`.
    pub fn lanes(states: &[RoverState]) -> Self {
        let at = |i: usize| &states[i.min(states.len() - 1)];
        Self {
            x: R::from_fn(|i| at(i).x),
            z: R::from_fn(|i| at(i).z),
            heading_deg: R::from_fn(|i| at(i).heading_deg),
            speed: R::from_fn(|i| at(i).speed),
            yaw_rate_dps: R::from_fn(|i| at(i).yaw_rate_dps),
        }
    }

    /// Lane i alone.
    pub fn lane(&self, i: usize) -> RoverState {
        RoverState {
            x: self.x.lane(i),
            z: self.z.lane(i),
            heading_deg: self.heading_deg.lane(i),
            speed: self.speed.lane(i),
            yaw_rate_dps: self.yaw_rate_dps.lane(i),
        }
    }
}

/// Wheel powers in effect after the dead time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wheels<R = f64> {
    pub left: R,
    pub right: R,
    /// `break` strength 0..100, cleared by the next power command.
    pub brake: R,
}

/// Steps between exact `sin_cos` evaluations of a heading carried by small rotations.
const HEADING_RESYNC_STEPS: f64 = 50.0;

/// Largest turn in one step, radians, that a small rotation carries (beyond it: `sin_cos`).
const SMALL_TURN_RAD: f64 = 0.05;

/// The sine and cosine of a heading, carried from step to step by the rotation of that
/// step (a few multiplications) instead of a `sin_cos` per step, which was the costliest
/// part of a physics step. Evaluated exactly every [`HEADING_RESYNC_STEPS`] steps, after a
/// large turn, and whenever the heading was set from outside, so the carried values never
/// drift more than about 1e-14 from the exact ones. Each lane decides for itself.
#[derive(Debug, Clone, Copy)]
pub struct HeadingTrig<R: Real = f64> {
    /// The heading, degrees, that `sin` and `cos` belong to (NaN: none yet).
    for_deg: R,
    sin: R,
    cos: R,
    /// Steps carried since the last exact evaluation.
    carried: R,
    /// The last step's turn, radians, and its sine and cosine.
    rotation: (R, R, R),
}

impl<R: Real> Default for HeadingTrig<R> {
    fn default() -> Self {
        Self {
            for_deg: R::splat(f64::NAN),
            sin: R::splat(0.0),
            cos: R::splat(1.0),
            carried: R::splat(0.0),
            rotation: (R::splat(0.0), R::splat(0.0), R::splat(1.0)),
        }
    }
}

impl<R: Real> HeadingTrig<R> {
    /// Turns `heading_deg` by `delta_deg`, wrapped into [0, 360), and returns the sine and
    /// cosine of the new heading.
    #[inline(always)]
    pub fn turn(&mut self, heading_deg: &mut R, delta_deg: R) -> (R, R) {
        let zero = R::splat(0.0);
        let known = self.for_deg.eq(*heading_deg);
        let h = (*heading_deg + delta_deg).wrap_degrees();
        *heading_deg = h;
        let d = delta_deg.to_radians();
        let carry = known
            & self.carried.lt(R::splat(HEADING_RESYNC_STEPS))
            & d.abs().le(R::splat(SMALL_TURN_RAD));
        let c = |v: f64| R::splat(v);
        // The Leader turns at one rate for seconds at a time: its rotation is reused.
        if !d.eq(self.rotation.0).all() {
            // Taylor series to d^7 (sin) and d^8 (cos): exact to double precision here.
            // Multiplications by reciprocals, not divisions: a division costs ten of them.
            let d2 = d * d;
            let sd =
                d * (c(1.0) - d2 * (c(1.0 / 6.0) - d2 * (c(1.0 / 120.0) - d2 * c(1.0 / 5040.0))));
            let cd = c(1.0)
                - d2 * (c(0.5)
                    - d2 * (c(1.0 / 24.0) - d2 * (c(1.0 / 720.0) - d2 * c(1.0 / 40320.0))));
            self.rotation = (d, sd, cd);
        }
        let (_, sd, cd) = self.rotation;
        let (s, co) = (self.sin, self.cos);
        let (mut sin, mut cos) = (s * cd + co * sd, co * cd - s * sd);
        if !carry.all() {
            let (es, ec) = h.to_radians().sin_cos();
            sin = R::select(carry, sin, es);
            cos = R::select(carry, cos, ec);
        }
        self.sin = sin;
        self.cos = cos;
        self.carried = R::select(carry, self.carried + c(1.0), zero);
        self.for_deg = h;
        (sin, cos)
    }
}

/// The lag factors `1 - exp(-dt / tau)` of one step, cached: two `exp` per step were the
/// next costliest part of it.
#[derive(Debug, Clone, Copy)]
struct LagFactors<R: Real> {
    dt: f64,
    up: R,
    down: R,
    yaw: R,
}

impl<R: Real> LagFactors<R> {
    fn new(p: &ParamLanes<R>, dt: f64) -> Self {
        let f = |tau: R| R::splat(1.0) - (-R::splat(dt) / tau).exp();
        Self {
            dt,
            up: f(p.tau_up_s),
            down: f(p.tau_down_s),
            yaw: f(p.yaw_tau_s),
        }
    }
}

/// A differential-drive rover: commands wait out the dead time, then drive the dynamics.
/// On [`crate::real::Lanes`] it is four rovers, one per episode, commanded at the same
/// instants.
#[derive(Debug, Clone)]
pub struct DiffDrive<R: Real = f64> {
    /// Private so that the caches below stay true to them.
    lanes: ParamLanes<R>,
    dead_time_s: R,
    pub state: RoverState<R>,
    /// The wheels in effect (read-only outside: the caches follow the commands).
    wheels: Wheels<R>,
    /// Commands in arrival order: when they arrived, and when they take effect in each lane
    /// (lanes may have dead times of their own).
    pending: VecDeque<(f64, R, Wheels<R>)>,
    /// `wheels` changed since the caches below were worked out from them.
    dirty: bool,
    /// Steady speed of `wheels`, cached because the power curve costs a `ln` and an `exp`.
    target_speed: R,
    /// Some lane brakes.
    braking: bool,
    yaw: YawResponse<R>,
    lag: Option<LagFactors<R>>,
    trig: HeadingTrig<R>,
    /// The ground's friction under the rover (`[[terrain]]`), scaling its top speed and
    /// accelerations; `None` on ordinary ground everywhere, which leaves the step as it was.
    grip: Option<R>,
}

impl DiffDrive {
    pub fn new(params: RoverParams, state: RoverState) -> Self {
        Self::with_lanes(&[params], state)
    }
}

impl<R: Real> DiffDrive<R> {
    /// A rover per lane, lane i on `params[i]` (the last one repeated if there are fewer).
    pub fn with_lanes(params: &[RoverParams], state: RoverState<R>) -> Self {
        let zero = R::splat(0.0);
        let none = Wheels {
            left: zero,
            right: zero,
            brake: zero,
        };
        Self {
            lanes: ParamLanes::new(params),
            dead_time_s: R::from_fn(|i| params[i.min(params.len() - 1)].dead_time_s),
            state,
            wheels: none,
            pending: VecDeque::new(),
            dirty: true,
            target_speed: zero,
            braking: false,
            yaw: YawResponse {
                diff: zero,
                per_limit: zero,
            },
            lag: None,
            trig: HeadingTrig::default(),
            grip: None,
        }
    }

    /// Moves the rover as the Leader's drive asks: `speed` along the heading, turning at
    /// `turn_rate_dps`, for `dt` seconds (no dynamics, no wheels).
    #[inline(always)]
    pub fn drive_kinematic(&mut self, speed: R, turn_rate_dps: R, dt: f64) {
        let dt = R::splat(dt);
        let s = &mut self.state;
        s.speed = speed;
        s.yaw_rate_dps = turn_rate_dps;
        let (sin, cos) = self.trig.turn(&mut s.heading_deg, turn_rate_dps * dt);
        s.x += speed * sin * dt;
        s.z += speed * cos * dt;
    }

    /// The ground's friction under the rover from now on, in (0, 1] (1: ordinary ground).
    pub fn set_grip(&mut self, grip: R) {
        self.grip = Some(grip);
    }

    /// Queues wheel powers (clamped to [-100, 100]) that arrived at simulated time `now_s`.
    pub fn command(&mut self, now_s: f64, wheels: Wheels<R>) {
        let w = Wheels {
            left: clamp_power(wheels.left),
            right: clamp_power(wheels.right),
            brake: wheels.brake.clamp(R::splat(0.0), R::splat(100.0)),
        };
        // Commands of the same instant take effect together, so only the last counts: a
        // client that floods commands between two steps queues one entry, not all of them.
        match self.pending.back_mut() {
            Some(last) if last.0 == now_s => last.2 = w,
            _ => {
                let due = R::splat(now_s) + self.dead_time_s;
                self.pending.push_back((now_s, due, w));
            }
        }
    }

    /// The wheel powers in effect now.
    pub fn wheels(&self) -> Wheels<R> {
        self.wheels
    }

    /// The powers last commanded, including any not yet in effect.
    pub fn last_commanded(&self) -> Wheels<R> {
        self.pending
            .back()
            .map(|(_, _, w)| *w)
            .unwrap_or(self.wheels)
    }

    /// Advances the rover from `now_s` by `dt` seconds.
    #[inline(always)]
    pub fn step(&mut self, now_s: f64, dt: f64) {
        // Each lane takes, in order, the commands due by now; a command leaves the queue
        // once every lane has taken it.
        let now = R::splat(now_s + 1e-9);
        let mut taken = 0;
        for (k, &(_, due, w)) in self.pending.iter().enumerate() {
            let m = due.le(now);
            if !m.any() {
                break;
            }
            self.wheels = Wheels {
                left: R::select(m, w.left, self.wheels.left),
                right: R::select(m, w.right, self.wheels.right),
                brake: R::select(m, w.brake, self.wheels.brake),
            };
            self.dirty = true;
            if m.all() && taken == k {
                taken = k + 1;
            }
        }
        self.pending.drain(..taken);
        let p = &self.lanes;
        let zero = R::splat(0.0);
        if self.dirty {
            let w = self.wheels;
            self.target_speed = p.steady_speed((w.left + w.right) / R::splat(2.0));
            self.braking = w.brake.gt(zero).any();
            self.yaw = p.yaw_response(w.left - w.right);
            self.dirty = false;
        }
        let lag = match self.lag {
            Some(l) if l.dt == dt => l,
            _ => *self.lag.insert(LagFactors::new(p, dt)),
        };
        let dt_r = R::splat(dt);
        let s = &mut self.state;
        let mut target = self.target_speed;
        if let Some(g) = self.grip {
            target *= g;
        }
        let speeding_up = target.abs().gt(s.speed.abs()) & (target * s.speed).ge(zero);
        let k = R::select(speeding_up, lag.up, lag.down);
        let mut cap = R::select(speeding_up, p.max_accel, p.max_decel) * dt_r;
        if let Some(g) = self.grip {
            cap *= g;
        }
        let dv = (target - s.speed) * k;
        s.speed += dv.clamp(-cap, cap);
        if self.braking {
            let braking = self.wheels.brake.gt(zero);
            let mut dv = p.brake_decel * self.wheels.brake / R::splat(100.0) * dt_r;
            if let Some(g) = self.grip {
                dv *= g;
            }
            let braked = R::select(s.speed.abs().le(dv), zero, s.speed - dv * s.speed.signum());
            s.speed = R::select(braking, braked, s.speed);
        }
        let yaw_target = self.yaw.target_dps(p, s.speed);
        s.yaw_rate_dps += (yaw_target - s.yaw_rate_dps) * lag.yaw;
        let (sin, cos) = self.trig.turn(&mut s.heading_deg, s.yaw_rate_dps * dt_r);
        s.x += s.speed * sin * dt_r;
        s.z += s.speed * cos * dt_r;
    }
}

/// Clamped to [-100, 100]; a power that is not finite is 0.
fn clamp_power<R: Real>(p: R) -> R {
    let finite = p.is_finite();
    R::select(
        finite,
        p.clamp(R::splat(-100.0), R::splat(100.0)),
        R::splat(0.0),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rover: &mut DiffDrive, from: f64, seconds: f64) -> f64 {
        let steps = (seconds / 0.02).round() as usize;
        let mut t = from;
        for _ in 0..steps {
            rover.step(t, 0.02);
            t += 0.02;
        }
        t
    }

    fn command(r: &mut DiffDrive, t: f64, left: f64, right: f64) {
        r.command(
            t,
            Wheels {
                left,
                right,
                brake: 0.0,
            },
        );
    }

    #[test]
    fn steady_speed_follows_the_power_curve() {
        let p = RoverParams::UNITY;
        let mut r = DiffDrive::new(p, RoverState::default());
        command(&mut r, 0.0, 50.0, 50.0);
        run(&mut r, 0.0, 60.0);
        let expect = p.top_speed
            * ((50.0 - p.power_deadband) / (100.0 - p.power_deadband)).powf(p.speed_exponent);
        assert!((r.state.speed - expect).abs() < 0.01, "{:?}", r.state);
        assert!(r.state.heading_deg.abs() < 1e-9);
        assert!(r.state.z > 100.0);
        // The curve is monotonic, full power gives top speed, the dead band gives nothing.
        assert!((p.steady_speed(100.0) - p.top_speed).abs() < 1e-12);
        assert_eq!(p.steady_speed(p.power_deadband * 0.9), 0.0);
        assert!(p.steady_speed(30.0) < p.steady_speed(60.0));
        assert!((p.steady_speed(-60.0) + p.steady_speed(60.0)).abs() < 1e-12);
    }

    #[test]
    fn heavy_momentum_from_rest_is_a_first_order_lag_after_the_dead_time() {
        let p = RoverParams::UNITY;
        let mut r = DiffDrive::new(p, RoverState::default());
        command(&mut r, 0.0, 100.0, 100.0);
        run(&mut r, 0.0, 1.0);
        // v(t) = v_top (1 - exp(-(t - dead) / tau_up)), unless the acceleration cap bites.
        let lag = p.top_speed * (1.0 - (-(1.0 - p.dead_time_s) / p.tau_up_s).exp());
        let capped = p.max_accel * (1.0 - p.dead_time_s);
        let expect = lag.min(capped);
        assert!(
            (r.state.speed - expect).abs() < 0.03 * expect,
            "{} vs {expect}",
            r.state.speed
        );
        // The records: heavy momentum, well under half the top speed after a second.
        assert!(r.state.speed < 0.3 * p.top_speed, "{}", r.state.speed);
    }

    #[test]
    fn cutting_power_loses_little_speed_in_a_second() {
        let p = RoverParams::UNITY;
        let mut r = DiffDrive::new(
            p,
            RoverState {
                speed: 3.2,
                ..RoverState::default()
            },
        );
        command(&mut r, 0.0, 0.0, 0.0);
        run(&mut r, 0.0, 1.0);
        let lost = 3.2 - r.state.speed;
        // The wheels were already idle, so the cap holds from the start.
        assert!(lost > 0.0 && lost <= p.max_decel + 1e-9, "{lost}");
    }

    #[test]
    fn dead_time_delays_the_response() {
        let p = RoverParams::UNITY;
        let mut r = DiffDrive::new(p, RoverState::default());
        command(&mut r, 0.0, 100.0, 100.0);
        let before = p.dead_time_s - 0.02;
        let t = run(&mut r, 0.0, before);
        assert_eq!(r.state.speed, 0.0);
        run(&mut r, t, 0.06);
        assert!(r.state.speed > 0.0);
    }

    #[test]
    fn left_above_right_turns_clockwise() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        command(&mut r, 0.0, 80.0, 40.0);
        run(&mut r, 0.0, 5.0);
        assert!(
            r.state.heading_deg > 1.0 && r.state.heading_deg < 90.0,
            "{:?}",
            r.state
        );
        assert!(r.state.x > 0.0);
        let mut l = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        command(&mut l, 0.0, 40.0, 80.0);
        run(&mut l, 0.0, 5.0);
        assert!((l.state.heading_deg - (360.0 - r.state.heading_deg)).abs() < 1e-6);
    }

    #[test]
    fn spin_in_place_settles_at_the_spin_rate() {
        let p = RoverParams::UNITY;
        let mut r = DiffDrive::new(p, RoverState::default());
        command(&mut r, 0.0, 100.0, -100.0);
        run(&mut r, 0.0, 2.0);
        // Equal and opposite powers: no speed, and tanh is saturated at d = 200.
        assert_eq!(r.state.speed, 0.0);
        assert!(
            (r.state.yaw_rate_dps - p.spin_yaw_dps).abs() < 0.05,
            "{:?}",
            r.state
        );
    }

    #[test]
    fn yaw_is_linear_in_small_differences() {
        let p = RoverParams::UNITY;
        let small = p.target_yaw_dps(2.0, 2.0);
        let gain = p.yaw_gain_dps * (1.0 + p.yaw_gain_per_speed * 2.0);
        assert!((small - 2.0 * gain).abs() < 1e-3 * small.abs(), "{small}");
        assert!((p.target_yaw_dps(-2.0, 2.0) + small).abs() < 1e-12);
    }

    #[test]
    fn carried_heading_trig_stays_exact() {
        let mut trig = HeadingTrig::default();
        let mut h = 359.0;
        let mut rng = 12345u64;
        for k in 0..20_000 {
            // A cheap deterministic spread of turns, small and large, both ways.
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let delta = if k % 997 == 0 { 700.0 * u } else { 3.0 * u };
            let (s, c) = trig.turn(&mut h, delta);
            assert!((0.0..360.0).contains(&h), "{h}");
            let (es, ec) = h.to_radians().sin_cos();
            assert!(
                (s - es).abs() < 1e-13 && (c - ec).abs() < 1e-13,
                "{k}: {s} {es}"
            );
        }
        // A heading set from outside is picked up at once.
        let mut other = 90.0;
        let (s, _) = trig.turn(&mut other, 0.0);
        assert!((s - 1.0).abs() < 1e-15);
    }

    #[test]
    fn cached_yaw_response_is_the_formula() {
        let p = ParamLanes::splat(&RoverParams::UNITY);
        for diff in [-200.0, -37.0, -1.0, 0.0, 0.5, 12.0, 200.0] {
            let y = p.yaw_response(diff);
            for k in 0..60 {
                let v = f64::from(k) * 0.1 - 1.0;
                let (a, b) = (y.target_dps(&p, v), p.target_yaw_dps(diff, v));
                assert!((a - b).abs() < 1e-12, "{diff} {v}: {a} {b}");
            }
        }
    }

    #[test]
    fn commands_of_one_instant_queue_once() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        for k in 0..10_000 {
            command(&mut r, 0.0, f64::from(k % 100), 50.0);
        }
        command(&mut r, 0.02, 30.0, 30.0);
        assert_eq!(r.pending.len(), 2);
        // The last of the instant is the one in effect after the dead time.
        run(&mut r, 0.0, RoverParams::UNITY.dead_time_s + 0.01);
        assert_eq!(r.wheels().left, 99.0);
    }

    #[test]
    fn non_finite_power_is_ignored() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: f64::NAN,
                right: f64::INFINITY,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 1.0);
        assert!(r.state.x.is_finite() && r.state.speed == 0.0);
    }
}
