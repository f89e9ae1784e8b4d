//! The rover model's constants: what the simulator's dynamics run on and what the
//! predictive law believes of the rover, in one room that both use. Calibration fits them.
use crate::real::{Mask, Real};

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

    /// The 4-follower convoy scene's rovers: fitted by `convoy calibrate --set convoy --fit
    /// --from unity` on that scene's odd-numbered records with `delta_time` <= 0.1, checked
    /// on its even-numbered ones and its `delta_time` 0.25 runs (`docs/calibration.md`).
    /// Slower than the pair scene's rover at every power (about 0.85 x its steady speed),
    /// with a weaker, later answer to the steering that scene's loop reverses every tick
    /// (`max_yaw_dps` ends at its bound: the records do not determine it).
    pub const UNITY_CONVOY: RoverParams = RoverParams {
        top_speed: 3.5783,
        speed_exponent: 0.4873,
        power_deadband: 0.0001,
        tau_up_s: 5.2395,
        tau_down_s: 5.1764,
        max_accel: 2.1566,
        max_decel: 0.3243,
        yaw_gain_dps: 0.0676,
        yaw_gain_per_speed: -0.1400,
        max_yaw_dps: 79.9998,
        spin_yaw_dps: 7.9794,
        yaw_blend_speed: 1.0,
        yaw_tau_s: 0.0988,
        dead_time_s: 0.30,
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
        ParamLanes::splat(self).steady_speed(power)
    }

    /// Target yaw rate for a power difference at a speed, deg/s.
    pub fn target_yaw_dps(&self, diff: f64, speed: f64) -> f64 {
        ParamLanes::splat(self).target_yaw_dps(diff, speed)
    }
}

/// A rover model a config can name (`[simulator] rover`): which Unity scene's rovers our
/// simulator's rovers move like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoverPreset {
    /// The pair scene's rover, [`RoverParams::UNITY`].
    #[default]
    Unity,
    /// The 4-follower convoy scene's rovers, [`RoverParams::UNITY_CONVOY`].
    UnityConvoy,
}

impl RoverPreset {
    pub const ALL: [RoverPreset; 2] = [RoverPreset::Unity, RoverPreset::UnityConvoy];

    /// The name a config or the command line writes.
    pub fn name(self) -> &'static str {
        match self {
            RoverPreset::Unity => "unity",
            RoverPreset::UnityConvoy => "unity-convoy",
        }
    }

    pub fn params(self) -> RoverParams {
        match self {
            RoverPreset::Unity => RoverParams::UNITY,
            RoverPreset::UnityConvoy => RoverParams::UNITY_CONVOY,
        }
    }

    pub fn from_name(name: &str) -> Option<RoverPreset> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The names, for error messages: `"unity" or "unity-convoy"`.
    pub fn names() -> String {
        Self::ALL
            .iter()
            .map(|p| format!("{:?}", p.name()))
            .collect::<Vec<_>>()
            .join(" or ")
    }
}

/// The constants the dynamics use, one per lane (each episode of a batch may run on a
/// perturbed plant of its own).
#[derive(Debug, Clone, Copy)]
pub struct ParamLanes<R: Real = f64> {
    pub(crate) top_speed: R,
    pub(crate) speed_exponent: R,
    pub(crate) power_deadband: R,
    pub(crate) tau_up_s: R,
    pub(crate) tau_down_s: R,
    pub(crate) max_accel: R,
    pub(crate) max_decel: R,
    pub(crate) yaw_gain_dps: R,
    pub(crate) yaw_gain_per_speed: R,
    pub(crate) max_yaw_dps: R,
    pub(crate) spin_yaw_dps: R,
    pub(crate) yaw_blend_speed: R,
    pub(crate) yaw_tau_s: R,
    pub(crate) brake_decel: R,
}

