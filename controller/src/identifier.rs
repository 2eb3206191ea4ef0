//! Recursive-least-squares identifier of θ = (wa, wb, wc, pa, pb, pc), paper eq. (16).
//!
//! # Regression (law.md eq. 10, paper eqs. 11–13)
//!
//! ```text
//!   ẋ2 = wa·x3 − wb·x2 − wc                       block W: θ_W = (wa, wb, wc)
//!   ẋ3 = pa·x4·g(x3,x4) − pb·x3 − pc·x2           block P: θ_P = (pa, pb, pc)
//!   g  = sqrt(Ps − x3·tanh(a·x4/2))               (Ps and a known)
//! ```
//!
//! Only *measured* x2, x3, x4 enter; the plant's derivatives are never read. Every signal of both
//! sides goes through the same state-variable filter (SVF)
//! `F(s) = ω²/(s² + 2ζωs + ω²)`, and because F is linear and time-invariant the filtered relation
//! `s·F[x2] = wa·F[x3] − wb·F[x2] − wc·F[1]` (and likewise for ẋ3) holds exactly once the filter's
//! initial transient has decayed. `s·F[x2]` is the filter's second state, so no numerical
//! differentiation happens. Three filters suffice: on x2, x3 and x4·g (F\[1\] = 1).
//!
//! * Bandwidth ω = 500 rad/s, ζ = 1 (default). The SVF does not have to pass the signal band
//!   (both sides are filtered alike); ω trades derivative noise (the noise in s·F\[x\] grows as
//!   ω^(3/2)) against the length of the transients that a filter restart or an abrupt parameter
//!   change leaves in the filtered relation (99 % settled after ≈ 6.6/ω = 13 ms at ζ = 1). ζ = 1 gives
//!   real poles, hence a monotone step response: the transient after a load step does not
//!   overshoot. ω·h = 0.05 at h = 0.1 ms.
//! * Discretisation: exact for a first-order-hold (linearly interpolated) input, computed once
//!   from the matrix exponential of the augmented system. With linear interpolation the derivative
//!   channel of x2 and the filtered ẋ2 differ only by O(h²) terms; noise-free estimates are biased
//!   by ≤ 2.5e-5 relative (a zero-order hold, i.e. a common half-sample delay, gives 2e-4…8e-4;
//!   both are far below the effect of sensor noise). It matters because in ẋ3 the terms pa·x4·g
//!   and pc·x2 are each ≈31× the size of ẋ3 itself.
//! * After the filters are (re)started the first `settle_time` (default 20 ms = 10/ω) is not used
//!   for identification ([`IdentifierStatus::Settling`]).
//!
//! # Normalisation
//! The estimator works on ϑ = θ/θ_nom (componentwise), so all six unknowns are ≈1 and one P0 =
//! 5000·I is meaningful for all of them (θ itself spans 2 … 4.6e5). The regressor columns are
//! multiplied by θ_nom accordingly.
//!
//! # Form of the update: two 3×3 information-form blocks
//! The regressor of eq. (13b) is block diagonal (row 1 only involves θ_W, row 2 only θ_P) and
//! P0 = p0·I is block diagonal, so the 6×6 recursion keeps P block diagonal for ever: it is
//! *exactly* two independent 3-parameter, single-output recursions. Running them as two blocks
//! costs less than a 6×6 update, needs no 2×2 inverse, and lets each block have its own reset
//! detector (the two equations have different units and noise levels, and a load step only
//! affects block W).
//!
//! Each block steps the information matrix Q = P⁻¹ (law.md: explicit Euler on dP/dt escapes within
//! 1 ms because h·P0·|φ|² ≈ 5e5…5e8 at t = 0):
//!
//! ```text
//!   Q⁺ = (1 − α·h)·Q + h·φφᵀ,    ϑ⁺ = ϑ + h·(Q⁺)⁻¹·φ·e,    e = y − φᵀϑ (a-priori error),
//!   published ϑ̂ = Π(ϑ) (projection onto the box, below)
//! ```
//!
//! This is ordinary discrete RLS with forgetting factor μ = 1 − α·h and the exact minimiser of the
//! discretised cost of eq. (15a). It is stepped on Q itself rather than on P with the inversion
//! lemma: on the first samples h·φᵀPφ ≈ 5e8 and the lemma's subtraction P − Pφφᵀ P/(…) cancels
//! about nine digits per step, whereas the Q update only scales by μ > 0 and adds a PSD term, so Q
//! stays symmetric positive definite by construction. (Q⁺)⁻¹φ comes from a 3×3 Cholesky
//! factorisation (stack only, no allocation).
//!
//! # Forgetting schedule (paper eq. 15a)
//! α(t_n) = α_max − λ·(α_max − α(t_{n−1})) applied once per identification sample, λ = 0.99,
//! α_max = 1 s⁻¹ (the paper's α(t_n) = 1 − λ(1 − α(t_{n−1})) has the fixed point 1 s⁻¹; law.md
//! errata: λ per sample would remember only 10 ms, the rate α is what is meant). The rate grows
//! from α(0) (default 0, no forgetting at start-up) toward α_max with a time constant of
//! h/(1 − λ) ≈ 10 ms at h = 0.1 ms; in steady state the memory is 1/α_max = 1 s.
//!
//! # Covariance bound
//! Forgetting inflates P in directions the data do not excite (P ∝ e^{αt} there). After every step
//! the trace of each block's P = Q⁻¹ may not exceed max(`trace_cap`, its value before the step);
//! if it would, Q is scaled up. Default cap 3·p0 = 15 000 = trace of P0: forgetting never grows P
//! beyond its initial size; only a reset may set P above the cap, after which P can only shrink
//! until it is back under the cap. Hence λ_min(Q) ≥ 1/max(cap, trace after the last reset) and the
//! Cholesky factorisation is always well defined.
//!
//! # Projection
//! The recursion keeps its own unconstrained least-squares estimate; the published estimate
//! ([`Identifier::estimates`]) is that estimate clamped componentwise to the box \[lower, upper\]
//! (multiples of the nominal value). Clamping the recursion's state itself was tried and rejected:
//! after a reset the first few samples' least-squares solution can be far off in poorly excited
//! directions, and a clamped state no longer satisfies the normal equations, so each a-priori
//! error then pushes it further along the weak direction (measured: ŵa pinned at 0.1·wa and
//! ŵc at its bound for > 50 ms with sensor noise). Default box: wa, pa, pc ∈ \[0.1, 10\]×nominal
//! (strictly positive: the control law divides by ŵa and p̂a·g), wb, pb ∈ \[0, 20\]× (friction and
//! leakage non-negative), wc ∈ \[−10, 100\]× = \[−20, 200\] s⁻² (load of either sign, and room for the
//! ×10 step to 20 s⁻²).
//!
//! # Fast re-convergence: covariance resetting
//! With α = 1 s⁻¹ alone ŵc follows ≈ 2 + 18(1 − e^{−t}) after the load step: measured 2.7 s to
//! reach ±5 % (test `forgetting_alone_recovers_slowly`). Each block therefore watches its a-priori
//! prediction error e:
//!
//! * m = first-order low-pass of e (`detect_time_constant` 3 ms: removes most of the
//!   SVF-band-limited sensor noise but follows a persistent jump within a few ms);
//! * L = running mean of m² (`level_time_constant` 0.1 s; a plain mean over the first 0.1 s so it
//!   is not biased toward its zero start; once armed, samples are winsorised at 9·L so that the
//!   rising edge of a jump barely inflates L before the test fires);
//! * detection when `m² > reset_threshold · max(L, (reset_floor·RMS(y))²)`, i.e. |m| > 5× its
//!   running RMS and > 0.2 % of the block output's RMS (the floor stops noise-free operation, where
//!   L is round-off sized, from resetting on nothing);
//! * the reset follows `reset_delay` = 10 ms after the detection: the jump itself leaves an SVF
//!   transient (the filtered wc·F\[1\] does not step instantly) that would otherwise be fitted by the
//!   fresh least squares (measured: resetting at detection leaves ŵc > 5 % off for > 0.5 s with a
//!   large reset covariance);
//! * the reset sets P = diag(σ_i²)/S, where σ = `reset_prior_std` is the prior standard deviation of
//!   a jump (default wc 10×, wb and pb 3×, wa, pa, pc 0.5× nominal: the load is what changes
//!   most; inertia, displacement and bulk modulus much less) and S = 2·τ_detect·L is the noise
//!   intensity of e before the jump, the largest element clamped to \[p0, p_reset_max = 1e8\]. This
//!   is the Bayesian prior for a jump of that size given the measured noise: with bench sensor noise
//!   it gives P_wc ≈ 1e4 ≈ P0; noise-free it gives 1e8. Why not plain P0: the constant regressor
//!   of wc is ≈0.3 % of ẋ2 and is separated from wa·x3 only slowly (the smallest eigenvalue of Q
//!   grows ∝ T⁵ over the first tens of ms), so the P0 prior (1/5000) holds ŵc near its old value
//!   for 30–120 ms (measured over 12 step instants, noise-free: 25–117 ms, vs 16–47 ms with the
//!   prior above). Why anisotropic: with the same σ for all, the first post-reset samples put the
//!   error on the biggest regressor (wa·x3): at one step instant ŵa briefly went to 2.5·wa (with
//!   the default σ: ŵa stays within −11 %…+11 % noise-free);
//! * only the block whose error jumped is reset; the detector is disarmed for `reset_holdoff`
//!   (50 ms) after start-up and after each reset and L := max(L, m²) at the detection, so a reset
//!   cannot re-trigger itself.
//!
//! False resets measured: none in 6 × 20 s with bench sensor noise and 3 × 20 s with 3× that noise
//! (open loop, no parameter change). Quiet-to-active transitions without noise may trigger a
//! harmless reset (L has decayed to round-off); with exact data the re-solve is immediate.
//!
//! # Measured (tests in controller/tests/identifier.rs, open loop, RK4 at 0.1 ms)
//! * noise-free, start ±30 % off: all six within 5 % from 55–69 ms (20 ms of it filter settling),
//!   for a = 1e4, 1e3, 1e2; after wc 2 → 20 at 1.5 s: ŵc (and all six) within 5 % from +21–22 ms;
//!   over 6 other step instants 18–37 ms (a plain reset to P0: 32–112 ms);
//! * bench sensor noise: ŵc within 5 % for good from 0.34–0.41 s; worst errors over the last 3 s
//!   of 10 s ≈ wa 0.02 %, wb 0.1 %, wc 1.6–1.9 %, pa 0.1 %, pb 0.5–0.8 %, pc 0.1 %; after the load
//!   step ŵc within 10 % from +35…135 ms and within 5 % from +38…216 ms (8 step instants), ŵa
//!   transiently within −14 %…+11 %.
//!
//! # Bad measurements
//! Non-finite x2, x3, x4, values beyond the plausibility `limits`, or Ps − x3·tanh(a·x4/2) < 0
//! (no real g): the sample is skipped, the estimates and the covariance are not touched,
//! [`IdentifierStatus::Skipped`] says why, and the filters are restarted at the next valid sample (their history is no longer consistent with the
//! model), which then settles for `settle_time` before identification resumes. x1 and u are not
//! used (the valve equation is known); u is part of the API so the caller passes the full sample.

