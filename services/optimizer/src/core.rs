//! The optimizer node's logic without Zenoh: what arrives (states, plan requests, the
//! sim's loss, a world snapshot asked for) goes in as values, and each comes out as what
//! to publish. The node (`node.rs`) feeds it from Zenoh, performs the `Snapshot` query
//! it asks for and publishes its outputs; tests drive it directly with scripted inputs.
//!
//! [`OptimizerCore`] joins the cores: [`ServingCore`] (plan requests, a plan being
//! played) and, with `optimizer.mpc_task` set, [`TrackingCore`] (MPC), which answers
//! the states whenever no plan is being played (and again once a plan has ended); or,
//! with `optimizer.hybrid_task` set, [`HybridCore`] (the hybrid's planner), which takes
//! every state (plan requests are still answered, but not played: the hybrid's planner
//! never commands the arm). The clock is the sim's: every state carries its tick and
//! sim time; the node measures how long each call took and fills `compute_us`. In
//! lockstep (`sim.mode`) the hybrid re-plans inside the call; in realtime it hands out a
//! job ([`Output::Hybrid`]) that the node runs on a worker thread and hands back as
//! [`Inbound::Planned`]. A plan request is always solved off the tick thread: the core
//! hands out a [`SolveJob`] ([`Output::Solve`]), the node runs it on its plan worker
//! (timing it for `solve_time_s`, stopping it at its budget) and hands the result back
//! as [`Inbound::Solved`], which gives the reply; the states keep being answered
//! meanwhile.
//!
//! [`Mailbox`] holds the rule for a node that fell behind: a state with newer states
//! queued behind it is passed over and the newest one is answered; it also tells the
//! node whether a newer state arrived while it computed an answer (a late tick).

use std::collections::VecDeque;

use crate::drive::DriveModel;
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{JointState, NodeStatus, Trajectory, WorldSnapshot};
use zenarm_model::Robot;

use crate::hybrid::{HybridAnswer, HybridCore, HybridOutput};
use crate::hybrid_plan::{HybridSettings, PlanResult};
use crate::mpc::{Mpc, MpcSettings};
use crate::serving::{PlanLimits, Playing, Served, ServingCore, SolveJob, Solved};
use crate::tracking::{TickAnswer, TrackingAnswer, TrackingCore};

/// A message for the core; `Q` is the handle a plan request is replied through.
#[derive(Debug)]
pub enum Inbound<Q> {
    /// A decoded `JointState` from `sim/state`.
    State(JointState),
    /// A request on `optimizer/plan`.
    Plan {
        /// Its payload (a `PlanRequest`, decoded by the core).
        payload: Vec<u8>,
        /// Where its reply goes.
        reply_to: Q,
    },
    /// The sim's liveliness token went away.
    SimLost,
    /// A hybrid re-plan run by the node's worker ([`Output::Hybrid`]'s job) finished.
    Planned(Box<PlanResult>),
    /// A plan request's job ([`Output::Solve`]) finished.
    Solved(Box<Solved<Q>>),
}

/// What to publish for one message.
#[derive(Debug)]
pub enum Output<Q> {
    /// Nothing.
    Nothing,
    /// A tick answered: publish the target (if any) on `cmd/<source>`, then the status
    /// on `status/<source>` with `compute_us` set to how long the message took.
    Tick(TickAnswer),
    /// Publish this status as it is.
    Status(NodeStatus),
    /// The hybrid's planner: publish the plan (if any) on `optimizer/trajectory`, then
    /// the status (if any) on `status/<source>` with `compute_us` set; start the job (if
    /// any) on the worker and hand its result back as [`Inbound::Planned`].
    Hybrid(HybridOutput),
    /// Reply to a plan request (as it is: a solved plan carries the solve time the node
    /// measured on its worker, a refusal 0).
    Reply {
        /// The request's handle.
        to: Q,
        /// The answer.
        trajectory: Trajectory,
    },
    /// Run this plan request's job off the tick thread (one at a time, stopped at its
    /// budget: [`SolveJob::budget_s`]), set its solve time, and hand the result back as
    /// [`Inbound::Solved`].
    Solve(Box<SolveJob<Q>>),
    /// Query the sim's world (`Snapshot`) and hand the answer to
    /// [`OptimizerCore::snapshot`] before anything else; it returns the output of the
    /// message that asked.
    NeedSnapshot,
}

/// Who waits for a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Awaiting {
    Tracking,
    Hybrid,
    Plan,
}

/// The optimizer's state between messages.
#[derive(Debug)]
pub struct OptimizerCore<Q> {
    serving: ServingCore<Q>,
    tracking: Option<TrackingCore>,
    hybrid: Option<HybridCore>,
    awaiting: Option<Awaiting>,
}

