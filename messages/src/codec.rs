//! The one codec: [`encode`], [`encode_into`] and [`decode`].
//!
//! A frame is a 4-byte header, `[u16 LE protocol version][u16 LE kind]`, followed by the
//! message body in bincode 2 over serde with fixed-width integers, little endian, as
//! documented byte by byte in `messages/README.md`.
//!
//! Decoding is for untrusted bytes. It never panics, and it bounds what a hostile length
//! prefix can make it allocate: the bincode byte limit is chosen per call as the smallest
//! of a fixed ladder of sizes that holds the input, so a string claiming 2^60 bytes is
//! refused ([`DecodeError::LengthOverLimit`]) instead of allocated; sequences are
//! preallocated by serde at most 1 MiB at a time and then fail on the missing bytes.
//!
//! One file over 600 lines on purpose: about 500 lines of one job (frame <-> message:
//! kinds, the error type, the header, the limit ladder and the byte-tracking reader that
//! turns bincode's errors into offsets) and 200 of unit tests that reach its private
//! reader and ladder. Split, the error classification would sit apart from the reader
//! whose offsets it reads, and the tests from the private parts they pin.

use bincode::config::{Configuration, Fixint, LittleEndian, NoLimit};
use bincode::de::read::Reader;
use bincode::enc::write::Writer;
use bincode::error::{AllowedEnumVariants, DecodeError as BincodeError, EncodeError};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::types::{
    ControlReply, ControlRequest, Distances, FlangeGoal, JointState, JointTarget, NodeStatus,
    ObstacleUpdate, PlanRequest, PlannedTrajectory, SimEvent, Trajectory,
};
use crate::validate::ValidationError;
use crate::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION};

/// Length of the frame header: protocol version (u16 LE) and kind (u16 LE).
pub const HEADER_LEN: usize = 4;

/// The message kind code, the second u16 of every frame header. Codes are stable: a
/// code is never reused for another message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
#[non_exhaustive]
pub enum MessageKind {
    /// [`JointState`].
    JointState = 1,
    /// [`Distances`].
    Distances = 2,
    /// [`SimEvent`].
    SimEvent = 3,
    /// [`JointTarget`].
    JointTarget = 4,
    /// [`ObstacleUpdate`].
    ObstacleUpdate = 5,
    /// [`ControlRequest`].
    ControlRequest = 6,
    /// [`ControlReply`].
    ControlReply = 7,
    /// [`PlanRequest`].
    PlanRequest = 8,
    /// [`Trajectory`].
    Trajectory = 9,
    /// [`NodeStatus`].
    NodeStatus = 10,
    /// [`FlangeGoal`].
    FlangeGoal = 11,
    /// [`PlannedTrajectory`].
    PlannedTrajectory = 12,
}

impl MessageKind {
    /// Every kind, in code order.
    pub const ALL: [MessageKind; 12] = [
        MessageKind::JointState,
        MessageKind::Distances,
        MessageKind::SimEvent,
        MessageKind::JointTarget,
        MessageKind::ObstacleUpdate,
        MessageKind::ControlRequest,
        MessageKind::ControlReply,
        MessageKind::PlanRequest,
        MessageKind::Trajectory,
        MessageKind::NodeStatus,
        MessageKind::FlangeGoal,
        MessageKind::PlannedTrajectory,
    ];

    /// The code written in the frame header.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// The kind with this code, if any.
    pub fn from_code(code: u16) -> Option<MessageKind> {
        MessageKind::ALL
            .into_iter()
            .find(|kind| kind.code() == code)
    }
}

impl std::fmt::Display for MessageKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{self:?} ({})", self.code())
    }
}

mod sealed {
    /// Only this crate's payloads are messages: their serde encoding cannot fail, which
    /// is what makes [`crate::encode`] infallible.
    pub trait Sealed {}
}

