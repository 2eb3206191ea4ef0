//! Tests of the RLS identifier (controller/src/identifier.rs).
//!
//! The plant is simulated here (law.md eq. 10, RK4 at h = 1e-4 s, zero-order-hold input) with the
//! default bench numbers of law.md; the identifier only sees the sampled state (optionally with
//! sensor noise) and never the plant's derivatives.

use controller::identifier::{Identifier, IdentifierError, IdentifierSettings, IdentifierStatus, SkipReason};
// The frozen published model (not the editable `models/ehs.model`): the paper identifier is
// written for it, and these tests use its numbers.
use controller::models::published::{EhsPublished, Known, Params, State};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const H: f64 = 1e-4;

/// pa = 2βCd/(V√ρ) with β = 7000 bar, Cd = 0.61, V = 20 cm³, ρ = 8.5e-7 daN·s²/cm⁴.
fn pa_bench() -> f64 {
    2.0 * 7000.0 * 0.61 / (20.0 * 8.5e-7_f64.sqrt())
}

fn bench() -> Params {
    Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: pa_bench(), pb: 14.0, pc: 420.0 }
}

fn known(a: f64) -> Known {
    Known { ra: 50.0, rb: 1.325, Ps: 70.0, a }
}

/// Initial estimates off by ±30 % (alternating signs).
fn off_by_30(p: &Params) -> Params {
    let a = p.to_array();
    let s = [1.3, 0.7, 1.3, 0.7, 1.3, 0.7];
    Params::from_array(core::array::from_fn(|i| a[i] * s[i]))
}

fn deriv(x: &[f64; 4], u: f64, th: &Params, k: &Known) -> [f64; 4] {
    let sig = (0.5 * k.a * x[3]).tanh();
    let g = (k.Ps - x[2] * sig).max(0.0).sqrt();
    [x[1], th.wa * x[2] - th.wb * x[1] - th.wc, th.pa * x[3] * g - th.pb * x[2] - th.pc * x[1], -k.ra * x[3] + k.rb * u]
}

