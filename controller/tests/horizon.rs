//! The horizon filter (`controller::limits::horizon`): the ZOH helper against closed forms and
//! RK4, `N = 1` against the one-step projection, looking ahead on a double integrator, the law's
//! plan passed through exactly, the unconstrained move-weighted plan against its linear system,
//! non-finite inputs, and allocation.
//!
//! Tolerance of the `N = 1` comparison: per case, `|u_horizon − u_proj| ≤ error_bound + 4ε·R`.
//! `error_bound` is the bound on `‖u_qp − u*‖₂` that Clarabel's termination criteria imply (module
//! doc of `limits/horizon.rs`; for `N = 1`, `r = 0` it is the bound of `limits/qp.rs` term by
//! term). `u*` is the projection's answer: for `N = 1` the encoding is the one-step QP of `qp.rs`
//! (same rows, same exact-penalty weights), and with `r > 0` the objective `(u − t)² + r(u − u₋₁)²`
//! is `(1 + r)(u − t')²` plus a constant, `t' = (t + r·u₋₁)/(1 + r)`, so `u*` is the projection of
//! `t'`. `4ε·R` covers the rounding of `t'` (the projection returns `t'` or an interval end
//! computed with the same roundings as the QP's right-hand sides). Every case asserts its status:
//! `Solved` when the inputs are finite, `Fallback(NonFinite)` when not.
//! Run: `cargo test -p controller --test horizon -- --nocapture` prints the counts and the
//! distribution of differences; `HORIZON_SEED=n` draws another random set.

use controller::limits::horizon::{
    Discrete, DiscretiseError, FallbackReason, HorizonError, HorizonFilter, HorizonInput, HorizonSettings,
    HorizonStatus, Input, discretise,
};
use controller::limits::{Affine, Limit, LimitSet, Limits, Sample, StateBound};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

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

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

/// The settings of `limits/qp.rs` (tolerances 1e-12, static regularisation 1e-12, Clarabel's
/// equilibration and iterative refinement), for the comparisons where the bound should be small.
fn tight(horizon: usize, r: f64) -> HorizonSettings {
    HorizonSettings {
        horizon,
        r,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        static_regularization: 1e-12,
        equilibrate: true,
        iterative_refinement: true,
        ..HorizonSettings::default()
    }
}

fn solved<const M: usize>(
    s: HorizonStatus<M>,
    ctx: impl Fn() -> String,
) -> controller::limits::horizon::HorizonSolution<M> {
    match s {
        HorizonStatus::Solved(sol) => sol,
        HorizonStatus::Fallback { reason } => panic!("expected Solved, got Fallback({reason})\n{}", ctx()),
    }
}

// ---------------------------------------------------------------- discretise

#[test]
fn discretise_scalar_first_order_closed_form() {
    // f(x, u) = −x³ + 2u + 0.5 about (x0, u0): J = −3x0², B = 2, w = f0 − J x0 − B u0; the affine
    // model's ZOH is x⁺ = e^{Jh} x + (e^{Jh} − 1)/J · (B u + w).
    for (x0, u0, h) in [(0.7, 0.3, 0.1), (-1.3, -2.0, 0.02), (2.0, 1.0, 0.5), (0.05, 0.0, 1e-4)] {
        let j = -3.0 * x0 * x0;
        let f0 = -x0 * x0 * x0 + 2.0 * u0 + 0.5;
        let d = discretise(
            &DMatrix::from_element(1, 1, j),
            &DVector::from_element(1, 2.0),
            &DVector::from_element(1, f0),
            &DVector::from_element(1, x0),
            u0,
            h,
        )
        .unwrap();
        let w = f0 - j * x0 - 2.0 * u0;
        let phi = (j * h).exp();
        let gamma = (j * h).exp_m1() / j;
        // Padé-13 with scaling and squaring: ~1e-14 relative at |J h| = 6 (seen 4.4e-15).
        let close = |a: f64, b: f64| (a - b).abs() <= 2e-14 * b.abs().max(1e-300);
        assert!(close(d.a[(0, 0)], phi), "{} vs {phi}", d.a[(0, 0)]);
        assert!(close(d.b[0], 2.0 * gamma), "{} vs {}", d.b[0], 2.0 * gamma);
        assert!(
            (d.c[0] - gamma * w).abs() <= 2e-14 * (gamma * w).abs().max(gamma * f0.abs()),
            "{} vs {}",
            d.c[0],
            gamma * w
        );
        // At (x0, u0) the prediction is the nonlinear flow to first order: x⁺ − x0 ≈ h·f0.
        let xp = d.predict(&DVector::from_element(1, x0), u0)[0];
        assert!((xp - x0 - h * f0).abs() <= h * h * (j * f0).abs() + 1e-15, "{xp}");
    }
    // J = 0 (pure integrator) and J > 0 (unstable) are exact too.
    let one = |v| DVector::from_element(1, v);
    let d = discretise(&DMatrix::from_element(1, 1, 0.0), &one(3.0), &one(1.0), &one(0.4), 0.2, 0.5).unwrap();
    assert_eq!((d.a[(0, 0)], d.b[0]), (1.0, 1.5));
    assert!((d.c[0] - 0.5 * (1.0 - 3.0 * 0.2)).abs() < 1e-16, "{}", d.c[0]);
    let d = discretise(&DMatrix::from_element(1, 1, 1.0), &one(1.0), &one(0.0), &one(0.0), 0.0, 1.0).unwrap();
    assert!((d.a[(0, 0)] - 1f64.exp()).abs() < 1e-15 && (d.b[0] - (1f64.exp() - 1.0)).abs() < 1e-15);
    // The valve spool x4' = −ra x4 + rb u agrees with the colleague's FirstOrderZoh.
    let (ra, rb, h) = (50.0, 1.325, 1e-4);
    let z = controller::limits::FirstOrderZoh::new(ra, rb, h);
    let d =
        discretise(&DMatrix::from_element(1, 1, -ra), &one(rb), &one(-ra * 0.1 + rb * 2.0), &one(0.1), 2.0, h).unwrap();
    assert!((d.a[(0, 0)] - z.phi).abs() <= 2e-16 && (d.b[0] - z.gamma).abs() <= 2e-16 * z.gamma, "{d:?} {z:?}");
    assert!(d.c[0].abs() < 1e-18, "no drift: {}", d.c[0]);
}

