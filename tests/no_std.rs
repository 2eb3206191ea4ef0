//! `law-core` (the paper's law generated with `libm` math, compiled `#![no_std]`) against the
//! std build of the same generated law (`controller::models::ehs`).
//!
//! Both run the same straight-line program; only exp may round differently (sqrt, |·| and
//! copysign are exact in both libraries). So most points agree to the bit, and where they do not
//! the difference is what one ulp of E = exp(−|a·x4|) makes: bounded here by evaluating the std
//! law with x4 moved by ±1 ulp, which moves E by about |a·x4| ulps, more than libm can.

use rand::{Rng, SeedableRng, rngs::StdRng};

const N: usize = 5_000;

/// Inputs in the published model's field order (`controller::models::published`, frozen);
/// each build gets them by name ([`pick`]), so that a name added to `models/ehs.model` reaches
/// both builds as NaN instead of breaking this file's build.
type Inputs = ([f64; 4], [f64; 6], [f64; 4], [f64; 4], [f64; 5]);

/// The values of `names`, taken by name from `values` in the order of `order` (NaN if absent).
fn pick<const N: usize>(names: [&str; N], order: &[&str], values: &[f64]) -> [f64; N] {
    core::array::from_fn(|i| order.iter().position(|n| *n == names[i]).map_or(f64::NAN, |j| values[j]))
}

fn random_inputs(rng: &mut StdRng) -> Inputs {
    let f = |rng: &mut StdRng| rng.random_range(0.5..1.5);
    let x = [
        rng.random_range(-7.0..7.0),
        rng.random_range(-80.0..80.0),
        rng.random_range(-40.0..40.0),
        rng.random_range(-0.25..0.25),
    ];
    let th = [
        30.0 * f(rng),
        2.0 * f(rng),
        20.0 * rng.random_range(0.0..1.0),
        4.63e5 * f(rng),
        14.0 * f(rng),
        420.0 * f(rng),
    ];
    let k = [50.0, 1.325, 70.0 * f(rng), 10f64.powf(rng.random_range(2.0..4.5))];
    let g = [50.0 * f(rng), 150.0 * f(rng), 2000.0 * f(rng), 1.5e-4 * f(rng)];
    let r = [
        rng.random_range(-6.0..6.0),
        rng.random_range(-80.0..80.0),
        rng.random_range(-1e3..1e3),
        rng.random_range(-1e4..1e4),
        rng.random_range(-1e5..1e5),
    ];
    (x, th, k, g, r)
}

/// The std law (`controller::models::ehs`) on the inputs, in the model's field order.
fn law_std(i: &Inputs) -> controller::LawOutput {
    use controller::models::ehs::{Gains, Known, Params, Reference, State, law};
    use controller::models::published as p;
    law(
        State::from_array(pick(State::NAMES, &p::State::NAMES, &i.0)),
        Params::from_array(pick(Params::NAMES, &p::Params::NAMES, &i.1)),
        Known::from_array(pick(Known::NAMES, &p::Known::NAMES, &i.2)),
        Gains::from_array(pick(Gains::NAMES, &p::Gains::NAMES, &i.3)),
        Reference::from_array(pick(Reference::NAMES, &p::Reference::NAMES, &i.4)),
    )
}

/// The no_std law (`law_core`) on the inputs, in the model's field order.
fn law_core(i: &Inputs) -> law_core::LawOutput {
    use controller::models::published as p;
    use law_core::{Gains, Known, Params, Reference, State, law};
    law(
        State::from_array(pick(State::NAMES, &p::State::NAMES, &i.0)),
        Params::from_array(pick(Params::NAMES, &p::Params::NAMES, &i.1)),
        Known::from_array(pick(Known::NAMES, &p::Known::NAMES, &i.2)),
        Gains::from_array(pick(Gains::NAMES, &p::Gains::NAMES, &i.3)),
        Reference::from_array(pick(Reference::NAMES, &p::Reference::NAMES, &i.4)),
    )
}

