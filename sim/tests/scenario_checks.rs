//! Scenario values that used to be dropped, ignored or refused only after the simulation:
//! each is refused at load, naming its key at the scenario's file:line:col (or, for what only a
//! sweep cannot judge, when the sweep is planned).

use controller::Ehs;
use sim::scenario::{Scenario, Source};

fn header(extra: &str) -> String {
    format!("name = \"t\"\ndescription = \"d\"\nduration = 0.2\n{extra}")
}

fn refused(extra: &str, at: &str, key: &str, says: &str) {
    let text = header(extra);
    let e = Scenario::<Ehs>::from_toml_str(&text, "t.toml", None).expect_err(extra).to_string();
    assert!(e.starts_with(&format!("t.toml:{at}:")), "{extra}: located at {at}: {e}");
    assert!(e.contains(&format!("`{key}`")), "{extra}: names `{key}`: {e}");
    assert!(e.contains(says), "{extra}: says `{says}`: {e}");
}

#[test]
fn values_that_were_dropped_or_ignored_are_refused_at_their_key() {
    // A third number of a [lo, hi] range (it was dropped).
    refused(
        "[sweep]\nnoise_sigma = { x2 = [0.04, 0.05, 0.0] }\n",
        "5:22",
        "sweep.noise_sigma.x2",
        "invalid length 3, expected a range [lo, hi] (2 numbers)",
    );
    refused(
        "[sweep.steps.load]\nsize = [5.0, 15.0, 99.0]\ntime = [0.0, 0.1]\n",
        "5:8",
        "sweep.steps.load.size",
        "invalid length 3",
    );
    // Two steps at one time (the first never acted), and a step before the start.
    refused(
        "[load]\nkind = \"steps\"\npoints = [[0.1, 2.0], [0.1, 3.0]]\n",
        "6:1",
        "load.points",
        "a second step at 0.1 s",
    );
    refused("[load]\nkind = \"steps\"\npoints = [[-1.0, 2.0]]\n", "6:1", "load.points", "before the start");
    refused(
        "[factors.wa]\nkind = \"steps\"\npoints = [[0.05, 2.0], [0.05, 3.0]]\n",
        "6:1",
        "factors.wa.points",
        "a second step",
    );
    refused(
        "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[0.1, 1.0], [0.1, 2.0]]\n",
        "7:1",
        "reference.steps",
        "a second step at 0.1 s",
    );
    // Events the scenario sets after its own end (they never happened, silently).
    refused("[load]\nkind = \"steps\"\npoints = [[5.0, 10.0]]\n", "6:1", "load.points", "not inside the run [0, 0.2)");
    refused(
        "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[5.0, 1.0]]\n",
        "7:1",
        "reference.steps",
        "not inside the run",
    );
    // The same for a ramp, a later sine and the points of a linear schedule.
    refused(
        "[reference]\nkind = \"ramp\"\ninitial = 0.0\nstart = 3.0\nslope = 1.0\nprefilter_omega = 30.0\n",
        "7:1",
        "reference.start",
        "the ramp starts at 3 s, not inside the run",
    );
    refused(
        "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[0.1, 1.0]]\nsine_start = 3.0\nsine_ramp = 0.2\n",
        "8:1",
        "reference.sine_start",
        "the sine sets in at 3 s",
    );
    refused(
        "[load]\nkind = \"linear\"\npoints = [[3.0, 1.0], [4.0, 2.0]]\n",
        "6:1",
        "load.points",
        "point 1 at 4 s never acts: point 0 at 3 s is already past the run",
    );
    // A linear point past the end that shapes the last segment inside the run acts: loads.
    Scenario::<Ehs>::from_toml_str(&header("[load]\nkind = \"linear\"\npoints = [[0.1, 1.0], [4.0, 2.0]]\n"), "t.toml", None)
        .expect("acts inside the run");
    // A log interval longer than the run (one sample logged, a report of zeros).
    refused("[sim]\noutput_interval = 100.0\n", "5:1", "sim.output_interval", "longer than the run");
}

