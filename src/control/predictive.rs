//! The predictive law: feed-forward of the leader's motion, model inversion of the rover's
//! heavy momentum and dead time, reverse power to brake, and integrals that cannot wind up.
//!
//! See docs/control.md for the equations.
use super::{frame, power_of, Diagnostics, LawOutput, Observation, Powers};
use crate::plant::{ParamLanes, RoverParams};
use crate::real::{Mask, Real};

/// The plant the law believes in: the rover model calibrated against Unity's records
/// (`convoy calibrate`). The robustness check runs the law on plants that differ from it.
const PLANT: RoverParams = RoverParams::UNITY;

/// Gains of the predictive law and the nominal plant it inverts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictiveGains {
    /// Desired speed per unit of spacing error, 1/s.
    pub k_e: f64,
    /// Desired speed per unit/s of closing rate (damping), dimensionless.
    pub k_v: f64,
    /// Integral of the spacing error, 1/s^2; the integral is clamped to +-`i_max`.
    pub k_i: f64,
    pub i_max: f64,
    /// Time constant of the commanded speed response, s.
    pub t_v: f64,
    /// Desired yaw rate per degree of bearing, 1/s.
    pub k_theta: f64,
    /// Integral of the bearing (absorbs yaw-gain mismatch), 1/s^2, clamped to +-`i_theta_max` deg/s.
    pub k_i_theta: f64,
    pub i_theta_max: f64,
    /// Alpha-beta filter of the leader's position fixes.
    pub alpha: f64,
    pub beta: f64,
    /// Alpha-beta gains of the follower's own position and speed estimate, whose speed is
    /// carried between fixes by the rover model.
    pub alpha_own: f64,
    pub beta_own: f64,
    /// How far ahead of its last fix the leader is pursued, s.
    pub lookahead_s: f64,
    /// Feed-forward of the leader's acceleration along the line of sight, dimensionless.
    pub k_a: f64,
    /// Share of the leader's published intended acceleration (rather than the one inferred
    /// from its speeds) in that feed-forward, for a leader that is a follower.
    pub w_intent: f64,
    /// Low-pass weight of that acceleration estimate, per tick, for a follower's leader
    /// (board speeds) and for the head Leader (its tracker, fed by 4 Hz fixes).
    pub a_filter: f64,
    pub a_filter_head: f64,
    /// Time gap of the spacing policy, s: the spacing kept is the optimal one plus
    /// `headway_s * (own speed - headway_v_ref)`, at most `headway_max` either way. A gap
    /// makes the chain string-stable (docs/control.md); 0 keeps a constant spacing.
    pub headway_s: f64,
    /// The speed at which the spacing kept is the optimal one, units/s.
    pub headway_v_ref: f64,
    /// Largest departure of the spacing kept above the optimal one (more room), units.
    pub headway_max: f64,
    /// Largest departure below it (less room), units, for a follower whose leader is a
    /// follower and for the head Leader's follower: with `headway_max`, an asymmetric clamp
    /// of the gap. The head Leader's follower starts 14.03 behind a Leader that drives off
    /// at once and needs the room to close in when slow; the rovers behind start with
    /// their leaders, and less room at the start is a smaller start transient to pass on.
    pub headway_min: f64,
    pub headway_min_head: f64,
    /// Share (0..=1) of the intent published for the rover behind that is capped at what
    /// full power gives the nominal rover at this speed; 0: the acceleration asked for, as
    /// it is. Capped, a follower at full power (the start) does not hand on more than it
    /// can do, and the wanted accelerations do not pile up down the chain.
    pub intent_cap: f64,
    /// Largest `break(x)` strength the law sends, 0..=100; 0: it never brakes, it only
    /// lowers (or reverses) the wheel power.
    pub brake_max: f64,
    /// How much harder than the wheel power can slow the rover (units/s^2) the law must
    /// want to slow before it brakes instead.
    pub brake_margin: f64,
}

