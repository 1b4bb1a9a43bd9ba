//! The optimizer node over real Zenoh sessions: a client sends a `PlanRequest` to
//! `optimizer/plan`, gets the `Trajectory` back, and the sim (following `cmd/optimizer`)
//! executes the plan: the arm ends where the plan says; when the sim goes away the
//! optimizer reports the loss.

use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    JointState, NodeCondition, NodeStatus, PlanObjective, PlanObstacles, PlanRequest, PlanTask,
    PlanWeights, SolveStatus, TimedWaypoint, Trajectory, decode, encode, keys,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::OptimizerNode;
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_tests::{Inbox, start_sim, wait_alive};
use zenoh::Wait;

#[test]
fn a_plan_request_is_answered_and_executed_by_the_sim() -> anyhow::Result<()> {
    let net = LoopbackNet::new()?;
    let mut config = Config::default();
    config.sim.default_source = "optimizer".into();
    let sim = start_sim(&net, &config)?;
    let shutdown = Shutdown::new();
    let optimizer = OptimizerNode::new(&config)?.spawn(net.session()?, shutdown.clone())?;
    let watcher = net.session()?;
    let status: Inbox<NodeStatus> = Inbox::new(&watcher, &keys::status("panda", "optimizer")?)?;
    let result = (|| -> anyhow::Result<()> {
        let client = net.session()?;
        wait_alive(&client, "panda", "optimizer", Duration::from_secs(10))?;
        let robot = Robot::panda();
        let start = robot.forward_kinematics(&PANDA_READY)?[robot.end_effector()].translation;
        let goal = [start.x, start.y + 0.1, start.z - 0.05];
        let request = PlanRequest {
            start: PANDA_READY.to_vec(),
            free_start: false,
            task: PlanTask::Waypoints(vec![
                TimedWaypoint {
                    time_s: 0.0,
                    position: start.into(),
                },
                TimedWaypoint {
                    time_s: 1.0,
                    position: goal,
                },
            ]),
            steps: 30,
            dt_s: 0.05,
            weights: PlanWeights {
                tracking: 1000.0,
                velocity: 0.0,
                acceleration: 0.02,
                jerk: 1e-4,
            },
            safety_distance_m: 0.05,
            obstacles: PlanObstacles::FromSim,
            objective: PlanObjective::Constrained,
            max_iterations: 50,
            obstacle_tracks: Vec::new(),
            limit_scale: 1.0,
            joint_margin_rad: 0.0,
            max_solve_s: 0.0,
        };
        let states: Inbox<JointState> = Inbox::new(&client, &keys::state("panda")?)?;
        let replies = client
            .get(keys::plan("panda")?)
            .payload(encode(&request))
            .timeout(Duration::from_secs(30))
            .wait()
            .map_err(|e| anyhow::anyhow!("get: {e}"))?;
        let reply = replies
            .recv_timeout(Duration::from_secs(30))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .ok_or_else(|| anyhow::anyhow!("no reply"))?;
        let sample = reply.result().map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let plan: Trajectory = decode(&sample.payload().to_bytes())?;
        assert_eq!(plan.waypoints.len(), 31);
        assert!(
            matches!(
                plan.stats.status,
                SolveStatus::Converged | SolveStatus::IterationLimit
            ),
            "{:?}: {}",
            plan.stats.status,
            plan.stats.detail
        );
        assert!(plan.stats.solve_time_s > 0.0 && !plan.stats.history.is_empty());
        let last = robot.forward_kinematics(&plan.waypoints[30])?[robot.end_effector()].translation;
        let planned_error = (last - nalgebra::Vector3::from(goal)).norm();
        assert!(
            planned_error < 0.005,
            "the plan ends {planned_error} m from the goal"
        );
        // The sim follows the playback: after the plan's 1.5 s the flange is at its end.
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let (_, s) = states.next(Duration::from_secs(5))?;
            let p = nalgebra::Vector3::from(s.flange.position);
            if s.sim_time_s > 2.0 && (p - last).norm() < 0.005 {
                return Ok(());
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "the arm did not follow the plan: flange {p:?}, plan end {last:?}"
            );
        }
    })();
    // The sim goes away: the optimizer drops the plan and says so.
    sim.stop()?;
    let lost = status.next_matching(Duration::from_secs(5), |s| {
        matches!(&s.condition, NodeCondition::Idle { detail } if detail.contains("sim is gone"))
    });
    shutdown.trigger();
    optimizer
        .join()
        .map_err(|_| anyhow::anyhow!("the optimizer thread panicked"))??;
    result?;
    lost.map(drop)
}
