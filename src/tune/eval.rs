//! Evaluation over many seeds: episodes on all cores, described per follower.
use serde::Serialize;

use super::episode::{run_episodes, EpisodeResult};
use crate::config::{Config, WorldSpread};
use crate::sim::leader::spread_drive;
use crate::stats::{cell, Describe};

/// Per follower, over all episodes.
#[derive(Debug, Clone, Serialize)]
pub struct FollowerSummary {
    pub rover: String,
    pub position: usize,
    /// Percentages of each episode.
    pub in_band_pct: Describe,
    pub too_far_pct: Describe,
    pub too_close_pct: Describe,
    pub min_distance: Describe,
    pub spacing_rms: Describe,
    /// Largest |distance - optimal| of each episode.
    pub max_spacing_error: Describe,
    /// Episodes with any tick too close.
    pub episodes_too_close: usize,
    /// 5th percentile of the in-band percentage.
    pub in_band_p5: f64,
    /// Contacts this follower was in, per episode.
    pub contacts: Describe,
    /// Episodes in which it touched another rover.
    pub episodes_with_contact: usize,
    /// The follower keeps a slot: its band shares and `spacing_rms` are of the slot error.
    pub slotted: bool,
    /// Root mean square of the slot error (distance from the slot), per episode; only for a
    /// follower in a slot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slot_error_rms: Option<Describe>,
    /// Share of each episode's ticks on which the safety filter changed the law's
    /// command, %.
    pub avoidance_pct: Describe,
}

/// Time-to-collision bins over every follower's ticks of every episode.
#[derive(Debug, Clone, Serialize)]
pub struct TtcShares {
    /// Share of ticks with a time to collision at most 0.5, 1.0 and 1.5 s, %.
    pub le_0_5_s_pct: f64,
    pub le_1_0_s_pct: f64,
    pub le_1_5_s_pct: f64,
    /// Share of ticks on which the safety filter changed the law's command, %.
    pub avoidance_pct: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub seeds: (u64, u64),
    pub episodes: usize,
    pub duration_s: f64,
    pub scenario: Option<String>,
    /// True when the world is not the calibrated one.
    pub perturbed: bool,
    /// The world's spreads and noise, when it is not the calibrated one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub world: Option<WorldSpread>,
    /// `--leader-spread`, when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub leader_spread: Option<f64>,
    pub followers: Vec<FollowerSummary>,
    /// Episodes in which any two rovers touched.
    pub episodes_with_contact: usize,
    /// Contacts between any two rovers, per episode.
    pub contacts_per_episode: Describe,
    /// Closest any two rovers of the convoy came (all pairs, true positions), per episode.
    pub min_pair_distance: Describe,
    /// Time in avoidance and time-to-collision bins, over all followers' ticks.
    pub safety: TtcShares,
}

/// Runs one episode per seed in `seeds` (inclusive) on all cores, in SIMD lanes where the
/// law allows, in the world `cfg` describes. A `leader_spread` above 0 draws each episode's
/// Leader drive within +-that fraction of `cfg`'s ([`spread_drive`], seeded by the episode).
pub fn evaluate(cfg: &Config, seeds: (u64, u64), leader_spread: f64) -> Vec<EpisodeResult> {
    let jobs: Vec<Config> = (seeds.0..=seeds.1)
        .map(|seed| {
            let mut c = cfg.clone();
            c.run.seed = seed;
            c.leader = spread_drive(&cfg.leader, leader_spread, seed);
            c
        })
        .collect();
    run_episodes(&jobs)
}

pub fn summarize(
    cfg: &Config,
    seeds: (u64, u64),
    results: &[EpisodeResult],
    leader_spread: f64,
) -> Evaluation {
    let world = cfg.simulator.world;
    let n = results.first().map_or(0, |r| r.followers.len());
    let followers = (0..n)
        .map(|i| {
            let col = |f: &dyn Fn(&super::FollowerResult) -> f64| -> Vec<f64> {
                results
                    .iter()
                    .filter_map(|r| r.followers.get(i))
                    .map(f)
                    .collect()
            };
            let in_band = col(&|f| 100.0 * f.in_band);
            let mut sorted = in_band.clone();
            sorted.sort_by(f64::total_cmp);
            let empty = Describe::EMPTY;
            let first = &results[0].followers[i];
            let spacing_rms = Describe::of(&col(&|f| f.spacing_rms)).unwrap_or(empty);
            FollowerSummary {
                slotted: first.slotted,
                slot_error_rms: first.slotted.then_some(spacing_rms),
                rover: first.rover.clone(),
                position: first.position,
                in_band_pct: Describe::of(&in_band).unwrap_or(empty),
                too_far_pct: Describe::of(&col(&|f| 100.0 * f.too_far)).unwrap_or(empty),
                too_close_pct: Describe::of(&col(&|f| 100.0 * f.too_close)).unwrap_or(empty),
                min_distance: Describe::of(&col(&|f| f.min_distance)).unwrap_or(empty),
                spacing_rms,
                max_spacing_error: Describe::of(&col(&|f| f.max_spacing_error)).unwrap_or(empty),
                episodes_too_close: results
                    .iter()
                    .filter(|r| r.followers.get(i).is_some_and(|f| f.too_close > 0.0))
                    .count(),
                in_band_p5: crate::stats::quantile(&sorted, 0.05),
                contacts: Describe::of(&col(&|f| f.contacts as f64)).unwrap_or(empty),
                episodes_with_contact: results
                    .iter()
                    .filter(|r| r.followers.get(i).is_some_and(|f| f.contacts > 0))
                    .count(),
                avoidance_pct: Describe::of(&col(&|f| {
                    100.0 * f.avoid_ticks as f64 / f.ticks.max(1) as f64
                }))
                .unwrap_or(empty),
            }
        })
        .collect();
    Evaluation {
        seeds,
        episodes: results.len(),
        duration_s: cfg.run.duration_s.unwrap_or(60.0),
        scenario: cfg.scenario.as_ref().map(|s| s.name.clone()),
        perturbed: !world.is_calibrated(),
        world: (!world.is_calibrated()).then_some(world),
        leader_spread: (leader_spread > 0.0).then_some(leader_spread),
        followers,
        episodes_with_contact: results.iter().filter(|r| r.contacts > 0).count(),
        contacts_per_episode: Describe::of(
            &results
                .iter()
                .map(|r| r.contacts as f64)
                .collect::<Vec<_>>(),
        )
        .unwrap_or(Describe::EMPTY),
        min_pair_distance: Describe::of(
            &results
                .iter()
                .map(|r| r.min_pair_distance)
                .collect::<Vec<_>>(),
        )
        .unwrap_or(Describe::EMPTY),
        safety: ttc_shares(results),
    }
}

