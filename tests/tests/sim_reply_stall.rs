//! A realtime sim never waits for the network, replies included. Zenoh sends a reply
//! with its query's congestion control, `Block` for a plain `get`, whatever the sim
//! asks; so a reply the sim made on its stepping thread, with its link to the router
//! backed up, held the thread (every robot's of a fleet on `sim.shared_thread`) until
//! the link drained or Zenoh closed it.
//!
//! Here the sim's link to the router runs through a relay that stops reading from the
//! sim for 2.5 s: with sixteen obstacles in its distances, the kernel's buffers and the
//! sim's transmit queue fill within a fraction of a second (its states, distances and
//! statuses are `Drop`: they are dropped). From 1 s in, snapshot queries go the other
//! way, which still flows. Once the relay reads again, the sim's `Overrun` events say
//! how late its ticks ran: with the replies on the stepping thread, one ran 1.3-1.5 s
//! late (the rest of the pause) in 3 of 4 runs; in the fourth the link had not backed
//! up in time. With the replies on their own thread, none ran late by half a second in
//! 7 of 7.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use zenarm_config::Config;
use zenarm_messages::{
    ControlRequest, Distances, JointState, SimEvent, SimEventKind, encode, keys,
};
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_sim::SimNode;
use zenarm_tests::Inbox;
use zenoh::Wait;

/// Copies `from` to `to` until either closes; while `paused`, does not read.
fn copy(mut from: TcpStream, mut to: TcpStream, paused: Arc<AtomicBool>) {
    let mut buf = [0u8; 16 * 1024];
    loop {
        if paused.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        }
    }
    let _ = to.shutdown(std::net::Shutdown::Both);
}

#[test]
fn a_reply_into_a_backed_up_link_does_not_hold_the_realtime_tick() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let router = net
        .endpoint()
        .strip_prefix("tcp/")
        .ok_or_else(|| anyhow::anyhow!("endpoint {}", net.endpoint()))?
        .to_owned();
    let relay = TcpListener::bind("127.0.0.1:0")?;
    let relay_port = relay.local_addr()?.port();
    let paused = Arc::new(AtomicBool::new(false));
    let from_sim_paused = paused.clone();
    std::thread::spawn(move || {
        // One connection: the sim's.
        if let Ok((sim_side, _)) = relay.accept()
            && let Ok(router_side) = TcpStream::connect(&router)
        {
            let (a, b) = (sim_side.try_clone(), router_side.try_clone());
            if let (Ok(sim_back), Ok(router_back)) = (a, b) {
                std::thread::spawn(move || {
                    copy(router_back, sim_back, Arc::new(AtomicBool::new(false)))
                });
                copy(sim_side, router_side, from_sim_paused);
            }
        }
    });

    // The sim, realtime, a client of the router through the relay (a small send buffer,
    // so that its link backs up soon).
    let config = Config::default();
    let session = zenarm_runtime::open(zenarm_runtime::loopback_config(
        "client",
        &[],
        &[&format!("tcp/127.0.0.1:{relay_port}#so_sndbuf=8192")],
    )?)?;
    let shutdown = Shutdown::new();
    let sim = SimNode::new(&config)?.spawn(session, shutdown.clone())?;
    let events: Inbox<SimEvent> = Inbox::new(net.hub(), &keys::events("panda")?)?;
    // Someone must want the states and distances, or the sim's session sends none.
    let _states: Inbox<JointState> = Inbox::new(net.hub(), &keys::state("panda")?)?;
    let _distances: Inbox<Distances> = Inbox::new(net.hub(), &keys::distances("panda")?)?;
    zenarm_tests::wait_alive(net.hub(), "panda", "sim", Duration::from_secs(10))?;
    // Sixteen spheres far from the arm: about 16 kB more of distances a tick, so that
    // the paused link backs up in tens of milliseconds.
    for i in 0..16 {
        zenarm_tests::put(
            net.hub(),
            &keys::obstacle("panda", &format!("far-{i}"))?,
            zenarm_tests::sphere_update([-1.0, -1.0 + 0.12 * f64::from(i), 1.5], None, Some(0.05)),
        )?;
    }
    std::thread::sleep(Duration::from_millis(500));
    events.drain();
    paused.store(true, Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(1));
    // Plain gets (Block), one every 0.2 s from 1 s into the pause (one at least finds the
    // link backed up): their replies cannot leave the sim until the relay reads again.
    let mut queries = Vec::new();
    for _ in 0..5 {
        queries.push(
            net.hub()
                .get(keys::snapshot("panda")?)
                .payload(encode(&ControlRequest::Snapshot))
                .timeout(Duration::from_secs(1))
                .wait()
                .map_err(|e| anyhow::anyhow!("the snapshot query: {e}"))?,
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(500));
    paused.store(false, Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(2));

    let late: Vec<f64> = events
        .drain()
        .into_iter()
        .filter_map(|e| match e.kind {
            SimEventKind::Overrun { late_s, .. } => Some(late_s),
            _ => None,
        })
        .collect();
    shutdown.trigger();
    let _ = sim.join();
    assert!(
        late.iter().all(|&s| s < 0.5),
        "the sim's ticks ran late by {late:?} s while its link was backed up"
    );
    Ok(())
}
