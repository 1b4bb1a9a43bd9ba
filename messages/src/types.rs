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

use serde::{Deserialize, Serialize};

/// A rigid pose: position in metres and unit quaternion `x, y, z, w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation as a quaternion `x, y, z, w`; must not be zero (normalised on use).
    pub orientation_xyzw: [f64; 4],
}

impl Pose {
    /// The identity orientation at `position`.
    pub fn at(position: [f64; 3]) -> Self {
        Self {
            position,
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self::at([0.0; 3])
    }
}

/// Published by the sim every tick on `zenarm/<robot>/sim/state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Tick number, starting at 0 after a reset.
    pub tick: u64,
    /// Simulated time, seconds (`tick * dt`).
    pub sim_time_s: f64,
    /// Joint positions, rad (or m for prismatic joints), one per movable joint.
    pub q: Vec<f64>,
    /// Joint velocities, rad/s.
    pub qd: Vec<f64>,
    /// Torque applied by the joint drives during the last step, N m.
    pub torque: Vec<f64>,
    /// World pose of the end-effector (flange) link.
    pub flange: Pose,
}

/// Distance between one robot collision capsule and one obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CapsuleDistance {
    /// Index of the robot link the capsule belongs to (0 = the base link, in chain order).
    pub link_index: u16,
    /// Index of the capsule among all of the robot's capsules (see the world snapshot).
    pub capsule_index: u16,
    /// Signed distance, metres: negative when the two penetrate.
    pub distance_m: f64,
    /// Closest point on the robot capsule, world frame.
    pub point_on_robot: [f64; 3],
    /// Closest point on the obstacle, world frame.
    pub point_on_obstacle: [f64; 3],
    /// Unit normal pointing from the robot towards the obstacle, world frame.
    pub normal: [f64; 3],
}

/// All distances between the robot and one obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleDistances {
    /// The obstacle's id (the last segment of its `obstacles/<id>` key).
    pub obstacle_id: String,
    /// Index into `capsules` of the closest capsule.
    pub closest: u16,
    /// One entry per robot capsule, in capsule order.
    pub capsules: Vec<CapsuleDistance>,
}

impl ObstacleDistances {
    /// The entry of the capsule closest to this obstacle (`None` for a robot without
    /// capsules, or an out-of-range `closest`, which validation rejects).
    pub fn closest_capsule(&self) -> Option<&CapsuleDistance> {
        self.capsules.get(usize::from(self.closest))
    }
}

/// Published by the sim every tick on `zenarm/<robot>/sim/distances`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distances {
    /// The tick these distances belong to (same as the JointState of that tick).
    pub tick: u64,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// One entry per obstacle in the world, sorted by id.
    pub obstacles: Vec<ObstacleDistances>,
}

impl Distances {
    /// The smallest distance over every obstacle and capsule (`None` without obstacles).
    pub fn min_distance(&self) -> Option<f64> {
        self.obstacles
            .iter()
            .flat_map(|o| o.capsules.iter().map(|c| c.distance_m))
            .reduce(f64::min)
    }
}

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

/// A primitive collision shape, in its own frame (capsules and cylinders along local z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Primitive {
    /// A ball.
    Sphere {
        /// Radius, metres (> 0).
        radius_m: f64,
    },
    /// A box, centred on its frame.
    Box {
        /// Full edge lengths along x, y, z, metres (each > 0).
        size_m: [f64; 3],
    },
    /// A capsule along local z, centred on its frame.
    Capsule {
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Length of the segment between the two sphere centres, metres (> 0).
        length_m: f64,
    },
    /// A cylinder along local z, centred on its frame.
    Cylinder {
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Full height, metres (> 0).
        length_m: f64,
    },
}

/// One part of a compound shape: a primitive placed relative to the obstacle's frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShapePart {
    /// Pose of the part in the obstacle's frame.
    pub offset: Pose,
    /// The part's shape.
    pub shape: Primitive,
}

/// An obstacle's shape: one primitive, or a compound of primitives (e.g. the report's
/// "tree": a trunk cylinder under a foliage sphere).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A single primitive centred on the obstacle's frame.
    Primitive(Primitive),
    /// Several primitives, each offset in the obstacle's frame (at least one, at most
    /// [`crate::MAX_COMPOUND_PARTS`]).
    Compound(Vec<ShapePart>),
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

/// Why the sim refused a joint target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum RejectReason {
    /// The payload did not decode (or failed validation).
    Undecodable {
        /// The decoder's message.
        detail: String,
    },
    /// A value was NaN or infinite.
    NonFinite,
    /// The joint vector had the wrong length.
    WrongLength {
        /// Joints the robot has.
        expected: u32,
        /// Values received.
        got: u32,
    },
    /// The target came from a source that is not the active one.
    InactiveSource,
}

