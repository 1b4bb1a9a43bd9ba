//! The sim node over real Zenoh sessions on loopback: obstacles moved by a client show in
//! the next tick's distances; garbage on every key the sim listens to produces events and
//! no crash; the watchdog holds and resumes; lockstep runs are bit-for-bit repeatable.

use std::time::Duration;

use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, ControlRequest, Distances, JointState, JointTarget, RejectReason, SimEvent,
    SimEventKind, encode, keys,
};
use zenarm_model::PANDA_READY;
use zenarm_runtime::LoopbackNet;
use zenarm_tests::{Inbox, control, control_bytes, put, sphere_update, start_sim};
use zenoh::Wait;

const ROBOT: &str = "panda";
const WAIT: Duration = Duration::from_secs(10);

fn lockstep_config(obstacles: &[&str]) -> Config {
    let mut config = Config::default();
    config.sim.mode = TimeMode::Lockstep;
    config.sim.lockstep.obstacles = obstacles.iter().map(|s| s.to_string()).collect();
    config.sim.lockstep.timeout_s = 5.0;
    config
}

fn target(tick: u64, q: &[f64]) -> Vec<u8> {
    encode(&JointTarget {
        tick,
        q: q.to_vec(),
        qd: None,
    })
}

fn min_distance(d: &Distances, id: &str) -> Option<f64> {
    let o = d.obstacles.iter().find(|o| o.obstacle_id == id)?;
    o.closest_capsule().map(|c| c.distance_m)
}

/// A lockstep driver: answers every tick with the ready pose and moves `ball` along x by
/// `step_m` a tick; returns the distance stream.
#[test]
fn a_moved_sphere_shows_in_the_distances_of_the_very_next_tick() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let states: Inbox<JointState> = Inbox::new(&client, &keys::state(ROBOT)?)?;
    let distances: Inbox<Distances> = Inbox::new(&client, &keys::distances(ROBOT)?)?;
    let sim = start_sim(&net, &lockstep_config(&["ball"]))?;
    let ball_key = keys::obstacle(ROBOT, "ball")?;
    let cmd_key = keys::cmd(ROBOT, "reactive")?;
    let mut last_x = None;
    let mut seen = 0;
    let mut tick = states.next(WAIT)?.1.tick;
    while seen < 40 {
        // Answer tick N: the ball's pose for N+1 (added at the first answer), then the target.
        let x = 0.9 - 0.01 * seen as f64;
        let radius = if seen == 0 { Some(0.05) } else { None };
        put(
            &client,
            &ball_key,
            sphere_update([x, 0.0, 0.5], Some(tick + 1), radius),
        )?;
        put(&client, &cmd_key, target(tick, &PANDA_READY))?;
        let next = states.next_matching(WAIT, |s| s.tick == tick + 1)?;
        let d = distances.next_matching(WAIT, |d| d.tick == next.tick)?;
        let now = min_distance(&d, "ball").expect("the ball is in tick N+1's distances");
        if let Some(previous) = last_x {
            assert!(
                now < previous,
                "tick {}: the ball moved 1 cm closer, distance {previous} -> {now}",
                d.tick
            );
        }
        last_x = Some(now);
        tick = next.tick;
        seen += 1;
    }
    sim.stop()?;
    Ok(())
}

