//! An optional horizon filter: the limits of [`super`] enforced over the next `N` samples of a
//! linear prediction, solved with Clarabel every sample. The first move replaces the one-step
//! projection when Clarabel reports `Solved`; otherwise the caller falls back to
//! [`Limits::project`](super::Limits::project).
//!
//! Owns: the exact zero-order-hold discretisation of an affine model ([`discretise`]), the
//! condensed horizon QP and its encoding, one Clarabel solver built at construction and updated in
//! place every sample ([`HorizonFilter`]), and the bound on `‖u_qp − u*‖₂` that Clarabel's
//! termination criteria imply ([`HorizonSolution::error_bound`]). Must not: know a model (the
//! caller supplies the discrete linearisation), panic on any input, rebuild the solver, or
//! allocate after construction — except Clarabel's own small allocation in each `solve()` (its
//! timer map; see `tests/horizon.rs`, which counts it) and [`discretise`], a helper that builds
//! `n + 2`-square `DMatrix`es and nalgebra's matrix exponential of them.
//!
//! # The problem
//! Every sample the caller gives the current state `x₀` (n values), the discrete linearisation
//! `x_{k+1} ≈ A·x_k + B·u_k + c` about it ([`Discrete`]), the law's command (one value, held over
//! the horizon, or a sequence of `N`) and the previous applied command `u₋₁` (`f64::NAN` when
//! there is none). With `t_k` the law's command clamped to `[u_min − w, u_max + w]`
//! (`w = u_max − u_min`; the same clamp as [`super::qp`], it keeps every datum O(range) and changes
//! nothing for `N = 1`) the filter solves
//!
//! ```text
//!   minimise   Σ_k (u_k − t_k)² + r·Σ_k (u_k − u_{k−1})²  +  Σ_levels M_ℓ·Σ_k σ_{ℓ,k}
//!   subject to u_min ≤ u_k ≤ u_max                                   (hard, every k)
//!              |u_k − u_{k−1}| ≤ du_max + σ_{s,k}                    (slew, soft)
//!              lo_b − ‖g_{b,k}‖·σ_{b,k} ≤ x_{k+1, i_b} ≤ hi_b + ‖g_{b,k}‖·σ_{b,k}   (state boxes, soft)
//!              σ ≥ 0
//! ```
//!
//! over `k = 0 … N−1` and applies `u_0`. The move term for `k = 0` and the slew rows for `k = 0`
//! are dropped when `u₋₁` is not finite (as the projection skips its slew limit).
//!
//! # Encoding (what Clarabel sees)
//! **Condensing.** The states are eliminated: `x_{k+1} = F_k + Σ_{j≤k} H_{k−j}·u_j` with
//! `F_k = A·F_{k−1} + c` (`F_{−1} = x₀`, the free response) and `H_m = A^m·B`. A box on state `i`
//! at step `k` is then one row in `u` with coefficients `g_{b,k,j} = H_{k−j}[i]` (`j ≤ k`); it is
//! divided by `‖g_{b,k}‖₂`, so its slack is the Euclidean distance in command space to the
//! half-space it allows (for `N = 1`: the distance in `u` of the projection, `(x⁺ − hi)/|g|`). A
//! row whose `g` is all zero cannot be moved by the commands: it is switched off (coefficients 0,
//! right-hand side `R`) and only reported, like the projection's `g = 0` bound. Every right-hand
//! side is clamped to `[−R, R]`, `R = √N·max(|u_min|, |u_max|) + w ≥ max |a·u|` over the input box,
//! which changes each σ by a constant there (the argument of [`super::qp`]).
//!
//! **Variables** (Clarabel's `x`, length `N·(1 + L)`, `L` = number of soft levels = `[slew] + M`):
//! `v_k = u_k − t_k` (k = 0 … N−1), then one slack per level and step, `σ_{ℓ,k}` at
//! `N + ℓ·N + k` (level 0 is the slew when configured, then the state boxes in declared order).
//! Working in `v` removes the `t²` cancellation that [`super::qp`] documents.
//!
//! **Objective** `½vᵀPv + qᵀv + Σ M_ℓ σ_{ℓ,k}` with `P = 2(I + r·DᵀD)`, `q_v = 2r·Dᵀd`, where `D` is
//! the difference operator (row 0 = `e_0` when `u₋₁` is finite, row `k ≥ 1` = `e_k − e_{k−1}`) and
//! `d_0 = t_0 − u₋₁`, `d_k = t_k − t_{k−1}`; the constant `r‖d‖²` is added back in
//! [`HorizonSolution::objective`]. `P` is the only matrix whose values change with `u₋₁`'s
//! finiteness (its `(0, 0)` entry): it is updated only when that flips.
//!
//! **Rows** (one nonnegative cone, `2N + 3·L·N` rows): `2k, 2k+1`: `v_k ≤ u_max − t_k`,
//! `−v_k ≤ t_k − u_min`; then per level and step three rows `a·v − σ ≤ b_hi`, `−a·v − σ ≤ b_lo`,
//! `−σ ≤ 0` (one slack serves both sides: they cannot both be violated). The sparsity pattern is
//! fixed at construction (the state rows keep all `k + 1` entries, explicit zeros included), so
//! each sample is `update_q`, `update_A` (only the state-row values change), `update_b` and, rarely,
//! `update_P` — never a rebuild. The row normalisation keeps the matrix data O(1), so Clarabel's
//! equilibration is off by default; when enabled it is computed once, at construction, from
//! representative values (unit-norm state rows, the weights of a mid-range target) and re-applied
//! by every update.
//!
//! **Penalties** (the priority idea of [`super`]: input range hard, then slew, state 0, state 1, …).
//! With `Q` a bound on `‖∇J‖₁` over the input box (`J` the quadratic part,
//! `Q = Σ_k 2·max(t_k − u_min, u_max − t_k) + 4r·(e₀ + (N − 1)·w)`, `e₀ = max |u_min/max − u₋₁|`),
//! `μ = w`, `K_ℓ` the sum of the level's row norms in `u` (`N` for a state level, `1 + √2(N − 1)`
//! for the slew) and `F ≥ 1` the settings' [`penalty_factor`](HorizonSettings::penalty_factor),
//! the weights are built from the last level up: `M_ℓ = F·Q + μ + Σ_{i>ℓ} K_i·M_i`. Moving by one
//! unit of Euclidean distance in `u` changes `J` by at most `Q` and the later levels by at most
//! `Σ K_i M_i`, so a level whose violation falls at rate ≥ 1 per unit distance toward the set it
//! allows (given the levels before it) is met lexicographically, exactly (no "large M"):
//!
//! * for `N = 1` that rate is exactly 1 (each level is one distance function) and the weights are
//!   those of [`super::qp`] with `F = 1`: the minimiser **is** the projection's `u*` (for `r > 0`,
//!   the projection of `(t + r·u₋₁)/(1 + r)`, since `(u − t)² + r(u − u₋₁)²` is that square up to a
//!   constant);
//! * for `N > 1` it holds when the level's rows violated or active together meet at non-obtuse
//!   angles (e.g. one bound of a monotone response over several steps: all `g_{b,k,j}` of one
//!   sign) — the usual case; rows at obtuse angles (a ramp of slew rows, both sides of a narrow box)
//!   can need up to their Hoffman constant times more, which is what `F` is for. The diagnostics
//!   say when a limit is not met by more than Clarabel's inaccuracy, so an insufficient weight
//!   shows as a reported violation, never silently.
//!
//! # Accuracy of Clarabel's answer
//! The argument of [`super::qp`] carries over with `‖·‖₂` in `u`: with `ρ, δ, γ` the right-hand
//! sides of Clarabel's primal, dual and gap criteria (computed per solve), `ũ` the plan clamped to
//! the box (`‖û − ũ‖₂ ≤ ρ`), `‖x*‖₂ ≤ 2R·√(N(1 + L))`, `J(ũ) − J(û) ≤ ρQ + (1 + 4r)ρ²`, every slack
//! within `(1 + ‖a‖)ρ` of the exact distance at `ũ` (`W = Σ_ℓ M_ℓ Σ_rows (1 + ‖a_row‖)`), and the
//! objective 2-strongly convex (`P ⪰ 2I`):
//! `‖û − u*‖₂ ≤ ρ + √(γ + δ‖x*‖₂ + ρQ + (1 + 4r)ρ² + ρW) + 8ε·R·√N`. For `N = 1`, `r = 0` it is
//! exactly the bound of [`super::qp`]. [`HorizonSolution::error_bound`] is that number; it bounds
//! `|u_0 − u*_0|` too.
//!
//! # Speed
//! Clarabel solves the QP from scratch each sample (an interior-point method has no warm start;
//! "warm" here means the solver, its KKT pattern and ordering are reused). On the valve of
//! `benches/horizon.rs` (n = 4, two boxes, slew) the defaults take 10–12 iterations; the numeric
//! KKT refactorisation and solves are about two thirds of the time. Iterative refinement and
//! equilibration are off by default (refinement roughly doubled the time there, with no fallback
//! saved). Clarabel 0.11 counts its setup and accumulated post-process timers inside `time_limit`
//! and `solve_time`; the filter zeroes them before each solve, so both are per solve.
//!
//! # When the law's own plan is allowed
//! With `r = 0`, if the target sequence `t` itself meets every limit at every step (range, slew,
//! every state box in the prediction), it is the unique minimiser (objective 0): the filter returns
//! it without calling Clarabel (`iterations = 0`, `u_0 = t_0` exactly).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverError, SolverStatus,
    SupportedConeT::NonnegativeConeT,
};
use core::fmt;
use nalgebra::{DMatrix, DVector};

