//! An in-process episode and a lockstep TCP run of the same config and seed agree: the
//! same ticks, the same band shares (to the 0.1 % summary.csv prints, where one tick of 600
//! is 0.17 %), the same minimum distance and spacing RMS (to 1e-9). In the calibrated world
//! and in the perturbed one, where every follower runs on its own plant and the sensors are
//! noisy: the embedded simulator and the episode build one World from the config.
mod common;

use common::*;
use convoy::tune::run_episode;

/// Runs `convoy run --lockstep` on `[simulator] extra`, a chain of `followers` and each
/// seed, and compares its summary with the in-process episode's. Returns the episodes'
/// spacing-error RMS, follower by follower.
fn agree(extra: &str, followers: usize, seeds: &[u64]) -> Vec<f64> {
    let dir = tempfile::tempdir().unwrap();
    let mut rms = Vec::new();
    for &seed in seeds {
        let text = format!(
            "[simulator]\nbase_port = 0\n{extra}\n[run]\nduration_s = 60\nseed = {seed}\n{}",
            chain_rovers(followers, None)
        );
        let path = write(dir.path(), &format!("c{seed}.toml"), &text);
        let out = dir.path().join(format!("o{seed}"));
        let o = convoy()
            .arg("run")
            .arg(&path)
            .args(["--lockstep", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (h, rows) = read_csv(&out.join("summary.csv"));

        let cfg = convoy::config::parse(&text, "inline").unwrap();
        let episode = run_episode(&cfg);
        assert_eq!(rows.len(), episode.followers.len());
        for (row, f) in rows.iter().zip(&episode.followers) {
            assert_eq!(row[col(&h, "rover")], f.rover);
            let num = |c: &str| -> f64 { row[col(&h, c)].parse().unwrap() };
            let tcp = num("in_band_pct");
            let ticks: u64 = row[col(&h, "ticks")].parse().unwrap();
            assert!(
                (tcp - 100.0 * f.in_band).abs() <= 0.051,
                "seed {seed} {}: TCP {tcp} % vs episode {} %",
                f.rover,
                100.0 * f.in_band
            );
            assert!((num("too_far_pct") - 100.0 * f.too_far).abs() <= 0.051);
            assert!((num("too_close_pct") - 100.0 * f.too_close).abs() <= 0.051);
            assert!(
                (num("min_distance") - f.min_distance).abs() < 1e-9,
                "seed {seed} {}: min distance TCP {} vs episode {}",
                f.rover,
                num("min_distance"),
                f.min_distance
            );
            assert!((num("spacing_rms") - f.spacing_rms).abs() < 1e-9);
            assert_eq!(ticks, f.ticks);
            eprintln!(
                "seed {seed} {}: TCP {tcp} % episode {} %",
                f.rover,
                100.0 * f.in_band
            );
            rms.push(f.spacing_rms);
        }
    }
    rms
}

#[test]
fn episode_matches_lockstep_tcp_run() {
    agree("", 2, &[3, 4, 5]);
}

#[test]
fn episode_matches_lockstep_tcp_run_in_the_perturbed_world() {
    let perturbed = agree("world = \"perturbed\"", 3, &[6, 7]);
    // The world really is another: the same seeds in the calibrated world differ.
    let calibrated = agree("", 3, &[6, 7]);
    assert_eq!(perturbed.len(), calibrated.len());
    assert!(
        perturbed.iter().zip(&calibrated).all(|(p, c)| p != c),
        "{perturbed:?} vs {calibrated:?}"
    );
}

/// A chain told to keep 1.75 units, less than a rover's length, runs into itself (the
/// safety filter, which would stop that, is off): the
/// contacts a lockstep run records, tick by tick and in summary.csv, are the ones the
/// in-process episode counts.
#[test]
fn contacts_agree_between_records_summary_and_episode() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "[simulator]\nbase_port = 0\nlockstep = true\n[band]\ntoo_close = 1.0\ntoo_far = 2.5\n[safety]\nenabled = false\n[run]\nduration_s = 30\nseed = 7\n{}",
        chain_rovers(3, None)
    );
    let (out, _) = run_to_end(dir.path(), "collide.toml", &text);
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let cfg = convoy::config::parse(&text, "inline").unwrap();
    let episode = run_episode(&cfg);
    assert!(episode.contacts > 0, "the chain must collide: {episode:?}");
    for (row, f) in rows.iter().zip(&episode.followers) {
        let summary: u64 = row[col(&h, "contacts")].parse().unwrap();
        let (rh, ticks) = read_csv(&out.join("records").join(format!("{}.csv", f.rover)));
        let per_tick: u64 = ticks
            .iter()
            .map(|t| t[col(&rh, "contacts")].parse::<u64>().unwrap())
            .sum();
        assert_eq!(per_tick, summary, "{}", f.rover);
        // The episode also counts the steps after the last tick's reading.
        assert!(
            summary <= f.contacts && f.contacts <= summary + 1,
            "{}: summary {summary}, episode {}",
            f.rover,
            f.contacts
        );
        eprintln!("{}: {summary} contacts", f.rover);
    }
}

/// With `[safety] scan` on among rocks, the episode reads each tick's ranges from its World
/// as the lockstep run's Supervisors read them from the simulator (the same step, the same
/// noise), and the two agree. A unit of noise on the ranges puts some hits off the rocks'
/// known edges, where the filter keeps clear of them as of things unknown: the figures are
/// not those of the same world with the scan off.
#[test]
fn episode_matches_lockstep_tcp_run_with_the_scan() {
    let rocks = "[obstacles]\ndensity = 25\nradius = [1.5, 4.0]\nkeep_clear_of_start = 6\nlateral = 6\nleader_margin = 2\n";
    let on = agree(
        &format!("scan_noise_sd = 1.0\n[safety]\nscan = true\n{rocks}"),
        3,
        &[3],
    );
    let off = agree(&format!("scan_noise_sd = 1.0\n{rocks}"), 3, &[3]);
    assert_ne!(on, off, "the scan changed nothing");
}
