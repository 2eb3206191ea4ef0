//! Isolating the virtual control: f = φ + x·b with φ free of x, expanding only what must be
//! expanded to bring x out.
//!
//! A term is taken apart only when it depends on x without carrying it as a factor:
//! - a term free of x goes to φ as it is;
//! - a term that has x or xᵏ (k ≥ 1) as a factor goes to b whole, divided by x, even when the
//!   rest of it depends on x (b may depend on x, as the paper's pa·g(x3, x4) does);
//! - a sum is split term by term;
//! - a product is distributed over its factors that depend on x: each such factor F = φ_F + x·b_F
//!   (a sum, or a positive integer power of one, taken as that many factors), the others kept
//!   whole. With F_1…F_m those factors and c the product of the rest,
//!   c·Π F_j = c·Π φ_j + x·c·Σ_j (Π_{k<j} F_k)·b_j·(Π_{k>j} φ_k);
//! - a function call or a negative power (a divisor) that depends on x cannot be separated: that
//!   sub-expression is returned as the reason.
//!
//! φ is f at x = 0 and b = (f − φ)/x wherever x ≠ 0, so the split, and the law, do not depend on
//! how f is written.
//!
//! Also [`show`]: an arena expression printed in model-file syntax, for error messages.

use crate::expr::{Arena, Id, Node};
use std::fmt::Write;

/// x or xᵏ (k ≥ 1).
fn carries(ar: &Arena, f: Id, x: Id) -> bool {
    f == x || matches!(ar.node(f), Node::Pow(b, k) if b == x && k >= 1)
}

/// True when the term `t` is x, xᵏ (k ≥ 1), or a product with such a factor.
pub fn has_factor(ar: &Arena, t: Id, x: Id) -> bool {
    match ar.node(t) {
        Node::Prod(fs) => fs.iter().any(|&f| carries(ar, f, x)),
        _ => carries(ar, t, x),
    }
}

/// Writes `e` as φ + x·b, pushing the terms of φ onto `phi` and those of b onto `b`. Err: the
/// sub-expression through which `e` depends on x inseparably (a call or a divisor).
///
/// A sum's terms are visited in order; a term free of x is pushed as it is and one carrying x as
/// a factor as t/x, so an f that splits syntactically is built by exactly the constructor calls
/// of the former syntactic split (same arena, same law, same op counts).
pub fn separate_into(ar: &mut Arena, e: Id, x: Id, phi: &mut Vec<Id>, b: &mut Vec<Id>) -> Result<(), Id> {
    if let Node::Sum(ts) = ar.node(e) {
        // By position: a node's terms never change, and the recursion adds nodes.
        for k in 0..ts.len() {
            let t = ar.operands(e)[k];
            separate_into(ar, t, x, phi, b)?;
        }
        return Ok(());
    }
    if has_factor(ar, e, x) {
        b.push(ar.div(e, x));
        return Ok(());
    }
    if !ar.depends_on(e, x) {
        phi.push(e);
        return Ok(());
    }
    // e depends on x and does not carry it as a factor: distribute over the factors that hold x.
    let factors: Vec<Id> = match ar.node(e) {
        Node::Prod(fs) => fs.to_vec(),
        _ => vec![e],
    };
    let mut rest: Vec<Id> = Vec::new();
    // (F, φ_F, b_F) for each factor holding x, a power Fᵏ counted k times.
    let mut held: Vec<(Id, Id, Id)> = Vec::new();
    for f in factors {
        if !ar.depends_on(f, x) {
            rest.push(f);
            continue;
        }
        let (base, k) = match ar.node(f) {
            Node::Pow(s, k) if k >= 1 => (s, k),
            Node::Sum(_) => (f, 1),
            _ => return Err(f),
        };
        let (p, q) = separate(ar, base, x)?;
        for _ in 0..k {
            held.push((base, p, q));
        }
    }
    let mut phi_fs = rest.clone();
    phi_fs.extend(held.iter().map(|h| h.1));
    phi.push(ar.mul(&phi_fs));
    for j in 0..held.len() {
        let mut fs = rest.clone();
        fs.extend(held[..j].iter().map(|h| h.0));
        fs.push(held[j].2);
        fs.extend(held[j + 1..].iter().map(|h| h.1));
        b.push(ar.mul(&fs));
    }
    Ok(())
}

/// (φ, b) with e = φ + x·b and φ free of x; Err as [`separate_into`].
pub fn separate(ar: &mut Arena, e: Id, x: Id) -> Result<(Id, Id), Id> {
    let (mut phi, mut b) = (Vec::new(), Vec::new());
    separate_into(ar, e, x, &mut phi, &mut b)?;
    Ok((ar.add(&phi), ar.add(&b)))
}

/// Binding strength of the position an expression is printed in.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Prec {
    /// A whole expression or a term of a sum.
    Sum,
    /// A factor of a product.
    Prod,
    /// A divisor.
    Atom,
}

/// `e` in model-file syntax (terms and factors in the arena's canonical order).
pub fn show(ar: &Arena, e: Id) -> String {
    let mut out = String::new();
    put(ar, e, Prec::Sum, false, &mut out);
    out
}

fn num(v: f64) -> String {
    let s = format!("{v}");
    if s.contains(['.', 'e', 'i', 'N']) { s } else { format!("{s}.0") }
}

