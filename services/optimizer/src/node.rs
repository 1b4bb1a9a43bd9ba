//! The optimizer node: plans on request and plays plans back at the sim's rate.
//!
//! Lifecycle: [`OptimizerNode::new`] loads the robot (no I/O); [`OptimizerNode::run`]
//! declares the `optimizer/plan` queryable, subscribes to `sim/state`, publishes on
//! `cmd/<source>` and `status/<source>` and holds the liveliness token
//! `alive/<source>`, until the shutdown signal.
//!
//! - A `PlanRequest` on `optimizer/plan` is solved by the SQP ([`crate::sqp`]); obstacles
//!   "from the sim" are fetched with a `Snapshot` control query first. The reply is the
//!   `Trajectory` with its statistics (`solve_time_s` measured here).
//! - A plan with a fixed start (`free_start = false`) is then executed: from the next
//!   JointState on, every tick N is answered on `cmd/<source>` with the plan's C2 spline
//!   ([`crate::playback`]) at the time since the plan started plus one tick, its velocity
//!   as feed-forward; after the plan's end the last waypoint is held. The sim follows it
//!   once `cmd/<source>` is its active source (`SelectSource`).
//! - Each answered tick publishes a `NodeStatus` (compute time, iterations of the plan).
//! - With `optimizer.mpc_task` set, the node also tracks that task by receding-horizon
//!   MPC ([`crate::mpc`]) whenever no plan is being executed (and again once a plan has
//!   ended): every `optimizer.mpc_replan_ticks` ticks it re-plans from the JointState
//!   (position and velocity) with the sim's obstacles (a `Snapshot` query every 0.05 s
//!   of sim time; if the sim does not answer, the last obstacles it gave), and it answers every
//!   tick with the current plan at the next tick's time; a repeated tick gets the same
//!   answer, a tick that goes backwards (a sim reset) drops the plan. Until the first plan
//!   exists it holds the measured position; while the last re-plan failed it follows the
//!   previous plan; a re-plan that ends infeasible (one SQP iteration may leave a capsule
//!   a little inside the safety distance) is followed. All three are reported as
//!   `Fallback`, with the reason. A state
//!   that does not fit the robot is not answered (`Fallback` status).
//! - When the sim's liveliness token goes away, the plan being executed is dropped (it
//!   belonged to that sim's world and clock), the MPC forgets its plan, and an `Idle`
//!   status says so; a new plan request starts again.
//! - A state with newer states queued behind it (the node was busy longer than a tick)
//!   is passed over: the newest one is answered.

use std::collections::VecDeque;
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    JointState, JointTarget, NodeCondition, NodeStatus, PlanRequest, SolveStatus, SolverStats,
    Trajectory, decode, encode, keys,
};
use zenarm_model::Robot;
use zenarm_runtime::Shutdown;
use zenoh::Wait;
use zenoh::query::Query;

use zenarm_config::scenario::Task;

use crate::mpc::{Mpc, MpcSettings};
use crate::playback::Playback;
use crate::problem::{Obstacle, Problem};
use crate::sqp::{SqpSettings, solve};

/// How long a `Snapshot` query for the sim's obstacles may take.
const SNAPSHOT_WAIT: Duration = Duration::from_secs(2);
/// The MPC's obstacles are refreshed from the sim this often (sim time, s): 20 Hz, while
/// it re-plans every `optimizer.mpc_replan_ticks` with the last ones. A `Snapshot` every
/// tick cost about as much as the re-plan itself (BENCHMARKS.md, the optimizer node).
const OBSTACLE_REFRESH_S: f64 = 0.05;

pub use zenarm_runtime::NodeError;

