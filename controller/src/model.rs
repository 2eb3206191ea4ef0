//! The traits every generated model implements, so the controller and the simulation are written
//! once against `M: Model` and take names, counts and docs from the model file.
//!
//! `codegen` emits, per model file, a zero-sized type (e.g. [`crate::Ehs`]) and the named structs
//! `State`, `Params`, `Known`, `Gains`, `Reference`, `LawOutput`; each struct implements
//! [`Vector`] (its fields as a positional vector *inside* generic code, with the model's names).
//! Nothing outside generated code relies on a position: consumers look names up with
//! [`Vector::index_of`] once and keep the index.
//!
//! Beside the law and the plant, every model carries what codegen derives from its equations:
//! the regression form f_i = φ_i0 + Σ θ_j·φ_ij with its blocks ([`Model::regressors`],
//! [`Model::BLOCKS`], [`Model::REGRESSION_ERROR`]), the Jacobians ∂f/∂x, ∂f/∂u
//! ([`Model::jacobian`]) and the Lyapunov monitor V, V̇ ([`Model::lyapunov`]).

use core::fmt::Debug;

/// A generated struct of named `f64` fields.
pub trait Vector: Copy + Default + PartialEq + Debug + Send + Sync + 'static {
    /// Number of fields.
    const N: usize;
    /// Field names in the model's order (states: chain order).
    const NAMES: &'static [&'static str];
    /// The `///` doc comment of each name in the model file ("" if none): units live there.
    const DOCS: &'static [&'static str];
    /// Field `i` (NaN when `i ≥ N`, never a panic).
    fn get(&self, i: usize) -> f64;
    /// Sets field `i` (ignored when `i ≥ N`).
    fn set(&mut self, i: usize, v: f64);
    /// Builds the struct from `f(i)` for each field.
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut s = Self::default();
        for i in 0..Self::N {
            s.set(i, f(i));
        }
        s
    }
    /// Index of a field by name.
    fn index_of(name: &str) -> Option<usize> {
        Self::NAMES.iter().position(|n| *n == name)
    }
    /// Value of a field by name.
    fn by_name(&self, name: &str) -> Option<f64> {
        Self::index_of(name).map(|i| self.get(i))
    }
    /// The same values in another struct, field by field by name (NaN for a name `self` lacks):
    /// how values cross between two models' types (e.g. the editable `models/ehs.model` and the
    /// frozen published model that the hand-written code uses).
    fn to<W: Vector>(&self) -> W {
        W::from_fn(|i| self.by_name(W::NAMES[i]).unwrap_or(f64::NAN))
    }
    /// Every value is finite.
    fn all_finite(&self) -> bool {
        (0..Self::N).all(|i| self.get(i).is_finite())
    }
    /// `f` applied fieldwise to two vectors.
    fn zip_with(&self, other: &Self, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        Self::from_fn(|i| f(self.get(i), other.get(i)))
    }
}

/// What a generated law returns, beyond its named values (alpha1.., e1.., u, D).
pub trait LawValues: Vector {
    /// The input that solves the last backstepping equation.
    fn u(&self) -> f64;
    /// Coefficient of the input in the last equation (singular as D → 0).
    fn d(&self) -> f64;
    /// ∂f_n/∂u, the input's gain in the model itself: the scale against which D is singular.
    fn d0(&self) -> f64;
    /// Every sqrt argument was ≥ 0 and every ln argument > 0.
    fn domain_ok(&self) -> bool;
    /// Virtual control α_(i+1) (0-based; NaN beyond n − 1).
    fn alpha(&self, i: usize) -> f64;
    /// Error e_(i+1) (0-based; NaN beyond n).
    fn e(&self, i: usize) -> f64;
}

/// Equations coupled by shared parameters: one least-squares estimator for all of them. The
/// generated `BLOCKS` constant lists them; a generated file names this type `Block`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RegressionBlock {
    /// The states whose equations the block holds, in chain order.
    pub states: &'static [&'static str],
    /// The estimated parameters that enter them, in declaration order.
    pub params: &'static [&'static str],
}

impl RegressionBlock {
    /// Number of regressor values of the block: per state, φ0 and one φ per parameter.
    pub const fn len(&self) -> usize {
        self.states.len() * (1 + self.params.len())
    }

    /// The block has no equation.
    pub const fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// Where a regressor value comes from ([`Model::SOURCES`]); a generated file names this type
/// `Source`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RegressorSource {
    /// A constant (0 where a parameter does not enter): a linear filter of unit gain at 0,
    /// started at rest, passes it unchanged.
    Constant(f64),
    /// Signal `index` of [`Model::Signals`], negated or not: a sign flip commutes exactly with
    /// a linear filter, so ±s share one.
    Signal { index: usize, negated: bool },
}

/// The Lyapunov monitor's values: V = Σ eᵢ²/(2ρᵢ) and its derivative predicted along the model.
/// A generated file names this type `Lyapunov`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Lyapunov {
    /// V = Σ eᵢ²/(2ρᵢ).
    pub v: f64,
    /// dV/dt along the model at the given input, the estimates held constant.
    pub v_dot: f64,
}

/// What a generated `jacobian` returns: ∂f/∂x (n×n) and ∂f/∂u (n), states in chain order.
pub trait JacobianValues: Copy + Default + PartialEq + Debug + Send + Sync + 'static {
    /// ∂f_(i+1)/∂x_(j+1) (0-based; NaN when i or j ≥ n).
    fn dfdx(&self, i: usize, j: usize) -> f64;
    /// ∂f_(i+1)/∂u (0-based; NaN when i ≥ n).
    fn dfdu(&self, i: usize) -> f64;
}

