//! Reference signals: desired position x1d = r0 with its derivatives r1..rn (a law of order n
//! needs x1d of class Cⁿ).
//!
//! This module owns: the paper's sine with analytic derivatives of any order; the prefilter
//! (ω/(s+ω))^L, L equal first-order lags, that turns steps, ramps or a recorded table into
//! r0..r_(L−1); the excitation dither of law.md (seeded white noise through L first-order lags,
//! exact derivatives from the lag states, scaled to an RMS); CSV reading of recorded references.
//! A scenario uses L = max(n + 1, 5) lags: five (C⁴) for the paper's chain and any shorter one,
//! n + 1 for a longer chain ([`lags_for`]), up to [`MAX_ORDER`].
//! It does not own: which reference a run uses (see `scenario`) or the control law.
//!
//! Units: t \[s\], r0 \[rad\], rk [rad/sᵏ], ω [rad/s], frequency \[Hz\].
//!
//! # The chain of L lags
//! States y1..yL with y1' = ω(v − y1), y_k' = ω(y_{k−1} − y_k); r0 = yL and, since every
//! derivative of yL up to the (L−1)-th is a combination of states only,
//!
//! ```text
//! r_k = ω^k · Σ_{j=0..k} (−1)^j·C(k, j)·y_(L−k+j),   k = 0 … L−1
//! (L = 5: r1 = ω (y4 − y5), r2 = ω² (y3 − 2y4 + y5), …, r4 = ω⁴ (y1 − 4y2 + 6y3 − 4y4 + y5))
//! ```
//!
//! r_(L−1) is continuous whatever the input v does (only r_L contains v), so a step input gives a
//! C^(L−1) reference. The chain is integrated exactly for an input that is linear over each step (first
//! order hold): the particular solution for v = v0 + s·τ is y_k = v − k·s/ω, and the homogeneous
//! part is propagated by e^{Aτ} = e^{−ωτ}·Σ_j (ωτ)ʲ/j!·Nʲ (N the shift). Steps, ramps and a
//! linearly interpolated table whose breakpoints fall on sample times are therefore integrated
//! without error; a breakpoint inside a step is smeared over that step.

use crate::plant::TIME_EPS;
/// r0..r4 of the paper's chain (the generators here give any r0..rn, n ≤ [`MAX_ORDER`], through
/// their `derivatives` methods and [`ReferenceGenerator::fill`]).
pub use controller::Reference;

/// Highest chain order the generators here can feed (r0..r9, ten lags).
pub const MAX_ORDER: usize = 9;
/// Most lags of a prefilter or dither.
pub const MAX_LAGS: usize = MAX_ORDER + 1;
/// Fewest lags: five, a C⁴ reference (the paper's chain, and what shorter chains have always had).
pub const MIN_LAGS: usize = 5;

/// The lags a chain of order n gets: max(n + 1, [`MIN_LAGS`]); an error beyond [`MAX_ORDER`].
pub fn lags_for(order: usize) -> Result<usize, SignalError> {
    if order > MAX_ORDER {
        return Err(SignalError::Invalid(format!(
            "a chain of order {order} needs r0..r{order}: the reference generators give at most r0..r{MAX_ORDER}"
        )));
    }
    Ok((order + 1).max(MIN_LAGS))
}

/// C(k, j) for k, j < [`MAX_LAGS`] (exact: small integers).
const BINOMIAL: [[f64; MAX_LAGS]; MAX_LAGS] = {
    let mut c = [[0.0; MAX_LAGS]; MAX_LAGS];
    let mut k = 0;
    while k < MAX_LAGS {
        c[k][0] = 1.0;
        let mut j = 1;
        while j <= k {
            c[k][j] = c[k - 1][j - 1] + if j < k { c[k - 1][j] } else { 0.0 };
            j += 1;
        }
        k += 1;
    }
    c
};

fn check_lags(lags: usize) -> Result<(), SignalError> {
    if (MIN_LAGS..=MAX_LAGS).contains(&lags) {
        Ok(())
    } else {
        Err(SignalError::Invalid(format!("{lags} lags: must be in {MIN_LAGS}..={MAX_LAGS}")))
    }
}
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::fmt;
use std::path::Path;

/// What can go wrong while building or reading a signal.
#[derive(Clone, Debug, PartialEq)]
pub enum SignalError {
    /// A parameter is out of range; the text names it and the rule.
    Invalid(String),
    /// A CSV file could not be read.
    Io { path: String, message: String },
    /// A CSV record is malformed (line is 1-based, as an editor shows it).
    Csv { source: String, line: u64, message: String },
}

impl fmt::Display for SignalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SignalError::Invalid(m) => write!(f, "{m}"),
            SignalError::Io { path, message } => write!(f, "{path}: {message}"),
            SignalError::Csv { source, line, message } => write!(f, "{source}:{line}: {message}"),
        }
    }
}

impl std::error::Error for SignalError {}

fn add(a: Reference, b: Reference) -> Reference {
    Reference { r0: a.r0 + b.r0, r1: a.r1 + b.r1, r2: a.r2 + b.r2, r3: a.r3 + b.r3, r4: a.r4 + b.r4 }
}

// ---------------------------------------------------------------------------------------------
// Sine

