//! Criterion bench of the sim in lockstep over real Zenoh on loopback: one iteration is
//! one tick's round trip (a controller session answers tick N with a joint target, then
//! waits for tick N+1's JointState), so 1/median is the lockstep throughput a scenario
//! run gets with one controller; and the sim free-running (lockstep with nothing to wait
//! for), stepping and publishing as fast as it can, seen by a subscriber.
//!
//! The round trip four ways: the sim and the controller each on a session of its own
//! through a loopback router, or both on one session; the sim blocking at once for the
//! answer, or spinning 200 us (`sim.spin_us`) before it blocks.
//!
//! Run: `cargo bench -p zenarm-sim --bench lockstep`

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{JointState, JointTarget, decode, encode, keys};
use zenarm_model::PANDA_READY;
use zenarm_runtime::{LoopbackNet, NodeSession, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;

/// The next JointState from `states` (after tick `after`, if given), within 10 s.
fn next_state(
    states: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    after: Option<u64>,
) -> JointState {
    loop {
        let sample = states
            .recv_timeout(Duration::from_secs(10))
            .expect("receive")
            .expect("a state within 10 s");
        let state: JointState = decode(&sample.payload().to_bytes()).expect("decode");
        if after.is_none_or(|t| state.tick > t) {
            return state;
        }
    }
}

/// One tick's round trip, the controller on `client`, the sim on `sim_session`.
fn round_trip(
    c: &mut Criterion,
    name: &str,
    config: &Config,
    sim_session: NodeSession,
    client: &zenoh::Session,
) {
    let node = SimNode::new(config).expect("node");
    let shutdown = Shutdown::new();
    let sim = node
        .spawn(sim_session, shutdown.clone())
        .expect("sim thread");
    let states = client
        .declare_subscriber(keys::state("panda").expect("key"))
        .wait()
        .expect("subscriber");
    let cmd = client
        .declare_publisher(keys::cmd("panda", "reactive").expect("key"))
        .express(true)
        .wait()
        .expect("publisher");
    let next_state = |after: Option<u64>| next_state(&states, after);
    let mut state = next_state(None);
    c.bench_function(name, |b| {
        b.iter(|| {
            let target = JointTarget {
                tick: state.tick,
                q: PANDA_READY.to_vec(),
                qd: None,
            };
            cmd.put(encode(&target)).wait().expect("put");
            state = next_state(Some(state.tick));
        })
    });
    shutdown.trigger();
    sim.join().expect("sim thread").expect("sim run");
}

fn bench(c: &mut Criterion) {
    let net = LoopbackNet::new().expect("net");
    let mut config = Config::default();
    config.sim.lockstep.obstacles.clear();
    config.sim.mode = TimeMode::Lockstep;
    // Each on a session of its own, through the router (a deployment's nodes in
    // processes of their own), the sim not spinning and spinning before it blocks.
    let client = net.session().expect("session");
    for (name, spin_us) in [
        ("lockstep_round_trip_over_zenoh", 0.0),
        ("lockstep_round_trip_over_zenoh_spin", 200.0),
    ] {
        config.sim.spin_us = spin_us;
        let session = NodeSession::Own(net.session().expect("session"));
        round_trip(c, name, &config, session, &client);
    }
    // Both on one session (`zenarm up`'s nodes, the scenario runner): delivered
    // in-process.
    for (name, spin_us) in [
        ("lockstep_round_trip_shared_session", 0.0),
        ("lockstep_round_trip_shared_session_spin", 200.0),
    ] {
        config.sim.spin_us = spin_us;
        round_trip(c, name, &config, NodeSession::shared(net.hub()), net.hub());
    }
    config.sim.spin_us = 200.0;

    // Free running: lockstep with no participant to wait for, so the sim steps and
    // publishes as fast as it can; one iteration is one tick seen by a subscriber.
    config.sim.lockstep.wait_for_active_source = false;
    let states = client
        .declare_subscriber(keys::state("panda").expect("key"))
        .wait()
        .expect("subscriber");
    let next_state = |after: Option<u64>| next_state(&states, after);
    let node = SimNode::new(&config).expect("node");
    let sim_session = net.session().expect("session");
    let shutdown = Shutdown::new();
    let sim = node
        .spawn(sim_session, shutdown.clone())
        .expect("sim thread");
    c.bench_function("free_running_tick_over_zenoh", |b| {
        b.iter_custom(|iterations| {
            let first = next_state(None).tick;
            let start = std::time::Instant::now();
            let mut last = first;
            while last < first + iterations {
                last = next_state(Some(last)).tick;
            }
            // Ticks lost by a busy subscriber still happened: time per tick stepped.
            start
                .elapsed()
                .mul_f64(iterations as f64 / (last - first) as f64)
        })
    });
    shutdown.trigger();
    sim.join().expect("sim thread").expect("sim run");
}

criterion_group!(benches, bench);
criterion_main!(benches);
