//! What codegen emits beside the law, compiled, for every model the controller builds: the
//! regressors satisfy f = φ0 + Σ θ·φ against the emitted `plant`, laid out as `BLOCKS` says;
//! the Jacobians match central differences of `plant`; the Lyapunov monitor gives V = Σ e²/(2ρ)
//! of the law's errors, V̇ = −Σ e² at the law's u with exact estimates, V̇ affine in u with slope
//! (eₙ/ρₙ)·D, and V̇ = a finite difference of V along the plant flow. A model that is not
//! linear in an estimate has its law and plant and a `REGRESSION_ERROR` instead.
//!
//! Everything goes through the `Model` trait (as generic code uses it), and the paper model's
//! free functions are checked against the trait and against closed forms.

use controller::model::{JacobianValues, LawValues, Model, RegressionBlock, Vector};
use controller::models::published;
use controller::models::{
    coupled::Coupled, dc_motor::DcMotor, ehs::Ehs, ehs_coulomb::EhsCoulomb, ehs_reordered::EhsReordered,
    ehs_wa_squared::EhsWaSquared, second_order::SecondOrder, second_order_plus::SecondOrderPlus,
    third_order::ThirdOrder,
};
use rand::{Rng, SeedableRng, rngs::StdRng};

/// One point: state, parameters (true = estimates), known, gains, reference, input.
struct Point<M: Model> {
    x: M::State,
    th: M::Params,
    k: M::Known,
    g: M::Gains,
    r: M::Reference,
    u: f64,
}

/// Mild random values (as codegen/tests/derived.rs): states ±1.5, input ±2, parameters and
/// known 0.5…2, gains 0.5…5, reference ±1.
fn mild<M: Model>(rng: &mut StdRng) -> Point<M> {
    Point {
        x: M::State::from_fn(|_| rng.random_range(-1.5..1.5)),
        th: M::Params::from_fn(|_| rng.random_range(0.5..2.0)),
        k: M::Known::from_fn(|_| rng.random_range(0.5..2.0)),
        g: M::Gains::from_fn(|_| rng.random_range(0.5..5.0)),
        r: M::Reference::from_fn(|_| rng.random_range(-1.0..1.0)),
        u: rng.random_range(-2.0..2.0),
    }
}

/// The paper model at the bench's scale (law.md; as codegen's paper-bench monitor test): true
/// parameters, a ∈ {300, 1e4}, the default and the paper's gains, the reference 2π·sin(4πt).
fn bench(rng: &mut StdRng) -> (Point<Ehs>, f64) {
    use controller::Gains;
    let (a, g) = if rng.random_bool(0.5) {
        (300.0, Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 })
    } else {
        (1e4, Gains { rho1: 50.0, rho2: 150.0, rho3: 40.0, rho4: 0.001 })
    };
    let (amp, w) = (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    let t: f64 = rng.random_range(0.0..1.0);
    let rk = |k: i32| amp * w.powi(k) * (w * t + k as f64 * std::f64::consts::FRAC_PI_2).sin();
    let p = Point {
        // The published model's numbers, written in its frozen types and carried over by name,
        // so that a name added to `models/ehs.model` does not break this file's build.
        x: published::State {
            x1: rng.random_range(-7.0..7.0),
            x2: rng.random_range(-60.0..60.0),
            x3: rng.random_range(-30.0..30.0),
            x4: rng.random_range(-0.2..0.2),
        }
        .to(),
        th: published::Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 }.to(),
        k: published::Known { ra: 50.0, rb: 1.325, Ps: 70.0, a }.to(),
        g,
        r: published::Reference { r0: rk(0), r1: rk(1), r2: rk(2), r3: rk(3), r4: rk(4) }.to(),
        u: rng.random_range(-10.0..10.0),
    };
    (p, a)
}

fn plant_finite<M: Model>(p: &Point<M>) -> bool {
    M::plant(p.x, p.th, p.k, p.u).all_finite()
}

