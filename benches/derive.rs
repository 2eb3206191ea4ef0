//! Derivation time (`codegen::Derived::from_source`: parse, both sweeps, schedules, regression,
//! Jacobians, Lyapunov monitor) of the paper model and of the issue-11 chains of order n = 4…12,
//! nonlinear in every equation (`codegen/examples/chain.rs`), with the growth factor per order;
//! and derivation + emission of the paper model (`codegen::generate_source`, the build script's
//! whole job).
//!
//! `cargo bench --bench derive` (all of it, about two minutes); `cargo bench --bench derive --
//! paper` for the paper model alone. The chains use 10 samples: n = 12 takes about half a
//! second a derivation.

use criterion::{BenchmarkId, Criterion};
use std::hint::black_box;
use std::time::{Duration, Instant};

#[allow(dead_code)]
#[path = "../codegen/examples/chain.rs"]
mod chain;

const MODEL: &str = include_str!("../controller/models/ehs.model");
const ORDERS: std::ops::RangeInclusive<usize> = 4..=12;

fn derive(label: &str, src: &str) -> codegen::Derived {
    codegen::Derived::from_source(label, src).expect("model derives")
}

/// Mean time of one derivation, over at least `min` of wall time (for the growth factors).
fn mean_time(label: &str, src: &str, min: Duration) -> f64 {
    let start = Instant::now();
    let mut runs = 0u32;
    while runs < 3 || start.elapsed() < min {
        black_box(derive(label, black_box(src)));
        runs += 1;
    }
    start.elapsed().as_secs_f64() / f64::from(runs)
}

fn main() {
    // No plots: the report is the numbers (and plotters finds no font in some sandboxes).
    let mut c = Criterion::default().configure_from_args().without_plots();
    c.bench_function("derive paper model", |b| b.iter(|| derive("ehs.model", black_box(MODEL))));
    c.bench_function("derive + emit paper model", |b| {
        b.iter(|| codegen::generate_source("ehs.model", black_box(MODEL)).expect("generates"))
    });
    let models: Vec<(usize, String)> = ORDERS.map(|n| (n, chain::chain_model(n))).collect();
    {
        let mut g = c.benchmark_group("derive chain");
        g.sample_size(10);
        for (n, src) in &models {
            g.bench_with_input(BenchmarkId::from_parameter(n), src, |b, src| {
                b.iter(|| derive("chain.model", black_box(src)))
            });
        }
        g.finish();
    }
    c.final_summary();
    // The growth table only when the chains ran (not for `-- paper`).
    if std::env::args().skip(1).any(|a| !a.starts_with('-') && !"derive chain".contains(a.as_str())) {
        return;
    }
    // Growth per order, from a plain mean (criterion's estimates are in its report).
    let mut prev: Option<f64> = None;
    for (n, src) in &models {
        let t = mean_time("chain.model", src, Duration::from_millis(300));
        match prev {
            Some(p) => println!("chain n = {n}: {:.3} ms, ×{:.2} per order", t * 1e3, t / p),
            None => println!("chain n = {n}: {:.3} ms", t * 1e3),
        }
        prev = Some(t);
    }
}
