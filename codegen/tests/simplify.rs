//! The simplifying constructors against plain arithmetic: random expression recipes are built
//! in the arena (through `add`, `sub`, `mul`, `div`, `pow`, `neg`, `call`, which fold, collect,
//! cancel and re-sign as they go) and also evaluated directly, operation by operation, with
//! `f64`. The two must agree wherever the value is well conditioned.
//!
//! Conditioning: the direct evaluation also carries a magnitude — the same recipe with every
//! sum replaced by the sum of absolute values (products and functions propagate it) — and the
//! tolerance is 1e-12 of that magnitude: a reordering of the same real expression can differ
//! by a few ulps of its largest intermediate term, not of a small result that cancellation left.
//! The recipes include on purpose the shapes the newer rules act on: b⁻¹·(b·x + b·y) and
//! x·(−a − b).

use codegen::{Arena, Func, Id};
use rand::{Rng, SeedableRng, rngs::StdRng};

const SYMS: usize = 4;

#[derive(Clone, Debug)]
enum R {
    Sym(usize),
    Const(f64),
    Add(Vec<R>),
    Sub(Box<R>, Box<R>),
    Mul(Vec<R>),
    /// a / (b² + 1): never a division by zero.
    DivSafe(Box<R>, Box<R>),
    /// Division by a symbol (values are kept away from 0).
    DivSym(Box<R>, usize),
    Pow(Box<R>, i32),
    Neg(Box<R>),
    /// f(z) with z kept in f's domain: sqrt(z² + 1), ln(z² + 1), exp(tanh z), sin, cos, tanh.
    Call(Func, Box<R>),
}

fn recipe(rng: &mut StdRng, depth: u32) -> R {
    if depth == 0 || rng.random_bool(0.2) {
        return if rng.random_bool(0.75) {
            R::Sym(rng.random_range(0..SYMS))
        } else {
            R::Const([-2.0, -1.0, 0.5, 1.0, 2.0, 3.0][rng.random_range(0..6)])
        };
    }
    let d = depth - 1;
    let b = |rng: &mut StdRng| Box::new(recipe(rng, d));
    match rng.random_range(0..12) {
        0 | 1 => R::Add((0..rng.random_range(2..4)).map(|_| recipe(rng, d)).collect()),
        2 => R::Sub(b(rng), b(rng)),
        3 | 4 => R::Mul((0..rng.random_range(2..4)).map(|_| recipe(rng, d)).collect()),
        5 => R::DivSafe(b(rng), b(rng)),
        6 => R::DivSym(b(rng), rng.random_range(0..SYMS)),
        7 => R::Pow(b(rng), [-2, -1, 2, 3][rng.random_range(0..4)]),
        8 => R::Neg(b(rng)),
        9 => {
            let f = [Func::Sqrt, Func::Ln, Func::Exp, Func::Sin, Func::Cos, Func::Tanh][rng.random_range(0..6)];
            R::Call(f, b(rng))
        }
        // b⁻¹·(b·x + b·y): the reciprocal cancels against the sum.
        10 => {
            let s = rng.random_range(0..SYMS);
            R::DivSym(
                Box::new(R::Add(vec![
                    R::Mul(vec![R::Sym(s), recipe(rng, d)]),
                    R::Mul(vec![R::Sym(s), recipe(rng, d)]),
                ])),
                s,
            )
        }
        // x·(−a − b): the sum's sign goes to the product.
        _ => R::Mul(vec![recipe(rng, d), R::Add(vec![R::Neg(b(rng)), R::Neg(b(rng))])]),
    }
}

/// Builds the recipe through the smart constructors.
fn build(ar: &mut Arena, syms: &[Id], r: &R) -> Id {
    match r {
        R::Sym(i) => syms[*i],
        R::Const(c) => ar.num(*c),
        R::Add(ts) => {
            let ids: Vec<Id> = ts.iter().map(|t| build(ar, syms, t)).collect();
            ar.add(&ids)
        }
        R::Sub(a, b) => {
            let (a, b) = (build(ar, syms, a), build(ar, syms, b));
            ar.sub(a, b)
        }
        R::Mul(fs) => {
            let ids: Vec<Id> = fs.iter().map(|t| build(ar, syms, t)).collect();
            ar.mul(&ids)
        }
        R::DivSafe(a, b) => {
            let a = build(ar, syms, a);
            let b = build(ar, syms, b);
            let b2 = ar.pow(b, 2);
            let one = ar.num(1.0);
            let den = ar.add(&[b2, one]);
            ar.div(a, den)
        }
        R::DivSym(a, s) => {
            let a = build(ar, syms, a);
            ar.div(a, syms[*s])
        }
        R::Pow(a, k) => {
            let a = build(ar, syms, a);
            ar.pow(a, *k)
        }
        R::Neg(a) => {
            let a = build(ar, syms, a);
            ar.neg(a)
        }
        R::Call(f, z) => {
            let z = build(ar, syms, z);
            let arg = match f {
                Func::Sqrt | Func::Ln => {
                    let z2 = ar.pow(z, 2);
                    let one = ar.num(1.0);
                    ar.add(&[z2, one])
                }
                Func::Exp => ar.call(Func::Tanh, z),
                _ => z,
            };
            ar.call(*f, arg)
        }
    }
}

