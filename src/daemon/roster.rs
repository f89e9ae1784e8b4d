//! Who drives and follows whom while a real-time threaded run goes on, and the changes
//! `convoy serve` makes to it: a standby rover joins (a Supervisor on a thread of its own,
//! handed to the scheduler) at the back or behind a given rover, a rover leaves (its
//! Supervisor pulls out, stops and ends; the rover behind re-links to its leader). A set of
//! changes (one from the API, all of a reload's) is taken whole or not at all: planned,
//! its joiners connected with the lock let go, then committed.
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
use crate::supervisor::lineup::{Join, Leave, Lineup, LineupError};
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
    #[error("the lineup changed while a joiner connected (another join or leave came first); nothing was changed: try again")]
    Changed,
}

impl RosterError {
    /// The HTTP status: the caller's mistake (4xx) or ours (500).
    pub fn status(&self) -> u16 {
        match self {
            RosterError::Lineup(e) => e.status(),
            RosterError::Ended | RosterError::Changed => 409,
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
    /// Whether it joined (else it left).
    #[serde(skip)]
    pub joined: bool,
}

/// One change asked of a convoy's lineup: by the API (one at a time) or by a reload (all
/// of a file's changes, taken together or not at all).
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// A standby rover joins at the back, or behind `after`.
    Join {
        rover: String,
        after: Option<String>,
    },
    /// A rover pulls out and stops.
    Leave { rover: String },
}

/// A step found possible on the lineup of its moment.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Planned {
    Join(Join),
    Leave(Leave),
}

struct State {
    lineup: Lineup,
    /// Board slots of standby rovers not yet joined.
    writers: Vec<Option<SlotWriter>>,
    orders: Vec<Arc<Orders>>,
    /// Rovers a join holds while its joiner connects (outside this lock): the joiner, its
    /// leader and the rover making room. No other change may take them meanwhile.
    held: Vec<bool>,
}

impl State {
    /// Plans `steps` one after another, each on the lineup the ones before it leave; a
    /// rover a step before has sent orders to counts as busy, as it will be.
    fn plan(&self, steps: &[Step]) -> Result<Vec<Planned>, LineupError> {
        let mut dry = self.lineup.clone();
        let mut touched = vec![false; self.held.len()];
        let mut plans = Vec::with_capacity(steps.len());
        for step in steps {
            let busy = |r: RoverId| self.orders[r.0].busy() || self.held[r.0] || touched[r.0];
            let planned = match step {
                Step::Join { rover, after } => {
                    let j = dry.plan_join(rover, after.as_deref(), busy)?;
                    if let Some(r) = [Some(j.rover), Some(j.leader)]
                        .into_iter()
                        .flatten()
                        .find(|r| self.held[r.0])
                    {
                        return Err(LineupError::Busy(dry.name(r).to_string()));
                    }
                    dry.record_join(j);
                    Planned::Join(j)
                }
                Step::Leave { rover } => {
                    let l = dry.plan_leave(rover, busy)?;
                    dry.record_leave(l);
                    Planned::Leave(l)
                }
            };
            for r in touched_by(planned) {
                touched[r.0] = true;
            }
            plans.push(planned);
        }
        Ok(plans)
    }
}

