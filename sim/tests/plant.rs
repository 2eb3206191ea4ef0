//! Plant: RK4 order, time-varying truth, load step timing, sensors.

use approx::assert_relative_eq;
// The frozen published model (not the editable `models/ehs.model`): these tests use its numbers.
use controller::models::published::{EhsPublished as Ehs, Gains, Known, Params, Reference, State};

/// Any positive gains: at e = 0 the state on the reference does not depend on them.
const GAINS: Gains = Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 };
use sim::plant::{NoiseConfig, Plant, PlantConfig, PlantError, Schedule, TIME_EPS, state_on_reference};

/// law.md eq. (10), written here independently of the generated plant function.
fn eq10(x: &State, p: &Params, k: &Known, u: f64) -> State {
    let sigm = (k.a * x.x4 / 2.0).tanh();
    let g = (k.Ps - x.x3 * sigm).sqrt();
    State {
        x1: x.x2,
        x2: p.wa * x.x3 - p.wb * x.x2 - p.wc,
        x3: p.pa * x.x4 * g - p.pb * x.x3 - p.pc * x.x2,
        x4: -k.ra * x.x4 + k.rb * u,
    }
}

fn bench_params() -> (Params, Known) {
    (
        Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 4.6315e5, pb: 14.0, pc: 420.0 },
        Known { ra: 50.0, rb: 1.325, Ps: 70.0, a: 1e4 },
    )
}

/// A linear right-hand side with a closed-form solution:
/// x1'' = −wa·x1 (x2 = x1'), x3' = −pb·x3 + u, x4' = −ra·x4 + rb·u.
fn linear(x: &State, p: &Params, k: &Known, u: f64) -> State {
    State { x1: x.x2, x2: -p.wa * x.x1, x3: -p.pb * x.x3 + u, x4: -k.ra * x.x4 + k.rb * u }
}

fn linear_exact(p: &Params, k: &Known, u: f64, t: f64) -> State {
    let w = p.wa.sqrt();
    State {
        x1: (w * t).cos(),
        x2: -w * (w * t).sin(),
        x3: u / p.pb * (1.0 - (-p.pb * t).exp()),
        x4: k.rb * u / k.ra * (1.0 - (-k.ra * t).exp()),
    }
}

fn error_at(h: f64) -> f64 {
    let (mut p, mut k) = bench_params();
    p.wa = 30.0;
    p.pb = 14.0;
    k.ra = 50.0;
    let cfg = PlantConfig::<Ehs>::constant(p, k);
    let x0 = State { x1: 1.0, ..State::default() };
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, linear).expect("config");
    let n = (1.0 / h).round() as usize;
    for _ in 0..n {
        plant.step(0.7, h).expect("step");
    }
    let ex = linear_exact(&p, &k, 0.7, plant.time());
    let x = plant.state();
    [(x.x1 - ex.x1), (x.x2 - ex.x2), (x.x3 - ex.x3), (x.x4 - ex.x4)].iter().map(|e| e.abs()).fold(0.0, f64::max)
}

#[test]
fn rk4_is_fourth_order() {
    let e1 = error_at(0.01);
    let e2 = error_at(0.005);
    let e3 = error_at(0.0025);
    let (r1, r2) = (e1 / e2, e2 / e3);
    assert!(e1 > 1e-12, "error too small to measure the order: {e1}");
    assert!((13.0..19.0).contains(&r1), "halving h should divide the error by 16: {r1} ({e1} → {e2})");
    assert!((13.0..19.0).contains(&r2), "halving h should divide the error by 16: {r2} ({e2} → {e3})");
}

#[test]
fn equilibrium_of_eq10_holds() {
    // x3 = wc/wa holds the motor still against the load with the valve closed (x4 = 0, u = 0)
    // only if pb·x3 = 0; use the balance with pb = 0 to check the rhs wiring.
    let (mut p, k) = bench_params();
    p.pb = 0.0;
    let x0 = State { x1: 0.3, x2: 0.0, x3: p.wc / p.wa, x4: 0.0 };
    let mut plant = Plant::<Ehs, _>::new(&PlantConfig::<Ehs>::constant(p, k), x0, eq10).expect("config");
    for _ in 0..1000 {
        plant.step(0.0, 1e-4).expect("step");
    }
    let x = plant.state();
    assert_relative_eq!(x.x1, 0.3, epsilon = 1e-12);
    assert_relative_eq!(x.x2, 0.0, epsilon = 1e-12);
    assert_relative_eq!(x.x3, p.wc / p.wa, epsilon = 1e-12);
}

