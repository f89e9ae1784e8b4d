//! A slotted follower's way past rocks: the lateral offset its slot takes along each stretch
//! of its leader's path, squeezed toward the path or moved out round a rock with a margin and
//! back, so that the slot never lies on a rock and the follower never needs its safety filter
//! to stop it there (docs/control.md, "Among rocks: a slot's detour").
use super::path::PathHistory;
use super::slot::{Slot, SlotPoint, STEER_AHEAD};

/// A rock as the plan sees it: a circle on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rock {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
}

/// How far a planned slot keeps from every rock's edge, units: the rover's bounding circle
/// (1.49), the filter's `min_separation` (1.0), and two units for the follower's tracking
/// error and the swing of the filter's backups (braking while turning right), so that the
/// filter stays quiet along a planned slot. (3.5 did no better on seeds 10001..10010.)
pub const ROCK_CLEARANCE: f64 = 4.5;

/// A slot never comes nearer its leader's path than this, units: a wedge's two slots of one
/// rank lie on the two sides of that path, and squeezed to it from both sides at once they
/// are still twice this apart (centres 4.5 apart: bounding circles 1.54 clear).
pub const INNER_LIMIT: f64 = 2.25;

/// How far beyond its own lateral offset a slot may move out round a rock, units: the
/// largest rock (radius 4) centred on the slot's line, plus [`ROCK_CLEARANCE`], plus spare.
pub const OUTER_REACH: f64 = 9.0;

/// The steepest the planned offset changes along the path, units per unit of arc: 0.5 is
/// a line 27 degrees off the path's, which a follower at the formation's speed follows
/// without falling behind by more than a few tenths.
pub const SLOPE: f64 = 0.5;

/// The nearest a detouring follower steers at along its way, units.
const STEER_NEAREST: f64 = 3.0;
/// How far the straight line to a detouring follower's steer point keeps from a rock's
/// edge, units: the bounding circle and the filter's separation.
const LINE_CLEARANCE: f64 = 2.5;

/// Spacing of the plan's offsets, units.
const STEP_L: f64 = 0.25;
/// Spacing of the plan's places along the path, units of arc (the path's own points are 1
/// apart).
const STEP_S: f64 = 1.0;
/// Per unit nearer its leader's path than [`INNER_LIMIT`] (where the rank's other slot may
/// squeeze to as well), on top of the deviation: the last resort short of a rock.
const MERGE_COST: f64 = 4.0;
/// How far a rank's left slot drops back while squeezed onto its leader's path, units: a
/// rover's length and a half clear of the right slot there (centres 6 apart).
const MERGE_BACK: f64 = 6.0;
/// How near its leader's path a rank's left slot starts to yield, units.
const YIELD_FROM: f64 = 5.5;
/// The plan starts at the follower when it is no further than this behind its slot, units.
const ANCHOR_WITHIN: f64 = 10.0;
/// The plan's first offset is within this of the follower's own, units: the way round a
/// rock starts where the follower is, not where its slot would be, which it could only
/// reach by cutting the corner past the rock.
const ANCHOR_NEAR: f64 = 0.5;
/// The offsets of the stretch the follower is on stay within this of the previous plan's.
const KEEP_NEAR: f64 = 0.5;
/// A cell on a rock costs this much more than any deviation, so the plan takes a rock only
/// when no way past is clear, and then the one least on it.
const ON_ROCK: f64 = 1000.0;
/// Per unit of a cell's offset from the previous plan there, for the stretch the follower
/// is already on (from the steer point back): a new rock seen at the head must not swing
/// the slot from one side of a rock to the other under the follower.
const KEEP_PREVIOUS: f64 = 1.0;

/// A slotted follower's plan past rocks, kept between ticks: the offsets planned at each
/// place of the path (by arc length from the leader's first pose), remade whenever the
/// leader's path gains a point.
#[derive(Debug, Clone)]
pub struct SlotPlan {
    slot: Slot,
    rocks: Vec<Rock>,
    /// The path's newest stored arc length when the plan was last made.
    made_at: Option<f64>,
    /// (arc length, lateral offset), oldest first, [`STEP_S`] apart.
    offsets: Vec<(f64, f64)>,
}

