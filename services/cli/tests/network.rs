//! The network commands driven as a user drives them: the real `zenarm` binary against
//! an in-process sim on a loopback Zenoh network (router on tcp/127.0.0.1:0).

use std::process::{Command, Output};
use std::time::Duration;

use zenarm_config::Config;
use zenarm_messages::{ControlReply, ControlRequest, Distances, Primitive, Shape, keys};
use zenarm_runtime::LoopbackNet;
use zenarm_tests::{Inbox, RunningNode, control, first_obstacle_distances, start_sim};

fn zenarm(net: &LoopbackNet, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .arg("--connect")
        .arg(net.endpoint())
        .args(args)
        .output()
        .expect("zenarm runs")
}

fn setup() -> anyhow::Result<(LoopbackNet, RunningNode, zenoh::Session)> {
    let net = LoopbackNet::new()?;
    let sim = start_sim(&net, &Config::default())?;
    let client = net.session()?;
    Ok((net, sim, client))
}

fn obstacles(client: &zenoh::Session) -> anyhow::Result<Vec<zenarm_messages::ObstacleState>> {
    match control(client, "panda", &ControlRequest::Snapshot)? {
        ControlReply::Snapshot(world) => Ok(world.obstacles),
        other => anyhow::bail!("unexpected reply {other:?}"),
    }
}

