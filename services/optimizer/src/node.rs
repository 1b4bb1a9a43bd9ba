//! The optimizer node: [`OptimizerCore`] fed from Zenoh.
//!
//! Lifecycle: [`OptimizerNode::new`] loads the robot and builds the cores (no I/O);
//! [`OptimizerNode::run`] declares the `optimizer/plan` queryable, subscribes to
//! `sim/state` and to the sim's liveliness, publishes on `cmd/<source>` (on
//! `optimizer/trajectory` instead with a hybrid task) and `status/<source>` and holds
//! the liveliness token `alive/<source>`, until the shutdown signal.
//!
//! What the node does with each message is the core's ([`crate::core`]: plan requests
//! and playback in [`crate::serving`], the MPC task in [`crate::tracking`], the hybrid's
//! planning in [`crate::hybrid`]). The node forwards states (decoded), plan requests
//! (with the query to reply to) and the sim's loss into one channel; its loop hands them
//! to the core, passing over stale states ([`crate::core::Mailbox`]), performs the
//! `Snapshot` query the core asks for, times each message (`compute_us` of the
//! statuses) and publishes what comes out. A hybrid re-plan job (realtime) runs on the
//! node's worker thread, one at a time, and its result comes back through the same
//! channel. A plan request is solved on a thread of its own too (the plan solver, one
//! request at a time, the others queued behind it up to `optimizer.max_pending_plans`),
//! stopped at its solve-time budget, timed there for `solve_time_s`, and replied to from
//! the loop when its result comes back: the loop keeps answering the states while a plan
//! is solved.
//!
//! `late_ticks` (every status): the states the mailbox passed over, plus the answers
//! finished after a newer state had arrived (looked for after computing, before
//! publishing), counted since the node started.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{NodeStatus, encode, keys};
use zenarm_model::Robot;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::query::Query;

use crate::core::{Inbound, Mailbox, OptimizerCore, Output};
use crate::hybrid_plan::PlanJob;
use crate::serving::SolveJob;

/// How long a `Snapshot` query for the sim's obstacles may take.
const SNAPSHOT_WAIT: Duration = Duration::from_secs(2);

pub use zenarm_runtime::NodeError;

/// The optimizer node, built and ready to run.
#[derive(Debug)]
pub struct OptimizerNode {
    core: OptimizerCore<Query>,
    robot: Robot,
    name: String,
    source: String,
}

impl OptimizerNode {
    /// Builds the node from the config (the robot model; the sim's tick for playback;
    /// the MPC task, if any).
    pub fn new(config: &Config) -> Result<Self, NodeError> {
        let robot = Robot::from_config(config)?;
        Ok(Self {
            core: OptimizerCore::new(robot.clone(), config),
            robot,
            name: config.robot.name.clone(),
            source: config.optimizer.source.clone(),
        })
    }

    /// Publishes under `cmd/<source>` instead of `cmd/optimizer`.
    pub fn with_source(mut self, source: &str) -> Self {
        source.clone_into(&mut self.source);
        self
    }

