//! Join and leave while a convoy runs (Plexe's join-at-back: request, move into position,
//! join): the gap-closing mode, the side lane a joiner behind another rover passes in, the
//! pull-out of a leaver, and the orders `convoy serve` gives a running Supervisor for them.
//!
//! The law is not changed: it is shown a moved leader. Closing a gap, the leader is shown
//! `gap_ref - optimal` further back along its heading, and `gap_ref` shrinks no faster than
//! the rover can stop in what is left of the gap above `too_close` (see [`safe_closing_mps`]),
//! so the law never approaches faster than that. In a side lane (or pulling out) it is also
//! shown `lateral` to its right.
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

use parking_lot::Mutex;

use crate::band::Band;
use crate::config::RoverId;
use crate::control::Seen;
use crate::plant::RoverParams;
use crate::role::Role;

/// The share of the rover's braking deceleration (`break(100)`, `RoverParams::brake_decel`)
/// a closing rover counts on: the other half is the margin for a leader that brakes too.
const BRAKE_SHARE: f64 = 0.5;
/// Closing speed cap, units/s: about what a rover at top speed (4.18) gains on a Leader at
/// its median speed; nearer, the safe speed is lower.
const MAX_CLOSING_MPS: f64 = 2.0;
/// How fast a rover making room falls back, units/s: slowly, for the rovers behind it
/// (at 0.5 the step in its speed put the one behind it too close for a tick).
const OPENING_MPS: f64 = 0.25;
/// The reference gap stays within this many seconds of closing of the actual gap, so a
/// rover that lags (a joiner parked far behind) is never shown a leader far ahead of it.
const LEAD_S: f64 = 2.0;
/// A side lane is this far to the right of the leader's line, units. The lane is placed
/// off the leader's heading, so in a sharp bend a joiner passing the rover making room
/// came within 4 units of that rover's line: at 5 both safety filters stopped them and the
/// rover behind came too close (seed 46 of the join/leave eval); at 8 the merge took so
/// long that in 21 of 50 episodes the rover making room was still busy 104 s later.
pub const SIDE_LANE: f64 = 6.5;
/// A rover less than this far off another's line is in its lane, units (3/5 of the side
/// lane it first had: the rover is 1.6 wide).
pub const IN_LANE: f64 = 3.0;
/// How fast a rover in the side lane moves over into the chain, units/s.
const MERGE_MPS: f64 = 0.5;
/// A leaver drives in the pull-out lane this long (simulated s) before its last STOP.
const PULL_OUT_S: f64 = 3.0;
/// The pull-out lane is this far off the chain's line, units, and a leaver stops once
/// `PULL_OUT_OUT` off the chain's path: further out than the side lane, so that the safety
/// filters of the rovers that pass the stopped leaver (on a bend, predicted on arcs) do not
/// brake for it. The chain passes a stopped leaver as traffic passes a car on the shoulder;
/// the band binds a follower to the rover it follows, which the leaver no longer is to
/// anyone (a lane of `too_close + 2` kept every passing rover 12 off, but then the rover
/// behind could not be in band again within 20 s in 22 of 46 leaves: docs/control.md).
const PULL_OUT_LANE: f64 = 8.0;
const PULL_OUT_OUT: f64 = 6.0;
/// Pulling out, a leaver keeps `too_close` and this much from the leader it followed.
const PULL_OUT_CLEAR: f64 = 1.0;
/// A leaver is shown its lane at most this far beyond where it is, units: shown the whole
/// lane at once, it held `optimal` to a point 8 off its leader's line while still on it,
/// i.e. it drove up to within sqrt(optimal² - 8²) along the line, 10.9 on a straight.
/// Shown `lead` beyond its offset `l`, it keeps sqrt(optimal² + l² - lead²) from its old
/// leader: the lead is the most that keeps that at `too_close + PULL_OUT_CLEAR`.
const PULL_OUT_MAX_LEAD: f64 = 9.0;
/// A leaver that has not got out of the lane by then stops where it is.
const PULL_OUT_MAX_S: f64 = 30.0;

/// Largest closing speed (units/s) from which the rover stops within `room` units: the
/// reaction (one period and the plant's dead time) at that speed plus the braking distance
/// at `BRAKE_SHARE` of its braking deceleration. Zero when there is no room.
pub fn safe_closing_mps(room: f64, period_s: f64) -> f64 {
    let p = RoverParams::UNITY;
    let a = p.brake_decel * BRAKE_SHARE;
    let t = p.dead_time_s + period_s;
    if room.is_nan() || room <= 0.0 {
        return 0.0;
    }
    // v t + v² / 2a = room
    a * (-t + (t * t + 2.0 * room / a).sqrt())
}