use super::{Limit, LimitSet, Limits, MAX_STATE_BOUNDS};

/// Longest horizon accepted (the QP has `N·(1 + L)` variables and `N²·M` state-row entries).
pub const MAX_HORIZON: usize = 200;

/// Rounding of the shift `u = t + v` (each right-hand side `rhs − a·t` and `t + v` round once or
/// twice, ≤ 1 ulp of `R` each, per component).
const SHIFT_ULPS: f64 = 8.0;

/// A predicted excess up to this many ulps of the terms is rounding, not a violation.
const ROUNDING_ULPS: f64 = 4.0;

/// Largest 1-norm of the augmented matrix `[[J h, B h, w h], 0, 0]` [`discretise`] accepts: beyond
/// it nalgebra's scaling-and-squaring needs more than ~30 squarings and the linearisation is
/// meaningless over the sample anyway.
pub const MAX_EXP_NORM: f64 = 1e9;

/// Settings of the horizon filter (plain data; [`Default`] gives the documented values).
#[derive(Clone, Debug, PartialEq)]
pub struct HorizonSettings {
    /// `N`, the number of future commands optimised (1 …= [`MAX_HORIZON`]). Default 5.
    pub horizon: usize,
    /// `r ≥ 0`, weight of the move term `Σ (u_k − u_{k−1})²` against `Σ (u_k − u_law,k)²`.
    /// Default 0 (then, with no limit active, `u_0 = u_law` exactly).
    pub r: f64,
    /// `F ≥ 1`, multiplies the objective's slope bound in every exact-penalty weight (module doc).
    /// 1 is exact for `N = 1` and for non-obtuse active rows; raise it if a limit that can be met is
    /// reported violated. Default 1.
    pub penalty_factor: f64,
    /// Clarabel `tol_gap_abs` (default 1e-8, Clarabel's own; looser is faster but weakens
    /// [`HorizonSolution::error_bound`] like its square root).
    pub tol_gap_abs: f64,
    /// Clarabel `tol_gap_rel` (default 1e-8).
    pub tol_gap_rel: f64,
    /// Clarabel `tol_feas`, primal and dual (default 1e-8).
    pub tol_feas: f64,
    /// Clarabel `tol_ktratio` (default 1e-6, Clarabel's own).
    pub tol_ktratio: f64,
    /// Clarabel `static_regularization_constant` (default 1e-8, Clarabel's own; [`super::qp`]
    /// lowers it to 1e-12 for its 1e-12 tolerances).
    pub static_regularization: f64,
    /// Clarabel `max_iter` (default 50; a solve that needs more falls back).
    pub max_iter: u32,
    /// Clarabel `time_limit` in seconds for one solve, checked once per iteration (default
    /// `f64::INFINITY`: no limit, results independent of timing). A solve that runs out falls back
    /// (`MaxTime`). Per solve: the filter zeroes Clarabel 0.11's setup and post-process timers,
    /// which its limit would otherwise count, accumulated over the run.
    pub time_limit: f64,
    /// Clarabel `equilibrate_enable` (Ruiz scaling, computed once at construction from
    /// representative data and re-applied by every update). Default false: the rows are
    /// normalised already, and on the valve bench it saved iterations (see `benches/horizon.rs`).
    pub equilibrate: bool,
    /// Clarabel `iterative_refinement_enable` for each KKT solve. Default false: it halves the
    /// time per solve on the valve bench with no fallback at these tolerances; with 1e-12
    /// tolerances keep it on (without it some solves stop `AlmostSolved`).
    pub iterative_refinement: bool,
}

