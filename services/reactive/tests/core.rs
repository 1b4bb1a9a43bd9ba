//! The controller cores with scripted states, no Zenoh: the arm is moved kinematically
//! (the next state is exactly the last target) and sphere distances are computed here
//! from the model's capsules, independently of the sim.

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_config::{QpConfig, ReactiveConfig, ReactiveStrategy, SeedConfig};
use zenarm_geometry::oracle;
use zenarm_messages::{CapsuleDistance, Distances, JointState, ObstacleDistances, Pose};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::qp::QpController;
use zenarm_reactive::seed::SeedController;
use zenarm_reactive::{Condition, Controller, FlangeTarget};

const DT: f64 = 1.0 / 240.0;

fn state(robot: &Robot, tick: u64, q: &[f64], qd: &[f64]) -> JointState {
    let frames = robot.forward_kinematics(q).expect("fk");
    JointState {
        tick,
        sim_time_s: tick as f64 * DT,
        q: q.to_vec(),
        qd: qd.to_vec(),
        torque: vec![0.0; q.len()],
        flange: Pose::at(frames[robot.end_effector()].translation.into()),
    }
}

/// Distances between every capsule at `q` and spheres `(id, centre, radius)`, from the
/// shared analytic oracle (what the sim would publish, without parry).
fn sphere_distances(
    robot: &Robot,
    tick: u64,
    q: &[f64],
    spheres: &[(&str, Vector3<f64>, f64)],
) -> Distances {
    let frames = robot.forward_kinematics(q).expect("fk");
    let mut posed = Vec::new();
    robot.posed_capsules_into(&frames, &mut posed);
    let obstacles = spheres
        .iter()
        .map(|(id, centre, radius)| {
            let capsules: Vec<CapsuleDistance> = posed
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let exact = oracle::capsule_sphere(c, centre, *radius);
                    CapsuleDistance {
                        link_index: c.link_index as u16,
                        capsule_index: k as u16,
                        distance_m: exact.distance_m,
                        point_on_robot: exact.point_on_capsule.into(),
                        point_on_obstacle: exact.point_on_sphere.into(),
                        normal: exact.normal.into(),
                    }
                })
                .collect();
            let closest = capsules
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.distance_m.total_cmp(&b.1.distance_m))
                .map_or(0, |(i, _)| i as u16);
            ObstacleDistances {
                obstacle_id: (*id).into(),
                closest,
                capsules,
            }
        })
        .collect();
    Distances {
        tick,
        sim_time_s: tick as f64 * DT,
        obstacles,
    }
}

fn front_circle() -> Task {
    Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    }
}

fn target(task: &Task, tick: u64) -> FlangeTarget {
    let t = (tick + 1) as f64 * DT;
    FlangeTarget {
        position: Vector3::from(task.target(t)),
        velocity: Vector3::from(task.velocity(t)),
    }
}

fn ready() -> Vec<f64> {
    PANDA_READY.to_vec()
}

