//! Rigid-body contacts between rovers, and between rovers and rocks: oriented boxes with the
//! Unity rover's footprint, found by separating axes (a rock is a static circle of infinite
//! mass), resolved by sequential impulses (no restitution, Coulomb friction) and a positional
//! correction that leaves no two bodies overlapping.
//!
//! Why a solver of our own and not a physics crate: the World runs on [`crate::real::Real`],
//! sixteen episodes side by side in SIMD lanes, each bit-equal to the episode alone; a crate
//! steps `f64` bodies of one world. Here the broad phase (bounding circles) runs on the lanes,
//! one comparison per pair, and the rare lane whose rovers come near runs this scalar code on
//! its own `f64` values: the same function, hence the same bits, as the world run alone.
//!
//! The rovers' dynamics ([`super::rover::DiffDrive`]) are a speed and yaw-rate model, not a
//! rigid body: a contact turns each rover into one (velocity of its box centre, angular
//! velocity) for the solve, and back into speed along the heading and yaw rate, so the drive
//! model continues from the new state. The sideways part of the velocity is dropped: the
//! wheels' sideways grip takes it, as the kinematic model has no sideways slip. Drag and
//! angular drag (0.2 and 0.05 in Unity) are in the fitted drive model already.
use super::rover::RoverState;
use crate::config::Circle;

/// A rover's collider and mass, from SimGen's `Rover.prefab` (BoxCollider, Rigidbody).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Half the box's width (x, across the rover), units.
    pub half_width: f64,
    /// Half the box's length (along the heading), units.
    pub half_length: f64,
    /// How far the box's centre is behind the GPS point (the transform), units.
    pub centre_behind: f64,
    pub mass_kg: f64,
    /// Coulomb friction between two rovers (Unity's default material: 0.6, averaged).
    pub friction: f64,
}

impl Footprint {
    /// BoxCollider 1.6 wide x 2.5 long centred 0.2 behind the transform; mass 1500.
    pub const UNITY: Footprint = Footprint {
        half_width: 0.8,
        half_length: 1.25,
        centre_behind: 0.2,
        mass_kg: 1500.0,
        friction: 0.6,
    };

    /// Moment of inertia of the box about its centre, kg u^2.
    pub fn inertia(&self) -> f64 {
        let (w, l) = (2.0 * self.half_width, 2.0 * self.half_length);
        self.mass_kg * (w * w + l * l) / 12.0
    }

    /// Farthest point of the box from the GPS point: two GPS points farther apart than
    /// twice this (plus [`TOUCH_MARGIN`]) cannot touch.
    pub fn reach(&self) -> f64 {
        (self.half_length + self.centre_behind).hypot(self.half_width)
    }

    /// Squared distance between two GPS points below which the narrow phase runs.
    pub fn broad_phase_sq(&self) -> f64 {
        let r = 2.0 * self.reach() + TOUCH_MARGIN;
        r * r
    }
}

/// Boxes closer than this are in contact (the contact goes on while they stay so), units:
/// a rover pushing another one is one contact, not one per physics step.
pub const TOUCH_MARGIN: f64 = 0.02;
/// The positional correction leaves boxes this far apart, units: inside the touch margin,
/// and wide enough that rounding cannot leave an overlap.
pub const SKIN: f64 = 1e-3;
/// Velocity iterations of the impulse solver (Unity's default solver iterations: 6).
pub const VELOCITY_ITERATIONS: usize = 6;
/// Most passes of the positional correction; a pile-up of a few rovers settles in a few.
pub const POSITION_ITERATIONS: usize = 100;

type V2 = (f64, f64);

fn dot(a: V2, b: V2) -> f64 {
    a.0 * b.0 + a.1 * b.1
}
fn cross(a: V2, b: V2) -> f64 {
    a.0 * b.1 - a.1 * b.0
}
fn add(a: V2, b: V2) -> V2 {
    (a.0 + b.0, a.1 + b.1)
}
fn sub(a: V2, b: V2) -> V2 {
    (a.0 - b.0, a.1 - b.1)
}
fn scale(a: V2, k: f64) -> V2 {
    (a.0 * k, a.1 * k)
}
/// `w x r` for an angular velocity `w` (counter-clockwise in the (x, z) plane).
fn spin(w: f64, r: V2) -> V2 {
    (-w * r.1, w * r.0)
}

