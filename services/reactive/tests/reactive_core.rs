//! The reactive node's logic without Zenoh ([`ReactiveCore`]), driven by scripted
//! inputs and a stepped clock: tick pairing, repeated and backward ticks, goal
//! precedence, the state timeout, the sim's loss and return, a state the model cannot
//! take.
//!
//! The oracle is a second [`Controller`] of the same strategy stepped by hand with the
//! target the rules say (and reset where they say): the core's answer must be its
//! encoded target, byte for byte, and the status its report. The arm does not move
//! between states here (the core does not care); the states' flange is the model's.

use std::time::Duration;

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{
    Distances, FlangeGoal, JointState, JointTarget, NodeCondition, NodeStatus, Pose, decode, encode,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{
    Command, Condition, Controller, FlangeTarget, Inbound, Outputs, ReactiveCore,
};

const DT: f64 = 1.0 / 240.0;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

fn front_circle() -> Task {
    Task::Circle {
        center: [0.45, 0.0, 0.5],
        radius_m: 0.15,
        omega_rad_s: 1.0,
        normal: [0.0, 0.0, 1.0],
        phase_rad: std::f64::consts::PI,
    }
}

/// Both strategies: every rule is checked under each. The QP starts over by itself on a
/// tick that does not follow the last, the seed's filter does not, so a reset the core
/// forgets shows under `seed`.
const STRATEGIES: [ReactiveStrategy; 2] = [ReactiveStrategy::Qp, ReactiveStrategy::Seed];

/// The default `[reactive]` section (state timeout 0.5 s) with `strategy` and `task`.
fn config(strategy: ReactiveStrategy, task: Option<Task>) -> ReactiveConfig {
    ReactiveConfig {
        strategy,
        task,
        ..ReactiveConfig::default()
    }
}

fn core(config: &ReactiveConfig) -> ReactiveCore {
    ReactiveCore::new(Robot::panda(), config, &PANDA_READY, DT)
}

/// The oracle: the same controller, stepped by hand.
fn reference(config: &ReactiveConfig) -> Controller {
    Controller::new(Robot::panda(), config, &PANDA_READY, DT)
}

/// The ready pose, or it with the first joint turned by `turn` rad (another flange).
fn pose(turn: f64) -> Vec<f64> {
    let mut q = PANDA_READY.to_vec();
    q[0] += turn;
    q
}

fn flange(q: &[f64]) -> [f64; 3] {
    let robot = Robot::panda();
    let frames = robot.forward_kinematics(q).expect("fk");
    frames[robot.end_effector()].translation.into()
}

fn state(tick: u64, q: &[f64]) -> JointState {
    JointState {
        tick,
        sim_time_s: tick as f64 * DT,
        q: q.to_vec(),
        qd: vec![0.0; q.len()],
        torque: vec![0.0; q.len()],
        flange: Pose::at(flange(q)),
    }
}

fn distances(tick: u64) -> Distances {
    Distances {
        tick,
        sim_time_s: tick as f64 * DT,
        obstacles: Vec::new(),
    }
}

fn task_target(task: &Task, tick: u64) -> FlangeTarget {
    let t = (tick + 1) as f64 * DT;
    FlangeTarget {
        position: Vector3::from(task.target(t)),
        velocity: Vector3::from(task.velocity(t)),
    }
}

fn still_at(position: [f64; 3]) -> FlangeTarget {
    FlangeTarget {
        position: Vector3::from(position),
        velocity: Vector3::zeros(),
    }
}

/// What the oracle says the answer to `state` towards `target` is: the encoded target
/// and the status (compute time 0: the node measures it).
fn expected(
    reference: &mut Controller,
    state: &JointState,
    target: &FlangeTarget,
) -> (Vec<u8>, NodeStatus) {
    let (joint_target, report) = reference
        .step(state, &distances(state.tick), target)
        .expect("the oracle's step");
    let condition = match report.condition {
        Condition::Nominal => NodeCondition::Nominal,
        // A relaxed QP: Degraded on the wire, with the total slack.
        Condition::Relaxed { slack_m_s, detail } => NodeCondition::Degraded {
            detail: format!("dampers relaxed by {slack_m_s:.3e} m/s in total ({detail})"),
        },
        Condition::Fallback(detail) => NodeCondition::Fallback { detail },
    };
    let mut status = NodeStatus::nominal(state.tick);
    status.condition = condition;
    status.solver_iterations = report.iterations;
    status.active_constraints = report.active_constraints;
    status.min_distance_m = report.min_distance_m;
    (encode(&joint_target), status)
}

/// Sends tick `tick`'s state (pose `q`) then its distances at `now`; the state alone
/// must publish nothing; returns what the distances made the core publish.
fn feed(core: &mut ReactiveCore, tick: u64, q: &[f64], now: Duration) -> Outputs {
    let alone = core.handle(Inbound::State(state(tick, q)), now);
    assert_eq!(alone, Outputs::default(), "tick {tick}: the state alone");
    core.handle(Inbound::Distances(distances(tick)), now)
}

/// The new answer in `out` (and no idle status), or a panic saying what came instead.
fn answer(out: Outputs) -> (Vec<u8>, NodeStatus) {
    match out {
        Outputs {
            idle: None,
            command: Some(Command::Answer { target, status }),
        } => (target, status),
        other => panic!("expected an answer, got {other:?}"),
    }
}

/// A controller that took another tick's distances, or never answered a tick whose
/// distances came before its state, would fail here: a tick is answered exactly when
/// the latest state and the latest distances carry the same tick, whichever came first,
/// and the answer is the controller's for the task at the end of that tick.
#[test]
fn a_tick_is_answered_once_its_state_and_distances_are_both_in() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let task = front_circle();
        let q = pose(0.0);

        assert_eq!(
            c.handle(Inbound::State(state(0, &q)), ms(0)),
            Outputs::default()
        );
        assert_eq!(
            c.handle(Inbound::Distances(distances(1)), ms(1)),
            Outputs::default(),
            "distances of another tick do not make a pair"
        );
        let first = answer(c.handle(Inbound::Distances(distances(0)), ms(2)));
        assert_eq!(
            first,
            expected(&mut oracle, &state(0, &q), &task_target(&task, 0))
        );

        // Distances first, then the state.
        assert_eq!(
            c.handle(Inbound::Distances(distances(1)), ms(5)),
            Outputs::default()
        );
        let second = answer(c.handle(Inbound::State(state(1, &q)), ms(6)));
        assert_eq!(
            second,
            expected(&mut oracle, &state(1, &q), &task_target(&task, 1))
        );
        assert_ne!(
            first.0, second.0,
            "the task moves: each tick its own target"
        );

        // The pair was used up: nothing more without new inputs.
        assert_eq!(c.poll(ms(7)), Outputs::default());
    }
}

