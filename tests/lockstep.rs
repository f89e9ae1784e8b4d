//! Lockstep determinism: a run is a pure function of config and seed, over real processes and sockets.
mod common;

use std::path::{Path, PathBuf};

use common::*;

fn run(dir: &Path, tag: &str, config: &Path, extra: &[&str]) -> PathBuf {
    let out = dir.join(tag);
    let o = convoy()
        .arg("run")
        .arg(config)
        .arg("--lockstep")
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{tag}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn files(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = vec![(
        "summary.csv".to_string(),
        std::fs::read(out.join("summary.csv")).unwrap(),
    )];
    let mut names: Vec<_> = std::fs::read_dir(out.join("records"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    names.sort();
    for n in names {
        v.push((
            n.clone(),
            std::fs::read(out.join("records").join(&n)).unwrap(),
        ));
    }
    v
}

fn chain_config(dir: &Path, threading: &str) -> PathBuf {
    write(
        dir,
        &format!("{threading}.toml"),
        &format!(
            "[simulator]\nbase_port = 0\n[daemon]\nthreading = \"{threading}\"\n[run]\nduration_s = 30\nseed = 11\n{}",
            chain_rovers(3, None)
        ),
    )
}

#[test]
fn same_seed_gives_byte_identical_records() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = chain_config(dir.path(), "threaded");
    let a = files(&run(dir.path(), "a", &cfg, &[]));
    let b = files(&run(dir.path(), "b", &cfg, &[]));
    assert_eq!(a.len(), 4, "summary and three records");
    for ((na, fa), (nb, fb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(fa == fb, "{na} differs between two runs of the same seed");
    }
    // 30 s at 100 ms: exactly 300 ticks, each recorded.
    let rows = String::from_utf8_lossy(&a[1].1).lines().count() - 1;
    assert_eq!(rows, 300);

    let c = files(&run(dir.path(), "c", &cfg, &["--seed", "12"]));
    let differing = a
        .iter()
        .zip(&c)
        .filter(|((_, fa), (_, fc))| fa != fc)
        .count();
    assert_eq!(differing, 4, "a different seed must change every file");
}

#[test]
fn sequential_and_threaded_agree_in_lockstep() {
    let dir = tempfile::tempdir().unwrap();
    let t = files(&run(
        dir.path(),
        "t",
        &chain_config(dir.path(), "threaded"),
        &[],
    ));
    let s = files(&run(
        dir.path(),
        "s",
        &chain_config(dir.path(), "sequential"),
        &[],
    ));
    assert_eq!(t, s);
}

/// With `[safety] scan = true` and noisy ranges among rocks, two runs of one seed still
/// give the same bytes (the scan column included), and sequential equals threaded.
#[test]
fn the_scan_keeps_lockstep_runs_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = |threading: &str| {
        write(
            dir.path(),
            &format!("scan-{threading}.toml"),
            &format!(
                "[simulator]\nbase_port = 0\nscan_noise_sd = 0.3\n[safety]\nscan = true\n\
                 [obstacles]\ndensity = 25\nradius = [1.5, 4.0]\nkeep_clear_of_start = 6\nlateral = 6\n\
                 [daemon]\nthreading = \"{threading}\"\n[run]\nduration_s = 20\nseed = 11\n{}",
                chain_rovers(3, None)
            ),
        )
    };
    let threaded = cfg("threaded");
    let a = files(&run(dir.path(), "a", &threaded, &[]));
    let b = files(&run(dir.path(), "b", &threaded, &[]));
    let s = files(&run(dir.path(), "s", &cfg("sequential"), &[]));
    assert_eq!(a, b, "two runs of one seed differ");
    assert_eq!(a, s, "sequential differs from threaded");
    let rover = String::from_utf8_lossy(&a[1].1).to_string();
    assert!(
        rover.lines().next().unwrap().ends_with(",scan"),
        "no scan column"
    );
    assert!(
        rover
            .lines()
            .skip(1)
            .any(|l| l.rsplit(',').next().unwrap().split(';').any(|r| r != "10")),
        "nothing ever on the rays"
    );
}

/// The same run against `convoy sim --lockstep` in another process gives the same bytes.
#[test]
fn external_lockstep_simulator_matches_embedded() {
    let dir = tempfile::tempdir().unwrap();
    let embedded = files(&run(
        dir.path(),
        "e",
        &chain_config(dir.path(), "threaded"),
        &[],
    ));
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[run]\nseed = 11\n{}",
            chain_rovers(3, None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &["--lockstep"]);
    let ports = |n: &str| sim.port(n);
    let ext_cfg = write(
        dir.path(),
        "ext.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n[run]\nduration_s = 30\nseed = 11\n{}",
            chain_rovers(3, Some(&ports))
        ),
    );
    let external = files(&run(dir.path(), "x", &ext_cfg, &[]));
    assert_eq!(embedded, external);
}

#[test]
fn every_shipped_scenario_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "pair.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[run]\nduration_s = 40\n{}",
            chain_rovers(1, None)
        ),
    );
    let mut summaries = Vec::new();
    for name in [
        "straight",
        "sharp-turns",
        "brake-and-go",
        "zigzag",
        "slalom-slow",
        "sinusoid",
        "emergency-stop",
    ] {
        let out = run(dir.path(), name, &cfg, &["--scenario", name]);
        let (h, rows) = read_csv(&out.join("records/Rover.csv"));
        assert_eq!(rows.len(), 400, "{name}");
        let heading = col(&h, "leader_compass_heading");
        let speed = col(&h, "leader_speed");
        let headings: Vec<f64> = rows.iter().map(|r| r[heading].parse().unwrap()).collect();
        let speeds: Vec<f64> = rows.iter().map(|r| r[speed].parse().unwrap()).collect();
        let turned = headings
            .iter()
            .any(|h| (h - headings[0]).abs() > 5.0 && (h - headings[0]).abs() < 355.0);
        match name {
            "straight" | "brake-and-go" | "sinusoid" | "emergency-stop" => {
                assert!(!turned, "{name} turned")
            }
            _ => assert!(turned, "{name} never turned"),
        }
        if name == "brake-and-go" {
            let late = &speeds[150..];
            let (lo, hi) = late
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), s| (a.min(*s), b.max(*s)));
            assert!(lo < 2.0 && hi > 3.0, "brake-and-go speeds {lo}..{hi}");
        }
        let range = |from: usize, to: usize| {
            speeds[from..to]
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), s| (a.min(*s), b.max(*s)))
        };
        // `leader_speed` is the daemon's estimate from the Leader's 4 Hz GPS, biased by the
        // fixes' sawtooth: the checks take the Leader's mean speed from its GPS positions.
        let (lx, lz) = (col(&h, "leader_world_cs_x"), col(&h, "leader_world_cs_z"));
        let at = |k: usize| -> (f64, f64) {
            (rows[k][lx].parse().unwrap(), rows[k][lz].parse().unwrap())
        };
        let mean = |from: usize, to: usize| {
            let ((x0, z0), (x1, z1)) = (at(from), at(to));
            (x1 - x0).hypot(z1 - z0) / ((to - from) as f64 * 0.1)
        };
        if name == "sinusoid" {
            // Past the ramp, two whole periods: 2.51 units/s on average (the default
            // Leader's median), swinging by 0.48.
            let m = mean(150, 350);
            let (lo, hi) = range(150, 350);
            assert!((m - 2.51).abs() < 0.02, "sinusoid mean speed {m}");
            assert!(lo < 2.2 && hi > 2.8, "sinusoid speeds {lo}..{hi}");
        }
        if name == "emergency-stop" {
            // At top speed by 20 s, a standstill from about 21.7 to 26.7 s, then on again.
            let top = mean(150, 200);
            assert!((top - 3.335).abs() < 0.02, "emergency-stop top {top}");
            assert_eq!(mean(225, 265), 0.0);
            assert!(mean(380, 399) > 2.0, "emergency-stop drove on");
        }
        summaries.push(std::fs::read(out.join("summary.csv")).unwrap());
    }
    // Seven different Leaders give seven different runs.
    for i in 0..summaries.len() {
        for j in 0..i {
            assert_ne!(summaries[i], summaries[j]);
        }
    }
    // A name that is not shipped is a clear bad-input error.
    let o = convoy()
        .args(["run", cfg.to_str().unwrap(), "--scenario", "loop-the-loop"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--scenario loop-the-loop: no such scenario; the scenarios are brake-and-go, emergency-stop, sharp-turns"), "{err}");
}
