//! Golden bytes: every message type and every enum variant, encoded and compared with a
//! frame assembled by hand from the layout in `messages/README.md`, then decoded back.
//! The two worked examples of the README are pinned as hex and looked up in the README
//! itself, so the document cannot drift from the code.

mod common;

use std::fmt::Debug;

use common::*;
use zenarm_messages::*;

/// `msg` must encode to exactly `expected` and decode back to itself.
fn golden<M: Message + PartialEq + Debug>(msg: &M, expected: Bytes) {
    let expected = expected.build();
    let got = encode(msg);
    assert_eq!(
        hex(&got),
        hex(&expected),
        "encoding of {msg:?} differs from the documented layout"
    );
    assert_eq!(decode::<M>(&expected).as_ref(), Ok(msg));
}

/// The README's worked JointState example.
const JOINT_STATE_HEX: &str = "05000100\
     f000000000000000\
     000000000000f03f\
     0200000000000000 000000000000e03f 000000000000f0bf\
     0200000000000000 0000000000000000 000000000000d03f\
     0200000000000000 000000000000f83f 00000000000000c0\
     333333333333d33f 0000000000000000 000000000000e03f\
     0000000000000000 0000000000000000 0000000000000000 000000000000f03f";

/// The README's worked ObstacleUpdate example: a sphere of radius 0.1 m at
/// (0.5, 0, 0.25), identity orientation.
const OBSTACLE_UPDATE_HEX: &str = "05000500\
     00\
     00000000\
     000000000000e03f 0000000000000000 000000000000d03f\
     0000000000000000 0000000000000000 0000000000000000 000000000000f03f\
     01\
     00000000\
     00000000\
     9a9999999999b93f";

fn readme_hex() -> String {
    include_str!("../README.md")
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect()
}

fn compact(hex: &str) -> String {
    hex.chars().filter(|c| !c.is_whitespace()).collect()
}

#[test]
fn joint_state_matches_layout_and_readme() {
    let layout = Bytes::header(1)
        .u64(240)
        .f64(1.0)
        .vec_f64(&[0.5, -1.0])
        .vec_f64(&[0.0, 0.25])
        .vec_f64(&[1.5, -2.0])
        .pose([0.3, 0.0, 0.5], IDENTITY);
    assert_eq!(hex(&layout.0), compact(JOINT_STATE_HEX));
    assert_eq!(layout.0.len(), 4 + 8 + 8 + 3 * (8 + 16) + 56);
    golden(&joint_state(), layout);
    assert!(
        readme_hex().contains(&compact(JOINT_STATE_HEX)),
        "README.md must show the JointState hex"
    );
}

#[test]
fn obstacle_update_sphere_matches_layout_and_readme() {
    let layout = Bytes::header(5)
        .none()
        .variant(0) // ObstacleAction::Set
        .pose([0.5, 0.0, 0.25], IDENTITY)
        .some()
        .variant(0) // Shape::Primitive
        .variant(0) // Primitive::Sphere
        .f64(0.1);
    assert_eq!(hex(&layout.0), compact(OBSTACLE_UPDATE_HEX));
    assert_eq!(layout.0.len(), 82);
    golden(&sphere_update(), layout);
    assert!(
        readme_hex().contains(&compact(OBSTACLE_UPDATE_HEX)),
        "README.md must show the ObstacleUpdate hex"
    );
}

#[test]
fn primitive_encodings() {
    // Option<u64>: tag 1 then the value; fixed-width u64 even for small values.
    golden(
        &ObstacleUpdate {
            apply_at_tick: Some(3),
            action: ObstacleAction::Remove,
        },
        Bytes::header(5).some().u64(3).variant(1),
    );
    // A unit variant is its u32 index alone.
    golden(
        &ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Remove,
        },
        Bytes::header(5).raw(&[0, 1, 0, 0, 0]),
    );
    // An empty Vec is a zero u64 count; a fixed array has no prefix.
    let msg = JointTarget {
        tick: 1,
        q: vec![2.0],
        qd: None,
    };
    assert_eq!(
        encode(&msg),
        [
            &[5u8, 0, 4, 0][..],
            &1u64.to_le_bytes(),
            &1u64.to_le_bytes(),
            &2.0f64.to_le_bytes(),
            &[0],
        ]
        .concat()
    );
}