fn rk4(x: &[f64; 4], u: f64, h: f64, th: &Params, k: &Known) -> [f64; 4] {
    let add = |a: &[f64; 4], b: &[f64; 4], s: f64| -> [f64; 4] { core::array::from_fn(|i| a[i] + s * b[i]) };
    let k1 = deriv(x, u, th, k);
    let k2 = deriv(&add(x, &k1, h / 2.0), u, th, k);
    let k3 = deriv(&add(x, &k2, h / 2.0), u, th, k);
    let k4 = deriv(&add(x, &k3, h), u, th, k);
    core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

fn gauss(rng: &mut StdRng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
}

/// Rich open-loop input: five sinusoids (0.12, 0.05, 0.03 V at 2, 4.7, 9.1 Hz below the hydraulic
/// resonance ≈ 18 Hz; 0.08, 0.05 V at 37, 53 Hz above it) plus a smooth dither (white noise through
/// two 300 rad/s lags, ≈ 0.022 V RMS). Peak |u| ≈ 0.3 V, peak |x3| ≈ 60 bar (< Ps = 70).
struct Input {
    rng: StdRng,
    lag: [f64; 2],
}

impl Input {
    fn new(seed: u64) -> Self {
        Self { rng: StdRng::seed_from_u64(seed), lag: [0.0; 2] }
    }
    fn at(&mut self, t: f64) -> f64 {
        use core::f64::consts::PI;
        let c = 1.0 - (-300.0 * H).exp();
        let w = gauss(&mut self.rng) * 0.015 * (2.0 / c).sqrt() * 2.0;
        self.lag[0] += c * (w - self.lag[0]);
        self.lag[1] += c * (self.lag[0] - self.lag[1]);
        0.12 * (2.0 * PI * 2.0 * t).sin()
            + 0.05 * (2.0 * PI * 4.7 * t + 1.0).sin()
            + 0.03 * (2.0 * PI * 9.1 * t + 2.0).sin()
            + 0.08 * (2.0 * PI * 37.0 * t + 0.5).sin()
            + 0.05 * (2.0 * PI * 53.0 * t + 2.5).sin()
            + self.lag[1]
    }
}

/// Sensor noise standard deviations on (x2 [rad/s], x3 [bar], x4 [cm²]).
#[derive(Clone, Copy)]
struct Noise {
    x2: f64,
    x3: f64,
    x4: f64,
}

const NO_NOISE: Noise = Noise { x2: 0.0, x3: 0.0, x4: 0.0 };
/// law.md: 0.05 rad/s, 0.05 bar, 1 mV of spool sensor (0.0265 cm²/V → 2.65e-5 cm²).
const BENCH_NOISE: Noise = Noise { x2: 0.05, x3: 0.05, x4: 2.65e-5 };

struct Run {
    /// (t, estimates) at every sample.
    trace: Vec<(f64, Params)>,
    id: Identifier<EhsPublished>,
    statuses_skipped: usize,
    in_bounds: bool,
    peak_u: f64,
    peak_x3: f64,
}

/// Open-loop run of `t_end` seconds; the load wc steps to `wc_after` at `t_step`.
fn simulate(
    settings: IdentifierSettings,
    a: f64,
    t_end: f64,
    t_step: f64,
    wc_after: f64,
    noise: Noise,
    seed: u64,
) -> Run {
    let k = known(a);
    let nominal = bench();
    let mut id = match Identifier::<EhsPublished>::new(settings, k, nominal, off_by_30(&nominal), H) {
        Ok(id) => id,
        Err(e) => panic!("identifier rejected default settings: {e}"),
    };
    let (lo, hi) = id.bounds();
    let (lo, hi) = (lo.to_array(), hi.to_array());
    let mut input = Input::new(seed);
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed);
    let mut x = [0.0; 4];
    let mut u = 0.0;
    let n = (t_end / H).round() as usize;
    let mut run = Run {
        trace: Vec::with_capacity(n + 1),
        id: id.clone(),
        statuses_skipped: 0,
        in_bounds: true,
        peak_u: 0.0,
        peak_x3: 0.0,
    };
    for i in 0..=n {
        let t = i as f64 * H;
        let measured = State {
            x1: x[0],
            x2: x[1] + noise.x2 * gauss(&mut rng),
            x3: x[2] + noise.x3 * gauss(&mut rng),
            x4: x[3] + noise.x4 * gauss(&mut rng),
        };
        if let IdentifierStatus::Skipped(_) = id.update(&measured, u) {
            run.statuses_skipped += 1;
        }
        let est = id.estimates();
        let e = est.to_array();
        if !(0..6).all(|j| e[j].is_finite() && e[j] >= lo[j] && e[j] <= hi[j]) {
            run.in_bounds = false;
        }
        run.trace.push((t, est));
        // Command for the next sample, then one RK4 step of the plant (ZOH).
        u = input.at(t);
        run.peak_u = run.peak_u.max(u.abs());
        run.peak_x3 = run.peak_x3.max(x[2].abs());
        let mut th = bench();
        if t >= t_step - 1e-12 {
            th.wc = wc_after;
        }
        x = rk4(&x, u, H, &th, &k);
    }
    run.id = id;
    run
}

fn rel_err(est: &Params, truth: &Params) -> [f64; 6] {
    let (e, t) = (est.to_array(), truth.to_array());
    core::array::from_fn(|i| ((e[i] - t[i]) / t[i]).abs())
}

/// Time after which `pred` holds for every sample in [from, to]; None if it fails at `to`.
fn settled_after(run: &Run, from: f64, to: f64, pred: impl Fn(&Params) -> bool) -> Option<f64> {
    let mut last_bad = None;
    let mut any = false;
    for (t, p) in &run.trace {
        if *t < from - 1e-12 || *t > to + 1e-12 {
            continue;
        }
        any = true;
        if !pred(p) {
            last_bad = Some(*t);
        }
    }
    if !any {
        return None;
    }
    match last_bad {
        None => Some(from),
        Some(t) if t >= to - 1e-12 => None,
        Some(t) => Some(t + H),
    }
}

fn at(run: &Run, t: f64) -> Params {
    let i = ((t / H).round() as usize).min(run.trace.len() - 1);
    run.trace[i].1
}

const T_STEP: f64 = 1.5;

