//! Scenarios: the bench's numbers (one documented file) and the experiments that override them.
//!
//! This module owns: `scenarios/bench.toml` (every number of the bench with its source, embedded
//! with `include_str!`), the scenario file schema, the bundled scenarios, the merge of a scenario's
//! overrides onto the bench, the validation of the result into plain typed values, the conversion
//! of physical parameters into the model's (wa, wb, wc, pa, pb, pc, ra, rb), and law.md's
//! sampling criterion for the gains.
//! It does not own: the run loop, the controller, the plant's integration.
//!
//! # Schema
//! A scenario file is TOML with the required top-level keys `name` (string), `description`
//! (string) and `duration` (s), and optional tables with the same keys as `bench.toml`:
//! `[physical] [sim] [load] [beta] [supply] [friction] [noise] [reference] [dither]
//! \[controller\] \[identifier\]`. A key given in a scenario replaces the bench's value (lists are
//! replaced whole). A misspelt key, a wrong type or a missing required key is an error that names
//! the file, the line and column, and the key (`ScenarioError::Toml`); a value out of range is an
//! error naming the key, its admissible range and where it is in the scenario file
//! (`ScenarioError::Invalid`; a bench value the scenario's own values make wrong is reported in
//! the scenario file too, naming the bench line). Ranges are checked on the effective values
//! (every truth after every step of every schedule acting on it), and everything a run builds
//! before its first step is built at load ([`Scenario::estimate`] included), so that no error
//! comes after the simulation. Physically absurd magnitudes ([`MAX_MAGNITUDE`]) are refused
//! where they are written.

use crate::plant::{Clamp, Factor, NoiseConfig, PlantConfig, PlantError, Schedule, Target, state_on_reference};
use crate::signals::{Base, Dither, FadedSine, Filtered, ReferenceGenerator, SignalError, Sine, Table, Waveform};
use controller::limits::horizon::HorizonSettings;
use controller::step::{LimitConfig, LimitMode, MAX_BOUNDS, StateLimit};
use controller::{Ehs, Known, Model, Params, Vector};
use indexmap::IndexMap;
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// Most control steps a run may take (≈ 0.5 µs each: about 8 minutes of computing).
pub const MAX_STEPS: f64 = 1e9;

/// Most samples a run may log (each ≈ 300 bytes in memory for the paper model, see
/// [`sample_bytes`]).
pub const MAX_LOGGED_SAMPLES: f64 = 2e7;

/// Memory one logged [`crate::record::Sample`] holds for a model of `n` states and `p`
/// parameters \[bytes\]: the struct, and the heap its vectors use past their inline capacity.
pub fn sample_bytes(n: usize, p: usize) -> u64 {
    use crate::record::{Sample, VALUES_INLINE};
    let spill = |len: usize| if len > VALUES_INLINE { len * 8 + 16 } else { 0 };
    (size_of::<Sample>() + spill(n) + 2 * spill(p)) as u64
}

/// Every finite number a scenario file writes is 0 or has a magnitude in
/// [`MIN_MAGNITUDE`, `MAX_MAGNITUDE`]: beyond, products inside the law and the plant
/// (gains × errors, derivatives of the reference, x/q in the quantiser) leave f64's range
/// and every sample would be garbage. ±inf is left to the keys that allow it.
pub const MAX_MAGNITUDE: f64 = 1e100;
/// See [`MAX_MAGNITUDE`].
pub const MIN_MAGNITUDE: f64 = 1e-100;

/// `noise.quantum` of a state: 0 (no quantisation) or within this range, in the state's
/// units. Finer, x/q leaves double precision; coarser, every plausible reading rounds to 0.
pub const QUANTUM_RANGE: (f64, f64) = (1e-12, 1e12);

/// Estimated cost of one control period with the projection (or no limits) \[s\]: plant RK4 +
/// identifier + law + projection + monitor, measured 0.55 µs on a quiet machine and 1.8 µs on
/// a loaded one; taken as 3 µs so the estimate is an upper bound.
pub const STEP_COST: f64 = 3e-6;

/// Estimated cost of one control period in `[limits] mode = "horizon"`, per step of the
/// horizon N \[s\] (measured ≈ 15 µs·N with Clarabel in the loop).
pub const HORIZON_STEP_COST: f64 = 2e-5;

/// Most computing time a run may be estimated to need before it is refused \[s\].
pub const MAX_COMPUTE_SECONDS: f64 = 600.0;

/// The bench defaults of the paper model, documented key by key.
pub const BENCH_TOML: &str = include_str!("../scenarios/bench.toml");

/// What `build.rs` found in `scenarios/`: [`FOUND_BENCHES`] and [`FOUND_SCENARIOS`].
mod found {
    include!(concat!(env!("OUT_DIR"), "/scenarios.rs"));
}
pub use found::{FOUND_BENCHES, FOUND_SCENARIOS};

/// Models that take another model's bench file: the paper model's test variants.
const BENCH_OF: &[(&str, &str)] = &[("ehs_reordered", "ehs"), ("ehs_coulomb", "ehs")];

/// The bench file of each model (by `Model::NAME`): (label, text), the numbers a scenario of that
/// model starts from; `scenarios/bench.toml` for the paper's, `scenarios/NAME-bench.toml` for
/// model `NAME` (found by `build.rs`). A model without one (a model file just added to
/// `controller/models/`) needs scenarios that give every value themselves: a missing one is
/// refused naming the key and the bench file to write.
fn bench_entry(name: &str) -> Option<&'static (&'static str, &'static str, &'static str)> {
    let name = BENCH_OF.iter().find(|(m, _)| *m == name).map_or(name, |(_, b)| b);
    FOUND_BENCHES.iter().find(|b| b.0 == name)
}

/// Where a scenario text sets `model` (1-based line and column), for messages about it.
pub fn model_key_at(text: &str) -> Option<(usize, usize)> {
    locate(text, "model").filter(|(_, exact)| *exact).map(|(span, _)| line_col(text, span.start))
}

/// The model a scenario text names (`model = "…"`, default `ehs`), read before it is resolved
/// so a caller can pick the model type; None when the text is not TOML.
pub fn model_of(text: &str) -> Option<String> {
    let v: toml::Table = toml::from_str(text).ok()?;
    Some(v.get("model").and_then(|m| m.as_str()).unwrap_or("ehs").to_string())
}

/// The bench text of model `name`, if it has one.
pub fn bench_for(name: &str) -> Option<&'static str> {
    bench_entry(name).map(|b| b.2)
}

/// How errors name the bench file of model `name` (None: it has none).
fn bench_label(name: &str) -> Option<&'static str> {
    bench_entry(name).map(|b| b.1)
}

/// Scenarios bundled in the binary: (name, file text), every scenario file of `scenarios/` (a
/// file added there is bundled on the next build), in file-name order.
pub const BUNDLED: &[(&str, &str)] = FOUND_SCENARIOS;

/// Names of the bundled scenarios, in the order of [`BUNDLED`].
pub fn bundled_names() -> Vec<&'static str> {
    BUNDLED.iter().map(|(n, _)| *n).collect()
}

const BENCH_LABEL: &str = "scenarios/bench.toml (bundled)";

// =============================================================================================
// Errors

/// What can go wrong while loading a scenario.
#[derive(Clone, Debug, PartialEq)]
pub enum ScenarioError {
    /// Neither a bundled name nor an existing file.
    Unknown { name: String, available: Vec<String> },
    /// The file could not be read.
    Io { path: String, message: String },
    /// The TOML does not fit the schema (syntax, unknown key, wrong type, missing key).
    /// `line`, `col` are 1-based; `key` is the dotted path (empty if none applies).
    Toml { file: String, line: usize, col: usize, key: String, message: String },
    /// A value is out of range or inconsistent; `file`, `line`, `col` locate where the value
    /// (or, if absent, its table) was written (line 0 if nowhere).
    Invalid { file: String, line: usize, col: usize, key: String, message: String },
    /// A signal (CSV reference, prefilter, dither) could not be built.
    Signal { key: String, error: SignalError },
    /// The plant configuration was refused.
    Plant(PlantError),
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Unknown { name, available } => {
                write!(f, "no bundled scenario and no file named `{name}`; bundled scenarios: {}", available.join(", "))
            }
            ScenarioError::Io { path, message } => write!(f, "{path}: {message}"),
            ScenarioError::Toml { file, line, col, key, message } => {
                if key.is_empty() {
                    write!(f, "{file}:{line}:{col}: {message}")
                } else {
                    write!(f, "{file}:{line}:{col}: key `{key}`: {message}")
                }
            }
            ScenarioError::Invalid { file, line, col, key, message } => {
                write!(f, "{file}:{line}:{col}: key `{key}`: {message}")
            }
            ScenarioError::Signal { key, error } => write!(f, "key `{key}`: {error}"),
            ScenarioError::Plant(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ScenarioError {}

/// 1-based (line, column) of a byte offset; the column counts characters.
fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = text.get(..pos).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The dotted key whose key or value span most tightly contains `pos`.
fn key_at(text: &str, pos: usize) -> String {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &DeValue<'_>, path: &str, pos: usize, best: &mut Option<(usize, String)>) {
        fn consider(best: &mut Option<(usize, String)>, pos: usize, span: std::ops::Range<usize>, p: &str) {
            if span.contains(&pos) && best.as_ref().is_none_or(|(len, _)| span.len() < *len) {
                *best = Some((span.len(), p.to_string()));
            }
        }
        match v {
            DeValue::Table(t) => {
                for (k, val) in t.iter() {
                    let p = if path.is_empty() { k.get_ref().to_string() } else { format!("{path}.{}", k.get_ref()) };
                    consider(best, pos, k.span(), &p);
                    consider(best, pos, val.span(), &p);
                    walk(val.get_ref(), &p, pos, best);
                }
            }
            DeValue::Array(a) => {
                for (i, val) in a.iter().enumerate() {
                    let p = format!("{path}[{i}]");
                    consider(best, pos, val.span(), &p);
                    walk(val.get_ref(), &p, pos, best);
                }
            }
            _ => {}
        }
    }
    let Ok(doc) = DeTable::parse(text) else {
        return String::new();
    };
    let mut best = None;
    walk(&DeValue::Table(doc.into_inner()), "", pos, &mut best);
    best.map(|(_, p)| p).unwrap_or_default()
}

/// Byte span of the key `path` (dotted, no array indices) in `text` and whether it is the key
/// itself (`true`) or only its longest existing prefix (`false`); `None` if not even the first
/// component is there.
fn locate(text: &str, path: &str) -> Option<(std::ops::Range<usize>, bool)> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?.into_inner();
    let mut table = &doc;
    let mut found = None;
    for part in path.split('.') {
        let Some((k, v)) = table.iter().find(|(k, _)| k.get_ref() == part) else {
            return found.map(|s| (s, false));
        };
        found = Some(k.span());
        match v.get_ref() {
            DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found.map(|s| (s, true))
}

/// The first finite float of `text` that is neither 0 nor of a magnitude in
/// [[`MIN_MAGNITUDE`], [`MAX_MAGNITUDE`]]: (dotted key, byte offset, value).
fn out_of_magnitude(text: &str) -> Option<(String, usize, f64)> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &toml::Spanned<DeValue<'_>>, path: &str) -> Option<(String, usize, f64)> {
        match v.get_ref() {
            DeValue::Table(t) => t.iter().find_map(|(k, val)| {
                let p = if path.is_empty() { k.get_ref().to_string() } else { format!("{path}.{}", k.get_ref()) };
                walk(val, &p)
            }),
            DeValue::Array(a) => a.iter().enumerate().find_map(|(i, val)| walk(val, &format!("{path}[{i}]"))),
            DeValue::Float(f) => {
                let x: f64 = f.as_str().replace('_', "").parse().ok()?;
                let bad = x.is_finite() && x != 0.0 && !(MIN_MAGNITUDE..=MAX_MAGNITUDE).contains(&x.abs());
                bad.then(|| (path.to_string(), v.span().start, x))
            }
            _ => None,
        }
    }
    let doc = DeTable::parse(text).ok()?;
    let span = doc.span();
    walk(&toml::Spanned::new(span, DeValue::Table(doc.into_inner())), "")
}

