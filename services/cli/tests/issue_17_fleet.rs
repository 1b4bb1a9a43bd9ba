//! Issue 17, item 1: many robots in one process. `zenarm up --robots r1,r2` (here
//! `robot.fleet`, which the flag sets) runs a sim and a `qp` controller per robot, all on
//! the one in-process session; each robot is still its own node to the outside (its keys,
//! its liveliness), and a robot's fault stays with that robot: a rejected input is
//! reported on its events only, a pause holds its sim only, and a node of it that ends
//! stops its nodes and no other robot's. In realtime their sims tick on one stepping
//! thread.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenarm_cli::up;
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, ControlRequest, JointState, SimEvent, SimEventKind, decode, keys,
};
use zenarm_runtime::{Shutdown, ZenohArgs};
use zenoh::Wait;

const WITHIN: Duration = Duration::from_secs(30);

fn err(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

fn fleet_config(robots: &[&str]) -> Config {
    let mut config = Config::default();
    config.robot.fleet = robots.iter().map(|r| (*r).to_owned()).collect();
    // The front circle, as the shipped scenario defines it.
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios/front-circle-free.toml");
    config.reactive.task = Some(
        zenarm_config::scenario::Scenario::load(&file)
            .expect("the front circle's scenario")
            .task,
    );
    config
}

fn loopback() -> ZenohArgs {
    ZenohArgs {
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..ZenohArgs::default()
    }
}

/// Counts each robot's states and keeps its events, from an outside client.
struct Watch {
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    states: Vec<Arc<AtomicU64>>,
    moved: Vec<Arc<Mutex<Option<JointState>>>>,
    events: Vec<Arc<Mutex<Vec<SimEventKind>>>>,
}

fn watch(client: &zenoh::Session, robots: &[&str]) -> anyhow::Result<Watch> {
    let mut w = Watch {
        _subscribers: Vec::new(),
        states: Vec::new(),
        moved: Vec::new(),
        events: Vec::new(),
    };
    for robot in robots {
        let (count, last) = (Arc::new(AtomicU64::new(0)), Arc::new(Mutex::new(None)));
        let (c, l) = (count.clone(), last.clone());
        w._subscribers.push(
            client
                .declare_subscriber(keys::state(robot)?)
                .callback(move |s| {
                    if let Ok(state) = decode::<JointState>(&s.payload().to_bytes()) {
                        c.fetch_add(1, Ordering::Relaxed);
                        if let Ok(mut l) = l.lock() {
                            *l = Some(state);
                        }
                    }
                })
                .wait()
                .map_err(err)?,
        );
        let events = Arc::new(Mutex::new(Vec::new()));
        let e = events.clone();
        w._subscribers.push(
            client
                .declare_subscriber(keys::events(robot)?)
                .callback(move |s| {
                    if let (Ok(event), Ok(mut e)) =
                        (decode::<SimEvent>(&s.payload().to_bytes()), e.lock())
                    {
                        e.push(event.kind);
                    }
                })
                .wait()
                .map_err(err)?,
        );
        w.states.push(count);
        w.moved.push(last);
        w.events.push(events);
    }
    Ok(w)
}

/// How many threads of this process have the name `name` (Linux: `/proc/self/task`).
fn threads_named(name: &str) -> anyhow::Result<usize> {
    let mut n = 0;
    for task in std::fs::read_dir("/proc/self/task")? {
        let comm = std::fs::read_to_string(task?.path().join("comm")).unwrap_or_default();
        if comm.trim_end() == name {
            n += 1;
        }
    }
    Ok(n)
}

/// Waits until `robot`'s liveliness token on `alive/<node>` is gone.
fn wait_gone(client: &zenoh::Session, robot: &str, node: &str) -> anyhow::Result<()> {
    let key = keys::alive(robot, node)?;
    let deadline = Instant::now() + WITHIN;
    while Instant::now() < deadline {
        let replies = client.liveliness().get(&key).wait().map_err(err)?;
        if replies
            .recv_timeout(Duration::from_secs(1))
            .ok()
            .flatten()
            .is_none()
        {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    anyhow::bail!("{key} still alive after {WITHIN:?}")
}

#[test]
fn every_robot_is_its_own_node_and_a_fault_stays_with_its_robot() -> anyhow::Result<()> {
    let robots = ["r1", "r2", "r3"];
    let shutdown = Shutdown::new();
    let mut running = up::start(
        &fleet_config(&robots),
        &loopback(),
        &["sim", "reactive"],
        Some(TimeMode::Realtime),
        &shutdown,
    )?;
    let client = zenarm_tests::client_of(running.hub_endpoint())?;
    for robot in robots {
        for node in ["sim", "reactive"] {
            zenarm_runtime::wait_alive(&client, &keys::alive(robot, node)?, WITHIN)?;
        }
    }
    let w = watch(&client, &robots)?;

    // Each robot ticks under its own keys, and each arm follows its own controller (it
    // leaves the start pose for the circle).
    std::thread::sleep(Duration::from_secs(2));
    let start = zenarm_model::PANDA_READY;
    for (i, robot) in robots.iter().enumerate() {
        assert!(
            w.states[i].load(Ordering::Relaxed) > 200,
            "{robot} publishes its states"
        );
        let last = w.moved[i].lock().ok().and_then(|l| l.clone());
        let q = last.ok_or_else(|| anyhow::anyhow!("{robot}: no state"))?.q;
        let moved = q
            .iter()
            .zip(start.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(moved > 0.05, "{robot}'s arm follows its controller: {q:?}");
    }

    // A rejected input (a target for another arm: three joints) on r2's command key is
    // reported on r2's events, and on no other robot's.
    let garbage = zenarm_messages::encode(&zenarm_messages::JointTarget {
        tick: 0,
        q: vec![0.0; 3],
        qd: None,
    });
    client
        .put(keys::cmd("r2", "reactive")?, garbage)
        .wait()
        .map_err(err)?;
    std::thread::sleep(Duration::from_millis(500));
    let rejected = |i: usize| -> bool {
        w.events[i].lock().is_ok_and(|e| {
            e.iter()
                .any(|k| matches!(k, SimEventKind::CommandRejected { .. }))
        })
    };
    assert!(rejected(1), "r2 reports the rejected target");
    assert!(!rejected(0) && !rejected(2), "r1 and r3 saw nothing of it");

    // The three sims tick on one stepping thread (`sim.shared_thread`, the default)...
    assert_eq!(
        threads_named("sims")?,
        1,
        "one stepping thread for the robots' sims"
    );
    // ...and each pauses on its own: r3 paused holds still, r1 and r2 tick on; resumed,
    // it ticks again.
    let counts = || -> Vec<u64> { w.states.iter().map(|c| c.load(Ordering::Relaxed)).collect() };
    assert!(matches!(
        zenarm_tests::control(&client, "r3", &ControlRequest::Pause)?,
        ControlReply::Done { .. }
    ));
    std::thread::sleep(Duration::from_millis(100));
    let before = counts();
    std::thread::sleep(Duration::from_millis(500));
    let paused = counts();
    assert_eq!(paused[2], before[2], "r3 paused: no ticks");
    for i in [0, 1] {
        assert!(
            paused[i] - before[i] > 50,
            "{} ticks on while r3 is paused: {} states in 0.5 s",
            robots[i],
            paused[i] - before[i]
        );
    }
    assert!(matches!(
        zenarm_tests::control(&client, "r3", &ControlRequest::Resume)?,
        ControlReply::Done { .. }
    ));
    std::thread::sleep(Duration::from_millis(500));
    assert!(counts()[2] - paused[2] > 50, "r3 ticks again once resumed");

    // A node of r1's ends unasked: r1's sim and controller stop, r2 and r3 tick on.
    running.add_to(
        "r1",
        "faulty",
        std::thread::spawn(|| -> anyhow::Result<()> { panic!("injected failure") }),
    )?;
    let supervisor = {
        let watch = shutdown.clone();
        std::thread::spawn(move || running.supervise(&watch))
    };
    wait_gone(&client, "r1", "sim")?;
    wait_gone(&client, "r1", "reactive")?;
    let before: Vec<u64> = w.states.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    std::thread::sleep(Duration::from_secs(1));
    let after: Vec<u64> = w.states.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    assert_eq!(after[0], before[0], "r1 stopped ticking");
    for i in [1, 2] {
        assert!(
            after[i] - before[i] > 100,
            "{} ticks on: {} states in 1 s",
            robots[i],
            after[i] - before[i]
        );
    }
    for robot in ["r2", "r3"] {
        for node in ["sim", "reactive"] {
            zenarm_runtime::wait_alive(&client, &keys::alive(robot, node)?, WITHIN)?;
        }
    }
    assert!(!supervisor.is_finished(), "up runs on with two robots");

    // The requested shutdown stops the rest; the result names r1's node and its panic.
    shutdown.trigger();
    let result = supervisor
        .join()
        .map_err(|_| anyhow::anyhow!("the supervisor panicked"))?;
    let error = match result {
        Ok(()) => anyhow::bail!("up returned Ok after r1's node panicked"),
        Err(e) => format!("{e:#}"),
    };
    assert!(
        error.contains("r1") && error.contains("faulty") && error.contains("injected"),
        "the error names the robot, the node and its panic: {error}"
    );
    client.close().wait().map_err(err)?;
    Ok(())
}

#[test]
fn up_ends_when_every_robot_has_stopped() -> anyhow::Result<()> {
    let robots = ["a", "b"];
    let shutdown = Shutdown::new();
    let mut running = up::start(
        &fleet_config(&robots),
        &loopback(),
        &["sim"],
        Some(TimeMode::Lockstep),
        &shutdown,
    )?;
    for robot in robots {
        running.add_to(
            robot,
            "faulty",
            std::thread::spawn(|| -> anyhow::Result<()> { anyhow::bail!("gone") }),
        )?;
    }
    let (tx, rx) = std::sync::mpsc::channel();
    let watch = shutdown.clone();
    std::thread::spawn(move || {
        let _ = tx.send(running.supervise(&watch));
    });
    let result = rx.recv_timeout(WITHIN);
    shutdown.trigger();
    let result = result.map_err(|_| anyhow::anyhow!("up ran on with no robot left"))?;
    assert!(result.is_err(), "both robots failed: up fails");
    Ok(())
}

#[test]
fn robot_lists_are_checked() {
    assert_eq!(
        up::robots("r1, r2,r3").ok(),
        Some(vec!["r1".to_owned(), "r2".to_owned(), "r3".to_owned()])
    );
    for bad in ["", "r1,r1", "a/b", ","] {
        assert!(up::robots(bad).is_err(), "{bad:?} is refused");
    }
    let mut config = Config::default();
    config.robot.fleet = vec!["r1".into(), "r1".into()];
    assert!(config.validate().is_err(), "a fleet naming a robot twice");
    config.robot.fleet = vec!["x y".into()];
    assert!(
        config.validate().is_err(),
        "a fleet name that is no key segment"
    );
}
