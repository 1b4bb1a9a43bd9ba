//! The optimizer node's logic without Zenoh ([`OptimizerCore`], [`TrackingCore`]),
//! driven by scripted messages and a stepped sim clock (tick `k` at `k / 240` s): the
//! re-plan cadence, the snapshot cadence, repeated and backwards ticks, the sim's loss,
//! the obstacles as sensed from the snapshots and predicted over the horizon, the count
//! of re-plans, and a plan request (with obstacle tracks) served and played.

use zenarm_config::Config;
use zenarm_config::scenario::Task;
use zenarm_messages::{
    JointState, NodeCondition, ObstacleState, ObstacleTrack, PlanObjective, PlanObstacles,
    PlanRequest, PlanTask, PlanWeights, Pose, Primitive, Shape, SolveStatus, TimedPose,
    TimedWaypoint, Trajectory, WorldSnapshot, encode,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::tracking::{TickAnswer, TrackingAnswer, TrackingCore};
use zenarm_optimizer::{Inbound, Mpc, MpcSettings, OptimizerCore, Output, Playback};

const RATE_HZ: f64 = 240.0;

/// The arm at rest at the ready pose at `tick`.
fn state(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 / RATE_HZ,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

/// The flange's position at the ready pose.
fn ready_flange() -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

/// A world with one sphere well away from the arm, as the sim's `Snapshot` gives it.
fn world() -> WorldSnapshot {
    world_at(
        0,
        vec![ObstacleState {
            id: "ball".into(),
            pose: Pose::at([0.0, 0.8, 0.3]),
            shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        }],
    )
}

/// A 5 cm sphere `id` at `p`.
fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
    ObstacleState {
        id: id.into(),
        pose: Pose::at(p),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    }
}

/// The sim's world at `tick` with these obstacles.
fn world_at(tick: u64, obstacles: Vec<ObstacleState>) -> WorldSnapshot {
    WorldSnapshot {
        tick,
        sim_time_s: tick as f64 / RATE_HZ,
        dt_s: 1.0 / RATE_HZ,
        paused: false,
        lockstep: true,
        active_source: "optimizer".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles,
    }
}

/// Tracking of holding the flange where it is, re-planning every `replan_ticks`.
fn tracking(replan_ticks: u32) -> TrackingCore {
    let mpc = Mpc::new(Robot::panda(), MpcSettings::default());
    TrackingCore::new(
        mpc,
        Task::Hold { p: ready_flange() },
        replan_ticks,
        1.0 / RATE_HZ,
    )
}

/// The answer to `s`, answering a snapshot request with `world()`; whether one was
/// asked for.
fn answer(core: &mut TrackingCore, s: &JointState) -> (TickAnswer, bool) {
    match core.state(s) {
        TrackingAnswer::Publish(a) => (a, false),
        TrackingAnswer::NeedSnapshot => (core.snapshot(Some(&world())).expect("waiting"), true),
    }
}

/// A re-plan is the only thing that reports a clearance in the status.
fn replanned(a: &TickAnswer) -> bool {
    a.status.min_distance_m.is_some()
}

/// Re-plan due: with `mpc_replan_ticks = 3` the MPC re-plans at ticks 0, 3, 6, ... and
/// answers the ticks between from the current plan (a target every tick, nominal).
#[test]
fn a_replan_is_due_every_replan_ticks() {
    let mut core = tracking(3);
    for tick in 0..10 {
        let (a, _) = answer(&mut core, &state(tick));
        assert_eq!(replanned(&a), tick % 3 == 0, "tick {tick}");
        assert_eq!(a.status.condition, NodeCondition::Nominal, "tick {tick}");
        let target = a.target.expect("a target every tick");
        assert_eq!(target.tick, tick);
        // The plan holds the arm near where it is.
        for (q, r) in target.q.iter().zip(PANDA_READY) {
            assert!((q - r).abs() < 0.05, "tick {tick}: {q} vs {r}");
        }
    }
}

/// Snapshot cadence: re-planning every tick, the sim's world is asked for every 0.05 s
/// of sim time (every 12 ticks at 240 Hz), the ticks between re-plan with the last one;
/// and once more right after the run's first state (whose world may predate the run's
/// obstacles), the cadence counted from there.
#[test]
fn the_snapshot_is_asked_for_every_fiftieth_of_a_second_of_sim_time() {
    let mut core = tracking(1);
    let asked: Vec<u64> = (0..30)
        .filter(|&tick| {
            let (a, asked) = answer(&mut core, &state(tick));
            assert!(replanned(&a), "tick {tick} re-plans");
            asked
        })
        .collect();
    assert_eq!(asked, vec![0, 1, 13, 25]);
}

/// While the plan comes within `NEAR_REFRESH_CLEARANCE_M` (0.15 m) of an obstacle, the
/// sim's world is asked for at every re-plan, not every 0.05 s: a sphere 20 cm beside
/// the flange (about 10 cm from the hand) is seen every tick, so that one starting
/// to move fast is planned around a tick later, not up to 12 (the unannounced sphere
/// near the base hit the hand at 1 m/s before the next snapshot: 1.7 mm of clearance
/// and 138 limit-violation ticks from the contact, 17.9 mm and none with this).
#[test]
fn a_near_obstacle_is_asked_for_at_every_replan() {
    let mut core = tracking(1);
    let f = ready_flange();
    let near = world_at(0, vec![ball("ball", [f[0], f[1] + 0.2, f[2]])]);
    let asked: Vec<u64> = (0..30)
        .filter(|&tick| {
            let (a, asked) = match core.state(&state(tick)) {
                TrackingAnswer::Publish(a) => (a, false),
                TrackingAnswer::NeedSnapshot => {
                    (core.snapshot(Some(&near)).expect("waiting"), true)
                }
            };
            assert!(replanned(&a), "tick {tick} re-plans");
            let clearance = a.status.min_distance_m.expect("a clearance");
            assert!(
                clearance < zenarm_optimizer::tracking::NEAR_REFRESH_CLEARANCE_M,
                "tick {tick}: {clearance} m"
            );
            asked
        })
        .collect();
    assert_eq!(asked, (0..30).collect::<Vec<_>>());
}

/// Until a snapshot has answered, the MPC does not plan: the measured position is held
/// and the status says why; the snapshot is asked for again on the next due re-plan.
#[test]
fn without_an_answering_sim_the_measured_position_is_held() {
    let mut core = tracking(1);
    for tick in 0..3 {
        assert_eq!(core.state(&state(tick)), TrackingAnswer::NeedSnapshot);
        let a = core.snapshot(None).expect("waiting");
        assert_eq!(a.target.expect("target").q, PANDA_READY.to_vec());
        assert!(
            matches!(&a.status.condition, NodeCondition::Fallback { detail } if detail.contains("no obstacle snapshot")),
            "{:?}",
            a.status.condition
        );
    }
}

/// A repeated tick (a waiting lockstep sim re-sends it) gets the same target and status
/// again, without a re-plan or a snapshot even when one would be due; a tick that goes
/// backwards (a sim reset) forgets the plan: it re-plans and asks for a fresh snapshot
/// although the last one is younger than 0.05 s.
#[test]
fn a_repeated_tick_is_answered_again_and_a_backwards_tick_replans() {
    let mut core = tracking(1);
    for tick in 0..6 {
        answer(&mut core, &state(tick));
    }
    let (first, _) = answer(&mut core, &state(6));
    assert!(replanned(&first));
    let again = core.state(&state(6));
    assert_eq!(again, TrackingAnswer::Publish(first.clone()));
    // Backwards: tick 3 (its snapshot would not be due for 0.05 s after tick 0's).
    let (back, asked) = answer(&mut core, &state(3));
    assert!(asked, "a fresh snapshot after a reset");
    assert!(replanned(&back));
    assert_eq!(back.target.expect("target").tick, 3);
    // The next tick is not a repeat of tick 6 any more: answered and re-planned, with
    // the snapshot asked again after the new run's first state; then the cadence.
    let (next, asked) = answer(&mut core, &state(4));
    assert!(asked);
    assert!(replanned(&next));
    let (next, asked) = answer(&mut core, &state(5));
    assert!(!asked);
    assert!(replanned(&next));
}

/// A state that does not fit the robot gets no target, a `Fallback` status naming the
/// lengths, and does not disturb the answers that follow.
#[test]
fn a_state_that_does_not_fit_the_robot_is_not_answered() {
    let mut core = tracking(1);
    let mut bad = state(0);
    bad.qd.pop();
    let TrackingAnswer::Publish(a) = core.state(&bad) else {
        panic!("no snapshot for a bad state")
    };
    assert!(a.target.is_none());
    assert!(
        matches!(&a.status.condition, NodeCondition::Fallback { detail } if detail.contains("7 positions and 6 velocities"))
    );
    let (good, asked) = answer(&mut core, &state(0));
    assert!(asked && good.target.is_some());
}

fn config(mpc: bool) -> Config {
    let mut config = Config::default();
    if mpc {
        config.optimizer.mpc_task = Some(Task::Hold { p: ready_flange() });
    }
    config
}

/// Feeds `inbound`, answering a snapshot request with `world` and running a plan
/// request's job at once (as the node's plan solver would, without a budget), its
/// result handed back.
fn handle(
    core: &mut OptimizerCore<u32>,
    inbound: Inbound<u32>,
    world: Option<&WorldSnapshot>,
) -> Output<u32> {
    let out = match core.handle(inbound) {
        Output::NeedSnapshot => core.snapshot(world),
        other => other,
    };
    solve_now(core, out)
}

/// `out`, or, for a plan request's job, what its result gives.
fn solve_now(core: &mut OptimizerCore<u32>, out: Output<u32>) -> Output<u32> {
    match out {
        Output::Solve(job) => {
            let solved = job.run(&Robot::panda(), &mut || false);
            core.handle(Inbound::Solved(Box::new(solved)))
        }
        other => other,
    }
}

/// A plan from the ready pose 5 cm up in 0.5 s, fixed start.
fn request(obstacles: PlanObstacles) -> PlanRequest {
    let start = ready_flange();
    let goal = [start[0], start[1], start[2] + 0.05];
    PlanRequest {
        start: PANDA_READY.to_vec(),
        free_start: false,
        task: PlanTask::Waypoints(vec![
            TimedWaypoint {
                time_s: 0.0,
                position: start,
            },
            TimedWaypoint {
                time_s: 0.5,
                position: goal,
            },
        ]),
        steps: 10,
        dt_s: 0.05,
        weights: PlanWeights {
            tracking: 1000.0,
            velocity: 0.0,
            acceleration: 0.02,
            jerk: 1e-4,
        },
        safety_distance_m: 0.05,
        obstacles,
        objective: PlanObjective::Constrained,
        max_iterations: 30,
        obstacle_tracks: Vec::new(),
        limit_scale: 1.0,
        joint_margin_rad: 0.0,
        max_solve_s: 0.0,
    }
}

/// A plan request (obstacles from the sim) asks for the snapshot, becomes a job for the
/// node's plan solver, is replied to through its handle with the solved trajectory once
/// the job's result is back, and is then played: tick `N` is
/// answered with the plan's spline at `(N - first + 1) dt`, the plan's iterations in the
/// status; past its end the last waypoint is held (no MPC task).
#[test]
fn a_plan_request_is_served_and_played() {
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(false));
    assert!(matches!(
        handle(&mut core, Inbound::State(state(0)), None),
        Output::Nothing
    ));
    let ask = core.handle(Inbound::Plan {
        payload: encode(&request(PlanObstacles::FromSim)),
        reply_to: 7,
    });
    assert!(matches!(ask, Output::NeedSnapshot));
    let job = core.snapshot(Some(&world()));
    assert!(matches!(job, Output::Solve(_)), "{job:?}");
    // While the job is out, the states are handled (nothing to play yet).
    assert!(matches!(
        handle(&mut core, Inbound::State(state(1)), None),
        Output::Nothing
    ));
    assert!(!core.serving().is_playing());
    let Output::Reply { to, trajectory } = solve_now(&mut core, job) else {
        panic!("a reply")
    };
    assert_eq!(to, 7);
    assert!(
        matches!(
            trajectory.stats.status,
            SolveStatus::Converged | SolveStatus::IterationLimit
        ),
        "{:?}: {}",
        trajectory.stats.status,
        trajectory.stats.detail
    );
    assert_eq!(trajectory.waypoints.len(), 11);
    assert!(core.serving().is_playing());
    let playback = Playback::new(
        trajectory.waypoints.clone(),
        trajectory.dt_s,
        Robot::panda().limits(),
    );
    let dt = 1.0 / RATE_HZ;
    for tick in 100..100 + 200 {
        let Output::Tick(a) = handle(&mut core, Inbound::State(state(tick)), None) else {
            panic!("tick {tick} answered")
        };
        let target = a.target.expect("target");
        let (q, qd) = playback.sample((tick - 100 + 1) as f64 * dt);
        assert_eq!(
            (target.tick, &target.q, target.qd.as_ref()),
            (tick, &q, Some(&qd))
        );
        assert_eq!(a.status.solver_iterations, trajectory.stats.iterations);
        assert_eq!(a.status.condition, NodeCondition::Nominal);
    }
    // 200 ticks is past the plan's 0.5 s: the last waypoint, held.
    let last = trajectory.waypoints.last().expect("waypoints");
    let Output::Tick(a) = handle(&mut core, Inbound::State(state(300)), None) else {
        panic!("held")
    };
    for (q, w) in a.target.expect("target").q.iter().zip(last) {
        assert!((q - w).abs() < 1e-9);
    }
}

