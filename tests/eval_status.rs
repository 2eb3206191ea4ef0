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