use core::fmt;

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};

use core::marker::PhantomData;

use crate::model::{Model, Vector};
// The published model's own types (not those of the editable `models/ehs.model`): the
// settings below name its parameters and states.
use crate::models::published::{Params, State};

/// Winsorisation of the error level: samples above 9·L (3σ of a Gaussian m) count as 9·L.
const WINSOR: f64 = 9.0;

/// The six parameters of the published model's regression (paper eqs. 11–13), in the order of
/// the two blocks. The regression below is written by hand for those equations: a model `M` is
/// bound to it by these names at [`Identifier::new`], which refuses a model that lacks one of
/// them or estimates anything else.
const NAMES: [&str; 6] = ["wa", "wb", "wc", "pa", "pb", "pc"];
/// The measured states the regression reads (x1 is not used).
const STATE_NAMES: [&str; 3] = ["x2", "x3", "x4"];
/// The known constants in g = sqrt(Ps − x3·tanh(a·x4/2)).
const KNOWN_NAMES: [&str; 2] = ["Ps", "a"];

/// θ in the identifier's block order, read by name (a settings struct of the published model).
fn theta6(p: &Params) -> [f64; 6] {
    [p.wa, p.wb, p.wc, p.pa, p.pb, p.pc]
}

/// Tuning of the identifier. All times in s, rates in s⁻¹. Bounds are in multiples of the nominal
/// parameter values passed to [`Identifier::new`] (the estimator works on θ/θ_nom).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentifierSettings {
    /// λ of the forgetting schedule α_n = α_max − λ(α_max − α_{n−1}), per sample; in (0, 1\].
    pub lambda: f64,
    /// α(0), initial forgetting rate \[s⁻¹\], ≥ 0.
    pub alpha0: f64,
    /// α_max, limit of the forgetting rate \[s⁻¹\] (paper: 1); memory 1/α_max in steady state.
    pub alpha_max: f64,
    /// P0 = p0·I on the normalised parameters (paper: 5000); also the smallest covariance a reset
    /// sets (and the reset value when `reset_prior_std` is all zero).
    pub p0: f64,
    /// Cap on trace(P) of each 3×3 block (normalised units) for the growth caused by forgetting;
    /// must be ≥ 3·p0. Only a reset may set P above it (see `reset_prior_std`).
    pub trace_cap: f64,
    /// SVF natural frequency ω \[rad/s\]; ω·h ≤ 0.5 required.
    pub svf_bandwidth: f64,
    /// SVF damping ζ (> 0); 1 = critically damped (monotone step response).
    pub svf_damping: f64,
    /// Time after a filter (re)start during which no update is made \[s\].
    pub settle_time: f64,
    /// Lower bounds of θ/θ_nom (projection box). lower.wa and lower.pa must be > 0.
    pub lower: Params,
    /// Upper bounds of θ/θ_nom (projection box).
    pub upper: Params,
    /// Enable covariance resetting on a jump of the prediction error.
    pub reset_enabled: bool,
    /// Reset when (low-passed error)² exceeds this multiple of its running level; > 1.
    pub reset_threshold: f64,
    /// Time constant of the low-pass applied to the prediction error before the test \[s\].
    pub detect_time_constant: f64,
    /// Time constant of the running levels (error level and output RMS) \[s\].
    pub level_time_constant: f64,
    /// Floor of the error level, relative to the RMS of the block's output y; ≥ 0.
    pub reset_floor: f64,
    /// Detector disarmed for this long after start-up and after each reset \[s\].
    pub reset_holdoff: f64,
    /// Prior standard deviation σ_i of a parameter jump, in multiples of nominal, that sets the
    /// covariance after a reset: P := diag(σ_i²)/S, S = 2·τ_detect·L the noise intensity estimated
    /// from the pre-jump error level L, scaled so that its largest element lies in
    /// \[p0, p_reset_max\]. All zero = always reset to P0·I. Either all zero or all > 0.
    pub reset_prior_std: Params,
    /// Largest covariance a reset may set (normalised units), ≥ p0.
    pub p_reset_max: f64,
    /// Delay between the detection of a jump and the reset \[s\]: lets the SVF transient that the
    /// jump itself leaves in the filtered relation decay before the fresh least squares starts.
    pub reset_delay: f64,
    /// Plausibility limits |x2| \[rad/s\], |x3| \[bar\], |x4| \[cm²\] of a measurement (x1 is not
    /// used); a sample beyond them is skipped ([`SkipReason::OutOfRange`]) so that an absurd but
    /// finite reading cannot poison the filters for their ≈13 ms memory. Defaults: 1000 rad/s
    /// (bench peak ≈ 75), 200 bar (Ps = 70), 1 cm² (valve limit 0.265).
    pub limits: State,
}

