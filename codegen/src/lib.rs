//! Build-time symbolic generator: from a model file to the backstepping law as flat,
//! allocation-free Rust.
//!
//! The road: [`model`] parses and whitelists the file → [`expr`] holds the expressions in a
//! hash-consed arena → [`backstep`] derives the law (α_i, e_i, D, u) → [`schedule`] turns the
//! outputs into a straight-line program (CSE, shared reciprocals, dead code never emitted) →
//! [`emit`] prints it with quote and prettyplease.
//!
//! `build.rs` scripts call [`generate`] and [`write_if_changed`].

pub mod backstep;
pub mod emit;
pub mod expand;
pub mod expr;
pub mod model;
pub mod schedule;
// Derived from the model beyond the law, emitted beside it.
pub mod linearise;
pub mod lyapunov;
pub mod regression;

use std::fmt;
use std::path::{Path, PathBuf};

pub use backstep::Law;
pub use emit::Math;
pub use expr::{Arena, Func, Guard, Id};
pub use model::{Loc, Model, ModelError};
pub use schedule::{Program, Stats};

/// Why generation failed.
#[derive(Debug)]
pub enum Error {
    /// The model file could not be read.
    Io { path: PathBuf, source: std::io::Error },
    /// The model file is malformed or not a strict-feedback chain.
    Model(ModelError),
    /// No output folder: not run by cargo as a build script, and none configured.
    NoOutDir,
    /// A model file whose name cannot name its module in the registry ([`Config::registry`]):
    /// not a Rust identifier, a keyword, or the name of another model or registry item.
    ModelName { path: PathBuf, reason: String },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, source } => write!(f, "{}: cannot read: {source}", path.display()),
            Error::Model(e) => e.fmt(f),
            Error::NoOutDir => {
                write!(f, "no output folder: OUT_DIR is not set (call Config::out_dir outside build.rs)")
            }
            Error::ModelName { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl std::error::Error for Error {}

impl From<ModelError> for Error {
    fn from(e: ModelError) -> Self {
        Error::Model(e)
    }
}

/// A derived model: the arena, the parsed model and its law, plus every scheduled program.
pub struct Derived {
    pub arena: Arena,
    pub model: Model,
    pub law: Law,
    /// Outputs `u, alpha1.., e1.., d`.
    pub law_program: Program,
    /// The conditions the law's `domain_ok` checks (see [`law_domain`]), for the interpreter.
    pub domain: Vec<Guard>,
    /// Outputs `f1..fn`.
    pub plant_program: Program,
    /// f = φ0 + Σ θ·φ and its blocks, or why the model is not linear in its estimates (the
    /// law and the plant do not need it: such a model still generates, with the error as
    /// `REGRESSION_ERROR` in place of the regressors).
    pub regression: Result<regression::Regression, ModelError>,
    /// ∂f/∂x and ∂f/∂u.
    pub jacobian: linearise::Jacobian,
    /// V and V̇ along the model at a given input.
    pub monitor: lyapunov::Monitor,
}

impl Derived {
    /// Parses, derives and schedules the model in `src`; `label` names the file in errors.
    ///
    /// The law is derived both ways of [`backstep::Sweep`] and the program with the lower
    /// [`Stats::cost`] is kept (ties: fewer operations, then late seeds by partials). A model
    /// thus gets the short dependency path where it is cheap (the paper's law: 140 estimated
    /// cycles instead of 168, same op count) and the small operation count where it is not (the
    /// fifth-order fixture, nonlinear in every equation: 510 ops instead of 703).
    pub fn from_source(label: &str, src: &str) -> Result<Derived, ModelError> {
        Derived::from_source_sweeps(label, src, &[backstep::Sweep::LateByPartials, backstep::Sweep::Forward])
    }

    /// As [`Derived::from_source`], trying only the given sweeps (in order; ties keep the
    /// first). One sweep forces it, e.g. to time the derivation the cost model did not choose.
    pub fn from_source_sweeps(label: &str, src: &str, sweeps: &[backstep::Sweep]) -> Result<Derived, ModelError> {
        let mut model = Model::parse(label, src)?;
        let opts = schedule::Options::default();
        // Forward first: it has the fewest operations by construction, and its cost then bounds
        // the others' derivations (see `derive_bounded`). Ties keep the earlier in `sweeps`.
        let mut order: Vec<usize> = (0..sweeps.len()).collect();
        order.sort_by_key(|&k| sweeps[k] != backstep::Sweep::Forward);
        // The best so far with its `cost_key` (computed once per program).
        let mut best: Option<((u32, usize), usize, Arena, Law, Program, Vec<Guard>)> = None;
        // Lowered, checked and split once: each sweep starts from a copy of that arena (the
        // last takes it), exactly as if it had prepared the model itself.
        // Replaced by the parser's arena unless the model has no lowering to reuse.
        let mut base = Arena::default();
        // The scheduler's storage (`Arena::scratch`, empty in a clone) passed from each sweep's
        // arena to the next and on to the best, instead of allocated again in each.
        let mut scratch = expr::Scratch::default();
        let prepared = match (sweeps.is_empty(), model.take_lowered()) {
            (true, _) => None,
            // The parser's lowering (to find the chain) is the one a fresh arena would get.
            (false, Some((ar, low))) => {
                base = ar;
                Some(backstep::prepare_lowered(&model, &mut base, low)?)
            }
            (false, None) => {
                base = Arena::new();
                Some(backstep::prepare(&model, &mut base)?)
            }
        };
        for (step, &k) in order.iter().enumerate() {
            let Some(prepared) = &prepared else { break };
            let mut arena = if step + 1 == order.len() { std::mem::take(&mut base) } else { base.clone() };
            arena.scratch = std::mem::take(&mut scratch);
            let max_nodes = best.as_ref().map_or(usize::MAX, |b| prune_nodes(b.0.0));
            let Some(law) = backstep::derive_prepared(&model, &mut arena, prepared.clone(), sweeps[k], max_nodes)?
            else {
                scratch = std::mem::take(&mut arena.scratch);
                continue;
            };
            let (program, unchecked) = schedule_law(&mut arena, &law, opts);
            scratch = std::mem::take(&mut arena.scratch);
            let key = cost_key(&program);
            if best.as_ref().is_none_or(|b| (key, k) < (b.0, b.1)) {
                best = Some((key, k, arena, law, program, unchecked));
            }
        }
        let best = best.map(|(_, _, a, l, p, g)| (a, l, p, g));
        let Some((mut arena, law, law_program, unchecked)) = best else {
            return Err(ModelError {
                file: label.to_string(),
                loc: Loc::default(),
                message: "no sweep to derive with".into(),
            });
        };
        arena.scratch = scratch;
        let domain = law_domain_with(&arena, &law, unchecked);
        let varying = varying_of(&law);
        let plant_outputs: Vec<(String, Id)> =
            law.lowered.rhs.iter().enumerate().map(|(i, &f)| (format!("f{}", i + 1), f)).collect();
        let plant_program = schedule::schedule_owned(&mut arena, plant_outputs, &varying, opts);
        // After the law's and the plant's programs, which they thus cannot change.
        let regression = regression::derive(&mut arena, &model, &law.lowered);
        // The regression reports its own folding errors; one left by a rejected model is moot.
        let _ = arena.take_error();
        let jacobian = linearise::derive(&mut arena, &law.lowered);
        let monitor = lyapunov::derive(&mut arena, &law);
        // A constant that folds to ±∞ or NaN in a derivative could not be emitted.
        if let Some(e) = arena.take_error() {
            return Err(ModelError {
                file: model.file.clone(),
                loc: Loc::default(),
                message: format!("deriving the Jacobians and the Lyapunov monitor: {e}"),
            });
        }
        Ok(Derived { arena, model, law, law_program, domain, plant_program, regression, jacobian, monitor })
    }

    /// The generated Rust source as the controller compiles it (std math, the plant's `exp`
    /// at [`DEFAULT_PLANT_MATH`], traits at `crate::model`, type named after the file).
    pub fn code(&self, label: &str) -> String {
        let iface = emit::Interface {
            type_name: type_name_of(label),
            traits: Some(DEFAULT_TRAITS.into()),
            math: emit::Math::Std,
            plant_math: Some(DEFAULT_PLANT_MATH),
        };
        self.code_for(label, &iface)
    }

    /// The generated Rust source, its math functions taken from `math`.
    pub fn code_with(&self, label: &str, math: emit::Math) -> String {
        let iface = emit::Interface { type_name: type_name_of(label), traits: Some(DEFAULT_TRAITS.into()), math, plant_math: None };
        self.code_for(label, &iface)
    }

    /// The generated Rust source for an explicit [`emit::Interface`].
    pub fn code_for(&self, label: &str, iface: &emit::Interface) -> String {
        let programs = emit::Programs {
            law: &self.law_program,
            plant: &self.plant_program,
            regression: self.regression.as_ref().map_err(|e| e.to_string()),
            jacobian: &self.jacobian.program,
            monitor: &self.monitor.program,
        };
        emit::emit(&self.model, label, self.arena.symbols(), &programs, iface)
    }
}

/// Where generated code finds the `Vector`, `LawValues` and `Model` traits unless configured.
pub const DEFAULT_TRAITS: &str = "crate::model";

/// The plant's math in [`Derived::code`] (the controller's layout, as `controller/build.rs`
/// configures it): std, with `exp` from `crate::math::exp`, the controller's inlined copy of
/// glibc's `exp` (see [`emit::Interface::plant_math`]).
pub const DEFAULT_PLANT_MATH: emit::Math = emit::Math::StdWithExp("crate::math::exp");

/// Type names of the prelude that generated code uses or that a unit struct would shadow
/// (`pub struct Option;` hides `Option<T>`, `pub struct Some;` the variant).
const PRELUDE_TYPES: &[&str] = &[
    "Option", "Some", "None", "Result", "Ok", "Err", "Vec", "String", "Box", "Default", "Copy", "Clone", "Debug",
    "PartialEq", "Eq", "Send", "Sync", "Sized", "Fn", "FnMut", "FnOnce", "Iterator", "IntoIterator", "Into", "From",
    "Drop", "ToString", "Self",
];

/// What is suspicious but not wrong in a model file, one `file:line:col: message` each: a
/// declared estimated parameter or known constant that no equation reads. Empty for a file
/// that does not parse (its error is the generator's).
pub fn warnings(label: &str, src: &str) -> Vec<String> {
    Model::parse(label, src).map(|m| m.unused_declarations().iter().map(|e| e.to_string()).collect()).unwrap_or_default()
}

/// The model type's name from a model path: `models/second_order.model` → `SecondOrder`. A
/// name the generated file already gives a type, or one of the prelude's, gets `Model` appended
/// (`jacobian.model` → `JacobianModel`, not a second `Jacobian`; `option.model` →
/// `OptionModel`).
pub fn type_name_of(label: &str) -> String {
    let stem = Path::new(label).file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let name = emit::camel_case(&stem);
    if emit::GENERATED_TYPES.contains(&name.as_str()) || PRELUDE_TYPES.contains(&name.as_str()) {
        name + "Model"
    } else {
        name
    }
}

/// The model's conditions ([`model::Lowered::guards`]) that the law's own sqrt and ln calls do
/// not check, because simplification removed the function (`powi(sqrt(x1), 2)` → x1) or the
/// divisor (`x1 / x1` → 1) from everything the law computes. A divisor still computed is not
/// repeated when dividing by zero there makes an output non-finite: when the ±∞ of its quotient
/// reaches some output through operations that keep it (or turn it into NaN). A quotient that
/// reaches the outputs only through functions that map ±∞ to a finite value — tanh, sech²,
/// exp (of −∞), a reciprocal — is checked: `tanh(1/x1)` at x1 = 0 evaluates to ±1, a value the
/// model, as written, does not define.
fn unchecked_guards(ar: &Arena, law: &Law) -> Vec<Guard> {
    let roots = program_roots(law);
    let reach = ar.reachable(&roots);
    let kids = |id: Id| ar.operands(id);
    // The parents of node c are `parent_list[parent_at[c]..parent_at[c + 1]]`, in the order of
    // `reach`: one list for all, not one per node.
    let mut parent_at = vec![0usize; ar.len() + 1];
    for &id in &reach {
        for &c in kids(id) {
            parent_at[c.index() + 1] += 1;
        }
    }
    for i in 1..parent_at.len() {
        parent_at[i] += parent_at[i - 1];
    }
    let mut fill = parent_at.clone();
    let mut parent_list = vec![Id(0); parent_at[ar.len()]];
    for &id in &reach {
        for &c in kids(id) {
            parent_list[fill[c.index()]] = id;
            fill[c.index()] += 1;
        }
    }
    let parents = |c: Id| &parent_list[parent_at[c.index()]..parent_at[c.index() + 1]];
    let absorbs = |id: Id| match ar.node(id) {
        expr::Node::Pow(_, k) => k < 0,
        expr::Node::Call(f, _) => matches!(f, expr::Func::Exp | expr::Func::Tanh | expr::Func::Sech2),
        _ => false,
    };
    // Whether the ±∞ of `d` reaches an output along some path whose operations keep it (each
    // output is checked for finiteness): up from `d` through the nodes that do not absorb it.
    let mut is_root = vec![false; ar.len()];
    for r in &roots {
        is_root[r.index()] = true;
    }
    // One mark list for every walk: a node is seen in walk k when its mark is k.
    let (mut seen, mut walk, mut stack) = (vec![0u32; ar.len()], 0u32, Vec::new());
    let mut reaches_output = |d: Id| {
        walk += 1;
        stack.clear();
        stack.push(d);
        while let Some(id) = stack.pop() {
            if std::mem::replace(&mut seen[id.index()], walk) == walk {
                continue;
            }
            if is_root[id.index()] {
                return true;
            }
            stack.extend(parents(id).iter().copied().filter(|&p| !absorbs(p)));
        }
        false
    };
    let mut covered: std::collections::BTreeSet<Guard> = std::collections::BTreeSet::new();
    for &id in &reach {
        if let Some(g) = Guard::of_node(ar, id) {
            covered.insert(g);
        }
        if let expr::Node::Pow(z, k) = ar.node(id)
            && k < 0
            && reaches_output(id)
        {
            covered.insert(Guard::NonZero(z));
        }
    }
    law.lowered.guards.iter().copied().filter(|g| !covered.contains(g)).collect()
}

/// Every condition the emitted `domain_ok` is the conjunction of: the sqrt and ln calls the
/// law computes, then [`unchecked_guards`]. `codegen eval` checks the same list.
pub fn law_domain(ar: &Arena, law: &Law) -> Vec<Guard> {
    law_domain_with(ar, law, unchecked_guards(ar, law))
}

/// [`law_domain`] given the law's [`unchecked_guards`].
fn law_domain_with(ar: &Arena, law: &Law, unchecked: Vec<Guard>) -> Vec<Guard> {
    let roots = program_roots(law);
    let mut out: Vec<Guard> = ar.reachable(&roots).into_iter().filter_map(|id| Guard::of_node(ar, id)).collect();
    out.extend(unchecked);
    out
}

/// The law's program, its `domain` extended by the model's [`unchecked_guards`]; their
/// arguments are scheduled as extra outputs `guard1..` (not emitted as outputs). A model whose
/// every condition is checked by the law's own calls (every bundled one) is scheduled as before.
/// Also returns the [`unchecked_guards`] (what [`law_domain`] needs again).
fn schedule_law(ar: &mut Arena, law: &Law, opts: schedule::Options) -> (Program, Vec<Guard>) {
    let extra = unchecked_guards(ar, law);
    let mut outputs = program_outputs(law);
    outputs.extend(extra.iter().enumerate().map(|(k, g)| (format!("guard{}", k + 1), g.arg())));
    let mut prog = schedule::schedule_owned(ar, outputs, &varying_of(law), opts);
    let mut next = prog.instrs.iter().map(|i| i.dst + 1).max().unwrap_or(0);
    let mut push = |prog: &mut Program, op: schedule::Op| {
        prog.instrs.push(schedule::Instr { dst: next, op });
        next += 1;
        schedule::Operand::Temp(next - 1)
    };
    for (k, g) in extra.iter().enumerate() {
        let name = format!("guard{}", k + 1);
        let Some(&(_, z)) = prog.outputs.iter().find(|o| o.0 == name) else { continue };
        let check = match g {
            Guard::NonNeg(_) => push(&mut prog, schedule::Op::NonNeg(z, false)),
            Guard::Pos(_) => push(&mut prog, schedule::Op::NonNeg(z, true)),
            Guard::NonZero(_) => {
                let a = push(&mut prog, schedule::Op::Abs(z));
                push(&mut prog, schedule::Op::NonNeg(a, true))
            }
        };
        prog.domain = Some(match prog.domain {
            Some(d) => push(&mut prog, schedule::Op::And(d, check)),
            None => check,
        });
    }
    (prog, extra)
}

/// A derivation whose virtual controls alone take more operation nodes than this cannot beat
/// `best`: to win it would need at most 2·cost(best) operations (cost ≥ ops / 2), and its
/// programs have at least 0.9 operations per node (see [`backstep::operation_nodes`]); the
/// bound, 4·cost, leaves a factor of two beyond that. On the issue-11 chains of order ≥ 9 it
/// skips the late-by-partials sweep before its last, costliest steps.
/// `best_cost` is the best program's [`Stats::cost`](schedule::Stats::cost).
fn prune_nodes(best_cost: u32) -> usize {
    4 * best_cost as usize
}

/// Programs compare by estimated cycles, then by operations.
fn cost_key(p: &Program) -> (u32, usize) {
    let s = p.stats();
    (s.cost(), s.ops)
}

/// The symbols that change every sample (states, input, reference); the rest are parameters.
fn varying_of(law: &Law) -> Vec<Id> {
    let low = &law.lowered;
    low.states.iter().chain([&low.input]).chain(&low.reference).copied().collect()
}

/// The law's outputs in emission order: α first (they are what e and u are built from).
pub fn law_outputs(law: &Law) -> Vec<(String, Id)> {
    let mut out = Vec::new();
    for (i, &a) in law.alpha.iter().enumerate() {
        out.push((format!("alpha{}", i + 1), a));
    }
    for (i, &e) in law.e.iter().enumerate() {
        out.push((format!("e{}", i + 1), e));
    }
    out.push(("d".to_string(), law.d));
    out.push(("u".to_string(), law.u));
    out
}

/// The value columns of `codegen eval`: α1.., e1.., `u`, `D` — the names and order of the
/// generated `LawOutput::NAMES`, so `codegen eval` and `ehs law` write the same header.
pub fn csv_outputs(law: &Law) -> Vec<(String, Id)> {
    let mut out = law_outputs(law);
    out.retain(|o| o.0 != "d" && o.0 != "u");
    out.push(("u".to_string(), law.u));
    out.push(("D".to_string(), law.d));
    out
}

/// The expressions of [`program_outputs`], in its order, without formatting their names.
fn program_roots(law: &Law) -> Vec<Id> {
    law.alpha.iter().chain(&law.e).chain([&law.d, &law.u, &law.d0]).copied().collect()
}

/// The outputs of the emitted law program: [`law_outputs`], then `d0` = ∂f_n/∂u (the scale the
/// checked API measures D against; not a column of `codegen eval`).
pub fn program_outputs(law: &Law) -> Vec<(String, Id)> {
    let mut out = law_outputs(law);
    out.push(("d0".to_string(), law.d0));
    out
}

/// Generates the Rust source for the model file at `model_path`. Errors name the file as given.
pub fn generate(model_path: &Path) -> Result<String, Error> {
    generate_with(model_path, emit::Math::Std)
}

/// As [`generate`], with the math functions taken from `math` (`Math::Libm` for `no_std`).
pub fn generate_with(model_path: &Path, math: emit::Math) -> Result<String, Error> {
    let (label, src) = read_model(model_path)?;
    Ok(Derived::from_source(&label, &src)?.code_with(&label, math))
}

fn read_model(model_path: &Path) -> Result<(String, String), Error> {
    let src =
        std::fs::read_to_string(model_path).map_err(|source| Error::Io { path: model_path.to_path_buf(), source })?;
    Ok((model_path.display().to_string().replace('\\', "/"), src))
}

/// Generates the Rust source for model text `src`, `label` naming it in the header and errors.
pub fn generate_source(label: &str, src: &str) -> Result<String, ModelError> {
    Ok(Derived::from_source(label, src)?.code(label))
}

/// A build script's whole job, in prost-build's style:
///
/// ```no_run
/// // build.rs
/// fn main() {
///     let config = codegen::Config::new().model_dir("models").registry("models.rs", "models");
///     if let Err(e) = config.compile() {
///         eprintln!("error: {e}");
///         std::process::exit(1);
///     }
/// }
/// ```
///
/// Each model `dir/name.model` becomes `OUT_DIR/name.rs` (written only if it changed), with a
/// zero-sized type `Name` implementing the `Model` trait found at [`Config::traits`], and cargo
/// is told to rerun when a model file changes (or, for [`Config::model_dir`], when a file is
/// added to the folder). With [`Config::registry`] one more file lists them all: a module per
/// model (its doc taken from the model file's leading comment), `NAMES`, and a `with_model!`
/// macro that calls a generic function with the model type of a name, so that a model file
/// dropped into the folder is compiled, documented and reachable by name without a line of
/// hand-written code.
#[derive(Clone, Debug)]
pub struct Config {
    /// Model files in the order given; `true` for a registered model, `false` for a fixture.
    models: Vec<(PathBuf, bool)>,
    /// Folders whose `*.model` files are registered models (read at [`Config::compile`]).
    dirs: Vec<PathBuf>,
    math: emit::Math,
    plant_math: Option<emit::Math>,
    out_dir: Option<PathBuf>,
    traits: Option<String>,
    cargo: bool,
    /// (file name in the output folder, path of the including module from the crate root).
    registry: Option<(String, String)>,
    /// Put before each model's path where the generated code and the errors name it.
    label_prefix: String,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            models: Vec::new(),
            dirs: Vec::new(),
            math: emit::Math::Std,
            plant_math: None,
            out_dir: None,
            traits: Some(DEFAULT_TRAITS.into()),
            cargo: true,
            registry: None,
            label_prefix: String::new(),
        }
    }
}

