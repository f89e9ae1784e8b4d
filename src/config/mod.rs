//! Configuration: TOML in (`raw`), a validated model out (`model`), errors that name the key.
mod check;
pub mod model;
pub mod raw;
pub mod records;
mod safety;
pub mod scene;
mod section;
pub mod topology;
pub mod watch;
pub mod zenoh;

use std::fmt;
use std::path::Path;

pub use check::{metrics_addr, time_scale};
pub use model::*;
pub use records::RecordsConfig;
pub use safety::{SafetyConfig, MAX_HORIZON_S};
pub use scene::{Circle, FieldAmount, IntruderSpec, ObstacleField, Scene, TerrainPatch};
pub use topology::{chain_names, RoverId, RoverSpec, StartPose, Topology};
pub use watch::WatchConfig;
pub use zenoh::{ZenohConfig, ZenohMode};

/// A value that failed validation: which key, what it was, what would be valid.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: String,
    pub value: String,
    pub reason: String,
}

impl Invalid {
    pub fn new(
        key: impl Into<String>,
        value: impl fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.reason)
    }
}

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read the file: {cause}")]
    Read { path: String, cause: std::io::Error },
    #[error("{path}: {message}")]
    Syntax { path: String, message: String },
    #[error("{path}: {invalid}")]
    Invalid { path: String, invalid: Invalid },
}

/// Parses and validates TOML text; `path` is only used in messages.
pub fn parse(text: &str, path: &str) -> Result<Config, ConfigError> {
    let raw: raw::RawConfig = from_toml(text, path)?;
    Config::from_raw(raw).map_err(|invalid| ConfigError::Invalid {
        path: path.to_string(),
        invalid,
    })
}

/// Reads, parses and validates a config file.
pub fn load(path: &Path) -> Result<Config, ConfigError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read {
        path: shown.clone(),
        cause,
    })?;
    parse(&text, &shown)
}

/// Reads a scenario file (only a `[scenario]` section). `name` is either a path to a
/// `.toml` file or a name looked up as `scenarios/NAME.toml` beside the config file, then
/// under `config/scenarios/`.
pub fn load_scenario(name: &str, config_path: Option<&Path>) -> Result<Scenario, ConfigError> {
    let candidates: Vec<std::path::PathBuf> = if name.ends_with(".toml") || name.contains('/') {
        vec![name.into()]
    } else {
        let file = format!("{name}.toml");
        let mut c = Vec::new();
        if let Some(dir) = config_path.and_then(Path::parent) {
            c.push(dir.join("scenarios").join(&file));
        }
        c.push(Path::new("config/scenarios").join(&file));
        c
    };
    let path = candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .unwrap_or_else(|| candidates[0].clone());
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|cause| ConfigError::Read {
        path: shown.clone(),
        cause,
    })?;
    let raw: raw::RawScenarioFile = from_toml(&text, &shown)?;
    let section = raw.scenario.ok_or_else(|| ConfigError::Invalid {
        path: shown.clone(),
        invalid: Invalid::new(
            "scenario",
            "(missing)",
            "a scenario file needs a [scenario] section",
        ),
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| name.to_string());
    Scenario::from_raw(section, &stem).map_err(|invalid| ConfigError::Invalid {
        path: shown,
        invalid,
    })
}

/// The defaults alone: what `config/convoy.toml` ships, a Leader and four followers.
pub fn default_config() -> Config {
    // An empty document always validates; the fallback only guards against a future bug.
    parse("", "(defaults)").unwrap_or_else(|e| panic!("built-in defaults are invalid: {e}"))
}

/// The defaults with the original pair: a Leader and one follower (`Rover`), as the seed's
/// Unity scene had, running `law`.
pub fn pair(law: crate::control::LawConfig) -> Config {
    let mut cfg = parse("[convoy]\nfollowers = 1\n", "(defaults)")
        .unwrap_or_else(|e| panic!("built-in defaults are invalid: {e}"));
    cfg.control.law = law;
    cfg
}

