//! Every validation rule of `messages/README.md`, each broken once, through both
//! [`Message::validate`] and [`decode`] (which must reject with the same error).

mod common;

use std::fmt::Debug;

use common::*;
use zenarm_messages::*;

/// `msg` must fail validation, and decoding its encoding must fail the same way.
fn invalid<M: Message + Debug>(msg: &M) -> ValidationError {
    let err = match msg.validate() {
        Ok(()) => panic!("{msg:?} passed validation"),
        Err(err) => err,
    };
    match decode::<M>(&encode(msg)) {
        // Compare as text: a NaN value makes the error unequal to itself.
        Err(DecodeError::Invalid(decoded)) => assert_eq!(decoded.to_string(), err.to_string()),
        other => panic!("decode gave {other:?}, expected Invalid({err:?})"),
    }
    err
}

macro_rules! assert_invalid {
    ($msg:expr, $pat:pat $(if $cond:expr)?) => {{
        let err = invalid(&$msg);
        assert!(matches!(&err, $pat $(if $cond)?), "{err:?}");
    }};
}

#[test]
fn samples_are_valid() {
    for (kind, bytes) in samples() {
        assert_eq!(decode_as(kind, &bytes), Ok(()), "{kind}");
    }
    assert_eq!(
        trajectory(SolveStatus::Failed).validate(),
        Ok(()),
        "trajectory"
    );
}

#[test]
fn joint_state_rules() {
    let mut m = joint_state();
    m.q[1] = f64::NAN;
    assert_invalid!(m, ValidationError::NonFinite { field, value } if field == "q[1]" && value.is_nan());

    let mut m = joint_state();
    m.qd[0] = f64::INFINITY;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "qd[0]");

    let mut m = joint_state();
    m.torque[1] = f64::NEG_INFINITY;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "torque[1]");

    let mut m = joint_state();
    m.qd.push(0.0);
    assert_invalid!(m, ValidationError::WrongLength { field, expected: 2, got: 3 } if field == "qd");

    let mut m = joint_state();
    m.torque.clear();
    assert_invalid!(m, ValidationError::WrongLength { field, expected: 2, got: 0 } if field == "torque");

    let mut m = joint_state();
    m.q.clear();
    assert_invalid!(m, ValidationError::Empty { field } if field == "q");

    let mut m = joint_state();
    m.q = vec![0.0; MAX_JOINTS + 1];
    m.qd = m.q.clone();
    m.torque = m.q.clone();
    assert_invalid!(m, ValidationError::TooLong { field, len: 65, max: 64 } if field == "q");

    let mut m = joint_state();
    m.q = vec![0.0; MAX_JOINTS];
    m.qd = m.q.clone();
    m.torque = m.q.clone();
    assert_eq!(m.validate(), Ok(()));

    let mut m = joint_state();
    m.sim_time_s = -0.5;
    assert_invalid!(m, ValidationError::Negative { field, .. } if field == "sim_time_s");

    let mut m = joint_state();
    m.flange.orientation_xyzw = [0.0; 4];
    assert_invalid!(m, ValidationError::ZeroQuaternion { field, norm } if field == "flange.orientation_xyzw" && *norm == 0.0);

    let mut m = joint_state();
    m.flange.orientation_xyzw = [1e-10, 0.0, 0.0, 0.0];
    assert_invalid!(m, ValidationError::ZeroQuaternion { .. });

    let mut m = joint_state();
    m.flange.orientation_xyzw = [0.0, 0.0, 0.0, 2.0]; // not unit, but usable
    assert_eq!(m.validate(), Ok(()));

    let mut m = joint_state();
    m.flange.position[2] = f64::NAN;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "flange.position[2]");
}

fn with_shape(shape: Shape) -> ObstacleUpdate {
    ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::default(),
            shape: Some(shape),
        },
    }
}

fn primitive(p: Primitive) -> ObstacleUpdate {
    with_shape(Shape::Primitive(p))
}

