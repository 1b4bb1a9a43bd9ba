//! Arbitrary bytes through the one codec, as every zenarm receiver meets them.
//!
//! Invariants, for any input:
//! - [`peek_kind`] and [`decode`] as each of the twelve message types never panic;
//! - a frame decodes as at most one type: the one its header names (`peek_kind`);
//! - what decodes re-encodes to exactly the same bytes (the layout is canonical: fixed
//!   integers, 0/1 tags, no padding), and those decode to the same value.

#![no_main]

use std::fmt::Debug;

use libfuzzer_sys::fuzz_target;
use zenarm_messages::{
    ControlReply, ControlRequest, Distances, FlangeGoal, JointState, JointTarget, Message,
    MessageKind, NodeStatus, ObstacleUpdate, PlanRequest, PlannedTrajectory, SimEvent, Trajectory,
    decode, encode, peek_kind,
};

/// Decodes `bytes` as `M`; when it decodes, checks the kind and the round trip. Returns
/// whether it decoded.
fn check<M: Message + PartialEq + Debug>(bytes: &[u8], peeked: Option<MessageKind>) -> bool {
    let Ok(msg) = decode::<M>(bytes) else {
        return false;
    };
    assert_eq!(
        peeked,
        Some(M::KIND),
        "decoded as {} but the header says {peeked:?}",
        M::KIND
    );
    let again = encode(&msg);
    assert_eq!(
        again,
        bytes,
        "{} re-encodes to other bytes: {msg:?}",
        M::KIND
    );
    let back = decode::<M>(&again)
        .unwrap_or_else(|e| panic!("{} re-encoded does not decode: {e}: {msg:?}", M::KIND));
    assert_eq!(back, msg, "{} round trip changed the value", M::KIND);
    true
}

fuzz_target!(|data: &[u8]| {
    let peeked = peek_kind(data).ok();
    let decoded = [
        check::<JointState>(data, peeked),
        check::<Distances>(data, peeked),
        check::<SimEvent>(data, peeked),
        check::<JointTarget>(data, peeked),
        check::<ObstacleUpdate>(data, peeked),
        check::<ControlRequest>(data, peeked),
        check::<ControlReply>(data, peeked),
        check::<PlanRequest>(data, peeked),
        check::<Trajectory>(data, peeked),
        check::<NodeStatus>(data, peeked),
        check::<FlangeGoal>(data, peeked),
        check::<PlannedTrajectory>(data, peeked),
    ];
    assert!(
        decoded.iter().filter(|d| **d).count() <= 1,
        "one frame decoded as several types"
    );
});
