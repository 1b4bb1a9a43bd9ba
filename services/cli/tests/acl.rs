//! Access control over the router (`config/zenoh/acl-router.json5`), every piece its own
//! process: the sim and the reactive controller log in with their credentials; a client
//! logged in as an obstacle client, and a session without credentials, each try to
//! publish joint targets for many ticks. The sim never applies one (its state and events
//! show it), while the authorised controller keeps working, and the obstacle client can
//! still do what it is allowed to (add an obstacle).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use zenarm_messages::{
    Distances, JointState, JointTarget, NodeCondition, NodeStatus, ObstacleAction, ObstacleUpdate,
    Pose, Primitive, Shape, SimEvent, SimEventKind, encode, keys,
};
use zenarm_tests::Inbox;
use zenoh::Wait;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn zenarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_zenarm"));
    c.current_dir(root()); // the router's dictionary path is relative to the repository
    c
}

fn kill(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
}

fn session_as(file: &str, endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_file(root().join("config/zenoh").join(file))
        .map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
    config
        .insert_json5("connect/endpoints", &format!("[{endpoint:?}]"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    zenarm_runtime::open(config)
}

#[test]
fn only_the_controllers_can_command_the_arm() -> anyhow::Result<()> {
    let mut router = zenarm()
        .args(["router", "--zenoh-config", "config/zenoh/acl-router.json5"])
        .args(["--listen", "tcp/127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let mut line = String::new();
    BufReader::new(
        router
            .stdout
            .take()
            .ok_or_else(|| anyhow::anyhow!("stdout"))?,
    )
    .read_line(&mut line)?;
    // The router listens on 0.0.0.0 too (from the file) and on the port given here;
    // take the loopback locator.
    let endpoint = line
        .trim()
        .strip_prefix("listening on ")
        .ok_or_else(|| anyhow::anyhow!("router said {line:?}"))?
        .to_owned();
    let node = |name: &str| -> anyhow::Result<Child> {
        Ok(zenarm()
            .args(["up", "--only", name, "--zenoh-config"])
            .arg(format!("config/zenoh/acl-client-{name}.json5"))
            .args(["--connect", &endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?)
    };
    let mut sim = node("sim")?;
    let mut controller = node("reactive")?;
    let result = (|| -> anyhow::Result<()> {
        let observer = session_as("acl-client-obstacles.json5", &endpoint)?;
        let states: Inbox<JointState> = Inbox::new(&observer, &keys::state("panda")?)?;
        let events: Inbox<SimEvent> = Inbox::new(&observer, &keys::events("panda")?)?;
        let status: Inbox<NodeStatus> = Inbox::new(&observer, &keys::status("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&observer, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&observer, "panda", "reactive", Duration::from_secs(20))?;
        status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        // Let the arm settle on the controller's hold, then note where it is.
        std::thread::sleep(Duration::from_millis(500));
        let _ = states.drain();
        let _ = status.drain();
        let (_, before) = states.next(Duration::from_secs(5))?;

        // Two intruders on cmd/reactive: the obstacle client, and a session without
        // credentials (which the router may refuse outright).
        let anonymous = zenarm_runtime::open(zenarm_runtime::loopback_config(
            "client",
            &[],
            &[&endpoint],
        )?)
        .ok();
        // (This router refuses it at the handshake; if it ever got in, it is tried too.)
        let bogus = |tick: u64| {
            encode(&JointTarget {
                tick,
                q: vec![2.5, 1.0, 2.0, -0.5, 2.0, 3.0, 2.0],
                qd: None,
            })
        };
        let key = keys::cmd("panda", "reactive")?;
        let _ = events.drain();
        let start = Instant::now();
        let mut tick = before.tick;
        let mut sent = 0;
        while start.elapsed() < Duration::from_secs(1) {
            tick += 1;
            observer
                .put(key.clone(), bogus(tick))
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if let Some(a) = &anonymous {
                let _ = a.put(key.clone(), bogus(tick)).wait();
            }
            sent += 1;
            std::thread::sleep(Duration::from_millis(4));
        }
        assert!(sent > 100, "sent {sent} bogus targets");
        std::thread::sleep(Duration::from_millis(200));
        // The arm never moved towards the bogus targets...
        let during = states.drain();
        assert!(
            during.len() > 150,
            "the sim kept ticking: {} states",
            during.len()
        );
        for s in &during {
            for (a, b) in s.q.iter().zip(&before.q) {
                assert!(
                    (a - b).abs() < 0.01,
                    "the arm moved: {:?} -> {:?}",
                    before.q,
                    s.q
                );
            }
        }
        // ...no bogus target reached the sim's gate (no clamp or rejection)...
        for e in events.drain() {
            assert!(
                !matches!(
                    e.kind,
                    SimEventKind::CommandClamped { .. } | SimEventKind::CommandRejected { .. }
                ),
                "{e:?}"
            );
        }
        // ...and the authorised controller kept answering.
        status.next_matching(Duration::from_secs(5), |s| {
            s.condition == NodeCondition::Nominal && s.tick > before.tick
        })?;

        // What the obstacle client may do, it can: add an obstacle.
        let distances: Inbox<Distances> = Inbox::new(&observer, &keys::distances("panda")?)?;
        observer
            .put(
                keys::obstacle("panda", "ball")?,
                encode(&ObstacleUpdate {
                    apply_at_tick: None,
                    action: ObstacleAction::Set {
                        pose: Pose::at([0.6, 0.3, 0.4]),
                        shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.05 })),
                    },
                }),
            )
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        distances.next_matching(Duration::from_secs(5), |d| {
            d.obstacles.iter().any(|o| o.obstacle_id == "ball")
        })?;
        Ok(())
    })();
    kill(&mut controller);
    kill(&mut sim);
    kill(&mut router);
    result
}