#[test]
fn shape_rules() {
    for radius_m in [-0.1, 0.0] {
        assert_invalid!(
            primitive(Primitive::Sphere { radius_m }),
            ValidationError::NotPositive { field, .. } if field == "action.shape.radius_m"
        );
    }
    assert_invalid!(
        primitive(Primitive::Sphere { radius_m: f64::NAN }),
        ValidationError::NonFinite { field, .. } if field == "action.shape.radius_m"
    );
    assert_invalid!(
        primitive(Primitive::Box { size_m: [0.1, 0.1, 0.0] }),
        ValidationError::NotPositive { field, .. } if field == "action.shape.size_m[2]"
    );
    assert_invalid!(
        primitive(Primitive::Capsule { radius_m: 0.1, length_m: 0.0 }),
        ValidationError::NotPositive { field, .. } if field == "action.shape.length_m"
    );
    assert_invalid!(
        primitive(Primitive::Cylinder { radius_m: -1.0, length_m: 1.0 }),
        ValidationError::NotPositive { field, .. } if field == "action.shape.radius_m"
    );
    assert_invalid!(
        with_shape(Shape::Compound(vec![])),
        ValidationError::EmptyCompound { field } if field == "action.shape"
    );
    let Shape::Compound(parts) = tree() else {
        unreachable!()
    };
    let many = Shape::Compound(vec![parts[0]; MAX_COMPOUND_PARTS + 1]);
    assert_invalid!(
        with_shape(many),
        ValidationError::TooLong { field, len: 17, max: 16 } if field == "action.shape"
    );
    assert_eq!(
        with_shape(Shape::Compound(vec![parts[0]; MAX_COMPOUND_PARTS])).validate(),
        Ok(())
    );
    let mut bad = parts.clone();
    bad[1].offset.orientation_xyzw = [0.0; 4];
    assert_invalid!(
        with_shape(Shape::Compound(bad)),
        ValidationError::ZeroQuaternion { field, .. } if field == "action.shape[1].offset.orientation_xyzw"
    );
    let mut bad = parts;
    bad[0].shape = Primitive::Sphere { radius_m: 0.0 };
    assert_invalid!(
        with_shape(Shape::Compound(bad)),
        ValidationError::NotPositive { field, .. } if field == "action.shape[0].shape.radius_m"
    );
    // The pose of the update itself.
    let m = ObstacleUpdate {
        apply_at_tick: Some(1),
        action: ObstacleAction::Set {
            pose: Pose::at([0.0, f64::NAN, 0.0]),
            shape: None,
        },
    };
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "action.pose.position[1]");
}

#[test]
fn distances_rules() {
    let mut m = common::distances();
    m.obstacles[0].obstacle_id = "a/b".into();
    assert_invalid!(
        m,
        ValidationError::BadId { field, id, reason: IdError::BadChar { ch: '/', index: 1 } }
            if field == "obstacles[0].obstacle_id" && id == "a/b"
    );

    let mut m = common::distances();
    m.obstacles[0].closest = 1;
    assert_invalid!(
        m,
        ValidationError::IndexOutOfBounds { field, index: 1, len: 1 } if field == "obstacles[0].closest"
    );

    // `closest` is meaningless without capsules and not checked then.
    let mut m = common::distances();
    m.obstacles[0].capsules.clear();
    m.obstacles[0].closest = 9;
    assert_eq!(m.validate(), Ok(()));

    let mut m = common::distances();
    m.obstacles[0].capsules[0].normal[1] = f64::NAN;
    assert_invalid!(
        m,
        ValidationError::NonFinite { field, .. } if field == "obstacles[0].capsules[0].normal[1]"
    );

    let mut m = common::distances();
    m.obstacles[0].capsules[0].distance_m = -0.01; // penetration is allowed
    assert_eq!(m.validate(), Ok(()));

    let mut m = common::distances();
    let mut second = m.obstacles[0].clone();
    second.obstacle_id = "apple".into(); // sorts before "ball"
    m.obstacles.push(second);
    assert_invalid!(
        m,
        ValidationError::NotIncreasing { field, previous, value }
            if field == "obstacles[1].id" && previous == "ball" && value == "apple"
    );

    let mut m = common::distances();
    m.obstacles.push(m.obstacles[0].clone());
    assert_invalid!(m, ValidationError::NotIncreasing { .. });
}

#[test]
fn joint_target_rules() {
    let mut m = joint_target();
    m.qd = Some(vec![0.0]);
    assert_invalid!(m, ValidationError::WrongLength { field, expected: 2, got: 1 } if field == "qd");

    let mut m = joint_target();
    m.qd = Some(vec![0.0, f64::NAN]);
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "qd[1]");

    let mut m = joint_target();
    m.q[0] = f64::INFINITY;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "q[0]");

    let mut m = joint_target();
    m.q.clear();
    m.qd = None;
    assert_invalid!(m, ValidationError::Empty { field } if field == "q");
}