/// With an MPC task, a plan that is over hands the arm back to the MPC: the first state
/// past its end is not answered, the next one is the MPC's (re-planned, snapshot asked).
#[test]
fn a_plan_that_is_over_hands_over_to_the_mpc() {
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(true));
    let given = PlanObstacles::Given(world().obstacles);
    let Output::Reply { .. } = handle(
        &mut core,
        Inbound::Plan {
            payload: encode(&request(given)),
            reply_to: 1,
        },
        None,
    ) else {
        panic!("a reply without a snapshot")
    };
    let mut tick = 0;
    while let Output::Tick(_) = handle(&mut core, Inbound::State(state(tick)), None) {
        tick += 1;
        assert!(tick < 240, "the 0.5 s plan ends");
    }
    // The plan covers (tick + 1) / 240 <= 0.5 s: tick 119 was its last.
    assert_eq!(tick, 120);
    assert!(!core.serving().is_playing());
    assert!(matches!(
        core.handle(Inbound::State(state(tick + 1))),
        Output::NeedSnapshot
    ));
    let Output::Tick(a) = core.snapshot(Some(&world())) else {
        panic!("the MPC's answer")
    };
    assert!(a.status.min_distance_m.is_some(), "re-planned");
}

/// Sim loss: the plan being played is dropped, the MPC forgets its plan and obstacles,
/// and an `Idle` status says so; the next state is the MPC's again, from scratch (a
/// snapshot asked for; with no sim answering, the measured position held).
#[test]
fn sim_loss_drops_the_plan_and_the_mpc_starts_again() {
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(true));
    for tick in 0..5 {
        let Output::Tick(a) = handle(&mut core, Inbound::State(state(tick)), Some(&world())) else {
            panic!("tick {tick}")
        };
        assert_eq!(a.status.condition, NodeCondition::Nominal);
    }
    let given = PlanObstacles::Given(world().obstacles);
    assert!(matches!(
        handle(
            &mut core,
            Inbound::Plan {
                payload: encode(&request(given)),
                reply_to: 2
            },
            None
        ),
        Output::Reply { .. }
    ));
    assert!(core.serving().is_playing());
    let Output::Status(idle) = core.handle(Inbound::SimLost) else {
        panic!("a status")
    };
    assert!(matches!(idle.condition, NodeCondition::Idle { .. }));
    assert!(!core.serving().is_playing());
    assert!(
        core.tracking()
            .is_some_and(|t| t.mpc().sample(5.0 / RATE_HZ).is_none())
    );
    // A new sim, from tick 0: the MPC asks for the world; nobody answers.
    assert!(matches!(
        core.handle(Inbound::State(state(0))),
        Output::NeedSnapshot
    ));
    let Output::Tick(a) = core.snapshot(None) else {
        panic!("answered")
    };
    assert_eq!(a.target.expect("target").q, PANDA_READY.to_vec());
    assert!(matches!(
        &a.status.condition,
        NodeCondition::Fallback { detail } if detail.contains("no obstacle snapshot")
    ));
}

