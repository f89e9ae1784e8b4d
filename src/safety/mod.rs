//! The safety layer between a follower's law and its wheels: a backup-policy barrier filter
//! that passes the law's command through untouched while it is safe, and otherwise sends
//! the nearest command that is (docs/control.md, "Safety layer").
//!
//! A command is safe when, sent for one tick and followed by one of two backup policies
//! (brake straight, or brake turning right: every rover keeps right), the rover's predicted path
//! keeps `min_separation` between its bounding circle and every other rover's (predicted
//! at constant velocity) and every obstacle's, for as long as the rover is moving toward
//! it (passive safety: a rover standing still or moving away is not the one to act). The
//! rover is predicted with the simulator's own drive model ([`DiffDrive`]) on the nominal
//! plant, dead time and lags included: the lags are what makes a closed-form barrier on
//! this rover wrong (docs/control.md says why). If the backups keep a command safe, one of
//! them is still safe a tick later, so the filter always has a way out while the
//! predictions hold.
pub mod scan;

use crate::config::SafetyConfig;
use crate::control::Command;
use crate::plant::RoverParams;
use crate::sim::contact::Footprint;
use crate::sim::rover::{DiffDrive, RoverState, Wheels};

/// A rover as the board has it: its GPS point, heading and speed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Body {
    pub x: f64,
    pub z: f64,
    /// Compass heading, degrees clockwise from +z.
    pub heading_deg: f64,
    /// Speed along the heading, units/s.
    pub speed: f64,
}

/// A static obstacle: a circle on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
}

/// What the filter did this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AvoidState {
    /// The law's command went through untouched.
    #[default]
    None,
    /// The filter lowered the law's power, keeping its steering.
    Slowing,
    /// The filter steered away.
    Steering,
    /// The filter holds the rover to a stop (zero or reverse power, no steering).
    Stopped,
}

impl AvoidState {
    pub fn as_str(self) -> &'static str {
        match self {
            AvoidState::None => "none",
            AvoidState::Slowing => "slowing",
            AvoidState::Steering => "steering",
            AvoidState::Stopped => "stopped",
        }
    }

    /// The filter changed the law's command.
    pub fn is_active(self) -> bool {
        self != AvoidState::None
    }
}

/// The filter's answer for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub command: Command,
    pub state: AvoidState,
    /// Least time until the rover's bounding circle meets another's or an obstacle's, if
    /// everything kept its velocity, s; `None` when nothing within the radius is closing.
    pub ttc_s: Option<f64>,
}

/// Below this speed, units/s, a braking backup stops pushing (reverse power would drive
/// the rover backwards).
const STOP_SPEED: f64 = 0.3;

/// SimGen's `break(100)`: power off, the hardest brake.
const BRAKE: Command = Command {
    left: 0,
    right: 0,
    brake: Some(100),
};

/// How far toward a backup's command the candidates go, in order: the least change first.
const BLEND: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

/// Extra room, units, that an engaged filter wants before it hands back to the law.
const RELEASE_MARGIN: f64 = 2.0;

/// The policies a command is checked with, in the order they are tried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Backup {
    Brake,
    Right,
    Left,
}

impl Backup {
    /// The backups a command is checked with: braking, or braking while turning right
    /// (see [`side_cost`]: the way out every rover plans for is the same side).
    const PLANNED: [Backup; 2] = [Backup::Brake, Backup::Right];

    /// The backup's command for a rover moving at `speed`: `break(100)` whatever the
    /// speed (it sheds 2 u/s^2 on top of the wheels' own 0.43, never drives the rover
    /// backwards, and holds a stopped rover where it is: [`Filter::clear_under_brake`]
    /// relies on that); or full steering, the inner wheel reversed, while it moves, and
    /// `break(100)` once it is slow.
    fn command(self, speed: f64) -> Command {
        match self {
            Backup::Brake => BRAKE,
            // Slow enough to stop where it is: the brake holds it there.
            _ if speed.abs() <= STOP_SPEED => BRAKE,
            // Left above right turns clockwise (to the right).
            Backup::Right => Command::power(100, -100),
            Backup::Left => Command::power(-100, 100),
        }
    }
}