/// The rovers a step sends orders to.
fn touched_by(p: Planned) -> impl Iterator<Item = RoverId> {
    let (a, b) = match p {
        Planned::Join(j) => (j.rover, j.making_room),
        Planned::Leave(l) => (l.rover, l.behind),
    };
    std::iter::once(a).chain(b)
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
    /// The rovers the run watches (`[watch]`): a joiner's filter keeps clear of them too.
    watched: Option<crate::supervisor::watcher::Watched>,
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
                held: vec![false; n],
            }),
            watched: None,
        }
    }

    /// The lineup as it is now (what a reload diffs its file against).
    pub fn lineup(&self) -> Lineup {
        self.state.lock().lineup.clone()
    }

    /// Joiners keep clear of the run's watched rovers too.
    pub(super) fn with_watched(
        mut self,
        watched: Option<crate::supervisor::watcher::Watched>,
    ) -> Self {
        self.watched = watched;
        self
    }

    /// The rovers the run watches, for whoever shows them (`None`: it watches none).
    pub fn watched(&self) -> Option<&crate::supervisor::watcher::Watched> {
        self.watched.as_ref()
    }

    /// Joins the standby rover `rover` at the back of the chain, or behind `after` (the
    /// rover that followed `after` falls back, the joiner comes up in the side lane and
    /// moves over, then that rover re-links to it).
    pub fn join(&self, rover: &str, after: Option<&str>) -> Result<Change, RosterError> {
        let step = Step::Join {
            rover: rover.to_string(),
            after: after.map(str::to_string),
        };
        self.one(step)
    }

    /// `rover` pulls out to the side and stops (its Supervisor ends with STOP); the rover
    /// behind it re-links to its leader at its next tick and closes the gap.
    pub fn leave(&self, rover: &str) -> Result<Change, RosterError> {
        self.one(Step::Leave {
            rover: rover.to_string(),
        })
    }

    fn one(&self, step: Step) -> Result<Change, RosterError> {
        let mut changes = self.apply(&[step])?;
        changes.pop().ok_or(RosterError::Ended)
    }

    /// Takes `steps` together or not at all: all are planned (each on the lineup the ones
    /// before leave), every joiner connects to its simulator channel with the lock let go
    /// (the API and the other convoys are not held up by a slow connect), and only when
    /// all connected, and the plans still hold on the lineup as it is then, are all sent.
    /// Any failure leaves the lineup and every Supervisor exactly as they were.
    pub fn apply(&self, steps: &[Step]) -> Result<Vec<Change>, RosterError> {
        // Prepare: plan, and hold the rovers the joins need while they connect.
        let plans = {
            let mut st = self.state.lock();
            let plans = st.plan(steps)?;
            for &r in held_by(&plans).iter() {
                st.held[r.0] = true;
            }
            plans
        };
        let release = |st: &mut State| {
            for r in held_by(&plans) {
                st.held[r.0] = false;
            }
        };
        // Connect, outside the lock.
        let mut links = Vec::new();
        for p in &plans {
            if let Planned::Join(j) = *p {
                match self.connect(j.rover) {
                    Ok(link) => links.push(link),
                    Err(e) => {
                        release(&mut self.state.lock());
                        return Err(e);
                    }
                }
            }
        }
        // Commit, or give everything back.
        let mut st = self.state.lock();
        release(&mut st);
        let again = st.plan(steps)?;
        if again != plans {
            return Err(RosterError::Changed);
        }
        let mut recorders = Vec::new();
        for p in &plans {
            if let Planned::Join(j) = *p {
                let name = &self.cfg.topology.get(j.rover).name;
                let r =
                    Recorder::for_config(&self.out_dir, name, &self.cfg.records).map_err(|e| {
                        RosterError::Record {
                            rover: name.clone(),
                            cause: e.to_string(),
                        }
                    })?;
                recorders.push(r);
            }
        }
        if plans.iter().any(|p| match p {
            Planned::Join(j) => st.writers[j.rover.0].is_none(),
            Planned::Leave(_) => false,
        }) {
            // Only a rover that left gives its slot up, and a plan refuses those.
            return Err(RosterError::Changed);
        }
        let mut links = links.into_iter();
        let mut recorders = recorders.into_iter();
        let mut changes = Vec::with_capacity(plans.len());
        for p in plans {
            let State {
                lineup,
                orders,
                writers,
                ..
            } = &mut *st;
            let change = match p {
                Planned::Join(j) => {
                    let (Some(link), Some(recorder), Some(writer)) =
                        (links.next(), recorders.next(), writers[j.rover.0].take())
                    else {
                        unreachable!("one link, recorder and slot per join, checked above");
                    };
                    let mut sup = self.supervisor(j, writer, recorder);
                    lineup.join(j, &self.band(), &mut sup, orders);
                    let worker = Worker::new(
                        format!("supervisor-{}", lineup.name(j.rover)),
                        vec![Box::new(sup)],
                        link,
                        Connector::new(&self.cfg, self.addrs[j.rover.0]),
                    );
                    self.joiners.send(worker).map_err(|_| RosterError::Ended)?;
                    let change = Change {
                        rover: lineup.name(j.rover).to_string(),
                        leader: lineup.name(j.leader).to_string(),
                        relinked: j.making_room.map(|f| lineup.name(f).to_string()),
                        joined: true,
                    };
                    info!(
                        rover = %change.rover,
                        leader = %change.leader,
                        making_room = ?change.relinked,
                        "join: a Supervisor added"
                    );
                    change
                }
                Planned::Leave(l) => {
                    lineup.leave(l, orders);
                    let change = Change {
                        rover: lineup.name(l.rover).to_string(),
                        leader: lineup.name(l.leader).to_string(),
                        relinked: l.behind.map(|f| lineup.name(f).to_string()),
                        joined: false,
                    };
                    info!(rover = %change.rover, leader = %change.leader, relinked = ?change.relinked, "leave: pulling out");
                    change
                }
            };
            changes.push(change);
        }
        Ok(changes)
    }

    /// The joiner's link to its simulator channel.
    fn connect(&self, rover: RoverId) -> Result<Link, RosterError> {
        let cfg = &self.cfg;
        Link::connect(
            self.addrs[rover.0],
            cfg.daemon.io_timeout,
            cfg.simulator.min_message_gap,
            CONNECT_FOR,
        )
        .map_err(|e| RosterError::Connect {
            rover: cfg.topology.get(rover).name.clone(),
            cause: e.to_string(),
        })
    }

    /// The joiner's Supervisor, on the slot it was parked in.
    fn supervisor(&self, plan: Join, writer: SlotWriter, recorder: Option<Recorder>) -> Supervisor {
        let cfg = &self.cfg;
        let name = &cfg.topology.get(plan.rover).name;
        let mut sup = Supervisor::new(cfg, plan.rover, writer, recorder);
        sup.set_obstacles(crate::supervisor::known_obstacles(cfg));
        let metrics = Arc::new(FollowerMetrics::new(
            name,
            &cfg.topology.get(plan.leader).name,
            period_on_run_clock_ns(cfg),
        ));
        // Shown joining from the start, not following until its first tick says so.
        metrics.on_link(&cfg.topology.get(plan.leader).name, Role::Joining);
        sup.attach_metrics(Arc::clone(&metrics));
        self.registry.add(metrics);
        sup.attach_estop(Arc::clone(&self.estop));
        sup.attach_retune(Arc::clone(&self.retune));
        if let Some(w) = &self.watched {
            sup.attach_watched(w.clone());
        }
        sup
    }
}

