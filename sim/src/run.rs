//! One closed-loop run of a scenario: plant (RK4, ZOH) ← controller (identifier → generated law →
//! valve range) ← measured signals; logs a [`Sample`] every `output_interval`.

use crate::plant::{Plant, PlantError};
use crate::record::{Layout, Sample, values};
use crate::scenario::{ControllerMode, IdentifierSpec, Scenario};
use crate::signals::SignalError;
use controller::adaptive::{AdaptiveError, AdaptiveSettings, GenericIdentifier, ParamSetting};
use controller::identifier::{IdentifierError, IdentifierSettings};
use controller::step::{Controller, ControllerError, Estimator};
use controller::models::published::Params;
use controller::{LawStatus, LawValues, Model, Vector};
use std::fmt;

/// Why a run could not start or was stopped.
#[derive(Debug)]
pub enum RunError {
    Plant(PlantError),
    Signal(SignalError),
    Identifier(IdentifierError),
    Adaptive(AdaptiveError),
    Controller(ControllerError),
    /// The model's names cannot name the logged columns (see `Layout::column_clash`).
    Columns(String),
    /// Adaptive mode on a scenario without identifier settings (one built in code: a loaded
    /// one always has them in adaptive mode).
    NoIdentifier,
    /// The model's chain is longer than the reference generators' smoothness.
    Order {
        model: &'static str,
        order: usize,
    },
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::Plant(e) => write!(f, "plant: {e}"),
            RunError::Signal(e) => write!(f, "reference: {e}"),
            RunError::Identifier(e) => write!(f, "identifier: {e}"),
            RunError::Adaptive(e) => write!(f, "identifier: {e}"),
            RunError::Controller(e) => write!(f, "controller: {e}"),
            RunError::Columns(why) => write!(f, "{why}"),
            RunError::NoIdentifier => {
                write!(f, "controller.mode = \"adaptive\" needs the [identifier] settings, and the scenario has none")
            }
            RunError::Order { model, order } => write!(
                f,
                "model `{model}` has order {order}: its law needs r0..r{order}, the reference generators give r0..r{}",
                crate::signals::MAX_ORDER
            ),
        }
    }
}

impl std::error::Error for RunError {}

/// Counters a run keeps besides its samples.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RunStats {
    pub steps: u64,
    /// Control periods whose command a limit changed (input range, slew or a state bound).
    pub clipped: u64,
    /// Control periods where the limits had no common point (least-violation rule).
    pub infeasible: u64,
    /// Mode `horizon`: samples whose Clarabel solve did not end `Solved` (the projection acted
    /// instead; none of them reached the valve), and the solves made.
    pub horizon_fallbacks: u64,
    pub horizon_solves: u64,
    /// Lyapunov monitor: periods flagged "model mismatch", and the flags' (start, end) times \[s\]
    /// (at most 16 intervals kept).
    pub monitor_flagged: u64,
    pub monitor_intervals: Vec<(f64, f64)>,
    /// Periods where the law was not usable (command held), by reason.
    pub singular_d: u64,
    pub sqrt_domain: u64,
    pub non_finite: u64,
    /// Covariance resets of the identifier.
    pub resets: u32,
    /// Adaptive mode: samples the identifier saw, and those it rejected (a reading beyond
    /// `identifier.state_limits`, non-finite, or outside the model's domain).
    pub identifier_samples: u64,
    pub identifier_skipped: u64,
    /// Sensors blind to their state: (state name, its true range over the run, the sensor's
    /// quantum) for each quantised state whose reading never changed while the state moved by
    /// more than [`BLIND_SENSOR_SHARE`] of a quantum, or of the state's largest |x| if that is
    /// smaller (a quantum in the wrong units): the controller saw none of that motion. (A move
    /// below that share is rounding jitter at rest.)
    pub blind_sensors: Vec<(String, f64, f64)>,
}

/// See [`RunStats::blind_sensors`].
pub const BLIND_SENSOR_SHARE: f64 = 1e-6;

/// Watches each quantised sensor for a reading that never changes while its state moves (see
/// [`RunStats::blind_sensors`]); a sensor without quantisation reads every motion (noise-free) or
/// changes every sample (noisy), so only quantised ones are watched.
struct SensorWatch<M: Model> {
    quantum: Vec<f64>,
    first: Option<M::State>,
    /// Per state: (reading changed, min and max of the true state).
    seen: Vec<(bool, f64, f64)>,
    /// No watched sensor is left (all changed or none quantised): one branch a period.
    done: bool,
}

