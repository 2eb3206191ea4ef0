//! The controller: generated backstepping law, hand-written reference, identifier, valve limits.

pub mod identifier;
pub mod law;
pub mod limits;
pub mod reference;
pub mod step;
pub mod types;

pub use law::{Evaluation, LawStatus, evaluate, plant_rhs};
pub use types::{Gains, Known, LawOutput, Params, Reference, State};
