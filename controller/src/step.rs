//! One control period: measured signals in, valve command and status out.
//!
//! Order within a period: the identifier consumes the new measurement (and the command applied
//! over the last period), the law is evaluated with the updated estimates, and the command is
//! limited to the valve range. A law evaluation that is not [`LawStatus::Ok`] never reaches the
//! valve: the previous command is held and the status says why. No allocation, no panic.

use crate::identifier::{Identifier, IdentifierStatus};
use crate::law::{Evaluation, LawStatus, evaluate};
use crate::types::{Gains, Known, Params, Reference, State};

/// Where θ̂ comes from.
#[derive(Clone, Debug)]
pub enum Estimator {
    /// Indirect adaptive: the RLS identifier.
    Adaptive(Box<Identifier>),
    /// Non-adaptive: constant estimates.
    Fixed(Params),
}

/// Why a controller could not be built.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerError {
    /// The valve range is empty or not finite.
    BadLimits { u_min: f64, u_max: f64 },
    /// A gain is not finite and positive.
    BadGain { name: &'static str, value: f64 },
}

impl core::fmt::Display for ControllerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ControllerError::BadLimits { u_min, u_max } => {
                write!(f, "valve limits [{u_min}, {u_max}] V: need finite u_min < u_max")
            }
            ControllerError::BadGain { name, value } => write!(f, "gain {name} = {value}: must be finite and > 0"),
        }
    }
}

impl std::error::Error for ControllerError {}

/// What one period produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// Command sent to the valve \[V\].
    pub u: f64,
    /// The law's raw evaluation (u before limits, α, e, D) and its status.
    pub law: Evaluation,
    /// Estimates the law used.
    pub estimates: Params,
    /// The identifier's status this period (None for fixed estimates).
    pub identifier: Option<IdentifierStatus>,
    /// The command was clipped to the valve range.
    pub clipped: bool,
}

/// The backstepping controller: estimator + generated law + valve range.
#[derive(Clone, Debug)]
pub struct Controller {
    estimator: Estimator,
    known: Known,
    gains: Gains,
    u_min: f64,
    u_max: f64,
    u_last: f64,
}

impl Controller {
    pub fn new(
        estimator: Estimator,
        known: Known,
        gains: Gains,
        u_min: f64,
        u_max: f64,
    ) -> Result<Self, ControllerError> {
        if !(u_min.is_finite() && u_max.is_finite() && u_min < u_max) {
            return Err(ControllerError::BadLimits { u_min, u_max });
        }
        for (name, value) in [("rho1", gains.rho1), ("rho2", gains.rho2), ("rho3", gains.rho3), ("rho4", gains.rho4)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ControllerError::BadGain { name, value });
            }
        }
        Ok(Controller { estimator, known, gains, u_min, u_max, u_last: 0.0 })
    }

    /// Current estimates θ̂.
    pub fn estimates(&self) -> Params {
        match &self.estimator {
            Estimator::Adaptive(id) => id.estimates(),
            Estimator::Fixed(p) => *p,
        }
    }

    /// The estimator (e.g. to read the identifier's reset count).
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// One control period with measurement `y` and reference `r`.
    pub fn step(&mut self, y: &State, r: &Reference) -> StepOutput {
        let identifier = match &mut self.estimator {
            Estimator::Adaptive(id) => Some(id.update(y, self.u_last)),
            Estimator::Fixed(_) => None,
        };
        let estimates = self.estimates();
        let law = evaluate(y, &estimates, &self.known, &self.gains, r);
        let (u, clipped) = if law.status == LawStatus::Ok {
            let c = law.out.u.clamp(self.u_min, self.u_max);
            (c, c != law.out.u)
        } else {
            (0.0, false)
        };
        self.u_last = u;
        StepOutput { u, law, estimates, identifier, clipped }
    }
}
