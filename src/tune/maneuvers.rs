//! In-process join/leave episodes (`convoy eval --join-leave`): a convoy with standby
//! rovers, a join at the back, a join behind the first follower and a leave of a middle
//! rover at set times, through the same `Lineup` and Supervisor maneuvers as `convoy serve`,
//! on the same World; the figures the issue asks of join and leave.
use std::sync::Arc;

use rayon::prelude::*;
use serde::Serialize;

use crate::band::BandState;
use crate::board::Board;
use crate::clock::{Clock, StepClock};
use crate::config::{Config, RoverId};
use crate::sim::{World, PHYSICS_STEP_S};
use crate::stats::Describe;
use crate::supervisor::lineup::Lineup;
use crate::supervisor::maneuver::{Mode, Orders};
use crate::supervisor::{LeaderObserver, Supervisor};

/// When the scripted join at the back comes, simulated s.
pub const JOIN_BACK_S: f64 = 3.0;
/// When the join behind the first follower comes.
pub const JOIN_AFTER_S: f64 = 6.0;
/// When the middle rover (the one that made room) leaves.
pub const LEAVE_S: f64 = 110.0;
/// Length of an episode.
pub const DURATION_S: f64 = 150.0;

/// One step of the script.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Step {
    Join {
        rover: String,
        after: Option<String>,
    },
    Leave {
        rover: String,
    },
}

/// A re-link: `rover` followed someone else from `at_s`, and was in band with `leader`
/// again after `in_band_after_s` (None: never in the episode).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Relink {
    pub rover: String,
    pub leader: String,
    pub at_s: f64,
    pub in_band_after_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JoinLeaveResult {
    pub seed: u64,
    /// Refused steps of the script, with the message.
    pub refused: Vec<String>,
    /// Ticks any driven follower was too close to its leader (its leader of that tick).
    pub too_close_ticks: u64,
    /// Contacts between any two rovers.
    pub contacts: u64,
    /// Every re-link of the episode (joiners included: a joiner re-links from nobody).
    pub relinks: Vec<Relink>,
    /// Joiners that reached normal following, and leavers that stopped.
    pub joined: usize,
    pub left: usize,
    /// The leaver's closest distance (true positions, every physics step) to any other
    /// rover from the leave until its STOP, and the rover it was, units.
    pub leaver_closest: Option<(f64, String)>,
    /// The same from its STOP to the end of the episode (the chain passing it, stopped).
    pub leaver_closest_stopped: Option<(f64, String)>,
    /// The leaver's closest distance to the leader it followed, from the leave until its
    /// STOP (the band's relation: it must stay outside `too_close` of it), units.
    pub leaver_to_old_leader: Option<f64>,
    /// The rover behind the leaver: s from the leave to in band with its new leader (None:
    /// no leave, or never in band).
    pub leave_relink_in_band_s: Option<f64>,
}

/// Keeps the smaller of `at` and (`d`, `to`).
fn closer(at: &mut Option<(f64, String)>, d: f64, to: &str) {
    if at.as_ref().is_none_or(|(m, _)| d < *m) {
        *at = Some((d, to.to_string()));
    }
}

/// The script for `cfg`: its first standby rover joins at the back, its second behind the
/// Leader's first follower, and then the rover that made room for it leaves.
pub fn script(cfg: &Config) -> Result<Vec<(f64, Step)>, String> {
    let standby: Vec<&str> = cfg.topology.standby().map(|r| r.name.as_str()).collect();
    let [back, after, ..] = standby[..] else {
        return Err(format!(
            "the join/leave script needs two standby rovers (`[[rover]] standby = true`); this config has {}",
            standby.len()
        ));
    };
    let first = cfg
        .topology
        .children(RoverId::LEADER)
        .find(|r| !r.standby)
        .ok_or("the convoy has no follower of the Leader")?;
    let making_room = cfg
        .topology
        .children(first.id)
        .find(|r| !r.standby)
        .ok_or_else(|| format!("{:?} has no follower to make room", first.name))?;
    Ok(vec![
        (
            JOIN_BACK_S,
            Step::Join {
                rover: back.into(),
                after: None,
            },
        ),
        (
            JOIN_AFTER_S,
            Step::Join {
                rover: after.into(),
                after: Some(first.name.clone()),
            },
        ),
        (
            LEAVE_S,
            Step::Leave {
                rover: making_room.name.clone(),
            },
        ),
    ])
}

