//! The trajectory problem: what a [`PlanRequest`] asks for, resolved against a robot
//! model and a set of obstacles.
//!
//! Waypoints `q_0..q_T` are `dt` apart; the flange target of waypoint `k` is the task's
//! target at `t = k dt`. With a fixed start `q_0` is the request's start (and the arm is
//! at rest there); with a free start (the report's setting) `q_0` is a variable too and
//! the start only seeds the initial guess.

use nalgebra::Vector3;
use zenarm_config::scenario::{Task, TimedPoint};
use zenarm_geometry::{Pose, PosedObstacle};
use zenarm_messages::{
    ObstacleState, PlanObjective, PlanRequest, PlanTask, PlanWeights, Primitive, Shape,
};
use zenarm_model::{JointLimits, Robot};

/// Why a request cannot become a problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ProblemError {
    /// The start does not fit the robot.
    #[error("the start has {got} joints, the robot {expected}")]
    WrongLength {
        /// Joints of the robot.
        expected: usize,
        /// Values in the start.
        got: usize,
    },
    /// The request asks for obstacles from the sim, which a pure solve cannot fetch.
    #[error("the request takes its obstacles from the sim: resolve them first")]
    ObstaclesFromSim,
    /// The task is of a kind this build does not know.
    #[error("unsupported task kind")]
    UnsupportedTask,
}

/// One obstacle of a problem: its geometry posed in the world, and what the report's
/// objective needs of it.
#[derive(Debug, Clone)]
pub struct Obstacle {
    /// Its id.
    pub id: String,
    /// Its parts at its pose (the pose of waypoint `k` is [`Problem::obstacle_pose`]).
    pub geometry: PosedObstacle,
    /// For a sphere: its centre and radius (the report's penalty uses these).
    pub sphere: Option<(Vector3<f64>, f64)>,
}

impl Obstacle {
    /// From the wire form.
    pub fn from_state(state: &ObstacleState) -> Self {
        let sphere = match state.shape {
            Shape::Primitive(Primitive::Sphere { radius_m }) => {
                Some((Vector3::from(state.pose.position), radius_m))
            }
            _ => None,
        };
        Self {
            id: state.id.clone(),
            geometry: PosedObstacle::from_state(state),
            sphere,
        }
    }
}

/// A resolved trajectory problem.
#[derive(Debug, Clone)]
pub struct Problem {
    /// `q_0`, the start (fixed unless `free_start`).
    pub start: Vec<f64>,
    /// Whether `q_0` is a variable.
    pub free_start: bool,
    /// Flange targets of `q_0..q_T` (`T + 1` of them).
    pub targets: Vec<Vector3<f64>>,
    /// Time between waypoints, s.
    pub dt: f64,
    /// Cost weights (the constrained objective; the report's objective has its own).
    pub weights: PlanWeights,
    /// Minimum capsule-obstacle distance, m.
    pub safety_distance_m: f64,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Which problem.
    pub objective: PlanObjective,
    /// Iteration cap.
    pub max_iterations: u32,
    /// The robot's joint limits, in joint order.
    pub limits: Vec<JointLimits>,
    /// Moving obstacles: the pose of obstacle `o` at waypoint `k` is
    /// `obstacle_path[k][o]` (`None`: every obstacle stays at its pose). Only the pure
    /// solver takes this; a `PlanRequest` carries static obstacles.
    pub obstacle_path: Option<Vec<Vec<Pose>>>,
    /// Joint velocity at a fixed start, rad/s (`None`: at rest). The acceleration row of
    /// the first step is `|q_1 - q_0 - v_0 dt| <= a dt^2`; when given, the acceleration
    /// and jerk costs also cover the first steps, measured from this velocity and
    /// [`Problem::start_acceleration`].
    pub start_velocity: Option<Vec<f64>>,
    /// Joint acceleration at a fixed start, rad/s^2 (`None`: zero): what the jerk of
    /// the first step is measured from (used with [`Problem::start_velocity`]).
    pub start_acceleration: Option<Vec<f64>>,
}

impl Problem {
    /// Resolves `request` for `robot` with the given obstacles (those of the request when
    /// it gives them; `obstacles` is used when it says "from the sim").
    pub fn from_request(
        robot: &Robot,
        request: &PlanRequest,
        sim_obstacles: Option<&[ObstacleState]>,
    ) -> Result<Self, ProblemError> {
        if request.start.len() != robot.dof() {
            return Err(ProblemError::WrongLength {
                expected: robot.dof(),
                got: request.start.len(),
            });
        }
        let obstacles = match (&request.obstacles, sim_obstacles) {
            (zenarm_messages::PlanObstacles::Given(list), _) => list.clone(),
            (zenarm_messages::PlanObstacles::FromSim, Some(list)) => list.to_vec(),
            (zenarm_messages::PlanObstacles::FromSim, None) => {
                return Err(ProblemError::ObstaclesFromSim);
            }
        };
        let task = task_of(&request.task).ok_or(ProblemError::UnsupportedTask)?;
        let steps = request.steps as usize;
        let targets = (0..=steps)
            .map(|k| Vector3::from(task.target(k as f64 * request.dt_s)))
            .collect();
        Ok(Self {
            start: request.start.clone(),
            free_start: request.free_start,
            targets,
            dt: request.dt_s,
            weights: request.weights,
            safety_distance_m: request.safety_distance_m,
            obstacles: obstacles.iter().map(Obstacle::from_state).collect(),
            objective: request.objective,
            max_iterations: request.max_iterations,
            limits: robot.limits(),
            obstacle_path: None,
            start_velocity: None,
            start_acceleration: None,
        })
    }

    /// `T`, the number of steps after the start.
    pub fn steps(&self) -> usize {
        self.targets.len() - 1
    }

    /// The pose of obstacle `o` at waypoint `k`.
    pub fn obstacle_pose(&self, o: usize, k: usize) -> Pose {
        self.obstacle_path
            .as_ref()
            .and_then(|path| path.get(k))
            .and_then(|poses| poses.get(o))
            .copied()
            .unwrap_or(self.obstacles[o].geometry.pose)
    }

    /// Index of the first waypoint that is a variable (0 with a free start, else 1).
    pub fn first_free(&self) -> usize {
        usize::from(!self.free_start)
    }
}

/// The wire task as the scenario format's task (same meaning, one implementation).
/// (`None` for a task kind this build does not know.)
pub fn task_of(task: &PlanTask) -> Option<Task> {
    Some(match task {
        PlanTask::Waypoints(points) => Task::Waypoints {
            points: points
                .iter()
                .map(|w| TimedPoint {
                    t_s: w.time_s,
                    p: w.position,
                })
                .collect(),
        },
        PlanTask::Circle {
            centre,
            radius_m,
            angular_speed_rad_s,
            normal,
            phase_rad,
        } => Task::Circle {
            center: *centre,
            radius_m: *radius_m,
            omega_rad_s: *angular_speed_rad_s,
            normal: *normal,
            phase_rad: *phase_rad,
        },
        _ => return None,
    })
}
