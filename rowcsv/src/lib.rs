//! Row streaming shared by `ehs law` (sim) and `codegen eval`: a CSV of named `f64` columns in,
//! a CSV of `f64` (plus optional text cells) out, and an output file that is never the input and
//! never left half-written.
//!
//! Why a crate of its own: `codegen` is a build-dependency of `controller`, and `sim` depends on
//! `controller` but not on `codegen`. Putting this in `codegen` would make `sim` depend on the
//! whole generator (syn, quote, …) for the CSV code; putting it in `sim` would make the
//! generator depend on plotters. A leaf crate whose only dependencies are `csv`, `memchr` and
//! `ryu` (all already in the lock file) is the one place both tools can share without either.
//!
//! Speed: [`RowReader::map_rows`] splits, parses and maps blocks of rows on every core and writes
//! them in order (see `map.rs`; csv itself only where a block is not plain CSV), parsing only the
//! required cells with `str::parse::<f64>`; [`RowWriter`] and [`Line`] format with `ryu`
//! (shortest round-trip, 2.5× std's `Display` in `benches/csv.rs`). Nothing is allocated per
//! row. The text rules are those of the `csv::StringRecord` + `Trim::All` readers this replaces:
//! cells trimmed of Unicode whitespace, `str::parse::<f64>` (`fast-float2` was 1.4× faster on
//! these cells: not worth a second grammar), a row that is not UTF-8 reported with csv's own
//! message.

use std::fmt;
use std::io::{self, Read, Seek, SeekFrom, Write};

mod map;
mod summary;
pub use map::{Line, Parallel, RowMap, Stop};
pub use summary::StatusSummary;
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

/// Input buffer of the csv reader (csv's default is 8 KiB).
const READ_BUFFER: usize = 1 << 18;

/// How far the header line is looked for before the whole input is left to csv.
const HEADER_SEARCH: usize = 1 << 20;

fn csv_builder() -> csv::ReaderBuilder {
    // No csv trimming: `StringRecord::trim` allocates a new record per row. Cells are trimmed as
    // `str`s, which is what `Trim::All` did. Without it, `read_record` into a reused record
    // allocates nothing.
    let mut b = csv::ReaderBuilder::new();
    b.buffer_capacity(READ_BUFFER);
    b
}

/// Reads data rows, filling one `f64` per required column name.
///
/// Columns are found by name in the (trimmed) header: any order, extra columns ignored, a
/// required name present twice is an error. Cells of the required columns are trimmed and parsed
/// with `str::parse::<f64>` (so `NaN`, `inf`, `1e-3` are numbers); other cells are not looked at,
/// except that the whole row must be UTF-8, as with `csv::StringRecord`.
///
/// The rules are csv's (`csv::Reader` + `StringRecord` + `Trim::All`, which this replaces), and
/// [`read`](Self::read) is csv itself. [`map_rows`](Self::map_rows) cuts the input at line ends
/// into blocks that several threads split and parse without csv when a block is plain (UTF-8, no
/// quote, no carriage return, every row as wide as the header); at the first block that is not,
/// csv takes over at that exact byte, line and record, so rows, values and error messages are
/// those of the csv loop whatever the input (`tests/differential.rs` checks it).
pub struct RowReader<R: Read> {
    /// Field index of each required column.
    fields: Vec<usize>,
    names: Vec<String>,
    /// Fields of the header: csv requires every row to have as many.
    header_fields: usize,
    row: usize,
    src: Source<R>,
}

/// Where the rows come from.
enum Source<R: Read> {
    /// The header was parsed from `head` (input bytes `0..head.len()`); `data` holds the input
    /// bytes read after it, `input` the rest.
    Raw { head: Vec<u8>, data: Vec<u8>, input: R, eof: bool },
    /// csv reads everything from here on.
    Csv { rd: Box<csv::Reader<Replay<R>>>, rec: csv::StringRecord },
    /// Only while switching from `Raw` to `Csv`, or after an I/O error while doing so.
    Empty,
}

