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
//! Zenoh callbacks only move received samples and queries into one bounded queue
//! ([`Inbox`]); the loop thread owns all state, so nothing received can block or race
//! the physics. The tick comes first: the loop handles inbound messages only until the
//! tick is due (never past it, however fast they arrive), the queue holds at most
//! [`INBOX_CAPACITY`] messages and drops the oldest beyond (counted, reported at most
//! once a second as `InputDropped`), a payload larger than any zenarm message is dropped
//! before it is copied, and in realtime a newer update of an obstacle replaces one still
//! queued (only the newest pose of an obstacle matters then; lockstep keeps every update,
//! each tagged for its tick). Rejected input is reported at most once per key per second
//! of sim time (`SimCore`). In realtime the replies to queries leave from a thread of
//! their own ([`Replier`]): Zenoh sends a reply with its query's congestion control,
//! `Block` for a plain `get`, so a reply into a backed-up link would otherwise hold the
//! tick.
//!
//! Clocks: in realtime mode tick `k` is due at `t0 + k dt` (absolute deadlines, no
//! drift), the thread sleeping until `sim.spin_us` before the deadline and spinning to
//! it (so the scheduler's wake-up latency is not the tick's), and the status carrying how
//! late each tick started (`wake_late_us`); a tick that starts more than one period late
//! is an overrun: counted, reported
//! (at most one event a second, carrying the total) and the schedule moves on from now
//! instead of bursting to catch up. In lockstep mode the next tick starts once every
//! participant has answered the current one, or after the timeout (a miss); while it
//! waits, the loop republishes the current tick every 100 ms so a participant that joined
//! late can still answer it. The participants: the active command source (its
//! JointTarget for the tick), the scenario driver's obstacles (updates tagged for the
//! next tick) and `sim.lockstep.participants` (their NodeStatus for the tick).

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, ControlRequest, JointTarget, NodeStatus, SimEventKind, decode, encode,
    encode_into, keys,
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
    /// Realtime: the newest update of obstacle `id`, kept in [`Queue::latest`].
    LatestObstacle {
        id: String,
    },
    /// Payloads on `cmd/<source>` that do not decode: the first, handed to the core as a
    /// command (for its event), and how many more arrived while it waited (counted).
    Garbage {
        source: String,
        payload: Vec<u8>,
        more: u64,
    },
    /// The place of `source`'s garbage in the fifo, kept in [`Queue::garbage`].
    QueuedGarbage {
        source: String,
    },
    Control(Query),
    /// A query on the read-only `sim/snapshot`.
    Snapshot(Query),
    /// A lockstep participant's status.
    Status {
        node: String,
        payload: Vec<u8>,
    },
    /// A node's liveliness token came (true) or went (false).
    Liveliness {
        node: String,
        alive: bool,
    },
}

impl Inbound {
    /// The queue name a dropped message is counted under.
    fn class(&self) -> usize {
        match self {
            Inbound::Command { .. } | Inbound::Garbage { .. } | Inbound::QueuedGarbage { .. } => 0,
            Inbound::Obstacle { .. } | Inbound::LatestObstacle { .. } => 1,
            Inbound::Control(_) | Inbound::Snapshot(_) => 2,
            Inbound::Status { .. } | Inbound::Liveliness { .. } => 3,
        }
    }
}

/// Most messages waiting in the sim's inbox; beyond it the oldest are dropped.
pub const INBOX_CAPACITY: usize = 4096;

/// The names of the drop counters, in `Inbound::class` order, then oversized payloads.
const DROP_CLASSES: [&str; 5] = ["commands", "obstacles", "control", "status", "oversized"];

#[derive(Default)]
struct Queue {
    fifo: VecDeque<Inbound>,
    /// Realtime: the newest payload of each obstacle with a [`Inbound::LatestObstacle`]
    /// in the fifo.
    latest: HashMap<String, Option<Vec<u8>>>,
    /// The first undecodable payload of each source with a
    /// [`Inbound::QueuedGarbage`] in the fifo, and how many more came.
    garbage: HashMap<String, (Vec<u8>, u64)>,
    dropped: [u64; 5],
}

/// Wakes the thread serving one or more inboxes when any of them gets a message: one
/// sim's inbox has a bell of its own; the sims that tick on one thread share one.
#[derive(Default)]
struct Bell {
    rung: Mutex<bool>,
    ready: Condvar,
}

impl Bell {
    fn ring(&self) {
        *self
            .rung
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = true;
        self.ready.notify_one();
    }

    /// Waits until the bell rang (since the last wait returned) or until `deadline`;
    /// false on timeout.
    fn wait(&self, deadline: Instant) -> bool {
        let mut rung = self
            .rung
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            if *rung {
                *rung = false;
                return true;
            }
            let wait = deadline.saturating_duration_since(Instant::now());
            if wait.is_zero() {
                return false;
            }
            rung = self
                .ready
                .wait_timeout(rung, wait)
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .0;
        }
    }
}

/// The bounded queue between Zenoh's callbacks and the sim's loop.
struct Inbox {
    queue: Mutex<Queue>,
    /// Rung after every push.
    bell: Arc<Bell>,
    /// Realtime: coalesce obstacle updates by id.
    coalesce_obstacles: bool,
}

impl Inbox {
    #[cfg(test)]
    fn new(coalesce_obstacles: bool) -> Arc<Self> {
        Self::with_bell(coalesce_obstacles, Arc::default())
    }

    fn with_bell(coalesce_obstacles: bool, bell: Arc<Bell>) -> Arc<Self> {
        Arc::new(Self {
            queue: Mutex::new(Queue::default()),
            bell,
            coalesce_obstacles,
        })
    }

    fn lock(&self) -> MutexGuard<'_, Queue> {
        // A panic while holding the lock leaves a consistent queue (every operation is a
        // push or a pop): keep using it.
        self.queue
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether a payload of `len` bytes may be queued at all (counted when not).
    fn fits(&self, len: usize) -> bool {
        if len <= zenarm_messages::MAX_MESSAGE_BYTES {
            return true;
        }
        self.lock().dropped[4] += 1;
        false
    }