#[test]
fn garbage_on_every_key_gives_events_and_no_crash() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let events: Inbox<SimEvent> = Inbox::new(&client, &keys::events(ROBOT)?)?;
    let states: Inbox<JointState> = Inbox::new(&client, &keys::state(ROBOT)?)?;
    let sim = start_sim(&net, &Config::default())?;
    states.next(WAIT)?;
    let cmd_key = keys::cmd(ROBOT, "reactive")?;
    let obstacle_key = keys::obstacle(ROBOT, "thing")?;
    let garbage: Vec<Vec<u8>> = vec![
        vec![],
        vec![0xff; 3],
        vec![2, 0, 4, 0, 0xde, 0xad],
        (0..500u32).map(|i| (i * 7 + 3) as u8).collect(),
    ];
    // Well-formed but invalid values; the non-finite one first, so that it is the one
    // reported by name (the sim reports one rejection per key per second of sim time and
    // counts the others in an InputSuppressed event).
    let mut nan = PANDA_READY.to_vec();
    nan[1] = f64::NAN;
    put(&client, &cmd_key, target(0, &nan))?;
    for bytes in &garbage {
        put(&client, &cmd_key, bytes.clone())?;
        put(&client, &obstacle_key, bytes.clone())?;
    }
    put(&client, &cmd_key, target(0, &[0.0; 3]))?;
    put(
        &client,
        &obstacle_key,
        sphere_update([0.5, 0.0, 0.5], None, Some(-1.0)),
    )?;
    put(
        &client,
        &obstacle_key,
        sphere_update([f64::NAN, 0.0, 0.5], None, Some(0.1)),
    )?;
    put(
        &client,
        &obstacle_key,
        sphere_update([0.5, 0.0, 0.5], None, None),
    )?; // new id without a shape
    put(
        &client,
        "zenarm/panda/obstacles/bad%id",
        sphere_update([0.5, 0.0, 0.5], None, Some(0.1)),
    )?;
    // Garbage control requests are refused, not fatal.
    let reply = control_bytes(&client, ROBOT, vec![9u8, 9, 9])?;
    assert!(matches!(reply, ControlReply::Refused { .. }), "{reply:?}");

    // Every rejection is accounted for: reported, or counted in an InputSuppressed. (In
    // realtime a newer update of an obstacle replaces one still queued, so of the updates
    // on `thing` only those handled before the next arrived are judged at all.)
    let cmd_total = garbage.len() + 2;
    let thing_total = garbage.len() + 3;
    let mut seen: std::collections::BTreeMap<String, usize> = Default::default();
    let mut reasons = Vec::new();
    let deadline = std::time::Instant::now() + WAIT;
    let done = |seen: &std::collections::BTreeMap<String, usize>| {
        seen.get("cmd/reactive") == Some(&cmd_total)
            && seen
                .get("obstacles/thing")
                .is_some_and(|n| (1..=thing_total).contains(n))
            && seen.get("obstacles/bad%id") == Some(&1)
    };
    while !done(&seen) && std::time::Instant::now() < deadline {
        let Ok((_, event)) = events.next(Duration::from_millis(500)) else {
            continue;
        };
        match event.kind {
            SimEventKind::CommandRejected { reason, source } => {
                *seen.entry(format!("cmd/{source}")).or_default() += 1;
                reasons.push(reason);
            }
            SimEventKind::ObstacleRejected { obstacle_id, .. } => {
                *seen.entry(format!("obstacles/{obstacle_id}")).or_default() += 1;
            }
            SimEventKind::InputSuppressed { key, suppressed } => {
                *seen.entry(key).or_default() += suppressed as usize;
            }
            _ => {}
        }
    }
    assert!(
        done(&seen),
        "every bad input is reported or counted: {seen:?}"
    );
    assert_eq!(reasons, [RejectReason::NonFinite], "one event for the key");
    // The sim is alive, still ticking, with no obstacle added by any of it.
    let before = states.drain().last().map(|s| s.tick).unwrap_or(0);
    let after = states.next_matching(WAIT, |s| s.tick > before + 10)?;
    assert!(
        after
            .q
            .iter()
            .zip(PANDA_READY)
            .all(|(a, b)| (a - b).abs() < 1e-3),
        "the arm still holds"
    );
    match control(&client, ROBOT, &ControlRequest::Snapshot)? {
        ControlReply::Snapshot(world) => {
            assert!(world.obstacles.is_empty(), "{:?}", world.obstacles)
        }
        other => panic!("{other:?}"),
    }
    sim.stop()?;
    Ok(())
}

