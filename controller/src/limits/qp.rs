//! The one-step limit problem of [`super`] as a quadratic program solved by Clarabel: the
//! independent check of [`Limits::project`](super::Limits::project), and the solver the benches
//! time. Not for the run-time path (Clarabel allocates and takes microseconds per solve).
//!
//! Owns: the QP encoding of the priority rule, one reusable Clarabel solver per number of state
//! bounds, and the bound on `|u_qp − u*|` that Clarabel's termination criteria imply.
//! Must not: share arithmetic with the projection beyond the problem data (it never sorts
//! interval ends or walks the priority list; it states the rule as one optimisation problem).
//!
//! # Encoding
//! In `u` (what the rule means; every σ is a violation measured in command units):
//!
//! ```text
//!   minimise   (u − t)² + M_s·σ_s + Σ_k M_k·σ_k
//!   subject to u ≤ u_max,  −u ≤ −u_min                     (hard)
//!              u − σ_s ≤ u_prev + du_max,  −u − σ_s ≤ du_max − u_prev,  σ_s ≥ 0
//!              s_k·u − σ_k ≤ (hi_k − c_k)/|g_k|,  −s_k·u − σ_k ≤ (c_k − lo_k)/|g_k|,  σ_k ≥ 0,   s_k = sign(g_k)
//! ```
//!
//! The state rows are `lo ≤ c + g·u ≤ hi` divided by `|g|`, so σ_k is the distance in `u`; a limit
//! that is not configured, skipped, or has `g = 0` gets `s_k = 0` and right-hand sides `R`, i.e.
//! only `σ_k ≥ 0`.
//!
//! * `t` is the rule's target (`u_law`, or its fallback) clamped to `[u_min − w, u_max + w]`,
//!   `w = u_max − u_min`: the rule's last stage projects onto a sub-interval of the range, where the
//!   clamped target gives the same point. (Clamping to the range itself would put the
//!   unconstrained minimum exactly on a bound whenever `u_law` is outside — a degenerate vertex
//!   where strict complementarity fails and an interior-point method converges only like √gap.)
//! * Every right-hand side is clamped to `[−R, R]`, `R = max(|u_min|, |u_max|) + w`: over the input
//!   range this changes each σ by a constant, so the minimiser is unchanged, and the data stay
//!   O(R) even for `g ≈ 0`.
//! * Clarabel solves it in `v = u − t`: `x = (v, σ_s, σ_0 … σ_{N−1})`, `½xᵀPx + qᵀx` with
//!   `P = diag(2, 0 …)`, `q = (0, M_s, M_0 …)`, and each row's right-hand side `rhs − s·t`. The
//!   objective is then `v² + Σ M σ ≥ 0` instead of `(u − t)² − t² + …`, whose cancellation left the
//!   duality gap stuck near 3e-12 in some cases.
//!
//! **Exact penalties.** On the range, `(u − t)²` has slope at most `Q = 2·max(t − u_min, u_max − t)
//! ≤ 4w` and each σ is convex with slope ±1 outside its interval. With the levels in priority order
//! (slew, state 0, …, state N−1), `M_last = Q + μ` and `M_j = Σ_{i>j} M_i + Q + μ` (`μ = w`): away
//! from the set a level allows given the levels before it, moving toward that set lowers the
//! objective at a rate ≥ μ whatever the later levels do, so the minimiser meets every level
//! lexicographically — the rule of [`super`] — and then minimises `(u − t)²`: it is the
//! projection's `u*` exactly (no approximation, no "large M").
//!
//! # How close Clarabel's answer is to `u*`
//! Clarabel stops with `Solved` when `gap < tol_gap_abs` or `gap/max(1, min(|f|,|d|)) <
//! tol_gap_rel`, `‖r_p‖₂ < tol_feas·max(1, ‖b‖∞ + ‖x‖₂ + ‖s‖₂)` and `‖r_d‖₂ < tol_feas·max(1, ‖q‖∞ +
//! ‖x‖₂ + ‖z‖₂)` (clarabel 0.11 `DefaultInfo::update`/`is_solved`, unscaled data). Write ρ, δ, γ
//! for those three right-hand sides (computed per solve from the returned x, s, z). With `û`
//! Clarabel's `u` and `ũ` it clamped to the range (`|û − ũ| ≤ ρ`):
//!
//! * weak duality with an inexact dual (`z ≥ 0`): `f* ≥ d + r_dᵀx*`, so `f(x̂) − f* ≤ γ + δ·‖x*‖₂`,
//!   with `‖x*‖₂ ≤ 2R·√(N+2)` (|v*| ≤ 2R, σ* ≤ 2R after the clamping);
//! * the reduced objective `F(u) = (u − t)² + Σ M_j σ_j(u)` (σ_j(u) the exact distances) at `ũ`
//!   exceeds `f(x̂)` by at most `ρ(Q + ρ) + 2ρ·ΣM`, because each row holds to within ρ, so
//!   `σ̂_j ≥ σ_j(ũ) − 2ρ`;
//! * `F` is 2-strongly convex and `u*` minimises it on the range, so `(ũ − u*)² ≤ F(ũ) − F*`.
//!
//! Hence `|û − u*| ≤ ρ + √(γ + 2δR√(N+2) + ρ(Q + ρ) + 2ρ·ΣM) + 8·ε_mach·R` (the last term: the
//! shift's roundings), computed per solve as [`QpSolution::error_bound`]. With the tolerances of
//! [`OneStepQp::settings`] (1e-12) and `|u| ≲ 20` it is ≲ 1.5e-3, dominated by `2ρ·ΣM` under the
//! square root. The square root is real, not slack in the proof: where the target sits exactly on
//! an active bound (a degenerate vertex) Clarabel's `u` is off by ~√gap (seen: 5.7e-7); elsewhere
//! its error is at rounding level (median 1e-14 in `tests/limits.rs`).

