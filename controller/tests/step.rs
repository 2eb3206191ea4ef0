//! `Controller::step` on every status of the law and with every limit: the command is always
//! finite and admissible, a failed evaluation sends the neutral command through the same limits,
//! and the step says which limit acted.

use controller::law::LawStatus;
use controller::limits::Limit;
use controller::step::{Controller, Estimator, LimitConfig, LimitMode, StateLimit};
// The frozen published model (not the editable `models/ehs.model`): these tests use its numbers.
use controller::models::published::{EhsPublished as Ehs, Gains, Known, Params, Reference, State};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const TH: Params = Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 };
const K: Known = Known { ra: 50.0, rb: 1.325, Ps: 70.0, a: 1e4 };
const G: Gains = Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 };
const H: f64 = 1e-4;

fn controller(th: Params, limits: &LimitConfig) -> Controller<Ehs> {
    Controller::with_limits(Estimator::Fixed(th), K, G, limits).expect("controller")
}

fn range() -> LimitConfig {
    LimitConfig { h: H, ..LimitConfig::range(-10.0, 10.0) }
}

/// A measurement and reference giving each non-Ok status, found by search (the statuses are
/// properties of the law, not of this test).
fn case_for(status: LawStatus) -> (Params, State, Reference) {
    let mut rng = StdRng::seed_from_u64(5);
    for _ in 0..200_000 {
        let th = TH;
        let mut x = State {
            x1: rng.random_range(-1.0..1.0),
            x2: rng.random_range(-50.0..50.0),
            x3: rng.random_range(-60.0..60.0),
            x4: rng.random_range(-2e-4..2e-4),
        };
        let r = Reference { r0: 0.0, r1: rng.random_range(-50.0..50.0), r2: 0.0, r3: 0.0, r4: 0.0 };
        match status {
            LawStatus::NonFiniteInput => x.x2 = f64::NAN,
            LawStatus::SqrtDomain => x.x3 = 100.0 * x.x4.signum(),
            // Finite but absurd readings overflow inside the law.
            LawStatus::NonFiniteOutput => {
                x.x2 *= 10f64.powi(rng.random_range(150..308));
                x.x1 *= 10f64.powi(rng.random_range(0..308));
            }
            _ => {}
        }
        if controller::evaluate::<Ehs>(&x, &th, &K, &G, &r).status == status {
            return (th, x, r);
        }
    }
    panic!("no point found with status {status:?}");
}

#[test]
fn every_failed_status_sends_the_neutral_command_through_the_limits() {
    for status in [LawStatus::NonFiniteInput, LawStatus::SqrtDomain, LawStatus::SingularD, LawStatus::NonFiniteOutput] {
        let (th, x, r) = case_for(status);
        // From a previous command of 5 V with a 0.5 V slew limit, neutral is approached at the slew rate.
        let slewed = LimitConfig { slew: Some(0.5), ..range() };
        let mut c = controller(th, &slewed);
        let ok = case_ok();
        let mut first = c.step(&ok.0, &ok.1);
        for _ in 0..30 {
            first = c.step(&ok.0, &Reference { r0: 5.0, ..ok.1 });
        }
        assert!(first.u.abs() > 5.0, "setup: a large previous command ({})", first.u);
        let out = c.step(&x, &r);
        assert_eq!(out.law.status, status);
        assert!(out.u.is_finite() && (-10.0..=10.0).contains(&out.u));
        let want = first.u - 0.5 * first.u.signum();
        assert!((out.u - want).abs() < 1e-12, "{status:?}: {} after {}", out.u, first.u);
        assert!(out.active.contains(Limit::Slew), "{status:?}: the slew limit holds the ramp");
        // Without a slew limit: neutral at once.
        let mut c = controller(th, &range());
        let out = c.step(&x, &r);
        assert_eq!((out.law.status, out.u), (status, 0.0), "{status:?}");
    }
}

fn case_ok() -> (State, Reference) {
    (State { x1: 0.0, x2: 0.0, x3: 2.0 / 30.0, x4: 0.0 }, Reference::default())
}

