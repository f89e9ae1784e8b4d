//! Per-tick CSV records, per-follower band tallies, and the run summary (CSV and table);
//! [`rotate`]: rotation and retention of the per-tick records (`[records]`); [`scene`]: the
//! world's rocks, terrain and intruders in `scene.json`, for the replay.
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod rotate;
mod row;
pub mod scene;
mod summary;

use crate::band::Tally;
use crate::config::RecordsConfig;
use crate::control::LawConfig;
use crate::metrics::FollowerSnapshot;
pub use row::{Controlled, RowHeader};
pub use summary::read_summary;

/// One control tick of one follower. The original recorder's columns come first, under
/// their original names, so the original analysis scripts read these files unchanged.
#[derive(Debug, Clone, Serialize)]
pub struct TickRow {
    /// Simulated seconds since the run started.
    pub time: f64,
    pub delta_time: f64,
    pub follower_world_cs_x: f64,
    pub follower_world_cs_z: f64,
    pub follower_compass_heading: f64,
    pub leader_world_cs_x: f64,
    pub leader_world_cs_z: f64,
    pub leader_follower_cs_x: f64,
    pub leader_follower_cs_z: f64,
    /// Bearing of the leader in the follower's frame, degrees, clockwise positive.
    pub compass_relative_error_heading: f64,
    pub linear_distance_error: f64,
    pub omega: f64,
    pub v: f64,
    pub v_without_angle_error: f64,
    pub v_max: f64,
    pub left_wheel_velocity: i32,
    pub right_wheel_velocity: i32,
    pub follower_wheel_radius: f64,
    pub follower_axle_length: f64,
    pub proportional_gain: f64,
    pub integral_gain: f64,
    pub derivative_gain: f64,
    pub logistic_function_mid: f64,
    pub logistic_function_growth_rate: f64,
    pub lin_val_err_deriv_coeff: f64,
    pub max_follower_distance: f64,
    pub min_follower_distance: f64,
    pub optimal_follower_distance: f64,
    // Beyond the original recorder:
    pub rover: String,
    pub leader: String,
    pub distance: f64,
    pub band_state: &'static str,
    pub follower_speed: f64,
    pub leader_compass_heading: f64,
    pub leader_speed: f64,
    /// Age of the leader's pose on the board when the command was computed, ms (wall clock).
    pub leader_pose_age_ms: f64,
    /// Why the watchdog stopped the follower this tick (`disconnected`, `follower_unread`,
    /// `no_leader_pose`, `leader_stale`); empty when the controller drove it. A stopped
    /// tick commands (0, 0) and leaves what it could not know as NaN.
    pub watchdog: &'static str,
    /// Contacts with other rovers this follower began since the last tick's sample, as our
    /// simulator counts them (`contacts()`, docs/protocol.md); empty when the simulator
    /// is not known to be ours (external, real time) or did not say.
    pub contacts: Option<u64>,
    /// What the safety filter did to the law's command: `none`, `slowing`, `steering` or
    /// `stopped`; empty on a tick the watchdog stopped (or with `[safety] enabled = false`
    /// it is `none` throughout).
    pub avoid: &'static str,
    /// The least time to collision with any rover or obstacle within the filter's radius,
    /// if everything kept its velocity, s; empty when nothing is closing.
    pub ttc: Option<f64>,
}

/// A slotted follower's columns after a [`TickRow`]'s (only its records have them, so the
/// records of a convoy without slots are what they always were).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlotColumns {
    /// Where the slot was, world coordinates.
    pub slot_x: f64,
    pub slot_z: f64,
    /// Direction of the leader's path at the slot, degrees clockwise from +z.
    pub slot_heading: f64,
    /// Distance from the slot, signed by its along-track part (positive: behind the slot,
    /// too far): what the band applies to.
    pub slot_error: f64,
    /// Along the path's direction, positive when behind the slot.
    pub slot_along: f64,
    /// Across it, positive when to the right of the slot.
    pub slot_lateral: f64,
}

impl SlotColumns {
    /// A tick without a slot reading (the watchdog stopped it).
    pub const NONE: SlotColumns = SlotColumns {
        slot_x: f64::NAN,
        slot_z: f64::NAN,
        slot_heading: f64::NAN,
        slot_error: f64::NAN,
        slot_along: f64::NAN,
        slot_lateral: f64::NAN,
    };
}

