//! Row streaming shared by `ehs law` (sim) and `codegen eval`: a CSV of named `f64` columns in,
//! a CSV of `f64` (plus optional text cells) out, and an output file that is never the input and
//! never left half-written.
//!
//! Why a crate of its own: `codegen` is a build-dependency of `controller`, and `sim` depends on
//! `controller` but not on `codegen`. Putting this in `codegen` would make `sim` depend on the
//! whole generator (syn, quote, …) for 300 lines of CSV; putting it in `sim` would make the
//! generator depend on plotters. A leaf crate whose only dependencies are `csv` and `ryu` (both
//! already in the lock file) is the one place both tools can share without either.
//!
//! Speed: [`RowReader`] reads into one reused [`csv::StringRecord`] and parses only the required
//! cells; [`RowReader::each_row`] does that on a second thread, so parsing (most of the cost)
//! overlaps the caller's work; [`RowWriter`] formats with `ryu` (shortest round-trip, 2.5× std's
//! `Display` in `benches/csv.rs`) into one reused 1 MiB buffer. Nothing is allocated per row.
//! The reader keeps the text rules of the `csv::StringRecord` + `Trim::All` readers it replaces:
//! cells are trimmed of Unicode whitespace, parsed with `str::parse::<f64>` (`fast-float2` was
//! 1.4× faster on these cells, about 10 % of a run: not worth a second grammar), and a row that
//! is not UTF-8 is reported with csv's own message.

use std::fmt;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

/// Why reading rows failed. Column indices are into the `required` list given to
/// [`RowReader::new`]; rows are 1-based and count data rows (the header is row 0).
#[derive(Debug)]
pub enum ReadError {
    /// The header could not be read (csv's message: I/O, invalid UTF-8).
    Header(String),
    /// A required column is absent from the header.
    MissingColumn { column: usize, name: String },
    /// A required column appears more than once in the header (0-based field positions).
    DuplicateColumn { column: usize, name: String, fields: (usize, usize) },
    /// A data row could not be read (csv's message: unequal field counts, invalid UTF-8, I/O).
    Record { row: usize, message: String },
    /// A required cell is not a number; `text` is the trimmed cell.
    BadNumber { row: usize, column: usize, name: String, text: String },
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReadError::Header(e) => write!(f, "{e}"),
            ReadError::MissingColumn { name, .. } => write!(f, "missing column `{name}`"),
            ReadError::DuplicateColumn { name, fields, .. } => {
                write!(f, "column `{name}` appears twice in the header (fields {} and {})", fields.0 + 1, fields.1 + 1)
            }
            ReadError::Record { row, message } => write!(f, "row {row}: {message}"),
            ReadError::BadNumber { row, name, text, .. } => {
                write!(f, "row {row}, column `{name}`: `{text}` is not a number")
            }
        }
    }
}

impl std::error::Error for ReadError {}

/// Input buffer of the CSV reader (csv's default is 8 KiB).
const READ_BUFFER: usize = 1 << 18;

/// Reads data rows, filling one `f64` per required column name.
///
/// Columns are found by name in the (trimmed) header: any order, extra columns ignored, a
/// required name present twice is an error. Cells of the required columns are trimmed and parsed
/// with `str::parse::<f64>` (so `NaN`, `inf`, `1e-3` are numbers); other cells are not looked at,
/// except that the whole row must be UTF-8, as with `csv::StringRecord`.
pub struct RowReader<R: Read> {
    rd: csv::Reader<R>,
    rec: csv::StringRecord,
    /// Field index of each required column.
    fields: Vec<usize>,
    names: Vec<String>,
    row: usize,
}

impl<R: Read> RowReader<R> {
    /// Reads the header of `input` and locates the `required` columns (first problem in
    /// `required` order is reported).
    pub fn new(input: R, required: &[&str]) -> Result<Self, ReadError> {
        // No csv trimming: `StringRecord::trim` allocates a new record per row. Cells are trimmed
        // as `str`s below, which is what `Trim::All` did. Without it, `read_record` into a reused
        // record allocates nothing; its UTF-8 check is one `is_ascii` pass over the row.
        let mut rd = csv::ReaderBuilder::new().buffer_capacity(READ_BUFFER).from_reader(input);
        let header = rd.headers().map_err(|e| ReadError::Header(e.to_string()))?;
        let header: Vec<&str> = header.iter().map(str::trim).collect();
        let mut fields = Vec::with_capacity(required.len());
        for (column, name) in required.iter().enumerate() {
            let mut at = header.iter().enumerate().filter(|(_, h)| **h == *name).map(|(i, _)| i);
            let first = at.next().ok_or_else(|| ReadError::MissingColumn { column, name: name.to_string() })?;
            if let Some(second) = at.next() {
                return Err(ReadError::DuplicateColumn { column, name: name.to_string(), fields: (first, second) });
            }
            fields.push(first);
        }
        let names = required.iter().map(|s| s.to_string()).collect();
        Ok(RowReader { rd, rec: csv::StringRecord::new(), fields, names, row: 0 })
    }

