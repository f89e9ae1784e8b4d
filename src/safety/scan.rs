//! What a follower's `scan()` adds to its safety filter: each ray's hit that no rover or
//! rock the follower knows explains, as a small static obstacle, remembered for a second
//! (docs/control.md, "The scan").
use super::{Body, Obstacle};
use crate::sim::scene::{SCAN_RANGE, SCAN_RAYS};

/// Degrees between two rays of the ring.
const RAY_SPACING_DEG: f64 = 360.0 / SCAN_RAYS as f64;

/// Radius of the circle a hit stands for, units, before the noise's share: a rock is
/// rounder than a point, and the rays, 45 degrees apart, see it at one point each tick.
/// Together with the filter's bounding circle (1.48 units round a box 0.8 wide) and
/// [`MEMORY_S`] of hits swept over as the rover moves and turns, it keeps the box clear
/// of the stretch of surface between the points seen.
pub const HIT_RADIUS: f64 = 0.75;

/// How long a hit is kept, simulated s: as the rover drives and turns, its rays move over
/// a rock's surface, and the points of the last second sketch it better than one tick's
/// (a rock behind a ray's gap this tick was on a ray a few ticks ago).
pub const MEMORY_S: f64 = 1.0;

/// Two hits nearer than this, units, are one: the memory stays small on a rover that
/// stands facing a rock for many ticks.
const MERGE: f64 = 0.5;

/// A hit this much farther than a known body's bounding circle (or a rock's edge) is not
/// that body's, units, plus what the body drives in a quarter second (a Leader's GPS
/// comes at 4 Hz from real SimGen, so its pose on the board may be that old).
const EXPLAIN_MARGIN: f64 = 1.0;
const EXPLAIN_LAG_S: f64 = 0.25;

/// A hit kept in memory: where (world coordinates) and when (simulated s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hit {
    x: f64,
    z: f64,
    seen_s: f64,
}

/// One follower's memory of unexplained hits.
#[derive(Debug, Clone)]
pub struct ScanMemory {
    hits: Vec<Hit>,
    /// [`HIT_RADIUS`] plus twice the scan's noise (`[simulator] scan_noise_sd`): a range
    /// read short by 2 sd puts the point that much nearer than the surface.
    radius: f64,
    /// Bounding-circle radius of a rover's box, and how far its centre is behind the GPS
    /// point, as the filter takes them.
    body_radius: f64,
    centre_behind: f64,
}

impl ScanMemory {
    pub fn new(noise_sd: f64, body_radius: f64, centre_behind: f64) -> Self {
        Self {
            hits: Vec::new(),
            radius: HIT_RADIUS + 2.0 * noise_sd.max(0.0),
            body_radius,
            centre_behind,
        }
    }

    /// Takes one tick's `ranges`, read from `own`'s GPS point at time `t` (simulated s):
    /// each hit (a range below [`SCAN_RANGE`]) that none of `others` or `obstacles`
    /// explains is remembered; hits older than [`MEMORY_S`] are forgotten.
    pub fn add(
        &mut self,
        t: f64,
        own: &Body,
        ranges: &[f64; SCAN_RAYS],
        others: &[Body],
        obstacles: &[Obstacle],
    ) {
        self.hits
            .retain(|h| t - h.seen_s < MEMORY_S && h.seen_s <= t);
        if !(own.x.is_finite() && own.z.is_finite() && own.heading_deg.is_finite()) {
            return;
        }
        for (k, &r) in ranges.iter().enumerate() {
            if !(r.is_finite() && (0.0..SCAN_RANGE).contains(&r)) {
                continue;
            }
            let a = (own.heading_deg + RAY_SPACING_DEG * k as f64).to_radians();
            let (x, z) = (own.x + r * a.sin(), own.z + r * a.cos());
            if self.explained(x, z, others, obstacles) {
                continue;
            }
            match self
                .hits
                .iter_mut()
                .find(|h| (h.x - x).hypot(h.z - z) < MERGE)
            {
                Some(h) => *h = Hit { x, z, seen_s: t },
                None => self.hits.push(Hit { x, z, seen_s: t }),
            }
        }
    }

