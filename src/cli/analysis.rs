//! `convoy referee` and `convoy calibrate`: a judge from outside the daemon, and the rover
//! model against Unity's records. (`replay` and `report` need no more than a call.)
use super::args::{CalibrateArgs, OnOff, RefereeArgs};
use super::{bad, install_signals, print_out, validate, Failure};
use std::path::PathBuf;

use crate::calibrate::{self, CommandDelay, Prepared, RecordSet};
use crate::config::{self, LeaderConfig};
use crate::plant::{RoverParams, RoverPreset};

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
    sets: Vec<RecordSet>,
    skipped: Vec<calibrate::Skipped>,
    leader: LeaderConfig,
    what: Calibration,
    /// Where `--fit` starts.
    from: RoverParams,
    json: bool,
}

/// A rover model named on the command line (`first-guess` only where `first_guess`).
fn rover_named(flag: &str, name: &str, first_guess: bool) -> Result<RoverParams, Failure> {
    if first_guess && name == "first-guess" {
        return Ok(RoverParams::FIRST_GUESS);
    }
    RoverPreset::from_name(name)
        .map(RoverPreset::params)
        .ok_or_else(|| {
            bad(format!(
                "{flag} {name:?}: must be {}{}",
                if first_guess {
                    "\"first-guess\" or "
                } else {
                    ""
                },
                RoverPreset::names()
            ))
        })
}

/// A record set to load: its name, its rover's name and constants, and its paths.
type SetSpec = (
    String,
    String,
    RoverParams,
    Vec<PathBuf>,
    CommandDelay,
    bool,
);

/// The command delay a set is replayed with: the scene's, unless the command line says.
fn command_delay(a: &CalibrateArgs, scene: CommandDelay) -> Result<CommandDelay, Failure> {
    let seconds = a.command_delay.unwrap_or(scene.seconds);
    let ticks = a.command_delay_ticks.unwrap_or(scene.ticks);
    if !(0.0..=1.0).contains(&seconds) {
        return Err(bad(format!(
            "--command-delay {seconds}: must be within 0 to 1 s"
        )));
    }
    if !(0.0..=1.0).contains(&ticks) {
        return Err(bad(format!(
            "--command-delay-ticks {ticks}: must be within 0 to 1 (a share of the next tick)"
        )));
    }
    Ok(CommandDelay { seconds, ticks })
}

/// The record sets `convoy calibrate` works on: the PATHS as one set, or the scenes' sets.
fn record_sets(a: &CalibrateArgs) -> Result<Vec<SetSpec>, Failure> {
    if !a.paths.is_empty() {
        if !a.sets.is_empty() {
            return Err(bad(
                "--set chooses among the scenes' record folders; give it or PATHS, not both",
            ));
        }
        let rover = a.rover.as_deref().unwrap_or("unity");
        let params = rover_named("--rover", rover, false)?;
        return Ok(vec![(
            "records".into(),
            rover.to_string(),
            params,
            a.paths.clone(),
            CommandDelay::NONE,
            false,
        )]);
    }
    if a.rover.is_some() {
        return Err(bad(
            "--rover sets the model of PATHS; each scene's set has its own (give PATHS)",
        ));
    }
    for name in &a.sets {
        if !calibrate::SCENES.iter().any(|s| s.name == name) {
            return Err(bad(format!(
                "--set {name:?}: must be {}",
                calibrate::SCENES
                    .iter()
                    .map(|s| format!("{:?}", s.name))
                    .collect::<Vec<_>>()
                    .join(" or ")
            )));
        }
    }
    Ok(calibrate::SCENES
        .iter()
        .filter(|s| a.sets.is_empty() || a.sets.iter().any(|n| n == s.name))
        .map(|s| {
            (
                s.name.to_string(),
                s.rover.name().to_string(),
                s.rover.params(),
                vec![validate::calibration_records(s.dir)],
                s.delay,
                s.warm_yaw,
            )
        })
        .collect())
}

impl CalibrateJob {
    pub fn new(a: CalibrateArgs) -> Result<Self, Failure> {
        let leader = match &a.config {
            Some(p) => validate::load(p)?.leader,
            None => config::LeaderConfig::default(),
        };
        let from = rover_named("--from", a.from.as_deref().unwrap_or("first-guess"), true)?;
        let mut sets = Vec::new();
        let mut skipped = Vec::new();
        for (name, rover_name, rover, paths, scene_delay, scene_warm) in record_sets(&a)? {
            let (mut records, mut skip) = calibrate::load_all(&paths).map_err(|e| {
                Failure::BadInput(anyhow::Error::new(e).context("cannot read the records"))
            })?;
            let delay = command_delay(&a, scene_delay)?;
            let warm_yaw = a.warm_yaw.map_or(scene_warm, |w| w == OnOff::On);
            for r in &mut records {
                r.delay = delay;
                r.warm_yaw = warm_yaw;
            }
            if records.is_empty() {
                return Err(bad(format!(
                    "no usable record under {}",
                    paths
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            skipped.append(&mut skip);
            sets.push(RecordSet {
                name,
                rover_name,
                rover,
                records,
            });
        }
        let prepared: Vec<Prepared> = sets.iter().flat_map(|s| s.records.clone()).collect();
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
            sets,
            skipped,
            leader,
            what,
            from,
            json: a.json,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        match self.what {
            Calibration::FitLeader => {
                let prepared: Vec<Prepared> = self
                    .sets
                    .iter()
                    .flat_map(|s| s.records.iter().cloned())
                    .collect();
                let (records, period) = calibrate::report::record_leader_stats(&prepared);
                let Some(records) = records else {
                    return Err(bad(
                        "no record with delta_time <= 0.1 to measure the Leader on",
                    ));
                };
                let out = calibrate::leader_fit::run(&records, &self.leader, period);
                print_out(self.json, &out, || out.text())
            }
            Calibration::Fit => {
                let out = calibrate::fit::run(&self.sets, &self.from);
                print_out(self.json, &out, || out.text())
            }
            Calibration::Report => {
                let report = calibrate::Report::build(&self.sets, self.skipped, &self.leader);
                print_out(self.json, &report, || report.text())
            }
        }
    }
}
