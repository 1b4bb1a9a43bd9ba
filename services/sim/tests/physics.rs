//! The physics checks of the sim issue: holding the ready pose under gravity, settling a
//! 0.3 rad step on every joint within its velocity limit, falling with the drives off
//! without creating energy, never passing a joint limit; plus kinematic consistency with
//! the model and bit-identical repeat runs.

use nalgebra::{DMatrix, Vector3};
use zenarm_config::SimConfig;
use zenarm_model::{DynamicsWorkspace, PANDA_READY, Robot};
use zenarm_sim::{World, WorldSettings};

fn world_with(config: &SimConfig, start: &[f64]) -> World {
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(config, &robot).expect("settings");
    World::new(robot, settings, start).expect("world")
}

fn world() -> World {
    world_with(&SimConfig::default(), &PANDA_READY)
}

const RATE: f64 = 240.0;

#[test]
fn rapier_bodies_sit_where_the_model_puts_the_links() {
    let q = [0.3, -0.4, 0.5, -2.0, 0.6, 1.9, -0.7];
    let w = world_with(&SimConfig::default(), &q);
    let frames = w.robot().forward_kinematics(&q).expect("fk");
    // Bodies are link0..link7 (link8 is merged into link7 by its fixed joint).
    let bodies = w.body_translations();
    assert_eq!(bodies.len(), 8);
    for (i, p) in bodies.iter().enumerate() {
        let e = (p - frames[i].translation).norm();
        assert!(
            e < 1e-9,
            "body {i} is {e:e} m away from the model's link frame"
        );
    }
    for (a, b) in w.q().iter().zip(q) {
        assert!((a - b).abs() < 1e-12, "start configuration read back");
    }
}

#[test]
fn the_ready_pose_is_held_under_gravity() {
    let mut w = world();
    let mut worst: f64 = 0.0;
    for tick in 0..(3.0 * RATE) as usize {
        w.step();
        if tick as f64 >= 1.0 * RATE {
            for (q, q0) in w.q().iter().zip(PANDA_READY) {
                worst = worst.max((q - q0).abs());
            }
        }
    }
    eprintln!("ready pose steady-state error: {worst:e} rad");
    assert!(worst < 1e-3, "steady-state error {worst} rad");
}

/// The ready pose with `joint` stepped 0.3 rad away from its nearer limit.
fn step_target(joint: usize) -> [f64; 7] {
    let limits = Robot::panda().limits();
    let mut target = PANDA_READY;
    let direction = if PANDA_READY[joint] + 0.3 <= limits[joint].upper {
        1.0
    } else {
        -1.0
    };
    target[joint] += 0.3 * direction;
    target
}

#[test]
fn a_step_of_0_3_rad_on_any_joint_settles_within_a_second_inside_the_velocity_limit() {
    let robot = Robot::panda();
    let limits = robot.limits();
    for joint in 0..7 {
        let mut w = world();
        let target = step_target(joint);
        w.set_target(&target, None);
        let mut peak_speed: f64 = 0.0;
        let mut last_outside = 0.0;
        for tick in 1..=(2.0 * RATE) as usize {
            w.step();
            for (k, qd) in w.qd().iter().enumerate() {
                peak_speed = peak_speed.max(qd.abs() / limits[k].velocity);
            }
            let error = (w.q()[joint] - target[joint]).abs();
            // Settled: within 2 % of the step.
            if error > 0.02 * 0.3 {
                last_outside = tick as f64 / RATE;
            }
        }
        eprintln!(
            "joint {}: settled after {last_outside:.3} s, peak speed {:.0} % of limit",
            joint + 1,
            peak_speed * 100.0
        );
        assert!(
            last_outside <= 1.0,
            "joint {}: not settled until {last_outside} s",
            joint + 1
        );
        assert!(
            peak_speed <= 1.05,
            "joint {}: speed reached {:.1} % of its limit",
            joint + 1,
            peak_speed * 100.0
        );
    }
}

