//! The hybrid over real Zenoh sessions: the sim (lockstep, waiting for the planner's
//! status every tick), the reactive node in hybrid mode (`cmd/hybrid`) and the optimizer
//! node in hybrid mode (`hybrid-planner`, publishing `optimizer/trajectory`), each on a
//! session of its own, the two planners talking only through Zenoh.
//!
//! - Killing the planner mid-run: the reactive node sees its liveliness go, tracks the
//!   task alone (as `qp` does) and says so in its status; the sim stops waiting for the
//!   planner at once (no lockstep miss); every safety figure holds as the arm passes the
//!   sphere without a planner.
//! - Re-plans hand over without a jump: on the free circle every new plan starts on the
//!   previous one's trajectory, in position and velocity.

use std::thread::JoinHandle;
use std::time::Duration;

use zenarm_config::scenario::{PrimitiveSpec, Scenario, ShapeSpec};
use zenarm_config::{Config, ReactiveStrategy, TimeMode};
use zenarm_messages::{
    Distances, JointState, NodeCondition, NodeStatus, PlannedTrajectory, SimEvent, SimEventKind,
    keys,
};
use zenarm_model::Robot;
use zenarm_optimizer::OptimizerNode;
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{LoopbackNet, NodeError, Shutdown};
use zenarm_tests::{Inbox, RunningNode, start_sim, wait_alive};

const PLANNER: &str = "hybrid-planner";
const SOURCE: &str = "hybrid";

/// The hybrid's config for `scenario`, as the scenario runner sets it up.
fn hybrid_config(scenario: &Scenario) -> anyhow::Result<Config> {
    let mut config = Config::default();
    config.sim.mode = TimeMode::Lockstep;
    config.sim.start = scenario.start.clone();
    config.sim.default_source = SOURCE.into();
    config.sim.lockstep.wait_for_active_source = true;
    config.sim.lockstep.participants = vec![PLANNER.into()];
    config.sim.lockstep.timeout_s = 5.0;
    let r = &mut config.reactive;
    r.strategy = ReactiveStrategy::Hybrid;
    r.source = SOURCE.into();
    r.task = Some(scenario.task.clone());
    r.qp.safety_distance_m = scenario.safety_distance_m + r.qp.safety_margin_m;
    r.hybrid.planner = PLANNER.into();
    let o = &mut config.optimizer;
    o.source = PLANNER.into();
    o.hybrid_task = Some(scenario.task.clone());
    o.hybrid.safety_distance_m = scenario.safety_distance_m + 0.01;
    config.validate()?;
    Ok(config)
}

fn scenario(name: &str) -> anyhow::Result<Scenario> {
    Ok(Scenario::load(
        &zenarm_tests::repo_root().join(format!("config/scenarios/{name}.toml")),
    )?)
}

/// Joins the two planner nodes (their shutdown already triggered), stops the sim, and
/// returns the test's result first, then what the nodes returned.
fn finish(
    result: anyhow::Result<()>,
    nodes: [JoinHandle<Result<(), NodeError>>; 2],
    sim: RunningNode,
) -> anyhow::Result<()> {
    let joined: Vec<_> = nodes.into_iter().map(JoinHandle::join).collect();
    sim.stop()?;
    result?;
    for node in joined {
        node.map_err(|_| anyhow::anyhow!("a node thread panicked"))??;
    }
    Ok(())
}

/// States up to `last_tick` (each tick once, in order).
fn states_until(states: &Inbox<JointState>, last_tick: u64) -> anyhow::Result<Vec<JointState>> {
    let mut seen: Vec<JointState> = Vec::new();
    while seen.last().is_none_or(|s| s.tick < last_tick) {
        let (_, s) = states.next(Duration::from_secs(30))?;
        if seen.last().is_none_or(|l| s.tick > l.tick) {
            seen.push(s);
        }
    }
    Ok(seen)
}

