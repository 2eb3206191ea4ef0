//! [`RowReader::map_rows`]: rows parsed and mapped on several threads, written in order.
//!
//! The calling thread reads the input in blocks cut at line ends, hands each block to the next
//! free worker, and writes the workers' output blocks in input order. A worker checks that its
//! block is plain (UTF-8, no `"`, no `\r`: then a row is a line and a field what lies between
//! commas, exactly as csv splits it), splits it with `memchr`, parses the required cells with
//! `str::parse::<f64>`, and calls the [`RowMap`] on each row. What a plain block cannot settle —
//! a quote, a carriage return, invalid UTF-8, a row whose width differs from the header's — is
//! left to csv: the block's worker stops at that row, and csv takes over at its byte, line and
//! record number, so that every later row and every error message is csv's own. A bad number
//! in a plain block is reported as [`read`](RowReader::read) reports it.

use super::{ReadError, Resume, RowReader, RowWriter, Source, newlines, parse_f64, read_more, trim};
use std::collections::{BTreeMap, VecDeque};
use std::io::{self, Read, Write};
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, Sender, SyncSender, channel, sync_channel};

/// What [`RowReader::map_rows`] does with each row, on several threads at once.
pub trait RowMap: Sync {
    /// A thread's working memory, made once per thread and reused for every row it maps.
    type Scratch;
    /// What a run of consecutive rows adds up to (counts, the first bad row); runs are merged in
    /// input order with [`merge`](Self::merge).
    type Tally: Send + Default;
    /// New working memory for one thread.
    fn scratch(&self) -> Self::Scratch;
    /// Maps one row: `row` is its 0-based index within `tally`'s run, `cells` the required
    /// values in `required` order. Writes exactly one output line with `line`.
    fn row(&self, scratch: &mut Self::Scratch, tally: &mut Self::Tally, row: usize, cells: &[f64], line: &mut Line<'_>);
    /// Adds `later`, the run that starts `offset` rows after the start of `into`'s, to `into`.
    fn merge(&self, into: &mut Self::Tally, later: Self::Tally, offset: usize);
}

/// One output line being written by a [`RowMap`].
pub struct Line<'a> {
    buf: &'a mut Vec<u8>,
    num: &'a mut ryu::Buffer,
}

impl Line<'_> {
    /// Writes `values` (shortest round-trip text), then `text` cells, comma-separated, and ends
    /// the line, as [`RowWriter::row`].
    #[inline]
    pub fn write(&mut self, values: &[f64], text: &[&str]) {
        super::push_row(self.buf, self.num, values, text);
    }
}

/// How [`RowReader::map_rows`] shares out the work.
#[derive(Clone, Debug)]
pub struct Parallel {
    /// Threads that split, parse and map rows; the calling thread reads and writes. `0` counts
    /// as 1. Default: the machine's available parallelism, at most 8.
    pub jobs: usize,
    /// Input bytes per block handed to a thread (extended to the next line end). `0` counts as
    /// 1. Default: 256 KiB, about 600 rows of the paper model.
    pub block_bytes: usize,
}

impl Default for Parallel {
    fn default() -> Self {
        let jobs = std::thread::available_parallelism().map_or(1, |n| n.get()).min(8);
        Parallel { jobs, block_bytes: 1 << 18 }
    }
}

/// Why [`RowReader::map_rows`] stopped early. Every row before the one that stopped it was
/// mapped and written, in order.
#[derive(Debug)]
pub enum Stop {
    /// A row or cell that could not be read.
    Read(ReadError),
    /// Writing the output.
    Write(io::Error),
}

/// A block of input lines for a worker, and its output buffer to fill.
struct Job {
    seq: u64,
    input: Vec<u8>,
    output: Vec<u8>,
}

/// How a worker's block ended.
enum Outcome {
    /// Every row mapped.
    Done,
    /// The row after the mapped ones has a required cell that is not a number.
    Bad { column: usize, text: String },
    /// csv must read from just past the last row mapped (where csv's own reader would stand:
    /// in this block, or in an earlier one when only empty lines came since).
    Csv,
}

/// A worker's block, mapped.
struct Mapped<T> {
    seq: u64,
    input: Vec<u8>,
    output: Vec<u8>,
    rows: usize,
    /// Just past the line end of the last row mapped: (byte in the block, `\n`s before it).
    last: Option<(usize, u64)>,
    tally: T,
    outcome: Outcome,
}

/// What the calling thread hands csv when a block is not plain: the input from `at` on, the
/// part already read in `buf`.
struct Handover<R> {
    buf: Vec<u8>,
    input: R,
    eof: bool,
    at: Resume,
}