impl Default for PredictiveGains {
    fn default() -> Self {
        Self {
            k_e: 0.5,
            k_v: 0.3,
            k_i: 0.05,
            i_max: 2.0,
            t_v: 0.7,
            k_theta: 1.5,
            k_i_theta: 0.2,
            i_theta_max: 3.0,
            alpha: 0.25,
            beta: 0.15,
            alpha_own: 0.3,
            beta_own: 0.05,
            lookahead_s: 0.2,
            k_a: 1.0,
            w_intent: 1.0,
            a_filter: 1.0,
            a_filter_head: 0.15,
            headway_s: 0.8,
            headway_v_ref: 2.45,
            headway_max: 0.55,
            headway_min: 0.55,
            headway_min_head: 0.55,
            intent_cap: 0.0,
            brake_max: 100.0,
            brake_margin: 1.0,
        }
    }
}

/// Alpha-beta tracker of a leader's position from its fixes.
#[derive(Debug, Clone, Copy)]
struct Track<R> {
    /// A first fix has come.
    started: bool,
    /// Last fix as received, to spot new ones (the Leader's GPS repeats between refreshes).
    last_fix: (R, R),
    last_t: R,
    x: R,
    z: R,
    vx: R,
    vz: R,
}

impl<R: Real> Default for Track<R> {
    fn default() -> Self {
        let zero = R::splat(0.0);
        Self {
            started: false,
            last_fix: (zero, zero),
            last_t: zero,
            x: zero,
            z: zero,
            vx: zero,
            vz: zero,
        }
    }
}

impl<R: Real> Track<R> {
    /// Takes a fix at `t`. `v0` is the velocity to start from on the first fix (the
    /// leader's published speed along its heading: after a watchdog stop the leader is
    /// usually moving, and a tracker started at rest would brake the follower hard).
    /// `min_dt` floors the interval the velocity correction divides by: a tick that comes
    /// late is followed at once by the next one on the grid, and over those few ms the
    /// fix's noise alone would read as several units per second.
    fn update(&mut self, fx: R, fz: R, t: f64, gains: (f64, f64), min_dt: f64, v0: (R, R)) {
        let (alpha, beta) = gains;
        let t = R::splat(t);
        if !self.started {
            *self = Track {
                started: true,
                last_fix: (fx, fz),
                last_t: t,
                x: fx,
                z: fz,
                vx: v0.0,
                vz: v0.1,
            };
            return;
        }
        let (alpha, beta) = (R::splat(alpha), R::splat(beta));
        let dt = t - self.last_t;
        // A lane whose fix repeats, or whose clock did not advance, keeps its estimate.
        let new = !(fx.eq(self.last_fix.0) & fz.eq(self.last_fix.1)) & dt.gt(R::splat(0.0));
        if !new.any() {
            return;
        }
        let (px, pz) = (self.x + self.vx * dt, self.z + self.vz * dt);
        let (rx, rz) = (fx - px, fz - pz);
        let pick = |a: R, b: R| R::select(new, a, b);
        self.x = pick(px + alpha * rx, self.x);
        self.z = pick(pz + alpha * rz, self.z);
        let gain = beta / dt.max(R::splat(min_dt));
        self.vx = pick(self.vx + gain * rx, self.vx);
        self.vz = pick(self.vz + gain * rz, self.vz);
        self.last_fix = (pick(fx, self.last_fix.0), pick(fz, self.last_fix.1));
        self.last_t = pick(t, self.last_t);
    }

    /// Estimated position at `t`, from the last fix.
    fn at(&self, t: f64) -> (R, R) {
        let dt = R::splat(t) - self.last_t;
        (self.x + self.vx * dt, self.z + self.vz * dt)
    }
}

/// The predictive law, on one follower (`f64`) or on four episodes' followers at once
/// ([`crate::real::Lanes`]); the lanes share gains, the nominal plant and the tick.
#[derive(Debug, Clone)]
pub struct PredictiveLaw<R: Real = f64> {
    g: PredictiveGains,
    optimal: f64,
    dt: f64,
    plant: ParamLanes<R>,
    leader: Track<R>,
    /// The follower's speed estimate, units/s.
    speed: R,
    /// The follower's position estimate, valid once `own_known`.
    own: (R, R),
    own_known: bool,
    /// Average wheel power sent in recent ticks, newest last, for the dead-time model.
    power_history: [R; 8],
    /// The `break` strength sent in those ticks (0: none), beside `power_history`.
    brake_history: [R; 8],
    /// Where the newest entry of `power_history` is (a ring).
    newest: usize,
    i_e: R,
    i_theta: R,
    /// `i_e` and `i_theta` before this tick's step: what [`PredictiveLaw::overridden`]
    /// puts back.
    held: (R, R),
    last_v_lead: Option<R>,
    a_lead: R,
    intent: R,
}

