//! What the sim publishes: the joint state and the distances every tick
//! (`sim/state`, `sim/distances`) and its events (`sim/events`).

use serde::{Deserialize, Serialize};

use super::geometry::Pose;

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
    /// Realtime: the target answers a tick too far behind the sim's
    /// (`sim.stale_command_ticks`): a command delayed in the network, or replayed.
    Stale {
        /// The tick the target answers.
        tick: u64,
        /// The sim's tick when it arrived.
        sim_tick: u64,
    },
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
        /// What was waited for: the keys that did not answer, comma-separated
        /// (`cmd/<source>`, `obstacles/<id>`, `status/<node>`).
        participant: String,
        /// Total misses since start.
        total: u64,
    },
    /// The sim was reset.
    Reset,
    /// Rejections of input on `key` were not reported one by one (at most one event per
    /// key per second of sim time): this many since the last event for that key.
    InputSuppressed {
        /// The key's tail (`cmd/<source>`, `obstacles/<id>`), quoted as bounded text.
        key: String,
        /// Rejections not reported.
        suppressed: u64,
    },
    /// Inbound messages dropped unhandled: a queue was full (the oldest go first) or a
    /// payload was larger than any zenarm message. Reported at most once a second.
    InputDropped {
        /// Which queue: `commands`, `obstacles`, `control`, `status`, or `oversized`.
        queue: String,
        /// Total dropped from it since start.
        total: u64,
    },
    /// Lockstep: a participant's liveliness token went away. The sim no longer waits for
    /// it; when it is the active command source the arm holds until it is back.
    ParticipantGone {
        /// The participant (a node name, or the active source).
        participant: String,
    },
    /// Lockstep: a participant's liveliness token is back.
    ParticipantBack {
        /// The participant.
        participant: String,
    },
    /// The physics produced a non-finite or out-of-range state: it was not published;
    /// the arm was put back at its last valid state, at rest, and holds there.
    StateInvalid {
        /// What was wrong.
        detail: String,
    },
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
