//! Who drives and follows whom while a real-time threaded run goes on, and the changes
//! `convoy serve` makes to it: a standby rover joins (a Supervisor on a thread of its own,
//! handed to the scheduler) at the back or behind a given rover, a rover leaves (its
//! Supervisor pulls out, stops and ends; the rover behind re-links to its leader).
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use crossbeam_channel::Sender;
use parking_lot::Mutex;
use tracing::info;

use super::worker::{Connector, Worker};
use super::CONNECT_FOR;
use crate::board::SlotWriter;
use crate::config::{Config, RoverId};
use crate::link::Link;
use crate::metrics::{period_on_run_clock_ns, FollowerMetrics};
use crate::record::Recorder;
use crate::supervisor::maneuver::{MergeWhen, Order, Orders, SIDE_LANE};
use crate::supervisor::{EstopFlag, Retune, Supervisor};

/// Why a join or a leave was refused; each names the rover and what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum RosterError {
    #[error("no rover named {0:?} in this convoy's simulator (its config's [[rover]] list: {1})")]
    Unknown(String, String),
    #[error("{0:?} is already in the convoy (following {1:?}); a join takes a standby rover (`[[rover]] standby = true`)")]
    InConvoy(String, String),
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
    #[error("join and leave need a real-time threaded run ([daemon] threading = \"threaded\", no lockstep)")]
    NotThreaded,
    #[error("cannot connect {rover:?} to its simulator channel: {cause}")]
    Connect { rover: String, cause: String },
    #[error("cannot create the records of {rover:?}: {cause}")]
    Record { rover: String, cause: String },
    #[error("the convoy's run has ended")]
    Ended,
}

impl RosterError {
    /// The HTTP status: the caller's mistake (4xx) or ours (500).
    pub fn status(&self) -> u16 {
        match self {
            RosterError::Unknown(..) => 404,
            RosterError::InConvoy(..)
            | RosterError::Left(_)
            | RosterError::Busy(_)
            | RosterError::Ended => 409,
            RosterError::Connect { .. } | RosterError::Record { .. } => 500,
            _ => 400,
        }
    }
}

/// What a join or a leave did, for the API's answer.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Change {
    pub rover: String,
    /// The rover it follows now (a join) or followed (a leave).
    pub leader: String,
    /// The rover that re-linked (behind the joiner, or to the leaver's leader).
    pub relinked: Option<String>,
}

struct State {
    /// Whom each rover follows now; `None` for the Leader and rovers not driven.
    follows: Vec<Option<RoverId>>,
    driven: Vec<bool>,
    left: Vec<bool>,
    /// Board slots of standby rovers not yet joined.
    writers: Vec<Option<SlotWriter>>,
    orders: Vec<Arc<Orders>>,
}

/// One run's changeable set of Supervisors.
pub struct Roster {
    cfg: Config,
    addrs: Vec<SocketAddr>,
    out_dir: PathBuf,
    estop: EstopFlag,
    retune: Arc<Retune>,
    joiners: Sender<Worker>,
    state: Mutex<State>,
}

impl Roster {
    pub(super) fn new(
        cfg: &Config,
        addrs: Vec<SocketAddr>,
        standby_writers: Vec<SlotWriter>,
        orders: Vec<Arc<Orders>>,
        (estop, retune): (EstopFlag, Arc<Retune>),
        joiners: Sender<Worker>,
    ) -> Self {
        let n = cfg.topology.rovers.len();
        let mut writers: Vec<Option<SlotWriter>> = (0..n).map(|_| None).collect();
        for w in standby_writers {
            let i = w.id().0;
            writers[i] = Some(w);
        }
        Self {
            cfg: cfg.clone(),
            addrs,
            out_dir: cfg.run.out.clone(),
            estop,
            retune,
            joiners,
            state: Mutex::new(State {
                follows: cfg.topology.rovers.iter().map(|r| r.follows).collect(),
                driven: cfg.topology.rovers.iter().map(|r| !r.standby).collect(),
                left: vec![false; n],
                writers,
                orders,
            }),
        }
    }

