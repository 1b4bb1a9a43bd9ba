//! Scenario files (`config/scenarios/*.toml`): a task for the flange, obstacles with
//! their shapes and motions, and the run's duration, start and safety distance. The
//! format and every key's meaning are documented in `config/scenarios/README.md`.
//!
//! Pure: parsing, validation, and the task target and obstacle positions as functions of
//! time (`t` in seconds from the start of the run).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Why a scenario file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, or a value of the wrong type.
    #[error("scenario {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// A value out of range.
    #[error("scenario {path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name, reported in the metrics.
    pub name: String,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Start joint configuration, rad.
    pub start: Vec<f64>,
    /// Clearance every robot capsule should keep from every obstacle, m.
    pub safety_distance_m: f64,
    /// Tracking metrics ignore the run before this time, s (default 0).
    #[serde(default)]
    pub metrics_from_s: f64,
    /// What the flange should follow.
    pub task: Task,
    /// The obstacles.
    #[serde(default)]
    pub obstacles: Vec<ScenarioObstacle>,
    /// Joint waypoints for the `script` strategy.
    #[serde(default)]
    pub script: Option<Script>,
}

/// A position at a time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedPoint {
    /// Time, s.
    pub t_s: f64,
    /// Position, m.
    pub p: [f64; 3],
}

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

/// A primitive shape (capsules and cylinders along local z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PrimitiveSpec {
    /// A ball.
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// A box.
    Box {
        /// Full edge lengths, m.
        size_m: [f64; 3],
    },
    /// A capsule along z.
    Capsule {
        /// Radius, m.
        radius_m: f64,
        /// Segment length between the sphere centres, m.
        length_m: f64,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius, m.
        radius_m: f64,
        /// Height, m.
        length_m: f64,
    },
}

/// One part of a compound shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// The part's shape.
    pub shape: PrimitiveSpec,
    /// Its position in the obstacle frame, m.
    pub offset: [f64; 3],
}

/// An obstacle's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ShapeSpec {
    /// One primitive.
    Primitive(PrimitiveSpec),
    /// Several primitives (`kind = "compound"`).
    Compound(CompoundSpec),
}

/// A compound shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompoundSpec {
    /// Must be `"compound"`.
    pub kind: CompoundKind,
    /// The parts.
    pub parts: Vec<PartSpec>,
}

/// The tag of a compound shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CompoundKind {
    /// `"compound"`.
    Compound,
}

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

/// One obstacle of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioObstacle {
    /// Its id (a key segment).
    pub id: String,
    /// Its shape.
    pub shape: ShapeSpec,
    /// Its motion.
    pub motion: Motion,
}

/// Joint waypoints at times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedJoints {
    /// Time, s.
    pub t_s: f64,
    /// Joint positions, rad.
    pub q: Vec<f64>,
}

/// `[script]`: the `script` strategy's joint trajectory, linearly interpolated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// The waypoints, in increasing time.
    pub waypoints: Vec<TimedJoints>,
}

fn lerp(a: &[f64; 3], b: &[f64; 3], s: f64) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s)
}