// ---------------------------------------------------------------------------------------------
// Regression

/// The documented layout: block by block, per state `phi0_<state>` then `phi_<state>_<param>`
/// for every parameter of the block.
fn layout(blocks: &[RegressionBlock]) -> Vec<String> {
    let mut names = Vec::new();
    for b in blocks {
        for s in b.states {
            names.push(format!("phi0_{s}"));
            names.extend(b.params.iter().map(|p| format!("phi_{s}_{p}")));
        }
    }
    names
}

/// Worst |f_i − (φ0 + Σθφ)| / (Σ|terms| ∨ |f_i|) over the block equations at `p`; also checks
/// that the equations in no block do not read θ, and `regressors_into`.
fn regression_error_at<M: Model>(p: &Point<M>, rng: &mut StdRng) -> f64 {
    let f = M::plant(p.x, p.th, p.k, p.u);
    let phi = M::regressors(p.x, p.k, p.u);
    let mut worst = 0.0f64;
    for b in M::BLOCKS {
        for s in b.states {
            let i = M::State::index_of(s).unwrap_or_else(|| panic!("{}: no state {s}", M::NAME));
            let phi0 = phi.by_name(&format!("phi0_{s}")).unwrap();
            let (mut sum, mut scale) = (phi0, phi0.abs());
            for q in b.params {
                let th = p.th.by_name(q).unwrap_or_else(|| panic!("{}: no parameter {q}", M::NAME));
                let term = th * phi.by_name(&format!("phi_{s}_{q}")).unwrap();
                sum += term;
                scale += term.abs();
            }
            let err = (f.get(i) - sum).abs() / scale.max(f.get(i).abs()).max(f64::MIN_POSITIVE);
            assert!(err <= 1e-12, "{}: f_{s} = {} but φ0 + Σθφ = {sum}", M::NAME, f.get(i));
            worst = worst.max(err);
        }
    }
    // The other equations carry no estimate: other θ, the same bits.
    let other = M::Params::from_fn(|_| rng.random_range(0.5..2.0));
    let f2 = M::plant(p.x, other, p.k, p.u);
    for (i, s) in M::State::NAMES.iter().enumerate() {
        if !M::BLOCKS.iter().any(|b| b.states.contains(s)) {
            assert_eq!(f.get(i).to_bits(), f2.get(i).to_bits(), "{}: f_{s} reads an estimate", M::NAME);
        }
    }
    let mut flat = vec![f64::NAN; <M::Regressors as Vector>::N + 1];
    M::regressors_into(p.x, p.k, p.u, &mut flat);
    for (i, v) in flat.iter().enumerate().take(<M::Regressors as Vector>::N) {
        assert_eq!(v.to_bits(), phi.get(i).to_bits());
    }
    assert!(flat.last().unwrap().is_nan(), "regressors_into wrote past N");
    signals_at(p, &phi, rng);
    worst
}

