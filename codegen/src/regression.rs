//! The model's equations written linear in the estimated parameters, for the identifier:
//! f_i(x, θ, known, u) = φ_i0 + Σ_j θ_j·φ_ij with every φ free of θ, and the block structure
//! that says which equations one least-squares estimator must treat together.
//!
//! φ_ij = ∂f_i/∂θ_j and φ_i0 = f_i|θ=0; f_i is linear in θ when every φ_ij is free of θ. A φ_ij
//! that does not mention θ_k is free of it, exactly. One that does is decided numerically (see
//! [`independent_numerically`]), not by ∂φ_ij/∂θ_k simplifying to 0, which fails both ways:
//! the simplifier misses some zeros (tanh written through exp: linear, must be accepted), and a
//! zero it finds can hide a branch (sqrt(θ²)·x = |θ|·x, whose ∂²/∂θ² simplifies to 0 through
//! sqrt(z)² = z: not linear, must be rejected). A parameter that enters two equations couples
//! them: the blocks are the connected components.
//!
//! This module owns the derivation and its scheduled program; it knows nothing about Rust
//! tokens or how the identifier filters the signals.

use crate::expr::{Arena, Id, Node};
use crate::model::{Lowered, Model, ModelError};
use crate::schedule::{self, Program};

/// The regressors of one equation.
#[derive(Clone, Debug)]
pub struct Regressors {
    /// (index into the model's `estimated`, φ_ij) for every parameter that enters f_i, in
    /// declaration order.
    pub terms: Vec<(usize, Id)>,
    /// φ_i0 = f_i with every estimate set to 0: the part the identifier does not weigh.
    pub phi0: Id,
    /// Index into [`Regression::blocks`]; `None` when no estimated parameter enters f_i.
    pub block: Option<usize>,
}

/// Equations coupled by shared parameters: one estimator for all of them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Block {
    /// Equation (state) indices, ascending.
    pub equations: Vec<usize>,
    /// Parameter indices (into the model's `estimated`), ascending.
    pub params: Vec<usize>,
}

/// The regression form of a model.
#[derive(Clone, Debug)]
pub struct Regression {
    /// One entry per equation, in state order.
    pub equations: Vec<Regressors>,
    /// Ordered by their first equation.
    pub blocks: Vec<Block>,
    /// Outputs `phi_{state}_{param}` and `phi_{state}_0` for the equations in a block (the
    /// others need no regressor), in state order, parameters in declaration order. States and
    /// input vary; known constants are parameters. No estimate is read.
    pub program: Program,
    /// The regressors as one dense vector, block by block: for each equation of a block (state
    /// order), `phi0_{state}` then `phi_{state}_{param}` for every parameter of the block
    /// (declaration order), 0 where that parameter does not enter the equation. Each block thus
    /// holds its equations × (1 + its parameters) values, and the layout follows from the
    /// blocks alone. Names are unique.
    pub fields: Vec<Field>,
    /// The distinct signals an identifier filters: every regressor value and every block state
    /// is a constant or ± one of them ([`Regression::sources`], [`Regression::state_signals`]).
    /// Identity is the arena's (hash-consed, so structurally equal expressions are one), up to
    /// sign; the order is that of first use, block by block, equation by equation: x_i, φ0_i,
    /// then the φ_ij in `fields` order.
    pub signals: Vec<Signal>,
    /// Outputs: the signals by name, in [`Regression::signals`] order.
    pub signal_program: Program,
    /// Where each value of `fields` comes from (same order).
    pub sources: Vec<Source>,
    /// For each equation of each block (block order, then the block's equations): the index of
    /// its state x_i in [`Regression::signals`] (the identifier's derivative channel).
    pub state_signals: Vec<usize>,
}

/// One distinct signal behind the regressors ([`Regression::signals`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Signal {
    /// A state's own name, else the name of the first field that carries it (with its sign).
    pub name: String,
    pub id: Id,
    /// It depends on the input: the value at the start of a sample interval differs from the
    /// one the previous sample ended with once the input changes.
    pub uses_input: bool,
}

/// Where a regressor value comes from ([`Regression::sources`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// A constant: a linear filter with unit gain at 0, started at rest, passes it unchanged.
    Constant(f64),
    /// Signal `index`, negated or not (a sign flip is exact, so ±F\[s\] shares one filter).
    Signal { index: usize, negated: bool },
}

