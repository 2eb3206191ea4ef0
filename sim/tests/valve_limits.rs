//! The bundled `valve-limits` scenario: a reference the valve cannot follow, then rest. Every
//! logged sample respects the input range and the state bounds of its `[limits]` table, nothing
//! is NaN, and tracking recovers (max |e1| over the last second ≤ 1e-3 rad).

use controller::Ehs;
use sim::scenario::Scenario;

#[test]
fn valve_limits_hold_in_every_sample_and_tracking_recovers() {
    let sc = Scenario::<Ehs>::load("valve-limits").expect("bundled");
    let lim = sc.controller.limits.clone();
    assert_eq!(lim.states.len(), 2, "spool and load pressure bounded");
    let res = sim::run::run(&sc, |_| {}).expect("run");
    assert!(res.stats.clipped > 0, "the limits acted");
    for s in &res.samples {
        assert!(s.u.is_finite() && s.u >= lim.u_min && s.u <= lim.u_max, "t = {}: u = {}", s.t, s.u);
        for b in &lim.states {
            let x = s.x[b.state];
            assert!(
                x.is_finite() && x >= b.lo && x <= b.hi,
                "t = {}: {} = {x} outside [{}, {}]",
                s.t,
                res.layout.states[b.state],
                b.lo,
                b.hi
            );
        }
        assert!(s.to_row().iter().all(|v| !v.is_nan()), "t = {}: NaN", s.t);
    }
    let end = sc.duration;
    let last = res.samples.iter().filter(|s| s.t >= end - 1.0).map(|s| s.e1.abs()).fold(0.0, f64::max);
    assert!(last <= 1e-3, "max |e1| over the last second = {last}");
    // The reference really asked for more: tracking fell behind while the limits bound.
    let worst = res.samples.iter().map(|s| s.e1.abs()).fold(0.0, f64::max);
    assert!(worst > 0.1, "max |e1| = {worst}: the scenario should exceed the valve");
}

#[test]
fn the_horizon_filter_holds_the_same_limits_and_never_sends_an_unsolved_move() {
    let mut sc = Scenario::<Ehs>::load("valve-limits").expect("bundled");
    sc.controller.limits.mode = controller::step::LimitMode::Horizon;
    let lim = sc.controller.limits.clone();
    let res = sim::run::run(&sc, |_| {}).expect("run");
    assert_eq!(res.stats.horizon_solves, res.stats.steps + 1, "one filter call per sample");
    assert_eq!(res.stats.horizon_fallbacks, 0, "every Clarabel solve ended Solved");
    // The input box is hard. The state boxes hold on the filter's linear prediction with the
    // estimated parameters, so the true plant may pass them by what that prediction misses over
    // one sample: allowed here up to 0.1 % of each box's width (measured: 5.4e-5 of the width on x3, 0.005 bar, after the excitation gate and the shared regressor filters changed the estimates slightly).
    let mut worst = vec![0.0f64; lim.states.len()];
    for s in &res.samples {
        assert!(s.u >= lim.u_min && s.u <= lim.u_max, "t = {}: u = {}", s.t, s.u);
        for (w, b) in worst.iter_mut().zip(&lim.states) {
            let x = s.x[b.state];
            *w = w.max((b.lo - x).max(x - b.hi).max(0.0) / (b.hi - b.lo));
        }
    }
    for (w, b) in worst.iter().zip(&lim.states) {
        eprintln!("{}: worst excursion {:.3e} of the box width", res.layout.states[b.state], w);
        assert!(*w <= 1e-3, "{} leaves its box by {w:e} of its width", res.layout.states[b.state]);
    }
    let last = res.samples.iter().filter(|s| s.t >= sc.duration - 1.0).map(|s| s.e1.abs()).fold(0.0, f64::max);
    assert!(last <= 1e-3, "max |e1| over the last second = {last}");
}
