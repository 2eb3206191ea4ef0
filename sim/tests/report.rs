//! Metrics of `sim::report` on synthetic runs with hand-computable answers, edge cases, and the
//! CSV round trip of `sim::record`.

use std::f64::consts::PI;
use std::path::PathBuf;

use controller::Vector;
// The frozen published model (not the editable `models/ehs.model`): these tests use its numbers.
use controller::models::published::{EhsPublished as Ehs, Params, State};
use sim::record::{self, Layout, RecordError, Sample};
use sim::report::{self, Report, ReportConfig, ReportError};

const H: f64 = 1e-3;

fn nominal() -> Params {
    Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.63e5, pb: 14.0, pc: 420.0 }
}

/// The paper model's record layout.
fn layout() -> Layout {
    Layout::of::<Ehs>()
}

/// A typed value as the record's vector (the model's order).
fn v<V: Vector>(x: &V) -> sim::record::Values {
    (0..V::N).map(|i| x.get(i)).collect()
}

/// `record::values` is the model vector's fields in order, held inline.
#[test]
fn values_are_the_fields_in_order_inline() {
    let s = State { x1: 1.0, x2: -2.0, x3: 3.5, x4: 0.25 };
    let got = record::values(&s);
    assert_eq!(&got[..], &[1.0, -2.0, 3.5, 0.25]);
    assert!(!got.spilled());
    assert_eq!(got, v(&s));
}

/// Index of a parameter in `Sample::hat` / `Sample::truth`.
fn ix(name: &str) -> usize {
    Params::index_of(name).unwrap()
}

fn compute(s: &[Sample], step: Option<f64>, cfg: &ReportConfig) -> Result<Report, ReportError> {
    Report::compute(&layout(), s, step, cfg)
}

/// Samples at t = k·H for k = 0..=n, built by `f`, which starts from a default sample whose
/// estimates equal the nominal truth.
fn run(n: usize, f: impl Fn(f64, &mut Sample)) -> Vec<Sample> {
    (0..=n)
        .map(|k| {
            let t = k as f64 * H;
            let mut s = Sample {
                t,
                x: v(&State::default()),
                hat: v(&nominal()),
                truth: v(&nominal()),
                d: 1.5,
                ..Default::default()
            };
            f(t, &mut s);
            s
        })
        .collect()
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("report_tests");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn close(a: Option<f64>, b: f64, tol: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() <= tol)
}

#[test]
fn convergence_times_hand_computed() {
    // wa: 0.5·e^(−t/0.1) relative error enters ±5 % at t = 0.1·ln 10 = 0.2303 s → first sample 0.231.
    // wb: exact from the start → 0.
    // wc: enters at 0.1, leaves on [0.3, 0.4), back from 0.4 → 0.4.
    // pa: never within (×2) → None.
    // pb: within until 1.5, out at the very end → None (must *stay* until the step/end).
    // pc: exactly on the band edge (1.05×) counts as inside → 0.
    let s = run(2000, |t, s| {
        let p = nominal();
        s.hat[ix("wa")] = p.wa * (1.0 + 0.5 * (-t / 0.1).exp());
        s.hat[ix("wc")] = if t < 0.1 - 1e-12 || (0.3 - 1e-12..0.4 - 1e-12).contains(&t) { 3.0 } else { 2.05 };
        s.hat[ix("pa")] = 2.0 * p.pa;
        s.hat[ix("pb")] = if t < 1.5 { p.pb } else { 1.1 * p.pb };
        s.hat[ix("pc")] = 441.0; // 1.05 × 420
    });
    let r = compute(&s, None, &ReportConfig::default()).unwrap();
    let c = r.convergence_time;
    // One entry per estimated parameter, by the model's names in its order.
    let names: Vec<&str> = c.0.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, Params::NAMES);
    assert!(close(c.get("wa"), 0.231, 1e-12), "{:?}", c.get("wa"));
    assert_eq!(c.get("wb"), Some(0.0));
    assert!(close(c.get("wc"), 0.4, 1e-12), "{:?}", c.get("wc"));
    assert_eq!(c.get("pa"), None);
    assert_eq!(c.get("pb"), None);
    assert_eq!(c.get("pc"), Some(0.0));
    assert_eq!(c.at(ix("wb")), Some(0.0));
    assert_eq!(c.all(), None);
    assert_eq!(r.reconvergence_after_step, None);
}

