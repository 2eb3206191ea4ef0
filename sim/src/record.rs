//! One logged sample of a closed-loop run, and its file form `timeseries.csv`.
//!
//! Owns the [`Sample`] row (what the run loop logs and what the report and the plots read) and the
//! CSV writer/reader. It computes nothing: metrics live in `report`, figures in `plot`.
//!
//! # File format
//! A header line, then one line per sample. The columns, in this order, are [`CSV_COLUMNS`]:
//!
//! ```text
//! t,x1,x2,x3,x4,x1d,e1,u,wa_hat,wb_hat,wc_hat,pa_hat,pb_hat,pc_hat,wa,wb,wc,pa,pb,pc,u_law,d
//! ```
//!
//! Units are those of `shared/design/law.md` (s, rad, rad/s, bar, cm², V; θ in its own units).
//! Every number is written so that parsing it back gives the identical `f64` bits: Rust's `{}`
//! (shortest round-trip decimal) for magnitudes in [1e-5, 1e16) and zero, and `{:e}` (the same
//! shortest digits in exponent form, e.g. `1.5e-7`) outside that range, so tiny or huge values stay
//! short. Non-finite values are written `NaN`, `inf`, `-inf` and read back as such.
//!
//! The reader finds columns by header name (order free, extra columns ignored, every column of
//! [`CSV_COLUMNS`] required once) and reports the row, line and column of any bad field.

use std::fmt;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use controller::{Params, State};

/// One row of a run's time series.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time \[s\].
    pub t: f64,
    /// Plant state (true, not measured).
    pub x: State,
    /// Desired position x1d = r0 \[rad\].
    pub x1d: f64,
    /// Tracking error e1 = x1 − x1d \[rad\].
    pub e1: f64,
    /// Valve command sent to the plant \[V\] (after limits).
    pub u: f64,
    /// Command the law asked for before limits \[V\].
    pub u_law: f64,
    /// Coefficient D of u in eq. (27).
    pub d: f64,
    /// Estimates θ̂ in force at t.
    pub hat: Params,
    /// True parameters θ in force at t.
    pub truth: Params,
}

/// The columns of `timeseries.csv`, in the order they are written.
pub const CSV_COLUMNS: [&str; 22] = [
    "t", "x1", "x2", "x3", "x4", "x1d", "e1", "u", "wa_hat", "wb_hat", "wc_hat", "pa_hat", "pb_hat", "pc_hat", "wa",
    "wb", "wc", "pa", "pb", "pc", "u_law", "d",
];

impl Sample {
    /// The row's values in the order of [`CSV_COLUMNS`].
    pub fn to_row(&self) -> [f64; 22] {
        let h = self.hat.to_array();
        let p = self.truth.to_array();
        [
            self.t, self.x.x1, self.x.x2, self.x.x3, self.x.x4, self.x1d, self.e1, self.u, h[0], h[1], h[2], h[3],
            h[4], h[5], p[0], p[1], p[2], p[3], p[4], p[5], self.u_law, self.d,
        ]
    }

    /// The inverse of [`Sample::to_row`].
    pub fn from_row(r: &[f64; 22]) -> Self {
        Self {
            t: r[0],
            x: State::from_array([r[1], r[2], r[3], r[4]]),
            x1d: r[5],
            e1: r[6],
            u: r[7],
            hat: Params::from_array([r[8], r[9], r[10], r[11], r[12], r[13]]),
            truth: Params::from_array([r[14], r[15], r[16], r[17], r[18], r[19]]),
            u_law: r[20],
            d: r[21],
        }
    }
}

/// What can go wrong writing or reading `timeseries.csv`. `source` names the file (or
/// `<writer>` / `<reader>` for the stream functions).
#[derive(Debug)]
pub enum RecordError {
    /// The file could not be created, opened, written or flushed.
    Io { source: String, error: std::io::Error },
    /// The text is not well-formed CSV (e.g. invalid UTF-8, bad quoting).
    Csv { source: String, line: Option<u64>, message: String },
    /// The header lacks a required column.
    MissingColumn { source: String, column: &'static str },
    /// The header names a required column twice.
    DuplicateColumn { source: String, column: &'static str },
    /// A data row has a different number of fields than the header.
    FieldCount { source: String, row: u64, line: u64, expected: usize, found: usize },
    /// A field is not a number.
    Parse {
        source: String,
        /// 1-based data row (the first row after the header is 1).
        row: u64,
        /// 1-based line of the file.
        line: u64,
        /// Column name.
        column: &'static str,
        /// 1-based column index in the file.
        column_index: usize,
        /// The offending text.
        value: String,
    },
}

impl fmt::Display for RecordError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { source, error } => write!(f, "{source}: {error}"),
            Self::Csv { source, line: Some(line), message } => {
                write!(f, "{source}:{line}: malformed CSV: {message}")
            }
            Self::Csv { source, line: None, message } => write!(f, "{source}: malformed CSV: {message}"),
            Self::MissingColumn { source, column } => {
                write!(f, "{source}:1: header has no column `{column}` (expected {})", CSV_COLUMNS.join(","))
            }
            Self::DuplicateColumn { source, column } => {
                write!(f, "{source}:1: header names column `{column}` more than once")
            }
            Self::FieldCount { source, row, line, expected, found } => {
                write!(f, "{source}:{line}: row {row} has {found} fields, the header has {expected}")
            }
            Self::Parse { source, row, line, column, column_index, value } => {
                write!(f, "{source}:{line}: row {row}, column {column_index} `{column}`: `{value}` is not a number")
            }
        }
    }
}

