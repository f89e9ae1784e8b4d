//! In-process episodes: the daemon's Supervisors and the simulator's World, stepped in one
//! thread with no sockets and no clocks, in exactly the order of a lockstep run.
use rayon::prelude::*;

use crate::band::{BandState, Score, Tally};
use crate::board::Board;
use crate::clock::{Clock, StepClock};
use crate::config::{Config, LeaderConfig, RoverId};
use crate::control::LawConfig;
use crate::control::{Command, Observation, Powers, PredictiveLaw, Seen, NO_BRAKE};
use crate::motion::MotionEstimate;
use crate::real::Real;
use crate::safety::{Body, Filter};
use crate::sim::contact::Footprint;
use crate::sim::{scene, World, PHYSICS_STEP_S};
use crate::supervisor::{LeaderObserver, Supervisor, TTC_BINS_S};

/// One follower's figures over an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct FollowerResult {
    pub rover: String,
    /// Depth in the convoy: 1 for the Leader's followers.
    pub position: usize,
    pub in_band: f64,
    pub too_far: f64,
    pub too_close: f64,
    pub min_distance: f64,
    /// Root mean square of (distance - optimal).
    pub spacing_rms: f64,
    /// Largest |distance - optimal| of the episode.
    pub max_spacing_error: f64,
    pub ticks: u64,
    /// Contacts this follower was in (with any rover or rock).
    pub contacts: u64,
    /// The follower has a slot: `spacing_rms`, `max_spacing_error` and the band shares are
    /// of the slot error, `min_distance` of the distance to its leader.
    pub slotted: bool,
    /// Of those, the ones with rocks.
    pub rock_contacts: u64,
    /// Rocks whose edge the follower came within 5 units of (`sim::scene::MET_WITHIN`).
    pub rocks_met: usize,
    /// Ticks on which the safety filter changed the law's command.
    pub avoid_ticks: u64,
    /// Of those, the ticks in band.
    pub avoid_in_band_ticks: u64,
    /// Ticks with a time to collision within each of [`TTC_BINS_S`].
    pub ttc_ticks: [u64; 3],
}

#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    pub followers: Vec<FollowerResult>,
    /// Contacts between any two rovers (a follower's contact with another follower counts
    /// once here and once for each of them).
    pub contacts: u64,
    /// Closest any two rovers came (GPS points, true positions, every physics step), over
    /// all pairs, not only each follower and its leader.
    pub min_pair_distance: f64,
    /// Contacts between a rover (the Leader, a follower or an intruder) and a rock.
    pub rock_contacts: u64,
    /// Rocks the Leader came within 5 units of, and its contacts with rocks.
    pub leader_rocks_met: usize,
    pub leader_rock_contacts: u64,
}

/// Squared distance between the closest two rovers of `world` now, on lanes.
fn closest_pair_sq<R: Real>(world: &World<R>) -> R {
    let mut min = R::splat(f64::INFINITY);
    for j in 1..world.len() {
        let b = world.state(RoverId(j));
        for i in 0..j {
            let a = world.state(RoverId(i));
            let (dx, dz) = (a.x - b.x, a.z - b.z);
            min = min.min(dx * dx + dz * dz);
        }
    }
    min
}

