//! `RowReader::map_rows` (blocks on several threads, csv only where a block is not plain) and
//! `RowReader::read` against the csv loop they replace, written here from the csv crate alone:
//! on thousands of generated inputs — plain, and mutated with quotes, carriage returns, stray
//! commas and line ends, invalid UTF-8, bad numbers — with blocks from 1 byte up, the rows, their
//! values and the error that ends them must be the reference's, byte for byte.

use rowcsv::{Line, Parallel, ReadError, RowMap, RowReader, RowWriter, Stop};

/// The rows (value bits) and the error message of the reference loop, the one `RowReader` was
/// before blocks and threads: `csv::Reader` over the whole input, `StringRecord`s, header names
/// and cells trimmed as `str`s, `str::parse::<f64>`.
fn reference(input: &[u8], required: &[&str]) -> (Vec<Vec<u64>>, Option<String>) {
    let mut rd = csv::ReaderBuilder::new().from_reader(input);
    let header = match rd.headers() {
        Ok(h) => h.clone(),
        Err(e) => return (vec![], Some(e.to_string())),
    };
    let mut fields = vec![];
    for name in required {
        let at: Vec<usize> = header.iter().enumerate().filter(|(_, h)| h.trim() == *name).map(|(i, _)| i).collect();
        match at[..] {
            [] => return (vec![], Some(format!("missing column `{name}`"))),
            [i] => fields.push(i),
            [i, j, ..] => {
                return (
                    vec![],
                    Some(format!("column `{name}` appears twice in the header (fields {} and {})", i + 1, j + 1)),
                );
            }
        }
    }
    let mut rows = vec![];
    for (n, rec) in rd.records().enumerate() {
        let row = n + 1;
        let rec = match rec {
            Ok(r) => r,
            Err(e) => return (rows, Some(format!("row {row}: {e}"))),
        };
        let mut v = vec![];
        for (&i, name) in fields.iter().zip(required) {
            let text = rec.get(i).unwrap_or("").trim();
            match text.parse::<f64>() {
                Ok(x) => v.push(x.to_bits()),
                Err(_) => return (rows, Some(format!("row {row}, column `{name}`: `{text}` is not a number"))),
            }
        }
        rows.push(v);
    }
    (rows, None)
}

fn via_read(input: &[u8], required: &[&str]) -> (Vec<Vec<u64>>, Option<String>) {
    let mut rd = match RowReader::new(input, required) {
        Ok(r) => r,
        Err(e) => return (vec![], Some(e.to_string())),
    };
    let mut v = vec![0.0; rd.width()];
    let mut rows = vec![];
    loop {
        match rd.read(&mut v) {
            Ok(true) => rows.push(v.iter().map(|x| x.to_bits()).collect()),
            Ok(false) => return (rows, None),
            Err(e) => return (rows, Some(e.to_string())),
        }
    }
}

/// Writes each row's values; the tally lists the row indices it saw, to check the merge.
struct Echo;

impl RowMap for Echo {
    type Scratch = ();
    type Tally = Vec<usize>;
    fn scratch(&self) {}
    fn row(&self, _: &mut (), tally: &mut Vec<usize>, row: usize, cells: &[f64], line: &mut Line<'_>) {
        tally.push(row);
        line.write(cells, &["."]);
    }
    fn merge(&self, into: &mut Vec<usize>, later: Vec<usize>, offset: usize) {
        into.extend(later.into_iter().map(|r| r + offset));
    }
}

fn via_map(input: &[u8], required: &[&str], par: &Parallel) -> (Vec<Vec<u64>>, Option<String>) {
    let rd = match RowReader::new(input, required) {
        Ok(r) => r,
        Err(e) => return (vec![], Some(e.to_string())),
    };
    let mut out = RowWriter::new(Vec::new());
    let res = rd.map_rows(&Echo, &mut out, par);
    let text = String::from_utf8(out.finish().unwrap()).unwrap();
    let rows: Vec<Vec<u64>> = text
        .lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.last(), Some(&"."), "one whole line per row: {l:?}");
            cells[..cells.len() - 1].iter().map(|c| c.parse::<f64>().unwrap().to_bits()).collect()
        })
        .collect();
    match res {
        Ok((n, tally)) => {
            assert_eq!(n, rows.len());
            assert_eq!(tally, (0..n).collect::<Vec<_>>(), "tallies merged in row order");
            (rows, None)
        }
        Err(Stop::Read(e)) => (rows, Some(e.to_string())),
        Err(Stop::Write(e)) => panic!("writing to a Vec: {e}"),
    }
}

