//! The simulator's TCP side: one listener per channel port, one thread per client, a paced physics thread.
//!
//! The world sits behind one mutex: physics steps and client requests are short, and a
//! single lock keeps every reply consistent with one instant of simulated time.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, LineWriter, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use tracing::{debug, info, warn};

use super::world::{World, PHYSICS_STEP_S};
use crate::config::{Config, RoverId};
use crate::wire::{Action, LineReader, ReadError, Reply, Request, WORLD_INSTANCE};

/// Stack of every simulator thread: a request needs a few KiB, and a chain of 256 has
/// over 500 simulator threads, which the default 2 MiB would make needlessly large.
pub const THREAD_STACK_BYTES: usize = 256 * 1024;

/// An idle listener polls for connections at this interval, doubling up to the maximum:
/// with one listener per rover, 257 listeners polling every 10 ms cost more CPU than the
/// whole chain's traffic.
const ACCEPT_POLL_MIN: Duration = Duration::from_millis(10);
const ACCEPT_POLL_MAX: Duration = Duration::from_millis(100);

/// How the simulator runs, beyond what the config says.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// Overrides `[simulator] time_scale`.
    pub time_scale: Option<f64>,
    /// Append every wheel command a client sends, as CSV (`time_s,rover,left,right`).
    pub command_log: Option<PathBuf>,
    /// Overrides `[simulator] lockstep`: no physics thread; the world advances only on
    /// `World,step(n)`.
    pub lockstep: Option<bool>,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot listen on {addr}: {source}")]
    Bind { addr: SocketAddr, source: io::Error },
    #[error("cannot open the command log {path}: {source}")]
    CommandLog { path: PathBuf, source: io::Error },
    #[error("cannot start a simulator thread: {0}")]
    Thread(io::Error),
}