    fn push(&self, message: Inbound) {
        let mut q = self.lock();
        let message = match message {
            // Undecodable commands (a flood of garbage on a controller's key) take one
            // place per source however many arrive, so they never push the valid
            // commands out of the queue.
            Inbound::Garbage {
                source,
                payload,
                more,
            } => {
                // The first one queued stays (its rejection is the one reported, as the
                // core reports the first of a key's rejections); the others are counted.
                if let Some((_, count)) = q.garbage.get_mut(&source) {
                    *count = count.saturating_add(more.saturating_add(1));
                    return;
                }
                q.garbage.insert(source.clone(), (payload, more));
                Inbound::QueuedGarbage { source }
            }
            Inbound::Obstacle { id, payload } if self.coalesce_obstacles => {
                if let Some(slot) = q.latest.get_mut(&id) {
                    *slot = payload;
                    return;
                }
                q.latest.insert(id.clone(), payload);
                Inbound::LatestObstacle { id }
            }
            other => other,
        };
        if q.fifo.len() >= INBOX_CAPACITY
            && let Some(old) = q.fifo.pop_front()
        {
            q.dropped[old.class()] += 1;
            match &old {
                Inbound::LatestObstacle { id } => {
                    q.latest.remove(id);
                }
                Inbound::QueuedGarbage { source } => {
                    if let Some((_, more)) = q.garbage.remove(source) {
                        q.dropped[0] = q.dropped[0].saturating_add(more);
                    }
                }
                _ => {}
            }
        }
        q.fifo.push_back(message);
        drop(q);
        self.bell.ring();
    }

    /// The oldest message, waiting for one until `deadline` (the inbox's bell its own).
    fn pop(&self, deadline: Instant) -> Option<Inbound> {
        loop {
            if let Some(message) = self.try_pop() {
                return Some(message);
            }
            if !self.bell.wait(deadline) {
                return self.try_pop();
            }
        }
    }

    /// The oldest message if there is one, without waiting.
    fn try_pop(&self) -> Option<Inbound> {
        Self::take(&mut self.lock())
    }

    /// Takes the oldest message out of the queue, turning placeholders into messages.
    fn take(q: &mut Queue) -> Option<Inbound> {
        Some(match q.fifo.pop_front()? {
            Inbound::LatestObstacle { id } => {
                let payload = q.latest.remove(&id).flatten();
                Inbound::Obstacle { id, payload }
            }
            Inbound::QueuedGarbage { source } => {
                let (payload, more) = q.garbage.remove(&source).unwrap_or_default();
                Inbound::Garbage {
                    source,
                    payload,
                    more,
                }
            }
            other => other,
        })
    }

    /// Drop totals so far, per class.
    fn dropped(&self) -> [u64; 5] {
        self.lock().dropped
    }
}

/// Most `Step` requests waiting for their ticks; more are refused.
pub const MAX_WAITING_STEPS: usize = 64;

/// How long lockstep waits before republishing the current tick.
const REPUBLISH: Duration = Duration::from_millis(100);

/// The sim node, built and ready to run.
#[derive(Debug)]
pub struct SimNode {
    core: SimCore,
    robot: String,
    rate_hz: f64,
    spin: Duration,
    realtime_priority: u8,
    lockstep_timeout: Duration,
    participants: Vec<String>,
}

/// What a sim node declared on its session, held while it runs (dropping it
/// undeclares everything).
struct Declarations {
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _alive: zenoh::liveliness::LivelinessToken,
}

