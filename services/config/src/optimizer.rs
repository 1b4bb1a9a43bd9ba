//! The `[optimizer]` section: the optimizer node (plans on request; with an MPC task,
//! receding-horizon tracking streamed on `cmd/<source>`; with a hybrid task, plans over
//! seconds published on `optimizer/trajectory`, `[optimizer.hybrid]`).
//!
//! `config/zenarm.toml` holds the same defaults with comments; the MPC's and the hybrid
//! planner's formulations are in `services/optimizer/README.md`.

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
    /// An obstacle sensed moving up to this speed is predicted at that constant velocity
    /// over the MPC's whole horizon, m/s. Default 0.3.
    pub mpc_slow_obstacle_m_s: f64,
    /// A faster one is predicted to move on at most this far from where it was last
    /// seen, m, and held there. A 0.7 to 1.8 m/s drop onto the elbow extrapolated over
    /// the 1 s horizon sweeps the sphere through the arm: no plan keeps clear of that,
    /// and the MPC's re-plans ended in contact; predicted 0.25 m on, the re-plans (every
    /// tick, with the obstacle sensed at each while it is near) move the arm out of its
    /// way (BENCHMARKS.md, session 15). Default 0.25.
    pub mpc_fast_obstacle_travel_m: f64,
    /// An obstacle seen faster than `mpc_slow_obstacle_m_s` is kept further away by the
    /// ground an arm giving way at this rate loses before it moves as fast:
    /// `(v^2 - slow^2) / (2 braking)`, m/s^2, capped at `mpc_fast_obstacle_margin_cap_m`;
    /// the speed `v` remembered over `mpc_obstacle_speed_memory_s`. A fast obstacle that
    /// stopped near the arm and started again (the near-base sphere reversing into the
    /// hand at 1 m/s) came within 33 mm of a 50 mm safety distance (BENCHMARKS.md,
    /// session 23). 0: no margin. Default 4.
    pub mpc_fast_obstacle_braking_m_s2: f64,
    /// The largest such margin, m. Default 0.1.
    pub mpc_fast_obstacle_margin_cap_m: f64,
    /// The time constant over which a speed seen is forgotten, s (the remembered speed
    /// decays as `exp(-t / memory)`). Default 10.
    pub mpc_obstacle_speed_memory_s: f64,
    /// The fastest such a margin grows, m/s: an obstacle first seen fast does not put
    /// the arm inside its margin at once (the plans' push-out took the arm over its
    /// velocity limits). Default 0.25.
    pub mpc_fast_obstacle_margin_growth_m_s: f64,
    /// With a task (same format as a scenario's `[task]`), the node is the hybrid's
    /// planner: it plans the task over `hybrid.horizon_s` with the obstacles as sensed
    /// and predicted, re-plans when `[optimizer.hybrid]` says so, and publishes each plan
    /// on `optimizer/trajectory` (a `PlannedTrajectory`) and a status every tick; it
    /// never publishes on `cmd/`. Exclusive with `mpc_task`. `None` (default): no
    /// hybrid planning.
    pub hybrid_task: Option<Task>,
    /// The hybrid planner's settings (used with `hybrid_task`).
    pub hybrid: HybridConfig,
    /// A `PlanRequest` for more steps than this is refused (a `Failed` reply naming the
    /// cap). Default 2000 (100 s at 0.05 s; a scenario's plan has about 260).
    pub max_plan_steps: u32,
    /// A `PlanRequest` for more SQP iterations than this is refused. Default 1000 (the
    /// scenario plans take 100, the report's problem 200).
    pub max_plan_iterations: u32,
    /// A `PlanRequest` whose obstacles (given, or the sim's for "from the sim") have more
    /// primitive parts than this in all is refused (a compound obstacle counts its
    /// parts, a primitive 1): the SQP's distance work grows with parts x capsules x
    /// steps. Default 256.
    pub max_plan_obstacle_parts: u32,
    /// Longest a served plan may be solved, s of the node's wall time: the SQP stops at
    /// its last iterate when the budget runs out, with the status `IterationLimit` and a
    /// detail that says so. A request's own `max_solve_s` (when > 0) may only shorten
    /// it. Default 60 (a scenario's plan takes 1 to 6 s, BENCHMARKS.md).
    pub max_solve_s: f64,
    /// Plan requests held at once (being solved, or queued behind it); one more is
    /// refused as busy. Plans are solved one at a time on the node's worker thread, so
    /// the ticks keep being answered meanwhile. Default 4.
    pub max_pending_plans: u32,
}

