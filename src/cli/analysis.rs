//! `convoy referee` and `convoy calibrate`: a judge from outside the daemon, and the rover
//! model against Unity's records. (`replay` and `report` need no more than a call.)
use super::args::{CalibrateArgs, RefereeArgs};
use super::{bad, install_signals, print_out, validate, Failure};
use crate::calibrate::{self, Prepared};
use crate::config::{self, LeaderConfig};
use crate::plant::RoverParams;

/// `convoy referee`.
pub fn referee(a: RefereeArgs) -> Result<(), Failure> {
    let shutdown = install_signals()?;
    Ok(crate::analysis::command::referee(
        &a.config, a.out, a.rate, a.samples, &shutdown,
    )?)
}

/// What `convoy calibrate` does with the records.
enum Calibration {
    Report,
    Fit,
    FitLeader,
}

/// `convoy calibrate`, validated: the records read, the Leader's settings chosen.
pub struct CalibrateJob {
    prepared: Vec<Prepared>,
    skipped: Vec<calibrate::Skipped>,
    leader: LeaderConfig,
    what: Calibration,
    json: bool,
}

impl CalibrateJob {
    pub fn new(a: CalibrateArgs) -> Result<Self, Failure> {
        let leader = match &a.config {
            Some(p) => validate::load(p)?.leader,
            None => config::LeaderConfig::default(),
        };
        let paths = if a.paths.is_empty() {
            vec![validate::calibration_records()]
        } else {
            a.paths
        };
        let (prepared, skipped) = calibrate::load_all(&paths).map_err(|e| {
            Failure::BadInput(anyhow::Error::new(e).context("cannot read the records"))
        })?;
        if prepared.is_empty() {
            return Err(bad(format!(
                "no usable record under {}",
                paths
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let what = if a.fit_leader {
            Calibration::FitLeader
        } else if a.fit {
            let (train, test) = calibrate::fit::split(&prepared);
            if train.is_empty() || test.is_empty() {
                return Err(bad(format!(
                    "--fit trains on odd-numbered records (a name ending in -N.csv) and checks on \
                     the others, all with delta_time <= 0.1: {} to train on, {} to check on",
                    train.len(),
                    test.len()
                )));
            }
            Calibration::Fit
        } else {
            Calibration::Report
        };
        Ok(Self {
            prepared,
            skipped,
            leader,
            what,
            json: a.json,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        match self.what {
            Calibration::FitLeader => {
                let (records, period) = calibrate::report::record_leader_stats(&self.prepared);
                let Some(records) = records else {
                    return Err(bad(
                        "no record with delta_time <= 0.1 to measure the Leader on",
                    ));
                };
                let out = calibrate::leader_fit::run(&records, &self.leader, period);
                print_out(self.json, &out, || out.text())
            }
            Calibration::Fit => {
                let out = calibrate::fit::run(&self.prepared, &RoverParams::FIRST_GUESS);
                print_out(self.json, &out, || out.text())
            }
            Calibration::Report => {
                let report = calibrate::Report::build(
                    &self.prepared,
                    self.skipped,
                    &RoverParams::UNITY,
                    &self.leader,
                );
                print_out(self.json, &report, || report.text())
            }
        }
    }
}