/// A sim node attached to its session: its core, its inbox, its publishers and its
/// declarations.
struct Attached {
    node: SimNode,
    rx: Receiver,
    out: Outputs,
    _declarations: Declarations,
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
            spin: Duration::from_secs_f64(config.sim.spin_us * 1e-6),
            realtime_priority: config.sim.realtime_priority,
            lockstep_timeout: Duration::from_secs_f64(config.sim.lockstep.timeout_s),
            participants: config.sim.lockstep.participants.clone(),
        })
    }

    /// The robot the node simulates.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// Runs on `session` until `shutdown` is triggered.
    pub fn run(self, session: &zenoh::Session, shutdown: &Shutdown) -> Result<(), NodeError> {
        let mut sim = self.attach(session, Arc::default())?;
        match sim.node.core.mode() {
            TimeMode::Realtime => {
                let schedule = Schedule::of(&sim.node);
                let bell = sim.rx.inbox.bell.clone();
                let member = Member {
                    sim,
                    shutdown: shutdown.clone(),
                    session: None,
                    end: None,
                    failed: None,
                };
                // One sim alone: a panic in its tick is its thread's panic.
                match run_realtime(&schedule, vec![member], &bell) {
                    Some(Failure::Panic(panic)) => std::panic::resume_unwind(panic),
                    Some(Failure::Error(e)) => return Err(e),
                    None => {}
                }
            }
            TimeMode::Lockstep => {
                sim.run_lockstep(shutdown);
                tracing::info!(tick = sim.node.core.tick(), "sim node stopping");
            }
        }
        Ok(())
    }

    /// Runs the node on a thread of its own (named "sim") until `shutdown`, then closes
    /// `session` if it is the node's own (a shared one stays open); the thread returns
    /// what `run` and the close returned.
    pub fn spawn(
        self,
        session: impl Into<zenarm_runtime::NodeSession>,
        shutdown: Shutdown,
    ) -> std::io::Result<std::thread::JoinHandle<Result<(), NodeError>>> {
        let name: String = "sim".into();
        zenarm_runtime::spawn_node(&name, session, shutdown, move |session, shutdown| {
            self.run(session, shutdown)
        })
    }

    /// Runs several realtime sims (a fleet's, in one process: `sim.shared_thread`) on
    /// one stepping thread, named "sims", on one schedule: one wake-up per period ticks
    /// them all, one after the other. Each stays its own node to the outside (its keys,
    /// its liveliness, its inbox, its status, pausing on its own), stops when its
    /// `shutdown` is triggered, and ends alone: a panic in one sim's tick or message
    /// handling ends that sim (its declarations go, its session closes if its own) and
    /// the others tick on. Returns one handle per sim, in order, that finishes when that
    /// sim has ended, with what its `run` would have returned (a panic resumed).
    ///
    /// Every sim must be in realtime mode with the same `rate_hz`, `spin_us` and
    /// `realtime_priority` (the schedule's), else nothing starts and the error says which
    /// differs.
    pub fn spawn_shared(
        members: Vec<(SimNode, zenarm_runtime::NodeSession, Shutdown)>,
    ) -> Result<Vec<std::thread::JoinHandle<Result<(), NodeError>>>, NodeError> {
        let Some((first, _, _)) = members.first() else {
            return Ok(Vec::new());
        };
        let schedule = Schedule::of(first);
        for (node, _, _) in &members {
            let differs = if node.core.mode() != TimeMode::Realtime {
                Some("is not in realtime mode")
            } else if Schedule::of(node) != schedule {
                Some("has another rate_hz, spin_us or realtime_priority than the first")
            } else {
                None
            };
            if let Some(why) = differs {
                return Err(NodeError::Build {
                    node: "sim",
                    source: format!(
                        "robot {}'s sim {why}: it cannot share a stepping thread",
                        node.robot
                    )
                    .into(),
                });
            }
        }
        let bell = Arc::new(Bell::default());
        let mut handles = Vec::new();
        let mut pending = Vec::new();
        for (node, session, shutdown) in members {
            let (end, ended) = std::sync::mpsc::channel::<Failure>();
            let robot = node.robot.clone();
            handles.push(
                std::thread::Builder::new()
                    .name(format!("sim-{robot}"))
                    .spawn(move || match ended.recv() {
                        Ok(Failure::Error(e)) => Err(e),
                        Ok(Failure::Panic(panic)) => std::panic::resume_unwind(panic),
                        // The sender dropped without a word: the sim ended cleanly.
                        Err(_) => Ok(()),
                    })
                    .map_err(|e| NodeError::Build {
                        node: "sim",
                        source: Box::new(e),
                    })?,
            );
            pending.push((node, session, shutdown, end));
        }
        std::thread::Builder::new()
            .name("sims".into())
            .spawn(move || {
                let mut members = Vec::new();
                for (node, session, shutdown, end) in pending {
                    let robot = node.robot.clone();
                    match node.attach(session.session(), bell.clone()) {
                        Ok(sim) => members.push(Member {
                            sim,
                            shutdown,
                            session: Some(session),
                            end: Some(end),
                            failed: None,
                        }),
                        Err(e) => {
                            tracing::error!(%robot, "the sim cannot start: {e}");
                            // As a lone node's thread returns: its error, not the close's.
                            let _ = session.close();
                            let _ = end.send(Failure::Error(e));
                        }
                    }
                }
                // Every member has a handle: nothing comes back.
                let _ = run_realtime(&schedule, members, &bell);
            })
            .map_err(|e| NodeError::Build {
                node: "sim",
                source: Box::new(e),
            })?;
        Ok(handles)
    }

    /// Declares the node's publishers, subscribers, queryables and liveliness token on
    /// `session`, its inbox ringing `bell`, and publishes the first state.
    fn attach(self, session: &zenoh::Session, bell: Arc<Bell>) -> Result<Attached, NodeError> {
        let robot = self.robot.clone();
        let inbox = Inbox::with_bell(self.core.mode() == TimeMode::Realtime, bell);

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
        // Express as the tick's other streams: batched, an event could reach a
        // subscriber after the status of a later tick, and a scenario run takes the
        // events that came before its last tick's statuses.
        let events_pub = session
            .declare_publisher(keys::events(&robot)?)
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the events publisher"))?;
        let status_pub = session
            .declare_publisher(keys::status(&robot, "sim")?)
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the status publisher"))?;

        let mut subscribers = Vec::new();
        let cmd_inbox = inbox.clone();
        let cmd_robot = robot.clone();
        subscribers.push(
            session
                .declare_subscriber(keys::cmd_all(&robot)?)
                .callback(move |sample| {
                    if !cmd_inbox.fits(sample.payload().len()) {
                        return;
                    }
                    let key = sample.key_expr().as_str();
                    let source =
                        keys::cmd_source(&cmd_robot, key).unwrap_or_else(|| keys_tail(key));
                    let payload = sample.payload().to_bytes().into_owned();
                    let message = if decode::<JointTarget>(&payload).is_ok() {
                        Inbound::Command {
                            source: source.to_owned(),
                            payload,
                        }
                    } else {
                        Inbound::Garbage {
                            source: source.to_owned(),
                            payload,
                            more: 0,
                        }
                    };
                    cmd_inbox.push(message);
                })
                .wait()
                .map_err(NodeError::zenoh("declare the command subscriber"))?,
        );
        let obstacle_inbox = inbox.clone();
        subscribers.push(
            session
                .declare_subscriber(keys::obstacles_all(&robot)?)
                .callback(move |sample| {
                    if !obstacle_inbox.fits(sample.payload().len()) {
                        return;
                    }
                    let payload = match sample.kind() {
                        SampleKind::Put => Some(sample.payload().to_bytes().into_owned()),
                        SampleKind::Delete => None,
                    };
                    obstacle_inbox.push(Inbound::Obstacle {
                        id: keys_tail(sample.key_expr().as_str()).to_owned(),
                        payload,
                    });
                })
                .wait()
                .map_err(NodeError::zenoh("declare the obstacle subscriber"))?,
        );
        // Lockstep participants' statuses: their answer to each tick.
        if self.core.mode() == TimeMode::Lockstep {
            for node in &self.participants {
                let status_inbox = inbox.clone();
                let name = node.clone();
                subscribers.push(
                    session
                        .declare_subscriber(keys::status(&robot, node)?)
                        .callback(move |sample| {
                            if !status_inbox.fits(sample.payload().len()) {
                                return;
                            }
                            status_inbox.push(Inbound::Status {
                                node: name.clone(),
                                payload: sample.payload().to_bytes().into_owned(),
                            });
                        })
                        .wait()
                        .map_err(NodeError::zenoh(
                            "declare a participant's status subscriber",
                        ))?,
                );
            }
        }
        // Every node's liveliness: the lockstep participants', and the active source's
        // (whichever it is now or becomes), with the tokens already present.
        let alive_inbox = inbox.clone();
        let alive_robot = robot.clone();
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys::alive_all(&robot)?)
                .history(true)
                .callback(move |sample| {
                    let Some(node) = keys::alive_node(&alive_robot, sample.key_expr().as_str())
                    else {
                        return;
                    };
                    alive_inbox.push(Inbound::Liveliness {
                        node: node.to_owned(),
                        alive: sample.kind() == SampleKind::Put,
                    });
                })
                .wait()
                .map_err(NodeError::zenoh("declare the liveliness subscriber"))?,
        );
        let control_inbox = inbox.clone();
        let snapshot_inbox = inbox.clone();
        let queryables = vec![
            session
                .declare_queryable(keys::control(&robot)?)
                .callback(move |query| {
                    if query
                        .payload()
                        .is_some_and(|p| !control_inbox.fits(p.len()))
                    {
                        return;
                    }
                    control_inbox.push(Inbound::Control(query));
                })
                .wait()
                .map_err(NodeError::zenoh("declare the control queryable"))?,
            session
                .declare_queryable(keys::snapshot(&robot)?)
                .callback(move |query| snapshot_inbox.push(Inbound::Snapshot(query)))
                .wait()
                .map_err(NodeError::zenoh("declare the snapshot queryable"))?,
        ];
        let alive = session
            .liveliness()
            .declare_token(keys::alive(&robot, "sim")?)
            .wait()
            .map_err(NodeError::zenoh("declare the liveliness token"))?;
        tracing::info!(robot = %robot, mode = ?self.core.mode(), rate_hz = self.rate_hz, "sim node running");

        let replier = match self.core.mode() {
            TimeMode::Realtime => Some(Replier::spawn().map_err(|e| NodeError::Build {
                node: "sim",
                source: Box::new(e),
            })?),
            TimeMode::Lockstep => None,
        };
        let mut out = Outputs {
            state: state_pub,
            distances: distances_pub,
            events: events_pub,
            status: status_pub,
            buffer: Vec::with_capacity(4096),
            control_key: keys::control(&robot)?,
            snapshot_key: keys::snapshot(&robot)?,
            waiting_steps: Vec::new(),
            replier,
        };
        let mut node = self;
        out.publish_tick(&mut node.core);
        Ok(Attached {
            node,
            rx: Receiver {
                inbox,
                reported: [0; 5],
                last_report: None,
            },
            out,
            _declarations: Declarations {
                _subscribers: subscribers,
                _queryables: queryables,
                _alive: alive,
            },
        })
    }
}

