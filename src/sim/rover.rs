//! The follower rover's dynamics: differential drive with Unity's heavy momentum and dead time.
use std::collections::VecDeque;

/// Every constant of the rover model, in one place so calibration can replace them.
///
/// Speed: the mean wheel power p sets a steady speed `top_speed * (|p| / 100)^speed_exponent`
/// (zero inside the dead band); the speed follows it with a first-order lag, time constant
/// `tau_up_s` while speeding up and `tau_down_s` while slowing down, its rate of change
/// capped at `max_accel` and `max_decel`. Yaw: the power difference d = left - right sets a
/// target yaw rate `limit * tanh(gain * d / limit)`, where the gain varies linearly with speed
/// and the limit goes from `spin_yaw_dps` at rest to `max_yaw_dps` at `yaw_blend_speed`; the
/// yaw rate follows the target with lag `yaw_tau_s`. Every command waits `dead_time_s`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RoverParams {
    /// Steady speed at full power, units/s.
    pub top_speed: f64,
    /// Exponent of the steady-speed curve in power.
    pub speed_exponent: f64,
    /// Mean power (of 100) below which the wheels do not drive.
    pub power_deadband: f64,
    /// Lag time constant while speeding up, s.
    pub tau_up_s: f64,
    /// Lag time constant while slowing down, s.
    pub tau_down_s: f64,
    /// Largest rate of speeding up, units/s^2.
    pub max_accel: f64,
    /// Largest rate of slowing down (without `break`), units/s^2.
    pub max_decel: f64,
    /// Yaw rate per unit of (left - right) power at rest, deg/s.
    pub yaw_gain_dps: f64,
    /// Relative change of that gain per unit/s of speed, s/unit.
    pub yaw_gain_per_speed: f64,
    /// Largest yaw rate while moving, deg/s.
    pub max_yaw_dps: f64,
    /// Largest yaw rate when spinning in place, deg/s.
    pub spin_yaw_dps: f64,
    /// Speed from which the moving yaw limit applies in full, units/s.
    pub yaw_blend_speed: f64,
    /// Lag time constant of the yaw rate, s.
    pub yaw_tau_s: f64,
    /// Time between a command arriving and the wheels responding, s.
    pub dead_time_s: f64,
    /// Deceleration of `break(100)`, units/s^2 (scaled by the argument).
    pub brake_decel: f64,
}

impl RoverParams {
    /// Fitted to `../shared/unity-records/master` by `convoy calibrate --fit`; the figures
    /// they achieve are in `docs/calibration.md`.
    pub const UNITY: RoverParams = RoverParams {
        top_speed: 4.1756,
        speed_exponent: 0.3653,
        power_deadband: 7.8937,
        tau_up_s: 4.2031,
        tau_down_s: 5.4914,
        max_accel: 1.5990,
        max_decel: 0.4308,
        yaw_gain_dps: 0.1126,
        yaw_gain_per_speed: -0.0812,
        max_yaw_dps: 62.8333,
        spin_yaw_dps: 4.7570,
        yaw_blend_speed: 1.0,
        yaw_tau_s: 0.2154,
        dead_time_s: 0.14,
        brake_decel: 2.0,
    };

    /// Where `convoy calibrate --fit` starts: the first estimates of
    /// `../shared/unity-records/README.md` (and the foundation's model), so that rerunning
    /// the fit reproduces `UNITY`.
    pub const FIRST_GUESS: RoverParams = RoverParams {
        top_speed: 4.4,
        speed_exponent: 0.5,
        power_deadband: 0.0,
        tau_up_s: 4.5,
        tau_down_s: 7.0,
        max_accel: 1.0,
        max_decel: 1.0,
        yaw_gain_dps: 0.12,
        yaw_gain_per_speed: -0.15,
        max_yaw_dps: 12.0,
        spin_yaw_dps: 7.0,
        yaw_blend_speed: 1.0,
        yaw_tau_s: 0.1,
        dead_time_s: 0.1,
        brake_decel: 2.0,
    };