/// A generated model, as the registry lists it.
struct Generated {
    path: PathBuf,
    label: String,
    module: String,
    type_name: String,
    doc: Vec<String>,
    registered: bool,
}

impl Config {
    /// std math, traits at `crate::model`, output to `OUT_DIR`, cargo directives on.
    pub fn new() -> Config {
        Config::default()
    }

    /// Adds a model file (a registered model: in the registry's `NAMES` and `with_model!`).
    pub fn model(mut self, path: impl Into<PathBuf>) -> Config {
        self.models.push((path.into(), true));
        self
    }

    /// Adds model files (registered models).
    pub fn models<P: Into<PathBuf>>(mut self, paths: impl IntoIterator<Item = P>) -> Config {
        self.models.extend(paths.into_iter().map(|p| (p.into(), true)));
        self
    }

    /// Adds every `*.model` file of `dir`, in file-name order, as registered models; cargo reruns
    /// the build when a file of the folder changes or one is added or removed.
    pub fn model_dir(mut self, dir: impl Into<PathBuf>) -> Config {
        self.dirs.push(dir.into());
        self
    }

    /// Names each model file `prefix` + its path in the generated code and in errors. A build
    /// script runs in its package's folder, so `models/x.model` there is `controller/models/x.model`
    /// from the workspace root, where `cargo` and `ehs` run: `.label_prefix("controller/")` makes
    /// every message point at a path the user can open.
    pub fn label_prefix(mut self, prefix: impl Into<String>) -> Config {
        self.label_prefix = prefix.into();
        self
    }