/// Test (2): noise-free open loop, a = 1e4, 1e3, 1e2: all six within 5 % in ≤ 1 s (measured
/// 55–69 ms, 20 ms of which filter settling), then the load step wc 2 → 20 at 1.5 s and ŵc back
/// within 5 % of 20 in ≤ 50 ms (measured +21.4, +21.8, +22.3 ms; one reset, in the wc block).
#[test]
fn open_loop_converges_and_recovers_from_load_step() {
    for a in [1e4, 1e3, 1e2] {
        let run = simulate(IdentifierSettings::default(), a, T_STEP + 1.0, T_STEP, 20.0, NO_NOISE, 1);
        let truth = bench();
        let conv = settled_after(&run, 0.0, T_STEP - H, |p| rel_err(p, &truth).iter().all(|e| *e < 0.05));
        let per_param: Vec<Option<f64>> =
            (0..6).map(|j| settled_after(&run, 0.0, T_STEP - H, |p| rel_err(p, &truth)[j] < 0.05)).collect();
        let before = at(&run, T_STEP - H);
        println!(
            "a = {a:e}: peak |u| = {:.3} V, peak |x3| = {:.1} bar; all six within 5 % from t = {conv:?} s; per parameter {per_param:?}",
            run.peak_u, run.peak_x3
        );
        println!("  rel. errors just before the step: {:?}", rel_err(&before, &truth));
        // Noise-free bias of the filtered regression (first-order-hold SVF): measured ≤ 2.5e-5
        // (a zero-order-hold discretisation gives 2e-4…8e-4).
        let bias = rel_err(&before, &truth).iter().fold(0.0f64, |a, b| a.max(*b));
        assert!(bias < 1e-4, "a = {a}: noise-free bias {bias} before the step");
        let conv = conv.unwrap_or(f64::INFINITY);
        assert!(conv <= 1.0, "a = {a}: six estimates not within 5 % by 1 s (settled at {conv})");
        assert_eq!(run.id.resets_per_block()[1], 0, "no reset expected in the (pa, pb, pc) block");

        let after = bench_after_step();
        let rec = settled_after(&run, T_STEP, T_STEP + 1.0 - H, |p| ((p.wc - 20.0) / 20.0).abs() < 0.05);
        let rec_all = settled_after(&run, T_STEP, T_STEP + 1.0 - H, |p| rel_err(p, &after).iter().all(|e| *e < 0.05));
        let end = at(&run, T_STEP + 1.0 - H);
        println!(
            "  after the step: ŵc within 5 % from +{:?} ms, all six from +{:?} ms; resets = {:?}; end errors {:?}",
            rec.map(|t| (t - T_STEP) * 1e3),
            rec_all.map(|t| (t - T_STEP) * 1e3),
            run.id.resets_per_block(),
            rel_err(&end, &after)
        );
        let rec = rec.map_or(f64::INFINITY, |t| t - T_STEP);
        assert!(rec <= 0.05, "a = {a}: ŵc not back within 5 % within 50 ms (took {rec} s)");
        assert!(rec_all.is_some_and(|t| t - T_STEP <= 0.1), "a = {a}: all six not back within 5 % within 100 ms");
        assert_eq!(run.id.resets_per_block(), [1, 0], "exactly one reset, in the (wa, wb, wc) block");
    }
}

fn bench_after_step() -> Params {
    Params { wc: 20.0, ..bench() }
}

/// The paper's forgetting alone (resets disabled) is slow after the step: α → 1 s⁻¹, ŵc follows
/// ≈ 2 + 18(1 − e^{−t}) — seconds, not ms. Shows that the reset is what delivers the 50 ms.
#[test]
fn forgetting_alone_recovers_slowly() {
    let settings = IdentifierSettings { reset_enabled: false, ..IdentifierSettings::default() };
    let run = simulate(settings, 1e4, T_STEP + 4.0, T_STEP, 20.0, NO_NOISE, 1);
    let rec = settled_after(&run, T_STEP, T_STEP + 4.0 - H, |p| ((p.wc - 20.0) / 20.0).abs() < 0.05);
    let wc_50ms = at(&run, T_STEP + 0.05).wc;
    let wc_1s = at(&run, T_STEP + 1.0).wc;
    println!(
        "forgetting only: ŵc = {wc_50ms:.2} at +50 ms, {wc_1s:.2} at +1 s, within 5 % from +{:?} s; α = {}",
        rec.map(|t| t - T_STEP),
        run.id.forgetting_rate()
    );
    assert_eq!(run.id.resets(), 0);
    assert!((run.id.forgetting_rate() - 1.0).abs() < 1e-9, "α must converge to α_max = 1 s⁻¹");
    assert!(((wc_50ms - 20.0) / 20.0).abs() > 0.5, "without resets ŵc should still be far off at +50 ms");
    let rec = rec.map_or(f64::INFINITY, |t| t - T_STEP);
    assert!(rec > 1.0, "forgetting alone should need seconds (took {rec} s)");
    // ŵc ≈ 2 + 18(1 − e^{−t}) at t = 1 s: 13.4; allow slack for the excitation's shape.
    assert!(wc_1s > 8.0 && wc_1s < 18.0, "ŵc at +1 s = {wc_1s}, expected ≈ 13");
}

