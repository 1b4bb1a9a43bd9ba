//! The hybrid planner's core: a task planned over seconds with the obstacles as sensed
//! and predicted, re-planned when the world departs from the plan, published as timed
//! joint trajectories; without Zenoh and without a clock of its own.
//!
//! Time is the sim's: the tick and sim time of each `JointState`. The core answers every
//! state with a [`NodeStatus`] (the lockstep sim waits for it when the planner is a
//! lockstep participant) and, when it has made a new plan, a [`PlannedTrajectory`] to
//! publish first; it never commands the arm (the reactive node tracks the plan).
//!
//! - **Obstacles.** Every [`OBSTACLE_REFRESH_S`] of sim time the core asks for the sim's
//!   world ([`HybridAnswer::NeedSnapshot`]; the node queries `Snapshot` and hands it to
//!   [`HybridCore::snapshot`]) and feeds its obstacles to [`SensedObstacles`]: velocity
//!   by finite difference, predicted at constant velocity.
//! - **When to re-plan** ([`Trigger`]): no plan (none yet, or the last has ended); an
//!   obstacle appeared or went (the sensed ids differ from the plan's); an obstacle is
//!   further than `deviation_threshold_m` from where the plan predicted it; the plan
//!   covers less than `min_remaining_s` beyond now; `replan_period_s` since the last
//!   re-plan. A failed re-plan is retried [`OBSTACLE_REFRESH_S`] later, cold (the
//!   start held as the first guess, `cold_iterations` and `cold_trust_radius_rad`): a
//!   retry warm-started from the plan before the failure, ever staler while the arm is
//!   not following it, failed again and again (59 re-plans in a row, 2.9 s without a
//!   plan, on the shipped dropping sphere, their subproblems primal infeasible: a joint
//!   swung off the plan cannot be stopped within the warm start's trust region;
//!   BENCHMARKS.md, session 25). Nothing is planned before the first snapshot has
//!   answered.
//! - **How** ([`crate::hybrid_plan`]): from the state the arm will be in when the new
//!   plan starts, at least `lead_s` ahead, on the previous plan's grid while the arm
//!   follows it: the new plan joins the old one without a jump in position or velocity.
//! - **Lockstep or realtime.** `synchronous` (lockstep): a due re-plan is solved inside
//!   the call, before the tick's status (deterministic). Otherwise the call hands out a
//!   [`PlanJob`] (one at a time) for the node to run on a worker thread, and the status
//!   goes out at once; the result comes back through [`HybridCore::planned`], which
//!   drops a result made before a sim reset. A result that finished after its plan was
//!   to start cannot be joined: it is dropped and re-planned at once while a previous
//!   plan stands (taken when there is none: a late plan beats none), and the lead of
//!   the next re-plans doubles (up to what the horizon allows), easing back by a tenth
//!   per result in time (never below `lead_s`). In lockstep no result is late.
//! - **Statuses.** `Nominal` while a plan stands; `Fallback` with the reason while
//!   there is none (no snapshot yet, planning, the last re-plan failed) and while the
//!   last re-plan failed and the previous plan stands; `Degraded` while the plan is not
//!   feasible (it ends a little inside the safety distance: published all the same, the
//!   reactive layer keeps the clearance), as the MPC's tracking reports it; `Degraded`
//!   too while the last `Snapshot` went unanswered (the plan and its re-plans see the
//!   obstacles of the last answer, predicted), until one answers. `replans` counts every
//!   re-plan solved since the node started,
//!   `solver_iterations` the iterations of those finished since the last status,
//!   `min_distance_m` the plan's clearance (`None` without obstacles).
//! - **Repeats and resets.** A repeated tick gets the same status again; a tick that
//!   goes backwards (a sim reset) or the sim's loss drops the plan, the obstacles and
//!   any job running.
//!
//! `compute_us` and `late_ticks` of the statuses are left 0: the node fills them.

use zenarm_config::scenario::Task;
use zenarm_messages::{
    JointState, NodeCondition, NodeStatus, PlannedTrajectory, SolveStatus, WorldSnapshot,
};
use zenarm_model::Robot;

