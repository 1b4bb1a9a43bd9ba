//! One `qp` tick with 3 obstacles near the arm (target: p99 <= 100 us), one `seed`
//! tick for comparison, and one relaxed `qp` tick (an obstacle inside the safety
//! distance, the arm at rest: the hard QP infeasible, its relaxation solved). The distances are the sim's own (a rapier world with three
//! spheres around the ready pose, every one inside the influence distance of some
//! capsule), so the QP carries its full set of damper rows.
//!
//! Criterion gives the median; the tail is measured after it by timing 20,000
//! consecutive ticks one by one and printing p50 / p99 / max.
//!
//! ```text
//! cargo bench -p zenarm-reactive --bench qp_tick
//! ```

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use zenarm_config::{ReactiveConfig, ReactiveStrategy, SimConfig};
use zenarm_messages::{Distances, JointState, Pose, Primitive, Shape};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{Controller, FlangeTarget};
use zenarm_sim::{World, WorldSettings};

const SPHERES: [[f64; 3]; 3] = [[0.55, 0.0, 0.45], [0.3, 0.3, 0.45], [0.25, -0.25, 0.7]];

fn inputs() -> (JointState, Distances, FlangeTarget) {
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(&SimConfig::default(), &robot).expect("settings");
    let mut world = World::new(robot.clone(), settings, &PANDA_READY).expect("world");
    for (i, p) in SPHERES.iter().enumerate() {
        let shape = Shape::Primitive(Primitive::Sphere { radius_m: 0.06 });
        world
            .set_obstacle(&format!("s{i}"), Pose::at(*p), Some(shape))
            .expect("obstacle");
    }
    let mut distances = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    world.distances_into(0.0, &mut distances);
    let frames = robot.forward_kinematics(&PANDA_READY).expect("fk");
    let flange = frames[robot.end_effector()].translation;
    let state = JointState {
        tick: 0,
        sim_time_s: 0.0,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::at(flange.into()),
    };
    let target = FlangeTarget {
        position: flange + Vector3::new(0.0, 0.15 / 240.0, 0.0),
        velocity: Vector3::new(0.0, 0.15, 0.0),
    };
    (state, distances, target)
}

/// A relaxed tick (issue 15): the ready pose at rest with a sphere of radius 6 cm 2 cm
/// from the flange, inside the 5 cm safety distance. From rest no velocity in the
/// acceleration band meets the dampers' escape demand: the hard QP is infeasible and the
/// relaxation's two stages are solved (three Clarabel solves in all).
fn relaxed_inputs() -> (JointState, Distances, FlangeTarget) {
    let (state, _, target) = inputs();
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(&SimConfig::default(), &robot).expect("settings");
    let mut world = World::new(robot.clone(), settings, &PANDA_READY).expect("world");
    let shape = Shape::Primitive(Primitive::Sphere { radius_m: 0.06 });
    let flange = state.flange.position;
    let mut distances = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    // Lower the sphere onto the flange from above until it is 2 cm away.
    for mm in (0..400).rev() {
        let p = [flange[0], flange[1], flange[2] + f64::from(mm) * 1e-3];
        world
            .set_obstacle("inside", Pose::at(p), Some(shape.clone()))
            .expect("obstacle");
        world.distances_into(0.0, &mut distances);
        if distances.min_distance().unwrap_or(f64::INFINITY) <= 0.02 {
            break;
        }
    }
    (state, distances, target)
}

fn controller(strategy: ReactiveStrategy) -> Controller {
    let config = ReactiveConfig {
        strategy,
        ..ReactiveConfig::default()
    };
    Controller::new(Robot::panda(), &config, &PANDA_READY, 1.0 / 240.0)
}

fn bench(c: &mut Criterion) {
    let (mut state, distances, target) = inputs();
    let min = distances.min_distance().unwrap_or(f64::NAN);
    for (name, strategy) in [
        ("qp", ReactiveStrategy::Qp),
        ("seed", ReactiveStrategy::Seed),
    ] {
        let mut ctl = controller(strategy);
        let (_, report) = ctl.step(&state, &distances, &target).expect("step");
        eprintln!(
            "{name}: {} damper rows, min distance {min:.3} m, {:?}",
            report.active_constraints, report.condition
        );
        c.bench_function(&format!("{name}_tick_3_obstacles"), |b| {
            b.iter(|| {
                state.tick += 1;
                black_box(ctl.step(&state, &distances, &target).expect("step"))
            })
        });
    }
}

fn bench_relaxed(c: &mut Criterion) {
    let (mut state, distances, target) = relaxed_inputs();
    let mut ctl = controller(ReactiveStrategy::Qp);
    let (_, report) = ctl.step(&state, &distances, &target).expect("step");
    eprintln!(
        "qp relaxed: {} damper rows, min distance {:.3} m, {:?}",
        report.active_constraints,
        distances.min_distance().unwrap_or(f64::NAN),
        report.condition
    );
    c.bench_function("qp_tick_relaxed", |b| {
        b.iter(|| {
            // From rest every time: every tick is a relaxed one.
            ctl.reset();
            state.tick += 1;
            black_box(ctl.step(&state, &distances, &target).expect("step"))
        })
    });
}

fn tail() {
    let (mut state, distances, target) = inputs();
    let mut ctl = controller(ReactiveStrategy::Qp);
    let mut us = Vec::with_capacity(20_000);
    for _ in 0..20_000 {
        state.tick += 1;
        let started = Instant::now();
        black_box(ctl.step(&state, &distances, &target).expect("step"));
        us.push(started.elapsed().as_secs_f64() * 1e6);
    }
    us.sort_by(f64::total_cmp);
    let at = |p: f64| us[((p * us.len() as f64).ceil() as usize).clamp(1, us.len()) - 1];
    eprintln!(
        "qp tick, 20000 consecutive ticks: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        at(0.5),
        at(0.99),
        at(1.0)
    );
}

fn all(c: &mut Criterion) {
    bench(c);
    bench_relaxed(c);
    tail();
}

criterion_group!(benches, all);
criterion_main!(benches);
