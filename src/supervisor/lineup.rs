//! Who follows whom while a convoy runs, and the orders a join or a leave sends its
//! Supervisors: the one copy of that logic, used by `convoy serve` (`daemon::roster`, with
//! threads and sockets) and by the in-process join/leave episodes (`tune::maneuvers`).
use std::sync::Arc;

use super::maneuver::{MergeWhen, Order, Orders, SIDE_LANE};
use super::Supervisor;
use crate::band::Band;
use crate::config::{RoverId, Topology};
use crate::role::Role;

/// Why a join or a leave was refused; each names the rover and what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineupError {
    #[error("no rover named {0:?} in this convoy's simulator (its config's [[rover]] list: {1})")]
    Unknown(String, String),
    #[error("{0:?} is already in the convoy (following {1:?}); a join takes a standby rover (`[[rover]] standby = true`)")]
    InConvoy(String, String),
    #[error("{0:?} is the Leader, already in the convoy; a join takes a standby rover (`[[rover]] standby = true`)")]
    IsLeader(String),
    #[error("{0:?} left the convoy in this run; it cannot join again until the convoy restarts")]
    Left(String),
    #[error("{0:?} is the Leader: it cannot leave (stop the convoy instead)")]
    Leader(String),
    #[error("{0:?} is not in the convoy (a standby rover, or one that left): nothing to leave")]
    NotIn(String),
    #[error("join {0:?} --after {0:?} would make a cycle: a rover cannot follow itself")]
    Cycle(String),
    #[error("--after {0:?}: that rover is not in the convoy (standby, or left)")]
    AfterNotIn(String),
    #[error("{0:?} has {1} followers; join --after and leave work on a chain link (one follower)")]
    Branch(String, usize),
    #[error("{0:?} is still joining, making room or leaving; try again once it follows in band")]
    Busy(String),
    #[error("{0:?} keeps a formation slot; join and leave work on chain followers")]
    Slotted(String),
}

impl LineupError {
    /// The HTTP status: 404 for a rover that does not exist, 409 for a state that forbids
    /// it now, 400 for a request that can never succeed.
    pub fn status(&self) -> u16 {
        match self {
            LineupError::Unknown(..) => 404,
            LineupError::InConvoy(..)
            | LineupError::IsLeader(_)
            | LineupError::Left(_)
            | LineupError::Busy(_) => 409,
            _ => 400,
        }
    }
}

/// A join that was found possible: `rover` follows `leader`; `making_room` (a `--after`
/// join) is the rover that followed `leader` and falls back, then follows `rover`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Join {
    pub rover: RoverId,
    pub leader: RoverId,
    pub making_room: Option<RoverId>,
}

/// A leave that was found possible: `rover` pulls out; `behind` re-links to `leader`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leave {
    pub rover: RoverId,
    pub leader: RoverId,
    pub behind: Option<RoverId>,
}

/// The convoy as it is now: whom each rover follows, who is driven, who has left.
#[derive(Debug, Clone, PartialEq)]
pub struct Lineup {
    names: Vec<String>,
    slotted: Vec<bool>,
    /// Whom each rover follows now; `None` for the Leader and rovers not driven.
    follows: Vec<Option<RoverId>>,
    driven: Vec<bool>,
    left: Vec<bool>,
}

impl Lineup {
    /// As the topology starts: every rover but the standby ones driven.
    pub fn new(t: &Topology) -> Self {
        Self {
            names: t.rovers.iter().map(|r| r.name.clone()).collect(),
            slotted: t.rovers.iter().map(|r| r.slot.is_some()).collect(),
            follows: t.rovers.iter().map(|r| r.follows).collect(),
            driven: t.rovers.iter().map(|r| !r.standby).collect(),
            left: vec![false; t.rovers.len()],
        }
    }

    pub fn name(&self, id: RoverId) -> &str {
        &self.names[id.0]
    }

