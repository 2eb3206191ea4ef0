//! The backstepping recipe of `shared/design/law.md` over a lowered [`Model`].
//!
//! For a strict-feedback chain x_i' = f_i (i = 1…n), write f_i = φ_i + x_{i+1}·b_i with φ_i free
//! of x_{i+1}: b_i collects the terms that carry x_{i+1} as a factor (b_i may itself depend on
//! x_{i+1}), products over sums holding x_{i+1} being multiplied out first ([`expand`]). With
//! e_1 = x_1 − r_0, e_{i+1} = x_{i+1} − α_i, the virtual controls α_i make
//!
//! ```text
//! ė_i = −(ρ_i/ρ_{i−1})·b_{i−1}·e_{i−1} − ρ_i·e_i + b_i·e_{i+1}      (b_0·e_0 = 0)
//! ```
//!
//! so that V = Σ e_i²/(2ρ_i) has V' = −Σ e_i². At the last step the same equation with no
//! e_{n+1} term is affine in u: `D·u + c0 = 0`, and u = −c0/D. Estimates are constants in every
//! time derivative; the time derivative of E(x, r) is Σ ∂E/∂x_i·f_i + Σ ∂E/∂r_k·r_{k+1}.
//!
//! This module knows nothing about Rust tokens.

use crate::expand;
use crate::expr::{Arena, Id, Node};
use crate::model::{Loc, Lowered, Model, ModelError};

/// The derived law: every output is an arena expression.
#[derive(Clone, Debug)]
pub struct Law {
    pub lowered: Lowered,
    /// α_1 … α_{n−1}.
    pub alpha: Vec<Id>,
    /// e_1 … e_n.
    pub e: Vec<Id>,
    /// b_1 … b_{n−1} (the coefficients of x_{i+1} in f_i).
    pub b: Vec<Id>,
    /// The control u = −c0/D.
    pub u: Id,
    /// D = ∂(last equation)/∂u.
    pub d: Id,
    /// ∂f_n/∂u, the input's gain in the model itself: the scale against which D counts as
    /// singular (for the paper, rb).
    pub d0: Id,
    /// How the time derivatives were formed.
    pub sweep: Sweep,
}

/// How [`time_derivative`] applies the model's right-hand sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sweep {
    /// Every seed through one forward-mode sweep: fewest operations.
    Forward,
    /// Seeds whose f_i calls a function through ∂E/∂x_i·f_i: a shorter dependency path for
    /// laws where such a late value would otherwise feed a long chain (the paper's ẋ3), at the
    /// price of extra partials (many, when every f_i is nonlinear).
    LateByPartials,
}

/// Time derivative along the model with the estimates held constant:
/// Σ ∂E/∂x_i·f_i + Σ ∂E/∂r_k·r_{k+1}.
///
/// Seeds go through one forward-mode sweep, which keeps the structure of E. A state whose f_i
/// calls a function (sqrt, exp, tanh…) has a late value, though: pushed through the sweep it
/// enters at the leaves and every operation above it waits for it. With
/// [`Sweep::LateByPartials`] such seeds are applied as ∂E/∂x_i·f_i instead, a single product at
/// the end whose partial is early.
pub fn time_derivative(ar: &mut Arena, low: &Lowered, e: Id, sweep: Sweep) -> Id {
    let mut seeds: Vec<(Id, Id)> = Vec::new();
    let mut late: Vec<(Id, Id)> = Vec::new();
    for (&x, &f) in low.states.iter().zip(&low.rhs) {
        if sweep == Sweep::LateByPartials && has_call(ar, f) {
            late.push((x, f));
        } else {
            seeds.push((x, f));
        }
    }
    for k in 0..low.reference.len() - 1 {
        seeds.push((low.reference[k], low.reference[k + 1]));
    }
    let mut terms = vec![ar.directional(e, &seeds)];
    for (x, f) in late {
        let p = ar.diff(e, x);
        terms.push(ar.mul(&[p, f]));
    }
    ar.add(&terms)
}

/// True when `id` calls a function anywhere below it.
fn has_call(ar: &Arena, id: Id) -> bool {
    match ar.node(id) {
        Node::Const(_) | Node::Sym(_) => false,
        Node::Sum(xs) | Node::Prod(xs) => xs.iter().any(|&x| has_call(ar, x)),
        Node::Pow(b, _) => has_call(ar, b),
        Node::Call(..) => true,
    }
}

