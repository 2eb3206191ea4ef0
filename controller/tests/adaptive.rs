//! Tests of the generic identifier (controller/src/adaptive.rs) on generated models.
//!
//! Each plant is the model's own `plant_rhs`, integrated by RK4 at h = 1e-4 s with a zero-order
//! hold on the input; the identifier sees only the sampled state, noise-free.

use controller::adaptive::{AdaptiveError, AdaptiveSettings, GenericIdentifier, ParamSetting};
use controller::identifier::{Identifier, IdentifierSettings, IdentifierStatus, SkipReason};
use controller::model::{Model, Vector};
use controller::{Ehs, plant_rhs};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const H: f64 = 1e-4;

/// The generic identifier with the hand-written one's recursion: the excitation gate (not in
/// the paper, nor in controller/src/identifier.rs) off. The hand-written identifier is the
/// reference for that recursion, to ~1e-13; the gate is checked on its own below
/// (`the_gate_*`), against the same recursion run without it.
fn paper_recursion() -> AdaptiveSettings {
    AdaptiveSettings::from_identifier(&IdentifierSettings::default())
}

fn rk4<M: Model>(x: &M::State, u: f64, th: &M::Params, k: &M::Known) -> M::State {
    let add = |a: &M::State, b: &M::State, s: f64| a.zip_with(b, |p, q| p + s * q);
    let k1 = plant_rhs::<M>(x, th, k, u);
    let k2 = plant_rhs::<M>(&add(x, &k1, H / 2.0), th, k, u);
    let k3 = plant_rhs::<M>(&add(x, &k2, H / 2.0), th, k, u);
    let k4 = plant_rhs::<M>(&add(x, &k3, H), th, k, u);
    M::State::from_fn(|i| x.get(i) + H / 6.0 * (k1.get(i) + 2.0 * k2.get(i) + 2.0 * k3.get(i) + k4.get(i)))
}

fn gauss(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
}

/// The open-loop input of controller/tests/identifier.rs (five sinusoids plus a smooth dither),
/// scaled by `gain`.
struct Input {
    rng: StdRng,
    lag: [f64; 2],
    gain: f64,
}

impl Input {
    fn new(seed: u64, gain: f64) -> Self {
        Self { rng: StdRng::seed_from_u64(seed), lag: [0.0; 2], gain }
    }
    fn at(&mut self, t: f64) -> f64 {
        use core::f64::consts::PI;
        let c = 1.0 - (-300.0 * H).exp();
        let w = gauss(&mut self.rng) * 0.015 * (2.0 / c).sqrt() * 2.0;
        self.lag[0] += c * (w - self.lag[0]);
        self.lag[1] += c * (self.lag[0] - self.lag[1]);
        self.gain
            * (0.12 * (2.0 * PI * 2.0 * t).sin()
                + 0.05 * (2.0 * PI * 4.7 * t + 1.0).sin()
                + 0.03 * (2.0 * PI * 9.1 * t + 2.0).sin()
                + 0.08 * (2.0 * PI * 37.0 * t + 0.5).sin()
                + 0.05 * (2.0 * PI * 53.0 * t + 2.5).sin()
                + self.lag[1])
    }
}

fn pa_bench() -> f64 {
    2.0 * 7000.0 * 0.61 / (20.0 * 8.5e-7_f64.sqrt())
}

/// Bench parameters (wa, wb, wc, pa, pb, pc), by name.
fn bench<P: Vector>() -> P {
    let v = [("wa", 30.0), ("wb", 2.0), ("wc", 2.0), ("pa", pa_bench()), ("pb", 14.0), ("pc", 420.0)];
    let mut p = P::default();
    for (n, x) in v {
        p.set(P::index_of(n).unwrap(), x);
    }
    p
}

fn bench_known<K: Vector>() -> K {
    let mut k = K::default();
    for (n, x) in [("ra", 50.0), ("rb", 1.325), ("Ps", 70.0), ("a", 1e4)] {
        k.set(K::index_of(n).unwrap(), x);
    }
    k
}

