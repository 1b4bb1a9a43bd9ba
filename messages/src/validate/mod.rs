//! Validation of decoded messages: finite numbers, lengths, ranges and ids.
//!
//! [`crate::decode`] runs [`crate::Message::validate`] on every message, so a receiver
//! never sees a NaN joint angle, a negative radius or an id that is not a key segment. The
//! helpers are public because the sim reuses them on values that do not arrive as whole
//! messages (e.g. the id taken from an `obstacles/<id>` key).
//!
//! Errors name the offending field by its path from the message root, e.g.
//! `obstacles[2].capsules[0].normal[1]`. The path is only rendered when a check fails:
//! validating a valid message allocates nothing, so it is cheap enough for every tick.
//!
//! One file per message family, as in the types (`sim`, `inputs`, `control`, `plan`,
//! `status`), built from the field rules of `rules` and the pose and shape checks of
//! `geometry`; `error` holds the error types.

mod control;
mod error;
mod geometry;
mod inputs;
mod plan;
mod rules;
mod sim;
mod status;

pub use error::{IdError, ValidationError};

use crate::MAX_ID_BYTES;
use crate::types::{Pose, Primitive, Shape};
use geometry::{pose, primitive, shape};
use rules::{Path, joints};

/// Checks that `id` is usable as one Zenoh key segment: 1 to [`MAX_ID_BYTES`] bytes of
/// `[A-Za-z0-9_.-]` (so no `/`, `*`, `$`, `?`, `#`, spaces or non-ASCII).
///
/// ```
/// use zenarm_messages::{validate_id, IdError};
/// assert!(validate_id("panda_1.left-arm").is_ok());
/// assert_eq!(validate_id(""), Err(IdError::Empty));
/// assert_eq!(validate_id("a/b"), Err(IdError::BadChar { ch: '/', index: 1 }));
/// ```
pub fn validate_id(id: &str) -> Result<(), IdError> {
    if id.is_empty() {
        return Err(IdError::Empty);
    }
    if id.len() > MAX_ID_BYTES {
        return Err(IdError::TooLong {
            len: id.len(),
            max: MAX_ID_BYTES,
        });
    }
    match id
        .char_indices()
        .find(|&(_, ch)| !(ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '.')))
    {
        Some((index, ch)) => Err(IdError::BadChar { ch, index }),
        None => Ok(()),
    }
}

/// Checks a joint vector: 1 to [`MAX_JOINTS`] values, all finite. `field` names it in the
/// error (e.g. `"q"`).
pub fn validate_joint_vector(field: &'static str, q: &[f64]) -> Result<(), ValidationError> {
    joints(Path::root(field), q)
}

/// Checks a pose: finite position and orientation, orientation norm above
/// [`MIN_QUATERNION_NORM`]. `field` names it in the error.
pub fn validate_pose(field: &'static str, pose: &Pose) -> Result<(), ValidationError> {
    self::pose(Path::root(field), pose)
}

/// Checks a primitive: finite, strictly positive sizes of at most
/// [`MAX_SHAPE_SIZE_M`](crate::MAX_SHAPE_SIZE_M).
/// `field` names it in the error.
pub fn validate_primitive(field: &'static str, shape: &Primitive) -> Result<(), ValidationError> {
    primitive(Path::root(field), shape)
}

/// Checks a shape: its primitive, or a compound of 1 to [`MAX_COMPOUND_PARTS`] valid parts
/// with valid offsets. `field` names it in the error.
pub fn validate_shape(field: &'static str, shape: &Shape) -> Result<(), ValidationError> {
    self::shape(Path::root(field), shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids() {
        assert_eq!(validate_id("panda"), Ok(()));
        assert_eq!(validate_id("A-z_0.9"), Ok(()));
        assert_eq!(validate_id(&"a".repeat(MAX_ID_BYTES)), Ok(()));
        assert_eq!(
            validate_id(&"a".repeat(MAX_ID_BYTES + 1)),
            Err(IdError::TooLong {
                len: MAX_ID_BYTES + 1,
                max: MAX_ID_BYTES
            })
        );
        assert_eq!(validate_id(""), Err(IdError::Empty));
        for (bad, ch, index) in [
            ("a/b", '/', 1),
            ("*", '*', 0),
            ("x$", '$', 1),
            ("q?", '?', 1),
            ("h#", '#', 1),
            ("sp ace", ' ', 2),
            ("é", 'é', 0),
        ] {
            assert_eq!(
                validate_id(bad),
                Err(IdError::BadChar { ch, index }),
                "{bad}"
            );
        }
    }

    #[test]
    fn helpers_name_their_field() {
        let err = validate_joint_vector("start", &[0.0, f64::NAN]).unwrap_err();
        assert!(matches!(&err, ValidationError::NonFinite { field, .. } if field == "start[1]"));
        let err = validate_pose("pose", &Pose::at([f64::INFINITY, 0.0, 0.0])).unwrap_err();
        assert!(
            matches!(&err, ValidationError::NonFinite { field, .. } if field == "pose.position[0]")
        );
        let err = validate_primitive(
            "shape",
            &Primitive::Box {
                size_m: [1.0, 0.0, 1.0],
            },
        )
        .unwrap_err();
        assert!(
            matches!(&err, ValidationError::NotPositive { field, .. } if field == "shape.size_m[1]")
        );
        let err = validate_shape("shape", &Shape::Compound(vec![])).unwrap_err();
        assert!(matches!(&err, ValidationError::EmptyCompound { field } if field == "shape"));
    }

    #[test]
    fn error_messages_read_well() {
        let err = ValidationError::BadId {
            field: "obstacles[0].obstacle_id".into(),
            id: "a/b".into(),
            reason: IdError::BadChar { ch: '/', index: 1 },
        };
        assert_eq!(
            err.to_string(),
            "obstacles[0].obstacle_id = \"a/b\" is not a valid id: it has '/' at byte 1; only \
             A-Z a-z 0-9 _ - . are allowed"
        );
    }
}
