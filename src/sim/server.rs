//! The simulator's TCP side: one listener per channel port, one acceptor thread for all of them, one thread per client, a paced physics thread.
//!
//! The world sits behind one mutex: physics steps and client requests are short, and a
//! single lock keeps every reply consistent with one instant of simulated time; no lock is
//! held while a socket is read or written.
//!
//! A client cannot hurt the others: lines are at most 4 KiB and an unfinished line holds at
//! most 4 KiB + 1 byte; each channel serves at most [`MAX_CLIENTS_PER_CHANNEL`] clients at a
//! time (more are closed at once); a client that stops in the middle of a line is dropped
//! after [`MID_LINE_TIMEOUT`]; one that does not read its replies is dropped when a write
//! times out; one that floods bad input is read slowly; bad lines get a few log lines per
//! second, not one each. No message touches
//! the file system or runs anything: the command log is opened by the command line only.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, LineWriter, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use tracing::{debug, info, warn};

use super::world::{World, PHYSICS_STEP_S};
use crate::config::{Config, RoverId};
use crate::thread::spawn_named;
use crate::wire::{
    Action, LineReader, LogBudget, ReadError, Reply, Request, WireError, WORLD_INSTANCE,
};

/// Clients one channel serves at once; a connection beyond this is closed on accept.
pub const MAX_CLIENTS_PER_CHANNEL: usize = 64;
/// A client that has sent part of a line and nothing more for this long is dropped.
pub const MID_LINE_TIMEOUT: Duration = Duration::from_secs(10);
/// A client that sends more than this many bytes in a second without one request that
/// could be handled is flooding: its reads are slowed down (by [`FLOOD_READ_PAUSE`]) until
/// a second goes by in which it makes a request that can be handled. A daemon sends about
/// 1 KB a second.
pub const FLOOD_BYTES_PER_S: u64 = 256 * 1024;
const FLOOD_READ_PAUSE: Duration = Duration::from_millis(20);
/// `World,step(n)` holds the world's lock while it steps; this many steps (10 s simulated,
/// the longest control period) is the most one request may ask for.
pub const MAX_STEPS_PER_REQUEST: u32 = 500;
/// Longest a client thread waits on its socket before checking the stop flag again.
const CLIENT_READ_WAIT: Duration = Duration::from_millis(50);
/// A client that does not read its replies is dropped once a write has waited this long.
const CLIENT_WRITE_TIMEOUT: Duration = Duration::from_millis(500);