/// One thing to keep clear of during a prediction: where its centre starts, how it moves,
/// and how close the follower's centre may come.
#[derive(Debug, Clone, Copy)]
struct Hazard {
    x: f64,
    z: f64,
    vx: f64,
    vz: f64,
    /// Closest allowed distance between centres (both radii and the separation).
    keep: f64,
    /// Distance between centres at which they touch (both radii).
    touch: f64,
    /// A rover this one must keep clear of even while turning away from it: one in front
    /// of it (or one it is reversing toward) when the prediction starts. A rover behind is
    /// the one behind's to avoid; an obstacle is only a danger while driven toward.
    ours: bool,
}

/// The hazards of one tick: all of them, and those the brake backup's prediction must
/// look at (the rest it keeps clear of whatever is sent now: [`Filter::clear_under_brake`]).
struct Hazards<'a> {
    near: &'a [Hazard],
    all: &'a [Hazard],
}

/// The filter of one follower. Stateful only in what the wheels already have: the command
/// sent last tick, which the dead time still holds on its way.
#[derive(Debug, Clone)]
pub struct Filter {
    cfg: SafetyConfig,
    /// The plant the follower is believed to be (its law's nominal one).
    plant: RoverParams,
    /// Radius of the circle around a rover's box, centred on the box.
    body_radius: f64,
    /// How far the box centre is behind the GPS point.
    centre_behind: f64,
    period_s: f64,
    last_sent: Command,
    /// The filter changed the law's command last tick: until the law's command is safe
    /// with [`RELEASE_MARGIN`] more room, it stays in charge (so that a law steering back
    /// toward its goal does not undo an avoidance half done, tick by tick).
    engaged: bool,
    /// The side an engaged avoidance turns to, once it has turned.
    turn: Option<Backup>,
}

impl Filter {
    pub fn new(cfg: SafetyConfig, plant: RoverParams, footprint: Footprint, period_s: f64) -> Self {
        Self {
            cfg,
            plant,
            body_radius: footprint.half_length.hypot(footprint.half_width),
            centre_behind: footprint.centre_behind,
            period_s,
            last_sent: Command::STOP,
            engaged: false,
            turn: None,
        }
    }

    /// The radius of the circle that bounds a rover's box.
    pub fn body_radius(&self) -> f64 {
        self.body_radius
    }

    /// The watchdog or anything else sent `command` without asking the filter.
    pub fn sent(&mut self, command: Command) {
        self.last_sent = command;
    }

    /// The command to send for the law's `law`, given the follower `own`, the other rovers
    /// it knows and the static obstacles. Nothing within the radius: `law`, bit for bit.
    pub fn filter(
        &mut self,
        own: &Body,
        law: Command,
        others: &[Body],
        obstacles: &[Obstacle],
    ) -> Verdict {
        let hazards = self.hazards(own, others, obstacles);
        let extra = if self.engaged { RELEASE_MARGIN } else { 0.0 };
        // The hazards that braking might not keep clear of; the others need no prediction
        // of the brake backup (they are still in its turning one's).
        let near: Vec<Hazard> = hazards
            .iter()
            .filter(|h| !self.clear_under_brake(own, h, extra))
            .copied()
            .collect();
        let verdict = if near.is_empty() {
            // Whatever is sent now, braking from the next tick on keeps clear of all:
            // the law's command is safe, and is what a full prediction would pass.
            self.turn = None;
            Verdict {
                command: law,
                state: AvoidState::None,
                ttc_s: ttc(own, self, &hazards),
            }
        } else {
            self.choose(
                own,
                law,
                &Hazards {
                    near: &near,
                    all: &hazards,
                },
            )
        };
        self.last_sent = verdict.command;
        self.engaged = verdict.state.is_active();
        verdict
    }

