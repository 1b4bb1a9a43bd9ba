//! Node status (`status/<node>`): what a tick cost and how it went.

use serde::{Deserialize, Serialize};

/// What a node was doing on a tick, in a [`NodeStatus`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum NodeCondition {
    /// Normal operation (the sim stepped; a controller solved its problem).
    Nominal,
    /// A controller could not solve its problem and is braking to a stop within its
    /// limits; it recovers by itself when the problem is feasible again.
    Fallback {
        /// Why, in words (e.g. the solver status).
        detail: String,
    },
    /// The node is not commanding (no goal yet, no state, the sim lost, paused).
    Idle {
        /// Why, in words.
        detail: String,
    },
    /// A controller commands, but not with its whole problem: the reactive QP relaxed
    /// its dampers (they and the joint limits could not all hold: an obstacle inside the
    /// safety distance or closing faster than the limits allow; the arm is pushed out as
    /// fast as they permit), or the hybrid's reactive layer has no valid plan and tracks
    /// the task alone.
    Degraded {
        /// What is missing, in words.
        detail: String,
    },
}

/// Published by every node that works per tick on `zenarm/<robot>/status/<node>`: what
/// the tick cost and how it went. Kept apart from the state streams so that those stay
/// bit-identical between runs (compute times never are).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    /// The tick this status is about (the JointState tick a controller answered, the
    /// tick the sim just produced).
    pub tick: u64,
    /// Wall time the node spent computing this tick, microseconds (the sim: physics
    /// step plus distance queries; a controller: from receiving the state to having the
    /// target ready, solver included).
    pub compute_us: f64,
    /// How the tick went.
    pub condition: NodeCondition,
    /// Solver iterations spent on this tick (0 for nodes without a solver).
    pub solver_iterations: u32,
    /// Constraints the controller's problem held on this tick (0 for the sim).
    pub active_constraints: u32,
    /// Smallest robot-obstacle distance the node saw on this tick, metres; `None` when
    /// there is no obstacle.
    pub min_distance_m: Option<f64>,
    /// Re-plans this node has made since it started (cumulative; 0 for nodes that do not
    /// plan).
    pub replans: u64,
    /// Ticks this node answered late since it started (cumulative): states passed over
    /// unanswered, and answers finished after the next state had already arrived.
    pub late_ticks: u64,
    /// How late this tick started after its deadline, microseconds: the stepping
    /// thread's wake-up latency (the sim in realtime mode). `None` for ticks that have no
    /// deadline (lockstep, and nodes that answer states as they come).
    pub wake_late_us: Option<f64>,
}

impl NodeStatus {
    /// A tick that went as it should, with no figures yet (the caller sets compute time,
    /// solver figures and distance where it has them).
    pub fn nominal(tick: u64) -> Self {
        Self {
            tick,
            compute_us: 0.0,
            condition: NodeCondition::Nominal,
            solver_iterations: 0,
            active_constraints: 0,
            min_distance_m: None,
            replans: 0,
            late_ticks: 0,
            wake_late_us: None,
        }
    }

    /// A node that is not commanding, and why.
    pub fn idle(tick: u64, detail: impl Into<String>) -> Self {
        Self {
            tick,
            compute_us: 0.0,
            condition: NodeCondition::Idle {
                detail: detail.into(),
            },
            solver_iterations: 0,
            active_constraints: 0,
            min_distance_m: None,
            replans: 0,
            late_ticks: 0,
            wake_late_us: None,
        }
    }
}
