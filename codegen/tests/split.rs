//! The strict-feedback split f_i = φ_i + x_{i+1}·b_i is semantic: natural forms such as
//! `k * (x2 - x1)` or `(x2 - sin(x1)) / J` are multiplied out as far as needed to isolate x_{i+1}
//! and give the law of the same model written out by hand; forms where x_{i+1} sits inside a
//! function call or a divisor are rejected at the equation, naming the sub-expression.
use codegen::Derived;
use codegen::expr::{Arena, Id, Node};
use rand::{Rng, SeedableRng, rngs::StdRng};

const TWO: &str = "states x1, x2;
input u;
estimated p, q;
known k, J;
gains rho1, rho2;
";

const THREE: &str = "states x1, x2, x3;
input u;
estimated th1, th2, th3;
known k, J, c;
gains rho1, rho2, rho3;
";

/// (what, natural model, the same model multiplied out by hand). The hand form is one a purely
/// syntactic split accepts (checked by `hand_forms_split_syntactically`).
struct Pair {
    what: &'static str,
    natural: String,
    hand: String,
}

fn pair(what: &'static str, header: &str, helpers: &str, natural: &str, hand: &str, rest: &str) -> Pair {
    Pair { what, natural: format!("{header}{helpers}{natural}\n{rest}"), hand: format!("{header}{hand}\n{rest}") }
}

fn pairs() -> Vec<Pair> {
    // The remaining equations of each chain (the last one already accepted in this shape).
    let two_last = "dot x2 = k * (u - x2) - p * sin(x1);";
    let three_tail = "dot x3 = -th3 * x3 + J * u;";
    vec![
        pair(
            "sum inside a product inside a sum",
            THREE,
            "",
            "dot x1 = x2;\ndot x2 = -th1 * sin(x1) - th2 * (x1 - x3);",
            "dot x1 = x2;\ndot x2 = -th1 * sin(x1) - th2 * x1 + th2 * x3;",
            three_tail,
        ),
        pair(
            "known gain times a difference",
            TWO,
            "",
            "dot x1 = k * (x2 - x1);",
            "dot x1 = k * x2 - k * x1;",
            two_last,
        ),
        pair(
            "quotient of a sum by a known constant",
            TWO,
            "",
            "dot x1 = (x2 - sin(x1)) / J;",
            "dot x1 = x2 / J - sin(x1) / J;",
            two_last,
        ),
        pair(
            "quotient by a literal and an estimate",
            TWO,
            "",
            "dot x1 = (x2 - x1) / (2.0 * p);",
            "dot x1 = 0.5 * x2 / p - 0.5 * x1 / p;",
            two_last,
        ),
        pair(
            "divisor that depends on other states only",
            TWO,
            "",
            "dot x1 = (x2 + x1) / (J * (1.0 + x1 * x1));",
            "dot x1 = x2 / (J * (1.0 + x1 * x1)) + x1 / (J * (1.0 + x1 * x1));",
            two_last,
        ),
        pair(
            "nested parentheses",
            TWO,
            "",
            "dot x1 = p * (x1 + k * (J * (x2 - x1) - sin(x1)));",
            "dot x1 = p * x1 + p * k * J * x2 - p * k * J * x1 - p * k * sin(x1);",
            two_last,
        ),
        pair(
            "product of two sums, only one holds x2",
            TWO,
            "",
            "dot x1 = (1.0 + x1 * x1) * (x2 - p * x1);",
            "dot x1 = (1.0 + x1 * x1) * x2 - p * x1 * (1.0 + x1 * x1);",
            two_last,
        ),
        pair(
            "sum multiplied from the left and from the right",
            TWO,
            "",
            "dot x1 = p * (x2 + cos(x1)) * k;",
            "dot x1 = p * k * x2 + p * k * cos(x1);",
            two_last,
        ),
        pair("unary minus over a sum", TWO, "", "dot x1 = -(x1 - k * x2);", "dot x1 = k * x2 - x1;", two_last),
        pair(
            "unary minus over a scaled sum in the middle equation",
            THREE,
            "",
            "dot x1 = x2;\ndot x2 = -(th1 * (x2 - x3) + th2 * x1);",
            "dot x1 = x2;\ndot x2 = th1 * x3 - th1 * x2 - th2 * x1;",
            three_tail,
        ),
        pair(
            "`let` helper wrapping the coupling",
            TWO,
            "let spring = k * (x2 - x1);\n",
            "dot x1 = spring - q * x1;",
            "dot x1 = k * x2 - k * x1 - q * x1;",
            two_last,
        ),
        pair(
            "`fn` helper wrapping the coupling",
            THREE,
            "fn spring(a, b) = k * (a - b);\n",
            "dot x1 = x2;\ndot x2 = spring(x3, x1) - th1 * x2;",
            "dot x1 = x2;\ndot x2 = k * x3 - k * x1 - th1 * x2;",
            three_tail,
        ),
        pair(
            "implicit form: b depends on x2",
            TWO,
            "",
            "dot x1 = k * (x2 * (1.0 + x2 * x2) - x1);",
            "dot x1 = k * x2 * (1.0 + x2 * x2) - k * x1;",
            two_last,
        ),
        pair(
            "implicit form, the paper's shape (a gain times x3 times a root of x3)",
            THREE,
            "let g = sqrt(c + x3 * x3);\n",
            "dot x1 = x2;\ndot x2 = th1 * (x3 * g - x2);",
            "dot x1 = x2;\ndot x2 = th1 * x3 * sqrt(c + x3 * x3) - th1 * x2;",
            three_tail,
        ),
        pair(
            "product of two sums that both hold x2",
            TWO,
            "",
            "dot x1 = (x2 - x1) * (x2 + x1) + k * x2 * (2.0 + x2 * x2);",
            "dot x1 = x2 * x2 - x1 * x1 + k * x2 * (2.0 + x2 * x2);",
            two_last,
        ),
        pair(
            "power of a sum that holds x2",
            TWO,
            "",
            "dot x1 = powi(x2 - x1, 2) + x2 * (4.0 + k + x2 * x2);",
            "dot x1 = x2 * x2 - 2.0 * x1 * x2 + x1 * x1 + x2 * (4.0 + k + x2 * x2);",
            two_last,
        ),
    ]
}