/// `[optimizer.hybrid]`: the hybrid planner (services/optimizer/README.md, "Hybrid").
///
/// A plan covers `horizon_s` in knots `knot_dt_s` apart and starts at a knot at least
/// `lead_s` after the state it is planned from (on the previous plan's time grid while
/// the arm follows it), from that plan's position, velocity and acceleration there, so a
/// new plan joins the old one without a jump. A re-plan is due when there is no plan,
/// when the plan covers less than `min_remaining_s` beyond now, when a sensed obstacle
/// is more than `deviation_threshold_m` from where the plan predicted it, when an
/// obstacle appears or goes, and every `replan_period_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HybridConfig {
    /// Length of a plan, s (from its first knot to its last). Default 3.
    pub horizon_s: f64,
    /// Time between the plan's knots, s. Default 0.1 (BENCHMARKS.md: 0.05 s doubles the
    /// re-plan's time for a tracking error between knots already under 0.1 mm).
    pub knot_dt_s: f64,
    /// SQP iterations of a re-plan warm-started from the previous plan. Default 3.
    pub iterations: u32,
    /// SQP iterations of a plan made without a previous one, or retried after a failed
    /// re-plan (cold, from the arm held where it is). Default 30.
    pub cold_iterations: u32,
    /// A plan starts at a knot at least this far after the state it is planned from, s
    /// of sim time: it covers the solve (and its delivery) in realtime, so that the plan
    /// arrives before it starts. Default 0.1.
    pub lead_s: f64,
    /// Re-plan at least this often, s of sim time (refreshing the plan with what the
    /// node has sensed since). Default 0.25.
    pub replan_period_s: f64,
    /// Re-plan when the plan covers less than this beyond now, s. Default 1.
    pub min_remaining_s: f64,
    /// Re-plan when a sensed obstacle is further than this from where the plan
    /// predicted it, m. Default 0.02.
    pub deviation_threshold_m: f64,
    /// An obstacle sensed moving up to this speed is predicted at that constant velocity
    /// over the whole plan, m/s. Default 0.3.
    pub slow_obstacle_m_s: f64,
    /// A faster one is predicted to move on at most this far from where it was last
    /// seen, m, and held there: a 0.8 m/s drop extrapolated over a 3 s plan would sweep
    /// the sphere through the arm and the floor, and where a fast obstacle stops is for
    /// the next snapshots to show (and the reactive layer to handle meanwhile). Default
    /// 0.05.
    pub fast_obstacle_travel_m: f64,
    /// Whether an obstacle that turns steadily (its heading turning at a constant rate
    /// over its last three sightings) is predicted along that arc instead of the
    /// tangent: over a 3 s plan a straight line put a sphere going round a 0.25 m circle
    /// at 0.15 m/s 0.37 m from where it would be, and the plans went round where it
    /// would never be (BENCHMARKS.md, session 24). Default true.
    pub predict_turns: bool,
    /// Minimum capsule-obstacle distance the plan keeps, m (the scenario runner sets
    /// the scenario's safety distance plus a margin). Keep it above the reactive layer's
    /// `reactive.qp.safety_distance_m`: a plan that comes closer than that is not
    /// followed. Default 0.06.
    pub safety_distance_m: f64,
    /// A re-plan starts from the previous plan when every joint of the measured arm is
    /// within this of it, rad; from the measured state, extrapolated over the lead, when
    /// not. Default 0.02.
    pub follow_plan_within_rad: f64,
    /// Weight of the plan's pull towards `robot.home`, per knot and joint, 1/rad^2 (the
    /// tracking term's is 1000 per m^2): the self-motion a detour took returns to the
    /// home posture over a second or so instead of staying, near joint limits, after
    /// it. 0: no pull. Default 0.03 (0.1 until session 20: it held the self-motion
    /// that tracking past a still obstacle needs).
    pub posture_weight: f64,
    /// The plans' jerk weight, per (rad/s^3)^2 and knot, while every obstacle sensed has
    /// been slower than `slow_obstacle_m_s` over the last `obstacle_speed_memory_s` (the
    /// remembered speed decays as `exp(-t / memory)`); 1e-3 otherwise. A smoother dodge
    /// round a slow obstacle (the jitter figure's class), while an obstacle seen fast,
    /// though parked since, keeps the agile plans that get the arm back on the task
    /// within 1 s after it leaves (BENCHMARKS.md, session 23). Default 5e-3.
    pub slow_world_jerk_weight: f64,
    /// How long an obstacle's speed is remembered, s (time constant). Default 10.
    pub obstacle_speed_memory_s: f64,
}

