//! The pure part of a Supervisor's phase 2 (`decide`): the watchdog's stop, or the law's
//! command through the safety filter scored against the band; and what a tick decided
//! ([`Decision`]) with its row in the records.
use tracing::{debug, info, warn};

use super::maneuver::Mode;
use super::watchdog::{Episode, StopCause};
use super::{predict, Supervisor};
use crate::band::BandState;
use crate::board::Pose;
use crate::clock::Stamp;
use crate::config::RoverId;
use crate::control::{
    leader_in_follower_frame, Command, Diagnostics, Observation, SlotError, SlotPoint,
};
use crate::motion::MotionEstimate;
use crate::record::{Controlled, SlotColumns, TickRow};
use crate::safety::AvoidState;

/// What one tick decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub command: Command,
    /// `None` when the watchdog stopped the follower this tick.
    pub tick: Option<TickBasis>,
    /// Why the watchdog stopped the follower, and what was known.
    pub stopped: Option<Stopped>,
}

/// A tick the watchdog stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stopped {
    pub own: Option<(Pose, f64)>,
    pub leader: Option<Pose>,
    pub now: Stamp,
    pub age_ns: Option<u64>,
    pub cause: StopCause,
}

/// Everything a tick's decision rested on, for the records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickBasis {
    pub time_s: f64,
    pub own: Pose,
    pub leader: Pose,
    pub leader_age_ms: f64,
    pub command: Command,
    pub diag: Diagnostics,
    pub state: BandState,
    /// Where the follower's slot was and how far it was from it, for a follower in a slot
    /// (whose band state is then that of the slot error).
    pub slot: Option<SlotTick>,
    /// What the safety filter did to the law's command (`command` is what it sent).
    pub avoid: AvoidState,
    /// The filter's least time to collision, s.
    pub ttc_s: Option<f64>,
}

/// A slot at one tick and the follower's error from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotTick {
    pub point: SlotPoint,
    pub error: SlotError,
}

/// A slotted follower's slot columns: where the slot was and the error from it, NaN on a
/// tick the watchdog stopped.
pub(super) fn slot_columns(decision: &Decision) -> SlotColumns {
    match decision.tick.and_then(|t| t.slot) {
        Some(st) => SlotColumns {
            slot_x: st.point.x,
            slot_z: st.point.z,
            slot_heading: st.point.heading_deg,
            slot_error: st.error.signed,
            slot_along: st.error.along,
            slot_lateral: st.error.lateral,
        },
        None => SlotColumns::NONE,
    }
}