/// A running simulator; dropping it (or `stop`) ends every thread.
pub struct SimHandle {
    /// The address each rover's channel listens on, indexed by `RoverId`.
    addrs: Vec<SocketAddr>,
    world: Arc<Mutex<World>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl SimHandle {
    pub fn addr(&self, id: RoverId) -> SocketAddr {
        self.addrs[id.0]
    }

    pub fn addrs(&self) -> &[SocketAddr] {
        &self.addrs
    }

    /// A snapshot of the world, for tests.
    pub fn world(&self) -> World {
        self.world.lock().clone()
    }

    /// Blocks until `shutdown` is set, then stops.
    pub fn run_until(self, shutdown: &AtomicBool) {
        while !shutdown.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.stop();
    }

    pub fn stop(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

/// Shared by every client thread.
struct Shared {
    world: Arc<Mutex<World>>,
    /// One file for all clients so the order of commands is the order they were applied.
    command_log: Option<Mutex<LineWriter<File>>>,
    stop: Arc<AtomicBool>,
    lockstep: bool,
}

/// Binds every channel and starts the physics thread.
pub fn start(cfg: &Config, opts: &SimOptions) -> Result<SimHandle, SimError> {
    let time_scale = opts.time_scale.unwrap_or(cfg.simulator.time_scale);
    let lockstep = opts.lockstep.unwrap_or(cfg.simulator.lockstep);
    let world = Arc::new(Mutex::new(World::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let command_log = match &opts.command_log {
        None => None,
        Some(path) => {
            let mut f = File::create(path).map_err(|source| SimError::CommandLog {
                path: path.clone(),
                source,
            })?;
            writeln!(f, "time_s,rover,left,right").map_err(|source| SimError::CommandLog {
                path: path.clone(),
                source,
            })?;
            Some(Mutex::new(LineWriter::new(f)))
        }
    };
    let shared = Arc::new(Shared {
        world: Arc::clone(&world),
        command_log,
        stop: Arc::clone(&stop),
        lockstep,
    });

    // Rovers that share a port share a listener; each port-0 rover gets its own ephemeral one
    // unless the config puts everyone on one channel.
    let mut groups: BTreeMap<(u16, usize), Vec<RoverId>> = BTreeMap::new();
    for r in &cfg.topology.rovers {
        let key = if r.port == 0 && !cfg.simulator.shared_port {
            (0, r.id.0)
        } else {
            (r.port, 0)
        };
        groups.entry(key).or_default().push(r.id);
    }
    let mut addrs = vec![SocketAddr::new(cfg.simulator.host, 0); cfg.topology.rovers.len()];
    let mut threads = Vec::new();
    for ((port, _), ids) in groups {
        let want = SocketAddr::new(cfg.simulator.host, port);
        let listener =
            TcpListener::bind(want).map_err(|source| SimError::Bind { addr: want, source })?;
        let local = listener
            .local_addr()
            .map_err(|source| SimError::Bind { addr: want, source })?;
        listener
            .set_nonblocking(true)
            .map_err(|source| SimError::Bind { addr: want, source })?;
        let names: Vec<&str> = ids
            .iter()
            .map(|id| cfg.topology.get(*id).name.as_str())
            .collect();
        info!(addr = %local, rovers = ?names, "channel listening");
        for id in &ids {
            addrs[id.0] = local;
        }
        let shared = Arc::clone(&shared);
        threads.push(
            std::thread::Builder::new()
                .name(format!("sim-listen-{}", local.port()))
                .stack_size(THREAD_STACK_BYTES)
                .spawn(move || accept_loop(listener, shared))
                .map_err(SimError::Thread)?,
        );
    }

    if lockstep {
        info!("lockstep: the world advances only on World,step(n)");
    } else {
        let physics_world = Arc::clone(&world);
        let physics_stop = Arc::clone(&stop);
        threads.push(
            std::thread::Builder::new()
                .name("sim-physics".into())
                .stack_size(THREAD_STACK_BYTES)
                .spawn(move || physics_loop(physics_world, physics_stop, time_scale))
                .map_err(SimError::Thread)?,
        );
    }
    Ok(SimHandle {
        addrs,
        world,
        stop,
        threads,
    })
}

/// Steps the world at 0.02 s of simulated time per step, paced to the wall clock.
fn physics_loop(world: Arc<Mutex<World>>, stop: Arc<AtomicBool>, time_scale: f64) {
    let step_wall = Duration::from_secs_f64(PHYSICS_STEP_S / time_scale);
    let start = Instant::now();
    let mut steps: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let due = start + step_wall.mul_f64(steps as f64 + 1.0);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        // Catch up after a stall, but never more than a quarter second of world time at once.
        let behind = (Instant::now()
            .saturating_duration_since(start)
            .as_secs_f64()
            / step_wall.as_secs_f64()) as u64;
        let todo = behind
            .saturating_sub(steps)
            .clamp(1, (0.25 / PHYSICS_STEP_S) as u64);
        {
            let mut w = world.lock();
            for _ in 0..todo {
                w.step(PHYSICS_STEP_S);
            }
        }
        steps += todo;
        if behind > steps + 50 {
            debug!(
                behind,
                steps, "physics fell behind the wall clock; skipping ahead"
            );
            steps = behind;
        }
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let mut clients = Vec::new();
    let mut idle = ACCEPT_POLL_MIN;
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                idle = ACCEPT_POLL_MIN;
                let shared = Arc::clone(&shared);
                match std::thread::Builder::new()
                    .name(format!("sim-client-{}", peer.port()))
                    .stack_size(THREAD_STACK_BYTES)
                    .spawn(move || serve_client(stream, peer, shared))
                {
                    Ok(h) => clients.push(h),
                    Err(e) => {
                        warn!(%peer, error = %e, "cannot start a client thread; dropping client")
                    }
                }
                clients.retain(|h: &JoinHandle<()>| !h.is_finished());
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(idle);
                idle = (idle * 2).min(ACCEPT_POLL_MAX);
            }
            Err(e) => {
                warn!(error = %e, "accept failed");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    for h in clients {
        let _ = h.join();
    }
}

fn serve_client(stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) {
    debug!(%peer, "client connected");
    let _ = stream.set_nodelay(true);
    if stream.set_nonblocking(false).is_err()
        || stream
            .set_read_timeout(Some(Duration::from_millis(50)))
            .is_err()
    {
        return;
    }
    let mut writer = match stream.try_clone() {
        Ok(w) => w,
        Err(_) => return,
    };
    let _ = writer.set_write_timeout(Some(Duration::from_millis(500)));
    let mut reader = LineReader::new(stream);
    while !shared.stop.load(Ordering::Relaxed) {
        let line = match reader.read_line() {
            Ok(line) => line,
            Err(e) if e.is_timeout() => continue,
            Err(ReadError::Closed) => break,
            Err(ReadError::Wire(e)) => {
                warn!(%peer, error = %e, "bad line from client; ignored");
                continue;
            }
            Err(ReadError::Io(e)) => {
                debug!(%peer, error = %e, "client read failed");
                break;
            }
        };
        let request = match Request::parse(&line) {
            Ok(r) => r,
            Err(e) => {
                warn!(%peer, error = %e, "malformed request; no reply");
                continue;
            }
        };
        if let Some(reply) = handle(&shared, &request, &peer) {
            if let Err(e) = writer.write_all(reply.as_bytes()) {
                debug!(%peer, error = %e, "client write failed");
                break;
            }
        }
    }
    debug!(%peer, "client gone");
}

/// Applies one request to the world and returns the reply line, if the action has one.
fn handle(shared: &Shared, request: &Request, peer: &SocketAddr) -> Option<String> {
    let (instance, action) = match request {
        Request::Ready => {
            shared.world.lock().start_leader();
            info!(%peer, "ready: the Leader starts");
            return Some("ready\n".to_string());
        }
        Request::Call { instance, action } => (instance, action),
    };
    if instance == WORLD_INSTANCE {
        return handle_world(shared, action, peer);
    }
    let mut w = shared.world.lock();
    let Some(id) = w.id_of(instance) else {
        warn!(%peer, instance = %instance, "request for an unknown instance; no reply");
        return None;
    };
    let values = match action {
        Action::Gps => {
            let (x, z) = w.gps(id);
            vec![x, z]
        }
        Action::GetCompass => {
            if id.0 == 0 {
                // SimGen's Leader has no compass.
                warn!(%peer, instance = %instance, "the Leader has no compass; no reply");
                return None;
            }
            vec![w.compass(id)]
        }
        Action::Distance => match w.distance(id) {
            Some(d) => vec![d],
            None => {
                warn!(%peer, instance = %instance, "no rover to measure a distance to; no reply");
                return None;
            }
        },
        Action::SetLrPower { left, right } => {
            w.set_power(id, *left, *right);
            log_command(shared, w.time_s(), instance, *left, *right);
            return None;
        }
        Action::SetForwardPower(p) => {
            w.set_forward_power(id, *p);
            log_command(shared, w.time_s(), instance, *p, *p);
            return None;
        }
        Action::IncrementPower(p) => {
            w.increment_power(id, *p);
            return None;
        }
        Action::Break(x) => {
            w.brake(id, *x);
            log_command(shared, w.time_s(), instance, 0.0, 0.0);
            return None;
        }
        Action::Step(_) | Action::Time => {
            warn!(%peer, instance = %instance, action = action.name(), "only the World instance has this action; no reply");
            return None;
        }
    };
    Some(Reply::new(instance.clone(), values).to_line())
}

/// The lockstep extension: `World,step(n)` and `World,time()`, both answered `World,t;`.
fn handle_world(shared: &Shared, action: &Action, peer: &SocketAddr) -> Option<String> {
    let t = match action {
        Action::Time => shared.world.lock().time_s(),
        Action::Step(n) if shared.lockstep => {
            let mut w = shared.world.lock();
            for _ in 0..*n {
                w.step(PHYSICS_STEP_S);
            }
            w.time_s()
        }
        Action::Step(_) => {
            warn!(%peer, "World,step() needs lockstep mode, which this simulator is not in; no reply");
            return None;
        }
        other => {
            warn!(%peer, action = other.name(), "the World instance only has step() and time(); no reply");
            return None;
        }
    };
    Some(Reply::new(WORLD_INSTANCE, vec![t]).to_line())
}

fn log_command(shared: &Shared, t: f64, rover: &str, left: f64, right: f64) {
    if let Some(log) = &shared.command_log {
        if let Err(e) = writeln!(log.lock(), "{t:.3},{rover},{left},{right}") {
            warn!(error = %e, "cannot write the command log");
        }
    }
}
