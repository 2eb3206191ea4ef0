//! What codegen derives from a model beyond the law, checked numerically on every model file
//! (controller/models and tests/fixtures): the regression identity f_i = φ_i0 + Σ θ_j·φ_ij, the
//! Jacobians against central differences of the plant program, and the Lyapunov monitor
//! against the closed-loop identity V' = −Σ e_i² and a finite difference of V along the flow.
mod common;
use codegen::{Derived, linearise, lyapunov, regression};
use common::*;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::path::PathBuf;

/// Every model file, sorted (both folders; the malformed ones are in a subfolder).
fn all_models() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in [models_dir(), fixtures_dir()] {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "model") {
                out.push(p);
            }
        }
    }
    out.sort();
    assert!(out.len() >= 9, "model files: {out:?}");
    out
}

fn name(p: &std::path::Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// A random value for every symbol, by symbol index: states ±1.5, input ±2, estimated and known
/// 0.5…2, gains 0.5…5, reference ±1. Mild on purpose: these tests check derivatives, not the
/// stiffness of a bench (the paper model at its own scale has its own test).
fn draw(d: &Derived, rng: &mut StdRng) -> Vec<f64> {
    let m = &d.model;
    let is = |list: &[codegen::model::Decl], s: &str| list.iter().any(|x| x.name == s);
    d.arena
        .symbols()
        .iter()
        .map(|s| {
            if is(&m.states, s) {
                rng.random_range(-1.5..1.5)
            } else if *s == m.input.name {
                rng.random_range(-2.0..2.0)
            } else if is(&m.estimated, s) || is(&m.known, s) {
                rng.random_range(0.5..2.0)
            } else if is(&m.gains, s) {
                rng.random_range(0.5..5.0)
            } else {
                assert!(s.starts_with('r'), "unexpected symbol {s}");
                rng.random_range(-1.0..1.0)
            }
        })
        .collect()
}

fn sym(d: &Derived, id: codegen::Id) -> usize {
    match d.arena.node(id) {
        codegen::expr::Node::Sym(k) => k as usize,
        other => panic!("not a symbol: {other:?}"),
    }
}

fn get(out: &[(String, f64)], name: &str) -> f64 {
    out.iter().find(|o| o.0 == name).unwrap_or_else(|| panic!("no output {name}")).1
}

/// Runs a program and checks it computes what the arena says for the same outputs.
fn run_checked(d: &Derived, p: &codegen::Program, ids: &[codegen::Id], syms: &[f64]) -> Vec<(String, f64)> {
    let out = p.run(syms);
    assert_eq!(out.len(), ids.len());
    for ((n, v), &id) in out.iter().zip(ids) {
        let want = d.arena.eval(id, syms);
        assert!((v - want).abs() <= 1e-12 * want.abs().max(1e-300) || v == &want, "{n}: program {v}, arena {want}");
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Regression

#[test]
fn regression_identity_on_every_model() {
    for path in all_models() {
        let mut d = derive_file(&path);
        let low = d.law.lowered.clone();
        let r = regression::derive(&mut d.arena, &d.model, &low).unwrap_or_else(|e| panic!("{e}"));
        for eq in &r.equations {
            for &(_, phi) in &eq.terms {
                assert!(low.estimated.iter().all(|&t| !d.arena.depends_on(phi, t)), "{}: φ reads θ", name(&path));
            }
            assert!(low.estimated.iter().all(|&t| !d.arena.depends_on(eq.phi0, t)), "{}: φ0 reads θ", name(&path));
        }
        // The program's outputs, in order, as ids.
        let ids: Vec<codegen::Id> = r
            .equations
            .iter()
            .filter(|e| e.block.is_some())
            .flat_map(|e| e.terms.iter().map(|t| t.1).chain([e.phi0]))
            .collect();
        let mut rng = StdRng::seed_from_u64(21);
        let (mut points, mut worst) = (0, 0.0f64);
        while points < 200 {
            let syms = draw(&d, &mut rng);
            let f = d.plant_program.run(&syms);
            if f.iter().any(|v| !v.1.is_finite()) {
                continue;
            }
            points += 1;
            let phis = run_checked(&d, &r.program, &ids, &syms);
            for (i, eq) in r.equations.iter().enumerate() {
                let state = &d.model.states[i].name;
                let fi = f[i].1;
                // Equations without a block are not in the program: φ0 = f_i by the arena.
                let phi0 = match eq.block {
                    Some(_) => get(&phis, &format!("phi_{state}_0")),
                    None => d.arena.eval(eq.phi0, &syms),
                };
                let (mut sum, mut scale) = (phi0, phi0.abs());
                for &(j, _) in &eq.terms {
                    let th = syms[sym(&d, low.estimated[j])];
                    let phi = get(&phis, &format!("phi_{state}_{}", d.model.estimated[j].name));
                    sum += th * phi;
                    scale += (th * phi).abs();
                }
                let err = (fi - sum).abs() / scale.max(fi.abs()).max(1e-300);
                worst = worst.max(err);
                assert!(err <= 1e-13, "{}: f_{state} = {fi} but φ0 + Σθφ = {sum}", name(&path));
            }
        }
        eprintln!(
            "{}: {} blocks {:?}, {} regression ops; worst relative identity error {worst:.1e}",
            name(&path),
            r.blocks.len(),
            r.blocks.iter().map(|b| (b.equations.clone(), b.params.clone())).collect::<Vec<_>>(),
            r.program.stats().ops
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Jacobians

/// 4th-order central difference of `g` in one coordinate; also the largest |g| seen (for the
/// roundoff bound).
fn fd4(g: impl Fn(f64) -> Vec<f64>, h: f64) -> (Vec<f64>, f64) {
    let (p1, m1, p2, m2) = (g(h), g(-h), g(2.0 * h), g(-2.0 * h));
    let mag = p1.iter().chain(&m1).chain(&p2).chain(&m2).fold(1.0f64, |m, v| m.max(v.abs()));
    ((0..p1.len()).map(|i| (8.0 * (p1[i] - m1[i]) - (p2[i] - m2[i])) / (12.0 * h)).collect(), mag)
}

#[test]
fn jacobians_match_central_differences_on_every_model() {
    for path in all_models() {
        let mut d = derive_file(&path);
        let low = d.law.lowered.clone();
        let n = low.states.len();
        let jac = linearise::derive(&mut d.arena, &low);
        // Strict feedback: f_i reads x_1…x_{i+1}, and only f_n reads u.
        for i in 0..n {
            for j in i + 2..n {
                assert!(d.arena.is_zero(jac.dfdx[i][j]), "{}: ∂f{}/∂x{} ≠ 0", name(&path), i + 1, j + 1);
            }
            assert_eq!(d.arena.is_zero(jac.dfdu[i]), i + 1 < n, "{}: ∂f{}/∂u", name(&path), i + 1);
        }
        let ids: Vec<codegen::Id> = jac.dfdx.iter().flatten().chain(&jac.dfdu).copied().collect();
        let mut rng = StdRng::seed_from_u64(22);
        let (mut points, mut worst) = (0, 0.0f64);
        let plant = |syms: &[f64]| d.plant_program.run(syms).into_iter().map(|o| o.1).collect::<Vec<f64>>();
        while points < 100 {
            let syms = draw(&d, &mut rng);
            if plant(&syms).iter().any(|v| !v.is_finite()) {
                continue;
            }
            points += 1;
            let out = run_checked(&d, &jac.program, &ids, &syms);
            let columns: Vec<(String, usize)> = (0..n)
                .map(|j| (format!("x{}", j + 1), sym(&d, low.states[j])))
                .chain([("u".to_string(), sym(&d, low.input))])
                .collect();
            for (c, (label, k)) in columns.iter().enumerate() {
                let h = 1e-3 * syms[*k].abs().max(1.0);
                let (fd, mag) = fd4(
                    |s| {
                        let mut v = syms.clone();
                        v[*k] += s;
                        plant(&v)
                    },
                    h,
                );
                for (i, &fd) in fd.iter().enumerate() {
                    let exact = match c < n {
                        true => get(&out, &format!("dfdx_{}_{}", i + 1, c + 1)),
                        false => get(&out, &format!("dfdu_{}", i + 1)),
                    };
                    // Truncation O(h⁴); roundoff of the stencil ≈ 3·ε·max|f|/h.
                    let allowed = 1e-6 * exact.abs() + 30.0 * 3.0 * f64::EPSILON * mag / h;
                    let err = (fd - exact).abs();
                    worst = worst.max(err / allowed);
                    assert!(err <= allowed, "{}: ∂f{}/∂{label} = {exact}, fd {fd}", name(&path), i + 1);
                }
            }
        }
        let nonzero = ids.iter().filter(|&&id| !d.arena.is_zero(id)).count();
        let s = jac.program.stats();
        eprintln!(
            "{}: {nonzero} of {} entries nonzero, {} ops, {} div, {} sqrt, {} transcendental; worst {worst:.1e} of allowed",
            name(&path),
            ids.len(),
            s.ops,
            s.divisions,
            s.sqrt,
            s.transcendental
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Lyapunov monitor

struct MonitorCheck {
    points: usize,
    /// |V' + Σe²| / Σe² at the law's u.
    worst_identity: f64,
    /// Of the allowed error, V' against central differences of V.
    worst_fd: f64,
}

/// At `syms` (u ignored): V' at the law's u against −Σe², V' at another u against the same plus
/// (e_n/ρ_n)·D·Δu (V' is affine in u: only ė_n reads it, with coefficient D), and V' at that u
/// against a central difference of V along the straight line (x + s·f(x, u), r_k + s·r_{k+1}),
/// whose derivative at s = 0 is V' exactly. `weights` scale |f_i| in the step (stiff states
/// get a smaller one). Returns (identity error, fd error / allowed), or None where D ≈ 0.
fn check_monitor(
    d: &Derived,
    mon: &lyapunov::Monitor,
    syms: &[f64],
    other_u: f64,
    weights: &[f64],
    tol_identity: f64,
) -> Option<(f64, f64)> {
    let low = &d.law.lowered;
    let n = low.states.len();
    let iu = sym(d, low.input);
    let u = d.arena.eval(d.law.u, syms);
    let dd = d.arena.eval(d.law.d, syms);
    if !u.is_finite() || dd.abs() < 1e-3 {
        return None;
    }
    let mut at_law = syms.to_vec();
    at_law[iu] = u;
    let ids = [mon.v, mon.v_dot];
    let out = run_checked(d, &mon.program, &ids, &at_law);
    let e: Vec<f64> = d.law.e.iter().map(|&e| d.arena.eval(e, syms)).collect();
    let rho: Vec<f64> = low.gains.iter().map(|&g| syms[sym(d, g)]).collect();
    let sum_e2: f64 = e.iter().map(|x| x * x).sum();
    let v: f64 = e.iter().zip(&rho).map(|(e, r)| e * e / (2.0 * r)).sum();
    assert!((get(&out, "v") - v).abs() <= 1e-14 * v, "V = {} but Σe²/2ρ = {v}", get(&out, "v"));
    let identity = (get(&out, "v_dot") + sum_e2).abs() / sum_e2;
    assert!(identity <= tol_identity, "V' = {} at the law's u but −Σe² = {}", get(&out, "v_dot"), -sum_e2);

    let mut at_u = syms.to_vec();
    at_u[iu] = other_u;
    let vd = get(&run_checked(d, &mon.program, &ids, &at_u), "v_dot");
    let affine = -sum_e2 + e[n - 1] / rho[n - 1] * dd * (other_u - u);
    let scale = sum_e2 + (e[n - 1] / rho[n - 1] * dd * (other_u - u)).abs();
    assert!((vd - affine).abs() <= tol_identity * scale, "V'(u) = {vd} but −Σe² + (e_n/ρ_n)·D·Δu = {affine}");

    let f: Vec<f64> = d.plant_program.run(&at_u).into_iter().map(|o| o.1).collect();
    let h = 1e-4 / (1.0 + f.iter().zip(weights).map(|(f, w)| f.abs() * w).sum::<f64>());
    let (fd, mag) = fd4(
        |s| {
            let mut p = at_u.clone();
            for i in 0..n {
                p[sym(d, low.states[i])] += s * f[i];
            }
            for k in 0..n {
                p[sym(d, low.reference[k])] += s * syms[sym(d, low.reference[k + 1])];
            }
            vec![d.arena.eval(mon.v, &p)]
        },
        h,
    );
    let allowed = 1e-6 * vd.abs() + 30.0 * 3.0 * f64::EPSILON * mag / h;
    let err = (fd[0] - vd).abs();
    assert!(err <= allowed, "V' = {vd} but along the flow {}", fd[0]);
    Some((identity, err / allowed))
}

#[test]
fn lyapunov_monitor_on_every_model() {
    for path in all_models() {
        let mut d = derive_file(&path);
        let mon = lyapunov::derive(&mut d.arena, &d.law);
        let low = d.law.lowered.clone();
        let rn = *low.reference.last().unwrap();
        // V reads r_0…r_{n−1}; its derivative needs r_n, and the input.
        assert!(!d.arena.depends_on(mon.v, rn) && d.arena.depends_on(mon.v_dot, rn), "{}", name(&path));
        assert!(!d.arena.depends_on(mon.v, low.input) && d.arena.depends_on(mon.v_dot, low.input));
        let mut rng = StdRng::seed_from_u64(23);
        let mut c = MonitorCheck { points: 0, worst_identity: 0.0, worst_fd: 0.0 };
        let weights = vec![1.0; low.states.len()];
        let mut tries = 0;
        while c.points < 200 {
            tries += 1;
            assert!(tries < 4000, "{}: too few usable points", name(&path));
            let syms = draw(&d, &mut rng);
            if d.plant_program.run(&syms).iter().any(|v| !v.1.is_finite()) {
                continue;
            }
            let other_u = rng.random_range(-2.0..2.0);
            if let Some((id, fd)) = check_monitor(&d, &mon, &syms, other_u, &weights, 1e-9) {
                c.points += 1;
                c.worst_identity = c.worst_identity.max(id);
                c.worst_fd = c.worst_fd.max(fd);
            }
        }
        let s = mon.program.stats();
        eprintln!(
            "{}: monitor {} ops, {} div, {} sqrt, {} transcendental; {} points, worst |V' + Σe²|/Σe² {:.1e}, fd {:.1e} of allowed",
            name(&path),
            s.ops,
            s.divisions,
            s.sqrt,
            s.transcendental,
            c.points,
            c.worst_identity,
            c.worst_fd
        );
    }
}

/// The paper model at the bench's own scale (law.md: pa ≈ 4.6e5, pa·g ≈ 3.9e6, a steep
/// sigmoid), with the default gains and the paper's, on the paper's reference 2π·sin(4πt).
#[test]
fn lyapunov_monitor_on_the_paper_bench() {
    let mut d = derive_file(&models_dir().join("ehs.model"));
    let mon = lyapunov::derive(&mut d.arena, &d.law);
    let mut rng = StdRng::seed_from_u64(24);
    let params = [
        ("wa", 30.0),
        ("wb", 2.0),
        ("wc", 2.0),
        ("pa", 4.63e5),
        ("pb", 14.0),
        ("pc", 420.0),
        ("ra", 50.0),
        ("rb", 1.325),
        ("Ps", 70.0),
    ];
    let (amp, w) = (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    for (gains, a) in [([50.0, 150.0, 2000.0, 1.5e-4], 300.0), ([50.0, 150.0, 40.0, 0.001], 1e4)] {
        let mut c = MonitorCheck { points: 0, worst_identity: 0.0, worst_fd: 0.0 };
        while c.points < 200 {
            let t: f64 = rng.random_range(0.0..1.0);
            let x = [
                rng.random_range(-7.0..7.0),
                rng.random_range(-60.0..60.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-0.2..0.2),
            ];
            let mut v: Vec<(String, f64)> = params.iter().map(|(n, x)| (n.to_string(), *x)).collect();
            v.push(("a".into(), a));
            for (i, xi) in x.iter().enumerate() {
                v.push((format!("x{}", i + 1), *xi));
            }
            for (i, g) in gains.iter().enumerate() {
                v.push((format!("rho{}", i + 1), *g));
            }
            for k in 0..5 {
                let phase = w * t + k as f64 * std::f64::consts::FRAC_PI_2;
                v.push((format!("r{k}"), amp * w.powi(k) * phase.sin()));
            }
            v.push(("u".into(), 0.0));
            let named: Vec<(&str, f64)> = v.iter().map(|(n, x)| (n.as_str(), *x)).collect();
            let syms = env(&d, &named);
            let other_u = rng.random_range(-10.0..10.0);
            if let Some((id, fd)) = check_monitor(&d, &mon, &syms, other_u, &[1.0, 1.0, 0.1, a], 1e-9) {
                c.points += 1;
                c.worst_identity = c.worst_identity.max(id);
                c.worst_fd = c.worst_fd.max(fd);
            }
        }
        eprintln!(
            "ehs bench, ρ = {gains:?}, a = {a}: {} points, worst |V' + Σe²|/Σe² {:.1e}, fd {:.1e} of allowed",
            c.points, c.worst_identity, c.worst_fd
        );
    }
}
