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
    // (Some, None, Ok, Err: `let Some = …` cannot shadow the prelude's variant.)
    for name in ["State", "Params", "LawOutput", "gen", "law", "BLOCKS", "REGRESSION_ERROR", "Some", "None", "Ok", "Err"] {
        let e = err(&format!(
            "states q, w;\ninput u;\nestimated {name};\nknown m;\ngains rho1, rho2;\ndot q = w;\ndot w = {name} * m * u;\n"
        ));
        assert!(e.starts_with("m.model:3:11:") && e.contains("reserved"), "{name}: {e}");
    }
}

/// A declared name the generated code would read as one of its own items fails the build of the
/// generated file with a Rust type error, far from the model: the constants (a binding of that
/// name in a pattern is a constant pattern) and the model's unit struct. Every `pub const` and
/// unit `pub struct` the emitter writes, for every bundled model, must be refused where it is
/// declared, so a new generated item cannot reopen the hole.
#[test]
fn every_generated_constant_and_the_model_type_are_refused_as_names() {
    let mut checked = 0;
    for path in ["ehs", "second_order", "third_order", "dc_motor"] {
        let label = format!("{}/../controller/models/{path}.model", env!("CARGO_MANIFEST_DIR"));
        let code = codegen::generate(std::path::Path::new(&label)).expect("bundled model generates");
        let mut items: Vec<String> = Vec::new();
        // Items at the top level only (associated constants are reached through their type).
        for line in code.lines() {
            let name = |rest: &str| rest.split(|c: char| !(c.is_alphanumeric() || c == '_')).next().map(str::to_string);
            if let Some(rest) = line.strip_prefix("pub const ")
                && !rest.starts_with("fn ")
            {
                items.extend(name(rest));
            } else if let Some(rest) = line.strip_prefix("pub struct ")
                && rest.trim_end().ends_with(';')
            {
                items.extend(name(rest));
            }
        }
        assert!(items.len() >= 7, "{path}: found only {items:?}");
        for name in &items {
            let src = format!(
                "states q, w;\ninput u;\nestimated {name};\nknown m;\ngains rho1, rho2;\ndot q = w;\ndot w = {name} * m * u;\n"
            );
            let file = format!("{path}.model");
            match codegen::Derived::from_source(&file, &src) {
                Ok(_) => panic!("{path}: a parameter named `{name}` (a generated item) was accepted"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.starts_with(&format!("{file}:3:11:")), "{name}: {e}");
                }
            }
            checked += 1;
        }
    }
    assert!(checked >= 28, "{checked}");
    // The message says why, for the model's own type.
    let e = err_in("kx.model", "states q, w;\ninput u;\nestimated Kx;\nknown m;\ngains rho1, rho2;\ndot q = w;\ndot w = Kx * m * u;\n");
    assert!(e.starts_with("kx.model:3:11:") && e.contains("the model's type"), "{e}");
}

fn err_in(file: &str, src: &str) -> String {
    match codegen::Derived::from_source(file, src) {
        Ok(_) => panic!("accepted:\n{src}"),
        Err(e) => e.to_string(),
    }
}

// ---------------------------------------------------------------------------------------------
// Domain conditions survive simplification: the emitted `domain_ok` and the interpreter's
// (`Derived::domain`, what `codegen eval` checks) are false exactly where the model, as written,
// is undefined, even when the simplifier removed the sqrt, ln or divisor.

fn model_with(form: &str, helpers: &str) -> String {
    format!("{HEAD}{helpers}dot q = w + m * ({form});\ndot w = -k * q + m * u;\n")
}

fn symbols(d: &codegen::Derived, q: f64) -> Vec<f64> {
    let vals = [
        ("q", q),
        ("w", 0.3),
        ("k", 1.5),
        ("m", 2.0),
        ("rho1", 3.0),
        ("rho2", 4.0),
        ("r0", 0.1),
        ("r1", 0.2),
        ("r2", 0.3),
        ("u", 0.0),
    ];
    d.arena.symbols().iter().map(|s| vals.iter().find(|v| v.0 == s).map(|v| v.1).unwrap()).collect()
}

