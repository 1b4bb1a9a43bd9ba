//! The collector: files what the run's subscriptions deliver (states, distances, events,
//! the sim's, the controller's and the planner's statuses) into the [`RunRecord`], and
//! says which tick is ready to be answered.
//!
//! A tick is ready when its state and its distances are both in and every earlier tick
//! has been answered; a repeated message of a tick keeps the first, and one of a tick
//! already answered is dropped. Statuses keep one figure per tick. The planner is the
//! optimizer node of a planning strategy; for `mpc` and `sqp` it is also the controller
//! (one `status/<strategy>` stream, [`Planner::IsController`]).

use std::collections::BTreeMap;

use zenarm_messages::{Distances, JointState, NodeCondition, NodeStatus, SimEvent, SimEventKind};

use super::metrics::RunRecord;

/// A message the runner received.
pub enum Seen {
    /// The sim's state of a tick.
    State(JointState),
    /// The sim's distances of a tick.
    Distances(Distances),
    /// A sim event.
    Event(SimEvent),
    /// The sim's status of a step.
    SimStatus(NodeStatus),
    /// The controller node's status of an answer.
    ControllerStatus(NodeStatus),
    /// The planner node's status, when it is not the controller (the hybrid's planner).
    PlannerStatus(NodeStatus),
}

/// Where the planner's statuses come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Planner {
    /// The strategy has no planner node.
    None,
    /// The controller node is the planner (`mpc`, `sqp`): its statuses count for both.
    IsController,
    /// A node of its own ([`Seen::PlannerStatus`]).
    Separate,
}

/// Everything received so far, sorted into the run's record.
pub struct Collector {
    last_tick: u64,
    expected: u64,
    states: BTreeMap<u64, JointState>,
    distances: BTreeMap<u64, Distances>,
    statuses: Statuses,
    planner: Planner,
    record: RunRecord,
}

impl Collector {
    /// A collector for ticks 0..=`last_tick` at tick period `dt` (s), the planner's
    /// statuses from `planner`.
    pub fn new(dt: f64, last_tick: u64, planner: Planner) -> Self {
        Self {
            last_tick,
            expected: 0,
            states: BTreeMap::new(),
            distances: BTreeMap::new(),
            statuses: Statuses::default(),
            planner,
            record: RunRecord {
                dt_s: dt,
                ..RunRecord::default()
            },
        }
    }

    /// The next tick to answer.
    pub fn expected(&self) -> u64 {
        self.expected
    }

    /// Whether every tick up to the last is in.
    pub fn done(&self) -> bool {
        self.expected > self.last_tick
    }

    /// Files one received message.
    pub fn take(&mut self, seen: Seen) {
        // Statuses are kept for the run's ticks only: the sim's of the steps to 1..=T,
        // the controller's and the planner's answers to 0..T-1 (nodes that run on after
        // the last tick, as in a lockstep run with nothing for the runner to answer,
        // publish more until they are stopped).
        match seen {
            Seen::SimStatus(s) if (1..=self.last_tick).contains(&s.tick) => self.statuses.sim(s),
            Seen::ControllerStatus(s) if s.tick < self.last_tick => {
                if self.planner == Planner::IsController {
                    self.statuses.planner(&s);
                }
                self.statuses.controller(s);
            }
            Seen::PlannerStatus(s) if s.tick < self.last_tick => {
                if self.planner == Planner::Separate {
                    self.statuses.planner(&s);
                }
            }
            Seen::SimStatus(_) | Seen::ControllerStatus(_) | Seen::PlannerStatus(_) => {}
            Seen::State(s) if s.tick >= self.expected => {
                self.states.entry(s.tick).or_insert(s);
            }
            Seen::Distances(d) if d.tick >= self.expected => {
                self.distances.entry(d.tick).or_insert(d);
            }
            Seen::Event(e) if self.of_the_run(&e) => self.record.events.push(e),
            Seen::State(_) | Seen::Distances(_) | Seen::Event(_) => {}
        }
    }

    /// Whether a sim event is the run's: one about a command (a clamp, a rejection) is
    /// stamped with the tick the sim was at when the command came, the tick it answers,
    /// and the run's commands answer ticks 0..T-1; the others (a lockstep miss, the
    /// watchdog) are stamped with the step they came with, and the run's steps make
    /// ticks 1..=T. The answer to the last state, and its repeats while the sim waits
    /// for the runner, come after the run and may or may not reach the runner before it
    /// stops listening.
    fn of_the_run(&self, event: &SimEvent) -> bool {
        match event.kind {
            SimEventKind::CommandClamped { .. } | SimEventKind::CommandRejected { .. } => {
                event.tick < self.last_tick
            }
            _ => event.tick <= self.last_tick,
        }
    }