    fn id_of(&self, name: &str) -> Result<RoverId, RosterError> {
        self.cfg
            .topology
            .by_name(name)
            .map(|r| r.id)
            .ok_or_else(|| {
                let known: Vec<&str> = self
                    .cfg
                    .topology
                    .rovers
                    .iter()
                    .map(|r| r.name.as_str())
                    .collect();
                RosterError::Unknown(name.to_string(), known.join(", "))
            })
    }

    fn name(&self, id: RoverId) -> &str {
        &self.cfg.topology.get(id).name
    }

    /// The driven rovers that follow `id` now.
    fn children(st: &State, id: RoverId) -> Vec<RoverId> {
        (0..st.follows.len())
            .filter(|&i| st.driven[i] && st.follows[i] == Some(id))
            .map(RoverId)
            .collect()
    }

    /// The last rover of the chain: the deepest driven rover nobody follows (the latest
    /// in the topology's order of those as deep).
    fn tail(st: &State) -> RoverId {
        let depth = |mut i: usize| {
            let mut d = 0;
            while let Some(p) = st.follows[i] {
                d += 1;
                i = p.0;
            }
            d
        };
        (0..st.follows.len())
            .filter(|&i| st.driven[i] && Self::children(st, RoverId(i)).is_empty())
            .max_by_key(|&i| (depth(i), i))
            .map_or(RoverId::LEADER, RoverId)
    }

    /// Joins the standby rover `rover` at the back of the chain, or behind `after` (the
    /// rover that followed `after` falls back, the joiner comes up in the side lane and
    /// moves over, then that rover re-links to it).
    pub fn join(&self, rover: &str, after: Option<&str>) -> Result<Change, RosterError> {
        let id = self.id_of(rover)?;
        let after_id = after.map(|a| self.id_of(a)).transpose()?;
        let mut st = self.state.lock();
        if st.left[id.0] {
            return Err(RosterError::Left(rover.to_string()));
        }
        if st.driven[id.0] {
            let leader = st.follows[id.0].map_or("nobody (it is the Leader)", |l| self.name(l));
            return Err(RosterError::InConvoy(rover.to_string(), leader.to_string()));
        }
        let (leader, making_room) = match after_id {
            None => (Self::tail(&st), None),
            Some(a) if a == id => return Err(RosterError::Cycle(rover.to_string())),
            Some(a) => {
                if !st.driven[a.0] {
                    return Err(RosterError::AfterNotIn(self.name(a).to_string()));
                }
                let children = Self::children(&st, a);
                match children[..] {
                    [] => (a, None),
                    [f] => {
                        if st.orders[f.0].busy() {
                            return Err(RosterError::Busy(self.name(f).to_string()));
                        }
                        if self.cfg.topology.get(f).slot.is_some() {
                            return Err(RosterError::Slotted(self.name(f).to_string()));
                        }
                        (a, Some(f))
                    }
                    _ => {
                        return Err(RosterError::Branch(
                            self.name(a).to_string(),
                            children.len(),
                        ))
                    }
                }
            }
        };
        let Some(writer) = st.writers[id.0].take() else {
            return Err(RosterError::InConvoy(rover.to_string(), String::new()));
        };
        let built = self.build(id, writer, leader, making_room, &st.orders);
        let worker = match built {
            Ok(w) => w,
            Err((e, writer)) => {
                st.writers[id.0] = Some(writer);
                return Err(e);
            }
        };
        if let Some(f) = making_room {
            st.orders[f.0].send(Order::FallBack {
                extra: self.cfg.band.optimal() + 0.5,
            });
            st.follows[f.0] = Some(id);
        }
        self.joiners.send(worker).map_err(|_| RosterError::Ended)?;
        st.driven[id.0] = true;
        st.follows[id.0] = Some(leader);
        info!(
            rover,
            leader = self.name(leader),
            making_room = making_room.map(|f| self.name(f)),
            "join: a Supervisor added"
        );
        Ok(Change {
            rover: rover.to_string(),
            leader: self.name(leader).to_string(),
            relinked: making_room.map(|f| self.name(f).to_string()),
        })
    }