#[test]
fn sim_event_rules() {
    let m = sim_event(SimEventKind::SourceSwitched {
        from: "qp".into(),
        to: "".into(),
    });
    assert_invalid!(
        m,
        ValidationError::BadId { field, reason: IdError::Empty, .. } if field == "kind.to"
    );

    let m = sim_event(SimEventKind::WatchdogHold {
        source: "qp".into(),
        silent_s: -1.0,
    });
    assert_invalid!(m, ValidationError::Negative { field, .. } if field == "kind.silent_s");

    let m = sim_event(SimEventKind::Overrun {
        total: 1,
        late_s: f64::NAN,
    });
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "kind.late_s");

    // A rejected command may come from a source whose name is the problem.
    let m = sim_event(SimEventKind::CommandRejected {
        source: "bad/name*".into(),
        reason: RejectReason::Undecodable {
            detail: "x".repeat(MAX_TEXT_BYTES + 1),
        },
    });
    assert_invalid!(
        m,
        ValidationError::TooLong { field, len: 4097, max: 4096 } if field == "kind.reason.detail"
    );
    let m = sim_event(SimEventKind::ObstacleRejected {
        obstacle_id: "x".repeat(MAX_ID_BYTES * 3),
        detail: "id too long".into(),
    });
    assert_eq!(m.validate(), Ok(()));

    let m = sim_event(SimEventKind::ContactBegin {
        obstacle_id: "a b".into(),
        link_index: 1,
    });
    assert_invalid!(m, ValidationError::BadId { field, .. } if field == "kind.obstacle_id");

    let mut m = sim_event(SimEventKind::Reset);
    m.sim_time_s = f64::INFINITY;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "sim_time_s");
}

#[test]
fn control_rules() {
    assert_invalid!(
        ControlRequest::Step { ticks: 0 },
        ValidationError::NotPositive { field, value } if field == "ticks" && *value == 0.0
    );
    assert_invalid!(
        ControlRequest::SelectSource {
            source: "a#".into()
        },
        ValidationError::BadId { field, .. } if field == "source"
    );
    assert_invalid!(
        ControlRequest::Reset {
            q: Some(vec![f64::NAN])
        },
        ValidationError::NonFinite { field, .. } if field == "q[0]"
    );
    assert_invalid!(
        ControlReply::Refused {
            detail: "x".repeat(MAX_TEXT_BYTES + 1)
        },
        ValidationError::TooLong { field, .. } if field == "detail"
    );

    let mut w = world_snapshot();
    w.dt_s = 0.0;
    assert_invalid!(
        ControlReply::Snapshot(w),
        ValidationError::NotPositive { field, .. } if field == "snapshot.dt_s"
    );
    let mut w = world_snapshot();
    w.capsules[0].radius_m = 0.0;
    assert_invalid!(
        ControlReply::Snapshot(w),
        ValidationError::NotPositive { field, .. } if field == "snapshot.capsules[0].radius_m"
    );
    let mut w = world_snapshot();
    w.obstacles.insert(0, obstacle_state());
    assert_invalid!(
        ControlReply::Snapshot(w),
        ValidationError::NotIncreasing { field, .. } if field == "snapshot.obstacles[1].id"
    );
    let mut w = world_snapshot();
    w.obstacles[0].shape = Shape::Compound(vec![]);
    assert_invalid!(
        ControlReply::Snapshot(w),
        ValidationError::EmptyCompound { field } if field == "snapshot.obstacles[0].shape"
    );
    let mut w = world_snapshot();
    w.active_source = "*".into();
    assert_invalid!(
        ControlReply::Snapshot(w),
        ValidationError::BadId { field, .. } if field == "snapshot.active_source"
    );
}

fn waypoints(times: &[f64]) -> PlanRequest {
    PlanRequest {
        task: PlanTask::Waypoints(
            times
                .iter()
                .map(|&time_s| TimedWaypoint {
                    time_s,
                    position: [0.5, 0.0, 0.5],
                })
                .collect(),
        ),
        ..plan_request()
    }
}

