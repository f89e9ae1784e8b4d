//! The distance band a follower must stay in, where a distance falls in it, and the tally of
//! a follower's ticks: one copy for the daemon's Supervisors, the tuner's episodes in SIMD
//! lanes, the metrics and the referee.
use crate::real::Real;

/// The distance band a follower must stay in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    pub too_close: f64,
    pub too_far: f64,
}

/// Where a distance falls relative to the band.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BandState {
    InBand,
    TooFar,
    TooClose,
}

impl BandState {
    pub fn as_str(self) -> &'static str {
        match self {
            BandState::InBand => "in_band",
            BandState::TooFar => "too_far",
            BandState::TooClose => "too_close",
        }
    }
}

impl Band {
    pub fn optimal(&self) -> f64 {
        (self.too_close + self.too_far) / 2.0
    }

    /// Too close below the band, too far above it, in band otherwise (a NaN distance too).
    pub fn classify(&self, distance: f64) -> BandState {
        match self.classify_lanes(distance) {
            (true, _) => BandState::TooClose,
            (_, true) => BandState::TooFar,
            _ => BandState::InBand,
        }
    }

    /// [`Band::classify`] on lanes: which lanes are too close, which too far.
    #[inline(always)]
    pub fn classify_lanes<R: Real>(&self, distance: R) -> (R::Mask, R::Mask) {
        let close = distance.lt(R::splat(self.too_close));
        let far = !close & distance.gt(R::splat(self.too_far));
        (close, far)
    }
}

impl Default for Band {
    fn default() -> Self {
        Self {
            too_close: 12.0,
            too_far: 15.0,
        }
    }
}

/// How many ticks a follower spent in each band state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tally {
    pub in_band: u64,
    pub too_far: u64,
    pub too_close: u64,
}

impl Tally {
    pub fn add(&mut self, state: BandState) {
        match state {
            BandState::InBand => self.in_band += 1,
            BandState::TooFar => self.too_far += 1,
            BandState::TooClose => self.too_close += 1,
        }
    }

    pub fn ticks(&self) -> u64 {
        self.in_band + self.too_far + self.too_close
    }

    fn pct(&self, n: u64) -> f64 {
        match self.ticks() {
            0 => 0.0,
            t => 100.0 * n as f64 / t as f64,
        }
    }

    pub fn in_band_pct(&self) -> f64 {
        self.pct(self.in_band)
    }
    pub fn too_far_pct(&self) -> f64 {
        self.pct(self.too_far)
    }
    pub fn too_close_pct(&self) -> f64 {
        self.pct(self.too_close)
    }
}

/// A follower's figures over the ticks a law drove it: the band tally, the closest
/// distance and the spacing error's sum of squares, on lanes (one per episode in the tuner,
/// `f64` in a Supervisor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score<R: Real = f64> {
    /// Ticks in each band state, counted in each lane (exact below 2^53).
    pub in_band: R,
    pub too_far: R,
    pub too_close: R,
    /// Infinite before the first tick.
    pub min_distance: R,
    /// Sum of squared spacing errors (distance - optimal), for the RMS.
    spacing_sq_sum: R,
    /// Largest |distance - optimal| so far (0 before the first tick): the L-infinity
    /// measure of string stability, beside the RMS.
    pub max_spacing_error: R,
    pub ticks: u64,
}

impl<R: Real> Default for Score<R> {
    fn default() -> Self {
        let zero = R::splat(0.0);
        Self {
            in_band: zero,
            too_far: zero,
            too_close: zero,
            min_distance: R::splat(f64::INFINITY),
            spacing_sq_sum: zero,
            max_spacing_error: zero,
            ticks: 0,
        }
    }
}

impl<R: Real> Score<R> {
    /// Counts one tick at `distance` with `spacing_error`; returns the lanes that were too
    /// close and too far, as [`Band::classify_lanes`].
    #[inline(always)]
    pub fn add(&mut self, band: &Band, distance: R, spacing_error: R) -> (R::Mask, R::Mask) {
        let (close, far) = band.classify_lanes(distance);
        let (zero, one) = (R::splat(0.0), R::splat(1.0));
        self.too_close += R::select(close, one, zero);
        self.too_far += R::select(far, one, zero);
        self.in_band += R::select(close | far, zero, one);
        self.min_distance = self.min_distance.min(distance);
        self.spacing_sq_sum += spacing_error * spacing_error;
        self.max_spacing_error = self.max_spacing_error.max(spacing_error.abs());
        self.ticks += 1;
        (close, far)
    }

    /// The tally of one lane.
    pub fn tally(&self, lane: usize) -> Tally {
        Tally {
            in_band: self.in_band.lane(lane) as u64,
            too_far: self.too_far.lane(lane) as u64,
            too_close: self.too_close.lane(lane) as u64,
        }
    }

    /// Root mean square of the spacing error in one lane; 0 before the first tick.
    pub fn spacing_rms(&self, lane: usize) -> f64 {
        match self.ticks {
            0 => 0.0,
            n => (self.spacing_sq_sum.lane(lane) / n as f64).sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_edges_are_in_band_and_nan_is_not_counted_as_close_or_far() {
        let b = Band::default();
        assert_eq!(b.classify(12.0), BandState::InBand);
        assert_eq!(b.classify(15.0), BandState::InBand);
        assert_eq!(b.classify(11.99), BandState::TooClose);
        assert_eq!(b.classify(15.01), BandState::TooFar);
        assert_eq!(b.classify(f64::NAN), BandState::InBand);
    }

    #[test]
    fn a_score_on_lanes_counts_each_lane_as_a_scalar_score_would() {
        type W = crate::real::Wide<4>;
        let b = Band::default();
        let distances = [[10.0, 13.0, 16.0, 12.5], [13.0, 11.0, 14.0, 20.0]];
        let mut lanes = Score::<W>::default();
        let mut alone: Vec<Score> = vec![Score::default(); W::LANES];
        for ds in distances {
            let d = W::from_fn(|i| ds[i % 4]);
            lanes.add(&b, d, d - W::splat(13.5));
            for (i, s) in alone.iter_mut().enumerate() {
                let (close, far) = s.add(&b, ds[i % 4], ds[i % 4] - 13.5);
                let state = b.classify(ds[i % 4]);
                assert_eq!(close, state == BandState::TooClose);
                assert_eq!(far, state == BandState::TooFar);
            }
        }
        for (i, s) in alone.iter().enumerate() {
            assert_eq!(lanes.tally(i), s.tally(0));
            assert_eq!(lanes.min_distance.lane(i), s.min_distance);
            assert_eq!(lanes.spacing_rms(i), s.spacing_rms(0));
        }
        assert_eq!(
            alone[0].tally(0),
            Tally {
                in_band: 1,
                too_far: 0,
                too_close: 1
            }
        );
    }
}
