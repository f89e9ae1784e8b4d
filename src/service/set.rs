//! `convoy ctl set NAME KEY=VALUE...`: new gains or band for a running convoy, validated
//! exactly as the config file validates them (the pairs are written into the convoy's
//! config table and the whole table is parsed again), so a value refused in the file is
//! refused here with the same message.
use crate::config::{self, Config};

/// What `set` may change while a convoy runs, besides the running law's gains.
const BAND_KEYS: [&str; 2] = ["band.too_close", "band.too_far"];

/// Why a `set` was refused; each names the key and the value.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    #[error("nothing to set: give KEY=VALUE pairs such as band.too_far=16 or control.predictive.k_e=0.6")]
    Empty,
    #[error("{0:?}: not KEY=VALUE (such as band.too_far=16)")]
    NotAPair(String),
    #[error("{key} = {value}: not a number or another TOML value ({cause})")]
    NotAValue {
        key: String,
        value: String,
        cause: String,
    },
    #[error("{key} = {value}: {why}")]
    NotLive {
        key: String,
        value: String,
        why: String,
    },
    #[error(transparent)]
    Config(#[from] config::ConfigError),
}

/// One `KEY=VALUE` with the key spelled out in full (`k_e` is the running law's
/// `control.LAW.k_e`; `too_far` is `band.too_far`).
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    pub key: String,
    pub value: toml::Value,
    /// As the user wrote it, for messages.
    pub text: String,
}

/// Splits and resolves the pairs; `law` is the running law's name.
pub fn pairs(args: &[String], law: &str) -> Result<Vec<Pair>, SetError> {
    if args.is_empty() {
        return Err(SetError::Empty);
    }
    args.iter()
        .map(|a| {
            let (k, v) = a
                .split_once('=')
                .filter(|(k, v)| !k.trim().is_empty() && !v.trim().is_empty())
                .ok_or_else(|| SetError::NotAPair(a.clone()))?;
            let (k, v) = (k.trim(), v.trim());
            let key = if k.contains('.') {
                k.to_string()
            } else if k == "too_close" || k == "too_far" {
                format!("band.{k}")
            } else if k == "period_ms" {
                format!("control.{k}")
            } else {
                format!("control.{law}.{k}")
            };
            // A TOML value as the file would hold it: `16`, `0.6`, `inf`, `"x"`.
            let value = format!("v = {v}")
                .parse::<toml::Table>()
                .ok()
                .and_then(|mut t| t.remove("v"))
                .ok_or_else(|| SetError::NotAValue {
                    key: key.clone(),
                    value: v.to_string(),
                    cause: "write it as in the config file".to_string(),
                })?;
            Ok(Pair {
                key,
                value,
                text: v.to_string(),
            })
        })
        .collect()
}

/// The running config's table with `pairs` applied, validated as a file named `shown`,
/// and the validated config. Only the band and the running law's gains may change: the
/// period (the schedule), the law itself and every other key take a stop and a start.
pub fn apply(
    table: &toml::Table,
    running: &Config,
    pairs: &[Pair],
    shown: &str,
) -> Result<(toml::Table, Config), SetError> {
    let law = running.control.law.name();
    let gains = format!("control.{law}.");
    let mut next = table.clone();
    for p in pairs {
        let not_live = |why: String| SetError::NotLive {
            key: p.key.clone(),
            value: p.text.clone(),
            why,
        };
        if p.key == "control.period_ms" {
            return Err(not_live(
                "the period cannot change while the convoy runs (its schedule is fixed at start): stop it and start it with the new period".to_string(),
            ));
        }
        let other = if law == "seed" { "predictive" } else { "seed" };
        if p.key.starts_with(&format!("control.{other}.")) {
            return Err(not_live(format!(
                "the convoy runs the {law} law: its gains are {gains}*"
            )));
        }
        if !BAND_KEYS.contains(&p.key.as_str()) && !p.key.starts_with(&gains) {
            return Err(not_live(format!(
                "not a key set can change: {} or {gains}KEY (the running law's gains)",
                BAND_KEYS.join(", ")
            )));
        }
        let path: Vec<&str> = p.key.split('.').collect();
        insert(&mut next, &path, p.value.clone()).map_err(not_live)?;
    }
    let text = toml::to_string(&next).map_err(|e| SetError::NotLive {
        key: pairs.first().map(|p| p.key.clone()).unwrap_or_default(),
        value: pairs.first().map(|p| p.text.clone()).unwrap_or_default(),
        why: format!("cannot write the table: {e}"),
    })?;
    let cfg = config::parse(&text, shown)?;
    Ok((next, cfg))
}

/// Puts `value` at the dotted `path`, making the tables on the way.
fn insert(table: &mut toml::Table, path: &[&str], value: toml::Value) -> Result<(), String> {
    match path {
        [] => Err("an empty key".to_string()),
        [last] => {
            table.insert((*last).to_string(), value);
            Ok(())
        }
        [first, rest @ ..] => {
            let entry = table
                .entry((*first).to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match entry {
                toml::Value::Table(t) => insert(t, rest, value),
                _ => Err(format!("{first} is not a table in the config")),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> (toml::Table, Config) {
        let text = "[band]\ntoo_close = 12.0\ntoo_far = 15.0\n[control.predictive]\nk_e = 0.5\n";
        (text.parse().unwrap(), config::parse(text, "yard").unwrap())
    }

    fn set(args: &[&str]) -> Result<Config, String> {
        let (t, c) = base();
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        let p = pairs(&args, c.control.law.name()).map_err(|e| e.to_string())?;
        apply(&t, &c, &p, "yard")
            .map(|(_, c)| c)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn gains_and_band_are_applied_by_full_or_short_key() {
        let c = set(&["band.too_far=16", "too_close=11.5", "k_v=0.9"]).unwrap();
        assert_eq!((c.band.too_close, c.band.too_far), (11.5, 16.0));
        let crate::control::LawConfig::Predictive(g) = c.control.law else {
            panic!("law changed");
        };
        assert_eq!((g.k_e, g.k_v), (0.5, 0.9));
    }

    #[test]
    fn refusals_name_the_key_and_value_as_the_config_does() {
        for (args, says) in [
            (
                &["band.too_close=16"][..],
                "yard: band.too_close = 16: must be less than band.too_far (15)",
            ),
            (
                &["control.predictive.k_e=inf"],
                "yard: control.predictive.k_e = inf: must be",
            ),
            (&["band.too_far=-3"], "yard: band.too_far = -3: must be"),
            (&["k_nope=1"], "control.predictive.k_nope: unknown key"),
            (
                &["period_ms=50"],
                "control.period_ms = 50: the period cannot change while the convoy runs",
            ),
            (
                &["control.seed.k_p=1"],
                "control.seed.k_p = 1: the convoy runs the predictive law",
            ),
            (
                &["simulator.time_scale=2"],
                "simulator.time_scale = 2: not a key set can change",
            ),
            (&["k_e"], "\"k_e\": not KEY=VALUE"),
            (
                &["k_e=1.2.3"],
                "control.predictive.k_e = 1.2.3: not a number",
            ),
            (&[], "nothing to set"),
        ] {
            let e = set(args).unwrap_err();
            assert!(e.contains(says), "{args:?}: {e}");
        }
    }
}
