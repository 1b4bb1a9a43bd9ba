//! The realtime sim under a flood of obstacle updates: 10 s at 240 Hz without, then 10 s
//! with a client publishing 10,000 `ObstacleUpdate`s a second (batches of 50 every 5 ms)
//! on one obstacle. Tick periods are measured at a subscriber from the arrival times of
//! consecutive JointStates (so they include the delivery jitter); missed deadlines are
//! the sim's own `Overrun` count. Prints one line per phase.
//!
//! ```text
//! cargo bench -p zenarm-sim --bench flood
//! ```

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    JointState, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, SimEvent, SimEventKind,
    decode, encode, keys,
};
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let config = Config::default();
    let shutdown = Shutdown::new();
    let sim = SimNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    let client = net.session()?;
    zenarm_runtime::wait_alive(
        &client,
        &keys::alive("panda", "sim")?,
        Duration::from_secs(10),
    )?;
    let (tx, rx) = channel::<Instant>();
    let _states = client
        .declare_subscriber(keys::state("panda")?)
        .callback(move |s| {
            if decode::<JointState>(&s.payload().to_bytes()).is_ok() {
                let _ = tx.send(Instant::now());
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let overruns = Arc::new(AtomicU64::new(0));
    let seen = overruns.clone();
    let _events = client
        .declare_subscriber(keys::events("panda")?)
        .callback(move |s| {
            if let Ok(SimEvent {
                kind: SimEventKind::Overrun { total, .. },
                ..
            }) = decode::<SimEvent>(&s.payload().to_bytes())
            {
                seen.fetch_max(total, Ordering::Relaxed);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let flooder_session = net.session()?;
    let publisher = flooder_session
        .declare_publisher(keys::obstacle("panda", "flood")?)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    publisher
        .put(encode(&ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Set {
                pose: Pose::at([0.8, 0.5, 0.5]),
                shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.05 })),
            },
        }))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let flooding = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let flood = {
        let (flooding, stop, sent) = (flooding.clone(), stop.clone(), sent.clone());
        std::thread::spawn(move || {
            let mut i = 0u64;
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if flooding.load(Ordering::Relaxed) {
                    for _ in 0..50 {
                        i += 1;
                        let y = 0.5 + 0.1 * ((i % 1000) as f64 / 1000.0);
                        let update = ObstacleUpdate {
                            apply_at_tick: None,
                            action: ObstacleAction::Set {
                                pose: Pose::at([0.8, y, 0.5]),
                                shape: None,
                            },
                        };
                        let _ = publisher.put(encode(&update)).wait();
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
                next += Duration::from_millis(5);
                std::thread::sleep(next.saturating_duration_since(Instant::now()));
            }
        })
    };
    for (name, flood_on) in [("no flood", false), ("10,000 updates/s", true)] {
        flooding.store(flood_on, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(500)); // settle
        while rx.try_recv().is_ok() {}
        let overruns_before = overruns.load(Ordering::Relaxed);
        let sent_before = sent.load(Ordering::Relaxed);
        let start = Instant::now();
        let mut arrivals = Vec::new();
        while start.elapsed() < Duration::from_secs(10) {
            if let Ok(t) = rx.recv_timeout(Duration::from_millis(100)) {
                arrivals.push(t);
            }
        }
        let elapsed = start.elapsed().as_secs_f64();
        let mut periods: Vec<f64> = arrivals
            .windows(2)
            .map(|w| (w[1] - w[0]).as_secs_f64() * 1e3)
            .collect();
        periods.sort_by(f64::total_cmp);
        let rate = sent.load(Ordering::Relaxed) - sent_before;
        println!(
            "{name}: {} ticks in {elapsed:.1} s ({:.1} Hz), tick period p50 {:.3} ms, p99 {:.3} ms, \
             max {:.3} ms; overruns (missed deadlines) {}; updates sent {:.0}/s",
            arrivals.len(),
            arrivals.len() as f64 / elapsed,
            percentile(&periods, 0.5),
            percentile(&periods, 0.99),
            percentile(&periods, 1.0),
            overruns.load(Ordering::Relaxed) - overruns_before,
            rate as f64 / elapsed,
        );
    }
    stop.store(true, Ordering::Relaxed);
    let _ = flood.join();
    shutdown.trigger();
    sim.join().map_err(|_| anyhow::anyhow!("sim panicked"))??;
    Ok(())
}