/// One value of the dense regressor vector ([`Regression::fields`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// `phi0_{state}` or `phi_{state}_{param}`.
    pub name: String,
    /// Index into [`Regression::blocks`].
    pub block: usize,
    /// Equation (state) index.
    pub equation: usize,
    /// Parameter index (into the model's `estimated`); `None` for φ_i0.
    pub param: Option<usize>,
    /// Index into the program's outputs; `None` when the parameter does not enter the
    /// equation (the value is the constant 0).
    pub output: Option<usize>,
}

/// Derives the regression form of the lowered model `low` (lowered into `ar` from `model`).
pub fn derive(ar: &mut Arena, model: &Model, low: &Lowered) -> Result<Regression, ModelError> {
    let err = |i: usize, message: String| ModelError { file: model.file.clone(), loc: low.eq_locs[i], message };
    let theta = &low.estimated;
    let zero = ar.num(0.0);
    let at_zero: Vec<(Id, Id)> = theta.iter().map(|&t| (t, zero)).collect();
    let mut equations = Vec::new();
    for (i, &f) in low.rhs.iter().enumerate() {
        let mut terms = Vec::new();
        for (j, &tj) in theta.iter().enumerate() {
            let phi = ar.diff(f, tj);
            if ar.is_zero(phi) {
                continue;
            }
            // θ_j itself first: "not linear in wa" is the likelier mistake than a product.
            for k in std::iter::once(j).chain((0..theta.len()).filter(|&k| k != j)) {
                if !ar.depends_on(phi, theta[k]) || independent_numerically(ar, phi, theta[k]) {
                    continue;
                }
                let (state, pj, pk) = (&model.states[i].name, &model.estimated[j].name, &model.estimated[k].name);
                let what = if k == j {
                    format!("the estimated parameter `{pj}`")
                } else {
                    format!("the estimated parameters `{pj}` and `{pk}`")
                };
                return Err(err(
                    i,
                    format!(
                        "equation for `{state}` is not linear in {what} (∂f/∂{pj} depends on `{pk}`): the identifier needs f = φ0 + Σ θ·φ with every φ free of the estimates"
                    ),
                ));
            }
            // φ may still mention an estimate inside a zero the simplifier did not see (the
            // numeric check above accepted it): any value gives the same φ, 0 gives the
            // simplest expression.
            let phi = if theta.iter().any(|&t| ar.depends_on(phi, t)) { ar.substitute(phi, &at_zero) } else { phi };
            // θ_j only inside such a zero: it does not enter f_i.
            if !ar.is_zero(phi) {
                terms.push((j, phi));
            }
        }
        let phi0 = ar.substitute(f, &at_zero);
        if let Some(e) = ar.take_error() {
            return Err(err(
                i,
                format!(
                    "equation for `{}` is undefined with the estimates at 0 ({e}): write it as φ0 + Σ θ·φ",
                    model.states[i].name
                ),
            ));
        }
        equations.push(Regressors { terms, phi0, block: None });
    }
    let mut blocks = blocks_of(&mut equations, theta.len());
    // Within a block, parameters in the canonical symbol order (order of first use in the
    // equations, see `Model::lower`), not the declaration order: a reordered `estimated` line
    // then gives the same regressor layout, the same identifier and the same rounding.
    for b in &mut blocks {
        b.params.sort_by_key(|&j| theta[j]);
    }

    let mut outputs: Vec<(String, Id)> = Vec::new();
    let mut output_eq: Vec<usize> = Vec::new();
    for (i, eq) in equations.iter().enumerate() {
        if eq.block.is_none() {
            continue;
        }
        let state = &model.states[i].name;
        for &(j, phi) in &eq.terms {
            outputs.push((format!("phi_{state}_{}", model.estimated[j].name), phi));
            output_eq.push(i);
        }
        outputs.push((format!("phi_{state}_0"), eq.phi0));
        output_eq.push(i);
    }
    // Declared names may contain `_`: states `a_b`, `a` and parameters `c`, `b_c` would both
    // give `phi_a_b_c`.
    for (k, (name, _)) in outputs.iter().enumerate() {
        if outputs[..k].iter().any(|o| o.0 == *name) {
            return Err(err(
                output_eq[k],
                format!("regressor name `{name}` is given twice: rename a state or an estimated parameter"),
            ));
        }
    }
    let fields = dense_fields(model, &equations, &blocks, &outputs);
    // The dense names add pairs that do not enter: they may collide where the outputs did not.
    for (k, f) in fields.iter().enumerate() {
        if fields[..k].iter().any(|g| g.name == f.name) {
            return Err(err(
                f.equation,
                format!("regressor name `{}` is given twice: rename a state or an estimated parameter", f.name),
            ));
        }
    }
    let varying: Vec<Id> = low.states.iter().chain([&low.input]).copied().collect();
    let program = schedule::schedule_opts(ar, &outputs, &varying, schedule::Options::default());
    let (signals, sources, state_signals) = distinct_signals(ar, model, low, &blocks, &outputs, &fields);
    let sig_outputs: Vec<(String, Id)> = signals.iter().map(|s| (s.name.clone(), s.id)).collect();
    let signal_program = schedule::schedule_owned(ar, sig_outputs, &varying, schedule::Options::default());
    Ok(Regression { equations, blocks, program, fields, signals, signal_program, sources, state_signals })
}

