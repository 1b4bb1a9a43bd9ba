//! Scenarios end to end over Zenoh: every shipped scenario runs under the `script`
//! strategy; its metrics agree with a direct computation from the recorded joint states
//! (forward kinematics and analytic sphere-capsule distances, independent of the sim's
//! parry queries); the same scenario twice gives identical metrics; the binary writes
//! the documented JSON.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::Vector3;
use zenarm_cli::scenario::{self, Metrics, RunRecord, Strategy};
use zenarm_config::Config;
use zenarm_config::scenario::{PrimitiveSpec, Scenario, ShapeSpec};
use zenarm_geometry::oracle;
use zenarm_model::Robot;

fn scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("config/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

fn number(value: Option<f64>, key: &str) -> f64 {
    value.unwrap_or_else(|| panic!("metric {key} is null"))
}

/// Min clearance and tracking recomputed from the recorded joint states alone.
/// The clearance to every sphere (whole or part of a compound) and the tracking RMS,
/// computed here from the recorded joints; `exact` is false when the scenario also has
/// non-sphere parts, whose clearance the reported value may undercut.
fn direct(scenario: &Scenario, record: &RunRecord) -> (Option<f64>, bool, f64) {
    let robot = Robot::panda();
    let mut capsules = Vec::new();
    let mut min_clearance: Option<f64> = None;
    let mut exact = true;
    let mut squared = Vec::new();
    for state in record.states.iter().filter(|s| s.tick >= 1) {
        let t = state.tick as f64 * record.dt_s;
        let frames = robot.forward_kinematics(&state.q).expect("fk");
        robot.posed_capsules_into(&frames, &mut capsules);
        for o in &scenario.obstacles {
            let origin = Vector3::from(o.motion.position(t));
            let spheres: Vec<(Vector3<f64>, f64)> = match &o.shape {
                ShapeSpec::Primitive(PrimitiveSpec::Sphere { radius_m }) => {
                    vec![(origin, *radius_m)]
                }
                ShapeSpec::Primitive(_) => {
                    exact = false;
                    Vec::new()
                }
                ShapeSpec::Compound(c) => c
                    .parts
                    .iter()
                    .filter_map(|p| match p.shape {
                        PrimitiveSpec::Sphere { radius_m } => {
                            Some((origin + Vector3::from(p.offset), radius_m))
                        }
                        _ => {
                            exact = false;
                            None
                        }
                    })
                    .collect(),
            };
            for (c, radius_m) in spheres {
                for cap in &capsules {
                    let d = oracle::capsule_sphere(cap, &c, radius_m).distance_m;
                    min_clearance = Some(min_clearance.map_or(d, |m| m.min(d)));
                }
            }
        }
        if t >= scenario.metrics_from_s {
            let target = Vector3::from(scenario.task.target(t));
            squared.push((frames[8].translation - target).norm_squared());
        }
    }
    let rms = (squared.iter().sum::<f64>() / squared.len() as f64).sqrt();
    (min_clearance, exact, rms)
}

/// The path of the shipped scenario `name` (`config/scenarios/<name>.toml`).
fn shipped_path(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(format!("{name}.toml"))
}

#[test]
fn every_shipped_scenario_runs_and_its_metrics_match_a_direct_computation() -> anyhow::Result<()> {
    let files = scenarios();
    assert!(files.len() >= 3);
    for file in files {
        let s = Scenario::load(&file)?;
        let (metrics, record) = scenario::run(&Config::default(), &s, Strategy::Script, false)?;
        let ticks = (s.duration_s * 240.0).round() as u64;
        assert_eq!(metrics.ticks, ticks, "{}", s.name);
        assert_eq!(
            record.states.len() as u64,
            ticks + 1,
            "one JointState per tick, tick 0 included"
        );
        for (k, (state, d)) in record.states.iter().zip(&record.distances).enumerate() {
            assert_eq!((state.tick, d.tick), (k as u64, k as u64));
        }
        assert_eq!(
            metrics.missed_ticks, 0,
            "{}: lockstep never timed out",
            s.name
        );
        assert_eq!(metrics.rejected_commands, 0);
        let (clearance, exact, rms) = direct(&s, &record);
        match clearance {
            Some(c) if exact => {
                let reported = number(metrics.min_clearance_m, "min_clearance_m");
                assert!(
                    (reported - c).abs() < 1e-9,
                    "{}: clearance {reported} vs direct {c}",
                    s.name
                );
            }
            Some(c) => {
                // A compound with a cylinder: the sphere parts bound the clearance.
                let reported = number(metrics.min_clearance_m, "min_clearance_m");
                assert!(
                    reported <= c + 1e-9,
                    "{}: clearance {reported} vs spheres {c}",
                    s.name
                );
            }
            None => assert!(
                metrics.min_clearance_m.is_none(),
                "{}: no obstacle, no clearance",
                s.name
            ),
        }
        let reported = number(metrics.tracking_rms_m, "tracking_rms_m");
        assert!(
            (reported - rms).abs() < 1e-9,
            "{}: tracking {reported} vs direct {rms}",
            s.name
        );
        // Without contact the script follows its joint waypoints inside every limit (in the
        // static-sphere scenario the blind script hits the sphere, and the impacts do
        // push joints past their speed limits).
        if metrics.penetration_ticks == 0 {
            assert_eq!(metrics.joint_limit_violation_ticks, 0, "{}", s.name);
            assert_eq!(metrics.velocity_limit_violation_ticks, 0, "{}", s.name);
        }
    }
    Ok(())
}

/// A realtime run has its obstacles: the sim adds each from the runner's first update
/// (its shape and pose in one, since a realtime sim keeps the latest update per
/// obstacle key a tick). The runner used to send the add and the next pose, shapeless,
/// together at tick 0: the pose overwrote the add, every later pose was rejected ("does
/// not exist yet") and realtime runs measured the arm against an empty world (no
/// clearance at all, the free circle's tracking on the static sphere).
#[test]
fn a_realtime_run_has_its_obstacles() -> anyhow::Result<()> {
    let file = shipped_path("front-circle-static-sphere");
    let mut s = Scenario::load(&file)?;
    s.duration_s = 2.0;
    s.script = None;
    let (m, record) = scenario::run(&Config::default(), &s, Strategy::Qp, true)?;
    let rejected: Vec<_> = record
        .events
        .iter()
        .filter(|e| {
            matches!(
                e.kind,
                zenarm_messages::SimEventKind::ObstacleRejected { .. }
            )
        })
        .collect();
    assert!(rejected.is_empty(), "{rejected:?}");
    // The sphere at (0.6, 0, 0.5) is 0.23 m from the arm at the start.
    let start = number(m.start_clearance_m, "start_clearance_m");
    assert!((0.1..0.4).contains(&start), "{m:?}");
    assert!(m.min_clearance_m.is_some(), "{m:?}");
    assert_eq!(m.penetration_ticks, 0, "{m:?}");
    Ok(())
}

/// A run whose sim refuses one of its obstacles (here: over the sim's budget of obstacle
/// parts) ends at once, saying which and why, instead of running without it: in realtime
/// (before, the runner waited 20 s for a world that would never hold it) and in lockstep
/// (before, the run went on and its metrics had one obstacle fewer).
#[test]
fn a_run_whose_sim_refuses_an_obstacle_says_so() -> anyhow::Result<()> {
    let file = shipped_path("front-circle-pinch");
    let mut s = Scenario::load(&file)?;
    s.duration_s = 1.0;
    let mut config = Config::default();
    config.sim.max_obstacle_parts = 1;
    for realtime in [true, false] {
        // The sim's reason, not the runner's stall (its 20 s wait for the world).
        let error = match scenario::run(&config, &s, Strategy::Script, realtime) {
            Ok((m, _)) => panic!("realtime {realtime}: the run went on without an obstacle: {m:?}"),
            Err(e) => format!("{e:#}"),
        };
        assert!(
            error.contains("refused obstacle right") && error.contains("sim.max_obstacle_parts"),
            "realtime {realtime}: {error}"
        );
    }
    Ok(())
}

#[test]
fn the_same_scenario_twice_gives_identical_metrics() -> anyhow::Result<()> {
    let file = shipped_path("front-circle-sweeping-sphere");
    let s = Scenario::load(&file)?;
    let (a, ra) = scenario::run(&Config::default(), &s, Strategy::Script, false)?;
    let (b, rb) = scenario::run(&Config::default(), &s, Strategy::Script, false)?;
    assert!(
        ra.states == rb.states && ra.distances == rb.distances,
        "the streams are bit-identical"
    );
    assert!(a.wall_time_s.is_some() && a.controller_tick_us_p50.is_some());
    assert_eq!(a.without_timings(), b.without_timings());
    Ok(())
}

#[test]
fn scenario_run_and_demo_refuse_zenoh_options_they_would_ignore() -> anyhow::Result<()> {
    let file = shipped_path("front-circle-free");
    for args in [
        vec![
            "scenario",
            "run",
            file.to_str().unwrap_or_default(),
            "--connect",
            "tcp/127.0.0.1:9",
        ],
        vec!["--zenoh-mode", "client", "demo"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
            .args(&args)
            .output()?;
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("in-process loopback network"), "{stderr}");
    }
    Ok(())
}

#[test]
fn the_binary_writes_the_metrics_json_and_refuses_unknown_strategies() -> anyhow::Result<()> {
    let file = shipped_path("front-circle-static-sphere");
    let out_file = std::env::temp_dir().join(format!("zenarm-metrics-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(["scenario", "run"])
        .arg(&file)
        .arg("--json")
        .arg(&out_file)
        .output()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The keys in alphabetical order, as serde_json printed the sorted map they were.
    let keys: Vec<&str> = std::str::from_utf8(&out.stdout)?
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix('"'))
        .filter_map(|l| l.split('"').next())
        .collect();
    let mut sorted = keys.clone();
    sorted.sort_unstable();
    assert_eq!(keys, sorted);
    let _: Metrics = serde_json::from_slice(&out.stdout)?;
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let written: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out_file)?)?;
    assert_eq!(printed, written);
    let object = printed.as_object().expect("one flat object");
    for key in [
        "scenario",
        "strategy",
        "min_clearance_m",
        "ticks_below_safety",
        "penetration_ticks",
        "tracking_rms_m",
        "tracking_max_m",
        "tracking_rms_free_m",
        "joint_limit_violation_ticks",
        "velocity_limit_violation_ticks",
        "joint_acc_rms",
        "jitter_peak_above_2hz_rad",
        "controller_tick_us_p50",
        "controller_tick_us_p99",
        "controller_tick_us_max",
        "sim_tick_us_p50",
        "sim_tick_us_p99",
        "acceleration_limit_violation_ticks",
        "missed_ticks",
        "watchdog_holds",
        "rejected_commands",
        "wall_time_s",
        "realtime_factor",
    ] {
        assert!(object.contains_key(key), "missing {key}");
    }
    assert!(
        object.values().all(|v| !v.is_object() && !v.is_array()),
        "flat"
    );
    assert_eq!(printed["scenario"], "front-circle-static-sphere");
    std::fs::remove_file(&out_file).ok();
    for (strategy, code) in [("warp-drive", 2), ("QP", 2)] {
        let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
            .args(["scenario", "run"])
            .arg(&file)
            .args(["--strategy", strategy])
            .output()?;
        assert_eq!(
            out.status.code(),
            Some(code),
            "{strategy}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

#[test]
fn the_demo_prints_a_summary_row_per_strategy() -> anyhow::Result<()> {
    let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .arg("demo")
        .output()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout)?;
    // A row's figures: the cells after the strategy's label (which may hold spaces).
    let row = |strategy: Strategy| -> Vec<String> {
        let label = zenarm_cli::demo::label(strategy.name());
        let rows: Vec<&str> = text
            .lines()
            .filter(|l| l.trim_start().starts_with(&format!("{label} ")))
            .collect();
        assert_eq!(rows.len(), 1, "{strategy}: {text}");
        let cells: Vec<String> = rows[0][rows[0].find(&label).unwrap_or(0) + label.len()..]
            .split_whitespace()
            .map(str::to_owned)
            .collect();
        assert_eq!(cells.len(), zenarm_cli::demo::FIGURE_COLUMNS, "{text}");
        cells
    };
    // clearance mm, penetration ticks, rms mm, max mm, jitter, violations,
    // planner p99 us, replans, late ticks, x real time
    let cells = row(Strategy::Script);
    let clearance: f64 = cells[0].parse()?;
    assert!(
        clearance > 0.0 && cells[1] == "0",
        "the sweeping sphere misses the script's arm: {text}"
    );
    assert!(
        cells[2].parse::<f64>()? < 5.0,
        "the IK script tracks the circle to millimetres: {text}"
    );
    // No planner node: no planner figures.
    assert_eq!(cells[6..9], ["-", "-", "-"], "{text}");
    // The QP keeps the whole arm clear of the sweeping sphere: 50 mm safety, 5 mm slack.
    let qp = row(Strategy::Qp);
    assert!(qp[0].parse::<f64>()? >= 45.0 && qp[1] == "0", "{text}");
    row(Strategy::Seed);
    // The planners, in their node: clear of the sphere, and their node's figures.
    for strategy in [Strategy::Sqp, Strategy::Mpc, Strategy::Hybrid] {
        let cells = row(strategy);
        assert!(
            cells[0].parse::<f64>()? >= 45.0 && cells[1] == "0",
            "{strategy}: {text}"
        );
        assert!(cells[6].parse::<f64>()? > 0.0, "{strategy}: {text}");
        assert!(cells[7].parse::<u64>()? >= 1, "{strategy}: {text}");
        let late: u64 = cells[8].parse()?;
        // The figure for the MPC (and the played plan): never late in lockstep.
        if strategy != Strategy::Hybrid {
            assert_eq!(late, 0, "{strategy}: never late in lockstep: {text}");
        }
    }
    // Header, rule and one row per strategy, nothing else in the table.
    let table: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("strategy "))
        .take_while(|l| !l.is_empty())
        .collect();
    assert_eq!(table.len(), 2 + Strategy::ALL.len(), "{text}");
    Ok(())
}
