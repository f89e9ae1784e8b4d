//! What the service shows of a convoy now (`/status`, `ctl status`, the live view): who
//! is in it and whom each follows, each follower's part in a join or a leave, and the band
//! it drives to, read at each request from the run itself (the roster's lineup and
//! orders, the Supervisors' metrics, the Retune), never from the config it started with,
//! which a join, a leave or a `set` leaves behind.
use std::sync::Arc;

use serde::Serialize;

use super::Convoy;
use crate::band::Band;
use crate::config::RoverId;
use crate::daemon::roster::{Part, Place};
use crate::metrics::FollowerMetrics;
use crate::role::Role;

/// One rover of a convoy as it is now.
#[derive(Debug, Clone)]
pub struct RoverShown {
    pub rover: String,
    /// Whom it follows now: the lineup's, but for a follower making room (it follows its
    /// old leader until the joiner is in line) and a leaver, which show the leader their
    /// Supervisor steers by. `None` for the Leader and standby rovers; a rover that left
    /// shows the last it followed.
    pub leader: Option<String>,
    /// `leader`, `standby`, or a follower's [`Role`] (`following`, `joining`, ...).
    pub role: &'static str,
    /// A driven (or once driven) follower's figures.
    pub metrics: Option<Arc<FollowerMetrics>>,
}

/// A rover in `/status`'s `lineup`: the convoy as it is now, standby rovers too.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LineupEntry {
    pub rover: String,
    pub leader: Option<String>,
    pub role: &'static str,
}

impl RoverShown {
    pub fn entry(&self) -> LineupEntry {
        LineupEntry {
            rover: self.rover.clone(),
            leader: self.leader.clone(),
            role: self.role,
        }
    }

    /// A follower in the convoy now (not the Leader, a standby rover or one that left).
    pub fn in_convoy(&self) -> bool {
        !matches!(self.role, "leader" | "standby" | "left")
    }
}

impl Convoy {
    /// The band it drives to now: the latest `set` or reload (what the Supervisors took),
    /// else the config's.
    pub(super) fn band_now(&self) -> Band {
        self.controls
            .retune
            .latest()
            .map_or(self.cfg.band, |(_, band)| band)
    }

    /// Every rover of the convoy now, in the topology's order: from the roster's lineup
    /// where the convoy takes joins and leaves, else (lockstep, sequential) from its
    /// topology, which does not change there.
    pub(super) fn lineup_now(&self) -> Vec<RoverShown> {
        let metrics = self.registry.get().map(|r| r.all()).unwrap_or_default();
        let of = |name: &str| metrics.iter().find(|m| m.rover == name).cloned();
        let places = match self.controls.roster.get() {
            Some(r) => r.places(),
            None => self
                .cfg
                .topology
                .rovers
                .iter()
                .map(|spec| Place {
                    rover: spec.name.clone(),
                    follows: spec.follows.map(|l| self.cfg.topology.get(l).name.clone()),
                    part: if spec.id == RoverId::LEADER {
                        Part::Leader
                    } else if spec.standby {
                        Part::Standby
                    } else {
                        let role =
                            of(&spec.name).map_or(Role::Following, |m| m.with_state(|s| s.role));
                        Part::Follower(role)
                    },
                })
                .collect(),
        };
        places
            .into_iter()
            .map(|p| {
                let m = of(&p.rover);
                let steers_by = m.as_ref().map(|m| m.leader());
                let (leader, role) = match p.part {
                    Part::Leader => (None, "leader"),
                    Part::Standby => (None, "standby"),
                    Part::Left => (steers_by.or(p.follows), Role::Left.as_str()),
                    // Still behind its old leader until the joiner is in line (the lineup
                    // names the joiner already); a leaver is out of the lineup.
                    Part::Follower(role @ (Role::MakingRoom | Role::Leaving)) => {
                        (steers_by.or(p.follows), role.as_str())
                    }
                    // The lineup's, which an order changes at once (the Supervisor's own
                    // follows at its next tick).
                    Part::Follower(role) => (p.follows.or(steers_by), role.as_str()),
                };
                RoverShown {
                    rover: p.rover,
                    leader,
                    role,
                    metrics: m,
                }
            })
            .collect()
    }
}