    /// Adds model files that are generated (and get a hidden module in the registry) but are not
    /// registered: test fixtures.
    pub fn fixtures<P: Into<PathBuf>>(mut self, paths: impl IntoIterator<Item = P>) -> Config {
        self.models.extend(paths.into_iter().map(|p| (p.into(), false)));
        self
    }

    /// Also writes `file` into the output folder: one module per generated model, `NAMES` (the
    /// registered models' `Model::NAME`s) and the `with_model!` macro. `module` is the path, from
    /// the crate root, of the module that includes it (`include!(concat!(env!("OUT_DIR"),
    /// "/models.rs"))` inside `pub mod models` → `"models"`); the macro names the model types
    /// through it.
    pub fn registry(mut self, file: &str, module: &str) -> Config {
        self.registry = Some((file.to_string(), module.to_string()));
        self
    }

    /// Where the emitted code takes sqrt, exp, … from (`Math::Libm` for `no_std`).
    pub fn math(mut self, math: emit::Math) -> Config {
        self.math = math;
        self
    }

    /// Where the plant function alone takes them from (default: as [`Config::math`]); see
    /// [`emit::Interface::plant_math`].
    pub fn plant_math(mut self, math: emit::Math) -> Config {
        self.plant_math = Some(math);
        self
    }