#[test]
fn discretise_linear_two_state_matches_rk4() {
    // x1' = x2, x2' = −4 x1 − 0.6 x2 + 3u + 0.2: affine, so its linearisation anywhere is itself.
    let j = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, -0.6]);
    let b = DVector::from_vec(vec![0.0, 3.0]);
    let f = |x: &DVector<f64>, u: f64| &j * x + &b * u + DVector::from_vec(vec![0.0, 0.2]);
    let (x0, u0, h) = (DVector::from_vec(vec![0.3, -1.1]), 0.7, 0.05);
    let d = discretise(&j, &b, &f(&x0, u0), &x0, u0, h).unwrap();
    let rk4 = |x0: &DVector<f64>, u: f64| {
        let steps = 2000;
        let dt = h / steps as f64;
        let mut x = x0.clone();
        for _ in 0..steps {
            let k1 = f(&x, u);
            let k2 = f(&(&x + &k1 * (dt / 2.0)), u);
            let k3 = f(&(&x + &k2 * (dt / 2.0)), u);
            let k4 = f(&(&x + &k3 * dt), u);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        }
        x
    };
    for (x, u) in [(x0.clone(), u0), (x0.clone(), -2.0), (DVector::from_vec(vec![-1.0, 2.0]), 5.0)] {
        let p = d.predict(&x, u);
        let r = rk4(&x, u);
        assert!((&p - &r).amax() < 1e-13, "{p} vs {r}");
    }
}

#[test]
fn discretise_rejects_bad_input_cleanly() {
    let one = |v| DVector::from_element(1, v);
    let m = |v| DMatrix::from_element(1, 1, v);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(discretise(&m(bad), &one(1.0), &one(0.0), &one(0.0), 0.0, 0.1), Err(DiscretiseError::NonFinite));
        assert_eq!(discretise(&m(1.0), &one(bad), &one(0.0), &one(0.0), 0.0, 0.1), Err(DiscretiseError::NonFinite));
        assert_eq!(discretise(&m(1.0), &one(1.0), &one(bad), &one(0.0), 0.0, 0.1), Err(DiscretiseError::NonFinite));
        assert_eq!(discretise(&m(1.0), &one(1.0), &one(0.0), &one(bad), 0.0, 0.1), Err(DiscretiseError::NonFinite));
        assert_eq!(discretise(&m(1.0), &one(1.0), &one(0.0), &one(0.0), bad, 0.1), Err(DiscretiseError::NonFinite));
        assert_eq!(discretise(&m(1.0), &one(1.0), &one(0.0), &one(0.0), 0.0, bad), Err(DiscretiseError::NonFinite));
    }
    assert_eq!(discretise(&m(1.0), &one(1.0), &one(0.0), &one(0.0), 0.0, -0.1), Err(DiscretiseError::NonFinite));
    assert!(matches!(
        discretise(&m(-1e300), &one(1.0), &one(0.0), &one(0.0), 0.0, 1.0),
        Err(DiscretiseError::TooStiff { .. })
    ));
    // Finite but the product overflows: J·h = inf.
    assert_eq!(discretise(&m(1e300), &one(1.0), &one(0.0), &one(0.0), 0.0, 1e10), Err(DiscretiseError::NonFinite));
    // e^{700} overflows after the squarings.
    assert_eq!(discretise(&m(7e5), &one(1.0), &one(0.0), &one(0.0), 0.0, 1.0), Err(DiscretiseError::Exponential));
    let two = DVector::from_element(2, 0.0);
    assert_eq!(discretise(&m(1.0), &two, &one(0.0), &one(0.0), 0.0, 0.1), Err(DiscretiseError::Dimension));
    assert_eq!(
        discretise(&DMatrix::zeros(0, 0), &DVector::zeros(0), &DVector::zeros(0), &DVector::zeros(0), 0.0, 0.1),
        Err(DiscretiseError::Dimension)
    );
    // h = 0: identity, no input.
    let d = discretise(&m(-3.0), &one(2.0), &one(1.0), &one(0.5), 0.1, 0.0).unwrap();
    assert_eq!((d.a[(0, 0)], d.b[0], d.c[0]), (1.0, 0.0, 0.0));
}