/// A plan request that cannot be decoded is replied to at once with a `Failed`
/// trajectory that says so (nothing solved, no job); nothing is played.
#[test]
fn a_bad_plan_request_is_replied_to_as_failed() {
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(false));
    let Output::Reply { to, trajectory } = core.handle(Inbound::Plan {
        payload: vec![1, 2, 3],
        reply_to: 9,
    }) else {
        panic!("a reply")
    };
    assert_eq!(to, 9);
    assert_eq!(trajectory.stats.status, SolveStatus::Failed);
    assert!(trajectory.stats.detail.starts_with("bad plan request"));
    assert!(!core.serving().is_playing());
    assert_eq!(core.serving().plans(), 0, "nothing solved, no plan counted");
}

/// A plan request waiting for the sim's world is dropped, as the core's doc says, when
/// another message is handed in first: the serving core no longer holds it (its querier
/// would otherwise wait for a reply that never comes), and a late snapshot answers nothing.
#[test]
fn a_message_before_the_snapshot_drops_the_request_that_asked_for_it() {
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(false));
    let ask = core.handle(Inbound::Plan {
        payload: encode(&request(PlanObstacles::FromSim)),
        reply_to: 7,
    });
    assert!(matches!(ask, Output::NeedSnapshot));
    assert!(core.serving().awaits_snapshot());
    let _ = core.handle(Inbound::State(state(0)));
    assert!(!core.serving().awaits_snapshot());
    assert!(matches!(core.snapshot(Some(&world())), Output::Nothing));
}

