//! Malformed model files: each fixture in tests/fixtures/malformed/ is a small complete model with
//! one defect. The error must point at the defect (line and 1-based column, counted in
//! characters), say what is wrong in one line, and print as `file:line:col: message`.
use codegen::{Derived, ModelError};
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/malformed")
}

/// (fixture, line, column, a substring of the message).
type Row = (&'static str, usize, usize, &'static str);

/// The defects the generator reports correctly today.
const CASES: &[Row] = &[
    // Rust syntax that means something else.
    ("xor.model", 8, 17, "`^` is XOR in Rust, not a power"),
    ("deref.model", 8, 15, "dereference"),
    ("assign.model", 6, 19, "assignment"),
    ("modulo.model", 7, 19, "operator not allowed"),
    ("not_op.model", 7, 15, "`!` is not allowed"),
    ("method.model", 7, 18, "method calls are not allowed: write `sqrt(x)`"),
    ("if.model", 7, 28, "not allowed in a model expression (if)"),
    ("cast.model", 7, 25, "not allowed in a model expression (cast)"),
    ("path.model", 7, 15, "paths are not allowed"),
    ("string.model", 7, 28, "only numeric literals"),
    ("suffix_int.model", 7, 20, "`2u32` has a type suffix"),
    ("suffix_f64.model", 7, 20, "`2f64` has a type suffix"),
    // Names and functions.
    ("unknown_name.model", 7, 11, "unknown name `q`"),
    ("unicode_comment.model", 8, 21, "unknown name `q`"),
    ("let_forward_ref.model", 6, 15, "unknown name `h2`"),
    ("unknown_fn.model", 7, 15, "unknown function `sinh`"),
    ("fn_recursive.model", 6, 17, "unknown function `h`"),
    ("fn_as_value.model", 7, 20, "`sqrt` is a function"),
    ("arity_builtin.model", 7, 17, "`sin` takes 1 argument(s), 2 given"),
    ("arity_fn.model", 8, 15, "`h` takes 1 argument(s), 2 given"),
    ("arity_powi.model", 7, 15, "`powi` takes 2 argument(s), 1 given"),
    ("powi_var.model", 7, 24, "exponent of powi must be an integer literal"),
    ("powi_float.model", 7, 25, "exponent of powi must be an integer literal"),
    ("fn_body_error.model", 6, 13, "`^` is XOR"),
    ("reserved_decl.model", 4, 12, "`r1` is reserved"),
    ("reserved_use.model", 7, 21, "`r0` is reserved"),
    ("gain_in_equation.model", 7, 18, "`rho1` is a backstepping gain (declared in `gains`)"),
    ("gain_in_helper.model", 6, 15, "`rho2` is a backstepping gain (declared in `gains`)"),
    ("shadow_builtin.model", 4, 10, "`tanh` shadows the builtin function"),
    ("keyword_name.model", 4, 10, "expected identifier, found keyword `type`"),
    // Declarations and equations.
    ("dup_decl.model", 4, 10, "`p` is declared twice (first at line 3, column 11)"),
    ("dup_helper.model", 7, 4, "`h` is declared twice (first at line 6, column 5)"),
    ("dup_param.model", 6, 12, "parameter `z` appears twice"),
    ("dup_eq.model", 8, 7, "second equation for `x1` (first at line 6)"),
    ("no_eq.model", 1, 12, "state `x2` has no equation"),
    ("eq_nonstate.model", 8, 5, "`k` is not a declared state"),
    ("gain_count.model", 5, 7, "3 gains declared for 2 states"),
    ("single_state.model", 1, 1, "at least 2 states, found 1"),
    ("two_inputs.model", 2, 1, "exactly one input is supported, found 2"),
    ("states_no_comma.model", 1, 11, "expected `,`"),
    // Sections.
    ("out_of_order.model", 3, 1, "`known` is out of order here: expected `estimated`"),
    ("input_first.model", 1, 1, "`input` is out of order here: expected `states`"),
    ("section_after_eq.model", 8, 1, "`estimated` is out of order here"),
    ("missing_known.model", 4, 1, "`gains` here, but `known` is missing before it: every section is needed, in the order states, input, estimated, known, gains (a model without any writes `known;`)"),
    ("missing_gains.model", 5, 5, "equations come after the `gains` declaration"),
    ("missing_at_eof.model", 4, 1, "missing `gains` declaration"),
    ("empty.model", 1, 1, "missing `states` declaration"),
    ("helper_before_gains.model", 5, 4, "helpers come after the `gains` declaration"),
    ("helper_after_eq.model", 7, 5, "helpers must come before the `dot` equations"),
    ("unknown_item.model", 6, 1, "expected an item"),
    // Constants.
    ("div_zero.model", 7, 18, "division by the constant zero"),
    ("div_zero_folded.model", 7, 18, "division by the constant zero"),
    ("sqrt_negative_const.model", 7, 25, "`sqrt(-2)` is not a finite number"),
    ("exp_overflow.model", 7, 24, "`exp(1000)` is not a finite number"),
    ("ln_zero.model", 7, 23, "`ln(0)` is not a finite number"),
    // Not a strict-feedback chain (reported at the equation: `dot <state>`).
    ("not_strict.model", 6, 5, "the equations for `x1`, `x2` each use `x3` (the chain ends x3 → u)"),
    ("input_early.model", 7, 5, "the equations for `x2`, `x3` each use the input `u`"),
    ("input_via_let.model", 8, 5, "the equations for `x2`, `x3` each use the input `u`"),
    ("no_factor.model", 6, 5, "`sin(x2)` is a function of `x2`: f1 cannot be written φ + x2·b"),
    ("no_coupling.model", 6, 5, "has no term with the factor `x2`"),
    ("no_input.model", 7, 5, "the last equation (for `x2`) does not depend on the input `u`"),
    ("not_affine_square.model", 7, 5, "the last equation (for `x2`) is not affine in the input `u`"),
    ("not_affine_tanh.model", 9, 8, "the last equation (for `x3`) is not affine in the input `u`"),
    ("not_affine_div.model", 7, 5, "the last equation (for `x2`) is not affine in the input `u`"),
    ("not_affine_deep.model", 10, 5, "the last equation (for `x3`) is not affine in the input `u`"),
    // Tokens.
    ("missing_semicolon.model", 7, 1, "expected `;`"),
    ("unbalanced.model", 7, 15, "unclosed `(`"),
    ("extra_paren.model", 7, 17, "unexpected `)`: no `(` is open here"),
    ("mismatched_bracket.model", 7, 23, "`]` closes the `(` opened at line 7, column 15"),
];

