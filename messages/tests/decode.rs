//! Decoding untrusted bytes: every malformed frame is a typed error carrying its numbers,
//! and no input panics or allocates more than a few times its own size.

mod common;

use common::*;
use proptest::prelude::*;
use zenarm_messages::*;

#[test]
fn every_truncation_is_a_typed_error() {
    for (kind, bytes) in samples() {
        for len in 0..bytes.len() {
            let err = decode_as(kind, &bytes[..len]).unwrap_err();
            if len < HEADER_LEN {
                assert_eq!(
                    err,
                    DecodeError::Truncated {
                        got: len,
                        needed: HEADER_LEN
                    }
                );
            } else {
                assert!(
                    matches!(err, DecodeError::TruncatedBody { offset, additional }
                        if offset <= len && additional > 0),
                    "{kind} cut at {len}: {err:?}"
                );
            }
        }
    }
}

#[test]
fn truncated_body_reports_where_and_how_much() {
    let bytes = encode(&joint_state());
    // Cut in the middle of the tick: the u64 read starts at byte 4 and lacks 5 bytes.
    assert_eq!(
        decode::<JointState>(&bytes[..7]),
        Err(DecodeError::TruncatedBody {
            offset: 4,
            additional: 5
        })
    );
}

#[test]
fn trailing_bytes_are_rejected() {
    for (kind, mut bytes) in samples() {
        bytes.push(0);
        assert_eq!(
            decode_as(kind, &bytes),
            Err(DecodeError::TrailingBytes { count: 1 }),
            "{kind}"
        );
        bytes.extend_from_slice(&[1, 2]);
        assert_eq!(
            decode_as(kind, &bytes),
            Err(DecodeError::TrailingBytes { count: 3 })
        );
    }
}

#[test]
fn other_versions_are_rejected() {
    for version in [0u16, 1, 2, 3, 4, 6, 0x0500, u16::MAX] {
        let mut bytes = encode(&joint_state());
        bytes[..2].copy_from_slice(&version.to_le_bytes());
        assert_eq!(
            decode::<JointState>(&bytes),
            Err(DecodeError::UnsupportedVersion {
                got: version,
                expected: PROTOCOL_VERSION
            })
        );
    }
}

#[test]
fn wrong_kinds_are_rejected() {
    let bytes = encode(&joint_state());
    assert_eq!(
        decode::<JointTarget>(&bytes),
        Err(DecodeError::WrongKind {
            got: 1,
            expected: MessageKind::JointTarget
        })
    );
    for (kind, bytes) in samples() {
        for other in MessageKind::ALL {
            if other != kind {
                assert_eq!(
                    decode_as(other, &bytes),
                    Err(DecodeError::WrongKind {
                        got: kind.code(),
                        expected: other
                    })
                );
            }
        }
    }
    let mut bytes = encode(&joint_state());
    bytes[2..4].copy_from_slice(&0u16.to_le_bytes());
    assert!(matches!(
        decode::<JointState>(&bytes),
        Err(DecodeError::WrongKind { got: 0, .. })
    ));
}

#[test]
fn unknown_variant_indices_are_rejected() {
    // ObstacleUpdate: header (4), None tag (1), then the ObstacleAction index at 5..9.
    let mut bytes = encode(&sphere_update());
    bytes[5..9].copy_from_slice(&2u32.to_le_bytes());
    assert_eq!(
        decode::<ObstacleUpdate>(&bytes),
        Err(DecodeError::UnknownVariant {
            offset: 9,
            index: 2,
            variants: 2
        })
    );
    // The Primitive index sits after the pose (56), Some tag (1), Shape index (4).
    let at = 9 + 56 + 1 + 4;
    let mut bytes = encode(&sphere_update());
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(
        decode::<ObstacleUpdate>(&bytes),
        Err(DecodeError::UnknownVariant {
            offset: at + 4,
            index: u64::from(u32::MAX),
            variants: 4
        })
    );
    // SimEventKind has 16 variants.
    let mut bytes = encode(&sim_event(SimEventKind::Reset));
    bytes[20..24].copy_from_slice(&16u32.to_le_bytes());
    assert_eq!(
        decode::<SimEvent>(&bytes),
        Err(DecodeError::UnknownVariant {
            offset: 24,
            index: 16,
            variants: 16
        })
    );
}