#[test]
fn the_hybrid_tracks_the_task_alone_when_its_planner_is_killed_and_stays_safe() -> anyhow::Result<()>
{
    let scenario = scenario("front-circle-static-sphere")?;
    let config = hybrid_config(&scenario)?;
    let robot = Robot::panda();
    let net = LoopbackNet::new()?;
    let watcher = net.session()?;
    let states: Inbox<JointState> = Inbox::new(&watcher, &keys::state("panda")?)?;
    let distances: Inbox<Distances> = Inbox::new(&watcher, &keys::distances("panda")?)?;
    let statuses: Inbox<NodeStatus> = Inbox::new(&watcher, &keys::status("panda", SOURCE)?)?;
    let plans: Inbox<PlannedTrajectory> = Inbox::new(&watcher, &keys::trajectory("panda")?)?;
    let events: Inbox<SimEvent> = Inbox::new(&watcher, &keys::events("panda")?)?;
    let reactive_stop = Shutdown::new();
    let reactive = ReactiveNode::new(&config)?.spawn(net.session()?, reactive_stop.clone())?;
    let planner_stop = Shutdown::new();
    let planner = OptimizerNode::new(&config)?.spawn(net.session()?, planner_stop.clone())?;
    wait_alive(&watcher, "panda", SOURCE, Duration::from_secs(10))?;
    wait_alive(&watcher, "panda", PLANNER, Duration::from_secs(10))?;
    let sim = start_sim(&net, &config)?;
    // The scenario's sphere, on the circle (reached after about pi s).
    let o = &scenario.obstacles[0];
    let radius_m = match o.shape {
        ShapeSpec::Primitive(PrimitiveSpec::Sphere { radius_m }) => radius_m,
        _ => anyhow::bail!("the static-sphere scenario's obstacle is a sphere"),
    };
    let ball = zenarm_tests::sphere_update(o.motion.position(0.0), None, Some(radius_m));
    zenarm_tests::put(&watcher, &keys::obstacle("panda", &o.id)?, ball)?;
    let kill_tick = 240; // 1 s: before the sphere
    let last_tick = 5 * 240; // past the sphere
    let result = (|| -> anyhow::Result<()> {
        let before = states_until(&states, kill_tick)?;
        let planned = plans.drain();
        assert!(!planned.is_empty(), "the planner published no plan in 1 s");
        planner_stop.trigger();
        let after = states_until(&states, last_tick)?;
        let seen: Vec<&JointState> = before.iter().chain(&after).collect();

        // Safety: clearance, no penetration, joint limits, velocity limits.
        let mut all_distances: Vec<Distances> = Vec::new();
        while all_distances.last().is_none_or(|d| d.tick < last_tick) {
            all_distances.push(distances.next(Duration::from_secs(20))?.1);
        }
        let min_distance = all_distances
            .iter()
            .filter_map(Distances::min_distance)
            .fold(f64::INFINITY, f64::min);
        let safety = scenario.safety_distance_m;
        assert!(
            min_distance >= safety - 0.002,
            "the arm came {min_distance:.4} m from the sphere (safety {safety} m)"
        );
        let limits = robot.limits();
        for s in &seen {
            for (j, (q, l)) in s.q.iter().zip(&limits).enumerate() {
                assert!(
                    (l.lower - 1e-6..=l.upper + 1e-6).contains(q),
                    "tick {}: joint {j} at {q}",
                    s.tick
                );
            }
            for (j, (v, l)) in s.qd.iter().zip(&limits).enumerate() {
                assert!(
                    v.abs() <= l.velocity + 1e-6,
                    "tick {}: joint {j} at {v} rad/s",
                    s.tick
                );
            }
        }
        // The arm went round the sphere without the planner: off the circle near it,
        // back on it after.
        let off = |from: f64, to: f64| {
            seen.iter()
                .filter(|s| (from..=to).contains(&s.sim_time_s))
                .map(|s| {
                    let p = scenario.task.target(s.sim_time_s);
                    let f = s.flange.position;
                    ((f[0] - p[0]).powi(2) + (f[1] - p[1]).powi(2) + (f[2] - p[2]).powi(2)).sqrt()
                })
                .fold(0.0, f64::max)
        };
        assert!(off(2.0, 4.0) > 0.02, "the flange never left the circle");

        // The statuses: following a plan before the kill; after it, saying it tracks the
        // task alone, and never braking.
        let statuses = statuses.drain();
        let condition_at = |from: u64, to: u64| {
            statuses
                .iter()
                .filter(move |s| (from..=to).contains(&s.tick))
                .map(|s| &s.condition)
        };
        let alone = |c: &NodeCondition| match c {
            NodeCondition::Degraded { detail } => detail.contains("no valid plan"),
            _ => false,
        };
        assert!(
            condition_at(kill_tick - 60, kill_tick).any(|c| *c == NodeCondition::Nominal),
            "the reactive node did not follow a plan before the kill"
        );
        let late: Vec<&NodeCondition> = condition_at(kill_tick + 240, last_tick).collect();
        assert!(!late.is_empty(), "no status after the kill");
        assert!(
            late.iter().all(|c| alone(c)),
            "after the planner went: {:?}",
            late.iter().find(|c| !alone(c))
        );
        // The sim stopped waiting for the planner at once: no lockstep miss.
        let misses: Vec<SimEvent> = events
            .drain()
            .into_iter()
            .filter(|e| matches!(e.kind, SimEventKind::LockstepMiss { .. }))
            .collect();
        assert!(misses.is_empty(), "lockstep misses: {misses:?}");
        Ok(())
    })();
    reactive_stop.trigger();
    planner_stop.trigger();
    finish(result, [reactive, planner], sim)
}

