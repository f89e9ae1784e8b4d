//! `convoy serve`'s one metrics endpoint (`--metrics-addr` or the config's `[daemon]
//! metrics_addr`): `/metrics` with every series of every convoy under a `convoy` label,
//! plus each convoy's state and e-stop latch; `/status` as `{"convoys": [status...]}`.
use std::fmt;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;
use prometheus_client::metrics::MetricType;

use super::{Service, STATES};
use crate::metrics::exposition::{self, Exposition, Format, Run};
use crate::metrics::http::Source;
use crate::metrics::Registry;

/// The service as a metrics source.
pub struct ServiceSource {
    svc: Arc<Service>,
    exposition: Exposition,
}

impl ServiceSource {
    pub fn new(svc: Arc<Service>) -> Self {
        Self {
            exposition: Exposition::of(Box::new(ServiceCollector(Arc::clone(&svc)))),
            svc,
        }
    }
}

impl Source for ServiceSource {
    fn metrics(&self, format: Format) -> String {
        self.exposition.text(format)
    }

    fn status_json(&self) -> Result<String, serde_json::Error> {
        let convoys: Vec<_> = self
            .svc
            .list()
            .iter()
            .filter_map(|c| self.svc.status(&c.name).ok())
            .collect();
        serde_json::to_string_pretty(&serde_json::json!({ "convoys": convoys }))
    }
}

/// Reads every convoy at each scrape.
struct ServiceCollector(Arc<Service>);

impl fmt::Debug for ServiceCollector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ServiceCollector")
    }
}

/// One convoy as a scrape sees it.
struct Seen {
    name: String,
    state: &'static str,
    estop: bool,
    registry: Option<Arc<Registry>>,
}

impl Collector for ServiceCollector {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        let seen: Vec<Seen> = {
            let mut convoys = self.0.convoys.lock();
            convoys
                .iter_mut()
                .map(|(name, c)| {
                    c.reap();
                    Seen {
                        name: name.clone(),
                        state: c.state_kind(),
                        estop: c.controls.estop.load(Ordering::SeqCst),
                        registry: c.registry.get().cloned(),
                    }
                })
                .collect()
        };
        encoder
            .encode_descriptor(
                "convoy_convoys",
                "Convoys the service holds.",
                None,
                MetricType::Gauge,
            )?
            .encode_gauge(&(seen.len() as u64))?;
        let mut family = encoder.encode_descriptor(
            "convoy_estop_latched",
            "1 while the convoy's e-stop is latched (every rover held stopped until release), else 0.",
            None,
            MetricType::Gauge,
        )?;
        for c in &seen {
            family
                .encode_family(&[("convoy", c.name.as_str())])?
                .encode_gauge(&u64::from(c.estop))?;
        }
        // A state set: one series per state, 1 for the one it is in.
        let mut family = encoder.encode_descriptor(
            "convoy_state",
            "1 for the state the convoy is in (starting, running, ended, failed), 0 for the others.",
            None,
            MetricType::Gauge,
        )?;
        for c in &seen {
            for s in STATES {
                family
                    .encode_family(&[("convoy", c.name.as_str()), ("state", s)])?
                    .encode_gauge(&u64::from(c.state == s))?;
            }
        }
        let runs: Vec<Run> = seen
            .iter()
            .filter_map(|c| {
                Some(Run {
                    labels: vec![("convoy", c.name.as_str())],
                    registry: c.registry.as_deref()?,
                })
            })
            .collect();
        exposition::encode_runs(&mut encoder, &runs)
    }
}