/// Runs the QP kinematically along the front circle with `spheres` moving by
/// `sphere_at(t)`; checks every tick and returns (worst tracking after 1 s, smallest
/// distance, fallbacks).
fn run_qp(
    ticks: u64,
    sphere_at: impl Fn(f64) -> Vec<(&'static str, Vector3<f64>, f64)>,
) -> (f64, f64, usize) {
    let robot = Robot::panda();
    let limits = robot.limits();
    let config = QpConfig::default();
    let mut qp = QpController::new(robot.clone(), config.clone(), &ready(), DT);
    let task = front_circle();
    let mut q = ready();
    let mut qd = vec![0.0; 7];
    let mut worst_tracking: f64 = 0.0;
    let mut min_d = f64::INFINITY;
    let mut fallbacks = 0;
    for tick in 0..ticks {
        let t = tick as f64 * DT;
        let s = state(&robot, tick, &q, &qd);
        let d = sphere_distances(&robot, tick, &q, &sphere_at(t));
        for o in &d.obstacles {
            for c in &o.capsules {
                min_d = min_d.min(c.distance_m);
            }
        }
        if t > 1.0 {
            let p = Vector3::from(task.target(t));
            worst_tracking = worst_tracking.max((p - Vector3::from(s.flange.position)).norm());
        }
        let goal = target(&task, tick);
        let (out, report) = qp.step(&s, &d, &goal).expect("step");
        let new_qd = out.qd.clone().expect("qp sends velocities");
        match report.condition {
            Condition::Nominal => {
                let violation = qp.last_problem().violation(&new_qd);
                assert!(
                    violation <= 1e-6,
                    "tick {tick}: constraint violated by {violation}"
                );
            }
            Condition::Fallback(_) => fallbacks += 1,
        }
        for (i, l) in limits.iter().enumerate() {
            assert!(
                out.q[i] >= l.lower && out.q[i] <= l.upper,
                "tick {tick}: joint {i} commanded {} outside [{}, {}]",
                out.q[i],
                l.lower,
                l.upper
            );
            assert!(
                new_qd[i].abs() <= l.velocity,
                "tick {tick}: joint {i} velocity"
            );
            assert!(
                (new_qd[i] - qd[i]).abs() <= l.acceleration * DT + 1e-9,
                "tick {tick}: joint {i} acceleration {}",
                (new_qd[i] - qd[i]) / DT
            );
        }
        q = out.q;
        qd = new_qd;
    }
    (worst_tracking, min_d, fallbacks)
}

#[test]
fn qp_tracks_the_free_circle_closely() {
    let (worst, _, fallbacks) = run_qp(240 * 7, |_| Vec::new());
    assert_eq!(fallbacks, 0);
    // The kinematic loop has no drive lag: what is left is the smoothing term's lag.
    assert!(worst < 2.5e-3, "worst tracking error {worst} m");
}

#[test]
fn qp_keeps_every_capsule_clear_of_a_sphere_on_the_path() {
    let safety = QpConfig::default().safety_distance_m;
    let (_, min_d, fallbacks) = run_qp(240 * 7, |_| {
        vec![("ball", Vector3::new(0.6, 0.0, 0.5), 0.05)]
    });
    assert_eq!(fallbacks, 0);
    assert!(
        min_d >= safety - 1e-3,
        "min distance {min_d} m (safety {safety})"
    );
    assert!(
        min_d < safety + 0.02,
        "the sphere was in the way: {min_d} m"
    );
}

#[test]
fn qp_keeps_clear_of_a_sphere_sweeping_across_the_arm() {
    let safety = QpConfig::default().safety_distance_m;
    // The shipped scenario's sweep: y from -0.5 to 0.5 at 0.1 m/s through the centre.
    let (_, min_d, _) = run_qp(240 * 12, |t| {
        let y = -0.5 + 0.1 * (t - 1.0).clamp(0.0, 10.0);
        vec![("sweeper", Vector3::new(0.45, y, 0.5), 0.05)]
    });
    assert!(
        min_d >= safety - 2e-3,
        "min distance {min_d} m (safety {safety})"
    );
    assert!(min_d < safety + 0.03, "the sphere came close: {min_d} m");
}

#[test]
fn qp_falls_back_on_an_infeasible_problem_and_recovers() {
    let robot = Robot::panda();
    let mut qp = QpController::new(robot.clone(), QpConfig::default(), &ready(), DT);
    let task = front_circle();
    let q = ready();
    let qd = vec![0.0; 7];
    // A sphere swallowing the forearm: the dampers demand an escape speed that the
    // acceleration limits cannot give from rest.
    let frames = robot.forward_kinematics(&q).expect("fk");
    let elbow = frames[4].translation;
    let d = sphere_distances(&robot, 0, &q, &[("blob", elbow, 0.3)]);
    let (out, report) = qp
        .step(&state(&robot, 0, &q, &qd), &d, &target(&task, 0))
        .expect("step");
    assert!(
        matches!(report.condition, Condition::Fallback(_)),
        "{:?}",
        report.condition
    );
    // At rest, braking means standing still.
    assert_eq!(out.qd.as_deref(), Some(&[0.0; 7][..]));
    // The obstacle goes away: the next tick is solved again.
    let (_, report) = qp
        .step(
            &state(&robot, 1, &out.q, out.qd.as_deref().expect("qd")),
            &sphere_distances(&robot, 1, &out.q, &[]),
            &target(&task, 1),
        )
        .expect("step");
    assert_eq!(report.condition, Condition::Nominal);
}

#[test]
fn qp_brakes_within_the_acceleration_limits_when_infeasible() {
    let robot = Robot::panda();
    let limits = robot.limits();
    let mut qp = QpController::new(robot.clone(), QpConfig::default(), &ready(), DT);
    let task = front_circle();
    let mut q = ready();
    let mut qd = vec![0.0; 7];
    // Get moving along the circle first.
    for tick in 0..240 {
        let (out, _) = qp
            .step(
                &state(&robot, tick, &q, &qd),
                &sphere_distances(&robot, tick, &q, &[]),
                &target(&task, tick),
            )
            .expect("step");
        q = out.q;
        qd = out.qd.expect("qd");
    }
    let frames = robot.forward_kinematics(&q).expect("fk");
    let blob = [("blob", frames[4].translation, 0.3)];
    let (out, report) = qp
        .step(
            &state(&robot, 240, &q, &qd),
            &sphere_distances(&robot, 240, &q, &blob),
            &target(&task, 240),
        )
        .expect("step");
    assert!(matches!(report.condition, Condition::Fallback(_)));
    let braked = out.qd.expect("qd");
    let before: f64 = qd.iter().map(|v| v * v).sum::<f64>().sqrt();
    let after: f64 = braked.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(after < before, "braking slows down: {before} -> {after}");
    for i in 0..7 {
        assert!((braked[i] - qd[i]).abs() <= limits[i].acceleration * DT + 1e-12);
    }
}

#[test]
fn the_reports_zero_start_is_brought_inside_the_limits_without_commanding_outside_more() {
    // The report starts at all zeros: joints 4 and 6 are just outside their limits.
    let robot = Robot::panda();
    let limits = robot.limits();
    let mut qp = QpController::new(robot.clone(), QpConfig::default(), &ready(), DT);
    let task = Task::Hold { p: [0.3, 0.0, 0.6] };
    let mut q = vec![0.0; 7];
    let mut qd = vec![0.0; 7];
    for tick in 0..480 {
        let (out, _) = qp
            .step(
                &state(&robot, tick, &q, &qd),
                &sphere_distances(&robot, tick, &q, &[]),
                &target(&task, tick),
            )
            .expect("step");
        for i in 0..7 {
            let outside_before = (limits[i].lower - q[i])
                .max(q[i] - limits[i].upper)
                .max(0.0);
            let outside_after = (limits[i].lower - out.q[i])
                .max(out.q[i] - limits[i].upper)
                .max(0.0);
            assert!(
                outside_after <= outside_before + 1e-12,
                "joint {i} pushed further out"
            );
        }
        q = out.q;
        qd = out.qd.expect("qd");
    }
    for (i, l) in limits.iter().enumerate() {
        assert!(
            l.contains(q[i]),
            "joint {i} = {} still outside after 2 s",
            q[i]
        );
    }
}

#[test]
fn seed_lifts_inside_the_trigger_distance_and_not_outside() {
    let robot = Robot::panda();
    let config = SeedConfig::default();
    let mut seed = SeedController::new(robot.clone(), config.clone());
    let q = ready();
    let s = state(&robot, 0, &q, &[0.0; 7]);
    let goal = FlangeTarget {
        position: Vector3::new(0.4, 0.0, 0.5),
        velocity: Vector3::zeros(),
    };
    // Far away: no lift, the filter starts at the target.
    let far = sphere_distances(
        &robot,
        0,
        &q,
        &[("tree", Vector3::new(3.0, 0.0, 0.5), 0.148)],
    );
    seed.step(&s, &far, &goal).expect("step");
    assert_eq!(seed.filtered_target(), Some(goal.position));
    // Near: the filtered target rises by (1 - beta) * kappa / (d^2 + eps).
    let near = sphere_distances(
        &robot,
        1,
        &q,
        &[("tree", Vector3::new(0.5, 0.0, 0.3), 0.148)],
    );
    let d = near.min_distance().expect("distance");
    assert!(d < config.trigger_distance_m);
    let (out, report) = seed.step(&s, &near, &goal).expect("step");
    let lift = config.kappa_m3 / (d * d + config.eps_m2);
    let f = seed.filtered_target().expect("filtered");
    assert!((f.z - (0.5 + (1.0 - config.beta) * lift)).abs() < 1e-12);
    assert_eq!(report.min_distance_m, Some(d));
    // Position targets with zero target velocity, as PyBullet's POSITION_CONTROL.
    assert_eq!(out.qd, None);
}

#[test]
fn seed_ik_ignores_joint_limits_as_the_report_did() {
    let robot = Robot::panda();
    let mut seed = SeedController::new(robot.clone(), SeedConfig::default());
    let q = vec![0.0; 7];
    let goal = FlangeTarget {
        position: Vector3::new(1.0, 0.0, 0.5), // the report's circle starts out of reach
        velocity: Vector3::zeros(),
    };
    let (out, _) = seed
        .step(
            &state(&robot, 0, &q, &q),
            &sphere_distances(&robot, 0, &q, &[]),
            &goal,
        )
        .expect("step");
    let limits = robot.limits();
    let outside = out
        .q
        .iter()
        .zip(&limits)
        .filter(|(v, l)| !l.contains(**v))
        .count();
    assert!(
        outside > 0,
        "the report's IK leaves the limits from its zero start: {:?}",
        out.q
    );
}

#[test]
fn controller_dispatches_the_configured_strategy() {
    let robot = Robot::panda();
    let mut config = ReactiveConfig::default();
    assert_eq!(
        Controller::new(robot.clone(), &config, &ready(), DT).strategy(),
        ReactiveStrategy::Qp
    );
    config.strategy = ReactiveStrategy::Seed;
    let mut c = Controller::new(robot.clone(), &config, &ready(), DT);
    assert_eq!(c.strategy(), ReactiveStrategy::Seed);
    let bad = JointState {
        q: vec![0.0; 3],
        ..state(&robot, 0, &ready(), &[0.0; 7])
    };
    assert!(
        c.step(
            &bad,
            &sphere_distances(&robot, 0, &ready(), &[]),
            &target(&front_circle(), 0)
        )
        .is_err()
    );
}
