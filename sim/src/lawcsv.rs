//! `ehs law`: evaluates the compiled generated law row by row from a CSV of named columns.
//!
//! Input columns (any order, extra columns ignored, none twice) are the model's names from its
//! generated interface ([`input_columns`]: states, estimates, known constants, gains, r0..rn; for
//! the paper model `x1..x4, wa, wb, wc, pa, pb, pc, ra, rb, Ps, a, rho1..rho4, r0..r4`). Output
//! ([`output_columns`]): `alpha1.., e1.., u, D, status`, one row per input row, numbers in
//! shortest round-trip form (they parse back to the exact f64); raw values are printed even when
//! `status` is not `ok`. Reading and writing are `rowcsv`'s (shared with `codegen eval`).

use controller::{LawStatus, Model, Vector};
use std::fmt;
use std::io::{Read, Write};

/// Input column names for model `M`, in the order they fill the law's arguments: its states,
/// estimated parameters, known constants, gains and r0..rn.
pub fn input_columns<M: Model>() -> Vec<&'static str> {
    let mut c: Vec<&'static str> = Vec::new();
    c.extend(M::State::NAMES);
    c.extend(M::Params::NAMES);
    c.extend(M::Known::NAMES);
    c.extend(M::Gains::NAMES);
    c.extend(M::Reference::NAMES);
    c
}

/// Output column names for model `M`: alpha1.., e1.., u, D, status.
pub fn output_columns<M: Model>() -> Vec<&'static str> {
    let mut c: Vec<&'static str> = M::Output::NAMES.to_vec();
    c.push("status");
    c
}

/// The one place that turns a row (in [`input_columns`] order) into the law's typed arguments,
/// by the generated structs' own field order.
fn evaluate_row<M: Model>(v: &[f64]) -> (M::Output, LawStatus) {
    let at = |off: usize, i: usize| v.get(off + i).copied().unwrap_or(f64::NAN);
    let x = M::State::from_fn(|i| at(0, i));
    let mut off = M::State::N;
    let th = M::Params::from_fn(|i| at(off, i));
    off += M::Params::N;
    let k = M::Known::from_fn(|i| at(off, i));
    off += M::Known::N;
    let g = M::Gains::from_fn(|i| at(off, i));
    off += M::Gains::N;
    let r = M::Reference::from_fn(|i| at(off, i));
    let ev = controller::evaluate::<M>(&x, &th, &k, &g, &r);
    (ev.out, ev.status)
}

/// Why a law CSV could not be processed.
#[derive(Debug)]
pub enum LawCsvError {
    /// A required column is absent from the header.
    MissingColumn(&'static str),
    /// A required column appears twice in the header (1-based field positions).
    DuplicateColumn {
        column: &'static str,
        fields: (usize, usize),
    },
    /// A cell is not a number (row is 1-based, counting data rows).
    BadNumber {
        row: usize,
        column: &'static str,
        text: String,
    },
    /// The CSV itself is malformed (e.g. a row with too few fields).
    Csv(String),
    /// Writing the output failed (the caller names the output).
    Io(String),
    /// The reader closed the output (`ehs law … | head`): not a failure of the input.
    Closed,
}

impl fmt::Display for LawCsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LawCsvError::MissingColumn(c) => write!(f, "missing column `{c}`"),
            LawCsvError::DuplicateColumn { column, fields } => {
                write!(f, "column `{column}` appears twice in the header (fields {} and {})", fields.0, fields.1)
            }
            LawCsvError::BadNumber { row, column, text } => {
                write!(f, "row {row}, column `{column}`: `{text}` is not a number")
            }
            LawCsvError::Csv(e) => write!(f, "malformed CSV: {e}"),
            LawCsvError::Io(e) => write!(f, "{e}"),
            LawCsvError::Closed => write!(f, "output closed by its reader"),
        }
    }
}

impl std::error::Error for LawCsvError {}