#[test]
fn eq10_open_loop_moves_and_stays_finite() {
    let (p, k) = bench_params();
    let mut plant = Plant::<Ehs, _>::new(&PlantConfig::<Ehs>::constant(p, k), State::default(), eq10).expect("config");
    for _ in 0..10_000 {
        plant.step(0.2, 1e-4).expect("step");
    }
    let x = plant.state();
    assert!(x.x2 > 0.0 && x.x3.abs() < 70.0, "{x:?}");
    assert_relative_eq!(plant.time(), 1.0, epsilon = 1e-12);
}

/// rhs whose only motion is x2' = −wc: x2 integrates the load exactly.
fn load_only(_x: &State, p: &Params, _k: &Known, _u: f64) -> State {
    State { x1: 0.0, x2: -p.wc, x3: 0.0, x4: 0.0 }
}

#[test]
fn load_step_takes_effect_at_the_right_sample() {
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.scale("wc", Schedule::Steps(vec![(12.24, 10.0)])).unwrap();
    let h = 1e-4;
    let mut plant = Plant::<Ehs, _>::new(&cfg, State::default(), load_only).expect("config");
    let n_step = 122_400u64; // 12.24 s / 1e-4 s
    let mut prev = plant.state().x2;
    let mut incs = Vec::new();
    for n in 0..n_step + 3 {
        if n + 2 >= n_step {
            // at the sample where the step acts the truth already shows it
            let wc = plant.truth(plant.time()).wc;
            assert_eq!(wc, if n >= n_step { 20.0 } else { 2.0 }, "truth at sample {n}, t = {}", plant.time());
        }
        plant.step(0.0, h).expect("step");
        let x2 = plant.state().x2;
        incs.push(x2 - prev);
        prev = x2;
    }
    assert_eq!(plant.steps(), n_step + 3);
    for (n, inc) in incs.iter().enumerate().skip((n_step - 3) as usize) {
        let expect = if n as u64 >= n_step { -20.0 * h } else { -2.0 * h };
        assert_relative_eq!(*inc, expect, max_relative = 1e-6);
    }
    // the step from 12.2399 to 12.24 s sees only the old load, the one from 12.24 s only the new
    assert_relative_eq!(plant.state().x2, -2.0 * 12.24 - 20.0 * 3.0 * h, max_relative = 1e-9);
}

#[test]
fn time_accumulates_without_drift() {
    let (p, k) = bench_params();
    let mut plant =
        Plant::<Ehs, _>::new(&PlantConfig::<Ehs>::constant(p, k), State::default(), load_only).expect("config");
    for _ in 0..200_000 {
        plant.step(0.0, 1e-4).expect("step");
    }
    assert!((plant.time() - 20.0).abs() < 1e-12, "t = {:.17}", plant.time());
}

#[test]
fn truth_follows_schedules_and_friction_coupling() {
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    let load = Schedule::Steps(vec![(1.0, 10.0)]);
    let beta = Schedule::Linear(vec![(0.0, 1.0), (10.0, 0.5)]);
    cfg.scale("wc", load.clone()).unwrap();
    cfg.scale("wb", load.affine(0.05)).unwrap();
    for n in ["pa", "pb", "pc"] {
        cfg.scale(n, beta.clone()).unwrap();
    }
    cfg.scale("Ps", Schedule::Linear(vec![(2.0, 1.0), (3.0, 0.8)])).unwrap();
    let t0 = cfg.truth_at(0.5);
    assert_relative_eq!(t0.wc, 2.0);
    assert_relative_eq!(t0.wb, 2.0);
    assert_relative_eq!(t0.pa, p.pa * 0.975, max_relative = 1e-12);
    let t1 = cfg.truth_at(5.0);
    assert_relative_eq!(t1.wc, 20.0);
    assert_relative_eq!(t1.wb, 2.0 * (1.0 + 0.05 * 9.0), max_relative = 1e-12);
    assert_relative_eq!(t1.wa, 30.0);
    assert_relative_eq!(t1.pa, p.pa * 0.75, max_relative = 1e-12);
    assert_relative_eq!(t1.pb, 14.0 * 0.75, max_relative = 1e-12);
    assert_relative_eq!(t1.pc, 420.0 * 0.75, max_relative = 1e-12);
    assert_relative_eq!(cfg.known_at(2.5).Ps, 70.0 * 0.9, max_relative = 1e-12);
    assert_relative_eq!(cfg.known_at(9.0).Ps, 56.0, max_relative = 1e-12);
    assert_eq!(cfg.known_at(9.0).ra, 50.0);
    assert_eq!(beta.min(), 0.5);
    assert_eq!(load.max(), 10.0);
}