#[test]
fn modes_none_clip_and_projection() {
    // A reference far ahead asks more than 10 V.
    let (x, _) = case_ok();
    let r = Reference { r0: 5.0, ..Reference::default() };
    let raw = controller::evaluate::<Ehs>(&x, &TH, &K, &G, &r);
    assert_eq!(raw.status, LawStatus::Ok);
    assert!(raw.out.u.abs() > 10.0, "setup: u_law = {}", raw.out.u);
    let none = controller(TH, &LimitConfig { mode: LimitMode::None, ..range() }).step(&x, &r);
    assert_eq!(none.u, raw.out.u);
    let clip = controller(TH, &LimitConfig { mode: LimitMode::Clip, ..range() }).step(&x, &r);
    assert_eq!(clip.u, raw.out.u.clamp(-10.0, 10.0));
    assert!(clip.clipped);
    let proj = controller(TH, &range()).step(&x, &r);
    assert_eq!(proj.u, clip.u, "with the input range alone the projection is the clamp");
    assert!(proj.active.contains(Limit::InputRange));
}

#[test]
fn a_spool_bound_holds_on_the_next_sample_exactly() {
    // x4' = −ra·x4 + rb·u held over h: the projected u puts x4⁺ exactly on the bound.
    let bound = 0.01;
    let cfg = LimitConfig { states: vec![StateLimit { state: 3, lo: -bound, hi: bound }], ..range() };
    let (mut x, _) = case_ok();
    x.x4 = 0.0099;
    // Whichever way a far reference pushes, the spool meets its bound on that side.
    let r = Reference { r0: 5.0, ..Reference::default() };
    let out = controller(TH, &cfg).step(&x, &r);
    assert!(out.active.contains(Limit::State(0)), "{:?}", out.active);
    let e = (-K.ra * H).exp();
    let x4_next = e * x.x4 + K.rb / K.ra * (1.0 - e) * out.u;
    assert!((x4_next.abs() - bound).abs() < 1e-12, "x4⁺ = {x4_next}");
}

#[test]
fn bounds_the_projection_cannot_impose_are_refused_by_name() {
    let cfg = LimitConfig { states: vec![StateLimit { state: 1, lo: -1.0, hi: 1.0 }], ..range() };
    let e = Controller::<Ehs>::with_limits(Estimator::Fixed(TH), K, G, &cfg).unwrap_err().to_string();
    assert!(e.contains("`x2`") && e.contains("last two states"), "{e}");
    let cfg = LimitConfig { states: vec![StateLimit { state: 3, lo: 1.0, hi: -1.0 }], ..range() };
    assert!(Controller::<Ehs>::with_limits(Estimator::Fixed(TH), K, G, &cfg).is_err());
}

#[test]
fn a_non_finite_known_constant_or_gain_is_refused_at_construction_by_name() {
    // Checked once there, so the law's per-period input check leaves them out.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let k = Known { Ps: bad, ..K };
        let e = Controller::<Ehs>::with_limits(Estimator::Fixed(TH), k, G, &range()).unwrap_err().to_string();
        assert!(e.contains("known constant Ps") && e.contains("finite"), "{e}");
        let g = Gains { rho3: bad, ..G };
        let e = Controller::<Ehs>::with_limits(Estimator::Fixed(TH), K, g, &range()).unwrap_err().to_string();
        assert!(e.contains("gain rho3"), "{e}");
    }
}

#[test]
fn hostile_measurements_never_give_a_bad_command() {
    let cfg = LimitConfig {
        slew: Some(1.0),
        states: vec![StateLimit { state: 3, lo: -0.012, hi: 0.012 }, StateLimit { state: 2, lo: -50.0, hi: 50.0 }],
        barrier_rate: 500.0,
        ..range()
    };
    let mut c = controller(TH, &cfg);
    let specials = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -1e308, 5e-324, 0.0, -0.0, 1e-300];
    let mut rng = StdRng::seed_from_u64(9);
    let pick = |rng: &mut StdRng, typical: f64| {
        if rng.random_bool(0.3) {
            specials[rng.random_range(0..specials.len())]
        } else {
            rng.random_range(-typical..typical)
        }
    };
    for _ in 0..20_000 {
        let x = State {
            x1: pick(&mut rng, 10.0),
            x2: pick(&mut rng, 100.0),
            x3: pick(&mut rng, 80.0),
            x4: pick(&mut rng, 0.05),
        };
        let r = Reference { r0: pick(&mut rng, 10.0), r1: pick(&mut rng, 100.0), r2: 0.0, r3: 0.0, r4: 0.0 };
        let out = c.step(&x, &r);
        assert!(out.u.is_finite() && (-10.0..=10.0).contains(&out.u), "{x:?} {r:?}: u = {}", out.u);
    }
}
