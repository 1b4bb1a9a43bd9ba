//! The QP controller: every tick, one small convex QP over the joint velocities,
//! solved with Clarabel.
//!
//! Decision variable: `x = qdot`, the joint velocity held over the coming tick. The
//! controller integrates its own joint reference `q_r` (`q_r += qdot dt`, kept within
//! `max_lead_rad` of the measured joints) and sends `(q_r, qdot)` to the sim's PD drive,
//! so the drive gets a smooth position target with velocity feed-forward.
//!
//! ```text
//! minimise   w_t |J_f(q_r) x - v*|^2 + w_p |x - k_p (q_home - q_r)|^2 + w_v |x|^2
//!            + w_s |x - x_prev|^2
//! subject to lo <= x <= hi                                  (joint bounds, below)
//!            n_i^T J_i(q) x <= xi (d_i - d_s) / b + n_i^T v_obs,i [- escape_i]
//!                          (every pair i with d_i < d_s + b, the influence distance;
//!                           relaxed by the least violation when they cannot all hold)
//! ```
//!
//! - Tracking (resolved-rate control, Whitney 1969): `v* = v_target + sat(K_p e)` with
//!   `e` the flange position error of the reference, the correction saturated at
//!   `max_correction_m_s`.
//! - Posture: a weighted secondary term pulling towards the home posture. It acts in the
//!   freedom the tracking term leaves (a weighted-sum hierarchy, as in Kanoun et al.
//!   2011's soft levels; the weights are 3 orders apart).
//! - Velocity dampers (Faverjon & Tournassoud 1987; Kanoun, Lamiraux & Wieber 2011,
//!   eq. 9): for a robot point with unit normal `n` towards the obstacle, the distance
//!   changes as `d' = n^T v_obs - n^T J x`; bounding the approach by
//!   `xi (d - d_s) / b` (b = `influence_band_m`) makes `d` converge at most exponentially to `d_s` and
//!   never cross it in continuous time, and pushes the arm out when `d < d_s`. The
//!   obstacle's normal speed `n^T v_obs` is estimated from the sim's witness points on
//!   the obstacle over two ticks: for a convex obstacle the witness slides tangentially,
//!   so its normal component is the obstacle's own normal velocity.
//!   `J` is the Jacobian of the witness point on the robot at the measured joints.
//!   Pairs on links whose Jacobian is zero along `n` (the fixed base) are skipped: no
//!   joint velocity can move them. An obstacle closing at `c > xi` is taken in from
//!   `d_s + b c / xi`, where its bound `xi (d - d_s) / b - c` is zero, rather than from
//!   `d_s + b`, where the bound would step at once to a retreat at `c - xi` that the
//!   acceleration band cannot follow.
//! - Hybrid, with a plan (a controller built by [`QpController::hybrid`], stepped with
//!   [`QpController::step_with_plan`]): the primary term is joint tracking,
//!   `w_j |x - x_plan|^2` with `x_plan = qd_p + K (q_p - q_r - qd_p dt)`, where
//!   `(q_p, qd_p)` is the plan at the end of the tick: the plan's velocity, plus the gain
//!   times the part of the plan's position at the tick's end that the velocity alone
//!   would not reach from the reference (0 on a plan followed exactly, so no lag is
//!   built in). The flange tracking term stays as a secondary one, weighted
//!   `task_weight` instead of `w_t`; posture, smoothing, the dampers (with their
//!   relaxation) and the joint bounds are unchanged: the plan never overrides
//!   clearance or limits against the obstacles as the sim reports them now. Without a
//!   plan the problem is exactly the one above.
//! - Smoothing: `w_s |x - x_prev|^2` penalises the change of velocity between ticks, a
//!   first-order low-pass on the command that spreads fast manoeuvres (going around an
//!   obstacle on the path) over more ticks, keeping joint motion above 2 Hz small. It
//!   costs little in free tracking: the change a smooth task needs per tick is tiny.
//! - Joint bounds, per joint: the velocity limit, the acceleration limit around the
//!   previous command (`|x - x_prev| <= a dt`), and the position limits less a margin,
//!   both as the one-tick bound `(q_max - q_r) / dt` and the braking bound
//!   `sqrt(2 a (q_max - q_r))` so that the joint can always stop in time, and (gain
//!   `k` = `joint_limit_gain_per_s` > 0) `k (q_max - q_r)`, an exponential approach with
//!   time constant `1/k`: a joint meeting it at speed `v` decelerates at `k v`, falling
//!   with the speed, where the braking bound alone would stop it at the full
//!   acceleration limit, a step in acceleration that shows as jitter. When the
//!   acceleration band and the position band do not overlap (a start outside the
//!   limits), the acceleration band wins at its end nearest the position band.
//! - Escape: deeper than `d_s - safety_margin_m` (in a scenario run: inside the
//!   scenario's own safety distance, the margin being the lag allowance the controller
//!   adds) a damper's right-hand side also subtracts `sqrt(2 a depth)`
//!   (a = `escape_acceleration_m_s2`), the fastest escape speed from which the point can
//!   still slow down to the damper's own demand at that boundary. The damper alone would
//!   only push the arm out exponentially (rate `xi / b`, 0.3 s per e-fold with the
//!   defaults); with it the arm leaves in finite time. Above that depth the rows are
//!   exactly the dampers above.
//! - Relaxation, when the hard problem has no solution (the dampers and the joint bounds
//!   cannot all hold: an obstacle inside the safety distance, or closing faster than the
//!   dampers and the acceleration band allow): each damper row gets a slack,
//!   `n_i^T J_i x - s_i <= rhs_i`, `s_i >= 0`, and the problem is solved lexicographically,
//!   (1) with rows of two obstacles or more, the least worst violation `min max s_i`
//!   within the joint bounds, (2) the least total violation `min sum s_i` with no `s_i`
//!   above that (plus 1e-6 for rounding and the allowance below), then (3) the tick's
//!   cost with `sum s_i` at most that (plus the solver's tolerance, and, with
//!   `relaxation_allowance` eta > 0, plus `min(eta (s_mid - s*), s*)`, `s_mid` the
//!   violation at the middle of the joint band: a share of this tick's possible
//!   reduction left to the cost, the same share for stage (1)'s bound; see the README)
//!   and the same bound per row. Stage (1) is for obstacles on opposite sides: pinched
//!   between two, every motion along the line between them leaves the total violation
//!   the same, and the least total alone let the cost (the task) carry the arm onto one
//!   of them (two spheres closing at 0.4 m/s from each side: 32.9 mm where the safety
//!   distance is 50; BENCHMARKS.md, session 20); the least worst keeps the arm between
//!   them. With one obstacle it is skipped: tried there, it lengthened the unannounced
//!   sphere's way back from 0.54 to 1.31 s. Stages (2) and (3) are the L1
//!   exact penalty `cost + rho sum s_i` in its limit `rho -> infinity`: for any finite
//!   rho, the penalty is exact (a feasible problem keeps `s = 0` and its solution) only
//!   when rho exceeds every damper's Lagrange multiplier (Nocedal & Wright, Numerical
//!   Optimization, 2nd ed., Thm 17.3), and those have no a priori bound (a row's
//!   multiplier grows as its `|n^T J|` shrinks and with the task's speed); a large rho in
//!   one Clarabel problem, in turn, loosens its solution, since Clarabel's residuals are
//!   relative to `|q|`, which then holds rho (measured: rho = 1e4 moved `x` by up to
//!   4e-3 rad/s on feasible ticks, at tolerance 1e-7). Two stages need no weight and keep
//!   the cost's scale. On such a tick the arm reduces the dampers' violation as fast as
//!   the joint bounds permit: it moves out of the margin, or away from the fast obstacle,
//!   at the acceleration limit, instead of braking into it. The hard problem is always
//!   tried first, so a tick it solves is exactly what it was without the relaxation. The
//!   controller reports such a tick as [`Condition::Relaxed`] with the total slack
//!   (`Degraded` on the wire: commanding without its whole problem, not braking).
//! - Fallback, for the solver failing only: when Clarabel returns no solution for the
//!   relaxation's violation stages either (iteration limit, numerical trouble) or a point
//!   that misses a constraint by more than 1e-6, the command brakes (a failure of the
//!   last, cost stage alone leaves the least violation's point, a relaxed tick) along its previous direction as
//!   fast as the acceleration limits allow, the report says why, and the next tick
//!   resumes.

