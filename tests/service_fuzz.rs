//! The control API fuzzed over the real sockets of a running `convoy serve` with two convoys
//! driving: random and malformed requests (bad JSON, huge bodies, unknown convoys and
//! routes, wrong methods, bad or missing headers and tokens, truncated requests, bad
//! `KEY=VALUE` pairs), each answered with a 4xx and a JSON message (but a head cut short,
//! which gets no answer); no panic; the convoys untouched (their ticks go on, their band
//! and gains never change, no e-stop).
//!
//! `CONVOY_API_FUZZ_CASES` sets the number of requests (default [`CI_CASES`], the issue's
//! 10,000, what CI runs) and `CONVOY_API_FUZZ_SEED` the seed (default 1), e.g.
//! `CONVOY_API_FUZZ_CASES=100000 CONVOY_API_FUZZ_SEED=7 cargo test --test service_fuzz -- --nocapture`.
mod common;

use std::path::PathBuf;
use std::time::Instant;

use common::serve::{split_answer, Serve, Via};
use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

/// Requests per run, the issue's figure: about 5 s of a debug build on a shared 2-core
/// machine, so CI runs them all.
const CI_CASES: usize = 10_000;

/// The daemon's body limit (`service::api::MAX_BODY`), past which it answers 413.
const MAX_BODY: usize = convoy::service::api::MAX_BODY;

/// What a route reads from its body, and so which bodies it must refuse.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Body {
    /// Reads none (a body is ignored): only a wrong name, method or header makes it a refusal.
    Ignored,
    /// `{"config": PATH, "name"?: N}`
    Start,
    /// `{"set": ["KEY=VALUE", ...]}`
    Set,
    /// `{"convoy"?: N}`, or none at all (every convoy).
    Latch,
    /// `{"rover": R, "after"?: R}`
    Join,
    /// `{"rover": R}`
    Leave,
}

/// One route of the API; `{convoy}` in the path stands for a convoy's name.
struct Route {
    method: &'static str,
    path: &'static str,
    body: Body,
}

/// Every route of the control API. A new route is one more line here (and, if its body is
/// of a new kind, a [`Body`] variant with its refused bodies in [`bad_body`]).
const ROUTES: &[Route] = &[
    Route {
        method: "GET",
        path: "/convoys",
        body: Body::Ignored,
    },
    Route {
        method: "POST",
        path: "/convoys",
        body: Body::Start,
    },
    Route {
        method: "GET",
        path: "/convoys/{convoy}",
        body: Body::Ignored,
    },
    Route {
        method: "DELETE",
        path: "/convoys/{convoy}",
        body: Body::Ignored,
    },
    Route {
        method: "POST",
        path: "/convoys/{convoy}/set",
        body: Body::Set,
    },
    Route {
        method: "POST",
        path: "/estop",
        body: Body::Latch,
    },
    Route {
        method: "POST",
        path: "/release",
        body: Body::Latch,
    },
    // `ctl join NAME ROVER [--after R]` and `ctl leave NAME ROVER` (issue 14, section 2):
    // until they exist these are unknown routes (404); once they do, every body below must
    // still be refused (a rover already in the convoy, the Leader, a rover nobody has, a
    // join behind itself).
    Route {
        method: "POST",
        path: "/convoys/{convoy}/join",
        body: Body::Join,
    },
    Route {
        method: "POST",
        path: "/convoys/{convoy}/leave",
        body: Body::Leave,
    },
];

/// What a case must get back.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Want {
    /// A 4xx whose body is a JSON object with a non-empty `error`: every request that
    /// reaches the API, and every one the HTTP layer (`convoy::httpd`) refuses before it
    /// (no version, a header line without a colon, a bad `Expect`, a lying length, a body
    /// shorter than its `Content-Length`).
    JsonRefusal,
    /// A head that ends before its blank line, the client gone: nothing to answer, the
    /// connection closed with no bytes back.
    Closed,
}

/// One request the daemon must refuse.
struct Case {
    kind: &'static str,
    via: Via,
    bytes: Vec<u8>,
    hang_up: bool,
    want: Want,
}

