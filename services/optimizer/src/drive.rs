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
//! The arm does not accelerate at `a` exactly: the drive leaves the Coriolis and
//! centrifugal terms uncancelled (and a contact pushes). At speed that is several rad/s^2
//! (joint 3 at 1.2 rad/s on several joints: +2.5 rad/s^2 on every tick, so a target
//! within 0.9 of its 10 rad/s^2 limit gave 11.25; BENCHMARKS.md, session 15). The model
//! observes it: at each tick after one it answered, the arm's measured acceleration over
//! that tick less the `a` its target commanded is the tick's bias `b` (a disturbance
//! observer; it changes little from one tick to the next), held to [`BIAS_FRACTION`] of
//! each limit (more is a contact, which the drive should resist, not follow), and a
//! target keeps `|a + b| <= ACCELERATION_FRACTION * limit` where `b` is along `a` (a
//! bias against `a` is not counted on: the bound stays `|a| <= ACCELERATION_FRACTION *
//! limit` there).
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

/// The largest bias taken, as a fraction of each joint's acceleration limit. Half was
/// too little: making for a reach's first point from the start pose, joint 3 braking
/// from 1.9 rad/s while the others swung showed 6.1 rad/s^2 of bias along its
/// acceleration (0.61 of its limit); held to 5, the target asked for 4 and the arm took
/// 10.09 of its 10 (BENCHMARKS.md, "Session 21").
pub const BIAS_FRACTION: f64 = 0.75;

// A bias along `a` must leave the drive some of its bound.
const _: () = assert!(BIAS_FRACTION < ACCELERATION_FRACTION);