use nalgebra::{DMatrix, DVector, Matrix3xX, Matrix6xX, Vector3};
use zenarm_config::QpConfig;
use zenarm_config::fast_obstacle::MarginRule;
use zenarm_config::reactive::HybridConfig;
use zenarm_messages::{Distances, JointState, JointTarget};
use zenarm_model::{Frame, JointLimits, Robot};

use crate::{Condition, FlangeTarget, PlanSample, StepError, StepReport, check_state};

pub use crate::qp_problem::{DamperRow, Problem, Solution, SolveFailure};

#[derive(Debug, Clone, Default)]
struct ObstacleWitnesses {
    id: String,
    points: Vec<[f64; 3]>,
    /// Each pair's obstacle normal speed (signed: positive away from the robot), m/s.
    speeds: Vec<f64>,
    /// The fastest the obstacle has been seen moving, decayed since, m/s.
    recent_speed_m_s: f64,
    /// Its margin on top of the safety distance, m.
    margin_m: f64,
}

/// The fast-obstacle margin's rule of `c` (its `fast_obstacle_*` and
/// `obstacle_speed_memory_s`).
fn margin_rule(c: &QpConfig) -> MarginRule {
    MarginRule {
        slow_m_s: c.fast_obstacle_slow_m_s,
        braking_m_s2: c.fast_obstacle_braking_m_s2,
        cap_m: c.fast_obstacle_margin_cap_m,
        memory_s: c.obstacle_speed_memory_s,
        growth_m_s: c.fast_obstacle_margin_growth_m_s,
    }
}