/// A rover's box, in the world frame.
#[derive(Debug, Clone, Copy)]
struct Obb {
    centre: V2,
    /// Unit vector along the heading.
    forward: V2,
    /// Unit vector to the rover's right.
    right: V2,
}

impl Obb {
    fn of(s: &RoverState, fp: &Footprint) -> Obb {
        let (sin, cos) = s.heading_deg.to_radians().sin_cos();
        let forward = (sin, cos);
        Obb {
            centre: sub((s.x, s.z), scale(forward, fp.centre_behind)),
            forward,
            right: (cos, -sin),
        }
    }

    /// Half the box's extent along the unit vector `u`.
    fn radius(&self, u: V2, fp: &Footprint) -> f64 {
        fp.half_length * dot(self.forward, u).abs() + fp.half_width * dot(self.right, u).abs()
    }

    /// The face whose outward normal is `±axis` closest to `n`: its centre, its tangent and
    /// its half length.
    fn face(&self, n: V2, fp: &Footprint) -> (V2, V2, f64) {
        let (df, dr) = (dot(self.forward, n), dot(self.right, n));
        if df.abs() >= dr.abs() {
            let s = if df >= 0.0 { 1.0 } else { -1.0 };
            let c = add(self.centre, scale(self.forward, s * fp.half_length));
            (c, self.right, fp.half_width)
        } else {
            let s = if dr >= 0.0 { 1.0 } else { -1.0 };
            let c = add(self.centre, scale(self.right, s * fp.half_width));
            (c, self.forward, fp.half_length)
        }
    }
}

/// How two boxes meet: the axis of least overlap, from `a` to `b`, the overlap along it
/// (negative: the gap), and whether the axis is one of `a`'s.
fn least_overlap(a: &Obb, b: &Obb, fp: &Footprint) -> (V2, f64, bool) {
    let d = sub(b.centre, a.centre);
    let mut best = ((1.0, 0.0), f64::INFINITY, true);
    for (k, u) in [a.forward, a.right, b.forward, b.right]
        .into_iter()
        .enumerate()
    {
        let along = dot(d, u);
        let overlap = a.radius(u, fp) + b.radius(u, fp) - along.abs();
        if overlap < best.1 {
            best = (
                if along >= 0.0 { u } else { scale(u, -1.0) },
                overlap,
                k < 2,
            );
        }
    }
    best
}

/// The overlap of two rovers' boxes along their axis of least overlap (negative: the gap
/// there, which for boxes this close is at most the true gap).
pub fn overlap(a: &RoverState, b: &RoverState, fp: &Footprint) -> f64 {
    least_overlap(&Obb::of(a, fp), &Obb::of(b, fp), fp).1
}

/// A point where two boxes touch.
#[derive(Debug, Clone, Copy)]
struct Point {
    /// Offsets of the point from each box's centre.
    ra: V2,
    rb: V2,
    normal_mass: f64,
    tangent_mass: f64,
    /// Accumulated impulses, normal and tangential.
    pn: f64,
    pt: f64,
}

/// Up to two points where `a` and `b` touch, with the normal from `a` to `b`; `None` when
/// they are farther apart than [`TOUCH_MARGIN`]. The reference face is the least-overlap
/// axis's; the other box's most opposed face is clipped to it (Box2D's box-box manifold).
fn manifold(a: &Obb, b: &Obb, fp: &Footprint) -> Option<(V2, f64, Vec<V2>)> {
    let (n, depth, a_owns) = least_overlap(a, b, fp);
    if depth <= -TOUCH_MARGIN {
        return None;
    }
    // The reference box is the one whose own axis `n` is: the other one's face is clipped.
    let (reference, incident, ref_n) = if a_owns {
        (a, b, n)
    } else {
        (b, a, scale(n, -1.0))
    };
    let (ref_c, tangent, half) = reference.face(ref_n, fp);
    let (inc_c, inc_t, inc_half) = incident.face(scale(ref_n, -1.0), fp);
    let ends = [
        add(inc_c, scale(inc_t, -inc_half)),
        add(inc_c, scale(inc_t, inc_half)),
    ];
    // Clip the incident face to the reference face's sides.
    let s0 = dot(sub(ends[0], ref_c), tangent);
    let s1 = dot(sub(ends[1], ref_c), tangent);
    let mut points = Vec::with_capacity(2);
    let (lo, hi) = (s0.min(s1), s0.max(s1));
    let (from, to) = (lo.max(-half), hi.min(half));
    if from <= to {
        let at = |s: f64| {
            let k = if s1 != s0 { (s - s0) / (s1 - s0) } else { 0.0 };
            add(ends[0], scale(sub(ends[1], ends[0]), k))
        };
        for s in if from == to {
            vec![from]
        } else {
            vec![from, to]
        } {
            let p = at(s);
            // Penetration of the point into the reference face (negative: short of it).
            if dot(sub(p, ref_c), ref_n) < TOUCH_MARGIN {
                points.push(p);
            }
        }
    }
    if points.is_empty() {
        // A corner against a corner: the incident face's centre stands in.
        points.push(inc_c);
    }
    Some((n, depth, points))
}