#[test]
fn convergence_stops_at_the_step_and_reconvergence_follows_the_new_truth() {
    // Step at ts = 2 s: truth wc 2 → 20; the estimate follows 20 − 18·e^(−(t−ts)/0.1), within
    // 5 % of 20 once 18·e^(−s/0.1) ≤ 1, s ≥ 0.1·ln 18 = 0.28904 → first sample s = 0.290.
    // Before the step ŵc reaches the band at 0.5·e^(−t/0.2) ≤ 0.05, t = 0.2·ln 10 = 0.4605 → 0.461.
    let ts = 2.0;
    let s = run(4000, |t, s| {
        if t >= ts - 1e-12 {
            s.truth[ix("wc")] = 20.0;
            s.hat[ix("wc")] = 20.0 - 18.0 * (-(t - ts) / 0.1).exp();
        } else {
            s.hat[ix("wc")] = 2.0 * (1.0 + 0.5 * (-t / 0.2).exp());
        }
    });
    let r = compute(&s, Some(ts), &ReportConfig::default()).unwrap();
    assert!(close(r.convergence_time.get("wc"), 0.461, 1e-9), "{:?}", r.convergence_time.get("wc"));
    assert!(close(r.convergence_time.all(), 0.461, 1e-9));
    let re = r.reconvergence_after_step.unwrap();
    assert!(close(re.get("wc"), 0.290, 1e-9), "{:?}", re.get("wc"));
    assert_eq!(re.get("wa"), Some(0.0));
}

/// e1: a fast initial transient 0.2·e^(−t/0.02), steady 1 mrad sine at 2 Hz, and after the step
/// at 3 s a decay 0.05·e^(−(t−3)/0.1); u: 0.3·sin + 0.01 with a −0.8 V spike at 3.01 s.
fn step_run() -> Vec<Sample> {
    let ts = 3.0;
    run(5000, |t, s| {
        let sine = 1e-3 * (4.0 * PI * t).sin();
        s.e1 = if t < ts - 1e-12 { 0.2 * (-t / 0.02).exp() + sine } else { 0.05 * (-(t - ts) / 0.1).exp() };
        s.x1d = 2.0 * PI * (4.0 * PI * t).sin();
        s.x = v(&State { x1: s.x1d + s.e1, ..Default::default() });
        s.u = 0.3 * (4.0 * PI * t).sin() + 0.01;
        if (t - 3.01).abs() < 1e-9 {
            s.u = -0.8;
        }
        s.u_law = s.u;
        s.d = if (0.9995..1.0095).contains(&t) { -0.5 } else { 1.2 + t };
    })
}