/// Where the moving ball of the prediction tests is at sim time `t`: 0.2 m/s along y,
/// well away from the arm.
fn moving(t: f64) -> [f64; 3] {
    [0.3, 0.6 + 0.2 * t, 0.3]
}

/// Feeds ticks `ticks` to `core`, each snapshot asked for answered with the world of
/// `obstacles_at(tick)`; the answers.
fn run(
    core: &mut TrackingCore,
    ticks: std::ops::Range<u64>,
    obstacles_at: impl Fn(u64) -> Vec<ObstacleState>,
) -> Vec<TickAnswer> {
    ticks
        .map(|tick| match core.state(&state(tick)) {
            TrackingAnswer::Publish(a) => a,
            TrackingAnswer::NeedSnapshot => core
                .snapshot(Some(&world_at(tick, obstacles_at(tick))))
                .expect("waiting"),
        })
        .collect()
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
}

fn translation(p: &zenarm_geometry::Pose) -> [f64; 3] {
    let t = p.translation;
    [t.x, t.y, t.z]
}

/// A sphere moving at 0.2 m/s, seen in the sim's snapshots (ticks 0, 1, then 13, 25:
/// every 0.05 s): after one snapshot it is held where it was seen; from the second on its
/// velocity is the finite difference (0.2 m/s along y) and the plan's problem sees it
/// moving along its motion over the whole horizon, the path keyed to the plan's own
/// start time (a waypoint time of the plan being followed, at or before now).
#[test]
fn a_moving_sphere_is_predicted_along_its_motion_over_the_horizon() {
    let mut core = tracking(1);
    let ball_at = |tick: u64| vec![ball("ball", moving(tick as f64 / RATE_HZ))];
    let answers = run(&mut core, 0..1, ball_at);
    assert!(
        answers
            .iter()
            .all(|a| a.status.condition == NodeCondition::Nominal)
    );
    assert_eq!(core.sensed().velocity("ball"), Some([0.0; 3]));
    let (_, path) = core.mpc().obstacle_path().expect("planned with a path");
    assert_eq!(path.len(), MpcSettings::default().horizon + 1);
    for poses in path {
        assert_eq!(poses.len(), 1);
        assert!(close(translation(&poses[0]), moving(0.0), 1e-12));
    }
    let answers = run(&mut core, 1..31, ball_at);
    assert!(
        answers
            .iter()
            .all(|a| a.status.condition == NodeCondition::Nominal)
    );
    let v = core.sensed().velocity("ball").expect("sensed");
    assert!(close(v, [0.0, 0.2, 0.0], 1e-9), "{v:?}");
    let change = core.last_change().expect("a snapshot");
    assert!(change.appeared.is_empty() && change.gone.is_empty());
    // The last sighting (tick 25) was where the estimate from tick 13 predicted it.
    assert!(change.max_deviation_m < 1e-9, "{change:?}");
    let now = 30.0 / RATE_HZ;
    let dt = MpcSettings::default().dt_s;
    let (t0, path) = core.mpc().obstacle_path().expect("planned with a path");
    assert!(
        t0 <= now + 1e-12 && t0 > now - dt - 1e-9,
        "t0 {t0}, now {now}"
    );
    for (k, poses) in path.iter().enumerate() {
        let expected = moving(t0 + k as f64 * dt);
        assert!(
            close(translation(&poses[0]), expected, 1e-9),
            "k {k}: {:?} vs {expected:?}",
            translation(&poses[0])
        );
    }
    // The horizon's end is 0.2 m/s x 1 s further along than now.
    let end = translation(&path[path.len() - 1][0]);
    assert!(end[1] > moving(now)[1] + 0.19, "{end:?}");
}