// ---------------------------------------------------------------- N = 1 against the projection

const M3: usize = 3;

struct Case {
    limits: Limits<M3>,
    bounded: [usize; M3],
    model: Discrete,
    x: Vec<f64>,
    u_law: f64,
    u_prev: f64,
    r: f64,
}

fn log_uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    10f64.powf(rng.random_range(lo..hi))
}

/// The random mix of `tests/limits.rs` (three state boxes; half the cases with a common point,
/// half scattered), embedded in an `n`-state model: the boxed states' one-step predictions are
/// `c_b + g_b·u`, the other states and `A` random.
fn random_case(rng: &mut StdRng) -> Case {
    let u_min = rng.random_range(-10.0..5.0);
    let span = log_uniform(rng, -1.0, 1.3);
    let u_max = u_min + span;
    let du_max = if rng.random_bool(0.3) { None } else { Some(span * log_uniform(rng, -2.0, 0.0)) };
    let mut bounds = [StateBound { lo: 0.0, hi: 0.0 }; M3];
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
    let n = rng.random_range(3..=5);
    let mut idx: Vec<usize> = (0..n).collect();
    for i in 0..M3 {
        let j = rng.random_range(i..n);
        idx.swap(i, j);
    }
    let bounded = [idx[0], idx[1], idx[2]];
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-0.5..0.5));
    let x: Vec<f64> = (0..n).map(|_| rng.random_range(-3.0..3.0)).collect();
    let ax = &a * DVector::from_column_slice(&x);
    let mut b = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
    let mut c = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
    let mut ends = vec![u_min, u_max];
    if let (Some(du), true) = (du_max, u_prev.is_finite()) {
        ends.extend([u_prev - du, u_prev + du]);
    }
    for (k, bd) in bounds.iter().enumerate() {
        let g = match rng.random_range(0..20) {
            0 => 0.0,
            1 => log_uniform(rng, -12.0, -9.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            _ => log_uniform(rng, -4.0, 1.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
        };
        let u_centre = common.unwrap_or_else(|| rng.random_range(u_min - span..u_max + span));
        let x_ref = match (bd.lo.is_finite(), bd.hi.is_finite()) {
            (true, true) => 0.5 * (bd.lo + bd.hi),
            (true, false) => bd.lo,
            _ => bd.hi,
        };
        let s = bounded[k];
        b[s] = g;
        c[s] = x_ref - g * u_centre - ax[s];
        if rng.random_range(0..200) == 0 {
            c[s] = f64::NAN;
        }
        let cc = x_ref - g * u_centre;
        if g != 0.0 {
            ends.extend([(bd.lo - cc) / g, (bd.hi - cc) / g].into_iter().filter(|e| e.is_finite()));
        }
    }
    let u_law = match rng.random_range(0..20) {
        0..=1 => ends[rng.random_range(0..ends.len())],
        2 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.random_range(0..3)],
        3 => rng.random_range(-1e3..1e3) * span,
        _ => rng.random_range(u_min - span..u_max + span),
    };
    let r = if rng.random_bool(0.25) { log_uniform(rng, -2.0, 0.5) } else { 0.0 };
    Case { limits, bounded, model: Discrete { a, b, c }, x, u_law, u_prev, r }
}

/// The one-step prediction of state `s` at `u = 0`, with the filter's summation order.
fn free_response(model: &Discrete, x: &[f64], s: usize) -> f64 {
    let mut y = 0.0;
    for (j, &xj) in x.iter().enumerate() {
        y += model.a[(s, j)] * xj;
    }
    y + model.c[s]
}

#[derive(Default)]
struct Tally {
    solved: usize,
    fallback_nonfinite: usize,
    infeasible: usize,
    feasible: usize,
    with_r: usize,
    shortcut: usize,
    diffs: Vec<f64>,
    max_ratio: f64,
    max_bound: f64,
    max_iter: u32,
}