impl std::error::Error for RecordError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Formats one number so that `str::parse::<f64>` gives back the same bits (see the module doc).
pub fn format_f64(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || !x.is_finite() || (1e-5..1e16).contains(&a) { format!("{x}") } else { format!("{x:e}") }
}

/// Writes `samples` as `timeseries.csv` to `path` (created or truncated).
pub fn write_csv(path: impl AsRef<Path>, samples: &[Sample]) -> Result<(), RecordError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::create(path).map_err(|error| RecordError::Io { source: name.clone(), error })?;
    write_csv_named(BufWriter::new(file), samples, &name)
}

/// Writes `samples` in the `timeseries.csv` format to any writer.
pub fn write_csv_to<W: Write>(w: W, samples: &[Sample]) -> Result<(), RecordError> {
    write_csv_named(w, samples, "<writer>")
}

fn write_csv_named<W: Write>(w: W, samples: &[Sample], name: &str) -> Result<(), RecordError> {
    let csv_err = |e: csv::Error| match e.into_kind() {
        csv::ErrorKind::Io(error) => RecordError::Io { source: name.to_string(), error },
        other => RecordError::Csv { source: name.to_string(), line: None, message: format!("{other:?}") },
    };
    let mut wr = csv::WriterBuilder::new().has_headers(false).from_writer(w);
    wr.write_record(CSV_COLUMNS).map_err(csv_err)?;
    let mut fields: Vec<String> = Vec::with_capacity(CSV_COLUMNS.len());
    for s in samples {
        fields.clear();
        fields.extend(s.to_row().iter().map(|&v| format_f64(v)));
        wr.write_record(&fields).map_err(csv_err)?;
    }
    wr.flush().map_err(|error| RecordError::Io { source: name.to_string(), error })?;
    Ok(())
}

/// Reads a `timeseries.csv` written by [`write_csv`] (or by hand, see the module doc).
pub fn read_csv(path: impl AsRef<Path>) -> Result<Vec<Sample>, RecordError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::open(path).map_err(|error| RecordError::Io { source: name.clone(), error })?;
    read_csv_named(BufReader::new(file), &name)
}

/// Reads the `timeseries.csv` format from any reader.
pub fn read_csv_from<R: Read>(r: R) -> Result<Vec<Sample>, RecordError> {
    read_csv_named(r, "<reader>")
}

fn read_csv_named<R: Read>(r: R, name: &str) -> Result<Vec<Sample>, RecordError> {
    let src = || name.to_string();
    let csv_err = |e: csv::Error| {
        let line = e.position().map(|p| p.line());
        match e.into_kind() {
            csv::ErrorKind::Io(error) => RecordError::Io { source: src(), error },
            csv::ErrorKind::Utf8 { err, .. } => {
                RecordError::Csv { source: src(), line, message: format!("invalid UTF-8: {err}") }
            }
            other => RecordError::Csv { source: src(), line, message: format!("{other:?}") },
        }
    };
    let mut rd = csv::ReaderBuilder::new().has_headers(false).flexible(true).trim(csv::Trim::All).from_reader(r);
    let mut record = csv::StringRecord::new();
    if !rd.read_record(&mut record).map_err(csv_err)? {
        return Err(RecordError::MissingColumn { source: src(), column: CSV_COLUMNS[0] });
    }
    let header = record.clone();
    let mut index = [0usize; 22];
    for (k, col) in CSV_COLUMNS.iter().enumerate() {
        let mut hits = header.iter().enumerate().filter(|(_, h)| h == col).map(|(i, _)| i);
        index[k] = hits.next().ok_or(RecordError::MissingColumn { source: src(), column: col })?;
        if hits.next().is_some() {
            return Err(RecordError::DuplicateColumn { source: src(), column: col });
        }
    }
    let mut out = Vec::new();
    let mut row = 0u64;
    while rd.read_record(&mut record).map_err(csv_err)? {
        row += 1;
        let line = record.position().map_or(row + 1, |p| p.line());
        // A blank line reads as one empty field; skip it rather than call it short.
        if record.len() == 1 && record.get(0) == Some("") {
            continue;
        }
        if record.len() != header.len() {
            return Err(RecordError::FieldCount {
                source: src(),
                row,
                line,
                expected: header.len(),
                found: record.len(),
            });
        }
        let mut vals = [0.0f64; 22];
        for (k, &i) in index.iter().enumerate() {
            let text = record.get(i).unwrap_or("");
            vals[k] = text.parse::<f64>().map_err(|_| RecordError::Parse {
                source: src(),
                row,
                line,
                column: CSV_COLUMNS[k],
                column_index: i + 1,
                value: text.to_string(),
            })?;
        }
        out.push(Sample::from_row(&vals));
    }
    Ok(out)
}
