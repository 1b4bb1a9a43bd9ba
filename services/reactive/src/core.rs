//! The reactive node's logic without Zenoh: everything the node receives (the sim's
//! JointState and Distances, a client's FlangeGoal, the sim's liveliness; in hybrid mode
//! the planner's plans and liveliness) goes in as a decoded [`Inbound`] with the time it
//! arrived, and what to publish comes out as [`Outputs`]. The node (`node.rs`) feeds it
//! from Zenoh and a monotonic clock; tests drive it directly with scripted inputs and a
//! stepped clock.
//!
//! The rules, in the order they apply after each input:
//!
//! - **Pairing.** Tick N is answered once the latest JointState and the latest Distances
//!   both carry tick N; a newer one of either replaces the older (only the latest of each
//!   is kept), and a pair with different ticks waits.
//! - **Repeats and resets.** A tick answered already (the lockstep sim republishes an
//!   unanswered tick every 100 ms) gets the same bytes again, without a status and
//!   without stepping the controller. A tick below the last answered one means the sim
//!   was reset: the controller and the hold position start over.
//! - **Goal.** The last [`FlangeGoal`] received, else the configured task at `(N+1) dt`,
//!   else the flange position of the first state answered since the last start-over
//!   (hold). A goal belongs to the sim it was given for: the sim's loss and a sim reset
//!   (a tick going back) drop it, logged and said in a status (the loss's `Idle` status;
//!   on a reset, the first answered tick's status is `Degraded` with the reason, or its
//!   detail says it), and the task (or the hold) resumes.
//! - **State timeout.** When no JointState came for longer than `state_timeout_s` (by
//!   the clock passed in), the core says so once in an `Idle` status and forgets the
//!   controller's carried state and the last answer (not the last tick's number: a
//!   tick going back after the timeout, a sim paused and then reset, is still a reset);
//!   the next answered tick ends it.
//! - **Sim loss.** When the sim's liveliness token goes away, the core says so in an
//!   `Idle` status and forgets everything about that sim (pending inputs, last answer,
//!   hold, the controller's carried state, the hybrid's plans); a new sim is picked up
//!   with its first state.
//! - **Plans** (strategy `hybrid` only; the others ignore plans and the planner's
//!   liveliness). Plans and the planner's liveliness are held as `plans.rs` documents
//!   (by sequence, a newer one from its start time on; valid while the planner is alive,
//!   the plan has started and not ended, is at most `max_plan_age_s` old, and was
//!   planned after the last escape, a relaxed tick whose dampers took slack: it leaves
//!   the plans made at or before it, and the task alone is tracked until a plan made
//!   after it starts). Tick N is
//!   answered with the current plan's sample at the tick's end (its state's sim time
//!   plus a tick) when there is a valid plan; else as `qp` would, with a
//!   `Degraded { detail: "no valid plan: tracking the task alone (<why>)" }` status, so
//!   that a run's degraded count says how long it ran without a plan. A tick going back
//!   (a sim reset) forgets the plans too. A relaxed QP tick (`Condition::Relaxed`) is
//!   `Degraded` on the wire too (with the total slack), never `Fallback`: `Fallback` is
//!   the braking of a numerical failure only.
//!
//! The core reads no clock: the times passed in are only compared with each other, and
//! the compute time in a status is the node's to measure.

use std::time::Duration;

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{
    Distances, FlangeGoal, JointState, NodeCondition, NodeStatus, PlannedTrajectory, encode,
};
use zenarm_model::Robot;

use crate::plans::Plans;
use crate::{Condition, Controller, FlangeTarget};

/// Total damper slack above which a relaxed tick is an escape, m/s: the 1e-6 the QP's
/// solutions are checked against (`qp.rs`); a relaxation within it moved the arm as the
/// hard problem would have.
const ESCAPE_SLACK_M_S: f64 = 1e-6;

