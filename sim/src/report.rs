//! Metrics of one closed-loop run (`report.json`) and the side-by-side table against the paper.
//!
//! Owns [`Report::compute`] (a pure function of the logged [`Sample`]s, the load-step time and a
//! [`ReportConfig`]) and [`table`]. It does not run anything, read scenarios or draw figures.
//!
//! # Definitions (as implemented)
//! Notation: t0 and t_end are the first and last logged times, ts the load-step time, W the
//! `window` (default 1 s), |·| the absolute value. Times are compared with a tolerance of
//! [`TIME_EPS`] (1e-9 s) so that a sample logged at `k·h` counts as "at" a window edge computed
//! in floating point. "Before the step" means t < ts, "after" means t ≥ ts; with no step
//! everything is "before". Windows: `[a, b)` holds a−ε ≤ t < b−ε, `[a, b]` holds a−ε ≤ t ≤ b+ε.
//!
//! * **Convergence time** of each parameter p (seconds since t0): consider the samples before the
//!   step (the whole run if there is none). It is `t_k − t0` for the first sample k such that
//!   every sample from k to the last sample before the step has |p̂ − p| ≤ band·|p| (band = 5 %,
//!   p the truth logged in that same sample). `None` if the last sample before the step is out of
//!   the band (never converged, or left the band again). A non-finite estimate is out of band.
//!   A zero truth makes the band zero-width (exact equality needed).
//! * **Reconvergence after the step** (seconds since ts): the same rule over the samples t ≥ ts,
//!   against the truth in force then (e.g. wc ×10). `None` without a step.
//! * **max |e1| after the step**: over `[ts, ts + W]`, with the time it happens.
//! * **Pre-step maximum**: max |e1| over `[ts − W, ts)` (the W seconds before the step).
//! * **Recovery time** (seconds since ts): let P = max |e1| over `[ts, t_end]` (the whole
//!   post-step log) and threshold = max(pre-step maximum, `recovery_fraction`·P) (10 %). It is
//!   `t_r − ts` for the first sample time t_r ≥ ts such that every sample in `[t_r, t_r + hold]`
//!   (hold = 0.5 s) has |e1| ≤ threshold and the log reaches t_r + hold (some sample at or after
//!   it). `None` if that never happens, or without a step. Zero means |e1| never rose above the
//!   threshold (e.g. the step did nothing visible over the pre-step error).
//! * **u peak after / before the step**: the signed u of the sample with the largest |u| in
//!   `[ts, ts + W]` / `[ts − W, ts)` (first one on a tie).
//! * **RMS e1 before the step**: sqrt(mean of e1²) over the samples in `[t0 + transient, ts)`
//!   (transient = 1 s: the initial transient is excluded); with no step over
//!   `[t0 + transient, t_end]`. **RMS e1 after the step**: over `[ts, t_end]` (step response
//!   included). Sample means: uniform logging is assumed.
//! * **max |e1| overall** and **max |u|**: over every sample.
//! * **Saturation fraction**: the share of all samples with |u| ≥ u_limit·(1 − 1e-9) (u_limit =
//!   10 V): near 1 means chatter between the limits or a lost loop.
//! * **min D** and the number of samples with D ≤ 0 (the law's singularity, law.md).
//!
//! Non-finite values: maxima, peaks and RMS are taken over the finite values only (an RMS window
//! with no finite value gives `None`); `nonfinite_samples` counts the samples with any
//! non-finite field and `first_nonfinite_t` says when the first one was logged, so a run that
//! blew up is flagged rather than hidden. Non-finite or decreasing times are errors.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use crate::record::{Layout, Sample};

/// Tolerance used when comparing a sample time with a window edge \[s\].
pub const TIME_EPS: f64 = 1e-9;

/// The paper's reported figures (Kaddissi et al. 2011, §V, Figs. 4–9).
pub mod paper {
    /// "convergence is reached in roughly 1 s" \[s\].
    pub const CONVERGENCE_TIME: f64 = 1.0;
    /// "maximum error around 1/40 π rad" after the step \[rad\].
    pub const MAX_E1_AFTER_STEP: f64 = std::f64::consts::PI / 40.0;
    /// "the desired position is once more attained quite in only 0.07 s" \[s\].
    pub const RECOVERY_TIME: f64 = 0.07;
    /// "the peak of voltage (−0.34 V) in the control signal, due to the load increase" \[V\].
    pub const U_PEAK_AFTER_STEP: f64 = -0.34;
    /// The parameters the paper reports on (its Figs. 5–7).
    pub const PARAMS: [&str; 6] = ["wa", "wb", "wc", "pa", "pb", "pc"];
}

