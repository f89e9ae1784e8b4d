//! The validated configuration: every number checked, names resolved to `RoverId`s.
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use super::check::{at_most, finite, non_negative, positive};
use super::raw::{NumberOrName, RawConfig};
use super::topology::Topology;
use super::Invalid;
use super::{section, topology};
use crate::band::Band;
use crate::control::LawConfig;
use crate::plant::RoverPreset;

/// Where the simulation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimMode {
    /// `convoy run` starts our headless simulator in-process.
    Embedded,
    /// Connect to a simulation that is already running (`convoy sim` or real SimGen).
    External,
}

/// How Supervisors are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threading {
    /// One OS thread and one socket per Supervisor.
    Threaded,
    /// All Supervisors in chain order on one thread, as the original convoy did.
    Sequential,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimulatorConfig {
    pub mode: SimMode,
    pub host: IpAddr,
    /// All rovers share one channel (port) instead of one port each.
    pub shared_port: bool,
    pub time_scale: f64,
    /// Minimum wall-clock gap between two messages written on one socket (Unity needs 10 ms).
    pub min_message_gap: Duration,
    /// The world advances only when the daemon says `World,step(n)` (our simulator only).
    pub lockstep: bool,
    /// How far our simulator departs from the calibrated world (all off by default).
    pub world: WorldSpread,
    /// Which Unity scene's rovers our simulator's rovers move like.
    pub rover: RoverPreset,
    /// Our simulator answers each channel at most once per frame of this length, as
    /// SimGen's `Update()` does (`src/sim/frame.rs`); zero (the default) answers at once.
    pub frame: Duration,
    /// Standard deviation of the noise on each `scan()` range, units (0, the default: exact).
    pub scan_noise_sd: f64,
    /// Our simulator stops (powers 0) a rover whose last wheel command is older than this,
    /// in simulated seconds, so that a daemon that dies does not leave rovers driving.
    /// `None` (the default, as in SimGen) never does.
    pub command_timeout_s: Option<f64>,
}

/// How far the simulated world departs from the calibrated one: every follower's own plant,
/// drawn around the calibrated rover model (seeded from `run.seed` and the rover), and the
/// sensors' noise. All zero, the default, is the calibrated world exactly.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct WorldSpread {
    /// Speed lags (`tau_up_s`, `tau_down_s`) each scaled by 1 + U(-f, f).
    pub lag_spread: f64,
    /// `top_speed` scaled by 1 + U(-f, f).
    pub top_speed_spread: f64,
    /// `yaw_gain_dps` scaled by 1 + U(-f, f).
    pub yaw_gain_spread: f64,
    /// `power_deadband` scaled by 1 + U(-f, f).
    pub deadband_spread: f64,
    /// `dead_time_s` drawn from U(low, high), s; `None` keeps the calibrated one.
    pub dead_time_s: Option<(f64, f64)>,
    /// Standard deviation of Gaussian noise on every GPS fix, units.
    pub gps_noise_sd: f64,
    /// Standard deviation of Gaussian noise on the followers' compasses, degrees.
    pub compass_noise_sd_deg: f64,
    /// Each refresh of the Leader's GPS comes U(-j, j) s off its `gps_hz` schedule.
    pub leader_gps_jitter_s: f64,
}

impl WorldSpread {
    /// `world = "calibrated"`: the rover model as fitted, exact sensors.
    pub const CALIBRATED: WorldSpread = WorldSpread {
        lag_spread: 0.0,
        top_speed_spread: 0.0,
        yaw_gain_spread: 0.0,
        deadband_spread: 0.0,
        dead_time_s: None,
        gps_noise_sd: 0.0,
        compass_noise_sd_deg: 0.0,
        leader_gps_jitter_s: 0.0,
    };

    /// `world = "perturbed"` (and `eval --perturb`): speed lags +-20 %, top speed +-5 %,
    /// yaw gain +-15 %, dead band +-25 %, dead time 0.1-0.2 s, GPS noise 0.1 units, compass
    /// noise 0.5 degrees, the Leader's GPS refreshes up to 0.04 s (two physics steps) off
    /// its schedule. The first five are `--perturb`'s ranges of old; the dead band, compass
    /// and jitter sizes are not fitted to anything, only chosen to be felt and not to
    /// dominate (a dead band of 5.9-9.9 of 100; the jitter is a sixth of the 0.25 s period).
    pub const PERTURBED: WorldSpread = WorldSpread {
        lag_spread: 0.2,
        top_speed_spread: 0.05,
        yaw_gain_spread: 0.15,
        deadband_spread: 0.25,
        dead_time_s: Some((0.1, 0.2)),
        gps_noise_sd: 0.1,
        compass_noise_sd_deg: 0.5,
        leader_gps_jitter_s: 0.04,
    };