use crate::hybrid_plan::{HybridSettings, Measured, Plan, PlanJob, PlanResult, Sensing};
use crate::sensed::{MarginRule, SensedObstacles};

/// The sim's obstacles are asked for this often, s of sim time (as the MPC's).
pub const OBSTACLE_REFRESH_S: f64 = crate::tracking::OBSTACLE_REFRESH_S;

/// Why a re-plan was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Trigger {
    /// There was no plan (none yet, or the last had ended).
    NoPlan,
    /// An obstacle appeared or went.
    ObstaclesChanged,
    /// An obstacle departed from the plan's prediction by more than the threshold.
    ObstacleDeviated,
    /// The plan's remaining horizon ran short.
    HorizonShort,
    /// The re-plan period passed.
    Period,
    /// The last re-plan failed (or came too late): tried again.
    Retry,
}

/// What to publish for one input, in this order: the plan, then the status; and the
/// job to start.
#[derive(Debug, Default)]
pub struct HybridOutput {
    /// A new plan, for `optimizer/trajectory`.
    pub trajectory: Option<PlannedTrajectory>,
    /// The status of the state handled, for `status/<source>` (`compute_us` and
    /// `late_ticks` 0: the node fills them).
    pub status: Option<NodeStatus>,
    /// A re-plan for the node to run in the background (realtime only); its result goes
    /// to [`HybridCore::planned`].
    pub job: Option<Box<PlanJob>>,
}

/// What a state asks of the node.
#[derive(Debug)]
#[allow(
    clippy::large_enum_variant,
    reason = "returned once a tick and consumed at once, never stored: boxing would only add an allocation a tick"
)]
pub enum HybridAnswer {
    /// Publish this.
    Publish(HybridOutput),
    /// Query the sim's world and hand it to [`HybridCore::snapshot`], which returns this
    /// state's output.
    NeedSnapshot,
}

/// The last snapshot's obstacle positions and its time.
#[derive(Debug, Clone, Default)]
struct Sighting {
    time_s: f64,
    positions: Vec<(String, [f64; 3])>,
}

/// The hybrid planner's state between inputs.
#[derive(Debug)]
pub struct HybridCore {
    robot: Robot,
    task: Task,
    settings: HybridSettings,
    synchronous: bool,
    sensed: SensedObstacles,
    /// The last snapshot that answered since the last reset.
    sighting: Option<Sighting>,
    /// Why the obstacles are old (the last snapshot went unanswered), until one answers.
    stale: Option<String>,
    /// Sim time of the last snapshot asked for, s.
    last_snapshot_s: Option<f64>,
    plan: Option<Plan>,
    /// Bumped on every reset: a job made before belongs to another run.
    epoch: u64,
    /// Plans published so far.
    sequence: u64,
    /// Re-plans solved so far.
    replans: u64,
    /// Iterations of the re-plans finished since the last status.
    iterations: u32,
    /// A job handed out and not yet back.
    in_flight: bool,
    /// Sim time of the last re-plan started, s.
    last_replan_s: Option<f64>,
    /// Why the last re-plan gave no plan, and when to try again.
    failure: Option<(String, f64)>,
    /// Why the last plan was dropped (it ended), while there is none.
    ended: Option<String>,
    last_trigger: Option<Trigger>,
    /// Sim time of the newest state, s.
    now_s: f64,
    /// The lead of the next re-plan, s (`settings.lead_s`, more after late results).
    lead_s: f64,
    /// The state waiting for its snapshot.
    waiting: Option<JointState>,
    /// The last tick answered and its status (re-sent for a repeated tick).
    answered: Option<(u64, NodeStatus)>,
}

