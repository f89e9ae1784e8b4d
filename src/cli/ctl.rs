//! `convoy ctl`: one request to a running `convoy serve`, its answer printed. A refused
//! request (4xx) exits 2 with the daemon's message; a daemon that cannot be reached (or
//! fails, 5xx) exits 1.
use std::net::SocketAddr;

use serde_json::{json, Value};

use super::args::{CtlArgs, CtlCommand};
use super::{bad, emit, Failure};
use crate::service::client::{self, Endpoint};
use crate::service::{self, ConvoyInfo};

pub fn run(a: CtlArgs) -> Result<(), Failure> {
    let endpoint = match &a.tcp {
        Some(t) => {
            let addr: SocketAddr = t.parse().map_err(|_| {
                bad(format!(
                    "--tcp {t:?}: not an address such as 127.0.0.1:7400"
                ))
            })?;
            let file = a
                .token_file
                .clone()
                .unwrap_or_else(service::default_token_file);
            Endpoint::tcp(addr, &file).map_err(|e| Failure::Runtime(e.into()))?
        }
        None => Endpoint::Unix(a.socket.clone().unwrap_or_else(service::default_socket)),
    };
    let ask = |method: &str, path: &str, body: Option<Value>| -> Result<Value, Failure> {
        let answer = client::call(&endpoint, method, path, body.as_ref())
            .map_err(|e| Failure::Runtime(e.into()))?;
        let message = || {
            answer.body["error"]
                .as_str()
                .map_or_else(|| answer.body.to_string(), str::to_string)
        };
        match answer.status {
            200..=299 => Ok(answer.body),
            400..=499 => Err(bad(message())),
            s => Err(Failure::Runtime(anyhow::anyhow!(
                "the daemon failed ({s}): {}",
                message()
            ))),
        }
    };
    match a.what {
        CtlCommand::List { json } => {
            let body = ask("GET", "/convoys", None)?;
            if json {
                return print_json(&body);
            }
            let list: Vec<ConvoyInfo> = from(&body["convoys"])?;
            emit(&list_table(&list));
        }
        CtlCommand::Start { config, name } => {
            // The daemon reads the file: name it as the daemon will find it.
            let config = std::path::absolute(&config)
                .map_err(|e| bad(format!("{}: {e}", config.display())))?;
            let body = ask(
                "POST",
                "/convoys",
                Some(json!({ "config": config, "name": name })),
            )?;
            let info: ConvoyInfo = from(&body)?;
            emit(&format!(
                "started {} ({} followers, {} law), records in {}\n",
                info.name,
                info.followers,
                info.law,
                info.out.display()
            ));
        }
        CtlCommand::Stop { name } => {
            let body = ask("DELETE", &format!("/convoys/{}", segment(&name)?), None)?;
            let secs = body["sim_seconds"]
                .as_f64()
                .map_or(String::new(), |s| format!(" after {s:.1} s simulated"));
            emit(&format!(
                "stopped {name}{secs}\n{}",
                stopped_table(&body["followers"])
            ));
        }
        CtlCommand::Status { name, json, watch } => {
            let path = format!("/convoys/{}", segment(&name)?);
            if watch {
                return super::watch::run(|| ask("GET", &path, None), status_text, status_line);
            }
            let body = ask("GET", &path, None)?;
            if json {
                return print_json(&body);
            }
            emit(&status_text(&body));
        }
        CtlCommand::Set { name, pairs } => {
            let path = format!("/convoys/{}/set", segment(&name)?);
            let body = ask("POST", &path, Some(json!({ "set": pairs })))?;
            let set: Vec<String> = body["set"]
                .as_object()
                .map(|m| {
                    m.iter()
                        .map(|(k, v)| format!("{k} = {}", v.as_str().unwrap_or("?")))
                        .collect()
                })
                .unwrap_or_default();
            emit(&format!(
                "{name}: {} (taken at the next tick)\n",
                set.join(", ")
            ));
        }
        CtlCommand::Estop { name } => {
            let body = ask("POST", "/estop", Some(json!({ "convoy": name })))?;
            emit(&format!("e-stop latched: {}\n", names(&body)));
        }
        CtlCommand::Release { name } => {
            let body = ask("POST", "/release", Some(json!({ "convoy": name })))?;
            emit(&format!("released: {}\n", names(&body)));
        }
        CtlCommand::Join { name, rover, after } => {
            let path = format!("/convoys/{}/join", segment(&name)?);
            let body = ask(
                "POST",
                &path,
                Some(json!({ "rover": rover, "after": after })),
            )?;
            let relinked = body["relinked"].as_str().map_or(String::new(), |r| {
                format!("; {r} makes room, then follows {rover}")
            });
            emit(&format!(
                "{rover} joins {name} behind {}, closing the gap{relinked}\n",
                body["leader"].as_str().unwrap_or("?")
            ));
        }
        CtlCommand::Leave { name, rover } => {
            let path = format!("/convoys/{}/leave", segment(&name)?);
            let body = ask("POST", &path, Some(json!({ "rover": rover })))?;
            let relinked = body["relinked"].as_str().map_or(String::new(), |r| {
                format!(
                    "; {r} now follows {}",
                    body["leader"].as_str().unwrap_or("?")
                )
            });
            emit(&format!(
                "{rover} leaves {name}: pulling out, then STOP{relinked}\n"
            ));
        }
    }
    Ok(())
}

