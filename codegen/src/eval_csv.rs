//! `codegen eval`'s row loop: the model's symbols read by name through `rowcsv`, the law
//! evaluated by the interpreter into one reused buffer (only the nodes the outputs need: 116 of
//! the paper model's 184), the outputs written in shortest round-trip form. A module of the binary, not of the library (whose files others own); the
//! root package's bench includes this file by path to time it.

use codegen::{Derived, Guard, Id};

/// |D| at or below `D_MIN_RATIO·|∂f_n/∂u|` is singular: the value of `controller::law::D_MIN_RATIO`
/// (codegen cannot depend on the controller, which it generates; `tests/eval_csv.rs` in the root
/// package checks the two agree).
pub const D_MIN_RATIO: f64 = 1e-3;

/// A row's status, the checked API's (`controller::law::LawStatus`) in the same order of
/// precedence: the first that applies.
pub const STATUSES: [&str; 5] = ["ok", "non-finite-input", "sqrt-domain", "singular-D", "non-finite-output"];

/// What the rows were: counts by [`STATUSES`] index and the first row (1-based) that is not ok.
pub type Summary = rowcsv::StatusSummary<5>;

/// `3 of 10 rows not ok (sqrt-domain 2, non-finite-output 1), first at row 4`
pub fn describe(s: &Summary) -> String {
    s.describe(&STATUSES)
}
use std::io::{Read, Write};

/// Why an evaluation stopped.
#[derive(Debug)]
pub enum EvalError {
    /// The input (header, a row, a cell): the message names the row and column.
    Read(rowcsv::ReadError),
    /// Writing the output.
    Write(std::io::Error),
}

/// An input whose header has been read and matched to the law's symbols.
pub struct EvalCsv<'d, R: Read> {
    d: &'d Derived,
    rd: rowcsv::RowReader<R>,
    /// Symbol index of each column read (the model's input symbol is solved for, not read).
    slots: Vec<usize>,
    outputs: Vec<(String, Id)>,
}

impl<'d, R: Read> EvalCsv<'d, R> {
    /// Reads the header of `input`: every symbol of the law but the input is a required column.
    pub fn new(d: &'d Derived, input: R) -> Result<Self, rowcsv::ReadError> {
        let symbols = d.arena.symbols();
        let slots: Vec<usize> = (0..symbols.len()).filter(|&k| symbols[k] != d.model.input.name).collect();
        let names: Vec<&str> = slots.iter().map(|&k| symbols[k].as_str()).collect();
        let rd = rowcsv::RowReader::new(input, &names)?;
        Ok(EvalCsv { d, rd, slots, outputs: codegen::csv_outputs(&d.law) })
    }

    /// Writes the header (`alpha1.., e1.., u, D, status`, as `ehs law`) and one row per input row (parsed and
    /// evaluated on every core, written in input order), the status the checked API would give
    /// it (see [`STATUSES`]); returns the count of each.
    pub fn run(self, output: impl Write) -> Result<Summary, EvalError> {
        let mut out = rowcsv::RowWriter::new(output);
        let mut names: Vec<&str> = self.outputs.iter().map(|o| o.0.as_str()).collect();
        names.push("status");
        out.header(&names).map_err(EvalError::Write)?;
        let mut roots: Vec<Id> = self.outputs.iter().map(|o| o.1).collect();
        roots.push(self.d.law.d0);
        roots.extend(self.d.domain.iter().map(|g| g.arg()));
        let tape = Tape::new(&self.d.arena, &self.d.arena.reachable(&roots));
        let rows = Rows {
            domain: self.d.domain.iter().map(|g| (*g, tape.slot(g.arg()))).collect(),
            law_d: tape.slot(self.d.law.d),
            law_d0: tape.slot(self.d.law.d0),
            outputs: self.outputs.iter().map(|o| tape.slot(o.1)).collect(),
            symbols: self.d.arena.symbols().len(),
            slots: &self.slots,
            tape,
        };
        let (_, summary) = self.rd.map_rows(&rows, &mut out, &rowcsv::Parallel::default()).map_err(|e| match e {
            rowcsv::Stop::Read(e) => EvalError::Read(e),
            rowcsv::Stop::Write(e) => EvalError::Write(e),
        })?;
        out.finish().map_err(EvalError::Write)?;
        Ok(summary)
    }
}