impl Default for IdentifierSettings {
    /// law.md values: λ = 0.99, α: 0 → 1 s⁻¹, P0 = 5000·I, SVF 500 rad/s ζ = 1, cap = trace(P0).
    fn default() -> Self {
        Self {
            lambda: 0.99,
            alpha0: 0.0,
            alpha_max: 1.0,
            p0: 5000.0,
            trace_cap: 3.0 * 5000.0,
            svf_bandwidth: 500.0,
            svf_damping: 1.0,
            settle_time: 0.02,
            lower: Params { wa: 0.1, wb: 0.0, wc: -10.0, pa: 0.1, pb: 0.0, pc: 0.1 },
            upper: Params { wa: 10.0, wb: 20.0, wc: 100.0, pa: 10.0, pb: 20.0, pc: 10.0 },
            reset_enabled: true,
            reset_threshold: 25.0,
            detect_time_constant: 0.003,
            level_time_constant: 0.1,
            reset_floor: 2e-3,
            reset_holdoff: 0.05,
            reset_delay: 0.01,
            limits: State { x1: f64::INFINITY, x2: 1000.0, x3: 200.0, x4: 1.0 },
            reset_prior_std: Params { wa: 0.5, wb: 3.0, wc: 10.0, pa: 0.5, pb: 3.0, pc: 0.5 },
            p_reset_max: 1e8,
        }
    }
}

/// Why [`Identifier::new`] refused its arguments.
#[derive(Clone, Debug, PartialEq)]
pub enum IdentifierError {
    /// The sample period h is not a positive finite number.
    NonPositiveStep { h: f64 },
    /// A field of [`IdentifierSettings`] is out of range.
    InvalidSetting { field: &'static str, reason: &'static str },
    /// The model lacks a name the hand-written regression reads, or estimates one it does not
    /// know (the regression describes the published model, law.md eq. 10).
    ModelMismatch { what: &'static str, name: String },
    /// A known constant (Ps or a) is not positive and finite.
    InvalidKnown { field: &'static str, value: f64 },
    /// A nominal parameter is not positive and finite (it is the normalisation scale).
    NonPositiveNominal { field: &'static str, value: f64 },
    /// The projection box of a parameter is empty or not finite.
    InvalidBounds { field: &'static str, lower: f64, upper: f64 },
    /// An initial estimate lies outside the projection box (physical units) or is not finite.
    InitialOutOfBounds { field: &'static str, value: f64, lower: f64, upper: f64 },
}

impl fmt::Display for IdentifierError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonPositiveStep { h } => {
                write!(f, "sample period h = {h} must be > 0 and finite")
            }
            Self::InvalidSetting { field, reason } => write!(f, "setting `{field}`: {reason}"),
            Self::ModelMismatch { what, name } => write!(
                f,
                "the identifier's hand-written regression describes the published model (law.md eq. 10): {what} `{name}`"
            ),
            Self::InvalidKnown { field, value } => {
                write!(f, "known constant `{field}` = {value} must be > 0 and finite")
            }
            Self::NonPositiveNominal { field, value } => {
                write!(f, "nominal `{field}` = {value} must be > 0 and finite (normalisation scale)")
            }
            Self::InvalidBounds { field, lower, upper } => {
                write!(f, "bounds of `{field}` [{lower}, {upper}] (× nominal) are empty or not finite")
            }
            Self::InitialOutOfBounds { field, value, lower, upper } => {
                write!(f, "initial `{field}` = {value} is not inside the bounds [{lower}, {upper}]")
            }
        }
    }
}

impl std::error::Error for IdentifierError {}

/// Why a sample was not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkipReason {
    /// x2, x3 or x4 is NaN or infinite.
    NonFinite,
    /// Ps − x3·tanh(a·x4/2) < 0: g has no real value.
    OutOfDomain,
    /// |x2|, |x3| or |x4| beyond the plausibility limits of the settings.
    OutOfRange,
    /// The update produced a non-finite number (e.g. absurdly large but finite measurements);
    /// nothing was committed.
    NumericalFault,
}

/// Outcome of one [`Identifier::update`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdentifierStatus {
    /// Estimates updated.
    Updated,
    /// A covariance reset (in at least one block) happened, then the estimates were updated.
    Reset,
    /// Filters (re)starting after start-up or a skipped sample; estimates unchanged.
    Settling,
    /// The sample was rejected; estimates, covariance and filters are unchanged (filters restart
    /// at the next valid sample).
    Skipped(SkipReason),
}

/// Discrete state-variable filter coefficients (shared by the channels), on the scaled state
/// w = (F\[v\], s·F\[v\]/ω).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SvfCoeffs {
    phi: Matrix2<f64>,
    gamma0: Vector2<f64>,
    gamma1: Vector2<f64>,
    omega: f64,
}

impl SvfCoeffs {
    /// Exact discretisation of ω²/(s² + 2ζωs + ω²) for a linearly interpolated input:
    /// w⁺ = Φw + Γ0·v_n + Γ1·(v_{n+1} − v_n), from exp(\[\[A h, B h, 0\], \[0, 0, 1\], \[0, 0, 0\]\]).
    pub(crate) fn new(omega: f64, zeta: f64, h: f64) -> Self {
        let wh = omega * h;
        let mut m = SMatrix::<f64, 4, 4>::zeros();
        m[(0, 1)] = wh;
        m[(1, 0)] = -wh;
        m[(1, 1)] = -2.0 * zeta * wh;
        m[(1, 2)] = wh;
        m[(2, 3)] = 1.0;
        // nalgebra's Padé scaling-and-squaring exponential, once at construction.
        let e = m.exp();
        Self {
            phi: Matrix2::new(e[(0, 0)], e[(0, 1)], e[(1, 0)], e[(1, 1)]),
            gamma0: Vector2::new(e[(0, 2)], e[(1, 2)]),
            gamma1: Vector2::new(e[(0, 3)], e[(1, 3)]),
            omega,
        }
    }
}

