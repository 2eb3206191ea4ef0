//! The closed-form projection (`Limits::project`) against Clarabel (`limits::qp::OneStepQp`) on
//! random and boundary cases, feasible and infeasible, with four state bounds.
//!
//! Tolerance: per case, `|u_proj − u_qp| ≤ QpSolution::error_bound`, the bound that Clarabel's
//! termination criteria (tol_gap_abs = tol_gap_rel = tol_feas = 1e-12) imply for the exact
//! minimiser u* of the QP, plus 8 ulps of R for the QP's shift u = t + v (derivation in
//! `controller/src/limits/qp.rs`). The projection is the exact minimiser of the same data (it
//! returns the target or an interval end computed with the same roundings as the QP's right-hand
//! sides), so no further allowance is needed. Every solve must end `Solved`.
//! Run: `cargo test -p controller --test limits -- --nocapture` prints the counts;
//! `LIMITS_SEED=n` draws another random set.

use controller::limits::qp::{OneStepQp, SolverStatus};
use controller::limits::{Affine, Limit, LimitSet, Limits, Projection, Sample, StateBound};
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

const N: usize = 4;
const RANDOM_CASES: usize = 12_000;

// ---- allocation counter (per thread, so parallel tests do not disturb it) ----
struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn dist(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo - x
    } else if x > hi {
        x - hi
    } else {
        0.0
    }
}

#[derive(Clone, Copy)]
struct Case {
    limits: Limits<N>,
    sample: Sample<N>,
}

fn log_uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    10f64.powf(rng.random_range(lo..hi))
}

