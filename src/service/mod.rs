//! `convoy serve`'s convoys: every running convoy by name, each a [`daemon::run_latched`] on
//! its own thread with its stop flag and e-stop latch, and the operations the control API
//! offers on them (start, stop, list, status, set, estop, release), with the dead man's
//! switch.
//!
//! - [`api`]: the routes, a pure function of a request (what the fuzz tests feed).
//! - [`reload`]: a SIGHUP's topology, diffed against the running lineup as join and leave.
//! - [`set`]: `ctl set`'s pairs, validated as the config file validates them.
//! - [`metrics`]: the service's `/metrics` and `/status`, every series with a `convoy` label.
//! - [`http`]: the listeners (a unix socket, a loopback TCP address with a bearer token).
//! - [`client`]: the small HTTP client `convoy ctl` talks to them with.
//! - [`live`]: the live view, `/live` and its server-sent events, on both listeners.
//! - [`shown`]: what a convoy is now (lineup, roles, band), as every view shows it.
//! - [`fleet`]: `convoy bench fleet`, many convoys in one service against one alone.
pub mod api;
pub mod client;
pub mod fleet;
pub mod http;
pub mod live;
pub mod metrics;
pub mod reload;
pub mod set;
pub mod shown;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use serde::{Deserialize, Serialize};
use tracing::{error, info, warn};

use crate::config::{self, Config, ConfigError};
use crate::daemon::{self, Controls, DaemonError, RunReport};
use crate::metrics::{exposition, Registry};
use crate::record::SummaryRow;

/// How long `start` waits for a convoy's simulator, links and first sample before it
/// answers (a convoy that fails in that time is refused with its error).
const START_WAIT: Duration = Duration::from_secs(15);

/// Why the service refused an operation; each names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("no convoy named {0:?} (see `convoy ctl list`)")]
    Unknown(String),
    #[error("a convoy named {0:?} is already running; stop it or give another --name")]
    Taken(String),
    #[error("bad convoy name {0:?}: use 1 to 64 letters, digits, '-' or '_'")]
    BadName(String),
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A refused `set`, as `NAME: KEY = VALUE: why` (the config's own wording).
    #[error("{0}")]
    Set(String),
    #[error("convoy {name:?} could not start: {cause}")]
    Start { name: String, cause: String },
    #[error("cannot start the thread of convoy {name:?}: {cause}")]
    Thread { name: String, cause: std::io::Error },
    #[error("convoy {convoy:?}: {cause}")]
    Roster {
        convoy: String,
        cause: crate::daemon::roster::RosterError,
    },
    /// A reload refused as a whole: `cause` names the rover and what join and leave cannot do.
    #[error("convoy {convoy:?}: {cause}")]
    Reload { convoy: String, cause: String },
    #[error("cannot create the output directory {path}: {cause}")]
    Out {
        path: PathBuf,
        cause: std::io::Error,
    },
}

impl ServiceError {
    /// The HTTP status the API answers it with: the caller's mistake (4xx) or ours (500).
    pub fn status(&self) -> u16 {
        match self {
            ServiceError::Unknown(_) => 404,
            ServiceError::Taken(_) => 409,
            ServiceError::BadName(_)
            | ServiceError::Config(_)
            | ServiceError::Set(_)
            | ServiceError::Start { .. }
            | ServiceError::Reload { .. } => 400,
            ServiceError::Roster { cause, .. } => cause.status(),
            ServiceError::Thread { .. } | ServiceError::Out { .. } => 500,
        }
    }
}

/// One running convoy.
struct Convoy {
    config_path: PathBuf,
    /// The config it started with (and the law `set` and a reload gave it): what `set`
    /// validates against. What it shows (who follows whom, the band) is read from the run
    /// itself ([`shown`]), never from here: a join or a leave does not change it.
    cfg: Config,
    /// The config file's table as it runs (with every `set` applied), which `set`
    /// validates its pairs against; its `[[rover]]` list is the start's, never shown.
    table: toml::Table,
    shutdown: Arc<AtomicBool>,
    controls: Controls,
    /// Set by the convoy's thread once its Supervisors have their metrics.
    registry: Arc<OnceLock<Arc<Registry>>>,
    thread: Option<JoinHandle<Result<RunReport, DaemonError>>>,
    /// Why it ended by itself (a lost lockstep simulator, a failed record), once it has.
    ended: Option<String>,
}

