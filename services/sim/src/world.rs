//! The physics world: the robot as a rapier multibody, kinematic obstacles, joint drives.
//!
//! - drives (`world/drives.rs`): the world computes the drive torques itself every tick
//!   (a PD law scaled by the joint-space mass matrix, with gravity compensation and
//!   torque caps) and applies them as joint torques;
//! - the arm (`world/arm.rs`): rapier bodies and multibody joints built from the URDF,
//!   and the joint state read back after every step;
//! - obstacles (here): kinematic bodies moved to their commanded pose at the next step,
//!   whose parts, pose and distances are [`zenarm_geometry::PosedObstacle`]'s; the
//!   distances are computed between every robot capsule and every obstacle.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector, Vector3};
use rapier3d_f64::prelude::*;
use zenarm_config::SimConfig;
use zenarm_geometry::PosedObstacle;
use zenarm_geometry::shape::to_na;
use zenarm_messages::{CapsuleDistance, Distances, ObstacleDistances, Shape};
use zenarm_model::{DynamicsWorkspace, Frame, JointLimits, PosedCapsule, Robot};

use arm::{Dof, Physics};

mod arm;
mod drives;

/// Why a world could not be built or changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// A movable joint moves a link that has no mass: the physics cannot drive it.
    #[error("link {link:?} is moved by a joint but has no mass")]
    MasslessLink {
        /// The link.
        link: String,
    },
    /// A joint vector has the wrong length or a non-finite value.
    #[error("{what}: {detail}")]
    BadJointVector {
        /// Which vector.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// A new obstacle was given no shape.
    #[error("obstacle {id:?} does not exist yet, so its first update needs a shape")]
    MissingShape {
        /// The obstacle id.
        id: String,
    },
    /// rapier refused to build the joint chain.
    #[error("cannot build the multibody at joint {joint:?}")]
    Multibody {
        /// The joint.
        joint: String,
    },
}

/// Settings of the world, taken from `[sim]` (see `config/zenarm.toml` for units).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSettings {
    /// Physics time step, s.
    pub dt: f64,
    /// Gravity, m/s^2.
    pub gravity: Vector3<f64>,
    /// Viscous joint damping, N m s/rad.
    pub joint_damping: f64,
    /// Drive natural frequency, rad/s.
    pub natural_frequency: f64,
    /// Drive damping ratio.
    pub damping_ratio: f64,
    /// Add gravity compensation to the drive torque.
    pub gravity_compensation: bool,
    /// Torque cap per joint, N m.
    pub max_torque: Vec<f64>,
    /// rapier's solver iterations in a tick where a joint limit or a contact may act.
    pub solver_iterations: usize,
    /// rapier's solver iterations in a tick of free motion.
    pub free_motion_solver_iterations: usize,
}

impl WorldSettings {
    /// Settings from the config, with torque caps defaulting to the robot's effort limits.
    pub fn from_config(sim: &SimConfig, robot: &Robot) -> Result<Self, WorldError> {
        let max_torque = if sim.drive.max_torque.is_empty() {
            robot.limits().iter().map(|l| l.effort).collect()
        } else {
            sim.drive.max_torque.clone()
        };
        if max_torque.len() != robot.dof() {
            return Err(WorldError::BadJointVector {
                what: "sim.drive.max_torque",
                detail: format!("{} values for {} joints", max_torque.len(), robot.dof()),
            });
        }
        Ok(Self {
            dt: 1.0 / sim.rate_hz,
            gravity: Vector3::from(sim.gravity_m_s2),
            joint_damping: sim.joint_damping,
            natural_frequency: sim.drive.natural_frequency_rad_s,
            damping_ratio: sim.drive.damping_ratio,
            gravity_compensation: sim.drive.gravity_compensation,
            max_torque,
            solver_iterations: sim.solver_iterations.max(1),
            free_motion_solver_iterations: sim
                .free_motion_solver_iterations
                .clamp(1, sim.solver_iterations.max(1)),
        })
    }
}

/// An obstacle in the world: as the wire gave it (kept for snapshots and resets), its
/// geometry, and its kinematic body.
#[derive(Debug, Clone)]
struct Obstacle {
    pose_wire: zenarm_messages::Pose,
    shape: Shape,
    geometry: PosedObstacle,
    body: RigidBodyHandle,
}

/// The joint acceleration, rad/s^2 (m/s^2 for a prismatic joint), assumed possible
/// within one step when judging whether a joint can reach its limit in it: above what
/// the drives command (at most 2 z w times twice the speed limit, about 160 here) and
/// what gravity gives the Panda's wrist with the drives off.
const LIMIT_REACH_ACCEL: f64 = 1000.0;

