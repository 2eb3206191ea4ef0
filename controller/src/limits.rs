//! Command limits for one control sample: the input range, an optional slew rate and a few
//! one-step affine state bounds, enforced by a closed-form projection.
//!
//! Owns: the limit configuration and its validation ([`Limits::new`], [`LimitsError`]), the
//! run-time projection ([`Limits::project`]), the exact one-step discretisation of a first-order
//! linear state ([`FirstOrderZoh`]) and, in [`qp`], the same problem as a Clarabel QP used as an
//! independent check. Must not: know any model (every input is a plain `f64` or a small struct;
//! the caller maps its states onto [`Affine`] bounds), allocate, or panic on any input.
//!
//! # The problem
//! The law proposes `u_law`. Each limit allows an interval of `u`:
//!
//! * the input range `[u_min, u_max]` (hard: the returned `u` always lies in it);
//! * the slew limit `|u − u_prev| ≤ du_max` (optional; skipped when `u_prev` is not finite);
//! * state bound `k`: the next-sample value of a bounded state is affine in the command,
//!   `x⁺ = c + g·u` (`c`, `g` from the exact discretisation of the plant over the sample, see
//!   [`FirstOrderZoh`]), and `lo ≤ x⁺ ≤ hi`. For `g ≠ 0` that is a `u`-interval with ends
//!   `(lo − c)/g` and `(hi − c)/g`; for `g = 0` the command cannot move `x⁺`, so the bound only
//!   reports (violated or not) and never moves `u`. A bound whose `c` or `g` is not finite is
//!   skipped and reported as such.
//!
//! # The rule (priority, then projection)
//! Limits are taken in a fixed priority order: **input range, slew, state 0, state 1, …** (the
//! declared order of the state bounds). Starting from the input range, each limit in turn is met
//! *as well as possible without giving anything up on the limits before it*: if its interval
//! meets the set allowed so far, the set shrinks to the intersection; if not, the set collapses to
//! the point of it nearest to the limit's interval (that limit is then violated by the distance,
//! and every later limit can only report). Finally `u` is the point of the remaining interval
//! nearest to the target (`u_law`, or — when `u_law` is not finite — `u_prev` if finite, else the
//! middle of the input range). When all intervals intersect, this is exactly the projection of
//! `u_law` onto the intersection.
//!
//! Why lexicographic rather than, e.g., "minimise the largest violation": the state bounds are in
//! different units (bar, cm²…), so any trade-off between them needs weights; a declared priority
//! needs none and says what the designer means (e.g. "the spool limit before the pressure limit").
//! It is invariant to the units of every state (a single bound's violation in state units is
//! `|g|` times its distance in `u`), adding a lower-priority bound never changes how well a
//! higher one is met, it costs one pass over the limits, and it has an exact QP form (each level's
//! violation, measured in `u`, is 1-Lipschitz, so exact L1 penalties with a computable size encode
//! it; see [`qp`]). The price: once a limit collapses the set to a point, later limits get nothing
//! — and a violated bound with a tiny `g` drives `u` to the end of the range that helps it. Order
//! the bounds accordingly.

use core::fmt;

pub mod horizon;
pub mod qp;

/// Most state bounds one [`Limits`] can hold (the width of [`LimitSet`]).
pub const MAX_STATE_BOUNDS: usize = 8;

/// A state excess up to this many ulps of `|c| + |g·u| + |bound|` is rounding, not a violation
/// (u = (lo − c)/g and c + g·u each round once or twice).
const ROUNDING_ULPS: f64 = 4.0;

/// One limit, in priority order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Limit {
    /// `u_min ≤ u ≤ u_max` (hard).
    InputRange,
    /// `|u − u_prev| ≤ du_max`.
    Slew,
    /// State bound `k` (declared order), `lo ≤ c + g·u ≤ hi`.
    State(usize),
}

impl Limit {
    #[inline]
    const fn bit(self) -> u32 {
        match self {
            Limit::InputRange => 1,
            Limit::Slew => 2,
            Limit::State(k) if k < MAX_STATE_BOUNDS => 4 << k,
            Limit::State(_) => 0,
        }
    }
}

impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Limit::InputRange => f.write_str("input range"),
            Limit::Slew => f.write_str("slew"),
            Limit::State(k) => write!(f, "state {k}"),
        }
    }
}