/// A decoded message, or a change of the sim's liveliness, for [`ReactiveCore::handle`].
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// A JointState from `sim/state`.
    State(JointState),
    /// Distances from `sim/distances`.
    Distances(Distances),
    /// A FlangeGoal from `reactive/goal`.
    Goal(FlangeGoal),
    /// The sim's liveliness token appeared.
    SimAlive,
    /// The sim's liveliness token went away.
    SimGone,
    /// A plan from `optimizer/trajectory` (hybrid; other strategies ignore it).
    Plan(PlannedTrajectory),
    /// The hybrid planner's liveliness token (`alive/<reactive.hybrid.planner>`) appeared.
    PlannerAlive,
    /// The hybrid planner's liveliness token went away.
    PlannerGone,
}

/// What to publish on `cmd/<source>` (and `status/<source>`) for a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// A tick answered for the first time: publish `target` on `cmd/<source>`, then
    /// `status` on `status/<source>`.
    Answer {
        /// The encoded [`zenarm_messages::JointTarget`].
        target: Vec<u8>,
        /// The tick's status. Its `compute_us` is 0: the core reads no clock, the node
        /// sets it to what the call that answered took.
        status: NodeStatus,
    },
    /// A tick answered already: the same encoded target again, and no status.
    Repeat(Vec<u8>),
}

/// What one call to the core asks the node to publish, in this order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    /// An `Idle` status for `status/<source>` (the sim is gone, or its states stopped),
    /// published first.
    pub idle: Option<NodeStatus>,
    /// The answer to a tick, published after the idle status.
    pub command: Option<Command>,
}

/// The reactive node's state between inputs: the controller, the pending inputs, the
/// goal, the last answer and the state timeout.
#[derive(Debug)]
pub struct ReactiveCore {
    controller: Controller,
    task: Option<Task>,
    dt: f64,
    state_timeout: Duration,
    pending_state: Option<JointState>,
    pending_distances: Option<Distances>,
    goal: Option<FlangeGoal>,
    /// Where the flange was at the first state answered since the last start-over (the
    /// goal when there is neither a FlangeGoal nor a task).
    hold: Option<Vector3<f64>>,
    /// The last tick answered and its encoded target (forgotten on a state timeout).
    answered: Option<(u64, Vec<u8>)>,
    /// The last tick answered, kept through a state timeout (forgotten with the sim
    /// only): a sim reset while the states had stopped (paused, then reset) is still a
    /// tick going back.
    last_tick: Option<u64>,
    /// When the last JointState arrived (at first: time zero, when the node starts).
    last_state: Duration,
    /// Whether an `Idle` status has been published since the last answered tick.
    idle_reported: bool,
    /// The hybrid's plans (`None` for the other strategies).
    plans: Option<Plans>,
    /// The plan followed on the last tick answered (hybrid), for the log's transitions.
    following: Option<u64>,
}

/// What the status says when a sim reset dropped the flange goal.
fn goal_dropped_on_reset(from: u64, to: u64) -> String {
    format!(
        "the sim was reset (tick {from} -> {to}): the flange goal was dropped, back to the \
         configured task"
    )
}

impl ReactiveCore {
    /// Builds the `[reactive]` strategy for `robot`, ticking every `dt` seconds, with
    /// `home` as the posture the QP pulls towards; the task and the state timeout come
    /// from `config` too. The clock starts at zero: pass times measured from when the
    /// node starts listening.
    pub fn new(robot: Robot, config: &ReactiveConfig, home: &[f64], dt: f64) -> Self {
        let plans = (config.strategy == ReactiveStrategy::Hybrid)
            .then(|| Plans::new(&config.hybrid, dt, robot.dof(), config.qp.safety_distance_m));
        Self {
            plans,
            following: None,
            controller: Controller::new(robot, config, home, dt),
            task: config.task.clone(),
            dt,
            state_timeout: Duration::from_secs_f64(config.state_timeout_s),
            pending_state: None,
            pending_distances: None,
            goal: None,
            hold: None,
            answered: None,
            last_tick: None,
            last_state: Duration::ZERO,
            idle_reported: false,
        }
    }

    /// The controller's strategy.
    pub fn strategy(&self) -> ReactiveStrategy {
        self.controller.strategy()
    }

    /// How long without a JointState before the core reports itself idle.
    pub fn state_timeout(&self) -> Duration {
        self.state_timeout
    }

