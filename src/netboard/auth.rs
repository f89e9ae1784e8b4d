//! `[zenoh.auth]` as Zenoh config: user/password authentication (`auth_usrpwd`) of every
//! connection a host accepts, and access control rules that let each member put only its
//! own rovers' poses and liveliness tokens under the convoy's keys (default deny).
//!
//! Zenoh knows a peer's user only on the connections it accepted (the opener presents
//! its credentials; the acceptor checks them against its dictionary). So the rules give
//! every connection the right to declare subscriptions (to ask for poses) and put nothing,
//! and give a user the right to put on its own rovers' keys: a pose reaches a follower's
//! host only over a connection that host accepted from the pose's member. Hence the
//! deployment rule: the host of a leader connects to the host of its follower.
use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Value};

use super::intake::pose_key;
use super::{alive_key, NetError};
use crate::config::zenoh::ZenohAuth;

/// Reads Zenoh's dictionary (`user:password` a line, as Zenoh parses it) into users and
/// passwords. Errors name the key, the file and the line, never a password.
pub fn read_dictionary(path: &Path) -> Result<BTreeMap<String, String>, NetError> {
    let shown = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| {
        NetError::Auth(format!(
            "zenoh.auth.dictionary = \"{shown}\": cannot read the file: {e}"
        ))
    })?;
    let mut users = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let entry = line
            .split_once(':')
            .map(|(u, p)| (u.trim(), p.trim()))
            .filter(|(u, p)| !u.is_empty() && !p.is_empty());
        let Some((user, password)) = entry else {
            return Err(NetError::Auth(format!(
                "zenoh.auth.dictionary = \"{shown}\": line {} is not `user:password` with both non-empty",
                i + 1
            )));
        };
        users.insert(user.to_string(), password.to_string());
    }
    Ok(users)
}

/// The Zenoh settings of `[zenoh.auth]`: (key, JSON value). The first carries the password:
/// it must never be shown (see [`SECRET_KEY`]).
pub fn settings(convoy: &str, auth: &ZenohAuth) -> Result<Vec<(&'static str, String)>, NetError> {
    let users = read_dictionary(&auth.dictionary)?;
    let shown = auth.dictionary.display();
    let password = users.get(&auth.user).ok_or_else(|| {
        NetError::Auth(format!(
            "zenoh.auth.user = {:?}: no entry for it in {shown}",
            auth.user
        ))
    })?;
    if let Some(u) = auth.members.keys().find(|u| !users.contains_key(*u)) {
        return Err(NetError::Auth(format!(
            "zenoh.auth.members.{u}: no entry for {u:?} in {shown}: it could never connect"
        )));
    }
    let usrpwd = json!({
        "user": auth.user,
        "password": password,
        "dictionary_file": auth.dictionary.display().to_string(),
    });
    Ok(vec![
        (SECRET_KEY, usrpwd.to_string()),
        ("access_control", acl(convoy, auth).to_string()),
        // Gossip would have peers connect to the peers they hear of, in either direction;
        // only the configured connections (leader's host to follower's host) are wanted.
        ("scouting/gossip/enabled", "false".into()),
    ])
}

/// The key whose value holds the password.
pub const SECRET_KEY: &str = "transport/auth/usrpwd";

/// The access control rules: default deny; any connection may subscribe (so a leader's
/// host sends its poses where they are asked for) and this host may send anything of the
/// convoy; a member may put only its own rovers' poses and tokens.
fn acl(convoy: &str, auth: &ZenohAuth) -> Value {
    let everything = format!("convoy/{convoy}/**");
    let mut rules = vec![
        json!({
            "id": "ask",
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [everything],
        }),
        json!({
            "id": "send",
            "messages": ["put", "liveliness_token", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [everything],
        }),
    ];
    // Every connection is TCP (the only link built in): this subject matches them all.
    let mut subjects = vec![json!({"id": "any", "link_protocols": ["tcp"]})];
    let mut policies = vec![json!({"rules": ["ask", "send"], "subjects": ["any"]})];
    for (user, rovers) in &auth.members {
        if rovers.is_empty() {
            continue;
        }
        let keys: Vec<String> = rovers
            .iter()
            .flat_map(|r| [pose_key(convoy, r), alive_key(convoy, r)])
            .collect();
        let (rule, subject) = (format!("publish-{user}"), format!("user-{user}"));
        rules.push(json!({
            "id": rule,
            "messages": ["put", "liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": keys,
        }));
        subjects.push(json!({"id": subject, "usernames": [user]}));
        policies.push(json!({"rules": [rule], "subjects": [subject]}));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn auth(dictionary: &Path) -> ZenohAuth {
        ZenohAuth {
            dictionary: dictionary.to_path_buf(),
            user: "host1".into(),
            members: [
                ("host0".to_string(), vec!["Leader".to_string()]),
                ("host1".to_string(), vec!["Rover".to_string()]),
            ]
            .into(),
        }
    }

    #[test]
    fn the_rules_give_each_member_its_own_keys_and_errors_hide_the_password() {
        let dir = tempfile::tempdir().unwrap();
        let dict = dir.path().join("members");
        std::fs::write(&dict, "host0: s3cret-zero\n\nhost1:s3cret-one\n").unwrap();
        let s = settings("c", &auth(&dict)).unwrap();
        assert_eq!(s[0].0, SECRET_KEY);
        assert!(s[0].1.contains("s3cret-one"));
        let acl: Value = serde_json::from_str(&s[1].1).unwrap();
        assert_eq!(acl["default_permission"], "deny");
        let rule = |id: &str| {
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .cloned()
                .unwrap()
        };
        assert_eq!(
            rule("publish-host0")["key_exprs"],
            json!(["convoy/c/pose/Leader", "convoy/c/alive/Leader"])
        );
        assert_eq!(rule("publish-host1")["flows"], json!(["ingress"]));
        assert!(!rule("ask")["messages"].to_string().contains("put"));
        // Zenoh itself accepts the rules.
        let mut c = zenoh::Config::default();
        for (k, v) in &s {
            c.insert_json5(k, v).unwrap();
        }

        std::fs::write(&dict, "host0:a\nhost1\n").unwrap();
        let e = settings("c", &auth(&dict)).unwrap_err().to_string();
        assert!(e.contains("line 2 is not `user:password`"), "{e}");
        std::fs::write(&dict, "host0:s3cret-zero\n").unwrap();
        let e = settings("c", &auth(&dict)).unwrap_err().to_string();
        assert!(e.contains("zenoh.auth.user = \"host1\": no entry"), "{e}");
        assert!(!e.contains("s3cret"), "{e}");
        std::fs::write(&dict, "host1:s3cret-one\n").unwrap();
        let e = settings("c", &auth(&dict)).unwrap_err().to_string();
        assert!(e.contains("zenoh.auth.members.host0: no entry"), "{e}");
        let e = settings("c", &auth(&dir.path().join("absent")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("zenoh.auth.dictionary = \""), "{e}");
        assert!(e.contains("cannot read the file"), "{e}");
    }
}
