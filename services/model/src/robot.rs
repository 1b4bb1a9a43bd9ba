//! A serial kinematic chain built from a URDF: links, joints, inertials, capsules, limits.
//!
//! The chain is stored in order from the root link: `links[0]` is the root and
//! `joints[i]` connects `links[i]` (parent) to `links[i + 1]` (child). Fixed joints stay
//! in the chain (they have a frame but no degree of freedom); `dof_joints` lists the
//! movable ones in order, which is the order of every joint vector `q`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::error::ModelError;

/// What a joint does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid: child frame fixed in the parent frame.
    Fixed,
    /// Rotation about `axis` (URDF `revolute`, or `continuous` with infinite limits).
    Revolute,
    /// Translation along `axis`.
    Prismatic,
}

/// Limits of a movable joint. Units: rad (m for prismatic), per second powers, N m (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lowest position.
    pub lower: f64,
    /// Highest position.
    pub upper: f64,
    /// Largest speed magnitude.
    pub velocity: f64,
    /// Largest torque (force) magnitude.
    pub effort: f64,
    /// Largest acceleration magnitude (from the limits sidecar; infinite when not given).
    pub acceleration: f64,
    /// Largest jerk magnitude (from the limits sidecar; infinite when not given).
    pub jerk: f64,
}

impl JointLimits {
    /// `value` moved inside `[lower, upper]`.
    pub fn clamp(&self, value: f64) -> f64 {
        value.clamp(self.lower, self.upper)
    }

    /// Whether `value` lies inside `[lower, upper]`.
    pub fn contains(&self, value: f64) -> bool {
        (self.lower..=self.upper).contains(&value)
    }
}

/// Viscous damping and Coulomb friction of a joint (URDF `<dynamics>`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointDynamics {
    /// Viscous damping, N m s / rad.
    pub damping: f64,
    /// Coulomb friction, N m.
    pub friction: f64,
}

/// One joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Fixed, revolute or prismatic.
    pub kind: JointKind,
    /// Rotation of the joint frame in the parent link frame (URDF `origin rpy`).
    pub origin_rotation: Matrix3<f64>,
    /// Position of the joint frame in the parent link frame (URDF `origin xyz`).
    pub origin_translation: Vector3<f64>,
    /// Unit axis in the joint (= child link) frame.
    pub axis: Vector3<f64>,
    /// Limits (movable joints only).
    pub limits: Option<JointLimits>,
    /// Damping and friction.
    pub dynamics: JointDynamics,
}

/// Mass properties of a link, in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, expressed in link-frame axes, kg m^2.
    pub inertia: Matrix3<f64>,
}

/// One link of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// Mass properties; `None` for a massless link (no `<inertial>`: zero mass and a zero
    /// tensor; a zero mass with a tensor is refused when the URDF loads).
    pub inertial: Option<Inertial>,
}

/// A collision capsule: the points within `radius` of the segment `a`–`b`, in the frame of
/// link `link_index`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// Index of the link in [`Robot::links`].
    pub link_index: usize,
    /// Segment start in the link frame, m.
    pub a: Vector3<f64>,
    /// Segment end in the link frame, m.
    pub b: Vector3<f64>,
    /// Radius, m.
    pub radius: f64,
}

/// A serial robot: the chain, its collision capsules and its limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub(crate) name: String,
    pub(crate) links: Vec<Link>,
    pub(crate) joints: Vec<Joint>,
    pub(crate) dof_joints: Vec<usize>,
    pub(crate) capsules: Vec<Capsule>,
    pub(crate) end_effector: usize,
}

/// The limits sidecar (`<name>.limits.toml` beside the URDF).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    #[serde(default)]
    joints: BTreeMap<String, SidecarLimits>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarLimits {
    max_acceleration: Option<f64>,
    max_jerk: Option<f64>,
}

/// Which chain to take out of the URDF tree and where its end effector is.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ChainSpec {
    /// The last link of the chain; `None` requires the tree to be one unbranched chain.
    pub tip: Option<String>,
    /// The end-effector link ("flange"); `None` means the tip.
    pub end_effector: Option<String>,
    /// Repair an inertial whose principal moments break the triangle inequality (the two
    /// smaller ones raised to the least values a rigid body can have, axes, mass and
    /// centre of mass kept: [`crate::inertia::repair`]) instead of refusing the file.
    /// Default `false`: such a link is a [`ModelError::ImplausibleInertia`].
    pub repair_inertia: bool,
}

