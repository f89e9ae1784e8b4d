//! The pose board between hosts, over Eclipse Zenoh: every local writer also publishes its
//! pose on `convoy/<convoy>/pose/<rover>`; poses of remote rovers that a local follower
//! follows are written into their local slots, so a Supervisor reads its leader as it does
//! on one host. Each local rover holds a liveliness token `convoy/<convoy>/alive/<rover>`:
//! when a remote leader's token goes (its host died, or was cut off for one lease), its slot
//! gets a pose stamped before the run, so the follower's watchdog stops the rover at its next tick.
//!
//! - [`record`]: the pose's wire layout. [`time`]: Unix time onto the run clock.
//! - [`intake`]: what is accepted from the network, and the counts of what is not.
//!   [`offset`]: each sender's clock against ours, from its poses' flight times.
//! - [`auth`]: `[zenoh.auth]`, who may connect and publish which rover's pose.
pub mod auth;
pub mod intake;
pub mod offset;
pub mod record;
pub mod time;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use hdrhistogram::Histogram;
use tracing::{info, warn};
use zenoh::Wait;

use crate::board::{Pose, PoseTap, SlotWriter};
use crate::config::zenoh::endpoint_text;
use crate::config::{Config, RoverId};
use crate::daemon::doorbell::Doorbells;
use crate::daemon::BoardNet;
use crate::supervisor::Liveness;
use crate::wire::LogBudget;
use intake::{pose_key, Intake, Rejected, RejectedCounts, Rejection};
use record::PoseRecord;
use time::TimeBase;

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh: cannot open the session: {0}")]
    Open(String),
    #[error("zenoh: cannot declare {what}: {cause}")]
    Declare { what: String, cause: String },
    #[error("zenoh: {0}")]
    Auth(String),
}

/// The key of a rover's liveliness token.
pub fn alive_key(convoy: &str, rover: &str) -> String {
    format!("convoy/{convoy}/alive/{rover}")
}

/// The Zenoh config of `[zenoh]`: multicast scouting off (peers are named, and nothing
/// leaves the listed addresses), the lease and four keep-alives per lease. `convoy bench
/// zenoh` opens its sessions with it too, so that it measures what a convoy sends.
pub fn zenoh_config(cfg: &Config) -> Result<zenoh::Config, NetError> {
    let z = &cfg.zenoh;
    let list = |a: &[std::net::SocketAddr]| {
        serde_json::to_string(&a.iter().map(endpoint_text).collect::<Vec<_>>())
            .unwrap_or_else(|_| "[]".into())
    };
    let mut c = zenoh::Config::default();
    let settings = [
        ("mode", format!("{:?}", z.mode.as_str())),
        ("listen/endpoints", list(&z.listen)),
        ("connect/endpoints", list(&z.connect)),
        // A peer not up yet is retried in the background (Zenoh's default for peers),
        // every 100 ms at first rather than every second, so hosts meet soon.
        (
            "connect/retry",
            r#"{"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}"#.into(),
        ),
        ("scouting/multicast/enabled", "false".into()),
        ("transport/link/tx/lease", z.lease.as_millis().to_string()),
        ("transport/link/tx/keep_alive", "4".into()),
    ];
    let auth = match &z.auth {
        Some(a) => auth::settings(&z.convoy, a)?,
        None => Vec::new(),
    };
    for (key, value) in settings.into_iter().chain(auth) {
        c.insert_json5(key, &value).map_err(|e| {
            // The password is in no message of ours, nor in zenoh's words about it.
            NetError::Open(if key == auth::SECRET_KEY {
                format!("{key}: zenoh refused the user and password of [zenoh.auth]")
            } else {
                format!("{key} = {value}: {e}")
            })
        })?;
    }
    Ok(c)
}

/// One remote slot this host writes from the network.
struct Inbox {
    writer: SlotWriter,
    last: Option<PoseRecord>,
    /// `last`'s stamp as this host's run clock counts it (0: none yet).
    last_sampled_ns: u64,
    /// Its liveliness token is gone: late poses are dropped until it comes back.
    gone: bool,
    /// Publish (sender's clock) to board write (ours), µs: meaningful where the clocks
    /// agree (hosts on one kernel, or PTP).
    latency_us: Histogram<u64>,
}