    /// Box centre of a rover whose GPS point is at (x, z), heading (sin, cos).
    fn centre(&self, x: f64, z: f64, sin: f64, cos: f64) -> (f64, f64) {
        (x - self.centre_behind * sin, z - self.centre_behind * cos)
    }

    /// The first rollout step, s, from which the brake backup's command is in effect (a
    /// step takes the commands due by its start): issued a period after the first
    /// command, it waits out the dead time.
    fn backup_in_effect_s(&self) -> f64 {
        let dt = self.period_s;
        dt * ((dt + self.plant.dead_time_s) / dt).ceil()
    }

    /// A conservative bound, with no prediction: whatever command is sent now, and then
    /// the brake backup, the rover's box centre keeps `keep + extra` from `h`'s for as long
    /// as the rover moves (once stopped under the brake nothing counts: it neither closes
    /// in nor moves). Until the backup is in effect the rover's speed can at most grow at
    /// the larger of its acceleration caps, up to its top speed (or the speed it has);
    /// from then on the brake takes at least `brake_decel` off it per second. Its centre
    /// moves at most that path's length plus twice the centre's offset (turning in place
    /// swings it), and the hazard's distance along the line of sight changes by its
    /// velocity's component along it: so the distance is at least
    /// `|r0| + u_r t - S(t) - 2 centre_behind`, and `S(t) - u_r t` is concave in t, at
    /// its greatest where the speed bound meets `u_r` or at an end.
    fn clear_under_brake(&self, own: &Body, h: &Hazard, extra: f64) -> bool {
        let p = &self.plant;
        let v0 = own.speed.abs();
        let (hs, hc) = own.heading_deg.to_radians().sin_cos();
        if !(v0.is_finite() && hs.is_finite()) {
            return false;
        }
        let (cx, cz) = self.centre(own.x, own.z, hs, hc);
        let (rx, rz) = (h.x - cx, h.z - cz);
        let d0 = rx.hypot(rz);
        let room = d0 - h.keep - extra - 2.0 * self.centre_behind;
        if !(room > 0.0 && d0 > 0.0) {
            return false;
        }
        let u_r = (h.vx * rx + h.vz * rz) / d0;
        let b = p.brake_decel * f64::from(BRAKE.brake.unwrap_or(0)) / 100.0;
        let t1 = self.backup_in_effect_s();
        let a = p.max_accel.max(p.max_decel);
        let v1 = (v0 + a * t1).min(v0.max(p.top_speed));
        let horizon = (self.cfg.horizon_s / self.period_s).ceil().max(1.0) * self.period_s;
        if !(b > 0.0 && v1.is_finite() && u_r.is_finite()) {
            return false;
        }
        let stop = t1 + v1 / b;
        let end = horizon.min(stop);
        // Path length bound at t: v1 until t1, then braking at b to a stop.
        let path = |t: f64| {
            if t <= t1 {
                v1 * t
            } else {
                let tau = (t - t1).min(v1 / b);
                v1 * t1 + v1 * tau - 0.5 * b * tau * tau
            }
        };
        let peak = t1 + (v1 - u_r) / b;
        let worst = [0.0, t1, peak, end]
            .into_iter()
            .map(|t| t.clamp(0.0, end))
            .map(|t| path(t) - u_r * t)
            .fold(f64::NEG_INFINITY, f64::max);
        worst < room
    }

