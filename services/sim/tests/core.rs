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
    c.liveliness("other", false);
    assert!(!c.lockstep_answered(), "an unlisted node changes nothing");
    c.liveliness("hybrid-planner", false);
    assert!(
        c.lockstep_answered(),
        "a gone participant is not waited for"
    );
    c.liveliness("hybrid-planner", true);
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
fn a_core_started_paused_steps_only_when_resumed_or_stepped() {
    let config = SimConfig {
        start_paused: true,
        ..SimConfig::default()
    };
    let mut c = core(&config);
    assert!(!c.may_step() && c.snapshot().paused && c.tick() == 0);
    assert_eq!(
        c.handle_control(ControlRequest::Step { ticks: 1 }),
        ControlOutcome::ReplyAtTick(1)
    );
    assert!(c.may_step());
    c.step();
    assert!(!c.may_step(), "one step, then paused again");
    c.handle_control(ControlRequest::Resume);
    assert!(c.may_step() && !c.snapshot().paused);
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
    // One event per key per second of sim time: the first rejection of each key.
    let rejected: Vec<String> = c
        .take_events()
        .into_iter()
        .filter_map(|e| match e.kind {
            SimEventKind::ObstacleRejected { obstacle_id, .. } => Some(obstacle_id),
            _ => None,
        })
        .collect();
    assert_eq!(rejected, ["ball", "bad*id"]);
    // When the second is over, what was not reported is counted in one event.
    for _ in 0..240 {
        c.step();
    }
    let events: Vec<SimEventKind> = c.take_events().into_iter().map(|e| e.kind).collect();
    assert_eq!(
        events,
        [SimEventKind::InputSuppressed {
            key: "obstacles/ball".into(),
            suppressed: 2
        }]
    );
    // And the next rejection is reported at once again.
    c.handle_obstacle("ball", Some(&[9, 9]));
    assert!(matches!(
        &c.take_events()[..],
        [e] if matches!(e.kind, SimEventKind::ObstacleRejected { .. })
    ));
}

#[test]
fn a_flood_of_rejected_input_is_reported_once_per_key_per_second() {
    let mut c = core(&SimConfig::default());
    // 10,000 garbage commands on the active source's key within one tick, and 1,000 on
    // as many obstacle ids: the events stay bounded (one per key, plus the counts).
    for _ in 0..10_000 {
        c.handle_command("reactive", b"garbage");
    }
    for i in 0..1_000 {
        c.handle_obstacle(&format!("o{i}"), Some(b"garbage"));
    }
    let first = c.take_events();
    let commands = first
        .iter()
        .filter(|e| matches!(e.kind, SimEventKind::CommandRejected { .. }))
        .count();
    assert_eq!(commands, 1);
    let obstacles = first
        .iter()
        .filter(|e| matches!(e.kind, SimEventKind::ObstacleRejected { .. }))
        .count();
    // One per key for the first MAX_LIMITED_KEYS keys (`cmd/reactive` is one of them),
    // then one for all the others together.
    assert_eq!(obstacles, zenarm_sim::MAX_LIMITED_KEYS);
    assert_eq!(c.gate_counters().rejected, 10_000, "every one is counted");
    for _ in 0..240 {
        c.step();
    }
    let counts: Vec<(String, u64)> = c
        .take_events()
        .into_iter()
        .filter_map(|e| match e.kind {
            SimEventKind::InputSuppressed { key, suppressed } => Some((key, suppressed)),
            _ => None,
        })
        .collect();
    assert!(
        counts.contains(&("cmd/reactive".into(), 9_999)),
        "{counts:?}"
    );
    let overflow = 1_000 - (zenarm_sim::MAX_LIMITED_KEYS as u64 - 1) - 1;
    assert!(counts.contains(&("*".into(), overflow)), "{counts:?}");
}

