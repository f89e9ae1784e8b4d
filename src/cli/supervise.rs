//! `convoy supervise CONFIG --rover NAME...`: this host's share of a convoy spread over
//! several, the others' poses over Zenoh (`[zenoh]`), against an external simulator.
use std::sync::Arc;
use std::time::Duration;

use super::args::SuperviseArgs;
use super::{bad, emit, install_signals, runtime, validate, Failure};
use crate::config::{self, Config, RoverId};
use crate::daemon;
use crate::netboard::time::TimeBase;
use crate::netboard::NetBoard;
use crate::record;

/// How far ahead of now the hosts' common schedule starts: long enough to connect to the
/// simulator and take the priming sample first.
const START_LEAD: Duration = Duration::from_millis(500);

/// `convoy supervise`, validated.
pub struct SuperviseJob {
    cfg: Config,
    local: Vec<RoverId>,
}

impl SuperviseJob {
    pub fn new(a: SuperviseArgs) -> Result<Self, Failure> {
        let path = validate::config_path(Some(a.config))?;
        let mut cfg = validate::load(&path)?;
        validate::apply(&mut cfg, &a.overrides, &path)?;
        if cfg.simulator.lockstep {
            return Err(bad(
                "supervise runs in real time: lockstep needs one coordinator for every rover (use `convoy run --lockstep` on one host)",
            ));
        }
        if let Some(d) = a.duration {
            let d = validate::non_negative("--duration", d, config::MAX_DURATION_S, " s")?;
            cfg.run.duration_s = (d > 0.0).then_some(d);
        }
        if let Some(out) = a.out {
            cfg.run.out = out;
        }
        let mut local = Vec::new();
        for name in &a.rovers {
            let Some(spec) = cfg.topology.by_name(name) else {
                return Err(bad(format!(
                    "--rover {name:?}: not in the topology (its rovers: {})",
                    cfg.topology.names()
                )));
            };
            if !local.contains(&spec.id) {
                local.push(spec.id);
            }
        }
        if let Some(auth) = &cfg.zenoh.auth {
            // The other hosts' access control would drop this host's poses of any other.
            for &id in &local {
                let name = &cfg.topology.get(id).name;
                if auth.publisher_of(name) != Some(auth.user.as_str()) {
                    return Err(bad(format!(
                        "--rover {name:?}: [zenoh.auth.members] does not let this host's user {:?} publish it (its publisher: {})",
                        auth.user,
                        auth.publisher_of(name).unwrap_or("none")
                    )));
                }
            }
        }
        validate::writable_out_dir(&cfg.run.out)?;
        Ok(Self { cfg, local })
    }

    pub fn run(self) -> Result<(), Failure> {
        let cfg = &self.cfg;
        validate::remove_stale_records(&cfg.run.out, cfg)?;
        let shutdown = install_signals()?;
        let period = Duration::from_secs_f64(cfg.control.period_s / cfg.simulator.time_scale);
        let time = TimeBase::aligned(period, START_LEAD);
        let net = NetBoard::open(cfg, &self.local, time)
            .map_err(runtime("cannot join the convoy's network"))?;
        let report = daemon::run_hosted(cfg, &self.local, time.start, &net, Arc::clone(&shutdown))
            .map_err(runtime("the run failed"))?;
        // The common start in Unix time: what another host's, or a test's, instants are
        // put on this host's records' time with.
        let mut text = format!(
            "{:.1} s simulated; records in {}\nschedule started at unix {} ns\n",
            report.sim_seconds,
            report.out_dir.join("records").display(),
            time.start_unix_ns
        );
        if !report.rows.is_empty() {
            text.push_str(&record::summary_table(&report.rows));
        }
        text.push_str(&net.report().table());
        emit(&text);
        Ok(())
    }
}