#[test]
fn error_and_control_metrics_hand_computed() {
    let ts = 3.0;
    let s = step_run();
    let r = compute(&s, Some(ts), &ReportConfig::default()).unwrap();
    assert_eq!(r.n_samples, 5001);
    assert_eq!((r.t_start, r.t_end, r.step_time), (0.0, 5.0, Some(3.0)));
    // Overall max is the initial transient's start.
    assert_eq!(r.max_abs_e1, Some(0.2));
    assert_eq!(r.t_max_abs_e1, Some(0.0));
    // After the step: peak 0.05 at ts.
    assert!(close(r.max_abs_e1_after_step, 0.05, 1e-15));
    assert!(close(r.t_max_abs_e1_after_step, 3.0, 1e-12));
    assert!(close(r.post_step_peak_abs_e1, 0.05, 1e-15));
    // Pre-step max over [2, 3): the sine's amplitude (sin(4πt) = 1 at t = 2.125).
    assert!(close(r.pre_step_max_abs_e1, 1e-3, 1e-12), "{:?}", r.pre_step_max_abs_e1);
    // Threshold max(1e-3, 0.1·0.05) = 5e-3; 0.05·e^(−s/0.1) ≤ 5e-3 from s = 0.1·ln 10 = 0.23026 → 0.231.
    assert!(close(r.recovery_threshold, 5e-3, 1e-15));
    assert!(close(r.recovery_time, 0.231, 1e-9), "{:?}", r.recovery_time);
    // u peaks: −0.8 spike after the step; +0.31 before it (positive half-waves are larger).
    assert_eq!(r.u_peak_after_step, Some(-0.8));
    assert!(close(r.u_peak_before_step, 0.31, 1e-9), "{:?}", r.u_peak_before_step);
    assert_eq!(r.max_abs_u, Some(0.8));
    // RMS before over [1, 3): four whole periods of a 1 mrad sine (initial transient is 1e-22 there).
    assert!(close(r.rms_e1_before_step, 1e-3 / 2f64.sqrt(), 1e-12), "{:?}", r.rms_e1_before_step);
    // RMS after over [3, 5]: 2001 samples of 0.05·q^k, q = e^(−H/0.1): mean of squares is a
    // geometric sum.
    let q2 = (-2.0 * H / 0.1).exp();
    let expect = (0.05f64.powi(2) * (1.0 - q2.powi(2001)) / (1.0 - q2) / 2001.0).sqrt();
    assert!(close(r.rms_e1_after_step, expect, 1e-12), "{:?} vs {expect}", r.rms_e1_after_step);
    assert_eq!(r.saturation_fraction, 0.0);
    // D ≤ 0 on [1, 1.01): samples 1000..=1009.
    assert_eq!(r.d_nonpositive_samples, 10);
    assert_eq!(r.d_min, Some(-0.5));
    assert_eq!((r.nonfinite_samples, r.first_nonfinite_t), (0, None));
}

#[test]
fn recovery_needs_the_hold_and_the_log_to_cover_it() {
    let ts = 1.0;
    let cfg = ReportConfig::default();
    // |e1| dips under the threshold at 0.2 s after the step for 0.3 s, then rises again for
    // 0.1 s, then stays low from 0.6 s: recovery is 0.6, not 0.2.
    let s = run(3000, |t, s| {
        let a = t - ts;
        s.e1 = if a < -1e-12 {
            0.0
        } else if a < 0.2 - 1e-12 || (0.5 - 1e-12..0.6 - 1e-12).contains(&a) {
            0.01
        } else {
            0.0001
        };
    });
    let r = compute(&s, Some(ts), &cfg).unwrap();
    assert!(close(r.recovery_threshold, 0.001, 1e-15));
    assert!(close(r.recovery_time, 0.6, 1e-9), "{:?}", r.recovery_time);

    // The same signal cut 0.4 s after it settles: the 0.5 s hold is not covered → None.
    let cut: Vec<Sample> = s.iter().filter(|x| x.t <= ts + 1.0 + 1e-9).cloned().collect();
    let r = compute(&cut, Some(ts), &cfg).unwrap();
    assert_eq!(r.recovery_time, None);
    // Exactly covered (log ends at 0.6 + 0.5 s after the step) → recovered.
    let cut: Vec<Sample> = s.iter().filter(|x| x.t <= ts + 1.1 + 1e-9).cloned().collect();
    let r = compute(&cut, Some(ts), &cfg).unwrap();
    assert!(close(r.recovery_time, 0.6, 1e-9), "{:?}", r.recovery_time);

    // Never recovers: the error grows after the step.
    let s = run(3000, |t, s| s.e1 = if t < ts { 1e-3 } else { 1e-3 + (t - ts) });
    let r = compute(&s, Some(ts), &cfg).unwrap();
    assert_eq!(r.recovery_time, None);
    assert!(close(r.max_abs_e1_after_step, 1.001, 1e-9));

    // A step that does nothing visible: |e1| never exceeds the pre-step maximum → 0.
    let s = run(3000, |_, s| s.e1 = 1e-3);
    let r = compute(&s, Some(ts), &cfg).unwrap();
    assert_eq!(r.recovery_time, Some(0.0));
}