/// The realtime schedule of a stepping thread: its period, the spin before each
/// deadline and its priority.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Schedule {
    period: Duration,
    spin: Duration,
    priority: u8,
}

impl Schedule {
    fn of(node: &SimNode) -> Self {
        Self {
            period: Duration::from_secs_f64(1.0 / node.rate_hz),
            spin: node.spin,
            priority: node.realtime_priority,
        }
    }
}

/// Why a sim on a shared stepping thread ended before its shutdown.
enum Failure {
    Error(NodeError),
    Panic(Box<dyn std::any::Any + Send>),
}

/// One sim on a realtime stepping thread.
struct Member {
    sim: Attached,
    shutdown: Shutdown,
    /// A shared thread's sim: its session (closed at its end if its own)...
    session: Option<zenarm_runtime::NodeSession>,
    /// ...and where its end is told (dropped without a word: a clean end).
    end: Option<std::sync::mpsc::Sender<Failure>>,
    /// Set when its tick or a message's handling panicked: it leaves the thread.
    failed: Option<Failure>,
}

impl Member {
    /// Runs `work` on the sim unless it already failed; a panic fails it.
    fn guarded(&mut self, work: impl FnOnce(&mut Attached)) {
        let Member { sim, failed, .. } = self;
        if guarded(failed, || work(sim)) {
            tracing::error!(robot = %self.sim.node.robot, "the sim panicked: it stops (the other sims of its thread tick on)");
        }
    }

    /// Ends the sim: undeclares everything and closes its own session. Its failure, if
    /// any (a panic, or the close's error), goes to its handle; a sim without one (alone
    /// on its thread) returns it.
    fn finish(self) -> Option<Failure> {
        let Member {
            sim,
            session,
            end,
            failed,
            ..
        } = self;
        tracing::info!(robot = %sim.node.robot, tick = sim.node.core.tick(), "sim node stopping");
        drop(sim);
        let closed = session.map_or(Ok(()), zenarm_runtime::NodeSession::close);
        let failure = failed.or(closed.err().map(Failure::Error));
        match (end, failure) {
            (Some(end), Some(failure)) => {
                let _ = end.send(failure);
                None
            }
            (_, failure) => failure,
        }
    }
}

/// Runs `work` unless `failed` is set; a panic in it sets `failed` and returns true. What
/// a sim on a stepping thread does goes through here, so that its panic ends it alone.
fn guarded(failed: &mut Option<Failure>, work: impl FnOnce()) -> bool {
    if failed.is_some() {
        return false;
    }
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)) {
        Ok(()) => false,
        Err(panic) => {
            *failed = Some(Failure::Panic(panic));
            true
        }
    }
}

/// Ends and removes the members whose shutdown was triggered or that failed; returns
/// the failure of one without a handle (a sim alone on its thread), if any.
fn retire(members: &mut Vec<Member>) -> Option<Failure> {
    let mut unhandled = None;
    let mut i = 0;
    while i < members.len() {
        if members[i].failed.is_some() || members[i].shutdown.is_triggered() {
            unhandled = unhandled.or(members.remove(i).finish());
        } else {
            i += 1;
        }
    }
    unhandled
}

