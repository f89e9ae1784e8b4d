//! What a Supervisor reports of its run: the figures so far ([`Figures`], with the
//! time-to-collision bins) and, at the end, its row of the run summary.
use super::Supervisor;
use crate::band::Tally;
use crate::record::{RecordError, Recorder, SummaryRow};

/// Time-to-collision bins of the figures: ticks with a time to collision at most this, s.
pub const TTC_BINS_S: [f64; 3] = [0.5, 1.0, 1.5];

/// A follower's figures over the ticks so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    pub tally: Tally,
    /// Infinite before the first tick.
    pub min_distance: f64,
    pub spacing_rms: f64,
    /// Largest |distance - optimal|, 0 before the first tick.
    pub max_spacing_error: f64,
    /// The follower has a slot: the spacing figures are then those of the slot error
    /// (`min_distance` stays the distance to the leader).
    pub slotted: bool,
    /// Controlled ticks on which the safety filter changed the law's command.
    pub avoid_ticks: u64,
    /// Of those, the ticks in band (the rest of the in-band ticks are outside avoidance).
    pub avoid_in_band_ticks: u64,
    /// Controlled ticks with a time to collision within each of [`TTC_BINS_S`].
    pub ttc_ticks: [u64; 3],
}

impl Supervisor {
    /// The figures so far, without flushing anything.
    pub fn figures(&self) -> Figures {
        Figures {
            tally: self.score.tally(0),
            min_distance: self.min_distance(),
            spacing_rms: self.score.spacing_rms(0),
            max_spacing_error: self.score.max_spacing_error,
            slotted: self.slot.is_some(),
            avoid_ticks: self.avoid_ticks,
            avoid_in_band_ticks: self.avoid_in_band_ticks,
            ttc_ticks: self.ttc_ticks,
        }
    }

    /// Closest distance to the leader over the ticks the law drove; infinite before one.
    fn min_distance(&self) -> f64 {
        if self.slot.is_some() {
            self.min_leader_distance
        } else {
            self.score.min_distance
        }
    }

    /// Flushes the records and returns the run's figures.
    pub fn finish(mut self) -> (SummaryRow, Result<(), RecordError>) {
        let flushed = self.recorder.as_mut().map_or(Ok(()), Recorder::flush);
        let min = if self.min_distance().is_finite() {
            self.min_distance()
        } else {
            0.0
        };
        let row = SummaryRow::new(
            &self.rows.rover,
            &self.rows.leader,
            &self.score.tally(0),
            min,
            self.score.spacing_rms(0),
            self.rows.gains,
        )
        .with_health(self.health);
        let row = SummaryRow {
            contacts: self.contacts_total,
            ..row
        };
        let row = match &self.metrics {
            Some(m) => row.with_timing(&m.snapshot()),
            None => row,
        };
        (row, flushed)
    }
}
