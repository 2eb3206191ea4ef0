//! The scheduled straight-line programs against the arena interpreter, their op counts, their
//! well-formedness (no temp read before it is written) and the determinism of the whole pipeline.
//!
//! Tolerance: the program and the arena evaluate the same real function with differently
//! ordered floating-point operations (shared sub-products and sub-sums, shared reciprocals,
//! z⁻ᵐ as (1/z)ᵐ beside √z, signs folded into subtractions), so they may differ by rounding. Where a value
//! is well-conditioned they must agree to 1e-12 relative. Where it is not — a sum whose terms
//! cancel, or a steep function amplifying the rounding of its argument — no fixed relative
//! tolerance is meaningful; there we bound the difference by a running first-order error bound
//! of the arena evaluation (`error_bound`: Σ of |term|·ε at every rounding, propagated through
//! the exact derivative of every operation), and require |program − arena| ≤ 4·bound (both
//! evaluations are each within about one bound of the exact value). A value counts as
//! ill-conditioned when its bound exceeds 1e-13·|value|, i.e. its condition estimate is ≳ 450 ε.
mod common;
use codegen::expr::Node;
use codegen::schedule::{Op, Operand, Program, operands};
use codegen::{Arena, Derived, Func, Id};
use common::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

/// Value and first-order rounding-error bound of every node up to `max`.
fn error_bound(ar: &Arena, max: Id, symbols: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let eps = f64::EPSILON / 2.0;
    let n = max.index() + 1;
    let v = ar.eval_all(max, symbols);
    let mut eb = vec![0.0; n];
    for i in 0..n {
        let id = Id(i as u32);
        eb[i] = match ar.node(id) {
            Node::Const(_) | Node::Sym(_) => 0.0,
            Node::Sum(ts) => {
                let abs: f64 = ts.iter().map(|t| v[t.index()].abs()).sum();
                ts.iter().map(|t| eb[t.index()]).sum::<f64>() + ts.len() as f64 * eps * abs
            }
            Node::Prod(fs) => {
                // Σ_f eb_f · Π_{g≠f} |v_g|, without dividing by a possibly-zero v_f.
                let mut s = 0.0;
                for (j, f) in fs.iter().enumerate() {
                    let others: f64 =
                        fs.iter().enumerate().filter(|(k, _)| *k != j).map(|(_, g)| v[g.index()].abs()).product();
                    s += eb[f.index()] * others;
                }
                s + fs.len() as f64 * eps * v[i].abs()
            }
            Node::Pow(b, k) => {
                let (bv, k) = (v[b.index()], k);
                (k.abs() as f64) * bv.abs().powi(k - 1) * eb[b.index()]
                    + (k.unsigned_abs() as f64 + 1.0) * eps * v[i].abs()
            }
            Node::Call(f, z) => {
                let zv = v[z.index()];
                let dv = match f {
                    Func::Sqrt => 0.5 / zv.sqrt(),
                    Func::Exp => zv.exp(),
                    Func::Ln => 1.0 / zv,
                    Func::Sin => zv.cos(),
                    Func::Cos => zv.sin(),
                    Func::Tanh => 1.0 / zv.cosh().powi(2),
                    Func::Sech2 => 2.0 * zv.tanh() / zv.cosh().powi(2),
                };
                dv.abs() * eb[z.index()] + 4.0 * eps * v[i].abs()
            }
        };
    }
    (v, eb)
}

#[derive(Default, Debug)]
struct Tally {
    values: usize,
    ill_conditioned: usize,
    worst_rel_well: f64,
    worst_of_bound: f64,
    /// Largest relative difference among the ill-conditioned values (for the record).
    worst_rel_ill: f64,
}

/// Compares one program output with the arena value of `id`.
fn compare(t: &mut Tally, ar: &Arena, id: Id, got: f64, symbols: &[f64], what: &str) {
    let (v, eb) = error_bound(ar, id, symbols);
    let (want, bound) = (v[id.index()], eb[id.index()]);
    assert!(want.is_finite() && got.is_finite(), "{what}: program {got} vs arena {want}");
    t.values += 1;
    let diff = (got - want).abs();
    if bound <= 1e-13 * want.abs() {
        let rel = diff / want.abs().max(f64::MIN_POSITIVE);
        t.worst_rel_well = t.worst_rel_well.max(rel);
        assert!(diff <= 1e-12 * want.abs(), "{what}: program {got:e} vs arena {want:e}: relative {rel:e} > 1e-12");
    } else {
        t.ill_conditioned += 1;
        t.worst_of_bound = t.worst_of_bound.max(diff / bound);
        t.worst_rel_ill = t.worst_rel_ill.max(diff / want.abs().max(f64::MIN_POSITIVE));
        assert!(
            diff <= 4.0 * bound,
            "{what} (ill-conditioned): program {got:e} vs arena {want:e}: difference {diff:e} > 4 × error bound {bound:e}"
        );
    }
}

struct Sampler {
    /// Under controller/models/, or `fixtures/…` under codegen/tests/.
    file: &'static str,
    sample: fn(&mut StdRng) -> Vec<(String, f64)>,
}