/// (interpreter, emitted program) domain flags, and u from each.
fn domain_both(d: &codegen::Derived, q: f64) -> (bool, bool, f64, f64) {
    let syms = symbols(d, q);
    let interp = d.domain.iter().all(|g| g.holds(d.arena.eval(g.arg(), &syms)));
    let mut p = d.law_program.clone();
    let dom = p.domain.expect("a domain flag");
    p.outputs.push(("domain".into(), dom));
    let run = p.run(&syms);
    let u_prog = run.iter().find(|o| o.0 == "u").unwrap().1;
    (interp, run.last().unwrap().1 != 0.0, d.arena.eval(d.law.u, &syms), u_prog)
}

#[test]
fn a_simplification_never_drops_a_domain_condition() {
    // (form, helpers, a point outside its domain, a point inside)
    let cases = [
        ("powi(sqrt(q), 2)", "", -1.0, 2.0),
        ("sqrt(q) * sqrt(q)", "", -1.0, 2.0),
        ("sqrt(q) / sqrt(q) + q", "", -1.0, 2.0),
        ("powi(sqrt(q - 1.0), 4)", "", 0.5, 2.0),
        ("q / q", "", 0.0, 2.0),
        ("powi(q, -1) * q + q", "", 0.0, 2.0),
        ("q * w / (q * w) + q", "", 0.0, 2.0),
        ("ln(q) - ln(q) + q", "", -1.0, 2.0),
        ("ln(q) - ln(q) + q", "", 0.0, 2.0),
        ("sq(q)", "fn sq(z) = powi(sqrt(z), 2);\n", -1.0, 2.0),
        ("g", "let g = sqrt(q) * sqrt(q);\n", -1.0, 2.0),
    ];
    for (form, helpers, outside, inside) in cases {
        let src = model_with(form, helpers);
        let d = codegen::Derived::from_source("m.model", &src).unwrap_or_else(|e| panic!("{form}: {e}"));
        let (i, e, ui, ue) = domain_both(&d, outside);
        assert!(!i && !e, "{form} at q = {outside}: interpreter domain {i}, emitted domain_ok {e}");
        let (i, e, ui2, ue2) = domain_both(&d, inside);
        assert!(i && e, "{form} at q = {inside}: interpreter domain {i}, emitted domain_ok {e}");
        assert!(ui2.is_finite() && (ui2 - ue2).abs() <= 1e-12 * ui2.abs().max(1.0), "{form}: u {ui2} vs {ue2}");
        let _ = (ui, ue);
    }
    // Forms defined everywhere keep `domain_ok` true: ln(exp(q)) (exp > 0), sqrt(q·q + 1).
    for form in ["ln(exp(q))", "sqrt(q * q + 1.0)"] {
        let d = codegen::Derived::from_source("m.model", &model_with(form, "")).unwrap();
        for q in [-3.0, 0.0, 2.0] {
            let (i, e, _, _) = domain_both(&d, q);
            assert!(i && e, "{form} at q = {q}");
        }
    }
}

/// A divisor whose ±∞ reaches the outputs only through a function that maps it to a finite value
/// is checked where the model divides: in the last equation (which the law does not
/// differentiate) `tanh(1/q)` at q = 0 evaluated to 1, `exp(-1/(q·q))` to 0, and `1/(1 + 1/q)` to
/// 0, with `domain_ok` true and a finite u. Where the quotient also reaches an output directly,
/// the non-finite output is the check and nothing is added (the bundled laws: test below).
#[test]
fn a_divisor_behind_a_saturating_function_is_checked() {
    for form in ["tanh(1.0 / q)", "exp(-1.0 / (q * q))", "1.0 / (1.0 + 1.0 / q)", "m * tanh(q / (q * w))"] {
        let src = format!("{HEAD}dot q = w;\ndot w = -k * q + {form} + m * u;\n");
        let d = codegen::Derived::from_source("m.model", &src).unwrap_or_else(|e| panic!("{form}: {e}"));
        let (i, e, ui, ue) = domain_both(&d, 0.0);
        assert!(!i && !e, "{form} at q = 0: interpreter domain {i}, emitted domain_ok {e} (u {ui}, {ue})");
        let (i, e, ui, ue) = domain_both(&d, 0.5);
        assert!(i && e, "{form} at q = 0.5: interpreter domain {i}, emitted domain_ok {e}");
        assert!(ui.is_finite() && (ui - ue).abs() <= 1e-12 * ui.abs().max(1.0), "{form}: u {ui} vs {ue}");
    }
    // A quotient that reaches u directly: at q = 0 u is non-finite, and no check is added.
    let src = format!("{HEAD}dot q = w;\ndot w = -k * q + 1.0 / q + m * u;\n");
    let d = codegen::Derived::from_source("m.model", &src).unwrap();
    assert!(d.law_program.domain.is_none(), "no extra condition for a quotient u carries");
    let (_, _, ui, ue) = domain_both_unchecked(&d, 0.0);
    assert!(!ui.is_finite() && !ue.is_finite(), "u at q = 0: {ui}, {ue}");
}

