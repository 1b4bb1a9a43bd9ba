//! zenarm's configuration: one TOML file (`config/zenarm.toml`) with a section per
//! concern, read into typed structs.
//!
//! Every struct has a `Default` equal to the shipped file (a test checks it), takes
//! `#[serde(default)]` so a user's file need only hold what it changes, and rejects
//! unknown fields so a typo is an error rather than a silently ignored setting.
//! [`Config::validate`] checks ranges and names the offending field and file.
//! [`fast_obstacle::MarginRule`] is the rule the MPC's and the reactive QP's
//! `fast_obstacle_*` settings configure, here so that both use the one piece of code.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub mod fast_obstacle;
pub mod optimizer;
pub mod reactive;
pub mod scenario;

pub use optimizer::OptimizerConfig;
pub use reactive::{QpConfig, ReactiveConfig, ReactiveStrategy, SeedConfig};

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown field, or a value of the wrong type.
    #[error("config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the key and line).
        message: String,
    },
    /// A value is out of range.
    #[error("config {path}: {field}: {message}")]
    Invalid {
        /// The file (`<defaults>` for built-in values).
        path: PathBuf,
        /// Dotted path of the field, e.g. `ik.damping`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Which robot, and its name on the network.
    pub robot: RobotConfig,
    /// Position IK used by `zenarm kin ik`.
    pub ik: IkConfig,
    /// The sim node.
    pub sim: SimConfig,
    /// The reactive controller node.
    pub reactive: ReactiveConfig,
    /// The optimizer node.
    pub optimizer: OptimizerConfig,
    /// Where the file was loaded from (not a TOML key); relative paths inside it are
    /// resolved against its folder.
    #[serde(skip)]
    pub source: Option<PathBuf>,
}

/// `[robot]`: the robot model and its name in key expressions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Robot name: the `<robot>` segment of every key (`zenarm/<robot>/...`), so several
    /// robots can share one Zenoh network. Default `"panda"`.
    pub name: String,
    /// URDF file; relative paths are resolved against the config file's folder. Unset:
    /// the built-in Panda (`assets/panda/panda.urdf`, compiled into the binaries).
    /// A `<stem>.limits.toml` beside the URDF is loaded when present.
    pub urdf: Option<PathBuf>,
    /// Last link of the chain, for URDFs that branch (e.g. an arm with a gripper). Unset:
    /// the URDF must be one unbranched chain.
    pub tip: Option<String>,
    /// End-effector ("flange") link. Unset: the chain's last link (`panda_link8`).
    pub end_effector: Option<String>,
    /// Home configuration, rad: the default start of the sim and of IK. Default: the
    /// Panda's ready pose `(0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4)`.
    pub home: Vec<f64>,
    /// Repair a URDF inertial whose principal moments break the triangle inequality
    /// (no rigid body has one; MuJoCo refuses such a file) by raising the two smaller
    /// moments to the least values that satisfy it, axes, mass and centre of mass kept.
    /// Default `false`: the model loader refuses the file and names the link.
    pub repair_inertia: bool,
    /// The robots one `zenarm up` runs (each with its own keys under `zenarm/<name>/`,
    /// its own liveliness and schedule, all on one shared Zenoh session); empty, the
    /// default: the one robot `name`. `zenarm up --robots` overrides it.
    pub fleet: Vec<String>,
}

impl Default for RobotConfig {
    fn default() -> Self {
        use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
        Self {
            name: "panda".to_owned(),
            urdf: None,
            tip: None,
            end_effector: None,
            home: vec![
                0.0,
                -FRAC_PI_4,
                0.0,
                -3.0 * FRAC_PI_4,
                0.0,
                FRAC_PI_2,
                FRAC_PI_4,
            ],
            repair_inertia: false,
            fleet: Vec::new(),
        }
    }
}

