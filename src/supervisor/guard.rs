//! The safety filter between a Supervisor's law and its wheels, and what it keeps the
//! follower clear of: the other rovers on the board, an episode's intruders, the watched
//! rovers, the known rocks and the scan's hits.
use super::{watcher, Supervisor, TTC_BINS_S};
use crate::board::Pose;
use crate::config::{Config, RoverId};
use crate::control::detour::{Rock, SlotPlan};
use crate::control::trail::Trail;
use crate::control::Command;
use crate::safety::{AvoidState, Body, Obstacle};
use crate::sim::scene::SCAN_RAYS;

/// A pose on the board as the safety filter sees a rover.
fn body_of(p: &Pose) -> Body {
    Body {
        x: p.x,
        z: p.z,
        heading_deg: p.heading_deg,
        speed: p.speed,
    }
}

/// Every rock of `cfg`'s scene (written and drawn from its seed), as the safety filter
/// takes them: what a follower knows of the ground before it starts. Against an external
/// simulator the drawn field is the one of the daemon's own seed, so give both one seed.
/// None with `[safety] known_rocks = false`.
pub fn known_obstacles(cfg: &Config) -> Vec<Obstacle> {
    if !cfg.safety.known_rocks {
        return Vec::new();
    }
    crate::sim::scene::obstacles(cfg)
        .iter()
        .map(|c| Obstacle {
            x: c.x,
            z: c.z,
            radius: c.radius,
        })
        .collect()
}

impl Supervisor {
    /// The static obstacles the safety filter keeps this follower clear of. Among rocks, a
    /// follower without a slot steers along the path its leader drove ([`Trail`]) rather
    /// than at its leader, so it passes each rock where its leader did; without any, it
    /// steers as it always has.
    pub fn set_obstacles(&mut self, obstacles: Vec<Obstacle>) {
        if self.slot.is_none() && !obstacles.is_empty() {
            self.trail.get_or_insert_with(Trail::new);
        }
        // A slotted follower plans its slot's offset round the rocks instead.
        self.detour = match &self.slot {
            Some((slot, _)) if !obstacles.is_empty() => Some(SlotPlan::new(
                *slot,
                obstacles
                    .iter()
                    .map(|o| Rock {
                        x: o.x,
                        z: o.z,
                        radius: o.radius,
                    })
                    .collect(),
            )),
            _ => None,
        };
        self.obstacles = obstacles;
    }

    /// Bodies not on the board that the safety filter keeps clear of from this tick on
    /// (an episode's intruders, seen as their observers would see them).
    pub fn set_extra_bodies(&mut self, bodies: &[Body]) {
        self.extra_bodies.clear();
        self.extra_bodies.extend_from_slice(bodies);
    }

    /// The watched rovers ([`watcher::Watched`]) the safety filter keeps clear of too.
    pub fn attach_watched(&mut self, watched: watcher::Watched) {
        self.watched = Some(watched);
    }

    /// The safety filter on the law's `command`: every other rover on the board, the
    /// obstacles, and the scan's hits that neither explains. When it sends something else,
    /// the law is told, so that its integrals stay where they were and its model of the
    /// wheels takes what was really sent.
    pub(super) fn guard(
        &mut self,
        own: &Pose,
        t: f64,
        ranges: Option<[f64; SCAN_RAYS]>,
        command: Command,
    ) -> (Command, AvoidState, Option<f64>) {
        let Some(filter) = self.safety.as_mut() else {
            return (command, AvoidState::None, None);
        };
        let me = self.writer.id();
        let others: Vec<Body> = (0..self.board.len())
            .map(RoverId)
            .filter(|&id| id != me)
            .filter_map(|id| self.board.read(id))
            .map(|p| body_of(&p))
            .chain(self.extra_bodies.iter().copied())
            .chain(self.watched.iter().flat_map(|w| w.bodies(own.sampled_ns)))
            .collect();
        // Taken on every tick the law drove, braking or not, so that the memory is the
        // same whatever the law did.
        let scanned: Option<Vec<Obstacle>> = self.sweep.as_mut().map(|sweep| {
            if let Some(r) = ranges {
                sweep
                    .memory
                    .add(t, &body_of(own), &r, &others, &self.obstacles);
            }
            self.obstacles
                .iter()
                .copied()
                .chain(sweep.memory.obstacles())
                .collect()
        });
        // A law that brakes (`break(x)`) is left to: nothing the filter would send instead
        // slows the rover harder.
        if command.brake.is_some() {
            // Its prediction next tick starts from what the wheels were told.
            filter.sent(command);
            return (command, AvoidState::None, None);
        }
        let obstacles = scanned.as_deref().unwrap_or(&self.obstacles);
        let v = filter.filter(&body_of(own), command, &others, obstacles);
        if v.command != command {
            self.controller.overridden(v.command);
        }
        if v.state.is_active() {
            self.avoid_ticks += 1;
        }
        if let Some(t) = v.ttc_s {
            for (n, bin) in self.ttc_ticks.iter_mut().zip(TTC_BINS_S) {
                *n += u64::from(t <= bin);
            }
        }
        (v.command, v.state, v.ttc_s)
    }
}