/// A top-level payload: something published or queried on its own key.
///
/// Implemented by [`JointState`], [`Distances`], [`SimEvent`], [`JointTarget`],
/// [`ObstacleUpdate`], [`ControlRequest`], [`ControlReply`], [`PlanRequest`],
/// [`Trajectory`], [`NodeStatus`], [`FlangeGoal`] and [`PlannedTrajectory`]; sealed.
pub trait Message: Serialize + DeserializeOwned + sealed::Sealed {
    /// The kind code written in the frame header.
    const KIND: MessageKind;

    /// Checks every documented rule (finite numbers, lengths, ranges, ids; see
    /// `messages/README.md`). [`decode`] calls it; senders may call it before publishing.
    /// Allocates only when it fails.
    fn validate(&self) -> Result<(), ValidationError>;
}

macro_rules! impl_message {
    ($($ty:ident),* $(,)?) => {$(
        impl sealed::Sealed for $ty {}
        impl Message for $ty {
            const KIND: MessageKind = MessageKind::$ty;
            fn validate(&self) -> Result<(), ValidationError> {
                self.check()
            }
        }
    )*};
}

impl_message!(
    JointState,
    Distances,
    SimEvent,
    JointTarget,
    ObstacleUpdate,
    ControlRequest,
    ControlReply,
    PlanRequest,
    Trajectory,
    NodeStatus,
    FlangeGoal,
    PlannedTrajectory,
);

/// Why bytes did not decode into a message. Offsets count bytes from the start of the
/// frame (header included) and say how far the decoder had read when it gave up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The input is shorter than the 4-byte header.
    #[error("frame of {got} bytes is shorter than the {needed}-byte header")]
    Truncated {
        /// Bytes received.
        got: usize,
        /// Header length.
        needed: usize,
    },
    /// The input is larger than [`MAX_MESSAGE_BYTES`].
    #[error("frame of {len} bytes exceeds the {max}-byte limit")]
    TooLarge {
        /// Bytes received.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The header carries another protocol version.
    #[error("unsupported protocol version {got}, expected {expected}")]
    UnsupportedVersion {
        /// Version in the header.
        got: u16,
        /// [`crate::PROTOCOL_VERSION`].
        expected: u16,
    },
    /// The header's kind code is not the one of the requested message type.
    #[error("frame holds message kind {got}, expected {expected}")]
    WrongKind {
        /// Kind code in the header.
        got: u16,
        /// The requested kind.
        expected: MessageKind,
    },
    /// The header's kind code is not a known message kind ([`peek_kind`] only).
    #[error("unknown message kind {got}")]
    UnknownKind {
        /// Kind code in the header.
        got: u16,
    },
    /// The body ended before the message did.
    #[error("body truncated at byte {offset}: at least {additional} more bytes needed")]
    TruncatedBody {
        /// Bytes read before the read that failed.
        offset: usize,
        /// Bytes that read still lacked.
        additional: usize,
    },
    /// An enum variant index is out of range.
    #[error("unknown enum variant {index} at byte {offset}; the enum has {variants} variants")]
    UnknownVariant {
        /// Bytes read, the u32 variant index included.
        offset: usize,
        /// The index found.
        index: u64,
        /// Number of variants of the enum being decoded.
        variants: u64,
    },
    /// An `Option` tag is neither 0 nor 1.
    #[error("invalid Option tag {tag} at byte {offset}; expected 0 or 1")]
    InvalidOptionTag {
        /// Bytes read, the tag included.
        offset: usize,
        /// The tag found.
        tag: u8,
    },
    /// A `bool` is neither 0 nor 1.
    #[error("invalid bool {value} at byte {offset}; expected 0 or 1")]
    InvalidBool {
        /// Bytes read, the bool included.
        offset: usize,
        /// The byte found.
        value: u8,
    },
    /// A string is not valid UTF-8.
    #[error("string ending at byte {offset} is not UTF-8 (valid up to its byte {valid_up_to})")]
    InvalidUtf8 {
        /// Bytes read, the string included.
        offset: usize,
        /// Length of its valid UTF-8 prefix.
        valid_up_to: usize,
    },
    /// A string's length prefix claims more bytes than the frame can hold (a hostile
    /// prefix, or a frame cut inside a long string; a cut inside a short one is
    /// [`DecodeError::TruncatedBody`]).
    #[error("length prefix {length} at byte {offset} exceeds the decode limit of {limit} bytes")]
    LengthOverLimit {
        /// Bytes read, the u64 length prefix included.
        offset: usize,
        /// The length claimed.
        length: u64,
        /// The byte limit in force for this frame.
        limit: usize,
    },
    /// The message decoded but bytes remain after it.
    #[error("{count} trailing bytes after the message")]
    TrailingBytes {
        /// Bytes left over.
        count: usize,
    },
    /// Any other malformed body (not expected from the crate's own types; kept so that no
    /// decoder error is lost).
    #[error("malformed body at byte {offset}: {detail}")]
    Malformed {
        /// Bytes read when the error occurred.
        offset: usize,
        /// The underlying decoder's description.
        detail: String,
    },
    /// The message decoded but broke a validation rule.
    #[error("invalid message: {0}")]
    Invalid(#[from] ValidationError),
}

type EncodeConfig = Configuration<LittleEndian, Fixint, NoLimit>;

const ENCODE_CONFIG: EncodeConfig = bincode::config::standard()
    .with_fixed_int_encoding()
    .with_little_endian()
    .with_no_limit();

/// Encodes `msg` as a complete frame (header and body).
///
/// Does not validate: a sender that may produce bad values (e.g. a diverging physics
/// step) should call [`Message::validate`] first, because every receiver will.
///
/// # Panics
///
/// Never: the sealed message types only hold integers, floats, strings, vectors,
/// options and enums, whose serde encoding into a `Vec` cannot fail.
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut buf = Vec::new();
    encode_into(msg, &mut buf);
    buf
}