#[test]
fn invalid_option_tags_are_rejected() {
    for tag in [2u8, 0x80, 0xff] {
        let mut bytes = encode(&sphere_update());
        bytes[4] = tag;
        assert_eq!(
            decode::<ObstacleUpdate>(&bytes),
            Err(DecodeError::InvalidOptionTag { offset: 5, tag })
        );
    }
}

#[test]
fn invalid_bools_are_rejected() {
    // PlanRequest: header (4), start (8 + 16), then free_start at 28.
    let mut bytes = encode(&plan_request());
    assert_eq!(bytes[28], 0);
    bytes[28] = 2;
    assert_eq!(
        decode::<PlanRequest>(&bytes),
        Err(DecodeError::InvalidBool {
            offset: 29,
            value: 2
        })
    );
}

#[test]
fn invalid_utf8_is_rejected() {
    let mut bytes = encode(&ControlRequest::SelectSource {
        source: "abc".into(),
    });
    // header (4), variant (4), length (8), then "abc" at 16..19.
    bytes[17] = 0xff;
    assert_eq!(
        decode::<ControlRequest>(&bytes),
        Err(DecodeError::InvalidUtf8 {
            offset: 19,
            valid_up_to: 1
        })
    );
}

#[test]
fn huge_string_length_is_refused_without_allocating() {
    let length = 1u64 << 60;
    let mut bytes = encode(&ControlRequest::SelectSource {
        source: "abc".into(),
    });
    bytes[8..16].copy_from_slice(&length.to_le_bytes());
    assert!(matches!(
        decode::<ControlRequest>(&bytes),
        Err(DecodeError::LengthOverLimit { offset: 16, length: l, limit }) if l == length && limit <= 1024
    ));
    // u64::MAX too: the limit check cannot overflow.
    bytes[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(matches!(
        decode::<ControlRequest>(&bytes),
        Err(DecodeError::LengthOverLimit {
            length: u64::MAX,
            ..
        })
    ));
}

#[test]
fn huge_vec_length_fails_on_missing_bytes() {
    // A lying Vec<f64> count is not preallocated beyond serde's cautious 1 MiB; decoding
    // stops at the first missing element. (Were 2^60 elements allocated, this test
    // would abort.)
    for length in [1u64 << 60, u64::MAX] {
        let mut bytes = encode(&joint_state());
        bytes[20..28].copy_from_slice(&length.to_le_bytes());
        assert!(
            matches!(
                decode::<JointState>(&bytes),
                Err(DecodeError::TruncatedBody { .. })
            ),
            "{length}"
        );
    }
    // Same for a Vec of structs (Distances.obstacles) and a nested Vec (waypoints).
    let mut bytes = encode(&common::distances());
    bytes[20..28].copy_from_slice(&(1u64 << 60).to_le_bytes());
    assert!(decode::<Distances>(&bytes).is_err());
    let mut bytes = encode(&trajectory(SolveStatus::Failed));
    bytes[12..20].copy_from_slice(&(1u64 << 60).to_le_bytes());
    assert!(decode::<Trajectory>(&bytes).is_err());
}

#[test]
fn validation_runs_after_decoding() {
    let mut msg = joint_state();
    msg.q[1] = f64::NAN;
    let err = decode::<JointState>(&encode(&msg)).unwrap_err();
    assert!(
        matches!(&err, DecodeError::Invalid(ValidationError::NonFinite { field, .. }) if field == "q[1]"),
        "{err:?}"
    );
    assert!(err.to_string().contains("q[1] is not finite"), "{err}");
}

#[test]
fn random_bytes_never_panic() {
    let mut rng = XorShift(0x5eed_1234_abcd_0001);
    let mut buf = Vec::new();
    for round in 0..4000 {
        buf.clear();
        let len = rng.below(160);
        buf.extend((0..len).map(|_| rng.byte()));
        // Most rounds get a valid header, so the body decoder is exercised too.
        let kind = MessageKind::ALL[rng.below(MessageKind::ALL.len())];
        if round % 4 != 0 && buf.len() >= 4 {
            buf[..2].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
            buf[2..4].copy_from_slice(&kind.code().to_le_bytes());
        }
        for kind in MessageKind::ALL {
            if let Ok(reencoded) = reencode(kind, &buf) {
                // A frame that decodes is canonical: it re-encodes to the same bytes.
                assert_eq!(reencoded, buf);
            }
        }
    }
}

#[test]
fn mutated_valid_frames_never_panic() {
    let mut rng = XorShift(0x0dd_ba11_cafe_f00d);
    let mut decoded_ok = 0usize;
    for (kind, original) in samples() {
        for _ in 0..300 {
            let mut bytes = original.clone();
            for _ in 0..1 + rng.below(3) {
                let at = rng.below(bytes.len());
                bytes[at] ^= 1 + rng.byte() % 255;
            }
            match rng.below(4) {
                0 => bytes.truncate(rng.below(bytes.len() + 1)),
                1 => bytes.push(rng.byte()),
                _ => {}
            }
            if let Ok(reencoded) = reencode(kind, &bytes) {
                assert_eq!(reencoded, bytes);
                decoded_ok += 1;
            }
        }
    }
    // Mutated floats often stay valid; the test must reach the success path too.
    assert!(decoded_ok > 0);
}

fn finite() -> impl Strategy<Value = f64> {
    -1e6..1e6f64
}

fn pose() -> impl Strategy<Value = Pose> {
    (
        prop::array::uniform3(finite()),
        prop::array::uniform4(0.1..1.0f64),
    )
        .prop_map(|(position, orientation_xyzw)| Pose {
            position,
            orientation_xyzw,
        })
}

fn primitive() -> impl Strategy<Value = Primitive> {
    let size = 1e-3..10.0f64;
    prop_oneof![
        size.clone()
            .prop_map(|radius_m| Primitive::Sphere { radius_m }),
        prop::array::uniform3(size.clone()).prop_map(|size_m| Primitive::Box { size_m }),
        (size.clone(), size.clone())
            .prop_map(|(radius_m, length_m)| Primitive::Capsule { radius_m, length_m }),
        (size.clone(), size)
            .prop_map(|(radius_m, length_m)| Primitive::Cylinder { radius_m, length_m }),
    ]
}

fn shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        primitive().prop_map(Shape::Primitive),
        prop::collection::vec(
            (pose(), primitive()).prop_map(|(offset, shape)| ShapePart { offset, shape }),
            1..=MAX_COMPOUND_PARTS
        )
        .prop_map(Shape::Compound),
    ]
}