    /// True when every follower runs on the calibrated plant.
    pub fn plants_are_calibrated(&self) -> bool {
        self.lag_spread == 0.0
            && self.top_speed_spread == 0.0
            && self.yaw_gain_spread == 0.0
            && self.deadband_spread == 0.0
            && self.dead_time_s.is_none()
    }

    /// True when the sensors read the true state (the Leader's GPS at its exact rate).
    pub fn sensors_are_exact(&self) -> bool {
        self.gps_noise_sd == 0.0
            && self.compass_noise_sd_deg == 0.0
            && self.leader_gps_jitter_s == 0.0
    }

    /// True for the calibrated world.
    pub fn is_calibrated(&self) -> bool {
        self.plants_are_calibrated() && self.sensors_are_exact()
    }
}

/// Parameters of the simulated Leader's random drive.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderConfig {
    pub min_speed: f64,
    pub max_speed: f64,
    pub min_accel: f64,
    pub max_accel: f64,
    pub min_turn_rate_dps: f64,
    pub max_turn_rate_dps: f64,
    pub straight_share: f64,
    pub segment_min_s: f64,
    pub segment_max_s: f64,
    pub trend_flips_per_min: f64,
    pub gps_hz: f64,
    /// Acceleration of the ramp-up from rest to `min_speed` at the start, units/s^2.
    pub ramp_accel: f64,
}

impl Default for LeaderConfig {
    /// Fitted by `convoy calibrate --fit-leader` so that our Leader's statistics match the
    /// Unity records' (`docs/calibration.md`); `gps_hz` and `ramp_accel` are not fitted.
    fn default() -> Self {
        Self {
            min_speed: 1.685,
            max_speed: 3.335,
            min_accel: 0.028,
            max_accel: 0.304,
            min_turn_rate_dps: 2.024,
            max_turn_rate_dps: 10.271,
            straight_share: 0.330,
            segment_min_s: 1.968,
            segment_max_s: 4.651,
            trend_flips_per_min: 8.292,
            gps_hz: 4.0,
            ramp_accel: 0.3,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    /// Control period in simulated seconds.
    pub period_s: f64,
    pub law: LawConfig,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DaemonConfig {
    pub threading: Threading,
    /// Read and write timeout of every socket, wall clock.
    pub io_timeout: Duration,
    /// Where to serve `/metrics` and `/status`; `None`: no endpoint. Always loopback.
    pub metrics_addr: Option<SocketAddr>,
    /// The watchdog stops a follower whose leader's pose is older than this, in simulated
    /// seconds (like the control period); 3 control periods unless the config says otherwise.
    pub stale_after_s: f64,
    /// First wait before reconnecting a lost connection, wall clock (100 ms); it doubles after
    /// every failed attempt up to `reconnect_max` (250 ms, so control resumes well within
    /// a second of a simulator coming back).
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
    /// `convoy serve`: every rover is stopped (latched, as an e-stop) when no operator
    /// client has called the control API for this long, wall clock; `None`: never.
    pub deadman: Option<Duration>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Simulated seconds to run; `None` runs until a signal.
    pub duration_s: Option<f64>,
    pub out: PathBuf,
    pub seed: u64,
}

/// One piece of a scripted Leader's drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Speed target; the Leader gets there at `accel`.
    pub speed: SpeedTarget,
    /// Turn rate, degrees/s, clockwise positive; clamped to `[leader] max_turn_rate_dps`.
    pub turn_rate_dps: f64,
    pub duration_s: f64,
    /// How fast the Leader changes speed in this segment, either way.
    pub accel: SpeedRate,
    /// The speed target swings as `speed + A sin(2 pi f t)` at this frequency f (t from the
    /// scenario's start), A = `accel` / (2 pi f): as hard as the Leader can follow. The
    /// target is then clamped to the Leader's speed range.
    pub swing_hz: Option<f64>,
}

impl Segment {
    /// A segment of constant speed target, reached at `[leader] max_accel`.
    pub fn steady(speed: f64, turn_rate_dps: f64, duration_s: f64) -> Segment {
        Segment {
            speed: SpeedTarget::Units(speed),
            turn_rate_dps,
            duration_s,
            accel: SpeedRate::LeaderMax,
            swing_hz: None,
        }
    }
}

/// A segment's speed target: units/s, or one of the Leader's own speeds (`"min"`,
/// `"median"`, `"max"`), so a scenario keeps its meaning when `[leader]` changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedTarget {
    Units(f64),
    /// `[leader] min_speed`.
    Min,
    /// The middle of `[leader] min_speed` and `max_speed`.
    Median,
    /// `[leader] max_speed`.
    Max,
}

impl SpeedTarget {
    pub fn resolve(&self, leader: &LeaderConfig) -> f64 {
        match self {
            SpeedTarget::Units(v) => *v,
            SpeedTarget::Min => leader.min_speed,
            SpeedTarget::Median => 0.5 * (leader.min_speed + leader.max_speed),
            SpeedTarget::Max => leader.max_speed,
        }
    }
}

/// How fast a scripted Leader changes speed, units/s^2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedRate {
    /// `[leader] max_accel` (the default).
    LeaderMax,
    /// `"brake"`: as hard as a rover brakes (the rover model's `brake_decel`, `break(100)`).
    RoverBrake,
    Units(f64),
}