impl SlotPlan {
    /// A plan for `slot` among `rocks` (the follower's known static obstacles).
    pub fn new(slot: Slot, rocks: Vec<Rock>) -> Self {
        Self {
            slot,
            rocks,
            made_at: None,
            offsets: Vec::new(),
        }
    }

    /// The offsets a slot may take, lowest first: on its own side of the path, up to the
    /// path itself (nearer it than [`INNER_LIMIT`] only at a cost: that is the other slot
    /// of the rank's squeeze too).
    fn range(&self) -> (f64, f64) {
        let l = self.slot.lateral;
        if l < 0.0 {
            (l - OUTER_REACH, 0.0)
        } else if l > 0.0 {
            (0.0, l + OUTER_REACH)
        } else {
            (-OUTER_REACH, OUTER_REACH)
        }
    }

    /// Remakes the plan if the path has grown since it was made, for a follower at (x, z):
    /// from the follower's own place along the path (and its offset there) up to the
    /// leader's newest stored point. Where the slot's own offset is clear of every rock all
    /// the way, there is no plan and the slot is the plain one.
    pub fn update(&mut self, path: &PathHistory, x: f64, z: f64) {
        let Some(newest) = path.newest_stored_arc() else {
            return;
        };
        if self.made_at == Some(newest) || self.rocks.is_empty() {
            return;
        }
        self.made_at = Some(newest);
        let (Some(head), Some(own_behind)) = (path.head_arc(), path.nearest_behind(x, z)) else {
            return;
        };
        // The follower's place and offset: the plan starts there, unless it is far behind
        // its slot (then a little behind the slot, free).
        let anchored = own_behind <= self.slot.behind + ANCHOR_WITHIN;
        let start_behind = own_behind.clamp(self.slot.behind, self.slot.behind + ANCHOR_WITHIN);
        let own_lateral = path.behind(own_behind).map(|p| {
            let (sin, cos) = p.heading_deg.to_radians().sin_cos();
            (x - p.x) * cos - (z - p.z) * sin
        });
        // Places on a grid of arc lengths (multiples of STEP_S), so that successive plans
        // share their places, from the newest stored point back to the start.
        let top = (newest / STEP_S).floor() * STEP_S;
        let bottom = head - start_behind;
        let mut places = Vec::new();
        let mut s = top;
        while s >= bottom - STEP_S + 1e-9 {
            if let Some(p) = path.behind(head - s) {
                places.push((s, p));
            }
            s -= STEP_S;
        }
        places.reverse();
        let near_of = |x: f64, z: f64| {
            self.rocks
                .iter()
                .map(|r| (r.x - x).hypot(r.z - z) - r.radius)
                .fold(f64::INFINITY, f64::min)
        };
        let lateral = self.slot.lateral;
        let nominal_clear = places.iter().all(|(_, p)| {
            let (sin, cos) = p.heading_deg.to_radians().sin_cos();
            near_of(p.x + lateral * cos, p.z - lateral * sin) >= ROCK_CLEARANCE
        });
        // A detour under way ends once the follower, or the planned slot, is back within
        // ANCHOR_NEAR of its own offset, not before: the slot would jump back under it.
        let back_on_line = match own_lateral {
            Some(own) if anchored => (own - lateral).abs() <= ANCHOR_NEAR,
            _ => true,
        } || (self.lateral_at(path, self.slot.behind) - lateral).abs()
            <= ANCHOR_NEAR;
        if places.is_empty() || (nominal_clear && (self.offsets.is_empty() || back_on_line)) {
            self.offsets.clear();
            return;
        }
        let (lo, hi) = self.range();
        let n = ((hi - lo) / STEP_L).round() as usize + 1;
        let grid: Vec<f64> = (0..n).map(|i| lo + i as f64 * STEP_L).collect();
        // Only rocks that can matter: within reach of the stretch planned.
        let reach = hi.abs().max(lo.abs()) + ROCK_CLEARANCE + STEP_S;
        let (cx, cz) = (places[places.len() / 2].1.x, places[places.len() / 2].1.z);
        let span = (places.len() as f64) * STEP_S / 2.0 + reach;
        let near: Vec<Rock> = self
            .rocks
            .iter()
            .filter(|r| (r.x - cx).hypot(r.z - cz) - r.radius < span)
            .copied()
            .collect();
        let committed_from = head - self.slot.behind + STEER_AHEAD;
        let first = places[0].0;
        let cost_of = |s: f64, x: f64, z: f64, l: f64, keep: bool| {
            let edge = near
                .iter()
                .map(|r| (r.x - x).hypot(r.z - z) - r.radius)
                .fold(f64::INFINITY, f64::min);
            let mut c = (l - self.slot.lateral).abs();
            if self.slot.lateral != 0.0 {
                c += MERGE_COST * (INNER_LIMIT - l.abs()).max(0.0);
            }
            if edge < ROCK_CLEARANCE {
                c += ON_ROCK + 100.0 * (ROCK_CLEARANCE - edge);
            }
            if keep && s <= committed_from && !(anchored && s == first) {
                if let Some(prev) = self.previous(s) {
                    // The stretch the follower is on keeps to the previous plan within
                    // KEEP_NEAR: a way first planned inside a rock is not swapped for one
                    // outside it under the follower.
                    if (l - prev).abs() > KEEP_NEAR {
                        return f64::INFINITY;
                    }
                    c += KEEP_PREVIOUS * (l - prev).abs();
                }
            }
            if let (true, Some(own)) = (anchored && s == first, own_lateral) {
                // The way starts where the follower is.
                let own = own.clamp(lo, hi);
                if (l - own).abs() > ANCHOR_NEAR {
                    return f64::INFINITY;
                }
            }
            c
        };
        // The cheapest way through the places: each a cell of the grid, each within SLOPE
        // of the one before (dynamic programming, one row per place).
        let solve = |keep: bool| -> Option<Vec<(f64, f64)>> {
            let reach_steps = (SLOPE * STEP_S / STEP_L).floor() as isize;
            let mut total: Vec<Vec<f64>> = Vec::with_capacity(places.len());
            let mut from: Vec<Vec<usize>> = Vec::with_capacity(places.len());
            for (k, (s, p)) in places.iter().enumerate() {
                let (sin, cos) = p.heading_deg.to_radians().sin_cos();
                let cells: Vec<f64> = grid
                    .iter()
                    .map(|&l| cost_of(*s, p.x + l * cos, p.z - l * sin, l, keep))
                    .collect();
                if k == 0 {
                    total.push(cells);
                    from.push(vec![0; n]);
                    continue;
                }
                let prev = &total[k - 1];
                let mut row = vec![0.0; n];
                let mut back = vec![0; n];
                for i in 0..n {
                    let mut best = (f64::INFINITY, i);
                    for d in -reach_steps..=reach_steps {
                        let j = i as isize + d;
                        if j < 0 || j >= n as isize {
                            continue;
                        }
                        let j = j as usize;
                        // A little for every change, so that among equal ways the straightest wins.
                        let c = prev[j] + 0.05 * (d.unsigned_abs() as f64);
                        if c < best.0 {
                            best = (c, j);
                        }
                    }
                    row[i] = best.0 + cells[i];
                    back[i] = best.1;
                }
                total.push(row);
                from.push(back);
            }
            let last = total.len() - 1;
            let mut i = (0..n)
                .min_by(|&a, &b| total[last][a].total_cmp(&total[last][b]))
                .unwrap_or(0);
            if !total[last][i].is_finite() {
                return None;
            }
            let mut offsets = vec![(0.0, 0.0); places.len()];
            for k in (0..places.len()).rev() {
                offsets[k] = (places[k].0, grid[i]);
                i = from[k][i];
            }
            Some(offsets)
        };
        // Kept to the previous plan if that can be; else afresh from the follower.
        if let Some(offsets) = solve(true).or_else(|| solve(false)) {
            self.offsets = offsets;
        }
    }

