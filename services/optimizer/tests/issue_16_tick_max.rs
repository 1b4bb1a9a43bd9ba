//! Issue 16, item 7: `tick + 1` on a JointState with tick u64::MAX panicked in debug
//! builds (the reactive QP's, `services/reactive/tests/issue_16_tick_max.rs`). The
//! optimizer's cores take the same states: here a state at u64::MAX goes through the MPC
//! tracking and the hybrid's planner (through [`OptimizerCore`], as the node feeds it),
//! followed by a repeat and a tick going back to 0 (a reset). Expected: no panic, every
//! state answered with its own tick, the repeat answered the same, the reset re-planned.

use zenarm_config::scenario::Task;
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{JointState, ObstacleState, Pose, Primitive, Shape, WorldSnapshot};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::{Inbound, OptimizerCore, Output};

fn state(tick: u64, sim_time_s: f64) -> JointState {
    JointState {
        tick,
        sim_time_s,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

fn world(tick: u64, sim_time_s: f64) -> WorldSnapshot {
    WorldSnapshot {
        tick,
        sim_time_s,
        dt_s: 1.0 / 240.0,
        paused: false,
        lockstep: true,
        active_source: "optimizer".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles: vec![ObstacleState {
            id: "ball".into(),
            pose: Pose::at([0.0, 0.8, 0.3]),
            shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        }],
    }
}

fn hold() -> Task {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    Task::Hold { p: [p.x, p.y, p.z] }
}

/// The tick of what `core` answered to a state at `tick` (the snapshot answered).
fn answer(core: &mut OptimizerCore<()>, tick: u64, sim_time_s: f64) -> Option<u64> {
    let mut out = core.handle(Inbound::State(state(tick, sim_time_s)));
    if matches!(out, Output::NeedSnapshot) {
        out = core.snapshot(Some(&world(tick, sim_time_s)));
    }
    match out {
        Output::Tick(a) => {
            let target = a.target.expect("a target");
            assert_eq!(target.tick, tick);
            Some(a.status.tick)
        }
        Output::Hybrid(out) => out.status.map(|s| s.tick),
        _ => None,
    }
}

fn run(config: &Config) {
    let mut core = OptimizerCore::new(Robot::panda(), config);
    // Sim times one tick apart, whatever the tick numbers.
    let script = [
        (u64::MAX - 1, 1.0),
        (u64::MAX, 1.0 + 1.0 / 240.0),
        (u64::MAX, 1.0 + 1.0 / 240.0),
        (0, 0.0),
        (1, 1.0 / 240.0),
    ];
    for (tick, t) in script {
        assert_eq!(answer(&mut core, tick, t), Some(tick), "tick {tick}");
    }
}

#[test]
fn the_mpc_answers_tick_u64_max_and_a_reset_after_it() {
    let mut config = Config::default();
    config.optimizer.mpc_task = Some(hold());
    run(&config);
}

#[test]
fn the_hybrid_planner_answers_tick_u64_max_and_a_reset_after_it() {
    let mut config = Config::default();
    config.sim.mode = TimeMode::Lockstep;
    config.optimizer.hybrid_task = Some(hold());
    run(&config);
}
