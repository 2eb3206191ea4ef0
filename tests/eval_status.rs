//! `codegen eval`'s status column is the checked API's: the same threshold for a singular D and
//! the same names, in the same order of precedence.
#[allow(dead_code)]
#[path = "../codegen/src/eval_csv.rs"]
mod eval_csv;

use controller::law::LawStatus;

#[test]
fn eval_statuses_are_those_of_the_checked_api() {
    assert_eq!(eval_csv::D_MIN_RATIO, controller::law::D_MIN_RATIO);
    let api = [
        LawStatus::Ok,
        LawStatus::NonFiniteInput,
        LawStatus::SqrtDomain,
        LawStatus::SingularD,
        LawStatus::NonFiniteOutput,
    ];
    assert_eq!(eval_csv::STATUSES, api.map(LawStatus::as_str));
}

/// `codegen eval`'s header for model `M` (read from its model file) against `ehs law`'s.
fn headers<M: controller::Model>() -> (String, String) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/").to_string() + M::SOURCE;
    let src = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let d = codegen::Derived::from_source(M::SOURCE, &src).expect("derives");
    let input = sim::lawcsv::input_columns::<M>().join(",") + "\n";
    let mut out = Vec::new();
    eval_csv::EvalCsv::new(&d, input.as_bytes()).expect("header").run(&mut out).expect("runs");
    let eval = String::from_utf8(out).expect("utf-8").trim_end().to_string();
    (eval, sim::lawcsv::output_columns::<M>().join(","))
}

#[test]
fn codegen_eval_and_ehs_law_write_the_same_header_for_every_model() {
    for name in controller::models::NAMES {
        let (eval, law) = controller::with_model!(*name, headers()).expect("registered");
        assert_eq!(eval, law, "model {name}");
        assert!(law.ends_with(",u,D,status"), "{law}");
    }
}

/// The status of each row, from `codegen eval` (the interpreter) and from `ehs law` (the
/// compiled law through the checked API), on rows that hit every status: zeros (estimates,
/// gains, divisors at their pole), huge and tiny values, negative square-root arguments.
fn statuses<M: controller::Model>() -> (Vec<String>, Vec<String>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/").to_string() + M::SOURCE;
    let src = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let d = codegen::Derived::from_source(M::SOURCE, &src).expect("derives");
    let cols = sim::lawcsv::input_columns::<M>();
    let values = [0.0, 1.0, -1.0, 0.5, 1e-300, 1e300, -3.0, 2.0];
    let mut input = cols.join(",") + "\n";
    for row in 0..400usize {
        let cells: Vec<String> = (0..cols.len())
            .map(|c| {
                let k = (row * 7 + c * 13 + (row / 8) * (c + 1)) % values.len();
                // Mostly ordinary values; one hostile cell in a row now and then.
                if (row + c) % 5 == 0 { values[k].to_string() } else { (1.0 + 0.1 * k as f64).to_string() }
            })
            .collect();
        input += &(cells.join(",") + "\n");
    }
    let mut eval = Vec::new();
    let _ = eval_csv::EvalCsv::new(&d, input.as_bytes()).expect("header").run(&mut eval);
    let mut law = Vec::new();
    sim::lawcsv::run::<M>(input.as_bytes(), &mut law).expect("ehs law runs");
    let last = |out: Vec<u8>| -> Vec<String> {
        String::from_utf8(out).unwrap().lines().skip(1).map(|l| l.rsplit(',').next().unwrap().to_string()).collect()
    };
    (last(eval), last(law))
}

#[test]
fn codegen_eval_and_ehs_law_give_every_row_the_same_status() {
    for name in controller::models::NAMES {
        let (eval, law) = controller::with_model!(*name, statuses()).expect("registered");
        assert_eq!(eval.len(), 400, "model {name}");
        for (i, (a, b)) in eval.iter().zip(&law).enumerate() {
            assert_eq!(a, b, "model {name}, row {}: codegen eval says {a}, ehs law {b}", i + 1);
        }
        // The rows reach more than one status (the comparison is not all `ok`).
        let kinds: std::collections::BTreeSet<&String> = eval.iter().collect();
        assert!(kinds.len() >= 2, "model {name}: only {kinds:?}");
    }
}
