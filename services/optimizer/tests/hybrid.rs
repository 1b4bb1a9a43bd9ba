//! The hybrid planner's core ([`HybridCore`], and through [`OptimizerCore`] with a
//! hybrid task) without Zenoh, driven by scripted states and snapshots on a stepped sim
//! clock (tick `k` at `k / 240` s): each re-plan trigger, the hand-over from one plan to
//! the next (no jump in position or velocity), the plan as published against the
//! spline it was sampled from, lockstep (synchronous) against realtime (a job), a status
//! for every state, and the plan dropped on the sim's loss or a reset.

mod common;

use zenarm_config::optimizer::HybridConfig;
use zenarm_config::scenario::Task;
use zenarm_config::{Config, RobotConfig, TimeMode};
use zenarm_messages::{
    JointState, NodeCondition, NodeStatus, ObstacleState, PlannedTrajectory, Pose, Primitive,
    Shape, WorldSnapshot,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_optimizer::hybrid_plan::{Measured, Sensing};
use zenarm_optimizer::sensed::SensedObstacles;
use zenarm_optimizer::{
    HybridAnswer, HybridCore, HybridOutput, HybridSettings, Inbound, OptimizerCore, Output,
    PlanJob, Trigger,
};

const RATE_HZ: f64 = 240.0;

fn time(tick: u64) -> f64 {
    tick as f64 / RATE_HZ
}

fn state_at(tick: u64, q: Vec<f64>, qd: Vec<f64>) -> JointState {
    JointState {
        tick,
        sim_time_s: time(tick),
        q,
        qd,
        torque: vec![0.0; 7],
        flange: Pose::default(),
    }
}

/// The arm at rest at the ready pose.
fn rest(tick: u64) -> JointState {
    state_at(tick, PANDA_READY.to_vec(), vec![0.0; 7])
}

fn ready_flange() -> [f64; 3] {
    let robot = Robot::panda();
    let p = robot.forward_kinematics(&PANDA_READY).expect("fk")[robot.end_effector()].translation;
    [p.x, p.y, p.z]
}

fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
    ObstacleState {
        id: id.into(),
        pose: Pose::at(p),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    }
}

/// The sim's world at `tick` with `obstacles`.
fn world(tick: u64, obstacles: Vec<ObstacleState>) -> WorldSnapshot {
    WorldSnapshot {
        tick,
        sim_time_s: time(tick),
        dt_s: 1.0 / RATE_HZ,
        paused: false,
        lockstep: true,
        active_source: "hybrid".into(),
        link_names: Vec::new(),
        q: PANDA_READY.to_vec(),
        capsules: Vec::new(),
        obstacles,
    }
}

/// The short plan's settings, the period as given.
fn settings(replan_period_s: f64) -> HybridSettings {
    common::short_plan_settings(replan_period_s)
}

fn hold() -> Task {
    Task::Hold { p: ready_flange() }
}

/// The front circle (the shipped scenarios' task).
fn circle() -> Task {
    Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    }
}

/// Feeds `s`, answering a snapshot request with `obstacles`; in realtime runs the job
/// at once and hands its result back. Returns the output and the plan the job gave.
fn step(core: &mut HybridCore, s: &JointState, obstacles: &[ObstacleState]) -> HybridOutput {
    let mut out = match core.state(s) {
        HybridAnswer::Publish(out) => out,
        HybridAnswer::NeedSnapshot => core
            .snapshot(Some(&world(s.tick, obstacles.to_vec())))
            .expect("the state waits for its snapshot"),
    };
    if let Some(job) = out.job.take() {
        let robot = core.robot().clone();
        out.trajectory = core.planned(job.run(&robot));
    }
    out
}

/// Runs ticks `from..to` with the arm at rest, obstacles by tick; the ticks that
/// re-planned and why.
fn run_at_rest(
    core: &mut HybridCore,
    ticks: std::ops::Range<u64>,
    obstacles: impl Fn(u64) -> Vec<ObstacleState>,
) -> Vec<(u64, Trigger)> {
    let mut replans = Vec::new();
    for tick in ticks {
        let before = core.replans();
        let out = step(core, &rest(tick), &obstacles(tick));
        let status = out.status.expect("a status for every state");
        assert_eq!(status.tick, tick);
        if core.replans() > before {
            replans.push((tick, core.last_trigger().expect("a trigger")));
        }
    }
    replans
}

/// The ticks of the re-plans in `replans` that `trigger` set off.
fn ticks_of(replans: &[(u64, Trigger)], trigger: Trigger) -> Vec<u64> {
    replans
        .iter()
        .filter(|(_, t)| *t == trigger)
        .map(|(tick, _)| *tick)
        .collect()
}

fn far_ball(_: u64) -> Vec<ObstacleState> {
    vec![ball("ball", [0.0, 0.8, 0.3])]
}

