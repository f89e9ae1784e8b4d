//! Building one follower's per-tick rows: the constant columns (names, gains, band) once,
//! then a controlled tick's measured values or what a stopped tick knew.
use super::{GainColumns, TickRow};
use crate::band::{Band, BandState};
use crate::board::Pose;
use crate::control::{Command, Diagnostics};
use crate::safety::AvoidState;

/// What every row of one follower repeats.
#[derive(Debug, Clone)]
pub struct RowHeader {
    pub rover: String,
    pub leader: String,
    /// Control period, simulated seconds (the original's `delta_time`).
    pub period_s: f64,
    pub gains: GainColumns,
    pub band: Band,
}

/// A tick the law drove, as the row records it.
#[derive(Debug, Clone, Copy)]
pub struct Controlled<'a> {
    pub time_s: f64,
    pub own: &'a Pose,
    pub leader: &'a Pose,
    pub leader_age_ms: f64,
    pub command: Command,
    pub diag: &'a Diagnostics,
    pub state: BandState,
    pub avoid: AvoidState,
    pub ttc_s: Option<f64>,
}

impl RowHeader {
    /// A row with the constant columns filled in and every measured one empty (NaN,
    /// 0 power, no state).
    fn base(&self, time: f64) -> TickRow {
        let nan = f64::NAN;
        let g = &self.gains;
        TickRow {
            time,
            delta_time: self.period_s,
            follower_world_cs_x: nan,
            follower_world_cs_z: nan,
            follower_compass_heading: nan,
            leader_world_cs_x: nan,
            leader_world_cs_z: nan,
            leader_follower_cs_x: nan,
            leader_follower_cs_z: nan,
            compass_relative_error_heading: nan,
            linear_distance_error: nan,
            omega: nan,
            v: nan,
            v_without_angle_error: nan,
            v_max: g.v_max,
            left_wheel_velocity: 0,
            right_wheel_velocity: 0,
            follower_wheel_radius: g.follower_wheel_radius,
            follower_axle_length: g.follower_axle_length,
            proportional_gain: g.proportional_gain,
            integral_gain: g.integral_gain,
            derivative_gain: g.derivative_gain,
            logistic_function_mid: g.logistic_function_mid,
            logistic_function_growth_rate: g.logistic_function_growth_rate,
            lin_val_err_deriv_coeff: g.lin_val_err_deriv_coeff,
            max_follower_distance: self.band.too_far,
            min_follower_distance: self.band.too_close,
            optimal_follower_distance: self.band.optimal(),
            rover: self.rover.clone(),
            leader: self.leader.clone(),
            distance: nan,
            band_state: "",
            follower_speed: nan,
            leader_compass_heading: nan,
            leader_speed: nan,
            leader_pose_age_ms: nan,
            watchdog: "",
            contacts: None,
            avoid: "",
            ttc: None,
        }
    }

    /// The row of a tick the law drove.
    pub fn controlled(&self, d: &Controlled<'_>) -> TickRow {
        TickRow {
            follower_world_cs_x: d.own.x,
            follower_world_cs_z: d.own.z,
            follower_compass_heading: d.own.heading_deg,
            leader_world_cs_x: d.leader.x,
            leader_world_cs_z: d.leader.z,
            leader_follower_cs_x: d.diag.leader_follower_x,
            leader_follower_cs_z: d.diag.leader_follower_z,
            compass_relative_error_heading: d.diag.theta_rad.to_degrees(),
            linear_distance_error: d.diag.linear_error,
            omega: d.diag.omega,
            v: d.diag.v,
            v_without_angle_error: d.diag.v_without_angle,
            left_wheel_velocity: d.command.left,
            right_wheel_velocity: d.command.right,
            distance: d.diag.distance,
            band_state: d.state.as_str(),
            follower_speed: d.own.speed,
            leader_compass_heading: d.leader.heading_deg,
            leader_speed: d.leader.speed,
            leader_pose_age_ms: d.leader_age_ms,
            avoid: d.avoid.as_str(),
            ttc: d.ttc_s,
            ..self.base(d.time_s)
        }
    }

    /// The row of a tick the watchdog stopped: what is known (the follower's own sample
    /// with its time, the leader's pose, its age), NaN for what is not, command (0, 0),
    /// and the cause in `watchdog`.
    pub fn stopped(
        &self,
        own: Option<(Pose, f64)>,
        leader: Option<&Pose>,
        now_s: f64,
        age_ns: Option<u64>,
        cause: &'static str,
    ) -> TickRow {
        let nan = f64::NAN;
        let (own_pose, t) = match own {
            Some((p, t)) => (Some(p), t),
            None => (None, now_s),
        };
        let own_field = |f: fn(&Pose) -> f64| own_pose.as_ref().map_or(nan, f);
        let leader_field = |f: fn(&Pose) -> f64| leader.map_or(nan, f);
        TickRow {
            follower_world_cs_x: own_field(|p| p.x),
            follower_world_cs_z: own_field(|p| p.z),
            follower_compass_heading: own_field(|p| p.heading_deg),
            leader_world_cs_x: leader_field(|p| p.x),
            leader_world_cs_z: leader_field(|p| p.z),
            follower_speed: own_field(|p| p.speed),
            leader_compass_heading: leader_field(|p| p.heading_deg),
            leader_speed: leader_field(|p| p.speed),
            leader_pose_age_ms: age_ns.map_or(nan, |a| a as f64 / 1e6),
            watchdog: cause,
            ..self.base(t)
        }
    }
}