    /// Runs on `session` until `shutdown` is triggered.
    pub fn run(mut self, session: &zenoh::Session, shutdown: &Shutdown) -> Result<(), NodeError> {
        let robot = self.name.clone();
        let (tx, rx) = channel::<Inbound<Query>>();
        // The hybrid's planner publishes plans, never targets.
        let hybrid = self.core.hybrid().is_some();
        let cmd = if hybrid {
            None
        } else {
            Some(
                session
                    .declare_publisher(keys::cmd(&robot, &self.source)?)
                    .express(true)
                    .wait()
                    .map_err(NodeError::zenoh("declare the cmd publisher"))?,
            )
        };
        let trajectory_publisher = if hybrid {
            Some(
                session
                    .declare_publisher(keys::trajectory(&robot)?)
                    .express(true)
                    .wait()
                    .map_err(NodeError::zenoh("declare the trajectory publisher"))?,
            )
        } else {
            None
        };
        // The realtime hybrid's re-plans run here, one at a time, the results back into
        // the node's channel.
        let worker = if self.core.hybrid().is_some_and(|h| !h.is_synchronous()) {
            Some(Worker::spawn(self.robot.clone(), tx.clone())?)
        } else {
            None
        };
        let solver = Solver::spawn(self.robot.clone(), tx.clone())?;
        let status = session
            .declare_publisher(keys::status(&robot, &self.source)?)
            .express(true)
            .wait()
            .map_err(NodeError::zenoh("declare the status publisher"))?;
        let _states =
            zenarm_runtime::forward_samples(session, keys::state(&robot)?, tx.clone(), |bytes| {
                zenarm_messages::decode(bytes).ok().map(Inbound::State)
            })?;
        let lost_tx = tx.clone();
        let _sim_alive = session
            .liveliness()
            .declare_subscriber(keys::alive(&robot, "sim")?)
            .callback(move |sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    let _ = lost_tx.send(Inbound::SimLost);
                }
            })
            .wait()
            .map_err(NodeError::zenoh("declare the alive subscriber"))?;
        let plan_key = keys::plan(&robot)?;
        let _plans = session
            .declare_queryable(plan_key.clone())
            .callback(move |query| {
                let payload = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let _ = tx.send(Inbound::Plan {
                    payload,
                    reply_to: query,
                });
            })
            .wait()
            .map_err(NodeError::zenoh("declare the plan queryable"))?;
        let _alive = session
            .liveliness()
            .declare_token(keys::alive(&robot, &self.source)?)
            .wait()
            .map_err(NodeError::zenoh("declare the liveliness token"))?;
        tracing::info!(robot = %robot, source = %self.source, "optimizer node running");
        let mut mailbox = Mailbox::new();
        let mut late_ticks: u64 = 0;
        let publish_status = |mut node_status: NodeStatus, late_ticks: u64| {
            node_status.late_ticks = late_ticks;
            let _ = status.put(encode(&node_status)).wait();
        };
        while !shutdown.is_triggered() {
            let message = match mailbox.pop() {
                Some(m) => m,
                None => match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(m) => m,
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => break,
                },
            };
            let (message, skipped) = mailbox.newest(message, || rx.try_recv().ok());
            let answering = match &message {
                Inbound::State(state) => Some(state.tick),
                _ => None,
            };
            if skipped > 0
                && let Some(tick) = answering
            {
                tracing::debug!(skipped, tick, "answering the newest state");
                late_ticks += skipped as u64;
            }
            // `started` times the whole message (the query included) for `compute_us`.
            let started = Instant::now();
            let mut output = self.core.handle(message);
            if matches!(output, Output::NeedSnapshot) {
                let world = zenarm_runtime::world_snapshot(session, &robot, SNAPSHOT_WAIT);
                if world.is_none() {
                    tracing::warn!("the sim did not answer a Snapshot query in {SNAPSHOT_WAIT:?}");
                }
                output = self.core.snapshot(world.as_ref());
            }
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            // A state that arrived while this one was being answered makes it late.
            if let Some(tick) = answering
                && mailbox.newer_state_than(tick, || rx.try_recv().ok())
            {
                late_ticks += 1;
            }
            match output {
                Output::Nothing | Output::NeedSnapshot => {}
                Output::Tick(answer) => {
                    let mut node_status = answer.status;
                    node_status.compute_us = compute_us;
                    if let Some(target) = answer.target
                        && let Some(cmd) = &cmd
                        && let Err(e) = cmd.put(encode(&target)).wait()
                    {
                        tracing::warn!("cannot publish a target: {e}");
                    }
                    publish_status(node_status, late_ticks);
                }
                Output::Status(node_status) => publish_status(node_status, late_ticks),
                Output::Hybrid(out) => {
                    if let Some(trajectory) = out.trajectory
                        && let Some(publisher) = &trajectory_publisher
                        && let Err(e) = publisher.put(encode(&trajectory)).wait()
                    {
                        tracing::warn!("cannot publish a plan: {e}");
                    }
                    if let Some(mut node_status) = out.status {
                        node_status.compute_us = compute_us;
                        publish_status(node_status, late_ticks);
                    }
                    if let Some(job) = out.job {
                        match &worker {
                            Some(worker) => worker.start(*job),
                            None => tracing::warn!("a re-plan job without a worker: dropped"),
                        }
                    }
                }
                Output::Reply { to, trajectory } => {
                    if let Err(e) = to.reply(plan_key.as_str(), encode(&trajectory)).wait() {
                        tracing::warn!("cannot answer a plan request: {e}");
                    }
                }
                Output::Solve(job) => solver.start(*job),
            }
        }
        tracing::info!("optimizer node stopping");
        if let Some(worker) = worker {
            worker.stop();
        }
        solver.stop();
        Ok(())
    }

    /// Runs the node on a thread of its own until `shutdown`, then closes `session` if it
    /// is the node's own (a [`zenarm_runtime::NodeSession::Shared`] one stays open).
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