/// Where csv resumes: the input byte, line and record numbers that csv's own reader would hold
/// at that byte (after the header, record 1; lines count `\n` bytes from 1).
#[derive(Clone, Copy, Debug)]
struct Resume {
    byte: u64,
    line: u64,
    record: u64,
}

/// Bytes already read (`buf`), then the rest of the input: what csv reads when it takes over.
///
/// csv can only be told a position through `seek_raw`, which seeks its buffered reader; so this
/// reader supports exactly the seek that call makes after the header was read again from `buf`
/// (back by what csv had buffered, to the end of the header).
struct Replay<R> {
    buf: Vec<u8>,
    at: usize,
    rest: R,
    /// Whether `rest` has been read from (no seek is possible after that).
    past: bool,
    /// Hand out one byte only on the next read: after a seek, csv's core strips a UTF-8 BOM
    /// from the start of its first input as if it were the start of the file, unless that input
    /// is shorter than the BOM (csv-core 0.1's `strip_utf8_bom`).
    trickle: bool,
}

impl<R: Read> Read for Replay<R> {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        if self.at < self.buf.len() {
            let mut n = out.len().min(self.buf.len() - self.at);
            if std::mem::take(&mut self.trickle) {
                n = n.min(1);
            }
            out[..n].copy_from_slice(&self.buf[self.at..self.at + n]);
            self.at += n;
            return Ok(n);
        }
        let n = self.rest.read(out)?;
        self.past |= n > 0;
        Ok(n)
    }
}

impl<R> Seek for Replay<R> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let to = match pos {
            SeekFrom::Current(d) if !self.past => self.at as i64 + d,
            _ => -1,
        };
        if to < 0 || to as usize > self.buf.len() {
            return Err(io::Error::new(io::ErrorKind::Unsupported, "rowcsv: replay cannot seek there"));
        }
        self.at = to as usize;
        self.trickle = true;
        Ok(to as u64)
    }
}

/// The end (one past the `\n`) of the first line that has a byte other than `\r`, `\n`: the
/// header, since csv skips empty lines before it (and a UTF-8 BOM at the very start).
fn header_end(buf: &[u8]) -> Option<usize> {
    let bom = if buf.starts_with(b"\xef\xbb\xbf") { 3 } else { 0 };
    let first = bom + buf[bom..].iter().position(|&b| b != b'\n' && b != b'\r')?;
    memchr::memchr(b'\n', &buf[first..]).map(|i| first + i + 1)
}

/// Number of `\n` bytes in `b`.
fn newlines(b: &[u8]) -> u64 {
    memchr::memchr_iter(b'\n', b).count() as u64
}

/// Appends up to `n` more input bytes to `buf`; `Ok(false)` once the input has ended.
fn read_more(input: &mut impl Read, buf: &mut Vec<u8>, n: usize) -> io::Result<bool> {
    let got = input.by_ref().take(n as u64).read_to_end(buf)?;
    Ok(got == n)
}

impl<R: Read> RowReader<R> {
    /// Reads the header of `input` and locates the `required` columns (first problem in
    /// `required` order is reported).
    pub fn new(mut input: R, required: &[&str]) -> Result<Self, ReadError> {
        let mut buf = Vec::new();
        let mut more = true;
        let end = loop {
            if let Some(e) = header_end(&buf) {
                break Some(e);
            }
            if !more || buf.len() >= HEADER_SEARCH {
                break if more { None } else { Some(buf.len()) };
            }
            more = read_more(&mut input, &mut buf, 1 << 16).map_err(|e| ReadError::Header(e.to_string()))?;
        };
        // Without a quote, the header ends at its first line end, so csv parses it alone from
        // those bytes exactly as from the whole input; with one (a quoted field may span lines),
        // or no line end in sight, csv reads everything.
        let plain = end.filter(|&e| memchr::memchr(b'"', &buf[..e]).is_none());
        let (header, src) = match plain {
            Some(e) => {
                let mut hr = csv_builder().from_reader(&buf[..e]);
                let header = hr.headers().map_err(|e| ReadError::Header(e.to_string()))?.clone();
                let at = hr.position().byte() as usize;
                let data = buf.split_off(at);
                (header, Source::Raw { head: buf, data, input, eof: !more })
            }
            None => {
                let replay = Replay { buf, at: 0, rest: input, past: false, trickle: false };
                let mut rd = Box::new(csv_builder().from_reader(replay));
                let header = rd.headers().map_err(|e| ReadError::Header(e.to_string()))?.clone();
                (header, Source::Csv { rd, rec: csv::StringRecord::new() })
            }
        };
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
        Ok(RowReader { fields, names, header_fields: header.len(), row: 0, src })
    }

