//! The validated configuration: every number checked, names resolved to `RoverId`s.
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use super::check::{finite, non_negative, positive};
use super::raw::RawConfig;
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
    /// Which Unity scene's rovers our simulator's rovers move like.
    pub rover: RoverPreset,
    /// Our simulator answers each channel at most once per frame of this length, as
    /// SimGen's `Update()` does (`src/sim/frame.rs`); zero (the default) answers at once.
    pub frame: Duration,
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
    /// Speed target, units/s; the Leader gets there as fast as `[leader] max_accel` allows.
    pub speed: f64,
    /// Turn rate, degrees/s, clockwise positive; clamped to `[leader] max_turn_rate_dps`.
    pub turn_rate_dps: f64,
    pub duration_s: f64,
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
            let speed = s.speed.ok_or_else(|| {
                Invalid::new(key("speed"), "(missing)", "every segment needs a speed")
            })?;
            let duration = s.duration_s.ok_or_else(|| {
                Invalid::new(
                    key("duration_s"),
                    "(missing)",
                    "every segment needs a duration_s",
                )
            })?;
            segments.push(Segment {
                speed: non_negative(&key("speed"), Some(speed), 0.0)?,
                turn_rate_dps: finite(&key("turn_rate_dps"), s.turn_rate_dps, 0.0)?,
                duration_s: positive(&key("duration_s"), Some(duration), 1.0)?,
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
        let topology = topology::topology(
            raw.convoy,
            raw.rover,
            base_port,
            simulator.shared_port,
            simulator.mode,
        )?;
        let scenario = raw
            .scenario
            .map(|s| Scenario::from_raw(s, "inline"))
            .transpose()?;
        Ok(Config {
            scenario,
            simulator,
            leader,
            band,
            control,
            daemon,
            run,
            topology,
        })
    }
}
