//! The sim node's logic without Zenoh, driven by scripted inputs: tick-tagged obstacle
//! updates, lockstep answers, contact events, pause and step, reset.

use zenarm_config::SimConfig;
use zenarm_messages::{
    ControlReply, ControlRequest, JointTarget, NodeStatus, ObstacleAction, ObstacleUpdate, Pose,
    Primitive, Shape, SimEventKind, encode,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_sim::{ControlOutcome, SimCore};

fn core(config: &SimConfig) -> SimCore {
    SimCore::new(Robot::panda(), config, &PANDA_READY).expect("core")
}

fn sphere(position: [f64; 3], radius: f64, at: Option<u64>) -> Vec<u8> {
    encode(&ObstacleUpdate {
        apply_at_tick: at,
        action: ObstacleAction::Set {
            pose: Pose::at(position),
            shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: radius })),
        },
    })
}

#[test]
fn an_update_tagged_for_a_future_tick_waits_for_that_tick() {
    let mut c = core(&SimConfig::default());
    c.handle_obstacle("ball", Some(&sphere([0.8, 0.0, 0.5], 0.05, Some(5))));
    for tick in 1..=6 {
        c.step();
        let present = !c.distances().obstacles.is_empty();
        assert_eq!(present, tick >= 5, "tick {tick}");
    }
}

/// An update tagged for the next tick is not in the world the sim reports for the current
/// one (a Snapshot taken while a lockstep sim waits), only from that tick's step on.
#[test]
fn an_update_tagged_for_the_next_tick_is_not_in_the_current_snapshot() {
    let mut c = core(&SimConfig::default());
    c.handle_obstacle("ball", Some(&sphere([0.8, 0.0, 0.5], 0.05, None)));
    c.handle_obstacle("ball", Some(&sphere([0.7, 0.0, 0.5], 0.05, Some(1))));
    let x = |c: &SimCore| c.snapshot().obstacles[0].pose.position[0];
    assert_eq!(x(&c), 0.8, "tick 0 still has the ball where tick 0 put it");
    c.step();
    assert_eq!(x(&c), 0.7, "tick 1 applied its update");
}

#[test]
fn lockstep_is_answered_by_the_active_source_and_the_obstacle_drivers() {
    let mut config = SimConfig::default();
    config.lockstep.obstacles = vec!["ball".into()];
    let mut c = core(&config);
    assert!(!c.lockstep_answered());
    let target = |tick| {
        encode(&JointTarget {
            tick,
            q: PANDA_READY.to_vec(),
            qd: None,
        })
    };
    c.handle_command("reactive", &target(7)); // answers another tick
    assert!(!c.lockstep_answered());
    c.handle_command("reactive", &target(0));
    assert!(
        !c.lockstep_answered(),
        "the obstacle driver has not answered yet"
    );
    c.handle_obstacle("ball", Some(&sphere([0.8, 0.0, 0.5], 0.05, Some(2))));
    assert!(
        !c.lockstep_answered(),
        "an update for tick 2 does not answer tick 0"
    );
    c.handle_obstacle("ball", Some(&sphere([0.8, 0.0, 0.5], 0.05, Some(1))));
    assert!(c.lockstep_answered());
    c.step();
    assert!(!c.lockstep_answered(), "each tick needs new answers");
    c.record_lockstep_miss();
    let events = c.take_events();
    assert!(events.iter().any(|e| matches!(
        &e.kind,
        SimEventKind::LockstepMiss { participant, total: 1 } if participant == "cmd/reactive,obstacles/ball"
    )));
}

/// A listed participant answers a tick with its NodeStatus for that tick; statuses of
/// other ticks, of unlisted nodes and undecodable bytes do not count.
#[test]
fn lockstep_waits_for_the_participants_statuses() {
    let mut config = SimConfig::default();
    config.lockstep.participants = vec!["hybrid-planner".into()];
    let mut c = core(&config);
    c.handle_command(
        "reactive",
        &encode(&JointTarget {
            tick: 0,
            q: PANDA_READY.to_vec(),
            qd: None,
        }),
    );
    assert!(!c.lockstep_answered(), "the planner has not answered");
    c.handle_status("hybrid-planner", &encode(&NodeStatus::nominal(3)));
    c.handle_status("other", &encode(&NodeStatus::nominal(0)));
    c.handle_status("hybrid-planner", b"garbage");
    assert!(!c.lockstep_answered());
    c.handle_status("hybrid-planner", &encode(&NodeStatus::nominal(0)));
    assert!(c.lockstep_answered());
    c.step();
    assert!(!c.lockstep_answered(), "each tick needs new answers");
    c.record_lockstep_miss();
    let events = c.take_events();
    assert!(events.iter().any(|e| matches!(
        &e.kind,
        SimEventKind::LockstepMiss { participant, total: 1 }
            if participant == "cmd/reactive,status/hybrid-planner"
    )));
    // A participant whose liveliness token went is not waited for, until it is back.
    c.handle_command(
        "reactive",
        &encode(&JointTarget {
            tick: 1,
            q: PANDA_READY.to_vec(),
            qd: None,
        }),
    );
    assert!(!c.lockstep_answered());
    c.participant_alive("other", false);
    assert!(!c.lockstep_answered(), "an unlisted node changes nothing");
    c.participant_alive("hybrid-planner", false);
    assert!(
        c.lockstep_answered(),
        "a gone participant is not waited for"
    );
    c.participant_alive("hybrid-planner", true);
    assert!(!c.lockstep_answered(), "back: waited for again");
}