/// No plan: the first state plans at once (the snapshot answered); with the period
/// passed, the next re-plans come every 0.25 s of sim time (every 60 ticks), nothing
/// else due (the ball is static and far, the remaining horizon long enough).
#[test]
fn the_first_state_plans_and_then_the_period_replans() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.25), true);
    let replans = run_at_rest(&mut core, 0..200, far_ball);
    assert_eq!(
        replans,
        vec![
            (0, Trigger::NoPlan),
            (60, Trigger::Period),
            (120, Trigger::Period),
            (180, Trigger::Period),
        ]
    );
}

/// Until a snapshot has answered nothing is planned, and the status says why; the
/// snapshot is asked again 0.05 s later, and the first one that answers plans.
#[test]
fn nothing_is_planned_before_the_sim_shows_its_world() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.25), true);
    for tick in 0..12 {
        let out = match core.state(&rest(tick)) {
            HybridAnswer::NeedSnapshot => core.snapshot(None).expect("waiting"),
            HybridAnswer::Publish(out) => out,
        };
        assert!(out.trajectory.is_none() && out.job.is_none());
        let status = out.status.expect("status");
        assert!(
            matches!(&status.condition, NodeCondition::Fallback { detail } if detail.contains("no obstacle snapshot")),
            "{:?}",
            status.condition
        );
    }
    assert_eq!(core.replans(), 0);
    let out = step(&mut core, &rest(12), &far_ball(12));
    assert!(out.trajectory.is_some());
    assert_eq!(
        out.status.expect("status").condition,
        NodeCondition::Nominal
    );
}

/// The remaining horizon: with the period out of the way (100 s), a 1.2 s plan starting
/// 0.1 s ahead is re-planned once it covers less than 0.5 s beyond now: just after
/// 0.8 s (tick 193), the next just after 1.7 s (the second plan starts at the first's
/// knot at 1.0 s, the first at least 0.1 s after tick 193).
#[test]
fn a_short_remaining_horizon_replans() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(100.0), true);
    let replans = run_at_rest(&mut core, 0..480, far_ball);
    assert_eq!(replans[0], (0, Trigger::NoPlan));
    assert_eq!(replans.len(), 3, "{replans:?}");
    for (tick, trigger) in &replans[1..] {
        assert_eq!(*trigger, Trigger::HorizonShort, "tick {tick}");
    }
    // The first plan: knots 0.1..1.3 s; short from now > 0.8 s, the first tick past it.
    assert_eq!(replans[1].0, 193, "{replans:?}");
    assert_eq!(replans[2].0, 409, "{replans:?}");
    let end = core.plan().expect("a plan").end_s();
    assert!(end - time(replans.last().expect("one").0) >= 0.5);
}

/// An obstacle that departs from the plan's prediction: static at first (predicted so),
/// then moving at 0.2 m/s from 0.5 s; the plan predicted it still, so once it is more
/// than 2 cm off (0.1 s of motion, seen at the next snapshot) the core re-plans; the
/// new plan predicts it at its sensed velocity, so it does not re-plan again for it.
#[test]
fn an_obstacle_off_its_prediction_replans_once() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(100.0), true);
    let moving = |tick: u64| {
        let t = time(tick);
        let y = 0.8 - 0.2 * (t - 0.5).max(0.0);
        vec![ball("ball", [0.0, y, 0.3])]
    };
    let replans = run_at_rest(&mut core, 0..180, moving);
    let deviated = ticks_of(&replans, Trigger::ObstacleDeviated);
    assert_eq!(deviated.len(), 1, "{replans:?}");
    let t = time(deviated[0]);
    assert!((0.6..=0.66).contains(&t), "re-planned at {t} s");
    // The new plan's prediction: the ball at 0.2 m/s, for 0.5 s past the sighting that
    // re-planned (0.1 m of travel: faster than `slow_obstacle_m_s`), held there after.
    let plan = core.plan().expect("a plan");
    let later = plan.predicted_position("ball", t + 0.3).expect("known");
    assert!(
        (later[1] - (0.8 - 0.2 * (t + 0.3 - 0.5))).abs() < 1e-9,
        "{later:?}"
    );
    let held = 0.8 - 0.2 * (t + 0.5 - 0.5);
    for at in [t + 0.6, plan.end_s()] {
        let p = plan.predicted_position("ball", at).expect("known");
        assert!((p[1] - held).abs() < 1e-9, "at {at}: {p:?}, held at {held}");
    }
}

