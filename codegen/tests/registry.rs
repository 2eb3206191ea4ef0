//! `Config::model_dir` + `Config::registry`: every `*.model` file of a folder is generated and
//! registered (a module documented from the file's leading comment, `NAMES`, a `with_model!`
//! arm), fixtures get a hidden module only, and a file name that cannot be a module is refused
//! with the file and the reason.

use std::path::{Path, PathBuf};

const SECOND_ORDER: &str = include_str!("../../controller/models/second_order.model");

/// A fresh scratch folder (models in `dir/models`, output in `dir/out`).
fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("codegen-registry-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("models")).expect("models folder");
    dir
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("model file");
    p
}

fn config(dir: &Path) -> codegen::Config {
    codegen::Config::new().model_dir(dir.join("models")).out_dir(dir.join("out")).cargo_directives(false)
}

#[test]
fn a_folder_is_generated_and_registered_in_file_name_order() {
    let dir = scratch("ok");
    let models = dir.join("models");
    write(&models, "zeta_arm.model", &format!("// A second arm.\n// Two lines of doc.\n{SECOND_ORDER}"));
    write(&models, "alpha.model", SECOND_ORDER);
    write(&models, "notes.txt", "not a model");
    let fixture = write(&dir, "fixture_copy.model", &format!("// Test fixture: a copy.\n{SECOND_ORDER}"));
    let written = config(&dir).fixtures([&fixture]).registry("models.rs", "models").compile().expect("compiles");
    let names: Vec<String> = written.iter().map(|p| p.file_name().unwrap().to_string_lossy().to_string()).collect();
    assert_eq!(names, ["alpha.rs", "zeta_arm.rs", "fixture_copy.rs", "models.rs"]);
    let reg = std::fs::read_to_string(dir.join("out/models.rs")).expect("registry");
    assert!(reg.starts_with("// @generated"), "{reg}");
    assert!(reg.contains("pub const NAMES: &[&str] = &[\"alpha\", \"zeta_arm\"];"), "{reg}");
    // Modules in order, the fixture hidden, docs from the leading comment.
    let at = |s: &str| reg.find(s).unwrap_or_else(|| panic!("`{s}` missing from\n{reg}"));
    assert!(
        at("pub mod alpha {") < at("pub mod zeta_arm {") && at("pub mod zeta_arm {") < at("pub mod fixture_copy {")
    );
    assert!(reg.contains("#[doc = \" A second arm.\"]\n#[doc = \" Two lines of doc.\"]"), "{reg}");
    assert!(reg.contains("#[doc(hidden)]\npub mod fixture_copy {"), "{reg}");
    assert!(
        reg.contains("\"zeta_arm\" => ::core::option::Option::Some($f::<$crate::models::zeta_arm::ZetaArm>($($a),*)),")
    );
    assert!(!reg.contains("\"fixture_copy\" =>"), "a fixture is not registered");
    // The registry parses as Rust items.
    syn::parse_file(&reg).expect("the registry is valid Rust");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_file_name_that_cannot_name_a_module_is_refused_with_the_file() {
    for (file, expect) in [
        ("dc-motor.model", "rename the file, e.g. `dc_motor.model`"),
        ("fn.model", "must be a Rust identifier"),
        ("2nd.model", "must be a Rust identifier"),
        ("NAMES.model", "reserved in the registry"),
        ("gen.model", "reserved in the registry"),
    ] {
        let dir = scratch("bad");
        let path = write(&dir.join("models"), file, SECOND_ORDER);
        let err = config(&dir).registry("models.rs", "models").compile().expect_err(file).to_string();
        assert!(err.starts_with(&path.display().to_string()), "{file}: {err}");
        assert!(err.contains(expect), "{file}: {err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn two_models_of_one_name_are_refused() {
    let dir = scratch("dup");
    write(&dir.join("models"), "arm.model", SECOND_ORDER);
    let again = write(&dir, "arm.model", SECOND_ORDER);
    let err = config(&dir).fixtures([&again]).registry("models.rs", "models").compile().expect_err("duplicate");
    assert!(err.to_string().contains("a second model named `arm`"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_missing_folder_is_an_error_naming_it() {
    let dir = scratch("missing");
    let err = codegen::Config::new()
        .model_dir(dir.join("nowhere"))
        .out_dir(dir.join("out"))
        .cargo_directives(false)
        .compile()
        .expect_err("no folder");
    assert!(err.to_string().contains("nowhere"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
