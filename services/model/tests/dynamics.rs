//! Gravity torques and the mass matrix against energy: `g(q) = ∂V/∂q` for the potential
//! `V = −Σ m_i gᵀ c_i(q)`, and `½ q̇ᵀ M q̇` equals the kinetic energy of the links computed
//! from finite-difference velocities of their frames.

use nalgebra::{DMatrix, DVector, Vector3};
use zenarm_model::{DynamicsWorkspace, PANDA_READY, Robot};

const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

fn potential(robot: &Robot, q: &[f64]) -> f64 {
    let frames = robot.forward_kinematics(q).expect("fk");
    robot
        .links()
        .iter()
        .zip(&frames)
        .filter_map(|(l, f)| {
            l.inertial
                .map(|i| -i.mass * G.dot(&f.transform_point(&i.com)))
        })
        .sum()
}

fn configs() -> Vec<Vec<f64>> {
    vec![
        PANDA_READY.to_vec(),
        vec![0.3, -0.2, 0.5, -1.9, 0.4, 1.2, -0.3],
        vec![-1.0, 0.8, -0.6, -0.7, 2.0, 3.0, 1.5],
    ]
}

#[test]
fn gravity_torques_are_the_gradient_of_the_potential() {
    let robot = Robot::panda();
    let mut ws = DynamicsWorkspace::new(&robot);
    let mut tau = DVector::zeros(7);
    for q in configs() {
        let frames = robot.forward_kinematics(&q).expect("fk");
        robot
            .gravity_torques_into(&frames, &G, &mut ws, &mut tau)
            .expect("g");
        for k in 0..7 {
            let h = 1e-6;
            let (mut p, mut m) = (q.clone(), q.clone());
            p[k] += h;
            m[k] -= h;
            let numeric = (potential(&robot, &p) - potential(&robot, &m)) / (2.0 * h);
            assert!(
                (tau[k] - numeric).abs() < 1e-6,
                "joint {k}: {} vs {numeric}",
                tau[k]
            );
        }
    }
    // Joint 1 turns about the vertical: gravity never loads it.
    assert!(tau[0].abs() < 1e-12);
}

#[test]
fn the_mass_matrix_gives_the_kinetic_energy() {
    let robot = Robot::panda();
    let mut ws = DynamicsWorkspace::new(&robot);
    let mut mass = DMatrix::zeros(7, 7);
    for q in configs() {
        let frames = robot.forward_kinematics(&q).expect("fk");
        robot
            .mass_matrix_into(&frames, &mut ws, &mut mass)
            .expect("M");
        assert!((&mass - mass.transpose()).amax() < 1e-12, "symmetric");
        assert!(mass.clone().cholesky().is_some(), "positive definite");
        let qd = [0.3, -0.5, 0.8, 0.2, -1.1, 0.7, 1.3];
        let h = 1e-6;
        let plus: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + h * b).collect();
        let minus: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - h * b).collect();
        let fp = robot.forward_kinematics(&plus).expect("fk");
        let fm = robot.forward_kinematics(&minus).expect("fk");
        let mut kinetic = 0.0;
        for (i, link) in robot.links().iter().enumerate() {
            let Some(inertial) = link.inertial else {
                continue;
            };
            let v = (fp[i].transform_point(&inertial.com) - fm[i].transform_point(&inertial.com))
                / (2.0 * h);
            let w_hat =
                (fp[i].rotation - fm[i].rotation) / (2.0 * h) * frames[i].rotation.transpose();
            let w = Vector3::new(w_hat[(2, 1)], w_hat[(0, 2)], w_hat[(1, 0)]);
            let inertia_world =
                frames[i].rotation * inertial.inertia * frames[i].rotation.transpose();
            kinetic += 0.5 * inertial.mass * v.norm_squared() + 0.5 * w.dot(&(inertia_world * w));
        }
        let qd = DVector::from_row_slice(&qd);
        let from_matrix = 0.5 * qd.dot(&(&mass * &qd));
        assert!(
            (from_matrix - kinetic).abs() < 1e-7 * kinetic.max(1.0),
            "{from_matrix} vs {kinetic}"
        );
    }
}

