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
use crate::band::Band;
use crate::board::SlotWriter;
use crate::config::{Config, RoverId};
use crate::link::Link;
use crate::metrics::{period_on_run_clock_ns, FollowerMetrics, Registry};
use crate::record::Recorder;
use crate::role::Role;
use crate::supervisor::lineup::{Join, Lineup, LineupError};
use crate::supervisor::maneuver::Orders;
use crate::supervisor::{EstopFlag, Retune, Supervisor};

/// Why a join or a leave was refused, or could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RosterError {
    #[error(transparent)]
    Lineup(#[from] LineupError),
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
            RosterError::Lineup(e) => e.status(),
            RosterError::Ended => 409,
            RosterError::NotThreaded => 400,
            RosterError::Connect { .. } | RosterError::Record { .. } => 500,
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
    lineup: Lineup,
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
    /// The run's metrics: a joiner's are added, so that it is reported with the others.
    registry: Arc<Registry>,
    joiners: Sender<Worker>,
    state: Mutex<State>,
}

/// One rover of the convoy as it is now, for whoever shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Place {
    pub rover: String,
    /// Whom it follows in the lineup (`None`: the Leader, a standby rover, one that left).
    pub follows: Option<String>,
    pub part: Part,
}

/// What a rover is in the convoy now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Part {
    Leader,
    /// Driven, in this role (its Supervisor's orders say which).
    Follower(Role),
    /// In the simulator, parked, driven by nobody until it joins.
    Standby,
    Left,
}

impl Roster {
    pub(super) fn new(
        cfg: &Config,
        addrs: Vec<SocketAddr>,
        standby_writers: Vec<SlotWriter>,
        orders: Vec<Arc<Orders>>,
        (estop, retune): (EstopFlag, Arc<Retune>),
        registry: Arc<Registry>,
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
            registry,
            joiners,
            state: Mutex::new(State {
                lineup: Lineup::new(&cfg.topology),
                writers,
                orders,
            }),
        }
    }

    /// Joins the standby rover `rover` at the back of the chain, or behind `after` (the
    /// rover that followed `after` falls back, the joiner comes up in the side lane and
    /// moves over, then that rover re-links to it).
    pub fn join(&self, rover: &str, after: Option<&str>) -> Result<Change, RosterError> {
        let mut st = self.state.lock();
        let plan = st
            .lineup
            .plan_join(rover, after, |r| st.orders[r.0].busy())?;
        let Some(writer) = st.writers[plan.rover.0].take() else {
            return Err(LineupError::Left(rover.to_string()).into());
        };
        let (mut sup, link) = match self.build(plan, writer) {
            Ok(b) => b,
            Err((e, writer)) => {
                st.writers[plan.rover.0] = Some(writer);
                return Err(e);
            }
        };
        let State { lineup, orders, .. } = &mut *st;
        lineup.join(plan, &self.band(), &mut sup, orders);
        let name = lineup.name(plan.rover).to_string();
        let worker = Worker::new(
            format!("supervisor-{name}"),
            vec![Box::new(sup)],
            link,
            Connector::new(&self.cfg, self.addrs[plan.rover.0]),
        );
        self.joiners.send(worker).map_err(|_| RosterError::Ended)?;
        let change = Change {
            rover: name,
            leader: lineup.name(plan.leader).to_string(),
            relinked: plan.making_room.map(|f| lineup.name(f).to_string()),
        };
        info!(
            rover = %change.rover,
            leader = %change.leader,
            making_room = ?change.relinked,
            "join: a Supervisor added"
        );
        Ok(change)
    }

    /// The joiner's Supervisor and its link, or why not (and the slot back).
    #[allow(clippy::result_large_err)]
    fn build(
        &self,
        plan: Join,
        writer: SlotWriter,
    ) -> Result<(Supervisor, Link), (RosterError, SlotWriter)> {
        let cfg = &self.cfg;
        let name = cfg.topology.get(plan.rover).name.clone();
        let link = match Link::connect(
            self.addrs[plan.rover.0],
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
        let recorder = match Recorder::for_config(&self.out_dir, &name, &cfg.records) {
            Ok(r) => r,
            Err(e) => {
                let e = RosterError::Record {
                    rover: name,
                    cause: e.to_string(),
                };
                return Err((e, writer));
            }
        };
        let mut sup = Supervisor::new(cfg, plan.rover, writer, recorder);
        sup.set_obstacles(crate::supervisor::known_obstacles(cfg));
        let metrics = Arc::new(FollowerMetrics::new(
            &name,
            &cfg.topology.get(plan.leader).name,
            period_on_run_clock_ns(cfg),
        ));
        // Shown joining from the start, not following until its first tick says so.
        metrics.on_link(&cfg.topology.get(plan.leader).name, Role::Joining);
        sup.attach_metrics(Arc::clone(&metrics));
        self.registry.add(metrics);
        sup.attach_estop(Arc::clone(&self.estop));
        sup.attach_retune(Arc::clone(&self.retune));
        Ok((sup, link))
    }

    /// `rover` pulls out to the side and stops (its Supervisor ends with STOP); the rover
    /// behind it re-links to its leader at its next tick and closes the gap.
    pub fn leave(&self, rover: &str) -> Result<Change, RosterError> {
        let mut st = self.state.lock();
        let plan = st.lineup.plan_leave(rover, |r| st.orders[r.0].busy())?;
        let State { lineup, orders, .. } = &mut *st;
        lineup.leave(plan, orders);
        let change = Change {
            rover: rover.to_string(),
            leader: lineup.name(plan.leader).to_string(),
            relinked: plan.behind.map(|f| lineup.name(f).to_string()),
        };
        info!(rover, leader = %change.leader, relinked = ?change.relinked, "leave: pulling out");
        Ok(change)
    }
}

impl Roster {
    /// The band the convoy drives to now: the latest `set` or reload, else the config's.
    /// (A join sizes its fall-back and its merge room by it.)
    pub fn band(&self) -> Band {
        self.retune.latest().map_or(self.cfg.band, |(_, band)| band)
    }

    /// Every rover of the topology as the convoy is now, in the topology's order: the
    /// lineup's whom-follows-whom and each driven follower's role.
    pub fn places(&self) -> Vec<Place> {
        let st = self.state.lock();
        let l = &st.lineup;
        l.rovers()
            .map(|id| {
                let part = if id == RoverId::LEADER {
                    Part::Leader
                } else if l.has_left(id) {
                    // Pulling out until its Supervisor has ended.
                    match st.orders[id.0].role() {
                        Role::Left => Part::Left,
                        r => Part::Follower(r),
                    }
                } else if l.driven(id) {
                    Part::Follower(st.orders[id.0].role())
                } else {
                    Part::Standby
                };
                Place {
                    rover: l.name(id).to_string(),
                    follows: l.follows(id).map(|f| l.name(f).to_string()),
                    part,
                }
            })
            .collect()
    }
}

impl std::fmt::Debug for Roster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let st = self.state.lock();
        f.debug_struct("Roster")
            .field("lineup", &st.lineup)
            .finish_non_exhaustive()
    }
}