fn obstacle_update() -> impl Strategy<Value = ObstacleUpdate> {
    let action = prop_oneof![
        (pose(), prop::option::of(shape()))
            .prop_map(|(pose, shape)| ObstacleAction::Set { pose, shape }),
        Just(ObstacleAction::Remove),
    ];
    (prop::option::of(any::<u64>()), action).prop_map(|(apply_at_tick, action)| ObstacleUpdate {
        apply_at_tick,
        action,
    })
}

fn joint_state_strategy() -> impl Strategy<Value = JointState> {
    (1..=MAX_JOINTS)
        .prop_flat_map(|n| {
            (
                any::<u64>(),
                0.0..1e6f64,
                prop::collection::vec(finite(), n),
                prop::collection::vec(finite(), n),
                prop::collection::vec(finite(), n),
                pose(),
            )
        })
        .prop_map(|(tick, sim_time_s, q, qd, torque, flange)| JointState {
            tick,
            sim_time_s,
            q,
            qd,
            torque,
            flange,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn joint_state_round_trips(msg in joint_state_strategy()) {
        let bytes = encode(&msg);
        prop_assert_eq!(bytes.len(), 4 + 8 + 8 + 3 * (8 + 8 * msg.q.len()) + 56);
        prop_assert_eq!(decode::<JointState>(&bytes), Ok(msg));
    }

    #[test]
    fn obstacle_update_round_trips(msg in obstacle_update()) {
        prop_assert_eq!(decode::<ObstacleUpdate>(&encode(&msg)), Ok(msg));
    }
}