/// A set of [`Limit`]s (bit flags; `NONE` is the empty set).
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct LimitSet(u32);

impl LimitSet {
    pub const NONE: LimitSet = LimitSet(0);
    pub const INPUT_RANGE: LimitSet = LimitSet(Limit::InputRange.bit());
    pub const SLEW: LimitSet = LimitSet(Limit::Slew.bit());

    /// The set holding only `limit`.
    #[inline]
    pub const fn of(limit: Limit) -> LimitSet {
        LimitSet(limit.bit())
    }
    #[inline]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    #[inline]
    pub const fn contains(self, limit: Limit) -> bool {
        let b = limit.bit();
        b != 0 && self.0 & b == b
    }
    #[inline]
    pub fn insert(&mut self, limit: Limit) {
        self.0 |= limit.bit();
    }
    #[inline]
    pub const fn union(self, other: LimitSet) -> LimitSet {
        LimitSet(self.0 | other.0)
    }
    /// Number of limits in the set.
    #[inline]
    pub const fn len(self) -> usize {
        self.0.count_ones() as usize
    }
    /// The limits in priority order.
    pub fn iter(self) -> impl Iterator<Item = Limit> {
        [Limit::InputRange, Limit::Slew]
            .into_iter()
            .chain((0..MAX_STATE_BOUNDS).map(Limit::State))
            .filter(move |l| self.contains(*l))
    }
}

impl core::ops::BitOr for LimitSet {
    type Output = LimitSet;
    #[inline]
    fn bitor(self, rhs: LimitSet) -> LimitSet {
        self.union(rhs)
    }
}

impl core::ops::BitOrAssign for LimitSet {
    #[inline]
    fn bitor_assign(&mut self, rhs: LimitSet) {
        self.0 |= rhs.0;
    }
}

impl From<Limit> for LimitSet {
    #[inline]
    fn from(l: Limit) -> LimitSet {
        LimitSet::of(l)
    }
}

impl fmt::Display for LimitSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        for (i, l) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{l}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for LimitSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "LimitSet({self})")
    }
}

/// Bounds `lo ≤ x⁺ ≤ hi` on the next-sample value of one state, in that state's units.
/// One side may be infinite (`lo = −∞` or `hi = +∞`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateBound {
    pub lo: f64,
    pub hi: f64,
}

/// The next-sample value of a bounded state as a function of the command: `x⁺ = c + g·u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    /// `x⁺` at `u = 0`, in state units.
    pub c: f64,
    /// `∂x⁺/∂u`, in state units per command unit (either sign; 0 means `u` cannot move `x⁺`).
    pub g: f64,
}

/// Exact zero-order-hold discretisation of `x' = −a·x + b·u` over one sample `h`:
/// `x⁺ = phi·x + gamma·u` with `phi = e^(−a·h)` and `gamma = b·(1 − e^(−a·h))/a`
/// (= `b·h` at `a = 0`; computed as `b·h·expm1(−a·h)/(−a·h)`, accurate for any small `|a·h|`).
///
/// E.g. the valve `x4' = −ra·x4 + rb·u`: `FirstOrderZoh::new(ra, rb, h).next(x4)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirstOrderZoh {
    pub phi: f64,
    pub gamma: f64,
}

impl FirstOrderZoh {
    /// Coefficients for `x' = −a·x + b·u` held over `h`. Any sign of `a` is exact (a < 0 is an
    /// unstable mode); non-finite inputs give non-finite coefficients, which
    /// [`Limits::project`] then skips.
    pub fn new(a: f64, b: f64, h: f64) -> FirstOrderZoh {
        let z = -a * h;
        // expm1(z)/z → 1 as z → 0; expm1 keeps full relative accuracy there.
        let ratio = if z == 0.0 { 1.0 } else { z.exp_m1() / z };
        FirstOrderZoh { phi: z.exp(), gamma: b * h * ratio }
    }

    /// The affine one-step bound data for the current state value `x`.
    #[inline]
    pub fn next(&self, x: f64) -> Affine {
        Affine { c: self.phi * x, g: self.gamma }
    }
}

