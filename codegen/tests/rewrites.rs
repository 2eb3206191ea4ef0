//! The simplifications and scheduling rules that make the generated law short and shallow, each
//! on a small expression: what it must produce (node identity or op counts), and that the
//! program still computes the arena's value.
use codegen::backstep::{Sweep, derive};
use codegen::schedule::{Op, Operand, Options, Program, operands, schedule_opts, schedule_with};
use codegen::{Arena, Func, Id};

fn syms(ar: &mut Arena, names: &[&str]) -> Vec<Id> {
    names.iter().map(|n| ar.sym(n)).collect()
}

/// Runs `p` and the arena on the same symbol values and requires agreement to 1e-14 relative.
fn agrees(ar: &Arena, p: &Program, outs: &[(String, Id)], values: &[f64]) {
    let got = p.run(values);
    for ((name, id), (_, g)) in outs.iter().zip(&got) {
        let want = ar.eval(*id, values);
        assert!((g - want).abs() <= 1e-14 * want.abs().max(1.0), "{name}: program {g} vs arena {want}");
    }
}

fn count(p: &Program, f: impl Fn(&Op) -> bool) -> usize {
    p.instrs.iter().filter(|i| f(&i.op)).count()
}

/// Does instruction `dst` depend, directly or through others, on temp `on`?
fn depends(p: &Program, dst: u32, on: u32) -> bool {
    let Some(i) = p.instrs.iter().find(|i| i.dst == dst) else { return false };
    operands(&i.op).iter().any(|o| match o {
        Operand::Temp(k) => *k == on || depends(p, *k, on),
        _ => false,
    })
}

#[test]
fn a_reciprocal_cancels_against_a_sum_whose_terms_all_carry_it() {
    let mut ar = Arena::new();
    let [wa, wb, r1, x] = syms(&mut ar, &["wa", "wb", "rho1", "x"])[..] else { unreachable!() };
    let t1 = ar.mul(&[wa, wb]);
    let t2 = ar.mul(&[wa, r1]);
    let s = ar.sub(t1, t2);
    let inv = ar.pow(wa, -1);
    let got = ar.mul(&[inv, s, x]);
    let diff = ar.sub(wb, r1);
    let want = ar.mul(&[diff, x]);
    assert_eq!(got, want, "ŵa⁻¹·(ŵa·ŵb − ŵa·ρ1)·x must be (ŵb − ρ1)·x");
    // Without a reciprocal to cancel, the sum keeps its form (no blind factoring).
    let kept = ar.mul(&[s, x]);
    assert!(matches!(ar.node(kept), codegen::expr::Node::Prod(fs) if fs.contains(&s)));
}

#[test]
fn a_factor_whose_terms_are_all_negative_gives_its_sign_to_the_product() {
    let mut ar = Arena::new();
    let [a, b, x, c] = syms(&mut ar, &["a", "b", "x", "c"])[..] else { unreachable!() };
    let na = ar.neg(a);
    let nb = ar.neg(b);
    let neg_sum = ar.add(&[na, nb]);
    let got = ar.mul(&[x, neg_sum]);
    let pos = ar.add(&[a, b]);
    let xp = ar.mul(&[x, pos]);
    assert_eq!(got, ar.neg(xp), "x·(−a − b) must be −(x·(a + b))");
    // Scheduled inside a sum, the sign becomes a subtraction: no negation is emitted.
    let y = ar.add(&[c, got]);
    let outs = vec![("y".to_string(), y)];
    let p = schedule_with(&mut ar, &outs, &[]);
    assert_eq!(count(&p, |o| matches!(o, Op::Neg(_))), 0, "{:?}", p.instrs);
    assert_eq!(p.stats().ops, 3, "a + b, x·(a + b), c − …: {:?}", p.instrs);
    agrees(&ar, &p, &outs, &[0.3, -1.7, 2.5, 0.9]);
}

#[test]
fn negative_powers_of_a_sqrt_argument_come_from_one_division_beside_the_sqrt() {
    let mut ar = Arena::new();
    let [ps, x, y, h] = syms(&mut ar, &["Ps", "x", "y", "h"])[..] else { unreachable!() };
    let xy = ar.mul(&[x, y]);
    let z = ar.sub(ps, xy);
    let g = ar.call(Func::Sqrt, z);
    // h/g, h/g² and h/g³: the law's α3, ∂α3/∂x4 and ∂α3/∂x3 have these shapes.
    let outs: Vec<(String, Id)> = (1..=3)
        .map(|k| {
            let gk = ar.pow(g, -k);
            (format!("h/g^{k}"), ar.mul(&[h, gk]))
        })
        .chain([("g".to_string(), g)])
        .collect();
    let p = schedule_with(&mut ar, &outs, &[x, y, h]);
    let s = p.stats();
    assert_eq!((s.divisions, s.sqrt), (1, 1), "{:?}", p.instrs);
    let div = p.instrs.iter().find(|i| matches!(i.op, Op::Div(..))).unwrap().dst;
    let sqrt = p.instrs.iter().find(|i| matches!(i.op, Op::Call(Func::Sqrt, _))).unwrap().dst;
    assert!(!depends(&p, div, sqrt), "1/z waits for sqrt(z): {:?}", p.instrs);
    // sqrt and the division overlap: the path is max(18, 14) + the multiplies, not 18 + 14.
    assert!(s.critical_path < 4 + 4 + 18 + 14, "critical path {}: {:?}", s.critical_path, p.instrs);
    agrees(&ar, &p, &outs, &[70.0, 20.0, 0.8, -3.0]);
}

