//! The realtime sim under floods, each phase 10 s at 240 Hz, the sim on a loopback
//! router and every client on its own session:
//! 1. no flood;
//! 2. garbage (bytes that do not decode) on `cmd/reactive`, the active source's key, as
//!    fast as one publisher thread can put them;
//! 3. valid `ObstacleUpdate`s on 500 obstacle ids in turn, as fast as one publisher
//!    thread can put them (the world holds the 500 spheres, out of the arm's reach);
//! 4. the garbage flood again, with a real controller answering every state on the same
//!    key for 2 s and then stopping: how long the sim took to hold the arm (the
//!    watchdog's `silent_s`, in sim time);
//! 5. to 7. phases 2 to 4 with the flooder in a process of its own (the bench re-runs
//!    itself as a client of the loopback router), as a deployment's client would be.
//!
//! Tick periods are measured at a subscriber from the arrival times of consecutive
//! JointStates (so they include the delivery jitter); missed deadlines are the sim's own
//! `Overrun` count; the sim's dropped input is its `InputDropped` totals. Prints one
//! line per phase.
//!
//! ```text
//! cargo bench -p zenarm-sim --bench flood
//! ZENARM_FLOOD_PRIORITY=20 ZENARM_FLOOD_SHARED=1 cargo bench -p zenarm-sim --bench flood
//! ```
//!
//! `ZENARM_FLOOD_PRIORITY=N` runs the sim's stepping thread under SCHED_FIFO `N`
//! (`sim.realtime_priority`); `ZENARM_FLOOD_SHARED=1` puts the sim and the timing
//! subscriber on the router's own session (a subscriber in the sim's process).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::channel;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    JointState, JointTarget, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, SimEvent,
    SimEventKind, decode, encode, keys,
};
use zenarm_model::PANDA_READY;
use zenarm_runtime::{LoopbackNet, NodeSession, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;

const PHASE: Duration = Duration::from_secs(10);
const IDS: usize = 500;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn err(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

#[derive(Clone, Copy, PartialEq)]
enum Flood {
    None,
    Garbage,
    Obstacles,
}

/// The flooder's publishers on `session`: garbage on `cmd/reactive`, and one per flooded
/// obstacle id.
fn flood_publishers(
    session: &zenoh::Session,
) -> anyhow::Result<(
    zenoh::pubsub::Publisher<'static>,
    Vec<zenoh::pubsub::Publisher<'static>>,
)> {
    let garbage = session
        .declare_publisher(keys::cmd("panda", "reactive")?)
        .wait()
        .map_err(err)?;
    let obstacles = (0..IDS)
        .map(|i| {
            session
                .declare_publisher(keys::obstacle("panda", &format!("f{i}"))?)
                .wait()
                .map_err(err)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((garbage, obstacles))
}

/// The `i`-th update of the obstacle flood: which id, and a sphere on a plane 2 m behind
/// the base, out of the arm's reach, jiggled so that updates differ.
fn flood_update(i: usize) -> (usize, ObstacleUpdate) {
    let k = i % IDS;
    let y = -2.5 + 5.0 * (k as f64 / IDS as f64);
    let jiggle = 0.01 * ((i / IDS) % 10) as f64;
    let update = ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at([-2.0, y, 0.5 + jiggle]),
            shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.02 })),
        },
    };
    (k, update)
}

/// The flooder in a process of its own (the bench re-runs itself with
/// `ZENARM_FLOOD_CHILD` set): a client session connected to the loopback router, putting
/// as fast as one thread can for `ZENARM_FLOOD_SECONDS`; prints how many it put.
fn flood_child(kind: &str) -> anyhow::Result<()> {
    let endpoint = std::env::var("ZENARM_FLOOD_ENDPOINT")?;
    let seconds: f64 = std::env::var("ZENARM_FLOOD_SECONDS")?.parse()?;
    let session = zenarm_runtime::open(zenarm_runtime::loopback_config(
        "client",
        &[],
        &[&endpoint],
    )?)?;
    let (garbage_pub, obstacle_pubs) = flood_publishers(&session)?;
    let garbage = vec![0xde_u8, 0xad, 0xbe, 0xef, 1, 2, 3, 4];
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut sent = 0u64;
    let mut i = 0usize;
    while Instant::now() < end {
        if kind == "garbage" {
            let _ = garbage_pub.put(garbage.clone()).wait();
        } else {
            i += 1;
            let (k, update) = flood_update(i);
            let _ = obstacle_pubs[k].put(encode(&update)).wait();
        }
        sent += 1;
    }
    println!("sent {sent}");
    let _ = session.close().wait();
    Ok(())
}