    /// The state and distances of the next tick to answer, when both are in (and the
    /// run is not over).
    pub fn ready(&self) -> Option<(&JointState, &Distances)> {
        if self.done() {
            return None;
        }
        match (
            self.states.get(&self.expected),
            self.distances.get(&self.expected),
        ) {
            (Some(s), Some(d)) => Some((s, d)),
            _ => None,
        }
    }

    /// Moves the ready tick's state and distances into the record and expects the next.
    pub fn advance(&mut self) {
        if let (Some(s), Some(d)) = (
            self.states.remove(&self.expected),
            self.distances.remove(&self.expected),
        ) {
            self.record.states.push(s);
            self.record.distances.push(d);
        }
        self.expected += 1;
    }

    /// Records the time the runner spent computing a command of its own, us.
    pub fn command_computed(&mut self, us: f64) {
        self.record.controller_tick_us.push(us);
    }

    /// Whether the statuses of the run's ticks are in: the sim's of every step, the
    /// controller's of `controller_ticks` answers and the planner's of as many ticks
    /// (when it has a node).
    pub fn statuses_complete(&self, controller_ticks: u64) -> bool {
        let planner_ticks = if self.planner == Planner::None {
            0
        } else {
            controller_ticks
        };
        self.statuses.sim_us.len() as u64 >= self.last_tick
            && self.statuses.controller_us.len() as u64 >= controller_ticks
            && self.statuses.planner_us.len() as u64 >= planner_ticks
    }

    /// The record, with the run's wall time (s) and the statuses' figures.
    pub fn finish(mut self, wall_time_s: f64) -> RunRecord {
        self.record.wall_time_s = wall_time_s;
        self.statuses.into_record(&mut self.record);
        self.record
    }
}

/// Per-tick statuses of the sim, the controller and the planner of the run's ticks
/// ([`Collector::take`] keeps no other), one per tick: the first of the sim's; of the
/// controller's (idle ones aside) the first one's iterations and fallback, the last one's
/// compute time; of the planner's (idle ones too) the last one's compute time, and with
/// each its cumulative re-plans and late ticks.
#[derive(Default)]
struct Statuses {
    sim_us: BTreeMap<u64, f64>,
    controller_us: BTreeMap<u64, f64>,
    iterations: BTreeMap<u64, u32>,
    fallback_ticks: usize,
    degraded_ticks: usize,
    /// The planner's compute time, re-plans and late ticks by tick.
    planner_us: BTreeMap<u64, (f64, u64, u64)>,
}

impl Statuses {
    fn sim(&mut self, s: NodeStatus) {
        self.sim_us.entry(s.tick).or_insert(s.compute_us);
    }

    fn controller(&mut self, s: NodeStatus) {
        if matches!(s.condition, NodeCondition::Idle { .. }) {
            return;
        }
        if self.controller_us.insert(s.tick, s.compute_us).is_none() {
            self.iterations.insert(s.tick, s.solver_iterations);
            if matches!(s.condition, NodeCondition::Fallback { .. }) {
                self.fallback_ticks += 1;
            }
            if matches!(s.condition, NodeCondition::Degraded { .. }) {
                self.degraded_ticks += 1;
            }
        }
    }

    fn planner(&mut self, s: &NodeStatus) {
        self.planner_us
            .insert(s.tick, (s.compute_us, s.replans, s.late_ticks));
    }

    /// Moves the figures into `record` (the planner's counters: the largest of its
    /// statuses', which are cumulative).
    fn into_record(self, record: &mut RunRecord) {
        let planner: Vec<&(f64, u64, u64)> = self.planner_us.values().collect();
        if !planner.is_empty() {
            record.planner_us = planner.iter().map(|v| v.0).collect();
            record.planner_replans = planner.iter().map(|v| v.1).max();
            record.planner_late_ticks = planner.iter().map(|v| v.2).max();
        }
        record.sim_tick_us = self.sim_us.into_values().collect();
        if !self.controller_us.is_empty() {
            record.controller_tick_us = self.controller_us.into_values().collect();
            record.solver_iterations = self.iterations.into_values().map(f64::from).collect();
            record.fallback_ticks = Some(self.fallback_ticks);
            record.degraded_ticks = Some(self.degraded_ticks);
        }
    }
}

