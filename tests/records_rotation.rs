//! `[records]` on a real `convoy run` (lockstep: minutes of simulated time in a second):
//! a tiny `max_mb` rotates each follower's file many times, the rotations are gzipped with
//! a summary each and pruned to `keep`; `max_age_s` rotates by simulated time;
//! `per_tick = false` writes no records; and the rows, rotated or not, are the same.
mod common;

use std::io::Read;
use std::path::Path;

use common::*;

const BASE: &str = "[simulator]\nlockstep = true\nbase_port = 0\n[run]\nduration_s = 120\n";

fn run(dir: &Path, name: &str, records: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let (out, _) = run_to_end(
        dir,
        name,
        &format!("{BASE}{records}\n{}", chain_rovers(2, None)),
    );
    out.join("records")
}

fn names(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    n.sort();
    n
}

fn gunzip(p: &Path) -> String {
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(p).unwrap())
        .read_to_string(&mut text)
        .unwrap();
    text
}

/// Data rows (the header dropped) of a CSV text.
fn rows(text: &str) -> Vec<&str> {
    text.lines().skip(1).collect()
}

#[test]
fn a_tiny_max_mb_rotates_gzips_summarises_and_keeps_only_the_newest() {
    let dir = tempfile::tempdir().unwrap();
    let plain = run(&dir.path().join("plain"), "p.toml", "");
    let rotated = run(
        &dir.path().join("r"),
        "r.toml",
        "[records]\nmax_mb = 0.05\nkeep = 3\n",
    );
    let whole = std::fs::read_to_string(plain.join("Rover.csv")).unwrap();
    let header = whole.lines().next().unwrap();
    let all = rows(&whole);
    assert!(
        whole.len() > 4 * 50_000,
        "a run too short to rotate: {} bytes",
        whole.len()
    );
    let expected_rotations = whole.len() / 50_000;

    let files = names(&rotated);
    for rover in ["Rover", "Follower2"] {
        let gz: Vec<&String> = files
            .iter()
            .filter(|f| f.starts_with(&format!("{rover}.")) && f.ends_with(".csv.gz"))
            .collect();
        // Only the newest `keep`, numbered on from the first: the oldest were deleted.
        assert_eq!(gz.len(), 3, "{files:?}");
        let last: usize = gz[2][rover.len() + 1..rover.len() + 7].parse().unwrap();
        assert!(last >= expected_rotations, "{files:?}");
        for g in &gz {
            let stem = g.trim_end_matches(".csv.gz");
            assert!(files.contains(&format!("{stem}.summary.csv")), "{files:?}");
            assert!(
                !files.contains(&format!("{stem}.csv")),
                "left uncompressed: {files:?}"
            );
        }
        assert_eq!(
            files
                .iter()
                .filter(|f| f.starts_with(&format!("{rover}.")) && f.ends_with(".summary.csv"))
                .count(),
            3,
            "{files:?}"
        );
    }
    // Each rotation is a whole CSV of its own: the header, then at most max_mb and a row.
    // Together with the live file they are the last rows of the unrotated run, in order.
    let mut tail = Vec::new();
    let mut sizes = Vec::new();
    for g in files
        .iter()
        .filter(|f| f.starts_with("Rover.") && f.ends_with(".csv.gz"))
    {
        let text = gunzip(&rotated.join(g));
        assert_eq!(text.lines().next(), Some(header));
        sizes.push(text.len());
        let stem = g.trim_end_matches(".csv.gz");
        let (h, summary) = read_csv(&rotated.join(format!("{stem}.summary.csv")));
        assert_eq!(summary.len(), 1);
        assert_eq!(
            summary[0][col(&h, "ticks")],
            rows(&text).len().to_string(),
            "{g}"
        );
        assert_eq!(summary[0][col(&h, "rover")], "Rover");
        tail.extend(rows(&text).into_iter().map(str::to_string));
    }
    assert!(
        sizes.iter().all(|s| (50_000..52_000).contains(s)),
        "{sizes:?}"
    );
    let live = std::fs::read_to_string(rotated.join("Rover.csv")).unwrap();
    assert_eq!(live.lines().next(), Some(header));
    tail.extend(rows(&live).into_iter().map(str::to_string));
    assert_eq!(
        tail[..],
        all[all.len() - tail.len()..],
        "rows changed by rotation"
    );
    // The run's own summary is the whole run's, as without rotation.
    let (h, s) = read_csv(&rotated.parent().unwrap().join("summary.csv"));
    assert_eq!(s[0][col(&h, "ticks")], all.len().to_string());
}

#[test]
fn max_age_s_rotates_by_simulated_time_and_per_tick_false_writes_none() {
    let dir = tempfile::tempdir().unwrap();
    let rotated = run(
        dir.path(),
        "a.toml",
        "[records]\nmax_age_s = 30\nkeep = 100\n",
    );
    let files = names(&rotated);
    let gz: Vec<&String> = files
        .iter()
        .filter(|f| f.starts_with("Rover.") && f.ends_with(".csv.gz"))
        .collect();
    // 120 s at one rotation per 30 s: three rotated, the last 30 s live.
    assert_eq!(gz.len(), 3, "{files:?}");
    for g in gz {
        let text = gunzip(&rotated.join(g));
        let times: Vec<f64> = rows(&text)
            .iter()
            .map(|r| r.split(',').next().unwrap().parse().unwrap())
            .collect();
        let span = times.last().unwrap() - times[0];
        assert!((29.0..30.01).contains(&span), "{g}: {span} s");
    }

    let off_dir = dir.path().join("off");
    std::fs::create_dir_all(&off_dir).unwrap();
    let (out, _) = run_to_end(
        &off_dir,
        "o.toml",
        &format!(
            "{BASE}[records]\nper_tick = false\n{}",
            chain_rovers(2, None)
        ),
    );
    assert!(out.join("summary.csv").exists());
    let left = std::fs::read_dir(out.join("records")).map_or(0, |d| d.count());
    assert_eq!(left, 0, "per-tick records written with per_tick = false");
}
