//! What a host accepts from the network onto its board: the pure check of one received
//! sample (its key, its payload, when it arrived), and the counters of what was refused.
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

use parking_lot::Mutex;

use super::offset::{ClockOffset, Verdict};
use super::record::{DecodeError, PoseRecord};
use super::time::TimeBase;
use crate::config::{Config, RoverId};

/// Why a received sample did not reach the board.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("the payload is not a pose: {0}")]
    Undecodable(#[from] DecodeError),
    #[error("stamped {ahead_ms:.1} ms in the future (tolerance {tolerance_ms} ms)")]
    Future { ahead_ms: f64, tolerance_ms: u64 },
    #[error("rover {0:?} is not in the topology")]
    UnknownRover(String),
    #[error("rover {0:?} is driven on this host: nobody else publishes its pose")]
    LocalRover(String),
    #[error("key {0:?} is not a pose key of this convoy")]
    BadKey(String),
    #[error("older than the pose already on the board")]
    Outdated,
}

impl Rejection {
    /// Its counter's index in [`Rejected`].
    fn index(&self) -> usize {
        match self {
            Rejection::Undecodable(_) => 0,
            Rejection::Future { .. } => 1,
            Rejection::UnknownRover(_) | Rejection::BadKey(_) => 2,
            Rejection::LocalRover(_) => 3,
            Rejection::Outdated => 4,
        }
    }
}

/// Counts of refused samples, by cause.
#[derive(Debug, Default)]
pub struct Rejected([AtomicU64; 5]);

/// The counts, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RejectedCounts {
    pub undecodable: u64,
    pub future: u64,
    pub unknown_rover: u64,
    pub local_rover: u64,
    pub outdated: u64,
}

impl RejectedCounts {
    pub fn total(&self) -> u64 {
        self.undecodable + self.future + self.unknown_rover + self.local_rover + self.outdated
    }
}

impl Rejected {
    pub fn count(&self, r: &Rejection) {
        self.0[r.index()].fetch_add(1, Ordering::Relaxed);
    }

    pub fn counts(&self) -> RejectedCounts {
        let n = |i: usize| self.0[i].load(Ordering::Relaxed);
        RejectedCounts {
            undecodable: n(0),
            future: n(1),
            unknown_rover: n(2),
            local_rover: n(3),
            outdated: n(4),
        }
    }
}

/// A sample that passed: the slot it is for, the record, and its stamp in this host's run clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    pub id: RoverId,
    pub record: PoseRecord,
    pub sampled_ns: u64,
}

/// What a host knows to judge a sample: the convoy's rovers, which it drives, which it
/// needs, and each sender's clock against this host's ([`ClockOffset`]).
#[derive(Debug)]
pub struct Intake {
    prefix: String,
    ids: HashMap<String, RoverId>,
    local: Vec<bool>,
    wanted: Vec<bool>,
    tolerance_ns: u64,
    time: TimeBase,
    clocks: Vec<Mutex<ClockOffset>>,
}

/// The key a rover's pose is published on.
pub fn pose_key(convoy: &str, rover: &str) -> String {
    format!("convoy/{convoy}/pose/{rover}")
}

impl Intake {
    pub fn new(cfg: &Config, local: &[RoverId], time: TimeBase) -> Self {
        let n = cfg.topology.rovers.len();
        let mut wanted = vec![false; n];
        for r in &cfg.topology.rovers {
            if !local.contains(&r.id) {
                continue;
            }
            // Its leader; with `relink`, every rover ahead of it, any of which it may follow.
            let mut at = r.follows;
            let mut hops = 0;
            while let Some(leader) = at {
                wanted[leader.0] |= !local.contains(&leader);
                hops += 1;
                if !cfg.zenoh.relink || hops > n {
                    break;
                }
                at = cfg.topology.get(leader).follows;
            }
        }
        Self {
            prefix: pose_key(&cfg.zenoh.convoy, ""),
            ids: cfg
                .topology
                .rovers
                .iter()
                .map(|r| (r.name.clone(), r.id))
                .collect(),
            local: (0..n).map(|i| local.contains(&RoverId(i))).collect(),
            wanted,
            tolerance_ns: cfg.zenoh.clock_tolerance.as_nanos() as u64,
            time,
            clocks: (0..n).map(|_| Mutex::new(ClockOffset::default())).collect(),
        }
    }

    /// Whether a local follower's leader (with `relink`: any rover ahead of it) is `id` and
    /// drives elsewhere.
    pub fn wanted(&self, id: RoverId) -> bool {
        self.wanted.get(id.0).copied().unwrap_or(false)
    }

