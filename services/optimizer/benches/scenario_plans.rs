//! The offline `sqp` plans of the shipped scenarios, exactly as the optimizer node solves
//! them for the scenario runner: the request of [`zenarm_optimizer::scenario_plan`]
//! (waypoints every 0.05 s over the duration plus 1 s, a fixed start at rest, weights
//! tracking 1000 / velocity 0 / acceleration 0.02 / jerk 1e-4, the safety distance plus
//! 5 mm, the obstacles' tracks, the velocity and acceleration limits scaled by 0.6 and the
//! position limits 0.02 rad inside, 100 iterations at most), resolved by
//! `Problem::from_request` and solved with the node's `served_settings` (penalty 1e4,
//! tolerance 1e-6, the convex residual curvature near obstacles above 0.02 m).
//!
//! First one solve per scenario, printed: status, iterations, time, final cost, tracking
//! cost and the plan's exact minimum clearance against the safety distance asked. Then
//! each plan timed by criterion (10 samples).
//!
//! ```text
//! cargo bench -p zenarm-optimizer --bench scenario_plans
//! cargo bench -p zenarm-optimizer --bench scenario_plans -- summary-only   # the table only
//! SCENARIO_PLANS_BASELINE=1 cargo bench -p zenarm-optimizer --bench scenario_plans -- summary-only
//! SCENARIO_PLANS_GAUSS_NEWTON=1 cargo bench -p zenarm-optimizer --bench scenario_plans -- summary-only
//! ```
//!
//! `SCENARIO_PLANS_BASELINE` (any value) adds the same table with the SQP's settings
//! before issue 15 (Clarabel subproblems, no clearance buffer, no second-order
//! correction, Gauss-Newton tracking everywhere), solved in the same run: the same
//! figures as the code before the change gave (checked once against it, 2026-12-16).
//! `SCENARIO_PLANS_GAUSS_NEWTON` adds the table with the Gauss-Newton tracking term near
//! obstacles too (`obstacle_curvature_residual_m` infinite: the served plans before
//! session 16, bit-identical to them).

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use zenarm_config::scenario::Scenario;
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::scenario_plan;
use zenarm_optimizer::serving::served_settings;
use zenarm_optimizer::sqp::cost_terms;
use zenarm_optimizer::{QpSolver, SqpSettings, solve};

/// The shipped scenarios (`config/scenarios/`).
const SCENARIOS: [&str; 10] = [
    "front-circle-dropping-sphere",
    "front-circle-free",
    "front-circle-late-drop",
    "front-circle-pinch",
    "front-circle-start-inside-margin",
    "front-circle-static-sphere",
    "front-circle-sweeping-sphere",
    "front-circle-unannounced-near-base",
    "front-circle-unannounced-sphere",
    "report-helicopter-tree",
];

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(format!("{name}.toml"))
}

/// The problem the node solves for the scenario runner's `sqp` request.
fn problem(robot: &Robot, scenario: &Scenario) -> Problem {
    Problem::from_request(robot, &scenario_plan::request(robot, scenario), None)
        .expect("a scenario's request resolves")
}

/// The node's settings for a served plan.
fn settings() -> SqpSettings {
    served_settings()
}

/// The node's settings with the SQP as it was before the banded default, the clearance
/// buffer, the second-order correction and the far-residual curvature (issue 15): the
/// baseline printed in the same run.
fn previous_settings() -> SqpSettings {
    SqpSettings {
        qp_solver: QpSolver::Clarabel,
        clearance_buffer_m: 0.0,
        second_order_correction: false,
        exact_curvature_residual_m: f64::INFINITY,
        obstacle_curvature_residual_m: f64::INFINITY,
        ..settings()
    }
}

/// The node's settings with the Gauss-Newton tracking term near obstacles, as before
/// session 16: the baseline `SCENARIO_PLANS_GAUSS_NEWTON` prints in the same run.
fn gauss_newton_settings() -> SqpSettings {
    SqpSettings {
        obstacle_curvature_residual_m: f64::INFINITY,
        ..settings()
    }
}

/// Prints one table row per scenario: the plan's figures with `settings`.
fn summary(robot: &Robot, problems: &[(&str, Problem)], settings: &SqpSettings, label: &str) {
    eprintln!("{label}");
    eprintln!(
        "| scenario | status | iterations | solve, s | final cost | tracking cost | exact min clearance, mm (asked) | fallbacks |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|");
    for (name, problem) in problems {
        let started = Instant::now();
        let s = solve(robot, problem, None, settings);
        let elapsed = started.elapsed().as_secs_f64();
        let terms = cost_terms(robot, problem, &s.waypoints);
        let clearance = if problem.obstacles.is_empty() {
            "-".to_string()
        } else {
            format!("{:.3}", 1e3 * s.stats.min_clearance_m)
        };
        eprintln!(
            "| {name} | {:?} | {} | {elapsed:.3} | {:.4} | {:.4} | {clearance} ({:.1}) | {} |",
            s.stats.status,
            s.stats.iterations,
            s.stats.final_cost,
            terms.tracking,
            1e3 * problem.safety_distance_m,
            s.stats.banded_fallbacks,
        );
    }
}

fn bench(c: &mut Criterion) {
    let robot = Robot::panda();
    let settings = settings();
    let problems: Vec<(&str, Problem)> = SCENARIOS
        .iter()
        .map(|name| {
            let scenario = Scenario::load(&scenario_path(name)).expect("shipped scenario");
            (*name, problem(&robot, &scenario))
        })
        .collect();
    summary(
        &robot,
        &problems,
        &settings,
        "the node's request and settings:",
    );
    if std::env::var_os("SCENARIO_PLANS_BASELINE").is_some() {
        summary(
            &robot,
            &problems,
            &previous_settings(),
            "the same plans with the SQP before issue 15:",
        );
    }
    if std::env::var_os("SCENARIO_PLANS_GAUSS_NEWTON").is_some() {
        summary(
            &robot,
            &problems,
            &gauss_newton_settings(),
            "the same plans with the Gauss-Newton tracking term near obstacles (before session 16):",
        );
    }
    let mut group = c.benchmark_group("scenario_plan");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(5));
    for (name, problem) in &problems {
        group.bench_function(*name, |b| {
            b.iter(|| black_box(solve(&robot, problem, None, &settings)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