fn toml_error(e: &toml::de::Error, file: &str, text: &str) -> ScenarioError {
    let message = e.message().to_string();
    let span = e.span().unwrap_or(0..0);
    let (line, col) = line_col(text, span.start);
    // an empty span is the document root (e.g. a missing top-level key)
    let mut key = if span.is_empty() { String::new() } else { key_at(text, span.start) };
    // "missing field `x`" points at the table that lacks it: name the key itself
    if let Some(rest) = message.strip_prefix("missing field `")
        && let Some(field) = rest.split('`').next()
    {
        key = if key.is_empty() { field.to_string() } else { format!("{key}.{field}") };
    }
    // "duplicate key" names no key: the span is the second occurrence.
    let message = match message.as_str() {
        "duplicate key" => {
            let k = text.get(span.clone()).unwrap_or("").trim().trim_matches('"').to_string();
            if key.is_empty() {
                key = k.clone();
            }
            format!("duplicate key: `{k}` is set a second time here (a key appears once in its table)")
        }
        _ => message,
    };
    ScenarioError::Toml { file: file.to_string(), line, col, key, message }
}

// =============================================================================================
// File schema: every table has all keys optional; the bench gives all of them.

/// How a field of a scenario table merges onto the bench's: a value replaces, except that a
/// by-name table (`gains = { rho3 = 40.0 }`) replaces only the names it gives.
trait MergeField: Sized {
    fn merge_into(a: &mut Option<Self>, b: Option<Self>) {
        if b.is_some() {
            *a = b;
        }
    }
}
impl MergeField for f64 {}
impl MergeField for bool {}
impl MergeField for u32 {}
impl MergeField for u64 {}
impl MergeField for String {}
impl MergeField for Points {}

/// A list of `[time, value]` pairs (schedule points, reference steps). Each item must have
/// exactly two numbers: a third is an error, never dropped.
#[derive(Default, Clone, Debug, PartialEq)]
struct Points(Vec<(f64, f64)>);

/// A range `[lo, hi]` of a sweep: exactly two numbers, a third is an error, never dropped.
#[derive(Default, Clone, Copy, Debug, PartialEq)]
struct Range2([f64; 2]);

impl<'de> Deserialize<'de> for Range2 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        two_numbers(d, "a range [lo, hi] (2 numbers)").map(|(lo, hi)| Range2([lo, hi]))
    }
}

/// A TOML array of exactly two numbers (`expecting` says which), refused inside its own span
/// (so the error points at it) when it has fewer or more.
fn two_numbers<'de, D: serde::Deserializer<'de>>(d: D, expecting: &'static str) -> Result<(f64, f64), D::Error> {
    use serde::de::{Error, IgnoredAny, SeqAccess, Visitor};
    struct V(&'static str);
    impl<'de> Visitor<'de> for V {
        type Value = (f64, f64);
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str(self.0)
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<(f64, f64), A::Error> {
            let x = a.next_element::<f64>()?.ok_or_else(|| Error::invalid_length(0, &self))?;
            let y = a.next_element::<f64>()?.ok_or_else(|| Error::invalid_length(1, &self))?;
            let mut n = 2;
            while a.next_element::<IgnoredAny>()?.is_some() {
                n += 1;
            }
            if n > 2 { Err(Error::invalid_length(n, &self)) } else { Ok((x, y)) }
        }
    }
    d.deserialize_seq(V(expecting))
}

impl<'de> Deserialize<'de> for Points {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// One item, refused inside its own span (so the error points at it).
        struct Pair((f64, f64));
        impl<'de> Deserialize<'de> for Pair {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                two_numbers(d, "[time, value] (2 numbers)").map(Pair)
            }
        }
        Ok(Points(Vec::<Pair>::deserialize(d)?.into_iter().map(|p| p.0).collect()))
    }
}
impl MergeField for Named<f64> {
    fn merge_into(a: &mut Option<Self>, b: Option<Self>) {
        match (a.as_mut(), b) {
            (Some(a), Some(b)) => a.0.extend(b.0),
            (None, b) => *a = b,
            (_, None) => {}
        }
    }
}
/// `sim.state_limits` is a set of limits: a scenario's replaces the bench's whole (`{}` = none).
impl MergeField for Named<String> {}
impl MergeField for Named<ScheduleT> {
    fn merge_into(a: &mut Option<Self>, b: Option<Self>) {
        match (a.as_mut(), b) {
            (Some(a), Some(b)) => a.0.extend(b.0),
            (None, b) => *a = b,
            (_, None) => {}
        }
    }
}

/// Values by model name (`{ x2 = 0.05, x3 = 0.05 }`), in the order written.
#[derive(Deserialize, Default, Clone, Debug, PartialEq)]
#[serde(transparent)]
struct Named<T>(IndexMap<String, T>);

macro_rules! table {
    ($(#[$m:meta])* $name:ident { $($(#[$fm:meta])* $f:ident : $t:ty),* $(,)? }) => {
        $(#[$m])*
        #[derive(Deserialize, Default, Clone, Debug, PartialEq)]
        #[serde(deny_unknown_fields)]
        struct $name { $($(#[$fm])* $f: Option<$t>),* }
        impl $name {
            #[allow(dead_code)] // `Tables` merges table-wise (merge_deep)
            fn merge(&mut self, o: Self) { $(<$t as MergeField>::merge_into(&mut self.$f, o.$f);)* }
        }
        impl MergeField for $name {
            fn merge_into(a: &mut Option<Self>, b: Option<Self>) {
                match (a.as_mut(), b) {
                    (Some(a), Some(b)) => a.merge(b),
                    (None, b) => *a = b,
                    (_, None) => {}
                }
            }
        }
    };
}

table!(PhysicalT {
    tau_v: f64,
    valve_gain: f64,
    supply_pressure: f64,
    discharge_coefficient: f64,
    oil_density: f64,
    bulk_modulus: f64,
    volume: f64,
    displacement: f64,
    leakage: f64,
    inertia: f64,
    viscous_friction: f64,
    load_torque: f64,
    sigmoid_steepness: f64,
});

table!(SimT {
    sample_time: f64,
    output_interval: f64,
    start_on_reference: bool,
    initial_state: Named<f64>,
    max_step_halvings: u32,
    state_limits: Named<String>,
});

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum SchedKind {
    Steps,
    Linear,
}
impl MergeField for SchedKind {}

table!(ScheduleT { kind: SchedKind, points: Points });
table!(FrictionT { load_coupling: f64 });
table!(NoiseT { sigma: Named<f64>, quantum: Named<f64>, seed: u64 });

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum RefKind {
    Sine,
    Steps,
    Ramp,
    Csv,
}
impl MergeField for RefKind {}

table!(ReferenceT {
    kind: RefKind,
    amplitude: f64,
    frequency: f64,
    phase: f64,
    offset: f64,
    prefilter_omega: f64,
    initial: f64,
    steps: Points,
    start: f64,
    slope: f64,
    stop: f64,
    csv: String,
    sine_start: f64,
    sine_ramp: f64,
});

table!(DitherT { enabled: bool, rms: f64, omega: f64, seed: u64 });

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum ModeT {
    Adaptive,
    Fixed,
}
impl MergeField for ModeT {}

table!(ControllerT {
    mode: ModeT,
    gains: Named<f64>,
    paper_gains: Named<f64>,
    estimate_factors: Named<f64>,
    u_min: f64,
    u_max: f64,
});

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum LimitModeT {
    None,
    Clip,
    Projection,
    Horizon,
}
impl MergeField for LimitModeT {}
impl MergeField for Named<Vec<f64>> {
    fn merge_into(a: &mut Option<Self>, b: Option<Self>) {
        match (a.as_mut(), b) {
            (Some(a), Some(b)) => a.0.extend(b.0),
            (None, b) => *a = b,
            (_, None) => {}
        }
    }
}

table!(LimitsT { mode: LimitModeT, slew: f64, states: Named<Vec<f64>>, barrier_rate: f64, horizon: u32, rate_weight: f64 });

table!(IdentifierT {
    reset_prior: Named<f64>,
    state_limits: Named<f64>,
    p0: f64,
    lambda: f64,
    svf_omega: f64,
    initial_factors: Named<f64>,
    projection_min: f64,
    projection_max: f64,
    excitation_ratio: f64,
    excitation_time: f64,
});

// One perturbation of `[sweep.steps.NAME]` / `[sweep.drops.NAME]`: ranges [lo, hi].
table!(ChangeT { size: Range2, time: Range2, ramp: f64 });
impl MergeField for Range2 {}
/// The sets of `[sweep]` replace the bench's whole (`{}` = none), like `sim.state_limits`.
impl MergeField for Named<ChangeT> {}
impl MergeField for Named<Range2> {}

table!(SweepT {
    initial_error: f64,
    initial_errors: Named<f64>,
    steps: Named<ChangeT>,
    drops: Named<ChangeT>,
    noise_sigma: Named<Range2>,
    reseed: bool,
    transient: f64,
    tolerance: f64,
    band: f64,
    bounds: Named<f64>,
});

table!(Tables {
    physical: PhysicalT,
    params: Named<f64>,
    known: Named<f64>,
    factors: Named<ScheduleT>,
    sim: SimT,
    load: ScheduleT,
    beta: ScheduleT,
    supply: ScheduleT,
    friction: FrictionT,
    noise: NoiseT,
    reference: ReferenceT,
    dither: DitherT,
    controller: ControllerT,
    limits: LimitsT,
    identifier: IdentifierT,
    sweep: SweepT,
});

impl Tables {
    /// Table-wise merge: keys of `o` replace those of `self`.
    fn merge_deep(&mut self, o: Tables) {
        fn m<T: Default>(a: &mut Option<T>, b: Option<T>, f: impl FnOnce(&mut T, T)) {
            if let Some(b) = b {
                f(a.get_or_insert_with(T::default), b);
            }
        }
        m(&mut self.physical, o.physical, PhysicalT::merge);
        <Named<f64>>::merge_into(&mut self.params, o.params);
        <Named<f64>>::merge_into(&mut self.known, o.known);
        <Named<ScheduleT>>::merge_into(&mut self.factors, o.factors);
        m(&mut self.sim, o.sim, SimT::merge);
        m(&mut self.load, o.load, ScheduleT::merge);
        m(&mut self.beta, o.beta, ScheduleT::merge);
        m(&mut self.supply, o.supply, ScheduleT::merge);
        m(&mut self.friction, o.friction, FrictionT::merge);
        m(&mut self.noise, o.noise, NoiseT::merge);
        m(&mut self.reference, o.reference, ReferenceT::merge);
        m(&mut self.dither, o.dither, DitherT::merge);
        m(&mut self.controller, o.controller, ControllerT::merge);
        m(&mut self.limits, o.limits, LimitsT::merge);
        m(&mut self.identifier, o.identifier, IdentifierT::merge);
        m(&mut self.sweep, o.sweep, SweepT::merge);
    }
}

/// A scenario file: required header plus the override tables.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    /// The model the scenario is for (`Model::NAME`); absent: whichever model loads it.
    model: Option<String>,
    name: String,
    description: String,
    duration: f64,
    physical: Option<PhysicalT>,
    params: Option<Named<f64>>,
    known: Option<Named<f64>>,
    factors: Option<Named<ScheduleT>>,
    sim: Option<SimT>,
    load: Option<ScheduleT>,
    beta: Option<ScheduleT>,
    supply: Option<ScheduleT>,
    friction: Option<FrictionT>,
    noise: Option<NoiseT>,
    reference: Option<ReferenceT>,
    dither: Option<DitherT>,
    controller: Option<ControllerT>,
    limits: Option<LimitsT>,
    identifier: Option<IdentifierT>,
    sweep: Option<SweepT>,
}

impl ScenarioFile {
    fn split(self) -> (String, String, f64, Tables) {
        let t = Tables {
            physical: self.physical,
            params: self.params,
            known: self.known,
            factors: self.factors,
            sim: self.sim,
            load: self.load,
            beta: self.beta,
            supply: self.supply,
            friction: self.friction,
            noise: self.noise,
            reference: self.reference,
            dither: self.dither,
            controller: self.controller,
            limits: self.limits,
            identifier: self.identifier,
            sweep: self.sweep,
        };
        (self.name, self.description, self.duration, t)
    }
}

// =============================================================================================
// Resolved, typed values

/// Physical parameters of the bench (bench.toml `[physical]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Physical {
    /// τv, servovalve time constant \[s\].
    pub tau_v: f64,
    /// K, valve opening per volt [cm²/V].
    pub valve_gain: f64,
    /// Ps, supply pressure \[bar\].
    pub supply_pressure: f64,
    /// Cd, discharge coefficient \[-\].
    pub discharge_coefficient: f64,
    /// ρ, oil density [daN·s²/cm⁴].
    pub oil_density: f64,
    /// β, bulk modulus \[bar\].
    pub bulk_modulus: f64,
    /// V, oil volume under compression \[cm³\].
    pub volume: f64,
    /// Dm, motor displacement [cm³/rad].
    pub displacement: f64,
    /// C_L, leakage coefficient [cm³/(s·bar)].
    pub leakage: f64,
    /// J, inertia \[daN·cm·s²\].
    pub inertia: f64,
    /// B, viscous friction \[daN·cm·s\].
    pub viscous_friction: f64,
    /// T_L, nominal load torque \[daN·cm\].
    pub load_torque: f64,
    /// a, sigmoid steepness \[cm⁻²\].
    pub sigmoid_steepness: f64,
}

/// The paper model's parameters from the physical ones (law.md), by name:
///
/// ```text
/// ra = 1/τv        rb = K/τv         Ps = Ps           a = a
/// wa = Dm/J        wb = B/J          wc = T_L/J
/// pa = 2βCd/(V√ρ)  pb = 2βC_L/V      pc = 2βDm/V
/// ```
///
/// With the bench numbers: ra = 50 s⁻¹, rb = 1.325 cm²/(V·s), pa ≈ 4.63e5, pb = 14 s⁻¹,
/// pc = 420 bar/rad, wa = 30, wb = 2 s⁻¹, wc = 2 s⁻². This conversion is the published model's
/// physics written by hand: a model is bound to it by these names, and a bench for another model
/// gives `[params]` and `[known]` by name instead of `[physical]`.
/// The names [`physical_values`] gives values to.
pub const PHYSICAL_NAMES: [&str; 10] = ["wa", "wb", "wc", "pa", "pb", "pc", "ra", "rb", "Ps", "a"];

pub fn physical_values(p: &Physical) -> [(&'static str, f64); 10] {
    let two_beta_over_v = 2.0 * p.bulk_modulus / p.volume;
    [
        ("wa", p.displacement / p.inertia),
        ("wb", p.viscous_friction / p.inertia),
        ("wc", p.load_torque / p.inertia),
        ("pa", two_beta_over_v * p.discharge_coefficient / p.oil_density.sqrt()),
        ("pb", two_beta_over_v * p.leakage),
        ("pc", two_beta_over_v * p.displacement),
        ("ra", 1.0 / p.tau_v),
        ("rb", p.valve_gain / p.tau_v),
        ("Ps", p.supply_pressure),
        ("a", p.sigmoid_steepness),
    ]
}

/// The paper model's (θ, known constants) from the physical parameters (see [`physical_values`]).
pub fn model_params(p: &Physical) -> (Params, Known) {
    let v = physical_values(p);
    let get = |n: &str| v.iter().find(|(k, _)| *k == n).map_or(f64::NAN, |x| x.1);
    (Params::from_fn(|i| get(Params::NAMES[i])), Known::from_fn(|i| get(Known::NAMES[i])))
}

/// Whether the estimates adapt.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerMode {
    /// The identifier feeds θ̂ to the law (Figs. 4–7).
    Adaptive,
    /// θ̂ stays at `ControllerSpec::estimates` (Figs. 8–9).
    Fixed,
}

/// Controller settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSpec<M: Model = Ehs> {
    pub mode: ControllerMode,
    /// ρ in use.
    pub gains: M::Gains,
    /// ρ of the paper's Appendix (for reference and reports), if the bench gives them.
    pub paper_gains: Option<M::Gains>,
    /// Fixed mode: θ̂ = estimate_factors ⊙ nominal θ (fieldwise, by name).
    pub estimate_factors: M::Params,
    /// Fixed mode: the constant estimates θ̂.
    pub estimates: M::Params,
    /// What the controller knows: the nominal constants (the plant's true ones may drift).
    pub known: M::Known,
    /// Input limits (for the paper: valve command \[V\]).
    pub u_min: f64,
    pub u_max: f64,
    /// Everything that limits the command (`[limits]`, with u_min/u_max above).
    pub limits: LimitConfig,
}

/// Identifier settings (the RLS of eq. 16; θ normalised by its nominal values).
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifierSpec<M: Model = Ehs> {
    /// P(0) = p0·I (normalised θ).
    pub p0: f64,
    /// λ of the forgetting recursion α_n = 1 − λ(1 − α_{n−1}).
    pub lambda: f64,
    /// Corner of the state-variable filters [rad/s].
    pub svf_omega: f64,
    /// θ̂(0) = initial_factors ⊙ nominal θ.
    pub initial_factors: M::Params,
    /// θ̂(0).
    pub initial: M::Params,
    /// Projection box θ̂ ∈ [projection_min, projection_max] ⊙ nominal θ.
    pub projection_min: f64,
    pub projection_max: f64,
    /// Prior standard deviation of a parameter jump, in multiples of nominal, by name (sets the
    /// covariance after a reset; 1 where not given).
    pub reset_prior: M::Params,
    /// Plausibility limits |x| of the measured states, by name (a reading beyond is skipped).
    pub state_limits: Vec<(&'static str, f64)>,
    /// Excitation gate: a block learns only while each of its regressors varies by more than
    /// this many times what its noise explains; 0 = off
    /// (`controller::adaptive::AdaptiveSettings::excitation_ratio`).
    pub excitation_ratio: f64,
    /// Time constant of the gate's statistics \[s\].
    pub excitation_time: f64,
}

/// The paper bench's truth-schedule tables and the model names each one scales (the friction
/// coupling adds wb to `load`). A sweep may name one of these instead of a parameter.
pub const SCHEDULE_TABLES: [(&str, &[&str]); 3] =
    [("load", &["wc"]), ("beta", &["pa", "pb", "pc"]), ("supply", &["Ps"])];

/// What `[sweep]` changes in a run (see `crate::sweep` for the draws).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChangeKind {
    /// `[sweep.steps.NAME]`: the factor jumps from 1 to `size` at `time`.
    Step,
    /// `[sweep.drops.NAME]`: the factor falls from 1 to 1 − `size`, linearly over `ramp` s from
    /// `time` (a jump when `ramp` = 0).
    Drop,
}

/// One perturbation of a truth schedule, drawn uniformly in its ranges for every run.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepChange {
    pub kind: ChangeKind,
    /// The name as written (`load`, `tl`, `Ps`): a schedule table or a parameter/constant.
    pub name: String,
    /// The scenario table the run's schedule replaces: `load`, `beta`, `supply` or
    /// `factors.NAME`.
    pub table: String,
    /// Range of the step's factor, or of the drop's fraction lost.
    pub size: (f64, f64),
    /// Range of the time of the step or of the drop's start \[s\].
    pub time: (f64, f64),
    /// Duration of a drop's ramp \[s\] (0 for a step).
    pub ramp: f64,
}

/// `[sweep]`, bound to the model's names: what `ehs sweep` varies from run to run and how it
/// judges a run. The defaults (a bench or scenario without the table) vary only the initial
/// estimates, by ±30 %.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSettings {
    /// Largest initial-estimate error δmax per estimated parameter (model order): θ̂(0) =
    /// (1 + δ)·θ with δ ~ U[−δmax, δmax]; 0 keeps `identifier.initial_factors` (in fixed
    /// mode the draw is the fixed estimate, `controller.estimate_factors`).
    pub initial_error: Vec<f64>,
    /// Steps then drops, each in name order.
    pub changes: Vec<SweepChange>,
    /// σ ranges of the sensor noise: (state index, lo, hi), in state order; other states keep
    /// `noise.sigma`.
    pub noise_sigma: Vec<(usize, f64, f64)>,
    /// Each run draws its own `noise.seed` and `dither.seed`.
    pub reseed: bool,
    /// Length of the transient window after t = 0 and after every truth-schedule breakpoint \[s\].
    pub transient: f64,
    /// |e1| bound after the transients, in x1's units (`sweep.tolerance`: the paper bench's π/40
    /// rad is in its bench file; no default). NaN when missing, with [`Self::problem`] set.
    pub tolerance: f64,
    /// Relative band of the estimates' convergence (0.05 = ±5 %).
    pub band: f64,
    /// |x| bound per state (model order) for "bounded": `sweep.bounds`, else the state's
    /// `identifier.state_limits`, else infinity (finiteness only).
    pub bounds: Vec<f64>,
    /// Why `ehs sweep` cannot judge this scenario (a transient window or a drawn step time
    /// that does not fit in the run), with the key and its file:line:col; `None` when it can.
    /// Kept, not raised, at load: `ehs run` of the same short scenario is fine.
    pub problem: Option<String>,
}