    /// The joiner's Supervisor and worker, its first order (re-link to `leader` in gap
    /// mode, in the side lane when another rover makes room) already in its mailbox.
    #[allow(clippy::result_large_err)]
    fn build(
        &self,
        id: RoverId,
        writer: SlotWriter,
        leader: RoverId,
        making_room: Option<RoverId>,
        orders: &[Arc<Orders>],
    ) -> Result<Worker, (RosterError, SlotWriter)> {
        let name = self.name(id).to_string();
        let cfg = &self.cfg;
        let addr = self.addrs[id.0];
        let link = match Link::connect(
            addr,
            cfg.daemon.io_timeout,
            cfg.simulator.min_message_gap,
            CONNECT_FOR,
        ) {
            Ok(l) => l,
            Err(e) => {
                let e = RosterError::Connect {
                    rover: name,
                    cause: e.to_string(),
                };
                return Err((e, writer));
            }
        };
        let recorder = match Recorder::create(&self.out_dir, &name) {
            Ok(r) => r,
            Err(e) => {
                let e = RosterError::Record {
                    rover: name,
                    cause: e.to_string(),
                };
                return Err((e, writer));
            }
        };
        let mut sup = Supervisor::new(cfg, id, writer, Some(recorder));
        sup.attach_metrics(Arc::new(FollowerMetrics::new(
            &name,
            self.name(leader),
            period_on_run_clock_ns(cfg),
        )));
        sup.attach_estop(Arc::clone(&self.estop));
        sup.attach_retune(Arc::clone(&self.retune));
        let mine = Arc::clone(&orders[id.0]);
        sup.attach_orders(Arc::clone(&mine));
        let band = cfg.band;
        mine.send(Order::Relink {
            leader,
            name: self.name(leader).to_string(),
            lateral: if making_room.is_some() {
                SIDE_LANE
            } else {
                0.0
            },
            merge_when: making_room.map(|f| MergeWhen {
                making_room: f,
                room: band.optimal() + band.too_close + 1.0,
            }),
        });
        if let Some(f) = making_room {
            sup.on_merged(
                Arc::clone(&orders[f.0]),
                Order::Relink {
                    leader: id,
                    name: name.clone(),
                    lateral: 0.0,
                    merge_when: None,
                },
            );
        }
        Ok(Worker::new(
            format!("supervisor-{name}"),
            vec![Box::new(sup)],
            link,
            Connector::new(cfg, addr),
        ))
    }

    /// `rover` pulls out to the side and stops (its Supervisor ends with STOP); the rover
    /// behind it re-links to its leader at its next tick and closes the gap.
    pub fn leave(&self, rover: &str) -> Result<Change, RosterError> {
        let id = self.id_of(rover)?;
        let mut st = self.state.lock();
        if id == RoverId::LEADER {
            return Err(RosterError::Leader(rover.to_string()));
        }
        if !st.driven[id.0] {
            return Err(RosterError::NotIn(rover.to_string()));
        }
        if st.orders[id.0].busy() {
            return Err(RosterError::Busy(rover.to_string()));
        }
        let leader = st.follows[id.0].unwrap_or(RoverId::LEADER);
        let children = Self::children(&st, id);
        let behind = match children[..] {
            [] => None,
            [f] if st.orders[f.0].busy() => {
                return Err(RosterError::Busy(self.name(f).to_string()))
            }
            [f] if self.cfg.topology.get(f).slot.is_some() => {
                return Err(RosterError::Slotted(self.name(f).to_string()))
            }
            [f] => Some(f),
            _ => return Err(RosterError::Branch(rover.to_string(), children.len())),
        };
        st.orders[id.0].send(Order::Leave);
        if let Some(f) = behind {
            st.orders[f.0].send(Order::Relink {
                leader,
                name: self.name(leader).to_string(),
                lateral: 0.0,
                merge_when: None,
            });
            st.follows[f.0] = Some(leader);
        }
        st.driven[id.0] = false;
        st.left[id.0] = true;
        st.follows[id.0] = None;
        info!(
            rover,
            leader = self.name(leader),
            relinked = behind.map(|f| self.name(f)),
            "leave: pulling out"
        );
        Ok(Change {
            rover: rover.to_string(),
            leader: self.name(leader).to_string(),
            relinked: behind.map(|f| self.name(f).to_string()),
        })
    }
}

impl std::fmt::Debug for Roster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let st = self.state.lock();
        f.debug_struct("Roster")
            .field("follows", &st.follows)
            .field("driven", &st.driven)
            .finish_non_exhaustive()
    }
}
