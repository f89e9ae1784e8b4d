//! The pose board against a Mutex- and an RwLock-protected slot: read and write cost, alone and with a concurrent thread.
//!
//! `cargo bench --bench board`. "with reader" runs one thread reading the same slot flat
//! out while the writer is measured; "with writer" runs one thread publishing flat out
//! while the reader is measured. Real writers publish ten times a second, so these are
//! the worst case. On a 2-core machine the measured thread and the other one each have a
//! core: the two threads are pinned to CPUs 0 and 1.
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use convoy::board::{Board, Pose};
use convoy::config::RoverId;
use criterion::{criterion_group, criterion_main, Criterion};

fn pose(k: u64) -> Pose {
    Pose {
        x: k as f64,
        z: 2.0,
        heading_deg: 3.0,
        speed: 4.0,
        sampled_ns: k,
        intent_accel: 0.5,
    }
}

/// Pins the calling thread to one CPU, so that the two threads of a contended case really
/// run at once on two cores (a busy machine would otherwise time-slice them on one,
/// which hides the cost of the cache line moving between cores). Best effort.
fn pin_to_cpu(cpu: usize) {
    // SAFETY: cpu_set_t is a plain bit set; CPU_SET stays in bounds for cpu < 1024, and
    // sched_setaffinity(0, ...) only changes this thread's affinity.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Runs `body` in a loop on another thread until dropped, then prints how often it ran:
/// a lock lets the measured side starve the other one, which its own figure hides.
struct Background {
    label: &'static str,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<(u64, Duration)>>,
}

impl Background {
    fn start(label: &'static str, mut body: impl FnMut() + Send + 'static) -> Background {
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            pin_to_cpu(1);
            let start = Instant::now();
            let mut n = 0u64;
            while !s.load(Ordering::Relaxed) {
                body();
                n += 1;
            }
            (n, start.elapsed())
        });
        Background {
            label,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(Ok((n, wall))) = self.thread.take().map(JoinHandle::join) {
            println!(
                "{}: meanwhile the other thread ran {:.1} M times a second",
                self.label,
                n as f64 / wall.as_secs_f64() / 1e6
            );
        }
    }
}

fn uncontended(c: &mut Criterion) {
    let mut g = c.benchmark_group("uncontended");
    let (board, mut writers) = Board::new(1);
    writers[0].publish(pose(1));
    g.bench_function("board read", |b| {
        b.iter(|| black_box(board.read(black_box(RoverId::LEADER))))
    });
    let mut k = 0u64;
    g.bench_function("board write", |b| {
        b.iter(|| {
            k += 1;
            writers[0].publish(black_box(pose(k)));
        })
    });
    let m = Mutex::new(pose(1));
    g.bench_function("mutex read", |b| b.iter(|| black_box(*m.lock().unwrap())));
    g.bench_function("mutex write", |b| {
        b.iter(|| {
            k += 1;
            *m.lock().unwrap() = black_box(pose(k));
        })
    });
    let l = RwLock::new(pose(1));
    g.bench_function("rwlock read", |b| b.iter(|| black_box(*l.read().unwrap())));
    g.bench_function("rwlock write", |b| {
        b.iter(|| {
            k += 1;
            *l.write().unwrap() = black_box(pose(k));
        })
    });
    g.finish();
}

fn with_reader(c: &mut Criterion) {
    pin_to_cpu(0);
    let mut g = c.benchmark_group("with reader");
    let (board, mut writers) = Board::new(1);
    writers[0].publish(pose(1));
    let mut k = 0u64;
    {
        let b2 = Arc::clone(&board);
        let _reader = Background::start("with reader/board write", move || {
            black_box(b2.read(RoverId::LEADER));
        });
        g.bench_function("board write", |b| {
            b.iter(|| {
                k += 1;
                writers[0].publish(black_box(pose(k)));
            })
        });
    }
    {
        let m = Arc::new(Mutex::new(pose(1)));
        let m2 = Arc::clone(&m);
        let _reader = Background::start("with reader/mutex write", move || {
            black_box(*m2.lock().unwrap());
        });
        g.bench_function("mutex write", |b| {
            b.iter(|| {
                k += 1;
                *m.lock().unwrap() = black_box(pose(k));
            })
        });
    }
    {
        let l = Arc::new(RwLock::new(pose(1)));
        let l2 = Arc::clone(&l);
        let _reader = Background::start("with reader/rwlock write", move || {
            black_box(*l2.read().unwrap());
        });
        g.bench_function("rwlock write", |b| {
            b.iter(|| {
                k += 1;
                *l.write().unwrap() = black_box(pose(k));
            })
        });
    }
    g.finish();
}

fn with_writer(c: &mut Criterion) {
    pin_to_cpu(0);
    let mut g = c.benchmark_group("with writer");
    {
        let (board, writers) = Board::new(1);
        let mut w = writers.into_iter().next().unwrap();
        w.publish(pose(1));
        let mut k = 1u64;
        let _writer = Background::start("with writer/board read", move || {
            k += 1;
            w.publish(pose(k));
        });
        g.bench_function("board read", |b| {
            b.iter(|| black_box(board.read(black_box(RoverId::LEADER))))
        });
    }
    {
        let m = Arc::new(Mutex::new(pose(1)));
        let m2 = Arc::clone(&m);
        let mut k = 1u64;
        let _writer = Background::start("with writer/mutex read", move || {
            k += 1;
            *m2.lock().unwrap() = pose(k);
        });
        g.bench_function("mutex read", |b| b.iter(|| black_box(*m.lock().unwrap())));
    }
    {
        let l = Arc::new(RwLock::new(pose(1)));
        let l2 = Arc::clone(&l);
        let mut k = 1u64;
        let _writer = Background::start("with writer/rwlock read", move || {
            k += 1;
            *l2.write().unwrap() = pose(k);
        });
        g.bench_function("rwlock read", |b| b.iter(|| black_box(*l.read().unwrap())));
    }
    g.finish();
}

criterion_group!(benches, uncontended, with_reader, with_writer);
criterion_main!(benches);
