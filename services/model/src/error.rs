//! Errors of loading a robot description and of kinematic queries.

use std::path::PathBuf;

/// Why a robot description could not be turned into a [`crate::Robot`].
///
/// Every variant names the URDF element (link, joint, collision) or file at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or does not follow the URDF schema (this includes
    /// joint types urdf-rs does not know, and names the XML Namespaces rules forbid).
    #[error("URDF parse error: {0}")]
    Parse(String),
    /// The URDF declares no link.
    #[error("the URDF declares no link")]
    NoLinks,
    /// Two links or two joints share a name.
    #[error("{element} name {name:?} is declared twice")]
    DuplicateName {
        /// `"link"` or `"joint"`.
        element: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A joint refers to a link that is not declared.
    #[error("joint {joint:?} refers to undeclared {role} link {link:?}")]
    MissingLink {
        /// The joint.
        joint: String,
        /// `"parent"` or `"child"`.
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// A link is the child of two joints, or the joints form a cycle.
    #[error("kinematic loop: link {link:?} is reached by more than one path")]
    Loop {
        /// A link on the loop.
        link: String,
    },
    /// More than one link has no parent joint: the description is not one tree.
    #[error("more than one root link: {roots:?}")]
    MultipleRoots {
        /// Every link without a parent.
        roots: Vec<String>,
    },
    /// A link has several child joints and no tip was named to choose the chain.
    #[error("link {link:?} branches into joints {joints:?}: name the tip link to pick a chain")]
    Branch {
        /// The branching link.
        link: String,
        /// Its child joints.
        joints: Vec<String>,
    },
    /// The requested tip (or end-effector) link is not in the tree.
    #[error("link {link:?} is not part of the robot")]
    UnknownLink {
        /// The name asked for.
        link: String,
    },
    /// A joint type this crate does not model (floating, planar, spherical).
    #[error("joint {joint:?} has unsupported type {kind}")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// The URDF type name.
        kind: String,
    },
    /// A collision geometry that cannot be turned into a capsule.
    #[error("link {link:?} has a {geometry} collision, which zenarm cannot model as a capsule")]
    UnsupportedGeometry {
        /// The link.
        link: String,
        /// The geometry kind.
        geometry: &'static str,
    },
    /// A number is NaN or infinite.
    #[error("{element} {name:?}: {field} is not finite")]
    NonFinite {
        /// `"link"`, `"joint"` or `"collision"`.
        element: &'static str,
        /// The element's name.
        name: String,
        /// The attribute.
        field: &'static str,
    },
    /// A number is outside what makes physical sense.
    #[error("{element} {name:?}: {field} = {value} is invalid ({why})")]
    InvalidValue {
        /// `"link"`, `"joint"` or `"collision"`.
        element: &'static str,
        /// The element's name.
        name: String,
        /// The attribute.
        field: &'static str,
        /// The value found.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// A link's inertial is one no rigid body can have.
    #[error("link {link:?}: {problem} (principal moments {moments:?} kg m^2)")]
    ImplausibleInertia {
        /// The link.
        link: String,
        /// The principal moments found, ascending, kg m^2.
        moments: [f64; 3],
        /// What is wrong.
        problem: crate::inertia::InertiaProblem,
    },
    /// The configuration does not fit the robot (e.g. a home pose of the wrong length).
    #[error("config field {field}: {detail}")]
    ConfigMismatch {
        /// Dotted config field.
        field: &'static str,
        /// What does not fit.
        detail: String,
    },
    /// The limits sidecar file is malformed.
    #[error("limits file {path}: {detail}")]
    Limits {
        /// The sidecar file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// Why a kinematic query could not be answered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicsError {
    /// The joint vector has the wrong number of entries.
    #[error("expected {expected} joint values, got {got}")]
    WrongLength {
        /// Movable joints of the robot.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("the joint value at index {index} (0-based) is not finite")]
    NonFinite {
        /// Index of the offending value.
        index: usize,
    },
    /// A link index beyond the chain.
    #[error("link index {index} out of range (the chain has {links} links)")]
    NoSuchLink {
        /// The index asked for.
        index: usize,
        /// Links in the chain.
        links: usize,
    },
}

/// Why inverse kinematics did not return a solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// The query itself was malformed.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The target is not a finite point.
    #[error("the target position is not finite")]
    NonFiniteTarget,
    /// The iteration cap was reached before the residual fell below the tolerance.
    #[error(
        "IK did not converge in {iterations} iterations: residual {position_error_m:.3e} m \
         (tolerance {tolerance_m:.1e} m); the point may be out of reach within the joint limits"
    )]
    NotConverged {
        /// Iterations done.
        iterations: usize,
        /// Remaining distance between the flange and the target, metres.
        position_error_m: f64,
        /// The tolerance asked for, metres.
        tolerance_m: f64,
        /// The best configuration found.
        best_q: Vec<f64>,
    },
}