    /// Number of required columns (the length `read` expects).
    pub fn width(&self) -> usize {
        self.fields.len()
    }

    /// Data rows read so far (the 1-based number of the last row returned).
    pub fn row(&self) -> usize {
        self.row
    }

    /// Reads the next row into `out` (`out.len() == self.width()`, in `required` order).
    /// `Ok(false)` at the end of the input.
    pub fn read(&mut self, out: &mut [f64]) -> Result<bool, ReadError> {
        assert_eq!(out.len(), self.fields.len(), "one value per required column");
        let row = self.row + 1;
        match self.rd.read_record(&mut self.rec) {
            Ok(false) => return Ok(false),
            Ok(true) => {}
            Err(e) => return Err(ReadError::Record { row, message: e.to_string() }),
        }
        self.row = row;
        for (k, (&i, v)) in self.fields.iter().zip(out.iter_mut()).enumerate() {
            let text = trim(self.rec.get(i).unwrap_or(""));
            match text.parse::<f64>() {
                Ok(x) => *v = x,
                Err(_) => {
                    return Err(ReadError::BadNumber {
                        row,
                        column: k,
                        name: self.names[k].clone(),
                        text: text.to_string(),
                    });
                }
            }
        }
        Ok(true)
    }
}

/// Rows per chunk handed from the reading thread to the caller's (`each_row`).
const CHUNK_ROWS: usize = 4096;

/// Why [`RowReader::each_row`] stopped early.
#[derive(Debug)]
pub enum Stop<E> {
    /// The input: a row or cell that could not be read. Every row before it was handed over.
    Read(ReadError),
    /// The caller's function returned this error; no later row was handed over.
    Caller(E),
}

/// A chunk of parsed rows, and what ended the input if it ended in this chunk.
struct Chunk {
    values: Vec<f64>,
    rows: usize,
    end: Option<Result<(), ReadError>>,
}

impl<R: Read + Send> RowReader<R> {
    /// Calls `f` on every row in order (`row.len() == self.width()`) and returns the number of
    /// rows. Reading and parsing run on a second thread, [`CHUNK_ROWS`] rows at a time, so they
    /// overlap `f` (on two cores, about 1.6× the rows/s of a [`read`](Self::read) loop); three
    /// chunk buffers are recycled, so nothing is allocated per row. The outcome is that of the
    /// sequential loop: the rows before a bad row are all handed to `f`, then the bad row's error
    /// is returned; an error of `f` stops the reading.
    pub fn each_row<E>(mut self, mut f: impl FnMut(&[f64]) -> Result<(), E>) -> Result<usize, Stop<E>> {
        let width = self.width();
        let (full_tx, full_rx) = std::sync::mpsc::sync_channel::<Chunk>(2);
        let (empty_tx, empty_rx) = std::sync::mpsc::channel::<Vec<f64>>();
        for _ in 0..3 {
            empty_tx.send(vec![0.0; CHUNK_ROWS * width]).expect("receiver alive");
        }
        std::thread::scope(|scope| {
            scope.spawn(move || {
                // Ends when the input ends or fails, or when the caller has stopped listening.
                while let Ok(mut values) = empty_rx.recv() {
                    let (mut rows, mut end) = (0, None);
                    while rows < CHUNK_ROWS {
                        match self.read(&mut values[rows * width..(rows + 1) * width]) {
                            Ok(true) => rows += 1,
                            Ok(false) => {
                                end = Some(Ok(()));
                                break;
                            }
                            Err(e) => {
                                end = Some(Err(e));
                                break;
                            }
                        }
                    }
                    let last = end.is_some();
                    if full_tx.send(Chunk { values, rows, end }).is_err() || last {
                        break;
                    }
                }
            });
            let res = (|| {
                let mut total = 0;
                for chunk in full_rx.iter() {
                    for r in 0..chunk.rows {
                        f(&chunk.values[r * width..(r + 1) * width]).map_err(Stop::Caller)?;
                    }
                    total += chunk.rows;
                    match chunk.end {
                        Some(Ok(())) => return Ok(total),
                        Some(Err(e)) => return Err(Stop::Read(e)),
                        None => {
                            let _ = empty_tx.send(chunk.values);
                        }
                    }
                }
                // Only if the reading thread panicked, which `scope` re-raises.
                Ok(total)
            })();
            // Unblocks the reading thread if the caller stopped early.
            drop((full_rx, empty_tx));
            res
        })
    }
}

