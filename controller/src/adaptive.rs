//! A generic identifier for any generated model that is linear in its estimates, fed by the
//! generated regressors ([`Model::regressors`], [`Model::BLOCKS`]).
//!
//! For each equation of a regression block, `dx_i/dt = φ0_i + Σ_j θ_j·φ_ij` (codegen). Every
//! regressor value φ and every block state x_i goes through the same state-variable filter F as
//! in [`crate::identifier`] (same coefficients, first-order-hold discretisation, `settle_time`
//! after a (re)start). One filter per distinct signal ([`Model::Signals`]): the generator writes
//! each regressor value as a constant or ± one signal ([`Model::SOURCES`]) and each block state
//! as one ([`Model::STATE_SIGNALS`]); F\[−s\] = −F\[s\] exactly, and a constant passes F
//! unchanged, so the paper model needs 3 filters (x2, x3, x4·g) for its 8 regressor values and 2
//! block states, where one per value and state took 10, with the same result. By linearity
//!
//! ```text
//!   y_i = s·F[x_i] − F[φ0_i] = Σ_j θ_j·F[φ_ij]
//! ```
//!
//! holds once the filters' start-up transient has decayed; s·F\[x_i\] is the filter's derivative
//! channel. Each block runs an information-form RLS on the normalised parameters ϑ = θ/θ_nom,
//! exactly the recursion of [`crate::identifier`] (forgetting schedule α_n = α_max − λ(α_max −
//! α_{n−1}), trace cap, reset detector with delayed, prior-scaled covariance reset, projection of
//! the published estimate onto the box); a block with several states stacks their equations:
//! `Q⁺ = μ·Q + h·Σ_i φ_iφ_iᵀ` (one rank-1 term per equation), `ϑ⁺ = ϑ + h·(Q⁺)⁻¹·Σ_i φ_i·e_i`.
//!
//! Differences from the hand-written identifier: a filter per distinct regressor signal (not per
//! measured state: F\[x4·g\] uses the generated g); the trace cap
//! is given per parameter (a block of p parameters is capped at p·`trace_cap`); no plausibility
//! limits on the measurement unless set by state name
//! ([`GenericIdentifier::with_state_limits`]). With several equations in a
//! block, each equation has its own error detector and the first to detect a jump triggers the
//! block's reset (its pre-jump level sets the reset covariance). Skipped samples (filters restart
//! at the next valid one): a non-finite measured state or input ([`SkipReason::NonFinite`]), a
//! state beyond its plausibility limit ([`SkipReason::OutOfRange`]), a non-finite regressor, e.g. a sqrt of a negative argument ([`SkipReason::OutOfDomain`]), a
//! non-finite result ([`SkipReason::NumericalFault`], nothing committed).
//!
//! The input: `update(measured, u_prev)` takes the input held over the last sample interval. The
//! first-order-hold filter interpolates each regressor signal linearly over the interval, so both
//! of its ends are evaluated with that held input: φ(x_prev, u_prev) → φ(x, u_prev) (a signal
//! that reads the input, [`Model::SIGNAL_USES_INPUT`], is computed twice per sample; the others
//! start where the previous sample ended). Interpolating from the previous sample's
//! φ(x_prev, u_prev_prev) instead puts a half-sample delay on every input term: measured 1.2 %
//! bias of ĉ on `second_order` (0.1 % with the held input at both ends).
//!
//! # Learning only from excitation (the excitation gate)
//! At rest the regressors carry no information, only sensor noise, and plain RLS learns from it
//! anyway. Measured on `rest-noise` (step to 1 rad, then 60 s at rest with the bench's sensor
//! noise, no dither, estimates exact at the start) with the gate off: p̂a, p̂b, p̂c fall to the
//! 0.1× bound of the box and ŵa, ŵc climb to ≈ 2× within 10 s. Two mechanisms, found by
//! switching them off one at a time: in block (wa, wb, wc) forgetting winds P up along the
//! direction the rest does not excite (ŵa/wa = ŵc/wc, the only combination the rest point
//! x3 = wc/wa leaves free; with α = 0 it stays within 3 %); in block (pa, pb, pc) errors in the
//! variables: the spool sensor's noise (2.65e-5 cm²) is ≈ 100× the opening that holds the
//! pressure at rest, and least squares on a regressor that is mostly noise shrinks its
//! coefficient toward 0 (x4 noise alone drives p̂a to the bound, with or without forgetting).
//! Directional forgetting (Kulhavý, "Restricted exponential forgetting in real-time
//! identification", Automatica 23(5), 1987; Bittanti, Bolzern, Campi, Automatica 26(5), 1990)
//! cures the first only: a noise regressor points in every direction in turn and its
//! information is counted like any other. A dead zone on the prediction error cannot see the
//! second: as p̂a shrinks the a-priori error gets *smaller* (the noise term p̂a·F\[x4·g\] goes
//! away), so the drift looks like learning. What separates noise from excitation is the
//! regressor itself, and the remedy is conditional updating (Åström & Wittenmark, *Adaptive
//! Control*, 2nd ed. 1995, ch. 11, estimator windup: update only when the data are informative)
//! with the test sized from the measured noise:
//!
//! * for every regressor value φ_ij the block sees (SVF-filtered, normalised) it keeps an
//!   exponentially weighted variance σ²_φ over `excitation_time_constant` τ (0.1 s) and the mean
//!   square of its second difference, δ² = (φ_k − 2φ_{k−1} + φ_{k−2})². For white sensor noise
//!   through the SVF ω²/(s² + 2ζωs + ω²), var(δ)/var(F) = (8ζ/3)(ωh)³, so
//!   N = 3·δ²/(8ζ(ωh)³) is the variance the noise explains. A smooth signal of frequency ν adds
//!   to δ² only (ν/ω)⁴/(ωh) of its variance: the ratio σ²_φ/N is 0.8–2.2 for pure noise (measured
//!   at rest), ≈ 3·10⁴ on the paper's motion with or without sensor noise; no model or sensor
//!   number is needed;
//! * the block is **open** (updates and forgets exactly as the hand-written recursion) while
//!   every regressor of it that varies at all has σ²_φ/N ≥ `excitation_ratio` (10); it closes
//!   below half of that (hysteresis). "Every": one noise-dominated regressor is enough to bias
//!   its parameter and, through P, the others (a step without dither excites x2 long before x4
//!   leaves its noise). A regressor that does not vary (F\[−1\], relative variance < 1e-12) is
//!   not counted; a block none of whose regressors vary is closed;
//! * **closed**: θ and Q are left as they are — no update and no forgetting, so P stays bounded
//!   by its value when the excitation stopped and nothing can wind up. The sample's data are
//!   held back, Σ w·h·φφᵀ and Σ w·h·φ·e with weights decaying at τ, because deciding takes a
//!   few ms (the gate may open only after 2/(ωh) samples, and must see a variance build up);
//!   when it opens they enter as one least-squares step, (Q⁺)⁻¹·Σ w·h·φ·e (with θ fixed
//!   meanwhile that is the batch estimate; `the_gate_commits_what_it_held_as_least_squares`
//!   checks it against the ungated recursion to 2e-9). A covariance reset drops them (they
//!   describe the parameters before the jump).
//!
//! Measured (closed loop, `ehs run`): on `rest-noise` no estimate moves at all over the 60 s
//! rest; `paper-adaptive` all six within 5 % at 0.097 s (0.100 s without the gate), post-step
//! max |e1| 3.768e-3 rad and recovery 0.043 s unchanged; `paper-adaptive-noisy` 0.322 s and
//! 0.067 s, unchanged. Not cured: a motion that excites each regressor but not every direction
//! still learns from noise in the weak one. The 1 rad step without dither leaves p̂a at 0.33:
//! the scale 2β/V shared by pa, pb, pc is observable only with dither (law.md), and the gate,
//! which tests regressors one by one, opens for the step. The hand-written identifier
//! (`crate::identifier`) is the paper's recursion and has no gate;
//! [`AdaptiveSettings::from_identifier`] turns it off, and the tests that compare the two to
//! ~1e-13 use that.
//!
//! # Measured (controller/tests/adaptive.rs, open loop, RK4 at 0.1 ms, noise-free unless said)
//! * paper model, start ±30 % off: all six within 5 % from 67.5 ms (as [`crate::identifier`]);
//!   estimates within 2.4e-14 (relative) of the hand-written identifier's after 0.1 s; with the
//!   load step wc 2 → 20 at 1.5 s: the same single reset in block (wa, wb, wc), all six within 5 %
//!   from +27 ms, within 5.3e-11 of the hand-written one; with bench sensor noise over 3 s: within
//!   1.7e-14, no reset in either;
//! * `ehs_coulomb` (wc·tanh(x2/0.5)) on its own plant: all six within 5 % from 55 ms, end error
//!   4.5e-5 (the hand-written identifier, fitting wc·1, ends with ŵc = −0.17 for 2);
//! * `second_order` {w: k, c}: within 5 % from 0.36 s, end error 1.1e-3; the two-state block of
//!   `tests/fixtures/coupled.model` {q, w: c, k}: from 0.35 s, 1.3e-3; `third_order` (blocks
//!   {om: kt, bf}, {cur: ke}): from 0.19 s, 5.5e-4.
//!
//! Storage: blocks of up to [`MAX_PARAMS`] parameters and [`MAX_EQUATIONS`] equations in fixed
//! arrays with a runtime size; a block's sample (filtered regressors, gate, detectors, RLS step)
//! is compiled once per (parameters, equations) pair, so its loops unroll and only the block's
//! own p×p corner is ever touched; the filter channels are allocated once in [`GenericIdentifier::new`].
//! [`GenericIdentifier::update`] does not allocate and does not panic.