/// The interpreter on each row: the [`rowcsv::RowMap`] of [`EvalCsv::run`].
struct Rows<'a> {
    /// The nodes the outputs, `D`'s scale and the domain guards need, children first.
    tape: Tape,
    /// Each domain condition and the tape slot of its argument.
    domain: Vec<(Guard, usize)>,
    /// Tape slots of `D` and of its scale `∂f_n/∂u`.
    law_d: usize,
    law_d0: usize,
    /// Tape slot of each output.
    outputs: Vec<usize>,
    symbols: usize,
    /// Symbol index of each column read.
    slots: &'a [usize],
}

/// A thread's buffers: symbol values, node values, the output line.
struct Scratch {
    vals: Vec<f64>,
    nodes: Vec<f64>,
    line: Vec<f64>,
}

impl rowcsv::RowMap for Rows<'_> {
    type Scratch = Scratch;
    /// Rows, counts and first bad row (1-based) of a run of rows.
    type Tally = Summary;
    fn scratch(&self) -> Scratch {
        Scratch {
            vals: vec![0.0; self.symbols],
            nodes: vec![0.0; self.tape.steps.len()],
            line: vec![0.0; self.outputs.len()],
        }
    }
    fn row(&self, s: &mut Scratch, summary: &mut Summary, _: usize, cells: &[f64], line: &mut rowcsv::Line<'_>) {
        for (&k, &c) in self.slots.iter().zip(cells) {
            s.vals[k] = c;
        }
        self.tape.run(&s.vals, &mut s.nodes);
        for (l, &o) in s.line.iter_mut().zip(&self.outputs) {
            *l = s.nodes[o];
        }
        let status = if !cells.iter().all(|c| c.is_finite()) {
            1
        } else if !self.domain.iter().all(|(g, at)| g.holds(s.nodes[*at])) {
            2
        } else if s.nodes[self.law_d].is_finite()
            && s.nodes[self.law_d0].is_finite()
            && s.nodes[self.law_d].abs().partial_cmp(&(D_MIN_RATIO * s.nodes[self.law_d0].abs()))
                != Some(std::cmp::Ordering::Greater)
        {
            // As `controller::law::evaluate`: an infinite or NaN D is a non-finite output.
            3
        } else if !s.line.iter().all(|v| v.is_finite()) {
            4
        } else {
            0
        };
        summary.record(status);
        line.write(&s.line, &[STATUSES[status]]);
    }
    fn merge(&self, into: &mut Summary, later: Summary, offset: usize) {
        into.merge(later, offset);
    }
}

/// `Arena::eval_into` over a fixed set of nodes, compiled: one step per node, children first, in
/// dense slots (step i writes slot i), so a row reads no `Node` and no boxed child list. Each
/// step computes exactly what `eval_into` computes for its node, so values are bit-identical
/// (test below): `Iterator::sum` folds from −0.0 and `product` from 1.0, and −0.0 + x = x and
/// 1.0·x = x for every x, so starting the fold at the first child changes no bit.
struct Tape {
    steps: Vec<Step>,
    /// Children of the sums and products, as slots.
    args: Vec<u32>,
    /// Node index → slot (`u32::MAX`: not on the tape).
    slot: Vec<u32>,
}

#[derive(Clone, Copy)]
enum Step {
    Const(f64),
    Sym(u32),
    /// Two children (most sums and products of a law).
    Add(u32, u32),
    Mul(u32, u32),
    /// Children `args[a..b]`, at least three.
    Sum(u32, u32),
    Prod(u32, u32),
    Pow(u32, i32),
    Call(fn(f64) -> f64, u32),
}