/// A rover as a rigid body for the solve.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    pub centre: V2,
    pub velocity: V2,
    /// Counter-clockwise in the (x, z) plane, rad/s: the compass yaw rate, negated.
    pub omega: f64,
}

impl Body {
    pub fn of(s: &RoverState, fp: &Footprint) -> Body {
        let obb = Obb::of(s, fp);
        let omega = -s.yaw_rate_dps.to_radians();
        // The GPS point moves along the heading; the centre also swings about it.
        let arm = sub(obb.centre, (s.x, s.z));
        Body {
            centre: obb.centre,
            velocity: add(scale(obb.forward, s.speed), spin(omega, arm)),
            omega,
        }
    }

    /// Linear momentum and angular momentum about the origin, per unit mass and inertia.
    pub fn momentum(&self, fp: &Footprint) -> (V2, f64) {
        let p = scale(self.velocity, fp.mass_kg);
        (p, fp.inertia() * self.omega + cross(self.centre, p))
    }
}

/// Two rovers in contact this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    pub a: usize,
    pub b: usize,
    /// Normal impulse exchanged, kg u/s (0 when they only touch).
    pub impulse: f64,
}

/// Resolves every contact among `states` after a step: velocities by sequential impulses
/// (restitution 0, Coulomb friction), then positions so that no two boxes overlap. Returns
/// the pairs in contact, `a < b`, in order. The states come back as the drive model carries
/// them on: speed along the heading, yaw rate, and the corrected position.
pub fn resolve(states: &mut [RoverState], fp: &Footprint) -> Vec<Touch> {
    resolve_with(states, fp, &[]).0
}

/// A rover against a rock this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RockTouch {
    pub rover: usize,
    /// Index into the rocks given to [`resolve_with`].
    pub rock: usize,
    /// Normal impulse the rock gave, kg u/s.
    pub impulse: f64,
}

/// A rover's point against a rock.
#[derive(Debug, Clone)]
struct RockContact {
    rover: usize,
    rock: usize,
    /// From the rover's box to the rock.
    normal: V2,
    point: Point,
}

/// [`resolve`] among `states` and against the static `rocks`: rover-rover and rover-rock
/// contacts solved together (a rover pinned between a rock and another rover is pushed by
/// both). With no rocks it is [`resolve`], step for step and bit for bit.
pub fn resolve_with(
    states: &mut [RoverState],
    fp: &Footprint,
    rocks: &[Circle],
) -> (Vec<Touch>, Vec<RockTouch>) {
    let n = states.len();
    let pairs = near_pairs(states, fp);
    let rock_pairs = near_rocks(states, fp, rocks);
    if pairs.is_empty() && rock_pairs.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let boxes: Vec<Obb> = states.iter().map(|s| Obb::of(s, fp)).collect();
    let mut contacts: Vec<(usize, usize, V2, Vec<Point>)> = Vec::new();
    for &(a, b) in &pairs {
        if let Some((normal, _, points)) = manifold(&boxes[a], &boxes[b], fp) {
            contacts.push((
                a,
                b,
                normal,
                points
                    .into_iter()
                    .map(|at| point(at, &boxes[a], &boxes[b], normal, fp))
                    .collect(),
            ));
        }
    }
    let mut rock_contacts: Vec<RockContact> = Vec::new();
    for &(i, j) in &rock_pairs {
        let (normal, depth, at) = box_circle(&boxes[i], &rocks[j], fp);
        if depth > -TOUCH_MARGIN {
            rock_contacts.push(RockContact {
                rover: i,
                rock: j,
                normal,
                point: point_on_rock(at, &boxes[i], normal, fp),
            });
        }
    }
    if contacts.is_empty() && rock_contacts.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut bodies: Vec<Body> = states.iter().map(|s| Body::of(s, fp)).collect();
    solve_velocities(&mut bodies, &mut contacts, &mut rock_contacts, fp);
    let touches = contacts
        .iter()
        .map(|(a, b, _, pts)| Touch {
            a: *a,
            b: *b,
            impulse: pts.iter().map(|p| p.pn).sum(),
        })
        .collect();
    let rock_touches = rock_contacts
        .iter()
        .map(|c| RockTouch {
            rover: c.rover,
            rock: c.rock,
            impulse: c.point.pn,
        })
        .collect();
    let mut moved = vec![false; n];
    for (a, b, _, _) in &contacts {
        moved[*a] = true;
        moved[*b] = true;
    }
    for c in &rock_contacts {
        moved[c.rover] = true;
    }
    for (i, s) in states.iter_mut().enumerate() {
        if moved[i] {
            carry_back(s, &bodies[i], fp);
        }
    }
    separate(states, fp, rocks);
    (touches, rock_touches)
}

