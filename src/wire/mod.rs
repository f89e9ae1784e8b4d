//! The SimGen wire protocol: message syntax (`message`) and newline framing (`line`),
//! shared by the daemon's client side and the headless simulator's server side.
//!
//! See `docs/protocol.md` (our extensions, and SimGen's protocol as the original project
//! documented it). Everything here is pure except [`LineReader`], which
//! only wraps a caller-supplied `Read`.

pub mod line;
pub mod log_budget;
pub mod message;

pub use line::{LineBuffer, LineReader, ReadError};
pub use log_budget::LogBudget;
pub use message::{
    is_valid_instance, Action, Reply, Request, WireError, MAX_LINE_BYTES, WORLD_INSTANCE,
};