/// Runs one episode of `cfg.run.duration_s` (60 s if the config runs until a signal), in
/// the world its `[simulator]` keys describe (plants and sensor noise included).
pub fn run_episode(cfg: &Config) -> EpisodeResult {
    let duration = cfg.run.duration_s.unwrap_or(60.0);
    let n = cfg.topology.rovers.len();
    let (board, writers) = Board::new(n);
    let mut writers = writers.into_iter();
    let Some(leader_writer) = writers.next() else {
        unreachable!("a validated topology has a Leader");
    };
    let mut observer = LeaderObserver::new(cfg, leader_writer);
    let mut sups: Vec<(RoverId, RoverId, Supervisor)> = cfg
        .topology
        .followers()
        .zip(writers)
        .map(|(spec, w)| {
            (
                spec.id,
                spec.follows.unwrap_or(RoverId::LEADER),
                Supervisor::new(cfg, spec.id, w, None),
            )
        })
        .collect();
    let mut world = World::new(cfg);
    world.start_leader();
    // The filters know every rock of the world, and see its intruders as an observer
    // would: their GPS fixes, heading and speed worked out from their motion.
    let rocks = crate::supervisor::known_obstacles(cfg);
    for (_, _, sup) in sups.iter_mut() {
        sup.set_obstacles(rocks.clone());
    }
    let mut intruders: Vec<(RoverId, f64, MotionEstimate<f64>)> = scene::intruders(cfg)
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            let id = RoverId(world.convoy_len() + i);
            (id, spec.heading_deg, MotionEstimate::default())
        })
        .collect();
    let mut intruder_bodies = Vec::with_capacity(intruders.len());
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    let mut closest_sq = closest_pair_sq(&world);
    loop {
        let t = world.time_s();
        if t >= duration - 1e-9 {
            break;
        }
        let now = StepClock { sim_s: t }.now();
        let (x, z) = world.gps(RoverId::LEADER);
        observer.feed(x, z, now);
        intruder_bodies.clear();
        for (id, start_deg, motion) in intruders.iter_mut() {
            let (x, z) = world.gps(*id);
            motion.update(x, z, t);
            intruder_bodies.push(Body {
                x,
                z,
                heading_deg: motion.heading_deg().unwrap_or(*start_deg),
                speed: motion.speed,
            });
        }
        for (id, _, sup) in sups.iter_mut() {
            let (x, z) = world.gps(*id);
            sup.feed(x, z, world.compass(*id), now);
            // As a lockstep run's Supervisor reads it in its sample phase: the same
            // World, the same step, so the same ranges and noise.
            if cfg.safety.scan {
                sup.set_scan(world.scan(*id, 0));
            }
            if !intruder_bodies.is_empty() {
                sup.set_extra_bodies(&intruder_bodies);
            }
        }
        for (id, leader, sup) in sups.iter_mut() {
            let d = sup.decide(board.read(*leader), now);
            match d.command.brake {
                Some(x) => world.brake(*id, f64::from(x)),
                None => world.set_power(*id, f64::from(d.command.left), f64::from(d.command.right)),
            }
        }
        for _ in 0..steps {
            world.step(PHYSICS_STEP_S);
            closest_sq = closest_sq.min(closest_pair_sq(&world));
        }
    }
    EpisodeResult {
        seed: cfg.run.seed,
        followers: sups
            .iter()
            .map(|(id, _, sup)| {
                let f = sup.figures();
                let contacts = world.contacts(*id, 0);
                FollowerResult {
                    avoid_ticks: f.avoid_ticks,
                    avoid_in_band_ticks: f.avoid_in_band_ticks,
                    ttc_ticks: f.ttc_ticks,
                    rock_contacts: world.rock_contacts(*id, 0),
                    rocks_met: world.rocks_met(*id, 0),
                    ..result_of(
                        cfg,
                        *id,
                        &f.tally,
                        f.min_distance,
                        f.spacing_rms,
                        f.max_spacing_error,
                        contacts,
                    )
                }
            })
            .collect(),
        contacts: world.total_contacts(0),
        min_pair_distance: closest_sq.sqrt(),
        rock_contacts: world.total_rock_contacts(0),
        leader_rocks_met: world.rocks_met(RoverId::LEADER, 0),
        leader_rock_contacts: world.rock_contacts(RoverId::LEADER, 0),
    }
}

/// One follower's result from its tally and figures, alike for an episode alone and one
/// in lanes.
fn result_of(
    cfg: &Config,
    id: RoverId,
    tally: &Tally,
    min_distance: f64,
    spacing_rms: f64,
    max_spacing_error: f64,
    contacts: u64,
) -> FollowerResult {
    let total = tally.ticks().max(1) as f64;
    FollowerResult {
        rover: cfg.topology.get(id).name.clone(),
        position: cfg.topology.depth(id),
        in_band: tally.in_band as f64 / total,
        too_far: tally.too_far as f64 / total,
        too_close: tally.too_close as f64 / total,
        min_distance,
        spacing_rms,
        max_spacing_error,
        ticks: tally.ticks(),
        contacts,
        slotted: cfg.topology.get(id).slot.is_some(),
        rock_contacts: 0,
        rocks_met: 0,
        avoid_ticks: 0,
        avoid_in_band_ticks: 0,
        ttc_ticks: [0; 3],
    }
}

