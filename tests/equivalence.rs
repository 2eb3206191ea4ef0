//! Equivalence of the compiled generated law with (a) the hand-written reference of the paper's
//! structure and (b) the generator's own interpreter, on random points in realistic ranges.
//!
//! Conditioning is judged empirically: the reference is re-evaluated with every input perturbed
//! by a few ulps (relative 4e-16); the spread of those results is the error any correct
//! implementation may show. A value is *well conditioned* when that spread is below 1e-12 of its
//! size; there the generated law must agree to 1e-10 relative. Elsewhere (near D = 0, or where u is
//! a small difference of large terms) it must agree to within 100× the measured spread.

// Points in the published model's own types (those the reference is written for); the
// generated law of `models/ehs.model` gets them converted by name, so that an edit of the model
// file reaches `describes` below instead of breaking this file's build.
use controller::Vector;
use controller::models::published::{Gains, Known, LawOutput, Params, Reference, State};
use rand::{Rng, SeedableRng, rngs::StdRng};

const N: usize = 10_000;

struct Point {
    x: State,
    th: Params,
    k: Known,
    g: Gains,
    r: Reference,
}

fn random_point(rng: &mut StdRng) -> Point {
    let f = |rng: &mut StdRng| rng.random_range(0.5..1.5);
    let amp = 2.0 * std::f64::consts::PI;
    let w = 2.0 * std::f64::consts::PI * rng.random_range(0.5..3.0);
    let t: f64 = rng.random_range(0.0..2.0);
    let (s, c) = (w * t).sin_cos();
    Point {
        x: State {
            x1: rng.random_range(-7.0..7.0),
            x2: rng.random_range(-80.0..80.0),
            x3: rng.random_range(-40.0..40.0),
            x4: rng.random_range(-0.25..0.25),
        },
        th: Params {
            wa: 30.0 * f(rng),
            wb: 2.0 * f(rng),
            wc: 20.0 * rng.random_range(0.0..1.0),
            pa: 4.63e5 * f(rng),
            pb: 14.0 * f(rng),
            pc: 420.0 * f(rng),
        },
        k: Known { ra: 50.0, rb: 1.325, Ps: 70.0 * f(rng), a: 10f64.powf(rng.random_range(2.0..4.5)) },
        g: if rng.random_bool(0.5) {
            Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 }
        } else {
            Gains { rho1: 50.0 * f(rng), rho2: 150.0 * f(rng), rho3: 40.0 * f(rng), rho4: 1e-3 * f(rng) }
        },
        r: Reference {
            r0: amp * s,
            r1: amp * w * c,
            r2: -amp * w * w * s,
            r3: -amp * w.powi(3) * c,
            r4: amp * w.powi(4) * s,
        },
    }
}

fn values(o: &LawOutput) -> [f64; 9] {
    [o.u, o.alpha[0], o.alpha[1], o.alpha[2], o.e[0], o.e[1], o.e[2], o.e[3], o.d]
}

/// The same of the generated law's output.
fn generated_values(o: &controller::LawOutput) -> [f64; 9] {
    [o.u, o.alpha[0], o.alpha[1], o.alpha[2], o.e[0], o.e[1], o.e[2], o.e[3], o.d]
}

const NAMES: [&str; 9] = ["u", "alpha1", "alpha2", "alpha3", "e1", "e2", "e3", "e4", "D"];

fn perturbed(p: &Point, rng: &mut StdRng) -> Point {
    let mut q = |v: f64| v * (1.0 + 4e-16 * rng.random_range(-1.0..1.0));
    Point {
        x: State { x1: q(p.x.x1), x2: q(p.x.x2), x3: q(p.x.x3), x4: q(p.x.x4) },
        th: Params { wa: q(p.th.wa), wb: q(p.th.wb), wc: q(p.th.wc), pa: q(p.th.pa), pb: q(p.th.pb), pc: q(p.th.pc) },
        k: Known { ra: q(p.k.ra), rb: q(p.k.rb), Ps: q(p.k.Ps), a: q(p.k.a) },
        g: Gains { rho1: q(p.g.rho1), rho2: q(p.g.rho2), rho3: q(p.g.rho3), rho4: q(p.g.rho4) },
        r: Reference { r0: q(p.r.r0), r1: q(p.r.r1), r2: q(p.r.r2), r3: q(p.r.r3), r4: q(p.r.r4) },
    }
}

