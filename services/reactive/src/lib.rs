//! zenarm's reactive controllers: one joint target per sim tick, computed from what the
//! sim published for that tick.
//!
//! - [`seed::SeedController`]: the report's controller, faithfully (circular target,
//!   vertical lift `kappa / (d^2 + eps)` inside a trigger distance, exponential filter,
//!   damped least squares IK without joint limits). Its defects are kept on purpose:
//!   they are what the comparison measures.
//! - [`qp::QpController`] (the default): a velocity QP solved with Clarabel every tick;
//!   flange velocity tracking with a posture term, velocity dampers between every close
//!   capsule-obstacle pair (relaxed by the least violation when they cannot all hold),
//!   joint position, velocity and acceleration limits, and a braking fallback when the
//!   solver fails.
//!
//! - `hybrid`: the same QP controller tracking a planner's plan in joint space (a
//!   [`PlanSample`] per tick: position and velocity feed-forward), the flange task as a
//!   secondary term, its dampers and joint bounds as `qp`'s; without a plan, exactly
//!   `qp`.
//!
//! All are pure cores: [`Controller::step`] takes the tick's [`JointState`], its
//! [`Distances`] and the [`FlangeTarget`] to reach (and, for `hybrid`, the plan's
//! sample if there is a valid plan: [`Controller::step_with_plan`]), and returns the
//! [`JointTarget`] answering that tick plus a [`StepReport`].
//!
//! [`ReactiveCore`] is the node's logic around the controller: which state and distances
//! make a tick, repeated and backward ticks, which goal to track, the state timeout and
//! the sim's loss, and (hybrid) which plan is current and whether it is valid; decoded messages and a clock value in, what to publish out. No Zenoh,
//! no clock read in either: the node ([`node::ReactiveNode`]) forwards what it receives,
//! times the core's answer and publishes.
//!
//! The formulation, its references and its parameters are in `services/reactive/README.md`.

mod core;
pub mod node;
mod plans;
pub mod qp;
mod qp_problem;
pub mod seed;

use nalgebra::Vector3;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{Distances, JointState, JointTarget};
use zenarm_model::Robot;

pub use core::{Command, Inbound, Outputs, ReactiveCore};
pub use node::{NodeError, ReactiveNode};

/// Where the flange should be at the end of the tick being answered, and how fast that
/// point moves (feed-forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlangeTarget {
    /// Position at the end of the tick, world frame, m.
    pub position: Vector3<f64>,
    /// Velocity of the target, world frame, m/s.
    pub velocity: Vector3<f64>,
}

/// Where a plan has the joints at the end of the tick being answered, and how fast they
/// move there (the hybrid's joint tracking target).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanSample {
    /// Joint positions, rad.
    pub q: Vec<f64>,
    /// Joint velocities, rad/s.
    pub qd: Vec<f64>,
}

/// How a tick went, for the node's status.
#[derive(Debug, Clone, PartialEq)]
pub enum Condition {
    /// The controller's problem was solved (or, for `seed`, its IK ran).
    Nominal,
    /// The QP's dampers could not all hold with the joint bounds (an obstacle inside the
    /// safety distance, or closing faster than the limits allow): the relaxation (least
    /// total damper violation, then the cost) was solved instead, leaving or avoiding the
    /// obstacle as fast as the limits permit. Reported as `Degraded` on the wire
    /// (commanding without its whole problem), never as the braking `Fallback`.
    Relaxed {
        /// The total damper slack used (the sum over the rows of their violations), m/s.
        slack_m_s: f64,
        /// Why the hard problem had no solution (Clarabel's status).
        detail: String,
    },
    /// The solver failed on the hard problem and on its relaxation (numerical trouble,
    /// the iteration cap): braking within the acceleration limits. The string says why.
    Fallback(String),
}

/// What one tick did besides the target.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// How it went.
    pub condition: Condition,
    /// Solver (or IK) iterations.
    pub iterations: u32,
    /// Constraints in the problem beyond the joint bounds (velocity dampers).
    pub active_constraints: u32,
    /// Smallest capsule-obstacle distance in the input, m (`None`: no obstacle).
    pub min_distance_m: Option<f64>,
}