#![allow(clippy::needless_range_loop)] // fixed-capacity arrays with a runtime size: index loops are clearer

use core::fmt;
use core::marker::PhantomData;

use crate::identifier::{
    Channel, ErrorDetector, IdentifierSettings, IdentifierStatus, RlsConsts, SkipReason, SvfCoeffs, count_down,
    level_coefficient, mean_coefficient_from, reset_covariance, samples, steady_from,
};
use crate::model::{Model, RegressorSource, Vector};

/// Largest number of estimated parameters in one block.
pub const MAX_PARAMS: usize = 8;
/// Largest number of equations (states) in one block.
pub const MAX_EQUATIONS: usize = 4;

/// Scalar tuning of the generic identifier: the fields of [`IdentifierSettings`] that do not name
/// a parameter. Same meaning and defaults, except `trace_cap`, which is per parameter here.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveSettings {
    /// λ of the forgetting schedule, per sample; in (0, 1\].
    pub lambda: f64,
    /// α(0) \[s⁻¹\], ≥ 0.
    pub alpha0: f64,
    /// α_max \[s⁻¹\], ≥ 0.
    pub alpha_max: f64,
    /// P0 = p0·I on the normalised parameters.
    pub p0: f64,
    /// Cap on trace(P) per parameter: a block of p parameters is capped at p·`trace_cap`; ≥ p0.
    pub trace_cap: f64,
    /// SVF natural frequency ω \[rad/s\]; ω·h ≤ 0.5.
    pub svf_bandwidth: f64,
    /// SVF damping ζ > 0.
    pub svf_damping: f64,
    /// No update for this long after a filter (re)start \[s\].
    pub settle_time: f64,
    /// Enable covariance resetting.
    pub reset_enabled: bool,
    /// Detection threshold on (low-passed error)² over its running level; > 1.
    pub reset_threshold: f64,
    /// Time constant of the error low-pass \[s\].
    pub detect_time_constant: f64,
    /// Time constant of the running levels \[s\].
    pub level_time_constant: f64,
    /// Floor of the error level relative to the RMS of the equation's output y; ≥ 0.
    pub reset_floor: f64,
    /// Detector disarmed for this long after start-up and after each reset \[s\].
    pub reset_holdoff: f64,
    /// Delay between detection and reset \[s\].
    pub reset_delay: f64,
    /// Largest covariance a reset may set (normalised), ≥ p0.
    pub p_reset_max: f64,
    /// Excitation gate (module doc, "Learning only from excitation"): a block updates and forgets
    /// only while one of its regressors varies by more than this many times the variance its
    /// measured noise explains (pure noise gives ≈ 1); it stops again below half of it. 0 = off:
    /// every sample updates, the recursion of [`crate::identifier`]. Otherwise > 1.
    pub excitation_ratio: f64,
    /// Time constant of the gate's regressor statistics and of the data it holds back while
    /// closed \[s\], > 0.
    pub excitation_time_constant: f64,
}

impl AdaptiveSettings {
    /// The scalar settings of the hand-written identifier (its trace cap, which is per 3×3 block,
    /// divided by 3).
    pub fn from_identifier(s: &IdentifierSettings) -> Self {
        Self {
            lambda: s.lambda,
            alpha0: s.alpha0,
            alpha_max: s.alpha_max,
            p0: s.p0,
            trace_cap: s.trace_cap / 3.0,
            svf_bandwidth: s.svf_bandwidth,
            svf_damping: s.svf_damping,
            settle_time: s.settle_time,
            reset_enabled: s.reset_enabled,
            reset_threshold: s.reset_threshold,
            detect_time_constant: s.detect_time_constant,
            level_time_constant: s.level_time_constant,
            reset_floor: s.reset_floor,
            reset_holdoff: s.reset_holdoff,
            reset_delay: s.reset_delay,
            p_reset_max: s.p_reset_max,
            excitation_ratio: 0.0,
            excitation_time_constant: DEFAULT_EXCITATION_TIME_CONSTANT,
        }
    }
}

/// Default [`AdaptiveSettings::excitation_ratio`].
pub const DEFAULT_EXCITATION_RATIO: f64 = 10.0;
/// Default [`AdaptiveSettings::excitation_time_constant`] \[s\].
pub const DEFAULT_EXCITATION_TIME_CONSTANT: f64 = 0.1;

impl Default for AdaptiveSettings {
    /// [`IdentifierSettings::default`]'s scalar values (λ = 0.99, α: 0 → 1 s⁻¹, P0 = 5000·I, SVF
    /// 500 rad/s ζ = 1, cap 5000 per parameter = trace(P0)) with the excitation gate on
    /// (ratio [`DEFAULT_EXCITATION_RATIO`], time constant [`DEFAULT_EXCITATION_TIME_CONSTANT`]).
    fn default() -> Self {
        Self { excitation_ratio: DEFAULT_EXCITATION_RATIO, ..Self::from_identifier(&IdentifierSettings::default()) }
    }
}

/// Settings of one estimated parameter, given by name to [`GenericIdentifier::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSetting {
    /// Normalisation scale θ_nom (> 0, finite).
    pub nominal: f64,
    /// Lower end of the projection box, in multiples of `nominal`.
    pub lower: f64,
    /// Upper end of the projection box, in multiples of `nominal`.
    pub upper: f64,
    /// Prior standard deviation of a jump, in multiples of `nominal` (sets the covariance after a
    /// reset); within a block either all zero (reset to P0) or all > 0.
    pub reset_std: f64,
}

impl ParamSetting {
    /// `nominal` with the box \[0.1, 10\]× and reset prior 1×.
    pub fn new(nominal: f64) -> Self {
        Self { nominal, lower: 0.1, upper: 10.0, reset_std: 1.0 }
    }
}

