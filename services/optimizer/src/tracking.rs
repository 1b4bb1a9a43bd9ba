//! The tracking core: a task followed by receding-horizon MPC ([`crate::mpc`]), one
//! answer per sim tick, without Zenoh and without a clock of its own.
//!
//! Time is the sim's: the tick and sim time of each `JointState`. Every
//! `optimizer.mpc_replan_ticks` ticks (or whenever the current plan does not cover now)
//! the core re-plans from the state (position and velocity) with the obstacles as the
//! sim reports them, and it answers every tick with the current plan at the next tick's
//! time. The obstacles are refreshed every [`OBSTACLE_REFRESH_S`] of sim time, and at
//! every re-plan while the plan comes within [`NEAR_REFRESH_CLEARANCE_M`] of one: the core
//! then answers [`TrackingAnswer::NeedSnapshot`], the node performs the `Snapshot` query
//! and hands the world (or `None`, the sim did not answer: the last obstacles it gave are
//! kept) to [`TrackingCore::snapshot`], which finishes that tick's answer. The re-plan
//! after a run's first state asks again (that state's world may not hold the run's
//! obstacles yet).
//!
//! The core knows the obstacles only from those snapshots ([`SensedObstacles`]): each
//! one's velocity is estimated from its last two snapshots and every re-plan sees the
//! obstacles moving at that constant velocity over its horizon
//! ([`Mpc::solve_predicted`], the path keyed to the plan's own start time and step), one
//! faster than `MpcSettings::slow_obstacle_m_s` only until it has travelled
//! `MpcSettings::fast_obstacle_travel_m`, held there after
//! ([`SensedObstacles::path_bounded`]): a fast drop extrapolated over the whole horizon
//! sweeps through the arm and leaves no plan clear of it. No scenario file, no oracle: a
//! sweeping obstacle is predicted, not held where it was. An obstacle seen moving faster
//! than `slow_obstacle_m_s` is kept further away than the safety distance, by the ground
//! an arm giving way at `MpcSettings::fast_obstacle_braking_m_s2` loses before it moves
//! as fast ([`MarginRule`], the speed remembered over a few seconds, the margin growing at
//! most `MpcSettings::fast_obstacle_margin_growth_m_s`): a fast obstacle that stopped near
//! the arm may start again, and the prediction holds it still (BENCHMARKS.md, session 23:
//! the near-base sphere that reverses into the hand).
//! Every status carries the re-plans made since the core was built (`replans`).
//!
//! - A repeated tick (a waiting lockstep sim re-sends it) gets the same answer again, no
//!   re-plan; a tick that goes backwards (a sim reset) drops the plan.
//! - Until the first plan exists it holds the measured position, and while the last
//!   re-plan failed (numerically) it follows the previous plan: both reported as
//!   `Fallback`, with the reason.
//! - A re-plan that ends infeasible is followed, and that is the MPC working, not a
//!   braking fallback: one SQP iteration may leave a capsule a little inside the safety
//!   distance somewhere over the horizon, an arm that starts inside it or an obstacle
//!   that closes in fast leaves it there for the first re-plans while they move the arm
//!   out, and the next re-plans refine it. It is reported `Degraded` (commanding, but not
//!   with the whole problem: as the reactive QP with relaxed dampers), with the reason,
//!   until a re-plan is feasible again; the status's `min_distance_m` is that plan's
//!   clearance, below the safety distance then.
//! - A state that does not fit the robot is not answered (`Fallback` status).
//! - A `Snapshot` the sim did not answer (after one that did) leaves the MPC planning
//!   with the obstacles of the last answer, predicted from there: reported `Degraded`,
//!   with when they were seen, until a snapshot answers again (it used to say `Nominal`
//!   while the obstacles aged).
//!
//! `compute_us` in the statuses is left 0: the node measures the call and fills it.

use zenarm_config::scenario::Task;
use zenarm_messages::{
    JointState, JointTarget, NodeCondition, NodeStatus, SolveStatus, WorldSnapshot,
};

use crate::drive::DriveModel;
use crate::mpc::Mpc;
use crate::sensed::{Change, MarginRule, SensedObstacles};

/// The MPC's obstacles are refreshed from the sim this often (sim time, s): 20 Hz, while
/// it re-plans every `optimizer.mpc_replan_ticks` with the last ones. A `Snapshot` every
/// tick cost about as much as the re-plan itself (BENCHMARKS.md, the optimizer node).
pub const OBSTACLE_REFRESH_S: f64 = 0.05;