/// An obstacle that appears in a snapshot is in the next re-plans (and said to have
/// appeared), one that goes leaves them; the arm keeps being answered, nominal, every
/// tick. The new one is nearer the arm: the reported clearance drops.
#[test]
fn an_obstacle_appearing_or_going_is_handled() {
    let far = ball("a-far", [0.0, 0.8, 0.3]);
    let f = ready_flange();
    let near = ball("b-near", [f[0], f[1], f[2] + 0.35]);
    // Snapshots at ticks 0, 1, 13, then every tick: the near one is within
    // NEAR_REFRESH_CLEARANCE_M of the plans.
    let world = |tick: u64| match tick {
        0..13 => vec![far.clone()],
        13..25 => vec![far.clone(), near.clone()],
        _ => vec![near.clone()],
    };
    let mut core = tracking(1);
    let answers = run(&mut core, 0..13, world);
    let rows = |core: &TrackingCore| {
        let (_, path) = core.mpc().obstacle_path().expect("planned");
        path.iter().map(Vec::len).collect::<Vec<_>>()
    };
    assert!(rows(&core).iter().all(|&n| n == 1));
    let clear_far = answers[12].status.min_distance_m.expect("re-planned");
    let answers = run(&mut core, 13..14, world);
    let change = core.last_change().expect("a snapshot");
    assert_eq!(change.appeared, vec!["b-near".to_owned()]);
    assert!(change.gone.is_empty());
    assert!(rows(&core).iter().all(|&n| n == 2));
    let clear_both = answers[0].status.min_distance_m.expect("re-planned");
    assert!(
        clear_both < clear_far - 0.1,
        "{clear_both} vs {clear_far} before"
    );
    run(&mut core, 14..25, world);
    assert!(rows(&core).iter().all(|&n| n == 2));
    let mut answers = run(&mut core, 25..26, world);
    let change = core.last_change().expect("a snapshot");
    assert!(change.appeared.is_empty());
    assert_eq!(change.gone, vec!["a-far".to_owned()]);
    answers.extend(run(&mut core, 26..31, world));
    assert!(rows(&core).iter().all(|&n| n == 1));
    let ids: Vec<String> = core
        .sensed()
        .obstacles()
        .into_iter()
        .map(|o| o.id)
        .collect();
    assert_eq!(ids, vec!["b-near".to_owned()]);
    let clear_near = answers[0].status.min_distance_m.expect("re-planned");
    assert!(
        (clear_near - clear_both).abs() < 0.01,
        "{clear_near} vs {clear_both}"
    );
    assert!(clear_near > 0.05 - 1e-3, "{clear_near}");
    for a in &answers {
        assert_eq!(a.status.condition, NodeCondition::Nominal);
        assert!(a.target.is_some());
    }
}