#[test]
fn no_step_fills_only_the_whole_run_metrics() {
    let s = run(3000, |t, s| {
        s.e1 = 2e-3 * (4.0 * PI * t).sin();
        s.u = if t < 1.5 { 10.0 } else { -10.0 };
    });
    let r = compute(&s, None, &ReportConfig::default()).unwrap();
    assert_eq!(r.step_time, None);
    assert_eq!(r.reconvergence_after_step, None);
    for v in [
        r.max_abs_e1_after_step,
        r.pre_step_max_abs_e1,
        r.post_step_peak_abs_e1,
        r.recovery_threshold,
        r.recovery_time,
        r.u_peak_after_step,
        r.u_peak_before_step,
        r.rms_e1_after_step,
    ] {
        assert_eq!(v, None);
    }
    // RMS over [1, 3]: four periods plus one endpoint where sin(4π·3) ≈ 0.
    assert!(close(r.rms_e1_before_step, 2e-3 / 2f64.sqrt() * (2000.0f64 / 2001.0).sqrt(), 1e-10));
    assert!(close(r.max_abs_e1, 2e-3, 1e-12));
    assert_eq!(r.saturation_fraction, 1.0);
    assert_eq!(r.convergence_time.all(), Some(0.0));
}

#[test]
fn saturation_fraction_counts_samples_at_the_limit() {
    // Chatter: ±10 V on every other sample for the first 1000 of 2001 samples.
    let s = run(2000, |t, s| {
        let k = (t / H).round() as i64;
        s.u = if k < 1000 { if k % 2 == 0 { 10.0 } else { -10.0 } } else { 0.5 };
    });
    let r = compute(&s, None, &ReportConfig::default()).unwrap();
    assert_eq!(r.saturation_fraction, 1000.0 / 2001.0);
    let cfg = ReportConfig { u_limit: 0.5, ..Default::default() };
    assert_eq!(compute(&s, None, &cfg).unwrap().saturation_fraction, 1.0);
}

#[test]
fn edge_cases_are_errors_not_panics() {
    let cfg = ReportConfig::default();
    assert!(matches!(compute(&[], None, &cfg), Err(ReportError::Empty)));
    assert!(matches!(compute(&[], Some(1.0), &cfg), Err(ReportError::Empty)));

    let mut s = run(100, |_, _| {});
    s[50].t = f64::NAN;
    let e = compute(&s, None, &cfg).unwrap_err();
    assert!(matches!(e, ReportError::NonFiniteTime { index: 50, .. }), "{e}");

    let mut s = run(100, |_, _| {});
    s[60].t = 0.01;
    let e = compute(&s, None, &cfg).unwrap_err();
    assert!(matches!(e, ReportError::TimeDecreasing { index: 60, .. }), "{e}");
    assert!(e.to_string().contains("sample 60"), "{e}");

    let s = run(100, |_, _| {});
    for ts in [f64::NAN, -1.0, 0.2, f64::INFINITY] {
        let e = compute(&s, Some(ts), &cfg).unwrap_err();
        assert!(matches!(e, ReportError::StepOutsideRun { .. }), "{e}");
    }
    for bad in [
        ReportConfig { band: -0.1, ..cfg },
        ReportConfig { window: 0.0, ..cfg },
        ReportConfig { hold: f64::NAN, ..cfg },
        ReportConfig { u_limit: 0.0, ..cfg },
    ] {
        let e = compute(&s, None, &bad).unwrap_err();
        assert!(matches!(e, ReportError::BadConfig { .. }), "{e}");
    }

    // One sample; a step at the very first or very last sample.
    let one = run(0, |_, s| s.e1 = 0.1);
    let r = compute(&one, None, &cfg).unwrap();
    assert_eq!((r.max_abs_e1, r.rms_e1_before_step), (Some(0.1), None));
    let r = compute(&one, Some(0.0), &cfg).unwrap();
    assert_eq!(r.convergence_time.get("wa"), None); // nothing before the step
    assert_eq!(r.convergence_time.0.len(), Params::N);
    assert_eq!(r.max_abs_e1_after_step, Some(0.1));
    assert_eq!(r.recovery_time, None); // no log to hold the 0.5 s
    let r = compute(&s, Some(0.1), &cfg).unwrap();
    assert_eq!(r.max_abs_e1_after_step, Some(0.0));
}