const ARM_GROUP: Group = Group::GROUP_1;
const OBSTACLE_GROUP: Group = Group::GROUP_2;

/// The simulated world: the arm, its drives, and the obstacles. Pure: no clock, no I/O;
/// [`World::step`] advances it by one fixed time step.
pub struct World {
    robot: Robot,
    settings: WorldSettings,
    physics: Physics,
    arm_bodies: Vec<RigidBodyHandle>,
    dofs: Vec<Dof>,
    root_joint: MultibodyJointHandle,
    obstacles: BTreeMap<String, Obstacle>,
    tick: u64,
    drives_enabled: bool,
    q: Vec<f64>,
    qd: Vec<f64>,
    torque: Vec<f64>,
    target_q: Vec<f64>,
    target_qd: Vec<f64>,
    frames: Vec<Frame>,
    capsules: Vec<PosedCapsule>,
    workspace: DynamicsWorkspace,
    mass: DMatrix<f64>,
    gravity_torque: DVector<f64>,
    bias_torque: DVector<f64>,
    /// The robot's joint limits (per degree of freedom), held so no tick allocates them.
    limits: Vec<JointLimits>,
    solver_iterations: usize,
    accel: DVector<f64>,
    drive_torque: DVector<f64>,
    /// Scratch for the drive torque through the implicit joint damping.
    damped_drive: drives::DampedDriveScratch,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("robot", &self.robot.name())
            .field("tick", &self.tick)
            .field("q", &self.q)
            .field("obstacles", &self.obstacles.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}

impl World {
    /// Builds the world with the arm at rest at `start` (clamped into the joint limits)
    /// and no obstacle; the drive target is the start.
    pub fn new(robot: Robot, settings: WorldSettings, start: &[f64]) -> Result<Self, WorldError> {
        let n = robot.dof();
        let mut world = World {
            physics: Physics::new(&settings),
            arm_bodies: Vec::new(),
            dofs: Vec::new(),
            root_joint: MultibodyJointHandle::invalid(),
            obstacles: BTreeMap::new(),
            tick: 0,
            drives_enabled: true,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            torque: vec![0.0; n],
            target_q: vec![0.0; n],
            target_qd: vec![0.0; n],
            frames: Vec::with_capacity(robot.links().len()),
            capsules: Vec::with_capacity(robot.capsules().len()),
            workspace: DynamicsWorkspace::new(&robot),
            mass: DMatrix::zeros(n, n),
            gravity_torque: DVector::zeros(n),
            bias_torque: DVector::zeros(n),
            limits: robot.limits(),
            solver_iterations: settings.solver_iterations,
            accel: DVector::zeros(n),
            drive_torque: DVector::zeros(n),
            damped_drive: drives::DampedDriveScratch::new(n),
            robot,
            settings,
        };
        world.reset(start)?;
        Ok(world)
    }

    /// Tick 0 again: rebuilds the physics with the arm at rest at `q` (clamped into the
    /// joint limits), keeping the obstacles where they are. A reset world is bit-for-bit
    /// the same as a freshly built one.
    pub fn reset(&mut self, q: &[f64]) -> Result<(), WorldError> {
        self.robot
            .check_q(q)
            .map_err(|e| WorldError::BadJointVector {
                what: "start configuration",
                detail: e.to_string(),
            })?;
        let mut start = q.to_vec();
        self.robot.clamp_to_limits(&mut start);
        self.physics = Physics::new(&self.settings);
        self.build_arm(&start)?;
        let obstacles = std::mem::take(&mut self.obstacles);
        for (id, obstacle) in obstacles {
            self.insert_obstacle(id, obstacle.pose_wire, obstacle.shape);
        }
        self.tick = 0;
        self.read_joint_state();
        self.target_q.copy_from_slice(&self.q);
        self.target_qd.fill(0.0);
        self.torque.fill(0.0);
        self.update_kinematics();
        Ok(())
    }

    fn update_kinematics(&mut self) {
        // q comes from the physics and is finite; a failure here would leave the previous
        // frames, which is the safest thing to publish.
        if self
            .robot
            .forward_kinematics_into(&self.q, &mut self.frames)
            .is_ok()
        {
            self.robot
                .posed_capsules_into(&self.frames, &mut self.capsules);
        }
    }

    /// Puts the arm back at `q`, at rest and holding there, keeping the tick and the
    /// obstacles: what the sim does after the physics produced an invalid state.
    pub fn restore(&mut self, q: &[f64]) -> Result<(), WorldError> {
        let tick = self.tick;
        self.reset(q)?;
        self.tick = tick;
        Ok(())
    }

