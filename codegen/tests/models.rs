//! Every model's own closed-loop identity (law.md, "the same recipe works for any strict-feedback
//! chain"): with the estimates equal to the true parameters,
//!
//!   ė_i = −(ρ_i/ρ_{i−1})·b_{i−1}·e_{i−1} − ρ_i·e_i + b_i·e_{i+1}      (b_0 e_0 = 0, no e_{n+1})
//!
//! checked with 4th-order finite differences of e along the plant flow (as tests/identity.rs does
//! for the paper model). The b_i are computed by hand from each model's equations, not taken from
//! the law, and law.b is checked against them; D = ∂(last equation)/∂u is checked against
//! ∂f_n/∂u·(1 − ∂α_{n−1}/∂x_n) with the partial by finite differences (and a closed form where one
//! is short).
mod common;
use codegen::Derived;
use common::*;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::path::PathBuf;

/// Looks a parameter up by name.
type P<'a> = &'a dyn Fn(&str) -> f64;

/// D in closed form from (x, α values, parameters).
type ClosedD = fn(&[f64], &[f64], P) -> f64;

struct Spec {
    file: PathBuf,
    /// Estimated and known parameter values (estimates = true values).
    params: &'static [(&'static str, f64)],
    /// Random gains ρ_i.
    gains: fn(&mut StdRng) -> Vec<f64>,
    /// A random state where the model is defined.
    state: fn(&mut StdRng) -> Vec<f64>,
    /// b_1 … b_{n−1} by hand from the model file.
    hand_b: fn(&[f64], P) -> Vec<f64>,
    /// ∂f_n/∂u by hand.
    input_gain: fn(P) -> f64,
    /// Closed-form D where it is short: (x, α values, params).
    closed_d: Option<ClosedD>,
    /// Weights of |f_i| in the finite-difference step (stiff directions get a smaller step).
    step_weights: fn(P) -> Vec<f64>,
    /// Reference amplitude and angular frequencies.
    reference: (f64, f64, f64),
}

/// r(t + δ) = A·sin(w1 (t + δ)) + (A/3)·cos(w2 (t + δ)) and its derivatives r_0 … r_n. The
/// offset δ enters through the angle-addition formulas, so that for a tiny δ the finite
/// differences see δ exactly (t + δ and w·(t + δ) would round by ε·t, which is 1e-6 of δ = 1e-10).
fn reference(spec: &Spec, n: usize, t: f64, delta: f64) -> Vec<f64> {
    let (a, w1, w2) = spec.reference;
    let half_pi = std::f64::consts::FRAC_PI_2;
    let shifted_sin = |w: f64, phase: f64| {
        let (s0, c0) = (w * t + phase).sin_cos();
        let (sd, cd) = (w * delta).sin_cos();
        s0 * cd + c0 * sd
    };
    (0..=n)
        .map(|k| {
            let k = k as f64;
            a * w1.powf(k) * shifted_sin(w1, k * half_pi) + a / 3.0 * w2.powf(k) * shifted_sin(w2, (k + 1.0) * half_pi)
        })
        .collect()
}

fn symbols(d: &Derived, x: &[f64], params: &[(&str, f64)], gains: &[f64], r: &[f64]) -> Vec<f64> {
    let mut v: Vec<(String, f64)> = Vec::new();
    for (s, val) in d.model.states.iter().zip(x) {
        v.push((s.name.clone(), *val));
    }
    v.push((d.model.input.name.clone(), 0.0));
    for (n, val) in params {
        v.push((n.to_string(), *val));
    }
    for (g, val) in d.model.gains.iter().zip(gains) {
        v.push((g.name.clone(), *val));
    }
    for (k, val) in r.iter().enumerate() {
        v.push((format!("r{k}"), *val));
    }
    let borrowed: Vec<(&str, f64)> = v.iter().map(|(n, x)| (n.as_str(), *x)).collect();
    let out = env(d, &borrowed);
    assert!(out.iter().all(|x| !x.is_nan()), "a symbol has no value: {:?}", d.arena.symbols());
    out
}

fn fd4(g: impl Fn(f64) -> Vec<f64>, h: f64) -> (Vec<f64>, f64) {
    let (p1, m1, p2, m2) = (g(1.0), g(-1.0), g(2.0), g(-2.0));
    let mag = p2.iter().chain(&m2).fold(1.0f64, |m, v| m.max(v.abs()));
    ((0..p1.len()).map(|i| (8.0 * (p1[i] - m1[i]) - (p2[i] - m2[i])) / (12.0 * h)).collect(), mag)
}

struct Outcome {
    points: usize,
    worst_identity: f64,
    worst_d: f64,
}