/// NaN's bits are not kept by text; compare NaN as NaN.
fn canonical(rows: Vec<Vec<u64>>) -> Vec<Vec<u64>> {
    let nan = f64::NAN.to_bits();
    rows.into_iter()
        .map(|r| r.into_iter().map(|b| if f64::from_bits(b).is_nan() { nan } else { b }).collect())
        .collect()
}

/// A fixed stream of cases (seeded `StdRng`).
struct Rng(rand::rngs::StdRng);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(rand::SeedableRng::seed_from_u64(seed))
    }
    fn below(&mut self, n: usize) -> usize {
        rand::Rng::random_range(&mut self.0, 0..n)
    }
    fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
        xs[self.below(xs.len())]
    }
}

const CELLS: &[&str] = &[
    "0",
    "1.5",
    "-2e-3",
    "1e300",
    "NaN",
    "inf",
    "-inf",
    " 7 ",
    "\t8",
    "9\u{a0}",
    "0.1",
    "-0",
    "+3",
    ".5",
    "5.",
    "123456789.123456789",
    "2.2250738585072014e-308",
    "4.9e-324",
    "1e400",
];
const BAD: &[&str] = &["x", "", "1e", "--1", "1,5", "nan nan", "0x10", "1.2.3"];
const NOISE: &[&[u8]] =
    &[b"\"", b"\r", b"\n", b",", b"\xff", b"\xc3\xa9", b" ", b"\r\n", b"\n\n", b"\"a\nb\"", b"x", b"\xef\xbb\xbf"];

/// A header with the required names among others (shuffled), then rows.
fn plain(rng: &mut Rng, required: &[&str]) -> Vec<u8> {
    let mut names: Vec<String> = required.iter().map(|s| s.to_string()).collect();
    for k in 0..rng.below(3) {
        names.push(format!("extra{k}"));
    }
    for i in (1..names.len()).rev() {
        names.swap(i, rng.below(i + 1));
    }
    let mut text = String::new();
    if rng.below(8) == 0 {
        text.push('\n');
    }
    text += &names
        .iter()
        .map(|n| if rng.below(6) == 0 { format!(" {n} ") } else { n.clone() })
        .collect::<Vec<_>>()
        .join(",");
    text.push('\n');
    for _ in 0..rng.below(30) {
        let cells: Vec<String> = names
            .iter()
            .map(|_| if rng.below(40) == 0 { rng.pick(BAD).to_string() } else { rng.pick(CELLS).to_string() })
            .collect();
        text += &cells.join(",");
        text.push('\n');
        if rng.below(10) == 0 {
            text.push('\n');
        }
    }
    if rng.below(4) == 0 {
        text.pop();
    }
    text.into_bytes()
}

fn mutate(rng: &mut Rng, mut bytes: Vec<u8>) -> Vec<u8> {
    for _ in 0..rng.below(3) + 1 {
        let at = rng.below(bytes.len() + 1);
        match rng.below(3) {
            0 if at < bytes.len() => {
                bytes.remove(at);
            }
            _ => {
                let noise = NOISE[rng.below(NOISE.len())];
                bytes.splice(at..at, noise.iter().copied());
            }
        }
    }
    bytes
}

fn check(input: &[u8], required: &[&str], par: &Parallel) {
    let want = reference(input, required);
    let want = (canonical(want.0), want.1);
    let shown = String::from_utf8_lossy(input);
    let read = via_read(input, required);
    assert_eq!((canonical(read.0), read.1), want, "read() on {shown:?}");
    let map = via_map(input, required, par);
    assert_eq!((canonical(map.0), map.1), want, "map_rows({par:?}) on {shown:?}");
}