/// r0 = offset + A·sin(2πf·t + φ), derivatives analytic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sine {
    /// Amplitude A \[rad\].
    pub amplitude: f64,
    /// Frequency f \[Hz\].
    pub frequency: f64,
    /// Phase φ \[rad\].
    pub phase: f64,
    /// Offset \[rad\].
    pub offset: f64,
}

impl Sine {
    /// The paper's reference of Figs. 4–7: 2π·sin(2π·2·t) rad.
    pub fn paper() -> Self {
        Sine { amplitude: 2.0 * std::f64::consts::PI, frequency: 2.0, phase: 0.0, offset: 0.0 }
    }

    /// The non-adaptive figures' reference (Figs. 8–9): 2π·sin(2π·1·t) rad.
    pub fn paper_nonadaptive() -> Self {
        Sine { frequency: 1.0, ..Self::paper() }
    }

    /// r0..r4 at t \[s\].
    pub fn at(&self, t: f64) -> Reference {
        let mut r = [0.0; 5];
        self.derivatives(t, &mut r);
        Reference::from_array(r)
    }

    /// r0, r1, … at t \[s\] into `out` (as many as it holds): r_k = ±A·(2πf)^k·(sin or cos).
    pub fn derivatives(&self, t: f64, out: &mut [f64]) {
        let w = 2.0 * std::f64::consts::PI * self.frequency;
        // Both used unconditionally, so the compiler keeps the one sincos call.
        let sc: [f64; 2] = (w * t + self.phase).sin_cos().into();
        let a = self.amplitude;
        for (k, o) in out.iter_mut().enumerate() {
            // sin, cos, −sin, −cos, …; the sign on A first, then the powers of w (as r2 = −A·w·w·s).
            let mut m = if k % 4 >= 2 { -a } else { a };
            for _ in 0..k {
                m *= w;
            }
            let v = m * sc[k % 2];
            *o = if k == 0 { self.offset + v } else { v };
        }
    }

    /// ω = 2πf and the factors ±A·ω^k of r_k, k < [`MAX_LAGS`], computed as
    /// [`Sine::derivatives`] computes them (so [`Sine::derivatives_from`] gives the same bits).
    fn factors(&self) -> (f64, [f64; MAX_LAGS]) {
        let w = 2.0 * std::f64::consts::PI * self.frequency;
        let a = self.amplitude;
        let m = std::array::from_fn(|k| {
            let mut m = if k % 4 >= 2 { -a } else { a };
            for _ in 0..k {
                m *= w;
            }
            m
        });
        (w, m)
    }

    /// [`Sine::derivatives`] with its factors and (sin, cos) of the phase given (at most
    /// [`MAX_LAGS`] values): a product and (r0) an addition per value.
    #[inline]
    fn derivatives_from(&self, m: &[f64; MAX_LAGS], sc: [f64; 2], out: &mut [f64]) {
        for (k, (o, m)) in out.iter_mut().zip(m).enumerate() {
            let v = m * sc[k % 2];
            *o = if k == 0 { self.offset + v } else { v };
        }
    }
}

// ---------------------------------------------------------------------------------------------
// A sine that starts later

/// A sine that sets in at `start` \[s\]: r0 = S((t − start)/ramp)·A·sin(2πf·(t − start) + φ) + 0
/// before, with the C⁴ smoothstep S(τ) = τ⁵(126 − 420τ + 540τ² − 315τ³ + 70τ⁴) (S = 0 for τ ≤ 0,
/// 1 for τ ≥ 1; its first four derivatives vanish at both ends), so r0..r4 stay continuous
/// through the onset. Added to another reference (motion after a rest). `offset` of the sine is
/// not used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FadedSine {
    pub sine: Sine,
    /// Onset time \[s\].
    pub start: f64,
    /// Duration of the fade-in \[s\], > 0.
    pub ramp: f64,
}

impl FadedSine {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), SignalError> {
        let s = &self.sine;
        if !(s.amplitude.is_finite() && s.frequency.is_finite() && s.frequency > 0.0 && s.phase.is_finite()) {
            return Err(SignalError::Invalid("sine: amplitude and phase must be finite, frequency > 0".into()));
        }
        if !(self.start.is_finite() && self.start >= 0.0) {
            return Err(SignalError::Invalid(format!("sine onset {} s must be finite and ≥ 0", self.start)));
        }
        if !(self.ramp.is_finite() && self.ramp > 0.0) {
            return Err(SignalError::Invalid(format!(
                "sine fade-in {} s must be finite and > 0 (a sine switched on at once is not C⁴)",
                self.ramp
            )));
        }
        Ok(())
    }

    /// r0..r4 at t \[s\] (Leibniz's rule on S·sine).
    pub fn at(&self, t: f64) -> Reference {
        let dt = t - self.start;
        if dt <= 0.0 {
            return Reference::default();
        }
        let sine = Sine { offset: 0.0, ..self.sine }.at(dt);
        let sv = [sine.r0, sine.r1, sine.r2, sine.r3, sine.r4];
        let tau = dt / self.ramp;
        if tau >= 1.0 {
            return sine;
        }
        // S and its τ-derivatives, then d/dt = (1/ramp)·d/dτ.
        let p = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];
        let mut st = [0.0; 5];
        let mut scale = 1.0;
        for (k, out) in st.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, c) in p.iter().enumerate().skip(k).rev() {
                // coefficient of τ^(i−k) in the k-th derivative: c·i!/(i−k)!
                let falling: f64 = (0..k).map(|m| (i - m) as f64).product();
                acc = acc * tau + c * falling;
            }
            *out = acc * scale;
            scale /= self.ramp;
        }
        let binom = [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0, 0.0],
            [1.0, 3.0, 3.0, 1.0, 0.0],
            [1.0, 4.0, 6.0, 4.0, 1.0],
        ];
        let mut r = [0.0; 5];
        for (k, rk) in r.iter_mut().enumerate() {
            for j in 0..=k {
                *rk += binom[k][j] * st[j] * sv[k - j];
            }
        }
        Reference { r0: r[0], r1: r[1], r2: r[2], r3: r[3], r4: r[4] }
    }
}

