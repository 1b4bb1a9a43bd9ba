//! `zenarm demo`: the main job. All nodes in this process, the front circle with a sphere
//! sweeping across the arm, run in lockstep under every strategy, and a short summary
//! table printed.

use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

use crate::scenario::{self, Metrics, Strategy};

/// The demo scenario, built in so the demo runs from anywhere.
pub const DEMO_SCENARIO: &str =
    include_str!("../../../config/scenarios/front-circle-sweeping-sphere.toml");

fn cell(value: Option<f64>, scale: f64, digits: usize) -> String {
    match value {
        Some(v) => format!("{:.*}", digits, v * scale),
        None => "-".into(),
    }
}

fn count(value: Option<u64>) -> String {
    value.map_or_else(|| "-".into(), |n| n.to_string())
}

/// A strategy's name in the table: `sqp` is the one planner told the obstacles' motion.
pub fn label(strategy: &str) -> String {
    if strategy == Strategy::Sqp.name() {
        format!("{strategy} (knew the future)")
    } else {
        strategy.to_owned()
    }
}

/// The number of columns of [`table`]'s rows after the strategy's label.
pub const FIGURE_COLUMNS: usize = 10;

/// The summary table of some runs: per strategy, its safety, tracking and smoothness
/// figures, and the planner node's (`-` without one: its p99 compute time, its re-plans,
/// its late ticks).
pub fn table(runs: &[Metrics]) -> String {
    let header = [
        "strategy",
        "min clearance mm",
        "penetration ticks",
        "tracking rms mm",
        "tracking max mm",
        "jitter >2 Hz mrad",
        "limit violations",
        "planner p99 us",
        "replans",
        "late ticks",
        "x real time",
    ];
    let mut rows = vec![header.iter().map(|s| s.to_string()).collect::<Vec<_>>()];
    for m in runs {
        let violations = m.joint_limit_violation_ticks + m.velocity_limit_violation_ticks;
        rows.push(vec![
            label(&m.strategy),
            cell(m.min_clearance_m, 1e3, 1),
            cell(Some(m.penetration_ticks as f64), 1.0, 0),
            cell(m.tracking_rms_m, 1e3, 1),
            cell(m.tracking_max_m, 1e3, 1),
            cell(m.jitter_peak_above_2hz_rad, 1e3, 3),
            violations.to_string(),
            cell(m.planner_compute_us_p99, 1.0, 0),
            count(m.planner_replans),
            count(m.planner_late_ticks),
            cell(m.realtime_factor, 1.0, 1),
        ]);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| rows.iter().map(|r| r[c].len()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for (i, row) in rows.iter().enumerate() {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(v, w)| format!("{v:>w$}"))
            .collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
        if i == 0 {
            out.push_str(
                &widths
                    .iter()
                    .map(|w| "-".repeat(*w))
                    .collect::<Vec<_>>()
                    .join("  "),
            );
            out.push('\n');
        }
    }
    out
}

/// Runs the demo and returns the text it prints.
pub fn run(config: &Config) -> anyhow::Result<String> {
    let scenario = Scenario::from_toml_str(
        DEMO_SCENARIO,
        std::path::Path::new("front-circle-sweeping-sphere.toml"),
    )?;
    let mut runs = Vec::new();
    for strategy in Strategy::ALL {
        let (metrics, _) = scenario::run(config, &scenario, strategy, false)?;
        runs.push(metrics);
    }
    let mut out = format!(
        "zenarm demo: {} ({} s, lockstep over Zenoh on loopback)\n\
         task: the front circle (centre 0.45 0 0.5, radius 0.15 m, 1 rad/s); a 5 cm sphere sweeps across the arm at 0.1 m/s\n\n",
        scenario.name, scenario.duration_s
    );
    out.push_str(&table(&runs));
    out.push_str(
        "\nscript: replays joint waypoints solved offline by IK on the circle; it knows nothing of obstacles.\n\
         seed: the report's lift-IK controller; qp: the velocity QP with whole-arm clearance.\n\
         sqp: one offline plan of the whole run by the optimizer node, told the sphere's motion in advance\n\
         (the one planner that knew the future; x real time excludes the plan), played by the node;\n\
         mpc: the optimizer node re-planning every tick from the current state, the sphere as the sim\n\
         reports it, predicted at constant velocity (one faster than 0.3 m/s only 0.25 m on);\n\
         hybrid: the optimizer node plans 3 s ahead with the sphere as sensed and predicted, re-planning\n\
         when the world departs from the prediction; the reactive QP tracks that plan with hard clearance.\n\
         planner p99 us, replans, late ticks: the planner node's own figures from its statuses\n\
         (compute time per tick, re-plans made, ticks answered after the next state).\n",
    );
    Ok(out)
}
