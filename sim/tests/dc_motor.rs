//! The second plant end to end: the DC motor's bundled scenarios identify every estimated
//! parameter within ±5 % of its truth within 1 s of the start and of the load step, and track.

use controller::models::dc_motor::DcMotor;
use sim::report::{Report, ReportConfig};
use sim::scenario::Scenario;

fn run(name: &str) -> Report {
    let sc = Scenario::<DcMotor>::load(name).expect("bundled");
    let res = sim::run::run(&sc, |_| {}).expect("run");
    assert_eq!(res.layout.params, ["kt", "bf", "tl", "ra"]);
    Report::compute(&res.layout, &res.samples, res.step_time, &ReportConfig::default()).expect("report")
}

#[test]
fn dc_motor_identifies_within_a_second_and_after_its_load_step() {
    let r = run("dc-motor");
    let all = r.convergence_time.all().expect("all converge");
    assert!(all <= 1.0, "all within ±5 % after {all} s");
    let s = run("dc-motor-load-step");
    assert_eq!(s.step_time, Some(5.0));
    let before = s.convergence_time.all().expect("all converge before the step");
    let after = s.reconvergence_after_step.as_ref().and_then(|p| p.all()).expect("all re-converge");
    assert!(before <= 1.0 && after <= 1.0, "before {before} s, after the step {after} s");
    let rms = s.rms_e1_before_step.expect("rms");
    assert!(rms < 1e-3, "tracking RMS before the step {rms} rad");
}

#[test]
fn a_scenario_of_one_model_is_refused_for_another() {
    let e = Scenario::<controller::Ehs>::load("dc-motor").unwrap_err().to_string();
    assert!(e.contains("model `dc_motor`, not `ehs`"), "{e}");
}
