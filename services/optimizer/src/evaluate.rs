//! Exact evaluation of waypoints for the SQP and its checks: flange positions and
//! Jacobians, every capsule-obstacle signed distance (the geometry crate's, as the sim
//! measures them) with its gradient in `q`, the clearance of a whole trajectory.

use nalgebra::{Matrix6xX, Vector3};
use zenarm_geometry::capsule_distance;
use zenarm_messages::PlanObjective;
use zenarm_model::{Frame, PosedCapsule, Robot};

use crate::problem::Problem;

/// Distances of one waypoint: every capsule against every obstacle.
#[derive(Debug, Clone)]
pub(crate) struct PairDistance {
    pub(crate) link: usize,
    /// To the obstacle's surface less its margin ([`crate::problem::Obstacle::margin_m`]).
    pub(crate) distance: f64,
    /// That margin, m.
    pub(crate) margin: f64,
    pub(crate) witness: Vector3<f64>,
    pub(crate) normal: Vector3<f64>,
}

/// Evaluates waypoints exactly: flange positions, Jacobians and distances.
pub(crate) struct Evaluator<'a> {
    robot: &'a Robot,
    problem: &'a Problem,
    frames: Vec<Frame>,
    capsules: Vec<PosedCapsule>,
    jacobian: Matrix6xX<f64>,
}

impl<'a> Evaluator<'a> {
    pub(crate) fn new(robot: &'a Robot, problem: &'a Problem) -> Self {
        Self {
            robot,
            problem,
            frames: Vec::new(),
            capsules: Vec::new(),
            jacobian: Matrix6xX::zeros(robot.dof()),
        }
    }

    /// Flange position and its whole 6xN Jacobian (linear rows, then angular) at `q`.
    pub(crate) fn flange(&mut self, q: &[f64]) -> (Vector3<f64>, &Matrix6xX<f64>) {
        self.fk(q);
        let ee = self.robot.end_effector();
        let _ = self
            .robot
            .jacobian_into(&self.frames, ee, &Vector3::zeros(), &mut self.jacobian);
        (self.frames[ee].translation, &self.jacobian)
    }

    /// Flange position at `q` (no Jacobian).
    pub(crate) fn flange_position(&mut self, q: &[f64]) -> Vector3<f64> {
        self.fk(q);
        self.frames
            .get(self.robot.end_effector())
            .map_or(Vector3::repeat(f64::NAN), |f| f.translation)
    }

    fn fk(&mut self, q: &[f64]) {
        if self
            .robot
            .forward_kinematics_into(q, &mut self.frames)
            .is_err()
        {
            // Only reachable with a wrong-length q, which `Problem` rules out.
            self.frames.clear();
        }
    }

    /// Every capsule-obstacle distance at `q`, waypoint `k` (obstacles posed for `k`).
    pub(crate) fn pairs(&mut self, k: usize, q: &[f64]) -> Vec<PairDistance> {
        self.fk(q);
        self.robot
            .posed_capsules_into(&self.frames, &mut self.capsules);
        let mut out = Vec::new();
        for (o, obstacle) in self.problem.obstacles.iter().enumerate() {
            let pose = self.problem.obstacle_pose(o, k);
            for (i, capsule) in self.capsules.iter().enumerate() {
                let d = capsule_distance(capsule, i as u16, &pose, &obstacle.geometry.parts);
                out.push(PairDistance {
                    link: capsule.link_index,
                    distance: d.distance_m - obstacle.margin_m,
                    margin: obstacle.margin_m,
                    witness: Vector3::from(d.point_on_robot),
                    normal: Vector3::from(d.normal),
                });
            }
        }
        out
    }

    /// `d(distance)/dq` of a pair at `q` (frames of `q` current).
    pub(crate) fn distance_gradient(&mut self, pair: &PairDistance) -> Vec<f64> {
        let frame = &self.frames[pair.link];
        let local = frame.rotation.transpose() * (pair.witness - frame.translation);
        let _ = self
            .robot
            .jacobian_into(&self.frames, pair.link, &local, &mut self.jacobian);
        (0..self.robot.dof())
            .map(|j| {
                -pair
                    .normal
                    .dot(&self.jacobian.fixed_view::<3, 1>(0, j).into_owned())
            })
            .collect()
    }
}

/// Every capsule-obstacle distance at `q` (waypoint `k`) with its gradient in `q`
/// (`-J_w^T n` at the witness point): what the subproblem linearises (exposed for
/// gradient checks).
pub fn distances_and_gradients(
    robot: &Robot,
    problem: &Problem,
    k: usize,
    q: &[f64],
) -> Vec<(f64, Vec<f64>)> {
    let mut eval = Evaluator::new(robot, problem);
    let pairs = eval.pairs(k, q);
    pairs
        .iter()
        .map(|p| (p.distance, eval.distance_gradient(p)))
        .collect()
}

/// Largest clearance violation `max(0, safety - d)` over every waypoint, capsule and
/// obstacle, exact (`d` less the obstacle's margin); and the smallest distance (to the
/// obstacles' surfaces).
pub fn clearance(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> (f64, f64) {
    let mut eval = Evaluator::new(robot, problem);
    let mut worst: f64 = 0.0;
    let mut min = zenarm_geometry::FAR_M;
    for (k, q) in waypoints.iter().enumerate() {
        for pair in eval.pairs(k, q) {
            worst = worst.max(problem.safety_distance_m - pair.distance);
            min = min.min(pair.distance + pair.margin);
        }
    }
    (worst.max(0.0), min)
}

/// Sum of the clearance violations `max(0, safety - d)` over the free waypoints, every
/// capsule and obstacle, exact (0 for the report's objective, which has no clearance
/// rows).
pub(crate) fn violation_sum(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> f64 {
    if problem.objective == PlanObjective::Report {
        return 0.0;
    }
    let mut eval = Evaluator::new(robot, problem);
    let mut sum = 0.0;
    for (k, q) in waypoints.iter().enumerate().skip(problem.first_free()) {
        for p in eval.pairs(k, q) {
            sum += (problem.safety_distance_m - p.distance).max(0.0);
        }
    }
    sum
}
