//! The simulated bench: the plant of law.md eq. (10) with its TRUE parameters, integrated by RK4
//! with the valve command held constant over each step (zero-order hold), and its sensors.
//!
//! This module owns: the true parameters as functions of time (load steps, bulk modulus drifting
//! with oil temperature, friction rising with load, supply pressure), the RK4 integrator, and the
//! measurement model (seeded Gaussian noise and quantisation per channel).
//! It does not own: the right-hand side itself (a generic `F`, in the real run the generated plant
//! function), the controller, the valve limits, or where the numbers come from (see `scenario`).
//!
//! Units are those of law.md: cm, daN, bar, s, rad, V.
//!
//! # Time-varying truth
//! With θ0 = (wa0, wb0, wc0, pa0, pb0, pc0) the nominal true parameters, L(t) the load factor,
//! b(t) the bulk-modulus ratio β(t)/β0 and s(t) the supply factor:
//!
//! ```text
//! wa = wa0                          (Dm/J: does not change)
//! wb = wb0 · (1 + k · (L(t) − 1))   (friction rises with load; k = friction_load_coupling)
//! wc = wc0 · L(t)                   (T_L/J)
//! pa = pa0 · b(t),  pb = pb0 · b(t),  pc = pc0 · b(t)     (all ∝ β)
//! Ps = Ps0 · s(t)                   (the plant's own Ps; the controller keeps its nominal one)
//! ```
//!
//! The friction law is an assumption: the paper reports that ŵb "converges toward a higher value
//! since the friction coefficient increases with load" and gives no number; with k = 0 the truth
//! is the pure eq. (10) model with a load step on wc only.
//!
//! # Discontinuities
//! Parameters are evaluated at every RK4 stage time. Piecewise-constant schedules (a load step)
//! must switch exactly at a sample boundary even though the accumulated time carries rounding, so
//! the first stage of a step [t, t+h] reads the parameters just after t (at t + [`TIME_EPS`]) and
//! the last stage reads them just before t + h (at t + h − [`TIME_EPS`]). A step at 12.24 s with
//! h = 1e-4 s therefore acts from the step that starts at 12.24 s on, and the step that ends there
//! is integrated with the old load throughout. For continuous schedules the shift is negligible.
//!
//! # Stiffness near |P_L| = Ps
//! ∂ẋ3/∂x3 contains −pa·x4·sigm(x4)/(2g), which goes to −∞ as g = sqrt(Ps − x3·sigm(x4)) → 0:
//! with the valve wide open the load pressure settles a fraction of a millibar below Ps and
//! explicit RK4 at 0.1 ms is unstable there; its first overshoot leaves the sqrt domain and the
//! state turns NaN. Such a step is split in halves recursively ([`PlantConfig::max_halvings`]),
//! which is ordinary step-size control triggered by the domain violation; `split_steps()` counts
//! the control steps that needed it, so a report can say so.
//!
//! # Pressure limit (optional, `PlantConfig::pressure_limit`)
//! Eq. (10) lets x3 leave [−Ps, Ps]: when the motor overruns a closing valve, −pc·x2 pumps x3
//! past ∓Ps, where g is imaginary and no step size helps (the generated plant function returns
//! NaN). A real bench cannot exceed its supply pressure (relief valve) nor go below tank
//! (cavitation), so with the limit on, every RK4 stage evaluates the rhs at x3 clamped to
//! [−Ps, Ps] and the state after each step is clamped likewise (a projection: an ideal relief /
//! anti-cavitation model, not part of the paper's model). Inside the range the plant is the bare
//! eq. (10); `limited_steps()` counts the steps where the clamp acted.

use controller::{Ehs, LawValues, Model, Vector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::fmt;

/// Time tolerance \[s\] used to take left/right limits of piecewise-constant schedules at sample
/// boundaries despite rounding in the accumulated time. Much smaller than any sample time used.
pub const TIME_EPS: f64 = 1e-9;

/// Default RK4 step = control period \[s\] (the paper's 0.1 ms).
pub const DEFAULT_STEP: f64 = 1e-4;

/// Default [`PlantConfig::max_halvings`]: down to h/65536.
pub const DEFAULT_MAX_HALVINGS: u32 = 16;

/// A dimensionless factor as a function of time, f(t).
#[derive(Clone, Debug, PartialEq)]
pub enum Schedule {
    /// Piecewise constant: 1.0 before the first point; from time tᵢ on, the factor fᵢ of the
    /// last point with tᵢ ≤ t. Points `(time [s], factor)`, times non-decreasing. Factors are
    /// absolute (relative to nominal), not cumulative. Empty: constant 1.
    Steps(Vec<(f64, f64)>),
    /// Piecewise linear through the points `(time [s], factor)`, held constant before the first
    /// and after the last point. Times non-decreasing (two equal times make a jump). Empty:
    /// constant 1.
    Linear(Vec<(f64, f64)>),
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule::Steps(Vec::new())
    }
}

impl Schedule {
    /// The constant schedule f(t) = 1.
    pub fn constant() -> Self {
        Schedule::default()
    }

    /// The points of the schedule.
    pub fn points(&self) -> &[(f64, f64)] {
        match self {
            Schedule::Steps(p) | Schedule::Linear(p) => p,
        }
    }