/// Splits f into (φ, b) with f = φ + x·b and φ free of x, expanding only what holds x (see
/// [`expand`]). Err: the sub-expression through which f depends on x inseparably.
fn split_factor(ar: &mut Arena, f: Id, x: Id) -> Result<(Id, Id), Id> {
    expand::separate(ar, f, x)
}

/// What `bad` (returned by [`split_factor`]) does with x that keeps f from being φ + x·b.
fn inseparable(ar: &Arena, bad: Id, x: &str) -> String {
    let what = match ar.node(bad) {
        Node::Pow(_, k) if k < 0 => format!("divides by an expression in `{x}`"),
        Node::Call(..) => format!("is a function of `{x}`"),
        _ => format!("depends on `{x}`"),
    };
    format!("`{}` {what}", expand::show(ar, bad))
}

/// Derives the backstepping law of a model, its time derivatives formed as `sweep` says.
pub fn derive(model: &Model, ar: &mut Arena, sweep: Sweep) -> Result<Law, ModelError> {
    derive_bounded(model, ar, sweep, usize::MAX).map(|law| law.expect("no bound"))
}

/// As [`derive`], giving up (`Ok(None)`) as soon as the virtual controls α_1..α_i derived so far
/// are computed from more than `max_nodes` distinct operations ([`operation_nodes`]). They are
/// outputs of the law, so the count only grows with i; it is checked after each step and on the
/// whole law: a sweep that is clearly worse than one already scheduled stops before its costly
/// last steps, or at least before it is scheduled.
pub fn derive_bounded(model: &Model, ar: &mut Arena, sweep: Sweep, max_nodes: usize) -> Result<Option<Law>, ModelError> {
    let prepared = prepare(model, ar)?;
    derive_prepared(model, ar, prepared, sweep, max_nodes)
}

/// What every sweep derives from: the lowered model, checked to be a strict-feedback chain,
/// and its splits f_i = φ_i + x_{i+1}·b_i. A derivation of several sweeps prepares once and
/// gives each sweep a copy of the arena as [`prepare`] left it.
#[derive(Clone, Debug)]
pub struct Prepared {
    low: Lowered,
    b: Vec<Id>,
    phi: Vec<Id>,
}

/// The part of [`derive_bounded`] that does not depend on the sweep.
pub fn prepare(model: &Model, ar: &mut Arena) -> Result<Prepared, ModelError> {
    let low = model.lower(ar)?;
    prepare_lowered(model, ar, low)
}

/// [`prepare`] of the model already lowered into `ar` as `low`.
pub fn prepare_lowered(model: &Model, ar: &mut Arena, low: Lowered) -> Result<Prepared, ModelError> {
    let n = low.states.len();
    let err = |loc: Loc, message: String| ModelError { file: model.file.clone(), loc, message };
    let name = |i: usize| model.states[i].name.as_str();

    // Strict feedback: f_i depends on x_1..x_{i+1} only, and on u only for i = n.
    for i in 0..n {
        for j in (i + 2)..n {
            if ar.depends_on(low.rhs[i], low.states[j]) {
                return Err(err(
                    low.eq_locs[i],
                    format!(
                        "equation for `{}` depends on `{}`: not a strict-feedback chain (f{} may use only {}..{})",
                        name(i),
                        name(j),
                        i + 1,
                        name(0),
                        name((i + 1).min(n - 1))
                    ),
                ));
            }
        }
        if i + 1 < n && ar.depends_on(low.rhs[i], low.input) {
            return Err(err(
                low.eq_locs[i],
                format!(
                    "equation for `{}` depends on the input `{}`: only the last equation may",
                    name(i),
                    model.input.name
                ),
            ));
        }
    }
    if !ar.depends_on(low.rhs[n - 1], low.input) {
        return Err(err(
            low.eq_locs[n - 1],
            format!("the last equation (for `{}`) does not depend on the input `{}`", name(n - 1), model.input.name),
        ));
    }

    let mut b = Vec::new();
    let mut phi = Vec::new();
    for i in 0..n - 1 {
        let (p, bi) = split_factor(ar, low.rhs[i], low.states[i + 1]).map_err(|bad| {
            err(
                low.eq_locs[i],
                format!(
                    "equation for `{}`: {}: f{} cannot be written φ + {}·b with φ free of `{}`",
                    name(i),
                    inseparable(ar, bad, name(i + 1)),
                    i + 1,
                    name(i + 1),
                    name(i + 1)
                ),
            )
        })?;
        if ar.is_zero(bi) {
            return Err(err(
                low.eq_locs[i],
                format!("equation for `{}` has no term with the factor `{}`", name(i), name(i + 1)),
            ));
        }
        b.push(bi);
        phi.push(p);
    }
    Ok(Prepared { low, b, phi })
}