/// Knobs of the metric definitions (see the module doc). `Default` is the documented set.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReportConfig {
    /// Relative convergence band (0.05 = ±5 % of the truth).
    pub band: f64,
    /// Window W before and after the step for the pre-step maximum, max |e1| and u peaks \[s\].
    pub window: f64,
    /// Initial transient excluded from the pre-step RMS \[s\].
    pub transient: f64,
    /// How long |e1| must stay under the threshold to count as recovered \[s\].
    pub hold: f64,
    /// Fraction of the post-step peak used in the recovery threshold.
    pub recovery_fraction: f64,
    /// Valve command limit \[V\].
    pub u_limit: f64,
}

impl Default for ReportConfig {
    fn default() -> Self {
        Self { band: 0.05, window: 1.0, transient: 1.0, hold: 0.5, recovery_fraction: 0.1, u_limit: 10.0 }
    }
}

/// One optional duration per identified parameter \[s\], by the model's names (serialised as
/// a JSON object in the model's order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamTimes(pub Vec<(String, Option<f64>)>);

impl Serialize for ParamTimes {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

impl ParamTimes {
    /// The time of parameter `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|(n, _)| n == name).and_then(|x| x.1)
    }
    /// The time of the k-th parameter.
    pub fn at(&self, k: usize) -> Option<f64> {
        self.0.get(k).and_then(|x| x.1)
    }
    /// The largest, `None` if any is `None` (the time all parameters have converged); `None`
    /// without parameters too (there is no such time).
    pub fn all(&self) -> Option<f64> {
        if self.0.is_empty() {
            return None;
        }
        self.0.iter().try_fold(f64::NEG_INFINITY, |m, (_, v)| v.map(|v| m.max(v)))
    }
}

/// The metrics of one run; serialised as `report.json`. Field docs give units; the module doc
/// gives the exact definitions.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The model's name, and the units of e1 and u from its docs (`[rad]`, `[V]`; "" if none).
    pub model: String,
    pub e1_unit: String,
    pub u_unit: String,
    /// Whether the model estimates the paper's parameters: then the table shows the paper's
    /// figures beside the run's.
    pub paper_model: bool,
    /// Number of samples.
    pub n_samples: usize,
    /// First logged time \[s\].
    pub t_start: f64,
    /// Last logged time \[s\].
    pub t_end: f64,
    /// Load-step time the metrics were computed for \[s\].
    pub step_time: Option<f64>,
    /// The definitions' knobs used.
    pub config: ReportConfig,
    /// Samples with any non-finite field.
    pub nonfinite_samples: usize,
    /// Time of the first sample with a non-finite field \[s\].
    pub first_nonfinite_t: Option<f64>,
    /// Convergence time into ±band of the truth, before the step [s since t_start].
    pub convergence_time: ParamTimes,
    /// Convergence time into ±band of the new truth, after the step [s since step].
    pub reconvergence_after_step: Option<ParamTimes>,
    /// max |e1| over the whole run \[rad\].
    pub max_abs_e1: Option<f64>,
    /// When max |e1| happens \[s\].
    pub t_max_abs_e1: Option<f64>,
    /// max |e1| in [ts, ts + W] \[rad\].
    pub max_abs_e1_after_step: Option<f64>,
    /// When it happens \[s\].
    pub t_max_abs_e1_after_step: Option<f64>,
    /// max |e1| in [ts − W, ts) \[rad\].
    pub pre_step_max_abs_e1: Option<f64>,
    /// max |e1| over [ts, t_end] \[rad\].
    pub post_step_peak_abs_e1: Option<f64>,
    /// max(pre-step maximum, recovery_fraction · post-step peak) \[rad\].
    pub recovery_threshold: Option<f64>,
    /// Recovery time [s since step].
    pub recovery_time: Option<f64>,
    /// Signed u at the largest |u| in [ts, ts + W] \[V\].
    pub u_peak_after_step: Option<f64>,
    /// Signed u at the largest |u| in [ts − W, ts) \[V\].
    pub u_peak_before_step: Option<f64>,
    /// RMS e1 over [t0 + transient, ts) (or to t_end without a step) \[rad\].
    pub rms_e1_before_step: Option<f64>,
    /// RMS e1 over [ts, t_end] \[rad\].
    pub rms_e1_after_step: Option<f64>,
    /// max |u| over the run \[V\].
    pub max_abs_u: Option<f64>,
    /// Fraction of samples with |u| at the limit.
    pub saturation_fraction: f64,
    /// Smallest D over the run.
    pub d_min: Option<f64>,
    /// Number of samples with D ≤ 0.
    pub d_nonpositive_samples: usize,
}