/// The thread that solves plan requests, one at a time, each within its budget (the
/// deadline counted from when its solve starts), timed, its result sent back into the
/// node's channel as [`Inbound::Solved`].
struct Solver {
    jobs: Sender<SolveJob<Query>>,
    /// Set at the node's stop: the solve running ends at its next iteration.
    cancel: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<()>,
}

impl Solver {
    fn spawn(robot: Robot, results: Sender<Inbound<Query>>) -> Result<Self, NodeError> {
        let (jobs, queue) = channel::<SolveJob<Query>>();
        let cancel = Arc::new(AtomicBool::new(false));
        let cancelled = cancel.clone();
        let thread = std::thread::Builder::new()
            .name("plan-solver".into())
            .spawn(move || {
                while let Ok(job) = queue.recv() {
                    if cancelled.load(Ordering::Relaxed) {
                        break;
                    }
                    let started = Instant::now();
                    // A budget too large for a deadline is no deadline.
                    let deadline = Duration::try_from_secs_f64(job.budget_s())
                        .ok()
                        .and_then(|budget| started.checked_add(budget));
                    let mut stop = || {
                        cancelled.load(Ordering::Relaxed)
                            || deadline.is_some_and(|d| Instant::now() >= d)
                    };
                    let mut solved = job.run(&robot, &mut stop);
                    solved.set_solve_time_s(started.elapsed().as_secs_f64());
                    if results.send(Inbound::Solved(Box::new(solved))).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| NodeError::Build {
                node: "optimizer (the plan solver's thread)",
                source: Box::new(e),
            })?;
        Ok(Self {
            jobs,
            cancel,
            thread,
        })
    }

    fn start(&self, job: SolveJob<Query>) {
        if self.jobs.send(job).is_err() {
            tracing::warn!("the plan solver is gone: plan request dropped");
        }
    }

    /// Ends the solve running at its next iteration, drops the queued ones, joins.
    fn stop(self) {
        self.cancel.store(true, Ordering::Relaxed);
        drop(self.jobs);
        if self.thread.join().is_err() {
            tracing::warn!("the plan solver panicked");
        }
    }
}

/// The thread that runs the realtime hybrid's re-plans, one at a time, each result sent
/// back into the node's channel as [`Inbound::Planned`].
struct Worker {
    jobs: Sender<PlanJob>,
    thread: std::thread::JoinHandle<()>,
}

impl Worker {
    fn spawn(robot: Robot, results: Sender<Inbound<Query>>) -> Result<Self, NodeError> {
        let (jobs, queue) = channel::<PlanJob>();
        let thread = std::thread::Builder::new()
            .name("hybrid-planner".into())
            .spawn(move || {
                while let Ok(job) = queue.recv() {
                    let result = job.run(&robot);
                    if results.send(Inbound::Planned(Box::new(result))).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| NodeError::Build {
                node: "optimizer (the hybrid planner's worker thread)",
                source: Box::new(e),
            })?;
        Ok(Self { jobs, thread })
    }

    fn start(&self, job: PlanJob) {
        if self.jobs.send(job).is_err() {
            tracing::warn!("the hybrid planner's worker is gone: re-plan dropped");
        }
    }

    /// Lets the job running finish, then joins the thread.
    fn stop(self) {
        drop(self.jobs);
        if self.thread.join().is_err() {
            tracing::warn!("the hybrid planner's worker panicked");
        }
    }
}