    /// Every constant by name, in declaration order (for reports and `calibrate --fit`).
    pub fn fields(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("top_speed", self.top_speed),
            ("speed_exponent", self.speed_exponent),
            ("power_deadband", self.power_deadband),
            ("tau_up_s", self.tau_up_s),
            ("tau_down_s", self.tau_down_s),
            ("max_accel", self.max_accel),
            ("max_decel", self.max_decel),
            ("yaw_gain_dps", self.yaw_gain_dps),
            ("yaw_gain_per_speed", self.yaw_gain_per_speed),
            ("max_yaw_dps", self.max_yaw_dps),
            ("spin_yaw_dps", self.spin_yaw_dps),
            ("yaw_blend_speed", self.yaw_blend_speed),
            ("yaw_tau_s", self.yaw_tau_s),
            ("dead_time_s", self.dead_time_s),
            ("brake_decel", self.brake_decel),
        ]
    }

    /// Steady speed at mean wheel power p (signed), units/s.
    pub fn steady_speed(&self, power: f64) -> f64 {
        let a = power.abs();
        if a <= self.power_deadband {
            return 0.0;
        }
        let frac = ((a - self.power_deadband) / (100.0 - self.power_deadband)).min(1.0);
        power.signum() * self.top_speed * pow(frac, self.speed_exponent)
    }

    /// Target yaw rate for a power difference at a speed, deg/s.
    pub fn target_yaw_dps(&self, diff: f64, speed: f64) -> f64 {
        let v = speed.abs();
        let moving = (v / self.yaw_blend_speed).min(1.0);
        let limit = self.spin_yaw_dps + (self.max_yaw_dps - self.spin_yaw_dps) * moving;
        let gain = self.yaw_gain_dps * (1.0 + self.yaw_gain_per_speed * v).max(0.0);
        if limit <= 0.0 || diff == 0.0 {
            return 0.0;
        }
        limit * tanh(gain * diff / limit)
    }

    /// [`RoverParams::target_yaw_dps`] for a fixed power difference, with what does not
    /// depend on the speed worked out once: a step then costs no division.
    fn yaw_response(&self, diff: f64) -> YawResponse {
        YawResponse {
            diff,
            per_limit: if self.max_yaw_dps > 0.0 {
                self.yaw_gain_dps * diff / self.max_yaw_dps
            } else {
                0.0
            },
        }
    }
}

/// The yaw target of one power difference (see [`RoverParams::yaw_response`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct YawResponse {
    diff: f64,
    /// `yaw_gain * diff / max_yaw`: the tanh argument at full speed, before the speed term.
    per_limit: f64,
}

impl YawResponse {
    /// The target at `speed` for the constants `p` it was worked out from.
    fn target_dps(&self, p: &RoverParams, speed: f64) -> f64 {
        let v = speed.abs();
        if v < p.yaw_blend_speed || self.diff == 0.0 || p.max_yaw_dps <= 0.0 {
            // Blending toward the spin limit: the general formula.
            return p.target_yaw_dps(self.diff, speed);
        }
        let slope = (1.0 + p.yaw_gain_per_speed * v).max(0.0);
        p.max_yaw_dps * tanh(self.per_limit * slope)
    }
}

/// Kinematic state of a rover on the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoverState {
    pub x: f64,
    pub z: f64,
    /// Compass heading, degrees clockwise from +z, in [0, 360).
    pub heading_deg: f64,
    /// Signed speed along the heading, units/s.
    pub speed: f64,
    pub yaw_rate_dps: f64,
}

/// Wheel powers in effect after the dead time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wheels {
    pub left: f64,
    pub right: f64,
    /// `break` strength 0..100, cleared by the next power command.
    pub brake: f64,
}

/// Steps between exact `sin_cos` evaluations of a heading carried by small rotations.
const HEADING_RESYNC_STEPS: u32 = 50;

/// Largest turn in one step, radians, that a small rotation carries (beyond it: `sin_cos`).
const SMALL_TURN_RAD: f64 = 0.05;

/// The sine and cosine of a heading, carried from step to step by the rotation of that
/// step (a few multiplications) instead of a `sin_cos` per step, which was the costliest
/// part of a physics step. Evaluated exactly every [`HEADING_RESYNC_STEPS`] steps, after a
/// large turn, and whenever the heading was set from outside, so the carried values never
/// drift more than about 1e-14 from the exact ones.
#[derive(Debug, Clone, Copy)]
pub struct HeadingTrig {
    /// The heading, degrees, that `sin` and `cos` belong to (NaN: none yet).
    for_deg: f64,
    sin: f64,
    cos: f64,
    carried: u32,
}

impl Default for HeadingTrig {
    fn default() -> Self {
        Self {
            for_deg: f64::NAN,
            sin: 0.0,
            cos: 1.0,
            carried: 0,
        }
    }
}

