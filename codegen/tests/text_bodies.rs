//! The emitter prints the straight-line function bodies as text, not through quote → syn →
//! prettyplease (`emit::body_text`). That text must be exactly what prettyplease prints: for
//! every bundled model, in std and libm math, `prettyplease::unparse(syn::parse_file(code))`
//! gives back the code, byte for byte (the `//` header aside, which syn drops). The snapshots
//! (`snapshots.rs`) then hold the same bytes as before the change.

#[allow(dead_code)]
#[path = "../examples/chain.rs"]
mod chain;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn bundled() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for dir in ["controller/models", "controller/tests/fixtures", "codegen/tests/fixtures"] {
        let mut files: Vec<_> = std::fs::read_dir(root().join(dir))
            .expect("dir")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "model"))
            .collect();
        files.sort();
        for f in files {
            out.push((format!("{dir}/{}", f.file_name().unwrap().to_string_lossy()), std::fs::read_to_string(&f).unwrap()));
        }
    }
    out
}

/// The code after the `//` header and its blank line.
fn without_header(code: &str) -> &str {
    let at = code.find("\n\n").expect("header ends with a blank line");
    &code[at + 2..]
}

fn assert_canonical(label: &str, code: &str) {
    let body = without_header(code);
    let file = syn::parse_file(body).unwrap_or_else(|e| panic!("{label}: emitted code does not parse: {e}"));
    let again = prettyplease::unparse(&file);
    if again != body {
        let first = again.lines().zip(body.lines()).position(|(a, b)| a != b).unwrap_or(0);
        panic!(
            "{label}: not prettyplease's formatting at line {}:\n  emitted:      {:?}\n  prettyplease: {:?}",
            first + 1,
            body.lines().nth(first),
            again.lines().nth(first)
        );
    }
}

#[test]
fn text_bodies_are_prettyplease_formatting() {
    let models = bundled();
    assert!(models.len() >= 9, "found only {} models", models.len());
    for (label, src) in &models {
        let d = codegen::Derived::from_source(label, src).unwrap_or_else(|e| panic!("{e}"));
        for math in [codegen::Math::Std, codegen::Math::Libm, codegen::Math::StdWithExp("crate::math::exp")] {
            assert_canonical(label, &d.code_with(label, math));
        }
    }
}

#[test]
fn long_names_and_a_larger_law_stay_canonical() {
    // Names long enough that some statements pass the text emitter's line limit (those bodies
    // take the token path), and the chain of order 5 (hundreds of statements).
    let long = "states x1, x2_with_a_name_long_enough_to_push_a_let_statement_past_the_margin;\n\
                input u;\nestimated k_of_a_considerable_length_for_a_parameter_name;\nknown;\ngains rho1, rho2;\n\
                dot x1 = x2_with_a_name_long_enough_to_push_a_let_statement_past_the_margin * k_of_a_considerable_length_for_a_parameter_name - sin(x1);\n\
                dot x2_with_a_name_long_enough_to_push_a_let_statement_past_the_margin = u - x1 * x2_with_a_name_long_enough_to_push_a_let_statement_past_the_margin;\n";
    for (label, src) in [("long_names.model".to_string(), long.to_string()), ("chain_5.model".into(), chain::chain_model(5))] {
        let d = codegen::Derived::from_source(&label, &src).unwrap_or_else(|e| panic!("{e}"));
        for math in [codegen::Math::Std, codegen::Math::Libm, codegen::Math::StdWithExp("crate::math::exp")] {
            assert_canonical(&label, &d.code_with(&label, math));
        }
    }
}

#[test]
fn awkward_names_docs_and_labels_stay_canonical() {
    // Every item the emitter prints as text, near and past prettyplease's limits: doc comments
    // longer than the margin (fields, the input), quotes and backslashes in docs, one-field
    // structs (a struct literal short enough for one line), names whose `NAMES` and `to_array`
    // arrays sit at the margin, a long label (`SOURCE`, every doc), blocks with many states.
    let long_doc = "a doc comment long enough to pass the margin of eighty-nine columns by itself, with `code` and \"quotes\" \\ too";
    let mut models = vec![(
        "a/rather/long/directory/name/for/a/model/file/that/keeps/going/awkward_model_label.model".to_string(),
        format!(
            "states\n    /// {long_doc}\n    x1,\n    x2;\n/// {long_doc}\ninput u;\nestimated\n    /// {long_doc}\n    k;\n\
             known\n    /// short\n    c;\ngains rho1, rho2;\ndot x1 = x2;\ndot x2 = k * x2 + c * x1 + u;\n"
        ),
    )];
    for len in 1..=30 {
        let v = |p: &str| format!("{p}{}", "q".repeat(len));
        let (a, b, c, k1, k2) = (v("a"), v("b"), v("c"), v("k"), v("m"));
        models.push((
            format!("sweep_{len}.model"),
            format!(
                "states {a}, {b}, {c};\ninput u;\nestimated {k1}, {k2};\nknown;\ngains rho1, rho2, rho3;\n\
                 dot {a} = {b} * {k1};\ndot {b} = {c} * {k1} - {k2} * {a};\ndot {c} = u - {c} * {k2};\n"
            ),
        ));
    }
    for (label, src) in &models {
        let d = codegen::Derived::from_source(label, src).unwrap_or_else(|e| panic!("{label}: {e}"));
        for math in [codegen::Math::Std, codegen::Math::Libm, codegen::Math::StdWithExp("crate::math::exp")] {
            assert_canonical(label, &d.code_with(label, math));
        }
    }
}

/// The name of every top-level item (`impl`s aside) of the emitted code.
fn item_names(label: &str, code: &str) -> Vec<String> {
    let file = syn::parse_file(without_header(code)).unwrap_or_else(|e| panic!("{label}: does not parse: {e}"));
    file.items
        .iter()
        .filter_map(|it| match it {
            syn::Item::Struct(s) => Some(s.ident.to_string()),
            syn::Item::Enum(e) => Some(e.ident.to_string()),
            syn::Item::Type(t) => Some(t.ident.to_string()),
            syn::Item::Const(c) => Some(c.ident.to_string()),
            syn::Item::Fn(f) => Some(f.sig.ident.to_string()),
            _ => None,
        })
        .collect()
}

#[test]
fn every_item_is_defined_once_with_and_without_traits() {
    // The no-trait interface (law-core) defines `Block` and `Lyapunov` itself: a merge once
    // emitted `Block` twice there while the trait interface stayed correct.
    for (label, src) in &bundled() {
        let d = codegen::Derived::from_source(label, src).unwrap_or_else(|e| panic!("{e}"));
        for traits in [Some(codegen::DEFAULT_TRAITS.to_string()), None] {
            let iface = codegen::emit::Interface {
                type_name: codegen::type_name_of(label),
                traits: traits.clone(),
                math: codegen::Math::Libm,
                plant_math: None,
            };
            let code = d.code_for(label, &iface);
            assert_canonical(label, &code);
            let mut names = item_names(label, &code);
            names.sort();
            let dup: Vec<&String> = names.windows(2).filter(|w| w[0] == w[1]).map(|w| &w[0]).collect();
            assert!(dup.is_empty(), "{label} (traits {traits:?}): items defined twice: {dup:?}");
            for ty in ["State", "Params", "Block", "Lyapunov", "LawOutput"] {
                assert!(names.iter().any(|n| n == ty), "{label} (traits {traits:?}): no `{ty}`");
            }
        }
    }
}
