//! The report's problem (15 waypoints, dt 0.05 s, circle r 0.25 m at z 0.6 m) solved
//! from SLSQP's initial guess (all zeros): in the report's objective (target: median
//! <= 5 ms; SLSQP takes 18.5 s here) and in zenarm's constrained objective with the
//! obstacle on the path.
//!
//! ```text
//! cargo bench -p zenarm-optimizer --bench solve
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use zenarm_messages::PlanObjective;
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::{SqpSettings, report, solve, solve_sqp};

fn bench(c: &mut Criterion) {
    let robot = Robot::panda();
    let settings = SqpSettings::default();
    for (name, on_path, objective) in [
        (
            "report_problem_report_objective",
            false,
            PlanObjective::Report,
        ),
        (
            "report_problem_obstacle_on_path_constrained",
            true,
            PlanObjective::Constrained,
        ),
    ] {
        let problem =
            Problem::from_request(&robot, &report::request(on_path, objective, 0.05), None)
                .expect("problem");
        let s = solve(&robot, &problem, None, &settings);
        eprintln!(
            "{name}: {:?}, {} iterations, cost {:.4}, report cost {:.4}, min clearance {:.4} m",
            s.stats.status,
            s.stats.iterations,
            s.stats.final_cost,
            report::report_cost(&robot, &problem, &s.waypoints),
            s.stats.min_clearance_m
        );
        c.bench_function(name, |b| {
            b.iter(|| black_box(solve(&robot, &problem, None, &settings)))
        });
        if objective == PlanObjective::Report {
            // The baseline in the same run: the general SQP loop (a Clarabel QP per
            // iteration) on the same problem.
            let s = solve_sqp(&robot, &problem, None, &settings);
            eprintln!(
                "{name} by SQP on Clarabel: {:?}, {} iterations, cost {:.4}",
                s.stats.status, s.stats.iterations, s.stats.final_cost
            );
            c.bench_function(&format!("{name}_sqp_clarabel_baseline"), |b| {
                b.iter(|| black_box(solve_sqp(&robot, &problem, None, &settings)))
            });
        }
    }
}

criterion_group!(benches, bench);

/// One receding-horizon solve (horizon 20, dt 0.05 s, one SQP iteration, warm-started)
/// along the front circle with a sphere on the path; then 2,400 consecutive re-solves, one
/// every 240 Hz tick (10 s, past the sphere), states taken from the plan itself, timed
/// one by one for the tail.
fn mpc(c: &mut Criterion) {
    use zenarm_config::scenario::Task;
    use zenarm_messages::{ObstacleState, Pose, Primitive, Shape};
    use zenarm_optimizer::{Mpc, MpcSettings, Obstacle, QpSolver};
    let robot = Robot::panda();
    let task = Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    };
    let sphere = Obstacle::from_state(&ObstacleState {
        id: "ball".into(),
        pose: Pose::at([0.6, 0.0, 0.5]),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    });
    let q0 = zenarm_model::PANDA_READY.to_vec();
    // 2,400 consecutive re-solves along the circle, timed one by one, with the default
    // settings (the banded interior-point method) and, in the same run, with Clarabel as
    // the MPC used it before and with Clarabel's own defaults (the baselines).
    let run = |settings: MpcSettings| {
        let mut mpc = Mpc::new(robot.clone(), settings);
        let (mut q, mut qd) = (q0.clone(), vec![0.0; 7]);
        let period = 1.0 / 240.0;
        let mut us = Vec::new();
        // Subproblems the banded solver handed to Clarabel, over the 2,400 re-solves.
        let mut fallbacks = 0u32;
        for i in 0..2400 {
            let t = i as f64 * period;
            let started = std::time::Instant::now();
            let stats = black_box(mpc.solve(t, &q, &qd, &task, vec![sphere.clone()]));
            fallbacks += stats.banded_fallbacks;
            us.push(started.elapsed().as_secs_f64() * 1e3);
            (q, qd) = mpc.sample(t + period).expect("plan");
        }
        us.sort_by(f64::total_cmp);
        let at = |p: f64| us[((p * us.len() as f64).ceil() as usize).clamp(1, us.len()) - 1];
        (mpc, q, qd, at(0.5), at(0.99), at(1.0), fallbacks)
    };
    let clarabel = MpcSettings {
        qp_solver: QpSolver::Clarabel,
        ..MpcSettings::default()
    };
    let clarabel_defaults = MpcSettings {
        qp_solver: QpSolver::Clarabel,
        qp_refinement_passes: 10,
        qp_equilibration: true,
        ..MpcSettings::default()
    };
    for (name, settings) in [
        ("default (banded interior point)", MpcSettings::default()),
        ("Clarabel (1 refinement pass, no equilibration)", clarabel),
        (
            "Clarabel's defaults (10 refinement passes, equilibrated)",
            clarabel_defaults,
        ),
    ] {
        let (.., p50, p99, max, fallbacks) = run(settings);
        eprintln!(
            "mpc re-solve, {name}, 2400 along the circle (10 s): p50 {p50:.2} ms, p99 {p99:.2} ms, max {max:.2} ms; {fallbacks} subproblems handed to Clarabel"
        );
    }
    let (mut mpc, q, qd, ..) = run(MpcSettings::default());
    c.bench_function("mpc_horizon_20_resolve", |b| {
        b.iter(|| black_box(mpc.solve(10.0, &q, &qd, &task, vec![sphere.clone()])))
    });
}

criterion_group!(mpc_benches, mpc);
criterion_main!(benches, mpc_benches);
