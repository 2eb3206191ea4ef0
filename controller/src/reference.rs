//! Hand-written reference implementation of the backstepping law of `shared/design/law.md`.
//!
//! This module owns [`law`], the law derived by hand (independently of the symbolic generator)
//! from law.md's weighted-Lyapunov design, and [`sigm`], the sign approximation with its slope.
//! It is the yardstick the generated law is compared against, so it is written for exactness
//! first and speed second: plain `f64` arithmetic, no allocation, subexpressions shared by hand,
//! no panics (bad input gives NaN/inf in the output, never a panic).
//!
//! # Derivation (θ̂ = (ŵa, ŵb, ŵc, p̂a, p̂b, p̂c) constant in every time derivative)
//!
//! With the plant's right-hand side evaluated at θ̂, the definitions of α1, α2, α3 make the error
//! derivatives the algebraic identities
//!
//! ```text
//! ė1 = −ρ1 e1 + e2
//! ė2 = −(ρ2/ρ1) e1 − ρ2 e2 + ŵa e3
//! ė3 = −(ρ3/ρ2) ŵa e2 − ρ3 e3 + p̂a g e4
//! ```
//!
//! and the law is obtained by writing each α in the error coordinates and differentiating with
//! these identities (the paper's route, eqs. 18–27):
//!
//! ```text
//! α1 = r1 − ρ1 e1
//! α2 = −a1 e1 − a2 e2 + (ŵb r1 + r2 + ŵc)/ŵa
//! α3 = h / (p̂a g),   h = −b1 e1 − c1 e2 − c2 e3 + b4 r1 + b5 r2 + r3/ŵa + b10
//! ḣ  = J = d1 e1 + d2 e2 + d3 e3 − c2 p̂a g e4 + b4 r2 + b5 r3 + r4/ŵa
//! ∂α3/∂x4 = x3 sigm'(x4) h / (2 p̂a g³) = x3 sigm'(x4) α3 / (2 g²)
//! ```
//!
//! and eq. (27), ẋ4 − α̇3 = −(ρ4/ρ3) p̂a g e3 − ρ4 e4 with ẋ4 = −ra x4 + rb u, is affine in u:
//!
//! ```text
//! D u = ra x4 (1 − ∂α3/∂x4) + J/(p̂a g) + α3 sigm(x4) f3/(2 g²) − (ρ4/ρ3) p̂a g e3 − ρ4 e4,
//! D = rb (1 − ∂α3/∂x4),   f3 = p̂a x4 g − p̂b x3 − p̂c x2   (ẋ3 at θ̂).
//! ```
//!
//! The coefficients a1 … d3 are at their formulas in [`law`], each paper misprint commented where
//! it is corrected. The paper's C_d in "p̂a C_d g(·)" is dropped everywhere (p̂a contains it), and
//! so is the stray ρ in its "2 p̂a C_d ρ g(·)³": ∂g/∂x4 = −x3 sigm'(x4)/(2g) has no density in it.
//! The second derivative of sigm does not occur: u needs only first partials of α3.

// The published model's own types, not `crate::{State, …}` (those of `models/ehs.model`, which
// a user may edit): this module is written for the published equations.
use crate::models::published::{Gains, Known, LawOutput, Params, Reference, State};

/// Below this value of |a·z| (= 2|y|, y = a·z/2) `sigm` uses `exp_m1`, above it `exp`; either
/// way every quantity it forms stays free of cancellation.
const SIGM_SWITCH: f64 = core::f64::consts::LN_2;

