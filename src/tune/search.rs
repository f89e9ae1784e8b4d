//! `convoy tune`: random search, grid search and CMA-ES over a law's gains, on in-process
//! episodes over many seeds and the scripted scenarios; seeded, reproducible, on all cores.
use std::sync::Mutex;

use cmaes::{CMAESOptions, DVector};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::episode::{run_episodes, EpisodeResult};
use crate::config::{Config, Scenario};
use crate::control::{LawConfig, PredictiveGains, SeedGains};

/// One tunable gain and the box it is searched in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    pub name: &'static str,
    pub lo: f64,
    pub hi: f64,
}

const fn p(name: &'static str, lo: f64, hi: f64) -> Param {
    Param { name, lo, hi }
}

/// The search space of a law, most influential gains first (grid search uses the first few).
pub fn space(law: &LawConfig) -> Vec<Param> {
    match law {
        LawConfig::Seed(_) => vec![
            p("k_p", 1.0, 60.0),
            p("coeff", 0.0, 6.0),
            p("growth", 1.0, 20.0),
            p("mid", -2.0, 3.0),
            p("k_d", 0.0, 1.0),
            p("k_i", 0.0, 2.0),
        ],
        LawConfig::Predictive(_) => vec![
            p("k_e", 0.05, 2.0),
            p("k_v", 0.0, 2.0),
            p("t_v", 0.2, 3.0),
            p("k_a", 0.0, 2.0),
            p("k_theta", 0.2, 5.0),
            p("k_i", 0.0, 0.5),
            p("k_i_theta", 0.0, 1.0),
            p("alpha", 0.1, 1.0),
            p("beta", 0.01, 0.8),
            p("alpha_own", 0.02, 1.0),
            p("beta_own", 0.002, 0.3),
            p("a_filter", 0.05, 1.0),
            p("a_filter_head", 0.02, 1.0),
            p("w_intent", 0.0, 1.0),
            p("lookahead_s", 0.0, 1.0),
        ],
    }
}

fn field<'a>(law: &'a mut LawConfig, name: &str) -> Option<&'a mut f64> {
    match law {
        LawConfig::Seed(g) => seed_field(g, name),
        LawConfig::Predictive(g) => predictive_field(g, name),
    }
}

fn seed_field<'a>(g: &'a mut SeedGains, name: &str) -> Option<&'a mut f64> {
    Some(match name {
        "k_p" => &mut g.k_p,
        "k_i" => &mut g.k_i,
        "k_d" => &mut g.k_d,
        "growth" => &mut g.growth,
        "mid" => &mut g.mid,
        "coeff" => &mut g.coeff,
        _ => return None,
    })
}

fn predictive_field<'a>(g: &'a mut PredictiveGains, name: &str) -> Option<&'a mut f64> {
    Some(match name {
        "k_e" => &mut g.k_e,
        "k_v" => &mut g.k_v,
        "t_v" => &mut g.t_v,
        "k_a" => &mut g.k_a,
        "k_theta" => &mut g.k_theta,
        "k_i" => &mut g.k_i,
        "k_i_theta" => &mut g.k_i_theta,
        "alpha" => &mut g.alpha,
        "beta" => &mut g.beta,
        "alpha_own" => &mut g.alpha_own,
        "beta_own" => &mut g.beta_own,
        "a_filter" => &mut g.a_filter,
        "a_filter_head" => &mut g.a_filter_head,
        "w_intent" => &mut g.w_intent,
        "lookahead_s" => &mut g.lookahead_s,
        "headway_s" => &mut g.headway_s,
        "headway_v_ref" => &mut g.headway_v_ref,
        "headway_max" => &mut g.headway_max,
        "headway_min" => &mut g.headway_min,
        "headway_min_head" => &mut g.headway_min_head,
        "intent_cap" => &mut g.intent_cap,
        "brake_max" => &mut g.brake_max,
        "brake_margin" => &mut g.brake_margin,
        _ => return None,
    })
}