/// The distinct signals: every regressor value is its source (a constant or ± a signal) to the
/// bit, every block state is its signal, and a signal changes with the input only if flagged.
fn signals_at<M: Model>(p: &Point<M>, phi: &M::Regressors, rng: &mut StdRng) {
    use controller::model::RegressorSource;
    let sig = M::signals(p.x, p.k, p.u);
    assert_eq!(M::SOURCES.len(), <M::Regressors as Vector>::N, "{}", M::NAME);
    for (i, s) in M::SOURCES.iter().enumerate() {
        let v = match *s {
            RegressorSource::Constant(c) => c,
            RegressorSource::Signal { index, negated } => {
                let v = sig.get(index);
                if negated { -v } else { v }
            }
        };
        let name = <M::Regressors as Vector>::NAMES[i];
        assert_eq!(
            v.to_bits(),
            phi.get(i).to_bits(),
            "{}: {name} = {} but its source {s:?} gives {v}",
            M::NAME,
            phi.get(i)
        );
    }
    let states: Vec<&str> = M::BLOCKS.iter().flat_map(|b| b.states.iter().copied()).collect();
    assert_eq!(states.len(), M::STATE_SIGNALS.len(), "{}", M::NAME);
    for (s, &k) in states.iter().zip(M::STATE_SIGNALS) {
        assert_eq!(sig.get(k).to_bits(), p.x.by_name(s).unwrap().to_bits(), "{}: state {s}", M::NAME);
    }
    // Distinct: no signal is another one or its negation.
    for a in 0..<M::Signals as Vector>::N {
        for b in 0..a {
            let (x, y) = (sig.get(a), sig.get(b));
            assert!(x != y && x != -y || x == 0.0, "{}: signals {a} and {b} are ±equal ({x})", M::NAME);
        }
    }
    let other = M::signals(p.x, p.k, p.u + rng.random_range(0.5..1.5));
    for (k, &uses) in M::SIGNAL_USES_INPUT.iter().enumerate() {
        if !uses {
            assert_eq!(sig.get(k).to_bits(), other.get(k).to_bits(), "{}: signal {k} reads the input", M::NAME);
        }
    }
}

fn regression_on<M: Model>(seed: u64) {
    assert_eq!(M::REGRESSION_ERROR, None, "{}", M::NAME);
    assert!(!M::BLOCKS.is_empty(), "{}: no block", M::NAME);
    let names: Vec<&str> = <M::Regressors as Vector>::NAMES.to_vec();
    assert_eq!(names, layout(M::BLOCKS), "{}: layout", M::NAME);
    assert_eq!(names.len(), M::BLOCKS.iter().map(RegressionBlock::len).sum::<usize>());
    // Every estimate is in exactly one block.
    for q in <M::Params as Vector>::NAMES {
        assert_eq!(M::BLOCKS.iter().filter(|b| b.params.contains(q)).count(), 1, "{}: {q}", M::NAME);
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut points, mut worst) = (0, 0.0f64);
    while points < 500 {
        let p = mild::<M>(&mut rng);
        if !plant_finite(&p) {
            continue;
        }
        points += 1;
        worst = worst.max(regression_error_at(&p, &mut rng));
    }
    eprintln!("{}: regression identity on {points} points, worst relative error {worst:.1e}", M::NAME);
}

#[test]
fn regressors_satisfy_the_regression_identity_on_every_model() {
    regression_on::<Ehs>(1);
    regression_on::<SecondOrder>(2);
    regression_on::<ThirdOrder>(3);
    regression_on::<SecondOrderPlus>(4);
    regression_on::<EhsCoulomb>(5);
    regression_on::<EhsReordered>(6);
    regression_on::<DcMotor>(10);
    regression_on::<Coupled>(11);
}

/// The paper model filters three signals (x2, x3, x4·g) for its 8 regressor values and 2 block
/// states; the DC motor's φ0 of the current equation holds the input.
#[test]
fn distinct_signals_by_name() {
    use controller::model::RegressorSource::{Constant as C, Signal as S};
    assert_eq!(<controller::models::ehs::Signals as Vector>::NAMES, ["x2", "x3", "phi_x3_pa"]);
    let s = |index, negated| S { index, negated };
    assert_eq!(
        <Ehs as Model>::SOURCES,
        [C(0.0), s(1, false), s(0, true), C(-1.0), C(0.0), s(2, false), s(1, true), s(0, true)]
    );
    assert_eq!(<Ehs as Model>::STATE_SIGNALS, [0, 1]);
    assert_eq!(<Ehs as Model>::SIGNAL_USES_INPUT, [false; 3]);
    assert_eq!(<controller::models::dc_motor::Signals as Vector>::NAMES, ["om", "cur", "phi0_cur"]);
    assert_eq!(<DcMotor as Model>::SIGNAL_USES_INPUT, [false, false, true]);
}