/// Only the latest state and the latest distances are kept: a state superseded before
/// its distances came is never answered (answering it late would command an old pose).
#[test]
fn a_newer_state_replaces_one_still_waiting_for_its_distances() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let q = pose(0.0);

        assert_eq!(
            c.handle(Inbound::State(state(5, &q)), ms(0)),
            Outputs::default()
        );
        assert_eq!(
            c.handle(Inbound::State(state(6, &q)), ms(4)),
            Outputs::default()
        );
        assert_eq!(
            c.handle(Inbound::Distances(distances(5)), ms(5)),
            Outputs::default(),
            "tick 5's state was replaced by tick 6's"
        );
        let (target, status) = answer(c.handle(Inbound::Distances(distances(6)), ms(6)));
        assert_eq!(status.tick, 6);
        assert_eq!(
            (target, status),
            expected(&mut oracle, &state(6, &q), &task_target(&front_circle(), 6))
        );
    }
}

/// The lockstep sim republishes an unanswered tick every 100 ms. Stepping the controller
/// again on the repeat would integrate the QP's reference twice (a jump in the command)
/// and publish a second status for one tick; the repeat must get the same bytes, no
/// status, and leave the controller as it was.
#[test]
fn a_repeated_tick_gets_the_same_bytes_and_does_not_step_the_controller() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let task = front_circle();
        let q = pose(0.0);

        answer(feed(&mut c, 0, &q, ms(0)));
        expected(&mut oracle, &state(0, &q), &task_target(&task, 0));
        let (first, _) = answer(feed(&mut c, 1, &q, ms(4)));
        expected(&mut oracle, &state(1, &q), &task_target(&task, 1));

        for at in [104, 204] {
            assert_eq!(
                feed(&mut c, 1, &q, ms(at)),
                Outputs {
                    idle: None,
                    command: Some(Command::Repeat(first.clone())),
                },
                "the republished tick 1 at {at} ms"
            );
        }
        // Tick 2 is what a controller that saw ticks 0 and 1 once answers.
        assert_eq!(
            answer(feed(&mut c, 2, &q, ms(208))),
            expected(&mut oracle, &state(2, &q), &task_target(&task, 2))
        );
    }
}