fn random_case(rng: &mut StdRng) -> Case {
    let u_min = rng.random_range(-10.0..5.0);
    let span = log_uniform(rng, -1.0, 1.3);
    let u_max = u_min + span;
    let du_max = if rng.random_bool(0.3) { None } else { Some(span * log_uniform(rng, -2.0, 0.0)) };
    let mut bounds = [StateBound { lo: 0.0, hi: 0.0 }; N];
    for b in &mut bounds {
        let centre = rng.random_range(-5.0..5.0);
        let width = if rng.random_bool(0.1) { 0.0 } else { log_uniform(rng, -2.0, 1.0) };
        *b = StateBound { lo: centre - width / 2.0, hi: centre + width / 2.0 };
        match rng.random_range(0..10) {
            0 => b.lo = f64::NEG_INFINITY,
            1 => b.hi = f64::INFINITY,
            _ => {}
        }
    }
    let limits = Limits::new(u_min, u_max, du_max, bounds).expect("valid random limits");

    // Half the cases centre every limit's u-interval on one point of the range (mostly feasible),
    // half scatter them (mostly infeasible).
    let common = if rng.random_bool(0.5) { Some(rng.random_range(u_min..u_max)) } else { None };
    let u_prev = match rng.random_range(0..10) {
        _ if common.is_some() && rng.random_bool(0.7) => {
            common.unwrap() + rng.random_range(-1.0..1.0) * du_max.unwrap_or(span)
        }
        0 => f64::NAN,
        1 => u_min,
        2 => u_max,
        3 => rng.random_range(u_max + span..u_max + 3.0 * span),
        _ => rng.random_range(u_min - 0.2 * span..u_max + 0.2 * span),
    };
    let mut next = [Affine { c: 0.0, g: 0.0 }; N];
    for (a, b) in next.iter_mut().zip(&bounds) {
        let g = match rng.random_range(0..20) {
            0 => 0.0,
            1 => log_uniform(rng, -12.0, -9.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            _ => log_uniform(rng, -4.0, 1.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
        };
        // Put the allowed u-interval's centre (or edge, one-sided) near the input range.
        let u_centre = common.unwrap_or_else(|| rng.random_range(u_min - span..u_max + span));
        let x_ref = match (b.lo.is_finite(), b.hi.is_finite()) {
            (true, true) => 0.5 * (b.lo + b.hi),
            (true, false) => b.lo,
            _ => b.hi,
        };
        *a = Affine { c: x_ref - g * u_centre, g };
        if rng.random_range(0..200) == 0 {
            a.c = f64::NAN;
        }
    }
    // u_law: mostly around the range, sometimes exactly on an interval end, sometimes absurd.
    let mut ends = vec![u_min, u_max];
    if let (Some(du), true) = (du_max, u_prev.is_finite()) {
        ends.extend([u_prev - du, u_prev + du]);
    }
    for (a, b) in next.iter().zip(&bounds) {
        if a.g != 0.0 && a.c.is_finite() {
            ends.extend([(b.lo - a.c) / a.g, (b.hi - a.c) / a.g].into_iter().filter(|e| e.is_finite()));
        }
    }
    let u_law = match rng.random_range(0..20) {
        0..=1 => ends[rng.random_range(0..ends.len())],
        2 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.random_range(0..3)],
        3 => rng.random_range(-1e3..1e3) * span,
        _ => rng.random_range(u_min - span..u_max + span),
    };
    Case { limits, sample: Sample { u_law, u_prev, next } }
}

/// Hand-picked edges: u_law on a bound, zero-width intervals, g ≈ 0 (incl. subnormal), g < 0,
/// slew disjoint from the range, everything at once.
fn boundary_cases() -> Vec<Case> {
    let sb = |lo, hi| StateBound { lo, hi };
    let free = sb(f64::NEG_INFINITY, f64::INFINITY);
    let aff = |c, g| Affine { c, g };
    let none = aff(0.0, 1.0);
    let mut out = Vec::new();
    let mut push = |limits: Limits<N>, u_law: f64, u_prev: f64, next: [Affine; N]| {
        out.push(Case { limits, sample: Sample { u_law, u_prev, next } })
    };
    let plain = Limits::new(-10.0, 10.0, Some(1.0), [free; N]).unwrap();
    for u_law in [-10.0, 10.0, 2.0, 4.0, 3.0, -11.0, 11.0, f64::NAN] {
        push(plain, u_law, 3.0, [none; N]); // slew [2, 4]; u_law on every end
        push(plain, u_law, 10.5, [none; N]); // slew [9.5, 11.5] leaves [9.5, 10]
        push(plain, u_law, 12.0, [none; N]); // slew disjoint from the range
        push(plain, u_law, -10.0, [none; N]);
    }
    // Zero-width state interval: x⁺ = 1 exactly ⇔ u = (1 − c)/g.
    let pin = Limits::new(-10.0, 10.0, Some(2.0), [sb(1.0, 1.0), free, free, free]).unwrap();
    for (c, g) in [(0.0, 0.5), (0.0, -0.5), (3.0, 0.5), (30.0, 0.5), (-30.0, -0.5), (1.0, 1e-300)] {
        for u_law in [-3.0, 0.0, 2.0, 5.0, f64::INFINITY] {
            push(pin, u_law, 1.0, [aff(c, g), none, none, none]);
        }
    }
    // g ≈ 0: tiny, subnormal, both signs, c inside and outside [lo, hi]; and g exactly 0.
    let box1 = Limits::new(-1.0, 2.0, None, [sb(0.0, 1.0); N]).unwrap();
    for g in [1e-14, -1e-14, 1e-300, -1e-300, 5e-324, -5e-324, 0.0] {
        for c in [0.5, 1.5, -0.5, 1.0, 0.0] {
            for u_law in [0.0, 1.5, -3.0] {
                push(box1, u_law, f64::NAN, [aff(c, g), aff(0.5, 0.3), aff(0.5, -0.3), aff(c, -g)]);
            }
        }
    }
    // g < 0, the valve: x4⁺ = φ·x4 + γ·u with γ from a negative input gain; conflicting bounds.
    let d = controller::limits::FirstOrderZoh::new(50.0, -1.325, 1e-4);
    let valve = Limits::new(-10.0, 10.0, Some(0.5), [sb(-0.2, 0.2), sb(-0.26, 0.26), sb(0.0, 0.1), free]).unwrap();
    for x4 in [-0.3, -0.2, 0.0, 0.2, 0.2005, 0.3] {
        for u_law in [-10.0, -0.35, 0.0, 0.35, 10.0] {
            let a = d.next(x4);
            push(valve, u_law, 0.0, [a, a, a, none]);
            push(valve, u_law, f64::NAN, [a, a, aff(a.c - 0.2, a.g), none]);
        }
    }
    // Non-finite per-sample data.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        push(box1, 0.5, bad, [aff(bad, 1.0), aff(0.5, bad), aff(2.0, 0.3), none]);
        push(box1, bad, bad, [aff(bad, bad), aff(0.5, 0.3), aff(2.0, -0.3), none]);
    }
    out
}

