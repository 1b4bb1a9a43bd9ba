//! `[script]`: the `script` strategy's joint waypoints, linearly interpolated.

use serde::{Deserialize, Serialize};

use super::{Failure, increasing_times};

/// Joint waypoints at times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedJoints {
    /// Time, s.
    pub t_s: f64,
    /// Joint positions, rad.
    pub q: Vec<f64>,
}

/// `[script]`: the `script` strategy's joint trajectory, linearly interpolated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// The waypoints, in increasing time.
    pub waypoints: Vec<TimedJoints>,
}

impl Script {
    /// The scripted joint positions at time `t` (held outside the waypoints' span).
    pub fn q(&self, t: f64) -> Vec<f64> {
        let w = &self.waypoints;
        match w.iter().position(|p| p.t_s > t) {
            None => w.last().map(|p| p.q.clone()).unwrap_or_default(),
            Some(0) => w[0].q.clone(),
            Some(i) => {
                let (a, b) = (&w[i - 1], &w[i]);
                let s = (t - a.t_s) / (b.t_s - a.t_s);
                a.q.iter().zip(&b.q).map(|(x, y)| x + (y - x) * s).collect()
            }
        }
    }
}

/// Checks a script for a robot of `joints` joints.
pub(super) fn check(script: &Script, joints: usize) -> Result<(), Failure> {
    increasing_times(
        "script.waypoints".into(),
        script.waypoints.iter().map(|w| w.t_s),
    )?;
    for (i, w) in script.waypoints.iter().enumerate() {
        if w.q.len() != joints || w.q.iter().any(|v| !v.is_finite()) {
            return Err((
                format!("script.waypoints[{i}].q"),
                format!("needs {joints} finite joint values"),
            ));
        }
    }
    Ok(())
}