#[test]
fn plant_uses_its_own_supply_pressure() {
    // rhs that reports Ps through x3'
    let rhs = |_x: &State, _p: &Params, k: &Known, _u: f64| State { x3: k.Ps, ..State::default() };
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.scale("Ps", Schedule::Steps(vec![(0.0, 0.8)])).unwrap();
    let mut plant = Plant::<Ehs, _>::new(&cfg, State::default(), rhs).expect("config");
    plant.step(0.0, 0.01).expect("step");
    assert_relative_eq!(plant.state().x3, 56.0 * 0.01, max_relative = 1e-12);
    assert_relative_eq!(plant.known().Ps, 56.0);
}

#[test]
fn schedule_values() {
    let s = Schedule::Steps(vec![(1.0, 2.0), (2.0, 3.0)]);
    assert_eq!(s.value(0.999), 1.0);
    assert_eq!(s.value(1.0), 2.0);
    assert_eq!(s.value(2.5), 3.0);
    let l = Schedule::Linear(vec![(1.0, 2.0), (3.0, 4.0)]);
    assert_eq!(l.value(0.0), 2.0);
    assert_eq!(l.value(2.0), 3.0);
    assert_eq!(l.value(9.0), 4.0);
    assert_eq!(Schedule::Linear(vec![]).value(3.0), 1.0);
    assert!(Schedule::Steps(vec![(2.0, 1.0), (1.0, 1.0)]).validate().is_err());
    assert!(Schedule::Steps(vec![(1.0, -1.0)]).validate().is_err());
    const { assert!(TIME_EPS < 1e-6) };
}

fn noisy_config(seed: u64) -> PlantConfig<Ehs> {
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.noise = NoiseConfig { sigma: vec![1e-4, 0.05, 0.05, 2.65e-5], quantum: vec![0.0; 4], seed };
    cfg
}

#[test]
fn noise_statistics() {
    let cfg = noisy_config(42);
    let x0 = State { x1: 1.0, x2: -2.0, x3: 10.0, x4: 0.01 };
    let zero = |_x: &State, _p: &Params, _k: &Known, _u: f64| State::default();
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, zero).expect("config");
    let n = 40_000;
    let mut sum = [0.0; 4];
    let mut sq = [0.0; 4];
    let mut cross = 0.0;
    for _ in 0..n {
        let y = plant.measure().to_array();
        let x = x0.to_array();
        for i in 0..4 {
            let d = y[i] - x[i];
            sum[i] += d;
            sq[i] += d * d;
        }
        cross += (y[1] - x[1]) * (y[2] - x[2]);
    }
    let nf = n as f64;
    for i in 0..4 {
        let s = cfg.noise.sigma[i];
        let mean = sum[i] / nf;
        let sd = (sq[i] / nf - mean * mean).sqrt();
        assert!(mean.abs() < 4.0 * s / nf.sqrt(), "channel {i}: mean {mean} vs σ {s}");
        assert!((sd / s - 1.0).abs() < 0.03, "channel {i}: sd {sd} vs σ {s}");
    }
    let corr = cross / nf / (0.05 * 0.05);
    assert!(corr.abs() < 0.03, "channels should be independent: correlation {corr}");
    // measuring does not disturb the true state
    assert_eq!(plant.state(), x0);
}

#[test]
fn quantisation() {
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.noise.quantum = vec![0.0, 0.0, 0.1, 0.0];
    let zero = |_x: &State, _p: &Params, _k: &Known, _u: f64| State::default();
    let x0 = State { x1: 0.123456, x2: 0.0, x3: 12.345, x4: 0.0 };
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, zero).expect("config");
    let y = plant.measure();
    assert_eq!(y.x1, 0.123456);
    assert_relative_eq!(y.x3, 12.3, epsilon = 1e-12);
}