/// What a Supervisor is doing besides following.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Following its leader at the band's distance.
    Follow,
    /// Moving the gap it keeps (`gap_ref`) toward `target`: closing a gap as fast as it can
    /// stop, or falling back to make room. `lateral`: right of the leader's line (a side
    /// lane), moved over to 0 once `merge_when` says the way is clear.
    Gap {
        gap_ref: f64,
        target: f64,
        lateral: f64,
        merge_when: Option<MergeWhen>,
        /// A leaver still ahead in this rover's lane: the gap to it is kept at least at
        /// the optimal distance until it has pulled out.
        blocker: Option<RoverId>,
    },
    /// Pulling out to the right; after `PULL_OUT_S` the Supervisor ends with STOP.
    Leaving { since_s: f64 },
    /// Left: its unit ends.
    Done,
}

/// A joiner in the side lane moves over once `making_room` is at least `room` behind the
/// joiner's leader (it has fallen back), and then hands it `Order::Relink` to the joiner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergeWhen {
    pub making_room: RoverId,
    pub room: f64,
}

/// What the service asks of a running Supervisor; taken at its next tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Order {
    /// Follow `leader` from now on, closing the gap to it (or to `target`) in gap mode.
    Relink {
        leader: RoverId,
        name: String,
        lateral: f64,
        merge_when: Option<MergeWhen>,
        /// The rover that left from between them, still pulling out ahead.
        after_leave: Option<RoverId>,
    },
    /// Keep `extra` units more than the band's optimal behind the leader (make room).
    FallBack { extra: f64 },
    /// Pull out to the side and stop; `behind` is the rover that followed it (it pulls
    /// away from the line that rover drives to its new leader).
    Leave { behind: Option<RoverId> },
}

/// One Supervisor's mailbox, shared with the service.
#[derive(Debug, Default)]
pub struct Orders {
    queue: Mutex<Vec<Order>>,
    /// Set while it closes, falls back, merges or leaves: the service refuses another
    /// join or leave that involves it.
    busy: AtomicBool,
    /// Set once it has left (its unit ended).
    gone: AtomicBool,
    /// The [`Role`] of the latest order (a `Role as u8`), shown while `busy`.
    role: AtomicU8,
}

impl Orders {
    /// Sends `order`, the rover's role shown as that order's kind says (a re-link, a
    /// fall-back, a leave).
    pub fn send(&self, order: Order) {
        let role = match order {
            Order::Relink { .. } => Role::Relinked,
            Order::FallBack { .. } => Role::MakingRoom,
            Order::Leave { .. } => Role::Leaving,
        };
        self.send_as(order, role);
    }
    /// Sends `order` with the role shown until it is carried out (a joiner's first
    /// re-link is `Joining`).
    pub fn send_as(&self, order: Order, role: Role) {
        self.role.store(role as u8, Ordering::SeqCst);
        self.busy.store(true, Ordering::SeqCst);
        self.queue.lock().push(order);
    }
    pub fn busy(&self) -> bool {
        self.busy.load(Ordering::SeqCst)
    }
    /// What the rover is doing now: left, the role of the order it carries out, or
    /// following.
    pub fn role(&self) -> Role {
        if self.gone() {
            Role::Left
        } else if self.busy() {
            Role::from_u8(self.role.load(Ordering::SeqCst))
        } else {
            Role::Following
        }
    }
    pub fn gone(&self) -> bool {
        self.gone.load(Ordering::SeqCst)
    }
    pub(super) fn take(&self) -> Vec<Order> {
        std::mem::take(&mut *self.queue.lock())
    }
    pub(super) fn set_busy(&self, busy: bool) {
        self.busy.store(busy, Ordering::SeqCst);
    }
    pub(super) fn set_gone(&self) {
        self.gone.store(true, Ordering::SeqCst);
        self.busy.store(false, Ordering::SeqCst);
    }
}

/// What one tick of a maneuver shows the law, and what it leads to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaped {
    pub leader: Seen,
    /// The mode after this tick.
    pub mode: Mode,
    /// Command STOP this tick whatever the law says.
    pub stop: bool,
}