impl Convoy {
    /// Collects the thread's result if it ended by itself.
    fn reap(&mut self) {
        if !self.thread.as_ref().is_some_and(|t| t.is_finished()) {
            return;
        }
        self.ended = Some(match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Ok(_))) => "ended".to_string(),
            Some(Ok(Err(e))) => format!("failed: {e:#}"),
            Some(Err(_)) | None => "failed: its thread panicked".to_string(),
        });
    }

    /// The state's kind, one of [`STATES`] (the metrics' state set).
    fn state_kind(&self) -> &'static str {
        match (&self.ended, self.registry.get()) {
            (Some(why), _) if why.starts_with("failed") => "failed",
            (Some(_), _) => "ended",
            (None, Some(_)) => "running",
            (None, None) => "starting",
        }
    }

    fn state(&self) -> String {
        match (&self.ended, self.registry.get()) {
            (Some(why), _) => why.clone(),
            (None, Some(_)) => "running".to_string(),
            (None, None) => "starting".to_string(),
        }
    }
}

/// What a convoy can be in, as `/metrics` names it.
pub const STATES: [&str; 4] = ["starting", "running", "ended", "failed"];

/// A convoy as `list` shows it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConvoyInfo {
    pub name: String,
    pub config: PathBuf,
    pub state: String,
    pub estop: bool,
    pub followers: usize,
    pub law: String,
    pub out: PathBuf,
}

/// A convoy's `status`: what `list` says and the live figures of every follower.
#[derive(Serialize)]
pub struct ConvoyStatus {
    #[serde(flatten)]
    pub info: ConvoyInfo,
    /// The band it drives to now (`set` and a reload change it).
    pub band: BandShown,
    /// Every rover now, in the topology's order: whom it follows and its role (`leader`,
    /// `standby`, `following`, `joining`, `making_room`, `relinked`, `leaving`, `left`).
    pub lineup: Vec<shown::LineupEntry>,
    /// As the metrics endpoint's `/status`, with every follower driven so far (joiners,
    /// and those that left, `role` = `left`); absent while starting.
    pub live: Option<exposition::Status>,
}

/// A band as `/status` shows it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BandShown {
    pub too_close: f64,
    pub too_far: f64,
}

/// What a reload did: the convoys it applied to, and those it could not change (each
/// with why), left as they ran.
#[derive(Debug, Default)]
pub struct Reloaded {
    pub applied: Vec<String>,
    pub failed: Vec<(String, String)>,
}

/// What `stop` hands back: the run's summary rows.
#[derive(Debug, Serialize)]
pub struct Stopped {
    pub name: String,
    pub state: String,
    pub sim_seconds: Option<f64>,
    pub followers: Vec<SummaryRow>,
}

/// Every convoy of one `convoy serve`.
pub struct Service {
    convoys: Mutex<BTreeMap<String, Convoy>>,
    /// Each convoy's records go to `out_root/NAME`.
    out_root: PathBuf,
    /// When an operator client last called the API, for the dead man's switch.
    last_call: Mutex<Instant>,
    deadman: Option<Duration>,
    /// The switch tripped in the current silence (it latches once per silence).
    deadman_tripped: AtomicBool,
}

impl Service {
    pub fn new(out_root: PathBuf, deadman: Option<Duration>) -> Self {
        Self {
            convoys: Mutex::new(BTreeMap::new()),
            out_root,
            last_call: Mutex::new(Instant::now()),
            deadman,
            deadman_tripped: AtomicBool::new(false),
        }
    }

    /// An operator client called the API.
    pub fn touch(&self) {
        *self.last_call.lock() = Instant::now();
        self.deadman_tripped.store(false, Ordering::SeqCst);
    }