/// The defaults of `IdentifierSettings` per name: box and reset prior.
fn ehs_param_settings() -> Vec<(&'static str, ParamSetting)> {
    let s = IdentifierSettings::default();
    let nom: controller::Params = bench();
    controller::Params::NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let ps = ParamSetting {
                nominal: nom.get(i),
                lower: s.lower.get(i),
                upper: s.upper.get(i),
                reset_std: s.reset_prior_std.get(i),
            };
            (*n, ps)
        })
        .collect()
}

/// ±30 % off, alternating signs.
fn off_by_30<P: Vector>(p: &P) -> P {
    P::from_fn(|i| p.get(i) * if i % 2 == 0 { 1.3 } else { 0.7 })
}

fn max_rel_err<P: Vector>(est: &P, truth: &P) -> f64 {
    (0..P::N).map(|i| ((est.get(i) - truth.get(i)) / truth.get(i)).abs()).fold(0.0, f64::max)
}

/// Open loop for `t_end` s: (t, generic estimates, measured state, input applied over the last
/// sample) per sample. `each` sees every sample before the generic identifier does.
fn run<M: Model>(
    id: &mut GenericIdentifier<M>,
    th: &M::Params,
    k: &M::Known,
    x0: M::State,
    mut input: Input,
    t_end: f64,
    mut each: impl FnMut(f64, &M::State, f64),
) -> Vec<(f64, M::Params)> {
    let n = (t_end / H).round() as usize;
    let mut x = x0;
    let mut u = 0.0;
    let mut trace = Vec::with_capacity(n + 1);
    for i in 0..=n {
        let t = i as f64 * H;
        each(t, &x, u);
        let status = id.update(&x, u);
        assert!(!matches!(status, IdentifierStatus::Skipped(_)), "t = {t}: {status:?}");
        trace.push((t, id.estimates()));
        u = input.at(t);
        x = rk4::<M>(&x, u, th, k);
    }
    trace
}

/// First time from which `pred` holds to the end of the trace.
fn settled<P: Copy>(trace: &[(f64, P)], pred: impl Fn(&P) -> bool) -> Option<f64> {
    let mut from = Some(0.0);
    for (t, p) in trace {
        if !pred(p) {
            from = None;
        } else if from.is_none() {
            from = Some(*t);
        }
    }
    from
}

/// (1) Paper model: all six within 5 % in ≈ 0.1 s, and the same estimates as the hand-written
/// identifier on the same data (up to the per-signal filtering).
#[test]
fn paper_model_converges_and_tracks_the_hand_written_identifier() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let init = off_by_30(&th);
    let mut id = GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), k, init, H)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut old = Identifier::<Ehs>::new(IdentifierSettings::default(), k, th, init, H).unwrap();
    let mut old_trace = Vec::new();
    let trace = run(&mut id, &th, &k, controller::State::default(), Input::new(1, 1.0), 1.0, |t, x, u| {
        old.update(x, u);
        old_trace.push((t, old.estimates()));
    });
    let conv = settled(&trace, |p| max_rel_err(p, &th) < 0.05);
    let old_conv = settled(&old_trace, |p| max_rel_err(p, &th) < 0.05);
    let end = trace.last().unwrap().1;
    let diff = trace
        .iter()
        .zip(&old_trace)
        .filter(|((t, _), _)| *t >= 0.1)
        .map(|((_, a), (_, b))| max_rel_err(a, b))
        .fold(0.0, f64::max);
    println!(
        "generic: all six within 5 % from {conv:?} s (hand-written {old_conv:?} s); end error {:.2e}; \
         max |generic − hand-written|/hand-written over t ≥ 0.1 s: {diff:.2e}; resets {} / {}",
        max_rel_err(&end, &th),
        id.resets(),
        old.resets()
    );
    assert!(conv.is_some_and(|t| t <= 0.1), "not within 5 % by 0.1 s: {conv:?}");
    assert!(max_rel_err(&end, &th) < 1e-4, "noise-free bias {}", max_rel_err(&end, &th));
    assert!(diff < 1e-3, "generic and hand-written estimates differ by {diff:e}");
}