/// The `scan` column of a follower that asks for `scan()` (`[safety] scan = true`): the
/// tick's eight ranges (ray 0 ahead, then clockwise every 45 degrees) joined by `;`, empty
/// on a tick without a reading. Only such a follower's records have it, after every other
/// column, so the records of a run without the scan are what they always were.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanColumn {
    pub scan: String,
}

impl ScanColumn {
    pub fn of(ranges: Option<&[f64]>) -> Self {
        let scan = ranges.map_or_else(String::new, |r| {
            r.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(";")
        });
        Self { scan }
    }
}

/// The gains of a law, flattened to the recorder's columns.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct GainColumns {
    pub proportional_gain: f64,
    pub integral_gain: f64,
    pub derivative_gain: f64,
    pub logistic_function_mid: f64,
    pub logistic_function_growth_rate: f64,
    pub lin_val_err_deriv_coeff: f64,
    pub v_max: f64,
    pub follower_wheel_radius: f64,
    pub follower_axle_length: f64,
}

impl GainColumns {
    pub fn of(law: &LawConfig) -> Self {
        match law {
            LawConfig::Seed(g) => GainColumns {
                proportional_gain: g.k_p,
                integral_gain: g.k_i,
                derivative_gain: g.k_d,
                logistic_function_mid: g.mid,
                logistic_function_growth_rate: g.growth,
                lin_val_err_deriv_coeff: g.coeff,
                v_max: g.v_max,
                follower_wheel_radius: g.wheel_radius,
                follower_axle_length: g.axle_length,
            },
            // The columns are the seed law's; other laws leave them empty (NaN).
            LawConfig::Predictive(_) => GainColumns {
                proportional_gain: f64::NAN,
                integral_gain: f64::NAN,
                derivative_gain: f64::NAN,
                logistic_function_mid: f64::NAN,
                logistic_function_growth_rate: f64::NAN,
                lin_val_err_deriv_coeff: f64::NAN,
                v_max: f64::NAN,
                follower_wheel_radius: f64::NAN,
                follower_axle_length: f64::NAN,
            },
        }
    }
}

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create {path}: {cause}")]
    Create { path: PathBuf, cause: io::Error },
    #[error("cannot write {path}: {cause}")]
    Write { path: PathBuf, cause: csv::Error },
    #[error("cannot read {path}: {cause}")]
    Read { path: PathBuf, cause: csv::Error },
    #[error("{path}: no column `{column}`")]
    MissingColumn { path: PathBuf, column: String },
    #[error("{path}, line {line}: `{column}` = {value:?}: {reason}")]
    BadValue {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
        reason: String,
    },
    #[error("{path}: no follower in the summary")]
    Empty { path: PathBuf },
}

/// Writes one follower's ticks to `DIR/records/<rover>.csv`, rotated as `[records]` says.
pub struct Recorder {
    path: PathBuf,
    writer: csv::Writer<rotate::Counted<BufWriter<File>>>,
    rotation: Option<rotate::Rotation>,
}

impl Recorder {
    /// One growing file, never rotated.
    pub fn create(out_dir: &Path, rover: &str) -> Result<Recorder, RecordError> {
        Self::with_policy(out_dir, rover, RecordsConfig::UNBOUNDED)
    }

    /// The follower's recorder as `[records]` says: none when per-tick records are off.
    pub fn for_config(
        out_dir: &Path,
        rover: &str,
        policy: &RecordsConfig,
    ) -> Result<Option<Recorder>, RecordError> {
        if !policy.per_tick {
            return Ok(None);
        }
        Self::with_policy(out_dir, rover, *policy).map(Some)
    }

    fn with_policy(
        out_dir: &Path,
        rover: &str,
        policy: RecordsConfig,
    ) -> Result<Recorder, RecordError> {
        let dir = out_dir.join("records");
        std::fs::create_dir_all(&dir).map_err(|cause| RecordError::Create {
            path: dir.clone(),
            cause,
        })?;
        let path = dir.join(format!("{rover}.csv"));
        let writer = open(&path)?;
        Ok(Recorder {
            rotation: policy
                .rotates()
                .then(|| rotate::Rotation::new(policy, &dir, rover)),
            path,
            writer,
        })
    }

    pub fn write(&mut self, row: &TickRow) -> Result<(), RecordError> {
        self.write_full(row, None, None)
    }

    /// A slotted follower's row: the [`TickRow`] columns, then the slot's.
    pub fn write_with_slot(
        &mut self,
        row: &TickRow,
        slot: &SlotColumns,
    ) -> Result<(), RecordError> {
        self.write_full(row, Some(slot), None)
    }

