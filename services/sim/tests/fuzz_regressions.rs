//! Regressions found by the fuzz targets (`fuzz/`), one test per finding.
//!
//! `a_kilometre_wide_obstacle_does_not_crash_the_tick` (sim_core target): an
//! ObstacleUpdate with a box edge of 8e217 m (finite, so it validated) was added to the
//! world, and the next tick panicked in parry's contact query under the distances (EPA,
//! `index out of bounds: the len is 2 but the index is 2`). Such sizes now fail the wire
//! validation (`MAX_SHAPE_SIZE_M`): the update is refused, the world keeps ticking.

use zenarm_config::SimConfig;
use zenarm_messages::{ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, encode};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_sim::SimCore;

#[test]
fn a_kilometre_wide_obstacle_does_not_crash_the_tick() {
    let mut core = SimCore::new(Robot::panda(), &SimConfig::default(), &PANDA_READY).expect("core");
    // The fuzzer's input, as it decoded.
    let update = ObstacleUpdate {
        apply_at_tick: Some(0),
        action: ObstacleAction::Set {
            pose: Pose::at([-1.0, 0.07814145113298232, f64::MAX]),
            shape: Some(Shape::Primitive(Primitive::Box {
                size_m: [
                    8.123132918665825e217,
                    0.23783932249942777,
                    0.07824216067750056,
                ],
            })),
        },
    };
    core.handle_obstacle("ball", Some(&encode(&update)));
    for _ in 0..3 {
        core.step();
    }
    assert!(
        core.snapshot().obstacles.is_empty(),
        "the update is refused"
    );
    assert_eq!(core.tick(), 3);
}