impl HeadingTrig {
    /// Turns `heading_deg` by `delta_deg`, wrapped into [0, 360), and returns the sine and
    /// cosine of the new heading.
    pub fn turn(&mut self, heading_deg: &mut f64, delta_deg: f64) -> (f64, f64) {
        let known = self.for_deg == *heading_deg;
        let mut h = *heading_deg + delta_deg;
        if !(0.0..360.0).contains(&h) {
            h = h.rem_euclid(360.0);
        }
        *heading_deg = h;
        let d = delta_deg.to_radians();
        if known && self.carried < HEADING_RESYNC_STEPS && d.abs() <= SMALL_TURN_RAD {
            // Taylor series to d^7 (sin) and d^8 (cos): exact to double precision here.
            // Multiplications by reciprocals, not divisions: a division costs ten of them.
            const S3: f64 = 1.0 / 6.0;
            const S5: f64 = 1.0 / 120.0;
            const S7: f64 = 1.0 / 5040.0;
            const C4: f64 = 1.0 / 24.0;
            const C6: f64 = 1.0 / 720.0;
            const C8: f64 = 1.0 / 40320.0;
            let d2 = d * d;
            let sd = d * (1.0 - d2 * (S3 - d2 * (S5 - d2 * S7)));
            let cd = 1.0 - d2 * (0.5 - d2 * (C4 - d2 * (C6 - d2 * C8)));
            let (s, c) = (self.sin, self.cos);
            self.sin = s * cd + c * sd;
            self.cos = c * cd - s * sd;
            self.carried += 1;
        } else {
            (self.sin, self.cos) = h.to_radians().sin_cos();
            self.carried = 0;
        }
        self.for_deg = h;
        (self.sin, self.cos)
    }
}

/// The lag factors `1 - exp(-dt / tau)` of one step, cached: two `exp` per step were the
/// next costliest part of it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LagFactors {
    dt: f64,
    up: f64,
    down: f64,
    yaw: f64,
}

impl LagFactors {
    fn new(p: &RoverParams, dt: f64) -> Self {
        let f = |tau: f64| 1.0 - (-dt / tau).exp();
        Self {
            dt,
            up: f(p.tau_up_s),
            down: f(p.tau_down_s),
            yaw: f(p.yaw_tau_s),
        }
    }
}

/// A differential-drive rover: commands wait out the dead time, then drive the dynamics.
#[derive(Debug, Clone)]
pub struct DiffDrive {
    /// Private so that the caches below stay true to it.
    params: RoverParams,
    pub state: RoverState,
    pub wheels: Wheels,
    /// Commands in arrival order with the simulated time they take effect.
    pending: VecDeque<(f64, Wheels)>,
    /// Steady speed of `wheels`, cached because the power curve costs a `powf`.
    target_speed: f64,
    /// The wheels `target_speed` was computed for.
    target_for: Wheels,
    lag: Option<LagFactors>,
    yaw: Option<YawResponse>,
    trig: HeadingTrig,
}

impl DiffDrive {
    pub fn new(params: RoverParams, state: RoverState) -> Self {
        Self {
            params,
            state,
            wheels: Wheels::default(),
            pending: VecDeque::new(),
            target_speed: 0.0,
            target_for: Wheels::default(),
            lag: None,
            yaw: None,
            trig: HeadingTrig::default(),
        }
    }

    /// Moves the rover as the Leader's drive asks: `speed` along the heading, turning at
    /// `turn_rate_dps`, for `dt` seconds (no dynamics, no wheels).
    pub fn drive_kinematic(&mut self, speed: f64, turn_rate_dps: f64, dt: f64) {
        let s = &mut self.state;
        s.speed = speed;
        s.yaw_rate_dps = turn_rate_dps;
        let (sin, cos) = self.trig.turn(&mut s.heading_deg, turn_rate_dps * dt);
        s.x += speed * sin * dt;
        s.z += speed * cos * dt;
    }

    /// Queues wheel powers (clamped to [-100, 100]) that arrived at simulated time `now_s`.
    pub fn command(&mut self, now_s: f64, wheels: Wheels) {
        let w = Wheels {
            left: clamp_power(wheels.left),
            right: clamp_power(wheels.right),
            brake: wheels.brake.clamp(0.0, 100.0),
        };
        let due = now_s + self.params.dead_time_s;
        // Commands of the same instant take effect together, so only the last counts: a
        // client that floods commands between two steps queues one entry, not all of them.
        match self.pending.back_mut() {
            Some(last) if last.0 == due => last.1 = w,
            _ => self.pending.push_back((due, w)),
        }
    }