/// Runs one join/leave episode of `DURATION_S` with `script`.
pub fn run_join_leave(cfg: &Config, script: &[(f64, Step)]) -> JoinLeaveResult {
    let n = cfg.topology.rovers.len();
    let (board, writers) = Board::new(n);
    let mut writers = writers.into_iter();
    let Some(leader_writer) = writers.next() else {
        unreachable!("a validated topology has a Leader");
    };
    let mut observer = LeaderObserver::new(cfg, leader_writer);
    let rocks = crate::supervisor::known_obstacles(cfg);
    let orders: Vec<Arc<Orders>> = (0..n).map(|_| Arc::default()).collect();
    // Index i - 1 is rover i; a standby rover's Supervisor exists from the start but is
    // neither fed nor heard until it joins, as the service builds one at the join.
    let mut sups: Vec<Supervisor> = writers
        .enumerate()
        .map(|(i, w)| {
            let mut s = Supervisor::new(cfg, RoverId(i + 1), w, None);
            s.set_obstacles(rocks.clone());
            if !cfg.topology.rovers[i + 1].standby {
                s.attach_orders(Arc::clone(&orders[i + 1]));
            }
            s
        })
        .collect();
    let mut driven: Vec<bool> = cfg.topology.rovers.iter().map(|r| !r.standby).collect();
    let mut lineup = Lineup::new(&cfg.topology);
    let mut world = World::new(cfg);
    world.start_leader();
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    let mut result = JoinLeaveResult {
        seed: cfg.run.seed,
        refused: Vec::new(),
        too_close_ticks: 0,
        contacts: 0,
        relinks: Vec::new(),
        joined: 0,
        left: 0,
        leaver_closest: None,
        leaver_closest_stopped: None,
        leaver_to_old_leader: None,
        leave_relink_in_band_s: None,
    };
    // The leaver, whether it has stopped, and the rover behind it with when it re-linked.
    let mut leaver: Option<(RoverId, bool)> = None;
    let mut old_leader: Option<RoverId> = None;
    let mut behind_leaver: Option<(RoverId, f64)> = None;
    let mut leaders: Vec<Option<RoverId>> = cfg.topology.rovers.iter().map(|r| r.follows).collect();
    // The open re-link of each rover: index into `result.relinks`.
    let mut open: Vec<Option<usize>> = vec![None; n];
    let mut next_step = 0;
    loop {
        let t = world.time_s();
        if t >= DURATION_S - 1e-9 {
            break;
        }
        while let Some((_, step)) = script.get(next_step).filter(|(at, _)| *at <= t + 1e-9) {
            next_step += 1;
            let busy = |r: RoverId| orders[r.0].busy();
            let outcome = match step {
                Step::Join { rover, after } => {
                    lineup.plan_join(rover, after.as_deref(), busy).map(|plan| {
                        lineup.join(plan, &cfg.band, &mut sups[plan.rover.0 - 1], &orders);
                        driven[plan.rover.0] = true;
                    })
                }
                Step::Leave { rover } => lineup.plan_leave(rover, busy).map(|plan| {
                    lineup.leave(plan, &orders);
                    leaver = Some((plan.rover, false));
                    old_leader = Some(plan.leader);
                    behind_leaver = plan.behind.map(|b| (b, t));
                }),
            };
            if let Err(e) = outcome {
                result.refused.push(e.to_string());
            }
        }
        let now = StepClock { sim_s: t }.now();
        let (x, z) = world.gps(RoverId::LEADER);
        observer.feed(x, z, now);
        for (i, sup) in sups.iter_mut().enumerate() {
            let id = RoverId(i + 1);
            if driven[id.0] {
                let (x, z) = world.gps(id);
                sup.feed(x, z, world.compass(id), now);
            }
        }
        for (i, sup) in sups.iter_mut().enumerate() {
            let id = RoverId(i + 1);
            if !driven[id.0] {
                continue;
            }
            sup.take_orders();
            if leaders[id.0] != Some(sup.leader()) {
                leaders[id.0] = Some(sup.leader());
                result.relinks.push(Relink {
                    rover: sup.name().to_string(),
                    leader: sup.leader_name().to_string(),
                    at_s: t,
                    in_band_after_s: None,
                });
                open[id.0] = Some(result.relinks.len() - 1);
            }
            let d = sup.decide(board.read(sup.leader()), now);
            let state = d.tick.map(|b| b.state);
            if state == Some(BandState::TooClose) {
                result.too_close_ticks += 1;
            }
            if state == Some(BandState::InBand) {
                if let (Some((b, at)), Some((l, _))) = (behind_leaver, leaver) {
                    if b == id && sup.leader() != l && result.leave_relink_in_band_s.is_none() {
                        result.leave_relink_in_band_s = Some(t - at);
                    }
                }
                if let Some(k) = open[id.0].take() {
                    let r = &mut result.relinks[k];
                    r.in_band_after_s = Some(t - r.at_s);
                }
            }
            match d.command.brake {
                Some(x) => world.brake(id, f64::from(x)),
                None => world.set_power(id, f64::from(d.command.left), f64::from(d.command.right)),
            }
            if sup.left() {
                // Its last command was STOP; nobody drives it from now on.
                driven[id.0] = false;
                result.left += 1;
                if let Some((l, stopped)) = leaver.as_mut() {
                    *stopped |= *l == id;
                }
            }
        }
        for _ in 0..steps {
            world.step(PHYSICS_STEP_S);
            if let Some((l, stopped)) = leaver {
                let me = world.state(l);
                for k in (0..n).map(RoverId).filter(|&k| k != l) {
                    let o = world.state(k);
                    let d = (o.x - me.x).hypot(o.z - me.z);
                    let at = if stopped {
                        &mut result.leaver_closest_stopped
                    } else {
                        &mut result.leaver_closest
                    };
                    closer(at, d, world.name(k));
                    if !stopped && Some(k) == old_leader {
                        let m = result.leaver_to_old_leader.get_or_insert(d);
                        *m = m.min(d);
                    }
                }
            }
        }
    }
    result.joined = script
        .iter()
        .filter_map(|(_, s)| match s {
            Step::Join { rover, .. } => cfg.topology.by_name(rover),
            Step::Leave { .. } => None,
        })
        .filter(|r| driven[r.id.0] && sups[r.id.0 - 1].mode() == Mode::Follow)
        .count();
    result.contacts = world.total_contacts(0);
    result
}