/// The sign approximation `sigm(z) = tanh(a·z/2)` and its slope `d sigm/dz = (a/2)·sech²(a·z/2)`,
/// returned as `(sigm, slope)`.
///
/// Both are accurate to a few ulp for every `a·z`, including where tanh has rounded to ±1: with
/// E = e^{−|a z|} (computed as `1 + expm1(−|a z|)` when E > 1/2, as `exp(−|a z|)` otherwise),
/// `sigm = ±(1 − E)/(1 + E)` and `slope = 2a·E/(1 + E)²` (never `1 − tanh²`, which loses every
/// digit as tanh approaches ±1 and is 0 once it has rounded). One transcendental call.
#[inline]
pub fn sigm(a: f64, z: f64) -> (f64, f64) {
    let az = a * z;
    let t = az.abs();
    // (1 − E, E): for E < 1/2 both from exp; for E ≥ 1/2, 1 − E = −expm1 (no cancellation)
    // and E = 1 + expm1 ∈ [1/2, 1] (exact to rounding).
    let (ome, e) = if t > SIGM_SWITCH {
        let e = (-t).exp();
        (1.0 - e, e)
    } else {
        let m = (-t).exp_m1();
        (-m, 1.0 + m)
    };
    let inv = 1.0 / (1.0 + e);
    ((ome * inv).copysign(az), 2.0 * a * e * inv * inv)
}

