//! Checks and defaults shared by several commands: numbers in range, default paths that work
//! from any directory, scenarios by name, the chain shorthand, the output directory.
use std::path::{Path, PathBuf};

use tracing::info;

use super::args::Overrides;
use super::{bad, Failure};
use crate::config::{self, Config, Scenario};

/// The config every command that takes one reads when none is given.
pub const DEFAULT_CONFIG: &str = "config/convoy.toml";

/// The source tree this binary was built from: the shipped configs, scenarios and (one
/// level up) the shared Unity records live there, so a default path that is not under the
/// working directory is looked up there.
const SOURCE_DIR: &str = env!("CARGO_MANIFEST_DIR");

/// `relative` under the working directory if it exists there, else under the source tree if
/// it exists there; `None` if in neither.
pub fn shipped(relative: &str) -> Option<PathBuf> {
    let here = PathBuf::from(relative);
    if here.exists() {
        return Some(here);
    }
    let there = Path::new(SOURCE_DIR).join(relative);
    there.exists().then_some(there)
}

/// The config path given, or the shipped `config/convoy.toml` found from any directory.
pub fn config_path(given: Option<PathBuf>) -> Result<PathBuf, Failure> {
    if let Some(p) = given {
        return Ok(p);
    }
    shipped(DEFAULT_CONFIG).ok_or_else(|| {
        let cwd = std::env::current_dir()
            .map(|d| d.display().to_string())
            .unwrap_or_else(|_| "?".into());
        bad(format!(
            "no CONFIG given, and the default {DEFAULT_CONFIG} is neither under the working \
             directory ({cwd}) nor under the source tree ({SOURCE_DIR}): give a config file"
        ))
    })
}

/// A config file, read and validated.
pub fn load(path: &Path) -> Result<Config, Failure> {
    Ok(config::load(path)?)
}

/// The names of the shipped scenarios (the `.toml` files under `dir`), sorted.
fn scenario_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(str::to_string))?
        })
        .collect();
    names.sort();
    names
}