    /// A row with the columns only some followers have: a slot's, then the scan's.
    pub fn write_full(
        &mut self,
        row: &TickRow,
        slot: Option<&SlotColumns>,
        scan: Option<&ScanColumn>,
    ) -> Result<(), RecordError> {
        let written = match (slot, scan) {
            (None, None) => self.writer.serialize(row),
            (Some(slot), None) => self.writer.serialize((row, slot)),
            (None, Some(scan)) => self.writer.serialize((row, scan)),
            (Some(slot), Some(scan)) => self.writer.serialize((row, slot, scan)),
        };
        written.map_err(|cause| RecordError::Write {
            path: self.path.clone(),
            cause,
        })?;
        self.after(row)
    }

    /// Counts the row into its segment and rotates the file when it is due.
    fn after(&mut self, row: &TickRow) -> Result<(), RecordError> {
        let Some(rotation) = self.rotation.as_mut() else {
            return Ok(());
        };
        rotation.segment.add(row);
        if !rotation.due(self.writer.get_ref().bytes, row.time) {
            return Ok(());
        }
        self.writer.flush().map_err(|e| RecordError::Write {
            path: self.path.clone(),
            cause: e.into(),
        })?;
        // Renamed under the open (flushed) writer, then the live name starts afresh with
        // its own header, and the full file, closed, goes to the compressor.
        let moved = rotation.move_aside(&self.path)?;
        self.writer = open(&self.path)?;
        rotation.compress(moved);
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|e| RecordError::Write {
            path: self.path.clone(),
            cause: e.into(),
        })
    }
}

const CSV_BUFFER_BYTES: usize = 256;

fn open(path: &Path) -> Result<csv::Writer<rotate::Counted<BufWriter<File>>>, RecordError> {
    let file = File::create(path).map_err(|cause| RecordError::Create {
        path: path.to_path_buf(),
        cause,
    })?;
    // csv's own buffer small, so that what the counter has seen is the file's size within
    // a row (rotation by size); the BufWriter below does the buffering. The bytes written
    // are the same either way.
    Ok(csv::WriterBuilder::new()
        .buffer_capacity(CSV_BUFFER_BYTES)
        .from_writer(rotate::Counted {
            inner: BufWriter::new(file),
            bytes: 0,
        }))
}

/// One row of `summary.csv`: a follower's whole run.
/// Read back, only the band columns are required: a summary of an older version, without
/// the timing and health columns, still loads (those read as 0).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SummaryRow {
    pub rover: String,
    pub leader: String,
    pub in_band_pct: f64,
    pub too_far_pct: f64,
    pub too_close_pct: f64,
    pub ticks: u64,
    pub min_distance: f64,
    /// Root mean square of (distance - optimal) over the run.
    pub spacing_rms: f64,
    // The gains, spelled out: the csv crate cannot serialize flattened structs.
    pub proportional_gain: f64,
    pub integral_gain: f64,
    pub derivative_gain: f64,
    pub logistic_function_mid: f64,
    pub logistic_function_growth_rate: f64,
    pub lin_val_err_deriv_coeff: f64,
    pub v_max: f64,
    // Timing, on the run clock (wall in real time, simulated in lockstep); 0 without metrics.
    /// Commands sent (`setLRPower`), the final stop excluded.
    pub commands: u64,
    /// Command intervals longer than 1.5 control periods.
    pub deadline_misses: u64,
    /// Commands that stopped the follower because its own or its leader's pose was missing.
    pub stale_stops: u64,
    pub command_interval_p50_ms: f64,
    pub command_interval_p99_ms: f64,
    pub command_interval_max_ms: f64,
    /// Command sent minus the leader's pose sampled: the chain lag.
    pub leader_pose_age_p50_ms: f64,
    pub leader_pose_age_p99_ms: f64,
    pub leader_pose_age_max_ms: f64,
    /// Own pose request sent to command sent.
    pub tick_latency_p50_ms: f64,
    pub tick_latency_p99_ms: f64,
    pub tick_latency_max_ms: f64,
    // Reliability counters (see `Health`), after every column other tools already read.
    pub watchdog_stops: u64,
    pub stale_ticks: u64,
    pub bad_replies: u64,
    pub timeouts: u64,
    pub reconnects: u64,
    /// Contacts with other rovers during the run, as the simulator counted them (0 when it
    /// does not count them: see `TickRow::contacts`).
    #[serde(default)]
    pub contacts: u64,
}