/// One episode per seed (inclusive), on all cores.
pub fn evaluate(cfg: &Config, seeds: (u64, u64), script: &[(f64, Step)]) -> Vec<JoinLeaveResult> {
    (seeds.0..=seeds.1)
        .into_par_iter()
        .map(|seed| {
            let mut c = cfg.clone();
            c.run.seed = seed;
            run_join_leave(&c, script)
        })
        .collect()
}

/// Over all episodes, against the targets.
#[derive(Debug, Clone, Serialize)]
pub struct JoinLeaveSummary {
    pub seeds: (u64, u64),
    pub episodes: usize,
    pub perturbed: bool,
    pub script: Vec<(f64, Step)>,
    pub episodes_refused: usize,
    pub episodes_too_close: usize,
    pub too_close_ticks: u64,
    pub episodes_with_contact: usize,
    pub contacts: u64,
    /// Re-links of rovers already in the convoy (the one that made room, the one behind
    /// the leaver), s from the re-link to in band with the new leader.
    pub relink_in_band_s: Describe,
    /// Such re-links not in band within 20 s (or never).
    pub relinks_over_20_s: usize,
    /// Joiners from the re-link (the join) to in band.
    pub join_in_band_s: Describe,
    pub episodes_all_joined: usize,
    pub episodes_leaver_stopped: usize,
    /// The leaver's closest distance to any rover while it pulls out, over the episodes,
    /// and the episodes where that was under the band's `too_close`.
    pub leaver_closest: Describe,
    pub episodes_leaver_too_close: usize,
    /// The leaver's closest to the leader it followed while it pulls out, and the episodes
    /// where that was under `too_close`.
    pub leaver_to_old_leader: Describe,
    pub episodes_leaver_too_close_to_old_leader: usize,
    /// The same once it has stopped (the chain passes it).
    pub leaver_closest_stopped: Describe,
    /// The rover behind the leaver, s from the leave to in band (never: infinite, left out
    /// of the figures but counted in `leave_relinks_over_20_s`).
    pub leave_relink_in_band_s: Describe,
    pub leave_relinks_over_20_s: usize,
    pub results: Vec<JoinLeaveResult>,
}

/// The deadline the issue sets for a re-linked follower to be in band again, s.
pub const RELINK_IN_BAND_S: f64 = 20.0;

