//! `convoy bench zenoh`: a pose's round trip and the poses per second between two hosts over
//! Zenoh, beside the same through the in-process board, in one run.
//!
//! The two hosts are two network namespaces on a veth pair when this runs as root with `ip`
//! (iproute2), else two processes on loopback; the report says which, and why. The far
//! host is `convoy bench zenoh-echo`, which sends every ping back with the QoS it came with.
//! Both open their sessions with the convoy's own Zenoh config (`netboard::zenoh_config`),
//! and a pong is taken in as a pose is: written into a board slot, its doorbell rung, the
//! waiting thread woken. So a round trip is twice what `convoy supervise` measures as
//! "publish to local board write", plus one wake-up.
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use serde::Serialize;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use super::machine;
use super::resources::{load_average, own_cpu_s};
use crate::board::{Board, Pose, SlotWriter};
use crate::config::RoverId;
use crate::daemon::doorbell::Doorbells;
use crate::netboard::record::PoseRecord;
use crate::netboard::zenoh_config;

const PING: &str = "convoy/bench/ping";
const PONG: &str = "convoy/bench/pong";
const FLOOD: &str = "convoy/bench/flood";
const DONE: &str = "convoy/bench/done";
const COUNT: &str = "convoy/bench/count";

/// How long the far host may take to come up and to answer the first ping.
const MEET_TIMEOUT: Duration = Duration::from_secs(15);
/// A ping not back within this is lost.
const PING_TIMEOUT: Duration = Duration::from_secs(1);

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum ZenohBenchError {
    #[error("cannot start the far host ({exe}): {cause}")]
    Spawn { exe: PathBuf, cause: std::io::Error },
    #[error("the far host: {0}")]
    Echo(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("the bench's zenoh config: {0}")]
    Config(String),
}

fn zenoh_err(e: impl std::fmt::Display) -> ZenohBenchError {
    ZenohBenchError::Zenoh(e.to_string())
}

/// What to run.
#[derive(Debug, Clone)]
pub struct ZenohOptions {
    /// The `convoy` binary the far host runs (normally this one).
    pub exe: PathBuf,
    /// Round trips per QoS setting.
    pub pings: usize,
    /// Pause between two pings: a convoy sends one pose per period, not back to back, so
    /// each ping finds the threads asleep, as a pose does.
    pub interval: Duration,
    /// Wall seconds per throughput measurement.
    pub seconds: f64,
}

/// One QoS setting of a publisher.
#[derive(Debug, Clone, Copy)]
struct Qos {
    name: &'static str,
    express: bool,
    priority: Priority,
    congestion: CongestionControl,
}

/// The convoy's setting first, then each of its three choices undone alone.
const SETTINGS: [Qos; 4] = [
    Qos {
        name: "express, real-time, drop (convoy's)",
        express: true,
        priority: Priority::RealTime,
        congestion: CongestionControl::Drop,
    },
    Qos {
        name: "batched (express off)",
        express: false,
        priority: Priority::RealTime,
        congestion: CongestionControl::Drop,
    },
    Qos {
        name: "express, data priority",
        express: true,
        priority: Priority::Data,
        congestion: CongestionControl::Drop,
    },
    Qos {
        name: "express, real-time, block",
        express: true,
        priority: Priority::RealTime,
        congestion: CongestionControl::Block,
    },
];

/// Round trips of one path, µs.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    pub path: String,
    pub pings: u64,
    pub lost: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// Poses sent flat out for a while, and how many arrived.
#[derive(Debug, Clone, Serialize)]
pub struct Throughput {
    pub path: String,
    pub sent: u64,
    pub delivered: u64,
    pub delivered_per_s: f64,
    /// CPU time of the sending process (every thread) per pose sent, µs.
    pub sender_cpu_us_per_pose: f64,
    /// CPU time of the receiving process per pose delivered, µs.
    pub receiver_cpu_us_per_pose: f64,
}

