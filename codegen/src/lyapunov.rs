//! The Lyapunov monitor of the law: V = Σ e_i²/(2ρ_i) and its derivative predicted along the model
//! with the current estimates, dV/dt = Σ ∂V/∂x_i·f_i(x, θ̂, u) + Σ_k ∂V/∂r_k·r_{k+1}.
//!
//! u stays the model's input symbol, so the prediction can be evaluated at the command actually
//! applied (after limits), not only at the law's u; at the law's u and with exact estimates it is
//! −Σ e_i² (law.md). A controller compares the two to see when the design's guarantee is lost.
//!
//! This module knows nothing about Rust tokens.

use crate::backstep::{self, Law};
use crate::expr::{Arena, Id};
use crate::schedule::{self, Program};

/// V and its predicted derivative.
#[derive(Clone, Debug)]
pub struct Monitor {
    /// V = Σ e_i²/(2ρ_i).
    pub v: Id,
    /// dV/dt along f(x, θ̂, u), u the input symbol.
    pub v_dot: Id,
    /// Outputs `v`, `v_dot`. States, input and reference vary; estimates, known constants and
    /// gains are parameters.
    pub program: Program,
}

/// Derives the monitor of `law` (derived into `ar`).
pub fn derive(ar: &mut Arena, law: &Law) -> Monitor {
    let low = &law.lowered;
    let half = ar.num(0.5);
    let terms: Vec<Id> = law
        .e
        .iter()
        .zip(&low.gains)
        .map(|(&e, &rho)| {
            let e2 = ar.pow(e, 2);
            let inv = ar.pow(rho, -1);
            ar.mul(&[half, e2, inv])
        })
        .collect();
    let v = ar.add(&terms);
    // e_n holds α_{n−1}, which reads r_0…r_{n−1}: the derivative needs r_n, the last reference
    // symbol, which `time_derivative` seeds as the derivative of r_{n−1}. The law's own sweep,
    // so that the α̇ it formed are the same nodes.
    let v_dot = backstep::time_derivative(ar, low, v, law.sweep);
    let varying: Vec<Id> = low.states.iter().chain([&low.input]).chain(&low.reference).copied().collect();
    let outputs = vec![("v".to_string(), v), ("v_dot".to_string(), v_dot)];
    let program = schedule::schedule_owned(ar, outputs, &varying, schedule::Options::default());
    Monitor { v, v_dot, program }
}
