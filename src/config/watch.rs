//! The `[watch]` section: rovers in the simulator that the daemon does not drive (the
//! config's `[[intruder]]`s, a rover a human drives with `convoy drive`) but whose poses it
//! polls, so that every follower's safety filter keeps clear of them.
use serde::Deserialize;

use super::check::{at_most, positive};
use super::scene::Scene;
use super::topology::{rover_name_ok, Topology};
use super::Invalid;

/// `[watch]` as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWatch {
    pub rovers: Option<Vec<String>>,
    pub intruders: Option<bool>,
    pub forget_after_ms: Option<f64>,
}

/// Who the daemon watches, and how long it trusts a pose it can no longer refresh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WatchConfig {
    /// Every watched rover by name: the config's intruders first (unless
    /// `intruders = false`), then `rovers`, each once.
    pub names: Vec<String>,
    /// A watched rover whose GPS has not answered for this long (simulated seconds) is
    /// no longer avoided: a rover that went away is not a wall forever, and a tick or two
    /// without a fix does not make it vanish.
    pub forget_after_s: f64,
}

/// 2 s: twenty ticks of the default period, and about a rover length at the intruders'
/// usual 3 u/s, so a missed fix or two changes nothing.
pub const DEFAULT_FORGET_AFTER_MS: f64 = 2000.0;
/// Each watched rover has a thread and a socket of its own: past this a list is a mistake.
pub const MAX_WATCHED: usize = 64;

pub(super) fn watch(
    raw: Option<RawWatch>,
    topology: &Topology,
    scene: &Scene,
) -> Result<WatchConfig, Invalid> {
    let r = raw.unwrap_or_default();
    let forget_ms = positive(
        "watch.forget_after_ms",
        r.forget_after_ms,
        DEFAULT_FORGET_AFTER_MS,
    )?;
    let forget_ms = at_most("watch.forget_after_ms", forget_ms, 600_000.0, " (ms)")?;
    let mut names: Vec<String> = if r.intruders.unwrap_or(true) {
        scene.intruders.iter().map(|i| i.name.clone()).collect()
    } else {
        Vec::new()
    };
    let listed = r.rovers.unwrap_or_default();
    for (i, name) in listed.iter().enumerate() {
        let key = format!("watch.rovers[{i}]");
        if !rover_name_ok(name) {
            return Err(Invalid::new(
                key,
                format!("{name:?}"),
                "must be 1-64 ASCII letters, digits, '_' or '-', and not \"World\"",
            ));
        }
        if topology.by_name(name).is_some() {
            return Err(Invalid::new(
                key,
                format!("{name:?}"),
                "is a rover of this convoy (the daemon drives it, or will when it joins): \
                 watch only rovers it does not drive",
            ));
        }
        if listed[..i].contains(name) {
            return Err(Invalid::new(key, format!("{name:?}"), "is listed twice"));
        }
        // An intruder named here as well is watched once.
        if !names.contains(name) {
            names.push(name.clone());
        }
    }
    if names.len() > MAX_WATCHED {
        return Err(Invalid::new(
            "watch.rovers",
            names.len(),
            format!("watched rovers (intruders included): at most {MAX_WATCHED}"),
        ));
    }
    Ok(WatchConfig {
        names,
        forget_after_s: forget_ms / 1000.0,
    })
}

#[cfg(test)]
mod tests {
    use crate::config::parse;

    const INTRUDER: &str = "[[intruder]]\nname = \"Crosser\"\nx = 30\nz = 0\n";

    #[test]
    fn intruders_are_watched_by_default_and_rovers_are_added() {
        let cfg = parse("", "t.toml").unwrap();
        assert!(cfg.watch.names.is_empty());
        assert_eq!(cfg.watch.forget_after_s, 2.0);
        let cfg = parse(
            &format!(
                "{INTRUDER}[watch]\nrovers = [\"Human\", \"Crosser\"]\nforget_after_ms = 500\n"
            ),
            "t.toml",
        )
        .unwrap();
        assert_eq!(cfg.watch.names, ["Crosser", "Human"]);
        assert_eq!(cfg.watch.forget_after_s, 0.5);
        let off = parse(&format!("{INTRUDER}[watch]\nintruders = false\n"), "t.toml").unwrap();
        assert!(off.watch.names.is_empty());
    }

    #[test]
    fn bad_values_name_the_key_and_value() {
        let err = |text: &str| parse(text, "t.toml").unwrap_err().to_string();
        assert_eq!(
            err("[watch]\nrovers = [\"Rover\"]\n"),
            "t.toml: watch.rovers[0] = \"Rover\": is a rover of this convoy (the daemon drives it, \
             or will when it joins): watch only rovers it does not drive"
        );
        assert_eq!(
            err("[watch]\nrovers = [\"H\", \"H\"]\n"),
            "t.toml: watch.rovers[1] = \"H\": is listed twice"
        );
        assert!(err("[watch]\nrovers = [\"a,b\"]\n")
            .starts_with("t.toml: watch.rovers[0] = \"a,b\": must be 1-64"));
        assert!(
            err("[watch]\nforget_after_ms = 0\n").starts_with("t.toml: watch.forget_after_ms = 0")
        );
        assert!(err("[watch]\nforget_after_ms = nan\n").contains("watch.forget_after_ms"));
        assert!(err("[watch]\nforget = 3\n").contains("forget"));
    }
}
