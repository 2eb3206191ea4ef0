//! Monte-Carlo sweeps over one scenario (`ehs sweep`, `ehs sweep-merge`): every run is the
//! scenario with its own draws of what `[sweep]` names, judged by a few metrics computed while
//! it runs (no time series is kept).
//!
//! # Draws
//! Run k (0-based) draws from ChaCha8 seeded with the sweep's seed, on stream k: its draws
//! depend on (seed, k) and the scenario only, not on `--runs`, `--jobs` or `--shard`. In this
//! order, each uniform on its range:
//! 1. per estimated parameter with δmax > 0 (model order): θ̂(0) = (1 + δ)·θ, δ ∈ [−δmax, δmax)
//!    (`identifier.initial_factors.NAME = 1 + δ`; in fixed mode the fixed estimates,
//!    `controller.estimate_factors.NAME = 1 + δ`);
//! 2. per step (`[sweep.steps.NAME]`, in name order): time, then size; the schedule becomes
//!    `kind = "steps", points = [[time, size]]`;
//! 3. per drop (`[sweep.drops.NAME]`, in name order): time, then the fraction d lost; the schedule becomes a
//!    linear fall from 1 to 1 − d over `ramp` s from that time (a jump when `ramp` = 0);
//! 4. per `sweep.noise_sigma` entry, in the model's state order: the state's σ;
//! 5. with `reseed` (default): `noise.seed`, then `dither.seed` (63-bit).
//!
//! A step or drop replaces the whole schedule it names: `load`, `beta`, `supply` (the paper
//! bench's tables, see [`crate::scenario::SCHEDULE_TABLES`]) or `factors.NAME` for a parameter
//! or constant of any model. The run is the scenario file's own TOML with these keys set (and
//! `name` = `NAME-run-KKKKK`), resolved over the bench like any scenario: the text a sweep runs
//! is the text it writes as `worst/run-KKKKK.toml`, so `ehs run` replays a run exactly.
//!
//! # Metrics (per run, every control period)
//! * **Transient windows**: [e, e + `transient`) for e = 0 and every breakpoint time of every
//!   truth schedule of the run (a step's time; a ramp's start and end), within the run. "After
//!   the transients" is every period outside them.
//! * `bounded`: the run started and reached its end, and every state stayed finite and within
//!   its bound (`sweep.bounds`, else `identifier.state_limits`, else none) and u stayed finite;
//!   `reason` says why not (the first violation, or the plant's error).
//! * `max_e1_after`, `rms_e1_after`: max and RMS of |e1| = |x1 − r0| after the transients
//!   (empty when no period is); `max_e1` over the whole run. A non-finite e1 counts as ∞.
//! * `within_tol`: bounded and `max_e1_after` ≤ `tolerance` (`sweep.tolerance`, in x1's units: π/40 rad in the paper bench; false when no
//!   period is after the transients).
//! * `conv_NAME`: the time from which the estimate stays within ±`band` of the truth until the
//!   first breakpoint after t = 0 (or the end); empty if it is out of the band there.
//!   `conv_all`: the largest, empty if any is (or if the model estimates none).
//! * `final_err_NAME`: (θ̂ − θ)/θ at the last period (θ̂ − θ when θ = 0).
//! * `at_bound`: the estimates that end the run on a face of the identifier's projection box
//!   (names, space-separated; adaptive runs only).
//! * `monitor_flagged`, `monitor_flagged_after`: periods the Lyapunov monitor flagged, overall
//!   and after the transients; `singular_d`, `sqrt_domain`, `non_finite`: periods where the
//!   law could not be evaluated, by reason; `clipped`: periods whose command a limit changed
//!   (input range, slew, a state bound); `resets`: the identifier's covariance resets.

use crate::record::format_f64;
use crate::run::{RunError, RunStats};
use crate::scenario::{ChangeKind, ControllerMode, Scenario, Source, SweepSettings};
use controller::{Model, Vector};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Version of the files a sweep writes (`sweep.json` `format`); a merge refuses another.
pub const FORMAT: u32 = 3;

const TIME_EPS: f64 = 1e-9;

// =============================================================================================
// Metrics of one run

/// The transient windows of a scenario (see the module doc), sorted and merged.
pub fn transient_windows<M: Model>(sc: &Scenario<M>) -> Vec<(f64, f64)> {
    let mut ev = vec![0.0];
    for f in &sc.plant.factors {
        ev.extend(f.schedule.points().iter().map(|p| p.0).filter(|&t| (0.0..=sc.duration).contains(&t)));
    }
    ev.sort_by(f64::total_cmp);
    let mut w: Vec<(f64, f64)> = Vec::new();
    for e in ev {
        let end = e + sc.sweep.transient;
        match w.last_mut() {
            Some(last) if e <= last.1 => last.1 = last.1.max(end),
            _ => w.push((e, end)),
        }
    }
    w
}

/// Accumulates a run's metrics period by period (see the module doc); allocation-free per period.
#[derive(Clone, Debug)]
pub struct Metrics {
    windows: Vec<(f64, f64)>,
    w: usize,
    conv_end: f64,
    band: f64,
    tolerance: f64,
    bounds: Vec<f64>,
    state_names: &'static [&'static str],
    violation: Option<String>,
    max_e1: f64,
    max_after: f64,
    n_after: u64,
    sum_sq_after: f64,
    periods: u64,
    entered: Vec<Option<f64>>,
    last_hat: Vec<f64>,
    last_truth: Vec<f64>,
    /// Per estimated parameter, the projection box [lo, hi] (empty for fixed estimates).
    boxes: Vec<(f64, f64)>,
    param_names: &'static [&'static str],
    flagged: u64,
    flagged_after: u64,
}

impl Metrics {
    /// An accumulator for a run of `sc` (its windows, band, tolerance and bounds).
    pub fn new<M: Model>(sc: &Scenario<M>) -> Self {
        let windows = transient_windows(sc);
        let first_change = sc
            .plant
            .factors
            .iter()
            .flat_map(|f| f.schedule.points().iter().map(|p| p.0))
            .filter(|&t| t > TIME_EPS)
            .fold(f64::INFINITY, f64::min);
        let n = M::Params::N;
        let boxes = match (sc.controller.mode, &sc.identifier) {
            (ControllerMode::Adaptive, Some(id)) => (0..n)
                .map(|i| {
                    let nom = sc.nominal.get(i);
                    let (a, b) = (nom * id.projection_min, nom * id.projection_max);
                    (a.min(b), a.max(b))
                })
                .collect(),
            _ => Vec::new(),
        };
        Metrics {
            windows,
            w: 0,
            conv_end: first_change,
            band: sc.sweep.band,
            tolerance: sc.sweep.tolerance,
            bounds: sc.sweep.bounds.clone(),
            state_names: M::State::NAMES,
            violation: None,
            max_e1: 0.0,
            max_after: 0.0,
            n_after: 0,
            sum_sq_after: 0.0,
            periods: 0,
            entered: vec![None; n],
            last_hat: vec![f64::NAN; n],
            last_truth: vec![f64::NAN; n],
            boxes,
            param_names: M::Params::NAMES,
            flagged: 0,
            flagged_after: 0,
        }
    }

