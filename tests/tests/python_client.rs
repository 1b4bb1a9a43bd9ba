//! `scripts/move_obstacle.py`, a plain Python Zenoh client packing the wire format with
//! `struct`, sweeps a sphere through a running sim; the sim's reported distance follows
//! the script from the start pose to the end pose. `scripts/sim_control.py`, the same kind
//! of client, pauses, steps, resumes and resets a sim started paused, and reports what
//! the sim refuses.
//!
//! Needs the `eclipse-zenoh` Python package (scripts/requirements.txt), so it is ignored
//! by a plain `cargo test`; `.ci/run` installs the package in a virtual environment and
//! runs this test with `ZENARM_PYTHON` pointing at that environment's interpreter.

use std::process::Command;
use std::time::Duration;

use zenarm_config::{Config, SimConfig};
use zenarm_messages::{Distances, Pose, Primitive, Shape, keys};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_runtime::LoopbackNet;
use zenarm_sim::{World, WorldSettings};
use zenarm_tests::{Inbox, first_obstacle_distances, repo_root, start_sim};

/// The minimum distance the sim computes for a sphere of `radius` at `position`, with
/// the arm at rest in the ready pose.
fn expected_distance(position: [f64; 3], radius: f64) -> f64 {
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(&SimConfig::default(), &robot).expect("settings");
    let mut world = World::new(robot, settings, &PANDA_READY).expect("world");
    let shape = Shape::Primitive(Primitive::Sphere { radius_m: radius });
    world
        .set_obstacle("ball", Pose::at(position), Some(shape))
        .expect("set");
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    world.distances_into(0.0, &mut out);
    let o = &out.obstacles[0];
    o.closest_capsule()
        .expect("the Panda has capsules")
        .distance_m
}

#[test]
#[ignore = "needs the eclipse-zenoh Python package; .ci/run runs it with ZENARM_PYTHON set"]
fn the_python_sweep_moves_the_obstacle_and_the_distance_follows() -> anyhow::Result<()> {
    let python = std::env::var("ZENARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let net = LoopbackNet::new()?;
    let sim = start_sim(&net, &Config::default())?;
    let client = net.session()?;
    let distances: Inbox<Distances> = Inbox::new(&client, &keys::distances("panda")?)?;
    let (from, to) = ([0.9, 0.0, 0.5], [0.6, 0.0, 0.5]);
    let out = Command::new(&python)
        .arg(repo_root().join("scripts/move_obstacle.py"))
        .args([
            "ball",
            "--sphere",
            "0.05",
            "--speed",
            "0.5",
            "--connect",
            net.endpoint(),
        ])
        .args(["--from", "0.9", "0", "0.5", "--to", "0.6", "0", "0.5"])
        .output()?;
    assert!(
        out.status.success(),
        "the script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Let the last pose reach a tick, then read everything the sim published.
    std::thread::sleep(Duration::from_millis(100));
    let seen = first_obstacle_distances(&distances.drain());
    assert!(seen.len() > 100, "{} ticks with the ball", seen.len());
    let (first, last) = (seen[0], seen[seen.len() - 1]);
    let (d_from, d_to) = (expected_distance(from, 0.05), expected_distance(to, 0.05));
    assert!(
        (first - d_from).abs() < 0.02,
        "start: sim {first}, expected {d_from}"
    );
    assert!(
        (last - d_to).abs() < 1e-3,
        "end: sim {last}, expected {d_to}"
    );
    // In between it only shrinks (the sphere approaches along x), within solver noise.
    for w in seen.windows(2) {
        assert!(
            w[1] <= w[0] + 1e-6,
            "distance grew from {} to {}",
            w[0],
            w[1]
        );
    }
    sim.stop()?;
    Ok(())
}

/// `scripts/sim_control.py ARGS` against `net`: (exit code, stdout, stderr).
fn sim_control(net: &LoopbackNet, args: &[&str]) -> anyhow::Result<(Option<i32>, String, String)> {
    let python = std::env::var("ZENARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(repo_root().join("scripts/sim_control.py"))
        .args(["--connect", net.endpoint(), "--timeout", "5"])
        .args(args)
        .output()?;
    Ok((
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).trim().to_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    ))
}

#[test]
#[ignore = "needs the eclipse-zenoh Python package; .ci/run runs it with ZENARM_PYTHON set"]
fn the_python_control_script_steps_resumes_and_resets_a_paused_sim() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let mut config = Config::default();
    config.sim.start_paused = true;
    let sim = start_sim(&net, &config)?;
    let client = net.session()?;
    let states: Inbox<zenarm_messages::JointState> = Inbox::new(&client, &keys::state("panda")?)?;
    let done = |args: &[&str]| -> anyhow::Result<String> {
        let (code, stdout, stderr) = sim_control(&net, args)?;
        anyhow::ensure!(code == Some(0), "{args:?}: exit {code:?}: {stderr}");
        Ok(stdout)
    };
    assert_eq!(done(&["pause"])?, "tick 0");
    assert_eq!(done(&["step", "3"])?, "tick 3");
    // The sim published exactly those three ticks' states after tick 0.
    std::thread::sleep(Duration::from_millis(100));
    let ticks: Vec<u64> = states.drain().iter().map(|s| s.tick).collect();
    assert!(ticks.ends_with(&[1, 2, 3]), "{ticks:?}");
    // Refused by the sim: exit 1 with its reason.
    let (code, _, stderr) = sim_control(&net, &["reset", "0", "0", "0"])?;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("the sim refused"), "{stderr}");
    let (code, _, stderr) =
        sim_control(&net, &["resume"]).and_then(|_| sim_control(&net, &["step"]))?;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("paused"), "{stderr}");
    // Never valid: exit 2 before anything is sent.
    for args in [
        &["step", "0"][..],
        &["source", "bad/name"],
        &["reset", "nan"],
    ] {
        let (code, _, stderr) = sim_control(&net, args)?;
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
    }
    assert_eq!(done(&["reset"])?, "tick 0");
    sim.stop()?;
    let (code, _, stderr) = sim_control(&net, &["pause"])?;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("no sim answered"), "{stderr}");
    Ok(())
}
