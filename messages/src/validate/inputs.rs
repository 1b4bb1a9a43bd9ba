//! Checks of what others send the sim and the reactive controller: [`JointTarget`],
//! [`ObstacleUpdate`], [`FlangeGoal`].

use super::error::ValidationError;
use super::geometry::{pose, shape};
use super::rules::{Path, finite_all, joints, same_len};
use crate::types::{FlangeGoal, JointTarget, ObstacleAction, ObstacleUpdate};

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

impl FlangeGoal {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        finite_all(Path::root("position"), &self.position)?;
        finite_all(Path::root("velocity"), &self.velocity)
    }
}
