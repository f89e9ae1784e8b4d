//! Benchmarks that print figures: the chain run threaded against sequential, and the simulator's throughput.
//!
//! - [`chain`]: `convoy bench chain`, one `convoy run` child per case, with the ratios.
//! - [`sim`]: `convoy bench sim`, GPS requests per second the simulator serves.
//! - [`resources`]: CPU time and peak RSS of a process.
//! - [`machine`]: the CPU model and the SIMD level built for and present.
//! - [`zenoh`]: `convoy bench zenoh`, a pose's round trip and throughput between two hosts.
pub mod chain;
pub mod machine;
pub mod resources;
pub mod sim;
pub mod zenoh;