#[test]
fn plan_request_rules() {
    let p = plan_request;
    assert_invalid!(PlanRequest { steps: 0, ..p() }, ValidationError::NotPositive { field, .. } if field == "steps");
    assert_invalid!(
        PlanRequest { steps: MAX_WAYPOINTS as u32, ..p() },
        ValidationError::OutOfRange { field, .. } if field == "steps"
    );
    assert_eq!(
        PlanRequest {
            steps: MAX_WAYPOINTS as u32 - 1,
            ..p()
        }
        .validate(),
        Ok(())
    );
    for dt_s in [0.0, -0.01] {
        assert_invalid!(PlanRequest { dt_s, ..p() }, ValidationError::NotPositive { field, .. } if field == "dt_s");
    }
    assert_invalid!(
        PlanRequest { safety_distance_m: -0.01, ..p() },
        ValidationError::Negative { field, .. } if field == "safety_distance_m"
    );
    assert_eq!(
        PlanRequest {
            safety_distance_m: 0.0,
            ..p()
        }
        .validate(),
        Ok(())
    );
    let mut weights = plan_weights();
    weights.velocity = -1.0;
    assert_invalid!(
        PlanRequest { weights, ..p() },
        ValidationError::Negative { field, .. } if field == "weights.velocity"
    );
    assert_invalid!(
        PlanRequest { max_iterations: 0, ..p() },
        ValidationError::NotPositive { field, .. } if field == "max_iterations"
    );
    assert_invalid!(
        PlanRequest { start: vec![], ..p() },
        ValidationError::Empty { field } if field == "start"
    );
    for limit_scale in [0.0, -0.5, f64::NAN] {
        assert!(
            PlanRequest { limit_scale, ..p() }.validate().is_err(),
            "{limit_scale}"
        );
    }
    assert_invalid!(
        PlanRequest { limit_scale: 1.5, ..p() },
        ValidationError::OutOfRange { field, .. } if field == "limit_scale"
    );
    assert_eq!(
        PlanRequest {
            limit_scale: 1.0,
            ..p()
        }
        .validate(),
        Ok(())
    );
    assert_invalid!(
        PlanRequest { joint_margin_rad: -0.01, ..p() },
        ValidationError::Negative { field, .. } if field == "joint_margin_rad"
    );
    assert_invalid!(
        PlanRequest { max_solve_s: -0.5, ..p() },
        ValidationError::Negative { field, .. } if field == "max_solve_s"
    );
    assert_invalid!(
        PlanRequest { max_solve_s: f64::NAN, ..p() },
        ValidationError::NonFinite { field, .. } if field == "max_solve_s"
    );

    // Waypoint times: finite, >= 0, strictly increasing; at least one waypoint.
    assert_invalid!(
        waypoints(&[0.0, 1.0, 1.0]),
        ValidationError::NotIncreasing { field, .. } if field == "task.waypoints[2].time_s"
    );
    assert_invalid!(
        waypoints(&[0.5, 0.25]),
        ValidationError::NotIncreasing { field, previous, value }
            if field == "task.waypoints[1].time_s" && previous == "0.5" && value == "0.25"
    );
    assert_invalid!(
        waypoints(&[-1.0]),
        ValidationError::Negative { field, .. } if field == "task.waypoints[0].time_s"
    );
    assert_invalid!(
        waypoints(&[0.0, f64::NAN]),
        ValidationError::NonFinite { field, .. } if field == "task.waypoints[1].time_s"
    );
    assert_invalid!(waypoints(&[]), ValidationError::Empty { field } if field == "task.waypoints");

    let circle = |radius_m: f64, normal: [f64; 3]| PlanRequest {
        task: PlanTask::Circle {
            centre: [0.5, 0.0, 0.4],
            radius_m,
            angular_speed_rad_s: 1.0,
            normal,
            phase_rad: 0.0,
        },
        ..p()
    };
    assert_eq!(circle(0.1, [0.0, 1.0, 0.0]).validate(), Ok(()));
    assert_invalid!(
        circle(0.0, [0.0, 0.0, 1.0]),
        ValidationError::NotPositive { field, .. } if field == "task.radius_m"
    );
    assert_invalid!(
        circle(0.1, [0.0, 0.0, 0.0]),
        ValidationError::ZeroVector { field } if field == "task.normal"
    );
    assert_invalid!(
        circle(0.1, [0.0, f64::NAN, 1.0]),
        ValidationError::NonFinite { field, .. } if field == "task.normal[1]"
    );

    let mut obstacle = obstacle_state();
    obstacle.id = "".into();
    assert_invalid!(
        PlanRequest {
            obstacles: PlanObstacles::Given(vec![obstacle]),
            ..p()
        },
        ValidationError::BadId { field, reason: IdError::Empty, .. } if field == "obstacles[0].id"
    );
}

