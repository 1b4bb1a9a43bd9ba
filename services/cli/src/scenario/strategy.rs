//! The strategies a scenario runs under, and what each changes in the run's config.
//!
//! `script` is the runner's own: the scenario's joint waypoints answered on `cmd/script`.
//! `seed` and `qp` run the reactive node (on `cmd/seed` or `cmd/qp`). `sqp` and `mpc` run
//! the optimizer node (on `cmd/sqp` or `cmd/mpc`): `mpc` tracks the scenario's task by
//! receding-horizon MPC with the obstacles as the sim reports them, `sqp` plays the plan
//! the runner requested on `optimizer/plan` before the run (the one planner told the
//! obstacles' motion). `hybrid` runs both: the optimizer node as the planner
//! (`hybrid-planner`, planning the task over seconds with the obstacles as sensed and
//! predicted, publishing each plan on `optimizer/trajectory`, a lockstep participant) and
//! the reactive node (strategy `hybrid`, on `cmd/hybrid`) tracking its plans with hard
//! clearance. Every planning strategy runs in its node; the runner plans nothing.

use std::fmt;
use std::str::FromStr;

use zenarm_config::scenario::Scenario;
use zenarm_config::{Config, ReactiveStrategy, TimeMode};

use crate::UsageError;

/// Added to the scenario's safety distance for the `mpc` strategy's planner, m: the MPC
/// predicts each obstacle at constant velocity over its horizon, and the arm lags the
/// plan a little between re-plans.
pub const MPC_SAFETY_MARGIN_M: f64 = 0.01;

/// Added to the scenario's safety distance for the hybrid's planner, m: its plan keeps
/// this much more than the reactive layer's hard clearance (the scenario's plus
/// `reactive.qp.safety_margin_m`), so that tracking the plan seldom meets the dampers.
pub const HYBRID_PLANNER_MARGIN_M: f64 = 0.01;

/// The hybrid's planner node: its source name (`status/hybrid-planner`,
/// `alive/hybrid-planner`), a lockstep participant of the hybrid's runs.
pub const HYBRID_PLANNER: &str = "hybrid-planner";

/// What drives the arm in a scenario run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Strategy {
    /// The scenario's `[script]` of joint waypoints, played by the runner.
    Script,
    /// The reactive node's `seed` controller (the report's lift IK).
    Seed,
    /// The reactive node's velocity QP.
    Qp,
    /// One offline SQP plan of the whole scenario (the obstacles' motion known), requested
    /// from the optimizer node before the run and played by it.
    Sqp,
    /// The optimizer node tracking the task by receding-horizon MPC, re-planned every
    /// tick with the obstacles as the sim reports them.
    Mpc,
    /// The study's recommendation: the optimizer node plans over seconds and re-plans when
    /// the world departs from its prediction; the reactive node tracks the plan with hard
    /// clearance and limits (and the task alone without a plan).
    Hybrid,
}

impl Strategy {
    /// Every strategy, in the order the demo runs them.
    pub const ALL: [Strategy; 6] = [
        Strategy::Script,
        Strategy::Seed,
        Strategy::Qp,
        Strategy::Sqp,
        Strategy::Mpc,
        Strategy::Hybrid,
    ];