fn named(names: &[&str], vals: impl IntoIterator<Item = f64>) -> Vec<(String, f64)> {
    names.iter().map(|s| s.to_string()).zip(vals).collect()
}

fn r_values(rng: &mut StdRng, n: usize, scale: f64) -> Vec<(String, f64)> {
    (0..=n).map(|k| (format!("r{k}"), rng.random_range(-scale..scale) * 4f64.powi(k as i32))).collect()
}

const SAMPLERS: &[Sampler] = &[
    Sampler {
        file: "ehs.model",
        sample: |rng| {
            let mut v = named(
                &["x1", "x2", "x3", "x4", "u"],
                [
                    rng.random_range(-7.0..7.0),
                    rng.random_range(-60.0..60.0),
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-10.0..10.0),
                ],
            );
            v.extend(named(
                &["wa", "wb", "wc", "pa", "pb", "pc"],
                [30.0, 2.0, 2.0, 4.63e5, 14.0, 420.0].map(|x| x * rng.random_range(0.5..1.5)),
            ));
            v.extend(named(&["ra", "rb", "Ps", "a"], [50.0, 1.325, 70.0, rng.random_range(50.0..2e4)]));
            v.extend(named(
                &["rho1", "rho2", "rho3", "rho4"],
                [
                    rng.random_range(5.0..100.0),
                    rng.random_range(10.0..300.0),
                    rng.random_range(10.0..3000.0),
                    rng.random_range(1e-4..1e-2),
                ],
            ));
            v.extend(r_values(rng, 4, 6.0));
            v
        },
    },
    Sampler {
        file: "second_order.model",
        sample: |rng| {
            let mut v = named(
                &["q", "w", "u"],
                [rng.random_range(-3.0..3.0), rng.random_range(-10.0..10.0), rng.random_range(-5.0..5.0)],
            );
            v.extend(named(
                &["k", "c", "m"],
                [rng.random_range(1.0..20.0), rng.random_range(0.0..2.0), rng.random_range(0.5..5.0)],
            ));
            v.extend(named(&["rho1", "rho2"], [rng.random_range(0.5..20.0), rng.random_range(0.5..50.0)]));
            v.extend(r_values(rng, 2, 2.0));
            v
        },
    },
    Sampler {
        file: "third_order.model",
        sample: |rng| {
            let mut v = named(
                &["th", "om", "cur", "v"],
                [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-6.0..6.0),
                    rng.random_range(-4.0..4.0),
                    rng.random_range(-12.0..12.0),
                ],
            );
            v.extend(named(
                &["kt", "bf", "ke"],
                [rng.random_range(0.5..3.0), rng.random_range(0.0..1.0), rng.random_range(0.1..2.0)],
            ));
            v.extend(named(&["s", "lind"], [rng.random_range(0.0..1.0), rng.random_range(0.01..0.5)]));
            v.extend(named(
                &["rho1", "rho2", "rho3"],
                [rng.random_range(0.5..20.0), rng.random_range(0.5..30.0), rng.random_range(1.0..200.0)],
            ));
            v.extend(r_values(rng, 3, 2.0));
            v
        },
    },
    Sampler {
        file: "fixtures/fifth_order.model",
        sample: |rng| {
            let mut v = named(&["x1", "x2", "x3", "x4", "x5", "u"], (0..6).map(|_| rng.random_range(-1.5..1.5)));
            v.extend(named(
                &["p1", "p2", "p3", "c1", "c2"],
                [2.0, 0.7, 1.3, 1.0, 4.0].map(|x| x * rng.random_range(0.5..1.5)),
            ));
            v.extend(named(&["rho1", "rho2", "rho3", "rho4", "rho5"], (0..5).map(|_| rng.random_range(0.5..8.0))));
            v.extend(r_values(rng, 5, 0.5));
            v
        },
    },
];

fn path_of(file: &str) -> std::path::PathBuf {
    match file.strip_prefix("fixtures/") {
        Some(f) => fixtures_dir().join(f),
        None => models_dir().join(file),
    }
}

fn symbols_of(d: &Derived, vals: &[(String, f64)]) -> Vec<f64> {
    let b: Vec<(&str, f64)> = vals.iter().map(|(n, x)| (n.as_str(), *x)).collect();
    let s = env(d, &b);
    assert!(s.iter().all(|x| !x.is_nan()), "unset symbol among {:?}", d.arena.symbols());
    s
}