#[test]
fn generated_law_equals_hand_written_reference() {
    // The reference describes the published model: an edited model file fails here, saying so.
    if let Err(e) = controller::reference::describes::<controller::Ehs>() {
        panic!("{e}");
    }
    let mut rng = StdRng::seed_from_u64(2026);
    let (mut compared, mut well, mut skipped) = (0usize, 0usize, 0usize);
    let mut worst_well = 0.0f64;
    for _ in 0..N {
        let p = random_point(&mut rng);
        if p.k.Ps - p.x.x3 * (p.k.a * p.x.x4 / 2.0).tanh() <= 0.0 {
            skipped += 1; // outside the sqrt domain: both are NaN by definition
            continue;
        }
        let ev = controller::evaluate::<controller::Ehs>(&p.x.to(), &p.th.to(), &p.k.to(), &p.g.to(), &p.r.to());
        let gen_v = generated_values(&ev.out);
        let ref_v = values(&controller::reference::law(&p.x, &p.th, &p.k, &p.g, &p.r));
        let mut spread = [0.0f64; 9];
        for _ in 0..4 {
            let q = perturbed(&p, &mut rng);
            let v = values(&controller::reference::law(&q.x, &q.th, &q.k, &q.g, &q.r));
            for i in 0..9 {
                spread[i] = spread[i].max((v[i] - ref_v[i]).abs());
            }
        }
        compared += 1;
        for i in 0..9 {
            let (a, b) = (gen_v[i], ref_v[i]);
            assert!(a.is_finite() && b.is_finite(), "{}: generated {a} vs reference {b}", NAMES[i]);
            let err = (a - b).abs();
            if spread[i] <= 1e-12 * b.abs() {
                well += 1;
                worst_well = worst_well.max(err / b.abs().max(f64::MIN_POSITIVE));
                assert!(
                    err <= 1e-10 * b.abs(),
                    "{}: generated {a} vs reference {b} (rel {:e})",
                    NAMES[i],
                    err / b.abs()
                );
            } else {
                assert!(
                    err <= 100.0 * spread[i] + 1e-10 * b.abs(),
                    "{}: generated {a} vs reference {b}, spread {:e}",
                    NAMES[i],
                    spread[i]
                );
            }
        }
    }
    eprintln!(
        "compared {compared} points ({skipped} outside the sqrt domain); {well} of {} values well conditioned; worst relative error there {worst_well:e}",
        compared * 9
    );
    assert!(compared >= 9_000, "too few points compared: {compared}");
    assert!(well >= compared * 9 * 8 / 10, "fewer than 80% of values well conditioned: {well}");
}

#[test]
fn generated_law_equals_interpreter() {
    let src =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/controller/models/ehs.model")).expect("model");
    let d = codegen::Derived::from_source("ehs.model", &src).expect("derive");
    let outs = codegen::law_outputs(&d.law);
    let last = outs.iter().map(|o| o.1).max().expect("outputs");
    let mut rng = StdRng::seed_from_u64(7);
    let mut n = 0;
    for _ in 0..2_000 {
        let p = random_point(&mut rng);
        let ev = controller::evaluate::<controller::Ehs>(&p.x.to(), &p.th.to(), &p.k.to(), &p.g.to(), &p.r.to());
        let gen_v = generated_values(&ev.out);
        let mut sym = vec![0.0; d.arena.symbols().len()];
        let named = [
            ("x1", p.x.x1),
            ("x2", p.x.x2),
            ("x3", p.x.x3),
            ("x4", p.x.x4),
            ("wa", p.th.wa),
            ("wb", p.th.wb),
            ("wc", p.th.wc),
            ("pa", p.th.pa),
            ("pb", p.th.pb),
            ("pc", p.th.pc),
            ("ra", p.k.ra),
            ("rb", p.k.rb),
            ("Ps", p.k.Ps),
            ("a", p.k.a),
            ("rho1", p.g.rho1),
            ("rho2", p.g.rho2),
            ("rho3", p.g.rho3),
            ("rho4", p.g.rho4),
            ("r0", p.r.r0),
            ("r1", p.r.r1),
            ("r2", p.r.r2),
            ("r3", p.r.r3),
            ("r4", p.r.r4),
        ];
        for (name, v) in named {
            sym[d.arena.symbol_index(name).expect("symbol")] = v;
        }
        let all = d.arena.eval_all(last, &sym);
        let get = |name: &str| all[outs.iter().find(|o| o.0 == name).expect("output").1.index()];
        let interp = [
            get("u"),
            get("alpha1"),
            get("alpha2"),
            get("alpha3"),
            get("e1"),
            get("e2"),
            get("e3"),
            get("e4"),
            get("d"),
        ];
        for i in 0..9 {
            let (a, b) = (gen_v[i], interp[i]);
            if !b.is_finite() {
                assert!(!a.is_finite(), "{}: generated {a} finite where the interpreter gives {b}", NAMES[i]);
                continue;
            }
            // Same expression, different evaluation order: agreement to rounding, amplified by
            // cancellation; 1e-9 relative with an absolute floor scaled by the value's size class.
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-6), "{}: generated {a} vs interpreter {b}", NAMES[i]);
        }
        n += 1;
    }
    assert_eq!(n, 2_000);
}
