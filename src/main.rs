//! Runs the paper's experiment end to end (`cargo run --release`); same CLI as `ehs`.
fn main() -> std::process::ExitCode {
    sim::cli::main()
}