struct Tally {
    cases: usize,
    feasible: usize,
    infeasible: usize,
    infeasible_slew: usize,
    infeasible_state: usize,
    law_not_finite: usize,
    skipped: usize,
    active: [usize; 2 + N],
    unconstrained: usize,
    diffs: Vec<f64>,
    worst: String,
    max_ratio: f64,
    max_bound: f64,
    max_iter: u32,
}

fn check(qp: &mut OneStepQp<N>, case: &Case, tally: &mut Tally) {
    let (l, s) = (&case.limits, &case.sample);
    let p: Projection<N> = l.project(s);
    let ctx = || format!("limits {l:?}\nsample {s:?}\nprojection {p:?}");

    // Independent of the QP: range, excess amounts, violated ⇔ excess.
    assert!(p.u.is_finite() && p.u >= l.u_min() && p.u <= l.u_max(), "{}", ctx());
    assert!(!p.violated.contains(Limit::InputRange), "{}", ctx());
    if let (Some(du), true) = (l.du_max(), s.u_prev.is_finite()) {
        assert_eq!(p.slew_excess, dist(p.u, s.u_prev - du, s.u_prev + du), "{}", ctx());
        assert_eq!(p.violated.contains(Limit::Slew), p.slew_excess > 0.0, "{}", ctx());
    } else {
        assert_eq!(p.slew_excess, 0.0);
    }
    for (k, (b, a)) in l.state_bounds().iter().zip(&s.next).enumerate() {
        if !(a.c.is_finite() && a.g.is_finite()) {
            assert!(p.skipped.contains(Limit::State(k)), "{}", ctx());
            continue;
        }
        // Rounding allowance of the rule (4 ulps of the terms); beyond it the excess is exact.
        let x = a.c + a.g * p.u;
        let e = dist(x, b.lo, b.hi);
        let side = if x < b.lo { b.lo } else { b.hi };
        let tol = 4.0 * f64::EPSILON * (a.c.abs() + (a.g * p.u).abs() + side.abs());
        assert_eq!(p.violated.contains(Limit::State(k)), e > tol, "state {k}: excess {e:e}\n{}", ctx());
        assert_eq!(p.state_excess[k], if e > tol { e } else { 0.0 }, "state {k}\n{}", ctx());
    }

    // The rule's u is always exactly one of finitely many points: the target or an end of some
    // limit's interval. Exact, so it catches offsets far below the Clarabel bound.
    let mut candidates = vec![p.target, l.u_min(), l.u_max()];
    if let (Some(du), true) = (l.du_max(), s.u_prev.is_finite()) {
        candidates.extend([s.u_prev - du, s.u_prev + du]);
    }
    for (b, a) in l.state_bounds().iter().zip(&s.next) {
        candidates.extend([(b.lo - a.c) / a.g, (b.hi - a.c) / a.g]);
    }
    assert!(candidates.contains(&p.u), "u is not a target or interval end\n{}", ctx());

    // Against Clarabel.
    let q = qp.solve(l, s).expect("QP updates are accepted");
    assert_eq!(q.status, SolverStatus::Solved, "{}\nqp {q:?}", ctx());
    let diff = (p.u - q.u).abs();
    assert!(diff <= q.error_bound, "|u_proj − u_qp| = {diff:e} > bound {:e}\n{}\nqp {q:?}", q.error_bound, ctx());

    tally.cases += 1;
    if p.is_infeasible() {
        tally.infeasible += 1;
        tally.infeasible_slew += p.violated.contains(Limit::Slew) as usize;
        tally.infeasible_state += (p.violated.len() > p.violated.contains(Limit::Slew) as usize) as usize;
    } else {
        tally.feasible += 1;
    }
    tally.law_not_finite += !p.law_finite as usize;
    tally.skipped += !p.skipped.is_empty() as usize;
    tally.unconstrained += p.active.is_empty() as usize;
    for (i, l) in [Limit::InputRange, Limit::Slew].into_iter().chain((0..N).map(Limit::State)).enumerate() {
        tally.active[i] += p.active.contains(l) as usize;
    }
    if tally.diffs.iter().all(|&d| d < diff) {
        tally.worst = format!("{}\nqp {q:?}", ctx());
    }
    tally.diffs.push(diff);
    tally.max_ratio = tally.max_ratio.max(diff / q.error_bound);
    tally.max_bound = tally.max_bound.max(q.error_bound);
    tally.max_iter = tally.max_iter.max(q.iterations);
}

