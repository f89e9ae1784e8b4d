//! The live view of `convoy serve`: `/live` (one page, `live.html`, the replay's look),
//! `/live/events` (server-sent events: a snapshot of every convoy [`EVERY`]) and
//! `/live/snapshot` (one snapshot as JSON), on both listeners of the control API.
//!
//! A browser cannot put an `Authorization` header on an `EventSource`, so on the TCP
//! listener the page is opened once as `/live?token=TOKEN`: that answer sets a cookie
//! holding a view key (random, made at start, not the token: it opens the live view only,
//! never the control routes, which take the bearer token alone) and redirects to `/live`,
//! so the token leaves the address bar. A request whose `Host` is not a loopback name is
//! refused, so a web page that rebinds its own name to 127.0.0.1 reads nothing. A stream
//! holds its connection (and its thread) for as long as it is watched, at most
//! [`MAX_LIVE`] at once, and ends when its client goes (the next write fails or times
//! out) or the listener stops.
use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use tracing::{debug, info, warn};

use crate::httpd::{Reply, Request, Response};

use super::Service;

const PAGE: &str = include_str!("live.html");

/// How often a stream sends a snapshot: the default control period, fast enough to look
/// smooth, and a few kilobytes a second per convoy.
pub const EVERY: Duration = Duration::from_millis(100);

/// Live requests (pages and streams) being answered at once on one listener; more are
/// refused with 503 rather than given a thread each.
pub const MAX_LIVE: usize = 8;

/// Who may watch on one listener.
#[derive(Clone)]
enum Access {
    /// The unix socket: its file mode already decided.
    Open,
    /// The TCP listener: the bearer token, or the cookie `/live?token=` set.
    Token {
        token: Arc<String>,
        view_key: Arc<String>,
        /// Unique per `serve`: cookies do not keep ports apart, and two daemons on one
        /// host must not overwrite each other's.
        cookie: Arc<String>,
    },
}

/// The live routes of one listener, with its count of requests in flight.
pub struct Live {
    access: Access,
    open: Arc<AtomicUsize>,
}

/// A live path: everything under `/live` is answered here, not by the control routes.
pub fn wants(url: &str) -> bool {
    let path = url.split('?').next().unwrap_or("");
    path == "/live" || path.starts_with("/live/")
}

/// Holds one slot of [`MAX_LIVE`] until dropped, however the request ends.
/// One place of a bounded count, given back on drop (even when what holds it panics).
pub(super) struct Slot(pub(super) Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Live {
    /// For a listener without a token (`None`: the unix socket) or with one.
    pub fn new(token: Option<Arc<String>>, new_key: impl Fn() -> String) -> Self {
        let access = match token {
            None => Access::Open,
            Some(token) => {
                // The cookie's name from a key of its own: the name is no secret.
                let id = new_key();
                Access::Token {
                    cookie: Arc::new(format!("convoy_live_{}", &id[..id.len().min(12)])),
                    view_key: Arc::new(new_key()),
                    token,
                }
            }
        };
        Self {
            access,
            open: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// Answers a live request (on its connection's thread: a stream lasts as long as it
    /// is watched, and holds a slot of [`MAX_LIVE`] until it ends), or refuses it when
    /// [`MAX_LIVE`] are in flight already.
    pub fn answer(&self, request: Request, svc: &Arc<Service>) -> Reply {
        if self.open.fetch_add(1, Ordering::SeqCst) >= MAX_LIVE {
            self.open.fetch_sub(1, Ordering::SeqCst);
            return error(
                503,
                &format!("{MAX_LIVE} live views are open on this listener already; close one"),
            )
            .into();
        }
        let slot = Slot(Arc::clone(&self.open));
        route(request, &self.access, svc, slot)
    }
}

fn error(status: u16, message: &str) -> Response {
    Response::error(status, message)
}

/// The value of `name` in the query `a=1&b=2`.
fn query_value<'a>(url: &'a str, name: &str) -> Option<&'a str> {
    let query = url.split_once('?')?.1;
    query
        .split('&')
        .find_map(|kv| kv.strip_prefix(name)?.strip_prefix('='))
}

/// `Host: 127.0.0.1:7400`, `localhost:7400`, `[::1]:7400` (any loopback address).
fn loopback_host(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(n, _)| n),
    };
    name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// The cookie `name` among `Cookie: a=1; b=2`.