/// One filter channel: scaled state and the previous input sample.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Channel {
    w: Vector2<f64>,
    pub(crate) last: f64,
}

impl Channel {
    pub(crate) fn start(v: f64) -> Self {
        Self { w: Vector2::new(v, 0.0), last: v }
    }
    #[inline(always)]
    pub(crate) fn step(&self, c: &SvfCoeffs, v: f64) -> Self {
        Self { w: c.phi * self.w + c.gamma0 * self.last + c.gamma1 * (v - self.last), last: v }
    }
    /// F\[v\]
    #[inline(always)]
    pub(crate) fn value(&self) -> f64 {
        self.w[0]
    }
    /// s·F\[v\]
    #[inline(always)]
    pub(crate) fn derivative(&self, c: &SvfCoeffs) -> f64 {
        self.w[1] * c.omega
    }
}

/// One 3-parameter single-output RLS block in information form, with its reset detector.
#[derive(Clone, Copy, Debug)]
struct Block {
    /// Unconstrained least-squares estimate of θ/θ_nom (the recursion's own state).
    theta: Vector3<f64>,
    /// Published estimate: `theta` projected onto the box.
    output: Vector3<f64>,
    /// Information matrix Q = P⁻¹ (normalised).
    q: Matrix3<f64>,
    lower: Vector3<f64>,
    upper: Vector3<f64>,
    /// Error detector of the block's equation.
    det: ErrorDetector,
    /// Updates since start-up or the last reset (detector armed after the hold-off).
    since_reset: u64,
    /// Samples left until a detected jump triggers the reset, and the error level before it.
    pending: Option<(u64, f64)>,
    /// Squared prior standard deviations σ_i² of a jump (normalised); zero = reset to P0.
    prior_var: Vector3<f64>,
    /// Diagonal of P set by the last reset.
    last_reset_p: Vector3<f64>,
    /// Samples averaged into the running levels so far (bias-corrected start of the averages).
    n_level: u64,
    resets: u32,
    /// Last a-priori prediction error e.
    last_error: f64,
    /// trace(P) after the last update.
    trace_p: f64,
}

/// Per-sample constants of the block recursion (shared with [`crate::adaptive`], whose blocks
/// carry their own trace cap).
#[derive(Clone, Copy, Debug)]
pub(crate) struct RlsConsts {
    pub(crate) h: f64,
    pub(crate) p0: f64,
    pub(crate) p_reset_max: f64,
    pub(crate) detect_tau: f64,
    pub(crate) trace_cap: f64,
    pub(crate) reset_enabled: bool,
    pub(crate) threshold: f64,
    pub(crate) c_detect: f64,
    pub(crate) c_level: f64,
    /// [`steady_from`]`(c_level)`.
    pub(crate) level_steady_from: u64,
    pub(crate) floor2: f64,
    pub(crate) holdoff: u64,
    pub(crate) delay: u64,
}

/// The reset test of one equation (one per block here, one per equation in [`crate::adaptive`]):
/// low-passed a-priori error m, running level L of m², running mean of y².
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ErrorDetector {
    /// Low-passed a-priori prediction error m \[output units\].
    pub(crate) m: f64,
    /// Running mean of m² (winsorised once armed).
    pub(crate) level: f64,
    /// Running mean of y².
    pub(crate) y_ms: f64,
    /// m² of the current sample.
    pub(crate) m2: f64,
}

impl ErrorDetector {
    /// Low-passes the a-priori error `e`, updates the mean of y² and tests for a jump; on a
    /// detection (only when `armed`) returns the level before it and raises the level to m².
    #[inline(always)]
    pub(crate) fn observe(&mut self, k: &RlsConsts, e: f64, y: f64, c_level: f64, armed: bool) -> Option<f64> {
        self.m += k.c_detect * (e - self.m);
        self.y_ms += c_level * (y * y - self.y_ms);
        self.m2 = self.m * self.m;
        let reference = self.level.max(k.floor2 * self.y_ms);
        if armed && self.m2 > k.threshold * reference {
            let pre_level = self.level;
            self.level = self.level.max(self.m2);
            Some(pre_level)
        } else {
            None
        }
    }

    /// The level update after the block's reset decision: at a reset L := max(L, m²), so the
    /// reset cannot re-trigger itself; otherwise the running mean, winsorised at 9·L (3σ) when
    /// armed so that the rising edge of a jump cannot inflate the level by more than a factor
    /// e^{8·c·n} before it is detected; during the hold-off: plain.
    #[inline(always)]
    pub(crate) fn settle(&mut self, reset: bool, armed: bool, c_level: f64) {
        if reset {
            self.level = self.level.max(self.m2);
        } else {
            let sample = if armed { self.m2.min(WINSOR * self.level) } else { self.m2 };
            self.level += c_level * (sample - self.level);
        }
    }

    pub(crate) fn is_finite(&self) -> bool {
        self.m.is_finite() && self.level.is_finite() && self.y_ms.is_finite()
    }
}

/// Coefficient of the running means at the `n`-th sample: max(c, 1/n), i.e. a plain mean over the
/// first 1/c samples, so they are not biased toward their zero initial value.
#[inline(always)]
pub(crate) fn level_coefficient(k: &RlsConsts, n: u64) -> f64 {
    mean_coefficient_from(k.c_level, n, k.level_steady_from)
}

/// max(c, 1/n) for c in (0, 1\]: past n = 1/c + 2 the answer is c (1/n < c with a margin far
/// beyond rounding), so the division a sample costs is made only over the first 1/c samples.
#[cfg_attr(not(test), allow(dead_code))] // the definition; the control path uses `_from`
#[inline(always)]
pub(crate) fn mean_coefficient(c: f64, n: u64) -> f64 {
    if (n as f64) * c > 1.0 + 2.0 * c { c } else { c.max(1.0 / n as f64) }
}

/// The first n at which [`mean_coefficient`]`(c, n)` is c by its test `n·c > 1 + 2c` (the
/// test is monotone in n), `u64::MAX` when none is found within f64's exact integers (c not in
/// (0, 1\], or tiny).
pub(crate) fn steady_from(c: f64) -> u64 {
    let holds = |n: u64| (n as f64) * c > 1.0 + 2.0 * c;
    if !(c > 0.0 && c <= 1.0) || (1.0 + 2.0 * c) / c > 9.0e15 {
        return u64::MAX;
    }
    let mut n = ((1.0 + 2.0 * c) / c) as u64;
    while n > 1 && holds(n - 1) {
        n -= 1;
    }
    while !holds(n) {
        n += 1;
    }
    n
}

/// [`mean_coefficient`] with its threshold [`steady_from`]`(c)` known: the same value, by an
/// integer comparison on the common path (every sample past the first 1/c).
#[inline(always)]
pub(crate) fn mean_coefficient_from(c: f64, n: u64, steady: u64) -> f64 {
    if n >= steady { c } else { c.max(1.0 / n as f64) }
}

