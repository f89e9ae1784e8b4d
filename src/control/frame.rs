//! The frame transform of the original controller: world (x east, z north) to follower frame.
use nalgebra::{Matrix2, Vector2};

use crate::real::Real;

/// The leader as the follower sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameView<R = f64> {
    /// To the follower's right.
    pub x: R,
    /// Ahead of the follower.
    pub z: R,
    /// Bearing of the leader, radians, clockwise positive, in (-pi, pi].
    pub theta_rad: R,
    pub distance: R,
}

/// Expresses the leader's position in the frame of a follower at (fx, fz) with compass
/// heading `heading_deg` (degrees clockwise from +z): the original controller's transform,
/// as the seed law uses it.
pub fn leader_in_follower_frame(fx: f64, fz: f64, heading_deg: f64, lx: f64, lz: f64) -> FrameView {
    let (s, c) = heading_deg.to_radians().sin_cos();
    // Rows are the follower's right and forward axes written in world coordinates.
    let to_follower = Matrix2::new(c, -s, s, c);
    let rel = to_follower * Vector2::new(lx - fx, lz - fz);
    let mut theta = rel.x.atan2(rel.y);
    // atan2 gives [-pi, pi]; the contract is (-pi, pi].
    if theta <= -std::f64::consts::PI {
        theta = std::f64::consts::PI;
    }
    FrameView {
        x: rel.x,
        z: rel.y,
        theta_rad: theta,
        distance: rel.norm(),
    }
}

/// As [`leader_in_follower_frame`] on lanes (the predictive law's), given the sine and
/// cosine of the follower's heading (a law that needs them several times a tick works them
/// out once).
pub fn leader_in_frame<R: Real>(fx: R, fz: R, sin_cos: (R, R), lx: R, lz: R) -> FrameView<R> {
    let (x, z, distance) = leader_offset(fx, fz, sin_cos, lx, lz);
    let pi = R::splat(std::f64::consts::PI);
    let theta = x.atan2(z);
    // atan2 gives [-pi, pi]; the contract is (-pi, pi].
    FrameView {
        x,
        z,
        theta_rad: R::select(theta.le(-pi), pi, theta),
        distance,
    }
}

/// The leader's offset in the follower's frame (right, ahead) and its distance, without the
/// bearing.
pub fn leader_offset<R: Real>(fx: R, fz: R, (s, c): (R, R), lx: R, lz: R) -> (R, R, R) {
    let (dx, dz) = (lx - fx, lz - fz);
    // The follower's right and forward axes written in world coordinates, dotted with the
    // offset.
    let x = c * dx - s * dz;
    let z = s * dx + c * dz;
    (x, z, (x * x + z * z).sqrt())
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

    #[test]
    fn lanes_transform_agrees_with_the_original() {
        for k in 0..500 {
            let t = f64::from(k);
            let (fx, fz, h, lx, lz) = (t.sin() * 30.0, t.cos() * 9.0, t * 7.3 % 360.0, 4.0, -t);
            let a = leader_in_follower_frame(fx, fz, h, lx, lz);
            let b = leader_in_frame(fx, fz, Real::sin_cos(Real::to_radians(h)), lx, lz);
            for (p, q) in [
                (a.x, b.x),
                (a.z, b.z),
                (a.distance, b.distance),
                (a.theta_rad, b.theta_rad),
            ] {
                assert!((p - q).abs() < 1e-12, "{k}: {a:?} {b:?}");
            }
        }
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
