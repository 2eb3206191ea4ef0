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
//! error naming the key and where its value came from (`ScenarioError::Invalid`).

use crate::plant::{NoiseConfig, PlantConfig, PlantError, Schedule, state_on_reference};
use crate::signals::{Base, Dither, Filtered, ReferenceGenerator, SignalError, Sine, Table, Waveform};
use controller::{Gains, Known, Params, State};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// The bench defaults, documented key by key.
pub const BENCH_TOML: &str = include_str!("../scenarios/bench.toml");

/// Scenarios bundled in the binary: (name, file text).
pub const BUNDLED: &[(&str, &str)] = &[
    ("paper-adaptive", include_str!("../scenarios/paper-adaptive.toml")),
    ("paper-adaptive-noisy", include_str!("../scenarios/paper-adaptive-noisy.toml")),
    ("paper-nonadaptive", include_str!("../scenarios/paper-nonadaptive.toml")),
    ("paper-gains", include_str!("../scenarios/paper-gains.toml")),
    ("beta-drop", include_str!("../scenarios/beta-drop.toml")),
    ("supply-drop", include_str!("../scenarios/supply-drop.toml")),
];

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
    ScenarioError::Toml { file: file.to_string(), line, col, key, message }
}

// =============================================================================================
// File schema: every table has all keys optional; the bench gives all of them.