fn main() -> anyhow::Result<()> {
    if let Ok(kind) = std::env::var("ZENARM_FLOOD_CHILD") {
        return flood_child(&kind);
    }
    let net = LoopbackNet::new()?;
    let mut config = Config::default();
    // ZENARM_FLOOD_PRIORITY=N: the stepping thread under SCHED_FIFO N
    // (`sim.realtime_priority`).
    if let Ok(p) = std::env::var("ZENARM_FLOOD_PRIORITY") {
        config.sim.realtime_priority = p.parse()?;
    }
    // ZENARM_FLOOD_SHARED=1: the sim and the timing subscriber on the router's own
    // session (a subscriber in the sim's process, as `zenarm up` runs its nodes), the
    // flooder and the controller still clients of it.
    let shared = std::env::var("ZENARM_FLOOD_SHARED").is_ok();
    let shutdown = Shutdown::new();
    let sim_session = if shared {
        NodeSession::shared(net.hub())
    } else {
        NodeSession::Own(net.session()?)
    };
    let sim = SimNode::new(&config)?.spawn(sim_session, shutdown.clone())?;
    let client = if shared {
        net.hub().clone()
    } else {
        net.session()?
    };
    zenarm_runtime::wait_alive(
        &client,
        &keys::alive("panda", "sim")?,
        Duration::from_secs(10),
    )?;
    let (tx, rx) = channel::<Instant>();
    let last_tick = Arc::new(AtomicU64::new(0));
    let tick_seen = last_tick.clone();
    let _states = client
        .declare_subscriber(keys::state("panda")?)
        .callback(move |s| {
            if let Ok(state) = decode::<JointState>(&s.payload().to_bytes()) {
                tick_seen.store(state.tick, Ordering::Relaxed);
                let _ = tx.send(Instant::now());
            }
        })
        .wait()
        .map_err(err)?;
    let overruns = Arc::new(AtomicU64::new(0));
    let dropped = Arc::new(Mutex::new(Vec::<(String, u64)>::new()));
    let holds = Arc::new(Mutex::new(Vec::<f64>::new()));
    let (o, d, h) = (overruns.clone(), dropped.clone(), holds.clone());
    let _events = client
        .declare_subscriber(keys::events("panda")?)
        .callback(move |s| match decode::<SimEvent>(&s.payload().to_bytes()) {
            Ok(SimEvent {
                kind: SimEventKind::Overrun { total, .. },
                ..
            }) => {
                o.fetch_max(total, Ordering::Relaxed);
            }
            Ok(SimEvent {
                kind: SimEventKind::InputDropped { queue, total },
                ..
            }) => {
                if let Ok(mut d) = d.lock() {
                    d.push((queue, total));
                }
            }
            Ok(SimEvent {
                kind: SimEventKind::WatchdogHold { silent_s, .. },
                ..
            }) => {
                if let Ok(mut h) = h.lock() {
                    h.push(silent_s);
                }
            }
            _ => {}
        })
        .wait()
        .map_err(err)?;

    // The flooder: one session, one thread, as fast as it can put.
    let flooder = net.session()?;
    let (garbage_pub, obstacle_pubs) = flood_publishers(&flooder)?;
    let mode = Arc::new(Mutex::new(Flood::None));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let flood = {
        let (mode, stop, sent) = (mode.clone(), stop.clone(), sent.clone());
        std::thread::spawn(move || {
            let garbage = vec![0xde_u8, 0xad, 0xbe, 0xef, 1, 2, 3, 4];
            let mut i = 0usize;
            while !stop.load(Ordering::Relaxed) {
                let now = mode.lock().map(|m| *m).unwrap_or(Flood::None);
                match now {
                    Flood::None => std::thread::sleep(Duration::from_millis(5)),
                    Flood::Garbage => {
                        let _ = garbage_pub.put(garbage.clone()).wait();
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                    Flood::Obstacles => {
                        i += 1;
                        let (k, update) = flood_update(i);
                        let _ = obstacle_pubs[k].put(encode(&update)).wait();
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        })
    };

    // A real controller: answers every state it sees while `controlling`.
    let controller = net.session()?;
    let controlling = Arc::new(AtomicBool::new(false));
    let cmd = controller
        .declare_publisher(keys::cmd("panda", "reactive")?)
        .wait()
        .map_err(err)?;
    let answering = controlling.clone();
    let _controller_states = controller
        .declare_subscriber(keys::state("panda")?)
        .callback(move |s| {
            if !answering.load(Ordering::Relaxed) {
                return;
            }
            if let Ok(state) = decode::<JointState>(&s.payload().to_bytes()) {
                let _ = cmd
                    .put(encode(&JointTarget {
                        tick: state.tick,
                        q: PANDA_READY.to_vec(),
                        qd: None,
                    }))
                    .wait();
            }
        })
        .wait()
        .map_err(err)?;

    // In-process floods (the flooder thread shares the process, and Zenoh's runtime,
    // with the sim: the harshest case) and floods from a process of their own (a client
    // as a deployment has one).
    let phases = [
        ("no flood", Flood::None, false, None),
        ("garbage on cmd/reactive", Flood::Garbage, false, None),
        (
            "valid updates on 500 obstacle ids",
            Flood::Obstacles,
            false,
            None,
        ),
        (
            "garbage on cmd/reactive, controller stops after 2 s",
            Flood::Garbage,
            true,
            None,
        ),
        (
            "another process: garbage on cmd/reactive",
            Flood::None,
            false,
            Some("garbage"),
        ),
        (
            "another process: valid updates on 500 obstacle ids",
            Flood::None,
            false,
            Some("obstacles"),
        ),
        (
            "another process: garbage, controller stops after 2 s",
            Flood::None,
            true,
            Some("garbage"),
        ),
    ];
    for (name, flood_mode, with_controller, child_kind) in phases {
        if let Ok(mut m) = mode.lock() {
            *m = flood_mode;
        }
        let child = match child_kind {
            Some(kind) => Some(
                std::process::Command::new(std::env::current_exe()?)
                    .env("ZENARM_FLOOD_CHILD", kind)
                    .env("ZENARM_FLOOD_ENDPOINT", net.endpoint())
                    .env(
                        "ZENARM_FLOOD_SECONDS",
                        (PHASE.as_secs_f64() + 0.6).to_string(),
                    )
                    .stdout(std::process::Stdio::piped())
                    .stderr(std::process::Stdio::null())
                    .spawn()?,
            ),
            None => None,
        };
        controlling.store(with_controller, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(500)); // settle
        while rx.try_recv().is_ok() {}
        let overruns_before = overruns.load(Ordering::Relaxed);
        let sent_before = sent.load(Ordering::Relaxed);
        let holds_before = holds.lock().map(|h| h.len()).unwrap_or(0);
        let tick_before = last_tick.load(Ordering::Relaxed);
        let start = Instant::now();
        let mut arrivals = Vec::new();
        let mut stopped = false;
        while start.elapsed() < PHASE {
            if with_controller && !stopped && start.elapsed() > Duration::from_secs(2) {
                controlling.store(false, Ordering::Relaxed);
                stopped = true;
            }
            if let Ok(t) = rx.recv_timeout(Duration::from_millis(100)) {
                arrivals.push(t);
            }
        }
        let elapsed = start.elapsed().as_secs_f64();
        let ticks = last_tick.load(Ordering::Relaxed) - tick_before;
        let mut periods: Vec<f64> = arrivals
            .windows(2)
            .map(|w| (w[1] - w[0]).as_secs_f64() * 1e3)
            .collect();
        periods.sort_by(f64::total_cmp);
        let mut rate = sent.load(Ordering::Relaxed) - sent_before;
        if let Some(child) = child {
            let out = child.wait_with_output()?;
            let text = String::from_utf8_lossy(&out.stdout);
            rate = text
                .trim()
                .strip_prefix("sent ")
                .and_then(|n| n.parse::<u64>().ok())
                .map_or(0, |n| {
                    (n as f64 * elapsed / (PHASE.as_secs_f64() + 0.6)) as u64
                });
        }
        let hold = holds
            .lock()
            .ok()
            .and_then(|h| h.get(holds_before..).map(|h| h.to_vec()))
            .unwrap_or_default();
        let dropped_now = dropped.lock().map(|d| d.clone()).unwrap_or_default();
        println!(
            "{name}: {} states received in {elapsed:.1} s ({:.1} /s; the sim stepped {ticks} ticks, \
             {:.1} /s), tick period p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; overruns {}; \
             flood sent {:.0}/s; watchdog holds (silent_s) {hold:?}; input dropped so far {dropped_now:?}",
            arrivals.len(),
            arrivals.len() as f64 / elapsed,
            ticks as f64 / elapsed,
            percentile(&periods, 0.5),
            percentile(&periods, 0.99),
            percentile(&periods, 1.0),
            overruns.load(Ordering::Relaxed) - overruns_before,
            rate as f64 / elapsed,
        );
    }
    if let Ok(mut m) = mode.lock() {
        *m = Flood::None;
    }
    stop.store(true, Ordering::Relaxed);
    let _ = flood.join();
    shutdown.trigger();
    sim.join().map_err(|_| anyhow::anyhow!("sim panicked"))??;
    Ok(())
}