impl Default for HorizonSettings {
    fn default() -> Self {
        HorizonSettings {
            horizon: 5,
            r: 0.0,
            penalty_factor: 1.0,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_ktratio: 1e-6,
            static_regularization: 1e-8,
            max_iter: 50,
            time_limit: f64::INFINITY,
            equilibrate: false,
            iterative_refinement: false,
        }
    }
}

impl HorizonSettings {
    /// The Clarabel settings these stand for: presolve and printing off (with presolve on,
    /// Clarabel refuses the data updates), everything not listed here at Clarabel's defaults (the
    /// direct solver is QDLDL: the only one without the `faer-sparse` feature).
    pub fn clarabel(&self) -> Result<DefaultSettings<f64>, HorizonError> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .tol_gap_abs(self.tol_gap_abs)
            .tol_gap_rel(self.tol_gap_rel)
            .tol_feas(self.tol_feas)
            .tol_ktratio(self.tol_ktratio)
            .static_regularization_constant(self.static_regularization)
            .max_iter(self.max_iter)
            .time_limit(self.time_limit)
            .equilibrate_enable(self.equilibrate)
            .iterative_refinement_enable(self.iterative_refinement)
            .build()
            .map_err(|_| HorizonError::Settings { field: "clarabel", value: f64::NAN })
    }

    fn validate(&self) -> Result<(), HorizonError> {
        let bad = |field, value| Err(HorizonError::Settings { field, value });
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return bad("horizon", self.horizon as f64);
        }
        if !(self.r.is_finite() && self.r >= 0.0) {
            return bad("r", self.r);
        }
        if !(self.penalty_factor.is_finite() && self.penalty_factor >= 1.0) {
            return bad("penalty_factor", self.penalty_factor);
        }
        for (field, v) in [
            ("tol_gap_abs", self.tol_gap_abs),
            ("tol_gap_rel", self.tol_gap_rel),
            ("tol_feas", self.tol_feas),
            ("tol_ktratio", self.tol_ktratio),
            ("static_regularization", self.static_regularization),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v);
            }
        }
        if self.max_iter == 0 {
            return bad("max_iter", 0.0);
        }
        if !(self.time_limit > 0.0) {
            return bad("time_limit", self.time_limit);
        }
        Ok(())
    }
}

/// Why a [`HorizonFilter`] could not be built.
#[derive(Debug)]
pub enum HorizonError {
    /// The model must have at least one state.
    NoStates,
    /// State box `bound` names state `index`, but the model has `n` states.
    StateIndex { bound: usize, index: usize, n: usize },
    /// A settings field out of its documented range.
    Settings { field: &'static str, value: f64 },
    /// Clarabel refused the problem.
    Build(SolverError),
}

impl fmt::Display for HorizonError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HorizonError::NoStates => write!(f, "horizon filter: the model has no states"),
            HorizonError::StateIndex { bound, index, n } => {
                write!(f, "horizon filter: state box {bound} names state {index}, but the model has {n} states")
            }
            HorizonError::Settings { field, value } => {
                write!(f, "horizon filter: settings field `{field}` = {value} is out of range (see HorizonSettings)")
            }
            HorizonError::Build(e) => write!(f, "horizon filter: Clarabel setup failed: {e}"),
        }
    }
}

impl std::error::Error for HorizonError {}

/// The discrete affine prediction `x⁺ = a·x + b·u + c` over one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Discrete {
    /// `n × n`.
    pub a: DMatrix<f64>,
    /// `n`: the command's column.
    pub b: DVector<f64>,
    /// `n`: the affine term.
    pub c: DVector<f64>,
}

impl Discrete {
    /// `x⁺ = x`: identity, no input, no drift (a placeholder to fill in place).
    pub fn identity(n: usize) -> Discrete {
        Discrete { a: DMatrix::identity(n, n), b: DVector::zeros(n), c: DVector::zeros(n) }
    }

    /// Number of states.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    /// `a·x + b·u + c` (allocates: for tests and tools, not the loop).
    pub fn predict(&self, x: &DVector<f64>, u: f64) -> DVector<f64> {
        &self.a * x + &self.b * u + &self.c
    }
}

/// Why [`discretise`] returned no prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DiscretiseError {
    /// The shapes disagree (`dfdx` must be `n × n`, the vectors `n`, `n ≥ 1`).
    Dimension,
    /// An input is NaN or infinite, or `h < 0`.
    NonFinite,
    /// `‖[[J h, B h, w h], 0, 0]‖₁` exceeds [`MAX_EXP_NORM`].
    TooStiff { norm: f64 },
    /// The exponential overflowed or failed.
    Exponential,
}

impl fmt::Display for DiscretiseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DiscretiseError::Dimension => write!(f, "discretise: dfdx must be n×n and dfdu, f0, x0 of length n ≥ 1"),
            DiscretiseError::NonFinite => write!(f, "discretise: an input is NaN or infinite, or h < 0"),
            DiscretiseError::TooStiff { norm } => {
                write!(f, "discretise: ‖[J h, B h, w h]‖₁ = {norm:e} exceeds {MAX_EXP_NORM:e}")
            }
            DiscretiseError::Exponential => write!(f, "discretise: the matrix exponential overflowed"),
        }
    }
}