/// The smooth reference.
#[derive(Clone, Debug, PartialEq)]
pub enum ReferenceSpec {
    /// Analytic sine.
    Sine(Sine),
    /// A waveform through the C⁴ prefilter (ω/(s+ω))⁵ of corner `omega` [rad/s].
    Filtered { waveform: Waveform, omega: f64 },
}

/// The dither added to the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DitherSpec {
    /// RMS of r0 \[rad\].
    pub rms: f64,
    /// Corner of each of the five lags [rad/s].
    pub omega: f64,
    pub seed: u64,
}

/// A loaded, validated scenario for model `M`: everything a run needs, as plain values, every
/// per-name setting bound to `M`'s names.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario<M: Model = Ehs> {
    pub name: String,
    pub description: String,
    /// Where it came from: `scenarios/NAME.toml (bundled)` or the file path.
    pub origin: String,
    /// The files it was read from: the scenario file (not for a bundled one) and a reference
    /// CSV, so that a command can refuse to write its outputs over them.
    pub inputs: Vec<PathBuf>,
    /// Run length \[s\].
    pub duration: f64,
    /// Control period and RK4 step h \[s\].
    pub sample_time: f64,
    /// Time between logged samples \[s\] (a multiple of h; see `output_every`).
    pub output_interval: f64,
    /// Physical parameters of the paper's bench, if the bench gives `[physical]`.
    pub physical: Option<Physical>,
    /// Nominal true θ (before schedules act).
    pub nominal: M::Params,
    /// The true plant (its own constants, schedules, sensors).
    pub plant: PlantConfig<M>,
    /// Initial state x(0): on the reference (`sim.start_on_reference`, see
    /// [`state_on_reference`]) or `sim.initial_state`.
    pub x0: M::State,
    pub reference: ReferenceSpec,
    /// A sine added to a steps/ramp/csv reference from `reference.sine_start` on (motion after a
    /// rest), faded in over `reference.sine_ramp`; amplitude, frequency and phase are the
    /// `reference` table's.
    pub then_sine: Option<FadedSine>,
    /// None when `dither.enabled = false` or its RMS is 0.
    pub dither: Option<DitherSpec>,
    pub controller: ControllerSpec<M>,
    /// The identifier's settings: always there in adaptive mode; in fixed mode the bench's, or
    /// None when no file gives an `[identifier]` (a model without a bench file).
    pub identifier: Option<IdentifierSpec<M>>,
    /// The time of the scenario's parameter step, if any (the first change of the `[load]`
    /// schedule, else of any truth schedule) within the run: the report's "step".
    pub step_time: Option<f64>,
    /// What `ehs sweep` varies and how it judges a run (`[sweep]`).
    pub sweep: SweepSettings,
}

/// A run's resources, estimated from the scenario alone ([`Scenario::estimate`]); a run
/// estimated above [`MAX_COMPUTE_SECONDS`] (or [`MAX_STEPS`], [`MAX_LOGGED_SAMPLES`]) is
/// refused at load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Control periods (= RK4 steps).
    pub steps: u64,
    /// Logged samples (rows of timeseries.csv).
    pub samples: u64,
    /// Approximate size of timeseries.csv \[bytes\].
    pub csv_bytes: u64,
    /// Approximate memory held by the logged samples \[bytes\].
    pub memory_bytes: u64,
    /// Approximate computing time \[s\] ([`STEP_COST`] or [`HORIZON_STEP_COST`]·N a step).
    pub seconds: f64,
}

/// law.md's sampling criterion for the e3/e4 mode of A (eq. 29b).
#[derive(Clone, Debug, PartialEq)]
pub struct SamplingCheck {
    /// pa·g used [bar/s per cm²] (largest expected: pa·sqrt(Ps)).
    pub pa_g: f64,
    /// Natural frequency of s² + (ρ3+ρ4)s + ρ3ρ4 + (ρ4/ρ3)(pa·g)² [rad/s].
    pub omega_n: f64,
    /// Its damping ratio.
    pub damping: f64,
    /// 2(ρ3+ρ4) / ((ρ4/ρ3)(pa·g)²·h): > 1 passes; its inverse is how many times it is violated.
    pub margin: f64,
    /// Set when margin ≤ 1.
    pub warning: Option<String>,
}

