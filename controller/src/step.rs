//! One control period: measured signals in, valve command and status out.
//!
//! Order within a period: the identifier consumes the new measurement (and the command applied
//! over the last period), the law is evaluated with the updated estimates, and the command is
//! limited ([`LimitMode`]): by default projected onto the interval that the input range, the
//! optional slew limit and the optional state bounds allow ([`crate::limits`]).
//!
//! A law evaluation that is not [`LawStatus::Ok`] never reaches the valve: the command becomes
//! neutral (0, for the paper's valve the centred spool: no flow, the motor ports held) and goes
//! through the same limits, so a slew limit still ramps it and a state bound still holds. Neutral
//! rather than holding the last command: a failed evaluation means the state is at or past the
//! edge of the law's domain (g → 0 near |P_L| = Ps, D → 0), and holding the last opening keeps
//! pushing it there. No allocation, no panic.
//!
//! # State bounds
//! A bound on the last state x_n (the one u reaches within a sample) is imposed on its next
//! value, x_n⁺ = c + g·u from the exact zero-order-hold solution of f_n linearised in (x_n, u)
//! about the measurement (exact for the paper's linear valve equation). A bound on x_(n−1),
//! which u reaches only through x_n, is imposed as a barrier on its predicted rate:
//! lo ≤ x_(n−1) + ẋ_(n−1)⁺/k ≤ hi, with ẋ_(n−1)⁺ = f_(n−1) + ∂f_(n−1)/∂x_n·(x_n⁺ − x_n): the state may
//! approach its bound at most with rate k·(distance left), so it slows down before it gets
//! there. Bounds on lower states need a longer look ahead (the horizon filter) and are refused at
//! construction. The partial derivatives are the generated Jacobian (∂f/∂x, ∂f/∂u) at the
//! measurement and the current estimates.

use crate::identifier::{Identifier, IdentifierStatus};
use crate::law::{Evaluation, LawStatus, evaluate_with_checked_constants};
use crate::limits::horizon::{HorizonFilter, HorizonInput, HorizonSettings, HorizonStatus, discretise};
use crate::limits::{Affine, LimitSet, Limits, LimitsError, Projection, Sample, StateBound};
use crate::model::{JacobianValues, LawValues, Model, Vector};
use crate::monitor::{LyapunovMonitor, MonitorSettings, MonitorStatus};
use nalgebra::{DMatrix, DVector};

/// Most state bounds a controller takes.
pub const MAX_BOUNDS: usize = 4;

/// How the law's command is limited before it reaches the valve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitMode {
    /// Sent as computed (finite values only; a simulation mode, not for a real valve).
    None,
    /// Clamped to the input range only.
    Clip,
    /// The closed-form projection onto the input range, slew limit and state bounds (default).
    Projection,
    /// The horizon filter ([`crate::limits::horizon`]): an N-step QP on the model's
    /// linearisation about the measurement, solved with Clarabel every sample; any state may be
    /// bounded. A solve that does not end `Solved` never reaches the valve: that sample falls back
    /// to the projection and is counted ([`StepOutput::horizon_fallback`]). Optional: it allocates
    /// (the exponential of the discretisation, and Clarabel's own timer map) and costs tens of µs.
    Horizon,
}

/// A bound lo ≤ x ≤ hi on one state (index in the model's `State`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateLimit {
    pub state: usize,
    pub lo: f64,
    pub hi: f64,
}

/// Everything that limits the command.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitConfig {
    pub mode: LimitMode,
    /// Input range.
    pub u_min: f64,
    pub u_max: f64,
    /// |u_k − u_(k−1)| ≤ slew per sample (None: no slew limit).
    pub slew: Option<f64>,
    /// State bounds in priority order (at most [`MAX_BOUNDS`]; only x_n and x_(n−1)).
    pub states: Vec<StateLimit>,
    /// k of the barrier on x_(n−1) \[1/s\].
    pub barrier_rate: f64,
    /// The horizon filter's settings (mode `Horizon` only).
    pub horizon: HorizonSettings,
    /// Sample period h \[s\].
    pub h: f64,
}