#[test]
fn paper_regressors_at_the_bench_scale() {
    let mut rng = StdRng::seed_from_u64(7);
    let mut worst = 0.0f64;
    for _ in 0..500 {
        let (p, _) = bench(&mut rng);
        assert!(plant_finite(&p));
        worst = worst.max(regression_error_at(&p, &mut rng));
    }
    eprintln!("ehs bench: worst relative regression error {worst:.1e}");
}

/// For the paper model: blocks {x2: wa, wb, wc} and {x3: pa, pb, pc}, φ(x2) = (x3, −x2, −1),
/// φ(x3) = (x4·g, −x3, −x2), φ0 = 0; the free function is what the trait returns.
#[test]
fn paper_regressors_by_name() {
    use controller::models::ehs;
    assert_eq!(
        ehs::BLOCKS,
        [
            ehs::Block { states: &["x2"], params: &["wa", "wb", "wc"] },
            ehs::Block { states: &["x3"], params: &["pa", "pb", "pc"] },
        ]
    );
    assert_eq!(<Ehs as Model>::BLOCKS, ehs::BLOCKS);
    assert_eq!(ehs::REGRESSION_ERROR, None);
    let mut rng = StdRng::seed_from_u64(8);
    for _ in 0..100 {
        let (p, _) = bench(&mut rng);
        let (x, k) = (p.x, p.k);
        let phi = ehs::regressors(x, k, p.u);
        assert_eq!(phi, <Ehs as Model>::regressors(x, k, p.u));
        let g = (k.Ps - x.x3 * (k.a * x.x4 / 2.0).tanh()).sqrt();
        assert_eq!((phi.phi0_x2, phi.phi_x2_wa, phi.phi_x2_wb, phi.phi_x2_wc), (0.0, x.x3, -x.x2, -1.0));
        assert_eq!((phi.phi0_x3, phi.phi_x3_pb, phi.phi_x3_pc), (0.0, -x.x3, -x.x2));
        let want = x.x4 * g;
        assert!((phi.phi_x3_pa - want).abs() <= 1e-13 * want.abs(), "{} vs {want}", phi.phi_x3_pa);
    }
}

/// wa² is not φ0 + Σθφ: no regressors, the error names the parameter, the equation and where;
/// the law, the plant, the Jacobians and the monitor are there (and checked below).
#[test]
fn a_model_nonlinear_in_an_estimate_has_law_plant_and_the_error() {
    use controller::models::ehs_wa_squared as m;
    let src = include_str!("fixtures/ehs_wa_squared.model");
    let line = src.lines().position(|l| l.starts_with("dot x2")).unwrap() + 1;
    let err = <EhsWaSquared as Model>::REGRESSION_ERROR.expect("refused");
    assert_eq!(m::REGRESSION_ERROR, Some(err));
    let head = format!(
        "controller/tests/fixtures/ehs_wa_squared.model:{line}:5: equation for `x2` is not linear in the estimated parameter `wa`"
    );
    assert!(err.starts_with(&head), "{err}");
    assert!(<EhsWaSquared as Model>::BLOCKS.is_empty());
    assert_eq!(<m::Regressors as Vector>::N, 0);
    // Its plant is the paper's with wa² for wa, and its law is defined.
    let mut rng = StdRng::seed_from_u64(9);
    for _ in 0..100 {
        let (p, _) = bench(&mut rng);
        let th = m::Params::from_fn(|i| p.th.get(i));
        let th2 = controller::Params { wa: th.wa * th.wa, ..p.th };
        let x = m::State::from_fn(|i| p.x.get(i));
        let k = m::Known::from_fn(|i| p.k.get(i));
        let f = m::plant(x, th, k, p.u);
        let want = Ehs::plant(p.x, th2, p.k, p.u);
        for i in 0..4 {
            assert!((f.get(i) - want.get(i)).abs() <= 1e-12 * want.get(i).abs().max(1.0), "f{}", i + 1);
        }
        let g = m::Gains::from_fn(|i| p.g.get(i));
        let r = m::Reference::from_fn(|i| p.r.get(i));
        assert!(m::law(x, th, k, g, r).u().is_finite());
    }
}