fn cookie_value<'a>(cookies: &'a str, name: &str) -> Option<&'a str> {
    cookies
        .split(';')
        .find_map(|kv| kv.trim().strip_prefix(name)?.strip_prefix('='))
}

/// What a request on the TCP listener is let do.
enum Admit {
    Yes,
    /// The token in the query: set the cookie and send the browser to `/live`.
    SetCookie,
    No(Response),
}

fn admit(request: &Request, url: &str, path: &str, access: &Access) -> Admit {
    let Access::Token {
        token,
        view_key,
        cookie,
    } = access
    else {
        return Admit::Yes;
    };
    if !request.header("Host").is_some_and(loopback_host) {
        return Admit::No(error(
            403,
            "the live view answers only a loopback Host (127.0.0.1, [::1] or localhost)",
        ));
    }
    let bearer = request
        .header("Authorization")
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|t| super::http::same(t.trim().as_bytes(), token.as_bytes()));
    let cookie_ok = request
        .header("Cookie")
        .and_then(|c| cookie_value(c, cookie))
        .is_some_and(|v| super::http::same(v.as_bytes(), view_key.as_bytes()));
    if bearer || cookie_ok {
        return Admit::Yes;
    }
    match query_value(url, "token") {
        // The page moves the token into its cookie; a stream or a snapshot (curl) just
        // answers.
        Some(t) if super::http::same(t.as_bytes(), token.as_bytes()) => {
            if path == "/live" || path == "/live/" {
                Admit::SetCookie
            } else {
                Admit::Yes
            }
        }
        Some(_) => Admit::No(error(401, "wrong token in /live?token=")),
        None => Admit::No(error(
            401,
            "open /live?token=TOKEN once, with the token from the daemon's token file; the page keeps a cookie for the rest (or send `Authorization: Bearer TOKEN`)",
        )),
    }
}

fn route(request: Request, access: &Access, svc: &Arc<Service>, slot: Slot) -> Reply {
    let url = request.target.as_str();
    // Never log the query: it may hold the token.
    let path = request.path();
    if request.method != "GET" {
        return error(
            405,
            &format!(
                "{} is not allowed on {path}; the live view is GET only",
                request.method
            ),
        )
        .into();
    }
    match admit(&request, url, path, access) {
        Admit::No(a) => {
            info!(%path, status = a.status, "live view: refused");
            return a.into();
        }
        Admit::SetCookie => {
            if let Access::Token {
                view_key, cookie, ..
            } = access
            {
                return Response::new(303, "text/plain; charset=utf-8", "see /live\n")
                    .with_header("Location", "/live")
                    .with_header(
                        "Set-Cookie",
                        format!("{cookie}={view_key}; Path=/live; HttpOnly; SameSite=Strict"),
                    )
                    .with_header("Cache-Control", "no-store")
                    .with_header("Referrer-Policy", "no-referrer")
                    .into();
            }
        }
        Admit::Yes => {}
    }
    match path {
        "/live" | "/live/" => Response::new(200, "text/html; charset=utf-8", PAGE)
            .with_header("Cache-Control", "no-store")
            .with_header("Referrer-Policy", "no-referrer")
            // The page needs nothing but its own inline script and style and its own
            // stream.
            .with_header(
                "Content-Security-Policy",
                "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'; img-src data:",
            )
            .into(),
        "/live/snapshot" => {
            let body = serde_json::to_string(&svc.live_snapshot(0)).unwrap_or_default();
            Response::new(200, "application/json", body + "\n")
                .with_header("Cache-Control", "no-store")
                .into()
        }
        "/live/events" => {
            let svc = Arc::clone(svc);
            Reply::Stream {
                head: Response::new(200, "text/event-stream", "")
                    .with_header("Cache-Control", "no-store"),
                body: Box::new(move |w, stopping| {
                    let _slot = slot;
                    stream(w, &svc, stopping);
                }),
            }
        }
        _ => error(
            404,
            &format!("no live route {path:?}; they are /live, /live/events, /live/snapshot"),
        )
        .into(),
    }
}

