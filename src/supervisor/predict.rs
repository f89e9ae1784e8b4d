//! A leader's pose carried forward to now from its stamp: what a follower whose leader is
//! on another host acts on, the pose having spent a network's delay (and, under loss, a
//! retransmission's) on the way.
use crate::board::Pose;

/// Longest extrapolation, s: beyond it the watchdog has stopped the follower anyway
/// (`stale_after_ms` is checked first), so this only bounds a nonsense age.
const MAX_AGE_S: f64 = 1.0;

/// `pose` as it will be `age_s` simulated seconds after it was sampled, driving on at its
/// speed along its heading. The intent acceleration is not integrated: it is what the
/// leader's law asked for, not what its wheels did, and a follower brakes on it already.
pub fn to_now(pose: &Pose, age_s: f64) -> Pose {
    let t = if age_s.is_finite() {
        age_s.clamp(0.0, MAX_AGE_S)
    } else {
        0.0
    };
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    let d = pose.speed * t;
    Pose {
        x: pose.x + d * s,
        z: pose.z + d * c,
        ..*pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_on_along_the_heading() {
        let p = Pose {
            x: 1.0,
            z: 2.0,
            heading_deg: 90.0,
            speed: 2.0,
            ..Pose::default()
        };
        let q = to_now(&p, 0.25);
        assert!(
            (q.x - 1.5).abs() < 1e-12 && (q.z - 2.0).abs() < 1e-12,
            "{q:?}"
        );
        let north = to_now(
            &Pose {
                heading_deg: 0.0,
                ..p
            },
            0.5,
        );
        assert!((north.z - 3.0).abs() < 1e-12 && (north.x - 1.0).abs() < 1e-12);
        // No age, a negative or a non-finite one: the pose as it was.
        for age in [0.0, -1.0, f64::NAN] {
            assert_eq!(to_now(&p, age), p);
        }
        // A nonsense age is bounded.
        assert!((to_now(&p, 100.0).x - 3.0).abs() < 1e-12);
    }
}
