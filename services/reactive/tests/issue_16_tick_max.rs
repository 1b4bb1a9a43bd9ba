//! Issue 16, item 7: `tick + 1` on a JointState with tick u64::MAX panicked in debug
//! builds: the QP controller asked whether a state followed the last one with
//! `last + 1 != tick`, so a state at u64::MAX (from a bad or hostile publisher on
//! `sim/state`) followed by any other state overflowed. Expected: no panic anywhere; a
//! state at u64::MAX is answered like any other (its target carries u64::MAX), nothing
//! follows it (the next state starts the controller from the measured state), and a tick
//! going back from it is a reset.

use std::time::Duration;

use zenarm_config::scenario::Task;
use zenarm_config::{ReactiveConfig, ReactiveStrategy};
use zenarm_messages::{Distances, JointState, JointTarget, Pose, decode};
use zenarm_model::{PANDA_READY, Robot};
use zenarm_reactive::{Command, Controller, FlangeTarget, Inbound, ReactiveCore};

const DT: f64 = 1.0 / 240.0;

fn config(strategy: ReactiveStrategy) -> ReactiveConfig {
    ReactiveConfig {
        strategy,
        task: Some(Task::Circle {
            center: [0.45, 0.0, 0.5],
            radius_m: 0.15,
            omega_rad_s: 1.0,
            normal: [0.0, 0.0, 1.0],
            phase_rad: std::f64::consts::PI,
        }),
        ..ReactiveConfig::default()
    }
}

fn state(tick: u64) -> JointState {
    JointState {
        tick,
        sim_time_s: 1.0,
        q: PANDA_READY.to_vec(),
        qd: vec![0.0; 7],
        torque: vec![0.0; 7],
        flange: Pose::at([0.3, 0.0, 0.5]),
    }
}

fn distances(tick: u64) -> Distances {
    Distances {
        tick,
        sim_time_s: 1.0,
        obstacles: Vec::new(),
    }
}

/// The controllers themselves: a state at u64::MAX, then one at u64::MAX again, then 0
/// and 1: every step answers its own tick, none panics.
#[test]
fn a_controller_steps_past_tick_u64_max_without_panicking() {
    let target = FlangeTarget {
        position: [0.4, 0.1, 0.5].into(),
        velocity: [0.0; 3].into(),
    };
    for strategy in [
        ReactiveStrategy::Qp,
        ReactiveStrategy::Seed,
        ReactiveStrategy::Hybrid,
    ] {
        let mut c = Controller::new(Robot::panda(), &config(strategy), &PANDA_READY, DT);
        for tick in [u64::MAX - 1, u64::MAX, u64::MAX, 0, 1] {
            let (t, _) = c
                .step(&state(tick), &distances(tick), &target)
                .expect("a step");
            assert_eq!(t.tick, tick, "{strategy:?}");
        }
    }
}

/// Through the core: u64::MAX - 1 and u64::MAX answered, u64::MAX again repeated, then
/// tick 0 answered as a reset.
#[test]
fn the_core_answers_tick_u64_max_and_a_reset_after_it() {
    for strategy in [
        ReactiveStrategy::Qp,
        ReactiveStrategy::Seed,
        ReactiveStrategy::Hybrid,
    ] {
        let mut core = ReactiveCore::new(Robot::panda(), &config(strategy), &PANDA_READY, DT);
        let mut feed = |tick: u64, ms: u64| {
            let now = Duration::from_millis(ms);
            core.handle(Inbound::State(state(tick)), now);
            core.handle(Inbound::Distances(distances(tick)), now)
                .command
        };
        for (i, tick) in [u64::MAX - 1, u64::MAX].into_iter().enumerate() {
            let Some(Command::Answer { target, status }) = feed(tick, i as u64) else {
                panic!("{strategy:?}: tick {tick} answered");
            };
            let target: JointTarget = decode(&target).expect("a target");
            assert_eq!((target.tick, status.tick), (tick, tick), "{strategy:?}");
        }
        assert!(matches!(feed(u64::MAX, 3), Some(Command::Repeat(_))));
        let Some(Command::Answer { target, .. }) = feed(0, 4) else {
            panic!("{strategy:?}: tick 0 after u64::MAX answered");
        };
        let target: JointTarget = decode(&target).expect("a target");
        assert_eq!(target.tick, 0);
    }
}
