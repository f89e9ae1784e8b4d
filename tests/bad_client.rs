//! Bad clients against `convoy sim`: binary junk, over-long lines, a thousand connections
//! opened and dropped, and a client that sends half a line and stops, all on the channel a
//! good client is using. The good client's GPS round trip must stay under 10 ms (p99) and
//! the world must keep stepping.
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::proxy::sim_time;
use common::*;

/// A good client: one GPS request at a time, timed.
struct Good {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
}

impl Good {
    fn connect(addr: &str) -> Good {
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_nodelay(true).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        Good { stream, reader }
    }

    fn gps_round_trip(&mut self) -> Duration {
        let t = Instant::now();
        self.stream.write_all(b"Rover,GPS()\n").unwrap();
        let mut line = String::new();
        self.reader.read_line(&mut line).unwrap();
        let took = t.elapsed();
        assert!(
            line.starts_with("Rover,") && line.ends_with(";\n"),
            "bad reply {line:?}"
        );
        took
    }
}

/// A connection for a client that writes as fast as it can: writes give up after a while,
/// so its thread notices the end of the test even when the simulator reads slowly.
fn flooder(addr: &str) -> TcpStream {
    let s = TcpStream::connect(addr).unwrap();
    s.set_write_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    s
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

fn percentile(samples: &mut [Duration], p: f64) -> Duration {
    samples.sort();
    let i = ((samples.len() as f64 - 1.0) * p).round() as usize;
    samples[i]
}

/// Bytes from a small xorshift generator: junk that differs from write to write.
fn junk(state: &mut u64, n: usize) -> Vec<u8> {
    (0..n)
        .map(|_| {
            *state ^= *state << 13;
            *state ^= *state >> 7;
            *state ^= *state << 17;
            (*state >> 24) as u8
        })
        .collect()
}

#[test]
fn misbehaving_clients_do_not_slow_down_a_good_one() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(1, None)),
    );
    let sim_log = dir.path().join("sim.log");
    let mut sim = SimProcess::start_with_stderr(
        &cfg,
        &[],
        Stdio::from(std::fs::File::create(&sim_log).unwrap()),
    );
    let addr = sim.addrs["Rover"].clone();

    let mut good = Good::connect(&addr);
    let mut calm: Vec<Duration> = (0..50)
        .map(|_| {
            std::thread::sleep(Duration::from_millis(5));
            good.gps_round_trip()
        })
        .collect();
    let calm_p99 = percentile(&mut calm, 0.99);

    let stop = Arc::new(AtomicBool::new(false));
    let junk_bytes = Arc::new(AtomicUsize::new(0));
    let churned = Arc::new(AtomicUsize::new(0));
    let mut bad = Vec::new();
    // 1. Binary junk, as fast as the socket takes it.
    {
        let (stop, sent, addr) = (Arc::clone(&stop), Arc::clone(&junk_bytes), addr.clone());
        bad.push(std::thread::spawn(move || {
            let mut s = flooder(&addr);
            let mut state = 0x9e37_79b9_7f4a_7c15u64;
            while !stop.load(Ordering::SeqCst) {
                let chunk = junk(&mut state, 16 * 1024);
                match s.write(&chunk) {
                    Ok(n) => {
                        sent.fetch_add(n, Ordering::SeqCst);
                    }
                    Err(e) if is_timeout(&e) => {}
                    Err(_) => break,
                }
            }
        }));
    }
    // 2. Over-long lines: 100 KiB each.
    {
        let (stop, addr) = (Arc::clone(&stop), addr.clone());
        bad.push(std::thread::spawn(move || {
            let mut s = flooder(&addr);
            let mut line = vec![b'A'; 100 * 1024];
            line.push(b'\n');
            let mut at = 0;
            while !stop.load(Ordering::SeqCst) {
                match s.write(&line[at..]) {
                    Ok(n) => at = (at + n) % line.len(),
                    Err(e) if is_timeout(&e) => {}
                    Err(_) => break,
                }
            }
        }));
    }
    // 3. A thousand connections opened and dropped.
    {
        let (count, addr) = (Arc::clone(&churned), addr.clone());
        bad.push(std::thread::spawn(move || {
            for i in 0..1000 {
                if let Ok(mut s) = TcpStream::connect(&addr) {
                    if i % 2 == 0 {
                        let _ = s.write_all(b"Rover,GP");
                    }
                }
                count.fetch_add(1, Ordering::SeqCst);
            }
        }));
    }
    // 4. Half a line, then silence, connection kept open.
    let mut half = TcpStream::connect(&addr).unwrap();
    half.write_all(b"Rover,setLRPower(10").unwrap();

    std::thread::sleep(Duration::from_millis(100));
    let world_before = sim_time(&addr);
    let wall_before = Instant::now();
    let mut abused: Vec<Duration> = Vec::new();
    while abused.len() < 200 || churned.load(Ordering::SeqCst) < 1000 {
        std::thread::sleep(Duration::from_millis(10));
        abused.push(good.gps_round_trip());
        assert!(abused.len() < 2000, "the churn never finished");
    }
    let world_after = sim_time(&addr);
    let wall = wall_before.elapsed();
    stop.store(true, Ordering::SeqCst);
    for h in bad {
        h.join().unwrap();
    }

    let n = abused.len();
    let p99 = percentile(&mut abused, 0.99);
    let max = *abused.last().unwrap();
    let world_s = world_after - world_before;
    eprintln!(
        "GPS round trip: calm p99 {calm_p99:?}; under abuse p99 {p99:?}, max {max:?} over {n} requests; \
         {} MB of junk, 1000 connections churned; world advanced {world_s:.2} s in {wall:?}",
        junk_bytes.load(Ordering::SeqCst) / 1_000_000
    );
    assert!(p99 < Duration::from_millis(10), "p99 {p99:?}");
    assert!(
        world_s >= 0.9 * wall.as_secs_f64() - 0.05,
        "the world advanced {world_s} s in {wall:?}"
    );
    // The junk client did flood (past the simulator's 256 KiB a second threshold) before
    // it was slowed down; on a busy machine it gets less far than 1 MB.
    assert!(
        junk_bytes.load(Ordering::SeqCst) > 256 * 1024,
        "the junk client barely sent"
    );

    // The simulator is still up and serving, and its log did not drown.
    assert!(
        sim.child.try_wait().unwrap().is_none(),
        "the simulator died"
    );
    good.gps_round_trip();
    drop(half);
    let _ = sim.child.kill();
    let _ = sim.child.wait();
    let log = std::fs::read_to_string(&sim_log).unwrap();
    if std::env::var_os("SHOW_LOG").is_some() {
        eprintln!("{log}");
    }
    assert!(!log.contains("panicked"), "{log}");
    let lines = log.lines().count();
    assert!(
        lines < 200,
        "{lines} log lines for a few seconds of abuse:\n{}",
        &log[..log.len().min(3000)]
    );
}