impl Default for HybridConfig {
    fn default() -> Self {
        Self {
            horizon_s: 3.0,
            knot_dt_s: 0.1,
            iterations: 3,
            cold_iterations: 30,
            lead_s: 0.1,
            replan_period_s: 0.25,
            min_remaining_s: 1.0,
            deviation_threshold_m: 0.02,
            slow_obstacle_m_s: 0.3,
            fast_obstacle_travel_m: 0.05,
            predict_turns: true,
            safety_distance_m: 0.06,
            follow_plan_within_rad: 0.02,
            posture_weight: 0.03,
            slow_world_jerk_weight: 5e-3,
            obstacle_speed_memory_s: 10.0,
        }
    }
}

impl HybridConfig {
    /// Checks the values; on error, the offending field (dotted, under `prefix`) and why.
    pub fn check(&self, prefix: &str) -> Result<(), (String, String)> {
        let field = |name: &str| format!("{prefix}.{name}");
        for (name, value) in [
            ("horizon_s", self.horizon_s),
            ("knot_dt_s", self.knot_dt_s),
            ("lead_s", self.lead_s),
            ("replan_period_s", self.replan_period_s),
            ("deviation_threshold_m", self.deviation_threshold_m),
            ("follow_plan_within_rad", self.follow_plan_within_rad),
        ] {
            crate::positive(value).map_err(|m| (field(name), m))?;
        }
        for (name, value) in [
            ("min_remaining_s", self.min_remaining_s),
            ("slow_obstacle_m_s", self.slow_obstacle_m_s),
            ("fast_obstacle_travel_m", self.fast_obstacle_travel_m),
            ("safety_distance_m", self.safety_distance_m),
            ("posture_weight", self.posture_weight),
            ("slow_world_jerk_weight", self.slow_world_jerk_weight),
            ("obstacle_speed_memory_s", self.obstacle_speed_memory_s),
        ] {
            crate::non_negative(value).map_err(|m| (field(name), m))?;
        }
        for (name, value) in [
            ("iterations", self.iterations),
            ("cold_iterations", self.cold_iterations),
        ] {
            if value == 0 {
                return Err((field(name), "must be >= 1".into()));
            }
        }
        let knots = self.horizon_s / self.knot_dt_s;
        if !(2.0 - 1e-9..=1000.0).contains(&knots) {
            return Err((
                field("knot_dt_s"),
                format!(
                    "{} s gives {knots:.1} steps over the {} s horizon: 2 to 1000 needed",
                    self.knot_dt_s, self.horizon_s
                ),
            ));
        }
        // A plan must still reach past the re-plan threshold when it starts (at most a
        // lead and a knot ahead), or every state would re-plan.
        if self.lead_s + self.knot_dt_s + self.min_remaining_s >= self.horizon_s {
            return Err((
                field("horizon_s"),
                format!(
                    "{} s must exceed lead_s + knot_dt_s + min_remaining_s ({} s)",
                    self.horizon_s,
                    self.lead_s + self.knot_dt_s + self.min_remaining_s
                ),
            ));
        }
        Ok(())
    }
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            source: "optimizer".into(),
            mpc_task: None,
            mpc_replan_ticks: 1,
            mpc_safety_distance_m: 0.05,
            mpc_slow_obstacle_m_s: 0.3,
            mpc_fast_obstacle_travel_m: 0.25,
            mpc_fast_obstacle_braking_m_s2: 4.0,
            mpc_fast_obstacle_margin_cap_m: 0.1,
            mpc_obstacle_speed_memory_s: 10.0,
            mpc_fast_obstacle_margin_growth_m_s: 0.25,
            hybrid_task: None,
            hybrid: HybridConfig::default(),
            max_plan_steps: 2000,
            max_plan_iterations: 1000,
            max_plan_obstacle_parts: 256,
            max_solve_s: 60.0,
            max_pending_plans: 4,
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
        for (name, value) in [
            ("mpc_slow_obstacle_m_s", self.mpc_slow_obstacle_m_s),
            (
                "mpc_fast_obstacle_travel_m",
                self.mpc_fast_obstacle_travel_m,
            ),
            (
                "mpc_fast_obstacle_braking_m_s2",
                self.mpc_fast_obstacle_braking_m_s2,
            ),
            (
                "mpc_fast_obstacle_margin_cap_m",
                self.mpc_fast_obstacle_margin_cap_m,
            ),
            (
                "mpc_obstacle_speed_memory_s",
                self.mpc_obstacle_speed_memory_s,
            ),
            (
                "mpc_fast_obstacle_margin_growth_m_s",
                self.mpc_fast_obstacle_margin_growth_m_s,
            ),
        ] {
            crate::non_negative(value).map_err(|m| (format!("optimizer.{name}"), m))?;
        }
        if let Some(task) = &self.mpc_task {
            task.check("optimizer.mpc_task")?;
        }
        if let Some(task) = &self.hybrid_task {
            if self.mpc_task.is_some() {
                return Err((
                    "optimizer.hybrid_task".into(),
                    "cannot be set together with optimizer.mpc_task (the node tracks one task, by MPC or as the hybrid's planner)".into(),
                ));
            }
            task.check("optimizer.hybrid_task")?;
        }
        self.hybrid.check("optimizer.hybrid")?;
        for (name, value) in [
            ("optimizer.max_plan_steps", self.max_plan_steps),
            ("optimizer.max_plan_iterations", self.max_plan_iterations),
            (
                "optimizer.max_plan_obstacle_parts",
                self.max_plan_obstacle_parts,
            ),
            ("optimizer.max_pending_plans", self.max_pending_plans),
        ] {
            if value == 0 {
                return Err((name.into(), "must be >= 1".into()));
            }
        }
        crate::positive(self.max_solve_s).map_err(|m| ("optimizer.max_solve_s".into(), m))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hold() -> Task {
        Task::Hold { p: [0.4, 0.0, 0.5] }
    }

