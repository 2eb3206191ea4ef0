//! `ehs sweep`: shards and their merge give the whole sweep's files byte for byte, a worst run
//! replays to its row, bad arguments and mismatched shards are clear errors, and the per-run
//! metrics agree with the same metrics recomputed from a run's full log.

use sim::scenario::{Scenario, Source};
use sim::sweep::{Metrics, Plan};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The paper model over 1.5 s: a load step, a supply drop, the bench's sensor-noise draws.
const SHORT: &str = r#"
name = "short-sweep"
description = "paper model, 1.5 s, for the sweep tests"
duration = 1.5

[sweep]
transient = 0.3
[sweep.steps.load]
size = [5.0, 15.0]
time = [0.6, 1.0]
[sweep.drops]
supply = { size = [0.0, 0.2], time = [0.3, 0.8], ramp = 0.2 }
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ehs-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn ehs(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ehs")).args(args).output().expect("ehs runs")
}

fn ok(args: &[&str]) -> String {
    let out = ehs(args);
    assert!(out.status.success(), "ehs {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn err(args: &[&str]) -> String {
    let out = ehs(args);
    assert!(!out.status.success(), "ehs {} should fail", args.join(" "));
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn files(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).expect("dir").flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if e.path().is_dir() {
            v.extend(files(&e.path()).into_iter().map(|f| format!("{name}/{f}")));
        } else {
            v.push(name);
        }
    }
    v.sort();
    v
}