/// The newest of `state` and the states queued right behind it in `rx`, and how many
/// were passed over: a state with newer ones waiting is stale (the sim moved on while
/// the node was busy, a re-plan longer than a tick), and answering it would put the node
/// further behind. The first other message met stops the search and is kept in
/// `pending`, so that messages keep their order.
fn newest_state(
    mut state: JointState,
    rx: &Receiver<Inbound>,
    pending: &mut VecDeque<Inbound>,
) -> (JointState, usize) {
    let mut skipped = 0;
    while let Ok(next) = rx.try_recv() {
        match next {
            Inbound::State(newer) => {
                state = newer;
                skipped += 1;
            }
            other => {
                pending.push_back(other);
                break;
            }
        }
    }
    (state, skipped)
}

enum Inbound {
    State(JointState),
    Plan(Query),
    /// The sim's liveliness token went away.
    SimLost,
}

/// A plan being played back.
struct Execution {
    playback: Playback,
    first_tick: Option<u64>,
    iterations: u32,
}

/// The receding-horizon tracking of a task.
#[derive(Debug)]
struct Tracking {
    mpc: Mpc,
    task: Task,
    replan_ticks: u64,
    /// Tick of the last re-plan.
    last_plan_tick: Option<u64>,
    /// Sim time of the last obstacle snapshot asked for, s.
    last_snapshot_s: Option<f64>,
    /// The last tick answered and its target (re-sent for a repeated tick).
    answered: Option<(u64, JointTarget)>,
    last_status: Option<NodeStatus>,
    /// The sim's obstacles from the last snapshot that answered.
    obstacles: Option<Vec<Obstacle>>,
    /// Why the last re-plan did not give a new plan, while that holds.
    problem: Option<String>,
}

/// The optimizer node, built and ready to run.
#[derive(Debug)]
pub struct OptimizerNode {
    robot: Robot,
    name: String,
    source: String,
    dt: f64,
    tracking: Option<Tracking>,
}

impl OptimizerNode {
    /// Builds the node from the config (the robot model; the sim's tick for playback).
    pub fn new(config: &Config) -> Result<Self, NodeError> {
        let robot = Robot::from_config(config)?;
        let o = &config.optimizer;
        let tracking = o.mpc_task.clone().map(|task| Tracking {
            mpc: Mpc::new(
                robot.clone(),
                MpcSettings {
                    safety_distance_m: o.mpc_safety_distance_m,
                    ..MpcSettings::default()
                },
            ),
            task,
            replan_ticks: u64::from(o.mpc_replan_ticks.max(1)),
            last_plan_tick: None,
            last_snapshot_s: None,
            answered: None,
            last_status: None,
            obstacles: None,
            problem: None,
        });
        Ok(Self {
            robot,
            name: config.robot.name.clone(),
            source: o.source.clone(),
            dt: 1.0 / config.sim.rate_hz,
            tracking,
        })
    }

    /// Publishes under `cmd/<source>` instead of `cmd/optimizer`.
    pub fn with_source(mut self, source: &str) -> Self {
        source.clone_into(&mut self.source);
        self
    }

    /// Solves one request (obstacles from the sim must already be in `sim_obstacles`).
    pub fn plan(
        &self,
        request: &PlanRequest,
        sim_obstacles: Option<&[zenarm_messages::ObstacleState]>,
    ) -> Trajectory {
        let started = Instant::now();
        match Problem::from_request(&self.robot, request, sim_obstacles) {
            Ok(problem) => {
                let solution = solve(&self.robot, &problem, None, &SqpSettings::default());
                let mut stats = solution.stats;
                stats.solve_time_s = started.elapsed().as_secs_f64();
                Trajectory {
                    dt_s: problem.dt,
                    waypoints: solution.waypoints,
                    stats,
                }
            }
            Err(e) => Trajectory {
                dt_s: request.dt_s,
                waypoints: Vec::new(),
                stats: SolverStats {
                    status: SolveStatus::Failed,
                    iterations: 0,
                    banded_fallbacks: 0,
                    solve_time_s: started.elapsed().as_secs_f64(),
                    final_cost: 0.0,
                    min_clearance_m: 0.0,
                    history: Vec::new(),
                    detail: e.to_string(),
                },
            },
        }
    }