#[test]
fn touching_an_obstacle_begins_and_ends_a_contact() {
    let mut c = core(&SimConfig::default());
    let flange = c.state().flange.position;
    c.handle_obstacle("ball", Some(&sphere(flange, 0.05, None)));
    c.step();
    let begins: Vec<u16> = c
        .take_events()
        .into_iter()
        .filter_map(|e| match e.kind {
            SimEventKind::ContactBegin {
                obstacle_id,
                link_index,
            } if obstacle_id == "ball" => Some(link_index),
            _ => None,
        })
        .collect();
    assert!(
        begins.contains(&7),
        "the flange's link touches the ball: {begins:?}"
    );
    c.handle_obstacle("ball", None); // a Zenoh delete removes it
    c.step();
    let ends = c
        .take_events()
        .into_iter()
        .filter(|e| matches!(e.kind, SimEventKind::ContactEnd { .. }))
        .count();
    assert_eq!(ends, begins.len());
}

#[test]
fn pause_step_and_reset() {
    let mut c = core(&SimConfig::default());
    c.step();
    assert!(matches!(
        c.handle_control(ControlRequest::Pause),
        ControlOutcome::Reply(ControlReply::Done { tick: 1 })
    ));
    assert!(!c.may_step());
    assert_eq!(
        c.handle_control(ControlRequest::Step { ticks: 2 }),
        ControlOutcome::ReplyAtTick(3)
    );
    assert!(c.may_step());
    c.step();
    c.step();
    assert!(!c.may_step(), "two steps used the budget");
    c.handle_control(ControlRequest::Resume);
    assert!(matches!(
        c.handle_control(ControlRequest::Step { ticks: 1 }),
        ControlOutcome::Reply(ControlReply::Refused { .. })
    ));
    let mut q = PANDA_READY.to_vec();
    q[0] = 0.5;
    assert_eq!(
        c.handle_control(ControlRequest::Reset { q: Some(q) }),
        ControlOutcome::Reply(ControlReply::Done { tick: 0 })
    );
    assert_eq!((c.tick(), c.state().q[0]), (0, 0.5));
    assert!(
        c.take_events()
            .iter()
            .any(|e| e.kind == SimEventKind::Reset)
    );
}

#[test]
fn invalid_obstacle_updates_leave_the_world_unchanged() {
    let mut c = core(&SimConfig::default());
    c.handle_obstacle("ball", Some(&sphere([0.8, 0.0, 0.5], 0.05, None)));
    let before = c.snapshot().obstacles;
    for (id, payload) in [
        ("ball", sphere([0.1, 0.0, 0.5], -1.0, None)),
        ("ball", sphere([f64::INFINITY, 0.0, 0.5], 0.1, None)),
        ("ball", vec![0, 1, 2]),
        ("bad*id", sphere([0.1, 0.0, 0.5], 0.1, None)),
    ] {
        c.handle_obstacle(id, Some(&payload));
    }
    assert_eq!(c.snapshot().obstacles, before);
    let rejected = c
        .take_events()
        .into_iter()
        .filter(|e| matches!(e.kind, SimEventKind::ObstacleRejected { .. }))
        .count();
    assert_eq!(rejected, 4);
}

#[test]
fn the_world_holds_at_most_max_obstacles() {
    let mut c = core(&SimConfig::default());
    let limit = zenarm_messages::MAX_OBSTACLES;
    for i in 0..=limit {
        c.handle_obstacle(
            &format!("o{i}"),
            Some(&sphere([5.0 + i as f64, 0.0, 0.0], 0.01, None)),
        );
    }
    assert_eq!(c.snapshot().obstacles.len(), limit);
    let rejected = c
        .take_events()
        .into_iter()
        .filter(|e| matches!(&e.kind, SimEventKind::ObstacleRejected { obstacle_id, .. } if *obstacle_id == format!("o{limit}")))
        .count();
    assert_eq!(rejected, 1);
    // Moving an existing one is still fine.
    c.handle_obstacle("o0", Some(&sphere([6.0, 0.0, 0.0], 0.01, None)));
    assert!(c.take_events().is_empty());
}

/// A rejected update on a long key with multi-byte characters is quoted cut on a
/// character boundary (the cut used to land inside a character and panic).
#[test]
fn a_long_non_ascii_obstacle_key_is_rejected_without_panicking() {
    let mut c = core(&SimConfig::default());
    let key = format!("a{}", "é".repeat(3000)); // 6001 bytes; byte 4096 is inside an 'é'
    c.handle_obstacle(&key, Some(&sphere([0.8, 0.0, 0.5], 0.05, None)));
    let events = c.take_events();
    match &events[..] {
        [e] => match &e.kind {
            SimEventKind::ObstacleRejected { obstacle_id, .. } => {
                assert_eq!(obstacle_id.len(), 4095);
                assert!(key.starts_with(obstacle_id.as_str()));
            }
            other => panic!("{other:?}"),
        },
        other => panic!("{other:?}"),
    }
}