#[test]
fn programs_compute_what_the_arena_computes() {
    const POINTS: usize = 2000;
    for sm in SAMPLERS {
        let d = derive_file(&path_of(sm.file));
        let outputs = codegen::program_outputs(&d.law);
        let names: Vec<&str> = d.law_program.outputs.iter().map(|o| o.0.as_str()).collect();
        let want_names: Vec<&str> = outputs.iter().map(|o| o.0.as_str()).collect();
        assert_eq!(names, want_names, "{}: law program outputs", sm.file);
        let n = d.model.order();
        assert_eq!(d.plant_program.outputs.len(), n);
        let mut rng = StdRng::seed_from_u64(0x5eed);
        let mut tally = Tally::default();
        for p in 0..POINTS {
            let syms = symbols_of(&d, &(sm.sample)(&mut rng));
            let law = d.law_program.run(&syms);
            for ((name, got), (oname, id)) in law.iter().zip(&outputs) {
                assert_eq!(name, oname);
                compare(&mut tally, &d.arena, *id, *got, &syms, &format!("{} point {p} {name}", sm.file));
            }
            let plant = d.plant_program.run(&syms);
            for (i, (name, got)) in plant.iter().enumerate() {
                assert_eq!(name, &format!("f{}", i + 1));
                compare(
                    &mut tally,
                    &d.arena,
                    d.law.lowered.rhs[i],
                    *got,
                    &syms,
                    &format!("{} point {p} {name}", sm.file),
                );
            }
        }
        eprintln!("{}: {tally:?}", sm.file);
        assert_eq!(tally.values, POINTS * (2 * n + 2 + n)); // alpha, e, d, u, d0; f
        // Ill-conditioned values are the exception, not the rule.
        assert!(
            tally.ill_conditioned * 10 <= tally.values,
            "{}: {} of {} values ill-conditioned",
            sm.file,
            tally.ill_conditioned,
            tally.values
        );
    }
}

/// Every temp is written exactly once, and read only after it was written (by instructions, by
/// the outputs and by the domain flag).
fn check_well_formed(p: &Program) -> Result<(), String> {
    let mut written = std::collections::HashSet::new();
    let read_ok = |w: &std::collections::HashSet<u32>, o: &Operand, at: &str| match o {
        Operand::Temp(k) if !w.contains(k) => Err(format!("{at} reads t{k} before it is written")),
        _ => Ok(()),
    };
    for (i, ins) in p.instrs.iter().enumerate() {
        for o in operands(&ins.op) {
            read_ok(&written, &o, &format!("instruction {i} ({:?})", ins.op))?;
        }
        if !written.insert(ins.dst) {
            return Err(format!("t{} written twice", ins.dst));
        }
    }
    for (n, o) in &p.outputs {
        read_ok(&written, o, &format!("output {n}"))?;
    }
    if let Some(o) = &p.domain {
        read_ok(&written, o, "the domain flag")?;
    }
    Ok(())
}

#[test]
fn no_temp_is_read_before_it_is_written() {
    let files: Vec<_> = SAMPLERS.iter().map(|s| path_of(s.file)).collect();
    for f in files {
        let d = derive_file(&f);
        check_well_formed(&d.law_program).unwrap_or_else(|e| panic!("{} law: {e}", f.display()));
        check_well_formed(&d.plant_program).unwrap_or_else(|e| panic!("{} plant: {e}", f.display()));
        assert!(!d.law_program.instrs.is_empty());
    }
    // The checker itself rejects a read-before-write.
    let d = derive_file(&models_dir().join("second_order.model"));
    let mut bad = d.law_program.clone();
    let last = bad.instrs.len() - 1;
    let late = bad.instrs[last].dst;
    bad.instrs[0].op = Op::Neg(Operand::Temp(late));
    assert!(check_well_formed(&bad).is_err(), "a read of t{late} in instruction 0 went unnoticed");
    let mut twice = d.law_program.clone();
    twice.instrs[1].dst = twice.instrs[0].dst;
    assert!(check_well_formed(&twice).is_err(), "a temp written twice went unnoticed");
}

#[test]
fn paper_model_op_counts() {
    let d = derive_file(&models_dir().join("ehs.model"));
    let s = d.law_program.stats();
    eprintln!("ehs law: {s:?}; plant: {:?}", d.plant_program.stats());
    assert!(s.ops <= 130, "ops {} > 130", s.ops);
    assert!(s.divisions <= 8, "divisions {} > 8", s.divisions);
    assert_eq!(s.sqrt, 1, "sqrt");
    assert!(s.transcendental <= 2, "transcendental {} > 2", s.transcendental);
    // The counts are the emitted code's: the header of the generated file says the same.
    let code = d.code("ehs.model");
    let header = format!(
        "// law: ops {}, divisions {}, sqrt {}, transcendental {}; critical path ≈ {} cycles",
        s.ops, s.divisions, s.sqrt, s.transcendental, s.critical_path
    );
    assert!(code.lines().nth(1) == Some(header.as_str()), "header {:?} vs {header:?}", code.lines().nth(1));
}

#[test]
fn derivation_is_deterministic() {
    let files: Vec<_> = SAMPLERS.iter().map(|s| path_of(s.file)).collect();
    for f in files {
        let label = f.file_name().unwrap().to_string_lossy().to_string();
        let a = derive_file(&f).code(&label);
        let b = derive_file(&f).code(&label);
        assert!(a == b, "{label}: two derivations in one thread differ");
        // A fresh thread (fresh thread-locals, e.g. proc-macro2's source map) gives the same bytes.
        let f2 = f.clone();
        let l2 = label.clone();
        let c = std::thread::spawn(move || derive_file(&f2).code(&l2)).join().unwrap();
        assert!(a == c, "{label}: derivation in another thread differs");
        assert!(a.starts_with("// @generated"), "{label}: no header");
    }
}