    /// What lies within the radius, as the predictions need it.
    fn hazards(&self, own: &Body, others: &[Body], obstacles: &[Obstacle]) -> Vec<Hazard> {
        let r = self.cfg.radius;
        let two = 2.0 * self.body_radius;
        let sep = self.cfg.min_separation;
        let (hs, hc) = own.heading_deg.to_radians().sin_cos();
        let (cx, cz) = self.centre(own.x, own.z, hs, hc);
        let mut out = Vec::new();
        for o in others {
            let near = (o.x - own.x).hypot(o.z - own.z) <= r;
            if !(near && o.x.is_finite() && o.z.is_finite()) {
                continue;
            }
            // A heading or speed that is not a number: the rover is taken as standing.
            let (sin, cos) = o.heading_deg.to_radians().sin_cos();
            let speed = if o.speed.is_finite() && sin.is_finite() {
                o.speed
            } else {
                0.0
            };
            let (sin, cos) = if sin.is_finite() {
                (sin, cos)
            } else {
                (0.0, 1.0)
            };
            let (x, z) = self.centre(o.x, o.z, sin, cos);
            let (rx, rz) = (x - cx, z - cz);
            let ours = rx * hs + rz * hc > 0.0 || own.speed * (rx * hs + rz * hc) > 0.0;
            out.push(Hazard {
                x,
                z,
                vx: speed * sin,
                vz: speed * cos,
                keep: two + sep,
                touch: two,
                ours,
            });
        }
        for o in obstacles {
            let near = (o.x - own.x).hypot(o.z - own.z) - o.radius <= r;
            if !(near && o.x.is_finite() && o.z.is_finite() && o.radius.is_finite()) {
                continue;
            }
            let touch = self.body_radius + o.radius.max(0.0);
            out.push(Hazard {
                x: o.x,
                z: o.z,
                vx: 0.0,
                vz: 0.0,
                keep: touch + sep,
                touch,
                ours: false,
            });
        }
        out
    }

    /// The law's command if it is safe, else the safe candidate nearest to it, else the
    /// candidate that comes least near.
    fn choose(&mut self, own: &Body, law: Command, hazards: &Hazards) -> Verdict {
        let ttc_s = ttc(own, self, hazards.all);
        let extra = if self.engaged { RELEASE_MARGIN } else { 0.0 };
        let law_worst = self.worst_for(own, law, hazards, extra);
        let (command, state, turn) = if law_worst >= 0.0 {
            (law, AvoidState::None, None)
        } else if let Some(c) = (extra > 0.0)
            .then(|| self.nearest_safe(own, law, hazards, extra))
            .flatten()
        {
            c
        } else if let Some(c) = self.nearest_safe(own, law, hazards, 0.0) {
            c
        } else {
            self.least_bad(own, law, hazards)
        };
        // Once it turns one way, an avoidance keeps to that side until it is over: a
        // filter that turned left one tick and right the next would do neither.
        self.turn = if state.is_active() {
            turn.or(self.turn)
        } else {
            None
        };
        Verdict {
            command,
            state,
            ttc_s,
        }
    }

    /// The commands tried at one blend, without those turning against this avoidance.
    fn candidates(&self, law: Command, lambda: f64, speed: f64) -> Vec<Candidate> {
        candidates(law, lambda, speed)
            .into_iter()
            .filter(|c| match (self.turn, c.2) {
                (Some(committed), Some(turn)) => committed == turn,
                _ => true,
            })
            .collect()
    }

    /// The safe candidate (with `extra` room) nearest to the law's command, the least
    /// blend first.
    fn nearest_safe(
        &self,
        own: &Body,
        law: Command,
        hazards: &Hazards,
        extra: f64,
    ) -> Option<Candidate> {
        for lambda in BLEND {
            let mut safe: Option<(u32, Candidate)> = None;
            for c in self.candidates(law, lambda, own.speed) {
                let cost = cost(law, c.0) + side_cost(c.2);
                if safe.is_none_or(|(best, _)| cost < best)
                    && self.worst_for(own, c.0, hazards, extra) >= 0.0
                {
                    safe = Some((cost, c));
                }
            }
            if let Some((_, c)) = safe {
                return Some(c);
            }
        }
        None
    }