// ---------------------------------------------------------------------------------------------
// Prefilter

/// The prefilter (ω/(s+ω))^L: L equal first-order lags (five by default, C⁴), r0..r_(L−1) exact
/// from its states.
#[derive(Clone, Debug, PartialEq)]
pub struct Prefilter {
    omega: f64,
    lags: usize,
    /// y1..yL, then zeros.
    y: [f64; MAX_LAGS],
    /// ω^k = ((ω·ω)·ω)… (k factors; 1 for k = 0).
    omega_pow: [f64; MAX_LAGS],
}

impl Prefilter {
    /// A five-lag prefilter of corner ω [rad/s] at rest at `initial` (all states equal, r1..r4 = 0).
    pub fn new(omega: f64, initial: f64) -> Result<Self, SignalError> {
        Self::with_lags(omega, initial, MIN_LAGS)
    }

    /// A prefilter of `lags` lags ([`MIN_LAGS`]..=[`MAX_LAGS`]): r0..r_(lags−1).
    pub fn with_lags(omega: f64, initial: f64, lags: usize) -> Result<Self, SignalError> {
        if !(omega.is_finite() && omega > 0.0) {
            return Err(SignalError::Invalid(format!("prefilter ω = {omega} rad/s must be finite and > 0")));
        }
        if !initial.is_finite() {
            return Err(SignalError::Invalid(format!("prefilter initial value {initial} is not finite")));
        }
        check_lags(lags)?;
        let mut y = [0.0; MAX_LAGS];
        y[..lags].fill(initial);
        let mut omega_pow = [1.0; MAX_LAGS];
        for k in 1..MAX_LAGS {
            omega_pow[k] = if k == 1 { omega } else { omega_pow[k - 1] * omega };
        }
        Ok(Prefilter { omega, lags, y, omega_pow })
    }

    /// Corner frequency ω [rad/s].
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// Number of lags L.
    pub fn lags(&self) -> usize {
        self.lags
    }

    /// The lag states y1..yL (yL = r0).
    pub fn states(&self) -> &[f64] {
        &self.y[..self.lags]
    }

    /// r0..r4 from the states (module doc).
    pub fn reference(&self) -> Reference {
        let mut r = [0.0; 5];
        self.derivatives(&mut r);
        Reference::from_array(r)
    }

    /// r0, r1, … into `out` (at most L values; the rest of `out` is left as it is).
    pub fn derivatives(&self, out: &mut [f64]) {
        self.derivatives_inline(out)
    }

    /// [`Prefilter::derivatives`], inlined: where the caller's `out` has a length known at
    /// compile time, every loop is unrolled.
    #[inline(always)]
    fn derivatives_inline(&self, out: &mut [f64]) {
        // The number of lags as a constant (loops unrolled); same operations for every L.
        match self.lags {
            5 => self.derivatives_sized::<5>(out),
            6 => self.derivatives_sized::<6>(out),
            7 => self.derivatives_sized::<7>(out),
            8 => self.derivatives_sized::<8>(out),
            9 => self.derivatives_sized::<9>(out),
            _ => self.derivatives_sized::<MAX_LAGS>(out),
        }
    }

    #[inline(always)]
    fn derivatives_sized<const L: usize>(&self, out: &mut [f64]) {
        let l = L;
        for (k, o) in out.iter_mut().enumerate().take(l) {
            // Σ_j (−1)^j·C(k, j)·y_(L−k+j), left to right, times ω^k.
            let ys = &self.y[l - 1 - k..l];
            let mut acc = ys[0];
            for (j, y) in ys.iter().enumerate().skip(1) {
                let c = BINOMIAL[k][j];
                acc = if j % 2 == 1 { acc - c * y } else { acc + c * y };
            }
            *o = if k > 0 { acc * self.omega_pow[k] } else { acc };
        }
    }

    /// Advances dt \[s\] with the input going linearly from v0 to v1 over the step (exact).
    pub fn advance(&mut self, v0: f64, v1: f64, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let (w, l) = (self.omega, self.lags);
        let s = (v1 - v0) / dt;
        // particular solution y_k(τ) = v(τ) − k·s/ω, k = 1..L
        let part = |v: f64| -> [f64; MAX_LAGS] { std::array::from_fn(|i| v - (i as f64 + 1.0) * s / w) };
        let p0 = part(v0);
        let d: [f64; MAX_LAGS] = std::array::from_fn(|i| self.y[i] - p0[i]);
        let p1 = part(v1);
        let phi = phi_coeffs(w * dt, l);
        for k in 0..l {
            let mut acc = 0.0;
            for j in 0..=k {
                acc += phi[k - j] * d[j];
            }
            self.y[k] = p1[k] + acc;
        }
    }

