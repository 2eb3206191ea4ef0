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
#[derive(Debug, Default)]
pub struct Summary {
    pub rows: usize,
    pub counts: [usize; 5],
    pub first_bad: Option<usize>,
}

impl Summary {
    /// Rows that are not `ok`.
    pub fn failed(&self) -> usize {
        self.rows - self.counts[0]
    }

    /// `3 of 10 rows not ok (sqrt-domain 2, non-finite-output 1), first at row 4`
    pub fn describe(&self) -> String {
        let parts: Vec<String> =
            (1..5).filter(|&k| self.counts[k] > 0).map(|k| format!("{} {}", STATUSES[k], self.counts[k])).collect();
        format!(
            "{} of {} rows not ok ({}), first at row {}",
            self.failed(),
            self.rows,
            parts.join(", "),
            self.first_bad.unwrap_or(0)
        )
    }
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
        Ok(EvalCsv { d, rd, slots, outputs: codegen::law_outputs(&d.law) })
    }

    /// Writes the header (`alpha1.., e1.., d, u, status`) and one row per input row (parsed and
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
        let rows = Rows {
            arena: &self.d.arena,
            domain: &self.d.domain,
            law_d: self.d.law.d,
            law_d0: self.d.law.d0,
            order: self.d.arena.reachable(&roots),
            slots: &self.slots,
            outputs: self.outputs.iter().map(|o| o.1).collect(),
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
    /// The law's expressions (the rest of [`Derived`] holds syntax trees, which are not `Sync`).
    arena: &'a codegen::Arena,
    domain: &'a [Guard],
    /// `D` and its scale `∂f_n/∂u`.
    law_d: Id,
    law_d0: Id,
    /// The nodes the outputs, `D`'s scale and the domain guards need, children first.
    order: Vec<Id>,
    slots: &'a [usize],
    outputs: Vec<Id>,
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
            vals: vec![0.0; self.arena.symbols().len()],
            nodes: vec![0.0; self.arena.len()],
            line: vec![0.0; self.outputs.len()],
        }
    }
    fn row(&self, s: &mut Scratch, summary: &mut Summary, _: usize, cells: &[f64], line: &mut rowcsv::Line<'_>) {
        for (&k, &c) in self.slots.iter().zip(cells) {
            s.vals[k] = c;
        }
        self.arena.eval_into(&self.order, &s.vals, &mut s.nodes);
        for (l, o) in s.line.iter_mut().zip(&self.outputs) {
            *l = s.nodes[o.index()];
        }
        let status = if !cells.iter().all(|c| c.is_finite()) {
            1
        } else if !self.domain.iter().all(|g| g.holds(s.nodes[g.arg().index()])) {
            2
        } else if s.nodes[self.law_d.index()].abs().partial_cmp(&(D_MIN_RATIO * s.nodes[self.law_d0.index()].abs()))
            != Some(std::cmp::Ordering::Greater)
        {
            3
        } else if !s.line.iter().all(|v| v.is_finite()) {
            4
        } else {
            0
        };
        summary.rows += 1;
        summary.counts[status] += 1;
        if status != 0 && summary.first_bad.is_none() {
            summary.first_bad = Some(summary.rows);
        }
        line.write(&s.line, &[STATUSES[status]]);
    }
    fn merge(&self, into: &mut Summary, later: Summary, offset: usize) {
        into.rows += later.rows;
        for (a, b) in into.counts.iter_mut().zip(later.counts) {
            *a += b;
        }
        if into.first_bad.is_none() {
            into.first_bad = later.first_bad.map(|r| r + offset);
        }
    }
}
