//! The serving core: plan requests solved by the SQP ([`crate::sqp`]) and a plan with a
//! fixed start played back at the sim's rate ([`crate::playback`]), without Zenoh and
//! without a clock of its own.
//!
//! - A `PlanRequest` (its bytes, and a handle `Q` the node replies through) is decoded
//!   and checked against the server's bounds ([`PlanLimits`], `[optimizer]`: steps,
//!   iterations, obstacle parts, plans held at once); one whose obstacles come "from the
//!   sim" first asks the node for the sim's world ([`Served::NeedSnapshot`], answered
//!   through [`ServingCore::snapshot`]). A request out of bounds, or one that cannot be
//!   decoded, is answered at once with a `Failed` trajectory whose detail names the
//!   bound ([`Served::Reply`]).
//! - A request in bounds becomes a [`SolveJob`] ([`Served::Solve`]) for the node to run
//!   off its tick thread, one at a time, with its solve-time budget (the request's
//!   `max_solve_s` when > 0, never more than `optimizer.max_solve_s`): the SQP asks a
//!   `stop` closure after every iteration and ends at the budget with the status
//!   `IterationLimit` ([`crate::sqp::solve_until`]). The job's result ([`Solved`], with
//!   the solve time the node measured) comes back through [`ServingCore::solved`], which
//!   gives the reply. While a job runs the core keeps answering the states.
//! - A plan with a fixed start (`free_start = false`) is then executed: from the next
//!   JointState on, every tick N is answered with the plan's C2 spline at the time since
//!   the plan started plus one tick, its velocity as feed-forward; after the plan's end
//!   the last waypoint is held, or, when the node also tracks an MPC task, the plan is
//!   over: that state gets no answer from the plan ([`Playing::Over`]) and the states
//!   after it go to the tracking.
//! - When the sim goes away the plan being executed is dropped (it belonged to that
//!   sim's world and clock), and a plan still being solved is replied to but not played.
//! - A request's obstacle tracks become the problem's obstacle path
//!   ([`Problem::from_request`]): the SQP plans against the obstacles' motion it was told.
//! - The statuses of a plan being played carry `replans`: the plans this core has solved
//!   since it was built (a request that could not be decoded or resolved solved none).

use zenarm_config::optimizer::OptimizerConfig;
use zenarm_messages::{
    JointState, JointTarget, NodeStatus, ObstacleState, PlanObstacles, PlanRequest, SolveStatus,
    SolverStats, Trajectory, WorldSnapshot, decode,
};
use zenarm_model::Robot;

use crate::playback::Playback;
use crate::problem::Problem;
use crate::sqp::{SqpSettings, solve_until};
use crate::tracking::TickAnswer;

/// What a plan request asks of the node.
#[derive(Debug)]
pub enum Served<Q> {
    /// Reply `trajectory` through `to` (a refusal, a bad request, or a solved plan).
    Reply {
        /// The handle the request came with.
        to: Q,
        /// The answer.
        trajectory: Trajectory,
    },
    /// The request takes its obstacles from the sim: query the sim's world and hand it
    /// to [`ServingCore::snapshot`], which returns what comes next.
    NeedSnapshot,
    /// Solve this off the tick thread ([`SolveJob::run`]) and hand the result to
    /// [`ServingCore::solved`].
    Solve(Box<SolveJob<Q>>),
}

/// The server's bounds on plan requests (`[optimizer]`'s `max_plan_*`, `max_solve_s`,
/// `max_pending_plans`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanLimits {
    /// Most steps a request may ask for.
    pub max_steps: u32,
    /// Most SQP iterations a request may ask for.
    pub max_iterations: u32,
    /// Most primitive parts its obstacles may have in all (a compound counts its parts).
    pub max_obstacle_parts: u32,
    /// Longest a solve may take, s (a request may ask for less).
    pub max_solve_s: f64,
    /// Most requests held at once: being solved, queued, or waiting for the sim's world.
    pub max_pending: u32,
}

impl PlanLimits {
    /// The limits of `config`.
    pub fn from_config(config: &OptimizerConfig) -> Self {
        Self {
            max_steps: config.max_plan_steps,
            max_iterations: config.max_plan_iterations,
            max_obstacle_parts: config.max_plan_obstacle_parts,
            max_solve_s: config.max_solve_s,
            max_pending: config.max_pending_plans,
        }
    }