/// Why a report cannot be computed or written.
#[derive(Debug)]
pub enum ReportError {
    /// No samples.
    Empty,
    /// A sample's time is NaN or infinite.
    NonFiniteTime { index: usize, t: f64 },
    /// Time goes backwards between two samples.
    TimeDecreasing { index: usize, t_prev: f64, t: f64 },
    /// The step time is not finite or lies outside [t_start, t_end].
    StepOutsideRun { step_time: f64, t_start: f64, t_end: f64 },
    /// A `ReportConfig` field is out of its domain.
    BadConfig { field: &'static str, value: f64, rule: &'static str },
    /// Serialising or writing `report.json` failed.
    Write { path: String, message: String },
}

impl fmt::Display for ReportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "no samples to report on"),
            Self::NonFiniteTime { index, t } => write!(f, "sample {index}: time {t} is not finite"),
            Self::TimeDecreasing { index, t_prev, t } => {
                write!(f, "sample {index}: time {t} s is before the previous sample's {t_prev} s")
            }
            Self::StepOutsideRun { step_time, t_start, t_end } => {
                write!(f, "load step at {step_time} s is outside the logged run [{t_start}, {t_end}] s")
            }
            Self::BadConfig { field, value, rule } => {
                write!(f, "report config: {field} = {value} must be {rule}")
            }
            Self::Write { path, message } => write!(f, "{path}: {message}"),
        }
    }
}

impl std::error::Error for ReportError {}

/// Largest |v| over finite values, with its time and signed value: (t, v).
fn peak(iter: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    for (t, v) in iter {
        if v.is_finite() && best.is_none_or(|(_, b)| v.abs() > b.abs()) {
            best = Some((t, v));
        }
    }
    best
}

fn rms(iter: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut n, mut s) = (0usize, 0.0f64);
    for v in iter.filter(|v| v.is_finite()) {
        n += 1;
        s += v * v;
    }
    (n > 0).then(|| (s / n as f64).sqrt())
}

/// Convergence of estimate `k` over `seg`, as `t − origin`.
fn convergence(seg: &[Sample], k: usize, band: f64, origin: f64) -> Option<f64> {
    let inside = |s: &Sample| {
        let (h, p) = (s.hat[k], s.truth[k]);
        (h - p).abs() <= band * p.abs()
    };
    let first_ok = match seg.iter().rposition(|s| !inside(s)) {
        None => 0,
        Some(i) => i + 1,
    };
    seg.get(first_ok).map(|s| s.t - origin)
}

fn row_is_finite(s: &Sample) -> bool {
    s.to_row().iter().all(|v| v.is_finite())
}