impl<M: Model> SensorWatch<M> {
    fn new(quantum: Vec<f64>) -> Self {
        let n = <M::State as Vector>::N;
        let watched = |i: usize| quantum.get(i).is_some_and(|q| *q > 0.0);
        let seen = (0..n).map(|i| (!watched(i), f64::INFINITY, f64::NEG_INFINITY)).collect();
        let done = !(0..n).any(watched);
        SensorWatch { quantum, first: None, seen, done }
    }

    #[inline]
    fn observe(&mut self, y: &M::State, x: &M::State) {
        if self.done {
            return;
        }
        let first = *self.first.get_or_insert(*y);
        let mut all = true;
        for (i, s) in self.seen.iter_mut().enumerate() {
            if !s.0 {
                s.0 = y.get(i) != first.get(i);
                let v = x.get(i);
                (s.1, s.2) = (s.1.min(v), s.2.max(v));
                all &= s.0;
            }
        }
        self.done = all;
    }

    fn blind(&self) -> Vec<(String, f64, f64)> {
        let names = <M::State as Vector>::NAMES;
        self.seen
            .iter()
            .enumerate()
            .filter_map(|(i, &(changed, lo, hi))| {
                let q = self.quantum.get(i).copied().unwrap_or(0.0);
                // Scaled by the quantum, or by the state's own size when every reading rounded
                // to 0 (a quantum far beyond anything the state reached: 1e12 passed a motion of
                // 17.6 as jitter).
                let scale = q.min(lo.abs().max(hi.abs()));
                (!changed && hi - lo > BLIND_SENSOR_SHARE * scale).then(|| (names[i].to_string(), hi - lo, q))
            })
            .collect()
    }
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// The names the samples carry (the model's states and parameters).
    pub layout: Layout,
    pub samples: Vec<Sample>,
    pub stats: RunStats,
    /// Time of the scenario's parameter step, if it has one.
    pub step_time: Option<f64>,
}

/// The identifier settings of a scenario's `[identifier]`: the defaults of
/// `controller::identifier` (whose box is named by the published model's parameters; the
/// generic identifier reads it by name) with the scenario's λ, P0, SVF corner and projection box.
pub fn identifier_settings<M: Model>(id: &IdentifierSpec<M>) -> IdentifierSettings {
    let lo = id.projection_min;
    let hi = id.projection_max;
    IdentifierSettings {
        lambda: id.lambda,
        p0: id.p0,
        trace_cap: 3.0 * id.p0,
        svf_bandwidth: id.svf_omega,
        lower: Params::from_fn(|_| lo),
        upper: Params::from_fn(|_| hi),
        ..IdentifierSettings::default()
    }
}

/// Builds the controller a scenario asks for.
pub fn build_controller<M: Model>(sc: &Scenario<M>) -> Result<Controller<M>, RunError> {
    let c = &sc.controller;
    let estimator = match c.mode {
        ControllerMode::Adaptive => {
            // The identifier built from the model's generated regressors, every per-parameter
            // setting by name.
            let Some(id) = &sc.identifier else {
                return Err(RunError::NoIdentifier);
            };
            let params: Vec<(&str, ParamSetting)> = M::Params::NAMES
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    let s = ParamSetting {
                        nominal: sc.nominal.get(i),
                        lower: id.projection_min,
                        upper: id.projection_max,
                        reset_std: id.reset_prior.get(i),
                    };
                    (*n, s)
                })
                .collect();
            let settings = AdaptiveSettings {
                excitation_ratio: id.excitation_ratio,
                excitation_time_constant: id.excitation_time,
                ..AdaptiveSettings::from_identifier(&identifier_settings(id))
            };
            let gi = GenericIdentifier::<M>::new(settings, &params, c.known, id.initial, sc.sample_time)
                .and_then(|g| g.with_state_limits(&id.state_limits))
                .map_err(RunError::Adaptive)?;
            Estimator::Generic(Box::new(gi))
        }
        ControllerMode::Fixed => Estimator::Fixed(c.estimates),
    };
    Controller::with_limits(estimator, c.known, c.gains, &c.limits).map_err(RunError::Controller)
}

/// Runs a scenario of model `M` to its end. `progress` is called with the fraction done, about
/// 100 times.
pub fn run<M: Model>(sc: &Scenario<M>, progress: impl FnMut(f64)) -> Result<RunResult, RunError> {
    match run_with(sc, true, None, progress)? {
        (res, None) => Ok(res),
        (_, Some(e)) => Err(e),
    }
}