/// `str::trim`, with a fast path for the usual cell that starts and ends with a printable ASCII
/// character (never whitespace, so the result is the same).
#[inline]
fn trim(s: &str) -> &str {
    let b = s.as_bytes();
    match (b.first(), b.last()) {
        (Some(f), Some(l)) if f.is_ascii_graphic() && l.is_ascii_graphic() => s,
        _ => s.trim(),
    }
}

/// Output buffer of [`RowWriter`].
const WRITE_BUFFER: usize = 1 << 20;

/// Writes a header and rows of `f64` (shortest round-trip text, `ryu`) plus trailing text cells.
///
/// Names and text cells are written as given, unquoted: they are identifiers and status words.
/// Numbers parse back (`str::parse::<f64>`) to the identical bits; NaN is `NaN`, infinities
/// `inf`/`-inf`. Output is buffered in 1 MiB chunks; [`finish`](Self::finish) flushes, and so
/// does dropping the writer (errors then ignored, as with `BufWriter`).
pub struct RowWriter<W: Write> {
    out: Option<W>,
    buf: Vec<u8>,
    num: ryu::Buffer,
}

impl<W: Write> RowWriter<W> {
    pub fn new(out: W) -> Self {
        RowWriter { out: Some(out), buf: Vec::with_capacity(WRITE_BUFFER + 4096), num: ryu::Buffer::new() }
    }

    /// Writes `names` joined by commas.
    pub fn header(&mut self, names: &[&str]) -> io::Result<()> {
        for (i, n) in names.iter().enumerate() {
            if i > 0 {
                self.buf.push(b',');
            }
            self.buf.extend_from_slice(n.as_bytes());
        }
        self.end_line()
    }

    /// Writes `values`, then `text` cells, comma-separated, one line.
    #[inline]
    pub fn row(&mut self, values: &[f64], text: &[&str]) -> io::Result<()> {
        for (i, &v) in values.iter().enumerate() {
            if i > 0 {
                self.buf.push(b',');
            }
            self.buf.extend_from_slice(self.num.format(v).as_bytes());
        }
        for (i, t) in text.iter().enumerate() {
            if i > 0 || !values.is_empty() {
                self.buf.push(b',');
            }
            self.buf.extend_from_slice(t.as_bytes());
        }
        self.end_line()
    }

    #[inline]
    fn end_line(&mut self) -> io::Result<()> {
        self.buf.push(b'\n');
        if self.buf.len() >= WRITE_BUFFER { self.drain() } else { Ok(()) }
    }

    fn drain(&mut self) -> io::Result<()> {
        let out = self.out.as_mut().expect("writer present until finish");
        let res = out.write_all(&self.buf);
        self.buf.clear();
        res
    }

    /// Writes what is buffered, flushes and returns the inner writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.drain()?;
        let mut out = self.out.take().expect("writer present until finish");
        out.flush()?;
        Ok(out)
    }
}

impl<W: Write> Drop for RowWriter<W> {
    fn drop(&mut self) {
        if self.out.is_some() && !self.buf.is_empty() {
            let _ = self.drain();
            let _ = self.out.as_mut().map(|o| o.flush());
        }
    }
}

/// Whether `a` and `b` name the same existing file: same canonical path, or (Unix) the same
/// device and inode, which also catches hard links. `false` when either does not exist.
pub fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else { return false };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if ma.dev() == mb.dev() && ma.ino() == mb.ino() {
            return true;
        }
    }
    let _ = (ma, mb);
    matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(ca), Ok(cb)) if ca == cb)
}