#[test]
fn a_bad_reference_value_is_named_by_its_own_key() {
    refused(
        "[reference]\nkind = \"steps\"\ninitial = nan\nsteps = [[0.1, 1.0]]\n",
        "6:1",
        "reference.initial",
        "initial value NaN",
    );
    refused(
        "[reference]\nkind = \"ramp\"\ninitial = 0.0\nstart = 0.0\nslope = nan\n",
        "8:1",
        "reference.slope",
        "must be finite",
    );
    refused(
        "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[0.05, 1.0]]\nsine_start = 0.1\nsine_ramp = 0.05\namplitude = nan\n",
        "10:1",
        "reference.amplitude",
        "amplitude",
    );
}

#[test]
fn what_only_a_sweep_cannot_judge_is_refused_when_the_sweep_is_planned() {
    // `ehs run` of this short scenario is fine; a sweep over it would judge nothing (the
    // default 1 s transient) or draw the bench's load step after its end.
    let run_ok = header("");
    Scenario::<Ehs>::from_toml_str(&run_ok, "t.toml", None).expect("runs");
    let plan = |text: &str| {
        let src = Source { text: text.to_string(), label: "t.toml".into(), base_dir: None };
        sim::sweep::Plan::<Ehs>::new("t.toml", src, 1).map(|_| ()).expect_err(text)
    };
    let e = plan(&run_ok);
    assert!(
        e.starts_with("t.toml:") && e.contains("`sweep.transient`") && e.contains("not shorter than the run"),
        "{e}"
    );
    let e = plan(&header("[sweep]\ntransient = 0.05\n"));
    assert!(e.contains("`sweep.steps.load.time`") && e.contains("bench") && e.contains("never"), "{e}");
    let e = plan(&header(
        "[sweep]\ntransient = 0.05\nsteps = {}\n[sweep.drops.supply]\nsize = [0.0, 0.1]\ntime = [0.1, 0.3]\nramp = 0.01\n",
    ));
    assert!(e.starts_with("t.toml:9:") && e.contains("`sweep.drops.supply.time`"), "{e}");
    let ok = header("[sweep]\ntransient = 0.05\nsteps = {}\ndrops = {}\n");
    let src = Source { text: ok.clone(), label: "t.toml".into(), base_dir: None };
    sim::sweep::Plan::<Ehs>::new("t.toml", src, 1).expect("a sweep it can judge");
}

#[test]
fn messages_name_the_key_the_user_set() {
    // A zero truth that makes the law's start undefined: at `params.pa`, not at a key the
    // scenario does not set.
    refused("[params]\npa = 0.0\n", "5:1", "params.pa", "the truth at t = 0 has pa = 0");
    refused("[known]\nPs = 0.0\n", "5:1", "known.Ps", "has Ps = 0");
    // A duplicate key names itself.
    refused("duration = 0.3\n", "4:1", "duration", "`duration` is set a second time");
    // [physical] is the paper bench's: for another model it says so.
    let text = "model = \"dc_motor\"\n".to_string() + &header("[physical]\ntau_v = 0.02\n");
    let e = Scenario::<controller::models::dc_motor::DcMotor>::from_toml_str(&text, "t.toml", None)
        .expect_err("physical for dc_motor")
        .to_string();
    assert!(
        e.starts_with("t.toml:5:") && e.contains("`physical`") && e.contains("model `dc_motor` has other names"),
        "{e}"
    );
}

