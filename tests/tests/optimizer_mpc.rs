//! The optimizer node's MPC mode over real Zenoh sessions: with `optimizer.mpc_task`
//! set, the node tracks the front circle by receding-horizon MPC and the sim, following
//! `cmd/optimizer` in lockstep, carries the arm round it; a sphere on the circle, added
//! by a client, is kept at the safety distance.

use std::time::Duration;

use zenarm_config::Config;
use zenarm_config::scenario::Scenario;
use zenarm_messages::{Distances, JointState, NodeCondition, NodeStatus, keys};
use zenarm_optimizer::OptimizerNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_tests::{Inbox, start_sim, wait_alive};

#[test]
fn the_mpc_node_tracks_its_task_and_keeps_clear_of_a_sphere() -> anyhow::Result<()> {
    // The front circle's task and start pose.
    let scenario =
        Scenario::load(&zenarm_tests::repo_root().join("config/scenarios/front-circle-free.toml"))?;
    let task = scenario.task.clone();
    let mut config = Config::default();
    config.sim.default_source = "optimizer".into();
    config.sim.mode = zenarm_config::TimeMode::Lockstep;
    config.sim.lockstep.wait_for_active_source = true;
    config.sim.start = scenario.start.clone();
    config.optimizer.mpc_task = Some(task.clone());
    config.validate()?;
    let net = LoopbackNet::new()?;
    let watcher = net.session()?;
    let states: Inbox<JointState> = Inbox::new(&watcher, &keys::state("panda")?)?;
    let distances: Inbox<Distances> = Inbox::new(&watcher, &keys::distances("panda")?)?;
    let status: Inbox<NodeStatus> = Inbox::new(&watcher, &keys::status("panda", "optimizer")?)?;
    let sim = start_sim(&net, &config)?;
    // The sphere sits on the circle at phase 0, reached after pi seconds.
    let ball = zenarm_tests::sphere_update([0.6, 0.0, 0.5], None, Some(0.05));
    zenarm_tests::put(&watcher, &keys::obstacle("panda", "ball")?, ball)?;
    let shutdown = Shutdown::new();
    let optimizer = OptimizerNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    let result = (|| -> anyhow::Result<()> {
        wait_alive(&watcher, "panda", "optimizer", Duration::from_secs(10))?;
        // 5 s of simulated time: past the sphere.
        let last_tick = 5 * 240;
        let mut seen: Vec<JointState> = Vec::new();
        while seen.last().is_none_or(|s| s.tick < last_tick) {
            let (_, s) = states.next(Duration::from_secs(20))?;
            if seen.last().is_none_or(|l| s.tick > l.tick) {
                seen.push(s);
            }
        }
        // Every tick's distances, up to the last tick's (they follow their states).
        let mut all_distances: Vec<Distances> = Vec::new();
        while all_distances.last().is_none_or(|d| d.tick < last_tick) {
            all_distances.push(distances.next(Duration::from_secs(20))?.1);
        }
        let min_distance = all_distances
            .iter()
            .filter(|d| d.tick <= last_tick)
            .filter_map(Distances::min_distance)
            .fold(f64::INFINITY, f64::min);
        assert!(
            min_distance >= 0.045,
            "the arm came {min_distance:.4} m from the sphere"
        );
        // On the circle before and after the sphere; round it in between (the sphere
        // sits on the circle, so tracking it would mean touching it).
        let tracking_error = |from: f64, to: f64| {
            seen.iter()
                .filter(|s| (from..=to).contains(&s.sim_time_s))
                .map(|s| {
                    let p = task.target(s.sim_time_s);
                    let f = s.flange.position;
                    ((f[0] - p[0]).powi(2) + (f[1] - p[1]).powi(2) + (f[2] - p[2]).powi(2)).sqrt()
                })
                .fold(0.0, f64::max)
        };
        let before = tracking_error(0.5, 1.75);
        let around = tracking_error(2.0, 4.0);
        // Back on the circle a second after passing the sphere (the MPC's jerk and
        // acceleration weights trade a quicker return for smoothness: in the lockstep
        // scenario with this sphere the error falls from 25 mm at 4.0 s to 2 mm at 4.25 s).
        let after = tracking_error(4.25, 5.0);
        // (4.9 mm with 4 solver substeps every tick, 5.2 mm since free motion takes one:
        // the sim's integrator, issue 17; BENCHMARKS.md, "The sim's tick".)
        assert!(
            before < 0.006,
            "tracking error up to {before:.4} m before the sphere"
        );
        assert!(
            after < 0.005,
            "tracking error up to {after:.4} m after the sphere"
        );
        assert!(
            around > 0.05,
            "the flange stayed within {around:.4} m of the circle"
        );
        // Every answered tick has a status; re-plans report their iterations. Once the
        // first plan exists no re-plan fails and the node never holds; a one-iteration
        // re-plan may end a little inside the safety distance, which is reported.
        let statuses = status.drain();
        // The node's compute time per answered tick, for BENCHMARKS.md (printed, never
        // asserted: the machines are shared).
        let mut us: Vec<f64> = statuses.iter().map(|s| s.compute_us).collect();
        us.sort_by(f64::total_cmp);
        if let (Some(p50), Some(p99)) = (us.get(us.len() / 2), us.get(us.len() * 99 / 100)) {
            eprintln!(
                "optimizer node compute per tick: p50 {p50:.0} us, p99 {p99:.0} us ({} ticks)",
                us.len()
            );
        }
        assert!(statuses.iter().any(|s| s.solver_iterations > 0));
        for s in statuses.iter().filter(|s| s.tick >= 1) {
            if let NodeCondition::Fallback { detail } = &s.condition {
                assert!(
                    detail.starts_with("following a plan that is not feasible"),
                    "tick {}: {detail}",
                    s.tick
                );
            }
        }
        Ok(())
    })();
    shutdown.trigger();
    let joined = optimizer.join();
    sim.stop()?;
    result?;
    joined.map_err(|_| anyhow::anyhow!("the optimizer thread panicked"))??;
    Ok(())
}