impl LimitConfig {
    /// The input range alone, projected (equal to a clamp).
    pub fn range(u_min: f64, u_max: f64) -> LimitConfig {
        LimitConfig {
            mode: LimitMode::Projection,
            u_min,
            u_max,
            slew: None,
            states: Vec::new(),
            barrier_rate: 1.0,
            horizon: HorizonSettings::default(),
            h: 1.0,
        }
    }
}

/// Where θ̂ comes from.
#[derive(Clone, Debug)]
pub enum Estimator<M: Model = crate::Ehs> {
    /// Indirect adaptive: the hand-written RLS identifier of the published model.
    Adaptive(Box<Identifier<M>>),
    /// Indirect adaptive: the identifier built from the model's generated regressors (any model
    /// linear in its estimates; on the paper model it matches `Adaptive` to ≈ 1e-13).
    Generic(Box<crate::adaptive::GenericIdentifier<M>>),
    /// Non-adaptive: constant estimates.
    Fixed(M::Params),
}

/// Why a controller could not be built.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerError {
    /// The valve range is empty or not finite.
    BadLimits { u_min: f64, u_max: f64 },
    /// A gain is not finite and positive.
    BadGain { name: &'static str, value: f64 },
    /// A known constant is not finite.
    BadKnown { name: &'static str, value: f64 },
    /// The limits themselves are inconsistent.
    Limits(LimitsError),
    /// A state bound the projection cannot impose (not x_n or x_(n−1), or too many).
    BadStateLimit { state: &'static str, reason: &'static str },
    /// The barrier rate or the sample period is not finite and positive.
    BadRate { name: &'static str, value: f64 },
    /// The horizon filter refused its settings.
    Horizon(String),
}

impl core::fmt::Display for ControllerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ControllerError::BadLimits { u_min, u_max } => {
                write!(f, "valve limits [{u_min}, {u_max}] V: need finite u_min < u_max")
            }
            ControllerError::BadGain { name, value } => write!(f, "gain {name} = {value}: must be finite and > 0"),
            ControllerError::BadKnown { name, value } => write!(f, "known constant {name} = {value}: must be finite"),
            ControllerError::Limits(e) => write!(f, "limits: {e}"),
            ControllerError::BadStateLimit { state, reason } => write!(f, "bound on state `{state}`: {reason}"),
            ControllerError::BadRate { name, value } => write!(f, "{name} = {value}: must be finite and > 0"),
            ControllerError::Horizon(e) => write!(f, "horizon filter: {e}"),
        }
    }
}

impl std::error::Error for ControllerError {}

/// What one period produced.
pub struct StepOutput<M: Model = crate::Ehs> {
    /// Command sent to the valve \[V\].
    pub u: f64,
    /// The law's raw evaluation (u before limits, α, e, D) and its status.
    pub law: Evaluation<M>,
    /// Estimates the law used.
    pub estimates: M::Params,
    /// The identifier's status this period (None for fixed estimates).
    pub identifier: Option<IdentifierStatus>,
    /// A limit changed the command (the input range, the slew limit or a state bound).
    pub clipped: bool,
    /// The limits that held the command where it is (empty for modes None and Clip).
    pub active: LimitSet,
    /// The limits violated because they had no common point (the least-violation rule acted).
    pub violated: LimitSet,
    /// Mode `Horizon`: this sample's solve did not end `Solved` (or the linearisation failed)
    /// and the projection was used instead.
    pub horizon_fallback: bool,
    /// The Lyapunov monitor's verdict on the period just ended ([`crate::monitor`]).
    pub monitor: MonitorStatus,
}

impl<M: Model> Clone for StepOutput<M> {
    fn clone(&self) -> Self {
        StepOutput {
            u: self.u,
            law: self.law,
            estimates: self.estimates,
            identifier: self.identifier,
            clipped: self.clipped,
            active: self.active,
            violated: self.violated,
            horizon_fallback: self.horizon_fallback,
            monitor: self.monitor,
        }
    }
}