/// Why [`GenericIdentifier::new`] refused its arguments.
#[derive(Clone, Debug, PartialEq)]
pub enum AdaptiveError {
    /// The model is not linear in its estimates: the generator's message.
    NotLinear { message: &'static str },
    /// An estimated parameter enters no regression block.
    ParameterInNoBlock { name: &'static str },
    /// A block is larger than the fixed capacity.
    BlockTooLarge { block: usize, params: usize, states: usize },
    /// The generated regressor layout does not match `BLOCKS` (a generator bug).
    LayoutMismatch { expected: String },
    /// A parameter setting names no estimated parameter of the model.
    UnknownParameter { name: String },
    /// An estimated parameter has no setting (or more than one).
    MissingParameter { name: &'static str },
    /// The setting of one parameter is out of range.
    InvalidParameter { name: &'static str, reason: &'static str },
    /// A scalar setting is out of range.
    InvalidSetting { field: &'static str, reason: &'static str },
    /// The sample period is not positive and finite.
    NonPositiveStep { h: f64 },
    /// A plausibility limit names no state of the model.
    UnknownState { name: String },
    /// An initial estimate is outside its box (physical units) or not finite.
    InitialOutOfBounds { name: &'static str, value: f64, lower: f64, upper: f64 },
}

impl fmt::Display for AdaptiveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotLinear { message } => write!(f, "the model has no regression form: {message}"),
            Self::ParameterInNoBlock { name } => {
                write!(f, "estimated parameter `{name}` enters no regression block: nothing identifies it")
            }
            Self::BlockTooLarge { block, params, states } => write!(
                f,
                "regression block {block} has {params} parameters and {states} equations \
                 (capacity {MAX_PARAMS} and {MAX_EQUATIONS})"
            ),
            Self::LayoutMismatch { expected } => {
                write!(f, "the generated regressors do not follow BLOCKS: expected `{expected}`")
            }
            Self::UnknownParameter { name } => {
                write!(f, "parameter setting `{name}`: the model estimates no such parameter")
            }
            Self::MissingParameter { name } => {
                write!(f, "estimated parameter `{name}` needs exactly one setting (nominal, box, reset prior)")
            }
            Self::InvalidParameter { name, reason } => write!(f, "setting of `{name}`: {reason}"),
            Self::InvalidSetting { field, reason } => write!(f, "setting `{field}`: {reason}"),
            Self::UnknownState { name } => write!(f, "state limit `{name}`: the model has no such state"),
            Self::NonPositiveStep { h } => write!(f, "sample period h = {h} must be > 0 and finite"),
            Self::InitialOutOfBounds { name, value, lower, upper } => {
                write!(f, "initial `{name}` = {value} is not inside the bounds [{lower}, {upper}]")
            }
        }
    }
}

impl std::error::Error for AdaptiveError {}

/// Where the values of one equation come from.
#[derive(Clone, Copy, Debug)]
struct Equation {
    /// Channel (signal) of the equation's state x_i.
    state: usize,
    /// φ0_i.
    phi0: RegressorSource,
    /// φ_ij for each parameter j of the block.
    phi: [RegressorSource; MAX_PARAMS],
    /// `phi0` and `phi` (times θ_nom,j) as the samples read them, compiled by
    /// [`Block::compile_sources`] at the block's first sample.
    phi0_read: Read,
    phi_read: [Read; MAX_PARAMS],
}

impl Default for Equation {
    fn default() -> Self {
        let zero = Read { channel: usize::MAX, factor: 0.0 };
        Equation {
            state: 0,
            phi0: RegressorSource::Constant(0.0),
            phi: [RegressorSource::Constant(0.0); MAX_PARAMS],
            phi0_read: zero,
            phi_read: [zero; MAX_PARAMS],
        }
    }
}

/// A regressor value times a factor f, as a sample reads it: F\[signal\]·(±f), or (no channel:
/// `channel` out of range) 1·(c·f) for a constant c, with no match on the source. Both are
/// exactly the value times f: a constant passes the filter unchanged, and a sign flip commutes
/// with the filter and with the product.
#[derive(Clone, Copy, Debug)]
struct Read {
    channel: usize,
    factor: f64,
}

impl Read {
    fn of(s: RegressorSource, f: f64) -> Self {
        match s {
            RegressorSource::Constant(c) => Read { channel: usize::MAX, factor: c * f },
            RegressorSource::Signal { index, negated } => Read { channel: index, factor: if negated { -f } else { f } },
        }
    }

    #[inline(always)]
    fn value(self, ch: &[Channel]) -> f64 {
        ch.get(self.channel).map_or(1.0, Channel::value) * self.factor
    }
}

type Mat = [[f64; MAX_PARAMS]; MAX_PARAMS];

/// Below this relative size (variance < (1e-6·mean)²) a regressor counts as constant: the SVF
/// does not reproduce a constant input to the last bit, and that jitter is no excitation.
const CONSTANT_REL: f64 = 1e-6;

/// Running statistics of one regressor value as its block sees it (normalised φ_ij).
#[derive(Clone, Copy, Debug, Default)]
struct RegressorStats {
    last: f64,
    before_last: f64,
    /// Exponentially weighted mean and variance (Welford's recursion with a forgetting weight).
    mean: f64,
    var: f64,
    /// Running mean of the squared second difference (φ_k − 2φ_{k−1} + φ_{k−2})².
    incr: f64,
}

/// The excitation gate of one block (module doc, "Learning only from excitation").
#[derive(Clone, Copy, Debug)]
struct Gate {
    /// Opening ratio; 0 = gate off (always open).
    ratio_on: f64,
    /// Closing ratio, half the opening one.
    ratio_off: f64,
    /// ratio_on > 0.
    on: bool,
    /// Weight of a new sample in the statistics, 1 − e^{−h/τ}.
    c: f64,
    /// `steady_from(c)`: from this sample on the statistics' coefficient is c.
    steady_from: u64,
    /// 3/(8ζ(ωh)³): the variance of SVF-filtered white noise per mean squared second difference.
    noise_gain: f64,
    /// Samples seen (the statistics are plain means over the first 1/c), counted up to
    /// `warm_from` only: past it nothing in [`Gate::observe`] depends on n.
    n: u64,
    /// The gate may open only after this many samples: 2/(ωh), two time constants of the SVF,
    /// so that the first few samples' statistics cannot open it.
    n_min: u64,
    /// From this sample on both coefficients are constant (`c_warm`, `ci_warm`), the second
    /// difference is taken and n ≥ `n_min`: the start-up tests are skipped.
    warm_from: u64,
    c_warm: f64,
    ci_warm: f64,
    open: bool,
    /// Largest variance ratio over the block's regressors at the last sample.
    ratio: f64,
    stats: [[RegressorStats; MAX_PARAMS]; MAX_EQUATIONS],
    /// Data held back while closed, weighted like the statistics: Σ w·h·φφᵀ (its lower triangle,
    /// as for Q) and Σ w·h·φ·e.
    q_held: Mat,
    g_held: [f64; MAX_PARAMS],
    held: bool,
    /// This sample's proposal of the held data (committed with the block).
    next_q_held: Mat,
    next_g_held: [f64; MAX_PARAMS],
    next_held: bool,
    /// Samples on which the gate was closed.
    closed: u64,
}

impl Gate {
    fn new(ratio_on: f64, time_constant: f64, svf_bandwidth: f64, svf_damping: f64, h: f64) -> Self {
        let wh = svf_bandwidth * h;
        let c = 1.0 - (-h / time_constant).exp();
        let steady = steady_from(c);
        let n_min = (2.0 / wh).ceil() as u64;
        // The coefficients of `observe` at sample n are those of every later sample (with n
        // saturating at u64::MAX, as the count did before it stopped at `warm_from`).
        let warm_from = steady.saturating_add(2).max(n_min).max(3);
        Self {
            ratio_on,
            ratio_off: 0.5 * ratio_on,
            on: ratio_on > 0.0,
            c,
            steady_from: steady,
            noise_gain: 3.0 / (8.0 * svf_damping * wh * wh * wh),
            n: 0,
            n_min,
            warm_from,
            c_warm: mean_coefficient_from(c, warm_from, steady),
            ci_warm: mean_coefficient_from(c, warm_from - 2, steady),
            open: ratio_on == 0.0,
            ratio: 0.0,
            stats: [[RegressorStats::default(); MAX_PARAMS]; MAX_EQUATIONS],
            q_held: [[0.0; MAX_PARAMS]; MAX_PARAMS],
            g_held: [0.0; MAX_PARAMS],
            held: false,
            next_q_held: [[0.0; MAX_PARAMS]; MAX_PARAMS],
            next_g_held: [0.0; MAX_PARAMS],
            next_held: false,
            closed: 0,
        }
    }

    fn enabled(&self) -> bool {
        self.on
    }