/// The acceptor waits this long in poll(2) before checking the stop flag again. One thread
/// waits on every listener at once and wakes the moment a client connects: one listener
/// thread per rover, each polling with a sleep, woke 257 threads up to ten times a second
/// in a chain of 256 and made a new client wait up to a sleep for its first reply.
const ACCEPT_WAIT_MS: libc::c_int = 50;
/// How long a full channel waits for finished client threads before refusing a client.
const CAP_GRACE: Duration = Duration::from_millis(100);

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

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot listen on {addr}: {cause}")]
    Bind { addr: SocketAddr, cause: io::Error },
    #[error("cannot open the command log {path}: {cause}")]
    CommandLog { path: PathBuf, cause: io::Error },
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
    /// SimGen's one message per frame per channel, when `[simulator] frame_ms` asks for it.
    frames: Option<super::frame::Frames>,
    /// Contact log lines of lockstep steps (the physics thread has its own).
    contact_log: Mutex<LogBudget>,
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
            let mut f = File::create(path).map_err(|cause| SimError::CommandLog {
                path: path.clone(),
                cause,
            })?;
            writeln!(f, "time_s,rover,left,right").map_err(|cause| SimError::CommandLog {
                path: path.clone(),
                cause,
            })?;
            Some(Mutex::new(LineWriter::new(f)))
        }
    };
    let shared = Arc::new(Shared {
        world: Arc::clone(&world),
        command_log,
        stop: Arc::clone(&stop),
        lockstep,
        // Frames pace the wall clock; a lockstep world (from --lockstep) has none.
        frames: super::frame::Frames::new(cfg.simulator.frame, time_scale).filter(|_| !lockstep),
        contact_log: Mutex::new(LogBudget::default()),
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
    let mut listeners = Vec::new();
    for ((port, _), ids) in groups {
        let want = SocketAddr::new(cfg.simulator.host, port);
        let listener =
            TcpListener::bind(want).map_err(|cause| SimError::Bind { addr: want, cause })?;
        let local = listener
            .local_addr()
            .map_err(|cause| SimError::Bind { addr: want, cause })?;
        listener
            .set_nonblocking(true)
            .map_err(|cause| SimError::Bind { addr: want, cause })?;
        let names: Vec<&str> = ids
            .iter()
            .map(|id| cfg.topology.get(*id).name.as_str())
            .collect();
        info!(addr = %local, rovers = ?names, "channel listening");
        for id in &ids {
            addrs[id.0] = local;
        }
        listeners.push(listener);
    }
    {
        let shared = Arc::clone(&shared);
        threads.push(
            spawn_named("sim-accept", move || accept_loop(listeners, shared))
                .map_err(SimError::Thread)?,
        );
    }

    if lockstep {
        info!("lockstep: the world advances only on World,step(n)");
    } else {
        let physics_world = Arc::clone(&world);
        let physics_stop = Arc::clone(&stop);
        threads.push(
            spawn_named("sim-physics", move || {
                physics_loop(physics_world, physics_stop, time_scale)
            })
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
    let mut contact_log = LogBudget::default();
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
                log_contacts(&w, &mut contact_log);
                log_timeouts(&w);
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

/// Accepts the clients of every channel on one thread: poll(2) on all listeners, then
/// each ready listener's pending connections, each channel capped at
/// [`MAX_CLIENTS_PER_CHANNEL`] live clients.
fn accept_loop(listeners: Vec<TcpListener>, shared: Arc<Shared>) {
    let mut clients: Vec<Vec<JoinHandle<()>>> = listeners.iter().map(|_| Vec::new()).collect();
    let mut fds: Vec<libc::pollfd> = listeners
        .iter()
        .map(|l| libc::pollfd {
            fd: l.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let mut refusals = LogBudget::default();
    while !shared.stop.load(Ordering::Relaxed) {
        // SAFETY: `fds` is a live, correctly sized array of pollfd, whose descriptors stay
        // open for as long as `listeners` lives (this whole function).
        let rc = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ACCEPT_WAIT_MS) };
        if rc < 0 {
            let e = io::Error::last_os_error();
            if e.kind() != io::ErrorKind::Interrupted {
                warn!(error = %e, "poll on the listeners failed");
                std::thread::sleep(Duration::from_millis(10));
            }
            continue;
        }
        for (i, listener) in listeners.iter().enumerate() {
            if fds[i].revents == 0 {
                continue;
            }
            fds[i].revents = 0;
            // Every connection waiting on this listener (it is non-blocking).
            loop {
                match listener.accept() {
                    Ok((stream, peer)) => {
                        admit(stream, peer, &mut clients[i], &mut refusals, &shared)
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) => {
                        warn!(error = %e, "accept failed");
                        break;
                    }
                }
            }
        }
    }
    for h in clients.into_iter().flatten() {
        let _ = h.join();
    }
}

/// Starts a client's thread, unless its channel already serves the most it may.
fn admit(
    stream: TcpStream,
    peer: SocketAddr,
    clients: &mut Vec<JoinHandle<()>>,
    refusals: &mut LogBudget,
    shared: &Arc<Shared>,
) {
    clients.retain(|h| !h.is_finished());
    // A burst of connections accepted at once holds many that their clients already
    // closed: give those threads a moment to see the end of their stream before refusing
    // a live client.
    let grace = Instant::now() + CAP_GRACE;
    while clients.len() >= MAX_CLIENTS_PER_CHANNEL && Instant::now() < grace {
        std::thread::sleep(Duration::from_millis(1));
        clients.retain(|h| !h.is_finished());
    }
    if clients.len() >= MAX_CLIENTS_PER_CHANNEL {
        if let Some(left_out) = refusals.admit(Instant::now()) {
            warn!(%peer, max = MAX_CLIENTS_PER_CHANNEL, left_out, "too many clients on this channel; connection closed");
        }
        return;
    }
    let shared = Arc::clone(shared);
    match spawn_named(format!("sim-client-{}", peer.port()), move || {
        serve_client(stream, peer, shared)
    }) {
        Ok(h) => clients.push(h),
        Err(e) => warn!(%peer, error = %e, "cannot start a client thread; dropping client"),
    }
}

/// One client connection's protocol: framed lines in, reply lines out. The socket stays
/// outside, so the same code is what the property tests feed.
struct Session {
    peer: SocketAddr,
    /// Bad lines get a log line each only up to a budget.
    log_budget: LogBudget,
    /// Requests handled (not refused), so the socket loop can tell a client from a flood.
    handled: u64,
}

impl Session {
    fn new(peer: SocketAddr) -> Self {
        Self {
            peer,
            log_budget: LogBudget::default(),
            handled: 0,
        }
    }

    /// Handles one framed line (or a framing error) and returns the reply, if any.
    fn on_line(&mut self, shared: &Shared, item: Result<String, WireError>) -> Option<String> {
        let outcome = item
            .and_then(|line| Request::parse(&line))
            .map_err(|e| format!("bad line from client: {e}"))
            .and_then(|request| handle(shared, &request, &self.peer));
        match outcome {
            Ok(reply) => {
                self.handled += 1;
                reply
            }
            Err(why) => {
                if let Some(left_out) = self.log_budget.admit(Instant::now()) {
                    warn!(peer = %self.peer, %why, left_out, "request ignored; no reply");
                }
                None
            }
        }
    }
}

/// A client's socket as its thread reads it: counts the bytes, and while `slow` is set
/// pauses before every read, so a client that floods junk costs the simulator (and the
/// other clients) almost nothing: at most 4 KiB per pause.
struct ClientReader {
    stream: TcpStream,
    bytes: u64,
    slow: bool,
}

impl io::Read for ClientReader {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.slow {
            std::thread::sleep(FLOOD_READ_PAUSE);
        }
        let n = self.stream.read(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
}

fn serve_client(stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) {
    debug!(%peer, "client connected");
    let _ = stream.set_nodelay(true);
    let channel = stream.local_addr().map_or(0, |a| a.port());
    if stream.set_nonblocking(false).is_err()
        || stream.set_read_timeout(Some(CLIENT_READ_WAIT)).is_err()
    {
        return;
    }
    let mut writer = match stream.try_clone() {
        Ok(w) => w,
        Err(_) => return,
    };
    if writer
        .set_write_timeout(Some(CLIENT_WRITE_TIMEOUT))
        .is_err()
    {
        return;
    }
    let mut reader = LineReader::new(ClientReader {
        stream,
        bytes: 0,
        slow: false,
    });
    let mut session = Session::new(peer);
    // Last time the client was between lines or finished one.
    let mut progress = Instant::now();
    // What the client sent in the current second, to tell a flood of junk from a client.
    let mut window = (Instant::now(), 0u64, 0u64);
    while !shared.stop.load(Ordering::Relaxed) {
        // Bounded even while a client streams bytes without a newline.
        let read = reader.read_line_until(Some(Instant::now() + CLIENT_READ_WAIT));
        let now = Instant::now();
        if now.saturating_duration_since(window.0) >= Duration::from_secs(1) {
            // Slowed down once it floods; back to full speed once it makes a request.
            let behaved = session.handled > window.2;
            let flooded = reader.get_ref().bytes - window.1 > FLOOD_BYTES_PER_S;
            let junk = !behaved && (flooded || reader.get_ref().slow);
            match (junk, reader.get_ref().slow) {
                (true, false) => {
                    warn!(%peer, "client floods bad input: its reads are slowed down")
                }
                (false, true) => info!(%peer, "client behaves again: reads at full speed"),
                _ => {}
            }
            reader.get_mut().slow = junk;
            window = (now, reader.get_ref().bytes, session.handled);
        }
        let item = match read {
            Ok(line) => Ok(line),
            Err(ReadError::Wire(e)) => Err(e),
            Err(e) if e.is_timeout() => {
                if !reader.is_mid_line() {
                    progress = Instant::now();
                } else if progress.elapsed() > MID_LINE_TIMEOUT {
                    info!(%peer, after = ?MID_LINE_TIMEOUT, "client stopped in the middle of a line; dropped");
                    break;
                }
                continue;
            }
            Err(ReadError::Closed) => break,
            Err(ReadError::Io(e)) => {
                debug!(%peer, error = %e, "client read failed");
                break;
            }
        };
        progress = Instant::now();
        if let Some(frames) = &shared.frames {
            frames.wait(channel);
        }
        if let Some(reply) = session.on_line(&shared, item) {
            if let Err(e) = writer.write_all(reply.as_bytes()) {
                debug!(%peer, error = %e, "client write failed (not reading its replies?); dropped");
                break;
            }
        }
    }
    debug!(%peer, "client gone");
}

/// Applies one request to the world: `Ok(Some(reply))`, `Ok(None)` for an action without a
/// reply, or why the request was refused (it gets no reply either).
fn handle(shared: &Shared, request: &Request, peer: &SocketAddr) -> Result<Option<String>, String> {
    let (instance, action) = match request {
        Request::Ready => {
            let mut w = shared.world.lock();
            if !w.leader_started() {
                info!(%peer, "ready: the Leader starts");
            }
            w.start_leader();
            return Ok(Some("ready\n".to_string()));
        }
        Request::Call { instance, action } => (instance, action),
    };
    if instance == WORLD_INSTANCE {
        return handle_world(shared, action).map(Some);
    }
    let mut w = shared.world.lock();
    let Some(id) = w.id_of(instance) else {
        return Err(format!("unknown instance {instance:?}"));
    };
    if w.is_intruder(id) && !action.has_reply() {
        return Err(format!(
            "{instance} is an intruder: it drives its [[intruder]] script, nobody commands it"
        ));
    }
    let values = match action {
        Action::Gps => {
            let (x, z) = w.gps(id);
            vec![x, z]
        }
        Action::GetCompass => {
            if id.0 == 0 {
                return Err(format!("{instance} is the Leader, which has no compass"));
            }
            vec![w.compass(id)]
        }
        Action::Contacts => vec![w.contacts(id, 0) as f64],
        Action::Scan => w.scan(id, 0).to_vec(),
        Action::Distance => match w.distance(id) {
            Some(d) => vec![d],
            None => return Err(format!("{instance} has no rover to measure a distance to")),
        },
        Action::SetLrPower { left, right } => {
            w.set_power(id, *left, *right);
            log_command(shared, w.time_s(), instance, *left, *right);
            return Ok(None);
        }
        Action::SetForwardPower(p) => {
            w.set_forward_power(id, *p);
            log_command(shared, w.time_s(), instance, *p, *p);
            return Ok(None);
        }
        Action::IncrementPower(p) => {
            w.increment_power(id, *p);
            return Ok(None);
        }
        Action::Break(x) => {
            w.brake(id, *x);
            log_command(shared, w.time_s(), instance, 0.0, 0.0);
            return Ok(None);
        }
        Action::Step(_) | Action::Time => {
            return Err(format!(
                "{}() is an action of the World instance only",
                action.name()
            ));
        }
    };
    Ok(Some(Reply::new(instance.clone(), values).to_line()))
}

/// The lockstep extension: `World,step(n)` and `World,time()`, both answered `World,t;`.
fn handle_world(shared: &Shared, action: &Action) -> Result<String, String> {
    let t = match action {
        Action::Time => shared.world.lock().time_s(),
        Action::Contacts => {
            let w = shared.world.lock();
            (w.total_contacts(0) + w.total_rock_contacts(0)) as f64
        }
        Action::Step(n) if *n > MAX_STEPS_PER_REQUEST => {
            return Err(format!(
                "World,step({n}): at most {MAX_STEPS_PER_REQUEST} steps per request"
            ))
        }
        Action::Step(n) if shared.lockstep => {
            let mut w = shared.world.lock();
            let mut budget = shared.contact_log.lock();
            for _ in 0..*n {
                w.step(PHYSICS_STEP_S);
                log_contacts(&w, &mut budget);
                log_timeouts(&w);
            }
            w.time_s()
        }
        Action::Step(_) => {
            return Err(
                "World,step() needs lockstep mode, which this simulator is not in".to_string(),
            )
        }
        other => {
            return Err(format!(
                "the World instance only has step(), time() and contacts(), not {}()",
                other.name()
            ))
        }
    };
    Ok(Reply::new(WORLD_INSTANCE, vec![t]).to_line())
}

/// Logs the contacts the last step began, a few a second.
fn log_contacts(w: &World, budget: &mut LogBudget) {
    for c in w.contacts_begun() {
        if let Some(left_out) = budget.admit(Instant::now()) {
            info!(
                a = w.name(c.a),
                b = w.name(c.b),
                time_s = c.time_s,
                impulse = c.impulse,
                contacts_so_far = w.total_contacts(0),
                left_out,
                "contact between rovers"
            );
        }
    }
}

/// Says which rovers `[simulator] command_timeout_ms` stopped in the last step (at most
/// once per rover per silence, so no budget is needed).
fn log_timeouts(w: &World) {
    for &(id, last_command_s, stopped_s) in w.timed_out() {
        warn!(
            rover = w.name(id),
            stopped_s,
            last_command_s,
            "command timeout: no wheel command for too long; rover stopped (setLRPower(0,0))"
        );
    }
}

fn log_command(shared: &Shared, t: f64, rover: &str, left: f64, right: f64) {
    if let Some(log) = &shared.command_log {
        if let Err(e) = writeln!(log.lock(), "{t:.3},{rover},{left},{right}") {
            warn!(error = %e, "cannot write the command log");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::LineBuffer;
    use proptest::prelude::*;

    fn shared() -> Shared {
        let cfg = crate::config::default_config();
        Shared {
            world: Arc::new(Mutex::new(World::new(&cfg))),
            command_log: None,
            stop: Arc::new(AtomicBool::new(false)),
            lockstep: true,
            frames: None,
            contact_log: Mutex::new(LogBudget::default()),
        }
    }

    fn peer() -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], 1))
    }

    fn feed(
        session: &mut Session,
        shared: &Shared,
        buf: &mut LineBuffer,
        bytes: &[u8],
    ) -> Vec<String> {
        buf.push(bytes);
        std::iter::from_fn(|| buf.next_line())
            .filter_map(|item| session.on_line(shared, item))
            .collect()
    }

    #[test]
    fn a_huge_step_is_refused_not_run() {
        let s = shared();
        let mut session = Session::new(peer());
        let mut buf = LineBuffer::new();
        let t = std::time::Instant::now();
        let replies = feed(
            &mut session,
            &s,
            &mut buf,
            b"World,step(4294967295)\nWorld,step(2)\n",
        );
        assert!(t.elapsed() < Duration::from_secs(1));
        assert_eq!(replies, vec!["World,0.04;\n".to_string()]);
    }

    #[test]
    fn refusals_get_no_reply() {
        let s = shared();
        let mut session = Session::new(peer());
        let mut buf = LineBuffer::new();
        let replies = feed(
            &mut session,
            &s,
            &mut buf,
            b"Ghost,GPS()\nLeader,getCompass()\nRover,time()\n\xff\nRover,GPS\nready\n",
        );
        assert_eq!(replies, vec!["ready\n".to_string()]);
    }

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(256, "tests/fixtures/proptest/sim-server.txt"))]

        /// The simulator's reader: any bytes in any chunks, and the next good request after
        /// them is answered; every reply it ever gives is well formed.
        #[test]
        fn any_bytes_then_a_good_request_is_answered(
            bytes in prop::collection::vec(
                prop_oneof![
                    4 => any::<u8>().prop_map(|b| vec![b]),
                    2 => Just(b"\n".to_vec()),
                    1 => Just(b"Rover,GPS()\n".to_vec()),
                    1 => Just(b"Rover,setLRPower(NaN,1)\n".to_vec()),
                    1 => Just(b"World,step(3)\n".to_vec()),
                    1 => Just(b"Leader,Distance()\r\n".to_vec()),
                    1 => Just(vec![b'(' ; 5000]),
                ],
                0..40,
            ).prop_map(|v| v.concat()),
            sizes in prop::collection::vec(1usize..6000, 1..6),
        ) {
            let s = shared();
            let mut session = Session::new(peer());
            let mut buf = LineBuffer::new();
            let mut replies = Vec::new();
            let mut rest = &bytes[..];
            let mut i = 0;
            while !rest.is_empty() {
                let n = sizes[i % sizes.len()].min(rest.len());
                replies.extend(feed(&mut session, &s, &mut buf, &rest[..n]));
                rest = &rest[n..];
                i += 1;
            }
            let last = feed(&mut session, &s, &mut buf, b"\nRover,GPS()\n");
            for r in replies.iter().chain(&last) {
                prop_assert!(r.ends_with('\n'));
                let line = r.trim_end();
                prop_assert!(line == "ready" || Reply::parse(line).is_ok(), "{:?}", r);
            }
            let reply = Reply::parse(last.last().map(String::as_str).unwrap_or("").trim_end());
            let reply = reply.map_err(|e| TestCaseError::fail(format!("{e}")))?;
            prop_assert_eq!(reply.instance.as_str(), "Rover");
            prop_assert_eq!(reply.values.len(), 2);
        }
    }
}