impl<M: Model> core::fmt::Debug for StepOutput<M> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StepOutput")
            .field("u", &self.u)
            .field("law", &self.law)
            .field("estimates", &self.estimates)
            .field("identifier", &self.identifier)
            .field("clipped", &self.clipped)
            .field("active", &self.active)
            .field("violated", &self.violated)
            .field("horizon_fallback", &self.horizon_fallback)
            .field("monitor", &self.monitor)
            .finish()
    }
}

/// The backstepping controller: estimator + generated law + limits.
#[derive(Clone, Debug)]
pub struct Controller<M: Model = crate::Ehs> {
    estimator: Estimator<M>,
    known: M::Known,
    /// A generic identifier whose known constants are those of the law, to the bit: the step
    /// evaluates its regressor signals itself, beside the law.
    shared_known: bool,
    gains: M::Gains,
    mode: LimitMode,
    limits: Limits<MAX_BOUNDS>,
    /// The same limits without state bounds, when there are none: the projection then skips
    /// the unused bound slots (same result, less work on the path from the law to the valve).
    unbounded: Option<Limits<0>>,
    /// (state index, is the last state) per bound; unused slots have g = 0 and infinite bounds.
    bounds: [(usize, bool); MAX_BOUNDS],
    n_bounds: usize,
    barrier_rate: f64,
    h: f64,
    u_last: f64,
    horizon: Option<HorizonSlot>,
    monitor: LyapunovMonitor,
    /// 1/(2ρ_i): V = Σ e_i²/(2ρ_i) without a division per period.
    half_inv_rho: M::Gains,
}

/// The horizon filter with what rebuilds it (a Clarabel solver is not `Clone`: a clone of the
/// controller gets a fresh solver for the same problem, which answers alike since no solve
/// depends on the previous one) and its per-sample buffers.
struct HorizonSlot {
    filter: Option<Box<HorizonFilter<MAX_BOUNDS>>>,
    n: usize,
    limits: Limits<MAX_BOUNDS>,
    bounded: [usize; MAX_BOUNDS],
    settings: HorizonSettings,
    dfdx: DMatrix<f64>,
    dfdu: DVector<f64>,
    f0: DVector<f64>,
    x0: DVector<f64>,
    x: Vec<f64>,
}

impl HorizonSlot {
    fn new(
        n: usize,
        limits: Limits<MAX_BOUNDS>,
        bounded: [usize; MAX_BOUNDS],
        settings: HorizonSettings,
    ) -> Result<Self, String> {
        let filter = HorizonFilter::new(n, limits, bounded, settings.clone()).map_err(|e| e.to_string())?;
        Ok(HorizonSlot {
            filter: Some(Box::new(filter)),
            n,
            limits,
            bounded,
            settings,
            dfdx: DMatrix::zeros(n, n),
            dfdu: DVector::zeros(n),
            f0: DVector::zeros(n),
            x0: DVector::zeros(n),
            x: vec![0.0; n],
        })
    }
}

impl Clone for HorizonSlot {
    fn clone(&self) -> Self {
        HorizonSlot {
            filter: HorizonFilter::new(self.n, self.limits, self.bounded, self.settings.clone()).ok().map(Box::new),
            n: self.n,
            limits: self.limits,
            bounded: self.bounded,
            settings: self.settings.clone(),
            dfdx: self.dfdx.clone(),
            dfdu: self.dfdu.clone(),
            f0: self.f0.clone(),
            x0: self.x0.clone(),
            x: self.x.clone(),
        }
    }
}

impl core::fmt::Debug for HorizonSlot {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("HorizonSlot")
            .field("n", &self.n)
            .field("horizon", &self.settings.horizon)
            .field("solves", &self.filter.as_ref().map(|h| h.solves()))
            .field("fallbacks", &self.filter.as_ref().map(|h| h.fallbacks()))
            .finish()
    }
}

impl<M: Model> Controller<M> {
    /// A controller whose command is projected onto [u_min, u_max] (nothing else limits it).
    pub fn new(
        estimator: Estimator<M>,
        known: M::Known,
        gains: M::Gains,
        u_min: f64,
        u_max: f64,
    ) -> Result<Self, ControllerError> {
        if !(u_min.is_finite() && u_max.is_finite() && u_min < u_max) {
            return Err(ControllerError::BadLimits { u_min, u_max });
        }
        Self::with_limits(estimator, known, gains, &LimitConfig::range(u_min, u_max))
    }

