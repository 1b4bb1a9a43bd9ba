//! The zenarm sim: the robot in rapier at a fixed rate, obstacles moved over Zenoh,
//! distances every tick, a safety gate in front of the drives.
//!
//! - [`World`]: the pure physics core (no clock, no I/O): a rapier multibody built from
//!   the model crate's URDF, computed PD joint drives, kinematic obstacles, signed
//!   distances from the geometry crate (`zenarm-geometry`, on parry).
//! - [`CommandGate`]: which command source is followed, rejection and clamping of
//!   targets, the watchdog.
//! - [`SimCore`]: the node's logic without Zenoh (inputs in, messages of each tick out).
//! - [`SimNode`]: the Zenoh node: publishers, subscribers, control queryable,
//!   liveliness, and the realtime or lockstep clock (the default feature `node`; without
//!   it the crate builds without Zenoh, as the fuzz targets use it).

mod core;
mod gate;
#[cfg(feature = "node")]
mod node;
mod world;

pub use core::{
    ControlOutcome, INVALID_BEYOND_LIMITS_RAD, MAX_LIMITED_KEYS, MAX_PENDING_UPDATES,
    MAX_TRACKED_NODES, SimCore,
};
pub use gate::{AcceptedTarget, CommandGate, GateCounters, MAX_WARNED_SOURCES};
#[cfg(feature = "node")]
pub use node::{INBOX_CAPACITY, MAX_WAITING_STEPS, NodeError, SimNode};
pub use world::{World, WorldError, WorldSettings};