/// The CLI: an unknown model is located at its `model` key; an `--out` that is a file is
/// refused before any work, naming `--out`.
#[test]
fn the_cli_locates_the_model_key_and_refuses_a_file_as_out() {
    let d = std::env::temp_dir().join(format!("ehs-checks-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let sc = d.join("m.toml");
    std::fs::write(&sc, header("model = \"pendulum\"\n")).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ehs")).args(["run", sc.to_str().unwrap()]).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("m.toml:4:1: key `model`: unknown model `pendulum`"), "{e}");
    let file = d.join("afile.txt");
    std::fs::write(&file, "x").unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ehs"))
        .args(["run", "paper-adaptive", "--out", file.to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(e.contains("--out") && e.contains("is a file, not a folder"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

/// Keys the run would not read are refused, not ignored (they asked for something that would
/// silently not happen).
#[test]
fn a_key_the_run_would_not_read_is_refused() {
    let cases = [
        ("[reference]\ncsv = \"nonexistent.csv\"\n", "reference.csv", "reference.kind = \"sine\" does not read it"),
        ("[reference]\nsteps = [[0.1, 1.0]]\n", "reference.steps", "for kind = \"steps\""),
        ("[reference]\nprefilter_omega = 30.0\n", "reference.prefilter_omega", "does not read it"),
        (
            "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[0.1, 1.0]]\namplitude = 2.0\n",
            "reference.amplitude",
            "reference.sine_start",
        ),
        ("[controller]\nestimate_factors = { pa = 0.5 }\n", "controller.estimate_factors", "initial_factors"),
        ("[controller]\nmode = \"fixed\"\n[identifier]\nlambda = 0.5\n", "identifier", "runs no identifier"),
        (
            "[limits]\nmode = \"clip\"\nstates = { x4 = [-0.005, 0.005] }\n",
            "limits.states",
            "\"projection\" or \"horizon\"",
        ),
        ("[limits]\nhorizon = 8\n", "limits.horizon", "read only in limits.mode = \"horizon\""),
        (
            "[friction]\nload_coupling = 0.5\n[load]\nkind = \"steps\"\npoints = []\n",
            "friction.load_coupling",
            "[load] schedule",
        ),
        // The bench starts on the reference: an initial state was silently not used.
        ("[sim]\ninitial_state = { x1 = 0.1 }\n", "sim.initial_state", "start_on_reference = true puts x(0) on the reference"),
        // Dither off: its level and corner were silently not used.
        ("[dither]\nenabled = false\nrms = 0.01\n", "dither.rms", "switches the dither off"),
        ("[dither]\nenabled = false\nomega = 100.0\n", "dither.omega", "switches the dither off"),
        // No bound on x3 (the second-to-last state): the barrier's rate was silently not used.
        ("[limits]\nbarrier_rate = 100.0\n", "limits.barrier_rate", "only on a bound on `x3`"),
        (
            "[limits]\nbarrier_rate = 100.0\nstates = { x4 = [-0.005, 0.005] }\n",
            "limits.barrier_rate",
            "limits.states.x3",
        ),
    ];
    for (extra, key, says) in cases {
        let text = header(extra);
        let e = Scenario::<Ehs>::from_toml_str(&text, "t.toml", None).expect_err(extra).to_string();
        assert!(
            e.starts_with("t.toml:") && e.contains(&format!("`{key}`")) && e.contains("does not apply"),
            "{extra}: {e}"
        );
        assert!(e.contains(says), "{extra}: says `{says}`: {e}");
    }
    // The same keys where they apply load.
    for ok in [
        "[controller]\nmode = \"fixed\"\nestimate_factors = { pa = 0.5 }\n",
        "[limits]\nmode = \"horizon\"\nhorizon = 8\n",
        "[reference]\nkind = \"steps\"\ninitial = 0.0\nsteps = [[0.1, 1.0]]\nprefilter_omega = 30.0\n",
        "[sim]\nstart_on_reference = false\ninitial_state = { x1 = 0.1 }\n",
        "[dither]\nenabled = false\nseed = 7\n",
        "[limits]\nbarrier_rate = 100.0\nstates = { x3 = [-60.0, 60.0] }\n",
    ] {
        Scenario::<Ehs>::from_toml_str(&header(ok), "t.toml", None).expect(ok);
    }
}

/// Plausibility limits that reject every reading: the run is made, and its health says the
/// identifier learned nothing (it said nothing).
#[test]
fn an_identifier_that_rejects_its_samples_is_a_warning() {
    let sc = Scenario::<Ehs>::from_toml_str(&header("[identifier]\nstate_limits = { x2 = 1e-6 }\n"), "t.toml", None)
        .expect("loads");
    let res = sim::run::run(&sc, |_| {}).expect("runs");
    assert!(res.stats.identifier_skipped * 10 > res.stats.identifier_samples * 9, "{:?}", res.stats);
    let h = sim::report::Health::assess(&res.stats, &res.samples);
    assert!(h.warnings.iter().any(|w| w.contains("the identifier rejected")), "{:?}", h.warnings);
    // The bench's own limits: no such warning.
    let ok = Scenario::<Ehs>::from_toml_str(&header(""), "t.toml", None).expect("loads");
    let res = sim::run::run(&ok, |_| {}).expect("runs");
    let h = sim::report::Health::assess(&res.stats, &res.samples);
    assert!(!h.warnings.iter().any(|w| w.contains("identifier")), "{:?}", h.warnings);
}

/// A reference offset beyond what a double resolves: e1 cancels to 0 (it read as perfect
/// tracking); the health says why. The bench's own reference: no such warning.
#[test]
fn a_reference_beyond_double_resolution_is_a_warning() {
    let sc = Scenario::<Ehs>::from_toml_str(&header("[reference]\noffset = 1e17\n"), "t.toml", None).expect("loads");
    let res = sim::run::run(&sc, |_| {}).expect("runs");
    let h = sim::report::Health::assess(&res.stats, &res.samples);
    assert!(h.warnings.iter().any(|w| w.contains("where a double resolves only")), "{:?}", h.warnings);
    let ok = Scenario::<Ehs>::from_toml_str(&header(""), "t.toml", None).expect("loads");
    let res = sim::run::run(&ok, |_| {}).expect("runs");
    let h = sim::report::Health::assess(&res.stats, &res.samples);
    assert!(!h.warnings.iter().any(|w| w.contains("resolves")), "{:?}", h.warnings);
}

/// A quantum in the wrong units (1000 rad where 1 mrad was meant): the shaft sensor reads one
/// value while the shaft turns; the health says which sensor and why (noise far below the
/// quantum does not help). A fine quantum, noise-free or noisy: no such warning.
#[test]
fn a_sensor_that_reads_one_value_while_its_state_moves_is_a_warning() {
    let run = |noise: &str| {
        let sc = Scenario::<Ehs>::from_toml_str(&header(noise), "t.toml", None).expect("loads");
        let res = sim::run::run(&sc, |_| {}).expect("runs");
        sim::report::Health::assess(&res.stats, &res.samples).warnings
    };
    let w = run("[noise]\nquantum = { x1 = 1000.0 }\n");
    assert!(
        w.iter().any(|w| w.contains("sensor of `x1` read one value") && w.contains("noise.quantum.x1 = 1e3")),
        "{w:?}"
    );
    assert!(!w.iter().any(|w| w.contains("`x2`")), "{w:?}");
    let w = run("[noise]\nsigma = { x1 = 1e-4 }\nquantum = { x1 = 1000.0 }\n");
    assert!(w.iter().any(|w| w.contains("sensor of `x1` read one value")), "{w:?}");
    // A quantum far beyond anything the state reaches reads 0 throughout: the motion (12.6 rad)
    // is no millionth of 1e12, and was passed as jitter.
    let w = run("[noise]\nquantum = { x1 = 1e12 }\n");
    assert!(w.iter().any(|w| w.contains("sensor of `x1` read one value")), "{w:?}");
    // Beyond a state's plausibility limit, every plausible reading rounds to 0: refused, as a
    // σ that large is.
    let e = Scenario::<Ehs>::from_toml_str(&header("[noise]\nquantum = { x2 = 5000.0 }\n"), "t.toml", None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("noise.quantum.x2") && e.contains("identifier.state_limits.x2"), "{e}");
    for fine in ["[noise]\nquantum = { x1 = 1e-3 }\n", "[noise]\nsigma = { x1 = 1e-4 }\nquantum = { x1 = 1e-3 }\n"] {
        let w = run(fine);
        assert!(!w.iter().any(|w| w.contains("read one value")), "{fine}: {w:?}");
    }
}

/// The paper bench's [load] on another model: the message said `wc` is not a parameter (a name
/// the user never wrote); it now says what [load] is and what to use.
#[test]
fn a_paper_table_on_another_model_says_what_it_is() {
    use controller::models::dc_motor::DcMotor;
    let text = format!("model = \"dc_motor\"\n{}", header("[load]\nkind = \"steps\"\npoints = [[0.1, 2.0]]\n"));
    let e = Scenario::<DcMotor>::from_toml_str(&text, "t.toml", None).expect_err("no wc").to_string();
    assert!(e.contains("`load`") && e.contains("[load] is the paper bench's schedule on wc"), "{e}");
    assert!(e.contains("[factors.NAME]") && e.contains("model `dc_motor`"), "{e}");
}
