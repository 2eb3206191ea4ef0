//! Signals: sine derivatives, C⁴ prefilter, dither, CSV tables.

use approx::assert_relative_eq;
use controller::Reference;
use sim::signals::{
    Base, Dither, FadedSine, Filtered, Prefilter, ReferenceGenerator, SignalError, Sine, Table, Waveform,
};

fn arr(r: &Reference) -> [f64; 5] {
    r.to_array()
}

#[test]
fn sine_derivatives_match_finite_differences() {
    let s = Sine::paper();
    let h = 1e-5;
    for &t in &[0.0, 0.0371, 0.2, 0.61, 1.337] {
        let (m, c, p) = (arr(&s.at(t - h)), arr(&s.at(t)), arr(&s.at(t + h)));
        for k in 0..4 {
            let fd = (p[k] - m[k]) / (2.0 * h);
            let scale = 2.0 * std::f64::consts::PI * (4.0 * std::f64::consts::PI).powi(k as i32 + 1);
            assert!((fd - c[k + 1]).abs() < 1e-6 * scale, "t={t} r{}: fd {fd} vs {}", k + 1, c[k + 1]);
        }
    }
    let r = s.at(0.125); // quarter period of 2 Hz
    assert_relative_eq!(r.r0, 2.0 * std::f64::consts::PI, max_relative = 1e-12);
    assert_eq!(Sine::paper_nonadaptive().frequency, 1.0);
}

/// Step response of (ω/(s+ω))⁵: 1 − e^{−ωt} Σ_{k<5} (ωt)^k/k!.
fn step5(omega: f64, t: f64) -> f64 {
    if t <= 0.0 {
        return 0.0;
    }
    let x = omega * t;
    let mut term = 1.0;
    let mut sum = 1.0;
    for k in 1..5 {
        term *= x / k as f64;
        sum += term;
    }
    1.0 - (-x).exp() * sum
}

#[test]
fn prefilter_step_response_is_exact_monotone_and_reaches_the_step() {
    let omega = 20.0;
    let h = 1e-3;
    let ts = 0.1;
    let mut f = Filtered::new(Waveform::Steps { initial: 0.0, steps: vec![(ts, 1.0)] }, omega).expect("filter");
    let mut prev = f.reference().r0;
    assert_eq!(prev, 0.0);
    let mut max = 0.0f64;
    for _ in 0..3000 {
        f.advance(h);
        let r = f.reference();
        let t = f.time();
        assert!((r.r0 - step5(omega, t - ts)).abs() < 1e-12, "t={t}: {} vs {}", r.r0, step5(omega, t - ts));
        assert!(r.r0 >= prev - 1e-15, "not monotone at t={t}");
        assert!(r.r1 >= -1e-12, "negative slope at t={t}");
        max = max.max(r.r0);
        prev = r.r0;
    }
    assert!(max <= 1.0 + 1e-12, "overshoot {max}");
    assert!((prev - 1.0).abs() < 1e-9, "final value {prev}");
}

#[test]
fn prefilter_derivatives_match_finite_differences() {
    // r_k over one step must equal the integral of r_{k+1}: Simpson on a fine grid
    let omega = 30.0;
    let h = 1e-4;
    let wf = Waveform::Steps { initial: 0.5, steps: vec![(0.05, 1.5), (0.2, -1.0)] };
    let mut f = Filtered::new(wf, omega).expect("filter");
    let mut rs = vec![arr(&f.reference())];
    for _ in 0..4000 {
        f.advance(h);
        rs.push(arr(&f.reference()));
    }
    for k in 0..4 {
        let scale = 2.5 * omega.powi(k as i32 + 1);
        let mut worst = 0.0f64;
        for i in 1..rs.len() - 1 {
            let fd = (rs[i + 1][k] - rs[i - 1][k]) / (2.0 * h);
            worst = worst.max((fd - rs[i][k + 1]).abs() / scale);
        }
        assert!(worst < 1e-3, "r{}: worst relative mismatch {worst}", k + 1);
    }
    // r4 is continuous across the input steps (C⁴)
    let mut jump = 0.0f64;
    for i in 1..rs.len() {
        jump = jump.max((rs[i][4] - rs[i - 1][4]).abs());
    }
    assert!(jump < 0.05 * 2.5 * omega.powi(4), "r4 jumps by {jump}");
}