fn check_n1(case: &Case, settings: HorizonSettings, tally: &mut Tally) {
    let mut f = HorizonFilter::new(case.x.len(), case.limits, case.bounded, settings).expect("filter builds");
    let next = case.bounded.map(|s| Affine { c: free_response(&case.model, &case.x, s), g: case.model.b[s] });
    let input = HorizonInput { x: &case.x, model: &case.model, u_law: &[case.u_law], u_prev: case.u_prev };
    let status = f.solve(&input);
    let l = &case.limits;
    let ctx = || {
        format!(
            "limits {l:?}\nbounded {:?} next {next:?}\nu_law {} u_prev {} r {}\n{status:?}",
            case.bounded, case.u_law, case.u_prev, case.r
        )
    };
    // The inputs are checked in the order x, A, B, c, u_law.
    if !case.model.c.iter().all(|v| v.is_finite()) {
        assert_eq!(status, HorizonStatus::Fallback { reason: FallbackReason::NonFinite(Input::C) }, "{}", ctx());
        assert_eq!(f.fallbacks(), 1);
        tally.fallback_nonfinite += 1;
        return;
    }
    if !case.u_law.is_finite() {
        assert_eq!(status, HorizonStatus::Fallback { reason: FallbackReason::NonFinite(Input::Law) }, "{}", ctx());
        assert_eq!(f.fallbacks(), 1);
        tally.fallback_nonfinite += 1;
        return;
    }
    let sol = solved(status, ctx);
    assert_eq!(f.fallbacks(), 0);
    // The projection of t' (module doc of this file).
    let w = l.u_max() - l.u_min();
    let t = case.u_law.max(l.u_min() - w).min(l.u_max() + w);
    let t1 = if case.r > 0.0 && case.u_prev.is_finite() { (t + case.r * case.u_prev) / (1.0 + case.r) } else { t };
    let p = l.project(&Sample { u_law: t1, u_prev: case.u_prev, next });
    assert!(sol.u0 >= l.u_min() && sol.u0 <= l.u_max(), "{}", ctx());
    let big_r = l.u_min().abs().max(l.u_max().abs()) + w;
    let tol = sol.error_bound + 4.0 * f64::EPSILON * big_r;
    let diff = (sol.u0 - p.u).abs();
    assert!(diff <= tol, "|u_h − u_p| = {diff:e} > {tol:e}; projection {p:?}\n{}", ctx());
    // The violation reports agree where they are decisive: a limit the projection meets with room
    // to spare is not reported violated, and a limit it violates by far more than the bound is.
    for k in 0..M3 {
        let lim = Limit::State(k);
        let g = next[k].g.abs();
        if p.state_excess[k] > 2.0 * g * tol + 1e-9 {
            assert!(sol.violated.contains(lim), "state {k} should be violated\n{p:?}\n{}", ctx());
        }
        if !p.violated.contains(lim) && !p.active.contains(lim) {
            assert!(!sol.violated.contains(lim), "state {k} should be met\n{p:?}\n{}", ctx());
        }
    }
    tally.solved += 1;
    if p.is_infeasible() {
        tally.infeasible += 1;
    } else {
        tally.feasible += 1;
    }
    tally.with_r += (case.r > 0.0) as usize;
    tally.shortcut += (sol.iterations == 0) as usize;
    tally.diffs.push(diff);
    if sol.error_bound > 0.0 {
        tally.max_ratio = tally.max_ratio.max(diff / sol.error_bound);
    }
    tally.max_bound = tally.max_bound.max(sol.error_bound);
    tally.max_iter = tally.max_iter.max(sol.iterations);
}

fn summary(name: &str, t: &Tally) {
    let mut d = t.diffs.clone();
    d.sort_by(f64::total_cmp);
    let pct = |p: f64| d[((d.len() - 1) as f64 * p) as usize];
    println!(
        "{name}: {} solved ({} feasible, {} infeasible, {} with r > 0, {} without a Clarabel call), \
         {} non-finite → Fallback; |u_h − u_p| median {:.1e}, p99 {:.1e}, max {:.1e}; max ratio to the \
         bound {:.1e}; largest bound {:.1e}; max iterations {}",
        t.solved,
        t.feasible,
        t.infeasible,
        t.with_r,
        t.shortcut,
        t.fallback_nonfinite,
        pct(0.5),
        pct(0.99),
        pct(1.0),
        t.max_ratio,
        t.max_bound,
        t.max_iter
    );
}

#[test]
fn one_step_horizon_is_the_projection() {
    let seed = std::env::var("HORIZON_SEED").map(|s| s.parse().unwrap()).unwrap_or(0x40_1201);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut tally = Tally::default();
    for _ in 0..2_500 {
        let case = random_case(&mut rng);
        check_n1(&case, tight(1, case.r), &mut tally);
    }
    summary("N = 1, tolerances 1e-12", &tally);
    assert!(tally.solved >= 2_000, "{}", tally.solved);
    assert!(tally.feasible >= 500 && tally.infeasible >= 500, "{} {}", tally.feasible, tally.infeasible);
    assert!(tally.with_r >= 300);
    // The default settings (Clarabel's 1e-8 tolerances): looser bound, still Solved every time.
    let mut tally = Tally::default();
    for _ in 0..500 {
        let case = random_case(&mut rng);
        let s = HorizonSettings { horizon: 1, r: case.r, ..HorizonSettings::default() };
        check_n1(&case, s, &mut tally);
    }
    summary("N = 1, default settings", &tally);
}

// ---------------------------------------------------------------- looking ahead