#[test]
fn obstacle_update_every_primitive_and_shape() {
    let set = |shape: Option<Shape>| ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at([1.0, 2.0, 3.0]),
            shape,
        },
    };
    let prefix = || {
        Bytes::header(5)
            .none()
            .variant(0)
            .pose([1.0, 2.0, 3.0], IDENTITY)
    };

    golden(&set(None), prefix().none());
    golden(
        &set(Some(Shape::Primitive(Primitive::Box {
            size_m: [0.1, 0.2, 0.3],
        }))),
        prefix()
            .some()
            .variant(0)
            .variant(1)
            .array(&[0.1, 0.2, 0.3]),
    );
    golden(
        &set(Some(Shape::Primitive(Primitive::Capsule {
            radius_m: 0.05,
            length_m: 0.4,
        }))),
        prefix().some().variant(0).variant(2).f64(0.05).f64(0.4),
    );
    golden(
        &set(Some(Shape::Primitive(Primitive::Cylinder {
            radius_m: 0.05,
            length_m: 0.5,
        }))),
        prefix().some().variant(0).variant(3).f64(0.05).f64(0.5),
    );
    golden(
        &set(Some(tree())),
        prefix()
            .some()
            .variant(1) // Shape::Compound
            .len(2)
            .pose([0.0, 0.0, 0.25], IDENTITY)
            .variant(3)
            .f64(0.05)
            .f64(0.5)
            .pose([0.0, 0.0, 0.6], [0.0, 0.0, 1.0, 0.0])
            .variant(0)
            .f64(0.2),
    );
}

fn capsule_distance_bytes(b: Bytes) -> Bytes {
    b.u16(3)
        .u16(4)
        .f64(0.125)
        .array(&[0.1, 0.2, 0.3])
        .array(&[0.4, 0.5, 0.6])
        .array(&[1.0, 0.0, 0.0])
}

#[test]
fn distances() {
    let layout = Bytes::header(2)
        .u64(5)
        .f64(0.5)
        .len(1)
        .str("ball")
        .u16(0)
        .len(1);
    golden(&common::distances(), capsule_distance_bytes(layout));
    golden(
        &Distances {
            tick: 0,
            sim_time_s: 0.0,
            obstacles: vec![],
        },
        Bytes::header(2).u64(0).f64(0.0).len(0),
    );
}

#[test]
fn joint_target_with_and_without_velocity() {
    golden(
        &joint_target(),
        Bytes::header(4)
            .u64(9)
            .vec_f64(&[0.5, 0.25])
            .some()
            .vec_f64(&[-1.0, 2.0]),
    );
    golden(
        &JointTarget {
            qd: None,
            ..joint_target()
        },
        Bytes::header(4).u64(9).vec_f64(&[0.5, 0.25]).none(),
    );
}

#[test]
fn sim_event_every_kind() {
    let expected: Vec<Bytes> = {
        let p = || Bytes::header(3).u64(12).f64(0.05);
        vec![
            p().variant(0).str("mpc").variant(0).str("bad"),
            p().variant(0).str("mpc").variant(1),
            p().variant(0).str("mpc").variant(2).u32(7).u32(6),
            p().variant(0).str("mpc").variant(3),
            p().variant(0).str("mpc").variant(4).u64(7).u64(30),
            p().variant(1).str("qp").u64(0b101),
            p().variant(2).str("qp").f64(0.25),
            p().variant(3).str("qp"),
            p().variant(4).str("qp").str("mpc"),
            p().variant(5).str("b").str("no shape"),
            p().variant(6).str("b").u16(5),
            p().variant(7).str("b").u16(5),
            p().variant(8).u64(3).f64(0.001),
            p().variant(9)
                .str("cmd/reactive,status/hybrid-planner")
                .u64(2),
            p().variant(10),
            p().variant(11).str("cmd/reactive").u64(41),
            p().variant(12).str("obstacles").u64(9),
            p().variant(13).str("reactive"),
            p().variant(14).str("reactive"),
            p().variant(15).str("q[2] is NaN"),
        ]
    };
    let kinds = sim_event_kinds();
    assert_eq!(kinds.len(), expected.len());
    for (kind, bytes) in kinds.into_iter().zip(expected) {
        golden(&sim_event(kind), bytes);
    }
}

