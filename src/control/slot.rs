//! Formation slots: a place measured along the path a leader drove (`behind` units of arc
//! length back, `lateral` to the right of it), the follower's error from it, and the point
//! the law is given as its "leader" so that the law's spacing error is the slot's.
use super::path::{PathHistory, PathSample};
use super::Seen;

/// How far ahead of its slot, along the slot's path, a slotted follower steers, units. The
/// leader is 13.5 ahead on its own path, but a point on the slot's path (offset sideways)
/// needs the path's direction there, which is known without lag only a chord's half width
/// (5 units) behind the leader's newest pose; 8 ahead of a slot 13.5 back leaves that.
/// Shorter is quicker to correct a lateral error and noisier (the point's noise over its
/// distance is the bearing's).
pub const STEER_AHEAD: f64 = 8.0;

/// A follower's place in a formation, relative to the path its leader drove.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// Arc length back along the leader's path, units (> 0).
    pub behind: f64,
    /// Offset to the right of the path (left when negative), units.
    pub lateral: f64,
}

/// Where a slot is at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotPoint {
    pub x: f64,
    pub z: f64,
    /// Direction of the leader's path at the slot, degrees clockwise from +z.
    pub heading_deg: f64,
    /// The slot's speed per unit of the leader's: a slot on the outside of a turn moves
    /// faster than the leader did (1 - lateral * curvature).
    pub speed_ratio: f64,
}

/// How far a follower is from its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotError {
    /// Distance from the slot point, signed by the along-track part: positive when the
    /// follower is behind the slot (too far), negative when ahead of it (too close).
    pub signed: f64,
    /// Along the path's direction at the slot, positive when the follower is behind it.
    pub along: f64,
    /// Across it, positive when the follower is to the right of the slot.
    pub lateral: f64,
}

impl Slot {
    /// The slot on `path` (the leader's), `None` before the leader's first pose.
    pub fn locate(&self, path: &PathHistory) -> Option<SlotPoint> {
        let PathSample {
            x,
            z,
            heading_deg,
            curvature,
        } = path.behind(self.behind)?;
        let (s, c) = heading_deg.to_radians().sin_cos();
        // Right of a heading h (clockwise from +z) is (cos h, -sin h).
        Some(SlotPoint {
            x: x + self.lateral * c,
            z: z - self.lateral * s,
            heading_deg,
            speed_ratio: (1.0 - self.lateral * curvature).max(0.0),
        })
    }

    /// Where a follower in this slot steers: the point of the slot's path (the leader's,
    /// offset by `lateral`) [`STEER_AHEAD`] ahead of the slot, or at the leader's newest
    /// pose for a slot closer behind than that. Pure pursuit of a point on a circle keeps
    /// to the circle, so the slot survives a turn without cutting its corner.
    pub fn steer_point(&self, path: &PathHistory) -> Option<(f64, f64)> {
        let ahead = Slot {
            behind: (self.behind - STEER_AHEAD).max(0.0),
            lateral: self.lateral,
        };
        ahead.locate(path).map(|p| (p.x, p.z))
    }

    /// Where this slot lies in a straight formation, relative to its leader there (x to the
    /// right, z forward): what validation compares slots by.
    pub fn nominal_offset(&self) -> (f64, f64) {
        (self.lateral, -self.behind)
    }
}

impl SlotPoint {
    fn axes(&self) -> ((f64, f64), (f64, f64)) {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        ((s, c), (c, -s))
    }

    /// The follower at (x, z) against this slot.
    pub fn error_of(&self, x: f64, z: f64) -> SlotError {
        let (fwd, right) = self.axes();
        let (dx, dz) = (self.x - x, self.z - z);
        let along = dx * fwd.0 + dz * fwd.1;
        let lateral = -(dx * right.0 + dz * right.1);
        let d = dx.hypot(dz);
        SlotError {
            signed: if along < 0.0 { -d } else { d },
            along,
            lateral,
        }
    }

