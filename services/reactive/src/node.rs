//! The reactive node: [`ReactiveCore`] fed from Zenoh.
//!
//! Lifecycle: [`ReactiveNode::new`] builds the core and its controller from config (no
//! I/O); [`ReactiveNode::run`] declares the subscribers (`sim/state`, `sim/distances`,
//! `reactive/goal`, the sim's liveliness `alive/sim`; in hybrid mode also
//! `optimizer/trajectory` and the planner's liveliness `alive/<reactive.hybrid.planner>`,
//! with the tokens already present), the publishers (`cmd/<source>`,
//! `status/<source>`) and the liveliness token `alive/<source>` on the session it is
//! handed, forwards every decoded input to the core with the time since it started,
//! publishes what the core returns until the shutdown signal, then drops every
//! declaration.
//!
//! What the core answers, and when (tick pairing, repeated and backward ticks, the goal,
//! the state timeout, the sim's loss), is documented in `core.rs`. The node measures the
//! compute time of each answer (the core's call: goal, controller step and encoding; not
//! the puts) and publishes the target on `cmd/<source>`, then the [`NodeStatus`] on
//! `status/<source>`. Zenoh callbacks only decode and move inputs into one channel; the
//! loop thread owns the core. Bad inputs are logged and skipped in the callbacks.

use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use zenarm_config::{Config, ReactiveStrategy};
use zenarm_messages::{NodeStatus, decode, encode, keys};
use zenarm_model::Robot;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::core::{Command, Inbound, ReactiveCore};

pub use zenarm_runtime::NodeError;

/// The reactive node, built and ready to run.
#[derive(Debug)]
pub struct ReactiveNode {
    core: ReactiveCore,
    robot: String,
    source: String,
    /// The hybrid planner's node name (followed in hybrid mode only).
    planner: String,
    /// How long to spin for the next state before blocking (`reactive.spin_us`).
    spin: Duration,
}

impl ReactiveNode {
    /// Builds the node from the config: the robot model and the `[reactive]` strategy.
    pub fn new(config: &Config) -> Result<Self, NodeError> {
        let robot = Robot::from_config(config)?;
        let dt = 1.0 / config.sim.rate_hz;
        let core = ReactiveCore::new(robot, &config.reactive, &config.robot.home, dt);
        Ok(Self {
            core,
            robot: config.robot.name.clone(),
            source: config.reactive.source.clone(),
            planner: config.reactive.hybrid.planner.clone(),
            spin: Duration::from_secs_f64(config.reactive.spin_us * 1e-6),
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
                let _ = sim_tx.send(match sample.kind() {
                    SampleKind::Put => Inbound::SimAlive,
                    SampleKind::Delete => Inbound::SimGone,
                });
            })
            .wait()
            .map_err(NodeError::zenoh("declare the alive subscriber"))?;
        // Hybrid: the planner's plans and its liveliness (with the tokens already
        // declared, so that a planner started first is seen).
        let (_plans, _planner_alive) = if self.core.strategy() == ReactiveStrategy::Hybrid {
            let plan_tx = tx.clone();
            let plans = session
                .declare_subscriber(keys::trajectory(&robot)?)
                .callback(move |sample| match decode(&sample.payload().to_bytes()) {
                    Ok(plan) => drop(plan_tx.send(Inbound::Plan(plan))),
                    Err(e) => tracing::warn!("ignoring a bad plan: {e}"),
                })
                .wait()
                .map_err(NodeError::zenoh("declare the trajectory subscriber"))?;
            let planner_tx = tx.clone();
            let alive = session
                .liveliness()
                .declare_subscriber(keys::alive(&robot, &self.planner)?)
                .history(true)
                .callback(move |sample| {
                    let _ = planner_tx.send(match sample.kind() {
                        SampleKind::Put => Inbound::PlannerAlive,
                        SampleKind::Delete => Inbound::PlannerGone,
                    });
                })
                .wait()
                .map_err(NodeError::zenoh("declare the planner's alive subscriber"))?;
            (Some(plans), Some(alive))
        } else {
            (None, None)
        };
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
            strategy = self.core.strategy().name(),
            "reactive node running"
        );

        let publish = |publisher: &zenoh::pubsub::Publisher<'_>, bytes: Vec<u8>| {
            if let Err(e) = publisher.put(bytes).wait() {
                tracing::warn!("cannot publish: {e}");
            }
        };
        let mut receiver = zenarm_runtime::SpinReceiver::new(self.spin);
        // The core's clock: time since the node started listening.
        let origin = Instant::now();
        while !shutdown.is_triggered() {
            // Spins only in lockstep (where the next state follows an answer within the
            // sim's step); in realtime states are a period apart and it blocks at once.
            let received = receiver.recv(&rx, Duration::from_millis(50));
            let started = Instant::now();
            let now = started.duration_since(origin);
            let out = match received {
                Ok(inbound) => self.core.handle(inbound, now),
                Err(RecvTimeoutError::Timeout) => self.core.poll(now),
                Err(RecvTimeoutError::Disconnected) => break,
            };
            // The tick's cost: the core's call (goal, controller step and encoding); not
            // the puts.
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            if let Some(idle) = out.idle {
                publish(&status, encode(&idle));
            }
            match out.command {
                Some(Command::Answer { target, status: s }) => {
                    publish(&cmd, target);
                    publish(&status, encode(&NodeStatus { compute_us, ..s }));
                }
                Some(Command::Repeat(target)) => publish(&cmd, target),
                None => {}
            }
        }
        tracing::info!(source = %self.source, "reactive node stopping");
        Ok(())
    }

    /// Runs the node on a thread of its own (named after the source) until `shutdown`,
    /// then closes `session` if it is the node's own (a shared one stays open).
    pub fn spawn(
        self,
        session: impl Into<zenarm_runtime::NodeSession>,
        shutdown: Shutdown,
    ) -> std::io::Result<std::thread::JoinHandle<Result<(), NodeError>>> {
        let name: String = self.source.clone();
        zenarm_runtime::spawn_node(&name, session, shutdown, move |session, shutdown| {
            self.run(session, shutdown)
        })
    }
}
