//! Generates the paper's law with `libm` math into `OUT_DIR` (same model file as `controller`),
//! as plain structs and functions: no trait impls, so the crate needs nothing but `core`.
fn main() {
    let config = codegen::Config::new().model("../controller/models/ehs.model").math(codegen::Math::Libm).traits(None);
    if let Err(e) = config.compile() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