    #[test]
    fn the_defaults_pass_and_a_hybrid_task_alone_is_fine() {
        let mut c = OptimizerConfig::default();
        assert_eq!(c.check(), Ok(()));
        c.hybrid_task = Some(hold());
        assert_eq!(c.check(), Ok(()));
    }

    #[test]
    fn a_hybrid_task_beside_an_mpc_task_is_refused_naming_the_field() {
        let c = OptimizerConfig {
            mpc_task: Some(hold()),
            hybrid_task: Some(hold()),
            ..OptimizerConfig::default()
        };
        let (field, message) = c.check().expect_err("exclusive");
        assert_eq!(field, "optimizer.hybrid_task");
        assert!(message.contains("mpc_task"), "{message}");
    }

    #[test]
    fn bad_plan_caps_name_the_field() {
        let mut c = OptimizerConfig {
            max_plan_steps: 0,
            ..OptimizerConfig::default()
        };
        assert_eq!(
            c.check().map_err(|(f, _)| f),
            Err("optimizer.max_plan_steps".to_owned())
        );
        c.max_plan_steps = 10;
        c.max_solve_s = f64::NAN;
        assert_eq!(
            c.check().map_err(|(f, _)| f),
            Err("optimizer.max_solve_s".to_owned())
        );
    }

    /// A change to the hybrid settings.
    type Change = fn(&mut HybridConfig);

    #[test]
    fn bad_hybrid_values_name_the_field() {
        let cases: [(Change, &str); 7] = [
            (|h| h.knot_dt_s = 0.0, "optimizer.hybrid.knot_dt_s"),
            (|h| h.knot_dt_s = 2.0, "optimizer.hybrid.knot_dt_s"),
            (|h| h.lead_s = f64::NAN, "optimizer.hybrid.lead_s"),
            (|h| h.iterations = 0, "optimizer.hybrid.iterations"),
            (
                |h| h.safety_distance_m = -0.1,
                "optimizer.hybrid.safety_distance_m",
            ),
            (|h| h.min_remaining_s = 2.9, "optimizer.hybrid.horizon_s"),
            (
                |h| h.replan_period_s = 0.0,
                "optimizer.hybrid.replan_period_s",
            ),
        ];
        for (change, expected) in cases {
            let mut c = OptimizerConfig::default();
            change(&mut c.hybrid);
            assert_eq!(c.check().map_err(|(f, _)| f), Err(expected.to_owned()));
        }
    }
}