/// While the last plan comes within this of an obstacle over its horizon (its
/// `min_clearance_m`), m, the obstacles are asked for at every re-plan instead of every
/// [`OBSTACLE_REFRESH_S`]: a near obstacle that starts moving fast (1 m/s onto the hand
/// from 6 cm) is in contact within 0.05 s, before the next snapshot would show it
/// (BENCHMARKS.md, session 14: the unannounced sphere near the base).
pub const NEAR_REFRESH_CLEARANCE_M: f64 = 0.15;

/// One tick's answer: the target to publish on `cmd/<source>` (none for a state that
/// does not fit the robot), then the status on `status/<source>`.
#[derive(Debug, Clone, PartialEq)]
pub struct TickAnswer {
    /// The target answering the state's tick.
    pub target: Option<JointTarget>,
    /// The status to publish after it (`compute_us` 0: the node fills it).
    pub status: NodeStatus,
}

/// What a state asks of the node.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackingAnswer {
    /// Publish this.
    Publish(TickAnswer),
    /// A re-plan is due with fresh obstacles: query the sim's world and hand it to
    /// [`TrackingCore::snapshot`], which returns this tick's answer.
    NeedSnapshot,
}

/// The receding-horizon tracking of a task, between ticks.
#[derive(Debug)]
pub struct TrackingCore {
    mpc: Mpc,
    task: Task,
    /// The sim's tick, s (the answer is the plan at the next tick's time).
    dt: f64,
    replan_ticks: u64,
    /// Tick of the last re-plan.
    last_plan_tick: Option<u64>,
    /// Sim time of the last obstacle snapshot asked for, s.
    last_snapshot_s: Option<f64>,
    /// The last plan's clearance over its horizon, m (`None`: no plan, or no
    /// obstacles).
    plan_clearance_m: Option<f64>,
    /// Whether that snapshot was asked at the first state of a run (since the core was
    /// built, reset or saw time go backwards).
    snapshot_at_first_state: bool,
    /// The last tick answered and its target (re-sent for a repeated tick).
    answered: Option<(u64, JointTarget)>,
    last_status: Option<NodeStatus>,
    /// The sim's obstacles from the snapshots that answered, and their prediction.
    sensed: SensedObstacles,
    /// Whether a snapshot has answered since the core was built or reset.
    sensed_any: bool,
    /// What the last snapshot changed.
    last_change: Option<Change>,
    /// Re-plans made since the core was built (every status carries it).
    replans: u64,
    /// Why the last re-plan did not give a new plan, while that holds.
    problem: Option<String>,
    /// Why the plan followed does not keep the whole problem (it ended infeasible), while
    /// that holds.
    degraded: Option<String>,
    /// Sim time of the last snapshot that answered, s.
    seen_s: Option<f64>,
    /// Why the obstacles planned with are old (the last snapshot went unanswered), until
    /// one answers.
    stale: Option<String>,
    /// The state whose answer waits for a snapshot.
    waiting: Option<JointState>,
    /// The sim's drive: a target is kept within what it may ask of the arm.
    drive: Option<DriveModel>,
}

impl TrackingCore {
    /// Tracks `task` with `mpc`, re-planning every `replan_ticks` ticks (at least 1) of
    /// `dt` s each.
    pub fn new(mpc: Mpc, task: Task, replan_ticks: u32, dt: f64) -> Self {
        let s = mpc.settings();
        let sensed = SensedObstacles::with_margins(MarginRule {
            slow_m_s: s.slow_obstacle_m_s,
            braking_m_s2: s.fast_obstacle_braking_m_s2,
            cap_m: s.fast_obstacle_margin_cap_m,
            memory_s: s.obstacle_speed_memory_s,
            growth_m_s: s.fast_obstacle_margin_growth_m_s,
        });
        Self {
            mpc,
            task,
            dt,
            replan_ticks: u64::from(replan_ticks.max(1)),
            last_plan_tick: None,
            last_snapshot_s: None,
            plan_clearance_m: None,
            snapshot_at_first_state: false,
            answered: None,
            last_status: None,
            sensed,
            sensed_any: false,
            last_change: None,
            replans: 0,
            problem: None,
            degraded: None,
            seen_s: None,
            stale: None,
            waiting: None,
            drive: None,
        }
    }

    /// Keeps every target within what `drive` (the sim's, `sim.drive`) may ask of the
    /// arm: a waypoint further than the acceleration limits allow in one tick is moved
    /// towards the measured state ([`DriveModel::limit`]).
    pub fn with_drive(mut self, drive: DriveModel) -> Self {
        self.drive = Some(drive);
        self
    }

    /// The obstacles as sensed from the sim's snapshots, with their velocities.
    pub fn sensed(&self) -> &SensedObstacles {
        &self.sensed
    }