use clarabel::algebra::CscMatrix;
/// Clarabel's solve status, re-exported so callers need no direct `clarabel` dependency.
pub use clarabel::solver::SolverStatus;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SolverError, SupportedConeT::NonnegativeConeT,
};
use core::fmt;

use super::{Limits, Sample};

/// Why the QP could not be built or updated.
#[derive(Debug)]
pub enum QpError {
    /// Clarabel refused the problem or the settings.
    Build(SolverError),
    /// Clarabel refused a data update (cannot happen with presolve off; reported, not panicked).
    Update(String),
}

impl fmt::Display for QpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QpError::Build(e) => write!(f, "one-step QP: Clarabel setup failed: {e}"),
            QpError::Update(e) => write!(f, "one-step QP: Clarabel data update failed: {e}"),
        }
    }
}

impl std::error::Error for QpError {}

/// One Clarabel solve of the one-step problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSolution {
    /// Clarabel's command.
    pub u: f64,
    /// Clarabel's status (read from `solution.status`; `solve()` returns nothing).
    pub status: SolverStatus,
    pub iterations: u32,
    /// Primal objective `(u − t)² − t² + Σ M σ`.
    pub objective: f64,
    /// The bound on `|u − u*|` implied by the termination tolerances (module doc); meaningful only
    /// when `status` is `Solved`.
    pub error_bound: f64,
}

/// A Clarabel solver for the one-step problem with `N` state bounds, built once; each
/// [`solve`](OneStepQp::solve) updates `q`, `A` and `b` in place (fixed sparsity pattern, explicit
/// zeros kept) and re-solves.
pub struct OneStepQp<const N: usize> {
    solver: DefaultSolver<f64>,
    settings: DefaultSettings<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
}

/// Rounding of the shift u = t + v: each right-hand side `rhs − s·t` and `t + v` round once,
/// at most 1 ulp of 2R each.
const SHIFT_ULPS: f64 = 8.0;

/// Row indices (the constraint layout of the module doc).
const ROW_SLEW: usize = 2;
const fn row_state(k: usize) -> usize {
    5 + 3 * k
}

impl<const N: usize> OneStepQp<N> {
    /// Variables.
    const NV: usize = 2 + N;
    /// Constraint rows.
    const NC: usize = 5 + 3 * N;

    /// The settings every solve uses: defaults with presolve and printing off, the convergence
    /// tolerances tightened from 1e-8 to 1e-12, and the static KKT regularisation lowered from
    /// 1e-8 to 1e-12 — at 1e-8 the primal residual of cases where several limits meet at one
    /// point stalls near 2e-11 and Clarabel stops `AlmostSolved` (dynamic regularisation stays on).
    pub fn settings() -> DefaultSettings<f64> {
        // The plain struct, not the builder: nothing here can fail, so nothing to unwrap.
        DefaultSettings {
            verbose: false,
            presolve_enable: false,
            tol_gap_abs: 1e-12,
            tol_gap_rel: 1e-12,
            tol_feas: 1e-12,
            static_regularization_constant: 1e-12,
            ..DefaultSettings::default()
        }
    }

    /// Builds the solver with [`settings`](Self::settings) (pattern for `N` state bounds; values
    /// are placeholders until `solve`).
    pub fn new() -> Result<Self, QpError> {
        Self::with_settings(Self::settings())
    }

    /// Builds the solver with other settings (keep `presolve_enable = false`: with presolve on,
    /// Clarabel refuses the data updates). The error bound follows their tolerances.
    pub fn with_settings(settings: DefaultSettings<f64>) -> Result<Self, QpError> {
        // P = diag(2, 0, …): upper triangle, one entry.
        let mut p_colptr = vec![1usize; Self::NV + 1];
        p_colptr[0] = 0;
        let p = CscMatrix::new(Self::NV, Self::NV, p_colptr, vec![0], vec![2.0]);
        let (colptr, rowval, a) = Self::pattern();
        let a_mat = CscMatrix::new(Self::NC, Self::NV, colptr, rowval, a.clone());
        let q = vec![1.0; Self::NV];
        let b = vec![1.0; Self::NC];
        let cones = [NonnegativeConeT(Self::NC)];
        let solver = DefaultSolver::new(&p, &q, &a_mat, &b, &cones, settings.clone()).map_err(QpError::Build)?;
        Ok(OneStepQp { solver, settings, q, a, b })
    }

