//! The plant's Jacobians ∂f/∂x (n×n) and ∂f/∂u (n) along the model's right-hand side f(x, θ, u),
//! for linearising the plant about a trajectory (the horizon filter's prediction).
//!
//! Exact derivatives in the arena and their scheduled program; this module knows nothing about
//! Rust tokens or how the linearisation is used.

use crate::expr::{Arena, Id};
use crate::model::Lowered;
use crate::schedule::{self, Program};

/// ∂f/∂x and ∂f/∂u of a lowered model.
#[derive(Clone, Debug)]
pub struct Jacobian {
    /// `dfdx[i][j]` = ∂f_i/∂x_j (0-based). A strict-feedback chain has zeros above the first
    /// superdiagonal; they are kept, as constant 0, so the matrix is dense and uniform.
    pub dfdx: Vec<Vec<Id>>,
    /// `dfdu[i]` = ∂f_i/∂u (0 except for the last equation).
    pub dfdu: Vec<Id>,
    /// Outputs `dfdx_{i}_{j}` (row-major) then `dfdu_{i}`, indices 1-based as `f1…fn` are. States
    /// and input vary; estimates and known constants are parameters. Zero entries are constant
    /// outputs and cost no operation.
    pub program: Program,
}

/// Derives ∂f/∂x and ∂f/∂u of `low` (lowered into `ar`).
pub fn derive(ar: &mut Arena, low: &Lowered) -> Jacobian {
    let dfdx: Vec<Vec<Id>> = low.rhs.iter().map(|&f| low.states.iter().map(|&x| ar.diff(f, x)).collect()).collect();
    let dfdu: Vec<Id> = low.rhs.iter().map(|&f| ar.diff(f, low.input)).collect();
    let mut outputs: Vec<(String, Id)> = Vec::new();
    for (i, row) in dfdx.iter().enumerate() {
        for (j, &d) in row.iter().enumerate() {
            outputs.push((format!("dfdx_{}_{}", i + 1, j + 1), d));
        }
    }
    for (i, &d) in dfdu.iter().enumerate() {
        outputs.push((format!("dfdu_{}", i + 1), d));
    }
    let varying: Vec<Id> = low.states.iter().chain([&low.input]).copied().collect();
    let program = schedule::schedule_owned(ar, outputs, &varying, schedule::Options::default());
    Jacobian { dfdx, dfdu, program }
}