#[test]
fn noise_is_deterministic_by_seed() {
    let zero = |_x: &State, _p: &Params, _k: &Known, _u: f64| State::default();
    let mut a = Plant::<Ehs, _>::new(&noisy_config(7), State::default(), zero).expect("config");
    let mut b = Plant::<Ehs, _>::new(&noisy_config(7), State::default(), zero).expect("config");
    let mut c = Plant::<Ehs, _>::new(&noisy_config(8), State::default(), zero).expect("config");
    let (va, vb, vc): (Vec<State>, Vec<State>, Vec<State>) = (0..100)
        .map(|_| (a.measure(), b.measure(), c.measure()))
        .fold((vec![], vec![], vec![]), |mut acc, (x, y, z)| {
            acc.0.push(x);
            acc.1.push(y);
            acc.2.push(z);
            acc
        });
    assert_eq!(va, vb);
    assert_ne!(va, vc);
}

#[test]
fn errors_are_reported() {
    let (p, k) = bench_params();
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.noise.sigma = vec![0.0, -1.0];
    assert!(matches!(Plant::<Ehs, _>::new(&cfg, State::default(), eq10), Err(PlantError::Config(_))));
    let cfg = PlantConfig::<Ehs>::constant(p, k);
    let mut plant = Plant::<Ehs, _>::new(&cfg, State::default(), eq10).expect("config");
    assert!(matches!(plant.step(0.0, 0.0), Err(PlantError::BadStep { .. })));
    assert!(matches!(plant.step(f64::NAN, 1e-4), Err(PlantError::BadInput { .. })));
    // x3 beyond Ps with the valve open makes g imaginary
    let x0 = State { x1: 0.0, x2: 0.0, x3: 200.0, x4: 0.1 };
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
    let e = plant.step(0.0, 1e-4).unwrap_err();
    assert!(matches!(e, PlantError::NonFinite { .. }), "{e}");
    assert_eq!(plant.state(), x0);
    assert!(e.to_string().contains("non-finite"));
}

#[test]
fn state_on_reference_follows_the_reference() {
    let (p, k) = bench_params();
    let w = 4.0 * std::f64::consts::PI;
    let a = 2.0 * std::f64::consts::PI;
    for &t in &[0.0, 0.05, 0.13] {
        let (s, c) = (w * t).sin_cos();
        let r =
            Reference { r0: a * s, r1: a * w * c, r2: -a * w * w * s, r3: -a * w * w * w * c, r4: a * w.powi(4) * s };
        let x = state_on_reference::<Ehs>(&r, &p, &k, &GAINS).expect("reachable");
        let f = eq10(&x, &p, &k, 0.0);
        assert_relative_eq!(x.x1, r.r0);
        assert_relative_eq!(f.x1, r.r1, max_relative = 1e-12);
        assert_relative_eq!(f.x2, r.r2, epsilon = 1e-9 * a * w * w);
        // x3' equals d/dt of x3 = (r2 + wb·r1 + wc)/wa
        let x3dot = (r.r3 + p.wb * r.r2) / p.wa;
        assert_relative_eq!(f.x3, x3dot, epsilon = 1e-9 * p.pc * a * w);
    }
    // at rest: hold the load
    let x = state_on_reference::<Ehs>(&Reference::default(), &p, &k, &GAINS).expect("reachable");
    assert_relative_eq!(x.x3, p.wc / p.wa, max_relative = 1e-12);
    assert_eq!(x.x2, 0.0);
    // unreachable: needs P_L beyond Ps
    let r = Reference { r2: 1e5, ..Reference::default() };
    assert!(state_on_reference::<Ehs>(&r, &p, &k, &GAINS).is_err());
}