/// `[ik]`: damped least squares position IK.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkConfig {
    /// Converged when the flange is this close to the target, m. Default 1e-6.
    pub tolerance_m: f64,
    /// Iteration cap. Default 500.
    pub max_iterations: u32,
    /// Damping lambda of the least squares step, m. Default 0.05.
    pub damping: f64,
    /// Largest joint change per iteration, rad. Default 0.2.
    pub max_step_rad: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            tolerance_m: 1e-6,
            max_iterations: 500,
            damping: 0.05,
            max_step_rad: 0.2,
        }
    }
}

/// How the sim advances time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimeMode {
    /// Tick at `rate_hz` against the wall clock, with absolute deadlines.
    #[default]
    Realtime,
    /// Tick N+1 once every lockstep participant answered tick N (or on timeout).
    Lockstep,
}

/// `[sim]`: the physics world and the sim node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Tick rate, Hz; the physics time step is `1 / rate_hz`. Default 240.
    pub rate_hz: f64,
    /// `"realtime"` (default) or `"lockstep"`.
    pub mode: TimeMode,
    /// Gravity, m/s^2, world frame. Default `[0, 0, -9.81]`.
    pub gravity_m_s2: [f64; 3],
    /// Start configuration, rad; empty: `robot.home`. Clamped into the joint limits.
    pub start: Vec<f64>,
    /// Viscous joint damping applied by the physics to every joint, N m s/rad. Default
    /// 0.1, the study's PyBullet setting (Franka's description says 0.003).
    pub joint_damping: f64,
    /// The joint drives (PD towards the target).
    pub drive: DriveConfig,
    /// rapier's solver iterations (substeps of the time step) in a tick where a
    /// constraint may act: a joint within a tick's travel of its limit, or the arm in
    /// contact reach of an obstacle. Default 4, rapier's own default. 1 to 64.
    pub solver_iterations: usize,
    /// rapier's solver iterations in every other tick (free motion, where the only
    /// constraints are the joint limits no joint can reach this tick). Each iteration
    /// recomputes the multibody's mass matrix, most of the tick's cost. Default 1; equal
    /// to `solver_iterations`: every tick alike. 1 to `solver_iterations`
    /// (BENCHMARKS.md, "Issue 17": the tick's profile).
    pub free_motion_solver_iterations: usize,
    /// Command source followed at start (`cmd/<source>`). Default `"reactive"`.
    pub default_source: String,
    /// Hold the arm when the active source has been silent this long, s of sim time.
    /// Default 0.05.
    pub watchdog_s: f64,
    /// A joint target answering a tick more than this many ticks behind (or ahead of)
    /// the sim's is refused as stale: a command delayed in the network, or replayed from
    /// a recording. Default 48 (0.2 s at 240 Hz).
    pub stale_command_ticks: u64,
    /// Most obstacle parts (a primitive is one part, a compound as many as it has) the
    /// world holds in all; an update that would exceed it is refused, so the per-tick
    /// distance work stays inside the tick's period. Default 256 (BENCHMARKS.md, "Issue
    /// 16": the tick with 256 parts next to the arm).
    pub max_obstacle_parts: usize,
    /// How long the stepping thread spins instead of sleeping, microseconds (0: never;
    /// below one period). Realtime: it sleeps until this long before each tick's deadline,
    /// then spins (handling inbound messages without blocking) to the deadline, so the
    /// tick starts on time instead of when the scheduler wakes the thread. Lockstep: it
    /// spins this long for the next answer before it blocks, so an answer that comes
    /// within it costs no wake-up. Costs up to this much CPU per tick. Default 200
    /// (BENCHMARKS.md, "Issue 17": the wake-up latency and the CPU against it).
    pub spin_us: f64,
    /// Realtime mode: run the stepping thread under the SCHED_FIFO policy at this
    /// priority (1 to 99; 0, the default: the normal policy), so that no other thread of
    /// the machine's normal ones delays a tick. Needs the privilege (root, CAP_SYS_NICE or
    /// an `rtprio` limit); without it the node warns and runs at normal priority.
    pub realtime_priority: u8,
    /// Realtime mode, several robots in one process (`robot.fleet`, `zenarm up
    /// --robots`): their sims tick on one stepping thread, one wake-up per period for
    /// all, one after the other (each still its own node: keys, liveliness, inbox,
    /// status; a sim that fails ends alone). False: a stepping thread per robot. Default
    /// true (BENCHMARKS.md, "Issue 17": the fleet with one stepping thread and with one
    /// per robot).
    pub shared_thread: bool,
    /// Start paused: the sim publishes tick 0 and serves what comes in (obstacle
    /// updates without a tick are applied, snapshots and control requests answered) but
    /// steps no tick until a `Resume` or `Step` control request (`zenarm sim resume`,
    /// `zenarm sim step`). A realtime scenario run starts its sim so, to put its obstacles
    /// in the world before tick 1. `zenarm up --start-paused` sets it. Default false.
    pub start_paused: bool,
    /// Lockstep mode settings.
    pub lockstep: LockstepConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            rate_hz: 240.0,
            mode: TimeMode::Realtime,
            gravity_m_s2: [0.0, 0.0, -9.81],
            start: Vec::new(),
            joint_damping: 0.1,
            drive: DriveConfig::default(),
            solver_iterations: 4,
            free_motion_solver_iterations: 1,
            default_source: "reactive".to_owned(),
            watchdog_s: 0.05,
            stale_command_ticks: 48,
            max_obstacle_parts: 256,
            spin_us: 200.0,
            realtime_priority: 0,
            shared_thread: true,
            start_paused: false,
            lockstep: LockstepConfig::default(),
        }
    }
}

