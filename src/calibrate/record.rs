//! One Unity telemetry record read from CSV: columns looked up by header name, bad rows skipped.
use std::path::{Path, PathBuf};

use tracing::warn;

/// Longest believable controller step, s: a record with more is broken.
const MAX_DELTA_TIME_S: f64 = 10.0;

/// Why a record cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The I/O error is in the message, not a `source`, so `{:#}` does not print it twice.
    #[error("{path}: cannot read: {io}")]
    Read { path: PathBuf, io: std::io::Error },
    #[error("{path}: not a CSV record: {message}")]
    Csv { path: PathBuf, message: String },
    #[error("{path}: no column {column:?}")]
    MissingColumn { path: PathBuf, column: &'static str },
    #[error("{path}: broken record, skipped: {reason}")]
    Broken { path: PathBuf, reason: String },
}

impl RecordError {
    /// True for a record that was read but must not be used (the caller warns and goes on).
    pub fn is_broken(&self) -> bool {
        matches!(self, RecordError::Broken { .. })
    }
}

/// One controller iteration as recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The nominal `time` column (a counter of `delta_time`s, not real time).
    pub nominal_time: f64,
    pub follower_x: f64,
    pub follower_z: f64,
    /// Compass heading, degrees clockwise from +z.
    pub follower_heading_deg: f64,
    pub leader_x: f64,
    pub leader_z: f64,
    /// Wheel powers sent: the recorded values were clamped but not rounded; the controller
    /// sent them rounded half to even.
    pub left: f64,
    pub right: f64,
}

/// A whole record: its rows and the controller's sleep.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub path: PathBuf,
    /// File name without the directory, for reports.
    pub name: String,
    /// The controller's sleep per iteration, s (the `delta_time` column, or the step of `time`).
    pub delta_time: f64,
    pub rows: Vec<Row>,
    /// Rows dropped because a value did not parse or was not finite.
    pub skipped_rows: usize,
}

/// A record is broken when more than this share of its rows has a GPS position stuck at (0, 0).
const MAX_STUCK_SHARE: f64 = 0.1;
/// Fewer usable rows than this and there is nothing to calibrate on.
const MIN_ROWS: usize = 10;

const COLUMNS: [&str; 8] = [
    "time",
    "follower_world_cs_x",
    "follower_world_cs_z",
    "follower_compass_heading",
    "leader_world_cs_x",
    "leader_world_cs_z",
    "left_wheel_velocity",
    "right_wheel_velocity",
];

/// Python's `round`: half to even, after the original's clamp to [-100, 100].
pub fn sent_power(recorded: f64) -> f64 {
    recorded.clamp(-100.0, 100.0).round_ties_even()
}

impl Record {
    /// Reads a record file, skipping unparsable rows with a warning.
    pub fn load(path: &Path) -> Result<Record, RecordError> {
        let text = std::fs::read_to_string(path).map_err(|io| RecordError::Read {
            path: path.to_path_buf(),
            io,
        })?;
        Self::parse(&text, path)
    }

