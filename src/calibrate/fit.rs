//! Fits the rover model's constants to the records: Nelder-Mead over the continuous
//! constants inside a search over the dead time (whole physics steps, because commands take
//! effect on step boundaries), trained on odd-numbered runs and checked on even ones and on
//! the longer-sleep runs (see [`Role`]), set by set.
use std::fmt::Write;

use argmin::core::{
    CostFunction, Executor, IterState, Problem, Solver, State, TerminationReason,
    TerminationStatus, KV,
};
use argmin::solver::neldermead::NelderMead;
use nalgebra::DVector;

use super::replay::{self, ErrorSummary, Prepared, StartError};
use super::report::{par_map, Role, CHECK_DELTA_TIME, FAST_DELTA_TIME};
use super::RecordSet;
use crate::plant::RoverParams;
use crate::sim::PHYSICS_STEP_S;

/// Start rows used while searching (every n-th) and in the final polish.
pub const SEARCH_STRIDE: usize = 4;
pub const POLISH_STRIDE: usize = 2;
/// Evaluations of the loss per Nelder-Mead run: the first fit, each dead time tried, the
/// final polish; the first fit and the polish restart the simplex `RESTARTS` times from
/// the best point (a simplex in 12 dimensions collapses long before the optimum).
pub const FIRST_EVALS: usize = 600;
pub const DEAD_TIME_EVALS: usize = 150;
pub const POLISH_EVALS: usize = 600;
pub const RESTARTS: usize = 3;
/// Dead times tried, in physics steps: 0 to 0.3 s. The convoy scene's loss falls on past
/// 0.3 s only by trading the yaw lag for dead time (0.4 s: `yaw_tau_s` 0.05, training loss
/// 2 % lower, held-out medians within 0.003 units and 0.03 deg): the search keeps a lag a lag.
pub const DEAD_TIME_STEPS: std::ops::RangeInclusive<u32> = 0..=15;

/// Error scales of the loss: the targets, so each horizon weighs the same.
const SCALE_POSITION_1S: f64 = 0.15;
const SCALE_HEADING_1S_DEG: f64 = 2.0;
const SCALE_POSITION_5S: f64 = 1.0;

/// A constant a fit moves (of the rover model, or of the Leader's drive), with the range it
/// may take and its first search step.
pub struct Knob<T> {
    pub name: &'static str,
    pub get: fn(&T) -> f64,
    pub set: fn(&mut T, f64),
    pub lo: f64,
    pub hi: f64,
    pub step: f64,
}

/// Sets every knob of `target` from a point of the search space, clamped into its range.
pub fn set_clamped<T>(target: &mut T, knobs: &[Knob<T>], x: &[f64]) {
    for (k, v) in knobs.iter().zip(x) {
        (k.set)(target, v.clamp(k.lo, k.hi));
    }
}

macro_rules! knob {
    ($field:ident, $lo:expr, $hi:expr, $step:expr) => {
        Knob {
            name: stringify!($field),
            get: |p| p.$field,
            set: |p, v| p.$field = v,
            lo: $lo,
            hi: $hi,
            step: $step,
        }
    };
}
pub(crate) use knob;

/// The constants fitted (the dead time is searched separately).
pub fn knobs() -> Vec<Knob<RoverParams>> {
    vec![
        knob!(top_speed, 1.0, 8.0, 0.5),
        knob!(speed_exponent, 0.1, 1.5, 0.1),
        knob!(power_deadband, 0.0, 40.0, 3.0),
        knob!(tau_up_s, 0.3, 30.0, 1.0),
        knob!(tau_down_s, 0.3, 30.0, 1.0),
        knob!(max_accel, 0.05, 5.0, 0.2),
        knob!(max_decel, 0.05, 5.0, 0.1),
        knob!(yaw_gain_dps, 0.005, 0.5, 0.02),
        knob!(yaw_gain_per_speed, -0.3, 2.0, 0.1),
        knob!(max_yaw_dps, 0.5, 80.0, 1.0),
        knob!(spin_yaw_dps, 0.5, 40.0, 1.0),
        knob!(yaw_tau_s, 0.02, 3.0, 0.1),
    ]
}

fn robust(x: f64) -> f64 {
    // Cauchy: outliers (a record's glitch, a collision) cannot dominate the fit.
    (1.0 + x * x).ln()
}