/// Prints `e` (negated when `flip`) at precedence `p`.
fn put(ar: &Arena, e: Id, p: Prec, flip: bool, out: &mut String) {
    match ar.node(e) {
        Node::Prod(fs) => put_prod(ar, fs, p, flip, out),
        Node::Pow(_, k) if k < 0 => put_prod(ar, &[e], p, flip, out),
        Node::Const(bits) => {
            let v = if flip { -f64::from_bits(bits) } else { f64::from_bits(bits) };
            if v < 0.0 && p > Prec::Sum {
                let _ = write!(out, "({})", num(v));
            } else {
                out.push_str(&num(v));
            }
        }
        _ if flip => {
            let paren = p > Prec::Sum;
            out.push_str(if paren { "(-" } else { "-" });
            put(ar, e, Prec::Prod, false, out);
            if paren {
                out.push(')');
            }
        }
        Node::Sym(k) => out.push_str(&ar.symbols()[k as usize]),
        Node::Sum(ts) => {
            let paren = p > Prec::Sum;
            if paren {
                out.push('(');
            }
            for (i, &t) in ts.iter().enumerate() {
                let neg = match ar.node(t) {
                    Node::Const(bits) => f64::from_bits(bits) < 0.0,
                    Node::Prod(fs) => ar.as_const(fs[0]).is_some_and(|c| c < 0.0),
                    _ => false,
                };
                match (i, neg) {
                    (0, false) => {}
                    (0, true) => out.push('-'),
                    (_, false) => out.push_str(" + "),
                    (_, true) => out.push_str(" - "),
                }
                put(ar, t, Prec::Sum, neg, out);
            }
            if paren {
                out.push(')');
            }
        }
        Node::Pow(b, k) => {
            out.push_str("powi(");
            put(ar, b, Prec::Sum, false, out);
            let _ = write!(out, ", {k})");
        }
        Node::Call(f, z) => {
            let _ = write!(out, "{}(", f.table().name);
            put(ar, z, Prec::Sum, false, out);
            out.push(')');
        }
    }
}

fn put_prod(ar: &Arena, fs: &[Id], p: Prec, flip: bool, out: &mut String) {
    let mut c = 1.0;
    let mut num_fs: Vec<Id> = Vec::new();
    let mut den: Vec<(Id, i32)> = Vec::new();
    for &f in fs {
        match ar.node(f) {
            Node::Const(bits) => c *= f64::from_bits(bits),
            Node::Pow(b, k) if k < 0 => den.push((b, -k)),
            _ => num_fs.push(f),
        }
    }
    if flip {
        c = -c;
    }
    let neg = c < 0.0;
    let c = c.abs();
    let mut body = String::new();
    let mut parts = 0;
    if c != 1.0 || num_fs.is_empty() {
        body.push_str(&num(c));
        parts += 1;
    }
    for &f in &num_fs {
        if parts > 0 {
            body.push_str(" * ");
        }
        put(ar, f, Prec::Prod, false, &mut body);
        parts += 1;
    }
    if !den.is_empty() {
        body.push_str(" / ");
        if den.len() > 1 {
            body.push('(');
        }
        for (i, &(b, k)) in den.iter().enumerate() {
            if i > 0 {
                body.push_str(" * ");
            }
            if k == 1 {
                put(ar, b, if den.len() > 1 { Prec::Prod } else { Prec::Atom }, false, &mut body);
            } else {
                body.push_str("powi(");
                put(ar, b, Prec::Sum, false, &mut body);
                let _ = write!(body, ", {k})");
            }
        }
        if den.len() > 1 {
            body.push(')');
        }
        parts += 1;
    }
    let paren = (neg && p > Prec::Sum) || (p == Prec::Atom && parts > 1);
    if paren {
        out.push('(');
    }
    if neg {
        out.push('-');
    }
    out.push_str(&body);
    if paren {
        out.push(')');
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::Func;

    #[test]
    fn show_prints_model_syntax() {
        let mut ar = Arena::new();
        let x1 = ar.sym("x1");
        let x2 = ar.sym("x2");
        let k = ar.sym("k");
        let s = ar.add(&[x2, x1]);
        let inv = ar.pow(s, -1);
        assert_eq!(show(&ar, inv), "1.0 / (x1 + x2)");
        let d = ar.sub(x1, x2);
        let kd = ar.mul(&[k, d]);
        let m = ar.neg(kd);
        assert_eq!(show(&ar, m), "-k * (x1 - x2)");
        let sn = ar.call(Func::Sin, x2);
        let two = ar.num(2.0);
        let t = ar.mul(&[two, sn]);
        let t = ar.sub(x1, t);
        assert_eq!(show(&ar, t), "x1 - 2.0 * sin(x2)");
        let p = ar.pow(d, 3);
        let q = ar.div(k, p);
        assert_eq!(show(&ar, q), "k / powi(x1 - x2, 3)");
    }

    #[test]
    fn separate_distributes_only_over_factors_holding_x() {
        let mut ar = Arena::new();
        let x1 = ar.sym("x1");
        let x2 = ar.sym("x2");
        let k = ar.sym("k");
        // k·(x2 − x1) = −k·x1 + x2·k
        let d = ar.sub(x2, x1);
        let e = ar.mul(&[k, d]);
        let (phi, b) = separate(&mut ar, e, x2).unwrap();
        let kx1 = ar.mul(&[k, x1]);
        assert_eq!(phi, ar.neg(kx1));
        assert_eq!(b, k);
        // (x2 + x1)²: φ = x1², b = x1 + (x2 + x1)
        let s = ar.add(&[x2, x1]);
        let e = ar.pow(s, 2);
        let (phi, b) = separate(&mut ar, e, x2).unwrap();
        assert_eq!(phi, ar.pow(x1, 2));
        assert_eq!(b, ar.add(&[x1, s]));
        // sin(x2) and 1/(x2 + x1) are not separable.
        let sn = ar.call(Func::Sin, x2);
        let e = ar.mul(&[k, sn]);
        assert_eq!(separate(&mut ar, e, x2), Err(sn));
        let inv = ar.pow(s, -1);
        assert_eq!(separate(&mut ar, inv, x2), Err(inv));
    }
}
