//! `scene.json` beside a run's CSVs: the rocks, terrain patches and intruders of its world,
//! written once at the start from the config, so that the replay draws what the rovers
//! drove among. The per-tick records do not change; a run without a scene writes no file.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::RecordError;
use crate::config::Config;
use crate::sim::scene::IntruderDrive;
use crate::sim::PHYSICS_STEP_S;

/// The file's name in a run directory.
pub const FILE: &str = "scene.json";
/// An intruder's scripted path is kept every this many seconds: smooth on screen, small on disk.
const PATH_SAMPLE_S: f64 = 0.1;
/// How far an until-a-signal run's intruder paths are drawn, s.
const OPEN_RUN_S: f64 = 600.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rock {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
    pub friction: f64,
}

/// An intruder's path as its script drives it (`sim::scene::IntruderDrive`, the World's
/// own kinematics), on the simulator's clock. Where a contact pushed it, the real intruder
/// left this path; the script itself never changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntruderPath {
    pub name: String,
    pub t: Vec<f64>,
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    /// Degrees clockwise from +z.
    pub h: Vec<f64>,
}

/// What `scene.json` holds.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SceneFile {
    /// Every rock: the written ones, then the field drawn from `run.seed`.
    pub obstacles: Vec<Rock>,
    pub terrain: Vec<Patch>,
    pub intruders: Vec<IntruderPath>,
    /// The rovers the daemon watched (`[watch]`: intruders, a human's rover), as their
    /// GPS showed them on the run's clock; the replay draws these where it has them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub watched: Vec<IntruderPath>,
}

/// Reading the file back. Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum SceneFileError {
    #[error("cannot read {path}: {cause}")]
    Read {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}: not a scene file: {cause}")]
    Parse {
        path: PathBuf,
        cause: serde_json::Error,
    },
}

/// Rounded to the millimetre: plenty on screen, and the file stays small.
fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

impl SceneFile {
    /// The scene of `cfg`'s world, or `None` for the empty world (no rocks, terrain or intruders).
    pub fn of(cfg: &Config) -> Option<SceneFile> {
        if cfg.scene.is_empty() {
            return None;
        }
        let seconds = cfg.run.duration_s.unwrap_or(OPEN_RUN_S);
        Some(SceneFile {
            obstacles: crate::sim::scene::obstacles(cfg)
                .iter()
                .map(|c| Rock {
                    x: mm(c.x),
                    z: mm(c.z),
                    radius: mm(c.radius),
                })
                .collect(),
            terrain: cfg
                .scene
                .terrain
                .iter()
                .map(|p| Patch {
                    x: p.x,
                    z: p.z,
                    radius: p.radius,
                    friction: p.friction,
                })
                .collect(),
            intruders: crate::sim::scene::intruders(cfg)
                .iter()
                .map(|spec| intruder_path(spec, seconds))
                .collect(),
            watched: Vec::new(),
        })
    }

    /// Writes `DIR/scene.json` for `cfg`'s world and returns its path; for the empty world
    /// it writes nothing and removes a `scene.json` an earlier run left in a reused `DIR`.
    pub fn write_for(cfg: &Config, dir: &Path) -> Result<Option<PathBuf>, RecordError> {
        let path = dir.join(FILE);
        let Some(scene) = SceneFile::of(cfg) else {
            return match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    Err(RecordError::Create { path, cause: e })
                }
                _ => Ok(None),
            };
        };
        let write = |cause| RecordError::Create {
            path: path.clone(),
            cause,
        };
        std::fs::create_dir_all(dir).map_err(write)?;
        // Serialising plain numbers and strings cannot fail.
        let text = serde_json::to_string(&scene).unwrap_or_default();
        std::fs::write(&path, text).map_err(write)?;
        Ok(Some(path))
    }

    /// Adds the watched rovers' observed tracks to `DIR/scene.json` at the end of a run
    /// (writing the file if the run's world had no scene of its own).
    pub fn add_watched(dir: &Path, watched: Vec<IntruderPath>) -> Result<PathBuf, RecordError> {
        let path = dir.join(FILE);
        let fail = |cause| RecordError::Create {
            path: path.clone(),
            cause,
        };
        let mut scene = match SceneFile::read(dir) {
            Ok(s) => s.unwrap_or_default(),
            Err(e) => return Err(fail(std::io::Error::other(e.to_string()))),
        };
        scene.watched = watched;
        std::fs::create_dir_all(dir).map_err(fail)?;
        let text = serde_json::to_string(&scene).unwrap_or_default();
        std::fs::write(&path, text).map_err(fail)?;
        Ok(path)
    }

    /// `DIR/scene.json`, or `None` where the run had no scene (or predates the file).
    pub fn read(dir: &Path) -> Result<Option<SceneFile>, SceneFileError> {
        let path = dir.join(FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(cause) => return Err(SceneFileError::Read { path, cause }),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|cause| SceneFileError::Parse { path, cause })
    }
}