    /// The CSC pattern of A with all sign entries at +1.
    fn pattern() -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut val = Vec::new();
        // column u
        for (r, v) in [(0, 1.0), (1, -1.0), (ROW_SLEW, 1.0), (ROW_SLEW + 1, -1.0)] {
            rowval.push(r);
            val.push(v);
        }
        for k in 0..N {
            rowval.extend([row_state(k), row_state(k) + 1]);
            val.extend([1.0, -1.0]);
        }
        colptr.push(rowval.len());
        // column σ_s, then σ_k: −1 in their three rows.
        for first in [ROW_SLEW].into_iter().chain((0..N).map(row_state)) {
            rowval.extend([first, first + 1, first + 2]);
            val.extend([-1.0; 3]);
            colptr.push(rowval.len());
        }
        (colptr, rowval, val)
    }

    /// Solves the one-step problem for `limits` and `sample`.
    pub fn solve(&mut self, limits: &Limits<N>, sample: &Sample<N>) -> Result<QpSolution, QpError> {
        let (u_min, u_max) = (limits.u_min(), limits.u_max());
        let span = u_max - u_min;
        let r = u_min.abs().max(u_max.abs()) + span;
        let clamp_r = |v: f64| v.max(-r).min(r);
        let t = limits.target(sample.u_law, sample.u_prev).max(u_min - span).min(u_max + span);

        // Penalties, last level first.
        let quad_slope = 2.0 * (t - u_min).max(u_max - t);
        let mu = span;
        let mut m = [0.0; 1 + super::MAX_STATE_BOUNDS];
        let mut later = 0.0;
        for mj in m[..1 + N].iter_mut().rev() {
            *mj = later + quad_slope + mu;
            later += *mj;
        }
        let m_sum = later;

        // The variable is v = u − t (objective v² + Σ M σ: no −t² to cancel against the
        // penalties). A row with u-coefficient `s` and u-space right-hand side `rhs` becomes
        // s·v − σ ≤ rhs − s·t.
        self.q[0] = 0.0;
        self.q[1..].copy_from_slice(&m[..1 + N]);
        self.b[0] = u_max - t;
        self.b[1] = t - u_min;
        match limits.du_max() {
            Some(du) if sample.u_prev.is_finite() => {
                self.b[ROW_SLEW] = clamp_r(sample.u_prev + du) - t;
                self.b[ROW_SLEW + 1] = clamp_r(du - sample.u_prev) + t;
            }
            _ => {
                self.b[ROW_SLEW] = r - t;
                self.b[ROW_SLEW + 1] = r + t;
            }
        }
        self.b[ROW_SLEW + 2] = 0.0;
        for (k, (bound, next)) in limits.state_bounds().iter().zip(&sample.next).enumerate() {
            let row = row_state(k);
            let usable = next.c.is_finite() && next.g.is_finite() && next.g != 0.0;
            let sign = if usable { next.g.signum() } else { 0.0 };
            // v-column entries for this bound sit at 4 + 2k, 5 + 2k.
            self.a[4 + 2 * k] = sign;
            self.a[5 + 2 * k] = -sign;
            if usable {
                let ag = next.g.abs();
                self.b[row] = clamp_r((bound.hi - next.c) / ag) - sign * t;
                self.b[row + 1] = clamp_r((next.c - bound.lo) / ag) + sign * t;
            } else {
                self.b[row] = r;
                self.b[row + 1] = r;
            }
            self.b[row + 2] = 0.0;
        }

        let upd = |e: clarabel::solver::DataUpdateError| QpError::Update(e.to_string());
        self.solver.update_q(&self.q).map_err(upd)?;
        self.solver.update_A(&self.a).map_err(upd)?;
        self.solver.update_b(&self.b).map_err(upd)?;
        self.solver.solve();

        let sol = &self.solver.solution;
        let norm2 = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let norm_inf = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let (nx, ns, nz) = (norm2(&sol.x), norm2(&sol.s), norm2(&sol.z));
        let s = &self.settings;
        let rho = s.tol_feas * 1f64.max(norm_inf(&self.b) + nx + ns);
        let delta = s.tol_feas * 1f64.max(norm_inf(&self.q) + nx + nz);
        let gamma = s.tol_gap_abs.max(s.tol_gap_rel * 1f64.max(sol.obj_val.abs().min(sol.obj_val_dual.abs())));
        let x_star = 2.0 * r * (N as f64 + 2.0).sqrt();
        let eps = gamma + delta * x_star + rho * (quad_slope + rho) + 2.0 * rho * m_sum;
        Ok(QpSolution {
            u: t + sol.x[0],
            status: sol.status,
            iterations: sol.iterations,
            objective: sol.obj_val,
            error_bound: rho + eps.sqrt() + SHIFT_ULPS * f64::EPSILON * r,
        })
    }
}
