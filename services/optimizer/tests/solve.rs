//! The SQP solver on hand-checked subproblems, gradient checks of the linearised
//! distances, and the report's problem in both objectives, with exact checks of every
//! result (distances recomputed with the sim's geometry, limits from the model).

use zenarm_messages::{PlanObjective, SolveStatus};
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::{SqpSettings, report, solve, sqp};

fn report_problem(on_path: bool, objective: PlanObjective, safety: f64) -> (Robot, Problem) {
    let robot = Robot::panda();
    let request = report::request(on_path, objective, safety);
    let problem = Problem::from_request(&robot, &request, None).expect("problem");
    (robot, problem)
}

/// Joint position, velocity and acceleration violations of `q_0..q_T` (counts).
fn limit_violations(problem: &Problem, x: &[Vec<f64>]) -> (usize, usize, usize) {
    let dt = problem.dt;
    let tol = 1e-9;
    let mut out = (0, 0, 0);
    for (k, q) in x.iter().enumerate() {
        for (j, l) in problem.limits.iter().enumerate() {
            out.0 += usize::from(q[j] < l.lower - tol || q[j] > l.upper + tol);
            if k >= 1 {
                out.1 += usize::from((q[j] - x[k - 1][j]).abs() > l.velocity * dt + tol);
            }
            if k >= 2 {
                let a = q[j] - 2.0 * x[k - 1][j] + x[k - 2][j];
                out.2 += usize::from(a.abs() > l.acceleration * dt * dt + tol);
            }
        }
    }
    out
}

#[test]
fn the_subproblem_of_a_pure_velocity_cost_is_the_hand_computed_one() {
    let (robot, mut problem) = report_problem(false, PlanObjective::Constrained, 0.05);
    problem.weights.tracking = 0.0;
    problem.weights.velocity = 2.0;
    problem.free_start = false;
    problem.targets.truncate(2); // T = 1: one free waypoint q_1
    problem.obstacles.clear();
    let q0 = vec![0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.5];
    let mut q1 = q0.clone();
    q1[0] = 0.01;
    problem.start = q0.clone();
    let qp = sqp::build_qp(
        &robot,
        &problem,
        &[q0.clone(), q1.clone()],
        0.3,
        0.0,
        10.0,
        &SqpSettings::default(),
    );
    let dt = problem.dt;
    assert_eq!(qp.variables, 7);
    let p = qp.p.to_csc(7, 7);
    // 2 w / dt^2 on the diagonal (plus the 1e-9 proximal term), nothing else.
    assert_eq!(p.nzval.len(), 7);
    for v in &p.nzval {
        assert!((v - (2.0 * 2.0 / (dt * dt) + 1e-9)).abs() < 1e-6, "{v}");
    }
    // c = 2 w (q1 - q0) / dt^2.
    assert!((qp.c[0] - 2.0 * 2.0 * 0.01 / (dt * dt)).abs() < 1e-9);
    assert!(qp.c[1..].iter().all(|c| c.abs() < 1e-12));
    // Rows: 14 box, 14 velocity, 14 acceleration (the start at rest). The box of joint 0
    // is the trust radius; its velocity row allows v dt - 0.01.
    assert_eq!(qp.b.len(), 42);
    assert!((qp.b[0] - 0.3).abs() < 1e-12 && (qp.b[1] - 0.3).abs() < 1e-12);
    let v = problem.limits[0].velocity * dt;
    assert!((qp.b[14] - (v - 0.01)).abs() < 1e-12);
    assert!((qp.b[15] - (v + 0.01)).abs() < 1e-12);
}

