//! What `convoy serve` changes in a running convoy's Supervisors: the e-stop latch (while
//! the shared flag is set every command is `setLRPower(0,0)`, and the first tick after the
//! release starts from a reset law, so nothing wound up while held reaches the wheels) and
//! new gains and band from a reloaded config (SIGHUP), taken at the next tick.
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use parking_lot::Mutex;

use super::Decision;
use crate::band::Band;
use crate::control::{Command, LawConfig};

/// New gains and band for every Supervisor of a convoy; each takes the latest once.
#[derive(Debug, Default)]
pub struct Retune {
    generation: AtomicU64,
    latest: Mutex<Option<(LawConfig, Band)>>,
}

impl Retune {
    /// Every Supervisor drives on `law` and keeps `band` from its next tick.
    pub fn publish(&self, law: LawConfig, band: Band) {
        *self.latest.lock() = Some((law, band));
        self.generation.fetch_add(1, Ordering::SeqCst);
    }

    /// The latest gains and band published, if any were (else the config's hold).
    pub fn latest(&self) -> Option<(LawConfig, Band)> {
        *self.latest.lock()
    }

    /// What was published after generation `seen`, with its generation.
    pub(super) fn newer_than(&self, seen: u64) -> Option<(u64, LawConfig, Band)> {
        let g = self.generation.load(Ordering::SeqCst);
        if g == seen {
            return None;
        }
        let (law, band) = (*self.latest.lock())?;
        Some((g, law, band))
    }
}

/// One convoy's latch, shared by its Supervisors and the service that sets and clears it.
pub type EstopFlag = Arc<AtomicBool>;

/// What the latch says for this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Hold {
    /// Not latched: the law drives.
    Drive,
    /// Latched: the command is STOP whatever the law says.
    Stop,
    /// Released since the last tick: reset the law, then drive.
    Released,
}

/// A Supervisor's view of its convoy's latch.
#[derive(Debug)]
pub(super) struct Latch {
    flag: EstopFlag,
    holding: bool,
}

impl Latch {
    pub(super) fn new(flag: EstopFlag) -> Self {
        Self {
            flag,
            holding: false,
        }
    }

    /// Read once per tick, before the law steps.
    pub(super) fn check(&mut self) -> Hold {
        let set = self.flag.load(Ordering::SeqCst);
        let hold = match (set, self.holding) {
            (true, _) => Hold::Stop,
            (false, true) => Hold::Released,
            (false, false) => Hold::Drive,
        };
        self.holding = set;
        hold
    }
}

impl Decision {
    /// The same tick with STOP as its command (and in its record).
    pub(super) fn held(mut self) -> Self {
        self.command = Command::STOP;
        if let Some(t) = self.tick.as_mut() {
            t.command = Command::STOP;
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latch_holds_until_released_then_asks_for_one_reset() {
        let flag: EstopFlag = Arc::default();
        let mut l = Latch::new(Arc::clone(&flag));
        assert_eq!(l.check(), Hold::Drive);
        flag.store(true, Ordering::SeqCst);
        assert_eq!((l.check(), l.check()), (Hold::Stop, Hold::Stop));
        flag.store(false, Ordering::SeqCst);
        assert_eq!((l.check(), l.check()), (Hold::Released, Hold::Drive));
    }

    #[test]
    fn a_retune_is_taken_once_and_the_latest_wins() {
        let r = Retune::default();
        assert!(r.newer_than(0).is_none());
        let band = |c: f64| Band {
            too_close: c,
            too_far: c + 3.0,
        };
        let law = crate::config::default_config().control.law;
        r.publish(law, band(10.0));
        r.publish(law, band(11.0));
        let (g, _, b) = r.newer_than(0).unwrap();
        assert_eq!((g, b), (2, band(11.0)));
        assert!(r.newer_than(g).is_none());
    }
}
