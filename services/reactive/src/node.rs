//! The reactive node: [`Controller`] run on every sim tick.
//!
//! Lifecycle: [`ReactiveNode::new`] builds the controller from config (no I/O);
//! [`ReactiveNode::run`] declares the subscribers (`sim/state`, `sim/distances`,
//! `reactive/goal`), the publishers (`cmd/<source>`, `status/<source>`) and the
//! liveliness token `alive/<source>` on the session it is handed, answers ticks until the
//! shutdown signal, then drops every declaration.
//!
//! Each tick N, once both its JointState and its Distances are in, the node computes the
//! target for the step N -> N+1 and publishes it tagged with N (in lockstep the sim waits
//! for it), then a [`NodeStatus`] with the compute time. The goal is, in order: the last
//! [`FlangeGoal`] a client sent, else the configured task at `(N+1) dt`, else the flange
//! position of the first state (hold). A tick seen again (the lockstep sim republishes
//! an unanswered tick every 100 ms) gets the same answer again; a tick that goes back
//! means the sim was reset and the controller starts over. When the sim's liveliness
//! token goes away, or no state comes for `state_timeout_s`, the node stops answering,
//! says so in an `Idle` status and forgets its reference; a new sim is picked up with its
//! first state.

use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use zenarm_config::Config;
use zenarm_config::scenario::Task;
use zenarm_messages::{
    Distances, FlangeGoal, JointState, NodeCondition, NodeStatus, decode, encode, keys,
};
use zenarm_model::Robot;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::{Condition, Controller, FlangeTarget};

pub use zenarm_runtime::NodeError;

enum Inbound {
    State(JointState),
    Distances(Distances),
    Goal(FlangeGoal),
    /// The sim's liveliness token appeared (`true`) or went away (`false`).
    Sim(bool),
}

/// The reactive node, built and ready to run.
#[derive(Debug)]
pub struct ReactiveNode {
    controller: Controller,
    robot: String,
    source: String,
    task: Option<Task>,
    dt: f64,
    state_timeout: Duration,
}

impl ReactiveNode {
    /// Builds the node from the config: the robot model and the `[reactive]` strategy.
    pub fn new(config: &Config) -> Result<Self, NodeError> {
        let robot = Robot::from_config(config)?;
        let dt = 1.0 / config.sim.rate_hz;
        let controller = Controller::new(robot, &config.reactive, &config.robot.home, dt);
        Ok(Self {
            controller,
            robot: config.robot.name.clone(),
            source: config.reactive.source.clone(),
            task: config.reactive.task.clone(),
            dt,
            state_timeout: Duration::from_secs_f64(config.reactive.state_timeout_s),
        })
    }