impl std::error::Error for DiscretiseError {}

/// The exact zero-order-hold discretisation over `h` of the plant linearised about `(x0, u0)`:
/// `x' = J·x + B·u + w` with `J = dfdx`, `B = dfdu`, `w = f0 − J·x0 − B·u0` (`f0 = f(x0, u0)`).
/// With `E = exp([[J h, B h, w h], [0, 0, 0], [0, 0, 0]])` (size `n + 2`, nalgebra's Padé
/// scaling-and-squaring), `a = E[..n, ..n]`, `b = E[..n, n]`, `c = E[..n, n + 1]`: the affine model
/// held over the sample, exactly (no Euler step), for any `J` (singular, unstable, or zero).
/// Allocates (dynamic matrices); never panics.
pub fn discretise(
    dfdx: &DMatrix<f64>,
    dfdu: &DVector<f64>,
    f0: &DVector<f64>,
    x0: &DVector<f64>,
    u0: f64,
    h: f64,
) -> Result<Discrete, DiscretiseError> {
    let n = dfdx.nrows();
    if n == 0 || dfdx.ncols() != n || dfdu.len() != n || f0.len() != n || x0.len() != n {
        return Err(DiscretiseError::Dimension);
    }
    let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
    let all_finite = finite(dfdx.as_slice())
        && finite(dfdu.as_slice())
        && finite(f0.as_slice())
        && finite(x0.as_slice())
        && u0.is_finite()
        && h.is_finite();
    if !all_finite || h < 0.0 {
        return Err(DiscretiseError::NonFinite);
    }
    let w = f0 - dfdx * x0 - dfdu * u0;
    let mut m = DMatrix::<f64>::zeros(n + 2, n + 2);
    m.view_mut((0, 0), (n, n)).copy_from(&(dfdx * h));
    m.view_mut((0, n), (n, 1)).copy_from(&(dfdu * h));
    m.view_mut((0, n + 1), (n, 1)).copy_from(&(w * h));
    if !finite(m.as_slice()) {
        return Err(DiscretiseError::NonFinite);
    }
    let norm = (0..n + 2).map(|j| m.column(j).iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    if !(norm <= MAX_EXP_NORM) {
        return Err(DiscretiseError::TooStiff { norm });
    }
    // nalgebra's exp unwraps an LU solve; with finite data of bounded norm the Padé denominator
    // is nonsingular, but a panic must not escape a controller: catch it.
    let e = std::panic::catch_unwind(|| m.exp()).map_err(|_| DiscretiseError::Exponential)?;
    if !finite(e.as_slice()) {
        return Err(DiscretiseError::Exponential);
    }
    Ok(Discrete {
        a: e.view((0, 0), (n, n)).into_owned(),
        b: e.view((0, n), (n, 1)).column(0).into_owned(),
        c: e.view((0, n + 1), (n, 1)).column(0).into_owned(),
    })
}

/// What the filter needs each sample.
#[derive(Clone, Copy, Debug)]
pub struct HorizonInput<'a> {
    /// The current state `x₀` (n values).
    pub x: &'a [f64],
    /// The discrete linearisation about it.
    pub model: &'a Discrete,
    /// The law's command: one value (held over the horizon) or `N` values (`u_law,0 … u_law,N−1`).
    pub u_law: &'a [f64],
    /// The command applied over the previous sample; `f64::NAN` when there is none.
    pub u_prev: f64,
}

/// Which input was not finite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    State,
    A,
    B,
    C,
    Law,
}

/// Why the filter gave no command this sample (the caller then uses the projection).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FallbackReason {
    /// `x`, `A`, `B` or `c` does not have the filter's `n`.
    Dimension,
    /// `u_law` has neither 1 nor `N` values.
    LawLength { got: usize },
    /// An input was NaN or infinite.
    NonFinite(Input),
    /// The condensed prediction (`A^k B`, the free response) overflowed.
    PredictionOverflow,
    /// Clarabel refused a data update (cannot happen with presolve off; reported, not panicked).
    Update,
    /// Clarabel's `solution.status` was not `Solved`.
    NotSolved(SolverStatus),
    /// Clarabel said `Solved` but returned a non-finite command.
    NonFiniteSolution,
}

impl fmt::Display for FallbackReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FallbackReason::Dimension => write!(f, "input dimensions do not match the filter"),
            FallbackReason::LawLength { got } => write!(f, "u_law has {got} values (need 1 or N)"),
            FallbackReason::NonFinite(i) => write!(f, "non-finite input {i:?}"),
            FallbackReason::PredictionOverflow => write!(f, "the condensed prediction overflowed"),
            FallbackReason::Update => write!(f, "Clarabel refused a data update"),
            FallbackReason::NotSolved(s) => write!(f, "Clarabel status {s:?}"),
            FallbackReason::NonFiniteSolution => write!(f, "Clarabel returned a non-finite command"),
        }
    }
}

/// A solved sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonSolution<const M: usize> {
    /// The first move: finite and in `[u_min, u_max]`.
    pub u0: f64,
    /// How far outside `[u_min, u_max]` Clarabel's `u_0` was before the clamp (0 when inside;
    /// interior-point answers may sit ~1e-9 outside).
    pub clamped: f64,
    /// Clarabel iterations (0: the law's plan met every limit, no solve).
    pub iterations: u32,
    /// `J + Σ M σ` at Clarabel's answer (constant `r‖d‖²` included).
    pub objective: f64,
    /// Clarabel's time for this solve \[s\] (0 without a solve).
    pub solve_time: f64,
    /// Bound on `‖u_plan − u*‖₂` from the termination criteria (module doc); 0 without a solve.
    pub error_bound: f64,
    /// Largest `|u_k − u_{k−1}| − du_max` over the plan, in command units (0 if none / not set).
    pub slew_excess: f64,
    /// Largest distance of the predicted `x_{k+1, i_b}` from `[lo_b, hi_b]` over the plan, in the
    /// state's units.
    pub state_excess: [f64; M],
    /// Limits not met by more than `error_bound` (times the row's gain) plus rounding: they could
    /// not be met (given the higher-priority ones), or a penalty was too small.
    pub violated: LimitSet,
    /// The slew limit when `u₋₁` was not finite.
    pub skipped: LimitSet,
}

