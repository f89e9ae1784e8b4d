//! `[zenoh]`: how `convoy supervise` reaches the Supervisors on other hosts (mode, endpoints,
//! the convoy's key prefix, the lease that says how soon a lost peer is known, and
//! `[zenoh.auth]`: who may join and publish which rover's pose).
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use super::raw::{RawZenoh, RawZenohAuth};
use super::topology::Topology;
use super::Invalid;

/// A peer talks to every other peer directly; a client goes through the router it connects to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZenohMode {
    Peer,
    Client,
}

impl ZenohMode {
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// The validated `[zenoh]` section. Only `convoy supervise` opens a session; `convoy run`
/// never reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohConfig {
    pub mode: ZenohMode,
    /// Where this host listens for its peers: `tcp/IP:PORT` (only TCP is built in).
    pub listen: Vec<SocketAddr>,
    /// The peers (or, in client mode, the router) this host connects to.
    pub connect: Vec<SocketAddr>,
    /// The convoy's name, the second segment of every key (`convoy/<convoy>/pose/<rover>`).
    pub convoy: String,
    /// A peer that has sent nothing for this long is gone: its liveliness tokens vanish.
    /// Zenoh's default is 10 s; 500 ms lets a follower know within a second.
    pub lease: Duration,
    /// A pose stamped further than this ahead of this host's clock is rejected as from the
    /// future; within it, a pose counts as sampled when it arrived.
    pub clock_tolerance: Duration,
    /// A follower's law sees its leader's pose carried forward to now from its stamp (at
    /// its speed along its heading): a pose that crossed a network is a delay old.
    pub predict_to_now: bool,
    /// A follower whose leader's token vanished follows the next live rover ahead, its band
    /// moved out by one optimal gap per missing rover, until its own leader's token is back;
    /// off: it stops (and stays stopped until then).
    pub relink: bool,
    /// `[zenoh.auth]`; `None` (the default): no authentication, no access control.
    pub auth: Option<ZenohAuth>,
}

/// `[zenoh.auth]`: Zenoh's user/password authentication and its access control. The
/// password is not here: it is read from the dictionary when the session opens, so that it
/// is in no config dump, error or log of ours.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohAuth {
    /// Zenoh's user-password dictionary: one `user:password` a line, every member of the
    /// convoy (the users this host lets in), this host's own among them.
    pub dictionary: PathBuf,
    /// This host's user.
    pub user: String,
    /// Each member's user and the rovers whose poses (and liveliness tokens) it alone may
    /// publish; every other put under the convoy's keys is denied.
    pub members: BTreeMap<String, Vec<String>>,
}

impl ZenohAuth {
    /// The member that publishes `rover`, if any.
    pub fn publisher_of(&self, rover: &str) -> Option<&str> {
        self.members
            .iter()
            .find(|(_, rovers)| rovers.iter().any(|r| r == rover))
            .map(|(user, _)| user.as_str())
    }
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            mode: ZenohMode::Peer,
            listen: vec![SocketAddr::from(([127, 0, 0, 1], 0))],
            connect: Vec::new(),
            convoy: "convoy".into(),
            lease: Duration::from_millis(500),
            clock_tolerance: Duration::from_millis(100),
            predict_to_now: true,
            relink: false,
            auth: None,
        }
    }
}

/// `[zenoh]`; absent keys take the defaults (a peer on loopback, a free port).
pub(super) fn zenoh(raw: Option<RawZenoh>) -> Result<ZenohConfig, Invalid> {
    let z = raw.unwrap_or_default();
    let d = ZenohConfig::default();
    let mode = match z.mode.as_deref() {
        None | Some("peer") => ZenohMode::Peer,
        Some("client") => ZenohMode::Client,
        Some(other) => {
            return Err(Invalid::new(
                "zenoh.mode",
                format!("{other:?}"),
                "must be \"peer\" or \"client\"",
            ))
        }
    };
    let endpoints = |key: &str, list: Option<Vec<String>>, default: Vec<SocketAddr>| {
        list.map_or(Ok(default), |l| {
            l.iter()
                .enumerate()
                .map(|(i, e)| endpoint(&format!("{key}[{i}]"), e))
                .collect::<Result<Vec<_>, _>>()
        })
    };
    // A client does not listen: it reaches the router it connects to.
    let default_listen = match mode {
        ZenohMode::Peer => d.listen,
        ZenohMode::Client => Vec::new(),
    };
    let listen = endpoints("zenoh.listen", z.listen, default_listen)?;
    let connect = endpoints("zenoh.connect", z.connect, Vec::new())?;
    if mode == ZenohMode::Client && connect.is_empty() {
        return Err(Invalid::new(
            "zenoh.connect",
            "[]",
            "a client needs at least one router to connect to (mode = \"client\")",
        ));
    }
    let convoy = z.convoy.unwrap_or(d.convoy);
    let key_safe = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    if convoy.is_empty() || convoy.len() > 64 || !convoy.chars().all(key_safe) {
        return Err(Invalid::new(
            "zenoh.convoy",
            format!("{convoy:?}"),
            "must be 1 to 64 letters, digits, '-' or '_' (it is a segment of every key)",
        ));
    }
    let ms = |key: &str, v: Option<f64>, default: Duration, lo: f64, hi: f64| {
        let v = v.unwrap_or(default.as_secs_f64() * 1000.0);
        if (lo..=hi).contains(&v) {
            Ok(Duration::from_secs_f64(v / 1000.0))
        } else {
            Err(Invalid::new(
                key,
                v,
                format!("must be between {lo} and {hi} (ms)"),
            ))
        }
    };
    Ok(ZenohConfig {
        mode,
        listen,
        connect,
        convoy,
        // Below 100 ms a busy 2-core host misses keep-alives and drops healthy peers.
        lease: ms("zenoh.lease_ms", z.lease_ms, d.lease, 100.0, 60_000.0)?,
        clock_tolerance: ms(
            "zenoh.clock_tolerance_ms",
            z.clock_tolerance_ms,
            d.clock_tolerance,
            0.0,
            10_000.0,
        )?,
        predict_to_now: z.predict_to_now.unwrap_or(d.predict_to_now),
        relink: z.relink.unwrap_or(d.relink),
        auth: z.auth.map(|a| auth(a, mode)).transpose()?,
    })
}

