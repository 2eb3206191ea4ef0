//! For the benches only: the paper's law derived with the sweep the generator did *not* keep
//! (plain forward mode), so `cargo bench --bench law` times the choice it made.
fn main() {
    let model = "controller/models/ehs.model";
    println!("cargo:rerun-if-changed={model}");
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let src = std::fs::read_to_string(model).expect("the paper model is readable");
    match codegen::Derived::from_source_sweeps(model, &src, &[codegen::backstep::Sweep::Forward]) {
        Ok(d) => {
            let iface =
                codegen::emit::Interface { type_name: "EhsForward".into(), traits: None, math: codegen::Math::Std, plant_math: None };
            codegen::write_if_changed(&out.join("ehs_forward.rs"), &d.code_for(model, &iface))
                .expect("write forward-mode law");
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