/// Defects reported wrongly today (see the report of each failing test below).
const BUG_CASES: &[Row] = &[
    // A float literal's type suffix is ignored (only integer literals are checked).
    ("suffix_float.model", 7, 20, "`2.5f32` has a type suffix"),
    // Constant overflow is reported at line 0, column 0: the location is lost. Expected: the
    // innermost expression whose folding overflowed (its first token).
    ("literal_overflow.model", 7, 20, "not a finite number"),
    ("powi_overflow.model", 7, 20, "not a finite number"),
    ("product_overflow.model", 7, 21, "not a finite number"),
];

fn derive(label: &str, src: &str) -> Result<(), ModelError> {
    Derived::from_source(label, src).map(|_| ())
}

/// Checks one row; returns a description of what is wrong, if anything.
fn check_row(row: &Row, crlf: bool) -> Option<String> {
    let (file, line, column, needle) = *row;
    let src = std::fs::read_to_string(dir().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let src = if crlf { src.replace('\n', "\r\n") } else { src };
    let label = format!("fixtures/malformed/{file}");
    let err = match std::panic::catch_unwind(|| derive(&label, &src)) {
        Err(_) => return Some(format!("{file}: the generator panicked")),
        Ok(Ok(())) => return Some(format!("{file}: accepted")),
        Ok(Err(e)) => e,
    };
    let mut problems = Vec::new();
    if err.file != label {
        problems.push(format!("file {:?}", err.file));
    }
    if (err.loc.line, err.loc.column) != (line, column) {
        problems.push(format!("at {}:{} instead of {line}:{column}", err.loc.line, err.loc.column));
    }
    if !err.message.contains(needle) {
        problems.push(format!("message lacks {needle:?}"));
    }
    if err.message.contains('\n') || err.message.contains('\r') || err.message.trim().is_empty() {
        problems.push("message is not one non-empty line".to_string());
    }
    let shown = err.to_string();
    if shown != format!("{label}:{}:{}: {}", err.loc.line, err.loc.column, err.message) {
        problems.push(format!("Display is {shown:?}"));
    }
    if problems.is_empty() {
        None
    } else {
        Some(format!("{file}{}: {} — got `{shown}`", if crlf { " (CRLF)" } else { "" }, problems.join("; ")))
    }
}

fn check_table(rows: &[Row], crlf: bool) {
    let failures: Vec<String> = rows.iter().filter_map(|r| check_row(r, crlf)).collect();
    assert!(
        failures.is_empty(),
        "{} of {} malformed models reported wrongly:\n{}",
        failures.len(),
        rows.len(),
        failures.join("\n")
    );
}

#[test]
fn malformed_models_are_located_and_explained() {
    assert!(CASES.len() >= 24);
    check_table(CASES, false);
}

/// Windows line endings change neither lines nor columns.
#[test]
fn crlf_line_endings_give_the_same_locations() {
    check_table(CASES, true);
}

/// Every fixture is in a table, every table row has a fixture, and no fixture is listed twice.
#[test]
fn every_fixture_is_tabulated() {
    let mut on_disk: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".model"))
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = CASES.iter().chain(BUG_CASES).map(|r| r.0.to_string()).collect();
    listed.sort();
    let before = listed.len();
    listed.dedup();
    assert_eq!(before, listed.len(), "a fixture is listed twice");
    assert_eq!(on_disk, listed);
}

