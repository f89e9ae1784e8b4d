//! The pose board: one slot per rover, one writer each, lock-free readers that never see a torn pose.
//!
//! Each slot is a sequence lock built from atomics: the writer makes the sequence odd,
//! stores the fields, then makes it even again; a reader retries while the sequence is odd
//! or changed under it. Readers never block the writer, and a writer never waits at all.
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::RoverId;

/// A rover's pose as last sampled.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub x: f64,
    pub z: f64,
    /// Compass heading, degrees clockwise from +z.
    pub heading_deg: f64,
    /// Speed along the heading, units per simulated second.
    pub speed: f64,
    /// When the pose was sampled: nanoseconds since the board's epoch (monotonic clock).
    pub sampled_ns: u64,
    /// The acceleration the rover's own controller last asked for, units/s^2 (0 for the
    /// Leader): a follower can act on it before its leader's wheels have responded.
    pub intent_accel: f64,
}

impl Pose {
    /// The fields a control law reads.
    pub fn seen(&self) -> crate::control::Seen {
        crate::control::Seen {
            x: self.x,
            z: self.z,
            heading_deg: self.heading_deg,
            speed: self.speed,
            intent_accel: self.intent_accel,
        }
    }
}

const FIELDS: usize = 6;

/// Each slot on cache lines of its own: in a chain, thread i+1 writes slot i+1 while it
/// reads slot i, and two slots on one line would make every write of one invalidate the
/// other's readers (false sharing). 128, not 64: x86 prefetches lines in pairs.
#[repr(align(128))]
struct Slot {
    /// Even: stable; odd: a write is in progress. 0: never written.
    seq: AtomicU64,
    data: [AtomicU64; FIELDS],
}

