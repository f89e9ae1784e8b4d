//! A served convoy's records read while it runs: each rover's rows (time, leader, band
//! state, contacts, distance to its leader), and waiting for one to be in band.
use std::path::Path;
use std::time::{Duration, Instant};

use super::col;

/// A rover's record rows: time, leader, band state, contacts, distance to its leader.
pub fn rows(out: &Path, rover: &str) -> Vec<(f64, String, String, String, f64)> {
    let path = out.join("records").join(format!("{rover}.csv"));
    if !path.exists() {
        return Vec::new();
    }
    let (h, rows) = read_growing(&path);
    if h.is_empty() {
        // Created, its header not written yet.
        return Vec::new();
    }
    let (t, l, b, c, d) = (
        col(&h, "time"),
        col(&h, "leader"),
        col(&h, "band_state"),
        col(&h, "contacts"),
        col(&h, "distance"),
    );
    rows.iter()
        .filter(|r| r.len() == h.len())
        .map(|r| {
            (
                r[t].parse().unwrap_or(f64::NAN),
                r[l].clone(),
                r[b].clone(),
                r[c].clone(),
                r[d].parse().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// Waits (at most `within` of wall time) until `rover`'s records have a row in band
/// with `leader`, and returns its time.
pub fn wait_in_band(out: &Path, rover: &str, leader: &str, within: Duration) -> f64 {
    let deadline = Instant::now() + within;
    loop {
        if let Some(r) = rows(out, rover)
            .iter()
            .find(|r| r.1 == leader && r.2 == "in_band")
        {
            return r.0;
        }
        assert!(
            Instant::now() < deadline,
            "{rover} never in band behind {leader}; last rows {:?}",
            rows(out, rover).iter().rev().take(3).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Reads a records file that is still being written: its last line may be cut off
/// mid-row (a row shorter than the header, left out by `rows`), which the strict reader
/// refuses with an error.
fn read_growing(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let Ok(mut rdr) = csv::ReaderBuilder::new().flexible(true).from_path(path) else {
        return (Vec::new(), Vec::new());
    };
    let headers = rdr
        .headers()
        .map(|h| h.iter().map(String::from).collect())
        .unwrap_or_default();
    let rows = rdr
        .records()
        .filter_map(Result::ok)
        .map(|r| r.iter().map(String::from).collect())
        .collect();
    (headers, rows)
}