    /// One control period at time `t`: true state, tracking error, command sent, estimates, truth
    /// and the monitor's flag.
    #[allow(clippy::too_many_arguments)]
    pub fn observe<M: Model>(
        &mut self,
        t: f64,
        x: &M::State,
        e1: f64,
        u: f64,
        hat: &M::Params,
        truth: &M::Params,
        flagged: bool,
    ) {
        self.periods += 1;
        if self.violation.is_none() {
            // One test over every state and the command, with no branch each (the loop unrolls);
            // the rare violation is then named by the ordered search below.
            let mut bad = !u.is_finite();
            for i in 0..M::State::N {
                let v = x.get(i);
                bad |= !(v.is_finite() & (v.abs() <= self.bounds[i]));
            }
            if bad {
                self.violation = self.first_violation::<M>(t, x, u);
            }
        }
        let a = if e1.is_finite() { e1.abs() } else { f64::INFINITY };
        self.max_e1 = self.max_e1.max(a);
        while self.w < self.windows.len() && t >= self.windows[self.w].1 - TIME_EPS {
            self.w += 1;
        }
        let in_transient = self.w < self.windows.len() && t >= self.windows[self.w].0 - TIME_EPS;
        if !in_transient {
            self.max_after = self.max_after.max(a);
            self.sum_sq_after += a * a;
            self.n_after += 1;
            self.flagged_after += u64::from(flagged);
        }
        self.flagged += u64::from(flagged);
        let n = M::Params::N;
        if t < self.conv_end - TIME_EPS {
            for (i, entered) in self.entered[..n].iter_mut().enumerate() {
                let (h, th) = (hat.get(i), truth.get(i));
                if (h - th).abs() <= self.band * th.abs() {
                    entered.get_or_insert(t);
                } else {
                    *entered = None;
                }
            }
        }
        // The lists have one entry per parameter (`new`): sliced once, stored with no check each.
        let (last_hat, last_truth) = (&mut self.last_hat[..n], &mut self.last_truth[..n]);
        for i in 0..n {
            last_hat[i] = hat.get(i);
            last_truth[i] = truth.get(i);
        }
    }

    /// The first state beyond its bound (or non-finite), else a non-finite command, described.
    #[cold]
    fn first_violation<M: Model>(&self, t: f64, x: &M::State, u: f64) -> Option<String> {
        for i in 0..M::State::N {
            let v = x.get(i);
            if !(v.is_finite() && v.abs() <= self.bounds[i]) {
                return Some(format!(
                    "{} = {v} beyond its bound {} at t = {t} s",
                    self.state_names[i],
                    format_f64(self.bounds[i])
                ));
            }
        }
        (!u.is_finite()).then(|| format!("u = {u} at t = {t} s"))
    }

    /// The run's metrics, from its counters and how it ended (`stopped`: the plant's error).
    pub fn finish(self, stats: &RunStats, stopped: Option<&RunError>) -> RunMetrics {
        let reason = match (stopped, &self.violation) {
            (Some(e), _) => format!("stopped: {e}"),
            (None, Some(v)) => v.clone(),
            (None, None) if self.periods < stats.steps + 1 => "stopped early".to_string(),
            (None, None) => String::new(),
        };
        let bounded = reason.is_empty();
        let max_after = (self.n_after > 0).then_some(self.max_after);
        let conv: Vec<Option<f64>> = self.entered.clone();
        // Nothing to converge (a model that estimates none): empty, not 0.
        let conv_all = if conv.is_empty() { None } else { conv.iter().try_fold(0.0f64, |m, v| v.map(|v| m.max(v))) };
        RunMetrics {
            bounded,
            within: bounded && max_after.is_some_and(|m| m <= self.tolerance),
            max_e1_after: max_after,
            rms_e1_after: (self.n_after > 0).then(|| (self.sum_sq_after / self.n_after as f64).sqrt()),
            max_e1: (self.periods > 0).then_some(self.max_e1),
            conv,
            conv_all,
            final_err: self
                .last_hat
                .iter()
                .zip(&self.last_truth)
                .map(|(&h, &th)| (self.periods > 0).then(|| if th != 0.0 { (h - th) / th } else { h - th }))
                .collect(),
            at_bound: self
                .boxes
                .iter()
                .zip(&self.last_hat)
                .zip(self.param_names)
                .filter(|((b, h), _)| {
                    let ((lo, hi), h) = (**b, **h);
                    let tol = 1e-9 * lo.abs().max(hi.abs());
                    (h - lo).abs() <= tol || (h - hi).abs() <= tol
                })
                .map(|(_, n)| n.to_string())
                .collect(),
            monitor_flagged: self.flagged,
            monitor_flagged_after: self.flagged_after,
            singular_d: stats.singular_d,
            sqrt_domain: stats.sqrt_domain,
            non_finite: stats.non_finite,
            clipped: stats.clipped,
            resets: u64::from(stats.resets),
            reason,
        }
    }
}

/// The metrics of one run (see the module doc), in `runs.csv` and `metrics.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetrics {
    pub bounded: bool,
    pub within: bool,
    pub max_e1_after: Option<f64>,
    pub rms_e1_after: Option<f64>,
    pub max_e1: Option<f64>,
    /// Per estimated parameter, model order.
    pub conv: Vec<Option<f64>>,
    pub conv_all: Option<f64>,
    pub final_err: Vec<Option<f64>>,
    /// The estimates that end the run on a face of their projection box (model order).
    pub at_bound: Vec<String>,
    pub monitor_flagged: u64,
    pub monitor_flagged_after: u64,
    pub singular_d: u64,
    pub sqrt_domain: u64,
    pub non_finite: u64,
    /// Periods whose command a limit changed (`RunStats::clipped`).
    pub clipped: u64,
    pub resets: u64,
    /// Why the run is not bounded (empty when it is).
    pub reason: String,
}

fn opt(v: Option<f64>) -> String {
    v.map(format_f64).unwrap_or_default()
}

impl RunMetrics {
    /// A run that could not start.
    pub fn failed(n_params: usize, reason: String) -> Self {
        RunMetrics {
            bounded: false,
            within: false,
            max_e1_after: None,
            rms_e1_after: None,
            max_e1: None,
            conv: vec![None; n_params],
            conv_all: None,
            final_err: vec![None; n_params],
            at_bound: Vec::new(),
            monitor_flagged: 0,
            monitor_flagged_after: 0,
            singular_d: 0,
            sqrt_domain: 0,
            non_finite: 0,
            clipped: 0,
            resets: 0,
            reason,
        }
    }

    /// The metric columns for a model's parameter names.
    pub fn columns(params: &[&str]) -> Vec<String> {
        let mut c: Vec<String> =
            ["bounded", "within_tol", "max_e1_after", "rms_e1_after", "max_e1", "conv_all"].map(String::from).into();
        c.extend(params.iter().map(|p| format!("conv_{p}")));
        c.extend(params.iter().map(|p| format!("final_err_{p}")));
        c.extend(
            ["at_bound", "monitor_flagged", "monitor_flagged_after", "singular_d", "sqrt_domain", "non_finite", "clipped", "resets", "reason"]
                .map(String::from),
        );
        c
    }

    /// The fields in the order of [`RunMetrics::columns`] (numbers parse back to the same bits).
    pub fn fields(&self) -> Vec<String> {
        let mut f = vec![
            self.bounded.to_string(),
            self.within.to_string(),
            opt(self.max_e1_after),
            opt(self.rms_e1_after),
            opt(self.max_e1),
            opt(self.conv_all),
        ];
        f.extend(self.conv.iter().map(|v| opt(*v)));
        f.extend(self.final_err.iter().map(|v| opt(*v)));
        f.extend([
            self.at_bound.join(" "),
            self.monitor_flagged.to_string(),
            self.monitor_flagged_after.to_string(),
            self.singular_d.to_string(),
            self.sqrt_domain.to_string(),
            self.non_finite.to_string(),
            self.clipped.to_string(),
            self.resets.to_string(),
            self.reason.clone(),
        ]);
        f
    }

