//! Rotation of one follower's per-tick records (`[records] max_mb`, `max_age_s`, `keep`):
//! the live file stays `records/<rover>.csv`; a full one becomes `<rover>.NNNNNN.csv`
//! beside its segment's summary `<rover>.NNNNNN.summary.csv`, is gzipped on a thread of
//! its own (a tick never waits for the compressor), and rotations past `keep` are deleted.
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use tracing::warn;

use super::{write_summary, GainColumns, RecordError, SummaryRow, TickRow};
use crate::band::{BandState, Tally};
use crate::config::RecordsConfig;

/// A writer that counts the bytes through it (the live file's size, without a stat).
pub(super) struct Counted<W> {
    pub inner: W,
    pub bytes: u64,
}

impl<W: Write> Write for Counted<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// What one segment's rows add up to, for its summary.
#[derive(Debug, Default)]
pub(super) struct Segment {
    first_time: Option<f64>,
    last: Option<(String, String, GainColumns)>,
    tally: Tally,
    min_distance: f64,
    spacing_sq: f64,
    spacing_n: u64,
    contacts: u64,
}

impl Segment {
    pub fn add(&mut self, row: &TickRow) {
        self.first_time.get_or_insert(row.time);
        self.last = Some((row.rover.clone(), row.leader.clone(), gains_of(row)));
        let state = match row.band_state {
            "in_band" => Some(BandState::InBand),
            "too_far" => Some(BandState::TooFar),
            "too_close" => Some(BandState::TooClose),
            // A watchdog-stopped tick: no band reading.
            _ => None,
        };
        if let Some(s) = state {
            self.tally.add(s);
        }
        if row.distance.is_finite() {
            if self.spacing_n == 0 || row.distance < self.min_distance {
                self.min_distance = row.distance;
            }
            let e = row.distance - row.optimal_follower_distance;
            self.spacing_sq += e * e;
            self.spacing_n += 1;
        }
        self.contacts += row.contacts.unwrap_or(0);
    }

    /// Simulated seconds from the segment's first row to `time`.
    pub fn age_s(&self, time: f64) -> f64 {
        self.first_time.map_or(0.0, |t| time - t)
    }

    fn summary(&self) -> Option<SummaryRow> {
        let (rover, leader, gains) = self.last.clone()?;
        let rms = if self.spacing_n > 0 {
            (self.spacing_sq / self.spacing_n as f64).sqrt()
        } else {
            f64::NAN
        };
        let min = if self.spacing_n > 0 {
            self.min_distance
        } else {
            f64::NAN
        };
        let mut row = SummaryRow::new(&rover, &leader, &self.tally, min, rms, gains);
        row.contacts = self.contacts;
        Some(row)
    }
}

fn gains_of(r: &TickRow) -> GainColumns {
    GainColumns {
        proportional_gain: r.proportional_gain,
        integral_gain: r.integral_gain,
        derivative_gain: r.derivative_gain,
        logistic_function_mid: r.logistic_function_mid,
        logistic_function_growth_rate: r.logistic_function_growth_rate,
        lin_val_err_deriv_coeff: r.lin_val_err_deriv_coeff,
        v_max: r.v_max,
        follower_wheel_radius: r.follower_wheel_radius,
        follower_axle_length: r.follower_axle_length,
    }
}

const GZIP_STACK_BYTES: usize = 2 * 1024 * 1024;
/// Compressors of one follower running at once, at most.
const MAX_COMPRESSORS: usize = 4;

/// One follower's rotation state.
pub(super) struct Rotation {
    pub policy: RecordsConfig,
    pub segment: Segment,
    dir: PathBuf,
    rover: String,
    /// The last rotation's number (files are numbered from 1, oldest first).
    serial: u64,
    /// Compressors still running (a tick never waits for one; they are joined when the
    /// recorder is dropped at the end of the run).
    compressing: Vec<JoinHandle<()>>,
}

impl Rotation {
    /// Numbering goes on after what an earlier run left in `dir`, so nothing is overwritten.
    pub fn new(policy: RecordsConfig, dir: &Path, rover: &str) -> Self {
        let serial = rotations(dir, rover).last().map_or(0, |(n, _)| *n);
        Self {
            policy,
            segment: Segment::default(),
            dir: dir.to_path_buf(),
            rover: rover.to_string(),
            serial,
            compressing: Vec::new(),
        }
    }

    /// Is the live file due, after a row at `time` made it `bytes` long?
    pub fn due(&self, bytes: u64, time: f64) -> bool {
        self.policy.max_bytes.is_some_and(|m| bytes >= m)
            || self
                .policy
                .max_age_s
                // Times are sums of periods: 30.0 may come as 29.999999999.
                .is_some_and(|a| self.segment.age_s(time) >= a - 1e-6)
    }

    /// Moves the flushed live file `live` aside as the next rotation and writes its
    /// segment's summary; returns where it went.
    pub fn move_aside(&mut self, live: &Path) -> Result<PathBuf, RecordError> {
        self.serial += 1;
        let stem = format!("{}.{:06}", self.rover, self.serial);
        let moved = self.dir.join(format!("{stem}.csv"));
        std::fs::rename(live, &moved).map_err(|cause| RecordError::Create {
            path: moved.clone(),
            cause,
        })?;
        if let Some(row) = std::mem::take(&mut self.segment).summary() {
            write_summary(&self.dir.join(format!("{stem}.summary.csv")), &[row])?;
        }
        Ok(moved)
    }