/// Test (3): sensor noise σ = (0.05 rad/s, 0.05 bar, 2.65e-5 cm²), and 3× that: no runaway,
/// estimates in the box at every sample, no false covariance resets, trace(P) within the cap;
/// accuracy measured over the last 3 s of a 10 s run.
#[test]
fn noisy_measurements_no_runaway() {
    let t_end = 10.0;
    let truth = bench();
    let three = Noise { x2: 3.0 * BENCH_NOISE.x2, x3: 3.0 * BENCH_NOISE.x3, x4: 3.0 * BENCH_NOISE.x4 };
    // (noise, seed, tolerance on the worst relative error over the last 3 s: wa wb wc pa pb pc).
    // Tolerances are ≈ 4× the measured worst values (1× noise, two seeds: 0.0002 0.0011 0.0185
    // 0.0011 0.0081 0.0011; 3×: 0.0003 0.0032 0.048 0.0024 0.0159 0.0023; see the printout).
    let cases = [
        (BENCH_NOISE, 7, [0.001, 0.006, 0.08, 0.004, 0.02, 0.004]),
        (BENCH_NOISE, 8, [0.001, 0.006, 0.08, 0.004, 0.02, 0.004]),
        (three, 9, [0.003, 0.02, 0.25, 0.012, 0.06, 0.012]),
    ];
    for (noise, seed, tol) in cases {
        let run = simulate(IdentifierSettings::default(), 1e4, t_end, f64::INFINITY, 2.0, noise, seed);
        assert!(run.in_bounds, "estimate left the projection box or became non-finite");
        assert_eq!(run.statuses_skipped, 0);
        assert_eq!(run.id.resets(), 0, "false covariance reset under sensor noise (seed {seed})");
        let traces = run.id.covariance_traces();
        assert!(traces.iter().all(|t| t.is_finite() && *t <= 15000.0 + 1e-6), "trace(P) = {traces:?}");
        let mut worst = [0.0f64; 6];
        for (t, p) in &run.trace {
            if *t >= t_end - 3.0 {
                let e = rel_err(p, &truth);
                for j in 0..6 {
                    worst[j] = worst[j].max(e[j]);
                }
            }
        }
        let per_param: Vec<Option<f64>> =
            (0..6).map(|j| settled_after(&run, 0.0, t_end, |p| rel_err(p, &truth)[j] < 0.05)).collect();
        println!(
            "noise ×{:.0} seed {seed}: worst rel. error over the last 3 s (wa wb wc pa pb pc) = {:?}; end = {:?}; within 5 % for good from {per_param:?} s",
            noise.x2 / BENCH_NOISE.x2,
            worst.map(|e| (e * 1e4).round() / 1e4),
            rel_err(&at(&run, t_end), &truth).map(|e| (e * 1e4).round() / 1e4)
        );
        for j in 0..6 {
            assert!(worst[j] < tol[j], "seed {seed}, parameter {j}: worst error {} ≥ {}", worst[j], tol[j]);
        }
    }
}