/// A fast obstacle (1 m/s; faster than `slow_obstacle_m_s`, so predicted to travel
/// `fast_obstacle_travel_m` = 0.1 m and be held there) re-plans when it has gone more than
/// 2 cm past that prediction, not at every state: between the sighting and the plan's
/// first knot (the lead) the prediction runs from the sighting itself. (It used to be the
/// first knot's position extended backwards: the held point, 10 cm from the sighting, so
/// the obstacle "deviated" at once and every state re-planned, 0.1 s of plans thrown away
/// a state at a time.)
#[test]
fn a_fast_obstacle_replans_when_it_leaves_its_prediction_not_every_state() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(100.0), true);
    let dashing = |tick: u64| vec![ball("ball", [0.0, 1.2 - 1.0 * time(tick), 0.3])];
    let replans = run_at_rest(&mut core, 0..144, dashing);
    let deviated = ticks_of(&replans, Trigger::ObstacleDeviated);
    assert!(!deviated.is_empty(), "{replans:?}");
    // Each plan's prediction holds the ball 0.1 m on; it is 2 cm past that 0.12 s after
    // the sighting, shown by the first snapshot after (every 12 ticks): at most one
    // re-plan per 0.1 s.
    for pair in deviated.windows(2) {
        assert!(pair[1] - pair[0] >= 24, "re-planned at ticks {deviated:?}");
    }
    assert!(
        deviated.len() <= 6,
        "{} re-plans: {deviated:?}",
        deviated.len()
    );
}

/// An obstacle appearing re-plans at the snapshot that shows it; one going, too.
#[test]
fn an_obstacle_appearing_or_going_replans() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(100.0), true);
    let obstacles = |tick: u64| {
        let mut list = vec![ball("ball", [0.0, 0.8, 0.3])];
        if (30..90).contains(&tick) {
            list.push(ball("other", [0.0, -0.8, 0.3]));
        }
        list
    };
    let replans = run_at_rest(&mut core, 0..120, obstacles);
    // Snapshots every 12 ticks: the first showing "other" is tick 36, the first without
    // it again tick 96.
    assert_eq!(
        replans,
        vec![
            (0, Trigger::NoPlan),
            (36, Trigger::ObstaclesChanged),
            (96, Trigger::ObstaclesChanged),
        ]
    );
}

/// Follows the circle: the arm on the newest plan already started, every state sampled
/// from it. Returns the plans published, in order.
fn follow(
    core: &mut HybridCore,
    ticks: u64,
    obstacles: &[ObstacleState],
) -> Vec<PlannedTrajectory> {
    let mut plans: Vec<PlannedTrajectory> = Vec::new();
    for tick in 0..ticks {
        let t = time(tick);
        let (q, qd) = plans
            .iter()
            .rev()
            .find_map(|p| (p.start_time_s <= t).then(|| p.sample(t)).flatten())
            .unwrap_or((PANDA_READY.to_vec(), vec![0.0; 7]));
        let out = step(core, &state_at(tick, q, qd), obstacles);
        if let Some(plan) = out.trajectory {
            plans.push(plan);
        }
    }
    plans
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// The hand-over: while the arm follows the plans, every new plan starts on the old
/// plan's grid, at a knot at least the lead ahead of the state it was made from, with
/// the old plan's position (1e-9 rad) and velocity (1e-6 rad/s) there, as the receiver
/// samples both (cubic Hermite between knots). Sequences count up from 1.
#[test]
fn a_new_plan_joins_the_old_one_without_a_jump() {
    let mut core = HybridCore::new(Robot::panda(), circle(), settings(0.25), true);
    let plans = follow(&mut core, 480, &[ball("ball", [0.6, 0.0, 0.5])]);
    assert!(plans.len() >= 7, "{} plans", plans.len());
    for (i, pair) in plans.windows(2).enumerate() {
        let (old, new) = (&pair[0], &pair[1]);
        assert_eq!(new.sequence, old.sequence + 1);
        assert_eq!(plans[0].sequence, 1);
        let made_at = time(new.planned_at_tick);
        assert!(
            new.start_time_s >= made_at + 0.1 - 1e-9,
            "plan {i}: starts too soon"
        );
        let knots = (new.start_time_s - old.start_time_s) / old.dt_s;
        assert!(
            (knots - knots.round()).abs() < 1e-6,
            "plan {i}: off the old grid"
        );
        let (q, qd) = old.sample(new.start_time_s).expect("inside the old plan");
        let dq = max_abs_diff(&q, &new.positions[0]);
        let dv = max_abs_diff(&qd, &new.velocities[0]);
        assert!(dq <= 1e-9, "plan {i}: position jump {dq}");
        assert!(dv <= 1e-6, "plan {i}: velocity jump {dv}");
        // And as the receiver samples the new one there.
        let (q1, qd1) = new.sample(new.start_time_s).expect("its start");
        assert!(max_abs_diff(&q, &q1) <= 1e-9 && max_abs_diff(&qd, &qd1) <= 1e-6);
    }
}

/// The published knots' velocities are the spline's: the receiver's Hermite between
/// the knots is the playback spline itself (1e-9 rad, 1e-7 rad/s) at every tick.
#[test]
fn the_published_plan_is_the_spline() {
    let mut core = HybridCore::new(Robot::panda(), circle(), settings(0.25), true);
    follow(&mut core, 120, &[ball("ball", [0.6, 0.0, 0.5])]);
    let plan = core.plan().expect("a plan");
    let published = plan.trajectory();
    let mut t = published.start_time_s;
    while t <= published.end_time_s() - 1e-6 {
        let (q, qd) = published.sample(t).expect("inside");
        let (sq, sqd) = plan.sample(t);
        assert!(max_abs_diff(&q, &sq) <= 1e-9, "position at {t}");
        assert!(max_abs_diff(&qd, &sqd) <= 1e-7, "velocity at {t}");
        t += 1.0 / RATE_HZ;
    }
}

/// An arm off the plan (held 0.1 rad away on joint 1, moving at 0.2 rad/s) is planned
/// from where it is: the new plan starts a lead after now, at the measured position
/// moved on at the measured velocity, with that velocity.
#[test]
fn an_arm_off_the_plan_is_planned_from_where_it_will_be() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.25), true);
    run_at_rest(&mut core, 0..59, far_ball);
    let mut q = PANDA_READY.to_vec();
    q[0] += 0.1;
    let mut qd = vec![0.0; 7];
    qd[0] = 0.2;
    let out = step(
        &mut core,
        &state_at(60, q.clone(), qd.clone()),
        &far_ball(60),
    );
    assert_eq!(core.last_trigger(), Some(Trigger::Period));
    let plan = out.trajectory.expect("re-planned");
    assert!((plan.start_time_s - (time(60) + 0.1)).abs() < 1e-12);
    let mut expected = q;
    expected[0] += 0.2 * 0.1;
    assert!(max_abs_diff(&plan.positions[0], &expected) < 1e-12);
    assert!(max_abs_diff(&plan.velocities[0], &qd) < 1e-12);
}

