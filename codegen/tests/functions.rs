//! The arena's calculus, checked numerically: the symbolic derivative of every supported function
//! (and of compositions) against central finite differences, the numerically careful derivative of
//! tanh where 1 − tanh² has cancelled to 0, and a few canonical-form properties.
use codegen::schedule::schedule;
use codegen::{Arena, Func, Id};

/// A one-variable expression, built in a fresh arena over the symbol `x`.
type Build = fn(&mut Arena, Id) -> Id;

struct Case {
    name: &'static str,
    build: Build,
    /// The same function written with std, to check the arena's evaluation too.
    reference: fn(f64) -> f64,
    points: &'static [f64],
}

/// The constant value of an expression built in `ar` (None if it did not fold).
fn konst(ar: &mut Arena, build: impl FnOnce(&mut Arena) -> Id) -> Option<f64> {
    let id = build(ar);
    ar.as_const(id)
}

fn is_zero(ar: &mut Arena, build: impl FnOnce(&mut Arena) -> Id) -> bool {
    konst(ar, build) == Some(0.0)
}

fn c(ar: &mut Arena, v: f64) -> Id {
    ar.num(v)
}

const CASES: &[Case] = &[
    Case {
        name: "sqrt(x)",
        build: |ar, x| ar.call(Func::Sqrt, x),
        reference: f64::sqrt,
        points: &[0.05, 0.3, 1.0, 2.5, 10.0, 400.0],
    },
    Case {
        name: "exp(x)",
        build: |ar, x| ar.call(Func::Exp, x),
        reference: f64::exp,
        points: &[-3.0, -0.4, 0.0, 0.7, 3.0],
    },
    Case {
        name: "ln(x)",
        build: |ar, x| ar.call(Func::Ln, x),
        reference: f64::ln,
        points: &[0.02, 0.2, 1.0, 3.3, 50.0],
    },
    Case {
        name: "sin(x)",
        build: |ar, x| ar.call(Func::Sin, x),
        reference: f64::sin,
        points: &[-2.0, 0.0, 0.5, 1.25, 3.0],
    },
    Case {
        name: "cos(x)",
        build: |ar, x| ar.call(Func::Cos, x),
        reference: f64::cos,
        points: &[-2.0, 0.0, 0.5, 1.25, 3.0],
    },
    Case {
        name: "tanh(x)",
        build: |ar, x| ar.call(Func::Tanh, x),
        reference: f64::tanh,
        points: &[-3.0, -0.3, 0.0, 0.8, 2.0, 5.0],
    },
    Case {
        name: "sech2(x)",
        build: |ar, x| ar.call(Func::Sech2, x),
        reference: |x| 1.0 / (x.cosh() * x.cosh()),
        points: &[-3.0, -0.3, 0.0, 0.8, 2.0],
    },
    Case {
        name: "powi(x, 2)",
        build: |ar, x| ar.pow(x, 2),
        reference: |x| x * x,
        points: &[-2.0, -0.5, 0.0, 0.3, 4.0],
    },
    Case {
        name: "powi(x, 3)",
        build: |ar, x| ar.pow(x, 3),
        reference: |x| x * x * x,
        points: &[-2.0, -0.5, 0.0, 0.3, 4.0],
    },
    Case { name: "powi(x, 7)", build: |ar, x| ar.pow(x, 7), reference: |x| x.powi(7), points: &[-1.3, 0.5, 1.1] },
    Case { name: "powi(x, -1)", build: |ar, x| ar.pow(x, -1), reference: |x| 1.0 / x, points: &[-2.0, -0.5, 0.3, 4.0] },
    Case {
        name: "powi(x, -2)",
        build: |ar, x| ar.pow(x, -2),
        reference: |x| 1.0 / (x * x),
        points: &[-2.0, -0.5, 0.3, 4.0],
    },
    Case { name: "powi(x, -5)", build: |ar, x| ar.pow(x, -5), reference: |x| x.powi(-5), points: &[-2.0, 0.7, 4.0] },
    Case {
        name: "sqrt(1 + x^2)",
        build: |ar, x| {
            let one = c(ar, 1.0);
            let x2 = ar.pow(x, 2);
            let s = ar.add(&[one, x2]);
            ar.call(Func::Sqrt, s)
        },
        reference: |x| (1.0 + x * x).sqrt(),
        points: &[-3.0, 0.0, 0.4, 2.0],
    },
    Case {
        name: "exp(sin(x))",
        build: |ar, x| {
            let s = ar.call(Func::Sin, x);
            ar.call(Func::Exp, s)
        },
        reference: |x| x.sin().exp(),
        points: &[-2.0, 0.0, 0.9, 2.5],
    },
    Case {
        name: "ln(2 + cos(3x))",
        build: |ar, x| {
            let three = c(ar, 3.0);
            let tx = ar.mul(&[three, x]);
            let co = ar.call(Func::Cos, tx);
            let two = c(ar, 2.0);
            let s = ar.add(&[two, co]);
            ar.call(Func::Ln, s)
        },
        reference: |x| (2.0 + (3.0 * x).cos()).ln(),
        points: &[-1.0, 0.0, 0.3, 1.7],
    },
    Case {
        name: "tanh(x^3 / 2)",
        build: |ar, x| {
            let x3 = ar.pow(x, 3);
            let half = c(ar, 0.5);
            let y = ar.mul(&[half, x3]);
            ar.call(Func::Tanh, y)
        },
        reference: |x| (x * x * x / 2.0).tanh(),
        points: &[-1.2, 0.0, 0.5, 1.1],
    },
    Case {
        name: "powi(sin(x), -2)",
        build: |ar, x| {
            let s = ar.call(Func::Sin, x);
            ar.pow(s, -2)
        },
        reference: |x| 1.0 / (x.sin() * x.sin()),
        points: &[-2.0, 0.4, 1.0, 2.5],
    },
    Case {
        name: "sqrt(exp(x)) * ln(1 + x^2)",
        build: |ar, x| {
            let e = ar.call(Func::Exp, x);
            let s = ar.call(Func::Sqrt, e);
            let one = c(ar, 1.0);
            let x2 = ar.pow(x, 2);
            let a = ar.add(&[one, x2]);
            let l = ar.call(Func::Ln, a);
            ar.mul(&[s, l])
        },
        reference: |x| x.exp().sqrt() * (1.0 + x * x).ln(),
        points: &[-1.5, 0.2, 1.0, 2.2],
    },
    Case {
        name: "(x + 1) / (x^2 + 1)",
        build: |ar, x| {
            let one = c(ar, 1.0);
            let n = ar.add(&[x, one]);
            let x2 = ar.pow(x, 2);
            let d = ar.add(&[x2, one]);
            ar.div(n, d)
        },
        reference: |x| (x + 1.0) / (x * x + 1.0),
        points: &[-2.0, -0.5, 0.0, 1.3],
    },
    Case {
        name: "x * sech2(2x) - cos(x) * sqrt(x)",
        build: |ar, x| {
            let two = c(ar, 2.0);
            let tx = ar.mul(&[two, x]);
            let s = ar.call(Func::Sech2, tx);
            let a = ar.mul(&[x, s]);
            let co = ar.call(Func::Cos, x);
            let sq = ar.call(Func::Sqrt, x);
            let b = ar.mul(&[co, sq]);
            ar.sub(a, b)
        },
        reference: |x| x / ((2.0 * x).cosh().powi(2)) - x.cos() * x.sqrt(),
        points: &[0.1, 0.6, 1.4, 3.0],
    },
    Case {
        name: "sqrt(5 - x * tanh(x))  (the paper's g)",
        build: |ar, x| {
            let t = ar.call(Func::Tanh, x);
            let xt = ar.mul(&[x, t]);
            let five = c(ar, 5.0);
            let a = ar.sub(five, xt);
            ar.call(Func::Sqrt, a)
        },
        reference: |x| (5.0 - x * x.tanh()).sqrt(),
        points: &[-1.5, 0.0, 0.7, 2.0],
    },
];

