//! `zenarm plan --report-problem`: the report's trajectory problem solved by zenarm's
//! SQP, locally (no network), with one flat JSON object of results.
//!
//! ```text
//! zenarm plan --report-problem                                  # the report's objective
//! zenarm plan --report-problem --objective default --obstacle-on-path --json plan.json
//! zenarm plan --report-problem --objective default --fixed-start   # honest about timing
//! ```

use std::time::Instant;

use zenarm_messages::{PlanObjective, SolveStatus};
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::{SqpSettings, report, solve, sqp};

/// Solves the report's problem and returns the metrics object.
pub fn report_problem(
    robot: &Robot,
    obstacle_on_path: bool,
    objective: PlanObjective,
    fixed_start: bool,
    safety_distance_m: f64,
) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    let request = report::request(obstacle_on_path, objective, safety_distance_m);
    let mut problem = Problem::from_request(robot, &request, None)?;
    if fixed_start {
        problem.free_start = false;
        // The report's zero pose is just outside joint 4's limit: start from it clamped
        // into the limits, as the sim does.
        robot.clamp_to_limits(&mut problem.start);
    }
    let started = Instant::now();
    let solution = solve(robot, &problem, None, &SqpSettings::default());
    let solve_ms = started.elapsed().as_secs_f64() * 1e3;
    let x = &solution.waypoints;
    let dt = problem.dt;
    let tol = 1e-9;
    let (mut joint, mut velocity, mut acceleration) = (0u64, 0u64, 0u64);
    for (k, q) in x.iter().enumerate() {
        for (j, l) in problem.limits.iter().enumerate() {
            if k >= problem.first_free() {
                joint += u64::from(q[j] < l.lower - tol || q[j] > l.upper + tol);
            }
            if k >= 1 {
                velocity += u64::from((q[j] - x[k - 1][j]).abs() > l.velocity * dt + tol);
            }
            if k >= 2 {
                let a = q[j] - 2.0 * x[k - 1][j] + x[k - 2][j];
                acceleration += u64::from(a.abs() > l.acceleration * dt * dt + tol);
            }
        }
    }
    let (_, min_clearance) = sqp::clearance(robot, &problem, x);
    let errors = &solution.tracking_errors_m[problem.first_free()..];
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
    let status = match solution.stats.status {
        SolveStatus::Converged => "converged",
        SolveStatus::Infeasible => "infeasible",
        SolveStatus::IterationLimit => "iteration_limit",
        _ => "failed",
    };
    let mut m = serde_json::Map::new();
    let num = |v: f64| serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, Into::into);
    m.insert(
        "objective".into(),
        match objective {
            PlanObjective::Report => "report",
            _ => "default",
        }
        .into(),
    );
    m.insert("obstacle_on_path".into(), obstacle_on_path.into());
    m.insert("fixed_start".into(), fixed_start.into());
    m.insert("status".into(), status.into());
    m.insert("detail".into(), solution.stats.detail.clone().into());
    m.insert("iterations".into(), solution.stats.iterations.into());
    m.insert("solve_ms".into(), num(solve_ms));
    m.insert("final_cost".into(), num(solution.stats.final_cost));
    m.insert(
        "report_cost".into(),
        num(report::report_cost(robot, &problem, x)),
    );
    m.insert("safety_distance_m".into(), num(problem.safety_distance_m));
    m.insert("min_clearance_m".into(), num(min_clearance));
    m.insert("joint_limit_violations".into(), joint.into());
    m.insert("velocity_limit_violations".into(), velocity.into());
    m.insert("acceleration_limit_violations".into(), acceleration.into());
    m.insert(
        "tracking_max_m".into(),
        num(errors.iter().copied().fold(0.0, f64::max)),
    );
    m.insert("tracking_rms_m".into(), num(rms));
    m.insert(
        "tracking_errors_m".into(),
        solution.tracking_errors_m.iter().map(|&e| num(e)).collect(),
    );
    m.insert(
        "cost_history".into(),
        solution.stats.history.iter().map(|h| num(h.cost)).collect(),
    );
    Ok(m)
}