/// The law with the gains of a point in the unit cube (clamped into it).
pub fn apply(law: &LawConfig, params: &[Param], unit: &[f64]) -> LawConfig {
    let mut out = *law;
    for (p, u) in params.iter().zip(unit) {
        if let Some(f) = field(&mut out, p.name) {
            *f = p.lo + (p.hi - p.lo) * u.clamp(0.0, 1.0);
        }
    }
    out
}

/// Where a law's gains sit in the unit cube.
pub fn to_unit(law: &LawConfig, params: &[Param]) -> Vec<f64> {
    let mut l = *law;
    params
        .iter()
        .map(|p| {
            field(&mut l, p.name).map_or(0.5, |f| ((*f - p.lo) / (p.hi - p.lo)).clamp(0.0, 1.0))
        })
        .collect()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Random,
    Grid,
    Cmaes,
}

/// What the objective is measured on.
#[derive(Debug, Clone)]
pub struct Workload {
    pub seeds: (u64, u64),
    /// `None` is the random Leader; each scenario adds one episode per seed.
    pub drives: Vec<Option<Scenario>>,
    /// Adds, per seed, a random-Leader episode of the Leader and its first follower in the
    /// `perturbed` world (the robustness check is made on a pair).
    pub perturb: bool,
}

/// How a set of gains did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Score {
    /// Maximised: minus 20x the shortfall of each group (random Leader, scenarios, perturbed
    /// pair) below its in-band target (99.5 %, 99.5 %, 99 %), minus 5x the worst group's
    /// too-close fraction, minus the growth of the spacing-error RMS down the chain, minus a
    /// small share of the RMS itself, plus a tenth of the worst group's in-band fraction.
    pub objective: f64,
    /// Mean in-band fraction over every follower of every episode.
    pub in_band: f64,
    /// The lowest of the groups' mean in-band fractions.
    pub worst_group_in_band: f64,
    pub too_close: f64,
    /// Largest ratio of mean spacing-error RMS from follower i to i+1, from the second
    /// follower down, unperturbed episodes (0 for a pair).
    pub worst_rms_ratio: f64,
    pub min_distance: f64,
}

/// Penalty weights of the objective.
const TOO_CLOSE_WEIGHT: f64 = 5.0;
const RMS_GROWTH_WEIGHT: f64 = 0.5;
/// A small reward for tight spacing, so gains that all keep 100 % in band still differ.
const RMS_WEIGHT: f64 = 0.02;

const SHORTFALL_WEIGHT: f64 = 20.0;

/// The mean in-band fraction each group must reach (the targets).
fn target(g: Group) -> f64 {
    match g {
        Group::Random | Group::Scenario => 0.995,
        Group::Perturbed => 0.99,
    }
}

/// Which part of the workload an episode belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Group {
    Random,
    Scenario,
    Perturbed,
}