/// 4th-order central difference of `f` at `x`.
fn fd(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
    (8.0 * (f(x + h) - f(x - h)) - (f(x + 2.0 * h) - f(x - 2.0 * h))) / (12.0 * h)
}

/// Checks d/dx and d²/dx² of every case against finite differences; returns the worst ratio
/// error/allowed seen. `fd_of` computes the finite difference that the symbolic value must match.
fn check_derivatives(tolerance: f64) -> Vec<String> {
    let mut failures = Vec::new();
    for case in CASES {
        let mut ar = Arena::new();
        let x = ar.sym("x");
        let f = (case.build)(&mut ar, x);
        let d1 = ar.diff(f, x);
        let d2 = ar.diff(d1, x);
        for &p in case.points {
            // The arena evaluates the function itself correctly.
            let v = ar.eval(f, &[p]);
            let r = (case.reference)(p);
            if (v - r).abs() > 1e-14 * r.abs().max(1.0) {
                failures.push(format!("{}: value at {p}: arena {v} vs std {r}", case.name));
            }
            // Step: small against the scale of x, but not so small that roundoff dominates.
            let h = 1e-3 * p.abs().clamp(0.05, 1.0);
            let g = |y: f64| ar.eval(f, &[y]);
            let g1 = |y: f64| ar.eval(d1, &[y]);
            for (order, sym, num) in [(1, ar.eval(d1, &[p]), fd(g, p, h)), (2, ar.eval(d2, &[p]), fd(g1, p, h))] {
                // Roundoff of the stencil: ≈ ε·max|g|/h; truncation O(h⁴) is below 1e-11 here.
                let scale = if order == 1 { r.abs() } else { ar.eval(d1, &[p]).abs() };
                let allowed = tolerance * sym.abs().max(1e-3) + 20.0 * f64::EPSILON * scale.max(1.0) / h;
                if (sym - num).abs() > allowed || (sym - num).is_nan() {
                    failures.push(format!(
                        "{}: d^{order}/dx^{order} at x = {p}: symbolic {sym:e} vs finite difference {num:e} (allowed {allowed:e})",
                        case.name
                    ));
                }
            }
        }
    }
    failures
}

