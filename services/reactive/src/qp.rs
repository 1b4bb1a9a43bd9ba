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
//!            n_i^T J_i(q) x <= xi (d_i - d_s) / b + n_i^T v_obs,i
//!                          (every pair i with d_i < d_s + b, the influence distance)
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
//!   joint velocity can move them.
//! - Smoothing: `w_s |x - x_prev|^2` penalises the change of velocity between ticks, a
//!   first-order low-pass on the command that spreads fast manoeuvres (going around an
//!   obstacle on the path) over more ticks, keeping joint motion above 2 Hz small. It
//!   costs little in free tracking: the change a smooth task needs per tick is tiny.
//! - Joint bounds, per joint: the velocity limit, the acceleration limit around the
//!   previous command (`|x - x_prev| <= a dt`), and the position limits less a margin,
//!   both as the one-tick bound `(q_max - q_r) / dt` and the braking bound
//!   `sqrt(2 a (q_max - q_r))` so that the joint can always stop in time. When the
//!   acceleration band and the position band do not overlap (a start outside the
//!   limits), the acceleration band wins at its end nearest the position band.
//! - Fallback: when Clarabel does not return a solution (infeasible dampers, iteration
//!   limit, numerical trouble), the command brakes along its previous direction as fast as
//!   the acceleration limits allow, the report says why, and the next feasible tick
//!   resumes.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{DMatrix, DVector, Matrix3xX, Matrix6xX, Vector3};
use zenarm_config::QpConfig;
use zenarm_messages::{Distances, JointState, JointTarget};
use zenarm_model::{Frame, JointLimits, Robot};

use crate::{Condition, FlangeTarget, StepError, StepReport, check_state};

/// One velocity damper row: `normal_jacobian . x <= rhs`.
#[derive(Debug, Clone, PartialEq)]
pub struct DamperRow {
    /// `n^T J`, one entry per joint.
    pub normal_jacobian: Vec<f64>,
    /// Right-hand side, m/s.
    pub rhs: f64,
    /// The pair's distance, m.
    pub distance_m: f64,
}

/// The problem of the last tick, for inspection (tests, diagnostics).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Problem {
    /// Lower joint velocity bounds, rad/s.
    pub lower: Vec<f64>,
    /// Upper joint velocity bounds, rad/s.
    pub upper: Vec<f64>,
    /// Damper rows.
    pub dampers: Vec<DamperRow>,
}

impl Problem {
    /// The largest amount by which `x` violates a bound or a damper row (0 if none).
    pub fn violation(&self, x: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for ((v, lo), hi) in x.iter().zip(&self.lower).zip(&self.upper) {
            worst = worst.max(lo - v).max(v - hi);
        }
        for row in &self.dampers {
            let lhs: f64 = row.normal_jacobian.iter().zip(x).map(|(a, b)| a * b).sum();
            worst = worst.max(lhs - row.rhs);
        }
        worst
    }
}

#[derive(Debug, Clone, Default)]
struct ObstacleWitnesses {
    id: String,
    points: Vec<[f64; 3]>,
}

