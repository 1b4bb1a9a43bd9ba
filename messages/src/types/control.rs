//! The sim's control queryable (`sim/control`): requests, replies and the world
//! snapshot.

use serde::{Deserialize, Serialize};

use super::geometry::{Pose, Shape};

/// Request to the sim's `zenarm/<robot>/sim/control` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ControlRequest {
    /// Reset time to tick 0 and the arm to `q` at rest (`None`: the configured start).
    Reset {
        /// Joint positions to reset to.
        q: Option<Vec<f64>>,
    },
    /// Stop advancing time.
    Pause,
    /// Advance time again.
    Resume,
    /// While paused, advance exactly this many ticks.
    Step {
        /// Number of ticks (> 0).
        ticks: u32,
    },
    /// Follow joint targets from `cmd/<source>` only.
    SelectSource {
        /// The source name.
        source: String,
    },
    /// Return the whole world.
    Snapshot,
}

/// One obstacle as the sim holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleState {
    /// Its id.
    pub id: String,
    /// World pose.
    pub pose: Pose,
    /// Shape.
    pub shape: Shape,
}

/// One robot collision capsule, posed in the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CapsuleState {
    /// Link index it belongs to.
    pub link_index: u16,
    /// Segment start (centre of one end sphere), world frame.
    pub a: [f64; 3],
    /// Segment end, world frame.
    pub b: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
}

/// The sim's whole world, returned by [`ControlRequest::Snapshot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSnapshot {
    /// Current tick.
    pub tick: u64,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// Tick period, seconds.
    pub dt_s: f64,
    /// Whether time is paused.
    pub paused: bool,
    /// `true` in lockstep mode, `false` in realtime.
    pub lockstep: bool,
    /// The active command source.
    pub active_source: String,
    /// Names of the robot's links in chain order (the `link_index` of other messages).
    pub link_names: Vec<String>,
    /// Current joint positions.
    pub q: Vec<f64>,
    /// Robot capsules in capsule order (the `capsule_index` of other messages).
    pub capsules: Vec<CapsuleState>,
    /// Obstacles, sorted by id.
    pub obstacles: Vec<ObstacleState>,
}

/// Reply of the sim's control queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ControlReply {
    /// Done; the sim is now at this tick.
    Done {
        /// Current tick.
        tick: u64,
    },
    /// The world, for [`ControlRequest::Snapshot`].
    Snapshot(WorldSnapshot),
    /// The request was refused.
    Refused {
        /// Why, in words.
        detail: String,
    },
}