/// Ticks `members` on `schedule` until every one has ended: tick `k` of the thread is
/// due at `t0 + k dt` (absolute deadlines); until `spin` before each deadline the thread
/// sleeps, serving the members' inbound messages, then spins to it, then steps each
/// member that may step, one after the other, then publishes each one's tick. A tick
/// that starts more than one period late is an overrun of every member: counted,
/// reported (at most one event a second), and the schedule moves on from now. While no
/// member may step (all paused), the thread only serves messages. Returns the failure of
/// a member without a handle (a sim alone on its thread), for its caller.
fn run_realtime(schedule: &Schedule, mut members: Vec<Member>, bell: &Bell) -> Option<Failure> {
    let period = schedule.period;
    if schedule.priority > 0 {
        match realtime_policy(schedule.priority) {
            Ok(()) => tracing::info!(
                priority = schedule.priority,
                "the stepping thread runs under SCHED_FIFO"
            ),
            Err(e) => tracing::warn!(
                priority = schedule.priority,
                "cannot run the stepping thread under SCHED_FIFO ({e}; it needs root, \
                 CAP_SYS_NICE or an rtprio limit): it runs at normal priority"
            ),
        }
    }
    let mut origin = Instant::now();
    let mut ticks_since_origin: u32 = 0;
    let mut overruns: u64 = 0;
    let mut last_overrun_report: Option<Instant> = None;
    // Each member's step this period: (compute_us, wake_late_us), None if it did not step.
    let mut stepped: Vec<Option<(f64, f64)>> = Vec::with_capacity(members.len());
    let mut unhandled = None;
    loop {
        unhandled = unhandled.or(retire(&mut members));
        if members.is_empty() {
            return unhandled;
        }
        if !members.iter().any(|m| m.sim.node.core.may_step()) {
            // All paused: serve what comes until one may step again (a Resume or Step
            // acts at once), at least every 20 ms back to see who stopped.
            serve_while(
                &mut members,
                bell,
                Instant::now() + Duration::from_millis(20),
                |members| !members.iter().any(|m| m.sim.node.core.may_step()),
            );
            origin = Instant::now();
            ticks_since_origin = 0;
            continue;
        }
        let deadline = origin + period * (ticks_since_origin + 1);
        // Sleep (handling messages) until shortly before the deadline, then spin to it:
        // the scheduler's wake-up latency lands in the spin, not in the tick.
        serve_until(
            &mut members,
            bell,
            deadline.checked_sub(schedule.spin).unwrap_or(deadline),
        );
        spin_until(&mut members, deadline);
        let now = Instant::now();
        let late = now.saturating_duration_since(deadline);
        let overrun = late > period;
        if overrun {
            overruns += 1;
            origin = now;
            ticks_since_origin = 0;
        } else {
            ticks_since_origin += 1;
        }
        let report_overrun = overrun
            && last_overrun_report.is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1));
        if report_overrun {
            last_overrun_report = Some(now);
        }
        // Every sim steps, then every sim publishes its state, then the rest: the steps
        // (compute only) are not held up by what a publication wakes (the controllers'
        // threads), and each sim's state goes out at the same offset from the deadline
        // tick after tick.
        stepped.clear();
        for member in members.iter_mut() {
            if !member.sim.node.core.may_step() || member.shutdown.is_triggered() {
                stepped.push(None); // paused, or stopping
                continue;
            }
            let mut figures = None;
            member.guarded(|sim| {
                if report_overrun {
                    sim.node.core.push_event(SimEventKind::Overrun {
                        total: overruns,
                        late_s: late.as_secs_f64(),
                    });
                }
                // How late this sim's tick starts: the thread's wake-up, and the steps of
                // the sims before it on the thread.
                let started_late = Instant::now().saturating_duration_since(deadline);
                figures = Some((sim.step(), started_late.as_secs_f64() * 1e6));
            });
            stepped.push(figures);
        }
        // The states and distances first (what the controllers wait for), then the
        // rest: a controller woken by its state does not hold up the next sim's.
        for (member, figures) in members.iter_mut().zip(&stepped) {
            if figures.is_some() {
                member.guarded(|sim| sim.out.publish_state_only(&sim.node.core));
            }
        }
        for (member, figures) in members.iter_mut().zip(&stepped) {
            if let Some((compute_us, wake_late_us)) = *figures {
                member.guarded(|sim| {
                    sim.out.publish_after_state(&mut sim.node.core);
                    sim.out
                        .publish_status(&sim.node.core, compute_us, Some(wake_late_us));
                });
            }
        }
    }
}

/// What [`serve_until`] and [`spin_until`] serve: an inbox and what handles its
/// messages.
trait Served {
    fn inbox(&self) -> &Inbox;
    fn serve(&mut self, message: Inbound);
}

impl Served for Member {
    fn inbox(&self) -> &Inbox {
        &self.sim.rx.inbox
    }

    fn serve(&mut self, message: Inbound) {
        self.guarded(|sim| sim.handle(message));
    }
}

/// Hands the members' inbound messages to them until `deadline`, never past it (a
/// deadline already passed handles none, however many are queued), one message of each
/// member in turn, sleeping on `bell` (rung by every member's inbox) while none waits;
/// returns how many it handled.
fn serve_until(members: &mut [impl Served], bell: &Bell, deadline: Instant) -> usize {
    serve_while(members, bell, deadline, |_| true)
}

/// [`serve_until`], ending sooner when `more` says no after a round that handled any.
fn serve_while<M: Served>(
    members: &mut [M],
    bell: &Bell,
    deadline: Instant,
    more: impl Fn(&[M]) -> bool,
) -> usize {
    let mut handled = 0;
    while Instant::now() < deadline {
        let mut any = false;
        for member in members.iter_mut() {
            if Instant::now() >= deadline {
                return handled;
            }
            if let Some(message) = member.inbox().try_pop() {
                any = true;
                handled += 1;
                member.serve(message);
            }
        }
        if any && !more(members) {
            break;
        }
        if !any && !bell.wait(deadline) {
            break;
        }
    }
    handled
}

