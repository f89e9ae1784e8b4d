//! What stands and drives in the world besides the convoy: `[[obstacle]]` rocks, the seeded
//! `[obstacles]` field, `[[terrain]]` patches and `[[intruder]]` rovers; raw TOML and the
//! validated model. All absent by default: today's world is empty.
use serde::Deserialize;

use super::check::{at_most, finite, non_negative, positive};
use super::topology::{rover_name_ok, Topology};
use super::{Invalid, MAX_DURATION_S};

/// `[[obstacle]]` as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObstacle {
    pub x: Option<f64>,
    pub z: Option<f64>,
    pub radius: Option<f64>,
}

/// `[obstacles]` as written: a field of rocks drawn from the run's seed.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObstacleField {
    pub count: Option<i64>,
    pub density: Option<f64>,
    pub radius: Option<Vec<f64>>,
    pub keep_clear_of_start: Option<f64>,
    pub lateral: Option<f64>,
    pub path_s: Option<f64>,
    pub leader_margin: Option<f64>,
    pub beside_every: Option<f64>,
}

/// `[[terrain]]` as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTerrain {
    pub x: Option<f64>,
    pub z: Option<f64>,
    pub radius: Option<f64>,
    pub friction: Option<f64>,
}

/// `[[intruder]]` as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIntruder {
    pub name: Option<String>,
    pub x: Option<f64>,
    pub z: Option<f64>,
    pub heading_deg: Option<f64>,
    pub speed: Option<f64>,
    pub start_s: Option<f64>,
    pub turn_rate_dps: Option<f64>,
    pub accel: Option<f64>,
}

/// A round obstacle (a rock) on the plane: static, of infinite mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
}

/// How many rocks a field has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldAmount {
    /// This many, spread along the Leader's path.
    Count(u32),
    /// This many per 100 units of the Leader's path (and of the convoy's line behind it).
    Density(f64),
}

/// `[obstacles]`: rocks drawn from `run.seed` in a strip along the path the Leader would
/// drive with no rocks (`src/sim/scene.rs` draws them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleField {
    pub amount: FieldAmount,
    /// Radii uniform in [min, max], units.
    pub radius: (f64, f64),
    /// No rock's edge comes nearer than this to any rover's (or intruder's) start, units.
    pub keep_clear_of_start: f64,
    /// Half the width of the strip around the path the rocks' centres are drawn in, units.
    pub lateral: f64,
    /// How long a stretch of the Leader's path is drawn over, s (`None`: the run's duration,
    /// 60 s when it runs until a signal).
    pub path_s: Option<f64>,
    /// One rock beside the route (its edge 3.6-4.5 units off it, clear of the Leader's
    /// margin) in every stretch of this many units, before the rest are drawn: a floor
    /// on the rocks every rover passes (`None`: none placed so).
    pub beside_every: Option<f64>,
}

/// A patch of ground on which rovers are slower: top speed and accelerations scaled by
/// `friction` while the rover's GPS point is on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerrainPatch {
    pub x: f64,
    pub z: f64,
    pub radius: f64,
    /// In (0, 1]; 1 is ordinary ground.
    pub friction: f64,
}

/// A rover nobody controls, on a scripted path: it stands at its start until `start_s`,
/// then speeds up at `accel` to `speed` along its heading, turning at `turn_rate_dps`.
#[derive(Debug, Clone, PartialEq)]
pub struct IntruderSpec {
    pub name: String,
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
    pub speed: f64,
    pub start_s: f64,
    pub turn_rate_dps: f64,
    pub accel: f64,
}

/// Everything in the world besides the convoy. `Scene::default()` is the empty world of
/// every run before these keys existed.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// `[[obstacle]]`s, as written.
    pub obstacles: Vec<Circle>,
    pub field: Option<ObstacleField>,
    /// The Leader's random drive keeps this much clear of every obstacle's edge, units.
    pub leader_margin: f64,
    pub terrain: Vec<TerrainPatch>,
    pub intruders: Vec<IntruderSpec>,
}

/// The Leader's margin when `[obstacles] leader_margin` is absent, units.
pub const DEFAULT_LEADER_MARGIN: f64 = 2.0;

impl Default for Scene {
    fn default() -> Self {
        Self {
            obstacles: Vec::new(),
            field: None,
            leader_margin: DEFAULT_LEADER_MARGIN,
            terrain: Vec::new(),
            intruders: Vec::new(),
        }
    }
}