    /// Takes one input that arrived at `now` (time since the node started), then checks
    /// the state timeout and answers the tick if its pair is complete.
    pub fn handle(&mut self, inbound: Inbound, now: Duration) -> Outputs {
        let mut out = Outputs::default();
        match inbound {
            Inbound::State(state) => {
                self.last_state = now;
                self.pending_state = Some(state);
            }
            Inbound::Distances(distances) => self.pending_distances = Some(distances),
            Inbound::Goal(goal) => self.goal = Some(goal),
            Inbound::SimAlive => tracing::info!("a sim is alive"),
            Inbound::Plan(plan) => {
                if let Some(plans) = &mut self.plans {
                    plans.offer(plan);
                }
            }
            Inbound::PlannerAlive => {
                if let Some(plans) = &mut self.plans {
                    tracing::info!("the hybrid planner is alive");
                    plans.set_alive(true);
                }
            }
            Inbound::PlannerGone => {
                if let Some(plans) = &mut self.plans {
                    tracing::warn!("the hybrid planner's liveliness token went away");
                    plans.set_alive(false);
                }
            }
            Inbound::SimGone => {
                // The sim is gone: stop, forget the reference, say so; a new sim is
                // picked up with its first state (its tick starts over).
                tracing::warn!("the sim's liveliness token went away; holding off");
                let dropped = self.goal.take().is_some();
                if dropped {
                    tracing::warn!("the flange goal was dropped with the sim");
                }
                self.controller.reset();
                self.answered = None;
                self.last_tick = None;
                self.hold = None;
                self.pending_state = None;
                self.pending_distances = None;
                self.idle_reported = true;
                if let Some(plans) = &mut self.plans {
                    plans.clear();
                }
                out.idle = Some(NodeStatus::idle(
                    0,
                    if dropped {
                        "the sim is gone (its liveliness token was dropped); the flange goal \
                         was dropped"
                    } else {
                        "the sim is gone (its liveliness token was dropped)"
                    },
                ));
            }
        }
        self.advance(now, &mut out);
        out
    }

    /// Nothing arrived up to `now` (time since the node started): checks the state
    /// timeout (and answers a complete pair, as after any input).
    pub fn poll(&mut self, now: Duration) -> Outputs {
        let mut out = Outputs::default();
        self.advance(now, &mut out);
        out
    }

    /// What follows every input, or a wait without one: the state timeout, then the tick.
    fn advance(&mut self, now: Duration, out: &mut Outputs) {
        if now.saturating_sub(self.last_state) > self.state_timeout && !self.idle_reported {
            self.idle_reported = true;
            self.controller.reset();
            self.answered = None;
            let tick = self.pending_state.as_ref().map_or(0, |s| s.tick);
            out.idle = Some(NodeStatus::idle(
                tick,
                format!(
                    "no joint state for {:.1} s: is the sim running?",
                    self.state_timeout.as_secs_f64()
                ),
            ));
            tracing::warn!("no joint state for {:?}; holding off", self.state_timeout);
        }
        out.command = self.answer();
    }