    /// The dead man's switch: when no operator called for `[daemon] deadman_ms`, every
    /// convoy is latched stopped (once per silence; `release` undoes it). Called often.
    pub fn check_deadman(&self) {
        let Some(limit) = self.deadman else { return };
        let silent = self.last_call.lock().elapsed();
        if silent > limit && !self.deadman_tripped.swap(true, Ordering::SeqCst) {
            let latched = self.estop(None).unwrap_or_default();
            warn!(silent_ms = silent.as_millis() as u64, convoys = ?latched, "dead man's switch: no operator called the API in time; every rover stopped (latched until release)");
        }
    }

    /// Starts the convoy of the config file at `path` as `name` (default: the file's
    /// stem), and returns once it drives or has failed to start.
    pub fn start(&self, path: &Path, name: Option<&str>) -> Result<ConvoyInfo, ServiceError> {
        let name = match name {
            Some(n) => n.to_string(),
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default(),
        };
        if !valid_name(&name) {
            return Err(ServiceError::BadName(name));
        }
        if self.convoys.lock().contains_key(&name) {
            return Err(ServiceError::Taken(name));
        }
        // Read once: the table `set` works on is the text the config was validated from.
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read {
            path: shown.clone(),
            cause,
        })?;
        let mut cfg = config::parse(&text, &shown)?;
        let table: toml::Table = text.parse().unwrap_or_default();
        // A served convoy runs until it is stopped, into its own directory; its endpoint is
        // the service's API (two convoys on one metrics address could not both bind it).
        cfg.run.duration_s = None;
        cfg.run.out = self.out_root.join(&name);
        cfg.daemon.metrics_addr = None;
        std::fs::create_dir_all(cfg.run.out.join("records")).map_err(|cause| {
            ServiceError::Out {
                path: cfg.run.out.clone(),
                cause,
            }
        })?;
        let shutdown = Arc::new(AtomicBool::new(false));
        let controls = Controls::default();
        let registry: Arc<OnceLock<Arc<Registry>>> = Arc::default();
        let thread = {
            let (cfg, shutdown, controls, registry) = (
                cfg.clone(),
                Arc::clone(&shutdown),
                controls.clone(),
                Arc::clone(&registry),
            );
            crate::thread::spawn_named(format!("convoy-{name}"), move || {
                daemon::run_latched(&cfg, shutdown, Some(controls), |r| {
                    let _ = registry.set(Arc::clone(r));
                })
            })
            .map_err(|cause| ServiceError::Thread {
                name: name.clone(),
                cause,
            })?
        };
        let mut convoy = Convoy {
            config_path: path.to_path_buf(),
            cfg,
            table,
            shutdown,
            controls,
            registry,
            thread: Some(thread),
            ended: None,
        };
        // Wait until every follower has been commanded once (it drives), or the convoy
        // failed (no simulator there, a port taken): a start that cannot work is refused
        // with its reason rather than listed as running.
        let deadline = Instant::now() + START_WAIT;
        let driving = |c: &Convoy| {
            c.registry
                .get()
                .is_some_and(|r| r.followers.iter().all(|f| f.snapshot().commands > 0))
        };
        while !driving(&convoy) && Instant::now() < deadline {
            convoy.reap();
            if convoy.ended.is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        convoy.reap();
        if let Some(why) = convoy.ended {
            return Err(ServiceError::Start {
                name,
                cause: why.trim_start_matches("failed: ").to_string(),
            });
        }
        let info = info_of(&name, &convoy);
        info!(convoy = %name, config = %path.display(), followers = info.followers, "convoy started");
        let mut convoys = self.convoys.lock();
        if convoys.contains_key(&name) {
            // Another start of the same name won the race while this one came up.
            convoy.shutdown.store(true, Ordering::SeqCst);
            drop(convoys);
            if let Some(t) = convoy.thread.take() {
                let _ = t.join();
            }
            return Err(ServiceError::Taken(name));
        }
        convoys.insert(name, convoy);
        Ok(info)
    }

