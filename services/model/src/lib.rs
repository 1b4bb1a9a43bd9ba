//! The robot model: a serial kinematic chain loaded from any URDF through `urdf-rs`, with
//! forward kinematics of every link frame, geometric Jacobians of any point, the robot's
//! collision capsules posed in the world, and all joint limits.
//!
//! Pure code: no I/O beyond reading the files it is asked to load, no clock, no global
//! state. The Franka Emika Panda (`assets/panda/`) is built in as the default robot, and
//! is loaded through exactly the same parser as any other URDF.

use zenarm_config::{Config, IkConfig};

mod dynamics;
mod error;
pub mod inertia;
mod kinematics;
mod robot;
mod urdf;
mod xml_names;

pub use dynamics::{DriveLaw, DynamicsWorkspace};
pub use error::{IkError, KinematicsError, ModelError};
pub use kinematics::{Frame, IkOptions, IkSolution, PosedCapsule};
pub use robot::{
    Capsule, ChainSpec, Inertial, Joint, JointDynamics, JointKind, JointLimits, Link, Robot,
    sidecar_path,
};

/// The Panda URDF shipped in `assets/panda/panda.urdf`, built into the binary.
pub const PANDA_URDF: &str = include_str!("../../../assets/panda/panda.urdf");

/// The Panda limits sidecar shipped in `assets/panda/panda.limits.toml`.
pub const PANDA_LIMITS_TOML: &str = include_str!("../../../assets/panda/panda.limits.toml");

/// The Panda's "ready" pose (shared/PANDA_FACTS.md), often used as home, rad.
pub const PANDA_READY: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

impl Robot {
    /// The built-in Franka Emika Panda arm (flange `panda_link8` as end effector).
    pub fn panda() -> Self {
        match Self::builtin_panda(&ChainSpec::default()) {
            Ok(robot) => robot,
            // The asset is compiled in and covered by tests; failing here is a build defect.
            Err(e) => unreachable!("built-in Panda description is invalid: {e}"),
        }
    }

    fn builtin_panda(spec: &ChainSpec) -> Result<Self, ModelError> {
        let mut robot = Robot::from_urdf_str(PANDA_URDF, spec)?;
        robot
            .apply_limits_toml(PANDA_LIMITS_TOML)
            .map_err(|detail| ModelError::Limits {
                path: "assets/panda/panda.limits.toml (built in)".into(),
                detail,
            })?;
        Ok(robot)
    }

    /// The robot a configuration names (`[robot]`: URDF or the built-in Panda, tip and
    /// end effector), checked against the config's home pose.
    pub fn from_config(config: &Config) -> Result<Self, ModelError> {
        let robot = Self::from_config_unchecked(config)?;
        if let Err(e) = robot.check_q(&config.robot.home) {
            return Err(ModelError::ConfigMismatch {
                field: "robot.home",
                detail: format!("{e} for robot {:?}", robot.name()),
            });
        }
        Ok(robot)
    }

    /// Like [`Robot::from_config`], without checking the home pose (for tools that take
    /// their configuration from the command line).
    pub fn from_config_unchecked(config: &Config) -> Result<Self, ModelError> {
        let spec = ChainSpec {
            tip: config.robot.tip.clone(),
            end_effector: config.robot.end_effector.clone(),
            repair_inertia: config.robot.repair_inertia,
        };
        match &config.robot.urdf {
            Some(path) => Robot::from_urdf_file(&config.resolve_path(path), &spec),
            None => Self::builtin_panda(&spec),
        }
    }
}

impl From<&IkConfig> for IkOptions {
    fn from(c: &IkConfig) -> Self {
        Self {
            tolerance_m: c.tolerance_m,
            max_iterations: c.max_iterations as usize,
            damping: c.damping,
            max_step_rad: c.max_step_rad,
        }
    }
}