impl Scene {
    /// Nothing but the convoy: the world as before these keys.
    pub fn is_empty(&self) -> bool {
        self.obstacles.is_empty()
            && self.field.is_none()
            && self.terrain.is_empty()
            && self.intruders.is_empty()
    }

    /// Whether any rock stands in the world (written or drawn).
    pub fn has_obstacles(&self) -> bool {
        !self.obstacles.is_empty() || self.field.is_some()
    }
}

/// Farthest point of a rover's box from its GPS point, units (the Unity footprint's); a
/// start pose nearer than this to a rock's edge starts inside it.
const ROVER_REACH: f64 = 1.65;
/// Bound on coordinates, units: beyond it a value is a typo.
const MAX_COORD: f64 = 1e6;

fn coord(key: &str, v: Option<f64>) -> Result<f64, Invalid> {
    let v = v.ok_or_else(|| Invalid::new(key, "(missing)", "is required"))?;
    let v = finite(key, Some(v), 0.0)?;
    if v.abs() <= MAX_COORD {
        Ok(v)
    } else {
        Err(Invalid::new(
            key,
            v,
            format!("must be within +-{MAX_COORD} (units)"),
        ))
    }
}

fn required_positive(key: &str, v: Option<f64>, max: f64, unit: &str) -> Result<f64, Invalid> {
    let v = v.ok_or_else(|| Invalid::new(key, "(missing)", "is required"))?;
    at_most(key, positive(key, Some(v), 1.0)?, max, unit)
}

/// A turn rate either way, at most 90 deg/s.
fn turn_rate(key: &str, v: Option<f64>) -> Result<f64, Invalid> {
    let v = finite(key, v, 0.0)?;
    if v.abs() <= 90.0 {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be from -90 to 90 (deg/s)"))
    }
}