fn outputs_std(i: &Inputs) -> [f64; 10] {
    let v = law_std(i);
    [v.u, v.alpha[0], v.alpha[1], v.alpha[2], v.e[0], v.e[1], v.e[2], v.e[3], v.d, v.d0]
}

fn outputs_core(i: &Inputs) -> [f64; 10] {
    let v = law_core(i);
    [v.u, v.alpha[0], v.alpha[1], v.alpha[2], v.e[0], v.e[1], v.e[2], v.e[3], v.d, v.d0]
}

#[test]
fn no_std_law_matches_the_std_law() {
    let mut rng = StdRng::seed_from_u64(0x105d);
    let (mut compared, mut identical, mut worst) = (0usize, 0usize, 0.0f64);
    for _ in 0..N {
        let inp = random_inputs(&mut rng);
        let a = outputs_std(&inp);
        if a.iter().any(|v| !v.is_finite()) {
            continue; // outside the sqrt domain: both give NaN there (checked below)
        }
        let b = outputs_core(&inp);
        compared += 1;
        assert_eq!(law_std(&inp).domain_ok, law_core(&inp).domain_ok, "domain_ok at {inp:?}");
        if a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()) {
            identical += 1;
            continue;
        }
        // The spread one ulp of x4 causes (E moves by ≈ |a·x4| ulps).
        let mut spread = [0.0f64; 10];
        for dir in [-1i64, 1] {
            let mut moved = inp;
            moved.0[3] = f64::from_bits((moved.0[3].to_bits() as i64 + dir) as u64);
            for (s, (m, v)) in spread.iter_mut().zip(outputs_std(&moved).iter().zip(&a)) {
                *s = s.max((m - v).abs());
            }
        }
        for j in 0..10 {
            let diff = (a[j] - b[j]).abs();
            let rel = diff / a[j].abs().max(f64::MIN_POSITIVE);
            assert!(
                diff <= spread[j].max(4.0 * f64::EPSILON * a[j].abs()),
                "output {j} at {inp:?}: std {:e} vs no_std {:e} (difference {diff:e}, one-ulp spread {:e})",
                a[j],
                b[j],
                spread[j]
            );
            worst = worst.max(rel);
        }
    }
    eprintln!("{compared} points: {identical} identical to the bit; worst relative difference elsewhere {worst:e}");
    assert!(compared > N * 9 / 10, "only {compared} of {N} points inside the sqrt domain");
    // Outside the domain the no_std law fails the same way.
    let mut inp = random_inputs(&mut rng);
    inp.0[2] = 1e9;
    inp.0[3] = 0.2;
    assert!(outputs_std(&inp)[0].is_nan() && outputs_core(&inp)[0].is_nan());
    assert!(!law_core(&inp).domain_ok && !law_std(&inp).domain_ok);
}

#[test]
fn no_std_plant_matches_the_std_plant() {
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..1000 {
        let inp = random_inputs(&mut rng);
        let u = rng.random_range(-10.0..10.0);
        let (x, th, k) = (inp.0, inp.1, inp.2);
        use controller::models::published as p;
        let a = controller::models::ehs::plant(
            controller::State::from_array(pick(controller::State::NAMES, &p::State::NAMES, &x)),
            controller::Params::from_array(pick(controller::Params::NAMES, &p::Params::NAMES, &th)),
            controller::Known::from_array(pick(controller::Known::NAMES, &p::Known::NAMES, &k)),
            u,
        )
        .to_array();
        let b = law_core::plant(
            law_core::State::from_array(pick(law_core::State::NAMES, &p::State::NAMES, &x)),
            law_core::Params::from_array(pick(law_core::Params::NAMES, &p::Params::NAMES, &th)),
            law_core::Known::from_array(pick(law_core::Known::NAMES, &p::Known::NAMES, &k)),
            u,
        )
        .to_array();
        for j in 0..4 {
            let same =
                if a[j].is_nan() { b[j].is_nan() } else { (a[j] - b[j]).abs() <= 4.0 * f64::EPSILON * a[j].abs() };
            assert!(same, "f{}: {} vs {}", j + 1, a[j], b[j]);
        }
    }
}
