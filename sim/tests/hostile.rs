//! Issue 10, the scenario side: hostile values are refused at load with the scenario key, the
//! user's file:line:col and the admissible range, and a run that loads but whose numbers mean
//! nothing says so in its `health` and exits with status 3. One test per class of the issue.

use controller::Ehs;
use sim::report::{Health, MEANINGLESS_LAW_FAILURES};
use sim::run::RunStats;
use sim::scenario::{Scenario, ScenarioError};
use std::process::Command;

const HEAD: &str = "name = \"t\"\ndescription = \"d\"\nduration = 0.2\n";

fn err(body: &str) -> (String, usize, usize, String, String) {
    match Scenario::<Ehs>::from_toml_str(&format!("{HEAD}{body}"), "user.toml", None) {
        Ok(_) => panic!("accepted:\n{body}"),
        Err(ScenarioError::Invalid { file, line, col, key, message })
        | Err(ScenarioError::Toml { file, line, col, key, message }) => (file, line, col, key, message),
        Err(e) => panic!("{body}: not located: {e}"),
    }
}

#[test]
fn friction_coupling_of_either_sign_is_checked_on_the_effective_friction_with_its_range() {
    // ×10 load: 1 + k·9 > 0 needs k > −1/9; a load dropping to 0.2: 1 − 0.8k > 0 needs k < 1.25.
    let (file, line, _, key, m) = err("[friction]\nload_coupling = -0.2\n");
    assert_eq!((file.as_str(), line, key.as_str()), ("user.toml", 5, "friction.load_coupling"), "{m}");
    assert!(m.contains("(-1.11111111111111") && m.contains("e-1, inf)"), "{m}");
    let (_, line, _, key, m) =
        err("[friction]\nload_coupling = 2.0\n[load]\nkind = \"steps\"\npoints = [[0.1, 0.2]]\n");
    assert_eq!((line, key.as_str()), (5, "friction.load_coupling"), "{m}");
    assert!(m.contains("(-inf, 1.25e0)"), "{m}");
    // inside the range both signs load
    for k in ["-0.1", "1.2"] {
        let body = format!("{HEAD}[friction]\nload_coupling = {k}\n[load]\nkind = \"steps\"\npoints = [[0.1, 0.2]]\n");
        Scenario::<Ehs>::from_toml_str(&body, "user.toml", None).unwrap_or_else(|e| panic!("{k}: {e}"));
    }
    // Two schedules on one truth whose product leaves f64: the effective value is checked.
    let (_, line, _, key, m) = err(
        "[factors.wc]\nkind = \"steps\"\npoints = [[0.1, 1e60]]\n[load]\nkind = \"steps\"\npoints = [[0.1, 1e60]]\n",
    );
    assert_eq!(key, "factors.wc", "{m}");
    assert_eq!(line, 4, "{m}");
    assert!(m.contains("must stay > 0") && m.contains("e120"), "{m}");
}

#[test]
fn extra_items_of_a_pair_are_an_error_not_dropped() {
    let (file, line, _, key, m) = err("[load]\nkind = \"steps\"\npoints = [[0.1, 2.0, 3.0]]\n");
    assert_eq!((file.as_str(), line, key.as_str()), ("user.toml", 6, "load.points[0]"), "{m}");
    assert!(m.contains("invalid length 3, expected [time, value] (2 numbers)"), "{m}");
    let (_, line, _, key, m) = err("[reference]\nkind = \"steps\"\nsteps = [[0.5, 1.0], [1.0]]\n");
    assert_eq!((line, key.as_str()), (6, "reference.steps[1]"), "{m}");
    assert!(m.contains("invalid length 1, expected [time, value]"), "{m}");
}

#[test]
fn a_noise_quantum_that_breaks_the_quantiser_is_refused_with_its_range() {
    for q in ["1e-320", "1e-13", "1e13"] {
        let (file, line, col, key, m) = err(&format!("[noise]\nquantum = {{ x1 = {q} }}\n"));
        assert_eq!(file, "user.toml", "{q}: {m}");
        assert_eq!(line, 5, "{q}: {m}");
        assert!(col > 1, "{q}: {m}");
        assert!(key.starts_with("noise.quantum"), "{q}: {key}");
        assert!(m.contains("1e-12") || m.contains("1e-100"), "{q}: {m}");
    }
    Scenario::<Ehs>::from_toml_str(&format!("{HEAD}[noise]\nquantum = {{ x1 = 1e-6 }}\n"), "u.toml", None)
        .expect("an encoder-like quantum loads");
}