    /// Why `request` is refused, if it is: too many steps or iterations, or (once they
    /// are known: given, or the sim's) obstacles with too many parts.
    pub fn refusal(
        &self,
        request: &PlanRequest,
        obstacles: Option<&[ObstacleState]>,
    ) -> Option<String> {
        if request.steps > self.max_steps {
            return Some(format!(
                "refused: {} steps asked, the server takes at most {} (optimizer.max_plan_steps)",
                request.steps, self.max_steps
            ));
        }
        if request.max_iterations > self.max_iterations {
            return Some(format!(
                "refused: {} iterations asked, the server takes at most {} \
                 (optimizer.max_plan_iterations)",
                request.max_iterations, self.max_iterations
            ));
        }
        let obstacles = match (&request.obstacles, obstacles) {
            (PlanObstacles::Given(list), _) => list.as_slice(),
            (PlanObstacles::FromSim, Some(list)) => list,
            (PlanObstacles::FromSim, None) => return None,
        };
        let parts: usize = obstacles.iter().map(|o| o.shape.part_count()).sum();
        (parts > self.max_obstacle_parts as usize).then(|| {
            format!(
                "refused: {} obstacles of {parts} parts in all, the server takes at most {} \
                 parts (optimizer.max_plan_obstacle_parts)",
                obstacles.len(),
                self.max_obstacle_parts
            )
        })
    }

    /// The solve-time budget of `request`, s: its `max_solve_s` when it asks for one (> 0)
    /// shorter than the server's, else the server's.
    pub fn budget_s(&self, request: &PlanRequest) -> f64 {
        if request.max_solve_s > 0.0 {
            request.max_solve_s.min(self.max_solve_s)
        } else {
            self.max_solve_s
        }
    }
}

impl Default for PlanLimits {
    fn default() -> Self {
        Self::from_config(&OptimizerConfig::default())
    }
}

/// A plan request to solve off the tick thread.
#[derive(Debug)]
pub struct SolveJob<Q> {
    reply_to: Q,
    request: PlanRequest,
    sim_obstacles: Option<Vec<ObstacleState>>,
    budget_s: f64,
    epoch: u64,
}

impl<Q> SolveJob<Q> {
    /// The solve-time budget, s: the node stops the solve ([`SolveJob::run`]'s `stop`)
    /// this long after it started.
    pub fn budget_s(&self) -> f64 {
        self.budget_s
    }

    /// The request.
    pub fn request(&self) -> &PlanRequest {
        &self.request
    }

    /// Solves the request for `robot`, asking `stop` after every SQP iteration whether
    /// the budget has run out (the caller's clock: the solve reads none). The result's
    /// `solve_time_s` is 0 until the caller sets it ([`Solved::set_solve_time_s`]).
    pub fn run(self, robot: &Robot, stop: &mut dyn FnMut() -> bool) -> Solved<Q> {
        let (trajectory, solved) =
            solve_request_until(robot, &self.request, self.sim_obstacles.as_deref(), stop);
        Solved {
            reply_to: self.reply_to,
            trajectory,
            solved,
            free_start: self.request.free_start,
            epoch: self.epoch,
        }
    }
}

/// A [`SolveJob`]'s result, for [`ServingCore::solved`].
#[derive(Debug)]
pub struct Solved<Q> {
    reply_to: Q,
    trajectory: Trajectory,
    solved: bool,
    free_start: bool,
    epoch: u64,
}

impl<Q> Solved<Q> {
    /// The plan as it will be replied.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Sets the plan's `solve_time_s` (the node times the job).
    pub fn set_solve_time_s(&mut self, seconds: f64) {
        self.trajectory.stats.solve_time_s = seconds;
    }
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
    limits: PlanLimits,
    /// Jobs handed out and not back yet.
    in_flight: u32,
    /// Bumped when the sim goes: a job from before is replied to, not played.
    epoch: u64,
}

impl<Q> ServingCore<Q> {
    /// Serves plans for `robot`, played back at ticks of `dt` s, within the default
    /// [`PlanLimits`].
    pub fn new(robot: Robot, dt: f64) -> Self {
        Self {
            robot,
            dt,
            execution: None,
            waiting: None,
            plans: 0,
            limits: PlanLimits::default(),
            in_flight: 0,
            epoch: 0,
        }
    }

    /// Serves within `limits` instead.
    pub fn with_limits(mut self, limits: PlanLimits) -> Self {
        self.limits = limits;
        self
    }

    /// The limits served within.
    pub fn limits(&self) -> &PlanLimits {
        &self.limits
    }

