//! convoy: a daemon that drives convoys of rovers over the SimGen protocol, and the headless
//! simulator it drives.
//!
//! - [`wire`]: the SimGen text protocol, parsing and framing.
//! - [`config`]: TOML in, validated model out.
//! - [`control`]: pure control laws, `Controller::step(observation) -> command`.
//! - [`board`]: the lock-free pose board shared by the Supervisors.
//! - [`supervisor`]: one Leader/Follower pair per thread, and the Leader's observer.
//! - [`daemon`]: topology to threads, run until the duration or a signal, clean stop.
//! - [`sim`]: the headless simulator (world, rover dynamics, Leader drive, TCP server).
//! - [`record`]: per-tick CSV and the run summary.
//! - [`metrics`]: what the daemon measures about itself (histograms, Prometheus, JSON).
//! - [`tune`]: in-process episodes, evaluation, benchmarks and the gain search.
//! - [`bench`]: the chain benchmark (threaded against sequential) and the simulator's throughput.
//! - [`analysis`]: after a run: browser replay, SVG plots, cross-run report, the referee.
//! - [`calibrate`]: replay Unity's records through the rover model, fit its constants.
//! - [`cli`]: the `convoy` command line.
pub mod analysis;
pub mod band;
pub mod bench;
pub mod board;
pub mod calibrate;
pub mod cli;
pub mod clock;
pub mod config;
pub mod control;
pub mod daemon;
pub mod link;
pub mod metrics;
pub mod motion;
pub mod plant;
pub mod real;
pub mod record;
pub mod referee;
pub mod sim;
pub mod stats;
pub mod supervisor;
pub mod thread;
pub mod tune;
pub mod wire;
