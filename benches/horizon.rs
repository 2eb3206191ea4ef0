//! Horizon filter timing (`controller::limits::horizon`): one sample = the Clarabel data updates
//! plus one solve, the solver built once and reused, for the paper's valve at N = 1, 3, 5, 10,
//! against the 0.1 ms control sample (target from the issue: N = 5 p99 ≤ 100 µs).
//!
//! The valve (n = 4: x1 angle, x2 speed, x3 load pressure, x4 spool area), linearised by central
//! differences of the generated plant and discretised exactly (`discretise`) at operating points
//! along a demanding sine reference (see `problems`): boxes x3 ∈ [±60 bar], x4 ∈ [±0.265 cm²],
//! u ∈ [−10, 10] V, slew 2 V per sample.
//! Run: `cargo bench --bench horizon` (criterion medians, then p50/p99 tables of single solves
//! timed one by one: per horizon, and for N = 5 per Clarabel setting tried).

use controller::limits::horizon::{Discrete, HorizonFilter, HorizonInput, HorizonSettings, HorizonStatus, discretise};
use controller::limits::{Limits, StateBound};
use controller::{Ehs, Known, Model, Params, State, Vector};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use std::hint::black_box;
use std::time::Instant;

const SAMPLE_TIME: f64 = 1e-4;
const PROBLEMS: usize = 2048;

fn params() -> (Params, Known) {
    // The bench's numbers in the published model's frozen types, carried over by name.
    use controller::models::published as p;
    (
        p::Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 }.to(),
        p::Known { ra: 50.0, rb: 1.325, Ps: 70.0, a: 1e4 }.to(),
    )
}

/// ∂f/∂x, ∂f/∂u and f at (x, u) by central differences of the generated plant (any model).
fn linearise<M: Model>(
    x: &M::State,
    th: &M::Params,
    k: &M::Known,
    u: f64,
) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
    let n = <M::State as Vector>::N;
    let f = |x: &M::State, u: f64| DVector::from_fn(n, |i, _| M::plant(*x, *th, *k, u).get(i));
    let mut j = DMatrix::zeros(n, n);
    for c in 0..n {
        let step = 1e-6 * x.get(c).abs().max(1e-3);
        let (mut xp, mut xm) = (*x, *x);
        xp.set(c, x.get(c) + step);
        xm.set(c, x.get(c) - step);
        j.set_column(c, &((f(&xp, u) - f(&xm, u)) / (2.0 * step)));
    }
    let du = 1e-6 * u.abs().max(1.0);
    let b = (f(x, u + du) - f(x, u - du)) / (2.0 * du);
    (j, b, f(x, u))
}

struct Problem {
    x: [f64; 4],
    model: Discrete,
    u_law: f64,
    u_prev: f64,
}

