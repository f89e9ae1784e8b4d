//! Replays a record through the rover model: from each recorded pose, apply the recorded
//! wheel commands at their real tick times and compare the predicted pose 1 s and 5 s on.
use super::record::Record;
use super::timing::{self, TickTimes};
use crate::plant::RoverParams;
use crate::sim::rover::{DiffDrive, RoverState, Wheels};
use crate::sim::PHYSICS_STEP_S;

/// The two prediction horizons, s.
pub const HORIZONS_S: [f64; 2] = [1.0, 5.0];

/// A record ready to replay: its rows, their real sample times, and when the rover really
/// received each row's command.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub record: Record,
    pub ticks: TickTimes,
    /// How late after its row's sample the command reached the rover (zero: at the sample,
    /// as the pair scene's records show; the convoy scene's are later, see
    /// [`CommandDelay`]).
    pub delay: CommandDelay,
    /// Start each prediction's yaw rate from the model run over the second before it, not
    /// from the last two ticks' heading changes: with the convoy loop's 0.38 s ticks the
    /// yaw settles (lag 0.1-0.2 s) several times between two samples, so a finite difference
    /// over the ticks before the start says little about the yaw rate at the start.
    pub warm_yaw: bool,
}

/// When a row's command was really sent, after the row's sample: `seconds` plus `ticks` of
/// the tick that follows the row. A property of the scene's control loop (what the client
/// did between reading a follower's pose and commanding it), not of the rover, so it is
/// kept apart from the rover's `dead_time_s`: the rover's own answer to a command it has
/// received is the same in every scene.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct CommandDelay {
    pub seconds: f64,
    pub ticks: f64,
}

impl CommandDelay {
    pub const NONE: CommandDelay = CommandDelay {
        seconds: 0.0,
        ticks: 0.0,
    };
}

impl Prepared {
    /// Reconstructs the tick times. When the GPS cannot tell the period and two are
    /// plausible (nominal, or a full run over the rows), the one under which `UNITY`
    /// predicts the follower better 1 s ahead is taken: a discrete choice between two
    /// clocks, not a fit.
    pub fn new(record: Record) -> Prepared {
        let ticks = timing::reconstruct(&record);
        let mut best = Prepared {
            record,
            ticks,
            delay: CommandDelay::NONE,
            warm_yaw: false,
        };
        if best.ticks.source != timing::PeriodSource::Nominal {
            return best;
        }
        let Some(p) = timing::run_length_period(&best.record) else {
            return best;
        };
        let other = Prepared {
            ticks: timing::reconstruct_with(&best.record, p, timing::PeriodSource::RunLength),
            record: best.record.clone(),
            delay: CommandDelay::NONE,
            warm_yaw: false,
        };
        let score = |x: &Prepared| {
            let e = replay(x, &RoverParams::UNITY, 2);
            ErrorSummary::of(&e).position_1s_median
        };
        if score(&other) < score(&best) {
            best = other;
        }
        best
    }
}

/// Prediction errors of one start row at both horizons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartError {
    /// Position error, units, at 1 s and 5 s (NaN where the record ends first).
    pub position: [f64; 2],
    /// Heading error, degrees.
    pub heading_deg: [f64; 2],
}

/// Smallest signed difference between two headings, degrees.
pub fn heading_diff_deg(a: f64, b: f64) -> f64 {
    (a - b + 180.0).rem_euclid(360.0) - 180.0
}

/// The rover's speed and yaw rate at row `k`, from the two ticks before it only (no peeking
/// at the future), extrapolated to the sample instant.
fn initial_state(p: &Prepared, k: usize) -> RoverState {
    let rows = &p.record.rows;
    let t = |i: usize| p.ticks.time_s(i);
    let (r0, r1, r2) = (&rows[k - 2], &rows[k - 1], &rows[k]);
    let (ta, tb) = (t(k) - t(k - 1), t(k - 1) - t(k - 2));
    let h = r1.follower_heading_deg.to_radians();
    let (s, c) = h.sin_cos();
    let along = |a: &super::record::Row, b: &super::record::Row| {
        (b.follower_x - a.follower_x) * s + (b.follower_z - a.follower_z) * c
    };
    let va = along(r1, r2) / ta;
    let vb = along(r0, r1) / tb;
    let wa = heading_diff_deg(r2.follower_heading_deg, r1.follower_heading_deg) / ta;
    let wb = heading_diff_deg(r1.follower_heading_deg, r0.follower_heading_deg) / tb;
    // Values at mid-tick; extrapolate by half a tick along the trend.
    let f = 0.5 * ta / (0.5 * (ta + tb));
    RoverState {
        x: r2.follower_x,
        z: r2.follower_z,
        heading_deg: r2.follower_heading_deg.rem_euclid(360.0),
        speed: va + (va - vb) * f,
        yaw_rate_dps: wa + (wa - wb) * f,
    }
}