impl Report {
    /// Computes the metrics of a run. `step_time` is the load-step instant (None: no step).
    pub fn compute(
        layout: &Layout,
        samples: &[Sample],
        step_time: Option<f64>,
        config: &ReportConfig,
    ) -> Result<Self, ReportError> {
        let c = *config;
        for (field, value, rule) in [
            ("band", c.band, "finite and ≥ 0"),
            ("window", c.window, "finite and > 0"),
            ("transient", c.transient, "finite and ≥ 0"),
            ("hold", c.hold, "finite and ≥ 0"),
            ("recovery_fraction", c.recovery_fraction, "finite and ≥ 0"),
            ("u_limit", c.u_limit, "finite and > 0"),
        ] {
            let strict = rule.contains("> 0");
            if !value.is_finite() || value < 0.0 || (strict && value == 0.0) {
                return Err(ReportError::BadConfig { field, value, rule });
            }
        }
        let first = samples.first().ok_or(ReportError::Empty)?;
        for (index, s) in samples.iter().enumerate() {
            if !s.t.is_finite() {
                return Err(ReportError::NonFiniteTime { index, t: s.t });
            }
            if index > 0 && s.t < samples[index - 1].t {
                return Err(ReportError::TimeDecreasing { index, t_prev: samples[index - 1].t, t: s.t });
            }
        }
        let (t0, t_end) = (first.t, samples[samples.len() - 1].t);
        if let Some(ts) = step_time
            && (!ts.is_finite() || ts < t0 - TIME_EPS || ts > t_end + TIME_EPS)
        {
            return Err(ReportError::StepOutsideRun { step_time: ts, t_start: t0, t_end });
        }
        let eps = TIME_EPS;
        // Index of the first sample at or after time a (samples are sorted).
        let lower = |a: f64| samples.partition_point(|s| s.t < a - eps);
        // Samples in [a, b).
        let half_open = |a: f64, b: f64| &samples[lower(a)..lower(b).max(lower(a))];
        // Samples in [a, b].
        let closed = |a: f64, b: f64| {
            let hi = samples.partition_point(|s| s.t <= b + eps);
            &samples[lower(a)..hi.max(lower(a))]
        };

        let nonfinite: Vec<&Sample> = samples.iter().filter(|s| !row_is_finite(s)).collect();
        let overall = peak(samples.iter().map(|s| (s.t, s.e1)));

        let (before, after) = match step_time {
            Some(ts) => samples.split_at(lower(ts)),
            None => (samples, &samples[samples.len()..]),
        };
        let times = |seg: &[Sample], origin: f64| {
            ParamTimes(
                layout
                    .params
                    .iter()
                    .enumerate()
                    .map(|(k, n)| (n.clone(), convergence(seg, k, c.band, origin)))
                    .collect(),
            )
        };
        let convergence_time = times(before, t0);

        let rms_before = {
            let a = t0 + c.transient;
            match step_time {
                Some(ts) => rms(half_open(a, ts).iter().map(|s| s.e1)),
                None => rms(closed(a, t_end).iter().map(|s| s.e1)),
            }
        };

        let mut r = Report {
            model: layout.model.clone(),
            e1_unit: layout.e1_unit(),
            u_unit: layout.u_unit(),
            paper_model: layout.paper_model(),
            n_samples: samples.len(),
            t_start: t0,
            t_end,
            step_time,
            config: c,
            nonfinite_samples: nonfinite.len(),
            first_nonfinite_t: nonfinite.first().map(|s| s.t),
            convergence_time,
            reconvergence_after_step: None,
            max_abs_e1: overall.map(|(_, v)| v.abs()),
            t_max_abs_e1: overall.map(|(t, _)| t),
            max_abs_e1_after_step: None,
            t_max_abs_e1_after_step: None,
            pre_step_max_abs_e1: None,
            post_step_peak_abs_e1: None,
            recovery_threshold: None,
            recovery_time: None,
            u_peak_after_step: None,
            u_peak_before_step: None,
            rms_e1_before_step: rms_before,
            rms_e1_after_step: None,
            max_abs_u: peak(samples.iter().map(|s| (s.t, s.u))).map(|(_, v)| v.abs()),
            saturation_fraction: samples.iter().filter(|s| s.u.abs() >= c.u_limit * (1.0 - 1e-9)).count() as f64
                / samples.len() as f64,
            d_min: samples.iter().map(|s| s.d).filter(|d| d.is_finite()).reduce(f64::min),
            d_nonpositive_samples: samples.iter().filter(|s| s.d <= 0.0).count(),
        };

        let Some(ts) = step_time else { return Ok(r) };
        r.reconvergence_after_step = Some(times(after, ts));
        let post_w = closed(ts, ts + c.window);
        let pre_w = half_open(ts - c.window, ts);
        let pk = peak(post_w.iter().map(|s| (s.t, s.e1)));
        r.max_abs_e1_after_step = pk.map(|(_, v)| v.abs());
        r.t_max_abs_e1_after_step = pk.map(|(t, _)| t);
        r.pre_step_max_abs_e1 = peak(pre_w.iter().map(|s| (s.t, s.e1))).map(|(_, v)| v.abs());
        r.u_peak_after_step = peak(post_w.iter().map(|s| (s.t, s.u))).map(|(_, v)| v);
        r.u_peak_before_step = peak(pre_w.iter().map(|s| (s.t, s.u))).map(|(_, v)| v);
        r.rms_e1_after_step = rms(after.iter().map(|s| s.e1));
        r.post_step_peak_abs_e1 = peak(after.iter().map(|s| (s.t, s.e1))).map(|(_, v)| v.abs());
        if let Some(p) = r.post_step_peak_abs_e1 {
            let thr = r.pre_step_max_abs_e1.unwrap_or(0.0).max(c.recovery_fraction * p);
            r.recovery_threshold = Some(thr);
            r.recovery_time = recovery(after, thr, c.hold).map(|t| t - ts);
        }
        Ok(r)
    }