/// Why a [`Limits`] could not be built. `Display` names the field and the rule it breaks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LimitsError {
    /// Needs finite `u_min < u_max` with a finite width `u_max − u_min`.
    InputRange { u_min: f64, u_max: f64 },
    /// Needs a finite `du_max > 0`.
    SlewRate { du_max: f64 },
    /// State bound `index` needs `lo ≤ hi`, neither NaN, `lo < +∞` and `hi > −∞`.
    StateBound { index: usize, lo: f64, hi: f64 },
}

impl fmt::Display for LimitsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LimitsError::InputRange { u_min, u_max } => {
                write!(f, "limits: input range [u_min, u_max] = [{u_min}, {u_max}]: ")?;
                if !u_min.is_finite() {
                    write!(f, "u_min = {u_min} must be finite")
                } else if !u_max.is_finite() {
                    write!(f, "u_max = {u_max} must be finite")
                } else if u_min >= u_max {
                    write!(f, "u_min must be < u_max (the range must not be empty or a point)")
                } else {
                    write!(f, "the width u_max − u_min overflows")
                }
            }
            LimitsError::SlewRate { du_max } => {
                write!(f, "limits: slew rate du_max = {du_max}: must be finite and > 0 (use None for no slew limit)")
            }
            LimitsError::StateBound { index, lo, hi } => {
                write!(f, "limits: state bound {index} [lo, hi] = [{lo}, {hi}]: ")?;
                if lo.is_nan() {
                    write!(f, "lo is NaN")
                } else if hi.is_nan() {
                    write!(f, "hi is NaN")
                } else if lo == f64::INFINITY {
                    write!(f, "lo = +inf allows nothing")
                } else if hi == f64::NEG_INFINITY {
                    write!(f, "hi = -inf allows nothing")
                } else {
                    write!(f, "lo must be ≤ hi")
                }
            }
        }
    }
}

impl std::error::Error for LimitsError {}

/// What the run-time path needs each sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<const N: usize> {
    /// The law's command (may be non-finite: then the fallback target is used).
    pub u_law: f64,
    /// The command applied over the previous sample; `f64::NAN` when there is none
    /// (the slew limit is then skipped).
    pub u_prev: f64,
    /// `x⁺ = c + g·u` for each state bound, in declared order.
    pub next: [Affine; N],
}

/// The result of one projection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection<const N: usize> {
    /// The command: always finite and in `[u_min, u_max]`.
    pub u: f64,
    /// The point projected: `u_law`, or the fallback when `u_law` was not finite.
    pub target: f64,
    /// `u_law` was finite (if not, `target` is `u_prev` when finite, else the middle of the range).
    pub law_finite: bool,
    /// The limits that hold `u` where it is: moving `u` toward the target, or toward meeting a
    /// higher-priority limit, would break them (further). Empty when `u == target` was allowed.
    pub active: LimitSet,
    /// The limits violated at `u` (never the input range): the limits had no common point (a
    /// `g = 0` bound with `x⁺` outside `[lo, hi]` counts). A state excess within the rounding of
    /// `c + g·u` (4 ulps of `|c| + |g·u| + |bound|`) is not a violation.
    pub violated: LimitSet,
    /// Limits not evaluated this sample: the slew limit when `u_prev` is not finite, a state bound
    /// whose `c` or `g` is not finite.
    pub skipped: LimitSet,
    /// `max(|u − u_prev| − du_max, 0)` in command units (0 when skipped or not configured).
    pub slew_excess: f64,
    /// Distance of `x⁺ = c + g·u` from `[lo, hi]`, in each state's units (0 when not violated or
    /// skipped): `violated` contains state `k` exactly when `state_excess[k] > 0`.
    pub state_excess: [f64; N],
}

impl<const N: usize> Projection<N> {
    /// The limits had no common point: `u` is the least-violation point of the priority rule.
    #[inline]
    pub fn is_infeasible(&self) -> bool {
        !self.violated.is_empty()
    }

    /// `u == u_law`, nothing violated, skipped or substituted.
    #[inline]
    pub fn is_clean(&self) -> bool {
        self.law_finite && self.active.is_empty() && self.violated.is_empty() && self.skipped.is_empty()
    }
}

/// Validated limit configuration for `N` state bounds (`N ≤ MAX_STATE_BOUNDS`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits<const N: usize> {
    u_min: f64,
    u_max: f64,
    du_max: Option<f64>,
    state: [StateBound; N],
}

