//! The reactive core in hybrid mode, without Zenoh: plans (`PlannedTrajectory`) and the
//! planner's liveliness go in as scripted inputs beside the sim's states and distances,
//! and the arm moves kinematically (the next state is exactly the last target).
//!
//! Checked: the target follows the plan's position and velocity; a newer plan takes over
//! at its start time, not before; without a valid plan (none yet, the planner not alive
//! or gone, the plan stale or ended) the core answers exactly as `qp` does and says so in
//! a `Degraded` status naming the plan; and it follows again when a plan returns. The
//! oracle for the hand-over and the fallbacks is a hybrid [`Controller`] stepped by hand
//! with the plan sample the rules say (or none): the core's answer must be its encoded
//! target, byte for byte.

mod common;

use std::time::Duration;

use common::DT;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{
    JointState, JointTarget, NodeCondition, NodeStatus, PlannedTrajectory, SolveStatus, decode,
    encode,
};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{
    Command, Controller, FlangeTarget, Inbound, Outputs, PlanSample, ReactiveCore,
};

/// A joint trajectory: `(q, qd)` at sim time `t`.
type Motion = fn(f64) -> (Vec<f64>, Vec<f64>);

/// Every joint away from the ready pose and back: `q = ready + a (1 - cos w t)`, at rest at
/// t = 0 (a = 0.1 rad, w = 1 rad/s: well inside every limit).
fn swing(t: f64) -> (Vec<f64>, Vec<f64>) {
    let (a, w) = (0.1, 1.0);
    let q = PANDA_READY
        .iter()
        .map(|r| r + a * (1.0 - (w * t).cos()))
        .collect();
    let qd = PANDA_READY.iter().map(|_| a * w * (w * t).sin()).collect();
    (q, qd)
}

/// Another trajectory, the other way round (for the hand-over).
fn swing_back(t: f64) -> (Vec<f64>, Vec<f64>) {
    let (q, qd) = swing(t);
    let q = q
        .iter()
        .zip(PANDA_READY)
        .map(|(v, r)| r - 0.5 * (v - r))
        .collect();
    (q, qd.iter().map(|v| -0.5 * v).collect())
}

/// The plan `sequence`, made from the state of tick `planned_at`, knots every 0.1 s from
/// `start_s` to `end_s` sampled from `motion` (position and velocity at each knot).
fn plan(
    sequence: u64,
    planned_at: u64,
    start_s: f64,
    end_s: f64,
    motion: Motion,
) -> PlannedTrajectory {
    let dt_s = 0.1;
    let knots = ((end_s - start_s) / dt_s).round() as usize + 1;
    let (positions, velocities) = (0..knots)
        .map(|k| motion(start_s + k as f64 * dt_s))
        .unzip();
    PlannedTrajectory {
        sequence,
        planned_at_tick: planned_at,
        start_time_s: start_s,
        dt_s,
        positions,
        velocities,
        status: SolveStatus::IterationLimit,
        min_clearance_m: 1e3,
    }
}

/// `p`'s sample at `t`, inside it.
fn sample(p: &PlannedTrajectory, t: f64) -> PlanSample {
    let (q, qd) = p.sample(t).expect("inside the plan");
    PlanSample { q, qd }
}

/// The hybrid config: no task (the flange holds where it starts: the secondary term pulls
/// against the plan, weighted 0.01).
fn config() -> ReactiveConfig {
    ReactiveConfig {
        strategy: ReactiveStrategy::Hybrid,
        ..ReactiveConfig::default()
    }
}

fn ms(tick: u64) -> Duration {
    Duration::from_micros(tick * 4_167)
}

/// The core, the arm's state (kinematic) and, beside it, the oracle controller.
struct Run {
    core: ReactiveCore,
    oracle: Controller,
    robot: Robot,
    /// Where the flange was at the first state (the core's hold without a task).
    hold: Option<FlangeTarget>,
    tick: u64,
    /// The core's clock, in ticks (it runs on through a sim reset).
    clock: u64,
    q: Vec<f64>,
    qd: Vec<f64>,
}

impl Run {
    fn new(config: &ReactiveConfig) -> Self {
        let robot = Robot::panda();
        let q = PANDA_READY.to_vec();
        Self {
            core: ReactiveCore::new(robot.clone(), config, &PANDA_READY, DT),
            oracle: Controller::new(robot.clone(), config, &PANDA_READY, DT),
            hold: None,
            robot,
            tick: 0,
            clock: 0,
            q,
            qd: vec![0.0; 7],
        }
    }

    fn give(&mut self, inbound: Inbound) {
        assert_eq!(
            self.core.handle(inbound, ms(self.clock)),
            Outputs::default()
        );
    }