/// A tick lower than the last answered one is a sim reset: the controller must start
/// over (a QP carrying the old run's reference and velocity would command a jump) and so
/// must the hold position (it would pull the arm back to where the old run began).
#[test]
fn a_tick_going_back_starts_the_controller_and_the_hold_over() {
    for strategy in STRATEGIES {
        let config = config(strategy, None);
        let mut c = core(&config);
        let before = pose(0.0);
        for tick in 0..3 {
            answer(feed(&mut c, tick, &before, ms(4 * tick)));
        }
        let after = pose(0.3);
        let restarted = answer(feed(&mut c, 0, &after, ms(20)));

        let mut oracle = reference(&config);
        let fresh = expected(&mut oracle, &state(0, &after), &still_at(flange(&after)));
        assert_eq!(restarted, fresh);
        // The check can tell: the old hold or a carried controller answer otherwise.
        let mut carried = reference(&config);
        for tick in 0..3 {
            expected(
                &mut carried,
                &state(tick, &before),
                &still_at(flange(&before)),
            );
        }
        let stale = expected(&mut carried, &state(0, &after), &still_at(flange(&before)));
        assert_ne!(restarted.0, stale.0);
    }
}

/// Goal precedence: a FlangeGoal replaces the configured task from the next tick on and
/// stays until the next goal; the sim's loss drops it (issue 16: a goal belongs to the
/// sim it was given for), and the new sim's first tick follows the task again. A node
/// that went back to the task between goals, or kept the goal across the sim's loss,
/// would fail here (the reset case: `issue_16_goal_dropped.rs`).
#[test]
fn a_flange_goal_replaces_the_task_until_the_next_goal() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let task = front_circle();
        let q = pose(0.0);
        let goal = |position| FlangeGoal {
            position,
            velocity: [0.0, 0.01, 0.0],
        };
        let towards = |g: &FlangeGoal| FlangeTarget {
            position: Vector3::from(g.position),
            velocity: Vector3::from(g.velocity),
        };
        let (g1, g2) = (goal([0.45, 0.15, 0.45]), goal([0.4, -0.1, 0.55]));

        assert_eq!(
            answer(feed(&mut c, 0, &q, ms(0))),
            expected(&mut oracle, &state(0, &q), &task_target(&task, 0))
        );
        assert_eq!(
            c.handle(Inbound::Goal(g1), ms(1)),
            Outputs::default(),
            "a goal alone publishes nothing"
        );
        for tick in 1..3 {
            assert_eq!(
                answer(feed(&mut c, tick, &q, ms(4 * tick))),
                expected(&mut oracle, &state(tick, &q), &towards(&g1)),
                "tick {tick} follows the first goal"
            );
        }
        c.handle(Inbound::Goal(g2), ms(9));
        assert_eq!(
            answer(feed(&mut c, 3, &q, ms(12))),
            expected(&mut oracle, &state(3, &q), &towards(&g2))
        );

        // The sim goes and a new one starts at tick 0: the task again.
        c.handle(Inbound::SimGone, ms(14));
        oracle.reset();
        assert_eq!(
            answer(feed(&mut c, 0, &q, ms(16))),
            expected(&mut oracle, &state(0, &q), &task_target(&task, 0))
        );
    }
}

