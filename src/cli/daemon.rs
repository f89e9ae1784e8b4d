//! `convoy run`, `convoy sim` and `convoy check`: the daemon, the simulator alone, and a
//! config's resolved view.
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;

use super::args::{RunArgs, SimArgs, ThreadingArg};
use super::status::{RunShape, StatusLine};
use super::{bad, emit, install_signals, runtime, validate, Failure};
use crate::config::{self, Config, SimMode};
use crate::control::LawConfig;
use crate::daemon::{self, DaemonError};
use crate::link::LinkError;
use crate::record::{self, SummaryRow};
use crate::sim::server::SimError;
use crate::sim::{self, SimOptions};

/// `convoy run`, validated.
pub struct RunJob {
    cfg: Config,
    replay: bool,
    json: bool,
    /// The live status line: stdout is a terminal, and neither `--quiet` nor `--json`.
    status: bool,
}

/// What `run --json` prints.
#[derive(Serialize)]
struct RunOutput<'a> {
    law: String,
    sim_seconds: f64,
    out: &'a Path,
    followers: &'a [SummaryRow],
    removed_stale_records: Vec<PathBuf>,
    written: Vec<PathBuf>,
}

impl RunJob {
    pub fn new(a: RunArgs) -> Result<Self, Failure> {
        let path = validate::config_path(a.config)?;
        let mut cfg = validate::load(&path)?;
        validate::apply(&mut cfg, &a.overrides, &path)?;
        if let Some(n) = a.followers {
            let leader_port = cfg.topology.rovers[0].port;
            validate::chain_of(&mut cfg, n, Some(leader_port))?;
        }
        if let Some(d) = a.duration {
            let d = validate::non_negative("--duration", d, config::MAX_DURATION_S, " s")?;
            cfg.run.duration_s = (d > 0.0).then_some(d);
        }
        if let Some(out) = a.out {
            cfg.run.out = out;
        }
        if let Some(t) = a.threading {
            cfg.daemon.threading = match t {
                ThreadingArg::Threaded => config::Threading::Threaded,
                ThreadingArg::Sequential => config::Threading::Sequential,
            };
        }
        if let Some(addr) = a.metrics_addr {
            cfg.daemon.metrics_addr = Some(
                config::metrics_addr("--metrics-addr", &addr).map_err(|e| bad(e.to_string()))?,
            );
        }
        validate::writable_out_dir(&cfg.run.out)?;
        Ok(Self {
            cfg,
            replay: !a.no_replay,
            json: a.json,
            status: !a.quiet && !a.json && std::io::stdout().is_terminal(),
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        let cfg = &self.cfg;
        let removed = validate::remove_stale_records(&cfg.run.out, cfg)?;
        if !self.json {
            emit(&format!("{}\n", law_line(&cfg.control.law)));
        }
        let shutdown = install_signals()?;
        let mut status = None;
        let result = daemon::run_observed(cfg, shutdown, |registry| {
            if self.status {
                status = Some(StatusLine::start(Arc::clone(registry), RunShape::of(cfg)));
            }
        });
        if let Some(s) = status {
            s.finish();
        }
        let report = result.map_err(|e| run_failure(cfg, e))?;
        let written = if self.replay {
            crate::analysis::command::write_views_after_run(&report.out_dir)
                .map_err(runtime("cannot write the replay and plots"))?
        } else {
            Vec::new()
        };
        if self.json {
            return super::print_out(
                true,
                &RunOutput {
                    law: law_line(&cfg.control.law),
                    sim_seconds: report.sim_seconds,
                    out: &report.out_dir,
                    followers: &report.rows,
                    removed_stale_records: removed,
                    written,
                },
                String::new,
            );
        }
        let mut text = format!(
            "{:.1} s simulated; records in {}\n",
            report.sim_seconds,
            report.out_dir.join("records").display()
        );
        text.push_str(&record::summary_table(&report.rows));
        text.push_str(&record::timing_table(&report.rows));
        if let Some(health) = record::health_table(&report.rows) {
            text.push_str(&format!("watchdog and connections:\n{health}"));
        }
        for p in written {
            text.push_str(&format!("wrote {}\n", p.display()));
        }
        emit(&text);
        Ok(())
    }
}

/// A failed run, with what to do about the two failures a new user meets first.
fn run_failure(cfg: &Config, e: DaemonError) -> Failure {
    use std::io::ErrorKind;
    let hint = match &e {
        DaemonError::Link(LinkError::Connect { cause, .. })
            if cfg.simulator.mode == SimMode::External
                && cause.kind() == ErrorKind::ConnectionRefused =>
        {
            Some("nothing listens there: start the simulator first, `convoy sim CONFIG` with this config (or real SimGen), or set [simulator] mode = \"embedded\"")
        }
        DaemonError::Sim(s) => bind_hint(s),
        _ => None,
    };
    let e = anyhow::Error::new(e).context("the run failed");
    Failure::Runtime(match hint {
        Some(h) => anyhow::anyhow!("{e:#}; {h}"),
        None => e,
    })
}

/// What to do when the simulator's port is taken.
fn bind_hint(e: &SimError) -> Option<&'static str> {
    match e {
        SimError::Bind { cause, .. } if cause.kind() == std::io::ErrorKind::AddrInUse => Some(
            "another program (another convoy run or sim?) holds that port: stop it, or set [simulator] base_port = 0 to take free ports",
        ),
        _ => None,
    }
}

/// `convoy sim`, validated.
pub struct SimJob {
    cfg: Config,
    command_log: Option<PathBuf>,
}

impl SimJob {
    pub fn new(a: SimArgs) -> Result<Self, Failure> {
        let path = validate::config_path(a.config)?;
        let mut cfg = validate::load(&path)?;
        validate::apply(&mut cfg, &a.overrides, &path)?;
        Ok(Self {
            cfg,
            command_log: a.command_log,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        let shutdown = install_signals()?;
        let opts = SimOptions {
            time_scale: None,
            command_log: self.command_log,
            lockstep: None,
        };
        let handle = sim::server::start(&self.cfg, &opts).map_err(|e| {
            let hint = bind_hint(&e);
            let e = anyhow::Error::new(e).context("cannot start the simulator");
            Failure::Runtime(match hint {
                Some(h) => anyhow::anyhow!("{e:#}; {h}"),
                None => e,
            })
        })?;
        let mut text = String::new();
        for r in &self.cfg.topology.rovers {
            text.push_str(&format!("listening {} {}\n", r.name, handle.addr(r.id)));
        }
        emit(&text);
        handle.run_until(&shutdown);
        Ok(())
    }
}

/// `convoy check [CONFIG]`.
pub fn check(config: Option<PathBuf>) -> Result<(), Failure> {
    let path = validate::config_path(config)?;
    let cfg = validate::load(&path)?;
    emit(&describe(&cfg));
    Ok(())
}

/// The law a run drives with, in one line, as `run` prints it at start and `check` shows it.
pub fn law_line(law: &LawConfig) -> String {
    format!(
        "law: {}{}",
        law.name(),
        match law {
            LawConfig::Predictive(g) => format!(
                " (time gap {} s around {} u/s, at most {} units)",
                g.headway_s, g.headway_v_ref, g.headway_max
            ),
            LawConfig::Seed(_) => " (the original controller)".to_string(),
        }
    )
}

/// The resolved topology, as `check` prints it.
pub fn describe(cfg: &Config) -> String {
    let mut s = format!(
        "simulator: {} at {} (time scale {}, min gap {} ms)\n",
        match cfg.simulator.mode {
            SimMode::Embedded => "embedded",
            SimMode::External => "external",
        },
        cfg.simulator.host,
        cfg.simulator.time_scale,
        cfg.simulator.min_message_gap.as_millis()
    );
    s.push_str(&format!(
        "band: {} .. {} (optimal {}); control period {} ms; threading {:?}\n",
        cfg.band.too_close,
        cfg.band.too_far,
        cfg.band.optimal(),
        cfg.control.period_s * 1000.0,
        cfg.daemon.threading
    ));
    s.push_str(&law_line(&cfg.control.law));
    s.push('\n');
    s.push_str(&format!(
        "watchdog: stop a follower when its leader's pose is older than {} ms; replies wait at most {} ms; reconnect after {}..{} ms\n",
        cfg.daemon.stale_after_s * 1000.0,
        cfg.daemon.io_timeout.as_millis(),
        cfg.daemon.reconnect_min.as_millis(),
        cfg.daemon.reconnect_max.as_millis()
    ));
    s.push_str(&format!(
        "run: {}; seed {}; out {}\n",
        match cfg.run.duration_s {
            Some(d) => format!("{d} s"),
            None => "until a signal".to_string(),
        },
        cfg.run.seed,
        cfg.run.out.display()
    ));
    s.push_str("topology:\n");
    for r in &cfg.topology.rovers {
        let indent = "  ".repeat(cfg.topology.depth(r.id) + 1);
        let follows = r
            .follows
            .map(|p| format!(" follows {}", cfg.topology.get(p).name))
            .unwrap_or_else(|| " (leader)".into());
        let slot = r
            .slot
            .map(|s| {
                format!(
                    " in slot {{ behind = {}, lateral = {} }}",
                    s.behind, s.lateral
                )
            })
            .unwrap_or_default();
        s.push_str(&format!(
            "{indent}{}{follows}{slot}  port {}  start ({:.2}, {:.2}) heading {:.1}\n",
            r.name, r.port, r.start.x, r.start.z, r.start.heading_deg
        ));
    }
    // Only when there are any: a config without them describes itself as it always did.
    if !cfg.watch.names.is_empty() {
        s.push_str(&format!(
            "watch: {} (every filter keeps clear of them; forgotten {} ms after their last fix)\n",
            cfg.watch.names.join(", "),
            cfg.watch.forget_after_s * 1000.0
        ));
    }
    s
}