impl<R: Real> ParamLanes<R> {
    /// Lane i from `params[i]` (the last one repeated if there are fewer).
    pub fn new(params: &[RoverParams]) -> Self {
        let at = |i: usize| &params[i.min(params.len() - 1)];
        let f = |g: fn(&RoverParams) -> f64| R::from_fn(|i| g(at(i)));
        Self {
            top_speed: f(|p| p.top_speed),
            speed_exponent: f(|p| p.speed_exponent),
            power_deadband: f(|p| p.power_deadband),
            tau_up_s: f(|p| p.tau_up_s),
            tau_down_s: f(|p| p.tau_down_s),
            max_accel: f(|p| p.max_accel),
            max_decel: f(|p| p.max_decel),
            yaw_gain_dps: f(|p| p.yaw_gain_dps),
            yaw_gain_per_speed: f(|p| p.yaw_gain_per_speed),
            max_yaw_dps: f(|p| p.max_yaw_dps),
            spin_yaw_dps: f(|p| p.spin_yaw_dps),
            yaw_blend_speed: f(|p| p.yaw_blend_speed),
            yaw_tau_s: f(|p| p.yaw_tau_s),
            brake_decel: f(|p| p.brake_decel),
        }
    }

    /// Every lane from `p`.
    pub fn splat(p: &RoverParams) -> Self {
        Self::new(std::slice::from_ref(p))
    }

    /// Steady speed at mean wheel power p (signed), units/s: zero inside the dead band.
    #[inline(always)]
    pub fn steady_speed(&self, power: R) -> R {
        let one = R::splat(1.0);
        let a = power.abs();
        let db = self.power_deadband;
        let frac = ((a - db) / (R::splat(100.0) - db)).min(one);
        let v = power.signum() * self.top_speed * frac.pow(self.speed_exponent);
        R::select(a.le(db), R::splat(0.0), v)
    }

    /// Target yaw rate for a power difference at a speed, deg/s.
    #[inline(always)]
    pub fn target_yaw_dps(&self, diff: R, speed: R) -> R {
        let (zero, one) = (R::splat(0.0), R::splat(1.0));
        let v = speed.abs();
        let moving = (v / self.yaw_blend_speed).min(one);
        let limit = self.spin_yaw_dps + (self.max_yaw_dps - self.spin_yaw_dps) * moving;
        let gain = self.yaw_gain_dps * (one + self.yaw_gain_per_speed * v).max(zero);
        let none = limit.le(zero) | diff.eq(zero);
        R::select(none, zero, limit * (gain * diff / limit).tanh())
    }

    /// [`ParamLanes::target_yaw_dps`] for a fixed power difference, with what does not
    /// depend on the speed worked out once: a step then costs no division.
    pub(crate) fn yaw_response(&self, diff: R) -> YawResponse<R> {
        let zero = R::splat(0.0);
        YawResponse {
            diff,
            per_limit: R::select(
                self.max_yaw_dps.gt(zero),
                self.yaw_gain_dps * diff / self.max_yaw_dps,
                zero,
            ),
        }
    }
}

/// The yaw target of one power difference (see [`ParamLanes::yaw_response`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct YawResponse<R: Real> {
    pub(crate) diff: R,
    /// `yaw_gain * diff / max_yaw`: the tanh argument at full speed, before the speed term.
    pub(crate) per_limit: R,
}

impl<R: Real> YawResponse<R> {
    /// The target at `speed` for the constants `p` it was worked out from.
    #[inline(always)]
    pub(crate) fn target_dps(&self, p: &ParamLanes<R>, speed: R) -> R {
        let (zero, one) = (R::splat(0.0), R::splat(1.0));
        let v = speed.abs();
        let slope = (one + p.yaw_gain_per_speed * v).max(zero);
        let fast = p.max_yaw_dps * (self.per_limit * slope).tanh();
        // Blending toward the spin limit: the general formula.
        let general = v.lt(p.yaw_blend_speed) | self.diff.eq(zero) | p.max_yaw_dps.le(zero);
        if general.any() {
            R::select(general, p.target_yaw_dps(self.diff, speed), fast)
        } else {
            fast
        }
    }
}