pub fn summarize(
    cfg: &Config,
    seeds: (u64, u64),
    script: &[(f64, Step)],
    results: Vec<JoinLeaveResult>,
) -> JoinLeaveSummary {
    let joiners: Vec<&str> = script
        .iter()
        .filter_map(|(_, s)| match s {
            Step::Join { rover, .. } => Some(rover.as_str()),
            Step::Leave { .. } => None,
        })
        .collect();
    let (joins, relinks): (Vec<&Relink>, Vec<&Relink>) = results
        .iter()
        .flat_map(|r| &r.relinks)
        .partition(|r| joiners.contains(&r.rover.as_str()));
    let times = |rs: &[&Relink]| -> Describe {
        let v: Vec<f64> = rs
            .iter()
            .map(|r| r.in_band_after_s.unwrap_or(f64::INFINITY))
            .collect();
        Describe::of(&v).unwrap_or(Describe::EMPTY)
    };
    let of = |v: Vec<f64>| Describe::of(&v).unwrap_or(Describe::EMPTY);
    JoinLeaveSummary {
        seeds,
        episodes: results.len(),
        perturbed: !cfg.simulator.world.is_calibrated(),
        script: script.to_vec(),
        episodes_refused: results.iter().filter(|r| !r.refused.is_empty()).count(),
        episodes_too_close: results.iter().filter(|r| r.too_close_ticks > 0).count(),
        too_close_ticks: results.iter().map(|r| r.too_close_ticks).sum(),
        episodes_with_contact: results.iter().filter(|r| r.contacts > 0).count(),
        contacts: results.iter().map(|r| r.contacts).sum(),
        relink_in_band_s: times(&relinks),
        relinks_over_20_s: relinks
            .iter()
            .filter(|r| r.in_band_after_s.is_none_or(|s| s > RELINK_IN_BAND_S))
            .count(),
        join_in_band_s: times(&joins),
        episodes_all_joined: results.iter().filter(|r| r.joined == joiners.len()).count(),
        episodes_leaver_stopped: results.iter().filter(|r| r.left >= 1).count(),
        leaver_closest: of(results
            .iter()
            .filter_map(|r| r.leaver_closest.as_ref().map(|c| c.0))
            .collect()),
        episodes_leaver_too_close: results
            .iter()
            .filter(|r| {
                r.leaver_closest
                    .as_ref()
                    .is_some_and(|c| c.0 < cfg.band.too_close)
            })
            .count(),
        leaver_to_old_leader: of(results
            .iter()
            .filter_map(|r| r.leaver_to_old_leader)
            .collect()),
        episodes_leaver_too_close_to_old_leader: results
            .iter()
            .filter(|r| {
                r.leaver_to_old_leader
                    .is_some_and(|d| d < cfg.band.too_close)
            })
            .count(),
        leaver_closest_stopped: of(results
            .iter()
            .filter_map(|r| r.leaver_closest_stopped.as_ref().map(|c| c.0))
            .collect()),
        leave_relink_in_band_s: of(results
            .iter()
            .filter_map(|r| r.leave_relink_in_band_s)
            .collect()),
        leave_relinks_over_20_s: results
            .iter()
            .filter(|r| r.leaver_closest.is_some())
            .filter(|r| {
                r.leave_relink_in_band_s
                    .is_none_or(|s| s > RELINK_IN_BAND_S)
            })
            .count(),
        results,
    }
}

/// The table `convoy eval --join-leave` prints.
pub fn table(s: &JoinLeaveSummary) -> String {
    let d = |x: &Describe| format!("{:.1}/{:.1}/{:.1}", x.p50, x.p75, x.max);
    let mut out = format!(
        "{} episodes (seeds {}..{}), {} world\n",
        s.episodes,
        s.seeds.0,
        s.seeds.1,
        if s.perturbed {
            "perturbed"
        } else {
            "calibrated"
        }
    );
    for (t, step) in &s.script {
        out += &format!("  at {t:>5.1} s: {step:?}\n");
    }
    out += &format!(
        "episodes with a refusal {}, too close {} ({} ticks), with a contact {} ({} contacts)\n",
        s.episodes_refused,
        s.episodes_too_close,
        s.too_close_ticks,
        s.episodes_with_contact,
        s.contacts
    );
    out += &format!(
        "re-linked follower in band after (s, p50/p75/max): {}; over {RELINK_IN_BAND_S} s: {}\n",
        d(&s.relink_in_band_s),
        s.relinks_over_20_s
    );
    out += &format!(
        "joiner in band after (s, p50/p75/max): {}; every joiner following: {}/{}; leaver stopped: {}/{}\n",
        d(&s.join_in_band_s),
        s.episodes_all_joined,
        s.episodes,
        s.episodes_leaver_stopped,
        s.episodes
    );
    let m = |x: &Describe| format!("{:.1}/{:.1}/{:.1}", x.min, x.p25, x.p50);
    out += &format!(
        "leaver's closest to any rover (units, min/p25/p50): pulling out {}, under too_close in {} episodes; stopped {}\n",
        m(&s.leaver_closest),
        s.episodes_leaver_too_close,
        m(&s.leaver_closest_stopped)
    );
    out += &format!(
        "leaver's closest to the leader it followed (units, min/p25/p50): {}, under too_close in {} episodes\n",
        m(&s.leaver_to_old_leader),
        s.episodes_leaver_too_close_to_old_leader
    );
    out += &format!(
        "the rover behind the leaver in band after (s, p50/p75/max): {}; over {RELINK_IN_BAND_S} s: {}\n",
        d(&s.leave_relink_in_band_s),
        s.leave_relinks_over_20_s
    );
    out
}