/// The pure step: given the leader as seen, the actual gap, the distance to a leaver still
/// ahead in the lane (infinite when none; for a leaver, its distance from the chain's
/// path), the band, the optimal distance, the period, the
/// time and whether the merge condition holds, what the law is shown. `away` is, for a
/// leaver, the unit vector off the chain's line on its side.
#[allow(clippy::too_many_arguments)]
pub fn shape(
    mode: Mode,
    leader: Seen,
    own: (f64, f64),
    away: (f64, f64),
    gap: f64,
    blocked_at: f64,
    band: &Band,
    optimal: f64,
    period_s: f64,
    now_s: f64,
    room_made: bool,
) -> Shaped {
    // `back` is toward the follower, along the line between them, so the bearing the law
    // steers by is the real leader's: a re-link or a closing gap turns nobody sharply
    // (moved back along the leader's heading instead, a leader in a bend showed a point
    // off the path, and the follower swerved and slowed with a rover close behind it).
    // `right` is across the leader's heading.
    let moved = |back: f64, right: f64, speed_add: f64| {
        let h = leader.heading_deg.to_radians();
        let (dx, dz) = (own.0 - leader.x, own.1 - leader.z);
        let d = dx.hypot(dz);
        let (ux, uz) = if d > 1e-6 {
            (dx / d, dz / d)
        } else {
            (-h.sin(), -h.cos())
        };
        Seen {
            x: leader.x + back * ux + right * h.cos(),
            z: leader.z + back * uz - right * h.sin(),
            speed: leader.speed + speed_add,
            ..leader
        }
    };
    match mode {
        Mode::Follow => Shaped {
            leader,
            mode,
            stop: false,
        },
        Mode::Done => Shaped {
            leader,
            mode,
            stop: true,
        },
        Mode::Leaving { since_s } => {
            // Out of the lane: `blocked_at` is, for a leaver, its distance from the path
            // its leader drove since the leave (the path the chain behind drives). It stops
            // only once most of the pull-out lane away from it (stopped on a bend where the
            // path curved toward it, it held the rover behind, whose safety filter would
            // not pass it), or after `PULL_OUT_MAX_S` whatever.
            let clear = band.too_close + PULL_OUT_CLEAR;
            let out = blocked_at >= PULL_OUT_OUT;
            let t = now_s - since_s;
            let done = (out && t >= PULL_OUT_S) || t >= PULL_OUT_MAX_S;
            // Its offset off the chain's line (through its leader, across `away`).
            let l = ((own.0 - leader.x) * away.0 + (own.1 - leader.z) * away.1).max(0.0);
            let lead = (optimal * optimal + l * l - clear * clear)
                .max(0.0)
                .sqrt()
                .min(PULL_OUT_MAX_LEAD);
            let lateral = (l + lead).min(PULL_OUT_LANE);
            Shaped {
                // The leader shown `lateral` off the chain's line, on the side `away`.
                leader: Seen {
                    x: leader.x + lateral * away.0,
                    z: leader.z + lateral * away.1,
                    ..leader
                },
                mode: if done { Mode::Done } else { mode },
                stop: done,
            }
        }
        Mode::Gap {
            gap_ref,
            target,
            lateral,
            merge_when,
            blocker,
        } => {
            let gap = if gap.is_finite() { gap } else { gap_ref };
            // A leaver still in the lane, moving, is kept at the optimal distance, as a
            // leader.
            let room = (gap - band.too_close).min(blocked_at - optimal);
            let blocker = blocker.filter(|_| blocked_at.is_finite());
            let (gap_ref, speed_add) = if target < gap_ref {
                let rate = MAX_CLOSING_MPS.min(safe_closing_mps(room, period_s));
                let lowest = (gap - rate * LEAD_S).max(target);
                let next = (gap_ref - rate * period_s).max(target);
                // Never shown a leader further off than it is (less what it may close).
                (next.max(lowest).min(gap_ref), rate)
            } else if target > gap_ref {
                ((gap_ref + OPENING_MPS * period_s).min(target), -OPENING_MPS)
            } else {
                (gap_ref, 0.0)
            };
            let in_band = gap > band.too_close && gap < band.too_far;
            let (lateral, merge_when) = match merge_when {
                Some(_) if room_made && in_band => {
                    ((lateral - MERGE_MPS * period_s).max(0.0), None)
                }
                Some(m) => (lateral, Some(m)),
                None if lateral > 0.0 => ((lateral - MERGE_MPS * period_s).max(0.0), None),
                None => (lateral, None),
            };
            let settled = target <= optimal + 1e-9
                && gap_ref <= target + 1e-9
                && lateral == 0.0
                && merge_when.is_none()
                && blocker.is_none()
                && in_band;
            Shaped {
                leader: moved(gap_ref - optimal, lateral, speed_add),
                mode: if settled {
                    Mode::Follow
                } else {
                    Mode::Gap {
                        gap_ref,
                        target,
                        lateral,
                        merge_when,
                        blocker,
                    }
                },
                stop: false,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_role_shown_is_the_latest_order_s_until_it_is_carried_out() {
        let o = Orders::default();
        assert_eq!(o.role(), Role::Following);
        o.send(Order::FallBack { extra: 1.0 });
        assert_eq!(o.role(), Role::MakingRoom);
        o.send(Order::Leave { behind: None });
        assert_eq!(o.role(), Role::Leaving);
        let relink = Order::Relink {
            leader: RoverId::LEADER,
            name: "Leader".into(),
            lateral: 0.0,
            merge_when: None,
            after_leave: None,
        };
        o.send(relink.clone());
        assert_eq!(o.role(), Role::Relinked);
        o.send_as(relink, Role::Joining);
        assert_eq!(o.role(), Role::Joining);
        o.set_busy(false);
        assert_eq!(o.role(), Role::Following);
        o.set_gone();
        assert_eq!(o.role(), Role::Left);
    }

    const BAND: Band = Band {
        too_close: 12.0,
        too_far: 15.0,
    };

    fn ahead(z: f64, speed: f64) -> Seen {
        Seen {
            x: 0.0,
            z,
            heading_deg: 0.0,
            speed,
            intent_accel: 0.0,
        }
    }

    /// One step with the leader at (0, `z`) heading north at 2 units/s, the follower
    /// `gap` behind it on its line, a leaver `blocked_at` ahead (or off the path).
    fn step(mode: Mode, z: f64, gap: f64, blocked_at: f64, now_s: f64, room_made: bool) -> Shaped {
        shape(
            mode,
            ahead(z, 2.0),
            (0.0, z - gap),
            (1.0, 0.0),
            gap,
            blocked_at,
            &BAND,
            BAND.optimal(),
            0.1,
            now_s,
            room_made,
        )
    }

    fn closing(gap_ref: f64, lateral: f64, merge_when: Option<MergeWhen>) -> Mode {
        Mode::Gap {
            gap_ref,
            target: BAND.optimal(),
            lateral,
            merge_when,
            blocker: None,
        }
    }

    #[test]
    fn the_closing_speed_lets_the_rover_stop_in_the_room_left() {
        let p = RoverParams::UNITY;
        for room in [0.5, 2.0, 10.0, 40.0] {
            let v = safe_closing_mps(room, 0.1);
            let stop = v * (p.dead_time_s + 0.1) + v * v / (2.0 * p.brake_decel * BRAKE_SHARE);
            assert!((stop - room).abs() < 1e-9, "room {room}: {stop}");
        }
        assert_eq!(safe_closing_mps(-1.0, 0.1), 0.0);
        assert_eq!(safe_closing_mps(f64::NAN, 0.1), 0.0);
    }

    /// A joiner 40 behind a leader at steady speed: the gap it is shown shrinks at most at
    /// the safe rate and ends at the optimal distance, and the mode turns to Follow in band.
    #[test]
    fn a_gap_closes_no_faster_than_it_can_stop_then_follows() {
        let optimal = BAND.optimal();
        let mut mode = closing(40.0, 0.0, None);
        // The follower tracks what it is shown with a lag of one tick.
        let mut gap = 40.0;
        let mut ticks = 0;
        while mode != Mode::Follow {
            let s = step(mode, 100.0, gap, f64::INFINITY, 0.0, false);
            let shown = 100.0 - s.leader.z + optimal;
            assert!(shown <= gap + 1e-9, "shown {shown} beyond the gap {gap}");
            assert!(s.leader.x.abs() < 1e-9, "the bearing is the real leader's");
            let closing = s.leader.speed - 2.0;
            assert!(closing <= safe_closing_mps(gap - BAND.too_close, 0.1) + 1e-9);
            assert!(closing <= MAX_CLOSING_MPS);
            if let Mode::Gap { gap_ref, .. } = s.mode {
                gap = gap_ref;
            }
            mode = s.mode;
            ticks += 1;
            assert!(ticks < 10_000, "never settled");
        }
        // 26.5 units at 2 units/s at most, slower near the end.
        assert!(ticks >= 133, "{ticks}");
    }

    /// Behind a leaver still in its lane at the optimal distance, a re-linked
    /// follower is shown no closer leader; once the leaver is out, it closes.
    #[test]
    fn a_leaver_in_the_lane_holds_the_gap() {
        let optimal = BAND.optimal();
        let mode = Mode::Gap {
            gap_ref: 27.0,
            target: optimal,
            lateral: 0.0,
            merge_when: None,
            blocker: Some(RoverId(2)),
        };
        let s = step(mode, 100.0, 27.0, BAND.optimal(), 0.0, false);
        assert_eq!(s.leader.speed, 2.0, "no closing speed");
        assert!(matches!(s.mode, Mode::Gap { gap_ref, blocker: Some(_), .. } if gap_ref == 27.0));
        let s = step(mode, 100.0, 27.0, f64::INFINITY, 0.0, false);
        assert!(s.leader.speed > 2.0);
        assert!(matches!(s.mode, Mode::Gap { gap_ref, blocker: None, .. } if gap_ref < 27.0));
    }

    #[test]
    fn a_side_lane_waits_for_room_then_merges() {
        let optimal = BAND.optimal();
        let m = MergeWhen {
            making_room: RoverId(2),
            room: 26.0,
        };
        let mode = closing(optimal, SIDE_LANE, Some(m));
        let s = step(mode, 50.0, optimal, f64::INFINITY, 0.0, false);
        assert_eq!(s.mode, mode, "no room yet: it stays in its lane");
        assert!((s.leader.x - SIDE_LANE).abs() < 1e-9);
        let mut mode = mode;
        for _ in 0..200 {
            mode = step(mode, 50.0, optimal, f64::INFINITY, 0.0, true).mode;
        }
        assert_eq!(mode, Mode::Follow);
    }

    /// Pulling out, a leaver that holds `optimal` to the leader it is shown keeps
    /// `too_close + PULL_OUT_CLEAR` from its old leader wherever it is between the chain's
    /// line and the lane, and is shown the lane's end once near it.
    #[test]
    fn a_leaver_is_shown_no_point_that_draws_it_near_its_old_leader() {
        let optimal = BAND.optimal();
        let clear = BAND.too_close + PULL_OUT_CLEAR;
        let mode = Mode::Leaving { since_s: 0.0 };
        let lane = PULL_OUT_LANE;
        let mut widest: f64 = 0.0;
        for k in 0..=80 {
            let l = f64::from(k) * 0.1;
            // The leaver `l` to the right of the leader's line, `optimal` behind it.
            let s = shape(
                mode,
                ahead(100.0, 2.0),
                (l, 100.0 - optimal),
                (1.0, 0.0),
                optimal,
                l,
                &BAND,
                optimal,
                0.1,
                1.0,
                false,
            );
            let shown = s.leader.x;
            assert!(
                shown >= l - 1e-9 && shown <= lane + 1e-9,
                "l {l}: shown {shown}"
            );
            // Where holding `optimal` to the shown point puts it nearest the leader: on
            // the circle around it, at its own offset `l` (the law steers at the point).
            let along = (optimal * optimal - (shown - l).powi(2)).sqrt();
            let to_old = (along.powi(2) + l * l).sqrt();
            assert!(
                to_old >= clear - 1e-6,
                "l {l}: {to_old} from its old leader"
            );
            widest = widest.max(shown);
        }
        assert!(
            (widest - lane).abs() < 1e-9,
            "never shown the lane: {widest}"
        );
    }

    /// A leaver pulls out; it stops once clear of the chain's path and past the pull-out
    /// time, and not while still near the path (unless that takes `PULL_OUT_MAX_S`).
    #[test]
    fn a_leaver_pulls_out_then_stops_only_once_clear() {
        let optimal = BAND.optimal();
        let clear = BAND.too_close + PULL_OUT_CLEAR;
        let mode = Mode::Leaving { since_s: 10.0 };
        let s = step(mode, 50.0, optimal, 1.0, 12.0, false);
        assert!(
            !s.stop && s.leader.x > 0.0,
            "shown its leader to the side `away`"
        );
        let s = step(mode, 50.0, optimal, 1.0, 20.0, false);
        assert!(!s.stop, "still on the path");
        let s = step(mode, 50.0, optimal, clear, 20.0, false);
        assert!(s.stop);
        assert_eq!(s.mode, Mode::Done);
        let s = step(mode, 50.0, optimal, 1.0, 10.0 + PULL_OUT_MAX_S, false);
        assert!(s.stop, "stopped after the longest pull-out whatever");
    }
}
