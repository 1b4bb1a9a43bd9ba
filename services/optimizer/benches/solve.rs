//! The report's problem (15 waypoints, dt 0.05 s, circle r 0.25 m at z 0.6 m) solved
//! from SLSQP's initial guess (all zeros): in the report's objective (target: median
//! <= 5 ms; SLSQP takes 18.5 s here) and in zenarm's constrained objective with the
//! obstacle on the path.
//!
//! Then the MPC's re-solves along the front circle, and the hybrid planner's re-plans
//! over a 3 s horizon along the front-circle scenarios with a sphere as sensed
//! (`hybrid`, below).
//!
//! ```text
//! cargo bench -p zenarm-optimizer --bench solve
//! cargo bench -p zenarm-optimizer --bench solve -- hybrid   # the hybrid planner only
//! ```
//!
//! A filter on the command line (criterion's) also skips the hand-timed runs of the
//! groups it does not name.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use zenarm_messages::PlanObjective;
use zenarm_model::Robot;
use zenarm_optimizer::problem::Problem;
use zenarm_optimizer::{SqpSettings, report, solve, solve_sqp};

fn bench(c: &mut Criterion) {
    if !wanted("report_problem") {
        return;
    }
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

/// Whether a group's hand-timed runs are wanted: no filter given, or one that the
/// group's name contains (criterion filters only its own benchmarks).
fn wanted(group: &str) -> bool {
    let filters: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    filters.is_empty() || filters.iter().any(|f| group.contains(f.as_str()))
}

/// One receding-horizon solve (horizon 20, dt 0.05 s, one SQP iteration, warm-started)
/// along the front circle with a sphere on the path; then 2,400 consecutive re-solves, one
/// every 240 Hz tick (10 s, past the sphere), states taken from the plan itself, timed
/// one by one for the tail.
fn mpc(c: &mut Criterion) {
    if !wanted("mpc_horizon_20_resolve") {
        return;
    }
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

/// The hybrid planner along a scenario: the scenario's obstacles as the sim would report
/// them (a snapshot every 0.05 s, their velocity estimated and predicted by the core),
/// the arm following the plans exactly (each state sampled from the newest plan already
/// started), every re-plan run as the realtime node runs it (the core's job) and timed.
mod hybrid {
    use std::path::Path;
    use std::time::Instant;

    use zenarm_config::optimizer::HybridConfig;
    use zenarm_config::scenario::Scenario;
    use zenarm_geometry::wire_shape as shape;
    use zenarm_messages::{
        JointState, ObstacleState, PlannedTrajectory, Pose, Primitive, Shape, WorldSnapshot,
    };
    use zenarm_model::Robot;
    use zenarm_optimizer::{HybridAnswer, HybridCore, HybridSettings, PlanJob};

    /// The shipped front-circle scenarios' names (`config/scenarios/front-circle-*`),
    /// sorted.
    pub fn front_circle() -> Vec<String> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("config/scenarios")
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let stem = name.strip_suffix(".toml")?;
                stem.starts_with("front-circle-").then(|| stem.to_owned())
            })
            .collect();
        names.sort();
        names
    }

    /// The scenario file `config/scenarios/<name>.toml`.
    pub fn scenario(name: &str) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios")
            .join(format!("{name}.toml"));
        Scenario::load(&path).expect("a shipped scenario")
    }

    fn world(scenario: &Scenario, tick: u64, t: f64) -> WorldSnapshot {
        WorldSnapshot {
            tick,
            sim_time_s: t,
            dt_s: 1.0 / 240.0,
            paused: false,
            lockstep: true,
            active_source: "hybrid".into(),
            link_names: Vec::new(),
            q: Vec::new(),
            capsules: Vec::new(),
            obstacles: scenario
                .obstacles
                .iter()
                .map(|o| ObstacleState {
                    id: o.id.clone(),
                    pose: Pose::at(o.motion.position(t)),
                    shape: shape(&o.shape),
                })
                .collect(),
        }
    }

    /// What a run gave: the warm re-plans' times (ms), the cold plan's, the flange's
    /// error against the task along the plans as followed, from the scenario's
    /// `metrics_from_s` (m: every tick's, and the free ticks', whose target is farther
    /// than the safety distance plus the largest capsule radius from every sphere), the
    /// plans' smallest clearance (m), the largest hand-over jumps (rad, rad/s) and the
    /// last job (for criterion).
    pub struct Run {
        pub warm_ms: Vec<f64>,
        pub cold_ms: f64,
        pub errors_m: Vec<f64>,
        pub free_errors_m: Vec<f64>,
        /// The joint positions along the plans as followed, every tick after the first.
        pub q: Vec<Vec<f64>>,
        pub min_clearance_m: f64,
        /// Plans taken, and of those how many ended `Infeasible`.
        pub plans: usize,
        pub infeasible: usize,
        pub jump: (f64, f64),
        pub job: Option<PlanJob>,
    }

    /// Up to `replans` warm re-plans along `scenario`, knots `knot_dt_s` apart,
    /// re-planning every `period_s`.
    pub fn run(scenario: &Scenario, knot_dt_s: f64, period_s: f64, replans: usize) -> Run {
        let robot = Robot::panda();
        let config = HybridConfig {
            knot_dt_s,
            replan_period_s: period_s,
            safety_distance_m: scenario.safety_distance_m + 0.01,
            ..HybridConfig::default()
        };
        let mut core = HybridCore::new(
            robot.clone(),
            scenario.task.clone(),
            HybridSettings::from_config(&config, &zenarm_config::RobotConfig::default().home),
            false,
        );
        let flange = |q: &[f64]| {
            let p = robot.forward_kinematics(q).expect("fk")[robot.end_effector()].translation;
            nalgebra::Vector3::new(p.x, p.y, p.z)
        };
        let mut plans: Vec<PlannedTrajectory> = Vec::new();
        let mut out = Run {
            warm_ms: Vec::new(),
            cold_ms: 0.0,
            errors_m: Vec::new(),
            free_errors_m: Vec::new(),
            q: Vec::new(),
            min_clearance_m: f64::INFINITY,
            plans: 0,
            infeasible: 0,
            jump: (0.0, 0.0),
            job: None,
        };
        let ticks = (scenario.duration_s * 240.0) as u64;
        let largest_radius = robot
            .capsules()
            .iter()
            .map(|c| c.radius)
            .fold(0.0, f64::max);
        let margin = scenario.safety_distance_m + largest_radius;
        for tick in 0..ticks {
            let t = tick as f64 / 240.0;
            // The arm on the newest plan already started.
            let (q, qd) = plans
                .iter()
                .rev()
                .find_map(|p| (p.start_time_s <= t).then(|| p.sample(t)).flatten())
                .unwrap_or((scenario.start.clone(), vec![0.0; 7]));
            if tick > 0 {
                out.q.push(q.clone());
            }
            if t >= scenario.metrics_from_s {
                let target = nalgebra::Vector3::from(scenario.task.target(t));
                let e = (flange(&q) - target).norm();
                out.errors_m.push(e);
                let snapshot = world(scenario, tick, t);
                let free = snapshot.obstacles.iter().all(|o| match o.shape {
                    Shape::Primitive(Primitive::Sphere { radius_m }) => {
                        (nalgebra::Vector3::from(o.pose.position) - target).norm() - radius_m
                            > margin
                    }
                    _ => false,
                });
                if free {
                    out.free_errors_m.push(e);
                }
            }
            let state = JointState {
                tick,
                sim_time_s: t,
                q,
                qd,
                torque: vec![0.0; 7],
                flange: Pose::default(),
            };
            let output = match core.state(&state) {
                HybridAnswer::Publish(o) => o,
                HybridAnswer::NeedSnapshot => core
                    .snapshot(Some(&world(scenario, tick, t)))
                    .expect("the state waits"),
            };
            let Some(job) = output.job else { continue };
            let cold = core.plan().is_none();
            let kept = (*job).clone();
            let started = Instant::now();
            let result = std::hint::black_box(job.run(&robot));
            let ms = started.elapsed().as_secs_f64() * 1e3;
            if cold {
                out.cold_ms = ms;
            } else {
                out.warm_ms.push(ms);
                out.job = Some(kept);
            }
            if let Some(plan) = core.planned(result) {
                // The hand-over: the new plan against the one it replaces at its start.
                if let Some(old) = plans.last()
                    && let Some((q0, v0)) = old.sample(plan.start_time_s)
                {
                    let dq = q0
                        .iter()
                        .zip(&plan.positions[0])
                        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    let dv = v0
                        .iter()
                        .zip(&plan.velocities[0])
                        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    out.jump = (out.jump.0.max(dq), out.jump.1.max(dv));
                }
                out.min_clearance_m = out.min_clearance_m.min(plan.min_clearance_m);
                out.plans += 1;
                out.infeasible +=
                    usize::from(plan.status == zenarm_messages::SolveStatus::Infeasible);
                plans.push(plan);
            }
            if out.warm_ms.len() >= replans {
                break;
            }
        }
        out
    }

    /// Root mean square, m (NaN for none).
    pub fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// The scenario metrics' `jitter_peak_above_2hz_rad` (`services/cli`'s
    /// `spectral_peak_above`, replicated: the cli is not a dependency): per joint, the
    /// position with its mean removed, Hann-windowed; the largest single-sided amplitude
    /// above 2 Hz over all joints, rad.
    pub fn jitter(q: &[Vec<f64>], dt: f64) -> f64 {
        let n = q.len();
        if n < 4 {
            return 0.0;
        }
        let window: Vec<f64> = (0..n)
            .map(|i| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos()))
            .collect();
        let gain: f64 = window.iter().sum();
        let mut peak: f64 = 0.0;
        for j in 0..q[0].len() {
            let mean = q.iter().map(|v| v[j]).sum::<f64>() / n as f64;
            let y: Vec<f64> = q
                .iter()
                .zip(&window)
                .map(|(v, w)| (v[j] - mean) * w)
                .collect();
            for k in 1..=n / 2 {
                if k as f64 / (n as f64 * dt) <= 2.0 {
                    continue;
                }
                let (mut re, mut im) = (0.0, 0.0);
                let step = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
                for (i, v) in y.iter().enumerate() {
                    let (s, c) = (step * i as f64).sin_cos();
                    re += v * c;
                    im += v * s;
                }
                peak = peak.max(2.0 * (re * re + im * im).sqrt() / gain);
            }
        }
        peak
    }

    /// The `p`-quantile of sorted `v`.
    pub fn quantile(v: &[f64], p: f64) -> f64 {
        v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
    }
}