#[test]
fn derivatives_match_finite_differences() {
    let failures = check_derivatives(1e-8);
    assert!(failures.is_empty(), "{} mismatches:\n{}", failures.len(), failures.join("\n"));
}

/// The tanh derivative where tanh(y) has rounded to ±1: sech²(y) must not be computed as
/// 1 − tanh²(y) (which is exactly 0 for |y| ≳ 19). The reference is written with e^{−2|y|} only.
fn sech2_stable(y: f64) -> f64 {
    let q = (-2.0 * y.abs()).exp();
    4.0 * q / ((1.0 + q) * (1.0 + q))
}

fn tanh_stable(y: f64) -> f64 {
    let q = (-2.0 * y.abs()).exp();
    y.signum() * (1.0 - q) / (1.0 + q)
}

#[test]
fn steep_sigmoid_derivative_is_accurate() {
    let mut ar = Arena::new();
    let a = ar.sym("a");
    let z = ar.sym("z");
    // sigm(z) = tanh(a·z/2), as in the paper's model.
    let two = ar.num(2.0);
    let az = ar.mul(&[a, z]);
    let y = ar.div(az, two);
    let s = ar.call(Func::Tanh, y);
    let d1 = ar.diff(s, z);
    let d2 = ar.diff(d1, z);
    // The same through the scheduled program (what the emitted code computes).
    let prog = schedule(&mut ar, &[("d1".to_string(), d1), ("d2".to_string(), d2)]);
    let av = 2.0e4;
    let mut checked = 0;
    for yv in [20.0, 30.0, 300.0, -20.0, -30.0, -300.0, 0.5, -3.0] {
        let zv = 2.0 * yv / av;
        let syms = [av, zv];
        let want1 = sech2_stable(yv) * av / 2.0;
        let want2 = -2.0 * sech2_stable(yv) * tanh_stable(yv) * (av / 2.0) * (av / 2.0);
        let out = prog.run(&syms);
        let got = [
            ("arena d1", ar.eval(d1, &syms), want1),
            ("arena d2", ar.eval(d2, &syms), want2),
            ("program d1", out[0].1, want1),
            ("program d2", out[1].1, want2),
        ];
        for (what, g, w) in got {
            assert!(w != 0.0 && w.is_finite(), "reference underflowed at y = {yv}");
            let rel = ((g - w) / w).abs();
            assert!(rel <= 1e-12, "{what} at a·z/2 = {yv}: {g:e} vs stable reference {w:e} (relative error {rel:e})");
            checked += 1;
        }
    }
    assert_eq!(checked, 32);
    // The test can tell a naive implementation apart: 1 − tanh² is exactly 0 at y = 20.
    assert_eq!(1.0 - 20f64.tanh().powi(2), 0.0);
}

