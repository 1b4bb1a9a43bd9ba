//! The strategies a scenario runs under, and what each changes in the run's config.
//!
//! `script` is the runner's own: the scenario's joint waypoints answered on `cmd/script`.
//! `seed` and `qp` run the reactive node (on `cmd/seed` or `cmd/qp`). `sqp` and `mpc` are
//! planned inside the runner for now (issue 15 moves them into the optimizer node) and
//! answered on `cmd/sqp` and `cmd/mpc`.

use std::fmt;
use std::str::FromStr;

use zenarm_config::scenario::Scenario;
use zenarm_config::{Config, ReactiveStrategy, TimeMode};

use crate::UsageError;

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
    /// One offline SQP plan of the whole scenario, played back by the runner.
    Sqp,
    /// Receding-horizon re-plans every tick, in the runner.
    Mpc,
}

impl Strategy {
    /// Every strategy, in the order the demo runs them.
    pub const ALL: [Strategy; 5] = [
        Strategy::Script,
        Strategy::Seed,
        Strategy::Qp,
        Strategy::Sqp,
        Strategy::Mpc,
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
        }
    }

    /// The reactive node's controller, for the strategies the reactive node runs.
    pub fn reactive(self) -> Option<ReactiveStrategy> {
        match self {
            Strategy::Seed => Some(ReactiveStrategy::Seed),
            Strategy::Qp => Some(ReactiveStrategy::Qp),
            Strategy::Script | Strategy::Sqp | Strategy::Mpc => None,
        }
    }

    /// Applies the run's overrides to `config`: the time mode (lockstep unless
    /// `realtime`), the scenario's start, this strategy as the sim's active source (waited
    /// for in lockstep, as is every obstacle of the scenario, at least 5 s), and for the
    /// reactive strategies the controller, its source, the scenario's task and its safety
    /// distance (the scenario's plus `reactive.qp.safety_margin_m`).
    pub fn apply(self, config: &mut Config, scenario: &Scenario, realtime: bool) {
        config.sim.mode = if realtime {
            TimeMode::Realtime
        } else {
            TimeMode::Lockstep
        };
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
            ["script", "seed", "qp", "sqp", "mpc"]
        );
        let e = "QP".parse::<Strategy>().expect_err("names are lower case");
        assert_eq!(
            e.0,
            "unknown strategy \"QP\"; known: script, seed, qp, sqp, mpc"
        );
    }

    #[test]
    fn every_strategy_is_the_active_source_and_only_reactive_ones_set_the_controller() {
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
            assert!(config.validate().is_ok(), "{strategy}");
        }
        let mut config = Config::default();
        Strategy::Qp.apply(&mut config, &s, true);
        assert_eq!(config.sim.mode, TimeMode::Realtime);
    }
}
