//! The generated backstepping law of any model behind a checked API: non-finite inputs, the
//! sqrt/ln domain and the singular point D → 0 are reported as a [`LawStatus`], never as a NaN
//! command. No allocation, no panic.

use crate::model::{LawValues, Model, Vector};

/// |D| below `D_MIN_RATIO·|∂f_n/∂u|` (for the paper: |1 − ∂α3/∂x4| < 1e-3) is treated as
/// singular: u = −c0/D would amplify every error in c0 more than a thousandfold.
pub const D_MIN_RATIO: f64 = 1e-3;

/// Whether a law evaluation may be sent to the valve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LawStatus {
    Ok,
    /// An input (state, estimate, constant, gain or reference) is NaN or infinite.
    NonFiniteInput,
    /// A sqrt argument is negative or a ln argument not positive (for the paper:
    /// Ps − x3·sigm(x4) < 0, g is not real), or a divisor of the model that simplification
    /// cancelled (`q / q`) is zero: the model, as written, is undefined there.
    SqrtDomain,
    /// |D| ≤ D_MIN_RATIO·|∂f_n/∂u|, both finite: the affine equation for u has (almost) no solution.
    SingularD,
    /// The inputs were finite but an output overflowed (e.g. g = 0 or an estimate wa = 0).
    NonFiniteOutput,
}

impl LawStatus {
    /// Short machine-readable reason, as printed by `ehs law`.
    pub fn as_str(self) -> &'static str {
        match self {
            LawStatus::Ok => "ok",
            LawStatus::NonFiniteInput => "non-finite-input",
            LawStatus::SqrtDomain => "sqrt-domain",
            LawStatus::SingularD => "singular-D",
            LawStatus::NonFiniteOutput => "non-finite-output",
        }
    }
}

/// Raw law values and whether they are usable.
pub struct Evaluation<M: Model = crate::Ehs> {
    pub out: M::Output,
    pub status: LawStatus,
}

impl<M: Model> Clone for Evaluation<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M: Model> Copy for Evaluation<M> {}
impl<M: Model> PartialEq for Evaluation<M> {
    fn eq(&self, o: &Self) -> bool {
        self.out == o.out && self.status == o.status
    }
}
impl<M: Model> core::fmt::Debug for Evaluation<M> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Evaluation").field("out", &self.out).field("status", &self.status).finish()
    }
}

/// v·0 summed over a vector: 0 when every field is finite, NaN otherwise (branch-free).
#[inline(always)]
fn zero_if_finite<V: Vector>(v: &V) -> f64 {
    (0..V::N).map(|i| v.get(i) * 0.0).sum()
}

/// Evaluates model `M`'s generated law and classifies the result.
#[inline]
pub fn evaluate<M: Model>(x: &M::State, th: &M::Params, k: &M::Known, g: &M::Gains, r: &M::Reference) -> Evaluation<M> {
    classify::<M, true>(x, th, k, g, r)
}

/// [`evaluate`] for constants and gains already checked finite (a controller checks them once,
/// at construction, not every period).
#[inline]
pub(crate) fn evaluate_with_checked_constants<M: Model>(
    x: &M::State,
    th: &M::Params,
    k: &M::Known,
    g: &M::Gains,
    r: &M::Reference,
) -> Evaluation<M> {
    classify::<M, false>(x, th, k, g, r)
}

#[inline(always)]
fn classify<M: Model, const CHECK_CONSTANTS: bool>(
    x: &M::State,
    th: &M::Params,
    k: &M::Known,
    g: &M::Gains,
    r: &M::Reference,
) -> Evaluation<M> {
    let v = M::law(*x, *th, *k, *g, *r);
    let mut zero = zero_if_finite(x) + zero_if_finite(th) + zero_if_finite(r);
    if CHECK_CONSTANTS {
        zero += zero_if_finite(k) + zero_if_finite(g);
    }
    let status = if zero != 0.0 {
        LawStatus::NonFiniteInput
    } else if !v.domain_ok() {
        LawStatus::SqrtDomain
    } else if !(v.d().abs() > D_MIN_RATIO * v.d0().abs()) && v.d().is_finite() && v.d0().is_finite() {
        // An infinite or NaN D is no singular coefficient but a non-finite output (a divisor
        // of the model at zero whose ∞ reaches D): the next test says so.
        LawStatus::SingularD
    } else if !v.all_finite() {
        LawStatus::NonFiniteOutput
    } else {
        LawStatus::Ok
    };
    Evaluation { out: v, status }
}

/// The plant's right-hand side dx/dt = f(x, θ, u) of model `M`, generated from its model file.
#[inline]
pub fn plant_rhs<M: Model>(x: &M::State, th: &M::Params, k: &M::Known, u: f64) -> M::State {
    M::plant(*x, *th, *k, u)
}