#[test]
fn products_that_share_factors_compute_them_once() {
    let mut ar = Arena::new();
    let v = syms(&mut ar, &["a", "b", "c", "d", "e", "f"]);
    let p1 = ar.mul(&[v[0], v[1], v[2], v[3], v[4]]);
    let p2 = ar.mul(&[v[5], v[0], v[1], v[2], v[3]]);
    let outs = vec![("p1".to_string(), p1), ("p2".to_string(), p2)];
    let p = schedule_with(&mut ar, &outs, &[]);
    // a·b·c·d once (3), then ·e and ·f: 5 multiplications, not 8.
    assert_eq!(p.stats().ops, 5, "{:?}", p.instrs);
    agrees(&ar, &p, &outs, &[1.1, -0.7, 2.3, 0.4, 1.9, -3.1]);
    // Switched off, the products are built independently.
    let off = schedule_opts(&mut ar, &outs, &[], Options { shared_factors: 0 });
    assert!(off.stats().ops > 5, "{:?}", off.instrs);
    agrees(&ar, &off, &outs, &[1.1, -0.7, 2.3, 0.4, 1.9, -3.1]);
}

#[test]
fn tanh_of_a_half_product_needs_no_abs_and_no_rescaling() {
    let mut ar = Arena::new();
    let [a, x, k] = syms(&mut ar, &["a", "x", "k"])[..] else { unreachable!() };
    let half = ar.num(0.5);
    let z = ar.mul(&[half, a, x]);
    let t = ar.call(Func::Tanh, z);
    let s2 = ar.call(Func::Sech2, z);
    let ks = ar.mul(&[k, s2]);
    let outs = vec![("tanh".to_string(), t), ("k·sech²".to_string(), ks)];
    let p = schedule_with(&mut ar, &outs, &[x]);
    // 2z = a·x (the 0.5 folds), −|a·x| is one copysign, one exp; sech²'s 4 joins k.
    assert_eq!(count(&p, |o| matches!(o, Op::Abs(_))), 0, "{:?}", p.instrs);
    assert_eq!(p.stats().transcendental, 1);
    assert_eq!(
        count(
            &p,
            |o| matches!(o, Op::Mul(Operand::Const(c), _) | Op::Mul(_, Operand::Const(c)) if *c == 0.5 || *c == -2.0)
        ),
        0,
        "{:?}",
        p.instrs
    );
    for &(av, xv) in &[(1e4, 0.002), (1e4, -0.05), (50.0, 1e-3), (2e4, 0.0)] {
        agrees(&ar, &p, &outs, &[av, xv, 3.0]);
    }
}

#[test]
fn the_paper_law_is_shallow() {
    let src = include_str!("../../controller/models/ehs.model");
    let d = codegen::Derived::from_source("ehs.model", src).unwrap();
    let s = d.law_program.stats();
    eprintln!("ehs law: {s:?}");
    // exp (40) + 1/(1 + E) (14) + sqrt (18) + the division by D (14) = 86 of unavoidable latency;
    // the arithmetic around them must stay short. Forward-mode alone (ẋ3 pushed through the
    // tangent sweep) gave 176 here.
    assert!(s.critical_path <= 150, "critical path {} > 150", s.critical_path);
}

/// `Derived::from_source` keeps the sweep whose program costs less: the paper's law (one late
/// seed, ẋ3) takes partials; the fifth-order fixture, where every f_i calls a function, would
/// grow by hundreds of operations that way and stays forward-mode.
#[test]
fn the_cheaper_sweep_is_kept() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (file, want) in [
        (dir.join("../controller/models/ehs.model"), Sweep::LateByPartials),
        (dir.join("tests/fixtures/fifth_order.model"), Sweep::Forward),
    ] {
        let src = std::fs::read_to_string(&file).unwrap();
        let label = file.display().to_string();
        let d = codegen::Derived::from_source(&label, &src).unwrap();
        assert_eq!(d.law.sweep, want, "{label}");
        let model = codegen::Model::parse(&label, &src).unwrap();
        let cost = |sweep| {
            let mut ar = Arena::new();
            let law = derive(&model, &mut ar, sweep).unwrap();
            let low = &law.lowered;
            let varying: Vec<Id> = low.states.iter().chain([&low.input]).chain(&low.reference).copied().collect();
            schedule_opts(&mut ar, &codegen::law_outputs(&law), &varying, Options::default()).stats()
        };
        let (late, forward) = (cost(Sweep::LateByPartials), cost(Sweep::Forward));
        eprintln!("{label}: late-by-partials {late:?}, forward {forward:?}");
        let kept = d.law_program.stats();
        assert_eq!(kept.cost(), late.cost().min(forward.cost()), "{label}");
        assert!(late.cost() != forward.cost(), "{label}: the two sweeps tie, the test shows nothing");
    }
}