    /// The constants this rover runs on.
    pub fn params(&self) -> &RoverParams {
        &self.params
    }

    /// The powers last commanded, including any not yet in effect.
    pub fn last_commanded(&self) -> Wheels {
        self.pending.back().map(|(_, w)| *w).unwrap_or(self.wheels)
    }

    /// Steady speed at equal power p.
    pub fn steady_speed(&self, power: f64) -> f64 {
        self.params.steady_speed(power)
    }

    /// Advances the rover from `now_s` by `dt` seconds.
    pub fn step(&mut self, now_s: f64, dt: f64) {
        while let Some(&(t, w)) = self.pending.front() {
            if t > now_s + 1e-9 {
                break;
            }
            self.wheels = w;
            self.pending.pop_front();
        }
        if self.wheels != self.target_for {
            self.target_for = self.wheels;
            self.target_speed = self
                .params
                .steady_speed((self.wheels.left + self.wheels.right) / 2.0);
        }
        let p = &self.params;
        let lag = match self.lag {
            Some(l) if l.dt == dt => l,
            _ => *self.lag.insert(LagFactors::new(p, dt)),
        };
        let s = &mut self.state;
        let target = self.target_speed;
        let speeding_up = target.abs() > s.speed.abs() && target * s.speed >= 0.0;
        let (k, cap) = if speeding_up {
            (lag.up, p.max_accel)
        } else {
            (lag.down, p.max_decel)
        };
        let dv = (target - s.speed) * k;
        let cap = cap * dt;
        s.speed += dv.clamp(-cap, cap);
        if self.wheels.brake > 0.0 {
            let dv = p.brake_decel * self.wheels.brake / 100.0 * dt;
            s.speed = if s.speed.abs() <= dv {
                0.0
            } else {
                s.speed - dv * s.speed.signum()
            };
        }
        let diff = self.wheels.left - self.wheels.right;
        let yaw = match self.yaw {
            Some(y) if y.diff == diff => y,
            _ => *self.yaw.insert(p.yaw_response(diff)),
        };
        let yaw_target = yaw.target_dps(p, s.speed);
        s.yaw_rate_dps += (yaw_target - s.yaw_rate_dps) * lag.yaw;
        let (sin, cos) = self.trig.turn(&mut s.heading_deg, s.yaw_rate_dps * dt);
        s.x += s.speed * sin * dt;
        s.z += s.speed * cos * dt;
    }
}

/// `x^e` for x in (0, 1] through `ln` and `exp`: about two thirds of the library's `powf`
/// (13 against 21 ns here), and within a few 1e-16 of it.
pub fn pow(x: f64, e: f64) -> f64 {
    (e * x.ln()).exp()
}

/// tanh through one `exp`: the library's `tanh` (through `expm1`) was a sixth of a step.
/// Agrees with it to about 1e-15 absolute, which is all the model asks.
fn tanh(x: f64) -> f64 {
    let a = x.abs();
    if a > 19.0 {
        return x.signum();
    }
    // On |x|, signed after: exactly odd, as the library's.
    let e = (2.0 * a).exp();
    (1.0 - 2.0 / (e + 1.0)).copysign(x)
}

fn clamp_power(p: f64) -> f64 {
    if p.is_finite() {
        p.clamp(-100.0, 100.0)
    } else {
        0.0
    }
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
    fn tanh_through_exp_agrees_with_the_library() {
        for k in -4000..=4000 {
            let x = f64::from(k) / 100.0;
            assert!((tanh(x) - x.tanh()).abs() < 1e-15, "{x}");
        }
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(-1e300), -1.0);
    }

    #[test]
    fn cached_yaw_response_is_the_formula() {
        let p = RoverParams::UNITY;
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
    fn fast_pow_agrees_with_powf() {
        for k in 1..=1000 {
            let x = f64::from(k) / 1000.0;
            for e in [0.3653, 0.5, 1.0 / 0.3653, 2.0] {
                assert!((pow(x, e) - x.powf(e)).abs() < 1e-14 * x.powf(e).max(1e-300));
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
        assert_eq!(r.wheels.left, 99.0);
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