/// Deserializes TOML, naming the key of a value of the wrong type (toml's own message
/// only gives the line and column).
fn from_toml<T: serde::de::DeserializeOwned>(text: &str, path: &str) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        let mut message = one_line(&inner);
        // The path is the key of a value of the wrong type, or the table that holds an
        // unknown key; toml's message alone only gives the line and column.
        let m = inner.message();
        if key != "." && (m.starts_with("invalid type") || m.starts_with("unknown field")) {
            let at = message.len() - one_line_message(m).len();
            message.insert_str(at, &format!("{key}: "));
            // The path already names the unknown key.
            if let Some(rest) = m.strip_prefix("unknown field `") {
                if let Some((_, expected)) = rest.split_once("`, ") {
                    message.truncate(at + key.len() + 2);
                    message.push_str(&format!("unknown key, {}", one_line_message(expected)));
                }
            }
        }
        ConfigError::Syntax {
            path: path.to_string(),
            message: plain_types(&message),
        }
    })
}

/// serde names Rust types; a user wants to know what to write.
fn plain_types(message: &str) -> String {
    message
        .replace("expected f64", "expected a number")
        .replace("expected i64", "expected a whole number")
        .replace("expected a sequence", "expected an array")
}

/// Some messages carry a second line ("expected `.`, `]`"): keep one line per error.
fn one_line_message(m: &str) -> String {
    m.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(": ")
}

