//! The sim node: [`SimCore`] in a loop, fed from Zenoh and paced by a clock.
//!
//! Lifecycle: [`SimNode::new`] builds the world from config (no I/O); [`SimNode::run`]
//! declares publishers, subscribers, the control queryable and the liveliness token on
//! the session it is handed, loops until the shutdown signal, then undeclares
//! everything (dropping the declarations) before returning.
//!
//! After each tick's state and distances, the node publishes a `NodeStatus` on
//! `status/sim` with the step's compute time (physics plus distance queries).
//!
//! Zenoh callbacks only move received samples and queries into one channel; the loop
//! thread owns all state, so nothing received can block or race the physics.
//!
//! Clocks: in realtime mode tick `k` is due at `t0 + k dt` (absolute deadlines, no
//! drift); a tick that starts more than one period late is an overrun: counted, reported
//! (at most one event a second, carrying the total) and the schedule moves on from now
//! instead of bursting to catch up. In lockstep mode the next tick starts once every
//! participant has answered the current one, or after the timeout (a miss); while it
//! waits, the loop republishes the current tick every 100 ms so a participant that joined
//! late can still answer it. The participants: the active command source (its
//! JointTarget for the tick), the scenario driver's obstacles (updates tagged for the
//! next tick) and `sim.lockstep.participants` (their NodeStatus for the tick).

use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, ControlRequest, NodeStatus, SimEventKind, decode, encode, encode_into, keys,
};
use zenarm_model::Robot;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use crate::core::{ControlOutcome, SimCore};

pub use zenarm_runtime::NodeError;

enum Inbound {
    Command {
        source: String,
        payload: Vec<u8>,
    },
    Obstacle {
        id: String,
        payload: Option<Vec<u8>>,
    },
    Control(Query),
    /// A lockstep participant's status.
    Status {
        node: String,
        payload: Vec<u8>,
    },
    /// A lockstep participant's liveliness token came (true) or went (false).
    Participant {
        node: String,
        alive: bool,
    },
}

/// How long lockstep waits before republishing the current tick.
const REPUBLISH: Duration = Duration::from_millis(100);

/// The sim node, built and ready to run.
#[derive(Debug)]
pub struct SimNode {
    core: SimCore,
    robot: String,
    rate_hz: f64,
    lockstep_timeout: Duration,
    participants: Vec<String>,
}

impl SimNode {
    /// Builds the node from the config (loads the robot and builds the world; no I/O
    /// besides reading the robot's files).
    pub fn new(config: &Config) -> Result<Self, NodeError> {
        let robot = Robot::from_config(config)?;
        let core =
            SimCore::new(robot, &config.sim, &config.robot.home).map_err(|e| NodeError::Build {
                node: "sim",
                source: Box::new(e),
            })?;
        Ok(Self {
            core,
            robot: config.robot.name.clone(),
            rate_hz: config.sim.rate_hz,
            lockstep_timeout: Duration::from_secs_f64(config.sim.lockstep.timeout_s),
            participants: config.sim.lockstep.participants.clone(),
        })
    }

