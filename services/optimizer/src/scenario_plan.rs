//! A scenario's offline plan request (the scenario runner's `sqp` strategy): the whole
//! scenario as one `PlanRequest` to the optimizer node's `optimizer/plan` queryable, the
//! obstacles' motion included (the offline planner is the one strategy told the future).
//! Here, beside the problem it resolves to ([`crate::problem::Problem::from_request`]), so
//! that the runner and the optimizer's `scenario_plans` bench plan exactly the same thing.
//!
//! The problem: waypoints every [`PLAN_DT_S`] over the scenario's duration (and
//! [`OVERRUN_S`] beyond, so the plan's final stop is not part of the run), a fixed start at
//! rest (the scenario's `start`, inside the joint limits), flange targets from the task,
//! every capsule at least the scenario's safety distance plus [`SAFETY_MARGIN_M`] from
//! every obstacle (the margin covers the spline between waypoints and the drive's lag),
//! tracking weight 1000, acceleration 0.02, jerk 1e-4, at most 100 SQP iterations. The
//! obstacles are given at their poses at t = 0, and each moving one (a motion that is not
//! `static`) with its track: its pose at every waypoint time, which the node interpolates
//! linearly between them. The plan uses [`LIMIT_SCALE`] of the joint velocity and
//! acceleration limits and stays [`JOINT_MARGIN_RAD`] inside the position limits.

use zenarm_config::scenario::{Motion, Scenario, Task};
use zenarm_messages::{
    ObstacleState, ObstacleTrack, PlanObjective, PlanObstacles, PlanRequest, PlanTask, PlanWeights,
    Pose, TimedPose, TimedWaypoint,
};
use zenarm_model::Robot;

use zenarm_geometry::wire_shape;

/// Time between plan waypoints, s.
pub const PLAN_DT_S: f64 = 0.05;
/// Added to the scenario's safety distance for the plan, m.
pub const SAFETY_MARGIN_M: f64 = 0.005;
/// The plan covers this much time past the scenario's end, s.
pub const OVERRUN_S: f64 = 1.0;
/// The plan's iteration cap.
pub const MAX_ITERATIONS: u32 = 100;
/// Fraction of the joint velocity and acceleration limits the plan uses, so that the
/// node's spline playback and the sim's PD drive behind it stay within the real ones.
pub const LIMIT_SCALE: f64 = 0.6;
/// The plan stays this far inside the joint position limits, rad.
pub const JOINT_MARGIN_RAD: f64 = 0.02;

/// The scenario's task as the wire's (a fixed point as one waypoint, held).
pub fn plan_task(task: &Task) -> PlanTask {
    match task {
        Task::Circle {
            center,
            radius_m,
            omega_rad_s,
            normal,
            phase_rad,
        } => PlanTask::Circle {
            centre: *center,
            radius_m: *radius_m,
            angular_speed_rad_s: *omega_rad_s,
            normal: *normal,
            phase_rad: *phase_rad,
        },
        Task::Waypoints { points } => PlanTask::Waypoints(
            points
                .iter()
                .map(|p| TimedWaypoint {
                    time_s: p.t_s,
                    position: p.p,
                })
                .collect(),
        ),
        Task::Hold { p } => PlanTask::Waypoints(vec![TimedWaypoint {
            time_s: 0.0,
            position: *p,
        }]),
    }
}

