//! The hybrid's plans as the reactive core holds them: which plan is current, which wait
//! for their start, and whether the current one may be followed at a given sim time.
//! Pure: plans and the planner's liveliness go in, a [`PlanSample`] or the reason there
//! is none comes out.
//!
//! The rules:
//!
//! - **Order.** Plans are kept by `sequence`. A plan whose sequence is not above every
//!   plan held is dropped (a repeat, or one overtaken), except sequence 1: a planner
//!   that started over, whose plans replace every one held. A plan whose solve `Failed`,
//!   or whose joints do not fit the robot, is dropped too.
//! - **Hand-over.** A newer plan replaces the older ones from its `start_time_s` on;
//!   until then the current plan is followed.
//! - **Validity** at the end of the tick being answered, `t`: the planner's liveliness
//!   token is present (at first it is not: until it is seen, no plan is followed), a plan
//!   has started by `t`, it still covers `t` (its last knot is not before `t`), and it is
//!   no older than `max_plan_age_s` (`t` less the sim time of its `planned_at_tick`),
//!   and it was planned after the last escape: a tick whose QP relaxed its dampers (an
//!   obstacle the plans did not foresee, closing faster than the dampers allow, or the
//!   arm inside the safety distance) moved the arm off every plan made at or before it,
//!   which assumed an arm that followed them, and its clearance (`min_clearance_m`, the
//!   obstacles as the planner predicted them) is not below the QP's own hard clearance
//!   (`qp.safety_distance_m`): a plan the dampers would not let the arm follow sets the
//!   joint tracking against them (an infeasible plan that stays 29 to 54 mm inside the
//!   planner's safety distance, between two static spheres, shook the arm at 2 Hz, 30.6
//!   mrad; BENCHMARKS.md, session 20), where tracking the task alone keeps to the
//!   dampers. A plan the planner left a little inside its own safety distance (10 mm
//!   above the QP's in a scenario run) is still followed. Otherwise there is no valid
//!   plan, and the reason says which rule failed.
//! - The planner's loss (its token gone) and the sim's reset forget every plan and the
//!   escape (the core sees a reset after a state timeout too: `core.rs`).

use zenarm_config::reactive::HybridConfig;
use zenarm_messages::{PlannedTrajectory, SolveStatus};

use crate::PlanSample;

/// Tolerance on times compared with a plan's start, s (far below a tick).
const TIME_EPS_S: f64 = 1e-9;

/// The plans held, and the planner's liveliness; see the module docs.
#[derive(Debug, Clone)]
pub(crate) struct Plans {
    planner: String,
    max_age_s: f64,
    dt: f64,
    dof: usize,
    alive: bool,
    /// By ascending sequence; the first is the current plan once it has started.
    plans: Vec<PlannedTrajectory>,
    /// The last tick the arm escaped an obstacle on (a relaxed tick): plans planned at
    /// or before it are not followed.
    escaped_at: Option<u64>,
    /// The QP's hard clearance, m: plans that come closer to an obstacle are not
    /// followed.
    clearance_m: f64,
}

impl Plans {
    /// No plan yet, the planner not seen alive; `dt` converts a plan's
    /// `planned_at_tick` into sim time, `dof` is the robot's joint count, `clearance_m`
    /// the QP's hard clearance (`qp.safety_distance_m`).
    pub(crate) fn new(config: &HybridConfig, dt: f64, dof: usize, clearance_m: f64) -> Self {
        Self {
            planner: config.planner.clone(),
            max_age_s: config.max_plan_age_s,
            dt,
            dof,
            alive: false,
            plans: Vec::new(),
            escaped_at: None,
            clearance_m,
        }
    }

    /// Takes a plan from the planner (see the rules for the ones dropped).
    pub(crate) fn offer(&mut self, plan: PlannedTrajectory) {
        if plan.status == SolveStatus::Failed {
            tracing::warn!(sequence = plan.sequence, "dropping a failed plan");
            return;
        }
        if plan.positions.first().is_none_or(|q| q.len() != self.dof) {
            tracing::warn!(
                sequence = plan.sequence,
                dof = self.dof,
                "dropping a plan whose joints do not fit the robot"
            );
            return;
        }
        let newest = self.plans.last().map(|p| p.sequence);
        if plan.sequence == 1 && newest.is_some() {
            tracing::info!("the planner started over (plan 1): dropping its older plans");
            self.plans.clear();
        } else if newest.is_some_and(|s| plan.sequence <= s) {
            tracing::debug!(
                sequence = plan.sequence,
                "dropping a plan already overtaken"
            );
            return;
        }
        self.plans.push(plan);
    }