/// Double integrator x1' = x2, x2' = u, h = 0.1, u ∈ [−1, 1], box x1 ≤ 1, the law pushing with
/// u = 1 from rest at x1 = 0. The one-step projection brakes only when the next sample would cross
/// (its g = h²/2 is small, so it asks for u ≪ −1 too late) and overshoots; the horizon sees the box
/// N samples ahead, brakes earlier and keeps x1 ≤ 1 in every prediction and in the closed loop.
#[test]
fn looking_ahead_brakes_earlier_than_the_projection() {
    let h = 0.1;
    let j = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let bcol = DVector::from_vec(vec![0.0, 1.0]);
    let d = discretise(&j, &bcol, &DVector::zeros(2), &DVector::zeros(2), 0.0, h).unwrap();
    let limits = Limits::new(-1.0, 1.0, None, [StateBound { lo: f64::NEG_INFINITY, hi: 1.0 }]).unwrap();
    let step = |x: &[f64; 2], u: f64| [x[0] + h * x[1] + 0.5 * h * h * u, x[1] + h * u];
    let steps = 200;

    // Projection loop.
    let (mut x, mut x_max_p, mut brake_p) = ([0.0, 0.0], f64::NEG_INFINITY, None);
    for k in 0..steps {
        let next = [Affine { c: x[0] + h * x[1], g: 0.5 * h * h }];
        let p = limits.project(&Sample { u_law: 1.0, u_prev: f64::NAN, next });
        if brake_p.is_none() && p.u < 1.0 {
            brake_p = Some(k);
        }
        x = step(&x, p.u);
        x_max_p = x_max_p.max(x[0]);
    }

    for nh in [10, 20] {
        let mut f = HorizonFilter::new(2, limits, [0], tight(nh, 0.0)).unwrap();
        let (mut x, mut x_max, mut brake, mut u_prev) = ([0.0, 0.0], f64::NEG_INFINITY, None, f64::NAN);
        for k in 0..steps {
            let status = f.solve(&HorizonInput { x: &x, model: &d, u_law: &[1.0], u_prev });
            let sol = solved(status, || format!("N = {nh}, step {k}, x {x:?}"));
            assert!(sol.violated.is_empty(), "N = {nh}, step {k}: {sol:?}");
            // The box over the whole horizon, in the linear prediction.
            for kk in 0..nh {
                let xp = f.predicted(kk, 0);
                assert!(xp <= 1.0 + 1e-9, "N = {nh}, step {k}: predicted x1 at +{} = {xp}", kk + 1);
            }
            if brake.is_none() && sol.u0 < 1.0 - 1e-9 {
                brake = Some(k);
            }
            x = step(&x, sol.u0);
            u_prev = sol.u0;
            x_max = x_max.max(x[0]);
        }
        println!(
            "double integrator: projection brakes at step {brake_p:?}, max x1 {x_max_p:.4}; \
             horizon N = {nh} brakes at step {brake:?}, max x1 {x_max:.6}; fallbacks {}",
            f.fallbacks()
        );
        assert_eq!(f.fallbacks(), 0);
        assert!(brake.unwrap() < brake_p.unwrap(), "horizon {brake:?} vs projection {brake_p:?}");
        assert!(x_max <= 1.0 + 1e-9, "N = {nh}: closed loop x1 reached {x_max}");
        // The held-law objective stalls short of the bound: at rest at p the optimal plan is
        // u_j = 1 − λ·c_j (c_j = (N − j − ½)h², the weight of u_j in x1 at +N), and u_0 = 0 exactly
        // when p = 1 − Σc_j + Σc_j²/c_0 (0.85 for N = 10): looking ahead without a terminal term
        // is conservative, not wrong.
        let c: Vec<f64> = (0..nh).map(|j| (nh as f64 - j as f64 - 0.5) * h * h).collect();
        let p_stall = 1.0 - c.iter().sum::<f64>() + c.iter().map(|v| v * v).sum::<f64>() / c[0];
        assert!((x[0] - p_stall).abs() < 1e-3 && x[1].abs() < 1e-3, "N = {nh}: stalls at {p_stall}: {x:?}");
    }
    assert!(x_max_p > 1.05, "the projection overshoots: {x_max_p}");
}

/// A first-order lag x' = −x + u (h = 0.05) with a slew limit: the projection only keeps the next
/// sample inside, the horizon plans the slewed descent so that the whole predicted path stays
/// inside and reports nothing violated.
#[test]
fn looking_ahead_with_a_slew_limit_keeps_a_lag_inside() {
    let h = 0.05;
    let d = discretise(
        &DMatrix::from_element(1, 1, -1.0),
        &DVector::from_element(1, 1.0),
        &DVector::zeros(1),
        &DVector::zeros(1),
        0.0,
        h,
    )
    .unwrap();
    let (phi, gamma) = (d.a[(0, 0)], d.b[0]);
    let limits = Limits::new(-10.0, 10.0, Some(0.5), [StateBound { lo: -1.0, hi: 1.0 }]).unwrap();
    let law = |k: usize| if k < 60 { 10.0 } else { -10.0 };
    let run = |horizon: Option<usize>| {
        let mut f = horizon.map(|nh| HorizonFilter::new(1, limits, [0], tight(nh, 0.0)).unwrap());
        let (mut x, mut u_prev, mut x_max, mut viol) = (0.0f64, 0.0f64, f64::NEG_INFINITY, 0usize);
        for k in 0..120 {
            let u = match &mut f {
                None => limits.project(&Sample { u_law: law(k), u_prev, next: [Affine { c: phi * x, g: gamma }] }).u,
                Some(f) => {
                    let s = solved(f.solve(&HorizonInput { x: &[x], model: &d, u_law: &[law(k)], u_prev }), || {
                        format!("step {k} x {x}")
                    });
                    viol += !s.violated.is_empty() as usize;
                    s.u0
                }
            };
            x = phi * x + gamma * u;
            u_prev = u;
            x_max = x_max.max(x.abs());
        }
        (x_max, viol)
    };
    let (proj_max, _) = run(None);
    let (h_max, h_viol) = run(Some(15));
    println!(
        "lag with slew: projection max |x| {proj_max:.4}, horizon N = 15 max |x| {h_max:.6}, violated samples {h_viol}"
    );
    assert!(proj_max > 1.01, "{proj_max}");
    assert!(h_max <= 1.0 + 1e-9 && h_viol == 0, "{h_max} {h_viol}");
}