/// The two convoys the cases aim at: names, config files and rovers.
struct Yard {
    convoys: Vec<(String, PathBuf, Vec<String>)>,
    token: String,
    /// A file that is not a valid config, a directory, a file that is not TOML.
    invalid_config: PathBuf,
    not_toml: PathBuf,
    dir: PathBuf,
}

impl Yard {
    fn real(&self, rng: &mut ChaCha8Rng) -> &(String, PathBuf, Vec<String>) {
        &self.convoys[rng.gen_range(0..self.convoys.len())]
    }

    fn is_real(&self, name: &str) -> bool {
        self.convoys.iter().any(|c| c.0 == name)
    }
}

fn pick<'a, T: ?Sized>(rng: &mut ChaCha8Rng, xs: &'a [&'a T]) -> &'a T {
    xs[rng.gen_range(0..xs.len())]
}

fn random_string(rng: &mut ChaCha8Rng, alphabet: &[u8], len: std::ops::Range<usize>) -> String {
    let n = rng.gen_range(len);
    (0..n)
        .map(|_| alphabet[rng.gen_range(0..alphabet.len())] as char)
        .collect()
}

/// A name no convoy has, that still reads as one path segment (no '/', '?', '#' or space).
fn unknown_name(rng: &mut ChaCha8Rng, yard: &Yard) -> String {
    loop {
        let name = match rng.gen_range(0..6) {
            0 => pick(
                rng,
                &[
                    "ghost", "..", ".", "%2e%2e", "alpha%00", "ALPHA", "alph", "alpha-", "beta_",
                    "-", "%C3%A9",
                ],
            )
            .to_string(),
            1 => "x".repeat(rng.gen_range(65..600)),
            _ => random_string(
                rng,
                b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._~%-+*!$&'()=:@",
                1..40,
            ),
        };
        if !yard.is_real(&name) {
            return name;
        }
    }
}

/// A body that is not a JSON object nor blank (blank is "every convoy" for a latch).
fn bad_json(rng: &mut ChaCha8Rng) -> Vec<u8> {
    loop {
        let b: Vec<u8> = match rng.gen_range(0..7) {
            0 => (0..rng.gen_range(1..300)).map(|_| rng.gen()).collect(),
            1 => random_string(rng, b"{}[]\":,.-+eE0123456789abcnulltrufs \t\n\\", 1..120)
                .into_bytes(),
            2 => {
                // A valid object cut short.
                let full = br#"{"config": "/etc/x.toml", "name": "n", "set": ["k_e=1"], "convoy": "alpha"}"#;
                full[..rng.gen_range(1..full.len())].to_vec()
            }
            3 => pick(
                rng,
                &[
                    "[]",
                    "null",
                    "true",
                    "0",
                    "-1e999",
                    "\"alpha\"",
                    "[{}]",
                    "{}}",
                    "{,}",
                ],
            )
            .as_bytes()
            .to_vec(),
            4 => {
                // Deep nesting, past serde_json's recursion limit.
                let n = rng.gen_range(100..5000);
                let mut v = "[".repeat(n).into_bytes();
                v.extend("]".repeat(n).into_bytes());
                v
            }
            5 => {
                let mut v = br#"{"convoy": "alpha"}"#.to_vec();
                v.insert(rng.gen_range(0..v.len()), 0xff);
                v
            }
            _ => b"\xef\xbb\xbf{\"convoy\": \"alpha\"}".to_vec(),
        };
        let parsed: Result<Value, _> = serde_json::from_slice(&b);
        let blank = b.iter().all(u8::is_ascii_whitespace);
        if !blank && !parsed.is_ok_and(|v| v.is_object()) {
            return b;
        }
    }
}

/// A `KEY=VALUE` a running convoy of `law` must refuse, as the config file would.
fn bad_pair(rng: &mut ChaCha8Rng, law: &str) -> String {
    let other = if law == "seed" {
        "control.predictive.k_e=1"
    } else {
        "control.seed.k_p=1"
    };
    let own = if law == "seed" { "k_p" } else { "k_e" };
    match rng.gen_range(0..8) {
        0 => pick(
            rng,
            &[
                own,
                "=1",
                "k_e=",
                "band.too_far=-3",
                "too_far=nan",
                "too_close=inf",
                "period_ms=50",
                "control.period_ms=20",
                "simulator.time_scale=2",
                "control.law=\"seed\"",
                "daemon.threading=\"sequential\"",
                "band=1",
                "band.too_far.x=1",
                "a..b=1",
                "band.too_close=\"12\"",
                "k_e=1.2.3",
                "k_e=[1, 2]",
                "k_e={x=1}",
                "k_e=0x",
                "too_close=12=13",
                "=",
                " = ",
            ],
        )
        .to_string(),
        1 => other.to_string(),
        2 => format!("band.too_close={}", rng.gen_range(16.0..1e6)),
        3 => format!("too_far={}", -rng.gen_range(0.0..1e6)),
        4 => format!(
            "k_{}=1",
            random_string(rng, b"abcdefghijklmnopqrstuvwxyz_", 3..12)
        ),
        5 => format!("{own}={}", random_string(rng, b"abcxyz!@#$^&*()<>", 1..10)),
        6 => random_string(rng, b"abcdefghijklmnopqrstuvwxyz._ -", 0..30),
        _ => format!("{own}=1e999"),
    }
}

/// A body `kind` must refuse, for a request aimed at `convoy` (real or not).
fn bad_body(rng: &mut ChaCha8Rng, kind: Body, yard: &Yard, convoy: &str) -> Vec<u8> {
    if rng.gen_bool(0.3) {
        return bad_json(rng);
    }
    let rovers: Vec<String> = yard
        .convoys
        .iter()
        .find(|c| c.0 == convoy)
        .map(|c| c.2.clone())
        .unwrap_or_else(|| vec!["Leader".into(), "Rover".into()]);
    let rover = rovers[rng.gen_range(0..rovers.len())].clone();
    let body = match kind {
        Body::Ignored => unreachable!("no body is refused where none is read"),
        Body::Start => {
            let (name, cfg, _) = yard.real(rng);
            match rng.gen_range(0..9) {
                0 => json!({ "config": cfg }), // its stem names a running convoy: 409
                1 => json!({ "config": cfg, "name": name }),
                2 => json!({ "config": cfg, "name": unknown_bad_name(rng) }),
                3 => json!({ "config": yard.invalid_config }),
                4 => json!({ "config": yard.not_toml, "name": "fresh" }),
                5 => json!({ "config": yard.dir, "name": "fresh" }),
                6 => json!({ "config": format!("/no/such/{}.toml", rng.gen::<u32>()) }),
                7 => json!({ "config": "", "name": "fresh" }),
                _ => match rng.gen_range(0..5) {
                    0 => json!({ "config": 5 }),
                    1 => json!({ "config": [cfg] }),
                    2 => json!({ "name": "fresh" }),
                    3 => json!({ "config": cfg, "name": "fresh", "seed": 1 }),
                    _ => json!({ "config": cfg, "name": 7 }),
                },
            }
        }
        Body::Set => {
            let law = if convoy == "beta" {
                "seed"
            } else {
                "predictive"
            };
            match rng.gen_range(0..6) {
                0 => json!({ "set": [] }),
                1 => json!({ "set": bad_pair(rng, law) }),
                2 => json!({ "set": [1, 2] }),
                3 => json!({ "sett": ["k_e=1"] }),
                _ => {
                    // Good pairs before a bad one: the whole set is refused.
                    let good = if law == "seed" { "k_p=31" } else { "k_e=0.55" };
                    let mut pairs = vec![good.to_string(), "too_far=15.5".to_string()];
                    pairs.truncate(rng.gen_range(0..3));
                    // Last: a later pair of the same key wins, as a later line of a file would.
                    pairs.push(bad_pair(rng, law));
                    json!({ "set": pairs })
                }
            }
        }
        Body::Latch => match rng.gen_range(0..4) {
            0 => json!({ "convoy": unknown_name(rng, yard) }),
            1 => json!({ "convoy": 5 }),
            2 => json!({ "convoy": [convoy] }),
            _ => json!({ "convoy": convoy, "all": true }),
        },
        Body::Join => match rng.gen_range(0..6) {
            // Already in the convoy (the Leader too).
            0 => json!({ "rover": rover }),
            1 => json!({ "rover": rover, "after": rover }),
            2 => json!({ "rover": "Nobody", "after": rover }),
            3 => json!({ "rover": rover, "after": "Nobody" }),
            4 => json!({ "rover": 5 }),
            _ => json!({}),
        },
        Body::Leave => match rng.gen_range(0..4) {
            0 => json!({ "rover": "Leader" }),
            1 => json!({ "rover": "Nobody" }),
            2 => json!({ "rover": ["Rover"] }),
            _ => json!({}),
        },
    };
    body.to_string().into_bytes()
}

/// A `--name` the API must refuse as a name.
fn unknown_bad_name(rng: &mut ChaCha8Rng) -> String {
    pick(rng, &["", "a/b", "..", "a b", "é", "x\u{0}"]).to_string()
        + &"y".repeat(rng.gen_range(0..2) * 70)
}

fn path_of(route: &Route, name: &str) -> String {
    route.path.replace("{convoy}", name)
}

fn request(method: &str, path: &str, headers: &[String], body: &[u8]) -> Vec<u8> {
    let mut head = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    for h in headers {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("\r\n");
    let mut bytes = head.into_bytes();
    bytes.extend_from_slice(body);
    bytes
}

fn with_length(body: &[u8]) -> Vec<String> {
    vec![
        "Content-Type: application/json".into(),
        format!("Content-Length: {}", body.len()),
    ]
}

/// The methods the API answers on `path` (of any route with that path).
fn allowed(path: &str) -> Vec<&'static str> {
    ROUTES
        .iter()
        .filter(|r| r.path == path)
        .map(|r| r.method)
        .collect()
}

/// Whether the API (or the live view, which is not the API) would take `path` as one of its
/// routes, split as the API splits it.
fn is_a_route(path: &str) -> bool {
    if path == "/live" || path.starts_with("/live/") {
        return true;
    }
    let p = path.split('?').next().unwrap_or("");
    let segments: Vec<&str> = p.trim_end_matches('/').split('/').skip(1).collect();
    match segments.as_slice() {
        ["convoys"] | ["convoys", _] | ["estop"] | ["release"] => true,
        ["convoys", _, last] => ROUTES.iter().any(|r| r.path.ends_with(&format!("/{last}"))),
        _ => false,
    }
}

/// The next case: a route and one thing wrong with the request.
fn case(rng: &mut ChaCha8Rng, yard: &Yard) -> Case {
    let route = &ROUTES[rng.gen_range(0..ROUTES.len())];
    let name = if route.path.contains("{convoy}") && rng.gen_bool(0.5) {
        yard.real(rng).0.clone()
    } else {
        unknown_name(rng, yard)
    };
    let path = path_of(route, &name);
    let api = |kind, bytes| Case {
        kind,
        via: Via::Unix,
        bytes,
        hang_up: false,
        want: Want::JsonRefusal,
    };
    match rng.gen_range(0..100) {
        // A body the route refuses (on a route that reads one).
        0..=34 if route.body != Body::Ignored => {
            let body = bad_body(rng, route.body, yard, &name);
            let mut c = api(
                "bad body",
                request(route.method, &path, &with_length(&body), &body),
            );
            // Some over TCP with the right token: the gate lets them in, the API refuses.
            if rng.gen_bool(0.15) {
                c.via = Via::Tcp;
                c.bytes = request(
                    route.method,
                    &path,
                    &[
                        with_length(&body),
                        vec![format!("Authorization: Bearer {}", yard.token)],
                    ]
                    .concat(),
                    &body,
                );
            }
            c
        }
        // A convoy nobody runs, with any body.
        0..=49 if route.path.contains("{convoy}") => {
            let name = unknown_name(rng, yard);
            let body = if rng.gen_bool(0.5) {
                bad_json(rng)
            } else {
                let (_, _, rovers) = yard.real(rng);
                json!({ "set": ["k_e=0.5"], "rover": rovers[1] })
                    .to_string()
                    .into_bytes()
            };
            api(
                "unknown convoy",
                request(
                    route.method,
                    &path_of(route, &name),
                    &with_length(&body),
                    &body,
                ),
            )
        }
        // A method the path does not take. (HEAD is left out: its answer has no body by
        // HTTP's rules, so it could not carry the message.)
        0..=59 => {
            let ok = allowed(route.path);
            let method = loop {
                let m = match rng.gen_range(0..3) {
                    0 => pick(
                        rng,
                        &[
                            "GET", "POST", "DELETE", "PUT", "PATCH", "OPTIONS", "TRACE", "CONNECT",
                            "get", "post",
                        ],
                    )
                    .to_string(),
                    _ => random_string(rng, b"ABCDEFGHIJKLMNOPQRSTUVWXYZ-_", 1..12),
                };
                if !ok.contains(&m.as_str()) && m != "HEAD" {
                    break m;
                }
            };
            let body = if rng.gen_bool(0.5) {
                Vec::new()
            } else {
                bad_json(rng)
            };
            api(
                "wrong method",
                request(&method, &path, &with_length(&body), &body),
            )
        }
        // A route there is not.
        60..=67 => {
            let p = loop {
                let p = match rng.gen_range(0..4) {
                    0 => format!(
                        "/{}",
                        random_string(rng, b"abcdefghijklmnopqrstuvwxyz0123456789/._-%", 0..40)
                    ),
                    1 => pick(
                        rng,
                        &[
                            "/",
                            "*",
                            "convoys",
                            "/convoys/alpha/set/x",
                            "/convoys/alpha/stop",
                            "/metrics",
                            "/status",
                            "//convoys",
                            "/estop/alpha",
                            "/convoys/alpha/estop",
                            "/Convoys",
                        ],
                    )
                    .to_string(),
                    2 => format!("/convoys/{name}/{}", unknown_name(rng, yard)),
                    _ => format!("http://localhost/convoys/{name}/nope"),
                };
                if !is_a_route(&p) {
                    break p;
                }
            };
            let method = pick(rng, &["GET", "POST", "DELETE", "PUT"]);
            let body = bad_json(rng);
            api(
                "unknown route",
                request(method, &p, &with_length(&body), &body),
            )
        }
        // A body over the limit, announced or not.
        68..=71 => {
            let n = rng.gen_range(MAX_BODY + 1..4 * MAX_BODY);
            let route = ROUTES
                .iter()
                .filter(|r| r.body != Body::Ignored)
                .nth(rng.gen_range(0..6))
                .unwrap_or(&ROUTES[1]);
            let body = format!("{{\"config\": \"{}\"}}", "x".repeat(n));
            let headers = if rng.gen_bool(0.5) {
                with_length(body.as_bytes())
            } else {
                vec!["Transfer-Encoding: chunked".to_string()]
            };
            let sent = if headers[0].starts_with("Transfer") {
                format!("{:x}\r\n{body}\r\n0\r\n\r\n", body.len()).into_bytes()
            } else {
                body.into_bytes()
            };
            api(
                "huge body",
                request(route.method, &path_of(route, &name), &headers, &sent),
            )
        }
        // The TCP listener without the right token: refused whatever the request, even one
        // that would act (stop a convoy, latch every one).
        72..=79 => {
            let method = route.method;
            let auth = match rng.gen_range(0..7) {
                0 => None,
                1 => Some(format!("Authorization: Bearer {}", &yard.token[1..])),
                2 => Some(format!("Authorization: Bearer {}x", yard.token)),
                3 => Some(format!("Authorization: bearer {}", yard.token)),
                4 => Some(format!("Authorization: Basic {}", yard.token)),
                5 => Some(format!("Authorization: {}", yard.token)),
                _ => Some(format!(
                    "Authorization: Bearer {}",
                    random_string(rng, b"0123456789abcdef", 0..80)
                )),
            };
            let real = yard.real(rng).0.clone();
            let body: Vec<u8> = if route.body == Body::Latch {
                Vec::new()
            } else {
                json!({ "config": yard.convoys[0].1, "name": "fresh", "set": ["k_e=0.6"] })
                    .to_string()
                    .into_bytes()
            };
            let mut headers = with_length(&body);
            headers.extend(auth);
            Case {
                kind: "no token",
                via: Via::Tcp,
                bytes: request(method, &path_of(route, &real), &headers, &body),
                hang_up: false,
                want: Want::JsonRefusal,
            }
        }
        // Headers that lie about the body, or that HTTP cannot parse.
        80..=89 => {
            let body = bad_body(rng, Body::Start, yard, &name);
            let start = &ROUTES[1];
            let (headers, want): (Vec<String>, Want) = match rng.gen_range(0..7) {
                // An unreadable length is no length: an empty body, refused by start.
                0 => (
                    vec![format!(
                        "Content-Length: {}",
                        pick(rng, &["abc", "-1", "1.5", "", "0x10", "12abc"])
                    )],
                    Want::JsonRefusal,
                ),
                // Up to 1 GiB: refused unread (and further, in
                // `a_content_length_past_memory_does_not_kill_the_daemon`).
                1 => (
                    vec![format!(
                        "Content-Length: {}",
                        rng.gen_range(MAX_BODY + 1..1 << 30)
                    )],
                    Want::JsonRefusal,
                ),
                2 => (
                    vec![
                        "Transfer-Encoding: chunked".into(),
                        "Content-Length: 5".into(),
                    ],
                    Want::JsonRefusal,
                ),
                3 => (
                    vec![random_string(rng, b"abcdefghijklmnopqrstuvwxyz -_;", 1..60)],
                    Want::JsonRefusal,
                ),
                4 => (
                    vec![format!(
                        "Expect: {}",
                        pick(rng, &["200-ok", "", "nothing", "100-continu"])
                    )],
                    Want::JsonRefusal,
                ),
                // Bytes past ASCII in a value are obs-text to HTTP: let through, and the
                // start refused (no length: no body).
                5 => (
                    vec![format!("X-Bad: caf\u{e9} {}", rng.gen::<u16>())],
                    Want::JsonRefusal,
                ),
                _ => (
                    [
                        with_length(&body),
                        vec![random_string(rng, b"ABCxyz:", 1..30)],
                    ]
                    .concat(),
                    Want::JsonRefusal,
                ),
            };
            Case {
                kind: "bad headers",
                via: Via::Unix,
                bytes: request(start.method, start.path, &headers, &body),
                // The client sends all it has and hangs up (else a body announced and not
                // sent is answered 408 at the read deadline, 5 s, too slow for 10,000).
                hang_up: true,
                want,
            }
        }
        // Cut short: the head, or the body before its announced length.
        90..=95 => {
            let latch = json!({ "convoy": yard.real(rng).0 }).to_string();
            let pad = if rng.gen_bool(0.5) { 2000 } else { 0 };
            let full = format!("{}{}}}", &latch[..latch.len() - 1], " ".repeat(pad));
            let mut bytes = request(
                "POST",
                "/estop",
                &with_length(full.as_bytes()),
                full.as_bytes(),
            );
            let head_len = bytes.len() - full.len();
            let (cut, want) = if rng.gen_bool(0.3) {
                (rng.gen_range(1..head_len - 2), Want::Closed)
            } else {
                // At least one byte of the body, never all of it: a strict prefix of an
                // object is never valid JSON (an empty body would latch every convoy).
                (rng.gen_range(head_len + 1..bytes.len()), Want::JsonRefusal)
            };
            bytes.truncate(cut);
            Case {
                kind: "truncated",
                via: Via::Unix,
                bytes,
                hang_up: true,
                want,
            }
        }
        // A request line HTTP cannot parse.
        _ => {
            let line = match rng.gen_range(0..4) {
                0 => format!("GET {path}"),
                1 => "GET  HTTP/1.1".to_string(),
                2 => random_string(rng, b"ABC /xyz\t.:", 1..60),
                _ => String::from_utf8_lossy(
                    &(0..rng.gen_range(1..40))
                        .map(|_| rng.gen::<u8>())
                        .collect::<Vec<u8>>(),
                )
                .replace(['\r', '\n'], ""),
            };
            let bytes = format!("{line}\r\nHost: x\r\nConnection: close\r\n\r\n").into_bytes();
            Case {
                kind: "bad request line",
                via: Via::Unix,
                bytes,
                hang_up: true,
                want: Want::JsonRefusal,
            }
        }
    }
}

/// Why the answer does not meet what the case must get, if it does not.
fn judge(c: &Case, raw: &[u8]) -> Result<(), String> {
    if c.want == Want::Closed {
        if raw.is_empty() {
            return Ok(());
        }
        return Err(format!(
            "an answer to a head cut short: {:?}",
            String::from_utf8_lossy(&raw[..raw.len().min(200)])
        ));
    }
    let Some((status, body)) = split_answer(raw) else {
        return Err(format!(
            "no answer ({} bytes back: {:?})",
            raw.len(),
            String::from_utf8_lossy(&raw[..raw.len().min(200)])
        ));
    };
    if !(400..500).contains(&status) {
        return Err(format!(
            "status {status}: {}",
            String::from_utf8_lossy(&body[..body.len().min(300)])
        ));
    }
    {
        let v: Value = serde_json::from_slice(body).map_err(|e| {
            format!(
                "status {status} with a body that is not JSON ({e}): {:?}",
                String::from_utf8_lossy(&body[..body.len().min(300)])
            )
        })?;
        if v["error"].as_str().is_none_or(str::is_empty) {
            return Err(format!("status {status} without a message: {v}"));
        }
    }
    Ok(())
}

/// Every follower's commands so far, the band and the latch, per convoy.
fn snapshot(serve: &Serve, names: &[&str]) -> Vec<(Vec<u64>, Value, Value, Value)> {
    names
        .iter()
        .map(|n| {
            let (status, st) = serve.call("GET", &format!("/convoys/{n}"), None);
            assert_eq!(status, 200, "{st}");
            let commands = st["live"]["followers"]
                .as_array()
                .unwrap_or_else(|| panic!("no live figures: {st}"))
                .iter()
                .map(|f| f["commands"].as_u64().unwrap())
                .collect();
            (
                commands,
                st["band"].clone(),
                st["estop"].clone(),
                st["state"].clone(),
            )
        })
        .collect()
}

#[test]
fn random_and_malformed_requests_are_refused_and_the_convoys_drive_on() {
    // More cases, never fewer than CI's.
    let cases: usize = env_or("CONVOY_API_FUZZ_CASES", CI_CASES).max(CI_CASES);
    let seed: u64 = env_or("CONVOY_API_FUZZ_SEED", 1);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let alpha = write(
        d,
        "alpha.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(2, None)),
    );
    // The seed law's gains are in the records' gain columns: the "gains unchanged" check.
    let beta = write(
        d,
        "beta.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[control]\nlaw = \"seed\"\n{}",
            chain_rovers(1, None)
        ),
    );
    let invalid_config = write(
        d,
        "invalid.toml",
        "[band]\ntoo_close = 20.0\ntoo_far = 10.0\n",
    );
    let not_toml = write(d, "not.toml", "this is [not = toml\n\u{1}");
    let mut serve = Serve::start(d, &[]);
    for (cfg, name) in [(&alpha, "alpha"), (&beta, "beta")] {
        let (status, body) = serve.call("POST", "/convoys", Some(json!({ "config": cfg })));
        assert_eq!(status, 201, "{name}: {body}");
    }
    let names = ["alpha", "beta"];
    let yard = Yard {
        convoys: vec![
            (
                "alpha".into(),
                alpha.clone(),
                vec!["Leader".into(), "Rover".into(), "Follower2".into()],
            ),
            (
                "beta".into(),
                beta.clone(),
                vec!["Leader".into(), "Rover".into()],
            ),
        ],
        token: serve.token.clone(),
        invalid_config,
        not_toml,
        dir: d.to_path_buf(),
    };
    let before = snapshot(&serve, &names);
    let t0 = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut kinds: std::collections::BTreeMap<&str, (usize, usize)> = Default::default();
    for i in 0..cases {
        let c = case(&mut rng, &yard);
        let raw = serve.raw(c.via, &c.bytes, c.hang_up);
        let k = kinds.entry(c.kind).or_default();
        k.0 += 1;
        if split_answer(&raw).is_none() {
            k.1 += 1;
        }
        if let Err(why) = judge(&c, &raw) {
            let log = serve.log();
            let noted: Vec<&str> = log
                .lines()
                .filter(|l| !l.contains("control API: refused"))
                .collect();
            panic!(
                "case {i} (seed {seed}), {} over {:?}: {why}\nrequest: {:?}\nthe same again: {:?}\nserve's log but its refusals:\n{}",
                c.kind,
                c.via,
                String::from_utf8_lossy(&c.bytes[..c.bytes.len().min(600)]),
                String::from_utf8_lossy(&serve.raw(c.via, &c.bytes, c.hang_up)),
                noted.join("\n")
            );
        }
        if i % 500 == 499 {
            assert!(serve.alive(), "serve died at case {i}:\n{}", serve.log());
        }
    }
    let took = t0.elapsed();
    assert!(serve.alive(), "serve died:\n{}", serve.log());
    eprintln!(
        "{cases} requests (seed {seed}) in {:.1} s; per kind (requests, closed without an answer): {kinds:?}",
        took.as_secs_f64()
    );

    // Untouched: still the two, running, not latched, the same band, every follower
    // commanded in the meantime (at least half the ticks the time allowed).
    let (status, list) = serve.call("GET", "/convoys", None);
    assert_eq!(status, 200);
    let listed: Vec<&str> = list["convoys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(listed, names, "{list}");
    let after = snapshot(&serve, &names);
    let ticks = took.as_secs_f64() / 0.1;
    for ((n, b), a) in names.iter().zip(&before).zip(&after) {
        assert_eq!(
            (&a.1, &a.2, &a.3),
            (&b.1, &json!(false), &json!("running")),
            "{n}"
        );
        for (cb, ca) in b.0.iter().zip(&a.0) {
            assert!(
                (ca - cb) as f64 >= 0.5 * ticks,
                "{n}: {} commands in {ticks:.0} ticks",
                ca - cb
            );
        }
    }
    let log = serve.log();
    for never in [
        "panicked",
        "set: taken",
        "reload:",
        "e-stop",
        "convoy stopped",
    ] {
        assert!(!log.contains(never), "{never:?} in the log:\n{log}");
    }
    // The records: the band and the seed law's gains the same from the first tick to the
    // last, and no tick held by a latch.
    for n in names {
        let (status, body) = serve.call("DELETE", &format!("/convoys/{n}"), None);
        assert_eq!(status, 200, "{body}");
    }
    for (n, rovers) in [("alpha", &["Rover", "Follower2"][..]), ("beta", &["Rover"])] {
        for r in rovers {
            let (h, rows) = read_csv(&d.join(format!("out/{n}/records/{r}.csv")));
            assert!(
                rows.len() as f64 >= 0.5 * ticks,
                "{n}/{r}: {} rows",
                rows.len()
            );
            let w = col(&h, "watchdog");
            assert!(rows.iter().all(|row| row[w] != "estop"), "{n}/{r} latched");
            for c in [
                "min_follower_distance",
                "max_follower_distance",
                "proportional_gain",
                "integral_gain",
                "derivative_gain",
            ] {
                let i = col(&h, c);
                assert!(
                    rows.iter().all(|row| row[i] == rows[0][i]),
                    "{n}/{r}: {c} changed"
                );
            }
        }
    }
}

/// Regression of a bug the fuzzing found: tiny_http 0.12 drained an unread body on drop
/// into `vec![0; remaining]`, the length the client announced, so a `Content-Length` past
/// what the machine can allocate aborted the whole daemon ("memory allocation of ... bytes
/// failed"), even unauthenticated on the TCP listener, whose 401 left the body unread. Our
/// own HTTP layer (`convoy::httpd`) answers 413 without reading or allocating it.
#[test]
fn a_content_length_past_memory_does_not_kill_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let mut serve = Serve::start(dir.path(), &[]);
    let bytes = request(
        "POST",
        "/convoys",
        &["Content-Length: 4981505845524803987".to_string()],
        b"{}",
    );
    for via in [Via::Tcp, Via::Unix] {
        let raw = serve.raw(via, &bytes, true);
        std::thread::sleep(std::time::Duration::from_millis(200));
        assert!(serve.alive(), "{via:?}: the daemon died:\n{}", serve.log());
        let (status, body) = split_answer(&raw).expect("no answer");
        let v: Value = serde_json::from_slice(body).expect("not JSON");
        assert_eq!(status, 413, "{v}");
        assert!(
            v["error"]
                .as_str()
                .is_some_and(|e| e.contains(&format!("over {MAX_BODY} bytes"))),
            "{v}"
        );
    }
}
