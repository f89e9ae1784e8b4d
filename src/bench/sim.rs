//! `convoy bench sim`: GPS requests per second the simulator serves on loopback, for 1, 8 and 64 clients.
//!
//! The simulator is the embedded one with a 64-follower chain, one port per rover as by
//! default; client i talks to rover i mod 64 on its own port, in a closed loop (request,
//! wait for the reply, again). Clients run in this process too, so they share the cores
//! with the simulator: the figures are a floor for a simulator on a machine of its own.
//!
//! The same run times a bare TCP echo on loopback (one client, one server thread, the
//! simulator's own request and reply bytes, the same closed loop): what one round trip
//! costs on this machine's kernel, so that one simulator client is judged as a share of
//! it rather than by a figure that differs from machine to machine.
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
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
    #[error("the bare echo failed: {0}")]
    Echo(std::io::Error),
    #[error("the simulator did not answer `{0}`")]
    NoReply(String),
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

/// The bare TCP echo on loopback, with the simulator's request and reply.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EchoThroughput {
    pub request_bytes: usize,
    pub reply_bytes: usize,
    pub requests: u64,
    pub wall_s: f64,
    pub requests_per_s: f64,
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    pub cpu_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimReport {
    pub machine: super::machine::Machine,
    pub rows: Vec<SimThroughput>,
    /// Timed in turns with the one-client case.
    pub echo: Option<EchoThroughput>,
    /// Turns the one-client case and the echo took (each on a new connection).
    pub slices: usize,
    /// One simulator client's requests/s over the bare echo's, the median of the turns'
    /// ratios (target: at least 0.7).
    pub one_client_over_echo: Option<f64>,
    /// Each turn's ratio, in order.
    pub turn_ratios: Vec<f64>,
}

/// The one-client case and the echo run in this many turns, alternating which goes
/// first, each on new connections: on a shared VM the round trip's speed changes from
/// second to second (and with where the scheduler puts the two threads), and turns
/// expose both to the same moments.
const SLICES: usize = 10;

/// What one measurement counted.
#[derive(Debug)]
struct Tally {
    requests: u64,
    wall_s: f64,
    rtt: Latency,
    cpu_s: f64,
}

impl Tally {
    fn empty() -> Self {
        Tally {
            requests: 0,
            wall_s: 0.0,
            rtt: Latency::new(),
            cpu_s: 0.0,
        }
    }

    fn rate(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.requests as f64 / self.wall_s
        } else {
            0.0
        }
    }

    fn add(&mut self, o: &Tally) {
        self.requests += o.requests;
        self.wall_s += o.wall_s;
        self.rtt.merge(&o.rtt);
        self.cpu_s += o.cpu_s;
    }
}

/// One client and one server thread on loopback, closed loop, for `seconds`: the client
/// writes `request`, the server answers every line it reads with `reply`, the client
/// reads up to the reply's newline and asks again. No parsing, no locking, no
/// allocation: the floor of what a request/reply costs here.
fn echo(request: &[u8], reply: &[u8], seconds: f64) -> std::io::Result<Tally> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let addr = listener.local_addr()?;
    let reply_owned = reply.to_vec();
    let server = crate::thread::spawn_named("bench-echo", move || -> std::io::Result<()> {
        let (mut s, _) = listener.accept()?;
        s.set_nodelay(true)?;
        let mut buf = [0u8; 4096];
        loop {
            let n = s.read(&mut buf)?;
            if n == 0 {
                return Ok(());
            }
            for _ in buf[..n].iter().filter(|&&b| b == b'\n') {
                s.write_all(&reply_owned)?;
            }
        }
    })?;
    let mut c = TcpStream::connect(addr)?;
    c.set_nodelay(true)?;
    c.set_read_timeout(Some(Duration::from_secs(1)))?;
    let mut rtt = Latency::new();
    let mut buf = [0u8; 4096];
    let mut requests = 0u64;
    let cpu0 = own_cpu_s();
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    let mut run = || -> std::io::Result<()> {
        while Instant::now() < end {
            let t = Instant::now();
            c.write_all(request)?;
            // A reply may come in pieces; it ends with its newline.
            loop {
                let n = c.read(&mut buf)?;
                if n == 0 {
                    return Err(std::io::ErrorKind::UnexpectedEof.into());
                }
                if buf[n - 1] == b'\n' {
                    break;
                }
            }
            rtt.record_ns(t.elapsed().as_nanos() as u64);
            requests += 1;
        }
        Ok(())
    };
    let result = run();
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = own_cpu_s() - cpu0;
    drop(c);
    let served = server
        .join()
        .map_err(|_| std::io::Error::other("the echo server panicked"))?;
    result?;
    served?;
    Ok(Tally {
        requests,
        wall_s,
        rtt,
        cpu_s,
    })
}

