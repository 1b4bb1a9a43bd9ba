//! zenarm wire messages: the types that travel between nodes, their key expressions,
//! one codec and the validation every receiver runs.
//!
//! - The wire types, re-exported at the crate root: the payloads ([`JointState`], [`Distances`], [`SimEvent`],
//!   [`JointTarget`], [`ObstacleUpdate`], [`ControlRequest`], [`ControlReply`],
//!   [`PlanRequest`], [`Trajectory`], [`NodeStatus`], [`FlangeGoal`],
//!   [`PlannedTrajectory`]) and their parts.
//! - [`encode`] / [`decode`]: the only way bytes are made and read. A frame is
//!   `[u16 LE protocol version][u16 LE kind][bincode body]`, the body being bincode 2 over
//!   serde with fixed-width little-endian integers. `messages/README.md` documents every
//!   message byte by byte so a client without Rust (Python `struct`) can speak it.
//! - [`decode`] never panics: every malformed input is a typed [`DecodeError`], and every
//!   decoded message has passed [`Message::validate`] (finite numbers, lengths, ranges,
//!   ids) before the caller sees it.
//! - [`keys`]: one function per key expression.
//!
//! ```
//! use zenarm_messages::{decode, encode, JointTarget};
//!
//! let target = JointTarget { tick: 7, q: vec![0.0, 0.5], qd: None };
//! let bytes = encode(&target);
//! assert_eq!(decode::<JointTarget>(&bytes).unwrap(), target);
//! ```

mod codec;
pub mod keys;
mod types;
mod validate;

pub use codec::{
    DecodeError, HEADER_LEN, Message, MessageKind, decode, encode, encode_into, peek_kind,
};
pub use types::*;
pub use validate::{
    IdError, ValidationError, validate_id, validate_joint_vector, validate_pose,
    validate_primitive, validate_shape,
};

/// Version of the wire format, the first two bytes (u16 LE) of every frame. Bumped on any
/// change of a message's layout or meaning; a receiver rejects other versions
/// ([`DecodeError::UnsupportedVersion`]).
///
/// - 1: the first layout.
/// - 2: [`SolverStats::banded_fallbacks`] (u32) after [`SolverStats::iterations`].
/// - 3: [`NodeStatus::replans`] and [`NodeStatus::late_ticks`] (u64 each) at its end;
///   [`PlanRequest::obstacle_tracks`], [`PlanRequest::limit_scale`] and
///   [`PlanRequest::joint_margin_rad`] at its end; [`NodeCondition::Degraded`] (variant 3);
///   the new [`PlannedTrajectory`] (kind 12).
/// - 4: [`PlanRequest::max_solve_s`], `RejectReason::Stale`, five new `SimEventKind`s,
///   `LockstepMiss.participant` as bounded text (`messages/README.md`).
/// - 5: [`NodeStatus::wake_late_us`] (`Option<f64>`) at its end.
pub const PROTOCOL_VERSION: u16 = 5;

/// Most parts a [`Shape::Compound`] may have.
pub const MAX_COMPOUND_PARTS: usize = 16;

/// Most joints in any joint vector (`q`, `qd`, `torque`, waypoints).
pub const MAX_JOINTS: usize = 64;

/// Most bytes in an id: robot names, command sources, obstacle ids, node names (all of
/// them Zenoh key segments).
pub const MAX_ID_BYTES: usize = 64;

/// Most bytes in free text: `detail` fields, link names, ids quoted in rejection events.
pub const MAX_TEXT_BYTES: usize = 4096;

/// Most waypoints in a [`Trajectory`] (`q_0..q_T`) or a [`PlanTask::Waypoints`] list.
/// [`PlanRequest::steps`] (T) is at most `MAX_WAYPOINTS - 1` so that its plan fits.
pub const MAX_WAYPOINTS: usize = 100_000;

/// Most obstacles in one message ([`Distances`], [`WorldSnapshot`], [`PlanObstacles`]).
pub const MAX_OBSTACLES: usize = 1024;

/// Most robot collision capsules in one message (per obstacle in [`Distances`], in a
/// [`WorldSnapshot`]).
pub const MAX_CAPSULES: usize = 256;

/// Most link names in a [`WorldSnapshot`].
pub const MAX_LINKS: usize = 256;

/// Most iteration records in [`SolverStats::history`].
pub const MAX_HISTORY: usize = 10_000;

/// Largest frame [`decode`] accepts, header included (64 MiB: a [`Trajectory`] of
/// [`MAX_WAYPOINTS`] waypoints of [`MAX_JOINTS`] joints is about 52 MB). Bigger inputs are
/// refused with [`DecodeError::TooLarge`] before any byte of the body is read.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Smallest quaternion norm accepted; below it the orientation cannot be normalised.
pub const MIN_QUATERNION_NORM: f64 = 1e-9;

/// Largest radius, length or box edge of a shape, m. A kilometre is no obstacle for an arm
/// of a metre; far larger sizes (about 1e200 m, whose squares overflow) made the contact
/// query under the sim's distances panic (parry's EPA, found by `fuzz/`'s sim_core target).
pub const MAX_SHAPE_SIZE_M: f64 = 1000.0;