impl Slot {
    fn new() -> Self {
        Self {
            seq: AtomicU64::new(0),
            data: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

/// Shared by every thread of a run.
pub struct Board {
    /// The clock every `sampled_ns` counts from, so ages compare across threads.
    epoch: Instant,
    slots: Vec<Slot>,
}

/// Its slot count only: the poses are what [`Board::read`] is for.
impl std::fmt::Debug for Board {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Board")
            .field("slots", &self.slots.len())
            .finish_non_exhaustive()
    }
}

/// The only handle that writes one slot; it is not `Clone`, so each slot has one writer.
pub struct SlotWriter {
    board: Arc<Board>,
    index: usize,
    /// Hears every pose after it is on the board (the Zenoh backend sends it to the other
    /// hosts); `None` in a run on one host, which pays one branch for it.
    tap: Option<Arc<dyn PoseTap>>,
}

/// Something told of every pose a writer publishes, after the board has it.
pub trait PoseTap: Send + Sync {
    fn published(&self, id: RoverId, pose: &Pose);
}

impl Board {
    /// A board with `n` empty slots and one writer handle per slot, in slot order.
    pub fn new(n: usize) -> (Arc<Board>, Vec<SlotWriter>) {
        let board = Arc::new(Board {
            epoch: Instant::now(),
            slots: (0..n).map(|_| Slot::new()).collect(),
        });
        let writers = (0..n)
            .map(|index| SlotWriter {
                board: Arc::clone(&board),
                index,
                tap: None,
            })
            .collect();
        (board, writers)
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Nanoseconds since the epoch, for stamping a pose.
    pub fn now_ns(&self) -> u64 {
        self.ns_at(Instant::now())
    }

    pub fn ns_at(&self, at: Instant) -> u64 {
        at.saturating_duration_since(self.epoch).as_nanos() as u64
    }

    /// How old a pose is now.
    pub fn age(&self, pose: &Pose) -> Duration {
        Duration::from_nanos(self.now_ns().saturating_sub(pose.sampled_ns))
    }

    /// The latest pose of a rover, or `None` before its first write or for an unknown id.
    #[inline]
    pub fn read(&self, id: RoverId) -> Option<Pose> {
        let slot = self.slots.get(id.0)?;
        let mut spins = 0u32;
        loop {
            let before = slot.seq.load(Ordering::Acquire);
            if before == 0 {
                return None;
            }
            if before % 2 == 1 {
                // A writer preempted mid-write holds readers up for a whole time slice
                // unless they give the core back.
                spins += 1;
                if spins.is_multiple_of(64) {
                    std::thread::yield_now();
                } else {
                    std::hint::spin_loop();
                }
                continue;
            }
            let v: [u64; FIELDS] = std::array::from_fn(|i| slot.data[i].load(Ordering::Relaxed));
            fence(Ordering::Acquire);
            if slot.seq.load(Ordering::Relaxed) == before {
                return Some(Pose {
                    x: f64::from_bits(v[0]),
                    z: f64::from_bits(v[1]),
                    heading_deg: f64::from_bits(v[2]),
                    speed: f64::from_bits(v[3]),
                    sampled_ns: v[4],
                    intent_accel: f64::from_bits(v[5]),
                });
            }
            spins += 1;
        }
    }
}

impl SlotWriter {
    pub fn id(&self) -> RoverId {
        RoverId(self.index)
    }

    pub fn board(&self) -> &Arc<Board> {
        &self.board
    }

    /// From now on every pose this writer publishes is also handed to `tap`.
    pub fn with_tap(mut self, tap: Arc<dyn PoseTap>) -> Self {
        self.tap = Some(tap);
        self
    }

    #[inline]
    pub fn publish(&mut self, pose: Pose) {
        let slot = &self.board.slots[self.index];
        let seq = slot.seq.load(Ordering::Relaxed);
        slot.seq.store(seq + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        let v = [
            pose.x.to_bits(),
            pose.z.to_bits(),
            pose.heading_deg.to_bits(),
            pose.speed.to_bits(),
            pose.sampled_ns,
            pose.intent_accel.to_bits(),
        ];
        for (cell, bits) in slot.data.iter().zip(v) {
            cell.store(bits, Ordering::Relaxed);
        }
        slot.seq.store(seq + 2, Ordering::Release);
        if let Some(t) = &self.tap {
            t.published(RoverId(self.index), &pose);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn empty_until_written() {
        let (board, mut w) = Board::new(2);
        assert_eq!(board.read(RoverId::LEADER), None);
        assert_eq!(board.read(RoverId(5)), None);
        let p = Pose {
            x: 1.0,
            z: 2.0,
            heading_deg: 3.0,
            speed: 4.0,
            sampled_ns: 5,
            intent_accel: 6.0,
        };
        w[0].publish(p);
        assert_eq!(board.read(RoverId::LEADER), Some(p));
        assert_eq!(board.read(RoverId(1)), None);
    }

    /// Writers publish poses whose fields all derive from one counter; a torn read would mix
    /// two writes and break the relation between the fields.
    #[test]
    fn concurrent_readers_never_see_a_torn_pose() {
        const SLOTS: usize = 3;
        let (board, writers) = Board::new(SLOTS);
        let stop = Arc::new(AtomicBool::new(false));
        // Poses published so far: readers go on until the writers have been at it (on a
        // loaded 2-core machine the readers can otherwise finish before a writer runs).
        let published = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let mut handles = Vec::new();
        for mut w in writers {
            let stop = Arc::clone(&stop);
            let published = Arc::clone(&published);
            handles.push(std::thread::spawn(move || {
                let mut k: u64 = 1;
                while !stop.load(Ordering::Relaxed) {
                    let f = k as f64;
                    w.publish(Pose {
                        x: f,
                        z: 2.0 * f,
                        heading_deg: f + 0.5,
                        speed: -f,
                        sampled_ns: k,
                        intent_accel: 3.0 * f,
                    });
                    k += 1;
                    published.fetch_add(1, Ordering::Relaxed);
                    // Real writers publish at the control rate; a writer that never pauses
                    // would starve readers on a 2-core machine, which is not what we test.
                    for _ in 0..200 {
                        std::hint::spin_loop();
                    }
                }
                k
            }));
        }
        let mut readers = Vec::new();
        for _ in 0..2 {
            let board = Arc::clone(&board);
            let published = Arc::clone(&published);
            readers.push(std::thread::spawn(move || {
                let mut checked = 0u64;
                let mut last = [0u64; SLOTS];
                let started = std::time::Instant::now();
                for i in 0.. {
                    if i >= 200_000
                        && (published.load(Ordering::Relaxed) > 3000
                            || started.elapsed().as_secs() >= 20)
                    {
                        break;
                    }
                    let id = RoverId(i % SLOTS);
                    if let Some(p) = board.read(id) {
                        let k = p.sampled_ns;
                        let f = k as f64;
                        assert_eq!(
                            (p.x, p.z, p.heading_deg, p.speed),
                            (f, 2.0 * f, f + 0.5, -f),
                            "torn read"
                        );
                        // A slot's sequence only moves forward.
                        assert!(k >= last[id.0]);
                        last[id.0] = k;
                        checked += 1;
                    }
                }
                checked
            }));
        }
        let checked: u64 = readers.into_iter().map(|h| h.join().unwrap()).sum();
        stop.store(true, Ordering::Relaxed);
        let written: u64 = handles.into_iter().map(|h| h.join().unwrap()).sum();
        assert!(checked > 100_000, "checked {checked}");
        assert!(written > 1000, "written {written}");
    }

    #[test]
    fn age_grows() {
        let (board, mut w) = Board::new(1);
        w[0].publish(Pose {
            sampled_ns: board.now_ns(),
            ..Pose::default()
        });
        std::thread::sleep(Duration::from_millis(5));
        let p = board.read(RoverId::LEADER).unwrap();
        assert!(board.age(&p) >= Duration::from_millis(5));
    }
}