/// Hands the members' inbound messages to them as they come without ever blocking,
/// spinning between them, until `deadline` (already close: `sim.spin_us`).
fn spin_until(members: &mut [impl Served], deadline: Instant) {
    while Instant::now() < deadline {
        let mut any = false;
        for member in members.iter_mut() {
            if let Some(message) = member.inbox().try_pop() {
                any = true;
                member.serve(message);
            }
        }
        if !any {
            std::hint::spin_loop();
        }
    }
}

impl Attached {
    /// Steps the core and publishes the tick's state, distances and status
    /// (`wake_late_us`: how late the tick started, realtime).
    fn tick(&mut self, wake_late_us: Option<f64>) {
        let stepped = self.step();
        self.publish(stepped, wake_late_us);
    }

    /// Steps the core; returns what the step cost, us.
    fn step(&mut self) -> f64 {
        self.rx.report_drops(&mut self.node.core);
        let started = Instant::now();
        self.node.core.step();
        started.elapsed().as_secs_f64() * 1e6
    }

    /// Publishes the tick's state, distances and status (the step's `compute_us`).
    fn publish(&mut self, compute_us: f64, wake_late_us: Option<f64>) {
        self.out.publish_tick(&mut self.node.core);
        self.out
            .publish_status(&self.node.core, compute_us, wake_late_us);
    }

    fn run_lockstep(&mut self, shutdown: &Shutdown) {
        let mut waiting_since = Instant::now();
        let mut last_publish = Instant::now();
        while !shutdown.is_triggered() {
            if !self.node.core.may_step() {
                let until = Instant::now() + Duration::from_millis(20);
                while self.serve_one(until) {}
                waiting_since = Instant::now();
                continue;
            }
            if !self.node.core.lockstep_answered() {
                let now = Instant::now();
                // While the active source's token is gone, time holds: no timeout, no
                // miss, until it is back and answers.
                if self.node.core.active_source_gone() {
                    waiting_since = now;
                }
                if now.duration_since(waiting_since) < self.node.lockstep_timeout {
                    let until =
                        (last_publish + REPUBLISH).min(waiting_since + self.node.lockstep_timeout);
                    self.serve_one(until);
                    if Instant::now() >= last_publish + REPUBLISH
                        && !self.node.core.lockstep_answered()
                    {
                        self.out.publish_state_only(&self.node.core);
                        last_publish = Instant::now();
                    }
                    continue;
                }
                self.node.core.record_lockstep_miss();
            }
            self.tick(None);
            waiting_since = Instant::now();
            last_publish = waiting_since;
        }
    }

    /// Handles at most one inbound message, waiting until `deadline`; returns whether one
    /// was handled (false on timeout).
    /// Spins up to `sim.spin_us` for it before blocking: a controller answering within
    /// that is served without the thread's wake-up latency.
    fn serve_one(&mut self, deadline: Instant) -> bool {
        let spin_until = (Instant::now() + self.node.spin).min(deadline);
        let message = loop {
            if let Some(message) = self.rx.inbox.try_pop() {
                break Some(message);
            }
            if Instant::now() >= spin_until {
                break self.rx.inbox.pop(deadline);
            }
            std::hint::spin_loop();
        };
        let Some(message) = message else {
            return false;
        };
        self.handle(message);
        true
    }

    fn handle(&mut self, message: Inbound) {
        let (core, out) = (&mut self.node.core, &mut self.out);
        match message {
            Inbound::Command { source, payload } => core.handle_command(&source, &payload),
            Inbound::Garbage {
                source,
                payload,
                more,
            } => {
                core.handle_command(&source, &payload);
                core.count_rejected_commands(&source, more);
            }
            Inbound::Obstacle { id, payload } => core.handle_obstacle(&id, payload.as_deref()),
            // Turned back into `Obstacle` and `Garbage` by the inbox.
            Inbound::LatestObstacle { .. } | Inbound::QueuedGarbage { .. } => {}
            Inbound::Status { node, payload } => core.handle_status(&node, &payload),
            Inbound::Liveliness { node, alive } => {
                tracing::debug!(%node, alive, "liveliness");
                core.liveliness(&node, alive);
            }
            Inbound::Snapshot(query) => {
                let reply = ControlReply::Snapshot(core.snapshot());
                let key = out.snapshot_key.clone();
                out.answer(query, key, encode(&reply));
            }
            Inbound::Control(query) => {
                let payload = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let outcome = match decode::<ControlRequest>(&payload) {
                    Ok(ControlRequest::Step { .. })
                        if out.waiting_steps.len() >= MAX_WAITING_STEPS =>
                    {
                        ControlOutcome::Reply(ControlReply::Refused {
                            detail: format!(
                                "{MAX_WAITING_STEPS} Step requests are already waiting for their ticks"
                            ),
                        })
                    }
                    Ok(request) => {
                        let is_reset = matches!(request, ControlRequest::Reset { .. });
                        let outcome = core.handle_control(request);
                        if is_reset {
                            out.publish_tick(core);
                        }
                        outcome
                    }
                    Err(e) => ControlOutcome::Reply(ControlReply::Refused {
                        detail: format!("bad control request: {e}"),
                    }),
                };
                match outcome {
                    ControlOutcome::Reply(reply) => out.reply(query, &reply),
                    ControlOutcome::ReplyAtTick(tick) => out.waiting_steps.push((query, tick)),
                }
            }
        }
        out.flush_events(core);
    }
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1 to 99).
fn realtime_policy(priority: u8) -> Result<(), String> {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    let value = ThreadPriorityValue::try_from(priority)?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| e.to_string())
}

/// The loop's end of the inbox, and what of its drops has been reported.
struct Receiver {
    inbox: Arc<Inbox>,
    reported: [u64; 5],
    last_report: Option<Instant>,
}

impl Receiver {
    /// Reports new drops (one `InputDropped` per queue with the total), at most once a
    /// second.
    fn report_drops(&mut self, core: &mut SimCore) {
        let now = Instant::now();
        if self
            .last_report
            .is_some_and(|t| now.duration_since(t) < Duration::from_secs(1))
        {
            return;
        }
        let dropped = self.inbox.dropped();
        if dropped == self.reported {
            return;
        }
        self.last_report = Some(now);
        for (i, (total, reported)) in dropped.iter().zip(&self.reported).enumerate() {
            if total > reported {
                tracing::warn!(queue = DROP_CLASSES[i], total, "inbound messages dropped");
                core.push_event(SimEventKind::InputDropped {
                    queue: DROP_CLASSES[i].to_owned(),
                    total: *total,
                });
            }
        }
        self.reported = dropped;
    }
}

