//! The headless simulator: world model, rover dynamics, Leader behaviour, and its TCP server.
pub mod contact;
pub mod frame;
pub mod leader;
pub mod plants;
pub mod rover;
pub mod scene;
pub mod script;
pub mod server;
pub mod world;

pub use server::{SimHandle, SimOptions};
pub use world::{ContactEvent, World, PHYSICS_STEP_S};
