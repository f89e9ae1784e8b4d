//! A Supervisor's part in a join or a leave: the service's orders taken at its tick, the
//! moved leader its law is shown ([`maneuver::shape`]), a leaver's pull-out and a joiner's
//! hand-over to the rover that made room for it.
use std::sync::Arc;

use tracing::info;

use super::maneuver::{self, Mode, Order, Orders, Shaped};
use super::Supervisor;
use crate::board::Pose;
use crate::config::RoverId;
use crate::control::{leader_in_follower_frame, Seen};

/// A leaver moving slower than this (units/s) has stopped: the rover behind passes it.
const LEAVER_STOPPED_MPS: f64 = 0.2;
/// Sine of the angle between the leader's heading and the line to it from the rover behind a
/// leaver above which the chain is on a bend (3 degrees): the leaver pulls out to its outside.
const BEND_SIN: f64 = 0.052;
/// A joiner keeps this many ticks of its leader's path while it waits to hand over.
const JOINER_TRAIL: usize = 200;
/// A joiner is in line once this near its leader's path, units.
const IN_LINE: f64 = 1.0;
/// ... and at least this much more than `too_close` ahead of the rover that made room.
const HAND_OVER_MARGIN: f64 = 1.5;
/// The longest a joiner waits, shown in line, to hand over, simulated s.
const HAND_OVER_MAX_S: f64 = 20.0;