    /// `Ok(None)`: a rover of the convoy nobody here follows.
    pub fn judge(
        &self,
        key: &str,
        payload: &[u8],
        arrival_unix_ns: u64,
    ) -> Result<Option<Accepted>, Rejection> {
        let name = key
            .strip_prefix(&self.prefix)
            .filter(|n| !n.is_empty() && !n.contains('/'))
            .ok_or_else(|| Rejection::BadKey(key.to_string()))?;
        let id = *self
            .ids
            .get(name)
            .ok_or_else(|| Rejection::UnknownRover(name.to_string()))?;
        if self.local[id.0] {
            return Err(Rejection::LocalRover(name.to_string()));
        }
        let record = PoseRecord::decode(payload)?;
        // The sender's clock, measured from its flight times (offset.rs): stamps moved into
        // ours where the clocks disagree, a stamp from the future refused.
        let tolerance = self.tolerance_ns as i64;
        let verdict =
            self.clocks[id.0]
                .lock()
                .judge(record.published_unix_ns, arrival_unix_ns, tolerance);
        let correction = match verdict {
            Verdict::Accept { correction_ns } => correction_ns,
            Verdict::Future { ahead_ns } => {
                return Err(Rejection::Future {
                    ahead_ms: ahead_ns as f64 / 1e6,
                    tolerance_ms: self.tolerance_ns / 1_000_000,
                })
            }
        };
        if !self.wanted[id.0] {
            return Ok(None);
        }
        let corrected = i128::from(record.sampled_unix_ns) + i128::from(correction);
        // No later than its arrival: a clock ahead of ours never makes a pose younger than
        // it is by more than its flight time.
        let sampled = corrected.clamp(0, i128::from(arrival_unix_ns)) as u64;
        Ok(Some(Accepted {
            id,
            record,
            sampled_ns: self.time.run_ns_of_unix(sampled),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn intake(local: &[usize]) -> (Intake, TimeBase) {
        let cfg = crate::config::parse("[convoy]\nfollowers = 3\n", "t.toml").unwrap();
        let time = TimeBase::aligned(Duration::from_millis(100), Duration::ZERO);
        let local: Vec<RoverId> = local.iter().map(|&i| RoverId(i)).collect();
        (Intake::new(&cfg, &local, time), time)
    }

    fn record(sampled_unix_ns: u64) -> [u8; super::super::record::LEN] {
        PoseRecord {
            x: 1.0,
            z: 2.0,
            heading_deg: 0.0,
            speed: 1.0,
            intent_accel: 0.0,
            sampled_unix_ns,
            published_unix_ns: sampled_unix_ns,
        }
        .encode()
    }

    #[test]
    fn the_leader_of_a_local_follower_is_accepted_in_the_local_clock() {
        // This host drives Follower2 (2); its leader Rover (1) is elsewhere.
        let (i, time) = intake(&[2]);
        let names = crate::config::parse("[convoy]\nfollowers = 3\n", "t.toml").unwrap();
        let rover = &names.topology.get(RoverId(1)).name;
        let key = pose_key("convoy", rover);
        let t = time.start_unix_ns + 500_000_000;
        let a = i.judge(&key, &record(t), t + 1_000).unwrap().unwrap();
        assert_eq!(a.id, RoverId(1));
        assert_eq!(a.sampled_ns, time.run_ns_of_unix(t));
        // A sender's clock a little ahead: aged from the arrival, never younger.
        let a = i.judge(&key, &record(t + 5_000_000), t).unwrap().unwrap();
        assert_eq!(a.sampled_ns, time.run_ns_of_unix(t));
        // Nobody here follows the Leader (0): ignored, not refused.
        assert_eq!(
            i.judge(&pose_key("convoy", "Leader"), &record(t), t),
            Ok(None)
        );
    }

    #[test]
    fn refusals_name_their_cause() {
        let (i, time) = intake(&[2]);
        let t = time.start_unix_ns;
        let leader = pose_key("convoy", "Leader");
        assert!(matches!(
            i.judge(&leader, &record(t + 200_000_000), t),
            Err(Rejection::Future { .. })
        ));
        assert_eq!(
            i.judge(&pose_key("convoy", "Mallory"), &record(t), t),
            Err(Rejection::UnknownRover("Mallory".into()))
        );
        assert_eq!(
            i.judge("convoy/other/pose/Leader", &record(t), t),
            Err(Rejection::BadKey("convoy/other/pose/Leader".into()))
        );
        assert_eq!(
            i.judge(&leader, b"hello", t),
            Err(Rejection::Undecodable(DecodeError::Length(5)))
        );
        let names = crate::config::parse("[convoy]\nfollowers = 3\n", "t.toml").unwrap();
        let own = &names.topology.get(RoverId(2)).name;
        assert_eq!(
            i.judge(&pose_key("convoy", own), &record(t), t),
            Err(Rejection::LocalRover(own.clone()))
        );
        let counts = Rejected::default();
        counts.count(&Rejection::Outdated);
        counts.count(&Rejection::UnknownRover("x".into()));
        assert_eq!(counts.counts().total(), 2);
        assert_eq!(counts.counts().outdated, 1);
    }
}
