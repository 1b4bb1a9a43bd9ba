//! Issue 16, item 5: the optimizer node solved a plan request on its tick thread, so
//! while one large plan was being solved no state was answered (in lockstep the sim
//! waits, in realtime every tick went unanswered). Expected: the plan is solved on the
//! node's plan solver thread, and the states keep being answered meanwhile.
//!
//! Over real Zenoh sessions on loopback: the node as the hybrid's planner in lockstep (a
//! status for every state), against a scripted sim (states on `sim/state`, `Snapshot`
//! answered on `sim/snapshot`). A client asks for a large plan (2000 steps, up to 1000
//! iterations); the script then publishes one state at a time, waiting for its status,
//! and counts the statuses that come before the plan's reply. Solved on the tick thread
//! that count is 0 (the first state waits behind the solve); off it, the ticks go on. The
//! test stops after a bounded number of ticks; shutting the node down ends the solve.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use zenarm_config::optimizer::HybridConfig;
use zenarm_config::scenario::Task;
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, JointState, NodeStatus, ObstacleState, PlanObjective, PlanObstacles, PlanRequest,
    PlanTask, PlanWeights, Pose, Primitive, Shape, WorldSnapshot, decode, encode, keys,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::OptimizerNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenoh::Wait;

const SOURCE: &str = "hybrid-planner";

/// Ticks the script runs at most while the plan solves.
const TICKS: u64 = 60;

/// The statuses that must come before the reply.
const AT_LEAST: u64 = 10;

fn ready_flange() -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

fn config() -> Config {
    let mut config = Config::default();
    config.sim.mode = TimeMode::Lockstep;
    config.optimizer.source = SOURCE.into();
    config.optimizer.hybrid_task = Some(Task::Hold { p: ready_flange() });
    config.optimizer.hybrid = HybridConfig {
        horizon_s: 1.2,
        cold_iterations: 5,
        iterations: 1,
        min_remaining_s: 0.5,
        ..HybridConfig::default()
    };
    config
}

fn state(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / 240.0,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
    ObstacleState {
        id: id.into(),
        pose: Pose::at(p),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    }
}

fn world() -> WorldSnapshot {
    WorldSnapshot {
        tick: 0,
        sim_time_s: 0.0,
        dt_s: 1.0 / 240.0,
        paused: false,
        lockstep: true,
        active_source: "hybrid".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles: vec![ball("ball", [0.0, 0.8, 0.3])],
    }
}

/// 100 s of a fast circle, 2000 steps, obstacles on the way: seconds of solving.
fn large_request() -> PlanRequest {
    PlanRequest {
        start: PANDA_READY.to_vec(),
        free_start: true,
        task: PlanTask::Circle {
            centre: [0.45, 0.0, 0.5],
            radius_m: 0.15,
            angular_speed_rad_s: 3.0,
            normal: [0.0, 0.0, 1.0],
            phase_rad: 0.0,
        },
        steps: 2000,
        dt_s: 0.05,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: 0.05,
        obstacles: PlanObstacles::Given(vec![
            ball("a", [0.6, 0.0, 0.5]),
            ball("b", [0.45, 0.15, 0.5]),
            ball("c", [0.3, 0.0, 0.5]),
            ball("d", [0.45, -0.15, 0.5]),
        ]),
        objective: PlanObjective::Constrained,
        max_iterations: 1000,
        obstacle_tracks: Vec::new(),
        limit_scale: 1.0,
        joint_margin_rad: 0.0,
        max_solve_s: 0.0,
    }
}

fn statuses(
    session: &zenoh::Session,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Receiver<NodeStatus>)> {
    let (tx, rx) = channel();
    let subscriber = session
        .declare_subscriber(keys::status("panda", SOURCE)?)
        .callback(move |sample| {
            if let Ok(m) = decode::<NodeStatus>(&sample.payload().to_bytes()) {
                let _ = tx.send(m);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    Ok((subscriber, rx))
}

#[test]
fn ticks_are_answered_while_a_large_plan_is_solved() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let sim = net.session()?;
    let _control = sim
        .declare_queryable(keys::snapshot("panda")?)
        .callback(|query| {
            let key = query.key_expr().clone();
            let _ = query
                .reply(key, encode(&ControlReply::Snapshot(world())))
                .wait();
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("queryable: {e}"))?;
    let _alive = sim
        .liveliness()
        .declare_token(keys::alive("panda", "sim")?)
        .wait()
        .map_err(|e| anyhow::anyhow!("token: {e}"))?;
    let watcher = net.session()?;
    let (_subscriber, statuses) = statuses(&watcher)?;
    let shutdown = Shutdown::new();
    let node = OptimizerNode::new(&config())?.spawn(net.session()?, shutdown.clone())?;
    let result = (|| -> anyhow::Result<u64> {
        zenarm_runtime::wait_alive(
            &watcher,
            &keys::alive("panda", SOURCE)?,
            Duration::from_secs(10),
        )?;
        // Let the node's subscriptions reach the hub before the first state.
        std::thread::sleep(Duration::from_millis(300));
        let replied = Arc::new(AtomicBool::new(false));
        let flag = replied.clone();
        let client = net.session()?;
        client
            .get(keys::plan("panda")?)
            .payload(encode(&large_request()))
            .timeout(Duration::from_secs(120))
            .callback(move |_| flag.store(true, Ordering::SeqCst))
            .wait()
            .map_err(|e| anyhow::anyhow!("plan query: {e}"))?;
        // The request reaches the node before the first state does.
        std::thread::sleep(Duration::from_millis(100));
        let state_key = keys::state("panda")?;
        let mut before_reply = 0;
        for tick in 0..TICKS {
            sim.put(state_key.clone(), encode(&state(tick)))
                .wait()
                .map_err(|e| anyhow::anyhow!("put: {e}"))?;
            // Solved on the tick thread, this status would wait for the whole solve.
            let Ok(status) = statuses.recv_timeout(Duration::from_secs(5)) else {
                break;
            };
            assert_eq!(status.tick, tick);
            if replied.load(Ordering::SeqCst) {
                break;
            }
            before_reply += 1;
            if before_reply >= AT_LEAST && tick >= AT_LEAST {
                break;
            }
        }
        drop(client);
        Ok(before_reply)
    })();
    shutdown.trigger();
    node.join()
        .map_err(|_| anyhow::anyhow!("the node panicked"))??;
    let before_reply = result?;
    assert!(
        before_reply >= AT_LEAST,
        "only {before_reply} states answered while the plan was being solved"
    );
    Ok(())
}