    /// Stops a convoy: every rover gets `setLRPower(0,0)`, the records and summary are
    /// written, and the convoy is forgotten.
    pub fn stop(&self, name: &str) -> Result<Stopped, ServiceError> {
        let mut convoy = self
            .convoys
            .lock()
            .remove(name)
            .ok_or_else(|| ServiceError::Unknown(name.to_string()))?;
        convoy.shutdown.store(true, Ordering::SeqCst);
        let result = convoy.thread.take().map(JoinHandle::join);
        let (state, report) = match result {
            Some(Ok(Ok(r))) => ("stopped".to_string(), Some(r)),
            Some(Ok(Err(e))) => (format!("failed: {e:#}"), None),
            Some(Err(_)) => ("failed: its thread panicked".to_string(), None),
            None => (convoy.ended.clone().unwrap_or_default(), None),
        };
        info!(convoy = name, %state, "convoy stopped");
        Ok(Stopped {
            name: name.to_string(),
            state,
            sim_seconds: report.as_ref().map(|r| r.sim_seconds),
            followers: report.map(|r| r.rows).unwrap_or_default(),
        })
    }

    pub fn list(&self) -> Vec<ConvoyInfo> {
        let mut convoys = self.convoys.lock();
        convoys
            .iter_mut()
            .map(|(name, c)| {
                c.reap();
                info_of(name, c)
            })
            .collect()
    }

    pub fn status(&self, name: &str) -> Result<ConvoyStatus, ServiceError> {
        let mut convoys = self.convoys.lock();
        let c = convoys
            .get_mut(name)
            .ok_or_else(|| ServiceError::Unknown(name.to_string()))?;
        c.reap();
        let lineup = c.lineup_now();
        let band = c.band_now();
        let live = c.registry.get().map(|r| {
            let mut s = exposition::status(r);
            // Whom it follows and its role as the orders give them now (the Supervisor's
            // own figures follow at its next tick).
            for f in &mut s.followers {
                if let Some(r) = lineup.iter().find(|r| r.rover == f.rover) {
                    f.role = r.role;
                    if let Some(l) = &r.leader {
                        f.leader.clone_from(l);
                    }
                }
            }
            s
        });
        Ok(ConvoyStatus {
            info: info_of(name, c),
            band: BandShown {
                too_close: band.too_close,
                too_far: band.too_far,
            },
            lineup: lineup.iter().map(shown::RoverShown::entry).collect(),
            live,
        })
    }

    /// Latches one convoy (or all) stopped; returns the names latched.
    pub fn estop(&self, name: Option<&str>) -> Result<Vec<String>, ServiceError> {
        self.set_latch(name, true)
    }

    /// Releases one convoy's latch (or all); their laws start again from a reset.
    pub fn release(&self, name: Option<&str>) -> Result<Vec<String>, ServiceError> {
        self.set_latch(name, false)
    }

    fn set_latch(&self, name: Option<&str>, on: bool) -> Result<Vec<String>, ServiceError> {
        let convoys = self.convoys.lock();
        let chosen: Vec<(&String, &Convoy)> = match name {
            Some(n) => {
                let (k, c) = convoys
                    .get_key_value(n)
                    .ok_or_else(|| ServiceError::Unknown(n.to_string()))?;
                vec![(k, c)]
            }
            None => convoys.iter().collect(),
        };
        for (n, c) in &chosen {
            c.controls.estop.store(on, Ordering::SeqCst);
            if on {
                warn!(convoy = %n, "e-stop: every rover stopped, latched until release");
            } else {
                info!(convoy = %n, "e-stop released");
            }
        }
        Ok(chosen.into_iter().map(|(n, _)| n.clone()).collect())
    }

    /// A standby rover of convoy `name` joins at the back, or behind `after`.
    pub fn join(
        &self,
        name: &str,
        rover: &str,
        after: Option<&str>,
    ) -> Result<crate::daemon::roster::Change, ServiceError> {
        self.with_roster(name, |r| r.join(rover, after))
    }

    /// A rover of convoy `name` leaves: it pulls out and stops, the one behind re-links.
    pub fn leave(
        &self,
        name: &str,
        rover: &str,
    ) -> Result<crate::daemon::roster::Change, ServiceError> {
        self.with_roster(name, |r| r.leave(rover))
    }