#[cfg(test)]
mod tests {
    use zenarm_messages::Pose;

    use super::*;

    fn state(tick: u64, q: f64) -> JointState {
        JointState {
            tick,
            sim_time_s: tick as f64 / 240.0,
            q: vec![q],
            qd: vec![0.0],
            torque: vec![0.0],
            flange: Pose::at([0.0; 3]),
        }
    }

    fn distances(tick: u64) -> Distances {
        Distances {
            tick,
            sim_time_s: tick as f64 / 240.0,
            obstacles: Vec::new(),
        }
    }

    fn status(tick: u64, compute_us: f64, condition: NodeCondition) -> NodeStatus {
        NodeStatus {
            compute_us,
            solver_iterations: 3,
            condition,
            ..NodeStatus::idle(tick, "")
        }
    }

    #[test]
    fn a_tick_is_ready_once_its_state_and_distances_are_in_and_the_first_copy_wins() {
        let mut c = Collector::new(0.5, 2, Planner::None);
        c.take(Seen::State(state(0, 1.0)));
        assert!(c.ready().is_none(), "no distances yet");
        c.take(Seen::State(state(0, 2.0)));
        c.take(Seen::Distances(distances(0)));
        assert_eq!(c.ready().map(|(s, _)| s.q[0]), Some(1.0));
        c.advance();
        assert_eq!(c.expected(), 1);
        // Tick 2 before tick 1: it waits its turn; a late copy of tick 0 is dropped.
        c.take(Seen::State(state(2, 0.0)));
        c.take(Seen::Distances(distances(2)));
        assert!(c.ready().is_none());
        c.take(Seen::State(state(0, 9.0)));
        c.take(Seen::Distances(distances(1)));
        c.take(Seen::State(state(1, 0.0)));
        assert_eq!(c.ready().map(|(s, _)| s.tick), Some(1));
        c.advance();
        assert_eq!(c.ready().map(|(s, _)| s.tick), Some(2));
        c.advance();
        assert!(c.done());
        c.take(Seen::State(state(3, 0.0)));
        c.take(Seen::Distances(distances(3)));
        assert!(c.ready().is_none(), "past the last tick");
        let record = c.finish(4.0);
        let ticks: Vec<u64> = record.states.iter().map(|s| s.tick).collect();
        assert_eq!(ticks, [0, 1, 2]);
        assert_eq!(record.states[0].q, [1.0]);
        assert_eq!(record.distances.len(), 3);
        assert_eq!((record.dt_s, record.wall_time_s), (0.5, 4.0));
    }

    #[test]
    fn statuses_and_events_count_for_the_runs_ticks_only_and_fallbacks_once_a_tick() {
        let mut c = Collector::new(0.5, 2, Planner::None);
        c.command_computed(7.0);
        for tick in 0..=3 {
            c.take(Seen::SimStatus(status(
                tick,
                tick as f64,
                NodeCondition::Nominal,
            )));
        }
        c.take(Seen::SimStatus(status(1, 100.0, NodeCondition::Nominal)));
        assert!(c.statuses_complete(0));
        assert!(!c.statuses_complete(2));
        let fallback = NodeCondition::Fallback {
            detail: String::new(),
        };
        c.take(Seen::ControllerStatus(status(
            0,
            10.0,
            NodeCondition::Idle {
                detail: String::new(),
            },
        )));
        c.take(Seen::ControllerStatus(status(0, 11.0, fallback.clone())));
        c.take(Seen::ControllerStatus(status(0, 12.0, fallback)));
        c.take(Seen::ControllerStatus(status(
            2,
            14.0,
            NodeCondition::Degraded {
                detail: String::new(),
            },
        )));
        assert!(
            !c.statuses_complete(2),
            "the answer to tick 2 (the last) is not one of the run's, tick 1's is missing"
        );
        c.take(Seen::ControllerStatus(status(
            1,
            13.0,
            NodeCondition::Nominal,
        )));
        assert!(c.statuses_complete(2));
        let event = |tick, kind| {
            Seen::Event(SimEvent {
                tick,
                sim_time_s: tick as f64 * 0.5,
                kind,
            })
        };
        let miss = |tick| {
            let kind = SimEventKind::LockstepMiss {
                participant: "qp".into(),
                total: 1,
            };
            event(tick, kind)
        };
        let clamp = |tick| {
            let kind = SimEventKind::CommandClamped {
                source: "qp".into(),
                joints_mask: 1,
            };
            event(tick, kind)
        };
        // A miss of the answer to tick 1 comes with the step to 2, the last: the run's.
        c.take(miss(2));
        // The clamp of the answer to tick 1 is stamped 1: the run's; that of the answer
        // to tick 2, the last state, and of its repeats, stamped 2, are not, nor
        // anything of the step after the last tick: whether they came in before the run
        // ended is chance.
        c.take(clamp(1));
        c.take(clamp(2));
        c.take(clamp(2));
        c.take(miss(3));
        let record = c.finish(1.0);
        assert_eq!(record.sim_tick_us, [1.0, 2.0], "steps to ticks 1..=2");
        // A repeated answer's compute time replaces the first's (as before the runner was
        // split); its iterations and fallback count once.
        assert_eq!(
            record.controller_tick_us,
            [12.0, 13.0],
            "answers to ticks 0..2"
        );
        assert_eq!(record.solver_iterations, [3.0, 3.0]);
        assert_eq!(record.fallback_ticks, Some(1));
        assert_eq!(
            record.degraded_ticks,
            Some(0),
            "tick 2's answer is not the run's"
        );
        let ticks: Vec<u64> = record.events.iter().map(|e| e.tick).collect();
        assert_eq!(
            ticks,
            [2, 1],
            "the miss of the last step, the clamp of tick 1's answer"
        );
    }