/// The path `spec`'s script drives over `seconds`, stepped as the World steps it.
fn intruder_path(spec: &crate::config::IntruderSpec, seconds: f64) -> IntruderPath {
    let mut drive = IntruderDrive::new(spec.clone());
    let (mut x, mut z, mut h) = (spec.x, spec.z, spec.heading_deg);
    let every = (PATH_SAMPLE_S / PHYSICS_STEP_S).round().max(1.0) as u64;
    let steps = (seconds / PHYSICS_STEP_S).ceil() as u64;
    let mut out = IntruderPath {
        name: spec.name.clone(),
        t: Vec::new(),
        x: Vec::new(),
        z: Vec::new(),
        h: Vec::new(),
    };
    for k in 0..=steps {
        let t = k as f64 * PHYSICS_STEP_S;
        if k % every == 0 || k == steps {
            out.t.push(mm(t));
            out.x.push(mm(x));
            out.z.push(mm(z));
            out.h.push(mm(h.rem_euclid(360.0)));
        }
        let (speed, turn_dps) = drive.step(t, PHYSICS_STEP_S);
        h += turn_dps * PHYSICS_STEP_S;
        let (sin, cos) = h.to_radians().sin_cos();
        x += speed * sin * PHYSICS_STEP_S;
        z += speed * cos * PHYSICS_STEP_S;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_world_has_no_scene_file() {
        let cfg = crate::config::parse("[convoy]\nfollowers = 2\n", "t.toml").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(FILE), "{}").unwrap();
        assert_eq!(SceneFile::write_for(&cfg, dir.path()).unwrap(), None);
        assert!(!dir.path().join(FILE).exists(), "a stale scene.json stays");
        assert_eq!(SceneFile::read(dir.path()).unwrap(), None);
    }

    #[test]
    fn the_scene_round_trips_and_the_intruder_drives_its_script() {
        let cfg = crate::config::parse(
            "[convoy]\nfollowers = 1\n[run]\nduration_s = 10\n\
             [[obstacle]]\nx = 30\nz = 60\nradius = 2\n\
             [[terrain]]\nx = 0\nz = 80\nradius = 5\nfriction = 0.5\n\
             [[intruder]]\nname = \"I1\"\nx = -40\nz = 70\nheading_deg = 90\nspeed = 3\nstart_s = 4\n",
            "t.toml",
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = SceneFile::write_for(&cfg, dir.path()).unwrap().unwrap();
        assert_eq!(path, dir.path().join(FILE));
        let s = SceneFile::read(dir.path()).unwrap().unwrap();
        assert_eq!(
            s.obstacles,
            vec![Rock {
                x: 30.0,
                z: 60.0,
                radius: 2.0
            }]
        );
        assert_eq!(s.terrain[0].friction, 0.5);
        let i = &s.intruders[0];
        assert_eq!(i.name, "I1");
        assert_eq!(*i.t.last().unwrap(), 10.0);
        // Standing until 4 s, then east (heading 90) along z = 70.
        let at = |t: f64| i.t.iter().position(|&u| (u - t).abs() < 1e-9).unwrap();
        assert_eq!((i.x[at(4.0)], i.z[at(4.0)]), (-40.0, 70.0));
        let end = i.x.len() - 1;
        assert!(i.x[end] > -40.0 + 3.0 * 4.0, "{}", i.x[end]);
        assert!((i.z[end] - 70.0).abs() < 1e-6);
        std::fs::write(&path, "[1,").unwrap();
        let e = SceneFile::read(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("scene.json") && e.contains("not a scene file"),
            "{e}"
        );
    }
}