/// One random point: a value for every symbol but the input, drawn by name.
fn point(rng: &mut StdRng, d: &Derived) -> Vec<(String, f64)> {
    let m = &d.model;
    let mut out = Vec::new();
    for s in &m.states {
        out.push((s.name.clone(), rng.random_range(-2.0..2.0)));
    }
    for s in m.estimated.iter().chain(&m.known) {
        out.push((s.name.clone(), rng.random_range(0.5..2.0)));
    }
    for s in &m.gains {
        out.push((s.name.clone(), rng.random_range(1.0..10.0)));
    }
    for k in 0..=m.order() {
        out.push((format!("r{k}"), rng.random_range(-3.0..3.0)));
    }
    out
}

/// The law's outputs (u, alphas, e, d) by name, at the named symbol values.
fn outputs(d: &Derived, vals: &[(String, f64)]) -> Vec<(String, f64)> {
    let symbols: Vec<f64> =
        d.arena.symbols().iter().map(|s| vals.iter().find(|(n, _)| n == s).map(|v| v.1).unwrap_or(f64::NAN)).collect();
    let outs = codegen::law_outputs(&d.law);
    let last = outs.iter().map(|o| o.1).max().unwrap();
    let v = d.arena.eval_all(last, &symbols);
    outs.into_iter().map(|(n, id)| (n, v[id.index()])).collect()
}

fn derive(label: &str, src: &str) -> Derived {
    Derived::from_source(label, src).unwrap_or_else(|e| panic!("{label}: rejected: {e}\n{src}"))
}

