//! Issue 16, item 7: `zenarm up` joined its node threads in order, so a node that
//! panicked or failed after the sim (the reactive or the optimizer node) went unnoticed
//! while the sim ran on. Expected: when any node ends while no shutdown was asked for,
//! every node is stopped and joined and `up` returns an error naming the node (the binary
//! then exits non-zero).
//!
//! The real sim, reactive and optimizer nodes run as `zenarm up` starts them (one hub on
//! `tcp/127.0.0.1:0`); a fourth node thread, added to the same supervisor, panics once
//! the others are up (no config makes a real node end early on its own, so the failure
//! is injected as a node of the test's).

use std::sync::mpsc::channel;
use std::time::Duration;

use zenarm_cli::up;
use zenarm_config::{Config, TimeMode};
use zenarm_runtime::{Shutdown, ZenohArgs};

/// How long the supervisor may take to notice a node's end and stop the others.
const STOP_WITHIN: Duration = Duration::from_secs(30);

fn loopback() -> ZenohArgs {
    ZenohArgs {
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..ZenohArgs::default()
    }
}

/// Runs `supervise` on a thread; its result, or None when it did not return in time.
fn supervised(running: up::Running, shutdown: &Shutdown) -> Option<anyhow::Result<()>> {
    let (tx, rx) = channel();
    let watch = shutdown.clone();
    std::thread::spawn(move || {
        let _ = tx.send(running.supervise(&watch));
    });
    let result = rx.recv_timeout(STOP_WITHIN).ok();
    // Whatever happened, let the nodes go (a hung supervisor must not keep them up).
    shutdown.trigger();
    result
}

#[test]
fn a_node_that_panics_stops_every_node_and_is_named() -> anyhow::Result<()> {
    let shutdown = Shutdown::new();
    let mut running = up::start(
        &Config::default(),
        &loopback(),
        &up::NODES,
        Some(TimeMode::Realtime),
        &shutdown,
    )?;
    // The other nodes are up and the sim ticks before the faulty one goes down.
    let client = zenarm_tests::client_of(running.hub_endpoint())?;
    for node in ["sim", "reactive", "optimizer"] {
        zenarm_runtime::wait_alive(
            &client,
            &zenarm_messages::keys::alive("panda", node)?,
            STOP_WITHIN,
        )?;
    }
    zenoh::Wait::wait(client.close()).map_err(|e| anyhow::anyhow!("{e}"))?;
    running.add(
        "faulty",
        std::thread::spawn(|| -> anyhow::Result<()> {
            std::thread::sleep(Duration::from_millis(100));
            panic!("injected failure");
        }),
    );
    let result = supervised(running, &shutdown)
        .ok_or_else(|| anyhow::anyhow!("up ran on after a node panicked"))?;
    let error = match result {
        Ok(()) => anyhow::bail!("up returned Ok after a node panicked"),
        Err(e) => format!("{e:#}"),
    };
    assert!(
        error.contains("faulty") && error.contains("panicked") && error.contains("injected"),
        "the error names the node and its panic: {error}"
    );
    Ok(())
}

#[test]
fn a_node_that_fails_is_named_with_its_error() -> anyhow::Result<()> {
    let shutdown = Shutdown::new();
    let mut running = up::start(
        &Config::default(),
        &loopback(),
        &["sim", "reactive"],
        Some(TimeMode::Realtime),
        &shutdown,
    )?;
    running.add(
        "optimizer-like",
        std::thread::spawn(|| -> anyhow::Result<()> {
            anyhow::bail!("the solver's worker is gone")
        }),
    );
    let result = supervised(running, &shutdown)
        .ok_or_else(|| anyhow::anyhow!("up ran on after a node failed"))?;
    let error = match result {
        Ok(()) => anyhow::bail!("up returned Ok after a node failed"),
        Err(e) => format!("{e:#}"),
    };
    assert!(
        error.contains("optimizer-like") && error.contains("worker is gone"),
        "the error names the node and its cause: {error}"
    );
    Ok(())
}

#[test]
fn a_requested_shutdown_stops_every_node_cleanly() -> anyhow::Result<()> {
    let shutdown = Shutdown::new();
    let running = up::start(
        &Config::default(),
        &loopback(),
        &up::NODES,
        Some(TimeMode::Lockstep),
        &shutdown,
    )?;
    let trigger = shutdown.clone();
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        trigger.trigger();
    });
    supervised(running, &shutdown)
        .ok_or_else(|| anyhow::anyhow!("up did not stop on the signal"))?
}
