//! A chain follower's way through a field of rocks: the point of the path its leader drove
//! that it steers at, so that it passes each rock where its leader did instead of cutting
//! the chord to where its leader is now (docs/control.md, "Safety layer").
use super::path::PathHistory;

/// Arc length of the leader's path a trail keeps, units: a follower that has fallen further
/// behind than this steers at the oldest point kept (or the straight line before it).
pub const TRAIL_REACH: f64 = 60.0;

/// How far ahead of the follower's nearest point on the trail it steers, units. Pure
/// pursuit of a point `L` ahead on an arc of radius R cuts inside it by about L^2 / (8 R):
/// 6 units cut a Leader's 10-unit swerve round a rock by 0.45, well inside the margin it
/// keeps; shorter would follow the fixes' noise.
pub const TRAIL_AHEAD: f64 = 6.0;

/// The leader's path as a follower without a slot tracks it.
#[derive(Debug, Clone)]
pub struct Trail {
    path: PathHistory,
}

impl Default for Trail {
    fn default() -> Self {
        Self::new()
    }
}

impl Trail {
    pub fn new() -> Self {
        Self {
            path: PathHistory::new(TRAIL_REACH),
        }
    }

    /// The leader's newest pose (the board's).
    pub fn push(&mut self, x: f64, z: f64, heading_deg: f64) {
        self.path.push(x, z, heading_deg);
    }

    /// Where a follower at (x, z) steers: [`TRAIL_AHEAD`] along the trail from its nearest
    /// point on it (the leader's newest pose at most); `None` before the leader's first pose.
    pub fn steer_point(&self, x: f64, z: f64) -> Option<(f64, f64)> {
        let behind = self.path.nearest_behind(x, z)?;
        self.path
            .behind((behind - TRAIL_AHEAD).max(0.0))
            .map(|p| (p.x, p.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A leader that drove a right-angle corner round a rock at the origin: north along
    /// x = -8 up to z = 0, then east along z = 0. The trail keeps the follower on the
    /// legs, where the chord to the leader passes 2.6 units from the rock's centre.
    #[test]
    fn a_follower_steers_along_the_corner_its_leader_drove_not_the_chord() {
        let mut t = Trail::new();
        for i in 0..=30 {
            t.push(-8.0, -30.0 + f64::from(i), 0.0);
        }
        for i in 1..=12 {
            t.push(-8.0 + f64::from(i), 0.0, 90.0);
        }
        // The follower on the first leg, 10 before the corner: the trail's point is 6 on.
        let (x, z) = t.steer_point(-8.0, -10.0).unwrap();
        assert!((x + 8.0).abs() < 1e-9, "{x}");
        assert!((z + 4.0).abs() < 1e-6, "{z}");
        // Near the corner the point is round it, on the second leg.
        let (x, z) = t.steer_point(-8.0, -2.0).unwrap();
        assert!((x + 4.0).abs() < 1e-6 && z.abs() < 1e-9, "{x} {z}");
        // Close behind the leader: the leader's newest pose.
        assert_eq!(t.steer_point(2.0, 0.0), Some((4.0, 0.0)));
        // Behind where the trail begins: along its straight extension, ahead of the follower.
        let (x, z) = t.steer_point(-8.0, -40.0).unwrap();
        assert!((x + 8.0).abs() < 1e-9 && (z + 34.0).abs() < 1e-6, "{x} {z}");
    }
}