/// Counts a pending reset down: the error level before the jump when it is due now.
#[inline(always)]
pub(crate) fn count_down(pending: &mut Option<(u64, f64)>) -> Option<f64> {
    match *pending {
        Some((0, pre_level)) => {
            *pending = None;
            Some(pre_level)
        }
        Some((n, pre_level)) => {
            *pending = Some((n - 1, pre_level));
            None
        }
        None => None,
    }
}

/// Diagonal of P after a reset, into `out`: the prior of the jump P = diag(σ_i²)/S, S ≈ 2·τ·L the
/// noise intensity of e before the jump (`pre_level` = L); the largest element is clamped to
/// \[p0, p_reset_max\], the others keep their ratios. All σ zero: P0.
pub(crate) fn reset_covariance(k: &RlsConsts, pre_level: f64, prior_var: &[f64], out: &mut [f64]) {
    let s_noise = 2.0 * k.detect_tau * pre_level;
    let v_max = prior_var.iter().fold(0.0f64, |a, b| a.max(*b));
    for (o, v) in out.iter_mut().zip(prior_var) {
        *o = if v_max > 0.0 {
            let scale = if s_noise > 0.0 { v_max / s_noise } else { k.p_reset_max };
            v * (scale.clamp(k.p0, k.p_reset_max) / v_max)
        } else {
            k.p0
        };
    }
}

impl Block {
    fn new(theta: Vector3<f64>, lower: Vector3<f64>, upper: Vector3<f64>, prior_std: Vector3<f64>, p0: f64) -> Self {
        Self {
            theta,
            output: theta,
            q: Matrix3::identity() / p0,
            lower,
            upper,
            det: ErrorDetector::default(),
            since_reset: 0,
            pending: None,
            prior_var: prior_std.component_mul(&prior_std),
            last_reset_p: Vector3::repeat(p0),
            n_level: 0,
            resets: 0,
            last_error: 0.0,
            trace_p: 3.0 * p0,
        }
    }

    /// A-priori error, reset detector and (possibly) the reset; the RLS step itself follows in
    /// [`rls_pair`].
    #[inline(always)]
    fn detect(&mut self, k: &RlsConsts, phi: &Vector3<f64>, y: f64) -> Detected {
        let old_trace = self.trace_p;
        let b = self;
        let e = y - phi.dot(&b.theta);
        b.last_error = e;

        // Reset detector (on the a-priori error, before this sample's information is added).
        b.n_level = b.n_level.saturating_add(1);
        let c_level = level_coefficient(k, b.n_level);
        let armed = k.reset_enabled && b.since_reset >= k.holdoff && b.pending.is_none();
        if let Some(pre_level) = b.det.observe(k, e, y, c_level, armed) {
            b.pending = Some((k.delay, pre_level));
        }
        let reset = count_down(&mut b.pending);
        if let Some(pre_level) = reset {
            let mut p = Vector3::zeros();
            reset_covariance(k, pre_level, b.prior_var.as_slice(), p.as_mut_slice());
            b.last_reset_p = p;
            b.q = Matrix3::from_diagonal(&p.map(|v| 1.0 / v));
            b.det.settle(true, armed, c_level);
            b.since_reset = 0;
            b.resets = b.resets.saturating_add(1);
        } else {
            b.det.settle(false, armed, c_level);
            b.since_reset = b.since_reset.saturating_add(1);
        }

        let previous_trace = if reset.is_some() { b.last_reset_p.sum() } else { old_trace };
        Detected { e, reset: reset.is_some(), previous_trace }
    }
}

/// A block after its reset detector ran: what the information-form RLS step needs.
struct Detected {
    /// A-priori prediction error.
    e: f64,
    reset: bool,
    /// trace(P) before this step (after the reset, if any): the cap may not go below it.
    previous_trace: f64,
}

/// Information-form RLS step of the two blocks at once (W in lane 0, P in lane 1):
/// Q⁺ = μ·Q + h·φφᵀ, ϑ⁺ = ϑ + h·(Q⁺)⁻¹φ·e with the trace cap, then the finiteness check. Both
/// blocks are independent; they are interleaved lane by lane only so that the two chains of
/// square roots and divisions of the 3×3 Cholesky factorisations overlap.
#[inline(always)]
fn rls_pair(
    k: &RlsConsts,
    mu: f64,
    phi: [&Vector3<f64>; 2],
    blocks: [&mut Block; 2],
    d: [Detected; 2],
) -> Option<[bool; 2]> {
    let hh = k.h;
    // [expr at lane 0, expr at lane 1]
    macro_rules! lanes {
        (|$l:ident| $e:expr) => {
            [
                {
                    let $l = 0usize;
                    $e
                },
                {
                    let $l = 1usize;
                    $e
                },
            ]
        };
    }
    let f = |l: usize, i: usize| phi[l][i];
    let qs = [blocks[0].q, blocks[1].q];
    let q = |l: usize, r: usize, c: usize| qs[l][(r, c)];
    // Q is exactly symmetric (it starts diagonal, and μ·Q_ij + h·φ_iφ_j, a common scale factor
    // and a diagonal reset all preserve exact symmetry), so only the lower triangle is computed
    // and mirrored.
    let q00 = lanes!(|l| q(l, 0, 0) * mu + f(l, 0) * f(l, 0) * hh);
    let q10 = lanes!(|l| q(l, 1, 0) * mu + f(l, 1) * f(l, 0) * hh);
    let q20 = lanes!(|l| q(l, 2, 0) * mu + f(l, 2) * f(l, 0) * hh);
    let q11 = lanes!(|l| q(l, 1, 1) * mu + f(l, 1) * f(l, 1) * hh);
    let q21 = lanes!(|l| q(l, 2, 1) * mu + f(l, 2) * f(l, 1) * hh);
    let q22 = lanes!(|l| q(l, 2, 2) * mu + f(l, 2) * f(l, 2) * hh);
    // 3×3 Cholesky Q⁺ = L·Lᵀ on the stack, then L⁻¹ explicitly: trace(P) = ‖L⁻¹‖²_F and
    // (Q⁺)⁻¹φ = L⁻ᵀ(L⁻¹φ). None if Q⁺ is not (numerically) positive definite.
    let l00 = sqrt_positive2(q00)?;
    let l10 = lanes!(|l| q10[l] / l00[l]);
    let l20 = lanes!(|l| q20[l] / l00[l]);
    let l11 = sqrt_positive2(lanes!(|l| q11[l] - l10[l] * l10[l]))?;
    let l21 = lanes!(|l| (q21[l] - l20[l] * l10[l]) / l11[l]);
    let l22 = sqrt_positive2(lanes!(|l| q22[l] - l20[l] * l20[l] - l21[l] * l21[l]))?;
    let i00 = lanes!(|l| 1.0 / l00[l]);
    let i11 = lanes!(|l| 1.0 / l11[l]);
    let i22 = lanes!(|l| 1.0 / l22[l]);
    let i10 = lanes!(|l| -l10[l] * i00[l] * i11[l]);
    let i21 = lanes!(|l| -l21[l] * i11[l] * i22[l]);
    let i20 = lanes!(|l| -(l20[l] * i00[l] + l21[l] * i10[l]) * i22[l]);
    let [dw, dp] = d;
    // New (θ, Q, trace P) of one block, or None if anything is non-finite: computed for both
    // blocks before either is written, so a numerical fault leaves both as they were.
    let propose = |l: usize, d: &Detected, b: &Block| -> Option<(Vector3<f64>, Matrix3<f64>, f64)> {
        let (e, previous_trace) = (d.e, d.previous_trace);
        let (i00, i10, i20, i11, i21, i22) = (i00[l], i10[l], i20[l], i11[l], i21[l], i22[l]);
        let trace = i00 * i00 + i10 * i10 + i20 * i20 + i11 * i11 + i21 * i21 + i22 * i22;
        let z0 = i00 * f(l, 0);
        let z1 = i10 * f(l, 0) + i11 * f(l, 1);
        let z2 = i20 * f(l, 0) + i21 * f(l, 1) + i22 * f(l, 2);
        let mut gain = Vector3::new((i00 * z0 + i10 * z1 + i20 * z2) * hh, (i11 * z1 + i21 * z2) * hh, (i22 * z2) * hh);
        let (a0, a1, a2) = (q10[l], q20[l], q21[l]);
        let mut qn = Matrix3::new(q00[l], a0, a1, a0, q11[l], a2, a1, a2, q22[l]);
        let mut trace_p = trace;
        // Forgetting may not grow trace(P) beyond the cap (nor beyond its value after a reset).
        let cap = k.trace_cap.max(previous_trace);
        if trace > cap {
            let c = trace / cap;
            qn *= c;
            gain /= c;
            trace_p = cap;
        }
        let theta = b.theta + gain * e;
        let finite = theta.iter().all(|v| v.is_finite()) && qn.iter().all(|v| v.is_finite()) && b.det.is_finite();
        finite.then_some((theta, qn, trace_p))
    };
    let [bw, bp] = blocks;
    let new_w = propose(0, &dw, bw)?;
    let new_p = propose(1, &dp, bp)?;
    for (b, (theta, q, trace_p)) in [(bw, new_w), (bp, new_p)] {
        b.theta = theta;
        b.q = q;
        b.trace_p = trace_p;
        b.output = b.theta.zip_zip_map(&b.lower, &b.upper, |t, lo, hi| t.max(lo).min(hi));
    }
    Some([dw.reset, dp.reset])
}

