//! `convoy run` driving `convoy sim` over TCP in real time (time scale 5, and the 20
//! on demand; a thread per Supervisor, not lockstep) in the perturbed world lands where the in-process episodes of
//! the same seeds land: per follower, the in-band share within the tolerance below. And the
//! simulator's `--seed` is what draws that world: the Leader the daemon followed over TCP
//! drove the path the in-process World of that seed drives, and not another seed's.
mod common;

use std::path::Path;
use std::process::Stdio;

use common::*;
use convoy::config::RoverId;
use convoy::sim::{World, PHYSICS_STEP_S};

/// The check is seeds 1..20 at 60 s (README, "Over TCP"); the test takes four of
/// them at half the length to stay within seconds.
const SEEDS: [u64; 4] = [1, 2, 3, 4];
const DURATION_S: f64 = 30.0;
const FOLLOWERS: usize = 4;

/// Allowed gap, points, between the mean in-band share over TCP and in-process, per
/// follower: the 2 points. Measured (release, seeds 1..20, 60 s, load 11-12 on 2
/// cores, README "Over TCP"): with the watchdog at 1000 simulated ms every follower's mean
/// within 0.2 points of eval and each seed within 2.7 (the first follower: the Leader's
/// 4 Hz fixes fall on other phases of the daemon's ticks than in the episode); the others
/// equal on every seed. On a machine so loaded that ticks are held up for tens of wall ms
/// (load 16 on 2 cores) this fails, and rightly: the tick after a late one runs at once,
/// and the law's leader tracker divides its correction by that interval of a few
/// simulated ms (README, "Over TCP").
const TOLERANCE: f64 = 2.0;

/// The watchdog's limit, simulated ms. At time scale 20 the default 300 ms is 15 wall ms,
/// which a loaded 2-core machine holds a thread up for now and then; the follower is then
/// stopped and its law restarts with no estimate of the Leader's speed, which cost the
/// first follower 7 and 10 points on two of those 20 seeds at the default (README). That
/// is the machine's doing and not this test's subject: 1000 ms is 50 wall ms.
const STALE_AFTER_MS: u32 = 1000;

/// The keys the simulator, the daemon and the episode share: the perturbed world, the time
/// scale and the watchdog above.
fn shared_keys(time_scale: f64) -> String {
    format!("world = \"perturbed\"\ntime_scale = {time_scale}\n[daemon]\nstale_after_ms = {STALE_AFTER_MS}\n")
}

/// The world `convoy sim` serves and the in-process episode runs: one config, one seed.
fn world_config(seed: u64, time_scale: f64) -> String {
    format!(
        "[simulator]\nbase_port = 0\n{}[run]\nduration_s = {DURATION_S}\nseed = {seed}\n{}",
        shared_keys(time_scale),
        chain_rovers(FOLLOWERS, None)
    )
}

/// What one TCP run measured.
struct TcpRun {
    /// (rover, in-band %) per follower, from summary.csv.
    in_band: Vec<(String, f64)>,
    /// The Leader's fixes the first follower acted on: (x, z).
    leader_fixes: Vec<(f64, f64)>,
    watchdog_stops: u64,
}