    /// The report as pretty JSON (non-finite numbers become `null`).
    pub fn to_json(&self) -> Result<String, ReportError> {
        serde_json::to_string_pretty(self)
            .map_err(|e| ReportError::Write { path: "<json>".into(), message: e.to_string() })
    }

    /// Writes the report as `report.json` (pretty JSON) to `path`.
    pub fn write_json(&self, path: impl AsRef<Path>) -> Result<(), ReportError> {
        let path = path.as_ref();
        let mut text = self.to_json()?;
        text.push('\n');
        std::fs::write(path, text)
            .map_err(|e| ReportError::Write { path: path.display().to_string(), message: e.to_string() })
    }
}

/// First sample time t_r in `seg` such that every sample in [t_r, t_r + hold] has
/// |e1| ≤ thr and the log reaches t_r + hold.
fn recovery(seg: &[Sample], thr: f64, hold: f64) -> Option<f64> {
    let mut cand: Option<f64> = None;
    for s in seg {
        if let Some(tc) = cand {
            // The window [tc, tc + hold] is over and held.
            if s.t > tc + hold + TIME_EPS {
                return Some(tc);
            }
        }
        let under = s.e1.abs() <= thr; // false for NaN
        if !under {
            cand = None;
            continue;
        }
        let tc = *cand.get_or_insert(s.t);
        if s.t >= tc + hold - TIME_EPS {
            return Some(tc);
        }
    }
    None
}

/// Formats a number with about four significant digits; "—" for `None`.
pub fn fmt_num(v: Option<f64>) -> String {
    match v {
        None => "—".to_string(),
        Some(0.0) => "0".to_string(),
        Some(v) if !v.is_finite() => format!("{v}"),
        Some(v) => {
            let a = v.abs();
            if (1e-3..1e5).contains(&a) {
                let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
                format!("{v:.decimals$}")
            } else {
                format!("{v:.3e}")
            }
        }
    }
}

/// `10 V` from a limit and a unit `[V]` (the bare number without a unit).
fn limit_text(limit: f64, unit: &str) -> String {
    let u = unit.trim_start_matches('[').trim_end_matches(']');
    if u.is_empty() { format!("{limit}") } else { format!("{limit} {u}") }
}

