//! `codegen` — the generator's command line: `emit`, `eval` and `stats` on a model file.

use clap::{Parser, Subcommand};
use codegen::Derived;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// in any order; output columns: alpha1.., e1.., d, u.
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
    Derived::from_source(&path.display().to_string(), &src).map_err(|e| e.to_string())
}

/// Writes to stdout; a closed pipe (`codegen stats … | head -1`) is not an error.
fn stdout(text: &str) -> Result<(), String> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("stdout: {e}")),
        _ => Ok(()),
    }
}

fn eval(d: &Derived, input: &PathBuf, output: Option<&PathBuf>) -> Result<(), String> {
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(input)
        .map_err(|e| format!("{}: {e}", input.display()))?;
    let headers = rd.headers().map_err(|e| format!("{}: {e}", input.display()))?.clone();
    let symbols: Vec<String> = d.arena.symbols().to_vec();
    let input_sym = d.model.input.name.clone();
    // Column index of every symbol the law needs (the input is solved for, not read).
    let mut cols = Vec::new();
    for s in &symbols {
        if *s == input_sym {
            cols.push(None);
            continue;
        }
        let i =
            headers.iter().position(|h| h == s).ok_or_else(|| format!("{}: missing column `{s}`", input.display()))?;
        cols.push(Some(i));
    }
    let outputs = codegen::law_outputs(&d.law);
    let mut out: Box<dyn std::io::Write> = match output {
        Some(p) => Box::new(std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?),
        None => Box::new(std::io::stdout().lock()),
    };
    let names: Vec<&str> = outputs.iter().map(|o| o.0.as_str()).collect();
    let closed =
        |e: std::io::Error| if e.kind() == std::io::ErrorKind::BrokenPipe { None } else { Some(e.to_string()) };
    if let Err(e) = writeln!(out, "{}", names.join(",")) {
        return closed(e).map_or(Ok(()), Err);
    }
    let last = outputs.iter().map(|o| o.1).max().unwrap_or(codegen::Id(0));
    for (row, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| format!("{}: row {}: {e}", input.display(), row + 1))?;
        let mut vals = vec![0.0; symbols.len()];
        for (k, c) in cols.iter().enumerate() {
            if let Some(i) = c {
                let cell = rec.get(*i).unwrap_or("");
                vals[k] = cell.parse::<f64>().map_err(|_| {
                    format!("{}: row {}, column `{}`: `{cell}` is not a number", input.display(), row + 1, symbols[k])
                })?;
            }
        }
        let v = d.arena.eval_all(last, &vals);
        let line: Vec<String> = outputs.iter().map(|o| format!("{:.16e}", v[o.1.index()])).collect();
        if let Err(e) = writeln!(out, "{}", line.join(",")) {
            return closed(e).map_or(Ok(()), Err);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.cmd {
        Cmd::Emit { model } => load(model).and_then(|d| stdout(&d.code(&model.display().to_string()))),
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
                Ok(r) => line("regressors", &r.program),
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
        }),
        Cmd::Eval { model, input, output } => load(model).and_then(|d| eval(&d, input, output.as_ref())),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("codegen: {e}");
            ExitCode::from(2)
        }
    }
}
