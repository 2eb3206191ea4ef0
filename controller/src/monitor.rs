//! The Lyapunov monitor: does the plant still behave as the model with the current estimates
//! predicts?
//!
//! With V = Σ e_i²/(2ρ_i), the V̇ the model predicts with the current estimates at the applied
//! input u is −Σe² + (e_n/ρ_n)·D·(u − u_law): the law makes it −Σe² at its own u, and V̇ is affine
//! in u. [`crate::step::Controller`] forms it from the law's e and D (what the generated
//! `lyapunov` computes, without its 137 operations; the identity is checked on every model in
//! controller/tests/derived_emitted.rs). Over each period the monitor
//! compares the measured change V_k − V_(k−1) with the prediction h·(V̇_start + V̇_end)/2
//! (trapezoid, both ends at the input that was applied over the period). Its residual is
//! low-passed (`detect_time_constant`) and compared with its own running level
//! (`level_time_constant`), as the identifier's reset detector does: "model mismatch" is flagged
//! while the low-passed residual² exceeds `threshold` × max(level, floor²), the floor being
//! `floor` × the predicted change h·Σe² (so a noise-free run, whose residual is round-off sized,
//! does not flag on nothing). The level is frozen while flagged, so a persistent mismatch stays
//! flagged until the residual really returns to its old size — once the identifier has
//! re-converged. The test must hold for `persistence` before the flag goes up. No allocation, no panic; non-finite values skip the sample.

/// Tuning of the monitor. Times in s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonitorSettings {
    /// Time constant of the low-pass on the residual.
    pub detect_time_constant: f64,
    /// Time constant of the running level of the low-passed residual².
    pub level_time_constant: f64,
    /// Flag when residual² > threshold · max(level, floor²); > 1.
    pub threshold: f64,
    /// Floor of the residual's scale, relative to the predicted change h·Σe²; ≥ 0.
    pub floor: f64,
    /// No flag for this long after start-up (the level is learning) \[s\].
    pub holdoff: f64,
    /// The test must hold this long before the flag is raised \[s\] (an isolated noise spike is
    /// not a mismatch).
    pub persistence: f64,
}

impl Default for MonitorSettings {
    fn default() -> Self {
        MonitorSettings {
            detect_time_constant: 0.003,
            level_time_constant: 0.5,
            threshold: 100.0,
            floor: 0.05,
            holdoff: 0.2,
            persistence: 0.002,
        }
    }
}

/// One period's verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MonitorStatus {
    /// Measured minus predicted change of V over the period.
    pub residual: f64,
    /// The low-passed residual over the square root of its reference level (flag above √threshold).
    pub normalised: f64,
    /// "Model mismatch".
    pub flagged: bool,
}

/// The monitor's state (see the module doc).
#[derive(Clone, Copy, Debug)]
pub struct LyapunovMonitor {
    s: MonitorSettings,
    h: f64,
    c_detect: f64,
    c_level: f64,
    holdoff: u64,
    persist: u64,
    /// Consecutive periods the test has held.
    run: u64,
    /// (V, V̇ at the start of the period under the applied input), from the last sample.
    last: Option<(f64, f64)>,
    m: f64,
    level: f64,
    samples: u64,
    flagged: bool,
    status: MonitorStatus,
}

impl LyapunovMonitor {
    /// A monitor for sample period `h` (settings as given; non-finite or non-positive times
    /// fall back to the defaults', never a panic).
    pub fn new(s: MonitorSettings, h: f64) -> LyapunovMonitor {
        let d = MonitorSettings::default();
        let pos = |v: f64, dv: f64| if v.is_finite() && v > 0.0 { v } else { dv };
        let s = MonitorSettings {
            detect_time_constant: pos(s.detect_time_constant, d.detect_time_constant),
            level_time_constant: pos(s.level_time_constant, d.level_time_constant),
            threshold: if s.threshold.is_finite() && s.threshold > 1.0 { s.threshold } else { d.threshold },
            floor: if s.floor.is_finite() && s.floor >= 0.0 { s.floor } else { d.floor },
            holdoff: if s.holdoff.is_finite() && s.holdoff >= 0.0 { s.holdoff } else { d.holdoff },
            persistence: if s.persistence.is_finite() && s.persistence >= 0.0 { s.persistence } else { d.persistence },
        };
        let h = pos(h, 1e-4);
        LyapunovMonitor {
            c_detect: 1.0 - (-h / s.detect_time_constant).exp(),
            c_level: 1.0 - (-h / s.level_time_constant).exp(),
            holdoff: (s.holdoff / h).ceil() as u64,
            persist: (s.persistence / h).round() as u64,
            run: 0,
            s,
            h,
            last: None,
            m: 0.0,
            level: 0.0,
            samples: 0,
            flagged: false,
            status: MonitorStatus::default(),
        }
    }

    /// One period: `v` and `v_dot_end` at this sample under the input applied over the period
    /// just ended, `sum_e2` = Σe² now, and `v_dot_next` at this sample under the input now chosen.
    pub fn update(&mut self, v: f64, v_dot_end: f64, sum_e2: f64, v_dot_next: f64) -> MonitorStatus {
        if !(v.is_finite() && v_dot_end.is_finite() && sum_e2.is_finite() && v_dot_next.is_finite()) {
            self.last = None;
            return self.status;
        }
        let Some((v0, vd0)) = self.last.replace((v, v_dot_next)) else {
            return self.status;
        };
        let residual = (v - v0) - 0.5 * self.h * (vd0 + v_dot_end);
        self.m += self.c_detect * (residual - self.m);
        let m2 = self.m * self.m;
        let floor = self.s.floor * self.h * sum_e2;
        let reference = self.level.max(floor * floor).max(f64::MIN_POSITIVE);
        self.samples += 1;
        let armed = self.samples > self.holdoff;
        let over = m2 > self.s.threshold * reference;
        self.run = if over { self.run + 1 } else { 0 };
        self.flagged =
            armed && if self.flagged { m2 > 0.25 * self.s.threshold * reference } else { self.run > self.persist };
        if !self.flagged {
            // The level learns only from unflagged periods (a mismatch must not become normal).
            self.level += self.c_level * (m2 - self.level);
        }
        self.status = MonitorStatus { residual, normalised: self.m / reference.sqrt(), flagged: self.flagged };
        self.status
    }
}