    /// The command source this node publishes under.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Runs on `session` until `shutdown` is triggered.
    pub fn run(mut self, session: &zenoh::Session, shutdown: &Shutdown) -> Result<(), NodeError> {
        let robot = self.robot.clone();
        let (tx, rx) = channel::<Inbound>();
        let cmd = session
            .declare_publisher(keys::cmd(&robot, &self.source)?)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the cmd publisher"))?;
        let status = session
            .declare_publisher(keys::status(&robot, &self.source)?)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the status publisher"))?;
        let state_tx = tx.clone();
        let _states = session
            .declare_subscriber(keys::state(&robot)?)
            .callback(move |sample| match decode(&sample.payload().to_bytes()) {
                Ok(state) => drop(state_tx.send(Inbound::State(state))),
                Err(e) => tracing::debug!("skipping a bad joint state: {e}"),
            })
            .wait()
            .map_err(NodeError::zenoh("declare the state subscriber"))?;
        let distances_tx = tx.clone();
        let _distances = session
            .declare_subscriber(keys::distances(&robot)?)
            .callback(move |sample| match decode(&sample.payload().to_bytes()) {
                Ok(d) => drop(distances_tx.send(Inbound::Distances(d))),
                Err(e) => tracing::debug!("skipping bad distances: {e}"),
            })
            .wait()
            .map_err(NodeError::zenoh("declare the distances subscriber"))?;
        let sim_tx = tx.clone();
        let _sim_alive = session
            .liveliness()
            .declare_subscriber(keys::alive(&robot, "sim")?)
            .callback(move |sample| {
                let _ = sim_tx.send(Inbound::Sim(sample.kind() == SampleKind::Put));
            })
            .wait()
            .map_err(NodeError::zenoh("declare the alive subscriber"))?;
        let goal_tx = tx;
        let _goals = session
            .declare_subscriber(keys::reactive_goal(&robot)?)
            .callback(move |sample| match decode(&sample.payload().to_bytes()) {
                Ok(goal) => drop(goal_tx.send(Inbound::Goal(goal))),
                Err(e) => tracing::warn!("ignoring a bad flange goal: {e}"),
            })
            .wait()
            .map_err(NodeError::zenoh("declare the reactive goal subscriber"))?;
        let _alive = session
            .liveliness()
            .declare_token(keys::alive(&robot, &self.source)?)
            .wait()
            .map_err(NodeError::zenoh("declare the liveliness token"))?;
        tracing::info!(
            robot = %robot,
            source = %self.source,
            strategy = self.controller.strategy().name(),
            "reactive node running"
        );

        let mut pending_state: Option<JointState> = None;
        let mut pending_distances: Option<Distances> = None;
        let mut goal: Option<FlangeGoal> = None;
        let mut hold: Option<Vector3<f64>> = None;
        let mut answered: Option<(u64, Vec<u8>)> = None;
        let mut last_state = Instant::now();
        let mut idle_reported = false;
        let publish = |publisher: &zenoh::pubsub::Publisher<'_>, bytes: Vec<u8>| {
            if let Err(e) = publisher.put(bytes).wait() {
                tracing::warn!("cannot publish: {e}");
            }
        };
        while !shutdown.is_triggered() {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(Inbound::State(s)) => {
                    last_state = Instant::now();
                    pending_state = Some(s);
                }
                Ok(Inbound::Distances(d)) => pending_distances = Some(d),
                Ok(Inbound::Goal(g)) => goal = Some(g),
                Ok(Inbound::Sim(true)) => tracing::info!("a sim is alive"),
                Ok(Inbound::Sim(false)) => {
                    // The sim is gone: stop, forget the reference, say so; a new sim is
                    // picked up with its first state (its tick starts over).
                    tracing::warn!("the sim's liveliness token went away; holding off");
                    self.controller.reset();
                    answered = None;
                    hold = None;
                    pending_state = None;
                    pending_distances = None;
                    idle_reported = true;
                    publish(
                        &status,
                        encode(&NodeStatus::idle(
                            0,
                            "the sim is gone (its liveliness token was dropped)",
                        )),
                    );
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if last_state.elapsed() > self.state_timeout && !idle_reported {
                idle_reported = true;
                self.controller.reset();
                answered = None;
                let tick = pending_state.as_ref().map_or(0, |s| s.tick);
                publish(
                    &status,
                    encode(&NodeStatus::idle(
                        tick,
                        format!(
                            "no joint state for {:.1} s: is the sim running?",
                            self.state_timeout.as_secs_f64()
                        ),
                    )),
                );
                tracing::warn!("no joint state for {:?}; holding off", self.state_timeout);
            }
            let (Some(s), Some(d)) = (&pending_state, &pending_distances) else {
                continue;
            };
            if s.tick != d.tick {
                continue;
            }
            let (state, distances) = match (pending_state.take(), pending_distances.take()) {
                (Some(s), Some(d)) => (s, d),
                _ => continue,
            };
            idle_reported = false;
            match &answered {
                Some((tick, bytes)) if *tick == state.tick => {
                    publish(&cmd, bytes.clone());
                    continue;
                }
                Some((tick, _)) if *tick > state.tick => {
                    tracing::info!(
                        from = tick,
                        to = state.tick,
                        "tick went back: starting over"
                    );
                    self.controller.reset();
                    hold = None;
                }
                _ => {}
            }
            let started = Instant::now();
            let t_next = (state.tick + 1) as f64 * self.dt;
            let target = match (&goal, &self.task) {
                (Some(g), _) => FlangeTarget {
                    position: Vector3::from(g.position),
                    velocity: Vector3::from(g.velocity),
                },
                (None, Some(task)) => FlangeTarget {
                    position: Vector3::from(task.target(t_next)),
                    velocity: Vector3::from(task.velocity(t_next)),
                },
                (None, None) => FlangeTarget {
                    position: *hold.get_or_insert(Vector3::from(state.flange.position)),
                    velocity: Vector3::zeros(),
                },
            };
            match self.controller.step(&state, &distances, &target) {
                Ok((joint_target, report)) => {
                    let bytes = encode(&joint_target);
                    // The tick's cost: goal, controller step and encoding; not the put.
                    let compute_us = started.elapsed().as_secs_f64() * 1e6;
                    publish(&cmd, bytes.clone());
                    answered = Some((state.tick, bytes));
                    let condition = match report.condition {
                        Condition::Nominal => NodeCondition::Nominal,
                        Condition::Fallback(detail) => NodeCondition::Fallback { detail },
                    };
                    publish(
                        &status,
                        encode(&NodeStatus {
                            tick: state.tick,
                            compute_us,
                            condition,
                            solver_iterations: report.iterations,
                            active_constraints: report.active_constraints,
                            min_distance_m: report.min_distance_m,
                        }),
                    );
                }
                Err(e) => tracing::warn!(tick = state.tick, "cannot answer the tick: {e}"),
            }
        }
        tracing::info!(source = %self.source, "reactive node stopping");
        Ok(())
    }

    /// Runs the node on a thread of its own (named after the source) until `shutdown`,
    /// then closes `session`.
    pub fn spawn(
        self,
        session: zenoh::Session,
        shutdown: Shutdown,
    ) -> std::io::Result<std::thread::JoinHandle<Result<(), NodeError>>> {
        let name: String = self.source.clone();
        zenarm_runtime::spawn_node(
            &name,
            session,
            shutdown,
            move |session, shutdown| self.run(session, shutdown),
        )
    }
}