    /// Updates the statistics with this sample's regressors and decides open/closed (hysteresis:
    /// opens at `ratio_on`, closes below half of it).
    #[inline(always)]
    fn observe<const P: usize, const E: usize>(&mut self, phi: &[[f64; P]; E]) {
        if !self.enabled() {
            return;
        }
        let (c, ci, second) = if self.n >= self.warm_from {
            (self.c_warm, self.ci_warm, true)
        } else {
            self.n += 1; // < warm_from ≤ u64::MAX
            if self.n == 1 {
                for i in 0..E {
                    for j in 0..P {
                        let v = phi[i][j];
                        self.stats[i][j] = RegressorStats { last: v, before_last: v, mean: v, var: 0.0, incr: 0.0 };
                    }
                }
                self.decide(0.0);
                return;
            }
            let c = mean_coefficient_from(self.c, self.n, self.steady_from);
            let ci = mean_coefficient_from(self.c, self.n.saturating_sub(2).max(1), self.steady_from);
            (c, ci, self.n > 2)
        };
        // The smallest ratio var/N as a fraction (num, den), compared by cross-multiplication:
        // one division per sample instead of one per regressor.
        let (mut num, mut den) = (0.0f64, 0.0f64);
        let mut varying = false;
        // Every regressor, constants too (no branch per regressor: the loops unroll). A
        // constant's deviation from its mean and its second difference are exactly 0, so
        // its variance stays 0 and it is never counted as varying: the same decisions as
        // skipping it.
        for i in 0..E {
            for j in 0..P {
                let st = &mut self.stats[i][j];
                let v = phi[i][j];
                let d = v - st.mean;
                st.mean += c * d;
                st.var = (1.0 - c) * (st.var + c * d * d);
                if second {
                    let d2 = v - 2.0 * st.last + st.before_last;
                    st.incr += ci * (d2 * d2 - st.incr);
                }
                st.before_last = st.last;
                st.last = v;
                let floor = CONSTANT_REL * st.mean;
                if st.var > floor * floor {
                    if !varying || st.var * den < num * st.incr {
                        (num, den) = (st.var, st.incr);
                    }
                    varying = true;
                }
            }
        }
        self.decide(if varying { num / (den * self.noise_gain) } else { 0.0 });
    }

    /// Open or closed at this sample's `ratio`.
    #[inline(always)]
    fn decide(&mut self, ratio: f64) {
        self.ratio = ratio;
        if self.open {
            self.open = ratio >= self.ratio_off;
        } else {
            self.open = self.n >= self.n_min && ratio >= self.ratio_on;
        }
        if !self.open {
            self.closed = self.closed.saturating_add(1);
        }
    }

    /// Drops the held data (after a covariance reset: it describes the parameters before the jump).
    fn drop_held(&mut self) {
        self.q_held = [[0.0; MAX_PARAMS]; MAX_PARAMS];
        self.g_held = [0.0; MAX_PARAMS];
        self.held = false;
    }

    fn is_finite(&self) -> bool {
        !self.ratio.is_nan()
    }
}

/// One RLS block in information form, fixed capacity, runtime size `p` × `neq`.
#[derive(Clone, Copy, Debug)]
struct Block {
    p: usize,
    neq: usize,
    /// Index in `M::Params` of each parameter.
    params: [usize; MAX_PARAMS],
    eqs: [Equation; MAX_EQUATIONS],
    det: [ErrorDetector; MAX_EQUATIONS],
    /// Last a-priori error of each equation.
    errors: [f64; MAX_EQUATIONS],
    nominal: [f64; MAX_PARAMS],
    lower: [f64; MAX_PARAMS],
    upper: [f64; MAX_PARAMS],
    prior_var: [f64; MAX_PARAMS],
    theta: [f64; MAX_PARAMS],
    output: [f64; MAX_PARAMS],
    /// Information matrix Q (normalised), symmetric: only its lower triangle (column ≤ row) is
    /// kept up to date, the only part ever read.
    q: Mat,
    trace_p: f64,
    trace_cap: f64,
    /// Samples since start-up or the last reset, counted up to the hold-off only (past it the
    /// detectors are armed, whatever the count).
    since_reset: u64,
    /// Samples averaged into the running levels so far, counted up to `level_steady_from`.
    n_level: u64,
    pending: Option<(u64, f64)>,
    resets: u32,
    last_reset_p: [f64; MAX_PARAMS],
    /// Proposed (θ, Q's lower triangle, trace P) of this sample, committed only when every
    /// block's is finite.
    new_theta: [f64; MAX_PARAMS],
    new_q: Mat,
    new_trace: f64,
    gate: Gate,
    kernels: Kernels,
}

type SampleFn = fn(&mut Block, &RlsConsts, f64, &[Channel], &SvfCoeffs) -> (bool, bool);

/// The block's sample and commit compiled for its sizes (P parameters, E equations), chosen
/// once at construction: each (P, E) pair is its own small function with its loops unrolled,
/// called through a pointer instead of a 32-arm match per sample. Not generic over the model,
/// so the copies are compiled once in this crate, not once per model.
#[derive(Clone, Copy, Debug)]
struct Kernels {
    sample: SampleFn,
    commit: fn(&mut Block, &mut [f64]),
}

impl Kernels {
    /// The kernels of a P×E block, or None beyond MAX_PARAMS × MAX_EQUATIONS.
    fn of(p: usize, neq: usize) -> Option<Kernels> {
        fn sample<const P: usize, const E: usize>(
            b: &mut Block,
            k: &RlsConsts,
            mu: f64,
            ch: &[Channel],
            svf: &SvfCoeffs,
        ) -> (bool, bool) {
            b.sample::<P, E>(k, mu, ch, svf)
        }
        fn commit<const P: usize>(b: &mut Block, published: &mut [f64]) {
            b.commit::<P>(published)
        }
        macro_rules! sized {
            ($(($p:literal, $e:literal)),* $(,)?) => {
                match (p, neq) {
                    $(($p, $e) => Some(Kernels { sample: sample::<$p, $e>, commit: commit::<$p> }),)*
                    _ => None,
                }
            };
        }
        sized!(
            (1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (6, 1), (7, 1), (8, 1),
            (1, 2), (2, 2), (3, 2), (4, 2), (5, 2), (6, 2), (7, 2), (8, 2),
            (1, 3), (2, 3), (3, 3), (4, 3), (5, 3), (6, 3), (7, 3), (8, 3),
            (1, 4), (2, 4), (3, 4), (4, 4), (5, 4), (6, 4), (7, 4), (8, 4),
        )
    }
}

impl Block {
    /// [`Block::sample`] through the kernel chosen for the block's sizes at construction.
    #[inline(always)]
    fn sample_any(&mut self, k: &RlsConsts, mu: f64, ch: &[Channel], svf: &SvfCoeffs) -> (bool, bool) {
        (self.kernels.sample)(self, k, mu, ch, svf)
    }

    /// [`Block::commit`] through the kernel chosen for the block's parameter count.
    #[inline(always)]
    fn commit_any(&mut self, published: &mut [f64]) {
        (self.kernels.commit)(self, published)
    }

    /// Compiles the regressor sources into [`Read`]s, once, after construction has set the
    /// sources and the nominal values.
    fn compile_sources(&mut self) {
        for eq in &mut self.eqs[..self.neq] {
            eq.phi0_read = Read::of(eq.phi0, 1.0);
            for j in 0..self.p {
                eq.phi_read[j] = Read::of(eq.phi[j], self.nominal[j]);
            }
        }
    }

    /// One sample of the block with its sizes as constants (P parameters, E equations), so that
    /// every loop unrolls and no index is checked at run time: filtered regressors and outputs,
    /// the error detectors and the (delayed) reset, then the RLS proposal (or, gate closed, the
    /// held data). Returns (reset, proposal finite).
    #[inline(always)]
    fn sample<const P: usize, const E: usize>(
        &mut self,
        k: &RlsConsts,
        mu: f64,
        ch: &[Channel],
        svf: &SvfCoeffs,
    ) -> (bool, bool) {
        // n_level counts only up to the level's steady coefficient (the same c past it).
        let c_level = if self.n_level < k.level_steady_from {
            self.n_level += 1;
            level_coefficient(k, self.n_level)
        } else {
            k.c_level
        };
        let mut phi = [[0.0; P]; E];
        let mut y = [0.0; E];
        for i in 0..E {
            let eq = &self.eqs[i];
            y[i] = ch[eq.state].derivative(svf) - eq.phi0_read.value(ch);
            for j in 0..P {
                phi[i][j] = eq.phi_read[j].value(ch);
            }
        }
        let (reset, previous_trace) = self.detect::<P, E>(k, c_level, &phi, &y);
        let ok = if self.gate.open {
            self.propose::<P, E>(k.h, mu, &phi, previous_trace)
        } else {
            self.hold::<P, E>(k.h, &phi)
        };
        (reset, ok)
    }