#[test]
fn non_finite_values_are_flagged_not_fatal() {
    let s = run(2000, |t, s| {
        s.e1 = if t > 1.5 { f64::NAN } else { 1e-3 };
        s.hat[ix("wa")] = if t > 1.5 { f64::INFINITY } else { s.hat[ix("wa")] };
    });
    let r = compute(&s, None, &ReportConfig::default()).unwrap();
    assert_eq!(r.nonfinite_samples, 500);
    assert!(close(r.first_nonfinite_t, 1.501, 1e-12));
    assert_eq!(r.max_abs_e1, Some(1e-3));
    assert_eq!(r.convergence_time.0[ix("wa")], ("wa".to_string(), None), "an infinite estimate is out of the band");
    let v: serde_json::Value = serde_json::from_str(&r.to_json().unwrap()).unwrap();
    assert!((v["first_nonfinite_t"].as_f64().unwrap() - 1.501).abs() < 1e-12);
}

#[test]
fn report_json_has_every_metric() {
    let r = compute(&step_run(), Some(3.0), &ReportConfig::default()).unwrap();
    let path = tmp("report.json");
    r.write_json(&path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for key in [
        "convergence_time",
        "reconvergence_after_step",
        "max_abs_e1_after_step",
        "recovery_time",
        "u_peak_after_step",
        "rms_e1_before_step",
        "rms_e1_after_step",
        "max_abs_e1",
        "saturation_fraction",
        "config",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["config"]["band"], 0.05);
    assert_eq!(v["u_peak_after_step"], -0.8);
    assert!(v["convergence_time"]["wa"].is_number());
    let bad = PathBuf::from("/nonexistent-dir/report.json");
    assert!(matches!(r.write_json(&bad), Err(ReportError::Write { .. })));
}

#[test]
fn table_sets_runs_beside_the_paper() {
    let a = compute(&step_run(), Some(3.0), &ReportConfig::default()).unwrap();
    let b = compute(&run(2000, |_, s| s.u = 10.0), None, &ReportConfig::default()).unwrap();
    let t = report::table(&[("adaptive", &a), ("non-adaptive", &b)]);
    println!("{t}");
    let lines: Vec<&str> = t.lines().take_while(|l| l.starts_with('|')).collect();
    assert!(lines.len() > 20);
    let width = lines[0].chars().count();
    assert!(lines.iter().all(|l| l.chars().count() == width), "columns are aligned");
    assert!(lines[0].contains("paper") && lines[0].contains("adaptive") && lines[0].contains("non-adaptive"));
    for needle in ["π/40 ≈ 0.0785", "| 0.07 ", "−0.34", "0.2310", "-0.8000", "100.0", "≈ 1", "±5 %", "in 1 s after"]
    {
        assert!(t.contains(needle), "table lacks {needle}:\n{t}");
    }
    let row = lines.iter().find(|l| l.contains("recovery time")).unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(cells, ["", "recovery time [s]", "0.07", "0.2310", "—", ""], "{row}");
    // Every row has the same number of cells (no stray '|' inside a cell).
    assert!(lines.iter().all(|l| l.matches('|').count() == 5), "{t}");
    assert!(t.contains("Windows:"));
    assert!(report::table(&[]).contains("| metric"));
}

#[test]
fn fmt_num_is_compact() {
    assert_eq!(report::fmt_num(None), "—");
    assert_eq!(report::fmt_num(Some(0.0)), "0");
    assert_eq!(report::fmt_num(Some(0.07)), "0.07000");
    assert_eq!(report::fmt_num(Some(12.24)), "12.24");
    assert_eq!(report::fmt_num(Some(-0.34)), "-0.3400");
    assert_eq!(report::fmt_num(Some(3.1e-4)), "3.100e-4");
    assert_eq!(report::fmt_num(Some(4.63e5)), "4.630e5");
}

// ---------------------------------------------------------------------------------------------
// CSV

#[test]
fn csv_header_is_exact() {
    let path = tmp("header.csv");
    record::write_csv(&path, &layout(), &step_run()[..3]).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.starts_with("t,x1,x2,x3,x4,x1d,e1,u,wa_hat,wb_hat,wc_hat,pa_hat,pb_hat,pc_hat,wa,wb,wc,pa,pb,pc"));
    assert_eq!(
        header,
        "t,x1,x2,x3,x4,x1d,e1,u,wa_hat,wb_hat,wc_hat,pa_hat,pb_hat,pc_hat,wa,wb,wc,pa,pb,pc,u_law,d,monitor,mismatch"
    );
    assert_eq!(header, layout().columns().join(","));
    assert_eq!(text.lines().count(), 4);
    assert!(
        text.lines()
            .nth(1)
            .unwrap()
            .starts_with("0,0.2,0,0,0,0,0.2,0.01,30,2,2,463000,14,420,30,2,2,463000,14,420,0.01,1.2")
    );
}