    /// Advances dt \[s\] with the input held at v (zero-order hold, exact).
    pub fn advance_hold(&mut self, v: f64, dt: f64) {
        self.advance(v, v, dt);
    }

    /// `advance_hold` with the coefficients `phi_coeffs(ω·dt, L)` given (dt > 0). Bitwise the same
    /// result: with v0 = v1 the slope is 0, so the particular solution is v in every lag.
    fn advance_hold_with(&mut self, v: f64, phi: &[f64; MAX_LAGS]) {
        match self.lags {
            5 => self.advance_hold_sized::<5>(v, phi),
            6 => self.advance_hold_sized::<6>(v, phi),
            7 => self.advance_hold_sized::<7>(v, phi),
            8 => self.advance_hold_sized::<8>(v, phi),
            9 => self.advance_hold_sized::<9>(v, phi),
            _ => self.advance_hold_sized::<MAX_LAGS>(v, phi),
        }
    }

    #[inline(always)]
    fn advance_hold_sized<const L: usize>(&mut self, v: f64, phi: &[f64; MAX_LAGS]) {
        let l = L;
        let d: [f64; MAX_LAGS] = std::array::from_fn(|i| self.y[i] - v);
        for k in 0..l {
            let mut acc = 0.0;
            for j in 0..=k {
                acc += phi[k - j] * d[j];
            }
            self.y[k] = v + acc;
        }
    }
}

/// c_m = e^{−x}·x^m/m!, m = 0..L−1: the entries of e^{A·dt} (lower-triangular Toeplitz), x = ω·dt.
fn phi_coeffs(x: f64, lags: usize) -> [f64; MAX_LAGS] {
    let e = (-x).exp();
    let mut c = [0.0; MAX_LAGS];
    let mut term = e;
    for (m, cm) in c.iter_mut().enumerate().take(lags) {
        if m > 0 {
            term *= x / m as f64;
        }
        *cm = term;
    }
    c
}

// ---------------------------------------------------------------------------------------------
// Waveforms and tables

/// A piecewise-linear table v(t), linearly interpolated, held before the first and after the
/// last point. Times strictly increasing.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    points: Vec<(f64, f64)>,
}

impl Table {
    /// A table from `(t [s], value)` points: at least one, finite, times strictly increasing.
    pub fn new(points: Vec<(f64, f64)>) -> Result<Self, SignalError> {
        if points.is_empty() {
            return Err(SignalError::Invalid("a table needs at least one point".into()));
        }
        for (i, &(t, v)) in points.iter().enumerate() {
            if !(t.is_finite() && v.is_finite()) {
                return Err(SignalError::Invalid(format!("table point {i} ({t}, {v}) is not finite")));
            }
            if i > 0 && t <= points[i - 1].0 {
                return Err(SignalError::Invalid(format!(
                    "table point {i}: time {t} s is not after the previous {} s",
                    points[i - 1].0
                )));
            }
        }
        Ok(Table { points })
    }

    /// Parses CSV text with columns `t, value` (t in s). A first line that does not parse as
    /// numbers is a header that names the columns: the time `t` (or `time`, a unit in brackets
    /// allowed) and the value, in either order (read by name, not position; any other header is
    /// an error); lines starting with `#` are comments; blank lines are skipped. Errors name
    /// `source` and the 1-based line.
    pub fn from_csv_str(text: &str, source: &str) -> Result<Self, SignalError> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(text.as_bytes());
        let mut points: Vec<(f64, f64)> = Vec::new();
        let mut first = true;
        // A header binds the columns by name: (time column, value column).
        let mut cols = (0usize, 1usize);
        let is_time = |f: &str| {
            let n = f.trim().to_ascii_lowercase();
            let base = n.split(['[', '(']).next().unwrap_or("").trim().to_string();
            base == "t" || base == "time"
        };
        for rec in rdr.records() {
            let rec = rec.map_err(|e| SignalError::Csv {
                source: source.to_string(),
                line: e.position().map_or(0, |p| p.line()),
                message: e.to_string(),
            })?;
            let line = rec.position().map_or(0, |p| p.line());
            let err = |message: String| SignalError::Csv { source: source.to_string(), line, message };
            if rec.iter().all(|f| f.is_empty()) {
                continue;
            }
            let was_first = first;
            first = false;
            if was_first && rec.iter().any(|f| f.parse::<f64>().is_err()) {
                // The header: two columns, one of them the time (`t` or `time`, a unit in
                // brackets allowed), in either order; read by name, never by position.
                let names: Vec<&str> = rec.iter().collect();
                cols = match names[..] {
                    [a, b] if is_time(a) && !is_time(b) => (0, 1),
                    [a, b] if is_time(b) && !is_time(a) => (1, 0),
                    _ => {
                        return Err(err(format!(
                            "header `{}`: give two columns, the time named `t` (or `time`) and the value, in \
                             either order",
                            names.join(",")
                        )));
                    }
                };
                continue;
            }
            if rec.len() != 2 {
                return Err(err(format!("expected 2 columns (t, value), found {}", rec.len())));
            }
            let (ft, fv) = (&rec[cols.0], &rec[cols.1]);
            let (t, v) = match (ft.parse::<f64>(), fv.parse::<f64>()) {
                (Ok(t), Ok(v)) => (t, v),
                (Err(_), _) => return Err(err(format!("time `{ft}` is not a number"))),
                (_, Err(_)) => return Err(err(format!("value `{fv}` is not a number"))),
            };
            if !(t.is_finite() && v.is_finite()) {
                return Err(err(format!("({t}, {v}) is not finite")));
            }
            if let Some(&(tp, _)) = points.last()
                && t <= tp
            {
                return Err(err(format!("time {t} s is not after the previous time {tp} s")));
            }
            points.push((t, v));
        }
        if points.is_empty() {
            return Err(SignalError::Csv { source: source.to_string(), line: 1, message: "no data rows".into() });
        }
        Table::new(points)
    }

    /// Reads and parses a CSV file (see [`Table::from_csv_str`]).
    pub fn from_csv_path(path: &Path) -> Result<Self, SignalError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SignalError::Io { path: path.display().to_string(), message: e.to_string() })?;
        Table::from_csv_str(&text, &path.display().to_string())
    }

    /// The points.
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    /// v(t).
    pub fn value(&self, t: f64) -> f64 {
        let p = &self.points;
        let (first, last) = (p[0], p[p.len() - 1]);
        if t <= first.0 {
            return first.1;
        }
        if t >= last.0 {
            return last.1;
        }
        let i = p.partition_point(|&(ti, _)| ti <= t);
        let (t0, v0) = p[i - 1];
        let (t1, v1) = p[i];
        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    }
}