    /// Parses the fields of [`RunMetrics::fields`]; the error names the column.
    pub fn parse(fields: &[&str], params: &[&str]) -> Result<Self, String> {
        let cols = Self::columns(params);
        if fields.len() != cols.len() {
            return Err(format!("{} metric fields, expected {}", fields.len(), cols.len()));
        }
        let col = |i: usize| &cols[i];
        let b = |i: usize| match fields[i] {
            "true" => Ok(true),
            "false" => Ok(false),
            v => Err(format!("column `{}`: `{v}` is not true/false", col(i))),
        };
        let o = |i: usize| -> Result<Option<f64>, String> {
            match fields[i] {
                "" => Ok(None),
                v => v.parse().map(Some).map_err(|_| format!("column `{}`: `{v}` is not a number", col(i))),
            }
        };
        let n = |i: usize| -> Result<u64, String> {
            fields[i].parse().map_err(|_| format!("column `{}`: `{}` is not a count", col(i), fields[i]))
        };
        let p = params.len();
        let base = 6 + 2 * p + 1;
        let at_bound: Vec<String> = fields[base - 1].split(' ').filter(|s| !s.is_empty()).map(String::from).collect();
        if let Some(bad) = at_bound.iter().find(|n| !params.contains(&n.as_str())) {
            return Err(format!("column `at_bound`: `{bad}` is not an estimated parameter"));
        }
        Ok(RunMetrics {
            bounded: b(0)?,
            within: b(1)?,
            max_e1_after: o(2)?,
            rms_e1_after: o(3)?,
            max_e1: o(4)?,
            conv_all: o(5)?,
            conv: (6..6 + p).map(o).collect::<Result<_, _>>()?,
            final_err: (6 + p..base - 1).map(o).collect::<Result<_, _>>()?,
            at_bound,
            monitor_flagged: n(base)?,
            monitor_flagged_after: n(base + 1)?,
            singular_d: n(base + 2)?,
            sqrt_domain: n(base + 3)?,
            non_finite: n(base + 4)?,
            clipped: n(base + 5)?,
            resets: n(base + 6)?,
            reason: fields[base + 7].to_string(),
        })
    }
}

// =============================================================================================
// The plan: the scenario, its draws, one run

/// FNV-1a, 64 bit: a stable fingerprint of the scenario a sweep ran (not a security hash).
fn fnv1a(parts: &[&str]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in parts {
        for b in p.bytes().chain([0xff]) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

/// The fingerprint of a sweep's scenario: its text, the model's bench text and [`FORMAT`]
/// (the runs of two sweeps with the same hash and seed are the same).
pub fn scenario_hash(model: &str, text: &str) -> String {
    let bench = crate::scenario::bench_for(model).unwrap_or("");
    fnv1a(&[&format!("ehs-sweep {FORMAT}"), model, text, bench])
}

/// One run of a sweep: its index, its draws (formatted) and its metrics.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub run: u64,
    pub draws: Vec<String>,
    pub metrics: RunMetrics,
}

impl Row {
    /// The CSV fields (`run`, draws, metrics).
    pub fn fields(&self) -> Vec<String> {
        let mut f = vec![self.run.to_string()];
        f.extend(self.draws.iter().cloned());
        f.extend(self.metrics.fields());
        f
    }
}

/// A uniform draw on [lo, hi) from the top 53 bits (written out, so the sequence does not
/// depend on a distribution's implementation).
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    lo + (hi - lo) * u
}

