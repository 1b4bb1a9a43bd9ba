//! The trajectory problem: what a [`PlanRequest`] asks for, resolved against a robot
//! model and a set of obstacles.
//!
//! Waypoints `q_0..q_T` are `dt` apart; the flange target of waypoint `k` is the task's
//! target at `t = k dt`. With a fixed start `q_0` is the request's start (and the arm is
//! at rest there); with a free start (the report's setting) `q_0` is a variable too and
//! the start only seeds the initial guess.
//!
//! A request's obstacle tracks (`PlanRequest::obstacle_tracks`) become the problem's
//! [`Problem::obstacle_path`]: each track sampled at the waypoint times `k dt` by its own
//! rule (linear between samples, held outside them), an obstacle without a track held at
//! its pose.

use nalgebra::Vector3;
use zenarm_config::scenario::{Task, TimedPoint};
use zenarm_geometry::{Pose, PosedObstacle, pose_from_wire};
use zenarm_messages::{
    ObstacleState, ObstacleTrack, PlanObjective, PlanRequest, PlanTask, PlanWeights, Primitive,
    Shape,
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
    /// An obstacle track names no obstacle of the problem (with obstacles from the sim:
    /// the sim has no obstacle of that id; a request's own obstacles are checked when it
    /// is decoded).
    #[error("the obstacle track {id:?} names no obstacle of the problem")]
    UnknownTrack {
        /// The track's obstacle id.
        id: String,
    },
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
    /// Distance kept from it beyond the problem's safety distance, m (0 from
    /// [`Obstacle::from_state`]; the MPC's for an obstacle seen moving fast,
    /// [`crate::sensed::SensedObstacles::margins`]): every distance to it the problem
    /// measures is its surface's less this.
    pub margin_m: f64,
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
            margin_m: 0.0,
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
    /// `obstacle_path[k][o]` (`None`: every obstacle stays at its pose). From a
    /// `PlanRequest`, its obstacle tracks; in the MPC, the obstacles' prediction. The
    /// constrained objective (the SQP) uses it; the report's objective, whose penalty has
    /// no time in it, holds every obstacle at its pose.
    pub obstacle_path: Option<Vec<Vec<Pose>>>,
    /// Joint velocity at a fixed start, rad/s (`None`: at rest). The acceleration row of
    /// the first step is `|q_1 - q_0 - v_0 dt| <= a dt^2`; when given, the acceleration
    /// and jerk costs also cover the first steps, measured from this velocity and
    /// [`Problem::start_acceleration`].
    pub start_velocity: Option<Vec<f64>>,
    /// Joint acceleration at a fixed start, rad/s^2 (`None`: zero): what the jerk of
    /// the first step is measured from (used with [`Problem::start_velocity`]).
    pub start_acceleration: Option<Vec<f64>>,
    /// A pull of the free waypoints towards a rest posture (`None`: none): the hybrid
    /// planner's, so that a detour's self-motion does not stay after it.
    pub posture: Option<Posture>,
}

