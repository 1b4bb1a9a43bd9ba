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
use zenarm_runtime::LoopbackNet;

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

/// Runs `scenario` under `strategy` with `options`, on a loopback network of its own.
pub fn run_with(
    config: &Config,
    scenario: &Scenario,
    strategy: Strategy,
    options: &RunOptions,
) -> anyhow::Result<(Metrics, RunRecord)> {
    let net = LoopbackNet::new()?;
    let result = run_on(&net, config, scenario, strategy, options);
    let _ = zenoh::Wait::wait(net.hub().close());
    result
}

/// Runs the scenarios of a suite under `strategy`, up to `jobs` at a time, all on one
/// in-process Zenoh hub, scenario `k` (from 1) on robot `<robot.name>-<k>`; returns each
/// one's metrics, or why it failed, in the order given. A lockstep run's metrics do not
/// depend on what runs beside it (tested: the same as when run alone, timings aside).
pub fn run_suite(
    config: &Config,
    scenarios: &[Scenario],
    strategy: Strategy,
    jobs: usize,
    realtime: bool,
) -> anyhow::Result<Vec<anyhow::Result<Metrics>>> {
    let net = LoopbackNet::new()?;
    let options = RunOptions {
        realtime,
        ..RunOptions::default()
    };
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<anyhow::Result<Metrics>>>> = scenarios
        .iter()
        .map(|_| std::sync::Mutex::new(None))
        .collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, scenarios.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(scenario) = scenarios.get(k) else {
                        return;
                    };
                    let mut own = config.clone();
                    own.robot.name = format!("{}-{}", config.robot.name, k + 1);
                    // A run that panics fails alone; the others go on.
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        own.validate()
                            .map_err(anyhow::Error::from)
                            .and_then(|()| run_on(&net, &own, scenario, strategy, &options))
                            .map(|(metrics, _)| metrics)
                    }))
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("the run panicked")));
                    if let Ok(mut slot) = results[k].lock() {
                        *slot = Some(result);
                    }
                }
            });
        }
    });
    let _ = zenoh::Wait::wait(net.hub().close());
    Ok(results
        .into_iter()
        .map(|slot| {
            slot.into_inner()
                .ok()
                .flatten()
                .unwrap_or_else(|| Err(anyhow::anyhow!("the run was not started")))
        })
        .collect())
}

/// Runs `scenario` under `strategy` with `options` on `net`.
fn run_on(
    net: &LoopbackNet,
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
    let record = harness::run(
        net,
        &config,
        strategy,
        &robot,
        driver,
        plan.as_ref(),
        options,
    )?;
    let metrics = metrics::compute(scenario, strategy.name(), &robot, &record);
    Ok((metrics, record))
}
