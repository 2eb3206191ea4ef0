//! One logged sample of a closed-loop run: what `timeseries.csv`, the report and the plots read.

use controller::{Params, State};

/// One row of a run's time series.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// Plant state (true, not measured).
    pub x: State,
    /// Desired position x1d = r0 [rad].
    pub x1d: f64,
    /// Tracking error e1 = x1 − x1d [rad].
    pub e1: f64,
    /// Valve command sent to the plant [V] (after limits).
    pub u: f64,
    /// Command the law asked for before limits [V].
    pub u_law: f64,
    /// Coefficient D of u in eq. (27).
    pub d: f64,
    /// Estimates θ̂ in force at t.
    pub hat: Params,
    /// True parameters θ in force at t.
    pub truth: Params,
}