/// (2) The Coulomb-edited model, data from its own plant: the generic identifier fits
/// wc·tanh(x2/0.5); the hand-written one (which binds by names and fits wc·1) cannot.
#[test]
fn coulomb_model_is_identified_from_its_plant() {
    use controller::models::ehs_coulomb as m;
    let (th, k): (m::Params, m::Known) = (bench(), bench_known());
    let init = off_by_30(&th);
    let params = ehs_param_settings();
    let mut id = GenericIdentifier::<m::EhsCoulomb>::new(AdaptiveSettings::default(), &params, k, init, H)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut old = Identifier::<m::EhsCoulomb>::new(IdentifierSettings::default(), k, th, init, H).unwrap();
    let trace = run(&mut id, &th, &k, m::State::default(), Input::new(2, 1.0), 1.0, |_, x, u| {
        old.update(x, u);
    });
    let conv = settled(&trace, |p| max_rel_err(p, &th) < 0.05);
    let end = trace.last().unwrap().1;
    println!(
        "coulomb: generic within 5 % from {conv:?} s, end error {:.2e}; hand-written end error {:.2e} (ŵc = {:.3}, truth 2)",
        max_rel_err(&end, &th),
        max_rel_err(&old.estimates(), &th),
        old.estimates().wc
    );
    assert!(conv.is_some_and(|t| t <= 0.2), "generic not within 5 % by 0.2 s: {conv:?}");
    assert!(max_rel_err(&end, &th) < 1e-3);
}

/// (3) A model with one block {w: k, c}; its φ0 = m·u carries the input, which the regressors
/// evaluate with the held u at both ends of each sample interval.
#[test]
fn second_order_identifies_k_and_c() {
    use controller::models::second_order as so;
    let th = so::Params { k: 4.0, c: 0.5 };
    let k = so::Known { m: 2.0 };
    let init = so::Params { k: 5.2, c: 0.35 };
    let params = [("k", ParamSetting::new(4.0)), ("c", ParamSetting::new(0.5))];
    let mut id = GenericIdentifier::<so::SecondOrder>::new(AdaptiveSettings::default(), &params, k, init, H)
        .unwrap_or_else(|e| panic!("{e}"));
    let trace = run(&mut id, &th, &k, so::State::default(), Input::new(3, 10.0), 2.0, |_, _, _| {});
    let conv = settled(&trace, |p| max_rel_err(p, &th) < 0.05);
    let end = trace.last().unwrap().1;
    println!("second order: within 5 % from {conv:?} s, end {end:?}, error {:.2e}", max_rel_err(&end, &th));
    assert!(conv.is_some_and(|t| t <= 1.0), "{conv:?}");
    // Measured 1.1e-3 (ĉ; c·w is small beside m·u, so the O(h²) interpolation error of the
    // x-dependent regressors weighs more than in the paper model).
    assert!(max_rel_err(&end, &th) < 5e-3);
}

/// A NaN measurement and one beyond its plausibility limit are skipped, the filters restart
/// (settling), and identification resumes, in step with the hand-written identifier (measured
/// 4.4e-15 apart; 1.4e-3 from the truth at 0.5 s, the restarts' filter transients, in both).
#[test]
fn non_finite_measurement_restarts_the_filters() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let mut id = GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), k, th, H)
        .and_then(|id| id.with_state_limits(&[("x2", 1000.0), ("x3", 200.0), ("x4", 1.0)]))
        .unwrap();
    let mut old = Identifier::<Ehs>::new(IdentifierSettings::default(), k, th, th, H).unwrap();
    let mut x = controller::State::default();
    let mut input = Input::new(4, 1.0);
    let mut u = 0.0;
    let mut seen = Vec::new();
    for i in 0..5000 {
        let t = i as f64 * H;
        let meas = match i {
            1000 => controller::State { x3: f64::NAN, ..x },
            2000 => controller::State { x3: 1e6, ..x },
            _ => x,
        };
        seen.push(id.update(&meas, u));
        assert_eq!(old.update(&meas, u), seen[i], "t = {t}");
        u = input.at(t);
        x = rk4::<Ehs>(&x, u, &th, &k);
    }
    assert_eq!(seen[1000], IdentifierStatus::Skipped(SkipReason::NonFinite));
    assert_eq!(seen[2000], IdentifierStatus::Skipped(SkipReason::OutOfRange));
    assert_eq!(seen[2001], IdentifierStatus::Settling);
    assert_eq!(seen[1001], IdentifierStatus::Settling);
    assert!(matches!(seen[4999], IdentifierStatus::Updated | IdentifierStatus::Reset));
    let (err, diff) = (max_rel_err(&id.estimates(), &th), max_rel_err(&id.estimates(), &old.estimates()));
    println!(
        "after two restarts: error {err:.2e}, {} resets, {diff:.2e} from the hand-written identifier",
        id.resets()
    );
    assert!(err < 5e-3, "{:?}", id.estimates());
    assert!(diff < 1e-6, "{diff:e}");
    assert_eq!(id.counts().1, 2);
}

