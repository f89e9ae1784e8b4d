//! A client that behaves like the original Python controller talks to `convoy sim`:
//! one message per write, at least 10 ms between messages, `ready` first on the Leader's
//! channel; one rover per port, or everyone on one port. And the fidelity check: the
//! convoy branch's client (the Leader on its own socket, four followers on one, each in
//! turn) against `convoy sim` with SimGen's frame model and the convoy scene's rover keeps
//! its first follower in the band about as often as in Unity's records (`convoy-runs.csv`),
//! and the pair client its follower (`master-runs.csv`).
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use convoy::control::SeedGains;
use convoy::control::{Observation, SeedLaw};

/// One socket, used the way the Python client used it.
struct PyClient {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
    /// The pause after every message: the original's 10 ms, over the time scale.
    gap: Duration,
}

impl PyClient {
    fn connect(addr: &str) -> PyClient {
        Self::scaled(addr, 1.0)
    }

    /// A client whose pauses run `time_scale` times faster, as the simulator's clock does.
    fn scaled(addr: &str, time_scale: f64) -> PyClient {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        stream.set_nodelay(true).unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        PyClient {
            stream,
            reader,
            gap: Duration::from_secs_f64(0.010 / time_scale),
        }
    }

    /// One message per write, then the 10 ms pause the original always made.
    fn send(&mut self, msg: &str) {
        self.stream
            .write_all(format!("{msg}\n").as_bytes())
            .unwrap();
        std::thread::sleep(self.gap);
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

/// The original controller's loop over a chain, as its convoy branch ran it: each follower in
/// turn asks its predecessor's GPS (the Leader's on the Leader's socket, the others' on the
/// followers' shared socket), its own GPS and compass, and sends its wheel powers; then the
/// loop sleeps `delta_time`. The pair version is the same loop with one follower on its own
/// socket.
struct Loop {
    followers: usize,
    gains: SeedGains,
    delta_time: f64,
}

/// What one run of a [`Loop`] measured.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    /// Share of iterations in which the first follower saw the Leader within the band.
    in_band: f64,
    /// Share of iterations in which it was farther than the band.
    too_far: f64,
    /// Mean iteration, simulated s.
    period_s: f64,
    /// Share of iterations where the first follower's l - r changed sign.
    sign_flips: f64,
}

/// Band limits of the records (`min_follower_distance`, `max_follower_distance`).
const TOO_CLOSE: f64 = 12.0;
const TOO_FAR: f64 = 15.0;
/// Every Unity run lasted a minute.
const RUN_S: f64 = 60.0;

fn follower_name(i: usize) -> String {
    if i == 1 {
        "Rover".into()
    } else {
        format!("Follower{i}")
    }
}

/// A `convoy sim` laid out as the Unity scene was: the Leader on a channel of its own, the
/// followers on one more (one each in the pair), 13.55 units apart (the convoy records'
/// first row; 14.03 in the pair's), with `extra` `[simulator]` keys.
fn scene_sim(
    followers: usize,
    seed: u64,
    extra: &str,
    time_scale: f64,
) -> (tempfile::TempDir, SimProcess) {
    let dir = tempfile::tempdir().unwrap();
    let spacing = if followers == 1 { 14.03 } else { 13.55 };
    let ports = free_ports(2);
    let mut text = format!(
        "[simulator]\nbase_port = 0\nshared_port = true\n{extra}\n[run]\nseed = {seed}\n\
         [[rover]]\nname = \"Leader\"\nport = {}\nstart = [1.0, {:.2}]\n",
        ports[0],
        3.30 + spacing
    );
    for i in 1..=followers {
        let ahead = if i == 1 {
            "Leader".to_string()
        } else {
            follower_name(i - 1)
        };
        text.push_str(&format!(
            "[[rover]]\nname = \"{}\"\nfollows = \"{ahead}\"\nport = {}\nstart = [1.0, {:.2}]\n",
            follower_name(i),
            ports[1],
            3.30 - spacing * (i - 1) as f64
        ));
    }
    let cfg = write(dir.path(), "scene.toml", &text);
    let ts = format!("{time_scale}");
    let sim = SimProcess::start(&cfg, &["--time-scale", &ts]);
    (dir, sim)
}

impl Loop {
    /// Runs a minute of simulated time against `sim`.
    fn run(&self, sim: &SimProcess, time_scale: f64) -> Outcome {
        let mut leader = PyClient::scaled(&sim.addrs["Leader"], time_scale);
        let mut rovers = PyClient::scaled(&sim.addrs["Rover"], time_scale);
        leader.send("ready");
        let mut confirmation = String::new();
        leader.reader.read_line(&mut confirmation).unwrap();
        assert_eq!(confirmation.trim(), "ready");
        let mut laws: Vec<SeedLaw> = (0..self.followers)
            .map(|_| SeedLaw::new(self.gains, 0.5 * (TOO_CLOSE + TOO_FAR), self.delta_time))
            .collect();
        let sleep = Duration::from_secs_f64(self.delta_time / time_scale);
        let start = Instant::now();
        let (mut rows, mut in_band, mut far, mut flips) = (0usize, 0usize, 0usize, 0usize);
        let mut last_diff = 0i32;
        while start.elapsed().as_secs_f64() * time_scale < RUN_S {
            for (i, law) in laws.iter_mut().enumerate() {
                let me = follower_name(i + 1);
                let ahead = if i == 0 {
                    leader.ask("Leader", "GPS()")
                } else {
                    rovers.ask(&follower_name(i), "GPS()")
                };
                let g = rovers.ask(&me, "GPS()");
                let h = rovers.ask(&me, "getCompass()");
                let out = law.step(&Observation {
                    follower_x: g[0],
                    follower_z: g[1],
                    follower_heading_deg: h[0],
                    leader_x: ahead[0],
                    leader_z: ahead[1],
                    ..Default::default()
                });
                let (l, r) = (out.command.left, out.command.right);
                rovers.send(&format!("{me},setLRPower({l},{r})"));
                if i == 0 {
                    rows += 1;
                    if (TOO_CLOSE..=TOO_FAR).contains(&out.diag.distance) {
                        in_band += 1;
                    } else if out.diag.distance > TOO_FAR {
                        far += 1;
                    }
                    let diff = l - r;
                    if diff * last_diff < 0 {
                        flips += 1;
                    }
                    if diff != 0 {
                        last_diff = diff;
                    }
                }
            }
            std::thread::sleep(sleep);
        }
        let wall = start.elapsed().as_secs_f64();
        Outcome {
            in_band: in_band as f64 / rows as f64,
            too_far: far as f64 / rows as f64,
            period_s: wall * time_scale / rows as f64,
            sign_flips: flips as f64 / rows as f64,
        }
    }
}

/// Unity's mean band share over the runs of `runs.csv` (under the shared records) with
/// these gains and `delta_time`, and how many runs that is. `convoy-runs.csv` begins with
/// the rows of `master-runs.csv` (the pair version's runs, which the convoy branch kept):
/// those are left out of it.
fn unity_band(runs: &str, k_i: f64, coeff: f64, delta_time: f64) -> (f64, usize) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/unity-records");
    let (headers, mut rows) = read_csv(&dir.join(runs));
    if runs != "master-runs.csv" {
        let (pair_headers, pair) = read_csv(&dir.join("master-runs.csv"));
        assert_eq!(pair_headers, headers);
        let shared = rows.iter().zip(&pair).take_while(|(a, b)| a == b).count();
        assert!(
            shared > 0,
            "{runs} does not begin with master-runs.csv's rows"
        );
        rows.drain(..shared);
    }
    let f = |row: &[String], name: &str| row[col(&headers, name)].parse::<f64>().unwrap();
    let shares: Vec<f64> = rows
        .iter()
        .filter(|r| {
            f(r, "delta_time") == delta_time
                && f(r, "proportional_gain") == 30.0
                && f(r, "integral_gain") == k_i
                && f(r, "derivative_gain") == 0.1
                && f(r, "logistic_function_mid") == 1.0
                && f(r, "logistic_function_growth_rate") == 10.0
                && f(r, "lin_val_err_deriv_coeff") == coeff
        })
        .map(|r| f(r, "follower_goal_dist_percent"))
        .collect();
    assert!(
        !shares.is_empty(),
        "no run in {runs} with k_i {k_i}, coeff {coeff}, dt {delta_time}"
    );
    (
        shares.iter().sum::<f64>() / shares.len() as f64,
        shares.len(),
    )
}