    /// f(t).
    pub fn value(&self, t: f64) -> f64 {
        match self {
            // The last step at or before t (times are non-decreasing): a binary search, so that
            // checking every point of a long schedule is n·log n, not n².
            Schedule::Steps(p) => match p.partition_point(|&(ti, _)| ti <= t) {
                0 => 1.0,
                i => p[i - 1].1,
            },
            Schedule::Linear(p) => {
                let (Some(first), Some(last)) = (p.first(), p.last()) else {
                    return 1.0;
                };
                if t < first.0 {
                    return first.1;
                }
                if t >= last.0 {
                    return last.1;
                }
                // first index with time > t; exists since t < last.0
                let i = p.partition_point(|&(ti, _)| ti <= t);
                let (t0, f0) = p[i - 1];
                let (t1, f1) = p[i];
                if t1 > t0 { f0 + (f1 - f0) * (t - t0) / (t1 - t0) } else { f1 }
            }
        }
    }

    /// An interval [lo, hi) containing t on which f is constant (exactly: `value(τ)` returns the
    /// same number for every τ in it), or None if f is not constant around t (inside a ramp).
    fn constant_around(&self, t: f64) -> Option<(f64, f64)> {
        match self {
            Schedule::Steps(p) => {
                let i = p.partition_point(|&(ti, _)| ti <= t);
                let lo = if i > 0 { p[i - 1].0 } else { f64::NEG_INFINITY };
                let hi = p.get(i).map_or(f64::INFINITY, |x| x.0);
                Some((lo, hi))
            }
            Schedule::Linear(p) => {
                let (Some(first), Some(last)) = (p.first(), p.last()) else {
                    return Some((f64::NEG_INFINITY, f64::INFINITY));
                };
                if t < first.0 {
                    return Some((f64::NEG_INFINITY, first.0));
                }
                if t >= last.0 {
                    return Some((last.0, f64::INFINITY));
                }
                let i = p.partition_point(|&(ti, _)| ti <= t);
                let (t0, f0) = p[i - 1];
                let (t1, f1) = p[i];
                // f0 + (f1 − f0)·(τ − t0)/(t1 − t0) = f0 + 0 exactly when f1 = f0
                (f0 == f1).then_some((t0, t1))
            }
        }
    }

    /// The piece of f around t: an interval [lo, hi) containing t on which `value` is one
    /// constant or one interpolation between the same two points (see [`Piece::get`]).
    fn piece_at(&self, t: f64) -> Piece {
        let constant = |lo: f64, hi: f64, f: f64| Piece { lo, hi, f0: f, f1: f, linear: false };
        match self {
            Schedule::Steps(p) => {
                let i = p.partition_point(|&(ti, _)| ti <= t);
                let lo = if i > 0 { p[i - 1].0 } else { f64::NEG_INFINITY };
                let hi = p.get(i).map_or(f64::INFINITY, |x| x.0);
                constant(lo, hi, if i > 0 { p[i - 1].1 } else { 1.0 })
            }
            Schedule::Linear(p) => {
                let (Some(first), Some(last)) = (p.first(), p.last()) else {
                    return constant(f64::NEG_INFINITY, f64::INFINITY, 1.0);
                };
                if t < first.0 {
                    return constant(f64::NEG_INFINITY, first.0, first.1);
                }
                if t >= last.0 {
                    return constant(last.0, f64::INFINITY, last.1);
                }
                // t0 ≤ t < t1, so t1 > t0; for every τ in [t0, t1) `value` finds this segment
                let i = p.partition_point(|&(ti, _)| ti <= t);
                let (t0, f0) = p[i - 1];
                let (t1, f1) = p[i];
                // f0 + (f1 − f0)·(τ − t0)/(t1 − t0) = f0 + 0 exactly when f1 = f0
                if f0 == f1 { constant(t0, t1, f0) } else { Piece { lo: t0, hi: t1, f0, f1, linear: true } }
            }
        }
    }

    /// The same schedule bit for bit (same kind, same point bits).
    fn same(&self, other: &Schedule) -> bool {
        let bits = |s: &Schedule| s.points().iter().map(|&(t, f)| (t.to_bits(), f.to_bits())).collect::<Vec<_>>();
        std::mem::discriminant(self) == std::mem::discriminant(other) && bits(self) == bits(other)
    }

    /// Largest value the schedule takes over all time (1.0 counts for `Steps` before the first
    /// point).
    pub fn max(&self) -> f64 {
        let init = match self {
            Schedule::Steps(_) => 1.0,
            Schedule::Linear(p) => p.first().map_or(1.0, |x| x.1),
        };
        self.points().iter().fold(init, |m, &(_, f)| m.max(f))
    }

    /// Smallest value the schedule takes over all time.
    pub fn min(&self) -> f64 {
        let init = match self {
            Schedule::Steps(_) => 1.0,
            Schedule::Linear(p) => p.first().map_or(1.0, |x| x.1),
        };
        self.points().iter().fold(init, |m, &(_, f)| m.min(f))
    }

    /// True when f(t) = 1 for all t (no points, or every factor 1).
    pub fn is_constant(&self) -> bool {
        self.points().iter().all(|p| p.1 == 1.0)
    }