impl<Q> OptimizerCore<Q> {
    /// The cores for `robot` under `config` (the sim's rate and mode, the optimizer's
    /// MPC task, re-plan period and safety distance, or its hybrid task and settings).
    pub fn new(robot: Robot, config: &Config) -> Self {
        let o = &config.optimizer;
        let dt = 1.0 / config.sim.rate_hz;
        let tracking = o.mpc_task.clone().map(|task| {
            let mpc = Mpc::new(
                robot.clone(),
                MpcSettings {
                    safety_distance_m: o.mpc_safety_distance_m,
                    slow_obstacle_m_s: o.mpc_slow_obstacle_m_s,
                    fast_obstacle_travel_m: o.mpc_fast_obstacle_travel_m,
                    fast_obstacle_braking_m_s2: o.mpc_fast_obstacle_braking_m_s2,
                    fast_obstacle_margin_cap_m: o.mpc_fast_obstacle_margin_cap_m,
                    obstacle_speed_memory_s: o.mpc_obstacle_speed_memory_s,
                    fast_obstacle_margin_growth_m_s: o.mpc_fast_obstacle_margin_growth_m_s,
                    ..MpcSettings::default()
                },
            );
            TrackingCore::new(mpc, task, o.mpc_replan_ticks, dt)
                .with_drive(DriveModel::new(config, &robot))
        });
        let hybrid = o.hybrid_task.clone().map(|task| {
            HybridCore::new(
                robot.clone(),
                task,
                HybridSettings::from_config(&o.hybrid, &config.robot.home),
                config.sim.mode == TimeMode::Lockstep,
            )
        });
        Self {
            serving: ServingCore::new(robot, dt).with_limits(PlanLimits::from_config(o)),
            tracking,
            hybrid,
            awaiting: None,
        }
    }

    /// The serving core.
    pub fn serving(&self) -> &ServingCore<Q> {
        &self.serving
    }

    /// The tracking core, with an MPC task.
    pub fn tracking(&self) -> Option<&TrackingCore> {
        self.tracking.as_ref()
    }

    /// The hybrid's planner, with a hybrid task.
    pub fn hybrid(&self) -> Option<&HybridCore> {
        self.hybrid.as_ref()
    }

    /// One message. A message handed in while a snapshot is awaited drops the message
    /// that asked for it (a plan request then gets no reply).
    pub fn handle(&mut self, inbound: Inbound<Q>) -> Output<Q> {
        match self.awaiting.take() {
            Some(Awaiting::Plan) => self.serving.abandon_snapshot(),
            Some(Awaiting::Tracking) => {
                if let Some(tracking) = self.tracking.as_mut() {
                    tracking.abandon_snapshot();
                }
            }
            Some(Awaiting::Hybrid) => {
                if let Some(hybrid) = self.hybrid.as_mut() {
                    hybrid.abandon_snapshot();
                }
            }
            None => {}
        }
        match inbound {
            Inbound::SimLost => {
                // Stop executing: the plan belonged to that sim's world and time.
                if self.serving.sim_lost() {
                    tracing::warn!("the sim's liveliness token went away; plan dropped");
                }
                if let Some(tracking) = self.tracking.as_mut() {
                    tracking.reset();
                }
                if let Some(hybrid) = self.hybrid.as_mut() {
                    hybrid.reset();
                }
                Output::Status(NodeStatus::idle(
                    0,
                    "the sim is gone (its liveliness token was dropped)",
                ))
            }
            Inbound::Plan { payload, reply_to } => {
                let served = self.serving.request(&payload, reply_to);
                self.served(served)
            }
            Inbound::Solved(result) => {
                let served = self.serving.solved(*result);
                self.served(served)
            }
            Inbound::Planned(result) => match self.hybrid.as_mut() {
                Some(hybrid) => match hybrid.planned(*result) {
                    Some(trajectory) => Output::Hybrid(HybridOutput {
                        trajectory: Some(trajectory),
                        ..HybridOutput::default()
                    }),
                    None => Output::Nothing,
                },
                None => Output::Nothing,
            },
            Inbound::State(state) if self.hybrid.is_some() => {
                match self.hybrid.as_mut().map(|hybrid| hybrid.state(&state)) {
                    Some(HybridAnswer::Publish(out)) => Output::Hybrid(out),
                    Some(HybridAnswer::NeedSnapshot) => {
                        self.awaiting = Some(Awaiting::Hybrid);
                        Output::NeedSnapshot
                    }
                    None => Output::Nothing,
                }
            }
            Inbound::State(state) => match self.serving.state(&state, self.tracking.is_some()) {
                Playing::Answer(answer) => Output::Tick(answer),
                Playing::Over => Output::Nothing,
                Playing::Idle => match self.tracking.as_mut() {
                    Some(tracking) => match tracking.state(&state) {
                        TrackingAnswer::Publish(answer) => Output::Tick(answer),
                        TrackingAnswer::NeedSnapshot => {
                            self.awaiting = Some(Awaiting::Tracking);
                            Output::NeedSnapshot
                        }
                    },
                    None => Output::Nothing,
                },
            },
        }
    }