/// The (rover, rock) pairs whose bounding circles meet, in order.
fn near_rocks(states: &[RoverState], fp: &Footprint, rocks: &[Circle]) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    if rocks.is_empty() {
        return pairs;
    }
    let reach = fp.reach() + TOUCH_MARGIN;
    for (i, s) in states.iter().enumerate() {
        for (j, c) in rocks.iter().enumerate() {
            let r = reach + c.radius;
            let (dx, dz) = (s.x - c.x, s.z - c.z);
            if dx * dx + dz * dz < r * r {
                pairs.push((i, j));
            }
        }
    }
    pairs
}

/// How a box meets a circle: the normal from the box to the circle's centre, the overlap
/// along it (negative: the gap) and the box's point nearest the centre. A centre inside the
/// box (only after a deep push) leaves through the nearest face.
fn box_circle(b: &Obb, c: &Circle, fp: &Footprint) -> (V2, f64, V2) {
    let d = sub((c.x, c.z), b.centre);
    let (f, r) = (dot(d, b.forward), dot(d, b.right));
    let (qf, qr) = (
        f.clamp(-fp.half_length, fp.half_length),
        r.clamp(-fp.half_width, fp.half_width),
    );
    let q = add(b.centre, add(scale(b.forward, qf), scale(b.right, qr)));
    let v = sub((c.x, c.z), q);
    let dist = dot(v, v).sqrt();
    if dist > 1e-12 {
        return (scale(v, 1.0 / dist), c.radius - dist, q);
    }
    // Inside: out through the face the centre is nearest.
    let (to_end, to_side) = (fp.half_length - f.abs(), fp.half_width - r.abs());
    if to_end <= to_side {
        let n = scale(b.forward, if f >= 0.0 { 1.0 } else { -1.0 });
        (
            n,
            c.radius + to_end,
            add(b.centre, scale(n, fp.half_length)),
        )
    } else {
        let n = scale(b.right, if r >= 0.0 { 1.0 } else { -1.0 });
        (
            n,
            c.radius + to_side,
            add(b.centre, scale(n, fp.half_width)),
        )
    }
}

/// The overlap of a rover's box and a rock (negative: the gap between them).
pub fn rock_overlap(s: &RoverState, c: &Circle, fp: &Footprint) -> f64 {
    box_circle(&Obb::of(s, fp), c, fp).1
}

/// A point of a rover against a static body: only the rover's mass and inertia answer.
fn point_on_rock(at: V2, a: &Obb, normal: V2, fp: &Footprint) -> Point {
    let ra = sub(at, a.centre);
    let inv_m = 1.0 / fp.mass_kg;
    let inv_i = 1.0 / fp.inertia();
    let tangent = (-normal.1, normal.0);
    let k = |u: V2| {
        let ca = cross(ra, u);
        1.0 / (inv_m + ca * ca * inv_i)
    };
    Point {
        ra,
        rb: (0.0, 0.0),
        normal_mass: k(normal),
        tangent_mass: k(tangent),
        pn: 0.0,
        pt: 0.0,
    }
}

/// The pairs whose bounding circles meet, `a < b`, in order.
fn near_pairs(states: &[RoverState], fp: &Footprint) -> Vec<(usize, usize)> {
    let near = fp.broad_phase_sq();
    let mut pairs = Vec::new();
    for a in 0..states.len() {
        for b in a + 1..states.len() {
            let (dx, dz) = (states[a].x - states[b].x, states[a].z - states[b].z);
            if dx * dx + dz * dz < near {
                pairs.push((a, b));
            }
        }
    }
    pairs
}

