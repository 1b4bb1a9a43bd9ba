//! Arbitrary text through the URDF loader (`Robot::from_urdf_str`, what a config's
//! `robot.urdf` file goes through), then what every node does with the robot it got.
//!
//! Invariants, for any input:
//! - loading never panics (with and without `repair_inertia`);
//! - a robot that loads has at most `MAX_JOINTS` joints (or no joint vector of it could
//!   travel), limits with `lower <= upper` and positive velocity limits;
//! - for it, forward kinematics, the flange Jacobian, every link's Jacobian, posed
//!   capsules, gravity torques, the mass matrix and a few IK iterations never panic at a
//!   joint vector inside its limits; nor does building the sim's world from it (the
//!   rapier multibody the sim steps), and ten sim ticks.

#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::{DMatrix, DVector, Matrix6xX, Vector3};
use zenarm_config::SimConfig;
use zenarm_messages::MAX_JOINTS;
use zenarm_model::{ChainSpec, DynamicsWorkspace, IkOptions, Robot};
use zenarm_sim::SimCore;

fn exercise(robot: Robot) {
    let limits = robot.limits();
    assert_eq!(limits.len(), robot.dof());
    assert!(
        robot.dof() <= MAX_JOINTS,
        "a robot of {} joints loads: no joint vector of it validates on the wire",
        robot.dof()
    );
    for l in &limits {
        assert!(l.lower <= l.upper && l.velocity > 0.0, "bad limits {l:?}");
    }
    // The middle of the limits (0 for a continuous joint).
    let q: Vec<f64> = limits
        .iter()
        .map(|l| {
            if l.lower.is_finite() && l.upper.is_finite() {
                l.lower + (l.upper - l.lower) / 2.0
            } else {
                l.clamp(0.0)
            }
        })
        .collect();
    let Ok(frames) = robot.forward_kinematics(&q) else {
        panic!("forward kinematics refuses a joint vector inside the limits");
    };
    let _ = robot.flange_jacobian(&q);
    let mut jacobian = Matrix6xX::zeros(robot.dof());
    for link in 0..robot.links().len() {
        let _ = robot.jacobian_into(&frames, link, &Vector3::new(0.1, 0.0, 0.0), &mut jacobian);
    }
    let mut capsules = Vec::new();
    robot.posed_capsules_into(&frames, &mut capsules);
    let mut workspace = DynamicsWorkspace::new(&robot);
    let mut tau = DVector::zeros(robot.dof());
    let _ = robot.gravity_torques_into(
        &frames,
        &Vector3::new(0.0, 0.0, -9.81),
        &mut workspace,
        &mut tau,
    );
    let mut mass = DMatrix::zeros(robot.dof(), robot.dof());
    let _ = robot.mass_matrix_into(&frames, &mut workspace, &mut mass);
    let options = IkOptions {
        max_iterations: 5,
        ..IkOptions::default()
    };
    let _ = robot.position_ik(&Vector3::new(0.3, 0.1, 0.4), &q, &options);
    // The sim's world: the rapier multibody of this robot, stepped a few ticks.
    if let Ok(mut core) = SimCore::new(robot, &SimConfig::default(), &q) {
        for _ in 0..10 {
            core.step();
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for repair_inertia in [false, true] {
        let spec = ChainSpec {
            repair_inertia,
            ..ChainSpec::default()
        };
        if let Ok(robot) = Robot::from_urdf_str(text, &spec) {
            exercise(robot);
        }
    }
});
