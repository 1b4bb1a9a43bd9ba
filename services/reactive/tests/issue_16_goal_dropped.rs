//! Issue 16, item 7: the reactive node kept a FlangeGoal (`reactive/goal`) across the
//! sim's loss and across a sim reset (a tick going back), so a new run started by
//! steering the arm towards a goal given to the previous one. Expected: both drop the
//! goal, the configured task resumes, and it is said (the loss's `Idle` status; the
//! reset tick's status), checked through [`ReactiveCore`] against a second controller
//! stepped by hand towards the task.

use std::time::Duration;

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{Distances, FlangeGoal, JointState, NodeCondition, Pose, encode};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{Command, Controller, FlangeTarget, Inbound, Outputs, ReactiveCore};

const DT: f64 = 1.0 / 240.0;

fn circle() -> Task {
    Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    }
}

fn config(strategy: ReactiveStrategy) -> ReactiveConfig {
    ReactiveConfig {
        strategy,
        task: Some(circle()),
        ..ReactiveConfig::default()
    }
}

fn state(tick: u64) -> JointState {
    let robot = Robot::panda();
    let frames = robot.forward_kinematics(&PANDA_READY).expect("fk");
    JointState {
        tick,
        sim_time_s: tick as f64 * DT,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::at(frames[robot.end_effector()].translation.into()),
    }
}

fn distances(tick: u64) -> Distances {
    Distances {
        tick,
        sim_time_s: tick as f64 * DT,
        obstacles: Vec::new(),
    }
}

fn task_target(tick: u64) -> FlangeTarget {
    let t = (tick + 1) as f64 * DT;
    FlangeTarget {
        position: Vector3::from(circle().target(t)),
        velocity: Vector3::from(circle().velocity(t)),
    }
}

const GOAL: FlangeGoal = FlangeGoal {
    position: [0.3, 0.3, 0.3],
    velocity: [0.0; 3],
};

fn towards_goal() -> FlangeTarget {
    FlangeTarget {
        position: Vector3::from(GOAL.position),
        velocity: Vector3::zeros(),
    }
}

/// The state then the distances of `tick` at `now`: what the pair made the core publish.
fn feed(core: &mut ReactiveCore, tick: u64, now: Duration) -> Outputs {
    core.handle(Inbound::State(state(tick)), now);
    core.handle(Inbound::Distances(distances(tick)), now)
}

fn answered(out: &Outputs) -> (Vec<u8>, NodeCondition) {
    match &out.command {
        Some(Command::Answer { target, status }) => (target.clone(), status.condition.clone()),
        other => panic!("expected an answer, got {other:?}"),
    }
}

/// The oracle's encoded target for `tick` towards `target`.
fn oracle_step(oracle: &mut Controller, tick: u64, target: &FlangeTarget) -> Vec<u8> {
    let (t, _) = oracle
        .step(&state(tick), &distances(tick), target)
        .expect("the oracle's step");
    encode(&t)
}

/// A core given the goal at time zero, and its oracle, after ticks `0..ticks` answered
/// (each at `tick` ms) towards the goal.
fn following_the_goal(strategy: ReactiveStrategy, ticks: u64) -> (ReactiveCore, Controller) {
    let config = config(strategy);
    let mut core = ReactiveCore::new(Robot::panda(), &config, &PANDA_READY, DT);
    let mut oracle = Controller::new(Robot::panda(), &config, &PANDA_READY, DT);
    core.handle(Inbound::Goal(GOAL), Duration::ZERO);
    for tick in 0..ticks {
        let (target, _) = answered(&feed(&mut core, tick, Duration::from_millis(tick)));
        assert_eq!(target, oracle_step(&mut oracle, tick, &towards_goal()));
    }
    (core, oracle)
}

#[test]
fn the_sims_loss_drops_the_flange_goal_and_says_so() {
    for strategy in [ReactiveStrategy::Qp, ReactiveStrategy::Seed] {
        let (mut core, mut oracle) = following_the_goal(strategy, 3);
        let gone = core.handle(Inbound::SimGone, Duration::from_millis(5));
        let idle = gone.idle.expect("an idle status on the sim's loss");
        assert!(
            matches!(&idle.condition, NodeCondition::Idle { detail } if detail.contains("flange goal was dropped")),
            "{strategy:?}: {:?}",
            idle.condition
        );
        // A new sim from tick 0: the task, not the old goal.
        oracle.reset();
        let (target, _) = answered(&feed(&mut core, 0, Duration::from_millis(6)));
        assert_eq!(
            target,
            oracle_step(&mut oracle, 0, &task_target(0)),
            "{strategy:?}: the task after the sim's loss"
        );
    }
}

#[test]
fn a_sim_reset_drops_the_flange_goal_and_says_so() {
    for strategy in [ReactiveStrategy::Qp, ReactiveStrategy::Seed] {
        let (mut core, mut oracle) = following_the_goal(strategy, 5);
        // The sim is reset: tick 1 after tick 4.
        oracle.reset();
        let (target, condition) = answered(&feed(&mut core, 1, Duration::from_millis(6)));
        assert_eq!(
            target,
            oracle_step(&mut oracle, 1, &task_target(1)),
            "{strategy:?}: the task after the reset"
        );
        let detail = match &condition {
            NodeCondition::Degraded { detail } | NodeCondition::Fallback { detail } => detail,
            other => panic!("{strategy:?}: the reset tick's status says nothing: {other:?}"),
        };
        assert!(
            detail.contains("flange goal was dropped") && detail.contains("4 -> 1"),
            "{detail}"
        );
        // The next tick: the task still, and the notice is not repeated.
        let (target, condition) = answered(&feed(&mut core, 2, Duration::from_millis(7)));
        assert_eq!(target, oracle_step(&mut oracle, 2, &task_target(2)));
        assert!(
            !matches!(&condition, NodeCondition::Degraded { detail } if detail.contains("flange goal")),
            "{condition:?}"
        );
    }
}

/// A sim paused for longer than the state timeout, then reset: the core has reported
/// itself idle and forgotten its last answer, but the tick going back is still a reset
/// (before, the goal survived it and steered the new run).
#[test]
fn a_sim_reset_after_a_state_timeout_drops_the_flange_goal_too() {
    for strategy in [ReactiveStrategy::Qp, ReactiveStrategy::Seed] {
        let (mut core, mut oracle) = following_the_goal(strategy, 5);
        let late = Duration::from_millis(4) + core.state_timeout() + Duration::from_millis(1);
        let idle = core.poll(late).idle.expect("an idle status on the timeout");
        assert!(
            matches!(&idle.condition, NodeCondition::Idle { .. }),
            "{idle:?}"
        );
        // The sim is reset while the states had stopped: tick 0 after tick 4.
        oracle.reset();
        let (target, condition) = answered(&feed(&mut core, 0, late + Duration::from_millis(1)));
        assert_eq!(
            target,
            oracle_step(&mut oracle, 0, &task_target(0)),
            "{strategy:?}: the task after the reset"
        );
        assert!(
            matches!(&condition, NodeCondition::Degraded { detail } if detail.contains("flange goal was dropped") && detail.contains("4 -> 0")),
            "{strategy:?}: {condition:?}"
        );
    }
}
