//! The controller: generated backstepping laws, hand-written reference, identifier, valve limits.
//!
//! Every model file of `models/` is generated into [`models`]: a zero-sized model type
//! implementing [`model::Model`] and its named structs. The paper's model is re-exported at the
//! crate root ([`Ehs`], [`State`], [`Params`], …) because the hand-written parts (the reference
//! law, the identifier's regression) describe that model.

pub mod adaptive;
pub mod identifier;
pub mod law;
pub mod limits;
pub mod math;
pub mod model;
pub mod monitor;
pub mod reference;
pub mod step;

/// The generated code of each model: every `models/*.model` file (a file added there is
/// generated, documented from its leading comment and registered on the next build) and the
/// test fixtures (hidden), from the registry `build.rs` writes (`OUT_DIR/models.rs`).
/// [`models::NAMES`] lists the models, and `with_model!(name, f(args…))` calls a generic
/// function with the model type of a name.
pub mod models {
    include!(concat!(env!("OUT_DIR"), "/models.rs"));

    /// The published model, frozen (`tests/fixtures/ehs_published.model`, a copy of
    /// `models/ehs.model` as law.md gives it): the types of the code written by hand for it, the
    /// reference law ([`crate::reference`]) and the paper's identifier ([`crate::identifier`]),
    /// so that editing `models/ehs.model` (a parameter more, a state renamed) never breaks
    /// their build; [`crate::reference::describes`] tells whether the edited model still is
    /// this one.
    pub mod published {
        pub use super::ehs_published::*;
    }
}

pub use law::{Evaluation, LawStatus, evaluate, plant_rhs};
pub use model::{JacobianValues, LawValues, Model, Vector};
pub use models::ehs::{Ehs, Gains, Known, LawOutput, Params, Reference, State};