// ---------------------------------------------------------------------------------------------
// Jacobians

/// 4th-order central difference of `g` at step h; also the largest |g| seen (roundoff bound).
fn fd4(g: impl Fn(f64) -> Vec<f64>, h: f64) -> (Vec<f64>, f64) {
    let (p1, m1, p2, m2) = (g(h), g(-h), g(2.0 * h), g(-2.0 * h));
    let mag = p1.iter().chain(&m1).chain(&p2).chain(&m2).fold(1.0f64, |m, v| m.max(v.abs()));
    ((0..p1.len()).map(|i| (8.0 * (p1[i] - m1[i]) - (p2[i] - m2[i])) / (12.0 * h)).collect(), mag)
}

/// The Jacobian at `p` against central differences of `plant`, step `h[j]` for x_j and `h[n]`
/// for u. The difference at h/2 is compared, its truncation error bounded by how far it is from
/// the one at h (≈ 15 times that error for a smooth f): near a sqrt's domain boundary f bends
/// fast, and a fixed step is not accurate there. Returns the worst error as a fraction of the
/// allowed one.
fn jacobian_at<M: Model>(p: &Point<M>, h: &[f64]) -> f64 {
    let n = M::ORDER;
    let jac = M::jacobian(p.x, p.th, p.k, p.u);
    let plant = |x: M::State, u: f64| -> Vec<f64> {
        let f = M::plant(x, p.th, p.k, u);
        (0..n).map(|i| f.get(i)).collect()
    };
    let mut worst = 0.0f64;
    for c in 0..=n {
        let along = |s: f64| {
            let mut x = p.x;
            if c < n {
                x.set(c, x.get(c) + s);
                plant(x, p.u)
            } else {
                plant(x, p.u + s)
            }
        };
        let (coarse, _) = fd4(along, h[c]);
        let (fd, mag) = fd4(along, h[c] / 2.0);
        let wrt = if c < n { M::State::NAMES[c] } else { M::INPUT };
        for (i, fd) in fd.into_iter().enumerate() {
            let exact = if c < n { jac.dfdx(i, c) } else { jac.dfdu(i) };
            // Truncation O(h⁴), bounded by the step halving; roundoff of the stencil ≈ 3·ε·max|f|/h.
            let allowed = 1e-6 * exact.abs() + (coarse[i] - fd).abs() + 30.0 * 3.0 * f64::EPSILON * mag / (h[c] / 2.0);
            let err = (fd - exact).abs();
            assert!(err <= allowed, "{}: ∂f{}/∂{wrt} = {exact}, fd {fd} (at h: {})", M::NAME, i + 1, coarse[i]);
            worst = worst.max(err / allowed);
        }
    }
    // Strict feedback, and the flat form.
    for i in 0..n {
        for j in i + 2..n {
            assert_eq!(jac.dfdx(i, j), 0.0, "{}: ∂f{}/∂x{}", M::NAME, i + 1, j + 1);
        }
        if i + 1 < n {
            assert_eq!(jac.dfdu(i), 0.0);
        }
    }
    let (mut dfdx, mut dfdu) = (vec![f64::NAN; n * n], vec![f64::NAN; n]);
    M::jacobian_into(p.x, p.th, p.k, p.u, &mut dfdx, &mut dfdu);
    for i in 0..n {
        for j in 0..n {
            assert_eq!(dfdx[i * n + j].to_bits(), jac.dfdx(i, j).to_bits());
        }
        assert_eq!(dfdu[i].to_bits(), jac.dfdu(i).to_bits());
    }
    assert!(jac.dfdx(n, 0).is_nan() && jac.dfdx(0, n).is_nan() && jac.dfdu(n).is_nan());
    worst
}

