//! Test helpers: evaluate a derived model by symbol name with the arena interpreter.
#![allow(dead_code)]

use codegen::Derived;
use std::path::PathBuf;

pub fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../controller/models")
}

pub fn fixtures_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

pub fn derive_file(path: &std::path::Path) -> Derived {
    let src = std::fs::read_to_string(path).expect("model file");
    Derived::from_source(&path.display().to_string(), &src).unwrap_or_else(|e| panic!("{e}"))
}

/// Symbol values in arena order from (name, value) pairs; missing names are NaN.
pub fn env(d: &Derived, vals: &[(&str, f64)]) -> Vec<f64> {
    d.arena.symbols().iter().map(|s| vals.iter().find(|(n, _)| n == s).map(|v| v.1).unwrap_or(f64::NAN)).collect()
}

pub struct Eval {
    pub u: f64,
    pub d: f64,
    pub alpha: Vec<f64>,
    pub e: Vec<f64>,
    pub f: Vec<f64>,
    pub b: Vec<f64>,
}

/// Law outputs, plant rhs at the law's u, and b_i, by the interpreter.
pub fn eval(d: &Derived, symbols: &[f64]) -> Eval {
    let ar = &d.arena;
    let u = ar.eval(d.law.u, symbols);
    let mut with_u = symbols.to_vec();
    with_u[ar.symbol_index(&d.model.input.name).unwrap()] = u;
    Eval {
        u,
        d: ar.eval(d.law.d, symbols),
        alpha: d.law.alpha.iter().map(|&a| ar.eval(a, symbols)).collect(),
        e: d.law.e.iter().map(|&e| ar.eval(e, symbols)).collect(),
        f: d.law.lowered.rhs.iter().map(|&f| ar.eval(f, &with_u)).collect(),
        b: d.law.b.iter().map(|&b| ar.eval(b, symbols)).collect(),
    }
}