    fn with_roster<T>(
        &self,
        name: &str,
        f: impl FnOnce(&crate::daemon::roster::Roster) -> Result<T, crate::daemon::roster::RosterError>,
    ) -> Result<T, ServiceError> {
        use crate::daemon::roster::RosterError;
        let roster = {
            let mut convoys = self.convoys.lock();
            let c = convoys
                .get_mut(name)
                .ok_or_else(|| ServiceError::Unknown(name.to_string()))?;
            c.reap();
            if c.ended.is_some() {
                Err(RosterError::Ended)
            } else {
                c.controls
                    .roster
                    .get()
                    .cloned()
                    .ok_or(RosterError::NotThreaded)
            }
        };
        // The convoys' lock is not held while a joiner connects.
        roster
            .and_then(|r| f(&r))
            .map_err(|cause| ServiceError::Roster {
                convoy: name.to_string(),
                cause,
            })
    }

    /// SIGHUP: `cfg` (the file at `path`, read again) applied to every convoy started from
    /// that file. Topology first, through join and leave (the API's own steps, see
    /// [`reload::steps`]), then the gains and band, at once. A change of any convoy that
    /// join and leave cannot make (a new Leader or rover, a re-ordered chain, a busy rover)
    /// refuses the whole reload, every convoy untouched; a convoy whose steps then fail
    /// (a joiner's simulator that does not answer) is left exactly as it was, gains and
    /// all, and named in the answer. A changed period or `[simulator]` is named and left
    /// as it runs (they take a stop and a start). Reload starts and stops no convoy: one
    /// stopped through `ctl stop` stays stopped.
    pub fn reload(&self, path: &Path, cfg: &Config) -> Result<Reloaded, ServiceError> {
        use crate::daemon::roster::RosterError;
        // Plan every convoy before any is changed (the convoys' lock is not held while
        // the joiners connect).
        let mut plans = Vec::new();
        {
            let mut convoys = self.convoys.lock();
            for (name, c) in convoys.iter_mut().filter(|(_, c)| c.config_path == path) {
                c.reap();
                let mut not_applied = Vec::new();
                if cfg.control.period_s != c.cfg.control.period_s {
                    not_applied.push("control.period_ms");
                }
                if cfg.simulator != c.cfg.simulator {
                    not_applied.push("[simulator]");
                }
                if !not_applied.is_empty() {
                    warn!(convoy = %name, keys = ?not_applied, "reload: these changes take a stop and a start; not applied");
                }
                let refused = |cause: String| ServiceError::Reload {
                    convoy: name.clone(),
                    cause,
                };
                let roster = c.controls.roster.get().cloned();
                let steps = match (&roster, c.ended.is_some()) {
                    // An ended convoy drives nothing: only its shown gains change.
                    (_, true) => Vec::new(),
                    (Some(r), false) => reload::steps(&r.lineup(), &c.cfg.topology, &cfg.topology)
                        .map_err(|e| refused(e.to_string()))?,
                    (None, false) if cfg.topology != c.cfg.topology => {
                        return Err(refused(RosterError::NotThreaded.to_string()))
                    }
                    (None, false) => Vec::new(),
                };
                plans.push((name.clone(), roster, steps));
            }
        }
        let mut done = Reloaded::default();
        for (name, roster, steps) in plans {
            if let (Some(r), false) = (&roster, steps.is_empty()) {
                match r.apply(&steps) {
                    Ok(changes) => {
                        for ch in &changes {
                            if ch.joined {
                                info!(convoy = %name, rover = %ch.rover, leader = %ch.leader, making_room = ?ch.relinked, "reload: joined");
                            } else {
                                info!(convoy = %name, rover = %ch.rover, relinked = ?ch.relinked, leader = %ch.leader, "reload: left");
                            }
                        }
                    }
                    Err(e) => {
                        error!(convoy = %name, error = %e, "reload: the topology could not be applied; the convoy runs on unchanged, gains and all");
                        done.failed.push((name, e.to_string()));
                        continue;
                    }
                }
            }
            let mut convoys = self.convoys.lock();
            let Some(c) = convoys.get_mut(&name) else {
                continue; // stopped meanwhile
            };
            c.controls.retune.publish(cfg.control.law, cfg.band);
            c.cfg.control.law = cfg.control.law;
            c.cfg.band = cfg.band;
            // What `set` builds on from now: the file as it is now.
            if let Some(t) = std::fs::read_to_string(path)
                .ok()
                .and_then(|t| t.parse::<toml::Table>().ok())
            {
                c.table = t;
            }
            done.applied.push(name);
        }
        Ok(done)
    }

