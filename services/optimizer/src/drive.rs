//! The sim's joint drive as a controller sees it, so that a target it sends never asks
//! the arm for more acceleration than the joints' limits.
//!
//! The sim drives each joint towards a target `(q*, qd*)` with the PD law of
//! `sim.drive`, [`zenarm_model::DriveLaw`] (the same code): `v* = w/(2z) (q* - q) + qd*`,
//! scaled down as a whole to stay inside the velocity limits, and the commanded
//! acceleration `a = 2 z w (v* - qd)` (the torques make the arm follow it, up to the
//! torque caps).
//! A planner's next waypoint can be far enough from where the arm is (a re-plan that
//! changes course when an obstacle is first seen moving) for `a` to exceed a joint's
//! acceleration limit on that tick. [`DriveModel::limit`] moves the target towards the
//! measured state, the whole joint-space error by one factor, until `a` is inside a
//! fraction of every limit: the arm then takes that course change over a few ticks,
//! along the same joint-space direction.
//!
//! The MPC tracking core uses it (`TrackingCore::with_drive`). The offline plan's playback
//! does not: on the report's 10 m/s circle the arm lags the plan at its velocity limits,
//! and the acceleration there comes from the Coriolis terms the drive leaves uncancelled,
//! not from the target; cutting the target made the lag, and the violations, larger (52
//! to 144 ticks over a limit, measured).

use zenarm_config::Config;
use zenarm_model::{DriveLaw, JointLimits, Robot};

/// The fraction of each joint's acceleration limit a target may ask for: the physics
/// adds what the drive does not cancel (Coriolis terms, the integrator) on top.
pub const ACCELERATION_FRACTION: f64 = 0.9;

/// The sim's drive law and the joint limits it is bounded by.
#[derive(Debug, Clone)]
pub struct DriveModel {
    law: DriveLaw,
    limits: Vec<JointLimits>,
    /// [`DriveModel::limit`]'s accelerations (kept: no allocation per tick).
    scratch: Vec<f64>,
}

impl DriveModel {
    /// The drive of `config.sim.drive` on `robot`'s joints.
    pub fn new(config: &Config, robot: &Robot) -> Self {
        Self {
            law: DriveLaw {
                natural_frequency: config.sim.drive.natural_frequency_rad_s,
                damping_ratio: config.sim.drive.damping_ratio,
            },
            limits: robot.limits(),
            scratch: Vec::new(),
        }
    }

    /// The acceleration the drive commands for target `(q_t, qd_t)` with the arm at
    /// `(q, qd)`, into `a`.
    pub fn acceleration(&self, q: &[f64], qd: &[f64], q_t: &[f64], qd_t: &[f64], a: &mut [f64]) {
        self.law.acceleration(&self.limits, q, qd, q_t, qd_t, a);
    }

    /// Moves the target `(q_t, qd_t)` towards the measured `(q, qd)` (the whole error by
    /// one factor) until the drive's acceleration is within [`ACCELERATION_FRACTION`] of
    /// every joint's limit; returns whether it moved it. A target the arm can follow is
    /// left as it is, bit for bit.
    pub fn limit(&mut self, q: &[f64], qd: &[f64], q_t: &mut [f64], qd_t: &mut [f64]) -> bool {
        let n = q.len();
        if [qd.len(), q_t.len(), qd_t.len(), self.limits.len()]
            .iter()
            .any(|&m| m != n)
        {
            return false;
        }
        let mut a = std::mem::take(&mut self.scratch);
        a.clear();
        a.resize(n, 0.0);
        let mut moved = false;
        // The velocity scaling makes `a` not quite linear in the factor: a few rounds.
        for _ in 0..8 {
            self.acceleration(q, qd, q_t, qd_t, &mut a);
            let factor = a
                .iter()
                .zip(&self.limits)
                .map(|(a, limit)| {
                    let bound = ACCELERATION_FRACTION * limit.acceleration;
                    if a.abs() > bound {
                        bound / a.abs()
                    } else {
                        1.0
                    }
                })
                .fold(1.0, f64::min);
            if factor >= 1.0 || !factor.is_finite() {
                break;
            }
            for k in 0..n {
                q_t[k] = q[k] + factor * (q_t[k] - q[k]);
                qd_t[k] = qd[k] + factor * (qd_t[k] - qd[k]);
            }
            moved = true;
        }
        self.scratch = a;
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda() -> (DriveModel, Vec<f64>) {
        let robot = Robot::from_config(&Config::default()).expect("the Panda");
        let drive = DriveModel::new(&Config::default(), &robot);
        let limits = drive.limits.iter().map(|l| l.acceleration).collect();
        (drive, limits)
    }

    #[test]
    fn a_target_the_arm_can_follow_is_left_bit_for_bit() {
        let (mut drive, _) = panda();
        let q = zenarm_model::PANDA_READY.to_vec();
        let qd = vec![0.1; 7];
        let mut q_t: Vec<f64> = q.iter().map(|q| q + 0.001).collect();
        let mut qd_t = vec![0.12; 7];
        let before = (q_t.clone(), qd_t.clone());
        assert!(!drive.limit(&q, &qd, &mut q_t, &mut qd_t));
        assert_eq!((q_t, qd_t), before);
    }

    #[test]
    fn a_jump_in_the_target_is_cut_to_the_acceleration_limits_along_its_direction() {
        let (mut drive, limits) = panda();
        let q = zenarm_model::PANDA_READY.to_vec();
        let qd = vec![0.0; 7];
        // A re-plan moving the next waypoint by 9 mrad and 0.3 rad/s on joint 2, less
        // on the others.
        let step = [0.003, 0.009, 0.001, 0.0, 0.0, 0.002, 0.0];
        let mut q_t: Vec<f64> = q.iter().zip(step).map(|(q, s)| q + s).collect();
        let mut qd_t: Vec<f64> = step.iter().map(|s| s / 0.03).collect();
        let mut a = vec![0.0; 7];
        drive.acceleration(&q, &qd, &q_t, &qd_t, &mut a);
        assert!(a[1].abs() > limits[1], "the jump asks too much: {a:?}");
        assert!(drive.limit(&q, &qd, &mut q_t, &mut qd_t));
        drive.acceleration(&q, &qd, &q_t, &qd_t, &mut a);
        for k in 0..7 {
            assert!(
                a[k].abs() <= ACCELERATION_FRACTION * limits[k] + 1e-9,
                "joint {k}: {} rad/s^2 of {}",
                a[k],
                limits[k]
            );
        }
        // The same direction: every joint's error scaled by one factor.
        let factor = (q_t[1] - q[1]) / step[1];
        assert!(factor > 0.0 && factor < 1.0);
        for k in 0..7 {
            assert!((q_t[k] - q[k] - factor * step[k]).abs() < 1e-15);
        }
    }
}
