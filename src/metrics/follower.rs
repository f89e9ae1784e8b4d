//! What the daemon measures about one follower: command interval, leader-pose age, tick latency, deadline misses.
//!
//! Times come from the run's clock (`Stamp::ns`): the wall clock in real time, simulated
//! time in lockstep, where every figure is therefore deterministic (a command interval is
//! exactly one period, ages and latencies are 0) and the records stay byte-identical.
use parking_lot::Mutex;
use serde::Serialize;

use super::latency::{Latency, Quantiles};
use crate::band::BandState;
use crate::band::Tally;
use crate::role::Role;

/// A command interval longer than this many periods is a deadline miss.
pub const DEADLINE_PERIODS: f64 = 1.5;

/// One command, as the Supervisor saw it go out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandTiming {
    /// When the tick's own pose request was sent; `None` if the tick had no sample.
    pub tick_started_ns: Option<u64>,
    /// Just after the command was written to the socket.
    pub sent_ns: u64,
    /// When the leader's pose the command used was sampled; `None` if it used none.
    pub leader_sampled_ns: Option<u64>,
    /// Distance to the leader and its band state, if the tick had both poses.
    pub outcome: Option<(f64, BandState)>,
}

/// The counters and histograms of one follower.
#[derive(Debug, Clone, Default)]
pub struct FollowerState {
    pub command_interval: Latency,
    /// Chain lag: command sent minus the leader's pose sampled.
    pub leader_pose_age: Latency,
    /// Own pose request sent to command sent.
    pub tick_latency: Latency,
    pub commands: u64,
    pub deadline_misses: u64,
    /// Commands that stopped the follower because a pose was missing.
    pub stale_stops: u64,
    pub reconnects: u64,
    /// The latest distance to the leader; NaN before the first.
    pub distance: f64,
    /// The band state of the latest tick with both poses (the live view's colour).
    pub band_state: Option<BandState>,
    /// Contacts with another rover the simulator has counted since the run began.
    pub contacts: u64,
    /// What the safety filter did at the latest tick the law decided (`none`, `slowing`,
    /// `steering`, `stopped`: the records' `avoid` column), for the live view.
    pub avoid: Option<&'static str>,
    pub tally: Tally,
    /// The rover it follows now (a join, a leave or a relink changes it).
    pub leader: String,
    /// Its part in a join or a leave now.
    pub role: Role,
    last_sent_ns: Option<u64>,
}

/// One follower's figures, shared between its Supervisor thread (the only writer, once a
/// tick) and whoever reports them (the metrics endpoint, the summary). A mutex is enough:
/// it is taken once per tick per side and almost never contended.
#[derive(Debug)]
pub struct FollowerMetrics {
    pub rover: String,
    /// One control period on the run clock, ns.
    period_ns: u64,
    state: Mutex<FollowerState>,
}

/// A follower's figures at one instant, for `/status`, the summary and the benchmarks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FollowerSnapshot {
    pub rover: String,
    /// The rover it follows now.
    pub leader: String,
    /// `following`, `joining`, `making_room`, `relinked`, `leaving` or `left`.
    pub role: &'static str,
    pub commands: u64,
    pub deadline_misses: u64,
    pub stale_stops: u64,
    pub reconnects: u64,
    /// `None` before the first tick with both poses.
    pub distance: Option<f64>,
    /// `in_band`, `too_far` or `too_close` at the latest tick with both poses.
    pub band_state: Option<&'static str>,
    pub contacts: u64,
    pub in_band_fraction: f64,
    pub command_interval: Quantiles,
    pub leader_pose_age: Quantiles,
    pub tick_latency: Quantiles,
}

impl FollowerMetrics {
    pub fn new(rover: &str, leader: &str, period_ns: u64) -> Self {
        Self {
            rover: rover.to_string(),
            period_ns,
            state: Mutex::new(FollowerState {
                distance: f64::NAN,
                leader: leader.to_string(),
                ..FollowerState::default()
            }),
        }
    }