/// State the Zenoh callbacks share.
struct Shared {
    names: Vec<String>,
    intake: Intake,
    time: TimeBase,
    /// One per slot, `Some` for the remote slots a local follower reads; set by `feed`
    /// (samples before it are dropped: the run has not started).
    inboxes: OnceLock<Vec<Option<Mutex<Inbox>>>>,
    bells: OnceLock<Arc<Doorbells>>,
    rejected: Rejected,
    /// Refusals are logged at most a few per second: a flood must not fill the disk.
    log_budget: Mutex<LogBudget>,
    /// Per rover of the topology: its liveliness token is not known to be gone (true
    /// until a token seen vanishes, so that a host still connecting stops nobody).
    alive: Vec<AtomicBool>,
}

impl Liveness for Shared {
    fn alive(&self, id: RoverId) -> bool {
        self.alive
            .get(id.0)
            .is_some_and(|a| a.load(Ordering::SeqCst))
    }
}

impl Shared {
    fn ring(&self, id: RoverId) {
        if let Some(b) = self.bells.get() {
            b.ring(id);
        }
    }

    fn pose_arrived(&self, key: &str, payload: &[u8]) {
        let arrival = self.time.now_unix_ns();
        let accepted = match self.intake.judge(key, payload, arrival) {
            Ok(Some(a)) => a,
            Ok(None) => return,
            Err(r) => return self.refuse(key, &r),
        };
        let Some(Some(inbox)) = self.inboxes.get().and_then(|v| v.get(accepted.id.0)) else {
            return;
        };
        let mut inbox = inbox.lock().unwrap_or_else(|p| p.into_inner());
        if inbox.gone {
            return;
        }
        // Judged on the corrected stamp (at most its arrival): a sender's raw stamp far in
        // the future would otherwise make every later pose of it look outdated.
        if inbox.last_sampled_ns > accepted.sampled_ns {
            drop(inbox);
            return self.refuse(key, &Rejection::Outdated);
        }
        inbox
            .writer
            .publish(accepted.record.pose(accepted.sampled_ns));
        inbox.last = Some(accepted.record);
        inbox.last_sampled_ns = accepted.sampled_ns;
        let written = self.time.now_unix_ns();
        let latency = written.saturating_sub(accepted.record.published_unix_ns) / 1000;
        let _ = inbox.latency_us.record(latency.max(1));
        drop(inbox);
        self.ring(accepted.id);
    }

    fn refuse(&self, key: &str, r: &Rejection) {
        self.rejected.count(r);
        let mut budget = self.log_budget.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(left_out) = budget.admit(Instant::now()) {
            warn!(key, reason = %r, left_out, "pose refused");
        }
    }

    /// A token appeared (`alive`) or vanished.
    fn liveliness(&self, key: &str, alive: bool) {
        let Some(name) = key.rsplit('/').next() else {
            return;
        };
        let Some(i) = self.names.iter().position(|n| n == name) else {
            return;
        };
        if let Some(a) = self.alive.get(i) {
            a.store(alive, Ordering::SeqCst);
        }
        let Some(Some(inbox)) = self.inboxes.get().and_then(|v| v.get(i)) else {
            return;
        };
        let mut inbox = inbox.lock().unwrap_or_else(|p| p.into_inner());
        if inbox.gone != alive {
            return;
        }
        inbox.gone = !alive;
        if alive {
            info!(
                rover = name,
                "leader's liveliness token is back: its poses are taken again"
            );
            return;
        }
        warn!(
            rover = name,
            "leader's liveliness token vanished: its followers here stop"
        );
        // Stamped before the run: the next tick's watchdog sees a stale leader and stops.
        let last = inbox.last.map_or(Pose::default(), |l| l.pose(0));
        inbox.writer.publish(Pose {
            sampled_ns: 0,
            ..last
        });
        drop(inbox);
        self.ring(RoverId(i));
    }
}

/// Sends one local rover's poses.
struct RoverTap {
    publisher: zenoh::pubsub::Publisher<'static>,
    time: TimeBase,
    log_budget: Mutex<LogBudget>,
}