    /// Answers the next tick; checks the answer against the oracle stepped with
    /// `expected` (the plan sample the rules say, or none), moves the arm to the answer,
    /// and returns it with its status.
    fn tick(&mut self, expected: Option<&PlanSample>) -> (JointTarget, NodeStatus) {
        self.tick_among(expected, &[])
    }

    /// [`tick`](Self::tick) with `spheres` in the tick's distances.
    fn tick_among(
        &mut self,
        expected: Option<&PlanSample>,
        spheres: &[common::Sphere],
    ) -> (JointTarget, NodeStatus) {
        let tick = self.tick;
        let state: JointState = common::state(&self.robot, tick, &self.q, &self.qd);
        let distances = common::sphere_distances(&self.robot, tick, &self.q, spheres);
        self.give(Inbound::State(state.clone()));
        let out = self
            .core
            .handle(Inbound::Distances(distances.clone()), ms(self.clock));
        let Outputs {
            idle: None,
            command: Some(Command::Answer { target, status }),
        } = out
        else {
            panic!("tick {tick}: expected an answer, got {out:?}");
        };
        let hold = *self.hold.get_or_insert(FlangeTarget {
            position: state.flange.position.into(),
            velocity: nalgebra::Vector3::zeros(),
        });
        let (oracle, _) = self
            .oracle
            .step_with_plan(&state, &distances, &hold, expected)
            .expect("the oracle's step");
        assert_eq!(target, encode(&oracle), "tick {tick}: the core's answer");
        let target: JointTarget = decode(&target).expect("a joint target");
        self.q.clone_from(&target.q);
        self.qd = target.qd.clone().expect("velocities");
        self.tick += 1;
        self.clock += 1;
        (target, status)
    }

    /// The end of the tick about to be answered, s (its state's sim time plus a tick,
    /// as the core computes it).
    fn t_end(&self) -> f64 {
        self.tick as f64 * DT + DT
    }
}

fn no_plan(status: &NodeStatus) -> Option<&str> {
    match &status.condition {
        NodeCondition::Degraded { detail } => {
            detail.strip_prefix("no valid plan: tracking the task alone")
        }
        _ => None,
    }
}

/// With a plan, the target follows it: after a settling of 0.5 s from rest the commanded
/// position is within 0.3 mrad of the plan's at the tick's end and the commanded velocity
/// within 3 mrad/s of the plan's, on every joint, against the hold target's pull; the
/// status is Nominal throughout. A controller that ignored the plan, sampled it at the
/// tick's start or dropped the velocity feed-forward would miss by more (the plan moves
/// up to 0.1 rad/s: a tick's lag is 0.4 mrad).
#[test]
fn the_target_follows_the_plans_position_and_velocity() {
    let mut config = config();
    config.hybrid.max_plan_age_s = 10.0; // one plan for the whole run
    let mut run = Run::new(&config);
    run.give(Inbound::PlannerAlive);
    let p = plan(1, 0, 0.0, 4.0, swing);
    run.give(Inbound::Plan(p.clone()));
    let mut worst_q: f64 = 0.0;
    let mut worst_qd: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for _ in 0..(3.5 / DT) as u64 {
        let t = run.t_end();
        let (q_plan, qd_plan) = p.sample(t).expect("inside the plan");
        let expected = PlanSample {
            q: q_plan.clone(),
            qd: qd_plan.clone(),
        };
        let (target, status) = run.tick(Some(&expected));
        assert_eq!(status.condition, NodeCondition::Nominal, "at {t} s");
        let qd = target.qd.expect("velocities");
        if t >= 0.5 {
            for j in 0..7 {
                worst_q = worst_q.max((target.q[j] - q_plan[j]).abs());
                worst_qd = worst_qd.max((qd[j] - qd_plan[j]).abs());
                moved = moved.max((target.q[j] - PANDA_READY[j]).abs());
            }
        }
    }
    assert!(moved > 0.15, "the plan moved the arm: {moved} rad");
    assert!(worst_q <= 3e-4, "position off the plan by {worst_q} rad");
    assert!(
        worst_qd <= 3e-3,
        "velocity off the plan by {worst_qd} rad/s"
    );
}

/// Plan 6 arrives at 0.5 s starting at 1.0 s: plan 5 is followed until the tick whose end
/// is at 1.0 s, plan 6 from then on (the oracle is stepped with plan 5's sample before and
/// plan 6's after: a core that switched on arrival, or never, fails). Plan 5 again, late,
/// changes nothing (a core that took the last plan received would follow it). Plan 1 is a
/// planner started over: it replaces the others (here at once: it has started).
#[test]
fn a_newer_plan_takes_over_at_its_start_time() {
    let mut config = config();
    config.hybrid.max_plan_age_s = 10.0;
    let mut run = Run::new(&config);
    run.give(Inbound::PlannerAlive);
    let p5 = plan(5, 0, 0.0, 3.0, swing);
    let p6 = plan(6, 96, 1.0, 4.0, swing_back);
    let p1 = plan(1, 280, 0.0, 4.0, swing);
    run.give(Inbound::Plan(p5.clone()));
    while run.tick < 360 {
        if run.tick == 120 {
            run.give(Inbound::Plan(p6.clone()));
            run.give(Inbound::Plan(p5.clone()));
        }
        if run.tick == 300 {
            run.give(Inbound::Plan(p1.clone()));
        }
        let t = run.t_end();
        let current = match run.tick {
            300.. => &p1,
            _ if t >= 1.0 - 1e-9 => &p6,
            _ => &p5,
        };
        let (_, status) = run.tick(Some(&sample(current, t)));
        assert_eq!(status.condition, NodeCondition::Nominal);
    }
}