/// The interval allowed so far, and which limits hold each end.
#[derive(Clone, Copy)]
struct Allowed {
    lo: f64,
    hi: f64,
    /// Limits that keep `u` from going below `lo`.
    lo_by: LimitSet,
    /// Limits that keep `u` from going above `hi`.
    hi_by: LimitSet,
}

impl Allowed {
    /// Meet `[a, b]` (a ≤ b, no NaN) as well as possible without leaving the current set.
    #[inline(always)]
    fn meet(&mut self, a: f64, b: f64, limit: LimitSet, active: &mut LimitSet) {
        if a > self.hi {
            // Entirely above: collapse to the top; `limit` now keeps u from going lower.
            *active |= self.hi_by | limit;
            self.lo = self.hi;
            self.lo_by = limit;
        } else if b < self.lo {
            *active |= self.lo_by | limit;
            self.hi = self.lo;
            self.hi_by = limit;
        } else {
            if a > self.lo {
                self.lo = a;
                self.lo_by = limit;
            } else if a == self.lo {
                self.lo_by |= limit;
            }
            if b < self.hi {
                self.hi = b;
                self.hi_by = limit;
            } else if b == self.hi {
                self.hi_by |= limit;
            }
        }
    }
}

/// Distance of `u` from `[a, b]` (0 inside; ends may be infinite).
#[inline(always)]
fn dist(u: f64, a: f64, b: f64) -> f64 {
    if u < a {
        a - u
    } else if u > b {
        u - b
    } else {
        0.0
    }
}

impl<const N: usize> Limits<N> {
    /// Validates and stores the configuration.
    pub fn new(u_min: f64, u_max: f64, du_max: Option<f64>, state: [StateBound; N]) -> Result<Self, LimitsError> {
        const { assert!(N <= MAX_STATE_BOUNDS, "at most MAX_STATE_BOUNDS state bounds") };
        if !(u_min.is_finite() && u_max.is_finite() && u_min < u_max && (u_max - u_min).is_finite()) {
            return Err(LimitsError::InputRange { u_min, u_max });
        }
        if let Some(du_max) = du_max
            && !(du_max.is_finite() && du_max > 0.0)
        {
            return Err(LimitsError::SlewRate { du_max });
        }
        for (index, s) in state.iter().enumerate() {
            // `lo ≤ hi` is false for NaN; ±∞ on the wrong side would allow nothing.
            if !(s.lo <= s.hi && s.lo < f64::INFINITY && s.hi > f64::NEG_INFINITY) {
                return Err(LimitsError::StateBound { index, lo: s.lo, hi: s.hi });
            }
        }
        Ok(Limits { u_min, u_max, du_max, state })
    }

    #[inline]
    pub fn u_min(&self) -> f64 {
        self.u_min
    }
    #[inline]
    pub fn u_max(&self) -> f64 {
        self.u_max
    }
    #[inline]
    pub fn du_max(&self) -> Option<f64> {
        self.du_max
    }
    #[inline]
    pub fn state_bounds(&self) -> &[StateBound; N] {
        &self.state
    }

    /// The command the rule projects: `u_law` if finite, else `u_prev` if finite (hold), else
    /// the middle of the input range.
    #[inline]
    pub fn target(&self, u_law: f64, u_prev: f64) -> f64 {
        if u_law.is_finite() {
            u_law
        } else if u_prev.is_finite() {
            u_prev
        } else {
            0.5 * self.u_min + 0.5 * self.u_max
        }
    }

    /// The `u`-interval state bound `k` allows given `x⁺ = c + g·u`, for finite `c` and `g ≠ 0`.
    #[inline(always)]
    fn u_interval(bound: &StateBound, next: &Affine) -> (f64, f64) {
        let e_lo = (bound.lo - next.c) / next.g;
        let e_hi = (bound.hi - next.c) / next.g;
        if next.g > 0.0 { (e_lo, e_hi) } else { (e_hi, e_lo) }
    }

