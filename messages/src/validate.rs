//! Validation of decoded messages: finite numbers, lengths, ranges and ids.
//!
//! [`crate::decode`] runs [`crate::Message::validate`] on every message, so a receiver
//! never sees a NaN joint angle, a negative radius or an id that is not a key segment. The
//! helpers are public because the sim reuses them on values that do not arrive as whole
//! messages (e.g. the id taken from an `obstacles/<id>` key).
//!
//! Errors name the offending field by its path from the message root, e.g.
//! `obstacles[2].capsules[0].normal[1]`. The path is only rendered when a check fails:
//! validating a valid message allocates nothing, so it is cheap enough for every tick.

use std::fmt;

use crate::types::{
    CapsuleDistance, CapsuleState, ControlReply, ControlRequest, Distances, FlangeGoal,
    IterationRecord, JointState, JointTarget, NodeCondition, NodeStatus, ObstacleAction,
    ObstacleDistances, ObstacleState, ObstacleUpdate, PlanObstacles, PlanRequest, PlanTask,
    PlanWeights, Pose, Primitive, RejectReason, Shape, SimEvent, SimEventKind, SolverStats,
    TimedWaypoint, Trajectory, WorldSnapshot,
};
use crate::{
    MAX_CAPSULES, MAX_COMPOUND_PARTS, MAX_HISTORY, MAX_ID_BYTES, MAX_JOINTS, MAX_LINKS,
    MAX_OBSTACLES, MAX_TEXT_BYTES, MAX_WAYPOINTS, MIN_QUATERNION_NORM,
};

/// Why a string is not a valid id (robot name, command source, obstacle id, node name).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IdError {
    /// The id is the empty string.
    #[error("is empty")]
    Empty,
    /// The id is longer than [`MAX_ID_BYTES`].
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
    /// A quaternion's norm is at most [`MIN_QUATERNION_NORM`]: it has no orientation.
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

/// Checks that `id` is usable as one Zenoh key segment: 1 to [`MAX_ID_BYTES`] bytes of
/// `[A-Za-z0-9_.-]` (so no `/`, `*`, `$`, `?`, `#`, spaces or non-ASCII).
///
/// ```
/// use zenarm_messages::{validate_id, IdError};
/// assert!(validate_id("panda_1.left-arm").is_ok());
/// assert_eq!(validate_id(""), Err(IdError::Empty));
/// assert_eq!(validate_id("a/b"), Err(IdError::BadChar { ch: '/', index: 1 }));
/// ```
pub fn validate_id(id: &str) -> Result<(), IdError> {
    if id.is_empty() {
        return Err(IdError::Empty);
    }
    if id.len() > MAX_ID_BYTES {
        return Err(IdError::TooLong {
            len: id.len(),
            max: MAX_ID_BYTES,
        });
    }
    match id
        .char_indices()
        .find(|&(_, ch)| !(ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '.')))
    {
        Some((index, ch)) => Err(IdError::BadChar { ch, index }),
        None => Ok(()),
    }
}

/// Checks a joint vector: 1 to [`MAX_JOINTS`] values, all finite. `field` names it in the
/// error (e.g. `"q"`).
pub fn validate_joint_vector(field: &'static str, q: &[f64]) -> Result<(), ValidationError> {
    joints(Path::root(field), q)
}

/// Checks a pose: finite position and orientation, orientation norm above
/// [`MIN_QUATERNION_NORM`]. `field` names it in the error.
pub fn validate_pose(field: &'static str, pose: &Pose) -> Result<(), ValidationError> {
    self::pose(Path::root(field), pose)
}

/// Checks a primitive: finite, strictly positive sizes. `field` names it in the error.
pub fn validate_primitive(field: &'static str, shape: &Primitive) -> Result<(), ValidationError> {
    primitive(Path::root(field), shape)
}

/// Checks a shape: its primitive, or a compound of 1 to [`MAX_COMPOUND_PARTS`] valid parts
/// with valid offsets. `field` names it in the error.
pub fn validate_shape(field: &'static str, shape: &Shape) -> Result<(), ValidationError> {
    self::shape(Path::root(field), shape)
}