impl LawCsvError {
    /// `rowcsv`'s error, its column index resolved against `cols`.
    fn from_read(e: rowcsv::ReadError, cols: &[&'static str]) -> Self {
        use rowcsv::ReadError as R;
        let name = |i: usize| cols.get(i).copied().unwrap_or("?");
        match e {
            R::Header(e) => LawCsvError::Csv(e),
            R::MissingColumn { column, .. } => LawCsvError::MissingColumn(name(column)),
            R::DuplicateColumn { column, fields, .. } => {
                LawCsvError::DuplicateColumn { column: name(column), fields: (fields.0 + 1, fields.1 + 1) }
            }
            R::Record { row, message } => LawCsvError::Csv(format!("row {row}: {message}")),
            R::BadNumber { row, column, text, .. } => LawCsvError::BadNumber { row, column: name(column), text },
        }
    }
}

/// The statuses in the checked API's order of precedence (the index of [`Summary::counts`]).
pub const STATUSES: [LawStatus; 5] = [
    LawStatus::Ok,
    LawStatus::NonFiniteInput,
    LawStatus::SqrtDomain,
    LawStatus::SingularD,
    LawStatus::NonFiniteOutput,
];

/// What the rows were: counts by [`STATUSES`] index and the first row (1-based) that is not ok
/// (`codegen eval`'s summary, so the two tools report alike).
pub type Summary = rowcsv::StatusSummary<5>;

/// `3 of 10 rows not ok (sqrt-domain 2, non-finite-output 1), first at row 4`
pub fn describe(s: &Summary) -> String {
    s.describe(&STATUSES.map(LawStatus::as_str))
}

/// Evaluates the law of `M` on each row: the [`rowcsv::RowMap`] of [`run`].
struct LawRows<M>(std::marker::PhantomData<fn() -> M>);

impl<M: Model> rowcsv::RowMap for LawRows<M> {
    /// The output values of one row.
    type Scratch = Vec<f64>;
    /// Rows, counts and first bad row (1-based) of a run of rows.
    type Tally = Summary;
    fn scratch(&self) -> Vec<f64> {
        vec![0.0; M::Output::N]
    }
    fn row(&self, nums: &mut Vec<f64>, summary: &mut Summary, _: usize, v: &[f64], line: &mut rowcsv::Line<'_>) {
        let (o, status) = evaluate_row::<M>(v);
        for (i, n) in nums.iter_mut().enumerate() {
            *n = o.get(i);
        }
        summary.record(STATUSES.iter().position(|s| *s == status).unwrap_or(0));
        line.write(nums, &[status.as_str()]);
    }
    fn merge(&self, into: &mut Summary, later: Summary, offset: usize) {
        into.merge(later, offset);
    }
}

/// Reads rows from `input`, writes one output row per input row to `output`, for model `M`:
/// rows are parsed and evaluated on every core, written in input order (`rowcsv::map_rows`).
/// Returns what the rows were (every row is written, whatever its status).
pub fn run<M: Model>(input: impl Read, output: impl Write) -> Result<Summary, LawCsvError> {
    let cols = input_columns::<M>();
    let rd = rowcsv::RowReader::new(input, &cols).map_err(|e| LawCsvError::from_read(e, &cols))?;
    let io = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::BrokenPipe { LawCsvError::Closed } else { LawCsvError::Io(e.to_string()) }
    };
    let mut out = rowcsv::RowWriter::new(output);
    out.header(&output_columns::<M>()).map_err(io)?;
    let (_, summary) = rd
        .map_rows(&LawRows::<M>(std::marker::PhantomData), &mut out, &rowcsv::Parallel::default())
        .map_err(|e| match e {
            rowcsv::Stop::Read(e) => LawCsvError::from_read(e, &cols),
            rowcsv::Stop::Write(e) => io(e),
        })?;
    out.finish().map_err(io)?;
    Ok(summary)
}
