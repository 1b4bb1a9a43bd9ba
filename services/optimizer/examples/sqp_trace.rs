//! The offline plan of a scenario, iteration by iteration: the served request
//! (`zenarm_optimizer::scenario_plan::request`, the `sqp` strategy's) solved with the
//! served settings twice, from the default initial guess (the start repeated) and from
//! a position-IK seed (each waypoint's target solved by damped least squares,
//! warm-started from the previous waypoint's answer, blended in from the start over the
//! first `RAMP_S` seconds by a quintic smoothstep so that the seed starts at rest). For
//! each: the status, iterations, cost and solve time; with `TRACE` set, every
//! iteration's cost, its tracking and smoothness parts, the largest clearance
//! violation, the accepted step's largest joint change and the trust radius. `MAXIT`
//! overrides the request's iteration cap. Release build:
//!
//! ```text
//! TRACE=1 cargo run --release -p zenarm-optimizer --example sqp_trace -- config/scenarios/front-circle-static-sphere.toml [RAMP_S]
//! ```

use std::path::PathBuf;
use std::time::Instant;

use zenarm_config::scenario::Scenario;
use zenarm_model::{IkError, IkOptions, Robot};
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::scenario_plan;
use zenarm_optimizer::serving::served_settings;
use zenarm_optimizer::solve;

fn main() -> anyhow::Result<()> {
    let robot = Robot::panda();
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(
        args.next()
            .ok_or_else(|| anyhow::anyhow!("usage: sqp_trace SCENARIO.toml [RAMP_S]"))?,
    );
    let ramp_s: f64 = args.next().map_or(Ok(1.0), |s| s.parse())?;
    let scenario = Scenario::load(&path)?;
    let request = scenario_plan::request(&robot, &scenario);
    let mut problem = Problem::from_request(&robot, &request, None)?;
    if let Ok(cap) = std::env::var("MAXIT") {
        problem.max_iterations = cap.parse()?;
    }
    let trace = std::env::var_os("TRACE").is_some();
    for seeded in [false, true] {
        let initial = if seeded {
            Some(ik_seed(&robot, &problem, ramp_s)?)
        } else {
            None
        };
        let started = Instant::now();
        let solution = solve(&robot, &problem, initial.as_deref(), &served_settings());
        let seconds = started.elapsed().as_secs_f64();
        let stats = &solution.stats;
        println!(
            "{}: {:?}, {} iterations, cost {:.4}, {seconds:.2} s, min clearance {:.4} m; {}",
            if seeded { "IK seed" } else { "start repeated" },
            stats.status,
            stats.iterations,
            stats.final_cost,
            stats.min_clearance_m,
            stats.detail
        );
        if trace {
            for (i, h) in stats.history.iter().enumerate() {
                println!(
                    "  {:3} cost {:.4} tracking {:.4} smoothness {:.4} violation {:.2e} step {:.4} radius {:.4}",
                    i + 1,
                    h.cost,
                    h.tracking_cost,
                    h.smoothness_cost,
                    h.max_violation,
                    h.step_norm,
                    h.trust_radius
                );
            }
        }
    }
    Ok(())
}

/// Each waypoint's target by position IK from the previous answer, blended from the
/// start over the first `ramp_s` s (a quintic smoothstep: at rest at the start).
fn ik_seed(robot: &Robot, problem: &Problem, ramp_s: f64) -> anyhow::Result<Vec<Vec<f64>>> {
    let options = IkOptions {
        tolerance_m: 1e-5,
        max_iterations: 200,
        ..IkOptions::default()
    };
    let mut q = problem.start.clone();
    let mut seed = Vec::with_capacity(problem.targets.len());
    for (k, target) in problem.targets.iter().enumerate() {
        q = match robot.position_ik(target, &q, &options) {
            Ok(solution) => solution.q,
            Err(IkError::NotConverged { best_q, .. }) => best_q,
            Err(e) => return Err(e.into()),
        };
        let x = (k as f64 * problem.dt / ramp_s).min(1.0);
        let s = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        seed.push(
            problem
                .start
                .iter()
                .zip(&q)
                .map(|(a, b)| a + s * (b - a))
                .collect(),
        );
    }
    Ok(seed)
}