fn err<M: Model>(params: &[(&str, ParamSetting)], s: AdaptiveSettings) -> AdaptiveError {
    match GenericIdentifier::<M>::new(s, params, M::Known::default(), M::Params::default(), H) {
        Ok(_) => panic!("accepted"),
        Err(e) => e,
    }
}

/// (4) Refusals: a model that is not linear in its estimates (with the generator's message), and
/// bad settings by name.
#[test]
fn refusals_name_the_reason() {
    use controller::models::ehs_wa_squared as sq;
    let e = err::<sq::EhsWaSquared>(&[], AdaptiveSettings::default());
    let msg = <sq::EhsWaSquared as Model>::REGRESSION_ERROR.unwrap();
    assert!(matches!(e, AdaptiveError::NotLinear { .. }), "{e:?}");
    assert!(e.to_string().contains(msg), "{e}");
    println!("{e}");

    use controller::models::second_order as so;
    let good = || vec![("k", ParamSetting::new(4.0)), ("c", ParamSetting::new(0.5))];
    let zero = so::Params { k: 4.0, c: 0.5 };
    let new = |p: &[(&str, ParamSetting)], s: AdaptiveSettings| {
        GenericIdentifier::<so::SecondOrder>::new(s, p, so::Known { m: 1.0 }, zero, H).err()
    };
    assert!(new(&good(), AdaptiveSettings::default()).is_none());
    let mut extra = good();
    extra.push(("d", ParamSetting::new(1.0)));
    let e = new(&extra, AdaptiveSettings::default()).unwrap();
    assert!(e.to_string().contains("`d`"), "{e}");
    let e = new(&good()[..1], AdaptiveSettings::default()).unwrap();
    assert_eq!(e, AdaptiveError::MissingParameter { name: "c" });
    let mut bad = good();
    bad[1].1.nominal = -1.0;
    let e = new(&bad, AdaptiveSettings::default()).unwrap();
    assert!(matches!(e, AdaptiveError::InvalidParameter { name: "c", .. }) && e.to_string().contains("`c`"), "{e}");
    let mut bad = good();
    bad[0].1.upper = 0.0;
    assert!(matches!(new(&bad, AdaptiveSettings::default()), Some(AdaptiveError::InvalidParameter { name: "k", .. })));
    let mut bad = good();
    bad[0].1.reset_std = 0.0;
    assert!(matches!(new(&bad, AdaptiveSettings::default()), Some(AdaptiveError::InvalidParameter { .. })));
    let limits =
        GenericIdentifier::<so::SecondOrder>::new(AdaptiveSettings::default(), &good(), so::Known { m: 1.0 }, zero, H)
            .unwrap();
    let e = limits.clone().with_state_limits(&[("x9", 1.0)]).err().unwrap();
    assert!(e.to_string().contains("`x9`"), "{e}");
    let e = limits.with_state_limits(&[("w", 0.0)]).err().unwrap();
    assert!(matches!(e, AdaptiveError::InvalidSetting { field: "state_limits", .. }), "{e:?}");
    let initial_out = GenericIdentifier::<so::SecondOrder>::new(
        AdaptiveSettings::default(),
        &good(),
        so::Known { m: 1.0 },
        so::Params { k: 100.0, c: 0.5 },
        H,
    )
    .err();
    assert!(matches!(initial_out, Some(AdaptiveError::InitialOutOfBounds { name: "k", .. })));
    for (s, field) in [
        (AdaptiveSettings { lambda: 0.0, ..Default::default() }, "lambda"),
        (AdaptiveSettings { trace_cap: 1.0, ..Default::default() }, "trace_cap"),
        (AdaptiveSettings { svf_bandwidth: 1e5, ..Default::default() }, "svf_bandwidth"),
        (AdaptiveSettings { reset_threshold: 1.0, ..Default::default() }, "reset_threshold"),
        (AdaptiveSettings { p_reset_max: 1.0, ..Default::default() }, "p_reset_max"),
    ] {
        let e = new(&good(), s).unwrap();
        assert!(matches!(e, AdaptiveError::InvalidSetting { field: f, .. } if f == field), "{e:?}");
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }
}