    /// One sample of the rule (see the module doc). No allocation, no panic; `u` is finite and in
    /// `[u_min, u_max]` for every input, NaN and ±∞ included.
    #[inline]
    pub fn project(&self, s: &Sample<N>) -> Projection<N> {
        let law_finite = s.u_law.is_finite();
        let target = self.target(s.u_law, s.u_prev);
        let mut active = LimitSet::NONE;
        let mut skipped = LimitSet::NONE;
        let mut set =
            Allowed { lo: self.u_min, hi: self.u_max, lo_by: LimitSet::INPUT_RANGE, hi_by: LimitSet::INPUT_RANGE };

        // Slew.
        let slew = match self.du_max {
            Some(du) if s.u_prev.is_finite() => Some((s.u_prev - du, s.u_prev + du)),
            Some(_) => {
                skipped |= LimitSet::SLEW;
                None
            }
            None => None,
        };
        if let Some((a, b)) = slew {
            set.meet(a, b, LimitSet::SLEW, &mut active);
        }

        // State bounds, declared order (g = 0: u cannot help, only reported below).
        for (k, (bound, next)) in self.state.iter().zip(&s.next).enumerate() {
            if !(next.c.is_finite() && next.g.is_finite()) {
                skipped.insert(Limit::State(k));
            } else if next.g != 0.0 {
                let (a, b) = Self::u_interval(bound, next);
                set.meet(a, b, LimitSet::of(Limit::State(k)), &mut active);
            }
        }

        // Nearest point of what is left (set.lo ≤ set.hi throughout; target is finite).
        let u = if target < set.lo {
            active |= set.lo_by;
            set.lo
        } else if target > set.hi {
            active |= set.hi_by;
            set.hi
        } else {
            target
        };

        // What is violated at u.
        let mut violated = LimitSet::NONE;
        let mut slew_excess = 0.0;
        if let Some((a, b)) = slew {
            slew_excess = dist(u, a, b);
            if slew_excess > 0.0 {
                violated |= LimitSet::SLEW;
            }
        }
        let mut state_excess = [0.0; N];
        for (k, ((bound, next), excess)) in self.state.iter().zip(&s.next).zip(&mut state_excess).enumerate() {
            if skipped.contains(Limit::State(k)) {
                continue;
            }
            let gu = next.g * u;
            let x = next.c + gu;
            let e = dist(x, bound.lo, bound.hi);
            // Not a violation: what rounding in c + g·u (and in u = (lo − c)/g) can produce.
            let side = if x < bound.lo { bound.lo } else { bound.hi };
            if e > ROUNDING_ULPS * f64::EPSILON * (next.c.abs() + gu.abs() + side.abs()) {
                *excess = e;
                violated.insert(Limit::State(k));
            }
        }

        Projection { u, target, law_finite, active, violated, skipped, slew_excess, state_excess }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim1(du: Option<f64>, lo: f64, hi: f64) -> Limits<1> {
        Limits::new(-10.0, 10.0, du, [StateBound { lo, hi }]).unwrap()
    }

    #[test]
    fn validation_names_the_field() {
        let e = Limits::<0>::new(1.0, 1.0, None, []).unwrap_err();
        assert_eq!(e, LimitsError::InputRange { u_min: 1.0, u_max: 1.0 });
        assert!(e.to_string().contains("u_min must be < u_max"), "{e}");
        let e = Limits::<0>::new(f64::NAN, 1.0, None, []).unwrap_err();
        assert!(e.to_string().contains("u_min = NaN must be finite"), "{e}");
        let e = Limits::<0>::new(0.0, f64::INFINITY, None, []).unwrap_err();
        assert!(e.to_string().contains("u_max = inf must be finite"), "{e}");
        let e = Limits::<0>::new(-f64::MAX, f64::MAX, None, []).unwrap_err();
        assert!(e.to_string().contains("overflows"), "{e}");
        for du in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = Limits::<0>::new(0.0, 1.0, Some(du), []).unwrap_err();
            assert!(matches!(e, LimitsError::SlewRate { .. }), "{du}");
            assert!(e.to_string().contains("du_max"), "{e}");
        }
        let bad = [(1.0, 0.0, "lo must be ≤ hi"), (f64::NAN, 0.0, "lo is NaN"), (0.0, f64::NAN, "hi is NaN")];
        for (lo, hi, why) in bad {
            let e = Limits::new(0.0, 1.0, None, [StateBound { lo: 0.0, hi: 1.0 }, StateBound { lo, hi }]).unwrap_err();
            assert!(matches!(e, LimitsError::StateBound { index: 1, .. }), "{e}");
            assert!(e.to_string().contains(why) && e.to_string().contains("state bound 1"), "{e}");
        }
        let e = Limits::new(0.0, 1.0, None, [StateBound { lo: f64::INFINITY, hi: f64::INFINITY }]).unwrap_err();
        assert!(e.to_string().contains("lo = +inf"), "{e}");
        // One-sided and zero-width bounds are fine.
        assert!(Limits::new(0.0, 1.0, None, [StateBound { lo: f64::NEG_INFINITY, hi: 0.0 }]).is_ok());
        assert!(Limits::new(0.0, 1.0, None, [StateBound { lo: 0.5, hi: 0.5 }]).is_ok());
    }