impl Supervisor {
    /// The pure part of phase 2: the command for this tick and what it was based on.
    ///
    /// The watchdog: without this tick's sample of the follower, or with a leader pose that
    /// is missing or older than `stale_after_ms`, the command is (0, 0) and the decision
    /// says why. The first tick with fresh data again resets the controller, so no integral
    /// wound up before the stop, and no derivative of the jump across it, reaches the wheels.
    pub fn decide(&mut self, leader: Option<Pose>, now: Stamp) -> Decision {
        let sampled = self.sampled.take();
        let unread = self.unread.take();
        let ranges = self.sweep.as_mut().and_then(|s| {
            s.last = s.ranges.take();
            s.last
        });
        // The leader's path grows whenever its pose is known, stopped tick or not.
        if let (Some((_, path)), Some(l)) = (self.slot.as_mut(), leader) {
            path.push(l.x, l.z, l.heading_deg);
            if let (Some(plan), Some((own, _))) = (self.detour.as_mut(), &sampled) {
                plan.update(path, own.x, own.z);
            }
        }
        if let (Some(trail), Some(l)) = (self.trail.as_mut(), leader) {
            trail.push(l.x, l.z, l.heading_deg);
        }
        let age_ns = leader.map(|l| now.ns.saturating_sub(l.sampled_ns));
        let cause = match (sampled, age_ns) {
            (None, _) => Some(unread.unwrap_or(StopCause::FollowerUnread)),
            (Some(_), None) => Some(StopCause::NoLeaderPose),
            (Some(_), Some(age)) if age > self.stale_after_ns => Some(StopCause::LeaderStale),
            _ => None,
        };
        let (Some((own, t)), Some(leader), None) = (sampled, leader, cause) else {
            let cause = cause.unwrap_or(StopCause::FollowerUnread);
            self.stop_tick(cause, now, age_ns);
            if let Some(f) = self.safety.as_mut() {
                f.sent(Command::STOP);
            }
            return Decision {
                command: Command::STOP,
                tick: None,
                stopped: Some(Stopped {
                    own: sampled,
                    leader,
                    now,
                    age_ns,
                    cause,
                }),
            };
        };
        if let Some(ep) = self.episode.take() {
            info!(
                rover = %self.rows.rover,
                leader = %self.rows.leader,
                stopped_ticks = ep.ticks,
                stopped_s = now.sim_s - ep.since_s,
                "watchdog: fresh data again; controller reset, resuming"
            );
            self.controller.reset();
        }
        let leader_age_ms = age_ns.unwrap_or(0) as f64 / 1e6;
        // A slotted follower's law is shown its slot moved `optimal` ahead as the leader
        // (docs/control.md, "Formations"); every other follower's, its leader.
        let slot = self
            .slot
            .as_ref()
            .and_then(|(slot, path)| match &self.detour {
                Some(plan) => plan.locate(path),
                None => slot.locate(path),
            })
            .map(|point| SlotTick {
                point,
                error: point.error_of(own.x, own.z),
            });
        let now_leader = match self.predict_ns_per_s {
            Some(per_s) => predict::to_now(&leader, age_ns.unwrap_or(0) as f64 / per_s),
            None => leader,
        };
        let seen_leader = match &slot {
            Some(st) => st.point.as_leader(now_leader.seen(), self.optimal),
            None => now_leader.seen(),
        };
        let shaped = (self.mode != Mode::Follow).then(|| self.shape(seen_leader, &own, &leader, t));
        let seen_leader = shaped.map_or(seen_leader, |s| s.leader);
        let mut obs = Observation::of(
            own.seen(),
            seen_leader,
            leader_age_ms / 1000.0,
            t,
            self.leader != RoverId::LEADER,
        );
        if slot.is_some() {
            obs.steer = self
                .slot
                .as_ref()
                .and_then(|(slot, path)| match &self.detour {
                    Some(plan) => plan.steer_point(path, own.x, own.z),
                    None => slot.steer_point(path),
                });
        } else if let Some(trail) = &self.trail {
            obs.steer = trail.steer_point(own.x, own.z);
        }
        let mut out = self.controller.step(&obs);
        if shaped.is_some_and(|s| s.stop) {
            // A leaver's last tick: STOP, whatever the law says.
            out.command = Command::STOP;
        }
        let (command, avoid, ttc_s) = self.guard(&own, t, ranges, out.command);
        let (band_distance, band_error) = match &slot {
            Some(st) => {
                // The records keep the leader itself: where it is and how far.
                let view =
                    leader_in_follower_frame(own.x, own.z, own.heading_deg, leader.x, leader.z);
                out.diag.leader_follower_x = view.x;
                out.diag.leader_follower_z = view.z;
                out.diag.distance = view.distance;
                out.diag.linear_error = st.error.signed;
                self.min_leader_distance = self.min_leader_distance.min(view.distance);
                (self.optimal + st.error.signed, st.error.signed)
            }
            None if shaped.is_some() => {
                // The law was shown a moved leader; the records and the band keep the real one.
                let view =
                    leader_in_follower_frame(own.x, own.z, own.heading_deg, leader.x, leader.z);
                out.diag.leader_follower_x = view.x;
                out.diag.leader_follower_z = view.z;
                out.diag.distance = view.distance;
                out.diag.linear_error = view.distance - self.optimal;
                (out.diag.distance, out.diag.linear_error)
            }
            None => (out.diag.distance, out.diag.linear_error),
        };
        let state = match self.score.add(&self.rows.band, band_distance, band_error) {
            (true, _) => BandState::TooClose,
            (_, true) => BandState::TooFar,
            _ => BandState::InBand,
        };
        if avoid.is_active() && state == BandState::InBand {
            self.avoid_in_band_ticks += 1;
        }
        Decision {
            command,
            tick: Some(TickBasis {
                time_s: t,
                own,
                leader,
                leader_age_ms,
                command,
                diag: out.diag,
                state,
                slot,
                avoid,
                ttc_s,
            }),
            stopped: None,
        }
    }