/// A block of two states (`c` enters both equations of tests/fixtures/coupled.model): the two
/// equations are stacked into one information matrix.
#[test]
fn a_block_of_two_states_stacks_its_equations() {
    use controller::models::coupled as cp;
    assert_eq!(<cp::Coupled as Model>::BLOCKS.len(), 1);
    assert_eq!(<cp::Coupled as Model>::BLOCKS[0].states, &["q", "w"]);
    let th = cp::Params { c: 0.5, k: 4.0 };
    let k = cp::Known { m: 2.0 };
    let init = off_by_30(&th);
    let params = [("c", ParamSetting::new(0.5)), ("k", ParamSetting::new(4.0))];
    let mut id = GenericIdentifier::<cp::Coupled>::new(AdaptiveSettings::default(), &params, k, init, H)
        .unwrap_or_else(|e| panic!("{e}"));
    let trace = run(&mut id, &th, &k, cp::State::default(), Input::new(5, 10.0), 2.0, |_, _, _| {});
    let conv = settled(&trace, |p| max_rel_err(p, &th) < 0.05);
    let end = trace.last().unwrap().1;
    println!("coupled: within 5 % from {conv:?} s, end {end:?}, error {:.2e}", max_rel_err(&end, &th));
    assert!(conv.is_some_and(|t| t <= 1.0), "{conv:?}");
    assert!(max_rel_err(&end, &th) < 5e-3);
    assert!(id.prediction_error(0, 1).is_finite() && id.prediction_error(0, 2).is_nan());
}

/// Two blocks of different sizes ({om: kt, bf}, {cur: ke}) on models/third_order.model.
#[test]
fn third_order_two_blocks() {
    use controller::models::third_order as to;
    let th = to::Params { kt: 2.0, bf: 0.8, ke: 0.5 };
    let k = to::Known { s: 0.1, lind: 0.05 };
    let init = off_by_30(&th);
    let params = [("kt", ParamSetting::new(2.0)), ("bf", ParamSetting::new(0.8)), ("ke", ParamSetting::new(0.5))];
    let mut id = GenericIdentifier::<to::ThirdOrder>::new(AdaptiveSettings::default(), &params, k, init, H)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(id.block_count(), 2);
    let trace = run(&mut id, &th, &k, to::State::default(), Input::new(6, 20.0), 2.0, |_, _, _| {});
    let conv = settled(&trace, |p| max_rel_err(p, &th) < 0.05);
    let end = trace.last().unwrap().1;
    println!("third order: within 5 % from {conv:?} s, end {end:?}, error {:.2e}", max_rel_err(&end, &th));
    assert!(conv.is_some_and(|t| t <= 1.0), "{conv:?}");
    assert!(max_rel_err(&end, &th) < 5e-3);
}