    pub fn on_command(&self, c: &CommandTiming) {
        let mut s = self.state.lock();
        s.commands += 1;
        if let Some(last) = s.last_sent_ns {
            let interval = c.sent_ns.saturating_sub(last);
            s.command_interval.record_ns(interval);
            if interval as f64 > DEADLINE_PERIODS * self.period_ns as f64 {
                s.deadline_misses += 1;
            }
        }
        s.last_sent_ns = Some(c.sent_ns);
        if let Some(t) = c.tick_started_ns {
            s.tick_latency.record_ns(c.sent_ns.saturating_sub(t));
        }
        match (c.leader_sampled_ns, c.outcome) {
            (Some(sampled), Some((distance, state))) => {
                s.leader_pose_age
                    .record_ns(c.sent_ns.saturating_sub(sampled));
                s.distance = distance;
                s.band_state = Some(state);
                s.tally.add(state);
            }
            _ => s.stale_stops += 1,
        }
    }

    /// Whom it follows and its part in a join or a leave at this tick (the leader's name
    /// is copied only when it changed).
    pub fn on_link(&self, leader: &str, role: Role) {
        let mut s = self.state.lock();
        if s.leader != leader {
            s.leader = leader.to_string();
        }
        s.role = role;
    }

    /// The rover it follows now.
    pub fn leader(&self) -> String {
        self.state.lock().leader.clone()
    }

    /// The safety filter's state at this tick (`AvoidState::as_str`).
    pub fn on_avoid(&self, state: &'static str) {
        self.state.lock().avoid = Some(state);
    }

    /// The simulator counted `new` more contacts of this follower with another rover.
    pub fn on_contacts(&self, new: u64) {
        self.state.lock().contacts += new;
    }

    pub fn on_reconnect(&self) {
        self.state.lock().reconnects += 1;
    }

    /// Runs `f` on the state under the lock (for rendering histograms without copying them).
    pub fn with_state<R>(&self, f: impl FnOnce(&FollowerState) -> R) -> R {
        f(&self.state.lock())
    }

    pub fn snapshot(&self) -> FollowerSnapshot {
        self.with_state(|s| FollowerSnapshot {
            rover: self.rover.clone(),
            leader: s.leader.clone(),
            role: s.role.as_str(),
            commands: s.commands,
            deadline_misses: s.deadline_misses,
            stale_stops: s.stale_stops,
            reconnects: s.reconnects,
            distance: s.distance.is_finite().then_some(s.distance),
            band_state: s.band_state.map(BandState::as_str),
            contacts: s.contacts,
            in_band_fraction: s.tally.in_band_pct() / 100.0,
            command_interval: s.command_interval.quantiles(),
            leader_pose_age: s.leader_pose_age.quantiles(),
            tick_latency: s.tick_latency.quantiles(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn command(at_ms: u64, leader_ms: Option<u64>) -> CommandTiming {
        CommandTiming {
            tick_started_ns: Some(at_ms * MS - 2 * MS),
            sent_ns: at_ms * MS,
            leader_sampled_ns: leader_ms.map(|m| m * MS),
            outcome: leader_ms.map(|_| (13.0, BandState::InBand)),
        }
    }

    #[test]
    fn intervals_ages_latencies_and_misses() {
        let m = FollowerMetrics::new("Rover", "Leader", 100 * MS);
        // Ticks at 0, 100, 200, then one skipped (400: a 200 ms interval is a miss), then 500.
        for at in [100, 200, 300, 500, 600] {
            m.on_command(&command(at, Some(at - 3)));
        }
        let s = m.snapshot();
        assert_eq!(s.commands, 5);
        assert_eq!(s.command_interval.count, 4);
        assert_eq!(s.deadline_misses, 1);
        assert!((s.command_interval.p50_ms - 100.0).abs() <= 1.0);
        assert!((s.command_interval.max_ms - 200.0).abs() <= 2.0);
        assert!((s.leader_pose_age.p99_ms - 3.0).abs() <= 0.03);
        assert!((s.tick_latency.p50_ms - 2.0).abs() <= 0.02);
        assert_eq!(s.stale_stops, 0);
        assert_eq!(s.distance, Some(13.0));
        assert_eq!(s.in_band_fraction, 1.0);
    }

    #[test]
    fn a_command_without_a_leader_pose_is_a_stale_stop() {
        let m = FollowerMetrics::new("Rover", "Leader", 100 * MS);
        m.on_command(&command(100, None));
        m.on_reconnect();
        let s = m.snapshot();
        assert_eq!((s.stale_stops, s.reconnects), (1, 1));
        assert_eq!(s.leader_pose_age.count, 0);
        assert_eq!(s.distance, None);
        // Exactly 1.5 periods is not a miss; just over is.
        m.on_command(&command(250, Some(249)));
        m.on_command(&command(401, Some(400)));
        assert_eq!(m.snapshot().deadline_misses, 1);
    }
}
