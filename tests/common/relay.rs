//! A fault-injecting TCP relay between two hosts: every chunk read from one side reaches the
//! other after a delay with jitter, and a share of them ("lost") only after a retransmission
//! timeout, in order, as TCP delivers over a lossy path (this kernel has no `netem`).
//!
//! Loss on a TCP path is not a missing message: the kernel retransmits the segment after its
//! RTO (200 ms at least on Linux), and everything sent after it waits behind it (head-of-line
//! blocking). Dropping bytes here instead would corrupt the stream, which no real network
//! does to TCP. So a "lost" chunk is held for `rto` on top of its delay, and no later chunk
//! of that direction is delivered before it.
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What every link suffers, in each direction.
#[derive(Debug, Clone, Copy)]
pub struct Faults {
    pub delay: Duration,
    /// Uniform in `delay +- jitter`.
    pub jitter: Duration,
    /// Share of chunks held for `rto` more, 0..1.
    pub loss: f64,
    pub rto: Duration,
}

/// Chunks relayed and chunks held for a retransmission, over all connections.
#[derive(Debug, Default)]
pub struct Counts {
    pub chunks: AtomicU64,
    pub held: AtomicU64,
}

pub struct Relay {
    pub counts: Arc<Counts>,
    stop: Arc<AtomicBool>,
    accept: Option<JoinHandle<()>>,
}

impl Relay {
    /// Listens on `listen` and relays every connection to `upstream` with `faults`; the
    /// random draws come from `seed`.
    pub fn start(listen: SocketAddr, upstream: SocketAddr, faults: Faults, seed: u64) -> Relay {
        let listener = TcpListener::bind(listen)
            .unwrap_or_else(|e| panic!("relay: cannot listen on {listen}: {e}"));
        listener.set_nonblocking(true).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let counts = Arc::new(Counts::default());
        let rng = Arc::new(Mutex::new(ChaCha8Rng::seed_from_u64(seed)));
        let (sp, c) = (Arc::clone(&stop), Arc::clone(&counts));
        let accept = std::thread::spawn(move || {
            while !sp.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((client, _)) => {
                        let Ok(server) =
                            TcpStream::connect_timeout(&upstream, Duration::from_secs(1))
                        else {
                            // The far host is not up yet: the client sees the connection
                            // close and retries, as it would against a closed port.
                            continue;
                        };
                        for (from, to) in [(&client, &server), (&server, &client)] {
                            let (from, to) = (from.try_clone().unwrap(), to.try_clone().unwrap());
                            direction(from, to, faults, &rng, &sp, &c);
                        }
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        });
        Relay {
            counts,
            stop,
            accept: Some(accept),
        }
    }

    /// Stops accepting and ends every relayed connection.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One direction of one connection: a reader that stamps each chunk with its delivery
/// instant, and a writer that delivers them in order at those instants.
fn direction(
    mut from: TcpStream,
    mut to: TcpStream,
    faults: Faults,
    rng: &Arc<Mutex<ChaCha8Rng>>,
    stop: &Arc<AtomicBool>,
    counts: &Arc<Counts>,
) {
    let _ = to.set_nodelay(true);
    let _ = from.set_read_timeout(Some(Duration::from_millis(50)));
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let (rng, stop, counts) = (Arc::clone(rng), Arc::clone(stop), Arc::clone(counts));
    let reader_stop = Arc::clone(&stop);
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 64 * 1024];
        let mut last_due = Instant::now();
        while !reader_stop.load(Ordering::SeqCst) {
            match from.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    let (jitter, lost) = {
                        let mut r = rng.lock().unwrap();
                        let j = faults.jitter.as_secs_f64();
                        (r.gen_range(-j..=j), r.gen_bool(faults.loss))
                    };
                    let mut delay = faults.delay.as_secs_f64() + jitter;
                    if lost {
                        delay += faults.rto.as_secs_f64();
                        counts.held.fetch_add(1, Ordering::Relaxed);
                    }
                    counts.chunks.fetch_add(1, Ordering::Relaxed);
                    // In order: nothing overtakes a chunk waiting for its retransmission.
                    let due = (Instant::now() + Duration::from_secs_f64(delay)).max(last_due);
                    last_due = due;
                    if tx.send((due, buf[..n].to_vec())).is_err() {
                        break;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => break,
            }
        }
        // Dropping `tx` ends the writer once it has delivered what is queued.
    });
    std::thread::spawn(move || {
        while let Ok((due, bytes)) = rx.recv() {
            if stop.load(Ordering::SeqCst) {
                break;
            }
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        // The sender closed (or died): so does this side, after what was in flight.
        let _ = to.shutdown(Shutdown::Both);
    });
}
