//! The referee: a process of its own that knows nothing of the daemon. It opens its own
//! sockets to the simulator, polls every rover's GPS at a fixed rate of simulated time, and
//! judges the run from outside: band shares per follower, closest approaches, collisions.
//!
//! Beyond the band it works out, from its own samples alone, each follower's time to
//! collision with any rover or rock (velocities from successive GPS fixes; the rocks are the
//! config's, as the simulator draws them) and a slotted follower's distance from its slot on
//! the path its leader was seen to drive. What the daemon's safety filter did (time in
//! avoidance) is not visible from outside; `convoy report` has it from the records.
//!
//! Its window opens when the Leader starts moving (the daemon's `ready`), so it lines up with
//! the daemon's own run clock, and lasts the config's `[run] duration_s` of simulated time.
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tracing::{info, warn};

use crate::band::Band;
use crate::band::Tally;
use crate::config::Config;
use crate::control::{PathHistory, Slot};
use crate::link::{Link, LinkError};
use crate::wire::{Action, Request};

/// What can stop the referee. Causes are in the messages, so `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum RefereeError {
    /// The config or the options ask for what the referee cannot do (exit 2).
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Runtime(String),
    #[error("cannot write {path}: {cause}")]
    Write {
        path: std::path::PathBuf,
        cause: std::io::Error,
    },
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// Two rover centres closer than this have collided.
pub const COLLISION_DISTANCE: f64 = 3.0;
/// Highest polling rate accepted, in Hz of simulated time.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Lowest polling rate, Hz: slower than one poll a minute is a typo.
pub const MIN_RATE_HZ: f64 = 0.01;

#[derive(Debug, Clone)]
pub struct RefereeOptions {
    /// Polls per simulated second.
    pub rate_hz: f64,
    /// Keep every sample (time, every rover's GPS) for `--samples`.
    pub keep_samples: bool,
    /// Longest wall-clock wait for the Leader to start moving.
    pub wait_for_start: Duration,
}

/// One sample: simulated time, then every rover's GPS (x, z) in topology order.
pub type Snapshot = (f64, Vec<(f64, f64)>);

/// Everything the referee tallies; pure, fed one sample of every rover's position at a time.
#[derive(Debug, Clone)]
pub struct Scoreboard {
    names: Vec<String>,
    parent: Vec<Option<usize>>,
    depth: Vec<usize>,
    band: Band,
    tallies: Vec<Tally>,
    /// Per rover: the closest it came to its leader, and when.
    closest_to_leader: Vec<Option<(f64, f64)>>,
    /// (a, b, distance, time).
    closest_pair: Option<(usize, usize, f64, f64)>,
    collisions: BTreeMap<(usize, usize), CollisionRecord>,
    samples: u64,
    first_s: Option<f64>,
    last_s: f64,
    /// Every sample, when asked to keep them.
    kept: Option<Vec<Snapshot>>,
    /// The previous sample, for velocities.
    previous: Option<Snapshot>,
    /// The world's rocks (x, z, radius), as the simulator has them.
    rocks: Vec<(f64, f64, f64)>,
    /// Per follower: samples with a time to collision within each of [`TTC_BINS_S`], and
    /// the samples that had velocities to judge by.
    ttc_samples: Vec<[u64; 3]>,
    judged_samples: Vec<u64>,
    /// Per rover with a slot: the slot and its leader's path as seen, then the sum of
    /// squared slot errors and their count.
    slots: Vec<Option<(Slot, PathHistory)>>,
    slot_error_sq: Vec<(f64, u64)>,
}

/// Time-to-collision bins: samples with a time to collision at most this, s.
pub const TTC_BINS_S: [f64; 3] = [0.5, 1.0, 1.5];

/// Seconds until two discs moving at constant velocity first touch (`reach` apart at their
/// centres), or `None` when they never do; 0 when they already touch. `d` is b - a and `v`
/// is b's velocity minus a's.
pub fn time_to_reach(d: (f64, f64), v: (f64, f64), reach: f64) -> Option<f64> {
    let c = d.0 * d.0 + d.1 * d.1 - reach * reach;
    if c <= 0.0 {
        return Some(0.0);
    }
    let b = d.0 * v.0 + d.1 * v.1;
    let a = v.0 * v.0 + v.1 * v.1;
    if b >= 0.0 || a == 0.0 {
        return None;
    }
    let disc = b * b - a * c;
    (disc >= 0.0).then(|| (-b - disc.sqrt()) / a)
}