#[test]
fn projection_matches_clarabel() {
    let seed = std::env::var("LIMITS_SEED").map(|s| s.parse().unwrap()).unwrap_or(0x11_3175);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut qp = OneStepQp::<N>::new().expect("QP builds");
    let mut tally = Tally {
        cases: 0,
        feasible: 0,
        infeasible: 0,
        infeasible_slew: 0,
        infeasible_state: 0,
        law_not_finite: 0,
        skipped: 0,
        active: [0; 2 + N],
        unconstrained: 0,
        diffs: Vec::new(),
        worst: String::new(),
        max_ratio: 0.0,
        max_bound: 0.0,
        max_iter: 0,
    };
    let edges = boundary_cases();
    for case in &edges {
        check(&mut qp, case, &mut tally);
    }
    for _ in 0..RANDOM_CASES {
        let case = random_case(&mut rng);
        check(&mut qp, &case, &mut tally);
    }
    let t = &tally;
    println!(
        "{} cases ({} boundary + {RANDOM_CASES} random): {} feasible, {} infeasible \
         (slew violated in {}, a state bound in {}); u_law not finite {}, something skipped {}, \
         nothing active {}; active counts [input, slew, s0..s3] = {:?}",
        t.cases,
        edges.len(),
        t.feasible,
        t.infeasible,
        t.infeasible_slew,
        t.infeasible_state,
        t.law_not_finite,
        t.skipped,
        t.unconstrained,
        t.active
    );
    let mut d = t.diffs.clone();
    d.sort_by(f64::total_cmp);
    let pct = |p: f64| d[((d.len() - 1) as f64 * p) as usize];
    println!(
        "|u_proj − u_qp|: median {:.1e}, p99 {:.1e}, max {:.1e}; max ratio to the per-case bound {:.1e}; \
         largest bound {:.1e}; max Clarabel iterations {}",
        pct(0.5),
        pct(0.99),
        pct(1.0),
        t.max_ratio,
        t.max_bound,
        t.max_iter
    );
    println!("largest difference at:\n{}", t.worst);
    // The mix must exercise both sides and every limit.
    assert!(t.cases >= 10_000);
    assert!(t.feasible >= 2_000 && t.infeasible >= 2_000, "feasible {} infeasible {}", t.feasible, t.infeasible);
    assert!(t.infeasible_slew >= 200 && t.infeasible_state >= 1_000);
    assert!(t.active.iter().all(|&n| n >= 200), "{:?}", t.active);
}

#[test]
fn projection_does_not_allocate() {
    let mut rng = StdRng::seed_from_u64(7);
    let cases: Vec<Case> = (0..2_000).map(|_| random_case(&mut rng)).collect();
    let before = ALLOCS.with(|c| c.get());
    let mut acc = 0.0;
    for c in &cases {
        let p = std::hint::black_box(&c.limits).project(std::hint::black_box(&c.sample));
        acc += p.u + p.state_excess[0] + p.active.len() as f64;
    }
    let after = ALLOCS.with(|c| c.get());
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "project() allocated");
}

#[test]
fn active_set_reports_the_holding_limits() {
    // x⁺ = u (g = 1) must be in [0, 1]; slew ±0.5 around 0.8 → [0.3, 1.0] ∩ [0, 1] = [0.3, 1].
    let l = Limits::new(-1.0, 1.0, Some(0.5), [StateBound { lo: 0.0, hi: 1.0 }; N]).unwrap();
    let one = Affine { c: 0.0, g: 1.0 };
    let p = l.project(&Sample { u_law: 2.0, u_prev: 0.8, next: [one; N] });
    // The top end 1.0 is the input range's and every state bound's: all hold it.
    assert_eq!(p.u, 1.0);
    let all_states = (0..N).fold(LimitSet::NONE, |s, k| s | LimitSet::of(Limit::State(k)));
    assert_eq!(p.active, LimitSet::INPUT_RANGE | all_states, "{}", p.active);
    let p = l.project(&Sample { u_law: -2.0, u_prev: 0.8, next: [one; N] });
    assert_eq!((p.u, p.active), (0.8 - 0.5, LimitSet::SLEW));
}
