//! Scenarios: bundled files load, overrides act, errors locate the key, the physical-to-model
//! conversion and the sampling criterion give law.md's numbers.

use approx::assert_relative_eq;
use controller::{Ehs, Gains};
use sim::scenario::{
    BENCH_TOML, ControllerMode, ReferenceSpec, Scenario, ScenarioError, bundled_names, model_params, sampling_criterion,
};
use sim::signals::Waveform;

fn load(name: &str) -> Scenario {
    match Scenario::<Ehs>::load(name) {
        Ok(s) => s,
        Err(e) => panic!("{name}: {e}"),
    }
}

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::<Ehs>::from_toml_str(text, "test.toml", None)
}

const HEAD: &str = "name = \"t\"\ndescription = \"d\"\nduration = 1.0\n";

#[test]
fn every_bundled_scenario_loads() {
    let names = bundled_names();
    for n in ["paper-adaptive", "paper-adaptive-noisy", "paper-nonadaptive", "paper-gains", "beta-drop", "supply-drop"]
    {
        assert!(names.contains(&n), "{n} not bundled");
    }
    for n in names {
        // Each bundled scenario names its model (default the paper's), loaded as that model.
        let text = sim::scenario::BUNDLED.iter().find(|(b, _)| *b == n).map(|b| b.1).expect("bundled text");
        let model = sim::scenario::model_of(text).expect("TOML");
        controller::with_model!(model.as_str(), check_bundled(n)).unwrap_or_else(|| panic!("{n}: model {model}"));
    }
}

/// A bundled scenario of model `M` loads, is named after its file and builds its reference.
fn check_bundled<M: controller::Model>(n: &str) {
    let s = Scenario::<M>::load(n).unwrap_or_else(|e| panic!("{n}: {e}"));
    assert_eq!(s.name, n, "the file's name field matches its bundled name");
    assert!(!s.description.is_empty());
    assert!(s.duration > 0.0);
    assert!(s.origin.contains(n));
    s.reference_generator().expect("reference");
}

#[test]
fn bench_files_and_scenarios_are_the_files_of_the_folder() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios");
    let mut stems: Vec<String> = std::fs::read_dir(dir)
        .expect("scenarios folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().expect("stem").to_string_lossy().to_string())
        .collect();
    stems.sort();
    let (benches, scenarios): (Vec<String>, Vec<String>) =
        stems.into_iter().partition(|s| s == "bench" || s.ends_with("-bench"));
    assert_eq!(bundled_names(), scenarios.iter().map(String::as_str).collect::<Vec<_>>());
    let models: Vec<&str> = sim::scenario::FOUND_BENCHES.iter().map(|b| b.0).collect();
    assert_eq!(models.len(), benches.len());
    assert!(models.contains(&"ehs") && models.contains(&"dc_motor"), "{models:?}");
    // Each bench file belongs to a registered model: one for a model that is not there is never
    // read (the build warns about it as well).
    for m in &models {
        assert!(controller::models::NAMES.contains(m), "a bench file for `{m}`, not a model: {:?}", controller::models::NAMES);
    }
    // The paper's variants take its bench.
    assert_eq!(sim::scenario::bench_for("ehs_coulomb"), Some(BENCH_TOML));
    assert_eq!(sim::scenario::bench_for("no_such_model"), None);
}

#[test]
fn physical_to_model_conversion() {
    let s = load("paper-adaptive");
    let (p, k) = model_params(&s.physical.expect("the paper bench has [physical]"));
    assert_relative_eq!(p.pa, 4.63e5, max_relative = 1e-3);
    assert_relative_eq!(p.pa, 2.0 * 7000.0 * 0.61 / (20.0 * 8.5e-7f64.sqrt()), max_relative = 1e-12);
    assert_relative_eq!(p.pb, 14.0, max_relative = 1e-12);
    assert_relative_eq!(p.pc, 420.0, max_relative = 1e-12);
    assert_relative_eq!(p.wa, 30.0, max_relative = 1e-12);
    assert_relative_eq!(p.wb, 2.0, max_relative = 1e-12);
    assert_relative_eq!(p.wc, 2.0, max_relative = 1e-12);
    assert_relative_eq!(k.ra, 50.0, max_relative = 1e-12);
    assert_relative_eq!(k.rb, 1.325, max_relative = 1e-12);
    assert_eq!(k.Ps, 70.0);
    assert_eq!(k.a, 1e4);
    assert_eq!(s.nominal, p);
    assert_eq!(s.controller.known, k);
    assert_eq!(s.plant.known, k);
}