/// Seeds per configuration: `COMPAT_SEEDS` (the figures in docs/calibration.md use 10), 3
/// by default to keep the test short.
fn seeds() -> u64 {
    std::env::var("COMPAT_SEEDS")
        .ok()
        .map(|s| s.parse().expect("COMPAT_SEEDS must be a whole number"))
        .unwrap_or(3)
}

/// The simulator's clock and the client's pauses run this much faster than the wall.
const TIME_SCALE: f64 = 4.0;

/// Mean outcome of `lp` over the seeds, each against its own `convoy sim` with `extra`
/// `[simulator]` keys, the seeds run side by side (the client mostly sleeps).
fn measure(lp: &Loop, extra: &str) -> (Outcome, Vec<Outcome>) {
    let n = seeds();
    let runs: Vec<Outcome> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .map(|seed| {
                s.spawn(move || {
                    let (_dir, sim) = scene_sim(lp.followers, seed, extra, TIME_SCALE);
                    lp.run(&sim, TIME_SCALE)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mean = |f: fn(&Outcome) -> f64| runs.iter().map(f).sum::<f64>() / runs.len() as f64;
    let m = Outcome {
        in_band: mean(|o| o.in_band),
        too_far: mean(|o| o.too_far),
        period_s: mean(|o| o.period_s),
        sign_flips: mean(|o| o.sign_flips),
    };
    eprintln!(
        "{} followers, dt {}, {extra:?}: mean {m:?} over {n} seeds; runs {runs:?}",
        lp.followers, lp.delta_time
    );
    (m, runs)
}

/// Allowed gap between our simulator's band share and Unity's (points of percentage): the
/// issue's 10 for the convoy. The test runs few seeds, so its own sampling error (two
/// standard errors of the seed mean) is allowed on top; docs/calibration.md has the
/// 10-seed figures (`COMPAT_SEEDS=10`).
const CONVOY_TOLERANCE: f64 = 0.10;

/// Two standard errors of the mean band share over the runs.
fn sampling_error(runs: &[Outcome]) -> f64 {
    let n = runs.len() as f64;
    let mean = runs.iter().map(|o| o.in_band).sum::<f64>() / n;
    let var = runs.iter().map(|o| (o.in_band - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    2.0 * (var / n).sqrt()
}

/// The mean real period of Unity's records with this `delta_time` in a folder: a minute
/// over the rows for the convoy's (its ticks are longer than the Leader's GPS period), the
/// Leader's GPS clock for the pair's.
fn unity_period(folder: &str, delta_time: f64) -> f64 {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/unity-records")
        .join(folder);
    let (records, _) = convoy::calibrate::load_all(&[dir]).unwrap();
    let periods: Vec<f64> = records
        .iter()
        .filter(|p| p.record.delta_time == delta_time)
        .map(|p| p.ticks.period_s)
        .collect();
    assert!(periods.len() >= 10, "{folder}: {} records", periods.len());
    periods.iter().sum::<f64>() / periods.len() as f64
}

/// The convoy branch's client at delta_time 0.1, with its two gain sets (kP 30 kI 0.1 kD 0.1
/// coeff 3: Unity 33.6 %, 3 runs; kI 0.5 coeff 2: 35.0 %, 14 runs), against our simulator
/// with 16 ms frames and the convoy scene's rover: its loop slows to Unity's period and its
/// first follower's band share lands within 10 points of Unity's.
#[test]
fn convoy_client_with_frames_lands_near_unity() {
    let period = unity_period("convoy", 0.1);
    let cases = [(0.1, 3.0), (0.5, 2.0)];
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(k_i, coeff)| {
                s.spawn(move || {
                    let lp = Loop {
                        followers: 4,
                        gains: SeedGains {
                            k_i,
                            coeff,
                            ..SeedGains::default()
                        },
                        delta_time: 0.1,
                    };
                    measure(&lp, "frame_ms = 16\nrover = \"unity-convoy\"")
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (&(k_i, coeff), (ours, runs)) in cases.iter().zip(&results) {
        let (unity, n) = unity_band("convoy-runs.csv", k_i, coeff, 0.1);
        assert!(n >= 3);
        assert!(
            (ours.period_s - period).abs() < 0.05,
            "k_i {k_i}: loop period {:.3} s, Unity's {period:.3} s",
            ours.period_s
        );
        let allowed = CONVOY_TOLERANCE + sampling_error(runs);
        assert!(
            (ours.in_band - unity).abs() <= allowed,
            "k_i {k_i}, coeff {coeff}: in band {:.3}, Unity {unity:.3} ({n} runs), allowed {allowed:.3}",
            ours.in_band
        );
    }
}

/// The pair client with the original's best gains at delta_time 0.1 on the pair scene's
/// 10 ms frames runs at the period of Unity's pair records (delta_time + about 0.04 s, from
/// the Leader's GPS clock): the frame model costs a loop of four messages no more than its
/// own 10 ms pauses do.
#[test]
fn pair_client_with_frames_keeps_unitys_period() {
    let lp = Loop {
        followers: 1,
        gains: SeedGains {
            coeff: 3.0,
            ..SeedGains::default()
        },
        delta_time: 0.1,
    };
    let period = unity_period("master", 0.1);
    let (ours, _) = measure(&lp, "frame_ms = 10");
    assert!(
        (ours.period_s - period).abs() < 0.015,
        "loop period {:.3} s, Unity's {period:.3} s",
        ours.period_s
    );
}

/// The two `[simulator]` keys of the fidelity check refuse bad values, naming key and value.
#[test]
fn bad_frame_and_rover_keys_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for (keys, says) in [
        (
            "rover = \"unity-2\"",
            "simulator.rover = \"unity-2\": must be \"unity\" or \"unity-convoy\"",
        ),
        ("frame_ms = -1", "simulator.frame_ms = -1"),
        (
            "frame_ms = 16\nlockstep = true",
            "simulator.frame_ms = 16: must be 0 with simulator.lockstep = true",
        ),
    ] {
        let cfg = write(
            dir.path(),
            "bad.toml",
            &format!("[simulator]\nbase_port = 0\n{keys}\n"),
        );
        let out = convoy().arg("sim").arg(&cfg).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{keys}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{keys}: {err}");
    }
}

/// The table of docs/calibration.md ("What made Unity's convoy worse"): every loop and gain
/// set with and without frames and with either rover, `COMPAT_SEEDS` seeds each (10 there).
/// Minutes long, so run on demand:
/// `COMPAT_SEEDS=10 cargo test --release --test compat_client fidelity_table -- --ignored --nocapture`.
#[test]
#[ignore = "minutes long: prints the fidelity table of docs/calibration.md"]
fn fidelity_table() {
    let rows: [(usize, f64, f64, f64, &str); 12] = [
        (4, 0.1, 0.1, 3.0, ""),
        (4, 0.1, 0.1, 3.0, "frame_ms = 16"),
        (4, 0.1, 0.1, 3.0, "rover = \"unity-convoy\""),
        (4, 0.1, 0.1, 3.0, "frame_ms = 16\nrover = \"unity-convoy\""),
        (4, 0.1, 0.5, 2.0, ""),
        (4, 0.1, 0.5, 2.0, "frame_ms = 16"),
        (4, 0.1, 0.5, 2.0, "frame_ms = 16\nrover = \"unity-convoy\""),
        (4, 0.25, 0.5, 2.0, ""),
        (4, 0.25, 0.5, 2.0, "frame_ms = 16"),
        (4, 0.25, 0.5, 2.0, "frame_ms = 16\nrover = \"unity-convoy\""),
        (1, 0.1, 0.5, 3.0, ""),
        (1, 0.1, 0.5, 3.0, "frame_ms = 10"),
    ];
    println!("| followers | dt | kI | coeff | [simulator] | period s | in band | too far | l-r flips | Unity in band |");
    for (followers, delta_time, k_i, coeff, extra) in rows {
        let lp = Loop {
            followers,
            gains: SeedGains {
                k_i,
                coeff,
                ..SeedGains::default()
            },
            delta_time,
        };
        let runs = if followers == 1 {
            "master-runs.csv"
        } else {
            "convoy-runs.csv"
        };
        let (unity, n) = unity_band(runs, k_i, coeff, delta_time);
        let (m, all) = measure(&lp, extra);
        println!(
            "| {followers} | {delta_time} | {k_i} | {coeff} | {} | {:.3} | {:.1} % (+-{:.1}) | {:.1} % | {:.1} % | {:.1} % ({n} runs) |",
            if extra.is_empty() { "-".to_string() } else { extra.replace('\n', ", ") },
            m.period_s,
            100.0 * m.in_band,
            50.0 * sampling_error(&all),
            100.0 * m.too_far,
            100.0 * m.sign_flips,
            100.0 * unity
        );
    }
}
