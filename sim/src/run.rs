//! One closed-loop run of a scenario: plant (RK4, ZOH) ← controller (identifier → generated law →
//! valve range) ← measured signals; logs a [`Sample`] every `output_interval`.

use crate::plant::{Plant, PlantError};
use crate::record::Sample;
use crate::scenario::{ControllerMode, Scenario};
use crate::signals::SignalError;
use controller::identifier::{Identifier, IdentifierError, IdentifierSettings};
use controller::step::{Controller, ControllerError, Estimator};
use controller::{LawStatus, Params};
use std::fmt;

/// Why a run could not start or was stopped.
#[derive(Debug)]
pub enum RunError {
    Plant(PlantError),
    Signal(SignalError),
    Identifier(IdentifierError),
    Controller(ControllerError),
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::Plant(e) => write!(f, "plant: {e}"),
            RunError::Signal(e) => write!(f, "reference: {e}"),
            RunError::Identifier(e) => write!(f, "identifier: {e}"),
            RunError::Controller(e) => write!(f, "controller: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// Counters a run keeps besides its samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RunStats {
    pub steps: u64,
    /// Control periods whose command was clipped to the valve range.
    pub clipped: u64,
    /// Periods where the law was not usable (command held), by reason.
    pub singular_d: u64,
    pub sqrt_domain: u64,
    pub non_finite: u64,
    /// Covariance resets of the identifier.
    pub resets: u32,
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub samples: Vec<Sample>,
    pub stats: RunStats,
    /// Time of the load step, if the scenario has one.
    pub step_time: Option<f64>,
}

/// The first time the load factor changes, if it falls inside the run.
pub fn load_step_time(sc: &Scenario) -> Option<f64> {
    sc.plant.load.points().iter().find(|p| p.1 != 1.0).map(|p| p.0).filter(|&t| t <= sc.duration)
}

/// The identifier settings of a scenario: the defaults of `controller::identifier` with the
/// scenario's λ, P0, SVF corner and projection box.
pub fn identifier_settings(sc: &Scenario) -> IdentifierSettings {
    let id = &sc.identifier;
    let lo = id.projection_min;
    let hi = id.projection_max;
    IdentifierSettings {
        lambda: id.lambda,
        p0: id.p0,
        trace_cap: 3.0 * id.p0,
        svf_bandwidth: id.svf_omega,
        lower: Params { wa: lo, wb: lo, wc: lo, pa: lo, pb: lo, pc: lo },
        upper: Params { wa: hi, wb: hi, wc: hi, pa: hi, pb: hi, pc: hi },
        ..IdentifierSettings::default()
    }
}

/// Builds the controller a scenario asks for.
pub fn build_controller(sc: &Scenario) -> Result<Controller, RunError> {
    let c = &sc.controller;
    let estimator = match c.mode {
        ControllerMode::Adaptive => Estimator::Adaptive(Box::new(
            Identifier::new(identifier_settings(sc), c.known, sc.nominal, sc.identifier.initial, sc.sample_time)
                .map_err(RunError::Identifier)?,
        )),
        ControllerMode::Fixed => Estimator::Fixed(c.estimates),
    };
    Controller::new(estimator, c.known, c.gains, c.u_min, c.u_max).map_err(RunError::Controller)
}

/// Runs a scenario to its end. `progress` is called with the fraction done, about 100 times.
pub fn run(sc: &Scenario, mut progress: impl FnMut(f64)) -> Result<RunResult, RunError> {
    let h = sc.sample_time;
    let mut plant = Plant::new(&sc.plant, sc.x0, controller::plant_rhs).map_err(RunError::Plant)?;
    let mut refgen = sc.reference_generator().map_err(RunError::Signal)?;
    let mut ctrl = build_controller(sc)?;
    let steps = sc.steps();
    let every = sc.output_every() as u64;
    let mut samples = Vec::with_capacity((steps / every + 1) as usize);
    let mut stats = RunStats { steps, ..RunStats::default() };
    let tick = (steps / 100).max(1);
    for n in 0..=steps {
        let t = n as f64 * h;
        let r = refgen.reference();
        let y = plant.measure();
        let out = ctrl.step(&y, &r);
        match out.law.status {
            LawStatus::Ok => {}
            LawStatus::SingularD => stats.singular_d += 1,
            LawStatus::SqrtDomain => stats.sqrt_domain += 1,
            LawStatus::NonFiniteInput | LawStatus::NonFiniteOutput => stats.non_finite += 1,
        }
        stats.clipped += u64::from(out.clipped);
        if n % every == 0 {
            let x = plant.state();
            samples.push(Sample {
                t,
                x,
                x1d: r.r0,
                e1: x.x1 - r.r0,
                u: out.u,
                u_law: out.law.out.u,
                d: out.law.out.d,
                hat: out.estimates,
                truth: plant.truth(t),
            });
        }
        if n == steps {
            break;
        }
        plant.step(out.u, h).map_err(RunError::Plant)?;
        refgen.advance(h);
        if n % tick == 0 {
            progress(n as f64 / steps as f64);
        }
    }
    if let Estimator::Adaptive(id) = ctrl.estimator() {
        stats.resets = id.resets();
    }
    progress(1.0);
    Ok(RunResult { samples, stats, step_time: load_step_time(sc) })
}
