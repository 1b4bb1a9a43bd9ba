//! Issue 16, item 5: a `PlanRequest` could ask for 99,999 steps, u32::MAX iterations and
//! 1024 obstacles of 16 parts, and the SQP had no time budget, so one request held the
//! node for as long as it liked. Expected: the server's caps (`[optimizer]`
//! `max_plan_steps`, `max_plan_iterations`, `max_plan_obstacle_parts`,
//! `max_pending_plans`) refuse such a request at once with a `Failed` reply naming the
//! cap; a request in bounds becomes a job whose budget is the server's `max_solve_s`
//! (or the request's, when shorter); a solve whose budget runs out stops at its last
//! iterate with the status `IterationLimit` and a detail that says so. Driven through
//! the cores; the budget's clock is a scripted `stop` closure, never the wall clock.

use zenarm_config::Config;
use zenarm_messages::{
    ObstacleState, PlanObjective, PlanObstacles, PlanRequest, PlanTask, PlanWeights, Pose,
    Primitive, Shape, ShapePart, SolveStatus, TimedWaypoint, WorldSnapshot, encode,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::serving::PlanLimits;
use zenarm_optimizer::sqp::{BUDGET_DETAIL, solve_until};
use zenarm_optimizer::{Inbound, OptimizerCore, Output, Problem};

fn ready_flange() -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
    ObstacleState {
        id: id.into(),
        pose: Pose::at(p),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    }
}

/// A 16-part compound far from the arm.
fn tree(id: &str) -> ObstacleState {
    let part = ShapePart {
        offset: Pose::at([0.0, 0.0, 0.0]),
        shape: Primitive::Sphere { radius_m: 0.02 },
    };
    ObstacleState {
        id: id.into(),
        pose: Pose::at([0.0, 2.0, 0.3]),
        shape: Shape::Compound(vec![part; 16]),
    }
}

/// The flange from the ready pose 5 cm up, `steps` steps of 0.05 s.
fn request(steps: u32, max_iterations: u32, obstacles: PlanObstacles) -> PlanRequest {
    let start = ready_flange();
    PlanRequest {
        start: PANDA_READY.to_vec(),
        free_start: false,
        task: PlanTask::Waypoints(vec![
            TimedWaypoint {
                time_s: 0.0,
                position: start,
            },
            TimedWaypoint {
                time_s: 0.5,
                position: [start[0], start[1] + 0.1, start[2] + 0.05],
            },
        ]),
        steps,
        dt_s: 0.05,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: 0.05,
        obstacles,
        objective: PlanObjective::Constrained,
        max_iterations,
        obstacle_tracks: Vec::new(),
        limit_scale: 1.0,
        joint_margin_rad: 0.0,
        max_solve_s: 0.0,
    }
}

fn core() -> OptimizerCore<u32> {
    OptimizerCore::new(Robot::panda(), &Config::default())
}

fn given(obstacles: Vec<ObstacleState>) -> PlanObstacles {
    PlanObstacles::Given(obstacles)
}

