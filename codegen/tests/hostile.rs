//! Inputs a careless user writes that once produced a wrong law with exit 0 or a panic: each is
//! now a clear error at its file:line:col.

fn err(src: &str) -> String {
    match codegen::Derived::from_source("m.model", src) {
        Ok(_) => panic!("accepted:\n{src}"),
        Err(e) => e.to_string(),
    }
}

const HEAD: &str = "states q, w;\ninput u;\nestimated k;\nknown m;\ngains rho1, rho2;\n";

#[test]
fn nested_powers_whose_exponent_overflows_are_an_error_not_one() {
    let e = err(&format!("{HEAD}dot q = w;\ndot w = powi(powi(q, 65536), 65536) + k * m * u;\n"));
    assert!(e.starts_with("m.model:7:"), "{e}");
    assert!(e.contains("65536") && e.contains("range of powi"), "{e}");
    // A product that fits is still fine.
    codegen::Derived::from_source("m.model", &format!("{HEAD}dot q = w;\ndot w = powi(powi(q, 3), 4) + k * m * u;\n"))
        .expect("q^12");
}

#[test]
fn a_raw_identifier_is_refused_where_it_is_declared() {
    let e = err("states r#q, w;\ninput u;\nestimated k;\nknown m;\ngains rho1, rho2;\ndot r#q = w;\ndot w = k * u;\n");
    assert!(e.starts_with("m.model:1:8:") && e.contains("raw identifier"), "{e}");
}

#[test]
fn names_of_generated_items_and_keywords_are_refused() {
    for name in ["State", "Params", "LawOutput", "gen", "law"] {
        let e = err(&format!(
            "states q, w;\ninput u;\nestimated {name};\nknown m;\ngains rho1, rho2;\ndot q = w;\ndot w = {name} * m * u;\n"
        ));
        assert!(e.starts_with("m.model:3:11:") && e.contains("reserved"), "{name}: {e}");
    }
}
