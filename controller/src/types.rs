//! Plain typed values that cross the controller's public API.
//!
//! Units are those of `shared/design/law.md`: cm, daN, bar (= daN/cm²), s, rad, V.
//! Generated code works on arrays; these structs give each number its name and unit.

/// Plant state x of law.md eq. (10).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State {
    /// θp, motor shaft angle \[rad\].
    pub x1: f64,
    /// ω, shaft speed [rad/s].
    pub x2: f64,
    /// P_L, load pressure \[bar\].
    pub x3: f64,
    /// A_v, valve opening (spool area) \[cm²\].
    pub x4: f64,
}

impl State {
    pub const fn to_array(&self) -> [f64; 4] {
        [self.x1, self.x2, self.x3, self.x4]
    }
    pub const fn from_array(a: [f64; 4]) -> Self {
        Self { x1: a[0], x2: a[1], x3: a[2], x4: a[3] }
    }
}

/// The six physical parameters θ = (wa, wb, wc, pa, pb, pc) of law.md: true values in the plant,
/// estimates θ̂ in the controller.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Params {
    /// wa = Dm/J [bar⁻¹·s⁻²·rad... i.e. rad/s² per bar].
    pub wa: f64,
    /// wb = B/J, viscous friction [s⁻¹].
    pub wb: f64,
    /// wc = T_L/J, load torque [rad/s²].
    pub wc: f64,
    /// pa = 2βCd/(V√ρ), flow gain [bar/s per (cm²·√bar)].
    pub pa: f64,
    /// pb = 2βC_L/V, leakage [s⁻¹].
    pub pb: f64,
    /// pc = 2βDm/V, motor displacement term [bar/rad].
    pub pc: f64,
}

impl Params {
    pub const fn to_array(&self) -> [f64; 6] {
        [self.wa, self.wb, self.wc, self.pa, self.pb, self.pc]
    }
    pub const fn from_array(a: [f64; 6]) -> Self {
        Self { wa: a[0], wb: a[1], wc: a[2], pa: a[3], pb: a[4], pc: a[5] }
    }
}

/// Constants the controller knows exactly.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Known {
    /// ra = 1/τv, valve bandwidth [s⁻¹].
    pub ra: f64,
    /// rb = K/τv, valve gain over time constant [cm²/(V·s)].
    pub rb: f64,
    /// Ps, supply pressure \[bar\].
    pub ps: f64,
    /// a, steepness of the sign approximation sigm(z) = tanh(a·z/2) [cm⁻²].
    pub a: f64,
}

impl Known {
    pub const fn to_array(&self) -> [f64; 4] {
        [self.ra, self.rb, self.ps, self.a]
    }
}

/// Backstepping gains ρ1..ρ4 (law.md; the Lyapunov weights are 1/ρi).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Gains {
    pub rho1: f64,
    pub rho2: f64,
    pub rho3: f64,
    pub rho4: f64,
}

impl Gains {
    pub const fn to_array(&self) -> [f64; 4] {
        [self.rho1, self.rho2, self.rho3, self.rho4]
    }
}

/// Desired position x1d = r0 and its time derivatives r1..r4 (x1d must be C⁴).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    pub r0: f64,
    pub r1: f64,
    pub r2: f64,
    pub r3: f64,
    pub r4: f64,
}

impl Reference {
    pub const fn to_array(&self) -> [f64; 5] {
        [self.r0, self.r1, self.r2, self.r3, self.r4]
    }
}

/// What one evaluation of the backstepping law yields.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LawOutput {
    /// Valve command u \[V\] solving eq. (27).
    pub u: f64,
    /// Virtual controls α1 = x2d, α2 = x3d, α3 = x4d.
    pub alpha: [f64; 3],
    /// Tracking errors e1..e4 (e_i = x_i − α_{i−1}, e1 = x1 − r0).
    pub e: [f64; 4],
    /// Coefficient of u in eq. (27): D = rb·(1 − ∂α3/∂x4). D → 0 is a real singularity.
    pub d: f64,
}