#[derive(Debug, Clone, Copy)]
struct CollisionRecord {
    first_at_s: f64,
    min_distance: f64,
    samples: u64,
}

impl Scoreboard {
    pub fn new(cfg: &Config) -> Scoreboard {
        let rovers = &cfg.topology.rovers;
        Scoreboard {
            names: rovers.iter().map(|r| r.name.clone()).collect(),
            parent: rovers.iter().map(|r| r.follows.map(|p| p.0)).collect(),
            depth: rovers.iter().map(|r| cfg.topology.depth(r.id)).collect(),
            band: cfg.band,
            tallies: vec![Tally::default(); rovers.len()],
            closest_to_leader: vec![None; rovers.len()],
            closest_pair: None,
            collisions: BTreeMap::new(),
            samples: 0,
            first_s: None,
            last_s: 0.0,
            kept: None,
            previous: None,
            rocks: crate::sim::scene::obstacles(cfg)
                .iter()
                .map(|c| (c.x, c.z, c.radius))
                .collect(),
            ttc_samples: vec![[0; 3]; rovers.len()],
            judged_samples: vec![0; rovers.len()],
            slots: rovers
                .iter()
                .map(|r| r.slot.map(|s| (s, PathHistory::new(s.behind))))
                .collect(),
            slot_error_sq: vec![(0.0, 0); rovers.len()],
        }
    }

    /// The least time to collision of rover `i` with any other rover or rock, given every
    /// rover's velocity.
    fn least_ttc(&self, i: usize, pos: &[(f64, f64)], vel: &[(f64, f64)]) -> Option<f64> {
        let mut least: Option<f64> = None;
        let mut take = |t: Option<f64>| {
            if let Some(t) = t {
                least = Some(least.map_or(t, |l: f64| l.min(t)));
            }
        };
        for j in (0..pos.len()).filter(|&j| j != i) {
            let d = (pos[j].0 - pos[i].0, pos[j].1 - pos[i].1);
            let v = (vel[j].0 - vel[i].0, vel[j].1 - vel[i].1);
            take(time_to_reach(d, v, COLLISION_DISTANCE));
        }
        for &(x, z, r) in &self.rocks {
            let d = (x - pos[i].0, z - pos[i].1);
            let v = (-vel[i].0, -vel[i].1);
            take(time_to_reach(d, v, r + crate::sim::scene::BODY_RADIUS));
        }
        least
    }

    /// Slot errors and times to collision of one sample.
    fn judge(&mut self, time_s: f64, pos: &[(f64, f64)]) {
        let before = self.previous.take();
        // Velocities from the last sample: none for the first, nor across a gap in time.
        let vel: Option<Vec<(f64, f64)>> = before.as_ref().and_then(|(t0, p0)| {
            let dt = time_s - t0;
            (dt > 1e-6 && p0.len() == pos.len()).then(|| {
                pos.iter()
                    .zip(p0)
                    .map(|(a, b)| ((a.0 - b.0) / dt, (a.1 - b.1) / dt))
                    .collect()
            })
        });
        for i in 0..pos.len() {
            let Some(p) = self.parent[i] else {
                continue;
            };
            if let Some(vel) = &vel {
                self.judged_samples[i] += 1;
                if let Some(t) = self.least_ttc(i, pos, vel) {
                    for (n, bin) in self.ttc_samples[i].iter_mut().zip(TTC_BINS_S) {
                        *n += u64::from(t <= bin);
                    }
                }
            }
            if let Some((slot, path)) = self.slots[i].as_mut() {
                // The leader's heading as seen: its direction of motion since the last sample.
                let heading = before
                    .as_ref()
                    .map(|(_, p0)| (pos[p].0 - p0[p].0, pos[p].1 - p0[p].1))
                    .filter(|d| d.0.hypot(d.1) > 1e-6)
                    .map(|d| d.0.atan2(d.1).to_degrees().rem_euclid(360.0));
                if let Some(h) = heading {
                    path.push(pos[p].0, pos[p].1, h);
                }
                if let Some(point) = slot.locate(path) {
                    let e = point.error_of(pos[i].0, pos[i].1).signed;
                    let acc = &mut self.slot_error_sq[i];
                    acc.0 += e * e;
                    acc.1 += 1;
                }
            }
        }
        self.previous = Some((time_s, pos.to_vec()));
    }