    /// Nothing is safe: the candidate whose prediction comes least near (braking to a stop
    /// on a tie: a rover standing still is never the one at fault).
    fn least_bad(&self, own: &Body, law: Command, hazards: &Hazards) -> Candidate {
        let stop = (Backup::Brake.command(own.speed), AvoidState::Stopped, None);
        let mut best = (self.worst_for(own, stop.0, hazards, 0.0), stop);
        for lambda in BLEND {
            for c in self.candidates(law, lambda, own.speed) {
                let worst = self.worst_for(own, c.0, hazards, 0.0);
                if worst > best.0 {
                    best = (worst, c);
                }
            }
        }
        best.1
    }

    /// How near `first`, sent now and followed by the best backup, brings the rover to a
    /// hazard it must keep clear of: the least (distance - allowed) while it is the one to
    /// act, units; 0 or more is safe (infinite: never that near).
    fn worst_for(&self, own: &Body, first: Command, hazards: &Hazards, extra: f64) -> f64 {
        let mut best = f64::NEG_INFINITY;
        for b in Backup::PLANNED {
            // The brake's prediction leaves out what braking keeps clear of anyway: their
            // distance stays at or above the allowed one, so the least over the rest has
            // the same sign, and the same value wherever it is below 0.
            let list = if b == Backup::Brake {
                hazards.near
            } else {
                hazards.all
            };
            best = best.max(self.rollout(own, first, b, list, extra));
            if best >= 0.0 {
                break;
            }
        }
        best
    }

    /// One prediction: `first` for a tick, then `backup`; the least (distance - allowed)
    /// over the moments the rover is the one to act (infinite: none).
    fn rollout(
        &self,
        own: &Body,
        first: Command,
        backup: Backup,
        hazards: &[Hazard],
        extra: f64,
    ) -> f64 {
        let dt = self.period_s;
        let p = &self.plant;
        let last = self.last_sent;
        let state = RoverState {
            x: own.x,
            z: own.z,
            heading_deg: own.heading_deg,
            speed: own.speed,
            // As if the powers in effect had been for a while: the yaw lag is short.
            yaw_rate_dps: p.target_yaw_dps(f64::from(last.left - last.right), own.speed),
        };
        let mut drive = DiffDrive::new(*p, state);
        // The last command is in effect now; this one arrives after the dead time.
        drive.command(-p.dead_time_s, wheels(last));
        drive.command(0.0, wheels(first));
        let steps = (self.cfg.horizon_s / dt).ceil().max(1.0) as usize;
        // From this step on only the backup's commands are in effect.
        let backup_from = self.backup_in_effect_s();
        let mut worst = f64::INFINITY;
        for k in 0..steps {
            let t = k as f64 * dt;
            // At a standstill under a backup (whose powers all want speed 0, and which
            // brakes once slow), the rover stays there: nothing it could meet from now on
            // is its to avoid (it neither closes in nor moves).
            if t >= backup_from && drive.state.speed == 0.0 {
                break;
            }
            if k >= 1 {
                drive.command(t, wheels(backup.command(drive.state.speed)));
            }
            drive.step(t, dt);
            let s = &drive.state;
            let (sin, cos) = s.heading_deg.to_radians().sin_cos();
            let (cx, cz) = self.centre(s.x, s.z, sin, cos);
            let (vx, vz) = (s.speed * sin, s.speed * cos);
            let moving = s.speed.abs() > STOP_SPEED;
            let at = t + dt;
            for h in hazards {
                let (rx, rz) = (h.x + h.vx * at - cx, h.z + h.vz * at - cz);
                // Too near, and this rover is the one to act: it is closing in, or it is
                // still moving with a rover in front of it.
                let closing = rx * vx + rz * vz > 0.0;
                if closing || (h.ours && moving) {
                    let gap = rx.hypot(rz) - h.keep - extra;
                    worst = worst.min(gap);
                }
            }
        }
        worst
    }
}

/// A command tried, what it is, and which way it turns (if it turns).
type Candidate = (Command, AvoidState, Option<Backup>);