    /// Output folder (default: the `OUT_DIR` cargo gives build scripts).
    pub fn out_dir(mut self, dir: impl Into<PathBuf>) -> Config {
        self.out_dir = Some(dir.into());
        self
    }

    /// Path of the module with the `Vector`, `LawValues` and `Model` traits (default
    /// `crate::model`); `None` emits plain structs and functions only.
    pub fn traits(mut self, path: Option<&str>) -> Config {
        self.traits = path.map(str::to_string);
        self
    }

    /// Whether to print `cargo:rerun-if-changed` lines (default on; off outside build scripts).
    pub fn cargo_directives(mut self, on: bool) -> Config {
        self.cargo = on;
        self
    }

    /// The model files: those of the folders first (each folder in file-name order), then the
    /// listed ones.
    fn model_files(&self) -> Result<Vec<(PathBuf, bool)>, Error> {
        let mut files = Vec::new();
        for dir in &self.dirs {
            let entries = std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.clone(), source })?;
            let mut found = Vec::new();
            for e in entries {
                let path = e.map_err(|source| Error::Io { path: dir.clone(), source })?.path();
                if path.extension().is_some_and(|x| x == "model") && path.is_file() {
                    found.push(path);
                }
            }
            found.sort();
            files.extend(found.into_iter().map(|p| (p, true)));
        }
        files.extend(self.models.iter().cloned());
        Ok(files)
    }

    /// Generates every model; returns the files (written or already current). Stops at the first
    /// model that fails, naming its file, line and column.
    pub fn compile(&self) -> Result<Vec<PathBuf>, Error> {
        let out = match &self.out_dir {
            Some(d) => d.clone(),
            None => PathBuf::from(std::env::var_os("OUT_DIR").ok_or(Error::NoOutDir)?),
        };
        let mut written = Vec::new();
        if self.cargo {
            // Without this line cargo watches only the listed models, and a model added to
            // build.rs would not be generated until one of them changes.
            println!("cargo:rerun-if-changed=build.rs");
            // A folder is scanned whole: a model file added to it reruns the build.
            for dir in &self.dirs {
                println!("cargo:rerun-if-changed={}", dir.display());
            }
        }
        let mut generated: Vec<Generated> = Vec::new();
        for (path, registered) in self.model_files()? {
            if self.cargo {
                println!("cargo:rerun-if-changed={}", path.display());
            }
            let (label, src) = read_model(&path)?;
            let label = format!("{}{label}", self.label_prefix);
            let stem = path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "model".into());
            if self.registry.is_some() {
                check_module_name(&path, &stem, &generated)?;
            }
            let type_name = type_name_of(&label);
            let iface = emit::Interface {
                type_name: type_name.clone(),
                traits: self.traits.clone(),
                math: self.math,
                plant_math: self.plant_math,
            };
            let code = Derived::from_source(&label, &src)?.code_for(&label, &iface);
            // Cargo shows a build script's `cargo:warning` lines (the model still builds).
            for w in warnings(&label, &src) {
                println!("cargo:warning={w}");
            }
            let file = out.join(format!("{stem}.rs"));
            write_if_changed(&file, &code).map_err(|source| Error::Io { path: file.clone(), source })?;
            written.push(file);
            generated.push(Generated { path, label, module: stem, type_name, doc: leading_comment(&src), registered });
        }
        if let Some((name, module)) = &self.registry {
            let file = out.join(name);
            write_if_changed(&file, &registry_source(&generated, module))
                .map_err(|source| Error::Io { path: file.clone(), source })?;
            written.push(file);
        }
        Ok(written)
    }
}