/// `[sim.drive]`: the joint drives, a PD law towards the commanded position (and
/// velocity), scaled by the joint-space mass matrix so every joint and pose responds
/// alike, plus gravity compensation, each joint's torque capped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Natural frequency of the closed loop, rad/s. Default 15 (a 0.3 rad step peaks at
    /// about 1.7 rad/s and settles in about 0.4 s).
    pub natural_frequency_rad_s: f64,
    /// Damping ratio of the closed loop. Default 1 (critically damped).
    pub damping_ratio: f64,
    /// Add the torques that balance gravity. Default true.
    pub gravity_compensation: bool,
    /// Torque cap per joint, N m; empty: the URDF effort limits (87/12 N m on the Panda).
    pub max_torque: Vec<f64>,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            natural_frequency_rad_s: 15.0,
            damping_ratio: 1.0,
            gravity_compensation: true,
            max_torque: Vec::new(),
        }
    }
}

/// `[sim.lockstep]`: who the sim waits for before stepping the next tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LockstepConfig {
    /// Wait for the active source's JointTarget answering each tick. Default true.
    pub wait_for_active_source: bool,
    /// Obstacle ids whose update tagged for tick N+1 must arrive before tick N+1 is
    /// stepped (a scenario driver's obstacles). Default none.
    pub obstacles: Vec<String>,
    /// Node names whose `NodeStatus` for tick N (on `status/<node>`) must arrive before
    /// tick N+1 is stepped: a node that works on every tick without commanding the arm
    /// (the hybrid planner, so that its re-plans happen at the same ticks in every run).
    /// Default none.
    pub participants: Vec<String>,
    /// Give up waiting after this long, s of wall time; the sim then holds the last
    /// target and counts a miss. Default 1.
    pub timeout_s: f64,
}

impl Default for LockstepConfig {
    fn default() -> Self {
        Self {
            wait_for_active_source: true,
            obstacles: Vec::new(),
            participants: Vec::new(),
            timeout_s: 1.0,
        }
    }
}

const DEFAULTS: &str = "<defaults>";

/// Most robots in `robot.fleet`.
pub const MAX_FLEET: usize = 256;

pub(crate) fn is_key_segment(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
}

impl Config {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates TOML text that came from `path` (used in messages and to
    /// resolve relative paths).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        config.source = Some(path.to_owned());
        config.validate()?;
        Ok(config)
    }