    /// What the last snapshot changed (`None` before the first, or after a reset).
    pub fn last_change(&self) -> Option<&Change> {
        self.last_change.as_ref()
    }

    /// Re-plans made since the core was built.
    pub fn replans(&self) -> u64 {
        self.replans
    }

    /// The controller (its current plan: [`Mpc::sample`]).
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    /// Whether a state's answer waits for [`TrackingCore::snapshot`].
    pub fn awaits_snapshot(&self) -> bool {
        self.waiting.is_some()
    }

    /// Drops the state waiting for its snapshot (it gets no answer).
    pub fn abandon_snapshot(&mut self) {
        self.waiting = None;
    }

    /// The answer to `state` (re-planning first when one is due), or a request for the
    /// sim's world first. A state handed in while another waits for its snapshot
    /// replaces it.
    pub fn state(&mut self, state: &JointState) -> TrackingAnswer {
        self.waiting = None;
        let mut status = self.nominal(state.tick);
        let n = self.mpc.robot().dof();
        if self.mpc.robot().check_q(&state.q).is_err() || state.qd.len() != n {
            status.condition = NodeCondition::Fallback {
                detail: format!(
                    "a JointState of {} positions and {} velocities does not fit this {n}-joint robot",
                    state.q.len(),
                    state.qd.len()
                ),
            };
            return TrackingAnswer::Publish(TickAnswer {
                target: None,
                status,
            });
        }
        // A repeat of the tick just answered (a waiting lockstep sim re-sends it): the
        // same answer again, no re-plan.
        if let Some((tick, target)) = &self.answered
            && *tick == state.tick
        {
            return TrackingAnswer::Publish(TickAnswer {
                target: Some(target.clone()),
                status: self.last_status.clone().unwrap_or(status),
            });
        }
        // Time went backwards (the sim was reset): the plan belongs to another run.
        if self
            .answered
            .as_ref()
            .is_some_and(|(tick, _)| state.tick < *tick)
        {
            self.forget_plan();
        }
        let due = self
            .last_plan_tick
            .is_none_or(|t| state.tick >= t.saturating_add(self.replan_ticks))
            || self.mpc.sample(state.sim_time_s).is_none();
        if due {
            self.last_plan_tick = Some(state.tick);
            // The sim's obstacles, asked for every OBSTACLE_REFRESH_S of sim time (a
            // Snapshot round trip costs about as much as a re-plan), and at every re-plan
            // while the plan comes within NEAR_REFRESH_CLEARANCE_M of one; if the sim
            // does not answer, the last ones it gave. The snapshot of a run's first state
            // may predate its world (a scenario adds its obstacles in answer to that
            // state, and in lockstep they are in the sim before the next one): the
            // re-plan after it asks again instead of planning blind for 0.05 s.
            let near = self
                .plan_clearance_m
                .is_some_and(|c| c < NEAR_REFRESH_CLEARANCE_M);
            let refresh = !self.sensed_any
                || near
                || self
                    .last_snapshot_s
                    .is_none_or(|t| state.sim_time_s >= t + OBSTACLE_REFRESH_S - 1e-9)
                || self.snapshot_at_first_state;
            if refresh {
                self.snapshot_at_first_state = self.last_snapshot_s.is_none();
                self.last_snapshot_s = Some(state.sim_time_s);
                self.waiting = Some(state.clone());
                return TrackingAnswer::NeedSnapshot;
            }
        }
        TrackingAnswer::Publish(self.finish(state, status, due))
    }

    /// Finishes the answer of the state that asked for a snapshot, with the sim's world
    /// (`None`: the sim did not answer, the last obstacles it gave are used); `None` if
    /// no state waits.
    pub fn snapshot(&mut self, world: Option<&WorldSnapshot>) -> Option<TickAnswer> {
        let state = self.waiting.take()?;
        match world {
            Some(world) => {
                // The poses are the sim's at its own time (in realtime a little after the
                // state's).
                self.last_change = Some(self.sensed.observe(world.sim_time_s, &world.obstacles));
                self.sensed_any = true;
                self.seen_s = Some(world.sim_time_s);
                self.stale = None;
            }
            None if self.sensed_any => {
                let detail = format!(
                    "the sim did not answer the Snapshot query at {:.3} s: planning with the \
                     obstacles seen at {:.3} s, predicted",
                    state.sim_time_s,
                    self.seen_s.unwrap_or(f64::NAN)
                );
                tracing::warn!(%detail, "MPC obstacles stale");
                self.stale = Some(detail);
            }
            None => {}
        }
        let status = self.nominal(state.tick);
        Some(self.finish(&state, status, true))
    }