/// `replans` on every status: the re-plans made so far (1 at tick 0; re-planning every
/// 3 ticks: 4 by tick 9); a repeated tick repeats its status, a state that does not fit
/// the robot still carries the count, and a sim reset does not restart it.
#[test]
fn every_status_counts_the_replans_made() {
    let mut core = tracking(3);
    let answers = run(&mut core, 0..10, |_| world().obstacles);
    let counts: Vec<u64> = answers.iter().map(|a| a.status.replans).collect();
    assert_eq!(counts, vec![1, 1, 1, 2, 2, 2, 3, 3, 3, 4]);
    assert_eq!(core.replans(), 4);
    let TrackingAnswer::Publish(again) = core.state(&state(9)) else {
        panic!("a repeat is answered at once")
    };
    assert_eq!(again.status.replans, 4);
    let mut bad = state(10);
    bad.q.pop();
    let TrackingAnswer::Publish(bad) = core.state(&bad) else {
        panic!("a bad state is answered at once")
    };
    assert_eq!((bad.target, bad.status.replans), (None, 4));
    core.reset();
    let answers = run(&mut core, 0..1, |_| world().obstacles);
    assert_eq!(answers[0].status.replans, 5);
}

/// The ready flange's position after moving the arm to `q`.
fn flange_at(q: &[f64]) -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(q).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

