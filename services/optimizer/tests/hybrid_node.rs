//! The optimizer node as the hybrid's planner over real Zenoh sessions on loopback,
//! against a scripted sim (a session publishing `sim/state`, answering `Snapshot` on
//! `sim/snapshot` and holding `alive/sim`): plans arrive on `optimizer/trajectory`, a
//! status for every state on `status/<source>`, nothing on `cmd/`; lockstep (the script
//! waits for each tick's status) and realtime (states at 240 Hz, the re-plans on the
//! node's worker); the sim's loss gives an `Idle` status.

use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use zenarm_config::optimizer::HybridConfig;
use zenarm_config::scenario::Task;
use zenarm_config::{Config, TimeMode};
use zenarm_messages::{
    ControlReply, JointState, NodeCondition, NodeStatus, ObstacleState, PlannedTrajectory, Pose,
    Primitive, Shape, WorldSnapshot, decode, encode, keys,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::OptimizerNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenoh::Wait;

const SOURCE: &str = "hybrid-planner";

fn config(mode: TimeMode) -> Config {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    let mut config = Config::default();
    config.sim.mode = mode;
    config.optimizer.source = SOURCE.into();
    config.optimizer.hybrid_task = Some(Task::Hold { p: [p.x, p.y, p.z] });
    config.optimizer.hybrid = HybridConfig {
        horizon_s: 1.2,
        cold_iterations: 5,
        iterations: 1,
        min_remaining_s: 0.5,
        ..HybridConfig::default()
    };
    config
}

fn state(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / 240.0,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

/// Decoded samples of `key`, in a channel.
fn inbox<T: zenarm_messages::Message + Send + 'static>(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Receiver<T>)> {
    let (tx, rx) = channel();
    let subscriber = session
        .declare_subscriber(key.to_owned())
        .callback(move |sample| {
            if let Ok(m) = decode::<T>(&sample.payload().to_bytes()) {
                let _ = tx.send(m);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe {key}: {e}"))?;
    Ok((subscriber, rx))
}

/// The scripted sim's world: a ball far from the arm.
fn world() -> WorldSnapshot {
    WorldSnapshot {
        tick: 0,
        sim_time_s: 0.0,
        dt_s: 1.0 / 240.0,
        paused: false,
        lockstep: true,
        active_source: "hybrid".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles: vec![ObstacleState {
            id: "ball".into(),
            pose: Pose::at([0.0, 0.8, 0.3]),
            shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        }],
    }
}

struct Rig {
    _net: LoopbackNet,
    sim: zenoh::Session,
    _watcher: zenoh::Session,
    shutdown: Shutdown,
    node: std::thread::JoinHandle<Result<(), zenarm_optimizer::NodeError>>,
    statuses: Receiver<NodeStatus>,
    plans: Receiver<PlannedTrajectory>,
    commands: Receiver<zenarm_messages::JointTarget>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _control: zenoh::query::Queryable<()>,
    alive: Option<zenoh::liveliness::LivelinessToken>,
}

fn rig(mode: TimeMode) -> anyhow::Result<Rig> {
    let net = LoopbackNet::new()?;
    let sim = net.session()?;
    // The sim's control queryable: every request answered with the world.
    let control = sim
        .declare_queryable(keys::snapshot("panda")?)
        .callback(|query| {
            let key = query.key_expr().clone();
            let _ = query
                .reply(key, encode(&ControlReply::Snapshot(world())))
                .wait();
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("queryable: {e}"))?;
    let alive = sim
        .liveliness()
        .declare_token(keys::alive("panda", "sim")?)
        .wait()
        .map_err(|e| anyhow::anyhow!("token: {e}"))?;
    let watcher = net.session()?;
    let (s1, statuses) = inbox::<NodeStatus>(&watcher, &keys::status("panda", SOURCE)?)?;
    let (s2, plans) = inbox::<PlannedTrajectory>(&watcher, &keys::trajectory("panda")?)?;
    let (s3, commands) = inbox::<zenarm_messages::JointTarget>(&watcher, &keys::cmd_all("panda")?)?;
    let shutdown = Shutdown::new();
    let node = OptimizerNode::new(&config(mode))?.spawn(net.session()?, shutdown.clone())?;
    zenarm_runtime::wait_alive(
        &watcher,
        &keys::alive("panda", SOURCE)?,
        Duration::from_secs(10),
    )?;
    // Let the node's subscriptions reach the hub before the first state.
    std::thread::sleep(Duration::from_millis(300));
    Ok(Rig {
        _net: net,
        sim,
        _watcher: watcher,
        shutdown,
        node,
        statuses,
        plans,
        commands,
        _subscribers: vec![s1, s2, s3],
        _control: control,
        alive: Some(alive),
    })
}

impl Rig {
    fn publish(&self, tick: u64) -> anyhow::Result<()> {
        self.sim
            .put(keys::state("panda")?, encode(&state(tick)))
            .wait()
            .map_err(|e| anyhow::anyhow!("put: {e}"))
    }

    fn stop(self) -> anyhow::Result<()> {
        self.shutdown.trigger();
        self.node
            .join()
            .map_err(|_| anyhow::anyhow!("the node panicked"))??;
        Ok(())
    }
}

/// Lockstep: the script publishes tick N+1 only once tick N's status came (as the sim
/// does with the planner among its participants): every tick gets its status, in order,
/// none late; plans come, numbered from 1, each starting at least the lead after the
/// state it was made from; nothing on `cmd/`. The sim's loss: an `Idle` status.
#[test]
fn lockstep_every_tick_gets_its_status_and_plans_are_published() -> anyhow::Result<()> {
    let mut rig = rig(TimeMode::Lockstep)?;
    let result = (|| -> anyhow::Result<()> {
        for tick in 0..150 {
            rig.publish(tick)?;
            let status = rig.statuses.recv_timeout(Duration::from_secs(10))?;
            assert_eq!(status.tick, tick);
            assert_eq!(status.late_ticks, 0, "tick {tick}");
            if tick > 0 {
                assert_eq!(status.condition, NodeCondition::Nominal, "tick {tick}");
            }
            assert!(status.compute_us > 0.0);
        }
        let plans: Vec<PlannedTrajectory> = rig.plans.try_iter().collect();
        assert!(plans.len() >= 3, "{} plans", plans.len());
        for (i, p) in plans.iter().enumerate() {
            assert_eq!(p.sequence, i as u64 + 1);
            assert!(p.start_time_s >= p.planned_at_tick as f64 / 240.0 + 0.1 - 1e-9);
        }
        assert!(rig.commands.try_recv().is_err(), "nothing on cmd/");
        // The sim goes away.
        drop(rig.alive.take());
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let status = rig
                .statuses
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))?;
            if matches!(status.condition, NodeCondition::Idle { .. }) {
                break;
            }
        }
        Ok(())
    })();
    rig.stop()?;
    result
}

/// Realtime: states at 240 Hz for 1.5 s; the re-plans run on the node's worker, the
/// statuses keep coming: every tick is answered by a status or counted late, plans
/// arrive, nothing on `cmd/`.
#[test]
fn realtime_statuses_keep_coming_while_the_worker_plans() -> anyhow::Result<()> {
    let rig = rig(TimeMode::Realtime)?;
    let result = (|| -> anyhow::Result<()> {
        let start = Instant::now();
        let ticks = 360;
        for tick in 0..ticks {
            rig.publish(tick)?;
            let due = start + Duration::from_secs_f64((tick + 1) as f64 / 240.0);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        std::thread::sleep(Duration::from_millis(500));
        let statuses: Vec<NodeStatus> = rig.statuses.try_iter().collect();
        let mut answered: Vec<u64> = statuses.iter().map(|s| s.tick).collect();
        answered.dedup();
        let late = statuses.iter().map(|s| s.late_ticks).max().unwrap_or(0);
        eprintln!(
            "{} ticks answered, {late} late, of {ticks}; {} re-plans",
            answered.len(),
            statuses.iter().map(|s| s.replans).max().unwrap_or(0)
        );
        assert!(
            answered.len() as u64 + late >= ticks,
            "{} ticks answered, {late} late, of {ticks}",
            answered.len()
        );
        assert_eq!(answered.last().copied(), Some(ticks - 1));
        let plans: Vec<PlannedTrajectory> = rig.plans.try_iter().collect();
        assert!(plans.len() >= 3, "{} plans", plans.len());
        assert!(
            statuses
                .iter()
                .any(|s| s.condition == NodeCondition::Nominal)
        );
        assert!(rig.commands.try_recv().is_err(), "nothing on cmd/");
        Ok(())
    })();
    rig.stop()?;
    result
}