    /// `path`, or the built-in defaults when `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(path) => Self::load(path),
            None => Ok(Self::default()),
        }
    }

    /// Checks every value's range; the error names the field and the file.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid = |field: &str, message: String| ConfigError::Invalid {
            path: self
                .source
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULTS)),
            field: field.to_owned(),
            message,
        };
        let name = &self.robot.name;
        if !is_key_segment(name) {
            return Err(invalid(
                "robot.name",
                format!(
                    "{name:?} must be 1 to 64 characters of [A-Za-z0-9_.-] (it is a key segment)"
                ),
            ));
        }
        for (i, robot) in self.robot.fleet.iter().enumerate() {
            if !is_key_segment(robot) {
                return Err(invalid(
                    "robot.fleet",
                    format!(
                        "{robot:?} must be 1 to 64 characters of [A-Za-z0-9_.-] (it is a key segment)"
                    ),
                ));
            }
            if self.robot.fleet[..i].contains(robot) {
                return Err(invalid("robot.fleet", format!("{robot:?} is named twice")));
            }
        }
        if self.robot.fleet.len() > MAX_FLEET {
            return Err(invalid(
                "robot.fleet",
                format!("{} robots; at most {MAX_FLEET}", self.robot.fleet.len()),
            ));
        }
        if self.robot.home.is_empty() || self.robot.home.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                "robot.home",
                "must be a non-empty list of finite angles".into(),
            ));
        }
        let ik = &self.ik;
        positive(ik.tolerance_m).map_err(|m| invalid("ik.tolerance_m", m))?;
        positive(ik.damping).map_err(|m| invalid("ik.damping", m))?;
        positive(ik.max_step_rad).map_err(|m| invalid("ik.max_step_rad", m))?;
        if ik.max_iterations == 0 {
            return Err(invalid("ik.max_iterations", "must be > 0".into()));
        }
        let sim = &self.sim;
        for (field, value) in [
            ("sim.rate_hz", sim.rate_hz),
            ("sim.watchdog_s", sim.watchdog_s),
            (
                "sim.drive.natural_frequency_rad_s",
                sim.drive.natural_frequency_rad_s,
            ),
            ("sim.drive.damping_ratio", sim.drive.damping_ratio),
            ("sim.lockstep.timeout_s", sim.lockstep.timeout_s),
        ] {
            positive(value).map_err(|m| invalid(field, m))?;
        }
        if sim.rate_hz > 10_000.0 {
            return Err(invalid(
                "sim.rate_hz",
                format!("{} is above 10 kHz", sim.rate_hz),
            ));
        }
        non_negative(sim.spin_us).map_err(|m| invalid("sim.spin_us", m))?;
        if sim.spin_us * 1e-6 >= 1.0 / sim.rate_hz {
            return Err(invalid(
                "sim.spin_us",
                format!(
                    "{} us is not below one period ({:.0} us at {} Hz)",
                    sim.spin_us,
                    1e6 / sim.rate_hz,
                    sim.rate_hz
                ),
            ));
        }
        if sim.realtime_priority > 99 {
            return Err(invalid(
                "sim.realtime_priority",
                format!(
                    "{} is above 99 (SCHED_FIFO priorities are 1 to 99; 0: normal)",
                    sim.realtime_priority
                ),
            ));
        }
        if !(1..=64).contains(&sim.solver_iterations) {
            return Err(invalid(
                "sim.solver_iterations",
                format!("{} is not in 1 to 64", sim.solver_iterations),
            ));
        }
        if !(1..=sim.solver_iterations).contains(&sim.free_motion_solver_iterations) {
            return Err(invalid(
                "sim.free_motion_solver_iterations",
                format!(
                    "{} is not in 1 to sim.solver_iterations ({})",
                    sim.free_motion_solver_iterations, sim.solver_iterations
                ),
            ));
        }
        if sim.max_obstacle_parts == 0 {
            return Err(invalid("sim.max_obstacle_parts", "must be > 0".into()));
        }
        if sim.stale_command_ticks == 0 {
            return Err(invalid("sim.stale_command_ticks", "must be > 0".into()));
        }
        non_negative(sim.joint_damping).map_err(|m| invalid("sim.joint_damping", m))?;
        if sim.gravity_m_s2.iter().any(|g| !g.is_finite()) {
            return Err(invalid("sim.gravity_m_s2", "must be finite".into()));
        }
        if sim.start.iter().any(|v| !v.is_finite()) {
            return Err(invalid("sim.start", "must hold finite angles".into()));
        }
        if sim
            .drive
            .max_torque
            .iter()
            .any(|t| !(t.is_finite() && *t >= 0.0))
        {
            return Err(invalid(
                "sim.drive.max_torque",
                "must hold finite torques >= 0".into(),
            ));
        }
        if !is_key_segment(&sim.default_source) {
            return Err(invalid(
                "sim.default_source",
                format!("{:?} is not a key segment", sim.default_source),
            ));
        }
        if let Some(bad) = sim.lockstep.obstacles.iter().find(|id| !is_key_segment(id)) {
            return Err(invalid(
                "sim.lockstep.obstacles",
                format!("{bad:?} is not a key segment"),
            ));
        }
        if let Some(bad) = sim
            .lockstep
            .participants
            .iter()
            .find(|id| !is_key_segment(id))
        {
            return Err(invalid(
                "sim.lockstep.participants",
                format!("{bad:?} is not a key segment"),
            ));
        }
        self.reactive
            .check()
            .map_err(|(field, message)| invalid(&field, message))?;
        self.optimizer
            .check()
            .map_err(|(field, message)| invalid(&field, message))?;
        // The two halves of a hybrid in one config must find each other: the reactive
        // node follows the liveliness of the planner it names.
        if self.reactive.strategy == ReactiveStrategy::Hybrid
            && self.optimizer.hybrid_task.is_some()
            && self.reactive.hybrid.planner != self.optimizer.source
        {
            return Err(invalid(
                "reactive.hybrid.planner",
                format!(
                    "{:?} is not the optimizer's source {:?}: the hybrid's reactive node would \
                     never see its planner (set optimizer.source = {:?})",
                    self.reactive.hybrid.planner,
                    self.optimizer.source,
                    self.reactive.hybrid.planner
                ),
            ));
        }
        Ok(())
    }

    /// A path from the file, resolved against the file's folder when relative.
    pub fn resolve_path(&self, path: &Path) -> PathBuf {
        match self.source.as_deref().and_then(Path::parent) {
            Some(dir) if path.is_relative() => dir.join(path),
            _ => path.to_owned(),
        }
    }
}