/// The paper model with the load step wc 2 → 20 at 1.5 s: one reset, in block (wa, wb, wc), at
/// the same sample as the hand-written identifier, and the same estimates throughout; the
/// reordered model (every declaration permuted) gives the same estimates by name.
#[test]
fn load_step_reset_matches_the_hand_written_identifier() {
    use controller::models::ehs_reordered as re;
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let init = off_by_30(&th);
    let mut id = GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), k, init, H).unwrap();
    let mut old = Identifier::<Ehs>::new(IdentifierSettings::default(), k, th, init, H).unwrap();
    let (kr, initr): (re::Known, re::Params) = (bench_known(), off_by_30(&bench::<controller::Params>()).by_names());
    let mut reo =
        GenericIdentifier::<re::EhsReordered>::new(paper_recursion(), &ehs_param_settings(), kr, initr, H).unwrap();
    let (mut x, mut u) = (controller::State::default(), 0.0);
    let mut input = Input::new(7, 1.0);
    let (mut diff, mut diff_reo) = (0.0f64, 0.0f64);
    let mut recovered = None;
    let th_after = controller::Params { wc: 20.0, ..th };
    for i in 0..=25_000 {
        let t = i as f64 * H;
        let (a, b) = (id.update(&x, u), old.update(&x, u));
        let xr: re::State = x.by_names();
        reo.update(&xr, u);
        assert_eq!(a, b, "t = {t}");
        let (e, eo) = (id.estimates(), old.estimates());
        let er: controller::Params = reo.estimates().by_names();
        if t >= 0.1 {
            diff = diff.max(max_rel_err(&e, &eo));
            diff_reo = diff_reo.max(max_rel_err(&er, &e));
        }
        if t >= 1.5 {
            let ok = max_rel_err(&e, &th_after) < 0.05;
            recovered = match (recovered, ok) {
                (_, false) => None,
                (None, true) => Some(t - 1.5),
                (r, true) => r,
            };
        }
        u = input.at(t);
        let mut th_now = th;
        if t >= 1.5 - 1e-12 {
            th_now.wc = 20.0;
        }
        x = rk4::<Ehs>(&x, u, &th_now, &k);
    }
    println!(
        "load step: resets {} + {} (hand-written {:?}); all six within 5 % of the new θ from +{:?} s on; \
         max rel. diff to hand-written {diff:.2e}, reordered vs plain {diff_reo:.2e}",
        id.resets_of(0),
        id.resets_of(1),
        old.resets_per_block(),
        recovered
    );
    assert_eq!([id.resets_of(0), id.resets_of(1)], old.resets_per_block());
    assert_eq!(old.resets_per_block(), [1, 0]);
    assert!(recovered.is_some_and(|t| t <= 0.1), "{recovered:?}");
    assert!(diff < 1e-6, "{diff:e}");
    assert!(diff_reo < 1e-6, "{diff_reo:e}");
}

/// Field-by-field conversion between two models' structs with the same names.
trait ByNames: Vector {
    fn by_names<T: Vector>(&self) -> T {
        T::from_fn(|i| self.by_name(T::NAMES[i]).unwrap())
    }
}
impl<V: Vector> ByNames for V {}

/// Counts the allocations of the current thread (const-initialised thread-local: no allocation of
/// its own), so the per-sample path can be checked while other tests run in parallel.
struct Counting;

std::thread_local! {
    static ALLOCATIONS: core::cell::Cell<usize> = const { core::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// `update` does not allocate: start, settling, updates, a reset, a skipped sample.
#[test]
fn update_does_not_allocate() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let mut id = GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), k, th, H).unwrap();
    let mut x = controller::State::default();
    let mut input = Input::new(8, 1.0);
    let mut u = 0.0;
    let mut statuses = [0usize; 4];
    let probe = ALLOCATIONS.with(|c| c.get());
    drop(std::hint::black_box(Box::new(1.0f64)));
    assert_eq!(ALLOCATIONS.with(|c| c.get()), probe + 1, "the counter counts");
    let before = ALLOCATIONS.with(|c| c.get());
    for i in 0..12_000 {
        let t = i as f64 * H;
        let meas = if i == 5000 { controller::State { x2: f64::INFINITY, ..x } } else { x };
        let slot = match id.update(&meas, u) {
            IdentifierStatus::Updated => 0,
            IdentifierStatus::Reset => 1,
            IdentifierStatus::Settling => 2,
            IdentifierStatus::Skipped(_) => 3,
        };
        statuses[slot] += 1;
        u = input.at(t);
        let mut th_now = th;
        if t >= 0.8 {
            th_now.wc = 20.0;
        }
        x = rk4::<Ehs>(&x, u, &th_now, &k);
    }
    let allocations = ALLOCATIONS.with(|c| c.get()) - before;
    println!("statuses (updated, reset, settling, skipped) = {statuses:?}; allocations {allocations}");
    assert!(statuses[1] >= 1 && statuses[3] == 1, "{statuses:?}");
    assert_eq!(allocations, 0);
}

