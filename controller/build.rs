//! Generates every model of `models/` (found there: a file added is generated on the next build)
//! and the test fixtures the equivalence tests compile into `OUT_DIR`, with the registry
//! `models.rs` that `controller::models` includes: one `codegen::Config` call.
fn main() {
    let fixtures = [
        "tests/fixtures/ehs_reordered.model",
        "tests/fixtures/second_order_plus.model",
        "tests/fixtures/ehs_coulomb.model",
        "tests/fixtures/ehs_wa_squared.model",
        "tests/fixtures/coupled.model",
        "tests/fixtures/domain_guards.model",
        "tests/fixtures/ehs_published.model",
        "tests/fixtures/no_estimates.model",
    ];
    // Named from the workspace root (where cargo and ehs run) in the code and in errors.
    let config = codegen::Config::new()
        .model_dir("models")
        .fixtures(fixtures)
        .registry("models.rs", "models")
        .label_prefix("controller/")
        // The plant's exp inlined (controller::math: glibc's exp, its results to the bit).
        .plant_math(codegen::DEFAULT_PLANT_MATH);
    if let Err(e) = config.compile() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