#[test]
fn prefilter_follows_a_ramp_with_lag_five_over_omega() {
    let omega = 50.0;
    let mut f =
        Filtered::new(Waveform::Ramp { initial: 0.0, start: 0.0, slope: 2.0, stop: None }, omega).expect("filter");
    for _ in 0..1000 {
        f.advance(1e-3);
    }
    let r = f.reference();
    // steady-state lag of five lags: 5/ω
    assert_relative_eq!(r.r0, 2.0 * (1.0 - 5.0 / omega), max_relative = 1e-9);
    assert_relative_eq!(r.r1, 2.0, max_relative = 1e-9);
    assert!(r.r2.abs() < 1e-6 && r.r3.abs() < 1e-4 && r.r4.abs() < 1e-2, "{r:?}");
}

#[test]
fn prefilter_rejects_bad_omega() {
    assert!(Prefilter::new(0.0, 0.0).is_err());
    assert!(Prefilter::new(f64::NAN, 0.0).is_err());
}

#[test]
fn dither_rms_and_derivatives() {
    let (rms, omega, h) = (2e-3, 300.0, 1e-4);
    let mut d = Dither::new(rms, omega, h, 3).expect("dither");
    // warm up (starts at rest)
    for _ in 0..2000 {
        d.advance(h);
    }
    let n = 300_000;
    let mut prev = arr(&d.reference());
    let mut sq = 0.0;
    let mut worst = [0.0f64; 4];
    let mut rms_k = [0.0f64; 5];
    for _ in 0..n {
        d.advance(h);
        let cur = arr(&d.reference());
        sq += cur[0] * cur[0];
        for k in 0..5 {
            rms_k[k] += cur[k] * cur[k];
        }
        for k in 0..4 {
            // trapezoid: r_k(t+h) − r_k(t) ≈ h/2·(r_{k+1}(t) + r_{k+1}(t+h))
            let trap = 0.5 * h * (prev[k + 1] + cur[k + 1]);
            worst[k] = worst[k].max((cur[k] - prev[k] - trap).abs());
        }
        prev = cur;
    }
    let got = (sq / n as f64).sqrt();
    eprintln!("dither: RMS {got:.4e} (target {rms:.1e}), input σ {:.4e}", d.input_sigma());
    assert!((got / rms - 1.0).abs() < 0.08, "dither RMS {got} vs {rms}");
    // trapezoid error is h³/12·r_{k+3}; for r4 (r6 ≈ ω²·r4) that is a few % of h·r4
    let tol = [0.02, 0.02, 0.02, 0.1];
    for k in 0..4 {
        let step_scale = h * (rms_k[k + 1] / n as f64).sqrt();
        assert!(
            worst[k] < tol[k] * step_scale,
            "r{}: trapezoid mismatch {} vs step scale {step_scale}",
            k + 1,
            worst[k]
        );
    }
    // finer: inside one hold period the noise is constant; central differences at δ = 1e-6 s
    let dl = 1e-6;
    let mut worst_fine = [0.0f64; 4];
    for _ in 0..20 {
        let mut rs = Vec::new();
        for _ in 0..100 {
            rs.push(arr(&d.reference()));
            d.advance(dl);
        }
        for i in 1..rs.len() - 1 {
            for k in 0..4 {
                let fd = (rs[i + 1][k] - rs[i - 1][k]) / (2.0 * dl);
                let scale = (rms_k[k + 1] / n as f64).sqrt();
                worst_fine[k] = worst_fine[k].max((fd - rs[i][k + 1]).abs() / scale);
            }
        }
    }
    for (k, w) in worst_fine.iter().enumerate() {
        assert!(*w < 1e-4, "r{}: central-difference mismatch {w} (relative to RMS)", k + 1);
    }
    // each derivative is ≈ ω times the previous one (the five-lag spectrum)
    let r4 = (rms_k[4] / n as f64).sqrt();
    assert!(r4 > 0.3 * rms * omega.powi(4) && r4 < 3.0 * rms * omega.powi(4), "r4 RMS {r4}");
}

#[test]
fn dither_is_seeded_and_independent_of_step_splitting() {
    let mut a = Dither::new(2e-3, 300.0, 1e-4, 9).expect("dither");
    let mut b = Dither::new(2e-3, 300.0, 1e-4, 9).expect("dither");
    let mut c = Dither::new(2e-3, 300.0, 1e-4, 10).expect("dither");
    for _ in 0..1000 {
        a.advance(1e-4);
        // b advances the same time in two halves: same noise samples, same result
        b.advance(0.5e-4);
        b.advance(0.5e-4);
        c.advance(1e-4);
    }
    let (ra, rb, rc) = (a.reference(), b.reference(), c.reference());
    assert_relative_eq!(ra.r0, rb.r0, max_relative = 1e-9);
    assert_relative_eq!(ra.r4, rb.r4, max_relative = 1e-6);
    assert_ne!(ra.r0, rc.r0);
    assert!(Dither::new(-1.0, 300.0, 1e-4, 1).is_err());
}

