//! Tests of the hand-written reference law `controller::reference::law` against the design of
//! `shared/design/law.md`, by properties that do not depend on how the law is written:
//!
//! 1. The A-matrix identity: with the plant's parameters equal to the estimates and u held at the
//!    law's value, ė (central differences along the plant flow, RK4, one Richardson step; the
//!    reference advanced by its exact function of time) equals A(x)·e. Per row i,
//!    |ė_i − (A e)_i| ≤ tol · Σ_j |A_ij e_j| (the magnitudes of that row's terms), tol = 1e-6
//!    (differencing reaches ≤ 2e-7 on these points); 1e-5 for the paper's gains at a = 1e4,
//!    whose |u| up to 1e7 V at random points makes x4 sweep the sigmoid in picoseconds (there
//!    the few points with a flow time scale under 1 ns are not differenced, at most 5 %).
//! 2. D = rb·(1 − ∂α3/∂x4), ∂α3/∂x4 by differences of the law's α3 in x4 (step 1e-3/a,
//!    Richardson): |D_fd − D| ≤ 1e-7 · rb·(1 + |∂α3/∂x4|).
//! 3. The Lyapunov consequence V' = −Σ e_i², V = Σ e_i²/(2ρ_i) differenced along the flow:
//!    |V'_fd + Σ e_i²| ≤ tol · Σ_i |e_i|·Σ_j |A_ij e_j|/ρ_i, tol = 1e-6 (1e-5, paper's gains).
//! 4. Agreement with a second hand implementation written directly from law.md's recursive
//!    definitions in x coordinates (chain rule, no paper coefficients): relative 1e-11.
//! 5. `sigm` and its slope against tanh and (a/2)/cosh² (1e-14 / 1e-13 relative), including
//!    a·z/2 = 20 where tanh has rounded to 1.
//! 6. Sensitivity: the identity test rejects a u off by one part in 10⁵ at ≥ 90 % of points;
//!    bad input gives non-finite output without panicking; D < 0 is reported, not hidden.
//!
//! Points: x1 ±7 rad, x2 ±80 rad/s, x3 ±40 bar, x4 ±0.2 cm² for half of them and ±5/a for the
//! other half (sigm not saturated, ∂α3/∂x4 ≠ 0); reference 2π·sin(4πt), t ∈ [0, 1). law.md's
//! bench (pa = 2βCd/(V√ρ) ≈ 4.63e5 from β, Cd, V, ρ), a = 1e4 and 200, gains
//! (50, 150, 2000, 1.5e-4) and the paper's (50, 150, 40, 0.001), estimates nominal or ±30 %.

use controller::reference::{law, sigm};
// The published model's own types, which the reference is written for.
use controller::models::published::{Gains, Known, LawOutput, Params, Reference, State};
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::f64::consts::PI;

const TOL_A: f64 = 1e-6;
const TOL_A_PAPER: f64 = 1e-5;
/// Shortest flow time scale (s) at which the identity is checked by differences.
const T_MIN: f64 = 1e-9;
const TOL_D: f64 = 1e-7;
const TOL_V: f64 = 1e-6;
const TOL_V_PAPER: f64 = 1e-5;
const TOL_DIRECT: f64 = 1e-11;
const N_POINTS: usize = 2000;

/// law.md bench: pa = 2βCd/(V√ρ) with β = 7000 bar, Cd = 0.61, V = 20 cm³, ρ = 8.5e-7 daN·s²/cm⁴.
fn bench_params() -> Params {
    let (beta, cd, v, rho) = (7000.0, 0.61, 20.0, 8.5e-7);
    Params { wa: 30.0, wb: 2.0, wc: 2.0, pa: 2.0 * beta * cd / (v * f64::sqrt(rho)), pb: 14.0, pc: 420.0 }
}
fn known(a: f64) -> Known {
    Known { ra: 50.0, rb: 1.325, Ps: 70.0, a }
}
const GAINS: Gains = Gains { rho1: 50.0, rho2: 150.0, rho3: 2000.0, rho4: 1.5e-4 };
const PAPER_GAINS: Gains = Gains { rho1: 50.0, rho2: 150.0, rho3: 40.0, rho4: 0.001 };

/// x1d = 2π·sin(4πt) and its exact derivatives.
fn reference(t: f64) -> Reference {
    let (amp, w) = (2.0 * PI, 4.0 * PI);
    let (s, c) = (w * t).sin_cos();
    Reference { r0: amp * s, r1: amp * w * c, r2: -amp * w * w * s, r3: -amp * w.powi(3) * c, r4: amp * w.powi(4) * s }
}

