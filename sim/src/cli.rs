//! The `ehs` command line (clap): subcommands only; the work is in the library modules.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ehs",
    about = "Adaptive backstepping of an electrohydraulic servo: law evaluation and the paper's experiment"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario (bundled name or TOML path): writes timeseries.csv, report.json and figures.
    Run {
        /// Bundled scenario name (see `ehs scenarios`) or a path to a scenario file.
        scenario: String,
        /// Output directory (default: out/SCENARIO).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replay a run of a sweep: the seed S of `ehs sweep SCENARIO --seed S` (with --sweep-run).
        #[arg(long, value_name = "S", requires = "sweep_run")]
        sweep_seed: Option<u64>,
        /// Replay a run of a sweep: its index K (a row of runs.csv), with --sweep-seed.
        #[arg(long, value_name = "K", requires = "sweep_seed")]
        sweep_run: Option<u64>,
    },
    /// Monte-Carlo sweep of a scenario: each run draws what the scenario's [sweep] table names
    /// (initial estimates, parameter steps, drops, sensor noise); writes runs.csv, summary.md,
    /// summary.json, histograms and worst/run-K.toml (replayable with `ehs run`).
    Sweep {
        /// Bundled scenario name or a path to a scenario file.
        scenario: String,
        /// Number of runs in the whole sweep (runs 0..N−1).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        runs: u64,
        /// Seed: run k draws from (seed, k) only.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Threads (default: one per core); the results do not depend on it.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
        jobs: Option<u64>,
        /// Run only shard K of N (0 ≤ K < N): the runs k with k mod N = K, as in the whole sweep;
        /// join the shards with `ehs sweep-merge`.
        #[arg(long, value_name = "K/N")]
        shard: Option<crate::sweep::Shard>,
        /// How many of the worst runs the summary lists and writes as worst/run-K.toml.
        #[arg(long, default_value_t = 5)]
        worst: usize,
        /// Output directory (default: out/sweep-SCENARIO, or out/sweep-SCENARIO-shard-K-of-N).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Join the folders of a sweep's shards into the summary, figures and runs.csv of the whole sweep.
    SweepMerge {
        /// The shards' output folders (each once, every shard of the sweep).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// How many of the worst runs to list (default: as the shards were run).
        #[arg(long)]
        worst: Option<usize>,
    },
    /// List the bundled scenarios.
    Scenarios,
    /// Evaluate a compiled generated law row by row: input columns named after the model's states,
    /// estimates, known constants, gains and r0..rn (for the paper's: x1..x4, wa..pc, ra, rb, Ps,
    /// a, rho1..rho4, r0..r4), in any order; output the law's values and its status.
    Law {
        #[arg(long)]
        input: PathBuf,
        /// The compiled model whose law is evaluated (`Model::NAME`: the file name of
        /// controller/models/NAME.model).
        #[arg(long, default_value = "ehs")]
        model: String,
        /// Output CSV (stdout when absent).
        #[arg(long)]
        output: Option<PathBuf>,
    },
}

/// Prints a line on stdout. A reader that has gone (`ehs scenarios | head -1`) is not an error,
/// and the runs' products go to files, so a failed status line is dropped, not a panic.
fn say_line(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

macro_rules! say {
    ($($t:tt)*) => { say_line(&format!($($t)*)) };
}

/// `ehs law`: `Ok(Some(summary))` when every row was written but some are not `ok` (exit 1,
/// as `codegen eval`), `Ok(None)` when all are.
fn law<M: controller::Model>(input: &PathBuf, output: Option<&PathBuf>) -> Result<Option<String>, String> {
    let file = std::fs::File::open(input).map_err(|e| format!("{}: {e}", input.display()))?;
    let in_err = |e: crate::lawcsv::LawCsvError| format!("{}: {e}", input.display());
    let summary = match output {
        // Written beside the target and renamed over it at the end: an error leaves it untouched.
        Some(p) => {
            let mut out = rowcsv::OutputFile::create(p, input)?;
            // A write error is the output's (a full disk), named by its path, not the input's.
            let s = crate::lawcsv::run::<M>(file, &mut out).map_err(|e| match e {
                crate::lawcsv::LawCsvError::Io(m) => format!("{}: {m}", p.display()),
                e => in_err(e),
            })?;
            out.commit().map_err(|e| format!("{}: {e}", p.display()))?;
            s
        }
        None => match crate::lawcsv::run::<M>(file, std::io::stdout().lock()) {
            Ok(s) => s,
            Err(crate::lawcsv::LawCsvError::Closed) => return Ok(None),
            Err(crate::lawcsv::LawCsvError::Io(m)) => return Err(format!("stdout: {m}")),
            Err(e) => return Err(in_err(e)),
        },
    };
    Ok((summary.failed() > 0).then(|| format!("{}: {}", input.display(), crate::lawcsv::describe(&summary))))
}

/// Removes what an earlier run left in `dir` (its time series, report and figures: the files
/// `ehs run` writes, nothing else), so a second run into the same folder never shows the first
/// one's figures beside its own results.
fn remove_previous_outputs(dir: &std::path::Path) -> Result<(), String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Ok(()) };
    for e in entries.flatten() {
        if run_writes(std::path::Path::new(&e.file_name())) && e.path().is_file() {
            std::fs::remove_file(e.path()).map_err(|err| format!("{}: {err}", e.path().display()))?;
        }
    }
    Ok(())
}