    /// The sim's world asked for by [`Output::NeedSnapshot`] (`None`: the sim did not
    /// answer); the output of the message that asked ([`Output::Nothing`] if none
    /// waits).
    pub fn snapshot(&mut self, world: Option<&WorldSnapshot>) -> Output<Q> {
        match self.awaiting.take() {
            Some(Awaiting::Tracking) => self
                .tracking
                .as_mut()
                .and_then(|tracking| tracking.snapshot(world))
                .map_or(Output::Nothing, Output::Tick),
            Some(Awaiting::Hybrid) => self
                .hybrid
                .as_mut()
                .and_then(|hybrid| hybrid.snapshot(world))
                .map_or(Output::Nothing, Output::Hybrid),
            Some(Awaiting::Plan) => self
                .serving
                .snapshot(world)
                .map_or(Output::Nothing, |served| self.served(served)),
            None => Output::Nothing,
        }
    }

    fn served(&mut self, served: Served<Q>) -> Output<Q> {
        match served {
            Served::Reply { to, trajectory } => Output::Reply { to, trajectory },
            Served::Solve(job) => Output::Solve(job),
            Served::NeedSnapshot => {
                self.awaiting = Some(Awaiting::Plan);
                Output::NeedSnapshot
            }
        }
    }
}

/// Messages taken from the node's channel but not handled yet, and the rule that passes
/// over stale states.
#[derive(Debug)]
pub struct Mailbox<Q> {
    pending: VecDeque<Inbound<Q>>,
    /// The tick of the last state handed out (to be answered).
    answered: Option<u64>,
}

impl<Q> Default for Mailbox<Q> {
    fn default() -> Self {
        Self {
            pending: VecDeque::new(),
            answered: None,
        }
    }
}

impl<Q> Mailbox<Q> {
    /// An empty mailbox.
    pub fn new() -> Self {
        Self::default()
    }

    /// The oldest message kept back, if any (handle it before taking more).
    pub fn pop(&mut self) -> Option<Inbound<Q>> {
        self.pending.pop_front()
    }

    /// The message to handle for `message`, just taken, and how many states were passed
    /// over. For a state: the newest of it and the states right behind it, first among
    /// the messages kept back, then among those queued (`more` yields what is queued,
    /// without waiting). A state with newer ones waiting is stale (the sim moved on
    /// while the node was busy, a re-plan longer than a tick), and answering it would
    /// put the node further behind. The first other message met stops the search and is
    /// kept back, so that messages keep their order. Any other message comes back as it
    /// is. A state passed over that carries the tick of the one answered (a lockstep
    /// sim re-sending it) is not counted.
    pub fn newest(
        &mut self,
        message: Inbound<Q>,
        mut more: impl FnMut() -> Option<Inbound<Q>>,
    ) -> (Inbound<Q>, usize) {
        let Inbound::State(mut state) = message else {
            return (message, 0);
        };
        let mut passed = Vec::new();
        loop {
            let next = match self.pending.pop_front() {
                Some(m) => Some(m),
                None => more(),
            };
            match next {
                Some(Inbound::State(newer)) => {
                    passed.push(state.tick);
                    state = newer;
                }
                Some(other) => {
                    self.pending.push_front(other);
                    break;
                }
                None => break,
            }
        }
        // Neither a re-send of the state taken nor one of the tick handed out before (a
        // lockstep sim re-sends its tick every 100 ms while it waits, so a slow answer
        // finds that copy queued ahead of the next tick) is a state passed over.
        let before = self.answered;
        let skipped = passed
            .iter()
            .filter(|&&t| t != state.tick && Some(t) != before)
            .count();
        self.answered = Some(state.tick);
        (Inbound::State(state), skipped)
    }