/// The QP controller; see the module docs.
#[derive(Debug)]
pub struct QpController {
    robot: Robot,
    config: QpConfig,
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
        check_state(&self.robot, state)?;
        let n = self.robot.dof();
        let dt = self.dt;
        let c = self.config.clone();
        if self.last_tick.is_none_or(|t| t + 1 != state.tick) {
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
        let w_reg = c.posture_weight + c.velocity_weight + c.smoothing_weight;
        let mut hessian: DMatrix<f64> = jf.transpose() * &jf * c.tracking_weight;
        for i in 0..n {
            hessian[(i, i)] += w_reg;
        }
        let posture = DVector::from_iterator(
            n,
            (0..n).map(|i| c.posture_gain_per_s * (self.home[i] - q_ref[i])),
        );
        let previous = DVector::from_column_slice(&qd_prev);
        let linear: DVector<f64> = -(jf.transpose() * v_star * c.tracking_weight
            + posture * c.posture_weight
            + previous * c.smoothing_weight);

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

        let solved = self.solve(&hessian, &linear, &c);
        let (qd, condition, iterations) = match solved {
            Ok((x, iterations)) => (x, Condition::Nominal, iterations),
            Err((why, iterations)) => (self.brake(&qd_prev), Condition::Fallback(why), iterations),
        };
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
        let influence = safety + band;
        for (o, obstacle) in distances.obstacles.iter().enumerate() {
            let previous = self
                .witnesses
                .iter()
                .find(|w| w.id == obstacle.obstacle_id)
                .map(|w| w.points.as_slice());
            for (k, pair) in obstacle.capsules.iter().enumerate() {
                if pair.distance_m >= influence {
                    continue;
                }
                let link = usize::from(pair.link_index);
                if link >= links {
                    return Err(StepError::UnknownLink { link, links });
                }
                let normal = Vector3::from(pair.normal);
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
                let obstacle_normal_speed = previous
                    .and_then(|points| points.get(k))
                    .map(|p| {
                        let moved = Vector3::from(pair.point_on_obstacle) - Vector3::from(*p);
                        (normal.dot(&moved) / dt)
                            .clamp(-c.max_obstacle_speed_m_s, c.max_obstacle_speed_m_s)
                    })
                    .unwrap_or(0.0);
                let rhs =
                    c.damper_gain_m_s * (pair.distance_m - safety) / band + obstacle_normal_speed;
                self.problem.dampers.push(DamperRow {
                    normal_jacobian,
                    rhs,
                    distance_m: pair.distance_m,
                });
            }
            let next = &mut self.witnesses_next[o];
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

    /// Solves the QP; `Ok((x, iterations))` when Clarabel returns a solution that meets
    /// the constraints, `Err((why, iterations))` otherwise.
    fn solve(
        &self,
        hessian: &DMatrix<f64>,
        linear: &DVector<f64>,
        c: &QpConfig,
    ) -> Result<(Vec<f64>, u32), (String, u32)> {
        let n = self.robot.dof();
        let rows = self.problem.dampers.len();
        let m = 2 * n + rows;
        // P: upper triangle, column by column.
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::with_capacity(n * (n + 1) / 2);
        let mut nzval = Vec::with_capacity(n * (n + 1) / 2);
        colptr.push(0);
        for j in 0..n {
            for i in 0..=j {
                rowval.push(i);
                nzval.push(hessian[(i, j)]);
            }
            colptr.push(rowval.len());
        }
        let p = CscMatrix::new(n, n, colptr, rowval, nzval);
        // A: rows 0..n are x <= hi, n..2n are -x <= -lo, then the dampers.
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::with_capacity(n * (2 + rows));
        let mut nzval = Vec::with_capacity(n * (2 + rows));
        colptr.push(0);
        for j in 0..n {
            rowval.push(j);
            nzval.push(1.0);
            rowval.push(n + j);
            nzval.push(-1.0);
            for (r, row) in self.problem.dampers.iter().enumerate() {
                rowval.push(2 * n + r);
                nzval.push(row.normal_jacobian[j]);
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, n, colptr, rowval, nzval);
        let mut b = Vec::with_capacity(m);
        b.extend_from_slice(&self.problem.upper);
        b.extend(self.problem.lower.iter().map(|v| -v));
        b.extend(self.problem.dampers.iter().map(|r| r.rhs));
        let cones = [NonnegativeConeT(m)];
        let settings = DefaultSettings {
            verbose: false,
            max_iter: c.max_iterations,
            tol_gap_abs: c.tolerance,
            tol_gap_rel: c.tolerance,
            tol_feas: c.tolerance,
            presolve_enable: false,
            ..DefaultSettings::default()
        };
        let mut solver = match DefaultSolver::new(&p, linear.as_slice(), &a, &b, &cones, settings) {
            Ok(solver) => solver,
            Err(e) => return Err((format!("solver setup failed: {e}"), 0)),
        };
        solver.solve();
        let solution = &solver.solution;
        let iterations = solution.iterations;
        match solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = solution.x.clone();
                let violation = self.problem.violation(&x);
                // An interior-point solution may sit a hair outside; more than that is
                // not a solution.
                if x.iter().all(|v| v.is_finite()) && violation <= 1e-6 {
                    Ok((x, iterations))
                } else {
                    Err((
                        format!("solution violates the constraints by {violation:.3e}"),
                        iterations,
                    ))
                }
            }
            status => Err((format!("{status:?}"), iterations)),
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
    let position_hi = if upper_room > 0.0 {
        (upper_room / dt).min((2.0 * a_max * upper_room).sqrt())
    } else {
        upper_room / dt
    };
    let position_lo = if lower_room > 0.0 {
        -(lower_room / dt).min((2.0 * a_max * lower_room).sqrt())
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
        // 1 cm from the margin: the braking bound sqrt(2 a d) caps the velocity.
        let q = l.upper - c.joint_margin_rad - 0.01;
        let (_, hi) = joint_bounds(&l, &c, q, 0.38, dt);
        assert!((hi - (2.0 * a_max * 0.01).sqrt()).abs() < 1e-12, "{hi}");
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