    /// Runs on `session` until `shutdown` is triggered.
    pub fn run(mut self, session: &zenoh::Session, shutdown: &Shutdown) -> Result<(), NodeError> {
        let robot = self.name.clone();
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
        let _states = zenarm_runtime::forward_samples(
            session,
            keys::state(&robot)?,
            tx.clone(),
            |bytes| decode(bytes).ok().map(Inbound::State),
        )?;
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
                let _ = tx.send(Inbound::Plan(query));
            })
            .wait()
            .map_err(NodeError::zenoh("declare the plan queryable"))?;
        let _alive = session
            .liveliness()
            .declare_token(keys::alive(&robot, &self.source)?)
            .wait()
            .map_err(NodeError::zenoh("declare the liveliness token"))?;
        tracing::info!(robot = %robot, source = %self.source, "optimizer node running");
        let mut execution: Option<Execution> = None;
        let mut pending: VecDeque<Inbound> = VecDeque::new();
        while !shutdown.is_triggered() {
            let message = match pending.pop_front() {
                Some(m) => m,
                None => match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(m) => m,
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => break,
                },
            };
            let message = match message {
                Inbound::State(state) if pending.is_empty() => {
                    let (state, skipped) = newest_state(state, &rx, &mut pending);
                    if skipped > 0 {
                        tracing::debug!(skipped, tick = state.tick, "answering the newest state");
                    }
                    Inbound::State(state)
                }
                m => m,
            };
            match message {
                Inbound::SimLost => {
                    // Stop executing: the plan belonged to that sim's world and time.
                    if execution.take().is_some() {
                        tracing::warn!("the sim's liveliness token went away; plan dropped");
                    }
                    if let Some(tracking) = self.tracking.as_mut() {
                        tracking.reset();
                    }
                    let _ = status
                        .put(encode(&NodeStatus::idle(
                            0,
                            "the sim is gone (its liveliness token was dropped)",
                        )))
                        .wait();
                }
                Inbound::Plan(query) => {
                    let payload = query
                        .payload()
                        .map(|p| p.to_bytes().into_owned())
                        .unwrap_or_default();
                    let trajectory = match decode::<PlanRequest>(&payload) {
                        Ok(request) => {
                            let sim_obstacles = match request.obstacles {
                                zenarm_messages::PlanObstacles::FromSim => {
                                    zenarm_runtime::world_snapshot(session, &robot, SNAPSHOT_WAIT)
                                        .map(|world| world.obstacles)
                                }
                                _ => None,
                            };
                            let t = self.plan(&request, sim_obstacles.as_deref());
                            if !request.free_start && !t.waypoints.is_empty() {
                                execution = Some(Execution {
                                    playback: Playback::new(
                                        t.waypoints.clone(),
                                        t.dt_s,
                                        self.robot.limits(),
                                    ),
                                    first_tick: None,
                                    iterations: t.stats.iterations,
                                });
                            }
                            t
                        }
                        Err(e) => Trajectory {
                            dt_s: 1.0,
                            waypoints: Vec::new(),
                            stats: SolverStats {
                                status: SolveStatus::Failed,
                                iterations: 0,
                                banded_fallbacks: 0,
                                solve_time_s: 0.0,
                                final_cost: 0.0,
                                min_clearance_m: 0.0,
                                history: Vec::new(),
                                detail: format!("bad plan request: {e}"),
                            },
                        },
                    };
                    if let Err(e) = query.reply(plan_key.as_str(), encode(&trajectory)).wait() {
                        tracing::warn!("cannot answer a plan request: {e}");
                    }
                }
                Inbound::State(state) => {
                    let Some(run) = execution.as_mut() else {
                        if let Some(tracking) = self.tracking.as_mut() {
                            let started = Instant::now();
                            let (target, node_status) =
                                tracking.answer(&state, self.dt, session, &robot);
                            let mut node_status = node_status;
                            node_status.compute_us = started.elapsed().as_secs_f64() * 1e6;
                            if let Some(target) = target
                                && let Err(e) = cmd.put(encode(&target)).wait()
                            {
                                tracing::warn!("cannot publish a target: {e}");
                            }
                            let _ = status.put(encode(&node_status)).wait();
                        }
                        continue;
                    };
                    let started = Instant::now();
                    let first = *run.first_tick.get_or_insert(state.tick);
                    let t = (state.tick.saturating_sub(first) + 1) as f64 * self.dt;
                    if self.tracking.is_some() && t > run.playback.duration() {
                        // The plan is over: back to tracking the MPC task (from the next
                        // state; a waiting lockstep sim re-sends this one).
                        execution = None;
                        continue;
                    }
                    let (q, qd) = run.playback.sample(t);
                    let target = encode(&JointTarget {
                        tick: state.tick,
                        q,
                        qd: Some(qd),
                    });
                    let compute_us = started.elapsed().as_secs_f64() * 1e6;
                    if let Err(e) = cmd.put(target).wait() {
                        tracing::warn!("cannot publish a target: {e}");
                    }
                    let _ = status
                        .put(encode(&NodeStatus {
                            tick: state.tick,
                            compute_us,
                            condition: NodeCondition::Nominal,
                            solver_iterations: run.iterations,
                            active_constraints: 0,
                            min_distance_m: None,
                        }))
                        .wait();
                }
            }
        }
        tracing::info!("optimizer node stopping");
        Ok(())
    }

    /// Runs the node on a thread of its own until `shutdown`, then closes `session`.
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

