//! The traits every generated model implements, so the controller and the simulation are written
//! once against `M: Model` and take names, counts and docs from the model file.
//!
//! `codegen` emits, per model file, a zero-sized type (e.g. [`crate::Ehs`]) and the named structs
//! `State`, `Params`, `Known`, `Gains`, `Reference`, `LawOutput`; each struct implements
//! [`Vector`] (its fields as a positional vector *inside* generic code, with the model's names).
//! Nothing outside generated code relies on a position: consumers look names up with
//! [`Vector::index_of`] once and keep the index.

use core::fmt::Debug;

/// A generated struct of named `f64` fields.
pub trait Vector: Copy + Default + PartialEq + Debug + Send + Sync + 'static {
    /// Number of fields.
    const N: usize;
    /// Field names in the model's order (states: chain order).
    const NAMES: &'static [&'static str];
    /// The `///` doc comment of each name in the model file ("" if none): units live there.
    const DOCS: &'static [&'static str];
    /// Field `i` (NaN when `i ≥ N`, never a panic).
    fn get(&self, i: usize) -> f64;
    /// Sets field `i` (ignored when `i ≥ N`).
    fn set(&mut self, i: usize, v: f64);
    /// Builds the struct from `f(i)` for each field.
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut s = Self::default();
        for i in 0..Self::N {
            s.set(i, f(i));
        }
        s
    }
    /// Index of a field by name.
    fn index_of(name: &str) -> Option<usize> {
        Self::NAMES.iter().position(|n| *n == name)
    }
    /// Value of a field by name.
    fn by_name(&self, name: &str) -> Option<f64> {
        Self::index_of(name).map(|i| self.get(i))
    }
    /// Every value is finite.
    fn all_finite(&self) -> bool {
        (0..Self::N).all(|i| self.get(i).is_finite())
    }
    /// `f` applied fieldwise to two vectors.
    fn zip_with(&self, other: &Self, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        Self::from_fn(|i| f(self.get(i), other.get(i)))
    }
}

/// What a generated law returns, beyond its named values (alpha1.., e1.., u, D).
pub trait LawValues: Vector {
    /// The input that solves the last backstepping equation.
    fn u(&self) -> f64;
    /// Coefficient of the input in the last equation (singular as D → 0).
    fn d(&self) -> f64;
    /// ∂f_n/∂u, the input's gain in the model itself: the scale against which D is singular.
    fn d0(&self) -> f64;
    /// Every sqrt argument was ≥ 0 and every ln argument > 0.
    fn domain_ok(&self) -> bool;
    /// Virtual control α_(i+1) (0-based; NaN beyond n − 1).
    fn alpha(&self, i: usize) -> f64;
    /// Error e_(i+1) (0-based; NaN beyond n).
    fn e(&self, i: usize) -> f64;
}

/// A model generated from a model file: its named types and its two functions.
pub trait Model: Copy + Default + Debug + Send + Sync + 'static {
    /// The model file's stem (`ehs`).
    const NAME: &'static str;
    /// The model file as given to the generator.
    const SOURCE: &'static str;
    /// Name of the input.
    const INPUT: &'static str;
    /// Order n of the chain.
    const ORDER: usize;
    type State: Vector;
    type Params: Vector;
    type Known: Vector;
    type Gains: Vector;
    type Reference: Vector;
    type Output: LawValues;
    /// The backstepping law (raw values; see [`crate::law::evaluate`] for the checked API).
    fn law(x: Self::State, th: Self::Params, k: Self::Known, g: Self::Gains, r: Self::Reference) -> Self::Output;
    /// The plant's right-hand side dx/dt = f(x, θ, u).
    fn plant(x: Self::State, th: Self::Params, k: Self::Known, u: f64) -> Self::State;
}
