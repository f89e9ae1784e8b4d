//! Re-linking (`[zenoh] relink`): a follower whose leader's host is gone follows the next
//! live rover ahead, its band moved out by one optimal gap per rover skipped, and goes back
//! to its own leader once that one's liveliness token is there again.
use std::sync::Arc;

use crate::band::Band;
use crate::config::{Config, RoverId};

/// Who is alive: the liveliness tokens the network has seen (a rover of this host always is).
pub trait Liveness: Send + Sync {
    fn alive(&self, id: RoverId) -> bool;
}

/// A follower's chain ahead and what it follows now.
pub struct Relink {
    /// Its own leader first, then that one's leader, up to the Leader.
    ahead: Vec<RoverId>,
    names: Vec<String>,
    liveness: Arc<dyn Liveness>,
    /// The band with its own leader.
    band: Band,
    /// Index into `ahead` of the rover followed now.
    now: usize,
}

/// A change of the rover followed.
#[derive(Debug, Clone, PartialEq)]
pub struct Switch {
    pub leader: RoverId,
    pub name: String,
    /// Rovers between the follower and the one it follows now (0: its own leader).
    pub skipped: usize,
    pub band: Band,
}

impl Relink {
    pub fn new(cfg: &Config, id: RoverId, liveness: Arc<dyn Liveness>) -> Self {
        let mut ahead = Vec::new();
        let mut at = cfg.topology.get(id).follows;
        while let Some(l) = at {
            // A topology is a tree (validated), but never loop on one that is not.
            if ahead.contains(&l) || ahead.len() > cfg.topology.rovers.len() {
                break;
            }
            ahead.push(l);
            at = cfg.topology.get(l).follows;
        }
        Self {
            ahead,
            names: cfg.topology.rovers.iter().map(|r| r.name.clone()).collect(),
            liveness,
            band: cfg.band,
            now: 0,
        }
    }

    /// Whom to follow this tick: its own leader while that one is alive (after a re-link:
    /// alive with a fresh pose); else the rover
    /// ahead it follows already, while that one is alive (a late pose is the watchdog's
    /// business, not a reason to switch and reset the law); else the first rover ahead
    /// that is alive and whose pose is `fresh`; else its own leader still (whose stale
    /// pose stops the follower). `Some` when that is a change.
    pub fn choose(&mut self, fresh: impl Fn(RoverId) -> bool) -> Option<Switch> {
        let own = *self.ahead.first()?;
        // Back to its own leader once that one is alive with a fresh pose (its token comes
        // before its first pose: switching on the token alone stopped a follower that was
        // driving well behind the rover it had re-linked to).
        let own_back = self.liveness.alive(own) && (self.now == 0 || fresh(own));
        let want = if own_back {
            0
        } else if self.now > 0 && self.liveness.alive(self.ahead[self.now]) {
            self.now
        } else {
            (1..self.ahead.len())
                .find(|&k| self.liveness.alive(self.ahead[k]) && fresh(self.ahead[k]))
                .unwrap_or(0)
        };
        if want == self.now {
            return None;
        }
        self.now = want;
        let leader = self.ahead[want];
        let gap = self.band.optimal() * want as f64;
        Some(Switch {
            leader,
            name: self.names[leader.0].clone(),
            skipped: want,
            band: Band {
                too_close: self.band.too_close + gap,
                too_far: self.band.too_far + gap,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    struct Alive(Vec<AtomicBool>);

    impl Liveness for Alive {
        fn alive(&self, id: RoverId) -> bool {
            self.0[id.0].load(Ordering::SeqCst)
        }
    }

    #[test]
    fn skips_the_gone_and_comes_back() {
        let cfg = crate::config::parse("[convoy]\nfollowers = 4\n", "t.toml").unwrap();
        let alive = Arc::new(Alive((0..5).map(|_| AtomicBool::new(true)).collect()));
        let f4 = RoverId(4);
        let mut r = Relink::new(&cfg, f4, Arc::clone(&alive) as Arc<dyn Liveness>);
        assert_eq!(r.choose(|_| true), None);
        // Follower3 and Follower2 gone: Rover, two gaps further out.
        alive.0[3].store(false, Ordering::SeqCst);
        alive.0[2].store(false, Ordering::SeqCst);
        let s = r.choose(|_| true).unwrap();
        assert_eq!(
            (s.leader, s.name.as_str(), s.skipped),
            (RoverId(1), "Rover", 2)
        );
        let gap = 2.0 * cfg.band.optimal();
        assert!((s.band.too_close - cfg.band.too_close - gap).abs() < 1e-12);
        assert!((s.band.too_far - cfg.band.too_far - gap).abs() < 1e-12);
        // A late pose of Rover: it stays on Rover.
        assert_eq!(r.choose(|_| false), None);
        // Rover gone too, and the Leader's pose late: back to its own leader, whose stale
        // pose stops it; the Leader once its pose is fresh.
        alive.0[1].store(false, Ordering::SeqCst);
        assert_eq!(r.choose(|_| false).map(|s| s.skipped), Some(0));
        assert_eq!(r.choose(|_| true).map(|s| s.name), Some("Leader".into()));
        alive.0[1].store(true, Ordering::SeqCst);
        // Its own leader back (Follower2 still gone): its own band again.
        alive.0[3].store(true, Ordering::SeqCst);
        let s = r.choose(|_| true).unwrap();
        assert_eq!((s.leader, s.band), (RoverId(3), cfg.band));
    }
}
