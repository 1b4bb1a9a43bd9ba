//! Criterion benches of one sim tick: the physics step plus all capsule-obstacle
//! distances, with 1 and with 3 obstacles near the arm (and the same at the full solver
//! iterations every tick, the baseline of issue 17), and with 16 to 1024 obstacle
//! parts around it (the part budget); and the node's whole per-tick
//! work without the network (SimCore step, events, encoding JointState and Distances).
//!
//! Run: `cargo bench -p zenarm-sim --bench tick`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use zenarm_config::SimConfig;
use zenarm_messages::{
    Distances, JointTarget, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, encode,
    encode_into,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_sim::{SimCore, World, WorldSettings};

const SPHERES: [[f64; 3]; 3] = [[0.5, 0.0, 0.5], [0.3, 0.3, 0.4], [0.2, -0.3, 0.7]];

/// The world of `config` with the first `obstacles` spheres of [`SPHERES`].
fn world_with(obstacles: usize, config: &SimConfig) -> World {
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(config, &robot).expect("settings");
    let mut world = World::new(robot, settings, &PANDA_READY).expect("world");
    for (i, p) in SPHERES.iter().take(obstacles).enumerate() {
        let shape = Shape::Primitive(Primitive::Sphere { radius_m: 0.08 });
        world
            .set_obstacle(&format!("s{i}"), Pose::at(*p), Some(shape))
            .expect("obstacle");
    }
    world
}

/// Benches one tick of `w` as `name`: a moving target (it keeps the drives and the
/// solver busy), the step, and every distance.
fn bench_tick(c: &mut Criterion, name: &str, mut w: World) {
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    let mut target = PANDA_READY;
    c.bench_function(name, |b| {
        b.iter(|| {
            target[0] = 0.3 * (w.tick() as f64 / 240.0).sin();
            w.set_target(&target, None);
            w.step();
            w.distances_into(0.0, &mut out);
            black_box(&out);
        })
    });
}

fn bench(c: &mut Criterion) {
    // The baseline in the same run: every tick at the full solver iterations, as every
    // tick was before free motion took fewer (issue 17).
    let every_tick_full = SimConfig {
        free_motion_solver_iterations: SimConfig::default().solver_iterations,
        ..SimConfig::default()
    };
    for (n, config, suffix) in [
        (1, SimConfig::default(), ""),
        (3, SimConfig::default(), ""),
        (1, every_tick_full.clone(), "_every_tick_full_iterations"),
        (3, every_tick_full, "_every_tick_full_iterations"),
    ] {
        bench_tick(
            c,
            &format!("tick_physics_plus_distances_{n}_obstacle{suffix}"),
            world_with(n, &config),
        );
    }
    // The part budget (`sim.max_obstacle_parts`): N single-sphere obstacles on a shell
    // 0.25 to 0.45 m beyond the arm's reach of the ready pose (every one in the distance
    // work, none touching), against the tick's period (4.17 ms at 240 Hz).
    for n in [16, 64, 256, 1024] {
        let mut w = world_with(0, &SimConfig::default());
        for i in 0..n {
            let a = i as f64 * 2.399_963; // golden angle: spread over the shell
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let radius = 1.3 + 0.2 * (i % 2) as f64;
            let p = [radius * r * a.cos(), radius * r * a.sin(), 0.4 + radius * z];
            let shape = Shape::Primitive(Primitive::Sphere { radius_m: 0.03 });
            w.set_obstacle(&format!("s{i}"), Pose::at(p), Some(shape))
                .expect("obstacle");
        }
        bench_tick(
            c,
            &format!("tick_physics_plus_distances_{n}_obstacle_parts"),
            w,
        );
    }
    let robot = Robot::panda();
    let mut core = SimCore::new(robot, &SimConfig::default(), &PANDA_READY).expect("core");
    let sphere = ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at(SPHERES[0]),
            shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.08 })),
        },
    };
    core.handle_obstacle("s0", Some(&encode(&sphere)));
    let mut buffer = Vec::with_capacity(4096);
    let mut q = PANDA_READY;
    c.bench_function("node_tick_without_network_1_obstacle", |b| {
        b.iter(|| {
            q[0] = 0.3 * (core.tick() as f64 / 240.0).sin();
            let target = encode(&JointTarget {
                tick: core.tick(),
                q: q.to_vec(),
                qd: None,
            });
            core.handle_command("reactive", &target);
            core.step();
            encode_into(core.state(), &mut buffer);
            black_box(&buffer);
            encode_into(core.distances(), &mut buffer);
            black_box(&buffer);
            black_box(core.take_events());
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