/// Something notable the sim reports on `zenarm/<robot>/sim/events`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum SimEventKind {
    /// A joint target was refused and not applied.
    CommandRejected {
        /// The command source (`cmd/<source>`).
        source: String,
        /// Why.
        reason: RejectReason,
    },
    /// A joint target was outside the joint limits and was clamped to them.
    CommandClamped {
        /// The command source.
        source: String,
        /// Bit i set when joint i was clamped.
        joints_mask: u64,
    },
    /// The active source fell silent for longer than the watchdog time; the arm holds.
    WatchdogHold {
        /// The silent source.
        source: String,
        /// How long it had been silent, seconds of sim time.
        silent_s: f64,
    },
    /// A valid target from the active source arrived after a watchdog hold.
    WatchdogResume {
        /// The source that resumed.
        source: String,
    },
    /// The active command source changed.
    SourceSwitched {
        /// Previous source.
        from: String,
        /// New source.
        to: String,
    },
    /// An obstacle update was refused; the world is unchanged.
    ObstacleRejected {
        /// The obstacle id from the key.
        obstacle_id: String,
        /// Why, in words.
        detail: String,
    },
    /// A robot link started touching an obstacle.
    ContactBegin {
        /// The obstacle.
        obstacle_id: String,
        /// The link index.
        link_index: u16,
    },
    /// A robot link stopped touching an obstacle.
    ContactEnd {
        /// The obstacle.
        obstacle_id: String,
        /// The link index.
        link_index: u16,
    },
    /// Realtime mode: ticks finished after their deadline.
    Overrun {
        /// Total overruns since start.
        total: u64,
        /// Lateness of the latest overrun, seconds of wall time.
        late_s: f64,
    },
    /// Lockstep mode: a participant did not answer within the timeout.
    LockstepMiss {
        /// The participant that was waited for.
        participant: String,
        /// Total misses since start.
        total: u64,
    },
    /// The sim was reset.
    Reset,
}

/// A [`SimEventKind`] stamped with the tick it happened at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimEvent {
    /// Tick at which it happened.
    pub tick: u64,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// What happened.
    pub kind: SimEventKind,
}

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

/// A flange position the plan should pass through at a given time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedWaypoint {
    /// Time from the plan start, seconds.
    pub time_s: f64,
    /// Flange position, world frame, metres.
    pub position: [f64; 3],
}

/// What a plan should track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum PlanTask {
    /// Timed flange waypoints.
    Waypoints(Vec<TimedWaypoint>),
    /// The report's circle: `centre + radius (cos(w t + phase), sin(w t + phase), 0)` in
    /// the plane with the given normal.
    Circle {
        /// Circle centre, metres.
        centre: [f64; 3],
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Angular speed, rad/s.
        angular_speed_rad_s: f64,
        /// Plane normal (non-zero).
        normal: [f64; 3],
        /// Phase at t = 0, rad.
        phase_rad: f64,
    },
}

/// Weights of the plan's cost terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanWeights {
    /// Flange position tracking, per m^2.
    pub tracking: f64,
    /// Squared joint velocity.
    pub velocity: f64,
    /// Squared joint acceleration.
    pub acceleration: f64,
    /// Squared joint jerk (0 disables the term).
    pub jerk: f64,
}

/// Which problem the optimizer solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum PlanObjective {
    /// zenarm's problem: hard limits and whole-arm clearance, solved by SQP.
    Constrained,
    /// The report's own penalty cost with bounds only (for comparison).
    Report,
}

/// Where the optimizer takes obstacles from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PlanObstacles {
    /// Ask the sim for its current world.
    FromSim,
    /// Use exactly these.
    Given(Vec<ObstacleState>),
}

/// Request to the optimizer's `zenarm/<robot>/optimizer/plan` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRequest {
    /// Start configuration q_0.
    pub start: Vec<f64>,
    /// Let the solver move q_0 too (the report's setting).
    pub free_start: bool,
    /// What to track.
    pub task: PlanTask,
    /// Number of waypoints after the start, T (> 0).
    pub steps: u32,
    /// Time between waypoints, seconds (> 0).
    pub dt_s: f64,
    /// Cost weights.
    pub weights: PlanWeights,
    /// Minimum distance between every robot capsule and every obstacle, metres (>= 0).
    pub safety_distance_m: f64,
    /// Obstacles to avoid.
    pub obstacles: PlanObstacles,
    /// The problem to solve.
    pub objective: PlanObjective,
    /// Iteration cap (> 0).
    pub max_iterations: u32,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum SolveStatus {
    /// Converged to a feasible plan (verified with exact distances).
    Converged,
    /// No feasible plan found; the returned one is the least infeasible.
    Infeasible,
    /// Stopped at the iteration cap.
    IterationLimit,
    /// The request could not be solved at all (see `detail`).
    Failed,
}

/// One solver iteration, the way the report plotted its convergence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Total cost.
    pub cost: f64,
    /// Tracking term.
    pub tracking_cost: f64,
    /// Smoothness terms together.
    pub smoothness_cost: f64,
    /// Clearance/penalty term (the report's objective) or 0.
    pub clearance_cost: f64,
    /// Largest constraint violation, in the constraint's unit.
    pub max_violation: f64,
    /// Step size (infinity norm of the accepted step, rad).
    pub step_norm: f64,
    /// Trust-region radius, rad.
    pub trust_radius: f64,
}

/// Statistics of a solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverStats {
    /// How it ended.
    pub status: SolveStatus,
    /// Iterations done.
    pub iterations: u32,
    /// QP subproblems of this solve that the banded interior-point solver refused or
    /// failed and Clarabel solved instead (0 when the banded solver is not used).
    pub banded_fallbacks: u32,
    /// Wall time of the solve, seconds.
    pub solve_time_s: f64,
    /// Final cost.
    pub final_cost: f64,
    /// Smallest exact capsule-obstacle distance over the plan, metres.
    pub min_clearance_m: f64,
    /// Per-iteration history.
    pub history: Vec<IterationRecord>,
    /// Human-readable remark (empty when none).
    pub detail: String,
}

/// Reply of the optimizer: the plan and how it was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Time between waypoints, seconds.
    pub dt_s: f64,
    /// Waypoints q_0..q_T, each one joint vector.
    pub waypoints: Vec<Vec<f64>>,
    /// Solver statistics.
    pub stats: SolverStats,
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
}

impl NodeStatus {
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
        }
    }
}