/// The plan replied to `request` by a core that also plays it, and the status of the
/// first state after the reply.
fn served(core: &mut OptimizerCore<u32>, request: &PlanRequest) -> (Trajectory, TickAnswer) {
    let Output::Reply { trajectory, .. } = handle(
        core,
        Inbound::Plan {
            payload: encode(request),
            reply_to: 3,
        },
        None,
    ) else {
        panic!("a reply")
    };
    let Output::Tick(a) = handle(core, Inbound::State(state(0)), None) else {
        panic!("played")
    };
    (trajectory, a)
}

/// A plan request's obstacle tracks reach the SQP through the serving core: a ball that
/// the track brings to 7 cm above the goal by 0.4 s keeps the flange from rising the
/// 5 cm asked of it, where the same ball held at its pose (no track) lets it; the plan
/// keeps its clearance from the tracked ball. Each served plan counts in `replans` of
/// the statuses while it plays, from the first state after the reply on.
#[test]
fn a_plan_request_with_obstacle_tracks_plans_against_the_motion() {
    let start = ready_flange();
    let away = [start[0], start[1] + 0.3, start[2] + 0.12];
    let above_goal = [start[0], start[1], start[2] + 0.12];
    let given = PlanObstacles::Given(vec![ball("ball", away)]);
    let mut core: OptimizerCore<u32> = OptimizerCore::new(Robot::panda(), &config(false));

    let (held, first) = served(&mut core, &request(given.clone()));
    assert_eq!(first.status.replans, 1);
    assert_eq!(core.serving().plans(), 1);
    let rise = flange_at(held.waypoints.last().expect("waypoints"))[2] - start[2];
    assert!(rise > 0.045, "held far away, the flange rises {rise}");

    let mut tracked = request(given);
    tracked.obstacle_tracks = vec![ObstacleTrack {
        obstacle_id: "ball".into(),
        samples: vec![
            TimedPose {
                time_s: 0.0,
                pose: Pose::at(away),
            },
            TimedPose {
                time_s: 0.4,
                pose: Pose::at(above_goal),
            },
        ],
    }];
    let (moved, first) = served(&mut core, &tracked);
    assert_eq!(first.status.replans, 2);
    assert!(
        matches!(
            moved.stats.status,
            SolveStatus::Converged | SolveStatus::IterationLimit
        ),
        "{:?}: {}",
        moved.stats.status,
        moved.stats.detail
    );
    assert!(
        moved.stats.min_clearance_m > 0.05 - 1e-3,
        "{}",
        moved.stats.min_clearance_m
    );
    let rise = flange_at(moved.waypoints.last().expect("waypoints"))[2] - start[2];
    assert!(
        rise < 0.035,
        "under the tracked ball, the flange rises {rise}"
    );
}

