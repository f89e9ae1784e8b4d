//! Speed and heading of motion from successive GPS fixes, on lanes: what a Supervisor
//! publishes of its follower and the observer of the Leader.
use crate::real::Real;

/// Fixes closer in time than this (simulated s) give no speed of their own; well under the
/// control period (0.1 s) and the Leader's GPS refresh (0.25 s).
pub const MIN_DT_S: f64 = 0.05;

/// Speed (and heading) from two successive position samples; on lanes, of four episodes'
/// rovers sampled at the same instants.
#[derive(Debug, Clone, Copy)]
pub struct MotionEstimate<R: Real = f64> {
    /// A first sample has come.
    started: bool,
    /// The last sample that moved: x, z, time.
    last: (R, R, R),
    pub speed: R,
    /// The last displacement, whose direction is the heading of motion, and in which lanes
    /// there has been one.
    moved: (R, R),
    has_moved: R::Mask,
}

impl<R: Real> Default for MotionEstimate<R> {
    fn default() -> Self {
        let zero = R::splat(0.0);
        Self {
            started: false,
            last: (zero, zero, zero),
            speed: zero,
            moved: (zero, zero),
            has_moved: zero.lt(zero),
        }
    }
}

impl<R: Real> MotionEstimate<R> {
    /// Feeds a sample at simulated time `t`.
    #[inline(always)]
    pub fn update(&mut self, x: R, z: R, t: f64) {
        let t = R::splat(t);
        if !self.started {
            self.started = true;
            self.last = (x, z, t);
            return;
        }
        let (lx, lz, lt) = self.last;
        let dt = t - lt;
        let zero = R::splat(0.0);
        let same = x.eq(lx) & z.eq(lz);
        // The Leader's GPS repeats between 4 Hz refreshes: keep the last estimate, but a
        // rover that has not moved for a second has stopped.
        let speed = R::select(same & dt.gt(R::splat(1.0)), zero, self.speed);
        // A fix that moved this soon after the last one is not divided by the interval: a
        // poll held up and then followed at once by the next (a starved machine) reads a
        // whole GPS refresh's motion over a fraction of a millisecond (1,596 u/s was seen,
        // and the rover behind spun on it). It waits: the last fix stays, and a later
        // sample's interval spans the motion (so a control period under MIN_DT_S still
        // has a speed, over two or three ticks).
        let moved = !same & !dt.lt(R::splat(MIN_DT_S));
        let (dx, dz) = (x - lx, z - lz);
        let fresh = (dx * dx + dz * dz).sqrt() / dt;
        self.speed = R::select(moved & dt.gt(zero), fresh, speed);
        self.moved = (
            R::select(moved, dx, self.moved.0),
            R::select(moved, dz, self.moved.1),
        );
        self.has_moved = self.has_moved | moved;
        self.last = (
            R::select(moved, x, lx),
            R::select(moved, z, lz),
            R::select(moved, t, lt),
        );
    }
}

impl MotionEstimate {
    /// Compass heading of the last motion, degrees; worked out only when asked for (the
    /// Leader's), since followers have a compass.
    pub fn heading_deg(&self) -> Option<f64> {
        let (dx, dz) = self.moved;
        self.has_moved
            .then(|| dx.atan2(dz).to_degrees().rem_euclid(360.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fix_right_after_another_waits_for_the_next_interval() {
        let mut m = MotionEstimate::<f64>::default();
        m.update(0.0, 0.0, 0.0);
        m.update(0.0, 0.75, 0.25);
        assert!((m.speed - 3.0).abs() < 1e-9, "{}", m.speed);
        // A refresh read 0.3 ms after the last poll: no 2,500 u/s.
        m.update(0.0, 1.5, 0.2503);
        assert!((m.speed - 3.0).abs() < 1e-9, "{}", m.speed);
        // The next sample's interval spans the motion since the last divided fix.
        m.update(0.0, 1.5, 0.35);
        assert!((m.speed - 7.5).abs() < 1e-9, "{}", m.speed);
        m.update(0.0, 2.25, 0.6);
        assert!((m.speed - 3.0).abs() < 1e-9, "{}", m.speed);
        assert_eq!(m.heading_deg(), Some(0.0));
    }

    #[test]
    fn a_period_under_the_floor_still_has_a_speed() {
        // 20 ms ticks, 2 u/s along +x: a speed every third tick, over 60 ms.
        let mut m = MotionEstimate::<f64>::default();
        for k in 0..=6 {
            let t = 0.02 * f64::from(k);
            m.update(2.0 * t, 0.0, t);
        }
        assert!((m.speed - 2.0).abs() < 1e-9, "{}", m.speed);
        assert_eq!(m.heading_deg(), Some(90.0));
    }
}