    /// Detectors of all equations (levels averaged with `c_level`), then the (delayed) reset;
    /// returns whether it reset and the trace of P before the RLS step. Writes the a-priori
    /// errors into `errors`.
    #[inline(always)]
    fn detect<const P: usize, const E: usize>(
        &mut self,
        k: &RlsConsts,
        c_level: f64,
        phi: &[[f64; P]; E],
        y: &[f64; E],
    ) -> (bool, f64) {
        self.gate.observe::<P, E>(phi);
        let held_off = self.since_reset >= k.holdoff;
        let armed = k.reset_enabled && held_off && self.pending.is_none();
        for i in 0..E {
            let mut pred = 0.0;
            for j in 0..P {
                pred += phi[i][j] * self.theta[j];
            }
            let e = y[i] - pred;
            self.errors[i] = e;
            // The first equation to detect a jump arms the block's reset (with its level).
            if let Some(pre_level) = self.det[i].observe(k, e, y[i], c_level, armed)
                && self.pending.is_none()
            {
                self.pending = Some((k.delay, pre_level));
            }
        }
        let reset = count_down(&mut self.pending);
        if let Some(pre_level) = reset {
            reset_covariance(k, pre_level, &self.prior_var[..P], &mut self.last_reset_p[..P]);
            self.q = [[0.0; MAX_PARAMS]; MAX_PARAMS];
            for j in 0..P {
                self.q[j][j] = 1.0 / self.last_reset_p[j];
            }
            for d in &mut self.det[..E] {
                d.settle(true, armed, c_level);
            }
            self.since_reset = 0;
            self.resets = self.resets.saturating_add(1);
            self.gate.drop_held();
            (true, self.last_reset_p[..P].iter().sum())
        } else {
            for d in &mut self.det[..E] {
                d.settle(false, armed, c_level);
            }
            if !held_off {
                self.since_reset += 1; // < holdoff
            }
            (false, self.trace_p)
        }
    }

    /// Q⁺ = μQ + hΣφφᵀ, ϑ⁺ = ϑ + h(Q⁺)⁻¹Σφe with the trace cap, into the `new_*` fields; false
    /// if Q⁺ is not positive definite or anything is non-finite. Working arrays of the block's
    /// own size: no 8×8 zeroing or copying per sample.
    #[inline(always)]
    fn propose<const P: usize, const E: usize>(&mut self, h: f64, mu: f64, phi: &[[f64; P]; E], previous_trace: f64) -> bool {
        let held = self.gate.held;
        let mut qn = [[0.0; P]; P];
        let mut g = [0.0; P];
        for r in 0..P {
            for c in 0..=r {
                let mut v = self.q[r][c] * mu;
                for f in phi {
                    v += f[r] * f[c] * h;
                }
                if held {
                    v += self.gate.q_held[r][c];
                }
                qn[r][c] = v;
                qn[c][r] = v;
            }
            // From the first product, not 0.0 + it (nor the right-hand side + 0.0 below): they
            // differ only in the sign of an exact zero, which cannot show in spd_solve.
            g[r] = phi[0][r] * self.errors[0];
            for i in 1..E {
                g[r] += phi[i][r] * self.errors[i];
            }
        }
        // The held data (gate closed until now) enter as one batch: with θ fixed meanwhile,
        // (Q⁺)⁻¹·Σ w·h·φ·e is the least-squares correction they ask for.
        let mut rhs = [0.0; P];
        for r in 0..P {
            rhs[r] = if held { g[r] * h + self.gate.g_held[r] } else { g[r] * h };
        }
        let Some((trace, mut gain)) = spd_solve::<P>(&qn, &rhs) else {
            return false;
        };
        // max of two finite positive traces (trace P only ever takes a finite value): no NaN case.
        let cap = if previous_trace > self.trace_cap { previous_trace } else { self.trace_cap };
        let mut trace_p = trace;
        if trace > cap {
            let s = trace / cap;
            for row in &mut qn {
                for v in row {
                    *v *= s;
                }
            }
            for v in &mut gain {
                *v /= s;
            }
            trace_p = cap;
        }
        // One test for all: a NaN or ±∞ anywhere makes the sum non-finite (a sum that overflows
        // from finite terms would need values near f64::MAX, a fault as well).
        let mut sum = trace_p;
        for j in 0..P {
            self.new_theta[j] = self.theta[j] + gain[j];
            sum += self.new_theta[j];
            for c in 0..P {
                sum += qn[j][c];
            }
            self.new_q[j][..=j].copy_from_slice(&qn[j][..=j]);
        }
        for d in &self.det[..E] {
            sum += d.m + d.level + d.y_ms;
        }
        let finite = sum.is_finite();
        self.new_trace = trace_p;
        self.gate.next_held = false;
        finite
    }

    /// Gate closed: θ and Q stay as they are (no update, no forgetting); the sample's data are
    /// held back, decaying with the gate's time constant, in case the excitation that opens the
    /// gate started with them.
    #[inline(always)]
    fn hold<const P: usize, const E: usize>(&mut self, h: f64, phi: &[[f64; P]; E]) -> bool {
        let gate = &mut self.gate;
        let keep = 1.0 - gate.c;
        let mut finite = true;
        for r in 0..P {
            for c in 0..=r {
                let mut v = gate.q_held[r][c] * keep;
                for f in phi {
                    v += f[r] * f[c] * h;
                }
                gate.next_q_held[r][c] = v;
                finite &= v.is_finite();
            }
            let mut v = gate.g_held[r] * keep;
            for i in 0..E {
                v += phi[i][r] * self.errors[i] * h;
            }
            gate.next_g_held[r] = v;
            finite &= v.is_finite();
        }
        gate.next_held = true;
        // θ, Q and trace P stay: `commit` keeps them when `next_held` is set.
        finite && gate.is_finite() && self.det[..E].iter().all(ErrorDetector::is_finite)
    }

    /// Takes this sample's proposal (only the lower triangle of the block's P×P corner of the
    /// matrices is ever used)
    /// and publishes the projected estimates in physical units into `published` (by parameter).
    #[inline(always)]
    fn commit<const P: usize>(&mut self, published: &mut [f64]) {
        let gate = &mut self.gate;
        if gate.next_held {
            for r in 0..P {
                for c in 0..=r {
                    gate.q_held[r][c] = gate.next_q_held[r][c];
                }
                gate.g_held[r] = gate.next_g_held[r];
            }
            gate.held = true;
        } else {
            for r in 0..P {
                self.theta[r] = self.new_theta[r];
                for c in 0..=r {
                    self.q[r][c] = self.new_q[r][c];
                }
            }
            self.trace_p = self.new_trace;
            if gate.held {
                gate.drop_held();
            }
        }
        for j in 0..P {
            // θ.max(lower).min(upper) without their NaN cases, as θ is always finite (set only
            // from a finite proposal) and so is the box; on a tie (±0) θ, as max/min gave.
            let (t, lower, upper) = (self.theta[j], self.lower[j], self.upper[j]);
            let t = if lower > t { lower } else { t };
            self.output[j] = if upper < t { upper } else { t };
        }
        self.publish::<P>(published);
    }