/// Why a tick could not be computed at all (the input does not fit the model).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    /// The state's joint vectors do not fit the robot.
    #[error("the joint state has {got} joints, the model {expected}")]
    WrongLength {
        /// Joints of the model.
        expected: usize,
        /// Joints in the state.
        got: usize,
    },
    /// The distances refer to a link or capsule the model does not have.
    #[error("distances name link {link} of a model with {links} links")]
    UnknownLink {
        /// The link index received.
        link: usize,
        /// Links of the model.
        links: usize,
    },
}

/// Either strategy behind one interface.
#[derive(Debug)]
pub enum Controller {
    /// The report's controller.
    Seed(Box<seed::SeedController>),
    /// The QP controller.
    Qp(Box<qp::QpController>),
    /// The QP controller tracking a plan (the hybrid's reactive layer).
    Hybrid(Box<qp::QpController>),
}

impl Controller {
    /// Builds the configured strategy for `robot`, ticking every `dt` seconds, with
    /// `home` as the posture the QP pulls towards.
    pub fn new(robot: Robot, config: &ReactiveConfig, home: &[f64], dt: f64) -> Self {
        match config.strategy {
            ReactiveStrategy::Seed => Controller::Seed(Box::new(seed::SeedController::new(
                robot,
                config.seed.clone(),
            ))),
            ReactiveStrategy::Qp => Controller::Qp(Box::new(qp::QpController::new(
                robot,
                config.qp.clone(),
                home,
                dt,
            ))),
            ReactiveStrategy::Hybrid => Controller::Hybrid(Box::new(qp::QpController::hybrid(
                robot,
                config.qp.clone(),
                config.hybrid.clone(),
                home,
                dt,
            ))),
        }
    }

    /// The strategy's name.
    pub fn strategy(&self) -> ReactiveStrategy {
        match self {
            Controller::Seed(_) => ReactiveStrategy::Seed,
            Controller::Qp(_) => ReactiveStrategy::Qp,
            Controller::Hybrid(_) => ReactiveStrategy::Hybrid,
        }
    }

    /// Answers `state` (tick N): the target for the step from tick N to N+1 (for
    /// `hybrid`: without a plan, as `qp`).
    pub fn step(
        &mut self,
        state: &JointState,
        distances: &Distances,
        target: &FlangeTarget,
    ) -> Result<(JointTarget, StepReport), StepError> {
        self.step_with_plan(state, distances, target, None)
    }

    /// As [`step`](Self::step), `hybrid` tracking `plan` (the current plan's sample at the
    /// end of the tick) when there is one; `seed` and `qp` ignore it.
    pub fn step_with_plan(
        &mut self,
        state: &JointState,
        distances: &Distances,
        target: &FlangeTarget,
        plan: Option<&PlanSample>,
    ) -> Result<(JointTarget, StepReport), StepError> {
        match self {
            Controller::Seed(c) => c.step(state, distances, target),
            Controller::Qp(c) => c.step(state, distances, target),
            Controller::Hybrid(c) => c.step_with_plan(state, distances, target, plan),
        }
    }

    /// Forgets everything carried between ticks (after a sim reset or a gap).
    pub fn reset(&mut self) {
        match self {
            Controller::Seed(c) => c.reset(),
            Controller::Qp(c) | Controller::Hybrid(c) => c.reset(),
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        match self {
            Controller::Seed(c) => c.robot(),
            Controller::Qp(c) | Controller::Hybrid(c) => c.robot(),
        }
    }
}

fn check_state(robot: &Robot, state: &JointState) -> Result<(), StepError> {
    let n = robot.dof();
    for len in [state.q.len(), state.qd.len()] {
        if len != n {
            return Err(StepError::WrongLength {
                expected: n,
                got: len,
            });
        }
    }
    Ok(())
}