/// A Markdown table (aligned, also readable as plain text) of each run's metrics next to the
/// paper's reported figures, followed by the window definitions of the first run's config.
pub fn table(runs: &[(&str, &Report)]) -> String {
    let c = runs.first().map(|(_, r)| r.config).unwrap_or_default();
    // Config values are short decimals: plain Display ("1", "0.5", "5").
    let w = format!("{}", c.window);
    let mut rows: Vec<(String, String, Vec<String>)> = Vec::new();
    let mut add = |label: String, paper: &str, f: &dyn Fn(&Report) -> String| {
        rows.push((label, paper.to_string(), runs.iter().map(|(_, r)| f(r)).collect()));
    };
    let band = format!("{}", (c.band * 100.0 * 1e9).round() / 1e9);
    // Rows by the parameter names of the first run (the runs of one table share a model).
    let names: Vec<String> =
        runs.first().map(|(_, r)| r.convergence_time.0.iter().map(|(n, _)| n.clone()).collect()).unwrap_or_default();
    for name in &names {
        let paper = if paper::PARAMS.contains(&name.as_str()) { "≈ 1 (all)" } else { "—" };
        add(format!("{name} into ±{band} % before step [s]"), paper, &|r| fmt_num(r.convergence_time.get(name)));
    }
    if names.is_empty() {
        // Nothing to converge: a time here would be vacuous (it printed −inf).
        add("estimated parameters".to_string(), "—", &|_| "none (the model estimates none)".to_string());
    } else {
        let all = if names.len() == 6 { "all six".to_string() } else { format!("all {}", names.len()) };
        add(format!("{all} into ±{band} % before step [s]"), "≈ 1", &|r| fmt_num(r.convergence_time.all()));
    }
    let after_paper = ["returns to its value", "settles higher", "→ ×10 (2 → 20)", "similar", "similar", "similar"];
    for name in &names {
        let paper = paper::PARAMS.iter().position(|p| p == name).map_or("—", |k| after_paper[k]);
        add(format!("{name} back in ±{band} % after step [s from step]"), paper, &|r| {
            fmt_num(r.reconvergence_after_step.as_ref().and_then(|p| p.get(name)))
        });
    }
    // Units from the model's docs (the first state's for e1, the input's for u).
    let first = runs.first().map(|(_, r)| *r);
    let unit = |u: Option<&String>| u.filter(|u| !u.is_empty()).map(|u| format!(" {u}")).unwrap_or_default();
    let e1u = unit(first.map(|r| &r.e1_unit));
    let uu = unit(first.map(|r| &r.u_unit));
    // Absolute values are written abs(·): a '|' would split a Markdown cell.
    add(format!("max abs(e1) in {w} s after step{e1u}"), "≈ π/40 ≈ 0.0785", &|r| fmt_num(r.max_abs_e1_after_step));
    add(format!("max abs(e1) in {w} s before step{e1u}"), "—", &|r| fmt_num(r.pre_step_max_abs_e1));
    add(format!("recovery threshold{e1u}"), "—", &|r| fmt_num(r.recovery_threshold));
    add("recovery time [s]".into(), "0.07", &|r| fmt_num(r.recovery_time));
    add(format!("u peak in {w} s after step{uu}"), "−0.34", &|r| fmt_num(r.u_peak_after_step));
    add(format!("u peak in {w} s before step{uu}"), "—", &|r| fmt_num(r.u_peak_before_step));
    add(format!("RMS e1 before step, from t0+{} s{e1u}", c.transient), "—", &|r| fmt_num(r.rms_e1_before_step));
    add(format!("RMS e1 after step{e1u}"), "—", &|r| fmt_num(r.rms_e1_after_step));
    add(format!("max abs(e1) overall{e1u}"), "non-adaptive: tracking lost", &|r| fmt_num(r.max_abs_e1));
    add(format!("max abs(u){uu}"), "—", &|r| fmt_num(r.max_abs_u));
    let limit = limit_text(c.u_limit, first.map_or("", |r| r.u_unit.as_str()));
    add(format!("u at ±{limit} limit [% of samples]"), "non-adaptive: saturated", &|r| {
        fmt_num(Some(100.0 * r.saturation_fraction))
    });
    add("min D".into(), "—", &|r| fmt_num(r.d_min));
    add("samples with D ≤ 0".into(), "—", &|r| r.d_nonpositive_samples.to_string());
    add("first non-finite sample [s]".into(), "—", &|r| fmt_num(r.first_nonfinite_t));
    add("samples / span [s]".into(), "0.1 ms sampling", &|r| {
        format!("{} / {}", r.n_samples, fmt_num(Some(r.t_end - r.t_start)))
    });

    // The paper's figures describe the paper's model only: another model's table has no such column.
    let paper_column = first.is_some_and(|r| r.paper_model);
    let mut header = vec!["metric".to_string(), "paper".to_string()];
    header.extend(runs.iter().map(|(n, _)| n.to_string()));
    if !paper_column {
        header.remove(1);
    }
    let left = if paper_column { 2 } else { 1 };
    // Each row's cells: the label, the paper's figure if shown, the runs' values.
    let cells_of = |label: &'_ str, paper: &'_ str, vals: &[String]| -> Vec<String> {
        let mut c = vec![label.to_string()];
        if paper_column {
            c.push(paper.to_string());
        }
        c.extend(vals.iter().cloned());
        c
    };
    let body: Vec<Vec<String>> = rows.iter().map(|(l, p, v)| cells_of(l, p, v)).collect();
    let ncol = header.len();
    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for row in &body {
        for (i, cell) in row.iter().enumerate() {
            widths[i] = widths[i].max(cell.chars().count());
        }
    }
    let line = |cells: &[String]| {
        let mut s = String::from("|");
        for (i, cell) in cells.iter().enumerate() {
            let pad = widths[i] - cell.chars().count();
            if i < left {
                s += &format!(" {cell}{} |", " ".repeat(pad));
            } else {
                s += &format!(" {}{cell} |", " ".repeat(pad));
            }
        }
        s.push('\n');
        s
    };
    let mut out = line(&header);
    out.push('|');
    for (i, wd) in widths.iter().enumerate().take(ncol) {
        let dashes = "-".repeat(*wd);
        out += &if i < left { format!(" {dashes} |") } else { format!(" {}: |", &dashes[..wd - 1]) };
    }
    out.push('\n');
    for row in &body {
        out += &line(row);
    }
    out += &format!(
        "\nWindows: convergence = first time the estimate enters ±{band} % of the truth and stays until the \
         step (or the end); max abs(e1) and u peak after the step over [ts, ts+{w}] s; pre-step max over \
         [ts−{w}, ts) s; recovery = until abs(e1) ≤ max(pre-step max, {} × post-step peak) for {} s; RMS \
         before over [t0+{}, ts) s, after over [ts, end].{}\n",
        c.recovery_fraction,
        c.hold,
        c.transient,
        if paper_column { " Paper: Kaddissi et al. 2011, Figs. 4–9." } else { "" },
    );
    out
}

