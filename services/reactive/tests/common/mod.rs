//! What the controller tests share: scripted states, sphere distances from the shared
//! analytic oracle (what the sim would publish, without parry), the front circle, and a
//! kinematic loop (the next state is exactly the last target) that checks every limit on
//! every tick.

#![allow(dead_code)] // each test binary uses its own part

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_geometry::oracle;
use zenarm_messages::{CapsuleDistance, Distances, JointState, ObstacleDistances, Pose};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{Condition, FlangeTarget, StepError, StepReport};

/// The sim's tick period, s.
pub const DT: f64 = 1.0 / 240.0;

/// A sphere obstacle: id, centre, radius.
pub type Sphere = (&'static str, Vector3<f64>, f64);

/// The JointState of tick `tick` at `(q, qd)`, its flange from the model.
pub fn state(robot: &Robot, tick: u64, q: &[f64], qd: &[f64]) -> JointState {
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

/// Distances between every capsule at `q` and `spheres`, from the shared analytic oracle.
pub fn sphere_distances(robot: &Robot, tick: u64, q: &[f64], spheres: &[Sphere]) -> Distances {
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

/// The shipped scenarios' front circle.
pub fn front_circle() -> Task {
    Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    }
}

/// The task's target at the end of tick `tick`.
pub fn target(task: &Task, tick: u64) -> FlangeTarget {
    let t = (tick + 1) as f64 * DT;
    FlangeTarget {
        position: Vector3::from(task.target(t)),
        velocity: Vector3::from(task.velocity(t)),
    }
}

/// The Panda's ready pose.
pub fn ready() -> Vec<f64> {
    PANDA_READY.to_vec()
}

/// The smallest capsule-sphere distance in `d` (infinite without obstacles).
pub fn min_distance(d: &Distances) -> f64 {
    d.obstacles
        .iter()
        .flat_map(|o| o.capsules.iter().map(|c| c.distance_m))
        .fold(f64::INFINITY, f64::min)
}

/// One tick of a kinematic run, as the loop saw it.
#[derive(Debug, Clone)]
pub struct Tick {
    /// The tick.
    pub tick: u64,
    /// Smallest capsule-obstacle distance at the tick's state, m.
    pub min_distance_m: f64,
    /// The flange position at the tick's state.
    pub flange: Vector3<f64>,
    /// The controller's report for the tick.
    pub report: StepReport,
}

/// A kinematic run of `step` (a controller's step) for `ticks` ticks from `q0` at rest,
/// the obstacles at `spheres_at(t)` and the target `target_at(tick)`: the next state is
/// exactly the last target. Panics on any tick that commands a joint outside its
/// position limits or above its velocity limit, or changes a velocity by more than the
/// acceleration limit allows in a tick.
pub fn run_kinematic(
    robot: &Robot,
    q0: &[f64],
    ticks: u64,
    spheres_at: impl Fn(f64) -> Vec<Sphere>,
    target_at: impl Fn(u64) -> FlangeTarget,
    mut step: impl FnMut(
        &JointState,
        &Distances,
        &FlangeTarget,
    ) -> Result<(zenarm_messages::JointTarget, StepReport), StepError>,
) -> Vec<Tick> {
    let limits = robot.limits();
    let mut q = q0.to_vec();
    let mut qd = vec![0.0; q.len()];
    let mut out = Vec::new();
    for tick in 0..ticks {
        let t = tick as f64 * DT;
        let s = state(robot, tick, &q, &qd);
        let d = sphere_distances(robot, tick, &q, &spheres_at(t));
        let (cmd, report) = step(&s, &d, &target_at(tick)).expect("step");
        let new_qd = cmd.qd.clone().expect("the QP sends velocities");
        for (i, l) in limits.iter().enumerate() {
            assert!(
                cmd.q[i] >= l.lower && cmd.q[i] <= l.upper,
                "tick {tick}: joint {i} commanded {} outside [{}, {}]",
                cmd.q[i],
                l.lower,
                l.upper
            );
            assert!(
                new_qd[i].abs() <= l.velocity,
                "tick {tick}: joint {i} velocity {}",
                new_qd[i]
            );
            assert!(
                (new_qd[i] - qd[i]).abs() <= l.acceleration * DT + 1e-9,
                "tick {tick}: joint {i} acceleration {}",
                (new_qd[i] - qd[i]) / DT
            );
        }
        out.push(Tick {
            tick,
            min_distance_m: min_distance(&d),
            flange: Vector3::from(s.flange.position),
            report,
        });
        q = cmd.q;
        qd = new_qd;
    }
    out
}

/// Ticks that fell back to braking.
pub fn fallbacks(run: &[Tick]) -> usize {
    run.iter()
        .filter(|t| matches!(t.report.condition, Condition::Fallback(_)))
        .count()
}

/// Ticks solved by the relaxation.
pub fn relaxed(run: &[Tick]) -> usize {
    run.iter()
        .filter(|t| matches!(t.report.condition, Condition::Relaxed { .. }))
        .count()
}