/// A scripted Leader: `None` in `Config::scenario` means the random drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub repeat: bool,
    /// Each segment's speed, turn rate and duration are scaled by 1 + U(-jitter, jitter).
    pub jitter: f64,
    pub segments: Vec<Segment>,
}

impl Scenario {
    /// Validates a `[scenario]` section.
    pub fn from_raw(
        raw: super::raw::RawScenario,
        fallback_name: &str,
    ) -> Result<Scenario, Invalid> {
        let segments_raw = raw.segment.unwrap_or_default();
        if segments_raw.is_empty() {
            return Err(Invalid::new(
                "scenario.segment",
                "(none)",
                "a scenario needs at least one [[scenario.segment]]",
            ));
        }
        let mut segments = Vec::with_capacity(segments_raw.len());
        for (i, s) in segments_raw.into_iter().enumerate() {
            let key = |k: &str| format!("scenario.segment[{i}].{k}");
            let speed = match s.speed {
                None => {
                    return Err(Invalid::new(
                        key("speed"),
                        "(missing)",
                        "every segment needs a speed",
                    ))
                }
                Some(NumberOrName::Number(v)) => {
                    SpeedTarget::Units(non_negative(&key("speed"), Some(v), 0.0)?)
                }
                Some(NumberOrName::Name(n)) => match n.as_str() {
                    "min" => SpeedTarget::Min,
                    "median" => SpeedTarget::Median,
                    "max" => SpeedTarget::Max,
                    _ => {
                        return Err(Invalid::new(
                            key("speed"),
                            format!("{n:?}"),
                            "must be a number of units/s or \"min\", \"median\" or \"max\" (the Leader's)",
                        ))
                    }
                },
            };
            let duration = s.duration_s.ok_or_else(|| {
                Invalid::new(
                    key("duration_s"),
                    "(missing)",
                    "every segment needs a duration_s",
                )
            })?;
            let accel = match s.accel {
                None => SpeedRate::LeaderMax,
                Some(NumberOrName::Number(v)) => SpeedRate::Units(at_most(
                    &key("accel"),
                    positive(&key("accel"), Some(v), 1.0)?,
                    100.0,
                    " (units/s^2)",
                )?),
                Some(NumberOrName::Name(n)) if n == "brake" => SpeedRate::RoverBrake,
                Some(NumberOrName::Name(n)) => {
                    return Err(Invalid::new(
                        key("accel"),
                        format!("{n:?}"),
                        "must be a number of units/s^2 or \"brake\"",
                    ))
                }
            };
            let swing_hz = s
                .swing_hz
                .map(|f| {
                    at_most(
                        &key("swing_hz"),
                        positive(&key("swing_hz"), Some(f), 1.0)?,
                        10.0,
                        " (Hz)",
                    )
                })
                .transpose()?;
            segments.push(Segment {
                speed,
                turn_rate_dps: finite(&key("turn_rate_dps"), s.turn_rate_dps, 0.0)?,
                duration_s: positive(&key("duration_s"), Some(duration), 1.0)?,
                accel,
                swing_hz,
            });
        }
        let jitter = raw.jitter.unwrap_or(0.05);
        if !(0.0..=0.5).contains(&jitter) {
            return Err(Invalid::new(
                "scenario.jitter",
                jitter,
                "must be between 0 and 0.5",
            ));
        }
        Ok(Scenario {
            name: raw.name.unwrap_or_else(|| fallback_name.to_string()),
            repeat: raw.repeat.unwrap_or(true),
            jitter,
            segments,
        })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub simulator: SimulatorConfig,
    pub leader: LeaderConfig,
    pub band: Band,
    pub control: ControlConfig,
    pub daemon: DaemonConfig,
    pub run: RunConfig,
    pub topology: Topology,
    /// A scripted Leader instead of the random drive.
    pub scenario: Option<Scenario>,
    /// Rocks, terrain and intruders (`src/config/scene.rs`); empty by default.
    pub scene: super::scene::Scene,
    /// The collision-avoidance filter between each follower's law and its wheels.
    pub safety: super::SafetyConfig,
    /// Rotation and retention of the per-tick records (`src/config/records.rs`).
    pub records: super::records::RecordsConfig,
    /// How `convoy supervise` reaches the other hosts.
    pub zenoh: super::zenoh::ZenohConfig,
    /// Rovers the daemon polls but does not drive (`src/config/watch.rs`).
    pub watch: super::WatchConfig,
}

/// Range of `simulator.time_scale` (also for `--time-scale`).
pub const MIN_TIME_SCALE: f64 = 0.001;
pub const MAX_TIME_SCALE: f64 = 1000.0;
/// First port of the default layout: rover i listens on `DEFAULT_BASE_PORT + i`.
pub const DEFAULT_BASE_PORT: u16 = 47800;
/// Longest run or episode, s (a week): past it a value is a typo.
pub const MAX_DURATION_S: f64 = 604_800.0;
/// Shortest control period, ms: one physics step.
pub const MIN_PERIOD_MS: f64 = 20.0;

impl Config {
    /// Validates a parsed file into the model, one section at a time.
    pub fn from_raw(raw: RawConfig) -> Result<Config, Invalid> {
        let (simulator, base_port) = section::simulator(raw.simulator)?;
        let leader = section::leader(raw.leader)?;
        let band = section::band(raw.band)?;
        let control = section::control(raw.control, simulator.lockstep)?;
        let daemon = section::daemon(raw.daemon, control.period_s * 1000.0)?;
        let run = section::run(raw.run)?;
        let records = super::records::records(raw.records)?;
        let zenoh = super::zenoh::zenoh(raw.zenoh)?;
        // Refreshes must stay in order: each within half a period of its slot.
        let half_period = 0.5 / leader.gps_hz;
        let jitter = simulator.world.leader_gps_jitter_s;
        if jitter >= half_period {
            return Err(Invalid::new(
                "simulator.leader_gps_jitter_s",
                jitter,
                format!(
                    "must be less than half the Leader's GPS period ({half_period} s at leader.gps_hz = {})",
                    leader.gps_hz
                ),
            ));
        }
        if let Some(t) = simulator.command_timeout_s {
            // A rover commanded every period must never time out between two commands.
            if t <= control.period_s {
                return Err(Invalid::new(
                    "simulator.command_timeout_ms",
                    t * 1000.0,
                    format!(
                        "must be longer than control.period_ms ({}), or 0 for off: a rover is commanded once a period",
                        control.period_s * 1000.0
                    ),
                ));
            }
        }
        let topology = topology::topology(
            raw.convoy,
            raw.rover,
            base_port,
            simulator.shared_port,
            simulator.mode,
            band.optimal(),
        )?;
        super::zenoh::check_members(&zenoh, &topology)?;
        let scenario = raw
            .scenario
            .map(|s| Scenario::from_raw(s, "inline"))
            .transpose()?;
        let scene = super::scene::scene(
            raw.obstacle,
            raw.obstacles,
            raw.terrain,
            raw.intruder,
            &topology,
        )?;
        let safety = super::safety::safety(raw.safety)?;
        let watch = super::watch::watch(raw.watch, &topology, &scene)?;
        Ok(Config {
            watch,
            scene,
            scenario,
            safety,
            simulator,
            leader,
            band,
            control,
            daemon,
            run,
            topology,
            records,
            zenoh,
        })
    }
}