/// One step of a field path.
#[derive(Clone, Copy)]
enum Segment {
    Field(&'static str),
    Index(usize),
}

/// A field path kept on the stack as a linked list of borrowed segments; rendered to a
/// `String` only when an error is reported.
#[derive(Clone, Copy)]
struct Path<'a> {
    parent: Option<&'a Path<'a>>,
    segment: Segment,
}

impl<'a> Path<'a> {
    fn root(name: &'static str) -> Path<'static> {
        Path {
            parent: None,
            segment: Segment::Field(name),
        }
    }

    fn field(&'a self, name: &'static str) -> Path<'a> {
        Path {
            parent: Some(self),
            segment: Segment::Field(name),
        }
    }

    fn index(&'a self, index: usize) -> Path<'a> {
        Path {
            parent: Some(self),
            segment: Segment::Index(index),
        }
    }

    fn render(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Path<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(parent) = self.parent {
            parent.fmt(f)?;
        }
        match self.segment {
            // The message root's fields are written without a leading dot.
            Segment::Field(name) if self.parent.is_none() => f.write_str(name),
            Segment::Field(name) => write!(f, ".{name}"),
            Segment::Index(index) => write!(f, "[{index}]"),
        }
    }
}

fn finite(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite {
            field: path.render(),
            value,
        })
    }
}

fn finite_all(path: Path<'_>, values: &[f64]) -> Result<(), ValidationError> {
    for (i, &value) in values.iter().enumerate() {
        finite(path.index(i), value)?;
    }
    Ok(())
}

fn positive(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    finite(path, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ValidationError::NotPositive {
            field: path.render(),
            value,
        })
    }
}

fn non_negative(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    finite(path, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(ValidationError::Negative {
            field: path.render(),
            value,
        })
    }
}

fn positive_count(path: Path<'_>, value: u32) -> Result<(), ValidationError> {
    if value > 0 {
        Ok(())
    } else {
        Err(ValidationError::NotPositive {
            field: path.render(),
            value: f64::from(value),
        })
    }
}

fn max_len(path: Path<'_>, len: usize, max: usize) -> Result<(), ValidationError> {
    if len <= max {
        Ok(())
    } else {
        Err(ValidationError::TooLong {
            field: path.render(),
            len,
            max,
        })
    }
}

fn non_empty(path: Path<'_>, len: usize) -> Result<(), ValidationError> {
    if len > 0 {
        Ok(())
    } else {
        Err(ValidationError::Empty {
            field: path.render(),
        })
    }
}

fn same_len(path: Path<'_>, expected: usize, got: usize) -> Result<(), ValidationError> {
    if expected == got {
        Ok(())
    } else {
        Err(ValidationError::WrongLength {
            field: path.render(),
            expected,
            got,
        })
    }
}

fn id(path: Path<'_>, value: &str) -> Result<(), ValidationError> {
    validate_id(value).map_err(|reason| ValidationError::BadId {
        field: path.render(),
        // Quote at most a bounded prefix of a hostile id in the error.
        id: value.chars().take(MAX_ID_BYTES * 2).collect(),
        reason,
    })
}

fn text(path: Path<'_>, value: &str) -> Result<(), ValidationError> {
    max_len(path, value.len(), MAX_TEXT_BYTES)
}

/// Ids of a list that must be sorted by id without duplicates.
fn sorted_ids<'s>(
    path: Path<'_>,
    ids: impl Iterator<Item = &'s str>,
) -> Result<(), ValidationError> {
    let mut previous: Option<&str> = None;
    for (i, current) in ids.enumerate() {
        if let Some(previous) = previous
            && previous >= current
        {
            return Err(ValidationError::NotIncreasing {
                field: path.index(i).field("id").render(),
                previous: previous.to_owned(),
                value: current.to_owned(),
            });
        }
        previous = Some(current);
    }
    Ok(())
}

fn joints(path: Path<'_>, q: &[f64]) -> Result<(), ValidationError> {
    non_empty(path, q.len())?;
    max_len(path, q.len(), MAX_JOINTS)?;
    finite_all(path, q)
}

fn pose(path: Path<'_>, pose: &Pose) -> Result<(), ValidationError> {
    finite_all(path.field("position"), &pose.position)?;
    let quat = path.field("orientation_xyzw");
    finite_all(quat, &pose.orientation_xyzw)?;
    let norm = pose
        .orientation_xyzw
        .iter()
        .map(|c| c * c)
        .sum::<f64>()
        .sqrt();
    if norm > MIN_QUATERNION_NORM {
        Ok(())
    } else {
        Err(ValidationError::ZeroQuaternion {
            field: quat.render(),
            norm,
        })
    }
}