/// The e3/e4 block of A has characteristic polynomial s² + (ρ3+ρ4)s + ρ3ρ4 + (ρ4/ρ3)(pa·g)²;
/// holding u over a sample h destabilises it unless (ρ4/ρ3)(pa·g)²·h < 2(ρ3+ρ4) (law.md).
/// `pa_g` should be pa·g at its largest, g = sqrt(Ps) (x3·sigm(x4) = 0).
pub fn sampling_criterion(r3: f64, r4: f64, pa_g: f64, h: f64) -> SamplingCheck {
    let stiff = r4 / r3 * pa_g * pa_g;
    let omega_n = (r3 * r4 + stiff).sqrt();
    let damping = (r3 + r4) / (2.0 * omega_n);
    let margin = 2.0 * (r3 + r4) / (stiff * h);
    let warning = (margin <= 1.0).then(|| {
        format!(
            "gains ρ3 = {r3}, ρ4 = {r4} with sample time h = {h} s violate the sampling criterion \
             (ρ4/ρ3)(pa·g)²·h < 2(ρ3+ρ4) by {:.0}× (pa·g = {pa_g:.3e}): the e3/e4 mode at \
             {omega_n:.0} rad/s, damping {damping:.3}, will limit-cycle; lower ρ4/ρ3 or h",
            1.0 / margin
        )
    });
    SamplingCheck { pa_g, omega_n, damping, margin, warning }
}

/// A scenario's text before it is resolved: a bundled one or a file.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    pub text: String,
    /// How errors name it: `scenarios/NAME.toml (bundled)` or the path.
    pub label: String,
    /// Where its relative paths resolve (the file's folder; None: the current directory).
    pub base_dir: Option<PathBuf>,
}

impl Source {
    /// The text of a bundled scenario (see [`bundled_names`]) or of a scenario file.
    pub fn load(name_or_path: &str) -> Result<Source, ScenarioError> {
        if let Some((name, text)) = BUNDLED.iter().find(|(n, _)| *n == name_or_path) {
            return Ok(Source {
                text: text.to_string(),
                label: format!("scenarios/{name}.toml (bundled)"),
                base_dir: None,
            });
        }
        let path = Path::new(name_or_path);
        let looks_like_path = name_or_path.contains(['/', '\\']) || name_or_path.ends_with(".toml");
        if !path.is_file() && !looks_like_path {
            return Err(ScenarioError::Unknown {
                name: name_or_path.to_string(),
                available: bundled_names().iter().map(|s| s.to_string()).collect(),
            });
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::Io { path: path.display().to_string(), message: e.to_string() })?;
        Ok(Source { text, label: path.display().to_string(), base_dir: path.parent().map(Path::to_path_buf) })
    }
}

impl<M: Model> Scenario<M> {
    /// Loads a bundled scenario by name (see [`bundled_names`]) or a scenario file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        let src = Source::load(name_or_path)?;
        Self::from_toml_str(&src.text, &src.label, src.base_dir.as_deref())
    }

    /// Parses scenario text over the bench defaults; relative paths inside it resolve against
    /// `base_dir` (the current directory if `None`).
    pub fn from_toml_str(text: &str, file: &str, base_dir: Option<&Path>) -> Result<Self, ScenarioError> {
        let bench_text = bench_for(M::NAME).unwrap_or("");
        let bench_file = bench_label(M::NAME).unwrap_or(BENCH_LABEL);
        let bench: Tables = toml::from_str(bench_text).map_err(|e| toml_error(&e, bench_file, bench_text))?;
        let sf: ScenarioFile = toml::from_str(text).map_err(|e| toml_error(&e, file, text))?;
        if let Some((key, pos, x)) = out_of_magnitude(text) {
            let (line, col) = line_col(text, pos);
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                line,
                col,
                key,
                message: format!(
                    "{x:e} is physically absurd: a number must be 0 or of magnitude in [{MIN_MAGNITUDE:e}, {MAX_MAGNITUDE:e}]"
                ),
            });
        }
        if let Some(m) = &sf.model
            && m != M::NAME
        {
            let (line, col) = locate(text, "model").map(|(s, _)| line_col(text, s.start)).unwrap_or((1, 1));
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                line,
                col,
                key: "model".into(),
                message: format!("the scenario is for model `{m}`, not `{}`", M::NAME),
            });
        }
        let (name, description, duration, over) = sf.split();
        let mut t = bench;
        t.merge_deep(over);
        let r = Resolver {
            file,
            text,
            bench: bench_text,
            bench_file: bench_label(M::NAME),
            model: M::NAME,
            base_dir,
            inputs: Default::default(),
        };
        r.resolve::<M>(name, description, duration, t)
    }

    /// Logged samples every this many control steps: output_interval / sample_time.
    pub fn output_every(&self) -> usize {
        ((self.output_interval / self.sample_time).round() as usize).max(1)
    }

    /// What the run will cost, estimated before any work (see [`Estimate`]).
    pub fn estimate(&self) -> Estimate {
        let steps = self.steps();
        let samples = steps / self.output_every() as u64 + 1;
        let cols = 8 + 2 * M::State::N + 2 * M::Params::N;
        let per_step = match self.controller.limits.mode {
            LimitMode::Horizon => HORIZON_STEP_COST * self.controller.limits.horizon.horizon as f64,
            _ => STEP_COST,
        };
        Estimate {
            steps,
            samples,
            // ≈ 20 bytes a number in timeseries.csv; in memory a sample is its struct plus what
            // its vectors spill beyond their inline capacity
            csv_bytes: samples * cols as u64 * 20,
            memory_bytes: samples * sample_bytes(M::State::N, M::Params::N),
            seconds: steps as f64 * per_step,
        }
    }

    /// Number of control steps in the run: duration / sample_time, rounded.
    pub fn steps(&self) -> u64 {
        (self.duration / self.sample_time).round() as u64
    }

    /// The reference generator at t = 0 (base reference plus dither held per sample time).
    pub fn reference_generator(&self) -> Result<ReferenceGenerator, SignalError> {
        make_generator(&self.reference, &self.then_sine, &self.dither, self.sample_time, crate::signals::lags_for(M::ORDER)?)
    }

    /// The sampling criterion for the gains in use (paper model only: it needs `rho3`, `rho4`,
    /// `pa` and `Ps`; None for a model without them), with pa·g at its largest over the run.
    pub fn sampling_check(&self) -> Option<SamplingCheck> {
        self.sampling_check_for(&self.controller.gains)
    }

    /// The sampling criterion for other gains on this bench (e.g. `controller.paper_gains`).
    pub fn sampling_check_for(&self, gains: &M::Gains) -> Option<SamplingCheck> {
        let (r3, r4) = (gains.by_name("rho3")?, gains.by_name("rho4")?);
        let pa = self.nominal.by_name("pa")? * self.plant.max_factor(Target::Param(M::Params::index_of("pa")?));
        let ps = self.plant.known.by_name("Ps")? * self.plant.max_factor(Target::Known(M::Known::index_of("Ps")?));
        Some(sampling_criterion(r3, r4, pa * ps.sqrt(), self.sample_time))
    }
}

// =============================================================================================
// Validation

fn make_generator(
    reference: &ReferenceSpec,
    then_sine: &Option<FadedSine>,
    dither: &Option<DitherSpec>,
    h: f64,
    lags: usize,
) -> Result<ReferenceGenerator, SignalError> {
    if then_sine.is_some() && lags > 5 {
        return Err(SignalError::Invalid(format!(
            "reference.sine_start: the later sine is C⁴ (r0..r4), and this model's law needs r0..r{}",
            lags - 1
        )));
    }
    let base = match reference {
        ReferenceSpec::Sine(s) => Base::Sine(*s),
        ReferenceSpec::Filtered { waveform, omega } => {
            Base::Filtered(Filtered::with_lags(waveform.clone(), *omega, lags)?)
        }
    };
    let dither = match dither {
        Some(d) => Some(Dither::with_lags(d.rms, d.omega, h, d.seed, lags)?),
        None => None,
    };
    let g = ReferenceGenerator::new(base, dither);
    Ok(match then_sine {
        Some(s) => g.with_sine(*s),
        None => g,
    })
}

struct Resolver<'a> {
    file: &'a str,
    text: &'a str,
    /// The model's bench text (values not in the scenario come from there; empty if none).
    bench: &'a str,
    /// How errors name the bench file (None: the model has none).
    bench_file: Option<&'a str>,
    model: &'a str,
    base_dir: Option<&'a Path>,
    /// Files read while resolving (a reference CSV): [`Scenario::inputs`].
    inputs: std::cell::RefCell<Vec<PathBuf>>,
}

/// Fieldwise product.
fn scale<V: Vector>(p: &V, f: &V) -> V {
    p.zip_with(f, |a, b| a * b)
}