    /// The previous plan's offset at arc length `s`, if it covered it.
    fn previous(&self, s: f64) -> Option<f64> {
        self.offsets
            .iter()
            .find(|(a, _)| (a - s).abs() < 1e-9)
            .map(|(_, l)| *l)
    }

    /// The planned offset `behind` back from the head: interpolated between the plan's
    /// places, the nearest one's beyond them, the slot's own with no plan.
    pub fn lateral_at(&self, path: &PathHistory, behind: f64) -> f64 {
        let (Some(head), Some(first), Some(last)) =
            (path.head_arc(), self.offsets.first(), self.offsets.last())
        else {
            return self.slot.lateral;
        };
        let s = head - behind;
        if s <= first.0 {
            return first.1;
        }
        if s >= last.0 {
            return last.1;
        }
        let i = self.offsets.partition_point(|(a, _)| *a <= s);
        let (a, b) = (self.offsets[i - 1], self.offsets[i]);
        a.1 + (s - a.0) / (b.0 - a.0) * (b.1 - a.1)
    }

    /// How far back along the path the slot goes where the plan squeezes it toward its
    /// leader's path: a rank's left slot (negative offset) yields to its right one, by
    /// nothing at [`YIELD_FROM`] (or its own offset, if nearer) and by [`MERGE_BACK`] from
    /// [`INNER_LIMIT`] in. The right one never crosses the path, so whatever it does, the
    /// two keep at least 4.8 apart at one place of the path (left at 4.5 off it, 1.85
    /// back: 4.87; at 2.25, 6 back), and a narrow gap is passed one behind the other.
    fn yielded(&self, lateral: f64) -> f64 {
        if self.slot.lateral >= 0.0 {
            return 0.0;
        }
        let from = (-self.slot.lateral).min(YIELD_FROM);
        if from <= INNER_LIMIT {
            return if lateral.abs() < from {
                MERGE_BACK
            } else {
                0.0
            };
        }
        MERGE_BACK * ((from - lateral.abs()) / (from - INNER_LIMIT)).clamp(0.0, 1.0)
    }

