//! The deployment shape on loopback, every piece its own process: `zenarm router`, the
//! sim and the reactive controller as Zenoh clients of it, and this test as another
//! client. Then the router is killed and restarted on the same port: every node
//! reconnects by itself and traffic resumes within 5 s, no node restarted.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use zenarm_messages::{JointState, NodeCondition, NodeStatus, keys};
use zenarm_tests::Inbox;

fn zenarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_zenarm"))
}

/// Starts `zenarm router --listen <listen>` and returns it with the endpoint it bound.
fn router(listen: &str) -> anyhow::Result<(Child, String)> {
    let mut child = zenarm()
        .args(["router", "--listen", listen])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    let endpoint = line
        .trim()
        .strip_prefix("listening on ")
        .ok_or_else(|| anyhow::anyhow!("unexpected router output {line:?}"))?
        .to_owned();
    Ok((child, endpoint))
}

fn node(nodes: &str, endpoint: &str) -> anyhow::Result<Child> {
    Ok(zenarm()
        .args([
            "up",
            "--only",
            nodes,
            "--zenoh-mode",
            "client",
            "--connect",
            endpoint,
        ])
        .stderr(Stdio::null())
        .spawn()?)
}

fn client(endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let mut config = zenarm_runtime::loopback_config("client", &[], &[endpoint])?;
    // Keep retrying the router forever, as the nodes do.
    config
        .insert_json5("connect/timeout_ms", "-1")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    zenarm_runtime::open(config)
}

fn kill(child: &mut Child, signal: &str) {
    let _ = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status();
    let _ = child.wait();
}

#[test]
fn nodes_behind_a_router_talk_and_survive_a_router_restart() -> anyhow::Result<()> {
    let (mut router_process, endpoint) = router("tcp/127.0.0.1:0")?;
    let mut sim = node("sim", &endpoint)?;
    let mut controller = node("reactive", &endpoint)?;
    let result = (|| -> anyhow::Result<()> {
        let session = client(&endpoint)?;
        let states: Inbox<JointState> = Inbox::new(&session, &keys::state("panda")?)?;
        let status: Inbox<NodeStatus> = Inbox::new(&session, &keys::status("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&session, "panda", "sim", Duration::from_secs(20))?;
        zenarm_tests::wait_alive(&session, "panda", "reactive", Duration::from_secs(20))?;
        // The controller gets the sim's states through the router and answers them.
        status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        states.next(Duration::from_secs(5))?;

        // Kill the router (no goodbye) and start a new one on the same port.
        kill(&mut router_process, "-KILL");
        let port_endpoint = endpoint.clone();
        let (new_router, again) = router(&port_endpoint)?;
        router_process = new_router;
        assert_eq!(again, endpoint);
        let restarted = Instant::now();
        let _ = states.drain();
        let _ = status.drain();
        // Traffic resumes within 5 s: a fresh state from the sim, and the controller
        // answering it, both seen through the new router.
        status.next_matching(Duration::from_secs(5), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        states.next(Duration::from_secs(5))?;
        let took = restarted.elapsed();
        assert!(
            took < Duration::from_secs(5),
            "traffic resumed after {took:?}"
        );
        eprintln!("traffic resumed {took:?} after the router restart");
        Ok(())
    })();
    kill(&mut controller, "-INT");
    kill(&mut sim, "-INT");
    kill(&mut router_process, "-INT");
    result
}

#[test]
fn the_shipped_zenoh_configs_load() -> anyhow::Result<()> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/zenoh");
    // What each file is for: its mode, where it listens and connects, scouting off.
    let none: &[&str] = &[];
    for (name, mode, listen, connect) in [
        (
            "peer-loopback.json5",
            "peer",
            &["tcp/127.0.0.1:7447"][..],
            none,
        ),
        ("client.json5", "client", none, &["tcp/127.0.0.1:7447"][..]),
        ("router.json5", "router", &["tcp/0.0.0.0:7447"][..], none),
    ] {
        let path = dir.join(name);
        let config = zenoh::Config::from_file(&path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let get = |key: &str| -> anyhow::Result<serde_json::Value> {
            let json = config
                .get_json(key)
                .map_err(|e| anyhow::anyhow!("{name}: {key}: {e}"))?;
            Ok(serde_json::from_str(&json)?)
        };
        assert_eq!(get("mode")?, mode, "{name}");
        assert_eq!(
            get("listen/endpoints")?,
            serde_json::json!(listen),
            "{name}"
        );
        assert_eq!(
            get("connect/endpoints")?,
            serde_json::json!(connect),
            "{name}"
        );
        assert_eq!(get("scouting/multicast/enabled")?, false, "{name}");
        assert_eq!(get("scouting/gossip/enabled")?, false, "{name}");
    }
    Ok(())
}

#[test]
fn killing_the_sim_makes_the_controller_report_the_loss_and_a_new_sim_is_picked_up()
-> anyhow::Result<()> {
    let (mut router_process, endpoint) = router("tcp/127.0.0.1:0")?;
    let mut sim = node("sim", &endpoint)?;
    let mut controller = node("reactive", &endpoint)?;
    let result = (|| -> anyhow::Result<()> {
        let session = client(&endpoint)?;
        let status: Inbox<NodeStatus> = Inbox::new(&session, &keys::status("panda", "reactive")?)?;
        let targets: Inbox<zenarm_messages::JointTarget> =
            Inbox::new(&session, &keys::cmd("panda", "reactive")?)?;
        zenarm_tests::wait_alive(&session, "panda", "reactive", Duration::from_secs(20))?;
        status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        kill(&mut sim, "-KILL");
        let killed = Instant::now();
        let idle = status.next_matching(Duration::from_secs(5), |s| {
            matches!(&s.condition, NodeCondition::Idle { detail } if detail.contains("sim is gone"))
        })?;
        eprintln!(
            "loss reported {:?} after the kill: {idle:?}",
            killed.elapsed()
        );
        // It stops commanding: no target for a while after the report.
        let _ = targets.drain();
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            targets.drain().is_empty(),
            "the controller kept commanding without a sim"
        );
        // A new sim appears: the controller takes it up from its tick 0.
        sim = node("sim", &endpoint)?;
        let resumed = status.next_matching(Duration::from_secs(20), |s| {
            s.condition == NodeCondition::Nominal
        })?;
        assert!(
            resumed.tick < 240 * 10,
            "answers the new sim's ticks: {resumed:?}"
        );
        Ok(())
    })();
    kill(&mut controller, "-INT");
    kill(&mut sim, "-INT");
    kill(&mut router_process, "-INT");
    result
}
