//! What the emitter prints beyond the law and the plant: a model that is not linear in an
//! estimate still generates its law and plant, with `REGRESSION_ERROR` in place of the
//! regressors; the law's text does not depend on what is emitted after it; with and without
//! traits; generated type names never clash with a model named like one of them. (The values
//! of the emitted functions are checked compiled, in `controller/tests/derived_emitted.rs`.)
mod common;
use codegen::Derived;
use common::*;
use std::process::Command;

fn ehs_src() -> String {
    std::fs::read_to_string(models_dir().join("ehs.model")).unwrap()
}

/// 1-based line of the first line containing `needle`.
fn line_of(src: &str, needle: &str) -> usize {
    src.lines().position(|l| l.contains(needle)).unwrap() + 1
}

/// The text of the item that starts with `start` (up to the next line that is a lone `}`).
fn item<'a>(code: &'a str, start: &str) -> &'a str {
    let i = code.find(start).unwrap_or_else(|| panic!("no `{start}` in the generated code"));
    let len = code[i..].find("\n}\n").unwrap_or_else(|| panic!("`{start}` does not end")) + 3;
    &code[i..i + len]
}

/// The paper model with the pressure gain written wa²: the law divides by b2 = wa² instead of
/// wa and the plant follows the edit, but f2 is not φ0 + Σ θ·φ.
#[test]
fn a_model_nonlinear_in_an_estimate_generates_its_law_and_plant_and_the_error() {
    let src = ehs_src().replacen("wa * x3", "wa * wa * x3", 1);
    let label = "models/ehs_wa2.model";
    let d = Derived::from_source(label, &src).unwrap_or_else(|e| panic!("{e}"));
    let err = d.regression.as_ref().err().expect("the regression is refused");
    let line = line_of(&src, "dot x2");
    let message = format!(
        "{label}:{line}:5: equation for `x2` is not linear in the estimated parameter `wa` (∂f/∂wa depends on `wa`): \
         the identifier needs f = φ0 + Σ θ·φ with every φ free of the estimates"
    );
    assert_eq!(err.to_string(), message);

    let code = d.code(label);
    // The error, verbatim: parameter, equation, line:col.
    let want = format!("pub const REGRESSION_ERROR: Option<&str> = Some(\n    {message:?},\n);");
    assert!(code.contains(&want), "no `{want}` in\n{}", item(&code, "/// Why"));
    assert!(code.contains(&format!("{label}:{line}:5")), "the error names line and column");
    // No regressors function, empty regressors and blocks; the law, the plant and the other
    // derived functions are there.
    assert!(!code.contains("pub fn regressors("), "a regressors function for a model it does not fit");
    assert!(code.contains("pub struct Regressors {}"), "{}", item(&code, "pub struct Regressors"));
    assert!(code.contains("pub const BLOCKS: &[Block] = &[];"));
    assert!(
        code.contains("fn regressors(_x: State, _k: Known, _u: f64) -> Regressors {\n        Regressors {}\n    }")
    );
    for f in ["pub fn law(", "pub fn plant(", "pub fn jacobian(", "pub fn lyapunov("] {
        assert!(code.contains(f), "no `{f}`");
    }
    assert!(
        code.lines().nth(2) == Some("// regressors: none, the model is not linear in its estimates (REGRESSION_ERROR)"),
        "{}",
        code.lines().take(6).collect::<Vec<_>>().join("\n")
    );
    // The law divides by wa² (b2), the plant multiplies by it.
    let law = item(&code, "pub fn law(");
    let plant = item(&code, "pub fn plant(");
    assert!(law.contains("wa * wa") && plant.contains("wa * wa"), "{law}\n{plant}");

    // `codegen stats` on it succeeds and says why there are no regressors.
    let dir = std::env::temp_dir().join(format!("codegen-emitted-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("ehs_wa2.model");
    std::fs::write(&file, &src).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_codegen")).args(["stats", file.to_str().unwrap()]).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let reg = text.lines().find(|l| l.starts_with("regressors: ")).unwrap_or_else(|| panic!("{text}"));
    assert!(reg.starts_with("regressors: none, not linear in the estimates: "), "{reg}");
    assert!(reg.ends_with(&format!(":{line}:5: {}", message.split_once(":5: ").unwrap().1)), "{reg}");
    assert!(
        text.lines().any(|l| l.starts_with("jacobian: ops ")) && text.lines().any(|l| l.starts_with("lyapunov: ops "))
    );
}

/// Each parameter and each equation are named: the first estimate that breaks linearity, in
/// the equation where it does.
#[test]
fn the_regression_error_names_the_parameter_and_the_equation() {
    for (from, to, eq, what) in [
        (
            "pa * x4",
            "pa * pb * x4",
            "dot x3",
            "equation for `x3` is not linear in the estimated parameters `pa` and `pb`",
        ),
        ("wb * x2", "exp(wb) * x2", "dot x2", "equation for `x2` is not linear in the estimated parameter `wb`"),
    ] {
        let src = ehs_src().replacen(from, to, 1);
        let code = Derived::from_source("m.model", &src).unwrap_or_else(|e| panic!("{to}: {e}")).code("m.model");
        let want = format!("\"m.model:{}:5: {what}", line_of(&src, eq));
        assert!(code.contains(&want), "{to}: no {want} in\n{}", item(&code, "/// Why"));
    }
}

/// The law and the plant are printed as before, whatever follows them: their text is the same
/// with traits and without, and the header's law line is the first after the banner.
#[test]
fn the_law_is_unchanged_by_the_derived_items() {
    let d = derive_file(&models_dir().join("ehs.model"));
    let with = d.code("models/ehs.model");
    let iface = codegen::emit::Interface {
        type_name: "Ehs".into(),
        traits: None,
        math: codegen::Math::Std,
        plant_math: Some(codegen::DEFAULT_PLANT_MATH),
    };
    let without = d.code_for("models/ehs.model", &iface);
    for start in ["pub fn law(", "pub fn plant("] {
        assert_eq!(item(&with, start), item(&without, start));
    }
    // The plant's exp (only there) is the controller's inlined one; the law keeps f64::exp.
    assert!(item(&with, "pub fn plant(").contains("crate::math::exp("), "{}", item(&with, "pub fn plant("));
    assert!(!item(&with, "pub fn law(").contains("crate::math::exp("));
    assert!(item(&with, "pub fn law(").contains(".exp()"));
    let std_plant = d.code_with("models/ehs.model", codegen::Math::Std);
    assert!(!std_plant.contains("crate::math::exp("), "plant_math None: the plant takes `math`");
    let header: Vec<&str> = with.lines().take(7).collect();
    assert_eq!(header[1], "// law: ops 114, divisions 8, sqrt 1, transcendental 1; critical path ≈ 140 cycles");
    for (k, name) in [(2, "regressors"), (3, "signals"), (4, "jacobian"), (5, "lyapunov")] {
        assert!(header[k].starts_with(&format!("// {name}: ops ")), "{header:?}");
    }
    assert_eq!(header[6], "");
    // Traits: the shared types are aliases of the trait module's; without, plain structs.
    assert!(with.contains("pub type Block = crate::model::RegressionBlock;"));
    assert!(with.contains("pub type Lyapunov = crate::model::Lyapunov;"));
    assert!(with.contains("pub type Source = crate::model::RegressorSource;"));
    assert!(without.contains("pub enum Source {"));
    assert!(with.contains("impl crate::model::JacobianValues for Jacobian"));
    assert!(with.contains("impl crate::model::Vector for Regressors"));
    assert!(without.contains("pub struct Block {") && without.contains("pub struct Lyapunov {"));
    assert!(!without.contains("crate::model"), "traits off, yet a trait path");
    assert!(with.contains(
        "pub const BLOCKS: &[Block] = &[\n    Block {\n        states: &[\"x2\"],\n        params: &[\"wa\", \"wb\", \"wc\"],\n    },\n    Block {\n        states: &[\"x3\"],\n        params: &[\"pa\", \"pb\", \"pc\"],\n    },\n];"
    ));
    assert!(with.contains("pub const REGRESSION_ERROR: Option<&str> = None;"));
}

#[test]
fn a_model_named_like_a_generated_type_gets_another_name() {
    assert_eq!(codegen::type_name_of("models/second_order.model"), "SecondOrder");
    assert_eq!(codegen::type_name_of("jacobian.model"), "JacobianModel");
    assert_eq!(codegen::type_name_of("dir/state.model"), "StateModel");
    assert_eq!(codegen::type_name_of("lyapunov.model"), "LyapunovModel");
    assert_eq!(codegen::type_name_of("block.model"), "BlockModel");
    for t in codegen::emit::GENERATED_TYPES {
        let code = codegen::generate_source(&format!("{t}.model"), &ehs_src()).unwrap();
        assert!(code.contains(&format!("pub struct {t}Model;")), "{t}");
    }
    // The prelude's types and variants: `pub struct Option;` hid `Option<&str>` in the
    // generated file, `pub struct Some;` the variant (the build failed inside OUT_DIR).
    for (stem, ty) in [("option", "OptionModel"), ("some", "SomeModel"), ("none", "NoneModel"), ("result", "ResultModel")] {
        assert_eq!(codegen::type_name_of(&format!("models/{stem}.model")), ty);
        let code = codegen::generate_source(&format!("{stem}.model"), &ehs_src()).unwrap();
        assert!(code.contains(&format!("pub struct {ty};")) && code.contains("Option<&str>"), "{stem}");
    }
}

/// A declared estimated parameter or known constant that no equation reads is a warning at its
/// declaration (the law does not depend on it; likely a typo or a leftover); one read only
/// through a helper is used.
#[test]
fn a_declared_name_no_equation_reads_is_a_warning() {
    let src = "states x, v;\ninput u;\nestimated k, zz;\nknown m, kz, c;\ngains rho1, rho2;\n\
               let g = c * x;\ndot x = v;\ndot v = -k * g + m * u;\n";
    codegen::Derived::from_source("m.model", src).expect("still derives");
    let w = codegen::warnings("m.model", src);
    assert_eq!(
        w,
        [
            "m.model:3:14: estimated parameter `zz` is declared but no equation reads it (directly or through a helper)",
            "m.model:4:10: known constant `kz` is declared but no equation reads it (directly or through a helper)",
        ]
    );
    assert!(codegen::warnings("ehs.model", &ehs_src()).is_empty());
}