    /// The strategy's name: its `--strategy` value, its command source (`cmd/<name>`) and
    /// the `strategy` of its metrics.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Script => "script",
            Strategy::Seed => "seed",
            Strategy::Qp => "qp",
            Strategy::Sqp => "sqp",
            Strategy::Mpc => "mpc",
            Strategy::Hybrid => "hybrid",
        }
    }

    /// The reactive node's controller, for the strategies the reactive node runs.
    pub fn reactive(self) -> Option<ReactiveStrategy> {
        match self {
            Strategy::Seed => Some(ReactiveStrategy::Seed),
            Strategy::Qp => Some(ReactiveStrategy::Qp),
            Strategy::Hybrid => Some(ReactiveStrategy::Hybrid),
            Strategy::Script | Strategy::Sqp | Strategy::Mpc => None,
        }
    }

    /// The source name of the optimizer node the strategy runs (its `status/<planner>`
    /// gives the run's planner figures), for the strategies that plan.
    pub fn planner(self) -> Option<&'static str> {
        match self {
            Strategy::Sqp => Some("sqp"),
            Strategy::Mpc => Some("mpc"),
            Strategy::Hybrid => Some(HYBRID_PLANNER),
            Strategy::Script | Strategy::Seed | Strategy::Qp => None,
        }
    }

    /// Whether a node answers the ticks (every strategy but `script`, which the runner
    /// answers itself).
    pub fn has_controller_node(self) -> bool {
        self != Strategy::Script
    }

    /// Applies the run's overrides to `config`: the time mode (lockstep unless
    /// `realtime`; a realtime sim starts paused, resumed by the runner once its world
    /// holds the scenario's obstacles), the scenario's start, this strategy as the sim's
    /// active source (waited for in lockstep, as is every obstacle of the scenario, at
    /// least 5 s), and for the
    /// reactive strategies the controller, its source, the scenario's task and its safety
    /// distance (the scenario's plus `reactive.qp.safety_margin_m`); for the planning
    /// ones the optimizer's source and, for `mpc`, the task and the scenario's safety
    /// distance plus [`MPC_SAFETY_MARGIN_M`] (`sqp`'s problem comes with its request); for
    /// `hybrid` the planner's task and its safety distance (the scenario's plus
    /// [`HYBRID_PLANNER_MARGIN_M`]), the reactive layer following that planner, and the
    /// planner as a lockstep participant.
    pub fn apply(self, config: &mut Config, scenario: &Scenario, realtime: bool) {
        config.sim.mode = if realtime {
            TimeMode::Realtime
        } else {
            TimeMode::Lockstep
        };
        config.sim.start_paused = realtime;
        config.sim.start = scenario.start.clone();
        config.sim.default_source = self.name().to_owned();
        config.sim.lockstep.wait_for_active_source = true;
        config.sim.lockstep.obstacles = scenario.obstacles.iter().map(|o| o.id.clone()).collect();
        config.sim.lockstep.timeout_s = config.sim.lockstep.timeout_s.max(5.0);
        if let Some(kind) = self.reactive() {
            let r = &mut config.reactive;
            r.strategy = kind;
            r.source = self.name().to_owned();
            r.task = Some(scenario.task.clone());
            r.qp.safety_distance_m = scenario.safety_distance_m + r.qp.safety_margin_m;
        }
        if let Some(planner) = self.planner() {
            let o = &mut config.optimizer;
            o.source = planner.to_owned();
            match self {
                Strategy::Mpc => {
                    o.mpc_task = Some(scenario.task.clone());
                    o.mpc_safety_distance_m = scenario.safety_distance_m + MPC_SAFETY_MARGIN_M;
                }
                Strategy::Hybrid => {
                    o.hybrid_task = Some(scenario.task.clone());
                    o.hybrid.safety_distance_m =
                        scenario.safety_distance_m + HYBRID_PLANNER_MARGIN_M;
                    planner.clone_into(&mut config.reactive.hybrid.planner);
                    config.sim.lockstep.participants = vec![planner.to_owned()];
                }
                _ => {}
            }
        }
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Strategy {
    type Err = UsageError;

    /// Parses a strategy's exact (lower-case) name; anything else is a usage error that
    /// lists the known ones.
    fn from_str(s: &str) -> Result<Self, UsageError> {
        Strategy::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Strategy::ALL.iter().map(|k| k.name()).collect();
                UsageError(format!(
                    "unknown strategy {s:?}; known: {}",
                    names.join(", ")
                ))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::from_toml_str(
            include_str!("../../../../config/scenarios/front-circle-sweeping-sphere.toml"),
            std::path::Path::new("front-circle-sweeping-sphere.toml"),
        )
        .expect("the shipped scenario parses")
    }

    #[test]
    fn names_parse_back_and_anything_else_lists_the_known_ones() {
        for s in Strategy::ALL {
            assert_eq!(s.to_string().parse::<Strategy>().ok(), Some(s));
        }
        assert_eq!(
            Strategy::ALL.map(|s| s.to_string()),
            ["script", "seed", "qp", "sqp", "mpc", "hybrid"]
        );
        let e = "QP".parse::<Strategy>().expect_err("names are lower case");
        assert_eq!(
            e.0,
            "unknown strategy \"QP\"; known: script, seed, qp, sqp, mpc, hybrid"
        );
    }

    #[test]
    fn every_strategy_is_the_active_source_and_sets_only_its_own_nodes() {
        let s = scenario();
        for strategy in Strategy::ALL {
            let mut config = Config::default();
            config.sim.lockstep.timeout_s = 1.0;
            strategy.apply(&mut config, &s, false);
            assert_eq!(config.sim.mode, TimeMode::Lockstep);
            assert_eq!(config.sim.default_source, strategy.name());
            assert_eq!(config.sim.start, s.start);
            assert!(config.sim.lockstep.wait_for_active_source);
            assert_eq!(config.sim.lockstep.obstacles, ["ball"]);
            assert_eq!(config.sim.lockstep.timeout_s, 5.0);
            let defaults = Config::default().reactive;
            match strategy.reactive() {
                Some(kind) => {
                    assert_eq!(config.reactive.strategy, kind);
                    assert_eq!(config.reactive.source, strategy.name());
                    assert_eq!(config.reactive.task.as_ref(), Some(&s.task));
                    assert_eq!(
                        config.reactive.qp.safety_distance_m,
                        s.safety_distance_m + defaults.qp.safety_margin_m
                    );
                }
                None => assert_eq!(config.reactive, defaults),
            }
            let defaults = Config::default().optimizer;
            match strategy.planner() {
                Some(planner) => {
                    assert_eq!(config.optimizer.source, planner);
                    let mpc = strategy == Strategy::Mpc;
                    assert_eq!(config.optimizer.mpc_task.is_some(), mpc);
                    if mpc {
                        assert_eq!(
                            config.optimizer.mpc_safety_distance_m,
                            s.safety_distance_m + MPC_SAFETY_MARGIN_M
                        );
                    }
                    let hybrid = strategy == Strategy::Hybrid;
                    assert_eq!(
                        config.optimizer.hybrid_task.as_ref(),
                        hybrid.then_some(&s.task)
                    );
                    if hybrid {
                        assert_eq!(
                            config.optimizer.hybrid.safety_distance_m,
                            s.safety_distance_m + HYBRID_PLANNER_MARGIN_M
                        );
                        assert_eq!(config.reactive.hybrid.planner, planner);
                        assert_eq!(config.sim.lockstep.participants, [planner]);
                    }
                }
                None => assert_eq!(config.optimizer, defaults),
            }
            if strategy != Strategy::Hybrid {
                assert!(config.sim.lockstep.participants.is_empty(), "{strategy}");
            }
            assert!(config.validate().is_ok(), "{strategy}");
        }
        let mut config = Config::default();
        Strategy::Qp.apply(&mut config, &s, true);
        assert_eq!(config.sim.mode, TimeMode::Realtime);
    }
}
