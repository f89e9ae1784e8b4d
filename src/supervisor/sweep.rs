//! A follower's scan (`[safety] scan`): the `scan()` it asks each tick, the ranges read
//! and the hits its filter remembers; a simulator that never answers it is not asked again.
use tracing::{debug, warn};

use super::exchange::{count, values, TickError};
use super::Supervisor;
use crate::link::Link;
use crate::safety::scan::ScanMemory;
use crate::sim::scene::SCAN_RAYS;
use crate::wire::Request;

/// A follower's sweep (`[safety] scan`): what it asks, this tick's reading, and the hits
/// its filter remembers.
pub(super) struct Sweep {
    pub(super) request: Request,
    /// This tick's ranges, from the sample phase (or an episode's World), until `decide`.
    pub(super) ranges: Option<[f64; SCAN_RAYS]>,
    /// The ranges the last decided tick had, for its row.
    pub(super) last: Option<[f64; SCAN_RAYS]>,
    pub(super) memory: ScanMemory,
    /// The simulator has answered `scan()` at least once.
    pub(super) answered: bool,
    /// It failed to answer before it ever had: it has no such action (real SimGen), and
    /// is not asked again.
    pub(super) refused: bool,
}

impl Supervisor {
    /// This tick's `scan()` ranges, read by whoever drives the Supervisor without a link (an
    /// in-process episode, from its World); ignored with `[safety] scan` off.
    pub fn set_scan(&mut self, ranges: [f64; SCAN_RAYS]) {
        if let Some(sweep) = self.sweep.as_mut() {
            sweep.ranges = Some(ranges);
        }
    }

    /// Reads the reply to this tick's `scan()`, already asked. A failure costs this tick's
    /// scan (and is counted), never the tick; one before any answer at all means the
    /// simulator has no such action (real SimGen leaves it unanswered): it is said once,
    /// and the follower carries on without the scan, on the board's poses alone.
    pub(super) fn read_scan(&mut self, link: &mut Link, scan: &Request) {
        let read = link
            .reply(scan)
            .map_err(TickError::from)
            .and_then(|r| values::<SCAN_RAYS>(&r.values, "scan()"));
        let Some(sweep) = self.sweep.as_mut() else {
            return;
        };
        match read {
            Ok(ranges) => {
                sweep.ranges = Some(ranges);
                sweep.answered = true;
            }
            Err(e) if !sweep.answered => {
                sweep.refused = true;
                warn!(rover = %self.rows.rover, error = %e, "the simulator does not answer scan(): carrying on without it (poses and known obstacles only)");
                count(&mut self.health, link, &Err::<(), _>(e));
            }
            Err(e) => {
                debug!(rover = %self.rows.rover, error = %e, "no scan this tick");
                count(&mut self.health, link, &Err::<(), _>(e));
            }
        }
    }
}