impl Resolver<'_> {
    /// "model `NAME`" for messages about its names; a scenario without a `model` key is the
    /// paper model's, which it says (a name of another model then reads as a typo otherwise).
    fn model_phrase(&self) -> String {
        if model_key_at(self.text).is_some() {
            format!("model `{}`", self.model)
        } else {
            format!("model `{}` (the scenario has no `model` key, so it is for `{}`)", self.model, self.model)
        }
    }

    /// An `Invalid` error located at `key` in the scenario file. A value the scenario does not
    /// set came from the bench: the error still points into the scenario file (at the key's
    /// table if it has one, else its first line), since the bench alone loads, and names the
    /// bench line the value came from.
    fn invalid(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        let mut message = message.into();
        let at = |text: &str, exact: bool| -> Option<(usize, usize)> {
            let (span, is_exact) = locate(text, key)?;
            (!exact || is_exact).then(|| line_col(text, span.start))
        };
        let (line, col) = match at(self.text, true) {
            Some(lc) => lc,
            None => {
                if let Some((l, c)) = at(self.bench, true) {
                    message.push_str(&format!(
                        " (the value is the bench's, {}:{l}:{c}: the scenario does not set `{key}`)",
                        self.bench_file.unwrap_or(BENCH_LABEL)
                    ));
                }
                at(self.text, false).unwrap_or((1, 1))
            }
        };
        ScenarioError::Invalid { file: self.file.to_string(), line, col, key: key.to_string(), message }
    }

    fn req<T: Clone>(&self, v: &Option<T>, key: &str) -> Result<T, ScenarioError> {
        v.clone().ok_or_else(|| {
            let message = match self.bench_file {
                Some(b) => format!("missing required value (not in the scenario nor in {b})"),
                None => format!(
                    "missing required value: model `{}` has no bench file, so its scenarios give every value \
                     (every key of sim/scenarios/dc-motor-bench.toml, with this model's names; as \
                     sim/scenarios/{}-bench.toml it becomes the model's bench on the next build)",
                    self.model,
                    self.model.replace('_', "-")
                ),
            };
            self.invalid(key, message)
        })
    }

    fn positive(&self, v: f64, key: &str) -> Result<f64, ScenarioError> {
        if v.is_finite() && v > 0.0 { Ok(v) } else { Err(self.invalid(key, format!("{v} must be finite and > 0"))) }
    }

    fn finite(&self, v: f64, key: &str) -> Result<f64, ScenarioError> {
        if v.is_finite() { Ok(v) } else { Err(self.invalid(key, format!("{v} must be finite"))) }
    }

    /// A truth schedule table; absent (a bench without it) means constant 1.
    /// A truth schedule of a run of `duration` s. Steps (kind `steps`) must be at distinct times
    /// ≥ 0 (a second step at one time would hide the first), and those the scenario itself
    /// gives must fall inside the run (a step after the end would never act: the bench's
    /// defaults may, a short scenario over them keeps them silently).
    fn schedule(&self, s: &Option<ScheduleT>, table: &str, duration: f64) -> Result<Schedule, ScenarioError> {
        let Some(s) = s.clone() else { return Ok(Schedule::constant()) };
        let kind = self.req(&s.kind, &format!("{table}.kind"))?;
        let points = self.req(&s.points, &format!("{table}.points"))?.0;
        let key = format!("{table}.points");
        if kind == SchedKind::Steps {
            let ours = locate(self.text, &key).is_some_and(|(_, exact)| exact);
            for (i, &(t, _)) in points.iter().enumerate() {
                if t < 0.0 {
                    return Err(self.invalid(&key, format!("point {i}: a step at {t} s is before the start (t ≥ 0)")));
                }
                if i > 0 && t == points[i - 1].0 {
                    return Err(self.invalid(
                        &key,
                        format!("point {i}: a second step at {t} s (the first would never act): one step per time"),
                    ));
                }
                if ours && t >= duration {
                    return Err(self.invalid(
                        &key,
                        format!("point {i}: a step at {t} s is not inside the run [0, {duration}) s (`duration`)"),
                    ));
                }
            }
        }
        // A linear point after one already past the end never acts (the run ends inside or
        // before the segment the earlier point starts), like a step after the end.
        if kind == SchedKind::Linear
            && locate(self.text, &key).is_some_and(|(_, exact)| exact)
            && let Some(i) = (1..points.len()).find(|&i| points[i - 1].0 >= duration)
        {
            return Err(self.invalid(
                &key,
                format!(
                    "point {i} at {} s never acts: point {} at {} s is already past the run [0, {duration}) s (`duration`)",
                    points[i].0,
                    i - 1,
                    points[i - 1].0
                ),
            ));
        }
        let sch = match kind {
            SchedKind::Steps => Schedule::Steps(points),
            SchedKind::Linear => Schedule::Linear(points),
        };
        sch.validate().map_err(|e| self.invalid(&key, e))?;
        Ok(sch)
    }

    /// Binds a by-name table (`key = { name = value, … }`) to `V`'s names: a name `V` lacks
    /// is an error that lists `V`'s names; a name not given takes `default`, or is an error
    /// naming it when there is no default. Each value must pass `check`.
    fn named<V: Vector>(
        &self,
        t: &Option<Named<f64>>,
        key: &str,
        what: &str,
        default: Option<f64>,
        check: impl Fn(f64) -> Result<(), &'static str>,
    ) -> Result<V, ScenarioError> {
        let empty = Named::default();
        let t = t.as_ref().unwrap_or(&empty);
        for name in t.0.keys() {
            if V::index_of(name).is_none() {
                return Err(self.invalid(
                    &format!("{key}.{name}"),
                    format!("`{name}` is not {what} of {} (it has: {})", self.model_phrase(), V::NAMES.join(", ")),
                ));
            }
        }
        let mut v = V::default();
        for (i, name) in V::NAMES.iter().enumerate() {
            let x = match (t.0.get(*name), default) {
                (Some(x), _) => *x,
                (None, Some(d)) => d,
                (None, None) => {
                    return Err(self.invalid(key, format!("no value for {what} `{name}` (give `{name} = …`)")));
                }
            };
            check(x).map_err(|m| self.invalid(&format!("{key}.{name}"), format!("{x}: {m}")))?;
            v.set(i, x);
        }
        Ok(v)
    }

    fn resolve<M: Model>(
        &self,
        name: String,
        description: String,
        duration: f64,
        t: Tables,
    ) -> Result<Scenario<M>, ScenarioError> {
        let duration = self.positive(duration, "duration")?;
        let finite = |x: f64| if x.is_finite() { Ok(()) } else { Err("must be finite") };
        let positive = |x: f64| if x.is_finite() && x > 0.0 { Ok(()) } else { Err("must be finite and > 0") };
        let non_negative = |x: f64| if x.is_finite() && x >= 0.0 { Ok(()) } else { Err("must be finite and ≥ 0") };

        // physical (the paper's bench) → named values; `[params]` and `[known]` by name on top
        let physical = match &t.physical {
            Some(_) if !PHYSICAL_NAMES.iter().all(|n| M::Params::index_of(n).is_some() || M::Known::index_of(n).is_some()) => {
                return Err(self.invalid(
                    "physical",
                    format!(
                        "[physical] gives the paper bench's parameters ({}); model `{}` has other names: give its \
                         [params] ({}) and [known] ({}) by name instead",
                        PHYSICAL_NAMES.join(", "),
                        M::NAME,
                        M::Params::NAMES.join(", "),
                        M::Known::NAMES.join(", ")
                    ),
                ));
            }
            Some(ph) => {
                macro_rules! phys {
                    ($($f:ident),*) => { Physical { $($f: self.positive(self.req(&ph.$f, concat!("physical.", stringify!($f)))?, concat!("physical.", stringify!($f)))?),* } };
                }
                Some(phys!(
                    tau_v,
                    valve_gain,
                    supply_pressure,
                    discharge_coefficient,
                    oil_density,
                    bulk_modulus,
                    volume,
                    displacement,
                    leakage,
                    inertia,
                    viscous_friction,
                    load_torque,
                    sigmoid_steepness
                ))
            }
            None => None,
        };
        let mut params = t.params.clone().unwrap_or_default();
        let mut known_t = t.known.clone().unwrap_or_default();
        if let Some(ph) = &physical {
            for (n, v) in physical_values(ph) {
                let into = if M::Params::index_of(n).is_some() { &mut params } else { &mut known_t };
                into.0.entry(n.to_string()).or_insert(v);
            }
        }
        let nominal: M::Params = self.named(&Some(params), "params", "an estimated parameter", None, finite)?;
        let known: M::Known = self.named(&Some(known_t), "known", "a known constant", None, finite)?;

        // sim
        let sim = t.sim.clone().unwrap_or_default();
        let h = self.positive(self.req(&sim.sample_time, "sim.sample_time")?, "sim.sample_time")?;
        let out = self.positive(self.req(&sim.output_interval, "sim.output_interval")?, "sim.output_interval")?;
        let ratio = out / h;
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0) {
            return Err(self.invalid(
                "sim.output_interval",
                format!("{out} s must be a whole multiple (≥ 1) of sim.sample_time = {h} s"),
            ));
        }
        if duration < h {
            return Err(self.invalid("duration", format!("{duration} s is shorter than one sample ({h} s)")));
        }
        if out > duration {
            return Err(self.invalid(
                "sim.output_interval",
                format!("{out} s is longer than the run (duration = {duration} s): only its first sample would be logged"),
            ));
        }
        // Resources, estimated before any work: steps to integrate and samples to keep in memory
        // (and write to timeseries.csv, ≈ 400 bytes a row for the paper model).
        let steps = duration / h;
        if steps > MAX_STEPS {
            return Err(self.invalid(
                "duration",
                format!(
                    "{duration} s at sim.sample_time = {h} s is {steps:.3e} steps: more than the limit of {MAX_STEPS:.0e} \
                     (about {:.0} s of computing); shorten the run or lengthen the sample time",
                    MAX_STEPS * STEP_COST
                ),
            ));
        }
        let logged = duration / out;
        if logged > MAX_LOGGED_SAMPLES {
            return Err(self.invalid(
                "sim.output_interval",
                format!(
                    "{duration} s logged every {out} s is {logged:.3e} samples: more than the limit of \
                     {MAX_LOGGED_SAMPLES:.0e} (≈ {:.1} GB in memory); log less often",
                    MAX_LOGGED_SAMPLES * sample_bytes(M::State::N, M::Params::N) as f64 / 1e9
                ),
            ));
        }
        let x0_given: M::State = self.named(&sim.initial_state, "sim.initial_state", "a state", Some(0.0), finite)?;
        let start_on_reference = self.req(&sim.start_on_reference, "sim.start_on_reference")?;
        let max_halvings = self.req(&sim.max_step_halvings, "sim.max_step_halvings")?;
        if max_halvings > 40 {
            return Err(self.invalid("sim.max_step_halvings", format!("{max_halvings} must be ≤ 40")));
        }
        let mut clamps = Vec::new();
        for (state, bound) in sim.state_limits.clone().unwrap_or_default().0 {
            let key = format!("sim.state_limits.{state}");
            let Some(si) = M::State::index_of(&state) else {
                return Err(self.invalid(
                    &key,
                    format!("`{state}` is not a state of {} (it has: {})", self.model_phrase(), M::State::NAMES.join(", ")),
                ));
            };
            let Some(ki) = M::Known::index_of(&bound) else {
                return Err(self.invalid(
                    &key,
                    format!("`{bound}` is not a known constant of {} (it has: {})", self.model_phrase(), M::Known::NAMES.join(", ")),
                ));
            };
            clamps.push(Clamp { state: si, bound: ki });
        }

        // plant: truth schedules as factors on named parameters and constants
        let mut factors: Vec<Factor> = Vec::new();
        let mut factor_keys: Vec<String> = Vec::new();
        let mut push = |this: &Self, target_name: &str, key: &str, schedule: Schedule| -> Result<(), ScenarioError> {
            let target = match (M::Params::index_of(target_name), M::Known::index_of(target_name)) {
                (Some(i), _) => Target::Param(i),
                (None, Some(i)) => Target::Known(i),
                _ => {
                    // [load], [beta], [supply] are the paper bench's tables on its own names: on
                    // another model they name a parameter the user never wrote.
                    let bench_table = SCHEDULE_TABLES.iter().find(|(t, _)| *t == key).map_or(String::new(), |(t, on)| {
                        format!(
                            "; [{t}] is the paper bench's schedule on {}: for model `{}` schedule its own names with [factors.NAME]",
                            on.join(", "),
                            M::NAME
                        )
                    });
                    return Err(this.invalid(
                        key,
                        format!(
                            "`{target_name}` is neither an estimated parameter ({}) nor a known constant ({}) of the model{bench_table}",
                            M::Params::NAMES.join(", "),
                            M::Known::NAMES.join(", ")
                        ),
                    ));
                }
            };
            factors.push(Factor { target, name: target_name.to_string(), schedule });
            factor_keys.push(key.to_string());
            Ok(())
        };
        // The paper bench's tables: load on wc (and, through the friction coupling, wb), the
        // bulk modulus on pa, pb, pc, the supply on Ps.
        let load = self.schedule(&t.load, "load", duration)?;
        let k = match &t.friction {
            Some(fr) => {
                self.finite(self.req(&fr.load_coupling, "friction.load_coupling")?, "friction.load_coupling")?
            }
            None => 0.0,
        };
        // wb = wb0·(1 + k·(L − 1)) keeps the sign of wb0 at every load L of the schedule, for
        // either sign of k: k ∈ (−1/(Lmax − 1), 1/(1 − Lmin)).
        let (lmin, lmax) = (load.min(), load.max());
        let worst = if k * (lmin - 1.0) < k * (lmax - 1.0) { lmin } else { lmax };
        if 1.0 + k * (worst - 1.0) <= 0.0 {
            let lo = if lmax > 1.0 { format!("{:e}", -1.0 / (lmax - 1.0)) } else { "-inf".into() };
            let hi = if lmin < 1.0 { format!("{:e}", 1.0 / (1.0 - lmin)) } else { "inf".into() };
            return Err(self.invalid(
                "friction.load_coupling",
                format!(
                    "{k} makes the friction wb = wb0·(1 + k·(L − 1)) ≤ 0 at load L = {worst}: with this load \
                     schedule (L from {lmin} to {lmax}) k must be in ({lo}, {hi})"
                ),
            ));
        }
        let step_time = load.points().iter().find(|p| p.1 != 1.0).map(|p| p.0);
        if !load.is_constant() {
            push(self, "wc", "load", load.clone())?;
            if k != 0.0 {
                push(self, "wb", "friction.load_coupling", load.affine(k))?;
            }
        }
        let beta = self.schedule(&t.beta, "beta", duration)?;
        if !beta.is_constant() {
            for n in ["pa", "pb", "pc"] {
                push(self, n, "beta", beta.clone())?;
            }
        }
        let supply = self.schedule(&t.supply, "supply", duration)?;
        if !supply.is_constant() {
            push(self, "Ps", "supply", supply)?;
        }
        for (target, st) in t.factors.clone().unwrap_or_default().0 {
            let key = format!("factors.{target}");
            let sch = self.schedule(&Some(st), &key, duration)?;
            push(self, &target, &key, sch)?;
        }
        // Every truth, after every step of every schedule acting on it, keeps the sign of its
        // nominal value and stays finite (the effective value, whichever keys made it).
        let nominal_of = |f: &Factor| match f.target {
            Target::Param(i) => nominal.get(i),
            Target::Known(i) => known.get(i),
        };
        for (i, f) in factors.iter().enumerate() {
            let same: Vec<&Factor> = factors[..=i].iter().filter(|g| g.target == f.target).collect();
            let mut times: Vec<f64> = same.iter().flat_map(|g| g.schedule.points().iter().map(|p| p.0)).collect();
            times.push(f64::NEG_INFINITY);
            for &t in &times {
                let prod: f64 = same.iter().map(|g| g.schedule.value(t)).product();
                let v = nominal_of(f) * prod;
                let in_range = v == 0.0 || (MIN_MAGNITUDE..=MAX_MAGNITUDE).contains(&v.abs());
                if !(prod > 0.0 && in_range) {
                    let key = factor_keys.get(i).cloned().unwrap_or_default();
                    return Err(self.invalid(
                        &key,
                        format!(
                            "the truth of `{}` becomes {v:e} (nominal {:e} × factors {prod:e}) at t = {t} s: \
                             the product of the schedules acting on it must stay > 0 and the truth 0 or of magnitude in [{MIN_MAGNITUDE:e}, {MAX_MAGNITUDE:e}]",
                            f.name,
                            nominal_of(f)
                        ),
                    ));
                }
            }
        }
        // The report's step must lie inside the log (the last logged sample), not only the run.
        let every = ((out / h).round() as u64).max(1);
        let t_last_logged = ((duration / h).round() as u64 / every * every) as f64 * h;
        let step_time = step_time
            .or_else(|| {
                factors
                    .iter()
                    .filter_map(|f| f.schedule.points().iter().find(|p| p.1 != 1.0).map(|p| p.0))
                    .reduce(f64::min)
            })
            .filter(|&ts| ts <= t_last_logged);

        let no = t.noise.clone().unwrap_or_default();
        let sigma: M::State = self.named(&no.sigma, "noise.sigma", "a state", Some(0.0), non_negative)?;
        let (qlo, qhi) = QUANTUM_RANGE;
        let quantum_ok = |x: f64| {
            if x == 0.0 || (qlo..=qhi).contains(&x) {
                Ok(())
            } else {
                Err("must be 0 (none) or within [1e-12, 1e12] in the state's units (QUANTUM_RANGE)")
            }
        };
        let quantum: M::State = self.named(&no.quantum, "noise.quantum", "a state", Some(0.0), quantum_ok)?;
        let noise = NoiseConfig {
            sigma: (0..M::State::N).map(|i| sigma.get(i)).collect(),
            quantum: (0..M::State::N).map(|i| quantum.get(i)).collect(),
            seed: self.req(&no.seed, "noise.seed")?,
        };
        let plant: PlantConfig<M> = PlantConfig { params: nominal, known, factors, noise, max_halvings, clamps };
        plant.validate().map_err(ScenarioError::Plant)?;

        // reference
        let rf = t.reference.clone().unwrap_or_default();
        let kind = self.req(&rf.kind, "reference.kind")?;
        let ref_kind = kind;
        let reference = match kind {
            RefKind::Sine => ReferenceSpec::Sine(Sine {
                amplitude: self.finite(self.req(&rf.amplitude, "reference.amplitude")?, "reference.amplitude")?,
                frequency: self.positive(self.req(&rf.frequency, "reference.frequency")?, "reference.frequency")?,
                phase: self.finite(self.req(&rf.phase, "reference.phase")?, "reference.phase")?,
                offset: self.finite(self.req(&rf.offset, "reference.offset")?, "reference.offset")?,
            }),
            _ => {
                let omega = self.positive(
                    self.req(&rf.prefilter_omega, "reference.prefilter_omega")?,
                    "reference.prefilter_omega",
                )?;
                let waveform = match kind {
                    RefKind::Steps => Waveform::Steps {
                        initial: self.req(&rf.initial, "reference.initial")?,
                        steps: self.req(&rf.steps, "reference.steps")?.0,
                    },
                    RefKind::Ramp => Waveform::Ramp {
                        initial: self.req(&rf.initial, "reference.initial")?,
                        start: self.req(&rf.start, "reference.start")?,
                        slope: self.req(&rf.slope, "reference.slope")?,
                        stop: rf.stop,
                    },
                    _ => {
                        let csv = self.req(&rf.csv, "reference.csv")?;
                        let p = PathBuf::from(&csv);
                        let p = match self.base_dir {
                            Some(d) if p.is_relative() => d.join(p),
                            _ => p,
                        };
                        self.inputs.borrow_mut().push(p.clone());
                        Waveform::Table(
                            Table::from_csv_path(&p)
                                .map_err(|error| ScenarioError::Signal { key: "reference.csv".into(), error })?,
                        )
                    }
                };
                // The key of the value the check refuses (the first that is wrong).
                let bad = |x: f64| !x.is_finite();
                let wkey = match &waveform {
                    Waveform::Steps { initial, .. } if bad(*initial) => "reference.initial",
                    Waveform::Steps { .. } => "reference.steps",
                    Waveform::Ramp { initial, .. } if bad(*initial) => "reference.initial",
                    Waveform::Ramp { start, .. } if bad(*start) => "reference.start",
                    Waveform::Ramp { slope, .. } if bad(*slope) => "reference.slope",
                    Waveform::Ramp { stop: Some(_), .. } => "reference.stop",
                    Waveform::Ramp { .. } => "reference.start",
                    Waveform::Table(_) => "reference.csv",
                };
                waveform.validate().map_err(|e| self.invalid(wkey, e.to_string()))?;
                // A ramp the scenario itself starts after the end would never act.
                if let Waveform::Ramp { start, .. } = &waveform
                    && *start >= duration
                    && locate(self.text, "reference.start").is_some_and(|(_, exact)| exact)
                {
                    return Err(self.invalid(
                        "reference.start",
                        format!("the ramp starts at {start} s, not inside the run [0, {duration}) s (`duration`)"),
                    ));
                }
                // Steps the scenario itself gives must fall inside the run (one after the end
                // would never act; the bench's may, under a short scenario).
                if let Waveform::Steps { steps, .. } = &waveform
                    && locate(self.text, "reference.steps").is_some_and(|(_, exact)| exact)
                    && let Some((i, &(t, _))) = steps.iter().enumerate().find(|(_, p)| p.0 >= duration)
                {
                    return Err(self.invalid(
                        "reference.steps",
                        format!("point {i}: a step at {t} s is not inside the run [0, {duration}) s (`duration`)"),
                    ));
                }
                ReferenceSpec::Filtered { waveform, omega }
            }
        };

        let then_sine = match (rf.sine_start, kind) {
            (None, _) => None,
            (Some(_), RefKind::Sine) => {
                return Err(self.invalid(
                    "reference.sine_start",
                    "adds the sine to a steps, ramp or csv reference; kind = \"sine\" is the sine itself",
                ));
            }
            (Some(start), _) => {
                let ramp = self.req(&rf.sine_ramp, "reference.sine_ramp")?;
                let fs = FadedSine {
                    sine: Sine {
                        amplitude: self.req(&rf.amplitude, "reference.amplitude")?,
                        frequency: self.req(&rf.frequency, "reference.frequency")?,
                        phase: self.req(&rf.phase, "reference.phase")?,
                        offset: 0.0,
                    },
                    start,
                    ramp,
                };
                let s = &fs.sine;
                let key = if !s.amplitude.is_finite() {
                    "reference.amplitude"
                } else if !(s.frequency.is_finite() && s.frequency > 0.0) {
                    "reference.frequency"
                } else if !s.phase.is_finite() {
                    "reference.phase"
                } else if start.is_finite() && start >= 0.0 {
                    "reference.sine_ramp"
                } else {
                    "reference.sine_start"
                };
                fs.validate().map_err(|e| self.invalid(key, e.to_string()))?;
                if start >= duration {
                    return Err(self.invalid(
                        "reference.sine_start",
                        format!("the sine sets in at {start} s, not inside the run [0, {duration}) s (`duration`)"),
                    ));
                }
                Some(fs)
            }
        };

        // dither
        let di = t.dither.clone().unwrap_or_default();
        let enabled = self.req(&di.enabled, "dither.enabled")?;
        // Switched off, its other keys are not needed (a model without a bench file need not
        // give them); those given are still checked.
        let rms = match (enabled, &di.rms) {
            (false, None) => 0.0,
            _ => self.req(&di.rms, "dither.rms")?,
        };
        if !(rms.is_finite() && rms >= 0.0) {
            return Err(self.invalid("dither.rms", format!("{rms} must be finite and ≥ 0")));
        }
        let domega = match (enabled, &di.omega) {
            (false, None) => None,
            _ => Some(self.positive(self.req(&di.omega, "dither.omega")?, "dither.omega")?),
        };
        let dseed = match (enabled, &di.seed) {
            (false, None) => None,
            _ => Some(self.req(&di.seed, "dither.seed")?),
        };
        let dither = match (domega, dseed) {
            (Some(omega), Some(seed)) if enabled && rms > 0.0 => Some(DitherSpec { rms, omega, seed }),
            _ => None,
        };

        // controller
        let co = t.controller.clone().unwrap_or_default();
        let mode = match self.req(&co.mode, "controller.mode")? {
            ModeT::Adaptive => ControllerMode::Adaptive,
            ModeT::Fixed => ControllerMode::Fixed,
        };
        let gains: M::Gains = self.named(&co.gains, "controller.gains", "a gain", None, positive)?;
        // ė_i = −ρ_i·e_i + … is corrected once a sample: a mode faster than ρ·h = 2 diverges.
        if let Some(i) = (0..M::Gains::N).find(|&i| gains.get(i) * h >= 2.0) {
            let n = M::Gains::NAMES[i];
            return Err(self.invalid(
                &format!("controller.gains.{n}"),
                format!(
                    "{n} = {} is faster than the sample can correct: ρ·h must be < 2, so {n} < {:e} at sim.sample_time = {h} s",
                    gains.get(i),
                    2.0 / h
                ),
            ));
        }
        let paper_gains: Option<M::Gains> = match &co.paper_gains {
            Some(_) => Some(self.named(&co.paper_gains, "controller.paper_gains", "a gain", None, positive)?),
            None => None,
        };
        let ef: M::Params = self.named(
            &co.estimate_factors,
            "controller.estimate_factors",
            "an estimated parameter",
            Some(1.0),
            positive,
        )?;
        let u_min = self.finite(self.req(&co.u_min, "controller.u_min")?, "controller.u_min")?;
        let u_max = self.finite(self.req(&co.u_max, "controller.u_max")?, "controller.u_max")?;
        if u_min >= u_max {
            // The input's unit from its doc (`/// servovalve command [V]`), none if it has none.
            let unit = crate::record::Layout::of::<M>().u_unit();
            let unit = unit.trim_start_matches('[').trim_end_matches(']');
            let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
            return Err(self.invalid("controller.u_max", format!("u_max = {u_max}{unit} must exceed u_min = {u_min}{unit}")));
        }
        let li = t.limits.clone().unwrap_or_default();
        let lmode = match li.mode.unwrap_or(LimitModeT::Projection) {
            LimitModeT::None => LimitMode::None,
            LimitModeT::Clip => LimitMode::Clip,
            LimitModeT::Projection => LimitMode::Projection,
            LimitModeT::Horizon => LimitMode::Horizon,
        };
        let slew = match li.slew {
            None | Some(0.0) => None,
            Some(v) => Some(self.positive(v, "limits.slew")?),
        };
        let barrier_rate = self.positive(li.barrier_rate.unwrap_or(1.0 / (20.0 * h)), "limits.barrier_rate")?;
        let mut states = Vec::new();
        for (name, b) in li.states.clone().unwrap_or_default().0 {
            let key = format!("limits.states.{name}");
            let Some(i) = M::State::index_of(&name) else {
                return Err(self.invalid(
                    &key,
                    format!("`{name}` is not a state of {} (it has: {})", self.model_phrase(), M::State::NAMES.join(", ")),
                ));
            };
            let [lo, hi] = b[..] else {
                return Err(self.invalid(&key, format!("give [lo, hi], not {} values", b.len())));
            };
            if lo.is_nan() || hi.is_nan() || lo >= hi {
                return Err(self.invalid(&key, format!("[{lo}, {hi}] must have lo < hi")));
            }
            if i + 2 < M::ORDER && lmode != LimitMode::Horizon {
                return Err(self.invalid(
                    &key,
                    format!(
                        "`{name}` is reached by the input only after {} samples: the projection bounds only the last two states ({})",
                        M::ORDER - i,
                        M::State::NAMES[M::ORDER.saturating_sub(2)..].join(", ")
                    ),
                ));
            }
            states.push(StateLimit { state: i, lo, hi });
        }
        if states.len() > MAX_BOUNDS {
            return Err(self.invalid("limits.states", format!("at most {MAX_BOUNDS} state bounds")));
        }
        let n_h = li.horizon.unwrap_or(5);
        if !(1..=50).contains(&n_h) {
            return Err(self.invalid("limits.horizon", format!("{n_h} must be in 1..=50 samples")));
        }
        let r = li.rate_weight.unwrap_or(0.0);
        if !(r.is_finite() && r >= 0.0) {
            return Err(self.invalid("limits.rate_weight", format!("{r} must be finite and ≥ 0")));
        }
        let horizon = HorizonSettings { horizon: n_h as usize, r, ..HorizonSettings::default() };
        let limits = LimitConfig { mode: lmode, u_min, u_max, slew, states, barrier_rate, horizon, h };
        let controller = ControllerSpec {
            mode,
            gains,
            paper_gains,
            estimate_factors: ef,
            estimates: scale(&nominal, &ef),
            known,
            u_min,
            u_max,
            limits,
        };

        // initial state
        let x0 = if start_on_reference {
            let gen_ = crate::signals::lags_for(M::ORDER)
                .and_then(|lags| make_generator(&reference, &then_sine, &dither, h, lags))
                .map_err(|error| ScenarioError::Signal { key: "reference".into(), error })?;
            let mut r = M::Reference::default();
            gen_.fill(|k, v| r.set(k, v), M::Reference::N);
            let (th0, k0) = (plant.truth_at(0.0), plant.known_at(0.0));
            state_on_reference::<M>(&r, &th0, &k0, &gains).map_err(|e| {
                // A zero truth or constant is the usual cause (a divisor of the law): named,
                // and pointed at where the scenario sets it.
                let zeros: Vec<(String, &str)> = (0..M::Params::N)
                    .filter(|&i| th0.get(i) == 0.0)
                    .map(|i| (format!("params.{}", M::Params::NAMES[i]), M::Params::NAMES[i]))
                    .chain(
                        (0..M::Known::N)
                            .filter(|&i| k0.get(i) == 0.0)
                            .map(|i| (format!("known.{}", M::Known::NAMES[i]), M::Known::NAMES[i])),
                    )
                    .collect();
                let key = zeros
                    .iter()
                    .find(|(k, _)| locate(self.text, k).is_some_and(|(_, exact)| exact))
                    .map_or("sim.start_on_reference".to_string(), |(k, _)| k.clone());
                let zero_note = if zeros.is_empty() {
                    String::new()
                } else {
                    let names: Vec<&str> = zeros.iter().map(|z| z.1).collect();
                    format!("; the truth at t = 0 has {} = 0", names.join(" = "))
                };
                self.invalid(
                    &key,
                    format!(
                        "no finite x(0) on the reference at t = 0 ({e}){zero_note}: check [params], [known] and \
                         their factors, [reference], [dither] and the gains"
                    ),
                )
            })?
        } else {
            let k0: M::Known = plant.known_at(0.0);
            for c in &plant.clamps {
                let (x, b) = (x0_given.get(c.state), k0.get(c.bound));
                if x.abs() >= b {
                    let key = format!("sim.initial_state.{}", M::State::NAMES[c.state]);
                    return Err(self.invalid(
                        &key,
                        format!(
                            "|{}(0)| = {} must be below {} = {b} (sim.state_limits)",
                            M::State::NAMES[c.state],
                            x.abs(),
                            M::Known::NAMES[c.bound]
                        ),
                    ));
                }
            }
            x0_given
        };

        // identifier: none in fixed mode when no file describes one (a model without a bench
        // file); a bench's stays (its state_limits bound sweeps).
        let identifier = if mode == ControllerMode::Fixed && t.identifier.is_none() {
            None
        } else {
            Some({
                let id = t.identifier.clone().unwrap_or_default();
                let p0 = self.positive(self.req(&id.p0, "identifier.p0")?, "identifier.p0")?;
                let lambda = self.req(&id.lambda, "identifier.lambda")?;
                if !(lambda > 0.0 && lambda <= 1.0) {
                    return Err(self.invalid("identifier.lambda", format!("{lambda} must be in (0, 1]")));
                }
                let svf_omega = self.positive(self.req(&id.svf_omega, "identifier.svf_omega")?, "identifier.svf_omega")?;
                let inf: M::Params =
                    self.named(&id.initial_factors, "identifier.initial_factors", "an estimated parameter", None, positive)?;
                let pmin =
                    self.positive(self.req(&id.projection_min, "identifier.projection_min")?, "identifier.projection_min")?;
                let pmax =
                    self.positive(self.req(&id.projection_max, "identifier.projection_max")?, "identifier.projection_max")?;
                if pmin >= pmax {
                    return Err(
                        self.invalid("identifier.projection_max", format!("{pmax} must exceed projection_min = {pmin}"))
                    );
                }
                if let Some(i) = (0..M::Params::N).find(|&i| inf.get(i) < pmin || inf.get(i) > pmax) {
                    let n = M::Params::NAMES[i];
                    return Err(self.invalid(
                        &format!("identifier.initial_factors.{n}"),
                        format!("factor {} lies outside the projection box [{pmin}, {pmax}]", inf.get(i)),
                    ));
                }
                let reset_prior: M::Params =
                    self.named(&id.reset_prior, "identifier.reset_prior", "an estimated parameter", Some(1.0), positive)?;
                let mut state_limits = Vec::new();
                for (name, v) in id.state_limits.clone().unwrap_or_default().0 {
                    let key = format!("identifier.state_limits.{name}");
                    let Some(i) = M::State::index_of(&name) else {
                        return Err(self.invalid(
                            &key,
                            format!("`{name}` is not a state of {} (it has: {})", self.model_phrase(), M::State::NAMES.join(", ")),
                        ));
                    };
                    if !(v > 0.0) {
                        return Err(self.invalid(&key, format!("{v} must be > 0 (may be inf)")));
                    }
                    state_limits.push((M::State::NAMES[i], v));
                }
                // The plausibility limits describe the bench's readings: a start beyond them, or sensor
                // noise as large as them, makes every reading implausible.
                for &(n, lim) in &state_limits {
                    let i = M::State::index_of(n).unwrap_or(0);
                    if !start_on_reference && x0.get(i).abs() > lim {
                        return Err(self.invalid(
                            &format!("sim.initial_state.{n}"),
                            format!(
                                "|{n}(0)| = {} is beyond the plausible |{n}| ≤ {lim} (identifier.state_limits.{n})",
                                x0.get(i).abs()
                            ),
                        ));
                    }
                    let q = plant.noise.quantum.get(i).copied().unwrap_or(0.0);
            if q >= lim {
                return Err(self.invalid(
                    &format!("noise.quantum.{n}"),
                    format!(
                        "{q} must be below the plausible |{n}| ≤ {lim} (identifier.state_limits.{n}): every plausible reading would round to 0"
                    ),
                ));
            }
            if sigma.get(i) >= lim {
                        return Err(self.invalid(
                            &format!("noise.sigma.{n}"),
                            format!(
                                "σ = {} must be below the plausible |{n}| ≤ {lim} (identifier.state_limits.{n})",
                                sigma.get(i)
                            ),
                        ));
                    }
                }
                // Optional (a model without a bench file need not give them): the identifier's defaults.
                let excitation_ratio = id.excitation_ratio.unwrap_or(controller::adaptive::DEFAULT_EXCITATION_RATIO);
                if !(excitation_ratio == 0.0 || (excitation_ratio.is_finite() && excitation_ratio > 1.0)) {
                    return Err(self.invalid(
                        "identifier.excitation_ratio",
                        format!("{excitation_ratio} must be 0 (gate off) or > 1 (pure noise gives about 1)"),
                    ));
                }
                let excitation_time = self.positive(
                    id.excitation_time.unwrap_or(controller::adaptive::DEFAULT_EXCITATION_TIME_CONSTANT),
                    "identifier.excitation_time",
                )?;
                IdentifierSpec {
                    excitation_ratio,
                    excitation_time,
                    reset_prior,
                    state_limits,
                    p0,
                    lambda,
                    svf_omega,
                    initial_factors: inf,
                    initial: scale(&nominal, &inf),
                    projection_min: pmin,
                    projection_max: pmax,
                }
            })
        };

        let plausible: &[(&str, f64)] = identifier.as_ref().map_or(&[], |i| &i.state_limits);
        // Only an identifier projects its estimates (fixed ones are drawn without a box).
        let projection = identifier
            .as_ref()
            .filter(|_| mode == ControllerMode::Adaptive)
            .map(|i| (i.projection_min, i.projection_max));
        let sweep = self.sweep::<M>(&t.sweep.clone().unwrap_or_default(), projection, plausible, duration)?;

        if let Some(IdentifierSpec { p0, svf_omega, excitation_time, .. }) =
            identifier.as_ref().filter(|_| mode == ControllerMode::Adaptive).cloned()
        {
            // The identifier's fixed settings, as limits on the scenario keys that meet them.
            let d = controller::identifier::IdentifierSettings::default();
            if d.alpha_max * h >= 0.5 {
                return Err(self.invalid(
                    "sim.sample_time",
                    format!("{h} s is too long for the identifier's forgetting (rate {} s⁻¹): in adaptive mode sample_time must be < {} s", d.alpha_max, 0.5 / d.alpha_max),
                ));
            }
            if excitation_time < h {
                return Err(self.invalid(
                    "identifier.excitation_time",
                    format!("{excitation_time} s must be at least the sample time {h} s"),
                ));
            }
            if svf_omega * h > 0.5 {
                return Err(self.invalid(
                    "identifier.svf_omega",
                    format!("{svf_omega} rad/s is too fast for sim.sample_time = {h} s: svf_omega·h must be ≤ 0.5, so svf_omega ≤ {:e}", 0.5 / h),
                ));
            }
            if p0 > d.p_reset_max {
                return Err(self.invalid(
                    "identifier.p0",
                    format!("{p0} must be ≤ {:e} (the covariance cap after a reset)", d.p_reset_max),
                ));
            }
            if let Some(i) =
                (0..M::Params::N).find(|&i| nominal.get(i).partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater))
            {
                let n = M::Params::NAMES[i];
                return Err(self.invalid(
                    &format!("params.{n}"),
                    format!(
                        "nominal {n} = {} must be > 0 in adaptive mode (the identifier normalises by it)",
                        nominal.get(i)
                    ),
                ));
            }
        }
        // A key the scenario sets that the run would not read is refused, never ignored: what
        // it asks for (a csv file, a horizon, estimate factors) would silently not happen. Not
        // for a model without a bench file: its scenarios are its bench, every key given.
        if self.bench_file.is_some() {
            let sine = ref_kind == RefKind::Sine;
            let added_sine = rf.sine_start.is_some();
            let limited = matches!(lmode, LimitMode::Projection | LimitMode::Horizon);
            // The barrier holds a bound on the second-to-last state (u reaches it through the
            // last one); without such a bound its rate is never read.
            let second_last = M::ORDER.checked_sub(2);
            let barrier = limited && controller.limits.states.iter().any(|b| Some(b.state) == second_last);
            let barrier_why = match second_last {
                Some(i) if limited => format!(
                    "the barrier acts only on a bound on `{}`, the second-to-last state (limits.states.{})",
                    M::State::NAMES[i],
                    M::State::NAMES[i]
                ),
                None => "the barrier acts on the second-to-last state, and this model has one state".into(),
                Some(_) => "the barrier acts only in limits.mode = \"projection\" or \"horizon\"".into(),
            };
            let adaptive = mode == ControllerMode::Adaptive;
            // (dither.seed stays allowed: a sweep that reseeds writes it whatever the dither.)
            let dither_on = enabled;
            let kind_name = match ref_kind {
                RefKind::Sine => "sine",
                RefKind::Steps => "steps",
                RefKind::Ramp => "ramp",
                _ => "csv",
            };
            let of_kind = |k: &str| format!("reference.kind = \"{kind_name}\" does not read it (it is for kind = \"{k}\")");
            let checks: Vec<(&str, bool, String)> = vec![
                ("reference.csv", ref_kind == RefKind::Csv, of_kind("csv")),
                ("reference.steps", ref_kind == RefKind::Steps, of_kind("steps")),
                ("reference.initial", matches!(ref_kind, RefKind::Steps | RefKind::Ramp), of_kind("steps\" or \"ramp")),
                ("reference.start", ref_kind == RefKind::Ramp, of_kind("ramp")),
                ("reference.slope", ref_kind == RefKind::Ramp, of_kind("ramp")),
                ("reference.stop", ref_kind == RefKind::Ramp, of_kind("ramp")),
                ("reference.prefilter_omega", !sine, of_kind("steps\", \"ramp\" or \"csv")),
                ("reference.offset", sine, of_kind("sine")),
                ("reference.amplitude", sine || added_sine, format!("{} (or give reference.sine_start)", of_kind("sine"))),
                ("reference.frequency", sine || added_sine, format!("{} (or give reference.sine_start)", of_kind("sine"))),
                ("reference.phase", sine || added_sine, format!("{} (or give reference.sine_start)", of_kind("sine"))),
                ("reference.sine_ramp", added_sine, "it shapes the sine that reference.sine_start adds".into()),
                ("dither.rms", dither_on, "dither.enabled = false switches the dither off".into()),
                ("dither.omega", dither_on, "dither.enabled = false switches the dither off".into()),
                (
                    "controller.estimate_factors",
                    !adaptive,
                    "controller.mode = \"adaptive\" starts from identifier.initial_factors (estimate_factors are the fixed mode's)".into(),
                ),
                ("identifier", adaptive, "controller.mode = \"fixed\" runs no identifier".into()),
                (
                    "sim.initial_state",
                    !start_on_reference,
                    "sim.start_on_reference = true puts x(0) on the reference (set it to false to start from sim.initial_state)"
                        .into(),
                ),
                ("limits.states", limited, "state bounds act only in limits.mode = \"projection\" or \"horizon\"".into()),
                ("limits.slew", limited, "the slew limit acts only in limits.mode = \"projection\" or \"horizon\"".into()),
                ("limits.barrier_rate", barrier, barrier_why),
                ("limits.horizon", lmode == LimitMode::Horizon, "read only in limits.mode = \"horizon\"".into()),
                ("limits.rate_weight", lmode == LimitMode::Horizon, "read only in limits.mode = \"horizon\"".into()),
                (
                    "friction.load_coupling",
                    !load.is_constant(),
                    "the load-dependent friction needs a [load] schedule that changes the load".into(),
                ),
            ];
            for (key, applies, why) in checks {
                if !applies && locate(self.text, key).is_some_and(|(_, exact)| exact) {
                    return Err(self.invalid(key, format!("does not apply to this run: {why}; remove it or change the mode")));
                }
            }
        }
        let sc = Scenario {
            name,
            description,
            origin: self.file.to_string(),
            inputs: {
                // A scenario read from a file has a base folder; a bundled one or text has none.
                let mut v: Vec<PathBuf> = self.base_dir.map(|_| PathBuf::from(self.file)).into_iter().collect();
                v.extend(self.inputs.take());
                v
            },
            duration,
            sample_time: h,
            output_interval: out,
            physical,
            nominal,
            plant,
            x0,
            reference,
            then_sine,
            dither,
            controller,
            identifier,
            step_time,
            sweep,
        };
        self.dry_run(&sc)?;
        Ok(sc)
    }

    /// `[sweep]` bound to the model's names (defaults in [`SweepSettings`]).
    fn sweep<M: Model>(
        &self,
        sw: &SweepT,
        projection: Option<(f64, f64)>,
        plausible: &[(&str, f64)],
        duration: f64,
    ) -> Result<SweepSettings, ScenarioError> {
        let range =
            |r: Range2, key: &str, lo_min: f64, hi_max: f64, what: &str| -> Result<(f64, f64), ScenarioError> {
                let [lo, hi] = r.0;
                if !(lo.is_finite() && hi.is_finite() && lo >= lo_min && lo <= hi && hi <= hi_max) {
                    return Err(self.invalid(key, format!("[{lo}, {hi}] must be a range {what} (lo ≤ hi)")));
                }
                Ok((lo, hi))
            };
        let default_error = sw.initial_error.unwrap_or(0.3);
        let error_ok = |d: f64, key: &str| -> Result<f64, ScenarioError> {
            if !(d.is_finite() && (0.0..1.0).contains(&d)) {
                return Err(self.invalid(key, format!("{d} must be in [0, 1): θ̂(0) = (1 ± δ)·θ")));
            }
            if let Some((pmin, pmax)) = projection
                && d > 0.0
                && (1.0 - d < pmin || 1.0 + d > pmax)
            {
                return Err(self.invalid(
                    key,
                    format!("1 ± {d} leaves the projection box [{pmin}, {pmax}] (identifier.projection_min/max)"),
                ));
            }
            Ok(d)
        };
        error_ok(default_error, "sweep.initial_error")?;
        let given: M::Params = self.named(
            &sw.initial_errors,
            "sweep.initial_errors",
            "an estimated parameter",
            Some(default_error),
            |_| Ok(()),
        )?;
        let mut initial_error = Vec::with_capacity(M::Params::N);
        for (i, n) in M::Params::NAMES.iter().enumerate() {
            let key = if sw.initial_errors.as_ref().is_some_and(|t| t.0.contains_key(*n)) {
                format!("sweep.initial_errors.{n}")
            } else {
                "sweep.initial_error".to_string()
            };
            initial_error.push(error_ok(given.get(i), &key)?);
        }

        let mut changes: Vec<SweepChange> = Vec::new();
        for (kind, set, table) in
            [(ChangeKind::Step, &sw.steps, "sweep.steps"), (ChangeKind::Drop, &sw.drops, "sweep.drops")]
        {
            // In name order, whatever order the TOML map keeps: the draws' order is fixed.
            let mut set = set.clone().unwrap_or_default().0;
            set.sort_keys();
            for (name, c) in set {
                let key = format!("{table}.{name}");
                let target = if let Some((_, names)) = SCHEDULE_TABLES.iter().find(|(t, _)| *t == name) {
                    if let Some(missing) =
                        names.iter().find(|n| M::Params::index_of(n).is_none() && M::Known::index_of(n).is_none())
                    {
                        return Err(self.invalid(
                            &key,
                            format!(
                                "the schedule table `{name}` scales `{missing}`, which model `{}` does not have",
                                M::NAME
                            ),
                        ));
                    }
                    name.clone()
                } else if M::Params::index_of(&name).is_some() || M::Known::index_of(&name).is_some() {
                    format!("factors.{name}")
                } else {
                    return Err(self.invalid(
                        &key,
                        format!(
                            "`{name}` is neither a truth-schedule table ({}) nor an estimated parameter ({}) nor a known constant ({}) of the model",
                            SCHEDULE_TABLES.map(|t| t.0).join(", "),
                            M::Params::NAMES.join(", "),
                            M::Known::NAMES.join(", ")
                        ),
                    ));
                };
                if let Some(prev) = changes.iter().find(|p| p.table == target) {
                    return Err(
                        self.invalid(&key, format!("`{}` already changes the same schedule ({target})", prev.name))
                    );
                }
                let size = self.req(&c.size, &format!("{key}.size"))?;
                let size = match kind {
                    ChangeKind::Step => {
                        range(size, &format!("{key}.size"), f64::MIN_POSITIVE, f64::INFINITY, "of factors > 0")?
                    }
                    ChangeKind::Drop => {
                        range(size, &format!("{key}.size"), 0.0, 1.0 - 1e-12, "of fractions in [0, 1)")?
                    }
                };
                let time = range(
                    self.req(&c.time, &format!("{key}.time"))?,
                    &format!("{key}.time"),
                    0.0,
                    f64::INFINITY,
                    "of times ≥ 0 s",
                )?;
                let ramp = match (kind, c.ramp) {
                    (ChangeKind::Step, Some(_)) => {
                        return Err(
                            self.invalid(&format!("{key}.ramp"), "a step has no ramp (give it under sweep.drops)")
                        );
                    }
                    (ChangeKind::Step, None) => 0.0,
                    (ChangeKind::Drop, r) => {
                        let r = r.unwrap_or(0.0);
                        if !(r.is_finite() && r >= 0.0) {
                            return Err(self.invalid(&format!("{key}.ramp"), format!("{r} must be finite and ≥ 0 s")));
                        }
                        r
                    }
                };
                changes.push(SweepChange { kind, name, table: target, size, time, ramp });
            }
        }

        let mut noise_sigma = Vec::new();
        for (name, r) in sw.noise_sigma.clone().unwrap_or_default().0 {
            let key = format!("sweep.noise_sigma.{name}");
            let Some(i) = M::State::index_of(&name) else {
                return Err(self.invalid(
                    &key,
                    format!("`{name}` is not a state of {} (it has: {})", self.model_phrase(), M::State::NAMES.join(", ")),
                ));
            };
            let (lo, hi) = range(r, &key, 0.0, f64::INFINITY, "of standard deviations ≥ 0")?;
            noise_sigma.push((i, lo, hi));
        }
        noise_sigma.sort_by_key(|e| e.0);
        let transient = sw.transient.unwrap_or(1.0);
        if !(transient.is_finite() && transient >= 0.0) {
            return Err(self.invalid("sweep.transient", format!("{transient} must be finite and ≥ 0 s")));
        }
        // In the model's own units: no default (π/40 rad is the paper bench's number, in its
        // bench file). Missing, it is the sweep's problem only: `ehs run` never reads it.
        let (tolerance, no_tolerance) = match self.req(&sw.tolerance, "sweep.tolerance") {
            Ok(t) => (self.positive(t, "sweep.tolerance")?, None),
            Err(e) => (f64::NAN, Some(e)),
        };
        let band = self.positive(sw.band.unwrap_or(0.05), "sweep.band")?;
        let bounds: M::State = self.named(&sw.bounds, "sweep.bounds", "a state", Some(f64::INFINITY), |x| {
            if x > 0.0 { Ok(()) } else { Err("must be > 0 (may be inf)") }
        })?;
        // A state not named takes its plausibility limit (`identifier.state_limits`), else none.
        let given = |n: &str| sw.bounds.as_ref().is_some_and(|t| t.0.contains_key(n));
        let bounds = (0..M::State::N).map(|i| {
            let n = M::State::NAMES[i];
            match plausible.iter().find(|p| p.0 == n) {
                Some(p) if !given(n) => p.1,
                _ => bounds.get(i),
            }
        });
        // What a sweep of this run could not judge: a transient window as long as the run, or
        // a change drawn after its end (the bench's ranges are for its own 20 s runs).
        let problem = if let Some(e) = no_tolerance {
            Some(e)
        } else if transient >= duration {
            Some(self.invalid(
                "sweep.transient",
                format!(
                    "{transient} s is not shorter than the run (duration = {duration} s): no sample would be \
                     judged after the transient; give a shorter sweep.transient"
                ),
            ))
        } else {
            changes.iter().find(|c| c.time.1 >= duration).map(|c| {
                let keys = ["steps", "drops"].map(|k| format!("sweep.{k}.{}.time", c.name));
                let exact = |text: &str, k: &str| locate(text, k).is_some_and(|(_, e)| e);
                let key = keys
                    .iter()
                    .find(|k| exact(self.text, k))
                    .or_else(|| keys.iter().find(|k| exact(self.bench, k)))
                    .unwrap_or(&keys[0])
                    .clone();
                self.invalid(
                    &key,
                    format!(
                        "[{}, {}] s: a change drawn at or after the end of the run (duration = {duration} s) never \
                         acts; give times inside the run",
                        c.time.0, c.time.1
                    ),
                )
            })
        };
        Ok(SweepSettings {
            initial_error,
            changes,
            noise_sigma,
            reseed: sw.reseed.unwrap_or(true),
            transient,
            tolerance,
            band,
            bounds: bounds.collect(),
            problem: problem.map(|e| e.to_string()),
        })
    }


    /// Builds what a run builds before its first step (plant, reference, controller) and checks
    /// the estimated computing time, so that whatever they refuse is refused now, naming the
    /// scenario key, not after the load or the run.
    fn dry_run<M: Model>(&self, sc: &Scenario<M>) -> Result<(), ScenarioError> {
        use crate::run::RunError;
        let est = sc.estimate();
        if est.seconds > MAX_COMPUTE_SECONDS {
            return Err(self.invalid(
                "duration",
                format!(
                    "{} s at sim.sample_time = {} s is {:.3e} steps, estimated at {:.0} s of computing: more than the \
                     limit of {MAX_COMPUTE_SECONDS} s; shorten the run or lengthen the sample time",
                    sc.duration, sc.sample_time, est.steps as f64, est.seconds
                ),
            ));
        }
        crate::plant::Plant::new(&sc.plant, sc.x0, controller::plant_rhs::<M>).map_err(ScenarioError::Plant)?;
        sc.reference_generator().map_err(|error| ScenarioError::Signal { key: "reference".into(), error })?;
        let e = match crate::run::build_controller(sc) {
            Ok(_) => return Ok(()),
            Err(e) => e,
        };
        use controller::adaptive::AdaptiveError as A;
        use controller::step::ControllerError as C;
        let key = match &e {
            RunError::Adaptive(A::InvalidSetting { field, .. }) => match *field {
                "lambda" => "identifier.lambda".to_string(),
                "alpha0" | "alpha_max" => "sim.sample_time".into(),
                "svf_bandwidth" => "identifier.svf_omega".into(),
                "p0" | "trace_cap" | "p_reset_max" => "identifier.p0".into(),
                _ => "identifier".into(),
            },
            RunError::Adaptive(A::InvalidParameter { name, reason }) if reason.contains("nominal") => {
                format!("params.{name}")
            }
            RunError::Adaptive(A::InvalidParameter { name, reason }) if reason.contains("reset") => {
                format!("identifier.reset_prior.{name}")
            }
            RunError::Adaptive(A::InvalidParameter { .. }) => "identifier.projection_min".into(),
            RunError::Adaptive(A::InitialOutOfBounds { name, .. }) => format!("identifier.initial_factors.{name}"),
            RunError::Adaptive(A::UnknownState { .. }) => "identifier.state_limits".into(),
            RunError::Controller(C::BadGain { name, .. }) => format!("controller.gains.{name}"),
            RunError::Controller(C::BadKnown { name, .. }) => format!("known.{name}"),
            RunError::Controller(C::BadLimits { .. }) => "controller.u_max".into(),
            RunError::Controller(C::BadRate { .. }) => "limits.barrier_rate".into(),
            RunError::Controller(C::Horizon(_)) => "limits.horizon".into(),
            RunError::Controller(_) => "limits.states".into(),
            _ => "model".into(),
        };
        Err(self.invalid(&key, e.to_string()))
    }
}