/// Whether `ehs run` writes (or clears) `rel` in its output folder: its time series, report,
/// metrics and figures.
fn run_writes(rel: &std::path::Path) -> bool {
    let Some(name) = rel.to_str() else { return false };
    name == "timeseries.csv"
        || name == "report.json"
        || name == "metrics.csv"
        || name == "limits.png"
        || (name.starts_with("fig") && name.ends_with(".png") && !name.contains('/'))
}

/// The model a scenario names (`model = "…"`, default the paper's).
fn model_of_scenario(name: &str) -> String {
    scenario_text(name).as_deref().and_then(crate::scenario::model_of).unwrap_or_else(|| "ehs".into())
}

fn scenario_text(name: &str) -> Option<String> {
    match crate::scenario::BUNDLED.iter().find(|(n, _)| *n == name) {
        Some((_, t)) => Some(t.to_string()),
        None => std::fs::read_to_string(name).ok(),
    }
}

/// How a message names the scenario's choice of model: `file:line:col: key `model`` where the
/// file sets it, else the scenario.
fn model_label(name: &str) -> String {
    match scenario_text(name).as_deref().and_then(crate::scenario::model_key_at) {
        Some((line, col)) => format!("{name}:{line}:{col}: key `model`"),
        None => name.to_string(),
    }
}

/// Calls `$f::<M>(args)` with the compiled model called `$model` (the registry the controller's
/// build generates from `controller/models/`: a model file added there is found by name).
macro_rules! with_model {
    ($model:expr, $what:expr, $f:ident ( $($a:expr),* )) => {
        match controller::with_model!($model, $f($($a),*)) {
            Some(result) => result,
            None => Err(unknown_model($what, $model)),
        }
    };
}

/// The message for a model name this build does not have.
fn unknown_model(what: &str, model: &str) -> String {
    format!(
        "{what}: unknown model `{model}` (this build has: {}; a file controller/models/NAME.model is built as model `NAME`)",
        controller::models::NAMES.join(", ")
    )
}

/// What `run_one` returns: the scenario's name, its report and its run health.
type RunOutcome = (String, crate::report::Report, crate::report::Health);

/// Runs one scenario into `dir` and returns its report; `replay` = (seed, run) of a sweep.
fn run_one(name: &str, dir: &std::path::Path, replay: Option<(u64, u64)>) -> Result<RunOutcome, String> {
    // The scenario names its model: pick the compiled one.
    let model = model_of_scenario(name);
    with_model!(model.as_str(), &model_label(name), run_model(name, dir, replay))
}

