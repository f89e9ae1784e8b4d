//! The path a leader drove: a bounded history of its board poses by arc length, so that a
//! slot can be measured along that path (and survive turns) rather than off the leader's body.
use std::collections::VecDeque;

/// A stored point of the path: where the leader was, its heading there, and the arc length
/// driven up to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// Arc length from the first pose ever pushed, units.
    pub s: f64,
    pub x: f64,
    pub z: f64,
    /// Compass heading, degrees clockwise from +z (as the board has it).
    pub heading_deg: f64,
}

/// A place on the path and the path's direction and bend there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    pub x: f64,
    pub z: f64,
    /// Direction of the path, degrees clockwise from +z, in [0, 360).
    pub heading_deg: f64,
    /// d(heading)/d(arc length), radians per unit, clockwise (a right turn) positive.
    pub curvature: f64,
}

/// The leader's path, oldest point first.
///
/// Points are stored only once the leader has moved `min_spacing` from the last one: a
/// noisy fix differentiated over a short step adds length that was never driven (about
/// sd^2 / spacing per point) and gives headings of no use, and a leader standing still
/// must not grow the path. The newest pose (the head) is kept apart and always counts.
#[derive(Debug, Clone)]
pub struct PathHistory {
    points: VecDeque<PathPoint>,
    head: Option<PathPoint>,
    /// Arc length kept behind the head; older points are dropped (the bound).
    keep_arc: f64,
    min_spacing: f64,
    /// Half the chord over which the path's direction is taken, units: the direction at
    /// s is that of the chord from s - w to s + w, which on a circle is exactly the tangent
    /// at s and averages the fixes' noise over 2w.
    half_window: f64,
}

/// Direction (x, z) of a compass heading.
fn forward(heading_deg: f64) -> (f64, f64) {
    let (s, c) = heading_deg.to_radians().sin_cos();
    (s, c)
}

impl PathHistory {
    /// A history that can answer for any arc length up to `reach` behind the head.
    pub fn new(reach: f64) -> Self {
        let half_window = 5.0;
        Self {
            points: VecDeque::new(),
            head: None,
            keep_arc: reach + 2.0 * half_window + 5.0,
            min_spacing: 1.0,
            half_window,
        }
    }

