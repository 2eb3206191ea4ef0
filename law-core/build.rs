//! Generates the paper's law with `libm` math into `OUT_DIR` (same model file as `controller`).
fn main() {
    let model = std::path::Path::new("../controller/models/ehs.model");
    println!("cargo:rerun-if-changed={}", model.display());
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    match codegen::generate_with(model, codegen::Math::Libm) {
        Ok(code) => {
            codegen::write_if_changed(&out.join("ehs.rs"), &code).expect("write generated law");
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
