//! How closely can any strategy track a scenario's task while keeping its clearance,
//! told the obstacles' whole motion? The offline SQP's best answer: the scenario's plan
//! request (`zenarm_optimizer::scenario_plan::request`) made as loose as the metrics
//! allow (tracking alone, a 1e-6 acceleration weight left to keep the problem well posed;
//! the full velocity and acceleration limits, no joint margin; the clearance asked is the
//! scenario's safety distance less the 2 mm the issue's figure allows), solved to
//! convergence (up to 400 iterations), beside the served plan (the `sqp` strategy's
//! request). For each, the RMS of the waypoints' flange error over the waypoints the
//! metrics' `tracking_rms_free_m` counts (t >= `metrics_from_s`, the target farther than
//! the safety distance plus the largest capsule radius from every obstacle at t).
//!
//! A local optimum of the plan's waypoints (0.05 s apart), not a proof: a lower bound
//! only as far as the SQP finds the best plan. Release build:
//!
//! ```text
//! cargo run --release -p zenarm-optimizer --example tracking_bound -- config/scenarios/front-circle-*.toml
//! ```

use std::path::PathBuf;
use std::time::Instant;

use zenarm_config::scenario::Scenario;
use zenarm_geometry::{PosedObstacle, wire_shape};
use zenarm_messages::{PlanRequest, PlanWeights, Pose};
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::scenario_plan;
use zenarm_optimizer::serving::served_settings;
use zenarm_optimizer::solve;

/// The figure's allowance under the safety distance, m.
const CLEARANCE_ALLOWANCE_M: f64 = 0.002;

fn main() -> anyhow::Result<()> {
    let robot = Robot::panda();
    let largest_radius = robot
        .capsules()
        .iter()
        .map(|c| c.radius)
        .fold(0.0, f64::max);
    println!(
        "| scenario | plan | status, iterations, solve s | tracking RMS free over the plan's waypoints, mm | free waypoints |"
    );
    println!("|---|---|---|---|---|");
    for path in std::env::args().skip(1).map(PathBuf::from) {
        let scenario = Scenario::load(&path)?;
        let served = scenario_plan::request(&robot, &scenario);
        let mut loose = served.clone();
        loose.weights = PlanWeights {
            tracking: served.weights.tracking,
            velocity: 0.0,
            acceleration: 1e-6,
            jerk: 0.0,
        };
        loose.limit_scale = 1.0;
        loose.joint_margin_rad = 0.0;
        loose.safety_distance_m = scenario.safety_distance_m - CLEARANCE_ALLOWANCE_M;
        loose.max_iterations = 400;
        for (label, request) in [("served", &served), ("loosest", &loose)] {
            let (status, rms, free) =
                solve_and_measure(&robot, &scenario, request, largest_radius)?;
            println!(
                "| {} | {label} | {status} | {:.2} | {free} |",
                scenario.name,
                rms * 1e3
            );
        }
    }
    Ok(())
}

fn solve_and_measure(
    robot: &Robot,
    scenario: &Scenario,
    request: &PlanRequest,
    largest_radius: f64,
) -> anyhow::Result<(String, f64, usize)> {
    let problem = Problem::from_request(robot, request, None)?;
    let started = Instant::now();
    let solution = solve(robot, &problem, None, &served_settings());
    let seconds = started.elapsed().as_secs_f64();
    let margin = scenario.safety_distance_m + largest_radius;
    let mut obstacles: Vec<PosedObstacle> = scenario
        .obstacles
        .iter()
        .map(|o| PosedObstacle::new(&Pose::at(o.motion.position(0.0)), &wire_shape(&o.shape)))
        .collect();
    let mut squares = 0.0;
    let mut free = 0;
    for (k, e) in solution.tracking_errors_m.iter().enumerate() {
        let t = k as f64 * request.dt_s;
        if t < scenario.metrics_from_s || t > scenario.duration_s {
            continue;
        }
        let target = scenario.task.target(t);
        let clear = obstacles.iter_mut().zip(&scenario.obstacles).all(|(p, o)| {
            p.set_pose(&Pose::at(o.motion.position(t)));
            p.point_distance(&target) > margin
        });
        if clear {
            squares += e * e;
            free += 1;
        }
    }
    let status = format!(
        "{:?}, {}, {seconds:.1}",
        solution.stats.status, solution.stats.iterations
    );
    Ok((status, (squares / free.max(1) as f64).sqrt(), free))
}