#[test]
fn stiff_steps_near_supply_pressure_are_split() {
    // valve wide open, motor blocked: P_L settles a fraction of a millibar below Ps, where
    // ∂ẋ3/∂x3 ≈ −pa·x4/(2g) makes RK4 at 0.1 ms unstable
    let (mut p, k) = bench_params();
    p.wa = 0.0; // the motor does not move: x2 = 0
    p.wc = 0.0;
    let x0 = State { x1: 0.0, x2: 0.0, x3: 60.0, x4: 0.265 };
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.max_halvings = 0;
    let mut bare = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
    let failed = (0..2000).any(|_| bare.step(10.0, 1e-4).is_err());
    assert!(failed, "without splitting the stiff step should fail");
    cfg.max_halvings = 16;
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
    for _ in 0..2000 {
        plant.step(10.0, 1e-4).expect("split steps succeed");
    }
    let x = plant.state();
    assert!(plant.split_steps() > 0);
    assert!(plant.substeps() > plant.split_steps());
    assert!(x.x3 < 70.0 && x.x3 > 69.9, "P_L = {}", x.x3);
}

#[test]
fn pressure_limit_keeps_an_overrunning_motor_finite() {
    // the motor spins at 100 rad/s while the valve opens the other way: −pc·x2 pumps P_L below −Ps
    let (mut p, k) = bench_params();
    p.wa = 0.0; // keep the speed up (inertia overrunning)
    p.wb = 0.0;
    p.wc = 0.0;
    let x0 = State { x1: 0.0, x2: 100.0, x3: -60.0, x4: -0.01 };
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    let mut bare = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
    let err = (0..1000).find_map(|_| bare.step(-10.0, 1e-4).err());
    assert!(matches!(err, Some(PlantError::NonFinite { .. })), "{err:?}");
    cfg.limit("x3", "Ps").unwrap();
    let mut plant = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
    for _ in 0..1000 {
        plant.step(-10.0, 1e-4).expect("limited plant stays finite");
        assert!(plant.state().x3 >= -70.0);
    }
    assert!(plant.limited_steps() > 0);
    assert_relative_eq!(plant.state().x3, -70.0);
}

#[test]
fn two_limits_on_one_state_hold_the_smaller_bound_whatever_their_order() {
    // As above, with x3 limited by ra = 50 and by Ps = 70 and starting beyond both: |x3| ≤ both,
    // so the motor's pressure is held at −50 from the first stage on (a clamp per limit in turn,
    // each reading the unclamped state, held −70 when the smaller came first).
    let (mut p, k) = bench_params();
    p.wa = 0.0;
    p.wb = 0.0;
    p.wc = 0.0;
    let x0 = State { x1: 0.0, x2: 100.0, x3: -80.0, x4: -0.01 };
    for order in [["ra", "Ps"], ["Ps", "ra"]] {
        let mut cfg = PlantConfig::<Ehs>::constant(p, k);
        for bound in order {
            cfg.limit("x3", bound).unwrap();
        }
        let mut plant = Plant::<Ehs, _>::new(&cfg, x0, eq10).expect("config");
        for _ in 0..1000 {
            plant.step(-10.0, 1e-4).expect("limited plant stays finite");
            assert!(plant.state().x3 >= -50.0, "{order:?}: x3 = {}", plant.state().x3);
        }
        assert!(plant.limited_steps() > 0, "{order:?}");
        assert_eq!(plant.state().x3, -50.0, "{order:?}");
    }
}

#[test]
fn a_state_limit_whose_bound_can_reach_zero_is_refused() {
    // |x3| ≤ Ps with a non-positive nominal Ps (or Ps scheduled down to 0, which the schedule's
    // own check refuses) has no meaning: refused at construction, naming the state and the
    // bound, instead of clamping to a bound that is not one.
    let (p, k) = bench_params();
    let x0 = State { x1: 0.0, x2: 0.0, x3: 10.0, x4: 0.0 };
    let mut cfg = PlantConfig::<Ehs>::constant(p, k);
    cfg.limit("x3", "Ps").unwrap();
    assert!(Plant::<Ehs, _>::new(&cfg, x0, eq10).is_ok());
    let mut dropping = cfg.clone();
    dropping.scale("Ps", Schedule::Linear(vec![(0.0, 1.0), (2.0, 0.0)])).unwrap();
    let err = Plant::<Ehs, _>::new(&dropping, x0, eq10).err().expect("refused");
    let msg = err.to_string();
    assert!(msg.contains("Ps") && msg.contains("factor 0 must be > 0"), "{msg}");
    let mut negative = cfg.clone();
    negative.known.Ps = -70.0;
    let msg = Plant::<Ehs, _>::new(&negative, x0, eq10).err().expect("refused").to_string();
    assert!(msg.contains("Ps = -70 must be > 0"), "{msg}");
}