/// The last chunk of a key (what a wildcard matched), for error messages.
fn keys_tail(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}

/// A reply to send: the query, the key to answer on, the reply's bytes.
type Answer = (Query, String, Vec<u8>);

/// Sends a realtime sim's replies on a thread of its own. Zenoh sends a reply, and the
/// end of its query when the query is dropped, with the query's congestion control
/// (`Block` for a plain `get`; the replier cannot choose it), so on the stepping thread
/// a reply into a backed-up link would hold every tick of the thread until the link
/// drained or Zenoh closed it. A reply still leaves after what the tick published
/// before it (the same session, handed over in order).
struct Replier {
    answers: std::sync::mpsc::Sender<Answer>,
}

impl Replier {
    fn spawn() -> std::io::Result<Self> {
        let (answers, queue) = std::sync::mpsc::channel::<Answer>();
        std::thread::Builder::new()
            .name("sim-replies".into())
            .spawn(move || {
                // Ends when the sim's outputs are dropped.
                for (query, key, bytes) in queue {
                    send_answer(&query, &key, bytes);
                }
            })?;
        Ok(Self { answers })
    }
}

/// Replies `bytes` to `query` on `key`; a failure is logged.
fn send_answer(query: &Query, key: &str, bytes: Vec<u8>) {
    if let Err(e) = query.reply(key, bytes).wait() {
        tracing::warn!("cannot answer a query on {key}: {e}");
    }
}

struct Outputs {
    state: zenoh::pubsub::Publisher<'static>,
    distances: zenoh::pubsub::Publisher<'static>,
    events: zenoh::pubsub::Publisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    buffer: Vec<u8>,
    control_key: String,
    snapshot_key: String,
    waiting_steps: Vec<(Query, u64)>,
    /// Realtime: where replies go (lockstep replies at once: its run waits anyway).
    replier: Option<Replier>,
}

impl Outputs {
    fn publish_tick(&mut self, core: &mut SimCore) {
        self.publish_state_only(core);
        self.publish_after_state(core);
    }