/// Continuous-time RLS identifier of eq. (16) with SVF regressors, forgetting schedule, trace cap,
/// projection and covariance resetting (see the module documentation).
#[derive(Clone, Debug)]
pub struct Identifier<M: Model = crate::Ehs> {
    settings: IdentifierSettings,
    /// Ps and a.
    known: [f64; 2],
    /// Indices of x2, x3, x4 in `M::State`.
    xi: [usize; 3],
    /// Index in `M::Params` of each of [`NAMES`].
    pi: [usize; 6],
    nominal: [f64; 6],
    h: f64,
    svf: SvfCoeffs,
    consts: RlsConsts,
    settle_samples: u64,
    /// Filter channels for x2, x3, x4·g; None until (re)started.
    filters: Option<[Channel; 3]>,
    /// Samples left before the restarted filters are used.
    settle_left: u64,
    alpha: f64,
    w: Block,
    p: Block,
    updates: u64,
    skipped: u64,
    model: PhantomData<M>,
}

/// Index of each name in `names`, or which one is missing.
fn bind<const K: usize>(
    names: &[&str],
    want: [&'static str; K],
    what: &'static str,
) -> Result<[usize; K], IdentifierError> {
    let mut out = [0; K];
    for (o, w) in out.iter_mut().zip(want) {
        *o = names
            .iter()
            .position(|n| *n == w)
            .ok_or_else(|| IdentifierError::ModelMismatch { what, name: w.to_string() })?;
    }
    Ok(out)
}

fn check_positive(field: &'static str, v: f64) -> Result<(), IdentifierError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(IdentifierError::InvalidSetting { field, reason: "must be > 0 and finite" })
    }
}

fn check_non_negative(field: &'static str, v: f64) -> Result<(), IdentifierError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(IdentifierError::InvalidSetting { field, reason: "must be ≥ 0 and finite" })
    }
}