    /// θ̂_j = output_j·θ_nom,j of each parameter into its place in `published`.
    #[inline(always)]
    fn publish<const P: usize>(&self, published: &mut [f64]) {
        for j in 0..P {
            if let Some(e) = published.get_mut(self.params[j]) {
                *e = self.output[j] * self.nominal[j];
            }
        }
    }
}

/// Trace of Q⁻¹ and Q⁻¹·b for a symmetric P×P matrix Q, or `None` unless Q is positive definite
/// (a pivot not > 0, or NaN). By Q = L·D·Lᵀ (L unit lower triangular): the square-root-free
/// Cholesky, as backward stable as Cholesky, with one division per pivot and no square root,
/// where Cholesky chains P square roots and P divisions (the longest dependency chain of the
/// control step). trace Q⁻¹ = Σ_k ‖row k of L⁻¹‖²/d_k.
///
/// The sign of an exact zero in `b` cannot show in the result, so callers may pass either: b
/// enters only sums that start at +0.0 (the terms of w), and a zero term, of either sign,
/// leaves such a sum as it is (no such sum is ever −0).
#[inline(always)]
fn spd_solve<const P: usize>(q: &[[f64; P]; P], b: &[f64; P]) -> Option<(f64, [f64; P])> {
    // a[i][j] = l_ij·d_j (j < i), the products the next columns need; l[i][j] = a[i][j]/d_j.
    let mut a = [[0.0; P]; P];
    let mut l = [[0.0; P]; P];
    let mut inv = [0.0; P];
    for j in 0..P {
        for i in j..P {
            let mut s = q[i][j];
            for k in 0..j {
                s -= l[i][k] * a[j][k];
            }
            a[i][j] = s;
        }
        if !(a[j][j] > 0.0) {
            return None;
        }
        inv[j] = 1.0 / a[j][j];
        for i in j + 1..P {
            l[i][j] = a[i][j] * inv[j];
        }
    }
    // m = L⁻¹ (unit lower triangular), row by row.
    let mut m = [[0.0; P]; P];
    // Row 0 of L⁻¹ is (1, 0, …): its term is inv[0] = 1/d_0, never −0 (d_0 > 0), so the
    // same as 0.0 + it.
    m[0][0] = 1.0;
    let mut trace = inv[0];
    for k in 1..P {
        m[k][k] = 1.0;
        let mut row = 1.0;
        for i in (0..k).rev() {
            let mut s = 0.0;
            for j in i..k {
                s -= l[k][j] * m[j][i];
            }
            m[k][i] = s;
            row += s * s;
        }
        trace += row * inv[k];
    }
    // x = L⁻ᵀ·D⁻¹·L⁻¹·b
    let mut w = [0.0; P];
    for k in 0..P {
        let mut s = 0.0;
        for i in 0..=k {
            s += m[k][i] * b[i];
        }
        w[k] = s * inv[k];
    }
    let mut x = [0.0; P];
    for i in 0..P {
        let mut s = 0.0;
        for k in i..P {
            s += m[k][i] * w[k];
        }
        x[i] = s;
    }
    Some((trace, x))
}

/// Information-form RLS identifier of every regression block of `M` (module documentation).
#[derive(Clone, Debug)]
pub struct GenericIdentifier<M: Model> {
    settings: AdaptiveSettings,
    known: M::Known,
    h: f64,
    svf: SvfCoeffs,
    /// Shared constants (their `trace_cap` is unused: each block is capped at p·`trace_cap`).
    consts: RlsConsts,
    settle_samples: u64,
    /// The signals that depend on the input (indices into `M::Signals`): their value at the start
    /// of an interval is re-evaluated with the input held over it.
    input_signals: Vec<usize>,
    /// Previous (valid) measurement.
    prev_state: M::State,
    /// Plausibility limit |x_i| of each state (∞ = none): a struct of the state's own type, so
    /// that the test reads field by field with no index (unrolled, no jump table).
    limits: M::State,
    /// One channel per signal of `M::Signals` (each distinct regressor signal and block state once).
    channels: Vec<Channel>,
    /// Next channel states of this sample (committed when all are finite).
    next: Vec<Channel>,
    started: bool,
    settle_left: u64,
    alpha: f64,
    blocks: Vec<Block>,
    /// θ̂ in physical units by parameter (`M::Params` order; 0 for a parameter in no block),
    /// written by each block's commit, so that [`GenericIdentifier::estimates`] is a copy.
    published: Vec<f64>,
    updates: u64,
    skipped: u64,
    model: PhantomData<M>,
}

fn check(field: &'static str, ok: bool, reason: &'static str) -> Result<(), AdaptiveError> {
    if ok { Ok(()) } else { Err(AdaptiveError::InvalidSetting { field, reason }) }
}

impl<M: Model> GenericIdentifier<M> {
    /// Binds the model's regression blocks, validates the settings and starts with P = P0 in
    /// every block, α = α(0), filters unstarted. `params` holds one setting per estimated
    /// parameter, by name; `initial` is θ̂(0) in physical units (inside the boxes); `h` the
    /// sample period \[s\].
    pub fn new(
        settings: AdaptiveSettings,
        params: &[(&str, ParamSetting)],
        known: M::Known,
        initial: M::Params,
        h: f64,
    ) -> Result<Self, AdaptiveError> {
        if let Some(message) = M::REGRESSION_ERROR {
            return Err(AdaptiveError::NotLinear { message });
        }
        for name in M::Params::NAMES {
            if !M::BLOCKS.iter().any(|b| b.params.contains(name)) {
                return Err(AdaptiveError::ParameterInNoBlock { name });
            }
        }
        if let Some((name, _)) = params.iter().find(|(n, _)| M::Params::index_of(n).is_none()) {
            return Err(AdaptiveError::UnknownParameter { name: name.to_string() });
        }
        let mut per_param = Vec::with_capacity(M::Params::N);
        for name in M::Params::NAMES {
            let mut found = params.iter().filter(|(n, _)| n == name);
            match (found.next(), found.next()) {
                (Some((_, s)), None) => per_param.push(*s),
                _ => return Err(AdaptiveError::MissingParameter { name }),
            }
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(AdaptiveError::NonPositiveStep { h });
        }
        let s = &settings;
        let fin_pos = |v: f64| v.is_finite() && v > 0.0;
        let fin_nn = |v: f64| v.is_finite() && v >= 0.0;
        check("lambda", s.lambda.is_finite() && s.lambda > 0.0 && s.lambda <= 1.0, "must be in (0, 1]")?;
        check("alpha0", fin_nn(s.alpha0) && s.alpha0 * h < 0.5, "must be ≥ 0 with alpha0·h < 0.5")?;
        check("alpha_max", fin_nn(s.alpha_max) && s.alpha_max * h < 0.5, "must be ≥ 0 with alpha_max·h < 0.5")?;
        check("p0", fin_pos(s.p0), "must be > 0 and finite")?;
        check("trace_cap", s.trace_cap.is_finite() && s.trace_cap >= s.p0, "must be finite and ≥ p0 (per parameter)")?;
        check("p_reset_max", s.p_reset_max.is_finite() && s.p_reset_max >= s.p0, "must be finite and ≥ p0")?;
        check("svf_bandwidth", fin_pos(s.svf_bandwidth) && s.svf_bandwidth * h <= 0.5, "must be > 0 with ω·h ≤ 0.5")?;
        check("svf_damping", fin_pos(s.svf_damping), "must be > 0 and finite")?;
        check("settle_time", fin_nn(s.settle_time), "must be ≥ 0 and finite")?;
        check("reset_threshold", s.reset_threshold.is_finite() && s.reset_threshold > 1.0, "must be > 1 and finite")?;
        check("detect_time_constant", fin_pos(s.detect_time_constant), "must be > 0 and finite")?;
        check("level_time_constant", fin_pos(s.level_time_constant), "must be > 0 and finite")?;
        check("reset_floor", fin_nn(s.reset_floor), "must be ≥ 0 and finite")?;
        check("reset_holdoff", fin_nn(s.reset_holdoff), "must be ≥ 0 and finite")?;
        check("reset_delay", fin_nn(s.reset_delay), "must be ≥ 0 and finite")?;
        check(
            "excitation_ratio",
            s.excitation_ratio == 0.0 || (s.excitation_ratio.is_finite() && s.excitation_ratio > 1.0),
            "must be 0 (gate off) or > 1 and finite (pure noise gives a ratio of about 1)",
        )?;
        check(
            "excitation_time_constant",
            fin_pos(s.excitation_time_constant) && s.excitation_time_constant >= h,
            "must be finite and ≥ the sample period",
        )?;
        for (j, (name, ps)) in M::Params::NAMES.iter().zip(&per_param).enumerate() {
            let bad = |reason| Err(AdaptiveError::InvalidParameter { name, reason });
            if !fin_pos(ps.nominal) {
                return bad("nominal must be > 0 and finite (normalisation scale)");
            }
            if !(ps.lower.is_finite() && ps.upper.is_finite() && ps.lower < ps.upper) {
                return bad("box [lower, upper] (× nominal) is empty or not finite");
            }
            if !fin_nn(ps.reset_std) {
                return bad("reset_std must be ≥ 0 and finite");
            }
            let (lo, hi, v) = (ps.lower * ps.nominal, ps.upper * ps.nominal, initial.get(j));
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(AdaptiveError::InitialOutOfBounds { name, value: v, lower: lo, upper: hi });
            }
        }