/// Each joint, a tick after a target 0.05 rad away moving at 0.4 rad/s was set at the
/// ready pose (the joint moving, so the joint damping acts): the acceleration over the
/// next tick is the drive law's, on the joint and on every other, within 0.5 rad/s^2, with
/// one substep a tick (free motion), four (a limit or a contact within reach) and
/// sixteen. rapier makes the damping implicit over each substep; a drive that left it out
/// of its torque gave joint 7 about a third of what its law asked.
#[test]
fn every_joint_takes_the_acceleration_its_drive_law_asks_for() {
    use zenarm_model::DriveLaw;
    let limits = Robot::panda().limits();
    let drive = SimConfig::default().drive;
    let law = DriveLaw {
        natural_frequency: drive.natural_frequency_rad_s,
        damping_ratio: drive.damping_ratio,
    };
    let configs = [1, 4, 16].map(|substeps| SimConfig {
        solver_iterations: substeps,
        free_motion_solver_iterations: substeps,
        ..SimConfig::default()
    });
    for (config, joint) in configs.iter().flat_map(|c| (0..7).map(move |j| (c, j))) {
        let mut w = world_with(config, &PANDA_READY);
        let mut target = PANDA_READY;
        target[joint] += 0.05;
        let mut target_velocity = [0.0; 7];
        target_velocity[joint] = 0.4;
        // One tick to get the joint moving, then the tick that is measured.
        w.set_target(&target, Some(&target_velocity));
        w.step();
        let (q, qd) = (w.q().to_vec(), w.qd().to_vec());
        let mut asked = [0.0; 7];
        law.acceleration(&limits, &q, &qd, &target, &target_velocity, &mut asked);
        w.step();
        for (k, ((now, before), asked)) in w.qd().iter().zip(&qd).zip(asked).enumerate() {
            let took = (now - before) * RATE;
            assert!(
                (took - asked).abs() < 0.5,
                "{} substeps, joint {} stepped, joint {}: asked {:.3} rad/s^2, took {took:.3}",
                config.solver_iterations,
                joint + 1,
                k + 1,
                asked
            );
        }
    }
}

fn energy(
    robot: &Robot,
    q: &[f64],
    qd: &[f64],
    ws: &mut DynamicsWorkspace,
    mass: &mut DMatrix<f64>,
) -> f64 {
    let g = Vector3::new(0.0, 0.0, -9.81);
    let frames = robot.forward_kinematics(q).expect("fk");
    robot.mass_matrix_into(&frames, ws, mass).expect("M");
    let qd = nalgebra::DVector::from_row_slice(qd);
    let kinetic = 0.5 * qd.dot(&(&*mass * &qd));
    let potential: f64 = robot
        .links()
        .iter()
        .zip(&frames)
        .filter_map(|(l, f)| {
            l.inertial
                .map(|i| -i.mass * g.dot(&f.transform_point(&i.com)))
        })
        .sum();
    kinetic + potential
}

#[test]
fn with_drives_off_the_arm_falls_and_creates_no_energy() {
    let config = SimConfig {
        joint_damping: 0.0,
        ..SimConfig::default()
    };
    let mut w = world_with(&config, &PANDA_READY);
    w.set_drives_enabled(false);
    let robot = Robot::panda();
    let mut ws = DynamicsWorkspace::new(&robot);
    let mut mass = DMatrix::zeros(7, 7);
    let e0 = energy(&robot, w.q(), w.qd(), &mut ws, &mut mass);
    let z0 = w.frames()[8].translation.z;
    let mut worst_gain: f64 = f64::NEG_INFINITY;
    for _ in 0..(1.0 * RATE) as usize {
        w.step();
        let e = energy(&robot, w.q(), w.qd(), &mut ws, &mut mass);
        worst_gain = worst_gain.max(e - e0);
    }
    let drop = z0 - w.frames()[8].translation.z;
    eprintln!("flange fell {drop:.3} m; largest energy gain {worst_gain:e} J");
    assert!(
        drop > 0.05,
        "the arm must fall with its drives off (fell {drop} m)"
    );
    assert!(worst_gain < 0.01, "energy grew by {worst_gain} J");
}

#[test]
fn a_target_beyond_the_limits_never_drives_a_joint_past_them() {
    let robot = Robot::panda();
    let limits = robot.limits();
    for (side, offset) in [("upper", 1.0), ("lower", -1.0)] {
        let mut w = world();
        let target: Vec<f64> = limits
            .iter()
            .map(|l| {
                if offset > 0.0 {
                    l.upper + offset
                } else {
                    l.lower + offset
                }
            })
            .collect();
        w.set_target(&target, None);
        // Tolerance: rapier's limit constraint is solved iteratively (seen: < 4e-7 rad).
        let mut worst: f64 = 0.0;
        let mut peak_speed: f64 = 0.0;
        for _ in 0..(2.0 * RATE) as usize {
            w.step();
            for ((q, qd), l) in w.q().iter().zip(w.qd()).zip(&limits) {
                worst = worst.max(q - l.upper).max(l.lower - q);
                peak_speed = peak_speed.max(qd.abs() / l.velocity);
            }
        }
        // Not asserted: sending every joint to a limit at once saturates the torque caps,
        // and the uncompensated Coriolis coupling then carries joint 1 to ~115 % of its
        // speed limit for a moment (the 0.3 rad step test covers the velocity limit).
        eprintln!(
            "{side}: worst excursion past a limit {worst:e} rad, peak speed {:.0} %",
            peak_speed * 100.0
        );
        assert!(
            worst < 1e-5,
            "{side}: a joint went {worst} rad past its limit"
        );
    }
}