#[test]
fn the_world_holds_at_most_max_obstacles() {
    // A part budget above the count limit, so that the count is what binds here.
    let mut c = core(&SimConfig {
        max_obstacle_parts: 100_000,
        ..SimConfig::default()
    });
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

fn target_for(tick: u64, q0: f64) -> Vec<u8> {
    let mut q = PANDA_READY.to_vec();
    q[0] = q0;
    encode(&JointTarget { tick, q, qd: None })
}

#[test]
fn a_stale_or_replayed_target_does_not_steer_the_arm() {
    let mut c = core(&SimConfig::default());
    for _ in 0..100 {
        c.step();
    }
    // A target answering tick 10 arrives at tick 100 (48 ticks is the window): refused.
    let before = c.world().target().0.to_vec();
    c.handle_command("reactive", &target_for(10, 0.4));
    assert_eq!(
        c.world().target().0,
        before.as_slice(),
        "the drive target unchanged"
    );
    assert_eq!(c.gate_counters().stale, 1);
    assert!(c.take_events().iter().any(|e| matches!(
        e.kind,
        SimEventKind::CommandRejected {
            reason: zenarm_messages::RejectReason::Stale {
                tick: 10,
                sim_tick: 100
            },
            ..
        }
    )));
    // One for a tick near the sim's is applied.
    c.handle_command("reactive", &target_for(99, 0.4));
    assert_eq!(c.world().target().0[0], 0.4);
    // A JointTarget for tick u64::MAX is refused, not an overflow.
    c.handle_command("reactive", &target_for(u64::MAX, 0.1));
    assert_eq!(c.world().target().0[0], 0.4);
}

#[test]
fn the_active_source_gone_holds_the_arm_at_once_and_is_reported() {
    let mut c = core(&SimConfig::default());
    c.handle_command("reactive", &target_for(0, 0.5));
    c.step();
    c.liveliness("reactive", true);
    assert!(!c.active_source_gone());
    c.liveliness("reactive", false);
    assert!(c.active_source_gone());
    // Held where it is now, without waiting for the watchdog.
    assert_eq!(c.world().target().0, c.state().q.as_slice());
    let events: Vec<SimEventKind> = c.take_events().into_iter().map(|e| e.kind).collect();
    assert_eq!(
        events,
        [SimEventKind::ParticipantGone {
            participant: "reactive".into()
        }]
    );
    // A second "gone" is not news; an unwatched node is only remembered.
    c.liveliness("reactive", false);
    c.liveliness("somebody", false);
    assert!(c.take_events().is_empty());
    // Switching to a source known to be gone: gone; back: reported, no longer gone.
    c.handle_control(ControlRequest::SelectSource {
        source: "somebody".into(),
    });
    assert!(c.active_source_gone());
    c.liveliness("somebody", true);
    assert!(!c.active_source_gone());
    assert!(c.take_events().iter().any(|e| e.kind
        == SimEventKind::ParticipantBack {
            participant: "somebody".into()
        }));
}

#[test]
fn a_non_finite_physics_state_is_never_published_and_the_arm_holds() {
    let mut c = core(&SimConfig::default());
    c.step();
    let valid = c.state().q.clone();
    let mut bad = valid.clone();
    bad[2] = f64::NAN;
    c.inject_state_after_next_step_for_tests(bad);
    c.step();
    let state = c.state();
    assert!(
        state.q.iter().chain(&state.qd).all(|v| v.is_finite()),
        "{state:?}"
    );
    assert_eq!(state.q, valid, "back at the last valid state");
    assert!(state.qd.iter().all(|v| *v == 0.0), "at rest");
    assert_eq!(state.tick, 2, "time goes on");
    assert!(
        zenarm_messages::decode::<zenarm_messages::JointState>(&encode(state)).is_ok(),
        "what is published decodes"
    );
    assert!(c.take_events().iter().any(|e| matches!(
        &e.kind,
        SimEventKind::StateInvalid { detail } if detail.contains("q[2]")
    )));
    // Far outside the limits is broken too.
    let mut far = valid.clone();
    far[0] = 10.0;
    c.inject_state_after_next_step_for_tests(far);
    c.step();
    assert_eq!(c.state().q, valid);
}

#[test]
fn the_world_holds_at_most_its_obstacle_part_budget() {
    let mut c = core(&SimConfig {
        max_obstacle_parts: 40,
        ..SimConfig::default()
    });
    let compound = |n: usize| {
        encode(&ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::at([3.0, 0.0, 0.0]),
                shape: Some(Shape::Compound(
                    (0..n)
                        .map(|i| zenarm_messages::ShapePart {
                            offset: Pose::at([0.0, 0.0, 0.1 * i as f64]),
                            shape: Primitive::Sphere { radius_m: 0.01 },
                        })
                        .collect(),
                )),
            },
        })
    };
    // Two compounds of 16 and 8 spheres: 40 parts, the budget.
    c.handle_obstacle("a", Some(&compound(16)));
    c.handle_obstacle("b", Some(&compound(16)));
    c.handle_obstacle("c", Some(&compound(8)));
    assert_eq!(c.world().obstacle_parts(), 40);
    assert!(c.take_events().is_empty());
    // One more sphere is refused; the world unchanged.
    let before = c.snapshot().obstacles;
    c.handle_obstacle("d", Some(&sphere([2.0, 0.0, 0.0], 0.01, None)));
    assert_eq!(c.snapshot().obstacles, before);
    assert!(c.take_events().iter().any(|e| matches!(
        &e.kind,
        SimEventKind::ObstacleRejected { obstacle_id, detail }
            if obstacle_id == "d" && detail.contains("sim.max_obstacle_parts")
    )));
    // Replacing a compound by a smaller shape, or moving one, is within the budget.
    c.handle_obstacle("a", Some(&sphere([2.0, 0.0, 0.0], 0.01, None)));
    assert_eq!(c.world().obstacle_parts(), 25);
    c.handle_obstacle("d", Some(&sphere([2.0, 1.0, 0.0], 0.01, None)));
    assert_eq!(c.world().obstacle_parts(), 26);
    assert!(c.take_events().is_empty());
}