/// A convoy name as a URL segment: checked here so that a typo gets the same message as
/// the daemon would give, and nothing needs escaping.
fn segment(name: &str) -> Result<&str, Failure> {
    if service::valid_name(name) {
        Ok(name)
    } else {
        Err(bad(format!(
            "bad convoy name {name:?}: use 1 to 64 letters, digits, '-' or '_'"
        )))
    }
}

fn from<T: serde::de::DeserializeOwned>(v: &Value) -> Result<T, Failure> {
    serde_json::from_value(v.clone()).map_err(|e| {
        Failure::Runtime(anyhow::anyhow!(
            "the daemon's answer is not what ctl expects: {e}"
        ))
    })
}

fn print_json(v: &Value) -> Result<(), Failure> {
    super::print_out(true, v, String::new)
}

fn names(body: &Value) -> String {
    let list: Vec<&str> = body["convoys"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if list.is_empty() {
        "(no convoy)".to_string()
    } else {
        list.join(", ")
    }
}

fn list_table(list: &[ConvoyInfo]) -> String {
    if list.is_empty() {
        return "no convoys\n".to_string();
    }
    let mut t = format!(
        "{:<16} {:<10} {:<6} {:>9}  {:<10} config\n",
        "name", "state", "estop", "followers", "law"
    );
    for c in list {
        t.push_str(&format!(
            "{:<16} {:<10} {:<6} {:>9}  {:<10} {}\n",
            c.name,
            c.state,
            if c.estop { "ON" } else { "off" },
            c.followers,
            c.law,
            c.config.display()
        ));
    }
    t
}

/// The summary rows of a stopped convoy (a figure with no value, NaN, comes as null).
fn stopped_table(rows: &Value) -> String {
    let mut t = format!(
        "{:<12} {:<12} {:>8} {:>12} {:>9} {:>9}\n",
        "rover", "leader", "in band", "min distance", "contacts", "commands"
    );
    let num = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.2}"));
    for r in rows.as_array().into_iter().flatten() {
        t.push_str(&format!(
            "{:<12} {:<12} {:>7}% {:>12} {:>9} {:>9}\n",
            r["rover"].as_str().unwrap_or("?"),
            r["leader"].as_str().unwrap_or("?"),
            num(&r["in_band_pct"]),
            num(&r["min_distance"]),
            r["contacts"].to_string(),
            r["commands"].to_string(),
        ));
    }
    t
}

/// A follower's role as `status` reads it (`making_room` is "making room").
fn role_text(role: &str) -> String {
    match role {
        "joining" => "joining (gap)".to_string(),
        "relinked" => "re-linked".to_string(),
        other => other.replace('_', " "),
    }
}

/// The followers of a `status` answer with their figures, in the lineup's order (the
/// topology's, joiners where they were listed, those that left marked so); the rovers no
/// one drives yet (standby) apart.
fn followers_of(body: &Value) -> (Vec<(&Value, &str)>, Vec<&str>) {
    let figures: Vec<&Value> = body["live"]["followers"]
        .as_array()
        .into_iter()
        .flatten()
        .collect();
    let Some(lineup) = body["lineup"].as_array() else {
        // A daemon without `lineup`: its followers as listed.
        let fs = figures
            .into_iter()
            .map(|f| (f, f["role"].as_str().unwrap_or("following")))
            .collect();
        return (fs, Vec::new());
    };
    let mut shown = Vec::new();
    let mut standby = Vec::new();
    for r in lineup {
        let (name, role) = (
            r["rover"].as_str().unwrap_or("?"),
            r["role"].as_str().unwrap_or("?"),
        );
        match role {
            "leader" => {}
            "standby" => standby.push(name),
            _ => {
                if let Some(f) = figures.iter().find(|f| f["rover"].as_str() == Some(name)) {
                    shown.push((*f, role));
                }
            }
        }
    }
    (shown, standby)
}

