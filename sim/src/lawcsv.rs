//! `ehs law`: evaluates the compiled generated law row by row from a CSV of named columns.
//!
//! Input columns (any order, extra columns ignored, none twice): the generated law's names
//! ([`INPUT_COLUMNS`]: states, estimates, known constants, gains, r0..rn; for the paper model
//! `x1..x4, wa, wb, wc, pa, pb, pc, ra, rb, Ps, a, rho1..rho4, r0..r4`). Output: `alpha1..alpha3,
//! e1..e4, u, D, status`, one row per input row, numbers in shortest round-trip form (they parse
//! back to the exact f64); raw values are printed even when `status` is not `ok`. Reading and
//! writing are `rowcsv`'s (shared with `codegen eval`).

use controller::law::generated::{ESTIMATED, GAINS, KNOWN, STATES};
use std::fmt;
use std::io::{Read, Write};

const N_X: usize = STATES.len();
const N_TH: usize = ESTIMATED.len();
const N_K: usize = KNOWN.len();
const N_RHO: usize = GAINS.len();
/// r0..rn: the reference and its n derivatives.
const N_R: usize = N_X + 1;
const R_NAMES: [&str; 16] =
    ["r0", "r1", "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "r13", "r14", "r15"];
const _: () = assert!(N_R <= R_NAMES.len(), "extend R_NAMES");
const N_IN: usize = N_X + N_TH + N_K + N_RHO + N_R;

/// Input column names, in the order they fill the law's arguments (the generated name tables).
pub const INPUT_COLUMNS: [&str; N_IN] = {
    let mut out = [""; N_IN];
    let groups: [&[&str]; 5] = [&STATES, &ESTIMATED, &KNOWN, &GAINS, R_NAMES.split_at(N_R).0];
    let (mut g, mut at) = (0, 0);
    while g < groups.len() {
        let mut i = 0;
        while i < groups[g].len() {
            out[at] = groups[g][i];
            at += 1;
            i += 1;
        }
        g += 1;
    }
    out
};

/// Output column names.
pub const OUTPUT_COLUMNS: [&str; 10] = ["alpha1", "alpha2", "alpha3", "e1", "e2", "e3", "e4", "u", "D", "status"];

/// The one place that turns a row (in [`INPUT_COLUMNS`] order) into the law's typed arguments.
fn evaluate(v: &[f64; N_IN]) -> controller::Evaluation {
    use controller::{Gains, Known, Params, Reference, State};
    let x = State { x1: v[0], x2: v[1], x3: v[2], x4: v[3] };
    let th = Params { wa: v[4], wb: v[5], wc: v[6], pa: v[7], pb: v[8], pc: v[9] };
    let k = Known { ra: v[10], rb: v[11], ps: v[12], a: v[13] };
    let g = Gains { rho1: v[14], rho2: v[15], rho3: v[16], rho4: v[17] };
    let re = Reference { r0: v[18], r1: v[19], r2: v[20], r3: v[21], r4: v[22] };
    controller::evaluate(&x, &th, &k, &g, &re)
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

impl From<rowcsv::ReadError> for LawCsvError {
    fn from(e: rowcsv::ReadError) -> Self {
        use rowcsv::ReadError as R;
        match e {
            R::Header(e) => LawCsvError::Csv(e),
            R::MissingColumn { column, .. } => LawCsvError::MissingColumn(INPUT_COLUMNS[column]),
            R::DuplicateColumn { column, fields, .. } => {
                LawCsvError::DuplicateColumn { column: INPUT_COLUMNS[column], fields: (fields.0 + 1, fields.1 + 1) }
            }
            R::Record { row, message } => LawCsvError::Csv(format!("row {row}: {message}")),
            R::BadNumber { row, column, text, .. } => {
                LawCsvError::BadNumber { row, column: INPUT_COLUMNS[column], text }
            }
        }
    }
}

/// Reads rows from `input` (parsed on a second thread), writes one output row per input row to
/// `output` (buffered here).
pub fn run(input: impl Read + Send, output: impl Write) -> Result<usize, LawCsvError> {
    let rd = rowcsv::RowReader::new(input, &INPUT_COLUMNS)?;
    let io = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::BrokenPipe { LawCsvError::Closed } else { LawCsvError::Io(e.to_string()) }
    };
    let mut out = rowcsv::RowWriter::new(output);
    out.header(&OUTPUT_COLUMNS).map_err(io)?;
    let rows = rd
        .each_row(|v| {
            let ev = evaluate(v.try_into().expect("one value per input column"));
            let o = ev.out;
            let nums = [o.alpha[0], o.alpha[1], o.alpha[2], o.e[0], o.e[1], o.e[2], o.e[3], o.u, o.d];
            out.row(&nums, &[ev.status.as_str()])
        })
        .map_err(|e| match e {
            rowcsv::Stop::Read(e) => LawCsvError::from(e),
            rowcsv::Stop::Caller(e) => io(e),
        })?;
    out.finish().map_err(io)?;
    Ok(rows)
}