/// Like [`encode`], but writes the frame into `buf` (cleared first), so that a loop
/// publishing every tick reuses one allocation.
pub fn encode_into<M: Message>(msg: &M, buf: &mut Vec<u8>) {
    buf.clear();
    buf.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    buf.extend_from_slice(&M::KIND.code().to_le_bytes());
    if let Err(err) = bincode::serde::encode_into_writer(msg, VecWriter(buf), ENCODE_CONFIG) {
        // Unreachable (see `sealed::Sealed`). If it were reached it would be a bug in
        // this crate, and sending a half-written frame would hide it.
        unreachable!("encoding {} cannot fail, yet did: {err}", M::KIND);
    }
}

/// A bincode writer appending to a `Vec`; never fails.
struct VecWriter<'a>(&'a mut Vec<u8>);

impl Writer for VecWriter<'_> {
    fn write(&mut self, bytes: &[u8]) -> Result<(), EncodeError> {
        self.0.extend_from_slice(bytes);
        Ok(())
    }
}

/// Reads the header of a frame and returns its kind, e.g. to dispatch a payload of
/// unknown type. Checks length and version like [`decode`].
pub fn peek_kind(bytes: &[u8]) -> Result<MessageKind, DecodeError> {
    let code = header(bytes)?;
    MessageKind::from_code(code).ok_or(DecodeError::UnknownKind { got: code })
}

/// Checks the frame length and version; returns the kind code.
fn header(bytes: &[u8]) -> Result<u16, DecodeError> {
    let [v0, v1, k0, k1, ..] = *bytes else {
        return Err(DecodeError::Truncated {
            got: bytes.len(),
            needed: HEADER_LEN,
        });
    };
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let version = u16::from_le_bytes([v0, v1]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion {
            got: version,
            expected: PROTOCOL_VERSION,
        });
    }
    Ok(u16::from_le_bytes([k0, k1]))
}

/// Decodes one complete frame into a validated `M`.
///
/// Checks, in order: header length ([`DecodeError::Truncated`]), frame size
/// ([`DecodeError::TooLarge`]), version ([`DecodeError::UnsupportedVersion`]), kind
/// ([`DecodeError::WrongKind`]), the body (typed errors carrying the byte offset), no
/// trailing bytes ([`DecodeError::TrailingBytes`]), then [`Message::validate`]
/// ([`DecodeError::Invalid`]). Never panics, whatever the input.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let code = header(bytes)?;
    if code != M::KIND.code() {
        return Err(DecodeError::WrongKind {
            got: code,
            expected: M::KIND,
        });
    }
    let msg: M = decode_body(bytes)?;
    msg.validate()?;
    Ok(msg)
}