    /// The schedule of 1 + k·(f − 1): the same kind and times, each factor mapped (exact for
    /// both kinds, as the map is affine).
    pub fn affine(&self, k: f64) -> Schedule {
        let map = |p: &Vec<(f64, f64)>| p.iter().map(|&(t, f)| (t, 1.0 + k * (f - 1.0))).collect();
        match self {
            Schedule::Steps(p) => Schedule::Steps(map(p)),
            Schedule::Linear(p) => Schedule::Linear(map(p)),
        }
    }

    /// Checks finite values, non-decreasing times and factors > 0. The error says which point.
    pub fn validate(&self) -> Result<(), String> {
        let p = self.points();
        for (i, &(t, f)) in p.iter().enumerate() {
            if !t.is_finite() || !f.is_finite() {
                return Err(format!("point {i} ({t}, {f}) is not finite"));
            }
            if f <= 0.0 {
                return Err(format!("point {i}: factor {f} must be > 0"));
            }
            if i > 0 && t < p[i - 1].0 {
                return Err(format!("point {i}: time {t} s is before the previous point's {} s", p[i - 1].0));
            }
        }
        Ok(())
    }
}

/// A piece of a schedule (see [`Schedule::piece_at`]).
#[derive(Clone, Copy, Debug)]
struct Piece {
    lo: f64,
    hi: f64,
    f0: f64,
    f1: f64,
    linear: bool,
}

impl Piece {
    /// The piece that contains no time.
    const NONE: Piece = Piece { lo: f64::INFINITY, hi: f64::NEG_INFINITY, f0: 1.0, f1: 1.0, linear: false };

    /// The schedule's value at t if t is in the piece: exactly what `Schedule::value` computes
    /// there (the constant, or f0 + (f1 − f0)·(t − t0)/(t1 − t0) with t0 = lo, t1 = hi),
    /// without searching the points.
    #[inline(always)]
    fn get(&self, t: f64) -> Option<f64> {
        if !(self.lo <= t && t < self.hi) {
            return None;
        }
        Some(if self.linear { self.f0 + (self.f1 - self.f0) * (t - self.lo) / (self.hi - self.lo) } else { self.f0 })
    }
}

/// At most this many distinct schedules are evaluated through [`Plant`]'s pieces (more: through
/// [`PlantConfig::at`]).
const MAX_PIECES: usize = 16;

/// At most this many parameters and as many constants are scaled in arrays by [`Plant`] (more:
/// through [`PlantConfig::at`]).
const MAX_VALUES: usize = 16;

/// Sensor model: y_i = q_i · round((x_i + σ_i·n_i) / q_i), n_i ~ N(0, 1) independent, drawn
/// from one `StdRng` per channel seeded with `seed` and the channel index, so the noise
/// sequence of one channel does not depend on the others' settings; a channel with σ = 0 draws
/// nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseConfig {
    /// Standard deviation per state (index of the model's `State`; units of that state). 0 =
    /// noise-free. Missing entries count as 0.
    pub sigma: Vec<f64>,
    /// Quantisation step per state, same units. 0 = no quantisation.
    pub quantum: Vec<f64>,
    /// Seed of the measurement noise generator.
    pub seed: u64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig { sigma: Vec::new(), quantum: Vec::new(), seed: 0 }
    }
}

/// What a truth schedule scales.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// An estimated parameter (index in the model's `Params`).
    Param(usize),
    /// A known constant (index in the model's `Known`): the plant's own value drifts, the
    /// controller keeps the nominal one.
    Known(usize),
}

/// A true parameter or constant times a factor f(t).
#[derive(Clone, Debug, PartialEq)]
pub struct Factor {
    pub target: Target,
    /// The model name of the target (for messages).
    pub name: String,
    pub schedule: Schedule,
}

/// |x_state| ≤ known_bound(t), held by projection (for the paper: |x3| ≤ Ps, ideal relief and
/// anti-cavitation valves; see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Clamp {
    /// Index of the state in the model's `State`.
    pub state: usize,
    /// Index of the bound in the model's `Known` (the plant's value at t).
    pub bound: usize,
}

/// Everything the plant needs besides its initial state and right-hand side.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantConfig<M: Model = Ehs> {
    /// Nominal true parameters θ0 (before any schedule acts).
    pub params: M::Params,
    /// The plant's own constants at their nominal values.
    pub known: M::Known,
    /// Truth schedules: each target is multiplied by its factor (several factors on one target
    /// multiply). For the paper bench: the load L(t) on wc, 1 + k·(L − 1) on wb, β(t)/β0 on pa,
    /// pb, pc, the supply factor on Ps.
    pub factors: Vec<Factor>,
    /// Sensor noise and quantisation.
    pub noise: NoiseConfig,
    /// Where an RK4 step yields a non-finite state (a stage beyond the rhs's domain, e.g.
    /// x3·sigm(x4) > Ps where g is imaginary), the step is split in halves, recursively, at most
    /// this many times (h/2^n), before `step` reports `NonFinite`. 0 = never split.
    pub max_halvings: u32,
    /// State limits held by projection (empty = the bare model).
    pub clamps: Vec<Clamp>,
}

impl<M: Model> PlantConfig<M> {
    /// A plant with constant parameters and perfect sensors.
    pub fn constant(params: M::Params, known: M::Known) -> Self {
        PlantConfig {
            params,
            known,
            factors: Vec::new(),
            noise: NoiseConfig::default(),
            max_halvings: DEFAULT_MAX_HALVINGS,
            clamps: Vec::new(),
        }
    }