        let n_reg = <M::Regressors as Vector>::N;
        let n_sig = <M::Signals as Vector>::N;
        let mismatch = |what: &str| AdaptiveError::LayoutMismatch { expected: what.to_string() };
        if M::SOURCES.len() != n_reg || M::SIGNAL_USES_INPUT.len() != n_sig {
            return Err(mismatch("one source per regressor value and one input flag per signal"));
        }
        let source = |at: usize| match M::SOURCES[at] {
            RegressorSource::Signal { index, .. } if index >= n_sig => Err(mismatch("sources within the signals")),
            s => Ok(s),
        };
        let mut n_states = 0;
        let mut blocks = Vec::with_capacity(M::BLOCKS.len());
        let mut offset = 0;
        for (bi, rb) in M::BLOCKS.iter().enumerate() {
            let (p, neq) = (rb.params.len(), rb.states.len());
            let Some(kernels) = Kernels::of(p, neq) else {
                return Err(AdaptiveError::BlockTooLarge { block: bi, params: p, states: neq });
            };
            let mut block = Block {
                p,
                neq,
                params: [0; MAX_PARAMS],
                eqs: [Equation::default(); MAX_EQUATIONS],
                det: [ErrorDetector::default(); MAX_EQUATIONS],
                errors: [0.0; MAX_EQUATIONS],
                nominal: [1.0; MAX_PARAMS],
                lower: [0.0; MAX_PARAMS],
                upper: [0.0; MAX_PARAMS],
                prior_var: [0.0; MAX_PARAMS],
                theta: [0.0; MAX_PARAMS],
                output: [0.0; MAX_PARAMS],
                q: [[0.0; MAX_PARAMS]; MAX_PARAMS],
                trace_p: p as f64 * s.p0,
                trace_cap: p as f64 * s.trace_cap,
                since_reset: 0,
                n_level: 0,
                pending: None,
                resets: 0,
                last_reset_p: [s.p0; MAX_PARAMS],
                new_theta: [0.0; MAX_PARAMS],
                new_q: [[0.0; MAX_PARAMS]; MAX_PARAMS],
                new_trace: 0.0,
                gate: Gate::new(s.excitation_ratio, s.excitation_time_constant, s.svf_bandwidth, s.svf_damping, h),
                kernels,
            };
            for (j, name) in rb.params.iter().enumerate() {
                let Some(pi) = M::Params::index_of(name) else {
                    return Err(AdaptiveError::UnknownParameter { name: name.to_string() });
                };
                let ps = per_param[pi];
                block.params[j] = pi;
                block.nominal[j] = ps.nominal;
                block.lower[j] = ps.lower;
                block.upper[j] = ps.upper;
                block.prior_var[j] = ps.reset_std * ps.reset_std;
                block.theta[j] = initial.get(pi) / ps.nominal;
                block.output[j] = block.theta[j];
                block.q[j][j] = 1.0 / s.p0;
            }
            let prior = &block.prior_var[..p];
            if !(prior.iter().all(|v| *v == 0.0) || prior.iter().all(|v| *v > 0.0)) {
                return Err(AdaptiveError::InvalidParameter {
                    name: rb.params[0],
                    reason: "reset_std of a block's parameters must be all zero (reset to P0) or all > 0",
                });
            }
            for (i, state) in rb.states.iter().enumerate() {
                if M::State::index_of(state).is_none() {
                    return Err(AdaptiveError::LayoutMismatch { expected: format!("state {state}") });
                }
                let names = <M::Regressors as Vector>::NAMES;
                let expect = |at: usize, name: String| -> Result<usize, AdaptiveError> {
                    if names.get(at) == Some(&name.as_str()) {
                        Ok(at)
                    } else {
                        Err(AdaptiveError::LayoutMismatch { expected: name })
                    }
                };
                let base = offset + i * (1 + p);
                block.eqs[i].phi0 = source(expect(base, format!("phi0_{state}"))?)?;
                for (j, param) in rb.params.iter().enumerate() {
                    block.eqs[i].phi[j] = source(expect(base + 1 + j, format!("phi_{state}_{param}"))?)?;
                }
                block.eqs[i].state = match M::STATE_SIGNALS.get(n_states) {
                    Some(&k) if k < n_sig => k,
                    _ => return Err(mismatch("one signal per block state")),
                };
                n_states += 1;
            }
            block.compile_sources();
            offset += rb.len();
            blocks.push(block);
        }
        if offset != n_reg {
            return Err(AdaptiveError::LayoutMismatch { expected: format!("{offset} regressor values, not {n_reg}") });
        }
        if n_states != M::STATE_SIGNALS.len() {
            return Err(mismatch("one signal per block state"));
        }
        let consts = RlsConsts {
            trace_cap: s.trace_cap,
            h,
            p0: s.p0,
            p_reset_max: s.p_reset_max,
            detect_tau: s.detect_time_constant,
            reset_enabled: s.reset_enabled,
            threshold: s.reset_threshold,
            c_detect: 1.0 - (-h / s.detect_time_constant).exp(),
            c_level: 1.0 - (-h / s.level_time_constant).exp(),
            level_steady_from: steady_from(1.0 - (-h / s.level_time_constant).exp()),
            floor2: s.reset_floor * s.reset_floor,
            holdoff: samples(s.reset_holdoff, h),
            delay: samples(s.reset_delay, h),
        };
        // The initial estimates, as the blocks' commits publish them.
        let mut published = vec![0.0; M::Params::N];
        for b in &blocks {
            for j in 0..b.p {
                if let Some(e) = published.get_mut(b.params[j]) {
                    *e = b.output[j] * b.nominal[j];
                }
            }
        }
        Ok(Self {
            settings,
            known,
            h,
            svf: SvfCoeffs::new(s.svf_bandwidth, s.svf_damping, h),
            consts,
            settle_samples: samples(s.settle_time, h),
            input_signals: (0..n_sig).filter(|&k| M::SIGNAL_USES_INPUT[k]).collect(),
            prev_state: M::State::default(),
            limits: M::State::from_fn(|_| f64::INFINITY),
            channels: vec![Channel::default(); n_sig],
            next: vec![Channel::default(); n_sig],
            started: false,
            settle_left: 0,
            alpha: s.alpha0,
            blocks,
            published,
            updates: 0,
            skipped: 0,
            model: PhantomData,
        })
    }

    /// Plausibility limits |x_i| ≤ limit by state name (> 0, may be infinite; states not named keep
    /// theirs, initially ∞): a measurement beyond one is skipped ([`SkipReason::OutOfRange`]) so
    /// that an absurd but finite reading cannot poison the filters.
    pub fn with_state_limits(mut self, limits: &[(&str, f64)]) -> Result<Self, AdaptiveError> {
        for (name, limit) in limits {
            let Some(i) = M::State::index_of(name) else {
                return Err(AdaptiveError::UnknownState { name: name.to_string() });
            };
            check("state_limits", *limit > 0.0, "must be > 0 (may be infinite)")?;
            self.limits.set(i, *limit);
        }
        Ok(self)
    }

    fn skip(&mut self, reason: SkipReason) -> IdentifierStatus {
        self.started = false;
        self.skipped = self.skipped.saturating_add(1);
        IdentifierStatus::Skipped(reason)
    }

    /// One sample of period h: `measured` is the state read at this instant, `u_prev` the input
    /// applied over the last sample (the regressors are evaluated at (measured, u_prev)).
    #[inline(always)] // into the control step: its one caller there (−46 instructions a step)
    pub fn update(&mut self, measured: &M::State, u_prev: f64) -> IdentifierStatus {
        let sig = M::signals(*measured, self.known, u_prev);
        self.update_with_signals(measured, u_prev, sig)
    }

    /// The known constants the regressor signals are evaluated with.
    pub fn known(&self) -> &M::Known {
        &self.known
    }