impl<M: Model> Identifier<M> {
    /// Validates everything and starts with P = P0 in both blocks, α = α(0), filters unstarted.
    /// `nominal` is the normalisation scale θ_nom (all > 0), `initial` the starting estimate θ̂(0)
    /// in physical units (inside the box `lower..upper` × nominal), `h` the sample period \[s\].
    pub fn new(
        settings: IdentifierSettings,
        known: M::Known,
        nominal: M::Params,
        initial: M::Params,
        h: f64,
    ) -> Result<Self, IdentifierError> {
        let xi = bind(M::State::NAMES, STATE_NAMES, "the model has no state")?;
        let ki = bind(M::Known::NAMES, KNOWN_NAMES, "the model has no known constant")?;
        let pi = bind(M::Params::NAMES, NAMES, "the model does not estimate")?;
        if let Some(extra) = M::Params::NAMES.iter().find(|n| !NAMES.contains(n)) {
            return Err(IdentifierError::ModelMismatch {
                what: "no regression for the estimated parameter",
                name: extra.to_string(),
            });
        }
        let known = [known.get(ki[0]), known.get(ki[1])];
        let pick = |p: &M::Params| -> [f64; 6] { core::array::from_fn(|j| p.get(pi[j])) };
        let (nominal, initial) = (pick(&nominal), pick(&initial));
        if !(h.is_finite() && h > 0.0) {
            return Err(IdentifierError::NonPositiveStep { h });
        }
        let s = &settings;
        if !(s.lambda.is_finite() && s.lambda > 0.0 && s.lambda <= 1.0) {
            return Err(IdentifierError::InvalidSetting { field: "lambda", reason: "must be in (0, 1]" });
        }
        check_non_negative("alpha0", s.alpha0)?;
        check_non_negative("alpha_max", s.alpha_max)?;
        if s.alpha0 * h >= 0.5 {
            return Err(IdentifierError::InvalidSetting { field: "alpha0", reason: "alpha0·h must be < 0.5" });
        }
        if s.alpha_max * h >= 0.5 {
            return Err(IdentifierError::InvalidSetting { field: "alpha_max", reason: "alpha_max·h must be < 0.5" });
        }
        check_positive("p0", s.p0)?;
        if !(s.trace_cap.is_finite() && s.trace_cap >= 3.0 * s.p0) {
            return Err(IdentifierError::InvalidSetting {
                field: "trace_cap",
                reason: "must be finite and ≥ 3·p0 (the trace of a 3×3 block of P0)",
            });
        }
        let prior = theta6(&s.reset_prior_std);
        let all_zero = prior.iter().all(|v| *v == 0.0);
        let all_positive = prior.iter().all(|v| v.is_finite() && *v > 0.0);
        if !(all_zero || all_positive) {
            return Err(IdentifierError::InvalidSetting {
                field: "reset_prior_std",
                reason: "must be all zero (reset to P0) or all > 0 and finite",
            });
        }
        if !(s.p_reset_max.is_finite() && s.p_reset_max >= s.p0) {
            return Err(IdentifierError::InvalidSetting { field: "p_reset_max", reason: "must be finite and ≥ p0" });
        }
        check_positive("svf_bandwidth", s.svf_bandwidth)?;
        if s.svf_bandwidth * h > 0.5 {
            return Err(IdentifierError::InvalidSetting {
                field: "svf_bandwidth",
                reason: "svf_bandwidth·h must be ≤ 0.5 (filter too fast for the sample period)",
            });
        }
        check_positive("svf_damping", s.svf_damping)?;
        check_non_negative("settle_time", s.settle_time)?;
        if !(s.reset_threshold.is_finite() && s.reset_threshold > 1.0) {
            return Err(IdentifierError::InvalidSetting { field: "reset_threshold", reason: "must be > 1 and finite" });
        }
        check_positive("detect_time_constant", s.detect_time_constant)?;
        check_positive("level_time_constant", s.level_time_constant)?;
        check_non_negative("reset_floor", s.reset_floor)?;
        check_non_negative("reset_holdoff", s.reset_holdoff)?;
        check_non_negative("reset_delay", s.reset_delay)?;
        let lim = &s.limits;
        if !(lim.x2 > 0.0 && lim.x3 > 0.0 && lim.x4 > 0.0) {
            return Err(IdentifierError::InvalidSetting {
                field: "limits",
                reason: "x2, x3, x4 limits must be > 0 (may be infinite)",
            });
        }
        for (field, value) in KNOWN_NAMES.into_iter().zip(known) {
            if !(value.is_finite() && value > 0.0) {
                return Err(IdentifierError::InvalidKnown { field, value });
            }
        }

        let nom = nominal;
        let lo = theta6(&s.lower);
        let hi = theta6(&s.upper);
        let init = initial;
        for i in 0..6 {
            let field = NAMES[i];
            if !(nom[i].is_finite() && nom[i] > 0.0) {
                return Err(IdentifierError::NonPositiveNominal { field, value: nom[i] });
            }
            if !(lo[i].is_finite() && hi[i].is_finite() && lo[i] < hi[i]) {
                return Err(IdentifierError::InvalidBounds { field, lower: lo[i], upper: hi[i] });
            }
        }
        for (i, lower) in [(0, lo[0]), (3, lo[3])] {
            if lower <= 0.0 {
                return Err(IdentifierError::InvalidSetting {
                    field: if i == 0 { "lower.wa" } else { "lower.pa" },
                    reason: "must be > 0 (the control law divides by ŵa and p̂a)",
                });
            }
        }
        let mut norm_init = [0.0; 6];
        for i in 0..6 {
            let (l, u) = (lo[i] * nom[i], hi[i] * nom[i]);
            if !(init[i].is_finite() && init[i] >= l && init[i] <= u) {
                return Err(IdentifierError::InitialOutOfBounds {
                    field: NAMES[i],
                    value: init[i],
                    lower: l,
                    upper: u,
                });
            }
            norm_init[i] = init[i] / nom[i];
        }

        let v3 = |a: &[f64; 6], o: usize| Vector3::new(a[o], a[o + 1], a[o + 2]);
        let consts = RlsConsts {
            h,
            p0: s.p0,
            p_reset_max: s.p_reset_max,
            detect_tau: s.detect_time_constant,
            trace_cap: s.trace_cap,
            reset_enabled: s.reset_enabled,
            threshold: s.reset_threshold,
            c_detect: 1.0 - (-h / s.detect_time_constant).exp(),
            c_level: 1.0 - (-h / s.level_time_constant).exp(),
            level_steady_from: steady_from(1.0 - (-h / s.level_time_constant).exp()),
            floor2: s.reset_floor * s.reset_floor,
            holdoff: samples(s.reset_holdoff, h),
            delay: samples(s.reset_delay, h),
        };
        Ok(Self {
            settings,
            known,
            xi,
            pi,
            nominal,
            h,
            svf: SvfCoeffs::new(s.svf_bandwidth, s.svf_damping, h),
            consts,
            settle_samples: samples(s.settle_time, h),
            filters: None,
            settle_left: 0,
            alpha: s.alpha0,
            w: Block::new(v3(&norm_init, 0), v3(&lo, 0), v3(&hi, 0), v3(&prior, 0), s.p0),
            p: Block::new(v3(&norm_init, 3), v3(&lo, 3), v3(&hi, 3), v3(&prior, 3), s.p0),
            updates: 0,
            skipped: 0,
            model: PhantomData,
        })
    }

    /// One sample of period h: `measured` is the sensor reading at this instant, `u` the command
    /// applied over the last sample (unused: the valve equation is known).
    pub fn update(&mut self, measured: &M::State, u: f64) -> IdentifierStatus {
        let _ = u;
        let (x2, x3, x4) = (measured.get(self.xi[0]), measured.get(self.xi[1]), measured.get(self.xi[2]));
        if !(x2.is_finite() && x3.is_finite() && x4.is_finite()) {
            return self.skip(SkipReason::NonFinite);
        }
        let lim = &self.settings.limits;
        if x2.abs() > lim.x2 || x3.abs() > lim.x3 || x4.abs() > lim.x4 {
            return self.skip(SkipReason::OutOfRange);
        }
        // tanh(y) = sign(y)·(1 − E)/(1 + E), E = e^{−2|y|}: one exp, absolute error of a few ulps
        // (all g needs), cheaper than libm's tanh on the per-sample path.
        let [ps, a] = self.known;
        let y = 0.5 * a * x4;
        let e = (-2.0 * y.abs()).exp();
        let arg = ps - x3 * ((1.0 - e) / (1.0 + e)).copysign(y);
        if arg.is_nan() || arg < 0.0 {
            return self.skip(SkipReason::OutOfDomain);
        }
        let v = x4 * arg.sqrt();
        if !v.is_finite() {
            return self.skip(SkipReason::NonFinite);
        }

        let Some(prev) = self.filters else {
            self.filters = Some([Channel::start(x2), Channel::start(x3), Channel::start(v)]);
            self.settle_left = self.settle_samples;
            return IdentifierStatus::Settling;
        };
        let c = &self.svf;
        let f = [prev[0].step(c, x2), prev[1].step(c, x3), prev[2].step(c, v)];
        if !f.iter().all(|ch| ch.w.iter().all(|z| z.is_finite())) {
            return self.skip(SkipReason::NumericalFault);
        }
        self.filters = Some(f);
        if self.settle_left > 0 {
            self.settle_left -= 1;
            return IdentifierStatus::Settling;
        }

        let (fx2, fx3, fv) = (f[0].value(), f[1].value(), f[2].value());
        let y = [f[0].derivative(c), f[1].derivative(c)];
        let phi_w = [fx3, -fx2, -1.0];
        let phi_p = [fv, -fx3, -fx2];
        self.update_regression(y, phi_w, phi_p)
    }