/// An unfiltered waveform v(t) to be smoothed by the prefilter.
#[derive(Clone, Debug, PartialEq)]
pub enum Waveform {
    /// `initial` \[rad\], then the value jumps to vᵢ at tᵢ: points `(tᵢ [s], vᵢ [rad])`, times
    /// non-decreasing.
    Steps { initial: f64, steps: Vec<(f64, f64)> },
    /// `initial` \[rad\] until `start` \[s\], then rising at `slope` [rad/s]; held from `stop` \[s\]
    /// on if given.
    Ramp { initial: f64, start: f64, slope: f64, stop: Option<f64> },
    /// A recorded table, linearly interpolated.
    Table(Table),
}

impl Waveform {
    /// v(t) (steps are right-continuous: the new value from tᵢ on).
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Waveform::Steps { initial, steps } => {
                let mut v = *initial;
                for &(ti, vi) in steps {
                    if ti <= t {
                        v = vi;
                    } else {
                        break;
                    }
                }
                v
            }
            Waveform::Ramp { initial, start, slope, stop } => {
                let te = stop.map_or(t, |s| t.min(s));
                if te <= *start { *initial } else { initial + slope * (te - start) }
            }
            Waveform::Table(tab) => tab.value(t),
        }
    }

    /// Input values at the start and end of the step [t0, t1]: for steps the right limit at t0
    /// and the left limit at t1 (so a jump on a sample time is a clean jump), otherwise v(t0),
    /// v(t1).
    fn segment(&self, t0: f64, t1: f64) -> (f64, f64) {
        match self {
            Waveform::Steps { .. } => {
                let eps = TIME_EPS.min((t1 - t0) / 4.0);
                (self.value(t0 + eps), self.value(t1 - eps))
            }
            _ => (self.value(t0), self.value(t1)),
        }
    }

    /// Checks finiteness and ordering.
    pub fn validate(&self) -> Result<(), SignalError> {
        let bad = |m: String| Err(SignalError::Invalid(m));
        match self {
            Waveform::Steps { initial, steps } => {
                if !initial.is_finite() {
                    return bad(format!("steps: initial value {initial} is not finite"));
                }
                for (i, &(t, v)) in steps.iter().enumerate() {
                    if !(t.is_finite() && v.is_finite()) {
                        return bad(format!("steps: point {i} ({t}, {v}) is not finite"));
                    }
                    if i > 0 && t < steps[i - 1].0 {
                        return bad(format!("steps: point {i} time {t} s is before the previous {} s", steps[i - 1].0));
                    }
                    if i > 0 && t == steps[i - 1].0 {
                        return bad(format!(
                            "steps: point {i}: a second step at {t} s (the first would never act): one step per time"
                        ));
                    }
                }
                Ok(())
            }
            Waveform::Ramp { initial, start, slope, stop } => {
                if !(initial.is_finite() && start.is_finite() && slope.is_finite()) {
                    return bad("ramp: initial, start and slope must be finite".into());
                }
                if let Some(s) = stop
                    && !(s.is_finite() && *s >= *start)
                {
                    return bad(format!("ramp: stop {s} s must be finite and ≥ start {start} s"));
                }
                Ok(())
            }
            Waveform::Table(_) => Ok(()),
        }
    }
}

/// A waveform through the prefilter: a stateful C⁴ reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Filtered {
    waveform: Waveform,
    filter: Prefilter,
    t: f64,
}

