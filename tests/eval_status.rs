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
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/controller/").to_string() + M::SOURCE;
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