    /// The planner's liveliness token appeared (`true`) or went away (`false`: every plan
    /// is forgotten).
    pub(crate) fn set_alive(&mut self, alive: bool) {
        self.alive = alive;
        if !alive {
            self.plans.clear();
        }
    }

    /// Forgets every plan (the sim was reset or lost: the plans' times are another run's).
    pub(crate) fn clear(&mut self) {
        self.plans.clear();
        self.escaped_at = None;
    }

    /// Tick `tick` escaped an obstacle (the QP relaxed its dampers): the arm left the
    /// plans made before it.
    pub(crate) fn escaped(&mut self, tick: u64) {
        self.escaped_at = Some(tick);
    }

    /// The current plan's sequence and sample at sim time `t` (the end of the tick being
    /// answered), after handing over to the newest plan that has started; or why there is
    /// no valid plan.
    pub(crate) fn sample(&mut self, t: f64) -> Result<(u64, PlanSample), String> {
        if !self.alive {
            return Err(format!("the planner {:?} is not alive", self.planner));
        }
        if let Some(newest_started) = self
            .plans
            .iter()
            .rposition(|p| p.start_time_s <= t + TIME_EPS_S)
        {
            self.plans.drain(..newest_started);
        }
        let Some(plan) = self.plans.first() else {
            return Err("no plan yet".into());
        };
        if plan.start_time_s > t + TIME_EPS_S {
            return Err(format!(
                "plan {} starts at {:.3} s, after {t:.3} s",
                plan.sequence, plan.start_time_s
            ));
        }
        let age = t - plan.planned_at_tick as f64 * self.dt;
        if age > self.max_age_s {
            return Err(format!(
                "plan {} is stale: planned {age:.3} s before {t:.3} s (at most {} s)",
                plan.sequence, self.max_age_s
            ));
        }
        if let Some(tick) = self.escaped_at.filter(|&tick| plan.planned_at_tick <= tick) {
            return Err(format!(
                "plan {} was planned at tick {}, at or before an escape moved the arm off it at tick {tick}",
                plan.sequence, plan.planned_at_tick
            ));
        }
        if plan.min_clearance_m < self.clearance_m {
            return Err(format!(
                "plan {} comes within {:.4} m of an obstacle, inside the dampers' {:.4} m",
                plan.sequence, plan.min_clearance_m, self.clearance_m
            ));
        }
        match plan.sample(t) {
            Some((q, qd)) => Ok((plan.sequence, PlanSample { q, qd })),
            None => Err(format!(
                "plan {} ended at {:.3} s, before {t:.3} s",
                plan.sequence,
                plan.end_time_s()
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    fn plan(sequence: u64, planned_at_tick: u64, start_time_s: f64) -> PlannedTrajectory {
        PlannedTrajectory {
            sequence,
            planned_at_tick,
            start_time_s,
            dt_s: 0.1,
            positions: vec![vec![0.0]; 31],
            velocities: vec![vec![0.0]; 31],
            status: SolveStatus::Converged,
            min_clearance_m: 1.0,
        }
    }

    fn plans() -> Plans {
        let mut plans = Plans::new(&HybridConfig::default(), DT, 1, 0.05);
        plans.set_alive(true);
        plans
    }

    #[test]
    fn a_plan_made_at_the_escape_is_not_followed_one_made_a_tick_later_is() {
        let mut p = plans();
        p.offer(plan(1, 50, 0.55));
        p.escaped(50);
        let why = p.sample(0.6).expect_err("planned at the escape's tick");
        assert!(
            why.contains(
                "planned at tick 50, at or before an escape moved the arm off it at tick 50"
            ),
            "{why}"
        );
        p.offer(plan(2, 51, 0.6));
        assert_eq!(p.sample(0.6).map(|(sequence, _)| sequence), Ok(2));
    }

    /// A plan that comes closer to an obstacle than the QP's hard clearance (0.05 m
    /// here) is not followed, feasible or not; one a little inside the planner's own
    /// safety distance but outside the QP's is.
    #[test]
    fn a_plan_inside_the_dampers_clearance_is_not_followed() {
        let mut p = plans();
        let mut inside = plan(1, 50, 0.55);
        inside.status = SolveStatus::Infeasible;
        inside.min_clearance_m = 0.0499;
        p.offer(inside);
        let why = p.sample(0.6).expect_err("inside the dampers");
        assert!(
            why.contains(
                "plan 1 comes within 0.0499 m of an obstacle, inside the dampers' 0.0500 m"
            ),
            "{why}"
        );
        let mut near = plan(2, 51, 0.6);
        near.status = SolveStatus::Infeasible;
        near.min_clearance_m = 0.0501;
        p.offer(near);
        assert_eq!(p.sample(0.6).map(|(sequence, _)| sequence), Ok(2));
    }
}
