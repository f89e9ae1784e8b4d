//! A real TCP proxy between the daemon and a simulator channel, which a test can stall or
//! make tamper with the simulator's replies: the way to make a channel misbehave without
//! touching the simulator itself.
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Turns one reply line from the simulator (with its `\n`) into the bytes the client gets.
pub type Tamper = Box<dyn FnMut(&[u8]) -> Vec<u8> + Send>;

pub struct Proxy {
    pub addr: SocketAddr,
    /// While set, replies from the simulator are read and thrown away.
    stalled: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    accept: Option<JoinHandle<()>>,
}

impl Proxy {
    /// Listens on an ephemeral loopback port and forwards every connection to `upstream`.
    pub fn start(upstream: SocketAddr, tamper: Option<Tamper>) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let addr = listener.local_addr().unwrap();
        let stalled = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let tamper = Arc::new(Mutex::new(tamper));
        let (st, sp) = (Arc::clone(&stalled), Arc::clone(&stop));
        let accept = std::thread::spawn(move || {
            while !sp.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((client, _)) => {
                        let Ok(server) = TcpStream::connect(upstream) else {
                            continue;
                        };
                        forward(
                            client,
                            server,
                            Arc::clone(&st),
                            Arc::clone(&sp),
                            Arc::clone(&tamper),
                        );
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        });
        Proxy {
            addr,
            stalled,
            stop,
            accept: Some(accept),
        }
    }

    pub fn stall(&self, on: bool) {
        self.stalled.store(on, Ordering::SeqCst);
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}

fn forward(
    client: TcpStream,
    server: TcpStream,
    stalled: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    tamper: Arc<Mutex<Option<Tamper>>>,
) {
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    let timeout = Some(Duration::from_millis(50));
    client.set_read_timeout(timeout).unwrap();
    server.set_read_timeout(timeout).unwrap();
    // Requests go through untouched.
    let (mut c_in, mut s_out) = (client.try_clone().unwrap(), server.try_clone().unwrap());
    let stop_up = Arc::clone(&stop);
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while !stop_up.load(Ordering::SeqCst) {
            match c_in.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    if s_out.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
                Err(e) if is_timeout(&e) => continue,
                Err(_) => break,
            }
        }
        let _ = s_out.shutdown(std::net::Shutdown::Both);
    });
    // Replies, line by line, dropped while stalled, tampered with if asked.
    let mut c_out = client;
    let mut s_in = BufReader::new(server);
    std::thread::spawn(move || {
        let mut line = Vec::new();
        while !stop.load(Ordering::SeqCst) {
            match s_in.read_until(b'\n', &mut line) {
                Ok(0) => break,
                Ok(_) if !line.ends_with(b"\n") => continue,
                Ok(_) => {
                    if !stalled.load(Ordering::SeqCst) {
                        let out = match tamper.lock().unwrap().as_mut() {
                            Some(t) => t(&line),
                            None => line.clone(),
                        };
                        if c_out.write_all(&out).is_err() {
                            break;
                        }
                    }
                    line.clear();
                }
                Err(e) if is_timeout(&e) => continue,
                Err(_) => break,
            }
        }
        let _ = c_out.shutdown(std::net::Shutdown::Both);
    });
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The simulator's current time, asked on a connection of our own.
pub fn sim_time(addr: &str) -> f64 {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s.write_all(b"World,time()\n").unwrap();
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).unwrap();
    line.trim()
        .strip_prefix("World,")
        .and_then(|v| v.strip_suffix(';'))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("bad time reply {line:?}"))
}

/// A proxy in front of `rover`'s channel of `sim` (its replies through `tamper`, if any),
/// and the `[[rover]]` lines of a chain of `followers` on `sim` with that rover's channel
/// through the proxy and every other one direct.
pub fn proxied_chain(
    sim: &super::SimProcess,
    rover: &str,
    followers: usize,
    tamper: Option<Tamper>,
) -> (Proxy, String) {
    let proxy = Proxy::start(sim.addrs[rover].parse().unwrap(), tamper);
    let port = proxy.addr.port();
    let ports = |n: &str| if n == rover { port } else { sim.port(n) };
    let rovers = super::chain_rovers(followers, Some(&ports));
    (proxy, rovers)
}