#[test]
fn paper_adaptive_is_the_papers_experiment() {
    let s = load("paper-adaptive");
    assert_eq!(s.duration, 20.0);
    assert_eq!(s.sample_time, 1e-4);
    assert_eq!(s.output_every(), 10);
    assert_eq!(s.steps(), 200_000);
    assert_eq!(s.controller.mode, ControllerMode::Adaptive);
    assert_eq!(s.controller.gains, Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 });
    assert_eq!(s.controller.paper_gains, Some(Gains { rho1: 50.0, rho2: 150.0, rho3: 40.0, rho4: 0.001 }));
    assert_eq!((s.controller.u_min, s.controller.u_max), (-10.0, 10.0));
    match &s.reference {
        ReferenceSpec::Sine(sine) => {
            assert_relative_eq!(sine.amplitude, 2.0 * std::f64::consts::PI);
            assert_eq!(sine.frequency, 2.0);
        }
        other => panic!("{other:?}"),
    }
    let d = s.dither.expect("dither on");
    assert_eq!((d.rms, d.omega), (2e-3, 300.0));
    assert_eq!(s.plant.noise.sigma, [0.0; 4]);
    assert_eq!(s.plant.truth_at(12.2399).wc, 2.0);
    assert_eq!(s.plant.truth_at(12.24).wc, 20.0);
    assert_eq!(s.identifier.as_ref().unwrap().p0, 5000.0);
    assert_eq!(s.identifier.as_ref().unwrap().lambda, 0.99);
    assert_relative_eq!(s.identifier.as_ref().unwrap().initial.wa, 0.8 * 30.0, max_relative = 1e-12);
}