/// Starts `convoy sim` on the world of `seed`, then `convoy run` against it in external
/// mode, and reads what the run wrote.
fn tcp_run(dir: &Path, seed: u64, time_scale: f64) -> TcpRun {
    let sim_cfg = write(
        dir,
        &format!("sim{seed}.toml"),
        &world_config(seed, time_scale),
    );
    // The seed goes to the simulator: it draws the plants, the noise and the Leader's drive.
    let sim =
        SimProcess::start_with_stderr(&sim_cfg, &["--seed", &seed.to_string()], Stdio::null());
    let ports = |n: &str| sim.port(n);
    let run_cfg = write(
        dir,
        &format!("run{seed}.toml"),
        &format!(
            "[simulator]\nmode = \"external\"\n{}[run]\nduration_s = {DURATION_S}\nseed = {seed}\n{}",
            shared_keys(time_scale),
            chain_rovers(FOLLOWERS, Some(&ports))
        ),
    );
    let out = dir.join(format!("out{seed}"));
    let o = convoy()
        .arg("run")
        .arg(&run_cfg)
        .args(["--no-replay", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "seed {seed}: convoy run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    drop(sim);
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let in_band = rows
        .iter()
        .map(|r| {
            (
                r[col(&h, "rover")].clone(),
                r[col(&h, "in_band_pct")].parse().unwrap(),
            )
        })
        .collect();
    let watchdog_stops = rows
        .iter()
        .map(|r| r[col(&h, "watchdog_stops")].parse::<u64>().unwrap())
        .sum();
    let (rh, ticks) = read_csv(&out.join("records").join("Rover.csv"));
    let leader_fixes = ticks
        .iter()
        .filter(|t| t[col(&rh, "watchdog")].is_empty())
        .map(|t| {
            (
                t[col(&rh, "leader_world_cs_x")].parse().unwrap(),
                t[col(&rh, "leader_world_cs_z")].parse().unwrap(),
            )
        })
        .collect();
    TcpRun {
        in_band,
        leader_fixes,
        watchdog_stops,
    }
}

/// The Leader's true path in the in-process World of `seed`, one point per physics step,
/// a little longer than the run (the daemon's clock and the simulator's differ slightly).
fn leader_path(seed: u64) -> Vec<(f64, f64)> {
    let cfg = convoy::config::parse(&world_config(seed, 1.0), "inline").unwrap();
    let mut world = World::new(&cfg);
    world.start_leader();
    let steps = ((DURATION_S + 2.0) / PHYSICS_STEP_S) as usize;
    (0..steps)
        .map(|_| {
            world.step(PHYSICS_STEP_S);
            let s = world.state(RoverId::LEADER);
            (s.x, s.z)
        })
        .collect()
}

/// The largest distance from a fix to the nearest point of `path`.
fn farthest_from(fixes: &[(f64, f64)], path: &[(f64, f64)]) -> f64 {
    fixes
        .iter()
        .map(|&(x, z)| {
            path.iter()
                .map(|&(px, pz)| (x - px).hypot(z - pz))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

/// Runs the seeds over TCP at `time_scale` and checks them against the in-process World and
/// episodes of the same seeds.
fn lands_on_eval(time_scale: f64) {
    let dir = tempfile::tempdir().unwrap();
    let runs: Vec<TcpRun> = SEEDS
        .iter()
        .map(|&s| tcp_run(dir.path(), s, time_scale))
        .collect();

    // The same seed, the same world: every fix of the Leader the first follower saw lies on
    // the path the in-process Leader of that seed drives, within the GPS noise (0.1 units:
    // 0.5 is five of its standard deviations) and the step between two points of the path
    // (at most 4.2 units/s x 0.02 s); another seed's Leader is elsewhere. And the fixes are
    // noisy, as the perturbed world makes them: exact ones would lie within half a step.
    for (run, &seed) in runs.iter().zip(&SEEDS) {
        assert!(run.leader_fixes.len() > 200, "seed {seed}: too few ticks");
        let own = farthest_from(&run.leader_fixes, &leader_path(seed));
        let other = farthest_from(&run.leader_fixes, &leader_path(seed + 100));
        eprintln!("seed {seed}: Leader fixes at most {own:.3} units off its path, {other:.1} off seed {}'s", seed + 100);
        assert!(
            own < 0.5,
            "seed {seed}: a Leader fix {own} units off the path of eval's Leader"
        );
        assert!(
            own > 0.15,
            "seed {seed}: Leader fixes within {own} of its path: no GPS noise"
        );
        assert!(
            other > 5.0,
            "seed {seed}: seed {}'s Leader drives the same path ({other})",
            seed + 100
        );
    }

    // Per follower, the mean in-band share over the seeds: TCP against in-process.
    let text = world_config(SEEDS[0], time_scale);
    let cfg = convoy::config::parse(&text, "inline").unwrap();
    let episodes = convoy::tune::eval::evaluate(&cfg, (SEEDS[0], SEEDS[SEEDS.len() - 1]), 0.0);
    assert_eq!(episodes.len(), SEEDS.len());
    let stops: u64 = runs.iter().map(|r| r.watchdog_stops).sum();
    let mut report = format!("watchdog stops over TCP: {stops}\n");
    let mut worst = Vec::new();
    for i in 0..FOLLOWERS {
        let rover = &runs[0].in_band[i].0;
        let tcp: Vec<f64> = runs.iter().map(|r| r.in_band[i].1).collect();
        let eval: Vec<f64> = episodes
            .iter()
            .map(|e| {
                assert_eq!(&e.followers[i].rover, rover);
                100.0 * e.followers[i].in_band
            })
            .collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let gap = mean(&tcp) - mean(&eval);
        report.push_str(&format!(
            "{rover}: TCP {:.2} %, eval {:.2} % (per seed TCP {tcp:?}, eval {eval:?})\n",
            mean(&tcp),
            mean(&eval)
        ));
        worst.push((rover.clone(), gap));
    }
    eprint!("{report}");
    for (rover, gap) in worst {
        assert!(
            gap.abs() <= TOLERANCE,
            "{rover}: TCP and eval {gap:+.2} points apart (allowed {TOLERANCE}):\n{report}"
        );
    }
}

/// The time scale, 20: a tick is 5 wall ms. Before the law's leader tracker floored
/// the interval it divides by, a tick held up on a loaded 2-core machine (load 10-17) was
/// followed by one a few simulated ms later and a follower weaved or spun: 4 to 13 points
/// below eval (README, "Over TCP"). Regression test for that.
#[test]
fn tcp_run_at_time_scale_20_lands_on_eval_of_the_same_seeds() {
    lands_on_eval(20.0);
}

/// The same check at time scale 5 (a tick is 20 wall ms), which the loaded machine keeps.
#[test]
fn tcp_run_in_the_perturbed_world_lands_on_eval_of_the_same_seeds() {
    lands_on_eval(5.0);
}
