//! The paper model and its copy with every declaration reordered
//! (`controller/tests/fixtures/ehs_reordered.model`), compiled side by side, through the same
//! code paths: `ehs law` gives the same bytes, and the closed-loop `paper-adaptive` run gives
//! bit-identical values in every column of `timeseries.csv` (columns found by name: the
//! reordered model lists its parameters in its own order).

use controller::Ehs;
use controller::models::ehs_reordered::EhsReordered;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use sim::record::Layout;
use sim::scenario::Scenario;

#[test]
fn ehs_law_is_byte_identical_for_the_reordered_model() {
    let cols = sim::lawcsv::input_columns::<Ehs>();
    assert_ne!(cols, sim::lawcsv::input_columns::<EhsReordered>(), "the copy really is reordered");
    let mut rng = StdRng::seed_from_u64(3);
    let mut text = cols.join(",") + "\n";
    for _ in 0..500 {
        let row: Vec<String> = cols
            .iter()
            .map(|c| {
                let v = match *c {
                    "x3" => rng.random_range(-40.0..40.0),
                    "x4" => rng.random_range(-0.2..0.2),
                    "pa" => rng.random_range(3e5..6e5),
                    "Ps" => 70.0,
                    "a" => 1e4,
                    "rho3" => 2000.0,
                    "rho4" => 1.5e-4,
                    _ => rng.random_range(0.5..50.0),
                };
                format!("{v}")
            })
            .collect();
        text += &(row.join(",") + "\n");
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    assert_eq!(sim::lawcsv::run::<Ehs>(text.as_bytes(), &mut a).expect("paper").rows, 500);
    assert_eq!(sim::lawcsv::run::<EhsReordered>(text.as_bytes(), &mut b).expect("reordered").rows, 500);
    assert_eq!(String::from_utf8(a).expect("utf-8"), String::from_utf8(b).expect("utf-8"));
}

/// Each column of a run by name, as bits.
fn columns(layout: &Layout, res: &sim::run::RunResult) -> Vec<(String, Vec<u64>)> {
    let names = layout.columns();
    let rows: Vec<Vec<f64>> = res.samples.iter().map(|s| s.to_row()).collect();
    let mut out: Vec<(String, Vec<u64>)> =
        names.iter().enumerate().map(|(k, n)| (n.clone(), rows.iter().map(|r| r[k].to_bits()).collect())).collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn paper_adaptive_run_is_bit_identical_for_the_reordered_model() {
    // The bundled paper-adaptive scenario as it is (20 s, load step at 12.24 s).
    let a = Scenario::<Ehs>::load("paper-adaptive").expect("paper scenario");
    let b = Scenario::<EhsReordered>::load("paper-adaptive").expect("reordered scenario");
    let ra = sim::run::run(&a, |_| {}).expect("paper run");
    let rb = sim::run::run(&b, |_| {}).expect("reordered run");
    assert_ne!(ra.layout.params, rb.layout.params, "the copy lists its parameters in another order");
    assert_eq!(ra.samples.len(), rb.samples.len());
    assert_eq!(ra.stats.resets, rb.stats.resets);
    assert!(ra.stats.resets > 0, "the load step resets the identifier");
    let (ca, cb) = (columns(&ra.layout, &ra), columns(&rb.layout, &rb));
    assert_eq!(ca.len(), 24);
    for ((na, va), (nb, vb)) in ca.iter().zip(&cb) {
        assert_eq!(na, nb);
        assert!(va == vb, "column `{na}` differs");
    }
}