/// (value, magnitude) by direct f64 evaluation of the recipe.
fn direct(r: &R, x: &[f64]) -> (f64, f64) {
    match r {
        R::Sym(i) => (x[*i], x[*i].abs()),
        R::Const(c) => (*c, c.abs()),
        R::Add(ts) => ts.iter().map(|t| direct(t, x)).fold((0.0, 0.0), |(v, m), (tv, tm)| (v + tv, m + tm)),
        R::Sub(a, b) => {
            let ((av, am), (bv, bm)) = (direct(a, x), direct(b, x));
            (av - bv, am + bm)
        }
        R::Mul(fs) => fs.iter().map(|t| direct(t, x)).fold((1.0, 1.0), |(v, m), (tv, tm)| (v * tv, m * tm)),
        R::DivSafe(a, b) => {
            let ((av, am), (bv, bm)) = (direct(a, x), direct(b, x));
            (av / (bv * bv + 1.0), am / (bv * bv + 1.0) * (1.0 + bm * bm / (bv * bv + 1.0)))
        }
        R::DivSym(a, s) => {
            let (av, am) = direct(a, x);
            (av / x[*s], am / x[*s].abs())
        }
        R::Pow(a, k) => {
            let (av, am) = direct(a, x);
            // A power amplifies relative error |k|-fold; reciprocal powers of small values more.
            let m = if *k > 0 { am.powi(*k) } else { (am / av.abs().powi(2)).powi(-*k) * av.abs().powi(-*k) };
            (av.powi(*k), m.max(av.powi(*k).abs()) * k.unsigned_abs() as f64)
        }
        R::Neg(a) => {
            let (av, am) = direct(a, x);
            (-av, am)
        }
        R::Call(f, z) => {
            let (zv, zm) = direct(z, x);
            let v = match f {
                Func::Sqrt => (zv * zv + 1.0).sqrt(),
                Func::Ln => (zv * zv + 1.0).ln(),
                Func::Exp => zv.tanh().exp(),
                Func::Sin => zv.sin(),
                Func::Cos => zv.cos(),
                _ => zv.tanh(),
            };
            // |f'| ≤ max(1, 2|z|, e) on these forms: the argument's magnitude carries over.
            (v, v.abs() + zm * (1.0 + 2.0 * zv.abs()) * std::f64::consts::E)
        }
    }
}

#[test]
fn constructors_agree_with_plain_arithmetic() {
    let mut rng = StdRng::seed_from_u64(0x5117);
    let (mut compared, mut worst) = (0usize, 0.0f64);
    for case in 0..3000 {
        let recipe = self::recipe(&mut rng, 4);
        let mut ar = Arena::new();
        let syms: Vec<Id> = (0..SYMS).map(|i| ar.sym(&format!("s{i}"))).collect();
        let id = build(&mut ar, &syms, &recipe);
        if let Some(e) = ar.take_error() {
            // A genuine constant division by zero (e.g. (1 − 1)⁻²): plain arithmetic fails too.
            let (v, _) = direct(&recipe, &[1.0; SYMS]);
            assert!(!v.is_finite(), "case {case}: constant folding failed ({e}) on a finite {recipe:?}");
            continue;
        }
        for _ in 0..4 {
            // Symbols away from 0 so that DivSym stays finite; both signs.
            let x: Vec<f64> =
                (0..SYMS).map(|_| rng.random_range(0.3..2.5) * if rng.random_bool(0.5) { 1.0 } else { -1.0 }).collect();
            let (want, mag) = direct(&recipe, &x);
            if !(want.is_finite() && mag.is_finite()) || mag > 1e100 {
                continue;
            }
            let got = ar.eval(id, &x);
            compared += 1;
            let diff = (got - want).abs();
            worst = worst.max(diff / mag.max(f64::MIN_POSITIVE));
            assert!(
                diff <= 1e-12 * mag.max(1e-300),
                "case {case} at {x:?}: arena {got:e} vs direct {want:e} (magnitude {mag:e})\n{recipe:?}"
            );
        }
    }
    eprintln!("{compared} values compared; worst difference {worst:e} of the magnitude");
    assert!(compared > 8000, "only {compared} finite values");
}