pub fn score(results: &[(Group, EpisodeResult)]) -> Score {
    let mut groups: Vec<(Group, f64, f64, f64)> = Vec::new(); // group, in band, too close, n
    let mut in_band = 0.0;
    let mut too_close = 0.0;
    let mut n = 0.0;
    let mut min_distance = f64::INFINITY;
    let positions = results
        .iter()
        .map(|(_, r)| r.followers.len())
        .max()
        .unwrap_or(0);
    let mut rms = vec![0.0; positions];
    let mut per_position = vec![0usize; positions];
    for (g, r) in results {
        let slot = match groups.iter().position(|x| x.0 == *g) {
            Some(i) => i,
            None => {
                groups.push((*g, 0.0, 0.0, 0.0));
                groups.len() - 1
            }
        };
        for (i, f) in r.followers.iter().enumerate() {
            in_band += f.in_band;
            too_close += f.too_close;
            n += 1.0;
            groups[slot].1 += f.in_band;
            groups[slot].2 += f.too_close;
            groups[slot].3 += 1.0;
            min_distance = min_distance.min(f.min_distance);
            if *g != Group::Perturbed {
                rms[i] += f.spacing_rms;
                per_position[i] += 1;
            }
        }
    }
    for (x, k) in rms.iter_mut().zip(&per_position) {
        *x /= (*k).max(1) as f64;
    }
    let n = if n > 0.0 { n } else { 1.0 };
    let worst_in_band = groups
        .iter()
        .map(|g| g.1 / g.3.max(1.0))
        .fold(f64::INFINITY, f64::min);
    let worst_too_close = groups
        .iter()
        .map(|g| g.2 / g.3.max(1.0))
        .fold(0.0, f64::max);
    // The first follower's spacing carries the Leader's 4 Hz GPS sawtooth; string
    // stability is judged from the second follower down.
    let ratios: Vec<f64> = rms
        .windows(2)
        .skip(1)
        .map(|w| if w[0] > 0.0 { w[1] / w[0] } else { 1.0 })
        .collect();
    let worst_rms_ratio = ratios.iter().copied().fold(0.0, f64::max);
    let growth: f64 = ratios.iter().map(|r| (r - 1.0).max(0.0)).sum();
    let mean_rms = rms.iter().sum::<f64>() / positions.max(1) as f64;
    let worst_in_band = if worst_in_band.is_finite() {
        worst_in_band
    } else {
        0.0
    };
    // Falling short of a group's target costs far more than anything else, so the search
    // first meets every target, then works on string stability and tightness.
    let shortfall: f64 = groups
        .iter()
        .map(|g| (target(g.0) - g.1 / g.3.max(1.0)).max(0.0))
        .sum();
    let objective = 0.1 * worst_in_band
        - SHORTFALL_WEIGHT * shortfall
        - TOO_CLOSE_WEIGHT * worst_too_close
        - RMS_GROWTH_WEIGHT * growth
        - RMS_WEIGHT * mean_rms;
    Score {
        objective: if objective.is_finite() {
            objective
        } else {
            f64::MIN
        },
        in_band: in_band / n,
        worst_group_in_band: worst_in_band,
        too_close: too_close / n,
        worst_rms_ratio,
        min_distance,
    }
}

/// Every episode of the workload for one law, on all cores; grouped by Leader drive, so
/// that runs of one drive share SIMD lanes.
pub fn episodes(cfg: &Config, law: &LawConfig, w: &Workload) -> Vec<(Group, EpisodeResult)> {
    let seeds = w.seeds.0..=w.seeds.1;
    let mut jobs: Vec<(Group, Config)> = Vec::new();
    for drive in &w.drives {
        for seed in seeds.clone() {
            let mut c = cfg.clone();
            c.run.seed = seed;
            c.control.law = *law;
            c.scenario = drive.clone();
            let group = if drive.is_some() {
                Group::Scenario
            } else {
                Group::Random
            };
            jobs.push((group, c));
        }
    }
    if w.perturb {
        for seed in seeds {
            let mut c = cfg.clone();
            c.run.seed = seed;
            c.control.law = *law;
            c.scenario = None;
            c.topology.rovers.truncate(2);
            jobs.push((Group::Perturbed, super::perturb::perturbed(&c)));
        }
    }
    let (groups, jobs): (Vec<Group>, Vec<Config>) = jobs.into_iter().unzip();
    groups.into_iter().zip(run_episodes(&jobs)).collect()
}

#[derive(Debug, Clone, Serialize)]
pub struct Trial {
    pub unit: Vec<f64>,
    pub score: Score,
}

#[derive(Debug, Clone)]
pub struct TuneResult {
    pub method: Method,
    pub law: LawConfig,
    pub best: Trial,
    pub start: Score,
    pub trials: usize,
}