#[test]
fn canonical_forms() {
    let mut ar = Arena::new();
    let x = ar.sym("x");
    let y = ar.sym("y");

    // Hash-consing: equal expressions are one node, and rebuilding adds no node.
    let a = ar.add(&[x, y]);
    let b = ar.add(&[y, x]);
    assert_eq!(a, b, "x + y and y + x");
    let m1 = ar.mul(&[x, y]);
    assert_eq!(m1, ar.mul(&[y, x]), "x·y and y·x");
    let s1 = ar.call(Func::Sin, a);
    let len = ar.len();
    let a2 = ar.add(&[y, x]);
    let s2 = ar.call(Func::Sin, a2);
    assert_eq!(s1, s2);
    assert_eq!(ar.len(), len, "rebuilding sin(x + y) created nodes");
    assert_eq!(ar.sym("x"), x, "a symbol is registered once");

    // Like terms: 2x + 3x = 5x, x + x = 2x, powers collect.
    let two = ar.num(2.0);
    let three = ar.num(3.0);
    let five = ar.num(5.0);
    let tx = ar.mul(&[two, x]);
    let thx = ar.mul(&[three, x]);
    assert_eq!(ar.add(&[tx, thx]), ar.mul(&[five, x]), "2x + 3x");
    assert_eq!(ar.add(&[x, x]), tx, "x + x");
    let x2 = ar.pow(x, 2);
    assert_eq!(ar.mul(&[x, x]), x2, "x·x");
    let x5 = ar.pow(x, 5);
    assert_eq!(ar.mul(&[x2, x, x2]), x5, "x²·x·x²");
    assert_eq!(ar.pow(x2, 3), ar.pow(x, 6), "(x²)³");

    // Quotients cancel: x/x = 1, (x + y)/(x + y) = 1, x²·y/x = x·y.
    assert_eq!(konst(&mut ar, |ar| ar.div(x, x)), Some(1.0), "x/x");
    assert_eq!(konst(&mut ar, |ar| ar.div(a, a)), Some(1.0), "(x+y)/(x+y)");
    let s = ar.call(Func::Sqrt, x);
    assert_eq!(konst(&mut ar, |ar| ar.div(s, s)), Some(1.0), "sqrt(x)/sqrt(x)");
    let x2y = ar.mul(&[x2, y]);
    assert_eq!(ar.div(x2y, x), m1, "x²·y/x");

    // Constant folding.
    let c2 = ar.num(2.0);
    let c3 = ar.num(3.0);
    assert_eq!(konst(&mut ar, |ar| ar.add(&[c2, c3])), Some(5.0));
    assert_eq!(konst(&mut ar, |ar| ar.mul(&[c2, c3])), Some(6.0));
    assert_eq!(konst(&mut ar, |ar| ar.pow(c2, 3)), Some(8.0));
    assert_eq!(konst(&mut ar, |ar| ar.pow(c2, -2)), Some(0.25));
    let four = ar.num(4.0);
    assert_eq!(konst(&mut ar, |ar| ar.call(Func::Sqrt, four)), Some(2.0));
    let zero = ar.num(0.0);
    assert_eq!(konst(&mut ar, |ar| ar.call(Func::Exp, zero)), Some(1.0));
    let half = ar.num(0.5);
    assert_eq!(ar.mul(&[c2, half, x]), x, "2·0.5·x");
    assert!(is_zero(&mut ar, |ar| ar.mul(&[x, zero])), "x·0");
    assert_eq!(ar.add(&[x, zero]), x, "x + 0");
    // d/dx of something without x is the constant 0, and dx/dx = 1.
    let sy = ar.call(Func::Sin, y);
    assert!(is_zero(&mut ar, |ar| ar.diff(sy, x)));
    assert_eq!(konst(&mut ar, |ar| ar.diff(x, x)), Some(1.0));
    assert!(ar.take_error().is_none());
    // A non-finite constant is recorded, not silently kept.
    let z = ar.num(0.0);
    let _ = ar.pow(z, -1);
    assert!(ar.take_error().is_some(), "1/0 folded without an error");
}

/// The canonical form promises like terms are collected; `s − s` for a sum `s` must be 0.
/// (Also asserted by the crate's own unit test `expr::tests::like_terms_and_powers_collect`.)
#[test]
fn difference_of_equal_sums_is_zero() {
    let mut ar = Arena::new();
    let x = ar.sym("x");
    let y = ar.sym("y");
    let s = ar.add(&[x, y]);
    let d = ar.sub(s, s);
    assert!(ar.is_zero(d), "(x + y) − (x + y) is not simplified to 0: {:?}", ar.node(d));
    let t = ar.call(Func::Sin, x);
    let s2 = ar.add(&[t, y]);
    let minus = ar.neg(s2);
    let d2 = ar.add(&[s2, minus, x]);
    assert_eq!(d2, x, "(sin x + y) + (−(sin x + y)) + x is not x: {:?}", ar.node(d2));
}