    /// Number of required columns (the length `read` expects).
    pub fn width(&self) -> usize {
        self.fields.len()
    }

    /// Data rows read so far (the 1-based number of the last row returned).
    pub fn row(&self) -> usize {
        self.row
    }

    /// Hands the rest of the input to csv: `buf` is the input from byte `at.byte` on, already
    /// read; `eof` whether that is all of it.
    fn hand_to_csv(
        &mut self,
        head: Vec<u8>,
        mut buf: Vec<u8>,
        mut input: R,
        eof: bool,
        at: Resume,
    ) -> Result<(), ReadError> {
        let row = self.row + 1;
        let fail = |e: io::Error| ReadError::Record { row, message: e.to_string() };
        // The seek below needs csv to have read the header from bytes already here.
        if buf.is_empty() && !eof {
            read_more(&mut input, &mut buf, 1 << 16).map_err(fail)?;
        }
        let mut all = head;
        all.extend_from_slice(&buf);
        let mut rd =
            Box::new(csv_builder().from_reader(Replay { buf: all, at: 0, rest: input, past: false, trickle: false }));
        let mut pos = csv::Position::new();
        pos.set_byte(at.byte).set_line(at.line).set_record(at.record);
        rd.seek_raw(SeekFrom::Current(0), pos).map_err(|e| ReadError::Record { row, message: e.to_string() })?;
        self.src = Source::Csv { rd, rec: csv::StringRecord::new() };
        Ok(())
    }

