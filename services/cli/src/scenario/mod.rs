//! `zenarm scenario run`: a scenario end to end over Zenoh.
//!
//! The runner starts the nodes the strategy needs on an in-process Zenoh router
//! (loopback, port chosen by the OS), each on its own session, and drives the run as a
//! Zenoh client: every tick it publishes each obstacle's pose for the next tick (tagged
//! with that tick: in lockstep the sim waits for them) and, for the built-in `script`
//! strategy, the scripted joint target answering the tick on `cmd/script`. The `seed`
//! and `qp` strategies run the reactive node (on `cmd/seed` or `cmd/qp`, tracking the
//! scenario's task, keeping the scenario's safety distance plus
//! `reactive.qp.safety_margin_m`). It records what the sim and the controller publish
//! and computes the metrics from it ([`metrics`]).
//!
//! ```text
//! zenarm scenario run config/scenarios/front-circle-static-sphere.toml --json out.json
//! ```

pub mod metrics;
pub mod planned;
mod shapes;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use anyhow::Context;
use zenarm_config::scenario::Scenario;
use zenarm_config::{Config, ReactiveStrategy, TimeMode};
use zenarm_messages::{
    Distances, JointState, JointTarget, NodeCondition, NodeStatus, ObstacleAction, ObstacleUpdate,
    Pose, SimEvent, decode, encode, keys,
};
use zenarm_model::Robot;
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;

pub use metrics::{Metrics, RunRecord};
pub use shapes::wire_shape;

use crate::UsageError;

/// The strategies zenarm knows, and whether this build has them.
pub const STRATEGIES: [(&str, bool); 5] = [
    ("script", true),
    ("seed", true),
    ("qp", true),
    ("sqp", true),
    ("mpc", true),
];

/// How long the runner waits for the sim before giving up.
const STALL: Duration = Duration::from_secs(20);

enum Seen {
    State(JointState),
    Distances(Distances),
    Event(SimEvent),
    SimStatus(NodeStatus),
    ControllerStatus(NodeStatus),
}

/// How a scenario runs, besides its strategy.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Against the wall clock at the sim's rate instead of in lockstep.
    pub realtime: bool,
    /// Record every message of the run to this MCAP file (a Zenoh subscriber of its own
    /// on the run's router, logging on the sim's clock).
    pub record: Option<PathBuf>,
}

/// How long the recorder may lag behind the run's last tick before the recording is
/// called incomplete.
const RECORDER_LAG: Duration = Duration::from_secs(10);

/// Runs `scenario` under `strategy`; lockstep unless `realtime`.
pub fn run(
    config: &Config,
    scenario: &Scenario,
    strategy: &str,
    realtime: bool,
) -> anyhow::Result<(Metrics, RunRecord)> {
    let options = RunOptions {
        realtime,
        ..RunOptions::default()
    };
    run_with(config, scenario, strategy, &options)
}

