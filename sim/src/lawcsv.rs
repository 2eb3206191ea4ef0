//! `ehs law`: evaluates the compiled generated law row by row from a CSV of named columns.
//!
//! Input columns (any order, extra columns ignored, each once) are the model's names from its
//! generated interface ([`input_columns`]; for the paper: `x1..x4, wa, wb, wc, pa, pb, pc, ra, rb,
//! Ps, a, rho1..rho4, r0..r4`). Output ([`output_columns`]): `alpha1.., e1.., u, D, status`, one
//! row per input row, numbers with 17 significant digits; raw values are printed even when
//! `status` is not `ok`.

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

/// Why a law CSV could not be processed.
#[derive(Debug)]
pub enum LawCsvError {
    /// A required column is absent from the header.
    MissingColumn(&'static str),
    /// A required column appears more than once in the header.
    DuplicateColumn(&'static str),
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
            LawCsvError::DuplicateColumn(c) => write!(f, "column `{c}` appears more than once in the header"),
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

/// One row's inputs, read by name into model `M`'s structs (`v` in [`input_columns`] order).
fn evaluate_row<M: Model>(v: &[f64]) -> (M::Output, LawStatus) {
    let x = M::State::from_fn(|i| v[i]);
    let mut at = M::State::N;
    let th = M::Params::from_fn(|i| v[at + i]);
    at += M::Params::N;
    let k = M::Known::from_fn(|i| v[at + i]);
    at += M::Known::N;
    let g = M::Gains::from_fn(|i| v[at + i]);
    at += M::Gains::N;
    let r = M::Reference::from_fn(|i| v[at + i]);
    let ev = controller::evaluate::<M>(&x, &th, &k, &g, &r);
    (ev.out, ev.status)
}

/// Reads rows from `input`, writes one output row per input row to `output` (model `M`).
pub fn run<M: Model>(input: impl Read, mut output: impl Write) -> Result<usize, LawCsvError> {
    let cols = input_columns::<M>();
    let mut rd = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(input);
    let headers = rd.headers().map_err(|e| LawCsvError::Csv(e.to_string()))?.clone();
    let mut idx = vec![0usize; cols.len()];
    for (k, name) in cols.iter().enumerate() {
        let mut hits = headers.iter().enumerate().filter(|(_, h)| h == name).map(|(i, _)| i);
        idx[k] = hits.next().ok_or(LawCsvError::MissingColumn(name))?;
        if hits.next().is_some() {
            return Err(LawCsvError::DuplicateColumn(name));
        }
    }
    let io = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::BrokenPipe { LawCsvError::Closed } else { LawCsvError::Io(e.to_string()) }
    };
    writeln!(output, "{}", output_columns::<M>().join(",")).map_err(io)?;
    let mut rows = 0;
    let mut v = vec![0.0f64; cols.len()];
    for (r, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| LawCsvError::Csv(format!("row {}: {e}", r + 1)))?;
        for k in 0..cols.len() {
            let cell = rec.get(idx[k]).unwrap_or("");
            v[k] = cell.parse::<f64>().map_err(|_| LawCsvError::BadNumber {
                row: r + 1,
                column: cols[k],
                text: cell.to_string(),
            })?;
        }
        let (o, status) = evaluate_row::<M>(&v);
        let cells: Vec<String> = (0..M::Output::N).map(|i| format!("{:.16e}", o.get(i))).collect();
        writeln!(output, "{},{}", cells.join(","), status.as_str()).map_err(io)?;
        rows += 1;
    }
    output.flush().map_err(io)?;
    Ok(rows)
}