    #[test]
    fn without_a_controller_the_runners_own_timings_stay() {
        let mut c = Collector::new(0.5, 1, Planner::None);
        c.command_computed(7.0);
        let record = c.finish(1.0);
        assert_eq!(record.controller_tick_us, [7.0]);
        assert_eq!(record.fallback_ticks, None);
    }

    fn planner_status(tick: u64, compute_us: f64, replans: u64, late_ticks: u64) -> NodeStatus {
        let mut s = status(tick, compute_us, NodeCondition::Nominal);
        s.replans = replans;
        s.late_ticks = late_ticks;
        s
    }

    #[test]
    fn the_planners_figures_come_from_its_own_statuses_or_the_controllers() {
        // A planner of its own (the hybrid's): its statuses of ticks 0..T, the counters'
        // largest value (they are cumulative, and may arrive out of order).
        let mut c = Collector::new(0.5, 2, Planner::Separate);
        c.take(Seen::ControllerStatus(planner_status(0, 1.0, 9, 9)));
        c.take(Seen::PlannerStatus(planner_status(1, 30.0, 2, 1)));
        c.take(Seen::PlannerStatus(planner_status(0, 20.0, 1, 0)));
        assert!(
            !c.statuses_complete(2),
            "the sim's and the controller's missing"
        );
        c.take(Seen::PlannerStatus(planner_status(2, 99.0, 7, 7)));
        let record = c.finish(1.0);
        assert_eq!(record.planner_us, [20.0, 30.0], "ticks 0..2, in tick order");
        assert_eq!(record.planner_replans, Some(2));
        assert_eq!(record.planner_late_ticks, Some(1));
        assert_eq!(record.controller_tick_us, [1.0]);

        // The controller is the planner (mpc, sqp): one stream for both.
        let mut c = Collector::new(0.5, 2, Planner::IsController);
        c.take(Seen::ControllerStatus(planner_status(0, 5.0, 1, 0)));
        c.take(Seen::ControllerStatus(planner_status(1, 6.0, 2, 0)));
        c.take(Seen::PlannerStatus(planner_status(1, 60.0, 8, 8)));
        for tick in 1..=2 {
            c.take(Seen::SimStatus(status(tick, 1.0, NodeCondition::Nominal)));
        }
        assert!(c.statuses_complete(2));
        let record = c.finish(1.0);
        assert_eq!(record.planner_us, [5.0, 6.0]);
        assert_eq!(record.controller_tick_us, [5.0, 6.0]);
        assert_eq!(
            (record.planner_replans, record.planner_late_ticks),
            (Some(2), Some(0))
        );

        // No planner node: none of its figures.
        let mut c = Collector::new(0.5, 2, Planner::None);
        c.take(Seen::PlannerStatus(planner_status(0, 5.0, 1, 0)));
        let record = c.finish(1.0);
        assert!(record.planner_us.is_empty());
        assert_eq!(
            (record.planner_replans, record.planner_late_ticks),
            (None, None)
        );
    }
}