#[test]
fn trajectory_rules() {
    let mut t = trajectory(SolveStatus::Converged);
    t.waypoints[1].push(0.0);
    assert_invalid!(
        t,
        ValidationError::WrongLength { field, expected: 2, got: 3 } if field == "waypoints[1]"
    );

    let mut t = trajectory(SolveStatus::Converged);
    t.waypoints[1][0] = f64::NAN;
    assert_invalid!(t, ValidationError::NonFinite { field, .. } if field == "waypoints[1][0]");

    let mut t = trajectory(SolveStatus::Converged);
    t.dt_s = 0.0;
    assert_invalid!(t, ValidationError::NotPositive { field, .. } if field == "dt_s");

    let mut t = trajectory(SolveStatus::Converged);
    t.stats.history[0].trust_radius = f64::INFINITY;
    assert_invalid!(
        t,
        ValidationError::NonFinite { field, .. } if field == "stats.history[0].trust_radius"
    );

    let mut t = trajectory(SolveStatus::Converged);
    t.stats.min_clearance_m = f64::INFINITY;
    assert_invalid!(t, ValidationError::NonFinite { field, .. } if field == "stats.min_clearance_m");

    // A failed solve may carry no plan at all.
    let mut t = trajectory(SolveStatus::Failed);
    t.waypoints.clear();
    assert_eq!(t.validate(), Ok(()));
}

#[test]
fn flange_goal_rules() {
    let mut m = flange_goal();
    m.position[2] = f64::NAN;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "position[2]");
    let mut m = flange_goal();
    m.velocity[0] = f64::NEG_INFINITY;
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "velocity[0]");
}

#[test]
fn node_status_rules() {
    let mut m = node_status(NodeCondition::Nominal);
    m.compute_us = -1.0;
    assert_invalid!(m, ValidationError::Negative { field, .. } if field == "compute_us");
    let mut m = node_status(NodeCondition::Nominal);
    m.min_distance_m = Some(f64::INFINITY);
    assert_invalid!(m, ValidationError::NonFinite { field, .. } if field == "min_distance_m");
    let m = node_status(NodeCondition::Fallback {
        detail: "x".repeat(4097),
    });
    assert_invalid!(
        m,
        ValidationError::TooLong { field, len: 4097, max: 4096 } if field == "condition.detail"
    );
}

#[test]
fn obstacle_track_rules() {
    let given = |tracks: Vec<ObstacleTrack>| PlanRequest {
        obstacles: PlanObstacles::Given(vec![obstacle_state()]),
        obstacle_tracks: tracks,
        ..plan_request()
    };
    assert_eq!(given(vec![tree_track()]).validate(), Ok(()));
    // From the sim the ids cannot be checked against the request.
    assert_eq!(
        PlanRequest {
            obstacle_tracks: vec![tree_track()],
            ..plan_request()
        }
        .validate(),
        Ok(())
    );
    let other = ObstacleTrack {
        obstacle_id: "ball".into(),
        ..tree_track()
    };
    assert_invalid!(
        given(vec![other.clone()]),
        ValidationError::UnknownObstacle { field, id }
            if field == "obstacle_tracks[0].obstacle_id" && id == "ball"
    );
    // Sorted by id, no duplicates.
    assert_invalid!(
        given(vec![tree_track(), tree_track()]),
        ValidationError::NotIncreasing { field, .. } if field == "obstacle_tracks[1].obstacle_id"
    );
    assert_invalid!(
        given(vec![ObstacleTrack {
            obstacle_id: "a/b".into(),
            ..tree_track()
        }]),
        ValidationError::BadId { field, .. } if field == "obstacle_tracks[0].obstacle_id"
    );
    let with_samples = |samples: Vec<TimedPose>| {
        given(vec![ObstacleTrack {
            obstacle_id: "tree".into(),
            samples,
        }])
    };
    assert_invalid!(
        with_samples(vec![]),
        ValidationError::Empty { field } if field == "obstacle_tracks[0].samples"
    );
    let at = |time_s: f64| TimedPose {
        time_s,
        pose: Pose::at([0.5, 0.0, 0.5]),
    };
    assert_invalid!(
        with_samples(vec![at(0.5), at(0.5)]),
        ValidationError::NotIncreasing { field, .. } if field == "obstacle_tracks[0].samples[1].time_s"
    );
    assert_invalid!(
        with_samples(vec![at(-0.1)]),
        ValidationError::Negative { field, .. } if field == "obstacle_tracks[0].samples[0].time_s"
    );
    let mut bad = at(1.0);
    bad.pose.position[2] = f64::NAN;
    assert_invalid!(
        with_samples(vec![at(0.0), bad]),
        ValidationError::NonFinite { field, .. } if field.starts_with("obstacle_tracks[0].samples[1].pose")
    );
}