fn set(t: &mut toml::Table, path: &[&str], v: toml::Value) {
    let (last, head) = path.split_last().expect("a key");
    let mut cur = t;
    for k in head {
        let e = cur.entry(k.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if !e.is_table() {
            *e = toml::Value::Table(toml::Table::new());
        }
        cur = e.as_table_mut().expect("a table");
    }
    cur.insert(last.to_string(), v);
}

fn schedule(kind: &str, points: &[(f64, f64)]) -> toml::Value {
    let pts = points.iter().map(|&(t, f)| toml::Value::Array(vec![toml::Value::Float(t), toml::Value::Float(f)]));
    let mut s = toml::Table::new();
    s.insert("kind".into(), toml::Value::String(kind.into()));
    s.insert("points".into(), toml::Value::Array(pts.collect()));
    toml::Value::Table(s)
}

/// A sweep of one scenario with one seed.
#[derive(Clone, Debug)]
pub struct Plan<M: Model> {
    /// The scenario as given (bundled name or path): replay commands name it.
    pub arg: String,
    pub source: Source,
    /// The scenario file's own table, a relative `reference.csv` made absolute.
    base: toml::Table,
    /// The scenario resolved without draws (its `[sweep]` settings).
    pub scenario: Scenario<M>,
    pub seed: u64,
    pub hash: String,
}

impl<M: Model> Plan<M> {
    /// Resolves the scenario (its errors are the scenario's, with file:line:col) and the sweep.
    pub fn new(arg: &str, source: Source, seed: u64) -> Result<Self, String> {
        let scenario = Scenario::<M>::from_toml_str(&source.text, &source.label, source.base_dir.as_deref())
            .map_err(|e| e.to_string())?;
        // What `ehs run` accepts but a sweep cannot judge (a transient or a change time past
        // the end of a short run), refused before the first run.
        if let Some(p) = &scenario.sweep.problem {
            return Err(p.clone());
        }
        let mut base: toml::Table = toml::from_str(&source.text).map_err(|e| format!("{}: {e}", source.label))?;
        if let Some(dir) = &source.base_dir
            && let Some(csv) = base.get_mut("reference").and_then(|r| r.get_mut("csv"))
            && let Some(p) = csv.as_str().map(PathBuf::from)
            && p.is_relative()
        {
            let abs = std::path::absolute(dir.join(&p)).map_err(|e| format!("{}: {e}", p.display()))?;
            *csv = toml::Value::String(abs.display().to_string());
        }
        // Every run of the sweep is replayed with `ehs run`, whose timeseries.csv must name its
        // columns: a model whose names clash there would sweep, then list replays that fail.
        if let Some(why) = crate::record::Layout::of::<M>().column_clash() {
            return Err(format!("{}: {why}", source.label));
        }
        let hash = scenario_hash(M::NAME, &source.text);
        let plan = Plan { arg: arg.to_string(), source, base, scenario, seed, hash };
        // Before any run: runs.csv must be able to name every column.
        let cols = plan.columns();
        if let Some((_, dup)) = cols.iter().enumerate().find(|(i, c)| cols[..*i].contains(c)) {
            return Err(format!(
                "{}: runs.csv would have two columns `{dup}` (model `{}`'s names against the draws and metrics): rename one in the model file",
                plan.source.label,
                M::NAME
            ));
        }
        Ok(plan)
    }

    pub fn settings(&self) -> &SweepSettings {
        &self.scenario.sweep
    }

    /// The draw columns, in the order of the draws.
    pub fn draw_columns(&self) -> Vec<String> {
        let s = self.settings();
        let mut c = Vec::new();
        for (i, d) in s.initial_error.iter().enumerate() {
            if *d > 0.0 {
                c.push(format!("init_{}", M::Params::NAMES[i]));
            }
        }
        for ch in &s.changes {
            let k = match ch.kind {
                ChangeKind::Step => "step",
                ChangeKind::Drop => "drop",
            };
            c.push(format!("{k}_{}_time", ch.name));
            c.push(format!("{k}_{}_size", ch.name));
        }
        for (i, _, _) in &s.noise_sigma {
            c.push(format!("sigma_{}", M::State::NAMES[*i]));
        }
        if s.reseed {
            c.extend(["noise_seed".to_string(), "dither_seed".to_string()]);
        }
        c
    }

    /// Every column of `runs.csv`: `run`, the draws, the metrics.
    pub fn columns(&self) -> Vec<String> {
        let mut c = vec!["run".to_string()];
        c.extend(self.draw_columns());
        c.extend(RunMetrics::columns(M::Params::NAMES));
        c
    }

    /// Run k's scenario table and its draws (see the module doc for the order).
    pub fn draw(&self, k: u64) -> (toml::Table, Vec<String>) {
        let s = self.settings();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(k);
        let mut t = self.base.clone();
        let mut vals = Vec::new();
        set(&mut t, &["name"], toml::Value::String(format!("{}-run-{k:05}", self.scenario.name)));
        let what = format!(" [run {k} of sweep seed {}: the draws below replace its settings]", self.seed);
        set(&mut t, &["description"], toml::Value::String(self.scenario.description.clone() + &what));
        // The estimates a run starts from: the identifier's initial ones, or in fixed mode the
        // fixed ones.
        let estimates: [&str; 2] = match self.scenario.controller.mode {
            ControllerMode::Adaptive => ["identifier", "initial_factors"],
            ControllerMode::Fixed => ["controller", "estimate_factors"],
        };
        for (i, &d) in s.initial_error.iter().enumerate() {
            if d > 0.0 {
                let f = 1.0 + uniform(&mut rng, -d, d);
                set(&mut t, &[estimates[0], estimates[1], M::Params::NAMES[i]], toml::Value::Float(f));
                vals.push(format_f64(f));
            }
        }
        for ch in &s.changes {
            let time = uniform(&mut rng, ch.time.0, ch.time.1);
            let size = uniform(&mut rng, ch.size.0, ch.size.1);
            let value = match ch.kind {
                ChangeKind::Step => schedule("steps", &[(time, size)]),
                ChangeKind::Drop if ch.ramp > 0.0 => schedule("linear", &[(time, 1.0), (time + ch.ramp, 1.0 - size)]),
                ChangeKind::Drop => schedule("steps", &[(time, 1.0 - size)]),
            };
            let path: Vec<&str> = ch.table.splitn(2, '.').collect();
            set(&mut t, &path, value);
            vals.push(format_f64(time));
            vals.push(format_f64(size));
        }
        for &(i, lo, hi) in &s.noise_sigma {
            let sigma = uniform(&mut rng, lo, hi);
            set(&mut t, &["noise", "sigma", M::State::NAMES[i]], toml::Value::Float(sigma));
            vals.push(format_f64(sigma));
        }
        if s.reseed {
            for table in ["noise", "dither"] {
                let seed = (rng.next_u64() >> 1) as i64;
                set(&mut t, &[table, "seed"], toml::Value::Integer(seed));
                vals.push(seed.to_string());
            }
        }
        (t, vals)
    }

    /// Run k's scenario text (what `worst/run-KKKKK.toml` holds below its comment) and draws.
    pub fn run_text(&self, k: u64) -> Result<(String, Vec<String>), String> {
        let (t, vals) = self.draw(k);
        let text = toml::to_string(&t).map_err(|e| format!("run {k}: {e}"))?;
        Ok((text, vals))
    }

    /// Run k's scenario, resolved, and its draws.
    pub fn run_scenario(&self, k: u64) -> Result<(Scenario<M>, Vec<String>), String> {
        let (text, vals) = self.run_text(k)?;
        let label = format!("{} (sweep seed {}, run {k})", self.source.label, self.seed);
        let sc =
            Scenario::<M>::from_toml_str(&text, &label, self.source.base_dir.as_deref()).map_err(|e| e.to_string())?;
        Ok((sc, vals))
    }

    /// Runs run k without logging; a run that cannot start or stops is a row that says why.
    pub fn run(&self, k: u64) -> Row {
        let n = M::Params::N;
        let (sc, draws) = match self.run_scenario(k) {
            Ok(x) => x,
            Err(e) => {
                let (_, draws) = self.draw(k);
                return Row { run: k, draws, metrics: RunMetrics::failed(n, format!("could not start: {e}")) };
            }
        };
        let mut m = Metrics::new(&sc);
        let metrics = match crate::run::run_with(&sc, false, Some(&mut m), |_| {}) {
            Ok((res, stopped)) => m.finish(&res.stats, stopped.as_ref()),
            Err(e) => RunMetrics::failed(n, format!("could not start: {e}")),
        };
        Row { run: k, draws, metrics }
    }

    /// The replay command of run k.
    pub fn replay_command(&self, k: u64) -> String {
        format!("ehs run {} --sweep-seed {} --sweep-run {k}", self.arg, self.seed)
    }

    /// `worst/run-KKKKK.toml`: a comment, then exactly the text run k ran.
    pub fn run_file(&self, k: u64) -> Result<String, String> {
        let (text, _) = self.run_text(k)?;
        Ok(format!(
            "# Run {k} of `ehs sweep {} --seed {}` (scenario hash {}): the scenario with this run's draws.\n\
             # `ehs run` on this file replays the run exactly (as does `{}`).\n\n{text}",
            self.arg,
            self.seed,
            self.hash,
            self.replay_command(k)
        ))
    }
}

// =============================================================================================
// Shards, the sweep's files, the summary

/// `--shard K/N`: run k of every n, 0 ≤ K < N.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// The runs of this shard among `runs`: index, index + count, …
    pub fn runs(&self, runs: u64) -> impl Iterator<Item = u64> + use<> {
        (self.index..runs).step_by(self.count as usize)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let help = "give K/N: shard K (0 ≤ K < N) of N runs k with k mod N = K, e.g. 0/3, 1/3, 2/3";
        let (k, n) = s.split_once('/').ok_or_else(|| format!("`{s}` is not K/N; {help}"))?;
        let index: u64 = k.trim().parse().map_err(|_| format!("`{k}` is not a shard index; {help}"))?;
        let count: u64 = n.trim().parse().map_err(|_| format!("`{n}` is not a shard count; {help}"))?;
        if count == 0 {
            return Err(format!("shard count 0; {help}"));
        }
        if index >= count {
            return Err(format!("shard index {index} is not below the shard count {count}; {help}"));
        }
        Ok(Shard { index, count })
    }
}

/// `sweep.json`: what a sweep or shard was. Shards of one sweep agree on everything but `shard`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    pub format: u32,
    /// The scenario's `name`, and as given on the command line.
    pub scenario: String,
    pub arg: String,
    pub model: String,
    pub hash: String,
    pub seed: u64,
    pub runs: u64,
    pub shard: Shard,
    /// How many worst runs the summary lists.
    pub worst: usize,
}

/// Most runs one invocation (a whole sweep, or one shard of it) makes: their metrics stay in
/// memory (well under 1 kB a run) until `runs.csv` is written. Past it, `--shard K/N`.
pub const MAX_RUNS: u64 = 1_000_000;

/// Most computing time one invocation may be estimated to need, over all its threads
/// (the scenario's [`crate::scenario::Scenario::estimate`] of one run × its runs) \[s\]: 8 hours
/// of one core. Past it, `--shard K/N` splits the sweep into invocations a batch scheduler runs.
pub const MAX_SWEEP_COMPUTE_SECONDS: f64 = 8.0 * 3600.0;

/// Options of `ehs sweep`.
#[derive(Clone, Debug)]
pub struct Options {
    pub runs: u64,
    pub seed: u64,
    /// Threads (None: one per core).
    pub jobs: Option<usize>,
    pub shard: Shard,
    pub worst: usize,
}

