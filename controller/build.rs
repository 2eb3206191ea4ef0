//! Generates every model of `models/` (and the test fixtures the equivalence tests compile) into
//! `OUT_DIR`: one `Config` call, see `codegen::Config`.
fn main() {
    let models = [
        "models/ehs.model",
        "models/second_order.model",
        "models/third_order.model",
        "models/dc_motor.model",
        "tests/fixtures/ehs_reordered.model",
        "tests/fixtures/second_order_plus.model",
        "tests/fixtures/ehs_coulomb.model",
        "tests/fixtures/ehs_wa_squared.model",
        "tests/fixtures/coupled.model",
        "tests/fixtures/domain_guards.model",
        "tests/fixtures/ehs_published.model",
    ];
    if let Err(e) = codegen::Config::new().models(models).compile() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
