//! `codegen` — the generator's command line: `emit`, `eval` and `stats` on a model file.

use clap::{Parser, Subcommand};
use codegen::Derived;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

mod eval_csv;

#[derive(Parser)]
#[command(name = "codegen", about = "Backstepping law generator: model file -> straight-line Rust")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the generated Rust code of a model.
    Emit { model: PathBuf },
    /// Evaluate the derived law with the interpreter, one output row per input row.
    ///
    /// Input columns are named as the model's symbols (states, estimated, known, gains, r0..rn),
    /// in any order; output columns: alpha1.., e1.., u, D, status (as `ehs law`). The status is the checked
    /// API's: ok, non-finite-input, sqrt-domain (a sqrt, ln or divisor of the model out of its
    /// domain), singular-D, non-finite-output. Every row is written; exit 1 with a summary on
    /// stderr when any row is not ok, 2 on an error (nothing written to --output).
    Eval {
        model: PathBuf,
        #[arg(long)]
        input: PathBuf,
        #[arg(long)]
        output: Option<PathBuf>,
    },
    /// Operation counts of the emitted law (ops, divisions, sqrt, transcendental, critical
    /// path), then one line each for the regressors, the Jacobians and the Lyapunov monitor.
    Stats { model: PathBuf },
}

fn load(path: &PathBuf) -> Result<Derived, String> {
    let src = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let label = path.display().to_string();
    let derived = Derived::from_source(&label, &src).map_err(|e| e.to_string())?;
    for w in codegen::warnings(&label, &src) {
        eprintln!("codegen: warning: {w}");
    }
    Ok(derived)
}

/// Writes to stdout; a closed pipe (`codegen stats … | head -1`) is not an error.
fn stdout(text: &str) -> Result<(), String> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("stdout: {e}")),
        _ => Ok(()),
    }
}

/// How a command ended without an error: `Ok(false)` is "done, but some rows are not ok" (exit 1).
fn eval(d: &Derived, input: &PathBuf, output: Option<&PathBuf>) -> Result<bool, String> {
    let file = std::fs::File::open(input).map_err(|e| format!("{}: {e}", input.display()))?;
    let in_err = |e: &dyn std::fmt::Display| format!("{}: {e}", input.display());
    let ev = eval_csv::EvalCsv::new(d, file).map_err(|e| in_err(&e))?;
    let res = match output {
        // Written beside the target and renamed over it at the end: an error leaves it untouched.
        Some(p) => {
            let mut out = rowcsv::OutputFile::create(p, input)?;
            match ev.run(&mut out) {
                Ok(s) => {
                    out.commit().map_err(|e| format!("{}: {e}", p.display()))?;
                    Ok(s)
                }
                Err(e) => Err(e),
            }
        }
        None => ev.run(std::io::stdout().lock()),
    };
    match res {
        Ok(s) if s.failed() > 0 => {
            eprintln!("codegen: {}: {}", input.display(), eval_csv::describe(&s));
            Ok(false)
        }
        Ok(_) => Ok(true),
        // A closed pipe (`codegen eval … | head`) is not an error.
        Err(eval_csv::EvalError::Write(e)) if e.kind() == std::io::ErrorKind::BrokenPipe && output.is_none() => {
            Ok(true)
        }
        // The output's error (a full disk), named by the output, not the input.
        Err(eval_csv::EvalError::Write(e)) => {
            Err(format!("{}: {e}", output.map_or_else(|| "stdout".to_string(), |p| p.display().to_string())))
        }
        Err(eval_csv::EvalError::Read(e)) => Err(in_err(&e)),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.cmd {
        Cmd::Emit { model } => load(model).and_then(|d| stdout(&d.code(&model.display().to_string()))).map(|()| true),
        Cmd::Stats { model } => load(model).and_then(|d| {
            let s = d.law_program.stats();
            let sweep = match d.law.sweep {
                codegen::backstep::Sweep::Forward => "forward",
                codegen::backstep::Sweep::LateByPartials => "late-by-partials",
            };
            let line = |name: &str, p: &codegen::Program| {
                let s = p.stats();
                format!(
                    "{name}: ops {}, divisions {}, sqrt {}, transcendental {}, critical-path {}\n",
                    s.ops, s.divisions, s.sqrt, s.transcendental, s.critical_path
                )
            };
            let regressors = match &d.regression {
                Ok(r) => line("regressors", &r.program) + &line("signals", &r.signal_program),
                Err(e) => format!("regressors: none, not linear in the estimates: {e}\n"),
            };
            stdout(&format!(
                "ops: {}\ndivisions: {}\nsqrt: {}\ntranscendental: {}\ncritical-path: {} (estimated cycles, codegen::schedule::latency)\nsweep: {sweep}\n{regressors}{}{}",
                s.ops,
                s.divisions,
                s.sqrt,
                s.transcendental,
                s.critical_path,
                line("jacobian", &d.jacobian.program),
                line("lyapunov", &d.monitor.program)
            ))
        })
        .map(|()| true),
        Cmd::Eval { model, input, output } => load(model).and_then(|d| eval(&d, input, output.as_ref())),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("codegen: {e}");
            ExitCode::from(2)
        }
    }
}
