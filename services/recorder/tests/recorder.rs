//! The recorder's pure parts: scene geometry, the obstacle book, and what `ingest` writes
//! into an in-memory MCAP file.

use std::io::Cursor;

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use nalgebra::{UnitQuaternion, Vector3};
use zenarm_messages::{
    JointState, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, ShapePart, encode,
};
use zenarm_model::Robot;
use zenarm_recorder::scene::{ObstacleBook, obstacle_entity, timestamp};
use zenarm_recorder::{LogClock, RAW_ENCODING, Recorder, topics};

fn set(position: [f64; 3], shape: Option<Shape>) -> ObstacleUpdate {
    ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at(position),
            shape,
        },
    }
}

#[test]
fn a_capsule_obstacle_is_a_cylinder_along_its_axis_between_two_spheres() {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let q = rotation.quaternion();
    let pose = Pose {
        position: [1.0, 2.0, 3.0],
        orientation_xyzw: [q.i, q.j, q.k, q.w],
    };
    let shape = Shape::Primitive(Primitive::Capsule {
        radius_m: 0.1,
        length_m: 0.4,
    });
    let e = obstacle_entity("c", &pose, &shape, timestamp(0));
    assert_eq!(e.frame_id, "world");
    assert_eq!(e.cylinders.len(), 1);
    assert_eq!(e.spheres.len(), 2);
    let size = e.cylinders[0].size.unwrap_or_default();
    assert!((size.z - 0.4).abs() < 1e-12 && (size.x - 0.2).abs() < 1e-12);
    // Local z rotated by +90 deg about x is -y: the end spheres sit at y = 2 -/+ 0.2.
    let ys: Vec<f64> = e
        .spheres
        .iter()
        .filter_map(|s| s.pose.and_then(|p| p.position).map(|p| p.y))
        .collect();
    assert!(
        (ys[0] - 2.2).abs() < 1e-12 && (ys[1] - 1.8).abs() < 1e-12,
        "{ys:?}"
    );
    let o = e.cylinders[0]
        .pose
        .and_then(|p| p.orientation)
        .unwrap_or_default();
    let back = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z));
    assert!((back * Vector3::z() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
}

#[test]
fn a_compound_obstacle_places_each_part_at_its_offset() {
    let shape = Shape::Compound(vec![
        ShapePart {
            offset: Pose::at([0.0, 0.0, 0.1]),
            shape: Primitive::Sphere { radius_m: 0.15 },
        },
        ShapePart {
            offset: Pose::at([0.0, 0.0, -0.1]),
            shape: Primitive::Cylinder {
                radius_m: 0.1,
                length_m: 0.07,
            },
        },
    ]);
    let e = obstacle_entity("tree", &Pose::at([0.5, 0.0, 0.2]), &shape, timestamp(0));
    let sphere = e.spheres[0]
        .pose
        .and_then(|p| p.position)
        .unwrap_or_default();
    assert!((sphere.z - 0.3).abs() < 1e-12 && (sphere.x - 0.5).abs() < 1e-12);
    let cylinder = e.cylinders[0]
        .pose
        .and_then(|p| p.position)
        .unwrap_or_default();
    assert!((cylinder.z - 0.1).abs() < 1e-12);
}

#[test]
fn the_obstacle_book_follows_adds_moves_and_removes() {
    let mut book = ObstacleBook::default();
    let t = timestamp(5);
    // A move of an obstacle never seen with its shape cannot be drawn.
    assert!(book.apply("ball", &set([0.0; 3], None), t).is_none());
    let sphere = Shape::Primitive(Primitive::Sphere { radius_m: 0.05 });
    let added = book.apply("ball", &set([0.1, 0.0, 0.0], Some(sphere)), t);
    assert_eq!(added.map(|u| u.entities.len()), Some(1));
    let moved = book.apply("ball", &set([0.2, 0.0, 0.0], None), t).map(|u| {
        u.entities[0].spheres[0]
            .pose
            .and_then(|p| p.position)
            .unwrap_or_default()
            .x
    });
    assert_eq!(moved, Some(0.2));
    assert_eq!(book.all(t).entities.len(), 1);
    let removal = ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Remove,
    };
    let removed = book.apply("ball", &removal, t);
    assert_eq!(
        removed.map(|u| u.deletions[0].id.clone()),
        Some("obstacles/ball".into())
    );
    assert!(book.is_empty());
    assert!(book.apply("ball", &removal, t).is_none());
}