/// The scene's sections, checked against the convoy's start poses (`topology`).
pub(super) fn scene(
    obstacles: Option<Vec<RawObstacle>>,
    field: Option<RawObstacleField>,
    terrain: Option<Vec<RawTerrain>>,
    intruders: Option<Vec<RawIntruder>>,
    topology: &Topology,
) -> Result<Scene, Invalid> {
    let mut scene = Scene::default();
    for (i, o) in obstacles.unwrap_or_default().into_iter().enumerate() {
        let key = |k: &str| format!("obstacle[{i}].{k}");
        let c = Circle {
            x: coord(&key("x"), o.x)?,
            z: coord(&key("z"), o.z)?,
            radius: required_positive(&key("radius"), o.radius, 100.0, " (units)")?,
        };
        for r in &topology.rovers {
            let d = (r.start.x - c.x).hypot(r.start.z - c.z);
            if d < c.radius + ROVER_REACH {
                return Err(Invalid::new(
                    key("radius"),
                    c.radius,
                    format!(
                        "the rock at ({}, {}) covers {}'s start ({}, {}): rovers must start clear of rocks",
                        c.x, c.z, r.name, r.start.x, r.start.z
                    ),
                ));
            }
        }
        scene.obstacles.push(c);
    }
    if let Some(f) = field {
        scene.leader_margin = at_most(
            "obstacles.leader_margin",
            non_negative(
                "obstacles.leader_margin",
                f.leader_margin,
                DEFAULT_LEADER_MARGIN,
            )?,
            20.0,
            " (units)",
        )?;
        let amount = match (f.count, f.density) {
            (Some(_), Some(_)) => {
                return Err(Invalid::new(
                    "obstacles.density",
                    f.density.unwrap_or_default(),
                    "give obstacles.count or obstacles.density, not both",
                ))
            }
            (Some(n), None) => match u32::try_from(n) {
                Ok(n) if (1..=10_000).contains(&n) => Some(FieldAmount::Count(n)),
                _ => {
                    return Err(Invalid::new(
                        "obstacles.count",
                        n,
                        "must be a whole number from 1 to 10000",
                    ))
                }
            },
            (None, Some(d)) => Some(FieldAmount::Density(at_most(
                "obstacles.density",
                positive("obstacles.density", Some(d), 1.0)?,
                100.0,
                " (rocks per 100 units of path)",
            )?)),
            // Only the Leader's margin, for the written obstacles.
            (None, None) => None,
        };
        if let Some(amount) = amount {
            let radius = match f.radius.as_deref() {
                None => (1.5, 4.0),
                Some([lo, hi]) if *lo > 0.0 && lo <= hi && *hi <= 50.0 => (*lo, *hi),
                Some(other) => {
                    return Err(Invalid::new(
                        "obstacles.radius",
                        format!("{other:?}"),
                        "must be [min, max] with 0 < min <= max <= 50 (units)",
                    ))
                }
            };
            let keep_clear_of_start = at_most(
                "obstacles.keep_clear_of_start",
                non_negative("obstacles.keep_clear_of_start", f.keep_clear_of_start, 5.0)?,
                1000.0,
                " (units)",
            )?;
            let lateral = at_most(
                "obstacles.lateral",
                positive("obstacles.lateral", f.lateral, 12.0)?,
                1000.0,
                " (units)",
            )?;
            let path_s = f
                .path_s
                .map(|s| {
                    at_most(
                        "obstacles.path_s",
                        positive("obstacles.path_s", Some(s), 60.0)?,
                        3600.0,
                        " (s)",
                    )
                })
                .transpose()?;
            let beside_every = f
                .beside_every
                .map(|d| {
                    at_most(
                        "obstacles.beside_every",
                        positive("obstacles.beside_every", Some(d), 20.0)?,
                        1000.0,
                        " (units)",
                    )
                })
                .transpose()?;
            scene.field = Some(ObstacleField {
                amount,
                radius,
                keep_clear_of_start,
                lateral,
                path_s,
                beside_every,
            });
        }
    }
    for (i, t) in terrain.unwrap_or_default().into_iter().enumerate() {
        let key = |k: &str| format!("terrain[{i}].{k}");
        let friction = t
            .friction
            .ok_or_else(|| Invalid::new(key("friction"), "(missing)", "is required"))?;
        if !(friction > 0.0 && friction <= 1.0) {
            return Err(Invalid::new(
                key("friction"),
                friction,
                "must be greater than 0 and at most 1 (a fraction of the ordinary grip)",
            ));
        }
        scene.terrain.push(TerrainPatch {
            x: coord(&key("x"), t.x)?,
            z: coord(&key("z"), t.z)?,
            radius: required_positive(&key("radius"), t.radius, 10_000.0, " (units)")?,
            friction,
        });
    }
    for (i, r) in intruders.unwrap_or_default().into_iter().enumerate() {
        let key = |k: &str| format!("intruder[{i}].{k}");
        let name = r.name.unwrap_or_else(|| format!("Intruder{}", i + 1));
        if !rover_name_ok(&name) {
            return Err(Invalid::new(
                key("name"),
                format!("{name:?}"),
                "must be 1-64 ASCII letters, digits, '_' or '-', and not \"World\"",
            ));
        }
        let taken = topology.by_name(&name).is_some()
            || scene
                .intruders
                .iter()
                .any(|o: &IntruderSpec| o.name == name);
        if taken {
            return Err(Invalid::new(
                key("name"),
                format!("{name:?}"),
                "is used by a rover or another intruder: names must be unique",
            ));
        }
        let spec = IntruderSpec {
            x: coord(&key("x"), r.x)?,
            z: coord(&key("z"), r.z)?,
            heading_deg: finite(&key("heading_deg"), r.heading_deg, 0.0)?.rem_euclid(360.0),
            speed: at_most(
                &key("speed"),
                non_negative(&key("speed"), r.speed, 0.0)?,
                20.0,
                " (units/s)",
            )?,
            start_s: at_most(
                &key("start_s"),
                non_negative(&key("start_s"), r.start_s, 0.0)?,
                MAX_DURATION_S,
                " (s)",
            )?,
            turn_rate_dps: turn_rate(&key("turn_rate_dps"), r.turn_rate_dps)?,
            accel: at_most(
                &key("accel"),
                positive(&key("accel"), r.accel, 2.0)?,
                100.0,
                " (units/s^2)",
            )?,
            name,
        };
        for other in &topology.rovers {
            let d = (other.start.x - spec.x).hypot(other.start.z - spec.z);
            if d < 2.0 * ROVER_REACH {
                return Err(Invalid::new(
                    key("x"),
                    spec.x,
                    format!(
                        "({}, {}) is {d:.2} from {}'s start: an intruder must start clear of every rover",
                        spec.x, spec.z, other.name
                    ),
                ));
            }
        }
        scene.intruders.push(spec);
    }
    Ok(scene)
}

