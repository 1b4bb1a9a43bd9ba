//! Checks of [`NodeStatus`].

use super::error::ValidationError;
use super::rules::{Path, finite, non_negative, text};
use crate::types::{NodeCondition, NodeStatus};

impl NodeStatus {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        non_negative(Path::root("compute_us"), self.compute_us)?;
        match &self.condition {
            NodeCondition::Nominal => {}
            NodeCondition::Fallback { detail }
            | NodeCondition::Idle { detail }
            | NodeCondition::Degraded { detail } => {
                text(Path::root("condition").field("detail"), detail)?;
            }
        }
        if let Some(d) = self.min_distance_m {
            finite(Path::root("min_distance_m"), d)?;
        }
        if let Some(late) = self.wake_late_us {
            non_negative(Path::root("wake_late_us"), late)?;
        }
        Ok(())
    }
}
