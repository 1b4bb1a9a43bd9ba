//! Playing a plan back at the sim's rate: a C2 cubic spline through the waypoints,
//! never one waypoint per tick (the report's playback stepped physics once per
//! waypoint, so its arm trailed the plan by up to 2.13 rad).
//!
//! Per joint, the clamped cubic spline (de Boor, *A Practical Guide to Splines*, ch. IV)
//! through `q_0..q_T`, by default with zero velocity at both ends (a plan starts and ends
//! at rest; [`Playback::with_slopes`] takes other end velocities, or none):
//! position, velocity and acceleration are continuous, so the drive never sees an
//! acceleration step at a waypoint. Sampled positions are clamped into the position
//! bounds the playback is given (the spline can bulge past waypoints on a bound; the
//! joints' limits, or, for the MPC, each plan's own bounds inside them), with the
//! velocity moving no further out there, and velocities to the joint velocity limits.
//! A clamp is a kink: the clamped sample's velocity steps and its acceleration
//! ([`Playback::acceleration`]) is the spline's, unclamped.

use zenarm_model::JointLimits;

/// `v` with the component that would carry a position clamped from `raw` to `clamped`
/// further out removed (unchanged when the clamp did nothing).
pub(crate) fn no_further_out(v: f64, raw: f64, clamped: f64) -> f64 {
    if clamped > raw {
        v.max(0.0)
    } else if clamped < raw {
        v.min(0.0)
    } else {
        v
    }
}

/// A plan ready to be sampled at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct Playback {
    waypoints: Vec<Vec<f64>>,
    /// Second derivatives at the knots, `[k][joint]`.
    curvature: Vec<Vec<f64>>,
    dt: f64,
    limits: Vec<JointLimits>,
}

/// Second derivatives of the cubic spline through `y`, knots `h` apart: the tridiagonal
/// system `M_(k-1) + 4 M_k + M_(k+1) = 6 (y_(k+1) - 2 y_k + y_(k-1)) / h^2`, with a
/// clamped end row where a slope is given (`Some`) and a natural one (`M = 0`) where
/// not, solved by the Thomas algorithm.
fn spline(y: &[f64], h: f64, start_slope: Option<f64>, end_slope: Option<f64>) -> Vec<f64> {
    let n = y.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mut sub = vec![1.0; n];
    let mut diag = vec![4.0; n];
    let mut sup = vec![1.0; n];
    let mut rhs = vec![0.0; n];
    sub[0] = 0.0;
    sup[n - 1] = 0.0;
    match start_slope {
        Some(v) => {
            diag[0] = 2.0;
            rhs[0] = 6.0 * ((y[1] - y[0]) / h - v) / h;
        }
        None => {
            diag[0] = 1.0;
            sup[0] = 0.0;
        }
    }
    match end_slope {
        Some(v) => {
            diag[n - 1] = 2.0;
            rhs[n - 1] = 6.0 * (v - (y[n - 1] - y[n - 2]) / h) / h;
        }
        None => {
            diag[n - 1] = 1.0;
            sub[n - 1] = 0.0;
        }
    }
    for k in 1..n - 1 {
        rhs[k] = 6.0 * (y[k + 1] - 2.0 * y[k] + y[k - 1]) / (h * h);
    }
    // Forward sweep, then back substitution.
    for k in 1..n {
        let w = sub[k] / diag[k - 1];
        diag[k] -= w * sup[k - 1];
        rhs[k] -= w * rhs[k - 1];
    }
    let mut m = vec![0.0; n];
    m[n - 1] = rhs[n - 1] / diag[n - 1];
    for k in (0..n - 1).rev() {
        m[k] = (rhs[k] - sup[k] * m[k + 1]) / diag[k];
    }
    m
}

impl Playback {
    /// The spline through `waypoints` (`q_0..q_T`, `dt` apart), clamping velocities to
    /// `limits`.
    pub fn new(waypoints: Vec<Vec<f64>>, dt: f64, limits: Vec<JointLimits>) -> Self {
        let n = waypoints.first().map_or(0, Vec::len);
        let rest = vec![0.0; n];
        Self::with_slopes(waypoints, dt, limits, Some(&rest), Some(&rest))
    }

    /// The spline with the given joint velocities at the first and last waypoint (`None`:
    /// a natural end, zero acceleration): a receding-horizon plan starts at the arm's
    /// velocity and does not brake at its horizon.
    pub fn with_slopes(
        waypoints: Vec<Vec<f64>>,
        dt: f64,
        limits: Vec<JointLimits>,
        start: Option<&[f64]>,
        end: Option<&[f64]>,
    ) -> Self {
        let t = waypoints.len();
        let n = waypoints.first().map_or(0, Vec::len);
        let per_joint: Vec<Vec<f64>> = (0..n)
            .map(|j| {
                let y: Vec<f64> = waypoints.iter().map(|q| q[j]).collect();
                let slope = |v: Option<&[f64]>| v.and_then(|v| v.get(j)).copied();
                spline(&y, dt, slope(start), slope(end))
            })
            .collect();
        let curvature = (0..t)
            .map(|k| (0..n).map(|j| per_joint[j][k]).collect())
            .collect();
        Self {
            waypoints,
            curvature,
            dt,
            limits,
        }
    }