/// `n` closed-loop clients of the simulator for `seconds`, client i on rover i mod 64.
fn clients(
    cfg: &config::Config,
    handle: &sim::server::SimHandle,
    n: usize,
    seconds: f64,
) -> Result<Tally, SimBenchError> {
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
                link.close(Duration::from_millis(100));
                (count, rtt)
            })
            .map_err(SimBenchError::Thread)?,
        );
    }
    let cpu0 = own_cpu_s();
    start_line.wait();
    let t0 = Instant::now();
    let mut tally = Tally::empty();
    let mut panicked = false;
    for t in threads {
        match t.join() {
            Ok((c, h)) => {
                tally.requests += c;
                tally.rtt.merge(&h);
            }
            Err(_) => panicked = true,
        }
    }
    if panicked {
        return Err(SimBenchError::Panicked);
    }
    tally.wall_s = t0.elapsed().as_secs_f64();
    tally.cpu_s = own_cpu_s() - cpu0;
    Ok(tally)
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
}

/// Measures each client count for `seconds` of wall time; the one-client case in turns
/// with the bare echo, which gets as long again.
pub fn run(clients_per_case: &[usize], seconds: f64) -> Result<SimReport, SimBenchError> {
    let cfg = config::parse(
        &format!("[simulator]\nbase_port = 0\n[convoy]\nfollowers = {ROVERS}\n"),
        "bench sim",
    )
    .unwrap_or_else(|e| unreachable!("the benchmark's own config is valid: {e}"));
    let handle = sim::server::start(&cfg, &SimOptions::default())?;
    let mut out = Vec::new();
    let mut echoed = None;
    let mut one_client_over_echo = None;
    let mut turn_ratios = Vec::new();
    for &n in clients_per_case {
        let tally = if n == 1 {
            // The echo sends the bytes a simulator client sends, and answers with the
            // bytes the simulator answers.
            let name = cfg.topology.get(RoverId(1)).name.clone();
            let gps = Request::call(name, Action::Gps);
            let mut link = Link::connect(
                handle.addr(RoverId(1)),
                Duration::from_secs(1),
                Duration::ZERO,
                Duration::from_secs(1),
            )?;
            let reply = link.request(&gps)?;
            link.close(Duration::from_millis(100));
            if reply.values.is_empty() {
                return Err(SimBenchError::NoReply(gps.to_string()));
            }
            let (request_line, reply_line) = (gps.to_line(), reply.to_line());
            let slice = seconds / SLICES as f64;
            let (mut sim_total, mut echo_total) = (Tally::empty(), Tally::empty());
            let mut ratios = Vec::with_capacity(SLICES);
            for k in 0..SLICES {
                let one = || clients(&cfg, &handle, 1, slice);
                let bare = || {
                    echo(request_line.as_bytes(), reply_line.as_bytes(), slice)
                        .map_err(SimBenchError::Echo)
                };
                let (s, e) = if k % 2 == 0 {
                    let e = bare()?;
                    (one()?, e)
                } else {
                    let s = one()?;
                    (s, bare()?)
                };
                if e.rate() > 0.0 {
                    ratios.push(s.rate() / e.rate());
                }
                sim_total.add(&s);
                echo_total.add(&e);
            }
            one_client_over_echo = median(ratios.clone());
            turn_ratios = ratios;
            echoed = Some(EchoThroughput {
                request_bytes: request_line.len(),
                reply_bytes: reply_line.len(),
                requests: echo_total.requests,
                wall_s: echo_total.wall_s,
                requests_per_s: echo_total.rate(),
                round_trip_p50_us: echo_total.rtt.quantile_ms(0.5) * 1000.0,
                round_trip_p99_us: echo_total.rtt.quantile_ms(0.99) * 1000.0,
                cpu_s: echo_total.cpu_s,
            });
            sim_total
        } else {
            clients(&cfg, &handle, n, seconds)?
        };
        let rate = tally.rate();
        out.push(SimThroughput {
            clients: n,
            requests: tally.requests,
            wall_s: tally.wall_s,
            requests_per_s: rate,
            round_trip_p50_us: tally.rtt.quantile_ms(0.5) * 1000.0,
            round_trip_p99_us: tally.rtt.quantile_ms(0.99) * 1000.0,
            cpu_s: tally.cpu_s,
            chains_of_256: rate / (256.0 * 2.0 * 10.0),
        });
    }
    handle.stop();
    Ok(SimReport {
        machine: super::machine::this(),
        rows: out,
        echo: echoed,
        slices: SLICES,
        one_client_over_echo,
        turn_ratios,
    })
}