#[test]
fn the_watchdog_holds_a_silent_source_and_the_next_target_resumes() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let events: Inbox<SimEvent> = Inbox::new(&client, &keys::events(ROBOT)?)?;
    let states: Inbox<JointState> = Inbox::new(&client, &keys::state(ROBOT)?)?;
    // The sim's tick, for targets that answer it (a target far from it is stale).
    let ticks: Inbox<JointState> = Inbox::new(&client, &keys::state(ROBOT)?)?;
    let mut tick = 0;
    let mut now = move || {
        tick = ticks.drain().last().map_or(tick, |s| s.tick);
        tick
    };
    let sim = start_sim(&net, &Config::default())?;
    states.next(WAIT)?;
    let cmd_key = keys::cmd(ROBOT, "reactive")?;
    // Command a moving target for 0.3 s, then fall silent.
    let mut moving = PANDA_READY;
    for i in 0..72 {
        moving[0] = 0.004 * i as f64;
        put(&client, &cmd_key, target(now(), &moving))?;
        std::thread::sleep(Duration::from_secs_f64(1.0 / 240.0));
    }
    let hold = events.next_matching(WAIT, |e| {
        matches!(e.kind, SimEventKind::WatchdogHold { .. })
    })?;
    let SimEventKind::WatchdogHold { silent_s, source } = hold.kind else {
        unreachable!()
    };
    assert_eq!(source, "reactive");
    assert!(
        silent_s > 0.05 && silent_s < 0.1,
        "held after {silent_s} s of silence"
    );
    // While held, the arm returns to where it was when the hold began (it was moving at
    // ~1 rad/s on joint 1, so it overshoots first) and settles there.
    // The hold is decided before stepping tick `hold.tick`: it holds the previous tick's q.
    let at_hold = states.next_matching(WAIT, |s| s.tick + 1 == hold.tick)?.q;
    let held = states.next_matching(WAIT, |s| s.tick > hold.tick + 120)?.q;
    let later = states.next_matching(WAIT, |s| s.tick > hold.tick + 360)?.q;
    for (k, (a, b)) in at_hold.iter().zip(&later).enumerate() {
        assert!(
            (a - b).abs() < 1e-3,
            "joint {}: held at {b}, hold began at {a}",
            k + 1
        );
    }
    assert!(
        (later[0] - at_hold[0]).abs() <= (held[0] - at_hold[0]).abs(),
        "settling, not drifting"
    );
    // The next valid target resumes control.
    let mut back = PANDA_READY;
    back[0] = -0.2;
    put(&client, &cmd_key, target(now(), &back))?;
    events.next_matching(WAIT, |e| {
        matches!(e.kind, SimEventKind::WatchdogResume { .. })
    })?;
    for _ in 0..240 {
        put(&client, &cmd_key, target(now(), &back))?;
        std::thread::sleep(Duration::from_secs_f64(1.0 / 240.0));
    }
    states.drain();
    let s = states.next(WAIT)?.1;
    assert!(
        (s.q[0] + 0.2).abs() < 0.01,
        "joint 1 follows the new target: {}",
        s.q[0]
    );
    sim.stop()?;
    Ok(())
}