    /// Answers the pending pair if it is one tick's state and distances.
    fn answer(&mut self) -> Option<Command> {
        let (Some(s), Some(d)) = (&self.pending_state, &self.pending_distances) else {
            return None;
        };
        if s.tick != d.tick {
            return None;
        }
        let (state, distances) = match (self.pending_state.take(), self.pending_distances.take()) {
            (Some(s), Some(d)) => (s, d),
            _ => return None,
        };
        self.idle_reported = false;
        let mut notice = None;
        if let Some((tick, bytes)) = &self.answered
            && *tick == state.tick
        {
            return Some(Command::Repeat(bytes.clone()));
        }
        if let Some(tick) = self.last_tick
            && tick > state.tick
        {
            tracing::info!(
                from = tick,
                to = state.tick,
                "tick went back: starting over"
            );
            if self.goal.take().is_some() {
                let detail = goal_dropped_on_reset(tick, state.tick);
                tracing::warn!("{detail}");
                notice = Some(detail);
            }
            self.controller.reset();
            self.hold = None;
            // The old run's answers and ticks are gone with it, even if this tick's
            // answer fails (its later ticks are not resets again, nor repeats of the old).
            self.answered = None;
            self.last_tick = Some(state.tick);
            if let Some(plans) = &mut self.plans {
                plans.clear();
            }
        }
        let t_next = state.tick.saturating_add(1) as f64 * self.dt;
        let target = match (&self.goal, &self.task) {
            (Some(g), _) => FlangeTarget {
                position: Vector3::from(g.position),
                velocity: Vector3::from(g.velocity),
            },
            (None, Some(task)) => FlangeTarget {
                position: Vector3::from(task.target(t_next)),
                velocity: Vector3::from(task.velocity(t_next)),
            },
            (None, None) => FlangeTarget {
                position: *self
                    .hold
                    .get_or_insert(Vector3::from(state.flange.position)),
                velocity: Vector3::zeros(),
            },
        };
        // The hybrid's plan at the end of the tick, in the sim's time.
        let plan = self
            .plans
            .as_mut()
            .map(|plans| plans.sample(state.sim_time_s + self.dt));
        if let Some(plan) = &plan {
            let now = plan.as_ref().ok().map(|(sequence, _)| *sequence);
            if now != self.following {
                match plan {
                    Ok((sequence, _)) if self.following.is_some() => {
                        tracing::debug!(tick = state.tick, sequence, "following a newer plan")
                    }
                    Ok((sequence, _)) => {
                        tracing::info!(tick = state.tick, sequence, "following a plan")
                    }
                    Err(why) => tracing::warn!(tick = state.tick, "no valid plan: {why}"),
                }
                self.following = now;
            }
        }
        let sample = plan.as_ref().and_then(|p| p.as_ref().ok()).map(|(_, s)| s);
        match self
            .controller
            .step_with_plan(&state, &distances, &target, sample)
        {
            Ok((joint_target, report)) => {
                if let (Condition::Relaxed { slack_m_s, .. }, Some(plans)) =
                    (&report.condition, &mut self.plans)
                {
                    // An escape: the plans made before it assumed an arm that followed
                    // them (BENCHMARKS.md, session 16). A relaxation that needed no slack
                    // (the hard problem failed for the solver's sake) moved nothing.
                    if *slack_m_s > ESCAPE_SLACK_M_S {
                        plans.escaped(state.tick);
                    }
                }
                let bytes = encode(&joint_target);
                self.answered = Some((state.tick, bytes.clone()));
                self.last_tick = Some(state.tick);
                let no_plan = match &plan {
                    Some(Err(why)) => Some(why),
                    _ => None,
                };
                let condition = match (report.condition, no_plan) {
                    (Condition::Fallback(detail), _) => NodeCondition::Fallback { detail },
                    // Hybrid without a valid plan: the task alone, said as degraded (a
                    // run's degraded count then shows how long it had no plan).
                    (_, Some(why)) => NodeCondition::Degraded {
                        detail: format!("no valid plan: tracking the task alone ({why})"),
                    },
                    (Condition::Relaxed { slack_m_s, detail }, None) => {
                        tracing::debug!(tick = state.tick, slack_m_s, "dampers relaxed ({detail})");
                        NodeCondition::Degraded {
                            detail: format!(
                                "dampers relaxed by {slack_m_s:.3e} m/s in total ({detail})"
                            ),
                        }
                    }
                    (Condition::Nominal, None) => NodeCondition::Nominal,
                };
                let condition = match (condition, notice) {
                    (c, None) => c,
                    (NodeCondition::Nominal, Some(notice)) => {
                        NodeCondition::Degraded { detail: notice }
                    }
                    (NodeCondition::Degraded { detail }, Some(notice)) => NodeCondition::Degraded {
                        detail: format!("{detail}; {notice}"),
                    },
                    (NodeCondition::Fallback { detail }, Some(notice)) => NodeCondition::Fallback {
                        detail: format!("{detail}; {notice}"),
                    },
                    (c, Some(_)) => c,
                };
                let mut status = NodeStatus::nominal(state.tick);
                status.condition = condition;
                status.solver_iterations = report.iterations;
                status.active_constraints = report.active_constraints;
                status.min_distance_m = report.min_distance_m;
                Some(Command::Answer {
                    target: bytes,
                    status,
                })
            }
            Err(e) => {
                tracing::warn!(tick = state.tick, "cannot answer the tick: {e}");
                None
            }
        }
    }
}