/// Linear interpolation of timed points (held outside their time span).
fn interpolate(points: &[TimedPoint], t: f64) -> [f64; 3] {
    match points.iter().position(|p| p.t_s > t) {
        None => points.last().map_or([0.0; 3], |p| p.p),
        Some(0) => points[0].p,
        Some(i) => {
            let (a, b) = (&points[i - 1], &points[i]);
            lerp(&a.p, &b.p, (t - a.t_s) / (b.t_s - a.t_s))
        }
    }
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
        let finite3 = |field: String, v: &[f64; 3]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err((field, format!("{v:?} must be finite")))
            }
        };
        match self {
            Task::Circle {
                center,
                radius_m,
                omega_rad_s,
                normal,
                phase_rad,
            } => {
                finite3(format!("{prefix}.center"), center)?;
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err((
                        format!("{prefix}.radius_m"),
                        format!("{radius_m} must be finite and > 0"),
                    ));
                }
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

impl Script {
    /// The scripted joint positions at time `t` (held outside the waypoints' span).
    pub fn q(&self, t: f64) -> Vec<f64> {
        let w = &self.waypoints;
        match w.iter().position(|p| p.t_s > t) {
            None => w.last().map(|p| p.q.clone()).unwrap_or_default(),
            Some(0) => w[0].q.clone(),
            Some(i) => {
                let (a, b) = (&w[i - 1], &w[i]);
                let s = (t - a.t_s) / (b.t_s - a.t_s);
                a.q.iter().zip(&b.q).map(|(x, y)| x + (y - x) * s).collect()
            }
        }
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates scenario TOML that came from `path`.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        scenario.validate(path)?;
        Ok(scenario)
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self, path: &Path) -> Result<(), ScenarioError> {
        let invalid = |field: String, message: String| ScenarioError::Invalid {
            path: path.to_owned(),
            field,
            message,
        };
        let positive = |field: &str, v: f64| -> Result<(), ScenarioError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(
                    field.to_owned(),
                    format!("{v} must be finite and > 0"),
                ))
            }
        };
        let finite3 = |field: String, v: &[f64; 3]| -> Result<(), ScenarioError> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(invalid(field, format!("{v:?} must be finite")))
            }
        };
        let times =
            |field: String, times: &mut dyn Iterator<Item = f64>| -> Result<(), ScenarioError> {
                let mut last = f64::NEG_INFINITY;
                let mut count = 0;
                for t in times {
                    if !(t.is_finite() && t >= 0.0 && t > last) {
                        return Err(invalid(
                            field,
                            "times must be finite, >= 0 and strictly increasing".into(),
                        ));
                    }
                    last = t;
                    count += 1;
                }
                if count == 0 {
                    return Err(invalid(field, "needs at least one point".into()));
                }
                Ok(())
            };
        if self.name.is_empty() {
            return Err(invalid("name".into(), "must not be empty".into()));
        }
        positive("duration_s", self.duration_s)?;
        if self.duration_s > 3600.0 {
            return Err(invalid("duration_s".into(), "at most 3600 s".into()));
        }
        if self.start.is_empty() || self.start.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                "start".into(),
                "must be a non-empty list of finite angles".into(),
            ));
        }
        if !(self.safety_distance_m.is_finite() && self.safety_distance_m >= 0.0) {
            return Err(invalid(
                "safety_distance_m".into(),
                "must be finite and >= 0".into(),
            ));
        }
        if !(self.metrics_from_s.is_finite()
            && self.metrics_from_s >= 0.0
            && self.metrics_from_s < self.duration_s)
        {
            return Err(invalid(
                "metrics_from_s".into(),
                "must be in [0, duration_s)".into(),
            ));
        }
        self.task
            .check("task")
            .map_err(|(field, message)| invalid(field, message))?;
        let mut ids = std::collections::BTreeSet::new();
        for (i, o) in self.obstacles.iter().enumerate() {
            let field = |name: &str| format!("obstacles[{i}].{name}");
            if o.id.is_empty()
                || o.id.len() > 64
                || !o
                    .id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            {
                return Err(invalid(
                    field("id"),
                    format!("{:?} is not a key segment", o.id),
                ));
            }
            if !ids.insert(o.id.as_str()) {
                return Err(invalid(field("id"), format!("{:?} is used twice", o.id)));
            }
            let check_primitive = |p: &PrimitiveSpec, name: String| -> Result<(), ScenarioError> {
                let sizes: Vec<f64> = match p {
                    PrimitiveSpec::Sphere { radius_m } => vec![*radius_m],
                    PrimitiveSpec::Box { size_m } => size_m.to_vec(),
                    PrimitiveSpec::Capsule { radius_m, length_m }
                    | PrimitiveSpec::Cylinder { radius_m, length_m } => vec![*radius_m, *length_m],
                };
                if sizes.iter().all(|s| s.is_finite() && *s > 0.0) {
                    Ok(())
                } else {
                    Err(invalid(name, "sizes must be finite and > 0".into()))
                }
            };
            match &o.shape {
                ShapeSpec::Primitive(p) => check_primitive(p, field("shape"))?,
                ShapeSpec::Compound(c) => {
                    if c.parts.is_empty() || c.parts.len() > 16 {
                        return Err(invalid(field("shape.parts"), "needs 1 to 16 parts".into()));
                    }
                    for (k, part) in c.parts.iter().enumerate() {
                        check_primitive(&part.shape, field(&format!("shape.parts[{k}].shape")))?;
                        finite3(field(&format!("shape.parts[{k}].offset")), &part.offset)?;
                    }
                }
            }
            match &o.motion {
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
                        return Err(invalid(field("motion"), "needs 0 <= t0_s < t1_s".into()));
                    }
                }
                Motion::Circle {
                    center,
                    radius_m,
                    omega_rad_s,
                    phase_rad,
                } => {
                    finite3(field("motion.center"), center)?;
                    positive(&field("motion.radius_m"), *radius_m)?;
                    if !(omega_rad_s.is_finite() && phase_rad.is_finite()) {
                        return Err(invalid(
                            field("motion"),
                            "omega_rad_s and phase_rad must be finite".into(),
                        ));
                    }
                }
                Motion::Waypoints { points } => {
                    times(field("motion.points"), &mut points.iter().map(|p| p.t_s))?;
                    for (k, p) in points.iter().enumerate() {
                        finite3(field(&format!("motion.points[{k}].p")), &p.p)?;
                    }
                }
            }
        }
        if let Some(script) = &self.script {
            times(
                "script.waypoints".into(),
                &mut script.waypoints.iter().map(|w| w.t_s),
            )?;
            for (i, w) in script.waypoints.iter().enumerate() {
                if w.q.len() != self.start.len() || w.q.iter().any(|v| !v.is_finite()) {
                    return Err(invalid(
                        format!("script.waypoints[{i}].q"),
                        format!("needs {} finite joint values", self.start.len()),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
name = "front-circle-static-sphere"
duration_s = 12.0
start = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
safety_distance_m = 0.05
metrics_from_s = 1.0

[task]
kind = "circle"
center = [0.45, 0.0, 0.5]
radius_m = 0.15
omega_rad_s = 1.0
normal = [0.0, 0.0, 1.0]
phase_rad = 3.14159265

[[obstacles]]
id = "ball"
shape = { kind = "sphere", radius_m = 0.05 }
motion = { kind = "static", position = [0.6, 0.0, 0.5] }

[[obstacles]]
id = "tree"
shape = { kind = "compound", parts = [
  { shape = { kind = "cylinder", radius_m = 0.1, length_m = 0.074 }, offset = [0.0, 0.0, 0.037] },
  { shape = { kind = "sphere", radius_m = 0.148 }, offset = [0.0, 0.0, 0.185] },
] }
motion = { kind = "linear", from = [0.5, -0.5, 0.0], to = [0.5, 0.5, 0.0], t0_s = 2.0, t1_s = 6.0 }

[script]
waypoints = [{ t_s = 0.0, q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785] },
             { t_s = 2.0, q = [0.5, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785] }]
"#;

    fn example() -> Scenario {
        Scenario::from_toml_str(EXAMPLE, Path::new("example.toml")).expect("parses")
    }

    #[test]
    fn the_documented_example_parses_with_every_key() {
        let s = example();
        assert_eq!(s.name, "front-circle-static-sphere");
        assert_eq!(s.obstacles.len(), 2);
        assert!(matches!(&s.obstacles[1].shape, ShapeSpec::Compound(c) if c.parts.len() == 2));
        assert!(s.script.is_some());
    }

    #[test]
    // The example's phase is the literal 3.14159265 of the documented format, not PI.
    #[allow(clippy::approx_constant)]
    fn the_circle_starts_at_centre_plus_radius_cos_sin() {
        let s = example();
        let p0 = s.task.target(0.0);
        let phase: f64 = 3.14159265;
        assert!((p0[0] - (0.45 + 0.15 * phase.cos())).abs() < 1e-12);
        assert!((p0[1] - 0.15 * phase.sin()).abs() < 1e-12);
        assert_eq!(p0[2], 0.5);
        // A quarter period later it has turned by pi/2 about +z.
        let p = s.task.target(std::f64::consts::FRAC_PI_2);
        assert!((p[0] - (0.45 + 0.15 * (phase + std::f64::consts::FRAC_PI_2).cos())).abs() < 1e-12);
        // Any normal: the point stays in the plane at the radius.
        let tilted = Task::Circle {
            center: [0.0; 3],
            radius_m: 0.2,
            omega_rad_s: 1.0,
            normal: [1.0, 1.0, 0.0],
            phase_rad: 0.0,
        };
        for t in [0.0, 0.7, 2.0] {
            let p = tilted.target(t);
            assert!((p[0] + p[1]).abs() < 1e-12, "in the plane");
            assert!(((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.2).abs() < 1e-12);
        }
    }

    #[test]
    fn task_velocity_is_the_derivative_of_the_target() {
        let tasks = [
            Task::Circle {
                center: [0.1, 0.0, 0.5],
                radius_m: 0.2,
                omega_rad_s: 1.5,
                normal: [1.0, 1.0, 0.5],
                phase_rad: 0.3,
            },
            Task::Waypoints {
                points: vec![
                    TimedPoint {
                        t_s: 0.5,
                        p: [0.0, 0.0, 0.0],
                    },
                    TimedPoint {
                        t_s: 1.5,
                        p: [0.2, -0.1, 0.4],
                    },
                ],
            },
            Task::Hold { p: [0.3, 0.0, 0.2] },
        ];
        let h = 1e-6;
        for task in &tasks {
            for t in [0.2, 0.9, 1.2, 2.0] {
                let (a, b) = (task.target(t - h), task.target(t + h));
                let v = task.velocity(t);
                for k in 0..3 {
                    let fd = (b[k] - a[k]) / (2.0 * h);
                    assert!(
                        (fd - v[k]).abs() < 1e-6,
                        "{task:?} t={t} axis {k}: {fd} vs {}",
                        v[k]
                    );
                }
            }
        }
    }

    #[test]
    fn motions_and_scripts_interpolate_and_hold_at_the_ends() {
        let s = example();
        let tree = &s.obstacles[1].motion;
        assert_eq!(tree.position(0.0), [0.5, -0.5, 0.0]);
        assert_eq!(tree.position(4.0), [0.5, 0.0, 0.0]);
        assert_eq!(tree.position(9.0), [0.5, 0.5, 0.0]);
        let script = s.script.as_ref().expect("script");
        assert!((script.q(1.0)[0] - 0.25).abs() < 1e-12);
        assert_eq!(script.q(5.0)[0], 0.5);
        let w = Motion::Waypoints {
            points: vec![
                TimedPoint {
                    t_s: 1.0,
                    p: [0.0; 3],
                },
                TimedPoint {
                    t_s: 3.0,
                    p: [2.0, 0.0, 0.0],
                },
            ],
        };
        assert_eq!(w.position(0.0), [0.0; 3]);
        assert_eq!(w.position(2.0), [1.0, 0.0, 0.0]);
    }

    #[test]
    fn bad_scenarios_name_the_field() {
        for (edit, field) in [
            (("duration_s = 12.0", "duration_s = -1.0"), "duration_s"),
            (("radius_m = 0.15", "radius_m = 0.0"), "task.radius_m"),
            (("id = \"ball\"", "id = \"tree\""), "obstacles[1].id"),
            (
                ("radius_m = 0.05 }", "radius_m = -0.05 }"),
                "obstacles[0].shape",
            ),
            (
                ("t0_s = 2.0, t1_s = 6.0", "t0_s = 6.0, t1_s = 2.0"),
                "obstacles[1].motion",
            ),
            (
                ("{ t_s = 2.0, q = [0.5,", "{ t_s = 2.0, q = [0.5, 1.0,"),
                "script.waypoints[1].q",
            ),
            (
                ("metrics_from_s = 1.0", "metrics_from_s = 20.0"),
                "metrics_from_s",
            ),
        ] {
            let text = EXAMPLE.replacen(edit.0, edit.1, 1);
            match Scenario::from_toml_str(&text, Path::new("bad.toml")) {
                Err(ScenarioError::Invalid { field: f, .. }) => assert_eq!(f, field, "{edit:?}"),
                other => panic!("{edit:?}: expected Invalid({field}), got {other:?}"),
            }
        }
        let typo = EXAMPLE.replacen("omega_rad_s = 1.0", "omega = 1.0", 1);
        assert!(matches!(
            Scenario::from_toml_str(&typo, Path::new("typo.toml")),
            Err(ScenarioError::Parse { .. })
        ));
    }
}

#[cfg(test)]
mod shipped {
    use super::*;

    #[test]
    fn every_shipped_scenario_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        let mut loaded = 0;
        for entry in std::fs::read_dir(&dir).expect("config/scenarios") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(
                    s.script.is_some(),
                    "{}: the script strategy needs [script]",
                    path.display()
                );
                loaded += 1;
            }
        }
        assert!(loaded >= 3, "found {loaded} scenarios");
    }

    #[test]
    fn every_example_in_the_readme_parses() {
        // Each `shape = ...`, `motion = ...` line and each [task] block of the format
        // document must be accepted by the parser.
        let readme = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/README.md"),
        )
        .expect("README");
        let head = "name = \"x\"\nduration_s = 12.0\nstart = [0.0]\nsafety_distance_m = 0.05\n";
        let mut checked = 0;
        for block in readme.split("```toml").skip(1) {
            let block = block.split("```").next().unwrap_or("");
            if block.contains("[task]") {
                let text = format!("{head}{block}");
                Scenario::from_toml_str(&text, Path::new("README.md"))
                    .unwrap_or_else(|e| panic!("{e}\n{block}"));
                checked += 1;
            }
            let mut lines = block.lines().peekable();
            while let Some(line) = lines.next() {
                let (is_shape, is_motion) =
                    (line.starts_with("shape = "), line.starts_with("motion = "));
                if !(is_shape || is_motion) {
                    continue;
                }
                let mut item = line.to_owned();
                // A compound spans several lines until its closing "] }".
                while item.matches('[').count() > item.matches(']').count() {
                    item.push('\n');
                    item.push_str(lines.next().unwrap_or(""));
                }
                let (shape, motion) = if is_shape {
                    (
                        item.as_str(),
                        "motion = { kind = \"static\", position = [0.6, 0.0, 0.5] }",
                    )
                } else {
                    (
                        "shape = { kind = \"sphere\", radius_m = 0.05 }",
                        item.as_str(),
                    )
                };
                let text = format!(
                    "{head}[task]\nkind = \"hold\"\np = [0.4, 0.0, 0.5]\n[[obstacles]]\nid = \"o\"\n{shape}\n{motion}\n"
                );
                Scenario::from_toml_str(&text, Path::new("README.md"))
                    .unwrap_or_else(|e| panic!("{e}\n{item}"));
                checked += 1;
            }
        }
        assert_eq!(
            checked, 12,
            "3 tasks, 5 shapes and 4 motions are documented"
        );
    }
}
