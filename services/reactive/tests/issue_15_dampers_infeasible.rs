//! Issue 15 item 3: when an obstacle started inside the safety distance, or closed on the
//! arm faster than the velocity dampers and the acceleration limits allow together, every
//! damper was a hard constraint, the QP was primal infeasible on nearly every tick and the
//! braking fallback held the arm inside the margin (the report's scenario: 70 fallback
//! ticks from tick 1339). Expected: the QP stays solvable (its dampers relaxed by the
//! least violation the limits allow), the arm moves out as fast as the limits permit, and
//! the braking fallback is left for the solver failing.
//!
//! The arm is moved kinematically (the next state is exactly the last target) and every
//! limit is checked on every tick (`common::run_kinematic`); the distances come from the
//! shared analytic oracle.

mod common;

use common::{DT, Sphere, Tick, fallbacks, front_circle, ready, relaxed, run_kinematic, target};
use nalgebra::{DMatrix, DVector, Vector3};
use std::time::Duration;

use zenarm_config::reactive::HybridConfig;
use zenarm_config::scenario::Task;
use zenarm_config::{QpConfig, ReactiveConfig};
use zenarm_messages::NodeCondition;
use zenarm_model::Robot;
use zenarm_reactive::qp::{DamperRow, Problem, QpController};
use zenarm_reactive::{Command, Condition, Inbound, PlanSample, ReactiveCore};

/// The scenario's own safety distance; the controller keeps 3 mm more, as a scenario run
/// sets it (`safety_distance_m` + `safety_margin_m`).
const SAFETY: f64 = 0.05;

fn scenario_config() -> QpConfig {
    let mut c = QpConfig::default();
    c.safety_distance_m = SAFETY + c.safety_margin_m;
    c
}