/// The commands tried at one blend `lambda`: the law's power lowered toward reverse, its
/// steering kept; and the law's command blended toward each backup's.
fn candidates(law: Command, lambda: f64, speed: f64) -> [Candidate; 4] {
    let mean = f64::from(law.left + law.right) / 2.0;
    let shift = lambda * (mean + 100.0);
    let lowered = Command::power(
        power(f64::from(law.left) - shift),
        power(f64::from(law.right) - shift),
    );
    let slow = if mean - shift > 0.0 {
        AvoidState::Slowing
    } else {
        AvoidState::Stopped
    };
    let toward = |b: Backup| {
        let c = b.command(speed);
        Command::power(
            power((1.0 - lambda) * f64::from(law.left) + lambda * f64::from(c.left)),
            power((1.0 - lambda) * f64::from(law.right) + lambda * f64::from(c.right)),
        )
    };
    // Toward the brake: `break(x)` of the blend's share of full strength.
    let brake = Command {
        left: 0,
        right: 0,
        brake: Some(power(100.0 * lambda).max(1)),
    };
    [
        (lowered, slow, None),
        (brake, AvoidState::Stopped, None),
        (
            toward(Backup::Right),
            AvoidState::Steering,
            Some(Backup::Right),
        ),
        (
            toward(Backup::Left),
            AvoidState::Steering,
            Some(Backup::Left),
        ),
    ]
}

/// Every rover keeps right (as ships and roads do): a turn to the left is taken only when
/// no turn to the right, no slowing and no stop is safe. Two rovers that both turn away
/// from each other to their own right pass; two that pick sides by their own laws' wishes
/// may each pass behind where the other was going, and meet.
fn side_cost(turn: Option<Backup>) -> u32 {
    if turn == Some(Backup::Left) {
        // More than any change of the two powers (2 x 200).
        401
    } else {
        0
    }
}

/// How far a candidate is from the law's command: the wheel powers' change.
fn cost(law: Command, c: Command) -> u32 {
    // A brake turns the powers off, and costs its strength on top.
    let brake = c.brake.map_or(0, |x| x.unsigned_abs());
    law.left.abs_diff(c.left) + law.right.abs_diff(c.right) + brake
}

fn power(x: f64) -> i32 {
    x.clamp(-100.0, 100.0).round() as i32
}

/// The wheels a command sets, as the World takes it (`break(x)`: powers off).
fn wheels(c: Command) -> Wheels {
    match c.brake {
        Some(x) => Wheels {
            left: 0.0,
            right: 0.0,
            brake: f64::from(x),
        },
        None => Wheels {
            left: f64::from(c.left),
            right: f64::from(c.right),
            brake: 0.0,
        },
    }
}

/// Least time at which the rover's circle meets a hazard's, both keeping their velocity.
fn ttc(own: &Body, f: &Filter, hazards: &[Hazard]) -> Option<f64> {
    let (sin, cos) = own.heading_deg.to_radians().sin_cos();
    let (cx, cz) = f.centre(own.x, own.z, sin, cos);
    let (vx, vz) = (own.speed * sin, own.speed * cos);
    hazards
        .iter()
        .filter_map(|h| {
            let (rx, rz) = (h.x - cx, h.z - cz);
            let (ux, uz) = (h.vx - vx, h.vz - vz);
            time_to_reach(rx, rz, ux, uz, h.touch)
        })
        .min_by(f64::total_cmp)
}

/// First t >= 0 at which |r + u t| = reach, if ever (0 when already within it).
fn time_to_reach(rx: f64, rz: f64, ux: f64, uz: f64, reach: f64) -> Option<f64> {
    let c = rx * rx + rz * rz - reach * reach;
    if c <= 0.0 {
        return Some(0.0);
    }
    let a = ux * ux + uz * uz;
    let b = rx * ux + rz * uz;
    if b >= 0.0 || a == 0.0 {
        return None;
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    t.is_finite().then_some(t.max(0.0))
}

#[cfg(test)]
mod tests;