#[test]
fn control_request_every_variant() {
    let cases = vec![
        (
            ControlRequest::Reset { q: None },
            Bytes::header(6).variant(0).none(),
        ),
        (
            ControlRequest::Reset {
                q: Some(vec![0.0, 1.0]),
            },
            Bytes::header(6).variant(0).some().vec_f64(&[0.0, 1.0]),
        ),
        (ControlRequest::Pause, Bytes::header(6).variant(1)),
        (ControlRequest::Resume, Bytes::header(6).variant(2)),
        (
            ControlRequest::Step { ticks: 10 },
            Bytes::header(6).variant(3).u32(10),
        ),
        (
            ControlRequest::SelectSource {
                source: "reactive".into(),
            },
            Bytes::header(6).variant(4).str("reactive"),
        ),
        (ControlRequest::Snapshot, Bytes::header(6).variant(5)),
    ];
    for (msg, bytes) in cases {
        golden(&msg, bytes);
    }
}

fn tree_bytes(b: Bytes) -> Bytes {
    b.variant(1)
        .len(2)
        .pose([0.0, 0.0, 0.25], IDENTITY)
        .variant(3)
        .f64(0.05)
        .f64(0.5)
        .pose([0.0, 0.0, 0.6], [0.0, 0.0, 1.0, 0.0])
        .variant(0)
        .f64(0.2)
}

fn obstacle_state_bytes(b: Bytes) -> Bytes {
    tree_bytes(b.str("tree").pose([0.6, 0.1, 0.0], IDENTITY))
}

#[test]
fn control_reply_every_variant() {
    golden(
        &ControlReply::Done { tick: 4 },
        Bytes::header(7).variant(0).u64(4),
    );
    golden(
        &ControlReply::Refused {
            detail: "paused".into(),
        },
        Bytes::header(7).variant(2).str("paused"),
    );
    let snapshot = Bytes::header(7)
        .variant(1)
        .u64(100)
        .f64(0.5)
        .f64(0.005)
        .bool(true)
        .bool(false)
        .str("reactive")
        .len(2)
        .str("base")
        .str("link1")
        .vec_f64(&[0.1])
        .len(1)
        .u16(1)
        .array(&[0.0, 0.0, 0.1])
        .array(&[0.0, 0.0, 0.3])
        .f64(0.06)
        .len(1);
    golden(
        &ControlReply::Snapshot(world_snapshot()),
        obstacle_state_bytes(snapshot),
    );
}

#[test]
fn plan_request_every_task_obstacles_and_objective() {
    let weights = |b: Bytes| b.f64(100.0).f64(1.0).f64(0.5).f64(0.0);
    let waypoints = Bytes::header(8)
        .vec_f64(&[0.0, 0.5])
        .bool(false)
        .variant(0) // PlanTask::Waypoints
        .len(2)
        .f64(0.0)
        .array(&[0.5, 0.0, 0.5])
        .f64(1.0)
        .array(&[0.5, 0.25, 0.5])
        .u32(50)
        .f64(0.02);
    let waypoints = weights(waypoints)
        .f64(0.05)
        .variant(0) // PlanObstacles::FromSim
        .variant(0) // PlanObjective::Constrained
        .u32(30)
        .len(0) // no obstacle tracks
        .f64(0.75)
        .f64(0.02)
        .f64(2.5);
    golden(&plan_request(), waypoints);

    let circle = Bytes::header(8)
        .vec_f64(&[0.0, 0.5])
        .bool(true)
        .variant(1) // PlanTask::Circle
        .array(&[0.5, 0.0, 0.4])
        .f64(0.15)
        .f64(1.5)
        .array(&[0.0, 0.0, 1.0])
        .f64(-0.5)
        .u32(50)
        .f64(0.02);
    let circle = weights(circle).f64(0.05).variant(1).len(1); // PlanObstacles::Given
    let circle = obstacle_state_bytes(circle)
        .variant(1) // PlanObjective::Report
        .u32(30)
        .len(1) // one obstacle track
        .str("tree")
        .len(2)
        .f64(0.0)
        .pose([0.6, 0.1, 0.0], [0.0, 0.0, 0.0, 1.0])
        .f64(0.5)
        .pose([0.6, -0.1, 0.0], [0.0, 0.0, 0.0, 1.0])
        .f64(0.75)
        .f64(0.02)
        .f64(2.5);
    golden(
        &PlanRequest {
            free_start: true,
            task: circle_task(),
            obstacles: PlanObstacles::Given(vec![obstacle_state()]),
            objective: PlanObjective::Report,
            obstacle_tracks: vec![tree_track()],
            ..plan_request()
        },
        circle,
    );
}