fn jacobian_on<M: Model>(seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut points, mut worst) = (0, 0.0f64);
    while points < 200 {
        let p = mild::<M>(&mut rng);
        if !plant_finite(&p) {
            continue;
        }
        points += 1;
        let h: Vec<f64> = (0..M::ORDER).map(|j| p.x.get(j)).chain([p.u]).map(|v| 1e-3 * v.abs().max(1.0)).collect();
        worst = worst.max(jacobian_at(&p, &h));
    }
    eprintln!("{}: Jacobians on {points} points, worst {worst:.1e} of the allowed error", M::NAME);
}

#[test]
fn jacobians_match_central_differences_of_the_plant_on_every_model() {
    jacobian_on::<Ehs>(11);
    jacobian_on::<SecondOrder>(12);
    jacobian_on::<ThirdOrder>(13);
    jacobian_on::<SecondOrderPlus>(14);
    jacobian_on::<EhsCoulomb>(15);
    jacobian_on::<EhsReordered>(16);
    jacobian_on::<EhsWaSquared>(17);
}

#[test]
fn paper_jacobian_at_the_bench_scale_and_by_name() {
    use controller::models::ehs;
    let mut rng = StdRng::seed_from_u64(18);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let (p, a) = bench(&mut rng);
        // Steps well inside each state's scale: the sigmoid in x4 is a·x4 steep.
        let h = [1e-3, 1e-2, 1e-2, 1e-3 / a, 1e-2];
        worst = worst.max(jacobian_at(&p, &h));
        let jac = ehs::jacobian(p.x, p.th, p.k, p.u);
        assert_eq!(jac, <Ehs as Model>::jacobian(p.x, p.th, p.k, p.u));
        let (th, k) = (p.th, p.k);
        assert_eq!(jac.dfdx[0], [0.0, 1.0, 0.0, 0.0]);
        assert_eq!(jac.dfdx[1], [0.0, -th.wb, th.wa, 0.0]);
        assert_eq!((jac.dfdx[2][0], jac.dfdx[2][1]), (0.0, -th.pc));
        assert_eq!(jac.dfdx[3], [0.0, 0.0, 0.0, -k.ra]);
        assert_eq!(jac.dfdu, [0.0, 0.0, 0.0, k.rb]);
    }
    eprintln!("ehs bench: Jacobians, worst {worst:.1e} of the allowed error");
}

// ---------------------------------------------------------------------------------------------
// Lyapunov monitor

