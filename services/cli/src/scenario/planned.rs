//! The `sqp` strategy: an offline plan of the whole scenario (the optimizer's SQP, the
//! obstacles' motion known in advance), then played back at the sim's rate.
//!
//! The plan: waypoints every [`PLAN_DT_S`] over the scenario's duration (and
//! [`OVERRUN_S`] beyond, so the plan's final stop is not part of the run), a fixed start at
//! rest (the scenario's `start`), flange targets from the task, the obstacles posed by
//! their motion at each waypoint, every capsule at least the scenario's safety distance
//! plus [`SAFETY_MARGIN_M`] from them (the margin covers the spline between waypoints and
//! the drive's lag). The velocity and acceleration limits are scaled by
//! [`LIMIT_SCALE`] so that the spline and the PD drive stay within the real ones.

use nalgebra::Vector3;
use zenarm_config::scenario::Scenario;
use zenarm_geometry::pose_from_wire;
use zenarm_messages::{ObstacleState, PlanObjective, PlanWeights, Pose, SolverStats};
use zenarm_model::Robot;
use zenarm_optimizer::problem::{Obstacle, Problem};
use zenarm_optimizer::{Mpc, MpcSettings, Playback, SqpSettings, solve};

use super::shapes::wire_shape;

/// Time between plan waypoints, s.
pub const PLAN_DT_S: f64 = 0.05;
/// Added to the scenario's safety distance for the plan, m.
pub const SAFETY_MARGIN_M: f64 = 0.005;
/// Fraction of the joint velocity and acceleration limits the plan uses.
pub const LIMIT_SCALE: f64 = 0.6;
/// The plan covers this much time past the scenario's end, s.
pub const OVERRUN_S: f64 = 1.0;
/// The plan stays this far inside the joint position limits, rad.
pub const JOINT_MARGIN_RAD: f64 = 0.02;

/// The offline plan of a scenario and how it was found.
pub struct Planned {
    /// The spline to play back.
    pub playback: Playback,
    /// The solver's statistics (`solve_time_s` filled by the caller).
    pub stats: SolverStats,
}

/// The scenario as an optimizer problem.
pub fn problem(robot: &Robot, scenario: &Scenario) -> Problem {
    // The plan runs on past the scenario's end so that its stop at rest (the spline's
    // end condition) falls outside the run.
    let steps = ((scenario.duration_s + OVERRUN_S) / PLAN_DT_S).ceil() as usize;
    let mut start = scenario.start.clone();
    robot.clamp_to_limits(&mut start);
    let obstacles: Vec<ObstacleState> = scenario
        .obstacles
        .iter()
        .map(|o| ObstacleState {
            id: o.id.clone(),
            pose: Pose::at(o.motion.position(0.0)),
            shape: wire_shape(&o.shape),
        })
        .collect();
    let path = (0..=steps)
        .map(|k| {
            let t = k as f64 * PLAN_DT_S;
            scenario
                .obstacles
                .iter()
                .map(|o| pose_from_wire(&Pose::at(o.motion.position(t))))
                .collect()
        })
        .collect();
    let mut limits = robot.limits();
    for (l, s) in limits.iter_mut().zip(&start) {
        l.velocity *= LIMIT_SCALE;
        l.acceleration *= LIMIT_SCALE;
        // The margin, but never so much that the start itself is outside.
        l.lower = (l.lower + JOINT_MARGIN_RAD).min(*s);
        l.upper = (l.upper - JOINT_MARGIN_RAD).max(*s);
    }
    Problem {
        start,
        free_start: false,
        targets: (0..=steps)
            .map(|k| Vector3::from(scenario.task.target(k as f64 * PLAN_DT_S)))
            .collect(),
        dt: PLAN_DT_S,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: scenario.safety_distance_m + SAFETY_MARGIN_M,
        obstacles: obstacles.iter().map(Obstacle::from_state).collect(),
        objective: PlanObjective::Constrained,
        max_iterations: 100,
        limits,
        obstacle_path: Some(path),
        start_velocity: None,
        start_acceleration: None,
    }
}

/// The `mpc` strategy re-plans every this many ticks (every tick).
pub const MPC_REPLAN_TICKS: u64 = 1;
/// Added to the scenario's safety distance for MPC, m: the obstacles are held where they
/// are over the horizon, and a sweeping one moves between re-plans.
pub const MPC_SAFETY_MARGIN_M: f64 = 0.01;

/// The scenario's obstacles where they are at time `t`.
pub fn obstacles_at(scenario: &Scenario, t: f64) -> Vec<Obstacle> {
    scenario
        .obstacles
        .iter()
        .map(|o| {
            Obstacle::from_state(&ObstacleState {
                id: o.id.clone(),
                pose: Pose::at(o.motion.position(t)),
                shape: wire_shape(&o.shape),
            })
        })
        .collect()
}

/// The receding-horizon controller for a scenario (horizon 20 x 0.05 s, one SQP
/// iteration per re-plan, warm-started, re-planned every [`MPC_REPLAN_TICKS`]; the scenario's safety distance plus
/// [`MPC_SAFETY_MARGIN_M`]).
pub fn mpc(robot: &Robot, scenario: &Scenario) -> Mpc {
    Mpc::new(
        robot.clone(),
        MpcSettings {
            safety_distance_m: scenario.safety_distance_m + MPC_SAFETY_MARGIN_M,
            ..MpcSettings::default()
        },
    )
}

/// Plans the scenario.
pub fn plan(robot: &Robot, scenario: &Scenario) -> Planned {
    let problem = problem(robot, scenario);
    let settings = SqpSettings {
        // Above the tracking term's pull into an obstacle on the path (2 w_t |e|, a few
        // hundred per metre), so the exact penalty enforces the clearance at once.
        penalty: 1e4,
        tolerance: 1e-6,
        ..SqpSettings::default()
    };
    let solution = solve(robot, &problem, None, &settings);
    Planned {
        playback: Playback::new(solution.waypoints, PLAN_DT_S, robot.limits()),
        stats: solution.stats,
    }
}
