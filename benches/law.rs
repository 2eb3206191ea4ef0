//! Law timing: the compiled generated law vs the hand-written reference vs the generator's
//! interpreter, on the same points; and derivation + emission of the paper model.
//! Run: `cargo bench --bench law`.

use controller::models::ehs as generated;
use controller::{Gains, Known, Params, Reference, State, Vector};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn points() -> Vec<Point> {
    (0..64)
        .map(|i| {
            let t = i as f64 * 0.013;
            let w = 4.0 * std::f64::consts::PI;
            let a = 2.0 * std::f64::consts::PI;
            let (s, c) = (w * t).sin_cos();
            // The paper's numbers in the published model's frozen types, carried over by name.
            use controller::models::published as p;
            (
                p::State { x1: a * s + 0.01, x2: a * w * c - 0.2, x3: 20.0 * s, x4: 0.05 * c }.to(),
                p::Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 }.to(),
                p::Known { ra: 50.0, rb: 1.325, Ps: 70.0, a: 1e4 }.to(),
                p::Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 }.to(),
                p::Reference {
                    r0: a * s,
                    r1: a * w * c,
                    r2: -a * w * w * s,
                    r3: -a * w.powi(3) * c,
                    r4: a * w.powi(4) * s,
                }
                .to(),
            )
        })
        .collect()
}

const MODEL: &str = include_str!("../controller/models/ehs.model");

/// The paper's law with the sweep the generator rejected (root `build.rs`): its own plain
/// structs (no traits), converted from the controller's field by field in the model's order.
#[allow(dead_code, clippy::all)]
mod forward {
    include!(concat!(env!("OUT_DIR"), "/ehs_forward.rs"));
}

type Point = (State, Params, Known, Gains, Reference);

/// Σ law(state, point) over the points, the state passed through `black_box`.
#[inline(always)]
fn over(pts: &[Point], law: impl Fn(State, &Point) -> f64) -> f64 {
    let mut acc = 0.0;
    for p in pts {
        acc += law(black_box(p.0), p);
    }
    acc
}

fn bench(c: &mut Criterion) {
    // criterion's charts use plotters' sans-serif family: register the embedded font.
    sim::plot::ensure_font().expect("embedded font registers");
    let pts = points();
    let mut g = c.benchmark_group("law per evaluation");
    g.throughput(criterion::Throughput::Elements(pts.len() as u64));
    // Each variant sums u over the points; the state goes through black_box.
    g.bench_function("generated (raw)", |b| {
        b.iter(|| over(&pts, |x, (_, th, k, gn, r)| generated::law(x, *th, *k, *gn, *r).u))
    });
    g.bench_function("generated, forward-mode sweep (not chosen)", |b| {
        b.iter(|| {
            over(&pts, |x, (_, th, k, gn, r)| {
                forward::law(
                    forward::State::from_array(x.to_array()),
                    forward::Params::from_array(th.to_array()),
                    forward::Known::from_array(k.to_array()),
                    forward::Gains::from_array(gn.to_array()),
                    forward::Reference::from_array(r.to_array()),
                )
                .u
            })
        })
    });
    g.bench_function("generated no_std (law-core, libm)", |b| {
        b.iter(|| {
            over(&pts, |x, (_, th, k, gn, r)| {
                law_core::law(
                    law_core::State::from_array(x.to_array()),
                    law_core::Params::from_array(th.to_array()),
                    law_core::Known::from_array(k.to_array()),
                    law_core::Gains::from_array(gn.to_array()),
                    law_core::Reference::from_array(r.to_array()),
                )
                .u
            })
        })
    });
    g.bench_function("generated (checked API)", |b| {
        b.iter(|| over(&pts, |x, (_, th, k, gn, r)| controller::evaluate::<controller::Ehs>(&x, th, k, gn, r).out.u))
    });
    // The reference is written for the published model's own types: the same points, converted
    // by name once, outside the timing.
    use controller::models::published as p;
    let ref_pts: Vec<(p::State, p::Params, p::Known, p::Gains, p::Reference)> =
        pts.iter().map(|q| (q.0.to(), q.1.to(), q.2.to(), q.3.to(), q.4.to())).collect();
    g.bench_function("hand-written reference", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for q in &ref_pts {
                acc += controller::reference::law(&black_box(q.0), &q.1, &q.2, &q.3, &q.4).u;
            }
            acc
        })
    });
    let d = codegen::Derived::from_source("ehs.model", MODEL).expect("paper model derives");
    let outs = codegen::law_outputs(&d.law);
    let last = outs.iter().map(|o| o.1).max().expect("outputs");
    let syms: Vec<Vec<f64>> = pts
        .iter()
        .map(|(x, th, k, gn, r)| {
            // The arena's symbols by name (the input u is 0 for the law).
            let mut v = vec![0.0; d.arena.symbols().len()];
            fn put<V: Vector>(d: &codegen::Derived, v: &mut [f64], x: &V) {
                for (i, name) in V::NAMES.iter().enumerate() {
                    v[d.arena.symbol_index(name).expect("symbol")] = x.get(i);
                }
            }
            put(&d, &mut v, x);
            put(&d, &mut v, th);
            put(&d, &mut v, k);
            put(&d, &mut v, gn);
            put(&d, &mut v, r);
            v
        })
        .collect();
    g.bench_function("interpreter (arena)", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for s in &syms {
                acc += d.arena.eval_all(last, black_box(s))[d.law.u.index()];
            }
            acc
        })
    });
    g.finish();
    c.bench_function("derive + emit paper model", |b| {
        b.iter(|| codegen::generate_source("ehs.model", black_box(MODEL)).expect("generates"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
