//! The control API's listeners: a unix socket (mode 0600 in a 0700 runtime directory: the
//! file system says who may ask) and, when asked for, a loopback TCP address on which every
//! request must carry the bearer token the daemon wrote (mode 0600) at start. A non-loopback
//! address is refused; so is a body over [`MAX_BODY`].
use std::fs::OpenOptions;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use rand::RngCore;
use tiny_http::{Header, Response, Server};
use tracing::{debug, info, warn};

use super::api::{self, Answer, MAX_BODY};
use super::Service;

#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error(
        "the control API listens on loopback only, not {0}: anything on it could drive the rovers"
    )]
    NotLoopback(SocketAddr),
    #[error("another convoy serve answers on {0} already")]
    InUse(PathBuf),
    #[error("cannot listen on {at}: {cause}")]
    Bind { at: String, cause: String },
    #[error("cannot write the token file {path}: {cause}")]
    Token {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("cannot start the control API thread: {0}")]
    Thread(std::io::Error),
}

/// Who may ask on a listener.
#[derive(Clone)]
enum Gate {
    /// The socket's file mode decides.
    Unix,
    /// `Authorization: Bearer TOKEN`.
    Token(Arc<String>),
}

/// A running listener; dropping it stops its thread (and removes the socket file).
pub struct Listener {
    pub at: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn bind_error(at: impl ToString, cause: impl ToString) -> ListenError {
    ListenError::Bind {
        at: at.to_string(),
        cause: cause.to_string(),
    }
}

/// Listens on the unix socket `path`, creating its directory (0700) if missing; a stale
/// socket file (nobody answers on it) is replaced, a live one refused.
pub fn listen_unix(path: &Path, svc: Arc<Service>) -> Result<Listener, ListenError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.exists() {
            std::fs::create_dir_all(dir).map_err(|e| bind_error(dir.display(), e))?;
            std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
                .map_err(|e| bind_error(dir.display(), e))?;
        }
    }
    if path.exists() {
        if UnixStream::connect(path).is_ok() {
            return Err(ListenError::InUse(path.to_path_buf()));
        }
        std::fs::remove_file(path).map_err(|e| bind_error(path.display(), e))?;
    }
    let listener = UnixListener::bind(path).map_err(|e| bind_error(path.display(), e))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
        .map_err(|e| bind_error(path.display(), e))?;
    let server =
        Server::from_listener(listener, None).map_err(|e| bind_error(path.display(), e))?;
    spawn(server, path.display().to_string(), Gate::Unix, svc)
}

/// Listens on a loopback TCP address with a fresh bearer token written to `token_file`
/// (mode 0600); returns the listener (its `at` has the port given) and the token.
pub fn listen_tcp(
    addr: SocketAddr,
    token_file: &Path,
    svc: Arc<Service>,
) -> Result<(Listener, SocketAddr), ListenError> {
    if !addr.ip().is_loopback() {
        return Err(ListenError::NotLoopback(addr));
    }
    let token = new_token();
    write_token(token_file, &token)?;
    let listener = TcpListener::bind(addr).map_err(|e| bind_error(addr, e))?;
    let bound = listener.local_addr().map_err(|e| bind_error(addr, e))?;
    let server = Server::from_listener(listener, None).map_err(|e| bind_error(addr, e))?;
    let l = spawn(server, bound.to_string(), Gate::Token(Arc::new(token)), svc)?;
    Ok((l, bound))
}

/// 32 random bytes from the OS, in hex.
pub(super) fn new_token() -> String {
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes the token readable by the owner only, whatever the file was before.
fn write_token(path: &Path, token: &str) -> Result<(), ListenError> {
    let err = |cause| ListenError::Token {
        path: path.to_path_buf(),
        cause,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.exists() {
            std::fs::create_dir_all(dir).map_err(err)?;
            std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(err)?;
        }
    }
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .map_err(err)?;
    // An existing file keeps its mode on open: make it the owner's only before writing.
    f.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(err)?;
    writeln!(f, "{token}").map_err(err)
}

fn spawn(
    server: Server,
    at: String,
    gate: Gate,
    svc: Arc<Service>,
) -> Result<Listener, ListenError> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let name = match gate {
        Gate::Unix => "control-unix",
        Gate::Token(_) => "control-tcp",
    };
    let thread =
        crate::thread::spawn_named(name.to_string(), move || serve(&server, &gate, &svc, &s))
            .map_err(ListenError::Thread)?;
    info!(%at, "control API listening");
    Ok(Listener {
        at,
        stop,
        thread: Some(thread),
    })
}

/// Requests in flight at once on one listener; more are answered 503 at once.
const MAX_IN_FLIGHT: usize = 16;