/// The filter's answer for one sample: never a panic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HorizonStatus<const M: usize> {
    Solved(HorizonSolution<M>),
    Fallback { reason: FallbackReason },
}

impl<const M: usize> HorizonStatus<M> {
    /// The first move when solved.
    pub fn u0(&self) -> Option<f64> {
        match self {
            HorizonStatus::Solved(s) => Some(s.u0),
            HorizonStatus::Fallback { .. } => None,
        }
    }
}

/// The horizon filter for a model with `n` states (chosen at construction) and `M` state boxes.
/// Built once per run; [`solve`](Self::solve) updates the Clarabel solver in place.
pub struct HorizonFilter<const M: usize> {
    n: usize,
    horizon: usize,
    limits: Limits<M>,
    bounded: [usize; M],
    settings: HorizonSettings,
    tol: (f64, f64, f64),
    has_slew: bool,
    levels: usize,
    solver: DefaultSolver<f64>,
    /// P values (upper triangle), and whether row 0 of D (u₋₁ finite) is in them.
    p_val: Vec<f64>,
    p_first: bool,
    q: Vec<f64>,
    a_val: Vec<f64>,
    b: Vec<f64>,
    /// `(bound, k, j)` → index of the `+a` entry in `a_val` (the `−a` entry follows).
    state_nz: Vec<usize>,
    /// `H_m = A^m B`, `m·n + i`.
    h_pow: Vec<f64>,
    /// `F_k`, `k·n + i`.
    free: Vec<f64>,
    tmp: Vec<f64>,
    /// Clamped targets.
    t: Vec<f64>,
    /// Normalised state-row coefficients `(bound, k, j)` and row norms `(bound, k)` (0: off).
    coef: Vec<f64>,
    norm: Vec<f64>,
    plan: Vec<f64>,
    weights: [f64; 1 + MAX_STATE_BOUNDS],
    solves: u64,
    fallbacks: u64,
}

/// `Q`, the bound on `‖∇J‖₁` over the input box (module doc).
fn slope_bound<const M: usize>(limits: &Limits<M>, settings: &HorizonSettings, t: &[f64], u_prev: f64) -> f64 {
    let (u_min, u_max) = (limits.u_min(), limits.u_max());
    let mut q = t.iter().map(|&t| 2.0 * (t - u_min).max(u_max - t)).sum::<f64>();
    if settings.r > 0.0 {
        let e0 = if u_prev.is_finite() { (u_min - u_prev).abs().max((u_max - u_prev).abs()) } else { 0.0 };
        q += 4.0 * settings.r * (e0 + (t.len() - 1) as f64 * (u_max - u_min));
    }
    q
}

/// The exact-penalty weights `M_ℓ`, level order (slew first when configured), for targets `t`:
/// `M_ℓ = F·Q + μ + Σ_{i>ℓ} K_i·M_i` (module doc).
fn penalty_weights<const M: usize>(
    limits: &Limits<M>,
    settings: &HorizonSettings,
    t: &[f64],
    u_prev: f64,
    out: &mut [f64],
) {
    let nh = t.len();
    let has_slew = limits.du_max().is_some();
    let base = settings.penalty_factor * slope_bound(limits, settings, t, u_prev) + (limits.u_max() - limits.u_min());
    let mut later = 0.0;
    for l in (0..out.len()).rev() {
        let m = base + later;
        out[l] = m;
        let k_l = if has_slew && l == 0 { 1.0 + core::f64::consts::SQRT_2 * (nh - 1) as f64 } else { nh as f64 };
        later += k_l * m;
    }
}

#[inline]
fn dist(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo - x
    } else if x > hi {
        x - hi
    } else {
        0.0
    }
}