impl<R: Real> PredictiveLaw<R> {
    pub fn new(g: PredictiveGains, optimal: f64, dt: f64) -> Self {
        let zero = R::splat(0.0);
        Self {
            g,
            optimal,
            dt,
            plant: ParamLanes::splat(&PLANT),
            leader: Track::default(),
            speed: zero,
            own: (zero, zero),
            own_known: false,
            power_history: [zero; 8],
            brake_history: [zero; 8],
            newest: 7,
            i_e: zero,
            i_theta: zero,
            held: (zero, zero),
            last_v_lead: None,
            a_lead: zero,
            intent: zero,
        }
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.g, self.optimal, self.dt);
    }

    pub fn intent_accel(&self) -> R {
        self.intent
    }

    /// The speed this follower publishes for the rover behind: its own estimate, carried
    /// to the next tick by the rover model and corrected by the GPS (far less noisy than
    /// fixes differentiated over one tick); `measured` before the first step.
    pub fn published_speed(&self, measured: R) -> R {
        if self.own_known {
            self.speed
        } else {
            measured
        }
    }

    /// The safety filter sent `sent` instead of this tick's powers (in the lanes of
    /// `mask`): the dead-time model takes the powers the wheels really got, so the speed
    /// estimate stays true; the integrals go back to what they were before the tick, so
    /// nothing winds up while the law is overridden; and the intent published for the rover
    /// behind is the acceleration the sent powers ask of the rover model.
    pub fn overridden(&mut self, sent: Powers<R>, mask: R::Mask) {
        let c = R::splat;
        let mean = (sent.left + sent.right) / c(2.0);
        let k = self.newest;
        self.power_history[k] = R::select(mask, mean, self.power_history[k]);
        self.i_e = R::select(mask, self.held.0, self.i_e);
        self.i_theta = R::select(mask, self.held.1, self.i_theta);
        let target = self.plant.steady_speed(mean);
        let up = target.abs().gt(self.speed.abs()) & (target * self.speed).ge(c(0.0));
        let tau = R::select(up, c(PLANT.tau_up_s), c(PLANT.tau_down_s));
        let cap = R::select(up, c(PLANT.max_accel), c(PLANT.max_decel));
        let accel = ((target - self.speed) / tau).clamp(-cap, cap);
        self.intent = R::select(mask, accel, self.intent);
    }

    pub fn gains(&self) -> &PredictiveGains {
        &self.g
    }

    /// The power whose steady speed is `v` (the inverse of `RoverParams::steady_speed`).
    fn power_for(v: R) -> R {
        let c = R::splat;
        let frac = (v.abs() / c(PLANT.top_speed)).min(c(1.0));
        let db = PLANT.power_deadband;
        let p = v.signum() * (c(db) + c(100.0 - db) * frac.pow(c(1.0 / PLANT.speed_exponent)));
        R::select(frac.le(c(0.0)), c(0.0), p)
    }

    /// Where in the rings the command in effect now is: the one sent a dead time ago.
    fn applied(&self) -> usize {
        let ticks = (PLANT.dead_time_s / self.dt).round() as usize;
        let n = self.power_history.len();
        (self.newest + n - ticks.min(n - 1)) % n
    }

    /// The `break` strength for a wanted acceleration `a_des` (0: no brake): only while
    /// moving forward, and only when the wheel power, cut or reversed, cannot slow the rover
    /// that hard (the rover model caps any slowing by power at `max_decel`); the strength
    /// inverts the model's brake on top of coasting.
    fn brake(&self, a_des: R) -> R {
        let c = R::splat;
        if self.g.brake_max <= 0.0 {
            return c(0.0);
        }
        let v = self.speed;
        let by_power = ((v + c(PLANT.top_speed)) / c(PLANT.tau_down_s)).min(c(PLANT.max_decel));
        let coasting = (v / c(PLANT.tau_down_s)).min(c(PLANT.max_decel));
        let want = -a_des;
        let on = v.gt(c(0.3)) & want.gt(by_power + c(self.g.brake_margin));
        let x = (c(100.0 / PLANT.brake_decel) * (want - coasting))
            .clamp(c(1.0), c(self.g.brake_max.max(1.0)))
            .round_ties_even();
        R::select(on, x, c(0.0))
    }

    #[inline(always)]
    pub fn step(&mut self, obs: &Observation<R>) -> LawOutput<R> {
        let g = self.g;
        let c = R::splat;
        let dt = c(self.dt);
        let t = obs.now_s;

        // Own speed: the rover model run on the powers in effect carries the estimate from
        // tick to tick; an alpha-beta filter on the GPS fixes corrects it.
        let applied = self.applied();
        let p_now = self.power_history[applied];
        let brake_now = self.brake_history[applied];
        let target = self.plant.steady_speed(p_now);
        let speeding_up = target.abs().gt(self.speed.abs()) & (target * self.speed).ge(c(0.0));
        let tau = R::select(speeding_up, c(PLANT.tau_up_s), c(PLANT.tau_down_s));
        let cap = R::select(speeding_up, c(PLANT.max_accel), c(PLANT.max_decel));
        // A compass says [0, 360); wrapping first keeps sin_cos in the range it is exact in.
        let (hs, hc) = obs
            .follower_heading_deg
            .wrap_degrees()
            .to_radians()
            .sin_cos();
        if self.own_known {
            let (px, pz) = self.own;
            let (px, pz) = (px + self.speed * hs * dt, pz + self.speed * hc * dt);
            let (rx, rz) = (obs.follower_x - px, obs.follower_z - pz);
            let a = c(g.alpha_own);
            self.own = (px + a * rx, pz + a * rz);
            self.speed += c(g.beta_own) / dt * (rx * hs + rz * hc);
        } else {
            // A fresh start or a resume after the watchdog: the Supervisor's own speed
            // from its last two fixes (0 at the very start) rather than standing still.
            self.own = (obs.follower_x, obs.follower_z);
            self.own_known = true;
            self.speed = obs.follower_speed;
        }
        self.speed += ((target - self.speed) * (dt / tau)).clamp(-cap * dt, cap * dt);
        // A brake in effect slows the rover toward a standstill, never past it.
        let braking_now = brake_now.gt(c(0.0));
        if braking_now.any() {
            let dv = c(PLANT.brake_decel / 100.0) * brake_now * dt;
            let braked = R::select(
                self.speed.abs().le(dv),
                c(0.0),
                self.speed - dv * self.speed.signum(),
            );
            self.speed = R::select(braking_now, braked, self.speed);
        }

        // The leader: tracked from its fixes, pursued slightly ahead of the last one.
        let v0 = {
            let (ls, lc) = obs.leader_heading_deg.wrap_degrees().to_radians().sin_cos();
            let v = R::select(obs.leader_speed.is_finite(), obs.leader_speed, c(0.0));
            (v * ls, v * lc)
        };
        self.leader.update(
            obs.leader_x,
            obs.leader_z,
            t,
            (g.alpha, g.beta),
            0.5 * self.dt,
            v0,
        );
        let (lx, lz) = match obs.steer {
            Some(p) => p,
            None => self.leader.at(t + g.lookahead_s),
        };

        // Spacing on the fix as the band counts it; closing rate from both velocities.
        let (view_x, view_z, distance) = frame::leader_offset(
            obs.follower_x,
            obs.follower_z,
            (hs, hc),
            obs.leader_x,
            obs.leader_z,
        );
        // The law acts on the filtered positions: the follower's own estimate and the
        // leader's tracked position at its last fix (the same instant as that fix), so the
        // GPS noise of neither reaches the command undamped.
        let (dxf, dzf) = (self.leader.x - self.own.0, self.leader.z - self.own.1);
        let d_filt = (dxf * dxf + dzf * dzf).sqrt();
        let e = d_filt - c(self.optimal);
        let apart = d_filt.gt(c(1e-9));
        let ux = R::select(apart, dxf / d_filt, hs);
        let uz = R::select(apart, dzf / d_filt, hc);
        let mut v_lead_los = self.leader.vx * ux + self.leader.vz * uz;
        if obs.leader_is_follower {
            // A follower's pose on the board carries its compass heading and its speed over
            // the last tick: fresher than what the tracker can infer from positions.
            let (ls, lc) = obs.leader_heading_deg.wrap_degrees().to_radians().sin_cos();
            v_lead_los = obs.leader_speed * (ls * ux + lc * uz);
        }
        let v_own_los = self.speed * (hs * ux + hc * uz);
        if let Some(prev) = self.last_v_lead {
            let a = (v_lead_los - prev) / dt;
            let w = if obs.leader_is_follower {
                g.a_filter
            } else {
                g.a_filter_head
            };
            self.a_lead += c(w) * (a - self.a_lead);
        }
        self.last_v_lead = Some(v_lead_los);
        let e_rate = v_lead_los - v_own_los;
        // Where the spacing will be when this command takes effect.
        // The spacing policy: a little more room at speed, a little less when slow.
        let gap = (c(g.headway_s) * (self.speed - c(g.headway_v_ref))).clamp(
            c(-if obs.leader_is_follower {
                g.headway_min
            } else {
                g.headway_min_head
            }),
            c(g.headway_max),
        );
        let e_pred = e - gap + e_rate * c(PLANT.dead_time_s);
        self.held = (self.i_e, self.i_theta);

        // Speed wanted along the heading; the integral stops growing while it saturates.
        let cos_b = (hs * ux + hc * uz).max(c(0.2));
        let i_next = (self.i_e + e_pred * dt).clamp(c(-g.i_max), c(g.i_max));
        let v_des_los = v_lead_los + c(g.k_e) * e_pred + c(g.k_v) * e_rate + c(g.k_i) * i_next;
        let v_des = (v_des_los / cos_b).clamp(c(-PLANT.top_speed), c(PLANT.top_speed));
        // Accelerate toward it within t_v, inverting the first-order lag.
        let a_ff = if obs.leader_is_follower {
            c(1.0 - g.w_intent) * self.a_lead + c(g.w_intent) * obs.leader_intent_accel
        } else {
            self.a_lead
        };
        let a_des = (v_des - self.speed) / c(g.t_v) + c(g.k_a) * a_ff;
        self.intent = a_des;
        if g.intent_cap > 0.0 {
            let full = ((c(PLANT.top_speed) - self.speed) / c(PLANT.tau_up_s))
                .clamp(c(0.0), c(PLANT.max_accel));
            self.intent = a_des - c(g.intent_cap) * (a_des - a_des.min(full));
        }
        let tau_a = R::select(
            (self.speed + a_des).abs().gt(self.speed.abs()),
            c(PLANT.tau_up_s),
            c(PLANT.tau_down_s),
        );
        let v_ss = self.speed + tau_a * a_des;
        let power = Self::power_for(v_ss);
        self.i_e = R::select(power.abs().lt(c(100.0)), i_next, self.i_e);

        // Heading: toward the predicted leader, yaw rate inverted through the yaw gain.
        let pursuit = frame::leader_in_frame(obs.follower_x, obs.follower_z, (hs, hc), lx, lz);
        let theta_deg = pursuit.theta_rad.to_degrees();
        let i_theta_next = (self.i_theta + c(g.k_i_theta) * theta_deg * dt)
            .clamp(c(-g.i_theta_max), c(g.i_theta_max));
        let omega_dps = c(g.k_theta) * theta_deg + i_theta_next;
        let yaw_gain = (c(PLANT.yaw_gain_dps)
            * (c(1.0) + c(PLANT.yaw_gain_per_speed) * self.speed.abs()))
        .max(c(0.2 * PLANT.yaw_gain_dps));
        let diff = (omega_dps / yaw_gain).clamp(c(-200.0), c(200.0));
        self.i_theta = R::select(diff.abs().lt(c(200.0)), i_theta_next, self.i_theta);
        // Steering first: the common power gives way when a wheel would saturate.
        let room = c(100.0) - diff.abs() / c(2.0);
        let common = power.clamp(-room, room);
        let mut powers = Powers {
            left: power_of(common + diff / c(2.0)),
            right: power_of(common - diff / c(2.0)),
            brake: c(super::NO_BRAKE),
        };
        let brake = self.brake(a_des);
        let released = self.brake_history[self.newest].gt(c(0.0));
        // `break(x)` when the power cannot slow the rover as hard as wanted; the tick after
        // a brake, `break(0)` releases it (on SimGen a power command may leave the brake
        // on), and the powers go out again from the next tick.
        let braking = brake.gt(c(0.0));
        let zeroed = braking | released;
        if zeroed.any() {
            powers = Powers {
                left: R::select(zeroed, c(0.0), powers.left),
                right: R::select(zeroed, c(0.0), powers.right),
                brake: R::select(zeroed, brake, powers.brake),
            };
        }
        self.newest = (self.newest + 1) % self.power_history.len();
        self.power_history[self.newest] = (powers.left + powers.right) / c(2.0);
        self.brake_history[self.newest] = powers.brake_strength();
        LawOutput {
            powers,
            diag: Diagnostics {
                leader_follower_x: view_x,
                leader_follower_z: view_z,
                theta_rad: pursuit.theta_rad,
                distance,
                linear_error: distance - c(self.optimal),
                v_without_angle: v_des,
                v: self.speed,
                omega: omega_dps,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(fz: f64, lz: f64, t: f64) -> Observation {
        Observation {
            follower_z: fz,
            leader_z: lz,
            now_s: t,
            ..Observation::default()
        }
    }

    #[test]
    fn too_far_speeds_up_too_close_brakes() {
        let mut far = PredictiveLaw::<f64>::new(PredictiveGains::default(), 13.5, 0.1);
        let c = far.step(&obs(0.0, 16.0, 0.0)).powers.command();
        assert!(c.left > 0 && c.left == c.right, "{c:?}");
        let mut near = PredictiveLaw::<f64>::new(PredictiveGains::default(), 13.5, 0.1);
        // Both at 3 u/s, the leader only 11 units ahead: once the law has learnt the
        // leader's speed, it brakes: with break(x), since the power cannot slow it enough.
        let mut c = super::super::Command::default();
        for k in 0..30 {
            let t = k as f64 * 0.1;
            c = near.step(&obs(3.0 * t, 11.0 + 3.0 * t, t)).powers.command();
        }
        assert!(c.brake.is_some_and(|x| x > 0), "{c:?}");
    }

    /// Both at 3 u/s, 13.5 apart; at 3 s the leader stops dead. Returns the commands.
    fn leader_stops(g: PredictiveGains) -> Vec<super::super::Command> {
        let mut law = PredictiveLaw::<f64>::new(g, 13.5, 0.1);
        (0..60)
            .map(|k| {
                let t = k as f64 * 0.1;
                let lead = 13.5 + 3.0 * t.min(3.0);
                let o = Observation {
                    follower_speed: 3.0,
                    ..obs(3.0 * t, lead, t)
                };
                law.step(&o).powers.command()
            })
            .collect()
    }

    #[test]
    fn a_leader_that_stops_hard_is_braked_for_then_the_brake_is_released() {
        let cmds = leader_stops(PredictiveGains::default());
        // Settled behind a steady leader: no brake.
        assert!(cmds[20..30].iter().all(|c| c.brake.is_none()), "{cmds:?}");
        let first = (30..cmds.len()).find(|&k| cmds[k].brake.is_some_and(|x| x > 0));
        let first = first.expect("never braked");
        // Within a second of the stop, and as hard as the rover brakes.
        assert!(first < 40, "{first}: {cmds:?}");
        assert!(
            cmds[first..].iter().any(|c| c.brake == Some(100)),
            "{cmds:?}"
        );
        for c in &cmds {
            if c.brake.is_some() {
                assert_eq!((c.left, c.right), (0, 0), "{c:?}");
            }
        }
        // Once the follower (here: its fixes, which keep going) has passed the leader,
        // the brake is released with break(0), once, and the powers go out again.
        let released = cmds
            .windows(2)
            .position(|w| w[0].brake.is_some_and(|x| x > 0) && w[1].brake == Some(0));
        let at = released.expect("never released") + 1;
        assert!(
            cmds.get(at + 1)
                .is_some_and(|c| c.brake.is_none() || c.brake > Some(0)),
            "{cmds:?}"
        );
    }

    #[test]
    fn brake_max_zero_only_lowers_the_power() {
        let g = PredictiveGains {
            brake_max: 0.0,
            ..PredictiveGains::default()
        };
        let cmds = leader_stops(g);
        assert!(cmds.iter().all(|c| c.brake.is_none()), "{cmds:?}");
        assert!(
            cmds[35..].iter().any(|c| c.left < 0 && c.right < 0),
            "{cmds:?}"
        );
    }

    /// Far behind and at rest, the law asks for more than full power gives; with
    /// `intent_cap` the intent it publishes is what full power gives, without it as asked.
    #[test]
    fn intent_cap_publishes_what_full_power_gives() {
        let intent = |cap: f64| {
            let g = PredictiveGains {
                intent_cap: cap,
                ..PredictiveGains::default()
            };
            let mut law = PredictiveLaw::<f64>::new(g, 13.5, 0.1);
            law.step(&obs(0.0, 20.0, 0.0));
            law.intent_accel()
        };
        let full = (PLANT.top_speed / PLANT.tau_up_s).min(PLANT.max_accel);
        assert!(intent(0.0) > full + 1.0, "{} vs {full}", intent(0.0));
        assert!(
            (intent(1.0) - full).abs() < 1e-9,
            "{} vs {full}",
            intent(1.0)
        );
    }

    /// `headway_min` and `headway_min_head` bound the gap below the optimal spacing, each
    /// for its kind of leader: at rest the spacing kept is the optimal less that bound.
    #[test]
    fn the_gap_below_the_optimal_is_clamped_per_kind_of_leader() {
        let g = PredictiveGains {
            headway_min: 0.0,
            headway_min_head: 0.55,
            ..PredictiveGains::default()
        };
        // At rest and exactly at the optimal spacing: behind a follower (no gap) the law
        // holds still; behind the head Leader (the spacing kept is 12.95) it closes in.
        let at = |leader_is_follower: bool| {
            let mut law = PredictiveLaw::<f64>::new(g, 13.5, 0.1);
            let o = Observation {
                leader_is_follower,
                ..obs(0.0, 13.5, 0.0)
            };
            law.step(&o).diag.v_without_angle
        };
        assert!(at(true).abs() < 1e-9, "{}", at(true));
        assert!(at(false) > 0.2, "{}", at(false));
    }

    #[test]
    fn leader_to_the_right_turns_clockwise() {
        let mut l = PredictiveLaw::<f64>::new(PredictiveGains::default(), 13.5, 0.1);
        let c = l
            .step(&Observation {
                leader_x: 5.0,
                leader_z: 13.0,
                ..Observation::default()
            })
            .powers
            .command();
        assert!(c.left > c.right, "{c:?}");
    }

    #[test]
    fn tracker_learns_a_constant_velocity() {
        let mut tr = Track::<f64>::default();
        for k in 0..40 {
            let t = k as f64 * 0.25;
            tr.update(2.0 * t, 1.0 + t, t, (0.5, 0.2), 0.05, (0.0, 0.0));
        }
        assert!(
            (tr.vx - 2.0).abs() < 0.01 && (tr.vz - 1.0).abs() < 0.01,
            "{tr:?}"
        );
        let (x, _) = tr.at(10.0);
        assert!((x - 20.0).abs() < 0.05);
    }

    #[test]
    fn reset_forgets_everything() {
        let mut l = PredictiveLaw::<f64>::new(PredictiveGains::default(), 13.5, 0.1);
        let first = l.step(&obs(0.0, 16.0, 0.0));
        l.step(&obs(0.1, 16.2, 0.1));
        l.reset();
        let again = l.step(&obs(0.0, 16.0, 0.0));
        assert_eq!((again.powers, again.diag), (first.powers, first.diag));
    }
}