/// The cost term `weight * sum_k sum_j (q_k[j] - reference[j])^2` over the free
/// waypoints: it pulls the arm's self-motion (which the flange does not see) back to a
/// rest posture. In task directions it is a bias of about `weight |q - reference| /
/// (tracking weight |J|)`: under 0.1 mm per radian away from it at the hybrid's weights
/// (0.1 against 3000 per m^2, `|J|` about 0.5 m).
#[derive(Debug, Clone, PartialEq)]
pub struct Posture {
    /// The rest posture, rad (one per joint).
    pub reference: Vec<f64>,
    /// Weight, 1/rad^2 (as the tracking weight's 1/m^2, per waypoint).
    pub weight: f64,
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
        let obstacle_path =
            tracked_path(&obstacles, &request.obstacle_tracks, request.dt_s, steps)?;
        let targets = (0..=steps)
            .map(|k| Vector3::from(task.target(k as f64 * request.dt_s)))
            .collect();
        // The share of the velocity and acceleration limits asked for, and the margin
        // inside the position limits, never so much that the start itself is outside.
        let mut limits = robot.limits();
        for (l, s) in limits.iter_mut().zip(&request.start) {
            l.velocity *= request.limit_scale;
            l.acceleration *= request.limit_scale;
            l.lower = (l.lower + request.joint_margin_rad).min(*s);
            l.upper = (l.upper - request.joint_margin_rad).max(*s);
        }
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
            limits,
            obstacle_path,
            start_velocity: None,
            start_acceleration: None,
            posture: None,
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

/// The obstacles' poses at waypoints `0..=steps`, `dt` apart, from their tracks (`None`
/// without tracks: every obstacle at its pose).
fn tracked_path(
    obstacles: &[ObstacleState],
    tracks: &[ObstacleTrack],
    dt: f64,
    steps: usize,
) -> Result<Option<Vec<Vec<Pose>>>, ProblemError> {
    if tracks.is_empty() {
        return Ok(None);
    }
    if let Some(track) = tracks
        .iter()
        .find(|t| !obstacles.iter().any(|o| o.id == t.obstacle_id))
    {
        return Err(ProblemError::UnknownTrack {
            id: track.obstacle_id.clone(),
        });
    }
    // Each obstacle's track (the first naming it; validation allows one per obstacle).
    let of: Vec<Option<&ObstacleTrack>> = obstacles
        .iter()
        .map(|o| tracks.iter().find(|t| t.obstacle_id == o.id))
        .collect();
    Ok(Some(
        (0..=steps)
            .map(|k| {
                let t = k as f64 * dt;
                obstacles
                    .iter()
                    .zip(&of)
                    .map(|(o, track)| {
                        pose_from_wire(&track.map_or(o.pose, |track| track.pose_at(t)))
                    })
                    .collect()
            })
            .collect(),
    ))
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

#[cfg(test)]
mod tests {
    use super::*;
    use zenarm_messages::{PlanObstacles, Pose as WirePose, TimedPose, TimedWaypoint};

    fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
        ObstacleState {
            id: id.into(),
            pose: WirePose::at(p),
            shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        }
    }

    fn request(obstacles: PlanObstacles, tracks: Vec<ObstacleTrack>) -> PlanRequest {
        PlanRequest {
            start: vec![0.0; 7],
            free_start: false,
            task: PlanTask::Waypoints(vec![TimedWaypoint {
                time_s: 0.0,
                position: [0.4, 0.0, 0.5],
            }]),
            steps: 4,
            dt_s: 0.05,
            weights: PlanWeights {
                tracking: 1.0,
                velocity: 0.0,
                acceleration: 0.0,
                jerk: 0.0,
            },
            safety_distance_m: 0.05,
            obstacles,
            objective: PlanObjective::Constrained,
            max_iterations: 1,
            obstacle_tracks: tracks,
            limit_scale: 1.0,
            joint_margin_rad: 0.0,
            max_solve_s: 0.0,
        }
    }

    fn track(id: &str, samples: &[(f64, [f64; 3])]) -> ObstacleTrack {
        ObstacleTrack {
            obstacle_id: id.into(),
            samples: samples
                .iter()
                .map(|&(time_s, p)| TimedPose {
                    time_s,
                    pose: WirePose::at(p),
                })
                .collect(),
        }
    }

    fn at(problem: &Problem, o: usize, k: usize) -> [f64; 3] {
        let t = problem.obstacle_pose(o, k).translation;
        [t.x, t.y, t.z]
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    /// A track sampled at the waypoint times 0, 0.05, ..., 0.2: held before its first
    /// sample (0.05), linear between samples (0.05 -> 0.15: 0.1 is half way), held after
    /// its last; the obstacle without a track stays at its pose at every waypoint.
    #[test]
    fn tracks_are_sampled_at_the_waypoint_times() {
        let robot = Robot::panda();
        let obstacles = vec![ball("still", [1.0, 1.0, 1.0]), ball("moving", [0.0; 3])];
        let r = request(
            PlanObstacles::Given(obstacles),
            vec![track(
                "moving",
                &[(0.05, [0.5, 0.0, 0.0]), (0.15, [0.5, 0.2, 0.0])],
            )],
        );
        let problem = Problem::from_request(&robot, &r, None).expect("a problem");
        let path = problem.obstacle_path.as_ref().expect("a path");
        assert_eq!(path.len(), 5);
        assert!(path.iter().all(|poses| poses.len() == 2));
        let expected = [
            [0.5, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.5, 0.1, 0.0],
            [0.5, 0.2, 0.0],
            [0.5, 0.2, 0.0],
        ];
        for (k, e) in expected.iter().enumerate() {
            assert!(
                close(at(&problem, 1, k), *e),
                "k {k}: {:?}",
                at(&problem, 1, k)
            );
            assert!(close(at(&problem, 0, k), [1.0, 1.0, 1.0]), "k {k}");
        }
        // The obstacle itself keeps the request's pose.
        let base = problem.obstacles[1].geometry.pose.translation;
        assert!(close([base.x, base.y, base.z], [0.0; 3]));
    }

    /// The request's limit scale and joint margin: velocity and acceleration limits
    /// scaled, positions the margin inside, but never past a fixed start on its limit.
    #[test]
    fn the_limits_are_the_requests() {
        let robot = Robot::panda();
        let mut r = request(PlanObstacles::Given(Vec::new()), Vec::new());
        r.limit_scale = 0.6;
        r.joint_margin_rad = 0.02;
        // Joint 4's upper limit is -0.0698: a start 0.01 inside it keeps its upper bound.
        r.start = vec![0.0, 0.0, 0.0, -0.0798, 0.0, 1.0, 0.0];
        let problem = Problem::from_request(&robot, &r, None).expect("a problem");
        for (j, (l, full)) in problem.limits.iter().zip(robot.limits()).enumerate() {
            assert!(
                (l.velocity - 0.6 * full.velocity).abs() < 1e-12,
                "joint {j}"
            );
            assert!(
                (l.acceleration - 0.6 * full.acceleration).abs() < 1e-12,
                "joint {j}"
            );
            assert!((l.lower - (full.lower + 0.02)).abs() < 1e-12, "joint {j}");
            let upper = if j == 3 { -0.0798 } else { full.upper - 0.02 };
            assert!((l.upper - upper).abs() < 1e-12, "joint {j}: {}", l.upper);
        }
    }

    /// Without tracks there is no path (every obstacle at its pose, as before tracks).
    #[test]
    fn no_tracks_no_path() {
        let r = request(PlanObstacles::Given(vec![ball("b", [0.0; 3])]), Vec::new());
        let problem = Problem::from_request(&Robot::panda(), &r, None).expect("a problem");
        assert!(problem.obstacle_path.is_none());
    }

    /// With obstacles from the sim, a track is matched to the sim's obstacle of its id;
    /// one naming an obstacle the sim does not have is an error that names it.
    #[test]
    fn a_track_of_an_obstacle_the_sim_lacks_is_an_error() {
        let robot = Robot::panda();
        let sim = [ball("b", [0.0; 3])];
        let r = request(
            PlanObstacles::FromSim,
            vec![track("b", &[(0.0, [0.0; 3]), (0.2, [0.4, 0.0, 0.0])])],
        );
        let problem = Problem::from_request(&robot, &r, Some(&sim)).expect("a problem");
        assert!(close(at(&problem, 0, 2), [0.2, 0.0, 0.0]));
        let r = request(
            PlanObstacles::FromSim,
            vec![track("gone", &[(0.0, [0.0; 3])])],
        );
        assert_eq!(
            Problem::from_request(&robot, &r, Some(&sim)).err(),
            Some(ProblemError::UnknownTrack { id: "gone".into() })
        );
    }
}