/// The sim's drive law and the joint limits it is bounded by.
#[derive(Debug, Clone)]
pub struct DriveModel {
    law: DriveLaw,
    limits: Vec<JointLimits>,
    /// The sim's tick, s.
    dt: f64,
    /// The last tick answered through [`DriveModel::limit`].
    last_tick: Option<u64>,
    /// The arm's velocity at that tick, rad/s.
    last_qd: Vec<f64>,
    /// The acceleration the drive commands for the target sent then, rad/s^2 (and
    /// [`DriveModel::limit`]'s accelerations while it works: no allocation per tick).
    commanded: Vec<f64>,
    /// The arm's acceleration beyond the drive's over the last tick, per joint, rad/s^2.
    bias: Vec<f64>,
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
            dt: 1.0 / config.sim.rate_hz,
            last_tick: None,
            last_qd: Vec::new(),
            commanded: Vec::new(),
            bias: Vec::new(),
        }
    }

    /// The bias observed at the last [`DriveModel::limit`], rad/s^2 per joint (empty
    /// before the first; zero when that tick did not follow the one before).
    pub fn bias(&self) -> &[f64] {
        &self.bias
    }

    /// The acceleration the drive commands for target `(q_t, qd_t)` with the arm at
    /// `(q, qd)`, into `a`.
    pub fn acceleration(&self, q: &[f64], qd: &[f64], q_t: &[f64], qd_t: &[f64], a: &mut [f64]) {
        self.law.acceleration(&self.limits, q, qd, q_t, qd_t, a);
    }

    /// Moves the target `(q_t, qd_t)` for the arm measured at `(q, qd)` on `tick` towards
    /// that state (the whole error by one factor) until the drive's acceleration plus the
    /// observed bias where it is along it is within [`ACCELERATION_FRACTION`] of every
    /// joint's limit; returns
    /// whether it moved it. A target the arm can follow is left as it is, bit for bit.
    /// The bias is the arm's acceleration over the tick before less what that tick's
    /// target commanded, when `tick` follows the last one answered (zero otherwise: the
    /// first, after a gap or a reset; a repeated tick keeps it).
    pub fn limit(
        &mut self,
        tick: u64,
        q: &[f64],
        qd: &[f64],
        q_t: &mut [f64],
        qd_t: &mut [f64],
    ) -> bool {
        let n = q.len();
        if [qd.len(), q_t.len(), qd_t.len(), self.limits.len()]
            .iter()
            .any(|&m| m != n)
        {
            return false;
        }
        let fits = |m: usize| m == n;
        let next = self.last_tick.is_some_and(|at| tick == at.wrapping_add(1));
        if next && fits(self.last_qd.len()) && fits(self.commanded.len()) {
            self.bias.resize(n, 0.0);
            let observed = self
                .bias
                .iter_mut()
                .zip(qd.iter().zip(&self.last_qd))
                .zip(self.commanded.iter().zip(&self.limits));
            for ((b, (v, v0)), (a0, limit)) in observed {
                let most = BIAS_FRACTION * limit.acceleration;
                *b = ((v - v0) / self.dt - a0).clamp(-most, most);
            }
        } else if !(self.last_tick == Some(tick) && fits(self.bias.len())) {
            self.bias.clear();
            self.bias.resize(n, 0.0);
        }
        let mut a = std::mem::take(&mut self.commanded);
        a.clear();
        a.resize(n, 0.0);
        let mut moved = false;
        // The velocity scaling makes `a` not quite linear in the factor: a few rounds.
        for _ in 0..8 {
            self.acceleration(q, qd, q_t, qd_t, &mut a);
            let factor = a
                .iter()
                .zip(&self.bias)
                .zip(&self.limits)
                .map(|((a, b), limit)| {
                    // A bias along `a` takes its share of the bound (at least 0.15 of
                    // the limit is left: |b| is at most 0.75 of it). One against `a` is
                    // not counted on: allowing the drive more for it moved the MPC's
                    // targets on the report's 10 m/s circle, at the velocity limits,
                    // 6 mm nearer the tree (BENCHMARKS.md, session 15).
                    let bound = ACCELERATION_FRACTION * limit.acceleration;
                    let along = if *a >= 0.0 { *b } else { -b };
                    let room = bound - along.max(0.0);
                    if a.abs() > room { room / a.abs() } else { 1.0 }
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
        // What this tick's target commands, for the next tick's bias.
        self.acceleration(q, qd, q_t, qd_t, &mut a);
        self.commanded = a;
        self.last_tick = Some(tick);
        self.last_qd.clear();
        self.last_qd.extend_from_slice(qd);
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
        assert!(!drive.limit(0, &q, &qd, &mut q_t, &mut qd_t));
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
        assert!(drive.limit(0, &q, &qd, &mut q_t, &mut qd_t));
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

    /// Tick 10 answered with a target the arm can follow, at `PANDA_READY` moving at 0.5
    /// rad/s on every joint: the state and the acceleration that target commands.
    fn a_followable_tick_10(drive: &mut DriveModel) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let q = zenarm_model::PANDA_READY.to_vec();
        let qd = vec![0.5; 7];
        let (mut q_t, mut qd_t) = (q.clone(), qd.clone());
        assert!(!drive.limit(10, &q, &qd, &mut q_t, &mut qd_t));
        let mut a0 = vec![0.0; 7];
        drive.acceleration(&q, &qd, &q_t, &qd_t, &mut a0);
        (q, qd, a0)
    }

    /// A bias over [`BIAS_FRACTION`] of the limit is taken as that much (more is a
    /// contact), one under it as it is.
    #[test]
    fn a_bias_is_taken_up_to_three_quarters_of_the_limit() {
        let (mut drive, limits) = panda();
        let dt = 1.0 / Config::default().sim.rate_hz;
        let (q, qd, a0) = a_followable_tick_10(&mut drive);
        // The arm took `a0` plus 9 rad/s^2 on joint 3 (limit 10): taken as 7.5; 6.1
        // (seen on checks/reach-over-box) as it is.
        for (shown, taken) in [(9.0, 7.5), (6.1, 6.1)] {
            let mut drive = drive.clone();
            let qd1: Vec<f64> = (0..7)
                .map(|k| qd[k] + dt * (a0[k] + if k == 2 { shown } else { 0.0 }))
                .collect();
            let q1: Vec<f64> = q.iter().zip(&qd).map(|(q, v)| q + v * dt).collect();
            let (mut q_t, mut qd_t) = (q1.clone(), qd1.clone());
            qd_t[2] += 8.0 / 30.0; // an ask of 8 rad/s^2 (2 z w = 30 1/s)
            assert!(drive.limit(11, &q1, &qd1, &mut q_t, &mut qd_t));
            assert!((drive.bias()[2] - taken).abs() < 1e-9, "{:?}", drive.bias());
            let mut a = vec![0.0; 7];
            drive.acceleration(&q1, &qd1, &q_t, &qd_t, &mut a);
            assert!(
                a[2] + taken <= ACCELERATION_FRACTION * limits[2] + 1e-9,
                "joint 3: {} + {taken} rad/s^2",
                a[2]
            );
        }
    }

    /// The arm accelerated 2.5 rad/s^2 more on joint 3 than the drive commanded (the
    /// Coriolis terms at speed): the next target that asks 8.8 rad/s^2 of it, within 0.9
    /// of its 10 rad/s^2 limit by the law alone, is cut so that law plus bias is; a bias
    /// against the ask does not loosen the bound; after a gap in the ticks the bias is
    /// forgotten.
    #[test]
    fn the_bias_the_arm_showed_on_the_last_tick_is_kept_room_for() {
        let (mut drive, limits) = panda();
        let dt = 1.0 / Config::default().sim.rate_hz;
        // Tick 10: a target the arm can follow, commanding `a0`.
        let (q, qd, a0) = a_followable_tick_10(&mut drive);
        // Tick 11: the arm took `a0` plus 2.5 rad/s^2 on joint 3.
        let qd1: Vec<f64> = (0..7)
            .map(|k| qd[k] + dt * (a0[k] + if k == 2 { 2.5 } else { 0.0 }))
            .collect();
        let q1: Vec<f64> = q.iter().zip(&qd).map(|(q, v)| q + v * dt).collect();
        // A target asking 8.8 rad/s^2 of joint 3: the law alone is within its bound.
        let ask = |qd1: &[f64]| {
            let mut qd_t = qd1.to_vec();
            qd_t[2] += 8.8 / 30.0; // 2 z w = 30 1/s
            (q1.clone(), qd_t)
        };
        let (mut q_t, mut qd_t) = ask(&qd1);
        let mut a = vec![0.0; 7];
        drive.acceleration(&q1, &qd1, &q_t, &qd_t, &mut a);
        assert!(a[2] < ACCELERATION_FRACTION * limits[2], "{a:?}");
        assert!(drive.limit(11, &q1, &qd1, &mut q_t, &mut qd_t));
        assert!((drive.bias()[2] - 2.5).abs() < 1e-9, "{:?}", drive.bias());
        drive.acceleration(&q1, &qd1, &q_t, &qd_t, &mut a);
        assert!(
            a[2] + 2.5 <= ACCELERATION_FRACTION * limits[2] + 1e-9,
            "joint 3: {} + 2.5 rad/s^2",
            a[2]
        );
        // A bias against the ask is not counted on: tick 12, the arm took 2.5 rad/s^2
        // less than commanded; an ask of 9.5 rad/s^2 is cut to the bound all the same.
        let mut a1 = vec![0.0; 7];
        drive.acceleration(&q1, &qd1, &q_t, &qd_t, &mut a1);
        let qd2: Vec<f64> = (0..7)
            .map(|k| qd1[k] + dt * (a1[k] - if k == 2 { 2.5 } else { 0.0 }))
            .collect();
        let q2: Vec<f64> = q1.iter().zip(&qd1).map(|(q, v)| q + v * dt).collect();
        let (mut q_t, mut qd_t) = (q2.clone(), qd2.clone());
        qd_t[2] += 9.5 / 30.0;
        assert!(drive.limit(12, &q2, &qd2, &mut q_t, &mut qd_t));
        assert!((drive.bias()[2] + 2.5).abs() < 1e-9, "{:?}", drive.bias());
        drive.acceleration(&q2, &qd2, &q_t, &qd_t, &mut a);
        assert!(
            (a[2] - ACCELERATION_FRACTION * limits[2]).abs() < 1e-9,
            "joint 3: {}",
            a[2]
        );
        // Tick 15 after 12: a gap, no bias; the first ask passes unchanged.
        let (mut q_t, mut qd_t) = ask(&qd1);
        assert!(!drive.limit(15, &q1, &qd1, &mut q_t, &mut qd_t));
        assert!(drive.bias().iter().all(|b| *b == 0.0));
    }
}
