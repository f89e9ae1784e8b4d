//! What the World holds besides the convoy, as the simulation sees it: the rocks of a config
//! (written and drawn from its seed), the Leader's steering around them, the intruders'
//! scripted drives, the terrain under a rover, and ray casts for `scan()`. Pure functions
//! of the config and the poses: no I/O, no clocks.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::contact::Footprint;
use super::leader::LeaderDrive;
use super::rover::{DiffDrive, RoverState};
use super::script::ScriptDrive;
use crate::config::{Circle, Config, FieldAmount, IntruderSpec, LeaderConfig, TerrainPatch};

/// Keeps the field's generator apart from the Leader drive's, the plants' and the sensors'.
const FIELD_SALT: u64 = 0xbb67_ae85_84ca_a73b;
/// Keeps the generator of the rocks beside the route apart from the rest of the field's.
const BESIDE_SALT: u64 = 0x3c6e_f372_fe94_f82b ^ FIELD_SALT;
/// A rock beside the route keeps this much more than the Leader's margin from it, units
/// (with 0.1 two such rocks either side made a tunnel the Leader's arcs stalled in)...
const BESIDE_SPARE_U: f64 = 0.7;
/// ... and comes this much nearer it than MET_WITHIN, units (a rover a little off the
/// route still meets it).
const BESIDE_MET_SPARE_U: f64 = 0.2;
/// Draws per stretch for its rock beside the route (a stretch crowded by a start, a
/// crossing or a written rock may get none).
const BESIDE_TRIES: usize = 30;
/// Two drawn rocks' edges at least this far apart, units: a gap a rover might squeeze into
/// but not get wedged in (twice a rover's reach).
const MIN_ROCK_GAP: f64 = 3.3;
/// Behind the Leader's start the convoy stands in a line no Leader steered along: drawn
/// rocks there keep this much clear of the line beyond their radius, units.
const START_LINE_CLEAR: f64 = 2.5;
/// A rock "met" by a rover: its edge came this near the rover's GPS point, units.
pub const MET_WITHIN: f64 = 5.0;
/// `scan()`: how many rays, how far they see, units.
pub const SCAN_RAYS: usize = 8;
pub const SCAN_RANGE: f64 = 10.0;

/// Every rock of `cfg`'s world: its `[[obstacle]]`s, then its `[obstacles]` field drawn from
/// `run.seed`. The daemon side calls this to know the static obstacles its simulator has.
pub fn obstacles(cfg: &Config) -> Vec<Circle> {
    let mut rocks = cfg.scene.obstacles.clone();
    if let Some(field) = &cfg.scene.field {
        let drawn = draw_field(cfg, field, &rocks);
        rocks.extend(drawn);
    }
    rocks
}

/// The rovers nobody controls, by name: the World answers their GPS like any rover's.
pub fn intruders(cfg: &Config) -> &[IntruderSpec] {
    &cfg.scene.intruders
}

/// How long a stretch of the Leader's planned path a config's world holds, s.
fn plan_s(cfg: &Config) -> f64 {
    cfg.scene
        .field
        .and_then(|f| f.path_s)
        .unwrap_or_else(|| cfg.run.duration_s.unwrap_or(60.0))
}

/// The Leader's route in `cfg`'s world: the path its drive would take with nothing in the
/// way (the field is drawn along it, and the Leader comes back to it after steering round
/// something).
pub fn leader_plan(cfg: &Config) -> Vec<(f64, f64)> {
    leader_path(cfg, plan_s(cfg))
}

/// The path the Leader would drive in `seconds` with nothing in its way, one point per
/// physics step.
fn leader_path(cfg: &Config, seconds: f64) -> Vec<(f64, f64)> {
    let dt = super::PHYSICS_STEP_S;
    let start = cfg.topology.rovers[0].start;
    let mut lead = DiffDrive::new(
        cfg.simulator.rover.params(),
        RoverState {
            x: start.x,
            z: start.z,
            heading_deg: start.heading_deg,
            ..RoverState::default()
        },
    );
    let rng = ChaCha8Rng::seed_from_u64(cfg.run.seed);
    let mut random = LeaderDrive::new(cfg.leader.clone(), rng.clone());
    let mut script = cfg
        .scenario
        .clone()
        .map(|s| ScriptDrive::new(s, cfg.leader.clone(), rng));
    let mut path = vec![(start.x, start.z)];
    for _ in 0..(seconds / dt).round() as usize {
        let m = match script.as_mut() {
            Some(s) => s.step(dt),
            None => random.step(dt),
        };
        lead.drive_kinematic(m.speed, m.turn_rate_dps, dt);
        path.push((lead.state.x, lead.state.z));
    }
    path
}

/// A point along a polyline by arc length, and the unit direction there.
struct Polyline {
    points: Vec<(f64, f64)>,
    /// Arc length at each point.
    at: Vec<f64>,
}

impl Polyline {
    fn new(points: Vec<(f64, f64)>) -> Self {
        let mut at = vec![0.0];
        for w in points.windows(2) {
            let d = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
            at.push(at[at.len() - 1] + d);
        }
        Self { points, at }
    }

    fn length(&self) -> f64 {
        self.at[self.at.len() - 1]
    }