/// With bench sensor noise (law.md: 0.05 rad/s, 0.05 bar, 2.65e-5 cm²) over 3 s the generic and
/// the hand-written identifier see the same data and make the same reset decisions.
#[test]
fn noisy_data_same_as_the_hand_written_identifier() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let init = off_by_30(&th);
    let mut id = GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), k, init, H).unwrap();
    let mut old = Identifier::<Ehs>::new(IdentifierSettings::default(), k, th, init, H).unwrap();
    let mut rng = StdRng::seed_from_u64(9);
    let (mut x, mut u) = (controller::State::default(), 0.0);
    let mut input = Input::new(9, 1.0);
    let mut diff = 0.0f64;
    let mut worst = 0.0f64;
    for i in 0..=30_000 {
        let t = i as f64 * H;
        let meas = controller::State {
            x1: x.x1,
            x2: x.x2 + 0.05 * gauss(&mut rng),
            x3: x.x3 + 0.05 * gauss(&mut rng),
            x4: x.x4 + 2.65e-5 * gauss(&mut rng),
        };
        id.update(&meas, u);
        old.update(&meas, u);
        if t >= 0.5 {
            diff = diff.max(max_rel_err(&id.estimates(), &old.estimates()));
            worst = worst.max(max_rel_err(&id.estimates(), &th));
        }
        u = input.at(t);
        x = rk4::<Ehs>(&x, u, &th, &k);
    }
    println!(
        "noisy: resets {} + {} (hand-written {:?}); max rel. diff to hand-written over t ≥ 0.5 s {diff:.2e}; \
         worst error vs truth {worst:.2e}",
        id.resets_of(0),
        id.resets_of(1),
        old.resets_per_block()
    );
    assert_eq!([id.resets_of(0), id.resets_of(1)], old.resets_per_block());
    assert!(diff < 1e-6, "{diff:e}");
    assert!(worst < 0.05, "{worst:e}");
}

/// A rest point of the paper bench: x2 = 0, x3 = wc/wa holds the load, x4 = pb·x3/(pa·g) holds
/// x3, u = ra·x4/rb holds x4.
fn rest_point(th: &controller::Params, k: &controller::Known) -> (controller::State, f64) {
    let x3 = th.wc / th.wa;
    let x4 = th.pb * x3 / (th.pa * k.Ps.sqrt());
    (controller::State { x1: 0.0, x2: 0.0, x3, x4 }, k.ra * x4 / k.rb)
}

/// At rest with the bench's sensor noise (σ = 0.05 rad/s, 0.05 bar, 2.65e-5 cm²) and exact
/// initial estimates: with the gate, 10 s of noise leave every estimate exactly where it was;
/// without it (the paper's recursion) the noise in x4, 100× the opening at rest, drags p̂a to
/// its bound (errors in the variables).
#[test]
fn the_gate_holds_a_block_still_on_noise_alone() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let (x, u) = rest_point(&th, &k);
    let sigma = [0.0, 0.05, 0.05, 2.65e-5];
    let mut end = Vec::new();
    for settings in [AdaptiveSettings::default(), paper_recursion()] {
        let mut id = GenericIdentifier::<Ehs>::new(settings, &ehs_param_settings(), k, th, H).unwrap();
        let mut rng = StdRng::seed_from_u64(7);
        let mut xs = x;
        for _ in 0..100_000 {
            let meas = controller::State::from_fn(|i| xs.get(i) + sigma[i] * gauss(&mut rng));
            id.update(&meas, u);
            xs = rk4::<Ehs>(&xs, u, &th, &k);
        }
        let gated = (id.gated_samples_of(0), id.gated_samples_of(1));
        println!("{settings:?}\n  estimates {:?}, gated samples {gated:?}", id.estimates());
        end.push((max_rel_err(&id.estimates(), &th), gated));
    }
    let ((with, gated), (without, _)) = (end[0], end[1]);
    assert_eq!(with, 0.0, "with the gate an estimate moved");
    assert!(gated.0 > 99_000 && gated.1 > 99_000, "gate closed on {gated:?} of 100 000 samples");
    assert!(without > 0.5, "without the gate the estimates should drift; moved {without}");
}

