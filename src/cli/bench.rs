//! `convoy bench chain`, `convoy bench fleet`, `convoy bench sim` and `convoy bench zenoh`: benchmarks on real sockets and processes.
use super::args::{ChainArgs, ZenohArgs};
use super::episodes::MAX_BENCH_S;
use super::{bad, emit, print_out, runtime, validate, Failure};
use crate::bench::chain;
use crate::config::Threading;

/// `convoy bench chain`, validated.
pub struct ChainJob {
    opts: chain::ChainOptions,
    json: bool,
}

impl ChainJob {
    pub fn new(a: ChainArgs) -> Result<Self, Failure> {
        if let Some(n) = a.followers.iter().find(|n| !(1..=1024).contains(*n)) {
            return Err(bad(format!("--followers {n}: must be from 1 to 1024")));
        }
        for g in &a.gap_ms {
            validate::non_negative("--gap-ms", *g, 10_000.0, " ms")?;
        }
        validate::positive("--duration", a.duration, MAX_BENCH_S, " s")?;
        validate::positive("--max-sequential", a.max_sequential, MAX_BENCH_S, " s")?;
        validate::positive("--period-ms", a.period_ms, 10_000.0, " ms")?;
        let modes = a
            .modes
            .iter()
            .map(|m| match m.as_str() {
                "threaded" => Ok(Threading::Threaded),
                "sequential" => Ok(Threading::Sequential),
                other => Err(bad(format!(
                    "--modes {other:?}: must be \"threaded\" or \"sequential\""
                ))),
            })
            .collect::<Result<Vec<_>, _>>()?;
        let exe =
            std::env::current_exe().map_err(runtime("cannot find the convoy binary to run"))?;
        Ok(Self {
            opts: chain::ChainOptions {
                exe,
                followers: a.followers,
                gaps_ms: a.gap_ms,
                modes,
                duration_s: a.duration,
                max_sequential_s: a.max_sequential,
                period_ms: a.period_ms,
                scratch: std::env::temp_dir()
                    .join(format!("convoy-bench-chain-{}", std::process::id())),
            },
            json: a.json,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        let json = self.json;
        if !json {
            emit(&chain::case_header());
        }
        let report = chain::run(&self.opts, |c| {
            if !json {
                emit(&chain::case_line(c));
            }
        })
        .map_err(runtime("the chain benchmark failed"))?;
        print_out(json, &report, || chain::tail(&report))
    }
}

/// `convoy bench sim`.
pub fn sim(clients: Vec<usize>, seconds: f64, json: bool) -> Result<(), Failure> {
    if let Some(c) = clients.iter().find(|c| !(1..=1024).contains(*c)) {
        return Err(bad(format!("--clients {c}: must be from 1 to 1024")));
    }
    let seconds = validate::positive("--seconds", seconds, MAX_BENCH_S, " s")?;
    let rows = crate::bench::sim::run(&clients, seconds)
        .map_err(runtime("the simulator benchmark failed"))?;
    print_out(json, &rows, || crate::bench::sim::table(&rows))
}

/// `convoy bench fleet`.
pub fn fleet(
    convoys: usize,
    followers: usize,
    gap_ms: f64,
    period_ms: f64,
    duration: f64,
    json: bool,
) -> Result<(), Failure> {
    if !(1..=64).contains(&convoys) {
        return Err(bad(format!("--convoys {convoys}: must be from 1 to 64")));
    }
    if !(1..=256).contains(&followers) {
        return Err(bad(format!(
            "--followers {followers}: must be from 1 to 256"
        )));
    }
    let opts = crate::service::fleet::FleetOptions {
        convoys,
        followers,
        gap_ms: validate::non_negative("--gap-ms", gap_ms, 10_000.0, " ms")?,
        period_ms: validate::positive("--period-ms", period_ms, 10_000.0, " ms")?,
        duration_s: validate::positive("--duration", duration, MAX_BENCH_S, " s")?,
        scratch: std::env::temp_dir().join(format!("convoy-bench-fleet-{}", std::process::id())),
    };
    let report =
        crate::service::fleet::run(&opts).map_err(runtime("the fleet benchmark failed"))?;
    print_out(json, &report, || crate::service::fleet::table(&report))
}

/// `convoy bench zenoh`: each line is printed as it is measured.
pub fn zenoh(a: ZenohArgs) -> Result<(), Failure> {
    if !(1..=1_000_000).contains(&a.pings) {
        return Err(bad(format!(
            "--pings {}: must be from 1 to 1000000",
            a.pings
        )));
    }
    let interval_ms = validate::non_negative("--interval-ms", a.interval_ms, 1000.0, " ms")?;
    let seconds = validate::positive("--seconds", a.seconds, MAX_BENCH_S, " s")?;
    let exe = std::env::current_exe().map_err(runtime("cannot find the convoy binary to run"))?;
    let opts = crate::bench::zenoh::ZenohOptions {
        exe,
        pings: a.pings,
        interval: std::time::Duration::from_secs_f64(interval_ms / 1000.0),
        seconds,
    };
    let json = a.json;
    let report = crate::bench::zenoh::run(&opts, |line| {
        if !json {
            emit(line);
        }
    })
    .map_err(runtime("the zenoh benchmark failed"))?;
    print_out(json, &report, || crate::bench::zenoh::tail(&report))
}

/// `convoy bench zenoh-echo`: the far host of `convoy bench zenoh`.
pub fn zenoh_echo(listen: std::net::SocketAddr) -> Result<(), Failure> {
    crate::bench::zenoh::echo(listen).map_err(runtime("the far host of bench zenoh failed"))
}