/// Lockstep against realtime: the same inputs give the same plans. Synchronous, the
/// plan comes with the status of the state that made it; as a job, the status goes out
/// at once ("planning" while there is no plan) and the plan when the job is handed back;
/// one job at a time.
#[test]
fn lockstep_plans_inside_the_call_and_realtime_hands_out_a_job() {
    let mut sync = HybridCore::new(Robot::panda(), circle(), settings(0.25), true);
    let mut jobs = HybridCore::new(Robot::panda(), circle(), settings(0.25), false);
    let obstacles = vec![ball("ball", [0.6, 0.0, 0.5])];
    let robot = Robot::panda();
    for tick in 0..130 {
        let s = rest(tick);
        let a = match sync.state(&s) {
            HybridAnswer::Publish(o) => o,
            HybridAnswer::NeedSnapshot => sync
                .snapshot(Some(&world(tick, obstacles.clone())))
                .expect("waits"),
        };
        let b = match jobs.state(&s) {
            HybridAnswer::Publish(o) => o,
            HybridAnswer::NeedSnapshot => jobs
                .snapshot(Some(&world(tick, obstacles.clone())))
                .expect("waits"),
        };
        assert!(a.job.is_none(), "synchronous: no job");
        assert!(
            b.trajectory.is_none(),
            "realtime: the plan comes with the job's result"
        );
        assert_eq!(a.trajectory.is_some(), b.job.is_some(), "tick {tick}");
        if tick == 0 {
            assert_eq!(a.status.expect("status").condition, NodeCondition::Nominal);
            let status = b.status.expect("status");
            assert!(
                matches!(&status.condition, NodeCondition::Fallback { detail } if detail.contains("planning")),
                "{:?}",
                status.condition
            );
        }
        if let Some(job) = b.job {
            // One at a time: the next state, with the job out, starts none.
            assert!(jobs.is_planning());
            let result = job.run(&robot);
            let plan = jobs.planned(result).expect("taken");
            assert_eq!(Some(plan), a.trajectory);
        }
    }
    assert!(sync.replans() >= 3);
    assert_eq!(sync.replans(), jobs.replans());
}

/// Feeds `s` to a realtime core, answering a snapshot request with `obstacles`; the
/// output (its job not run).
fn feed(core: &mut HybridCore, s: &JointState, obstacles: &[ObstacleState]) -> HybridOutput {
    match core.state(s) {
        HybridAnswer::NeedSnapshot => core.snapshot(Some(&world(s.tick, obstacles.to_vec()))),
        HybridAnswer::Publish(o) => Some(o),
    }
    .expect("an output")
}

