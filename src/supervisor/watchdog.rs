//! The watchdog's vocabulary: why a follower was stopped on a tick, and a run of stopped
//! ticks. A tick without a fresh pose of the leader, or without the follower's own pose,
//! commands `setLRPower(0,0)` instead of the controller's output.
use crate::config::Config;

/// Why the watchdog stopped a follower on a tick instead of letting the controller drive it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCause {
    /// No connection to the follower's channel.
    Disconnected,
    /// The follower's own GPS or compass could not be read this tick.
    FollowerUnread,
    /// The leader has no pose on the board yet.
    NoLeaderPose,
    /// The leader's pose is older than `[daemon] stale_after_ms`.
    LeaderStale,
}

impl StopCause {
    /// As written in the records' `watchdog` column.
    pub fn as_str(self) -> &'static str {
        match self {
            StopCause::Disconnected => "disconnected",
            StopCause::FollowerUnread => "follower_unread",
            StopCause::NoLeaderPose => "no_leader_pose",
            StopCause::LeaderStale => "leader_stale",
        }
    }
}

/// A run of consecutive stopped ticks.
#[derive(Debug, Clone, Copy)]
pub(super) struct Episode {
    pub(super) cause: StopCause,
    pub(super) since_s: f64,
    pub(super) ticks: u64,
}

/// The watchdog's threshold in the units poses are stamped in: wall-clock ns in real time
/// (so simulated ms are divided by the time scale), simulated ns in lockstep.
pub(super) fn stale_after_ns(cfg: &Config) -> u64 {
    (cfg.daemon.stale_after_s * stamp_ns_per_sim_s(cfg)).round() as u64
}

/// Stamp units per simulated second: stamps count wall ns in real time, simulated ns in
/// lockstep.
pub(super) fn stamp_ns_per_sim_s(cfg: &Config) -> f64 {
    if cfg.simulator.lockstep {
        1e9
    } else {
        1e9 / cfg.simulator.time_scale
    }
}