    /// Gzips a moved file on a thread of its own, then prunes past `keep`.
    pub fn compress(&mut self, moved: PathBuf) {
        self.compressing.retain(|t| !t.is_finished());
        // Threads stay bounded even when rotations come faster than gzip (a tiny max_mb):
        // then, and only then, a tick waits for the oldest.
        if self.compressing.len() >= MAX_COMPRESSORS {
            let _ = self.compressing.remove(0).join();
        }
        let (dir, rover, keep) = (self.dir.clone(), self.rover.clone(), self.policy.keep);
        // Not `crate::thread`'s small stack: the deflate state overflows 256 KiB in a debug
        // build. The thread lives for one file, at most one per follower at a time.
        let spawned = std::thread::Builder::new()
            .name(format!("records-gzip-{rover}"))
            .stack_size(GZIP_STACK_BYTES)
            .spawn(move || {
            if let Err(e) = gzip(&moved) {
                warn!(file = %moved.display(), error = %e, "cannot compress a rotated record; left as it is");
            }
                prune(&dir, &rover, keep);
            });
        match spawned {
            Ok(t) => self.compressing.push(t),
            Err(e) => {
                warn!(error = %e, "cannot start the records compressor; the rotation stays uncompressed")
            }
        }
    }
}

impl Drop for Rotation {
    /// The end of a run: every rotation compressed and pruned before the run reports.
    fn drop(&mut self) {
        for t in self.compressing.drain(..) {
            let _ = t.join();
        }
    }
}

/// `FILE.csv` to `FILE.csv.gz` (written aside, then renamed: a crash leaves no half file
/// under the final name), then the plain file removed.
fn gzip(plain: &Path) -> io::Result<()> {
    let gz = PathBuf::from(format!("{}.gz", plain.display()));
    let part = PathBuf::from(format!("{}.part", gz.display()));
    {
        let mut input = BufReader::new(File::open(plain)?);
        let out = BufWriter::new(File::create(&part)?);
        let mut enc = flate2::write::GzEncoder::new(out, flate2::Compression::default());
        io::copy(&mut input, &mut enc)?;
        enc.finish()?.flush()?;
    }
    std::fs::rename(&part, &gz)?;
    std::fs::remove_file(plain)
}

/// The rotations of `rover` in `dir`, oldest first: (number, path of its data file).
fn rotations(dir: &Path, rover: &str) -> Vec<(u64, PathBuf)> {
    let prefix = format!("{rover}.");
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            let rest = name.strip_prefix(&prefix)?;
            let number = rest
                .strip_suffix(".csv.gz")
                .or_else(|| rest.strip_suffix(".csv"))?;
            // Six digits exactly: `Rover.000001.summary.csv` is not a data file.
            if number.len() < 6 || !number.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            Some((number.parse().ok()?, e.path()))
        })
        .collect();
    found.sort();
    found
}

/// Deletes the oldest rotations (data and summary) beyond the newest `keep`.
fn prune(dir: &Path, rover: &str, keep: usize) {
    let all = rotations(dir, rover);
    let excess = all.len().saturating_sub(keep);
    for (n, data) in all.into_iter().take(excess) {
        let summary = dir.join(format!("{rover}.{n:06}.summary.csv"));
        for p in [data, summary] {
            if let Err(e) = std::fs::remove_file(&p) {
                if e.kind() != io::ErrorKind::NotFound {
                    warn!(file = %p.display(), error = %e, "cannot delete an old rotated record");
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_found_in_order_and_pruned_past_keep() {
        let d = tempfile::tempdir().unwrap();
        for f in [
            "Rover.000002.csv.gz",
            "Rover.000001.csv.gz",
            "Rover.000001.summary.csv",
            "Rover.000002.summary.csv",
            "Rover.000003.csv",
            "Rover.000003.summary.csv",
            "Rover.csv",
            "Rover2.000001.csv.gz",
        ] {
            std::fs::write(d.path().join(f), "x").unwrap();
        }
        let found: Vec<u64> = rotations(d.path(), "Rover").iter().map(|r| r.0).collect();
        assert_eq!(found, [1, 2, 3]);
        prune(d.path(), "Rover", 1);
        let mut left: Vec<String> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [
                "Rover.000003.csv",
                "Rover.000003.summary.csv",
                "Rover.csv",
                "Rover2.000001.csv.gz"
            ]
        );
        assert_eq!(
            Rotation::new(RecordsConfig::UNBOUNDED, d.path(), "Rover").serial,
            3
        );
    }

    #[test]
    fn gzip_round_trips() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("Rover.000001.csv");
        let text = "time,distance\n".to_string() + &"0.1,13.5\n".repeat(1000);
        std::fs::write(&p, &text).unwrap();
        gzip(&p).unwrap();
        assert!(!p.exists());
        let gz = File::open(d.path().join("Rover.000001.csv.gz")).unwrap();
        let mut back = String::new();
        io::Read::read_to_string(&mut flate2::read::GzDecoder::new(gz), &mut back).unwrap();
        assert_eq!(back, text);
    }
}
