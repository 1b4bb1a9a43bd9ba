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

/// The summary table of some runs.
pub fn table(runs: &[Metrics]) -> String {
    let header = [
        "strategy",
        "min clearance mm",
        "penetration ticks",
        "tracking rms mm",
        "tracking max mm",
        "jitter >2 Hz mrad",
        "limit violations",
        "x real time",
    ];
    let mut rows = vec![header.iter().map(|s| s.to_string()).collect::<Vec<_>>()];
    for m in runs {
        let violations = m.joint_limit_violation_ticks + m.velocity_limit_violation_ticks;
        rows.push(vec![
            m.strategy.clone(),
            cell(m.min_clearance_m, 1e3, 1),
            cell(Some(m.penetration_ticks as f64), 1.0, 0),
            cell(m.tracking_rms_m, 1e3, 1),
            cell(m.tracking_max_m, 1e3, 1),
            cell(m.jitter_peak_above_2hz_rad, 1e3, 3),
            violations.to_string(),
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
         sqp: one offline plan of the whole run, the sphere's motion known (x real time excludes the plan);\n\
         mpc: re-plans every tick from the current state, the sphere held where it is.\n",
    );
    Ok(out)
}