/// Names of the files a sweep writes into its folder (removed from it first).
const OUTPUTS: [&str; 8] = [
    "runs.csv",
    "sweep.json",
    "scenario.toml",
    "summary.md",
    "summary.json",
    "hist_max_e1_after.png",
    "hist_rms_e1_after.png",
    "hist_convergence.png",
];

/// Whether a sweep writes (or clears) `rel` in its output folder ([`OUTPUTS`], `worst/run-*.toml`).
pub fn sweep_writes(rel: &Path) -> bool {
    let Some(name) = rel.to_str() else { return false };
    OUTPUTS.contains(&name) || (name.starts_with("worst/run-") && name.ends_with(".toml"))
}

fn io<E: std::fmt::Display>(p: &Path) -> impl Fn(E) -> String + '_ {
    move |e| format!("{}: {e}", p.display())
}

fn prepare(out: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    for f in OUTPUTS {
        let p = out.join(f);
        if p.is_file() {
            std::fs::remove_file(&p).map_err(io(&p))?;
        }
    }
    let worst = out.join("worst");
    if let Ok(entries) = std::fs::read_dir(&worst) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with("run-") && name.ends_with(".toml") {
                std::fs::remove_file(e.path()).map_err(io(&e.path()))?;
            }
        }
    }
    Ok(())
}

fn write_rows(path: &Path, columns: &[String], rows: &[Row]) -> Result<(), String> {
    let mut w = csv::Writer::from_path(path).map_err(io(path))?;
    w.write_record(columns).map_err(io(path))?;
    for r in rows {
        w.write_record(r.fields()).map_err(io(path))?;
    }
    w.flush().map_err(io(path))
}

/// Writes the one-row `metrics.csv` of `ehs run` (the columns of `runs.csv` when the run is
/// a sweep's, else the metric columns alone).
pub fn write_metrics_csv(path: &Path, columns: &[String], fields: &[String]) -> Result<(), String> {
    let mut w = csv::Writer::from_path(path).map_err(io(path))?;
    w.write_record(columns).map_err(io(path))?;
    w.write_record(fields).map_err(io(path))?;
    w.flush().map_err(io(path))
}

/// Runs a sweep (or one shard of it) of `plan` into `out`: `runs.csv`, `sweep.json`,
/// `scenario.toml`, and for a whole sweep the summary, figures and worst runs. Returns the
/// summary text (or a note for a shard).
pub fn sweep<M: Model>(plan: &Plan<M>, opts: &Options, out: &Path) -> Result<String, String> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    use rayon::prelude::*;
    if opts.runs == 0 {
        return Err("--runs 0: a sweep needs at least one run".into());
    }
    if opts.jobs == Some(0) {
        return Err("--jobs 0: give at least one thread".into());
    }
    // Before any run: the folder the results go to must not hold the sweep's own inputs.
    let mut inputs = plan.scenario.inputs.clone();
    if Path::new(&plan.arg).is_file() {
        inputs.push(plan.arg.clone().into());
    }
    crate::outputs::check_folder(out)?;
    crate::outputs::refuse_inputs_in(out, &inputs, sweep_writes, "--out")?;
    // Before any work (or allocation): how many runs this invocation makes and what they cost.
    let n = opts.runs.saturating_sub(opts.shard.index).div_ceil(opts.shard.count);
    let split = "split the sweep with --shard K/N (the shards run the same seeds; `ehs sweep-merge` joins them)";
    if n > MAX_RUNS {
        return Err(format!(
            "--runs {}: this invocation would make {n} runs, more than the {MAX_RUNS} one invocation holds; {split}",
            opts.runs
        ));
    }
    let per_run = plan.scenario.estimate().seconds;
    let total = per_run * n as f64;
    if total > MAX_SWEEP_COMPUTE_SECONDS {
        return Err(format!(
            "--runs {}: estimated at most {total:.0} s of computing ({n} runs × {per_run:.3} s), above the \
             {MAX_SWEEP_COMPUTE_SECONDS:.0} s one invocation may take; {split}, or shorten the scenario",
            opts.runs
        ));
    }
    let ks: Vec<u64> = opts.shard.runs(opts.runs).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.unwrap_or(0))
        .build()
        .map_err(|e| format!("thread pool: {e}"))?;
    eprintln!(
        "{}: {n} runs, estimated at most {total:.0} s of computing ({:.0} s on {} threads)",
        plan.scenario.name,
        total / pool.current_num_threads().max(1) as f64,
        pool.current_num_threads()
    );
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let b = ProgressBar::with_draw_target(Some(ks.len() as u64), ProgressDrawTarget::stderr());
        if let Ok(style) =
            ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs, {per_sec}, {elapsed} (eta {eta})")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b.set_prefix(plan.scenario.name.clone());
        b
    } else {
        ProgressBar::hidden()
    };
    let started = std::time::Instant::now();
    let rows: Vec<Row> = pool.install(|| {
        ks.par_iter()
            .with_max_len(1)
            .map(|&k| {
                let r = plan.run(k);
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "{}: {} runs in {secs:.2} s ({:.2} runs/s, {} threads)",
        plan.scenario.name,
        rows.len(),
        rows.len() as f64 / secs.max(1e-9),
        pool.current_num_threads()
    );
    let meta = Meta {
        format: FORMAT,
        scenario: plan.scenario.name.clone(),
        arg: plan.arg.clone(),
        model: M::NAME.to_string(),
        hash: plan.hash.clone(),
        seed: plan.seed,
        runs: opts.runs,
        shard: opts.shard,
        worst: opts.worst,
    };
    write_sweep(plan, &meta, &rows, out)
}

fn write_sweep<M: Model>(plan: &Plan<M>, meta: &Meta, rows: &[Row], out: &Path) -> Result<String, String> {
    prepare(out)?;
    write_rows(&out.join("runs.csv"), &plan.columns(), rows)?;
    let p = out.join("sweep.json");
    let json = serde_json::to_string_pretty(meta).map_err(|e| e.to_string())? + "\n";
    std::fs::write(&p, json).map_err(io(&p))?;
    let p = out.join("scenario.toml");
    std::fs::write(&p, &plan.source.text).map_err(io(&p))?;
    if meta.shard.count > 1 {
        return Ok(format!(
            "{}: shard {} ({} of {} runs) -> {}\n  join the shards' folders with `ehs sweep-merge DIR... --out D`",
            meta.scenario,
            meta.shard,
            rows.len(),
            meta.runs,
            out.display()
        ));
    }
    finish(plan, meta, rows, out)
}

/// Distribution of one metric over runs (nearest-rank quantiles).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dist {
    pub n: usize,
    pub min: Option<f64>,
    pub median: Option<f64>,
    pub p90: Option<f64>,
    pub max: Option<f64>,
}

impl Dist {
    fn of(mut v: Vec<f64>) -> Dist {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| (!v.is_empty()).then(|| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]);
        Dist { n: v.len(), min: v.first().copied(), median: q(0.5), p90: q(0.9), max: v.last().copied() }
    }
}

/// One of the worst runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Worst {
    pub run: u64,
    pub bounded: bool,
    pub within_tol: bool,
    pub max_e1_after: Option<f64>,
    pub rms_e1_after: Option<f64>,
    pub reason: String,
    /// Why the run is lost (empty when it is within the tolerance): see [`diagnose`].
    pub cause: String,
    pub replay: String,
    pub file: String,
}

/// The lost runs of one cause (see [`diagnose`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Cause {
    pub cause: String,
    pub count: usize,
    /// The first runs of this cause (at most [`CAUSE_RUNS`]), by index.
    pub runs: Vec<u64>,
}

