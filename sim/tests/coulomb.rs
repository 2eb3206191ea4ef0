//! The model edit of the adaptive-loop issue: the paper model with the load term `- wc` replaced
//! by a Coulomb-like `- wc * tanh(x2 / 0.5)` (`controller/tests/fixtures/ehs_coulomb.model`), run
//! through the same code as the paper: the identifier built from the generated regressors
//! identifies all six parameters and the load step is recovered as in the published model.

use controller::models::ehs_coulomb::EhsCoulomb;
use sim::report::{Report, ReportConfig};
use sim::scenario::Scenario;

#[test]
fn the_coulomb_edited_model_identifies_and_recovers() {
    let sc = Scenario::<EhsCoulomb>::load("paper-adaptive").expect("bundled");
    let res = sim::run::run(&sc, |_| {}).expect("run");
    let r = Report::compute(&res.layout, &res.samples, res.step_time, &ReportConfig::default()).expect("report");
    let all = r.convergence_time.all().expect("all six converge before the step");
    assert!(all <= 1.0, "all six within ±5 % after {all} s");
    let peak = r.max_abs_e1_after_step.expect("post-step peak");
    assert!(peak <= std::f64::consts::PI / 40.0, "post-step max |e1| = {peak}");
    let rec = r.recovery_time.expect("recovered");
    assert!(rec <= 0.5, "recovery {rec} s");
    eprintln!("coulomb: all six in ±5 % at {all:.3} s, post-step max |e1| {peak:.3e} rad, recovery {rec:.3} s");
}
