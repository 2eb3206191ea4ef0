//! One logged sample of a closed-loop run, and its file form `timeseries.csv`.
//!
//! Owns the [`Sample`] row (what the run loop logs and what the report and the plots read) and the
//! CSV writer/reader. It computes nothing: metrics live in `report`, figures in `plot`.
//!
//! # File format
//! A header line, then one line per sample. The columns come from the model's names
//! ([`Layout::columns`]): `t`, each state, `x1d`, `e1`, `u`, `<p>_hat` for each estimated
//! parameter, `<p>` (its truth), `u_law`, `d`, `monitor`, `mismatch`. For the paper model:
//!
//! ```text
//! t,x1,x2,x3,x4,x1d,e1,u,wa_hat,wb_hat,wc_hat,pa_hat,pb_hat,pc_hat,wa,wb,wc,pa,pb,pc,u_law,d,monitor,mismatch
//! ```
//!
//! Units are those of `shared/design/law.md` (s, rad, rad/s, bar, cm², V; θ in its own units).
//! Every number is written so that parsing it back gives the identical `f64` bits: Rust's `{}`
//! (shortest round-trip decimal) for magnitudes in [1e-5, 1e16) and zero, and `{:e}` (the same
//! shortest digits in exponent form, e.g. `1.5e-7`) outside that range, so tiny or huge values stay
//! short. Non-finite values are written `NaN`, `inf`, `-inf` and read back as such.
//!
//! The reader finds columns by header name (order free, extra columns ignored, every column of
//! [`Layout::columns`] required once) and reports the row, line and column of any bad field.

use std::fmt;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use controller::{Model, Vector};
use smallvec::SmallVec;

/// A sample's states or parameters: held in the sample itself up to 8 values (no allocation per
/// logged sample for models that size; a larger model's spill to the heap). Derefs to `[f64]`.
pub type Values = SmallVec<[f64; VALUES_INLINE]>;

/// Inline capacity of [`Values`].
pub const VALUES_INLINE: usize = 8;

/// The fields of a model vector as [`Values`], in the model's order.
#[inline]
pub fn values<V: Vector>(v: &V) -> Values {
    if V::N <= VALUES_INLINE {
        // Straight into the inline buffer (collecting through `extend` costs ≈ 100 instructions).
        Values::from_buf_and_len(std::array::from_fn(|i| if i < V::N { v.get(i) } else { 0.0 }), V::N)
    } else {
        (0..V::N).map(|i| v.get(i)).collect()
    }
}

/// The names a run's records carry: the model's states and estimated parameters, with the
/// docs of the model file (units), taken from the generated interface.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The model's name (`ehs`).
    pub model: String,
    pub states: Vec<String>,
    pub state_docs: Vec<String>,
    pub params: Vec<String>,
    pub param_docs: Vec<String>,
    /// The input's name and doc (`u`, `servovalve command [V]`).
    pub input: String,
    pub input_doc: String,
}

impl Layout {
    /// The layout of model `M`.
    pub fn of<M: Model>() -> Layout {
        let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Layout {
            model: M::NAME.to_string(),
            states: v(M::State::NAMES),
            state_docs: v(M::State::DOCS),
            params: v(M::Params::NAMES),
            param_docs: v(M::Params::DOCS),
            input: M::INPUT.to_string(),
            input_doc: M::INPUT_DOC.to_string(),
        }
    }

    /// The unit of the first state (and so of e1) as its doc gives it in brackets (`[rad]`),
    /// or "" when the doc has none.
    pub fn e1_unit(&self) -> String {
        unit_of(self.state_docs.first().map_or("", String::as_str))
    }

    /// The input's unit (`[V]`), or "".
    pub fn u_unit(&self) -> String {
        unit_of(&self.input_doc)
    }

    /// What a doc says a name is, without its symbol and unit (`θp, motor shaft angle [rad]` →
    /// `motor shaft angle`), or the name when the doc says nothing more.
    pub fn what(name: &str, doc: &str) -> String {
        let body = doc.split('[').next().unwrap_or("").trim();
        let what = body.split_once(',').map_or(body, |(_, rest)| rest).trim();
        if what.is_empty() { name.to_string() } else { what.to_string() }
    }

    /// Whether the model estimates the paper's parameters (its figures and table then cite the
    /// paper's).
    pub fn paper_model(&self) -> bool {
        crate::report::paper::PARAMS.iter().all(|p| self.params.iter().any(|q| q == p))
    }

