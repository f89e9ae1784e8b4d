//! The metrics endpoint: `/metrics` (Prometheus text or OpenMetrics) and `/status` (JSON) on a loopback address.
use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;

use tracing::info;

use crate::httpd::{self, Bind, Handler, Limits, Request, Response};

use super::exposition::{self, Exposition, Format};
use super::Registry;

#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("cannot serve metrics on {addr}: {message}")]
    Bind { addr: SocketAddr, message: String },
    #[error("cannot start the metrics thread: {0}")]
    Thread(std::io::Error),
}

/// What an endpoint serves: `convoy run`'s one registry, or `convoy serve`'s convoys.
pub trait Source: Send + Sync + 'static {
    /// `/metrics` in `format`.
    fn metrics(&self, format: Format) -> String;
    /// `/status`, pretty JSON.
    fn status_json(&self) -> Result<String, serde_json::Error>;
}

/// One run's registry, as `convoy run` serves it.
struct RunSource {
    registry: Arc<Registry>,
    exposition: Exposition,
}

impl Source for RunSource {
    fn metrics(&self, format: Format) -> String {
        self.exposition.text(format)
    }

    fn status_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(&exposition::status(&self.registry))
    }
}

/// What the endpoint lets in: a scrape is a GET without a body; a few scrapers at once.
const LIMITS: Limits = Limits {
    max_connections: 16,
    max_body: 4096,
    read_deadline: httpd::READ_DEADLINE,
};

/// A running endpoint; dropping it stops the server.
pub struct MetricsServer {
    addr: SocketAddr,
    _server: httpd::Server,
}

impl MetricsServer {
    /// Binds `addr` (port 0 picks one) and serves `registry` until dropped.
    pub fn start(addr: SocketAddr, registry: Arc<Registry>) -> Result<MetricsServer, MetricsError> {
        let exposition = Exposition::new(Arc::clone(&registry));
        Self::serve(
            addr,
            Arc::new(RunSource {
                registry,
                exposition,
            }),
        )
    }

    /// Binds `addr` (port 0 picks one) and serves `source` until dropped.
    pub fn serve(addr: SocketAddr, source: Arc<dyn Source>) -> Result<MetricsServer, MetricsError> {
        let bind_error = |e: std::io::Error| MetricsError::Bind {
            addr,
            message: e.to_string(),
        };
        let listener = TcpListener::bind(addr).map_err(bind_error)?;
        let bound = listener.local_addr().map_err(bind_error)?;
        let handler: Arc<Handler> = Arc::new(move |r: Request| answer(&r, &*source).into());
        let server = httpd::Server::start(Bind::Tcp(listener), "metrics-http", LIMITS, handler)
            .map_err(MetricsError::Thread)?;
        info!(addr = %bound, "metrics endpoint: /metrics (Prometheus), /status (JSON)");
        Ok(MetricsServer {
            addr: bound,
            _server: server,
        })
    }

    /// The address it listens on, with the port it was given.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

fn answer(request: &Request, source: &dyn Source) -> Response {
    // The query string, if any, does not choose anything.
    match request.path() {
        "/metrics" => {
            let format = Format::negotiate(request.header("Accept"));
            Response::new(200, format.content_type(), source.metrics(format))
        }
        "/status" => match source.status_json() {
            Ok(json) => Response::new(200, "application/json", json),
            Err(e) => Response::new(500, "text/plain; charset=utf-8", format!("{e}\n")),
        },
        _ => Response::new(
            404,
            "text/plain; charset=utf-8",
            "not found: try /metrics or /status\n",
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Threading;
    use crate::metrics::FollowerMetrics;
    use std::io::{Read, Write};
    use std::net::TcpStream;
    use std::time::{Duration, Instant};

    fn get(addr: SocketAddr, path: &str) -> String {
        get_with(addr, path, "")
    }

    /// A GET with extra header lines (each ending in CRLF).
    fn get_with(addr: SocketAddr, path: &str, headers: &str) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\n{headers}Connection: close\r\n\r\n"
        )
        .unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        text
    }

    #[test]
    fn serves_metrics_status_and_404_over_tcp() {
        let reg = Arc::new(Registry {
            started: Instant::now(),
            period_s: 0.1,
            threading: Threading::Threaded,
            lockstep: false,
            followers: vec![Arc::new(FollowerMetrics::new(
                "Rover",
                "Leader",
                100_000_000,
            ))],
            joined: Default::default(),
        });
        let server = MetricsServer::start("127.0.0.1:0".parse().unwrap(), reg).unwrap();
        let addr = server.addr();
        assert_ne!(addr.port(), 0);
        let m = get(addr, "/metrics");
        assert!(m.starts_with("HTTP/1.1 200"), "{m}");
        assert!(m.contains("text/plain; version=0.0.4"), "{m}");
        assert!(
            m.contains("convoy_follower_commands_total{rover=\"Rover\",leader=\"Leader\"} 0"),
            "{m}"
        );
        assert!(!m.contains("# EOF"), "{m}");
        // What a Prometheus server sends: OpenMetrics first.
        let om = get_with(
            addr,
            "/metrics",
            "Accept: application/openmetrics-text;version=1.0.0;q=0.5,text/plain;version=0.0.4;q=0.3\r\n",
        );
        assert!(
            om.contains("Content-Type: application/openmetrics-text; version=1.0.0"),
            "{om}"
        );
        assert!(om.ends_with("# EOF\n"), "{om}");
        assert!(
            om.contains("convoy_follower_commands_total{rover=\"Rover\",leader=\"Leader\"} 0"),
            "{om}"
        );
        let s = get(addr, "/status?pretty");
        assert!(
            s.contains("application/json") && s.contains("\"rover\": \"Rover\""),
            "{s}"
        );
        assert!(get(addr, "/nope").starts_with("HTTP/1.1 404"));
        drop(server);
        // The server's own accept thread lets go of the socket shortly after.
        let deadline = Instant::now() + Duration::from_secs(5);
        while TcpStream::connect(addr).is_ok() {
            assert!(Instant::now() < deadline, "still listening 5 s after drop");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