    /// A controller with explicit limits (see the module doc).
    pub fn with_limits(
        estimator: Estimator<M>,
        known: M::Known,
        gains: M::Gains,
        limits: &LimitConfig,
    ) -> Result<Self, ControllerError> {
        let (u_min, u_max) = (limits.u_min, limits.u_max);
        if !(u_min.is_finite() && u_max.is_finite() && u_min < u_max) {
            return Err(ControllerError::BadLimits { u_min, u_max });
        }
        for (i, name) in M::Gains::NAMES.iter().enumerate() {
            let value = gains.get(i);
            if !(value.is_finite() && value > 0.0) {
                return Err(ControllerError::BadGain { name, value });
            }
        }
        // Checked once here, so that the law's per-period input check skips them.
        for (i, name) in M::Known::NAMES.iter().enumerate() {
            let value = known.get(i);
            if !value.is_finite() {
                return Err(ControllerError::BadKnown { name, value });
            }
        }
        let n = M::ORDER;
        if limits.states.len() > MAX_BOUNDS {
            return Err(ControllerError::BadStateLimit { state: "", reason: "more than MAX_BOUNDS (4) state bounds" });
        }
        let free = StateBound { lo: f64::NEG_INFINITY, hi: f64::INFINITY };
        let mut sb = [free; MAX_BOUNDS];
        let mut bounds = [(0usize, true); MAX_BOUNDS];
        for (k, l) in limits.states.iter().enumerate() {
            let name = M::State::NAMES.get(l.state).copied().unwrap_or("?");
            if l.state >= n {
                return Err(ControllerError::BadStateLimit { state: name, reason: "no such state" });
            }
            if limits.mode != LimitMode::Horizon && l.state + 1 != n && l.state + 2 != n {
                return Err(ControllerError::BadStateLimit {
                    state: name,
                    reason: "the projection bounds only the last two states of the chain (u reaches the others later)",
                });
            }
            sb[k] = StateBound { lo: l.lo, hi: l.hi };
            bounds[k] = (l.state, l.state + 1 == n);
        }
        if !limits.states.is_empty() {
            for (name, value) in [("barrier_rate", limits.barrier_rate), ("sample period h", limits.h)] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(ControllerError::BadRate { name, value });
                }
            }
        }
        let proj = Limits::new(u_min, u_max, limits.slew, sb).map_err(ControllerError::Limits)?;
        let unbounded = if limits.states.is_empty() {
            Some(Limits::new(u_min, u_max, limits.slew, []).map_err(ControllerError::Limits)?)
        } else {
            None
        };
        let horizon = if limits.mode == LimitMode::Horizon {
            let mut bounded = [0usize; MAX_BOUNDS];
            for (k, l) in limits.states.iter().enumerate() {
                bounded[k] = l.state;
            }
            Some(HorizonSlot::new(n, proj, bounded, limits.horizon.clone()).map_err(ControllerError::Horizon)?)
        } else {
            None
        };
        let shared_known = match &estimator {
            Estimator::Generic(id) => (0..M::Known::N).all(|i| id.known().get(i).to_bits() == known.get(i).to_bits()),
            _ => false,
        };
        Ok(Controller {
            estimator,
            known,
            shared_known,
            gains,
            mode: limits.mode,
            limits: proj,
            unbounded,
            bounds,
            n_bounds: limits.states.len(),
            barrier_rate: limits.barrier_rate,
            h: limits.h,
            u_last: f64::NAN,
            horizon,
            monitor: LyapunovMonitor::new(MonitorSettings::default(), limits.h),
            half_inv_rho: M::Gains::from_fn(|i| 0.5 / gains.get(i)),
        })
    }

    /// Current estimates θ̂.
    pub fn estimates(&self) -> M::Params {
        match &self.estimator {
            Estimator::Adaptive(id) => id.estimates(),
            Estimator::Generic(id) => id.estimates(),
            Estimator::Fixed(p) => *p,
        }
    }

    /// The estimator (e.g. to read the identifier's reset count).
    pub fn estimator(&self) -> &Estimator<M> {
        &self.estimator
    }

    /// x⁺ = c + g·u for each bound (see the module doc); unused slots have g = 0.
    fn next_values(&self, y: &M::State, th: &M::Params) -> [Affine; MAX_BOUNDS] {
        let mut out = [Affine { c: 0.0, g: 0.0 }; MAX_BOUNDS];
        if self.n_bounds == 0 {
            return out;
        }
        let last = M::ORDER - 1;
        let f0 = M::plant(*y, *th, self.known, 0.0);
        // The generated Jacobian at the measurement (u enters f_n affinely).
        let jac = M::jacobian(*y, *th, self.known, 0.0);
        let xn = y.get(last);
        // f_n ≈ f0 − a·(x_n − x_n0) + b·u about the measurement; exact ZOH over h.
        let a = -jac.dfdx(last, last);
        let b = jac.dfdu(last);
        let z = -a * self.h;
        let tau = if z == 0.0 { self.h } else { self.h * z.exp_m1() / z };
        let next_n = Affine { c: xn + tau * f0.get(last), g: tau * b };
        for (k, &(i, is_last)) in self.bounds.iter().take(self.n_bounds).enumerate() {
            out[k] = if is_last {
                next_n
            } else {
                // barrier on x_(n−1): z = x + ẋ⁺/k with ẋ⁺ = f + J·(x_n⁺ − x_n)
                let j = jac.dfdx(i, last);
                let k_b = self.barrier_rate;
                Affine { c: y.get(i) + (f0.get(i) + j * (next_n.c - xn)) / k_b, g: j * next_n.g / k_b }
            };
        }
        out
    }

    /// One control period with measurement `y` and reference `r`.
    pub fn step(&mut self, y: &M::State, r: &M::Reference) -> StepOutput<M> {
        // Local copies: the regressor signals and the law below then read the same values, and
        // the compiler computes their common subexpressions once (see `shared_known`).
        let (x, known) = (*y, self.known);
        let u_prev = if self.u_last.is_finite() { self.u_last } else { 0.0 };
        let shared = self.shared_known;
        // Before the branches, so that it dominates the law: pure, so what no branch uses and
        // the law does not share is dead code the compiler drops.
        let sig = M::signals(x, known, u_prev);
        let identifier = match &mut self.estimator {
            // `y`, not `&x`, to the calls that are not inlined: `x` whose address escaped would be
            // reloaded after them, and the law's shared terms computed anew.
            Estimator::Adaptive(id) => Some(id.update(y, u_prev)),
            Estimator::Generic(id) if shared => Some(id.update_with_signals(&x, u_prev, sig)),
            Estimator::Generic(id) => Some(id.update(y, u_prev)),
            Estimator::Fixed(_) => None,
        };
        let estimates = self.estimates();
        let law = evaluate_with_checked_constants::<M>(&x, &estimates, &known, &self.gains, r);
        let ok = law.status == LawStatus::Ok;
        // Neutral when the law is not usable (module doc).
        let wanted = if ok { law.out.u() } else { 0.0 };
        let mut fallback = false;
        let (u, active, violated) = match self.mode {
            LimitMode::None => (wanted, LimitSet::NONE, LimitSet::NONE),
            LimitMode::Clip => {
                let c = wanted.clamp(self.limits.u_min(), self.limits.u_max());
                (c, if c != wanted { LimitSet::INPUT_RANGE } else { LimitSet::NONE }, LimitSet::NONE)
            }
            LimitMode::Projection => self.project(y, &estimates, wanted),
            LimitMode::Horizon => match self.horizon_move(y, &estimates, wanted, ok) {
                Some(m) => m,
                None => {
                    fallback = ok;
                    self.project(y, &estimates, wanted)
                }
            },
        };
        let monitor = if ok {
            let u_before = if self.u_last.is_finite() { self.u_last } else { u };
            // The V̇ the model predicts at the estimates the law used is, by the law's design,
            // −Σe² at the law's u and affine in u with slope (e_n/ρ_n)·D: the generated
            // `lyapunov` need not run (both checked on every model in
            // controller/tests/derived_emitted.rs).
            let (mut v, mut sum_e2) = (0.0, 0.0);
            for i in 0..M::ORDER {
                let e2 = law.out.e(i) * law.out.e(i);
                v += self.half_inv_rho.get(i) * e2;
                sum_e2 += e2;
            }
            let n = M::ORDER - 1;
            let slope = law.out.e(n) * (2.0 * self.half_inv_rho.get(n)) * law.out.d();
            let u_law = law.out.u();
            let v_dot_end = slope * (u_before - u_law) - sum_e2;
            let v_dot_next = slope * (u - u_law) - sum_e2;
            self.monitor.update(v, v_dot_end, sum_e2, v_dot_next)
        } else {
            self.monitor.update(f64::NAN, f64::NAN, f64::NAN, f64::NAN)
        };
        self.u_last = u;
        StepOutput {
            u,
            law,
            estimates,
            identifier,
            clipped: u != wanted,
            active,
            violated,
            horizon_fallback: fallback,
            monitor,
        }
    }

    /// The projection onto the limits: without state bounds inlined into the step, with them
    /// out of line.
    #[inline(always)]
    fn project(&self, y: &M::State, th: &M::Params, wanted: f64) -> (f64, LimitSet, LimitSet) {
        if let Some(l) = &self.unbounded {
            let p: Projection<0> = l.project(&Sample { u_law: wanted, u_prev: self.u_last, next: [] });
            return (p.u, p.active, p.violated);
        }
        self.project_bounded(y, th, wanted)
    }

    #[inline(never)]
    fn project_bounded(&self, y: &M::State, th: &M::Params, wanted: f64) -> (f64, LimitSet, LimitSet) {
        let next = self.next_values(y, th);
        let p: Projection<MAX_BOUNDS> = self.limits.project(&Sample { u_law: wanted, u_prev: self.u_last, next });
        (p.u, p.active, p.violated)
    }

    /// The horizon filter's first move, or None (then the projection acts): a failed law (the
    /// neutral command is projected), a linearisation that cannot be discretised, or a solve
    /// that did not end `Solved`.
    fn horizon_move(
        &mut self,
        y: &M::State,
        th: &M::Params,
        wanted: f64,
        ok: bool,
    ) -> Option<(f64, LimitSet, LimitSet)> {
        let slot = self.horizon.as_mut()?;
        if !ok {
            return None;
        }
        let n = slot.n;
        let u0 = if self.u_last.is_finite() { self.u_last } else { wanted };
        let jac = M::jacobian(*y, *th, self.known, u0);
        let f = M::plant(*y, *th, self.known, u0);
        for i in 0..n {
            for j in 0..n {
                slot.dfdx[(i, j)] = jac.dfdx(i, j);
            }
            slot.dfdu[i] = jac.dfdu(i);
            slot.f0[i] = f.get(i);
            slot.x0[i] = y.get(i);
            slot.x[i] = y.get(i);
        }
        let model = discretise(&slot.dfdx, &slot.dfdu, &slot.f0, &slot.x0, u0, self.h).ok()?;
        let filter = slot.filter.as_mut()?;
        match filter.solve(&HorizonInput { x: &slot.x, model: &model, u_law: &[wanted], u_prev: self.u_last }) {
            HorizonStatus::Solved(sol) => {
                let active = if sol.u0 != wanted { LimitSet::INPUT_RANGE.union(sol.violated) } else { sol.violated };
                Some((sol.u0, active, sol.violated))
            }
            HorizonStatus::Fallback { .. } => None,
        }
    }

    /// Mode `Horizon`: (solves, samples that fell back to the projection) so far.
    pub fn horizon_counts(&self) -> Option<(u64, u64)> {
        self.horizon.as_ref().and_then(|h| h.filter.as_ref()).map(|f| (f.solves(), f.fallbacks()))
    }
}
