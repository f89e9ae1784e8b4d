//! The control API's routes: a request (method, path, body) in, a status and a JSON body
//! out, with every refusal a `{"error": "..."}` naming what was wrong. No I/O here beyond
//! what the [`Service`] does, so the fuzz tests feed it directly.
//!
//! | route | body | answer |
//! |---|---|---|
//! | `GET /convoys` | | `{"convoys": [info...]}` |
//! | `POST /convoys` | `{"config": PATH, "name"?: N}` | 201, the new convoy's info |
//! | `GET /convoys/N` | | its info and live figures |
//! | `DELETE /convoys/N` | | its summary rows, once stopped |
//! | `POST /convoys/N/set` | `{"set": ["KEY=VALUE", ...]}` | `{"set": {KEY: VALUE}}` |
//! | `POST /estop`, `POST /release` | `{"convoy"?: N}` (or empty) | `{"convoys": [names]}` |
//! | `POST /convoys/N/join` | `{"rover": R, "after"?: A}` | the change: rover, leader, relinked |
//! | `POST /convoys/N/leave` | `{"rover": R}` | the change |
use std::path::PathBuf;

use serde::Deserialize;
use serde_json::{json, Value};

use super::{Service, ServiceError};

/// The largest body a request may have; a start request is a few hundred bytes.
pub const MAX_BODY: usize = 64 * 1024;

/// What the API answers.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    pub status: u16,
    pub body: Value,
}

impl Answer {
    fn ok(status: u16, body: Value) -> Self {
        Self { status, body }
    }

    /// A refusal with its message.
    pub fn error(status: u16, message: impl Into<String>) -> Self {
        Self {
            status,
            body: json!({ "error": message.into() }),
        }
    }
}