/// [`derive_bounded`] from its [`prepare`]d model, in the arena `prepare` built it in.
pub fn derive_prepared(
    model: &Model,
    ar: &mut Arena,
    prepared: Prepared,
    sweep: Sweep,
    max_nodes: usize,
) -> Result<Option<Law>, ModelError> {
    let Prepared { low, b, phi } = prepared;
    let n = low.states.len();
    let err = |loc: Loc, message: String| ModelError { file: model.file.clone(), loc, message };
    let name = |i: usize| model.states[i].name.as_str();
    let rho = &low.gains;
    let mut alpha: Vec<Id> = Vec::new();
    let mut e: Vec<Id> = vec![ar.sub(low.states[0], low.reference[0])];
    // α̇_{i−1}; α_0 = r0 so α̇_0 = r1.
    let mut alpha_dot_prev = low.reference[1];
    for i in 0..n - 1 {
        // α_i = (α̇_{i−1} − φ_i − (ρ_i/ρ_{i−1})·b_{i−1}·e_{i−1} − ρ_i·e_i) / b_i
        let mut num = vec![alpha_dot_prev, ar.neg(phi[i])];
        if i > 0 {
            let inv = ar.pow(rho[i - 1], -1);
            let m = ar.num(-1.0);
            num.push(ar.mul(&[m, rho[i], inv, b[i - 1], e[i - 1]]));
        }
        let m = ar.num(-1.0);
        num.push(ar.mul(&[m, rho[i], e[i]]));
        let num = ar.add(&num);
        let a = ar.div(num, b[i]);
        alpha.push(a);
        if max_nodes < usize::MAX && operation_nodes(ar, &alpha) > max_nodes {
            return Ok(None);
        }
        e.push(ar.sub(low.states[i + 1], a));
        alpha_dot_prev = time_derivative(ar, &low, a, sweep);
    }
    // Last step: f_n − α̇_{n−1} + (ρ_n/ρ_{n−1})·b_{n−1}·e_{n−1} + ρ_n·e_n = 0, affine in u.
    let last = n - 1;
    let inv = ar.pow(rho[last - 1], -1);
    let coupling = ar.mul(&[rho[last], inv, b[last - 1], e[last - 1]]);
    let damping = ar.mul(&[rho[last], e[last]]);
    let minus_ad = ar.neg(alpha_dot_prev);
    let eq = ar.add(&[low.rhs[last], minus_ad, coupling, damping]);
    let d = ar.diff(eq, low.input);
    let d0 = ar.diff(low.rhs[last], low.input);
    if ar.depends_on(d, low.input) {
        return Err(err(
            low.eq_locs[last],
            format!(
                "the last equation (for `{}`) is not affine in the input `{}`: the law cannot solve for it",
                name(last),
                model.input.name
            ),
        ));
    }
    let zero = ar.num(0.0);
    let c0 = ar.substitute(eq, &[(low.input, zero)]);
    let neg_c0 = ar.neg(c0);
    let u = ar.div(neg_c0, d);
    if let Some(x) = ar.take_error() {
        return Err(err(low.eq_locs[last], format!("deriving the law: {x}")));
    }
    // The whole law, before it is scheduled.
    if max_nodes < usize::MAX && operation_nodes(ar, &[alpha.as_slice(), &[u, d, d0]].concat()) > max_nodes {
        return Ok(None);
    }
    Ok(Some(Law { lowered: low, alpha, e, b, u, d, d0, sweep }))
}

/// The number of distinct operation nodes (sums, products, powers, calls) that `roots` are
/// computed from. The scheduled program of such expressions has about as many operations
/// (0.9–2.1 per node on every bundled model and the issue-11 chains): sharing merges few.
pub fn operation_nodes(ar: &Arena, roots: &[Id]) -> usize {
    ar.reachable(roots).iter().filter(|&&id| !matches!(ar.node(id), Node::Const(_) | Node::Sym(_))).count()
}
