//! Issue 11, derivation scaling: the sweep the generator keeps when it gives up early on the
//! clearly worse one (`backstep::derive_bounded`) is the one a full comparison keeps, and the
//! chains of order n keep (at most) their operation counts.
mod common;
use codegen::Derived;
use codegen::backstep::Sweep;

#[allow(dead_code)]
#[path = "../examples/chain.rs"]
mod chain;

/// (estimated cycles, ops) of the law, as `Derived::from_source` ranks them.
fn key(d: &Derived) -> (u32, usize) {
    let s = d.law_program.stats();
    (s.cost(), s.ops)
}

/// Both sweeps derived and scheduled in full, the cheaper kept (ties: late by partials).
fn full_comparison(label: &str, src: &str) -> (Sweep, (u32, usize)) {
    let lbp = Derived::from_source_sweeps(label, src, &[Sweep::LateByPartials]).expect("derives");
    let fwd = Derived::from_source_sweeps(label, src, &[Sweep::Forward]).expect("derives");
    if key(&fwd) < key(&lbp) { (Sweep::Forward, key(&fwd)) } else { (Sweep::LateByPartials, key(&lbp)) }
}

fn sources() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for dir in [common::models_dir(), common::fixtures_dir()] {
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .expect("dir")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "model"))
            .collect();
        files.sort();
        for f in files {
            out.push((f.display().to_string(), std::fs::read_to_string(&f).expect("model")));
        }
    }
    for n in 2..=9 {
        out.push((format!("chain_{n}.model"), chain::chain_model(n)));
    }
    out
}

#[test]
fn pruned_choice_is_the_full_comparisons() {
    let mut pruned_somewhere = false;
    for (label, src) in sources() {
        let d = Derived::from_source(&label, &src).expect("derives");
        let (sweep, k) = full_comparison(&label, &src);
        assert_eq!((d.law.sweep, key(&d)), (sweep, k), "{label}");
        // The bound of `from_source` (4 × the forward law's cost) against the other sweep's size.
        let fwd = Derived::from_source_sweeps(&label, &src, &[Sweep::Forward]).expect("derives");
        let lbp = Derived::from_source_sweeps(&label, &src, &[Sweep::LateByPartials]).expect("derives");
        let outputs: Vec<_> = codegen::program_outputs(&lbp.law).into_iter().map(|o| o.1).collect();
        let nodes = codegen::backstep::operation_nodes(&lbp.arena, &outputs);
        pruned_somewhere |= nodes > 4 * fwd.law_program.stats().cost() as usize;
    }
    // The chain of order 9 is past the bound: the early stop is exercised, not only the full path.
    assert!(pruned_somewhere);
}

#[test]
fn chain_ops_at_most_the_issue_table() {
    // Issue 11's table (n = 6, 8, 9, 10), and what n = 4, 5, 7 had when it was written.
    for (n, ops) in [(4, 134), (5, 259), (6, 460), (7, 782), (8, 1280), (9, 2040), (10, 3170)] {
        let d = Derived::from_source("chain.model", &chain::chain_model(n)).expect("derives");
        assert!(d.law_program.stats().ops <= ops, "n = {n}: {} ops", d.law_program.stats().ops);
    }
}