/// Runs one scenario of model `M` into `dir` and returns its report.
fn run_model<M: controller::Model>(
    name: &str,
    dir: &std::path::Path,
    replay: Option<(u64, u64)>,
) -> Result<RunOutcome, String> {
    use crate::scenario::{ControllerMode, Scenario, Source};
    let (sc, plan_row) = match replay {
        None => (Scenario::<M>::load(name).map_err(|e| e.to_string())?, None),
        Some((seed, k)) => {
            let plan = crate::sweep::Plan::<M>::new(name, Source::load(name).map_err(|e| e.to_string())?, seed)?;
            let (sc, draws) = plan.run_scenario(k)?;
            (sc, Some((plan.columns(), k, draws)))
        }
    };
    let check = sc.sampling_check();
    if let Some(w) = check.as_ref().and_then(|c| c.warning.as_ref()) {
        eprintln!("warning: {}: {w}", sc.name);
    }
    // Before the folder is touched: none of the run's inputs may be among what it writes there.
    let mut inputs = sc.inputs.clone();
    if std::path::Path::new(name).is_file() {
        inputs.push(PathBuf::from(name));
    }
    crate::outputs::check_folder(dir)?;
    crate::outputs::refuse_inputs_in(dir, &inputs, run_writes, "--out")?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    remove_previous_outputs(dir)?;
    let label = sc.name.clone();
    // The cost, said before any work (runs past the documented limits were refused at load).
    let est = sc.estimate();
    eprintln!(
        "{label}: {} steps, {} samples (timeseries.csv ≈ {:.1} MB, ≈ {:.1} MB in memory), estimated at most {:.1} s of computing",
        est.steps,
        est.samples,
        est.csv_bytes as f64 / 1e6,
        est.memory_bytes as f64 / 1e6,
        est.seconds
    );
    let started = std::time::Instant::now();
    // A live percentage only on a terminal; logs (CI, redirects) get the final line alone.
    let live = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut metrics = crate::sweep::Metrics::new(&sc);
    let (res, stopped) = crate::run::run_with(&sc, true, Some(&mut metrics), |f| {
        if live {
            eprint!("\r{label}: {:3.0}% ", 100.0 * f);
        }
    })
    .map_err(|e| format!("{}: {e}", sc.name))?;
    if let Some(e) = stopped {
        return Err(format!("{}: {e}", sc.name));
    }
    // The sweep's metrics of this run (the row of runs.csv when it is a sweep's run).
    let m = metrics.finish(&res.stats, None);
    let (columns, fields) = match plan_row {
        Some((columns, k, draws)) => {
            let row = crate::sweep::Row { run: k, draws, metrics: m };
            (columns, row.fields())
        }
        None => (crate::sweep::RunMetrics::columns(<M::Params as controller::Vector>::NAMES), m.fields()),
    };
    let metrics_csv = dir.join("metrics.csv");
    crate::sweep::write_metrics_csv(&metrics_csv, &columns, &fields)?;
    let secs = started.elapsed().as_secs_f64();
    let cr = if live { "\r" } else { "" };
    eprintln!("{cr}{label}: done in {secs:.3} s ({} steps, {:.0}× real time)", res.stats.steps, sc.duration / secs);
    let csv = dir.join("timeseries.csv");
    crate::record::write_csv(&csv, &res.layout, &res.samples).map_err(|e| e.to_string())?;
    let report = crate::report::Report::compute(
        &res.layout,
        &res.samples,
        res.step_time,
        // The saturation row counts the scenario's own input limit.
        &crate::report::ReportConfig {
            u_limit: sc.controller.u_min.abs().max(sc.controller.u_max.abs()),
            ..crate::report::ReportConfig::default()
        },
    )
    .map_err(|e| e.to_string())?;
    let health = crate::report::Health::assess(&res.stats, &res.samples);
    let json = serde_json::json!({
        "scenario": sc.name,
        "description": sc.description,
        "origin": sc.origin,
        "sampling_check": check.as_ref().map(|c| serde_json::json!({ "margin": c.margin, "omega_n": c.omega_n, "damping": c.damping, "warning": c.warning })),
        "stats": res.stats,
        "health": health,
        "report": report,
    });
    let json_path = dir.join("report.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    std::fs::write(&json_path, text).map_err(|e| format!("{}: {e}", json_path.display()))?;
    let figs = match sc.controller.mode {
        ControllerMode::Adaptive => crate::plot::write_figures(dir, &sc.name, &res.layout, &res.samples, res.step_time),
        ControllerMode::Fixed => {
            crate::plot::write_non_adaptive_figures(dir, &sc.name, &res.layout, &res.samples, res.step_time)
        }
    }
    .map_err(|e| e.to_string())?;
    let mut figs = figs;
    let lim = &sc.controller.limits;
    if !lim.states.is_empty() {
        let bounds: Vec<(String, f64, f64)> =
            lim.states.iter().map(|b| (res.layout.states[b.state].clone(), b.lo, b.hi)).collect();
        figs.push(
            crate::plot::write_limit_figure(dir, &sc.name, &res.layout, &res.samples, (lim.u_min, lim.u_max), &bounds)
                .map_err(|e| e.to_string())?,
        );
    }
    say!("{}: {} samples -> {}", sc.name, res.samples.len(), dir.display());
    say!("  {}\n  {}\n  {}", csv.display(), json_path.display(), metrics_csv.display());
    for f in figs {
        say!("  {}", f.display());
    }
    Ok((sc.name, report, health))
}

/// The file stem of a scenario argument (the name itself for a bundled one).
fn stem(scenario: &str) -> String {
    std::path::Path::new(scenario)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| scenario.to_string())
}

