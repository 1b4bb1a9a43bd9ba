//! How an obstacle moves: static, linear, a horizontal circle or timed waypoints, as a
//! position at time `t`.

use serde::{Deserialize, Serialize};

use super::{Failure, TimedPoint, finite3, increasing_times, interpolate, lerp, positive};

/// How an obstacle moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Motion {
    /// Stays at `position`.
    Static {
        /// Position, m.
        position: [f64; 3],
    },
    /// From `from` (until `t0_s`) to `to` (from `t1_s` on), at constant speed in between.
    Linear {
        /// Start position, m.
        from: [f64; 3],
        /// End position, m.
        to: [f64; 3],
        /// When it starts moving, s.
        t0_s: f64,
        /// When it arrives, s.
        t1_s: f64,
    },
    /// A horizontal circle `center + radius (cos(w t + phase), sin(w t + phase), 0)`.
    Circle {
        /// Centre, m.
        center: [f64; 3],
        /// Radius, m.
        radius_m: f64,
        /// Angular speed, rad/s.
        omega_rad_s: f64,
        /// Phase at t = 0, rad.
        phase_rad: f64,
    },
    /// Timed points, linearly interpolated.
    Waypoints {
        /// The points, in increasing time.
        points: Vec<TimedPoint>,
    },
}

impl Motion {
    /// The obstacle position at time `t`, m.
    pub fn position(&self, t: f64) -> [f64; 3] {
        match self {
            Motion::Static { position } => *position,
            Motion::Linear {
                from,
                to,
                t0_s,
                t1_s,
            } => {
                let s = if t <= *t0_s {
                    0.0
                } else if t >= *t1_s {
                    1.0
                } else {
                    (t - t0_s) / (t1_s - t0_s)
                };
                lerp(from, to, s)
            }
            Motion::Circle {
                center,
                radius_m,
                omega_rad_s,
                phase_rad,
            } => {
                let (s, c) = (omega_rad_s * t + phase_rad).sin_cos();
                [
                    center[0] + radius_m * c,
                    center[1] + radius_m * s,
                    center[2],
                ]
            }
            Motion::Waypoints { points } => interpolate(points, t),
        }
    }
}

/// Checks an obstacle's motion; `field` names one of the obstacle's fields.
pub(super) fn check(motion: &Motion, field: impl Fn(&str) -> String) -> Result<(), Failure> {
    match motion {
        Motion::Static { position } => finite3(field("motion.position"), position)?,
        Motion::Linear {
            from,
            to,
            t0_s,
            t1_s,
        } => {
            finite3(field("motion.from"), from)?;
            finite3(field("motion.to"), to)?;
            if !(t0_s.is_finite() && t1_s.is_finite() && *t0_s >= 0.0 && t1_s > t0_s) {
                return Err((field("motion"), "needs 0 <= t0_s < t1_s".into()));
            }
        }
        Motion::Circle {
            center,
            radius_m,
            omega_rad_s,
            phase_rad,
        } => {
            finite3(field("motion.center"), center)?;
            positive(field("motion.radius_m"), *radius_m)?;
            if !(omega_rad_s.is_finite() && phase_rad.is_finite()) {
                return Err((
                    field("motion"),
                    "omega_rad_s and phase_rad must be finite".into(),
                ));
            }
        }
        Motion::Waypoints { points } => {
            increasing_times(field("motion.points"), points.iter().map(|p| p.t_s))?;
            for (k, p) in points.iter().enumerate() {
                finite3(field(&format!("motion.points[{k}].p")), &p.p)?;
            }
        }
    }
    Ok(())
}