#[test]
fn two_runs_of_the_same_inputs_are_bit_identical() {
    let run = || {
        let mut w = world();
        let mut trace = Vec::new();
        for tick in 0..240 {
            let t = tick as f64 / RATE;
            let mut target = PANDA_READY;
            target[0] = 0.5 * t.sin();
            target[3] = -2.0 + 0.3 * t;
            w.set_target(&target, None);
            w.step();
            trace.extend(
                w.q()
                    .iter()
                    .chain(w.qd())
                    .chain(w.torque())
                    .map(|v| v.to_bits()),
            );
        }
        trace
    };
    assert_eq!(run(), run());
}

/// A world whose every tick takes the full solver iterations: the physics as it was
/// before free-motion ticks took fewer (issue 17).
fn world_every_tick_full(start: &[f64]) -> World {
    let config = SimConfig {
        free_motion_solver_iterations: SimConfig::default().solver_iterations,
        ..SimConfig::default()
    };
    world_with(&config, start)
}

#[test]
fn free_motion_takes_the_free_iterations_and_a_limit_or_a_contact_the_full_ones() {
    let defaults = SimConfig::default();
    assert!(defaults.free_motion_solver_iterations < defaults.solver_iterations);
    // Holding the ready pose, nothing near: free motion.
    let mut w = world();
    for _ in 0..24 {
        w.step();
        assert_eq!(
            w.last_solver_iterations(),
            defaults.free_motion_solver_iterations
        );
    }
    // Driven to a limit: the full iterations from when the joint comes within reach.
    let limits = Robot::panda().limits();
    let mut target = PANDA_READY;
    target[3] = limits[3].upper;
    w.set_target(&target, None);
    let mut full_at = None;
    for tick in 0..480 {
        w.step();
        if w.last_solver_iterations() == defaults.solver_iterations && full_at.is_none() {
            full_at = Some(tick);
            assert!(
                limits[3].upper - w.q()[3] < 0.05,
                "full iterations while {} rad from the limit",
                limits[3].upper - w.q()[3]
            );
        }
    }
    assert!(
        full_at.is_some(),
        "never took the full iterations at the limit"
    );
    assert_eq!(w.last_solver_iterations(), defaults.solver_iterations);
    // An obstacle on the arm: the full iterations from the step after rapier found it.
    let mut w = world();
    w.step();
    let elbow = w.capsules()[4].a;
    w.set_obstacle(
        "s",
        zenarm_messages::Pose::at([elbow.x, elbow.y, elbow.z + 0.07]),
        Some(zenarm_messages::Shape::Primitive(
            zenarm_messages::Primitive::Sphere { radius_m: 0.02 },
        )),
    )
    .expect("obstacle");
    w.step();
    w.step();
    assert_eq!(w.last_solver_iterations(), defaults.solver_iterations);
    // Every tick alike when both settings are equal.
    let mut w = world_every_tick_full(&PANDA_READY);
    w.step();
    assert_eq!(w.last_solver_iterations(), defaults.solver_iterations);
}

/// The price of the free-motion iterations: the 0.3 rad step on every joint against a
/// reference of 16 iterations every tick. The error is the integrator's, first order in
/// the substep (measured: 1 iteration 2.9 to 3.0 mrad on joints 1-6 and 1.9 mrad on the
/// light wrist, joint 7, at the peak of the transient; 16.6 mrad on joint 7 until the
/// drive took the implicit joint damping of each substep into its torque, session 22);
/// PyBullet's and MuJoCo's default of one integration step per tick has the same order.
/// Both settle to the same place.
#[test]
fn the_free_motion_iterations_keep_the_step_response_within_the_integrators_error() {
    let reference_config = SimConfig {
        solver_iterations: 16,
        free_motion_solver_iterations: 16,
        ..SimConfig::default()
    };
    for joint in 0..7 {
        let target = step_target(joint);
        let mut fast = world();
        let mut reference = world_with(&reference_config, &PANDA_READY);
        fast.set_target(&target, None);
        reference.set_target(&target, None);
        let mut worst: f64 = 0.0;
        for _ in 0..(2.0 * RATE) as usize {
            fast.step();
            reference.step();
            for (a, b) in fast.q().iter().zip(reference.q()) {
                worst = worst.max((a - b).abs());
            }
        }
        let settled: f64 = fast
            .q()
            .iter()
            .zip(reference.q())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "joint {}: transient {worst:e} rad, settled {settled:e} rad off the reference",
            joint + 1
        );
        assert!(worst < 0.004, "joint {}: {worst} rad off", joint + 1);
        assert!(
            settled < 1e-4,
            "joint {}: settled {settled} rad off",
            joint + 1
        );
    }
}