/// The physics step at which each row's command reached the rover (its sample's step when
/// there is no delay). Never before the row's own sample, never after the next row's.
fn command_steps(p: &Prepared) -> Vec<i64> {
    let steps = &p.ticks.steps;
    let n = steps.len();
    (0..n)
        .map(|j| {
            let tick = if j + 1 < n {
                steps[j + 1] - steps[j]
            } else {
                (p.ticks.period_s / PHYSICS_STEP_S).round() as i64
            };
            let late = p.delay.seconds / PHYSICS_STEP_S + p.delay.ticks * tick as f64;
            steps[j] + (late.round() as i64).clamp(0, tick.max(0))
        })
        .collect()
}

/// The first row whose command a replay starting at step `s0` queues before it starts:
/// every command sent within `history_s` (still waiting out the dead time), and always the
/// last one sent before `s0`, the command in effect at the start. `DiffDrive::new` starts
/// with the wheels at rest, so with ticks longer than `history_s` (0.18 s: every convoy
/// record, pair `delta_time` 0.25 and 1) dropping it ran the first dead time of every
/// replay at zero power.
fn first_queued_row(cmd: &[i64], s0: i64, history_s: f64) -> usize {
    let sent_before = cmd.partition_point(|&c| c < s0);
    let mut i = sent_before.saturating_sub(1);
    // Times as products, not a product of the difference: the boundary case (a command
    // exactly `history_s` old) is decided as it always was.
    let t = |s: i64| s as f64 * PHYSICS_STEP_S;
    while i > 0 && t(s0) - t(cmd[i - 1]) <= history_s {
        i -= 1;
    }
    i
}

/// How far back a warm start begins: the yaw lag (0.1-0.22 s) has forgotten the starting
/// guess long before this.
pub const WARM_S: f64 = 1.0;

/// The row a warm start from row `k` begins at: the latest at least `WARM_S` earlier (row 2
/// at the earliest, which needs two rows before it), or `k` itself when there is none.
fn warm_row(steps: &[i64], k: usize) -> usize {
    let back = (WARM_S / PHYSICS_STEP_S).round() as i64;
    let j = steps[..k].partition_point(|&s| s <= steps[k] - back);
    if j == 0 || j - 1 < 2 {
        k
    } else {
        j - 1
    }
}

fn wheels(r: &super::record::Row) -> Wheels {
    Wheels {
        left: r.left,
        right: r.right,
        brake: 0.0,
    }
}

/// Replays every `stride`-th start row of a record and returns one error per start.
pub fn replay(p: &Prepared, params: &RoverParams, stride: usize) -> Vec<StartError> {
    let rows = &p.record.rows;
    let steps = &p.ticks.steps;
    let n = rows.len();
    let horizon_steps: Vec<i64> = HORIZONS_S
        .iter()
        .map(|h| (h / PHYSICS_STEP_S).round() as i64)
        .collect();
    // Commands older than this cannot still be waiting out the dead time; the last one sent
    // before the start is queued whatever its age (see `first_queued_row`).
    let history_s = params.dead_time_s + 2.0 * PHYSICS_STEP_S;
    let cmd = command_steps(p);
    let mut out = Vec::new();
    let mut k = 2;
    while k < n {
        // The row nearest each horizon.
        let mut targets = [None; 2];
        for (h, &hs) in horizon_steps.iter().enumerate() {
            let want = steps[k] + hs;
            let j = steps.partition_point(|&s| s < want);
            let best = [j.saturating_sub(1), j]
                .into_iter()
                .filter(|&j| j > k && j < n)
                .min_by_key(|&j| (steps[j] - want).abs());
            // Only if that row is within half a tick of the horizon (the record may end).
            if let Some(j) = best {
                if ((steps[j] - want).abs() as f64) * PHYSICS_STEP_S <= 0.5 * p.ticks.period_s {
                    targets[h] = Some(j);
                }
            }
        }
        if steps[k] + horizon_steps[0] > steps[n - 1] {
            break;
        }
        let Some(first) = targets[0] else {
            // A hiccup in the record (a tick far longer than the rest) left no row near 1 s.
            k += stride.max(1);
            continue;
        };
        // With a warm start the model runs from an earlier row, and at row k takes the
        // recorded pose and speed but keeps the yaw rate the past commands gave it.
        let k0 = if p.warm_yaw { warm_row(steps, k) } else { k };
        let mut rover = DiffDrive::new(*params, initial_state(p, k0));
        let s0 = steps[k];
        let mut next_row = first_queued_row(&cmd, steps[k0], history_s);
        while next_row < n && cmd[next_row] < steps[k0] {
            rover.command(
                cmd[next_row] as f64 * PHYSICS_STEP_S,
                wheels(&rows[next_row]),
            );
            next_row += 1;
        }
        let last = targets[1].unwrap_or(first);
        let mut err = StartError {
            position: [f64::NAN; 2],
            heading_deg: [f64::NAN; 2],
        };
        let mut s = steps[k0];
        loop {
            if s == s0 && k0 != k {
                rover.state = RoverState {
                    yaw_rate_dps: rover.state.yaw_rate_dps,
                    ..initial_state(p, k)
                };
            }
            while next_row < n && cmd[next_row] == s {
                rover.command(s as f64 * PHYSICS_STEP_S, wheels(&rows[next_row]));
                next_row += 1;
            }
            for (h, target) in targets.iter().enumerate() {
                if let Some(j) = *target {
                    if steps[j] == s {
                        let r = &rows[j];
                        let st = rover.state;
                        err.position[h] = (st.x - r.follower_x).hypot(st.z - r.follower_z);
                        err.heading_deg[h] =
                            heading_diff_deg(st.heading_deg, r.follower_heading_deg).abs();
                    }
                }
            }
            if s >= steps[last] {
                break;
            }
            rover.step(s as f64 * PHYSICS_STEP_S, PHYSICS_STEP_S);
            s += 1;
        }
        out.push(err);
        k += stride.max(1);
    }
    out
}