#[cfg(test)]
mod tests {
    use crate::config::parse;

    fn err(text: &str) -> String {
        match parse(text, "t.toml") {
            Ok(_) => panic!("expected an error for:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_scene_validates() {
        let c = parse(
            r#"
            [[obstacle]]
            x = 10
            z = 40
            radius = 2.5
            [obstacles]
            density = 8
            radius = [1.5, 4.0]
            keep_clear_of_start = 6
            [[terrain]]
            x = 0
            z = 60
            radius = 10
            friction = 0.5
            [[intruder]]
            x = -30
            z = 50
            heading_deg = 90
            speed = 3
            start_s = 5
            "#,
            "t",
        )
        .unwrap();
        let s = &c.scene;
        assert_eq!(s.obstacles.len(), 1);
        assert_eq!(s.obstacles[0].radius, 2.5);
        let f = s.field.unwrap();
        assert_eq!(f.amount, super::FieldAmount::Density(8.0));
        assert_eq!(f.keep_clear_of_start, 6.0);
        assert_eq!(s.terrain[0].friction, 0.5);
        assert_eq!(s.intruders[0].name, "Intruder1");
        assert_eq!(s.intruders[0].start_s, 5.0);
        assert!(crate::config::default_config().scene.is_empty());
    }

    #[test]
    fn bad_scene_values_are_refused_by_key() {
        assert_eq!(
            err("[[obstacle]]\nx = 1\nz = 40\nradius = -2\n"),
            "t.toml: obstacle[0].radius = -2: must be a finite number greater than 0"
        );
        assert_eq!(
            err("[[obstacle]]\nx = 1\nradius = 2\n"),
            "t.toml: obstacle[0].z = (missing): is required"
        );
        assert_eq!(
            err("[[obstacle]]\nx = 1\nz = 16\nradius = 2\n"),
            "t.toml: obstacle[0].radius = 2: the rock at (1, 16) covers Leader's start (1, 14.96): rovers must start clear of rocks"
        );
        assert_eq!(
            err("[obstacles]\ncount = 0\n"),
            "t.toml: obstacles.count = 0: must be a whole number from 1 to 10000"
        );
        assert_eq!(
            err("[obstacles]\ncount = 3\ndensity = 2\n"),
            "t.toml: obstacles.density = 2: give obstacles.count or obstacles.density, not both"
        );
        assert_eq!(
            err("[obstacles]\ncount = 3\nradius = [4, 1.5]\n"),
            "t.toml: obstacles.radius = [4.0, 1.5]: must be [min, max] with 0 < min <= max <= 50 (units)"
        );
        assert_eq!(
            err("[obstacles]\ndensity = nan\n"),
            "t.toml: obstacles.density = NaN: must be a finite number greater than 0"
        );
        assert_eq!(
            err("[[terrain]]\nx = 0\nz = 0\nradius = 5\nfriction = 1.5\n"),
            "t.toml: terrain[0].friction = 1.5: must be greater than 0 and at most 1 (a fraction of the ordinary grip)"
        );
        assert_eq!(
            err("[[terrain]]\nx = 0\nz = 0\nradius = 5\nfriction = 0\n"),
            "t.toml: terrain[0].friction = 0: must be greater than 0 and at most 1 (a fraction of the ordinary grip)"
        );
        assert_eq!(
            err("[[intruder]]\nname = \"Rover\"\nx = 30\nz = 0\n"),
            "t.toml: intruder[0].name = \"Rover\": is used by a rover or another intruder: names must be unique"
        );
        assert_eq!(
            err("[[intruder]]\nx = 30\nz = 0\nspeed = -1\n"),
            "t.toml: intruder[0].speed = -1: must be a finite number, 0 or more"
        );
        assert!(err("[[intruder]]\nx = 1.5\nz = 15\n")
            .starts_with("t.toml: intruder[0].x = 1.5: (1.5, 15) is 0.50 from Leader's start"));
        assert_eq!(
            err("[simulator]\nscan_noise_sd = -0.1\n"),
            "t.toml: simulator.scan_noise_sd = -0.1: must be a finite number, 0 or more"
        );
        assert_eq!(
            err("[[terrain]]\nx = 0\nz = 0\nradius = 5\nfriction = 0.5\ngrip = 2\n"),
            "t.toml: line 6, column 1: terrain[0].grip: unknown key, expected one of `x`, `z`, `radius`, `friction`"
        );
    }
}
