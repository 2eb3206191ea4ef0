//! One `generate_source` of the paper model, for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/generate_ehs`.
fn main() {
    let src = include_str!("../../controller/models/ehs.model");
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1);
    for _ in 0..n {
        std::hint::black_box(
            codegen::generate_source("models/ehs.model", std::hint::black_box(src)).expect("generates"),
        );
    }
}
