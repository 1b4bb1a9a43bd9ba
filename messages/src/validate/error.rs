//! The errors of validation: [`ValidationError`] names the offending field, [`IdError`]
//! says what is wrong with an id.

/// Why a string is not a valid id (robot name, command source, obstacle id, node name).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IdError {
    /// The id is the empty string.
    #[error("is empty")]
    Empty,
    /// The id is longer than [`MAX_ID_BYTES`](crate::MAX_ID_BYTES).
    #[error("is {len} bytes long, at most {max} allowed")]
    TooLong {
        /// Its length, bytes.
        len: usize,
        /// The limit, bytes.
        max: usize,
    },
    /// The id holds a character outside `[A-Za-z0-9_.-]`.
    #[error("has {ch:?} at byte {index}; only A-Z a-z 0-9 _ - . are allowed")]
    BadChar {
        /// The offending character.
        ch: char,
        /// Its byte offset in the id.
        index: usize,
    },
}

/// Why a message failed validation. `field` is the path of the offending value from the
/// message root, e.g. `flange.orientation_xyzw` or `waypoints[3][1]`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ValidationError {
    /// A number is NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// Path of the value.
        field: String,
        /// The value.
        value: f64,
    },
    /// A value that must be strictly positive is not (an integer count is reported as
    /// its `f64` value, exact for every `u32`).
    #[error("{field} must be > 0, got {value}")]
    NotPositive {
        /// Path of the value.
        field: String,
        /// The value.
        value: f64,
    },
    /// A value that must be zero or positive is negative.
    #[error("{field} must be >= 0, got {value}")]
    Negative {
        /// Path of the value.
        field: String,
        /// The value.
        value: f64,
    },
    /// A value lies outside its allowed range `min..=max`.
    #[error("{field} = {value} is outside {min}..={max}")]
    OutOfRange {
        /// Path of the value.
        field: String,
        /// The value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A vector does not have the length it must match.
    #[error("{field} has {got} elements, expected {expected}")]
    WrongLength {
        /// Path of the vector.
        field: String,
        /// Required length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A vector or string that must not be empty is empty.
    #[error("{field} is empty")]
    Empty {
        /// Path of the vector or string.
        field: String,
    },
    /// A vector or string is longer than its limit.
    #[error("{field} has length {len}, at most {max} allowed")]
    TooLong {
        /// Path of the vector or string.
        field: String,
        /// Actual length (elements, or bytes for a string).
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A quaternion's norm is at most [`MIN_QUATERNION_NORM`](crate::MIN_QUATERNION_NORM):
    /// it has no orientation.
    #[error("{field} is a zero quaternion (norm {norm})")]
    ZeroQuaternion {
        /// Path of the quaternion.
        field: String,
        /// Its norm.
        norm: f64,
    },
    /// A direction vector (e.g. a plane normal) is zero.
    #[error("{field} is a zero vector")]
    ZeroVector {
        /// Path of the vector.
        field: String,
    },
    /// A compound shape has no parts.
    #[error("{field} is a compound with no parts")]
    EmptyCompound {
        /// Path of the shape.
        field: String,
    },
    /// An id is not a valid key segment.
    #[error("{field} = {id:?} is not a valid id: it {reason}")]
    BadId {
        /// Path of the id.
        field: String,
        /// The id as received.
        id: String,
        /// What is wrong with it.
        reason: IdError,
    },
    /// An index points past the end of the vector it indexes.
    #[error("{field} = {index} is out of bounds for {len} elements")]
    IndexOutOfBounds {
        /// Path of the index.
        field: String,
        /// The index.
        index: u64,
        /// Length of the indexed vector.
        len: usize,
    },
    /// An id refers to an obstacle the message does not hold (a plan request's track of
    /// an obstacle that is not among its obstacles).
    #[error("{field} = {id:?} names no obstacle of the message")]
    UnknownObstacle {
        /// Path of the id.
        field: String,
        /// The id.
        id: String,
    },
    /// A sequence that must be strictly increasing is not (waypoint times, ids sorted
    /// without duplicates).
    #[error("{field} = {value} does not come strictly after the previous {previous}")]
    NotIncreasing {
        /// Path of the element.
        field: String,
        /// The previous element.
        previous: String,
        /// The element.
        value: String,
    },
}