#[test]
fn the_first_steps_are_smoothed_from_the_starts_velocity_and_acceleration() {
    let (robot, mut problem) = report_problem(false, PlanObjective::Constrained, 0.05);
    problem.weights.tracking = 0.0;
    problem.weights.velocity = 0.0;
    problem.weights.acceleration = 2.0;
    problem.weights.jerk = 3.0;
    problem.free_start = false;
    problem.targets.truncate(3); // T = 2
    problem.obstacles.clear();
    let q0 = vec![0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.5];
    let v0 = vec![0.3, -0.2, 0.1, 0.0, 0.5, -0.4, 0.2];
    let a0 = vec![1.0, 0.0, -2.0, 0.5, 0.0, 3.0, -1.0];
    problem.start = q0.clone();
    problem.start_velocity = Some(v0.clone());
    problem.start_acceleration = Some(a0.clone());
    let dt = problem.dt;
    // Held at q_0: the acceleration at q_0 is -v_0 / dt; the jerks at q_-1 and q_0 are
    // -(v_0 dt + a_0 dt^2) / dt^3 and v_0 / dt^2 (q_-1 = q_0 - v_0 dt, q_-2 = 2 q_-1 -
    // q_0 + a_0 dt^2); the later differences are 0.
    let held = vec![q0.clone(); 3];
    let expected: f64 = (0..7)
        .map(|j| {
            let (v, a) = (v0[j], a0[j]);
            2.0 * (v / dt).powi(2)
                + 3.0 * ((v * dt + a * dt * dt) / dt.powi(3)).powi(2)
                + 3.0 * (v / (dt * dt)).powi(2)
        })
        .sum();
    let smoothness = sqp::cost_terms(&robot, &problem, &held).smoothness;
    assert!(
        (smoothness - expected).abs() < 1e-9 * expected,
        "{smoothness} vs {expected}"
    );
    // The subproblem's linear term is the gradient of that cost (finite differences at
    // a moved trajectory), so the QP and the merit function agree on the first steps.
    let mut x = held.clone();
    x[1][0] += 0.01;
    x[2][3] -= 0.02;
    let qp = sqp::build_qp(
        &robot,
        &problem,
        &x,
        0.3,
        0.0,
        10.0,
        &SqpSettings::default(),
    );
    let h = 1e-6;
    for k in 1..=2 {
        for j in 0..7 {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[k][j] += h;
            down[k][j] -= h;
            let fd = (sqp::cost_terms(&robot, &problem, &up).smoothness
                - sqp::cost_terms(&robot, &problem, &down).smoothness)
                / (2.0 * h);
            let c = qp.c[(k - 1) * 7 + j];
            assert!(
                (c - fd).abs() < 1e-4 * fd.abs().max(1.0),
                "q_{k}[{j}]: {c} vs {fd}"
            );
        }
    }
}

#[test]
fn the_banded_interior_point_method_solves_the_subproblems_as_clarabel_does() {
    // The obstacle-on-path problem from a moving fixed start (the MPC's kind of
    // subproblem: clearance rows with slacks, velocity and acceleration rows, the
    // smoothness reaching back before the start), linearised at the iterates of a few
    // SQP iterations, where the sphere's clearance rows are active.
    let (robot, mut problem) = report_problem(true, PlanObjective::Constrained, 0.05);
    problem.free_start = false;
    problem.start = vec![0.0, -0.3, 0.0, -1.8, 0.0, 1.5, 0.785];
    problem.start_velocity = Some(vec![0.2, -0.1, 0.05, 0.1, 0.0, -0.2, 0.0]);
    problem.start_acceleration = Some(vec![0.5, 0.0, -0.5, 0.2, 0.0, 1.0, 0.0]);
    problem.weights.jerk = 1e-3;
    let clarabel = SqpSettings {
        qp_tolerance: 1e-9,
        qp_solver: zenarm_optimizer::QpSolver::Clarabel,
        ..SqpSettings::default()
    };
    let mut compared = 0;
    for iterations in [1, 3, 6] {
        problem.max_iterations = iterations;
        let x = solve(&robot, &problem, None, &clarabel).waypoints;
        for (radius, mu) in [(0.2, 1e4), (0.05, 100.0)] {
            let qp = sqp::build_qp(&robot, &problem, &x, radius, 1e-3, mu, &clarabel);
            assert!(
                qp.variables > qp.steps,
                "no clearance rows at iteration {iterations}"
            );
            let banded = zenarm_optimizer::ipm::solve(&qp, 1e-9, 50).expect("banded solve");
            let (steps, slack_cost, model) =
                sqp::solve_qp_public(&qp, &clarabel).expect("clarabel");
            let reference = model + slack_cost;
            assert!(
                (banded.objective - reference).abs() <= 1e-6 * reference.abs().max(1.0),
                "objective {} vs Clarabel's {reference}",
                banded.objective
            );
            let worst = steps
                .iter()
                .zip(&banded.x)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-5, "steps differ by up to {worst} rad");
            compared += 1;
        }
    }
    assert_eq!(compared, 6);
}