/// The backstepping law of law.md at state `x`, estimates `th`, known constants `k`, gains `g`,
/// reference `r` (r0 … r4 = x1d and its first four derivatives).
///
/// Returns u solving eq. (27), the virtual controls α1..α3, the errors e1..e4, and
/// `d` = D = rb·(1 − ∂α3/∂x4), the coefficient of u in eq. (27). No checks: D = 0, g² ≤ 0,
/// ŵa = 0, p̂a = 0 or a zero gain give inf/NaN, which the caller must test for.
#[inline]
pub fn law(x: &State, th: &Params, k: &Known, g: &Gains, r: &Reference) -> LawOutput {
    let State { x1, x2, x3, x4 } = *x;
    let Params { wa, wb, wc, pa, pb, pc } = *th;
    let Known { ra, rb, Ps: ps, a } = *k;
    let Gains { rho1: p1, rho2: p2, rho3: p3, rho4: p4 } = *g;
    let Reference { r0, r1, r2, r3, r4 } = *r;

    let iwa = 1.0 / wa;
    let q21 = p2 / p1; // ρ2/ρ1
    let q32w = p3 / p2 * wa; // (ρ3/ρ2)·ŵa, the (3,2) coupling of A
    let q43 = p4 / p3; // ρ4/ρ3

    // ---- Step 1 (eq. 18): x2d.
    let e1 = x1 - r0;
    let alpha1 = r1 - p1 * e1;
    let e2 = x2 - alpha1;

    // ---- Step 2 (eq. 21): x3d = α2 = (ŵb x2 + ŵc + α̇1 − (ρ2/ρ1) e1 − ρ2 e2)/ŵa in error
    // coordinates (x2 = e2 + r1 − ρ1 e1, α̇1 = r2 + ρ1² e1 − ρ1 e2). a1, a2 are as printed.
    let a1 = (q21 + p1 * (wb - p1)) * iwa; // ρ2/(ρ1 ŵa) + (ŵb − ρ1) ρ1/ŵa
    let a2 = (p1 + p2 - wb) * iwa; // (ρ1 − ŵb + ρ2)/ŵa
    let alpha2 = (wb * r1 + r2 + wc) * iwa - a1 * e1 - a2 * e2;
    let e3 = x3 - alpha2;

    // ---- Step 3 (eq. 24): x4d = α3 = h/(p̂a g), h = p̂b x3 + p̂c x2 + α̇2 − (ρ3/ρ2) ŵa e2 − ρ3 e3,
    // with α̇2 = −a1 ė1 − a2 ė2 + (ŵb r2 + r3)/ŵa and x3 = e3 + α2.
    //
    // b1: paper prints "b1 = p̂b a1 + p̂c ρ1 − a1 ρ1 − ρ2/ρ1"; the last term is the e1 part of
    // −a2·ė2 = −a2·(−(ρ2/ρ1) e1 − …), so it is a2·ρ2/ρ1 — the printed one lacks the factor a2.
    let b1 = (pb - p1) * a1 + pc * p1 - a2 * q21;
    // b2 = p̂b a2 − p̂c + a1 − ρ2 a2, as printed.
    let b2 = (pb - p2) * a2 - pc + a1;
    // b3: paper prints "b3 = p̂a a2 − p̂b"; e3 enters α̇2 through −a2·ė2 ∋ −a2·ŵa e3, so the
    // coefficient is ŵa a2 (ŵa, not p̂a).
    let b3 = wa * a2 - pb;
    // b4 (coefficient of ẋ1d): paper prints "b4 = p̂b p̂b/p̂a + p̂c"; p̂b x3 carries p̂b·ŵb r1/ŵa
    // through x3d, so it is p̂b ŵb/ŵa + p̂c.
    let b4 = pb * wb * iwa + pc;
    // b5 (coefficient of ẍ1d): paper prints "b5 = (p̂b + p̂b)/p̂a"; the two terms are p̂b/ŵa
    // (p̂b x3 with x3d ∋ r2/ŵa) and ŵb/ŵa (d/dt of ŵb r1/ŵa in α̇2): b5 = (p̂b + ŵb)/ŵa. Neither
    // is a derivative of an estimate; the estimate-derivative term on ẍ1d is the separate
    // "ŵ̇a/ŵa²" that (24) adds to b5, zero here.
    let b5 = (pb + wb) * iwa;
    // b6, b7, b8, b9 of (23b) are derivatives of estimates (−ȧ1, −ȧ2 and the products like
    // "ŵb ŵa − ŵa ŵb", whose dots were lost in print): zero with θ̂ constant, dropped.
    // b10: paper prints "b10 = p̂b ŵc/(ρ3 ŵa) + b9/ρ3"; the 1/ρ3 is the normalisation of V̇3's
    // bracket in (23a) and does not belong in (24)'s numerator (where the constant is p̂b x3's
    // p̂b ŵc/ŵa, as (26a)'s h shows); b9 = 0. So b10 = p̂b ŵc/ŵa.
    let b10 = pb * wc * iwa;
    // c1 = b2 + ρ3 ŵa/ρ2, c2 = b3 + ρ3 (26b), as printed ((24)'s b2 − b7 + ρ3 ŵa/ρ2, b7 = 0).
    let c1 = b2 + q32w;
    let c2 = b3 + p3;
    let h = b4 * r1 + b5 * r2 + r3 * iwa + b10 - b1 * e1 - c1 * e2 - c2 * e3;

    // g(x3, x4) = sqrt(Ps − x3 sigm(x4)) at the actual x4 (paper's C_d dropped: p̂a contains it).
    let (s, sp) = sigm(a, x4);
    let g2 = ps - x3 * s;
    let gx = g2.sqrt();
    let pg = pa * gx; // p̂a g, the (3,4) coupling of A
    let ipg = 1.0 / pg;
    let alpha3 = h * ipg;
    let e4 = x4 - alpha3;

    // ---- Final step (eqs. 26–27).
    // J = ḣ from ė1, ė2, ė3 above; d1, d2, d3 as printed in (26b). The text of the printed J
    // shows b5 on ẍ1d and b4 on ẋ1d (its dots are unreliable); differentiating h's
    // b4 r1 + b5 r2 + r3/ŵa gives b4 r2 + b5 r3 + r4/ŵa. Its ḃ…, ŵ̇a terms vanish (θ̂ constant).
    let d1 = b1 * p1 + q21 * c1;
    let d2 = p2 * c1 - b1 + q32w * c2;
    let d3 = p3 * c2 - wa * c1;
    // J = j0 − c2 p̂a g e4; J/(p̂a g) is formed as j0/(p̂a g) − c2 e4.
    let j0 = d1 * e1 + d2 * e2 + d3 * e3 + b4 * r2 + b5 * r3 + r4 * iwa;
    // ẋ3 of (26a)/(27) is the model's f3 at θ̂ (law.md: time derivatives use f(x, θ̂, u)), not a
    // measured derivative.
    let f3 = pg * x4 - pb * x3 - pc * x2;
    // h/(2 p̂a g³) = α3/(2 g²); paper's "2 p̂a C_d ρ g(·)³" has a spurious C_d and ρ.
    let ig = pa * ipg; // 1/g
    let kh = 0.5 * alpha3 * ig * ig;
    // ∂α3/∂x4 = −α3 (∂g/∂x4)/g with ∂g/∂x4 = −x3 sigm'(x4)/(2g); f(·) of (26a) is sigm'
    // (correct as printed for sigm = tanh(a z/2), law.md's erratum to eq. 4).
    let dadx4 = x3 * sp * kh;
    // Eq. (27): D u = ra x4 (1 − ∂α3/∂x4) + J/(p̂a g) + kh·sigm·f3 − (ρ4/ρ3) p̂a g e3 − ρ4 e4.
    let one_m = 1.0 - dadx4;
    let d = rb * one_m;
    let num = ra * x4 * one_m + j0 * ipg + kh * s * f3 - q43 * pg * e3 - (c2 + p4) * e4;
    let u = num / d;

    LawOutput { u, alpha: [alpha1, alpha2, alpha3], e: [e1, e2, e3, e4], d, d0: rb, domain_ok: g2 >= 0.0 }
}