/// Runs `scenario` under `strategy` with `options`.
pub fn run_with(
    config: &Config,
    scenario: &Scenario,
    strategy: &str,
    options: &RunOptions,
) -> anyhow::Result<(Metrics, RunRecord)> {
    let realtime = options.realtime;
    match STRATEGIES.iter().find(|(name, _)| *name == strategy) {
        Some((_, true)) => {}
        Some((name, false)) => {
            return Err(
                UsageError(format!("the {name} strategy is not part of this build yet")).into(),
            );
        }
        None => {
            let names: Vec<&str> = STRATEGIES.iter().map(|(n, _)| *n).collect();
            return Err(UsageError(format!(
                "unknown strategy {strategy:?}; known: {}",
                names.join(", ")
            ))
            .into());
        }
    }
    let reactive = match strategy {
        "seed" => Some(ReactiveStrategy::Seed),
        "qp" => Some(ReactiveStrategy::Qp),
        _ => None,
    };
    let script = match (reactive, strategy) {
        (Some(_), _) | (None, "sqp" | "mpc") => None,
        (None, _) => Some(scenario.script.as_ref().ok_or_else(|| {
            UsageError(format!(
                "scenario {:?} has no [script] for the script strategy",
                scenario.name
            ))
        })?),
    };
    let robot = Robot::from_config_unchecked(config).context("cannot load the robot model")?;
    if let Err(e) = robot.check_q(&scenario.start) {
        return Err(UsageError(format!("scenario start: {e}")).into());
    }

    // The sqp strategy plans the whole scenario before the run starts.
    let planned = (strategy == "sqp").then(|| {
        let started = Instant::now();
        let mut p = planned::plan(&robot, scenario);
        p.stats.solve_time_s = started.elapsed().as_secs_f64();
        p
    });
    // The mpc strategy re-plans from the recorded state every few ticks.
    let mut mpc = (strategy == "mpc").then(|| planned::mpc(&robot, scenario));
    let mut mpc_stats: Vec<zenarm_messages::SolverStats> = Vec::new();
    let mut config = config.clone();
    config.sim.mode = if realtime {
        TimeMode::Realtime
    } else {
        TimeMode::Lockstep
    };
    config.sim.start = scenario.start.clone();
    config.sim.default_source = strategy.to_owned();
    config.sim.lockstep.wait_for_active_source = true;
    config.sim.lockstep.obstacles = scenario.obstacles.iter().map(|o| o.id.clone()).collect();
    config.sim.lockstep.timeout_s = config.sim.lockstep.timeout_s.max(5.0);
    if let Some(kind) = reactive {
        let r = &mut config.reactive;
        r.strategy = kind;
        r.source = strategy.to_owned();
        r.task = Some(scenario.task.clone());
        r.qp.safety_distance_m = scenario.safety_distance_m + r.qp.safety_margin_m;
    }
    config.validate()?;
    let robot_name = config.robot.name.clone();
    let dt = 1.0 / config.sim.rate_hz;
    let last_tick = (scenario.duration_s / dt).round() as u64;

    // Create the recording first: a path that cannot be written fails before the run.
    let recording = match &options.record {
        Some(path) => Some(zenarm_recorder::create_mcap(path)?),
        None => None,
    };
    // Until the recorder has taken a state, a failure removes the (empty) file, so it is
    // not in the way of a rerun.
    let mut empty_recording = options.record.clone().map(RemoveOnDrop);
    let net = LoopbackNet::new()?;
    let driver = net.session()?;
    let (tx, rx) = channel::<Seen>();
    let forward = zenarm_runtime::forward_samples::<Seen>;
    let _states = forward(&driver, keys::state(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::State)
    })?;
    let _distances = forward(&driver, keys::distances(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::Distances)
    })?;
    let _events = forward(&driver, keys::events(&robot_name)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::Event)
    })?;
    let _sim_status = forward(
        &driver,
        keys::status(&robot_name, "sim")?,
        tx.clone(),
        |b| decode(b).ok().map(Seen::SimStatus),
    )?;
    let _controller_status = forward(&driver, keys::status(&robot_name, strategy)?, tx, |b| {
        decode(b).ok().map(Seen::ControllerStatus)
    })?;
    // In lockstep nothing the driver sends may be lost, to the sim or to a recorder.
    let congestion = if realtime {
        zenoh::qos::CongestionControl::Drop
    } else {
        zenoh::qos::CongestionControl::Block
    };
    let publisher = |key: String| {
        driver
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish on {key}: {e}"))
    };
    let cmd = publisher(keys::cmd(&robot_name, strategy)?)?;
    let obstacle_pubs = scenario
        .obstacles
        .iter()
        .map(|o| Ok((o, publisher(keys::obstacle(&robot_name, &o.id)?)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;

    // The recorder subscribes before any node runs: waiting until the driver's command
    // publisher matches it (nothing else subscribes yet) makes sure it sees tick 0.
    // From then on the recorder's `**` subscriber matches every publisher of the driver,
    // so the later `wait_matched` calls return at once; that is safe because the driver
    // publishes nothing before it has received the sim's tick 0 (the sim's subscribers
    // are declared before its first state).
    let recorder_session = net.session()?;
    let tap = match &recording {
        Some((ctx, _)) => {
            let recorder = zenarm_recorder::Recorder::new(
                ctx,
                &robot_name,
                robot.clone(),
                zenarm_recorder::LogClock::Sim {
                    epoch_ns: zenarm_recorder::now_ns(),
                },
            )?;
            let tap = zenarm_recorder::live::tap(&recorder_session, &robot_name, recorder)?;
            zenarm_runtime::wait_matched(&cmd, STALL)?;
            Some(tap)
        }
        None => None,
    };
    let shutdown = Shutdown::new();
    let controller = match reactive {
        Some(_) => {
            let node = ReactiveNode::new(&config)?;
            let handle = node.spawn(net.session()?, shutdown.clone())?;
            let alive = keys::alive(&robot_name, strategy)?;
            if let Err(e) = zenarm_runtime::wait_alive(&driver, &alive, STALL) {
                shutdown.trigger();
                let _ = handle.join();
                return Err(e);
            }
            Some(handle)
        }
        None => None,
    };
    let node = SimNode::new(&config)?;
    let sim_session = net.session()?;
    let sim = node.spawn(sim_session, shutdown.clone())?;
    let result = (|| -> anyhow::Result<RunRecord> {
        if script.is_some() || planned.is_some() || mpc.is_some() {
            zenarm_runtime::wait_matched(&cmd, STALL)?;
        }
        for (_, p) in &obstacle_pubs {
            zenarm_runtime::wait_matched(p, STALL)?;
        }
        let start = Instant::now();
        let mut record = RunRecord {
            dt_s: dt,
            ..RunRecord::default()
        };
        let mut states: BTreeMap<u64, JointState> = BTreeMap::new();
        let mut distances: BTreeMap<u64, Distances> = BTreeMap::new();
        let mut statuses = Statuses::default();
        let mut expected = 0u64;
        while expected <= last_tick {
            match rx.recv_timeout(STALL) {
                Ok(Seen::SimStatus(s)) => statuses.sim(s),
                Ok(Seen::ControllerStatus(s)) => statuses.controller(s),
                Ok(Seen::State(s)) if s.tick >= expected => {
                    states.entry(s.tick).or_insert(s);
                }
                Ok(Seen::Distances(d)) if d.tick >= expected => {
                    distances.entry(d.tick).or_insert(d);
                }
                Ok(Seen::Event(e)) => record.events.push(e),
                Ok(_) => continue,
                Err(RecvTimeoutError::Timeout) => {
                    anyhow::bail!("the sim published nothing for {STALL:?} (at tick {expected})")
                }
                Err(RecvTimeoutError::Disconnected) => anyhow::bail!("the sim's streams closed"),
            }
            // Answer every tick whose state and distances are both in.
            while let (Some(s), Some(_)) = (states.get(&expected), distances.get(&expected)) {
                let tick = s.tick;
                if tick < last_tick {
                    let compute = Instant::now();
                    let t_next = (tick + 1) as f64 * dt;
                    let updates: Vec<(usize, Vec<u8>)> = obstacle_pubs
                        .iter()
                        .enumerate()
                        .map(|(i, (o, _))| {
                            let update = ObstacleUpdate {
                                apply_at_tick: (!realtime).then_some(tick + 1),
                                action: ObstacleAction::Set {
                                    pose: Pose::at(o.motion.position(t_next)),
                                    shape: None,
                                },
                            };
                            (i, encode(&update))
                        })
                        .collect();
                    if let Some(mpc) = mpc.as_mut()
                        && tick.is_multiple_of(planned::MPC_REPLAN_TICKS)
                    {
                        let t_now = tick as f64 * dt;
                        let obstacles = planned::obstacles_at(scenario, t_now);
                        mpc_stats.push(mpc.solve(t_now, &s.q, &s.qd, &scenario.task, obstacles));
                    }
                    let target = match (script, &planned) {
                        (Some(script), _) => {
                            let q = script.q(t_next);
                            let q_now = script.q(tick as f64 * dt);
                            let qd = q.iter().zip(&q_now).map(|(a, b)| (a - b) / dt).collect();
                            Some(encode(&JointTarget {
                                tick,
                                q,
                                qd: Some(qd),
                            }))
                        }
                        (None, Some(p)) => {
                            let (q, qd) = p.playback.sample(t_next);
                            Some(encode(&JointTarget {
                                tick,
                                q,
                                qd: Some(qd),
                            }))
                        }
                        (None, None) => {
                            mpc.as_ref().and_then(|m| m.sample(t_next)).map(|(q, qd)| {
                                encode(&JointTarget {
                                    tick,
                                    q,
                                    qd: Some(qd),
                                })
                            })
                        }
                    };
                    if target.is_some() {
                        record
                            .controller_tick_us
                            .push(compute.elapsed().as_secs_f64() * 1e6);
                    }
                    if tick == 0 {
                        // Add every obstacle with its shape at its start pose first.
                        for (o, p) in &obstacle_pubs {
                            let add = ObstacleUpdate {
                                apply_at_tick: None,
                                action: ObstacleAction::Set {
                                    pose: Pose::at(o.motion.position(0.0)),
                                    shape: Some(wire_shape(&o.shape)),
                                },
                            };
                            p.put(encode(&add))
                                .wait()
                                .map_err(|e| anyhow::anyhow!("put: {e}"))?;
                        }
                    }
                    for (i, bytes) in updates {
                        obstacle_pubs[i]
                            .1
                            .put(bytes)
                            .wait()
                            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
                    }
                    if let Some(target) = target {
                        cmd.put(target)
                            .wait()
                            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
                    }
                }
                if let (Some(s), Some(d)) = (states.remove(&expected), distances.remove(&expected))
                {
                    record.states.push(s);
                    record.distances.push(d);
                }
                expected += 1;
                if expected > last_tick {
                    break;
                }
            }
        }
        record.wall_time_s = start.elapsed().as_secs_f64();
        // Events and statuses of the last ticks may still be in flight: wait a little
        // for the statuses the run must have, and take what has arrived.
        let controller_ticks = if reactive.is_some() { last_tick } else { 0 };
        let deadline = Instant::now() + Duration::from_millis(500);
        loop {
            let complete = statuses.sim_us.len() as u64 >= last_tick
                && statuses.controller_us.len() as u64 >= controller_ticks;
            let wait = deadline.saturating_duration_since(Instant::now());
            let seen = if complete || wait.is_zero() {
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
            match seen {
                Seen::Event(e) => record.events.push(e),
                Seen::SimStatus(s) => statuses.sim(s),
                Seen::ControllerStatus(s) => statuses.controller(s),
                _ => {}
            }
        }
        statuses.into_record(&mut record, last_tick);
        record.plan = planned.as_ref().map(|p| p.stats.clone());
        if !mpc_stats.is_empty() {
            record.solver_iterations = mpc_stats.iter().map(|s| f64::from(s.iterations)).collect();
            record.fallback_ticks = Some(
                mpc_stats
                    .iter()
                    .filter(|s| s.status == zenarm_messages::SolveStatus::Failed)
                    .count(),
            );
        }
        Ok(record)
    })();
    shutdown.trigger();
    let sim_result = sim
        .join()
        .map_err(|_| anyhow::anyhow!("the sim thread panicked"))?;
    let controller_result = match controller {
        Some(handle) => Some(
            handle
                .join()
                .map_err(|_| anyhow::anyhow!("the controller thread panicked"))?,
        ),
        None => None,
    };
    let recorded = match (tap, recording) {
        (Some(tap), Some((_ctx, writer))) => {
            // Wait for the last tick's state, distances and sim status: they are sent in
            // that order, so the tick's events are in by then too.
            let sim_keys = [
                keys::state(&robot_name)?,
                keys::distances(&robot_name)?,
                keys::status(&robot_name, "sim")?,
            ];
            let complete = result.is_err() || tap.wait_for_tick(&sim_keys, last_tick, RECORDER_LAG);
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
            let path = options.record.as_deref().unwrap_or(Path::new("?"));
            writer
                .close()
                .map_err(|e| anyhow::anyhow!("cannot finish {}: {e}", path.display()))?;
            if (recorded_states > 0 || result.is_ok())
                && let Some(file) = empty_recording.take()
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
        _ => Ok(()),
    };
    let _ = recorder_session.close().wait();
    let _ = driver.close().wait();
    let record = result?;
    recorded?;
    sim_result?;
    if let Some(r) = controller_result {
        r?;
    }
    let metrics = metrics::compute(scenario, strategy, &robot, &record);
    Ok((metrics, record))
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

/// Per-tick statuses of the sim and the controller, one per tick (the first wins).
#[derive(Default)]
struct Statuses {
    sim_us: BTreeMap<u64, f64>,
    controller_us: BTreeMap<u64, f64>,
    iterations: BTreeMap<u64, u32>,
    fallback_ticks: usize,
}

impl Statuses {
    fn sim(&mut self, s: NodeStatus) {
        self.sim_us.entry(s.tick).or_insert(s.compute_us);
    }

    fn controller(&mut self, s: NodeStatus) {
        if matches!(s.condition, NodeCondition::Idle { .. }) {
            return;
        }
        if self.controller_us.insert(s.tick, s.compute_us).is_none() {
            self.iterations.insert(s.tick, s.solver_iterations);
            if matches!(s.condition, NodeCondition::Fallback { .. }) {
                self.fallback_ticks += 1;
            }
        }
    }

    /// Moves the figures of the run's ticks into `record`: the sim's steps that produced
    /// ticks 1..=T, the controller's answers to ticks 0..T.
    fn into_record(self, record: &mut RunRecord, last_tick: u64) {
        record.sim_tick_us = self.sim_us.range(1..=last_tick).map(|(_, v)| *v).collect();
        if !self.controller_us.is_empty() {
            record.controller_tick_us = self
                .controller_us
                .range(..last_tick)
                .map(|(_, v)| *v)
                .collect();
            record.solver_iterations = self
                .iterations
                .range(..last_tick)
                .map(|(_, v)| f64::from(*v))
                .collect();
            record.fallback_ticks = Some(self.fallback_ticks);
        }
    }
}