fn check(spec: &Spec, seed: u64, points: usize) -> Outcome {
    let d = derive_file(&spec.file);
    let n = d.model.order();
    let param =
        |name: &str| spec.params.iter().find(|p| p.0 == name).unwrap_or_else(|| panic!("no parameter {name}")).1;
    let param: P = &param;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = Outcome { points: 0, worst_identity: 0.0, worst_d: 0.0 };
    let mut tries = 0;
    while out.points < points {
        tries += 1;
        assert!(tries < 20 * points, "{}: too few usable points", spec.file.display());
        let t: f64 = rng.random_range(0.0..2.0);
        let x = (spec.state)(&mut rng);
        let rho = (spec.gains)(&mut rng);
        let r = reference(spec, n, t, 0.0);
        let syms = symbols(&d, &x, spec.params, &rho, &r);
        let ev = eval(&d, &syms);
        if !ev.u.is_finite() || ev.d.abs() < 1e-3 * (spec.input_gain)(param).abs() {
            continue;
        }
        out.points += 1;

        // b_i: the law's against the hand values.
        let hb = (spec.hand_b)(&x, param);
        assert_eq!(ev.b.len(), n - 1);
        for (i, (law_b, hand_b)) in ev.b.iter().zip(&hb).enumerate() {
            assert!(
                (law_b - hand_b).abs() <= 1e-13 * hand_b.abs().max(1e-300),
                "{}: b{} = {law_b} but by hand {hand_b} at x = {x:?}",
                spec.file.display(),
                i + 1,
            );
        }

        // The identity, by finite differences along the flow x + s·h·f(x, u_law), r(t + s·h).
        let w = (spec.step_weights)(param);
        let h = 1e-4 / (1.0 + (0..n).map(|i| ev.f[i].abs() * w[i]).sum::<f64>());
        let at = |s: f64| {
            let xs: Vec<f64> = (0..n).map(|i| x[i] + s * h * ev.f[i]).collect();
            eval(&d, &symbols(&d, &xs, spec.params, &rho, &reference(spec, n, t, s * h))).e
        };
        let (edot, mag) = fd4(at, h);
        let e = &ev.e;
        for i in 0..n {
            let mut ae = -rho[i] * e[i];
            if i > 0 {
                ae -= rho[i] / rho[i - 1] * hb[i - 1] * e[i - 1];
            }
            if i + 1 < n {
                ae += hb[i] * e[i + 1];
            }
            // Truncation is O(h⁴); roundoff of the stencil is ≈ 3·ε·max|e|/h.
            let roundoff = 3.0 * f64::EPSILON * mag / h;
            let err = (edot[i] - ae).abs();
            let allowed = 1e-6 * ae.abs().max(edot[i].abs()) + 30.0 * roundoff;
            out.worst_identity = out.worst_identity.max(err / allowed);
            assert!(
                err <= allowed,
                "{}: ė{} by finite differences {} vs A·e {} (allowed {allowed:e}) at x = {x:?}, ρ = {rho:?}",
                spec.file.display(),
                i + 1,
                edot[i],
                ae
            );
        }

        // D = ∂f_n/∂u · (1 − ∂α_{n−1}/∂x_n), the partial by finite differences of the law's α.
        let xn = x[n - 1];
        let hx = 1e-4 * xn.abs().max(1e-2);
        let alpha_at = |s: f64| {
            let mut xs = x.clone();
            xs[n - 1] = xn + s * hx;
            vec![eval(&d, &symbols(&d, &xs, spec.params, &rho, &r)).alpha[n - 2]]
        };
        let (da, amag) = fd4(alpha_at, hx);
        let d_fd = (spec.input_gain)(param) * (1.0 - da[0]);
        let roundoff = 3.0 * f64::EPSILON * amag / hx * (spec.input_gain)(param).abs();
        let err = (ev.d - d_fd).abs();
        let allowed = 1e-6 * ev.d.abs() + 30.0 * roundoff;
        out.worst_d = out.worst_d.max(err / allowed);
        assert!(
            err <= allowed,
            "{}: D = {} but ∂f_n/∂u·(1 − ∂α/∂x_n) = {d_fd} at x = {x:?}",
            spec.file.display(),
            ev.d
        );
        if let Some(cd) = spec.closed_d {
            let want = cd(&x, &ev.alpha, param);
            assert!(
                (ev.d - want).abs() <= 1e-12 * want.abs(),
                "{}: D = {} but the closed form gives {want} at x = {x:?}",
                spec.file.display(),
                ev.d
            );
        }
    }
    out
}

fn models(name: &str) -> PathBuf {
    models_dir().join(name)
}