// ---------------------------------------------------------------- exactness and monotonicity

fn lag_filter(nh: usize, r: f64, hi: f64) -> (HorizonFilter<1>, Discrete) {
    let d = discretise(
        &DMatrix::from_element(1, 1, -50.0),
        &DVector::from_element(1, 1.325),
        &DVector::zeros(1),
        &DVector::zeros(1),
        0.0,
        1e-3,
    )
    .unwrap();
    let limits = Limits::new(-10.0, 10.0, Some(2.0), [StateBound { lo: -hi, hi }]).unwrap();
    (HorizonFilter::new(1, limits, [0], tight(nh, r)).unwrap(), d)
}

#[test]
fn unconstrained_law_passes_exactly_when_r_is_zero() {
    let mut rng = StdRng::seed_from_u64(3);
    let (mut f, d) = lag_filter(5, 0.0, 0.265);
    for _ in 0..500 {
        let x = rng.random_range(-0.1..0.1);
        let u_prev = rng.random_range(-3.0..3.0);
        let u_law = u_prev + rng.random_range(-2.0..2.0);
        let s = solved(f.solve(&HorizonInput { x: &[x], model: &d, u_law: &[u_law], u_prev }), String::new);
        assert_eq!(s.u0, u_law);
        assert_eq!((s.iterations, s.violated, s.error_bound), (0, LimitSet::NONE, 0.0));
        assert!(f.plan().iter().all(|&u| u == u_law));
    }
    // A sequence law, too.
    let seq = [1.0, 1.5, 2.0, 2.5, 3.0];
    let s = solved(f.solve(&HorizonInput { x: &[0.0], model: &d, u_law: &seq, u_prev: 0.5 }), String::new);
    assert_eq!((s.u0, f.plan()), (1.0, &seq[..]));
    // One slew step too many: Clarabel runs, and meets the slew exactly at its bound.
    let s = solved(f.solve(&HorizonInput { x: &[0.0], model: &d, u_law: &[3.0], u_prev: 0.5 }), String::new);
    assert!(s.iterations > 0 && (s.u0 - 2.5).abs() <= s.error_bound, "{s:?}");
    assert_eq!(f.fallbacks(), 0);
}

#[test]
fn move_weighted_plan_solves_its_linear_system() {
    // Wide limits: the plan minimises Σ (u_k − t)² + r Σ (u_k − u_{k−1})², i.e.
    // (I + r DᵀD) u = t·1 + r·u₋₁·e₀. The first move approaches u₋₁ as r grows.
    let nh = 6;
    let mut last_move = f64::INFINITY;
    let mut compared = 0;
    for r in [0.0, 0.1, 0.5, 1.0, 3.0, 10.0, 100.0] {
        let (mut f, d) = lag_filter(nh, r, 1e6);
        let (t, u_prev) = (4.0, 2.5);
        let s = solved(f.solve(&HorizonInput { x: &[0.0], model: &d, u_law: &[t], u_prev }), String::new);
        let mut m = DMatrix::<f64>::identity(nh, nh);
        for k in 0..nh {
            m[(k, k)] += r * if k + 1 < nh { 2.0 } else { 1.0 };
            if k + 1 < nh {
                m[(k, k + 1)] -= r;
                m[(k + 1, k)] -= r;
            }
        }
        let mut rhs = DVector::from_element(nh, t);
        rhs[0] += r * u_prev;
        let exact = m.lu().solve(&rhs).unwrap();
        // The plan may be slew-limited (2 V per step): only compare when the exact plan is not.
        let mut prev = u_prev;
        let slew_free = exact.iter().all(|&u| {
            let ok = (u - prev).abs() <= 2.0;
            prev = u;
            ok
        });
        if slew_free {
            compared += 1;
            for k in 0..nh {
                assert!((f.plan()[k] - exact[k]).abs() <= s.error_bound + 1e-12, "r {r}: {:?} vs {exact}", f.plan());
            }
        }
        let mv = (s.u0 - u_prev).abs();
        assert!(mv <= last_move + s.error_bound, "r {r}: move {mv} after {last_move}");
        last_move = mv;
        println!("r = {r}: u0 = {:.6} (slew-free exact plan: {slew_free}), iterations {}", s.u0, s.iterations);
    }
    assert!(compared >= 6, "{compared}");
}