/// Items of the registry beside the model modules.
const REGISTRY_ITEMS: [&str; 2] = ["NAMES", "published"];

/// Refuses a model file name that cannot be its module's name in the registry.
fn check_module_name(path: &Path, stem: &str, before: &[Generated]) -> Result<(), Error> {
    let bad = |reason: String| Err(Error::ModelName { path: path.to_path_buf(), reason });
    let suggestion: String =
        stem.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '_' }).collect();
    if syn::parse_str::<syn::Ident>(stem).is_err() || stem.starts_with("r#") {
        return bad(format!(
            "the file name `{stem}` names the model's module and `Model::NAME`, so it must be a Rust identifier \
             that is not a keyword (letters, digits and `_`, not starting with a digit): rename the file, \
             e.g. `{suggestion}.model`"
        ));
    }
    if REGISTRY_ITEMS.contains(&stem) || model::is_reserved(stem) {
        return bad(format!("the file name `{stem}` is reserved in the registry of models: rename the file"));
    }
    if let Some(other) = before.iter().find(|g| g.module == stem) {
        return bad(format!(
            "a second model named `{stem}` (the first is {}): model names must be unique",
            other.path.display()
        ));
    }
    Ok(())
}

/// The model file's leading `//` comment (not `///`, which documents a declaration), one entry
/// per line without the slashes; blank lines end it.
fn leading_comment(src: &str) -> Vec<String> {
    let mut doc = Vec::new();
    for line in src.lines() {
        let t = line.trim_start();
        match t.strip_prefix("//") {
            Some(rest) if !rest.starts_with('/') && !rest.starts_with('!') => {
                doc.push(rest.strip_prefix(' ').unwrap_or(rest).trim_end().to_string())
            }
            _ => break,
        }
    }
    doc
}

