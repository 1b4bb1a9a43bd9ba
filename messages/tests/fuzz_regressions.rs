//! Regressions found by the fuzz targets (`fuzz/`), one test per finding.
//!
//! `shape_sizes_beyond_a_kilometre_are_refused` (sim_core target): an ObstacleUpdate with
//! a box edge of 8e217 m validated (sizes had to be finite and > 0 only), and the sim
//! panicked in parry's contact query on its next tick (EPA, `index out of bounds`). Sizes
//! are now at most `MAX_SHAPE_SIZE_M` (1000 m) wherever a shape travels.

use zenarm_messages::{
    DecodeError, MAX_SHAPE_SIZE_M, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape,
    ShapePart, ValidationError, decode, encode,
};

fn update(shape: Shape) -> ObstacleUpdate {
    ObstacleUpdate {
        apply_at_tick: Some(0),
        action: ObstacleAction::Set {
            pose: Pose::at([-1.0, 0.078, f64::MAX]),
            shape: Some(shape),
        },
    }
}

#[test]
fn shape_sizes_beyond_a_kilometre_are_refused() {
    // The fuzzer's input, as it decoded.
    let crash = update(Shape::Primitive(Primitive::Box {
        size_m: [
            8.123132918665825e217,
            0.23783932249942777,
            0.07824216067750056,
        ],
    }));
    let err = decode::<ObstacleUpdate>(&encode(&crash)).unwrap_err();
    assert!(
        matches!(
            &err,
            DecodeError::Invalid(ValidationError::OutOfRange { field, value, max, .. })
                if field == "action.shape.size_m[0]" && *value == 8.123132918665825e217
                    && *max == MAX_SHAPE_SIZE_M
        ),
        "{err:?}"
    );
    // Every size of every primitive, alone and as a compound part.
    let big = MAX_SHAPE_SIZE_M * 1.5;
    for primitive in [
        Primitive::Sphere { radius_m: big },
        Primitive::Box {
            size_m: [0.1, 0.1, big],
        },
        Primitive::Capsule {
            radius_m: 0.1,
            length_m: big,
        },
        Primitive::Cylinder {
            radius_m: big,
            length_m: 0.1,
        },
    ] {
        for shape in [
            Shape::Primitive(primitive),
            Shape::Compound(vec![ShapePart {
                offset: Pose::default(),
                shape: primitive,
            }]),
        ] {
            let err = decode::<ObstacleUpdate>(&encode(&update(shape.clone()))).unwrap_err();
            assert!(
                matches!(
                    err,
                    DecodeError::Invalid(ValidationError::OutOfRange { .. })
                ),
                "{shape:?}: {err:?}"
            );
        }
    }
    // The limit itself is a valid size.
    let at_limit = update(Shape::Primitive(Primitive::Sphere {
        radius_m: MAX_SHAPE_SIZE_M,
    }));
    assert_eq!(decode::<ObstacleUpdate>(&encode(&at_limit)), Ok(at_limit));
}