    /// `ctl set`: new gains of the running law or a new band, validated as the config
    /// file validates them, taken by every Supervisor of the convoy at its next tick (the
    /// Retune path of a reload). Returns the keys set with their values, in full.
    pub fn set(&self, name: &str, args: &[String]) -> Result<Vec<(String, String)>, ServiceError> {
        let mut convoys = self.convoys.lock();
        let c = convoys
            .get_mut(name)
            .ok_or_else(|| ServiceError::Unknown(name.to_string()))?;
        let refused = |e: set::SetError| {
            ServiceError::Set(match e {
                // It names the convoy already, as a file's error names the file.
                set::SetError::Config(_) => e.to_string(),
                _ => format!("{name}: {e}"),
            })
        };
        let pairs = set::pairs(args, c.cfg.control.law.name()).map_err(refused)?;
        let (table, next) = set::apply(&c.table, &c.cfg, &pairs, name).map_err(refused)?;
        c.controls.retune.publish(next.control.law, next.band);
        c.cfg.control.law = next.control.law;
        c.cfg.band = next.band;
        c.table = table;
        let applied: Vec<(String, String)> = pairs.into_iter().map(|p| (p.key, p.text)).collect();
        info!(convoy = name, set = ?applied, "set: taken at the next tick");
        Ok(applied)
    }

    /// Stops every convoy (at SIGINT/SIGTERM): all are told at once, then each is joined.
    pub fn stop_all(&self) {
        let names: Vec<String> = {
            let convoys = self.convoys.lock();
            for c in convoys.values() {
                c.shutdown.store(true, Ordering::SeqCst);
            }
            convoys.keys().cloned().collect()
        };
        for n in names {
            if let Err(e) = self.stop(&n) {
                error!(convoy = %n, error = %e, "cannot stop the convoy");
            }
        }
    }
}

fn info_of(name: &str, c: &Convoy) -> ConvoyInfo {
    ConvoyInfo {
        name: name.to_string(),
        config: c.config_path.clone(),
        state: c.state(),
        estop: c.controls.estop.load(Ordering::SeqCst),
        // Driven now: joiners counted, standby rovers and those that left not.
        followers: c.lineup_now().iter().filter(|r| r.in_convoy()).count(),
        law: c.cfg.control.law.name().to_string(),
        out: c.cfg.run.out.clone(),
    }
}

/// A convoy's name: a path component and a URL segment with nothing to escape.
pub fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// Where `serve` and `ctl` meet by default: `$XDG_RUNTIME_DIR/convoy`, else
/// `/tmp/convoy-UID` (created 0700 by `serve`).
pub fn runtime_dir() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR").filter(|v| !v.is_empty()) {
        Some(d) => PathBuf::from(d).join("convoy"),
        // SAFETY: getuid(2) cannot fail and touches no memory.
        None => PathBuf::from(format!("/tmp/convoy-{}", unsafe { libc::getuid() })),
    }
}

/// The default control socket.
pub fn default_socket() -> PathBuf {
    runtime_dir().join("control.sock")
}

/// The default token file of the TCP listener.
pub fn default_token_file() -> PathBuf {
    runtime_dir().join("token")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_plain() {
        for ok in ["a", "convoy-1", "Pair_2", &"x".repeat(64)] {
            assert!(valid_name(ok), "{ok}");
        }
        for bad in ["", "a/b", "..", "a b", "é", &"x".repeat(65)] {
            assert!(!valid_name(bad), "{bad}");
        }
    }
}