#[test]
fn csv_round_trip_is_bit_exact_and_the_report_identical() {
    let mut s = step_run();
    // Awkward values in every column kind.
    let awkward = [
        0.1 + 0.2,
        -0.0,
        1e-300,
        5e-324,
        f64::MAX,
        f64::MIN_POSITIVE,
        PI,
        -1.0 / 3.0,
        123456789.12345679,
        1e16,
        (1e16f64).next_down(),
        1e-5,
        9.99999e-6,
    ];
    for (i, v) in awkward.iter().enumerate() {
        let mut row = s[i].to_row();
        for (j, x) in row.iter_mut().enumerate().skip(1) {
            *x = v * (1.0 + j as f64 * 1e-3);
        }
        s[i] = Sample::from_row(&row, State::N, Params::N);
    }
    let l = layout();
    let cols = l.columns();
    assert_eq!(cols.len(), 24);
    let path = tmp("roundtrip.csv");
    record::write_csv(&path, &l, &s).unwrap();
    let back = record::read_csv(&path, &l).unwrap();
    assert_eq!(back.len(), s.len());
    for (a, b) in s.iter().zip(&back) {
        let (ra, rb) = (a.to_row(), b.to_row());
        assert_eq!((ra.len(), rb.len()), (24, 24));
        for k in 0..24 {
            assert_eq!(ra[k].to_bits(), rb[k].to_bits(), "column {} of t = {}", cols[k], a.t);
        }
    }
    let cfg = ReportConfig::default();
    let r1 = compute(&step_run(), Some(3.0), &cfg).unwrap();
    record::write_csv(&path, &l, &step_run()).unwrap();
    let r2 = compute(&record::read_csv(&path, &l).unwrap(), Some(3.0), &cfg).unwrap();
    assert_eq!(r1, r2);
    assert_eq!(r1.to_json().unwrap(), r2.to_json().unwrap());
}

#[test]
fn csv_non_finite_values_survive() {
    let mut s = run(2, |_, _| {});
    s[0].e1 = f64::NAN;
    s[1].u = f64::INFINITY;
    s[2].d = f64::NEG_INFINITY;
    let mut buf = Vec::new();
    record::write_csv_to(&mut buf, &layout(), &s).unwrap();
    let back = record::read_csv_from(buf.as_slice(), &layout()).unwrap();
    assert!(back[0].e1.is_nan());
    assert_eq!(back[1].u, f64::INFINITY);
    assert_eq!(back[2].d, f64::NEG_INFINITY);
}