/// Without a goal or a task the flange holds where the first state put it, not where
/// each new state is (which would let it drift with every disturbance).
#[test]
fn without_goal_or_task_the_flange_holds_where_it_first_was() {
    for strategy in STRATEGIES {
        let config = config(strategy, None);
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let (first, pushed) = (pose(0.0), pose(0.05));
        let hold = still_at(flange(&first));

        assert_eq!(
            answer(feed(&mut c, 0, &first, ms(0))),
            expected(&mut oracle, &state(0, &first), &hold)
        );
        assert_eq!(
            answer(feed(&mut c, 1, &pushed, ms(4))),
            expected(&mut oracle, &state(1, &pushed), &hold),
            "the hold stays at the first state's flange"
        );
    }
}

/// No JointState for longer than `state_timeout_s` (0.5 s by default, by the clock
/// passed in; distances and goals do not count): one `Idle` status naming the pending
/// state's tick, the controller and the last answer forgotten, answers resumed with the
/// next state. A node that never noticed, reported every poll, or kept repeating the old
/// answer afterwards would fail here.
#[test]
fn no_state_for_longer_than_the_timeout_is_reported_idle_once() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        assert_eq!(c.state_timeout(), ms(500));
        let task = front_circle();
        let q = pose(0.0);
        let timed_out =
            |tick| NodeStatus::idle(tick, "no joint state for 0.5 s: is the sim running?");

        let (first, _) = answer(feed(&mut c, 0, &q, ms(0)));
        for tick in 1..3 {
            answer(feed(&mut c, tick, &q, ms(4 * tick)));
        }
        // Tick 3's state, then only distances of other ticks and a goal.
        assert_eq!(
            c.handle(Inbound::State(state(3, &q)), ms(100)),
            Outputs::default()
        );
        assert_eq!(
            c.handle(Inbound::Distances(distances(0)), ms(300)),
            Outputs::default()
        );
        let goal = FlangeGoal {
            position: task.target(0.0),
            velocity: [0.0; 3],
        };
        assert_eq!(c.handle(Inbound::Goal(goal), ms(400)), Outputs::default());
        assert_eq!(
            c.poll(ms(600)),
            Outputs::default(),
            "0.5 s exactly is not over"
        );
        assert_eq!(
            c.handle(Inbound::Distances(distances(4)), ms(601)),
            Outputs {
                idle: Some(timed_out(3)),
                command: None,
            }
        );
        assert_eq!(c.poll(ms(700)), Outputs::default(), "reported once");
        assert_eq!(c.poll(ms(5_000)), Outputs::default(), "reported once");

        // The states come back with the last tick answered: a fresh answer (towards the
        // goal), not the old one repeated nor one from a controller carried over the gap.
        let mut oracle = reference(&config);
        let resumed = answer(feed(&mut c, 2, &q, ms(5_100)));
        assert_eq!(
            resumed,
            expected(&mut oracle, &state(2, &q), &still_at(goal.position))
        );
        assert_ne!(resumed.0, first, "the goal came during the gap");

        // Answering ended the idle spell: the next gap is reported again.
        assert_eq!(
            c.poll(ms(5_601)),
            Outputs {
                idle: Some(timed_out(0)),
                command: None,
            },
            "no state pending: tick 0"
        );
    }
}