/// Distance from (x, z) to the polyline `path` (infinite for an empty one).
fn distance_to_path(path: &[(f64, f64)], x: f64, z: f64) -> f64 {
    let point = |&(px, pz): &(f64, f64)| (px - x).hypot(pz - z);
    let mut best = path.first().map_or(f64::INFINITY, point);
    for w in path.windows(2) {
        let ((ax, az), (bx, bz)) = (w[0], w[1]);
        let (dx, dz) = (bx - ax, bz - az);
        let len2 = dx * dx + dz * dz;
        let u = if len2 > 0.0 {
            (((x - ax) * dx + (z - az) * dz) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((ax + u * dx - x).hypot(az + u * dz - z));
    }
    best
}

impl Supervisor {
    /// From now on it takes join and leave orders from `orders`.
    pub fn attach_orders(&mut self, orders: Arc<Orders>) {
        self.orders = Some(orders);
    }

    /// Once merged from the side lane, `order` goes to `to` (the rover that made room).
    pub fn on_merged(&mut self, to: Arc<Orders>, order: Order) {
        self.on_merged = Some((to, order));
    }

    /// What it is doing besides following.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Takes the service's orders, if any (at the start of `act`; an in-process episode
    /// calls it before `decide`).
    pub fn take_orders(&mut self) {
        let Some(orders) = &self.orders else {
            return;
        };
        for order in orders.take() {
            let gap_now = self.gap_to(self.leader);
            match order {
                Order::Relink {
                    leader,
                    name,
                    lateral,
                    merge_when,
                    after_leave,
                } => {
                    info!(rover = %self.rows.rover, from = %self.rows.leader, to = %name, "re-linked: closing the gap");
                    self.leader = leader;
                    self.forget_trail();
                    self.rows.leader = name;
                    self.making_room = merge_when.map(|m| (m.making_room, None));
                    self.leave_trail.clear();
                    let gap = self.gap_to(leader).unwrap_or(self.optimal);
                    self.mode = Mode::Gap {
                        gap_ref: gap.max(self.optimal),
                        target: self.optimal,
                        lateral,
                        merge_when,
                        blocker: after_leave,
                    };
                }
                Order::FallBack { extra } => {
                    info!(rover = %self.rows.rover, extra, "making room behind its leader");
                    let gap = gap_now.unwrap_or(self.optimal);
                    self.mode = Mode::Gap {
                        gap_ref: gap.max(self.optimal),
                        target: self.optimal + extra,
                        lateral: 0.0,
                        merge_when: None,
                        blocker: None,
                    };
                }
                Order::Leave { behind } => {
                    self.leave_behind = behind;
                    self.leave_side = 0.0;
                    info!(rover = %self.rows.rover, "leaving: pulling out to the side, then STOP");
                    self.mode = Mode::Leaving {
                        since_s: self.sampled.map_or(0.0, |(_, t)| t),
                    };
                    self.leave_trail.clear();
                }
            }
        }
    }

    /// Distance from its latest sample to `to`'s pose on the board.
    fn gap_to(&self, to: RoverId) -> Option<f64> {
        let (own, _) = self.sampled?;
        let p = self.board.read(to)?;
        Some((p.x - own.x).hypot(p.z - own.z))
    }

    /// The acceleration it tells the rover behind it means to make. Closing a gap, making
    /// room or merging, the law is shown a moved leader and asks for more than the rover
    /// gives (2 to 3.8 units/s² published against some 0.3 made, while closing after a
    /// leave), and the rover behind, which takes it as feed-forward, came too close: then
    /// only a braking intent is passed on.
    pub(super) fn published_intent(&self) -> f64 {
        let intent = self.controller.intent_accel();
        match self.mode {
            Mode::Gap { .. } => intent.min(0.0),
            _ => intent,
        }
    }

    /// One tick of a join or a leave: what the law is shown, and the mode it leads to.
    pub(super) fn shape(&mut self, seen: Seen, own: &Pose, leader: &Pose, t: f64) -> Shaped {
        let gap = (leader.x - own.x).hypot(leader.z - own.z);
        let room_made = match self.mode {
            Mode::Gap {
                merge_when: Some(m),
                ..
            } => self
                .board
                .read(m.making_room)
                .is_some_and(|p| (p.x - leader.x).hypot(p.z - leader.z) >= m.room),
            _ => false,
        };
        let was_waiting = matches!(
            self.mode,
            Mode::Gap {
                merge_when: Some(_),
                ..
            }
        );
        // A leaver still ahead in this rover's lane and moving (once stopped, the safety
        // filter passes it wherever it is).
        let blocked_at = match self.mode {
            Mode::Gap {
                blocker: Some(b), ..
            } => self.board.read(b).map_or(f64::INFINITY, |p| {
                let v = leader_in_follower_frame(own.x, own.z, own.heading_deg, p.x, p.z);
                if v.z > 0.0 && v.x.abs() < maneuver::IN_LANE && p.speed.abs() > LEAVER_STOPPED_MPS
                {
                    v.distance
                } else {
                    f64::INFINITY
                }
            }),
            Mode::Leaving { .. } => {
                // At most a minute of the path at 10 Hz: a leaver is out long before.
                if self.leave_trail.len() < 600 {
                    self.leave_trail.push((leader.x, leader.z));
                }
                // Where the chain behind drives: the line from the rover that followed it
                // to its new leader (this leader), then the path this leader drove.
                let line: Vec<(f64, f64)> = self
                    .leave_behind
                    .and_then(|b| self.board.read(b))
                    .map(|p| vec![(p.x, p.z), (leader.x, leader.z)])
                    .unwrap_or_default();
                distance_to_path(&self.leave_trail, own.x, own.z)
                    .min(distance_to_path(&line, own.x, own.z))
            }
            _ => {
                if self.on_merged.is_some() {
                    // A joiner waiting to hand over: the path its leader drove lately
                    // (the stretch it is on, some 6 s behind its leader).
                    if self.leave_trail.len() >= JOINER_TRAIL {
                        self.leave_trail.remove(0);
                    }
                    self.leave_trail.push((leader.x, leader.z));
                }
                f64::INFINITY
            }
        };
        let away = match (
            self.mode,
            self.leave_behind.and_then(|b| self.board.read(b)),
        ) {
            (Mode::Leaving { .. }, Some(b)) => {
                // Across the line from the rover behind to the leader, on the outside of
                // the bend the leader is driving (the side its heading turns away from),
                // else on the side the leaver is already on (right when on the line).
                // Chosen once: changing sides would cross the chain's path. On the inside
                // of a bend, it pulled out toward where its old leader was going.
                let (dx, dz) = (leader.x - b.x, leader.z - b.z);
                let d = dx.hypot(dz).max(1e-6);
                let (nx, nz) = (dz / d, -dx / d);
                if self.leave_side == 0.0 {
                    let h = leader.heading_deg.to_radians();
                    let turn = h.sin() * nx + h.cos() * nz;
                    let side = (own.x - b.x) * nx + (own.z - b.z) * nz;
                    self.leave_side = if turn > BEND_SIN {
                        -1.0
                    } else if turn < -BEND_SIN {
                        1.0
                    } else if side < 0.0 {
                        -1.0
                    } else {
                        1.0
                    };
                }
                (self.leave_side * nx, self.leave_side * nz)
            }
            _ => {
                let h = leader.heading_deg.to_radians();
                (h.cos(), -h.sin())
            }
        };
        let s = maneuver::shape(
            self.mode,
            seen,
            (own.x, own.z),
            away,
            gap,
            blocked_at,
            &self.rows.band,
            self.optimal,
            self.rows.period_s,
            t,
            room_made,
        );
        if was_waiting
            && !matches!(
                s.mode,
                Mode::Gap {
                    merge_when: Some(_),
                    ..
                }
            )
        {
            info!(rover = %self.rows.rover, "room made: moving over into the chain");
        }
        // The rover that made room re-links only once the joiner is in line in front of
        // it: re-linked while the joiner was still moving over, it turned hard toward a
        // leader a side lane off its line, slowed, and the rover behind came too close.
        let shown_in_line = match s.mode {
            Mode::Follow => true,
            Mode::Gap {
                lateral,
                merge_when: None,
                ..
            } => lateral == 0.0,
            _ => false,
        };
        let mut s = s;
        let in_line = shown_in_line && self.on_merged.is_some() && self.joiner_in_line(own, t);
        if shown_in_line && self.on_merged.is_some() && !in_line && s.mode == Mode::Follow {
            // Shown its leader itself already, but still off the line or too near the
            // rover that made room: it keeps following in gap mode (the same leader shown,
            // no closing) so the hand-over is looked at again next tick.
            s.mode = Mode::Gap {
                gap_ref: self.optimal,
                target: self.optimal,
                lateral: 0.0,
                merge_when: None,
                blocker: None,
            };
        }
        if in_line {
            if let Some((to, order)) = self.on_merged.take() {
                info!(rover = %self.rows.rover, "in line: the rover that made room follows it now");
                to.send(order);
            }
        }
        if s.mode != self.mode {
            match s.mode {
                Mode::Follow => {
                    info!(rover = %self.rows.rover, leader = %self.rows.leader, "in band: following normally");
                    if let Some(o) = &self.orders {
                        o.set_busy(false);
                    }
                }
                Mode::Done => {
                    info!(rover = %self.rows.rover, "left the convoy: STOP");
                }
                _ => {}
            }
        }
        self.mode = s.mode;
        s
    }

    /// Whether a joiner whose shown side lane is down to 0 is really in line in front of the
    /// rover that made room, so that this rover can re-link to it without turning hard
    /// (re-linked with the joiner still 4 units off its line, it turned and slowed, and the
    /// rover behind it came too close) nor start too near it. The joiner trails its shown
    /// lane by seconds; after `HAND_OVER_MAX_S` it is handed over whatever.
    fn joiner_in_line(&mut self, own: &Pose, t: f64) -> bool {
        let Some((behind, since)) = self.making_room else {
            return true;
        };
        let since = since.unwrap_or(t);
        self.making_room = Some((behind, Some(since)));
        if t - since >= HAND_OVER_MAX_S {
            return true;
        }
        let off_path = distance_to_path(&self.leave_trail, own.x, own.z);
        // (`gap_to` has no sample here: `decide` took it.)
        let apart = self
            .board
            .read(behind)
            .map_or(0.0, |p| (p.x - own.x).hypot(p.z - own.z));
        off_path <= IN_LINE && apart >= self.rows.band.too_close + HAND_OVER_MARGIN
    }

    /// Whether it has left the convoy (its unit ends); the service hears of it.
    pub fn left(&self) -> bool {
        let left = self.mode == Mode::Done;
        if let (true, Some(o)) = (left, &self.orders) {
            o.set_gone();
        }
        left
    }
}