#[test]
fn re_plans_hand_over_without_a_jump_in_position_or_velocity() -> anyhow::Result<()> {
    let scenario = scenario("front-circle-free")?;
    let config = hybrid_config(&scenario)?;
    let net = LoopbackNet::new()?;
    let watcher = net.session()?;
    let states: Inbox<JointState> = Inbox::new(&watcher, &keys::state("panda")?)?;
    let plans: Inbox<PlannedTrajectory> = Inbox::new(&watcher, &keys::trajectory("panda")?)?;
    let shutdown = Shutdown::new();
    let reactive = ReactiveNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    let planner = OptimizerNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    wait_alive(&watcher, "panda", SOURCE, Duration::from_secs(10))?;
    wait_alive(&watcher, "panda", PLANNER, Duration::from_secs(10))?;
    let sim = start_sim(&net, &config)?;
    let result = (|| -> anyhow::Result<()> {
        let seen = states_until(&states, 4 * 240)?;
        let plans = plans.drain();
        assert!(
            plans.len() >= 4,
            "{} plans in 4 s (a re-plan every {} s expected)",
            plans.len(),
            config.optimizer.hybrid.replan_period_s
        );
        for p in &plans {
            eprintln!(
                "plan {}: planned at tick {}, starts {:.4} s, {} knots, {:?}",
                p.sequence,
                p.planned_at_tick,
                p.start_time_s,
                p.positions.len(),
                p.status
            );
        }
        for pair in plans.windows(2) {
            let (old, new) = (&pair[0], &pair[1]);
            assert_eq!(new.sequence, old.sequence + 1, "plans come in order");
            // Until the first plan starts the arm tracks the task alone (as `qp`), so
            // the first re-plan starts from where that took the arm; from the first
            // second on the arm follows its plan and every plan joins the previous one.
            if new.start_time_s < 1.0 {
                continue;
            }
            let t0 = new.start_time_s;
            let (q_old, v_old) = old.sample(t0).ok_or_else(|| {
                anyhow::anyhow!("plan {} starts after the previous one ends", new.sequence)
            })?;
            let (q_new, v_new) = new
                .sample(t0)
                .ok_or_else(|| anyhow::anyhow!("plan {} does not cover its start", new.sequence))?;
            for j in 0..q_old.len() {
                assert!(
                    (q_old[j] - q_new[j]).abs() <= 1e-6,
                    "plan {} joint {j}: position jumps by {:.3e} rad",
                    new.sequence,
                    q_new[j] - q_old[j]
                );
                assert!(
                    (v_old[j] - v_new[j]).abs() <= 1e-4,
                    "plan {} joint {j}: velocity jumps by {:.3e} rad/s",
                    new.sequence,
                    v_new[j] - v_old[j]
                );
            }
            // Planned from a state before its start, and not too late for it.
            let planned_at = new.planned_at_tick as f64 / config.sim.rate_hz;
            assert!(
                planned_at < t0,
                "plan {} starts before it was made",
                new.sequence
            );
        }
        // And the arm follows: on the free circle within 2 mm after the first second.
        let worst = seen
            .iter()
            .filter(|s| s.sim_time_s >= 1.0)
            .map(|s| {
                let p = scenario.task.target(s.sim_time_s);
                let f = s.flange.position;
                ((f[0] - p[0]).powi(2) + (f[1] - p[1]).powi(2) + (f[2] - p[2]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        assert!(worst <= 0.002, "tracking error up to {worst:.4} m");
        Ok(())
    })();
    shutdown.trigger();
    finish(result, [reactive, planner], sim)
}