impl Tape {
    /// The tape of `order` (children before parents, as `Arena::reachable` gives).
    fn new(ar: &codegen::Arena, order: &[Id]) -> Tape {
        let mut t = Tape { steps: Vec::with_capacity(order.len()), args: Vec::new(), slot: vec![u32::MAX; ar.len()] };
        for &id in order {
            let step = match ar.node(id) {
                codegen::expr::Node::Const(b) => Step::Const(f64::from_bits(b)),
                codegen::expr::Node::Sym(k) => Step::Sym(k),
                codegen::expr::Node::Sum(ts) if ts.len() == 2 => {
                    Step::Add(t.slot[ts[0].index()], t.slot[ts[1].index()])
                }
                codegen::expr::Node::Prod(ts) if ts.len() == 2 => {
                    Step::Mul(t.slot[ts[0].index()], t.slot[ts[1].index()])
                }
                codegen::expr::Node::Sum(ts) | codegen::expr::Node::Prod(ts) if ts.is_empty() => {
                    Step::Const(if matches!(ar.node(id), codegen::expr::Node::Sum(_)) { -0.0 } else { 1.0 })
                }
                codegen::expr::Node::Sum(ts) | codegen::expr::Node::Prod(ts) => {
                    let a = t.args.len() as u32;
                    t.args.extend(ts.iter().map(|c| t.slot[c.index()]));
                    let b = t.args.len() as u32;
                    if matches!(ar.node(id), codegen::expr::Node::Sum(_)) { Step::Sum(a, b) } else { Step::Prod(a, b) }
                }
                codegen::expr::Node::Pow(b, k) => Step::Pow(t.slot[b.index()], k),
                codegen::expr::Node::Call(f, z) => Step::Call(f.table().eval, t.slot[z.index()]),
            };
            t.slot[id.index()] = t.steps.len() as u32;
            t.steps.push(step);
        }
        t
    }

    /// The slot of node `id`, which must be on the tape.
    fn slot(&self, id: Id) -> usize {
        self.slot[id.index()] as usize
    }

    /// Every step in order: `v[i]` is the value of step i (`v.len() == steps.len()`).
    #[inline]
    fn run(&self, symbols: &[f64], v: &mut [f64]) {
        for (i, step) in self.steps.iter().enumerate() {
            let x = match *step {
                Step::Const(c) => c,
                Step::Sym(k) => symbols.get(k as usize).copied().unwrap_or(f64::NAN),
                Step::Add(a, b) => v[a as usize] + v[b as usize],
                Step::Mul(a, b) => v[a as usize] * v[b as usize],
                Step::Sum(a, b) => {
                    let ts = &self.args[a as usize..b as usize];
                    ts[1..].iter().fold(v[ts[0] as usize], |acc, &j| acc + v[j as usize])
                }
                Step::Prod(a, b) => {
                    let ts = &self.args[a as usize..b as usize];
                    ts[1..].iter().fold(v[ts[0] as usize], |acc, &j| acc * v[j as usize])
                }
                Step::Pow(j, k) => v[j as usize].powi(k),
                Step::Call(f, j) => f(v[j as usize]),
            };
            v[i] = x;
        }
    }
}

#[cfg(test)]
mod tests {
    #[allow(unused_imports)] // a bench includes this file; its `#[test]`s are not compiled there
    use super::*;

    /// The tape gives `eval_into`'s bits on every node of every bundled law it evaluates.
    #[test]
    fn the_tape_is_eval_into() {
        // This file is also compiled into the root package's tests (by path): find the models
        // from either manifest directory.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = [root.join("../controller/models"), root.join("controller/models")]
            .into_iter()
            .find(|d| d.is_dir())
            .expect("controller/models beside the crate");
        let models = std::fs::read_dir(dir).unwrap();
        let mut checked = 0;
        for entry in models {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "model") {
                continue;
            }
            let src = std::fs::read_to_string(&path).unwrap();
            let Ok(d) = Derived::from_source(&path.display().to_string(), &src) else { continue };
            let mut roots: Vec<Id> = codegen::law_outputs(&d.law).iter().map(|o| o.1).collect();
            roots.push(d.law.d0);
            roots.extend(d.domain.iter().map(|g| g.arg()));
            let order = d.arena.reachable(&roots);
            let tape = Tape::new(&d.arena, &order);
            let mut seed = 5u64;
            for _ in 0..200 {
                let syms: Vec<f64> = (0..d.arena.symbols().len())
                    .map(|_| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.3) * 40.0
                    })
                    .collect();
                let mut want = vec![0.0; d.arena.len()];
                d.arena.eval_into(&order, &syms, &mut want);
                let mut got = vec![0.0; tape.steps.len()];
                tape.run(&syms, &mut got);
                for &id in &order {
                    let (w, g) = (want[id.index()], got[tape.slot(id)]);
                    assert!(w.to_bits() == g.to_bits() || (w.is_nan() && g.is_nan()), "{}: {w} vs {g}", path.display());
                }
            }
            checked += 1;
        }
        assert!(checked >= 2, "bundled models evaluated: {checked}");
    }
}
