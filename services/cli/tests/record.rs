//! Recording, replay, live view and plots, through the paths a user takes: a scenario run
//! with `--record` read back with an MCAP reader; `zenarm replay` into a fresh
//! subscriber; `zenarm record` against a live sim; a WebSocket client of `zenarm view`;
//! `scenario run --plots` writing PNG files.
//!
//! (Over 600 lines: one user path per test over shared helpers for starting a sim and
//! reading an MCAP file back; split, each file would repeat those helpers.)

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenarm_cli::scenario::{self, RunOptions};
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;
use zenarm_messages::{JointState, SimEvent, SimEventKind, decode, keys};
use zenarm_recorder::foxglove::Decode;
use zenarm_recorder::foxglove::messages::{FrameTransforms, JointStates, SceneUpdate};
use zenarm_recorder::{RAW_ENCODING, topics};
use zenarm_runtime::LoopbackNet;
use zenarm_tests::ScratchDir;
use zenoh::Wait;

fn zenarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_zenarm"))
}

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(name)
}

/// One message of a recording: topic, schema name, message encoding, log time, bytes.
struct Recorded {
    topic: String,
    schema: Option<(String, String)>,
    encoding: String,
    metadata: BTreeMap<String, String>,
    log_time: u64,
    data: Vec<u8>,
}

fn read(path: &Path) -> anyhow::Result<Vec<Recorded>> {
    let bytes = std::fs::read(path)?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        out.push(Recorded {
            topic: m.channel.topic.clone(),
            schema: m
                .channel
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.encoding.clone())),
            encoding: m.channel.message_encoding.clone(),
            metadata: m.channel.metadata.clone(),
            log_time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    Ok(out)
}

/// A sample's key and payload.
type KeyedPayload = (String, Vec<u8>);

fn on<'a>(messages: &'a [Recorded], topic: &str) -> Vec<&'a Recorded> {
    messages.iter().filter(|m| m.topic == topic).collect()
}