/// The header's shape, shared by the workers.
struct Shape<'a> {
    fields: &'a [usize],
    header_fields: usize,
    /// For each header field, the required column it fills (`usize::MAX`: none).
    column: Vec<usize>,
}

/// A worker's own buffers.
struct Mem {
    cells: Vec<f64>,
    /// End of each field of the current line (byte index into the block).
    ends: Vec<usize>,
    num: ryu::Buffer,
}

impl<R: Read> RowReader<R> {
    /// Calls `map` on every row, on [`Parallel::jobs`] threads, and writes the lines it makes to
    /// `out` in input order; returns the number of rows and their merged tally. The rows, their
    /// values and the error that ends them are those of a [`read`](Self::read) loop: on an error,
    /// every row before it has been mapped and written (the tally is dropped).
    pub fn map_rows<M: RowMap, W: Write>(
        mut self,
        map: &M,
        out: &mut RowWriter<W>,
        par: &Parallel,
    ) -> Result<(usize, M::Tally), Stop> {
        let mut total = M::Tally::default();
        let mut rows = 0;
        if matches!(self.src, Source::Raw { .. })
            && let Source::Raw { head, data, input, eof } = std::mem::replace(&mut self.src, Source::Empty)
        {
            let at = Resume { byte: head.len() as u64, line: 1 + newlines(&head), record: 1 };
            let mut column = vec![usize::MAX; self.header_fields];
            for (k, &f) in self.fields.iter().enumerate() {
                column[f] = k;
            }
            let shape = Shape { fields: &self.fields, header_fields: self.header_fields, column };
            match map_blocks(map, &shape, &self.names, out, par, &mut total, &mut rows, at, data, input, eof)? {
                None => return Ok((rows, total)),
                Some(h) => {
                    self.row = rows;
                    self.hand_to_csv(head, h.buf, h.input, h.eof, h.at).map_err(Stop::Read)?;
                }
            }
        }
        // csv, one row at a time on this thread.
        let mut scratch = map.scratch();
        let mut tally = M::Tally::default();
        let mut cells = vec![0.0; self.width()];
        let (mut buf, mut num) = (Vec::new(), ryu::Buffer::new());
        let mut n = 0;
        let res = loop {
            match self.read(&mut cells) {
                Ok(true) => {}
                Ok(false) => break Ok(()),
                Err(e) => break Err(Stop::Read(e)),
            }
            map.row(&mut scratch, &mut tally, n, &cells, &mut Line { buf: &mut buf, num: &mut num });
            n += 1;
            if buf.len() >= 1 << 16 {
                out.bytes(&buf).map_err(Stop::Write)?;
                buf.clear();
            }
        };
        out.bytes(&buf).map_err(Stop::Write)?;
        res?;
        map.merge(&mut total, tally, rows);
        Ok((rows + n, total))
    }
}

/// The parallel part of [`RowReader::map_rows`]: `Ok(None)` when every row was mapped, the
/// handover to csv when a block was not plain.
#[allow(clippy::too_many_arguments)]
fn map_blocks<M: RowMap, R: Read, W: Write>(
    map: &M,
    shape: &Shape<'_>,
    names: &[String],
    out: &mut RowWriter<W>,
    par: &Parallel,
    total: &mut M::Tally,
    rows: &mut usize,
    at: Resume,
    data: Vec<u8>,
    input: R,
    eof: bool,
) -> Result<Option<Handover<R>>, Stop> {
    let jobs = par.jobs.max(1);
    let (job_tx, job_rx) = sync_channel::<Job>(2 * jobs + 1);
    let job_rx = Mutex::new(job_rx);
    std::thread::scope(|scope| {
        let (done_tx, done_rx) = channel::<Mapped<M::Tally>>();
        for _ in 0..jobs {
            let (done_tx, job_rx) = (done_tx.clone(), &job_rx);
            scope.spawn(move || worker(map, shape, job_rx, done_tx));
        }
        drop(done_tx);
        // Owns `job_tx`: returning drops it, which ends the workers.
        let feed = Feed { input, data, eof, block: par.block_bytes.max(1), at };
        drive(map, names, out, jobs, total, rows, feed, job_tx, done_rx)
    })
}

/// The calling thread's reading state.
struct Feed<R> {
    input: R,
    /// Input read but not yet handed out (the start of a line).
    data: Vec<u8>,
    eof: bool,
    block: usize,
    /// Input position of `data`'s first byte.
    at: Resume,
}

