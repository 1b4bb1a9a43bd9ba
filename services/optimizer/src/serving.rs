//! The serving core: plan requests solved by the SQP ([`crate::sqp`]) and a plan with a
//! fixed start played back at the sim's rate ([`crate::playback`]), without Zenoh and
//! without a clock of its own.
//!
//! - A `PlanRequest` (its bytes, and a handle `Q` the node replies through) is decoded
//!   and solved; one whose obstacles come "from the sim" first asks the node for the
//!   sim's world ([`Served::NeedSnapshot`], answered through [`ServingCore::snapshot`]).
//!   The reply is the `Trajectory` with its statistics; `solve_time_s` is left 0 for the
//!   node, which measures the call that solved it ([`Served::Reply`]'s `timed`).
//! - A plan with a fixed start (`free_start = false`) is then executed: from the next
//!   JointState on, every tick N is answered with the plan's C2 spline at the time since
//!   the plan started plus one tick, its velocity as feed-forward; after the plan's end
//!   the last waypoint is held, or, when the node also tracks an MPC task, the plan is
//!   over: that state gets no answer from the plan ([`Playing::Over`]) and the states
//!   after it go to the tracking.
//! - When the sim goes away the plan being executed is dropped (it belonged to that
//!   sim's world and clock).
//! - A request's obstacle tracks become the problem's obstacle path
//!   ([`Problem::from_request`]): the SQP plans against the obstacles' motion it was told.
//! - The statuses of a plan being played carry `replans`: the plans this core has solved
//!   since it was built (a request that could not be decoded or resolved solved none).

use zenarm_messages::{
    JointState, JointTarget, NodeStatus, ObstacleState, PlanObstacles, PlanRequest, SolveStatus,
    SolverStats, Trajectory, WorldSnapshot, decode,
};
use zenarm_model::Robot;

use crate::playback::Playback;
use crate::problem::Problem;
use crate::sqp::{SqpSettings, solve};
use crate::tracking::TickAnswer;

/// What a plan request asks of the node.
#[derive(Debug)]
pub enum Served<Q> {
    /// Reply `trajectory` through `to`. With `timed`, the node sets the trajectory's
    /// `solve_time_s` to the time the call took (a request that could not be decoded
    /// was not solved: its 0 stays).
    Reply {
        /// The handle the request came with.
        to: Q,
        /// The answer.
        trajectory: Trajectory,
        /// Whether the call solved a problem (and `solve_time_s` is to be measured).
        timed: bool,
    },
    /// The request takes its obstacles from the sim: query the sim's world and hand it
    /// to [`ServingCore::snapshot`], which returns the reply.
    NeedSnapshot,
}

/// What a state means for the plan being played.
#[derive(Debug, Clone, PartialEq)]
pub enum Playing {
    /// No plan is being played.
    Idle,
    /// The plan's answer for this tick.
    Answer(TickAnswer),
    /// The plan is over (and `hand_over` was asked): it is dropped and this state is
    /// not answered (a waiting lockstep sim re-sends it).
    Over,
}

/// A plan being played back.
#[derive(Debug)]
struct Execution {
    playback: Playback,
    first_tick: Option<u64>,
    iterations: u32,
}

/// Plan requests and the plan being played, between messages.
#[derive(Debug)]
pub struct ServingCore<Q> {
    robot: Robot,
    /// The sim's tick, s.
    dt: f64,
    execution: Option<Execution>,
    /// The request waiting for the sim's world, and its reply handle.
    waiting: Option<(PlanRequest, Q)>,
    /// Plans solved since the core was built.
    plans: u64,
}

impl<Q> ServingCore<Q> {
    /// Serves plans for `robot`, played back at ticks of `dt` s.
    pub fn new(robot: Robot, dt: f64) -> Self {
        Self {
            robot,
            dt,
            execution: None,
            waiting: None,
            plans: 0,
        }
    }

    /// Plans solved since the core was built (every status of a plan being played
    /// carries it as `replans`).
    pub fn plans(&self) -> u64 {
        self.plans
    }

    /// Whether a plan is being played.
    pub fn is_playing(&self) -> bool {
        self.execution.is_some()
    }

    /// Whether a request waits for [`ServingCore::snapshot`].
    pub fn awaits_snapshot(&self) -> bool {
        self.waiting.is_some()
    }

    /// Drops the request waiting for its snapshot (it gets no reply).
    pub fn abandon_snapshot(&mut self) {
        self.waiting = None;
    }

    /// A plan request's bytes, replied to through `reply_to`. A request handed in while
    /// another waits for its snapshot replaces it (that one gets no reply).
    pub fn request(&mut self, payload: &[u8], reply_to: Q) -> Served<Q> {
        self.waiting = None;
        match decode::<PlanRequest>(payload) {
            Ok(request) => match request.obstacles {
                PlanObstacles::FromSim => {
                    self.waiting = Some((request, reply_to));
                    Served::NeedSnapshot
                }
                _ => self.serve(&request, None, reply_to),
            },
            Err(e) => Served::Reply {
                to: reply_to,
                trajectory: Trajectory {
                    dt_s: 1.0,
                    waypoints: Vec::new(),
                    stats: failed(format!("bad plan request: {e}")),
                },
                timed: false,
            },
        }
    }