impl HybridCore {
    /// Plans `task` for `robot` with `settings`; `synchronous`: re-plan inside the call
    /// (lockstep), else hand out jobs (realtime).
    pub fn new(robot: Robot, task: Task, settings: HybridSettings, synchronous: bool) -> Self {
        Self {
            robot,
            task,
            synchronous,
            // Speeds remembered (for the plans' weights), no margins.
            sensed: {
                let sensed = SensedObstacles::with_margins(MarginRule {
                    slow_m_s: settings.slow_obstacle_m_s,
                    braking_m_s2: 0.0,
                    cap_m: 0.0,
                    memory_s: settings.obstacle_speed_memory_s,
                    growth_m_s: 0.0,
                });
                if settings.predict_turns {
                    sensed.with_turns()
                } else {
                    sensed
                }
            },
            sighting: None,
            stale: None,
            last_snapshot_s: None,
            plan: None,
            epoch: 0,
            sequence: 0,
            replans: 0,
            iterations: 0,
            in_flight: false,
            last_replan_s: None,
            failure: None,
            ended: None,
            last_trigger: None,
            now_s: f64::NEG_INFINITY,
            lead_s: settings.lead_s,
            waiting: None,
            answered: None,
            settings,
        }
    }

    /// The robot it plans for.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The settings.
    pub fn settings(&self) -> &HybridSettings {
        &self.settings
    }

    /// Whether re-plans are solved inside the call (lockstep).
    pub fn is_synchronous(&self) -> bool {
        self.synchronous
    }

    /// The current plan.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// The obstacles as sensed.
    pub fn sensed(&self) -> &SensedObstacles {
        &self.sensed
    }

    /// Re-plans solved since the core was made.
    pub fn replans(&self) -> u64 {
        self.replans
    }

    /// Why the last re-plan was started.
    pub fn last_trigger(&self) -> Option<Trigger> {
        self.last_trigger
    }

    /// The lead the next re-plan takes, s.
    pub fn lead_s(&self) -> f64 {
        self.lead_s
    }

    /// Whether a job handed out has not come back.
    pub fn is_planning(&self) -> bool {
        self.in_flight
    }

    /// Whether a state waits for [`HybridCore::snapshot`].
    pub fn awaits_snapshot(&self) -> bool {
        self.waiting.is_some()
    }

    /// Drops the state waiting for its snapshot (it gets no status).
    pub fn abandon_snapshot(&mut self) {
        self.waiting = None;
    }

    /// The output for `state`, or a request for the sim's world first. A state handed
    /// in while another waits for its snapshot replaces it.
    pub fn state(&mut self, state: &JointState) -> HybridAnswer {
        self.waiting = None;
        let n = self.robot.dof();
        if self.robot.check_q(&state.q).is_err() || state.qd.len() != n {
            let mut status = self.status(state.tick);
            status.condition = NodeCondition::Fallback {
                detail: format!(
                    "a JointState of {} positions and {} velocities does not fit this {n}-joint robot",
                    state.q.len(),
                    state.qd.len()
                ),
            };
            return HybridAnswer::Publish(HybridOutput {
                status: Some(status),
                ..HybridOutput::default()
            });
        }
        match &self.answered {
            // A repeat (a waiting lockstep sim re-sends its tick): the same status.
            Some((tick, status)) if *tick == state.tick => {
                return HybridAnswer::Publish(HybridOutput {
                    status: Some(status.clone()),
                    ..HybridOutput::default()
                });
            }
            // Time went backwards (the sim was reset): the plan belongs to another run.
            Some((tick, _)) if state.tick < *tick => {
                tracing::info!(from = tick, to = state.tick, "tick went back: plan dropped");
                self.forget();
            }
            _ => {}
        }
        self.now_s = state.sim_time_s;
        let refresh = self.sighting.is_none()
            || self
                .last_snapshot_s
                .is_none_or(|t| state.sim_time_s >= t + OBSTACLE_REFRESH_S - 1e-9);
        if refresh {
            self.last_snapshot_s = Some(state.sim_time_s);
            self.waiting = Some(state.clone());
            return HybridAnswer::NeedSnapshot;
        }
        HybridAnswer::Publish(self.finish(state))
    }

