//! The controller: generated backstepping law, hand-written reference, identifier, valve limits.

pub mod identifier;
pub mod reference;
pub mod types;

pub use types::{Gains, Known, LawOutput, Params, Reference, State};