/// The composite-inertia terms against the sums over link Jacobians they replace
/// (Siciliano et al. 2009, eq. 7.32 and 7.39), on the Panda and on a chain with a
/// prismatic joint between revolute ones, an offset centre of mass and a fixed joint.
#[test]
fn the_composite_terms_equal_the_sums_over_link_jacobians() {
    let link = |name: &str, com: &str| {
        format!(
            r#"<link name="{name}"><inertial><origin xyz="{com}" rpy="0.3 -0.2 0.1"/><mass value="1.3"/><inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.015"/></inertial></link>"#
        )
    };
    let joint = |name: &str, kind: &str, parent: &str, child: &str, axis: &str| {
        format!(
            r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><origin xyz="0.05 0 0.1" rpy="0.2 0 0.4"/><axis xyz="{axis}"/><limit lower="-1" upper="1" velocity="1" effort="10"/></joint>"#
        )
    };
    let urdf = format!(
        r#"<?xml version="1.0"?><robot name="mixed">{}{}{}{}{}{}{}{}{}</robot>"#,
        link("base", "0 0 0"),
        link("a", "0.1 0 0.05"),
        link("b", "0 0.2 0"),
        link("c", "0.03 -0.04 0.1"),
        link("tool", "0 0 0.02"),
        joint("turn1", "revolute", "base", "a", "0 0 1"),
        joint("slide", "prismatic", "a", "b", "0.6 0.8 0"),
        joint("turn2", "revolute", "b", "c", "1 0 0"),
        joint("mount", "fixed", "c", "tool", "1 0 0"),
    );
    let mixed = Robot::from_urdf_str(&urdf, &zenarm_model::ChainSpec::default()).expect("loads");
    let cases = [
        (Robot::panda(), configs()),
        (mixed, vec![vec![0.4, 0.2, -0.7], vec![-1.0, -0.5, 0.9]]),
    ];
    for (robot, qs) in cases {
        let n = robot.dof();
        let mut ws = DynamicsWorkspace::new(&robot);
        let mut jacobian = nalgebra::Matrix6xX::zeros(n);
        for q in qs {
            let frames = robot.forward_kinematics(&q).expect("fk");
            let mut mass = DMatrix::zeros(n, n);
            let mut tau = DVector::zeros(n);
            robot
                .mass_matrix_into(&frames, &mut ws, &mut mass)
                .expect("M");
            robot
                .gravity_torques_into(&frames, &G, &mut ws, &mut tau)
                .expect("g");
            let mut reference_mass = DMatrix::zeros(n, n);
            let mut reference_tau = DVector::zeros(n);
            for (index, link) in robot.links().iter().enumerate() {
                let Some(inertial) = &link.inertial else {
                    continue;
                };
                robot
                    .jacobian_into(&frames, index, &inertial.com, &mut jacobian)
                    .expect("jacobian");
                let jv = jacobian.fixed_rows::<3>(0);
                let jw = jacobian.fixed_rows::<3>(3);
                let rotation = &frames[index].rotation;
                let inertia = rotation * inertial.inertia * rotation.transpose();
                reference_mass +=
                    inertial.mass * jv.transpose() * jv + jw.transpose() * inertia * jw;
                reference_tau -= jv.transpose() * (G * inertial.mass);
            }
            let scale = reference_mass.amax().max(1.0);
            assert!(
                (&mass - &reference_mass).amax() < 1e-12 * scale,
                "{}: mass matrix {mass} against {reference_mass}",
                robot.name()
            );
            assert!(
                (&tau - &reference_tau).amax() < 1e-12 * reference_tau.amax().max(1.0),
                "{}: gravity torques {tau} against {reference_tau}",
                robot.name()
            );
        }
    }
}
