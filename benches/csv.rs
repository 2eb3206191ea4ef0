//! Row streaming of `ehs law` and `codegen eval`: rows/s through the library functions on
//! 100,000 in-memory rows of the paper model (output to `io::sink()`), plus the choice of float
//! formatter (ryu vs std `Display` vs the old `{:.16e}`). Run: `cargo bench --bench csv`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::io::Write;

/// `codegen eval`'s row loop, a module of the `codegen` binary.
#[path = "../codegen/src/eval_csv.rs"]
#[allow(dead_code)]
mod eval_csv;

const MODEL: &str = include_str!("../controller/models/ehs.model");
const ROWS: usize = 100_000;

/// ROWS rows as `sim/examples/law_rows.rs` writes them (points on the reference, the rest
/// scattered around the nominal values).
fn rows() -> Vec<u8> {
    let mut rng = StdRng::seed_from_u64(1);
    let mut out = sim::lawcsv::input_columns::<controller::Ehs>().join(",").into_bytes();
    out.push(b'\n');
    let nominal = [30.0, 2.0, 2.0, 4.63e5, 14.0, 420.0, 50.0, 1.325, 70.0, 1e4, 50.0, 150.0, 2000.0, 1.5e-4];
    let (a, w) = (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    for _ in 0..ROWS {
        let (s, c) = (w * rng.random_range(0.0..2.0f64)).sin_cos();
        let r = [a * s, a * w * c, -a * w * w * s, -a * w.powi(3) * c, a * w.powi(4) * s];
        let mut row = vec![
            r[0] + rng.random_range(-0.1..0.1),
            r[1] + rng.random_range(-1.0..1.0),
            rng.random_range(-30.0..30.0),
            rng.random_range(-0.1..0.1),
        ];
        row.extend(nominal.iter().map(|v| v * rng.random_range(0.5..1.5)));
        row.extend(r);
        let cells: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        writeln!(out, "{}", cells.join(",")).unwrap();
    }
    out
}

fn bench(c: &mut Criterion) {
    // criterion's charts use plotters' sans-serif family: register the embedded font.
    sim::plot::ensure_font().expect("embedded font registers");
    let input = rows();
    let d = codegen::Derived::from_source("ehs.model", MODEL).expect("paper model derives");
    let mut g = c.benchmark_group("csv rows");
    g.throughput(Throughput::Elements(ROWS as u64));
    g.sample_size(10);
    g.bench_function("ehs law (sim::lawcsv::run)", |b| {
        b.iter(|| sim::lawcsv::run::<controller::Ehs>(black_box(&input[..]), std::io::sink()).expect("rows"))
    });
    g.bench_function("codegen eval (EvalCsv)", |b| {
        b.iter(|| {
            eval_csv::EvalCsv::new(&d, black_box(&input[..])).expect("header").run(std::io::sink()).expect("rows")
        })
    });
    g.finish();

    // The formatter: 9 outputs per row; all three texts parse back to the same f64.
    let mut rng = StdRng::seed_from_u64(2);
    let values: Vec<f64> =
        (0..1000).map(|_| rng.random_range(-1e3..1e3) * 10f64.powi(rng.random_range(-6..6))).collect();
    let mut g = c.benchmark_group("format f64");
    g.throughput(Throughput::Elements(values.len() as u64));
    let mut buf = Vec::with_capacity(1 << 16);
    g.bench_function("ryu", |b| {
        let mut r = ryu::Buffer::new();
        b.iter(|| {
            buf.clear();
            for &v in &values {
                buf.extend_from_slice(r.format(black_box(v)).as_bytes());
                buf.push(b',');
            }
            buf.len()
        })
    });
    g.bench_function("std Display {}", |b| {
        b.iter(|| {
            buf.clear();
            for &v in &values {
                write!(buf, "{},", black_box(v)).unwrap();
            }
            buf.len()
        })
    });
    g.bench_function("old {:.16e}", |b| {
        b.iter(|| {
            buf.clear();
            for &v in &values {
                write!(buf, "{:.16e},", black_box(v)).unwrap();
            }
            buf.len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