fn sweep_model<M: controller::Model>(
    scenario: &str,
    opts: &crate::sweep::Options,
    dir: &std::path::Path,
) -> Result<(), String> {
    let source = crate::scenario::Source::load(scenario).map_err(|e| e.to_string())?;
    let plan = crate::sweep::Plan::<M>::new(scenario, source, opts.seed)?;
    let text = crate::sweep::sweep(&plan, opts, dir)?;
    say!("{text}");
    say!("written to {}", dir.display());
    Ok(())
}

fn sweep_merge(dirs: &[PathBuf], out: &std::path::Path, worst: Option<usize>) -> Result<(), String> {
    crate::outputs::check_folder(out)?;
    if let Some(d) = crate::outputs::is_one_of(out, dirs) {
        return Err(format!(
            "--out {}: is the shard folder {} that this merge reads; write the merge elsewhere",
            out.display(),
            d.display()
        ));
    }
    let shards = dirs.iter().map(|d| crate::sweep::read_shard(d)).collect::<Result<Vec<_>, _>>()?;
    let model = shards.first().map(|s| s.meta.model.clone()).unwrap_or_default();
    let text = with_model!(model.as_str(), "sweep-merge", merge_model(&shards, out, worst))?;
    say!("{text}");
    say!("written to {}", out.display());
    Ok(())
}

fn merge_model<M: controller::Model>(
    shards: &[crate::sweep::ShardDir],
    out: &std::path::Path,
    worst: Option<usize>,
) -> Result<String, String> {
    crate::sweep::merge::<M>(shards, out, worst)
}

/// One sentence per paper figure where our numbers differ, with the reason (law.md's bench).
pub fn paper_notes(adaptive: &crate::report::Report, nonadaptive: &crate::report::Report) -> String {
    use crate::report::paper;
    let mut n = Vec::new();
    let f = |v: Option<f64>| crate::report::fmt_num(v);
    match adaptive.convergence_time.all() {
        Some(t) if t < paper::CONVERGENCE_TIME => n.push(format!(
            "Convergence: all six estimates within ±5 % after {} s, {:.0}× faster than the paper's ≈ 1 s: the plant here is exactly the controller's model and noise-free (law.md's reference simulation: 1–25 ms); sensor noise is what slows it (scenario paper-adaptive-noisy).",
            f(Some(t)), paper::CONVERGENCE_TIME / t.max(1e-9))),
        Some(t) => n.push(format!("Convergence: all six within ±5 % after {} s (paper ≈ 1 s).", f(Some(t)))),
        None => n.push("Convergence: not all six estimates entered the ±5 % band before the step.".into()),
    }
    if let Some(e) = adaptive.max_abs_e1_after_step {
        n.push(format!(
            "Tracking after the ×10 load step: max |e1| = {} rad, {:.0}× below the paper's π/40: on this bench (law.md) the step adds only ≈ 0.6 bar of load pressure.",
            f(Some(e)), paper::MAX_E1_AFTER_STEP / e.max(1e-12)));
    }
    match adaptive.recovery_time {
        Some(r) => n.push(format!(
            "Recovery: {} s (paper 0.07 s). The paper's forgetting alone would need ≈ 2.5 s; the identifier's covariance reset on a jump of the prediction error is what makes it fast.",
            f(Some(r)))),
        None => n.push("Recovery: |e1| did not settle under the threshold for 0.5 s after the step.".into()),
    }
    if let Some(u) = adaptive.u_peak_after_step {
        n.push(format!(
            "Control peak after the step: {} V (paper −0.34 V). Our gains ρ = (50, 150, 2000, 1.5e-4) differ from the paper's, whose e3/e4 mode violates the sampling criterion at 0.1 ms in these units (scenario paper-gains); most of the peak is the 2 Hz sine itself (peak before the step: {} V).",
            f(Some(u)), f(adaptive.u_peak_before_step)));
    }
    n.push(format!(
        "Non-adaptive (fixed estimates, flow gain p̂a = 0.5·pa): max |e1| = {} rad, u at the ±10 V limit {:.1} % of the time: tracking is lost and the valve saturates, as in the paper's Figs. 8–9; with our gains a wrong ŵa alone keeps tracking, so the figure is reproduced by a flow-gain mismatch.",
        f(nonadaptive.max_abs_e1), 100.0 * nonadaptive.saturation_fraction));
    n.iter().map(|s| format!("- {s}")).collect::<Vec<_>>().join("\n")
}