#[test]
fn generator_adds_dither_to_sine() {
    let s = Sine::paper();
    let d = Dither::new(2e-3, 300.0, 1e-4, 1).expect("dither");
    let mut g = ReferenceGenerator::new(Base::Sine(s), Some(d));
    for _ in 0..1234 {
        g.advance(1e-4);
    }
    let r = g.reference();
    let base = s.at(g.time());
    let dr = g.dither();
    assert_relative_eq!(r.r0, base.r0 + dr.r0, epsilon = 1e-12);
    assert_relative_eq!(r.r4, base.r4 + dr.r4, max_relative = 1e-12);
    assert!(dr.r0 != 0.0);
    assert_relative_eq!(g.time(), 0.1234, epsilon = 1e-12);
}

/// The generator carries a sine's phase by rotation (re-synchronised every 64 samples and
/// whenever the step changes): over 20 s of 0.1 ms steps, and with steps of other lengths mixed
/// in, every derivative stays within 2e-13 of A·ω^k of the closed form at the generator's time.
#[test]
fn generator_sine_by_rotation_stays_on_the_closed_form() {
    let s = Sine { amplitude: 2.0 * std::f64::consts::PI, frequency: 2.0, phase: 0.3, offset: 0.1 };
    let w = 2.0 * std::f64::consts::PI * s.frequency;
    let mut g = ReferenceGenerator::new(Base::Sine(s), None);
    let mut worst = 0.0f64;
    for n in 0..200_000u32 {
        // a few odd steps: the rotation is redone for a new h, and again on the way back
        let h = if n % 10_007 == 5_000 { 0.37e-4 } else { 1e-4 };
        g.advance(h);
        let mut out = [0.0; 5];
        g.derivatives(&mut out);
        let exact = arr(&s.at(g.time()));
        for k in 0..5 {
            let scale = s.amplitude * w.powi(k as i32);
            worst = worst.max((out[k] - exact[k]).abs() / scale);
        }
    }
    // (the closed form itself rounds ω·t: ≈ 3e-14 of its angle at t = 20 s)
    assert!(worst < 2e-13, "worst relative deviation {worst:e}");
    // and not exactly the closed form by accident of the test: the rotation is in use
    assert!(worst > 0.0);
}

#[test]
fn csv_table_parses_and_interpolates() {
    let text = "t,value\n# comment\n0.0, 0.0\n1.0, 2.0\n\n3.0, 0.0\n";
    let tab = Table::from_csv_str(text, "ref.csv").expect("parse");
    assert_eq!(tab.points().len(), 3);
    assert_relative_eq!(tab.value(0.5), 1.0);
    assert_relative_eq!(tab.value(2.0), 1.0);
    assert_relative_eq!(tab.value(-1.0), 0.0);
    assert_relative_eq!(tab.value(5.0), 0.0);
    // no header is fine too
    assert!(Table::from_csv_str("0,1\n1,2\n", "x").is_ok());
    // through the prefilter
    let mut f = Filtered::new(Waveform::Table(tab), 40.0).expect("filter");
    for _ in 0..1000 {
        f.advance(1e-3);
    }
    assert!(f.reference().r0 > 0.5);
}

fn csv_err(text: &str) -> (u64, String) {
    match Table::from_csv_str(text, "ref.csv") {
        Err(SignalError::Csv { source, line, message }) => {
            assert_eq!(source, "ref.csv");
            let shown = SignalError::Csv { source: source.clone(), line, message: message.clone() }.to_string();
            assert!(shown.starts_with(&format!("ref.csv:{line}:")), "{shown}");
            (line, message)
        }
        other => panic!("expected a CSV error, got {other:?}"),
    }
}

#[test]
fn csv_errors_name_the_line() {
    let (line, msg) = csv_err("t,value\n0,0\n0.1,abc\n");
    assert_eq!(line, 3);
    assert!(msg.contains("abc"), "{msg}");
    let (line, msg) = csv_err("t,value\n0,0\n0.2,1\n0.1,2\n");
    assert_eq!(line, 4);
    assert!(msg.contains("not after"), "{msg}");
    let (line, msg) = csv_err("0,0\n1,2,3\n");
    assert_eq!(line, 2);
    assert!(msg.contains("2 columns"), "{msg}");
    let (line, _) = csv_err("# only a comment\nt,value\n");
    assert_eq!(line, 1);
    let e = Table::from_csv_path(std::path::Path::new("/nonexistent/ref.csv")).unwrap_err();
    assert!(matches!(e, SignalError::Io { .. }), "{e}");
}

