//! Issue 16, item 2: `zenarm replay` republished every recorded key, `cmd/*` and
//! `obstacles/*` included, so replaying a recording onto a live robot drove its arm.
//! Expected: replayed onto the recorded robot's keys, the messages that act on a robot
//! (joint targets, obstacle updates, flange goals, hybrid plans) are held back and said
//! so; `--with-commands` publishes them; `--robot <other>` (another robot's name)
//! publishes them on that robot's keys.
//!
//! A recording made by the recorder from hand-made wire messages, replayed by the
//! `zenarm` binary (a Zenoh client of a loopback hub on `tcp/127.0.0.1:0`) into a
//! subscriber on `zenarm/<robot>/**`.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenarm_messages::{
    FlangeGoal, JointState, JointTarget, NodeStatus, ObstacleAction, ObstacleUpdate, Pose,
    Primitive, Shape, encode, keys,
};
use zenarm_model::Robot;
use zenarm_recorder::{LogClock, Recorder};
use zenarm_runtime::LoopbackNet;
use zenarm_tests::ScratchDir;
use zenoh::Wait;

/// Samples received per key.
type Received = Arc<Mutex<BTreeMap<String, u64>>>;

fn joint_state(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / 240.0,
        q: vec![0.0; 7],
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::at([0.3, 0.0, 0.5]),
    }
}

/// Writes a recording of robot `panda`: per tick a state, a target on `cmd/reactive`, a
/// status; an obstacle set and a flange goal once; the last message a state (tick 9).
/// Returns the count per key.
fn record(path: &Path) -> anyhow::Result<BTreeMap<String, u64>> {
    let (ctx, writer) = zenarm_recorder::create_mcap(path)?;
    let mut recorder = Recorder::new(&ctx, "panda", Robot::panda(), LogClock::Wall)?;
    let mut t = 1_000u64;
    let mut ingest = |key: String, payload: Vec<u8>| {
        t += 1_000;
        recorder.ingest(&key, &payload, t);
    };
    ingest(
        keys::obstacle("panda", "ball")?,
        encode(&ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::at([0.4, 0.0, 0.5]),
                shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.05 })),
            },
        }),
    );
    ingest(
        keys::reactive_goal("panda")?,
        encode(&FlangeGoal {
            position: [0.4, 0.1, 0.5],
            velocity: [0.0; 3],
        }),
    );
    for tick in 0..10 {
        ingest(keys::state("panda")?, encode(&joint_state(tick)));
        if tick < 9 {
            ingest(
                keys::cmd("panda", "reactive")?,
                encode(&JointTarget {
                    tick,
                    q: vec![0.0; 7],
                    qd: None,
                }),
            );
            ingest(
                keys::status("panda", "reactive")?,
                encode(&NodeStatus::nominal(tick)),
            );
        }
    }
    let counts = recorder.stats().samples.clone();
    drop(recorder);
    writer.close()?;
    Ok(counts)
}

