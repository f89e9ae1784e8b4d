//! What a Supervisor takes from outside its pair: the service's e-stop latch and a
//! reload's gains and band, a re-link to another leader (`[zenoh] relink`), and the
//! leader's pose carried forward to now when it crossed a network.
use std::sync::Arc;

use tracing::{info, warn};

use super::estop::{EstopFlag, Latch, Retune};
use super::relink::{Liveness, Relink};
use super::watchdog::stamp_ns_per_sim_s;
use super::{slot_law, Supervisor};
use crate::clock::Stamp;
use crate::config::{Config, RoverId};
use crate::control::trail::Trail;
use crate::control::Controller;
use crate::record::GainColumns;

impl Supervisor {
    /// From now on, while its leader's liveliness token is gone, the follower follows the
    /// next live rover ahead with its band moved out (`[zenoh] relink`). Not for a follower
    /// in a slot: a formation's places are not a chain's.
    pub fn attach_relink(&mut self, cfg: &Config, liveness: Arc<dyn Liveness>) {
        if self.slot.is_none() {
            let law = slot_law(&cfg.control.law, false);
            self.relink = Some((Relink::new(cfg, self.id(), liveness), law));
        }
    }

    /// A change of the rover followed, if the liveliness tokens call for one: a new law
    /// (from rest, as after a watchdog stop) on the band of the new gap.
    pub(super) fn take_relink(&mut self, now: Stamp) {
        let Some((relink, law)) = &mut self.relink else {
            return;
        };
        let (board, stale) = (&self.board, self.stale_after_ns);
        let fresh = |id: RoverId| {
            board
                .read(id)
                .is_some_and(|p| p.sampled_ns > 0 && now.ns.saturating_sub(p.sampled_ns) <= stale)
        };
        let Some(switch) = relink.choose(fresh) else {
            return;
        };
        warn!(
            rover = %self.rows.rover,
            from = %self.rows.leader,
            to = %switch.name,
            skipped = switch.skipped,
            too_close = switch.band.too_close,
            too_far = switch.band.too_far,
            "relink: following another rover"
        );
        self.leader = switch.leader;
        self.rows.leader = switch.name;
        self.rows.band = switch.band;
        self.optimal = switch.band.optimal();
        self.controller = Controller::new(law, self.optimal, self.rows.period_s);
        self.forget_trail();
    }

    /// A new leader: the path among rocks it steers by is that leader's from now on, not
    /// the old one's.
    pub(super) fn forget_trail(&mut self) {
        if let Some(t) = self.trail.as_mut() {
            *t = Trail::new();
        }
    }

    /// From now on the law sees its leader's pose carried forward by the pose's age, at
    /// its speed along its heading ([`predict::to_now`](super::predict::to_now)): a pose
    /// from another host is a network's delay old, or more when a segment was retransmitted.
    pub fn predict_to_now(&mut self, cfg: &Config) {
        self.predict_ns_per_s = Some(stamp_ns_per_sim_s(cfg));
    }

    /// From now on every command is STOP while `flag` is set (the service's e-stop).
    pub fn attach_estop(&mut self, flag: EstopFlag) {
        self.latch = Some(Latch::new(flag));
    }

    /// From now on gains and band published on `retune` are taken at the next tick.
    pub fn attach_retune(&mut self, retune: Arc<Retune>) {
        self.retune = Some((retune, 0));
    }

    /// New gains and band, if a reload published them: a new law (from rest, as after a
    /// watchdog stop) and the band its rows are scored and recorded against.
    pub(super) fn take_retune(&mut self) {
        let Some((retune, seen)) = &mut self.retune else {
            return;
        };
        let Some((generation, law, band)) = retune.newer_than(*seen) else {
            return;
        };
        *seen = generation;
        self.controller = Controller::new(&law, band.optimal(), self.rows.period_s);
        self.rows.gains = GainColumns::of(&law);
        self.rows.band = band;
        self.optimal = band.optimal();
        info!(rover = %self.rows.rover, law = law.name(), too_close = band.too_close, too_far = band.too_far, "reload: new gains and band in effect");
    }
}
