//! The harness of a scenario run: the in-process Zenoh network, the runner's
//! subscriptions and publishers, the nodes the strategy needs, the recorder's lifecycle,
//! the loop that hands each ready tick to the [`Driver`] and publishes its answer, and the
//! teardown.
//!
//! The network is a loopback router (port chosen by the OS), and every node, the runner
//! and the recorder share its one session, as `zenarm up` runs several nodes: what one
//! publishes reaches the others in-process, without a network hop or a hand-off to
//! Zenoh's threads (the lockstep round trip is most of a scenario's run time). The runner
//! publishes with blocking congestion control in lockstep, so that nothing it sends is
//! lost, to the sim or to a recorder.
//!
//! The nodes start before the sim, each waited for through its liveliness token: the
//! reactive node (`seed`, `qp`), the optimizer node (`mpc`, `sqp`). For `sqp` the runner
//! then asks the optimizer for the plan on `optimizer/plan` ([`PlanRequest`] from
//! [`plan_request`](super::plan_request)) and starts the sim once the reply is in: the
//! node plays a fixed-start plan from the first state after its reply, so the sim's tick
//! 0 is the plan's start.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    ControlReply, ControlRequest, PlanRequest, SimEvent, SimEventKind, SolverStats, Trajectory,
    decode, encode, keys,
};
use zenarm_model::Robot;
use zenarm_optimizer::OptimizerNode;
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{LoopbackNet, NodeSession, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;
use zenoh::pubsub::Publisher;

use super::RunOptions;
use super::collector::{Collector, Planner, Seen};
use super::driver::Driver;
use super::metrics::RunRecord;
use super::strategy::Strategy;

/// How long the runner waits for the sim before giving up.
const STALL: Duration = Duration::from_secs(20);

/// How long the runner spins for the next input before blocking, in lockstep
/// ([`zenarm_runtime::SpinReceiver`]; the nodes' `spin_us` default).
const RUNNER_SPIN: Duration = Duration::from_micros(200);

/// How long the runner waits for the `sqp` plan (a debug build's SQP over a whole
/// scenario can take minutes).
const PLAN_WAIT: Duration = Duration::from_secs(900);

/// How long the recorder may lag behind the run's last tick before the recording is
/// called incomplete.
const RECORDER_LAG: Duration = Duration::from_secs(10);

/// Runs the nodes of `strategy` under `config` (already set up for the run) on `net`'s
/// hub session (which the caller closes; several runs may share it, each on its own
/// robot name), answers
/// every tick with `driver`, and returns what was received; records the run when
/// `options` say so, and stops the planner node mid-run when they say so. `plan` is the
/// `sqp` strategy's request, sent to the optimizer node before the sim starts.
pub fn run(
    net: &LoopbackNet,
    config: &Config,
    strategy: Strategy,
    robot: &Robot,
    mut driver: Driver<'_>,
    plan: Option<&PlanRequest>,
    options: &RunOptions,
) -> anyhow::Result<RunRecord> {
    let robot_name = config.robot.name.clone();
    let dt = 1.0 / config.sim.rate_hz;
    let last_tick = driver.last_tick();
    let realtime = options.realtime;
    let record = options.record.as_deref();
    // The tick whose state stops the planner node (the first at or after the time).
    let stop_planner_tick = options
        .stop_planner_at_s
        .map(|t| (t / dt).ceil().max(0.0) as u64);

    // Create the recording first: a path that cannot be written fails before the run.
    let recording = Recording::create(record)?;
    let session = net.hub().clone();
    let node_session = || NodeSession::shared(net.hub());
    let (tx, rx) = channel::<Seen>();
    let forward = zenarm_runtime::forward_samples::<Seen>;
    let _states = forward(&session, keys::state(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::State)
    })?;
    let _distances = forward(&session, keys::distances(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::Distances)
    })?;
    let _events = forward(&session, keys::events(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::Event)
    })?;
    let _sim_status = forward(
        &session,
        keys::status(&robot_name, "sim")?,
        tx.clone(),
        |b| decode(b).ok().map(Seen::SimStatus),
    )?;
    let _controller_status = forward(
        &session,
        keys::status(&robot_name, strategy.name())?,
        tx.clone(),
        |b| decode(b).ok().map(Seen::ControllerStatus),
    )?;
    // The planner's statuses: the controller's own when the planner answers the ticks.
    let planner = match strategy.planner() {
        None => Planner::None,
        Some(p) if p == strategy.name() => Planner::IsController,
        Some(_) => Planner::Separate,
    };
    let _planner_status = match strategy.planner() {
        Some(p) if planner == Planner::Separate => {
            Some(forward(&session, keys::status(&robot_name, p)?, tx, |b| {
                decode(b).ok().map(Seen::PlannerStatus)
            })?)
        }
        _ => None,
    };
    let congestion = if realtime {
        zenoh::qos::CongestionControl::Drop
    } else {
        zenoh::qos::CongestionControl::Block
    };
    let publisher = |key: String| {
        session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish on {key}: {e}"))
    };
    let cmd = publisher(keys::cmd(&robot_name, strategy.name())?)?;
    let obstacle_ids: Vec<String> = driver
        .scenario()
        .obstacles
        .iter()
        .map(|o| o.id.clone())
        .collect();
    let obstacles = obstacle_ids
        .iter()
        .map(|id| publisher(keys::obstacle(&robot_name, id)?))
        .collect::<anyhow::Result<Vec<_>>>()?;

    // The recorder subscribes before any node runs: waiting until the driver's command
    // publisher matches it (nothing else subscribes yet) makes sure it sees tick 0.
    // From then on the recorder's `**` subscriber matches every publisher of the driver,
    // so the later `wait_matched` calls return at once; that is safe because the driver
    // publishes nothing before it has received the sim's tick 0 (the sim's subscribers
    // are declared before its first state).
    let tap = recording.tap(&session, &robot_name, robot, &cmd)?;
    let shutdown = Shutdown::new();
    let mut nodes = Nodes {
        handles: Vec::new(),
    };
    if strategy.reactive().is_some() {
        let stop = Shutdown::new();
        let handle = ReactiveNode::new(config)?.spawn(node_session(), stop.clone())?;
        nodes.handles.push(("controller", stop, handle));
        zenarm_runtime::wait_alive(
            &session,
            &keys::alive(&robot_name, &config.reactive.source)?,
            STALL,
        )?;
    }
    let mut plan_stats = None;
    if let Some(planner) = strategy.planner() {
        let stop = Shutdown::new();
        let handle = OptimizerNode::new(config)?.spawn(node_session(), stop.clone())?;
        nodes.handles.push(("planner", stop, handle));
        zenarm_runtime::wait_alive(&session, &keys::alive(&robot_name, planner)?, STALL)?;
        if let Some(request) = plan {
            plan_stats = Some(request_plan(&session, &robot_name, request)?);
        }
    }
    let node = SimNode::new(config)?;
    let sim = node.spawn(node_session(), shutdown.clone())?;
    let result = (|| -> anyhow::Result<RunRecord> {
        if driver.commands() {
            zenarm_runtime::wait_matched(&cmd, STALL)?;
        }
        for p in &obstacles {
            zenarm_runtime::wait_matched(p, STALL)?;
        }
        let mut start = Instant::now();
        let mut collector = Collector::new(dt, last_tick, planner);
        // In lockstep the sim waits for the runner's answers (its obstacles, a scripted
        // strategy's targets): spin for the next state as the nodes do.
        let mut receiver = zenarm_runtime::SpinReceiver::new(if realtime {
            Duration::ZERO
        } else {
            RUNNER_SPIN
        });
        while !collector.done() {
            match receiver.recv(&rx, STALL) {
                Ok(seen) => {
                    refused(&seen, &obstacle_ids)?;
                    collector.take(seen);
                }
                Err(RecvTimeoutError::Timeout) => anyhow::bail!(
                    "the sim published nothing for {STALL:?} (at tick {})",
                    collector.expected()
                ),
                Err(RecvTimeoutError::Disconnected) => anyhow::bail!("the sim's streams closed"),
            }
            // Answer every tick whose state and distances are both in.
            while let Some((state, distances)) = collector.ready() {
                let tick = state.tick;
                if Some(tick) == stop_planner_tick {
                    // The planner goes away (its thread ends, its liveliness token goes).
                    nodes.stop("planner");
                }
                let compute = Instant::now();
                let out = driver.tick(state, distances);
                let updates: Vec<(usize, Vec<u8>)> =
                    out.obstacles.iter().map(|(i, u)| (*i, encode(u))).collect();
                let command = out.command.as_ref().map(encode);
                if command.is_some() {
                    collector.command_computed(compute.elapsed().as_secs_f64() * 1e6);
                }
                for (i, bytes) in updates {
                    put(&obstacles[i], bytes)?;
                }
                if let Some(command) = command {
                    put(&cmd, command)?;
                }
                collector.advance();
                if realtime && tick == 0 {
                    // What arrives meanwhile goes to the collector (a refused obstacle
                    // ends the run at once, as below).
                    let mut watch = || -> anyhow::Result<()> {
                        while let Ok(seen) = rx.try_recv() {
                            refused(&seen, &obstacle_ids)?;
                            collector.take(seen);
                        }
                        Ok(())
                    };
                    resume_with_obstacles(&session, &robot_name, &obstacle_ids, &mut watch)?;
                    // The run's wall time is the sim's running time, from tick 0's answer.
                    start = Instant::now();
                }
            }
        }
        let wall_time_s = start.elapsed().as_secs_f64();
        // Events and statuses of the last ticks may still be in flight: wait a little
        // for the statuses the run must have, and take what has arrived.
        let controller_ticks = if strategy.has_controller_node() {
            last_tick
        } else {
            0
        };
        drain(&rx, &mut collector, controller_ticks);
        let mut record = collector.finish(wall_time_s);
        record.plan = plan_stats;
        Ok(record)
    })();
    // The recording is the run: it ends with the run's last tick (the sim's, and the
    // statuses of the nodes that answer it), before anything stops.
    let mut nodes_answering = Vec::new();
    if strategy.has_controller_node() {
        nodes_answering.push(strategy.name());
    }
    if planner == Planner::Separate {
        nodes_answering.extend(strategy.planner());
    }
    let recorded = recording.finish(
        tap,
        &robot_name,
        &nodes_answering,
        last_tick,
        result.is_ok(),
    );
    // Then the controller, the planner and the sim, in that order: each goes while what
    // it watches is still there, so none of them reports another gone (the controller
    // would warn that the sim or the planner went away, the planner that the sim did).
    let node_results = nodes.join();
    shutdown.trigger();
    let sim_result = sim
        .join()
        .map_err(|_| anyhow::anyhow!("the sim thread panicked"))?;
    let record = result?;
    recorded?;
    sim_result?;
    node_results?;
    Ok(record)
}