/// Median and 90th percentile of position and heading errors at both horizons.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorSummary {
    pub starts: usize,
    pub position_1s_median: f64,
    pub position_1s_p90: f64,
    pub heading_1s_median_deg: f64,
    pub heading_1s_p90_deg: f64,
    pub position_5s_median: f64,
    pub position_5s_p90: f64,
    pub heading_5s_median_deg: f64,
    pub heading_5s_p90_deg: f64,
}

pub use crate::stats::quantile_of as quantile;

impl ErrorSummary {
    pub fn of(errors: &[StartError]) -> ErrorSummary {
        let col = |f: &dyn Fn(&StartError) -> f64| -> Vec<f64> { errors.iter().map(f).collect() };
        let p1 = col(&|e| e.position[0]);
        let h1 = col(&|e| e.heading_deg[0]);
        let p5 = col(&|e| e.position[1]);
        let h5 = col(&|e| e.heading_deg[1]);
        ErrorSummary {
            starts: errors.len(),
            position_1s_median: quantile(&p1, 0.5),
            position_1s_p90: quantile(&p1, 0.9),
            heading_1s_median_deg: quantile(&h1, 0.5),
            heading_1s_p90_deg: quantile(&h1, 0.9),
            position_5s_median: quantile(&p5, 0.5),
            position_5s_p90: quantile(&p5, 0.9),
            heading_5s_median_deg: quantile(&h5, 0.5),
            heading_5s_p90_deg: quantile(&h5, 0.9),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::record::Row;
    use std::path::PathBuf;

    #[test]
    fn heading_difference_wraps() {
        assert!((heading_diff_deg(359.0, 1.0) + 2.0).abs() < 1e-12);
        assert!((heading_diff_deg(1.0, 359.0) - 2.0).abs() < 1e-12);
    }

    /// A record of the model itself driving commands that change every `period` ticks,
    /// each tick `steps_per_tick(k)` physics steps long.
    fn model_record(
        rows_n: usize,
        delta_time: f64,
        steps_per_tick: impl Fn(usize) -> i64,
        command: impl Fn(usize) -> (f64, f64),
    ) -> Prepared {
        model_record_late(rows_n, delta_time, steps_per_tick, command, 0)
    }

    /// The same, with each command reaching the rover `late` physics steps after its row's
    /// sample (within the tick).
    fn model_record_late(
        rows_n: usize,
        delta_time: f64,
        steps_per_tick: impl Fn(usize) -> i64,
        command: impl Fn(usize) -> (f64, f64),
        late: i64,
    ) -> Prepared {
        let params = RoverParams::UNITY;
        let mut rover = DiffDrive::new(params, RoverState::default());
        let mut rows = Vec::new();
        let mut s = 0i64;
        let mut steps = Vec::new();
        for k in 0..rows_n {
            let st = rover.state;
            let (l, r) = command(k);
            rows.push(Row {
                nominal_time: k as f64 * delta_time,
                follower_x: st.x,
                follower_z: st.z,
                follower_heading_deg: st.heading_deg,
                leader_x: 1.0,
                leader_z: 15.0 + (s as f64 * 0.02 * 4.0).floor(),
                left: l,
                right: r,
            });
            steps.push(s);
            let wheels = Wheels {
                left: l,
                right: r,
                brake: 0.0,
            };
            for i in 0..steps_per_tick(k) {
                if i == late {
                    rover.command(s as f64 * PHYSICS_STEP_S, wheels);
                }
                rover.step(s as f64 * PHYSICS_STEP_S, PHYSICS_STEP_S);
                s += 1;
            }
        }
        let record = Record {
            path: PathBuf::from("m.csv"),
            name: "m.csv".into(),
            delta_time,
            rows,
            skipped_rows: 0,
        };
        let mut p = Prepared::new(record);
        p.ticks.steps = steps;
        p
    }

    /// A record made by the model itself replays with no error at all.
    #[test]
    fn a_record_of_the_model_replays_exactly() {
        let p = model_record(
            120,
            0.1,
            |k| if k % 3 == 0 { 6 } else { 7 },
            |k| {
                if k % 40 < 20 {
                    (80.0, 60.0)
                } else {
                    (40.0, 70.0)
                }
            },
        );
        let errs = replay(&p, &RoverParams::UNITY, 1);
        let sum = ErrorSummary::of(&errs);
        assert!(sum.starts > 50);
        // The initial speed is estimated from the past poses, so not exactly zero.
        assert!(sum.position_1s_median < 0.02, "{sum:?}");
        assert!(sum.position_5s_median < 0.2, "{sum:?}");
    }

    /// Regression: with ticks longer than the dead time plus two steps (the convoy records'
    /// 0.36 s), the command sent at the row before the start is older than the queued
    /// history, and was dropped: the replay ran its first dead time at zero power and lost
    /// speed it should have held. Holding a steady full-power command, the model's own
    /// record must replay as well as with short ticks.
    #[test]
    fn replay_keeps_the_command_in_effect_at_a_start_with_long_ticks() {
        let p = model_record(60, 0.1, |_| 18, |_| (100.0, 100.0));
        let cmd = command_steps(&p);
        let queued = first_queued_row(
            &cmd,
            p.ticks.steps[10],
            RoverParams::UNITY.dead_time_s + 0.04,
        );
        assert_eq!(queued, 9, "the command in effect at row 10 is row 9's");
        let sum = ErrorSummary::of(&replay(&p, &RoverParams::UNITY, 1));
        assert!(sum.starts > 40, "{sum:?}");
        // Dropping row k-1's command lost 0.065 units at 1 s and 0.22 at 5 s here.
        assert!(sum.position_1s_median < 0.02, "{sum:?}");
        assert!(sum.position_5s_median < 0.1, "{sum:?}");
    }

    /// A record whose commands reached the rover late (as a loop that reads a pose, then
    /// serves other rovers before commanding this one, would make) replays far better
    /// with the matching `CommandDelay` than with none: the delay knob moves the commands
    /// where they were applied.
    #[test]
    fn a_command_delay_replays_a_late_record() {
        let steer = |k: usize| {
            if k % 6 < 3 {
                (90.0, 40.0)
            } else {
                (40.0, 90.0)
            }
        };
        let mut p = model_record_late(80, 0.1, |_| 18, steer, 9);
        let none = ErrorSummary::of(&replay(&p, &RoverParams::UNITY, 1));
        p.delay = CommandDelay {
            seconds: 0.0,
            ticks: 0.5,
        };
        let matched = ErrorSummary::of(&replay(&p, &RoverParams::UNITY, 1));
        assert!(matched.starts > 40, "{matched:?}");
        // What is left is the starting yaw rate's finite-difference guess.
        assert!(matched.heading_1s_median_deg < 0.3, "{matched:?}");
        assert!(
            none.heading_1s_median_deg > 3.0 * matched.heading_1s_median_deg,
            "{none:?} vs {matched:?}"
        );
    }

    /// A warm start replays the model's own record at least as well (its yaw rate comes
    /// from the commands, which made the record), and only looks back: it never needs a
    /// row after the start.
    #[test]
    fn a_warm_yaw_start_replays_the_models_own_record() {
        let steer = |k: usize| {
            if k % 4 < 2 {
                (90.0, 40.0)
            } else {
                (40.0, 90.0)
            }
        };
        let mut p = model_record(80, 0.1, |_| 18, steer);
        let cold = ErrorSummary::of(&replay(&p, &RoverParams::UNITY, 1));
        p.warm_yaw = true;
        let warm = ErrorSummary::of(&replay(&p, &RoverParams::UNITY, 1));
        assert_eq!(warm.starts, cold.starts);
        assert!(
            warm.heading_1s_median_deg < 0.5 * cold.heading_1s_median_deg,
            "{warm:?} vs {cold:?}"
        );
        let steps = &p.ticks.steps;
        assert_eq!(warm_row(steps, 2), 2, "no row 1 s before row 2");
        let j = warm_row(steps, 20);
        assert!(j < 20 && steps[20] - steps[j] >= 50 && steps[20] - steps[j + 1] < 50);
    }
}