/// An arm that starts inside the safety distance: the re-plans that move it out end
/// infeasible (their start is inside), and that is the MPC working, not a braking
/// fallback: the statuses are `Degraded` (saying so), their `min_distance_m` below the
/// safety distance, a target every tick; once the sphere is gone and a re-plan is
/// feasible again, nominal.
#[test]
fn a_replan_that_ends_inside_the_safety_distance_is_followed_and_degraded() {
    let f = ready_flange();
    let inside = ball("ball", [f[0], f[1], f[2] + 0.12]);
    let mut core = tracking(1);
    // Snapshots at ticks 0, 1, 13: the sphere is gone from tick 13 on.
    let world = |tick: u64| {
        if tick < 13 {
            vec![inside.clone()]
        } else {
            Vec::new()
        }
    };
    let answers = run(&mut core, 0..3, world);
    let planned = answers[0].status.min_distance_m.expect("re-planned");
    assert!(planned < 0.05, "the start is inside the margin: {planned}");
    for a in &answers {
        assert!(
            matches!(&a.status.condition, NodeCondition::Degraded { detail } if detail.starts_with("following a plan inside the safety distance")),
            "{:?}",
            a.status.condition
        );
        assert!(a.target.is_some());
    }
    let answers = run(&mut core, 3..20, world);
    let last = answers.last().expect("answers");
    assert_eq!(last.status.condition, NodeCondition::Nominal);
    assert!(last.target.is_some());
}

/// An MPC re-plan from an arm knocked off its plan (joints 2 and 4 0.3 rad off it and
/// moving at 0.5 rad/s: a contact, or a drive pushed away) is solved: the warm start is
/// the previous plan moved onto the start, the offset fading out over 10 waypoints. It
/// was the previous plan itself, whose first waypoint lay beyond the trust region's
/// reach of every first waypoint the start's acceleration rows allow: the subproblem had
/// no solution ("the convex subproblem could not be solved"; 295 ticks of following the
/// old plan on config/scenarios/checks/elbow-drop-fast.toml, 53 now).
#[test]
fn an_mpc_replan_from_an_arm_knocked_off_its_plan_is_solved() {
    let mut mpc = Mpc::new(Robot::panda(), MpcSettings::default());
    let task = Task::Hold { p: ready_flange() };
    let stats = mpc.solve(0.0, &PANDA_READY, &[0.0; 7], &task, Vec::new());
    assert_ne!(stats.status, SolveStatus::Failed, "{stats:?}");
    let mut q = PANDA_READY.to_vec();
    let mut qd = vec![0.0; 7];
    (q[1], qd[1]) = (q[1] + 0.3, 0.5);
    (q[3], qd[3]) = (q[3] - 0.3, -0.5);
    let stats = mpc.solve(1.0 / RATE_HZ, &q, &qd, &task, Vec::new());
    assert_ne!(stats.status, SolveStatus::Failed, "{stats:?}");
    // It starts where the arm is, at its speed.
    let (q0, qd0) = mpc.sample(1.0 / RATE_HZ).expect("a plan");
    for j in 0..7 {
        assert!(
            (q0[j] - q[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            q0[j],
            q[j]
        );
        assert!(
            (qd0[j] - qd[j]).abs() < 1e-6,
            "joint {j}: {} vs {}",
            qd0[j],
            qd[j]
        );
    }
}
