//! `convoy bench sim`: GPS requests per second the simulator serves on loopback, for 1, 8 and 64 clients.
//!
//! The simulator is the embedded one with a 64-follower chain, one port per rover as by
//! default; client i talks to rover i mod 64 on its own port, in a closed loop (request,
//! wait for the reply, again). Clients run in this process too, so they share the cores
//! with the simulator: the figures are a floor for a simulator on a machine of its own.
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::resources::own_cpu_s;
use crate::config::{self, RoverId};
use crate::link::{Link, LinkError};
use crate::metrics::Latency;
use crate::sim::{self, SimOptions};
use crate::wire::{Action, Request};

/// Rovers in the benchmark's world.
const ROVERS: usize = 64;

#[derive(Debug, thiserror::Error)]
pub enum SimBenchError {
    #[error(transparent)]
    Sim(#[from] sim::server::SimError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("cannot start a client thread: {0}")]
    Thread(std::io::Error),
    #[error("a client thread panicked")]
    Panicked,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimThroughput {
    pub clients: usize,
    pub requests: u64,
    pub wall_s: f64,
    pub requests_per_s: f64,
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    /// CPU of the whole process (simulator and clients) over the measurement.
    pub cpu_s: f64,
    /// How many 256-follower chains at 100 ms (2 requests per follower and tick) this rate would serve.
    pub chains_of_256: f64,
}

/// Measures each client count for `seconds` of wall time.
pub fn run(clients: &[usize], seconds: f64) -> Result<Vec<SimThroughput>, SimBenchError> {
    let cfg = config::parse(
        &format!("[simulator]\nbase_port = 0\n[convoy]\nfollowers = {ROVERS}\n"),
        "bench sim",
    )
    .unwrap_or_else(|e| unreachable!("the benchmark's own config is valid: {e}"));
    let handle = sim::server::start(&cfg, &SimOptions::default())?;
    let mut out = Vec::new();
    for &n in clients {
        let mut links = Vec::with_capacity(n);
        for i in 0..n {
            let id = RoverId(i % ROVERS + 1);
            let name = cfg.topology.get(id).name.clone();
            let link = Link::connect(
                handle.addr(id),
                Duration::from_secs(1),
                Duration::ZERO,
                Duration::from_secs(1),
            )?;
            links.push((link, Request::call(name, Action::Gps)));
        }
        let start_line = Arc::new(Barrier::new(n + 1));
        let mut threads = Vec::with_capacity(n);
        for (i, (mut link, gps)) in links.into_iter().enumerate() {
            let barrier = Arc::clone(&start_line);
            let wall = Duration::from_secs_f64(seconds);
            threads.push(
                crate::thread::spawn_named(format!("bench-client-{i}"), move || {
                    let mut rtt = Latency::new();
                    let mut count = 0u64;
                    barrier.wait();
                    let end = Instant::now() + wall;
                    while Instant::now() < end {
                        let t0 = Instant::now();
                        if link.request(&gps).is_err() {
                            break;
                        }
                        rtt.record_ns(t0.elapsed().as_nanos() as u64);
                        count += 1;
                    }
                    (count, rtt)
                })
                .map_err(SimBenchError::Thread)?,
            );
        }
        let cpu0 = own_cpu_s();
        start_line.wait();
        let t0 = Instant::now();
        let mut requests = 0;
        let mut rtt = Latency::new();
        let mut panicked = false;
        for t in threads {
            match t.join() {
                Ok((c, h)) => {
                    requests += c;
                    rtt.merge(&h);
                }
                Err(_) => panicked = true,
            }
        }
        if panicked {
            return Err(SimBenchError::Panicked);
        }
        let wall_s = t0.elapsed().as_secs_f64();
        let rate = requests as f64 / wall_s;
        out.push(SimThroughput {
            clients: n,
            requests,
            wall_s,
            requests_per_s: rate,
            round_trip_p50_us: rtt.quantile_ms(0.5) * 1000.0,
            round_trip_p99_us: rtt.quantile_ms(0.99) * 1000.0,
            cpu_s: own_cpu_s() - cpu0,
            chains_of_256: rate / (256.0 * 2.0 * 10.0),
        });
    }
    handle.stop();
    Ok(out)
}

pub fn table(rows: &[SimThroughput]) -> String {
    let mut s = format!(
        "{:>7} {:>9} {:>7} {:>10} {:>9} {:>9} {:>6} {:>13}\n",
        "clients", "requests", "wall s", "GPS/s", "rtt p50", "rtt p99", "cpu s", "256-chains"
    );
    for r in rows {
        s.push_str(&format!(
            "{:>7} {:>9} {:>7.2} {:>10.0} {:>7.1}us {:>7.1}us {:>6.2} {:>13.1}\n",
            r.clients,
            r.requests,
            r.wall_s,
            r.requests_per_s,
            r.round_trip_p50_us,
            r.round_trip_p99_us,
            r.cpu_s,
            r.chains_of_256
        ));
    }
    s.push_str(
        "(closed loop, loopback; clients share the process and the cores with the simulator;\n\
         256-chains: how many 256-follower chains at 100 ms, 2 GPS-like requests per follower and tick, this rate serves)\n",
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clients_get_answers() {
        let rows = run(&[1, 3], 0.2).unwrap();
        assert_eq!(rows.len(), 2);
        for r in &rows {
            assert!(r.requests > 10, "{r:?}");
            assert!(r.round_trip_p50_us > 0.0, "{r:?}");
        }
        assert!(table(&rows).contains("GPS/s"));
    }
}