impl Robot {
    /// Loads a URDF file, and beside it the limits sidecar `<stem>.limits.toml` if present.
    pub fn from_urdf_file(path: &Path, spec: &ChainSpec) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut robot = Self::from_urdf_str(&text, spec)?;
        let sidecar = sidecar_path(path);
        if sidecar.exists() {
            robot.load_limits_file(&sidecar)?;
        }
        Ok(robot)
    }

    /// Builds the robot from URDF text (no sidecar: acceleration and jerk unlimited
    /// unless the URDF's `<limit>` carries the non-standard `acceleration`/`jerk`).
    pub fn from_urdf_str(urdf: &str, spec: &ChainSpec) -> Result<Self, ModelError> {
        // urdf-rs reports unknown joint types and malformed XML as parse errors; the
        // names its XML printer would panic on are refused first.
        crate::xml_names::check(urdf)?;
        let parsed =
            urdf_rs::read_from_string(urdf).map_err(|e| ModelError::Parse(e.to_string()))?;
        crate::urdf::build(&parsed, spec)
    }

    /// Reads acceleration and jerk limits from a sidecar TOML file.
    pub fn load_limits_file(&mut self, path: &Path) -> Result<(), ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_owned(),
            source,
        })?;
        self.apply_limits_toml(&text)
            .map_err(|detail| ModelError::Limits {
                path: path.to_owned(),
                detail,
            })
    }

    pub(crate) fn apply_limits_toml(&mut self, text: &str) -> Result<(), String> {
        let file: LimitsFile = toml::from_str(text).map_err(|e| e.to_string())?;
        for (name, extra) in file.joints {
            let joint = self
                .joints
                .iter_mut()
                .find(|j| j.name == name)
                .ok_or_else(|| format!("joint {name:?} is not in the URDF"))?;
            let limits = joint
                .limits
                .as_mut()
                .ok_or_else(|| format!("joint {name:?} is fixed and takes no limits"))?;
            for (field, value, slot) in [
                (
                    "max_acceleration",
                    extra.max_acceleration,
                    &mut limits.acceleration,
                ),
                ("max_jerk", extra.max_jerk, &mut limits.jerk),
            ] {
                if let Some(v) = value {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(format!(
                            "joints.{name}.{field} = {v} must be finite and > 0"
                        ));
                    }
                    *slot = v;
                }
            }
        }
        Ok(())
    }

    /// The robot's URDF name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Links in chain order, root first.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Joints in chain order: `joints()[i]` connects `links()[i]` to `links()[i + 1]`.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of movable joints (the length of every joint vector).
    pub fn dof(&self) -> usize {
        self.dof_joints.len()
    }

    /// Indices into [`Self::joints`] of the movable joints, in joint-vector order.
    pub fn dof_joints(&self) -> &[usize] {
        &self.dof_joints
    }

    /// The movable joints, in joint-vector order.
    pub fn movable_joints(&self) -> impl ExactSizeIterator<Item = &Joint> + '_ {
        self.dof_joints.iter().map(|&j| &self.joints[j])
    }

    /// Limits of the movable joints, in joint-vector order.
    pub fn limits(&self) -> Vec<JointLimits> {
        self.movable_joints()
            .map(|j| j.limits.unwrap_or(UNLIMITED))
            .collect()
    }

    /// Collision capsules, in link order (the `capsule_index` of the wire messages).
    pub fn capsules(&self) -> &[Capsule] {
        &self.capsules
    }

    /// Index of the end-effector link in [`Self::links`].
    pub fn end_effector(&self) -> usize {
        self.end_effector
    }

    /// Index of the link named `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// `q` with every entry moved inside its joint's position limits.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for (value, joint) in q.iter_mut().zip(self.movable_joints()) {
            if let Some(limits) = &joint.limits {
                *value = limits.clamp(*value);
            }
        }
    }
}

const UNLIMITED: JointLimits = JointLimits {
    lower: f64::NEG_INFINITY,
    upper: f64::INFINITY,
    velocity: f64::INFINITY,
    effort: f64::INFINITY,
    acceleration: f64::INFINITY,
    jerk: f64::INFINITY,
};

/// `panda.urdf` -> `panda.limits.toml` in the same folder.
pub fn sidecar_path(urdf: &Path) -> PathBuf {
    let stem = urdf
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    urdf.with_file_name(format!("{stem}.limits.toml"))
}