impl PoseTap for RoverTap {
    fn published(&self, _: RoverId, pose: &Pose) {
        let sampled = self.time.unix_of_run_ns(pose.sampled_ns);
        let bytes = PoseRecord::of(pose, sampled, self.time.now_unix_ns()).encode();
        if let Err(e) = self.publisher.put(bytes.to_vec()).wait() {
            let mut budget = self.log_budget.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(left_out) = budget.admit(Instant::now()) {
                warn!(key = %self.publisher.key_expr(), error = %e, left_out, "cannot publish the pose");
            }
        }
    }
}

/// Latency of one remote rover's poses, publish to board write.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyRow {
    pub rover: String,
    pub poses: u64,
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
}

/// What the network did in a run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NetReport {
    pub latency: Vec<LatencyRow>,
    pub rejected: RejectedCounts,
}

impl NetReport {
    /// One line per remote rover, then the refusals.
    pub fn table(&self) -> String {
        let mut s = String::new();
        for r in &self.latency {
            s.push_str(&format!(
                "pose latency {}: {} poses, p50 {} us, p99 {} us, max {} us\n",
                r.rover, r.poses, r.p50_us, r.p99_us, r.max_us
            ));
        }
        let c = self.rejected;
        s.push_str(&format!(
            "poses refused: {} (undecodable {}, future {}, unknown rover {}, local rover {}, outdated {})\n",
            c.total(), c.undecodable, c.future, c.unknown_rover, c.local_rover, c.outdated
        ));
        s
    }
}

/// This host's Zenoh session and what it declared.
pub struct NetBoard {
    /// Dropping it closes the session: the tokens vanish at once for the other hosts.
    _session: zenoh::Session,
    shared: Arc<Shared>,
    taps: HashMap<RoverId, Arc<RoverTap>>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

fn declare<T>(what: &str, r: zenoh::Result<T>) -> Result<T, NetError> {
    r.map_err(|e| NetError::Declare {
        what: what.to_string(),
        cause: e.to_string(),
    })
}

impl NetBoard {
    /// Opens the session of `[zenoh]`, declares a publisher and a liveliness token per
    /// local rover. Poses are taken in once [`BoardNet::feed`] hands over the remote slots.
    pub fn open(cfg: &Config, local: &[RoverId], time: TimeBase) -> Result<Self, NetError> {
        let z = &cfg.zenoh;
        if let Some(a) = z
            .listen
            .iter()
            .chain(&z.connect)
            .find(|a| !a.ip().is_loopback())
        {
            if z.auth.is_none() {
                warn!(endpoint = %a, "zenoh reaches beyond loopback without [zenoh.auth]: anyone who reaches it can publish poses");
            }
        }
        if let Some(a) = &z.auth {
            info!(user = %a.user, dictionary = %a.dictionary.display(), "zenoh: user/password authentication and access control on");
        }
        let session = zenoh::open(zenoh_config(cfg)?)
            .wait()
            .map_err(|e| NetError::Open(e.to_string()))?;
        let names: Vec<String> = cfg.topology.rovers.iter().map(|r| r.name.clone()).collect();
        let mut taps = HashMap::new();
        let mut tokens = Vec::new();
        for &id in local {
            let name = &names[id.0];
            let key = pose_key(&z.convoy, name);
            let publisher = declare(
                &format!("the publisher of {key}"),
                session
                    .declare_publisher(key.clone())
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .priority(zenoh::qos::Priority::RealTime)
                    // No batching: a pose goes out at once, not with the next one.
                    .express(true)
                    .wait(),
            )?;
            taps.insert(
                id,
                Arc::new(RoverTap {
                    publisher,
                    time,
                    log_budget: Mutex::new(LogBudget::default()),
                }),
            );
            let alive = alive_key(&z.convoy, name);
            tokens.push(declare(
                &format!("the liveliness token {alive}"),
                session.liveliness().declare_token(alive.clone()).wait(),
            )?);
        }
        info!(zid = %session.zid(), mode = z.mode.as_str(), listen = ?z.listen, connect = ?z.connect, "zenoh session open");
        let intake = Intake::new(cfg, local, time);
        let shared = Arc::new(Shared {
            names,
            intake,
            time,
            inboxes: OnceLock::new(),
            bells: OnceLock::new(),
            rejected: Rejected::default(),
            log_budget: Mutex::new(LogBudget::default()),
            alive: (0..cfg.topology.rovers.len())
                .map(|_| AtomicBool::new(true))
                .collect(),
        });
        let subscribers = subscribe(&session, &z.convoy, &shared)?;
        Ok(Self {
            _session: session,
            shared,
            taps,
            _tokens: tokens,
            _subscribers: subscribers,
        })
    }