/// The distinct signals of the regression (see [`Regression::signals`]) and where each field
/// and each block state comes from.
fn distinct_signals(
    ar: &mut Arena,
    model: &Model,
    low: &Lowered,
    blocks: &[Block],
    outputs: &[(String, Id)],
    fields: &[Field],
) -> (Vec<Signal>, Vec<Source>, Vec<usize>) {
    let mut signals: Vec<Signal> = Vec::new();
    let state_names: Vec<&str> = model.states.iter().map(|s| s.name.as_str()).collect();
    // (base, negated): a value whose constant coefficient is negative is the negation of the
    // one with the positive coefficient, when negating twice gives it back exactly.
    let mut source = |ar: &mut Arena, id: Id, name: &str| -> Source {
        if let Some(c) = ar.as_const(id) {
            return Source::Constant(c);
        }
        let (coef, _) = ar.split_coef(id);
        let (base, negated) = if coef < 0.0 {
            let n = ar.neg(id);
            if ar.neg(n) == id { (n, true) } else { (id, false) }
        } else {
            (id, false)
        };
        let index = match signals.iter().position(|s| s.id == base) {
            Some(k) => k,
            None => {
                let own = low.states.iter().position(|&x| x == base).map(|i| state_names[i].to_string());
                // A field's name for a signal that is not a state, unless a state has that name.
                let mut name = own.unwrap_or_else(|| name.to_string());
                while signals.iter().any(|s| s.name == name)
                    || (!low.states.contains(&base) && state_names.contains(&name.as_str()))
                {
                    name.push_str("_signal");
                }
                signals.push(Signal { name, id: base, uses_input: ar.depends_on(base, low.input) });
                signals.len() - 1
            }
        };
        Source::Signal { index, negated }
    };
    let mut sources = vec![Source::Constant(0.0); fields.len()];
    let mut state_signals = Vec::new();
    for (b, block) in blocks.iter().enumerate() {
        for &i in &block.equations {
            let Source::Signal { index, .. } = source(ar, low.states[i], state_names[i]) else {
                unreachable!("a state is a symbol")
            };
            state_signals.push(index);
            for (k, f) in fields.iter().enumerate() {
                if f.block != b || f.equation != i {
                    continue;
                }
                let id = match f.output {
                    Some(o) => outputs[o].1,
                    None => continue,
                };
                sources[k] = source(ar, id, &f.name);
            }
        }
    }
    (signals, sources, state_signals)
}

/// The dense layout of [`Regression::fields`]; `outputs` are the program's, by name.
fn dense_fields(model: &Model, equations: &[Regressors], blocks: &[Block], outputs: &[(String, Id)]) -> Vec<Field> {
    let output = |name: &str| outputs.iter().position(|o| o.0 == name);
    let mut fields = Vec::new();
    for (b, block) in blocks.iter().enumerate() {
        for &i in &block.equations {
            let state = &model.states[i].name;
            fields.push(Field {
                name: format!("phi0_{state}"),
                block: b,
                equation: i,
                param: None,
                output: output(&format!("phi_{state}_0")),
            });
            for &j in &block.params {
                let param = &model.estimated[j].name;
                let enters = equations[i].terms.iter().any(|t| t.0 == j);
                fields.push(Field {
                    name: format!("phi_{state}_{param}"),
                    block: b,
                    equation: i,
                    param: Some(j),
                    output: if enters { output(&format!("phi_{state}_{param}")) } else { None },
                });
            }
        }
    }
    fields
}

