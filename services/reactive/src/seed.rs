//! The report's reactive controller, kept faithfully for an honest comparison.
//!
//! Per tick (the report's `ik_obstacle_avoidance.py`, section 3):
//! 1. `raw` = the task target for this tick;
//! 2. `d` = the minimum distance between the obstacle and the whole robot (every
//!    capsule, the base included); when `d` is below the trigger distance the target is
//!    lifted straight up by `kappa / (d^2 + eps)`;
//! 3. the target is filtered: `f = beta f + (1 - beta) (raw + lift)`;
//! 4. damped least squares IK of the flange towards `f`, from the current measured
//!    configuration, ignoring joint limits (PyBullet's `calculateInverseKinematics` with
//!    no limits given); the result is sent as a position target with zero target velocity
//!    (PyBullet's `POSITION_CONTROL` default).
//!
//! The defects the comparison measures stay: the trigger distance counts the obstacle's
//! radius twice and includes links that cannot move away (so the lift may never switch
//! off); the lift has no cap; only the flange is steered, so the arm's body is not kept
//! clear; the IK ignores joint limits (the sim clamps, and counts, such targets); the
//! filter lags a moving target even with no obstacle.

use nalgebra::{Matrix3, Matrix3xX, Matrix6xX, Vector3};
use zenarm_config::SeedConfig;
use zenarm_messages::{Distances, JointState, JointTarget};
use zenarm_model::{Frame, Robot};

use crate::{Condition, FlangeTarget, StepError, StepReport, check_state};

/// The report's controller; see the module docs.
#[derive(Debug)]
pub struct SeedController {
    robot: Robot,
    config: SeedConfig,
    filtered: Option<Vector3<f64>>,
    frames: Vec<Frame>,
    jacobian: Matrix6xX<f64>,
}

impl SeedController {
    /// A controller for `robot` with the report's parameters in `config`.
    pub fn new(robot: Robot, config: SeedConfig) -> Self {
        let n = robot.dof();
        Self {
            robot,
            config,
            filtered: None,
            frames: Vec::new(),
            jacobian: Matrix6xX::zeros(n),
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Forgets the filter state (the next tick starts it at the target).
    pub fn reset(&mut self) {
        self.filtered = None;
    }

    /// The filtered (lifted) target of the last tick, if any.
    pub fn filtered_target(&self) -> Option<Vector3<f64>> {
        self.filtered
    }

    /// One tick; see the module docs.
    pub fn step(
        &mut self,
        state: &JointState,
        distances: &Distances,
        target: &FlangeTarget,
    ) -> Result<(JointTarget, StepReport), StepError> {
        check_state(&self.robot, state)?;
        let c = &self.config;
        let d = distances.min_distance();
        let mut corrected = target.position;
        if let Some(d) = d.filter(|d| *d < c.trigger_distance_m) {
            corrected.z += c.kappa_m3 / (d * d + c.eps_m2);
        }
        // The report starts its filter at the circle's first point.
        let previous = self.filtered.unwrap_or(target.position);
        let filtered = previous * c.beta + corrected * (1.0 - c.beta);
        self.filtered = Some(filtered);
        let (q, iterations) = self.unlimited_dls(&filtered, &state.q);
        let report = StepReport {
            condition: Condition::Nominal,
            iterations,
            active_constraints: 0,
            min_distance_m: d,
        };
        Ok((
            JointTarget {
                tick: state.tick,
                q,
                qd: None,
            },
            report,
        ))
    }

    /// Damped least squares position IK without joint limits: `dq = J^T (J J^T +
    /// lambda^2 I)^-1 e` (Wampler 1986), iterated from `start` until the residual is
    /// below the tolerance or the iterations run out.
    fn unlimited_dls(&mut self, goal: &Vector3<f64>, start: &[f64]) -> (Vec<f64>, u32) {
        let c = &self.config;
        let mut q = start.to_vec();
        let lambda2 = c.ik_damping * c.ik_damping;
        let flange = self.robot.end_effector();
        let mut jv = Matrix3xX::zeros(self.robot.dof());
        let mut iterations = 0;
        for _ in 0..c.ik_iterations {
            if self
                .robot
                .forward_kinematics_into(&q, &mut self.frames)
                .is_err()
            {
                break;
            }
            let error = goal - self.frames[flange].translation;
            if error.norm() <= c.ik_tolerance_m {
                break;
            }
            if self
                .robot
                .jacobian_into(&self.frames, flange, &Vector3::zeros(), &mut self.jacobian)
                .is_err()
            {
                break;
            }
            jv.copy_from(&self.jacobian.fixed_rows::<3>(0));
            let jjt = &jv * jv.transpose() + Matrix3::identity() * lambda2;
            let Some(inverse) = jjt.try_inverse() else {
                break;
            };
            let dq = jv.transpose() * (inverse * error);
            for (value, step) in q.iter_mut().zip(dq.iter()) {
                *value += step;
            }
            iterations += 1;
        }
        (q, iterations)
    }
}