/// A scripted Leader by name (looked up next to the config, under the working directory,
/// then in the source tree) or by path. An unknown name is an error that lists the names.
pub fn scenario(name: &str, config_path: &Path) -> Result<Scenario, Failure> {
    if name.ends_with(".toml") || name.contains('/') {
        return Ok(config::load_scenario(name, Some(config_path))?);
    }
    let file = format!("{name}.toml");
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(dir) = config_path.parent() {
        dirs.push(dir.join("scenarios"));
    }
    dirs.push(PathBuf::from("config/scenarios"));
    dirs.push(Path::new(SOURCE_DIR).join("config/scenarios"));
    if let Some(found) = dirs.iter().map(|d| d.join(&file)).find(|p| p.is_file()) {
        return Ok(config::load_scenario(
            &found.display().to_string(),
            Some(config_path),
        )?);
    }
    let listed = dirs.iter().find(|d| !scenario_names(d).is_empty());
    Err(bad(match listed {
        Some(dir) => format!(
            "--scenario {name}: no such scenario; the scenarios are {} (in {}), or give a path to a scenario file",
            scenario_names(dir).join(", "),
            dir.display()
        ),
        None => format!(
            "--scenario {name}: no such scenario, and no scenarios directory was found \
             (looked in {}): give a path to a scenario file",
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }))
}

/// Replaces the topology with a chain of `n` followers with the default names: on ports
/// from `leader_port` up as `[convoy]` gives them (a run keeps its simulator's ports), or
/// ephemeral ones for in-process episodes (`None`).
pub fn chain_of(cfg: &mut Config, n: usize, leader_port: Option<u16>) -> Result<(), Failure> {
    let mode = match (cfg.simulator.mode, leader_port) {
        (config::SimMode::External, Some(_)) => "external",
        _ => "embedded",
    };
    let t = config::parse(
        &format!(
            "[simulator]\nmode = \"{mode}\"\nbase_port = {}\nshared_port = {}\n[convoy]\nfollowers = {n}\n",
            leader_port.unwrap_or(0),
            cfg.simulator.shared_port
        ),
        "--followers",
    )?;
    cfg.topology = t.topology;
    Ok(())
}

/// `v` from 0 to `max`.
pub fn non_negative(flag: &str, v: f64, max: f64, unit: &str) -> Result<f64, Failure> {
    if v.is_nan() || v < 0.0 {
        return Err(bad(format!("{flag} must be >= 0, got {v}")));
    }
    if v > max {
        return Err(bad(format!("{flag} {v}: must be at most {max}{unit}")));
    }
    Ok(v)
}

/// `v` greater than 0 and at most `max`.
pub fn positive(flag: &str, v: f64, max: f64, unit: &str) -> Result<f64, Failure> {
    if v.is_nan() || v <= 0.0 {
        return Err(bad(format!("{flag} must be > 0, got {v}")));
    }
    if v > max {
        return Err(bad(format!("{flag} {v}: must be at most {max}{unit}")));
    }
    Ok(v)
}

/// Applies `run`'s and `sim`'s shared overrides to a loaded config.
pub fn apply(cfg: &mut Config, o: &Overrides, config_path: &Path) -> Result<(), Failure> {
    if let Some(name) = &o.scenario {
        cfg.scenario = Some(scenario(name, config_path)?);
    }
    if let Some(ts) = o.time_scale {
        if ts.is_nan() || ts <= 0.0 {
            return Err(bad(format!("--time-scale must be > 0, got {ts}")));
        }
        config::time_scale("--time-scale", Some(ts))
            .map_err(|invalid| bad(format!("--time-scale {ts}: {}", invalid.reason)))?;
        cfg.simulator.time_scale = ts;
    }
    if let Some(seed) = o.seed {
        cfg.run.seed = seed;
    }
    if o.lockstep {
        cfg.simulator.lockstep = true;
        let steps = cfg.control.period_s / crate::sim::PHYSICS_STEP_S;
        if (steps.round() - steps).abs() > 1e-9 {
            return Err(bad(format!(
                "--lockstep: control.period_ms = {} must be a multiple of the 20 ms physics step",
                cfg.control.period_s * 1000.0
            )));
        }
    }
    Ok(())
}

/// Makes `out` and `out/records` and proves they can be written, so that a run is refused
/// before anything starts rather than failing after its simulator is up.
pub fn writable_out_dir(out: &Path) -> Result<(), Failure> {
    let records = out.join("records");
    let refuse = |what: &Path, e: std::io::Error| {
        bad(format!(
            "output directory {}: cannot write {}: {e}",
            out.display(),
            what.display()
        ))
    };
    std::fs::create_dir_all(&records).map_err(|e| refuse(&records, e))?;
    let probe = records.join(format!(".convoy-write-check-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| refuse(&probe, e))?;
    std::fs::remove_file(&probe).map_err(|e| refuse(&probe, e))?;
    Ok(())
}

/// Removes `out/records/<rover>.csv` of rovers that are not followers in `cfg`, left by an
/// earlier run into the same directory, and says so; returns what it removed.
pub fn remove_stale_records(out: &Path, cfg: &Config) -> Result<Vec<PathBuf>, Failure> {
    let dir = out.join("records");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(Vec::new());
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        let ours = cfg.topology.followers().any(|r| r.name == stem);
        if path.extension().is_some_and(|e| e == "csv") && path.is_file() && !ours {
            std::fs::remove_file(&path).map_err(|e| {
                bad(format!(
                    "cannot remove the stale record {} of an earlier run: {e}",
                    path.display()
                ))
            })?;
            info!(path = %path.display(), "removed the record of a rover not in this run (left by an earlier run)");
            removed.push(path);
        }
    }
    removed.sort();
    Ok(removed)
}

/// A scene's records for `convoy calibrate`, found from any directory.
pub fn calibration_records(dir: &str) -> PathBuf {
    shipped(dir).unwrap_or_else(|| PathBuf::from(dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_found_from_any_directory() {
        // Unit tests run in the crate directory; the fallback must name an existing file.
        let p = config_path(None).unwrap();
        assert!(p.is_file(), "{}", p.display());
        let there = Path::new(SOURCE_DIR).join(DEFAULT_CONFIG);
        assert!(there.is_file(), "{}", there.display());
    }

    #[test]
    fn unknown_scenario_lists_the_shipped_names() {
        let Err(Failure::BadInput(e)) = scenario("nope", Path::new("config/convoy.toml")) else {
            panic!("an unknown scenario must be bad input");
        };
        let text = format!("{e:#}");
        for name in [
            "straight",
            "sharp-turns",
            "brake-and-go",
            "zigzag",
            "slalom-slow",
        ] {
            assert!(text.contains(name), "{text}");
        }
    }

    #[test]
    fn numbers_out_of_range_name_the_flag_and_value() {
        let msg = |r: Result<f64, Failure>| match r {
            Err(Failure::BadInput(e)) => e.to_string(),
            other => panic!("expected bad input, got {other:?}"),
        };
        assert_eq!(
            msg(non_negative("--duration", -5.0, 10.0, " s")),
            "--duration must be >= 0, got -5"
        );
        assert_eq!(
            msg(non_negative("--duration", 11.0, 10.0, " s")),
            "--duration 11: must be at most 10 s"
        );
        assert_eq!(
            msg(positive("--seconds", 0.0, 10.0, "")),
            "--seconds must be > 0, got 0"
        );
        assert!(non_negative("--duration", 0.0, 10.0, "").is_ok());
        assert!(msg(positive("--seconds", f64::NAN, 10.0, "")).contains("NaN"));
    }

    #[test]
    fn stale_records_of_other_rovers_are_removed_and_ours_kept() {
        let dir = tempfile::tempdir().unwrap();
        let records = dir.path().join("records");
        std::fs::create_dir_all(&records).unwrap();
        for f in ["Rover.csv", "Follower7.csv", "notes.txt"] {
            std::fs::write(records.join(f), "x").unwrap();
        }
        let cfg = config::parse("[convoy]\nfollowers = 1\n", "t.toml").unwrap();
        let removed = remove_stale_records(dir.path(), &cfg).unwrap();
        assert_eq!(removed, vec![records.join("Follower7.csv")]);
        assert!(records.join("Rover.csv").exists());
        assert!(records.join("notes.txt").exists());
    }

    #[test]
    fn an_out_dir_under_a_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain");
        std::fs::write(&file, "x").unwrap();
        let Err(Failure::BadInput(e)) = writable_out_dir(&file.join("out")) else {
            panic!("must be refused");
        };
        assert!(e.to_string().contains("cannot write"), "{e}");
        writable_out_dir(&dir.path().join("fresh")).unwrap();
    }
}