/// What went wrong during one follower's run, and how often.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Health {
    /// Watchdog episodes: runs of consecutive ticks on which the follower was stopped.
    pub watchdog_stops: u64,
    /// Ticks on which the watchdog stopped the follower (not counted in the band tally).
    pub stale_ticks: u64,
    /// Lines from the simulator that were not the reply asked for (malformed, non-finite,
    /// too long, for another instance, wrong number of values).
    pub bad_replies: u64,
    /// Replies that did not come in time.
    pub timeouts: u64,
    /// Connections made again after one was lost.
    pub reconnects: u64,
}

impl Health {
    pub fn is_clean(&self) -> bool {
        *self == Health::default()
    }
}

impl SummaryRow {
    /// Adds the reliability counters.
    pub fn with_health(mut self, h: Health) -> Self {
        self.watchdog_stops = h.watchdog_stops;
        self.stale_ticks = h.stale_ticks;
        self.bad_replies = h.bad_replies;
        self.timeouts = h.timeouts;
        self.reconnects = h.reconnects;
        self
    }

    pub fn new(
        rover: &str,
        leader: &str,
        tally: &Tally,
        min_distance: f64,
        spacing_rms: f64,
        gains: GainColumns,
    ) -> Self {
        SummaryRow {
            rover: rover.to_string(),
            leader: leader.to_string(),
            in_band_pct: tally.in_band_pct(),
            too_far_pct: tally.too_far_pct(),
            too_close_pct: tally.too_close_pct(),
            ticks: tally.ticks(),
            min_distance,
            spacing_rms,
            proportional_gain: gains.proportional_gain,
            integral_gain: gains.integral_gain,
            derivative_gain: gains.derivative_gain,
            logistic_function_mid: gains.logistic_function_mid,
            logistic_function_growth_rate: gains.logistic_function_growth_rate,
            lin_val_err_deriv_coeff: gains.lin_val_err_deriv_coeff,
            v_max: gains.v_max,
            commands: 0,
            deadline_misses: 0,
            stale_stops: 0,
            command_interval_p50_ms: 0.0,
            command_interval_p99_ms: 0.0,
            command_interval_max_ms: 0.0,
            leader_pose_age_p50_ms: 0.0,
            leader_pose_age_p99_ms: 0.0,
            leader_pose_age_max_ms: 0.0,
            tick_latency_p50_ms: 0.0,
            tick_latency_p99_ms: 0.0,
            tick_latency_max_ms: 0.0,
            watchdog_stops: 0,
            stale_ticks: 0,
            bad_replies: 0,
            timeouts: 0,
            reconnects: 0,
            contacts: 0,
        }
    }

    /// The same row with the timing columns filled from a follower's metrics.
    pub fn with_timing(self, m: &FollowerSnapshot) -> Self {
        let (c, a, l) = (m.command_interval, m.leader_pose_age, m.tick_latency);
        SummaryRow {
            commands: m.commands,
            deadline_misses: m.deadline_misses,
            stale_stops: m.stale_stops,
            command_interval_p50_ms: c.p50_ms,
            command_interval_p99_ms: c.p99_ms,
            command_interval_max_ms: c.max_ms,
            leader_pose_age_p50_ms: a.p50_ms,
            leader_pose_age_p99_ms: a.p99_ms,
            leader_pose_age_max_ms: a.max_ms,
            tick_latency_p50_ms: l.p50_ms,
            tick_latency_p99_ms: l.p99_ms,
            tick_latency_max_ms: l.max_ms,
            ..self
        }
    }
}

pub fn write_summary(path: &Path, rows: &[SummaryRow]) -> Result<(), RecordError> {
    let file = File::create(path).map_err(|cause| RecordError::Create {
        path: path.to_path_buf(),
        cause,
    })?;
    let mut w = csv::Writer::from_writer(BufWriter::new(file));
    let err = |cause: csv::Error| RecordError::Write {
        path: path.to_path_buf(),
        cause,
    };
    for r in rows {
        w.serialize(r).map_err(err)?;
    }
    w.flush().map_err(|e| err(e.into()))
}