#[test]
fn plan_is_monotone_in_the_law() {
    // With exact penalties the plan is the proximal map of a convex function at t·1: firmly
    // nonexpansive, so Σ u_k never decreases as u_law grows and ‖Δu‖² ≤ Δt·Σ Δu_k.
    let nh = 5;
    let (mut f, d) = lag_filter(nh, 0.0, 0.05);
    let mut prev: Option<(f64, Vec<f64>, f64)> = None;
    let mut active = 0;
    for i in 0..=300 {
        let u_law = -15.0 + 0.1 * i as f64;
        let s = solved(f.solve(&HorizonInput { x: &[0.03], model: &d, u_law: &[u_law], u_prev: 1.0 }), String::new);
        active += (s.iterations > 0) as usize;
        let plan = f.plan().to_vec();
        if let Some((t0, p0, eb0)) = &prev {
            let tol = 2.0 * (s.error_bound + eb0) * (nh as f64).sqrt();
            let du: Vec<f64> = plan.iter().zip(p0).map(|(a, b)| a - b).collect();
            let sum: f64 = du.iter().sum();
            let sq: f64 = du.iter().map(|v| v * v).sum();
            assert!(sum >= -tol, "u_law {u_law}: Σu fell by {sum}");
            let rounding = 1e-12 * (1.0 + sq);
            assert!(
                sq <= (u_law - t0) * sum + tol * (1.0 + sum.abs()) + rounding,
                "u_law {u_law}: {sq} vs {}",
                (u_law - t0) * sum
            );
        }
        prev = Some((u_law, plan, s.error_bound));
    }
    assert!(active > 200, "the box must bind over most of the sweep: {active}");
}

// ---------------------------------------------------------------- robustness

#[test]
fn non_finite_inputs_fall_back_without_panicking() {
    let (mut f, d) = lag_filter(4, 0.5, 0.265);
    let ok = |f: &mut HorizonFilter<1>, d: &Discrete| {
        let s = f.solve(&HorizonInput { x: &[0.1], model: d, u_law: &[5.0], u_prev: 1.0 });
        assert!(matches!(s, HorizonStatus::Solved(_)), "{s:?}");
    };
    ok(&mut f, &d);
    let mut expected = 0;
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let cases: [(Input, Discrete, f64, f64); 5] = [
            (Input::State, d.clone(), bad, 5.0),
            (Input::A, Discrete { a: DMatrix::from_element(1, 1, bad), ..d.clone() }, 0.1, 5.0),
            (Input::B, Discrete { b: DVector::from_element(1, bad), ..d.clone() }, 0.1, 5.0),
            (Input::C, Discrete { c: DVector::from_element(1, bad), ..d.clone() }, 0.1, 5.0),
            (Input::Law, d.clone(), 0.1, bad),
        ];
        for (what, model, x, u_law) in cases {
            let s = f.solve(&HorizonInput { x: &[x], model: &model, u_law: &[u_law], u_prev: 1.0 });
            assert_eq!(s, HorizonStatus::Fallback { reason: FallbackReason::NonFinite(what) });
            expected += 1;
            assert_eq!(f.fallbacks(), expected);
            ok(&mut f, &d); // the solver is not left in a bad state
        }
        // u_prev not finite means "no previous command": solved, slew skipped.
        let s = f.solve(&HorizonInput { x: &[0.1], model: &d, u_law: &[5.0], u_prev: bad });
        match s {
            HorizonStatus::Solved(s) => assert_eq!(s.skipped, LimitSet::SLEW),
            other => panic!("{other:?}"),
        }
    }
    // Wrong shapes and lengths.
    let s = f.solve(&HorizonInput { x: &[0.1, 0.2], model: &d, u_law: &[5.0], u_prev: 1.0 });
    assert_eq!(s, HorizonStatus::Fallback { reason: FallbackReason::Dimension });
    let s = f.solve(&HorizonInput { x: &[0.1], model: &d, u_law: &[5.0, 1.0], u_prev: 1.0 });
    assert_eq!(s, HorizonStatus::Fallback { reason: FallbackReason::LawLength { got: 2 } });
    let s = f.solve(&HorizonInput { x: &[0.1], model: &Discrete::identity(3), u_law: &[5.0], u_prev: 1.0 });
    assert_eq!(s, HorizonStatus::Fallback { reason: FallbackReason::Dimension });
    // Finite but absurd: an unstable A whose powers overflow; huge finite data.
    let huge = Discrete { a: DMatrix::from_element(1, 1, 1e200), ..d.clone() };
    let s = f.solve(&HorizonInput { x: &[0.1], model: &huge, u_law: &[5.0], u_prev: 1.0 });
    assert_eq!(s, HorizonStatus::Fallback { reason: FallbackReason::PredictionOverflow });
    for (x, u_law, u_prev) in [(1e300, 5.0, 1.0), (0.1, 1e300, 1.0), (0.1, 5.0, 1e300), (0.1, -1e300, -1e300)] {
        let s = f.solve(&HorizonInput { x: &[x], model: &d, u_law: &[u_law], u_prev });
        if let HorizonStatus::Solved(s) = s {
            assert!(s.u0.is_finite() && (-10.0..=10.0).contains(&s.u0), "{s:?}");
        }
    }
    ok(&mut f, &d);
    assert_eq!(f.solves(), f.fallbacks() + (f.solves() - f.fallbacks()));
}