#[test]
fn overrides_take_effect() {
    let noisy = load("paper-adaptive-noisy");
    assert_eq!(noisy.plant.noise.sigma, [1e-4, 0.05, 0.05, 2.65e-5]);
    assert_eq!(noisy.plant.noise.seed, 11);

    let na = load("paper-nonadaptive");
    assert_eq!(na.controller.mode, ControllerMode::Fixed);
    assert_relative_eq!(na.controller.estimates.pa, 0.5 * na.nominal.pa, max_relative = 1e-12);
    assert_relative_eq!(na.controller.estimates.wa, na.nominal.wa, max_relative = 1e-12);
    assert!(na.dither.is_none());
    match &na.reference {
        ReferenceSpec::Sine(s) => {
            assert_eq!(s.frequency, 1.0);
            assert_relative_eq!(s.amplitude, 2.0 * std::f64::consts::PI);
        }
        other => panic!("{other:?}"),
    }

    let pg = load("paper-gains");
    assert_eq!(Some(pg.controller.gains), pg.controller.paper_gains);

    let b = load("beta-drop");
    assert_relative_eq!(b.plant.truth_at(10.0).pa, 0.75 * b.nominal.pa, max_relative = 1e-12);
    assert_relative_eq!(b.plant.truth_at(20.0).pc, 0.5 * 420.0, max_relative = 1e-12);
    assert_eq!(b.plant.truth_at(15.0).wc, 2.0, "load step removed");

    let sd = load("supply-drop");
    assert_relative_eq!(sd.plant.known_at(6.0).Ps, 56.0, max_relative = 1e-12);
    assert_eq!(sd.controller.known.Ps, 70.0, "the controller keeps the nominal Ps");

    // an inline scenario overriding bench numbers
    let text = format!(
        "{HEAD}[physical]\nbulk_modulus = 3500.0\n[sim]\noutput_interval = 5e-4\n[reference]\nkind = \"steps\"\nsteps = [[0.1, 1.0]]\nprefilter_omega = 40.0\n[friction]\nload_coupling = 0.0\n[identifier]\ninitial_factors = {{ pa = 0.5, pb = 0.5, pc = 0.5 }}\n"
    );
    let s = parse(&text).expect("parse");
    assert_relative_eq!(s.nominal.pa, 4.6315e5 / 2.0, max_relative = 1e-3);
    assert_relative_eq!(s.nominal.pb, 7.0, max_relative = 1e-12);
    assert_eq!(s.nominal.wa, 30.0, "untouched numbers stay the bench's");
    assert_eq!(s.output_every(), 5);
    assert!(s.plant.factors.iter().all(|f| f.name != "wb"), "no friction coupling: no schedule on wb");
    assert_eq!(s.plant.factor_at("wc", 13.0), 10.0, "the load step still acts on wc");
    assert_relative_eq!(s.identifier.as_ref().unwrap().initial.pa, 0.5 * s.nominal.pa, max_relative = 1e-12);
    match &s.reference {
        ReferenceSpec::Filtered { waveform: Waveform::Steps { initial, steps }, omega } => {
            assert_eq!((*initial, steps.as_slice(), *omega), (0.0, &[(0.1, 1.0)][..], 40.0));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn initial_state_on_the_reference_or_given() {
    let s = load("paper-adaptive");
    // 2π·sin(4πt): x2(0) = 8π², x3(0) = (wb·x2 + wc)/wa
    let x2 = 8.0 * std::f64::consts::PI.powi(2);
    assert_relative_eq!(s.x0.x1, 0.0);
    assert_relative_eq!(s.x0.x2, x2, max_relative = 1e-12);
    assert_relative_eq!(s.x0.x3, (2.0 * x2 + 2.0) / 30.0, max_relative = 1e-12);
    assert!(s.x0.x4 > 0.0 && s.x0.x4 < 0.265, "x4(0) = {}", s.x0.x4);
    assert_eq!(s.plant.clamps, vec![sim::plant::Clamp { state: 2, bound: 2 }], "|x3| ≤ Ps");
    assert_eq!(s.plant.max_halvings, 16);
    let t = parse(&format!(
        "{HEAD}[sim]\nstart_on_reference = false\ninitial_state = {{ x1 = 0.1, x3 = 1.0 }}\nstate_limits = {{}}\n"
    ))
    .expect("parse");
    assert_eq!(t.x0.to_array(), [0.1, 0.0, 1.0, 0.0]);
    assert!(t.plant.clamps.is_empty());
    match parse(&format!("{HEAD}[sim]\nstart_on_reference = false\ninitial_state = {{ x3 = 90.0 }}\n")) {
        Err(ScenarioError::Invalid { line, key, .. }) => {
            assert_eq!((line, key.as_str()), (6, "sim.initial_state.x3"))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn sampling_criterion_numbers() {
    let s = load("paper-adaptive");
    let c = s.sampling_check().expect("the paper model has rho3, rho4, pa, Ps");
    assert_relative_eq!(c.pa_g, 3.875e6, max_relative = 1e-3);
    assert!((c.margin - 36.0).abs() < 1.0, "default margin {}", c.margin);
    assert!(c.warning.is_none());
    assert_relative_eq!(c.omega_n, 1060.0, max_relative = 0.01);
    assert_relative_eq!(c.damping, 0.94, max_relative = 0.01);
    let p = s.sampling_check_for(&s.controller.paper_gains.expect("paper gains")).expect("paper model");
    assert!((1.0 / p.margin - 469.0).abs() < 5.0, "paper violation {}", 1.0 / p.margin);
    assert_relative_eq!(p.omega_n, 19_400.0, max_relative = 0.01);
    assert!(p.damping < 0.0011);
    let w = p.warning.expect("paper gains warn");
    assert!(w.contains("469"), "{w}");
    // the paper-gains scenario warns by itself
    assert!(load("paper-gains").sampling_check().expect("paper model").warning.is_some());
    // the bare function
    let c = sampling_criterion(1.0, 1.0, 10.0, 0.01);
    assert_relative_eq!(c.margin, 4.0 / (100.0 * 0.01));
}

fn toml_err(text: &str) -> (usize, usize, String, String) {
    match parse(text) {
        Err(e @ ScenarioError::Toml { .. }) => {
            let shown = e.to_string();
            let ScenarioError::Toml { file, line, col, key, message } = e else { unreachable!() };
            assert_eq!(file, "test.toml");
            assert!(shown.starts_with(&format!("test.toml:{line}:{col}: key `{key}`")), "{shown}");
            (line, col, key, message)
        }
        Err(e) => panic!("expected a TOML error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn unknown_key_names_line_and_key() {
    let (line, col, key, msg) = toml_err(&format!("{HEAD}[reference]\nfrequency = 1.0\nfrequncy = 2.0\n"));
    assert_eq!((line, col), (6, 1));
    assert_eq!(key, "reference.frequncy");
    assert!(msg.contains("unknown field"), "{msg}");
    // a misspelt table
    let (line, _, key, _) = toml_err(&format!("{HEAD}\n[refrence]\nfrequency = 1.0\n"));
    assert_eq!((line, key.as_str()), (5, "refrence"));
    // a misspelt top-level key
    let (line, _, key, _) = toml_err(&format!("{HEAD}durations = 3\n"));
    assert_eq!((line, key.as_str()), (4, "durations"));
}

#[test]
fn wrong_type_names_line_and_key() {
    let (line, col, key, msg) = toml_err(&format!("{HEAD}[physical]\nbulk_modulus = \"7000\"\n"));
    assert_eq!((line, col), (5, 16));
    assert_eq!(key, "physical.bulk_modulus");
    assert!(msg.contains("invalid type"), "{msg}");
    // wrong array length points at the array
    let (line, _, key, _) = toml_err(&format!("{HEAD}[controller]\ngains = [1.0, 2.0, 3.0]\n"));
    assert_eq!((line, key.as_str()), (5, "controller.gains"));
    // unknown enum variant
    let (line, _, key, msg) = toml_err(&format!("{HEAD}[controller]\nmode = \"adaptiv\"\n"));
    assert_eq!((line, key.as_str()), (5, "controller.mode"));
    assert!(msg.contains("adaptive"), "{msg}");
    // a malformed element of a list of pairs
    let (line, _, key, _) = toml_err(&format!("{HEAD}[load]\npoints = [[1.0, 2.0], [3.0]]\n"));
    assert_eq!((line, key.as_str()), (5, "load.points[1]"));
}

#[test]
fn missing_required_value_names_line_and_key() {
    let (line, _, key, msg) = toml_err("name = \"t\"\ndescription = \"d\"\n[sim]\nsample_time = 1e-4\n");
    assert_eq!(key, "duration");
    assert_eq!(line, 1);
    assert!(msg.contains("missing field"), "{msg}");
    // a kind that needs a value the bench does not give
    match parse(&format!("{HEAD}[reference]\nkind = \"csv\"\n")) {
        Err(e @ ScenarioError::Invalid { .. }) => {
            let shown = e.to_string();
            let ScenarioError::Invalid { file, line, key, .. } = e else { unreachable!() };
            assert_eq!((file.as_str(), line, key.as_str()), ("test.toml", 4, "reference.csv"), "{shown}");
            assert!(shown.contains("missing required value"), "{shown}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn out_of_range_values_name_line_and_key() {
    match parse(&format!("{HEAD}[sim]\n\nsample_time = -1e-4\n")) {
        Err(ScenarioError::Invalid { file, line, col, key, message }) => {
            assert_eq!((file.as_str(), line, col, key.as_str()), ("test.toml", 6, 1, "sim.sample_time"));
            assert!(message.contains("> 0"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    match parse(&format!("{HEAD}[load]\npoints = [[2.0, 1.0], [1.0, 3.0]]\n")) {
        Err(ScenarioError::Invalid { line, key, message, .. }) => {
            assert_eq!((line, key.as_str()), (5, "load.points"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    match parse(&format!("{HEAD}[sim]\noutput_interval = 1.5e-4\n")) {
        Err(ScenarioError::Invalid { key, .. }) => assert_eq!(key, "sim.output_interval"),
        other => panic!("{other:?}"),
    }
    match parse(&format!("{HEAD}[controller]\nu_min = 5.0\nu_max = 1.0\n")) {
        Err(ScenarioError::Invalid { line, key, .. }) => {
            assert_eq!((line, key.as_str()), (6, "controller.u_max"))
        }
        other => panic!("{other:?}"),
    }
    // the excitation gate and the sine after a rest
    match parse(&format!("{HEAD}[identifier]\nexcitation_ratio = 0.5\n")) {
        Err(ScenarioError::Invalid { line, key, message, .. }) => {
            assert_eq!((line, key.as_str()), (5, "identifier.excitation_ratio"));
            assert!(message.contains("0 (gate off) or > 1"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    match parse(&format!("{HEAD}[reference]\nsine_start = 3.0\n")) {
        Err(ScenarioError::Invalid { key, message, .. }) => {
            assert_eq!(key, "reference.sine_start");
            assert!(message.contains("steps, ramp or csv"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    match parse(&format!("{HEAD}[reference]\nkind = \"steps\"\nsine_start = 3.0\nsine_ramp = 0.0\n")) {
        Err(ScenarioError::Invalid { key, message, .. }) => {
            assert_eq!(key, "reference.sine_ramp");
            assert!(message.contains("fade-in"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn syntax_error_names_line() {
    match parse(&format!("{HEAD}[sim\n")) {
        Err(ScenarioError::Toml { line, .. }) => assert_eq!(line, 4),
        other => panic!("{other:?}"),
    }
}

#[test]
fn files_by_path_and_unknown_names() {
    let dir = std::env::temp_dir().join(format!("sim-scenario-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("ref.csv"), "t,value\n0,0\n0.5,1\n1,1\n").expect("write csv");
    let path = dir.join("csv.toml");
    std::fs::write(&path, format!("{HEAD}[reference]\nkind = \"csv\"\ncsv = \"ref.csv\"\nprefilter_omega = 30.0\n"))
        .expect("write scenario");
    let p = path.to_str().expect("utf-8 path");
    let s = load(p);
    assert_eq!(s.origin, p);
    match &s.reference {
        ReferenceSpec::Filtered { waveform: Waveform::Table(t), omega } => {
            assert_eq!(t.points().len(), 3);
            assert_eq!(*omega, 30.0);
        }
        other => panic!("{other:?}"),
    }
    // a bad file names itself
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, format!("{HEAD}[noise]\nsigma = {{ x1 = \"x\" }}\n")).expect("write");
    let e = Scenario::<Ehs>::load(bad.to_str().expect("utf-8")).unwrap_err();
    let shown = e.to_string();
    assert!(shown.starts_with(&format!("{}:5:", bad.display())), "{shown}");
    assert!(shown.contains("noise.sigma"), "{shown}");
    // a CSV with a bad line: the error names the CSV file and line
    std::fs::write(dir.join("ref.csv"), "t,value\n0,0\n0.5,x\n").expect("write csv");
    let e = Scenario::<Ehs>::load(p).unwrap_err();
    let shown = e.to_string();
    assert!(shown.contains("ref.csv:3:"), "{shown}");
    std::fs::remove_dir_all(&dir).ok();

    match Scenario::<Ehs>::load("no-such-scenario") {
        Err(e @ ScenarioError::Unknown { .. }) => {
            assert!(e.to_string().contains("paper-adaptive"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(Scenario::<Ehs>::load("missing/dir/x.toml"), Err(ScenarioError::Io { .. })));
}

#[test]
fn bench_file_documents_every_number() {
    // every `key = value` line of bench.toml carries a source tag
    for (i, line) in BENCH_TOML.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') || l.starts_with('[') {
            continue;
        }
        if let Some((_, value)) = l.split_once('=') {
            let v = value.trim_start();
            let is_number = v.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '[');
            if is_number && !v.starts_with("[]") {
                assert!(
                    ["[paper", "[law.md]", "[assumed]"].iter().any(|t| l.contains(t)),
                    "bench.toml line {} has a number without a source: {l}",
                    i + 1
                );
            }
        }
    }
}

#[test]
fn runs_too_long_or_too_finely_logged_are_refused_before_any_work() {
    let head = "name = \"long\"\ndescription = \"d\"\n";
    let e = Scenario::<Ehs>::from_toml_str(&format!("{head}duration = 1.0e9\n"), "long.toml", None).unwrap_err();
    let shown = e.to_string();
    assert!(shown.contains("long.toml:3:") && shown.contains("duration") && shown.contains("steps"), "{shown}");
    let fine = format!("{head}duration = 4000.0\n[sim]\noutput_interval = 1.0e-4\n");
    let shown = Scenario::<Ehs>::from_toml_str(&fine, "fine.toml", None).unwrap_err().to_string();
    assert!(shown.contains("sim.output_interval") && shown.contains("log less often"), "{shown}");
    // The paper's 20 s at 1 ms logging is far inside both limits.
    Scenario::<Ehs>::from_toml_str(&format!("{head}duration = 20.0\n"), "ok.toml", None).expect("ordinary run");
}
