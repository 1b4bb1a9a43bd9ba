//! The extra distance a controller keeps from an obstacle it has seen moving fast: the
//! rule `optimizer.mpc_fast_obstacle_*` and `reactive.qp.fast_obstacle_*` configure,
//! shared by the MPC's sensed obstacles and the reactive QP's dampers (the two crates do
//! not import each other).
//!
//! One that moved fast and stopped, or keeps moving, may go on at that speed in any
//! direction, and a constant-velocity prediction (or dampers that see only how it moves
//! now) holds a parked one still; an arm that gives way at `braking_m_s2` loses
//! `(v^2 - slow^2) / (2 braking)` before it moves as fast as an obstacle at `v` (the part
//! below `slow_m_s` the safety distance covers). Pure: the caller supplies the speeds and
//! the time between them.

/// The margin's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarginRule {
    /// Speeds up to this get no margin, m/s.
    pub slow_m_s: f64,
    /// How fast the arm is taken to give way, m/s^2 (not positive: no margin).
    pub braking_m_s2: f64,
    /// The largest margin, m.
    pub cap_m: f64,
    /// The time constant over which a speed seen is forgotten, s: the remembered speed
    /// is the largest of `speed_i exp(-(t - t_i) / memory)` over the sightings `i`.
    pub memory_s: f64,
    /// The fastest a margin grows, m/s: an obstacle first seen fast does not put the arm
    /// inside its margin from one sighting to the next (the MPC's push-out at once took
    /// the arm over its velocity limits).
    pub growth_m_s: f64,
}

impl MarginRule {
    /// The margin for a remembered speed `v`, m.
    pub fn margin(&self, v: f64) -> f64 {
        let slow = self.slow_m_s.max(0.0);
        if self.braking_m_s2.is_nan() || self.braking_m_s2 <= 0.0 || v <= slow {
            return 0.0;
        }
        ((v * v - slow * slow) / (2.0 * self.braking_m_s2)).min(self.cap_m)
    }

    /// The remembered speed and the margin after a sighting at `speed` (m/s), `elapsed_s`
    /// after the one that left `(recent_m_s, margin_m)`: the speed decayed over the time,
    /// or the new one if larger; the margin the rule's for it, grown from the last by at
    /// most `growth_m_s` over the time. A non-finite `elapsed_s` forgets the speed and
    /// keeps the margin from growing.
    pub fn update(&self, recent_m_s: f64, margin_m: f64, speed: f64, elapsed_s: f64) -> (f64, f64) {
        let since = elapsed_s.max(0.0);
        let decayed = if since.is_finite() && self.memory_s > 0.0 {
            recent_m_s * (-since / self.memory_s).exp()
        } else {
            0.0
        };
        let recent = speed.max(decayed);
        let grown = if since.is_finite() {
            margin_m + self.growth_m_s.max(0.0) * since
        } else {
            margin_m
        };
        (recent, self.margin(recent).min(grown))
    }
}