/// The registry's text (see [`Config::registry`]).
fn registry_source(models: &[Generated], module: &str) -> String {
    use std::fmt::Write;
    let mut s =
        String::from("// @generated by codegen::Config::registry from the model files: edit those, not this.\n\n");
    for g in models {
        for line in &g.doc {
            let _ = writeln!(s, "#[doc = {:?}]", format!(" {line}"));
        }
        if !g.doc.is_empty() {
            s.push_str("#[doc = \"\"]\n");
        }
        let role = if g.registered { "Generated from" } else { "Test fixture, generated from" };
        let _ = writeln!(s, "#[doc = {:?}]", format!(" {role} `{}`: the model type `{}`.", g.label, g.type_name));
        if !g.registered {
            s.push_str("#[doc(hidden)]\n");
        }
        let _ = writeln!(
            s,
            "pub mod {} {{\n    include!(concat!(env!(\"OUT_DIR\"), \"/{}.rs\"));\n}}\n",
            g.module, g.module
        );
    }
    let registered: Vec<&Generated> = models.iter().filter(|g| g.registered).collect();
    s.push_str("/// `Model::NAME` of every registered model, in the order they were generated.\n");
    let names: Vec<String> = registered.iter().map(|g| format!("{:?}", g.module)).collect();
    let _ = writeln!(s, "pub const NAMES: &[&str] = &[{}];\n", names.join(", "));
    s.push_str(
        "/// Calls the generic function `f::<M>(args…)` with the registered model type `M` whose\n\
         /// `Model::NAME` is `name`: `Some(result)`, or `None` when this build has no such model\n\
         /// (the names are in `NAMES`).\n\
         #[macro_export]\n\
         macro_rules! with_model {\n    \
             ($name:expr, $f:ident ( $($a:expr),* $(,)? )) => {\n        \
                 match $name {\n",
    );
    for g in &registered {
        let _ = writeln!(
            s,
            "            {:?} => ::core::option::Option::Some($f::<$crate::{module}::{}::{}>($($a),*)),",
            g.module, g.module, g.type_name
        );
    }
    s.push_str("            _ => ::core::option::Option::None,\n        }\n    };\n}\n");
    s
}

/// Writes `contents` to `path` only if it differs, so unchanged output does not trigger
/// recompilation. Returns whether the file was written.
pub fn write_if_changed(path: &Path, contents: &str) -> std::io::Result<bool> {
    if std::fs::read_to_string(path).is_ok_and(|old| old == contents) {
        return Ok(false);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, contents)?;
    Ok(true)
}
