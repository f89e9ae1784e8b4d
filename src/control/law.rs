//! Which law a Supervisor runs, and its gains: owned here, beside the laws; the config
//! only parses and validates them.
use super::PredictiveGains;

/// Gains and geometry of the original Python controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedGains {
    pub k_p: f64,
    pub k_i: f64,
    pub k_d: f64,
    pub growth: f64,
    pub mid: f64,
    pub coeff: f64,
    pub v_max: f64,
    pub wheel_radius: f64,
    pub axle_length: f64,
}

impl Default for SeedGains {
    /// The original project's best gains.
    fn default() -> Self {
        Self {
            k_p: 30.0,
            k_i: 0.5,
            k_d: 0.1,
            growth: 10.0,
            mid: 1.0,
            coeff: 3.0,
            v_max: 100.0,
            wheel_radius: 0.5,
            axle_length: 2.8,
        }
    }
}

/// Which control law a Supervisor runs, with its gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawConfig {
    Seed(SeedGains),
    Predictive(PredictiveGains),
}

impl LawConfig {
    pub fn name(&self) -> &'static str {
        match self {
            LawConfig::Seed(_) => "seed",
            LawConfig::Predictive(_) => "predictive",
        }
    }
}