    /// The columns of `timeseries.csv`, in the order they are written: `t`, each state, `x1d`,
    /// `e1`, `u`, `<p>_hat` and `<p>` for each estimated parameter, `u_law`, `d`, `monitor`,
    /// `mismatch` (the Lyapunov monitor's normalised residual and its flag).
    pub fn columns(&self) -> Vec<String> {
        let mut c = vec!["t".to_string()];
        c.extend(self.states.iter().cloned());
        c.extend(["x1d", "e1", "u"].map(String::from));
        c.extend(self.params.iter().map(|p| format!("{p}_hat")));
        c.extend(self.params.iter().cloned());
        c.extend(["u_law", "d", "monitor", "mismatch"].map(String::from));
        c
    }

    /// Why `timeseries.csv` could not name its columns, if it cannot: a name of the model equal
    /// to one of the fixed columns (`t`, `x1d`, `e1`, `u`, `u_law`, `d`, `monitor`,
    /// `mismatch`) or to another's `<p>_hat` would give two columns one name.
    pub fn column_clash(&self) -> Option<String> {
        let cols = self.columns();
        let (i, dup) = cols.iter().enumerate().find(|(i, c)| cols[..*i].contains(c))?;
        let first = cols.iter().position(|c| c == dup).unwrap_or(0);
        let role = |k: usize| -> String {
            let n = self.states.len();
            let p = self.params.len();
            match k {
                0 => "the time".into(),
                k if k <= n => format!("state `{}`", self.states[k - 1]),
                k if k <= n + 3 => format!("the fixed column `{}`", cols[k]),
                k if k <= n + 3 + p => format!("the estimate of `{}`", self.params[k - n - 4]),
                k if k <= n + 3 + 2 * p => format!("estimated parameter `{}`", self.params[k - n - 4 - p]),
                _ => format!("the fixed column `{}`", cols[k]),
            }
        };
        Some(format!(
            "model `{}`: timeseries.csv would have two columns `{dup}` ({} and {}): rename one in the model file",
            self.model,
            role(first),
            role(i)
        ))
    }
}

/// The last bracketed part of a doc (`θp, motor shaft angle [rad]` → `[rad]`), or "".
pub fn unit_of(doc: &str) -> String {
    doc.rfind('[').and_then(|a| doc[a..].find(']').map(|b| doc[a..=a + b].to_string())).unwrap_or_default()
}

/// One row of a run's time series (states and parameters in the [`Layout`]'s order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time \[s\].
    pub t: f64,
    /// Plant state (true, not measured).
    pub x: Values,
    /// Desired first state x1d = r0.
    pub x1d: f64,
    /// Tracking error e1 = x1 − x1d.
    pub e1: f64,
    /// Input sent to the plant (after limits).
    pub u: f64,
    /// Input the law asked for before limits.
    pub u_law: f64,
    /// Coefficient D of u in the last backstepping equation.
    pub d: f64,
    /// Estimates θ̂ in force at t.
    pub hat: Values,
    /// True parameters θ in force at t.
    pub truth: Values,
    /// The Lyapunov monitor's normalised residual (its flag goes up above √threshold).
    pub monitor: f64,
    /// 1 while the monitor flags "model mismatch", else 0.
    pub mismatch: f64,
}

impl Sample {
    /// The row's values in the order of [`Layout::columns`].
    pub fn to_row(&self) -> Vec<f64> {
        let mut r = Vec::with_capacity(6 + self.x.len() + 2 * self.hat.len());
        r.push(self.t);
        r.extend(&self.x);
        r.extend([self.x1d, self.e1, self.u]);
        r.extend(&self.hat);
        r.extend(&self.truth);
        r.extend([self.u_law, self.d, self.monitor, self.mismatch]);
        r
    }

    /// The inverse of [`Sample::to_row`] for a layout with `n` states and `p` parameters.
    pub fn from_row(r: &[f64], n: usize, p: usize) -> Self {
        let at = |i: usize| r.get(i).copied().unwrap_or(f64::NAN);
        let sl = |a: usize, len: usize| (a..a + len).map(at).collect::<Values>();
        Self {
            t: at(0),
            x: sl(1, n),
            x1d: at(1 + n),
            e1: at(2 + n),
            u: at(3 + n),
            hat: sl(4 + n, p),
            truth: sl(4 + n + p, p),
            u_law: at(4 + n + 2 * p),
            d: at(5 + n + 2 * p),
            monitor: at(6 + n + 2 * p),
            mismatch: at(7 + n + 2 * p),
        }
    }

