//! The control API's listeners: a unix socket (mode 0600 in a 0700 runtime directory: the
//! file system says who may ask) and, when asked for, a loopback TCP address on which every
//! request must carry the bearer token the daemon wrote (mode 0600) at start. A non-loopback
//! address is refused; so is a body over [`MAX_BODY`] (413, by [`crate::httpd`], before it
//! is read).
use std::fs::OpenOptions;
use std::io::Write;
use std::net::{SocketAddr, TcpListener};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use rand::RngCore;
use tracing::{debug, info};

use crate::httpd::{self, Bind, Handler, Limits, Reply, Request, Response};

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

/// A running listener; dropping it stops its accept thread and ends its live streams.
pub struct Listener {
    pub at: String,
    _server: httpd::Server,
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
    spawn(
        Bind::Unix(listener),
        path.display().to_string(),
        Gate::Unix,
        svc,
    )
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
    let l = spawn(
        Bind::Tcp(listener),
        bound.to_string(),
        Gate::Token(Arc::new(token)),
        svc,
    )?;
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

/// Control requests being answered at once on one listener; more are answered 503 at once.
const MAX_IN_FLIGHT: usize = 16;

/// What a listener lets in: [`MAX_IN_FLIGHT`] control requests and [`super::live::MAX_LIVE`]
/// live views, each bounded apart so that a page left open never takes a control request's
/// place; past both (clients still sending their heads count) a connection is answered
/// 503 at once by the accept thread.
const LIMITS: Limits = Limits {
    max_connections: MAX_IN_FLIGHT + super::live::MAX_LIVE,
    max_body: MAX_BODY,
    read_deadline: httpd::READ_DEADLINE,
};

fn spawn(bind: Bind, at: String, gate: Gate, svc: Arc<Service>) -> Result<Listener, ListenError> {
    let name = match gate {
        Gate::Unix => "control-unix",
        Gate::Token(_) => "control-tcp",
    };
    // The live view's page and streams: a bound of their own (see `LIMITS`).
    let live = super::live::Live::new(
        match &gate {
            Gate::Unix => None,
            Gate::Token(t) => Some(Arc::clone(t)),
        },
        new_token,
    );
    let in_flight = Arc::new(AtomicUsize::new(0));
    // Each request on its connection's own thread: an `estop` must not wait behind a
    // `start` that is bringing a convoy up, or a `stop` that is writing its records.
    let handler: Arc<Handler> = Arc::new(move |request: Request| -> Reply {
        if super::live::wants(&request.target) {
            return live.answer(request, &svc);
        }
        if in_flight.fetch_add(1, Ordering::SeqCst) >= MAX_IN_FLIGHT {
            in_flight.fetch_sub(1, Ordering::SeqCst);
            return respond(&Answer::error(
                503,
                "too many requests in flight; try again",
            ));
        }
        // Given back on drop: a route that panicked does not keep its place.
        let _slot = super::live::Slot(Arc::clone(&in_flight));
        answer(&request, &gate, &svc)
    });
    let server = httpd::Server::start(bind, name, LIMITS, handler).map_err(ListenError::Thread)?;
    info!(%at, "control API listening");
    Ok(Listener {
        at,
        _server: server,
    })
}

/// Checks the gate, then hands the request to the routes.
fn answer(request: &Request, gate: &Gate, svc: &Service) -> Reply {
    let (method, url) = (request.method.as_str(), request.target.as_str());
    let a = match admit(request, gate) {
        Err(refused) => refused,
        Ok(()) => {
            svc.touch();
            api::handle(svc, method, url, &request.body)
        }
    };
    if a.status >= 400 {
        info!(%method, %url, status = a.status, error = a.body["error"].as_str().unwrap_or(""), "control API: refused");
    } else {
        debug!(%method, %url, status = a.status, "control API");
    }
    respond(&a)
}

fn respond(a: &Answer) -> Reply {
    let response = Response::json(a.status, &a.body);
    if a.status == 401 {
        return response.with_header("WWW-Authenticate", "Bearer").into();
    }
    response.into()
}

/// Whether the request may be handled, or the refusal. (Its body, at most [`MAX_BODY`],
/// was read by the server already: a refusal here leaves nothing unread to drain.)
fn admit(request: &Request, gate: &Gate) -> Result<(), Answer> {
    if let Gate::Token(token) = gate {
        let given = request.header("Authorization");
        let ok = given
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
    Ok(())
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