    #[test]
    fn first_order_zoh_is_exact_and_handles_a_to_zero() {
        let (ra, rb, h) = (50.0, 1.325, 1e-4);
        let d = FirstOrderZoh::new(ra, rb, h);
        assert!((d.phi - (-ra * h).exp()).abs() < 1e-16);
        // The textbook form loses ~1e-12 relative to cancellation in 1 − e^(−ra·h); expm1 does not.
        let gamma = rb / ra * (1.0 - (-ra * h).exp());
        assert!((d.gamma - gamma).abs() <= 1e-11 * gamma, "{} vs {gamma}", d.gamma);
        let z = ra * h;
        let series =
            rb * h * (1.0 - z / 2.0 + z.powi(2) / 6.0 - z.powi(3) / 24.0 + z.powi(4) / 120.0 - z.powi(5) / 720.0);
        assert!((d.gamma - series).abs() <= 1e-15 * gamma, "{} vs {series}", d.gamma);
        // a → 0: gamma → b·h smoothly, a = 0 exactly gives b·h.
        let d0 = FirstOrderZoh::new(0.0, 2.0, 0.1);
        assert_eq!((d0.phi, d0.gamma), (1.0, 0.2));
        let d1 = FirstOrderZoh::new(1e-12, 2.0, 0.1);
        assert!((d1.gamma - 0.2 * (1.0 - 0.5e-13)).abs() < 1e-16);
        // Unstable a < 0 is exact too: x' = x + u over 1 s.
        let du = FirstOrderZoh::new(-1.0, 1.0, 1.0);
        assert!((du.gamma - (1f64.exp() - 1.0)).abs() < 1e-15);
        // Against a fine Euler integration of x' = −a x + b u from x0 with constant u.
        let (a, b, hh, x0, u) = (3.0, -2.0, 0.05, 0.7, 1.3);
        let (mut x, n) = (x0, 200_000);
        for _ in 0..n {
            x += hh / n as f64 * (-a * x + b * u);
        }
        let p = FirstOrderZoh::new(a, b, hh).next(x0);
        assert!((p.c + p.g * u - x).abs() < 1e-6, "{} vs {x}", p.c + p.g * u);
    }

    #[test]
    fn feasible_case_is_the_projection() {
        let l = lim1(Some(1.0), 0.0, 1.0);
        // x⁺ = 0.5 + 0.1 u in [0, 1] ⇔ u ∈ [−5, 5]; slew around 4: [3, 5].
        let s = |u_law| Sample { u_law, u_prev: 4.0, next: [Affine { c: 0.5, g: 0.1 }] };
        let p = l.project(&s(4.5));
        assert_eq!(p.u, 4.5);
        assert!(p.is_clean());
        let p = l.project(&s(7.0));
        assert_eq!(p.u, 5.0);
        assert_eq!(p.active, LimitSet::SLEW | LimitSet::of(Limit::State(0)), "{}", p.active);
        assert!(!p.is_infeasible());
        let p = l.project(&s(0.0));
        assert_eq!((p.u, p.active), (3.0, LimitSet::SLEW));
        // u_law exactly on the bound: nothing active.
        let p = l.project(&s(3.0));
        assert_eq!((p.u, p.active), (3.0, LimitSet::NONE));
    }