/// toml's messages span several lines with a caret diagram; keep the line/column and the gist.
fn one_line(e: &toml::de::Error) -> String {
    let msg = one_line_message(e.message());
    match e.span() {
        Some(_) => {
            let full = e.to_string();
            let location = full
                .lines()
                .next()
                .unwrap_or_default()
                .trim_start_matches("TOML parse error at ")
                .to_string();
            format!("{location}: {msg}")
        }
        None => msg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        match parse(text, "test.toml") {
            Ok(_) => panic!("expected an error for:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn defaults_are_what_ships() {
        // A user's own config that leaves a key out gets what config/convoy.toml says: the
        // predictive law and a chain of four (the built-in defaults once said seed and one).
        let c = default_config();
        let mut shipped =
            load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/convoy.toml")).unwrap();
        // The one key the file turns on against its default (off, as in SimGen): the
        // simulator's command timeout, so that a daemon that dies leaves no rover driving.
        assert_eq!(shipped.simulator.command_timeout_s, Some(1.0));
        shipped.simulator.command_timeout_s = None;
        assert_eq!(c, shipped);
        assert_eq!(c.control.law.name(), "predictive");
        assert_eq!(c.topology.rovers.len(), 5);
        assert_eq!(c.topology.rovers[1].start.z, 14.96 - 14.03);
        assert_eq!(c.band.optimal(), 13.5);
        let no_followers_key = parse("[convoy]\nleader = \"Head\"\n", "t").unwrap();
        assert_eq!(no_followers_key.topology.rovers.len(), 5);
    }

    #[test]
    fn chain_shorthand_names_and_ports() {
        let c = parse("[convoy]\nfollowers = 4\n", "t").unwrap();
        let names: Vec<_> = c.topology.rovers.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            ["Leader", "Rover", "Follower2", "Follower3", "Follower4"]
        );
        for (i, r) in c.topology.rovers.iter().enumerate() {
            assert_eq!(r.port, DEFAULT_BASE_PORT + i as u16);
            if i > 0 {
                assert_eq!(r.follows, Some(RoverId(i - 1)));
            }
        }
        assert_eq!(c.topology.depth(RoverId(4)), 4);
    }

    #[test]
    fn tree_is_ordered_parents_first() {
        let c = parse(
            r#"
            [[rover]]
            name = "B"
            follows = "A"
            [[rover]]
            name = "A"
            follows = "L"
            [[rover]]
            name = "L"
            [[rover]]
            name = "C"
            follows = "L"
            "#,
            "t",
        )
        .unwrap();
        let names: Vec<_> = c.topology.rovers.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["L", "A", "C", "B"]);
        assert_eq!(c.topology.by_name("B").unwrap().follows, Some(RoverId(1)));
        assert_eq!(c.topology.children(RoverId::LEADER).count(), 2);
        // Siblings start side by side, not on top of each other.
        let a = c.topology.by_name("A").unwrap().start;
        let cc = c.topology.by_name("C").unwrap().start;
        assert!((a.x - cc.x).abs() > 3.0);
    }

    #[test]
    fn duration_zero_means_until_signal() {
        let c = parse("[run]\nduration_s = 0\n", "t").unwrap();
        assert_eq!(c.run.duration_s, None);
    }

    // Malformed configs, each with the message a user sees.
    #[test]
    fn band_inverted() {
        assert_eq!(
            err("[band]\ntoo_close = 15\ntoo_far = 12\n"),
            "test.toml: band.too_close = 15: must be less than band.too_far (12)"
        );
    }

    #[test]
    fn band_equal() {
        assert_eq!(
            err("[band]\ntoo_close = 13\ntoo_far = 13\n"),
            "test.toml: band.too_close = 13: must be less than band.too_far (13)"
        );
    }

    #[test]
    fn negative_period() {
        assert_eq!(
            err("[control]\nperiod_ms = -5\n"),
            "test.toml: control.period_ms = -5: must be a finite number greater than 0"
        );
    }

    #[test]
    fn nan_time_scale() {
        assert_eq!(
            err("[simulator]\ntime_scale = nan\n"),
            "test.toml: simulator.time_scale = NaN: must be a finite number greater than 0"
        );
    }

    #[test]
    fn infinite_gain() {
        assert_eq!(
            err("[control.seed]\nk_p = inf\n"),
            "test.toml: control.seed.k_p = inf: must be a finite number"
        );
    }

    #[test]
    fn unknown_key() {
        let e = err("[band]\ntoo_near = 3\n");
        assert_eq!(
            e,
            "test.toml: line 2, column 1: band.too_near: unknown key, expected `too_close` or `too_far`"
        );
    }

    #[test]
    fn wrong_type() {
        let e = err("[run]\nduration_s = \"long\"\n");
        assert!(
            e.starts_with(
                "test.toml: line 2, column 14: run.duration_s: invalid type: string \"long\", expected a number"
            ),
            "{e}"
        );
    }

    #[test]
    fn syntax_error() {
        let e = err("[band\n");
        assert!(e.starts_with("test.toml: line 1, column 6:"), "{e}");
    }

    #[test]
    fn duplicate_names() {
        assert_eq!(
            err("[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"Leader\"\nfollows = \"Leader\"\n"),
            "test.toml: rover[1].name = \"Leader\": is used by another rover: names must be unique"
        );
    }

    #[test]
    fn duplicate_ports() {
        assert_eq!(
            err("[[rover]]\nname = \"Leader\"\nport = 5000\n[[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\nport = 5000\n"),
            "test.toml: rover[1].port = 5000: is already used by Leader; set simulator.shared_port = true to put rovers on one channel"
        );
    }

    #[test]
    fn follows_nobody() {
        assert_eq!(
            err("[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"Rover\"\nfollows = \"Ghost\"\n"),
            "test.toml: rover[1].follows = \"Ghost\": names no rover; known rovers: Leader, Rover"
        );
    }

    #[test]
    fn cycle() {
        assert_eq!(
            err("[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"B\"\n[[rover]]\nname = \"B\"\nfollows = \"A\"\n"),
            "test.toml: rover[1].follows = \"A\": is part of a cycle: following must lead back to the Leader"
        );
    }

    #[test]
    fn all_in_a_cycle_has_no_root() {
        assert_eq!(
            err("[[rover]]\nname = \"A\"\nfollows = \"B\"\n[[rover]]\nname = \"B\"\nfollows = \"A\"\n"),
            "test.toml: rover.follows = (every rover follows another): there is a cycle: exactly one rover (the Leader) must have no `follows`"
        );
    }

    #[test]
    fn two_roots() {
        assert_eq!(
            err("[[rover]]\nname = \"L1\"\n[[rover]]\nname = \"L2\"\n[[rover]]\nname = \"F\"\nfollows = \"L1\"\n"),
            "test.toml: rover.follows = L1, L2: exactly one rover (the Leader) may have no `follows`"
        );
    }

    #[test]
    fn self_follow() {
        assert_eq!(
            err("[[rover]]\nname = \"L\"\n[[rover]]\nname = \"F\"\nfollows = \"F\"\n"),
            "test.toml: rover[1].follows = \"F\": a rover cannot follow itself"
        );
    }

    #[test]
    fn bad_mode() {
        assert_eq!(
            err("[simulator]\nmode = \"unity\"\n"),
            "test.toml: simulator.mode = \"unity\": must be \"embedded\" or \"external\""
        );
    }

    #[test]
    fn bad_law() {
        assert_eq!(
            err("[control]\nlaw = \"magic\"\n"),
            "test.toml: control.law = \"magic\": must be \"seed\" or \"predictive\""
        );
    }

    /// Unset, the gap's clamp below the optimal is `headway_max` (symmetric), for both kinds
    /// of leader; each can be set on its own; a bad one is named.
    #[test]
    fn headway_min_defaults_to_headway_max() {
        let gains = |text: &str| match parse(text, "t").unwrap().control.law {
            crate::control::LawConfig::Predictive(g) => g,
            other => panic!("{other:?}"),
        };
        let g = gains("[control.predictive]\nheadway_max = 0.7\n");
        assert_eq!((g.headway_min, g.headway_min_head), (0.7, 0.7));
        let g = gains("[control.predictive]\nheadway_min = 0\nintent_cap = 1\n");
        assert_eq!(
            (g.headway_min, g.headway_min_head, g.intent_cap),
            (0.0, 0.55, 1.0)
        );
        assert!(err("[control.predictive]\nheadway_min_head = -1\n")
            .contains("control.predictive.headway_min_head = -1"),);
        assert!(err("[control.predictive]\nintent_cap = 2\n").contains("intent_cap"));
    }

    #[test]
    fn bad_threading() {
        assert_eq!(
            err("[daemon]\nthreading = \"fibers\"\n"),
            "test.toml: daemon.threading = \"fibers\": must be \"threaded\" or \"sequential\""
        );
    }

    #[test]
    fn metrics_addr_is_loopback_only() {
        let c = parse("[daemon]\nmetrics_addr = \"127.0.0.1:0\"\n", "t").unwrap();
        assert_eq!(c.daemon.metrics_addr, Some("127.0.0.1:0".parse().unwrap()));
        assert_eq!(default_config().daemon.metrics_addr, None);
        assert_eq!(
            err("[daemon]\nmetrics_addr = \"0.0.0.0:9464\"\n"),
            "test.toml: daemon.metrics_addr = \"0.0.0.0:9464\": must be a loopback address (127.0.0.1 or [::1]): the endpoint has no authentication"
        );
        assert_eq!(
            err("[daemon]\nmetrics_addr = \"localhost\"\n"),
            "test.toml: daemon.metrics_addr = \"localhost\": must be an address and port such as \"127.0.0.1:9464\" (port 0 picks a free one)"
        );
    }

    #[test]
    fn port_out_of_range() {
        assert_eq!(
            err("[simulator]\nbase_port = 70000\n"),
            "test.toml: simulator.base_port = 70000: must be a port from 0 to 65535"
        );
    }

    #[test]
    fn bad_host() {
        assert_eq!(
            err("[simulator]\nhost = \"localhost:80\"\n"),
            "test.toml: simulator.host = \"localhost:80\": must be an IP address such as \"127.0.0.1\""
        );
    }

    #[test]
    fn zero_followers() {
        assert_eq!(
            err("[convoy]\nfollowers = 0\n"),
            "test.toml: convoy.followers = 0: must be a whole number from 1 to 1024"
        );
    }

    #[test]
    fn negative_seed() {
        assert_eq!(
            err("[run]\nseed = -1\n"),
            "test.toml: run.seed = -1: must be a whole number, 0 or more"
        );
    }

    #[test]
    fn leader_speeds_inverted() {
        assert_eq!(
            err("[leader]\nmin_speed = 3\nmax_speed = 2\n"),
            "test.toml: leader.min_speed = 3: must be less than leader.max_speed (2)"
        );
    }

    #[test]
    fn lone_leader() {
        assert_eq!(
            err("[[rover]]\nname = \"Leader\"\n"),
            "test.toml: rover = 1: needs a Leader and at least one follower"
        );
    }

    #[test]
    fn bad_name() {
        assert_eq!(
            err("[[rover]]\nname = \"Lea der\"\n[[rover]]\nname = \"F\"\nfollows = \"Lea der\"\n"),
            "test.toml: rover[0].name = \"Lea der\": must be 1-64 ASCII letters, digits, '_' or '-', and not \"World\""
        );
    }

    #[test]
    fn ephemeral_port_needs_embedded() {
        assert_eq!(
            err("[simulator]\nmode = \"external\"\nbase_port = 0\n"),
            "test.toml: rover[0].port = 0: port 0 (ephemeral) only works with simulator.mode = \"embedded\""
        );
    }

    #[test]
    fn inline_scenario() {
        let c = parse(
            "[scenario]\nrepeat = false\n[[scenario.segment]]\nspeed = 2\nturn_rate_dps = -3\nduration_s = 5\n",
            "t",
        )
        .unwrap();
        let s = c.scenario.unwrap();
        assert_eq!(
            (s.name.as_str(), s.repeat, s.jitter),
            ("inline", false, 0.05)
        );
        assert_eq!(s.segments, vec![Segment::steady(2.0, -3.0, 5.0)]);
    }

    #[test]
    fn named_speeds_rates_and_swings() {
        let c = parse(
            "[[scenario.segment]]\nspeed = \"median\"\nswing_hz = 0.1\nduration_s = 5\n[[scenario.segment]]\nspeed = 0\naccel = \"brake\"\nduration_s = 5\n[[scenario.segment]]\nspeed = \"max\"\naccel = 0.5\nduration_s = 5\n",
            "t",
        )
        .unwrap();
        let s = c.scenario.unwrap().segments;
        assert_eq!(
            (s[0].speed, s[0].swing_hz),
            (SpeedTarget::Median, Some(0.1))
        );
        assert_eq!(
            (s[1].speed, s[1].accel),
            (SpeedTarget::Units(0.0), SpeedRate::RoverBrake)
        );
        assert_eq!(
            (s[2].speed, s[2].accel),
            (SpeedTarget::Max, SpeedRate::Units(0.5))
        );
        assert_eq!(
            err("[[scenario.segment]]\nspeed = \"fast\"\nduration_s = 3\n"),
            "test.toml: scenario.segment[0].speed = \"fast\": must be a number of units/s or \"min\", \"median\" or \"max\" (the Leader's)"
        );
        assert_eq!(
            err("[[scenario.segment]]\nspeed = 1\naccel = \"hard\"\nduration_s = 3\n"),
            "test.toml: scenario.segment[0].accel = \"hard\": must be a number of units/s^2 or \"brake\""
        );
        assert_eq!(
            err("[[scenario.segment]]\nspeed = 1\nswing_hz = 0\nduration_s = 3\n"),
            "test.toml: scenario.segment[0].swing_hz = 0: must be a finite number greater than 0"
        );
    }

    #[test]
    fn world_presets_and_overrides() {
        assert_eq!(default_config().simulator.world, WorldSpread::CALIBRATED);
        let p = parse("[simulator]\nworld = \"perturbed\"\n", "t").unwrap();
        assert_eq!(p.simulator.world, WorldSpread::PERTURBED);
        let o = parse(
            "[simulator]\nworld = \"perturbed\"\ngps_noise_sd = 0\ndead_time_s = [0.2, 0.3]\n",
            "t",
        )
        .unwrap();
        assert_eq!(
            o.simulator.world,
            WorldSpread {
                gps_noise_sd: 0.0,
                dead_time_s: Some((0.2, 0.3)),
                ..WorldSpread::PERTURBED
            }
        );
        let one = parse("[simulator]\ncompass_noise_sd_deg = 1\n", "t").unwrap();
        assert_eq!(
            one.simulator.world,
            WorldSpread {
                compass_noise_sd_deg: 1.0,
                ..WorldSpread::CALIBRATED
            }
        );
        assert_eq!(
            err("[simulator]\nworld = \"harsh\"\n"),
            "test.toml: simulator.world = \"harsh\": must be \"calibrated\" or \"perturbed\""
        );
        assert_eq!(
            err("[simulator]\nlag_spread = 1\n"),
            "test.toml: simulator.lag_spread = 1: must be at least 0 and less than 1 (a fraction of the calibrated value)"
        );
        assert_eq!(
            err("[simulator]\nyaw_gain_spread = nan\n"),
            "test.toml: simulator.yaw_gain_spread = NaN: must be at least 0 and less than 1 (a fraction of the calibrated value)"
        );
        assert_eq!(
            err("[simulator]\ndead_time_s = [0.3, 0.2]\n"),
            "test.toml: simulator.dead_time_s = [0.3, 0.2]: must be [low, high] with 0 <= low <= high <= 2 (s)"
        );
        assert_eq!(
            err("[simulator]\ngps_noise_sd = -0.1\n"),
            "test.toml: simulator.gps_noise_sd = -0.1: must be a finite number, 0 or more"
        );
        assert_eq!(
            err("[simulator]\nleader_gps_jitter_s = 0.125\n"),
            "test.toml: simulator.leader_gps_jitter_s = 0.125: must be less than half the Leader's GPS period (0.125 s at leader.gps_hz = 4)"
        );
    }

    #[test]
    fn scenario_without_segments() {
        assert_eq!(
            err("[scenario]\nrepeat = true\n"),
            "test.toml: scenario.segment = (none): a scenario needs at least one [[scenario.segment]]"
        );
    }

    #[test]
    fn scenario_segment_without_duration() {
        assert_eq!(
            err("[[scenario.segment]]\nspeed = 2\n"),
            "test.toml: scenario.segment[0].duration_s = (missing): every segment needs a duration_s"
        );
    }

    #[test]
    fn scenario_negative_speed() {
        assert_eq!(
            err("[[scenario.segment]]\nspeed = -1\nduration_s = 3\n"),
            "test.toml: scenario.segment[0].speed = -1: must be a finite number, 0 or more"
        );
    }

    #[test]
    fn lockstep_needs_whole_physics_steps() {
        assert_eq!(
            err("[simulator]\nlockstep = true\n[control]\nperiod_ms = 50\n"),
            "test.toml: control.period_ms = 50: must be a multiple of the 20 ms physics step with simulator.lockstep = true"
        );
    }

    #[test]
    fn shipped_scenarios_load() {
        for name in [
            "straight",
            "sharp-turns",
            "brake-and-go",
            "zigzag",
            "slalom-slow",
            "sinusoid",
            "emergency-stop",
        ] {
            let s = load_scenario(name, Some(Path::new("config/convoy.toml"))).unwrap();
            assert_eq!(s.name, name);
            assert!(!s.segments.is_empty());
        }
        let e = load_scenario("nope", None).unwrap_err().to_string();
        assert!(
            e.starts_with("config/scenarios/nope.toml: cannot read the file"),
            "{e}"
        );
    }

    #[test]
    fn shorthand_and_list() {
        assert_eq!(
            err("[convoy]\nfollowers = 2\n[[rover]]\nname = \"L\"\n"),
            "test.toml: convoy = [convoy] and [[rover]]: give either the [convoy] shorthand or a list of [[rover]], not both"
        );
    }

    #[test]
    fn watchdog_and_reconnect_defaults() {
        let c = default_config();
        assert!((c.daemon.stale_after_s - 0.3).abs() < 1e-12);
        assert_eq!(
            c.daemon.reconnect_min,
            std::time::Duration::from_millis(100)
        );
        assert_eq!(
            c.daemon.reconnect_max,
            std::time::Duration::from_millis(250)
        );
        // Three periods of whatever period the config chooses.
        let c = parse("[control]\nperiod_ms = 40\n", "t").unwrap();
        assert!((c.daemon.stale_after_s - 0.12).abs() < 1e-12);
    }

    #[test]
    fn stale_after_shorter_than_a_period() {
        assert_eq!(
            err("[daemon]\nstale_after_ms = 50\n"),
            "test.toml: daemon.stale_after_ms = 50: must be at least control.period_ms (100): a pose is up to one period old between two ticks"
        );
    }

    #[test]
    fn reconnect_backoff_inverted() {
        assert_eq!(
            err("[daemon]\nreconnect_min_ms = 800\nreconnect_max_ms = 200\n"),
            "test.toml: daemon.reconnect_max_ms = 200: must be at least daemon.reconnect_min_ms (800)"
        );
    }

    const WING: &str = "[[rover]]\nname = \"L\"\n[[rover]]\nname = \"A\"\nfollows = \"L\"\n";

    #[test]
    fn slots_are_parsed_and_start_in_place() {
        let c = parse(
            &format!("{WING}slot = {{ behind = 13.5, lateral = -6.0 }}\n[[rover]]\nname = \"B\"\nfollows = \"L\"\nslot = {{ behind = 10 }}\n"),
            "t",
        )
        .unwrap();
        let a = c.topology.by_name("A").unwrap();
        assert_eq!(
            a.slot,
            Some(crate::control::Slot {
                behind: 13.5,
                lateral: -6.0
            })
        );
        // Left of a Leader heading north, 13.5 behind it.
        let l = c.topology.leader().start;
        assert!((a.start.x - (l.x - 6.0)).abs() < 1e-9 && (a.start.z - (l.z - 13.5)).abs() < 1e-9);
        assert_eq!(c.topology.by_name("B").unwrap().slot.unwrap().lateral, 0.0);
        assert_eq!(
            default_config()
                .topology
                .rovers
                .iter()
                .filter(|r| r.slot.is_some())
                .count(),
            0
        );
    }

    #[test]
    fn slot_behind_must_be_positive_and_finite() {
        assert_eq!(
            err(&format!("{WING}slot = {{ behind = 0, lateral = 2 }}\n")),
            "test.toml: rover[1].slot.behind = 0: must be a finite number greater than 0"
        );
        assert_eq!(
            err(&format!("{WING}slot = {{ behind = -3 }}\n")),
            "test.toml: rover[1].slot.behind = -3: must be a finite number greater than 0"
        );
        assert_eq!(
            err(&format!("{WING}slot = {{ behind = nan }}\n")),
            "test.toml: rover[1].slot.behind = NaN: must be a finite number greater than 0"
        );
        assert_eq!(
            err(&format!(
                "{WING}slot = {{ behind = 13.5, lateral = inf }}\n"
            )),
            "test.toml: rover[1].slot.lateral = inf: must be a finite number"
        );
        assert_eq!(
            err(&format!("{WING}slot = {{ lateral = 2 }}\n")),
            "test.toml: rover[1].slot.behind = (missing): a slot needs `behind`: units of arc length back along the leader's path"
        );
        assert!(
            err(&format!("{WING}slot = {{ behind = 13.5, side = 2 }}\n"))
                .contains("rover[1].slot.side: unknown key, expected `behind` or `lateral`")
        );
        assert_eq!(
            err("[[rover]]\nname = \"L\"\nslot = { behind = 5 }\n[[rover]]\nname = \"A\"\nfollows = \"L\"\n"),
            "test.toml: rover[0].slot = \"L\": the Leader follows nobody, so it has no slot: give `slot` to followers"
        );
    }

    #[test]
    fn overlapping_slots_are_refused_naming_both() {
        // Two wings 4 apart: closer than twice the footprint.
        assert_eq!(
            err(&format!("{WING}slot = {{ behind = 13.5, lateral = -2 }}\n[[rover]]\nname = \"B\"\nfollows = \"L\"\nslot = {{ behind = 13.5, lateral = 2 }}\n")),
            "test.toml: rover[2].slot = { behind = 13.5, lateral = 2 }: puts B's slot { behind = 13.5, lateral = 2 } of L 4.00 units from A's slot { behind = 13.5, lateral = -2 } of L in a straight formation; places must be at least 5 units apart (twice the rover's 2.5-unit footprint)"
        );
        // A slot on a plain chain follower's place.
        assert_eq!(
            err(&format!("{WING}[[rover]]\nname = \"B\"\nfollows = \"L\"\nslot = {{ behind = 12, lateral = 1 }}\n")),
            "test.toml: rover[2].slot = { behind = 12, lateral = 1 }: puts B's slot { behind = 12, lateral = 1 } of L 1.80 units from A (13.5 behind L, the chain distance) in a straight formation; places must be at least 5 units apart (twice the rover's 2.5-unit footprint)"
        );
        // Slots of different leaders compared in one formation: B 13.5 behind A's slot
        // lands on C's, 27 behind L.
        let e = err(&format!("{WING}slot = {{ behind = 13.5, lateral = 6 }}\n[[rover]]\nname = \"B\"\nfollows = \"A\"\nslot = {{ behind = 13.5 }}\n[[rover]]\nname = \"C\"\nfollows = \"L\"\nslot = {{ behind = 27, lateral = 7 }}\n"));
        assert!(e.contains("1.00 units from"), "{e}");
        // A slot on its own leader.
        assert!(err(&format!("{WING}slot = {{ behind = 2 }}\n")).contains("L (the Leader)"));
        // Plain siblings are not checked, as before slots.
        assert!(parse(
            &format!("{WING}[[rover]]\nname = \"B\"\nfollows = \"L\"\n"),
            "t"
        )
        .is_ok());
    }

    /// Regression: a huge timeout used to panic when it became a `Duration`.
    #[test]
    fn huge_durations_are_errors_not_panics() {
        assert_eq!(
            err("[daemon]\nio_timeout_ms = 1e300\n"),
            "test.toml: daemon.io_timeout_ms = 1e300: must be at most 60000 (ms)"
        );
        assert_eq!(
            err("[simulator]\ntime_scale = 1e-300\n").split(": ").last(),
            Some("must be at least 0.001")
        );
        assert!(err("[control]\nperiod_ms = 1e300\n").ends_with("must be at most 10000 (ms)"));
    }
}