/// Episodes of one config stepped side by side, one per SIMD lane.
pub const LANES: usize = <BatchLanes as Real>::LANES;

/// The lanes a batch runs on.
pub type BatchLanes = crate::real::Wide<4>;

/// Runs `jobs` on all cores, [`LANES`] at a time where they can share lanes; the results
/// come in the jobs' order. An episode's result does not depend on the others it ran with.
pub fn run_episodes(jobs: &[Config]) -> Vec<EpisodeResult> {
    jobs.par_chunks(LANES).flat_map_iter(run_batch).collect()
}

/// Runs up to [`LANES`] episodes: side by side when [`lanes_can_share`] says so (seed and
/// Leader drive apart), one by one otherwise. Each result is the one [`run_episode`] gives for
/// the same job (tests/episode_lanes.rs).
pub fn run_batch(jobs: &[Config]) -> Vec<EpisodeResult> {
    if jobs.len() > 1 && jobs.len() <= LANES && lanes_can_share(jobs) {
        run_lanes(jobs)
    } else {
        jobs.iter().map(run_episode).collect()
    }
}

/// True when the jobs differ only in their seeds (so in their plants and noise, which the
/// seed draws) and their Leader's drive (`eval --leader-spread`) but not its GPS rate, and
/// run a law that is written over lanes, in an empty world (a scene of rocks, terrain and
/// intruders is stepped lane by lane in scalar code, so it gains nothing from lanes), with no
/// follower in a slot (the path history a slot is measured on is written for one episode),
/// and no follower that scans (`[safety] scan`: its Supervisor keeps what the scan saw).
pub fn lanes_can_share(jobs: &[Config]) -> bool {
    let first = &jobs[0];
    if !matches!(first.control.law, LawConfig::Predictive(_)) || !first.scene.is_empty() {
        return false;
    }
    if first.safety.scan {
        return false;
    }
    if first.topology.rovers.iter().any(|r| r.slot.is_some()) {
        return false;
    }
    let mut base = first.clone();
    jobs.iter().all(|c| {
        base.run.seed = c.run.seed;
        base.leader = LeaderConfig {
            gps_hz: first.leader.gps_hz,
            ..c.leader.clone()
        };
        *c == base
    })
}

/// A follower's state in a batch: the pure parts of its Supervisor, on lanes.
struct LaneFollower {
    id: RoverId,
    leader: RoverId,
    law: PredictiveLaw<BatchLanes>,
    motion: MotionEstimate<BatchLanes>,
    score: Score<BatchLanes>,
    /// One safety filter per lane (scalar: it rarely has anything to do, and then each
    /// lane's rovers are somewhere else), with its lane's counts.
    safety: Vec<(Filter, LaneCounts)>,
}

/// A lane's safety counts, as a Supervisor keeps them ([`crate::supervisor::Figures`]).
#[derive(Debug, Clone, Copy, Default)]
struct LaneCounts {
    avoid_ticks: u64,
    avoid_in_band_ticks: u64,
    ttc_ticks: [u64; 3],
}