#[test]
fn finite_but_absurd_values_are_refused_where_they_are_written() {
    // gains beyond what one sample can correct, amplitudes, noise, dither of 1e300
    for (body, want_key, range) in [
        ("[controller]\ngains = { rho1 = 1e300 }\n", "controller.gains", "1e100"),
        ("[controller]\ngains = { rho1 = 5e4 }\n", "controller.gains.rho1", "rho1 < 2e4"),
        ("[reference]\namplitude = 1e300\n", "reference.amplitude", "1e100"),
        ("[noise]\nsigma = { x1 = 1e300 }\n", "noise.sigma.x1", "1e100"),
        ("[dither]\nrms = 1e300\n", "dither.rms", "1e100"),
        ("[sim]\nsample_time = 1e-320\n", "sim.sample_time", "1e-100"),
        ("[noise]\nsigma = { x2 = 5000.0 }\n", "noise.sigma.x2", "≤ 1000"),
        ("[sim]\nstart_on_reference = false\ninitial_state = { x2 = 1e60 }\n", "sim.initial_state.x2", "≤ 1000"),
    ] {
        let (file, line, _, key, m) = err(body);
        assert_eq!(file, "user.toml", "{body}: {m}");
        assert!(line == 5 || line == 6, "{body}: {m}");
        assert!(key.starts_with(want_key), "{body}: key {key}");
        assert!(m.contains(range), "{body}: {m}");
    }
}

