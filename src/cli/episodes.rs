//! `convoy eval`, `convoy tune` and `convoy bench episodes`: in-process episodes, no sockets.
use std::path::PathBuf;
use std::time::Duration;

use clap::ValueEnum;

use super::args::{EvalArgs, MethodArg, TuneArgs};
use super::{bad, emit, print_out, runtime, validate, Failure};
use crate::config::{self, Config, Scenario};
use crate::tune::{self, search, TuneReport};

/// Longest wall time of one benchmark measurement, s (a day).
pub const MAX_BENCH_S: f64 = 86_400.0;
/// Most evaluations of one tuning run (each is every seed and scenario of the workload).
const MAX_BUDGET: usize = 1_000_000;

/// `convoy eval`, validated.
pub struct EvalJob {
    /// In the world the episodes run in (`--perturb` applied).
    cfg: Config,
    seeds: (u64, u64),
    leader_spread: f64,
    json: bool,
    /// `--join-leave`: the script the episodes run instead.
    join_leave: Option<Vec<(f64, tune::maneuvers::Step)>>,
}

impl EvalJob {
    pub fn new(a: EvalArgs) -> Result<Self, Failure> {
        let mut cfg = validate::load(&a.config)?;
        if let Some(name) = &a.scenario {
            cfg.scenario = Some(validate::scenario(name, &a.config)?);
        }
        if let Some(n) = a.followers {
            validate::chain_of(&mut cfg, n, None)?;
        }
        if let Some(d) = a.duration {
            let d = validate::positive("--duration", d, config::MAX_DURATION_S, " s")?;
            cfg.run.duration_s = Some(d);
        }
        if a.perturb {
            cfg = tune::perturb::perturbed(&cfg);
        }
        let leader_spread = a.leader_spread.unwrap_or(0.0);
        // Written as containment so that NaN fails.
        if !(0.0..1.0).contains(&leader_spread) {
            return Err(bad(format!(
                "--leader-spread {leader_spread}: must be at least 0 and less than 1 (a fraction of each fitted [leader] value)"
            )));
        }
        let join_leave = a
            .join_leave
            .then(|| {
                tune::maneuvers::script(&cfg)
                    .map_err(|e| bad(format!("{}: {e}", a.config.display())))
            })
            .transpose()?;
        Ok(Self {
            cfg,
            seeds: a.seeds,
            leader_spread,
            json: a.json,
            join_leave,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        if let Some(script) = &self.join_leave {
            let results = tune::maneuvers::evaluate(&self.cfg, self.seeds, script);
            let s = tune::maneuvers::summarize(&self.cfg, self.seeds, script, results);
            return print_out(self.json, &s, || tune::maneuvers::table(&s));
        }
        let results = tune::eval::evaluate(&self.cfg, self.seeds, self.leader_spread);
        let e = tune::eval::summarize(&self.cfg, self.seeds, &results, self.leader_spread);
        print_out(self.json, &e, || tune::eval::table(&e))
    }
}

/// `convoy tune`, validated.
pub struct TuneJob {
    args: TuneArgs,
    cfg: Config,
    drives: Vec<Option<Scenario>>,
}

impl TuneJob {
    pub fn new(args: TuneArgs) -> Result<Self, Failure> {
        let mut cfg = validate::load(&args.config)?;
        if let Some(n) = args.followers {
            validate::chain_of(&mut cfg, n, None)?;
        }
        if cfg.run.duration_s.is_none() {
            cfg.run.duration_s = Some(60.0);
        }
        let mut drives = vec![None];
        for name in args
            .scenarios
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty() && *n != "none")
        {
            drives.push(Some(validate::scenario(name, &args.config)?));
        }
        if !(1..=MAX_BUDGET).contains(&args.budget) {
            return Err(bad(format!(
                "--budget {}: must be from 1 to {MAX_BUDGET}",
                args.budget
            )));
        }
        Ok(Self { args, cfg, drives })
    }

    pub fn run(self) -> Result<(), Failure> {
        let a = &self.args;
        let method = match a.method {
            MethodArg::Random => search::Method::Random,
            MethodArg::Grid => search::Method::Grid,
            MethodArg::Cmaes => search::Method::Cmaes,
        };
        let workload = search::Workload {
            seeds: a.seeds,
            drives: self.drives.clone(),
            perturb: a.perturb,
        };
        let r = search::tune(&self.cfg, method, a.budget, a.seed, &workload, !a.quiet);
        let held = search::Workload {
            seeds: a.holdout,
            ..workload.clone()
        };
        let report = TuneReport {
            method: r.method,
            trials: r.trials,
            seeds: a.seeds,
            drives: workload.drives.len(),
            start: r.start,
            best: r.best.score,
            holdout: a.holdout,
            holdout_start: search::score(&search::episodes(
                &self.cfg,
                &self.cfg.control.law,
                &held,
            )),
            holdout_best: search::score(&search::episodes(&self.cfg, &r.law, &held)),
        };
        emit(&report.to_string());
        let text = search::snippet(&r.law, &format!("{}\n{report}", rerun_command(a)));
        match &a.out {
            Some(path) => std::fs::write(path, &text)
                .map_err(runtime(format!("cannot write {}", path.display())))?,
            None => emit(&text),
        }
        Ok(())
    }
}

/// Quotes `s` for a POSIX shell when it holds anything but plain path characters.
fn shell_word(s: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./,:=+@%".contains(c);
    if !s.is_empty() && s.chars().all(plain) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// The command line that repeats this search, as the snippet's first line: every flag
/// that changes the result, spelt as the CLI accepts it (`--method cmaes`, not `Cmaes`).
pub fn rerun_command(a: &TuneArgs) -> String {
    let method = a
        .method
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let mut words = vec![
        "convoy".to_string(),
        "tune".into(),
        shell_word(&a.config.display().to_string()),
        "--method".into(),
        method,
        "--budget".into(),
        a.budget.to_string(),
        "--seeds".into(),
        format!("{}..{}", a.seeds.0, a.seeds.1),
        "--holdout".into(),
        format!("{}..{}", a.holdout.0, a.holdout.1),
        "--scenarios".into(),
        shell_word(if a.scenarios.trim().is_empty() {
            "none"
        } else {
            &a.scenarios
        }),
        "--seed".into(),
        a.seed.to_string(),
    ];
    if let Some(n) = a.followers {
        words.extend(["--followers".into(), n.to_string()]);
    }
    if a.perturb {
        words.push("--perturb".into());
    }
    words.join(" ")
}

/// `convoy bench episodes`, validated.
pub struct BenchEpisodesJob {
    cfgs: Vec<Config>,
    wall: Duration,
    json: bool,
}

impl BenchEpisodesJob {
    pub fn new(config: Option<PathBuf>, seconds: f64, json: bool) -> Result<Self, Failure> {
        // Without a config: the built-in pair with the shipped law, then the seed law.
        let cfgs = match config {
            Some(p) => vec![validate::load(&p)?],
            None => {
                use crate::control::{LawConfig, PredictiveGains, SeedGains};
                vec![
                    config::pair(LawConfig::Predictive(PredictiveGains::default())),
                    config::pair(LawConfig::Seed(SeedGains::default())),
                ]
            }
        };
        let seconds = validate::positive("--seconds", seconds, MAX_BENCH_S, " s")?;
        Ok(Self {
            cfgs,
            wall: Duration::from_secs_f64(seconds),
            json,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        let rows: Vec<_> = self
            .cfgs
            .iter()
            .flat_map(|c| tune::bench::bench_episodes(c, self.wall))
            .collect();
        print_out(self.json, &rows, || tune::bench::table(&rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::args::{Cli, Command};
    use clap::Parser;

    fn tune_args(line: &str) -> TuneArgs {
        match Cli::try_parse_from(line.split_whitespace()).map(|c| c.command) {
            Ok(Command::Tune(a)) => a,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn the_rerun_command_parses_back_to_the_same_search() {
        for line in [
            "convoy tune config/pair.toml",
            "convoy tune x.toml --method grid --budget 9 --seeds 3..5 --holdout 7..8 --scenarios none --seed 4 --followers 3 --perturb",
        ] {
            let a = tune_args(line);
            let again = rerun_command(&a);
            assert!(!again.contains("Cmaes"), "{again}");
            let b = tune_args(&again);
            assert_eq!(
                (a.config, a.method, a.budget, a.seeds, a.holdout, a.scenarios, a.seed, a.followers, a.perturb),
                (b.config, b.method, b.budget, b.seeds, b.holdout, b.scenarios, b.seed, b.followers, b.perturb),
                "{again}"
            );
        }
    }

    #[test]
    fn odd_paths_are_quoted_for_the_shell() {
        assert_eq!(shell_word("config/pair.toml"), "config/pair.toml");
        assert_eq!(shell_word("my dir/it's.toml"), r"'my dir/it'\''s.toml'");
    }
}