/// The clock starts when the node does: with no state at all, the timeout is reported
/// 0.5 s after the start.
#[test]
fn a_sim_that_never_publishes_is_reported_after_the_timeout() {
    for strategy in STRATEGIES {
        let mut c = core(&config(strategy, None));
        assert_eq!(c.poll(ms(500)), Outputs::default());
        assert_eq!(
            c.poll(ms(501)).idle,
            Some(NodeStatus::idle(
                0,
                "no joint state for 0.5 s: is the sim running?"
            ))
        );
    }
}

/// The sim's liveliness token goes away: an `Idle` status at once (each time), the
/// pending state dropped (its distances then answer nothing), and the next sim, whose
/// ticks start over, answered afresh: no repeat of the old tick 0, a new hold, a reset
/// controller. Its appearance publishes nothing.
#[test]
fn losing_the_sim_reports_idle_and_the_next_sim_starts_afresh() {
    for strategy in STRATEGIES {
        let config = config(strategy, None);
        let mut c = core(&config);
        let old = pose(0.0);
        let gone = Outputs {
            idle: Some(NodeStatus::idle(
                0,
                "the sim is gone (its liveliness token was dropped)",
            )),
            command: None,
        };
        // The old sim dies right after its first tick: the new sim's tick 0 is not a
        // repeat of it.
        answer(feed(&mut c, 0, &old, ms(0)));
        assert_eq!(
            c.handle(Inbound::State(state(1, &old)), ms(4)),
            Outputs::default()
        );
        assert_eq!(c.handle(Inbound::SimGone, ms(9)), gone);
        assert_eq!(
            c.handle(Inbound::Distances(distances(1)), ms(10)),
            Outputs::default(),
            "the old sim's pending state was dropped"
        );
        assert_eq!(c.handle(Inbound::SimGone, ms(11)), gone, "said each time");
        assert_eq!(
            c.poll(ms(2_000)),
            Outputs::default(),
            "already idle: no timeout status on top"
        );
        assert_eq!(c.handle(Inbound::SimAlive, ms(2_100)), Outputs::default());

        let new = pose(-0.2);
        let mut oracle = reference(&config);
        assert_eq!(
            answer(feed(&mut c, 0, &new, ms(2_200))),
            expected(&mut oracle, &state(0, &new), &still_at(flange(&new)))
        );
    }
}

/// A state the model cannot take (wrong joint count) is skipped: nothing published, and
/// the next good tick is answered as if it had not come.
#[test]
fn a_state_the_model_cannot_take_is_skipped() {
    for strategy in STRATEGIES {
        let config = config(strategy, Some(front_circle()));
        let mut c = core(&config);
        let mut oracle = reference(&config);
        let q = pose(0.0);
        let bad = JointState {
            q: vec![0.0; 3],
            ..state(0, &q)
        };
        c.handle(Inbound::State(bad), ms(0));
        assert_eq!(
            c.handle(Inbound::Distances(distances(0)), ms(0)),
            Outputs::default()
        );
        assert_eq!(
            answer(feed(&mut c, 1, &q, ms(4))),
            expected(&mut oracle, &state(1, &q), &task_target(&front_circle(), 1))
        );
    }
}

/// The configured strategy is the one answering (a core that always built the QP would
/// fail here): the QP sends a velocity feed-forward, the seed a position alone.
#[test]
fn the_configured_strategy_answers() {
    for (strategy, sends_velocity) in [
        (ReactiveStrategy::Qp, true),
        (ReactiveStrategy::Seed, false),
    ] {
        let mut c = core(&config(strategy, Some(front_circle())));
        assert_eq!(c.strategy(), strategy);
        let (bytes, _) = answer(feed(&mut c, 0, &pose(0.0), ms(0)));
        let target: JointTarget = decode(&bytes).expect("a joint target");
        assert_eq!(
            (target.tick, target.qd.is_some()),
            (0, sends_velocity),
            "{strategy:?}"
        );
    }
}