    /// Finishes the output of the state that asked for a snapshot, with the sim's world
    /// (`None`: the sim did not answer; the obstacles sensed before stand); `None` if no
    /// state waits.
    pub fn snapshot(&mut self, world: Option<&WorldSnapshot>) -> Option<HybridOutput> {
        let state = self.waiting.take()?;
        match (world, &self.sighting) {
            (None, Some(sighting)) => {
                let detail = format!(
                    "the sim did not answer the Snapshot query at {:.3} s: planning with the \
                     obstacles seen at {:.3} s, predicted",
                    state.sim_time_s, sighting.time_s
                );
                tracing::warn!(%detail, "hybrid obstacles stale");
                self.stale = Some(detail);
            }
            (Some(_), _) => self.stale = None,
            (None, None) => {}
        }
        if let Some(world) = world {
            let change = self.sensed.observe(world.sim_time_s, &world.obstacles);
            if change.membership_changed() {
                tracing::debug!(appeared = ?change.appeared, gone = ?change.gone, "obstacles changed");
            }
            self.sighting = Some(Sighting {
                time_s: world.sim_time_s,
                positions: world
                    .obstacles
                    .iter()
                    .map(|o| (o.id.clone(), o.pose.position))
                    .collect(),
            });
        }
        Some(self.finish(&state))
    }

    /// A job's result (realtime): the plan to publish, if it is taken. A result from
    /// before a reset is dropped; one whose plan starts before the newest state's time
    /// (it finished too late to be joined) is dropped and re-planned at once.
    pub fn planned(&mut self, result: PlanResult) -> Option<PlannedTrajectory> {
        if result.epoch != self.epoch {
            return None;
        }
        self.in_flight = false;
        self.take(result)
    }

    /// Forgets the plan, the obstacles and any job running (the sim went away).
    pub fn reset(&mut self) {
        self.forget();
        self.answered = None;
        self.waiting = None;
    }

    fn forget(&mut self) {
        self.epoch = self.epoch.wrapping_add(1);
        self.plan = None;
        self.sensed.reset();
        self.sighting = None;
        self.stale = None;
        self.last_snapshot_s = None;
        self.in_flight = false;
        self.last_replan_s = None;
        self.failure = None;
        self.ended = None;
        self.now_s = f64::NEG_INFINITY;
        self.lead_s = self.settings.lead_s;
    }

    /// Re-plans when one is due (inside the call, or as a job), then the state's status.
    fn finish(&mut self, state: &JointState) -> HybridOutput {
        let mut out = HybridOutput::default();
        let now = state.sim_time_s;
        if let Some(plan) = &self.plan
            && now >= plan.end_s()
        {
            self.ended = Some(format!("the last plan ended at {:.3} s", plan.end_s()));
            self.plan = None;
        }
        if let Some(trigger) = self.due(now) {
            self.last_trigger = Some(trigger);
            self.last_replan_s = Some(now);
            let settings = HybridSettings {
                lead_s: self.lead_s,
                ..self.settings.clone()
            };
            let job = PlanJob::new(
                &self.robot,
                &settings,
                &self.task,
                Sensing {
                    obstacles: &self.sensed,
                    seen_s: self.sighting.as_ref().map_or(now, |s| s.time_s),
                },
                Measured {
                    now_s: now,
                    q: &state.q,
                    qd: &state.qd,
                },
                self.plan.as_ref(),
                trigger != Trigger::Retry,
                self.epoch,
                state.tick,
            );
            tracing::debug!(
                ?trigger,
                tick = state.tick,
                start = job.start.time_s,
                "re-plan"
            );
            if self.synchronous {
                let result = job.run(&self.robot);
                out.trajectory = self.take(result);
            } else {
                self.in_flight = true;
                out.job = Some(Box::new(job));
            }
        }
        let status = self.status(state.tick);
        self.answered = Some((state.tick, status.clone()));
        out.status = Some(status);
        out
    }