/// The hybrid planner's re-plans over a 3 s horizon with a sphere as sensed, on the
/// static and sweeping front-circle scenarios: 200 consecutive warm re-plans (one every
/// 0.05 s of sim time, every snapshot, so that 200 fit in the run), for knots 0.1 s and
/// 0.05 s apart, each timed. Then, with the default re-plan period (0.25 s), the
/// flange's error along the plans as followed on every shipped front-circle scenario (what
/// the reactive layer is asked to track). Then one warm re-plan timed by criterion.
fn hybrid(c: &mut Criterion) {
    if !wanted("hybrid_replan_3s") {
        return;
    }
    let mut last_job = None;
    for name in ["front-circle-static-sphere", "front-circle-sweeping-sphere"] {
        let scenario = hybrid::scenario(name);
        for knot in [0.1, 0.05] {
            let mut run = hybrid::run(&scenario, knot, 0.05, 200);
            run.warm_ms.sort_by(f64::total_cmp);
            let w = &run.warm_ms;
            eprintln!(
                "hybrid re-plan, {name}, knots {knot} s: {} warm re-plans p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; cold first plan {:.1} ms; plans' min clearance {:.4} m; largest hand-over jump {:.1e} rad, {:.1e} rad/s",
                w.len(),
                hybrid::quantile(w, 0.5),
                hybrid::quantile(w, 0.99),
                hybrid::quantile(w, 1.0),
                run.cold_ms,
                run.min_clearance_m,
                run.jump.0,
                run.jump.1,
            );
            if knot == 0.1 && name.contains("sweeping") {
                last_job = run.job.take();
            }
        }
    }
    for name in hybrid::front_circle() {
        let scenario = hybrid::scenario(&name);
        for knot in [0.1, 0.05] {
            let mut run = hybrid::run(&scenario, knot, 0.25, usize::MAX);
            let mut e = run.errors_m.clone();
            e.sort_by(f64::total_cmp);
            run.warm_ms.sort_by(f64::total_cmp);
            eprintln!(
                "hybrid plans as followed, {name}, knots {knot} s, re-plan every 0.25 s: {} plans ({} infeasible), warm p99 {:.1} ms; flange error rms {:.2} mm, max {:.2} mm, free rms {:.2} mm ({} free ticks); jitter above 2 Hz {:.3} mrad; plans' min clearance {:.4} m",
                run.plans,
                run.infeasible,
                hybrid::quantile(&run.warm_ms, 0.99),
                hybrid::rms(&run.errors_m) * 1e3,
                hybrid::quantile(&e, 1.0) * 1e3,
                hybrid::rms(&run.free_errors_m) * 1e3,
                run.free_errors_m.len(),
                hybrid::jitter(&run.q, 1.0 / 240.0) * 1e3,
                run.min_clearance_m,
            );
        }
    }
    let robot = Robot::panda();
    if let Some(job) = last_job {
        c.bench_function("hybrid_replan_3s_sweeping_sphere", |b| {
            b.iter(|| black_box(job.clone().run(&robot)))
        });
    }
}

criterion_group!(hybrid_benches, hybrid);
criterion_main!(benches, mpc_benches, hybrid_benches);