    /// The slot as planned now: the planned offset, and, squeezed onto the path, further
    /// back ([`SlotPlan::yielded`]).
    pub fn locate(&self, path: &PathHistory) -> Option<SlotPoint> {
        let behind = self.slot.behind + self.yielded(self.lateral_at(path, self.slot.behind));
        Slot {
            behind,
            lateral: self.lateral_at(path, behind),
        }
        .locate(path)
    }

    /// Where a follower at (x, z) steers: as [`Slot::steer_point`] while the plan keeps the
    /// slot's own offset; on a detour, [`STEER_AHEAD`] along the planned way from the
    /// follower's own place on it (one that lags its slot would otherwise cut the corner
    /// round the rock toward a point far ahead), and nearer, down to [`STEER_NEAREST`], while
    /// the straight line there passes a rock within [`LINE_CLEARANCE`] of its edge.
    pub fn steer_point(&self, path: &PathHistory, x: f64, z: f64) -> Option<(f64, f64)> {
        if self.offsets.is_empty() {
            return self.slot.steer_point(path);
        }
        let own = path
            .nearest_behind(x, z)?
            .min(self.slot.behind + ANCHOR_WITHIN);
        let at = |ahead: f64| {
            let behind = (own - ahead).max(0.0);
            Slot {
                behind,
                lateral: self.lateral_at(path, behind),
            }
            .locate(path)
            .map(|p| (p.x, p.z))
        };
        let mut ahead = STEER_AHEAD;
        while ahead > STEER_NEAREST {
            let p = at(ahead)?;
            if self.line_clear((x, z), p) {
                return Some(p);
            }
            ahead -= 1.0;
        }
        at(STEER_NEAREST)
    }