    /// The value of a named state (NaN if the layout has none such).
    pub fn state(&self, layout: &Layout, name: &str) -> f64 {
        layout.states.iter().position(|s| s == name).and_then(|i| self.x.get(i)).copied().unwrap_or(f64::NAN)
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
    MissingColumn { source: String, column: String, expected: String },
    /// The header names a required column twice (or the model's names make two columns alike).
    DuplicateColumn { source: String, column: String },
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
        column: String,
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
            Self::MissingColumn { source, column, expected } => {
                write!(f, "{source}:1: header has no column `{column}` (expected {expected})")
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

fn check_unique(cols: &[String], name: &str) -> Result<(), RecordError> {
    for (i, c) in cols.iter().enumerate() {
        if cols[..i].contains(c) {
            return Err(RecordError::DuplicateColumn { source: name.to_string(), column: c.clone() });
        }
    }
    Ok(())
}

/// Writes `samples` as `timeseries.csv` to `path` (created or truncated).
pub fn write_csv(path: impl AsRef<Path>, layout: &Layout, samples: &[Sample]) -> Result<(), RecordError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::create(path).map_err(|error| RecordError::Io { source: name.clone(), error })?;
    write_csv_named(BufWriter::new(file), layout, samples, &name)
}

/// Writes `samples` in the `timeseries.csv` format to any writer.
pub fn write_csv_to<W: Write>(w: W, layout: &Layout, samples: &[Sample]) -> Result<(), RecordError> {
    write_csv_named(w, layout, samples, "<writer>")
}

fn write_csv_named<W: Write>(w: W, layout: &Layout, samples: &[Sample], name: &str) -> Result<(), RecordError> {
    let csv_err = |e: csv::Error| match e.into_kind() {
        csv::ErrorKind::Io(error) => RecordError::Io { source: name.to_string(), error },
        other => RecordError::Csv { source: name.to_string(), line: None, message: format!("{other:?}") },
    };
    let cols = layout.columns();
    check_unique(&cols, name)?;
    let mut wr = csv::WriterBuilder::new().has_headers(false).from_writer(w);
    wr.write_record(&cols).map_err(csv_err)?;
    let mut fields: Vec<String> = Vec::with_capacity(cols.len());
    for s in samples {
        fields.clear();
        fields.extend(s.to_row().iter().map(|&v| format_f64(v)));
        wr.write_record(&fields).map_err(csv_err)?;
    }
    wr.flush().map_err(|error| RecordError::Io { source: name.to_string(), error })?;
    Ok(())
}

/// Reads a `timeseries.csv` written by [`write_csv`] (or by hand, see the module doc).
pub fn read_csv(path: impl AsRef<Path>, layout: &Layout) -> Result<Vec<Sample>, RecordError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::open(path).map_err(|error| RecordError::Io { source: name.clone(), error })?;
    read_csv_named(BufReader::new(file), layout, &name)
}

/// Reads the `timeseries.csv` format from any reader.
pub fn read_csv_from<R: Read>(r: R, layout: &Layout) -> Result<Vec<Sample>, RecordError> {
    read_csv_named(r, layout, "<reader>")
}

fn read_csv_named<R: Read>(r: R, layout: &Layout, name: &str) -> Result<Vec<Sample>, RecordError> {
    let cols = layout.columns();
    check_unique(&cols, name)?;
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
    let missing =
        |c: &str| RecordError::MissingColumn { source: src(), column: c.to_string(), expected: cols.join(",") };
    let mut rd = csv::ReaderBuilder::new().has_headers(false).flexible(true).trim(csv::Trim::All).from_reader(r);
    let mut record = csv::StringRecord::new();
    if !rd.read_record(&mut record).map_err(csv_err)? {
        return Err(missing(&cols[0]));
    }
    let header = record.clone();
    let mut index = vec![0usize; cols.len()];
    for (k, col) in cols.iter().enumerate() {
        let mut hits = header.iter().enumerate().filter(|(_, h)| h == col).map(|(i, _)| i);
        index[k] = hits.next().ok_or_else(|| missing(col))?;
        if hits.next().is_some() {
            return Err(RecordError::DuplicateColumn { source: src(), column: col.clone() });
        }
    }
    let (n, p) = (layout.states.len(), layout.params.len());
    let mut out = Vec::new();
    let mut row = 0u64;
    let mut vals = vec![0.0f64; cols.len()];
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
        for (k, &i) in index.iter().enumerate() {
            let text = record.get(i).unwrap_or("");
            vals[k] = text.parse::<f64>().map_err(|_| RecordError::Parse {
                source: src(),
                row,
                line,
                column: cols[k].clone(),
                column_index: i + 1,
                value: text.to_string(),
            })?;
        }
        out.push(Sample::from_row(&vals, n, p));
    }
    Ok(out)
}