/// The controller and planner nodes of a run, each with its own shutdown signal: stopped
/// and joined on [`Nodes::join`], or when dropped (a run that failed before the sim
/// started).
struct Nodes {
    /// Each node's name in errors, its shutdown signal and its thread.
    handles: Vec<(&'static str, Shutdown, NodeThread)>,
}

/// A node's thread.
type NodeThread = std::thread::JoinHandle<Result<(), zenarm_runtime::NodeError>>;

impl Nodes {
    /// Signals the node `what` to stop (it ends on its own; joined in [`Nodes::join`]).
    fn stop(&self, what: &str) {
        for (name, stop, _) in &self.handles {
            if *name == what {
                stop.trigger();
            }
        }
    }

    /// Signals every node to stop.
    fn stop_all(&self) {
        for (_, stop, _) in &self.handles {
            stop.trigger();
        }
    }

    /// Stops the nodes one after the other, in the order they were started (each joined
    /// before the next is signalled), and returns the first one's error.
    fn join(mut self) -> anyhow::Result<()> {
        let mut first = Ok(());
        for (what, stop, handle) in self.handles.drain(..) {
            stop.trigger();
            let r = match handle.join() {
                Ok(r) => r.map_err(anyhow::Error::from),
                Err(_) => Err(anyhow::anyhow!("the {what} thread panicked")),
            };
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

impl Drop for Nodes {
    fn drop(&mut self) {
        if !self.handles.is_empty() {
            self.stop_all();
            for (_, _, handle) in self.handles.drain(..) {
                let _ = handle.join();
            }
        }
    }
}

/// Asks the optimizer node for the `sqp` plan and returns its statistics; an error when
/// no plan comes back (the node would have nothing to play).
fn request_plan(
    session: &zenoh::Session,
    robot: &str,
    request: &PlanRequest,
) -> anyhow::Result<SolverStats> {
    let key = keys::plan(robot)?;
    let payload = query_one(session, &key, encode(request), PLAN_WAIT)?;
    let trajectory: Trajectory = decode(&payload)
        .map_err(|e| anyhow::anyhow!("{key} answered with a bad trajectory: {e}"))?;
    anyhow::ensure!(
        !trajectory.waypoints.is_empty(),
        "the optimizer returned no plan ({:?}: {})",
        trajectory.stats.status,
        trajectory.stats.detail
    );
    Ok(trajectory.stats)
}

/// An error when `seen` says the sim refused one of the scenario's obstacles `ids`: a run
/// without it is not the scenario's (the sim refuses an obstacle over its budget of parts,
/// `sim.max_obstacle_parts`, for one).
fn refused(seen: &Seen, ids: &[String]) -> anyhow::Result<()> {
    if let Seen::Event(SimEvent {
        tick,
        kind:
            SimEventKind::ObstacleRejected {
                obstacle_id,
                detail,
            },
        ..
    }) = seen
        && ids.contains(obstacle_id)
    {
        anyhow::bail!("the sim refused obstacle {obstacle_id} at tick {tick}: {detail}");
    }
    Ok(())
}

/// Realtime: the sim starts paused ([`Strategy::apply`]), so that tick 1, the run's
/// first, has the scenario's obstacles in its world (a realtime sim keeps its own clock:
/// started running, it may step tick 1, or several, before the driver's answer to tick 0
/// reaches it). Once that answer is out, waits until the sim's world (its snapshot, asked
/// through the same inbox the updates go through) holds every obstacle of `ids`, then
/// resumes the sim. `watch` is called between the snapshots (its error ends the wait).
fn resume_with_obstacles(
    session: &zenoh::Session,
    robot: &str,
    ids: &[String],
    watch: &mut dyn FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + STALL;
    loop {
        watch()?;
        let world = zenarm_runtime::world_snapshot(session, robot, Duration::from_secs(1));
        let missing: Vec<&str> = ids
            .iter()
            .filter(|id| {
                world
                    .as_ref()
                    .is_none_or(|w| !w.obstacles.iter().any(|o| &o.id == *id))
            })
            .map(String::as_str)
            .collect();
        if missing.is_empty() {
            break;
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "the sim's world did not hold the obstacle(s) {} within {STALL:?} of the run's \
             start",
            missing.join(", ")
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let key = keys::control(robot)?;
    let payload = query_one(session, &key, encode(&ControlRequest::Resume), STALL)?;
    match decode::<ControlReply>(&payload) {
        Ok(ControlReply::Done { .. }) => Ok(()),
        Ok(other) => anyhow::bail!("the sim did not resume: {other:?}"),
        Err(e) => anyhow::bail!("{key} answered with a bad reply: {e}"),
    }
}

/// Queries `key` with `payload` and returns the first reply's payload, waiting at most
/// `wait` ([`zenarm_runtime::query_first`]); an error when none comes.
fn query_one(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    wait: Duration,
) -> anyhow::Result<Vec<u8>> {
    zenarm_runtime::query_first(session, key, payload, wait)?
        .ok_or_else(|| anyhow::anyhow!("no reply from {key} within {wait:?}"))
}

fn put(publisher: &Publisher<'_>, bytes: Vec<u8>) -> anyhow::Result<()> {
    publisher
        .put(bytes)
        .wait()
        .map_err(|e| anyhow::anyhow!("put: {e}"))
}

/// Takes what arrives within 500 ms, or until the statuses are complete and nothing more
/// is waiting; never past the 500 ms (nodes that run on after the last tick, as in a
/// lockstep run with nothing for the runner to answer, may keep the queue from ever
/// being empty).
fn drain(rx: &Receiver<Seen>, collector: &mut Collector, controller_ticks: u64) {
    let deadline = Instant::now() + Duration::from_millis(500);
    loop {
        let complete = collector.statuses_complete(controller_ticks);
        let wait = deadline.saturating_duration_since(Instant::now());
        if wait.is_zero() {
            break;
        }
        let seen = if complete {
            match rx.try_recv() {
                Ok(seen) => seen,
                Err(_) => break,
            }
        } else {
            match rx.recv_timeout(wait) {
                Ok(seen) => seen,
                Err(_) => continue,
            }
        };
        // Only events and statuses: the run's ticks are all in.
        if matches!(
            seen,
            Seen::Event(_)
                | Seen::SimStatus(_)
                | Seen::ControllerStatus(_)
                | Seen::PlannerStatus(_)
        ) {
            collector.take(seen);
        }
    }
}

/// The MCAP recording of a run, if asked for: created before the run, fed by a recorder
/// tapping the run's network, closed after it.
struct Recording {
    path: Option<PathBuf>,
    file: Option<(
        std::sync::Arc<zenarm_recorder::foxglove::Context>,
        zenarm_recorder::McapFile,
    )>,
    /// Until the recorder has taken a state, a failure removes the (empty) file, so it is
    /// not in the way of a rerun.
    empty: Option<RemoveOnDrop>,
}

impl Recording {
    fn create(path: Option<&Path>) -> anyhow::Result<Self> {
        Ok(Self {
            path: path.map(Path::to_path_buf),
            file: match path {
                Some(path) => Some(zenarm_recorder::create_mcap(path)?),
                None => None,
            },
            empty: path.map(|p| RemoveOnDrop(p.to_path_buf())),
        })
    }

    /// Starts the recorder on `session` and waits until the command publisher `cmd`
    /// matches it (so it sees tick 0).
    fn tap(
        &self,
        session: &zenoh::Session,
        robot_name: &str,
        robot: &Robot,
        cmd: &Publisher<'_>,
    ) -> anyhow::Result<Option<zenarm_recorder::live::Tap>> {
        let Some((ctx, _)) = &self.file else {
            return Ok(None);
        };
        let recorder = zenarm_recorder::Recorder::new(
            ctx,
            robot_name,
            robot.clone(),
            zenarm_recorder::LogClock::Sim {
                epoch_ns: zenarm_recorder::now_ns(),
            },
        )?;
        let tap = zenarm_recorder::live::tap(session, robot_name, recorder)?;
        zenarm_runtime::wait_matched(cmd, STALL)?;
        Ok(Some(tap))
    }

    /// Stops the recorder once it has the last tick (unless the run failed) and closes
    /// the file; keeps it if it holds a state or the run succeeded. An error when the
    /// recorder did not see the last tick in time. `nodes` are the nodes whose status
    /// of the last tick the recording waits for too.
    fn finish(
        mut self,
        tap: Option<zenarm_recorder::live::Tap>,
        robot_name: &str,
        nodes: &[&str],
        last_tick: u64,
        run_ok: bool,
    ) -> anyhow::Result<()> {
        let (Some(tap), Some((_ctx, writer))) = (tap, self.file.take()) else {
            return Ok(());
        };
        // Wait for the last tick's state, distances and sim status (sent in that order,
        // so the tick's events are in by then too) and each answering node's status.
        let mut last_keys = vec![
            keys::state(robot_name)?,
            keys::distances(robot_name)?,
            keys::status(robot_name, "sim")?,
        ];
        for node in nodes {
            last_keys.push(keys::status(robot_name, node)?);
        }
        let complete = !run_ok || tap.wait_for_tick(&last_keys, last_tick, RECORDER_LAG);
        let recorder = tap.stop()?;
        let recorded_states = recorder.stats().joint_states;
        if recorder.stats().missed_ticks > 0 {
            eprintln!(
                "warning: the recording misses the states of {} ticks (dropped by Zenoh on \
                 the way to the recorder)",
                recorder.stats().missed_ticks
            );
        }
        drop(recorder);
        let path = self.path.as_deref().unwrap_or(Path::new("?"));
        writer
            .close()
            .map_err(|e| anyhow::anyhow!("cannot finish {}: {e}", path.display()))?;
        if (recorded_states > 0 || run_ok)
            && let Some(file) = self.empty.take()
        {
            file.keep();
        }
        if complete {
            Ok(())
        } else {
            Err(anyhow::anyhow!(
                "the recording {} is incomplete: the recorder did not see tick {last_tick} within {RECORDER_LAG:?}",
                path.display()
            ))
        }
    }
}

/// A file removed when this is dropped, unless kept.
struct RemoveOnDrop(PathBuf);

impl RemoveOnDrop {
    fn keep(self) {
        std::mem::forget(self);
    }
}

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    use zenarm_messages::{NodeCondition, NodeStatus};

    use super::*;

    /// Nodes that run on after the last tick (a lockstep run with nothing for the runner
    /// to answer) keep the queue full: the drain still ends, and keeps the run's ticks
    /// only. Before, it took messages until the queue was empty, and a run of the free
    /// circle under `qp` once never ended (the runner at 3.6 GB after 8 minutes).
    #[test]
    fn the_drain_ends_while_the_nodes_run_on() {
        let (tx, rx) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let producer = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut tick = 0;
                while !stop.load(Ordering::Relaxed) {
                    tick += 1;
                    let status = NodeStatus {
                        compute_us: 1.0,
                        condition: NodeCondition::Nominal,
                        ..NodeStatus::idle(tick, "")
                    };
                    if tx.send(Seen::SimStatus(status)).is_err() {
                        break;
                    }
                }
            })
        };
        let mut collector = Collector::new(0.5, 3, Planner::None);
        drain(&rx, &mut collector, 0);
        stop.store(true, Ordering::Relaxed);
        drop(rx);
        producer.join().expect("the producer");
        let record = collector.finish(1.0);
        assert_eq!(
            record.sim_tick_us,
            [1.0, 1.0, 1.0],
            "the steps to ticks 1..=3"
        );
    }
}