impl From<ServiceError> for Answer {
    fn from(e: ServiceError) -> Self {
        Answer::error(e.status(), e.to_string())
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StartBody {
    config: PathBuf,
    name: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SetBody {
    set: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JoinBody {
    rover: String,
    after: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LeaveBody {
    rover: String,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LatchBody {
    convoy: Option<String>,
}

const ROUTES: &str = "GET /convoys, POST /convoys, GET /convoys/NAME, DELETE /convoys/NAME, POST /convoys/NAME/set, POST /convoys/NAME/join, POST /convoys/NAME/leave, POST /estop, POST /release";

/// Parses a JSON object body into `T`, naming the field and the place of what is wrong.
fn body_of<T: serde::de::DeserializeOwned>(body: &[u8]) -> Result<T, Answer> {
    let text = std::str::from_utf8(body)
        .map_err(|e| Answer::error(400, format!("the body is not UTF-8: {e}")))?;
    let value: Value = serde_json::from_str(text)
        .map_err(|e| Answer::error(400, format!("bad JSON body: {e}")))?;
    // serde reads a struct from an array too; a request is an object with named fields.
    if !value.is_object() {
        return Err(Answer::error(
            400,
            format!("bad JSON body: an object with named fields is expected, not {value}"),
        ));
    }
    serde_path_to_error::deserialize(value).map_err(|e| {
        let at = e.path().to_string();
        let at = if at == "." || at == "?" {
            String::new()
        } else {
            format!(" at {at}")
        };
        Answer::error(400, format!("bad JSON body{at}: {}", e.inner()))
    })
}

/// Answers one request. The caller has checked who is asking and the body's size.
pub fn handle(svc: &Service, method: &str, url: &str, body: &[u8]) -> Answer {
    let path = url.split('?').next().unwrap_or("");
    let segments: Vec<&str> = path.trim_end_matches('/').split('/').skip(1).collect();
    match (method, segments.as_slice()) {
        ("GET", ["convoys"]) => Answer::ok(200, json!({ "convoys": svc.list() })),
        ("POST", ["convoys"]) => {
            let b: StartBody = match body_of(body) {
                Ok(b) => b,
                Err(a) => return a,
            };
            if b.config.as_os_str().is_empty() {
                return Answer::error(400, "bad JSON body at config: an empty path");
            }
            match svc.start(&b.config, b.name.as_deref()) {
                Ok(info) => Answer::ok(201, json!(info)),
                Err(e) => e.into(),
            }
        }
        ("GET", ["convoys", name]) => match svc.status(name) {
            Ok(s) => Answer::ok(200, json!(s)),
            Err(e) => e.into(),
        },
        ("DELETE", ["convoys", name]) => match svc.stop(name) {
            Ok(s) => Answer::ok(200, json!(s)),
            Err(e) => e.into(),
        },
        ("POST", ["convoys", name, "set"]) => {
            let b: SetBody = match body_of(body) {
                Ok(b) => b,
                Err(a) => return a,
            };
            match svc.set(name, &b.set) {
                Ok(applied) => {
                    let set: serde_json::Map<String, Value> = applied
                        .into_iter()
                        .map(|(k, v)| (k, Value::String(v)))
                        .collect();
                    Answer::ok(200, json!({ "name": name, "set": set }))
                }
                Err(e) => e.into(),
            }
        }
        ("POST", ["convoys", name, "join"]) => match body_of::<JoinBody>(body) {
            Ok(b) => match svc.join(name, &b.rover, b.after.as_deref()) {
                Ok(c) => Answer::ok(200, json!(c)),
                Err(e) => e.into(),
            },
            Err(a) => a,
        },
        ("POST", ["convoys", name, "leave"]) => match body_of::<LeaveBody>(body) {
            Ok(b) => match svc.leave(name, &b.rover) {
                Ok(c) => Answer::ok(200, json!(c)),
                Err(e) => e.into(),
            },
            Err(a) => a,
        },
        ("POST", [what @ ("estop" | "release")]) => {
            // No body (or a blank one) is every convoy.
            let b: LatchBody = if body.iter().all(u8::is_ascii_whitespace) {
                LatchBody::default()
            } else {
                match body_of(body) {
                    Ok(b) => b,
                    Err(a) => return a,
                }
            };
            let done = if *what == "estop" {
                svc.estop(b.convoy.as_deref())
            } else {
                svc.release(b.convoy.as_deref())
            };
            match done {
                Ok(names) => {
                    Answer::ok(200, json!({ "convoys": names, "estop": *what == "estop" }))
                }
                Err(e) => e.into(),
            }
        }
        (
            _,
            ["convoys"]
            | ["convoys", _]
            | ["convoys", _, "set" | "join" | "leave"]
            | ["estop"]
            | ["release"],
        ) => Answer::error(
            405,
            format!("{method} is not allowed on {path}; the routes are {ROUTES}"),
        ),
        _ => Answer::error(
            404,
            format!("no route {method} {path:?}; the routes are {ROUTES}"),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn svc() -> (tempfile::TempDir, Service) {
        let d = tempfile::tempdir().unwrap();
        let s = Service::new(d.path().to_path_buf(), None);
        (d, s)
    }

    fn error_of(a: &Answer) -> &str {
        a.body["error"].as_str().unwrap_or("")
    }

    #[test]
    fn refusals_name_what_was_wrong() {
        let (_d, s) = svc();
        let cases: &[(&str, &str, &[u8], u16, &str)] = &[
            ("GET", "/nope", b"", 404, "no route GET \"/nope\""),
            (
                "PUT",
                "/convoys",
                b"",
                405,
                "PUT is not allowed on /convoys",
            ),
            (
                "GET",
                "/convoys/ghost",
                b"",
                404,
                "no convoy named \"ghost\"",
            ),
            (
                "DELETE",
                "/convoys/ghost",
                b"",
                404,
                "no convoy named \"ghost\"",
            ),
            (
                "POST",
                "/estop",
                b"{\"convoy\": \"ghost\"}",
                404,
                "no convoy named \"ghost\"",
            ),
            (
                "POST",
                "/convoys",
                b"{",
                400,
                "bad JSON body: EOF while parsing",
            ),
            (
                "POST",
                "/convoys",
                b"{\"config\": 5}",
                400,
                "bad JSON body at config: invalid type",
            ),
            (
                "POST",
                "/convoys",
                b"{\"config\": \"a.toml\", \"nmae\": 1}",
                400,
                "unknown field `nmae`",
            ),
            (
                "POST",
                "/convoys",
                b"{\"config\": \"/no/such.toml\"}",
                400,
                "/no/such.toml: cannot read the file",
            ),
            (
                "POST",
                "/convoys",
                b"{\"config\": \"a.toml\", \"name\": \"../x\"}",
                400,
                "bad convoy name \"../x\"",
            ),
            (
                "POST",
                "/release",
                b"[]",
                400,
                "an object with named fields is expected, not []",
            ),
            ("POST", "/convoys", b"\xff", 400, "the body is not UTF-8"),
            (
                "POST",
                "/convoys/ghost/set",
                b"{\"set\": [\"k_e=1\"]}",
                404,
                "no convoy named \"ghost\"",
            ),
            (
                "POST",
                "/convoys/ghost/set",
                b"{\"set\": \"k_e=1\"}",
                400,
                "bad JSON body at set: invalid type",
            ),
            ("GET", "/convoys/ghost/set", b"", 405, "GET is not allowed"),
        ];
        for (m, p, b, status, says) in cases {
            let a = handle(&s, m, p, b);
            assert_eq!(a.status, *status, "{m} {p}: {:?}", a.body);
            assert!(error_of(&a).contains(says), "{m} {p}: {:?}", a.body);
        }
        // An empty body is "every convoy" for estop and release; with none, no names.
        let a = handle(&s, "POST", "/estop", b"");
        assert_eq!((a.status, a.body["convoys"].clone()), (200, json!([])));
    }

    static FUZZED: std::sync::LazyLock<Service> = std::sync::LazyLock::new(|| {
        Service::new(std::env::temp_dir().join("convoy-api-fuzz-unwritten"), None)
    });

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(2000, "tests/fixtures/proptest/service-api.txt"))]

        /// Random routes and bodies (JSON-ish fragments, bytes): never a panic, and every
        /// refusal a 4xx with a message; the service holds no convoy after them.
        #[test]
        fn random_requests_get_a_4xx_with_a_message(
            method in prop_oneof![
                Just("GET".to_string()),
                Just("POST".to_string()),
                Just("DELETE".to_string()),
                Just("PUT".to_string()),
                "[A-Z]{0,8}",
            ],
            path in prop_oneof![
                Just("/convoys".to_string()),
                Just("/estop".to_string()),
                Just("/release".to_string()),
                "/convoys/[a-z./%-]{0,12}",
                "/convoys/[a-z]{0,6}/set",
                "/[ -~]{0,30}",
                "[ -~]{0,30}",
            ],
            body in prop_oneof![
                prop::collection::vec(any::<u8>(), 0..200),
                "[{}\\[\\]\":,a-z0-9 ]{0,60}".prop_map(String::into_bytes),
                Just(b"{\"config\": \"/nonexistent/x.toml\"}".to_vec()),
                Just(b"{\"convoy\": \"nobody\"}".to_vec()),
                Just(b"{\"set\": [\"k_e=1\", \"too_far\"]}".to_vec()),
                Just(b"{\"config\": \"\", \"name\": \"x\"}".to_vec()),
            ],
        ) {
            // One service for all cases (a temp dir each made the run slow); none of the
            // bodies names a config that loads, so nothing is ever written under it.
            let s = &*FUZZED;
            let a = handle(s, &method, &path, &body);
            if a.status >= 400 {
                prop_assert!((400..500).contains(&a.status), "{} {} -> {:?}", method, path, a);
                prop_assert!(!error_of(&a).is_empty(), "{:?}", a);
            }
            prop_assert!(s.list().is_empty());
        }
    }
}