    /// Whether the segment from `a` to `b` keeps [`LINE_CLEARANCE`] from every rock's edge.
    fn line_clear(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let (dx, dz) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dz * dz;
        self.rocks.iter().all(|r| {
            let f = if len2 > 0.0 {
                (((r.x - a.0) * dx + (r.z - a.1) * dz) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (px, pz) = (a.0 + f * dx, a.1 + f * dz);
            (r.x - px).hypot(r.z - pz) - r.radius >= LINE_CLEARANCE
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drives a leader north along x = 0 and a follower exactly on its planned slot, tick
    /// by tick; answers each tick's planned slot and the plain one.
    fn drive_past(plan: &mut SlotPlan, to: f64) -> Vec<(SlotPoint, SlotPoint)> {
        let mut h = PathHistory::new(plan.slot.behind);
        let (mut fx, mut fz) = (plan.slot.lateral, -plan.slot.behind);
        let mut out = Vec::new();
        let mut z = 0.0;
        while z <= to {
            h.push(0.0, z, 0.0);
            plan.update(&h, fx, fz);
            let planned = plan.locate(&h).unwrap();
            (fx, fz) = (planned.x, planned.z);
            out.push((planned, plan.slot.locate(&h).unwrap()));
            z += 0.25;
        }
        out
    }

    fn edge(p: &SlotPoint, r: &Rock) -> f64 {
        (p.x - r.x).hypot(p.z - r.z) - r.radius
    }

    #[test]
    fn a_slot_with_a_rock_on_its_line_goes_round_it_and_back() {
        let slot = Slot {
            behind: 13.5,
            lateral: -6.0,
        };
        let rock = Rock {
            x: -6.0,
            z: 40.0,
            radius: 2.0,
        };
        let mut plan = SlotPlan::new(slot, vec![rock]);
        let ticks = drive_past(&mut plan, 90.0);
        // The plain slot runs over the rock; the planned one keeps its clearance (to the
        // grid's quarter unit and the steps between places).
        let plain = ticks
            .iter()
            .map(|(_, p)| edge(p, &rock))
            .fold(f64::MAX, f64::min);
        let planned = ticks
            .iter()
            .map(|(p, _)| edge(p, &rock))
            .fold(f64::MAX, f64::min);
        assert!(
            plain < 0.0,
            "the plain slot comes {plain} from the rock's edge"
        );
        assert!(
            planned >= ROCK_CLEARANCE - 0.3,
            "the planned slot comes {planned} from the rock's edge"
        );
        // No jump sideways: at most 0.75 per quarter unit the leader drives (the slope's
        // 0.125, more where a replan starts from the follower: ANCHOR_NEAR and the grid).
        for w in ticks.windows(2) {
            let step = (w[1].0.x - w[0].0.x).abs();
            assert!(
                step <= 0.75,
                "a sideways jump of {step}: {:?} to {:?}",
                w[0].0,
                w[1].0
            );
        }
        // Before the rock and once past it, the slot is the plain one, bit for bit.
        let (first, last) = (ticks[0], ticks[ticks.len() - 1]);
        assert_eq!(first.0, first.1);
        assert_eq!(last.0, last.1);
    }

    #[test]
    fn a_ranks_two_slots_pass_a_narrow_gap_one_behind_the_other() {
        // Rocks either side of the leader's path, edges 3.5 off it, and more beyond them
        // out to past either slot's reach: the leader's path is the only way through, so
        // both slots of the rank must take it.
        let rock = |x, radius| Rock { x, z: 40.0, radius };
        let rocks = vec![
            rock(-5.5, 2.0),
            rock(5.5, 2.0),
            rock(-12.5, 3.0),
            rock(12.5, 3.0),
        ];
        let slot = |lateral| Slot {
            behind: 13.5,
            lateral,
        };
        let mut left = SlotPlan::new(slot(-6.0), rocks.clone());
        let mut right = SlotPlan::new(slot(6.0), rocks.clone());
        let l = drive_past(&mut left, 90.0);
        let r = drive_past(&mut right, 90.0);
        let apart = l
            .iter()
            .zip(&r)
            .map(|((a, _), (b, _))| (a.x - b.x).hypot(a.z - b.z))
            .fold(f64::MAX, f64::min);
        // Two bounding circles (1.49 each) and the filter's separation (1.0), and spare.
        assert!(apart >= 4.5, "the two slots came {apart} apart");
        // Each keeps the clearance the leader's path has (3.5), to the grid's quarter unit.
        for (p, _) in l.iter().chain(&r) {
            for rock in &rocks {
                assert!(edge(p, rock) >= 3.5 - 0.3, "{p:?} near {rock:?}");
            }
        }
        // Through the gap the left one is on the path behind the right one.
        let (lg, rg) = (
            l.iter().find(|(p, _)| (p.z - 40.0).abs() < 0.5).unwrap().0,
            r.iter().find(|(p, _)| (p.z - 40.0).abs() < 0.5).unwrap().0,
        );
        assert!(lg.x.abs() < 0.5 && rg.x.abs() < 0.5, "{lg:?} {rg:?}");
    }

    #[test]
    fn without_rocks_near_the_slot_is_the_plain_one() {
        let slot = Slot {
            behind: 13.5,
            lateral: 6.0,
        };
        let far = Rock {
            x: 60.0,
            z: 40.0,
            radius: 3.0,
        };
        let mut plan = SlotPlan::new(slot, vec![far]);
        for (planned, plain) in drive_past(&mut plan, 60.0) {
            assert_eq!(planned, plain);
        }
    }
}