impl Filtered {
    /// At t = 0, the five-lag filter at rest at v(0).
    pub fn new(waveform: Waveform, omega: f64) -> Result<Self, SignalError> {
        Self::with_lags(waveform, omega, MIN_LAGS)
    }

    /// As [`Filtered::new`] with `lags` lags (r0..r_(lags−1)).
    pub fn with_lags(waveform: Waveform, omega: f64, lags: usize) -> Result<Self, SignalError> {
        waveform.validate()?;
        let v0 = waveform.segment(0.0, 1.0).0;
        Ok(Filtered { filter: Prefilter::with_lags(omega, v0, lags)?, waveform, t: 0.0 })
    }

    /// r0..r4 at `time()`.
    pub fn reference(&self) -> Reference {
        self.filter.reference()
    }

    /// r0, r1, … at `time()` (at most the filter's lags).
    #[inline]
    pub fn derivatives(&self, out: &mut [f64]) {
        self.filter.derivatives_inline(out)
    }

    /// Advances h \[s\] (exact for inputs linear over the step).
    pub fn advance(&mut self, h: f64) {
        if h <= 0.0 {
            return;
        }
        let (v0, v1) = self.waveform.segment(self.t, self.t + h);
        self.filter.advance(v0, v1, h);
        self.t += h;
    }

    /// Current time \[s\].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The unfiltered input.
    pub fn waveform(&self) -> &Waveform {
        &self.waveform
    }
}

// ---------------------------------------------------------------------------------------------
// Dither

/// Smooth excitation (law.md): white noise, held over each `hold` period, through five (or L)
/// first-order lags of corner ω; scaled so that r0 has the requested RMS in steady state.
/// Starts at rest (r0..r4 = 0 at t = 0); it reaches its steady RMS after ≈ 10/ω (33 ms at
/// 300 rad/s).
#[derive(Clone, Debug)]
pub struct Dither {
    filter: Prefilter,
    hold: f64,
    sigma_in: f64,
    w: f64,
    until_next: f64,
    rng: StdRng,
    t: f64,
    /// phi_coeffs(ω·dt, L) for the last sub-step length dt (dt, coefficients): the sub-steps are
    /// normally all equal to the hold period.
    phi_cache: (f64, [f64; MAX_LAGS]),
}

impl Dither {
    /// `rms` \[rad\] of r0 in steady state (law.md: 2e-3), `omega` [rad/s] of each lag (law.md:
    /// 300), `hold` \[s\] the period at which a new white-noise sample is drawn (the sample time),
    /// `seed` of its generator.
    pub fn new(rms: f64, omega: f64, hold: f64, seed: u64) -> Result<Self, SignalError> {
        Self::with_lags(rms, omega, hold, seed, MIN_LAGS)
    }

    /// As [`Dither::new`] through `lags` lags (r0..r_(lags−1)).
    pub fn with_lags(rms: f64, omega: f64, hold: f64, seed: u64, lags: usize) -> Result<Self, SignalError> {
        if !(rms.is_finite() && rms >= 0.0) {
            return Err(SignalError::Invalid(format!("dither RMS {rms} rad must be finite and ≥ 0")));
        }
        if !(hold.is_finite() && hold > 0.0) {
            return Err(SignalError::Invalid(format!("dither hold period {hold} s must be finite and > 0")));
        }
        let filter = Prefilter::with_lags(omega, 0.0, lags)?;
        let sigma_in = rms / stationary_gain(omega, hold, lags).sqrt();
        let mut rng = StdRng::seed_from_u64(seed);
        let z: f64 = rng.sample(StandardNormal);
        Ok(Dither {
            filter,
            hold,
            sigma_in,
            w: sigma_in * z,
            until_next: hold,
            rng,
            t: 0.0,
            phi_cache: (hold, phi_coeffs(omega * hold, lags)),
        })
    }

    /// Standard deviation of the white-noise input (held samples) that gives the RMS.
    pub fn input_sigma(&self) -> f64 {
        self.sigma_in
    }

    /// r0..r4 at `time()`.
    pub fn reference(&self) -> Reference {
        self.filter.reference()
    }

    /// r0, r1, … at `time()` (at most the filter's lags).
    #[inline]
    pub fn derivatives(&self, out: &mut [f64]) {
        self.filter.derivatives_inline(out)
    }

    /// Current time \[s\].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Advances h \[s\]; the noise sample changes every `hold` seconds whatever h is.
    pub fn advance(&mut self, h: f64) {
        if h <= 0.0 {
            return;
        }
        if h == self.until_next && h == self.phi_cache.0 {
            // The usual step: one whole hold period, the sample due at its end. What the loop
            // below does then, without the loop: dt = h, the cached coefficients, until_next
            // = 0, a new sample, until_next = 0 + hold = hold, rem = 0.
            self.filter.advance_hold_with(self.w, &self.phi_cache.1);
            let z: f64 = self.rng.sample(StandardNormal);
            self.w = self.sigma_in * z;
            self.until_next = self.hold;
            self.t += h;
            return;
        }
        let mut rem = h;
        loop {
            let dt = rem.min(self.until_next);
            if dt > 0.0 {
                if self.phi_cache.0 != dt {
                    self.phi_cache = (dt, phi_coeffs(self.filter.omega * dt, self.filter.lags));
                }
                self.filter.advance_hold_with(self.w, &self.phi_cache.1);
            }
            rem -= dt;
            self.until_next -= dt;
            if self.until_next <= TIME_EPS * 1e-3 {
                let z: f64 = self.rng.sample(StandardNormal);
                self.w = self.sigma_in * z;
                self.until_next += self.hold;
            }
            if rem <= TIME_EPS * 1e-3 {
                break;
            }
        }
        self.t += h;
    }
}