/// The table printed at the end of a run.
pub fn summary_table(rows: &[SummaryRow]) -> String {
    let mut s = format!(
        "{:<12} {:<12} {:>8} {:>8} {:>9} {:>7} {:>8}\n",
        "follower", "leader", "in band", "too far", "too close", "ticks", "min dist"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<12} {:<12} {:>7.1}% {:>7.1}% {:>8.1}% {:>7} {:>8.2}\n",
            r.rover,
            r.leader,
            r.in_band_pct,
            r.too_far_pct,
            r.too_close_pct,
            r.ticks,
            r.min_distance
        ));
    }
    s
}

/// The timing table printed after the band table: p50 / p99 / max per follower, ms.
pub fn timing_table(rows: &[SummaryRow]) -> String {
    let mut s = format!(
        "{:<12} {:>22} {:>22} {:>22} {:>8} {:>7}\n",
        "follower",
        "cmd interval p50/p99/max",
        "leader age p50/p99/max",
        "tick lat p50/p99/max",
        "commands",
        "misses"
    );
    let three = |a: f64, b: f64, c: f64| format!("{a:.1}/{b:.1}/{c:.1}");
    for r in rows {
        s.push_str(&format!(
            "{:<12} {:>22} {:>22} {:>22} {:>8} {:>7}\n",
            r.rover,
            three(
                r.command_interval_p50_ms,
                r.command_interval_p99_ms,
                r.command_interval_max_ms
            ),
            three(
                r.leader_pose_age_p50_ms,
                r.leader_pose_age_p99_ms,
                r.leader_pose_age_max_ms
            ),
            three(
                r.tick_latency_p50_ms,
                r.tick_latency_p99_ms,
                r.tick_latency_max_ms
            ),
            r.commands,
            r.deadline_misses
        ));
    }
    s.push_str("(ms, on the run clock: wall time in real time, simulated time in lockstep)\n");
    s
}

/// The reliability counters of the followers that had trouble, or `None` when none had.
pub fn health_table(rows: &[SummaryRow]) -> Option<String> {
    let troubled: Vec<&SummaryRow> = rows
        .iter()
        .filter(|r| {
            r.watchdog_stops + r.stale_ticks + r.bad_replies + r.timeouts + r.reconnects > 0
        })
        .collect();
    if troubled.is_empty() {
        return None;
    }
    let mut s = format!(
        "{:<12} {:>9} {:>11} {:>11} {:>8} {:>10}\n",
        "follower", "stopped", "stale ticks", "bad replies", "timeouts", "reconnects"
    );
    for r in troubled {
        s.push_str(&format!(
            "{:<12} {:>9} {:>11} {:>11} {:>8} {:>10}\n",
            r.rover, r.watchdog_stops, r.stale_ticks, r.bad_replies, r.timeouts, r.reconnects
        ));
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::band::BandState;

    #[test]
    fn tally_percentages() {
        let mut t = Tally::default();
        for _ in 0..3 {
            t.add(BandState::InBand);
        }
        t.add(BandState::TooFar);
        assert_eq!(t.ticks(), 4);
        assert_eq!(t.in_band_pct(), 75.0);
        assert_eq!(t.too_far_pct(), 25.0);
        assert_eq!(t.too_close_pct(), 0.0);
        assert_eq!(Tally::default().in_band_pct(), 0.0);
    }

    #[test]
    fn summary_round_trips_through_csv() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = Tally::default();
        t.add(BandState::TooClose);
        let rows = vec![SummaryRow::new(
            "Rover",
            "Leader",
            &t,
            11.5,
            1.5,
            GainColumns::default(),
        )];
        let path = dir.path().join("summary.csv");
        write_summary(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("rover,leader,in_band_pct,too_far_pct,too_close_pct,ticks,min_distance,spacing_rms,proportional_gain"), "{text}");
        assert!(
            text.contains("Rover,Leader,0.0,0.0,100.0,1,11.5,1.5"),
            "{text}"
        );
        assert!(summary_table(&rows).contains("Rover"));
        assert_eq!(read_summary(&path).unwrap(), rows);
        assert!(text.lines().next().unwrap().ends_with(
            "v_max,commands,deadline_misses,stale_stops,command_interval_p50_ms,command_interval_p99_ms,command_interval_max_ms,leader_pose_age_p50_ms,leader_pose_age_p99_ms,leader_pose_age_max_ms,tick_latency_p50_ms,tick_latency_p99_ms,tick_latency_max_ms,watchdog_stops,stale_ticks,bad_replies,timeouts,reconnects,contacts"
        ));
        assert!(timing_table(&rows).contains("Rover"));
    }
}
