//! Simulation of the electrohydraulic servo bench: plant, references, scenarios, runs, reports, plots.

pub mod cli;
pub mod lawcsv;
pub mod outputs;
pub mod plant;
pub mod plot;
pub mod record;
pub mod report;
pub mod run;
pub mod scenario;
pub mod signals;
pub mod sweep;