    /// Whether a re-plan is due at `now`, and why.
    fn due(&self, now: f64) -> Option<Trigger> {
        let s = &self.settings;
        // Nothing to plan around before the sim has shown its world; one job at a time.
        let sighting = self.sighting.as_ref()?;
        if self.in_flight {
            return None;
        }
        if let Some((_, retry_at)) = &self.failure {
            return (now >= *retry_at - 1e-9).then_some(Trigger::Retry);
        }
        let Some(plan) = &self.plan else {
            return Some(Trigger::NoPlan);
        };
        let mut sensed_ids = sighting
            .positions
            .iter()
            .map(|(id, _)| id.as_str())
            .collect::<Vec<_>>();
        sensed_ids.sort_unstable();
        sensed_ids.dedup();
        if !sensed_ids.iter().copied().eq(plan.obstacle_ids()) {
            return Some(Trigger::ObstaclesChanged);
        }
        let deviated = sighting.positions.iter().any(|(id, p)| {
            plan.predicted_position(id, sighting.time_s)
                .is_some_and(|q| {
                    let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                        .sqrt();
                    d > s.deviation_threshold_m
                })
        });
        if deviated {
            return Some(Trigger::ObstacleDeviated);
        }
        if plan.end_s() - now < s.min_remaining_s {
            return Some(Trigger::HorizonShort);
        }
        if self
            .last_replan_s
            .is_none_or(|t| now >= t + s.replan_period_s - 1e-9)
        {
            return Some(Trigger::Period);
        }
        None
    }

    /// Takes a re-plan's result: the plan to publish, if there is one to follow.
    fn take(&mut self, result: PlanResult) -> Option<PlannedTrajectory> {
        self.replans += 1;
        self.iterations = self.iterations.saturating_add(result.stats.iterations);
        let Some(mut plan) = result.plan else {
            let detail = if result.stats.detail.is_empty() {
                "the SQP failed".to_owned()
            } else {
                result.stats.detail.clone()
            };
            tracing::warn!(%detail, "hybrid re-plan failed");
            self.failure = Some((detail, self.now_s + OBSTACLE_REFRESH_S));
            return None;
        };
        let s = &self.settings;
        if plan.start_s() < self.now_s - 1e-9 {
            // Give the next re-plans more time, as far as the horizon allows (a plan must
            // still reach past the re-plan threshold when it starts).
            let most = (s.horizon_s() - s.min_remaining_s - 2.0 * s.dt_s).max(s.lead_s);
            self.lead_s = (self.lead_s * 2.0).min(most);
            let detail = format!(
                "the last re-plan finished after its plan was to start ({:.3} s, now {:.3} s; lead now {:.3} s)",
                plan.start_s(),
                self.now_s,
                self.lead_s
            );
            tracing::warn!(%detail, "hybrid re-plan too late");
            if self.plan.is_some() {
                self.failure = Some((detail, self.now_s));
                return None;
            }
        } else {
            self.lead_s = (self.lead_s * 0.9).max(s.lead_s);
        }
        self.failure = None;
        self.ended = None;
        self.sequence += 1;
        plan.set_sequence(self.sequence);
        let trajectory = plan.trajectory().clone();
        self.plan = Some(plan);
        Some(trajectory)
    }

    /// The status of `tick` as things stand.
    fn status(&mut self, tick: u64) -> NodeStatus {
        let mut status = NodeStatus::nominal(tick);
        status.replans = self.replans;
        status.solver_iterations = std::mem::take(&mut self.iterations);
        let failure = self.failure.as_ref().map(|(d, _)| d.as_str());
        let condition = match &self.plan {
            None => {
                let why = if let Some(f) = failure {
                    format!("the last re-plan failed ({f})")
                } else if self.sighting.is_none() {
                    "no obstacle snapshot from the sim yet".to_owned()
                } else if self.in_flight {
                    "planning".to_owned()
                } else if let Some(ended) = &self.ended {
                    ended.clone()
                } else {
                    "not planned".to_owned()
                };
                NodeCondition::Fallback {
                    detail: format!("no plan: {why}"),
                }
            }
            Some(plan) => {
                if plan.obstacle_ids().next().is_some() {
                    status.min_distance_m = Some(plan.trajectory().min_clearance_m);
                }
                if let Some(f) = failure {
                    NodeCondition::Fallback {
                        detail: format!("the previous plan stands: the last re-plan failed ({f})"),
                    }
                } else if plan.trajectory().status == SolveStatus::Infeasible {
                    NodeCondition::Degraded {
                        detail: format!("the plan is not feasible ({})", plan.stats().detail),
                    }
                } else if let Some(stale) = &self.stale {
                    NodeCondition::Degraded {
                        detail: stale.clone(),
                    }
                } else {
                    NodeCondition::Nominal
                }
            }
        };
        status.condition = condition;
        status
    }
}
