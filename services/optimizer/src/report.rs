//! The report's trajectory problem and its objective, exactly as its
//! `optimization_fk_slsqp.py` defines them, so zenarm's solver and SciPy's SLSQP can be
//! compared on the same problem.
//!
//! Problem: 15 waypoints (`q_0..q_14`, all free, `q_0` included), `dt` = 0.05 s, targets
//! on a circle of radius 0.25 m at z = 0.6 m around the base axis, `theta_k = 2 pi k / 15`;
//! a sphere of radius 0.15 m at (0.5, 0.5, 0.5) away from the path (or, for the
//! obstacle-on-path variant, radius 0.05 m at (0.25, 0, 0.6)); joint position bounds only;
//! initial guess: the start pose (PyBullet's default, all zeros) repeated.
//!
//! Objective: `sum_k 20 |p_k - p*_k|^2 + sum_(k>0) |q_k - q_(k-1)|^2 +
//! sum_k 300 / (d_k + 1e-3) [d_k < r + 0.15]`, `d_k` the distance from the tracked point
//! to the sphere's centre. The report's code tracked `getLinkState(ee_link)[0]`, which is
//! the centre of mass of `panda_link7`, not a link frame; zenarm tracks the flange
//! (`panda_link8`), as the report's text describes. Both its penalty and its tracking
//! therefore act on one point of the arm, never on the body.

use nalgebra::{Matrix3xX, Vector3};
use zenarm_messages::{
    ObstacleState, PlanObjective, PlanObstacles, PlanRequest, PlanTask, PlanWeights, Pose,
    Primitive, Shape,
};
use zenarm_model::Robot;

use crate::problem::Problem;
use crate::sqp;

/// Weight of the report's tracking term.
pub const TRACKING_WEIGHT: f64 = 20.0;
/// Numerator of the report's obstacle penalty.
pub const PENALTY_GAIN: f64 = 300.0;
/// Regulariser of the penalty's denominator, m.
pub const PENALTY_EPS_M: f64 = 1e-3;
/// The penalty acts inside the sphere's radius plus this, m.
pub const PENALTY_MARGIN_M: f64 = 0.15;

/// The report's problem as a request. `obstacle_on_path`: the sphere of radius 0.05 m at
/// (0.25, 0, 0.6) instead of the report's 0.15 m at (0.5, 0.5, 0.5). `objective`: the
/// report's own cost (bounds only) or zenarm's constrained problem (tracking with the
/// same weight, `|q_k - q_(k-1)|^2` as the velocity term, hard velocity, acceleration and
/// whole-arm clearance at `safety_distance_m`).
pub fn request(
    obstacle_on_path: bool,
    objective: PlanObjective,
    safety_distance_m: f64,
) -> PlanRequest {
    let dt = 0.05;
    let (position, radius_m) = if obstacle_on_path {
        ([0.25, 0.0, 0.6], 0.05)
    } else {
        ([0.5, 0.5, 0.5], 0.15)
    };
    PlanRequest {
        start: vec![0.0; 7],
        free_start: true,
        task: PlanTask::Circle {
            centre: [0.0, 0.0, 0.6],
            radius_m: 0.25,
            angular_speed_rad_s: 2.0 * std::f64::consts::PI / (15.0 * dt),
            normal: [0.0, 0.0, 1.0],
            phase_rad: 0.0,
        },
        steps: 14,
        dt_s: dt,
        weights: PlanWeights {
            tracking: TRACKING_WEIGHT,
            // w |dq / dt|^2 with w = dt^2 is the report's |dq|^2.
            velocity: dt * dt,
            acceleration: 0.0,
            jerk: 0.0,
        },
        safety_distance_m,
        obstacles: PlanObstacles::Given(vec![ObstacleState {
            id: "sphere".into(),
            pose: Pose::at(position),
            shape: Shape::Primitive(Primitive::Sphere { radius_m }),
        }]),
        objective,
        max_iterations: 200,
        obstacle_tracks: Vec::new(),
        limit_scale: 1.0,
        joint_margin_rad: 0.0,
        max_solve_s: 0.0,
    }
}

/// The report's objective evaluated on any trajectory `q_0..q_T` of `problem` (its
/// targets and sphere obstacles), whatever objective the problem was solved with.
pub fn report_cost(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> f64 {
    let report = Problem {
        objective: PlanObjective::Report,
        free_start: true,
        ..problem.clone()
    };
    sqp::cost_terms(robot, &report, waypoints).total()
}

/// The penalty at the tracked point `p`, summed over the sphere obstacles.
pub fn penalty_at(problem: &Problem, p: &Vector3<f64>) -> f64 {
    problem
        .obstacles
        .iter()
        .filter_map(|o| o.sphere)
        .map(|(c, r)| {
            let d = (p - c).norm();
            if d < r + PENALTY_MARGIN_M {
                PENALTY_GAIN / (d + PENALTY_EPS_M)
            } else {
                0.0
            }
        })
        .sum()
}

/// For each sphere whose penalty is active at `p`: `(d(d)/dq, d)` with `jac` the tracked
/// point's 3xN Jacobian.
pub fn penalty_gradients(
    problem: &Problem,
    p: &Vector3<f64>,
    jac: &Matrix3xX<f64>,
) -> Vec<(Vec<f64>, f64)> {
    problem
        .obstacles
        .iter()
        .filter_map(|o| o.sphere)
        .filter_map(|(c, r)| {
            let v = p - c;
            let d = v.norm();
            (d < r + PENALTY_MARGIN_M && d > 1e-12).then(|| {
                let u = v / d;
                ((jac.transpose() * u).iter().copied().collect(), d)
            })
        })
        .collect()
}

/// First and second derivatives of `300 / (d + 1e-3)` in `d`.
pub fn penalty_derivatives(d: f64) -> (f64, f64) {
    let e = d + PENALTY_EPS_M;
    (-PENALTY_GAIN / (e * e), 2.0 * PENALTY_GAIN / (e * e * e))
}
