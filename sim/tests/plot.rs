//! Figures of `sim::plot`: written, valid PNG of the requested size, not blank; errors not panics.
//! The figures of the synthetic runs stay in `$CARGO_TARGET_TMPDIR/plot_tests/` for viewing.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use controller::Vector;
// The frozen published model (not the editable `models/ehs.model`): these tests use its numbers.
use controller::models::published::{EhsPublished as Ehs, Params, State};
use sim::plot::{self, FigureOptions, FigureSet, PlotError};
use sim::record::{Layout, Sample};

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

/// Index of a parameter in `Sample::hat` / `Sample::truth`.
fn ix(name: &str) -> usize {
    Params::index_of(name).unwrap()
}

/// A plausible adaptive run: 20 s at 1 ms, 2 Hz reference, load step at 12.24 s, estimates
/// converging from 0.5× (and an early overshoot on pa), ŵc following 2 → 20 with forgetting.
fn adaptive_run() -> Vec<Sample> {
    let ts = 12.24;
    (0..=20_000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let w = 4.0 * PI;
            let x1d = 2.0 * PI * (w * t).sin();
            let after = t >= ts;
            let a = t - ts;
            let e1 = 0.05 * (-t / 0.05).exp() * (30.0 * t).cos()
                + 4e-4 * (w * t + 0.3).sin()
                + if after { 3e-3 * (-a / 0.8).exp() * (1.0 - (-a / 0.01).exp()) } else { 0.0 };
            let u =
                0.35 * (w * t).cos() - if after { 0.05 * (-a / 0.3).exp() } else { 0.0 } + 0.003 * (900.0 * t).sin();
            let p = nominal();
            let conv = 1.0 - 0.5 * (-t / 0.3).exp();
            let mut truth = p;
            let mut hat = Params::from_array(p.to_array().map(|v| v * conv));
            hat.pa = p.pa * (1.0 + 4.0 * (-t / 0.1).exp() * (t / 0.02).sin());
            if after {
                truth.wc = 20.0;
                hat.wc = 2.0 + 18.0 * (1.0 - (-a).exp());
                hat.wb = p.wb * (1.0 + 0.3 * (1.0 - (-a).exp()));
            }
            Sample {
                t,
                x: v(&State { x1: x1d + e1, x2: 0.0, x3: 0.0, x4: 0.0 }),
                x1d,
                e1,
                u,
                u_law: u * 1.02,
                d: 1.5,
                hat: v(&hat),
                truth: v(&truth),
                ..Default::default()
            }
        })
        .collect()
}

/// A non-adaptive run that loses tracking after the step: u chatters between ±10 V.
fn non_adaptive_run() -> Vec<Sample> {
    let ts = 5.0;
    (0..=10_000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let x1d = 2.0 * PI * (2.0 * PI * t).sin();
            let lost = t >= ts;
            let x1 = if lost { x1d * 0.3 + 2.0 * (25.0 * t).sin() } else { x1d + 1e-3 * (7.0 * t).sin() };
            let u_law = if lost { 40.0 * (60.0 * t).sin() } else { 0.2 * (2.0 * PI * t).cos() };
            let mut truth = nominal();
            if lost {
                truth.wc = 20.0;
            }
            Sample {
                t,
                x: v(&State { x1, ..Default::default() }),
                x1d,
                e1: x1 - x1d,
                u: u_law.clamp(-10.0, 10.0),
                u_law,
                d: 1.5,
                hat: v(&nominal()),
                truth: v(&truth),
                ..Default::default()
            }
        })
        .collect()
}

fn out_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("plot_tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// PNG signature, IHDR size, a non-trivial file size.
fn check_png(path: &Path, width: u32, height: u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), (width, height), "{}", path.display());
    assert!(bytes.len() > 20_000, "{} is only {} bytes", path.display(), bytes.len());
}

#[test]
fn adaptive_figures_are_written_as_png() {
    let dir = out_dir("adaptive");
    let s = adaptive_run();
    let files = plot::write_figures(&dir, "paper bench, adaptive", &layout(), &s, Some(12.24)).unwrap();
    let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(
        names,
        [
            "fig4_position.png",
            "fig5_error.png",
            "fig6_control.png",
            "fig7_estimates.png",
            "fig7b_estimates_ratio.png",
            "fig10_monitor.png"
        ]
    );
    for f in &files {
        assert!(f.starts_with(&dir));
        check_png(f, 1200, 800);
    }
}

/// A model that estimates nothing gets no estimate figures (they were written, empty).
#[test]
fn a_model_without_estimates_has_no_estimate_figures() {
    let dir = out_dir("no-estimates");
    let mut layout = layout();
    layout.params.clear();
    layout.param_docs.clear();
    let s: Vec<Sample> = adaptive_run()
        .into_iter()
        .map(|mut s| {
            s.hat.clear();
            s.truth.clear();
            s
        })
        .collect();
    let files = plot::write_figures(&dir, "no estimates", &layout, &s, None).unwrap();
    let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["fig4_position.png", "fig5_error.png", "fig6_control.png", "fig10_monitor.png"]);
}