/// Sends a snapshot every [`EVERY`] until the client goes or the listener stops. Each is
/// flushed as it is written: an event must reach the page when it is sent.
fn stream(w: &mut dyn Write, svc: &Service, stopping: &AtomicBool) {
    if w.write_all(b"retry: 1000\n\n")
        .and_then(|()| w.flush())
        .is_err()
    {
        return;
    }
    debug!("live view: a stream opened");
    let mut seq = 0u64;
    while !stopping.load(Ordering::SeqCst) {
        seq += 1;
        let json = match serde_json::to_string(&svc.live_snapshot(seq)) {
            Ok(j) => j,
            Err(e) => {
                warn!(error = %e, "live view: cannot encode a snapshot");
                break;
            }
        };
        let sent = w
            .write_all(format!("data: {json}\n\n").as_bytes())
            .and_then(|()| w.flush());
        if sent.is_err() {
            break;
        }
        std::thread::sleep(EVERY);
    }
    debug!(snapshots = seq, "live view: a stream closed");
}

/// Every convoy now, as a stream sends it.
#[derive(Debug, Serialize)]
pub struct Snapshot {
    /// Counts the snapshots of one stream (0 for `/live/snapshot`).
    pub seq: u64,
    pub unix_ms: u64,
    pub convoys: Vec<ConvoyNow>,
}

#[derive(Debug, Serialize)]
pub struct ConvoyNow {
    pub name: String,
    pub state: String,
    pub estop: bool,
    pub period_ms: f64,
    pub too_close: f64,
    pub too_far: f64,
    pub rovers: Vec<RoverNow>,
    /// Rovers the convoy does not drive but keeps clear of (`[watch]`: its intruders, a
    /// rover at a human's wheel), each while its filters still avoid it.
    pub watched: Vec<WatchedNow>,
}

#[derive(Debug, Serialize)]
pub struct WatchedNow {
    pub name: String,
    pub pose: PoseNow,
}

#[derive(Debug, Serialize)]
pub struct RoverNow {
    pub name: String,
    /// Whom it follows now; `None` for the Leader, a standby rover and one that left.
    pub leader: Option<String>,
    /// `leader`, `standby`, or a follower's role now (`following`, `joining`,
    /// `making_room`, `relinked`, `leaving`, `left`).
    pub role: &'static str,
    /// `None` until the rover's first pose is on the board.
    pub pose: Option<PoseNow>,
    /// Followers: the latest distance to the leader and its band state.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_state: Option<&'static str>,
    /// Followers: contacts with another rover so far (embedded or lockstep simulator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contacts: Option<u64>,
    /// Followers: what the safety filter did at the latest tick (`none`, `slowing`,
    /// `steering`, `stopped`), absent before the law's first tick.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub avoid: Option<&'static str>,
}

#[derive(Debug, Serialize)]
pub struct PoseNow {
    pub x: f64,
    pub z: f64,
    /// Compass degrees, clockwise from +z.
    pub heading: f64,
    pub speed: f64,
    /// How old the pose is, ms.
    pub age_ms: f64,
}

/// Millimetres and hundredths of a degree are plenty on screen and keep events small.
fn round(v: f64, per_unit: f64) -> f64 {
    (v * per_unit).round() / per_unit
}

impl PoseNow {
    fn of(p: &crate::board::Pose, board: &crate::board::Board) -> PoseNow {
        PoseNow {
            x: round(p.x, 1000.0),
            z: round(p.z, 1000.0),
            heading: round(p.heading_deg, 100.0),
            speed: round(p.speed, 1000.0),
            age_ms: round(board.age(p).as_secs_f64() * 1000.0, 10.0),
        }
    }
}