/// The plan request of a scenario.
pub fn request(robot: &Robot, scenario: &Scenario) -> PlanRequest {
    let steps = ((scenario.duration_s + OVERRUN_S) / PLAN_DT_S).ceil() as u32;
    let mut start = scenario.start.clone();
    robot.clamp_to_limits(&mut start);
    let obstacles = scenario
        .obstacles
        .iter()
        .map(|o| ObstacleState {
            id: o.id.clone(),
            pose: Pose::at(o.motion.position(0.0)),
            shape: wire_shape(&o.shape),
        })
        .collect();
    let mut obstacle_tracks: Vec<ObstacleTrack> = scenario
        .obstacles
        .iter()
        .filter(|o| !matches!(o.motion, Motion::Static { .. }))
        .map(|o| ObstacleTrack {
            obstacle_id: o.id.clone(),
            samples: (0..=steps)
                .map(|k| {
                    let time_s = f64::from(k) * PLAN_DT_S;
                    TimedPose {
                        time_s,
                        pose: Pose::at(o.motion.position(time_s)),
                    }
                })
                .collect(),
        })
        .collect();
    // The wire wants the tracks sorted by obstacle id.
    obstacle_tracks.sort_by(|a, b| a.obstacle_id.cmp(&b.obstacle_id));
    PlanRequest {
        start,
        free_start: false,
        task: plan_task(&scenario.task),
        steps,
        dt_s: PLAN_DT_S,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: scenario.safety_distance_m + SAFETY_MARGIN_M,
        obstacles: PlanObstacles::Given(obstacles),
        objective: PlanObjective::Constrained,
        max_iterations: MAX_ITERATIONS,
        obstacle_tracks,
        limit_scale: LIMIT_SCALE,
        joint_margin_rad: JOINT_MARGIN_RAD,
        max_solve_s: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(text: &str) -> Scenario {
        Scenario::from_toml_str(text, std::path::Path::new("x.toml")).expect("parses")
    }

    #[test]
    fn the_request_is_the_scenario_with_each_moving_obstacles_track_at_the_waypoint_times() {
        let s = scenario(include_str!(
            "../../../config/scenarios/front-circle-pinch.toml"
        ));
        let r = request(&Robot::panda(), &s);
        assert_eq!(r.steps, 260, "13 s at 0.05 s");
        assert!(!r.free_start);
        assert_eq!(r.start, s.start);
        assert_eq!(r.safety_distance_m, s.safety_distance_m + SAFETY_MARGIN_M);
        let PlanObstacles::Given(given) = &r.obstacles else {
            panic!("given obstacles");
        };
        assert_eq!(given.len(), 2);
        assert_eq!(given[0].pose, Pose::at(s.obstacles[0].motion.position(0.0)));
        // Sorted by id: "left" before "right", whatever the file's order.
        let ids: Vec<&str> = r
            .obstacle_tracks
            .iter()
            .map(|t| t.obstacle_id.as_str())
            .collect();
        assert_eq!(ids, ["left", "right"]);
        let track = &r.obstacle_tracks[1];
        assert_eq!(track.samples.len(), 261);
        let k = 57;
        let t = k as f64 * PLAN_DT_S;
        assert_eq!(track.samples[k].time_s, t);
        assert_eq!(
            track.samples[k].pose,
            Pose::at(s.obstacles[1].motion.position(t))
        );
        assert!(zenarm_messages::decode::<PlanRequest>(&zenarm_messages::encode(&r)).is_ok());
    }

    #[test]
    fn a_static_obstacle_has_no_track_and_the_task_goes_over_as_it_is() {
        let s = scenario(include_str!(
            "../../../config/scenarios/front-circle-static-sphere.toml"
        ));
        let r = request(&Robot::panda(), &s);
        assert!(r.obstacle_tracks.is_empty());
        let Task::Circle { phase_rad, .. } = s.task else {
            panic!("the front circle");
        };
        assert_eq!(
            r.task,
            PlanTask::Circle {
                centre: [0.45, 0.0, 0.5],
                radius_m: 0.15,
                angular_speed_rad_s: 1.0,
                normal: [0.0, 0.0, 1.0],
                phase_rad,
            }
        );
        assert_eq!(
            plan_task(&Task::Hold { p: [0.4, 0.0, 0.5] }),
            PlanTask::Waypoints(vec![TimedWaypoint {
                time_s: 0.0,
                position: [0.4, 0.0, 0.5]
            }])
        );
    }
}
