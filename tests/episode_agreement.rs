//! An in-process episode and a lockstep TCP run of the same config and seed agree.
mod common;

use common::*;
use convoy::tune::{run_episode, Plant};

#[test]
fn episode_matches_lockstep_tcp_run() {
    let dir = tempfile::tempdir().unwrap();
    for seed in [3u64, 4, 5] {
        let text = format!(
            "[simulator]\nbase_port = 0\n[run]\nduration_s = 60\nseed = {seed}\n{}",
            chain_rovers(2, None)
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
        let episode = run_episode(&cfg, &Plant::default());
        assert_eq!(rows.len(), episode.followers.len());
        for (row, f) in rows.iter().zip(&episode.followers) {
            assert_eq!(row[col(&h, "rover")], f.rover);
            let tcp: f64 = row[col(&h, "in_band_pct")].parse().unwrap();
            let far: f64 = row[col(&h, "too_far_pct")].parse().unwrap();
            let ticks: u64 = row[col(&h, "ticks")].parse().unwrap();
            assert!(
                (tcp - 100.0 * f.in_band).abs() <= 1.0,
                "seed {seed} {}: TCP {tcp} % vs episode {} %",
                f.rover,
                100.0 * f.in_band
            );
            assert!((far - 100.0 * f.too_far).abs() <= 1.0);
            assert_eq!(ticks, f.ticks);
            eprintln!(
                "seed {seed} {}: TCP {tcp} % episode {} %",
                f.rover,
                100.0 * f.in_band
            );
        }
    }
}