impl Tracking {
    /// The target answering `state` (re-planning first when one is due) and the status
    /// to publish with it (`compute_us` left to the caller); no target for a state that
    /// does not fit the robot.
    fn answer(
        &mut self,
        state: &JointState,
        dt: f64,
        session: &zenoh::Session,
        robot: &str,
    ) -> (Option<JointTarget>, NodeStatus) {
        let mut status = NodeStatus {
            tick: state.tick,
            compute_us: 0.0,
            condition: NodeCondition::Nominal,
            solver_iterations: 0,
            active_constraints: 0,
            min_distance_m: None,
        };
        let n = self.mpc.robot().dof();
        if self.mpc.robot().check_q(&state.q).is_err() || state.qd.len() != n {
            status.condition = NodeCondition::Fallback {
                detail: format!(
                    "a JointState of {} positions and {} velocities does not fit this {n}-joint robot",
                    state.q.len(),
                    state.qd.len()
                ),
            };
            return (None, status);
        }
        // A repeat of the tick just answered (a waiting lockstep sim re-sends it): the
        // same answer again, no re-plan.
        if let Some((tick, target)) = &self.answered
            && *tick == state.tick
        {
            return (
                Some(target.clone()),
                self.last_status.clone().unwrap_or(status),
            );
        }
        // Time went backwards (the sim was reset): the plan belongs to another run.
        if self
            .answered
            .as_ref()
            .is_some_and(|(tick, _)| state.tick < *tick)
        {
            self.forget_plan();
        }
        let due = self
            .last_plan_tick
            .is_none_or(|t| state.tick >= t + self.replan_ticks)
            || self.mpc.sample(state.sim_time_s).is_none();
        if due {
            self.last_plan_tick = Some(state.tick);
            // The sim's obstacles, asked for every OBSTACLE_REFRESH_S of sim time (a
            // Snapshot round trip costs about as much as a re-plan); if the sim does not
            // answer, the last ones it gave.
            let refresh = self.obstacles.is_none()
                || self
                    .last_snapshot_s
                    .is_none_or(|t| state.sim_time_s >= t + OBSTACLE_REFRESH_S - 1e-9);
            if refresh {
                self.last_snapshot_s = Some(state.sim_time_s);
                if let Some(world) = zenarm_runtime::world_snapshot(session, robot, SNAPSHOT_WAIT) {
                    self.obstacles =
                        Some(world.obstacles.iter().map(Obstacle::from_state).collect());
                }
            }
            match &self.obstacles {
                Some(obstacles) => {
                    let stats = self.mpc.solve(
                        state.sim_time_s,
                        &state.q,
                        &state.qd,
                        &self.task,
                        obstacles.clone(),
                    );
                    status.solver_iterations = stats.iterations;
                    self.problem = match stats.status {
                        SolveStatus::Failed => Some(if stats.detail.is_empty() {
                            "following the previous plan: the last re-plan failed".to_owned()
                        } else {
                            format!(
                                "following the previous plan: the last re-plan failed ({})",
                                stats.detail
                            )
                        }),
                        // The MPC follows it (the next re-plan refines it): say so.
                        SolveStatus::Infeasible => Some(format!(
                            "following a plan that is not feasible ({})",
                            stats.detail
                        )),
                        _ => None,
                    };
                    status.min_distance_m = Some(stats.min_clearance_m);
                }
                None => {
                    self.problem =
                        Some("no obstacle snapshot from the sim yet: not planning".into());
                }
            }
        }
        let (q, qd) = match self.mpc.sample(state.sim_time_s + dt) {
            Some(plan) => plan,
            None => {
                status.condition = NodeCondition::Fallback {
                    detail: format!(
                        "holding the measured position: {}",
                        self.problem.as_deref().unwrap_or("no MPC plan yet")
                    ),
                };
                (state.q.clone(), vec![0.0; n])
            }
        };
        if let (NodeCondition::Nominal, Some(problem)) = (&status.condition, &self.problem) {
            status.condition = NodeCondition::Fallback {
                detail: problem.clone(),
            };
        }
        let target = JointTarget {
            tick: state.tick,
            q,
            qd: Some(qd),
        };
        self.answered = Some((state.tick, target.clone()));
        self.last_status = Some(status.clone());
        (Some(target), status)
    }