/// A slice reader that remembers how far it got, for error offsets and trailing bytes.
struct TrackingReader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Reader for TrackingReader<'_> {
    fn read(&mut self, out: &mut [u8]) -> Result<(), BincodeError> {
        let src = self
            .pos
            .checked_add(out.len())
            .and_then(|end| self.bytes.get(self.pos..end));
        match src {
            Some(src) => {
                out.copy_from_slice(src);
                self.pos += out.len();
                Ok(())
            }
            None => Err(BincodeError::UnexpectedEnd {
                additional: out.len() - self.bytes.len().saturating_sub(self.pos),
            }),
        }
    }
}

/// Decodes the body of `frame` (after the header) with a byte limit fitted to it.
///
/// bincode checks the limit before allocating a string from its length prefix, so the
/// limit bounds that allocation. It must exceed the body by more than the widest
/// primitive (16 bytes), or a truncated body would report the limit instead of the
/// missing bytes; the ladder below keeps a lying prefix to at most 4x the frame (and 1
/// KiB for small frames).
fn decode_body<M: DeserializeOwned>(frame: &[u8]) -> Result<M, DecodeError> {
    const SLACK: usize = 16;
    macro_rules! ladder {
        ($($limit:expr),*) => {
            $(
                if frame.len() + SLACK <= $limit {
                    return decode_body_with_limit::<M, { $limit }>(frame);
                }
            )*
        };
    }
    ladder!(
        1 << 10,
        1 << 12,
        1 << 14,
        1 << 16,
        1 << 18,
        1 << 20,
        1 << 22,
        1 << 24,
        1 << 26
    );
    decode_body_with_limit::<M, { MAX_MESSAGE_BYTES + 1024 }>(frame)
}

fn decode_body_with_limit<M: DeserializeOwned, const LIMIT: usize>(
    frame: &[u8],
) -> Result<M, DecodeError> {
    let config = ENCODE_CONFIG.with_limit::<LIMIT>();
    let mut reader = TrackingReader {
        bytes: frame,
        pos: HEADER_LEN,
    };
    match bincode::serde::decode_from_reader::<M, _, _>(&mut reader, config) {
        Ok(msg) => match frame.len() - reader.pos {
            0 => Ok(msg),
            count => Err(DecodeError::TrailingBytes { count }),
        },
        Err(err) => Err(classify(err, frame, reader.pos, LIMIT)),
    }
}

/// Turns a bincode error into ours, with the offset the reader had reached.
fn classify(err: BincodeError, frame: &[u8], offset: usize, limit: usize) -> DecodeError {
    match err {
        BincodeError::UnexpectedEnd { additional } => {
            DecodeError::TruncatedBody { offset, additional }
        }
        BincodeError::UnexpectedVariant {
            type_name: "Option<T>",
            allowed: AllowedEnumVariants::Range { min: 0, max: 1 },
            found,
        } => DecodeError::InvalidOptionTag {
            offset,
            tag: u8::try_from(found).unwrap_or(u8::MAX),
        },
        BincodeError::InvalidBooleanValue(value) => DecodeError::InvalidBool { offset, value },
        BincodeError::Utf8 { inner } => DecodeError::InvalidUtf8 {
            offset,
            valid_up_to: inner.valid_up_to(),
        },
        // Raised right after reading a string's u64 length prefix, which is therefore the
        // 8 bytes before `offset`.
        BincodeError::LimitExceeded => DecodeError::LengthOverLimit {
            offset,
            length: length_before(frame, offset),
            limit,
        },
        BincodeError::OutsideUsizeRange(length) => DecodeError::LengthOverLimit {
            offset,
            length,
            limit,
        },
        BincodeError::OtherString(detail) => match parse_unknown_variant(&detail) {
            Some((index, variants)) => DecodeError::UnknownVariant {
                offset,
                index,
                variants,
            },
            None => DecodeError::Malformed { offset, detail },
        },
        other => DecodeError::Malformed {
            offset,
            detail: other.to_string(),
        },
    }
}