#[test]
fn construction_errors_name_the_problem() {
    let limits = Limits::new(-1.0, 1.0, None, [StateBound { lo: -1.0, hi: 1.0 }]).unwrap();
    let e = HorizonFilter::new(2, limits, [2], HorizonSettings::default()).err().unwrap();
    assert!(matches!(e, HorizonError::StateIndex { bound: 0, index: 2, n: 2 }), "{e}");
    assert!(matches!(HorizonFilter::new(0, limits, [0], HorizonSettings::default()), Err(HorizonError::NoStates)));
    for (s, field) in [
        (HorizonSettings { horizon: 0, ..Default::default() }, "horizon"),
        (HorizonSettings { r: -1.0, ..Default::default() }, "r"),
        (HorizonSettings { r: f64::NAN, ..Default::default() }, "r"),
        (HorizonSettings { penalty_factor: 0.5, ..Default::default() }, "penalty_factor"),
        (HorizonSettings { tol_feas: 0.0, ..Default::default() }, "tol_feas"),
        (HorizonSettings { max_iter: 0, ..Default::default() }, "max_iter"),
        (HorizonSettings { time_limit: f64::NAN, ..Default::default() }, "time_limit"),
    ] {
        let e = HorizonFilter::new(2, limits, [0], s).err().unwrap();
        assert!(matches!(e, HorizonError::Settings { field: f, .. } if f == field), "{e}");
        assert!(e.to_string().contains(field), "{e}");
    }
}

#[test]
fn solve_allocates_only_what_clarabel_does() {
    let (mut f, d) = lag_filter(5, 0.2, 0.1);
    let mut rng = StdRng::seed_from_u64(11);
    let inputs: Vec<(f64, f64, f64)> = (0..300)
        .map(|_| (rng.random_range(-0.1..0.1), rng.random_range(-12.0..12.0), rng.random_range(-3.0..3.0)))
        .collect();
    // Warm up (first solve may size Clarabel's internals).
    f.solve(&HorizonInput { x: &[0.0], model: &d, u_law: &[9.0], u_prev: 0.0 });
    let before = allocs();
    let mut solved = 0;
    for &(x, u_law, u_prev) in &inputs {
        let s = f.solve(&HorizonInput { x: &[x], model: &d, u_law: &[u_law], u_prev });
        solved += matches!(s, HorizonStatus::Solved(h) if h.iterations > 0) as usize;
    }
    let per_solve = (allocs() - before) as f64 / inputs.len() as f64;
    println!("allocations per solve (Clarabel path in {solved} of {}): {per_solve}", inputs.len());
    assert!(solved > 250, "{solved}");
    // Clarabel's solve() allocates once (its timer map); nothing of ours.
    assert!(per_solve <= 1.0, "{per_solve} allocations per solve");
    // The law's plan path allocates nothing.
    let (mut f, d) = lag_filter(5, 0.0, 10.0);
    let before = allocs();
    for &(x, _, u_prev) in &inputs {
        let s = f.solve(&HorizonInput { x: &[x], model: &d, u_law: &[u_prev], u_prev });
        assert!(matches!(s, HorizonStatus::Solved(h) if h.iterations == 0));
    }
    assert_eq!(allocs() - before, 0);
}

#[test]
fn time_limit_is_per_solve_over_a_long_run() {
    // Clarabel 0.11 counts its setup and its post-process time accumulated over every solve inside
    // `time_limit` and `solve_time`; the filter zeroes them before each solve, so the reported
    // time does not grow over a run, and a per-solve limit means per solve.
    let d = discretise(
        &DMatrix::from_element(1, 1, -50.0),
        &DVector::from_element(1, 1.325),
        &DVector::zeros(1),
        &DVector::zeros(1),
        0.0,
        1e-3,
    )
    .unwrap();
    let limits = Limits::new(-10.0, 10.0, Some(2.0), [StateBound { lo: -0.1, hi: 0.1 }]).unwrap();
    // 0.5 s: a solve on a loaded machine can be descheduled for tens of ms, which a per-solve
    // limit must allow (0.05 s failed so under a parallel build). An accumulated limit is still
    // passed early in the run (a solve here takes 0.3–0.8 ms unoptimised), and the medians below
    // catch an accumulated time in any case.
    let s = HorizonSettings { horizon: 3, time_limit: 0.5, ..HorizonSettings::default() };
    let mut f = HorizonFilter::new(1, limits, [0], s).unwrap();
    let mut times = Vec::new();
    for i in 0..20_000 {
        let u_law = if i % 2 == 0 { 9.0 } else { -9.0 };
        match f.solve(&HorizonInput { x: &[0.05], model: &d, u_law: &[u_law], u_prev: 0.0 }) {
            HorizonStatus::Solved(s) => times.push(s.solve_time),
            other => panic!("solve {i}: {other:?}"),
        }
    }
    let median = |t: &[f64]| {
        let mut t = t.to_vec();
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    let (early, late) = (median(&times[..2_000]), median(&times[18_000..]));
    println!("solve_time median: first 2000 solves {early:e} s, last 2000 {late:e} s");
    assert!(late < 2.0 * early + 50e-6, "the reported time grows over the run: {early:e} → {late:e}");
}