    /// True parameters θ(t) (exact evaluation of the schedules at t).
    pub fn truth_at(&self, t: f64) -> M::Params {
        let mut p = self.params;
        for f in &self.factors {
            if let Target::Param(i) = f.target {
                p.set(i, p.get(i) * f.schedule.value(t));
            }
        }
        p
    }

    /// θ and the constants at t in one pass over the schedules (each evaluated once).
    pub fn at(&self, t: f64) -> (M::Params, M::Known) {
        let (mut p, mut k) = (self.params, self.known);
        for f in &self.factors {
            match f.target {
                Target::Param(i) => p.set(i, p.get(i) * f.schedule.value(t)),
                Target::Known(i) => k.set(i, k.get(i) * f.schedule.value(t)),
            }
        }
        (p, k)
    }

    /// The plant's constants at t (scaled by their schedules).
    pub fn known_at(&self, t: f64) -> M::Known {
        let mut k = self.known;
        for f in &self.factors {
            if let Target::Known(i) = f.target {
                k.set(i, k.get(i) * f.schedule.value(t));
            }
        }
        k
    }

    /// Adds a truth schedule on the parameter or constant called `name`.
    pub fn scale(&mut self, name: &str, schedule: Schedule) -> Result<(), PlantError> {
        let target = match (M::Params::index_of(name), M::Known::index_of(name)) {
            (Some(i), _) => Target::Param(i),
            (None, Some(i)) => Target::Known(i),
            _ => {
                return Err(PlantError::Config(format!("`{name}` is neither a parameter nor a constant of the model")));
            }
        };
        self.factors.push(Factor { target, name: name.to_string(), schedule });
        Ok(())
    }

    /// Holds |state| ≤ the constant `bound` (names of the model).
    pub fn limit(&mut self, state: &str, bound: &str) -> Result<(), PlantError> {
        let s = M::State::index_of(state).ok_or_else(|| PlantError::Config(format!("`{state}` is not a state")))?;
        let b = M::Known::index_of(bound).ok_or_else(|| PlantError::Config(format!("`{bound}` is not a constant")))?;
        self.clamps.push(Clamp { state: s, bound: b });
        Ok(())
    }

    /// The factors on the target called `name`, multiplied, at t.
    pub fn factor_at(&self, name: &str, t: f64) -> f64 {
        self.factors.iter().filter(|f| f.name == name).map(|f| f.schedule.value(t)).product()
    }

    /// Largest product of the factors acting on `target` (1 if none).
    pub fn max_factor(&self, target: Target) -> f64 {
        self.factors.iter().filter(|f| f.target == target).map(|f| f.schedule.max()).product()
    }

    /// Checks the configuration; the message names the offending field.
    pub fn validate(&self) -> Result<(), PlantError> {
        let bad = |what: String| Err(PlantError::Config(what));
        for (i, name) in M::Params::NAMES.iter().enumerate() {
            let v = self.params.get(i);
            if !v.is_finite() {
                return bad(format!("params.{name} = {v} is not finite"));
            }
        }
        for (i, name) in M::Known::NAMES.iter().enumerate() {
            let v = self.known.get(i);
            if !v.is_finite() {
                return bad(format!("known.{name} = {v} is not finite"));
            }
        }
        for f in &self.factors {
            if let Err(e) = f.schedule.validate() {
                return bad(format!("schedule on {}: {e}", f.name));
            }
        }
        for (what, v) in [("sigma", &self.noise.sigma), ("quantum", &self.noise.quantum)] {
            if v.len() > M::State::N {
                return bad(format!("noise.{what} has {} entries for {} states", v.len(), M::State::N));
            }
            for (i, s) in v.iter().enumerate() {
                if !(s.is_finite() && *s >= 0.0) {
                    return bad(format!("noise.{what}.{} = {s} must be finite and ≥ 0", M::State::NAMES[i]));
                }
            }
        }
        for c in &self.clamps {
            if c.state >= M::State::N || c.bound >= M::Known::N {
                return bad(format!("state limit {c:?} indexes beyond the model"));
            }
        }
        Ok(())
    }

    /// Each state limit's bound stays > 0 at all times (|x| ≤ b means nothing for b ≤ 0): every
    /// schedule's factors are > 0 ([`Self::validate`]), so the constant's nominal value decides.
    /// Checked by [`Plant::new`]; a loaded scenario refuses it earlier, at the constant's key.
    fn check_limit_bounds(&self) -> Result<(), PlantError> {
        for c in &self.clamps {
            let (state, bound) = (M::State::NAMES[c.state], M::Known::NAMES[c.bound]);
            let nominal = self.known.get(c.bound);
            if !(nominal > 0.0) {
                return Err(PlantError::Config(format!(
                    "state limit |{state}| ≤ {bound}: {bound} = {nominal} must be > 0"
                )));
            }
        }
        Ok(())
    }
}

