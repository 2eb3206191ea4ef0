//! The `ehs` command line (clap): subcommands only; the work is in the library modules.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "ehs", about = "Adaptive backstepping of an electrohydraulic servo: law evaluation and the paper's experiment")]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Evaluate the compiled generated law row by row (columns: x1..x4, wa..pc, ra, rb, Ps, a, rho1..rho4, r0..r4).
    Law {
        #[arg(long)]
        input: PathBuf,
        /// Output CSV (stdout when absent).
        #[arg(long)]
        output: Option<PathBuf>,
    },
}

fn law(input: &PathBuf, output: Option<&PathBuf>) -> Result<(), String> {
    let file = std::fs::File::open(input).map_err(|e| format!("{}: {e}", input.display()))?;
    let res = match output {
        Some(p) => {
            let out = std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?;
            crate::lawcsv::run(file, std::io::BufWriter::new(out))
        }
        None => crate::lawcsv::run(file, std::io::stdout().lock()),
    };
    res.map(|_| ()).map_err(|e| format!("{}: {e}", input.display()))
}

/// Entry point of `ehs` (and of the root package's binary).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let res = match &cli.cmd {
        Some(Cmd::Law { input, output }) => law(input, output.as_ref()),
        None => Err("no subcommand yet".to_string()),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ehs: {e}");
            ExitCode::from(2)
        }
    }
}