fn g_of(k: &Known, x3: f64, x4: f64) -> f64 {
    (k.Ps - x3 * (0.5 * k.a * x4).tanh()).sqrt()
}

/// Plant eq. (10) of law.md.
fn rhs(x: [f64; 4], th: &Params, k: &Known, u: f64) -> [f64; 4] {
    [
        x[1],
        th.wa * x[2] - th.wb * x[1] - th.wc,
        th.pa * x[3] * g_of(k, x[2], x[3]) - th.pb * x[2] - th.pc * x[1],
        -k.ra * x[3] + k.rb * u,
    ]
}

/// RK4 along the plant flow with u held, over dt (either sign) in n steps.
fn flow(x: [f64; 4], th: &Params, k: &Known, u: f64, dt: f64, n: usize) -> [f64; 4] {
    let h = dt / n as f64;
    let add = |a: [f64; 4], b: [f64; 4], s: f64| [0, 1, 2, 3].map(|i| a[i] + s * b[i]);
    let mut x = x;
    for _ in 0..n {
        let k1 = rhs(x, th, k, u);
        let k2 = rhs(add(x, k1, h / 2.0), th, k, u);
        let k3 = rhs(add(x, k2, h / 2.0), th, k, u);
        let k4 = rhs(add(x, k3, h), th, k, u);
        for i in 0..4 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

#[derive(Clone, Copy, Debug)]
struct Case {
    x: [f64; 4],
    t: f64,
    th: Params,
    k: Known,
    g: Gains,
}

impl Case {
    fn eval(&self) -> LawOutput {
        law(&State::from_array(self.x), &self.th, &self.k, &self.g, &reference(self.t))
    }
    /// The A(x)·e terms, row by row (law.md eq. 29b with C_d dropped), g from the test's own g.
    fn a_terms(&self, e: [f64; 4]) -> [[f64; 4]; 4] {
        let (th, g) = (&self.th, &self.g);
        let pg = th.pa * g_of(&self.k, self.x[2], self.x[3]);
        [
            [-g.rho1 * e[0], e[1], 0.0, 0.0],
            [-g.rho2 / g.rho1 * e[0], -g.rho2 * e[1], th.wa * e[2], 0.0],
            [0.0, -g.rho3 / g.rho2 * th.wa * e[1], -g.rho3 * e[2], pg * e[3]],
            [0.0, 0.0, -g.rho4 / g.rho3 * pg * e[2], -g.rho4 * e[3]],
        ]
    }
    /// Time scale of the flow at this point: the time x4 needs to move by its own size or by
    /// the sigmoid's width 1/a, the time g² needs to change by itself through ẋ3, and ~1e-4 s
    /// for the hydraulic modes.
    fn time_scale(&self, u: f64) -> f64 {
        let xd = rhs(self.x, &self.th, &self.k, u);
        let g2 = g_of(&self.k, self.x[2], self.x[3]).powi(2);
        let t4 = (self.x[3].abs() + 1.0 / self.k.a) / xd[3].abs();
        let t3 = g2 / xd[2].abs();
        (1e-4f64).min(t4).min(t3)
    }
    /// Any function of (x, t) differentiated along the flow with u held: central differences,
    /// one Richardson step (error O(h⁴)).
    fn flow_derivative<const N: usize>(&self, u: f64, h: f64, f: &impl Fn(&Case) -> [f64; N]) -> [f64; N] {
        let at = |dt: f64| f(&Case { x: flow(self.x, &self.th, &self.k, u, dt, 4), t: self.t + dt, ..*self });
        let central = |h: f64| {
            let (p, m) = (at(h), at(-h));
            std::array::from_fn::<f64, N, _>(|i| (p[i] - m[i]) / (2.0 * h))
        };
        let (d1, d2) = (central(h), central(h / 2.0));
        std::array::from_fn(|i| (4.0 * d2[i] - d1[i]) / 3.0)
    }
    /// d/dt of e_i²/(2ρ_i)-like row functions and of e: rows 1–3 with h = 0.05·T, row 4
    /// (whose curvature through 1/g(x3, x4) is sharper) with h = 0.005·T. Chosen by scanning h
    /// on these point sets: larger steps are truncation-limited, smaller ones rounding-limited.
    fn rows_fd(&self, u: f64, f: impl Fn(&Case) -> [f64; 4]) -> [f64; 4] {
        let ts = self.time_scale(u);
        let slow = self.flow_derivative(u, 0.05 * ts, &f);
        let fast = self.flow_derivative(u, 0.005 * ts, &f);
        [slow[0], slow[1], slow[2], fast[3]]
    }
    /// ė by finite differences along the flow.
    fn edot_fd(&self, u: f64) -> [f64; 4] {
        self.rows_fd(u, |c: &Case| c.eval().e)
    }
    /// Whether central differences can resolve the flow here: where x4 sweeps the sigmoid's
    /// width in under T_MIN (|u| ~ 1e6–1e7 V at random points with the paper's gains), no step
    /// is both above rounding and below the sigmoid's time scale.
    fn resolvable(&self, u: f64) -> bool {
        self.time_scale(u) >= T_MIN
    }
}

/// Random points; `scatter` spreads the estimates (= plant parameters) ±scatter around nominal.
fn cases(seed: u64, n: usize, a: f64, g: Gains, scatter: f64) -> Vec<Case> {
    let mut rng = StdRng::seed_from_u64(seed);
    let nom = bench_params().to_array();
    (0..n)
        .map(|i| {
            let th = Params::from_array(nom.map(|p| p * (1.0 + scatter * rng.random_range(-1.0..1.0))));
            let x4 = if i % 2 == 0 { rng.random_range(-0.2..0.2) } else { rng.random_range(-5.0 / a..5.0 / a) };
            let x = [rng.random_range(-7.0..7.0), rng.random_range(-80.0..80.0), rng.random_range(-40.0..40.0), x4];
            Case { x, t: rng.random_range(0.0..1.0), th, k: known(a), g }
        })
        .collect()
}

/// Per-row residual of the A identity relative to the row's term magnitudes, with u scaled by
/// (1 + du) (du = 0: the law's own u); None where the flow is not resolvable by differences.
fn identity_residuals(cs: &[Case], du: f64) -> Vec<Option<[f64; 4]>> {
    cs.iter()
        .map(|c| {
            let out = c.eval();
            let u = out.u * (1.0 + du);
            if !c.resolvable(u) {
                return None;
            }
            let edot = c.edot_fd(u);
            let terms = c.a_terms(out.e);
            Some(std::array::from_fn(|i| {
                let ae: f64 = terms[i].iter().sum();
                let scale: f64 = terms[i].iter().map(|v| v.abs()).sum();
                (edot[i] - ae).abs() / scale
            }))
        })
        .collect()
}

fn fmt4(v: [f64; 4]) -> String {
    v.map(|x| format!("{x:.2e}")).join(", ")
}

/// Asserts the identity at every resolvable point to `tol`, and that at most `max_skip` (a
/// fraction) of the points are unresolvable.
fn check_identity(name: &str, cs: &[Case], tol: f64, max_skip: f64) {
    let res = identity_residuals(cs, 0.0);
    let mut worst = [0.0f64; 4];
    let mut skipped = 0;
    for (c, r) in cs.iter().zip(&res) {
        let Some(r) = r else {
            skipped += 1;
            continue;
        };
        for i in 0..4 {
            assert!(r[i] <= tol, "{name}: row {} residual {:.3e} > {tol:.0e} at {c:?}", i + 1, r[i]);
            worst[i] = worst[i].max(r[i]);
        }
    }
    println!("{name}: worst |ė − A e|/Σ|A e| per row = [{}], {skipped}/{} unresolvable", fmt4(worst), cs.len());
    assert!(skipped as f64 <= max_skip * cs.len() as f64, "{name}: {skipped} points unresolvable");
}

#[test]
fn a_matrix_identity_a1e4() {
    check_identity("a=1e4", &cases(1, N_POINTS, 1e4, GAINS, 0.0), TOL_A, 0.0);
}

#[test]
fn a_matrix_identity_a200() {
    check_identity("a=200", &cases(2, N_POINTS, 200.0, GAINS, 0.0), TOL_A, 0.0);
}

#[test]
fn a_matrix_identity_scattered_estimates_and_paper_gains() {
    check_identity("a=1e4, θ̂ ±30 %", &cases(3, N_POINTS, 1e4, GAINS, 0.3), TOL_A, 0.0);
    check_identity("a=200, θ̂ ±30 %, paper gains", &cases(4, N_POINTS, 200.0, PAPER_GAINS, 0.3), TOL_A, 0.01);
    // The paper's gains with a = 1e4 give |u| up to 1e7 V at random points: x4 crosses the
    // sigmoid in picoseconds and differencing is ~10× less accurate there.
    check_identity("a=1e4, paper gains", &cases(5, N_POINTS, 1e4, PAPER_GAINS, 0.0), TOL_A_PAPER, 0.05);
    check_identity("a=1e4, θ̂ ±30 %, paper gains", &cases(6, N_POINTS, 1e4, PAPER_GAINS, 0.3), TOL_A_PAPER, 0.05);
}

#[test]
fn identity_test_detects_a_wrong_u() {
    // A law whose u is off by 1e-5 (relative) must fail row 4 at nearly every point.
    for (a, seed) in [(1e4, 6), (200.0, 7)] {
        let cs = cases(seed, 500, a, GAINS, 0.0);
        let res = identity_residuals(&cs, 1e-5);
        let caught = res.iter().filter(|r| r.is_some_and(|r| r[3] > TOL_A)).count();
        println!("a={a}: u·(1+1e-5) rejected at {caught}/{} points", cs.len());
        assert!(caught * 10 >= cs.len() * 9, "a={a}: only {caught}/{} caught", cs.len());
    }
}

#[test]
fn d_is_rb_times_one_minus_dalpha3_dx4() {
    let mut worst = 0.0f64;
    let mut max_q = 0.0f64;
    for (a, seed, g) in [(1e4, 11, GAINS), (200.0, 12, GAINS), (1e4, 13, PAPER_GAINS)] {
        for c in cases(seed, N_POINTS, a, g, 0.3) {
            let out = c.eval();
            let alpha3 = |x4: f64| {
                let mut x = c.x;
                x[3] = x4;
                Case { x, ..c }.eval().alpha[2]
            };
            let central = |h: f64| (alpha3(c.x[3] + h) - alpha3(c.x[3] - h)) / (2.0 * h);
            let h = 1e-3 / a;
            let dadx4 = (4.0 * central(h / 2.0) - central(h)) / 3.0;
            let d_fd = c.k.rb * (1.0 - dadx4);
            let rel = (d_fd - out.d).abs() / (c.k.rb * (1.0 + dadx4.abs()));
            assert!(rel <= TOL_D, "D {} vs finite-difference {} (rel {rel:.3e}) at {c:?}", out.d, d_fd);
            worst = worst.max(rel);
            max_q = max_q.max(dadx4.abs());
        }
    }
    println!("D: worst |D_fd − D|/(rb(1+|∂α3/∂x4|)) = {worst:.2e}, max |∂α3/∂x4| = {max_q:.2e}");
    assert!(max_q > 10.0, "points never exercised ∂α3/∂x4");
}

#[test]
fn lyapunov_derivative_is_minus_sum_of_squares() {
    let mut skipped = 0;
    for (a, seed, g, tol) in [(1e4, 21, GAINS, TOL_V), (200.0, 22, GAINS, TOL_V), (200.0, 23, PAPER_GAINS, TOL_V_PAPER)]
    {
        let mut worst = 0.0f64;
        for c in cases(seed, N_POINTS, a, g, 0.3) {
            let out = c.eval();
            let rho = c.g.to_array();
            if !c.resolvable(out.u) {
                skipped += 1;
                continue;
            }
            // V differenced along the flow. One step for all terms, the fine one of row 4:
            // (e_i²)⁽⁵⁾ carries products of derivatives of e_i that are large where e_i is
            // small and its row's terms nearly cancel.
            let v = |cc: &Case| {
                let e = cc.eval().e;
                [(0..4).map(|i| e[i] * e[i] / (2.0 * rho[i])).sum::<f64>()]
            };
            let vdot = c.flow_derivative(out.u, 0.005 * c.time_scale(out.u), &v)[0];
            let e = out.e;
            let target = -e.iter().map(|v| v * v).sum::<f64>();
            let terms = c.a_terms(e);
            let scale: f64 = (0..4).map(|i| e[i].abs() * terms[i].iter().map(|v| v.abs()).sum::<f64>() / rho[i]).sum();
            let rel = (vdot - target).abs() / scale;
            assert!(rel <= tol, "V' {vdot} vs −Σe² {target} (rel {rel:.3e}) at {c:?}");
            worst = worst.max(rel);
        }
        println!("a={a}, gains {g:?}, θ̂ ±30 %: worst |V'_fd + Σe²|/scale = {worst:.2e}");
    }
    println!("V': {skipped} points unresolvable");
    assert!(skipped <= 3 * N_POINTS / 100);
}

/// law.md's recursive definitions written out in x coordinates, independently of the paper's
/// coefficients: α̇_i by the chain rule along f(x, θ̂), then the affine equation of eq. (27).
fn direct_law(c: &Case) -> LawOutput {
    let [x1, x2, x3, x4] = c.x;
    let Params { wa, wb, wc, pa, pb, pc } = c.th;
    let Known { ra, rb, Ps: ps, a } = c.k;
    let Gains { rho1, rho2, rho3, rho4 } = c.g;
    let Reference { r0, r1, r2, r3, r4 } = reference(c.t);
    let y = 0.5 * a * x4;
    let s = y.tanh();
    let sp = 0.5 * a / (y.cosh() * y.cosh());
    let g = (ps - x3 * s).sqrt();

    let x2dot = wa * x3 - wb * x2 - wc;
    let x3dot = pa * x4 * g - pb * x3 - pc * x2;
    let x2ddot = wa * x3dot - wb * x2dot;

    let e1 = x1 - r0;
    let e1dot = x2 - r1;
    let e1ddot = x2dot - r2;
    let alpha1 = r1 - rho1 * e1;
    let alpha1dot = r2 - rho1 * e1dot;
    let alpha1ddot = r3 - rho1 * e1ddot;
    let alpha1dddot = r4 - rho1 * (x2ddot - r3);
    let e2 = x2 - alpha1;
    let e2dot = x2dot - alpha1dot;
    let e2ddot = x2ddot - alpha1ddot;

    let alpha2 = (wb * x2 + wc + alpha1dot - rho2 / rho1 * e1 - rho2 * e2) / wa;
    let alpha2dot = (wb * x2dot + alpha1ddot - rho2 / rho1 * e1dot - rho2 * e2dot) / wa;
    let alpha2ddot = (wb * x2ddot + alpha1dddot - rho2 / rho1 * e1ddot - rho2 * e2ddot) / wa;
    let e3 = x3 - alpha2;
    let e3dot = x3dot - alpha2dot;

    let n = pb * x3 + pc * x2 + alpha2dot - rho3 / rho2 * wa * e2 - rho3 * e3;
    let ndot = pb * x3dot + pc * x2dot + alpha2ddot - rho3 / rho2 * wa * e2dot - rho3 * e3dot;
    let alpha3 = n / (pa * g);
    let e4 = x4 - alpha3;
    // α̇3 = ṅ/(pa g) − n ġ/(pa g²), ġ = −(s ẋ3 + x3 s' ẋ4)/(2g), ẋ4 = −ra x4 + rb u.
    let p = n * x3 * sp / (2.0 * pa * g * g * g); // ∂α3/∂x4
    let q = ndot / (pa * g) + n * s * x3dot / (2.0 * pa * g * g * g); // α̇3 without the ẋ4 part
    // −ra x4 + rb u − q − p(−ra x4 + rb u) = −(ρ4/ρ3) pa g e3 − ρ4 e4
    let d = rb * (1.0 - p);
    let u = (ra * x4 * (1.0 - p) + q - rho4 / rho3 * pa * g * e3 - rho4 * e4) / d;
    LawOutput { u, alpha: [alpha1, alpha2, alpha3], e: [e1, e2, e3, e4], d, d0: rb, domain_ok: ps - x3 * s >= 0.0 }
}

#[test]
fn agrees_with_direct_recursive_form() {
    let rel = |a: f64, b: f64, scale: f64| (a - b).abs() / scale.max(b.abs());
    let mut worst = [0.0f64; 4]; // u, α, e, d
    for (a, seed, g, sc) in [(1e4, 31, GAINS, 0.0), (200.0, 32, GAINS, 0.3), (1e4, 33, PAPER_GAINS, 0.3)] {
        for c in cases(seed, 5 * N_POINTS, a, g, sc) {
            let (o, r) = (c.eval(), direct_law(&c));
            let w = [
                rel(o.u, r.u, 0.0),
                (0..3).map(|i| rel(o.alpha[i], r.alpha[i], c.x[i + 1].abs())).fold(0.0, f64::max),
                (0..4).map(|i| rel(o.e[i], r.e[i], c.x[i].abs())).fold(0.0, f64::max),
                rel(o.d, r.d, c.k.rb),
            ];
            for i in 0..4 {
                assert!(w[i] <= TOL_DIRECT, "output {i} differs by {:.3e}: {o:?} vs {r:?} at {c:?}", w[i]);
                worst[i] = worst[i].max(w[i]);
            }
        }
    }
    println!("direct form: worst relative difference (u, α, e, D) = [{}]", fmt4(worst));
}

#[test]
fn sigm_and_slope_are_accurate_where_tanh_saturates() {
    for a in [1e4, 200.0, -50.0] {
        for y in [
            0.0, 1e-300, 1e-12, 1e-6, 0.01, 0.3, 0.346, 0.3466, 0.35, 0.5, 1.0, 3.0, 10.0, 19.0, 20.0, 25.0, 100.0,
            300.0,
        ] {
            for y in [y, -y] {
                let z = 2.0 * y / a;
                let (s, sp) = sigm(a, z);
                let s_ref = (0.5 * a * z).tanh();
                let sp_ref = 0.5 * a / ((0.5 * a * z).cosh() * (0.5 * a * z).cosh());
                let es = if s_ref == 0.0 { s.abs() } else { ((s - s_ref) / s_ref).abs() };
                let esp = ((sp - sp_ref) / sp_ref).abs();
                assert!(es <= 1e-14, "sigm({a}, {z}) = {s}, tanh gives {s_ref}");
                assert!(esp <= 1e-13, "slope at a={a} y={y}: {sp} vs {sp_ref} (rel {esp:.3e})");
            }
        }
    }
    // a·z/2 = 20: tanh has rounded to 1 and 1 − tanh² = 0, the slope is (a/2)·4e^{−40}(1+e^{−40})^{−2}.
    let (s, sp) = sigm(1e4, 40.0 / 1e4);
    assert_eq!(s, 1.0);
    let exact = 0.5e4 * 4.0 * (-40.0f64).exp() / (1.0 + (-40.0f64).exp()).powi(2);
    assert!(((sp - exact) / exact).abs() < 1e-14, "{sp} vs {exact}");
    assert_eq!(sigm(1e4, 1.0), (1.0, 0.0));
    assert_eq!(sigm(1e4, -f64::INFINITY), (-1.0, 0.0));
    assert!(sigm(1e4, f64::NAN).0.is_nan() && sigm(1e4, f64::NAN).1.is_nan());
}

#[test]
fn bad_input_is_reported_not_panicked() {
    let th = bench_params();
    let k = known(1e4);
    let r = reference(0.1);
    let x = State { x1: 0.3, x2: 5.0, x3: 10.0, x4: 0.01 };
    assert!(law(&x, &th, &k, &GAINS, &r).u.is_finite());
    // NaN state.
    let o = law(&State { x2: f64::NAN, ..x }, &th, &k, &GAINS, &r);
    assert!(o.u.is_nan());
    // g² < 0: P_L beyond supply pressure in the flow direction.
    let o = law(&State { x3: 80.0, ..x }, &th, &k, &GAINS, &r);
    assert!(o.u.is_nan() && o.alpha[2].is_nan());
    // D = 0 (rb = 0): u is not finite, D is reported as 0.
    let o = law(&x, &th, &Known { rb: 0.0, ..k }, &GAINS, &r);
    assert!(!o.u.is_finite() && o.d == 0.0);
    // ŵa = 0, p̂a = 0, zero gains.
    assert!(!law(&x, &Params { wa: 0.0, ..th }, &k, &GAINS, &r).u.is_finite());
    assert!(!law(&x, &Params { pa: 0.0, ..th }, &k, &GAINS, &r).u.is_finite());
    assert!(!law(&x, &th, &k, &Gains::default(), &r).u.is_finite());
}

#[test]
fn d_changes_sign_near_x4_zero() {
    // D = rb(1 − ∂α3/∂x4) is a real singularity: where ∂α3/∂x4 > 1 the law reports D < 0.
    let cs = cases(41, N_POINTS, 1e4, GAINS, 0.0);
    let ds: Vec<f64> = cs.iter().map(|c| c.eval().d).collect();
    assert!(ds.iter().all(|d| d.is_finite()));
    let negative = ds.iter().filter(|&&d| d < 0.0).count();
    println!("D < 0 at {negative}/{} points", cs.len());
    assert!(negative > 0, "no D < 0 among the points near x4 = 0");
}