/// No valid plan: none yet, the planner not alive (a plan alone is not enough), the
/// planner gone (its plan forgotten, even once it is back), the plan stale, the plan
/// ended. Each time the core answers as with no plan at all (the oracle steps with
/// none) and its status is Degraded, saying it tracks the task alone and why; when a
/// valid plan comes back it follows it, Nominal again.
#[test]
fn without_a_valid_plan_it_tracks_the_task_alone_and_says_why() {
    let mut run = Run::new(&config());
    let alone = |run: &mut Run, why: &str| {
        let (_, status) = run.tick(None);
        let detail = no_plan(&status).unwrap_or_else(|| panic!("{:?}", status.condition));
        assert!(detail.contains(why), "{detail:?} should say {why:?}");
    };
    // The planner alive, no plan yet.
    run.give(Inbound::PlannerAlive);
    for _ in 0..10 {
        alone(&mut run, "no plan yet");
    }
    // The planner gone: a plan without its liveliness is not followed.
    run.give(Inbound::PlannerGone);
    let p1 = plan(1, 10, 0.05, 3.0, swing);
    run.give(Inbound::Plan(p1.clone()));
    for _ in 0..10 {
        alone(&mut run, "not alive");
    }
    // Alive: the plan it was given while the planner was away is followed.
    run.give(Inbound::PlannerAlive);
    for _ in 0..50 {
        let t = run.t_end();
        let (_, status) = run.tick(Some(&sample(&p1, t)));
        assert_eq!(status.condition, NodeCondition::Nominal);
    }
    // Gone: the plan is forgotten, and stays so when the planner is back.
    run.give(Inbound::PlannerGone);
    alone(&mut run, "not alive");
    run.give(Inbound::PlannerAlive);
    for _ in 0..10 {
        alone(&mut run, "no plan yet");
    }
    // Plans are followed while they cover the tick's end and are at most 1 s old
    // (`max_plan_age_s`), then the core says which rule failed.
    let follow_until = |run: &mut Run, p: &PlannedTrajectory, why: &str| {
        loop {
            let t = run.t_end();
            let age = t - p.planned_at_tick as f64 * DT;
            match p.sample(t) {
                Some((q, qd)) if age <= 1.0 => {
                    let (_, status) = run.tick(Some(&PlanSample { q, qd }));
                    assert_eq!(status.condition, NodeCondition::Nominal, "at {t} s");
                }
                _ => break,
            }
        }
        for _ in 0..5 {
            alone(run, why);
        }
    };
    // A plan made 0.5 s before it is followed, covering 6 s: stale 1 s after it was made.
    let made = run.tick.saturating_sub(120);
    let old = plan(2, made, 0.0, 6.0, swing);
    run.give(Inbound::Plan(old.clone()));
    follow_until(&mut run, &old, "is stale");
    // A plan that ends: followed to its last knot, then not.
    let start = run.t_end();
    let short = plan(3, run.tick, start, start + 0.3, swing);
    run.give(Inbound::Plan(short.clone()));
    follow_until(&mut run, &short, "ended");
    // A plan again: followed.
    let back = plan(4, run.tick, run.t_end(), 9.0, swing);
    run.give(Inbound::Plan(back.clone()));
    follow_nominal(&mut run, &back);
}

/// Without any plan the hybrid answers exactly as `qp` (the same bytes as a `qp`
/// controller's, tick after tick), only its status differs.
#[test]
fn without_a_plan_the_hybrid_is_the_qp() {
    let hybrid = config();
    let qp = ReactiveConfig {
        strategy: ReactiveStrategy::Qp,
        ..ReactiveConfig::default()
    };
    let mut run = Run::new(&hybrid);
    // The oracle is the qp controller.
    run.oracle = Controller::new(Robot::panda(), &qp, &PANDA_READY, DT);
    run.give(Inbound::PlannerAlive);
    // Push the arm off its hold so that the QP has something to do.
    run.q[0] += 0.05;
    for _ in 0..120 {
        let (_, status) = run.tick(None);
        assert!(no_plan(&status).is_some(), "{:?}", status.condition);
    }
}