fn primitive(path: Path<'_>, shape: &Primitive) -> Result<(), ValidationError> {
    match *shape {
        Primitive::Sphere { radius_m } => positive(path.field("radius_m"), radius_m),
        Primitive::Box { size_m } => {
            let size = path.field("size_m");
            for (i, &edge) in size_m.iter().enumerate() {
                positive(size.index(i), edge)?;
            }
            Ok(())
        }
        Primitive::Capsule { radius_m, length_m } | Primitive::Cylinder { radius_m, length_m } => {
            positive(path.field("radius_m"), radius_m)?;
            positive(path.field("length_m"), length_m)
        }
    }
}

fn shape(path: Path<'_>, shape: &Shape) -> Result<(), ValidationError> {
    match shape {
        Shape::Primitive(p) => primitive(path, p),
        Shape::Compound(parts) => {
            if parts.is_empty() {
                return Err(ValidationError::EmptyCompound {
                    field: path.render(),
                });
            }
            max_len(path, parts.len(), MAX_COMPOUND_PARTS)?;
            for (i, part) in parts.iter().enumerate() {
                let part_path = path.index(i);
                self::pose(part_path.field("offset"), &part.offset)?;
                primitive(part_path.field("shape"), &part.shape)?;
            }
            Ok(())
        }
    }
}

fn obstacle_state(path: Path<'_>, obstacle: &ObstacleState) -> Result<(), ValidationError> {
    id(path.field("id"), &obstacle.id)?;
    pose(path.field("pose"), &obstacle.pose)?;
    shape(path.field("shape"), &obstacle.shape)
}

fn obstacle_states(path: Path<'_>, obstacles: &[ObstacleState]) -> Result<(), ValidationError> {
    max_len(path, obstacles.len(), MAX_OBSTACLES)?;
    for (i, obstacle) in obstacles.iter().enumerate() {
        obstacle_state(path.index(i), obstacle)?;
    }
    Ok(())
}

impl JointState {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        non_negative(Path::root("sim_time_s"), self.sim_time_s)?;
        joints(Path::root("q"), &self.q)?;
        let n = self.q.len();
        same_len(Path::root("qd"), n, self.qd.len())?;
        finite_all(Path::root("qd"), &self.qd)?;
        same_len(Path::root("torque"), n, self.torque.len())?;
        finite_all(Path::root("torque"), &self.torque)?;
        pose(Path::root("flange"), &self.flange)
    }
}

fn capsule_distance(path: Path<'_>, c: &CapsuleDistance) -> Result<(), ValidationError> {
    finite(path.field("distance_m"), c.distance_m)?;
    finite_all(path.field("point_on_robot"), &c.point_on_robot)?;
    finite_all(path.field("point_on_obstacle"), &c.point_on_obstacle)?;
    finite_all(path.field("normal"), &c.normal)
}

fn obstacle_distances(path: Path<'_>, o: &ObstacleDistances) -> Result<(), ValidationError> {
    id(path.field("obstacle_id"), &o.obstacle_id)?;
    let capsules = path.field("capsules");
    max_len(capsules, o.capsules.len(), MAX_CAPSULES)?;
    // `closest` means nothing when there are no capsules, so it is only checked when
    // there are some.
    if !o.capsules.is_empty() && usize::from(o.closest) >= o.capsules.len() {
        return Err(ValidationError::IndexOutOfBounds {
            field: path.field("closest").render(),
            index: u64::from(o.closest),
            len: o.capsules.len(),
        });
    }
    for (i, c) in o.capsules.iter().enumerate() {
        capsule_distance(capsules.index(i), c)?;
    }
    Ok(())
}

impl Distances {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        non_negative(Path::root("sim_time_s"), self.sim_time_s)?;
        let obstacles = Path::root("obstacles");
        max_len(obstacles, self.obstacles.len(), MAX_OBSTACLES)?;
        for (i, o) in self.obstacles.iter().enumerate() {
            obstacle_distances(obstacles.index(i), o)?;
        }
        sorted_ids(
            obstacles,
            self.obstacles.iter().map(|o| o.obstacle_id.as_str()),
        )
    }
}