/// The refusal `core` answers `request` with at once (a panic if it is anything else).
fn refusal(core: &mut OptimizerCore<u32>, request: &PlanRequest) -> String {
    match core.handle(Inbound::Plan {
        payload: encode(request),
        reply_to: 1,
    }) {
        Output::Reply { trajectory, .. } => {
            assert_eq!(trajectory.stats.status, SolveStatus::Failed);
            assert!(trajectory.waypoints.is_empty());
            trajectory.stats.detail
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn requests_beyond_the_caps_are_refused_naming_the_cap() {
    let mut core = core();
    let steps = refusal(&mut core, &request(99_999, 30, given(Vec::new())));
    assert!(
        steps.contains("99999 steps") && steps.contains("optimizer.max_plan_steps"),
        "{steps}"
    );
    let iterations = refusal(&mut core, &request(10, u32::MAX, given(Vec::new())));
    assert!(
        iterations.contains("optimizer.max_plan_iterations"),
        "{iterations}"
    );
    let forest: Vec<ObstacleState> = (0..1024).map(|i| tree(&format!("t{i}"))).collect();
    let parts = refusal(&mut core, &request(10, 30, given(forest.clone())));
    assert!(
        parts.contains("16384 parts") && parts.contains("optimizer.max_plan_obstacle_parts"),
        "{parts}"
    );
    // Obstacles from the sim: counted once the sim's world is known.
    let ask = core.handle(Inbound::Plan {
        payload: encode(&request(10, 30, PlanObstacles::FromSim)),
        reply_to: 2,
    });
    assert!(matches!(ask, Output::NeedSnapshot));
    let world = WorldSnapshot {
        tick: 0,
        sim_time_s: 0.0,
        dt_s: 1.0 / 240.0,
        paused: false,
        lockstep: true,
        active_source: "optimizer".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles: forest,
    };
    let Output::Reply { to, trajectory } = core.snapshot(Some(&world)) else {
        panic!("refused after the snapshot")
    };
    assert_eq!(to, 2);
    assert_eq!(trajectory.stats.status, SolveStatus::Failed);
    assert!(
        trajectory
            .stats
            .detail
            .contains("optimizer.max_plan_obstacle_parts")
    );
    assert_eq!(core.serving().plans(), 0, "nothing solved");
    assert_eq!(core.serving().in_flight(), 0);
}

#[test]
fn requests_in_bounds_become_jobs_and_too_many_at_once_are_refused_as_busy() {
    let mut config = Config::default();
    config.optimizer.max_pending_plans = 2;
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config);
    // At the caps: in bounds (16 trees of 16 parts = 256 parts).
    let forest: Vec<ObstacleState> = (0..16).map(|i| tree(&format!("t{i}"))).collect();
    let mut jobs = Vec::new();
    for i in 0..2 {
        let out = core.handle(Inbound::Plan {
            payload: encode(&request(2000, 1000, given(forest.clone()))),
            reply_to: i,
        });
        let Output::Solve(job) = out else {
            panic!("a job, got {out:?}")
        };
        assert_eq!(job.budget_s(), 60.0, "the server's max_solve_s");
        jobs.push(job);
    }
    let busy = refusal(&mut core, &request(10, 30, given(Vec::new())));
    assert!(
        busy.contains("busy") && busy.contains("optimizer.max_pending_plans"),
        "{busy}"
    );
    // One job back (stopped at once: its budget ran out): room for one more.
    let job = jobs.pop().expect("a job");
    let solved = job.run(&Robot::panda(), &mut || true);
    assert!(matches!(
        core.handle(Inbound::Solved(Box::new(solved))),
        Output::Reply { to: 1, .. }
    ));
    let mut shorter = request(10, 30, given(vec![ball("b", [0.0, 0.8, 0.3])]));
    shorter.max_solve_s = 0.5;
    let Output::Solve(job) = core.handle(Inbound::Plan {
        payload: encode(&shorter),
        reply_to: 3,
    }) else {
        panic!("a job")
    };
    assert_eq!(job.budget_s(), 0.5, "a request may shorten the budget");
    let mut longer = shorter.clone();
    longer.max_solve_s = 1e6;
    assert_eq!(
        PlanLimits::from_config(&config.optimizer).budget_s(&longer),
        60.0,
        "never lengthen it"
    );
}

/// The solve-time budget: `stop` says it ran out after the third iteration, so the solve
/// of a problem asking 1000 iterations ends there, its last iterate returned with the
/// status `IterationLimit` and the detail saying so; a budget that never runs out
/// lets the same solve go on (more iterations).
#[test]
fn a_budget_that_runs_out_stops_the_solve_with_iteration_limit() {
    let robot = Robot::panda();
    let start = ready_flange();
    let mut req = request(
        200,
        1000,
        given(vec![ball("b", [start[0], start[1] + 0.05, start[2] + 0.1])]),
    );
    req.task = PlanTask::Circle {
        centre: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        angular_speed_rad_s: 3.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: 0.0,
    };
    let problem = Problem::from_request(&robot, &req, None).expect("a problem");
    let settings = zenarm_optimizer::serving::served_settings();
    let mut asked = 0;
    let solution = solve_until(&robot, &problem, None, &settings, &mut || {
        asked += 1;
        asked >= 3
    });
    assert_eq!(solution.stats.iterations, 3);
    assert!(
        matches!(
            solution.stats.status,
            SolveStatus::IterationLimit | SolveStatus::Infeasible
        ),
        "{:?}",
        solution.stats.status
    );
    assert!(
        solution.stats.detail.contains(BUDGET_DETAIL),
        "{}",
        solution.stats.detail
    );
    assert_eq!(solution.waypoints.len(), 201, "the last iterate is a plan");
    let free = solve_until(&robot, &problem, None, &settings, &mut || false);
    assert!(free.stats.iterations > 3, "{}", free.stats.iterations);
    assert!(!free.stats.detail.contains(BUDGET_DETAIL));

    // The report's objective (projected Newton) stops the same way.
    let mut report = req.clone();
    report.objective = PlanObjective::Report;
    report.free_start = true;
    let problem = Problem::from_request(&robot, &report, None).expect("a problem");
    let solution = solve_until(&robot, &problem, None, &settings, &mut || true);
    assert_eq!(solution.stats.iterations, 1);
    assert_eq!(solution.stats.status, SolveStatus::IterationLimit);
    assert!(solution.stats.detail.contains(BUDGET_DETAIL));
}