    /// Whether a state with another tick than `tick` (the one just answered) has arrived:
    /// takes everything queued (`more`, without waiting) into the mailbox, in order, and
    /// looks among what it holds. An answer computed while the next state arrived is
    /// late.
    pub fn newer_state_than(
        &mut self,
        tick: u64,
        mut more: impl FnMut() -> Option<Inbound<Q>>,
    ) -> bool {
        while let Some(m) = more() {
            self.pending.push_back(m);
        }
        self.pending
            .iter()
            .any(|m| matches!(m, Inbound::State(s) if s.tick != tick))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::channel;

    fn state(tick: u64) -> Inbound<()> {
        Inbound::State(JointState {
            tick,
            sim_time_s: tick as f64 / 240.0,
            q: vec![0.0; 7],
            qd: vec![0.0; 7],
            torque: vec![0.0; 7],
            flange: zenarm_messages::Pose::at([0.0; 3]),
        })
    }

    fn tick_of(m: &Inbound<()>) -> Option<u64> {
        match m {
            Inbound::State(s) => Some(s.tick),
            _ => None,
        }
    }

    /// States 1, 2, 3 queued before a `SimLost` and state 4: state 1 taken gives state 3
    /// (two passed over), the `SimLost` comes next from the mailbox, state 4 stays in
    /// the channel untouched; with nothing queued a state is its own newest.
    #[test]
    fn a_state_with_newer_ones_queued_is_passed_over_and_other_messages_keep_their_place() {
        let (tx, rx) = channel();
        for m in [state(1), state(2), state(3), Inbound::SimLost, state(4)] {
            tx.send(m).expect("send");
        }
        let mut mailbox = Mailbox::new();
        let first = rx.recv().expect("a message");
        let (newest, skipped) = mailbox.newest(first, || rx.try_recv().ok());
        assert_eq!((tick_of(&newest), skipped), (Some(3), 2));
        assert!(matches!(mailbox.pop(), Some(Inbound::SimLost)));
        assert!(mailbox.pop().is_none());
        // The state after the other message is still queued, untouched.
        assert!(matches!(rx.try_recv(), Ok(Inbound::State(s)) if s.tick == 4));
        // Nothing queued: the state itself.
        let (same, skipped) = mailbox.newest(newest, || rx.try_recv().ok());
        assert_eq!((tick_of(&same), skipped), (Some(3), 0));
    }

    /// After an answer: a newer state queued is seen (and kept, in order, with what came
    /// before it); a re-sent state of the tick answered is not a newer one; the mailbox
    /// then hands out what it took, the stale states passed over as before.
    #[test]
    fn a_state_that_arrived_during_an_answer_is_seen_and_kept_in_order() {
        let (tx, rx) = channel();
        let mut mailbox = Mailbox::new();
        tx.send(state(5)).expect("send");
        assert!(!mailbox.newer_state_than(5, || rx.try_recv().ok()));
        for m in [Inbound::SimLost, state(6), state(7)] {
            tx.send(m).expect("send");
        }
        assert!(mailbox.newer_state_than(5, || rx.try_recv().ok()));
        assert!(rx.try_recv().is_err(), "everything queued was taken");
        // In order: the re-sent 5, the SimLost (which stops the search), then 6 and 7.
        let first = mailbox.pop().expect("kept");
        let (m, skipped) = mailbox.newest(first, || rx.try_recv().ok());
        assert_eq!((tick_of(&m), skipped), (Some(5), 0));
        assert!(matches!(mailbox.pop(), Some(Inbound::SimLost)));
        let next = mailbox.pop().expect("kept");
        let (m, skipped) = mailbox.newest(next, || rx.try_recv().ok());
        assert_eq!((tick_of(&m), skipped), (Some(7), 1));
        assert!(mailbox.pop().is_none());
        // A re-send of the tick taken is passed over without counting.
        for m in [state(8), state(8)] {
            tx.send(m).expect("send");
        }
        let first = rx.recv().expect("a message");
        let (m, skipped) = mailbox.newest(first, || rx.try_recv().ok());
        assert_eq!((tick_of(&m), skipped), (Some(8), 0));
        // Tick 8 answered slowly: the sim re-sent it, then stepped to 9. The copy of 8
        // ahead of 9 is not a tick passed over (it was answered).
        for m in [state(8), state(9)] {
            tx.send(m).expect("send");
        }
        let first = rx.recv().expect("a message");
        let (m, skipped) = mailbox.newest(first, || rx.try_recv().ok());
        assert_eq!((tick_of(&m), skipped), (Some(9), 0));
    }

    /// A message other than a state is never replaced, and nothing is taken behind it.
    #[test]
    fn other_messages_are_handled_as_they_come() {
        let (tx, rx) = channel();
        tx.send(state(2)).expect("send");
        let mut mailbox = Mailbox::new();
        let (m, skipped) = mailbox.newest(Inbound::SimLost, || rx.try_recv().ok());
        assert!(matches!(m, Inbound::SimLost));
        assert_eq!(skipped, 0);
        assert!(matches!(rx.try_recv(), Ok(Inbound::State(s)) if s.tick == 2));
    }
}