    #[test]
    fn priority_input_then_slew_then_states() {
        // u_prev far above the range: slew cannot be met; input range wins.
        let l = lim1(Some(1.0), 0.0, 1.0);
        let p = l.project(&Sample { u_law: 0.0, u_prev: 20.0, next: [Affine { c: 0.0, g: 0.1 }] });
        assert_eq!(p.u, 10.0);
        assert_eq!(p.violated, LimitSet::SLEW);
        assert_eq!(p.slew_excess, 9.0);
        assert!(p.active.contains(Limit::InputRange) && p.active.contains(Limit::Slew));
        // State wants u ≤ −5 but slew allows [3, 5]: slew wins, state violated at u = 3.
        let p = l.project(&Sample { u_law: 4.0, u_prev: 4.0, next: [Affine { c: 1.5, g: 0.1 }] });
        assert_eq!(p.u, 3.0);
        assert_eq!(p.violated, LimitSet::of(Limit::State(0)));
        assert!((p.state_excess[0] - 0.8).abs() < 1e-15, "{}", p.state_excess[0]);
        // Two conflicting state bounds: the first declared wins.
        let l2 = Limits::new(-10.0, 10.0, None, [StateBound { lo: 0.0, hi: 1.0 }; 2]).unwrap();
        let next = [Affine { c: 0.0, g: 1.0 }, Affine { c: -5.0, g: 1.0 }]; // u ∈ [0,1] vs [5,6]
        let p = l2.project(&Sample { u_law: 3.0, u_prev: f64::NAN, next });
        assert_eq!(p.u, 1.0);
        assert_eq!(p.violated, LimitSet::of(Limit::State(1)));
        assert_eq!(p.active, LimitSet::of(Limit::State(0)) | LimitSet::of(Limit::State(1)));
    }

    #[test]
    fn non_finite_inputs_give_a_finite_in_range_u() {
        let l = lim1(Some(0.5), -1.0, 1.0);
        let vals = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, 3.0, -1e308, 1e308, 5e-324];
        for &u_law in &vals {
            for &u_prev in &vals {
                for &c in &vals {
                    for &g in &vals {
                        let p = l.project(&Sample { u_law, u_prev, next: [Affine { c, g }] });
                        assert!(p.u.is_finite() && (-10.0..=10.0).contains(&p.u), "{u_law} {u_prev} {c} {g}: {p:?}");
                        assert_eq!(p.law_finite, u_law.is_finite());
                        assert_eq!(p.skipped.contains(Limit::Slew), !u_prev.is_finite());
                        assert_eq!(p.skipped.contains(Limit::State(0)), !(c.is_finite() && g.is_finite()));
                        assert!(p.slew_excess.is_finite() && p.slew_excess >= 0.0, "{p:?}");
                        assert!(p.state_excess[0] >= 0.0, "{p:?}");
                    }
                }
            }
        }
        // Fallbacks: hold u_prev, else mid-range.
        let l0 = Limits::<0>::new(0.0, 4.0, None, []).unwrap();
        assert_eq!(l0.project(&Sample { u_law: f64::NAN, u_prev: 3.0, next: [] }).u, 3.0);
        assert_eq!(l0.project(&Sample { u_law: f64::INFINITY, u_prev: f64::NAN, next: [] }).u, 2.0);
    }

    #[test]
    fn zero_gain_bound_reports_but_does_not_move_u() {
        let l = lim1(None, 0.0, 1.0);
        let p = l.project(&Sample { u_law: 2.0, u_prev: f64::NAN, next: [Affine { c: 1.5, g: 0.0 }] });
        assert_eq!(p.u, 2.0);
        assert_eq!(p.violated, LimitSet::of(Limit::State(0)));
        assert_eq!(p.state_excess[0], 0.5);
        assert!(p.active.is_empty() && p.is_infeasible());
        let p = l.project(&Sample { u_law: 2.0, u_prev: f64::NAN, next: [Affine { c: 0.5, g: 0.0 }] });
        assert!(p.is_clean());
    }

    #[test]
    fn limit_set_display() {
        let s = LimitSet::INPUT_RANGE | LimitSet::of(Limit::State(3));
        assert_eq!(s.to_string(), "input range, state 3");
        assert_eq!(LimitSet::NONE.to_string(), "none");
        assert_eq!(s.len(), 2);
        assert!(!LimitSet::of(Limit::State(99)).contains(Limit::State(99)));
    }
}