/// An output file that appears only when complete.
///
/// A regular file (or a new one) is written to a temporary file beside its target and renamed
/// over it by [`commit`](Self::commit); dropped uncommitted (an error mid-way), the temporary is
/// removed and the target is untouched. A symlink is followed (the link stays, its target is
/// replaced) and an existing target's permissions are kept. Something that is not a regular file
/// (`/dev/null`, a FIFO) is written directly.
pub struct OutputFile {
    file: Option<std::fs::File>,
    /// (temporary, target) while uncommitted; `None` when writing directly.
    rename: Option<(PathBuf, PathBuf)>,
}

impl OutputFile {
    /// Creates the output `path` for a run reading `input`; refuses when `path` is the input
    /// itself (same path, symlink or hard link to it), which would be replaced by the output.
    /// Only a regular input file is protected: `--input /dev/stdin --output /dev/stdout` on one
    /// terminal is the same device twice, and nothing to lose.
    pub fn create(path: &Path, input: &Path) -> Result<OutputFile, String> {
        let regular_input = std::fs::metadata(input).is_ok_and(|m| m.is_file());
        if regular_input && same_file(path, input) {
            return Err(format!(
                "{}: is the input file {}; refusing to overwrite the input (write the output elsewhere)",
                path.display(),
                input.display()
            ));
        }
        let io = |e: io::Error| format!("{}: {e}", path.display());
        let existing = std::fs::metadata(path).ok();
        if existing.as_ref().is_some_and(|m| !m.is_file()) {
            let file = std::fs::File::create(path).map_err(io)?;
            return Ok(OutputFile { file: Some(file), rename: None });
        }
        let target = if existing.is_some() { std::fs::canonicalize(path).map_err(io)? } else { path.to_path_buf() };
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = target.file_name().ok_or_else(|| format!("{}: not a file name", path.display()))?;
        let mut attempt = 0u32;
        let (tmp, file) = loop {
            let mut tmp_name = std::ffi::OsString::from(".");
            tmp_name.push(name);
            tmp_name.push(format!(".{}.{attempt}.tmp", std::process::id()));
            let tmp = dir.join(tmp_name);
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
                Ok(f) => break (tmp, f),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && attempt < 100 => attempt += 1,
                Err(e) => return Err(format!("{}: {e}", tmp.display())),
            }
        };
        if let Some(m) = existing {
            let _ = file.set_permissions(m.permissions());
        }
        Ok(OutputFile { file: Some(file), rename: Some((tmp, target)) })
    }

    /// Closes the file and puts it in place.
    pub fn commit(mut self) -> io::Result<()> {
        let file = self.file.take().expect("open until commit");
        drop(file);
        if let Some((tmp, target)) = self.rename.take()
            && let Err(e) = std::fs::rename(&tmp, &target)
        {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        Ok(())
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.as_mut().expect("open until commit").write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.file.as_mut().expect("open until commit").write_all(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.as_mut().expect("open until commit").flush()
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        self.file.take();
        if let Some((tmp, _)) = self.rename.take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(text: &str, required: &[&str]) -> Result<Vec<Vec<f64>>, ReadError> {
        let mut rd = RowReader::new(text.as_bytes(), required)?;
        let mut v = vec![0.0; rd.width()];
        let mut rows = Vec::new();
        while rd.read(&mut v)? {
            rows.push(v.clone());
        }
        Ok(rows)
    }

    #[test]
    fn columns_by_name_any_order_extras_ignored_cells_trimmed() {
        let rows = read_all(" b ,junk,a\n 2 ,x, 1e-3\u{a0}\n\n-0, ,NaN\n", &["a", "b"]).unwrap();
        assert_eq!(rows[0], [1e-3, 2.0]);
        assert!(rows[1][0].is_nan());
        assert_eq!(rows[1][1].to_bits(), (-0.0f64).to_bits());
        assert_eq!(rows.len(), 2, "blank lines are skipped");
    }

    #[test]
    fn errors_name_the_column_and_row() {
        let e = read_all("a,c\n1,2\n", &["a", "b"]).unwrap_err();
        assert_eq!(e.to_string(), "missing column `b`");
        let e = read_all("a,b,a\n1,2,3\n", &["b", "a"]).unwrap_err();
        assert!(matches!(e, ReadError::DuplicateColumn { column: 1, .. }));
        assert_eq!(e.to_string(), "column `a` appears twice in the header (fields 1 and 3)");
        let e = read_all("a,b\n1,2\n1, 2x \n", &["a", "b"]).unwrap_err();
        assert_eq!(e.to_string(), "row 2, column `b`: `2x` is not a number");
        let e = read_all("a,b\n1,2\n1\n", &["a"]).unwrap_err();
        assert!(matches!(e, ReadError::Record { row: 2, .. }), "{e}");
        assert!(e.to_string().contains("found record with 1 fields"), "{e}");
    }

    #[test]
    fn invalid_utf8_reads_as_csvs_own_error() {
        let text: &[u8] = b"a,b\n1,2\n1,\xff\n";
        let mut old = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text);
        let expect = old.records().nth(1).unwrap().unwrap_err().to_string();
        let mut rd = RowReader::new(text, &["a"]).unwrap();
        let mut v = [0.0];
        assert!(rd.read(&mut v).unwrap());
        let e = rd.read(&mut v).unwrap_err();
        assert_eq!(e.to_string(), format!("row 2: {expect}"));
    }

    #[test]
    fn each_row_is_the_read_loop_on_a_second_thread() {
        let n = 3 * CHUNK_ROWS + 17;
        let mut text = String::from("b,a\n");
        for i in 0..n {
            text += &format!("{},{}\n", i as f64 * 0.5, i);
        }
        let mut seen = Vec::new();
        let rows = RowReader::new(text.as_bytes(), &["a", "b"])
            .unwrap()
            .each_row(|r| {
                seen.push([r[0], r[1]]);
                Ok::<(), ()>(())
            })
            .unwrap();
        assert_eq!(rows, n);
        assert_eq!(seen, read_all(&text, &["a", "b"]).unwrap().iter().map(|r| [r[0], r[1]]).collect::<Vec<_>>());

        // A bad row: every row before it is handed over, then its error.
        let bad_row = 2 * CHUNK_ROWS + 5;
        let mut bad = String::from("b,a\n");
        for i in 0..n {
            bad += &if i == bad_row { "1,oops\n".to_string() } else { format!("{i},{i}\n") };
        }
        let mut count = 0;
        let e = RowReader::new(bad.as_bytes(), &["a"]).unwrap().each_row(|_| {
            count += 1;
            Ok::<(), ()>(())
        });
        let e = e.unwrap_err();
        assert!(matches!(&e, Stop::Read(ReadError::BadNumber { row, .. }) if *row == bad_row + 1), "{e:?}");
        assert_eq!(count, bad_row);

        // The caller stops: no deadlock, nothing after.
        let mut count = 0;
        let e = RowReader::new(text.as_bytes(), &["a"])
            .unwrap()
            .each_row(|_| {
                count += 1;
                if count == 5 { Err("enough") } else { Ok(()) }
            })
            .unwrap_err();
        assert!(matches!(e, Stop::Caller("enough")));
        assert_eq!(count, 5);

        // No required column: one call per row all the same.
        let rows = RowReader::new(text.as_bytes(), &[]).unwrap().each_row(|r| {
            assert!(r.is_empty());
            Ok::<(), ()>(())
        });
        assert_eq!(rows.unwrap(), n);
    }

    #[test]
    fn shortest_round_trip_output() {
        let mut w = RowWriter::new(Vec::new());
        w.header(&["x", "y", "s"]).unwrap();
        w.row(&[0.1, -0.0], &["ok"]).unwrap();
        w.row(&[f64::NAN, f64::NEG_INFINITY], &[]).unwrap();
        w.row(&[], &["a", "b"]).unwrap();
        let out = String::from_utf8(w.finish().unwrap()).unwrap();
        assert_eq!(out, "x,y,s\n0.1,-0.0,ok\nNaN,-inf\na,b\n");
    }

    #[test]
    fn an_uncommitted_output_leaves_the_target_alone() {
        let dir = std::env::temp_dir().join(format!("rowcsv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (input, out) = (dir.join("in.csv"), dir.join("out.csv"));
        std::fs::write(&input, "a\n1\n").unwrap();
        std::fs::write(&out, "before\n").unwrap();
        let mut f = OutputFile::create(&out, &input).unwrap();
        f.write_all(b"half").unwrap();
        drop(f);
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "before\n");
        let mut f = OutputFile::create(&out, &input).unwrap();
        f.write_all(b"after\n").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "after\n");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2, "no temporary left");
        assert!(OutputFile::create(&input, &input).is_err());
        assert!(OutputFile::create(&dir.join(".").join("in.csv"), &input).is_err());
        #[cfg(unix)]
        OutputFile::create(Path::new("/dev/null"), Path::new("/dev/null")).unwrap().commit().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