/// Waits (up to 5 s) until the sim's world satisfies `check`.
fn eventually(
    client: &zenoh::Session,
    check: impl Fn(&[zenarm_messages::ObstacleState]) -> bool,
) -> anyhow::Result<()> {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        if check(&obstacles(client)?) {
            return Ok(());
        }
        anyhow::ensure!(
            std::time::Instant::now() < deadline,
            "the world never got there: {:?}",
            obstacles(client)?
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Asserts that `zenarm args` is refused as a usage error (exit 2), without a panic.
fn is_usage_error(net: &LoopbackNet, args: &[&str]) {
    let out = zenarm(net, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
}

/// Asserts that a command failed (exit 1, not a usage error) saying `text` on stderr.
fn fails_with(out: &Output, text: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(text), "{stderr}");
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A one-shot command returns once the sim's world shows its update (it asks the sim's
/// snapshot, sending again until then): the world is checked at once, never waited for.
#[test]
fn add_move_and_remove_an_obstacle() -> anyhow::Result<()> {
    let (net, sim, client) = setup()?;
    ok(&zenarm(
        &net,
        &[
            "obstacle", "add", "ball", "--sphere", "0.05", "--at", "0.5", "0", "0.5",
        ],
    ));
    let o = obstacles(&client)?;
    assert!(
        o.len() == 1
            && o[0].id == "ball"
            && o[0].pose.position == [0.5, 0.0, 0.5]
            && o[0].shape == Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        "after the add: {o:?}"
    );
    ok(&zenarm(
        &net,
        &["obstacle", "move", "ball", "0.4", "-0.1", "0.6"],
    ));
    let o = obstacles(&client)?;
    assert!(
        o.len() == 1 && o[0].pose.position == [0.4, -0.1, 0.6],
        "after the move: {o:?}"
    );
    ok(&zenarm(
        &net,
        &[
            "obstacle", "add", "crate", "--box", "0.1", "0.2", "0.3", "--at", "0.6", "0.3", "0.2",
        ],
    ));
    ok(&zenarm(
        &net,
        &[
            "obstacle",
            "add",
            "pole",
            "--cylinder",
            "0.03",
            "0.5",
            "--at",
            "0.3",
            "-0.4",
            "0.25",
        ],
    ));
    ok(&zenarm(
        &net,
        &[
            "obstacle",
            "add",
            "pill",
            "--capsule",
            "0.04",
            "0.2",
            "--at",
            "-0.3",
            "0.3",
            "0.4",
        ],
    ));
    assert_eq!(obstacles(&client)?.len(), 4);
    ok(&zenarm(&net, &["obstacle", "remove", "ball"]));
    let o = obstacles(&client)?;
    assert!(
        o.len() == 3 && o.iter().all(|x| x.id != "ball"),
        "after the remove: {o:?}"
    );
    // An update the sim refuses (moving an obstacle it does not have) fails with the
    // sim's reason (not the wait's end, whose error says "did not apply").
    let out = zenarm(&net, &["obstacle", "move", "ghost", "0.5", "0", "0.5"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("the sim refused the update of obstacle \"ghost\""),
        "{stderr}"
    );
    assert_eq!(
        obstacles(&client)?.len(),
        3,
        "a refused update changes nothing"
    );
    sim.stop()?;
    Ok(())
}

#[test]
fn bad_obstacle_commands_are_usage_errors_and_a_missing_sim_is_a_failure() -> anyhow::Result<()> {
    let (net, sim, _client) = setup()?;
    let bad: [&[&str]; 8] = [
        &["obstacle", "add", "ball", "--at", "0.5", "0", "0.5"],
        &[
            "obstacle", "add", "ball", "--sphere", "-0.05", "--at", "0.5", "0", "0.5",
        ],
        &[
            "obstacle", "add", "ball", "--sphere", "0.05", "--box", "1", "1", "1", "--at", "0",
            "0", "0",
        ],
        &[
            "obstacle", "add", "bad/id", "--sphere", "0.05", "--at", "0.5", "0", "0.5",
        ],
        &["obstacle", "move", "ball", "nan", "0", "0"],
        &["obstacle", "remove", "bad/id"],
        &[
            "obstacle", "sweep", "ball", "--from", "0", "0", "0", "--to", "1", "0", "0", "--speed",
            "-1",
        ],
        &[
            "obstacle", "sweep", "ball", "--from", "0", "0", "0", "--to", "1", "0", "0", "--speed",
            "1", "--rate", "0",
        ],
    ];
    for args in bad {
        is_usage_error(&net, args);
    }
    // With no router at all they are still usage errors: checked before the network.
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    let nowhere = format!("tcp/127.0.0.1:{}", listener.local_addr()?.port());
    drop(listener);
    for args in bad {
        let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
            .args(["--connect", &nowhere])
            .args(args)
            .output()?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    }
    sim.stop()?;
    // No sim any more: a one-shot command says so and fails.
    let out = zenarm(&net, &["obstacle", "move", "ball", "0.5", "0", "0.5"]);
    fails_with(&out, "no sim subscribes");
    Ok(())
}

#[test]
fn a_sweep_moves_the_obstacle_and_the_reported_distance_follows() -> anyhow::Result<()> {
    let (net, sim, client) = setup()?;
    let distances: Inbox<Distances> = Inbox::new(&client, &keys::distances("panda")?)?;
    // 0.3 m towards the arm at 1 m/s: 0.3 s of poses at 60 Hz.
    ok(&zenarm(
        &net,
        &[
            "obstacle", "sweep", "ball", "--sphere", "0.05", "--from", "0.9", "0", "0.5", "--to",
            "0.6", "0", "0.5", "--speed", "1.0",
        ],
    ));
    eventually(&client, |o| {
        o.len() == 1 && (o[0].pose.position[0] - 0.6).abs() < 1e-9
    })?;
    let seen = first_obstacle_distances(&distances.drain());
    assert!(seen.len() > 30, "distances over the sweep: {}", seen.len());
    let (first, last) = (seen[0], seen[seen.len() - 1]);
    assert!(
        first - last > 0.25,
        "the distance fell with the sweep: {first} -> {last}"
    );
    sim.stop()?;
    Ok(())
}

#[test]
fn watch_once_prints_the_arm_and_the_obstacles() -> anyhow::Result<()> {
    let (net, sim, _client) = setup()?;
    ok(&zenarm(
        &net,
        &[
            "obstacle", "add", "ball", "--sphere", "0.05", "--at", "0.5", "0", "0.5",
        ],
    ));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let text = loop {
        let out = zenarm(&net, &["watch", "--once"]);
        ok(&out);
        let text = String::from_utf8(out.stdout)?;
        if text.contains("ball") || std::time::Instant::now() > deadline {
            break text;
        }
    };
    for expected in [
        "active source: reactive",
        "tick ",
        "q (rad):",
        "flange (m):",
        "ball",
        "panda_link",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in:\n{text}");
    }
    sim.stop()?;
    Ok(())
}

#[test]
fn up_refuses_unknown_nodes() {
    let out = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(["up", "--only", "simulator"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown node"));
}

#[test]
fn up_runs_the_sim_until_interrupted() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let mut child = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args([
            "up",
            "--only",
            "sim",
            "--listen",
            "tcp/127.0.0.1:0",
            "--connect",
            net.endpoint(),
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()?;
    let client = net.session()?;
    zenarm_tests::wait_alive(&client, "panda", "sim", Duration::from_secs(20))?;
    let states: Inbox<zenarm_messages::JointState> = Inbox::new(&client, &keys::state("panda")?)?;
    states.next(Duration::from_secs(10))?;
    // SIGINT, as Ctrl-C sends: a clean exit, and the liveliness token goes away.
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()?;
    assert!(status.success());
    let code = child.wait()?;
    assert!(code.success(), "zenarm up exited with {code:?}");
    Ok(())
}

#[test]
fn nodes_in_separate_processes_talk_over_tcp() -> anyhow::Result<()> {
    // The test process holds only the router; the sim, an obstacle client and a viewer
    // are separate `zenarm` processes connected to it over loopback TCP.
    let net = LoopbackNet::new()?;
    let mut sim = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args([
            "up",
            "--only",
            "sim",
            "--listen",
            "tcp/127.0.0.1:0",
            "--connect",
            net.endpoint(),
        ])
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let result = (|| -> anyhow::Result<()> {
        zenarm_tests::wait_alive(net.hub(), "panda", "sim", Duration::from_secs(20))?;
        ok(&zenarm(
            &net,
            &[
                "obstacle", "add", "ball", "--sphere", "0.05", "--at", "0.55", "0", "0.5",
            ],
        ));
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            let out = zenarm(&net, &["watch", "--once"]);
            ok(&out);
            let text = String::from_utf8(out.stdout)?;
            if text.contains("ball") {
                assert!(text.contains("panda_link"), "{text}");
                return Ok(());
            }
            anyhow::ensure!(
                std::time::Instant::now() < deadline,
                "the viewer never saw the ball:\n{text}"
            );
        }
    })();
    Command::new("kill")
        .args(["-INT", &sim.id().to_string()])
        .status()?;
    let status = sim.wait()?;
    result?;
    assert!(status.success(), "the sim process exited with {status:?}");
    Ok(())
}

/// `zenarm up --only <nodes>` as a child process connected to `net`.
fn up(net: &LoopbackNet, nodes: &str) -> anyhow::Result<std::process::Child> {
    Ok(Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args([
            "up",
            "--only",
            nodes,
            "--listen",
            "tcp/127.0.0.1:0",
            "--connect",
            net.endpoint(),
        ])
        .stderr(std::process::Stdio::null())
        .spawn()?)
}

/// `zenarm up --only <node>` as a child process, a Zenoh client of `net`'s router (the
/// deployment shape: nodes in separate processes meet through a router).
fn up_client(
    net: &LoopbackNet,
    node: &str,
    dir: &std::path::Path,
) -> anyhow::Result<std::process::Child> {
    let config = dir.join(format!("{node}.json5"));
    std::fs::write(
        &config,
        format!(
            r#"{{ mode: "client", connect: {{ endpoints: ["{}"] }},
                 scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }}, delay: 0 }} }}"#,
            net.endpoint()
        ),
    )?;
    Ok(Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(["up", "--only", node, "--zenoh-config"])
        .arg(&config)
        .stderr(std::process::Stdio::null())
        .spawn()?)
}