/// One lockstep run: a scripted controller and obstacle driver, 150 ticks; returns the
/// encoded JointState and Distances of every tick (each tick once).
fn lockstep_run() -> anyhow::Result<Vec<Vec<u8>>> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let states = client
        .declare_subscriber(keys::state(ROBOT)?)
        .with(zenoh::handlers::FifoChannel::new(100_000))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let distances: Inbox<Distances> = Inbox::new(&client, &keys::distances(ROBOT)?)?;
    let sim = start_sim(&net, &lockstep_config(&["ball"]))?;
    let (ball, cmd) = (
        keys::obstacle(ROBOT, "ball")?,
        keys::cmd(ROBOT, "reactive")?,
    );
    let mut stream = Vec::new();
    let mut expected = 0u64;
    while expected <= 150 {
        let sample = states
            .recv_timeout(WAIT)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .ok_or_else(|| anyhow::anyhow!("no state"))?;
        let bytes = sample.payload().to_bytes().into_owned();
        let state: JointState = zenarm_messages::decode(&bytes)?;
        if state.tick != expected {
            continue; // a republished tick
        }
        let d = distances.next_matching(WAIT, |d| d.tick == state.tick)?;
        stream.push(bytes);
        stream.push(encode(&d));
        let t = state.tick as f64 / 240.0;
        put(
            &client,
            &ball,
            sphere_update(
                [0.6 - 0.3 * t, 0.1 * t.sin(), 0.45],
                Some(state.tick + 1),
                (state.tick == 0).then_some(0.08),
            ),
        )?;
        let mut q = PANDA_READY;
        q[0] = 0.6 * t;
        q[3] += 0.3 * (3.0 * t).sin();
        put(&client, &cmd, target(state.tick, &q))?;
        expected += 1;
    }
    sim.stop()?;
    Ok(stream)
}

#[test]
fn lockstep_runs_of_the_same_inputs_are_bit_identical() -> anyhow::Result<()> {
    let first = lockstep_run()?;
    let second = lockstep_run()?;
    assert_eq!(first.len(), 302);
    assert!(
        first == second,
        "two lockstep runs published different bytes"
    );
    Ok(())
}

#[test]
fn a_sim_started_paused_has_the_world_set_up_before_its_first_tick() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let distances: Inbox<Distances> = Inbox::new(&client, &keys::distances(ROBOT)?)?;
    let mut config = Config::default();
    config.sim.start_paused = true;
    let sim = start_sim(&net, &config)?;
    put(
        &client,
        &keys::obstacle(ROBOT, "ball")?,
        sphere_update([0.6, 0.0, 0.5], None, Some(0.05)),
    )?;
    // The update without a tick is applied while paused: tick 0's world has the ball.
    let snapshot = || match control(&client, ROBOT, &ControlRequest::Snapshot)? {
        ControlReply::Snapshot(world) => Ok(world),
        other => anyhow::bail!("{other:?}"),
    };
    let deadline = std::time::Instant::now() + WAIT;
    let mut world = snapshot()?;
    while !world.obstacles.iter().any(|o| o.id == "ball") {
        anyhow::ensure!(std::time::Instant::now() < deadline, "no ball: {world:?}");
        std::thread::sleep(Duration::from_millis(5));
        world = snapshot()?;
    }
    assert!(world.paused && world.tick == 0, "{world:?}");
    std::thread::sleep(Duration::from_millis(100));
    let world = snapshot()?;
    assert!(
        world.paused && world.tick == 0,
        "paused from the start: no ticks"
    );
    assert_eq!(
        control(&client, ROBOT, &ControlRequest::Resume)?,
        ControlReply::Done { tick: 0 }
    );
    let first = distances.next_matching(WAIT, |d| d.tick >= 1)?;
    assert!(
        min_distance(&first, "ball").is_some(),
        "the first tick stepped has the ball: {first:?}"
    );
    sim.stop()?;
    Ok(())
}