/// In realtime a second job is not handed out while one runs. A result that comes back
/// after its plan was to start is dropped while a plan stands (re-planned at the next
/// state, with twice the lead), and taken when there is none (a late plan beats none);
/// results in time ease the lead back towards `lead_s`.
#[test]
fn realtime_runs_one_job_at_a_time_and_handles_late_results() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.05), false);
    let obstacles = far_ball(0);
    let robot = Robot::panda();
    let job = feed(&mut core, &rest(0), &obstacles)
        .job
        .expect("the first plan");
    // While it runs: states, snapshots and periods pass, but no second job.
    for tick in 1..40 {
        let out = feed(&mut core, &rest(tick), &obstacles);
        assert!(out.job.is_none(), "tick {tick}");
        assert!(out.status.is_some());
    }
    // Its plan started at 0.1 s (tick 24): late now (tick 39), but there is no other.
    let first = core
        .planned(job.run(&robot))
        .expect("taken: no plan before it");
    assert_eq!(first.sequence, 1);
    assert!(
        (core.lead_s() - 0.2).abs() < 1e-12,
        "lead {}",
        core.lead_s()
    );
    // The next re-plan (the period passed) starts at least 0.2 s ahead; held back past
    // its start, it is dropped and the first plan stands.
    let job = feed(&mut core, &rest(40), &obstacles)
        .job
        .expect("a re-plan");
    assert!(job.start.time_s >= rest(40).sim_time_s + 0.2 - 1e-9);
    for tick in 41..100 {
        feed(&mut core, &rest(tick), &obstacles);
    }
    assert!(core.planned(job.run(&robot)).is_none());
    assert_eq!(
        core.plan()
            .expect("the first plan stands")
            .trajectory()
            .sequence,
        1
    );
    assert_eq!(core.replans(), 2);
    // The next state re-plans at once, with twice the lead again.
    let out = feed(&mut core, &rest(100), &obstacles);
    assert_eq!(core.last_trigger(), Some(Trigger::Retry));
    let status = out.status.expect("status");
    assert!(
        matches!(&status.condition, NodeCondition::Fallback { detail } if detail.contains("after its plan was to start")),
        "{:?}",
        status.condition
    );
    let job = out.job.expect("a job");
    assert!(job.start.time_s >= rest(100).sim_time_s + 0.4 - 1e-9);
    // In time: taken, the lead eased back by a tenth.
    let plan = core.planned(job.run(&robot)).expect("in time");
    assert_eq!(plan.sequence, 2);
    assert!(
        (core.lead_s() - 0.36).abs() < 1e-12,
        "lead {}",
        core.lead_s()
    );
}

fn hybrid_config(mode: TimeMode) -> Config {
    let mut config = Config::default();
    config.sim.mode = mode;
    config.optimizer.hybrid_task = Some(hold());
    config.optimizer.hybrid = HybridConfig {
        horizon_s: 1.2,
        cold_iterations: 5,
        iterations: 1,
        min_remaining_s: 0.5,
        ..HybridConfig::default()
    };
    config
}

/// Feeds `inbound` to the optimizer core, answering a snapshot request with a far ball.
fn handle(core: &mut OptimizerCore<u32>, inbound: Inbound<u32>) -> Output<u32> {
    let tick = match &inbound {
        Inbound::State(s) => s.tick,
        _ => 0,
    };
    match core.handle(inbound) {
        Output::NeedSnapshot => core.snapshot(Some(&world(tick, far_ball(tick)))),
        other => other,
    }
}

fn status_of(output: &Output<u32>) -> Option<&NodeStatus> {
    match output {
        Output::Hybrid(out) => out.status.as_ref(),
        Output::Status(s) => Some(s),
        _ => None,
    }
}

/// Through the optimizer core in lockstep: every state gets exactly one status, its
/// tick (a repeated tick the same status again), `replans` cumulative; never a target
/// (no `Output::Tick`): the hybrid's planner does not command the arm.
#[test]
fn every_state_gets_one_status_and_never_a_target() {
    let mut core = OptimizerCore::<u32>::new(Robot::panda(), &hybrid_config(TimeMode::Lockstep));
    let mut last_replans = 0;
    let mut plans = 0;
    for tick in 0..150 {
        let out = handle(&mut core, Inbound::State(rest(tick)));
        assert!(!matches!(out, Output::Tick(_)), "tick {tick}: a target");
        if let Output::Hybrid(h) = &out {
            plans += usize::from(h.trajectory.is_some());
            assert!(h.job.is_none(), "lockstep: no job");
        }
        let status = status_of(&out).expect("a status").clone();
        assert_eq!(status.tick, tick);
        assert!(status.replans >= last_replans);
        last_replans = status.replans;
        if tick == 100 {
            // A repeat: the same status, nothing else.
            let again = handle(&mut core, Inbound::State(rest(tick)));
            match again {
                Output::Hybrid(h) => {
                    assert!(h.trajectory.is_none() && h.job.is_none());
                    assert_eq!(h.status, Some(status));
                }
                other => panic!("{other:?}"),
            }
        }
    }
    assert!(plans >= 3);
    assert_eq!(last_replans as usize, plans);
}

