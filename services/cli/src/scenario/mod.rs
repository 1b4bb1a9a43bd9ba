//! `zenarm scenario run`: a scenario end to end over Zenoh.
//!
//! The runner starts the nodes the strategy needs on an in-process Zenoh router
//! (loopback, port chosen by the OS), each on its own session, and drives the run as a
//! Zenoh client: every tick it publishes each obstacle's pose for the next tick (tagged
//! with that tick: in lockstep the sim waits for them) and, for the built-in `script`
//! strategy, the scripted joint target answering the tick on `cmd/script`. The `seed`
//! and `qp` strategies run the reactive node (on `cmd/seed` or `cmd/qp`, tracking the
//! scenario's task, keeping the scenario's safety distance plus
//! `reactive.qp.safety_margin_m`); `mpc` and `sqp` run the optimizer node (on `cmd/mpc`
//! tracking the task with the obstacles as the sim reports them; on `cmd/sqp` playing the
//! plan of the whole scenario the runner requested before the run, [`plan_request`]);
//! `hybrid` runs both, the optimizer node planning (`hybrid-planner`) and the reactive
//! node tracking its plans on `cmd/hybrid`. The runner plans nothing itself. It records what the sim and the nodes publish and
//! computes the metrics from it ([`metrics`]).
//!
//! In parts: [`Strategy`] (what each implies for the config), the harness (network,
//! nodes, the plan request, recorder, teardown), the [`driver`] (what to publish each
//! tick, without Zenoh), the [`collector`] (what was received, into the [`RunRecord`])
//! and [`metrics`].
//!
//! ```text
//! zenarm scenario run config/scenarios/front-circle-static-sphere.toml --json out.json
//! ```

pub mod collector;
pub mod driver;
mod harness;
pub mod metrics;
pub use zenarm_optimizer::scenario_plan as plan_request;
pub mod strategy;

use std::path::PathBuf;

use anyhow::Context;
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;
use zenarm_model::Robot;

pub use metrics::{Metrics, RunRecord};
pub use strategy::Strategy;
pub use zenarm_geometry::wire_shape;

use crate::UsageError;
use driver::{Commands, Driver};

/// How a scenario runs, besides its strategy.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Against the wall clock at the sim's rate instead of in lockstep.
    pub realtime: bool,
    /// Record every message of the run to this MCAP file (a Zenoh subscriber of its own
    /// on the run's router, logging on the sim's clock).
    pub record: Option<PathBuf>,
    /// Stop the planner node (the optimizer node of `mpc`, `sqp` or `hybrid`) when the
    /// state of the first tick at or after this sim time is in, s: the hybrid then goes on
    /// without plans (a test of its degradation to `qp`).
    pub stop_planner_at_s: Option<f64>,
}

/// Runs `scenario` under `strategy`; lockstep unless `realtime`.
pub fn run(
    config: &Config,
    scenario: &Scenario,
    strategy: Strategy,
    realtime: bool,
) -> anyhow::Result<(Metrics, RunRecord)> {
    let options = RunOptions {
        realtime,
        ..RunOptions::default()
    };
    run_with(config, scenario, strategy, &options)
}

/// Runs `scenario` under `strategy` with `options`.
pub fn run_with(
    config: &Config,
    scenario: &Scenario,
    strategy: Strategy,
    options: &RunOptions,
) -> anyhow::Result<(Metrics, RunRecord)> {
    let realtime = options.realtime;
    let script = match strategy {
        Strategy::Script => Some(scenario.script.as_ref().ok_or_else(|| {
            UsageError(format!(
                "scenario {:?} has no [script] for the script strategy",
                scenario.name
            ))
        })?),
        _ => None,
    };
    let robot = Robot::from_config_unchecked(config).context("cannot load the robot model")?;
    if let Err(e) = robot.check_q(&scenario.start) {
        return Err(UsageError(format!("scenario start: {e}")).into());
    }
    let commands = match script {
        Some(script) => Commands::Script(script),
        // A node answers.
        None => Commands::Node,
    };
    // The sqp strategy's plan of the whole scenario, asked of the optimizer node.
    let plan = (strategy == Strategy::Sqp).then(|| plan_request::request(&robot, scenario));
    let mut config = config.clone();
    strategy.apply(&mut config, scenario, realtime);
    config.validate()?;
    let dt = 1.0 / config.sim.rate_hz;
    let driver = Driver::new(scenario, dt, !realtime, commands);
    let record = harness::run(&config, strategy, &robot, driver, plan.as_ref(), options)?;
    let metrics = metrics::compute(scenario, strategy.name(), &robot, &record);
    Ok((metrics, record))
}