    /// Parses record text; `path` names the record in messages.
    pub fn parse(text: &str, path: &Path) -> Result<Record, RecordError> {
        let broken = |reason: String| RecordError::Broken {
            path: path.to_path_buf(),
            reason,
        };
        if text.trim().is_empty() {
            return Err(broken("the file is empty".into()));
        }
        let mut rdr = csv::ReaderBuilder::new()
            .flexible(true)
            .from_reader(text.as_bytes());
        let headers = rdr
            .headers()
            .map_err(|e| RecordError::Csv {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?
            .clone();
        let mut idx = [0usize; 8];
        for (slot, name) in idx.iter_mut().zip(COLUMNS) {
            *slot = headers.iter().position(|h| h.trim() == name).ok_or(
                RecordError::MissingColumn {
                    path: path.to_path_buf(),
                    column: name,
                },
            )?;
        }
        let dt_col = headers.iter().position(|h| h.trim() == "delta_time");
        let mut rows = Vec::new();
        let mut skipped = 0usize;
        let mut delta_time = None;
        for (line, rec) in rdr.records().enumerate() {
            let Ok(rec) = rec else {
                skipped += 1;
                continue;
            };
            let get = |i: usize| {
                rec.get(i)
                    .and_then(|s| s.trim().parse::<f64>().ok())
                    .filter(|v| v.is_finite())
            };
            let vals: Option<Vec<f64>> = idx.iter().map(|&i| get(i)).collect();
            let Some(v) = vals else {
                skipped += 1;
                if skipped <= 3 {
                    warn!("{}: row {}: unparsable, skipped", path.display(), line + 2);
                }
                continue;
            };
            if delta_time.is_none() {
                delta_time = dt_col.and_then(get).filter(|d| *d > 0.0);
            }
            rows.push(Row {
                nominal_time: v[0],
                follower_x: v[1],
                follower_z: v[2],
                follower_heading_deg: v[3],
                leader_x: v[4],
                leader_z: v[5],
                left: sent_power(v[6]),
                right: sent_power(v[7]),
            });
        }
        if skipped > 3 {
            warn!("{}: {skipped} unparsable rows skipped", path.display());
        }
        if rows.len() < MIN_ROWS {
            return Err(broken(format!(
                "{} usable rows (at least {MIN_ROWS} needed)",
                rows.len()
            )));
        }
        let n = rows.len() as f64;
        let stuck = |f: fn(&Row) -> bool| rows.iter().filter(|r| f(r)).count() as f64 / n;
        let follower_stuck = stuck(|r| r.follower_x == 0.0 && r.follower_z == 0.0);
        let leader_stuck = stuck(|r| r.leader_x == 0.0 && r.leader_z == 0.0);
        if follower_stuck > MAX_STUCK_SHARE {
            return Err(broken(format!(
                "follower GPS stuck at (0, 0) in {:.0} % of rows",
                100.0 * follower_stuck
            )));
        }
        if leader_stuck > MAX_STUCK_SHARE {
            return Err(broken(format!(
                "leader GPS stuck at (0, 0) in {:.0} % of rows",
                100.0 * leader_stuck
            )));
        }
        let delta_time = match delta_time {
            Some(d) => d,
            None => nominal_step(&rows).ok_or_else(|| {
                broken("no delta_time column and the time column does not advance".into())
            })?,
        };
        // The controller slept a tenth of a second or so; seconds per tick are not a run.
        if delta_time > MAX_DELTA_TIME_S {
            return Err(broken(format!(
                "delta_time {delta_time} s is more than {MAX_DELTA_TIME_S} s"
            )));
        }
        Ok(Record {
            path: path.to_path_buf(),
            name: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| path.display().to_string()),
            delta_time,
            rows,
            skipped_rows: skipped,
        })
    }
}

/// The median step of the nominal `time` column (recorder versions 1 and 2 have no
/// `delta_time` column; their counter advances by it).
fn nominal_step(rows: &[Row]) -> Option<f64> {
    let mut d: Vec<f64> = rows
        .windows(2)
        .map(|w| w[1].nominal_time - w[0].nominal_time)
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Every `.csv` file under the given files or directories (one level deep), sorted by name
/// with numbers in numeric order, so reports are stable.
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>, RecordError> {
    let mut out = Vec::new();
    for p in paths {
        let meta = std::fs::metadata(p).map_err(|io| RecordError::Read {
            path: p.clone(),
            io,
        })?;
        if meta.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|io| RecordError::Read {
                path: p.clone(),
                io,
            })?;
            let mut files: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|e| e == "csv") && f.is_file())
                .collect();
            files.sort_by_key(|f| natural_key(f));
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Sort key that orders `simulation-record-3-99` before `simulation-record-3-100`.
fn natural_key(p: &Path) -> Vec<(u64, String)> {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut key = Vec::new();
    let mut text = String::new();
    let mut num = String::new();
    for c in name.chars() {
        if c.is_ascii_digit() {
            num.push(c);
        } else {
            if !num.is_empty() {
                key.push((num.parse().unwrap_or(u64::MAX), std::mem::take(&mut text)));
                num.clear();
            }
            text.push(c);
        }
    }
    key.push((num.parse().unwrap_or(0), text));
    key
}

/// The run number `N` of `simulation-record-V-N.csv`, if the name has that shape.
pub fn run_number(name: &str) -> Option<u64> {
    name.trim_end_matches(".csv")
        .rsplit('-')
        .next()?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "time,delta_time,follower_world_cs_x,follower_world_cs_z,follower_compass_heading,leader_world_cs_x,leader_world_cs_z,left_wheel_velocity,right_wheel_velocity\n";

    fn rows(n: usize, f: impl Fn(usize) -> String) -> String {
        let mut s = HEAD.to_string();
        for i in 0..n {
            s.push_str(&f(i));
            s.push('\n');
        }
        s
    }

    #[test]
    fn reads_columns_by_name_and_rounds_powers_half_to_even() {
        let text = rows(12, |i| {
            format!("{},0.1,1.0,{},0.0,1.0,15.0,2.5,-120", i as f64 * 0.1, i)
        });
        let r = Record::parse(&text, Path::new("x.csv")).unwrap();
        assert_eq!(r.rows.len(), 12);
        assert_eq!(r.delta_time, 0.1);
        assert_eq!(r.rows[3].follower_z, 3.0);
        assert_eq!(r.rows[0].left, 2.0);
        assert_eq!(r.rows[0].right, -100.0);
    }

    #[test]
    fn bad_rows_are_skipped_not_fatal() {
        let text = rows(14, |i| {
            if i == 5 {
                "5,0.1,oops,1,0,1,15,0,0".into()
            } else if i == 6 {
                "6,0.1,1".into()
            } else {
                format!("{i},0.1,1.0,{i},0.0,1.0,15.0,0,0")
            }
        });
        let r = Record::parse(&text, Path::new("x.csv")).unwrap();
        assert_eq!(r.rows.len(), 12);
        assert_eq!(r.skipped_rows, 2);
    }

    #[test]
    fn empty_and_stuck_gps_are_broken() {
        let e = Record::parse("", Path::new("e.csv")).unwrap_err();
        assert!(e.is_broken() && e.to_string().contains("e.csv"), "{e}");
        let e = Record::parse(HEAD, Path::new("h.csv")).unwrap_err();
        assert!(e.is_broken(), "{e}");
        let text = rows(20, |i| format!("{i},0.1,1.0,{i},0.0,0.0,0.0,0,0"));
        let e = Record::parse(&text, Path::new("l.csv")).unwrap_err();
        assert!(e.to_string().contains("leader GPS stuck"), "{e}");
        let text = rows(20, |i| format!("{i},0.1,0.0,0.0,0.0,1.0,{i},0,0"));
        let e = Record::parse(&text, Path::new("f.csv")).unwrap_err();
        assert!(e.to_string().contains("follower GPS stuck"), "{e}");
    }

    #[test]
    fn missing_column_is_named() {
        let e = Record::parse("a,b\n1,2\n", Path::new("m.csv")).unwrap_err();
        assert!(!e.is_broken());
        assert!(e.to_string().contains("\"time\""), "{e}");
    }

    #[test]
    fn version_one_records_take_delta_time_from_the_counter() {
        let text = "time,follower_world_cs_x,follower_world_cs_z,follower_compass_heading,leader_world_cs_x,leader_world_cs_z,left_wheel_velocity,right_wheel_velocity\n"
            .to_string()
            + &(0..12)
                .map(|i| format!("{i},1,{i},0,1,15,0,0\n"))
                .collect::<String>();
        let r = Record::parse(&text, Path::new("v1.csv")).unwrap();
        assert_eq!(r.delta_time, 1.0);
    }

    #[test]
    fn natural_order_and_run_numbers() {
        let mut v = [
            PathBuf::from("simulation-record-3-100.csv"),
            PathBuf::from("simulation-record-3-99.csv"),
            PathBuf::from("simulation-record-2-7.csv"),
        ];
        v.sort_by_key(|p| natural_key(p));
        assert_eq!(v[0], PathBuf::from("simulation-record-2-7.csv"));
        assert_eq!(v[2], PathBuf::from("simulation-record-3-100.csv"));
        assert_eq!(run_number("simulation-record-3-107.csv"), Some(107));
    }
}
