//! The optimizer node's logic without Zenoh: what arrives (states, plan requests, the
//! sim's loss, a world snapshot asked for) goes in as values, and each comes out as what
//! to publish. The node (`node.rs`) feeds it from Zenoh, performs the `Snapshot` query
//! it asks for and publishes its outputs; tests drive it directly with scripted inputs.
//!
//! [`OptimizerCore`] joins the two cores: [`ServingCore`] (plan requests, a plan being
//! played) and, with `optimizer.mpc_task` set, [`TrackingCore`] (MPC), which answers
//! the states whenever no plan is being played (and again once a plan has ended). The
//! clock is the sim's: every state carries its tick and sim time; the node measures how
//! long each call took and fills `compute_us` and `solve_time_s` ([`Output`]).
//!
//! [`Mailbox`] holds the rule for a node that fell behind: a state with newer states
//! queued behind it is passed over and the newest one is answered.

use std::collections::VecDeque;

use zenarm_config::Config;
use zenarm_messages::{JointState, NodeStatus, Trajectory, WorldSnapshot};
use zenarm_model::Robot;

use crate::mpc::{Mpc, MpcSettings};
use crate::serving::{Playing, Served, ServingCore};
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
    /// Reply to a plan request (with `timed`, `solve_time_s` set to how long the call
    /// that returned it took).
    Reply {
        /// The request's handle.
        to: Q,
        /// The answer.
        trajectory: Trajectory,
        /// Whether `solve_time_s` is to be measured.
        timed: bool,
    },
    /// Query the sim's world (`Snapshot`) and hand the answer to
    /// [`OptimizerCore::snapshot`] before anything else; it returns the output of the
    /// message that asked.
    NeedSnapshot,
}

/// Who waits for a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Awaiting {
    Tracking,
    Plan,
}

/// The optimizer's state between messages.
#[derive(Debug)]
pub struct OptimizerCore<Q> {
    serving: ServingCore<Q>,
    tracking: Option<TrackingCore>,
    awaiting: Option<Awaiting>,
}

impl<Q> OptimizerCore<Q> {
    /// The cores for `robot` under `config` (the sim's rate, the optimizer's MPC task,
    /// re-plan period and safety distance).
    pub fn new(robot: Robot, config: &Config) -> Self {
        let o = &config.optimizer;
        let dt = 1.0 / config.sim.rate_hz;
        let tracking = o.mpc_task.clone().map(|task| {
            let mpc = Mpc::new(
                robot.clone(),
                MpcSettings {
                    safety_distance_m: o.mpc_safety_distance_m,
                    ..MpcSettings::default()
                },
            );
            TrackingCore::new(mpc, task, o.mpc_replan_ticks, dt)
        });
        Self {
            serving: ServingCore::new(robot, dt),
            tracking,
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
                Output::Status(NodeStatus::idle(
                    0,
                    "the sim is gone (its liveliness token was dropped)",
                ))
            }
            Inbound::Plan { payload, reply_to } => {
                let served = self.serving.request(&payload, reply_to);
                self.served(served)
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
            Some(Awaiting::Plan) => self
                .serving
                .snapshot(world)
                .map_or(Output::Nothing, |served| self.served(served)),
            None => Output::Nothing,
        }
    }

    fn served(&mut self, served: Served<Q>) -> Output<Q> {
        match served {
            Served::Reply {
                to,
                trajectory,
                timed,
            } => Output::Reply {
                to,
                trajectory,
                timed,
            },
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
}

impl<Q> Default for Mailbox<Q> {
    fn default() -> Self {
        Self {
            pending: VecDeque::new(),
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
    /// over. For a state with nothing kept back: the newest of it and the states queued
    /// right behind it (`more` yields what is queued, without waiting). A state with
    /// newer ones waiting is stale (the sim moved on while the node was busy, a re-plan
    /// longer than a tick), and answering it would put the node further behind. The
    /// first other message met stops the search and is kept back, so that messages keep
    /// their order. Any other message comes back as it is.
    pub fn newest(
        &mut self,
        message: Inbound<Q>,
        mut more: impl FnMut() -> Option<Inbound<Q>>,
    ) -> (Inbound<Q>, usize) {
        let Inbound::State(mut state) = message else {
            return (message, 0);
        };
        if !self.pending.is_empty() {
            return (Inbound::State(state), 0);
        }
        let mut skipped = 0;
        while let Some(next) = more() {
            match next {
                Inbound::State(newer) => {
                    state = newer;
                    skipped += 1;
                }
                other => {
                    self.pending.push_back(other);
                    break;
                }
            }
        }
        (Inbound::State(state), skipped)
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