/// [`run`] with the choices a sweep needs: `log` false keeps no samples (memory independent of
/// the run's length), `metrics` (if given) sees every control period, and a run the plant
/// stops (`PlantError`) returns what it had with the error beside it instead of failing. The
/// outer error: the run could not start.
pub fn run_with<M: Model>(
    sc: &Scenario<M>,
    log: bool,
    mut metrics: Option<&mut crate::sweep::Metrics>,
    mut progress: impl FnMut(f64),
) -> Result<(RunResult, Option<RunError>), RunError> {
    let h = sc.sample_time;
    if M::ORDER > crate::signals::MAX_ORDER {
        return Err(RunError::Order { model: M::NAME, order: M::ORDER });
    }
    // Before any work: a log whose columns cannot all be named is refused up front.
    if log && let Some(why) = Layout::of::<M>().column_clash() {
        return Err(RunError::Columns(why));
    }
    let mut plant = Plant::new(&sc.plant, sc.x0, controller::plant_rhs::<M>).map_err(RunError::Plant)?;
    let mut refgen = sc.reference_generator().map_err(RunError::Signal)?;
    let mut ctrl = build_controller(sc)?;
    let steps = sc.steps();
    let every = sc.output_every() as u64;
    let mut samples = Vec::with_capacity(if log { (steps / every + 1) as usize } else { 0 });
    let mut stopped = None;
    let mut stats = RunStats { steps, ..RunStats::default() };
    let tick = (steps / 100).max(1);
    // The next step to log and to report progress at: n % every == 0 and n % tick == 0 without
    // two u64 divisions a step.
    let (mut next_log, mut next_tick) = (0, 0);
    let mut r = M::Reference::default();
    let mut sensors = SensorWatch::<M>::new(plant.config().noise.quantum.clone());
    for n in 0..=steps {
        let t = n as f64 * h;
        refgen.fill(|k, v| r.set(k, v), M::ORDER + 1);
        let y = plant.measure();
        sensors.observe(&y, &plant.state());
        let out = ctrl.step(&y, &r);
        match out.law.status {
            LawStatus::Ok => {}
            LawStatus::SingularD => stats.singular_d += 1,
            LawStatus::SqrtDomain => stats.sqrt_domain += 1,
            LawStatus::NonFiniteInput | LawStatus::NonFiniteOutput => stats.non_finite += 1,
        }
        stats.clipped += u64::from(out.clipped);
        stats.infeasible += u64::from(!out.violated.is_empty());
        stats.horizon_fallbacks += u64::from(out.horizon_fallback);
        if let Some(st) = out.identifier {
            stats.identifier_samples += 1;
            stats.identifier_skipped += u64::from(matches!(st, controller::identifier::IdentifierStatus::Skipped(_)));
        }
        if out.monitor.flagged {
            stats.monitor_flagged += 1;
            let n_iv = stats.monitor_intervals.len();
            match stats.monitor_intervals.last_mut() {
                Some(iv) if (t - iv.1 - h).abs() < 0.5 * h => iv.1 = t,
                _ if n_iv < 16 => stats.monitor_intervals.push((t, t)),
                _ => {}
            }
        }
        if let Some(m) = metrics.as_deref_mut() {
            let x = plant.state();
            m.observe::<M>(t, &x, x.get(0) - r.get(0), out.u, &out.estimates, &plant.truth(t), out.monitor.flagged);
        }
        if log && n == next_log {
            next_log += every;
            let x = plant.state();
            let r0 = r.get(0);
            samples.push(Sample {
                t,
                x: values(&x),
                x1d: r0,
                e1: x.get(0) - r0,
                u: out.u,
                u_law: out.law.out.u(),
                d: out.law.out.d(),
                hat: values(&out.estimates),
                truth: values(&plant.truth(t)),
                monitor: out.monitor.normalised,
                mismatch: f64::from(u8::from(out.monitor.flagged)),
            });
        }
        if n == steps {
            break;
        }
        if let Err(e) = plant.step(out.u, h) {
            stopped = Some(RunError::Plant(e));
            break;
        }
        refgen.advance(h);
        if n == next_tick {
            next_tick += tick;
            progress(n as f64 / steps as f64);
        }
    }
    if let Some((solves, _)) = ctrl.horizon_counts() {
        stats.horizon_solves = solves;
    }
    match ctrl.estimator() {
        Estimator::Adaptive(id) => stats.resets = id.resets(),
        Estimator::Generic(id) => stats.resets = id.resets(),
        Estimator::Fixed(_) => {}
    }
    stats.blind_sensors = sensors.blind();
    progress(1.0);
    Ok((RunResult { layout: Layout::of::<M>(), samples, stats, step_time: sc.step_time }, stopped))
}