/// Connected components of equations linked by shared parameters; sets each equation's block.
fn blocks_of(equations: &mut [Regressors], n_params: usize) -> Vec<Block> {
    // Union-find over equations; a parameter links every equation it enters to the first one.
    let mut parent: Vec<usize> = (0..equations.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let mut first_eq: Vec<Option<usize>> = vec![None; n_params];
    for (i, eq) in equations.iter().enumerate() {
        for &(j, _) in &eq.terms {
            match first_eq[j] {
                None => first_eq[j] = Some(i),
                Some(f) => {
                    let (a, b) = (root(&mut parent, f), root(&mut parent, i));
                    // The smaller index stays the root, so blocks order by first equation.
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut blocks: Vec<Block> = Vec::new();
    let mut block_of_root: Vec<Option<usize>> = vec![None; equations.len()];
    for (i, eq) in equations.iter_mut().enumerate() {
        if eq.terms.is_empty() {
            continue;
        }
        let r = root(&mut parent, i);
        let b = *block_of_root[r].get_or_insert_with(|| {
            blocks.push(Block { equations: Vec::new(), params: Vec::new() });
            blocks.len() - 1
        });
        blocks[b].equations.push(i);
        for &(j, _) in &eq.terms {
            if !blocks[b].params.contains(&j) {
                blocks[b].params.push(j);
            }
        }
        eq.block = Some(b);
    }
    for b in &mut blocks {
        b.params.sort_unstable();
    }
    blocks
}

/// Points the numeric check draws; each varies θ_k over `THETA_DRAWS` values.
const POINTS: usize = 8;
const THETA_DRAWS: usize = 6;
/// Draws allowed to find points where φ is defined (a sqrt or ln may be out of its domain).
const TRIES: usize = 200;
/// Rounding allowed, in units of ε times the largest intermediate value of an evaluation.
const NOISE: f64 = 256.0 * f64::EPSILON;

/// The numeric side of the linearity check: is φ, which mentions θ_k, independent of it?
///
/// At `POINTS` random points (every symbol drawn, either sign, magnitudes 0.1…3.2), with θ_k
/// at `THETA_DRAWS` values, two things must hold:
/// - ψ = ∂φ/∂θ_k is 0, or only rounding: |ψ| ≤ `NOISE`·M_ψ, M_ψ the largest intermediate
///   value of ψ's evaluation (a zero the simplifier missed cancels terms of that size, a real
///   dependence does not: 1e-12·θ² is rejected);
/// - φ takes one value: |Δφ| ≤ 1e-12·|φ| + `NOISE`·M_φ. ψ = 0 everywhere φ is smooth is not
///   enough: sqrt(θ²) = |θ| has ψ = 0 but two branches, and θ_k takes both signs.
///
/// Deterministic (a fixed-seed generator). Points where φ or ψ is not finite are skipped; with
/// too few finite points the answer is no (the model is then rejected, never accepted on no
/// evidence). A dependence that hides under those tolerances at every point, or a branch that
/// every draw misses (a kink at |θ| > 3.2), is not seen.
pub fn independent_numerically(ar: &mut Arena, phi: Id, theta_k: Id) -> bool {
    let Node::Sym(k) = ar.node(theta_k) else { return false };
    let psi = ar.diff(phi, theta_k);
    let psi = (!ar.is_zero(psi)).then_some(psi);
    let n = ar.symbols().len();
    let top = psi.map_or(phi, |p| p.max(phi));
    let (sub_phi, sub_psi) = (subtree(ar, phi), psi.map(|p| subtree(ar, p)).unwrap_or_default());
    let mut rng = SplitMix(0x5eed_0f7e_6e55_1000 ^ ((phi.0 as u64) << 20) ^ theta_k.0 as u64);
    let mut good = 0;
    for _ in 0..TRIES {
        let mut vals: Vec<f64> = (0..n).map(|_| rng.signed()).collect();
        let mut base: Option<(f64, f64)> = None;
        let mut defined = true;
        for _ in 0..THETA_DRAWS {
            vals[k as usize] = rng.signed();
            let all = ar.eval_all(top, &vals);
            let largest = |sub: &[usize]| sub.iter().map(|&s| all[s].abs()).fold(0.0, f64::max);
            let (v, m) = (all[phi.index()], largest(&sub_phi));
            let (dv, dm) = psi.map_or((0.0, 0.0), |p| (all[p.index()], largest(&sub_psi)));
            if ![v, m, dv, dm].iter().all(|x| x.is_finite()) {
                defined = false;
                break;
            }
            if dv.abs() > NOISE * dm {
                return false;
            }
            match base {
                None => base = Some((v, m)),
                Some((b, mb)) => {
                    if (v - b).abs() > 1e-12 * v.abs().max(b.abs()) + NOISE * m.max(mb) {
                        return false;
                    }
                }
            }
        }
        // The other estimates take new values at every point: a dependence on θ_k that shows
        // only for some of their values is still seen.
        if defined {
            good += 1;
            if good == POINTS {
                return true;
            }
        }
    }
    false
}

/// Indices of the nodes below (and including) `id`.
fn subtree(ar: &Arena, id: Id) -> Vec<usize> {
    let mut seen = vec![false; id.index() + 1];
    let mut stack = vec![id];
    let mut out = Vec::new();
    while let Some(x) = stack.pop() {
        if std::mem::replace(&mut seen[x.index()], true) {
            continue;
        }
        out.push(x.index());
        match ar.node(x) {
            Node::Sum(xs) | Node::Prod(xs) => stack.extend(xs.iter().copied()),
            Node::Pow(b, _) => stack.push(b),
            Node::Call(_, z) => stack.push(z),
            Node::Const(_) | Node::Sym(_) => {}
        }
    }
    out
}

/// splitmix64: a small fixed-seed generator, so the check needs no dependency and repeats.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// ±10^U(−1, 0.5): magnitudes 0.1…3.2, either sign.
    fn signed(&mut self) -> f64 {
        let m = 10f64.powf(-1.0 + 1.5 * self.unit());
        if self.next() & 1 == 0 { m } else { -m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::Func;

    fn ehs_src() -> String {
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../controller/models/ehs.model")).unwrap()
    }

    fn lower(label: &str, src: &str) -> (Arena, Model, Lowered) {
        let model = Model::parse(label, src).unwrap_or_else(|e| panic!("{e}"));
        let mut ar = Arena::new();
        let low = model.lower(&mut ar).unwrap_or_else(|e| panic!("{e}"));
        (ar, model, low)
    }

    fn regression_of(label: &str, src: &str) -> Result<(Arena, Lowered, Regression), ModelError> {
        let (mut ar, model, low) = lower(label, src);
        derive(&mut ar, &model, &low).map(|r| (ar, low, r))
    }

    #[test]
    fn paper_model_regressors_and_blocks() {
        let (mut ar, low, r) = regression_of("ehs.model", &ehs_src()).unwrap_or_else(|e| panic!("{e}"));
        let [_, x2, x3, x4] = low.states[..] else { panic!() };
        let [ps, a] = [low.known[2], low.known[3]];
        // g = sqrt(Ps − x3·tanh(a·x4/2)), built as the model file writes it.
        let ax = ar.mul(&[a, x4]);
        let two = ar.num(2.0);
        let half_ax = ar.div(ax, two);
        let t = ar.call(Func::Tanh, half_ax);
        let x3t = ar.mul(&[x3, t]);
        let inner = ar.sub(ps, x3t);
        let g = ar.call(Func::Sqrt, inner);
        let (zero, m1) = (ar.num(0.0), ar.num(-1.0));
        let (nx2, nx3, x4g) = (ar.neg(x2), ar.neg(x3), ar.mul(&[x4, g]));

        let eq = &r.equations;
        assert!(eq[0].terms.is_empty() && eq[0].block.is_none());
        assert_eq!(eq[0].phi0, x2);
        assert_eq!(eq[1].terms, vec![(0, x3), (1, nx2), (2, m1)]);
        assert_eq!(eq[1].phi0, zero);
        assert_eq!(eq[2].terms, vec![(3, x4g), (4, nx3), (5, nx2)]);
        assert_eq!(eq[2].phi0, zero);
        assert!(eq[3].terms.is_empty() && eq[3].block.is_none());
        assert_eq!(eq[3].phi0, low.rhs[3]);
        assert_eq!(
            r.blocks,
            vec![
                Block { equations: vec![1], params: vec![0, 1, 2] },
                Block { equations: vec![2], params: vec![3, 4, 5] }
            ]
        );
        assert_eq!((eq[1].block, eq[2].block), (Some(0), Some(1)));
        let names: Vec<&str> = r.program.outputs.iter().map(|o| o.0.as_str()).collect();
        assert_eq!(
            names,
            ["phi_x2_wa", "phi_x2_wb", "phi_x2_wc", "phi_x2_0", "phi_x3_pa", "phi_x3_pb", "phi_x3_pc", "phi_x3_0"]
        );
    }

    /// 8 regressor values and 2 block states, three distinct signals: x2 (also −φ_x2_wb and
    /// −φ_x3_pc), x3 (φ_x2_wa, −φ_x3_pb), x4·g; 0 and −1 are constants.
    #[test]
    fn paper_model_signals_are_distinct_up_to_sign() {
        let (mut ar, low, r) = regression_of("ehs.model", &ehs_src()).unwrap();
        let names: Vec<&str> = r.signals.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["x2", "x3", "phi_x3_pa"]);
        assert_eq!((r.signals[0].id, r.signals[1].id), (low.states[1], low.states[2]));
        assert!(r.signals.iter().all(|s| !s.uses_input));
        let phi_pa = r.equations[2].terms[0].1;
        assert_eq!(r.signals[2].id, phi_pa);
        let s = |index, negated| Source::Signal { index, negated };
        let c = Source::Constant;
        assert_eq!(r.sources, [c(0.0), s(1, false), s(0, true), c(-1.0), c(0.0), s(2, false), s(1, true), s(0, true)]);
        assert_eq!(r.state_signals, [0, 1]);
        assert_eq!(r.signal_program.outputs.len(), 3);
        // −x2 is one node: the negation of x2, and x2 the negation of it.
        let nx2 = ar.neg(low.states[1]);
        assert_eq!(ar.neg(nx2), low.states[1]);
    }

    /// A φ0 holding the input is a signal that depends on it; a state named like a field keeps
    /// the names apart.
    #[test]
    fn input_dependence_and_names_of_signals() {
        let src = "states x, phi0_x;\ninput u;\nestimated c;\nknown;\ngains g1, g2;\n\
                   dot x = phi0_x + x * x + c * sin(x);\ndot phi0_x = c * x + u;\n";
        let (_, _, r) = regression_of("names.model", src).unwrap_or_else(|e| panic!("{e}"));
        let sig: Vec<(&str, bool)> = r.signals.iter().map(|s| (s.name.as_str(), s.uses_input)).collect();
        assert_eq!(sig, [("x", false), ("phi0_x_signal", false), ("phi_x_c", false), ("phi0_x", false), ("phi0_phi0_x", true)]);
        assert_eq!(r.state_signals, [0, 3]);
    }

    #[test]
    fn coupled_blocks_are_connected_components() {
        let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/coupled_blocks.model"))
            .unwrap();
        let (_, _, r) = regression_of("coupled_blocks.model", &src).unwrap_or_else(|e| panic!("{e}"));
        // p: x1, x2; q: x2, x4; s: x3.
        assert_eq!(
            r.blocks,
            vec![Block { equations: vec![0, 1, 3], params: vec![0, 1] }, Block { equations: vec![2], params: vec![2] }]
        );
        let blocks: Vec<Option<usize>> = r.equations.iter().map(|e| e.block).collect();
        assert_eq!(blocks, [Some(0), Some(0), Some(1), Some(0)]);
        let params: Vec<Vec<usize>> = r.equations.iter().map(|e| e.terms.iter().map(|t| t.0).collect()).collect();
        assert_eq!(params, [vec![0], vec![0, 1], vec![2], vec![1]]);
    }

    /// The dense layout: block by block, φ0 first, every parameter of the block for every one
    /// of its equations (0, no output, where the parameter does not enter).
    #[test]
    fn dense_fields_follow_the_blocks() {
        let names = |r: &Regression| -> Vec<(String, usize, bool)> {
            r.fields.iter().map(|f| (f.name.clone(), f.block, f.output.is_some())).collect()
        };
        let own = |v: &[(&str, usize, bool)]| -> Vec<(String, usize, bool)> {
            v.iter().map(|&(n, b, o)| (n.to_string(), b, o)).collect()
        };
        let (_, _, r) = regression_of("ehs.model", &ehs_src()).unwrap();
        assert_eq!(
            names(&r),
            own(&[
                ("phi0_x2", 0, true),
                ("phi_x2_wa", 0, true),
                ("phi_x2_wb", 0, true),
                ("phi_x2_wc", 0, true),
                ("phi0_x3", 1, true),
                ("phi_x3_pa", 1, true),
                ("phi_x3_pb", 1, true),
                ("phi_x3_pc", 1, true),
            ])
        );
        for f in &r.fields {
            let want = match f.param {
                Some(j) => {
                    format!("phi_{}_{}", ["x1", "x2", "x3", "x4"][f.equation], ["wa", "wb", "wc", "pa", "pb", "pc"][j])
                }
                None => format!("phi_{}_0", ["x1", "x2", "x3", "x4"][f.equation]),
            };
            assert_eq!(r.program.outputs[f.output.unwrap()].0, want);
        }
        let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/coupled_blocks.model"))
            .unwrap();
        let (_, _, r) = regression_of("coupled_blocks.model", &src).unwrap();
        // Block {x1, x2, x4; p, q} before {x3; s}; p does not enter ẋ4, q not ẋ1.
        assert_eq!(
            names(&r),
            own(&[
                ("phi0_x1", 0, true),
                ("phi_x1_p", 0, true),
                ("phi_x1_q", 0, false),
                ("phi0_x2", 0, true),
                ("phi_x2_p", 0, true),
                ("phi_x2_q", 0, true),
                ("phi0_x4", 0, true),
                ("phi_x4_p", 0, false),
                ("phi_x4_q", 0, true),
                ("phi0_x3", 1, true),
                ("phi_x3_s", 1, true),
            ])
        );
    }

    /// A name only the dense layout forms (a parameter that does not enter that equation) is
    /// checked as well: `phi_a_b_c` from (a_b, c), where c enters, and (a, b_c), where b_c does
    /// not.
    #[test]
    fn colliding_dense_names_are_rejected() {
        let src = "states a_b, a;\ninput u;\nestimated c, b_c;\nknown;\ngains g1, g2;\n\
                   dot a_b = a + c * a_b + b_c * a_b;\ndot a = c * a + u;\n";
        let Err(err) = regression_of("names.model", src) else { panic!("accepted") };
        assert_eq!(
            err.to_string(),
            "names.model:7:5: regressor name `phi_a_b_c` is given twice: rename a state or an estimated parameter"
        );
    }

    /// Both ways the symbolic zero test would be wrong: ∂φ/∂wa of sqrt(wa²)·x3 simplifies to
    /// 0, ∂φ_wa/∂wb of the tanh-by-exp identity does not.
    #[test]
    fn symbolic_zero_tests_are_not_decisive() {
        let src = ehs_src().replacen("wa * x3", "sqrt(wa * wa) * x3", 1);
        let (mut ar, _, low) = lower("abs", &src);
        let phi = ar.diff(low.rhs[1], low.estimated[0]);
        let psi = ar.diff(phi, low.estimated[0]);
        assert!(ar.is_zero(psi) && ar.depends_on(phi, low.estimated[0]));
        assert!(!independent_numerically(&mut ar, phi, low.estimated[0]));
    }

    /// 1-based line of the first line containing `needle`.
    fn line_of(src: &str, needle: &str) -> usize {
        src.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn nonlinear_in_an_estimate_is_rejected_at_its_equation() {
        let tail = "the identifier needs f = φ0 + Σ θ·φ with every φ free of the estimates";
        let cases = [
            (
                "wa * x3",
                "wa * wa * x3",
                "dot x2",
                "`x2` is not linear in the estimated parameter `wa` (∂f/∂wa depends on `wa`)",
            ),
            (
                "wb * x2",
                "exp(wb * x2)",
                "dot x2",
                "`x2` is not linear in the estimated parameter `wb` (∂f/∂wb depends on `wb`)",
            ),
            (
                "wa * x3",
                "x3 / wa",
                "dot x2",
                "`x2` is not linear in the estimated parameter `wa` (∂f/∂wa depends on `wa`)",
            ),
            (
                "pa * x4",
                "pa * pb * x4",
                "dot x3",
                "`x3` is not linear in the estimated parameters `pa` and `pb` (∂f/∂pa depends on `pb`)",
            ),
            // A real dependence, however small, is not rounding.
            (
                "wa * x3",
                "(wa + 1e-12 * wa * wa) * x3",
                "dot x2",
                "`x2` is not linear in the estimated parameter `wa` (∂f/∂wa depends on `wa`)",
            ),
            // |wa|: its derivative sign(wa) is locally constant, so only a check that draws
            // both signs of wa sees it (the symbolic test cannot decide, the numeric one must).
            (
                "wa * x3",
                "sqrt(wa * wa) * x3",
                "dot x2",
                "`x2` is not linear in the estimated parameter `wa` (∂f/∂wa depends on `wa`)",
            ),
        ];
        for (from, to, eq, what) in cases {
            let src = ehs_src();
            assert!(src.contains(from));
            let bad = src.replacen(from, to, 1);
            let label = format!("ehs.model with {to}");
            let Err(err) = regression_of(&label, &bad) else { panic!("{label}: accepted") };
            let line = line_of(&bad, eq);
            assert_eq!(err.to_string(), format!("{label}:{line}:5: equation for {what}: {tail}"));
        }
    }

    /// tanh(wb) − (1 − e^(−2wb))/(1 + e^(−2wb)) is 0, which the simplifier does not see: the
    /// numeric backstop accepts the model, and the regressors come out free of the estimates.
    #[test]
    fn a_zero_the_simplifier_misses_is_accepted_numerically() {
        let src = ehs_src().replacen(
            "wa * x3",
            "wa * x3 * (tanh(wb) - (1.0 - exp(-2.0 * wb)) / (1.0 + exp(-2.0 * wb)) + 1.0)",
            1,
        );
        let (mut ar, low, r) = regression_of("ehs.model, tanh by exp", &src).unwrap_or_else(|e| panic!("{e}"));
        let (x2, x3) = (low.states[1], low.states[2]);
        let (nx2, m1, zero) = (ar.neg(x2), ar.num(-1.0), ar.num(0.0));
        // The symbolic second derivative is not 0 (else this test would not test the backstop).
        let phi_wa = ar.diff(low.rhs[1], low.estimated[0]);
        let psi = ar.diff(phi_wa, low.estimated[1]);
        assert!(!ar.is_zero(psi));
        assert_eq!(r.equations[1].terms, vec![(0, x3), (1, nx2), (2, m1)]);
        assert_eq!(r.equations[1].phi0, zero);
    }

    /// pa enters ẋ2 only multiplied by that zero: not a regressor of ẋ2, and no coupling of the
    /// two blocks.
    #[test]
    fn an_estimate_only_inside_a_zero_does_not_enter() {
        let src = ehs_src().replacen(
            "wa * x3",
            "wa * x3 + pa * x2 * (tanh(wb) - (1.0 - exp(-2.0 * wb)) / (1.0 + exp(-2.0 * wb)))",
            1,
        );
        let (_, _, r) = regression_of("ehs.model, a zero", &src).unwrap_or_else(|e| panic!("{e}"));
        let params: Vec<usize> = r.equations[1].terms.iter().map(|t| t.0).collect();
        assert_eq!(params, [0, 1, 2]);
        assert_eq!(r.blocks.len(), 2);
    }

    #[test]
    fn colliding_regressor_names_are_rejected() {
        let src = "states a_b, a;\ninput u;\nestimated c, b_c;\nknown;\ngains g1, g2;\n\
                   dot a_b = a + c * a_b;\ndot a = b_c * a + u;\n";
        let Err(err) = regression_of("names.model", src) else { panic!("accepted") };
        assert_eq!(
            err.to_string(),
            "names.model:7:5: regressor name `phi_a_b_c` is given twice: rename a state or an estimated parameter"
        );
    }

    #[test]
    fn the_program_reads_no_estimate() {
        let (ar, low, r) = regression_of("ehs.model", &ehs_src()).unwrap();
        let est: Vec<u32> = low
            .estimated
            .iter()
            .map(|&t| match ar.node(t) {
                Node::Sym(k) => k,
                _ => unreachable!(),
            })
            .collect();
        for i in &r.program.instrs {
            for o in crate::schedule::operands(&i.op) {
                assert!(!matches!(o, crate::schedule::Operand::Sym(k) if est.contains(&k)), "{i:?}");
            }
        }
    }
}