/// What can go wrong in the plant.
#[derive(Clone, Debug, PartialEq)]
pub enum PlantError {
    /// The configuration is unusable; the text names the field and the rule.
    Config(String),
    /// `step` was given a step h \[s\] that is not finite and > 0.
    BadStep { h: f64 },
    /// `step` was given a command u \[V\] that is not finite.
    BadInput { t: f64, u: f64 },
    /// The state became NaN or infinite during the step starting at t \[s\] (e.g. x3 beyond Ps
    /// makes g imaginary); the state is left at its last finite value.
    NonFinite { t: f64, state: Vec<(&'static str, f64)> },
}

impl fmt::Display for PlantError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlantError::Config(m) => write!(f, "plant configuration: {m}"),
            PlantError::BadStep { h } => write!(f, "plant step h = {h} s must be finite and > 0"),
            PlantError::BadInput { t, u } => {
                write!(f, "plant command u = {u} V at t = {t} s is not finite")
            }
            PlantError::NonFinite { t, state } => {
                let s: Vec<String> = state.iter().map(|(n, v)| format!("{n}={v}")).collect();
                write!(f, "plant state became non-finite in the step from t = {t} s (last state {})", s.join(", "))
            }
        }
    }
}

impl std::error::Error for PlantError {}

/// The bench. `F(x, θ, known, u) -> dx/dt` is the right-hand side of eq. (10) (the generated
/// plant function in real runs).
pub struct Plant<M: Model, F> {
    config: PlantConfig<M>,
    rhs: F,
    x: M::State,
    t: f64,
    /// Kahan compensation of the accumulated time.
    t_comp: f64,
    steps: u64,
    split_steps: u64,
    substeps: u64,
    limited_steps: u64,
    /// Per channel: its generator (seeded from `noise.seed` and the channel, so a channel's noise
    /// sequence does not depend on the others' settings and a noise-free channel draws nothing),
    /// σ and quantum (0 where not given); none at all when every channel is ideal.
    sensors: Vec<(StdRng, f64, f64)>,
    /// The truth schedules other than the constant 1, each once (factors sharing a schedule, as
    /// β's on pa, pb, pc, share its evaluation), with the piece last found around the plant's
    /// time.
    pieces: Vec<(Schedule, Piece)>,
    /// The factors on parameters, then those on constants, each in their order: index of the
    /// target and index in `pieces` (a constant-1 factor, a product by exactly 1, is left out).
    param_terms: Vec<(usize, usize)>,
    known_terms: Vec<(usize, usize)>,
    /// The nominal θ and constants as arrays (the schedules scale them by index, without the
    /// per-index match of `Vector::set`), used when `pieces` and both fit (see `params_at`).
    base_params: [f64; MAX_VALUES],
    base_known: [f64; MAX_VALUES],
    by_arrays: bool,
    /// The stage at the time the next step's first RK4 stage reads, t + [`TIME_EPS`], computed
    /// at the end of a step whose schedules were not constant: `truth` and the next step's first
    /// stage read it instead of evaluating the schedules twice more. Used only at its own time
    /// (the stage is a function of the time alone), so an older entry is never wrong.
    next: Option<(f64, Stage<M>)>,
    /// Interval [lo, hi) on which all schedules are constant, with θ and the constants there
    /// (None: not known to be constant around the current time).
    frozen: Option<Frozen<M>>,
}

/// What the right-hand side reads at one stage time: θ, the constants, and the state limits
/// they give ([`Stage::limit`]).
struct Stage<M: Model> {
    params: M::Params,
    known: M::Known,
    /// Per state, the smallest bound of the clamps on it (+∞ for a state without one; a NaN
    /// bound, which never acts, is skipped by `min`): a state beyond it is clamped to it, which
    /// holds every clamp on that state; a test with constant indices and no loop over the clamps.
    limit: M::State,
}

impl<M: Model> Clone for Stage<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M: Model> Copy for Stage<M> {}

impl<M: Model> Stage<M> {
    fn new(params: M::Params, known: M::Known, clamps: &[Clamp]) -> Self {
        let mut limit = M::State::from_fn(|_| f64::INFINITY);
        for c in clamps {
            limit.set(c.state, limit.get(c.state).min(known.get(c.bound)));
        }
        Stage { params, known, limit }
    }
}

/// Parameters that hold unchanged over a time interval (all schedules constant on it).
struct Frozen<M: Model> {
    lo: f64,
    hi: f64,
    stage: Stage<M>,
}

impl<M: Model> Clone for Frozen<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M: Model> Copy for Frozen<M> {}

#[inline(always)]
fn axpy<V: Vector>(x: &V, a: f64, k: &V) -> V {
    x.zip_with(k, |x, k| x + a * k)
}

fn named<V: Vector>(x: &V) -> Vec<(&'static str, f64)> {
    V::NAMES.iter().enumerate().map(|(i, n)| (*n, x.get(i))).collect()
}