#[test]
fn obstacle_track_interpolates_and_holds() {
    let track = tree_track(); // (0.6, 0.1, 0) at 0 s, (0.6, -0.1, 0) at 0.5 s
    assert_eq!(track.pose_at(-1.0).position, [0.6, 0.1, 0.0]);
    assert_eq!(track.pose_at(0.0).position, [0.6, 0.1, 0.0]);
    let mid = track.pose_at(0.25).position;
    assert!((mid[1] - 0.0).abs() < 1e-15 && mid[0] == 0.6, "{mid:?}");
    assert_eq!(track.pose_at(0.5).position, [0.6, -0.1, 0.0]);
    assert_eq!(track.pose_at(9.0).position, [0.6, -0.1, 0.0]);
}

#[test]
fn planned_trajectory_rules() {
    let p = || planned_trajectory(SolveStatus::Converged);
    assert_eq!(p().validate(), Ok(()));
    assert_invalid!(
        PlannedTrajectory { dt_s: 0.0, ..p() },
        ValidationError::NotPositive { field, .. } if field == "dt_s"
    );
    assert_invalid!(
        PlannedTrajectory { start_time_s: f64::INFINITY, ..p() },
        ValidationError::NonFinite { field, .. } if field == "start_time_s"
    );
    assert_invalid!(
        PlannedTrajectory {
            positions: vec![vec![0.0, 0.5]],
            velocities: vec![vec![0.0, 0.0]],
            ..p()
        },
        ValidationError::OutOfRange { field, .. } if field == "positions"
    );
    assert_invalid!(
        PlannedTrajectory {
            velocities: vec![vec![0.0, 0.0]],
            ..p()
        },
        ValidationError::WrongLength { field, .. } if field == "velocities"
    );
    assert_invalid!(
        PlannedTrajectory {
            velocities: vec![vec![0.0, 0.0], vec![1.0]],
            ..p()
        },
        ValidationError::WrongLength { field, .. } if field == "velocities[1]"
    );
    assert_invalid!(
        PlannedTrajectory {
            positions: vec![vec![0.0, 0.5], vec![0.25, f64::NAN]],
            ..p()
        },
        ValidationError::NonFinite { field, .. } if field == "positions[1][1]"
    );
    assert_invalid!(
        PlannedTrajectory { min_clearance_m: f64::NAN, ..p() },
        ValidationError::NonFinite { field, .. } if field == "min_clearance_m"
    );
}

/// The Hermite segments pass through every knot with its velocity, are continuous in
/// position and velocity, match a cubic exactly, and are `None` outside the plan.
#[test]
fn planned_trajectory_samples_the_hermite_spline() {
    // q(t) = t^3 - t on knots 0, 0.5, 1.0 (from start time 2.0): a cubic is reproduced.
    let q = |t: f64| t * t * t - t;
    let v = |t: f64| 3.0 * t * t - 1.0;
    let plan = PlannedTrajectory {
        sequence: 1,
        planned_at_tick: 0,
        start_time_s: 2.0,
        dt_s: 0.5,
        positions: [0.0, 0.5, 1.0].iter().map(|&t| vec![q(t)]).collect(),
        velocities: [0.0, 0.5, 1.0].iter().map(|&t| vec![v(t)]).collect(),
        status: SolveStatus::Converged,
        min_clearance_m: 1.0,
    };
    assert_eq!(plan.end_time_s(), 3.0);
    for t in [0.0, 0.1, 0.25, 0.5, 0.77, 1.0] {
        let (qs, vs) = plan.sample(2.0 + t).expect("inside the plan");
        assert!((qs[0] - q(t)).abs() < 1e-12, "q at {t}");
        assert!((vs[0] - v(t)).abs() < 1e-12, "v at {t}");
    }
    assert_eq!(plan.sample(1.99), None);
    assert_eq!(plan.sample(3.01), None);
}