    /// Forgets the plan and when the last re-plan and snapshot were (the sim was reset:
    /// the next state re-plans with fresh obstacles).
    fn forget_plan(&mut self) {
        self.mpc.reset();
        self.last_plan_tick = None;
        self.last_snapshot_s = None;
    }

    /// Forgets the plan and the obstacles (the sim went away).
    fn reset(&mut self) {
        self.forget_plan();
        self.answered = None;
        self.last_status = None;
        self.obstacles = None;
        self.problem = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(tick: u64) -> Inbound {
        Inbound::State(JointState {
            tick,
            sim_time_s: tick as f64 / 240.0,
            q: vec![0.0; 7],
            qd: vec![0.0; 7],
            torque: vec![0.0; 7],
            flange: zenarm_messages::Pose::at([0.0; 3]),
        })
    }

    #[test]
    fn a_state_with_newer_ones_queued_is_passed_over_and_other_messages_keep_their_place() {
        let (tx, rx) = channel();
        for m in [state(1), state(2), state(3), Inbound::SimLost, state(4)] {
            tx.send(m).expect("send");
        }
        let Ok(Inbound::State(first)) = rx.recv() else {
            panic!("a state first")
        };
        let mut pending = VecDeque::new();
        let (newest, skipped) = newest_state(first, &rx, &mut pending);
        assert_eq!((newest.tick, skipped), (3, 2));
        assert!(matches!(pending.pop_front(), Some(Inbound::SimLost)));
        assert!(pending.is_empty());
        // The state after the other message is still queued, untouched.
        assert!(matches!(rx.try_recv(), Ok(Inbound::State(s)) if s.tick == 4));
        // Nothing queued: the state itself.
        let (same, skipped) = newest_state(newest, &rx, &mut pending);
        assert_eq!((same.tick, skipped), (3, 0));
    }
}
