//! Session 23: the dampers see how an obstacle moves now, so one that arrives fast and
//! parks beside the arm is held to the safety distance only, and when it moves again
//! the arm has too little room to give way (`checks/park-then-dash-at-hand`: contact
//! under `qp`). An obstacle seen moving faster than `qp.fast_obstacle_slow_m_s` keeps a
//! margin on top of the safety distance, `(v^2 - slow^2) / (2 braking)`, remembered
//! after it stops; a witness point that jumps for one tick does not make one.

mod common;

use common::{DT, Sphere, ready, sphere_distances, state};
use nalgebra::Vector3;

use zenarm_config::QpConfig;
use zenarm_model::Robot;
use zenarm_reactive::FlangeTarget;
use zenarm_reactive::qp::{DamperRow, QpController};

/// The closest pair's damper after the arm, held at the ready pose, has seen the sphere
/// at `centres[k]` on tick `k`, for a controller with the given braking rate.
fn closest_row_after(robot: &Robot, braking: f64, centres: &[Vector3<f64>]) -> DamperRow {
    let c = QpConfig {
        fast_obstacle_braking_m_s2: braking,
        ..QpConfig::default()
    };
    let q = ready();
    let mut qp = QpController::new(robot.clone(), c, &q, DT);
    let flange = robot.forward_kinematics(&q).expect("fk")[robot.end_effector()].translation;
    let hold = FlangeTarget {
        position: flange,
        velocity: Vector3::zeros(),
    };
    for (k, centre) in centres.iter().enumerate() {
        let tick = k as u64;
        let spheres: [Sphere; 1] = [("ball", *centre, 0.05)];
        let distances = sphere_distances(robot, tick, &q, &spheres);
        qp.step(
            &state(robot, tick, &q, &vec![0.0; q.len()]),
            &distances,
            &hold,
        )
        .expect("step");
    }
    qp.last_problem()
        .dampers
        .iter()
        .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
        .cloned()
        .expect("a damper on the closest pair")
}

/// The flange at the ready pose, and a point `gap` m in front of it (+x).
fn parked_centre(robot: &Robot, gap: f64) -> Vector3<f64> {
    let q = ready();
    let flange = robot.forward_kinematics(&q).expect("fk")[robot.end_effector()].translation;
    flange + Vector3::new(gap, 0.0, 0.0)
}

#[test]
fn a_sphere_that_arrived_fast_and_parked_keeps_its_margin() {
    let robot = Robot::panda();
    let park = parked_centre(&robot, 0.25);
    // Arrives along -x at 1 m/s over 0.4 s, then parked for 1 s.
    let arrive = 96;
    let centres: Vec<Vector3<f64>> = (0..=arrive + 240)
        .map(|k| {
            let left = (arrive - k.min(arrive)) as f64 * DT;
            park + Vector3::new(left, 0.0, 0.0)
        })
        .collect();
    let plain = closest_row_after(&robot, 0.0, &centres);
    let wide = closest_row_after(&robot, 4.0, &centres);
    assert_eq!(plain.distance_m, wide.distance_m);
    // rhs = xi (d - d_s - margin) / b: lower by xi margin / b. The sphere was seen at
    // most 1 m/s (at the pair whose normal is its motion), 1 s ago: the margin is at
    // most (exp(-0.2) - 0.09) / 8 = 0.091 m and, if the pairs saw 0.9 m/s of it, at
    // least (0.81 exp(-0.2) - 0.09) / 8 = 0.072 m.
    let c = QpConfig::default();
    let margin = (plain.rhs - wide.rhs) * c.influence_band_m / c.damper_gain_m_s;
    assert!(
        (0.072..=0.0912).contains(&margin),
        "margin {margin} m (rhs {} vs {})",
        wide.rhs,
        plain.rhs
    );
}

#[test]
fn a_slow_sphere_and_a_one_tick_jump_make_no_margin() {
    let robot = Robot::panda();
    let park = parked_centre(&robot, 0.2);
    // At 0.25 m/s (under the 0.3 m/s) over 1 s, then parked for 0.5 s.
    let slow: Vec<Vector3<f64>> = (0..=360)
        .map(|k| park + Vector3::new((240 - k.min(240)) as f64 * DT * 0.25, 0.0, 0.0))
        .collect();
    let (plain, wide) = (
        closest_row_after(&robot, 0.0, &slow),
        closest_row_after(&robot, 4.0, &slow),
    );
    assert_eq!(plain.rhs, wide.rhs);
    // Parked, but one tick 4 cm away and back (a witness point that jumps, say), and
    // from tick 150 jumping 2 cm away and back on every other tick (one that chatters).
    let jump: Vec<Vector3<f64>> = (0..=240)
        .map(|k| {
            if k == 60 {
                park + Vector3::new(0.04, 0.0, 0.0)
            } else if k >= 150 && k % 2 == 0 {
                park + Vector3::new(0.02, 0.0, 0.0)
            } else {
                park
            }
        })
        .collect();
    let (plain, wide) = (
        closest_row_after(&robot, 0.0, &jump),
        closest_row_after(&robot, 4.0, &jump),
    );
    assert_eq!(plain.rhs, wide.rhs);
}
