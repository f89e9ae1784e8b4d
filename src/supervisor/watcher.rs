//! Rovers the daemon does not drive but must keep clear of (`[watch]`: the config's
//! intruders, a rover at a human's wheel): a [`Watcher`] polls one such rover's GPS each
//! period and publishes its pose (heading and speed from its motion, as the Leader's
//! observer does) to a board of their own, which every Supervisor's safety filter reads
//! through [`Watched`]. A pose nobody refreshed for `forget_after_ms` is no longer avoided.
use std::sync::Arc;

use parking_lot::Mutex;
use tracing::{info, warn};

use super::exchange::TickError;
use super::poller::{GpsPoller, Polled};
use super::watchdog::stamp_ns_per_sim_s;
use crate::board::{Board, Pose};
use crate::clock::{Clock, Stamp};
use crate::config::{Config, RoverId};
use crate::link::{Link, LinkError};
use crate::record::scene::IntruderPath;
use crate::safety::Body;

/// After a fix that failed (a rover the simulator does not know, or not yet), the next
/// attempt waits this long, simulated s: an unknown name gets no reply at all, so every
/// attempt costs the link's timeout, and one a second keeps that off the other ticks.
pub const RETRY_S: f64 = 1.0;
/// The observed track is kept every this many simulated seconds (as `scene.json` keeps an
/// intruder's scripted path).
const TRACK_SAMPLE_S: f64 = 0.1;

/// The watched rovers' poses as the Supervisors read them: lock-free (a board of its own,
/// one slot per watched rover), each pose trusted for `forget_ns` after it was sampled.
#[derive(Clone)]
pub struct Watched {
    board: Arc<Board>,
    /// Slot `i` of `board` is `names[i]`'s.
    names: Arc<[String]>,
    /// In the units poses are stamped in (wall ns in real time, simulated ns in lockstep).
    forget_ns: u64,
    /// Stamp units per simulated second, to carry a pose forward over its age.
    ns_per_s: f64,
}

impl std::fmt::Debug for Watched {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Watched")
            .field("rovers", &self.names)
            .field("forget_ns", &self.forget_ns)
            .finish()
    }
}

impl Watched {
    /// The bodies a follower whose own pose was sampled at `now_ns` keeps clear of: every
    /// watched rover with a pose no older than the forget threshold, carried forward along
    /// its heading over the pose's age. A watcher held up (a loaded machine, a fix that
    /// failed) leaves a pose a tick or more old, and nobody steers that rover away from
    /// the follower meanwhile: where it will have got to is the safer guess.
    pub fn bodies(&self, now_ns: u64) -> impl Iterator<Item = Body> + '_ {
        (0..self.board.len())
            .filter_map(|i| self.board.read(RoverId(i)))
            .filter_map(move |p| {
                let age = now_ns.saturating_sub(p.sampled_ns);
                (age <= self.forget_ns).then(|| {
                    let ahead = p.speed * age as f64 / self.ns_per_s;
                    let h = p.heading_deg.to_radians();
                    Body {
                        x: p.x + ahead * h.sin(),
                        z: p.z + ahead * h.cos(),
                        heading_deg: p.heading_deg,
                        speed: p.speed,
                    }
                })
            })
    }

    /// Every watched rover's latest pose as it was sampled, by name, for whoever shows
    /// them (the live view): those the filters still avoid at `now_ns`, no others.
    pub fn latest(&self, now_ns: u64) -> Vec<(&str, Pose)> {
        self.names
            .iter()
            .enumerate()
            .filter_map(|(i, name)| Some((name.as_str(), self.board.read(RoverId(i))?)))
            .filter(|(_, p)| now_ns.saturating_sub(p.sampled_ns) <= self.forget_ns)
            .collect()
    }
}

/// `cfg`'s watched rovers: what the Supervisors read, and one watcher per rover (none,
/// and `None`, when `[watch]` names nobody and the config has no intruders).
pub fn for_config(cfg: &Config) -> (Option<Watched>, Vec<Watcher>) {
    let names = &cfg.watch.names;
    if names.is_empty() {
        return (None, Vec::new());
    }
    let (board, writers) = Board::new(names.len());
    let ns_per_s = stamp_ns_per_sim_s(cfg);
    let watched = Watched {
        board,
        names: names.iter().cloned().collect(),
        forget_ns: (cfg.watch.forget_after_s * ns_per_s).round() as u64,
        ns_per_s,
    };
    let watchers = names
        .iter()
        .zip(writers)
        .enumerate()
        .map(|(i, (name, writer))| Watcher {
            // Before it has moved its heading is unknown (0); a standing rover's heading
            // does not matter to the filter.
            poller: GpsPoller::new(name.clone(), writer, 0.0),
            // Past every rover of the topology, so past every doorbell: nobody waits for it.
            slot: RoverId(cfg.topology.rovers.len() + i),
            retry_at_s: None,
            track: Arc::new(Mutex::new(IntruderPath {
                name: name.clone(),
                t: Vec::new(),
                x: Vec::new(),
                z: Vec::new(),
                h: Vec::new(),
            })),
        })
        .collect();
    (Some(watched), watchers)
}

/// Polls one watched rover's GPS and publishes its pose.
pub struct Watcher {
    poller: GpsPoller,
    slot: RoverId,
    /// While its fixes fail: when (simulated s) to ask again. The failure was logged once
    /// when it began; it is not logged again until the rover has answered in between.
    retry_at_s: Option<f64>,
    /// Where it was seen, for the replay (`scene.json`'s `watched`).
    track: Arc<Mutex<IntruderPath>>,
}