fn reject_reason(path: Path<'_>, reason: &RejectReason) -> Result<(), ValidationError> {
    match reason {
        RejectReason::Undecodable { detail } => text(path.field("detail"), detail),
        RejectReason::NonFinite
        | RejectReason::WrongLength { .. }
        | RejectReason::InactiveSource => Ok(()),
    }
}

impl SimEvent {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        non_negative(Path::root("sim_time_s"), self.sim_time_s)?;
        let kind = Path::root("kind");
        match &self.kind {
            // A rejected command or obstacle may come from a key whose segment is itself
            // the problem, so these quote it as bounded text rather than requiring an id.
            SimEventKind::CommandRejected { source, reason } => {
                text(kind.field("source"), source)?;
                reject_reason(kind.field("reason"), reason)
            }
            SimEventKind::ObstacleRejected {
                obstacle_id,
                detail,
            } => {
                text(kind.field("obstacle_id"), obstacle_id)?;
                text(kind.field("detail"), detail)
            }
            SimEventKind::CommandClamped { source, .. }
            | SimEventKind::WatchdogResume { source } => id(kind.field("source"), source),
            SimEventKind::WatchdogHold { source, silent_s } => {
                id(kind.field("source"), source)?;
                non_negative(kind.field("silent_s"), *silent_s)
            }
            SimEventKind::SourceSwitched { from, to } => {
                id(kind.field("from"), from)?;
                id(kind.field("to"), to)
            }
            SimEventKind::ContactBegin { obstacle_id, .. }
            | SimEventKind::ContactEnd { obstacle_id, .. } => {
                id(kind.field("obstacle_id"), obstacle_id)
            }
            SimEventKind::Overrun { late_s, .. } => non_negative(kind.field("late_s"), *late_s),
            SimEventKind::LockstepMiss { participant, .. } => {
                id(kind.field("participant"), participant)
            }
            SimEventKind::Reset => Ok(()),
        }
    }
}

impl JointTarget {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        joints(Path::root("q"), &self.q)?;
        if let Some(qd) = &self.qd {
            same_len(Path::root("qd"), self.q.len(), qd.len())?;
            finite_all(Path::root("qd"), qd)?;
        }
        Ok(())
    }
}

impl ObstacleUpdate {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        let action = Path::root("action");
        match &self.action {
            ObstacleAction::Set { pose: p, shape: s } => {
                pose(action.field("pose"), p)?;
                match s {
                    Some(s) => shape(action.field("shape"), s),
                    None => Ok(()),
                }
            }
            ObstacleAction::Remove => Ok(()),
        }
    }
}

impl ControlRequest {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        match self {
            ControlRequest::Reset { q: Some(q) } => joints(Path::root("q"), q),
            ControlRequest::Step { ticks } => positive_count(Path::root("ticks"), *ticks),
            ControlRequest::SelectSource { source } => id(Path::root("source"), source),
            ControlRequest::Reset { q: None }
            | ControlRequest::Pause
            | ControlRequest::Resume
            | ControlRequest::Snapshot => Ok(()),
        }
    }
}

fn capsule_state(path: Path<'_>, c: &CapsuleState) -> Result<(), ValidationError> {
    finite_all(path.field("a"), &c.a)?;
    finite_all(path.field("b"), &c.b)?;
    positive(path.field("radius_m"), c.radius_m)
}

fn world_snapshot(path: Path<'_>, w: &WorldSnapshot) -> Result<(), ValidationError> {
    non_negative(path.field("sim_time_s"), w.sim_time_s)?;
    positive(path.field("dt_s"), w.dt_s)?;
    id(path.field("active_source"), &w.active_source)?;
    let links = path.field("link_names");
    max_len(links, w.link_names.len(), MAX_LINKS)?;
    for (i, name) in w.link_names.iter().enumerate() {
        text(links.index(i), name)?;
    }
    // The world may be reset to a robot with joints, but a snapshot may also be taken of
    // a robot model with none; only bound and check the values here.
    let q = path.field("q");
    max_len(q, w.q.len(), MAX_JOINTS)?;
    finite_all(q, &w.q)?;
    let capsules = path.field("capsules");
    max_len(capsules, w.capsules.len(), MAX_CAPSULES)?;
    for (i, c) in w.capsules.iter().enumerate() {
        capsule_state(capsules.index(i), c)?;
    }
    let obstacles = path.field("obstacles");
    obstacle_states(obstacles, &w.obstacles)?;
    sorted_ids(obstacles, w.obstacles.iter().map(|o| o.id.as_str()))
}