    pub fn id_of(&self, name: &str) -> Result<RoverId, LineupError> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(RoverId)
            .ok_or_else(|| LineupError::Unknown(name.to_string(), self.names.join(", ")))
    }

    /// Whom `id` follows now, if it is driven.
    pub fn follows(&self, id: RoverId) -> Option<RoverId> {
        self.follows[id.0]
    }

    pub fn driven(&self, id: RoverId) -> bool {
        self.driven[id.0]
    }

    /// Every rover of the topology, in its order (the Leader first, standby rovers last).
    pub fn rovers(&self) -> impl Iterator<Item = RoverId> {
        (0..self.names.len()).map(RoverId)
    }

    /// The driven rovers that follow `id` now.
    pub fn children(&self, id: RoverId) -> Vec<RoverId> {
        (0..self.follows.len())
            .filter(|&i| self.driven[i] && self.follows[i] == Some(id))
            .map(RoverId)
            .collect()
    }

    /// The last rover of the chain: the deepest driven rover nobody follows (the latest in
    /// the topology's order of those as deep).
    pub fn tail(&self) -> RoverId {
        let depth = |mut i: usize| {
            let mut d = 0;
            while let Some(p) = self.follows[i] {
                d += 1;
                i = p.0;
            }
            d
        };
        (0..self.follows.len())
            .filter(|&i| self.driven[i] && self.children(RoverId(i)).is_empty())
            .max_by_key(|&i| (depth(i), i))
            .map_or(RoverId::LEADER, RoverId)
    }

    /// Whether `rover` may join now (behind `after`, or at the back); `busy` says whether
    /// a rover is still in a join or leave of its own.
    pub fn plan_join(
        &self,
        rover: &str,
        after: Option<&str>,
        busy: impl Fn(RoverId) -> bool,
    ) -> Result<Join, LineupError> {
        let id = self.id_of(rover)?;
        let after_id = after.map(|a| self.id_of(a)).transpose()?;
        if self.left[id.0] {
            return Err(LineupError::Left(rover.to_string()));
        }
        if id == RoverId::LEADER {
            return Err(LineupError::IsLeader(rover.to_string()));
        }
        if self.driven[id.0] {
            let leader = self.follows[id.0].map_or("", |l| self.name(l));
            return Err(LineupError::InConvoy(rover.to_string(), leader.to_string()));
        }
        let Some(a) = after_id else {
            return Ok(Join {
                rover: id,
                leader: self.tail(),
                making_room: None,
            });
        };
        if a == id {
            return Err(LineupError::Cycle(rover.to_string()));
        }
        if !self.driven[a.0] {
            return Err(LineupError::AfterNotIn(self.name(a).to_string()));
        }
        let making_room = match self.children(a)[..] {
            [] => None,
            [f] if busy(f) => return Err(LineupError::Busy(self.name(f).to_string())),
            [f] if self.slotted[f.0] => return Err(LineupError::Slotted(self.name(f).to_string())),
            [f] => Some(f),
            ref many => return Err(LineupError::Branch(self.name(a).to_string(), many.len())),
        };
        Ok(Join {
            rover: id,
            leader: a,
            making_room,
        })
    }

    /// Whether `rover` may leave now.
    pub fn plan_leave(
        &self,
        rover: &str,
        busy: impl Fn(RoverId) -> bool,
    ) -> Result<Leave, LineupError> {
        let id = self.id_of(rover)?;
        if id == RoverId::LEADER {
            return Err(LineupError::Leader(rover.to_string()));
        }
        if !self.driven[id.0] {
            return Err(LineupError::NotIn(rover.to_string()));
        }
        if busy(id) {
            return Err(LineupError::Busy(rover.to_string()));
        }
        let behind = match self.children(id)[..] {
            [] => None,
            [f] if busy(f) => return Err(LineupError::Busy(self.name(f).to_string())),
            [f] if self.slotted[f.0] => return Err(LineupError::Slotted(self.name(f).to_string())),
            [f] => Some(f),
            ref many => return Err(LineupError::Branch(rover.to_string(), many.len())),
        };
        Ok(Leave {
            rover: id,
            leader: self.follows[id.0].unwrap_or(RoverId::LEADER),
            behind,
        })
    }

    /// Takes a planned join: the joiner's orders go into its mailbox (and, for `--after`,
    /// the fall-back into the making-room rover's, and its re-link to the joiner is handed
    /// to the joiner, sent once it has moved over).
    pub fn join(&mut self, j: Join, band: &Band, joiner: &mut Supervisor, orders: &[Arc<Orders>]) {
        let mine = Arc::clone(&orders[j.rover.0]);
        joiner.attach_orders(Arc::clone(&mine));
        mine.send_as(
            Order::Relink {
                leader: j.leader,
                name: self.name(j.leader).to_string(),
                lateral: if j.making_room.is_some() {
                    SIDE_LANE
                } else {
                    0.0
                },
                merge_when: j.making_room.map(|f| MergeWhen {
                    making_room: f,
                    room: room_to_merge(band),
                }),
                after_leave: None,
            },
            Role::Joining,
        );
        if let Some(f) = j.making_room {
            orders[f.0].send(Order::FallBack {
                extra: band.optimal() + 0.5,
            });
            joiner.on_merged(
                Arc::clone(&orders[f.0]),
                Order::Relink {
                    leader: j.rover,
                    name: self.name(j.rover).to_string(),
                    lateral: 0.0,
                    merge_when: None,
                    after_leave: None,
                },
            );
        }
        self.record_join(j);
    }

    /// A planned join's bookkeeping alone, no orders sent: what [`Lineup::join`] leaves
    /// the lineup as (a reload's dry run plans its next step on it).
    pub fn record_join(&mut self, j: Join) {
        if let Some(f) = j.making_room {
            self.follows[f.0] = Some(j.rover);
        }
        self.driven[j.rover.0] = true;
        self.follows[j.rover.0] = Some(j.leader);
    }

    /// Takes a planned leave: the leaver pulls out, the rover behind re-links at its next tick.
    pub fn leave(&mut self, l: Leave, orders: &[Arc<Orders>]) {
        orders[l.rover.0].send(Order::Leave { behind: l.behind });
        if let Some(f) = l.behind {
            orders[f.0].send(Order::Relink {
                leader: l.leader,
                name: self.name(l.leader).to_string(),
                lateral: 0.0,
                merge_when: None,
                after_leave: Some(l.rover),
            });
        }
        self.record_leave(l);
    }

    /// A planned leave's bookkeeping alone, no orders sent (as [`Lineup::record_join`]).
    pub fn record_leave(&mut self, l: Leave) {
        if let Some(f) = l.behind {
            self.follows[f.0] = Some(l.leader);
        }
        self.driven[l.rover.0] = false;
        self.left[l.rover.0] = true;
        self.follows[l.rover.0] = None;
    }

    /// Every rover's name, in the running topology's order (ids are indices).
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Whether `id` left the convoy in this run (it cannot join again).
    pub fn has_left(&self, id: RoverId) -> bool {
        self.left[id.0]
    }

    /// Whether `id` keeps a formation slot.
    pub fn slotted(&self, id: RoverId) -> bool {
        self.slotted[id.0]
    }
}