// =============================================================================================
// Run health

/// A run whose law evaluations are unusable (status not `ok`: the valve got the neutral command)
/// in more than this share of the control periods is **meaningless**: `ehs run` writes its
/// outputs, says why and exits with status 3.
pub const MEANINGLESS_LAW_FAILURES: f64 = 0.5;
/// Above this share of unusable law evaluations the report warns (the run still counts).
pub const WARN_LAW_FAILURES: f64 = 0.01;
/// Above this share of periods with a limit active the report warns (saturated or lost loop).
pub const WARN_LIMITS_ACTIVE: f64 = 0.9;
/// Above this share of its samples rejected, the report warns that the identifier did not learn.
pub const WARN_IDENTIFIER_SKIPPED: f64 = 0.5;

/// Share of the control periods by law status (`report.json` → `health.law`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LawShares {
    pub ok: f64,
    pub singular_d: f64,
    pub sqrt_domain: f64,
    pub non_finite: f64,
}

/// How usable a run's numbers are (`report.json` → `health`), from the run's counters and its
/// samples: the shares of unusable law evaluations by status, of periods with a limit active
/// or infeasible, and the samples whose plant state, truth, estimates, reference or applied
/// command is not finite (the raw law output u_law and D may be NaN where the law failed: they
/// are not counted). `meaningless` is set, with the reason, when more than
/// [`MEANINGLESS_LAW_FAILURES`] of the evaluations failed or any such sample is not finite.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Health {
    /// Law evaluations made (one a control period, the last sample included).
    pub evaluations: u64,
    pub law: LawShares,
    /// Share of evaluations whose status was not `ok`.
    pub law_failed: f64,
    /// Share of periods whose command a limit changed.
    pub limits_active: f64,
    /// Share of periods where the limits had no common point.
    pub limits_infeasible: f64,
    /// Samples with a non-finite plant state, truth, estimate, reference or command.
    pub nonfinite_samples: usize,
    pub first_nonfinite_t: Option<f64>,
    /// What went wrong without making the run meaningless.
    pub warnings: Vec<String>,
    /// Why the run is meaningless, if it is.
    pub meaningless: Option<String>,
}

