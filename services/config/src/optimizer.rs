//! The `[optimizer]` section: the optimizer node (plans on request; with an MPC task,
//! receding-horizon tracking streamed on `cmd/<source>`).
//!
//! `config/zenarm.toml` holds the same defaults with comments; the MPC's formulation is
//! in `services/optimizer/README.md`.

use serde::{Deserialize, Serialize};

use crate::scenario::Task;

/// The optimizer node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerConfig {
    /// Command source name: targets go to `cmd/<source>`, status to `status/<source>`,
    /// liveliness `alive/<source>`.
    pub source: String,
    /// With a task (same format as a scenario's `[task]`), the node tracks it by MPC:
    /// every `mpc_replan_ticks` ticks it re-plans over a 1 s horizon from the arm's state
    /// with the sim's obstacles (a `Snapshot` query), and answers every tick with the
    /// plan. `None` (default): the node only plans on request.
    pub mpc_task: Option<Task>,
    /// Ticks between MPC re-plans (default 1: every tick).
    pub mpc_replan_ticks: u32,
    /// Minimum capsule-obstacle distance the MPC keeps, m.
    pub mpc_safety_distance_m: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            source: "optimizer".into(),
            mpc_task: None,
            mpc_replan_ticks: 1,
            mpc_safety_distance_m: 0.05,
        }
    }
}

impl OptimizerConfig {
    /// Checks the values; on error, the offending field (dotted) and why.
    pub fn check(&self) -> Result<(), (String, String)> {
        if !crate::is_key_segment(&self.source) {
            return Err((
                "optimizer.source".into(),
                format!("{:?} is not a key segment", self.source),
            ));
        }
        if self.mpc_replan_ticks == 0 {
            return Err(("optimizer.mpc_replan_ticks".into(), "must be >= 1".into()));
        }
        if !(self.mpc_safety_distance_m.is_finite() && self.mpc_safety_distance_m >= 0.0) {
            return Err((
                "optimizer.mpc_safety_distance_m".into(),
                format!("{} must be a distance >= 0", self.mpc_safety_distance_m),
            ));
        }
        if let Some(task) = &self.mpc_task {
            task.check("optimizer.mpc_task")?;
        }
        Ok(())
    }
}