    /// Re-plans (when `due`) and samples the plan at the next tick's time.
    fn finish(&mut self, state: &JointState, mut status: NodeStatus, due: bool) -> TickAnswer {
        let n = self.mpc.robot().dof();
        if due {
            if self.sensed_any {
                let sensed = &self.sensed;
                let (slow, travel) = {
                    let s = self.mpc.settings();
                    (s.slow_obstacle_m_s, s.fast_obstacle_travel_m)
                };
                // An obstacle seen moving fast is kept further away by its margin
                // (`MarginRule`): it may move again, the prediction holds it.
                let mut obstacles = sensed.obstacles();
                for (o, margin) in obstacles.iter_mut().zip(sensed.margins()) {
                    o.margin_m = margin;
                }
                let margins = obstacles.iter().any(|o| o.margin_m > 0.0);
                let stats = self.mpc.solve_predicted(
                    state.sim_time_s,
                    &state.q,
                    &state.qd,
                    &self.task,
                    obstacles,
                    |t0, dt, steps| Some(sensed.path_bounded(t0, dt, steps, slow, travel)),
                );
                self.replans = self.replans.saturating_add(1);
                status.replans = self.replans;
                status.solver_iterations = stats.iterations;
                self.problem = match stats.status {
                    SolveStatus::Failed => Some(if stats.detail.is_empty() {
                        "following the previous plan: the last re-plan failed".to_owned()
                    } else {
                        format!(
                            "following the previous plan: the last re-plan failed ({})",
                            stats.detail
                        )
                    }),
                    _ => None,
                };
                // Infeasible: followed, as the best the iteration found (the next
                // re-plan refines it); its clearance is in the status.
                self.degraded = match stats.status {
                    SolveStatus::Infeasible => Some(format!(
                        "following a plan inside the safety distance{} ({})",
                        if margins {
                            " or a fast obstacle's margin"
                        } else {
                            ""
                        },
                        stats.detail
                    )),
                    _ => None,
                };
                status.min_distance_m = Some(stats.min_clearance_m);
                self.plan_clearance_m = Some(stats.min_clearance_m);
            } else {
                self.problem = Some("no obstacle snapshot from the sim yet: not planning".into());
            }
        }
        let (q, qd) = match self.mpc.sample(state.sim_time_s + self.dt) {
            Some((mut q, mut qd)) => {
                // A re-plan that changes course may put the next waypoint further than
                // the drive can take the arm in one tick within the acceleration limits.
                if let Some(drive) = &mut self.drive {
                    drive.limit(state.tick, &state.q, &state.qd, &mut q, &mut qd);
                }
                (q, qd)
            }
            None => {
                status.condition = NodeCondition::Fallback {
                    detail: format!(
                        "holding the measured position: {}",
                        self.problem.as_deref().unwrap_or("no MPC plan yet")
                    ),
                };
                (state.q.clone(), vec![0.0; n])
            }
        };
        if let (NodeCondition::Nominal, Some(problem)) = (&status.condition, &self.problem) {
            status.condition = NodeCondition::Fallback {
                detail: problem.clone(),
            };
        }
        if let (NodeCondition::Nominal, Some(detail)) = (&status.condition, &self.degraded) {
            status.condition = NodeCondition::Degraded {
                detail: detail.clone(),
            };
        }
        if let (NodeCondition::Nominal, Some(detail)) = (&status.condition, &self.stale) {
            status.condition = NodeCondition::Degraded {
                detail: detail.clone(),
            };
        }
        let target = JointTarget {
            tick: state.tick,
            q,
            qd: Some(qd),
        };
        self.answered = Some((state.tick, target.clone()));
        self.last_status = Some(status.clone());
        TickAnswer {
            target: Some(target),
            status,
        }
    }

    /// Forgets the plan and when the last re-plan and snapshot were (the sim was reset:
    /// the next state re-plans with fresh obstacles).
    fn forget_plan(&mut self) {
        self.mpc.reset();
        self.last_plan_tick = None;
        self.last_snapshot_s = None;
        self.plan_clearance_m = None;
        self.degraded = None;
    }

    /// A nominal status for `tick`, with the re-plans made so far.
    fn nominal(&self, tick: u64) -> NodeStatus {
        let mut status = NodeStatus::nominal(tick);
        status.replans = self.replans;
        status
    }

    /// Forgets the plan and the obstacles (the sim went away); the count of re-plans is
    /// kept (it is the node's, since it started).
    pub fn reset(&mut self) {
        self.forget_plan();
        self.answered = None;
        self.last_status = None;
        self.sensed.reset();
        self.sensed_any = false;
        self.last_change = None;
        self.problem = None;
        self.degraded = None;
        self.seen_s = None;
        self.stale = None;
        self.waiting = None;
    }
}