    /// What a tick publishes after its state and distances: the events, and the answers
    /// to `Step` requests waiting for it.
    fn publish_after_state(&mut self, core: &mut SimCore) {
        self.flush_events(core);
        let tick = core.tick();
        let mut i = 0;
        while i < self.waiting_steps.len() {
            if self.waiting_steps[i].1 <= tick {
                let (query, _) = self.waiting_steps.swap_remove(i);
                self.reply(query, &ControlReply::Done { tick });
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
    fn publish_status(&mut self, core: &SimCore, compute_us: f64, wake_late_us: Option<f64>) {
        let status = NodeStatus {
            compute_us,
            wake_late_us,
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

    fn reply(&self, query: Query, reply: &ControlReply) {
        self.answer(query, self.control_key.clone(), encode(reply));
    }

    /// Replies `bytes` to `query` on `key`: through the replier in realtime, at once in
    /// lockstep.
    fn answer(&self, query: Query, key: String, bytes: Vec<u8>) {
        let answer = match &self.replier {
            Some(replier) => match replier.answers.send((query, key, bytes)) {
                Ok(()) => return,
                // The replier's thread is gone (it cannot panic but for Zenoh): at once.
                Err(std::sync::mpsc::SendError(answer)) => answer,
            },
            None => (query, key, bytes),
        };
        let (query, key, bytes) = answer;
        send_answer(&query, &key, bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(i: usize) -> Inbound {
        Inbound::Command {
            source: "reactive".into(),
            payload: vec![i as u8],
        }
    }

    fn obstacle(id: &str, byte: u8) -> Inbound {
        Inbound::Obstacle {
            id: id.into(),
            payload: Some(vec![byte]),
        }
    }

    /// An inbox whose messages are counted, each costing `cost` to handle.
    struct Counted {
        inbox: Arc<Inbox>,
        handled: usize,
        cost: Duration,
        last_at: Option<Instant>,
        /// Handling a command whose payload is `[b]` panics.
        panics_on: Option<u8>,
        failed: Option<Failure>,
    }

    impl Counted {
        fn on(bell: &Arc<Bell>, cost: Duration) -> Self {
            Self {
                inbox: Inbox::with_bell(false, bell.clone()),
                handled: 0,
                cost,
                last_at: None,
                panics_on: None,
                failed: None,
            }
        }
    }

    impl Served for Counted {
        fn inbox(&self) -> &Inbox {
            &self.inbox
        }

        fn serve(&mut self, message: Inbound) {
            let Counted {
                handled,
                last_at,
                cost,
                failed,
                panics_on,
                ..
            } = self;
            guarded(failed, || {
                if matches!(&message, Inbound::Command { payload, .. } if Some(payload[0]) == *panics_on)
                {
                    panic!("injected");
                }
                *handled += 1;
                *last_at = Some(Instant::now());
                std::thread::sleep(*cost);
            });
        }
    }

    #[test]
    fn the_tick_comes_first_however_many_messages_wait() {
        let bell = Arc::new(Bell::default());
        let mut sims = [Counted::on(&bell, Duration::from_micros(10))];
        for i in 0..10_000 {
            sims[0].inbox.push(command(i));
        }
        // A tick already due: nothing is handled before it.
        assert_eq!(serve_until(&mut sims, &bell, Instant::now()), 0);
        // A deadline a few ms ahead with every message costing 10 us: it stops at the
        // deadline with messages left, instead of draining the queue.
        let handled = serve_until(&mut sims, &bell, Instant::now() + Duration::from_millis(5));
        assert!(handled < 10_000, "handled {handled}");
        assert!(
            sims[0].inbox.pop(Instant::now()).is_some(),
            "the rest waits for the next tick"
        );
    }

    #[test]
    fn sims_on_one_thread_are_served_in_turn_and_any_inbox_wakes_the_thread() {
        let bell = Arc::new(Bell::default());
        let mut sims = [
            Counted::on(&bell, Duration::from_micros(10)),
            Counted::on(&bell, Duration::from_micros(10)),
        ];
        // A flood on the first sim's inbox does not starve the second's few messages.
        // Served in turn, the 20 need about 40 handled in all: the window leaves each
        // 1.25 ms (a 10 us sleep on a loaded 2-core machine took more than the 125 us a
        // 5 ms window left, and the test failed in a CI run), and the flood's 10,000 take
        // at least 100 ms, so it cannot be drained within it.
        for i in 0..10_000 {
            sims[0].inbox.push(command(i));
        }
        for i in 0..20 {
            sims[1].inbox.push(command(i));
        }
        serve_until(&mut sims, &bell, Instant::now() + Duration::from_millis(50));
        assert_eq!(
            sims[1].handled, 20,
            "every message of the quiet sim handled"
        );
        assert!(sims[0].handled < 10_000);
        // Nothing waiting: a message to the second sim wakes the sleeping thread, which
        // handles it long before the deadline (at the deadline it would be left queued).
        let bell = Arc::new(Bell::default());
        let mut sims = [
            Counted::on(&bell, Duration::ZERO),
            Counted::on(&bell, Duration::ZERO),
        ];
        let second = sims[1].inbox.clone();
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            second.push(command(0));
        });
        let started = Instant::now();
        serve_until(&mut sims, &bell, started + Duration::from_secs(3));
        sender.join().expect("sender");
        assert_eq!((sims[0].handled, sims[1].handled), (0, 1));
        let handled_after = sims[1].last_at.expect("handled") - started;
        assert!(
            handled_after < Duration::from_secs(2),
            "handled {handled_after:?} after the start, the deadline 3 s"
        );
    }

    #[test]
    fn a_panic_ends_its_sim_alone() {
        let bell = Arc::new(Bell::default());
        let mut sims = [
            Counted::on(&bell, Duration::ZERO),
            Counted::on(&bell, Duration::ZERO),
        ];
        sims[0].panics_on = Some(13);
        for i in 0..6 {
            sims[0].inbox.push(command(10 + i));
            sims[1].inbox.push(command(i));
        }
        // Long enough for the panic's backtrace to be printed.
        serve_until(&mut sims, &bell, Instant::now() + Duration::from_secs(2));
        assert!(
            matches!(&sims[0].failed, Some(Failure::Panic(p)) if p.downcast_ref::<&str>() == Some(&"injected")),
            "the first sim failed with its panic"
        );
        assert_eq!(sims[0].handled, 3, "and handled nothing after it");
        assert!(sims[1].failed.is_none(), "the other sim runs on");
        assert_eq!(sims[1].handled, 6, "and is served to the end");
    }

    #[test]
    fn a_garbage_flood_takes_one_place_and_never_pushes_valid_commands_out() {
        let inbox = Inbox::new(true);
        for i in 0..INBOX_CAPACITY * 3 {
            inbox.push(Inbound::Garbage {
                source: "reactive".into(),
                payload: vec![i as u8],
                more: 0,
            });
            if i % 100 == 0 {
                inbox.push(command(i));
            }
        }
        assert_eq!(inbox.dropped(), [0; 5], "nothing dropped");
        let (mut commands, mut garbage) = (0, Vec::new());
        while let Some(m) = inbox.pop(Instant::now()) {
            match m {
                Inbound::Command { .. } => commands += 1,
                Inbound::Garbage { more, .. } => garbage.push(more),
                other => panic!("only commands and garbage: {}", other.class()),
            }
        }
        assert_eq!(commands, (INBOX_CAPACITY * 3).div_ceil(100));
        assert_eq!(
            garbage,
            [INBOX_CAPACITY as u64 * 3 - 1],
            "one entry, every one counted"
        );
    }

    #[test]
    fn a_full_inbox_drops_the_oldest_and_counts_them() {
        let inbox = Inbox::new(false);
        for i in 0..INBOX_CAPACITY + 10 {
            inbox.push(command(i));
        }
        assert_eq!(inbox.dropped(), [10, 0, 0, 0, 0]);
        // The oldest went: the first left is the 11th pushed.
        match inbox.pop(Instant::now()) {
            Some(Inbound::Command { payload, .. }) => assert_eq!(payload, vec![10]),
            _ => panic!("a command"),
        }
        assert!(!inbox.fits(zenarm_messages::MAX_MESSAGE_BYTES + 1));
        assert!(inbox.fits(zenarm_messages::MAX_MESSAGE_BYTES));
        assert_eq!(inbox.dropped()[4], 1, "oversized counted");
    }

    #[test]
    fn realtime_keeps_only_the_newest_update_of_each_obstacle_in_arrival_order() {
        let inbox = Inbox::new(true);
        // 500 ids updated 20 times each (a flood): 500 entries, each the newest.
        for round in 0..20u8 {
            for i in 0..500 {
                inbox.push(obstacle(&format!("o{i}"), round));
            }
        }
        inbox.push(Inbound::Obstacle {
            id: "o7".into(),
            payload: None,
        });
        let mut seen = Vec::new();
        while let Some(m) = inbox.pop(Instant::now()) {
            match m {
                Inbound::Obstacle { id, payload } => seen.push((id, payload)),
                _ => panic!("only obstacles"),
            }
        }
        assert_eq!(seen.len(), 500);
        assert_eq!(seen[0], ("o0".into(), Some(vec![19])));
        assert_eq!(
            seen[7],
            ("o7".into(), None),
            "the delete, newest, replaced the put"
        );
        assert_eq!(inbox.dropped(), [0; 5]);
        // Lockstep keeps every update (each is tagged for its tick).
        let lockstep = Inbox::new(false);
        for round in 0..3u8 {
            lockstep.push(obstacle("o0", round));
        }
        let mut n = 0;
        while lockstep.pop(Instant::now()).is_some() {
            n += 1;
        }
        assert_eq!(n, 3);
    }
}