/// One line of `status --watch` away from a terminal: the time, the state and each
/// follower's distance and band share (and its role when it is not simply following).
fn status_line(body: &Value) -> String {
    let live = &body["live"];
    let mut t = format!(
        "{} {} estop={} t={:.1}s",
        body["name"].as_str().unwrap_or("?"),
        body["state"].as_str().unwrap_or("?"),
        if body["estop"].as_bool() == Some(true) {
            "on"
        } else {
            "off"
        },
        live["elapsed_s"].as_f64().unwrap_or(0.0),
    );
    for (f, role) in followers_of(body).0 {
        let dist = f["distance"]
            .as_f64()
            .map_or("-".to_string(), |d| format!("{d:.2}"));
        let role = if role == "following" {
            String::new()
        } else {
            format!(", {}", role_text(role))
        };
        t.push_str(&format!(
            " {}>{}={} ({:.1}% in band{role})",
            f["rover"].as_str().unwrap_or("?"),
            f["leader"].as_str().unwrap_or("?"),
            dist,
            f["in_band_fraction"].as_f64().unwrap_or(0.0) * 100.0
        ));
    }
    t
}

fn status_text(body: &Value) -> String {
    let mut t = format!(
        "{}: {}, e-stop {}, {} law, config {}\n",
        body["name"].as_str().unwrap_or("?"),
        body["state"].as_str().unwrap_or("?"),
        if body["estop"].as_bool() == Some(true) {
            "ON (latched)"
        } else {
            "off"
        },
        body["law"].as_str().unwrap_or("?"),
        body["config"].as_str().unwrap_or("?"),
    );
    let live = &body["live"];
    if let Some(e) = live["elapsed_s"].as_f64() {
        t.push_str(&format!(
            "running {e:.1} s, period {} ms, band {}..{}\n",
            live["period_ms"], body["band"]["too_close"], body["band"]["too_far"]
        ));
    }
    if live["followers"].as_array().is_none() {
        return t;
    }
    let (followers, standby) = followers_of(body);
    t.push_str(&format!(
        "{:<12} {:<12} {:<14} {:>9} {:>8} {:>9} {:>12}\n",
        "rover", "follows", "role", "distance", "in band", "commands", "interval p99"
    ));
    for (f, role) in followers {
        let dist = f["distance"]
            .as_f64()
            .map_or("-".to_string(), |d| format!("{d:.2}"));
        t.push_str(&format!(
            "{:<12} {:<12} {:<14} {:>9} {:>7.1}% {:>9} {:>9.1} ms\n",
            f["rover"].as_str().unwrap_or("?"),
            f["leader"].as_str().unwrap_or("?"),
            role_text(role),
            dist,
            f["in_band_fraction"].as_f64().unwrap_or(0.0) * 100.0,
            f["commands"].to_string(),
            f["command_interval"]["p99_ms"].as_f64().unwrap_or(f64::NAN),
        ));
    }
    if !standby.is_empty() {
        t.push_str(&format!(
            "standby (join with `ctl join`): {}\n",
            standby.join(", ")
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn follower(rover: &str, leader: &str, role: &str) -> Value {
        json!({"rover": rover, "leader": leader, "role": role, "distance": 13.5,
               "in_band_fraction": 1.0, "commands": 10, "command_interval": {"p99_ms": 100.0}})
    }

    #[test]
    fn status_shows_who_follows_whom_in_the_lineup_s_order_and_the_standby_rovers() {
        let body = json!({
            "name": "jl", "state": "running", "estop": false, "law": "predictive",
            "config": "jl.toml", "band": {"too_close": 12.0, "too_far": 16.0},
            "lineup": [
                {"rover": "Leader", "leader": null, "role": "leader"},
                {"rover": "Rover", "leader": "Leader", "role": "following"},
                {"rover": "Follower2", "leader": "Rover", "role": "making_room"},
                {"rover": "Spare1", "leader": null, "role": "standby"},
                {"rover": "Spare2", "leader": "Rover", "role": "joining"},
            ],
            "live": {"elapsed_s": 3.0, "period_ms": 100.0, "followers": [
                follower("Spare2", "Rover", "joining"),
                follower("Rover", "Leader", "following"),
                follower("Follower2", "Rover", "making_room"),
            ]},
        });
        let t = status_text(&body);
        let rows: Vec<&str> = t.lines().skip(3).collect();
        assert!(
            rows[0].starts_with("Rover        Leader       following "),
            "{t}"
        );
        assert!(
            rows[1].starts_with("Follower2    Rover        making room "),
            "{t}"
        );
        assert!(
            rows[2].starts_with("Spare2       Rover        joining (gap) "),
            "{t}"
        );
        assert_eq!(rows[3], "standby (join with `ctl join`): Spare1", "{t}");
        assert!(t.contains("band 12.0..16.0"), "{t}");
        let line = status_line(&body);
        assert!(
            line.contains(" Rover>Leader=13.50 (100.0% in band)"),
            "{line}"
        );
        assert!(
            line.contains(" Follower2>Rover=13.50 (100.0% in band, making room)"),
            "{line}"
        );
    }
}