impl Service {
    /// What the live view shows of every convoy now: read from the pose boards (lock-free)
    /// and each follower's metrics, never waiting on a Supervisor.
    pub fn live_snapshot(&self, seq: u64) -> Snapshot {
        let unix_ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        let mut convoys = self.convoys.lock();
        let convoys = convoys
            .iter_mut()
            .map(|(name, c)| {
                c.reap();
                let board = c.controls.board.get();
                // Who is in the convoy and whom each follows: the lineup now, not the
                // config it started with.
                let rovers = c
                    .lineup_now()
                    .into_iter()
                    .map(|r| {
                        let pose = board.and_then(|b| {
                            let p = b.read(c.cfg.topology.by_name(&r.rover)?.id)?;
                            Some(PoseNow::of(&p, b))
                        });
                        let (distance, band_state, contacts, avoid) = match &r.metrics {
                            Some(m) => m.with_state(|s| {
                                (
                                    s.distance.is_finite().then(|| round(s.distance, 1000.0)),
                                    s.band_state.map(|b| b.as_str()),
                                    Some(s.contacts),
                                    s.avoid,
                                )
                            }),
                            None => (None, None, None, None),
                        };
                        RoverNow {
                            // A rover that left is bound to no leader any more.
                            leader: if r.in_convoy() {
                                r.leader.clone()
                            } else {
                                None
                            },
                            name: r.rover,
                            role: r.role,
                            pose,
                            distance,
                            band_state,
                            contacts,
                            avoid,
                        }
                    })
                    .collect();
                // A watcher stamps its poses on the run's clock, the pose board's.
                let watched = match (board, c.controls.roster.get().and_then(|r| r.watched())) {
                    (Some(b), Some(w)) => w
                        .latest(b.now_ns())
                        .into_iter()
                        .map(|(name, p)| WatchedNow {
                            name: name.to_string(),
                            pose: PoseNow::of(&p, b),
                        })
                        .collect(),
                    _ => Vec::new(),
                };
                let band = c.band_now();
                ConvoyNow {
                    name: name.clone(),
                    state: c.state(),
                    estop: c.controls.estop.load(Ordering::SeqCst),
                    period_ms: c.cfg.control.period_s * 1000.0,
                    too_close: band.too_close,
                    too_far: band.too_far,
                    rovers,
                    watched,
                }
            })
            .collect();
        Snapshot {
            seq,
            unix_ms,
            convoys,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_paths_and_nothing_else() {
        for yes in ["/live", "/live?token=abc", "/live/events", "/live/snapshot"] {
            assert!(wants(yes), "{yes}");
        }
        for no in ["/liver", "/convoys", "/", "/estop?x=/live"] {
            assert!(!wants(no), "{no}");
        }
    }

    #[test]
    fn only_loopback_hosts() {
        for yes in [
            "127.0.0.1:7400",
            "127.0.0.1",
            "localhost:1",
            "LOCALHOST",
            "[::1]:7400",
            "127.1.2.3:80",
        ] {
            assert!(loopback_host(yes), "{yes}");
        }
        for no in [
            "evil.example:7400",
            "10.0.0.1:7400",
            "localhost.evil.example",
            "[::2]:1",
            "",
        ] {
            assert!(!loopback_host(no), "{no}");
        }
    }

    #[test]
    fn queries_and_cookies() {
        assert_eq!(query_value("/live?a=1&token=xyz", "token"), Some("xyz"));
        assert_eq!(query_value("/live?tokens=1", "token"), None);
        assert_eq!(query_value("/live", "token"), None);
        assert_eq!(
            cookie_value("a=1; convoy_live_x=k", "convoy_live_x"),
            Some("k")
        );
        assert_eq!(cookie_value("convoy_live_xy=k", "convoy_live_x"), None);
    }

    #[test]
    fn an_empty_service_has_an_empty_snapshot() {
        let d = tempfile::tempdir().unwrap();
        let svc = Service::new(d.path().to_path_buf(), None);
        let s = svc.live_snapshot(3);
        assert_eq!((s.seq, s.convoys.len()), (3, 0));
        assert!(s.unix_ms > 0);
    }

    #[test]
    fn the_page_is_self_contained() {
        for banned in ["src=", "href=", "http:", "https:", "@import", "url("] {
            assert!(!PAGE.contains(banned), "the page refers to {banned}");
        }
        assert!(PAGE.contains("new EventSource('/live/events')"));
    }
}