    /// Time of the last waypoint, s.
    pub fn duration(&self) -> f64 {
        self.waypoints.len().saturating_sub(1) as f64 * self.dt
    }

    /// Position and velocity at time `t` (held, at rest, outside `[0, duration]`).
    pub fn sample(&self, t: f64) -> (Vec<f64>, Vec<f64>) {
        if self.waypoints.is_empty() {
            return (Vec::new(), Vec::new());
        }
        let last = self.waypoints.len() - 1;
        if t < 0.0 || last == 0 {
            return (
                self.waypoints[0].clone(),
                vec![0.0; self.waypoints[0].len()],
            );
        }
        if t >= self.duration() {
            return (
                self.waypoints[last].clone(),
                vec![0.0; self.waypoints[last].len()],
            );
        }
        let h = self.dt;
        let k = ((t / h).floor() as usize).min(last - 1);
        let s = t - k as f64 * h;
        let r = h - s;
        let (a, b) = (&self.waypoints[k], &self.waypoints[k + 1]);
        let (ma, mb) = (&self.curvature[k], &self.curvature[k + 1]);
        let mut q = Vec::with_capacity(a.len());
        let mut qd = Vec::with_capacity(a.len());
        for j in 0..a.len() {
            let ca = a[j] / h - ma[j] * h / 6.0;
            let cb = b[j] / h - mb[j] * h / 6.0;
            let p = ma[j] * r * r * r / (6.0 * h) + mb[j] * s * s * s / (6.0 * h) + ca * r + cb * s;
            let v = -ma[j] * r * r / (2.0 * h) + mb[j] * s * s / (2.0 * h) - ca + cb;
            match self.limits.get(j) {
                Some(l) => {
                    // A spline through waypoints on a limit can bulge past it: the target
                    // stays on the limit, moving no further out.
                    let clamped = l.clamp(p);
                    q.push(clamped);
                    qd.push(no_further_out(v.clamp(-l.velocity, l.velocity), p, clamped));
                }
                None => {
                    q.push(p);
                    qd.push(v);
                }
            }
        }
        (q, qd)
    }

    /// Acceleration at time `t` (zero outside `[0, duration]`, where the plan is held).
    pub fn acceleration(&self, t: f64) -> Vec<f64> {
        let n = self.waypoints.first().map_or(0, Vec::len);
        let last = self.waypoints.len().saturating_sub(1);
        if t < 0.0 || last == 0 || t >= self.duration() {
            return vec![0.0; n];
        }
        let h = self.dt;
        let k = ((t / h).floor() as usize).min(last - 1);
        let s = t - k as f64 * h;
        let (ma, mb) = (&self.curvature[k], &self.curvature[k + 1]);
        (0..n).map(|j| (ma[j] * (h - s) + mb[j] * s) / h).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spline_passes_through_the_waypoints_with_continuous_derivatives() {
        let w = vec![vec![0.0], vec![0.1], vec![0.3], vec![0.2], vec![0.25]];
        let dt = 0.5;
        let p = Playback::new(w.clone(), dt, Vec::new());
        for (k, q) in w.iter().enumerate() {
            assert!(
                (p.sample(k as f64 * dt).0[0] - q[0]).abs() < 1e-12,
                "knot {k}"
            );
        }
        let h = 1e-6;
        // Velocity is the derivative of the position, and continuous across knots.
        for t in [0.1, 0.6, 1.2, 1.4, 1.9] {
            let fd = (p.sample(t + h).0[0] - p.sample(t - h).0[0]) / (2.0 * h);
            assert!((fd - p.sample(t).1[0]).abs() < 1e-6, "t={t}");
        }
        for k in 1..4 {
            let t = k as f64 * dt;
            let (before, after) = (p.sample(t - 1e-9).1[0], p.sample(t + 1e-9).1[0]);
            assert!((before - after).abs() < 1e-6, "velocity jump at knot {k}");
            // Acceleration continuity: one-sided difference quotients agree.
            let acc_l = (p.sample(t - 1e-7).1[0] - p.sample(t - 2e-4).1[0]) / (2e-4 - 1e-7);
            let acc_r = (p.sample(t + 2e-4).1[0] - p.sample(t + 1e-7).1[0]) / (2e-4 - 1e-7);
            assert!(
                (acc_l - acc_r).abs() < 1e-2,
                "acceleration jump at knot {k}: {acc_l} {acc_r}"
            );
        }
        // The acceleration is the derivative of the velocity.
        for t in [0.1, 0.6, 1.2, 1.4, 1.9] {
            let fd = (p.sample(t + h).1[0] - p.sample(t - h).1[0]) / (2.0 * h);
            assert!((fd - p.acceleration(t)[0]).abs() < 1e-5, "t={t}");
        }
        assert_eq!(p.acceleration(5.0), vec![0.0]);
        // At rest at both ends, held outside.
        assert!(p.sample(1e-9).1[0].abs() < 1e-6);
        assert_eq!(p.sample(5.0), (vec![0.25], vec![0.0]));
        assert_eq!(p.sample(-1.0), (vec![0.0], vec![0.0]));
    }
}