/// What the gate holds back while it decides is not lost: with forgetting off and the held data
/// not decaying (a long gate time constant), so that holding Q still changes nothing else, the
/// identifier with the gate opens within a few ms of excited, noise-free data, commits the held
/// samples as one least-squares step, and from then on agrees with the same recursion without
/// the gate (the reference: recursive and batch least squares are the same estimate).
#[test]
fn the_gate_commits_what_it_held_as_least_squares() {
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let init = off_by_30(&th);
    let no_forgetting = |s: AdaptiveSettings| AdaptiveSettings {
        alpha_max: 0.0,
        reset_enabled: false,
        excitation_time_constant: 1e3,
        ..s
    };
    let mut gated =
        GenericIdentifier::<Ehs>::new(no_forgetting(AdaptiveSettings::default()), &ehs_param_settings(), k, init, H)
            .unwrap();
    let mut plain =
        GenericIdentifier::<Ehs>::new(no_forgetting(paper_recursion()), &ehs_param_settings(), k, init, H).unwrap();
    let trace = run(&mut gated, &th, &k, controller::State::default(), Input::new(3, 1.0), 0.2, |_, x, u| {
        plain.update(x, u);
    });
    let opened = trace.iter().position(|(_, p)| max_rel_err(p, &init) > 0.0).map(|i| trace[i].0);
    let diff = max_rel_err(&gated.estimates(), &plain.estimates());
    println!(
        "gate opened at {opened:?} s; closed on {} + {} samples; |gated − plain| {diff:.2e}",
        gated.gated_samples_of(0),
        gated.gated_samples_of(1)
    );
    assert!(opened.is_some_and(|t| t < 0.03), "the gate should open within 10 ms of settling: {opened:?}");
    assert!(diff < 1e-7, "after the commit the two should agree: {diff:e}"); // measured 2.2e-9
}

/// The controller evaluates the regressor signals beside the law when the identifier's known
/// constants are the law's (the compiler then shares their terms), and lets the identifier
/// evaluate them with its own otherwise. Either way the estimates and the law are those of a
/// stand-alone identifier fed the same samples, to the bit, through a load step (resets).
#[test]
fn the_controller_feeds_its_identifier_as_the_identifier_feeds_itself() {
    use controller::LawValues;
    use controller::law::evaluate;
    use controller::step::{Controller, Estimator};
    let (th, k): (controller::Params, controller::Known) = (bench(), bench_known());
    let g = controller::Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 };
    let init = off_by_30(&th);
    // The identifier's constants: the law's, or Ps off by 1 % (not shared).
    for ps_factor in [1.0, 1.01] {
        let ki = controller::Known { Ps: k.Ps * ps_factor, ..k };
        let make = || GenericIdentifier::<Ehs>::new(paper_recursion(), &ehs_param_settings(), ki, init, H).unwrap();
        let mut alone = make();
        let mut ctrl = Controller::<Ehs>::new(Estimator::Generic(Box::new(make())), k, g, -10.0, 10.0).unwrap();
        let (mut x, mut u_prev) = (controller::State::default(), 0.0);
        let mut statuses = 0;
        for i in 0..=12_000 {
            let t = i as f64 * H;
            let w = 2.0 * std::f64::consts::PI * 2.0;
            let r = controller::Reference {
                r0: (w * t).sin(),
                r1: w * (w * t).cos(),
                r2: -w * w * (w * t).sin(),
                r3: -w * w * w * (w * t).cos(),
                r4: w * w * w * w * (w * t).sin(),
            };
            let out = ctrl.step(&x, &r);
            let status = alone.update(&x, u_prev);
            assert_eq!(out.identifier, Some(status), "t = {t}");
            statuses += usize::from(status == IdentifierStatus::Reset);
            let est = alone.estimates();
            for j in 0..6 {
                assert_eq!(out.estimates.get(j).to_bits(), est.get(j).to_bits(), "t = {t}, estimate {j}");
            }
            let law = evaluate::<Ehs>(&x, &est, &k, &g, &r);
            assert_eq!(out.law.out.u().to_bits(), law.out.u().to_bits(), "t = {t}");
            u_prev = out.u;
            let th_now = if t < 0.6 { th } else { controller::Params { wc: 20.0, ..th } };
            x = rk4::<Ehs>(&x, out.u, &th_now, &k);
        }
        assert!(statuses > 0, "the load step resets a block (Ps factor {ps_factor})");
    }
}
