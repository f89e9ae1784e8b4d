//! convoy: a daemon that drives convoys of rovers over the SimGen protocol, and the headless
//! simulator it drives. The modules, lowest layer first (no module uses one above it:
//! `tests/module_graph.rs`):
//!
//! - [`real`]: one number (`f64`) or sixteen in SIMD lanes; the physics and the law are
//!   written over it. [`stats`]: `describe()` and quantiles. [`thread`]: named threads with
//!   a small stack. [`clock`]: the run's clocks and stamps. [`wire`]: the SimGen text
//!   protocol, parsing and framing.
//! - [`band`]: the distance band, its classification and tally. [`role`]: a follower's
//!   part in a join or a leave now. [`link`]: one client socket with deadlines.
//!   [`motion`]: speed from successive fixes. [`plant`]: the rover model's constants.
//!   [`httpd`]: the small HTTP/1.1 server of the control API and the metrics.
//! - [`control`]: pure control laws, `Controller::step(observation) -> command`, and the
//!   law configs. [`drive`]: a human at the wheel (keys to wheel powers).
//! - [`config`]: TOML in, validated model out.
//! - [`board`]: the lock-free pose board. [`metrics`]: what the daemon measures about
//!   itself (histograms, Prometheus, JSON). [`referee`]: a judge from outside the daemon.
//!   [`sim`]: the headless simulator (world, rover dynamics, Leader drive, TCP server).
//! - [`record`]: per-tick CSV and the run summary. [`calibrate`]: Unity's records replayed
//!   through the rover model, and the fit.
//! - [`supervisor`]: one Leader/Follower pair, and the Leader's observer. [`analysis`]:
//!   after a run: replay, plots, the cross-run report. [`bench`](mod@bench): the chain and simulator
//!   benchmarks.
//! - [`daemon`]: topology to units and threads, the schedules, clean stop. [`netboard`]:
//!   the board between hosts over Zenoh (`convoy supervise`). [`tune`]:
//!   in-process episodes, evaluation, benchmarks and the gain search.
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
pub mod drive;
pub mod httpd;
pub mod link;
pub mod metrics;
pub mod motion;
pub mod netboard;
pub mod plant;
#[cfg(test)]
mod proptest_cases;
pub mod real;
pub mod record;
pub mod referee;
pub mod role;
pub mod safety;
pub mod service;
pub mod sim;
pub mod stats;
pub mod supervisor;
pub mod thread;
pub mod tune;
pub mod wire;
