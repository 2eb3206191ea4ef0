//! One control period: measured signals in, valve command and status out.
//!
//! Order within a period: the identifier consumes the new measurement (and the command applied
//! over the last period), the law is evaluated with the updated estimates, and the command is
//! limited to the valve range. A law evaluation that is not [`LawStatus::Ok`] never reaches the
//! valve: the valve is sent to neutral (0 V, spool centred: no flow; clamped into the range if
//! the range excludes 0) and the status says why. No allocation, no panic.

use crate::identifier::{Identifier, IdentifierStatus};
use crate::law::{Evaluation, LawStatus, evaluate};
use crate::model::{LawValues, Model, Vector};

/// Where θ̂ comes from.
#[derive(Clone, Debug)]
pub enum Estimator<M: Model = crate::Ehs> {
    /// Indirect adaptive: the RLS identifier.
    Adaptive(Box<Identifier<M>>),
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
pub struct StepOutput<M: Model = crate::Ehs> {
    /// Command sent to the valve \[V\].
    pub u: f64,
    /// The law's raw evaluation (u before limits, α, e, D) and its status.
    pub law: Evaluation<M>,
    /// Estimates the law used.
    pub estimates: M::Params,
    /// The identifier's status this period (None for fixed estimates).
    pub identifier: Option<IdentifierStatus>,
    /// The command was clipped to the valve range.
    pub clipped: bool,
}

impl<M: Model> Clone for StepOutput<M> {
    fn clone(&self) -> Self {
        StepOutput {
            u: self.u,
            law: self.law,
            estimates: self.estimates,
            identifier: self.identifier,
            clipped: self.clipped,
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
            .finish()
    }
}

/// The backstepping controller: estimator + generated law + valve range.
#[derive(Clone, Debug)]
pub struct Controller<M: Model = crate::Ehs> {
    estimator: Estimator<M>,
    known: M::Known,
    gains: M::Gains,
    u_min: f64,
    u_max: f64,
    u_last: f64,
}

impl<M: Model> Controller<M> {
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
        for (i, name) in M::Gains::NAMES.iter().enumerate() {
            let value = gains.get(i);
            if !(value.is_finite() && value > 0.0) {
                return Err(ControllerError::BadGain { name, value });
            }
        }
        Ok(Controller { estimator, known, gains, u_min, u_max, u_last: 0.0 })
    }

    /// Current estimates θ̂.
    pub fn estimates(&self) -> M::Params {
        match &self.estimator {
            Estimator::Adaptive(id) => id.estimates(),
            Estimator::Fixed(p) => *p,
        }
    }

    /// The estimator (e.g. to read the identifier's reset count).
    pub fn estimator(&self) -> &Estimator<M> {
        &self.estimator
    }

    /// One control period with measurement `y` and reference `r`.
    pub fn step(&mut self, y: &M::State, r: &M::Reference) -> StepOutput<M> {
        let identifier = match &mut self.estimator {
            Estimator::Adaptive(id) => Some(id.update(y, self.u_last)),
            Estimator::Fixed(_) => None,
        };
        let estimates = self.estimates();
        let law = evaluate::<M>(y, &estimates, &self.known, &self.gains, r);
        let (u, clipped) = if law.status == LawStatus::Ok {
            let raw = law.out.u();
            let c = raw.clamp(self.u_min, self.u_max);
            (c, c != raw)
        } else {
            (0.0f64.clamp(self.u_min, self.u_max), false)
        };
        self.u_last = u;
        StepOutput { u, law, estimates, identifier, clipped }
    }
}