    /// Solves the request that asked for the sim's world (`None`: the sim did not
    /// answer); `None` if no request waits.
    pub fn snapshot(&mut self, world: Option<&WorldSnapshot>) -> Option<Served<Q>> {
        let (request, reply_to) = self.waiting.take()?;
        let sim_obstacles = world.map(|w| w.obstacles.as_slice());
        Some(self.serve(&request, sim_obstacles, reply_to))
    }

    /// Solves `request` and starts playing the plan when it has a fixed start.
    fn serve(
        &mut self,
        request: &PlanRequest,
        sim_obstacles: Option<&[ObstacleState]>,
        reply_to: Q,
    ) -> Served<Q> {
        let (t, solved) = solve_request(&self.robot, request, sim_obstacles);
        if solved {
            self.plans = self.plans.saturating_add(1);
        }
        if !request.free_start && !t.waypoints.is_empty() {
            self.execution = Some(Execution {
                playback: Playback::new(t.waypoints.clone(), t.dt_s, self.robot.limits()),
                first_tick: None,
                iterations: t.stats.iterations,
            });
        }
        Served::Reply {
            to: reply_to,
            trajectory: t,
            timed: true,
        }
    }

    /// The plan's answer to `state`. With `hand_over` (the node tracks an MPC task), a
    /// state past the plan's end ends the plan instead of holding its last waypoint.
    pub fn state(&mut self, state: &JointState, hand_over: bool) -> Playing {
        let Some(run) = self.execution.as_mut() else {
            return Playing::Idle;
        };
        let first = *run.first_tick.get_or_insert(state.tick);
        let t = state.tick.saturating_sub(first).saturating_add(1) as f64 * self.dt;
        if hand_over && t > run.playback.duration() {
            // The plan is over: back to tracking the MPC task (from the next state; a
            // waiting lockstep sim re-sends this one).
            self.execution = None;
            return Playing::Over;
        }
        let (q, qd) = run.playback.sample(t);
        Playing::Answer(TickAnswer {
            target: Some(JointTarget {
                tick: state.tick,
                q,
                qd: Some(qd),
            }),
            status: {
                let mut status = NodeStatus::nominal(state.tick);
                status.solver_iterations = run.iterations;
                status.replans = self.plans;
                status
            },
        })
    }

    /// The sim went away: drops the plan being played (and a request waiting for the
    /// sim's world); whether a plan was being played.
    pub fn sim_lost(&mut self) -> bool {
        self.waiting = None;
        self.execution.take().is_some()
    }
}

/// Solves one request (obstacles from the sim must already be in `sim_obstacles`);
/// `solve_time_s` is left 0 for the caller to measure.
pub fn plan(
    robot: &Robot,
    request: &PlanRequest,
    sim_obstacles: Option<&[ObstacleState]>,
) -> Trajectory {
    solve_request(robot, request, sim_obstacles).0
}

/// The SQP settings of a served plan: the defaults with an initial clearance penalty of
/// 1e4 per metre, above the tracking term's pull into an obstacle on the path (`2 w_t
/// |e|`, a few hundred per metre with the weights plans use), so that the exact penalty
/// enforces the clearance from the first iterations instead of raising the penalty step
/// by step, and a stationarity tolerance of 1e-6 (the predicted decrease below which a
/// plan counts as converged: a few micrometres of tracking at these weights).
pub fn served_settings() -> SqpSettings {
    SqpSettings {
        penalty: 1e4,
        tolerance: 1e-6,
        ..SqpSettings::default()
    }
}

/// [`plan`], and whether a problem was solved (not: the request did not resolve to one).
fn solve_request(
    robot: &Robot,
    request: &PlanRequest,
    sim_obstacles: Option<&[ObstacleState]>,
) -> (Trajectory, bool) {
    match Problem::from_request(robot, request, sim_obstacles) {
        Ok(problem) => {
            let solution = solve(robot, &problem, None, &served_settings());
            let t = Trajectory {
                dt_s: problem.dt,
                waypoints: solution.waypoints,
                stats: solution.stats,
            };
            (t, true)
        }
        Err(e) => {
            let t = Trajectory {
                dt_s: request.dt_s,
                waypoints: Vec::new(),
                stats: failed(e.to_string()),
            };
            (t, false)
        }
    }
}

/// The statistics of a request that was not solved.
fn failed(detail: String) -> SolverStats {
    SolverStats {
        status: SolveStatus::Failed,
        iterations: 0,
        banded_fallbacks: 0,
        solve_time_s: 0.0,
        final_cost: 0.0,
        min_clearance_m: 0.0,
        history: Vec::new(),
        detail,
    }
}