fn state(tick: u64, q: Vec<f64>) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / 240.0,
        qd: vec![0.0; q.len()],
        torque: vec![0.0; q.len()],
        q,
        flange: Pose::at([0.0; 3]),
    }
}

#[test]
fn ingest_keeps_every_payload_raw_and_logs_decoded_ones_on_the_sims_clock() -> anyhow::Result<()> {
    let ctx = foxglove::Context::new();
    let writer = ctx.mcap_writer().create(Cursor::new(Vec::new()))?;
    let robot = Robot::panda();
    let links = robot.links().len();
    let epoch = 1_700_000_000_000_000_000u64;
    let mut recorder = Recorder::new(&ctx, "panda", robot, LogClock::Sim { epoch_ns: epoch })?;
    let key = "zenarm/panda/sim/state";
    recorder.ingest(key, &encode(&state(0, vec![0.0; 7])), 1);
    recorder.ingest(key, &encode(&state(1, vec![0.1; 7])), 2);
    // Garbage and a state of the wrong size: raw only, counted, no panic.
    recorder.ingest(key, b"\x01\x00\x01\x00garbage", 3);
    recorder.ingest(key, &encode(&state(2, vec![0.1; 3])), 4);
    // A lockstep sim re-sends a tick's state while it waits: raw only.
    recorder.ingest(key, &encode(&state(1, vec![0.1; 7])), 5);
    // Too short for a header.
    recorder.ingest(key, &[1, 0], 6);
    recorder.ingest(
        "zenarm/panda/obstacles/ball",
        &encode(&set(
            [0.3, 0.0, 0.5],
            Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.1 })),
        )),
        5,
    );
    // A Zenoh DELETE on the obstacle's key removes it from the scene.
    recorder.ingest_delete("zenarm/panda/obstacles/ball", 7);
    let stats = recorder.stats().clone();
    assert_eq!(stats.samples.get(key), Some(&6));
    assert_eq!(stats.undecodable, 2);
    assert_eq!(stats.deletes, 1);
    assert_eq!(stats.last_state_tick, Some(2));
    assert_eq!(stats.last_tick.get(key), Some(&2));
    drop(recorder);
    let bytes = writer.close()?.into_inner();

    let mut raw = Vec::new();
    let mut raw_obstacle = Vec::new();
    let mut tf = Vec::new();
    let mut obstacles = Vec::new();
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        match m.channel.topic.as_str() {
            "/raw/zenarm/panda/sim/state" => {
                assert_eq!(m.channel.message_encoding, RAW_ENCODING);
                raw.push((m.log_time, m.data.into_owned()));
            }
            "/raw/zenarm/panda/obstacles/ball" => raw_obstacle.push(m.data.into_owned()),
            topics::TF => tf.push((m.log_time, FrameTransforms::decode(&m.data[..])?)),
            topics::OBSTACLES => obstacles.push(SceneUpdate::decode(&m.data[..])?),
            _ => {}
        }
    }
    assert_eq!(raw.len(), 6);
    assert_eq!(raw[2].1, b"\x01\x00\x01\x00garbage");
    assert_eq!(raw[5].1, [1, 0]);
    // The delete is kept raw as an empty payload.
    assert_eq!(raw_obstacle.len(), 2);
    assert!(raw_obstacle[1].is_empty());
    // Tick 1 is 1/240 s after tick 0 on the sim clock, whatever the receive times.
    assert_eq!(raw[0].0, epoch);
    assert_eq!(raw[1].0, epoch + 4_166_667);
    // Frames only for the states that fit the robot, once per tick; one transform per
    // link.
    assert_eq!(tf.len(), 2);
    assert_eq!(tf[0].1.transforms.len(), links);
    assert_eq!(obstacles.len(), 2);
    assert_eq!(obstacles[0].entities[0].id, "obstacles/ball");
    assert_eq!(obstacles[1].deletions[0].id, "obstacles/ball");
    Ok(())
}