#[test]
fn linearised_distances_match_finite_differences() {
    let (robot, problem) = report_problem(true, PlanObjective::Constrained, 0.05);
    let q = vec![0.1, 0.3, -0.2, -1.8, 0.3, 1.9, 0.4];
    let pairs = sqp::distances_and_gradients(&robot, &problem, 1, &q);
    let h = 1e-6;
    let mut checked = 0;
    for (i, (d, g)) in pairs.iter().enumerate() {
        if *d > 0.5 {
            continue;
        }
        for j in 0..7 {
            let mut plus = q.clone();
            plus[j] += h;
            let mut minus = q.clone();
            minus[j] -= h;
            let dp = sqp::distances_and_gradients(&robot, &problem, 1, &plus)[i].0;
            let dm = sqp::distances_and_gradients(&robot, &problem, 1, &minus)[i].0;
            let fd = (dp - dm) / (2.0 * h);
            assert!(
                (fd - g[j]).abs() < 1e-5,
                "pair {i} joint {j}: {fd} vs {}",
                g[j]
            );
        }
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} pairs near enough to check");
}

/// An obstacle's margin (`Obstacle::margin_m`, the MPC's for a fast one) moves every
/// distance the problem measures to it by the margin, and nothing else: the gradients
/// are the same, a plan's clearance (`sqp::clearance`) is still to the surface, and its
/// violation counts the margin.
#[test]
fn an_obstacles_margin_is_kept_on_top_of_the_safety_distance() {
    let (robot, problem) = report_problem(true, PlanObjective::Constrained, 0.05);
    let mut widened = problem.clone();
    for o in &mut widened.obstacles {
        o.margin_m = 0.03;
    }
    let q = vec![0.1, 0.3, -0.2, -1.8, 0.3, 1.9, 0.4];
    let plain = sqp::distances_and_gradients(&robot, &problem, 1, &q);
    let wide = sqp::distances_and_gradients(&robot, &widened, 1, &q);
    assert_eq!(plain.len(), wide.len());
    for ((d, g), (dw, gw)) in plain.iter().zip(&wide) {
        assert!((d - 0.03 - dw).abs() < 1e-12, "{d} vs {dw}");
        assert_eq!(g, gw);
    }
    let waypoints = vec![q.clone(); 3];
    let (violation, min) = sqp::clearance(&robot, &problem, &waypoints);
    let (violation_w, min_w) = sqp::clearance(&robot, &widened, &waypoints);
    assert!((min - min_w).abs() < 1e-12, "{min} vs {min_w}");
    let expected = (0.05 + 0.03 - min).max(0.0);
    assert!(
        expected > 0.0,
        "the pose must come within the margin ({min} m)"
    );
    assert!(
        (violation_w - expected).abs() < 1e-12,
        "{violation_w} vs {expected} (without the margin {violation})"
    );
}

#[test]
fn the_reports_objective_from_zeros_ends_at_or_below_slsqps_cost() {
    let (robot, problem) = report_problem(false, PlanObjective::Report, 0.0);
    let solution = solve(&robot, &problem, None, &SqpSettings::default());
    let cost = report::report_cost(&robot, &problem, &solution.waypoints);
    assert!((cost - solution.stats.final_cost).abs() < 1e-9);
    assert!(
        cost <= 0.790,
        "report cost {cost} (SLSQP: 0.790), {:?}",
        solution.stats.status
    );
    assert_eq!(
        solution.stats.status,
        SolveStatus::Converged,
        "{}",
        solution.stats.detail
    );
    assert_eq!(limit_violations(&problem, &solution.waypoints).0, 0);
    // One history entry per iteration that produced a candidate, costs never rising.
    let h = &solution.stats.history;
    assert!(!h.is_empty());
    for pair in h.windows(2) {
        assert!(pair[1].cost <= pair[0].cost + 1e-9);
    }
}

#[test]
fn with_the_obstacle_on_the_path_every_capsule_keeps_the_safety_distance() {
    let safety = 0.05;
    let (robot, problem) = report_problem(true, PlanObjective::Constrained, safety);
    let solution = solve(&robot, &problem, None, &SqpSettings::default());
    let (violation, min) = sqp::clearance(&robot, &problem, &solution.waypoints);
    assert!(violation <= 1e-4, "violation {violation}");
    assert!(min >= safety - 1e-4, "min clearance {min}");
    assert_eq!(limit_violations(&problem, &solution.waypoints), (0, 0, 0));
    assert_ne!(
        solution.stats.status,
        SolveStatus::Infeasible,
        "{}",
        solution.stats.detail
    );
    assert_eq!(solution.tracking_errors_m.len(), 15);
}

