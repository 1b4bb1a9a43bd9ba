//! Checks of what the sim publishes: [`JointState`], [`Distances`], [`SimEvent`].

use super::error::ValidationError;
use super::geometry::pose;
use super::rules::{
    Path, finite, finite_all, id, joints, max_len, non_negative, same_len, sorted_ids, text,
};
use crate::types::{
    CapsuleDistance, Distances, JointState, ObstacleDistances, RejectReason, SimEvent, SimEventKind,
};
use crate::{MAX_CAPSULES, MAX_OBSTACLES};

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
        | RejectReason::InactiveSource
        | RejectReason::Stale { .. } => Ok(()),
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
                text(kind.field("participant"), participant)
            }
            SimEventKind::Reset => Ok(()),
            SimEventKind::InputSuppressed { key, .. } => text(kind.field("key"), key),
            SimEventKind::InputDropped { queue, .. } => id(kind.field("queue"), queue),
            SimEventKind::ParticipantGone { participant }
            | SimEventKind::ParticipantBack { participant } => {
                id(kind.field("participant"), participant)
            }
            SimEventKind::StateInvalid { detail } => text(kind.field("detail"), detail),
        }
    }
}