#[test]
fn a_recorded_scenario_opens_with_foxglove_schemas_and_its_raw_channel_is_the_sim_stream()
-> anyhow::Result<()> {
    let config = Config::default();
    let scenario = Scenario::load(&scenario_path("front-circle-sweeping-sphere.toml"))?;
    let scratch = ScratchDir::new("record-test-sweep")?;
    let path = scratch.join("sweep.mcap");
    let options = RunOptions {
        record: Some(path.clone()),
        ..RunOptions::default()
    };
    let (_, run) = scenario::run_with(&config, &scenario, scenario::Strategy::Qp, &options)?;
    let messages = read(&path)?;
    let ticks = run.states.len();
    assert!(ticks > 2000, "a 12 s run has {ticks} states");

    // Foxglove's published schemas, protobuf-encoded, on the documented topics.
    let schema_of = |topic: &str| {
        messages
            .iter()
            .find(|m| m.topic == topic)
            .and_then(|m| m.schema.clone())
            .map(|(name, encoding)| (name, encoding, m_encoding(&messages, topic)))
    };
    fn m_encoding(messages: &[Recorded], topic: &str) -> String {
        messages
            .iter()
            .find(|m| m.topic == topic)
            .map(|m| m.encoding.clone())
            .unwrap_or_default()
    }
    for (topic, schema) in [
        (topics::TF, "foxglove.FrameTransforms"),
        (topics::JOINT_STATES, "foxglove.JointStates"),
        (topics::COLLISION, "foxglove.SceneUpdate"),
        (topics::OBSTACLES, "foxglove.SceneUpdate"),
        ("/targets/qp", "foxglove.JointStates"),
    ] {
        assert_eq!(
            schema_of(topic),
            Some((
                schema.to_owned(),
                "protobuf".to_owned(),
                "protobuf".to_owned()
            )),
            "{topic}"
        );
    }
    assert_eq!(
        schema_of(topics::DISTANCES),
        Some((
            "zenarm.Distances".into(),
            "jsonschema".into(),
            "json".into()
        ))
    );

    // The raw channel holds every state the sim published, byte for byte: the run's
    // ticks, any repeat of a tick the lockstep sim re-sent while waiting, and a tick the
    // sim published after the run's last before the recording ended. Its distinct
    // ticks are exactly the run's states, in order, then tick after tick.
    let state_key = keys::state("panda")?;
    let raw_states = on(&messages, &format!("/raw/{state_key}"));
    assert!(raw_states.iter().all(|m| m.encoding == RAW_ENCODING
        && m.metadata.get("zenoh_key") == Some(&state_key)
        && m.metadata.get("protocol_version")
            == Some(&zenarm_messages::PROTOCOL_VERSION.to_string())));
    let mut decoded: Vec<JointState> = raw_states
        .iter()
        .map(|m| decode(&m.data))
        .collect::<Result<_, _>>()?;
    decoded.dedup_by_key(|s| s.tick);
    assert!(decoded.len() >= ticks);
    assert_eq!(decoded[..ticks], run.states[..]);
    for pair in decoded.windows(2) {
        assert_eq!(pair[1].tick, pair[0].tick + 1);
    }
    // The recording ends with the run, before any node stops: none is reported gone
    // (the nodes stopped first with the sim still running, the sim reported the
    // controller gone at tick 2880 in one of three runs).
    let events_key = keys::events("panda")?;
    for m in on(&messages, &format!("/raw/{events_key}")) {
        let event: SimEvent = decode(&m.data)?;
        assert!(
            !matches!(event.kind, SimEventKind::ParticipantGone { .. }),
            "{event:?}"
        );
    }
    // One JointState per tick on the Foxglove channels.
    let joint_states = on(&messages, topics::JOINT_STATES);
    assert_eq!(joint_states.len(), decoded.len());
    assert_eq!(on(&messages, topics::TF).len(), decoded.len());
    assert!(on(&messages, topics::DISTANCES).len() >= ticks);
    // Logged on the sim's clock: one tick apart, 1/240 s.
    let dt_ns = (run.dt_s * 1e9).round() as u64;
    for pair in joint_states.windows(2) {
        assert!(pair[1].log_time.abs_diff(pair[0].log_time + dt_ns) <= 1);
    }

    // The Foxglove messages carry the same numbers.
    let first = JointStates::decode(joint_states[0].data.as_slice())?;
    assert_eq!(first.joints.len(), 7);
    assert_eq!(first.joints[0].name, "panda_joint1");
    let last = JointStates::decode(joint_states[ticks - 1].data.as_slice())?;
    let positions: Vec<f64> = last.joints.iter().filter_map(|j| j.position).collect();
    assert_eq!(positions, run.states[ticks - 1].q);
    // The last link frame's origin is where the run's flange was (the flange is the
    // last frame of the chain).
    let tf = FrameTransforms::decode(on(&messages, topics::TF)[ticks - 1].data.as_slice())?;
    let flange = tf
        .transforms
        .iter()
        .find(|t| t.child_frame_id == "panda_link8")
        .and_then(|t| t.translation)
        .ok_or_else(|| anyhow::anyhow!("no panda_link8 transform"))?;
    let p = run.states[ticks - 1].flange.position;
    assert!((flange.x - p[0]).abs() + (flange.y - p[1]).abs() + (flange.z - p[2]).abs() < 1e-9);

    // The obstacle is in the scene with its sphere, and moves.
    let obstacles = on(&messages, topics::OBSTACLES);
    assert!(
        obstacles.len() >= ticks - 1,
        "{} obstacle updates",
        obstacles.len()
    );
    let scene = SceneUpdate::decode(obstacles[obstacles.len() - 1].data.as_slice())?;
    assert_eq!(scene.entities.len(), 1);
    assert_eq!(scene.entities[0].spheres.len(), 1);
    let capsules = SceneUpdate::decode(on(&messages, topics::COLLISION)[0].data.as_slice())?;
    assert!(
        capsules
            .entities
            .iter()
            .all(|e| e.frame_locked && !e.cylinders.is_empty())
    );

    // A recording is never silently overwritten.
    let again = scenario::run_with(&config, &scenario, scenario::Strategy::Qp, &options);
    let error = again.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(error.contains("exists"), "{error}");

    // Replay through the binary into a fresh subscriber reproduces every stream (with
    // --with-commands: onto the recorded robot's own keys, replay holds back what acts on
    // the robot unless told).
    let net = LoopbackNet::new()?;
    let listener = net.session()?;
    let received: Arc<Mutex<Vec<KeyedPayload>>> = Arc::default();
    let sink = received.clone();
    let _subscriber = listener
        .declare_subscriber("zenarm/panda/**")
        .callback(move |s| {
            if let Ok(mut v) = sink.lock() {
                v.push((
                    s.key_expr().as_str().to_owned(),
                    s.payload().to_bytes().into_owned(),
                ));
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let output = zenarm()
        .args([
            "replay",
            "--fast",
            "--with-commands",
            "--zenoh-mode",
            "client",
            "--connect",
            net.endpoint(),
        ])
        .arg(&path)
        .stderr(Stdio::inherit())
        .output()?;
    assert!(output.status.success());
    let raw: Vec<&Recorded> = messages
        .iter()
        .filter(|m| m.encoding == RAW_ENCODING)
        .collect();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains(&format!("replayed {} messages", raw.len())),
        "{stdout}"
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    while received.lock().map(|v| v.len()).unwrap_or(0) < raw.len() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let got = received.lock().map(|v| v.clone()).unwrap_or_default();
    let per_key = |items: Vec<KeyedPayload>| {
        let mut map: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
        for (k, d) in items {
            map.entry(k).or_default().push(d);
        }
        map
    };
    let expected = per_key(
        raw.iter()
            .map(|m| (m.metadata["zenoh_key"].clone(), m.data.clone()))
            .collect(),
    );
    assert_eq!(per_key(got), expected);

    // With --robot, the same messages arrive on that robot's keys.
    let twin: Arc<Mutex<u64>> = Arc::default();
    let counter = twin.clone();
    let _twin_subscriber = listener
        .declare_subscriber("zenarm/twin/**")
        .callback(move |_| {
            if let Ok(mut n) = counter.lock() {
                *n += 1;
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let output = zenarm()
        .args([
            "--robot",
            "twin",
            "replay",
            "--fast",
            "--zenoh-mode",
            "client",
            "--connect",
        ])
        .arg(net.endpoint())
        .arg(&path)
        .stderr(Stdio::inherit())
        .output()?;
    assert!(output.status.success());
    let deadline = Instant::now() + Duration::from_secs(20);
    while twin.lock().map(|n| *n).unwrap_or(0) < raw.len() as u64 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(twin.lock().map(|n| *n).unwrap_or(0), raw.len() as u64);
    Ok(())
}

#[test]
fn replay_turns_a_recorded_delete_back_into_a_delete() -> anyhow::Result<()> {
    use zenarm_recorder::replay::{Pace, RawMessage, replay_when_matched};
    let net = LoopbackNet::new()?;
    let listener = net.session()?;
    let key = keys::obstacle("panda", "ball")?;
    let kinds: Arc<Mutex<Vec<zenoh::sample::SampleKind>>> = Arc::default();
    let sink = kinds.clone();
    let _subscriber = listener
        .declare_subscriber(key.clone())
        .callback(move |s| {
            if let Ok(mut v) = sink.lock() {
                v.push(s.kind());
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let message = RawMessage {
        key,
        log_time_ns: 0,
        payload: Vec::new(),
    };
    let publisher = net.session()?;
    replay_when_matched(
        &publisher,
        &[message],
        Pace::AsFastAsPossible,
        &zenarm_runtime::Shutdown::new(),
        Duration::from_secs(5),
    )?;
    let deadline = Instant::now() + Duration::from_secs(5);
    while kinds.lock().map(|v| v.is_empty()).unwrap_or(true) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(
        kinds.lock().map(|v| v.clone()).unwrap_or_default(),
        [zenoh::sample::SampleKind::Delete]
    );
    Ok(())
}

#[test]
fn replay_keeps_the_recorded_timing() -> anyhow::Result<()> {
    // Two messages 0.5 s apart, replayed at speed 2, arrive at least 0.25 s apart.
    use zenarm_recorder::replay::{Pace, RawMessage, replay_when_matched};
    let net = LoopbackNet::new()?;
    let listener = net.session()?;
    let key = keys::state("panda")?;
    let arrivals: Arc<Mutex<Vec<Instant>>> = Arc::default();
    let sink = arrivals.clone();
    let _subscriber = listener
        .declare_subscriber(key.clone())
        .callback(move |_| {
            if let Ok(mut v) = sink.lock() {
                v.push(Instant::now());
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let messages: Vec<RawMessage> = [0u64, 500_000_000]
        .iter()
        .map(|&t| RawMessage {
            key: key.clone(),
            log_time_ns: 1_000_000_000 + t,
            payload: vec![1, 0, 1, 0],
        })
        .collect();
    let publisher = net.session()?;
    let stats = replay_when_matched(
        &publisher,
        &messages,
        Pace::Speed(2.0),
        &zenarm_runtime::Shutdown::new(),
        Duration::from_secs(5),
    )?;
    assert_eq!(stats.published, 2);
    let deadline = Instant::now() + Duration::from_secs(5);
    while arrivals.lock().map(|v| v.len()).unwrap_or(0) < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    let got = arrivals.lock().map(|v| v.clone()).unwrap_or_default();
    assert_eq!(got.len(), 2);
    assert!(got[1].duration_since(got[0]) >= Duration::from_millis(240));
    Ok(())
}

fn realtime_sim(net: &LoopbackNet) -> anyhow::Result<zenarm_tests::RunningNode> {
    let mut config = Config::default();
    config.sim.mode = zenarm_config::TimeMode::Realtime;
    zenarm_tests::start_sim(net, &config)
}

#[test]
fn zenarm_record_writes_every_tick_of_a_live_sim() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let sim = realtime_sim(&net)?;
    let scratch = ScratchDir::new("record-test-live")?;
    let path = scratch.join("live.mcap");
    let output = zenarm()
        .args([
            "record",
            "--duration",
            "1.5",
            "--zenoh-mode",
            "client",
            "--connect",
            net.endpoint(),
            "--out",
        ])
        .arg(&path)
        .stderr(Stdio::inherit())
        .output()?;
    sim.stop()?;
    assert!(output.status.success());
    let messages = read(&path)?;
    let raw_states: Vec<JointState> = on(&messages, &format!("/raw/{}", keys::state("panda")?))
        .iter()
        .map(|m| decode(&m.data))
        .collect::<Result<_, _>>()?;
    assert!(
        raw_states.len() > 100,
        "{} states in 1.5 s",
        raw_states.len()
    );
    // Every tick once, in order; a tick Zenoh dropped on the way (its default for data
    // to a subscriber that falls behind) is a gap that the summary reports.
    let missed: u64 = raw_states
        .windows(2)
        .map(|pair| {
            assert!(pair[1].tick > pair[0].tick);
            pair[1].tick - pair[0].tick - 1
        })
        .sum();
    let span = raw_states[raw_states.len() - 1].tick - raw_states[0].tick + 1;
    assert!(missed * 20 < span, "{missed} of {span} ticks missed");
    assert_eq!(on(&messages, topics::JOINT_STATES).len(), raw_states.len());
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains(&format!("{} joint states", raw_states.len())),
        "{stdout}"
    );
    assert_eq!(
        stdout.contains(&format!("the states of {missed} ticks never arrived")),
        missed > 0,
        "{stdout}"
    );
    // Bad arguments are usage errors, not panics.
    let bad = zenarm()
        .args(["record", "--duration", "-1", "--out"])
        .arg(&path)
        .output()?;
    assert_eq!(bad.status.code(), Some(2));
    let exists = zenarm()
        .args([
            "record",
            "--duration",
            "0.1",
            "--zenoh-mode",
            "client",
            "--connect",
            net.endpoint(),
            "--out",
        ])
        .arg(&path)
        .output()?;
    assert!(!exists.status.success());
    assert!(String::from_utf8_lossy(&exists.stderr).contains("exists"));
    Ok(())
}

#[test]
fn a_websocket_client_of_zenarm_view_receives_transforms_and_joint_states() -> anyhow::Result<()> {
    use tungstenite::client::IntoClientRequest;
    let net = LoopbackNet::new()?;
    let sim = realtime_sim(&net)?;
    let mut view = zenarm()
        .args([
            "view",
            "--port",
            "0",
            "--zenoh-mode",
            "client",
            "--connect",
            net.endpoint(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let result = (|| -> anyhow::Result<()> {
        let stdout = view
            .stdout
            .take()
            .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line)?;
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("ws://"))
            .ok_or_else(|| anyhow::anyhow!("unexpected view output {line:?}"))?
            .to_owned();
        let mut request = url.as_str().into_client_request()?;
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
        let (mut socket, _) = tungstenite::connect(request)?;
        // Wait for the channels to be advertised, then subscribe to /tf and /joint_states.
        let mut wanted: BTreeMap<String, u64> = BTreeMap::new();
        let deadline = Instant::now() + Duration::from_secs(20);
        while wanted.len() < 2 {
            anyhow::ensure!(
                Instant::now() < deadline,
                "no advertisement of /tf and /joint_states"
            );
            if let tungstenite::Message::Text(text) = socket.read()? {
                let v: serde_json::Value = serde_json::from_str(&text)?;
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().into_iter().flatten() {
                        let topic = c["topic"].as_str().unwrap_or_default();
                        if topic == topics::TF || topic == topics::JOINT_STATES {
                            assert_eq!(c["encoding"], "protobuf");
                            wanted.insert(topic.to_owned(), c["id"].as_u64().unwrap_or_default());
                        }
                    }
                }
            }
        }
        let subscriptions: Vec<serde_json::Value> = wanted
            .values()
            .enumerate()
            .map(|(i, id)| serde_json::json!({"id": i, "channelId": id}))
            .collect();
        let topic_of: Vec<String> = wanted.keys().cloned().collect();
        socket.send(tungstenite::Message::Text(
            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions})
                .to_string()
                .into(),
        ))?;
        let mut got_tf = None;
        let mut got_joints = None;
        while got_tf.is_none() || got_joints.is_none() {
            anyhow::ensure!(
                Instant::now() < deadline,
                "no message data from zenarm view"
            );
            if let tungstenite::Message::Binary(data) = socket.read()? {
                // opcode 1 (message data), u32 subscription id, u64 log time, payload.
                if data.len() < 13 || data[0] != 1 {
                    continue;
                }
                let sub = u32::from_le_bytes([data[1], data[2], data[3], data[4]]) as usize;
                let payload = &data[13..];
                match topic_of.get(sub).map(String::as_str) {
                    Some(topics::TF) => got_tf = Some(FrameTransforms::decode(payload)?),
                    Some(topics::JOINT_STATES) => got_joints = Some(JointStates::decode(payload)?),
                    _ => {}
                }
            }
        }
        let tf = got_tf.unwrap_or_default();
        assert!(
            tf.transforms
                .iter()
                .any(|t| t.child_frame_id == "panda_link8")
        );
        assert!(tf.transforms.iter().all(|t| t.parent_frame_id == "world"));
        assert_eq!(got_joints.unwrap_or_default().joints.len(), 7);
        Ok(())
    })();
    let _ = view.kill();
    let _ = view.wait();
    sim.stop()?;
    result
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    if bytes.len() < 24 || bytes[..8] != SIGNATURE || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    Some((w, h))
}

#[test]
fn scenario_run_plots_writes_png_figures_of_the_documented_sizes() -> anyhow::Result<()> {
    let scratch = ScratchDir::new("record-test-plots")?;
    let dir = scratch.join("plots");
    let output = zenarm()
        .args(["scenario", "run", "--strategy", "sqp", "--plots"])
        .arg(&dir)
        .arg(scenario_path("front-circle-static-sphere.toml"))
        .stderr(Stdio::inherit())
        .output()?;
    assert!(output.status.success());
    for (name, size) in zenarm_cli::plots::SIZES {
        let bytes = std::fs::read(dir.join(name))?;
        assert_eq!(png_size(&bytes), Some(size), "{name}");
        // It decodes whole, and is not a blank canvas: lines and text in several colours.
        let image = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)?.to_rgb8();
        assert_eq!(image.dimensions(), size);
        let colours: std::collections::BTreeSet<[u8; 3]> = image.pixels().map(|p| p.0).collect();
        assert!(colours.len() > 20, "{name} has {} colours", colours.len());
    }
    Ok(())
}

/// A loopback endpoint where nothing listens (a port the OS chose, then let go).
fn endpoint_without_a_router() -> anyhow::Result<String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    let port = listener.local_addr()?.port();
    drop(listener);
    Ok(format!("tcp/127.0.0.1:{port}"))
}

#[test]
fn record_and_replay_report_a_bad_file_before_the_network_and_leave_no_empty_file()
-> anyhow::Result<()> {
    let scratch = ScratchDir::new("record-test-bad-files")?;
    let endpoint = endpoint_without_a_router()?;
    // Each command fails (exit 1) saying `text`.
    let fails_saying = |args: &[&str], text: &str| -> anyhow::Result<()> {
        let out = zenarm()
            .args(["--connect", &endpoint])
            .args(args)
            .output()?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(text), "{args:?}: {stderr}");
        Ok(())
    };
    let record_to = |path: &Path| {
        let path = path.to_str().unwrap_or_default().to_owned();
        move |text: &str| fails_saying(&["record", "--out", &path, "--duration", "1"], text)
    };
    // The file's own error, not the unreachable router's.
    let missing = scratch.path().join("missing.mcap");
    fails_saying(
        &["replay", missing.to_str().unwrap_or_default()],
        "cannot read",
    )?;
    record_to(&scratch.path().join("no-such-folder").join("run.mcap"))("cannot create")?;
    // A good path and no router: the router's error, and no empty recording left behind.
    let out = scratch.path().join("run.mcap");
    record_to(&out)("Zenoh")?;
    assert!(!out.exists(), "{} was left behind", out.display());
    Ok(())
}