/// Searches the law of `cfg` with `budget` evaluations of the workload.
pub fn tune(
    cfg: &Config,
    method: Method,
    budget: usize,
    seed: u64,
    w: &Workload,
    progress: bool,
) -> TuneResult {
    let params = space(&cfg.control.law);
    let start_unit = to_unit(&cfg.control.law, &params);
    let bar = if progress {
        ProgressBar::new(budget as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} evaluations, {elapsed} ({eta} left) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let best: Mutex<Option<Trial>> = Mutex::new(None);
    let evaluate = |unit: &[f64]| -> Score {
        let law = apply(&cfg.control.law, &params, unit);
        let s = score(&episodes(cfg, &law, w));
        let mut b = best.lock().unwrap_or_else(|e| e.into_inner());
        // Ties go to the earlier point in the unit cube's order, so parallel evaluation
        // order cannot change the result.
        let better = match b.as_ref() {
            None => true,
            Some(t) => {
                s.objective > t.score.objective
                    || (s.objective == t.score.objective
                        && unit
                            .iter()
                            .zip(&t.unit)
                            .find(|(a, b)| a != b)
                            .is_some_and(|(a, b)| a < b))
            }
        };
        if better {
            *b = Some(Trial {
                unit: unit.to_vec(),
                score: s,
            });
            bar.set_message(format!(
                "best {:.4} (in band {:.2} %)",
                s.objective,
                100.0 * s.in_band
            ));
        }
        drop(b);
        bar.inc(1);
        s
    };
    let start = evaluate(&start_unit);
    let remaining = budget.saturating_sub(1);
    match method {
        Method::Random => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // One point at a time (each point's episodes already fill the cores).
            for _ in 0..remaining {
                let pt: Vec<f64> = params.iter().map(|_| rng.gen::<f64>()).collect();
                evaluate(&pt);
            }
        }
        Method::Grid => {
            for pt in grid(&start_unit, remaining) {
                evaluate(&pt);
            }
        }
        Method::Cmaes => {
            let population =
                (4 + (3.0 * (params.len() as f64).ln()) as usize).clamp(2, remaining.max(2));
            let objective = |x: &DVector<f64>| -> f64 { -evaluate(x.as_slice()).objective };
            match CMAESOptions::new(start_unit.clone(), 0.2)
                .population_size(population)
                // Whole generations that fit in the budget.
                .max_generations((remaining / population).max(1))
                .seed(seed)
                .build(objective)
            {
                Ok(mut state) => {
                    // Individuals one after another: each one's episodes use every core,
                    // and a fixed order keeps the run reproducible.
                    let _ = state.run();
                }
                Err(e) => tracing::error!(error = ?e, "CMA-ES could not start"),
            }
        }
    }
    bar.finish();
    let best = best
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .unwrap_or(Trial {
            unit: start_unit,
            score: start,
        });
    TuneResult {
        method,
        law: apply(&cfg.control.law, &params, &best.unit),
        best,
        start,
        trials: bar.position() as usize,
    }
}

/// Points of a grid over the first k dimensions (3 levels each, 3^k within the budget);
/// the other dimensions stay at `start`.
pub fn grid(start: &[f64], budget: usize) -> Vec<Vec<f64>> {
    let levels = [0.1, 0.5, 0.9];
    let mut k = 0;
    while k < start.len() && 3usize.pow(k as u32 + 1) <= budget {
        k += 1;
    }
    let total = 3usize.pow(k as u32);
    (0..total)
        .map(|mut i| {
            let mut pt = start.to_vec();
            for slot in pt.iter_mut().take(k) {
                *slot = levels[i % 3];
                i /= 3;
            }
            pt
        })
        .collect()
}