/// Mean robust loss of the predictions over every start of the records.
pub fn loss(records: &[Prepared], params: &RoverParams, stride: usize) -> f64 {
    let parts: Vec<(f64, usize)> = par_map(records, |p| {
        let errs = replay::replay(p, params, stride);
        let mut sum = 0.0;
        for e in &errs {
            sum += robust(e.position[0] / SCALE_POSITION_1S);
            sum += robust(e.heading_deg[0] / SCALE_HEADING_1S_DEG);
            if e.position[1].is_finite() {
                sum += robust(e.position[1] / SCALE_POSITION_5S);
            }
        }
        (sum, errs.len())
    });
    let (s, n) = parts
        .iter()
        .fold((0.0, 0usize), |(s, n), (a, b)| (s + a, n + b));
    if n == 0 || !s.is_finite() {
        f64::INFINITY
    } else {
        s / n as f64
    }
}

/// The loss as argmin sees it; NaN counts as infinitely bad, so the simplex can always
/// order its vertices.
struct Objective<'a>(&'a dyn Fn(&[f64]) -> f64);

impl CostFunction for Objective<'_> {
    type Param = DVector<f64>;
    type Output = f64;

    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        let v = (self.0)(x.as_slice());
        Ok(if v.is_nan() { f64::INFINITY } else { v })
    }
}

type Simplex = NelderMead<DVector<f64>, f64>;
type NmState = IterState<DVector<f64>, (), (), (), (), f64>;

/// argmin's Nelder-Mead, stopped after `max_evals` evaluations of the loss rather than
/// after a number of iterations: an iteration costs one evaluation, two, or n + 2 when
/// the simplex shrinks, and the evaluations are what a fit pays for.
struct EvalBudget {
    simplex: Simplex,
    max_evals: u64,
}

impl<'a> Solver<Objective<'a>, NmState> for EvalBudget {
    fn name(&self) -> &str {
        "Nelder-Mead within an evaluation budget"
    }

    fn init(
        &mut self,
        problem: &mut Problem<Objective<'a>>,
        state: NmState,
    ) -> Result<(NmState, Option<KV>), argmin::core::Error> {
        self.simplex.init(problem, state)
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<Objective<'a>>,
        state: NmState,
    ) -> Result<(NmState, Option<KV>), argmin::core::Error> {
        self.simplex.next_iter(problem, state)
    }

    fn terminate(&mut self, state: &NmState) -> TerminationStatus {
        let evals = state.get_func_counts().get("cost_count").copied();
        if evals.unwrap_or(0) >= self.max_evals {
            return TerminationStatus::Terminated(TerminationReason::SolverExit(
                "evaluation budget spent".into(),
            ));
        }
        <Simplex as Solver<Objective<'a>, NmState>>::terminate(&mut self.simplex, state)
    }
}

/// Spread of the simplex's values below which it has collapsed and stops early: far
/// below any difference between two fits (the budget is what normally ends a run).
const SD_TOLERANCE: f64 = 1e-12;

/// Minimises `f` from `x0` with argmin's Nelder-Mead, the first simplex `x0` and `x0`
/// moved by `steps[i]` along each axis, for at most about `max_evals` evaluations (a final
/// shrink may spend n more); returns the best point and value.
pub fn nelder_mead(
    f: &dyn Fn(&[f64]) -> f64,
    x0: &[f64],
    steps: &[f64],
    max_evals: usize,
) -> (Vec<f64>, f64) {
    let start = DVector::from_column_slice(x0);
    let mut vertices = vec![start.clone()];
    for (i, step) in steps.iter().enumerate() {
        let mut x = start.clone();
        x[i] += step;
        vertices.push(x);
    }
    let solver = EvalBudget {
        simplex: NelderMead::new(vertices)
            .with_sd_tolerance(SD_TOLERANCE)
            .unwrap_or_else(|e| unreachable!("a positive constant tolerance is valid: {e}")),
        max_evals: max_evals as u64,
    };
    let run = Executor::new(Objective(f), solver)
        .configure(|s| s.counting(true).max_iters(u64::MAX))
        .run();
    let best = run.ok().and_then(|r| {
        let s = r.state();
        Some((s.get_best_param()?.as_slice().to_vec(), s.get_best_cost()))
    });
    // The objective never fails and NaN is mapped away, so argmin has nothing to stop on
    // but the budget and the tolerance; should it still give up, the start stands.
    best.unwrap_or_else(|| {
        tracing::warn!("Nelder-Mead stopped without a point; keeping the start");
        (x0.to_vec(), f(x0))
    })
}

/// Applies a point of the search space to `base`, clamping every knob into its range.
fn apply(base: &RoverParams, knobs: &[Knob<RoverParams>], x: &[f64]) -> RoverParams {
    let mut p = *base;
    set_clamped(&mut p, knobs, x);
    p
}