    /// Runs on `session` until `shutdown` is triggered.
    pub fn run(mut self, session: &zenoh::Session, shutdown: &Shutdown) -> Result<(), NodeError> {
        let robot = self.robot.clone();
        let (tx, rx) = channel::<Inbound>();

        // In lockstep every subscriber gets every tick (the run waits for its participants
        // anyway, so a slow recorder or viewer may hold it up rather than lose a tick); in
        // realtime the sim never waits for anyone, and a subscriber that cannot keep up
        // loses samples (Zenoh's default for data).
        let congestion = match self.core.mode() {
            TimeMode::Lockstep => CongestionControl::Block,
            TimeMode::Realtime => CongestionControl::Drop,
        };
        let state_pub = session
            .declare_publisher(keys::state(&robot)?)
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the state publisher"))?;
        let distances_pub = session
            .declare_publisher(keys::distances(&robot)?)
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the distances publisher"))?;
        let events_pub = session
            .declare_publisher(keys::events(&robot)?)
            .congestion_control(congestion)
            .wait()
            .map_err(NodeError::zenoh("declare the events publisher"))?;
        let status_pub = session
            .declare_publisher(keys::status(&robot, "sim")?)
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the status publisher"))?;

        let cmd_tx = tx.clone();
        let cmd_robot = robot.clone();
        let _cmd_sub = session
            .declare_subscriber(keys::cmd_all(&robot)?)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let source = keys::cmd_source(&cmd_robot, key).unwrap_or_else(|| keys_tail(key));
                let _ = cmd_tx.send(Inbound::Command {
                    source: source.to_owned(),
                    payload: sample.payload().to_bytes().into_owned(),
                });
            })
            .wait()
            .map_err(NodeError::zenoh("declare the command subscriber"))?;
        let obstacle_tx = tx.clone();
        let _obstacle_sub = session
            .declare_subscriber(keys::obstacles_all(&robot)?)
            .callback(move |sample| {
                let payload = match sample.kind() {
                    SampleKind::Put => Some(sample.payload().to_bytes().into_owned()),
                    SampleKind::Delete => None,
                };
                let _ = obstacle_tx.send(Inbound::Obstacle {
                    id: keys_tail(sample.key_expr().as_str()).to_owned(),
                    payload,
                });
            })
            .wait()
            .map_err(NodeError::zenoh("declare the obstacle subscriber"))?;
        // Lockstep participants' statuses: their answer to each tick.
        let mut _participant_subs = Vec::new();
        let mut _participant_alive = Vec::new();
        if self.core.mode() == TimeMode::Lockstep {
            for node in &self.participants {
                let status_tx = tx.clone();
                let name = node.clone();
                _participant_subs.push(
                    session
                        .declare_subscriber(keys::status(&robot, node)?)
                        .callback(move |sample| {
                            let _ = status_tx.send(Inbound::Status {
                                node: name.clone(),
                                payload: sample.payload().to_bytes().into_owned(),
                            });
                        })
                        .wait()
                        .map_err(NodeError::zenoh(
                            "declare a participant's status subscriber",
                        ))?,
                );
                let alive_tx = tx.clone();
                let name = node.clone();
                _participant_alive.push(
                    session
                        .liveliness()
                        .declare_subscriber(keys::alive(&robot, node)?)
                        .history(true)
                        .callback(move |sample| {
                            let _ = alive_tx.send(Inbound::Participant {
                                node: name.clone(),
                                alive: sample.kind() == SampleKind::Put,
                            });
                        })
                        .wait()
                        .map_err(NodeError::zenoh(
                            "declare a participant's liveliness subscriber",
                        ))?,
                );
            }
        }
        let control_tx = tx;
        let _control = session
            .declare_queryable(keys::control(&robot)?)
            .callback(move |query| {
                let _ = control_tx.send(Inbound::Control(query));
            })
            .wait()
            .map_err(NodeError::zenoh("declare the control queryable"))?;
        let _alive = session
            .liveliness()
            .declare_token(keys::alive(&robot, "sim")?)
            .wait()
            .map_err(NodeError::zenoh("declare the liveliness token"))?;
        tracing::info!(robot = %robot, mode = ?self.core.mode(), rate_hz = self.rate_hz, "sim node running");

        let mut out = Outputs {
            state: state_pub,
            distances: distances_pub,
            events: events_pub,
            status: status_pub,
            buffer: Vec::with_capacity(4096),
            control_key: keys::control(&robot)?,
            waiting_steps: Vec::new(),
        };
        out.publish_tick(&mut self.core);
        match self.core.mode() {
            TimeMode::Realtime => self.run_realtime(&rx, &mut out, shutdown),
            TimeMode::Lockstep => self.run_lockstep(&rx, &mut out, shutdown),
        }
        tracing::info!(tick = self.core.tick(), "sim node stopping");
        Ok(())
    }

    /// Runs the node on a thread of its own (named "sim") until `shutdown`, then closes
    /// `session`; the thread returns what `run` and the close returned.
    pub fn spawn(
        self,
        session: zenoh::Session,
        shutdown: Shutdown,
    ) -> std::io::Result<std::thread::JoinHandle<Result<(), NodeError>>> {
        let name: String = "sim".into();
        zenarm_runtime::spawn_node(&name, session, shutdown, move |session, shutdown| {
            self.run(session, shutdown)
        })
    }

    fn run_realtime(&mut self, rx: &Receiver<Inbound>, out: &mut Outputs, shutdown: &Shutdown) {
        let period = Duration::from_secs_f64(1.0 / self.rate_hz);
        let mut origin = Instant::now();
        let mut ticks_since_origin: u32 = 0;
        let mut overruns: u64 = 0;
        let mut last_overrun_report: Option<Instant> = None;
        while !shutdown.is_triggered() {
            if !self.core.may_step() {
                self.serve_until(rx, out, Instant::now() + Duration::from_millis(20));
                origin = Instant::now();
                ticks_since_origin = 0;
                continue;
            }
            let deadline = origin + period * (ticks_since_origin + 1);
            self.serve_until(rx, out, deadline);
            if !self.core.may_step() {
                continue; // paused while waiting
            }
            let now = Instant::now();
            let late = now.saturating_duration_since(deadline);
            if late > period {
                overruns += 1;
                if last_overrun_report
                    .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
                {
                    last_overrun_report = Some(now);
                    self.core.push_event(SimEventKind::Overrun {
                        total: overruns,
                        late_s: late.as_secs_f64(),
                    });
                }
                origin = now;
                ticks_since_origin = 0;
            } else {
                ticks_since_origin += 1;
            }
            let started = Instant::now();
            self.core.step();
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            out.publish_tick(&mut self.core);
            out.publish_status(&self.core, compute_us);
        }
    }

    fn run_lockstep(&mut self, rx: &Receiver<Inbound>, out: &mut Outputs, shutdown: &Shutdown) {
        let mut waiting_since = Instant::now();
        let mut last_publish = Instant::now();
        while !shutdown.is_triggered() {
            if !self.core.may_step() {
                self.serve_until(rx, out, Instant::now() + Duration::from_millis(20));
                waiting_since = Instant::now();
                continue;
            }
            if !self.core.lockstep_answered() {
                let now = Instant::now();
                if now.duration_since(waiting_since) < self.lockstep_timeout {
                    let until =
                        (last_publish + REPUBLISH).min(waiting_since + self.lockstep_timeout);
                    self.serve_one(rx, out, until);
                    if Instant::now() >= last_publish + REPUBLISH && !self.core.lockstep_answered()
                    {
                        out.publish_state_only(&self.core);
                        last_publish = Instant::now();
                    }
                    continue;
                }
                self.core.record_lockstep_miss();
            }
            let started = Instant::now();
            self.core.step();
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            out.publish_tick(&mut self.core);
            out.publish_status(&self.core, compute_us);
            waiting_since = Instant::now();
            last_publish = waiting_since;
        }
    }

    /// Handles inbound messages until `deadline`.
    fn serve_until(&mut self, rx: &Receiver<Inbound>, out: &mut Outputs, deadline: Instant) {
        while self.serve_one(rx, out, deadline) {}
    }

    /// Handles at most one inbound message, waiting until `deadline`; returns whether one
    /// was handled (false on timeout).
    fn serve_one(&mut self, rx: &Receiver<Inbound>, out: &mut Outputs, deadline: Instant) -> bool {
        let wait = deadline.saturating_duration_since(Instant::now());
        let message = match rx.recv_timeout(wait) {
            Ok(message) => message,
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => return false,
        };
        match message {
            Inbound::Command { source, payload } => self.core.handle_command(&source, &payload),
            Inbound::Obstacle { id, payload } => self.core.handle_obstacle(&id, payload.as_deref()),
            Inbound::Status { node, payload } => self.core.handle_status(&node, &payload),
            Inbound::Participant { node, alive } => {
                if alive {
                    tracing::info!(%node, "lockstep participant present");
                } else {
                    tracing::warn!(%node, "lockstep participant gone: not waiting for it");
                }
                self.core.participant_alive(&node, alive);
            }
            Inbound::Control(query) => {
                let payload = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let outcome = match decode::<ControlRequest>(&payload) {
                    Ok(request) => {
                        let is_reset = matches!(request, ControlRequest::Reset { .. });
                        let outcome = self.core.handle_control(request);
                        if is_reset {
                            out.publish_tick(&mut self.core);
                        }
                        outcome
                    }
                    Err(e) => ControlOutcome::Reply(ControlReply::Refused {
                        detail: format!("bad control request: {e}"),
                    }),
                };
                match outcome {
                    ControlOutcome::Reply(reply) => out.reply(&query, &reply),
                    ControlOutcome::ReplyAtTick(tick) => out.waiting_steps.push((query, tick)),
                }
            }
        }
        out.flush_events(&mut self.core);
        true
    }
}