/// Step response of L lags, (ω/(s+ω))^L: 1 − e^{−x}·Σ_{m<L} x^m/m!, x = ωt (the Erlang CDF), and
/// its k-th derivative ω^k·e^{−x}·Σ_{j<k} C(k−1, j)·(−1)^j·x^(L−1−(k−1−j))·… is checked through
/// finite differences below; here r0 and r1 = ω·e^{−x}·x^(L−1)/(L−1)! in closed form.
fn erlang(lags: usize, omega: f64, t: f64) -> (f64, f64) {
    let x = omega * t;
    let (mut term, mut sum) = (1.0, 1.0);
    for m in 1..lags {
        term *= x / m as f64;
        sum += term;
    }
    (1.0 - (-x).exp() * sum, omega * (-x).exp() * term)
}

/// Every number of lags from 5 to MAX_LAGS: the step response is the closed form, and each r_k
/// is the time derivative of r_(k−1) (central differences of the recorded r_(k−1)).
#[test]
fn prefilter_of_any_order_is_exact_and_its_outputs_are_derivatives() {
    use sim::signals::{MAX_LAGS, MIN_LAGS};
    let (omega, h) = (30.0, 1e-4);
    for lags in MIN_LAGS..=MAX_LAGS {
        let mut f = Prefilter::with_lags(omega, 0.0, lags).expect("prefilter");
        let mut rs: Vec<Vec<f64>> = Vec::new();
        for n in 0..4000 {
            let mut r = vec![0.0; lags];
            f.derivatives(&mut r);
            let (r0, r1) = erlang(lags, omega, n as f64 * h);
            assert!((r[0] - r0).abs() <= 1e-13, "{lags} lags, t = {}: r0 {} vs {r0}", n as f64 * h, r[0]);
            assert!((r[1] - r1).abs() <= 1e-11 * omega, "{lags} lags: r1 {} vs {r1}", r[1]);
            rs.push(r);
            f.advance_hold(1.0, h);
        }
        for k in 1..lags {
            let scale = rs.iter().map(|r| r[k].abs()).fold(0.0, f64::max);
            for n in 1..rs.len() - 1 {
                let fd = (rs[n + 1][k - 1] - rs[n - 1][k - 1]) / (2.0 * h);
                assert!(
                    (fd - rs[n][k]).abs() <= 2e-3 * scale,
                    "{lags} lags, r{k} at step {n}: {} vs finite difference {fd}",
                    rs[n][k]
                );
            }
        }
    }
    assert!(Prefilter::with_lags(omega, 0.0, MAX_LAGS + 1).is_err());
    assert!(Prefilter::with_lags(omega, 0.0, MIN_LAGS - 1).is_err());
}

/// Five lags through the generic code are the former closed formulas (bit for bit), for the
/// prefilter, the dither and the sine.
#[test]
fn five_lags_are_the_published_formulas() {
    let mut f = Prefilter::new(40.0, 0.3).expect("prefilter");
    for n in 0..200 {
        f.advance(0.3 + 0.01 * n as f64, 0.3 + 0.01 * (n + 1) as f64, 1e-3);
        let y = f.states().to_vec();
        let w = f.omega();
        let r = f.reference();
        let want = [
            y[4],
            w * (y[3] - y[4]),
            w * w * (y[2] - 2.0 * y[3] + y[4]),
            w * w * w * (y[1] - 3.0 * y[2] + 3.0 * y[3] - y[4]),
            w * w * w * w * (y[0] - 4.0 * y[1] + 6.0 * y[2] - 4.0 * y[3] + y[4]),
        ];
        assert_eq!(arr(&r).map(f64::to_bits), want.map(f64::to_bits));
    }
    let s = Sine::paper();
    for &t in &[0.0, 0.013, 0.71] {
        let w = 2.0 * std::f64::consts::PI * s.frequency;
        let (sn, c) = (w * t).sin_cos();
        let a = s.amplitude;
        let want = [a * sn, a * w * c, -a * w * w * sn, -a * w * w * w * c, a * w * w * w * w * sn];
        assert_eq!(arr(&s.at(t)).map(f64::to_bits), want.map(f64::to_bits));
        let mut six = [0.0; 6];
        s.derivatives(t, &mut six);
        assert_eq!(six[5].to_bits(), (a * w * w * w * w * w * c).to_bits());
    }
}