    /// [`Self::update`] with `sig` = `M::signals(*measured, *self.known(), u_prev)` evaluated by
    /// the caller: the controller evaluates them beside the law, in one function, so that the
    /// compiler computes the subexpressions they share once (for the paper model
    /// e^{−|a·x4|}, a division and √(Ps − x3·sigm(x4))).
    #[inline(always)]
    pub(crate) fn update_with_signals(
        &mut self,
        measured: &M::State,
        u_prev: f64,
        sig: M::Signals,
    ) -> IdentifierStatus {
        if !(measured.all_finite() && u_prev.is_finite()) {
            return self.skip(SkipReason::NonFinite);
        }
        // Every field tested (no early exit): N compares the compiler unrolls, with no branch each.
        let mut beyond = false;
        for i in 0..<M::State as Vector>::N {
            beyond |= measured.get(i).abs() > self.limits.get(i);
        }
        if beyond {
            return self.skip(SkipReason::OutOfRange);
        }
        if !sig.all_finite() {
            return self.skip(SkipReason::OutOfDomain);
        }
        let n_sig = <M::Signals as Vector>::N;
        let prev = core::mem::replace(&mut self.prev_state, *measured);
        if !self.started {
            for (k, c) in self.channels.iter_mut().enumerate() {
                *c = Channel::start(sig.get(k));
            }
            self.started = true;
            self.settle_left = self.settle_samples;
            return IdentifierStatus::Settling;
        }
        // The input was held at u_prev over the whole interval: a signal that depends on it starts
        // from φ(x_prev, u_prev), not from the previous sample's φ(x_prev, u_prev_prev). The others
        // start where the previous sample ended (`last`, the same value).
        if !self.input_signals.is_empty() {
            let start = M::signals(prev, self.known, u_prev);
            for &k in &self.input_signals {
                let v = start.get(k);
                if !v.is_finite() {
                    return self.skip(SkipReason::OutOfDomain);
                }
                self.channels[k].last = v;
            }
        }
        // One finiteness test over every channel's value and derivative (a NaN or ±∞ anywhere
        // makes the sum non-finite).
        let mut sum = 0.0;
        for (k, (c, next)) in self.channels.iter().zip(self.next.iter_mut()).enumerate().take(n_sig) {
            let n = c.step(&self.svf, sig.get(k));
            sum += n.value() + n.derivative(&self.svf);
            *next = n;
        }
        if !sum.is_finite() {
            return self.skip(SkipReason::NumericalFault);
        }
        core::mem::swap(&mut self.channels, &mut self.next);
        if self.settle_left > 0 {
            self.settle_left -= 1;
            return IdentifierStatus::Settling;
        }

        let s = &self.settings;
        let alpha = s.alpha_max - s.lambda * (s.alpha_max - self.alpha);
        let mu = 1.0 - alpha * self.h;
        let (k, ch, svf) = (&self.consts, &self.channels, &self.svf);
        let mut any_reset = false;
        let mut ok = true;
        for b in &mut self.blocks {
            let (reset, finite) = b.sample_any(k, mu, ch, svf);
            any_reset |= reset;
            ok &= finite;
        }
        if !ok {
            self.skipped = self.skipped.saturating_add(1);
            return IdentifierStatus::Skipped(SkipReason::NumericalFault);
        }
        for b in &mut self.blocks {
            b.commit_any(&mut self.published);
        }
        self.alpha = alpha;
        self.updates = self.updates.saturating_add(1);
        if any_reset { IdentifierStatus::Reset } else { IdentifierStatus::Updated }
    }

    /// Current estimates θ̂ in physical units, by name.
    pub fn estimates(&self) -> M::Params {
        // Published by the blocks' commits: a copy, field by field, after one length check (the
        // list has one entry per parameter) with constant indices. Each value through
        // `black_box`, so that the copy is 8-byte loads: the compiler's 32-byte load of the
        // commits' 8-byte stores, just made, cannot be forwarded and waits for them to reach the
        // cache, on the path from the measurement to the law (a simulated second 3–4 % faster).
        match self.published.get(..<M::Params as Vector>::N) {
            Some(p) => M::Params::from_fn(|i| std::hint::black_box(p[i])),
            None => M::Params::default(),
        }
    }

    /// Current estimates θ̂/θ_nom, by name.
    pub fn normalised_estimates(&self) -> M::Params {
        let mut out = M::Params::default();
        for b in &self.blocks {
            for j in 0..b.p {
                out.set(b.params[j], b.output[j]);
            }
        }
        out
    }

    /// Projection box in physical units (lower, upper), by name.
    pub fn bounds(&self) -> (M::Params, M::Params) {
        let (mut lo, mut hi) = (M::Params::default(), M::Params::default());
        for b in &self.blocks {
            for j in 0..b.p {
                lo.set(b.params[j], b.lower[j] * b.nominal[j]);
                hi.set(b.params[j], b.upper[j] * b.nominal[j]);
            }
        }
        (lo, hi)
    }

    /// Number of regression blocks (in [`Model::BLOCKS`] order).
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Covariance resets of block `b` (0 beyond the last block).
    pub fn resets_of(&self, b: usize) -> u32 {
        self.blocks.get(b).map_or(0, |b| b.resets)
    }

    /// Covariance resets over all blocks.
    pub fn resets(&self) -> u32 {
        self.blocks.iter().fold(0u32, |a, b| a.saturating_add(b.resets))
    }

    /// trace(P) of block `b` (normalised units; NaN beyond the last block).
    pub fn covariance_trace(&self, b: usize) -> f64 {
        self.blocks.get(b).map_or(f64::NAN, |b| b.trace_p)
    }

    /// Last a-priori prediction error of equation `i` of block `b` (NaN if there is none).
    pub fn prediction_error(&self, b: usize, i: usize) -> f64 {
        self.blocks.get(b).filter(|b| i < b.neq).map_or(f64::NAN, |b| b.errors[i])
    }

    /// Current forgetting rate α \[s⁻¹\].
    pub fn forgetting_rate(&self) -> f64 {
        self.alpha
    }

    /// Excitation gate of block `b`: whether it is open (the block learns) and the largest ratio
    /// of a regressor's variance to the variance its noise explains at the last sample (0 when
    /// the gate is off or beyond the last block).
    pub fn excitation_of(&self, b: usize) -> (bool, f64) {
        self.blocks.get(b).map_or((false, 0.0), |b| (b.gate.open, b.gate.ratio))
    }

    /// Samples on which the excitation gate of block `b` held the block still (0 beyond the last).
    pub fn gated_samples_of(&self, b: usize) -> u64 {
        self.blocks.get(b).map_or(0, |b| b.gate.closed)
    }

    /// Number of updates made and samples skipped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.updates, self.skipped)
    }

    /// The scalar settings in use.
    pub fn settings(&self) -> &AdaptiveSettings {
        &self.settings
    }
}

#[cfg(test)]
mod tests {
    use super::spd_solve;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng, rngs::StdRng};

    /// A random SPD matrix A·Aᵀ + δI with eigenvalues spread over `decades`.
    fn spd<const P: usize>(rng: &mut StdRng, decades: f64) -> [[f64; P]; P] {
        let a = DMatrix::<f64>::from_fn(P, P, |_, _| rng.random_range(-1.0..1.0));
        let (q, _) = a.qr().unpack();
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_fn(P, |i, _| 10f64.powf(-decades * i as f64 / P as f64)));
        let m = &q * d * q.transpose();
        std::array::from_fn(|r| std::array::from_fn(|c| 0.5 * (m[(r, c)] + m[(c, r)])))
    }

    fn check<const P: usize>(rng: &mut StdRng) {
        for decades in [0.0, 3.0, 8.0] {
            let q = spd::<P>(rng, decades);
            let b: [f64; P] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let (trace, x) = spd_solve::<P>(&q, &b).expect("positive definite");
            // nalgebra's inverse (LU with pivoting) as the independent reference
            let inv = DMatrix::from_fn(P, P, |r, c| q[r][c]).try_inverse().expect("invertible");
            let cond = 10f64.powf(decades);
            let want_trace = inv.trace();
            assert!((trace - want_trace).abs() <= 1e-12 * cond * want_trace.abs(), "P = {P}: trace {trace} vs {want_trace}");
            let want = &inv * nalgebra::DVector::from_column_slice(&b);
            let scale = want.amax();
            for i in 0..P {
                assert!((x[i] - want[i]).abs() <= 1e-12 * cond * scale, "P = {P}, x{i}: {} vs {}", x[i], want[i]);
            }
        }
        // Not positive definite: one negative eigenvalue (the smallest, shifted below 0, so the
        // leading pivots may well be positive), a zero matrix, a NaN.
        let mut q = spd::<P>(rng, 3.0);
        let b = [1.0; P];
        let smallest = 10f64.powf(-3.0 * (P - 1) as f64 / P as f64);
        for (r, row) in q.iter_mut().enumerate() {
            row[r] -= 1.5 * smallest;
        }
        assert!(spd_solve::<P>(&q, &b).is_none(), "P = {P}: an indefinite matrix");
        let zero = [[0.0; P]; P];
        assert!(spd_solve::<P>(&zero, &b).is_none(), "P = {P}: a zero matrix");
        let mut nan = spd::<P>(rng, 0.0);
        nan[P - 1][P - 1] = f64::NAN;
        assert!(spd_solve::<P>(&nan, &b).is_none(), "P = {P}: a NaN");
    }

    #[test]
    fn spd_solve_agrees_with_an_lu_inverse_and_refuses_indefinite_matrices() {
        let mut rng = StdRng::seed_from_u64(11);
        for _ in 0..20 {
            check::<1>(&mut rng);
            check::<2>(&mut rng);
            check::<3>(&mut rng);
            check::<4>(&mut rng);
            check::<6>(&mut rng);
            check::<8>(&mut rng);
        }
    }
}