fn serve(server: &Server, gate: &Gate, svc: &Arc<Service>, stop: &AtomicBool) {
    let in_flight = Arc::new(AtomicUsize::new(0));
    // The live view's page and streams: threads and a bound of their own, so that a page
    // left open never takes a control request's place.
    let live = super::live::Live::new(
        match gate {
            Gate::Unix => None,
            Gate::Token(t) => Some(Arc::clone(t)),
        },
        new_token,
    );
    while !stop.load(Ordering::SeqCst) {
        let request = match server.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(r)) => r,
            Ok(None) => continue,
            Err(e) => {
                warn!(error = %e, "control API: accept failed");
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        if super::live::wants(request.url()) {
            live.take(request, svc);
            continue;
        }
        // Each request on its own thread: an `estop` must not wait behind a `start` that
        // is bringing a convoy up, or a `stop` that is writing its records.
        if in_flight.fetch_add(1, Ordering::SeqCst) >= MAX_IN_FLIGHT {
            in_flight.fetch_sub(1, Ordering::SeqCst);
            respond(
                request,
                &Answer::error(503, "too many requests in flight; try again"),
            );
            continue;
        }
        let (gate, svc, n) = (gate.clone(), Arc::clone(svc), Arc::clone(&in_flight));
        let spawned = crate::thread::spawn_named("control-request".to_string(), move || {
            answer(request, &gate, &svc);
            n.fetch_sub(1, Ordering::SeqCst);
        });
        if let Err(e) = spawned {
            in_flight.fetch_sub(1, Ordering::SeqCst);
            warn!(error = %e, "control API: cannot start a request thread");
        }
    }
}

/// Checks the gate and the body's size, then hands the request to the routes.
fn answer(mut request: tiny_http::Request, gate: &Gate, svc: &Service) {
    let method = request.method().as_str().to_string();
    let url = request.url().to_string();
    let a = match admit(&mut request, gate) {
        Err(refused) => refused,
        Ok(body) => {
            svc.touch();
            api::handle(svc, &method, &url, &body)
        }
    };
    if a.status >= 400 {
        info!(%method, %url, status = a.status, error = a.body["error"].as_str().unwrap_or(""), "control API: refused");
    } else {
        debug!(%method, %url, status = a.status, "control API");
    }
    respond(request, &a);
}

fn respond(request: tiny_http::Request, a: &Answer) {
    let mut response = Response::from_string(format!("{}\n", a.body)).with_status_code(a.status);
    if let Ok(h) = Header::from_bytes("Content-Type", "application/json") {
        response = response.with_header(h);
    }
    if a.status == 401 {
        if let Ok(h) = Header::from_bytes("WWW-Authenticate", "Bearer") {
            response = response.with_header(h);
        }
    }
    if let Err(e) = request.respond(response) {
        debug!(error = %e, "control API: the client went away");
    }
}

/// The request's body if it may be handled, or the refusal.
fn admit(request: &mut tiny_http::Request, gate: &Gate) -> Result<Vec<u8>, Answer> {
    if let Gate::Token(token) = gate {
        let given = request
            .headers()
            .iter()
            .find(|h| h.field.equiv("Authorization"))
            .map(|h| h.value.as_str().to_string());
        let ok = given
            .as_deref()
            .and_then(|v| v.strip_prefix("Bearer "))
            .is_some_and(|t| same(t.trim().as_bytes(), token.as_bytes()));
        if !ok {
            let why = if given.is_some() {
                "wrong bearer token"
            } else {
                "no bearer token: send `Authorization: Bearer TOKEN` with the token from the daemon's token file"
            };
            return Err(Answer::error(401, why));
        }
    }
    if request.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(too_big());
    }
    let mut body = Vec::new();
    if let Err(e) = request
        .as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut body)
    {
        return Err(Answer::error(400, format!("cannot read the body: {e}")));
    }
    if body.len() > MAX_BODY {
        return Err(too_big());
    }
    Ok(body)
}

fn too_big() -> Answer {
    Answer::error(
        413,
        format!("the body is over {MAX_BODY} bytes; a request is a small JSON object"),
    )
}

/// Compares in time that does not depend on where the first difference is.
pub(super) fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_loopback_address_is_refused_before_anything_is_written() {
        let d = tempfile::tempdir().unwrap();
        let token = d.path().join("token");
        let svc = Arc::new(Service::new(d.path().to_path_buf(), None));
        let e = listen_tcp("0.0.0.0:0".parse().unwrap(), &token, svc)
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("loopback only, not 0.0.0.0:0"),
            "{e}"
        );
        assert!(!token.exists());
    }

    #[test]
    fn tokens_compare_whole() {
        assert!(same(b"abc", b"abc"));
        assert!(!same(b"abc", b"abd") && !same(b"abc", b"ab"));
        assert_eq!(new_token().len(), 64);
        assert_ne!(new_token(), new_token());
    }
}