impl<const M: usize> HorizonFilter<M> {
    /// Builds the filter for `n` states, the limits (input range, optional slew, `M` boxes), the
    /// state each box bounds (`bounded[b]` is a 0-based index < n; repeats allowed), and settings.
    /// All allocation happens here.
    pub fn new(
        n: usize,
        limits: Limits<M>,
        bounded: [usize; M],
        settings: HorizonSettings,
    ) -> Result<Self, HorizonError> {
        const { assert!(M <= MAX_STATE_BOUNDS, "at most MAX_STATE_BOUNDS state bounds") };
        if n == 0 {
            return Err(HorizonError::NoStates);
        }
        for (bound, &index) in bounded.iter().enumerate() {
            if index >= n {
                return Err(HorizonError::StateIndex { bound, index, n });
            }
        }
        settings.validate()?;
        let clarabel = settings.clarabel()?;
        let nh = settings.horizon;
        let has_slew = limits.du_max().is_some();
        let levels = has_slew as usize + M;
        let nv = nh * (1 + levels);
        let nc = 2 * nh + 3 * levels * nh;

        // P: upper triangle, column j: (j−1, j) when r > 0 and j ≥ 1, then (j, j).
        let mut p_colptr = vec![0usize];
        let mut p_row = Vec::new();
        for j in 0..nv {
            if j < nh {
                if settings.r > 0.0 && j >= 1 {
                    p_row.push(j - 1);
                }
                p_row.push(j);
            }
            p_colptr.push(p_row.len());
        }
        let mut p_val = vec![0.0; p_row.len()];
        Self::fill_p(&mut p_val, nh, settings.r, true);

        // A.
        let row_level = |l: usize, k: usize| 2 * nh + 3 * (l * nh + k);
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        let mut a_val = Vec::new();
        let mut state_nz = vec![0usize; M * nh * nh];
        for j in 0..nh {
            rowval.extend([2 * j, 2 * j + 1]);
            a_val.extend([1.0, -1.0]);
            if has_slew {
                rowval.extend([row_level(0, j), row_level(0, j) + 1]);
                a_val.extend([1.0, -1.0]);
                if j + 1 < nh {
                    rowval.extend([row_level(0, j + 1), row_level(0, j + 1) + 1]);
                    a_val.extend([-1.0, 1.0]);
                }
            }
            for bnd in 0..M {
                let l = has_slew as usize + bnd;
                for k in j..nh {
                    state_nz[(bnd * nh + k) * nh + j] = rowval.len();
                    // Representative unit-norm row for the equilibration.
                    let v = 1.0 / ((k + 1) as f64).sqrt();
                    rowval.extend([row_level(l, k), row_level(l, k) + 1]);
                    a_val.extend([v, -v]);
                }
            }
            colptr.push(rowval.len());
        }
        for l in 0..levels {
            for k in 0..nh {
                let r0 = row_level(l, k);
                rowval.extend([r0, r0 + 1, r0 + 2]);
                a_val.extend([-1.0; 3]);
                colptr.push(rowval.len());
            }
        }

        // Representative q: the weights of a mid-range target with u₋₁ mid-range (Clarabel's
        // cost scaling is computed once, here, from it).
        let mid = 0.5 * limits.u_min() + 0.5 * limits.u_max();
        let t = vec![mid; nh];
        let mut weights = [0.0; 1 + MAX_STATE_BOUNDS];
        penalty_weights(&limits, &settings, &t, mid, &mut weights[..levels]);
        let mut q = vec![0.0; nv];
        for l in 0..levels {
            q[nh + l * nh..nh + (l + 1) * nh].iter_mut().for_each(|v| *v = weights[l]);
        }
        let p = CscMatrix::new(nv, nv, p_colptr, p_row, p_val.clone());
        let a = CscMatrix::new(nc, nv, colptr, rowval, a_val.clone());
        let b = vec![1.0; nc];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &[NonnegativeConeT(nc)], clarabel.clone())
            .map_err(HorizonError::Build)?;
        Ok(HorizonFilter {
            n,
            horizon: nh,
            limits,
            bounded,
            tol: (clarabel.tol_feas, clarabel.tol_gap_abs, clarabel.tol_gap_rel),
            settings,
            has_slew,
            levels,
            solver,
            p_val,
            p_first: true,
            q,
            a_val,
            b,
            state_nz,
            h_pow: vec![0.0; nh * n],
            free: vec![0.0; nh * n],
            tmp: vec![0.0; n],
            t,
            coef: vec![0.0; M * nh * nh],
            norm: vec![0.0; M * nh],
            plan: vec![0.0; nh],
            weights,
            solves: 0,
            fallbacks: 0,
        })
    }

    /// `P = 2(I + r·DᵀD)` in the pattern of `new` (`first`: row 0 of D present).
    fn fill_p(p: &mut [f64], nh: usize, r: f64, first: bool) {
        let mut i = 0;
        for j in 0..nh {
            if r > 0.0 && j >= 1 {
                p[i] = -2.0 * r;
                i += 1;
            }
            let count = ((j >= 1 || first) as usize + (j + 1 < nh) as usize) as f64;
            p[i] = 2.0 * (1.0 + r * count);
            i += 1;
        }
    }

    /// Number of states.
    pub fn n(&self) -> usize {
        self.n
    }
    /// `N`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    pub fn limits(&self) -> &Limits<M> {
        &self.limits
    }
    pub fn settings(&self) -> &HorizonSettings {
        &self.settings
    }
    /// Calls of [`solve`](Self::solve) so far.
    pub fn solves(&self) -> u64 {
        self.solves
    }
    /// Calls that returned [`HorizonStatus::Fallback`].
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }
    /// The last solved plan `u_0 … u_{N−1}` (each clamped to the input range).
    pub fn plan(&self) -> &[f64] {
        &self.plan
    }
    /// The exact-penalty weights of the last solve, level order (slew, then boxes).
    pub fn weights(&self) -> &[f64] {
        &self.weights[..self.levels]
    }

    /// State `i` at step `k + 1` predicted by the last sample's linear model under
    /// [`plan`](Self::plan) (NaN outside `k < N`, `i < n`).
    pub fn predicted(&self, k: usize, i: usize) -> f64 {
        if k >= self.horizon || i >= self.n {
            return f64::NAN;
        }
        let mut x = self.free[k * self.n + i];
        for j in 0..=k {
            x += self.h_pow[(k - j) * self.n + i] * self.plan[j];
        }
        x
    }

    fn fallback(&mut self, reason: FallbackReason) -> HorizonStatus<M> {
        self.fallbacks += 1;
        HorizonStatus::Fallback { reason }
    }

    /// One sample: the first move of the horizon plan, or a fallback reason. No panic, no
    /// allocation of its own (Clarabel's `solve()` makes one small allocation).
    pub fn solve(&mut self, input: &HorizonInput<'_>) -> HorizonStatus<M> {
        self.solves += 1;
        let (n, nh) = (self.n, self.horizon);
        let m = input.model;
        if input.x.len() != n || m.a.nrows() != n || m.a.ncols() != n || m.b.len() != n || m.c.len() != n {
            return self.fallback(FallbackReason::Dimension);
        }
        if input.u_law.len() != 1 && input.u_law.len() != nh {
            return self.fallback(FallbackReason::LawLength { got: input.u_law.len() });
        }
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        for (what, s) in [
            (Input::State, input.x),
            (Input::A, m.a.as_slice()),
            (Input::B, m.b.as_slice()),
            (Input::C, m.c.as_slice()),
            (Input::Law, input.u_law),
        ] {
            if !finite(s) {
                return self.fallback(FallbackReason::NonFinite(what));
            }
        }
        let (u_min, u_max) = (self.limits.u_min(), self.limits.u_max());
        let w = u_max - u_min;
        let u_prev = input.u_prev;
        let prev_ok = u_prev.is_finite();
        for k in 0..nh {
            let law = if input.u_law.len() == 1 { input.u_law[0] } else { input.u_law[k] };
            self.t[k] = law.max(u_min - w).min(u_max + w);
        }

        // Condensed prediction: F_k (free response) and H_m = A^m B.
        let a = m.a.as_slice(); // column-major
        let matvec = |x: &[f64], y: &mut [f64]| {
            y.iter_mut().for_each(|v| *v = 0.0);
            for (j, &xj) in x.iter().enumerate() {
                let col = &a[j * n..(j + 1) * n];
                for (yi, &aij) in y.iter_mut().zip(col) {
                    *yi += aij * xj;
                }
            }
        };
        matvec(input.x, &mut self.tmp);
        for i in 0..n {
            self.free[i] = self.tmp[i] + m.c[i];
            self.h_pow[i] = m.b[i];
        }
        for k in 1..nh {
            let (done, rest) = self.free.split_at_mut(k * n);
            matvec(&done[(k - 1) * n..], &mut rest[..n]);
            for (f, c) in rest[..n].iter_mut().zip(m.c.iter()) {
                *f += c;
            }
            let (done, rest) = self.h_pow.split_at_mut(k * n);
            matvec(&done[(k - 1) * n..], &mut rest[..n]);
        }
        if !(finite(&self.free) && finite(&self.h_pow)) {
            return self.fallback(FallbackReason::PredictionOverflow);
        }

        // Normalised state rows.
        for bnd in 0..M {
            let s = self.bounded[bnd];
            for k in 0..nh {
                let scale = (0..=k).map(|mm| self.h_pow[mm * n + s].abs()).fold(0.0, f64::max);
                let row = &mut self.coef[(bnd * nh + k) * nh..(bnd * nh + k + 1) * nh];
                if scale == 0.0 {
                    self.norm[bnd * nh + k] = 0.0;
                    row.iter_mut().for_each(|c| *c = 0.0);
                    continue;
                }
                let ss = (0..=k).map(|mm| (self.h_pow[mm * n + s] / scale).powi(2)).sum::<f64>();
                let root = ss.sqrt();
                self.norm[bnd * nh + k] = scale * root;
                for j in 0..=k {
                    row[j] = self.h_pow[(k - j) * n + s] / scale / root;
                }
                row[k + 1..].iter_mut().for_each(|c| *c = 0.0);
            }
        }

        // The law's own plan, when r = 0 and it meets every limit, is the minimiser.
        if self.settings.r == 0.0 && self.plan_is_allowed(prev_ok, u_prev) {
            self.plan.copy_from_slice(&self.t);
            let skipped = if self.has_slew && !prev_ok { LimitSet::SLEW } else { LimitSet::NONE };
            return HorizonStatus::Solved(HorizonSolution {
                u0: self.t[0],
                clamped: 0.0,
                iterations: 0,
                objective: 0.0,
                solve_time: 0.0,
                error_bound: 0.0,
                slew_excess: 0.0,
                state_excess: [0.0; M],
                violated: LimitSet::NONE,
                skipped,
            });
        }

        // Data of the QP.
        penalty_weights(&self.limits, &self.settings, &self.t, u_prev, &mut self.weights[..self.levels]);
        let r_clamp = (nh as f64).sqrt() * u_min.abs().max(u_max.abs()) + w;
        let clamp_r = |v: f64| v.max(-r_clamp).min(r_clamp);
        let r = self.settings.r;
        let d = |t: &[f64], k: usize| -> f64 {
            if k == 0 {
                if prev_ok { t[0] - u_prev } else { 0.0 }
            } else if k < t.len() {
                t[k] - t[k - 1]
            } else {
                0.0
            }
        };
        let mut d_sq = 0.0;
        for k in 0..nh {
            self.q[k] = 2.0 * r * (d(&self.t, k) - d(&self.t, k + 1));
            d_sq += d(&self.t, k).powi(2);
        }
        for l in 0..self.levels {
            let wl = self.weights[l];
            self.q[nh + l * nh..nh + (l + 1) * nh].iter_mut().for_each(|v| *v = wl);
        }
        for k in 0..nh {
            self.b[2 * k] = u_max - self.t[k];
            self.b[2 * k + 1] = self.t[k] - u_min;
        }
        let row_level = |l: usize, k: usize| 2 * nh + 3 * (l * nh + k);
        if let Some(du) = self.limits.du_max() {
            for k in 0..nh {
                let r0 = row_level(0, k);
                if k == 0 {
                    if prev_ok {
                        self.b[r0] = clamp_r(u_prev + du) - self.t[0];
                        self.b[r0 + 1] = clamp_r(du - u_prev) + self.t[0];
                    } else {
                        self.b[r0] = r_clamp - self.t[0];
                        self.b[r0 + 1] = r_clamp + self.t[0];
                    }
                } else {
                    let dt = self.t[k] - self.t[k - 1];
                    self.b[r0] = clamp_r(du) - dt;
                    self.b[r0 + 1] = clamp_r(du) + dt;
                }
                self.b[r0 + 2] = 0.0;
            }
        }
        for bnd in 0..M {
            let l = self.has_slew as usize + bnd;
            let (s, sb) = (self.bounded[bnd], self.limits.state_bounds()[bnd]);
            for k in 0..nh {
                let r0 = row_level(l, k);
                let row = &self.coef[(bnd * nh + k) * nh..(bnd * nh + k + 1) * nh];
                for j in 0..=k {
                    let idx = self.state_nz[(bnd * nh + k) * nh + j];
                    self.a_val[idx] = row[j];
                    self.a_val[idx + 1] = -row[j];
                }
                let g = self.norm[bnd * nh + k];
                if g == 0.0 {
                    self.b[r0] = r_clamp;
                    self.b[r0 + 1] = r_clamp;
                } else {
                    let f = self.free[k * n + s];
                    let at = row[..=k].iter().zip(&self.t).map(|(a, t)| a * t).sum::<f64>();
                    self.b[r0] = clamp_r((sb.hi - f) / g) - at;
                    self.b[r0 + 1] = clamp_r((f - sb.lo) / g) + at;
                }
                self.b[r0 + 2] = 0.0;
            }
        }
        if self.p_first != prev_ok {
            self.p_first = prev_ok;
            Self::fill_p(&mut self.p_val, nh, r, prev_ok);
            if self.solver.update_P(&self.p_val).is_err() {
                return self.fallback(FallbackReason::Update);
            }
        }
        if self.solver.update_q(&self.q).is_err()
            || self.solver.update_A(&self.a_val).is_err()
            || self.solver.update_b(&self.b).is_err()
        {
            return self.fallback(FallbackReason::Update);
        }
        // Clarabel 0.11 measures `time_limit` and `solution.solve_time` as the sum of its root
        // timers, and resets only "solve" per solve: "setup" (from `new`) stays and "post-process"
        // accumulates over every solve, so with a reused solver the limit is eventually spent
        // before the first iteration (seen after ~10⁴ solves). Zero both first (no allocation:
        // the keys exist after the first solve).
        if let Some(timers) = self.solver.timers.as_mut() {
            timers.reset_timer("setup");
            timers.reset_timer("post-process");
        }
        self.solver.solve();

        let sol = &self.solver.solution;
        if sol.status != SolverStatus::Solved {
            let status = sol.status;
            return self.fallback(FallbackReason::NotSolved(status));
        }
        if !finite(&sol.x[..nh]) {
            return self.fallback(FallbackReason::NonFiniteSolution);
        }
        let raw0 = self.t[0] + sol.x[0];
        for k in 0..nh {
            self.plan[k] = (self.t[k] + sol.x[k]).max(u_min).min(u_max);
        }
        let clamped = dist(raw0, u_min, u_max);

        // Error bound (module doc).
        let norm2 = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let norm_inf = |v: &[f64]| v.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
        let (nx, ns, nz) = (norm2(&sol.x), norm2(&sol.s), norm2(&sol.z));
        let (tol_feas, tol_gap_abs, tol_gap_rel) = self.tol;
        let rho = tol_feas * 1f64.max(norm_inf(&self.b) + nx + ns);
        let delta = tol_feas * 1f64.max(norm_inf(&self.q) + nx + nz);
        let gamma = tol_gap_abs.max(tol_gap_rel * 1f64.max(sol.obj_val.abs().min(sol.obj_val_dual.abs())));
        let x_star = 2.0 * r_clamp * ((nh * (1 + self.levels)) as f64).sqrt();
        let q_slope = slope_bound(&self.limits, &self.settings, &self.t, u_prev);
        let mut w_sum = 0.0;
        for l in 0..self.levels {
            let rows = if self.has_slew && l == 0 {
                2.0 + (1.0 + core::f64::consts::SQRT_2) * (nh - 1) as f64
            } else {
                2.0 * nh as f64
            };
            w_sum += self.weights[l] * rows;
        }
        let eps = gamma + delta * x_star + rho * q_slope + (1.0 + 4.0 * r) * rho * rho + rho * w_sum;
        let error_bound = rho + eps.sqrt() + SHIFT_ULPS * f64::EPSILON * r_clamp * (nh as f64).sqrt();
        let objective = sol.obj_val + r * d_sq;
        let (iterations, solve_time) = (sol.iterations, sol.solve_time);

        // What the plan meets in the prediction.
        let mut violated = LimitSet::NONE;
        let mut skipped = LimitSet::NONE;
        let mut slew_excess = 0.0f64;
        if let Some(du) = self.limits.du_max() {
            if !prev_ok {
                skipped |= LimitSet::SLEW;
            }
            for k in 0..nh {
                let (prev, gain) = if k == 0 { (u_prev, 1.0) } else { (self.plan[k - 1], core::f64::consts::SQRT_2) };
                if !prev.is_finite() {
                    continue;
                }
                let e = dist(self.plan[k] - prev, -du, du);
                slew_excess = slew_excess.max(e);
                let tol = gain * error_bound + ROUNDING_ULPS * f64::EPSILON * (self.plan[k].abs() + prev.abs() + du);
                if e > tol {
                    violated |= LimitSet::SLEW;
                }
            }
        }
        let mut state_excess = [0.0f64; M];
        for bnd in 0..M {
            let (s, sb) = (self.bounded[bnd], self.limits.state_bounds()[bnd]);
            for k in 0..nh {
                let mut x = self.free[k * n + s];
                let mut mag = x.abs();
                for j in 0..=k {
                    let gu = self.h_pow[(k - j) * n + s] * self.plan[j];
                    x += gu;
                    mag += gu.abs();
                }
                let e = dist(x, sb.lo, sb.hi);
                state_excess[bnd] = state_excess[bnd].max(e);
                let side = if x < sb.lo { sb.lo } else { sb.hi };
                let tol = self.norm[bnd * nh + k] * error_bound
                    + ROUNDING_ULPS * f64::EPSILON * (mag + if side.is_finite() { side.abs() } else { 0.0 });
                if e > tol {
                    violated.insert(Limit::State(bnd));
                }
            }
        }
        HorizonStatus::Solved(HorizonSolution {
            u0: self.plan[0],
            clamped,
            iterations,
            objective,
            solve_time,
            error_bound,
            slew_excess,
            state_excess,
            violated,
            skipped,
        })
    }

    /// `self.t` meets the range, the slew and every box at every step (exact arithmetic on the
    /// prediction, no tolerance).
    fn plan_is_allowed(&self, prev_ok: bool, u_prev: f64) -> bool {
        let (n, nh) = (self.n, self.horizon);
        let (u_min, u_max) = (self.limits.u_min(), self.limits.u_max());
        if self.t.iter().any(|&t| t < u_min || t > u_max) {
            return false;
        }
        if let Some(du) = self.limits.du_max() {
            if prev_ok && (self.t[0] - u_prev).abs() > du {
                return false;
            }
            if self.t.windows(2).any(|p| (p[1] - p[0]).abs() > du) {
                return false;
            }
        }
        for bnd in 0..M {
            let (s, sb) = (self.bounded[bnd], self.limits.state_bounds()[bnd]);
            for k in 0..nh {
                let mut x = self.free[k * n + s];
                for j in 0..=k {
                    x += self.h_pow[(k - j) * n + s] * self.t[j];
                }
                if !(x >= sb.lo && x <= sb.hi) {
                    return false;
                }
            }
        }
        true
    }
}