impl<M: Model, F> Plant<M, F>
where
    F: Fn(&M::State, &M::Params, &M::Known, f64) -> M::State,
{
    /// A plant at t = 0 in state `x0`. Fails if the configuration does not validate, a state
    /// limit's bound is not > 0, or x0 is not finite.
    pub fn new(config: &PlantConfig<M>, x0: M::State, rhs: F) -> Result<Self, PlantError> {
        config.validate()?;
        config.check_limit_bounds()?;
        if !x0.all_finite() {
            return Err(PlantError::Config(format!("initial state {x0:?} is not finite")));
        }
        let mut pieces: Vec<(Schedule, Piece)> = Vec::new();
        let (mut param_terms, mut known_terms) = (Vec::new(), Vec::new());
        for f in config.factors.iter().filter(|f| !f.schedule.is_constant()) {
            let j = pieces.iter().position(|(s, _)| s.same(&f.schedule)).unwrap_or_else(|| {
                pieces.push((f.schedule.clone(), Piece::NONE));
                pieces.len() - 1
            });
            // Factors on different targets commute; on one target they keep their order.
            match f.target {
                Target::Param(i) => param_terms.push((i, j)),
                Target::Known(i) => known_terms.push((i, j)),
            }
        }
        let by_arrays = pieces.len() <= MAX_PIECES && M::Params::N <= MAX_VALUES && M::Known::N <= MAX_VALUES;
        let array = |get: &dyn Fn(usize) -> f64, n: usize| std::array::from_fn(|i| if i < n { get(i) } else { 1.0 });
        let base_params = array(&|i| config.params.get(i), M::Params::N);
        let base_known = array(&|i| config.known.get(i), M::Known::N);
        let n = &config.noise;
        Ok(Plant {
            pieces,
            param_terms,
            known_terms,
            base_params,
            base_known,
            by_arrays,
            next: None,
            // Ideal sensors (no noise, no quantisation anywhere): no channel at all, so that a
            // reading is each field as it lies, with no per-channel test.
            sensors: (0..M::State::N)
                .take(if n.sigma.iter().chain(&n.quantum).any(|v| *v > 0.0) { M::State::N } else { 0 })
                .map(|i| {
                    let rng = StdRng::seed_from_u64(
                        config.noise.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1)),
                    );
                    (rng, n.sigma.get(i).copied().unwrap_or(0.0), n.quantum.get(i).copied().unwrap_or(0.0))
                })
                .collect(),
            config: config.clone(),
            rhs,
            x: x0,
            t: 0.0,
            t_comp: 0.0,
            steps: 0,
            split_steps: 0,
            substeps: 0,
            limited_steps: 0,
            frozen: None,
        })
    }

    /// Whether every schedule is constant over [t, t + h] (then every stage time of the step,
    /// and of any split of it, reads exactly the values in `self.frozen`).
    fn frozen_over(&mut self, t: f64, h: f64) -> bool {
        let covers = |f: &Frozen<M>| f.lo <= t && t + h <= f.hi;
        if let Some(f) = &self.frozen
            && covers(f)
        {
            return true;
        }
        // Inside a ramp (a linear piece around t) some schedule is not constant around t: the
        // answer of the scan below, without searching every schedule's points each step.
        if self.pieces.iter().any(|(_, p)| p.linear && p.lo <= t && t < p.hi) {
            return false;
        }
        let c = &self.config;
        let mut lo = f64::NEG_INFINITY;
        let mut hi = f64::INFINITY;
        for f in &c.factors {
            let Some((a, b)) = f.schedule.constant_around(t) else {
                return false;
            };
            lo = lo.max(a);
            hi = hi.min(b);
        }
        let (params, known) = self.params_at(t);
        let f = Frozen { lo, hi, stage: Stage::new(params, known, &self.config.clamps) };
        self.frozen = Some(f);
        covers(&f)
    }

    /// The stage values at t (schedules evaluated).
    fn stage_at(&self, t: f64) -> Stage<M> {
        let (params, known) = self.params_at(t);
        Stage::new(params, known, &self.config.clamps)
    }

    /// θ and the constants at t: [`PlantConfig::at`] bit for bit (the same products in the same
    /// order, less those by exactly 1), each schedule evaluated once, from its piece when t is
    /// in it.
    #[inline]
    fn params_at(&self, t: f64) -> (M::Params, M::Known) {
        if !self.by_arrays {
            return self.config.at(t);
        }
        let mut v = [1.0; MAX_PIECES];
        for (v, (s, piece)) in v.iter_mut().zip(&self.pieces) {
            *v = piece.get(t).unwrap_or_else(|| s.value(t));
        }
        // Indices < N ≤ MAX_VALUES and < pieces.len() ≤ MAX_PIECES by construction (`new`).
        let (mut p, mut k) = (self.base_params, self.base_known);
        for &(i, j) in &self.param_terms {
            p[i] *= v[j];
        }
        for &(i, j) in &self.known_terms {
            k[i] *= v[j];
        }
        (M::Params::from_fn(|i| p[i]), M::Known::from_fn(|i| k[i]))
    }

    /// Finds each schedule's piece around t unless it is known already.
    fn refresh_pieces(&mut self, t: f64) {
        for (s, piece) in &mut self.pieces {
            if piece.get(t).is_none() {
                *piece = s.piece_at(t);
            }
        }
    }

    /// One RK4 step of length h \[s\] with u \[V\] held over it (zero-order hold). Parameters and
    /// constants are evaluated at each stage time (see the module doc for the limits taken at
    /// the ends of the step).
    pub fn step(&mut self, u: f64, h: f64) -> Result<(), PlantError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(PlantError::BadStep { h });
        }
        if !u.is_finite() {
            return Err(PlantError::BadInput { t: self.t, u });
        }
        let is_frozen = self.frozen_over(self.t, h);
        if !is_frozen {
            self.refresh_pieces(self.t);
        }
        let frozen = if is_frozen { self.frozen.as_ref().map(|f| &f.stage) } else { None };
        // Not frozen: the three stage times of the whole step (those of `rk4`, the same
        // expressions), the first from `next` when the last step left it for this time.
        let staged;
        let stages = match frozen {
            Some(s) => [s, s, s],
            None => {
                let (t, eps) = (self.t, TIME_EPS.min(h / 4.0));
                let t1 = t + eps;
                let s1 = match self.next {
                    Some((tn, s)) if tn == t1 => s,
                    _ => self.stage_at(t1),
                };
                staged = [s1, self.stage_at(t + 0.5 * h), self.stage_at(t + h - eps)];
                [&staged[0], &staged[1], &staged[2]]
            }
        };
        // The whole step first (what `integrate` tries first), its halving only where it fails.
        // The state by reference, read where it lies: a copy of it is a 32-byte load of the
        // previous step's four 8-byte stores, which the CPU cannot forward (it waits for them to
        // reach the cache: 108–128 → 84 ns a step, measured as in `limited`).
        let x = &self.x;
        let whole = self.rk4(x, self.t, h, u, Some(stages));
        let split = || self.integrate(x, self.t, h, u, self.config.max_halvings, Some(stages), frozen);
        let Some((next, pieces)) = (if whole.all_finite() { Some((whole, 1)) } else { split() }) else {
            return Err(PlantError::NonFinite { t: self.t, state: named(x) });
        };
        // The clamp after the step reads the constants at t + h − eps: the last stage's.
        let (end, clamped) = Self::limited(&next, stages[2]);
        if pieces > 1 {
            self.split_steps += 1;
            self.substeps += u64::from(pieces);
        }
        self.limited_steps += u64::from(clamped);
        self.x = end;
        // Kahan summation keeps t = n·h to the last bit over millions of steps.
        let y = h - self.t_comp;
        let s = self.t + y;
        self.t_comp = (s - self.t) - y;
        self.t = s;
        self.steps += 1;
        if !is_frozen {
            let tn = self.t + TIME_EPS;
            self.next = Some((tn, self.stage_at(tn)));
        }
        Ok(())
    }

    /// x with each limited state clamped to ±its bound, and whether any was, by value at every
    /// RK4 stage. An out-of-line clamp behind a branch made the compiler merge the two states
    /// through the stack, and the stage's state then came back as 16-byte loads of 8-byte
    /// stores, which the CPU cannot forward: a stall on the step's critical path at each of the
    /// five tests (10,000 `Plant::step`s of the paper plant, best of 50: 165–183 → 108–128 ns a
    /// step; a bare RK4 loop of the same rhs takes 77–83). A state without a clamp has the
    /// limit +∞, and NaN passes unchanged (the comparison is false). Several clamps on one state
    /// hold the smallest bound (each clamping the unclamped state in turn held the last one
    /// exceeded).
    #[inline(always)]
    fn limited(x: &M::State, s: &Stage<M>) -> (M::State, bool) {
        let mut any = false;
        let out = M::State::from_fn(|i| {
            let (v, b) = (x.get(i), s.limit.get(i));
            let beyond = v.abs() > b;
            any |= beyond;
            // v.clamp(−b, b): b > 0 always (`PlantConfig::check_limit_bounds`).
            if beyond { v.max(-b).min(b) } else { v }
        });
        (out, any)
    }

    #[inline(always)]
    fn eval(&self, x: &M::State, s: &Stage<M>, u: f64) -> M::State {
        (self.rhs)(&Self::limited(x, s).0, &s.params, &s.known, u)
    }

    /// One classical RK4 step from (x, t) of length h with u held; `stages`: the values at its
    /// three stage times if known (frozen parameters, or computed by `step`), else they are
    /// evaluated here.
    #[inline(always)]
    fn rk4(&self, x: &M::State, t: f64, h: f64, u: f64, stages: Option<[&Stage<M>; 3]>) -> M::State {
        // By reference: frozen, the three stages share one copy.
        let staged;
        let (s1, s2, s4) = match stages {
            Some([s1, s2, s4]) => (s1, s2, s4),
            None => {
                let eps = TIME_EPS.min(h / 4.0);
                // stage times: right limit at t, midpoint, left limit at t + h
                let (t1, t2, t4) = (t + eps, t + 0.5 * h, t + h - eps);
                staged = [self.stage_at(t1), self.stage_at(t2), self.stage_at(t4)];
                (&staged[0], &staged[1], &staged[2])
            }
        };
        let k1 = self.eval(x, s1, u);
        let k2 = self.eval(&axpy(x, 0.5 * h, &k1), s2, u);
        let k3 = self.eval(&axpy(x, 0.5 * h, &k2), s2, u);
        let k4 = self.eval(&axpy(x, h, &k3), s4, u);
        let w = h / 6.0;
        M::State::from_fn(|i| x.get(i) + w * (k1.get(i) + 2.0 * k2.get(i) + 2.0 * k3.get(i) + k4.get(i)))
    }

    /// RK4 over [t, t+h], halving the step (at most `depth` times) where a stage leaves the
    /// rhs's domain. Returns the end state and the number of RK4 pieces used. `stages`: the
    /// values at the stage times of [t, t+h] if known; `frozen`: the parameters if they are
    /// constant over it (then also those of every half).
    #[allow(clippy::too_many_arguments)]
    fn integrate(
        &self,
        x: &M::State,
        t: f64,
        h: f64,
        u: f64,
        depth: u32,
        stages: Option<[&Stage<M>; 3]>,
        frozen: Option<&Stage<M>>,
    ) -> Option<(M::State, u32)> {
        let next = self.rk4(x, t, h, u, stages);
        if next.all_finite() {
            return Some((next, 1));
        }
        if depth == 0 {
            return None;
        }
        let halves = frozen.map(|s| [s, s, s]);
        let (mid, n1) = self.integrate(x, t, 0.5 * h, u, depth - 1, halves, frozen)?;
        let (end, n2) = self.integrate(&mid, t + 0.5 * h, 0.5 * h, u, depth - 1, halves, frozen)?;
        Some((end, n1 + n2))
    }

    /// Control steps whose RK4 step had to be split (see [`PlantConfig::max_halvings`]).
    pub fn split_steps(&self) -> u64 {
        self.split_steps
    }

    /// Steps after which the pressure limit clamped x3 (see [`PlantConfig::pressure_limit`]).
    pub fn limited_steps(&self) -> u64 {
        self.limited_steps
    }

    /// Total RK4 pieces used by the split steps.
    pub fn substeps(&self) -> u64 {
        self.substeps
    }

    /// True state at `time()`.
    pub fn state(&self) -> M::State {
        self.x
    }

    /// Current time \[s\].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// True parameters in force from t on (schedules read at t + [`TIME_EPS`], so
    /// `truth(time())` at the sample where a load step happens already shows the new load).
    pub fn truth(&self, t: f64) -> M::Params {
        let at = t + TIME_EPS;
        // The schedules are constant on [lo, hi) of the last step's frozen interval (a step
        // schedule takes its new value at hi itself): no schedule to evaluate there.
        match (&self.next, &self.frozen) {
            (Some((tn, s)), _) if *tn == at => s.params,
            (_, Some(f)) if f.lo <= at && at < f.hi => f.stage.params,
            _ => self.params_at(at).0,
        }
    }

    /// The plant's constants (their actual values) in force from `time()` on.
    pub fn known(&self) -> M::Known {
        self.config.known_at(self.t + TIME_EPS)
    }

    /// The configuration the plant was built with.
    pub fn config(&self) -> &PlantConfig<M> {
        &self.config
    }

    /// Sensor readings of the current state: noise then quantisation per channel (see
    /// [`NoiseConfig`]). Advances the noise generator.
    pub fn measure(&mut self) -> M::State {
        // No early `return self.x` for ideal sensors: that copy is one 32-byte load of the four
        // 8-byte stores the step just made, which the CPU cannot forward (it waits until they
        // reach the cache: +23 ns a step, measured as in `limited`). Read field by field, as
        // below, the loads forward; ideal sensors have no channel in `sensors`, so each field
        // passes unchanged.
        let (x, sensors) = (self.x, &mut self.sensors);
        // Field by field with constant indices (from_fn inlined), not through `Vector::set`.
        M::State::from_fn(|i| {
            let Some((rng, sigma, q)) = sensors.get_mut(i) else {
                return x.get(i);
            };
            let x = x.get(i);
            let v = if *sigma > 0.0 {
                let z: f64 = rng.sample(StandardNormal);
                x + *sigma * z
            } else {
                x
            };
            if *q > 0.0 { *q * (v / *q).round() } else { v }
        })
    }
}