    /// Jobs handed out ([`Served::Solve`]) whose result has not come back.
    pub fn in_flight(&self) -> u32 {
        self.in_flight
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
        let request = match decode::<PlanRequest>(payload) {
            Ok(request) => request,
            Err(e) => return refuse(reply_to, 1.0, format!("bad plan request: {e}")),
        };
        if self.in_flight >= self.limits.max_pending {
            return refuse(
                reply_to,
                request.dt_s,
                format!(
                    "refused: busy, {} plan requests already held (optimizer.max_pending_plans)",
                    self.in_flight
                ),
            );
        }
        if let Some(why) = self.limits.refusal(&request, None) {
            return refuse(reply_to, request.dt_s, why);
        }
        match request.obstacles {
            PlanObstacles::FromSim => {
                self.waiting = Some((request, reply_to));
                Served::NeedSnapshot
            }
            PlanObstacles::Given(_) => self.job(request, None, reply_to),
        }
    }

    /// The job of the request that asked for the sim's world (`None`: the sim did not
    /// answer: a `Failed` reply), or its refusal; `None` if no request waits.
    pub fn snapshot(&mut self, world: Option<&WorldSnapshot>) -> Option<Served<Q>> {
        let (request, reply_to) = self.waiting.take()?;
        let Some(world) = world else {
            let why = "the request takes its obstacles from the sim, which did not answer the \
                       Snapshot query"
                .to_owned();
            return Some(refuse(reply_to, request.dt_s, why));
        };
        if let Some(why) = self.limits.refusal(&request, Some(&world.obstacles)) {
            return Some(refuse(reply_to, request.dt_s, why));
        }
        Some(self.job(request, Some(world.obstacles.clone()), reply_to))
    }

    fn job(
        &mut self,
        request: PlanRequest,
        sim_obstacles: Option<Vec<ObstacleState>>,
        reply_to: Q,
    ) -> Served<Q> {
        self.in_flight = self.in_flight.saturating_add(1);
        Served::Solve(Box::new(SolveJob {
            reply_to,
            budget_s: self.limits.budget_s(&request),
            request,
            sim_obstacles,
            epoch: self.epoch,
        }))
    }

    /// A job's result: the reply, after which the plan is played when it has a fixed
    /// start (and was asked for before the sim last went away).
    pub fn solved(&mut self, result: Solved<Q>) -> Served<Q> {
        self.in_flight = self.in_flight.saturating_sub(1);
        let Solved {
            reply_to,
            trajectory: t,
            solved,
            free_start,
            epoch,
        } = result;
        if solved {
            self.plans = self.plans.saturating_add(1);
        }
        if !free_start && !t.waypoints.is_empty() {
            if epoch == self.epoch {
                self.execution = Some(Execution {
                    playback: Playback::new(t.waypoints.clone(), t.dt_s, self.robot.limits()),
                    first_tick: None,
                    iterations: t.stats.iterations,
                });
            } else {
                tracing::warn!("a plan solved for a sim that has gone: replied, not played");
            }
        }
        Served::Reply {
            to: reply_to,
            trajectory: t,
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
        self.epoch = self.epoch.wrapping_add(1);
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
/// by step, a stationarity tolerance of 1e-6 (the predicted decrease below which a
/// plan counts as converged: a few micrometres of tracking at these weights), and the
/// residual's convex curvature where an obstacle holds the flange more than 2 cm off
/// its target ([`SqpSettings::obstacle_curvature_residual_m`]).
pub fn served_settings() -> SqpSettings {
    SqpSettings {
        penalty: 1e4,
        tolerance: 1e-6,
        obstacle_curvature_residual_m: 0.02,
        ..SqpSettings::default()
    }
}

/// [`plan`], and whether a problem was solved (not: the request did not resolve to one).
fn solve_request(
    robot: &Robot,
    request: &PlanRequest,
    sim_obstacles: Option<&[ObstacleState]>,
) -> (Trajectory, bool) {
    solve_request_until(robot, request, sim_obstacles, &mut || false)
}

/// A `Failed` reply to `to` saying `why` (nothing solved).
fn refuse<Q>(to: Q, dt_s: f64, why: String) -> Served<Q> {
    tracing::warn!("plan request not solved: {why}");
    Served::Reply {
        to,
        trajectory: Trajectory {
            dt_s,
            waypoints: Vec::new(),
            stats: failed(why),
        },
    }
}

/// [`solve_request`] within `stop` ([`crate::sqp::solve_until`]).
fn solve_request_until(
    robot: &Robot,
    request: &PlanRequest,
    sim_obstacles: Option<&[ObstacleState]>,
    stop: &mut dyn FnMut() -> bool,
) -> (Trajectory, bool) {
    match Problem::from_request(robot, request, sim_obstacles) {
        Ok(problem) => {
            let solution = solve_until(robot, &problem, None, &served_settings(), stop);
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
