//! `zenarm demo`: the main job. All nodes in this process, the front circle with a sphere
//! sweeping across the arm, run in lockstep under every strategy this build has, and a
//! short summary table printed.

use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

use crate::scenario::{self, Metrics, STRATEGIES};

/// The demo scenario, built in so the demo runs from anywhere.
pub const DEMO_SCENARIO: &str =
    include_str!("../../../config/scenarios/front-circle-sweeping-sphere.toml");

fn cell(m: &Metrics, key: &str, scale: f64, digits: usize) -> String {
    match m.get(key).and_then(|v| v.as_f64()) {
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
        let violations = [
            "joint_limit_violation_ticks",
            "velocity_limit_violation_ticks",
        ]
        .iter()
        .filter_map(|k| m.get(*k).and_then(|v| v.as_u64()))
        .sum::<u64>();
        rows.push(vec![
            m.get("strategy")
                .and_then(|v| v.as_str())
                .unwrap_or("?")
                .to_owned(),
            cell(m, "min_clearance_m", 1e3, 1),
            cell(m, "penetration_ticks", 1.0, 0),
            cell(m, "tracking_rms_m", 1e3, 1),
            cell(m, "tracking_max_m", 1e3, 1),
            cell(m, "jitter_peak_above_2hz_rad", 1e3, 3),
            violations.to_string(),
            cell(m, "realtime_factor", 1.0, 1),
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
    let mut skipped = Vec::new();
    for (strategy, available) in STRATEGIES {
        if !available {
            skipped.push(strategy);
            continue;
        }
        let (metrics, _) = scenario::run(config, &scenario, strategy, false)?;
        runs.push(metrics);
    }
    let mut out = format!(
        "zenarm demo: {} ({} s, lockstep over Zenoh on loopback)\n\
         task: the front circle (centre 0.45 0 0.5, radius 0.15 m, 1 rad/s); a 5 cm sphere sweeps across the arm at 0.1 m/s\n\n",
        scenario.name, scenario.duration_s
    );
    out.push_str(&table(&runs));
    if !skipped.is_empty() {
        out.push_str(&format!(
            "\nnot in this build yet: {}\n",
            skipped.join(", ")
        ));
    }
    out.push_str(
        "\nscript: replays joint waypoints solved offline by IK on the circle; it knows nothing of obstacles.\n\
         seed: the report's lift-IK controller; qp: the velocity QP with whole-arm clearance.\n\
         sqp: one offline plan of the whole run, the sphere's motion known (x real time excludes the plan);\n\
         mpc: re-plans every tick from the current state, the sphere held where it is.\n",
    );
    Ok(out)
}