/// Fits the continuous constants for a fixed dead time.
pub fn fit_continuous(
    train: &[Prepared],
    start: &RoverParams,
    stride: usize,
    max_evals: usize,
) -> (RoverParams, f64) {
    let knobs = knobs();
    let x0: Vec<f64> = knobs.iter().map(|k| (k.get)(start)).collect();
    let steps: Vec<f64> = knobs.iter().map(|k| k.step).collect();
    let f = |x: &[f64]| {
        let p = apply(start, &knobs, x);
        // Outside the ranges the clamp holds the model still; a penalty keeps the simplex in.
        let out: f64 = knobs
            .iter()
            .zip(x)
            .map(|(k, v)| ((k.lo - v).max(0.0) + (v - k.hi).max(0.0)) / k.step)
            .sum();
        loss(train, &p, stride) + out
    };
    let (x, fx) = nelder_mead(&f, &x0, &steps, max_evals);
    (apply(start, &knobs, &x), fx)
}

/// The records a fit trains on (odd run numbers) and is checked on (even), fast ones only.
pub fn split(prepared: &[Prepared]) -> (Vec<Prepared>, Vec<Prepared>) {
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for p in prepared {
        match Role::of(p) {
            Role::Train => train.push(p.clone()),
            Role::HeldOut => test.push(p.clone()),
            Role::Check | Role::Slow => {}
        }
    }
    (train, test)
}

/// One set's figures before and after a fit.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SetOutcome {
    pub name: String,
    pub train_files: usize,
    pub test_files: usize,
    pub check_files: usize,
    pub train_before: ErrorSummary,
    pub train_after: ErrorSummary,
    pub test_before: ErrorSummary,
    pub test_after: ErrorSummary,
    /// The records with 0.1 < delta_time <= 0.25, fitted by nothing.
    pub check_before: ErrorSummary,
    pub check_after: ErrorSummary,
}

/// What `convoy calibrate --fit` reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FitOutcome {
    pub start: RoverParams,
    pub fitted: RoverParams,
    /// Training records of every set, pooled into one fit.
    pub train_files: usize,
    pub sets: Vec<SetOutcome>,
    /// Loss at each dead time tried (s, loss).
    pub dead_time_search: Vec<(f64, f64)>,
}

fn summary(records: &[Prepared], p: &RoverParams) -> ErrorSummary {
    let errs: Vec<StartError> = par_map(records, |r| replay::replay(r, p, 1))
        .into_iter()
        .flatten()
        .collect();
    ErrorSummary::of(&errs)
}

/// Fits from `start` on the training records of every set pooled: Nelder-Mead at the
/// starting dead time, then a short one at each dead time of `DEAD_TIME_STEPS`, then a long
/// polish at the best.
pub fn run(sets: &[RecordSet], start: &RoverParams) -> FitOutcome {
    let train: Vec<Prepared> = sets.iter().flat_map(|s| split(&s.records).0).collect();
    let (mut first, mut l) = (*start, f64::INFINITY);
    for _ in 0..RESTARTS {
        (first, l) = fit_continuous(&train, &first, SEARCH_STRIDE, FIRST_EVALS);
    }
    tracing::info!(
        "first fit at dead time {:.2} s: loss {l:.5}",
        start.dead_time_s
    );
    let mut best = (first, f64::INFINITY);
    let mut search = Vec::new();
    for steps in DEAD_TIME_STEPS {
        let mut p = first;
        p.dead_time_s = steps as f64 * PHYSICS_STEP_S;
        let (fitted, l) = fit_continuous(&train, &p, SEARCH_STRIDE, DEAD_TIME_EVALS);
        tracing::info!("dead time {:.2} s: loss {l:.5}", p.dead_time_s);
        search.push((p.dead_time_s, l));
        if l < best.1 {
            best = (fitted, l);
        }
    }
    let (mut fitted, mut l) = best;
    for _ in 0..RESTARTS {
        (fitted, l) = fit_continuous(&train, &fitted, POLISH_STRIDE, POLISH_EVALS);
    }
    tracing::info!(
        "polished at dead time {:.2} s: loss {l:.5}",
        fitted.dead_time_s
    );
    let outcomes = sets
        .iter()
        .map(|set| {
            let (tr, te) = split(&set.records);
            let check: Vec<Prepared> = set
                .records
                .iter()
                .filter(|p| Role::of(p) == Role::Check)
                .cloned()
                .collect();
            SetOutcome {
                name: set.name.clone(),
                train_files: tr.len(),
                test_files: te.len(),
                check_files: check.len(),
                train_before: summary(&tr, start),
                train_after: summary(&tr, &fitted),
                test_before: summary(&te, start),
                test_after: summary(&te, &fitted),
                check_before: summary(&check, start),
                check_after: summary(&check, &fitted),
            }
        })
        .collect();
    FitOutcome {
        start: *start,
        fitted,
        train_files: train.len(),
        sets: outcomes,
        dead_time_search: search,
    }
}

