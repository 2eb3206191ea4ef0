//! Simulation timing: one control step (identifier + law + limits), one plant RK4 step, one
//! simulated second of the paper's adaptive run. Compare against the 0.1 ms sample period:
//! a control step must cost ≤ 0.5 µs (0.5 %), a simulated second ≤ 5 ms (≥ 200× real time).
//! Run: `cargo bench --bench sim`.

use controller::{Ehs, Vector};
use criterion::{Criterion, criterion_group, criterion_main};
use sim::scenario::Scenario;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // criterion's charts use plotters' sans-serif family: register the embedded font.
    sim::plot::ensure_font().expect("embedded font registers");
    let sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled scenario");
    let h = sc.sample_time;

    // Record a real trajectory at every control period (2 s, 20,000 samples: the controller
    // sees consecutive measurements 0.1 ms apart, as on the bench, and wraps around to the start
    // once every 20,000 steps), then time steps on it. The index wraps by a compare, not `%`: a
    // 64-bit division per iteration is the harness's cost, not the controller's.
    let mut short = sc.clone();
    short.duration = 2.0;
    short.output_interval = h;
    let run = sim::run::run(&short, |_| {}).expect("warm-up run");
    let ys: Vec<controller::State> = run.samples.iter().map(|s| controller::State::from_fn(|i| s.x[i])).collect();
    let sine = sim::signals::Sine::paper();
    let refs: Vec<controller::Reference> = run.samples.iter().map(|s| sine.at(s.t)).collect();
    let base = sim::run::build_controller(&sc).expect("controller");
    c.bench_function("control step (identifier + law + limits)", |b| {
        let mut ctrl = base.clone();
        let mut i = 0usize;
        b.iter(|| {
            i += 1;
            if i == ys.len() {
                i = 0;
            }
            ctrl.step(black_box(&ys[i]), &refs[i]).u
        })
    });

    // The same steps with the valve-limits scenario's spool and pressure bounds (projection with
    // two state bounds: the numerical partials of the plant and the barrier on x3 included).
    let bounded = Scenario::<Ehs>::load("valve-limits").expect("bundled scenario");
    let mut sc_b = sc.clone();
    sc_b.controller.limits = bounded.controller.limits.clone();
    let base_b = sim::run::build_controller(&sc_b).expect("controller");
    c.bench_function("control step with spool and pressure bounds (projection)", |b| {
        let mut ctrl = base_b.clone();
        let mut i = 0usize;
        b.iter(|| {
            i += 1;
            if i == ys.len() {
                i = 0;
            }
            ctrl.step(black_box(&ys[i]), &refs[i]).u
        })
    });

    let mut plant = sim::plant::Plant::<Ehs, _>::new(&sc.plant, sc.x0, controller::plant_rhs::<Ehs>).expect("plant");
    c.bench_function("plant RK4 step", |b| {
        b.iter(|| {
            plant.step(black_box(0.1), h).expect("step");
            plant.state().x1
        })
    });

    let mut one = sc.clone();
    one.duration = 1.0;
    let mut g = c.benchmark_group("simulated second");
    g.sample_size(20);
    g.bench_function("paper-adaptive, 1 s (10,000 steps, 1 ms logging)", |b| {
        b.iter(|| sim::run::run(black_box(&one), |_| {}).expect("run").samples.len())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
