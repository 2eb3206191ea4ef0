//! Property tests of `Controller::step` over its whole input space: finite, huge, subnormal,
//! NaN and ±∞ measurements and references, the hand-written and the generic identifier and fixed estimates, with and without
//! state bounds. Whatever comes in, the command is finite and within the input range, and the
//! status is consistent with it. The default run is a few thousand cases; the long run is
//! `PROPTEST_CASES=1000000 cargo test --release --test control_step_props`.

use controller::adaptive::{AdaptiveSettings, GenericIdentifier, ParamSetting};
use controller::identifier::{Identifier, IdentifierSettings};
use controller::Vector;
use controller::law::LawStatus;
use controller::step::{Controller, Estimator, LimitConfig, StateLimit};
// The frozen published model (not the editable `models/ehs.model`): these tests use its numbers.
use controller::models::published::{EhsPublished as Ehs, Gains, Known, Params, Reference, State};
use proptest::prelude::*;

const TH: Params = Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 };
const K: Known = Known { ra: 50.0, rb: 1.325, Ps: 70.0, a: 1e4 };
const G: Gains = Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 };

/// Control steps checked so far (the long run reports every million).
static STEPS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Any f64 a sensor or a bug could produce, weighted toward the plausible range.
fn value(typical: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -typical..typical,
        1 => any::<f64>(),
        1 => prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(f64::MAX), Just(-f64::MAX),
            Just(f64::MIN_POSITIVE), Just(5e-324), Just(-5e-324), Just(0.0), Just(-0.0)
        ],
    ]
}

fn state() -> impl Strategy<Value = State> {
    (value(10.0), value(100.0), value(80.0), value(0.3)).prop_map(|(x1, x2, x3, x4)| State { x1, x2, x3, x4 })
}

fn reference() -> impl Strategy<Value = Reference> {
    (value(10.0), value(100.0), value(1e3), value(1e4), value(1e5)).prop_map(|(r0, r1, r2, r3, r4)| Reference {
        r0,
        r1,
        r2,
        r3,
        r4,
    })
}

fn limits(bounded: bool) -> LimitConfig {
    let mut l = LimitConfig { h: 1e-4, slew: Some(2.0), barrier_rate: 500.0, ..LimitConfig::range(-10.0, 10.0) };
    if bounded {
        l.states = vec![StateLimit { state: 3, lo: -0.012, hi: 0.012 }, StateLimit { state: 2, lo: -50.0, hi: 50.0 }];
    }
    l
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn the_command_is_always_admissible(
        samples in prop::collection::vec((state(), reference()), 1..12),
        estimator in 0..3u8,
        bounded in any::<bool>(),
    ) {
        let est = match estimator {
            0 => {
                let id = Identifier::<Ehs>::new(IdentifierSettings::default(), K, TH, TH, 1e-4).expect("identifier");
                Estimator::Adaptive(Box::new(id))
            }
            // The one `ehs run` uses: generated regressors, with the excitation gate on.
            1 => {
                let settings: Vec<(&str, ParamSetting)> =
                    Params::NAMES.iter().enumerate().map(|(i, &n)| (n, ParamSetting::new(TH.get(i)))).collect();
                let id = GenericIdentifier::<Ehs>::new(AdaptiveSettings::default(), &settings, K, TH, 1e-4)
                    .expect("generic identifier");
                Estimator::Generic(Box::new(id))
            }
            _ => Estimator::Fixed(TH),
        };
        let mut c = Controller::<Ehs>::with_limits(est, K, G, &limits(bounded)).expect("controller");
        let mut prev: Option<f64> = None;
        for (y, r) in &samples {
            let out = c.step(y, r);
            let n = STEPS.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n % 1_000_000 == 0 {
                eprintln!("{n} control steps checked");
            }
            prop_assert!(out.u.is_finite() && (-10.0..=10.0).contains(&out.u), "u = {} at {y:?}", out.u);
            if let Some(p) = prev {
                prop_assert!((out.u - p).abs() <= 2.0 + 1e-12, "slew: {p} -> {}", out.u);
            }
            prop_assert!(out.estimates.wa.is_finite() && out.estimates.pa.is_finite());
            if out.law.status == LawStatus::Ok {
                prop_assert!(out.law.out.u.is_finite());
            }
            if out.law.status == LawStatus::Ok && out.active.is_empty() && out.violated.is_empty() {
                prop_assert_eq!(out.u, out.law.out.u, "no limit active: the law's command is sent");
            }
            if !y.x1.is_finite() || !y.x2.is_finite() || !y.x3.is_finite() || !y.x4.is_finite() {
                prop_assert_eq!(out.law.status, LawStatus::NonFiniteInput);
            }
            prev = Some(out.u);
        }
    }
}