/// The published plant, eq. (10) of law.md, written by hand.
pub fn plant(x: &State, th: &Params, k: &Known, u: f64) -> State {
    let (s, _) = sigm(k.a, x.x4);
    let g = (k.Ps - x.x3 * s).sqrt();
    State {
        x1: x.x2,
        x2: th.wa * x.x3 - th.wb * x.x2 - th.wc,
        x3: th.pa * x.x4 * g - th.pb * x.x3 - th.pc * x.x2,
        x4: -k.ra * x.x4 + k.rb * u,
    }
}

/// Whether model `M` (for the paper: `controller/models/ehs.model` as compiled) still is the
/// published model this module describes: the same names and the same right-hand side, by name
/// (to 1e-12 relative on 200 fixed points). The equivalence tests call it first, so that an edit
/// of the model file fails them with this explanation instead of a bare numeric mismatch.
pub fn describes<M: crate::model::Model>() -> Result<(), String> {
    use crate::model::Vector;
    let edit = format!(
        "{} no longer is the published model (law.md eq. 10): the hand-written reference \
         (controller/src/reference.rs) and the paper identifier's regression (controller/src/identifier.rs) \
         are written for the published model (frozen in controller/tests/fixtures/ehs_published.model, \
         whose types they use, so they still build) and do not describe this one, nor does the physical \
         conversion in sim/src/scenario.rs; the generated law is still checked against the interpreter, \
         finite differences and the A-matrix identity",
        M::SOURCE
    );
    let same = |a: &[&str], b: &[&str]| a.len() == b.len() && a.iter().all(|n| b.contains(n));
    if !(same(M::State::NAMES, &State::NAMES)
        && same(M::Params::NAMES, &Params::NAMES)
        && same(M::Known::NAMES, &Known::NAMES)
        && M::INPUT == "u")
    {
        return Err(format!("{edit}: its names differ"));
    }
    // A fixed linear congruential sequence: no dependency, the same points every run.
    let mut seed: u64 = 0x2545_F491_4F6C_DD1D;
    let mut next = |lo: f64, hi: f64| {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((seed >> 11) as f64 / (1u64 << 53) as f64)
    };
    fn to<V: Vector, W: Vector>(v: &V) -> W {
        W::from_fn(|i| v.by_name(W::NAMES[i]).unwrap_or(f64::NAN))
    }
    for _ in 0..200 {
        let x = State { x1: next(-6.0, 6.0), x2: next(-80.0, 80.0), x3: next(-60.0, 60.0), x4: next(-0.3, 0.3) };
        let th = Params {
            wa: next(10.0, 50.0),
            wb: next(0.5, 5.0),
            wc: next(-20.0, 40.0),
            pa: next(1e5, 1e6),
            pb: next(1.0, 30.0),
            pc: next(100.0, 800.0),
        };
        let k = Known { ra: next(10.0, 100.0), rb: next(0.5, 3.0), Ps: next(65.0, 100.0), a: next(1e2, 1e4) };
        let u = next(-10.0, 10.0);
        let want = plant(&x, &th, &k, u);
        let got: State = to(&M::plant(to(&x), to(&th), to(&k), u));
        for (i, name) in State::NAMES.iter().enumerate() {
            let (w, g) = (want.get(i), got.get(i));
            if !((w - g).abs() <= 1e-12 * w.abs().max(1.0)) {
                return Err(format!("{edit}: d{name}/dt = {g} from the model file, {w} from eq. (10) at {x:?}"));
            }
        }
    }
    Ok(())
}
