//! Scenario files (`config/scenarios/*.toml`): a task for the flange, obstacles with
//! their shapes and motions, and the run's duration, start and safety distance. The
//! format and every key's meaning are documented in `config/scenarios/README.md`.
//!
//! Pure: parsing, validation, and the task target and obstacle positions as functions of
//! time (`t` in seconds from the start of the run).
//!
//! One file per part of a scenario: `task` (the flange's target), `shape` and `motion`
//! (an obstacle's), `script` (the script strategy's joint waypoints); the scenario, its
//! errors, the timed points and the value checks they share are here.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod motion;
mod script;
mod shape;
mod task;

pub use motion::Motion;
pub use script::{Script, TimedJoints};
pub use shape::{CompoundKind, CompoundSpec, MAX_SHAPE_SIZE_M, PartSpec, PrimitiveSpec, ShapeSpec};
pub use task::Task;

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

/// A failed check: the dotted field and what is wrong with it.
type Failure = (String, String);

/// `v` finite in every component.
fn finite3(field: String, v: &[f64; 3]) -> Result<(), Failure> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err((field, format!("{v:?} must be finite")))
    }
}

/// `v` finite and > 0.
fn positive(field: String, v: f64) -> Result<(), Failure> {
    crate::positive(v).map_err(|message| (field, message))
}

/// At least one time, each finite, >= 0 and after the one before.
fn increasing_times(field: String, times: impl Iterator<Item = f64>) -> Result<(), Failure> {
    let mut last = f64::NEG_INFINITY;
    let mut count = 0;
    for t in times {
        if !(t.is_finite() && t >= 0.0 && t > last) {
            return Err((
                field,
                "times must be finite, >= 0 and strictly increasing".into(),
            ));
        }
        last = t;
        count += 1;
    }
    if count == 0 {
        return Err((field, "needs at least one point".into()));
    }
    Ok(())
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
        self.check()
            .map_err(|(field, message)| ScenarioError::Invalid {
                path: path.to_owned(),
                field,
                message,
            })
    }

    fn check(&self) -> Result<(), Failure> {
        if self.name.is_empty() {
            return Err(("name".into(), "must not be empty".into()));
        }
        positive("duration_s".into(), self.duration_s)?;
        if self.duration_s > 3600.0 {
            return Err(("duration_s".into(), "at most 3600 s".into()));
        }
        if self.start.is_empty() || self.start.iter().any(|v| !v.is_finite()) {
            return Err((
                "start".into(),
                "must be a non-empty list of finite angles".into(),
            ));
        }
        if !(self.safety_distance_m.is_finite() && self.safety_distance_m >= 0.0) {
            return Err(("safety_distance_m".into(), "must be finite and >= 0".into()));
        }
        if !(self.metrics_from_s.is_finite()
            && self.metrics_from_s >= 0.0
            && self.metrics_from_s < self.duration_s)
        {
            return Err(("metrics_from_s".into(), "must be in [0, duration_s)".into()));
        }
        self.task.check("task")?;
        let mut ids = std::collections::BTreeSet::new();
        for (i, o) in self.obstacles.iter().enumerate() {
            let field = |name: &str| format!("obstacles[{i}].{name}");
            if !crate::is_key_segment(&o.id) {
                return Err((field("id"), format!("{:?} is not a key segment", o.id)));
            }
            if !ids.insert(o.id.as_str()) {
                return Err((field("id"), format!("{:?} is used twice", o.id)));
            }
            shape::check(&o.shape, field)?;
            motion::check(&o.motion, field)?;
        }
        if let Some(script) = &self.script {
            script::check(script, self.start.len())?;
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
