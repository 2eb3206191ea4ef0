//! Limit timing: the closed-form projection (`controller::limits::Limits::project`, the run-time
//! path) against one Clarabel solve of the same one-step problem (`limits::qp::OneStepQp`, the
//! check), both per call, against the 0.1 ms control sample.
//! Run: `cargo bench --bench limits` (criterion medians, then a p50/p99 table of single Clarabel
//! solves timed one by one).

use controller::limits::qp::{OneStepQp, SolverStatus};
use controller::limits::{Affine, FirstOrderZoh, Limits, Sample, StateBound};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::hint::black_box;
use std::time::Instant;

const SAMPLE_TIME: f64 = 1e-4;

/// The paper's valve: x4' = −ra·x4 + rb·u, u ∈ [−10, 10] V, slew 2 V per sample, spool area
/// bound |x4⁺| ≤ 0.2 cm², along a 2 Hz sweep with commands that often ask for more.
fn valve_cases() -> (Limits<1>, Vec<Sample<1>>) {
    let zoh = FirstOrderZoh::new(50.0, 1.325, SAMPLE_TIME);
    let limits = Limits::new(-10.0, 10.0, Some(2.0), [StateBound { lo: -0.2, hi: 0.2 }]).expect("valid");
    let samples = (0..1024)
        .map(|i| {
            let t = i as f64 * 2.3e-3;
            let x4 = 0.25 * (4.0 * std::f64::consts::PI * t).sin();
            let u_law = 14.0 * (4.0 * std::f64::consts::PI * t + 0.3).sin();
            let u_prev = u_law - 1.5 * (7.0 * t).cos();
            Sample { u_law, u_prev, next: [zoh.next(x4)] }
        })
        .collect();
    (limits, samples)
}

/// Four state bounds, random configuration per case: about half feasible, half infeasible.
fn mixed_cases() -> Vec<(Limits<4>, Sample<4>)> {
    let mut rng = StdRng::seed_from_u64(0xbe4c);
    (0..1024)
        .map(|_| {
            let u_min = rng.random_range(-10.0..5.0);
            let span = 10f64.powf(rng.random_range(-1.0..1.3));
            let u_max = u_min + span;
            let du = span * 10f64.powf(rng.random_range(-2.0..0.0));
            let common = if rng.random_bool(0.5) { Some(rng.random_range(u_min..u_max)) } else { None };
            let mut bounds = [StateBound { lo: 0.0, hi: 0.0 }; 4];
            let mut next = [Affine { c: 0.0, g: 0.0 }; 4];
            for (b, a) in bounds.iter_mut().zip(&mut next) {
                let centre = rng.random_range(-5.0..5.0);
                let width = 10f64.powf(rng.random_range(-2.0..1.0));
                *b = StateBound { lo: centre - width / 2.0, hi: centre + width / 2.0 };
                let g = 10f64.powf(rng.random_range(-4.0..1.0)) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let u_c = common.unwrap_or_else(|| rng.random_range(u_min - span..u_max + span));
                *a = Affine { c: centre - g * u_c, g };
            }
            let u_prev = match common {
                Some(c) => c + rng.random_range(-du..du),
                None => rng.random_range(u_min..u_max),
            };
            let u_law = rng.random_range(u_min - span..u_max + span);
            (Limits::new(u_min, u_max, Some(du), bounds).expect("valid"), Sample { u_law, u_prev, next })
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    // criterion's charts use plotters' sans-serif family: register the embedded font.
    sim::plot::ensure_font().expect("embedded font registers");
    let (valve, valve_samples) = valve_cases();
    let mixed = mixed_cases();
    let infeasible = mixed.iter().filter(|(l, s)| l.project(s).is_infeasible()).count();
    println!("mixed set: {} of {} cases infeasible", infeasible, mixed.len());

    let mut g = c.benchmark_group("limits projection per call");
    g.throughput(criterion::Throughput::Elements(1024));
    g.bench_function("valve, 1 state bound + slew", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for s in &valve_samples {
                acc += black_box(&valve).project(black_box(s)).u;
            }
            acc
        })
    });
    g.bench_function("mixed, 4 state bounds + slew", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for (l, s) in &mixed {
                acc += black_box(l).project(black_box(s)).u;
            }
            acc
        })
    });
    g.finish();

    let mut g = c.benchmark_group("limits Clarabel one-step per solve");
    let mut qp1 = OneStepQp::<1>::new().expect("QP builds");
    let mut qp4 = OneStepQp::<4>::new().expect("QP builds");
    g.bench_function("valve, 1 state bound + slew", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % valve_samples.len();
            qp1.solve(&valve, black_box(&valve_samples[i])).expect("solves").u
        })
    });
    g.bench_function("mixed, 4 state bounds + slew", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % mixed.len();
            let (l, s) = &mixed[i];
            qp4.solve(l, black_box(s)).expect("solves").u
        })
    });
    g.finish();

    // Tail latency: criterion reports means/medians of batches; time single solves here.
    let quantiles = |name: &str, mut t: Vec<f64>, not_solved: usize| {
        t.sort_by(f64::total_cmp);
        let q = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize] * 1e6;
        println!(
            "Clarabel one-step, {name}: {} single solves: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs \
             ({:.0} % / {:.0} % of the {:.0} µs sample at p50 / p99); not Solved: {not_solved}",
            t.len(),
            q(0.5),
            q(0.99),
            q(1.0),
            q(0.5) / (SAMPLE_TIME * 1e6) * 100.0,
            q(0.99) / (SAMPLE_TIME * 1e6) * 100.0,
            SAMPLE_TIME * 1e6
        );
    };
    let rounds = 10;
    let (mut t1, mut bad1) = (Vec::new(), 0);
    for _ in 0..rounds {
        for s in &valve_samples {
            let start = Instant::now();
            let r = qp1.solve(&valve, black_box(s)).expect("solves");
            t1.push(start.elapsed().as_secs_f64());
            bad1 += (r.status != SolverStatus::Solved) as usize;
        }
    }
    quantiles("valve, 1 state bound", t1, bad1);
    let (mut t4, mut bad4) = (Vec::new(), 0);
    for _ in 0..rounds {
        for (l, s) in &mixed {
            let start = Instant::now();
            let r = qp4.solve(l, black_box(s)).expect("solves");
            t4.push(start.elapsed().as_secs_f64());
            bad4 += (r.status != SolverStatus::Solved) as usize;
        }
    }
    quantiles("mixed, 4 state bounds", t4, bad4);
    // The projection timed the same way is dominated by the clock itself; time batches instead.
    let mut tp = Vec::new();
    for _ in 0..2000 {
        let start = Instant::now();
        let mut acc = 0.0;
        for (l, s) in &mixed {
            acc += black_box(l).project(black_box(s)).u;
        }
        black_box(acc);
        tp.push(start.elapsed().as_secs_f64() / mixed.len() as f64);
    }
    tp.sort_by(f64::total_cmp);
    println!(
        "projection, mixed, 4 state bounds: per call p50 {:.1} ns, p99 {:.1} ns (batch of {} calls / batch size)",
        tp[tp.len() / 2] * 1e9,
        tp[(tp.len() - 1) * 99 / 100] * 1e9,
        mixed.len()
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