/// [`run_episode`] for 2..=[`LANES`] compatible jobs at once: the same World, law, motion
/// estimate and band, on lanes. The board and the watchdog are left out: in an episode
/// every pose is fresh at every tick, so the watchdog never stops a follower, and what a
/// Supervisor publishes is read by the one behind within the same tick.
fn run_lanes(jobs: &[Config]) -> Vec<EpisodeResult> {
    let cfg = &jobs[0];
    let LawConfig::Predictive(gains) = cfg.control.law else {
        unreachable!("lanes_can_share checked the law");
    };
    let cfgs: Vec<&Config> = jobs.iter().collect();
    let duration = cfg.run.duration_s.unwrap_or(60.0);
    let mut world = World::<BatchLanes>::lanes(&cfgs, &[cfg.simulator.rover.params()]);
    world.start_leader();
    let zero = BatchLanes::splat(0.0);
    let optimal = cfg.band.optimal();
    let mut followers: Vec<LaneFollower> = cfg
        .topology
        .followers()
        .map(|spec| LaneFollower {
            id: spec.id,
            leader: spec.follows.unwrap_or(RoverId::LEADER),
            law: PredictiveLaw::new(gains, optimal, cfg.control.period_s),
            motion: MotionEstimate::default(),
            score: Score::default(),
            safety: if cfg.safety.enabled {
                (0..jobs.len())
                    .map(|_| {
                        let f = Filter::new(
                            cfg.safety,
                            cfg.simulator.rover.params(),
                            Footprint::UNITY,
                            cfg.control.period_s,
                        );
                        (f, LaneCounts::default())
                    })
                    .collect()
            } else {
                Vec::new()
            },
        })
        .collect();
    // The Leader's pose as its observer puts it on the board, per lane: heading and speed
    // from its motion, as the filters of a Supervisor see it.
    let leader_start_deg = cfg.topology.leader().start.heading_deg;
    let mut leader_motion = vec![MotionEstimate::<f64>::default(); jobs.len()];
    let mut bodies = vec![Body::default(); cfg.topology.rovers.len()];
    // What the board would carry of each rover for the one behind.
    let still = Seen {
        x: zero,
        z: zero,
        heading_deg: zero,
        speed: zero,
        intent_accel: zero,
    };
    let mut poses = vec![still; cfg.topology.rovers.len()];
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    let mut closest_sq = closest_pair_sq(&world);
    loop {
        let t = world.time_s();
        if t >= duration - 1e-9 {
            break;
        }
        // Phase 1: every rover's sample, as the board would hold it.
        let (x, z) = world.gps(RoverId::LEADER);
        poses[0] = Seen { x, z, ..still };
        for (lane, m) in leader_motion.iter_mut().enumerate() {
            m.update(x.lane(lane), z.lane(lane), t);
        }
        for f in followers.iter_mut() {
            let (x, z) = world.gps(f.id);
            f.motion.update(x, z, t);
            poses[f.id.0] = Seen {
                x,
                z,
                heading_deg: world.compass(f.id),
                speed: f.law.published_speed(f.motion.speed),
                intent_accel: f.law.intent_accel(),
            };
        }
        // Phase 2: decide and command.
        for f in followers.iter_mut() {
            let out = f.law.step(&Observation::of(
                poses[f.id.0],
                poses[f.leader.0],
                0.0,
                t,
                f.leader != RoverId::LEADER,
            ));
            f.score
                .add(&cfg.band, out.diag.distance, out.diag.linear_error);
            let mut powers = out.powers;
            if !f.safety.is_empty() {
                powers = guard_lanes(
                    f,
                    powers,
                    |lane| cfg.band.classify(out.diag.distance.lane(lane)) == BandState::InBand,
                    &poses,
                    &leader_motion,
                    leader_start_deg,
                    &mut bodies,
                );
            }
            world.set_wheels(f.id, powers.left, powers.right, powers.brake_strength());
        }
        for _ in 0..steps {
            world.step(PHYSICS_STEP_S);
            closest_sq = closest_sq.min(closest_pair_sq(&world));
        }
    }
    (0..jobs.len())
        .map(|lane| EpisodeResult {
            seed: cfgs[lane].run.seed,
            followers: followers
                .iter()
                .map(|f| {
                    let r = result_of(
                        cfg,
                        f.id,
                        &f.score.tally(lane),
                        f.score.min_distance.lane(lane),
                        f.score.spacing_rms(lane),
                        f.score.max_spacing_error.lane(lane),
                        world.contacts(f.id, lane),
                    );
                    match f.safety.get(lane) {
                        Some((_, c)) => FollowerResult {
                            avoid_ticks: c.avoid_ticks,
                            avoid_in_band_ticks: c.avoid_in_band_ticks,
                            ttc_ticks: c.ttc_ticks,
                            ..r
                        },
                        None => r,
                    }
                })
                .collect(),
            contacts: world.total_contacts(lane),
            min_pair_distance: closest_sq.lane(lane).sqrt(),
            // Lanes run only in an empty world (lanes_can_share).
            rock_contacts: 0,
            leader_rocks_met: 0,
            leader_rock_contacts: 0,
        })
        .collect()
}

