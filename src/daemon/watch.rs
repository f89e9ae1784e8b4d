//! A run's watched rovers (`[watch]`, `supervisor::watcher`): their watchers as workers or
//! units, what every Supervisor (a joiner's too) reads them through, and their observed
//! tracks written to `scene.json` at the end. One copy for `run_latched` and `run_hosted`.
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

use parking_lot::Mutex;

use super::unit::Unit;
use super::worker::{Connector, Worker};
use super::DaemonError;
use crate::config::Config;
use crate::link::{Link, LinkError};
use crate::record::scene::{IntruderPath, SceneFile};
use crate::supervisor::watcher::{self, Watched, Watcher};
use crate::supervisor::Supervisor;

pub(super) struct Watching {
    watched: Option<Watched>,
    watchers: Vec<Watcher>,
    tracks: Vec<Arc<Mutex<IntruderPath>>>,
}

impl Watching {
    pub(super) fn new(cfg: &Config) -> Self {
        let (watched, watchers) = watcher::for_config(cfg);
        let tracks = watchers.iter().map(Watcher::track).collect();
        Self {
            watched,
            watchers,
            tracks,
        }
    }

    /// What the Supervisors read the watched rovers through (`None`: nobody watched).
    pub(super) fn watched(&self) -> Option<&Watched> {
        self.watched.as_ref()
    }

    pub(super) fn attach(&self, sup: &mut Supervisor) {
        if let Some(w) = &self.watched {
            sup.attach_watched(w.clone());
        }
    }

    /// One worker (thread and socket) per watched rover. They use the Leader's channel's
    /// address: a rover the daemon does not drive has no port in its config, and the
    /// simulator answers any rover's name on any channel.
    pub(super) fn workers(
        &mut self,
        cfg: &Config,
        addr: SocketAddr,
        connect: impl Fn(SocketAddr) -> Result<Link, LinkError>,
    ) -> Result<Vec<Worker>, DaemonError> {
        self.watchers
            .drain(..)
            .map(|w| {
                Ok(Worker::new(
                    format!("watcher-{}", w.name()),
                    vec![Box::new(w) as Box<dyn Unit>],
                    connect(addr)?,
                    Connector::new(cfg, addr),
                ))
            })
            .collect()
    }

    /// The watchers as units of a sequential pass.
    pub(super) fn units(&mut self) -> Vec<Box<dyn Unit>> {
        self.watchers
            .drain(..)
            .map(|w| Box::new(w) as Box<dyn Unit>)
            .collect()
    }

    /// Adds what the watchers saw to `DIR/scene.json` (nothing when nobody was watched).
    pub(super) fn write_tracks(&self, dir: &Path) -> Result<(), DaemonError> {
        if self.tracks.is_empty() {
            return Ok(());
        }
        let tracks = self.tracks.iter().map(|t| t.lock().clone()).collect();
        SceneFile::add_watched(dir, tracks)?;
        Ok(())
    }
}