impl FitOutcome {
    pub fn text(&self) -> String {
        let mut s = String::new();
        let row = |s: &mut String, name: &str, e: &ErrorSummary| {
            if e.starts == 0 {
                return;
            }
            let _ = writeln!(
                s,
                "  {name:<14} starts {:>6}  p1 med {:.3} p90 {:.3}  h1 med {:.2} p90 {:.2}  p5 med {:.3} p90 {:.3}",
                e.starts,
                e.position_1s_median,
                e.position_1s_p90,
                e.heading_1s_median_deg,
                e.heading_1s_p90_deg,
                e.position_5s_median,
                e.position_5s_p90
            );
        };
        let names: Vec<&str> = self.sets.iter().map(|s| s.name.as_str()).collect();
        let _ = writeln!(
            s,
            "fit on {} odd-numbered records of {} (delta_time <= {FAST_DELTA_TIME}), checked on the even-numbered ones and on those with {FAST_DELTA_TIME} < delta_time <= {CHECK_DELTA_TIME}:",
            self.train_files,
            names.join(" + ")
        );
        for set in &self.sets {
            let _ = writeln!(
                s,
                "{}: {} train, {} test, {} check files",
                set.name, set.train_files, set.test_files, set.check_files
            );
            row(&mut s, "train before", &set.train_before);
            row(&mut s, "train after", &set.train_after);
            row(&mut s, "test before", &set.test_before);
            row(&mut s, "test after", &set.test_after);
            row(&mut s, "check before", &set.check_before);
            row(&mut s, "check after", &set.check_after);
        }
        let _ = writeln!(s, "dead time search (s, loss):");
        for (d, l) in &self.dead_time_search {
            let _ = writeln!(s, "  {d:.2} {l:.5}");
        }
        let _ = writeln!(s, "\nfitted constants, ready for src/plant.rs:\n");
        s.push_str(&rust_literal(&self.fitted));
        s
    }
}

/// `RoverParams` as Rust source.
pub fn rust_literal(p: &RoverParams) -> String {
    let mut s = String::from("pub const FITTED: RoverParams = RoverParams {\n");
    for (name, v) in p.fields() {
        let _ = writeln!(s, "    {name}: {v:.4},");
    }
    s.push_str("};\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let f = |x: &[f64]| (x[0] - 3.0).powi(2) + 10.0 * (x[1] + 1.0).powi(2);
        let (x, fx) = nelder_mead(&f, &[0.0, 0.0], &[1.0, 1.0], 500);
        assert!(
            (x[0] - 3.0).abs() < 1e-3 && (x[1] + 1.0).abs() < 1e-3,
            "{x:?}"
        );
        assert!(fx < 1e-6);
    }

    #[test]
    fn nelder_mead_spends_its_budget_of_evaluations_not_iterations() {
        let calls = std::cell::Cell::new(0usize);
        // Rosenbrock in four dimensions: far from converged after 60 evaluations.
        let f = |x: &[f64]| {
            calls.set(calls.get() + 1);
            x.windows(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum()
        };
        let (x, fx) = nelder_mead(&f, &[-1.2, 1.0, -1.2, 1.0], &[0.5; 4], 60);
        // The last iteration may shrink the simplex: n more evaluations past the budget.
        assert!((60..=60 + 4 + 1).contains(&calls.get()), "{}", calls.get());
        assert_eq!(f(&x), fx);
    }

    #[test]
    fn nelder_mead_treats_nan_as_worst() {
        // NaN right of 1: the minimum of (x - 3)^2 there is out of reach, so it ends at 1.
        let f = |x: &[f64]| {
            if x[0] > 1.0 {
                f64::NAN
            } else {
                (x[0] - 3.0).powi(2)
            }
        };
        let (x, fx) = nelder_mead(&f, &[0.0], &[0.5], 200);
        assert!(fx.is_finite() && (x[0] - 1.0).abs() < 1e-3, "{x:?} {fx}");
    }
}
