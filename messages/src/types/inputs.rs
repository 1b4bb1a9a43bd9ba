//! What others send the sim and the reactive controller: joint targets
//! (`cmd/<source>`), obstacle updates (`obstacles/<id>`) and flange goals
//! (`reactive/goal`).

use serde::{Deserialize, Serialize};

use super::geometry::{Pose, Shape};

/// Published by a controller on `zenarm/<robot>/cmd/<source>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointTarget {
    /// The tick of the JointState this target answers (lockstep uses it).
    pub tick: u64,
    /// Target joint positions, rad.
    pub q: Vec<f64>,
    /// Optional target joint velocities, rad/s (feed-forward for the PD drive).
    pub qd: Option<Vec<f64>>,
}

/// What an [`ObstacleUpdate`] does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ObstacleAction {
    /// Add the obstacle, or move it (and optionally change its shape) if it exists.
    /// Adding a new obstacle requires a shape.
    Set {
        /// New world pose of the obstacle frame.
        pose: Pose,
        /// New shape; `None` keeps the current one.
        shape: Option<Shape>,
    },
    /// Remove the obstacle (no-op if absent).
    Remove,
}

/// Published by obstacle clients on `zenarm/<robot>/obstacles/<id>`; the id is the key's
/// last segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleUpdate {
    /// In lockstep, the tick the update applies to (a scenario driver answers tick N with
    /// the poses for tick N+1); `None` means "at the next tick".
    pub apply_at_tick: Option<u64>,
    /// The change.
    pub action: ObstacleAction,
}

/// Published by clients on `zenarm/<robot>/reactive/goal`: a Cartesian goal for the
/// reactive controller's flange. It replaces the configured task until the controller
/// is reset; a client streaming goals sends one per tick (or slower: the controller
/// holds the last one, extrapolating nothing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlangeGoal {
    /// Target flange position, world frame, metres.
    pub position: [f64; 3],
    /// Velocity of the target, world frame, m/s (feed-forward; zero for a fixed point).
    pub velocity: [f64; 3],
}