fn second_order() -> Spec {
    // dot q = w;  dot w = −k·sin(q) − c·w + m·u
    Spec {
        file: models("second_order.model"),
        params: &[("k", 9.81), ("c", 0.4), ("m", 2.5)],
        gains: |rng| vec![rng.random_range(0.5..20.0), rng.random_range(0.5..50.0)],
        state: |rng| vec![rng.random_range(-3.0..3.0), rng.random_range(-10.0..10.0)],
        hand_b: |_, _| vec![1.0],
        input_gain: |p| p("m"),
        // α1 = r1 − ρ1·(q − r0) does not contain w, so D = m.
        closed_d: Some(|_, _, p| p("m")),
        step_weights: |_| vec![1.0, 1.0],
        reference: (1.0, 3.0, 5.0),
    }
}

fn third_order() -> Spec {
    // dot th = om;  dot om = kt·cur·(1 + s·cur²) − bf·om;
    // dot cur = (v − ke·om·exp(−0.1·om²) − 2·cur)/lind
    Spec {
        file: models("third_order.model"),
        params: &[("kt", 1.7), ("bf", 0.3), ("ke", 0.8), ("s", 0.25), ("lind", 0.05)],
        gains: |rng| vec![rng.random_range(0.5..20.0), rng.random_range(0.5..30.0), rng.random_range(1.0..200.0)],
        state: |rng| vec![rng.random_range(-3.0..3.0), rng.random_range(-6.0..6.0), rng.random_range(-4.0..4.0)],
        hand_b: |x, p| vec![1.0, p("kt") * (1.0 + p("s") * x[2] * x[2])],
        input_gain: |p| 1.0 / p("lind"),
        // α2 = N(th, om, r)/b2(cur) with b2 = kt(1 + s·cur²), so ∂α2/∂cur = −α2·2s·cur/(1 + s·cur²)
        // and D = (1/lind)·(1 + α2·2s·cur/(1 + s·cur²)).
        closed_d: Some(|x, a, p| {
            let (s, cur) = (p("s"), x[2]);
            (1.0 + a[1] * 2.0 * s * cur / (1.0 + s * cur * cur)) / p("lind")
        }),
        step_weights: |_| vec![1.0, 1.0, 1.0],
        reference: (1.0, 2.0, 3.5),
    }
}

fn fifth_order() -> Spec {
    // See tests/fixtures/fifth_order.model.
    Spec {
        file: fixtures_dir().join("fifth_order.model"),
        params: &[("p1", 2.0), ("p2", 0.7), ("p3", 1.3), ("c1", 1.0), ("c2", 4.0)],
        gains: |rng| (0..5).map(|_| rng.random_range(0.5..8.0)).collect(),
        state: |rng| (0..5).map(|_| rng.random_range(-1.5..1.5)).collect(),
        hand_b: |x, p| {
            vec![1.0 + 0.5 * x[0].sin(), p("p1"), (0.2 * x[2]).exp(), (p("c1") + x[3] * x[3]).sqrt() + 0.3 * x[4].cos()]
        },
        input_gain: |p| p("c2"),
        closed_d: None,
        step_weights: |_| vec![1.0; 5],
        reference: (0.5, 1.0, 1.7),
    }
}

fn paper() -> Spec {
    // law.md, eq. 10: b1 = 1, b2 = wa, b3 = pa·g(x3, x4); D = rb·(1 − ∂α3/∂x4).
    Spec {
        file: models("ehs.model"),
        params: &[
            ("wa", 30.0),
            ("wb", 2.0),
            ("wc", 2.0),
            ("pa", 4.63e5),
            ("pb", 14.0),
            ("pc", 420.0),
            ("ra", 50.0),
            ("rb", 1.325),
            ("Ps", 70.0),
            ("a", 300.0),
        ],
        gains: |rng| vec![50.0, 150.0, rng.random_range(100.0..2000.0), rng.random_range(1e-4..1e-2)],
        state: |rng| {
            vec![
                rng.random_range(-7.0..7.0),
                rng.random_range(-60.0..60.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-0.2..0.2),
            ]
        },
        hand_b: |x, p| {
            let g = (p("Ps") - x[2] * (p("a") * x[3] / 2.0).tanh()).sqrt();
            vec![1.0, p("wa"), p("pa") * g]
        },
        input_gain: |p| p("rb"),
        closed_d: None,
        step_weights: |p| vec![1.0, 1.0, 0.1, p("a")],
        reference: (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI),
    }
}

#[test]
fn second_order_identity_b_and_d() {
    let o = check(&second_order(), 11, 300);
    eprintln!(
        "second_order: {} points, worst identity {:.2e}, worst D {:.2e} (of allowed)",
        o.points, o.worst_identity, o.worst_d
    );
}