/// The QP controller; see the module docs.
#[derive(Debug)]
pub struct QpController {
    robot: Robot,
    config: QpConfig,
    /// The plan tracking's gain and weights (a hybrid controller).
    hybrid: Option<HybridConfig>,
    home: Vec<f64>,
    dt: f64,
    limits: Vec<JointLimits>,
    /// Integrated joint reference and the velocity last commanded; `None` until the
    /// first tick (or after a reset).
    reference: Option<(Vec<f64>, Vec<f64>)>,
    last_tick: Option<u64>,
    witnesses: Vec<ObstacleWitnesses>,
    witnesses_next: Vec<ObstacleWitnesses>,
    frames_reference: Vec<Frame>,
    frames_measured: Vec<Frame>,
    jacobian: Matrix6xX<f64>,
    problem: Problem,
}

impl QpController {
    /// The hybrid's controller: as [`new`](Self::new), tracking a plan with `hybrid`'s
    /// gain and weights when [`step_with_plan`](Self::step_with_plan) is given one.
    pub fn hybrid(
        robot: Robot,
        config: QpConfig,
        hybrid: HybridConfig,
        home: &[f64],
        dt: f64,
    ) -> Self {
        Self {
            hybrid: Some(hybrid),
            ..Self::new(robot, config, home, dt)
        }
    }