/// A user name: it is a line's key in the dictionary (so no `:`) and an ACL subject.
fn user_name_ok(u: &str) -> bool {
    !u.is_empty()
        && u.len() <= 64
        && u.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

/// `[zenoh.auth]`; the rovers are checked against the topology by [`check_members`].
fn auth(a: RawZenohAuth, mode: ZenohMode) -> Result<ZenohAuth, Invalid> {
    if mode != ZenohMode::Peer {
        return Err(Invalid::new(
            "zenoh.mode",
            format!("{:?}", mode.as_str()),
            "[zenoh.auth] needs mode = \"peer\": the access control runs in each host, which only knows the users of the connections it accepted (a router would need its own)",
        ));
    }
    let dictionary = match a.dictionary {
        Some(d) if !d.trim().is_empty() => PathBuf::from(d),
        other => {
            return Err(Invalid::new(
                "zenoh.auth.dictionary",
                other.map_or("(missing)".into(), |d| format!("{d:?}")),
                "must name the user-password file (one `user:password` a line, every member)",
            ))
        }
    };
    let user = a.user.unwrap_or_default();
    if !user_name_ok(&user) {
        return Err(Invalid::new(
            "zenoh.auth.user",
            format!("{user:?}"),
            "must be 1 to 64 letters, digits, '-', '_' or '.' (this host's entry in the dictionary)",
        ));
    }
    let members = a.members.unwrap_or_default();
    for (u, rovers) in &members {
        if !user_name_ok(u) {
            return Err(Invalid::new(
                format!("zenoh.auth.members.{u}"),
                format!("{rovers:?}"),
                "a user is 1 to 64 letters, digits, '-', '_' or '.'",
            ));
        }
    }
    if !members.contains_key(&user) {
        return Err(Invalid::new(
            "zenoh.auth.user",
            format!("{user:?}"),
            format!(
                "is not one of [zenoh.auth.members] ({}): name the rovers it publishes there",
                members.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    Ok(ZenohAuth {
        dictionary,
        user,
        members,
    })
}

/// Every rover of `[zenoh.auth.members]` is in the topology and has one publisher only.
pub(super) fn check_members(z: &ZenohConfig, topology: &Topology) -> Result<(), Invalid> {
    let Some(a) = &z.auth else { return Ok(()) };
    let mut owner: BTreeMap<&str, &str> = BTreeMap::new();
    for (user, rovers) in &a.members {
        for r in rovers {
            let key = format!("zenoh.auth.members.{user}");
            if topology.by_name(r).is_none() {
                return Err(Invalid::new(
                    key,
                    format!("{r:?}"),
                    format!("not in the topology (its rovers: {})", topology.names()),
                ));
            }
            if let Some(other) = owner.insert(r, user) {
                return Err(Invalid::new(
                    key,
                    format!("{r:?}"),
                    format!("is published by {other:?} already: one member per rover"),
                ));
            }
        }
    }
    Ok(())
}

/// `tcp/IP:PORT`: the only transport this build of Zenoh has.
fn endpoint(key: &str, text: &str) -> Result<SocketAddr, Invalid> {
    let addr = text.strip_prefix("tcp/").and_then(|a| a.parse().ok());
    addr.ok_or_else(|| {
        Invalid::new(
            key,
            format!("{text:?}"),
            "must be \"tcp/IP:PORT\" such as \"tcp/127.0.0.1:7447\" (only TCP is built in)",
        )
    })
}

/// The Zenoh form of an endpoint.
pub fn endpoint_text(addr: &SocketAddr) -> String {
    format!("tcp/{addr}")
}

#[cfg(test)]
mod tests {
    use crate::config::parse;

    fn err(toml: &str) -> String {
        parse(toml, "z.toml").unwrap_err().to_string()
    }

    #[test]
    fn defaults_are_a_loopback_peer() {
        let z = parse("", "z.toml").unwrap().zenoh;
        assert_eq!(z.mode, super::ZenohMode::Peer);
        assert!(z.listen.iter().all(|a| a.ip().is_loopback()));
        assert!(z.connect.is_empty());
        assert_eq!(z.lease.as_millis(), 500);
        assert!(z.predict_to_now && !z.relink);
        let z = parse("[zenoh]\nrelink = true\npredict_to_now = false\n", "z.toml")
            .unwrap()
            .zenoh;
        assert!(z.relink && !z.predict_to_now);
    }

    #[test]
    fn endpoints_and_names_are_checked_naming_the_key() {
        let z = parse(
            "[zenoh]\nlisten = [\"tcp/10.0.0.2:7447\"]\nconnect = [\"tcp/10.0.0.3:7447\"]\nconvoy = \"c-1\"\n",
            "z.toml",
        )
        .unwrap()
        .zenoh;
        assert_eq!(z.listen[0].port(), 7447);
        assert_eq!(super::endpoint_text(&z.connect[0]), "tcp/10.0.0.3:7447");
        let e = err("[zenoh]\nconnect = [\"tcp/1.2.3.4:1\", \"udp/1.2.3.4:1\"]\n");
        assert!(e.contains("zenoh.connect[1] = \"udp/1.2.3.4:1\""), "{e}");
        let e = err("[zenoh]\nmode = \"router\"\n");
        assert!(e.contains("zenoh.mode = \"router\""), "{e}");
        let e = err("[zenoh]\nmode = \"client\"\n");
        assert!(e.contains("zenoh.connect"), "{e}");
        let e = err("[zenoh]\nconvoy = \"a/b\"\n");
        assert!(e.contains("zenoh.convoy = \"a/b\""), "{e}");
        let e = err("[zenoh]\nlease_ms = nan\n");
        assert!(e.contains("zenoh.lease_ms = NaN"), "{e}");
        let e = err("[zenoh]\nlisten_on = []\n");
        assert!(e.contains("listen_on"), "{e}");
    }

    const MEMBERS: &str = "[zenoh.auth.members]\nhost0 = [\"Leader\"]\nhost1 = [\"Rover\"]\n";

    #[test]
    fn auth_is_off_by_default_and_checked_naming_the_key() {
        assert_eq!(parse("", "z.toml").unwrap().zenoh.auth, None);
        let toml = |auth: &str| format!("[convoy]\nfollowers = 1\n[zenoh.auth]\n{auth}{MEMBERS}");
        let a = parse(
            &toml("dictionary = \"m.txt\"\nuser = \"host1\"\n"),
            "z.toml",
        )
        .unwrap()
        .zenoh
        .auth
        .unwrap();
        assert_eq!(a.user, "host1");
        assert_eq!(a.publisher_of("Leader"), Some("host0"));
        assert_eq!(a.publisher_of("Follower9"), None);
        let e = err(&toml("user = \"host1\"\n"));
        assert!(e.contains("zenoh.auth.dictionary = (missing)"), "{e}");
        let e = err(&toml("dictionary = \"m.txt\"\nuser = \"a:b\"\n"));
        assert!(e.contains("zenoh.auth.user = \"a:b\""), "{e}");
        let e = err(&toml("dictionary = \"m.txt\"\nuser = \"host7\"\n"));
        assert!(
            e.contains(
                "zenoh.auth.user = \"host7\": is not one of [zenoh.auth.members] (host0, host1)"
            ),
            "{e}"
        );
        let e = err(&format!(
            "{}host2 = [\"Mallory\"]\n",
            toml("dictionary = \"m.txt\"\nuser = \"host1\"\n")
        ));
        assert!(
            e.contains("zenoh.auth.members.host2 = \"Mallory\": not in the topology"),
            "{e}"
        );
        let e = err(&format!(
            "{}host2 = [\"Rover\"]\n",
            toml("dictionary = \"m.txt\"\nuser = \"host1\"\n")
        ));
        assert!(
            e.contains("zenoh.auth.members.host2 = \"Rover\": is published by \"host1\" already"),
            "{e}"
        );
        let e = err("[zenoh]\nmode = \"client\"\nconnect = [\"tcp/127.0.0.1:7447\"]\n[zenoh.auth]\ndictionary = \"m\"\nuser = \"host0\"\n");
        assert!(
            e.contains("zenoh.mode = \"client\": [zenoh.auth] needs mode = \"peer\""),
            "{e}"
        );
        let e = err("[zenoh.auth]\ndictionary = \"m\"\nuser = \"h\"\npassword = \"x\"\n");
        assert!(e.contains("password"), "{e}");
    }
}