/// Steady-state variance of r0 at the sample instants for unit-variance input samples held
/// over `hold` through `lags` lags: P = Φ P Φᵀ + Γ Γᵀ, Γ = (I − Φ)·1, solved by doubling; returns
/// P\[L−1\]\[L−1\].
fn stationary_gain(omega: f64, hold: f64, lags: usize) -> f64 {
    type M = [[f64; MAX_LAGS]; MAX_LAGS];
    let l = lags;
    let c = phi_coeffs(omega * hold, l);
    let mut a: M = [[0.0; MAX_LAGS]; MAX_LAGS];
    for (k, row) in a.iter_mut().enumerate().take(l) {
        for (j, v) in row.iter_mut().enumerate().take(k + 1) {
            *v = c[k - j];
        }
    }
    let g: [f64; MAX_LAGS] =
        std::array::from_fn(|k| if k < l { 1.0 - (0..=k).map(|j| a[k][j]).sum::<f64>() } else { 0.0 });
    let mul = |x: &M, y: &M| -> M {
        std::array::from_fn(|i| std::array::from_fn(|j| (0..l).map(|k| x[i][k] * y[k][j]).sum()))
    };
    let tr = |x: &M| -> M { std::array::from_fn(|i| std::array::from_fn(|j| x[j][i])) };
    let mut p: M = std::array::from_fn(|i| std::array::from_fn(|j| g[i] * g[j]));
    // doubling: P_{k+1} = P_k + A_k P_k A_kᵀ, A_{k+1} = A_k²
    for _ in 0..64 {
        let apa = mul(&mul(&a, &p), &tr(&a));
        let mut done = true;
        for i in 0..l {
            for j in 0..l {
                if apa[i][j].abs() > 1e-17 * p[i][j].abs() {
                    done = false;
                }
                p[i][j] += apa[i][j];
            }
        }
        a = mul(&a, &a);
        if done {
            break;
        }
    }
    p[l - 1][l - 1]
}

// ---------------------------------------------------------------------------------------------
// The reference a run uses

/// The smooth part of a reference.
#[derive(Clone, Debug, PartialEq)]
pub enum Base {
    /// Analytic sine.
    Sine(Sine),
    /// A waveform through the prefilter.
    Filtered(Filtered),
}

/// Base reference plus optional dither: what the controller reads at each sample.
/// Use: `reference()` at the current sample, then `advance(h)`.
#[derive(Clone, Debug)]
pub struct ReferenceGenerator {
    base: Base,
    /// A sine added from its onset on (motion after a rest).
    then: Option<FadedSine>,
    dither: Option<Dither>,
    /// [`Sine::factors`] of a sine base (they do not change with t).
    sine_factors: Option<(f64, [f64; MAX_LAGS])>,
    /// (sin, cos) of a sine base's phase at `t`, advanced by rotation.
    phasor: Phasor,
    t: f64,
    t_comp: f64,
}

/// (sin θ, cos θ) of the phase θ = ω·t + φ of a sine reference, carried from sample to sample by
/// a rotation through ω·h (four products) instead of a `sin_cos` per sample, and recomputed
/// exactly every [`Phasor::RESYNC`] samples and whenever h changes: the rounding the rotations
/// accumulate in between (a random walk of ≈ 1 ulp a step) stays within ≈ 1e-14 relative.
#[derive(Clone, Copy, Debug, Default)]
struct Phasor {
    sc: [f64; 2],
    /// The step the rotation is for, and (sin, cos) of ω·h.
    h: f64,
    rot: [f64; 2],
    /// Rotations left before the next exact recomputation.
    left: u32,
}

impl Phasor {
    const RESYNC: u32 = 64;

    fn exact(w: f64, phase: f64, t: f64) -> Self {
        Phasor { sc: (w * t + phase).sin_cos().into(), h: 0.0, rot: [0.0, 1.0], left: 0 }
    }

    /// The phase at t = t_prev + h (`t` as the generator summed it).
    #[inline]
    fn advance(&mut self, w: f64, phase: f64, h: f64, t: f64) {
        if self.left > 0 && h == self.h {
            let [s, c] = self.sc;
            let [sh, ch] = self.rot;
            self.sc = [s * ch + c * sh, c * ch - s * sh];
            self.left -= 1;
        } else {
            if h != self.h {
                self.rot = (w * h).sin_cos().into();
                self.h = h;
            }
            self.sc = (w * t + phase).sin_cos().into();
            self.left = Self::RESYNC - 1;
        }
    }
}