/// |a − b| ≤ 1e-13·max(|a|, |b|), or ≤ 1e-13 for values near zero.
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-13 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn natural_forms_give_the_hand_expanded_law() {
    let pairs = pairs();
    assert!(pairs.len() >= 10);
    let mut failures = Vec::new();
    for (k, p) in pairs.iter().enumerate() {
        let (nat, hand) = match (Derived::from_source("natural", &p.natural), Derived::from_source("hand", &p.hand)) {
            (Ok(n), Ok(h)) => (n, h),
            (n, h) => {
                for e in [n.err(), h.err()].into_iter().flatten() {
                    failures.push(format!("{}: rejected: {e}", p.what));
                }
                continue;
            }
        };
        let mut rng = StdRng::seed_from_u64(100 + k as u64);
        let mut worst = (0.0f64, String::new());
        for _ in 0..200 {
            let vals = point(&mut rng, &nat);
            let (a, b) = (outputs(&nat, &vals), outputs(&hand, &vals));
            assert_eq!(a.len(), b.len(), "{}", p.what);
            for ((name, x), (_, y)) in a.iter().zip(&b) {
                assert!(x.is_finite() && y.is_finite(), "{}: {name} = {x} vs {y} at {vals:?}", p.what);
                let rel = (x - y).abs() / x.abs().max(y.abs()).max(1.0);
                if rel > worst.0 {
                    worst = (rel, format!("{name} = {x:e} vs {y:e}"));
                }
                if !close(*x, *y) {
                    failures.push(format!("{}: {name} = {x:e} (natural) vs {y:e} (hand) at {vals:?}", p.what));
                }
            }
        }
        eprintln!("{:<72} worst relative difference {:.1e} ({})", p.what, worst.0, worst.1);
    }
    let shown = failures.iter().take(20).cloned().collect::<Vec<_>>().join("\n");
    assert!(failures.is_empty(), "{} failures:\n{shown}", failures.len());
}

/// The split a purely syntactic rule makes: every term of f's top-level sum is free of x or has x
/// (or a positive power of it) as a direct factor.
fn splits_syntactically(ar: &Arena, f: Id, x: Id) -> bool {
    let terms: Vec<Id> = match ar.node(f) {
        Node::Sum(ts) => ts.to_vec(),
        _ => vec![f],
    };
    let carries = |g: Id| g == x || matches!(ar.node(g), Node::Pow(b, k) if b == x && k >= 1);
    terms.iter().all(|&t| {
        !ar.depends_on(t, x)
            || match ar.node(t) {
                Node::Prod(fs) => fs.iter().any(|&g| carries(g)),
                _ => carries(t),
            }
    })
}

/// The table tests something: each natural form needs the expansion (some equation does not
/// split syntactically) and each hand form does not.
#[test]
fn hand_forms_split_syntactically_and_natural_forms_do_not() {
    let mut failures = Vec::new();
    for p in pairs() {
        let syntactic = |src: &str| -> Result<bool, String> {
            let d = Derived::from_source(p.what, src).map_err(|e| format!("rejected: {e}"))?;
            let low = &d.law.lowered;
            Ok((0..low.states.len() - 1).all(|i| splits_syntactically(&d.arena, low.rhs[i], low.states[i + 1])))
        };
        match (syntactic(&p.hand), syntactic(&p.natural)) {
            (Ok(true), Ok(false)) => {}
            (Ok(false), _) => failures.push(format!("{}: the hand form needs the expansion", p.what)),
            (_, Ok(true)) => failures.push(format!("{}: the natural form splits syntactically", p.what)),
            (h, n) => failures.extend([h.err(), n.err()].into_iter().flatten()),
        }
    }
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
}

/// Line of the first line of `src` containing `needle` (1-based).
fn line_of(src: &str, needle: &str) -> usize {
    src.lines().position(|l| l.contains(needle)).unwrap_or_else(|| panic!("{needle:?} not in {src}")) + 1
}

