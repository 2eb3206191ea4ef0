//! The controller: generated backstepping laws, hand-written reference, identifier, valve limits.
//!
//! Every model file listed in `build.rs` is generated into [`models`]: a zero-sized model type
//! implementing [`model::Model`] and its named structs. The paper's model is re-exported at the
//! crate root ([`Ehs`], [`State`], [`Params`], …) because the hand-written parts (the reference
//! law, the identifier's regression) describe that model.

pub mod adaptive;
pub mod identifier;
pub mod law;
pub mod limits;
pub mod model;
pub mod monitor;
pub mod reference;
pub mod step;

/// The generated code of each model (`OUT_DIR/<model>.rs`, from `build.rs`).
pub mod models {
    /// The paper's electrohydraulic servo (`models/ehs.model`).
    pub mod ehs {
        include!(concat!(env!("OUT_DIR"), "/ehs.rs"));
    }
    /// A second-order example chain (`models/second_order.model`).
    pub mod second_order {
        include!(concat!(env!("OUT_DIR"), "/second_order.rs"));
    }
    /// The second plant: an armature-controlled DC motor (`models/dc_motor.model`).
    pub mod dc_motor {
        include!(concat!(env!("OUT_DIR"), "/dc_motor.rs"));
    }
    /// A third-order example chain (`models/third_order.model`).
    pub mod third_order {
        include!(concat!(env!("OUT_DIR"), "/third_order.rs"));
    }
    /// Test fixture: the paper model with every declaration reordered
    /// (`tests/fixtures/ehs_reordered.model`); the reorder tests run it beside [`ehs`].
    #[doc(hidden)]
    pub mod ehs_reordered {
        include!(concat!(env!("OUT_DIR"), "/ehs_reordered.rs"));
    }
    /// Test fixture: [`second_order`] with one more estimated parameter
    /// (`tests/fixtures/second_order_plus.model`).
    #[doc(hidden)]
    pub mod second_order_plus {
        include!(concat!(env!("OUT_DIR"), "/second_order_plus.rs"));
    }
    /// Test fixture: the paper model with a Coulomb-like load `wc·tanh(x2/0.5)`
    /// (`tests/fixtures/ehs_coulomb.model`).
    #[doc(hidden)]
    pub mod ehs_coulomb {
        include!(concat!(env!("OUT_DIR"), "/ehs_coulomb.rs"));
    }
    /// Test fixture: the paper model with the pressure gain written `wa * wa`, not linear in
    /// `wa`: law and plant, but `REGRESSION_ERROR` instead of regressors
    /// (`tests/fixtures/ehs_wa_squared.model`).
    #[doc(hidden)]
    pub mod ehs_wa_squared {
        include!(concat!(env!("OUT_DIR"), "/ehs_wa_squared.rs"));
    }
    /// Test fixture: [`second_order`] with its damping in both equations, a regression block of
    /// two states (`tests/fixtures/coupled.model`).
    #[doc(hidden)]
    pub mod coupled {
        include!(concat!(env!("OUT_DIR"), "/coupled.rs"));
    }
    /// The published model, frozen (`tests/fixtures/ehs_published.model`, a copy of
    /// `models/ehs.model` as law.md gives it): the types of the code written by hand for it, the
    /// reference law ([`crate::reference`]) and the paper's identifier ([`crate::identifier`]),
    /// so that editing `models/ehs.model` (a parameter more, a state renamed) never breaks
    /// their build; [`crate::reference::describes`] tells whether the edited model still is
    /// this one.
    pub mod published {
        include!(concat!(env!("OUT_DIR"), "/ehs_published.rs"));
    }
    /// Test fixture: sqrt, ln and a division that simplification removes, whose domain the
    /// law still checks (`tests/fixtures/domain_guards.model`).
    #[doc(hidden)]
    pub mod domain_guards {
        include!(concat!(env!("OUT_DIR"), "/domain_guards.rs"));
    }
}

pub use law::{Evaluation, LawStatus, evaluate, plant_rhs};
pub use model::{JacobianValues, LawValues, Model, Vector};
pub use models::ehs::{Ehs, Gains, Known, LawOutput, Params, Reference, State};