/// How many run indices the summary lists per cause.
pub const CAUSE_RUNS: usize = 12;

/// The cause of a lost run (not bounded, or not within the tolerance after the transients) as
/// (class, detail), from its metrics alone; `None` for a run within the tolerance. The class is
/// the first that applies, in the order a failure propagates: the run could not start or left
/// its bounds; the law could not be evaluated in some periods (the command was held); an
/// estimate ended on a face of the projection box (the identifier lost it); an estimate never
/// entered its band before the first change; otherwise the estimates converged and the error
/// after the transients is simply larger than the tolerance. The detail lists every fact. In
/// fixed mode nothing converges: an estimate outside the band is a fixed one off by more than it.
pub fn diagnose(m: &RunMetrics, params: &[&str], mode: ControllerMode) -> Option<(String, String)> {
    let fixed = mode == ControllerMode::Fixed;
    if m.within {
        return None;
    }
    let mut facts = Vec::new();
    if !m.bounded {
        facts.push(m.reason.clone());
    }
    let law = m.singular_d + m.sqrt_domain + m.non_finite;
    if law > 0 {
        facts.push(format!(
            "law not evaluable in {law} periods (singular D {}, sqrt domain {}, non-finite {})",
            m.singular_d, m.sqrt_domain, m.non_finite
        ));
    }
    if m.clipped > 0 {
        facts.push(format!("command limited in {} periods", m.clipped));
    }
    if !m.at_bound.is_empty() {
        facts.push(format!("at the projection bound at the end: {}", m.at_bound.join(", ")));
    }
    let unconverged: Vec<&str> =
        m.conv.iter().zip(params).filter(|(c, _)| c.is_none()).map(|(_, p)| *p).collect();
    if !unconverged.is_empty() && m.bounded {
        facts.push(if fixed {
            format!("fixed estimates outside the band: {}", unconverged.join(", "))
        } else {
            format!("never within the band before the first change: {}", unconverged.join(", "))
        });
    }
    match m.max_e1_after {
        Some(e) => facts.push(format!("max abs(e1) after the transients {}", crate::report::fmt_num(Some(e)))),
        None if m.bounded => facts.push("no period after the transients".into()),
        None => {}
    }
    if m.resets > 0 {
        facts.push(format!("{} covariance resets", m.resets));
    }
    let class = if !m.bounded {
        if m.reason.starts_with("stopped") { "stopped (the plant or the run refused to go on)" } else { "a state left its bound" }
            .to_string()
    } else if law > 0 {
        "the law left its domain (command held)".to_string()
    } else if !m.at_bound.is_empty() {
        format!("an estimate ends at its projection bound ({})", m.at_bound.join(", "))
    } else if !unconverged.is_empty() && fixed {
        format!("fixed estimates outside the band ({})", unconverged.join(", "))
    } else if !unconverged.is_empty() {
        format!("estimates never converged ({})", unconverged.join(", "))
    } else if m.max_e1_after.is_none() {
        "no period after the transients".to_string()
    } else {
        "estimates converged; tracking error above the tolerance".to_string()
    };
    Some((class, facts.join("; ")))
}

/// `summary.json` (and the numbers of `summary.md`): a function of the rows and the plan only.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub model: String,
    pub hash: String,
    pub seed: u64,
    pub runs: u64,
    pub tolerance: f64,
    pub transient: f64,
    pub band: f64,
    pub bounded: usize,
    pub within_tol: usize,
    pub max_e1_after: Dist,
    pub rms_e1_after: Dist,
    /// `conv_all` of the bounded runs whose estimates all converged.
    pub convergence: Dist,
    pub runs_flagged_after: usize,
    pub runs_with_law_failures: usize,
    /// The lost runs grouped by the class of [`diagnose`], most frequent first.
    pub causes: Vec<Cause>,
    pub worst: Vec<Worst>,
}

/// The worst runs first: unbounded, then not within the tolerance, then by max |e1| after the
/// transients (a missing one counts as ∞), then by run index.
fn worst_order(a: &Row, b: &Row) -> std::cmp::Ordering {
    let (ma, mb) = (&a.metrics, &b.metrics);
    let e1 = |m: &RunMetrics| m.max_e1_after.unwrap_or(f64::INFINITY);
    ma.bounded
        .cmp(&mb.bounded)
        .then(ma.within.cmp(&mb.within))
        .then_with(|| e1(mb).total_cmp(&e1(ma)))
        .then(a.run.cmp(&b.run))
}

impl Summary {
    pub fn of<M: Model>(plan: &Plan<M>, meta: &Meta, rows: &[Row]) -> Summary {
        let s = plan.settings();
        let bounded: Vec<&RunMetrics> = rows.iter().map(|r| &r.metrics).filter(|m| m.bounded).collect();
        let mut order: Vec<&Row> = rows.iter().collect();
        order.sort_by(|a, b| worst_order(a, b));
        let worst = order
            .iter()
            .take(meta.worst)
            .map(|r| Worst {
                run: r.run,
                bounded: r.metrics.bounded,
                within_tol: r.metrics.within,
                max_e1_after: r.metrics.max_e1_after,
                rms_e1_after: r.metrics.rms_e1_after,
                reason: r.metrics.reason.clone(),
                cause: diagnose(&r.metrics, M::Params::NAMES, plan.scenario.controller.mode).map(|(_, d)| d).unwrap_or_default(),
                replay: plan.replay_command(r.run),
                file: format!("worst/run-{:05}.toml", r.run),
            })
            .collect();
        let mut causes: Vec<Cause> = Vec::new();
        for r in rows {
            if let Some((class, _)) = diagnose(&r.metrics, M::Params::NAMES, plan.scenario.controller.mode) {
                match causes.iter_mut().find(|c| c.cause == class) {
                    Some(c) => {
                        c.count += 1;
                        if c.runs.len() < CAUSE_RUNS {
                            c.runs.push(r.run);
                        }
                    }
                    None => causes.push(Cause { cause: class, count: 1, runs: vec![r.run] }),
                }
            }
        }
        // Stable: equal counts keep the order of their first run.
        causes.sort_by(|a, b| b.count.cmp(&a.count));
        Summary {
            scenario: meta.scenario.clone(),
            model: meta.model.clone(),
            hash: meta.hash.clone(),
            seed: meta.seed,
            runs: meta.runs,
            tolerance: s.tolerance,
            transient: s.transient,
            band: s.band,
            bounded: bounded.len(),
            within_tol: rows.iter().filter(|r| r.metrics.within).count(),
            max_e1_after: Dist::of(bounded.iter().filter_map(|m| m.max_e1_after).collect()),
            rms_e1_after: Dist::of(bounded.iter().filter_map(|m| m.rms_e1_after).collect()),
            convergence: Dist::of(bounded.iter().filter_map(|m| m.conv_all).collect()),
            runs_flagged_after: rows.iter().filter(|r| r.metrics.monitor_flagged_after > 0).count(),
            runs_with_law_failures: rows
                .iter()
                .filter(|r| r.metrics.singular_d + r.metrics.sqrt_domain + r.metrics.non_finite > 0)
                .count(),
            causes,
            worst,
        }
    }