impl ControlReply {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        match self {
            ControlReply::Done { .. } => Ok(()),
            ControlReply::Snapshot(w) => world_snapshot(Path::root("snapshot"), w),
            ControlReply::Refused { detail } => text(Path::root("detail"), detail),
        }
    }
}

fn timed_waypoints(path: Path<'_>, waypoints: &[TimedWaypoint]) -> Result<(), ValidationError> {
    non_empty(path, waypoints.len())?;
    max_len(path, waypoints.len(), MAX_WAYPOINTS)?;
    let mut previous: Option<f64> = None;
    for (i, w) in waypoints.iter().enumerate() {
        let item = path.index(i);
        let time = item.field("time_s");
        non_negative(time, w.time_s)?;
        if let Some(previous) = previous
            && w.time_s <= previous
        {
            return Err(ValidationError::NotIncreasing {
                field: time.render(),
                previous: previous.to_string(),
                value: w.time_s.to_string(),
            });
        }
        previous = Some(w.time_s);
        finite_all(item.field("position"), &w.position)?;
    }
    Ok(())
}

fn plan_task(path: Path<'_>, task: &PlanTask) -> Result<(), ValidationError> {
    match task {
        PlanTask::Waypoints(waypoints) => timed_waypoints(path.field("waypoints"), waypoints),
        PlanTask::Circle {
            centre,
            radius_m,
            angular_speed_rad_s,
            normal,
            phase_rad,
        } => {
            finite_all(path.field("centre"), centre)?;
            positive(path.field("radius_m"), *radius_m)?;
            finite(path.field("angular_speed_rad_s"), *angular_speed_rad_s)?;
            let normal_path = path.field("normal");
            finite_all(normal_path, normal)?;
            if normal.iter().all(|&c| c == 0.0) {
                return Err(ValidationError::ZeroVector {
                    field: normal_path.render(),
                });
            }
            finite(path.field("phase_rad"), *phase_rad)
        }
    }
}

fn plan_weights(path: Path<'_>, w: &PlanWeights) -> Result<(), ValidationError> {
    non_negative(path.field("tracking"), w.tracking)?;
    non_negative(path.field("velocity"), w.velocity)?;
    non_negative(path.field("acceleration"), w.acceleration)?;
    non_negative(path.field("jerk"), w.jerk)
}

impl PlanRequest {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        joints(Path::root("start"), &self.start)?;
        plan_task(Path::root("task"), &self.task)?;
        let steps = Path::root("steps");
        positive_count(steps, self.steps)?;
        // Lossless on every platform zenarm runs on (usize >= 32 bits).
        let max_steps = MAX_WAYPOINTS - 1;
        if self.steps as usize > max_steps {
            return Err(ValidationError::OutOfRange {
                field: steps.render(),
                value: f64::from(self.steps),
                min: 1.0,
                max: max_steps as f64,
            });
        }
        positive(Path::root("dt_s"), self.dt_s)?;
        plan_weights(Path::root("weights"), &self.weights)?;
        non_negative(Path::root("safety_distance_m"), self.safety_distance_m)?;
        if let PlanObstacles::Given(obstacles) = &self.obstacles {
            obstacle_states(Path::root("obstacles"), obstacles)?;
        }
        positive_count(Path::root("max_iterations"), self.max_iterations)
    }
}

fn iteration_record(path: Path<'_>, r: &IterationRecord) -> Result<(), ValidationError> {
    finite(path.field("cost"), r.cost)?;
    finite(path.field("tracking_cost"), r.tracking_cost)?;
    finite(path.field("smoothness_cost"), r.smoothness_cost)?;
    finite(path.field("clearance_cost"), r.clearance_cost)?;
    finite(path.field("max_violation"), r.max_violation)?;
    finite(path.field("step_norm"), r.step_norm)?;
    finite(path.field("trust_radius"), r.trust_radius)
}