    /// Keeps every sample from now on (see [`Scoreboard::write_samples`]).
    pub fn keep_samples(&mut self) {
        self.kept.get_or_insert_with(Vec::new);
    }

    /// The kept samples as CSV: `time_s` then `<rover>_x,<rover>_z` for every rover.
    pub fn write_samples(&self, path: &std::path::Path) -> Result<(), RefereeError> {
        let err = |e: csv::Error| RefereeError::Write {
            path: path.to_path_buf(),
            cause: e.into(),
        };
        let mut w = csv::Writer::from_path(path).map_err(err)?;
        let mut header = vec!["time_s".to_string()];
        for n in &self.names {
            header.push(format!("{n}_x"));
            header.push(format!("{n}_z"));
        }
        w.write_record(&header).map_err(err)?;
        for (t, pos) in self.kept.iter().flatten() {
            let mut row = vec![format!("{t:.4}")];
            for (x, z) in pos {
                row.push(x.to_string());
                row.push(z.to_string());
            }
            w.write_record(&row).map_err(err)?;
        }
        w.flush().map_err(|cause| RefereeError::Write {
            path: path.to_path_buf(),
            cause,
        })
    }

    /// One sample: every rover's GPS position (in topology order) at simulated time `time_s`.
    pub fn observe(&mut self, time_s: f64, pos: &[(f64, f64)]) {
        if pos.len() != self.names.len() {
            return;
        }
        let dist = |a: usize, b: usize| (pos[a].0 - pos[b].0).hypot(pos[a].1 - pos[b].1);
        for i in 0..pos.len() {
            if let Some(p) = self.parent[i] {
                let d = dist(i, p);
                self.tallies[i].add(self.band.classify(d));
                if self.closest_to_leader[i].is_none_or(|(m, _)| d < m) {
                    self.closest_to_leader[i] = Some((d, time_s));
                }
            }
            for j in i + 1..pos.len() {
                let d = dist(i, j);
                if self.closest_pair.is_none_or(|(_, _, m, _)| d < m) {
                    self.closest_pair = Some((i, j, d, time_s));
                }
                if d < COLLISION_DISTANCE {
                    let c = self.collisions.entry((i, j)).or_insert(CollisionRecord {
                        first_at_s: time_s,
                        min_distance: d,
                        samples: 0,
                    });
                    c.min_distance = c.min_distance.min(d);
                    c.samples += 1;
                }
            }
        }
        self.judge(time_s, pos);
        if let Some(kept) = self.kept.as_mut() {
            kept.push((time_s, pos.to_vec()));
        }
        self.samples += 1;
        self.first_s.get_or_insert(time_s);
        self.last_s = time_s;
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    pub fn verdict(
        &self,
        rate_hz: f64,
        time_scale: f64,
        duration_s: Option<f64>,
        skipped: u64,
    ) -> Verdict {
        let followers = (0..self.names.len())
            .filter_map(|i| {
                let p = self.parent[i]?;
                let t = &self.tallies[i];
                Some(FollowerVerdict {
                    rover: self.names[i].clone(),
                    leader: self.names[p].clone(),
                    depth: self.depth[i],
                    samples: t.ticks(),
                    in_band_pct: t.in_band_pct(),
                    too_far_pct: t.too_far_pct(),
                    too_close_pct: t.too_close_pct(),
                    min_distance_to_leader: self.closest_to_leader[i].map(|(d, _)| d),
                    min_distance_at_s: self.closest_to_leader[i].map(|(_, t)| t),
                    ttc: (self.judged_samples[i] > 0).then(|| {
                        let n = self.judged_samples[i] as f64;
                        let [a, b, c] = self.ttc_samples[i].map(|k| 100.0 * k as f64 / n);
                        TtcShares {
                            le_0_5_s_pct: a,
                            le_1_0_s_pct: b,
                            le_1_5_s_pct: c,
                        }
                    }),
                    slot_error_rms: match self.slot_error_sq[i] {
                        (_, 0) => None,
                        (sq, n) => Some((sq / n as f64).sqrt()),
                    },
                })
            })
            .collect();
        let collisions: Vec<Collision> = self
            .collisions
            .iter()
            .map(|(&(a, b), c)| Collision {
                a: self.names[a].clone(),
                b: self.names[b].clone(),
                first_at_s: c.first_at_s,
                min_distance: c.min_distance,
                samples: c.samples,
            })
            .collect();
        Verdict {
            rate_hz,
            time_scale,
            duration_s,
            observed_s: self.first_s.map_or(0.0, |f| self.last_s - f),
            samples: self.samples,
            skipped,
            too_close: self.band.too_close,
            too_far: self.band.too_far,
            followers,
            closest_pair: self.closest_pair.map(|(a, b, d, t)| ClosestPair {
                a: self.names[a].clone(),
                b: self.names[b].clone(),
                distance: d,
                at_s: t,
            }),
            collision_distance: COLLISION_DISTANCE,
            collision: !collisions.is_empty(),
            collisions,
            contacts: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FollowerVerdict {
    pub rover: String,
    pub leader: String,
    pub depth: usize,
    pub samples: u64,
    pub in_band_pct: f64,
    pub too_far_pct: f64,
    pub too_close_pct: f64,
    pub min_distance_to_leader: Option<f64>,
    pub min_distance_at_s: Option<f64>,
    /// Its samples with a time to collision (with any rover or rock, everything keeping its
    /// velocity) within 0.5, 1.0 and 1.5 s; `None` before two samples.
    pub ttc: Option<TtcShares>,
    /// A slotted follower's RMS distance from its slot on its leader's path as seen.
    pub slot_error_rms: Option<f64>,
}

/// Shares of a follower's samples, %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TtcShares {
    pub le_0_5_s_pct: f64,
    pub le_1_0_s_pct: f64,
    pub le_1_5_s_pct: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosestPair {
    pub a: String,
    pub b: String,
    pub distance: f64,
    pub at_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Collision {
    pub a: String,
    pub b: String,
    pub first_at_s: f64,
    pub min_distance: f64,
    pub samples: u64,
}

/// What the referee saw; times are simulated seconds since the Leader started moving.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    pub rate_hz: f64,
    pub time_scale: f64,
    /// The window asked for; `None`: until a signal.
    pub duration_s: Option<f64>,
    /// From the first sample to the last.
    pub observed_s: f64,
    pub samples: u64,
    /// Polls dropped because a reply did not come in time.
    pub skipped: u64,
    pub too_close: f64,
    pub too_far: f64,
    pub followers: Vec<FollowerVerdict>,
    pub closest_pair: Option<ClosestPair>,
    pub collision_distance: f64,
    pub collision: bool,
    pub collisions: Vec<Collision>,
    /// Contacts between rovers' bodies during the window, per rover, as the simulator
    /// counts them (`contacts()`, our simulator's extension); `None` when it does not.
    pub contacts: Option<Vec<RoverContacts>>,
}

/// One rover's contacts with others, as the simulator counted them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoverContacts {
    pub rover: String,
    pub contacts: u64,
}

impl Verdict {
    /// The printed table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "referee: {} samples over {:.1} s simulated at {} Hz (time scale {}){}\n",
            self.samples,
            self.observed_s,
            self.rate_hz,
            self.time_scale,
            if self.skipped > 0 {
                format!(", {} skipped", self.skipped)
            } else {
                String::new()
            }
        );
        s.push_str(&format!(
            "{:<12} {:<12} {:>8} {:>8} {:>9} {:>7} {:>8}\n",
            "follower", "leader", "in band", "too far", "too close", "samples", "min dist"
        ));
        for f in &self.followers {
            s.push_str(&format!(
                "{:<12} {:<12} {:>7.1}% {:>7.1}% {:>8.1}% {:>7} {:>8}\n",
                f.rover,
                f.leader,
                f.in_band_pct,
                f.too_far_pct,
                f.too_close_pct,
                f.samples,
                f.min_distance_to_leader
                    .map_or("-".to_string(), |d| format!("{d:.2}"))
            ));
        }
        if self.followers.iter().any(|f| f.ttc.is_some()) {
            s.push_str(&format!(
                "{:<12} {:>10} {:>10} {:>10} {:>14}\n",
                "follower", "ttc<=0.5s", "ttc<=1.0s", "ttc<=1.5s", "slot err rms"
            ));
            for f in &self.followers {
                let t = f
                    .ttc
                    .map_or(["-".to_string(), "-".into(), "-".into()], |t| {
                        [t.le_0_5_s_pct, t.le_1_0_s_pct, t.le_1_5_s_pct].map(|v| format!("{v:.2}%"))
                    });
                s.push_str(&format!(
                    "{:<12} {:>10} {:>10} {:>10} {:>14}\n",
                    f.rover,
                    t[0],
                    t[1],
                    t[2],
                    f.slot_error_rms
                        .map_or("-".to_string(), |e| format!("{e:.2}"))
                ));
            }
        }
        if let Some(p) = &self.closest_pair {
            s.push_str(&format!(
                "closest pair: {} and {}, {:.2} apart at t = {:.1} s\n",
                p.a, p.b, p.distance, p.at_s
            ));
        }
        if self.collisions.is_empty() {
            s.push_str(&format!(
                "no collision (no two rover centres closer than {})\n",
                self.collision_distance
            ));
        }
        for c in &self.collisions {
            s.push_str(&format!(
                "COLLISION: {} and {} closer than {} from t = {:.1} s ({} samples, min {:.2})\n",
                c.a, c.b, self.collision_distance, c.first_at_s, c.samples, c.min_distance
            ));
        }
        match &self.contacts {
            None => s.push_str("contacts: the simulator does not count them\n"),
            Some(c) if c.iter().all(|r| r.contacts == 0) => {
                s.push_str("contacts: none (the simulator's count)\n")
            }
            Some(c) => {
                let list: Vec<String> = c
                    .iter()
                    .filter(|r| r.contacts > 0)
                    .map(|r| format!("{} {}", r.rover, r.contacts))
                    .collect();
                s.push_str(&format!(
                    "CONTACTS (the simulator's count, per rover): {}\n",
                    list.join(", ")
                ));
            }
        }
        s
    }
}

/// One socket per distinct channel, and which socket serves each rover.
struct Channels {
    links: Vec<Link>,
    link_of: Vec<usize>,
    gps: Vec<Request>,
}

impl Channels {
    fn open(cfg: &Config) -> Result<Channels, RefereeError> {
        let mut addrs: Vec<SocketAddr> = Vec::new();
        let mut link_of = Vec::new();
        for r in &cfg.topology.rovers {
            if r.port == 0 {
                return Err(RefereeError::Usage(format!(
                    "rover {} has port 0: the referee needs the simulator's real ports in the config",
                    r.name
                )));
            }
            let addr = SocketAddr::new(cfg.simulator.host, r.port);
            let i = match addrs.iter().position(|a| *a == addr) {
                Some(i) => i,
                None => {
                    addrs.push(addr);
                    addrs.len() - 1
                }
            };
            link_of.push(i);
        }
        let links = addrs
            .iter()
            .map(|a| {
                Link::connect(
                    *a,
                    cfg.daemon.io_timeout,
                    cfg.simulator.min_message_gap,
                    Duration::from_secs(5),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let gps = cfg
            .topology
            .rovers
            .iter()
            .map(|r| Request::call(r.name.clone(), Action::Gps))
            .collect();
        Ok(Channels {
            links,
            link_of,
            gps,
        })
    }

    /// Every rover's contact count (`contacts()`), or `None` when the simulator does not
    /// answer it (real SimGen): the first rover is asked alone, so such a simulator costs
    /// one timeout.
    fn contacts(&mut self) -> Option<Vec<u64>> {
        let ask: Vec<Request> = self
            .gps
            .iter()
            .map(|g| match g {
                Request::Call { instance, .. } => Request::call(instance.clone(), Action::Contacts),
                Request::Ready => Request::Ready,
            })
            .collect();
        let mut out = Vec::with_capacity(ask.len());
        for (i, req) in ask.iter().enumerate() {
            match self.links[self.link_of[i]].request(req) {
                Ok(r) => match r.values[..] {
                    [n] if n >= 0.0 => out.push(n as u64),
                    _ => return None,
                },
                Err(e) => {
                    info!(error = %e, "no contact count from the simulator");
                    return None;
                }
            }
        }
        Some(out)
    }

    /// Every rover's GPS, in topology order. All requests go out before any reply is read,
    /// so the snapshot spans one round trip rather than one per rover.
    fn poll(&mut self) -> Result<Vec<(f64, f64)>, LinkError> {
        for (i, req) in self.gps.iter().enumerate() {
            self.links[self.link_of[i]].send(req)?;
        }
        let mut out = vec![None; self.gps.len()];
        for (i, req) in self.gps.iter().enumerate() {
            let link = &mut self.links[self.link_of[i]];
            // Replies on one channel come back in the order asked, and `reply` skips any line
            // for another instance, so one wait per rover collects them all.
            let reply = link.reply(req)?;
            match reply.values[..] {
                [x, z] => out[i] = Some((x, z)),
                _ => {
                    warn!(rover = %reply.instance, values = reply.values.len(), "GPS reply without two values; sample dropped");
                    return Err(LinkError::Timeout {
                        addr: link.addr(),
                        request: req.to_string(),
                        timeout: Duration::ZERO,
                    });
                }
            }
        }
        Ok(out.into_iter().flatten().collect())
    }
}

/// Polls until the config's duration of simulated time has passed since the Leader started
/// moving, or until `shutdown`; returns the verdict and the scoreboard it came from.
pub fn run(
    cfg: &Config,
    opts: &RefereeOptions,
    shutdown: &AtomicBool,
) -> Result<(Verdict, Scoreboard), RefereeError> {
    if !(opts.rate_hz >= MIN_RATE_HZ && opts.rate_hz <= MAX_RATE_HZ) {
        return Err(RefereeError::Usage(format!(
            "--rate {}: must be from {MIN_RATE_HZ} to {MAX_RATE_HZ}",
            opts.rate_hz
        )));
    }
    let time_scale = cfg.simulator.time_scale;
    let duration_s = cfg.run.duration_s;
    let interval = Duration::from_secs_f64(1.0 / (opts.rate_hz * time_scale));
    let mut channels = Channels::open(cfg)?;
    let mut board = Scoreboard::new(cfg);
    if opts.keep_samples {
        board.keep_samples();
    }
    let mut skipped = 0u64;
    let contacts_before = channels.contacts();

    // Wait for the Leader to move: its GPS differs from the first one read.
    let waited = Instant::now();
    let first = loop {
        match channels.poll() {
            Ok(p) => break p[0],
            Err(e @ LinkError::Timeout { .. }) => warn!(error = %e, "no first GPS yet"),
            Err(e) => return Err(e.into()),
        }
        if shutdown.load(Ordering::SeqCst) || waited.elapsed() > opts.wait_for_start {
            return Err(not_started(opts));
        }
    };
    info!(leader = %cfg.topology.leader().name, "waiting for the Leader to start moving");
    let start = loop {
        if shutdown.load(Ordering::SeqCst) {
            let v = board.verdict(opts.rate_hz, time_scale, duration_s, skipped);
            return Ok((v, board));
        }
        if waited.elapsed() > opts.wait_for_start {
            return Err(not_started(opts));
        }
        std::thread::sleep(interval.min(Duration::from_millis(2)));
        match channels.poll() {
            Ok(p) if p[0] != first => {
                let now = Instant::now();
                board.observe(0.0, &p);
                break now;
            }
            Ok(_) => {}
            Err(e @ LinkError::Timeout { .. }) => warn!(error = %e, "poll skipped"),
            Err(e) => return Err(e.into()),
        }
    };
    info!(
        rate_hz = opts.rate_hz,
        time_scale, "the Leader moves: refereeing"
    );

    // Each poll happens at a random instant of its own 1/rate slot. On a fixed grid the
    // samples would see the Leader's 4 Hz GPS at only five phases of its refresh, and which
    // five depends on where the grid happens to fall: up to 3 points of in-band share for
    // the first follower. Dithered, they see every phase alike.
    let mut dither = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ 0x7265_6665_7265_6565);
    let mut k: u64 = 1;
    loop {
        if duration_s.is_some_and(|d| k as f64 / opts.rate_hz >= d - 1e-9) {
            break;
        }
        let due = start + interval.mul_f64(k as f64 + dither.gen::<f64>());
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        if shutdown.load(Ordering::SeqCst) {
            info!("signal received: writing the verdict");
            break;
        }
        let t = Instant::now()
            .saturating_duration_since(start)
            .as_secs_f64()
            * time_scale;
        match channels.poll() {
            Ok(p) => board.observe(t, &p),
            Err(e @ LinkError::Timeout { .. }) => {
                skipped += 1;
                warn!(error = %e, "poll skipped");
            }
            Err(e) => {
                warn!(error = %e, "the simulator went away; judging what was seen");
                break;
            }
        }
        // A poll that overran its slot skips the slots it missed rather than bunching them.
        let current = (Instant::now()
            .saturating_duration_since(start)
            .as_secs_f64()
            / interval.as_secs_f64()) as u64;
        k = (k + 1).max(current);
    }
    if board.samples() == 0 {
        return Err(RefereeError::Runtime("the referee took no sample".into()));
    }
    let mut v = board.verdict(opts.rate_hz, time_scale, duration_s, skipped);
    v.contacts = contacts_before.and_then(|before| {
        let after = channels.contacts()?;
        Some(
            cfg.topology
                .rovers
                .iter()
                .zip(before.iter().zip(&after))
                .map(|(r, (b, a))| RoverContacts {
                    rover: r.name.clone(),
                    contacts: a.saturating_sub(*b),
                })
                .collect(),
        )
    });
    Ok((v, board))
}

fn not_started(opts: &RefereeOptions) -> RefereeError {
    RefereeError::Runtime(format!(
        "the Leader did not start moving within {:?}: is a daemon running against this simulator?",
        opts.wait_for_start
    ))
}

/// Where the verdict goes by default: next to the records, `<[run] out>/referee.json`.
pub fn default_out(cfg: &Config) -> PathBuf {
    cfg.run.out.join("referee.json")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    fn chain(n: usize) -> Config {
        config::parse(&format!("[convoy]\nfollowers = {n}\n"), "t.toml").unwrap()
    }

    #[test]
    fn tallies_band_per_follower_against_its_own_leader() {
        let cfg = chain(2);
        let mut b = Scoreboard::new(&cfg);
        // Rover 13 behind the Leader (in band), Follower2 20 behind the Rover (too far).
        b.observe(0.0, &[(0.0, 40.0), (0.0, 27.0), (0.0, 7.0)]);
        // Rover 11 behind (too close), Follower2 14 behind (in band).
        b.observe(0.1, &[(0.0, 40.0), (0.0, 29.0), (0.0, 15.0)]);
        let v = b.verdict(10.0, 1.0, Some(1.0), 0);
        assert_eq!(v.samples, 2);
        let r = &v.followers[0];
        assert_eq!(
            (r.rover.as_str(), r.leader.as_str(), r.depth),
            ("Rover", "Leader", 1)
        );
        assert_eq!((r.in_band_pct, r.too_close_pct), (50.0, 50.0));
        assert_eq!(r.min_distance_to_leader, Some(11.0));
        assert_eq!(r.min_distance_at_s, Some(0.1));
        let f2 = &v.followers[1];
        assert_eq!((f2.in_band_pct, f2.too_far_pct), (50.0, 50.0));
        assert!(!v.collision);
        let p = v.closest_pair.unwrap();
        assert_eq!(
            (p.a.as_str(), p.b.as_str(), p.distance),
            ("Leader", "Rover", 11.0)
        );
    }

    #[test]
    fn kept_samples_are_written_one_row_per_poll() {
        let cfg = chain(1);
        let mut b = Scoreboard::new(&cfg);
        b.observe(0.0, &[(0.0, 40.0), (0.0, 27.0)]);
        b.keep_samples();
        b.observe(0.1, &[(0.5, 40.0), (0.0, 27.5)]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.csv");
        b.write_samples(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(
            text,
            "time_s,Leader_x,Leader_z,Rover_x,Rover_z\n0.1000,0.5,40,0,27.5\n"
        );
    }

    #[test]
    fn centres_closer_than_three_units_are_a_collision() {
        let cfg = chain(2);
        let mut b = Scoreboard::new(&cfg);
        b.observe(0.0, &[(0.0, 40.0), (0.0, 27.0), (0.0, 25.0)]);
        b.observe(0.1, &[(0.0, 40.0), (0.0, 27.0), (0.0, 24.5)]);
        b.observe(0.2, &[(0.0, 40.0), (0.0, 27.0), (0.0, 20.0)]);
        let v = b.verdict(10.0, 1.0, None, 0);
        assert!(v.collision);
        assert_eq!(v.collisions.len(), 1);
        let c = &v.collisions[0];
        assert_eq!(
            (c.a.as_str(), c.b.as_str(), c.samples),
            ("Rover", "Follower2", 2)
        );
        assert_eq!((c.first_at_s, c.min_distance), (0.0, 2.0));
        assert!(
            v.table().contains("COLLISION: Rover and Follower2"),
            "{}",
            v.table()
        );
    }

    #[test]
    fn time_to_reach_solves_the_closing_discs() {
        // 10 apart, closing at 2 per second, touching at 3: 3.5 s.
        assert_eq!(time_to_reach((10.0, 0.0), (-2.0, 0.0), 3.0), Some(3.5));
        assert_eq!(time_to_reach((10.0, 0.0), (2.0, 0.0), 3.0), None);
        // Passing 5 to the side never comes within 3.
        assert_eq!(time_to_reach((10.0, 5.0), (-2.0, 0.0), 3.0), None);
        assert_eq!(time_to_reach((1.0, 0.0), (0.0, 0.0), 3.0), Some(0.0));
    }

    #[test]
    fn times_to_collision_and_slot_errors_come_from_the_samples() {
        let cfg = config::parse(
            "[[rover]]\nname = \"Leader\"\n\
             [[rover]]\nname = \"Left\"\nfollows = \"Leader\"\nslot = { behind = 10.0, lateral = -5.0 }\n\
             [[rover]]\nname = \"Right\"\nfollows = \"Leader\"\n\
             [[obstacle]]\nx = 20\nz = -30\nradius = 2\n",
            "t.toml",
        )
        .unwrap();
        let mut b = Scoreboard::new(&cfg);
        // The Leader drives north at 1/s; Left holds its slot (5 left, 10 behind) exactly;
        // Right drives east at 4/s at the rock 20 ahead, slowing to stop at 15.
        for k in 0..=30 {
            let t = k as f64;
            let right_x = (4.0 * t).min(15.0);
            b.observe(t, &[(0.0, t), (-5.0, t - 10.0), (right_x, -30.0)]);
        }
        let v = b.verdict(1.0, 1.0, None, 0);
        let left = &v.followers[0];
        assert!(left.slot_error_rms.unwrap() < 1e-6, "{left:?}");
        assert_eq!(v.followers[1].slot_error_rms, None);
        // Right's gap to the rock's edge plus its body: at t = 3, 12 - x at 4/s (1.13 s); at
        // t = 4, 1.51 left at 3/s (0.50 s); standing after. 30 samples judged.
        let gap = 20.0 - 2.0 - crate::sim::scene::BODY_RADIUS;
        assert!((gap - 12.0) / 4.0 > 1.0 && (gap - 15.0) / 3.0 > 0.5);
        let ttc = v.followers[1].ttc.unwrap();
        let share = |n: u32| 100.0 * n as f64 / 30.0;
        assert_eq!(
            (ttc.le_0_5_s_pct, ttc.le_1_0_s_pct, ttc.le_1_5_s_pct),
            (share(0), share(1), share(2))
        );
        assert_eq!(v.followers[0].ttc.unwrap().le_1_5_s_pct, 0.0);
        assert!(v.table().contains("slot err rms"), "{}", v.table());
    }
}