#[test]
fn control_requests_pause_step_reset_and_switch_sources() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let events: Inbox<SimEvent> = Inbox::new(&client, &keys::events(ROBOT)?)?;
    let sim = start_sim(&net, &Config::default())?;
    let paused_at = match control(&client, ROBOT, &ControlRequest::Pause)? {
        ControlReply::Done { tick } => tick,
        other => panic!("{other:?}"),
    };
    std::thread::sleep(Duration::from_millis(100));
    let ControlReply::Snapshot(world) = control(&client, ROBOT, &ControlRequest::Snapshot)? else {
        panic!()
    };
    assert!(
        world.paused && world.tick == paused_at,
        "paused means no ticks"
    );
    assert_eq!(world.link_names.len(), 9);
    assert_eq!(world.capsules.len(), 10);
    assert_eq!(
        control(&client, ROBOT, &ControlRequest::Step { ticks: 5 })?,
        ControlReply::Done {
            tick: paused_at + 5
        }
    );
    let ControlReply::Done { tick } = control(
        &client,
        ROBOT,
        &ControlRequest::Reset {
            q: Some(vec![0.0; 7]),
        },
    )?
    else {
        panic!()
    };
    assert_eq!(tick, 0);
    let ControlReply::Snapshot(world) = control(&client, ROBOT, &ControlRequest::Snapshot)? else {
        panic!()
    };
    // The all-zero start is outside joints 4 and 6: reset clamps it into the limits.
    assert_eq!((world.q[3], world.q[5]), (-0.0698, 0.0));
    assert!(matches!(
        control(
            &client,
            ROBOT,
            &ControlRequest::Reset {
                q: Some(vec![0.0; 2])
            }
        )?,
        ControlReply::Refused { .. }
    ));
    control(
        &client,
        ROBOT,
        &ControlRequest::SelectSource {
            source: "optimizer".into(),
        },
    )?;
    events.next_matching(
        WAIT,
        |e| matches!(&e.kind, SimEventKind::SourceSwitched { to, .. } if to == "optimizer"),
    )?;
    assert!(matches!(
        control(
            &client,
            ROBOT,
            &ControlRequest::SelectSource {
                source: "no/slash".into()
            }
        )?,
        ControlReply::Refused { .. }
    ));
    control(&client, ROBOT, &ControlRequest::Resume)?;
    sim.stop()?;
    Ok(())
}

/// Issue 16, item 6: when the active source's liveliness token goes, a lockstep sim holds
/// time at once (no timeout per tick, no misses) and says so; it resumes when the source
/// is back and answers.
#[test]
fn lockstep_holds_at_once_while_the_active_source_is_gone() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let client = net.session()?;
    let controller = net.session()?;
    let events: Inbox<SimEvent> = Inbox::new(&client, &keys::events(ROBOT)?)?;
    let states: Inbox<JointState> = Inbox::new(&controller, &keys::state(ROBOT)?)?;
    let mut config = lockstep_config(&[]);
    // Short, so that without the hold the sim would step (with misses) within the wait.
    config.sim.lockstep.timeout_s = 0.1;
    let alive_key = keys::alive(ROBOT, "reactive")?;
    let token = controller
        .liveliness()
        .declare_token(&alive_key)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let sim = start_sim(&net, &config)?;
    let cmd = keys::cmd(ROBOT, "reactive")?;
    let answer = |until: u64| -> anyhow::Result<u64> {
        loop {
            let (_, s) = states.next(WAIT)?;
            put(&controller, &cmd, target(s.tick, &PANDA_READY))?;
            if s.tick >= until {
                return Ok(s.tick);
            }
        }
    };
    answer(20)?;
    // The controller goes: its token with it, without answering.
    drop(token);
    events.next_matching(WAIT, |e| {
        e.kind
            == SimEventKind::ParticipantGone {
                participant: "reactive".into(),
            }
    })?;
    let held = states.next(WAIT)?.1.tick;
    // Ten timeouts' worth of waiting: the tick stays (the state is only republished).
    std::thread::sleep(Duration::from_secs(1));
    let republished = states.drain();
    assert!(
        republished.iter().all(|s| s.tick == held),
        "time held at {held}: {:?}",
        republished.iter().map(|s| s.tick).collect::<Vec<_>>()
    );
    assert!(!republished.is_empty(), "the current tick is republished");
    let misses = events
        .drain()
        .into_iter()
        .filter(|e| matches!(e.kind, SimEventKind::LockstepMiss { .. }))
        .count();
    assert_eq!(misses, 0, "no miss while the source is gone");
    // Back: reported, and the run goes on from the held tick.
    let _token = controller
        .liveliness()
        .declare_token(&alive_key)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    events.next_matching(WAIT, |e| {
        e.kind
            == SimEventKind::ParticipantBack {
                participant: "reactive".into(),
            }
    })?;
    let reached = answer(held + 10)?;
    assert!(reached >= held + 10);
    sim.stop()?;
    Ok(())
}