impl Health {
    /// Assesses a run from its counters and samples.
    pub fn assess(stats: &crate::run::RunStats, samples: &[Sample]) -> Self {
        let n = stats.steps + 1;
        let share = |k: u64| k as f64 / n as f64;
        let failed = stats.singular_d + stats.sqrt_domain + stats.non_finite;
        let law = LawShares {
            ok: share(n.saturating_sub(failed)),
            singular_d: share(stats.singular_d),
            sqrt_domain: share(stats.sqrt_domain),
            non_finite: share(stats.non_finite),
        };
        let bad = |s: &Sample| {
            ![s.t, s.x1d, s.e1, s.u].iter().chain(&s.x).chain(&s.hat).chain(&s.truth).all(|v| v.is_finite())
        };
        let nonfinite_samples = samples.iter().filter(|s| bad(s)).count();
        let first_nonfinite_t = samples.iter().find(|s| bad(s)).map(|s| s.t);
        let pct = |x: f64| format!("{:.1} %", 100.0 * x);
        let law_failed = share(failed);
        let by_status = format!(
            "singular D {}, sqrt domain {}, non-finite {}",
            pct(law.singular_d),
            pct(law.sqrt_domain),
            pct(law.non_finite)
        );
        let mut warnings = Vec::new();
        if law_failed > WARN_LAW_FAILURES {
            warnings.push(format!(
                "the law was unusable in {} of the periods ({by_status}): the command fell back to 0 there",
                pct(law_failed)
            ));
        }
        let limits_active = share(stats.clipped);
        if limits_active > WARN_LIMITS_ACTIVE {
            warnings.push(format!(
                "a limit changed the command in {} of the periods: saturated or lost loop",
                pct(limits_active)
            ));
        }
        // An identifier that rejects most of its samples learns nothing (tiny plausibility
        // limits, a sensor out of the model's domain): the estimates are the initial ones.
        if stats.identifier_samples > 0 {
            let skipped = stats.identifier_skipped as f64 / stats.identifier_samples as f64;
            if skipped > WARN_IDENTIFIER_SKIPPED {
                warnings.push(format!(
                    "the identifier rejected {} of its samples (readings beyond identifier.state_limits, \
                     non-finite, or outside the model's domain): the estimates did not learn from them",
                    pct(skipped)
                ));
            }
        }
        for (name, range, q) in &stats.blind_sensors {
            warnings.push(format!(
                "the sensor of `{name}` read one value over the whole run while `{name}` moved over {range:e} \
                 (noise.quantum.{name} = {q:e}): the controller saw none of that motion (a quantum in the wrong units?)"
            ));
        }
        // A reference so far from 0 that f64 cannot resolve its own variation: e1 = x1 − x1d
        // then cancels (an offset of 1e17 rad reads as perfect tracking).
        let (lo, hi, big) = samples.iter().filter(|s| s.x1d.is_finite()).fold(
            (f64::INFINITY, f64::NEG_INFINITY, 0.0f64),
            |(lo, hi, big), s| (lo.min(s.x1d), hi.max(s.x1d), big.max(s.x1d.abs())),
        );
        let resolution = big * f64::EPSILON;
        // (A constant reference has no variation: only a resolution coarser than 1e-6 counts.)
        if hi >= lo && resolution > 0.01 * (hi - lo) && resolution > 1e-6 {
            warnings.push(format!(
                "the reference reaches {big:e}, where a double resolves only {resolution:e}: more than 1 % of \
                 its variation ({:e}), so e1 is rounding noise (offset the reference nearer 0)",
                hi - lo
            ));
        }
        let limits_infeasible = share(stats.infeasible);
        if stats.infeasible > 0 {
            warnings.push(format!("the limits had no common point in {} of the periods", pct(limits_infeasible)));
        }
        let meaningless = if law_failed > MEANINGLESS_LAW_FAILURES {
            Some(format!(
                "the law was unusable in {} of the periods ({by_status}; limit {})",
                pct(law_failed),
                pct(MEANINGLESS_LAW_FAILURES)
            ))
        } else {
            first_nonfinite_t.map(|t| {
                format!("{nonfinite_samples} logged samples hold a non-finite state, estimate or command, the first at t = {t} s")
            })
        };
        Health {
            evaluations: n,
            law,
            law_failed,
            limits_active,
            limits_infeasible,
            nonfinite_samples,
            first_nonfinite_t,
            warnings,
            meaningless,
        }
    }

    /// The run-health lines of the console report.
    pub fn summary(&self) -> String {
        let pct = |x: f64| format!("{:.2} %", 100.0 * x);
        let mut s = format!(
            "run health: law ok {} (singular D {}, sqrt domain {}, non-finite {}), limits active {}, non-finite samples {}",
            pct(self.law.ok),
            pct(self.law.singular_d),
            pct(self.law.sqrt_domain),
            pct(self.law.non_finite),
            pct(self.limits_active),
            self.nonfinite_samples
        );
        for w in &self.warnings {
            s.push_str(&format!("\n  WARNING: {w}"));
        }
        if let Some(m) = &self.meaningless {
            s.push_str(&format!("\n  MEANINGLESS RUN: {m}"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::ParamTimes;

    /// The time all parameters converged: the largest, none if one never did, and none for a
    /// model that estimates nothing (a fold from −∞ printed `-inf` in the report's table).
    #[test]
    fn all_converged_is_the_largest_and_none_without_parameters() {
        let t = |v: &[Option<f64>]| ParamTimes(v.iter().enumerate().map(|(i, x)| (format!("p{i}"), *x)).collect());
        assert_eq!(t(&[Some(0.1), Some(0.3), Some(0.2)]).all(), Some(0.3));
        assert_eq!(t(&[Some(0.1), None]).all(), None);
        assert_eq!(t(&[]).all(), None);
    }
}