    /// The point at arc length `s` and the unit tangent of its segment.
    fn point(&self, s: f64) -> ((f64, f64), (f64, f64)) {
        let i = self
            .at
            .partition_point(|a| *a <= s)
            .clamp(1, self.at.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let len = self.at[i] - self.at[i - 1];
        let k = if len > 0.0 {
            (s - self.at[i - 1]) / len
        } else {
            0.0
        };
        let t = if len > 0.0 {
            ((b.0 - a.0) / len, (b.1 - a.1) / len)
        } else {
            (0.0, 1.0)
        };
        ((a.0 + (b.0 - a.0) * k, a.1 + (b.1 - a.1) * k), t)
    }
}

/// A straight line: from a point, along a unit direction, for a length.
type Line = ((f64, f64), (f64, f64), f64);

/// The `[obstacles]` field: centres uniform along the Leader's path (and the convoy's start
/// line behind it) and across a strip `lateral` wide either side, radii uniform in the
/// range; none too near a start, another rock (drawn or written) or, behind the Leader's
/// start, the convoy's line. Seeded from `run.seed` alone, so every run of a seed has the
/// same rocks.
fn draw_field(
    cfg: &Config,
    field: &crate::config::ObstacleField,
    written: &[Circle],
) -> Vec<Circle> {
    let ahead = leader_plan(cfg);
    let lead = cfg.topology.rovers[0].start;
    // The start line: from behind the farthest start up to the Leader's.
    let back = cfg
        .topology
        .rovers
        .iter()
        .map(|r| (r.start.x - lead.x).hypot(r.start.z - lead.z))
        .fold(0.0, f64::max);
    let (sin, cos) = lead.heading_deg.to_radians().sin_cos();
    let back_len = if back > 0.0 { back + 5.0 } else { 0.0 };
    let mut points = vec![(lead.x - sin * back_len, lead.z - cos * back_len)];
    points.extend(ahead);
    let path = Polyline::new(points);
    let length = path.length();
    let n = match field.amount {
        FieldAmount::Count(n) => n as usize,
        FieldAmount::Density(d) => (d * length / 100.0).round() as usize,
    };
    let starts: Vec<(f64, f64)> = cfg
        .topology
        .rovers
        .iter()
        .map(|r| (r.start.x, r.start.z))
        .chain(cfg.scene.intruders.iter().map(|i| (i.x, i.z)))
        .collect();
    let clear = field
        .keep_clear_of_start
        .max(Footprint::UNITY.reach() + 0.5);
    // Straight intruders' lines over the route's time: their scripts do not steer, so the
    // field leaves them clear (a turning intruder's arc is not; it may run into a rock).
    let seconds = plan_s(cfg);
    let lines: Vec<Line> = cfg
        .scene
        .intruders
        .iter()
        .filter(|i| i.turn_rate_dps == 0.0)
        .map(|i| {
            let (sin, cos) = i.heading_deg.to_radians().sin_cos();
            ((i.x, i.z), (sin, cos), i.speed * seconds)
        })
        .collect();
    let (lo, hi) = field.radius;
    let place = |s: f64, off: f64, radius: f64| {
        let ((px, pz), (tx, tz)) = path.point(s);
        // To the right of the path: (tz, -tx) for a compass heading.
        Circle {
            x: px + tz * off,
            z: pz - tx * off,
            radius,
        }
    };
    let fits = |c: &Circle, rocks: &[Circle]| {
        let near_start = starts
            .iter()
            .any(|&(x, z)| (x - c.x).hypot(z - c.z) - c.radius < clear);
        let on_a_crossing = lines.iter().any(|&((x0, z0), (dx, dz), len)| {
            let along = ((c.x - x0) * dx + (c.z - z0) * dz).clamp(0.0, len);
            let (px, pz) = (x0 + dx * along, z0 + dz * along);
            (c.x - px).hypot(c.z - pz) < c.radius + START_LINE_CLEAR
        });
        let near_rock = rocks
            .iter()
            .chain(written)
            .any(|o| (o.x - c.x).hypot(o.z - c.z) - o.radius - c.radius < MIN_ROCK_GAP);
        !near_start && !on_a_crossing && !near_rock
    };
    let mut rocks: Vec<Circle> = Vec::with_capacity(n);
    if let Some(every) = field.beside_every {
        // First one rock beside the path in each stretch of `every` units, its edge
        // between the Leader's margin (it need not swerve) and MET_WITHIN of the path
        // (a rover on it meets the rock): a floor on the rocks every rover passes.
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ BESIDE_SALT);
        let edge_lo = BODY_RADIUS + cfg.scene.leader_margin + BESIDE_SPARE_U;
        let edge_hi = MET_WITHIN - BESIDE_MET_SPARE_U;
        let edge_lo = edge_lo.min(edge_hi);
        let stretches = (length / every).ceil() as usize;
        for k in 0..stretches {
            let from = k as f64 * every;
            let to = (from + every).min(length);
            for _ in 0..BESIDE_TRIES {
                let s = rng.gen_range(from..=to);
                let radius = if hi > lo { rng.gen_range(lo..=hi) } else { lo };
                let edge = rng.gen_range(edge_lo..=edge_hi);
                let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                let c = place(s, side * (radius + edge), radius);
                if fits(&c, &rocks) {
                    rocks.push(c);
                    break;
                }
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ FIELD_SALT);
    // Crowded strips place fewer: at most this many tries per rock.
    for _ in 0..n * 50 {
        if rocks.len() >= n {
            break;
        }
        let s = rng.gen_range(0.0..=length);
        let mut off = rng.gen_range(-field.lateral..=field.lateral);
        let radius = if hi > lo { rng.gen_range(lo..=hi) } else { lo };
        if s < back_len {
            // Beside the start line, between START_LINE_CLEAR and MET_WITHIN of it: the
            // strip's share of the rocks, none in the line's way.
            let k = off.abs() / field.lateral;
            let edge = START_LINE_CLEAR + k * (MET_WITHIN - START_LINE_CLEAR);
            off = off.signum() * (radius + edge);
        }
        let c = place(s, off, radius);
        if fits(&c, &rocks) {
            rocks.push(c);
        }
    }
    rocks
}

/// The friction of the ground at (x, z): the lowest of the patches there, 1 off them.
pub fn friction_at(terrain: &[TerrainPatch], x: f64, z: f64) -> f64 {
    terrain
        .iter()
        .filter(|p| (p.x - x).hypot(p.z - z) <= p.radius)
        .map(|p| p.friction)
        .fold(1.0, f64::min)
}

/// An intruder's scripted drive: standing until its start time, then speeding up to its
/// speed along its heading, turning at its rate.
#[derive(Debug, Clone)]
pub struct IntruderDrive {
    spec: IntruderSpec,
    speed: f64,
}

impl IntruderDrive {
    pub fn new(spec: IntruderSpec) -> Self {
        Self { spec, speed: 0.0 }
    }

    pub fn spec(&self) -> &IntruderSpec {
        &self.spec
    }

    /// Speed and turn rate for the step from `now_s`.
    pub fn step(&mut self, now_s: f64, dt: f64) -> (f64, f64) {
        if now_s + 1e-9 < self.spec.start_s {
            return (0.0, 0.0);
        }
        self.speed = (self.speed + self.spec.accel * dt).min(self.spec.speed);
        let turn = if self.speed > 0.0 {
            self.spec.turn_rate_dps
        } else {
            0.0
        };
        (self.speed, turn)
    }
}

/// A circle the Leader steers around: a rock, or another rover where it is now, moving
/// at `velocity`.
#[derive(Debug, Clone, Copy)]
pub struct Hazard {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
    pub velocity: (f64, f64),
}

/// Radius of a circle about a rover's box centre that holds the box, units.
pub const BODY_RADIUS: f64 = 1.49;
/// Seconds of each candidate arc the Leader looks along.
const HORIZON_S: f64 = 4.0;
/// How hard the Leader brakes for a rock, units/s^2 (a follower's plain deceleration is
/// about this).
pub const AVOID_DECEL: f64 = 1.5;
/// Candidate turn rates either side, as a multiple of the drive's hardest turn.
const AVOID_TURN_FACTOR: f64 = 2.5;
const CANDIDATES: usize = 13;
/// An arc that keeps less than the margin but this much, units, is driven slowly.
const SQUEEZE_U: f64 = 0.5;

/// A hazard moving faster than this, units/s, is a mover the Leader may give way to.
const MOVER_SPEED: f64 = 0.05;
/// How far along its arc the Leader looks for a mover's lane, units.
const YIELD_LOOK_U: f64 = 40.0;
/// The Leader crosses a mover's lane only if it is out of it this long before the mover
/// comes, s.
const YIELD_GAP_S: f64 = 2.0;
/// The Leader giving way stops this short of the mover's lane, units.
const YIELD_STOP_U: f64 = 0.5;

/// Pure pursuit back to the route looks this far ahead along it, at least, units.
const PURSUIT_MIN_U: f64 = 8.0;
/// ... and this many seconds of the Leader's speed.
const PURSUIT_S: f64 = 3.0;

/// The Leader as a sensible driver with a route (its drive's path with nothing in the
/// way): it looks along arcs of a few turn rates for the next seconds (and its stopping
/// distance), keeps its wish when that arc stays `margin` clear of every rock and rover,
/// else takes the clear arc nearest it, and brakes (turning towards the most open side)
/// when no arc is clear. Its wish is the drive's turn until the first time it had to give
/// way, then a pure pursuit of the route, so the convoy's path keeps to the strip the field
/// was drawn in (a heading changed by one rock would otherwise swing the rest of the drive
/// away from it). Deterministic: a function of the poses and the drive's wish.
#[derive(Debug, Clone)]
pub struct LeaderSteer {
    /// The route, one point per physics step (empty: none, the drive's turn throughout).
    plan: Vec<(f64, f64)>,
    /// The route's point nearest the Leader when last looked (it only moves on).
    at: usize,
    /// The Leader has left its route (steered or braked for something, or slowed by the
    /// ground) and pursues it since.
    off_route: bool,
    margin: f64,
    max_turn_dps: f64,
    accel: f64,
    max_speed: f64,
    /// The speed the Leader drives at (the drive's, unless a rock or the ground holds it).
    speed: f64,
    /// The side of the last avoiding turn (+1 right, -1 left, 0 none): kept while it is
    /// clear, so the Leader does not sway between two ways round a rock.
    side: f64,
    /// Whether the last step overrode the drive.
    avoiding: bool,
}

impl LeaderSteer {
    pub fn new(cfg: &LeaderConfig, margin: f64, plan: Vec<(f64, f64)>) -> Self {
        Self {
            plan,
            at: 0,
            off_route: false,
            margin,
            max_turn_dps: AVOID_TURN_FACTOR * cfg.max_turn_rate_dps,
            accel: cfg.max_accel.max(cfg.ramp_accel),
            max_speed: cfg.max_speed,
            speed: 0.0,
            side: 0.0,
            avoiding: false,
        }
    }

    pub fn avoiding(&self) -> bool {
        self.avoiding
    }

    /// The least clearance, units, of a box centre `behind` the GPS point at `pose` along
    /// an arc of `length` units turning at `turn_dps` at `speed` (at least 1 u/s, so a
    /// Leader at rest looks along the arc it would start on), hazards moving meanwhile; a
    /// quarter turn and a bit at most, and where it stands now.
    fn clearance(
        pose: &RoverState,
        behind: f64,
        speed: f64,
        turn_dps: f64,
        length: f64,
        hazards: &[Hazard],
    ) -> f64 {
        let ds = 0.4;
        let v = speed.max(1.0);
        let dh = turn_dps.to_radians() / v * ds;
        let (mut x, mut z, mut h) = (pose.x, pose.z, pose.heading_deg.to_radians());
        let mut least = f64::INFINITY;
        let mut s = 0.0;
        let mut turned = 0.0;
        loop {
            let (sin, cos) = h.sin_cos();
            let (cx, cz) = (x - sin * behind, z - cos * behind);
            let t = s / v;
            for o in hazards {
                let (ox, oz) = (o.x + o.velocity.0 * t, o.z + o.velocity.1 * t);
                least = least.min((ox - cx).hypot(oz - cz) - o.radius - BODY_RADIUS);
            }
            if s >= length || turned > 2.0 {
                return least;
            }
            x += sin * ds;
            z += cos * ds;
            h += dh;
            turned += dh.abs();
            s += ds;
        }
    }

    /// This step's speed and turn rate for a Leader at `pose` whose drive asks for `want`,
    /// among `hazards` (rocks and intruders), on ground of `grip`. `convoy`: the convoy's
    /// rovers in front of the Leader (where its drive loops back over its own chain), which
    /// the arcs keep clear of as of any rover, and which are never given way to as movers
    /// (they follow the Leader: waiting for them would hold the convoy).
    pub fn step(
        &mut self,
        pose: &RoverState,
        want: (f64, f64),
        hazards: &[Hazard],
        convoy: &[Hazard],
        grip: f64,
        dt: f64,
    ) -> (f64, f64) {
        let (want_speed, drive_turn) = want;
        let want_turn = if self.off_route {
            self.pursue(pose, drive_turn)
        } else {
            drive_turn
        };
        let behind = Footprint::UNITY.centre_behind;
        let stop = self.speed * self.speed / (2.0 * AVOID_DECEL * grip);
        let look = self.speed.max(1.0) * HORIZON_S + stop;
        // Movers crossing the way ahead: the Leader gives way to each it cannot pass well
        // before it comes (held to a speed it can stop at the mover's lane from), and
        // leaves those to this rule rather than to the arcs (which would swerve).
        let mut cap = f64::INFINITY;
        let yields: Vec<bool> = hazards
            .iter()
            .map(|o| {
                let give = self.give_way(pose, behind, want_turn, o, grip);
                cap = cap.min(give.unwrap_or(f64::INFINITY));
                give.is_some()
            })
            .collect();
        let near: Vec<Hazard> = hazards
            .iter()
            .zip(&yields)
            .filter(|(_, y)| !**y)
            .map(|(o, _)| o)
            .chain(convoy)
            .filter(|o| {
                let reach = look
                    + o.radius
                    + BODY_RADIUS
                    + self.margin
                    + o.velocity.0.hypot(o.velocity.1) * HORIZON_S;
                (o.x - pose.x).hypot(o.z - pose.z) < reach
            })
            .copied()
            .collect();
        let top = (grip * self.max_speed).min(want_speed).min(cap);
        let mut target = top;
        let mut turn = want_turn;
        self.avoiding = cap.is_finite();
        if !near.is_empty() {
            let v = self.speed;
            let now = Self::clearance(pose, behind, 0.0, 0.0, 0.0, &near);
            // Already within the margin: an arc is good if it gets no nearer than now.
            let need = self.margin.min(now);
            let clear = |w: f64| Self::clearance(pose, behind, v, w, look, &near);
            if clear(want_turn) < need {
                self.avoiding = true;
                let step = 2.0 * self.max_turn_dps / (CANDIDATES - 1) as f64;
                let mut best: Option<(f64, f64)> = None;
                let mut most = (f64::NEG_INFINITY, 0.0);
                for k in 0..CANDIDATES {
                    let w = -self.max_turn_dps + step * k as f64;
                    let c = clear(w);
                    if c > most.0 {
                        most = (c, w);
                    }
                    if c >= need {
                        // Nearest the wish, on the side already taken.
                        let switch = if self.side != 0.0 && w * self.side < 0.0 {
                            self.max_turn_dps
                        } else {
                            0.0
                        };
                        let cost = (w - want_turn).abs() + switch;
                        if best.is_none_or(|(bc, _)| cost < bc) {
                            best = Some((cost, w));
                        }
                    }
                }
                // Slowing or stopping is no way out where a mover will run into the
                // Leader (it does not avoid): there it drives on at its top speed, along
                // the arc that, driven so, stays clearest.
                let in_way = best.is_none() && self.in_a_movers_way(pose, behind, hazards);
                match best {
                    Some((_, w)) => turn = w,
                    None if in_way => {
                        target = (grip * self.max_speed).min(cap);
                        let fast = |w: f64| Self::clearance(pose, behind, target, w, look, &near);
                        let mut out = (f64::NEG_INFINITY, 0.0);
                        for k in 0..CANDIDATES {
                            let w = -self.max_turn_dps + step * k as f64;
                            let c = fast(w);
                            if c > out.0 {
                                out = (c, w);
                            }
                        }
                        turn = out.1;
                    }
                    // No arc keeps the margin, but the most open one keeps some: slowly
                    // along it (a gap narrower than the margin wants, passed with care).
                    None if most.0 >= SQUEEZE_U => {
                        turn = most.1;
                        let share = (most.0 - SQUEEZE_U) / (self.margin - SQUEEZE_U).max(1e-9);
                        target = top * share.clamp(0.25, 1.0);
                    }
                    // Boxed in at this heading: stop, turning to the most open side.
                    None => {
                        turn = if most.1 != 0.0 {
                            most.1.signum() * self.max_turn_dps
                        } else {
                            self.max_turn_dps
                        };
                        target = 0.0;
                    }
                }
                if turn != 0.0 {
                    self.side = turn.signum();
                }
            } else {
                self.side = 0.0;
            }
        } else {
            self.side = 0.0;
        }
        // The arcs may drive another arc than the wish's: the movers' lanes it crosses are
        // given way to as well (the wish's may have missed a lane the driven arc enters).
        if turn != want_turn {
            for (o, _) in hazards.iter().zip(&yields).filter(|(_, y)| !**y) {
                if let Some(c) = self.give_way(pose, behind, turn, o, grip) {
                    cap = cap.min(c);
                    target = target.min(c);
                    self.avoiding = true;
                }
            }
        }
        let up = self.accel * grip * dt;
        let down = AVOID_DECEL * grip * dt;
        self.speed = if target >= self.speed {
            (self.speed + up).min(target)
        } else {
            (self.speed - down).max(target)
        };
        // The drive's own speed once the Leader is back to it: it speeds up and slows
        // down as it would with nothing in the way.
        if !self.avoiding && grip >= 1.0 && self.speed + up >= want_speed {
            self.speed = want_speed;
        }
        if self.avoiding || self.speed != want_speed {
            self.off_route = true;
        }
        (self.speed, turn)
    }

    /// The speed, units/s, a Leader at `pose` turning at `turn_dps` holds to give way to
    /// the mover `o`, if it must: its arc crosses the mover's lane (the strip of the
    /// mover's line `o.radius` + [`BODY_RADIUS`] + margin either side) and it would not be
    /// out of it [`YIELD_GAP_S`] before the mover reaches the crossing, yet it can still
    /// stop short of the lane. The speed is the one it can stop at the lane's edge from
    /// (0 there) until the mover has passed. `None`: no mover, no crossing, a crossing it
    /// clears in time, or one it is committed to (too near to stop: it drives on and the
    /// arcs look after it), or a lane it drives along (the arcs again).
    fn give_way(
        &self,
        pose: &RoverState,
        behind: f64,
        turn_dps: f64,
        o: &Hazard,
        grip: f64,
    ) -> Option<f64> {
        let u = o.velocity.0.hypot(o.velocity.1);
        if u.is_nan() || u <= MOVER_SPEED {
            return None;
        }
        let (dx, dz) = (o.velocity.0 / u, o.velocity.1 / u);
        let half = o.radius + BODY_RADIUS + self.margin;
        // Along the arc: where the Leader's box centre enters and leaves the lane, and the
        // stretch of the mover's line it covers meanwhile.
        let ds = 0.4;
        let v = self.speed.max(1.0);
        let dh = turn_dps.to_radians() / v * ds;
        let (mut x, mut z, mut h) = (pose.x, pose.z, pose.heading_deg.to_radians());
        let (mut s, mut turned) = (0.0, 0.0);
        let mut inside: Option<(f64, f64, f64)> = None;
        let mut out = None;
        while s <= YIELD_LOOK_U && turned <= 2.0 {
            let (sin, cos) = h.sin_cos();
            let (rx, rz) = (x - sin * behind - o.x, z - cos * behind - o.z);
            let along = rx * dx + rz * dz;
            let across = rx * dz - rz * dx;
            if across.abs() < half {
                inside = Some(match inside {
                    None => (s, along, along),
                    Some((s_in, lo, hi)) => (s_in, lo.min(along), hi.max(along)),
                });
            } else if inside.is_some() {
                out = Some(s);
                break;
            }
            x += sin * ds;
            z += cos * ds;
            h += dh;
            turned += dh.abs();
            s += ds;
        }
        // An arc that enters the lane and does not leave it within the look runs along
        // it: it is not out of the lane in time (before this, such an arc was left to the
        // arcs, and the Leader drove on in the lane just ahead of the mover).
        let (s_in, lo, hi) = inside?;
        let s_out = out.unwrap_or(f64::INFINITY);
        // The mover holds the crossing from when its front reaches the stretch until its
        // back has left it, s from now.
        let (t_a, t_b) = ((lo - half) / u, (hi + half) / u);
        if t_b <= 0.0 || s_in <= 0.0 {
            // Passed; or the Leader is in the lane already: out of it, not stopping in it.
            return None;
        }
        // Time to be out of the lane speeding up to the top speed.
        let (a, vmax) = (self.accel * grip, (self.max_speed * grip).max(1e-3));
        let v0 = self.speed.min(vmax);
        let ramp = (vmax - v0) / a.max(1e-9);
        let ramp_len = (v0 + vmax) / 2.0 * ramp;
        let t_out = if !s_out.is_finite() {
            f64::INFINITY
        } else if s_out <= ramp_len {
            // v0 t + a t^2 / 2 = s_out.
            (-v0 + (v0 * v0 + 2.0 * a * s_out).sqrt()) / a.max(1e-9)
        } else {
            ramp + (s_out - ramp_len) / vmax
        };
        if t_out + YIELD_GAP_S <= t_a {
            return None;
        }
        let b = AVOID_DECEL * grip;
        let room = s_in - YIELD_STOP_U;
        // The lane's edge is known to a step of the arc (`ds`), and the speed lags the cap
        // by a physics step: only beyond that is the Leader too near to stop.
        if self.speed * self.speed / (2.0 * b) > room.max(0.0) + ds + self.speed * 0.1 {
            // Too near to stop short: committed.
            return None;
        }
        Some((2.0 * b * room.max(0.0)).sqrt())
    }

    /// Whether a Leader at `pose` stands where a mover of `hazards` is coming: its box
    /// centre within the mover's lane (both bodies' radii and half the margin either side
    /// of its line) ahead of it, not passed yet. A mover does not avoid: standing there,
    /// the Leader is run into.
    fn in_a_movers_way(&self, pose: &RoverState, behind: f64, hazards: &[Hazard]) -> bool {
        let (sin, cos) = pose.heading_deg.to_radians().sin_cos();
        let (cx, cz) = (pose.x - sin * behind, pose.z - cos * behind);
        hazards.iter().any(|o| {
            let u = o.velocity.0.hypot(o.velocity.1);
            if u.is_nan() || u <= MOVER_SPEED {
                return false;
            }
            let (dx, dz) = (o.velocity.0 / u, o.velocity.1 / u);
            let (rx, rz) = (cx - o.x, cz - o.z);
            let along = rx * dx + rz * dz;
            let across = rx * dz - rz * dx;
            let reach = o.radius + BODY_RADIUS;
            across.abs() < reach + 0.5 * self.margin && along > -reach && along < YIELD_LOOK_U
        })
    }

    /// The turn rate, deg/s, that steers a Leader at `pose` back onto its route (pure
    /// pursuit of a point ahead on it); past the route's end, the drive's `drive_turn`.
    fn pursue(&mut self, pose: &RoverState, drive_turn: f64) -> f64 {
        if self.plan.len() < 2 {
            return drive_turn;
        }
        // The nearest point, searched a few seconds on from the last.
        let d2 = |p: (f64, f64)| (p.0 - pose.x).powi(2) + (p.1 - pose.z).powi(2);
        let window = (self.at + 500).min(self.plan.len());
        let mut best = (d2(self.plan[self.at]), self.at);
        for i in self.at..window {
            let d = d2(self.plan[i]);
            if d < best.0 {
                best = (d, i);
            }
        }
        self.at = best.1;
        let ahead = PURSUIT_MIN_U.max(PURSUIT_S * self.speed);
        let mut j = self.at;
        while j + 1 < self.plan.len() && d2(self.plan[j]) < ahead * ahead {
            j += 1;
        }
        if j + 1 >= self.plan.len() {
            return drive_turn;
        }
        let (tx, tz) = self.plan[j];
        let bearing = (tx - pose.x).atan2(tz - pose.z).to_degrees();
        let alpha = (bearing - pose.heading_deg + 540.0).rem_euclid(360.0) - 180.0;
        let dist = d2(self.plan[j]).sqrt().max(1e-6);
        // Curvature 2 sin(alpha) / d, times the speed, as a yaw rate.
        let rate = (2.0 * alpha.to_radians().sin() / dist * self.speed.max(0.5)).to_degrees();
        rate.clamp(-self.max_turn_dps, self.max_turn_dps)
    }
}

/// Distance along the ray from `o` in direction `d` (unit) to the circle, if it is hit
/// within `max` (a ray starting inside hits at 0).
fn ray_circle(o: (f64, f64), d: (f64, f64), c: &Circle, max: f64) -> Option<f64> {
    let (mx, mz) = (o.0 - c.x, o.1 - c.z);
    let b = mx * d.0 + mz * d.1;
    let cc = mx * mx + mz * mz - c.radius * c.radius;
    if cc <= 0.0 {
        return Some(0.0);
    }
    let disc = b * b - cc;
    if b > 0.0 || disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t <= max).then_some(t.max(0.0))
}

/// Distance along the ray to a rover's box (slab method), if hit within `max`.
fn ray_box(o: (f64, f64), d: (f64, f64), s: &RoverState, fp: &Footprint, max: f64) -> Option<f64> {
    let (sin, cos) = s.heading_deg.to_radians().sin_cos();
    let (fwd, right) = ((sin, cos), (cos, -sin));
    let centre = (s.x - sin * fp.centre_behind, s.z - cos * fp.centre_behind);
    let rel = (o.0 - centre.0, o.1 - centre.1);
    let mut lo = 0.0f64;
    let mut hi = max;
    for (axis, half) in [(fwd, fp.half_length), (right, fp.half_width)] {
        let p = rel.0 * axis.0 + rel.1 * axis.1;
        let v = d.0 * axis.0 + d.1 * axis.1;
        if v.abs() < 1e-12 {
            if p.abs() > half {
                return None;
            }
            continue;
        }
        let (a, b) = ((-half - p) / v, (half - p) / v);
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
        if lo > hi {
            return None;
        }
    }
    Some(lo)
}

/// The sweep of a rover at `me`: [`SCAN_RAYS`] ranges at 0, 45, ..., 315 degrees clockwise
/// from its heading, from its GPS point to the nearest rock or other rover's box, at most
/// [`SCAN_RANGE`] (nothing within range reads the range).
pub fn sweep(
    me: &RoverState,
    others: &[RoverState],
    rocks: &[Circle],
    fp: &Footprint,
) -> [f64; SCAN_RAYS] {
    let o = (me.x, me.z);
    let reach = SCAN_RANGE + fp.reach();
    let near_rocks: Vec<&Circle> = rocks
        .iter()
        .filter(|c| (c.x - o.0).hypot(c.z - o.1) < SCAN_RANGE + c.radius)
        .collect();
    let near_rovers: Vec<&RoverState> = others
        .iter()
        .filter(|s| (s.x - o.0).hypot(s.z - o.1) < reach)
        .collect();
    std::array::from_fn(|k| {
        let a = (me.heading_deg + 45.0 * k as f64).to_radians();
        let d = (a.sin(), a.cos());
        let mut best = SCAN_RANGE;
        for c in &near_rocks {
            if let Some(t) = ray_circle(o, d, c, best) {
                best = best.min(t);
            }
        }
        for s in &near_rovers {
            if let Some(t) = ray_box(o, d, s, fp, best) {
                best = best.min(t);
            }
        }
        best
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    const FP: Footprint = Footprint::UNITY;

    fn at(x: f64, z: f64, heading_deg: f64) -> RoverState {
        RoverState {
            x,
            z,
            heading_deg,
            ..RoverState::default()
        }
    }

    #[test]
    fn sweep_sees_rocks_and_rovers_at_their_angles() {
        let me = at(0.0, 0.0, 90.0);
        // Ahead (east): a rock whose edge is 4 away. Right (south, 90 deg clockwise from
        // east): a rover broadside whose box side is 3 away.
        let rocks = [Circle {
            x: 6.0,
            z: 0.0,
            radius: 2.0,
        }];
        let other = at(0.0, -3.0 - FP.half_width, 90.0);
        let r = sweep(&me, &[other], &rocks, &FP);
        assert!((r[0] - 4.0).abs() < 1e-9, "{r:?}");
        assert!((r[2] - 3.0).abs() < 1e-9, "{r:?}");
        for k in [1, 3, 4, 5, 6, 7] {
            assert_eq!(r[k], SCAN_RANGE, "{k}: {r:?}");
        }
        // Out of range: nothing.
        let far = sweep(
            &at(0.0, 0.0, 0.0),
            &[],
            &[Circle {
                x: 0.0,
                z: 13.0,
                radius: 2.0,
            }],
            &FP,
        );
        assert_eq!(far, [SCAN_RANGE; SCAN_RAYS]);
    }

    #[test]
    fn rocks_beside_the_route_leave_no_stretch_without_one() {
        let text = "[obstacles]\ndensity = 8\nbeside_every = 15\n[convoy]\nfollowers = 8\n[run]\nseed = 3\n";
        let cfg = config::parse(text, "t").unwrap();
        let rocks = obstacles(&cfg);
        let plan = leader_plan(&cfg);
        // Along the route (past the Leader's keep-clear of its start), in any 30 units (so
        // a whole stretch of 15) a rock whose edge is 4.1..4.9 off the route: met from
        // it, and clear of the Leader's margin.
        let path = Polyline::new(plan);
        let mut s = 15.0;
        while s + 30.0 <= path.length() {
            let beside = rocks.iter().any(|c| {
                (0..=60).any(|k| {
                    let ((x, z), _) = path.point(s + f64::from(k) * 0.5);
                    let edge = (c.x - x).hypot(c.z - z) - c.radius;
                    (4.1..=4.9).contains(&edge)
                })
            });
            assert!(beside, "no rock beside the route within {s}..{}", s + 30.0);
            s += 15.0;
        }
    }

    #[test]
    fn the_field_is_seeded_dense_and_clear_of_the_starts() {
        let text = "[obstacles]\ndensity = 8\nkeep_clear_of_start = 6\n[convoy]\nfollowers = 8\n[run]\nseed = 3\n";
        let cfg = config::parse(text, "t").unwrap();
        let rocks = obstacles(&cfg);
        assert_eq!(rocks, obstacles(&cfg));
        let mut other = cfg.clone();
        other.run.seed = 4;
        assert_ne!(rocks, obstacles(&other));
        // 60 s of path at 1.7-3.3 u/s and the line of 8 behind: a few hundred units.
        assert!(rocks.len() >= 15, "{}", rocks.len());
        for c in &rocks {
            assert!((1.5..=4.0).contains(&c.radius));
            for r in &cfg.topology.rovers {
                let d = (r.start.x - c.x).hypot(r.start.z - c.z) - c.radius;
                assert!(d >= 6.0 - 1e-9, "{c:?} {d} from {}", r.name);
            }
        }
        for (i, a) in rocks.iter().enumerate() {
            for b in &rocks[i + 1..] {
                assert!((a.x - b.x).hypot(a.z - b.z) - a.radius - b.radius >= MIN_ROCK_GAP - 1e-9);
            }
        }
    }

    use crate::config::RoverId;
    use crate::sim::contact::{rock_overlap, TOUCH_MARGIN};
    use crate::sim::{World, PHYSICS_STEP_S};

    fn world(text: &str) -> World {
        World::new(&config::parse(text, "t").unwrap())
    }

    #[test]
    fn a_rover_driven_into_a_rock_stops_against_it() {
        // Rover starts at (0, 0.93) heading +z; a rock of radius 2 at z = 7 in its way.
        let mut w = world("[convoy]\nfollowers = 1\n[[obstacle]]\nx = 0.3\nz = 7\nradius = 2\n");
        let rover = RoverId(1);
        let rock = w.obstacles(0)[0];
        w.set_forward_power(rover, 100.0);
        let mut fastest: f64 = 0.0;
        for _ in 0..400 {
            w.step(PHYSICS_STEP_S);
            let s = w.state(rover);
            fastest = fastest.max(s.speed);
            assert!(
                rock_overlap(&s, &rock, w.footprint()) <= 0.0,
                "in the rock: {s:?}"
            );
        }
        let s = w.state(rover);
        assert!(fastest > 1.0, "{fastest}");
        // Pushing on at full power, it stays against the rock: one contact, stopped there.
        assert_eq!(w.rock_contacts(rover, 0), 1);
        assert_eq!(w.contacts(rover, 0), 1, "counted with the rover's contacts");
        assert_eq!(w.total_contacts(0), 0, "no rover-rover contact");
        assert!(s.speed.abs() < 0.05, "{s:?}");
        assert!(
            rock_overlap(&s, &rock, w.footprint()) > -TOUCH_MARGIN,
            "{s:?}"
        );
        assert_eq!(w.contacts(RoverId::LEADER, 0), 0);
    }

    /// Seeds whose Leader drives 60 s through a dense field; the Leader's clearance and
    /// contacts, and how often it had to steer.
    #[test]
    fn the_leader_steers_round_rocks_and_never_touches_one() {
        let mut steered = 0;
        let seeds = 12;
        for seed in 0..seeds {
            let text = format!(
                "[obstacles]\ndensity = 10\n[convoy]\nfollowers = 1\n[run]\nseed = {seed}\n"
            );
            let mut w = world(&text);
            assert!(!w.obstacles(0).is_empty());
            w.start_leader();
            let mut avoided = false;
            let mut least = f64::INFINITY;
            for _ in 0..3000 {
                w.step(PHYSICS_STEP_S);
                avoided |= w.leader_avoiding(0);
                let l = w.state(RoverId::LEADER);
                for c in w.obstacles(0) {
                    least = least.min(-rock_overlap(&l, c, w.footprint()));
                }
            }
            assert_eq!(w.rock_contacts(RoverId::LEADER, 0), 0, "seed {seed}");
            assert!(
                least > 0.5,
                "seed {seed}: the Leader came {least} from a rock"
            );
            assert!(
                w.rocks_met(RoverId::LEADER, 0) >= 3,
                "seed {seed}: met {}",
                w.rocks_met(RoverId::LEADER, 0)
            );
            steered += usize::from(avoided);
        }
        // The field is on its path: most Leaders had to steer for a rock.
        assert!(
            steered * 2 > seeds,
            "only {steered} of {seeds} Leaders steered"
        );
    }

    /// The Leader's speed, its box centre's distance to the mover's, its position, the mover's.
    type CrossingStep = (f64, f64, (f64, f64), (f64, f64));

    /// A Leader driving north at 3 u/s from the origin and a mover crossing from the west
    /// at 3 u/s along z = 20, starting `west` units off; per step, the Leader's speed, its
    /// box centre's distance to the mover's and both positions.
    fn crossing(west: f64) -> Vec<CrossingStep> {
        let cfg = config::default_config();
        let mut steer = LeaderSteer::new(&cfg.leader, 2.0, Vec::new());
        // Already at its speed (the drive's ramp is slow).
        steer.speed = 3.0;
        let start = RoverState {
            speed: 3.0,
            ..at(0.0, 0.0, 0.0)
        };
        let mut lead = DiffDrive::new(cfg.simulator.rover.params(), start);
        let dt = PHYSICS_STEP_S;
        let mut out = Vec::new();
        for i in 0..1500 {
            let t = i as f64 * dt;
            let mover = (-west + 3.0 * t, 20.0);
            let hazard = Hazard {
                x: mover.0,
                z: mover.1,
                radius: BODY_RADIUS,
                velocity: (3.0, 0.0),
            };
            let (v, w) = steer.step(&lead.state, (3.0, 0.0), &[hazard], &[], 1.0, dt);
            lead.drive_kinematic(v, w, dt);
            let s = lead.state;
            let (cx, cz) = (s.x, s.z - FP.centre_behind);
            out.push((v, (cx - mover.0).hypot(cz - mover.1), (s.x, s.z), mover));
        }
        out
    }

    #[test]
    fn the_leader_gives_way_to_a_crosser_it_cannot_pass_in_time() {
        // The mover reaches the crossing in 6.7 s, the Leader would be there in 6.7 s too:
        // it slows (to a stop if need be) short of the mover's lane, lets it pass, then
        // drives on.
        let run = crossing(20.0);
        let closest = run.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
        assert!(closest > 2.0 * BODY_RADIUS + 2.0, "came {closest} apart");
        // When the mover is at the crossing the Leader is held well below the 3 u/s of
        // its wish.
        let crossed = run.iter().find(|r| (r.3).0 >= 0.0).unwrap();
        assert!(crossed.0 < 2.0, "did not slow: {crossed:?}");
        // It enters the lane only once the mover is past.
        let entered = run
            .iter()
            .find(|r| (r.2).1 - FP.centre_behind > 20.0 - 5.0)
            .unwrap();
        assert!(
            (entered.3).0 > 5.0,
            "entered the lane with the mover at {:?}",
            entered.3
        );
        assert!(
            (run[run.len() - 1].2).1 > 30.0,
            "it drove on: {:?}",
            run[run.len() - 1].2
        );
    }

    #[test]
    fn the_leader_gives_way_to_a_lane_its_arc_runs_along() {
        // Heading 80 at 3 u/s, the Leader's straight arc enters the lane of a mover coming
        // from the west along z = 6 some 6 units on and stays in it past the 40 units it
        // looks: it would drive just ahead of the mover, which does not avoid. It holds
        // short of the lane instead (before: left to the arcs, which, boxed in by rocks,
        // stopped it in the lane to be run into).
        let cfg = config::default_config();
        let mut steer = LeaderSteer::new(&cfg.leader, 2.0, Vec::new());
        steer.speed = 3.0;
        let pose = RoverState {
            speed: 3.0,
            ..at(0.0, 0.0, 80.0)
        };
        let mover = Hazard {
            x: -15.0,
            z: 6.0,
            radius: BODY_RADIUS,
            velocity: (3.0, 0.0),
        };
        let behind = FP.centre_behind;
        // Held to the speed it stops 0.5 short of the lane from (it enters 6 units on).
        let cap = steer.give_way(&pose, behind, 0.0, &mover, 1.0);
        let stops_in = cap.map(|c| c * c / (2.0 * AVOID_DECEL));
        assert!(stops_in.is_some_and(|d| d < 6.0), "{cap:?}");
        // The same mover already past (east of the Leader's stretch of its lane): no cap.
        let passed = Hazard { x: 80.0, ..mover };
        assert_eq!(steer.give_way(&pose, behind, 0.0, &passed, 1.0), None);
        // Standing in the lane ahead of the mover, the Leader is in its way; beside the
        // lane, or behind the mover, it is not.
        let lane = at(0.0, 6.0, 80.0);
        assert!(steer.in_a_movers_way(&lane, behind, &[mover]));
        assert!(!steer.in_a_movers_way(&at(0.0, 12.0, 80.0), behind, &[mover]));
        assert!(!steer.in_a_movers_way(&lane, behind, &[passed]));
    }

    #[test]
    fn the_leader_crosses_ahead_of_a_crosser_far_off() {
        // The mover comes 60 units off, in 20 s: the Leader crosses without slowing.
        let run = crossing(60.0);
        assert!(run.iter().all(|r| r.0 <= 3.0 + 1e-9));
        let ramped = run.iter().position(|r| r.0 >= 3.0).unwrap();
        assert!(run[ramped..].iter().all(|r| r.0 == 3.0), "it slowed");
    }

    #[test]
    fn terrain_slows_a_rover_and_the_leader() {
        let run = |friction: f64| {
            let mut w = world(&format!(
                "[convoy]\nfollowers = 1\n[[terrain]]\nx = 0\nz = 0\nradius = 400\nfriction = {friction}\n"
            ));
            w.start_leader();
            w.set_forward_power(RoverId(1), 60.0);
            let mut top: f64 = 0.0;
            for _ in 0..150 {
                w.step(PHYSICS_STEP_S);
            }
            for _ in 0..1500 {
                w.step(PHYSICS_STEP_S);
                top = top.max(w.state(RoverId::LEADER).speed);
            }
            (w.state(RoverId(1)).speed, top)
        };
        let (plain, lead_plain) = run(1.0);
        let (slow, lead_slow) = run(0.5);
        // The follower's speed scales with the grip (top speed and accelerations alike).
        assert!(plain > 1.0, "{plain}");
        assert!((slow / plain - 0.5).abs() < 0.02, "{slow} vs {plain}");
        // The Leader drives no faster than half its top speed there.
        let max = config::default_config().leader.max_speed;
        assert!(
            lead_slow <= 0.5 * max + 1e-9 && lead_plain > 0.5 * max,
            "{lead_slow} {lead_plain}"
        );
    }

    #[test]
    fn an_intruder_crosses_and_hits_what_stands_in_its_way() {
        // Rover stands at (0, 0.93); the intruder comes from the west along z = 0.93 after 1 s.
        let mut w = world(
            "[convoy]\nfollowers = 1\n[[intruder]]\nname = \"Crosser\"\nx = -20\nz = 0.93\nheading_deg = 90\nspeed = 3\nstart_s = 1\n",
        );
        let id = w.id_of("Crosser").unwrap();
        assert!(w.is_intruder(id) && !w.is_intruder(RoverId(1)));
        assert_eq!(w.convoy_len(), 2);
        // Nobody commands it.
        w.set_forward_power(id, 100.0);
        for _ in 0..50 {
            w.step(PHYSICS_STEP_S);
        }
        assert_eq!(w.gps(id), (-20.0, 0.93));
        for _ in 0..500 {
            w.step(PHYSICS_STEP_S);
        }
        // 3 u/s reached after 1.5 s: it has come ~17 units and struck the Rover.
        // Pushing the Rover on, it may part from it and strike again.
        let struck = w.contacts(id, 0);
        assert!(struck >= 1);
        assert_eq!(w.contacts(RoverId(1), 0), struck);
        assert_eq!(w.pair_contacts(0), vec![(RoverId(1), id, struck)]);
        let pushed = w.state(RoverId(1));
        assert!(pushed.x > 0.5, "the Rover was pushed east: {pushed:?}");
        assert!(
            w.gps(id).0 > -5.0 && (w.gps(id).1 - 0.93).abs() < 0.5,
            "{:?}",
            w.gps(id)
        );
    }

    #[test]
    fn the_scan_sees_the_rock_ahead_and_its_noise_is_seeded() {
        let text = "[convoy]\nfollowers = 1\n[[obstacle]]\nx = 1\nz = 7\nradius = 2\n";
        let w = world(text);
        let r = w.scan(RoverId(1), 0);
        // GPS point at z = 0.93, the rock's edge at z = 5: 4.07 ahead; the Leader 14.03
        // ahead is beyond range behind the rock anyway.
        assert!((r[0] - 4.07).abs() < 1e-9, "{r:?}");
        assert_eq!(r[4], SCAN_RANGE);
        let noisy = |seed: u64| {
            let mut w = world(&format!(
                "{text}[simulator]\nscan_noise_sd = 0.1\n[run]\nseed = {seed}\n"
            ));
            let a = w.scan(RoverId(1), 0);
            assert_eq!(a, w.scan(RoverId(1), 0), "two reads within a step agree");
            w.step(PHYSICS_STEP_S);
            (a, w.scan(RoverId(1), 0))
        };
        let (a, b) = noisy(1);
        assert!((a[0] - 4.07).abs() < 0.5 && a[0] != 4.07, "{a:?}");
        assert_ne!(a[0], b[0], "a new draw each step");
        assert_eq!(a[4], SCAN_RANGE, "nothing seen stays at the range");
        assert_eq!(noisy(1), (a, b));
        assert_ne!(noisy(2).0, a);
    }

    #[test]
    fn friction_is_the_lowest_patch_underfoot() {
        let t = [
            TerrainPatch {
                x: 0.0,
                z: 0.0,
                radius: 5.0,
                friction: 0.5,
            },
            TerrainPatch {
                x: 3.0,
                z: 0.0,
                radius: 5.0,
                friction: 0.3,
            },
        ];
        assert_eq!(friction_at(&t, -4.0, 0.0), 0.5);
        assert_eq!(friction_at(&t, 2.0, 0.0), 0.3);
        assert_eq!(friction_at(&t, 20.0, 0.0), 1.0);
    }
}