    /// Reads the next row into `out` (`out.len() == self.width()`, in `required` order).
    /// `Ok(false)` at the end of the input. This is csv's loop; [`map_rows`](Self::map_rows)
    /// gives the same rows faster.
    pub fn read(&mut self, out: &mut [f64]) -> Result<bool, ReadError> {
        assert_eq!(out.len(), self.fields.len(), "one value per required column");
        if matches!(self.src, Source::Raw { .. })
            && let Source::Raw { head, data, input, eof } = std::mem::replace(&mut self.src, Source::Empty)
        {
            let at = Resume { byte: head.len() as u64, line: 1 + newlines(&head), record: 1 };
            self.hand_to_csv(head, data, input, eof, at)?;
        }
        let Source::Csv { rd, rec } = &mut self.src else { return Ok(false) };
        let row = self.row + 1;
        match rd.read_record(rec) {
            Ok(false) => return Ok(false),
            Ok(true) => {}
            Err(e) => return Err(ReadError::Record { row, message: e.to_string() }),
        }
        self.row = row;
        for (k, (&i, v)) in self.fields.iter().zip(out.iter_mut()).enumerate() {
            let text = trim(rec.get(i).unwrap_or(""));
            match parse_f64(text) {
                Some(x) => *v = x,
                None => {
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

/// `str::parse::<f64>`, 1.2–1.4× faster: `fast-float2` (Eisel–Lemire with a big-decimal
/// fallback, correctly rounded like std) first, std itself for whatever that refuses. Both round
/// correctly, so an accepted text has the same value; fast-float2's grammar is std's (sign,
/// digits, point, exponent, `inf`/`infinity`/`nan` in any case), and test `parse_is_std` holds
/// it to that on random and edge texts, so what is accepted is std's choice too.
#[inline]
fn parse_f64(s: &str) -> Option<f64> {
    match fast_float2::parse::<f64, _>(s) {
        Ok(x) => Some(x),
        Err(_) => s.parse().ok(),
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

/// Appends `values` (shortest round-trip text), then `text` cells, comma-separated, and `\n`.
#[inline]
fn push_row(buf: &mut Vec<u8>, num: &mut ryu::Buffer, values: &[f64], text: &[&str]) {
    for (i, &v) in values.iter().enumerate() {
        if i > 0 {
            buf.push(b',');
        }
        buf.extend_from_slice(num.format(v).as_bytes());
    }
    for (i, t) in text.iter().enumerate() {
        if i > 0 || !values.is_empty() {
            buf.push(b',');
        }
        buf.extend_from_slice(t.as_bytes());
    }
    buf.push(b'\n');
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
        self.buf.push(b'\n');
        if self.buf.len() >= WRITE_BUFFER { self.drain() } else { Ok(()) }
    }

    /// Writes `values`, then `text` cells, comma-separated, one line.
    #[inline]
    pub fn row(&mut self, values: &[f64], text: &[&str]) -> io::Result<()> {
        push_row(&mut self.buf, &mut self.num, values, text);
        if self.buf.len() >= WRITE_BUFFER { self.drain() } else { Ok(()) }
    }

    /// Writes lines already formatted (by [`Line`]s).
    fn bytes(&mut self, lines: &[u8]) -> io::Result<()> {
        self.buf.extend_from_slice(lines);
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
                // Named by the output asked for, not the temporary beside it.
                Err(e) => return Err(format!("{}: {e}", path.display())),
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

    /// `parse_f64` accepts what std accepts, with std's bits (NaN: std's sign).
    #[test]
    fn parse_is_std() {
        let same = |s: &str| {
            let want =
                s.parse::<f64>().ok().map(|x| if x.is_nan() { (f64::NAN.copysign(x)).to_bits() } else { x.to_bits() });
            let got = parse_f64(s).map(|x| if x.is_nan() { (f64::NAN.copysign(x)).to_bits() } else { x.to_bits() });
            assert_eq!(got, want, "{s:?}");
        };
        for s in [
            "",
            "+",
            "-",
            ".",
            "e",
            "e5",
            "1e",
            "1e+",
            "1e-",
            "1.",
            ".5",
            "+.5",
            "-.5",
            "1.e5",
            ".e5",
            "00",
            "-0",
            "+0",
            "inf",
            "-inf",
            "+inf",
            "INF",
            "Infinity",
            "-infinity",
            "infinit",
            "infinityy",
            "infx",
            "nan",
            "NaN",
            "-nan",
            "+NAN",
            "nan(1)",
            "nana",
            "1_0",
            "0x10",
            "1e400",
            "-1e400",
            "1e-400",
            "2.4703282292062327e-324",
            "2.4703282292062328e-324",
            "1.7976931348623158e308",
            "1.7976931348623159e308",
            "4.9e-324",
            "1,5",
            " 1",
            "1 ",
            "１",
            "1e99999999999999999999",
            "0.000000000000000000000000000001e30",
            "123456789012345678901234567890",
            "9007199254740993",
            "9007199254740992.5",
            "1e0000000000000000000001",
        ] {
            same(s);
        }
        // Random texts over the number alphabet, and random values written several ways.
        let mut seed = 3u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            seed >> 33
        };
        let alphabet = b"0123456789.eE+-infatyINFATY x";
        for _ in 0..200_000 {
            let len = next() % 14;
            let s: String = (0..len).map(|_| alphabet[next() as usize % alphabet.len()] as char).collect();
            same(&s);
            let digits = 1 + next() % 25;
            let mut t: String = (0..digits).map(|_| char::from(b'0' + (next() % 10) as u8)).collect();
            if next() % 2 == 0 {
                let at = (next() % (digits + 1)) as usize;
                t.insert(at, '.');
            }
            if next() % 2 == 0 {
                t += &format!("e{}", next() as i64 % 700 - 350);
            }
            same(&t);
            let x = f64::from_bits(next() << 31 ^ next());
            same(&x.to_string());
            same(&format!("{x:e}"));
            same(&format!("{x:.3e}"));
            same(ryu::Buffer::new().format(x));
        }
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
