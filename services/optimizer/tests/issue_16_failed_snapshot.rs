//! Issue 16, item 7: a `Snapshot` query the sim did not answer kept the MPC (and the
//! hybrid's planner) on the obstacles of the last answer while reporting `Nominal`.
//! Expected: while the last snapshot went unanswered the status is `Degraded`, saying
//! so and when the obstacles were seen; the next snapshot that answers makes it
//! `Nominal` again. Driven through the cores with a stepped sim clock (tick `k` at
//! `k / 240` s), a failed query handed in as `None` as the node does.

mod common;

use zenarm_config::scenario::Task;
use zenarm_messages::{
    JointState, NodeCondition, NodeStatus, ObstacleState, Pose, Primitive, Shape, WorldSnapshot,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::tracking::{TrackingAnswer, TrackingCore};
use zenarm_optimizer::{HybridAnswer, HybridCore, Mpc, MpcSettings};

const RATE_HZ: f64 = 240.0;

fn rest(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / RATE_HZ,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

fn ready_flange() -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

fn world(tick: u64) -> WorldSnapshot {
    WorldSnapshot {
        tick,
        sim_time_s: tick as f64 / RATE_HZ,
        dt_s: 1.0 / RATE_HZ,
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

fn degraded_by_stale(status: &NodeStatus) -> bool {
    matches!(&status.condition, NodeCondition::Degraded { detail }
        if detail.contains("did not answer the Snapshot"))
}

/// Whether the sim answers the snapshot asked at `tick`: it does until tick 24, then
/// not until tick 60.
fn sim_answers(tick: u64) -> bool {
    !(24..60).contains(&tick)
}

#[test]
fn the_mpc_reports_a_failed_snapshot_as_degraded_until_one_answers() {
    let mpc = Mpc::new(Robot::panda(), MpcSettings::default());
    let mut core = TrackingCore::new(mpc, Task::Hold { p: ready_flange() }, 3, 1.0 / RATE_HZ);
    let mut failed_at = None;
    let mut recovered_at = None;
    for tick in 0..80 {
        let (answer, asked) = match core.state(&rest(tick)) {
            TrackingAnswer::Publish(a) => (a, false),
            TrackingAnswer::NeedSnapshot => {
                let w = world(tick);
                let a = core
                    .snapshot(sim_answers(tick).then_some(&w))
                    .expect("the state waits");
                (a, true)
            }
        };
        let status = answer.status;
        assert!(answer.target.is_some(), "tick {tick}: a target all along");
        if asked && !sim_answers(tick) {
            failed_at.get_or_insert(tick);
        }
        if asked && failed_at.is_some() && sim_answers(tick) {
            recovered_at.get_or_insert(tick);
        }
        let stale = failed_at.is_some() && recovered_at.is_none();
        if stale {
            assert!(
                degraded_by_stale(&status),
                "tick {tick}: {:?}",
                status.condition
            );
        } else {
            assert_eq!(status.condition, NodeCondition::Nominal, "tick {tick}");
        }
    }
    assert!(failed_at.is_some() && recovered_at.is_some());
}

#[test]
fn the_hybrid_reports_a_failed_snapshot_as_degraded_until_one_answers() {
    let task = Task::Hold { p: ready_flange() };
    let mut core = HybridCore::new(
        Robot::panda(),
        task,
        common::short_plan_settings(0.25),
        true,
    );
    let mut failed_at = None;
    let mut recovered_at = None;
    for tick in 0..80 {
        let (out, asked) = match core.state(&rest(tick)) {
            HybridAnswer::Publish(out) => (out, false),
            HybridAnswer::NeedSnapshot => {
                let w = world(tick);
                let out = core
                    .snapshot(sim_answers(tick).then_some(&w))
                    .expect("the state waits");
                (out, true)
            }
        };
        let status = out.status.expect("a status for every state");
        if asked && !sim_answers(tick) {
            failed_at.get_or_insert(tick);
        }
        if asked && failed_at.is_some() && sim_answers(tick) {
            recovered_at.get_or_insert(tick);
        }
        let stale = failed_at.is_some() && recovered_at.is_none();
        if stale {
            assert!(
                degraded_by_stale(&status),
                "tick {tick}: {:?}",
                status.condition
            );
        } else {
            assert_eq!(status.condition, NodeCondition::Nominal, "tick {tick}");
        }
    }
    assert!(failed_at.is_some() && recovered_at.is_some());
}
