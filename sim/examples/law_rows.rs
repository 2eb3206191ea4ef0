//! Writes N random input rows of the paper model (`controller/models/ehs.model`) as CSV on
//! stdout, for `ehs law` and `codegen eval`: points on the paper's reference trajectory with the
//! state, estimates, constants and gains scattered around their nominal values (seeded, so the
//! same N gives the same file).
//!
//! `cargo run --release -p sim --example law_rows -- 1000000 > rows.csv`

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::io::Write;

fn main() {
    let n: usize = std::env::args().nth(1).map_or(1000, |a| a.parse().expect("row count"));
    let seed: u64 = std::env::args().nth(2).map_or(1, |a| a.parse().expect("seed"));
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = std::io::BufWriter::with_capacity(1 << 20, std::io::stdout().lock());
    let names = [
        "x1", "x2", "x3", "x4", "wa", "wb", "wc", "pa", "pb", "pc", "ra", "rb", "Ps", "a", "rho1", "rho2", "rho3",
        "rho4", "r0", "r1", "r2", "r3", "r4",
    ];
    writeln!(out, "{}", names.join(",")).unwrap();
    let nominal = [30.0, 2.0, 2.0, 4.63e5, 14.0, 420.0, 50.0, 1.325, 70.0, 1e4, 50.0, 150.0, 2000.0, 1.5e-4];
    let (a, w) = (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    let mut row = [0.0f64; 23];
    for _ in 0..n {
        let t: f64 = rng.random_range(0.0..2.0);
        let (s, c) = (w * t).sin_cos();
        let r = [a * s, a * w * c, -a * w * w * s, -a * w.powi(3) * c, a * w.powi(4) * s];
        row[0] = r[0] + rng.random_range(-0.1..0.1);
        row[1] = r[1] + rng.random_range(-1.0..1.0);
        row[2] = rng.random_range(-30.0..30.0);
        row[3] = rng.random_range(-0.1..0.1);
        for (k, v) in nominal.iter().enumerate() {
            row[4 + k] = v * rng.random_range(0.5..1.5);
        }
        row[18..].copy_from_slice(&r);
        let cells: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        writeln!(out, "{}", cells.join(",")).unwrap();
    }
    out.flush().unwrap();
}