    /// The record of a decided tick, controlled or stopped.
    pub fn row_of(&self, decision: &Decision) -> Option<TickRow> {
        let h = &self.rows;
        match (&decision.tick, &decision.stopped) {
            (Some(d), _) => Some(h.controlled(&Controlled {
                time_s: d.time_s,
                own: &d.own,
                leader: &d.leader,
                leader_age_ms: d.leader_age_ms,
                command: d.command,
                diag: &d.diag,
                state: d.state,
                avoid: d.avoid,
                ttc_s: d.ttc_s,
            })),
            (None, Some(st)) => Some(h.stopped(
                st.own,
                st.leader.as_ref(),
                st.now.sim_s,
                st.age_ns,
                st.cause.as_str(),
            )),
            (None, None) => None,
        }
    }

    /// Counts a stopped tick; the first of an episode is logged with its cause.
    fn stop_tick(&mut self, cause: StopCause, now: Stamp, age_ns: Option<u64>) {
        self.health.stale_ticks += 1;
        if matches!(cause, StopCause::Disconnected | StopCause::FollowerUnread) {
            // The next speed estimate must not span the gap (or a restarted world).
            self.motion = MotionEstimate::default();
        }
        match &mut self.episode {
            Some(ep) => {
                ep.ticks += 1;
                if ep.cause != cause {
                    debug!(rover = %self.rows.rover, from = ep.cause.as_str(), to = cause.as_str(), "watchdog: still stopped, for another reason");
                    ep.cause = cause;
                }
            }
            None => {
                self.health.watchdog_stops += 1;
                warn!(
                    rover = %self.rows.rover,
                    leader = %self.rows.leader,
                    cause = cause.as_str(),
                    leader_pose_age_ms = age_ns.map(|a| a as f64 / 1e6),
                    "watchdog: follower stopped (setLRPower(0,0)) until fresh data returns"
                );
                self.episode = Some(Episode {
                    cause,
                    since_s: now.sim_s,
                    ticks: 1,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{Board, SlotWriter};
    use crate::config::{self, Config};
    use crate::control::Controller;
    use crate::record::Recorder;

    /// A Supervisor for Rover (following Leader) and the board slot of its leader.
    fn pair(toml: &str) -> (tempfile::TempDir, Supervisor, SlotWriter, Config) {
        let cfg = config::parse(toml, "t.toml").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (_board, mut writers) = Board::new(2);
        let own = writers.pop().unwrap();
        let leader = writers.pop().unwrap();
        let rec = Recorder::create(dir.path(), "Rover").unwrap();
        let s = Supervisor::new(&cfg, RoverId(1), own, Some(rec));
        (dir, s, leader, cfg)
    }

    fn decide_row(
        s: &mut Supervisor,
        leader: Option<Pose>,
        now: Stamp,
    ) -> (Command, Option<TickRow>) {
        let d = s.decide(leader, now);
        (d.command, s.row_of(&d))
    }

    fn at(ms: u64) -> Stamp {
        Stamp {
            sim_s: ms as f64 / 1000.0,
            ns: ms * 1_000_000,
        }
    }

    fn leader_at(ms: u64, z: f64) -> Pose {
        Pose {
            x: 1.0,
            z,
            heading_deg: 0.0,
            speed: 2.0,
            sampled_ns: ms * 1_000_000,
            intent_accel: 0.0,
        }
    }

    /// Follower sample and decision at `ms`, with the leader's pose as given.
    fn tick(s: &mut Supervisor, ms: u64, leader: Option<Pose>) -> (Command, TickRow) {
        s.observe(1.0, 0.9, 3.0, at(ms));
        let (c, row) = decide_row(s, leader, at(ms));
        (c, row.unwrap())
    }

    #[test]
    fn a_stale_leader_stops_the_follower_and_is_marked() {
        let (_d, mut s, _w, _) = pair("");
        // 300 ms (3 periods) is the default threshold: exactly that old still drives.
        let (c, row) = tick(&mut s, 1300, Some(leader_at(1000, 16.0)));
        assert_ne!(c, Command::STOP);
        assert_eq!(row.watchdog, "");
        assert_eq!(s.stopped(), None);
        let (c, row) = tick(&mut s, 1301, Some(leader_at(1000, 16.0)));
        assert_eq!(c, Command::STOP);
        assert_eq!(row.watchdog, "leader_stale");
        assert_eq!((row.left_wheel_velocity, row.right_wheel_velocity), (0, 0));
        assert!(row.distance.is_nan() && row.band_state.is_empty());
        assert!((row.leader_pose_age_ms - 301.0).abs() < 1e-9);
        assert_eq!(s.stopped(), Some(StopCause::LeaderStale));
        // A second stale tick is the same episode.
        tick(&mut s, 1400, Some(leader_at(1000, 16.0)));
        let h = s.health();
        assert_eq!((h.watchdog_stops, h.stale_ticks), (1, 2));
        // The band tally only counts the tick that was controlled.
        assert_eq!(s.figures().tally.ticks(), 1);
    }

    #[test]
    fn no_sample_and_no_leader_are_stops_too() {
        let (_d, mut s, _w, _) = pair("");
        s.mark_disconnected();
        let (c, row) = decide_row(&mut s, Some(leader_at(0, 16.0)), at(10));
        assert_eq!((c, row.unwrap().watchdog), (Command::STOP, "disconnected"));
        // Without a sample and without a reason given, the follower was not read.
        let (_, row) = decide_row(&mut s, Some(leader_at(0, 16.0)), at(20));
        let row = row.unwrap();
        assert_eq!(row.watchdog, "follower_unread");
        assert!(row.follower_world_cs_x.is_nan());
        assert_eq!(row.leader_world_cs_z, 16.0);
        let (c, row) = tick(&mut s, 30, None);
        assert_eq!((c, row.watchdog), (Command::STOP, "no_leader_pose"));
        assert!(row.leader_world_cs_x.is_nan() && row.leader_pose_age_ms.is_nan());
        assert_eq!(s.health().watchdog_stops, 1, "one episode, three causes");
    }

    /// The pure reset: after a stop, the first command is what a fresh controller computes
    /// from the same observation, not what one carrying the old integral would.
    #[test]
    fn resuming_starts_from_a_reset_controller() {
        let (_d, mut s, _w, cfg) = pair("");
        // Drive a while with the leader off to the right: the bearing integral grows.
        let right = |ms: u64| Pose {
            x: 8.0,
            ..leader_at(ms, 10.0)
        };
        for k in 0..30u64 {
            let (c, _) = tick(&mut s, 100 * k, Some(right(100 * k)));
            assert_ne!(c, Command::STOP);
        }
        let (c, _) = tick(&mut s, 3500, Some(leader_at(3000, 17.0)));
        assert_eq!(c, Command::STOP);
        // Straight ahead at the optimal distance: nothing saturates.
        let obs_leader = Pose {
            x: 1.7,
            ..leader_at(3600, 14.4)
        };
        let (resumed, row) = tick(&mut s, 3600, Some(obs_leader));
        assert_eq!(row.watchdog, "");
        let obs = Observation {
            follower_x: 1.0,
            follower_z: 0.9,
            follower_heading_deg: 3.0,
            leader_x: 1.7,
            leader_z: 14.4,
            // The board's speed: a tracker started afresh starts from it.
            leader_speed: 2.0,
            ..Observation::default()
        };
        let mut fresh = Controller::new(&cfg.control.law, cfg.band.optimal(), cfg.control.period_s);
        assert_eq!(resumed, fresh.step(&obs).command);
        // Without the reset the integral of 30 ticks would still be there.
        let (_d2, mut carried, _w2, _) = pair("");
        for k in 0..30u64 {
            tick(&mut carried, 100 * k, Some(right(100 * k)));
        }
        let (without_reset, _) = tick(&mut carried, 3600, Some(obs_leader));
        assert_ne!(
            without_reset, resumed,
            "the test would not see a missing reset"
        );
        assert_eq!(s.stopped(), None);
    }

    #[test]
    fn staleness_counts_simulated_time() {
        // At time scale 10, 300 simulated ms are 30 ms of the wall clock stamping poses.
        let (_d, mut s, _w, _) = pair("[simulator]\ntime_scale = 10\n");
        let (c, _) = tick(&mut s, 130, Some(leader_at(100, 16.0)));
        assert_ne!(c, Command::STOP);
        let (c, _) = tick(&mut s, 131, Some(leader_at(100, 16.0)));
        assert_eq!(c, Command::STOP);
        // In lockstep the stamps are simulated already.
        let (_d, mut s, _w, _) = pair("[simulator]\nlockstep = true\ntime_scale = 10\n");
        let (c, _) = tick(&mut s, 400, Some(leader_at(100, 16.0)));
        assert_ne!(c, Command::STOP);
        let (c, _) = tick(&mut s, 401, Some(leader_at(100, 16.0)));
        assert_eq!(c, Command::STOP);
    }
}