/// The u64 LE ending at `offset`, or 0 if there is none.
fn length_before(frame: &[u8], offset: usize) -> u64 {
    offset
        .checked_sub(8)
        .and_then(|start| frame.get(start..offset))
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map_or(0, u64::from_le_bytes)
}

/// serde's derived enum deserializer reports an out-of-range variant index as the custom
/// error "invalid value: integer `7`, expected variant index 0 <= i < 4" (serde_derive
/// `de/identifier.rs`); bincode passes it on as text. Returns `(7, 4)`.
fn parse_unknown_variant(detail: &str) -> Option<(u64, u64)> {
    let rest = detail.strip_prefix("invalid value: integer `")?;
    let (index, rest) = rest.split_once('`')?;
    let variants = rest.strip_prefix(", expected variant index 0 <= i < ")?;
    Some((index.parse().ok()?, variants.parse().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{ObstacleAction, Pose, Primitive, Shape};

    fn target() -> JointTarget {
        JointTarget {
            tick: 3,
            q: vec![0.25, -0.5],
            qd: Some(vec![0.0, 1.0]),
        }
    }

    #[test]
    fn kind_codes_are_stable_and_round_trip() {
        let codes: Vec<u16> = MessageKind::ALL.iter().map(|k| k.code()).collect();
        assert_eq!(codes, (1..=12).collect::<Vec<u16>>());
        for kind in MessageKind::ALL {
            assert_eq!(MessageKind::from_code(kind.code()), Some(kind));
        }
        assert_eq!(MessageKind::from_code(0), None);
        assert_eq!(MessageKind::from_code(13), None);
        assert_eq!(JointState::KIND, MessageKind::JointState);
        assert_eq!(Distances::KIND.code(), 2);
        assert_eq!(SimEvent::KIND.code(), 3);
        assert_eq!(JointTarget::KIND.code(), 4);
        assert_eq!(ObstacleUpdate::KIND.code(), 5);
        assert_eq!(ControlRequest::KIND.code(), 6);
        assert_eq!(ControlReply::KIND.code(), 7);
        assert_eq!(PlanRequest::KIND.code(), 8);
        assert_eq!(Trajectory::KIND.code(), 9);
        assert_eq!(PlannedTrajectory::KIND.code(), 12);
        assert_eq!(MessageKind::Trajectory.to_string(), "Trajectory (9)");
    }

    #[test]
    fn encode_into_reuses_and_clears_the_buffer() {
        let mut buf = vec![0xAA; 3];
        encode_into(&target(), &mut buf);
        assert_eq!(buf, encode(&target()));
        encode_into(&target(), &mut buf);
        assert_eq!(buf, encode(&target()));
    }

    #[test]
    fn peek_kind_reads_the_header() {
        assert_eq!(peek_kind(&encode(&target())), Ok(MessageKind::JointTarget));
        assert_eq!(
            peek_kind(&[5, 0, 99, 0]),
            Err(DecodeError::UnknownKind { got: 99 })
        );
        assert_eq!(
            peek_kind(&[2, 0]),
            Err(DecodeError::Truncated { got: 2, needed: 4 })
        );
        assert_eq!(
            peek_kind(&[1, 0, 4, 0]),
            Err(DecodeError::UnsupportedVersion {
                got: 1,
                expected: 5
            })
        );
    }

    #[test]
    fn parses_serde_variant_message() {
        assert_eq!(
            parse_unknown_variant("invalid value: integer `7`, expected variant index 0 <= i < 4"),
            Some((7, 4))
        );
        assert_eq!(parse_unknown_variant("something else"), None);
        assert_eq!(
            parse_unknown_variant("invalid value: integer `x`, expected variant index 0 <= i < 4"),
            None
        );
    }

    #[test]
    fn tracking_reader_reports_missing_bytes() {
        let bytes = [1, 2, 3];
        let mut reader = TrackingReader {
            bytes: &bytes,
            pos: 1,
        };
        let mut out = [0; 2];
        assert!(reader.read(&mut out).is_ok());
        assert_eq!((out, reader.pos), ([2, 3], 3));
        let mut out = [0; 4];
        assert!(matches!(
            reader.read(&mut out),
            Err(BincodeError::UnexpectedEnd { additional: 4 })
        ));
        assert_eq!(reader.pos, 3);
    }

    #[test]
    fn limit_ladder_never_masks_truncation() {
        // Compound obstacles of 1 to 16 boxes (frames of 174 to 1434 bytes, reads at
        // every alignment), cut at every length: the missing bytes must be reported,
        // never the limit, which a limit too close to the frame size would hit first.
        let part = crate::types::ShapePart {
            offset: Pose::at([0.0, 0.0, 0.1]),
            shape: Primitive::Box {
                size_m: [0.1, 0.2, 0.3],
            },
        };
        for parts in 1..=crate::MAX_COMPOUND_PARTS {
            for apply_at_tick in [None, Some(5)] {
                let msg = ObstacleUpdate {
                    apply_at_tick,
                    action: ObstacleAction::Set {
                        pose: Pose::default(),
                        shape: Some(Shape::Compound(vec![part; parts])),
                    },
                };
                let bytes = encode(&msg);
                for cut in HEADER_LEN..bytes.len() {
                    let err = decode::<ObstacleUpdate>(&bytes[..cut]).unwrap_err();
                    assert!(
                        matches!(err, DecodeError::TruncatedBody { .. }),
                        "{parts} parts cut at {cut}: {err:?}"
                    );
                }
                assert_eq!(decode::<ObstacleUpdate>(&bytes), Ok(msg));
            }
        }
        // The worst case by construction: with 63 + 63 joints, the read of qd[61] starts
        // at body byte 1017, so the cuts to 1021..=1024 frame bytes end it 1 to 4 bytes
        // short of the 1 KiB rung plus a u64.
        let msg = JointTarget {
            tick: 0,
            q: vec![1.0; 63],
            qd: Some(vec![2.0; 63]),
        };
        let bytes = encode(&msg);
        for cut in HEADER_LEN..bytes.len() {
            let err = decode::<JointTarget>(&bytes[..cut]).unwrap_err();
            assert!(
                matches!(err, DecodeError::TruncatedBody { .. }),
                "cut at {cut}: {err:?}"
            );
        }
    }

    #[test]
    fn large_frames_use_a_larger_limit() {
        // About 1 MiB of waypoints: decoded under one of the upper rungs of the ladder.
        let msg = Trajectory {
            dt_s: 0.1,
            waypoints: vec![vec![0.5; 64]; 2100],
            stats: crate::types::SolverStats {
                status: crate::types::SolveStatus::Converged,
                iterations: 1,
                banded_fallbacks: 0,
                solve_time_s: 0.0,
                final_cost: 0.0,
                min_clearance_m: 0.0,
                history: vec![],
                detail: "x".repeat(crate::MAX_TEXT_BYTES),
            },
        };
        let bytes = encode(&msg);
        assert!(bytes.len() > 1 << 20);
        assert_eq!(decode::<Trajectory>(&bytes), Ok(msg));
    }

    #[test]
    fn too_large_frames_are_refused_before_decoding() {
        let mut bytes = vec![0u8; MAX_MESSAGE_BYTES + 1];
        bytes[..4].copy_from_slice(&[5, 0, 5, 0]);
        assert_eq!(
            decode::<ObstacleUpdate>(&bytes),
            Err(DecodeError::TooLarge {
                len: MAX_MESSAGE_BYTES + 1,
                max: MAX_MESSAGE_BYTES
            })
        );
    }

    #[test]
    fn invalid_messages_are_rejected_after_decoding() {
        let msg = ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::default(),
                shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: -1.0 })),
            },
        };
        let err = decode::<ObstacleUpdate>(&encode(&msg)).unwrap_err();
        assert!(
            matches!(
                &err,
                DecodeError::Invalid(ValidationError::NotPositive { field, value })
                    if field == "action.shape.radius_m" && *value == -1.0
            ),
            "{err:?}"
        );
    }
}