/// The sim's loss drops the plan and any job running: an `Idle` status, no plan; the
/// result of a job made before it is dropped; the next sim's first state plans from
/// scratch (a fresh snapshot), the sequence going on. A tick going backwards (a reset)
/// drops the plan too.
#[test]
fn the_plan_is_dropped_on_sim_loss_and_reset() {
    let mut core = OptimizerCore::<u32>::new(Robot::panda(), &hybrid_config(TimeMode::Realtime));
    let robot = Robot::panda();
    let out = handle(&mut core, Inbound::State(rest(0)));
    let Output::Hybrid(HybridOutput { job: Some(job), .. }) = out else {
        panic!("a job: {out:?}")
    };
    let result = job.clone().run(&robot);
    match handle(&mut core, Inbound::Planned(Box::new(result))) {
        Output::Hybrid(h) => assert_eq!(h.trajectory.expect("a plan").sequence, 1),
        other => panic!("{other:?}"),
    }
    assert!(core.hybrid().expect("hybrid").plan().is_some());
    // Loss.
    let lost = handle(&mut core, Inbound::SimLost);
    assert!(matches!(
        status_of(&lost).map(|s| &s.condition),
        Some(NodeCondition::Idle { .. })
    ));
    assert!(core.hybrid().expect("hybrid").plan().is_none());
    // A job from before the loss comes back: dropped.
    let stale = job.run(&robot);
    assert!(matches!(
        handle(&mut core, Inbound::Planned(Box::new(stale))),
        Output::Nothing
    ));
    // A new sim: asks for the world, plans from scratch, sequence 2.
    assert!(matches!(
        core.handle(Inbound::State(rest(0))),
        Output::NeedSnapshot
    ));
    let out = core.snapshot(Some(&world(0, far_ball(0))));
    let Output::Hybrid(HybridOutput { job: Some(job), .. }) = out else {
        panic!("a job: {out:?}")
    };
    match handle(&mut core, Inbound::Planned(Box::new(job.run(&robot)))) {
        Output::Hybrid(h) => assert_eq!(h.trajectory.expect("a plan").sequence, 2),
        other => panic!("{other:?}"),
    }
    // Ticks on, then back: the plan is dropped, the state re-planned from scratch.
    for tick in 1..30 {
        if let Output::Hybrid(HybridOutput { job: Some(job), .. }) =
            handle(&mut core, Inbound::State(rest(tick)))
        {
            handle(&mut core, Inbound::Planned(Box::new(job.run(&robot))));
        }
    }
    assert!(core.hybrid().expect("hybrid").plan().is_some());
    let back = handle(&mut core, Inbound::State(rest(5)));
    assert!(core.hybrid().expect("hybrid").plan().is_none());
    match back {
        Output::Hybrid(h) => {
            assert!(h.job.is_some(), "re-planned from scratch");
            assert_eq!(h.status.expect("status").tick, 5);
        }
        other => panic!("{other:?}"),
    }
}

/// A state that does not fit the robot gets a `Fallback` status naming the lengths and
/// no plan.
#[test]
fn a_state_that_does_not_fit_the_robot_gets_a_fallback_status() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.25), true);
    let mut bad = rest(0);
    bad.qd.pop();
    let HybridAnswer::Publish(out) = core.state(&bad) else {
        panic!("no snapshot for a bad state")
    };
    assert!(out.trajectory.is_none() && out.job.is_none());
    assert!(matches!(
        &out.status.expect("status").condition,
        NodeCondition::Fallback { detail } if detail.contains("7 positions and 6 velocities")
    ));
}

/// The prediction a plan takes: an obstacle sensed at 0.1 m/s moves on at that velocity
/// over the whole plan; one at 1 m/s (faster than `slow_obstacle_m_s`, 0.3) only 5 cm
/// further than where it was last seen (`fast_obstacle_travel_m`), then held; a static
/// one stays.
#[test]
fn a_slow_obstacle_is_predicted_over_the_plan_and_a_fast_one_only_a_little_further() {
    use zenarm_optimizer::hybrid_plan::Sensing;
    use zenarm_optimizer::sensed::SensedObstacles;
    let mut sensed = SensedObstacles::new();
    let at = |t: f64| {
        vec![
            ball("fast", [0.0, 1.0 * t, 0.0]),
            ball("slow", [0.1 * t, 0.0, 0.0]),
            ball("still", [0.0, 0.0, 1.0]),
        ]
    };
    sensed.observe(1.0, &at(1.0));
    sensed.observe(1.05, &at(1.05));
    let sensing = Sensing {
        obstacles: &sensed,
        seen_s: 1.05,
    };
    let path = sensing.path(1.2, 0.1, 30, 0.3, 0.05);
    assert_eq!(path.len(), 31);
    for (k, poses) in path.iter().enumerate() {
        let t = 1.2 + k as f64 * 0.1;
        let p = |o: usize| {
            let v = poses[o].translation;
            [v.x, v.y, v.z]
        };
        assert!(
            (p(0)[1] - (1.05 + 0.05)).abs() < 1e-9,
            "fast at {t}: {:?}",
            p(0)
        );
        assert!((p(1)[0] - 0.1 * t).abs() < 1e-9, "slow at {t}: {:?}", p(1));
        assert!((p(2)[2] - 1.0).abs() < 1e-12);
    }
}

