//! zenarm's obstacle geometry, shared by the sim, the planners, the scenario metrics and
//! the recorder: one place that turns the wire's shapes and poses into parry shapes and
//! measures the robot's capsules against them.
//!
//! - [`shape`]: wire shapes as convex [`Part`]s in the obstacle frame, wire poses as
//!   parry poses, and the few nalgebra/parry conversions the users need.
//! - [`distance`]: the signed distance between a robot capsule and an obstacle (witness
//!   points and normal included), and a point's distance to an obstacle.
//! - [`PosedObstacle`]: an obstacle posed in the world with its parts, built from the
//!   wire types.
//! - [`scenario`]: a scenario file's shapes as wire shapes ([`wire_shape`]).
//! - [`oracle`]: an analytic capsule-sphere distance independent of parry, the reference
//!   the tests check the parry queries (and the nodes built on them) against.
//!
//! A primitive's frame convention is the wire's (capsules and cylinders along local z);
//! parry's cylinders run along y, so a cylinder part carries a fixed rotation.
//!
//! The parry here is the one rapier is built on (the same crate version), so the sim
//! hands these shapes to rapier colliders as they are.

pub mod distance;
mod obstacle;
pub mod oracle;
pub mod scenario;
pub mod shape;

pub use distance::{FAR_M, capsule_distance, point_distance};
pub use obstacle::PosedObstacle;
/// parry itself, for crates that build on the same shapes (the sim's rapier colliders).
pub use parry3d_f64 as parry;
pub use scenario::wire_shape;
pub use shape::{Part, Pose, parts_of, pose_from_wire, primitives};