/// `value` finite and > 0; else the message every config and scenario check gives.
fn positive(value: f64) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!("{value} must be finite and > 0"))
    }
}

/// `value` finite and >= 0; else the message every config check gives.
fn non_negative(value: f64) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!("{value} must be finite and >= 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/zenarm.toml")
    }

    #[test]
    fn the_shipped_file_is_exactly_the_defaults() {
        let loaded = Config::load(&shipped_path()).expect("config/zenarm.toml loads");
        let defaults = Config {
            source: loaded.source.clone(),
            ..Config::default()
        };
        assert_eq!(loaded, defaults, "config/zenarm.toml and Default disagree");
    }

    #[test]
    fn a_hybrid_config_names_its_own_planner() {
        let hybrid = "[reactive]\nstrategy = \"hybrid\"\n[optimizer]\nhybrid_task = { kind = \"circle\", center = [0.5, 0.0, 0.5], radius_m = 0.1, omega_rad_s = 1.0, normal = [0.0, 0.0, 1.0], phase_rad = 0.0 }\n";
        let err = Config::from_toml_str(hybrid, Path::new("h.toml"))
            .expect_err("the optimizer's default source is not the reactive's planner");
        assert!(err.to_string().contains("reactive.hybrid.planner"), "{err}");
        let named = format!("{hybrid}source = \"hybrid-planner\"\n");
        assert!(Config::from_toml_str(&named, Path::new("h.toml")).is_ok());
    }

    #[test]
    fn an_empty_file_gives_the_defaults() {
        let c = Config::from_toml_str("", Path::new("empty.toml")).expect("empty is fine");
        assert_eq!(c.robot, RobotConfig::default());
    }

    #[test]
    fn unknown_fields_are_rejected_with_the_file_and_key() {
        let err = Config::from_toml_str("[robot]\nnmae = \"x\"\n", Path::new("my.toml"))
            .expect_err("typo rejected");
        let text = err.to_string();
        assert!(text.contains("my.toml") && text.contains("nmae"), "{text}");
        assert!(Config::from_toml_str("[bogus]\n", Path::new("my.toml")).is_err());
    }

    #[test]
    fn out_of_range_values_name_the_field() {
        for (toml, field) in [
            ("[ik]\ndamping = -1.0\n", "ik.damping"),
            ("[ik]\ntolerance_m = nan\n", "ik.tolerance_m"),
            ("[ik]\nmax_iterations = 0\n", "ik.max_iterations"),
            ("[robot]\nname = \"a/b\"\n", "robot.name"),
            ("[robot]\nhome = []\n", "robot.home"),
            ("[sim]\nrate_hz = 0.0\n", "sim.rate_hz"),
            ("[sim]\njoint_damping = -0.1\n", "sim.joint_damping"),
            ("[sim]\nsolver_iterations = 0\n", "sim.solver_iterations"),
            ("[sim]\nsolver_iterations = 65\n", "sim.solver_iterations"),
            (
                "[sim]\nfree_motion_solver_iterations = 0\n",
                "sim.free_motion_solver_iterations",
            ),
            (
                "[sim]\nsolver_iterations = 2\nfree_motion_solver_iterations = 3\n",
                "sim.free_motion_solver_iterations",
            ),
            (
                "[sim.drive]\nmax_torque = [1.0, -2.0]\n",
                "sim.drive.max_torque",
            ),
            ("[sim]\ndefault_source = \"a b\"\n", "sim.default_source"),
            (
                "[sim.lockstep]\ntimeout_s = 0.0\n",
                "sim.lockstep.timeout_s",
            ),
            ("[reactive]\nsource = \"\"\n", "reactive.source"),
            (
                "[optimizer]\nmpc_replan_ticks = 0\n",
                "optimizer.mpc_replan_ticks",
            ),
            (
                "[optimizer]\nmpc_task = { kind = \"hold\", p = [0.0, nan, 0.0] }\n",
                "optimizer.mpc_task.p",
            ),
            ("[reactive.seed]\nbeta = 1.0\n", "reactive.seed.beta"),
            (
                "[reactive.qp]\ninfluence_band_m = 0.0\n",
                "reactive.qp.influence_band_m",
            ),
            (
                "[reactive.qp]\nacceleration_scale = 0.0\n",
                "reactive.qp.acceleration_scale",
            ),
            (
                "[reactive]\ntask = { kind = \"hold\", p = [0.0, nan, 0.0] }\n",
                "reactive.task.p",
            ),
        ] {
            match Config::from_toml_str(toml, Path::new("bad.toml")) {
                Err(ConfigError::Invalid { field: f, path, .. }) => {
                    assert_eq!(f, field);
                    assert_eq!(path, Path::new("bad.toml"));
                }
                other => panic!("{toml:?}: expected Invalid({field}), got {other:?}"),
            }
        }
    }

    #[test]
    fn relative_paths_resolve_against_the_file() {
        let c = Config::from_toml_str(
            "[robot]\nurdf = \"robot.urdf\"\n",
            Path::new("/etc/zenarm/z.toml"),
        )
        .expect("ok");
        let urdf = c.robot.urdf.as_deref().expect("set");
        assert_eq!(c.resolve_path(urdf), Path::new("/etc/zenarm/robot.urdf"));
        assert_eq!(
            c.resolve_path(Path::new("/abs.urdf")),
            Path::new("/abs.urdf")
        );
    }
}