/// Test (1): synthetic regression with known θ and additive output noise, fed through
/// `update_regression` (no filters). Regressors of bench-like size; noise σ = 1 rad/s² and 10 bar/s.
#[test]
fn synthetic_regression_recovers_theta() {
    let truth = bench();
    let settings = IdentifierSettings { alpha_max: 0.0, reset_enabled: false, ..IdentifierSettings::default() };
    let mut id = match Identifier::<EhsPublished>::new(settings, known(1e4), truth, off_by_30(&truth), 1e-3) {
        Ok(id) => id,
        Err(e) => panic!("{e}"),
    };
    let mut rng = StdRng::seed_from_u64(3);
    let th = truth.to_array();
    let n = 20_000;
    for _ in 0..n {
        let x2 = 50.0 * gauss(&mut rng);
        let x3 = 20.0 * gauss(&mut rng);
        let v = 0.008 * gauss(&mut rng) * 8.0;
        let pw = [x3, -x2, -1.0];
        let pp = [v, -x3, -x2];
        let y0 = th[0] * pw[0] + th[1] * pw[1] + th[2] * pw[2] + 1.0 * gauss(&mut rng);
        let y1 = th[3] * pp[0] + th[4] * pp[1] + th[5] * pp[2] + 10.0 * gauss(&mut rng);
        let s = id.update_regression([y0, y1], pw, pp);
        assert!(matches!(s, IdentifierStatus::Updated), "{s:?}");
    }
    let err = rel_err(&id.estimates(), &truth);
    // Expected LS standard deviations (h = 1e-3, no forgetting, N = 20000): σ_y/(σ_φ·√N)
    // relative to θ: wa 1/(20·141·30) ≈ 1.2e-5, wb 1/(50·141·2) ≈ 7e-5, wc 1/141/2 ≈ 3.5e-3,
    // pa 10/(0.064·141·4.63e5) ≈ 2.4e-6, pb 10/(20·141·14) ≈ 2.5e-4, pc 10/(50·141·420) ≈ 3.4e-6.
    // Tolerance = 5σ.
    let tol = [6e-5, 3.5e-4, 1.8e-2, 1.2e-5, 1.3e-3, 1.7e-5];
    println!("synthetic: relative errors {err:?}, tolerances {tol:?}");
    for j in 0..6 {
        assert!(err[j] < tol[j], "parameter {j}: error {} ≥ {}", err[j], tol[j]);
    }
}

