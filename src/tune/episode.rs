//! In-process episodes: the daemon's Supervisors and the simulator's World, stepped in one
//! thread with no sockets and no clocks, in exactly the order of a lockstep run.
use crate::board::Board;
use crate::config::{Config, RoverId};
use crate::sim::rover::RoverParams;
use crate::sim::{World, PHYSICS_STEP_S};
use crate::supervisor::{Clock, LeaderObserver, StepClock, Supervisor};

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
    pub ticks: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    pub followers: Vec<FollowerResult>,
}

/// The plant an episode runs on, when it is not the calibrated default.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plant {
    pub params: Option<RoverParams>,
    /// Standard deviation of Gaussian noise on every GPS fix, units.
    pub gps_noise_sd: f64,
}

/// Runs one episode of `cfg.run.duration_s` (60 s if the config runs until a signal).
pub fn run_episode(cfg: &Config, plant: &Plant) -> EpisodeResult {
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
                spec.follows.unwrap_or(RoverId(0)),
                Supervisor::new(cfg, spec.id, w, None),
            )
        })
        .collect();
    let mut world = match plant.params {
        Some(p) => World::with_params(cfg, p),
        None => World::new(cfg),
    };
    if plant.gps_noise_sd > 0.0 {
        world.set_gps_noise(plant.gps_noise_sd, &[cfg.run.seed]);
    }
    world.start_leader();
    let steps = (cfg.control.period_s / PHYSICS_STEP_S).round().max(1.0) as u32;
    loop {
        let t = world.time_s();
        if t >= duration - 1e-9 {
            break;
        }
        let now = StepClock { sim_s: t }.now();
        let (x, z) = world.gps(RoverId(0));
        observer.feed(x, z, now);
        for (id, _, sup) in sups.iter_mut() {
            let (x, z) = world.gps(*id);
            sup.feed(x, z, world.compass(*id), now);
        }
        for (id, leader, sup) in sups.iter_mut() {
            let d = sup.decide(board.read(*leader), now);
            world.set_power(*id, f64::from(d.command.left), f64::from(d.command.right));
        }
        for _ in 0..steps {
            world.step(PHYSICS_STEP_S);
        }
    }
    EpisodeResult {
        seed: cfg.run.seed,
        followers: sups
            .iter()
            .map(|(id, _, sup)| {
                let f = sup.figures();
                let total = f.tally.ticks().max(1) as f64;
                FollowerResult {
                    rover: sup.name().to_string(),
                    position: cfg.topology.depth(*id),
                    in_band: f.tally.in_band as f64 / total,
                    too_far: f.tally.too_far as f64 / total,
                    too_close: f.tally.too_close as f64 / total,
                    min_distance: f.min_distance,
                    spacing_rms: f.spacing_rms,
                    ticks: f.tally.ticks(),
                }
            })
            .collect(),
    }
}