    /// Fault injection for the sim's own tests: overwrites the joint state as the
    /// physics would if it produced `q` (e.g. NaN), so the core's checks of what it
    /// publishes can be tested. Not for anything else.
    #[doc(hidden)]
    pub fn inject_joint_state_for_tests(&mut self, q: &[f64]) {
        let n = self.q.len().min(q.len());
        self.q[..n].copy_from_slice(&q[..n]);
    }

    /// Advances the world by one time step: drive torques from the current state and
    /// target, one physics step, then the new joint state, frames and capsules.
    ///
    /// The step takes `solver_iterations` substeps when a constraint may act in it (a
    /// joint within reach of a limit, or a contact) and `free_motion_solver_iterations`
    /// otherwise; a joint's limit constraint is set up only when it is within reach.
    pub fn step(&mut self) {
        // The substeps first: the drive compensates the damping rapier applies implicitly
        // over each substep.
        let near_a_limit = self.set_limit_constraints();
        self.solver_iterations = if near_a_limit || self.in_contact() {
            self.settings.solver_iterations
        } else {
            self.settings.free_motion_solver_iterations
        };
        self.compute_drive_torques();
        self.apply_torques();
        self.physics.params.num_solver_iterations = self.solver_iterations;
        self.physics.step();
        self.tick = self.tick.saturating_add(1);
        self.read_joint_state();
        self.update_kinematics();
    }

    /// Whether joint `k` can reach a limit in the next step: its travel in two steps at
    /// its current speed plus what [`LIMIT_REACH_ACCEL`] adds in one. rapier enforces a
    /// limit only once it is crossed, so a crossing in a single long substep goes further
    /// past it: such a step takes the full solver iterations.
    fn limit_within_reach(&self, k: usize) -> bool {
        let dt = self.settings.dt;
        let reach = 2.0 * self.qd[k].abs() * dt + 0.5 * LIMIT_REACH_ACCEL * dt * dt;
        let (q, limits) = (self.q[k], &self.limits[k]);
        q - limits.lower < reach || limits.upper - q < reach
    }

    /// Whether the last step found a contact between the arm and an obstacle (within
    /// rapier's prediction distance, 2 cm): the next step takes the full solver
    /// iterations. An obstacle that comes more than that close in one tick is met with
    /// the free-motion iterations for that one tick.
    fn in_contact(&self) -> bool {
        self.physics
            .narrow_phase
            .contact_pairs()
            .any(|pair| pair.has_any_active_contact())
    }

    /// The solver iterations the last step took (see [`World::step`]).
    pub fn last_solver_iterations(&self) -> usize {
        self.solver_iterations
    }

    /// Sets the drive target (`qd` defaults to zero), clamped into the joint limits.
    /// Vectors of the wrong length are ignored (the node validates before calling).
    pub fn set_target(&mut self, q: &[f64], qd: Option<&[f64]>) {
        let n = self.target_q.len();
        if q.len() == n {
            self.target_q.copy_from_slice(q);
            self.robot.clamp_to_limits(&mut self.target_q);
        }
        match qd {
            Some(qd) if qd.len() == n => self.target_qd.copy_from_slice(qd),
            _ => self.target_qd.fill(0.0),
        }
    }

    /// Holds the arm where it is now (target = current position, zero velocity).
    pub fn hold(&mut self) {
        self.target_q.copy_from_slice(&self.q);
        self.target_qd.fill(0.0);
    }

    /// Switches the joint drives on or off (off: no torque at all, the arm falls).
    pub fn set_drives_enabled(&mut self, enabled: bool) {
        self.drives_enabled = enabled;
    }

    /// Adds the obstacle `id`, or moves it (and changes its shape when given). Takes
    /// effect at the next step; distances computed after this call already use it.
    pub fn set_obstacle(
        &mut self,
        id: &str,
        pose: zenarm_messages::Pose,
        shape: Option<Shape>,
    ) -> Result<(), WorldError> {
        match (self.obstacles.get_mut(id), shape) {
            (Some(obstacle), None) => {
                obstacle.pose_wire = pose;
                obstacle.geometry.set_pose(&pose);
                if let Some(body) = self.physics.bodies.get_mut(obstacle.body) {
                    body.set_next_kinematic_position(obstacle.geometry.pose);
                }
            }
            (Some(_), Some(shape)) => {
                self.remove_obstacle(id);
                self.insert_obstacle(id.to_owned(), pose, shape);
            }
            (None, Some(shape)) => self.insert_obstacle(id.to_owned(), pose, shape),
            (None, None) => return Err(WorldError::MissingShape { id: id.to_owned() }),
        }
        Ok(())
    }