#[test]
fn non_adaptive_figures_are_written_as_png() {
    let dir = out_dir("non_adaptive");
    let files =
        plot::write_non_adaptive_figures(&dir, "non-adaptive, paper gains", &layout(), &non_adaptive_run(), Some(5.0))
            .unwrap();
    let names: Vec<_> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["fig8_position.png", "fig9_control.png"]);
    for f in &files {
        check_png(f, 1200, 800);
    }
}

#[test]
fn options_size_and_no_step() {
    let dir = out_dir("small_no_step");
    let s: Vec<Sample> = adaptive_run().into_iter().take(3000).collect();
    let opts = FigureOptions { width: 800, height: 500, max_points: 600, ..Default::default() };
    let files = plot::write_figures_with(&dir, "no step", &layout(), &s, None, FigureSet::Adaptive, &opts).unwrap();
    assert_eq!(files.len(), 6);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 800);
    }
}

#[test]
fn degenerate_data_does_not_panic() {
    let p = nominal();
    let one = [Sample { t: 1.0, x: v(&State::default()), hat: v(&p), truth: v(&p), ..Default::default() }];
    let dir = out_dir("degenerate");
    assert_eq!(plot::write_figures(&dir, "one sample", &layout(), &one, Some(1.0)).unwrap().len(), 6);

    // NaNs, infinities, zero truths, a diverging estimate.
    let mut s = adaptive_run();
    s.truncate(2000);
    for (i, x) in s.iter_mut().enumerate() {
        if i % 7 == 0 {
            x.e1 = f64::NAN;
            x.u = f64::INFINITY;
        }
        x.truth[ix("pb")] = 0.0;
        x.hat[ix("wa")] = 1e300 * x.t;
    }
    s[100].t = f64::NAN;
    let files = plot::write_figures(&dir, "bad data", &layout(), &s, Some(f64::NAN)).unwrap();
    assert_eq!(files.len(), 6);
    plot::write_non_adaptive_figures(&dir, "bad data", &layout(), &s, Some(0.5)).unwrap();

    // Every estimate 10× its truth (ratios all above the ratio figure's cap), constant signals,
    // a step outside the run.
    let mut s = adaptive_run();
    s.truncate(500);
    for x in &mut s {
        x.hat = x.truth.iter().map(|v| 10.0 * v).collect();
        x.e1 = 0.0;
        x.u = 3.0;
    }
    assert_eq!(plot::write_figures(&dir, "flat", &layout(), &s, Some(100.0)).unwrap().len(), 6);
}

#[test]
fn errors_are_reported() {
    let dir = out_dir("errors");
    let l = layout();
    assert!(matches!(plot::write_figures(&dir, "empty", &l, &[], None), Err(PlotError::NoData)));
    let nan_only = [Sample { t: f64::NAN, ..Default::default() }];
    assert!(matches!(plot::write_figures(&dir, "nan", &l, &nan_only, None), Err(PlotError::NoData)));

    // The directory is a file.
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("not-a-dir");
    std::fs::write(&file, b"x").unwrap();
    let s: Vec<Sample> = adaptive_run().into_iter().take(100).collect();
    let e = plot::write_figures(&file, "x", &l, &s, None).unwrap_err();
    assert!(matches!(e, PlotError::Io { .. }), "{e}");
    assert!(e.to_string().contains("not-a-dir"), "{e}");

    let bad = FigureOptions { width: 10, ..Default::default() };
    let e = plot::write_figures_with(&dir, "x", &l, &s, None, FigureSet::Adaptive, &bad).unwrap_err();
    assert!(matches!(e, PlotError::BadOptions(_)), "{e}");
}

#[test]
fn decimation_keeps_extremes_and_bounds_the_count() {
    let pts: Vec<(f64, f64)> = (0..20_000).map(|k| (k as f64, ((k * 7919) % 1000) as f64)).collect();
    let mut spiky = pts.clone();
    spiky[12_345].1 = 1e6;
    spiky[777].1 = -1e6;
    spiky[5].1 = f64::NAN;
    let d = plot::decimate(&spiky, 1000);
    assert!(d.len() <= 1000, "{}", d.len());
    assert!(d.contains(&(12_345.0, 1e6)) && d.contains(&(777.0, -1e6)));
    assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
    assert!(d.iter().all(|p| p.1.is_finite()));
    // Short series are returned whole (minus non-finite points).
    assert_eq!(plot::decimate(&pts[..500], 1000), pts[..500].to_vec());
    assert!(plot::decimate(&[], 10).is_empty());
    assert_eq!(plot::decimate(&pts[..3], 0).len(), 2);
}
