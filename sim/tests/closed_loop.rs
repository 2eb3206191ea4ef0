//! Closed-loop checks: exact estimates make the errors obey e' = A·e (V' = −Σe²); the adaptive
//! paper run identifies the bench; the report equals a recomputation from the CSV it wrote.

use controller::Ehs;
use controller::step::{Controller, Estimator};
use sim::plant::Plant;
use sim::report::{Report, ReportConfig};
use sim::scenario::Scenario;

#[test]
fn exact_estimates_errors_decay_as_the_lyapunov_identity_predicts() {
    let sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled");
    let mut cfg = sc.plant.clone();
    cfg.factors.clear();
    let truth = cfg.truth_at(0.0);
    let g = sc.controller.gains;
    let mut ctrl = Controller::<Ehs>::new(Estimator::Fixed(truth), cfg.known, g, -10.0, 10.0).expect("controller");
    // Start 0.05 rad off the reference. The identity is for the continuous-time law; the e3/e4
    // mode (≈1060 rad/s) makes a 0.1 ms zero-order hold deviate ≈10 % per sample, so this test
    // samples at 2 µs (ωh ≈ 0.002).
    let mut x0 = sc.x0;
    x0.x1 += 0.05;
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, controller::plant_rhs::<Ehs>).expect("plant");
    let sine = sim::signals::Sine::paper();
    let h = 2e-6;
    let w = [1.0 / g.rho1, 1.0 / g.rho2, 1.0 / g.rho3, 1.0 / g.rho4];
    let lyap = |e: &[f64; 4]| (0..4).map(|i| e[i] * e[i] * w[i] / 2.0).sum::<f64>();
    // V(t) − V(0) = −∫Σe² dt (cumulative trapezoid); ZOH of u over h adds a small error.
    let (mut v0, mut integral, mut s_prev) = (None, 0.0f64, 0.0f64);
    let mut e1_end = 0.0;
    let (mut checked, mut worst) = (0, 0.0f64);
    for n in 0..100_000 {
        let t = n as f64 * h;
        let out = ctrl.step(&plant.state(), &sine.at(t));
        assert_eq!(out.law.status, controller::LawStatus::Ok, "law failed at t = {t}");
        let e = out.law.out.e;
        let v = lyap(&e);
        let s: f64 = e.iter().map(|x| x * x).sum();
        match v0 {
            None => v0 = Some(v),
            Some(v0) => {
                integral += h * (s + s_prev) / 2.0;
                let drop = v0 - v;
                let rel = (drop - integral).abs() / integral;
                worst = worst.max(rel);
                checked += 1;
                assert!(rel < 0.02, "t = {t}: V(0) − V(t) = {drop:e}, ∫Σe² = {integral:e}");
            }
        }
        s_prev = s;
        e1_end = e[0];
        plant.step(out.u, h).expect("plant step");
    }
    eprintln!(
        "checked V(0) − V(t) = ∫Σe² on {checked} samples, worst relative mismatch {worst:e}; e1(0.2 s) = {e1_end:e}"
    );
    assert!(checked > 1000);
    assert!(e1_end.abs() < 1e-3 * 0.05, "e1 did not converge: {e1_end}");
}

#[test]
fn adaptive_paper_run_identifies_within_five_percent_by_two_seconds() {
    let mut sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled");
    sc.duration = 2.5;
    let res = sim::run::run(&sc, |_| {}).expect("run");
    let at2 = res.samples.iter().filter(|s| s.t >= 2.0).collect::<Vec<_>>();
    assert!(!at2.is_empty());
    for s in at2 {
        let (hat, truth) = (&s.hat, &s.truth);
        for i in 0..6 {
            let rel = (hat[i] - truth[i]).abs() / truth[i].abs();
            assert!(rel <= 0.05, "t = {}: parameter {i}: {} vs {} ({rel:.3})", s.t, hat[i], truth[i]);
        }
    }
    let rep = Report::compute(&res.layout, &res.samples, None, &ReportConfig::default()).expect("report");
    let all = rep.convergence_time.all().expect("all six converge");
    assert!(all <= 1.0, "all six within 5 % only after {all} s");
}

#[test]
fn report_equals_recomputation_from_csv() {
    let mut sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled");
    sc.duration = 1.5;
    let res = sim::run::run(&sc, |_| {}).expect("run");
    let dir = std::env::temp_dir().join(format!("ehs-report-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let csv = dir.join("timeseries.csv");
    sim::record::write_csv(&csv, &res.layout, &res.samples).expect("write");
    let back = sim::record::read_csv(&csv, &res.layout).expect("read");
    let cfg = ReportConfig::default();
    let step = Some(1.0);
    let a = Report::compute(&res.layout, &res.samples, step, &cfg).expect("report");
    let b = Report::compute(&res.layout, &back, step, &cfg).expect("report from csv");
    assert_eq!(a, b);
    assert_eq!(back.len(), res.samples.len());
    let _ = std::fs::remove_dir_all(&dir);
}
