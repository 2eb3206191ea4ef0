//! The controller: generated backstepping law, hand-written reference, identifier, valve limits.

pub mod identifier;
pub mod law;
pub mod reference;
pub mod step;
pub mod types;

pub use law::{evaluate, plant_rhs, Evaluation, LawStatus};
pub use types::{Gains, Known, LawOutput, Params, Reference, State};