#[test]
fn three_shards_merged_are_the_whole_sweep_and_a_worst_run_replays_to_its_row() {
    let d = tmp("shards");
    let sc = d.join("short.toml");
    std::fs::write(&sc, SHORT).expect("scenario");
    let whole = d.join("whole");
    ok(&["sweep", s(&sc), "--runs", "7", "--seed", "5", "--jobs", "2", "--worst", "3", "--out", s(&whole)]);
    let mut shard_dirs = Vec::new();
    for k in [2, 0, 1] {
        let o = d.join(format!("shard{k}"));
        let shard = format!("{k}/3");
        ok(&[
            "sweep",
            s(&sc),
            "--runs",
            "7",
            "--seed",
            "5",
            "--jobs",
            "1",
            "--worst",
            "3",
            "--shard",
            &shard,
            "--out",
            s(&o),
        ]);
        assert!(!o.join("summary.md").exists(), "a shard writes no summary");
        shard_dirs.push(o);
    }
    let merged = d.join("merged");
    let mut args = vec!["sweep-merge"];
    args.extend(shard_dirs.iter().map(|p| s(p)));
    args.extend(["--out", s(&merged)]);
    ok(&args);

    let names = files(&whole);
    for f in ["runs.csv", "summary.md", "summary.json", "sweep.json", "hist_max_e1_after.png", "hist_convergence.png"] {
        assert!(names.iter().any(|n| n == f), "{f} written: {names:?}");
    }
    assert_eq!(names.iter().filter(|n| n.starts_with("worst/run-")).count(), 3, "--worst 3: {names:?}");
    assert_eq!(names, files(&merged), "same files");
    for f in &names {
        let (a, b) = (std::fs::read(whole.join(f)).expect("whole"), std::fs::read(merged.join(f)).expect("merged"));
        assert!(a == b, "{f} differs between the whole sweep and the merge of its shards");
    }
    let csv = std::fs::read_to_string(whole.join("runs.csv")).expect("runs.csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 8, "header + 7 runs");
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap_or_else(|| panic!("column {name}"));
    // Each run drew inside its ranges, and the runs differ.
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        let v = |c: &str| f[col(c)].parse::<f64>().expect("number");
        assert!((0.7..=1.3).contains(&v("init_wa")) && (5.0..=15.0).contains(&v("step_load_size")));
        assert!((0.6..=1.0).contains(&v("step_load_time")) && (0.0..=0.2).contains(&v("drop_supply_size")));
        assert!((0.0..=0.05).contains(&v("sigma_x2")), "the bench's noise_sigma applies");
        assert_eq!(f[col("bounded")], "true", "{l}");
    }
    assert_ne!(lines[1].split(',').nth(1), lines[2].split(',').nth(1));

    // The first worst run, replayed from its file and by seed and index.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("summary.json")).expect("json")).expect("json");
    let k = summary["worst"][0]["run"].as_u64().expect("a worst run");
    assert_eq!(summary["worst"].as_array().map(Vec::len), Some(3));
    let row = lines[1 + k as usize];
    let file = whole.join(format!("worst/run-{k:05}.toml"));
    let r1 = d.join("replay-file");
    ok(&["run", s(&file), "--out", s(&r1)]);
    let m = std::fs::read_to_string(r1.join("metrics.csv")).expect("metrics.csv");
    let m: Vec<&str> = m.lines().collect();
    let first_metric = col("bounded");
    assert_eq!(m[0], header[first_metric..].join(","), "metric columns");
    let row_metrics: Vec<&str> = row.split(',').skip(first_metric).collect();
    assert_eq!(m[1], row_metrics.join(","), "replay of {} gives its sweep row's metrics", file.display());
    let r2 = d.join("replay-seed");
    ok(&["run", s(&sc), "--sweep-seed", "5", "--sweep-run", &k.to_string(), "--out", s(&r2)]);
    let m = std::fs::read_to_string(r2.join("metrics.csv")).expect("metrics.csv");
    assert_eq!(m.lines().nth(1), Some(row), "ehs run --sweep-seed 5 --sweep-run {k} gives its row");

    // Mismatched or incomplete shards.
    let e = err(&["sweep-merge", s(&shard_dirs[0]), s(&shard_dirs[1]), "--out", s(&d.join("m2"))]);
    assert!(e.contains("incomplete") && e.contains("1/3"), "{e}");
    let e = err(&["sweep-merge", s(&shard_dirs[0]), s(&shard_dirs[0]), s(&shard_dirs[1]), "--out", s(&d.join("m3"))]);
    assert!(e.contains("given twice") && e.contains("2/3"), "{e}");
    let other = d.join("other-seed");
    ok(&["sweep", s(&sc), "--runs", "7", "--seed", "6", "--shard", "1/3", "--out", s(&other)]);
    let e = err(&["sweep-merge", s(&shard_dirs[0]), s(&other), s(&shard_dirs[2]), "--out", s(&d.join("m4"))]);
    assert!(e.contains("not from the same sweep: seed 5 ≠ 6"), "{e}");
    // Shards run with different --worst: the merge took the first folder's, so the folders'
    // order changed the summary; now it asks which.
    let other = d.join("other-worst");
    ok(&["sweep", s(&sc), "--runs", "7", "--seed", "5", "--worst", "1", "--shard", "1/3", "--out", s(&other)]);
    // (shard_dirs holds shards 2, 0, 1.)
    let e = err(&["sweep-merge", s(&shard_dirs[0]), s(&other), s(&shard_dirs[1]), "--out", s(&d.join("m6"))]);
    assert!(e.contains("--worst 3 and 1") && e.contains("give sweep-merge --worst W"), "{e}");
    let m7 = d.join("m7");
    ok(&["sweep-merge", s(&other), s(&shard_dirs[0]), s(&shard_dirs[1]), "--worst", "3", "--out", s(&m7)]);
    assert_eq!(std::fs::read(m7.join("summary.md")).ok(), std::fs::read(whole.join("summary.md")).ok());
    let cut = std::fs::read_to_string(shard_dirs[1].join("runs.csv")).expect("csv");
    let cut: Vec<&str> = cut.lines().collect();
    std::fs::write(shard_dirs[1].join("runs.csv"), cut[..cut.len() - 1].join("\n") + "\n").expect("cut");
    let e = err(&["sweep-merge", s(&shard_dirs[0]), s(&shard_dirs[1]), s(&shard_dirs[2]), "--out", s(&d.join("m5"))]);
    assert!(e.contains("shard 0/3 must hold runs 0, 3, 6 (3 runs), it holds 0, 3 (2 runs)"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_arguments_are_clear_errors() {
    let e = err(&["sweep", "paper-adaptive", "--runs", "4", "--shard", "4/3"]);
    assert!(e.contains("shard index 4 is not below the shard count 3"), "{e}");
    let e = err(&["sweep", "paper-adaptive", "--runs", "4", "--shard", "3/3"]);
    assert!(e.contains("shard index 3 is not below the shard count 3"), "{e}");
    let e = err(&["sweep", "paper-adaptive", "--runs", "4", "--shard", "1"]);
    assert!(e.contains("is not K/N"), "{e}");
    let e = err(&["sweep", "paper-adaptive", "--runs", "0"]);
    assert!(e.contains("--runs") && e.contains("0 is not in 1.."), "{e}");
    // Too many runs, or too long, is refused before any work, naming --runs and the remedy.
    let e = err(&["sweep", "paper-adaptive", "--runs", "18446744073709551615"]);
    assert!(e.contains("--runs 18446744073709551615") && e.contains("more than the 1000000") && e.contains("--shard"), "{e}");
    let e = err(&["sweep", "paper-adaptive", "--runs", "100000"]);
    assert!(e.contains("--runs 100000: estimated at most") && e.contains("--shard K/N"), "{e}");
    let e = err(&["sweep", "paper-adaptive", "--runs", "2", "--jobs", "0"]);
    assert!(e.contains("--jobs"), "{e}");
    let e = err(&["run", "paper-adaptive", "--sweep-seed", "1"]);
    assert!(e.contains("--sweep-run"), "{e}");
    let e = err(&["sweep-merge", "/nonexistent-sweep-dir", "--out", "/tmp/x"]);
    assert!(e.contains("/nonexistent-sweep-dir/sweep.json") && e.contains("ehs sweep"), "{e}");
}

fn with_sweep(table: &str) -> String {
    format!("name = \"t\"\ndescription = \"d\"\nduration = 1.0\n{table}")
}

#[test]
fn a_bad_sweep_table_names_its_key_and_the_models_names() {
    let e = Scenario::<controller::Ehs>::from_toml_str(
        &with_sweep("[sweep.steps.xx]\nsize = [1.0, 2.0]\ntime = [0.0, 1.0]\n"),
        "t.toml",
        None,
    )
    .expect_err("unknown name");
    let m = e.to_string();
    assert!(m.starts_with("t.toml:4:") && m.contains("key `sweep.steps.xx`"), "{m}");
    assert!(
        m.contains("(load, beta, supply)") && m.contains("wa, wb, wc, pa, pb, pc") && m.contains("ra, rb, Ps, a"),
        "{m}"
    );
    let e = Scenario::<controller::Ehs>::from_toml_str(
        &with_sweep("[sweep.drops.Ps]\nsize = [0.0, 1.2]\ntime = [0.0, 1.0]\n"),
        "t.toml",
        None,
    )
    .expect_err("drop ≥ 1");
    assert!(
        e.to_string().contains("key `sweep.drops.Ps.size`: [0, 1.2] must be a range of fractions in [0, 1)"),
        "{e}"
    );
    let e = Scenario::<controller::Ehs>::from_toml_str(&with_sweep("[sweep]\ninitial_error = 0.95\n"), "t.toml", None)
        .expect_err("outside the box");
    assert!(e.to_string().contains("key `sweep.initial_error`: 1 ± 0.95 leaves the projection box [0.1, 30]"), "{e}");
    let e = Scenario::<controller::Ehs>::from_toml_str(
        &with_sweep("[sweep]\nnoise_sigma = { x9 = [0.0, 1.0] }\n"),
        "t.toml",
        None,
    )
    .expect_err("no such state");
    // (with_sweep's text names no model: the message says whose names it checked, and why)
    assert!(
        e.to_string().contains(
            "`x9` is not a state of model `ehs` (the scenario has no `model` key, so it is for `ehs`) (it has: x1, x2, x3, x4)"
        ),
        "{e}"
    );
    // The DC motor has no `load` table target (wc): its steps name its own parameter.
    let e = Scenario::<controller::models::dc_motor::DcMotor>::from_toml_str(
        &with_sweep("model = \"dc_motor\"\n[sweep.steps.load]\nsize = [1.0, 2.0]\ntime = [0.0, 1.0]\n"),
        "t.toml",
        None,
    );
    assert!(e.expect_err("no wc").to_string().contains("scales `wc`, which model `dc_motor` does not have"));
}

/// The metrics computed while running, against the same definitions applied to the full log of
/// the same run, logged every control period.
#[test]
fn metrics_agree_with_the_log_of_the_same_run() {
    let text = SHORT.replace("duration = 1.5", "duration = 1.5\n[sim]\noutput_interval = 1.0e-4");
    let plan =
        Plan::<controller::Ehs>::new("short", Source { text, label: "short".into(), base_dir: None }, 3).expect("plan");
    let (sc, _) = plan.run_scenario(2).expect("run 2");
    let mut acc = Metrics::new(&sc);
    let res = sim::run::run(&sc, |_| {}).expect("runs");
    let (res2, stopped) = sim::run::run_with(&sc, false, Some(&mut acc), |_| {}).expect("runs");
    assert!(stopped.is_none() && res2.samples.is_empty(), "no samples kept");
    let m = acc.finish(&res2.stats, None);
    assert_eq!(m.fields(), plan.run(2).metrics.fields(), "the sweep's own run is this run");

    let windows = sim::sweep::transient_windows(&sc);
    let steps: Vec<f64> = sc.plant.factors.iter().flat_map(|f| f.schedule.points().iter().map(|p| p.0)).collect();
    assert!(steps.len() >= 3, "a step and a two-point ramp");
    for t in &steps {
        assert!(windows.iter().any(|w| (w.0 - 1e-12..w.1).contains(t)), "{t} opens a window");
    }
    let after: Vec<f64> = res
        .samples
        .iter()
        .filter(|s| !windows.iter().any(|w| s.t >= w.0 - 1e-9 && s.t < w.1 - 1e-9))
        .map(|s| s.e1.abs())
        .collect();
    assert!(!after.is_empty() && after.len() < res.samples.len());
    let max = after.iter().copied().fold(0.0, f64::max);
    let rms = (after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt();
    assert_eq!(m.max_e1_after, Some(max));
    assert!((m.rms_e1_after.expect("rms") - rms).abs() <= 1e-12 * rms, "{:?} vs {rms}", m.rms_e1_after);
    assert_eq!(m.within, max <= std::f64::consts::PI / 40.0);
    // Convergence: from the first sample after the last one out of the ±5 % band before the
    // first breakpoint.
    let first_change = steps.iter().copied().fold(f64::INFINITY, f64::min);
    for (i, conv) in m.conv.iter().enumerate() {
        let before: Vec<_> = res.samples.iter().filter(|s| s.t < first_change - 1e-9).collect();
        let out = |s: &&sim::record::Sample| (s.hat[i] - s.truth[i]).abs() > 0.05 * s.truth[i].abs();
        let want = match before.iter().rposition(out) {
            Some(j) if j + 1 == before.len() => None,
            Some(j) => Some(before[j + 1].t),
            None => Some(0.0),
        };
        assert_eq!(*conv, want, "conv of parameter {i}");
    }
    let last = res.samples.last().expect("samples");
    let want: Vec<Option<f64>> = last.hat.iter().zip(&last.truth).map(|(h, t)| Some((h - t) / t)).collect();
    assert_eq!(m.final_err, want);
    assert!(m.bounded && m.reason.is_empty());

    // Tight bounds: the first violation is reported and the run counts as unbounded.
    let tight = SHORT.replace("[sweep]", "[sweep]\nbounds = { x2 = 1.0 }");
    let plan = Plan::<controller::Ehs>::new("tight", Source { text: tight, label: "tight".into(), base_dir: None }, 3)
        .expect("plan");
    let m = plan.run(0).metrics;
    assert!(
        !m.bounded && !m.within && m.reason.starts_with("x2 = ") && m.reason.contains("beyond its bound 1"),
        "{m:?}"
    );
}

#[test]
fn a_runs_draws_depend_on_the_seed_and_its_index_only() {
    let src = Source::load("paper-adaptive").expect("bundled");
    let a = Plan::<controller::Ehs>::new("paper-adaptive", src.clone(), 9).expect("plan");
    let b = Plan::<controller::Ehs>::new("paper-adaptive", src.clone(), 9).expect("plan");
    let c = Plan::<controller::Ehs>::new("paper-adaptive", src, 10).expect("plan");
    assert_eq!(a.draw(41).1, b.draw(41).1);
    assert_ne!(a.draw(41).1, a.draw(42).1);
    assert_ne!(a.draw(41).1, c.draw(41).1);
    // Every draw of the bench's [sweep] lies in its range; 6 + 2·3 + 4 + 2 values.
    let cols = a.draw_columns();
    assert_eq!(cols.len(), 18, "{cols:?}");
    for k in 0..50 {
        let (_, v) = a.draw(k);
        let x = |c: &str| v[cols.iter().position(|n| n == c).expect(c)].parse::<f64>().expect("number");
        for p in ["wa", "wb", "wc", "pa", "pb", "pc"] {
            assert!((0.7..1.3).contains(&x(&format!("init_{p}"))));
        }
        assert!((6.0..16.0).contains(&x("step_load_time")) && (5.0..15.0).contains(&x("step_load_size")));
        assert!((0.0..0.3).contains(&x("drop_beta_size")) && (0.0..0.2).contains(&x("drop_supply_size")));
    }
}

#[test]
fn a_lost_run_is_diagnosed_by_the_first_cause_that_applies_and_at_bound_round_trips() {
    use sim::scenario::ControllerMode;
    use sim::sweep::{diagnose, RunMetrics};
    let params = ["wa", "wb", "wc", "pa", "pb", "pc"];
    let cols = RunMetrics::columns(&params);
    // A bounded run that converged except pa, which ends at its box; no law failure.
    let mut m = RunMetrics::failed(6, String::new());
    m.bounded = true;
    m.max_e1_after = Some(7.9e3);
    m.conv = vec![Some(0.1), Some(0.1), Some(0.1), None, Some(0.2), Some(0.2)];
    m.at_bound = vec!["pa".into()];
    m.clipped = 120;
    let fields = m.fields();
    assert_eq!(fields.len(), cols.len());
    let at = cols.iter().position(|c| c == "at_bound").expect("column");
    assert_eq!(fields[at], "pa");
    let refs: Vec<&str> = fields.iter().map(String::as_str).collect();
    assert_eq!(RunMetrics::parse(&refs, &params).expect("parses"), m);
    let (class, detail) = diagnose(&m, &params, ControllerMode::Adaptive).expect("lost");
    assert_eq!(class, "an estimate ends at its projection bound (pa)");
    assert!(detail.contains("never within the band before the first change: pa"), "{detail}");
    assert!(detail.contains("command limited in 120 periods"), "{detail}");
    // The law failing comes first (it holds the command, which loses the estimates).
    m.sqrt_domain = 40;
    assert_eq!(diagnose(&m, &params, ControllerMode::Adaptive).unwrap().0, "the law left its domain (command held)");
    // Unbounded comes before everything.
    m.bounded = false;
    m.reason = "x3 = 1e9 beyond its bound 1e6 at t = 0.1 s".into();
    let (class, detail) = diagnose(&m, &params, ControllerMode::Adaptive).unwrap();
    assert_eq!(class, "a state left its bound");
    assert!(detail.starts_with("x3 = 1e9"), "{detail}");
    // Within the tolerance: no cause.
    let mut ok = RunMetrics::failed(6, String::new());
    ok.bounded = true;
    ok.within = true;
    assert_eq!(diagnose(&ok, &params, ControllerMode::Adaptive), None);
    // Converged and off only in tracking.
    ok.within = false;
    ok.conv = vec![Some(0.1); 6];
    ok.max_e1_after = Some(0.1);
    assert_eq!(diagnose(&ok, &params, ControllerMode::Adaptive).unwrap().0, "estimates converged; tracking error above the tolerance");
    // In fixed mode nothing converges: an estimate outside the band is a fixed one off.
    assert_eq!(
        diagnose(&m_fixed(), &params, ControllerMode::Fixed).unwrap().0,
        "fixed estimates outside the band (pa)"
    );
    assert_eq!(diagnose(&m_fixed(), &params, ControllerMode::Adaptive).unwrap().0, "estimates never converged (pa)");
    // A name that is not a parameter is a clear error.
    let mut bad = fields.clone();
    bad[at] = "pa zz".into();
    let refs: Vec<&str> = bad.iter().map(String::as_str).collect();
    let e = RunMetrics::parse(&refs, &params).unwrap_err();
    assert!(e.contains("at_bound") && e.contains("zz"), "{e}");
}

/// Bounded, within no tolerance, every estimate but pa in its band.
fn m_fixed() -> sim::sweep::RunMetrics {
    let mut m = sim::sweep::RunMetrics::failed(6, String::new());
    m.bounded = true;
    m.max_e1_after = Some(0.1);
    m.conv = vec![Some(0.0), Some(0.0), Some(0.0), None, Some(0.0), Some(0.0)];
    m
}

/// A sweep of a fixed-mode scenario draws the fixed estimates (`controller.estimate_factors`;
/// it wrote `identifier.initial_factors`, which fixed mode refuses, so every run failed to
/// start) and its summary speaks of fixed estimates, with no convergence times.
#[test]
fn a_fixed_mode_sweep_draws_the_fixed_estimates() {
    let d = tmp("fixed");
    let sc = d.join("fixed.toml");
    let text = SHORT.replace("name = \"short-sweep\"", "name = \"short-fixed\"")
        + "\n[controller]\nmode = \"fixed\"\ngains = { rho1 = 50.0, rho2 = 150.0, rho3 = 2000.0, rho4 = 1.5e-4 }\n";
    // [controller] after [sweep.drops] would be a sub-table of nothing: put it first.
    let (head, rest) = text.split_at(text.find("[sweep]").expect("sweep"));
    let tail_at = rest.find("\n[controller]").expect("controller");
    let text = format!("{head}{}\n{}", &rest[tail_at + 1..], &rest[..tail_at]);
    std::fs::write(&sc, &text).expect("scenario");
    let out = d.join("out");
    ok(&["sweep", s(&sc), "--runs", "2", "--seed", "3", "--jobs", "1", "--worst", "2", "--out", s(&out)]);
    let md = std::fs::read_to_string(out.join("summary.md")).expect("summary");
    assert!(md.contains("bounded (ran to the end, states finite and within their bounds) | 2 / 2"), "{md}");
    assert!(md.contains("fixed estimates θ̂ = (1 + δ)·θ (controller.estimate_factors)"), "{md}");
    assert!(!md.contains("could not start") && !md.contains("convergence of all estimates"), "{md}");
    let replay = std::fs::read_to_string(out.join("worst/run-00000.toml")).expect("replay file");
    assert!(replay.contains("estimate_factors") && !replay.contains("initial_factors"), "{replay}");
    std::fs::remove_dir_all(&d).ok();
}

/// A model that estimates nothing: its sweep has no convergence row and `conv_all` is empty
/// (it was a row of zeros and 0), no estimate draws, and its runs are bounded.
#[test]
fn a_sweep_of_a_model_without_estimates_has_no_convergence() {
    let d = tmp("noest");
    let full = include_str!("fixtures/second-order-full.toml");
    let text: String = full
        .replace("model = \"second_order\"", "model = \"no_estimates\"")
        .replace("k = 4.0\nc = 0.5\n", "")
        .replace("[known]\nm = 2.0", "[known]\nk = 4.0\nm = 2.0")
        .replace("duration = 3.0", "duration = 1.0")
        .replace("initial_factors = { k = 0.8, c = 0.8 }", "initial_factors = {}")
        + "\n[sweep]\ntolerance = 0.05\ntransient = 0.2\n";
    // A test fixture, not a registered model: through the library, as `ehs sweep` calls it.
    use controller::models::no_estimates::NoEstimates;
    let source = Source { text, label: "noest.toml".into(), base_dir: None };
    let plan = Plan::<NoEstimates>::new("noest.toml", source, 1).expect("plan");
    let opts = sim::sweep::Options { runs: 2, seed: 1, jobs: Some(1), shard: sim::sweep::Shard::WHOLE, worst: 2 };
    let out = d.join("out");
    sim::sweep::sweep(&plan, &opts, &out).expect("sweep");
    let md = std::fs::read_to_string(out.join("summary.md")).expect("summary");
    assert!(md.contains("— (the model estimates none)") && !md.contains("convergence of all estimates"), "{md}");
    assert!(md.contains("| 2 / 2 (100.0 %) |"), "{md}");
    let csv = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let at = header.iter().position(|c| *c == "conv_all").expect("conv_all");
    assert!(!header.iter().any(|c| c.starts_with("init_")), "{header:?}");
    for l in csv.lines().skip(1) {
        assert_eq!(l.split(',').nth(at), Some(""), "{l}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// The sweep's e1 tolerance is in the model's own units and has no default in code (it was the
/// paper's π/40 rad for every model): a scenario of a model without a bench file that gives
/// none still runs, but its sweep is refused naming `sweep.tolerance`.
#[test]
fn a_sweep_without_a_tolerance_is_refused_naming_it() {
    use controller::models::second_order::SecondOrder;
    let full = include_str!("fixtures/second-order-full.toml");
    assert!(!full.contains("tolerance"));
    let sc = Scenario::<SecondOrder>::from_toml_str(full, "m.toml", None).expect("ehs run does not need it");
    let p = sc.sweep.problem.expect("the sweep cannot judge without a tolerance");
    assert!(p.contains("`sweep.tolerance`") && p.contains("missing required value"), "{p}");
    assert!(sc.sweep.tolerance.is_nan());
    let with = format!("{full}\n[sweep]\ntolerance = 0.01\n");
    let sc = Scenario::<SecondOrder>::from_toml_str(&with, "m.toml", None).expect("loads");
    assert!(sc.sweep.problem.is_none() && sc.sweep.tolerance == 0.01, "{:?}", sc.sweep.problem);
}
