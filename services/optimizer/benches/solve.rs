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
use zenarm_optimizer::{SqpSettings, report, solve};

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
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
