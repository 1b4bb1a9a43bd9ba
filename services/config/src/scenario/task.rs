//! The flange's task: a circle in any plane, timed waypoints or a fixed point, as a
//! target position and velocity at time `t`.

use serde::{Deserialize, Serialize};

use super::{TimedPoint, finite3, interpolate, positive};

/// The flange's task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Task {
    /// A circle: `center + radius (cos(w t + phase) u + sin(w t + phase) v)`, with `u`, `v`
    /// spanning the plane normal to `normal` (`u = x`, `v = y` for `normal = z`).
    Circle {
        /// Centre, m.
        center: [f64; 3],
        /// Radius, m.
        radius_m: f64,
        /// Angular speed, rad/s.
        omega_rad_s: f64,
        /// Plane normal.
        normal: [f64; 3],
        /// Phase at t = 0, rad.
        phase_rad: f64,
    },
    /// Timed points, linearly interpolated (held before the first and after the last).
    Waypoints {
        /// The points, in increasing time.
        points: Vec<TimedPoint>,
    },
    /// One fixed point.
    Hold {
        /// The point, m.
        p: [f64; 3],
    },
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The in-plane axes `u`, `v` of a circle with normal `n`: `u` is x projected into the
/// plane (y when x is too close to the normal), `v = n x u`.
fn plane_axes(normal: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = normalize(normal);
    let pick = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let d = pick[0] * n[0] + pick[1] * n[1] + pick[2] * n[2];
    let u = normalize([pick[0] - d * n[0], pick[1] - d * n[1], pick[2] - d * n[2]]);
    (u, cross(n, u))
}

impl Task {
    /// Checks the task's values; on failure returns the dotted field (under `prefix`)
    /// and what is wrong with it.
    pub fn check(&self, prefix: &str) -> Result<(), (String, String)> {
        match self {
            Task::Circle {
                center,
                radius_m,
                omega_rad_s,
                normal,
                phase_rad,
            } => {
                finite3(format!("{prefix}.center"), center)?;
                positive(format!("{prefix}.radius_m"), *radius_m)?;
                finite3(format!("{prefix}.normal"), normal)?;
                if normal.iter().map(|x| x * x).sum::<f64>() < 1e-18 {
                    return Err((format!("{prefix}.normal"), "must not be zero".into()));
                }
                if !(omega_rad_s.is_finite() && phase_rad.is_finite()) {
                    return Err((
                        prefix.to_owned(),
                        "omega_rad_s and phase_rad must be finite".into(),
                    ));
                }
            }
            Task::Waypoints { points } => {
                let field = format!("{prefix}.points");
                if points.is_empty() {
                    return Err((field, "needs at least one point".into()));
                }
                let mut last = f64::NEG_INFINITY;
                for (i, p) in points.iter().enumerate() {
                    if !(p.t_s.is_finite() && p.t_s >= 0.0 && p.t_s > last) {
                        return Err((
                            field,
                            "times must be finite, >= 0 and strictly increasing".into(),
                        ));
                    }
                    last = p.t_s;
                    finite3(format!("{prefix}.points[{i}].p"), &p.p)?;
                }
            }
            Task::Hold { p } => finite3(format!("{prefix}.p"), p)?,
        }
        Ok(())
    }

    /// The velocity of the flange target at time `t`, m/s (the time derivative of
    /// [`Task::target`]; for waypoints the slope of the current segment, zero before the
    /// first and after the last point).
    pub fn velocity(&self, t: f64) -> [f64; 3] {
        match self {
            Task::Circle {
                radius_m,
                omega_rad_s,
                normal,
                phase_rad,
                ..
            } => {
                let (u, v) = plane_axes(*normal);
                let (s, c) = (omega_rad_s * t + phase_rad).sin_cos();
                let k = radius_m * omega_rad_s;
                std::array::from_fn(|i| k * (c * v[i] - s * u[i]))
            }
            Task::Waypoints { points } => match points.iter().position(|p| p.t_s > t) {
                None | Some(0) => [0.0; 3],
                Some(i) => {
                    let (a, b) = (&points[i - 1], &points[i]);
                    let dt = b.t_s - a.t_s;
                    std::array::from_fn(|k| (b.p[k] - a.p[k]) / dt)
                }
            },
            Task::Hold { .. } => [0.0; 3],
        }
    }

    /// The flange target at time `t`, m.
    pub fn target(&self, t: f64) -> [f64; 3] {
        match self {
            Task::Circle {
                center,
                radius_m,
                omega_rad_s,
                normal,
                phase_rad,
            } => {
                let (u, v) = plane_axes(*normal);
                let (s, c) = (omega_rad_s * t + phase_rad).sin_cos();
                std::array::from_fn(|i| center[i] + radius_m * (c * u[i] + s * v[i]))
            }
            Task::Waypoints { points } => interpolate(points, t),
            Task::Hold { p } => *p,
        }
    }
}
