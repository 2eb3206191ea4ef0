//! A model registered only by its file in `controller/models/` runs through `ehs run` and
//! `ehs law --model`, with the report and figures named from its own docs (no paper column,
//! no paper units); a model without a bench file needs every value in its scenario and says so.

use std::path::PathBuf;
use std::process::Command;

const FULL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/second-order-full.toml");

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ehs-registry-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    dir
}

#[test]
fn a_model_with_no_hand_written_line_runs_end_to_end() {
    let dir = scratch("run");
    let out = Command::new(env!("CARGO_BIN_EXE_ehs")).args(["run", FULL, "--out"]).arg(&dir).output().expect("ehs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&out.stderr));
    let report = std::fs::read_to_string(dir.join("report.json")).expect("report");
    let json: serde_json::Value = serde_json::from_str(&report).expect("json");
    let r = &json["report"];
    assert_eq!(r["model"], "second_order", "{report}");
    // Both estimates identified, tracking tight (the scenario's own numbers).
    for p in ["k", "c"] {
        let t = r["convergence_time"][p].as_f64().unwrap_or(f64::INFINITY);
        assert!(t < 1.0, "{p} converged at {t} s\n{report}");
    }
    assert!(r["max_abs_e1"].as_f64().expect("e1") < 1e-3, "{report}");
    // The model's docs give no units: no paper units, no paper column.
    assert!(!stdout.contains("[rad]") && !stdout.contains("paper"), "{stdout}");
    let header = stdout.lines().find(|l| l.starts_with("| metric")).expect("table");
    assert_eq!(header.matches('|').count(), 3, "metric and one run: {header}");
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).expect("csv");
    assert!(csv.starts_with("t,q,w,x1d,e1,u,k_hat,c_hat,k,c,"), "{}", &csv[..80]);
    assert!(dir.join("fig7_estimates.png").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_missing_value_of_a_model_without_bench_names_the_key_and_the_reason() {
    let dir = scratch("missing");
    let text = std::fs::read_to_string(FULL).expect("fixture");
    let cut: String = text.lines().filter(|l| !l.starts_with("u_max")).map(|l| format!("{l}\n")).collect();
    let file = dir.join("cut.toml");
    std::fs::write(&file, cut).expect("scenario");
    let out = Command::new(env!("CARGO_BIN_EXE_ehs"))
        .arg("run")
        .arg(&file)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .expect("ehs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("key `controller.u_max`") && err.contains("model `second_order` has no bench file"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_unknown_model_lists_the_registered_ones() {
    let dir = scratch("unknown");
    let file = dir.join("x.toml");
    std::fs::write(&file, "model = \"maglev\"\nname = \"x\"\ndescription = \"x\"\nduration = 1.0\n").expect("scenario");
    let out = Command::new(env!("CARGO_BIN_EXE_ehs")).arg("run").arg(&file).output().expect("ehs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    for name in controller::models::NAMES {
        assert!(err.contains(name), "{err}");
    }
    assert!(err.contains("unknown model `maglev`") && err.contains("controller/models/NAME.model"), "{err}");
    let law = Command::new(env!("CARGO_BIN_EXE_ehs"))
        .args(["law", "--model", "maglev", "--input"])
        .arg(&file)
        .output()
        .expect("ehs");
    assert!(String::from_utf8_lossy(&law.stderr).contains("--model: unknown model `maglev`"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ehs_law_evaluates_the_named_model() {
    let dir = scratch("law");
    let input = dir.join("in.csv");
    std::fs::write(&input, "q,w,k,c,m,rho1,rho2,r0,r1,r2\n0.1,0.0,4.0,0.5,2.0,10.0,20.0,0.0,0.0,0.0\n").expect("csv");
    let out = Command::new(env!("CARGO_BIN_EXE_ehs"))
        .args(["law", "--model", "second_order", "--input"])
        .arg(&input)
        .output()
        .expect("ehs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let row: Vec<&str> = lines.next().expect("row").split(',').collect();
    let u = row[header.iter().position(|h| *h == "u").expect("u column")].parse::<f64>().expect("number");
    // The same law through the generated function.
    use controller::models::second_order as so;
    let v = so::law(
        so::State { q: 0.1, w: 0.0 },
        so::Params { k: 4.0, c: 0.5 },
        so::Known { m: 2.0 },
        so::Gains { rho1: 10.0, rho2: 20.0 },
        so::Reference { r0: 0.0, r1: 0.0, r2: 0.0 },
    );
    assert_eq!(u, v.u);
    std::fs::remove_dir_all(&dir).ok();
}

/// A layout of the given names (docs empty).
fn layout(states: &[&str], params: &[&str]) -> sim::record::Layout {
    let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    sim::record::Layout {
        model: "probe".into(),
        states: v(states),
        state_docs: vec![String::new(); states.len()],
        params: v(params),
        param_docs: vec![String::new(); params.len()],
        input: "u".into(),
        input_doc: String::new(),
    }
}

#[test]
fn a_model_name_equal_to_a_logged_column_is_refused_naming_both() {
    // Found with a probe model whose damping was called `d`: the run simulated, then writing
    // timeseries.csv failed. Now `run_with` refuses it before the first step.
    assert_eq!(layout(&["p", "v"], &["a", "b"]).column_clash(), None);
    let why = layout(&["p", "v"], &["a", "d"]).column_clash().expect("clash");
    assert!(why.contains("two columns `d`") && why.contains("estimated parameter `d`"), "{why}");
    let why = layout(&["k_hat", "v"], &["k"]).column_clash().expect("clash");
    assert!(why.contains("state `k_hat`") && why.contains("the estimate of `k`"), "{why}");
    let why = layout(&["t", "v"], &["k"]).column_clash().expect("clash");
    assert!(why.contains("two columns `t`") && why.contains("state `t`"), "{why}");
    let why = layout(&["x", "monitor"], &["k"]).column_clash().expect("clash");
    assert!(why.contains("state `monitor`") && why.contains("fixed column `monitor`"), "{why}");
}

/// A model without a bench file gives every value its run reads, and only those: in fixed mode
/// no `[identifier]` (it runs none), with the dither off no `dither.rms`, `omega` or `seed`.
/// Adaptive mode still needs `[identifier]`, naming the first missing key; a dither key given
/// while it is off is still checked.
#[test]
fn a_model_without_bench_needs_no_keys_its_run_does_not_read() {
    use controller::models::second_order::SecondOrder;
    use sim::scenario::{ControllerMode, Scenario};
    let full = std::fs::read_to_string(FULL).expect("fixture");
    let dither_off: String = full
        .lines()
        .filter(|l| !(l.starts_with("rms") || l.starts_with("omega") || l.starts_with("seed = 2")))
        .map(|l| format!("{}\n", l.replace("enabled = true ", "enabled = false")))
        .collect();
    assert!(dither_off.contains("enabled = false") && !dither_off.contains("rms ="), "{dither_off}");
    let sc = Scenario::<SecondOrder>::from_toml_str(&dither_off, "off.toml", None).expect("dither off, no keys");
    assert!(sc.dither.is_none() && sc.identifier.is_some());
    let bad = dither_off.replace("enabled = false", "enabled = false\nomega = -3.0");
    let e = Scenario::<SecondOrder>::from_toml_str(&bad, "bad.toml", None).unwrap_err().to_string();
    assert!(e.contains("dither.omega") && e.contains("> 0"), "{e}");

    let cut = &dither_off[..dither_off.find("[identifier]").expect("section")];
    let fixed = cut.replace("mode = \"adaptive\"", "mode = \"fixed\"");
    let sc = Scenario::<SecondOrder>::from_toml_str(&fixed, "fixed.toml", None).expect("fixed mode, no [identifier]");
    assert_eq!(sc.controller.mode, ControllerMode::Fixed);
    assert!(sc.identifier.is_none());
    let run = sim::run::run(&Scenario { duration: 0.5, ..sc }, |_| {}).expect("runs");
    assert!(run.samples.last().expect("samples").e1.abs() < 1e-2, "{:?}", run.samples.last());
    let e = Scenario::<SecondOrder>::from_toml_str(cut, "adaptive.toml", None).unwrap_err().to_string();
    assert!(e.contains("identifier.p0") && e.contains("no bench file"), "{e}");
}