#[test]
fn third_order_identity_b_and_d() {
    let o = check(&third_order(), 12, 300);
    eprintln!(
        "third_order: {} points, worst identity {:.2e}, worst D {:.2e} (of allowed)",
        o.points, o.worst_identity, o.worst_d
    );
}

#[test]
fn fifth_order_identity_b_and_d() {
    let o = check(&fifth_order(), 13, 200);
    eprintln!(
        "fifth_order: {} points, worst identity {:.2e}, worst D {:.2e} (of allowed)",
        o.points, o.worst_identity, o.worst_d
    );
}

#[test]
fn paper_model_b_and_d() {
    let o = check(&paper(), 14, 200);
    eprintln!(
        "ehs: {} points, worst identity {:.2e}, worst D {:.2e} (of allowed)",
        o.points, o.worst_identity, o.worst_d
    );
}

/// 1-based line of the first line containing `needle`.
fn line_of(src: &str, needle: &str) -> usize {
    src.lines().position(|l| l.contains(needle)).unwrap_or_else(|| panic!("no `{needle}`")) + 1
}

#[test]
fn last_equation_not_affine_in_the_input_is_rejected() {
    let cases = [
        ("second_order.model", "m * u", "m * u * u", "dot w", "`w`", "`u`"),
        ("second_order.model", "m * u", "m * tanh(u)", "dot w", "`w`", "`u`"),
        ("second_order.model", "m * u", "m / (1.0 + u * u)", "dot w", "`w`", "`u`"),
        ("third_order.model", "(v - ke", "(v * v - ke", "dot cur", "`cur`", "`v`"),
        ("third_order.model", "(v - ke", "(exp(v) - ke", "dot cur", "`cur`", "`v`"),
        ("ehs.model", "rb * u", "rb * sigm(u)", "dot x4", "`x4`", "`u`"),
    ];
    for (file, from, to, eq, state, input) in cases {
        let src = std::fs::read_to_string(models(file)).unwrap();
        assert!(src.contains(from));
        let bad = src.replacen(from, to, 1);
        let label = format!("{file} with {to}");
        let err = match Derived::from_source(&label, &bad) {
            Ok(_) => panic!("{label}: accepted"),
            Err(e) => e,
        };
        // The error names the equation and points at it: `dot <state>` → column 5.
        assert_eq!((err.loc.line, err.loc.column), (line_of(&bad, eq), 5), "{err}");
        assert!(err.message.contains(state) && err.message.contains(input), "{err}");
        assert!(err.message.contains("not affine"), "{err}");
        assert_eq!(err.to_string(), format!("{label}:{}:5: {}", err.loc.line, err.message));
    }
}

/// law.md: "b_i collects the terms that carry x_{i+1} as a factor (b_i may itself depend on
/// x_{i+1})". cur³ carries cur as a factor: third_order.model with its torque term multiplied out
/// is the same chain and must give the same law.
#[test]
fn powers_of_the_next_state_are_factors() {
    let expanded = fixtures_dir().join("third_order_expanded.model");
    let src = std::fs::read_to_string(&expanded).unwrap();
    let d = Derived::from_source("third_order_expanded.model", &src).unwrap_or_else(|e| panic!("rejected: {e}"));
    let o = check(&Spec { file: expanded, ..third_order() }, 15, 100);
    assert_eq!(o.points, 100);
    // And the same u as the factored file.
    let f = derive_file(&models("third_order.model"));
    let spec = third_order();
    let mut rng = StdRng::seed_from_u64(16);
    for _ in 0..100 {
        let x = (spec.state)(&mut rng);
        let rho = (spec.gains)(&mut rng);
        let r = reference(&spec, 3, rng.random_range(0.0..2.0), 0.0);
        let a = eval(&d, &symbols(&d, &x, spec.params, &rho, &r)).u;
        let b = eval(&f, &symbols(&f, &x, spec.params, &rho, &r)).u;
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "u {a} vs {b}");
    }
    // x2·x2 is a product with the factor x2 (b1 = x2).
    let sq = std::fs::read_to_string(fixtures_dir().join("square_factor.model")).unwrap();
    let d = Derived::from_source("square_factor.model", &sq).unwrap_or_else(|e| panic!("rejected: {e}"));
    let syms = symbols(&d, &[0.3, -1.7], &[("p", 1.0), ("k", 2.0)], &[1.0, 1.0], &[0.0, 0.0, 0.0]);
    assert_eq!(eval(&d, &syms).b, vec![-1.7]);
}