/// [`Supervisor`]'s safety filter, lane by lane: each lane's follower, every other rover of
/// that lane as the board would carry it, and the law told of the lanes it was overridden in.
fn guard_lanes(
    f: &mut LaneFollower,
    powers: Powers<BatchLanes>,
    in_band: impl Fn(usize) -> bool,
    poses: &[Seen<BatchLanes>],
    leader_motion: &[MotionEstimate<f64>],
    leader_start_deg: f64,
    bodies: &mut [Body],
) -> Powers<BatchLanes> {
    let mut left = [0.0; LANES];
    let mut right = [0.0; LANES];
    let mut brake = [NO_BRAKE; LANES];
    let mut changed = [false; LANES];
    for (lane, (filter, counts)) in f.safety.iter_mut().enumerate() {
        for (i, (b, p)) in bodies.iter_mut().zip(poses).enumerate() {
            *b = if i == 0 {
                let m = &leader_motion[lane];
                Body {
                    x: p.x.lane(lane),
                    z: p.z.lane(lane),
                    heading_deg: m.heading_deg().unwrap_or(leader_start_deg),
                    speed: m.speed,
                }
            } else {
                Body {
                    x: p.x.lane(lane),
                    z: p.z.lane(lane),
                    heading_deg: p.heading_deg.lane(lane),
                    speed: p.speed.lane(lane),
                }
            };
        }
        // A law that brakes (`break(x)`) is left to: nothing the filter would send
        // instead slows the rover harder.
        if powers.brake.lane(lane) >= 0.0 {
            filter.sent(Command {
                left: 0,
                right: 0,
                brake: Some(powers.brake.lane(lane) as i32),
            });
            continue;
        }
        let law = Command::power(
            powers.left.lane(lane) as i32,
            powers.right.lane(lane) as i32,
        );
        let own = bodies[f.id.0];
        // Every rover but this one (the filter skips none of the list).
        bodies.swap(f.id.0, 0);
        let v = filter.filter(&own, law, &bodies[1..], &[]);
        bodies.swap(f.id.0, 0);
        counts.avoid_ticks += u64::from(v.state.is_active());
        counts.avoid_in_band_ticks += u64::from(v.state.is_active() && in_band(lane));
        if let Some(t) = v.ttc_s {
            for (n, bin) in counts.ttc_ticks.iter_mut().zip(TTC_BINS_S) {
                *n += u64::from(t <= bin);
            }
        }
        left[lane] = f64::from(v.command.left);
        right[lane] = f64::from(v.command.right);
        brake[lane] = v.command.brake.map_or(NO_BRAKE, f64::from);
        changed[lane] = v.command != law;
    }
    if !changed.iter().any(|&c| c) {
        return powers;
    }
    let sent = Powers {
        brake: BatchLanes::from_fn(|i| {
            if changed.get(i) == Some(&true) {
                brake[i]
            } else {
                powers.brake.lane(i)
            }
        }),
        left: BatchLanes::from_fn(|i| {
            if changed.get(i) == Some(&true) {
                left[i]
            } else {
                powers.left.lane(i)
            }
        }),
        right: BatchLanes::from_fn(|i| {
            if changed.get(i) == Some(&true) {
                right[i]
            } else {
                powers.right.lane(i)
            }
        }),
    };
    let flag = |i: usize| {
        if changed.get(i) == Some(&true) {
            1.0
        } else {
            0.0
        }
    };
    let mask = BatchLanes::from_fn(flag).gt(BatchLanes::splat(0.5));
    f.law.overridden(sent, mask);
    sent
}