/// A plan for another robot (wrong joint count) or from a failed solve is dropped.
#[test]
fn a_plan_that_does_not_fit_or_failed_is_dropped() {
    let mut run = Run::new(&config());
    run.give(Inbound::PlannerAlive);
    let mut short = plan(1, 0, 0.0, 3.0, swing);
    for q in short
        .positions
        .iter_mut()
        .chain(short.velocities.iter_mut())
    {
        q.truncate(6);
    }
    run.give(Inbound::Plan(short));
    let mut failed = plan(2, 0, 0.0, 3.0, swing);
    failed.status = SolveStatus::Failed;
    run.give(Inbound::Plan(failed));
    for _ in 0..5 {
        let (_, status) = run.tick(None);
        assert!(
            no_plan(&status).is_some_and(|d| d.contains("no plan yet")),
            "{:?}",
            status.condition
        );
    }
}

/// Twenty ticks following plan `p`, each answered `Nominal`.
fn follow_nominal(run: &mut Run, p: &PlannedTrajectory) {
    for _ in 0..20 {
        let t = run.t_end();
        let (_, status) = run.tick(Some(&sample(p, t)));
        assert_eq!(status.condition, NodeCondition::Nominal);
    }
}

/// The planner alive, its plan 1 (made at tick 0) followed for 20 ticks, then a sphere
/// round the flange: the dampers cannot all hold and the QP relaxes them (an escape).
/// Returns the escape's tick.
fn follow_then_escape(run: &mut Run) -> u64 {
    run.give(Inbound::PlannerAlive);
    let before = plan(1, 0, 0.0, 3.0, swing);
    run.give(Inbound::Plan(before.clone()));
    follow_nominal(run, &before);
    let frames = run.robot.forward_kinematics(&run.q).expect("fk");
    let flange = frames[run.robot.end_effector()].translation;
    let escape = run.tick;
    let t = run.t_end();
    let (_, status) = run.tick_among(Some(&sample(&before, t)), &[("ball", flange, 0.05)]);
    let NodeCondition::Degraded { detail } = &status.condition else {
        panic!("{:?}", status.condition);
    };
    assert!(detail.starts_with("dampers relaxed"), "{detail}");
    escape
}

/// Session 16: a tick whose QP relaxed its dampers (an escape: here a sphere appears
/// around the flange, inside the safety distance) moves the arm off the plans made before
/// it, which assumed an arm that followed them. Those plans are no longer followed: the
/// core tracks the task alone, naming the plan and the escape, until a plan made after
/// the escape starts. Before, the escaped arm was pulled back along the old plan's joints
/// (on the shipped dropping sphere, the flange 300 mm off the task after the escape).
#[test]
fn after_an_escape_the_plans_made_before_it_are_not_followed() {
    let mut run = Run::new(&config());
    let escape = follow_then_escape(&mut run);
    // The sphere gone again: the plan made before the escape is not followed.
    for _ in 0..10 {
        let (_, status) = run.tick(None);
        let detail = no_plan(&status).unwrap_or_else(|| panic!("{:?}", status.condition));
        assert!(
            detail.contains(&format!(
                "before an escape moved the arm off it at tick {escape}"
            )),
            "{detail}"
        );
    }
    // A plan made after the escape, from the arm where it is: followed from its start.
    let after = plan(2, run.tick, run.t_end(), 3.0, swing_back);
    run.give(Inbound::Plan(after.clone()));
    follow_nominal(&mut run, &after);
}

/// The sim paused for longer than the state timeout, then reset: the core reports itself
/// idle, and the tick going back still forgets the old run's escape and plans, so the new
/// run's plans are followed (before, the escape held off every plan planned before its
/// tick).
#[test]
fn a_reset_after_a_state_timeout_forgets_the_old_runs_escape() {
    let mut run = Run::new(&config());
    follow_then_escape(&mut run);
    // A second of silence (the state timeout is 0.5 s), then the sim starts over.
    run.clock += 240;
    let idle = run
        .core
        .poll(ms(run.clock))
        .idle
        .expect("the timeout's idle status");
    assert!(
        matches!(idle.condition, NodeCondition::Idle { .. }),
        "{idle:?}"
    );
    run.oracle.reset();
    run.hold = None;
    run.tick = 0;
    run.q = PANDA_READY.to_vec();
    run.qd = vec![0.0; 7];
    // Tick 0 of the new run: the reset forgets the plans (the task alone).
    let (_, status) = run.tick(None);
    assert!(no_plan(&status).is_some(), "{:?}", status.condition);
    // The planner's first plan of the new run, made at its tick 1.
    let fresh = plan(2, run.tick, run.t_end(), 3.0, swing);
    run.give(Inbound::Plan(fresh.clone()));
    follow_nominal(&mut run, &fresh);
}