impl<R: Read> Feed<R> {
    /// Fills `out` (empty) with the next block: whole lines, at least `block` bytes unless the
    /// input ends first. Empty when nothing is left.
    fn cut(&mut self, out: &mut Vec<u8>) -> io::Result<()> {
        std::mem::swap(out, &mut self.data);
        let mut checked = 0;
        loop {
            if out.len() >= self.block || self.eof {
                match memchr::memrchr(b'\n', &out[checked..]) {
                    Some(i) => {
                        let end = checked + i + 1;
                        self.data.extend_from_slice(&out[end..]);
                        out.truncate(end);
                        return Ok(());
                    }
                    None if self.eof => return Ok(()),
                    // A line longer than a block: read on.
                    None => checked = out.len(),
                }
            }
            let want = self.block.saturating_sub(out.len()).max(self.block / 4).max(1);
            self.eof = !read_more(&mut self.input, out, want)?;
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn drive<M: RowMap, R: Read, W: Write>(
    map: &M,
    names: &[String],
    out: &mut RowWriter<W>,
    jobs: usize,
    total: &mut M::Tally,
    rows: &mut usize,
    mut feed: Feed<R>,
    job_tx: SyncSender<Job>,
    done_rx: Receiver<Mapped<M::Tally>>,
) -> Result<Option<Handover<R>>, Stop> {
    let limit = 2 * jobs + 1;
    // Input position of each block handed out and not yet written, oldest first.
    let mut flight: VecDeque<Resume> = VecDeque::with_capacity(limit);
    let mut parked: BTreeMap<u64, Mapped<M::Tally>> = BTreeMap::new();
    let mut free: Vec<(Vec<u8>, Vec<u8>)> = Vec::new();
    let (mut sent, mut next) = (0u64, 0u64);
    let mut failed: Option<io::Error> = None;
    // Input position just past the last row mapped, where csv would resume.
    let mut tail = feed.at;
    // The next block in order, waiting for workers as needed; `None` only if a worker panicked
    // (which `thread::scope` then raises).
    let take = |seq: u64, parked: &mut BTreeMap<u64, Mapped<M::Tally>>| loop {
        if let Some(m) = parked.remove(&seq) {
            return Some(m);
        }
        let m = done_rx.recv().ok()?;
        parked.insert(m.seq, m);
    };
    loop {
        while flight.len() < limit && failed.is_none() && !(feed.eof && feed.data.is_empty()) {
            let (mut input, output) = free.pop().unwrap_or_default();
            input.clear();
            if let Err(e) = feed.cut(&mut input) {
                failed = Some(e);
                break;
            }
            if input.is_empty() {
                break;
            }
            flight.push_back(feed.at);
            feed.at.byte += input.len() as u64;
            feed.at.line += newlines(&input);
            if job_tx.send(Job { seq: sent, input, output }).is_err() {
                return Ok(None);
            }
            sent += 1;
        }
        let Some(start) = flight.pop_front() else { break };
        let Some(m) = take(next, &mut parked) else { return Ok(None) };
        next += 1;
        out.bytes(&m.output).map_err(Stop::Write)?;
        map.merge(total, m.tally, *rows);
        *rows += m.rows;
        if let Some((byte, lines)) = m.last {
            tail = Resume { byte: start.byte + byte as u64, line: start.line + lines, record: 0 };
        }
        match m.outcome {
            Outcome::Done => free.push((m.input, m.output)),
            Outcome::Bad { column, text } => {
                let name = names[column].clone();
                return Err(Stop::Read(ReadError::BadNumber { row: *rows + 1, column, name, text }));
            }
            Outcome::Csv => {
                let at = Resume { record: *rows as u64 + 1, ..tail };
                // The rest of the input in order: from `tail` (in this block, or the empty lines
                // before it), the blocks still with the workers, what was read after them.
                let mut buf = if at.byte >= start.byte {
                    m.input[(at.byte - start.byte) as usize..].to_vec()
                } else {
                    let mut b = vec![b'\n'; (start.byte - at.byte) as usize];
                    b.extend_from_slice(&m.input);
                    b
                };
                for seq in next..sent {
                    let Some(later) = take(seq, &mut parked) else { return Ok(None) };
                    buf.extend_from_slice(&later.input);
                }
                buf.extend_from_slice(&feed.data);
                return Ok(Some(Handover { buf, input: feed.input, eof: feed.eof, at }));
            }
        }
    }
    match failed {
        // csv's message for an I/O error is the error's own.
        Some(e) => Err(Stop::Read(ReadError::Record { row: *rows + 1, message: e.to_string() })),
        None => Ok(None),
    }
}

fn worker<M: RowMap>(map: &M, shape: &Shape<'_>, jobs: &Mutex<Receiver<Job>>, done: Sender<Mapped<M::Tally>>) {
    let mut scratch = map.scratch();
    let mut mem = Mem {
        cells: vec![0.0; shape.fields.len()],
        ends: Vec::with_capacity(shape.header_fields + 1),
        num: ryu::Buffer::new(),
    };
    loop {
        // A poisoned lock only means another worker panicked holding it; the receiver is fine.
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(p) => p.into_inner().recv(),
        };
        let Ok(mut job) = job else { break };
        job.output.clear();
        let mut tally = M::Tally::default();
        let (rows, last, outcome) =
            map_block(map, shape, &mut scratch, &mut mem, &mut tally, &job.input, &mut job.output);
        let m = Mapped { seq: job.seq, input: job.input, output: job.output, rows, last, tally, outcome };
        if done.send(m).is_err() {
            break;
        }
    }
}

/// Maps the rows of one block (whole lines); returns how many, where the last one ended (see
/// [`Mapped::last`]) and how the block ended.
///
/// A line is first walked field by field ([`walk`]); a line the walk cannot settle (a cell with
/// spaces, one that is not a number, a wrong width) is split and parsed as [`read`] does, which
/// also picks the error csv or `read` would report first.
fn map_block<M: RowMap>(
    map: &M,
    shape: &Shape<'_>,
    scratch: &mut M::Scratch,
    mem: &mut Mem,
    tally: &mut M::Tally,
    block: &[u8],
    output: &mut Vec<u8>,
) -> (usize, Option<(usize, u64)>, Outcome) {
    if memchr::memchr2(b'"', b'\r', block).is_some() {
        return (0, None, Outcome::Csv);
    }
    let Ok(text) = std::str::from_utf8(block) else { return (0, None, Outcome::Csv) };
    let (mut rows, mut at, mut lines, mut last) = (0, 0, 0u64, None);
    while at < block.len() {
        if block[at] == b'\n' {
            // csv skips empty lines.
            at += 1;
            lines += 1;
            continue;
        }
        let end = match walk(shape, block, at, &mut mem.cells) {
            Some(end) => end,
            None => {
                let end = memchr::memchr(b'\n', &block[at..]).map_or(block.len(), |i| at + i);
                mem.ends.clear();
                for c in memchr::memchr_iter(b',', &block[at..end]) {
                    mem.ends.push(at + c);
                    if mem.ends.len() >= shape.header_fields {
                        break;
                    }
                }
                mem.ends.push(end);
                if mem.ends.len() != shape.header_fields {
                    return (rows, last, Outcome::Csv);
                }
                for (k, &f) in shape.fields.iter().enumerate() {
                    let from = if f == 0 { at } else { mem.ends[f - 1] + 1 };
                    let cell = trim(&text[from..mem.ends[f]]);
                    match parse_f64(cell) {
                        Some(x) => mem.cells[k] = x,
                        None => return (rows, last, Outcome::Bad { column: k, text: cell.to_string() }),
                    }
                }
                end
            }
        };
        map.row(scratch, tally, rows, &mem.cells, &mut Line { buf: output, num: &mut mem.num });
        rows += 1;
        lines += (end < block.len()) as u64;
        at = (end + 1).min(block.len());
        last = Some((at, lines));
    }
    (rows, last, Outcome::Done)
}

/// The usual line, in one pass: each required cell parsed where it starts (`fast-float2`'s
/// partial parse, which also finds where it ends), each other cell skipped to its separator.
/// Returns the line's end (its `\n`, or the block's end) when every required cell was a number
/// followed directly by its separator and the line has the header's width; `None` sends the
/// line to the careful path. A cell the partial parse reads up to its separator is the whole
/// trimmed cell, and fast-float2 accepts it, so its value is [`parse_f64`]'s.
#[inline]
fn walk(shape: &Shape<'_>, block: &[u8], mut at: usize, cells: &mut [f64]) -> Option<usize> {
    let n = shape.header_fields;
    for f in 0..n {
        let sep = if f + 1 == n { b'\n' } else { b',' };
        let k = shape.column[f];
        let stop = if k == usize::MAX {
            at + memchr::memchr2(b',', b'\n', &block[at..]).unwrap_or(block.len() - at)
        } else {
            let (x, used) = fast_float2::parse_partial::<f64, _>(&block[at..]).ok()?;
            cells[k] = x;
            at + used
        };
        match block.get(stop) {
            Some(&b) if b == sep => {}
            None if f + 1 == n => return Some(stop),
            _ => return None,
        }
        if f + 1 == n {
            return Some(stop);
        }
        at = stop + 1;
    }
    None
}