/// How far the making-room rover must be behind the joiner's leader before the joiner moves
/// over in front of it: a whole band-and-a-bit for the joiner. (Twice the optimal distance
/// and a bit, with a fall-back a unit further, gave more too-close ticks over 50 seeds: 114
/// against 71, the rovers behind slowed longer.)
pub fn room_to_merge(band: &Band) -> f64 {
    band.optimal() + band.too_close + 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lineup() -> Lineup {
        let cfg = crate::config::parse(
            "[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"Leader\"\n\
             [[rover]]\nname = \"B\"\nfollows = \"A\"\n[[rover]]\nname = \"S\"\nstandby = true\n",
            "t.toml",
        )
        .unwrap();
        Lineup::new(&cfg.topology)
    }

    #[test]
    fn a_join_goes_to_the_back_or_behind_a_rover_whose_follower_makes_room() {
        let l = lineup();
        let j = l.plan_join("S", None, |_| false).unwrap();
        assert_eq!((j.leader, j.making_room), (l.id_of("B").unwrap(), None));
        let j = l.plan_join("S", Some("Leader"), |_| false).unwrap();
        assert_eq!(j.leader, RoverId::LEADER);
        assert_eq!(j.making_room, Some(l.id_of("A").unwrap()));
    }

    #[test]
    fn every_refusal_names_the_rover() {
        let l = lineup();
        let no = |r: Result<Join, LineupError>| r.unwrap_err();
        assert!(matches!(
            no(l.plan_join("A", None, |_| false)),
            LineupError::InConvoy(..)
        ));
        assert!(matches!(
            no(l.plan_join("Leader", None, |_| false)),
            LineupError::IsLeader(_)
        ));
        assert!(matches!(
            no(l.plan_join("Z", None, |_| false)),
            LineupError::Unknown(..)
        ));
        assert!(matches!(
            no(l.plan_join("S", Some("S"), |_| false)),
            LineupError::Cycle(_)
        ));
        assert!(matches!(
            no(l.plan_join("S", Some("Z"), |_| false)),
            LineupError::Unknown(..)
        ));
        assert!(matches!(
            no(l.plan_join("S", Some("Leader"), |_| true)),
            LineupError::Busy(b) if b == "A"
        ));
        assert!(matches!(
            l.plan_leave("Leader", |_| false),
            Err(LineupError::Leader(_))
        ));
        assert!(matches!(
            l.plan_leave("S", |_| false),
            Err(LineupError::NotIn(_))
        ));
        let e = l.plan_leave("Z", |_| false).unwrap_err();
        assert!(e.to_string().contains("\"Z\"") && e.status() == 404, "{e}");
    }

    #[test]
    fn a_leave_relinks_the_rover_behind_and_the_leaver_cannot_join_again() {
        let mut l = lineup();
        let orders: Vec<Arc<Orders>> = (0..4).map(|_| Arc::default()).collect();
        let p = l.plan_leave("A", |_| false).unwrap();
        assert_eq!(
            (p.leader, p.behind),
            (RoverId::LEADER, Some(l.id_of("B").unwrap()))
        );
        l.leave(p, &orders);
        assert_eq!(l.follows(l.id_of("B").unwrap()), Some(RoverId::LEADER));
        assert!(orders[1].busy() && orders[2].busy());
        assert!(matches!(
            l.plan_join("A", None, |_| false),
            Err(LineupError::Left(_))
        ));
        assert_eq!(l.tail(), l.id_of("B").unwrap());
    }
}