/// The paper's experiment: the adaptive run (Figs. 4–7) and the non-adaptive one (Figs. 8–9).
fn paper() -> Result<(), String> {
    let mut reports = Vec::new();
    for name in ["paper-adaptive", "paper-nonadaptive"] {
        reports.push(run_one(name, &PathBuf::from("out").join(name), None)?);
    }
    for (n, _, h) in &reports {
        say!("{n}: {}", h.summary());
        if let Some(m) = &h.meaningless {
            return Err(format!("{n}: meaningless run: {m}"));
        }
    }
    let rows: Vec<(&str, &crate::report::Report)> = reports.iter().map(|(n, r, _)| (n.as_str(), r)).collect();
    let mut table = crate::report::table(&rows);
    table.push_str("\n\nWhere our numbers differ from the paper's, and why:\n\n");
    table.push_str(&paper_notes(&reports[0].1, &reports[1].1));
    table.push('\n');
    say!("\n{table}");
    std::fs::write("out/summary.md", &table).map_err(|e| format!("out/summary.md: {e}"))?;
    say!("table written to out/summary.md");
    Ok(())
}

/// Entry point of `ehs` (and of the root package's binary).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let res = match &cli.cmd {
        Some(Cmd::Law { input, model, output }) => {
            match with_model!(model.as_str(), "--model", law(input, output.as_ref())) {
                // Every row written, some not usable: said on stderr, exit 1 (as `codegen eval`).
                Ok(Some(summary)) => {
                    eprintln!("ehs: {summary}");
                    return ExitCode::from(1);
                }
                Ok(None) => Ok(()),
                Err(e) => Err(e),
            }
        }
        Some(Cmd::Run { scenario, out, sweep_seed, sweep_run }) => {
            let replay = sweep_seed.zip(*sweep_run);
            let stem = match replay {
                Some((_, k)) => format!("{}-run-{k:05}", stem(scenario)),
                None => stem(scenario),
            };
            let dir = out.clone().unwrap_or_else(|| PathBuf::from("out").join(stem));
            match run_one(scenario, &dir, replay) {
                Ok((_, r, h)) => {
                    say!("\n{}\n\n{}", crate::report::table(&[(scenario.as_str(), &r)]), h.summary());
                    // A run that completed but whose numbers mean nothing: status 3, said loudly.
                    if let Some(m) = &h.meaningless {
                        eprintln!(
                            "ehs: {scenario}: meaningless run: {m}; outputs in {} (report.json `health`)",
                            dir.display()
                        );
                        return ExitCode::from(3);
                    }
                    Ok(())
                }
                Err(e) => Err(e),
            }
        }
        Some(Cmd::Sweep { scenario, runs, seed, jobs, shard, worst, out }) => {
            let shard = shard.unwrap_or(crate::sweep::Shard::WHOLE);
            let dir = out.clone().unwrap_or_else(|| {
                let base = format!("sweep-{}", stem(scenario));
                PathBuf::from("out").join(if shard.count > 1 {
                    format!("{base}-shard-{}-of-{}", shard.index, shard.count)
                } else {
                    base
                })
            });
            let opts = crate::sweep::Options {
                runs: *runs,
                seed: *seed,
                jobs: jobs.map(|j| j as usize),
                shard,
                worst: *worst,
            };
            let model = model_of_scenario(scenario);
            with_model!(model.as_str(), &model_label(scenario), sweep_model(scenario, &opts, &dir))
        }
        Some(Cmd::SweepMerge { dirs, out, worst }) => sweep_merge(dirs, out, *worst),
        Some(Cmd::Scenarios) => {
            for n in crate::scenario::bundled_names() {
                say!("{n}");
            }
            Ok(())
        }
        None => paper(),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ehs: {e}");
            ExitCode::from(2)
        }
    }
}
