//! The simulator's contact count (`contacts()`, asked only of a simulator known to be
//! ours), read after each command into the row's `contacts` column and the run's total.
use tracing::{debug, info};

use super::exchange::{count, values, TickError};
use super::Supervisor;
use crate::link::Link;

impl Supervisor {
    /// Reads the simulator's contact count, when it is ours. A failure costs this tick's
    /// `contacts` column (and is counted), never the tick: the pose is what control needs.
    pub(super) fn read_contacts(&mut self, link: &mut Link) {
        self.tick_contacts = None;
        let Some(req) = &self.contacts_request else {
            return;
        };
        let read = link
            .request(req)
            .map_err(TickError::from)
            .and_then(|r| values::<1>(&r.values, "contacts()"));
        match read {
            Ok([n]) if n >= 0.0 => {
                let n = n as u64;
                // The first reading is the baseline (a simulator may have run before this
                // daemon); one restarted under us counts from 0 again.
                let last = self.contacts_seen.filter(|&l| l <= n).unwrap_or(n);
                let new = n - last;
                if new > 0 {
                    info!(rover = %self.rows.rover, contacts = new, so_far = self.contacts_total + new, "contact with another rover");
                }
                self.contacts_total += new;
                if let (true, Some(m)) = (new > 0, &self.metrics) {
                    m.on_contacts(new);
                }
                self.tick_contacts = Some(new);
                self.contacts_seen = Some(n);
            }
            Ok(_) => self.health.bad_replies += 1,
            Err(e) => {
                debug!(rover = %self.rows.rover, error = %e, "no contact count this tick");
                count(&mut self.health, link, &Err::<(), _>(e));
            }
        }
    }
}