#[test]
fn float_literal_suffix_is_rejected() {
    check_table(&BUG_CASES[..1], false);
}

#[test]
fn constant_overflow_is_located() {
    check_table(&BUG_CASES[1..], false);
}

/// Valid models that must be accepted: helper bodies must not be checked at a made-up argument
/// value (today `fn` bodies are trial-lowered with every parameter set to the constant 0.5, so
/// `sqrt(z − 1)` folds to sqrt(−0.5) and `1/(2z − 1)` to a division by zero).
#[test]
fn helpers_are_not_evaluated_at_a_dummy_argument() {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut failures = Vec::new();
    for f in ["fn_shifted_sqrt.model", "fn_shifted_div.model"] {
        let src = std::fs::read_to_string(fixtures.join(f)).unwrap();
        if let Err(e) = derive(f, &src) {
            failures.push(format!("rejected: {e}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The table check can fail: a wrong column, a wrong message and an accepted model are caught.
#[test]
fn the_check_itself_detects_mistakes() {
    assert!(check_row(&("xor.model", 8, 16, "`^` is XOR"), false).is_some());
    assert!(check_row(&("xor.model", 9, 17, "`^` is XOR"), false).is_some());
    assert!(check_row(&("xor.model", 8, 17, "dereference"), false).is_some());
    assert!(check_row(&("xor.model", 8, 17, "`^` is XOR"), false).is_none());
}

/// A model that no order of its `states` line makes a chain gets one diagnosis, the same for
/// every order of that line (the chain is inferred from the equations, so the message must not
/// depend on the declaration order either).
#[test]
fn a_broken_chain_is_diagnosed_alike_in_every_declaration_order() {
    let body = "input u;\nestimated p;\nknown c;\ngains rho1, rho2, rho3;\n\
                dot x1 = x2 + p * x3;\ndot x2 = x3;\ndot x3 = c * u;\n";
    let orders = ["x1, x2, x3", "x1, x3, x2", "x2, x1, x3", "x2, x3, x1", "x3, x1, x2", "x3, x2, x1"];
    let errors: Vec<String> = orders
        .iter()
        .map(|o| derive("chain.model", &format!("states {o};\n{body}")).expect_err("not a chain").to_string())
        .collect();
    assert!(
        errors[0].contains("chain.model:6:5: the equations for `x1`, `x2` each use `x3`"),
        "diagnosis: {}",
        errors[0]
    );
    for (o, e) in orders.iter().zip(&errors) {
        assert_eq!(e, &errors[0], "states {o}");
    }
}
