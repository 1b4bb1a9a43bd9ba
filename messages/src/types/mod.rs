//! The wire types: every payload that travels on a zenarm key.
//!
//! Field order is the wire order (bincode writes struct fields in declaration order), so
//! reordering, inserting or removing a field is a protocol change: bump
//! [`crate::PROTOCOL_VERSION`] and update `messages/README.md` and the golden tests.
//!
//! Conventions: SI units (metres, radians, seconds, newton-metres); positions and
//! orientations in the world frame unless a field says otherwise; quaternions are stored
//! `x, y, z, w`. Joint vectors are `Vec<f64>` (length-prefixed) so any serial robot fits,
//! not only the 7-joint Panda; receivers check the length against their model.
//!
//! One file per message family: `geometry` (poses, shapes), `sim` (state, distances,
//! events), `inputs` (joint targets, obstacle updates, flange goals), `control` (the
//! sim's queryable), `plan` (the optimizer's queryable), `status` (node status). Every
//! type is re-exported here and at the crate root.

mod control;
mod geometry;
mod inputs;
mod plan;
mod sim;
mod status;

pub use control::*;
pub use geometry::*;
pub use inputs::*;
pub use plan::*;
pub use sim::*;
pub use status::*;
