//! zenarm's trajectory optimizer: SQP on Clarabel over joint waypoints, with hard joint
//! position, velocity and acceleration limits and whole-arm clearance ([`sqp`]); the
//! report's own problem and objective for comparison ([`report`]), minimised by projected
//! Newton ([`newton`]); and the request
//! resolution shared by the node and the CLI ([`problem`]); and smooth playback of a
//! plan at the sim's rate ([`playback`]); receding-horizon MPC on the same SQP
//! ([`mpc`]), its subproblems solved by a banded interior-point method ([`ipm`]); the
//! hybrid's planner: plans over seconds with the obstacles as sensed and predicted
//! ([`sensed`]), re-planned when the world departs from them ([`hybrid`],
//! [`hybrid_plan`]); a scenario's offline plan request ([`scenario_plan`]).
//! Beside the SQP loop: exact evaluation (`evaluate`), the cost (`cost`), the
//! subproblem's assembly (`qp_build`) and its solve and solver choice (`qp_solve`),
//! reached through [`sqp`].
//!
//! The cores are pure: no Zenoh, no clock (the caller times a solve and fills
//! `solve_time_s`). The node's logic is a core too ([`core::OptimizerCore`]: plan
//! requests and playback in [`serving`], MPC tracking of a task in [`tracking`]), driven
//! by messages and the sim's ticks; [`node::OptimizerNode`] serves it on Zenoh.

mod banded;
pub mod core;
mod cost;
pub mod drive;
mod evaluate;
pub mod hybrid;
pub mod hybrid_plan;
pub mod ipm;
pub mod mpc;
pub mod newton;
pub mod node;
pub mod playback;
pub mod problem;
mod qp_build;
mod qp_solve;
pub mod report;
pub mod scenario_plan;
pub mod sensed;
pub mod serving;
pub mod sparse;
pub mod sqp;
pub mod tracking;
mod warm_start;

pub use core::{Inbound, Mailbox, OptimizerCore, Output};
pub use hybrid::{HybridAnswer, HybridCore, HybridOutput, Trigger};
pub use hybrid_plan::{HybridSettings, Plan, PlanJob, PlanResult};
pub use mpc::{Mpc, MpcSettings};
pub use node::{NodeError, OptimizerNode};
pub use playback::Playback;
pub use problem::{Obstacle, Problem, ProblemError};
pub use sqp::{CostTerms, QpSolver, Solution, SqpSettings, solve, solve_sqp};
