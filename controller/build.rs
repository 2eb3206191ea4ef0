//! Generates the backstepping law of every model in `MODELS` into `OUT_DIR`.
const MODELS: [&str; 3] = ["ehs", "second_order", "third_order"];

fn main() {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    for name in MODELS {
        let model = format!("models/{name}.model");
        println!("cargo:rerun-if-changed={model}");
        match codegen::generate(std::path::Path::new(&model)) {
            Ok(code) => {
                codegen::write_if_changed(&out.join(format!("{name}.rs")), &code).expect("write generated law");
            }
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(1);
            }
        }
    }
}