/// At `p` (its u ignored first): V against Σe²/(2ρ) of the law's errors; V̇ at the law's u
/// against −Σe²; V̇ at `p.u` against −Σe² + (eₙ/ρₙ)·D·(u − u_law) and against a central
/// difference of V along the straight line (x + s·f(x, u), r_k + s·r_(k+1)), whose derivative
/// at s = 0 is V̇. `weights` scale |f_i| in the step. None where D ≈ 0 or u is not finite;
/// else (identity error relative to Σe², fd error / allowed).
fn monitor_at<M: Model>(p: &Point<M>, weights: &[f64]) -> Option<(f64, f64)> {
    let n = M::ORDER;
    let law = M::law(p.x, p.th, p.k, p.g, p.r);
    let (u_law, d) = (law.u(), law.d());
    if !u_law.is_finite() || d.abs() < 1e-3 * law.d0().abs() {
        return None;
    }
    let e: Vec<f64> = (0..n).map(|i| law.e(i)).collect();
    let rho: Vec<f64> = (0..n).map(|i| p.g.get(i)).collect();
    let sum_e2: f64 = e.iter().map(|e| e * e).sum();
    let v: f64 = e.iter().zip(&rho).map(|(e, r)| e * e / (2.0 * r)).sum();

    let at_law = M::lyapunov(p.x, p.th, p.k, p.g, p.r, u_law);
    assert!((at_law.v - v).abs() <= 1e-13 * v, "{}: V = {} but Σe²/2ρ = {v}", M::NAME, at_law.v);
    let identity = (at_law.v_dot + sum_e2).abs() / sum_e2;
    assert!(identity <= 1e-9, "{}: V̇ = {} at the law's u but −Σe² = {}", M::NAME, at_law.v_dot, -sum_e2);

    let mon = M::lyapunov(p.x, p.th, p.k, p.g, p.r, p.u);
    assert_eq!(mon.v, at_law.v, "V does not read u");
    let slope = e[n - 1] / rho[n - 1] * d * (p.u - u_law);
    let affine = -sum_e2 + slope;
    assert!(
        (mon.v_dot - affine).abs() <= 1e-9 * (sum_e2 + slope.abs()),
        "{}: V̇(u) = {} but −Σe² + (eₙ/ρₙ)·D·Δu = {affine}",
        M::NAME,
        mon.v_dot
    );

    let f = M::plant(p.x, p.th, p.k, p.u);
    let h = 1e-4 / (1.0 + (0..n).map(|i| f.get(i).abs() * weights[i]).sum::<f64>());
    let (fd, mag) = fd4(
        |s| {
            let x = M::State::from_fn(|i| p.x.get(i) + s * f.get(i));
            let r = M::Reference::from_fn(|k| p.r.get(k) + if k < n { s * p.r.get(k + 1) } else { 0.0 });
            vec![M::lyapunov(x, p.th, p.k, p.g, r, p.u).v]
        },
        h,
    );
    let allowed = 1e-6 * mon.v_dot.abs() + 30.0 * 3.0 * f64::EPSILON * mag / h;
    let err = (fd[0] - mon.v_dot).abs();
    assert!(err <= allowed, "{}: V̇ = {} but along the flow {}", M::NAME, mon.v_dot, fd[0]);
    Some((identity, err / allowed))
}

fn monitor_on<M: Model>(seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut points, mut tries, mut worst_id, mut worst_fd) = (0, 0, 0.0f64, 0.0f64);
    let weights = vec![1.0; M::ORDER];
    while points < 200 {
        tries += 1;
        assert!(tries < 4000, "{}: too few usable points", M::NAME);
        let p = mild::<M>(&mut rng);
        if !plant_finite(&p) {
            continue;
        }
        if let Some((id, fd)) = monitor_at(&p, &weights) {
            points += 1;
            worst_id = worst_id.max(id);
            worst_fd = worst_fd.max(fd);
        }
    }
    eprintln!(
        "{}: monitor on {points} points, worst |V̇ + Σe²|/Σe² {worst_id:.1e}, fd {worst_fd:.1e} of allowed",
        M::NAME
    );
}

#[test]
fn lyapunov_monitor_on_every_model() {
    monitor_on::<Ehs>(21);
    monitor_on::<SecondOrder>(22);
    monitor_on::<ThirdOrder>(23);
    monitor_on::<SecondOrderPlus>(24);
    monitor_on::<EhsCoulomb>(25);
    monitor_on::<EhsReordered>(26);
    monitor_on::<EhsWaSquared>(27);
    monitor_on::<DcMotor>(28);
}

#[test]
fn paper_lyapunov_monitor_at_the_bench_scale() {
    use controller::models::ehs;
    let mut rng = StdRng::seed_from_u64(28);
    let (mut points, mut worst_id, mut worst_fd) = (0, 0.0f64, 0.0f64);
    while points < 400 {
        let (p, a) = bench(&mut rng);
        assert_eq!(
            ehs::lyapunov(p.x, p.th, p.k, p.g, p.r, p.u),
            <Ehs as Model>::lyapunov(p.x, p.th, p.k, p.g, p.r, p.u)
        );
        if let Some((id, fd)) = monitor_at(&p, &[1.0, 1.0, 0.1, a]) {
            points += 1;
            worst_id = worst_id.max(id);
            worst_fd = worst_fd.max(fd);
        }
    }
    eprintln!(
        "ehs bench: monitor on {points} points, worst |V̇ + Σe²|/Σe² {worst_id:.1e}, fd {worst_fd:.1e} of allowed"
    );
}