impl Watcher {
    pub fn name(&self) -> &str {
        self.poller.name()
    }

    /// Its slot number, past the topology's (see [`for_config`]).
    pub fn slot(&self) -> RoverId {
        self.slot
    }

    /// The track it observed so far, shared: the daemon writes it to `scene.json` at the end.
    pub fn track(&self) -> Arc<Mutex<IntruderPath>> {
        Arc::clone(&self.track)
    }

    /// One period: ask for its GPS (unless a failure is being waited out) and publish.
    /// A fix that fails is never fatal: it is logged once, and asked again after
    /// [`RETRY_S`]; only a lost connection goes to the worker (which reconnects).
    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        let now_s = clock.now().sim_s;
        if self.retry_at_s.is_some_and(|at| now_s < at) {
            return Ok(());
        }
        let result = self.poller.tick(link, clock);
        match result {
            Ok((pose, now)) => {
                self.extend_track(&pose, now);
                if self.retry_at_s.take().is_some() {
                    info!(rover = %self.name(), "watched rover answers its GPS again");
                }
                Ok(())
            }
            Err(TickError::Link(e)) if !matches!(e, LinkError::Timeout { .. }) => {
                Err(TickError::Link(e))
            }
            Err(e) => {
                if self.retry_at_s.is_none() {
                    warn!(rover = %self.name(), error = %e, retry_every_s = RETRY_S,
                        "no fix of a watched rover (is it in the simulator?): the filters avoid its last pose until it ages out; retrying");
                }
                self.retry_at_s = Some(now_s + RETRY_S);
                // The next fix comes after a gap of unknown length.
                self.poller.forget_motion();
                Ok(())
            }
        }
    }

    /// A fix in: the pose published and the track extended.
    pub fn feed(&mut self, x: f64, z: f64, now: Stamp) {
        let pose = self.poller.feed(x, z, now);
        self.extend_track(&pose, now);
    }

    fn extend_track(&self, pose: &Pose, now: Stamp) {
        let mut t = self.track.lock();
        if t.t
            .last()
            .is_none_or(|&last| now.sim_s - last >= TRACK_SAMPLE_S - 1e-9)
        {
            t.t.push(mm(now.sim_s));
            t.x.push(mm(pose.x));
            t.z.push(mm(pose.z));
            t.h.push(mm(pose.heading_deg));
        }
    }
}

/// A watched rover's poller: it samples, never acts, and drives nothing it must stop.
impl Polled for Watcher {
    fn poller(&self) -> &GpsPoller {
        &self.poller
    }

    fn poller_mut(&mut self) -> &mut GpsPoller {
        &mut self.poller
    }

    fn slot(&self) -> RoverId {
        self.slot
    }

    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.tick(link, clock)
    }

    fn channel(&self) -> &'static str {
        "a watched rover's channel"
    }
}

fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Config {
        crate::config::parse(text, "t.toml").unwrap()
    }

    fn at(sim_s: f64) -> Stamp {
        Stamp {
            sim_s,
            ns: (sim_s * 1e9) as u64,
        }
    }

    #[test]
    fn nobody_watched_without_intruders_or_names() {
        let (w, v) = for_config(&cfg(""));
        assert!(w.is_none() && v.is_empty());
    }

    #[test]
    fn a_watched_pose_moves_then_ages_out_after_forget_after_ms() {
        let c = cfg(
            "[simulator]\nlockstep = true\n[watch]\nrovers = [\"Human\"]\nforget_after_ms = 500\n",
        );
        let (w, mut v) = for_config(&c);
        let w = w.unwrap();
        assert_eq!(v[0].slot(), RoverId(c.topology.rovers.len()));
        // Nothing seen yet: nothing to avoid.
        assert_eq!(w.bodies(0).count(), 0);
        v[0].feed(10.0, 0.0, at(1.0));
        v[0].feed(10.0, 0.3, at(1.1));
        let b: Vec<Body> = w.bodies(at(1.1).ns).collect();
        assert_eq!(b.len(), 1);
        assert!((b[0].speed - 3.0).abs() < 1e-9, "{b:?}");
        assert!(b[0].heading_deg.abs() < 1e-9, "moving +z: {b:?}");
        // Still avoided 0.5 s after its last fix, where it will have driven to (3 u/s
        // along +z), and forgotten just past it.
        let later: Vec<Body> = w.bodies(at(1.6).ns).collect();
        assert_eq!(later.len(), 1);
        assert!(
            (later[0].z - 1.8).abs() < 1e-9 && (later[0].x - 10.0).abs() < 1e-9,
            "{later:?}"
        );
        assert_eq!(w.bodies(at(1.6).ns + 1).count(), 0);
        // Shown by name while avoided, with the pose as sampled; not once forgotten.
        let shown = w.latest(at(1.6).ns);
        assert_eq!(shown.len(), 1);
        assert_eq!((shown[0].0, shown[0].1.z), ("Human", 0.3));
        assert!(w.latest(at(1.6).ns + 1).is_empty());
        let track = v[0].track();
        let t = track.lock();
        assert_eq!((t.t.clone(), t.z.clone()), (vec![1.0, 1.1], vec![0.0, 0.3]));
    }
}