    /// How many points are stored (bounded by `keep_arc / min_spacing + 2`).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.head.is_none()
    }

    /// Arc length of the newest pose.
    pub fn head_arc(&self) -> Option<f64> {
        self.head.map(|h| h.s)
    }

    /// Arc length of the newest stored point (the head may be up to `min_spacing` beyond
    /// it): what lies behind it no longer changes as the leader drives on.
    pub fn newest_stored_arc(&self) -> Option<f64> {
        self.points.back().map(|p| p.s)
    }

    /// The leader's newest pose; a non-finite one is ignored.
    pub fn push(&mut self, x: f64, z: f64, heading_deg: f64) {
        if !(x.is_finite() && z.is_finite() && heading_deg.is_finite()) {
            return;
        }
        let Some(last) = self.points.back().copied() else {
            let p = PathPoint {
                s: 0.0,
                x,
                z,
                heading_deg,
            };
            self.points.push_back(p);
            self.head = Some(p);
            return;
        };
        let step = (x - last.x).hypot(z - last.z);
        let p = PathPoint {
            s: last.s + step,
            x,
            z,
            heading_deg,
        };
        self.head = Some(p);
        if step >= self.min_spacing {
            self.points.push_back(p);
            while self.points.len() > 2 && self.points[1].s < p.s - self.keep_arc {
                self.points.pop_front();
            }
        }
    }

    /// The position at arc length `s`: interpolated between stored points (and the head),
    /// or, before the oldest point, extrapolated backwards along the heading there, as if
    /// the leader had driven straight up to where the history begins.
    fn position(&self, s: f64) -> Option<(f64, f64)> {
        let head = self.head?;
        let first = *self.points.front()?;
        if s <= first.s {
            let (fx, fz) = forward(first.heading_deg);
            let back = first.s - s;
            return Some((first.x - back * fx, first.z - back * fz));
        }
        if s >= head.s {
            return Some((head.x, head.z));
        }
        let last = *self.points.back()?;
        let (a, b) = if s >= last.s {
            (last, head)
        } else {
            let i = self.points.partition_point(|p| p.s <= s);
            (self.points[i - 1], self.points[i])
        };
        let span = b.s - a.s;
        let f = if span > 0.0 { (s - a.s) / span } else { 0.0 };
        Some((a.x + f * (b.x - a.x), a.z + f * (b.z - a.z)))
    }

    /// Direction of the path at `s`, degrees: of the chord over the window around it.
    fn heading_at(&self, s: f64) -> Option<f64> {
        let head = self.head?;
        let hi = (s + self.half_window).min(head.s);
        let lo = (s - self.half_window).min(hi - 1e-9);
        let (ax, az) = self.position(lo)?;
        let (bx, bz) = self.position(hi)?;
        let (dx, dz) = (bx - ax, bz - az);
        if dx.hypot(dz) < 1e-6 {
            // No chord yet (nothing driven): the newest heading the board gave.
            return Some(head.heading_deg.rem_euclid(360.0));
        }
        Some(dx.atan2(dz).to_degrees().rem_euclid(360.0))
    }

    /// How far back from the newest pose, in arc length, the point of the path nearest to
    /// (x, z) lies (before the oldest stored point, along its straight extension back);
    /// `None` before the first pose.
    pub fn nearest_behind(&self, x: f64, z: f64) -> Option<f64> {
        let head = self.head?;
        let first = *self.points.front()?;
        // The straight extension before the oldest point, as `position` has it.
        let (fx, fz) = forward(first.heading_deg);
        let back = -((x - first.x) * fx + (z - first.z) * fz);
        let mut best = if back > 0.0 {
            let (px, pz) = (first.x - back * fx, first.z - back * fz);
            ((x - px).hypot(z - pz), first.s - back)
        } else {
            ((x - first.x).hypot(z - first.z), first.s)
        };
        let tail = (self.head != self.points.back().copied()).then_some(head);
        let pts: Vec<PathPoint> = self.points.iter().copied().chain(tail).collect();
        for w in pts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (dx, dz) = (b.x - a.x, b.z - a.z);
            let len2 = dx * dx + dz * dz;
            let f = if len2 > 0.0 {
                (((x - a.x) * dx + (z - a.z) * dz) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (px, pz) = (a.x + f * dx, a.z + f * dz);
            let d = (x - px).hypot(z - pz);
            if d < best.0 {
                best = (d, a.s + f * (b.s - a.s));
            }
        }
        Some(head.s - best.1)
    }

    /// The place `behind` units of arc length back from the newest pose, with the path's
    /// direction and bend there; `None` before the first pose.
    pub fn behind(&self, behind: f64) -> Option<PathSample> {
        let head = self.head?;
        let s = head.s - behind;
        let (x, z) = self.position(s)?;
        let heading_deg = self.heading_at(s)?;
        let w = self.half_window;
        let ahead = self.heading_at(s + w)?;
        let back = self.heading_at(s - w)?;
        let turned = (ahead - back + 540.0).rem_euclid(360.0) - 180.0;
        Some(PathSample {
            x,
            z,
            heading_deg,
            curvature: turned.to_radians() / (2.0 * w),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A leader driving at `speed` for `ticks` of 0.1 s, turning at `turn_dps`.
    fn drive(h: &mut PathHistory, start: (f64, f64, f64), speed: f64, turn_dps: f64, ticks: u32) {
        let (mut x, mut z, mut head) = start;
        h.push(x, z, head);
        for _ in 0..ticks {
            head += turn_dps * 0.1;
            let (fx, fz) = forward(head);
            x += speed * 0.1 * fx;
            z += speed * 0.1 * fz;
            h.push(x, z, head);
        }
    }

    fn circumcentre(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> (f64, f64) {
        let d = 2.0 * (a.0 * (b.1 - c.1) + b.0 * (c.1 - a.1) + c.0 * (a.1 - b.1));
        let n = |p: (f64, f64)| p.0 * p.0 + p.1 * p.1;
        (
            (n(a) * (b.1 - c.1) + n(b) * (c.1 - a.1) + n(c) * (a.1 - b.1)) / d,
            (n(a) * (c.0 - b.0) + n(b) * (a.0 - c.0) + n(c) * (b.0 - a.0)) / d,
        )
    }

    #[test]
    fn on_a_straight_line_behind_is_arc_length_back() {
        let mut h = PathHistory::new(20.0);
        drive(&mut h, (0.0, 0.0, 0.0), 2.5, 0.0, 200);
        let head = h.head_arc().unwrap();
        assert!((head - 50.0).abs() < 1e-9, "{head}");
        let p = h.behind(13.5).unwrap();
        assert!(p.x.abs() < 1e-9 && (p.z - 36.5).abs() < 1e-9, "{p:?}");
        assert!(p.heading_deg.abs() < 1e-9 && p.curvature.abs() < 1e-12);
    }

    #[test]
    fn in_a_turn_the_point_lies_on_the_circle_with_its_tangent() {
        // 10 deg/s at 2.5 u/s: a circle of radius 2.5 / (10 deg/s) = 14.32 units.
        let mut h = PathHistory::new(20.0);
        drive(&mut h, (0.0, 0.0, 90.0), 2.5, 10.0, 150);
        let p = h.behind(13.5).unwrap();
        // The drive's vertices lie on a circle: its centre, through three of them.
        let mut v = PathHistory::new(1e3);
        let mut vertices = Vec::new();
        drive(&mut v, (0.0, 0.0, 90.0), 2.5, 10.0, 150);
        for k in [0.0, 10.0, 20.0] {
            let q = v.behind(k).unwrap();
            vertices.push((q.x, q.z));
        }
        let (cx, cz) = circumcentre(vertices[0], vertices[1], vertices[2]);
        let r = (vertices[0].0 - cx).hypot(vertices[0].1 - cz);
        assert!((r - 2.5 / 10f64.to_radians()).abs() < 0.05, "radius {r}");
        let off = ((p.x - cx).hypot(p.z - cz) - r).abs();
        assert!(off < 0.02, "{off} from the circle: {p:?}");
        // The tangent there: perpendicular to the radius, clockwise.
        let radial = (p.x - cx).atan2(p.z - cz).to_degrees();
        let tangent = (radial + 90.0).rem_euclid(360.0);
        let diff = (p.heading_deg - tangent + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            diff.abs() < 1.0,
            "heading {} vs tangent {tangent}",
            p.heading_deg
        );
        assert!((p.curvature - 1.0 / r).abs() < 0.1 / r, "{}", p.curvature);
        // 13.5 units of arc back is 13.5 / r radians of the circle back from the head.
        let (hx, hz) = h.position(h.head_arc().unwrap()).unwrap();
        let head_angle = (hx - cx).atan2(hz - cz);
        let angle = (p.x - cx).atan2(p.z - cz);
        let swept = (head_angle - angle).rem_euclid(std::f64::consts::TAU);
        assert!((swept * r - 13.5).abs() < 0.15, "{} of arc", swept * r);
    }

    #[test]
    fn before_enough_path_it_extrapolates_back_along_the_heading() {
        let mut h = PathHistory::new(20.0);
        h.push(10.0, 5.0, 90.0);
        let p = h.behind(13.5).unwrap();
        assert!(
            (p.x + 3.5).abs() < 1e-9 && (p.z - 5.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!((p.heading_deg - 90.0).abs() < 1e-9);
        // Five units driven: the rest of the way back is the straight line before it.
        drive(&mut h, (10.0, 5.0, 90.0), 2.5, 0.0, 20);
        let p = h.behind(13.5).unwrap();
        assert!(
            (p.x - 1.5).abs() < 1e-9 && (p.z - 5.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!(PathHistory::new(5.0).behind(1.0).is_none());
    }

    #[test]
    fn standing_still_and_noise_do_not_grow_the_path_and_it_stays_bounded() {
        let mut h = PathHistory::new(20.0);
        for k in 0..1000 {
            let jitter = if k % 2 == 0 { 0.1 } else { -0.1 };
            h.push(jitter, -jitter, 0.0);
        }
        assert_eq!(h.len(), 1);
        assert!(h.head_arc().unwrap() < 0.5);
        drive(&mut h, (0.0, 0.0, 0.0), 3.0, 5.0, 20_000);
        assert!(h.len() <= 20 + 10 + 5 + 2, "{} points kept", h.len());
        assert!(h.behind(20.0).is_some());
        // A non-finite pose is ignored, not stored.
        let before = h.head_arc();
        h.push(f64::NAN, 0.0, 0.0);
        assert_eq!(h.head_arc(), before);
    }
}