/// A plan that cannot keep the safety distance (a ball on the flange, where the task
/// holds it) is still published, `Infeasible`, and the status says `Degraded` with the
/// reason (not `Fallback`: there is a plan to follow).
#[test]
fn an_infeasible_plan_is_published_and_reported_degraded() {
    let mut core = HybridCore::new(Robot::panda(), hold(), settings(0.25), true);
    let out = step(&mut core, &rest(0), &[ball("ball", ready_flange())]);
    let plan = out.trajectory.expect("published");
    assert_eq!(plan.status, zenarm_messages::SolveStatus::Infeasible);
    assert!(plan.min_clearance_m < 0.05);
    let status = out.status.expect("status");
    assert!(
        matches!(&status.condition, NodeCondition::Degraded { detail } if detail.contains("not feasible")),
        "{:?}",
        status.condition
    );
    assert_eq!(status.min_distance_m, Some(plan.min_clearance_m));
}

/// The arm as the reactive layer leaves it after a dodge, off the plan it followed by
/// 0.3 rad on joints 2 and 4 and still moving away: a warm re-plan from there joins the
/// old plan from where the arm will be, instead of failing (the previous plan at knot 1
/// was out of the trust region's reach of every knot 1 the start's acceleration rows
/// allow, so every subproblem was infeasible and the re-plan gave nothing).
#[test]
fn a_replan_from_an_arm_pushed_off_its_plan_is_solved() {
    let robot = Robot::panda();
    let s = HybridSettings::from_config(&HybridConfig::default(), &RobotConfig::default().home);
    let mut core = HybridCore::new(robot.clone(), hold(), s.clone(), true);
    step(&mut core, &rest(0), &[]);
    let previous = core.plan().expect("a first plan").clone();
    let mut q = PANDA_READY.to_vec();
    let mut qd = vec![0.0; 7];
    (q[1], qd[1]) = (q[1] + 0.3, 0.5);
    (q[3], qd[3]) = (q[3] - 0.3, -0.5);
    let sensed = SensedObstacles::new();
    let job = PlanJob::new(
        &robot,
        &s,
        &hold(),
        Sensing {
            obstacles: &sensed,
            seen_s: 1.0,
        },
        Measured {
            now_s: 1.0,
            q: &q,
            qd: &qd,
        },
        Some(&previous),
        true,
        1,
        240,
    );
    let result = job.run(&robot);
    assert!(!result.start.from_plan, "{:?}", result.start);
    assert_ne!(
        result.stats.status,
        zenarm_messages::SolveStatus::Failed,
        "{:?}",
        result.stats
    );
    let plan = result.plan.expect("a plan");
    // It starts where the arm will be (the measured state over the lead) at its speed.
    let (q0, qd0) = plan.sample(result.start.time_s);
    for j in 0..7 {
        let expected = q[j] + qd[j] * s.lead_s;
        assert!(
            (q0[j] - expected).abs() < 1e-9,
            "joint {j}: {} vs {expected}",
            q0[j]
        );
        assert!(
            (qd0[j] - qd[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            qd0[j],
            qd[j]
        );
    }
}

/// The plans pull the arm's self-motion back towards `robot.home`
/// (`posture_weight`): held at a flange position from a posture off home (joints 1
/// and 3 turned 0.3 rad against each other, the kind of self-motion a detour leaves),
/// the plan moves the joints half the way home over its 3 s (the default weight 0.03;
/// 0.1 before session 20 moved them further) while the flange stays within a
/// millimetre of the target. Without the pull nothing moves the self-motion:
/// it stays where the detour left it, near joint limits as often as not (BENCHMARKS.md,
/// session 14: the unannounced sphere's way back took 2.2 s, 0.55 s with it).
#[test]
fn a_plan_pulls_the_self_motion_back_towards_home() {
    let robot = Robot::panda();
    let home = RobotConfig::default().home;
    let mut q_off = home.clone();
    q_off[0] += 0.3;
    q_off[2] -= 0.3;
    let at = |q: &[f64]| {
        let p = robot.forward_kinematics(q).expect("fk")[robot.end_effector()].translation;
        nalgebra::Vector3::new(p.x, p.y, p.z)
    };
    let target = at(&q_off);
    let distance = |q: &[f64]| {
        q.iter()
            .zip(&home)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let last_knot = |posture_weight: f64| {
        let config = HybridConfig {
            posture_weight,
            ..HybridConfig::default()
        };
        let settings = HybridSettings::from_config(&config, &home);
        let task = Task::Hold {
            p: [target.x, target.y, target.z],
        };
        let mut core = HybridCore::new(robot.clone(), task, settings, true);
        step(&mut core, &state_at(0, q_off.clone(), vec![0.0; 7]), &[]);
        let plan = core.plan().expect("a plan").trajectory().clone();
        for (k, q) in plan.positions.iter().enumerate() {
            let e = (at(q) - target).norm();
            assert!(e < 1e-3, "weight {posture_weight}: knot {k} {e} m off");
        }
        plan.positions.last().expect("knots").clone()
    };
    let start = distance(&q_off);
    let pulled = distance(&last_knot(HybridConfig::default().posture_weight));
    let left = distance(&last_knot(0.0));
    assert!(
        pulled < 0.55 * start,
        "{pulled} rad from home, from {start}"
    );
    assert!(
        left > 0.9 * start,
        "without the pull: {left} rad, from {start}"
    );
}

/// The plans' weights: the smoother jerk weight only when a re-plan continues the last
/// plan and nothing sensed has moved faster than the slow speed of late; the agile ones
/// from a measured start, and once an obstacle has been seen fast, parked since or not.
#[test]
fn plans_are_smoother_only_in_a_slow_world_and_on_their_plan() {
    use zenarm_optimizer::hybrid_plan::plan_weights;
    use zenarm_optimizer::sensed::MarginRule;
    let s = zenarm_optimizer::HybridSettings::default();
    assert!(s.slow_world_jerk_weight > s.weights.jerk);
    let mut sensed = SensedObstacles::with_margins(MarginRule {
        slow_m_s: s.slow_obstacle_m_s,
        braking_m_s2: 0.0,
        cap_m: 0.0,
        memory_s: s.obstacle_speed_memory_s,
        growth_m_s: 0.0,
    });
    let ball = |y: f64| ObstacleState {
        id: "ball".into(),
        pose: Pose::at([0.45, y, 0.5]),
        shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
    };
    sensed.observe(0.0, &[ball(0.5)]);
    sensed.observe(0.05, &[ball(0.495)]);
    assert_eq!(
        plan_weights(&s, &sensed, true).jerk,
        s.slow_world_jerk_weight
    );
    assert_eq!(plan_weights(&s, &sensed, false), s.weights);
    // 1 m/s, then parked for 2 s.
    sensed.observe(0.1, &[ball(0.445)]);
    sensed.observe(2.1, &[ball(0.445)]);
    assert_eq!(plan_weights(&s, &sensed, true), s.weights);
}

/// Session 25: a re-plan that fails is retried cold. The arm swung off the plan and
/// fast (joint 2 0.1 rad off it at 1.5 rad/s, where the plan holds it still): every
/// subproblem of the re-plan warm-started from the plan is infeasible within its trust
/// radius (the joint cannot be stopped inside it), and the retry, warm-started from the
/// same plan, failed the same way; on the shipped dropping sphere 59 re-plans failed in
/// a row, 2.9 s without a plan. Retried from the start held (the cold iterations and
/// trust radius), it is solved.
#[test]
fn a_failed_replan_is_retried_cold_and_solved() {
    let robot = Robot::panda();
    let s = HybridSettings::from_config(&HybridConfig::default(), &RobotConfig::default().home);
    let mut core = HybridCore::new(robot, hold(), s, true);
    step(&mut core, &rest(0), &[]);
    let first_start = core.plan().expect("a first plan").start_s();
    let swung = |tick: u64| {
        let mut q = PANDA_READY.to_vec();
        let mut qd = vec![0.0; 7];
        (q[1], qd[1]) = (q[1] + 0.1, 1.5);
        state_at(tick, q, qd)
    };
    // Ticks at rest up to the period's re-plan, then the swung arm until it is done.
    let mut tick = 1;
    let failed_at = loop {
        assert!(tick < 240, "no re-plan failed");
        let before = core.replans();
        let state = if tick < 50 { rest(tick) } else { swung(tick) };
        let out = step(&mut core, &state, &[]);
        if core.replans() > before && tick >= 50 {
            let status = out.status.expect("a status");
            assert!(
                matches!(status.condition, NodeCondition::Fallback { .. }),
                "the warm re-plan is expected to fail here: {status:?}"
            );
            break tick;
        }
        tick += 1;
    };
    assert_eq!(core.plan().expect("the plan stands").start_s(), first_start);
    // The retry, with the arm as it was.
    for tick in failed_at + 1..failed_at + 60 {
        let before = core.replans();
        let out = step(&mut core, &swung(tick), &[]);
        if core.replans() > before {
            assert_eq!(core.last_trigger(), Some(Trigger::Retry));
            let status = out.status.expect("a status");
            assert!(
                !matches!(status.condition, NodeCondition::Fallback { .. }),
                "{status:?}"
            );
            let plan = core.plan().expect("a plan");
            assert!(
                plan.start_s() > first_start,
                "a new plan: {}",
                plan.start_s()
            );
            return;
        }
    }
    panic!("no retry within 0.25 s of the failure");
}