    fn insert_obstacle(&mut self, id: String, pose_wire: zenarm_messages::Pose, shape: Shape) {
        let geometry = PosedObstacle::new(&pose_wire, &shape);
        let physics = &mut self.physics;
        let body = physics
            .bodies
            .insert(RigidBodyBuilder::kinematic_position_based().pose(geometry.pose));
        let groups = InteractionGroups::new(OBSTACLE_GROUP, ARM_GROUP, InteractionTestMode::And);
        for part in &geometry.parts {
            let collider = ColliderBuilder::new(part.shape.clone())
                .position(part.local)
                .collision_groups(groups);
            physics
                .colliders
                .insert_with_parent(collider, body, &mut physics.bodies);
        }
        self.obstacles.insert(
            id,
            Obstacle {
                pose_wire,
                shape,
                geometry,
                body,
            },
        );
    }

    /// Obstacle parts in the world in all (a primitive is one part).
    pub fn obstacle_parts(&self) -> usize {
        self.obstacles
            .values()
            .map(|o| o.geometry.parts.len())
            .sum()
    }

    /// The parts of obstacle `id` (0 when there is none).
    pub fn parts_of(&self, id: &str) -> usize {
        self.obstacles.get(id).map_or(0, |o| o.geometry.parts.len())
    }

    /// Removes the obstacle `id`; returns whether it existed.
    pub fn remove_obstacle(&mut self, id: &str) -> bool {
        let Some(obstacle) = self.obstacles.remove(id) else {
            return false;
        };
        let physics = &mut self.physics;
        physics.bodies.remove(
            obstacle.body,
            &mut physics.islands,
            &mut physics.colliders,
            &mut physics.impulse_joints,
            &mut physics.multibody_joints,
            &mut physics.soft_bodies,
            true,
        );
        true
    }

    /// Distances between every obstacle (sorted by id) and every robot capsule, written
    /// into `out` (its buffers are reused: no allocation while the obstacle set is stable).
    pub fn distances_into(&self, sim_time_s: f64, out: &mut Distances) {
        out.tick = self.tick;
        out.sim_time_s = sim_time_s;
        out.obstacles.truncate(self.obstacles.len());
        for (slot, (id, obstacle)) in self.obstacles.iter().enumerate() {
            if slot == out.obstacles.len() {
                out.obstacles.push(ObstacleDistances {
                    obstacle_id: String::new(),
                    closest: 0,
                    capsules: Vec::with_capacity(self.capsules.len()),
                });
            }
            let entry = &mut out.obstacles[slot];
            if entry.obstacle_id != *id {
                entry.obstacle_id.clone_from(id);
            }
            entry.capsules.clear();
            let mut closest = 0;
            for (index, capsule) in self.capsules.iter().enumerate() {
                let d: CapsuleDistance = obstacle.geometry.capsule_distance(capsule, index as u16);
                if d.distance_m
                    < entry
                        .capsules
                        .get(closest)
                        .map_or(f64::INFINITY, |c| c.distance_m)
                {
                    closest = index;
                }
                entry.capsules.push(d);
            }
            entry.closest = closest as u16;
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The settings the world was built with.
    pub fn settings(&self) -> &WorldSettings {
        &self.settings
    }

    /// Ticks stepped since the last reset.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Joint positions, rad.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Joint velocities, rad/s.
    pub fn qd(&self) -> &[f64] {
        &self.qd
    }

    /// Torques the drives applied during the last step, N m.
    pub fn torque(&self) -> &[f64] {
        &self.torque
    }

    /// The drive target.
    pub fn target(&self) -> (&[f64], &[f64]) {
        (&self.target_q, &self.target_qd)
    }

    /// World frames of every link at the current state.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The robot's capsules posed at the current state.
    pub fn capsules(&self) -> &[PosedCapsule] {
        &self.capsules
    }

    /// Obstacles by id: their wire pose and shape.
    pub fn obstacles(&self) -> impl Iterator<Item = (&str, &zenarm_messages::Pose, &Shape)> + '_ {
        self.obstacles
            .iter()
            .map(|(id, o)| (id.as_str(), &o.pose_wire, &o.shape))
    }

    /// Number of obstacles.
    pub fn obstacle_count(&self) -> usize {
        self.obstacles.len()
    }

    /// Whether an obstacle exists.
    pub fn has_obstacle(&self, id: &str) -> bool {
        self.obstacles.contains_key(id)
    }

    /// World position of the centre of mass of every body, for tests of the physics
    /// (compares rapier's bodies with the model's kinematics).
    pub fn body_translations(&self) -> Vec<Vector3<f64>> {
        self.arm_bodies
            .iter()
            .filter_map(|h| self.physics.bodies.get(*h))
            .map(|b| to_na(b.translation()))
            .collect()
    }
}
