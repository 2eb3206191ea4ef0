//! Reordering any declaration of a model file changes no number: the names bind everything, the
//! chain order comes from the equations, and symbols are registered in order of first use. Checked
//! on the paper model against its hand-reordered copy and on seeded random shuffles of every
//! model's declaration lists, by `codegen eval`'s interpreter and by the emitted law's text.

use codegen::Derived;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn derive(label: &str, src: &str) -> Derived {
    Derived::from_source(label, src).unwrap_or_else(|e| panic!("{e}"))
}

/// Law outputs (alpha.., e.., d, u) at symbol values given by name.
fn eval_by_name(d: &Derived, vals: &[(String, f64)]) -> Vec<u64> {
    let syms: Vec<f64> =
        d.arena.symbols().iter().map(|s| vals.iter().find(|(n, _)| n == s).map_or(0.0, |v| v.1)).collect();
    let outs = codegen::law_outputs(&d.law);
    let last = outs.iter().map(|o| o.1).max().expect("outputs");
    let v = d.arena.eval_all(last, &syms);
    outs.iter().map(|o| v[o.1.index()].to_bits()).collect()
}

/// The emitted law's straight-line body: every `let` of the law function after the destructuring.
fn law_body(code: &str) -> Vec<String> {
    let start = code.find("pub fn law(").expect("law fn");
    let end = code[start..].find("pub fn plant(").map_or(code.len(), |e| start + e);
    code[start..end]
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("let ") && !l.contains(" } = in_"))
        .map(String::from)
        .collect()
}

fn random_point(rng: &mut StdRng, d: &Derived) -> Vec<(String, f64)> {
    d.arena.symbols().iter().map(|s| (s.clone(), rng.random_range(0.2..1.5))).collect()
}

/// The paper point ranges (so sqrt stays in its domain and the law is well conditioned).
fn paper_point(rng: &mut StdRng) -> Vec<(String, f64)> {
    let mut v = |lo: f64, hi: f64| rng.random_range(lo..hi);
    [
        ("x1", v(-6.0, 6.0)),
        ("x2", v(-80.0, 80.0)),
        ("x3", v(-40.0, 40.0)),
        ("x4", v(-0.2, 0.2)),
        ("wa", v(20.0, 40.0)),
        ("wb", v(1.0, 3.0)),
        ("wc", v(1.0, 20.0)),
        ("pa", v(3e5, 6e5)),
        ("pb", v(10.0, 20.0)),
        ("pc", v(300.0, 500.0)),
        ("ra", 50.0),
        ("rb", 1.325),
        ("Ps", 70.0),
        ("a", v(1e2, 1e4)),
        ("rho1", 50.0),
        ("rho2", 150.0),
        ("rho3", 2000.0),
        ("rho4", 1.5e-4),
        ("r0", v(-6.0, 6.0)),
        ("r1", v(-80.0, 80.0)),
        ("r2", v(-1000.0, 1000.0)),
        ("r3", v(-1e4, 1e4)),
        ("r4", v(-1e5, 1e5)),
    ]
    .into_iter()
    .map(|(n, x)| (n.to_string(), x))
    .collect()
}

#[test]
fn the_reordered_paper_model_gives_bit_identical_laws() {
    let read = |p: &str| std::fs::read_to_string(root().join(p)).expect("model file");
    let a = derive("ehs.model", &read("controller/models/ehs.model"));
    let b = derive("ehs_reordered.model", &read("controller/tests/fixtures/ehs_reordered.model"));
    let names = |d: &Derived| d.model.states.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "the chain order comes from the equations");
    assert_eq!(law_body(&a.code("m")), law_body(&b.code("m")), "the emitted law is the same program");
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..2000 {
        let p = paper_point(&mut rng);
        assert_eq!(eval_by_name(&a, &p), eval_by_name(&b, &p));
    }
}

/// Shuffles one declaration line (`estimated …;`, `known …;`) or the states line with its gains
/// (gain i stays with the i-th state name), and the order of the equations.
fn shuffle(src: &str, rng: &mut StdRng) -> String {
    let mut lines: Vec<String> = src.lines().map(String::from).collect();
    let list = |l: &str, kw: &str| l.trim_start().starts_with(&format!("{kw} ")) && l.trim_end().ends_with(';');
    let names = |l: &str, kw: &str| -> Vec<String> {
        l.trim().trim_start_matches(kw).trim_end_matches(';').split(',').map(|s| s.trim().to_string()).collect()
    };
    for kw in ["estimated", "known"] {
        if let Some(i) = lines.iter().position(|l| list(l, kw)) {
            let mut n = names(&lines[i], kw);
            n.shuffle(rng);
            lines[i] = format!("{kw} {};", n.join(", "));
        }
    }
    if let (Some(si), Some(gi)) =
        (lines.iter().position(|l| list(l, "states")), lines.iter().position(|l| list(l, "gains")))
    {
        let (s, g) = (names(&lines[si], "states"), names(&lines[gi], "gains"));
        let mut perm: Vec<usize> = (0..s.len()).collect();
        perm.shuffle(rng);
        lines[si] = format!("states {};", perm.iter().map(|&i| s[i].as_str()).collect::<Vec<_>>().join(", "));
        lines[gi] = format!("gains {};", perm.iter().map(|&i| g[i].as_str()).collect::<Vec<_>>().join(", "));
    }
    let eqs: Vec<usize> = (0..lines.len()).filter(|&i| lines[i].starts_with("dot ")).collect();
    let mut moved: Vec<String> = eqs.iter().map(|&i| lines[i].clone()).collect();
    moved.shuffle(rng);
    for (&i, l) in eqs.iter().zip(moved) {
        lines[i] = l;
    }
    lines.join("\n")
}

#[test]
fn random_reorderings_of_every_model_change_no_number() {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in ["controller/models", "codegen/tests/fixtures", "controller/tests/fixtures"] {
        for e in std::fs::read_dir(root().join(dir)).expect("dir").flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "model") {
                files.push(p);
            }
        }
    }
    files.sort();
    let mut rng = StdRng::seed_from_u64(11);
    let mut checked = 0;
    for f in &files {
        let src = std::fs::read_to_string(f).expect("model");
        // Only single-line declaration lists are shuffled textually (doc comments span lines).
        if src.contains("///") {
            continue;
        }
        let a = derive("m", &src);
        for _ in 0..5 {
            let s2 = shuffle(&src, &mut rng);
            let b = Derived::from_source("m", &s2).unwrap_or_else(|e| panic!("{}: {e}\n{s2}", f.display()));
            assert_eq!(
                law_body(&a.code("m")),
                law_body(&b.code("m")),
                "{}: emitted law differs for\n{s2}",
                f.display()
            );
            for _ in 0..50 {
                let p = random_point(&mut rng, &a);
                assert_eq!(eval_by_name(&a, &p), eval_by_name(&b, &p), "{}", f.display());
            }
            checked += 1;
        }
    }
    assert!(checked >= 30, "only {checked} shuffles checked");
}
