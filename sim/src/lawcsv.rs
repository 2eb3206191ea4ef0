//! `ehs law`: evaluates the compiled generated law row by row from a CSV of named columns.
//!
//! Input columns (any order, extra columns ignored): `x1..x4, wa, wb, wc, pa, pb, pc, ra, rb, Ps,
//! a, rho1..rho4, r0..r4`. Output: `alpha1..alpha3, e1..e4, u, D, status`, one row per input row,
//! numbers with 17 significant digits; raw values are printed even when `status` is not `ok`.

use controller::{Gains, Known, Params, Reference, State};
use std::fmt;
use std::io::{Read, Write};

/// Input column names, in the order they fill the law's arguments.
pub const INPUT_COLUMNS: [&str; 23] = [
    "x1", "x2", "x3", "x4", "wa", "wb", "wc", "pa", "pb", "pc", "ra", "rb", "Ps", "a", "rho1", "rho2", "rho3", "rho4",
    "r0", "r1", "r2", "r3", "r4",
];

/// Output column names.
pub const OUTPUT_COLUMNS: [&str; 10] = ["alpha1", "alpha2", "alpha3", "e1", "e2", "e3", "e4", "u", "D", "status"];

/// Why a law CSV could not be processed.
#[derive(Debug)]
pub enum LawCsvError {
    /// A required column is absent from the header.
    MissingColumn(&'static str),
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

/// Reads rows from `input`, writes one output row per input row to `output`.
pub fn run(input: impl Read, mut output: impl Write) -> Result<usize, LawCsvError> {
    let mut rd = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(input);
    let headers = rd.headers().map_err(|e| LawCsvError::Csv(e.to_string()))?.clone();
    let mut idx = [0usize; 23];
    for (k, name) in INPUT_COLUMNS.iter().enumerate() {
        idx[k] = headers.iter().position(|h| h == *name).ok_or(LawCsvError::MissingColumn(name))?;
    }
    let io = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::BrokenPipe { LawCsvError::Closed } else { LawCsvError::Io(e.to_string()) }
    };
    writeln!(output, "{}", OUTPUT_COLUMNS.join(",")).map_err(io)?;
    let mut rows = 0;
    for (r, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| LawCsvError::Csv(format!("row {}: {e}", r + 1)))?;
        let mut v = [0.0f64; 23];
        for k in 0..23 {
            let cell = rec.get(idx[k]).unwrap_or("");
            v[k] = cell.parse::<f64>().map_err(|_| LawCsvError::BadNumber {
                row: r + 1,
                column: INPUT_COLUMNS[k],
                text: cell.to_string(),
            })?;
        }
        let x = State { x1: v[0], x2: v[1], x3: v[2], x4: v[3] };
        let th = Params { wa: v[4], wb: v[5], wc: v[6], pa: v[7], pb: v[8], pc: v[9] };
        let k = Known { ra: v[10], rb: v[11], ps: v[12], a: v[13] };
        let g = Gains { rho1: v[14], rho2: v[15], rho3: v[16], rho4: v[17] };
        let re = Reference { r0: v[18], r1: v[19], r2: v[20], r3: v[21], r4: v[22] };
        let ev = controller::evaluate(&x, &th, &k, &g, &re);
        let o = ev.out;
        let nums = [o.alpha[0], o.alpha[1], o.alpha[2], o.e[0], o.e[1], o.e[2], o.e[3], o.u, o.d];
        let cells: Vec<String> = nums.iter().map(|x| format!("{x:.16e}")).collect();
        writeln!(output, "{},{}", cells.join(","), ev.status.as_str()).map_err(io)?;
        rows += 1;
    }
    output.flush().map_err(io)?;
    Ok(rows)
}