fn listen(
    session: &zenoh::Session,
    robot: &str,
) -> anyhow::Result<(Received, zenoh::pubsub::Subscriber<()>)> {
    let received: Received = Arc::default();
    let sink = received.clone();
    let subscriber = session
        .declare_subscriber(format!("zenarm/{robot}/**"))
        .callback(move |s| {
            if let Ok(mut map) = sink.lock() {
                *map.entry(s.key_expr().as_str().to_owned()).or_default() += 1;
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((received, subscriber))
}

/// Runs `zenarm [pre..] replay --fast ... file [post..]`; its stdout.
fn replay(net: &LoopbackNet, file: &Path, pre: &[&str], post: &[&str]) -> anyhow::Result<String> {
    let output = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(pre)
        .args([
            "replay",
            "--fast",
            "--wait",
            "5",
            "--zenoh-mode",
            "client",
            "--connect",
            net.endpoint(),
        ])
        .args(post)
        .arg(file)
        .stderr(Stdio::inherit())
        .output()?;
    anyhow::ensure!(output.status.success(), "replay failed: {output:?}");
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// Waits until `received` holds `n` samples in all (bounded); what it holds then.
fn wait_for(received: &Received, n: u64) -> BTreeMap<String, u64> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let now = received.lock().map(|m| m.clone()).unwrap_or_default();
        if now.values().sum::<u64>() >= n || Instant::now() > deadline {
            return now;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn acting(key: &str) -> bool {
    key.contains("/cmd/") || key.contains("/obstacles/") || key.ends_with("/reactive/goal")
}

#[test]
fn replay_holds_back_commands_unless_asked_or_renamed() -> anyhow::Result<()> {
    let scratch = ScratchDir::new("issue-16-replay")?;
    let file = scratch.join("commands.mcap");
    let recorded = record(&file)?;
    assert_eq!(recorded.len(), 5, "{recorded:?}");
    let passive: u64 = recorded
        .iter()
        .filter(|(k, _)| !acting(k))
        .map(|(_, n)| n)
        .sum();
    let net = LoopbackNet::new()?;
    let listener = net.session()?;
    let state_key = keys::state("panda")?;

    // Onto the recorded robot's keys: states and statuses only.
    let (received, _sub) = listen(&listener, "panda")?;
    let stdout = replay(&net, &file, &[], &[])?;
    assert!(
        stdout.contains(&format!("replayed {passive} messages on 2 keys"))
            && stdout.contains("held back"),
        "{stdout}"
    );
    let got = wait_for(&received, passive);
    assert_eq!(got.get(&state_key), Some(&10));
    // The last message replayed was a state, after every target: none came.
    std::thread::sleep(Duration::from_millis(200));
    let got = received.lock().map(|m| m.clone()).unwrap_or_default();
    let leaked: Vec<_> = got.keys().filter(|k| acting(k)).collect();
    assert!(leaked.is_empty(), "commands replayed: {leaked:?}");
    drop(_sub);

    // With --with-commands: everything, on the recorded keys.
    let (received, _sub) = listen(&listener, "panda")?;
    let stdout = replay(&net, &file, &[], &["--with-commands"])?;
    assert!(
        stdout.contains("replayed 30 messages on 5 keys"),
        "{stdout}"
    );
    assert_eq!(wait_for(&received, 30), recorded);
    drop(_sub);

    // Under another robot's name: everything, on that robot's keys.
    let (received, _sub) = listen(&listener, "twin")?;
    let stdout = replay(&net, &file, &["--robot", "twin"], &[])?;
    assert!(
        stdout.contains("replayed 30 messages on 5 keys"),
        "{stdout}"
    );
    let twin_cmd = keys::cmd("twin", "reactive")?;
    let got = wait_for(&received, 30);
    assert_eq!(got.get(&twin_cmd), Some(&9));
    assert_eq!(got.get(&keys::obstacle("twin", "ball")?), Some(&1));
    assert_eq!(got.get(&keys::reactive_goal("twin")?), Some(&1));

    // Under its own name given explicitly: held back as without --robot.
    let (_received, _sub) = listen(&listener, "panda")?;
    let stdout = replay(&net, &file, &["--robot", "panda"], &[])?;
    assert!(stdout.contains("held back"), "{stdout}");
    let _ = std::fs::remove_file(&file);
    Ok(())
}

#[test]
fn the_keys_that_act_on_a_robot_are_the_documented_ones() {
    use zenarm_recorder::replay::actuates;
    for key in [
        "zenarm/panda/cmd/reactive",
        "zenarm/panda/cmd/x/y",
        "zenarm/panda/obstacles/ball",
        "zenarm/panda/reactive/goal",
        "zenarm/panda/optimizer/trajectory",
        "zenarm/panda/sim/control",
        "zenarm/panda/optimizer/plan",
    ] {
        assert!(actuates(key), "{key}");
    }
    for key in [
        "zenarm/panda/sim/state",
        "zenarm/panda/sim/distances",
        "zenarm/panda/sim/events",
        "zenarm/panda/status/reactive",
        "zenarm/panda/status/cmd",
        "zenarm/panda/cmdx",
        "other/panda/cmd/reactive",
    ] {
        assert!(!actuates(key), "{key}");
    }
}