/// Forgetting schedule α_n = α_max − λ(α_max − α_{n−1}) and the trace cap under no excitation.
#[test]
fn forgetting_schedule_and_covariance_cap() {
    let truth = bench();
    let mut id = match Identifier::<EhsPublished>::new(IdentifierSettings::default(), known(1e4), truth, truth, H) {
        Ok(id) => id,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(id.forgetting_rate(), 0.0);
    let _ = id.update_regression([0.0, 0.0], [0.0; 3], [0.0; 3]);
    assert!((id.forgetting_rate() - 0.01).abs() < 1e-12, "α(t_1) = 1 − 0.99·(1 − 0) = 0.01");
    // No excitation at all for 10 s: forgetting would blow P up as e^{αt}; the cap holds it.
    for _ in 0..100_000 {
        let _ = id.update_regression([0.0, 0.0], [0.0; 3], [0.0; 3]);
    }
    assert!((id.forgetting_rate() - 1.0).abs() < 1e-9);
    let tr = id.covariance_traces();
    println!("trace(P) after 10 s without excitation: {tr:?}");
    assert!(tr.iter().all(|t| (*t - 15000.0).abs() < 1e-6), "trace(P) = {tr:?}, cap 15000");
    assert_eq!(id.estimates(), truth);
}

fn good() -> (IdentifierSettings, Known, Params, Params) {
    (IdentifierSettings::default(), known(1e4), bench(), off_by_30(&bench()))
}

/// Test (4a): bad settings give the matching error.
#[test]
fn bad_settings_are_rejected() {
    let (s, k, n, i) = good();
    assert!(Identifier::<EhsPublished>::new(s, k, n, i, H).is_ok());

    assert_eq!(
        Identifier::<EhsPublished>::new(s, k, n, i, 0.0).err(),
        Some(IdentifierError::NonPositiveStep { h: 0.0 })
    );
    assert!(matches!(
        Identifier::<EhsPublished>::new(s, k, n, i, f64::NAN).err(),
        Some(IdentifierError::NonPositiveStep { .. })
    ));

    let bad_nominal = Params { pb: 0.0, ..n };
    assert_eq!(
        Identifier::<EhsPublished>::new(s, k, bad_nominal, i, H).err(),
        Some(IdentifierError::NonPositiveNominal { field: "pb", value: 0.0 })
    );
    let bad_nominal = Params { wa: -30.0, ..n };
    assert!(matches!(
        Identifier::<EhsPublished>::new(s, k, bad_nominal, i, H).err(),
        Some(IdentifierError::NonPositiveNominal { field: "wa", .. })
    ));

    // wc bounds are [−10, 100] × 2 = [−20, 200]: 250 is outside.
    let bad_init = Params { wc: 250.0, ..i };
    assert_eq!(
        Identifier::<EhsPublished>::new(s, k, n, bad_init, H).err(),
        Some(IdentifierError::InitialOutOfBounds { field: "wc", value: 250.0, lower: -20.0, upper: 200.0 })
    );
    let bad_init = Params { pa: f64::NAN, ..i };
    assert!(matches!(
        Identifier::<EhsPublished>::new(s, k, n, bad_init, H).err(),
        Some(IdentifierError::InitialOutOfBounds { field: "pa", .. })
    ));

    let cases: [(IdentifierSettings, &str); 14] = [
        (IdentifierSettings { limits: State { x3: 0.0, ..s.limits }, ..s }, "limits"),
        (IdentifierSettings { reset_prior_std: Params { wb: 0.0, ..s.reset_prior_std }, ..s }, "reset_prior_std"),
        (IdentifierSettings { p_reset_max: 10.0, ..s }, "p_reset_max"),
        (IdentifierSettings { svf_damping: 0.0, ..s }, "svf_damping"),
        (IdentifierSettings { lambda: 1.5, ..s }, "lambda"),
        (IdentifierSettings { lambda: 0.0, ..s }, "lambda"),
        (IdentifierSettings { alpha_max: -1.0, ..s }, "alpha_max"),
        (IdentifierSettings { alpha_max: 1e4, ..s }, "alpha_max"),
        (IdentifierSettings { p0: 0.0, ..s }, "p0"),
        (IdentifierSettings { trace_cap: 100.0, ..s }, "trace_cap"),
        (IdentifierSettings { svf_bandwidth: 1e5, ..s }, "svf_bandwidth"),
        (IdentifierSettings { reset_threshold: 0.5, ..s }, "reset_threshold"),
        (IdentifierSettings { lower: Params { wa: 0.0, ..s.lower }, ..s }, "lower.wa"),
        (IdentifierSettings { lower: Params { pa: -1.0, ..s.lower }, ..s }, "lower.pa"),
    ];
    for (bad, field) in cases {
        match Identifier::<EhsPublished>::new(bad, k, n, i, H) {
            Err(IdentifierError::InvalidSetting { field: f, reason }) => {
                assert_eq!(f, field, "wrong field reported ({reason})");
            }
            other => panic!("{field}: expected InvalidSetting, got {other:?}"),
        }
    }
    let empty = IdentifierSettings { upper: Params { wb: -1.0, ..s.upper }, ..s };
    assert!(matches!(
        Identifier::<EhsPublished>::new(empty, k, n, i, H).err(),
        Some(IdentifierError::InvalidBounds { field: "wb", .. })
    ));
    let bad_known = Known { Ps: 0.0, ..k };
    assert_eq!(
        Identifier::<EhsPublished>::new(s, bad_known, n, i, H).err(),
        Some(IdentifierError::InvalidKnown { field: "Ps", value: 0.0 })
    );
    // Errors print which field and why.
    let msg = format!("{}", IdentifierError::InvalidSetting { field: "p0", reason: "must be > 0 and finite" });
    assert!(msg.contains("p0"));
}

/// Test (4b): NaN / out-of-domain measurements → Skipped, estimates and covariance unchanged;
/// identification resumes after the filters have settled again.
#[test]
fn bad_measurements_are_skipped() {
    let k = known(1e4);
    let nominal = bench();
    let mut id =
        match Identifier::<EhsPublished>::new(IdentifierSettings::default(), k, nominal, off_by_30(&nominal), H) {
            Ok(id) => id,
            Err(e) => panic!("{e}"),
        };
    let mut input = Input::new(5);
    let mut x = [0.0; 4];
    let mut u = 0.0;
    let mut statuses = Vec::new();
    let mut step = |id: &mut Identifier<EhsPublished>, x: &mut [f64; 4], u: &mut f64, t: f64| {
        let s = id.update(&State::from_array(*x), *u);
        *u = input.at(t);
        *x = rk4(x, *u, H, &bench(), &k);
        s
    };
    // First sample starts the filters; 20 ms of settling follow.
    assert_eq!(step(&mut id, &mut x, &mut u, 0.0), IdentifierStatus::Settling);
    for i in 1..3000 {
        statuses.push(step(&mut id, &mut x, &mut u, i as f64 * H));
    }
    assert!(statuses[..199].iter().all(|s| *s == IdentifierStatus::Settling), "settling for 200 samples");
    assert!(statuses[200..].iter().all(|s| *s == IdentifierStatus::Updated));
    let before = id.estimates();
    let traces = id.covariance_traces();
    assert_ne!(before, off_by_30(&nominal), "estimates should have moved by now");

    for bad in [
        State { x2: f64::NAN, ..State::from_array(x) },
        State { x3: f64::INFINITY, ..State::from_array(x) },
        State { x4: f64::NAN, ..State::from_array(x) },
    ] {
        assert_eq!(id.update(&bad, u), IdentifierStatus::Skipped(SkipReason::NonFinite));
        assert_eq!(id.estimates(), before);
        assert_eq!(id.covariance_traces(), traces);
    }
    // x3 = 150 bar with the spool open positively: Ps − x3·tanh(a·x4/2) = 70 − 150 < 0.
    let out = State { x3: 150.0, x4: 0.01, ..State::from_array(x) };
    assert_eq!(id.update(&out, u), IdentifierStatus::Skipped(SkipReason::OutOfDomain));
    assert_eq!(id.estimates(), before);
    // Finite but absurd: 1e150 rad/s would overflow φφᵀ inside the filters' memory.
    let absurd = State { x2: 1e150, ..State::from_array(x) };
    assert_eq!(id.update(&absurd, u), IdentifierStatus::Skipped(SkipReason::OutOfRange));
    assert_eq!(id.estimates(), before);
    assert_eq!(id.counts().1, 5);

    // Back to valid data: filters restart (Settling) for 1 + 200 samples, estimates untouched,
    // then updates resume with finite estimates.
    for i in 3000..3201 {
        assert_eq!(step(&mut id, &mut x, &mut u, i as f64 * H), IdentifierStatus::Settling, "sample {i}");
    }
    assert_eq!(id.estimates(), before, "nothing may change while the filters settle");
    for i in 3201..4000 {
        assert_eq!(step(&mut id, &mut x, &mut u, i as f64 * H), IdentifierStatus::Updated, "sample {i}");
    }
    assert_ne!(id.estimates(), before);
    assert!(id.estimates().to_array().iter().all(|v| v.is_finite()));
    // Clone + Debug.
    let copy = id.clone();
    assert!(format!("{copy:?}").contains("Identifier"));
}

/// Noise-free load steps at several instants (different excitation phases): ŵc back within 5 %
/// in ≤ 50 ms every time; the default (anisotropic, noise-scaled) reset prior is compared with a
/// plain reset to P0, which is measured and printed but not required to meet 50 ms.
#[test]
fn load_step_at_several_phases() {
    let plain = IdentifierSettings { reset_prior_std: Params::default(), ..IdentifierSettings::default() };
    let mut times = Vec::new();
    for (k, ts) in [1.2, 1.37, 1.61, 1.83, 2.05, 2.31].into_iter().enumerate() {
        let mut line = format!("step at {ts} s:");
        for (name, settings) in [("default", IdentifierSettings::default()), ("plain P0", plain)] {
            let run = simulate(settings, 1e4, ts + 0.5, ts, 20.0, NO_NOISE, 1 + k as u64);
            let rec = settled_after(&run, ts, ts + 0.5 - H, |p| ((p.wc - 20.0) / 20.0).abs() < 0.05);
            let rec = rec.map_or(f64::INFINITY, |t| t - ts);
            let (mut wa_lo, mut wa_hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for (t, p) in &run.trace {
                if *t > ts {
                    wa_lo = wa_lo.min(p.wa);
                    wa_hi = wa_hi.max(p.wa);
                }
            }
            line += &format!(" {name}: ŵc within 5 % from +{:.1} ms (ŵa in [{wa_lo:.1}, {wa_hi:.1}]);", rec * 1e3);
            if name == "default" {
                assert_eq!(run.id.resets_per_block(), [1, 0], "{line}");
                assert!(rec <= 0.05, "{line}");
                assert!(wa_lo > 0.8 * 30.0 && wa_hi < 1.2 * 30.0, "ŵa transient too large: {line}");
                times.push(rec);
            }
        }
        println!("{line}");
    }
    println!("default: worst {:.1} ms", times.iter().fold(0.0f64, |a, b| a.max(*b)) * 1e3);
}

/// Sensor noise, load steps at several instants: exactly one reset (in the wc block), estimates in
/// the box, ŵc within 10 % of 20 by +0.3 s and within 5 % by +0.5 s; long noisy runs without a
/// step: no false reset.
#[test]
fn noisy_load_steps_and_false_resets() {
    for seed in 40..46u64 {
        let ts = 1.3 + 0.17 * (seed - 40) as f64;
        let run = simulate(IdentifierSettings::default(), 1e4, ts + 1.0, ts, 20.0, BENCH_NOISE, seed);
        let rec10 = settled_after(&run, ts, ts + 1.0 - H, |p| ((p.wc - 20.0) / 20.0).abs() < 0.1);
        let rec5 = settled_after(&run, ts, ts + 1.0 - H, |p| ((p.wc - 20.0) / 20.0).abs() < 0.05);
        let (mut wa_lo, mut wa_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (t, p) in &run.trace {
            if *t > ts {
                wa_lo = wa_lo.min(p.wa);
                wa_hi = wa_hi.max(p.wa);
            }
        }
        println!(
            "noisy step at {ts:.2} s: resets {:?}, ŵc within 10 % from +{:?} ms, within 5 % from +{:?} ms, ŵa in [{wa_lo:.1}, {wa_hi:.1}], reset P (wa wb wc) = {:?}",
            run.id.resets_per_block(),
            rec10.map(|t| ((t - ts) * 1e4).round() / 10.0),
            rec5.map(|t| ((t - ts) * 1e4).round() / 10.0),
            &run.id.last_reset_covariance()[..3]
        );
        assert!(run.in_bounds);
        assert_eq!(run.id.resets_per_block(), [1, 0]);
        assert!(rec10.is_some_and(|t| t - ts <= 0.3), "ŵc not within 10 % by +0.3 s");
        assert!(rec5.is_some_and(|t| t - ts <= 0.5), "ŵc not within 5 % by +0.5 s");
    }
    let three = Noise { x2: 3.0 * BENCH_NOISE.x2, x3: 3.0 * BENCH_NOISE.x3, x4: 3.0 * BENCH_NOISE.x4 };
    for (noise, seed) in [(BENCH_NOISE, 20), (BENCH_NOISE, 21), (three, 30)] {
        let run = simulate(IdentifierSettings::default(), 1e4, 20.0, f64::INFINITY, 2.0, noise, seed);
        println!("20 s noise ×{:.0} seed {seed}: resets {:?}", noise.x2 / BENCH_NOISE.x2, run.id.resets_per_block());
        assert!(run.in_bounds);
        assert_eq!(run.id.resets(), 0, "false reset");
    }
}

/// The hand-written regression describes the published model: a model without its names, or
/// with an estimated parameter it has no regression for, is refused by name, not run silently.
#[test]
fn a_model_the_regression_does_not_describe_is_refused_by_name() {
    use controller::models::second_order as so;
    let err = Identifier::<so::SecondOrder>::new(
        IdentifierSettings::default(),
        so::Known { m: 1.0 },
        so::Params { k: 1.0, c: 1.0 },
        so::Params { k: 1.0, c: 1.0 },
        H,
    )
    .err();
    match err {
        Some(IdentifierError::ModelMismatch { name, .. }) => assert_eq!(name, "x2"),
        other => panic!("expected ModelMismatch, got {other:?}"),
    }
    let msg = err_text::<so::SecondOrder>();
    assert!(msg.contains("describes the published model") && msg.contains("`x2`"), "{msg}");
}

fn err_text<M: controller::Model>() -> String {
    let e = Identifier::<M>::new(
        IdentifierSettings::default(),
        M::Known::default(),
        M::Params::default(),
        M::Params::default(),
        H,
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    e
}
