//! The frame transform of the original controller: world (x east, z north) to follower frame.
use nalgebra::{Matrix2, Vector2};

/// The leader as the follower sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameView {
    /// To the follower's right.
    pub x: f64,
    /// Ahead of the follower.
    pub z: f64,
    /// Bearing of the leader, radians, clockwise positive, in (-pi, pi].
    pub theta_rad: f64,
    pub distance: f64,
}

/// Expresses the leader's position in the frame of a follower at (fx, fz) with compass
/// heading `heading_deg` (degrees clockwise from +z).
pub fn leader_in_follower_frame(fx: f64, fz: f64, heading_deg: f64, lx: f64, lz: f64) -> FrameView {
    leader_in_frame(fx, fz, heading_deg.to_radians().sin_cos(), lx, lz)
}

/// As [`leader_in_follower_frame`], given the sine and cosine of the follower's heading (a
/// law that needs them several times a tick works them out once).
pub fn leader_in_frame(fx: f64, fz: f64, sin_cos: (f64, f64), lx: f64, lz: f64) -> FrameView {
    let (x, z, distance) = leader_offset(fx, fz, sin_cos, lx, lz);
    let mut theta = x.atan2(z);
    // atan2 gives [-pi, pi]; the contract is (-pi, pi].
    if theta <= -std::f64::consts::PI {
        theta = std::f64::consts::PI;
    }
    FrameView {
        x,
        z,
        theta_rad: theta,
        distance,
    }
}

/// The leader's offset in the follower's frame (right, ahead) and its distance, without the
/// bearing.
pub fn leader_offset(fx: f64, fz: f64, (s, c): (f64, f64), lx: f64, lz: f64) -> (f64, f64, f64) {
    // Rows are the follower's right and forward axes written in world coordinates.
    let to_follower = Matrix2::new(c, -s, s, c);
    let rel = to_follower * Vector2::new(lx - fx, lz - fz);
    (rel.x, rel.y, rel.norm())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn ahead_is_zero() {
        let v = leader_in_follower_frame(0.0, 0.0, 0.0, 0.0, 10.0);
        assert!(close(v.theta_rad, 0.0) && close(v.z, 10.0) && close(v.x, 0.0));
    }

    #[test]
    fn east_of_a_north_facing_follower_is_clockwise() {
        let v = leader_in_follower_frame(0.0, 0.0, 0.0, 5.0, 0.0);
        assert!(close(v.theta_rad, FRAC_PI_2), "{v:?}");
        assert!(close(v.x, 5.0));
    }

    #[test]
    fn facing_east_the_north_is_to_the_left() {
        let v = leader_in_follower_frame(1.0, 1.0, 90.0, 1.0, 4.0);
        assert!(close(v.theta_rad, -FRAC_PI_2), "{v:?}");
        assert!(close(v.distance, 3.0));
    }

    #[test]
    fn behind_is_pi_not_minus_pi() {
        let v = leader_in_follower_frame(0.0, 0.0, 0.0, 0.0, -3.0);
        assert!(close(v.theta_rad, PI), "{v:?}");
        // A leader just left of straight behind is close to pi, negative.
        let v = leader_in_follower_frame(0.0, 0.0, 0.0, -1e-6, -3.0);
        assert!(v.theta_rad < -PI + 1e-3, "{v:?}");
    }

    /// First row of Unity record 3-99: follower at (1.00003, 0.92826) heading 0.03956 deg,
    /// leader GPS still (0, 0); the original recorder wrote these frame coordinates.
    #[test]
    fn matches_the_original_recorder() {
        let v = leader_in_follower_frame(
            1.00003349781036,
            0.928261876106262,
            0.0395646803081036,
            0.0,
            0.0,
        );
        assert!((v.x - -0.999392263105149).abs() < 1e-9, "{v:?}");
        assert!((v.z - -0.9289522118067804).abs() < 1e-9, "{v:?}");
        assert!((v.theta_rad.to_degrees() - -132.90798582612842).abs() < 1e-9);
    }
}