#[test]
fn map_rows_and_read_are_the_csv_loop_on_generated_inputs() {
    // The long run: `ROWCSV_CASES=1000000 ROWCSV_SEED=2 cargo test --release -p rowcsv --test differential`.
    let cases: usize = std::env::var("ROWCSV_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(4000);
    let mut rng = Rng::new(std::env::var("ROWCSV_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(7));
    let requireds: [&[&str]; 4] = [&["a", "b"], &["b"], &["a", "b", "c"], &[]];
    let (mut plain_cases, mut mutated) = (0, 0);
    for case in 0..cases {
        let required = requireds[case % requireds.len()];
        let mut input = plain(&mut rng, required);
        if rng.below(2) == 0 {
            input = mutate(&mut rng, input);
            mutated += 1;
        } else {
            plain_cases += 1;
        }
        let par = Parallel { jobs: 1 + rng.below(3), block_bytes: [1, 2, 7, 30, 100, 1 << 18][rng.below(6)] };
        check(&input, required, &par);
    }
    assert!(plain_cases > cases / 4 && mutated > cases / 4);
}

#[test]
fn edge_inputs() {
    let par = Parallel { jobs: 2, block_bytes: 3 };
    for input in [
        &b""[..],
        b"\n\n",
        b"a,b",
        b"a,b\n",
        b"a,b\r\n1,2\r\n3,4",
        b"\r\na,b\n1,2\n",
        b"a,b\r1,2\r\n",
        b"\"a\",b\n1,2\n",
        b"\"a\nx\",b\n1,2\n",
        b"a,b\n1,2\n\"3\",4\n5,6\n",
        b"a,b\n1,2\n3\n5,6\n",
        b"a,b\n1,2\n3,4,5\n",
        b"a,b\n1,\xff\n",
        b"a,\xffb\n1,2\n",
        b"\xef\xbb\xbfa,b\n1,2\n",
        b"a,a\n1,2\n",
        b"b,c\n1,2\n",
        b"a,b\n,\n",
        b"a,b\n 1 , 2 \n",
    ] {
        for required in [&["a", "b"][..], &["b"], &[]] {
            check(input, required, &par);
            check(input, required, &Parallel { jobs: 1, block_bytes: 1 << 18 });
        }
    }
}

#[test]
fn a_long_input_through_several_workers_keeps_its_order() {
    let n = 50_000;
    let mut text = String::from("b,a\n");
    for i in 0..n {
        text += &format!("{},{}\n", i as f64 * 0.5, i);
    }
    let par = Parallel { jobs: 3, block_bytes: 4096 };
    let (rows, err) = via_map(text.as_bytes(), &["a", "b"], &par);
    assert_eq!(err, None);
    assert_eq!(rows.len(), n);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!([f64::from_bits(r[0]), f64::from_bits(r[1])], [i as f64, i as f64 * 0.5]);
    }
    // A quote half-way: csv takes over there; the rows are still all there, in order.
    let half = text.len() / 2;
    let cut = half + text[half..].find('\n').unwrap() + 1;
    let quoted = format!("{}\"1\",2\n{}", &text[..cut], &text[cut..]);
    check(quoted.as_bytes(), &["a", "b"], &par);
    // A bad number late in the input: every row before it, then its error.
    let bad = format!("{}x,1\n{}", &text[..cut], &text[cut..]);
    let before = text[..cut].matches('\n').count() - 1;
    let (rows, err) = via_map(bad.as_bytes(), &["a", "b"], &par);
    assert_eq!(rows.len(), before);
    assert_eq!(err.unwrap(), format!("row {}, column `b`: `x` is not a number", before + 1));
}

/// The error type stays matchable by kind.
#[test]
fn a_bad_number_is_a_bad_number() {
    let rd = RowReader::new(&b"a\n1\nz\n"[..], &["a"]).unwrap();
    let err = rd.map_rows(&Echo, &mut RowWriter::new(std::io::sink()), &Parallel::default()).unwrap_err();
    assert!(matches!(err, Stop::Read(ReadError::BadNumber { row: 2, column: 0, .. })), "{err:?}");
}