/// Slightly varying problems: operating points along the paper's 2 Hz sine reference, scaled so
/// the load pressure peaks near its ±60 bar box (states from the chain's flat outputs: x3 from
/// x2' = wa x3 − wb x2 − wc, x4 from x3' = pa x4 g − pb x3 − pc x2), linearised about the previous
/// command; the law adds an aggressive feedback part (up to ±12 V) and steps of up to 3.5 V, so
/// the input range and the slew bind often, the pressure box near the peaks.
fn problems() -> Vec<Problem> {
    let (th, k) = params();
    let (amp, w) = (1.85 * 2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    let state_at = |t: f64| {
        let (s, c) = (w * t).sin_cos();
        let (x1, x2, a2, a3) = (amp * s, amp * w * c, -amp * w * w * s, -amp * w.powi(3) * c);
        let x3 = (a2 + th.wb * x2 + th.wc) / th.wa;
        let x3d = (a3 + th.wb * a2) / th.wa;
        let mut x4 = 0.0;
        for _ in 0..20 {
            let g = (k.Ps - x3 * (k.a * x4 / 2.0).tanh()).max(1.0).sqrt();
            x4 = (x3d + th.pb * x3 + th.pc * x2) / (th.pa * g);
        }
        State { x1, x2, x3, x4 }
    };
    (0..PROBLEMS)
        .map(|i| {
            let t = i as f64 * 0.5 / PROBLEMS as f64 * 1.37; // spread over ~0.7 s, off the sample grid
            let x = state_at(t);
            let x4_next = state_at(t + SAMPLE_TIME).x4;
            let u_ff = ((x4_next - x.x4) / SAMPLE_TIME + k.ra * x.x4) / k.rb;
            let u_law = u_ff + 12.0 * (3.7 * w * t + 0.3).sin();
            let u_prev = (u_law - 3.5 * (11.0 * w * t).cos()).clamp(-10.0, 10.0);
            let (j, b, f0) = linearise::<Ehs>(&x, &th, &k, u_prev);
            let x0 = DVector::from_fn(4, |i, _| x.get(i));
            let model = discretise(&j, &b, &f0, &x0, u_prev, SAMPLE_TIME).expect("valve discretises");
            Problem { x: [x.x1, x.x2, x.x3, x.x4], model, u_law, u_prev }
        })
        .collect()
}

fn filter(settings: HorizonSettings) -> HorizonFilter<2> {
    let limits =
        Limits::new(-10.0, 10.0, Some(2.0), [StateBound { lo: -0.265, hi: 0.265 }, StateBound { lo: -60.0, hi: 60.0 }])
            .expect("valid limits");
    let x4 = State::index_of("x4").expect("x4");
    let x3 = State::index_of("x3").expect("x3");
    HorizonFilter::new(4, limits, [x4, x3], settings).expect("filter builds")
}

#[inline(always)]
fn solve(f: &mut HorizonFilter<2>, p: &Problem) -> HorizonStatus<2> {
    f.solve(&HorizonInput { x: &p.x, model: &p.model, u_law: std::slice::from_ref(&p.u_law), u_prev: p.u_prev })
}

struct Stats {
    p50: f64,
    p99: f64,
    max: f64,
    /// Over the solves that called Clarabel.
    c50: f64,
    c99: f64,
    clarabel: usize,
    fallbacks: usize,
    mean_iter: f64,
    max_iter: u32,
    violated: usize,
}

/// Each problem solved `rounds` times, one by one, each timed.
fn timed(f: &mut HorizonFilter<2>, probs: &[Problem], rounds: usize) -> Stats {
    let mut t = Vec::with_capacity(probs.len() * rounds);
    let mut tc = Vec::with_capacity(probs.len() * rounds);
    let (mut clarabel, mut fallbacks, mut iters, mut max_iter, mut violated) = (0, 0, 0u64, 0, 0);
    for _ in 0..rounds {
        for p in probs {
            let start = Instant::now();
            let s = solve(f, black_box(p));
            let dt = start.elapsed().as_secs_f64();
            t.push(dt);
            match s {
                HorizonStatus::Solved(s) => {
                    if s.iterations > 0 {
                        tc.push(dt);
                    }
                    clarabel += (s.iterations > 0) as usize;
                    iters += s.iterations as u64;
                    max_iter = max_iter.max(s.iterations);
                    violated += !s.violated.is_empty() as usize;
                }
                HorizonStatus::Fallback { .. } => fallbacks += 1,
            }
        }
    }
    t.sort_by(f64::total_cmp);
    tc.sort_by(f64::total_cmp);
    let q =
        |t: &[f64], p: f64| if t.is_empty() { f64::NAN } else { t[((t.len() - 1) as f64 * p).round() as usize] * 1e6 };
    Stats {
        p50: q(&t, 0.5),
        p99: q(&t, 0.99),
        max: q(&t, 1.0),
        c50: q(&tc, 0.5),
        c99: q(&tc, 0.99),
        clarabel,
        fallbacks,
        mean_iter: iters as f64 / clarabel.max(1) as f64,
        max_iter,
        violated,
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn bench(c: &mut Criterion) {
    sim::plot::ensure_font().expect("embedded font registers");
    let probs = problems();

    let mut g = c.benchmark_group("horizon filter per sample (valve, 2 boxes + slew)");
    for nh in [1, 3, 5, 10] {
        let mut f = filter(HorizonSettings { horizon: nh, ..HorizonSettings::default() });
        g.bench_function(format!("N = {nh}"), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % probs.len();
                solve(&mut f, black_box(&probs[i])).u0()
            })
        });
    }
    g.finish();

    // Tail latency: single solves timed one by one (criterion reports batch statistics).
    let rounds = 2;
    println!("\nload average before the tables: {}", loadavg());
    println!(
        "horizon filter, valve, default settings, {} single solves per N (all samples; then only \
         those that called Clarabel — the others were the law's plan, allowed as it is):",
        probs.len() * rounds
    );
    for nh in [1, 3, 5, 10] {
        let mut f = filter(HorizonSettings { horizon: nh, ..HorizonSettings::default() });
        let all = timed(&mut f, &probs, rounds);
        println!(
            "  N = {nh:2}: all p50 {:6.1} µs  p99 {:6.1} µs  max {:7.1} µs | Clarabel p50 {:6.1} µs  p99 {:6.1} µs, \
             called in {} of {}, mean iterations {:.1}, max {}, fallbacks {}, a limit reported violated {}",
            all.p50,
            all.p99,
            all.max,
            all.c50,
            all.c99,
            all.clarabel,
            probs.len() * rounds,
            all.mean_iter,
            all.max_iter,
            all.fallbacks,
            all.violated
        );
    }

    // N = 5: the settings tried.
    let base = HorizonSettings { horizon: 5, ..HorizonSettings::default() };
    let tol = |t: f64, s: HorizonSettings| HorizonSettings { tol_gap_abs: t, tol_gap_rel: t, tol_feas: t, ..s };
    let variants: Vec<(&str, HorizonSettings)> = vec![
        ("default: tol 1e-8, equilibration off, refinement off", base.clone()),
        (
            "Clarabel's own: equilibration on, refinement on",
            HorizonSettings { equilibrate: true, iterative_refinement: true, ..base.clone() },
        ),
        ("equilibration on", HorizonSettings { equilibrate: true, ..base.clone() }),
        ("refinement on", HorizonSettings { iterative_refinement: true, ..base.clone() }),
        (
            "qp.rs: tol 1e-12, static reg 1e-12, eq. + refinement on",
            HorizonSettings {
                static_regularization: 1e-12,
                equilibrate: true,
                iterative_refinement: true,
                ..tol(1e-12, base.clone())
            },
        ),
        ("tol 1e-6", tol(1e-6, base.clone())),
        ("tol 1e-5", tol(1e-5, base.clone())),
        ("tol 1e-6, static reg 1e-7", HorizonSettings { static_regularization: 1e-7, ..tol(1e-6, base.clone()) }),
        ("max_iter 12", HorizonSettings { max_iter: 12, ..base.clone() }),
        ("time_limit 80 µs", HorizonSettings { time_limit: 80e-6, ..base.clone() }),
        ("tol 1e-6, time_limit 80 µs", HorizonSettings { time_limit: 80e-6, ..tol(1e-6, base.clone()) }),
        ("move weight r = 0.01 (the law's plan never taken as is)", HorizonSettings { r: 0.01, ..base.clone() }),
    ];
    println!(
        "\nN = 5, settings tried ({} single solves each; direct solver: QDLDL, the only one in \
         clarabel's default features; load average {}):",
        probs.len() * rounds,
        loadavg()
    );
    for (name, s) in variants {
        let mut f = filter(s);
        let st = timed(&mut f, &probs, rounds);
        println!(
            "  {name:58} p50 {:6.1} µs  p99 {:6.1} µs  max {:7.1} µs  (Clarabel p50 {:6.1} p99 {:6.1})  \
             mean iterations {:4.1} (max {:2})  fallbacks {:4}  violated {}",
            st.p50, st.p99, st.max, st.c50, st.c99, st.mean_iter, st.max_iter, st.fallbacks, st.violated
        );
    }
    println!("load average after: {}", loadavg());
}

criterion_group!(benches, bench);
criterion_main!(benches);