/// The last chunk of a key (what a wildcard matched), for error messages.
fn keys_tail(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}

struct Outputs {
    state: zenoh::pubsub::Publisher<'static>,
    distances: zenoh::pubsub::Publisher<'static>,
    events: zenoh::pubsub::Publisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    buffer: Vec<u8>,
    control_key: String,
    waiting_steps: Vec<(Query, u64)>,
}

impl Outputs {
    fn publish_tick(&mut self, core: &mut SimCore) {
        self.publish_state_only(core);
        self.flush_events(core);
        let tick = core.tick();
        let mut i = 0;
        while i < self.waiting_steps.len() {
            if self.waiting_steps[i].1 <= tick {
                let (query, _) = self.waiting_steps.swap_remove(i);
                self.reply(&query, &ControlReply::Done { tick });
            } else {
                i += 1;
            }
        }
    }

    fn publish_state_only(&mut self, core: &SimCore) {
        encode_into(core.state(), &mut self.buffer);
        if let Err(e) = self.state.put(self.buffer.as_slice()).wait() {
            tracing::warn!("cannot publish the joint state: {e}");
        }
        encode_into(core.distances(), &mut self.buffer);
        if let Err(e) = self.distances.put(self.buffer.as_slice()).wait() {
            tracing::warn!("cannot publish distances: {e}");
        }
    }

    /// The tick's [`NodeStatus`] on `status/sim`: what the step (physics and distance
    /// queries) cost, after the tick's state is out so it never delays a controller.
    fn publish_status(&mut self, core: &SimCore, compute_us: f64) {
        let status = NodeStatus {
            compute_us,
            min_distance_m: core.distances().min_distance(),
            ..NodeStatus::nominal(core.tick())
        };
        encode_into(&status, &mut self.buffer);
        if let Err(e) = self.status.put(self.buffer.as_slice()).wait() {
            tracing::warn!("cannot publish the status: {e}");
        }
    }

    fn flush_events(&mut self, core: &mut SimCore) {
        for event in core.take_events() {
            tracing::debug!(?event, "sim event");
            if let Err(e) = self.events.put(encode(&event)).wait() {
                tracing::warn!("cannot publish an event: {e}");
            }
        }
    }

    fn reply(&self, query: &Query, reply: &ControlReply) {
        if let Err(e) = query.reply(self.control_key.as_str(), encode(reply)).wait() {
            tracing::warn!("cannot answer a control request: {e}");
        }
    }
}