/// A model generated from a model file: its named types, its law and plant, and what codegen
/// derives beside them (regressors, Jacobians, Lyapunov monitor).
pub trait Model: Copy + Default + Debug + Send + Sync + 'static {
    /// The model file's stem (`ehs`).
    const NAME: &'static str;
    /// The model file as the generator names it (the controller's from the workspace root:
    /// `controller/models/ehs.model`).
    const SOURCE: &'static str;
    /// Name of the input.
    const INPUT: &'static str;
    /// The input's `///` doc in the model file (its unit in brackets: `servovalve command [V]`).
    const INPUT_DOC: &'static str;
    /// Order n of the chain.
    const ORDER: usize;
    type State: Vector;
    type Params: Vector;
    type Known: Vector;
    type Gains: Vector;
    type Reference: Vector;
    type Output: LawValues;
    /// The backstepping law (raw values; see [`crate::law::evaluate`] for the checked API).
    fn law(x: Self::State, th: Self::Params, k: Self::Known, g: Self::Gains, r: Self::Reference) -> Self::Output;
    /// The plant's right-hand side dx/dt = f(x, θ, u).
    fn plant(x: Self::State, th: Self::Params, k: Self::Known, u: f64) -> Self::State;

    /// The regressors, one named `f64` per value (`phi0_<state>`, `phi_<state>_<param>`), laid
    /// out block by block in [`Self::BLOCKS`] order: for each state of a block, φ0 then one φ
    /// per parameter of the block (0 where the parameter does not enter that equation). Block
    /// `b` thus starts at the sum of [`RegressionBlock::len`] over the blocks before it. Empty
    /// (`N = 0`) when the model is not linear in its estimates ([`Self::REGRESSION_ERROR`]).
    type Regressors: Vector;
    /// The distinct signals behind the regressors (up to sign, constants aside), one named
    /// `f64` each: a state's own name or that of the first regressor value carrying it. An
    /// identifier filters each once instead of one filter per regressor value.
    type Signals: Vector;
    /// What [`Self::jacobian`] returns.
    type Jacobian: JacobianValues;
    /// The regression blocks, ordered by their first state; empty when the model is not linear
    /// in its estimates (or has none).
    const BLOCKS: &'static [RegressionBlock];
    /// `None` when the model is linear in its estimates; otherwise why not (`file:line:col:
    /// equation for `x` is not linear in the estimated parameter `p` …`): the law and the plant
    /// do not need the regression, an identifier must refuse the model with this message.
    const REGRESSION_ERROR: Option<&'static str>;
    /// For each value of [`Self::Regressors`] (same order): a constant or ± a signal of
    /// [`Self::Signals`]; `regressors(x, k, u)` equals it at the same point, exactly.
    const SOURCES: &'static [RegressorSource];
    /// For each state of each block ([`Self::BLOCKS`] order, then the block's states): its
    /// index in [`Self::Signals`].
    const STATE_SIGNALS: &'static [usize];
    /// For each signal: it depends on the input (its value at the start of a sample interval
    /// must be taken with the input held over that interval).
    const SIGNAL_USES_INPUT: &'static [bool];
    /// The regressors at (x, known, u): f_i(x, θ, u) = φ_i0 + Σ_j θ_j·φ_ij for every θ, for the
    /// equations of every block (the others carry no estimate). Reads no estimate.
    fn regressors(x: Self::State, k: Self::Known, u: f64) -> Self::Regressors;
    /// The signals at (x, known, u) ([`Self::Signals`]).
    fn signals(x: Self::State, k: Self::Known, u: f64) -> Self::Signals;
    /// ∂f/∂x and ∂f/∂u at (x, θ, known, u).
    fn jacobian(x: Self::State, th: Self::Params, k: Self::Known, u: f64) -> Self::Jacobian;
    /// V = Σ eᵢ²/(2ρᵢ) of the law's errors and V̇ predicted along the model at the input `u`,
    /// the estimates `th` held constant. At the law's u and with exact estimates V̇ = −Σ eᵢ².
    fn lyapunov(
        x: Self::State,
        th: Self::Params,
        k: Self::Known,
        g: Self::Gains,
        r: Self::Reference,
        u: f64,
    ) -> Lyapunov;

    /// [`Self::regressors`] into `out` in [`Vector::NAMES`] order of [`Self::Regressors`]
    /// (length `Self::Regressors::N`; a shorter slice takes the first values, a longer one
    /// keeps the rest).
    fn regressors_into(x: Self::State, k: Self::Known, u: f64, out: &mut [f64]) {
        let phi = Self::regressors(x, k, u);
        for (i, o) in out.iter_mut().enumerate().take(<Self::Regressors as Vector>::N) {
            *o = phi.get(i);
        }
    }

    /// [`Self::jacobian`] into row-major `dfdx` (n·n: `dfdx[i·n + j]` = ∂f_i/∂x_j) and `dfdu`
    /// (n); shorter slices take the first values.
    fn jacobian_into(x: Self::State, th: Self::Params, k: Self::Known, u: f64, dfdx: &mut [f64], dfdu: &mut [f64]) {
        let n = Self::ORDER;
        let jac = Self::jacobian(x, th, k, u);
        for (ij, o) in dfdx.iter_mut().enumerate().take(n * n) {
            *o = jac.dfdx(ij / n, ij % n);
        }
        for (i, o) in dfdu.iter_mut().enumerate().take(n) {
            *o = jac.dfdu(i);
        }
    }
}