#[test]
fn a_fixed_start_says_the_timing_is_infeasible_and_returns_a_feasible_plan() {
    let (robot, mut problem) = report_problem(false, PlanObjective::Constrained, 0.05);
    problem.free_start = false;
    // The report's zero pose is just outside joint 4's limit; the sim starts from it
    // clamped into the limits, and so does this plan.
    robot.clamp_to_limits(&mut problem.start);
    let solution = solve(&robot, &problem, None, &SqpSettings::default());
    assert!(
        solution.stats.detail.contains("timing is infeasible"),
        "{:?}: {}",
        solution.stats.status,
        solution.stats.detail
    );
    assert_eq!(limit_violations(&problem, &solution.waypoints), (0, 0, 0));
    assert_eq!(solution.waypoints[0], problem.start);
    // The first waypoint is 0.36 m from the start, 0.05 s away: it is missed.
    assert!(
        solution.tracking_errors_m[1] > 0.05,
        "{:?}",
        solution.tracking_errors_m
    );
}

/// The offline `sqp` plan of the shipped sweeping-sphere scenario, as the node solves it
/// for the scenario runner ([`zenarm_optimizer::scenario_plan::request`]): waypoints every
/// 0.05 s over 13 s, a fixed start at rest, the sphere's track, safety 0.055 m, limits
/// scaled by 0.6.
fn sweeping_sphere_plan() -> (Robot, Problem) {
    scenario_plan("front-circle-sweeping-sphere")
}

/// The offline `sqp` plan of the shipped scenario `name`, as the node solves it.
fn scenario_plan(name: &str) -> (Robot, Problem) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../config/scenarios/{name}.toml"));
    let scenario = zenarm_config::scenario::Scenario::load(&path).expect("shipped scenario");
    let robot = Robot::panda();
    let request = zenarm_optimizer::scenario_plan::request(&robot, &scenario);
    let problem = Problem::from_request(&robot, &request, None).expect("the request resolves");
    (robot, problem)
}

/// Issue 15: the sweeping sphere's offline plan stopped at the 100-iteration cap (every
/// step's exact clearance a micrometre short of its linearisation, charged at the
/// penalty 1e4: the merit ratio sat near 0.5 and the damping never fell). With the
/// clearance buffer and the second-order correction it converges, keeps the safety
/// distance asked with exact distances, and respects every limit.
#[test]
fn the_sweeping_sphere_plan_converges_instead_of_stopping_at_the_iteration_cap() {
    let (robot, problem) = sweeping_sphere_plan();
    let settings = zenarm_optimizer::serving::served_settings();
    let solution = solve(&robot, &problem, None, &settings);
    assert_eq!(
        solution.stats.status,
        SolveStatus::Converged,
        "{} iterations: {}",
        solution.stats.iterations,
        solution.stats.detail
    );
    let (violation, min) = sqp::clearance(&robot, &problem, &solution.waypoints);
    assert_eq!(violation, 0.0, "min clearance {min}");
    assert!(min >= problem.safety_distance_m, "min clearance {min}");
    assert_eq!(limit_violations(&problem, &solution.waypoints), (0, 0, 0));
    // The tracking cost of the plan before the change was 11.097 (BENCHMARKS.md).
    let tracking = sqp::cost_terms(&robot, &problem, &solution.waypoints).tracking;
    assert!(tracking < 11.2, "tracking cost {tracking}");
}

/// Session 16: where obstacles hold the flange centimetres off its target (two spheres
/// pinching the arm, a sphere on the circle), the Gauss-Newton tracking term has no
/// curvature along the arm's self-motion, which moves the flange at second order there;
/// the plans crawled and stopped at the 100-iteration cap. With the residual's convex
/// curvature near obstacles the pinch converges and the static sphere's plan tracks
/// better at the cap (tracking cost 396.6 before, 347.2 after), both keeping the safety
/// distance with exact distances and every limit.
#[test]
fn plans_held_off_their_targets_by_obstacles_converge_or_track_better() {
    let settings = zenarm_optimizer::serving::served_settings();
    for name in ["front-circle-pinch", "front-circle-static-sphere"] {
        let (robot, problem) = scenario_plan(name);
        let solution = solve(&robot, &problem, None, &settings);
        let (violation, min) = sqp::clearance(&robot, &problem, &solution.waypoints);
        assert_eq!(violation, 0.0, "{name}: min clearance {min}");
        assert_eq!(
            limit_violations(&problem, &solution.waypoints),
            (0, 0, 0),
            "{name}"
        );
        let tracking = sqp::cost_terms(&robot, &problem, &solution.waypoints).tracking;
        if name == "front-circle-pinch" {
            assert_eq!(
                solution.stats.status,
                SolveStatus::Converged,
                "{name}: {} iterations: {}",
                solution.stats.iterations,
                solution.stats.detail
            );
        } else {
            assert!(tracking < 370.0, "{name}: tracking cost {tracking}");
        }
    }
}