#[test]
fn csv_errors_name_row_and_column() {
    let mut buf = Vec::new();
    let l = layout();
    record::write_csv_to(&mut buf, &l, &run(3, |_, _| {})).unwrap();
    let text = String::from_utf8(buf).unwrap();
    // Break row 3 (line 4), column x3.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[3].split(',').collect();
    fields[3] = "1.2.3";
    lines[3] = fields.join(",");
    let bad = lines.join("\n");
    let e = record::read_csv_from(bad.as_bytes(), &l).unwrap_err();
    match &e {
        RecordError::Parse { row, line, column, column_index, value, .. } => {
            assert_eq!((*row, *line, column.as_str(), *column_index, value.as_str()), (3, 4, "x3", 4, "1.2.3"));
        }
        other => panic!("{other}"),
    }
    assert_eq!(e.to_string(), "<reader>:4: row 3, column 4 `x3`: `1.2.3` is not a number");

    // A short row.
    let mut short = lines.clone();
    short[2] = "0.001,1,2".into();
    let e = record::read_csv_from(short.join("\n").as_bytes(), &l).unwrap_err();
    assert!(matches!(e, RecordError::FieldCount { row: 2, line: 3, expected: 24, found: 3, .. }), "{e}");

    // An empty field.
    let mut empty = lines.clone();
    let mut fields: Vec<&str> = empty[1].split(',').collect();
    fields[1] = "";
    empty[1] = fields.join(",");
    let e = record::read_csv_from(empty.join("\n").as_bytes(), &l).unwrap_err();
    assert!(matches!(&e, RecordError::Parse { row: 1, column, .. } if column == "x1"), "{e}");

    // Missing and duplicated columns.
    let e = record::read_csv_from(text.replacen("u_law", "ulaw", 1).as_bytes(), &l).unwrap_err();
    assert!(matches!(&e, RecordError::MissingColumn { column, .. } if column == "u_law"), "{e}");
    let e = record::read_csv_from(text.replacen(",mismatch\n", ",t\n", 1).as_bytes(), &l).unwrap_err();
    assert!(matches!(&e, RecordError::DuplicateColumn { column, .. } if column == "t"), "{e}");
    let e = record::read_csv_from(&b""[..], &l).unwrap_err();
    assert!(matches!(&e, RecordError::MissingColumn { column, .. } if column == "t"), "{e}");

    // A file that is not there, and a file that is not UTF-8.
    let e = record::read_csv("/nonexistent-dir/timeseries.csv", &l).unwrap_err();
    assert!(matches!(e, RecordError::Io { .. }) && e.to_string().starts_with("/nonexistent-dir/timeseries.csv"), "{e}");
    let mut binary = text.clone().into_bytes();
    binary.extend_from_slice(b"\xff\xfe,1\n");
    assert!(record::read_csv_from(binary.as_slice(), &l).is_err());
    let e = record::write_csv("/nonexistent-dir/timeseries.csv", &l, &[]).unwrap_err();
    assert!(matches!(e, RecordError::Io { .. }), "{e}");
}

#[test]
fn csv_reader_accepts_reordered_and_extra_columns() {
    let s = step_run();
    let mut buf = Vec::new();
    let l = layout();
    record::write_csv_to(&mut buf, &l, &s[..5]).unwrap();
    let text = String::from_utf8(buf).unwrap();
    // Move the first column to the end and add an extra one; pad with spaces; CRLF endings.
    let moved: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let (first, rest) = l.split_once(',').unwrap();
            format!("{rest}, {first} ,{}", if i == 0 { "note" } else { "x" })
        })
        .collect();
    let back = record::read_csv_from(moved.join("\r\n").as_bytes(), &l).unwrap();
    assert_eq!(back, s[..5].to_vec());
    assert!(record::read_csv_from(text.as_bytes(), &l).unwrap().len() == 5);
    assert!(record::read_csv_from(format!("{text}\n\n").as_bytes(), &l).unwrap().len() == 5);
}
