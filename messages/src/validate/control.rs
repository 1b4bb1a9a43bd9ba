//! Checks of the sim's control queryable: [`ControlRequest`], [`ControlReply`] and the
//! world snapshot (its obstacle list also serves [`crate::PlanRequest`]).

use super::error::ValidationError;
use super::geometry::{pose, shape};
use super::rules::{
    Path, finite_all, id, joints, max_len, non_negative, positive, positive_count, sorted_ids, text,
};
use crate::types::{CapsuleState, ControlReply, ControlRequest, ObstacleState, WorldSnapshot};
use crate::{MAX_CAPSULES, MAX_JOINTS, MAX_LINKS, MAX_OBSTACLES};

pub(super) fn obstacle_state(
    path: Path<'_>,
    obstacle: &ObstacleState,
) -> Result<(), ValidationError> {
    id(path.field("id"), &obstacle.id)?;
    pose(path.field("pose"), &obstacle.pose)?;
    shape(path.field("shape"), &obstacle.shape)
}

pub(super) fn obstacle_states(
    path: Path<'_>,
    obstacles: &[ObstacleState],
) -> Result<(), ValidationError> {
    max_len(path, obstacles.len(), MAX_OBSTACLES)?;
    for (i, obstacle) in obstacles.iter().enumerate() {
        obstacle_state(path.index(i), obstacle)?;
    }
    Ok(())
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