#[test]
fn inseparable_forms_are_rejected_at_the_equation_with_the_offending_term() {
    let two_last = "dot x2 = -p * x1 + k * u;";
    let three_tail = "dot x3 = -th3 * x3 + J * u;";
    // (model text, the equation's `dot` line prefix, substrings of the message).
    let cases: Vec<(String, &str, Vec<&str>)> = vec![
        (
            format!("{TWO}dot x1 = sin(x2);\n{two_last}"),
            "dot x1",
            vec!["equation for `x1`: `sin(x2)` is a function of `x2`", "f1 cannot be written φ + x2·b"],
        ),
        (
            format!("{TWO}dot x1 = 1.0 / (x2 + x1);\n{two_last}"),
            "dot x1",
            vec!["`1.0 / (x1 + x2)` divides by an expression in `x2`", "with φ free of `x2`"],
        ),
        (format!("{TWO}dot x1 = x1 / x2;\n{two_last}"), "dot x1", vec!["`1.0 / x2` divides by an expression in `x2`"]),
        (
            format!("{TWO}dot x1 = powi(x2 + x1, -2);\n{two_last}"),
            "dot x1",
            vec!["`1.0 / powi(x1 + x2, 2)` divides by an expression in `x2`"],
        ),
        (
            format!("{TWO}dot x1 = k * (x2 - x1) / (1.0 + x2 * x2);\n{two_last}"),
            "dot x1",
            vec!["`1.0 / (1.0 + powi(x2, 2))` divides by an expression in `x2`"],
        ),
        (
            format!("{TWO}dot x1 = x2 - sqrt(1.0 + x2 * x2);\n{two_last}"),
            "dot x1",
            vec!["`sqrt(1.0 + powi(x2, 2))` is a function of `x2`"],
        ),
        (format!("{TWO}dot x1 = (x2 - x1) * exp(x2);\n{two_last}"), "dot x1", vec!["`exp(x2)` is a function of `x2`"]),
        (
            format!("{TWO}let h = tanh(p * x2);\n\ndot x1 = q * (x1 - h);\n{two_last}"),
            "dot x1",
            vec!["`tanh(x2 * p)` is a function of `x2`"],
        ),
        (
            format!("{THREE}dot x1 = x2;\ndot x2 = th1 * (x1 - ln(1.0 + x3 * x3)) + x3;\n{three_tail}"),
            "dot x2",
            vec!["equation for `x2`: `ln(1.0 + powi(x3, 2))` is a function of `x3`", "f2 cannot be written φ + x3·b"],
        ),
    ];
    for (src, eq, needles) in &cases {
        let err = match Derived::from_source("bad.model", src) {
            Ok(_) => panic!("accepted:\n{src}"),
            Err(e) => e,
        };
        assert_eq!((err.loc.line, err.loc.column), (line_of(src, eq), 5), "{err}");
        for n in needles {
            assert!(err.message.contains(n), "message lacks {n:?}: {err}");
        }
        assert!(!err.message.contains('\n'), "{err}");
        assert_eq!(err.to_string(), format!("bad.model:{}:5: {}", err.loc.line, err.message));
    }
}

/// Forms that look inseparable but are not: x2 is a factor of the whole term, so the term goes
/// to b whole (b may depend on x2). b1 is checked against its closed form.
#[test]
fn terms_with_x2_as_a_factor_go_to_b_whole() {
    let two_last = "dot x2 = -p * x1 + k * u;";
    type B = fn(f64, f64, f64) -> f64;
    let cases: [(&str, B); 4] = [
        ("dot x1 = x2 * x2 + 1.0;", |_, x2, _| x2),
        ("dot x1 = x2 * sin(x2) - x1;", |_, x2, _| x2.sin()),
        ("dot x1 = x2 / (x2 + 3.0 + x1 * x1);", |x1, x2, _| 1.0 / (x2 + 3.0 + x1 * x1)),
        // Inside a product: x2·sin(x2) is a term of the sum, which is distributed over.
        ("dot x1 = p * (x2 * sin(x2) - x1) + x2;", |_, x2, p| p * x2.sin() + 1.0),
    ];
    let mut rng = StdRng::seed_from_u64(7);
    for (eq, b) in cases {
        let src = format!("{TWO}{eq}\n{two_last}");
        let d = derive(eq, &src);
        for _ in 0..20 {
            let (x1, x2, p) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.5..2.0));
            let vals = [("x1", x1), ("x2", x2), ("p", p)];
            let syms: Vec<f64> = d
                .arena
                .symbols()
                .iter()
                .map(|s| vals.iter().find(|v| v.0 == s).map(|v| v.1).unwrap_or(f64::NAN))
                .collect();
            let got = d.arena.eval(d.law.b[0], &syms);
            let want = b(x1, x2, p);
            assert!((got - want).abs() <= 1e-14 * want.abs().max(1.0), "{eq}: b1 = {got} vs {want}");
        }
    }
}