pub fn table(report: &SimReport) -> String {
    let rows = &report.rows;
    let mut s = format!("{}\n", report.machine.line());
    s += &format!(
        "{:>7} {:>9} {:>7} {:>10} {:>9} {:>9} {:>6} {:>13}\n",
        "clients", "requests", "wall s", "GPS/s", "rtt p50", "rtt p99", "cpu s", "256-chains"
    );
    for r in rows.iter() {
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
    if let Some(e) = &report.echo {
        s.push_str(&format!(
            "\nbare TCP echo (one client, one server thread, {} B request, {} B reply): {:.0} requests/s, rtt p50 {:.1}us p99 {:.1}us, cpu {:.2} s\n",
            e.request_bytes,
            e.reply_bytes,
            e.requests_per_s,
            e.round_trip_p50_us,
            e.round_trip_p99_us,
            e.cpu_s
        ));
    }
    if let Some(r) = report.one_client_over_echo {
        s.push_str(&format!(
            "one simulator client / bare echo: {:.2} (median of {} turns on new connections; target at least 0.70)\n",
            r, report.slices
        ));
        let turns: Vec<String> = report
            .turn_ratios
            .iter()
            .map(|r| format!("{r:.2}"))
            .collect();
        s.push_str(&format!("turns: {}\n", turns.join(" ")));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clients_get_answers() {
        let report = run(&[1, 3], 0.2).unwrap();
        let rows = &report.rows;
        assert_eq!(rows.len(), 2);
        for r in rows {
            assert!(r.requests > 10, "{r:?}");
            assert!(r.round_trip_p50_us > 0.0, "{r:?}");
        }
        // The echo ran with the simulator's own bytes, and the ratio is of the one client.
        let e = report.echo.as_ref().unwrap();
        assert!(e.requests > 10, "{e:?}");
        assert_eq!(e.request_bytes, "Rover,GPS()\n".len());
        assert!(e.reply_bytes > "Rover,;\n".len(), "{e:?}");
        let ratio = report.one_client_over_echo.unwrap();
        assert!(ratio > 0.0 && ratio.is_finite(), "{ratio}");
        // The turns add up to the time asked for, for each side.
        assert!((rows[0].wall_s - 0.2).abs() < 0.1, "{:?}", rows[0]);
        assert!((e.wall_s - 0.2).abs() < 0.1, "{e:?}");
        let t = table(&report);
        assert!(t.contains("GPS/s") && t.contains("bare TCP echo"), "{t}");
    }

    #[test]
    fn no_echo_without_the_one_client_case() {
        let report = run(&[2], 0.1).unwrap();
        assert!(report.echo.is_none() && report.one_client_over_echo.is_none());
    }
}
