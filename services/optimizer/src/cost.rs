//! The cost of a trajectory: the tracking term and the finite-difference smoothness
//! terms (velocity, acceleration, jerk; the stencils, reaching back before a moving
//! start), exact, term by term. The QP build ([`crate::qp_build`]) linearises the
//! same terms.

use zenarm_messages::PlanObjective;
use zenarm_model::Robot;

use crate::evaluate::Evaluator;
use crate::problem::Problem;
use crate::report;

/// The cost of a trajectory, term by term.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CostTerms {
    /// Tracking.
    pub tracking: f64,
    /// Smoothness terms together (and the posture term, when the problem has one).
    pub smoothness: f64,
    /// The report's obstacle penalty (0 for the constrained objective).
    pub clearance: f64,
}

impl CostTerms {
    /// The sum.
    pub fn total(&self) -> f64 {
        self.tracking + self.smoothness + self.clearance
    }
}

/// A finite-difference smoothness term, `weight * sum_j (sum_(k, c) c q_k[j] -
/// offset[j])^2` (no offset: 0). Indices below 0 are the fixed start's past
/// ([`start_history`]), constants. The posture term is one too: one waypoint, the
/// posture as its offset.
pub(crate) struct Stencil<'a> {
    pub(crate) terms: Vec<(isize, f64)>,
    pub(crate) weight: f64,
    pub(crate) offset: Option<&'a [f64]>,
}

impl Stencil<'_> {
    /// The term's residual for joint `j` of `x` (before squaring and weighting).
    pub(crate) fn residual(&self, x: &[Vec<f64>], history: &[Vec<f64>; 2], j: usize) -> f64 {
        let value: f64 = self
            .terms
            .iter()
            .map(|&(k, c)| c * point(x, history, k, j))
            .sum();
        value - self.offset.map_or(0.0, |o| o[j])
    }
}

/// `q_-1` and `q_-2` before a fixed start, from its velocity and acceleration (zero
/// when not given): `q_-1 = q_0 - v_0 dt`, `q_-2 = 2 q_-1 - q_0 + a_0 dt^2`, so the
/// backward differences at `q_0` are the start's velocity and acceleration. With them
/// the acceleration (and jerk) of the first steps costs what any other step's does: a
/// receding-horizon re-plan cannot change the arm's acceleration for free.
pub(crate) fn start_history(problem: &Problem) -> [Vec<f64>; 2] {
    let dt = problem.dt;
    let n = problem.start.len();
    let of =
        |v: &Option<Vec<f64>>, j: usize| v.as_ref().and_then(|v| v.get(j)).copied().unwrap_or(0.0);
    let q1: Vec<f64> = (0..n)
        .map(|j| problem.start[j] - of(&problem.start_velocity, j) * dt)
        .collect();
    let q2 = (0..n)
        .map(|j| 2.0 * q1[j] - problem.start[j] + of(&problem.start_acceleration, j) * dt * dt)
        .collect();
    [q1, q2]
}

/// Joint `j` of waypoint `k` of `x`, or of the start's past for `k < 0`.
pub(crate) fn point(x: &[Vec<f64>], history: &[Vec<f64>; 2], k: isize, j: usize) -> f64 {
    match usize::try_from(k) {
        Ok(k) => x[k][j],
        Err(_) => history[(-k - 1) as usize][j],
    }
}

/// The smoothness terms of `problem` over `q_0..q_T` (and, with a fixed start, the
/// differences that reach back before it).
pub(crate) fn smoothness_stencils(problem: &Problem) -> Vec<Stencil<'_>> {
    let t = problem.steps() as isize;
    let dt = problem.dt;
    let mut out = Vec::new();
    let mut push = |terms: Vec<(isize, f64)>, weight: f64| {
        out.push(Stencil {
            terms,
            weight,
            offset: None,
        })
    };
    match problem.objective {
        PlanObjective::Report => {
            for k in 1..=t {
                push(vec![(k, 1.0), (k - 1, -1.0)], 1.0);
            }
        }
        _ => {
            let w = &problem.weights;
            // A start with a given velocity (a re-plan from a moving arm) has a past the
            // differences reach back into. A plan from rest has only its acceleration
            // row: with the rest start's differences in the cost too, the offline plans
            // of the scenarios stopped converging within 100 iterations (the free
            // circle's took 35 without them).
            let back = if problem.free_start || problem.start_velocity.is_none() {
                0
            } else {
                2
            };
            if w.velocity > 0.0 {
                for k in 1..=t {
                    push(vec![(k, 1.0 / dt), (k - 1, -1.0 / dt)], w.velocity);
                }
            }
            if w.acceleration > 0.0 {
                let c = 1.0 / (dt * dt);
                for k in (1 - back.min(1))..t {
                    push(vec![(k + 1, c), (k, -2.0 * c), (k - 1, c)], w.acceleration);
                }
            }
            if w.jerk > 0.0 {
                let c = 1.0 / (dt * dt * dt);
                for k in (1 - back)..t - 1 {
                    push(
                        vec![(k + 2, c), (k + 1, -3.0 * c), (k, 3.0 * c), (k - 1, -c)],
                        w.jerk,
                    );
                }
            }
        }
    }
    if let Some(posture) = problem.posture.as_ref().filter(|p| p.weight > 0.0) {
        for k in problem.first_free()..=problem.steps() {
            out.push(Stencil {
                terms: vec![(k as isize, 1.0)],
                weight: posture.weight,
                offset: Some(&posture.reference),
            });
        }
    }
    out
}

/// The exact cost of `waypoints` for `problem`.
#[allow(clippy::needless_range_loop)] // joint j of several waypoints at once
pub fn cost_terms(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> CostTerms {
    let mut eval = Evaluator::new(robot, problem);
    let first = problem.first_free();
    let mut terms = CostTerms::default();
    let report = problem.objective == PlanObjective::Report;
    let w_track = if report {
        report::TRACKING_WEIGHT
    } else {
        problem.weights.tracking
    };
    for (k, q) in waypoints.iter().enumerate().skip(first) {
        let p = eval.flange_position(q);
        terms.tracking += w_track * (p - problem.targets[k]).norm_squared();
        if report {
            terms.clearance += report::penalty_at(problem, &p);
        }
    }
    let history = start_history(problem);
    for stencil in smoothness_stencils(problem) {
        for j in 0..robot.dof() {
            let v = stencil.residual(waypoints, &history, j);
            terms.smoothness += stencil.weight * v * v;
        }
    }
    terms
}