/// u from the interpreter and the emitted program, for a law without a domain flag.
fn domain_both_unchecked(d: &codegen::Derived, q: f64) -> (bool, bool, f64, f64) {
    let syms = symbols(d, q);
    let run = d.law_program.run(&syms);
    let u_prog = run.iter().find(|o| o.0 == "u").unwrap().1;
    (true, true, d.arena.eval(d.law.u, &syms), u_prog)
}

#[test]
fn the_bundled_laws_check_no_extra_condition() {
    // Every sqrt and ln of the bundled models is still computed by their laws: domain_ok is
    // exactly the law's own checks (the op counts and snapshots did not change).
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../controller/models");
    for name in ["ehs", "dc_motor", "second_order", "third_order"] {
        let src = std::fs::read_to_string(root.join(format!("{name}.model"))).unwrap();
        let d = codegen::Derived::from_source("m.model", &src).unwrap();
        assert!(d.law_program.outputs.iter().all(|o| !o.0.starts_with("guard")), "{name}");
    }
}

// ---------------------------------------------------------------------------------------------
// Deep, long and exponentially expanding input: a clear error at file:line:col, or a result, in
// bounded time, on the 2 MiB stack of a test thread.

fn eq1(rhs: &str, helpers: &str) -> String {
    format!("{HEAD}{helpers}dot q = w + {rhs};\ndot w = -k * q + m * u;\n")
}

fn accepts(src: &str) {
    derived(src);
}