    /// `summary.md`.
    pub fn markdown<M: Model>(&self, plan: &Plan<M>) -> String {
        use crate::report::fmt_num as f;
        let s = plan.settings();
        let n = self.runs as f64;
        let pct = |k: usize| format!("{k} / {} ({:.1} %)", self.runs, 100.0 * k as f64 / n);
        let mut o = String::new();
        let _ = writeln!(o, "# Sweep of `{}`: {} runs, seed {}\n", self.scenario, self.runs, self.seed);
        let _ = writeln!(
            o,
            "Model `{}`, scenario hash {}. Run k draws from ChaCha8 (seed {}, stream k) only; each draw is uniform on its range.\n",
            self.model, self.hash, self.seed
        );
        let _ = writeln!(o, "What each run draws:\n");
        let errs: Vec<String> = s
            .initial_error
            .iter()
            .enumerate()
            .filter(|(_, d)| **d > 0.0)
            .map(|(i, d)| format!("{} ±{}", M::Params::NAMES[i], short(*d)))
            .collect();
        let fixed = plan.scenario.controller.mode == ControllerMode::Fixed;
        if !errs.is_empty() && fixed {
            let _ = writeln!(o, "- fixed estimates θ̂ = (1 + δ)·θ (controller.estimate_factors): {}", errs.join(", "));
        } else if !errs.is_empty() {
            let _ = writeln!(o, "- initial estimates θ̂(0) = (1 + δ)·θ: {}", errs.join(", "));
        }
        for c in &s.changes {
            match c.kind {
                ChangeKind::Step => {
                    let _ = writeln!(
                        o,
                        "- step of `{}` ({}): factor {} … {} at {} … {} s",
                        c.name,
                        c.table,
                        short(c.size.0),
                        short(c.size.1),
                        short(c.time.0),
                        short(c.time.1)
                    );
                }
                ChangeKind::Drop => {
                    let _ = writeln!(
                        o,
                        "- drop of `{}` ({}): {} … {} % over {} s from {} … {} s",
                        c.name,
                        c.table,
                        short(100.0 * c.size.0),
                        short(100.0 * c.size.1),
                        short(c.ramp),
                        short(c.time.0),
                        short(c.time.1)
                    );
                }
            }
        }
        for &(i, lo, hi) in &s.noise_sigma {
            let _ = writeln!(o, "- sensor noise σ of {}: {} … {}", M::State::NAMES[i], short(lo), short(hi));
        }
        if s.reseed {
            let _ = writeln!(o, "- noise.seed and dither.seed");
        }
        let _ = writeln!(
            o,
            "\nTransients: [e, e + {} s) after t = 0 and after every breakpoint of every truth schedule (a step's time, a ramp's start and end).\n",
            short(self.transient)
        );
        let _ = writeln!(o, "| runs | count |\n|---|---:|");
        let _ =
            writeln!(o, "| bounded (ran to the end, states finite and within their bounds) | {} |", pct(self.bounded));
        let _ = writeln!(
            o,
            "| max abs(e1) after the transients ≤ {}{} | {} |",
            f(Some(self.tolerance)),
            e1_units::<M>().1,
            pct(self.within_tol)
        );
        if <M::Params as Vector>::N == 0 {
            let _ = writeln!(o, "| all estimates within ±{} % before the first change | — (the model estimates none) |", short(100.0 * self.band));
        } else if fixed {
            let _ = writeln!(
                o,
                "| fixed estimates all within ±{} % (controller.mode = \"fixed\": no identifier) | {} |",
                short(100.0 * self.band),
                pct(self.convergence.n)
            );
        } else {
            let _ = writeln!(
                o,
                "| all estimates within ±{} % before the first change | {} |",
                short(100.0 * self.band),
                pct(self.convergence.n)
            );
        }
        let _ = writeln!(o, "| monitor flagged after the transients | {} |", pct(self.runs_flagged_after));
        let _ = writeln!(
            o,
            "| law not evaluable in some period (singular D, sqrt domain, non-finite) | {} |",
            pct(self.runs_with_law_failures)
        );
        let _ =
            writeln!(o, "\n| over the bounded runs | n | min | median | p90 | max |\n|---|---:|---:|---:|---:|---:|");
        let eu = e1_units::<M>().0;
        for (name, d) in [
            (format!("max abs(e1) after the transients{eu}"), &self.max_e1_after),
            (format!("RMS e1 after the transients{eu}"), &self.rms_e1_after),
            ("convergence of all estimates [s]".to_string(), &self.convergence),
        ]
        .into_iter()
        .take(if fixed || <M::Params as Vector>::N == 0 { 2 } else { 3 })
        {
            let _ = writeln!(o, "| {name} | {} | {} | {} | {} | {} |", d.n, f(d.min), f(d.median), f(d.p90), f(d.max));
        }
        if !self.causes.is_empty() {
            let _ = writeln!(
                o,
                "\nLost runs (unbounded or outside the tolerance) by cause, the first that applies (`sim::sweep::diagnose`):\n"
            );
            let _ = writeln!(o, "| cause | runs | first runs |\n|---|---:|---|");
            for c in &self.causes {
                let runs: Vec<String> = c.runs.iter().map(u64::to_string).collect();
                let more = if c.count > c.runs.len() { ", …" } else { "" };
                let _ = writeln!(o, "| {} | {} | {}{more} |", c.cause, c.count, runs.join(", "));
            }
        }
        let _ = writeln!(
            o,
            "\nWorst runs (unbounded first, then outside the tolerance, then by max abs(e1) after the transients):\n"
        );
        let _ = writeln!(
            o,
            "| run | bounded | max abs(e1) after{eu} | RMS e1 after{eu} | replay | why |\n|---:|---|---:|---:|---|---|"
        );
        for w in &self.worst {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | `{}` or `ehs run {}` | {} |",
                w.run,
                if w.bounded { "yes" } else { "no" },
                f(w.max_e1_after),
                f(w.rms_e1_after),
                w.replay,
                w.file,
                if w.cause.is_empty() { "within the tolerance".to_string() } else { w.cause.replace('|', "/") }
            );
        }
        o
    }
}

/// The unit of e1 (the first state's, from its doc) as ` [rad]` and ` rad` ("" when the doc has
/// none).
fn e1_units<M: Model>() -> (String, String) {
    let u = crate::record::Layout::of::<M>().e1_unit();
    if u.is_empty() {
        (String::new(), String::new())
    } else {
        (format!(" {u}"), format!(" {}", u.trim_start_matches('[').trim_end_matches(']')))
    }
}

fn short(v: f64) -> String {
    format!("{}", (v * 1e9).round() / 1e9)
}

/// Writes the summary, figures and worst runs of a complete sweep; returns the summary text.
fn finish<M: Model>(plan: &Plan<M>, meta: &Meta, rows: &[Row], out: &Path) -> Result<String, String> {
    let summary = Summary::of(plan, meta, rows);
    let p = out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())? + "\n").map_err(io(&p))?;
    let md = summary.markdown(plan);
    let p = out.join("summary.md");
    std::fs::write(&p, &md).map_err(io(&p))?;
    let bounded: Vec<&RunMetrics> = rows.iter().map(|r| &r.metrics).filter(|m| m.bounded).collect();
    let note = |n: usize| format!("{n} of {} runs (bounded ones with a value)", meta.runs);
    let e1: Vec<f64> = bounded.iter().filter_map(|m| m.max_e1_after).collect();
    let rms: Vec<f64> = bounded.iter().filter_map(|m| m.rms_e1_after).collect();
    let conv: Vec<f64> = bounded.iter().filter_map(|m| m.conv_all).collect();
    let name = &meta.scenario;
    let tol = summary.tolerance;
    let figs = [
        crate::plot::write_histogram(
            &out.join("hist_max_e1_after.png"),
            &format!("{name}: max abs(e1) after the transients, {} runs", meta.runs),
            &format!("max abs(e1) after the transients{} (log scale)", e1_units::<M>().0),
            &e1,
            true,
            Some((tol, format!("tolerance {}{}", crate::report::fmt_num(Some(tol)), e1_units::<M>().1))),
            &note(e1.len()),
        ),
        crate::plot::write_histogram(
            &out.join("hist_rms_e1_after.png"),
            &format!("{name}: RMS e1 after the transients, {} runs", meta.runs),
            &format!("RMS e1 after the transients{} (log scale)", e1_units::<M>().0),
            &rms,
            true,
            None,
            &note(rms.len()),
        ),
        crate::plot::write_histogram(
            &out.join("hist_convergence.png"),
            &format!("{name}: time until every estimate stays within ±{} %", short(100.0 * summary.band)),
            "convergence time of all estimates [s]",
            &conv,
            false,
            None,
            &note(conv.len()),
        ),
    ];
    for f in figs {
        f.map_err(|e| e.to_string())?;
    }
    let dir = out.join("worst");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    for w in &summary.worst {
        let p = out.join(&w.file);
        std::fs::write(&p, plan.run_file(w.run)?).map_err(io(&p))?;
    }
    Ok(md)
}

