//! The closed-loop identity of law.md, e' = A(x)·e, checked with finite differences of e along
//! the plant flow (independent of the symbolic derivatives).
mod common;
use common::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

#[test]
fn paper_model_a_matrix_identity() {
    let d = derive_file(&models_dir().join("ehs.model"));
    let mut rng = StdRng::seed_from_u64(1);
    let (amp, w) = (2.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI);
    let rref = |t: f64| -> [f64; 5] {
        let (s, c) = (w * t).sin_cos();
        [amp * s, amp * w * c, -amp * w * w * s, -amp * w.powi(3) * c, amp * w.powi(4) * s]
    };
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let t: f64 = rng.random_range(0.0..1.0);
        let x = [
            rng.random_range(-7.0..7.0),
            rng.random_range(-60.0..60.0),
            rng.random_range(-30.0..30.0),
            rng.random_range(-0.2..0.2),
        ];
        let th = [30.0, 2.0, 2.0, 4.63e5, 14.0, 420.0];
        let k = [50.0, 1.325, 70.0, rng.random_range(50.0..2000.0)];
        let rho = [50.0, 150.0, 2000.0, 1.5e-4];
        let mk = |x: [f64; 4], r: [f64; 5]| {
            let mut v: Vec<(&str, f64)> = vec![("x1", x[0]), ("x2", x[1]), ("x3", x[2]), ("x4", x[3]), ("u", 0.0)];
            for (n, val) in ["wa", "wb", "wc", "pa", "pb", "pc"].iter().zip(th) {
                v.push((n, val));
            }
            for (n, val) in ["ra", "rb", "Ps", "a"].iter().zip(k) {
                v.push((n, val));
            }
            for (n, val) in ["rho1", "rho2", "rho3", "rho4"].iter().zip(rho) {
                v.push((n, val));
            }
            for (i, val) in r.iter().enumerate() {
                v.push((["r0", "r1", "r2", "r3", "r4"][i], *val));
            }
            env(&d, &v)
        };
        let ev = eval(&d, &mk(x, rref(t)));
        if !ev.u.is_finite() || ev.d.abs() < 0.1 {
            continue;
        }
        // Step small enough that the steep sigmoid is locally smooth; 4th-order central stencil.
        let h = 1e-4 / (1.0 + ev.f[3].abs() * k[3] + ev.f[2].abs() / 10.0 + ev.f[1].abs());
        let at = |s: f64| {
            let xs: [f64; 4] = std::array::from_fn(|i| x[i] + s * h * ev.f[i]);
            eval(&d, &mk(xs, rref(t + s * h))).e
        };
        let (p1, m1, p2, m2) = (at(1.0), at(-1.0), at(2.0), at(-2.0));
        let edot: Vec<f64> = (0..4).map(|i| (8.0 * (p1[i] - m1[i]) - (p2[i] - m2[i])) / (12.0 * h)).collect();
        let g = (k[2] - x[2] * (k[3] * x[3] / 2.0).tanh()).sqrt();
        let pg = th[3] * g;
        let e = &ev.e;
        let ae = [
            -rho[0] * e[0] + e[1],
            -rho[1] / rho[0] * e[0] - rho[1] * e[1] + th[0] * e[2],
            -rho[2] / rho[1] * th[0] * e[1] - rho[2] * e[2] + pg * e[3],
            -rho[3] / rho[2] * pg * e[2] - rho[3] * e[3],
        ];
        for i in 0..4 {
            // Truncation is O(h⁴); roundoff of the stencil is ≈ 3·ε·|e_i|/h.
            let roundoff = 3.0 * f64::EPSILON * p2[i].abs().max(m2[i].abs()).max(1.0) / h;
            let err = (edot[i] - ae[i]).abs();
            let allowed = 1e-6 * ae[i].abs().max(edot[i].abs()) + 30.0 * roundoff;
            worst = worst.max(err / allowed);
            assert!(err <= allowed, "component {i}: fd {} vs A·e {} (allowed {allowed:e}) at x={x:?}", edot[i], ae[i]);
        }
    }
    eprintln!("worst relative mismatch {worst:e}");
}