fn ttc_shares(results: &[EpisodeResult]) -> TtcShares {
    let all = results.iter().flat_map(|r| &r.followers);
    let ticks = all.clone().map(|f| f.ticks).sum::<u64>().max(1) as f64;
    let pct = |g: &dyn Fn(&super::FollowerResult) -> u64| {
        100.0 * all.clone().map(g).sum::<u64>() as f64 / ticks
    };
    TtcShares {
        le_0_5_s_pct: pct(&|f| f.ttc_ticks[0]),
        le_1_0_s_pct: pct(&|f| f.ttc_ticks[1]),
        le_1_5_s_pct: pct(&|f| f.ttc_ticks[2]),
        avoidance_pct: pct(&|f| f.avoid_ticks),
    }
}

/// The table of the original report's Figures 3 and 4, per follower.
pub fn table(e: &Evaluation) -> String {
    let mut s = format!(
        "{} episodes of {} s, seeds {}..{}{}{}{}\n",
        e.episodes,
        e.duration_s,
        e.seeds.0,
        e.seeds.1,
        e.scenario
            .as_ref()
            .map(|n| format!(", scenario {n}"))
            .unwrap_or_default(),
        if e.perturbed {
            ", perturbed world (per-rover plants, sensor noise)"
        } else {
            ""
        },
        e.leader_spread
            .map(|f| format!(", Leader drive spread +-{:.0} %", 100.0 * f))
            .unwrap_or_default()
    );
    s.push_str(&format!(
        "{:<11} {:<12} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}\n",
        "follower", "", "count", "mean", "std", "min", "25%", "50%", "75%", "max"
    ));
    for f in &e.followers {
        for (i, (name, d)) in [
            ("in band %", &f.in_band_pct),
            ("too far %", &f.too_far_pct),
            ("too close %", &f.too_close_pct),
            ("min dist", &f.min_distance),
            (
                if f.slotted {
                    "slot err rms"
                } else {
                    "spacing rms"
                },
                &f.spacing_rms,
            ),
            ("max |error|", &f.max_spacing_error),
            ("contacts", &f.contacts),
            ("in avoid %", &f.avoidance_pct),
        ]
        .into_iter()
        .enumerate()
        {
            s.push_str(&format!(
                "{:<11} {:<12} {:>6} {:>7.2} {} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}\n",
                if i == 0 { f.rover.as_str() } else { "" },
                name,
                d.count,
                d.mean,
                cell(d.std, 7, 2),
                d.min,
                d.p25,
                d.p50,
                d.p75,
                d.max
            ));
        }
        s.push_str(&format!(
            "{:<11} in band 5th percentile {:.2} %, episodes ever too close: {}, with a contact: {}\n",
            "", f.in_band_p5, f.episodes_too_close, f.episodes_with_contact
        ));
    }
    s.push_str(&format!(
        "contacts between rovers: {} of {} episodes had one; {:.2} per episode (max {})\n",
        e.episodes_with_contact,
        e.episodes,
        e.contacts_per_episode.mean,
        e.contacts_per_episode.max
    ));
    let p = &e.min_pair_distance;
    s.push_str(&format!(
        "closest two rovers (any pair): {:.2} at worst, per episode mean {:.2}, 25% {:.2}, 50% {:.2}\n",
        p.min, p.mean, p.p25, p.p50
    ));
    let t = &e.safety;
    s.push_str(&format!(
        "safety filter: in avoidance {:.3} % of ticks; time to collision <= 0.5 s {:.3} %, <= 1.0 s {:.3} %, <= 1.5 s {:.3} %\n",
        t.avoidance_pct, t.le_0_5_s_pct, t.le_1_0_s_pct, t.le_1_5_s_pct
    ));
    s
}