    /// One RLS step on a regression given directly in physical units, bypassing the filters:
    /// y\[0\] = wa·φ_w\[0\] + wb·φ_w\[1\] + wc·φ_w\[2\], y\[1\] = pa·φ_p\[0\] + pb·φ_p\[1\] + pc·φ_p\[2\]
    /// (noise aside). [`update`](Self::update) calls it with the filtered signals
    /// y = (sF\[x2\], sF\[x3\]), φ_w = (F\[x3\], −F\[x2\], −1), φ_p = (F\[x4·g\], −F\[x3\], −F\[x2\]).
    pub fn update_regression(&mut self, y: [f64; 2], phi_w: [f64; 3], phi_p: [f64; 3]) -> IdentifierStatus {
        let finite = y.iter().chain(phi_w.iter()).chain(phi_p.iter()).all(|v| v.is_finite());
        if !finite {
            self.skipped = self.skipped.saturating_add(1);
            return IdentifierStatus::Skipped(SkipReason::NonFinite);
        }
        let n = &self.nominal;
        let pw = Vector3::new(phi_w[0] * n[0], phi_w[1] * n[1], phi_w[2] * n[2]);
        let pp = Vector3::new(phi_p[0] * n[3], phi_p[1] * n[4], phi_p[2] * n[5]);
        let s = &self.settings;
        let alpha = s.alpha_max - s.lambda * (s.alpha_max - self.alpha);
        let mu = 1.0 - alpha * self.h;
        let k = &self.consts;
        // Stepped in place: rls_pair writes θ and Q only when both blocks' results are finite. On
        // a numerical fault (non-finite arithmetic from finite inputs) the sample is skipped; the
        // reset detector has then seen it, which is harmless.
        let detected = [self.w.detect(k, &pw, y[0]), self.p.detect(k, &pp, y[1])];
        let Some([w_reset, p_reset]) = rls_pair(k, mu, [&pw, &pp], [&mut self.w, &mut self.p], detected) else {
            self.skipped = self.skipped.saturating_add(1);
            return IdentifierStatus::Skipped(SkipReason::NumericalFault);
        };
        self.alpha = alpha;
        self.updates = self.updates.saturating_add(1);
        if w_reset || p_reset { IdentifierStatus::Reset } else { IdentifierStatus::Updated }
    }

    fn skip(&mut self, reason: SkipReason) -> IdentifierStatus {
        self.filters = None;
        self.skipped = self.skipped.saturating_add(1);
        IdentifierStatus::Skipped(reason)
    }

    /// Current estimates θ̂ in physical units.
    pub fn estimates(&self) -> M::Params {
        let t = self.normalised6();
        self.to_model(core::array::from_fn(|j| t[j] * self.nominal[j]))
    }

    /// Current estimates θ̂/θ_nom.
    pub fn normalised_estimates(&self) -> M::Params {
        self.to_model(self.normalised6())
    }

    fn normalised6(&self) -> [f64; 6] {
        let (w, p) = (&self.w.output, &self.p.output);
        [w[0], w[1], w[2], p[0], p[1], p[2]]
    }

    /// Values in [`NAMES`] order as the model's struct, by name.
    fn to_model(&self, v: [f64; 6]) -> M::Params {
        let mut out = M::Params::default();
        for (j, x) in v.into_iter().enumerate() {
            out.set(self.pi[j], x);
        }
        out
    }

    /// Number of covariance resets so far (both blocks).
    pub fn resets(&self) -> u32 {
        self.w.resets.saturating_add(self.p.resets)
    }

    /// Diagonal of P set by the last reset, in the order (wa, wb, wc, pa, pb, pc), normalised
    /// units (p0 until the first reset of the block).
    pub fn last_reset_covariance(&self) -> [f64; 6] {
        let (w, p) = (&self.w.last_reset_p, &self.p.last_reset_p);
        [w[0], w[1], w[2], p[0], p[1], p[2]]
    }

    /// Resets of the (wa, wb, wc) block and of the (pa, pb, pc) block.
    pub fn resets_per_block(&self) -> [u32; 2] {
        [self.w.resets, self.p.resets]
    }

    /// Current forgetting rate α \[s⁻¹\].
    pub fn forgetting_rate(&self) -> f64 {
        self.alpha
    }

    /// trace(P) of the two blocks (normalised units).
    pub fn covariance_traces(&self) -> [f64; 2] {
        [self.w.trace_p, self.p.trace_p]
    }

    /// Eigenvalues of the information matrices Q = P⁻¹ of the two blocks (normalised units,
    /// ascending): an excitation diagnostic; the smallest one says how well the least-weakly
    /// determined direction is pinned down by the data (prior: 1/p0).
    pub fn information_eigenvalues(&self) -> [[f64; 3]; 2] {
        let eig = |q: &Matrix3<f64>| {
            let mut e = q.symmetric_eigenvalues();
            e.as_mut_slice().sort_by(f64::total_cmp);
            [e[0], e[1], e[2]]
        };
        [eig(&self.w.q), eig(&self.p.q)]
    }

    /// Reset detector state of the two blocks: (low-passed error m, running level L of m²).
    pub fn detector(&self) -> [(f64, f64); 2] {
        [(self.w.det.m, self.w.det.level), (self.p.det.m, self.p.det.level)]
    }

    /// Last a-priori prediction errors (ẋ2 block \[rad/s²\], ẋ3 block \[bar/s\]).
    pub fn prediction_errors(&self) -> [f64; 2] {
        [self.w.last_error, self.p.last_error]
    }

    /// Number of updates made and samples skipped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.updates, self.skipped)
    }

    /// The settings in use.
    pub fn settings(&self) -> &IdentifierSettings {
        &self.settings
    }

    /// Projection box in physical units (lower, upper).
    pub fn bounds(&self) -> (M::Params, M::Params) {
        let n = &self.nominal;
        let lo = theta6(&self.settings.lower);
        let hi = theta6(&self.settings.upper);
        (self.to_model(core::array::from_fn(|i| lo[i] * n[i])), self.to_model(core::array::from_fn(|i| hi[i] * n[i])))
    }
}

/// Lane-wise sqrt(v) for v > 0 (Cholesky pivots of both blocks), None if either is not > 0
/// (also for NaN).
#[inline(always)]
fn sqrt_positive2(v: [f64; 2]) -> Option<[f64; 2]> {
    if v[0] > 0.0 && v[1] > 0.0 { Some([v[0].sqrt(), v[1].sqrt()]) } else { None }
}

/// Whole samples in a duration (rounded up).
pub(crate) fn samples(t: f64, h: f64) -> u64 {
    let n = (t / h - 1e-9).ceil();
    if n.is_finite() && n > 0.0 { n as u64 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The threshold form gives the definition's bits for every n around and far from the
    /// threshold, for the coefficients of the bench's time constants and awkward ones.
    #[test]
    fn mean_coefficient_from_its_threshold_is_the_definition() {
        let cs = [1.0, 0.5, 0.3, 1.0 - (-1e-4f64 / 0.02).exp(), 1.0 - (-1e-4f64 / 0.5).exp(), 1e-3, 1e-6, 0.1 + 1e-17];
        for c in cs {
            let s = steady_from(c);
            assert!(s < u64::MAX, "{c}");
            let ns = (1..50u64).chain(s.saturating_sub(50)..s + 50).chain([1_000_000, 1 << 40]);
            for n in ns {
                assert_eq!(mean_coefficient_from(c, n, s).to_bits(), mean_coefficient(c, n).to_bits(), "c {c}, n {n}");
            }
        }
        for bad in [0.0, -1.0, 2.0, f64::NAN, 1e-300] {
            let s = steady_from(bad);
            assert_eq!(s, u64::MAX, "{bad}");
            for n in [1u64, 2, 1000] {
                assert_eq!(mean_coefficient_from(bad, n, s).to_bits(), mean_coefficient(bad, n).to_bits(), "{bad}");
            }
        }
    }
}