#[test]
fn sims_on_one_stepping_thread_tick_and_end_each_on_its_own() -> anyhow::Result<()> {
    use zenarm_messages::JointState;
    use zenarm_runtime::{NodeSession, Shutdown};
    use zenarm_sim::SimNode;

    let node = |robot: &str, config: &Config| -> anyhow::Result<SimNode> {
        let mut config = config.clone();
        config.robot.name = robot.to_owned();
        Ok(SimNode::new(&config)?)
    };
    let net = LoopbackNet::new()?;

    // Only realtime sims of one schedule share a thread: nothing starts otherwise, and
    // the error names the robot that differs.
    let mut slow = Config::default();
    slow.sim.rate_hz = 100.0;
    for (odd, why) in [
        (node("b", &lockstep_config(&[]))?, "realtime"),
        (node("b", &slow)?, "rate_hz"),
    ] {
        let members = vec![
            (
                node("a", &Config::default())?,
                NodeSession::Own(net.session()?),
                Shutdown::new(),
            ),
            (odd, NodeSession::Own(net.session()?), Shutdown::new()),
        ];
        let error = match SimNode::spawn_shared(members) {
            Ok(_) => anyhow::bail!("sims of two schedules shared a thread"),
            Err(e) => format!("{:#}", anyhow::Error::from(e)),
        };
        assert!(error.contains("robot b") && error.contains(why), "{error}");
    }

    // Two realtime sims on one thread, each on its own session: both tick at the rate;
    // the first's shutdown ends it alone (its handle returns Ok, its token goes) and the
    // second ticks on until its own.
    let client = net.session()?;
    let a_states: Inbox<JointState> = Inbox::new(&client, &keys::state("a")?)?;
    let b_states: Inbox<JointState> = Inbox::new(&client, &keys::state("b")?)?;
    let (stop_a, stop_b) = (Shutdown::new(), Shutdown::new());
    let mut handles = SimNode::spawn_shared(vec![
        (
            node("a", &Config::default())?,
            NodeSession::Own(net.session()?),
            stop_a.clone(),
        ),
        (
            node("b", &Config::default())?,
            NodeSession::Own(net.session()?),
            stop_b.clone(),
        ),
    ])?;
    for robot in ["a", "b"] {
        zenarm_tests::wait_alive(&client, robot, "sim", WAIT)?;
    }
    std::thread::sleep(Duration::from_millis(1000));
    let (_, _) = (a_states.drain(), b_states.drain());
    let (_, a) = a_states.next(WAIT)?;
    let (_, b) = b_states.next(WAIT)?;
    assert!(
        a.tick > 120 && b.tick > 120,
        "both tick: {} and {} after 1 s",
        a.tick,
        b.tick
    );
    stop_a.trigger();
    let a_end = handles.remove(0);
    a_end
        .join()
        .map_err(|_| anyhow::anyhow!("a's handle panicked"))??;
    let gone = client
        .liveliness()
        .get(keys::alive("a", "sim")?)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .recv_timeout(Duration::from_secs(2))
        .ok()
        .flatten()
        .is_none();
    assert!(gone, "a's token went with it");
    let _ = b_states.drain();
    let (_, before) = b_states.next(WAIT)?;
    std::thread::sleep(Duration::from_millis(500));
    let _ = b_states.drain();
    let (_, after) = b_states.next(WAIT)?;
    assert!(
        after.tick - before.tick > 60,
        "b ticks on alone: {} ticks in 0.5 s",
        after.tick - before.tick
    );
    assert!(!handles[0].is_finished(), "b runs until its own shutdown");
    stop_b.trigger();
    handles
        .remove(0)
        .join()
        .map_err(|_| anyhow::anyhow!("b's handle panicked"))??;
    Ok(())
}
