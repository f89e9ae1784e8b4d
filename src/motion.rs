//! Speed and heading of motion from successive GPS fixes, on lanes: what a Supervisor
//! publishes of its follower and the observer of the Leader.
use crate::real::Real;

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
        let moved = !same;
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
