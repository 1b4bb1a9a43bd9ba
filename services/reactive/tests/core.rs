//! The controller cores with scripted states, no Zenoh: the arm is moved kinematically
//! (the next state is exactly the last target) and sphere distances are computed here
//! from the model's capsules, independently of the sim.

mod common;

use common::{DT, front_circle, ready, sphere_distances, state, target};
use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_config::{QpConfig, ReactiveConfig, ReactiveStrategy, SeedConfig};
use zenarm_messages::JointState;
use zenarm_model::Robot;
use zenarm_reactive::qp::QpController;
use zenarm_reactive::seed::SeedController;
use zenarm_reactive::{Condition, Controller, FlangeTarget};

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
            Condition::Relaxed { .. } => panic!("tick {tick}: relaxed"),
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

/// A sphere swallowing the forearm: from rest, no velocity inside the acceleration band
/// meets the dampers' escape demand. The QP is relaxed instead of braking (braking, at
/// rest, would stand still inside the sphere): it reduces the dampers' total violation
/// as much as the band allows; without the obstacle the next tick is solved as usual.
#[test]
fn qp_relaxes_an_infeasible_problem_and_recovers() {
    let robot = Robot::panda();
    let limits = robot.limits();
    let mut qp = QpController::new(robot.clone(), QpConfig::default(), &ready(), DT);
    let task = front_circle();
    let q = ready();
    let qd = vec![0.0; 7];
    let frames = robot.forward_kinematics(&q).expect("fk");
    let elbow = frames[4].translation;
    let d = sphere_distances(&robot, 0, &q, &[("blob", elbow, 0.3)]);
    let (out, report) = qp
        .step(&state(&robot, 0, &q, &qd), &d, &target(&task, 0))
        .expect("step");
    let Condition::Relaxed { slack_m_s, .. } = report.condition else {
        panic!("{:?}", report.condition);
    };
    assert!(slack_m_s > 0.0);
    let x = out.qd.clone().expect("qd");
    let problem = qp.last_problem();
    assert!(
        problem.violation(&x) <= 1e-6,
        "within the bounds and the slack"
    );
    for (i, l) in limits.iter().enumerate() {
        assert!(x[i].abs() <= l.acceleration * DT + 1e-12, "joint {i}");
    }
    // The least total violation the band allows: clearly less (by 1 mm/s) than standing
    // still, which is what braking at rest does.
    let total = |v: &[f64]| -> f64 { problem.dampers.iter().map(|r| r.excess(v).max(0.0)).sum() };
    let still = total(&[0.0; 7]);
    assert!(
        total(&x) < still - 1e-3,
        "violation {} against {still} standing still",
        total(&x)
    );
    // The obstacle goes away: the next tick is solved again.
    let (_, report) = qp
        .step(
            &state(&robot, 1, &out.q, &x),
            &sphere_distances(&robot, 1, &out.q, &[]),
            &target(&task, 1),
        )
        .expect("step");
    assert_eq!(report.condition, Condition::Nominal);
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