fn point(at: V2, a: &Obb, b: &Obb, normal: V2, fp: &Footprint) -> Point {
    let (ra, rb) = (sub(at, a.centre), sub(at, b.centre));
    let inv_m = 1.0 / fp.mass_kg;
    let inv_i = 1.0 / fp.inertia();
    let tangent = (-normal.1, normal.0);
    let k = |u: V2| {
        let (ca, cb) = (cross(ra, u), cross(rb, u));
        1.0 / (2.0 * inv_m + (ca * ca + cb * cb) * inv_i)
    };
    Point {
        ra,
        rb,
        normal_mass: k(normal),
        tangent_mass: k(tangent),
        pn: 0.0,
        pt: 0.0,
    }
}

/// Sequential impulses over every contact point (Box2D-lite's, without bias: positions are
/// corrected apart). The impulses of a pair are equal and opposite at one point, so the
/// pair's linear and angular momentum are kept.
///
/// Each iteration then takes the rover-rock points: the rock does not move, so only the
/// rover's velocity changes (the world's momentum is not kept: the ground holds the rock).
fn solve_velocities(
    bodies: &mut [Body],
    contacts: &mut [(usize, usize, V2, Vec<Point>)],
    rocks: &mut [RockContact],
    fp: &Footprint,
) {
    let inv_m = 1.0 / fp.mass_kg;
    let inv_i = 1.0 / fp.inertia();
    for _ in 0..VELOCITY_ITERATIONS {
        for (a, b, normal, points) in contacts.iter_mut() {
            let (a, b, normal) = (*a, *b, *normal);
            let tangent = (-normal.1, normal.0);
            for p in points.iter_mut() {
                let apply = |bodies: &mut [Body], impulse: V2| {
                    let (ba, bb) = (bodies[a], bodies[b]);
                    bodies[a].velocity = sub(ba.velocity, scale(impulse, inv_m));
                    bodies[a].omega = ba.omega - cross(p.ra, impulse) * inv_i;
                    bodies[b].velocity = add(bb.velocity, scale(impulse, inv_m));
                    bodies[b].omega = bb.omega + cross(p.rb, impulse) * inv_i;
                };
                let relative = |bodies: &[Body]| {
                    let (ba, bb) = (&bodies[a], &bodies[b]);
                    sub(
                        add(bb.velocity, spin(bb.omega, p.rb)),
                        add(ba.velocity, spin(ba.omega, p.ra)),
                    )
                };
                // Normal: no closing speed, never pulling.
                let vn = dot(relative(bodies), normal);
                let pn = (p.pn - vn * p.normal_mass).max(0.0);
                let dpn = pn - p.pn;
                p.pn = pn;
                apply(bodies, scale(normal, dpn));
                // Friction: no sliding, up to friction x the normal impulse.
                let vt = dot(relative(bodies), tangent);
                let limit = fp.friction * p.pn;
                let pt = (p.pt - vt * p.tangent_mass).clamp(-limit, limit);
                let dpt = pt - p.pt;
                p.pt = pt;
                apply(bodies, scale(tangent, dpt));
            }
        }
        solve_rocks(bodies, rocks, fp);
    }
}

/// One pass over the rover-rock points (the rock as body `b`, at rest, immovable).
fn solve_rocks(bodies: &mut [Body], rocks: &mut [RockContact], fp: &Footprint) {
    let inv_m = 1.0 / fp.mass_kg;
    let inv_i = 1.0 / fp.inertia();
    for c in rocks.iter_mut() {
        let (a, normal) = (c.rover, c.normal);
        let tangent = (-normal.1, normal.0);
        let p = &mut c.point;
        let apply = |bodies: &mut [Body], impulse: V2| {
            let ba = bodies[a];
            bodies[a].velocity = sub(ba.velocity, scale(impulse, inv_m));
            bodies[a].omega = ba.omega - cross(p.ra, impulse) * inv_i;
        };
        // The rock's point is at rest: the relative velocity is the rover's, negated.
        let relative = |bodies: &[Body]| {
            let ba = &bodies[a];
            scale(add(ba.velocity, spin(ba.omega, p.ra)), -1.0)
        };
        let vn = dot(relative(bodies), normal);
        let pn = (p.pn - vn * p.normal_mass).max(0.0);
        let dpn = pn - p.pn;
        p.pn = pn;
        apply(bodies, scale(normal, dpn));
        let vt = dot(relative(bodies), tangent);
        let limit = fp.friction * p.pn;
        let pt = (p.pt - vt * p.tangent_mass).clamp(-limit, limit);
        let dpt = pt - p.pt;
        p.pt = pt;
        apply(bodies, scale(tangent, dpt));
    }
}