fn derived(src: &str) -> codegen::Derived {
    codegen::Derived::from_source("m.model", src).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn nesting_up_to_the_limit_derives_and_beyond_it_is_an_error_at_the_token() {
    let n = codegen::model::MAX_NESTING - 4;
    accepts(&eq1(&format!("{}q{}", "(".repeat(n), ")".repeat(n)), ""));
    accepts(&eq1(&format!("{}q", "- ".repeat(n)), ""));
    accepts(&eq1(&format!("{}q{}", "sin(".repeat(n), ")".repeat(n)), ""));
    for n in [codegen::model::MAX_NESTING + 1, 3000, 100_000] {
        for (open, close) in [("(", ")"), ("- ", ""), ("sin(", ")")] {
            let e = err(&eq1(&format!("{}q{}", open.repeat(n), close.repeat(n)), ""));
            assert!(e.starts_with("m.model:6:") && e.contains("nests deeper than 64"), "{open} × {n}: {e}");
        }
    }
}

#[test]
fn long_sums_derive_up_to_the_chain_limit_and_beyond_it_are_an_error() {
    let n = codegen::model::MAX_CHAIN;
    // n operators (+ and the `-` of negative exponents), 600 distinct terms (distinct terms make
    // the derivation, not the parser, the cost).
    let terms: Vec<String> = (0..n - 600).map(|k| format!("powi(q, {})", k % 600 + 2)).collect();
    accepts(&eq1(&terms.join(" + "), ""));
    let sum: Vec<&str> = vec!["q"; 100_000];
    let e = err(&eq1(&sum.join(" + "), ""));
    assert!(e.starts_with("m.model:6:") && e.contains("more than 4096 operators"), "{e}");
    // The long sum written with `let` helpers: 50 lets of 2000 terms, 100,000 terms in all.
    let mut helpers = String::new();
    for j in 0..50 {
        let prev = if j == 0 { "q".to_string() } else { format!("s{}", j - 1) };
        let terms: Vec<String> = (0..2000).map(|k| format!("{}.5 * q", k % 7)).collect();
        helpers.push_str(&format!("let s{j} = {prev} + {};\n", terms.join(" + ")));
    }
    accepts(&eq1("s49", &helpers));
}

#[test]
fn long_let_chains_derive_and_deep_ones_are_an_error_at_the_equation() {
    let mut helpers = String::from("let l0 = q;\n");
    for i in 1..20_000 {
        helpers.push_str(&format!("let l{i} = l{} + 1.0;\n", i - 1));
    }
    // Linear: two arena nodes a `let` (its sum and its constant), plus the law's own ≈ 60; a
    // chain expanded once per use, or derived by re-expanding it, would be far past 3 a line.
    let nodes = derived(&eq1("l19999", &helpers)).arena.len();
    assert!(nodes <= 3 * 20_000, "{nodes} arena nodes for 20,000 lets");
    // sin(sin(…)) through helpers: the tree is as deep as the chain.
    let chain = |n: usize| {
        let mut h = String::from("let g0 = sin(q);\n");
        for i in 1..n {
            h.push_str(&format!("let g{i} = sin(g{});\n", i - 1));
        }
        eq1(&format!("g{}", n - 1), &h)
    };
    accepts(&chain(codegen::model::MAX_EXPR_DEPTH - 8));
    let src = chain(5000);
    let e = err(&src);
    assert!(e.starts_with(&format!("m.model:{}:5:", src.lines().count() - 1)) && e.contains("nests"), "{e}");
}

#[test]
fn helpers_calling_helpers_twice_expand_linearly_or_stop_at_the_size_limit() {
    // f_k(z) = f_{k-1}(f_{k-1}(z)): 2^19 applications of f1 in 20 lines.
    let chain = |f1: &str, call: &str| {
        let mut h = format!("fn f1(z) = {f1};\n");
        for i in 2..=20 {
            h.push_str(&format!("fn f{i}(z) = {};\n", call.replace('F', &format!("f{}", i - 1))));
        }
        eq1("f20(q)", &h)
    };
    // Twice on the same argument: one expansion per helper, sin(q)^(2^19): a few nodes a
    // level (124 for 20 levels, 62 without the helpers), not 2^19 copies of sin(q).
    let nodes = derived(&chain("sin(z)", "F(z) * F(z)")).arena.len();
    assert!(nodes <= 62 + 10 * 20, "{nodes} arena nodes for 20 helpers");
    // The reproducer: 2^(2^19)·q overflows, an error.
    let e = err(&chain("z + z", "F(F(z))"));
    assert!(e.starts_with("m.model:") && e.contains("not a finite number"), "{e}");
    // Genuinely exponential (2^19 distinct nested sines): refused at the size limit.
    let e = err(&chain("sin(z) + z", "F(F(z))"));
    assert!(e.starts_with("m.model:") && e.contains("expands beyond"), "{e}");
}

#[test]
fn no_emitted_binding_shadows_a_model_name() {
    // Names like every temporary prefix the emitter may fall back to, and like its outputs.
    let known = "t1, tmp1, v_1, w_1, t_1, t__1, t___1, d, e1, alpha1, d0, domain_ok, f1, phi_q_k";
    let src = format!(
        "states q, w;\ninput u;\nestimated k;\nknown {known};\ngains rho1, rho2;\n\
         dot q = w * (t1 + tmp1 + v_1 + w_1 + t_1 + t__1 + t___1 + d + e1 + alpha1 + d0 + domain_ok + f1 + phi_q_k);\n\
         dot w = -k * q * sin(q) + u;\n"
    );
    let code = codegen::generate_source("m.model", &src).unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<&str> = known.split(", ").chain(["q", "w", "k", "rho1", "rho2", "r0", "r1", "r2"]).collect();
    for line in code.lines() {
        let Some(rest) = line.trim_start().strip_prefix("let ") else { continue };
        let Some((name, _)) = rest.split_once(" =") else { continue };
        assert!(!names.contains(&name), "`{}` rebinds the model's `{name}`", line.trim());
    }
}