impl ReferenceGenerator {
    /// Starts at t = 0.
    pub fn new(base: Base, dither: Option<Dither>) -> Self {
        let sine_factors = match &base {
            Base::Sine(s) => Some(s.factors()),
            Base::Filtered(_) => None,
        };
        let phasor = match (&base, &sine_factors) {
            (Base::Sine(s), Some((w, _))) => Phasor::exact(*w, s.phase, 0.0),
            _ => Phasor::default(),
        };
        ReferenceGenerator { base, then: None, dither, sine_factors, phasor, t: 0.0, t_comp: 0.0 }
    }

    /// Adds a sine from its onset on (see [`FadedSine`]).
    pub fn with_sine(mut self, sine: FadedSine) -> Self {
        self.then = Some(sine);
        self
    }

    /// r0..r4 at `time()` (base + dither).
    pub fn reference(&self) -> Reference {
        let mut b = match &self.base {
            Base::Sine(s) => s.at(self.t),
            Base::Filtered(f) => f.reference(),
        };
        if let Some(s) = &self.then {
            b = add(b, s.at(self.t));
        }
        match &self.dither {
            Some(d) => add(b, d.reference()),
            None => b,
        }
    }

    /// Writes r0..r(count−1) through `set(k, value)`; `count` ≤ the generator's lags (5, or n + 1
    /// from [`lags_for`]).
    #[inline]
    pub fn fill(&self, set: impl FnMut(usize, f64), count: usize) {
        // `count` as a constant (a caller's is the model's order + 1): the loops over the
        // derivatives unrolled, the same operations.
        match count {
            1 => self.fill_sized::<1>(set),
            2 => self.fill_sized::<2>(set),
            3 => self.fill_sized::<3>(set),
            4 => self.fill_sized::<4>(set),
            5 => self.fill_sized::<5>(set),
            6 => self.fill_sized::<6>(set),
            7 => self.fill_sized::<7>(set),
            8 => self.fill_sized::<8>(set),
            9 => self.fill_sized::<9>(set),
            10 => self.fill_sized::<10>(set),
            _ => self.fill_any(set, count),
        }
    }

    /// [`Self::fill`] for `count` = C.
    #[inline(always)]
    fn fill_sized<const C: usize>(&self, mut set: impl FnMut(usize, f64)) {
        if self.lags() < C {
            return self.fill_any(set, C);
        }
        let mut r = [0.0; C];
        self.derivatives_inline(&mut r);
        for (k, v) in r.iter().enumerate() {
            set(k, *v);
        }
    }

    fn fill_any(&self, mut set: impl FnMut(usize, f64), count: usize) {
        let mut r = [0.0; MAX_LAGS];
        let n = count.min(self.lags());
        self.derivatives(&mut r[..n]);
        for (k, v) in r.iter().enumerate().take(n) {
            set(k, *v);
        }
    }

    /// r0, r1, … at `time()` (base + dither) into `out`, at most [`Self::lags`] values.
    pub fn derivatives(&self, out: &mut [f64]) {
        self.derivatives_inline(out)
    }

    /// [`Self::derivatives`], inlined (unrolled where `out` has a constant length).
    #[inline(always)]
    fn derivatives_inline(&self, out: &mut [f64]) {
        match (&self.base, &self.sine_factors) {
            (Base::Sine(s), Some((_, m))) if out.len() <= MAX_LAGS => s.derivatives_from(m, self.phasor.sc, out),
            (Base::Sine(s), _) => s.derivatives(self.t, out),
            (Base::Filtered(f), _) => f.filter.derivatives_inline(out),
        }
        // The later sine has r0..r4 only: a scenario asking for more with it is refused at load.
        if let Some(s) = &self.then {
            let r = s.at(self.t);
            for (k, o) in out.iter_mut().enumerate().take(5) {
                *o += controller::Vector::get(&r, k);
            }
        }
        if let Some(d) = &self.dither {
            let mut r = [0.0; MAX_LAGS];
            let n = out.len().min(MAX_LAGS);
            d.filter.derivatives_inline(&mut r[..n]);
            for (o, v) in out.iter_mut().zip(&r[..n]) {
                *o += v;
            }
        }
    }

    /// Derivatives the generator gives (r0..r_(lags−1)): the prefilter's and dither's lags.
    #[inline]
    pub fn lags(&self) -> usize {
        let base = match &self.base {
            Base::Sine(_) => MAX_LAGS,
            Base::Filtered(f) => f.filter.lags(),
        };
        self.dither.as_ref().map_or(base, |d| base.min(d.filter.lags()))
    }

    /// The dither part alone at `time()` (zero without dither).
    pub fn dither(&self) -> Reference {
        self.dither.as_ref().map(|d| d.reference()).unwrap_or_default()
    }

    /// Advances h \[s\].
    pub fn advance(&mut self, h: f64) {
        if let Base::Filtered(f) = &mut self.base {
            f.advance(h);
        }
        if let Some(d) = &mut self.dither {
            d.advance(h);
        }
        let y = h - self.t_comp;
        let s = self.t + y;
        self.t_comp = (s - self.t) - y;
        self.t = s;
        if let (Base::Sine(sine), Some((w, _))) = (&self.base, &self.sine_factors) {
            self.phasor.advance(*w, sine.phase, h, self.t);
        }
    }

    /// Current time \[s\].
    pub fn time(&self) -> f64 {
        self.t
    }
}