/// The tuned gains as a config snippet that `convoy run` accepts unchanged.
pub fn snippet(law: &LawConfig, header: &str) -> String {
    let mut s = String::new();
    for line in header.lines() {
        s.push_str(&format!("# {line}\n"));
    }
    s.push_str(&format!("[control]\nlaw = \"{}\"\n\n", law.name()));
    match law {
        LawConfig::Seed(g) => {
            s.push_str("[control.seed]\n");
            for (k, v) in [
                ("k_p", g.k_p),
                ("k_i", g.k_i),
                ("k_d", g.k_d),
                ("growth", g.growth),
                ("mid", g.mid),
                ("coeff", g.coeff),
                ("v_max", g.v_max),
                ("wheel_radius", g.wheel_radius),
                ("axle_length", g.axle_length),
            ] {
                s.push_str(&format!("{k} = {v}\n"));
            }
        }
        LawConfig::Predictive(g) => {
            s.push_str("[control.predictive]\n");
            for (k, v) in [
                ("k_e", g.k_e),
                ("k_v", g.k_v),
                ("k_i", g.k_i),
                ("i_max", g.i_max),
                ("t_v", g.t_v),
                ("k_a", g.k_a),
                ("a_filter", g.a_filter),
                ("k_theta", g.k_theta),
                ("k_i_theta", g.k_i_theta),
                ("i_theta_max", g.i_theta_max),
                ("alpha", g.alpha),
                ("beta", g.beta),
                ("alpha_own", g.alpha_own),
                ("beta_own", g.beta_own),
                ("a_filter_head", g.a_filter_head),
                ("w_intent", g.w_intent),
                ("lookahead_s", g.lookahead_s),
                ("headway_s", g.headway_s),
                ("headway_v_ref", g.headway_v_ref),
                ("headway_max", g.headway_max),
                ("headway_min", g.headway_min),
                ("headway_min_head", g.headway_min_head),
                ("intent_cap", g.intent_cap),
                ("brake_max", g.brake_max),
                ("brake_margin", g.brake_margin),
            ] {
                s.push_str(&format!("{k} = {v}\n"));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same search seed gives the same result; another seed explores elsewhere.
    #[test]
    fn tuning_is_reproducible() {
        let mut cfg = crate::config::default_config();
        cfg.run.duration_s = Some(20.0);
        // A poor start, so that the search finds better points and a seed shows in them.
        cfg.control.law = LawConfig::Predictive(PredictiveGains {
            k_e: 0.05,
            k_theta: 0.2,
            k_a: 0.0,
            ..PredictiveGains::default()
        });
        let w = Workload {
            seeds: (1, 2),
            drives: vec![None],
            perturb: true,
        };
        for method in [Method::Random, Method::Cmaes] {
            let a = tune(&cfg, method, 8, 7, &w, false);
            let b = tune(&cfg, method, 8, 7, &w, false);
            assert_eq!(a.law, b.law, "{method:?}");
            assert_eq!(a.best.score, b.best.score);
            assert_eq!(a.trials, b.trials);
            assert!(
                a.trials > 1 && a.trials <= 8,
                "{method:?}: {} trials",
                a.trials
            );
            let c = tune(&cfg, method, 8, 8, &w, false);
            assert_ne!(
                a.best.unit, c.best.unit,
                "{method:?}: another seed, the same best point"
            );
        }
    }

    #[test]
    fn unit_round_trip_and_clamp() {
        let law = LawConfig::Predictive(PredictiveGains::default());
        let params = space(&law);
        let u = to_unit(&law, &params);
        assert_eq!(apply(&law, &params, &u), law);
        let LawConfig::Predictive(g) = apply(&law, &params, &vec![2.0; params.len()]) else {
            panic!("law changed kind");
        };
        assert_eq!(g.k_e, 2.0);
    }

    #[test]
    fn grid_fits_the_budget() {
        let g = grid(&[0.5; 12], 30);
        assert_eq!(g.len(), 27);
        assert!(g.iter().all(|p| p[3..].iter().all(|x| *x == 0.5)));
        assert_eq!(grid(&[0.5; 2], 1000).len(), 9);
    }

    #[test]
    fn snippet_is_a_config_run_accepts() {
        for law in [
            LawConfig::Seed(SeedGains::default()),
            LawConfig::Predictive(PredictiveGains::default()),
        ] {
            let text = snippet(&law, "tuned\nby a test");
            let cfg = crate::config::parse(&text, "snippet").unwrap();
            assert_eq!(cfg.control.law, law);
        }
    }
}