#[test]
fn planned_trajectory_every_status() {
    for (index, status) in [
        SolveStatus::Converged,
        SolveStatus::Infeasible,
        SolveStatus::IterationLimit,
        SolveStatus::Failed,
    ]
    .into_iter()
    .enumerate()
    {
        let layout = Bytes::header(12)
            .u64(3)
            .u64(240)
            .f64(1.25)
            .f64(0.125)
            .len(2)
            .vec_f64(&[0.0, 0.5])
            .vec_f64(&[0.25, 0.5])
            .len(2)
            .vec_f64(&[0.0, 0.0])
            .vec_f64(&[1.0, -0.5])
            .variant(index as u32)
            .f64(0.0625);
        golden(&planned_trajectory(status), layout);
    }
}

#[test]
fn trajectory_every_status() {
    for (index, status) in [
        SolveStatus::Converged,
        SolveStatus::Infeasible,
        SolveStatus::IterationLimit,
        SolveStatus::Failed,
    ]
    .into_iter()
    .enumerate()
    {
        let layout = Bytes::header(9)
            .f64(0.02)
            .len(2)
            .vec_f64(&[0.0, 0.5])
            .vec_f64(&[0.125, 0.5])
            .variant(index as u32)
            .u32(7)
            .u32(3)
            .f64(0.75)
            .f64(2.5)
            .f64(0.0625)
            .len(1)
            .array(&[10.0, 6.0, 3.0, 1.0, 0.001, 0.25, 0.5])
            .str("ok");
        golden(&trajectory(status), layout);
    }
}

#[test]
fn flange_goal() {
    golden(
        &common::flange_goal(),
        Bytes::header(11)
            .array(&[0.5, 0.0, 0.25])
            .array(&[0.0, 0.125, -1.0]),
    );
}

#[test]
fn node_status_every_condition() {
    let body = |b: Bytes| {
        b.u32(8)
            .u32(3)
            .some()
            .f64(0.125)
            .u64(5)
            .u64(2)
            .some()
            .f64(37.5)
    };
    golden(
        &node_status(NodeCondition::Nominal),
        body(Bytes::header(10).u64(42).f64(12.5).variant(0)),
    );
    golden(
        &node_status(NodeCondition::Fallback {
            detail: "qp infeasible".into(),
        }),
        body(
            Bytes::header(10)
                .u64(42)
                .f64(12.5)
                .variant(1)
                .str("qp infeasible"),
        ),
    );
    golden(
        &node_status(NodeCondition::Idle {
            detail: "no goal".into(),
        }),
        body(
            Bytes::header(10)
                .u64(42)
                .f64(12.5)
                .variant(2)
                .str("no goal"),
        ),
    );
    golden(
        &node_status(NodeCondition::Degraded {
            detail: "no plan".into(),
        }),
        body(
            Bytes::header(10)
                .u64(42)
                .f64(12.5)
                .variant(3)
                .str("no plan"),
        ),
    );
    golden(
        &NodeStatus {
            min_distance_m: None,
            ..node_status(NodeCondition::Nominal)
        },
        Bytes::header(10)
            .u64(42)
            .f64(12.5)
            .variant(0)
            .u32(8)
            .u32(3)
            .none()
            .u64(5)
            .u64(2)
            .some()
            .f64(37.5),
    );
}

#[test]
fn every_sample_round_trips() {
    for (kind, bytes) in samples() {
        assert_eq!(peek_kind(&bytes), Ok(kind));
        assert_eq!(reencode(kind, &bytes), Ok(bytes.clone()), "{kind}");
    }
}