/// Bytes on the veth between the namespaces (Ethernet, IP, TCP and Zenoh framing included).
#[derive(Debug, Clone, Serialize)]
pub struct Wire {
    /// One pose (a 57-byte record) with the convoy's QoS, near to far, as the pings went.
    pub bytes_per_pose: f64,
    pub packets_per_pose: f64,
    /// Idle sessions, one direction: the keep-alives (and their ACKs) of `[zenoh] lease_ms`.
    pub idle_bytes_per_s: f64,
    pub idle_packets_per_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ZenohReport {
    /// "two network namespaces ..." or "two processes on loopback (...why...)".
    pub hosts: String,
    pub machine: String,
    pub load_1m: Option<f64>,
    pub round_trips: Vec<RoundTrip>,
    pub throughput: Vec<Throughput>,
    /// Only between namespaces: loopback's counters are shared with everything else.
    pub wire: Option<Wire>,
}

/// The two hosts: a namespace on a veth pair, or loopback.
enum Hosts {
    Namespace {
        ns: String,
        /// Our end of the pair, in this (the root) namespace.
        veth: String,
        near: Ipv4Addr,
        far: Ipv4Addr,
    },
    Loopback {
        port: u16,
        why: String,
    },
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip`: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

impl Hosts {
    fn make() -> Hosts {
        // SAFETY: geteuid has no preconditions and touches no memory.
        if unsafe { libc::geteuid() } != 0 {
            return Hosts::loopback("not root, so no network namespaces".into());
        }
        let pid = std::process::id();
        let ns = format!("cvz{pid}");
        let (veth, inner) = (format!("cvz{pid}a"), format!("cvz{pid}b"));
        // A /30 of this run's own, so that two benches at once do not meet.
        let k = (pid % 250 + 1) as u8;
        let (near, far) = (Ipv4Addr::new(10, 214, k, 1), Ipv4Addr::new(10, 214, k, 2));
        let hosts = Hosts::Namespace {
            ns: ns.clone(),
            veth: veth.clone(),
            near,
            far,
        };
        let made = ip(&["netns", "add", &ns])
            .and_then(|()| ip(&["link", "add", &veth, "type", "veth", "peer", "name", &inner]))
            .and_then(|()| ip(&["link", "set", &inner, "netns", &ns]))
            .and_then(|()| ip(&["addr", "add", &format!("{near}/30"), "dev", &veth]))
            .and_then(|()| ip(&["link", "set", &veth, "up"]))
            .and_then(|()| {
                ip(&[
                    "-n",
                    &ns,
                    "addr",
                    "add",
                    &format!("{far}/30"),
                    "dev",
                    &inner,
                ])
            })
            .and_then(|()| ip(&["-n", &ns, "link", "set", &inner, "up"]))
            .and_then(|()| ip(&["-n", &ns, "link", "set", "lo", "up"]));
        match made {
            Ok(()) => hosts,
            Err(e) => {
                drop(hosts);
                Hosts::loopback(format!("no network namespaces: {e}"))
            }
        }
    }

    fn loopback(why: String) -> Hosts {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_or(7447, |a| a.port());
        Hosts::Loopback { port, why }
    }

    fn describe(&self) -> String {
        match self {
            Hosts::Namespace { near, far, .. } => {
                format!("two network namespaces on a veth pair ({near} <-> {far}, TCP)")
            }
            Hosts::Loopback { why, .. } => format!("two processes on loopback, TCP ({why})"),
        }
    }

    /// Where the far host listens, and where this one does.
    fn endpoints(&self) -> (SocketAddr, SocketAddr) {
        match self {
            Hosts::Namespace { near, far, .. } => {
                (SocketAddr::from((*far, 7447)), SocketAddr::from((*near, 0)))
            }
            Hosts::Loopback { port, .. } => (
                SocketAddr::from(([127, 0, 0, 1], *port)),
                SocketAddr::from(([127, 0, 0, 1], 0)),
            ),
        }
    }

    fn far_command(&self, exe: &std::path::Path) -> Command {
        let mut c = match self {
            Hosts::Namespace { ns, .. } => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(exe);
                c
            }
            Hosts::Loopback { .. } => Command::new(exe),
        };
        c.args(["bench", "zenoh-echo", "--listen"])
            .arg(self.endpoints().0.to_string());
        c
    }

    /// (tx bytes, tx packets, rx bytes, rx packets) of our veth end.
    fn counters(&self) -> Option<[u64; 4]> {
        let Hosts::Namespace { veth, .. } = self else {
            return None;
        };
        let read = |what: &str| -> Option<u64> {
            std::fs::read_to_string(format!("/sys/class/net/{veth}/statistics/{what}"))
                .ok()?
                .trim()
                .parse()
                .ok()
        };
        Some([
            read("tx_bytes")?,
            read("tx_packets")?,
            read("rx_bytes")?,
            read("rx_packets")?,
        ])
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        if let Hosts::Namespace { ns, veth, .. } = self {
            // Deleting the namespace deletes its veth end, and with it ours; in case it
            // was never moved there, ours goes explicitly too.
            let _ = ip(&["netns", "del", ns]);
            let _ = ip(&["link", "del", veth]);
        }
    }
}

/// A session with the convoy's Zenoh config, listening on `listen`, connecting to `connect`.
fn open(
    listen: SocketAddr,
    connect: Option<SocketAddr>,
) -> Result<zenoh::Session, ZenohBenchError> {
    let connect = connect.map_or(String::new(), |c| format!("\"tcp/{c}\""));
    let text = format!(
        "[zenoh]\nconvoy = \"bench\"\nlisten = [\"tcp/{listen}\"]\nconnect = [{connect}]\n"
    );
    let cfg = crate::config::parse(&text, "bench zenoh")
        .map_err(|e| ZenohBenchError::Config(e.to_string()))?;
    let z = zenoh_config(&cfg).map_err(|e| ZenohBenchError::Config(e.to_string()))?;
    zenoh::open(z).wait().map_err(zenoh_err)
}

/// A ping's payload: a pose record whose stamps carry the ping's number.
fn ping_payload(seq: u64) -> Vec<u8> {
    PoseRecord::of(&Pose::default(), seq, seq).encode().to_vec()
}

fn seq_of(payload: &[u8]) -> Option<u64> {
    PoseRecord::decode(payload).ok().map(|r| r.sampled_unix_ns)
}

fn micros(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1000.0
}

fn round_trip(path: &str, h: &Histogram<u64>, lost: u64) -> RoundTrip {
    RoundTrip {
        path: path.to_string(),
        pings: h.len(),
        lost,
        p50_us: micros(h, 0.5),
        p99_us: micros(h, 0.99),
        max_us: h.max() as f64 / 1000.0,
    }
}

fn histogram() -> Histogram<u64> {
    // 1 ns to 60 s, 3 significant figures.
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("constant, valid bounds")
}

/// Where pongs land: a board slot and its doorbell, as a remote pose does.
struct Inbox {
    board: Arc<Board>,
    bells: Arc<Doorbells>,
}

impl Inbox {
    /// Waits until the slot holds ping `seq`.
    fn wait(&self, seq: u64, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        self.bells.wait_until(RoverId::LEADER, deadline, || {
            self.board
                .read(RoverId::LEADER)
                .is_some_and(|p| p.sampled_ns == seq)
        })
    }
}

fn take_in(writer: &Mutex<SlotWriter>, bells: &Doorbells, seq: u64) {
    let mut w = writer.lock().unwrap_or_else(|p| p.into_inner());
    w.publish(Pose {
        sampled_ns: seq,
        ..Pose::default()
    });
    drop(w);
    bells.ring(RoverId::LEADER);
}

/// The in-process board: a ping is a write of slot 0 answered by a write of slot 1 from
/// another thread, each woken by the other's doorbell.
fn board_round_trip(o: &ZenohOptions) -> RoundTrip {
    let (board, mut writers) = Board::new(2);
    let bells = Arc::new(Doorbells::new(2));
    let mut pong = writers.pop().unwrap_or_else(|| unreachable!());
    let mut ping = writers.pop().unwrap_or_else(|| unreachable!());
    let stop = Arc::new(AtomicBool::new(false));
    let echo = {
        let (board, bells, stop) = (Arc::clone(&board), Arc::clone(&bells), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut seen = 0;
            while !stop.load(Ordering::Relaxed) {
                let deadline = Instant::now() + Duration::from_millis(50);
                let fresh = || board.read(RoverId(0)).is_some_and(|p| p.sampled_ns > seen);
                if bells.wait_until(RoverId(0), deadline, fresh) {
                    if let Some(p) = board.read(RoverId(0)) {
                        seen = p.sampled_ns;
                        pong.publish(p);
                        bells.ring(RoverId(1));
                    }
                }
            }
        })
    };
    let mut h = histogram();
    let mut lost = 0;
    for seq in 1..=o.pings as u64 {
        let t0 = Instant::now();
        ping.publish(Pose {
            sampled_ns: seq,
            ..Pose::default()
        });
        bells.ring(RoverId(0));
        let back = bells.wait_until(RoverId(1), t0 + PING_TIMEOUT, || {
            board.read(RoverId(1)).is_some_and(|p| p.sampled_ns == seq)
        });
        if back {
            let _ = h.record(t0.elapsed().as_nanos().max(1) as u64);
        } else {
            lost += 1;
        }
        std::thread::sleep(o.interval);
    }
    stop.store(true, Ordering::Relaxed);
    let _ = echo.join();
    round_trip("in-process board (2 threads, doorbells)", &h, lost)
}

/// Board writes flat out from one thread while another reads each one it is woken for.
fn board_throughput(seconds: f64) -> Throughput {
    let (board, mut writers) = Board::new(1);
    let bells = Arc::new(Doorbells::new(1));
    let stop = Arc::new(AtomicBool::new(false));
    let reader = {
        let (board, bells, stop) = (Arc::clone(&board), Arc::clone(&bells), Arc::clone(&stop));
        std::thread::spawn(move || {
            let (mut seen, mut distinct) = (0, 0u64);
            while !stop.load(Ordering::Relaxed) {
                let deadline = Instant::now() + Duration::from_millis(50);
                let fresh = || board.read(RoverId(0)).is_some_and(|p| p.sampled_ns > seen);
                if bells.wait_until(RoverId(0), deadline, fresh) {
                    if let Some(p) = board.read(RoverId(0)) {
                        seen = p.sampled_ns;
                        distinct += 1;
                    }
                }
            }
            distinct
        })
    };
    let mut writer = writers.remove(0);
    let cpu0 = own_cpu_s();
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        sent += 1;
        writer.publish(Pose {
            sampled_ns: sent,
            ..Pose::default()
        });
        bells.ring(RoverId(0));
    }
    let wall = start.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let delivered = reader.join().unwrap_or(0);
    // Both threads are in this process: the CPU is split evenly as a stand-in.
    let cpu_us = (own_cpu_s() - cpu0) * 1e6;
    Throughput {
        path: "in-process board (latest value: a reader skips what it did not wake for)".into(),
        sent,
        delivered,
        delivered_per_s: delivered as f64 / wall,
        sender_cpu_us_per_pose: cpu_us / 2.0 / sent.max(1) as f64,
        receiver_cpu_us_per_pose: cpu_us / 2.0 / delivered.max(1) as f64,
    }
}

/// The far host: its process, and the line it prints when it is up.
struct Far {
    child: Child,
    /// Held open: the far host exits when it reads end of file (this process is gone).
    _stdin: Option<ChildStdin>,
}

impl Drop for Far {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_far(hosts: &Hosts, exe: &std::path::Path) -> Result<Far, ZenohBenchError> {
    let mut child = hosts
        .far_command(exe)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|cause| ZenohBenchError::Spawn {
            exe: exe.to_path_buf(),
            cause,
        })?;
    let stdout = child.stdout.take();
    let mut stderr = child.stderr.take();
    let far = Far {
        _stdin: child.stdin.take(),
        child,
    };
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        if let Some(out) = stdout {
            let _ = BufReader::new(out).read_line(&mut line);
        }
        let _ = tx.send(line);
    });
    match rx.recv_timeout(MEET_TIMEOUT) {
        Ok(line) if line.trim() == "ready" => Ok(far),
        other => {
            let mut far = far;
            let _ = far.child.kill();
            let mut err = String::new();
            if let Some(e) = stderr.as_mut() {
                let _ = e.read_to_string(&mut err);
            }
            Err(ZenohBenchError::Echo(format!(
                "did not say ready ({other:?}): {}",
                err.trim()
            )))
        }
    }
}

/// Runs every measurement; `progress` hears each line as it is measured.
pub fn run(
    o: &ZenohOptions,
    mut progress: impl FnMut(&str),
) -> Result<ZenohReport, ZenohBenchError> {
    let load_1m = load_average().map(|l| l[0]);
    let hosts = Hosts::make();
    progress(&format!("hosts: {}\n", hosts.describe()));
    progress(&header());
    let mut round_trips = vec![board_round_trip(o)];
    progress(&round_trip_line(&round_trips[0]));

    let far = start_far(&hosts, &o.exe)?;
    let (far_at, near_at) = hosts.endpoints();
    let session = open(near_at, Some(far_at))?;
    let (board, mut writers) = Board::new(1);
    let bells = Arc::new(Doorbells::new(1));
    let inbox = Inbox {
        board,
        bells: Arc::clone(&bells),
    };
    let writer = Mutex::new(writers.remove(0));
    let _pongs = session
        .declare_subscriber(PONG)
        .callback(move |s| {
            if let Some(seq) = seq_of(&s.payload().to_bytes()) {
                take_in(&writer, &bells, seq);
            }
        })
        .wait()
        .map_err(zenoh_err)?;
    let (count_tx, count_rx) = mpsc::channel::<Vec<u8>>();
    let count_tx = Mutex::new(count_tx);
    let _counts = session
        .declare_subscriber(COUNT)
        .callback(move |s| {
            let tx = count_tx.lock().unwrap_or_else(|p| p.into_inner());
            let _ = tx.send(s.payload().to_bytes().to_vec());
        })
        .wait()
        .map_err(zenoh_err)?;

    // Until the far host's subscriber is known here, a ping goes nowhere.
    let mut seq = 0u64;
    let met = Instant::now();
    loop {
        seq += 1;
        session
            .put(PING, ping_payload(seq))
            .wait()
            .map_err(zenoh_err)?;
        if inbox.wait(seq, Duration::from_millis(100)) {
            break;
        }
        if met.elapsed() > MEET_TIMEOUT {
            return Err(ZenohBenchError::Echo(format!(
                "no pong within {MEET_TIMEOUT:?} of the first ping"
            )));
        }
    }

    let mut wire = None;
    for (i, q) in SETTINGS.iter().enumerate() {
        let publisher = session
            .declare_publisher(PING)
            .express(q.express)
            .priority(q.priority)
            .congestion_control(q.congestion)
            .wait()
            .map_err(zenoh_err)?;
        let before = hosts.counters();
        let (mut h, mut lost) = (histogram(), 0);
        for _ in 0..o.pings {
            seq += 1;
            let t0 = Instant::now();
            publisher.put(ping_payload(seq)).wait().map_err(zenoh_err)?;
            if inbox.wait(seq, PING_TIMEOUT) {
                let _ = h.record(t0.elapsed().as_nanos().max(1) as u64);
            } else {
                lost += 1;
            }
            std::thread::sleep(o.interval);
        }
        if i == 0 {
            if let (Some(a), Some(b)) = (before, hosts.counters()) {
                let n = o.pings.max(1) as f64;
                wire = Some(((b[0] - a[0]) as f64 / n, (b[1] - a[1]) as f64 / n));
            }
        }
        round_trips.push(round_trip(&format!("zenoh: {}", q.name), &h, lost));
        progress(&round_trip_line(
            round_trips.last().unwrap_or_else(|| unreachable!()),
        ));
    }

    // Idle: what the sessions send when no pose is sent.
    let idle = Duration::from_secs(2);
    let before = hosts.counters();
    std::thread::sleep(idle);
    let wire = match (wire, before, hosts.counters()) {
        (Some((bytes, packets)), Some(a), Some(b)) => Some(Wire {
            bytes_per_pose: bytes,
            packets_per_pose: packets,
            idle_bytes_per_s: (b[0] - a[0]) as f64 / idle.as_secs_f64(),
            idle_packets_per_s: (b[1] - a[1]) as f64 / idle.as_secs_f64(),
        }),
        _ => None,
    };

    let mut throughput = vec![board_throughput(o.seconds)];
    progress(&throughput_line(&throughput[0]));
    for q in &SETTINGS[..2] {
        let t = flood(&session, q, o.seconds, &count_rx)?;
        progress(&throughput_line(&t));
        throughput.push(t);
    }
    drop(far);
    Ok(ZenohReport {
        hosts: hosts.describe(),
        machine: machine::this().line(),
        load_1m,
        round_trips,
        throughput,
        wire,
    })
}

/// Poses flat out for `seconds` with QoS `q`; the far host then says how many it got.
fn flood(
    session: &zenoh::Session,
    q: &Qos,
    seconds: f64,
    counts: &mpsc::Receiver<Vec<u8>>,
) -> Result<Throughput, ZenohBenchError> {
    let publisher = session
        .declare_publisher(FLOOD)
        .express(q.express)
        .priority(q.priority)
        .congestion_control(q.congestion)
        .wait()
        .map_err(zenoh_err)?;
    let cpu0 = own_cpu_s();
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        sent += 1;
        publisher
            .put(ping_payload(sent))
            .wait()
            .map_err(zenoh_err)?;
    }
    let wall = start.elapsed().as_secs_f64();
    let sender_cpu = own_cpu_s() - cpu0;
    // On the same priority as the flood, so it arrives after the flood's last pose.
    session
        .put(DONE, Vec::new())
        .priority(q.priority)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zenoh_err)?;
    let reply = counts
        .recv_timeout(MEET_TIMEOUT)
        .map_err(|_| ZenohBenchError::Echo("no count after the flood".into()))?;
    let (Some(delivered), Some(cpu_ns)) = (word(&reply, 0), word(&reply, 1)) else {
        return Err(ZenohBenchError::Echo(format!(
            "a count of {} bytes, not 16",
            reply.len()
        )));
    };
    Ok(Throughput {
        path: format!("zenoh: {}", q.name),
        sent,
        delivered,
        delivered_per_s: delivered as f64 / wall,
        sender_cpu_us_per_pose: sender_cpu * 1e6 / sent.max(1) as f64,
        receiver_cpu_us_per_pose: cpu_ns as f64 / 1e3 / delivered.max(1) as f64,
    })
}

fn word(bytes: &[u8], i: usize) -> Option<u64> {
    let b: [u8; 8] = bytes.get(i * 8..i * 8 + 8)?.try_into().ok()?;
    Some(u64::from_le_bytes(b))
}

/// `convoy bench zenoh-echo`: the far host. Sends every ping back with its QoS, counts
/// flood poses and answers a `done` with the count and its CPU time since the first one.
/// Runs until its standard input closes.
pub fn echo(listen: SocketAddr) -> Result<(), ZenohBenchError> {
    let session = open(listen, None)?;
    let s = session.clone();
    let _pings = session
        .declare_subscriber(PING)
        .callback(move |sample| {
            let _ = s
                .put(PONG, sample.payload().to_bytes().to_vec())
                .express(sample.express())
                .priority(sample.priority())
                .congestion_control(sample.congestion_control())
                .wait();
        })
        .wait()
        .map_err(zenoh_err)?;
    let count = Arc::new(AtomicU64::new(0));
    let cpu0 = Arc::new(Mutex::new(0.0f64));
    let (c, cpu) = (Arc::clone(&count), Arc::clone(&cpu0));
    let _flood = session
        .declare_subscriber(FLOOD)
        .callback(move |_| {
            if c.fetch_add(1, Ordering::Relaxed) == 0 {
                *cpu.lock().unwrap_or_else(|p| p.into_inner()) = own_cpu_s();
            }
        })
        .wait()
        .map_err(zenoh_err)?;
    let s = session.clone();
    let _done = session
        .declare_subscriber(DONE)
        .callback(move |_| {
            let n = count.swap(0, Ordering::Relaxed);
            let since = *cpu0.lock().unwrap_or_else(|p| p.into_inner());
            let cpu_ns = ((own_cpu_s() - since).max(0.0) * 1e9) as u64;
            let mut reply = n.to_le_bytes().to_vec();
            reply.extend_from_slice(&cpu_ns.to_le_bytes());
            let _ = s
                .put(COUNT, reply)
                .congestion_control(CongestionControl::Block)
                .wait();
        })
        .wait()
        .map_err(zenoh_err)?;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready").and_then(|()| out.flush());
    drop(out);
    let mut sink = Vec::new();
    let _ = std::io::stdin().read_to_end(&mut sink);
    Ok(())
}

fn header() -> String {
    format!(
        "{:<48} {:>7} {:>5} {:>10} {:>10} {:>10}\n",
        "round trip", "pings", "lost", "p50 us", "p99 us", "max us"
    )
}

fn round_trip_line(r: &RoundTrip) -> String {
    format!(
        "{:<48} {:>7} {:>5} {:>10.1} {:>10.1} {:>10.1}\n",
        r.path, r.pings, r.lost, r.p50_us, r.p99_us, r.max_us
    )
}

fn throughput_line(t: &Throughput) -> String {
    format!(
        "throughput {}: {} sent, {} delivered, {:.0}/s; CPU per pose: sender {:.2} us, receiver {:.2} us\n",
        t.path, t.sent, t.delivered, t.delivered_per_s, t.sender_cpu_us_per_pose, t.receiver_cpu_us_per_pose
    )
}

/// What follows the lines printed as they were measured.
pub fn tail(r: &ZenohReport) -> String {
    let mut s = String::new();
    if let Some(w) = &r.wire {
        s.push_str(&format!(
            "on the wire, one pose (57-byte record, Ethernet + IP + TCP + Zenoh): {:.1} bytes in {:.2} packets; idle (keep-alives): {:.0} bytes/s in {:.1} packets/s each way\n",
            w.bytes_per_pose, w.packets_per_pose, w.idle_bytes_per_s, w.idle_packets_per_s
        ));
    }
    let load = r.load_1m.map_or("unknown".into(), |l| format!("{l:.2}"));
    s.push_str(&format!(
        "{}; load average (1 min) at the start: {load}\n",
        r.machine
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ping_number_survives_the_pose_record() {
        for seq in [1, 77, u64::MAX / 3] {
            assert_eq!(seq_of(&ping_payload(seq)), Some(seq));
        }
        assert_eq!(seq_of(b"junk"), None);
    }

    #[test]
    fn the_board_answers_every_ping() {
        let o = ZenohOptions {
            exe: PathBuf::from("convoy"),
            pings: 50,
            interval: Duration::ZERO,
            seconds: 0.05,
        };
        let r = board_round_trip(&o);
        assert_eq!((r.pings, r.lost), (50, 0), "{r:?}");
        assert!(
            r.p50_us > 0.0 && r.p50_us <= r.p99_us && r.p99_us <= r.max_us,
            "{r:?}"
        );
        let t = board_throughput(0.05);
        assert!(
            t.sent > 0 && t.delivered > 0 && t.delivered <= t.sent,
            "{t:?}"
        );
    }
}
