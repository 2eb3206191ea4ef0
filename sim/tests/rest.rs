//! Issue 10 item 4, "no excitation: no drift" (scenario `rest-noise`): estimates exact at the
//! start, no dither, the bench's sensor noise, a step to 1 rad at 0.5 s, 60 s at rest
//! (2.5–62.5 s), then the paper's sine again from 62.5 s.
//!
//! Acceptance: over the rest no estimate moves by more than 5 % of its truth; once the motion has
//! run 1 s, tracking is as good as in the paper run, defined as: over the 4 s from onset + 1 s,
//! max |e1| and RMS e1 are each at most 1.5× those of `paper-adaptive-noisy` (same sensors) over
//! the 4 s before its load step (8.24–12.24 s).

use sim::record::Sample;
use sim::scenario::Scenario;

const REST: (f64, f64) = (2.5, 62.5);
const ONSET: f64 = 62.5;

fn run(sc: &Scenario) -> Vec<Sample> {
    sim::run::run(sc, |_| {}).expect("run").samples
}

/// Largest |θ̂(t) − θ̂(t0)| / θ over [t0, t1], per parameter (wa, wb, wc, pa, pb, pc).
fn moved(samples: &[Sample], (t0, t1): (f64, f64)) -> Vec<f64> {
    let w: Vec<&Sample> = samples.iter().filter(|s| s.t >= t0 - 1e-9 && s.t <= t1 + 1e-9).collect();
    let first = w[0];
    (0..first.hat.len())
        .map(|j| w.iter().map(|s| (s.hat[j] - first.hat[j]).abs() / s.truth[j]).fold(0.0, f64::max))
        .collect()
}

/// (max |e1|, RMS e1) over [t0, t1).
fn tracking(samples: &[Sample], (t0, t1): (f64, f64)) -> (f64, f64) {
    let e: Vec<f64> = samples.iter().filter(|s| s.t >= t0 - 1e-9 && s.t < t1 - 1e-9).map(|s| s.e1).collect();
    let max = e.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    (max, (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt())
}

#[test]
fn at_rest_no_estimate_moves_and_the_next_motion_tracks_as_in_the_paper_run() {
    let sc = Scenario::load("rest-noise").expect("bundled");
    assert!(sc.dither.is_none() && sc.then_sine.is_some());
    assert_eq!(sc.identifier.as_ref().expect("adaptive").initial, sc.nominal, "estimates exact at the start");
    let s = run(&sc);
    let m = moved(&s, REST);
    assert!(m.iter().all(|v| *v <= 0.05), "estimates moved by {m:?} of their truth over the rest");

    let (max, rms) = tracking(&s, (ONSET + 1.0, ONSET + 5.0));
    let mut paper = Scenario::load("paper-adaptive-noisy").expect("bundled");
    paper.duration = 12.24;
    let (pmax, prms) = tracking(&run(&paper), (8.24, 12.24));
    assert!(
        max <= 1.5 * pmax && rms <= 1.5 * prms,
        "after the rest: max |e1| {max:.3e}, RMS {rms:.3e} rad; paper run: {pmax:.3e}, {prms:.3e} rad"
    );
}

/// The reproducer: the same scenario with the gate off (the paper's recursion) drifts at rest,
/// as issue 10 measured (p̂a, p̂b, p̂c to the 0.1× bound, ŵa and ŵc to ≈ 2× within 10 s).
#[test]
fn without_the_excitation_gate_the_estimates_drift_at_rest() {
    let mut sc = Scenario::load("rest-noise").expect("bundled");
    sc.identifier.as_mut().expect("adaptive").excitation_ratio = 0.0;
    sc.duration = 12.5;
    let m = moved(&run(&sc), (REST.0, 12.5));
    assert!(m.iter().any(|v| *v > 0.5), "gate off: the estimates should drift at rest, moved only {m:?}");
}