#[test]
fn messages_name_the_scenario_key_and_the_users_file_before_any_run() {
    // the identifier's internal settings (svf_bandwidth, alpha_max, p_reset_max) are met
    // through scenario keys: the error names those keys, with the admissible range
    for (body, key, line, range) in [
        ("[identifier]\nsvf_omega = 6000.0\n", "identifier.svf_omega", 5, "≤ 5e3"),
        ("[identifier]\np0 = 1e9\n", "identifier.p0", 5, "≤ 1e8"),
        ("[params]\nwb = -2.0\n", "params.wb", 5, "> 0"),
    ] {
        let (file, l, _, k, m) = err(body);
        assert_eq!((file.as_str(), l, k.as_str()), ("user.toml", line, key), "{body}: {m}");
        assert!(m.contains(range), "{body}: {m}");
        for internal in ["svf_bandwidth", "alpha_max", "p_reset_max", "nominal must"] {
            assert!(!m.contains(internal), "{body}: internal name in {m}");
        }
    }
    let long = "name = \"t\"\ndescription = \"d\"\nduration = 2.0\n[sim]\nsample_time = 0.6\noutput_interval = 0.6\n[controller]\ngains = { rho1 = 1.0, rho2 = 1.0, rho3 = 1.0, rho4 = 1.0 }\n";
    match Scenario::<Ehs>::from_toml_str(long, "user.toml", None) {
        Err(ScenarioError::Invalid { line, key, message, .. }) => {
            assert_eq!((line, key.as_str()), (5, "sim.sample_time"), "{message}");
            assert!(message.contains("< 0.5 s") && !message.contains("alpha_max"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // A value from the bench that the user's values make wrong: the error is in the user's
    // file (here its first line), and names the bench line the value came from.
    let (file, line, col, key, m) = err("[physical]\nsupply_pressure = 1e-90\n");
    assert_eq!((file.as_str(), line, col, key.as_str()), ("user.toml", 1, 1, "sim.start_on_reference"), "{m}");
    assert!(m.contains("no finite x(0)") && m.contains("scenarios/bench.toml (bundled):41:1"), "{m}");
    // A step between the last logged sample and the end is not the report's step: the report
    // (computed after the whole run) would otherwise refuse it.
    let body = "name = \"t\"\ndescription = \"d\"\nduration = 0.25\n[sim]\noutput_interval = 0.1\n[load]\nkind = \"steps\"\npoints = [[0.22, 2.0]]\n";
    let sc = Scenario::<Ehs>::from_toml_str(body, "user.toml", None).expect("loads");
    let res = sim::run::run(&sc, |_| {}).expect("runs");
    sim::report::Report::compute(&res.layout, &res.samples, res.step_time, &Default::default())
        .expect("the report of a loaded scenario never fails after the run");
}

#[test]
fn the_cost_is_estimated_up_front_and_runs_past_the_limit_are_refused() {
    let sc = Scenario::<Ehs>::from_toml_str(HEAD, "user.toml", None).expect("loads");
    let e = sc.estimate();
    assert_eq!((e.steps, e.samples), (2000, 201));
    assert!(e.seconds > 0.0 && e.seconds < 0.01 && e.csv_bytes > 0, "{e:?}");
    // memory: each sample is its struct (the paper's vectors fit inline); a larger model's
    // vectors spill to the heap and count
    assert_eq!(e.memory_bytes, 201 * size_of::<sim::record::Sample>() as u64);
    assert_eq!(sim::scenario::sample_bytes(4, 6), size_of::<sim::record::Sample>() as u64);
    assert_eq!(sim::scenario::sample_bytes(12, 6) - sim::scenario::sample_bytes(4, 6), 12 * 8 + 16);
    assert_eq!(sim::scenario::sample_bytes(4, 9) - sim::scenario::sample_bytes(4, 6), 2 * (9 * 8 + 16));
    // 0.2 s at h = 1e-10 is 2e9 steps: refused by the loader (`err` only loads), so before
    // anything is built or run
    let (_, line, _, key, m) = err("[sim]\nsample_time = 1e-10\noutput_interval = 1e-3\n");
    assert_eq!((line, key.as_str()), (3, "duration"), "{m}");
    assert!(m.contains("steps") && m.contains("limit"), "{m}");
    // horizon mode costs more a step: 4000 s of the paper's h with N = 10 is refused
    let body = "name = \"t\"\ndescription = \"d\"\nduration = 4000.0\n[limits]\nmode = \"horizon\"\nhorizon = 10\n";
    match Scenario::<Ehs>::from_toml_str(body, "user.toml", None) {
        Err(ScenarioError::Invalid { key, message, .. }) => assert_eq!(key, "duration", "{message}"),
        other => panic!("{other:?}"),
    }
    // the CLI says the estimate before running
    let dir = std::env::temp_dir().join(format!("ehs-hostile-est-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("short.toml");
    std::fs::write(&f, HEAD).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ehs")).arg("run").arg(&f).arg("--out").arg(&dir).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("2000 steps, 201 samples") && stderr.contains("estimated"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn run_health_counts_unusable_evaluations_and_flags_a_meaningless_run() {
    let stats = |non_finite: u64, clipped: u64| RunStats { steps: 999, non_finite, clipped, ..RunStats::default() };
    let ok = Health::assess(&stats(0, 0), &[]);
    assert_eq!((ok.law.ok, ok.law_failed, ok.meaningless.is_none()), (1.0, 0.0, true));
    let warned = Health::assess(&stats(100, 950), &[]);
    assert_eq!(warned.law.non_finite, 0.1);
    assert_eq!(warned.warnings.len(), 2, "{:?}", warned.warnings);
    assert!(warned.meaningless.is_none());
    let n = (MEANINGLESS_LAW_FAILURES * 1000.0) as u64 + 1;
    let bad = Health::assess(&stats(n, 0), &[]);
    assert!(bad.meaningless.as_deref().is_some_and(|m| m.contains("non-finite")), "{bad:?}");

    // A real run whose every law evaluation is non-finite (a quantum of 1e-320, set past the
    // loader, which refuses it): meaningless, with the reason.
    let mut sc = Scenario::<Ehs>::from_toml_str(HEAD, "user.toml", None).unwrap();
    sc.plant.noise.quantum[0] = 1e-320;
    let res = sim::run::run(&sc, |_| {}).unwrap();
    let h = Health::assess(&res.stats, &res.samples);
    assert!(h.law.non_finite > 0.999, "{h:?}");
    assert!(h.meaningless.as_deref().is_some_and(|m| m.contains("100.0 %")), "{h:?}");
    assert!(h.summary().contains("MEANINGLESS RUN"), "{}", h.summary());
    // `ehs run` of a run with loud warnings: the health block is printed and in report.json
    let dir = std::env::temp_dir().join(format!("ehs-hostile-health-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("far.toml");
    std::fs::write(&f, format!("{HEAD}[sim]\nstart_on_reference = false\n[reference]\noffset = 1e40\n")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ehs")).arg("run").arg(&f).arg("--out").arg(&dir).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("run health") && stdout.contains("WARNING: a limit changed the command"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert!(json["health"]["limits_active"].as_f64().unwrap() > 0.9, "{}", json["health"]);
    std::fs::remove_dir_all(&dir).ok();

    // the bundled runs are healthy (the paper's lost loop is a result, not a meaningless run)
    for name in ["paper-adaptive", "valve-limits"] {
        let sc = Scenario::<Ehs>::load(name).unwrap();
        let mut sc = sc;
        sc.duration = 1.0;
        let res = sim::run::run(&sc, |_| {}).unwrap();
        let h = Health::assess(&res.stats, &res.samples);
        assert!(h.meaningless.is_none() && h.nonfinite_samples == 0, "{name}: {h:?}");
    }
}