/// A sphere of `radius` whose smallest distance to the arm at `q` is `distance`: from
/// `anchor`, pushed along `direction` until it is.
fn sphere_at_distance(
    robot: &Robot,
    q: &[f64],
    anchor: Vector3<f64>,
    direction: Vector3<f64>,
    radius: f64,
    distance: f64,
) -> Vector3<f64> {
    let d_at = |h: f64| {
        let centre = anchor + direction.normalize() * h;
        common::min_distance(&common::sphere_distances(
            robot,
            0,
            q,
            &[("probe", centre, radius)],
        ))
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    assert!(d_at(hi) > distance, "the direction leads away from the arm");
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if d_at(mid) < distance {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    anchor + direction.normalize() * hi
}

/// The damper row of the closest pair in the controller's last problem.
fn closest_row(qp: &QpController) -> Option<DamperRow> {
    qp.last_problem()
        .dampers
        .iter()
        .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
        .cloned()
}

/// The reactive controllers the relaxation must hold in: `qp`, and the hybrid's
/// following a plan that holds the arm where it starts (made without the obstacle, as
/// an unannounced one would find it).
const CONTROLLERS: [&str; 2] = ["qp", "hybrid"];

/// The `controller` (see [`CONTROLLERS`]) tracking `task` from the ready pose, `ticks`
/// ticks, with `spheres_at`.
fn run_qp(
    controller: &str,
    config: QpConfig,
    task: &Task,
    ticks: u64,
    spheres_at: impl Fn(f64) -> Vec<Sphere>,
) -> Vec<Tick> {
    run_qp_with(
        controller,
        config,
        HybridConfig::default(),
        task,
        ticks,
        spheres_at,
    )
}

/// [`run_qp`] with the hybrid layer's settings given.
fn run_qp_with(
    controller: &str,
    config: QpConfig,
    hybrid: HybridConfig,
    task: &Task,
    ticks: u64,
    spheres_at: impl Fn(f64) -> Vec<Sphere>,
) -> Vec<Tick> {
    let robot = Robot::panda();
    let hold_still = PlanSample {
        q: ready(),
        qd: vec![0.0; 7],
    };
    let (mut qp, plan) = match controller {
        "qp" => (QpController::new(robot.clone(), config, &ready(), DT), None),
        _ => (
            QpController::hybrid(robot.clone(), config, hybrid, &ready(), DT),
            Some(&hold_still),
        ),
    };
    run_kinematic(
        &robot,
        &ready(),
        ticks,
        spheres_at,
        |tick| target(task, tick),
        |s, d, g| qp.step_with_plan(s, d, g, plan),
    )
}

/// The arm starts 3 cm inside the scenario's 5 cm safety distance of a sphere over its
/// hand, and the flange is to hold its place there: the hard QP is infeasible (from rest, no velocity inside the acceleration band
/// meets the dampers' escape demand), yet every tick is solved, the clearance grows on
/// every tick until it is outside, within 0.3 s, and it never goes back in by more than
/// the 2 mm the issue allows. Under `qp` and under the hybrid's layer (its plan holding
/// the arm in place: the dampers still win).
#[test]
fn an_obstacle_starting_inside_the_safety_distance_is_left_without_braking() {
    let robot = Robot::panda();
    let q0 = ready();
    let frames = robot.forward_kinematics(&q0).expect("fk");
    let hand = frames[robot.end_effector()].translation;
    let centre = sphere_at_distance(&robot, &q0, hand, Vector3::new(0.0, 0.3, 1.0), 0.05, 0.02);
    // The flange is told to hold where it starts: the task pulls it back in.
    let hold = Task::Hold { p: hand.into() };
    for controller in CONTROLLERS {
        let run = run_qp(controller, scenario_config(), &hold, 240 * 3, |_| {
            vec![("ball", centre, 0.05)]
        });

        assert!((run[0].min_distance_m - 0.02).abs() < 1e-9);
        assert_eq!(fallbacks(&run), 0, "{controller}: no tick brakes");
        assert!(
            relaxed(&run) > 0,
            "{controller}: the hard problem was infeasible at the start"
        );
        let out = run
            .iter()
            .position(|t| t.min_distance_m >= SAFETY)
            .expect("the arm leaves the safety distance");
        // The issue allows 0.5 s in the sim, whose drive lags a command by about 2 / w =
        // 0.13 s (w = 15 rad/s); the kinematic arm here has no lag: 0.3 s. The dampers'
        // exponential push-out alone (no escape term) takes 0.475 s here.
        let out_s = out as f64 * DT;
        assert!(out_s <= 0.3, "{controller}: outside after {out_s} s");
        for w in run[..=out].windows(2) {
            assert!(
                w[1].min_distance_m > w[0].min_distance_m,
                "{controller} tick {}: the clearance fell from {} to {} m before the arm was out",
                w[1].tick,
                w[0].min_distance_m,
                w[1].min_distance_m
            );
        }
        let after = run[out..]
            .iter()
            .map(|t| t.min_distance_m)
            .fold(f64::INFINITY, f64::min);
        assert!(after >= SAFETY - 2e-3, "{controller}: back in to {after} m");
    }
}

/// A sphere drops onto the elbow at 2 m/s (the dampers let an obstacle approach at 0.5
/// m/s at most, at the influence distance, and the arm starts at rest) and stops 1 cm
/// inside the safety distance of where the elbow was, while the flange holds its place:
/// the sphere gets inside the safety distance (nothing can flee that fast), yet no tick
/// brakes, nothing penetrates, and the clearance is back outside the safety distance
/// (less the 2 mm) 0.5 s after the sphere stopped, and stays there. Under `qp`
/// and under the hybrid's layer following a plan made without the sphere.
#[test]
fn an_obstacle_closing_faster_than_the_dampers_allow_is_dodged_and_the_clearance_recovers() {
    let robot = Robot::panda();
    let q0 = ready();
    let frames = robot.forward_kinematics(&q0).expect("fk");
    let elbow = frames[4].translation;
    let hold = Task::Hold {
        p: frames[robot.end_effector()].translation.into(),
    };
    let radius = 0.05;
    let rest = sphere_at_distance(&robot, &q0, elbow, Vector3::z(), radius, SAFETY - 0.01);
    let (start_s, speed, drop) = (0.2, 2.0, 0.3);
    let stop_s = start_s + drop / speed;
    for controller in CONTROLLERS {
        let run = run_qp(controller, scenario_config(), &hold, 240 * 3, |t| {
            let fallen = (speed * (t - start_s)).clamp(0.0, drop);
            vec![("drop", rest + Vector3::z() * (drop - fallen), radius)]
        });

        assert_eq!(fallbacks(&run), 0, "{controller}: no tick brakes");
        assert!(
            relaxed(&run) > 0,
            "{controller}: the dampers could not all hold"
        );
        let worst = run
            .iter()
            .map(|t| t.min_distance_m)
            .fold(f64::INFINITY, f64::min);
        assert!(
            worst < SAFETY,
            "{controller}: the sphere got inside: {worst} m"
        );
        assert!(worst > 0.0, "{controller}: penetration: {worst} m");
        let recovered = ((stop_s + 0.5) / DT).ceil() as usize;
        let later = run[recovered..]
            .iter()
            .map(|t| t.min_distance_m)
            .fold(f64::INFINITY, f64::min);
        assert!(
            later >= SAFETY - 2e-3,
            "{controller}: {later} m after the stop"
        );
    }
}

/// The damper rows: outside the scenario's own safety distance (the controller's less
/// its margin) the demand is the velocity damper's, `xi (d - d_s) / b`, as before;
/// deeper, the escape speed `sqrt(2 a depth)` is added, so the arm leaves in finite time.
#[test]
fn inside_the_safety_distance_a_damper_adds_the_escape_speed() {
    let robot = Robot::panda();
    let q0 = ready();
    let frames = robot.forward_kinematics(&q0).expect("fk");
    let hand = frames[robot.end_effector()].translation;
    let c = scenario_config();
    let up = Vector3::new(0.0, 0.3, 1.0);
    for distance in [0.02, SAFETY + 1e-3, 0.1] {
        let centre = sphere_at_distance(&robot, &q0, hand, up, 0.05, distance);
        let mut qp = QpController::new(robot.clone(), c.clone(), &q0, DT);
        let s = common::state(&robot, 0, &q0, &[0.0; 7]);
        let d = common::sphere_distances(&robot, 0, &q0, &[("ball", centre, 0.05)]);
        qp.step(&s, &d, &target(&Task::Hold { p: hand.into() }, 0))
            .expect("step");
        let row = closest_row(&qp).expect("a damper row");
        assert!((row.distance_m - distance).abs() < 1e-9);
        let damper = c.damper_gain_m_s * (distance - c.safety_distance_m) / c.influence_band_m;
        let depth = (SAFETY - distance).max(0.0);
        let escape = (2.0 * c.escape_acceleration_m_s2 * depth).sqrt();
        assert!(
            (row.rhs - (damper - escape)).abs() < 1e-12,
            "at {distance} m: {} against {}",
            row.rhs,
            damper - escape
        );
    }
}

/// A pair enters the dampers where its bound would otherwise step: a sphere 0.30 m from
/// the hand (outside the influence distance, 0.203 m) gets no row while it is still or
/// closing at 0.4 m/s (below the damper's gain, 0.5 m/s), and gets one when closing at
/// 1 m/s, whose bound `xi (d - d_s) / b - c` is zero at `d_s + b c / xi` = 0.353 m. Its
/// demand is that bound: the arm must already be moving away.
#[test]
fn a_fast_obstacle_enters_the_dampers_where_its_bound_is_zero() {
    let robot = Robot::panda();
    let q0 = ready();
    let frames = robot.forward_kinematics(&q0).expect("fk");
    let hand = frames[robot.end_effector()].translation;
    let c = scenario_config();
    let up = Vector3::new(0.0, 0.3, 1.0).normalize();
    let distance = 0.30;
    let centre = sphere_at_distance(&robot, &q0, hand, up, 0.05, distance);
    let still = [0.0; 7];
    for speed in [0.0, 0.4, 1.0] {
        let mut qp = QpController::new(robot.clone(), c.clone(), &q0, DT);
        let hold = Task::Hold { p: hand.into() };
        // Tick 0 from a step further out (no history yet: no speed), tick 1 at `distance`.
        let before = centre + up * speed * DT;
        for (tick, at) in [(0, before), (1, centre)] {
            let s = common::state(&robot, tick, &q0, &still);
            let d = common::sphere_distances(&robot, tick, &q0, &[("ball", at, 0.05)]);
            qp.step(&s, &d, &target(&hold, tick)).expect("step");
        }
        let closest = closest_row(&qp);
        if speed <= c.damper_gain_m_s {
            assert!(closest.is_none(), "{speed} m/s: {closest:?}");
            continue;
        }
        let row = closest.expect("a fast obstacle's row");
        assert!((row.distance_m - distance).abs() < 1e-6, "{row:?}");
        // The witness moves with the sphere along `up`; its normal speed is the part of
        // the sphere's velocity along the pair's normal.
        assert!(row.rhs < 0.0, "{speed} m/s: the arm must retreat: {row:?}");
        let damper = c.damper_gain_m_s * (distance - c.safety_distance_m) / c.influence_band_m;
        assert!(
            row.rhs > damper - speed - 1e-6,
            "{speed} m/s: at most the whole closing speed: {row:?}"
        );
    }
}

/// The relaxation on a feasible problem is the hard problem: no violation found, the
/// same joint velocities to 1e-9 (both at a 1e-10 solver tolerance). The problem has an
/// active damper (its multiplier well above 0), an inactive one and active joint bounds,
/// so a relaxation that gave anything away would show. (Rows of one obstacle: with two,
/// the relaxation bounds each row too, with 1e-6 m/s of room for Clarabel's interior, and
/// the solution moves by about that.)
#[test]
fn a_feasible_problem_gives_the_same_solution_with_and_without_the_relaxation() {
    let n = 7;
    let mut hessian = DMatrix::<f64>::identity(n, n) * 0.6;
    for i in 0..n {
        for j in 0..n {
            hessian[(i, j)] += 0.1 * ((i + 1) * (j + 1)) as f64 / 49.0;
        }
    }
    let linear = DVector::from_fn(n, |i, _| -0.3 + 0.1 * i as f64);
    let problem = Problem {
        hessian,
        linear,
        lower: vec![-0.2; n],
        upper: vec![0.2; n],
        dampers: vec![
            DamperRow {
                normal_jacobian: vec![0.5, 0.4, -0.3, 0.2, 0.1, 0.05, 0.0],
                rhs: -0.01,
                distance_m: 0.06,
                obstacle: 0,
            },
            DamperRow {
                normal_jacobian: vec![0.0, 0.3, 0.3, -0.2, 0.1, 0.0, 0.1],
                rhs: 0.5,
                distance_m: 0.15,
                obstacle: 0,
            },
        ],
        ..Problem::default()
    };
    let config = QpConfig {
        tolerance: 1e-10,
        max_iterations: 100,
        ..QpConfig::default()
    };
    let hard = problem
        .solve(&config)
        .expect("the hard problem is feasible");
    let relaxed = problem.solve_relaxed(&config).expect("the relaxation");
    assert!(hard.multipliers[0] > 1e-2, "{:?}", hard.multipliers);
    assert!(hard.multipliers[1] < 1e-6, "{:?}", hard.multipliers);
    assert!(
        (hard.x[2] - 0.2).abs() < 1e-8 && (hard.x[6] + 0.2).abs() < 1e-8,
        "joint bounds are active: {:?}",
        hard.x
    );
    let diff = hard
        .x
        .iter()
        .zip(&relaxed.x)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff <= 1e-9, "the relaxation moved the solution by {diff}");
    assert!(
        relaxed.slack.iter().all(|s| *s <= 1e-9),
        "{:?}",
        relaxed.slack
    );
}

/// On a tick the hard problem cannot meet, the relaxation violates the dampers by the
/// least total the joint bounds allow, plus (`relaxation_allowance` eta) a share of the
/// reduction this tick could make, for the cost. Here one damper asks an escape speed
/// the box cannot give. With eta = 0 the solution sits on the box's best corner for it
/// and the slack is exactly what is left (0.85 m/s); with 0.5 the total may
/// be 0.85 + 0.5 (1.0 - 0.85) = 0.925 m/s (1.0: the violation at the box's middle), and
/// the cost, pulling against the damper, uses it all: the KKT point of
/// `|x|^2 / 2 - 0.05 sum x` on `x0 + x1 / 2 <= -0.075` is (-0.07, -0.01, 0.05).
#[test]
fn an_infeasible_damper_is_relaxed_by_the_least_violation_and_the_allowance() {
    let n = 3;
    let problem = Problem {
        hessian: DMatrix::<f64>::identity(n, n),
        // The cost pulls every joint towards +0.05: against the damper.
        linear: DVector::from_element(n, -0.05),
        lower: vec![-0.1; n],
        upper: vec![0.1; n],
        dampers: vec![DamperRow {
            normal_jacobian: vec![1.0, 0.5, 0.0],
            rhs: -1.0,
            distance_m: 0.0,
            obstacle: 0,
        }],
        ..Problem::default()
    };
    for (allowance, expected, slack) in [
        // The damper's joints at their lower bound (the least n^T J x: -0.15); the free
        // joint where the cost wants it.
        (0.0, [-0.1, -0.1, 0.05], 0.85),
        (0.5, [-0.07, -0.01, 0.05], 0.925),
    ] {
        let config = QpConfig {
            relaxation_allowance: allowance,
            ..QpConfig::default()
        };
        assert!(
            problem.solve(&config).is_err(),
            "the hard problem is infeasible"
        );
        let relaxed = problem.solve_relaxed(&config).expect("the relaxation");
        for (x, e) in relaxed.x.iter().zip(expected) {
            assert!((x - e).abs() < 1e-6, "eta {allowance}: {:?}", relaxed.x);
        }
        assert!(
            (relaxed.slack[0] - slack).abs() < 1e-6,
            "eta {allowance}: {:?}",
            relaxed.slack
        );
    }
}

/// Pinched between two obstacles, the relaxation keeps the arm between them: the least
/// worst violation comes first. Two rows with opposite normals that cannot both hold
/// (`x0 <= -0.1` and `x0 >= 0.1`) leave the same total violation, 0.2 m/s, for every
/// `x0` between -0.1 and 0.1; the cost pulls `x0` to +0.5. Of two obstacles, the worst
/// row is least at `x0 = 0`, 0.1 m/s on each. Of one obstacle (both rows its own) the
/// least total alone decides and the cost takes the arm to the end of the tie, 0.2 m/s
/// on one row, as the relaxation was before it weighed obstacles against each other.
#[test]
fn a_pinch_between_two_obstacles_is_relaxed_evenly_not_onto_one_of_them() {
    let n = 2;
    let rows = |first: usize, second: usize| {
        vec![
            DamperRow {
                normal_jacobian: vec![1.0, 0.0],
                rhs: -0.1,
                distance_m: 0.04,
                obstacle: first,
            },
            DamperRow {
                normal_jacobian: vec![-1.0, 0.0],
                rhs: -0.1,
                distance_m: 0.04,
                obstacle: second,
            },
        ]
    };
    let config = QpConfig {
        relaxation_allowance: 0.0,
        ..QpConfig::default()
    };
    // (Rows of one obstacle whatever its index: 3 and 3 is one obstacle, as 0 and 0.)
    for (first, second, x0, slack) in [
        (0, 1, 0.0, [0.1, 0.1]),
        (0, 0, 0.1, [0.2, 0.0]),
        (3, 3, 0.1, [0.2, 0.0]),
    ] {
        let problem = Problem {
            hessian: DMatrix::<f64>::identity(n, n),
            linear: DVector::from_vec(vec![-0.5, 0.0]),
            lower: vec![-1.0; n],
            upper: vec![1.0; n],
            dampers: rows(first, second),
            ..Problem::default()
        };
        assert!(
            problem.solve(&config).is_err(),
            "the hard problem is infeasible"
        );
        let relaxed = problem.solve_relaxed(&config).expect("the relaxation");
        assert!(
            (relaxed.x[0] - x0).abs() < 1e-5,
            "obstacles {first} and {second}: {:?}",
            relaxed.x
        );
        for (s, e) in relaxed.slack.iter().zip(slack) {
            assert!(
                (s - e).abs() < 1e-5,
                "obstacles {first} and {second}: {:?}",
                relaxed.slack
            );
        }
    }
}

/// The braking fallback is left for the solver failing: with an iteration cap of 1
/// neither the hard problem nor its relaxation is solved, and the command brakes within
/// the acceleration limits along its previous direction.
#[test]
fn the_braking_fallback_is_kept_for_a_solver_that_fails() {
    let robot = Robot::panda();
    let limits = robot.limits();
    let config = scenario_config();
    let mut qp = QpController::new(robot.clone(), config.clone(), &ready(), DT);
    let task = front_circle();
    let mut q = ready();
    let mut qd = vec![0.0; 7];
    for tick in 0..240 {
        let s = common::state(&robot, tick, &q, &qd);
        let d = common::sphere_distances(&robot, tick, &q, &[]);
        let (out, report) = qp.step(&s, &d, &target(&task, tick)).expect("step");
        assert_eq!(report.condition, Condition::Nominal);
        q = out.q;
        qd = out.qd.expect("qd");
    }
    // The same controller state, the solver capped at one iteration, an obstacle close.
    let mut capped = QpController::new(
        robot.clone(),
        QpConfig {
            max_iterations: 1,
            ..config
        },
        &ready(),
        DT,
    );
    let frames = robot.forward_kinematics(&q).expect("fk");
    let ball: [Sphere; 1] = [("ball", frames[4].translation + Vector3::z() * 0.2, 0.05)];
    let mut prev = qd.clone();
    for tick in 240..243 {
        let s = common::state(&robot, tick, &q, &prev);
        let d = common::sphere_distances(&robot, tick, &q, &ball);
        let (out, report) = capped.step(&s, &d, &target(&task, tick)).expect("step");
        let braked = out.qd.expect("qd");
        assert!(
            matches!(report.condition, Condition::Fallback(ref why) if why.contains("MaxIterations")),
            "{:?}",
            report.condition
        );
        let before: f64 = prev.iter().map(|v| v * v).sum::<f64>().sqrt();
        let after: f64 = braked.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(after < before, "braking slows down: {before} -> {after}");
        for i in 0..7 {
            assert!((braked[i] - prev[i]).abs() <= limits[i].acceleration * DT + 1e-12);
        }
        q = out.q;
        prev = braked;
    }
}

/// On the wire a relaxed tick is `Degraded` (commanding without its whole problem, the
/// total slack said), never the braking `Fallback` that `fallback_ticks` counts.
#[test]
fn a_relaxed_tick_is_degraded_on_the_wire_not_a_fallback() {
    let robot = Robot::panda();
    let q0 = ready();
    let frames = robot.forward_kinematics(&q0).expect("fk");
    let hand = frames[robot.end_effector()].translation;
    let centre = sphere_at_distance(&robot, &q0, hand, Vector3::new(0.0, 0.3, 1.0), 0.05, 0.02);
    let config = ReactiveConfig {
        qp: scenario_config(),
        ..ReactiveConfig::default()
    };
    let mut core = ReactiveCore::new(robot.clone(), &config, &q0, DT);
    let state = common::state(&robot, 0, &q0, &[0.0; 7]);
    let distances = common::sphere_distances(&robot, 0, &q0, &[("ball", centre, 0.05)]);
    core.handle(Inbound::State(state), Duration::ZERO);
    let out = core.handle(Inbound::Distances(distances), Duration::ZERO);
    let Some(Command::Answer { status, .. }) = out.command else {
        panic!("{out:?}");
    };
    match status.condition {
        NodeCondition::Degraded { detail } => {
            assert!(detail.starts_with("dampers relaxed by"), "{detail}")
        }
        other => panic!("{other:?}"),
    }
}

/// The shipped dropping-sphere scenario, kinematically: a 5 cm sphere falls at 0.8 m/s
/// onto the elbow (from z = 1.1 m to 0.78 m over x = 0.09 m between 2.6 s and 3.0 s),
/// stays until 3.8 s and rises back by 4.6 s, while the flange follows the front circle.
/// What `relaxation_allowance` trades: with 0 (the least violation, every helpful joint
/// at its acceleration bound) the clearance stays above 5 cm but the flange goes 0.63 m
/// off the circle; with 0.5 (the qp's default), at most 0.1 m off, under 3 cm rms (2.4
/// cm with the qp's 0.2 m influence band, 2.0 with 0.15), the clearance still above 5 cm
/// (97 mm with 0.15). Under the hybrid's layer with a plan
/// that holds the arm where the sphere lands (a plan made without it) the cost pulls
/// into the sphere: 0.5 is not safe there (27 mm of clearance, measured), the hybrid's
/// own default 0.2 is (61 mm; 72 mm with 0): the clearance stays within 3 mm of the
/// safety distance with 0 and 0.2, and 0.5 breaks it.
#[test]
fn a_relaxed_escape_and_the_relaxation_allowance() {
    let z_at = |t: f64| {
        let points = [(2.6, 1.1), (3.0, 0.78), (3.8, 0.78), (4.6, 1.1)];
        if t <= points[0].0 {
            return points[0].1;
        }
        for w in points.windows(2) {
            let ((t0, z0), (t1, z1)) = (w[0], w[1]);
            if t <= t1 {
                return z0 + (t - t0) / (t1 - t0) * (z1 - z0);
            }
        }
        1.1
    };
    let task = front_circle();
    for (controller, allowance) in [
        ("qp", 0.0),
        ("qp", QpConfig::default().relaxation_allowance),
        ("hybrid", 0.0),
        ("hybrid", HybridConfig::default().relaxation_allowance),
        ("hybrid", 0.5),
    ] {
        // The qp's allowance for `qp`, the hybrid layer's for `hybrid`: with a plan the
        // qp's (its default, 0.5, here) is not used. The allowance's trade alone: the
        // margin of an obstacle seen fast (session 23) widens the dodge on its own (the
        // qp at 0.5 then 0.1000 m off the circle).
        let config = QpConfig {
            relaxation_allowance: if controller == "qp" {
                allowance
            } else {
                QpConfig::default().relaxation_allowance
            },
            fast_obstacle_braking_m_s2: 0.0,
            ..scenario_config()
        };
        let hybrid = HybridConfig {
            relaxation_allowance: allowance,
            ..HybridConfig::default()
        };
        let run = run_qp_with(controller, config, hybrid, &task, 240 * 6, |t| {
            vec![("ball", Vector3::new(0.09, 0.0, z_at(t)), 0.05)]
        });
        let case = format!("{controller}, allowance {allowance}");
        assert_eq!(fallbacks(&run), 0, "{case}: no tick brakes");
        assert!(relaxed(&run) > 0, "{case}: the drop outran the dampers");
        let errors: Vec<f64> = run
            .iter()
            .filter(|t| t.tick >= 240)
            .map(|t| (Vector3::from(task.target(t.tick as f64 * DT)) - t.flange).norm())
            .collect();
        let worst = errors.iter().copied().fold(0.0, f64::max);
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        let clearance = run
            .iter()
            .map(|t| t.min_distance_m)
            .fold(f64::INFINITY, f64::min);
        match (controller, allowance > 0.0) {
            ("qp", false) => {
                assert!(clearance >= SAFETY, "{case}: clearance {clearance} m");
                assert!(worst > 0.3, "{case}: the flange went {worst} m off");
            }
            ("qp", true) => {
                assert!(clearance >= SAFETY, "{case}: clearance {clearance} m");
                assert!(worst <= 0.1, "{case}: the flange went {worst} m off");
                assert!(rms <= 0.03, "{case}: {rms} m rms off the task");
            }
            _ if allowance < 0.5 => assert!(
                clearance >= SAFETY - 3e-3,
                "{case}: clearance {clearance} m"
            ),
            _ => assert!(
                clearance < SAFETY - 3e-3,
                "{case}: not safe at 0.5, the reason for the hybrid's own allowance: \
                 clearance {clearance} m"
            ),
        }
    }
}
