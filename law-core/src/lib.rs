//! The backstepping law of `controller/models/ehs.model`, generated with `libm` math into a
//! `#![no_std]` crate: it compiles against `core` alone, which is what a valve controller without
//! an operating system needs. Same generator, same model file, same straight-line program as
//! `controller::models::ehs`; only sqrt, exp, |·| and copysign come from `libm`.
//! `tests/no_std.rs` at the workspace root checks the two agree.
//!
//! Raw values, no checks: the checks (non-finite input, sqrt domain, singular D) are
//! `controller::evaluate`'s, to be ported with it.
#![no_std]
#![forbid(unsafe_code)]

#[allow(missing_docs)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/ehs.rs"));
}

pub use generated::{Ehs, Gains, INPUT, Known, LawOutput, Params, Reference, State, law, plant};
// What codegen derives beside the law: regressors with their blocks, Jacobians, Lyapunov monitor.
pub use generated::{BLOCKS, Block, Jacobian, Lyapunov, REGRESSION_ERROR, Regressors, jacobian, lyapunov, regressors};
// The distinct regressor signals an identifier filters, and where each regressor value comes from.
pub use generated::{SIGNAL_USES_INPUT, SOURCES, STATE_SIGNALS, Signals, Source, signals};