/// The state on which the model with parameters θ and constants `k` follows the reference
/// exactly at this instant (all backstepping errors zero with exact estimates): x1 = r0 and, for
/// each later state, x_(i+1) = α_i, the law's own virtual control at e = 0, found by fixed-point
/// iteration where α_i depends on x_(i+1) itself (the paper's α3 through g). For the paper model
/// this is x2 = r1, x3 = (r2 + wb·r1 + wc)/wa and x4 solving pa·x4·g = ẋ3 + pb·x3 + pc·x2.
///
/// Starting a run here avoids the start-up transient of a reference whose derivatives are not
/// zero at t = 0 (the paper's 2 Hz sine starts at 8π² ≈ 79 rad/s). Fails, naming the state, where
/// the law is not defined on the way or the iteration does not settle.
pub fn state_on_reference<M: Model>(
    r: &M::Reference,
    th: &M::Params,
    k: &M::Known,
    gains: &M::Gains,
) -> Result<M::State, String> {
    let mut x = M::State::default();
    x.set(0, r.get(0));
    for i in 0..M::ORDER - 1 {
        let name = M::State::NAMES[i + 1];
        let mut converged = false;
        for _ in 0..200 {
            let a = M::law(x, *th, *k, *gains, *r).alpha(i);
            if !a.is_finite() {
                return Err(format!("the law's α{} is not finite on the way to {name}(0) (value {a})", i + 1));
            }
            let old = x.get(i + 1);
            x.set(i + 1, a);
            if (a - old).abs() <= 4.0 * f64::EPSILON * a.abs().max(f64::MIN_POSITIVE) {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(format!("{name}(0) = α{}(x) did not settle in 200 fixed-point iterations", i + 1));
        }
    }
    Ok(x)
}