    /// A known rover's box, or a known rock, is where the ray hit.
    fn explained(&self, x: f64, z: f64, others: &[Body], obstacles: &[Obstacle]) -> bool {
        let rover = others.iter().any(|o| {
            let (s, c) = o.heading_deg.to_radians().sin_cos();
            let (s, c) = if s.is_finite() { (s, c) } else { (0.0, 1.0) };
            let (cx, cz) = (o.x - self.centre_behind * s, o.z - self.centre_behind * c);
            let lag = if o.speed.is_finite() {
                o.speed.abs() * EXPLAIN_LAG_S
            } else {
                0.0
            };
            (cx - x).hypot(cz - z) <= self.body_radius + EXPLAIN_MARGIN + lag
        });
        rover
            || obstacles
                .iter()
                .any(|o| (o.x - x).hypot(o.z - z) <= o.radius + EXPLAIN_MARGIN)
    }

    /// The remembered hits as obstacles: each a circle centred on the hit (so it reaches
    /// its radius nearer than the surface seen, on the safe side).
    pub fn obstacles(&self) -> impl Iterator<Item = Obstacle> + '_ {
        self.hits.iter().map(|h| Obstacle {
            x: h.x,
            z: h.z,
            radius: self.radius,
        })
    }

    /// How many hits are remembered.
    pub fn len(&self) -> usize {
        self.hits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hits.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn memory() -> ScanMemory {
        ScanMemory::new(0.0, 1.48, 0.2)
    }

    const NOTHING: [f64; SCAN_RAYS] = [SCAN_RANGE; SCAN_RAYS];

    #[test]
    fn a_hit_ahead_is_a_point_at_its_range_and_angle() {
        let mut m = memory();
        let own = Body {
            x: 1.0,
            z: 2.0,
            heading_deg: 90.0,
            speed: 3.0,
        };
        let mut r = NOTHING;
        r[0] = 4.0; // ahead: east
        r[2] = 3.0; // right of east: south
        m.add(0.0, &own, &r, &[], &[]);
        let mut got: Vec<(f64, f64)> = m.obstacles().map(|o| (o.x, o.z)).collect();
        got.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(
            (got[0].0 - 1.0).abs() < 1e-9 && (got[0].1 + 1.0).abs() < 1e-9,
            "{got:?}"
        );
        assert!(
            (got[1].0 - 5.0).abs() < 1e-9 && (got[1].1 - 2.0).abs() < 1e-9,
            "{got:?}"
        );
        assert!(m.obstacles().all(|o| o.radius == HIT_RADIUS));
    }

    #[test]
    fn known_rovers_and_rocks_explain_their_hits() {
        let mut m = memory();
        let own = Body::default();
        let mut r = NOTHING;
        r[0] = 8.0; // a rover ahead, its back 8 units away
        r[2] = 3.0; // the edge of a known rock to the right
        r[4] = 5.0; // something unknown behind
        let leader = Body {
            x: 0.0,
            z: 9.25,
            heading_deg: 0.0,
            speed: 4.0,
        };
        let rock = Obstacle {
            x: 5.0,
            z: 0.0,
            radius: 2.0,
        };
        m.add(0.0, &own, &r, &[leader], &[rock]);
        let got: Vec<Obstacle> = m.obstacles().collect();
        assert_eq!(got.len(), 1, "{got:?}");
        assert!((got[0].z + 5.0).abs() < 1e-9, "{got:?}");
    }

    #[test]
    fn hits_are_merged_and_forgotten_after_a_second() {
        let mut m = ScanMemory::new(0.1, 1.48, 0.2);
        let own = Body::default();
        let mut r = NOTHING;
        r[0] = 6.0;
        m.add(0.0, &own, &r, &[], &[]);
        r[0] = 6.2;
        m.add(0.1, &own, &r, &[], &[]);
        assert_eq!(m.len(), 1, "within {MERGE} units: one point");
        assert!(m.obstacles().all(|o| (o.radius - 0.95).abs() < 1e-12));
        m.add(0.1 + MEMORY_S - 1e-6, &own, &NOTHING, &[], &[]);
        assert_eq!(m.len(), 1);
        m.add(0.1 + MEMORY_S, &own, &NOTHING, &[], &[]);
        assert!(m.is_empty());
    }

    #[test]
    fn bad_ranges_and_poses_add_nothing() {
        let mut m = memory();
        let mut r = NOTHING;
        r[1] = f64::NAN;
        r[3] = -1.0;
        r[5] = f64::INFINITY;
        m.add(0.0, &Body::default(), &r, &[], &[]);
        r[0] = 2.0;
        let lost = Body {
            heading_deg: f64::NAN,
            ..Body::default()
        };
        m.add(0.0, &lost, &r, &[], &[]);
        assert!(m.is_empty());
    }
}