    /// A controller for `robot`, ticking every `dt` s, pulling towards `home` (padded or
    /// cut to the robot's joints).
    pub fn new(robot: Robot, config: QpConfig, home: &[f64], dt: f64) -> Self {
        let n = robot.dof();
        let mut home: Vec<f64> = (0..n)
            .map(|i| home.get(i).copied().unwrap_or(0.0))
            .collect();
        robot.clamp_to_limits(&mut home);
        let limits = robot.limits();
        Self {
            robot,
            config,
            hybrid: None,
            home,
            dt,
            limits,
            reference: None,
            last_tick: None,
            witnesses: Vec::new(),
            witnesses_next: Vec::new(),
            frames_reference: Vec::new(),
            frames_measured: Vec::new(),
            jacobian: Matrix6xX::zeros(n),
            problem: Problem::default(),
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The parameters in use.
    pub fn config(&self) -> &QpConfig {
        &self.config
    }

    /// Forgets the reference, the last command and the obstacle history: the next tick
    /// starts again from the measured state.
    pub fn reset(&mut self) {
        self.reference = None;
        self.last_tick = None;
        self.witnesses.clear();
    }

    /// The problem solved on the last tick.
    pub fn last_problem(&self) -> &Problem {
        &self.problem
    }

    /// One tick; see the module docs.
    pub fn step(
        &mut self,
        state: &JointState,
        distances: &Distances,
        target: &FlangeTarget,
    ) -> Result<(JointTarget, StepReport), StepError> {
        self.step_with_plan(state, distances, target, None)
    }

    /// One tick tracking `plan` (a hybrid controller with a plan; see the module docs);
    /// without a plan, or for a controller built with [`new`](Self::new), exactly
    /// [`step`](Self::step).
    pub fn step_with_plan(
        &mut self,
        state: &JointState,
        distances: &Distances,
        target: &FlangeTarget,
        plan: Option<&PlanSample>,
    ) -> Result<(JointTarget, StepReport), StepError> {
        check_state(&self.robot, state)?;
        if let Some(plan) = plan {
            for len in [plan.q.len(), plan.qd.len()] {
                if len != self.robot.dof() {
                    return Err(StepError::WrongLength {
                        expected: self.robot.dof(),
                        got: len,
                    });
                }
            }
        }
        let n = self.robot.dof();
        let dt = self.dt;
        let mut c = self.config.clone();
        if let Some(h) = &self.hybrid {
            c.fast_obstacle_braking_m_s2 = h.fast_obstacle_braking_m_s2;
        }
        if let (Some(h), Some(_)) = (&self.hybrid, plan) {
            c.relaxation_allowance = h.relaxation_allowance;
            c.influence_band_m = h.influence_band_m;
        }
        // `checked_add`: nothing follows tick u64::MAX (a sim's tick never gets there;
        // a bad or hostile state may carry it), so the state after it starts over.
        if self
            .last_tick
            .is_none_or(|t| t.checked_add(1) != Some(state.tick))
        {
            // First tick, a reset (the tick went back) or a gap: start from the state.
            self.reference = None;
            self.witnesses.clear();
        }
        self.last_tick = Some(state.tick);
        let (mut q_ref, qd_prev) = self.reference.take().unwrap_or_else(|| {
            let mut qd = state.qd.clone();
            for (v, l) in qd.iter_mut().zip(&self.limits) {
                *v = v.clamp(-l.velocity, l.velocity);
            }
            (state.q.clone(), qd)
        });
        for (r, m) in q_ref.iter_mut().zip(&state.q) {
            *r = m + (*r - m).clamp(-c.max_lead_rad, c.max_lead_rad);
        }

        // Tracking term from the reference configuration.
        let flange = self.robot.end_effector();
        self.robot
            .forward_kinematics_into(&q_ref, &mut self.frames_reference)
            .map_err(|_| StepError::WrongLength {
                expected: n,
                got: q_ref.len(),
            })?;
        self.robot
            .jacobian_into(
                &self.frames_reference,
                flange,
                &Vector3::zeros(),
                &mut self.jacobian,
            )
            .map_err(|_| StepError::UnknownLink {
                link: flange,
                links: self.robot.links().len(),
            })?;
        let jf: Matrix3xX<f64> = self.jacobian.fixed_rows::<3>(0).into_owned();
        let p_ref = self.frames_reference[flange].translation;
        // The target is where the flange should be at the end of the tick; the reference
        // is at its start.
        let error = target.position - target.velocity * dt - p_ref;
        let mut correction = error * c.position_gain_per_s;
        let speed = correction.norm();
        if speed > c.max_correction_m_s {
            correction *= c.max_correction_m_s / speed;
        }
        let v_star = target.velocity + correction;
        let posture = DVector::from_iterator(
            n,
            (0..n).map(|i| c.posture_gain_per_s * (self.home[i] - q_ref[i])),
        );
        let previous = DVector::from_column_slice(&qd_prev);
        let w_reg = c.posture_weight + c.velocity_weight + c.smoothing_weight;
        let (hessian, linear) = match (&self.hybrid, plan) {
            (Some(h), Some(plan)) => {
                // Joint tracking (primary): the plan's velocity at the tick's end plus the
                // gain times where the plan is then, less where that velocity alone
                // takes the reference; the flange task secondary.
                let joint = DVector::from_iterator(
                    n,
                    (0..n).map(|i| {
                        plan.qd[i]
                            + h.position_gain_per_s * (plan.q[i] - q_ref[i] - plan.qd[i] * dt)
                    }),
                );
                let mut hessian: DMatrix<f64> = jf.transpose() * &jf * h.task_weight;
                for i in 0..n {
                    hessian[(i, i)] += w_reg + h.joint_weight;
                }
                let linear: DVector<f64> = -(jf.transpose() * v_star * h.task_weight
                    + joint * h.joint_weight
                    + posture * c.posture_weight
                    + previous * c.smoothing_weight);
                (hessian, linear)
            }
            _ => {
                let mut hessian: DMatrix<f64> = jf.transpose() * &jf * c.tracking_weight;
                for i in 0..n {
                    hessian[(i, i)] += w_reg;
                }
                let linear: DVector<f64> = -(jf.transpose() * v_star * c.tracking_weight
                    + posture * c.posture_weight
                    + previous * c.smoothing_weight);
                (hessian, linear)
            }
        };

        // Joint bounds.
        self.problem.lower.clear();
        self.problem.upper.clear();
        for i in 0..n {
            let (lo, hi) = joint_bounds(&self.limits[i], &c, q_ref[i], qd_prev[i], dt);
            self.problem.lower.push(lo);
            self.problem.upper.push(hi);
        }

        // Velocity dampers.
        self.build_dampers(state, distances, &c)?;

        self.problem.hessian = hessian;
        self.problem.linear = linear;
        let (qd, condition, iterations) = self.solve(&qd_prev, &c);
        for (r, v) in q_ref.iter_mut().zip(&qd) {
            *r += v * dt;
        }
        let target_out = JointTarget {
            tick: state.tick,
            q: q_ref.clone(),
            qd: Some(qd.clone()),
        };
        self.reference = Some((q_ref, qd));
        let report = StepReport {
            condition,
            iterations,
            active_constraints: self.problem.dampers.len() as u32,
            min_distance_m: distances.min_distance(),
        };
        Ok((target_out, report))
    }

    fn build_dampers(
        &mut self,
        state: &JointState,
        distances: &Distances,
        c: &QpConfig,
    ) -> Result<(), StepError> {
        let dt = self.dt;
        let links = self.robot.links().len();
        self.robot
            .forward_kinematics_into(&state.q, &mut self.frames_measured)
            .map_err(|_| StepError::WrongLength {
                expected: self.robot.dof(),
                got: state.q.len(),
            })?;
        self.problem.dampers.clear();
        self.witnesses_next
            .resize_with(distances.obstacles.len(), ObstacleWitnesses::default);
        let safety = c.safety_distance_m;
        let band = c.influence_band_m;
        let inner = safety - c.safety_margin_m;
        for (o, obstacle) in distances.obstacles.iter().enumerate() {
            let previous = self.witnesses.iter().find(|w| w.id == obstacle.obstacle_id);
            let next = &mut self.witnesses_next[o];
            next.speeds.clear();
            next.speeds
                .extend(obstacle.capsules.iter().enumerate().map(|(k, pair)| {
                    let normal = Vector3::from(pair.normal);
                    previous
                        .and_then(|w| w.points.get(k))
                        .map(|p| {
                            let moved = Vector3::from(pair.point_on_obstacle) - Vector3::from(*p);
                            (normal.dot(&moved) / dt)
                                .clamp(-c.max_obstacle_speed_m_s, c.max_obstacle_speed_m_s)
                        })
                        .unwrap_or(0.0)
                }));
            // How fast it is seen moving: the largest normal speed over its pairs, each
            // the smaller of this tick's and the last when both are the same way, else 0
            // (a witness point that jumps, between the parts of a compound obstacle, say,
            // moves for one tick, or out and back); remembered, decaying, and its margin
            // grown at a bounded rate.
            let (recent, margin) = match previous {
                Some(w) if c.fast_obstacle_braking_m_s2 > 0.0 => {
                    let seen = next
                        .speeds
                        .iter()
                        .zip(&w.speeds)
                        .map(|(a, b)| {
                            if a * b > 0.0 {
                                a.abs().min(b.abs())
                            } else {
                                0.0
                            }
                        })
                        .fold(0.0, f64::max);
                    margin_rule(c).update(w.recent_speed_m_s, w.margin_m, seen, dt)
                }
                _ => (0.0, 0.0),
            };
            next.recent_speed_m_s = recent;
            next.margin_m = margin;
            let safety = safety + margin;
            let influence = safety + band;
            for (k, pair) in obstacle.capsules.iter().enumerate() {
                let normal = Vector3::from(pair.normal);
                let obstacle_normal_speed = next.speeds[k];
                // An obstacle closing faster than the damper allows at the band's edge is
                // taken in from where the damper's bound is zero, so the bound tightens
                // continuously from there instead of stepping to a retreat at the edge.
                let closing = (-obstacle_normal_speed).max(0.0);
                let reach = if closing > c.damper_gain_m_s {
                    safety + band * closing / c.damper_gain_m_s
                } else {
                    influence
                };
                if pair.distance_m >= reach {
                    continue;
                }
                let link = usize::from(pair.link_index);
                if link >= links {
                    return Err(StepError::UnknownLink { link, links });
                }
                let frame = &self.frames_measured[link];
                let point_world = Vector3::from(pair.point_on_robot);
                let point_in_link = frame.rotation.transpose() * (point_world - frame.translation);
                self.robot
                    .jacobian_into(
                        &self.frames_measured,
                        link,
                        &point_in_link,
                        &mut self.jacobian,
                    )
                    .map_err(|_| StepError::UnknownLink { link, links })?;
                let normal_jacobian: Vec<f64> = (0..self.robot.dof())
                    .map(|j| normal.dot(&self.jacobian.fixed_view::<3, 1>(0, j).into_owned()))
                    .collect();
                if normal_jacobian.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
                    continue; // no joint moves this point along the normal (the base)
                }
                let mut rhs =
                    c.damper_gain_m_s * (pair.distance_m - safety) / band + obstacle_normal_speed;
                let depth = inner - pair.distance_m;
                if depth > 0.0 {
                    // Inside the safety distance proper: leave in finite time.
                    rhs -= (2.0 * c.escape_acceleration_m_s2 * depth).sqrt();
                }
                self.problem.dampers.push(DamperRow {
                    normal_jacobian,
                    rhs,
                    distance_m: pair.distance_m,
                    obstacle: o,
                });
            }
            next.id.clone_from(&obstacle.obstacle_id);
            next.points.clear();
            next.points
                .extend(obstacle.capsules.iter().map(|p| p.point_on_obstacle));
        }
        std::mem::swap(&mut self.witnesses, &mut self.witnesses_next);
        let max = c.max_constraints as usize;
        if self.problem.dampers.len() > max {
            self.problem
                .dampers
                .sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
            self.problem.dampers.truncate(max);
        }
        Ok(())
    }

    /// Solves the tick's problem: the hard QP first; when it has no solution (the
    /// dampers and the joint bounds cannot all hold), its exact-penalty relaxation; when
    /// that fails too (the solver itself), the braking fallback. Records the slack and
    /// the multipliers in the problem.
    fn solve(&mut self, qd_prev: &[f64], c: &QpConfig) -> (Vec<f64>, Condition, u32) {
        let hard = match self.problem.solve(c) {
            Ok(solution) => {
                self.problem.slack = solution.slack;
                self.problem.multipliers = solution.multipliers;
                return (solution.x, Condition::Nominal, solution.iterations);
            }
            Err(failure) => failure,
        };
        let relaxed = if self.problem.dampers.is_empty() {
            // Nothing to relax: the relaxation is the same problem.
            Err(SolveFailure {
                why: "no damper to relax".into(),
                iterations: 0,
            })
        } else {
            self.problem.solve_relaxed(c)
        };
        match relaxed {
            Ok(solution) => {
                let iterations = hard.iterations + solution.iterations;
                let slack_m_s = solution.slack.iter().sum();
                self.problem.slack = solution.slack;
                self.problem.multipliers = solution.multipliers;
                let condition = Condition::Relaxed {
                    slack_m_s,
                    detail: hard.why,
                };
                (solution.x, condition, iterations)
            }
            Err(failure) => {
                let rows = self.problem.dampers.len();
                self.problem.slack = vec![0.0; rows];
                self.problem.multipliers.clear();
                let why = format!("{}; relaxed: {}", hard.why, failure.why);
                let iterations = hard.iterations + failure.iterations;
                (self.brake(qd_prev), Condition::Fallback(why), iterations)
            }
        }
    }

    /// Braking along the previous command's direction, as fast as every joint's
    /// acceleration limit allows.
    fn brake(&self, qd_prev: &[f64]) -> Vec<f64> {
        let dt = self.dt;
        let scale = self.config.acceleration_scale;
        let mut keep: f64 = 0.0;
        for (v, l) in qd_prev.iter().zip(&self.limits) {
            if v.abs() > 0.0 {
                keep = keep.max(1.0 - scale * l.acceleration * dt / v.abs());
            }
        }
        qd_prev.iter().map(|v| v * keep).collect()
    }
}

/// The velocity band of one joint for the coming tick: velocity, acceleration and
/// position limits together (see the module docs).
fn joint_bounds(limit: &JointLimits, c: &QpConfig, q: f64, qd_prev: f64, dt: f64) -> (f64, f64) {
    let v_max = limit.velocity * c.velocity_scale;
    let a_max = limit.acceleration * c.acceleration_scale;
    let upper_room = (limit.upper - c.joint_margin_rad) - q;
    let lower_room = q - (limit.lower + c.joint_margin_rad);
    // Towards a limit: no further than the room in one tick, slow enough to brake at the
    // acceleration limit, and (with a gain) no faster than the gain times the room.
    let towards = |room: f64| {
        let speed = (room / dt).min((2.0 * a_max * room).sqrt());
        if c.joint_limit_gain_per_s > 0.0 {
            speed.min(c.joint_limit_gain_per_s * room)
        } else {
            speed
        }
    };
    let position_hi = if upper_room > 0.0 {
        towards(upper_room)
    } else {
        upper_room / dt
    };
    let position_lo = if lower_room > 0.0 {
        -towards(lower_room)
    } else {
        -lower_room / dt
    };
    let band_lo = position_lo.max(-v_max);
    let band_hi = position_hi.min(v_max);
    let accel_lo = qd_prev - a_max * dt;
    let accel_hi = qd_prev + a_max * dt;
    let lo = band_lo.max(accel_lo);
    let hi = band_hi.min(accel_hi);
    if lo <= hi {
        (lo, hi)
    } else if band_hi < accel_lo {
        (accel_lo, accel_lo)
    } else {
        (accel_hi, accel_hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda_limit(i: usize) -> JointLimits {
        Robot::panda().limits()[i]
    }

    #[test]
    fn joint_bounds_respect_every_limit_inside_the_range() {
        let c = QpConfig::default();
        let dt = 1.0 / 240.0;
        let l = panda_limit(0);
        let (lo, hi) = joint_bounds(&l, &c, 0.0, 0.0, dt);
        let a = l.acceleration * c.acceleration_scale * dt;
        assert!(
            (lo + a).abs() < 1e-12 && (hi - a).abs() < 1e-12,
            "{lo} {hi}"
        );
        // Moving fast: the band is around the previous velocity, capped by the limit.
        let v = l.velocity * c.velocity_scale;
        let (lo, hi) = joint_bounds(&l, &c, 0.0, v, dt);
        assert!((lo - (v - a)).abs() < 1e-12 && (hi - v).abs() < 1e-12);
    }

    #[test]
    fn joint_bounds_brake_before_the_position_limit() {
        let c = QpConfig::default();
        let dt = 1.0 / 240.0;
        let l = panda_limit(0);
        let a_max = l.acceleration * c.acceleration_scale;
        // 1 cm from the margin: the gain times the room caps the velocity; without the
        // gain, the braking bound sqrt(2 a d).
        let q = l.upper - c.joint_margin_rad - 0.01;
        let gain_bound = c.joint_limit_gain_per_s * 0.01;
        let (_, hi) = joint_bounds(&l, &c, q, gain_bound, dt);
        assert!((hi - gain_bound).abs() < 1e-12, "{hi}");
        let braking = QpConfig {
            joint_limit_gain_per_s: 0.0,
            ..c
        };
        let (_, hi) = joint_bounds(&l, &braking, q, 0.38, dt);
        assert!((hi - (2.0 * a_max * 0.01).sqrt()).abs() < 1e-12, "{hi}");
    }

    /// A joint driven at 0.5 rad/s towards its upper limit, taking the most of its band
    /// each tick: the largest deceleration, the position it stops at.
    fn approach(c: &QpConfig, l: &JointLimits) -> (f64, f64) {
        let dt = 1.0 / 240.0;
        let speed = 0.5;
        let (mut q, mut v) = (l.upper - c.joint_margin_rad - 1.0, speed);
        let mut deceleration: f64 = 0.0;
        for _ in 0..2400 {
            let (_, hi) = joint_bounds(l, c, q, v, dt);
            let x = hi.min(speed);
            deceleration = deceleration.max((v - x) / dt);
            v = x;
            q += v * dt;
        }
        (deceleration, q)
    }

    #[test]
    fn a_joint_nears_its_limit_exponentially_not_at_the_braking_limit() {
        let c = QpConfig::default();
        let l = panda_limit(5); // joint 6, the pinch's: 10 rad/s^2 at the default scale
        let a_max = l.acceleration * c.acceleration_scale;
        let limit = l.upper - c.joint_margin_rad;
        let k = c.joint_limit_gain_per_s;
        assert!(k > 0.0 && k * 0.5 < a_max / 2.0, "{k}");
        // The approach meets `v = k room` at 0.5 rad/s: a deceleration of k v = 4 rad/s^2
        // then, falling with the speed; the limit is approached, never crossed.
        let (deceleration, q) = approach(&c, &l);
        assert!(deceleration <= k * 0.5 + 1e-9, "{deceleration}");
        assert!(q <= limit && limit - q < 1e-6, "{q} against {limit}");
        // The braking bound alone stops at the full acceleration limit.
        let braking = QpConfig {
            joint_limit_gain_per_s: 0.0,
            ..c
        };
        let (deceleration, q) = approach(&braking, &l);
        assert!(
            (deceleration - a_max).abs() < 0.05 * a_max,
            "{deceleration}"
        );
        assert!(q <= limit, "{q} against {limit}");
    }

    #[test]
    fn a_start_outside_the_limits_moves_back_in_at_the_acceleration_limit() {
        let c = QpConfig::default();
        let dt = 1.0 / 240.0;
        let l = panda_limit(3); // joint 4: upper -0.0698, the report's start is 0
        let (lo, hi) = joint_bounds(&l, &c, 0.0, 0.0, dt);
        let a = l.acceleration * c.acceleration_scale * dt;
        assert!(lo <= hi);
        assert!(
            (lo + a).abs() < 1e-12 && (hi + a).abs() < 1e-12,
            "{lo} {hi}"
        );
    }
}