/// A generator for a chain of order 6 gives r0..r6 (seven lags), base and dither alike.
#[test]
fn a_longer_chain_gets_its_derivatives() {
    use sim::signals::lags_for;
    assert_eq!(lags_for(2).unwrap(), 5);
    assert_eq!(lags_for(4).unwrap(), 5);
    assert_eq!(lags_for(6).unwrap(), 7);
    assert!(lags_for(sim::signals::MAX_ORDER + 1).is_err());
    let wave = Waveform::Steps { initial: 0.0, steps: vec![(0.01, 1.0)] };
    let base = Base::Filtered(Filtered::with_lags(wave, 50.0, 7).expect("filter"));
    let dither = Dither::with_lags(1e-3, 300.0, 1e-4, 4, 7).expect("dither");
    let mut g = ReferenceGenerator::new(base, Some(dither));
    assert_eq!(g.lags(), 7);
    for _ in 0..300 {
        g.advance(1e-4);
    }
    let mut r = [f64::NAN; 7];
    g.fill(|k, v| r[k] = v, 7);
    assert!(r.iter().all(|v| v.is_finite()) && r[6] != 0.0, "{r:?}");
}

/// The sine that sets in later (motion after a rest): zero before its onset, the plain sine after
/// the fade-in, r1..r4 the derivatives of r0..r3 (central differences) inside the fade-in, and
/// r0..r4 continuous at both ends of it (C⁴).
#[test]
fn faded_sine_is_c4_through_its_onset() {
    let f = FadedSine { sine: Sine::paper(), start: 2.0, ramp: 0.5 };
    f.validate().unwrap();
    assert_eq!(arr(&f.at(1.9)), [0.0; 5]);
    let plain = Sine { ..Sine::paper() };
    for t in [2.5, 2.61, 3.0] {
        let (a, b) = (arr(&f.at(t)), arr(&plain.at(t - 2.0)));
        for k in 0..5 {
            assert_relative_eq!(a[k], b[k], epsilon = 1e-9 * b[k].abs().max(1.0));
        }
    }
    let w = 4.0 * std::f64::consts::PI;
    let h = 1e-6;
    for t in [2.0003, 2.1, 2.25, 2.4999] {
        let (m, c, p) = (arr(&f.at(t - h)), arr(&f.at(t)), arr(&f.at(t + h)));
        for k in 0..4 {
            let fd = (p[k] - m[k]) / (2.0 * h);
            let scale = 2.0 * std::f64::consts::PI * (w + 1.0 / 0.5).powi(k as i32 + 1);
            assert!((fd - c[k + 1]).abs() < 1e-5 * scale, "t={t} r{}: fd {fd} vs {}", k + 1, c[k + 1]);
        }
    }
    // continuity at both ends: each r_k just inside the fade-in equals its value just outside
    for (inside, outside) in [(f.at(2.0 + 1e-9), f.at(2.0)), (f.at(2.5 - 1e-9), f.at(2.5 + 1e-9))] {
        for (k, (a, b)) in arr(&inside).iter().zip(arr(&outside)).enumerate() {
            let scale = 2.0 * std::f64::consts::PI * (w + 2.0).powi(k as i32);
            assert!((a - b).abs() < 1e-6 * scale, "r{k} jumps: {a} vs {b}");
        }
    }
    let bad = FadedSine { ramp: 0.0, ..f };
    assert!(bad.validate().unwrap_err().to_string().contains("fade-in"));
}

/// A header binds the columns by name, in either order (`value,t` was read by position: t
/// taken from the values); one that names no time column is refused at its line.
#[test]
fn a_csv_header_binds_the_columns_by_name() {
    let direct = Table::from_csv_str("t,value\n0,0\n0.05,1\n", "ref.csv").expect("t,value");
    let swapped = Table::from_csv_str("value,t\n0,0\n1,0.05\n", "ref.csv").expect("value,t");
    assert_eq!(swapped.points(), direct.points());
    let units = Table::from_csv_str("Time [s], value [rad]\n0,0\n0.05,1\n", "ref.csv").expect("with units");
    assert_eq!(units.points(), direct.points());
    for bad in ["x,y\n0,0\n1,1\n", "t,time\n0,0\n1,1\n", "t,value,extra\n0,0,0\n"] {
        let (line, msg) = csv_err(bad);
        assert_eq!(line, 1, "{bad}");
        assert!(msg.contains("the time named `t`"), "{bad}: {msg}");
    }
}