#[test]
fn killing_the_controller_makes_the_sim_hold_and_a_restart_resumes() -> anyhow::Result<()> {
    // The sim and the reactive controller run as separate processes (realtime, 240 Hz);
    // the controller is killed (SIGKILL: no goodbye) and started again.
    use zenarm_messages::{NodeCondition, NodeStatus, SimEvent, SimEventKind};
    let net = LoopbackNet::new()?;
    let dir = std::env::temp_dir().join(format!("zenarm-kill-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut sim = up_client(&net, "sim", &dir)?;
    let mut controller = up_client(&net, "reactive", &dir)?;
    let result = (|| -> anyhow::Result<()> {
        let client = net.session()?;
        let events: Inbox<SimEvent> = Inbox::new(&client, &keys::events("panda")?)?;
        let status: Inbox<NodeStatus> = Inbox::new(&client, &keys::status("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&client, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&client, "panda", "reactive", Duration::from_secs(20))?;
        let first = status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        assert!(first.compute_us > 0.0);
        // The sim held at start too, before the controller's first target: only events
        // after the controller was seen working count.
        let working_at = first.tick;
        Command::new("kill")
            .args(["-KILL", &controller.id().to_string()])
            .status()?;
        controller.wait()?;
        let hold = events.next_matching(Duration::from_secs(10), |e| {
            matches!(e.kind, SimEventKind::WatchdogHold { .. }) && e.tick > working_at
        })?;
        let SimEventKind::WatchdogHold { source, silent_s } = &hold.kind else {
            unreachable!()
        };
        assert_eq!(source, "reactive");
        // Reported once the silence passes the configured 0.05 s, by at most a tick.
        assert!(
            *silent_s >= 0.05 && *silent_s <= 0.05 + 1.5 / 240.0,
            "held after {silent_s} s of silence"
        );
        controller = up_client(&net, "reactive", &dir)?;
        let held_at = hold.tick;
        events.next_matching(Duration::from_secs(20), |e| {
            matches!(&e.kind, SimEventKind::WatchdogResume { source } if source == "reactive")
                && e.tick > held_at
        })?;
        Ok(())
    })();
    for child in [&mut controller, &mut sim] {
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        let _ = child.wait();
    }
    let _ = std::fs::remove_dir_all(&dir);
    result
}

#[test]
fn up_runs_sim_and_reactive_together_behind_one_endpoint() -> anyhow::Result<()> {
    use zenarm_messages::{NodeCondition, NodeStatus};
    let net = LoopbackNet::new()?;
    let mut both = up(&net, "sim,reactive")?;
    let result = (|| -> anyhow::Result<()> {
        let client = net.session()?;
        let status: Inbox<NodeStatus> = Inbox::new(&client, &keys::status("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&client, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&client, "panda", "reactive", Duration::from_secs(20))?;
        status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        Ok(())
    })();
    Command::new("kill")
        .args(["-INT", &both.id().to_string()])
        .status()?;
    let code = both.wait()?;
    result?;
    assert!(code.success(), "zenarm up exited with {code:?}");
    Ok(())
}

/// The tick a `zenarm sim ...` command printed (`tick N`), after asserting it succeeded.
fn printed_tick(out: &Output) -> u64 {
    ok(out);
    let text = String::from_utf8_lossy(&out.stdout);
    text.trim()
        .strip_prefix("tick ")
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("not a tick: {text:?}"))
}

#[test]
fn a_sim_started_paused_is_stepped_resumed_and_reset_from_the_command_line() -> anyhow::Result<()> {
    // `zenarm up --start-paused` in its own process; every control request from other
    // `zenarm sim` processes, as an operator drives it.
    let net = LoopbackNet::new()?;
    let mut sim = KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_zenarm"))
            .args([
                "up",
                "--only",
                "sim",
                "--start-paused",
                "--listen",
                "tcp/127.0.0.1:0",
                "--connect",
                net.endpoint(),
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()?,
    );
    let result = (|| -> anyhow::Result<()> {
        zenarm_tests::wait_alive(net.hub(), "panda", "sim", Duration::from_secs(20))?;
        // Started paused: still at tick 0, however long it took to come up.
        assert_eq!(printed_tick(&zenarm(&net, &["sim", "pause"])), 0);
        assert_eq!(printed_tick(&zenarm(&net, &["sim", "step", "5"])), 5);
        assert_eq!(printed_tick(&zenarm(&net, &["sim", "pause"])), 5);
        // A step needs a paused sim; the sim's reason is the error.
        let resumed = printed_tick(&zenarm(&net, &["sim", "resume"]));
        assert!(resumed >= 5, "{resumed}");
        fails_with(
            &zenarm(&net, &["sim", "step"]),
            "needs the sim to be paused",
        );
        // Running: time goes on until paused.
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        let paused_at = loop {
            let tick = printed_tick(&zenarm(&net, &["sim", "pause"]));
            if tick > resumed {
                break tick;
            }
            ok(&zenarm(&net, &["sim", "resume"]));
            anyhow::ensure!(
                std::time::Instant::now() < deadline,
                "the resumed sim did not advance"
            );
        };
        assert_eq!(printed_tick(&zenarm(&net, &["sim", "pause"])), paused_at);
        // A reset with three joints of seven is refused, one to the start is done.
        fails_with(
            &zenarm(&net, &["sim", "reset", "--q", "0", "0", "0"]),
            "the sim refused",
        );
        assert_eq!(printed_tick(&zenarm(&net, &["sim", "reset"])), 0);
        assert_eq!(
            printed_tick(&zenarm(&net, &["sim", "source", "optimizer"])),
            0
        );
        // Requests that can never be valid are usage errors, not sent.
        for args in [
            &["sim", "step", "0"][..],
            &["sim", "source", "bad/name"],
            &["sim", "reset", "--q", "nan", "0", "0", "0", "0", "0", "0"],
            &["sim", "--timeout", "0", "pause"],
        ] {
            is_usage_error(&net, args);
        }
        Ok(())
    })();
    Command::new("kill")
        .args(["-INT", &sim.0.id().to_string()])
        .status()?;
    let status = sim.0.wait()?;
    result?;
    assert!(status.success(), "the sim process exited with {status:?}");
    // No sim any more: the command says so and fails.
    fails_with(
        &zenarm(&net, &["sim", "--timeout", "1", "pause"]),
        "no sim answered",
    );
    Ok(())
}

/// A child process killed when dropped, so that a failed assertion leaves none behind.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // Already waited for on the test's own path: both calls then do nothing.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