    /// The latency of every remote rover's poses and the refusals, so far.
    pub fn report(&self) -> NetReport {
        let inboxes = self.shared.inboxes.get().map_or(&[][..], |v| v.as_slice());
        let latency = inboxes
            .iter()
            .enumerate()
            .filter_map(|(i, inbox)| {
                let inbox = inbox.as_ref()?.lock().unwrap_or_else(|p| p.into_inner());
                let h = &inbox.latency_us;
                Some(LatencyRow {
                    rover: self.shared.names[i].clone(),
                    poses: h.len(),
                    p50_us: h.value_at_quantile(0.5),
                    p99_us: h.value_at_quantile(0.99),
                    max_us: h.max(),
                })
            })
            .collect();
        NetReport {
            latency,
            rejected: self.shared.rejected.counts(),
        }
    }
}

/// The subscribers of poses and liveliness tokens; both only act once `feed` has run.
fn subscribe(
    session: &zenoh::Session,
    convoy: &str,
    shared: &Arc<Shared>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, NetError> {
    let poses = format!("convoy/{convoy}/pose/*");
    let s = Arc::clone(shared);
    let pose_sub = declare(
        &format!("the subscriber of {poses}"),
        session
            .declare_subscriber(poses.clone())
            // This host's own poses are on its board already.
            .allowed_origin(zenoh::sample::Locality::Remote)
            .callback(move |sample| {
                s.pose_arrived(sample.key_expr().as_str(), &sample.payload().to_bytes())
            })
            .wait(),
    )?;
    let alive = alive_key(convoy, "*");
    let s = Arc::clone(shared);
    let alive_sub = declare(
        &format!("the liveliness subscriber of {alive}"),
        session
            .liveliness()
            .declare_subscriber(alive.clone())
            .history(true)
            .callback(move |sample| {
                let up = sample.kind() == zenoh::sample::SampleKind::Put;
                s.liveliness(sample.key_expr().as_str(), up)
            })
            .wait(),
    )?;
    Ok(vec![pose_sub, alive_sub])
}

impl BoardNet for NetBoard {
    fn tap(&self, id: RoverId) -> Arc<dyn PoseTap> {
        match self.taps.get(&id) {
            Some(t) => Arc::clone(t) as Arc<dyn PoseTap>,
            // `open` declared a tap for every local rover; any other publishes nothing.
            None => Arc::new(NoTap),
        }
    }

    fn liveness(&self) -> Option<Arc<dyn Liveness>> {
        Some(Arc::clone(&self.shared) as Arc<dyn Liveness>)
    }

    fn feed(&self, remote: Vec<SlotWriter>, bells: Arc<Doorbells>) {
        let n = self.shared.names.len();
        let mut inboxes: Vec<Option<Mutex<Inbox>>> = (0..n).map(|_| None).collect();
        for writer in remote {
            let id = writer.id();
            if !self.shared.intake.wanted(id) {
                continue;
            }
            // 1 µs to 60 s, 3 significant figures: constant memory whatever the run's length.
            let Ok(latency_us) = Histogram::new_with_bounds(1, 60_000_000, 3) else {
                continue;
            };
            if let Some(slot) = inboxes.get_mut(id.0) {
                *slot = Some(Mutex::new(Inbox {
                    writer,
                    last: None,
                    last_sampled_ns: 0,
                    gone: false,
                    latency_us,
                }));
            }
        }
        let _ = self.shared.bells.set(bells);
        let _ = self.shared.inboxes.set(inboxes);
    }
}

/// Publishes nothing.
struct NoTap;

impl PoseTap for NoTap {
    fn published(&self, _: RoverId, _: &Pose) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::Board;
    use std::time::Duration;

    /// Two hosts on loopback: `a` drives the Leader, `b` its follower Rover.
    fn pair(tag: &str) -> (Config, Config) {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .unwrap();
        let a = format!("[convoy]\nfollowers = 1\n[zenoh]\nconvoy = \"{tag}\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\n");
        let b = format!("[convoy]\nfollowers = 1\n[zenoh]\nconvoy = \"{tag}\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\n");
        (
            crate::config::parse(&a, "a.toml").unwrap(),
            crate::config::parse(&b, "b.toml").unwrap(),
        )
    }

    fn wait_for(what: &str, within: Duration, mut ok: impl FnMut() -> bool) -> Duration {
        let start = Instant::now();
        while !ok() {
            assert!(start.elapsed() < within, "{what}: not within {within:?}");
            std::thread::sleep(Duration::from_millis(5));
        }
        start.elapsed()
    }

    #[test]
    fn a_remote_pose_reaches_the_board_and_a_vanished_leader_stops_its_follower() {
        let (ca, cb) = pair(&format!("unit{}", std::process::id()));
        let time = TimeBase::aligned(Duration::from_millis(100), Duration::ZERO);
        let a = NetBoard::open(&ca, &[RoverId::LEADER], time).unwrap();
        let b = NetBoard::open(&cb, &[RoverId(1)], time).unwrap();
        let (board_a, mut wa) = Board::new(2);
        let leader = wa.remove(0).with_tap(a.tap(RoverId::LEADER));
        let (board_b, mut wb) = Board::new(2);
        b.feed(vec![wb.remove(0)], Arc::new(Doorbells::new(2)));
        let mut leader = leader;
        let mut k = 0u64;
        wait_for("the first pose", Duration::from_secs(10), || {
            k += 1;
            let now = time.run_ns_of_unix(time.now_unix_ns());
            leader.publish(Pose {
                x: k as f64,
                sampled_ns: now,
                ..Pose::default()
            });
            board_b
                .read(RoverId::LEADER)
                .is_some_and(|p| p.sampled_ns > 0)
        });
        let got = board_b.read(RoverId::LEADER).unwrap();
        assert_eq!(board_a.read(RoverId::LEADER).map(|p| p.x), Some(k as f64));
        assert!(got.x >= 1.0 && got.x <= k as f64, "{got:?}");
        let report = b.report();
        assert_eq!(report.latency.len(), 1);
        assert!(report.latency[0].poses >= 1);
        assert_eq!(report.rejected.total(), 0);
        // What does not decode, or names no rover of the topology, never reaches the board.
        let tag = &ca.zenoh.convoy;
        a._session
            .put(pose_key(tag, "Leader"), b"junk".to_vec())
            .wait()
            .unwrap();
        let far = Pose {
            x: -999.0,
            ..Pose::default()
        };
        let rogue = PoseRecord::of(&far, time.now_unix_ns(), time.now_unix_ns());
        let rogue = rogue.encode().to_vec();
        a._session
            .put(pose_key(tag, "Mallory"), rogue.clone())
            .wait()
            .unwrap();
        a._session
            .put(pose_key(tag, "Rover"), rogue)
            .wait()
            .unwrap();
        wait_for("the refusals", Duration::from_secs(5), || {
            b.report().rejected.total() == 3
        });
        let r = b.report().rejected;
        assert_eq!((r.undecodable, r.unknown_rover, r.local_rover), (1, 1, 1));
        for id in [RoverId::LEADER, RoverId(1)] {
            assert!(board_b.read(id).is_none_or(|p| p.x >= 1.0), "{id:?}");
        }
        // The Leader's host goes: within a second its follower's slot says "stale".
        drop(leader);
        drop(a);
        let took = wait_for("the vanished token", Duration::from_secs(1), || {
            board_b
                .read(RoverId::LEADER)
                .is_some_and(|p| p.sampled_ns == 0)
        });
        eprintln!("leader gone, known after {took:?}");
    }
}
