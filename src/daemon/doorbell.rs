//! Doorbells: a Supervisor waits, briefly and with a deadline, for its leader's pose of this tick.
//!
//! The pose board stays lock-free: a doorbell sits beside it, one per rover. The rover's
//! thread rings it after publishing a pose; a follower's thread waits on it until the
//! board shows what it needs. Nobody polls, so 257 threads waiting cost no CPU.
use std::time::Instant;

use parking_lot::{Condvar, Mutex};

use crate::config::RoverId;

struct Bell {
    /// Guards nothing but the check-then-sleep of a waiter against a ring in between:
    /// a ring takes it after publishing, so a waiter either sees the pose or is asleep
    /// when the notification comes.
    lock: Mutex<()>,
    rung: Condvar,
}

/// One doorbell per rover of a run.
pub struct Doorbells {
    bells: Vec<Bell>,
}

impl Doorbells {
    pub fn new(n: usize) -> Self {
        Self {
            bells: (0..n)
                .map(|_| Bell {
                    lock: Mutex::new(()),
                    rung: Condvar::new(),
                })
                .collect(),
        }
    }

    /// Wakes whoever waits on `id`; call it after publishing `id`'s pose.
    pub fn ring(&self, id: RoverId) {
        let Some(b) = self.bells.get(id.0) else {
            return;
        };
        drop(b.lock.lock());
        b.rung.notify_all();
    }

    /// Waits until `ready()` holds or `deadline` passes; returns whether it held.
    pub fn wait_until(
        &self,
        id: RoverId,
        deadline: Instant,
        mut ready: impl FnMut() -> bool,
    ) -> bool {
        if ready() {
            return true;
        }
        let Some(b) = self.bells.get(id.0) else {
            return false;
        };
        let mut guard = b.lock.lock();
        loop {
            if ready() {
                return true;
            }
            if b.rung.wait_until(&mut guard, deadline).timed_out() {
                return ready();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::Arc;
    use std::time::Duration;

    #[test]
    fn one_ring_wakes_the_waiter() {
        // The writer rings exactly once, at varying moments around the waiter's check; a
        // lost wake-up would leave the waiter asleep until its 30 s deadline.
        let bells = Arc::new(Doorbells::new(1));
        let start = Instant::now();
        for i in 0..50u64 {
            let value = Arc::new(AtomicU64::new(0));
            let (b, v) = (Arc::clone(&bells), Arc::clone(&value));
            let writer = std::thread::spawn(move || {
                std::thread::sleep(Duration::from_micros(i * 20));
                v.store(1, Ordering::Release);
                b.ring(RoverId::LEADER);
            });
            let deadline = Instant::now() + Duration::from_secs(30);
            assert!(
                bells.wait_until(RoverId::LEADER, deadline, || value.load(Ordering::Acquire)
                    == 1)
            );
            writer.join().unwrap();
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "{:?}",
            start.elapsed()
        );
    }

    #[test]
    fn a_silent_bell_times_out() {
        let bells = Doorbells::new(1);
        let start = Instant::now();
        let deadline = start + Duration::from_millis(20);
        assert!(!bells.wait_until(RoverId::LEADER, deadline, || false));
        assert!(start.elapsed() >= Duration::from_millis(20));
        // An unknown rover neither panics nor waits.
        bells.ring(RoverId(9));
        assert!(!bells.wait_until(RoverId(9), deadline, || false));
    }
}
