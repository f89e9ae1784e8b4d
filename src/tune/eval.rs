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
    /// In a world with rocks or intruders: in band over the ticks the filter left the
    /// law's command alone (`avoid` none), % of each episode's such ticks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub in_band_outside_avoidance_pct: Option<Describe>,
    /// In a world with rocks or intruders: rocks met (edge within 5 units) per episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rocks_met: Option<Describe>,
}

/// The figures of issue 13's obstacle-field targets, over every follower's ticks of every
/// episode (only for a world with rocks or intruders).
#[derive(Debug, Clone, Serialize)]
pub struct SceneFigures {
    /// In band over all followers' ticks, %.
    pub in_band_pct: f64,
    /// In band over all followers' ticks on which the filter left the law alone, %.
    pub in_band_outside_avoidance_pct: f64,
    /// Of the followers, the lowest in band outside avoidance (pooled over episodes), %.
    pub worst_follower_in_band_outside_avoidance_pct: f64,
    /// Fewest rocks met by any rover of the convoy (the Leader included) in any episode.
    pub rocks_met_min: usize,
    /// Episodes in which some rover of the convoy met fewer than 3 rocks.
    pub episodes_a_rover_met_under_3: usize,
    /// Rocks the Leader met, per episode.
    pub leader_rocks_met: Describe,
    /// Episodes with a contact between a rover and a rock, and such contacts in all.
    pub episodes_with_rock_contact: usize,
    pub rock_contacts: u64,
    /// Seeds of the episodes with any contact (rover-rover or rover-rock), the first 20.
    pub seeds_with_contact: Vec<u64>,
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
    /// The obstacle field's figures, in a world with rocks or intruders.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scene: Option<SceneFigures>,
}

/// The config's world has rocks (written or drawn) or intruders.
fn has_scene(cfg: &Config) -> bool {
    let s = &cfg.scene;
    !s.obstacles.is_empty() || s.field.is_some() || !s.intruders.is_empty()
}

/// In band over the ticks outside avoidance; `None` without such ticks.
fn calm_in_band(f: &super::FollowerResult) -> Option<f64> {
    let calm = f.ticks.saturating_sub(f.avoid_ticks);
    let in_band = (f.in_band * f.ticks as f64).round() - f.avoid_in_band_ticks as f64;
    (calm > 0).then(|| 100.0 * in_band / calm as f64)
}

fn scene_figures(results: &[EpisodeResult]) -> SceneFigures {
    let all = || results.iter().flat_map(|r| &r.followers);
    let ticks: u64 = all().map(|f| f.ticks).sum();
    let in_band: f64 = all().map(|f| (f.in_band * f.ticks as f64).round()).sum();
    let calm = |fs: &mut dyn Iterator<Item = &super::FollowerResult>| {
        let (mut n, mut good) = (0u64, 0.0);
        for f in fs {
            n += f.ticks.saturating_sub(f.avoid_ticks);
            good += (f.in_band * f.ticks as f64).round() - f.avoid_in_band_ticks as f64;
        }
        100.0 * good / n.max(1) as f64
    };
    let n = results.first().map_or(0, |r| r.followers.len());
    let worst = (0..n)
        .map(|i| calm(&mut results.iter().filter_map(|r| r.followers.get(i))))
        .fold(f64::INFINITY, f64::min);
    let least_met = |r: &EpisodeResult| {
        r.followers
            .iter()
            .map(|f| f.rocks_met)
            .fold(r.leader_rocks_met, usize::min)
    };
    SceneFigures {
        in_band_pct: 100.0 * in_band / ticks.max(1) as f64,
        in_band_outside_avoidance_pct: calm(&mut all()),
        worst_follower_in_band_outside_avoidance_pct: if n == 0 { 0.0 } else { worst },
        rocks_met_min: results.iter().map(least_met).min().unwrap_or(0),
        episodes_a_rover_met_under_3: results.iter().filter(|r| least_met(r) < 3).count(),
        leader_rocks_met: Describe::of(
            &results
                .iter()
                .map(|r| r.leader_rocks_met as f64)
                .collect::<Vec<_>>(),
        )
        .unwrap_or(Describe::EMPTY),
        episodes_with_rock_contact: results.iter().filter(|r| r.rock_contacts > 0).count(),
        rock_contacts: results.iter().map(|r| r.rock_contacts).sum(),
        seeds_with_contact: results
            .iter()
            .filter(|r| r.contacts > 0 || r.rock_contacts > 0)
            .map(|r| r.seed)
            .take(20)
            .collect(),
    }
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
    let scene = has_scene(cfg);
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
                in_band_outside_avoidance_pct: scene.then(|| {
                    let calm: Vec<f64> = results
                        .iter()
                        .filter_map(|r| r.followers.get(i))
                        .filter_map(calm_in_band)
                        .collect();
                    Describe::of(&calm).unwrap_or(empty)
                }),
                rocks_met: scene
                    .then(|| Describe::of(&col(&|f| f.rocks_met as f64)).unwrap_or(empty)),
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
        scene: scene.then(|| scene_figures(results)),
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
    if let Some(sc) = &e.scene {
        s.push_str(&format!(
            "obstacle field: in band {:.2} % of all followers' ticks, {:.2} % outside avoidance (worst follower {:.2} %); rocks met at least {} (episodes with a rover under 3: {}); rock contacts {} in {} episodes; seeds with a contact: {:?}\n",
            sc.in_band_pct,
            sc.in_band_outside_avoidance_pct,
            sc.worst_follower_in_band_outside_avoidance_pct,
            sc.rocks_met_min,
            sc.episodes_a_rover_met_under_3,
            sc.rock_contacts,
            sc.episodes_with_rock_contact,
            sc.seeds_with_contact
        ));
    }
    s
}