fn solver_stats(path: Path<'_>, s: &SolverStats) -> Result<(), ValidationError> {
    non_negative(path.field("solve_time_s"), s.solve_time_s)?;
    finite(path.field("final_cost"), s.final_cost)?;
    finite(path.field("min_clearance_m"), s.min_clearance_m)?;
    let history = path.field("history");
    max_len(history, s.history.len(), MAX_HISTORY)?;
    for (i, r) in s.history.iter().enumerate() {
        iteration_record(history.index(i), r)?;
    }
    text(path.field("detail"), &s.detail)
}

impl Trajectory {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        positive(Path::root("dt_s"), self.dt_s)?;
        let waypoints = Path::root("waypoints");
        // Empty is allowed: a failed solve has no plan, only stats.
        max_len(waypoints, self.waypoints.len(), MAX_WAYPOINTS)?;
        if let Some(first) = self.waypoints.first() {
            for (i, q) in self.waypoints.iter().enumerate() {
                let item = waypoints.index(i);
                same_len(item, first.len(), q.len())?;
                joints(item, q)?;
            }
        }
        solver_stats(Path::root("stats"), &self.stats)
    }
}

impl FlangeGoal {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        finite_all(Path::root("position"), &self.position)?;
        finite_all(Path::root("velocity"), &self.velocity)
    }
}

impl NodeStatus {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        non_negative(Path::root("compute_us"), self.compute_us)?;
        match &self.condition {
            NodeCondition::Nominal => {}
            NodeCondition::Fallback { detail } | NodeCondition::Idle { detail } => {
                text(Path::root("condition").field("detail"), detail)?;
            }
        }
        if let Some(d) = self.min_distance_m {
            finite(Path::root("min_distance_m"), d)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_renders_fields_and_indices() {
        let root = Path::root("obstacles");
        let item = root.index(2);
        let capsules = item.field("capsules");
        let c = capsules.index(0);
        let normal = c.field("normal");
        assert_eq!(
            normal.index(1).render(),
            "obstacles[2].capsules[0].normal[1]"
        );
    }

    #[test]
    fn ids() {
        assert_eq!(validate_id("panda"), Ok(()));
        assert_eq!(validate_id("A-z_0.9"), Ok(()));
        assert_eq!(validate_id(&"a".repeat(MAX_ID_BYTES)), Ok(()));
        assert_eq!(
            validate_id(&"a".repeat(MAX_ID_BYTES + 1)),
            Err(IdError::TooLong {
                len: MAX_ID_BYTES + 1,
                max: MAX_ID_BYTES
            })
        );
        assert_eq!(validate_id(""), Err(IdError::Empty));
        for (bad, ch, index) in [
            ("a/b", '/', 1),
            ("*", '*', 0),
            ("x$", '$', 1),
            ("q?", '?', 1),
            ("h#", '#', 1),
            ("sp ace", ' ', 2),
            ("é", 'é', 0),
        ] {
            assert_eq!(
                validate_id(bad),
                Err(IdError::BadChar { ch, index }),
                "{bad}"
            );
        }
    }

    #[test]
    fn helpers_name_their_field() {
        let err = validate_joint_vector("start", &[0.0, f64::NAN]).unwrap_err();
        assert!(matches!(&err, ValidationError::NonFinite { field, .. } if field == "start[1]"));
        let err = validate_pose("pose", &Pose::at([f64::INFINITY, 0.0, 0.0])).unwrap_err();
        assert!(
            matches!(&err, ValidationError::NonFinite { field, .. } if field == "pose.position[0]")
        );
        let err = validate_primitive(
            "shape",
            &Primitive::Box {
                size_m: [1.0, 0.0, 1.0],
            },
        )
        .unwrap_err();
        assert!(
            matches!(&err, ValidationError::NotPositive { field, .. } if field == "shape.size_m[1]")
        );
        let err = validate_shape("shape", &Shape::Compound(vec![])).unwrap_err();
        assert!(matches!(&err, ValidationError::EmptyCompound { field } if field == "shape"));
    }

    #[test]
    fn error_messages_read_well() {
        let err = ValidationError::BadId {
            field: "obstacles[0].obstacle_id".into(),
            id: "a/b".into(),
            reason: IdError::BadChar { ch: '/', index: 1 },
        };
        assert_eq!(
            err.to_string(),
            "obstacles[0].obstacle_id = \"a/b\" is not a valid id: it has '/' at byte 1; only \
             A-Z a-z 0-9 _ - . are allowed"
        );
    }
}
