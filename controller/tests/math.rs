//! `controller::math::exp` against the platform's `f64::exp`: to the bit with glibc (built
//! with FMA, as this project's x86-64-v3 target is, glibc runs its FMA kernel, which the port
//! reproduces; built without, `math::exp` is `f64::exp`), within one unit in the last place
//! with another libm; and its edge cases (the out-of-line path) exactly.

use controller::math::exp;
use rand::{Rng, SeedableRng, rngs::StdRng};

/// Whether the bits must agree: glibc (whose kernel the port copies), or no FMA in the build.
fn platform_is_exact() -> bool {
    cfg!(target_env = "gnu") || !cfg!(target_feature = "fma")
}

fn ulps(a: f64, b: f64) -> u64 {
    (a.to_bits() as i64).abs_diff(b.to_bits() as i64)
}

fn check(x: f64, exact: bool, worst: &mut u64) {
    let (got, want) = (exp(x), x.exp());
    if want.is_nan() {
        assert!(got.is_nan(), "exp({x:e}) = {got:e}, want NaN");
        return;
    }
    let d = ulps(got, want);
    *worst = (*worst).max(d);
    if exact {
        assert_eq!(got.to_bits(), want.to_bits(), "exp({x:e} = {:#x}) = {got:e}, f64::exp gives {want:e}", x.to_bits());
    } else {
        assert!(d <= 1, "exp({x:e}) = {got:e}, f64::exp gives {want:e}: {d} ulps");
    }
}

#[test]
fn exp_is_the_platform_exp_on_random_arguments() {
    let exact = platform_is_exact();
    let mut rng = StdRng::seed_from_u64(20261217);
    let mut worst = 0;
    let n = 400_000;
    for _ in 0..n {
        // The whole finite range, where results are normal, subnormal, or overflow.
        check(rng.random_range(-760.0..720.0), exact, &mut worst);
        // The range the models use (sigm's e^(−|a·x|), e^(−t/τ)): moderate and negative.
        check(-rng.random_range(0.0..40.0), exact, &mut worst);
        // Magnitudes from 2⁻⁶⁰ to 2¹⁰ evenly in log scale, both signs (the fast path's edges).
        let m = rng.random_range(-60.0..10.0f64).exp2();
        check(if rng.random() { m } else { -m }, exact, &mut worst);
        // Any bit pattern: NaNs, infinities, subnormals.
        check(f64::from_bits(rng.random()), exact, &mut worst);
    }
    println!("{} arguments, worst difference {worst} ulp (bit equality required: {exact})", 4 * n);
}

#[test]
fn exp_edge_cases_are_the_platform_exp() {
    let exact = platform_is_exact();
    let mut worst = 0;
    let edges = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        f64::MIN_POSITIVE,
        -f64::MIN_POSITIVE,
        5e-324,
        (-54.0f64).exp2(),
        -(-54.0f64).exp2(),
        (-54.0f64).exp2() * (1.0 - f64::EPSILON),
        512.0,
        -512.0,
        511.999_999_999_999_9,
        -511.999_999_999_999_9,
        709.782_712_893_384,
        709.782_712_893_383_9,
        -708.396_418_532_264_1,
        -745.133_219_101_941_1,
        -745.2,
        1000.0,
        -1000.0,
        f64::MAX,
        f64::MIN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        std::f64::consts::LN_2,
        -std::f64::consts::LN_2 / 256.0,
    ];
    for x in edges {
        check(x, exact, &mut worst);
    }
    assert_eq!(exp(0.0), 1.0);
    assert_eq!(exp(f64::NEG_INFINITY), 0.0);
    assert_eq!(exp(f64::INFINITY), f64::INFINITY);
    assert_eq!(exp(1000.0), f64::INFINITY);
    assert!(exp(f64::NAN).is_nan());
}

#[test]
fn exp_is_close_to_the_closed_form() {
    // Independent of glibc: e^(k·ln 2) = 2^k and e^(a+b) = e^a·e^b, within the rounding of
    // the argument (an error δ in x is a relative error δ in e^x) and a few ulps.
    let eps = f64::EPSILON;
    for k in -1000..1000 {
        let x = k as f64 * std::f64::consts::LN_2;
        let want = (k as f64).exp2();
        if want.is_finite() && want > f64::MIN_POSITIVE {
            let rel = (exp(x) - want).abs() / want;
            assert!(rel < (x.abs() + 4.0) * eps, "exp({k}·ln 2) = {:e}, 2^{k} = {want:e}", exp(x));
        }
    }
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..10_000 {
        let (a, b) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
        let (lhs, rhs) = (exp(a + b), exp(a) * exp(b));
        let bound = ((a + b).abs() + 6.0) * eps * rhs;
        assert!((lhs - rhs).abs() <= bound, "e^({a} + {b}) = {lhs:e}, e^{a}·e^{b} = {rhs:e}");
    }
}
