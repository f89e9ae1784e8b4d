//! A client that behaves like the original Python controller talks to `convoy sim`:
//! one message per write, at least 10 ms between messages, `ready` first on the Leader's
//! channel; one rover per port, or everyone on one port.
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use common::*;
use convoy::control::SeedGains;
use convoy::control::{Observation, SeedLaw};

/// One socket, used the way the Python client used it.
struct PyClient {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
}

impl PyClient {
    fn connect(addr: &str) -> PyClient {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        stream.set_nodelay(true).unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        PyClient { stream, reader }
    }

    /// One message per write, then the 10 ms pause the original always made.
    fn send(&mut self, msg: &str) {
        self.stream
            .write_all(format!("{msg}\n").as_bytes())
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }

    fn ask(&mut self, instance: &str, action: &str) -> Vec<f64> {
        self.send(&format!("{instance},{action}"));
        let mut line = String::new();
        self.reader.read_line(&mut line).unwrap();
        let body = line
            .strip_suffix('\n')
            .and_then(|l| l.strip_suffix(';'))
            .unwrap_or_else(|| panic!("reply not ended by ';' and newline: {line:?}"));
        let mut parts = body.split(',');
        assert_eq!(
            parts.next(),
            Some(instance),
            "reply for the wrong instance: {line:?}"
        );
        let values: Vec<f64> = parts
            .map(|p| {
                p.parse::<f64>()
                    .unwrap_or_else(|_| panic!("non-numeric value in {line:?}"))
            })
            .collect();
        assert!(
            !values.is_empty() && values.iter().all(|v| v.is_finite()),
            "{line:?}"
        );
        values
    }
}

/// Drives the pair for `sim_seconds` of simulated time; returns (requests, Rover's path
/// length). Every request is answered: `ask` waits for its reply and checks its shape.
fn drive(
    leader: &mut PyClient,
    rover: Option<&mut PyClient>,
    time_scale: f64,
    sim_seconds: f64,
) -> (usize, f64) {
    leader.send("ready");
    let mut confirmation = String::new();
    leader.reader.read_line(&mut confirmation).unwrap();
    assert!(!confirmation.trim().is_empty(), "no confirmation of ready");
    let mut law = SeedLaw::new(SeedGains::default(), 13.5, 0.1);
    let start = Instant::now();
    let mut requests = 0;
    let mut path = 0.0;
    let mut last: Option<(f64, f64)> = None;
    let mut rover = rover;
    while start.elapsed().as_secs_f64() * time_scale < sim_seconds {
        let l = leader.ask("Leader", "GPS()");
        let r = match rover.as_deref_mut() {
            Some(c) => {
                let g = c.ask("Rover", "GPS()");
                let h = c.ask("Rover", "getCompass()");
                (g, h, c)
            }
            None => {
                let g = leader.ask("Rover", "GPS()");
                let h = leader.ask("Rover", "getCompass()");
                (g, h, &mut *leader)
            }
        };
        requests += 3;
        let (g, h, client) = r;
        assert_eq!((l.len(), g.len(), h.len()), (2, 2, 1));
        assert!((0.0..360.0).contains(&h[0]));
        if let Some((x, z)) = last {
            path += (g[0] - x).hypot(g[1] - z);
        }
        last = Some((g[0], g[1]));
        let out = law.step(&Observation {
            follower_x: g[0],
            follower_z: g[1],
            follower_heading_deg: h[0],
            leader_x: l[0],
            leader_z: l[1],
            ..Default::default()
        });
        client.send(&format!(
            "Rover,setLRPower({},{})",
            out.command.left, out.command.right
        ));
        std::thread::sleep(Duration::from_secs_f64(0.1 / time_scale));
    }
    (requests, path)
}

fn pair_sim(shared: bool) -> (tempfile::TempDir, SimProcess) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "pair.toml",
        &format!(
            "[simulator]\nbase_port = 0\nshared_port = {shared}\n{}",
            chain_rovers(1, None)
        ),
    );
    let sim = SimProcess::start(&cfg, &["--time-scale", "5"]);
    (dir, sim)
}

#[test]
fn python_like_client_one_rover_per_port() {
    let (_dir, sim) = pair_sim(false);
    assert_ne!(sim.addrs["Leader"], sim.addrs["Rover"]);
    let mut leader = PyClient::connect(&sim.addrs["Leader"]);
    let mut rover = PyClient::connect(&sim.addrs["Rover"]);
    let (requests, path) = drive(&mut leader, Some(&mut rover), 5.0, 10.0);
    assert!(requests >= 60, "only {requests} requests in 10 s simulated");
    assert!(path > 1.0, "the Rover did not move: {path}");
}

#[test]
fn python_like_client_everyone_on_one_port() {
    let (_dir, sim) = pair_sim(true);
    assert_eq!(sim.addrs["Leader"], sim.addrs["Rover"]);
    let mut one = PyClient::connect(&sim.addrs["Leader"]);
    let (requests, path) = drive(&mut one, None, 5.0, 10.0);
    assert!(requests >= 60, "only {requests} requests in 10 s simulated");
    assert!(path > 1.0, "the Rover did not move: {path}");
}
