//! `convoy serve`: the control API's listeners and the service's convoys, until SIGINT or
//! SIGTERM (every convoy stopped, its records written); SIGHUP reloads the config given.
//! Under systemd (`Type=notify`) it says READY=1 once it serves, STOPPING=1 when it
//! stops, and pings the watchdog at half of `WATCHDOG_USEC` while its main loop runs.
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use sd_notify::NotifyState;
use tracing::{error, info, warn};

use super::args::ServeArgs;
use super::{bad, emit, runtime, validate, Failure};
use crate::metrics::http::MetricsServer;
use crate::service::metrics::ServiceSource;
use crate::service::{self, http, Service};

/// `convoy serve`, validated.
pub struct ServeJob {
    config: Option<PathBuf>,
    deadman: Option<Duration>,
    socket: PathBuf,
    tcp: Option<SocketAddr>,
    token_file: PathBuf,
    out: PathBuf,
    metrics_addr: Option<SocketAddr>,
}

impl ServeJob {
    pub fn new(a: ServeArgs) -> Result<Self, Failure> {
        let (deadman, config_metrics) = match &a.config {
            Some(p) => {
                let d = validate::load(p)?.daemon;
                (d.deadman, d.metrics_addr)
            }
            None => (None, None),
        };
        let metrics_addr = match &a.metrics_addr {
            Some(t) => Some(
                crate::config::metrics_addr("--metrics-addr", t).map_err(|e| bad(e.to_string()))?,
            ),
            None => config_metrics,
        };
        let tcp = a
            .tcp
            .as_deref()
            .map(|t| {
                let addr: SocketAddr = t.parse().map_err(|_| {
                    bad(format!("--tcp {t:?}: not an address such as 127.0.0.1:7400"))
                })?;
                if !addr.ip().is_loopback() {
                    return Err(bad(format!(
                        "--tcp {addr}: the control API listens on loopback only (127.0.0.1 or ::1): anything on it could drive the rovers"
                    )));
                }
                Ok(addr)
            })
            .transpose()?;
        // Absolute, as `ctl start` sends it: a reload finds the convoys started from it.
        let config = a
            .config
            .map(|p| std::path::absolute(&p).map_err(|e| bad(format!("{}: {e}", p.display()))))
            .transpose()?;
        Ok(Self {
            config,
            deadman,
            socket: a.socket.unwrap_or_else(service::default_socket),
            tcp,
            token_file: a.token_file.unwrap_or_else(service::default_token_file),
            // Absolute, so that the paths `ctl` prints mean the same from anywhere.
            out: std::path::absolute(&a.out)
                .map_err(|e| bad(format!("--out {}: {e}", a.out.display())))?,
            metrics_addr,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        let (shutdown, reload) = install_signals()?;
        let svc = Arc::new(Service::new(self.out.clone(), self.deadman));
        let unix = http::listen_unix(&self.socket, Arc::clone(&svc))
            .map_err(runtime("cannot start the control API"))?;
        emit(&format!("control unix {}\n", unix.at));
        let tcp = match self.tcp {
            Some(addr) => {
                let (l, bound) = http::listen_tcp(addr, &self.token_file, Arc::clone(&svc))
                    .map_err(runtime("cannot start the control API"))?;
                emit(&format!(
                    "control tcp {bound} token {}\n",
                    self.token_file.display()
                ));
                Some(l)
            }
            None => None,
        };
        if let Some(path) = &self.config {
            let started = svc.start(path, None);
            if let Err(e) = started {
                svc.stop_all();
                return Err(Failure::Runtime(
                    anyhow::Error::new(e).context("cannot start the config's convoy"),
                ));
            }
        }
        // Lives until the service stops; dropping it stops the endpoint.
        let _metrics = match self.metrics_addr {
            Some(addr) => {
                let m = MetricsServer::serve(addr, Arc::new(ServiceSource::new(Arc::clone(&svc))))
                    .map_err(runtime("cannot start the metrics endpoint"))?;
                emit(&format!("metrics http://{}/metrics\n", m.addr()));
                Some(m)
            }
            None => None,
        };
        info!(deadman = ?self.deadman, "convoy serve ready");
        notify(&[NotifyState::Ready, NotifyState::Status("serving")]);
        // The watchdog pings come from the main loop: a loop that hangs stops them.
        let ping_every = sd_notify::watchdog_enabled().map(|w| w / 2);
        let mut pinged = Instant::now();
        while !shutdown.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
            if ping_every.is_some_and(|every| pinged.elapsed() >= every) {
                notify(&[NotifyState::Watchdog]);
                pinged = Instant::now();
            }
            svc.check_deadman();
            if reload.swap(false, Ordering::SeqCst) {
                self.reload(&svc);
            }
        }
        info!("signal received: stopping every convoy");
        notify(&[
            NotifyState::Stopping,
            NotifyState::Status("stopping every convoy"),
        ]);
        // No new requests while the convoys stop.
        drop(tcp);
        drop(unix);
        svc.stop_all();
        Ok(())
    }

    /// SIGHUP: the config file read again and applied (topology through join and leave,
    /// then gains and band: `Service::reload`); an invalid one, or one join and leave
    /// cannot reach, is refused with the error logged and every convoy left as it was.
    fn reload(&self, svc: &Service) {
        let Some(path) = &self.config else {
            info!("SIGHUP: no config to reload (serve was started without one)");
            return;
        };
        match crate::config::load(path) {
            Err(e) => {
                error!(error = %e, "SIGHUP: the config is refused; every convoy runs on unchanged")
            }
            Ok(cfg) => match svc.reload(path, &cfg) {
                Ok(done) => {
                    info!(convoys = ?done.applied, config = %path.display(), "SIGHUP: topology, gains and band applied");
                    if !done.failed.is_empty() {
                        error!(convoys = ?done.failed, "SIGHUP: these convoys run on unchanged");
                    }
                }
                Err(e) => {
                    error!(error = %e, "SIGHUP: the config is refused; every convoy runs on unchanged")
                }
            },
        }
    }
}

/// Tells systemd (when `NOTIFY_SOCKET` is set; nothing otherwise). A failure is logged:
/// the service runs on, and systemd's own timeout says the rest.
fn notify(states: &[NotifyState]) {
    if let Err(e) = sd_notify::notify(states) {
        warn!(error = %e, "cannot notify systemd (NOTIFY_SOCKET)");
    }
}

/// SIGINT/SIGTERM set the first flag (a second one exits at once with 130); SIGHUP the
/// second.
fn install_signals() -> Result<(Arc<AtomicBool>, Arc<AtomicBool>), Failure> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let shutdown = Arc::new(AtomicBool::new(false));
    let reload = Arc::new(AtomicBool::new(false));
    let register = || -> std::io::Result<()> {
        for sig in [SIGINT, SIGTERM] {
            // Registered first, so it sees the flag as it was before this signal.
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&shutdown))?;
            signal_hook::flag::register(sig, Arc::clone(&shutdown))?;
        }
        signal_hook::flag::register(SIGHUP, Arc::clone(&reload))?;
        Ok(())
    };
    register().map_err(runtime("cannot install the signal handlers"))?;
    Ok((shutdown, reload))
}