// =============================================================================================
// Merge

/// A shard's folder, read.
pub struct ShardDir {
    pub dir: PathBuf,
    pub meta: Meta,
    pub scenario_text: String,
}

/// Reads `sweep.json` and `scenario.toml` of a sweep's or shard's folder.
pub fn read_shard(dir: &Path) -> Result<ShardDir, String> {
    let p = dir.join("sweep.json");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| format!("{}: {e} (not a folder written by `ehs sweep`?)", p.display()))?;
    let meta: Meta = serde_json::from_str(&text).map_err(io(&p))?;
    if meta.format != FORMAT {
        return Err(format!("{}: format {} (this ehs reads format {FORMAT})", p.display(), meta.format));
    }
    let p = dir.join("scenario.toml");
    let scenario_text = std::fs::read_to_string(&p).map_err(io(&p))?;
    Ok(ShardDir { dir: dir.to_path_buf(), meta, scenario_text })
}

fn read_rows(path: &Path, columns: &[String], n_draws: usize, params: &[&str]) -> Result<Vec<Row>, String> {
    let mut r = csv::Reader::from_path(path).map_err(io(path))?;
    let header: Vec<String> = r.headers().map_err(io(path))?.iter().map(String::from).collect();
    if header != columns {
        return Err(format!(
            "{}: columns differ from this sweep's (a file from another build or edited?)\n  found:    {}\n  expected: {}",
            path.display(),
            header.join(","),
            columns.join(",")
        ));
    }
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let line = i + 2;
        let rec = rec.map_err(|e| format!("{}:{line}: {e}", path.display()))?;
        let f: Vec<&str> = rec.iter().collect();
        let run = f[0].parse().map_err(|_| format!("{}:{line}: run `{}` is not an index", path.display(), f[0]))?;
        let draws = f[1..1 + n_draws].iter().map(|s| s.to_string()).collect();
        let metrics =
            RunMetrics::parse(&f[1 + n_draws..], params).map_err(|e| format!("{}:{line}: {e}", path.display()))?;
        rows.push(Row { run, draws, metrics });
    }
    Ok(rows)
}

/// Joins the shards' folders into `out` with the same files a whole sweep writes. Every shard
/// must be of the same sweep (format, model, scenario hash, seed, runs, shard count) and each
/// shard present once with exactly its runs. `worst`: override the number of worst runs listed.
pub fn merge<M: Model>(shards: &[ShardDir], out: &Path, worst: Option<usize>) -> Result<String, String> {
    let first = shards.first().ok_or("no folder to merge")?;
    let m0 = &first.meta;
    for s in shards {
        let m = &s.meta;
        let differ = |what: &str, a: String, b: String| {
            format!("{} and {} are not from the same sweep: {what} {a} ≠ {b}", first.dir.display(), s.dir.display())
        };
        if m.model != m0.model {
            return Err(differ("model", m0.model.clone(), m.model.clone()));
        }
        if m.hash != m0.hash {
            return Err(differ("scenario hash", m0.hash.clone(), m.hash.clone()));
        }
        if m.seed != m0.seed {
            return Err(differ("seed", m0.seed.to_string(), m.seed.to_string()));
        }
        if m.runs != m0.runs {
            return Err(differ("runs", m0.runs.to_string(), m.runs.to_string()));
        }
        if m.shard.count != m0.shard.count {
            return Err(differ("shard count", m0.shard.count.to_string(), m.shard.count.to_string()));
        }
        // Which shard's `--worst` the merge kept depended on the folders' order.
        if worst.is_none() && m.worst != m0.worst {
            return Err(format!(
                "{} and {} were run with --worst {} and {}: give sweep-merge --worst W",
                first.dir.display(),
                s.dir.display(),
                m0.worst,
                m.worst
            ));
        }
        let h = scenario_hash(&m.model, &s.scenario_text);
        if h != m.hash {
            return Err(format!(
                "{}: scenario.toml hashes to {h}, sweep.json says {} (edited, or written by a build with other bench numbers)",
                s.dir.display(),
                m.hash
            ));
        }
    }
    let n = m0.shard.count;
    let mut by_index: Vec<Option<&ShardDir>> = vec![None; n as usize];
    for s in shards {
        if s.meta.shard.index >= n {
            return Err(format!("{}: shard {} is not a shard (index ≥ count)", s.dir.display(), s.meta.shard));
        }
        let slot = &mut by_index[s.meta.shard.index as usize];
        if let Some(other) = slot {
            return Err(format!("shard {} given twice: {} and {}", s.meta.shard, other.dir.display(), s.dir.display()));
        }
        *slot = Some(s);
    }
    let missing: Vec<String> =
        by_index.iter().enumerate().filter(|(_, s)| s.is_none()).map(|(k, _)| format!("{k}/{n}")).collect();
    if !missing.is_empty() {
        return Err(format!(
            "incomplete: shard{} {} of the {} runs missing (give every shard's folder)",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            m0.runs
        ));
    }
    // Shard 0's metadata, whatever the order of the folders (its `arg` names the scenario in
    // the replay commands).
    let m0 = by_index[0].map_or(m0, |s| &s.meta);
    let base_dir = (!crate::scenario::bundled_names().contains(&m0.arg.as_str()))
        .then(|| Path::new(&m0.arg).parent().map(Path::to_path_buf))
        .flatten();
    let source = Source { text: first.scenario_text.clone(), label: m0.arg.clone(), base_dir };
    let plan = Plan::<M>::new(&m0.arg, source, m0.seed)?;
    let columns = plan.columns();
    let n_draws = plan.draw_columns().len();
    let mut rows = Vec::with_capacity(m0.runs as usize);
    for s in by_index.into_iter().flatten() {
        let p = s.dir.join("runs.csv");
        let got = read_rows(&p, &columns, n_draws, M::Params::NAMES)?;
        let want: Vec<u64> = s.meta.shard.runs(m0.runs).collect();
        let have: Vec<u64> = got.iter().map(|r| r.run).collect();
        if have != want {
            let show = |v: &[u64]| {
                let head: Vec<String> = v.iter().take(8).map(u64::to_string).collect();
                format!("{}{} ({} runs)", head.join(", "), if v.len() > 8 { ", …" } else { "" }, v.len())
            };
            return Err(format!(
                "{}: shard {} must hold runs {}, it holds {}",
                p.display(),
                s.meta.shard,
                show(&want),
                show(&have)
            ));
        }
        rows.extend(got);
    }
    rows.sort_by_key(|r| r.run);
    let meta = Meta { shard: Shard::WHOLE, worst: worst.unwrap_or(m0.worst), ..m0.clone() };
    write_sweep(&plan, &meta, &rows, out)
}