    /// What the law is shown as its leader: the slot point moved `optimal` forward along
    /// the path's direction there, with the leader's speed scaled to the slot's. A follower
    /// `e` behind its slot is then `optimal + e` from this point (to first order in its
    /// lateral error), so the law's spacing error is the along-track slot error, and it
    /// steers toward a point on the slot's tangent, `optimal` ahead: pure pursuit of the
    /// slot's path (docs/control.md, "Formations").
    pub fn as_leader(&self, leader: Seen, optimal: f64) -> Seen {
        let (fwd, _) = self.axes();
        Seen {
            x: self.x + optimal * fwd.0,
            z: self.z + optimal * fwd.1,
            heading_deg: self.heading_deg,
            speed: leader.speed * self.speed_ratio,
            intent_accel: leader.intent_accel * self.speed_ratio,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight_north(len: f64) -> PathHistory {
        let mut h = PathHistory::new(30.0);
        let mut z = 0.0;
        while z <= len {
            h.push(0.0, z, 0.0);
            z += 0.25;
        }
        h
    }

    #[test]
    fn a_slot_is_back_along_the_path_and_to_its_right() {
        let h = straight_north(40.0);
        let slot = Slot {
            behind: 13.5,
            lateral: -6.0,
        };
        let p = slot.locate(&h).unwrap();
        assert!(
            (p.x + 6.0).abs() < 1e-9 && (p.z - 26.5).abs() < 1e-9,
            "{p:?}"
        );
        assert!((p.speed_ratio - 1.0).abs() < 1e-12);
        // Heading east: right is south.
        let mut e = PathHistory::new(30.0);
        e.push(0.0, 0.0, 90.0);
        let p = Slot {
            behind: 10.0,
            lateral: 2.0,
        }
        .locate(&e)
        .unwrap();
        assert!(
            (p.x + 10.0).abs() < 1e-9 && (p.z + 2.0).abs() < 1e-9,
            "{p:?}"
        );
    }

    #[test]
    fn the_error_is_signed_along_the_track_and_lateral_to_the_right() {
        let p = SlotPoint {
            x: 0.0,
            z: 0.0,
            heading_deg: 0.0,
            speed_ratio: 1.0,
        };
        let behind = p.error_of(0.0, -2.0);
        assert_eq!(
            (behind.signed, behind.along, behind.lateral),
            (2.0, 2.0, 0.0)
        );
        let ahead_right = p.error_of(4.0, 3.0);
        assert_eq!(
            (ahead_right.signed, ahead_right.along, ahead_right.lateral),
            (-5.0, -3.0, 4.0)
        );
    }

    #[test]
    fn the_law_sees_the_slot_error_as_its_spacing_error() {
        let p = SlotPoint {
            x: 3.0,
            z: 1.0,
            heading_deg: 30.0,
            speed_ratio: 1.2,
        };
        let leader = Seen {
            speed: 2.0,
            intent_accel: 0.5,
            ..Seen::default()
        };
        let v = p.as_leader(leader, 13.5);
        // A follower 1.5 behind its slot, on the track.
        let (s, c) = 30f64.to_radians().sin_cos();
        let (fx, fz) = (p.x - 1.5 * s, p.z - 1.5 * c);
        let d = (v.x - fx).hypot(v.z - fz);
        assert!((d - 13.5 - p.error_of(fx, fz).along).abs() < 1e-9, "{d}");
        assert!((v.speed - 2.4).abs() < 1e-12 && (v.intent_accel - 0.6).abs() < 1e-12);
    }

    #[test]
    fn the_outer_slot_of_a_turn_moves_faster() {
        // A right turn: the left (negative lateral) side is the outside.
        let mut h = PathHistory::new(30.0);
        let (mut x, mut z, mut head) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..300 {
            h.push(x, z, head);
            head += 1.0;
            x += 0.25 * head.to_radians().sin();
            z += 0.25 * head.to_radians().cos();
        }
        let r = 0.25 / 1f64.to_radians();
        let outer = Slot {
            behind: 13.5,
            lateral: -6.0,
        }
        .locate(&h)
        .unwrap();
        assert!(
            (outer.speed_ratio - (1.0 + 6.0 / r)).abs() < 0.05,
            "{} vs {}",
            outer.speed_ratio,
            1.0 + 6.0 / r
        );
    }
}