macro_rules! table {
    ($(#[$m:meta])* $name:ident { $($(#[$fm:meta])* $f:ident : $t:ty),* $(,)? }) => {
        $(#[$m])*
        #[derive(Deserialize, Default, Clone, Debug)]
        #[serde(deny_unknown_fields)]
        struct $name { $($(#[$fm])* $f: Option<$t>),* }
        impl $name {
            #[allow(dead_code)] // `Tables` merges table-wise (merge_deep)
            fn merge(&mut self, o: Self) { $(if o.$f.is_some() { self.$f = o.$f; })* }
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
    initial_state: [f64; 4],
    max_step_halvings: u32,
    pressure_limit: bool,
});

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum SchedKind {
    Steps,
    Linear,
}

table!(ScheduleT { kind: SchedKind, points: Vec<(f64, f64)> });
table!(FrictionT { load_coupling: f64 });
table!(NoiseT { sigma: [f64; 4], quantum: [f64; 4], seed: u64 });

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum RefKind {
    Sine,
    Steps,
    Ramp,
    Csv,
}

table!(ReferenceT {
    kind: RefKind,
    amplitude: f64,
    frequency: f64,
    phase: f64,
    offset: f64,
    prefilter_omega: f64,
    initial: f64,
    steps: Vec<(f64, f64)>,
    start: f64,
    slope: f64,
    stop: f64,
    csv: String,
});

table!(DitherT { enabled: bool, rms: f64, omega: f64, seed: u64 });

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename_all = "lowercase")]
enum ModeT {
    Adaptive,
    Fixed,
}

table!(ControllerT {
    mode: ModeT,
    gains: [f64; 4],
    paper_gains: [f64; 4],
    estimate_factors: [f64; 6],
    u_min: f64,
    u_max: f64,
});

table!(IdentifierT {
    p0: f64,
    lambda: f64,
    svf_omega: f64,
    initial_factors: [f64; 6],
    projection_min: f64,
    projection_max: f64,
});

table!(Tables {
    physical: PhysicalT,
    sim: SimT,
    load: ScheduleT,
    beta: ScheduleT,
    supply: ScheduleT,
    friction: FrictionT,
    noise: NoiseT,
    reference: ReferenceT,
    dither: DitherT,
    controller: ControllerT,
    identifier: IdentifierT,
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
        m(&mut self.sim, o.sim, SimT::merge);
        m(&mut self.load, o.load, ScheduleT::merge);
        m(&mut self.beta, o.beta, ScheduleT::merge);
        m(&mut self.supply, o.supply, ScheduleT::merge);
        m(&mut self.friction, o.friction, FrictionT::merge);
        m(&mut self.noise, o.noise, NoiseT::merge);
        m(&mut self.reference, o.reference, ReferenceT::merge);
        m(&mut self.dither, o.dither, DitherT::merge);
        m(&mut self.controller, o.controller, ControllerT::merge);
        m(&mut self.identifier, o.identifier, IdentifierT::merge);
    }
}

/// A scenario file: required header plus the override tables.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    description: String,
    duration: f64,
    physical: Option<PhysicalT>,
    sim: Option<SimT>,
    load: Option<ScheduleT>,
    beta: Option<ScheduleT>,
    supply: Option<ScheduleT>,
    friction: Option<FrictionT>,
    noise: Option<NoiseT>,
    reference: Option<ReferenceT>,
    dither: Option<DitherT>,
    controller: Option<ControllerT>,
    identifier: Option<IdentifierT>,
}

impl ScenarioFile {
    fn split(self) -> (String, String, f64, Tables) {
        let t = Tables {
            physical: self.physical,
            sim: self.sim,
            load: self.load,
            beta: self.beta,
            supply: self.supply,
            friction: self.friction,
            noise: self.noise,
            reference: self.reference,
            dither: self.dither,
            controller: self.controller,
            identifier: self.identifier,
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

/// The model's parameters from the physical ones (law.md):
///
/// ```text
/// ra = 1/τv        rb = K/τv         Ps = Ps           a = a
/// wa = Dm/J        wb = B/J          wc = T_L/J
/// pa = 2βCd/(V√ρ)  pb = 2βC_L/V      pc = 2βDm/V
/// ```
///
/// With the bench numbers: ra = 50 s⁻¹, rb = 1.325 cm²/(V·s), pa ≈ 4.63e5, pb = 14 s⁻¹,
/// pc = 420 bar/rad, wa = 30, wb = 2 s⁻¹, wc = 2 s⁻².
pub fn model_params(p: &Physical) -> (Params, Known) {
    let two_beta_over_v = 2.0 * p.bulk_modulus / p.volume;
    let params = Params {
        wa: p.displacement / p.inertia,
        wb: p.viscous_friction / p.inertia,
        wc: p.load_torque / p.inertia,
        pa: two_beta_over_v * p.discharge_coefficient / p.oil_density.sqrt(),
        pb: two_beta_over_v * p.leakage,
        pc: two_beta_over_v * p.displacement,
    };
    let known = Known { ra: 1.0 / p.tau_v, rb: p.valve_gain / p.tau_v, ps: p.supply_pressure, a: p.sigmoid_steepness };
    (params, known)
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
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerSpec {
    pub mode: ControllerMode,
    /// ρ1..ρ4 in use.
    pub gains: Gains,
    /// ρ1..ρ4 of the paper's Appendix (for reference and reports).
    pub paper_gains: Gains,
    /// Fixed mode: θ̂ = estimate_factors ⊙ nominal θ (order wa, wb, wc, pa, pb, pc).
    pub estimate_factors: [f64; 6],
    /// Fixed mode: the constant estimates θ̂.
    pub estimates: Params,
    /// What the controller knows: ra, rb, the nominal Ps, a (the plant's true Ps may differ).
    pub known: Known,
    /// Valve command limits \[V\].
    pub u_min: f64,
    pub u_max: f64,
}

/// Identifier settings (the RLS of eq. 16; θ normalised by its nominal values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentifierSpec {
    /// P(0) = p0·I6 (normalised θ).
    pub p0: f64,
    /// λ of the forgetting recursion α_n = 1 − λ(1 − α_{n−1}).
    pub lambda: f64,
    /// Corner of the state-variable filters for ẋ2, ẋ3 [rad/s].
    pub svf_omega: f64,
    /// θ̂(0) = initial_factors ⊙ nominal θ.
    pub initial_factors: [f64; 6],
    /// θ̂(0).
    pub initial: Params,
    /// Projection box θ̂ ∈ [projection_min, projection_max] ⊙ nominal θ.
    pub projection_min: f64,
    pub projection_max: f64,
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

/// A loaded, validated scenario: everything a run needs, as plain values.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// Where it came from: `scenarios/NAME.toml (bundled)` or the file path.
    pub origin: String,
    /// Run length \[s\].
    pub duration: f64,
    /// Control period and RK4 step h \[s\].
    pub sample_time: f64,
    /// Time between logged samples \[s\] (a multiple of h; see `output_every`).
    pub output_interval: f64,
    /// Physical parameters.
    pub physical: Physical,
    /// Nominal true θ (from `physical`, before schedules act).
    pub nominal: Params,
    /// The true plant (its own Known, schedules, sensors).
    pub plant: PlantConfig,
    /// Initial state x(0): on the reference (`sim.start_on_reference`, see
    /// [`state_on_reference`]) or `sim.initial_state`.
    pub x0: State,
    pub reference: ReferenceSpec,
    /// None when `dither.enabled = false` or its RMS is 0.
    pub dither: Option<DitherSpec>,
    pub controller: ControllerSpec,
    pub identifier: IdentifierSpec,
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
pub fn sampling_criterion(gains: &Gains, pa_g: f64, h: f64) -> SamplingCheck {
    let (r3, r4) = (gains.rho3, gains.rho4);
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

impl Scenario {
    /// Loads a bundled scenario by name (see [`bundled_names`]) or a scenario file by path.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some((name, text)) = BUNDLED.iter().find(|(n, _)| *n == name_or_path) {
            return Scenario::from_toml_str(text, &format!("scenarios/{name}.toml (bundled)"), None);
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
        let dir = path.parent().map(Path::to_path_buf);
        Scenario::from_toml_str(&text, &path.display().to_string(), dir.as_deref())
    }

    /// Parses scenario text. `file` names it in errors; relative CSV paths are resolved against
    /// `base_dir` (the current directory if `None`).
    pub fn from_toml_str(text: &str, file: &str, base_dir: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let bench: Tables = toml::from_str(BENCH_TOML).map_err(|e| toml_error(&e, BENCH_LABEL, BENCH_TOML))?;
        let sf: ScenarioFile = toml::from_str(text).map_err(|e| toml_error(&e, file, text))?;
        let (name, description, duration, over) = sf.split();
        let mut t = bench;
        t.merge_deep(over);
        let r = Resolver { file, text, base_dir };
        r.resolve(name, description, duration, t)
    }

    /// Logged samples every this many control steps: output_interval / sample_time.
    pub fn output_every(&self) -> usize {
        ((self.output_interval / self.sample_time).round() as usize).max(1)
    }

    /// Number of control steps in the run: duration / sample_time, rounded.
    pub fn steps(&self) -> u64 {
        (self.duration / self.sample_time).round() as u64
    }

    /// The reference generator at t = 0 (base reference plus dither held per sample time).
    pub fn reference_generator(&self) -> Result<ReferenceGenerator, SignalError> {
        make_generator(&self.reference, &self.dither, self.sample_time)
    }

    /// The sampling criterion for the gains in use, with pa·g at its largest over the run:
    /// pa·(largest β ratio)·sqrt(Ps·largest supply factor).
    pub fn sampling_check(&self) -> SamplingCheck {
        self.sampling_check_for(&self.controller.gains)
    }

    /// The sampling criterion for other gains on this bench (e.g. `controller.paper_gains`).
    pub fn sampling_check_for(&self, gains: &Gains) -> SamplingCheck {
        let pa = self.nominal.pa * self.plant.beta.max();
        let ps = self.plant.known.ps * self.plant.supply.max();
        sampling_criterion(gains, pa * ps.sqrt(), self.sample_time)
    }
}

// =============================================================================================
// Validation

fn make_generator(
    reference: &ReferenceSpec,
    dither: &Option<DitherSpec>,
    h: f64,
) -> Result<ReferenceGenerator, SignalError> {
    let base = match reference {
        ReferenceSpec::Sine(s) => Base::Sine(*s),
        ReferenceSpec::Filtered { waveform, omega } => Base::Filtered(Filtered::new(waveform.clone(), *omega)?),
    };
    let dither = match dither {
        Some(d) => Some(Dither::new(d.rms, d.omega, h, d.seed)?),
        None => None,
    };
    Ok(ReferenceGenerator::new(base, dither))
}

struct Resolver<'a> {
    file: &'a str,
    text: &'a str,
    base_dir: Option<&'a Path>,
}

fn gains(a: [f64; 4]) -> Gains {
    Gains { rho1: a[0], rho2: a[1], rho3: a[2], rho4: a[3] }
}

fn scale(p: &Params, f: &[f64; 6]) -> Params {
    let a = p.to_array();
    Params::from_array(std::array::from_fn(|i| a[i] * f[i]))
}

impl Resolver<'_> {
    /// An `Invalid` error located at `key` in the scenario file, else in bench.toml.
    fn invalid(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        let at = |text: &str, file: &str, exact: bool| -> Option<(String, usize, usize)> {
            let (span, is_exact) = locate(text, key)?;
            if exact && !is_exact {
                return None;
            }
            let (l, c) = line_col(text, span.start);
            Some((file.to_string(), l, c))
        };
        // where the value was written, else where its table is
        let (file, line, col) = at(self.text, self.file, true)
            .or_else(|| at(BENCH_TOML, BENCH_LABEL, true))
            .or_else(|| at(self.text, self.file, false))
            .or_else(|| at(BENCH_TOML, BENCH_LABEL, false))
            .unwrap_or_else(|| (self.file.to_string(), 0, 0));
        ScenarioError::Invalid { file, line, col, key: key.to_string(), message: message.into() }
    }

    fn req<T: Clone>(&self, v: &Option<T>, key: &str) -> Result<T, ScenarioError> {
        v.clone().ok_or_else(|| self.invalid(key, "missing required value (not in the scenario nor in bench.toml)"))
    }

    fn positive(&self, v: f64, key: &str) -> Result<f64, ScenarioError> {
        if v.is_finite() && v > 0.0 { Ok(v) } else { Err(self.invalid(key, format!("{v} must be finite and > 0"))) }
    }

    fn finite(&self, v: f64, key: &str) -> Result<f64, ScenarioError> {
        if v.is_finite() { Ok(v) } else { Err(self.invalid(key, format!("{v} must be finite"))) }
    }

    fn schedule(&self, s: &Option<ScheduleT>, table: &str) -> Result<Schedule, ScenarioError> {
        let s = s.clone().unwrap_or_default();
        let kind = self.req(&s.kind, &format!("{table}.kind"))?;
        let points = self.req(&s.points, &format!("{table}.points"))?;
        let sch = match kind {
            SchedKind::Steps => Schedule::Steps(points),
            SchedKind::Linear => Schedule::Linear(points),
        };
        sch.validate().map_err(|e| self.invalid(&format!("{table}.points"), e))?;
        Ok(sch)
    }

    fn resolve(&self, name: String, description: String, duration: f64, t: Tables) -> Result<Scenario, ScenarioError> {
        let duration = self.positive(duration, "duration")?;

        // physical
        let ph = t.physical.clone().unwrap_or_default();
        macro_rules! phys {
            ($($f:ident),*) => { Physical { $($f: self.positive(self.req(&ph.$f, concat!("physical.", stringify!($f)))?, concat!("physical.", stringify!($f)))?),* } };
        }
        let physical = phys!(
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
        );
        let (nominal, known) = model_params(&physical);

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
        let x0a = self.req(&sim.initial_state, "sim.initial_state")?;
        if x0a.iter().any(|v| !v.is_finite()) {
            return Err(self.invalid("sim.initial_state", "values must be finite"));
        }
        let start_on_reference = self.req(&sim.start_on_reference, "sim.start_on_reference")?;
        let max_halvings = self.req(&sim.max_step_halvings, "sim.max_step_halvings")?;
        let pressure_limit = self.req(&sim.pressure_limit, "sim.pressure_limit")?;
        if max_halvings > 40 {
            return Err(self.invalid("sim.max_step_halvings", format!("{max_halvings} must be ≤ 40")));
        }

        // plant
        let load = self.schedule(&t.load, "load")?;
        let beta = self.schedule(&t.beta, "beta")?;
        let supply = self.schedule(&t.supply, "supply")?;
        let fr = t.friction.clone().unwrap_or_default();
        let k = self.finite(self.req(&fr.load_coupling, "friction.load_coupling")?, "friction.load_coupling")?;
        let worst_wb = 1.0 + k * (load.min() - 1.0).min(load.max() - 1.0);
        if worst_wb <= 0.0 {
            return Err(self.invalid("friction.load_coupling", format!("{k} makes the friction wb ≤ 0 at some load")));
        }
        let no = t.noise.clone().unwrap_or_default();
        let sigma = self.req(&no.sigma, "noise.sigma")?;
        let quantum = self.req(&no.quantum, "noise.quantum")?;
        for (key, arr) in [("noise.sigma", sigma), ("noise.quantum", quantum)] {
            if arr.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(self.invalid(key, "values must be finite and ≥ 0"));
            }
        }
        let noise = NoiseConfig { sigma, quantum, seed: self.req(&no.seed, "noise.seed")? };
        let plant = PlantConfig {
            params: nominal,
            known,
            load,
            beta,
            supply,
            friction_load_coupling: k,
            noise,
            max_halvings,
            pressure_limit,
        };
        plant.validate().map_err(ScenarioError::Plant)?;

        // reference
        let rf = t.reference.clone().unwrap_or_default();
        let kind = self.req(&rf.kind, "reference.kind")?;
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
                        steps: self.req(&rf.steps, "reference.steps")?,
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
                        Waveform::Table(
                            Table::from_csv_path(&p)
                                .map_err(|error| ScenarioError::Signal { key: "reference.csv".into(), error })?,
                        )
                    }
                };
                let wkey = match kind {
                    RefKind::Steps => "reference.steps",
                    RefKind::Ramp => "reference.start",
                    _ => "reference.csv",
                };
                waveform.validate().map_err(|e| self.invalid(wkey, e.to_string()))?;
                ReferenceSpec::Filtered { waveform, omega }
            }
        };

        // dither
        let di = t.dither.clone().unwrap_or_default();
        let enabled = self.req(&di.enabled, "dither.enabled")?;
        let rms = self.req(&di.rms, "dither.rms")?;
        if !(rms.is_finite() && rms >= 0.0) {
            return Err(self.invalid("dither.rms", format!("{rms} must be finite and ≥ 0")));
        }
        let domega = self.positive(self.req(&di.omega, "dither.omega")?, "dither.omega")?;
        let dseed = self.req(&di.seed, "dither.seed")?;
        let dither = (enabled && rms > 0.0).then_some(DitherSpec { rms, omega: domega, seed: dseed });

        // initial state
        let x0 = if start_on_reference {
            let r = make_generator(&reference, &dither, h)
                .map_err(|error| ScenarioError::Signal { key: "reference".into(), error })?
                .reference();
            state_on_reference(&r, &plant.truth_at(0.0), &plant.known_at(0.0))
                .map_err(|e| self.invalid("sim.start_on_reference", e))?
        } else {
            let x0 = State::from_array(x0a);
            if x0.x3.abs() >= plant.known_at(0.0).ps {
                return Err(
                    self.invalid("sim.initial_state", format!("|P_L(0)| = {} bar must be below Ps", x0.x3.abs()))
                );
            }
            x0
        };

        // controller
        let co = t.controller.clone().unwrap_or_default();
        let mode = match self.req(&co.mode, "controller.mode")? {
            ModeT::Adaptive => ControllerMode::Adaptive,
            ModeT::Fixed => ControllerMode::Fixed,
        };
        let g = self.req(&co.gains, "controller.gains")?;
        let pg = self.req(&co.paper_gains, "controller.paper_gains")?;
        for (key, arr) in [("controller.gains", g), ("controller.paper_gains", pg)] {
            if arr.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(self.invalid(key, "gains ρ1..ρ4 must be finite and > 0"));
            }
        }
        let ef = self.req(&co.estimate_factors, "controller.estimate_factors")?;
        if ef.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(self.invalid("controller.estimate_factors", "factors must be finite and > 0"));
        }
        let u_min = self.finite(self.req(&co.u_min, "controller.u_min")?, "controller.u_min")?;
        let u_max = self.finite(self.req(&co.u_max, "controller.u_max")?, "controller.u_max")?;
        if u_min >= u_max {
            return Err(self.invalid("controller.u_max", format!("u_max = {u_max} V must exceed u_min = {u_min} V")));
        }
        let controller = ControllerSpec {
            mode,
            gains: gains(g),
            paper_gains: gains(pg),
            estimate_factors: ef,
            estimates: scale(&nominal, &ef),
            known,
            u_min,
            u_max,
        };

        // identifier
        let id = t.identifier.clone().unwrap_or_default();
        let p0 = self.positive(self.req(&id.p0, "identifier.p0")?, "identifier.p0")?;
        let lambda = self.req(&id.lambda, "identifier.lambda")?;
        if !(lambda > 0.0 && lambda <= 1.0) {
            return Err(self.invalid("identifier.lambda", format!("{lambda} must be in (0, 1]")));
        }
        let svf_omega = self.positive(self.req(&id.svf_omega, "identifier.svf_omega")?, "identifier.svf_omega")?;
        let inf = self.req(&id.initial_factors, "identifier.initial_factors")?;
        if inf.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(self.invalid("identifier.initial_factors", "factors must be finite and > 0"));
        }
        let pmin =
            self.positive(self.req(&id.projection_min, "identifier.projection_min")?, "identifier.projection_min")?;
        let pmax =
            self.positive(self.req(&id.projection_max, "identifier.projection_max")?, "identifier.projection_max")?;
        if pmin >= pmax {
            return Err(
                self.invalid("identifier.projection_max", format!("{pmax} must exceed projection_min = {pmin}"))
            );
        }
        if let Some(f) = inf.iter().find(|f| **f < pmin || **f > pmax) {
            return Err(self.invalid(
                "identifier.initial_factors",
                format!("factor {f} lies outside the projection box [{pmin}, {pmax}]"),
            ));
        }
        let identifier = IdentifierSpec {
            p0,
            lambda,
            svf_omega,
            initial_factors: inf,
            initial: scale(&nominal, &inf),
            projection_min: pmin,
            projection_max: pmax,
        };

        Ok(Scenario {
            name,
            description,
            origin: self.file.to_string(),
            duration,
            sample_time: h,
            output_interval: out,
            physical,
            nominal,
            plant,
            x0,
            reference,
            dither,
            controller,
            identifier,
        })
    }
}