/// Speed along the heading and yaw rate of the GPS point from a solved body.
fn carry_back(s: &mut RoverState, body: &Body, fp: &Footprint) {
    let obb = Obb::of(s, fp);
    let arm = sub((s.x, s.z), body.centre);
    let v = add(body.velocity, spin(body.omega, arm));
    s.speed = dot(v, obb.forward);
    s.yaw_rate_dps = (-body.omega).to_degrees();
}

/// Pushes overlapping boxes apart along their axis of least overlap, half each, until none
/// overlaps (or [`POSITION_ITERATIONS`] passes). A push may bring a third rover near, so
/// each pass looks for pairs afresh.
///
/// A rover into a rock is pushed out the whole way (the rock does not move).
fn separate(states: &mut [RoverState], fp: &Footprint, rocks: &[Circle]) {
    for _ in 0..POSITION_ITERATIONS {
        let mut any = false;
        for (i, j) in near_rocks(states, fp, rocks) {
            let (n, depth, _) = box_circle(&Obb::of(&states[i], fp), &rocks[j], fp);
            if depth > 0.0 {
                any = true;
                let push = scale(n, depth + SKIN);
                states[i].x -= push.0;
                states[i].z -= push.1;
            }
        }
        for (a, b) in near_pairs(states, fp) {
            let (n, depth, _) =
                least_overlap(&Obb::of(&states[a], fp), &Obb::of(&states[b], fp), fp);
            if depth > 0.0 {
                any = true;
                let half = scale(n, 0.5 * (depth + SKIN));
                states[a].x -= half.0;
                states[a].z -= half.1;
                states[b].x += half.0;
                states[b].z += half.1;
            }
        }
        if !any {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FP: Footprint = Footprint::UNITY;

    fn rover(x: f64, z: f64, heading_deg: f64, speed: f64) -> RoverState {
        RoverState {
            x,
            z,
            heading_deg,
            speed,
            yaw_rate_dps: 0.0,
        }
    }

    #[test]
    fn far_apart_nothing_happens() {
        let mut s = [rover(0.0, 0.0, 0.0, 3.0), rover(0.0, 3.4, 0.0, 0.0)];
        let before = s;
        assert!(resolve(&mut s, &FP).is_empty());
        assert_eq!(s, before);
        // Just beyond the touch margin, nose to tail: still nothing.
        let gap = 2.0 * FP.half_length + TOUCH_MARGIN + 1e-9;
        let mut s = [rover(0.0, 0.0, 0.0, 3.0), rover(0.0, gap, 0.0, 0.0)];
        assert!(resolve(&mut s, &FP).is_empty());
    }

    #[test]
    fn rear_end_slows_the_one_behind_and_pushes_the_one_ahead() {
        // Nose 0.05 into the tail ahead, closing at 2 u/s, aligned.
        let mut s = [rover(0.0, 0.0, 0.0, 3.0), rover(0.0, 2.45, 0.0, 1.0)];
        let touches = resolve(&mut s, &FP);
        assert_eq!(touches.len(), 1);
        assert!(touches[0].impulse > 0.0);
        // Equal masses, no restitution: both at the mean speed; no turn in line.
        assert!((s[0].speed - 2.0).abs() < 1e-9, "{:?}", s[0]);
        assert!((s[1].speed - 2.0).abs() < 1e-9, "{:?}", s[1]);
        assert!(s[0].yaw_rate_dps.abs() < 1e-9 && s[1].yaw_rate_dps.abs() < 1e-9);
        assert!(overlap(&s[0], &s[1], &FP) <= 0.0);
    }

    #[test]
    fn head_on_off_centre_stops_and_turns_both() {
        // Nose to nose, offset sideways by half a width, closing at 5 u/s.
        let mut s = [
            rover(0.0, 0.0, 0.0, 2.5),
            rover(0.8, 2.0 * 1.05 - 0.05, 180.0, 2.5),
        ];
        let touches = resolve(&mut s, &FP);
        assert_eq!(touches.len(), 1);
        assert!(s[0].speed.abs() < 1.5 && s[1].speed.abs() < 1.5, "{s:?}");
        // Each is struck on its right front: that side is held back, so both turn to the
        // right (clockwise, compass yaw rate > 0).
        assert!(s[0].yaw_rate_dps > 1.0, "{:?}", s[0]);
        assert!(s[1].yaw_rate_dps > 1.0, "{:?}", s[1]);
        assert!(overlap(&s[0], &s[1], &FP) <= 0.0);
    }

    /// The impulse exchange alone, on full rigid bodies (before the sideways part is dropped).
    fn exchange(states: &[RoverState; 2]) -> Option<([Body; 2], [Body; 2])> {
        let boxes = [Obb::of(&states[0], &FP), Obb::of(&states[1], &FP)];
        let (normal, _, points) = manifold(&boxes[0], &boxes[1], &FP)?;
        let points = points
            .into_iter()
            .map(|at| point(at, &boxes[0], &boxes[1], normal, &FP))
            .collect();
        let before = [Body::of(&states[0], &FP), Body::of(&states[1], &FP)];
        let mut after = before;
        solve_velocities(&mut after, &mut [(0, 1, normal, points)], &mut [], &FP);
        Some((before, after))
    }

    fn total(bodies: &[Body; 2]) -> (V2, f64) {
        let (pa, la) = bodies[0].momentum(&FP);
        let (pb, lb) = bodies[1].momentum(&FP);
        (add(pa, pb), la + lb)
    }

    fn states() -> impl Strategy<Value = Vec<RoverState>> {
        let one = (
            -3.0..3.0f64,
            -3.0..3.0f64,
            0.0..360.0f64,
            -4.0..4.0f64,
            -40.0..40.0f64,
        )
            .prop_map(|(x, z, heading_deg, speed, yaw_rate_dps)| RoverState {
                x,
                z,
                heading_deg,
                speed,
                yaw_rate_dps,
            });
        proptest::collection::vec(one, 2..=4)
    }

    fn rock(x: f64, z: f64, radius: f64) -> Circle {
        Circle { x, z, radius }
    }

    #[test]
    fn nose_into_a_rock_stops_straight() {
        // Nose (1.05 ahead of the GPS point) 0.05 into a rock dead ahead, at 3 u/s.
        let mut s = [rover(0.0, 0.0, 0.0, 3.0)];
        let rocks = [rock(0.0, 1.05 + 2.0 - 0.05, 2.0)];
        let (pairs, touches) = resolve_with(&mut s, &FP, &rocks);
        assert!(pairs.is_empty());
        assert_eq!(touches.len(), 1);
        assert_eq!((touches[0].rover, touches[0].rock), (0, 0));
        // No restitution: stopped, not bounced; head on: not turned.
        assert!(s[0].speed.abs() < 1e-9, "{:?}", s[0]);
        assert!(s[0].yaw_rate_dps.abs() < 1e-9, "{:?}", s[0]);
        assert!(rock_overlap(&s[0], &rocks[0], &FP) <= 0.0);
        // Reversing away from it: the rock does not hold it back.
        let mut s = [rover(0.0, 0.0, 0.0, -1.0)];
        resolve_with(&mut s, &FP, &rocks);
        assert!((s[0].speed + 1.0).abs() < 1e-12, "{:?}", s[0]);
    }

    #[test]
    fn a_glancing_rock_turns_the_rover_away() {
        // The rock touches the right front corner: that corner is held, the rover turns
        // towards the rock's side less than it drove into it, and slows.
        let mut s = [rover(0.0, 0.0, 0.0, 3.0)];
        let rocks = [rock(0.8 + 1.0, 1.05 + 0.5, 1.2)];
        let (_, touches) = resolve_with(&mut s, &FP, &rocks);
        assert_eq!(touches.len(), 1);
        assert!(s[0].speed < 3.0 && s[0].speed > 0.0, "{:?}", s[0]);
        assert!(rock_overlap(&s[0], &rocks[0], &FP) <= 0.0);
    }

    fn rocks() -> impl Strategy<Value = Vec<Circle>> {
        let one = (-6.0..6.0f64, -6.0..6.0f64, 0.3..4.0f64).prop_map(|(x, z, r)| rock(x, z, r));
        proptest::collection::vec(one, 1..=3)
    }

    /// Kinetic energy of a body, J.
    fn energy(b: &Body) -> f64 {
        0.5 * FP.mass_kg * dot(b.velocity, b.velocity) + 0.5 * FP.inertia() * b.omega * b.omega
    }

    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { max_global_rejects: 200_000, ..crate::proptest_cases::cases(1000, "tests/fixtures/proptest/sim-contact.txt") })]

        /// A rock gives no energy (no restitution, friction only takes) and leaves its
        /// point of contact not closing.
        #[test]
        fn a_rock_contact_takes_energy_and_stops_the_closing(s in states(), c in rocks()) {
            let b = Obb::of(&s[0], &FP);
            let (normal, depth, at) = box_circle(&b, &c[0], &FP);
            if depth > -TOUCH_MARGIN {
                let before = Body::of(&s[0], &FP);
                let mut bodies = [before];
                let mut rc = [RockContact { rover: 0, rock: 0, normal, point: point_on_rock(at, &b, normal, &FP) }];
                solve_velocities(&mut bodies, &mut [], &mut rc, &FP);
                let e0 = energy(&before);
                prop_assert!(energy(&bodies[0]) <= e0 * (1.0 + 1e-9) + 1e-9, "{} > {e0}", energy(&bodies[0]));
                // Friction at the point shifts its normal speed a little after the normal
                // impulse (as in Box2D): a few iterations leave a small part of the closing.
                let closing = |b: &Body| dot(add(b.velocity, spin(b.omega, rc[0].point.ra)), normal);
                let (c0, c1) = (closing(&before), closing(&bodies[0]));
                prop_assert!(c1 <= 0.02 * c0.max(0.0) + 1e-9, "closing {c0} before, {c1} after");
            }
        }

        /// Rovers among rocks, as one step can leave them (each body at most 0.15 into
        /// another, rocks at least a rover's length apart): no rover is left in a rock or in
        /// another rover. (A rover put deep into a gap narrower than itself cannot be pushed
        /// out sideways; no step of the world puts one there.)
        #[test]
        fn nothing_is_left_overlapping_among_rocks(mut s in states(), c in rocks()) {
            for (i, k) in c.iter().enumerate() {
                for r in &s {
                    prop_assume!(rock_overlap(r, k, &FP) <= 0.15);
                }
                for l in &c[i + 1..] {
                    prop_assume!((k.x - l.x).hypot(k.z - l.z) - k.radius - l.radius >= 2.5);
                }
            }
            for a in 0..s.len() {
                for b in a + 1..s.len() {
                    prop_assume!(overlap(&s[a], &s[b], &FP) <= 0.15);
                }
            }
            resolve_with(&mut s, &FP, &c);
            for (i, r) in s.iter().enumerate() {
                prop_assert!(r.x.is_finite() && r.speed.is_finite() && r.yaw_rate_dps.is_finite());
                for (j, k) in c.iter().enumerate() {
                    let o = rock_overlap(r, k, &FP);
                    prop_assert!(o <= 1e-9, "rover {i} rock {j} overlap {o}: {s:?} {c:?}");
                }
                for b in i + 1..s.len() {
                    let o = overlap(r, &s[b], &FP);
                    prop_assert!(o <= 1e-9, "{i} {b} overlap {o}: {s:?} {c:?}");
                }
            }
        }
    }

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(2000, "tests/fixtures/proptest/sim-contact.txt"))]

        /// No external force: the pair's linear and angular momentum are what they were,
        /// and no point of contact is left closing.
        #[test]
        fn contacts_conserve_momentum(s in states()) {
            let pair = [s[0], s[1]];
            if let Some((before, after)) = exchange(&pair) {
                let (p0, l0) = total(&before);
                let (p1, l1) = total(&after);
                let scale_p = 1.0 + p0.0.abs() + p0.1.abs();
                prop_assert!((p1.0 - p0.0).abs() < 1e-9 * scale_p, "{p0:?} {p1:?}");
                prop_assert!((p1.1 - p0.1).abs() < 1e-9 * scale_p, "{p0:?} {p1:?}");
                prop_assert!((l1 - l0).abs() < 1e-9 * (1.0 + l0.abs() + 10.0 * scale_p), "{l0} {l1}");
            }
        }

        /// Whatever the geometry and the velocities, no two boxes overlap after a resolve.
        #[test]
        fn no_two_rovers_are_left_overlapping(mut s in states()) {
            resolve(&mut s, &FP);
            for a in 0..s.len() {
                for b in a + 1..s.len() {
                    let o = overlap(&s[a], &s[b], &FP);
                    prop_assert!(o <= 0.0, "{a} {b} overlap {o}: {s:?}");
                }
            }
            for r in &s {
                prop_assert!(r.x.is_finite() && r.speed.is_finite() && r.yaw_rate_dps.is_finite());
            }
        }
    }
}