/// The rovers the joins of `plans` hold while they connect.
fn held_by(plans: &[Planned]) -> Vec<RoverId> {
    plans
        .iter()
        .filter_map(|p| match *p {
            Planned::Join(j) => Some(
                std::iter::once(j.rover)
                    .chain([j.leader])
                    .chain(j.making_room),
            ),
            Planned::Leave(_) => None,
        })
        .flatten()
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> State {
        let cfg = crate::config::parse(
            "[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"Leader\"\n\
             [[rover]]\nname = \"B\"\nfollows = \"A\"\n[[rover]]\nname = \"S\"\nstandby = true\n\
             [[rover]]\nname = \"T\"\nstandby = true\n",
            "t.toml",
        )
        .unwrap();
        State {
            lineup: Lineup::new(&cfg.topology),
            writers: (0..5).map(|_| None).collect(),
            orders: (0..5).map(|_| Arc::default()).collect(),
            held: vec![false; 5],
        }
    }

    fn join(rover: &str, after: Option<&str>) -> Step {
        Step::Join {
            rover: rover.into(),
            after: after.map(Into::into),
        }
    }

    #[test]
    fn steps_are_planned_each_on_the_lineup_the_ones_before_leave() {
        let st = state();
        let plans = st.plan(&[join("S", None), join("T", None)]).unwrap();
        let leaders: Vec<RoverId> = plans
            .iter()
            .map(|p| match p {
                Planned::Join(j) => j.leader,
                Planned::Leave(l) => l.leader,
            })
            .collect();
        // T goes behind S, the back once S has joined.
        assert_eq!(
            leaders,
            [st.lineup.id_of("B").unwrap(), st.lineup.id_of("S").unwrap()]
        );
        // A rover a step before sent orders to is busy for the next: B re-links to the
        // Leader when A leaves, so B cannot leave in the same breath.
        let leave = |r: &str| Step::Leave { rover: r.into() };
        assert_eq!(
            st.plan(&[leave("A"), leave("B")]),
            Err(LineupError::Busy("B".into()))
        );
    }

    #[test]
    fn rovers_held_by_a_connecting_join_refuse_other_changes() {
        let mut st = state();
        let plans = st.plan(&[join("S", None)]).unwrap();
        for r in held_by(&plans) {
            st.held[r.0] = true;
        }
        // S itself, and B (its leader, the back) are held; the Leader and A are not.
        assert_eq!(
            st.plan(&[join("S", None)]),
            Err(LineupError::Busy("S".into()))
        );
        assert_eq!(
            st.plan(&[join("T", None)]),
            Err(LineupError::Busy("B".into()))
        );
        assert_eq!(
            st.plan(&[Step::Leave { rover: "B".into() }]),
            Err(LineupError::Busy("B".into()))
        );
        assert!(st.plan(&[join("T", Some("Leader"))]).is_ok());
    }
}
