//! The `zenarm` command line: argument definitions and the commands behind them.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use zenarm_config::{Config, TimeMode};
use zenarm_runtime::{Role, ZenohArgs};

pub mod control;
pub mod demo;
pub mod kin;
pub mod obstacle;
pub mod plan;
pub mod plots;
pub mod record;
pub mod router;
pub mod scenario;
pub mod up;
pub mod watch;

/// A command line that parsed but does not make sense (wrong number of joint values, ...):
/// reported like clap's own usage errors, with exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// `seconds` of the option `flag` as a duration, or the usage error when it is not a
/// positive (representable) number of seconds.
fn positive_seconds(flag: &str, seconds: f64) -> Result<Duration, UsageError> {
    match Duration::try_from_secs_f64(seconds) {
        Ok(d) if seconds > 0.0 => Ok(d),
        _ => Err(UsageError(format!(
            "{flag} {seconds} must be a positive number of seconds"
        ))),
    }
}

/// zenarm: a headless robot-arm simulation and motion-planning service over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "zenarm", version, about, propagate_version = true)]
pub struct Cli {
    /// Options every command shares.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Zenoh options (commands that use the network).
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Options every command shares.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// zenarm config file (TOML, see config/zenarm.toml); default: built-in defaults.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Robot URDF to use instead of the configured one (default: the built-in Panda).
    #[arg(long, global = true, value_name = "PATH")]
    pub urdf: Option<PathBuf>,
    /// Robot name in key expressions (default: `robot.name` from the config, "panda").
    #[arg(long, global = true, value_name = "NAME")]
    pub robot: Option<String>,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The main job: all nodes in one process, the front circle with a sphere sweeping
    /// across the arm, every strategy, a summary table.
    Demo,
    /// Kinematics queries on the robot model (no network).
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Run nodes in this process until Ctrl-C.
    Up {
        /// Comma-separated nodes to run: sim, reactive, optimizer (default: all three).
        #[arg(long, value_name = "NODES")]
        only: Option<String>,
        /// Override `sim.mode`.
        #[arg(long, value_parser = ["realtime", "lockstep"])]
        mode: Option<String>,
        /// Comma-separated robot names: run the nodes for each (its own keys under
        /// `zenarm/<robot>/`), all in this process on one Zenoh session (overrides
        /// `robot.fleet`; default: the one robot `robot.name`).
        #[arg(long, value_name = "NAMES")]
        robots: Option<String>,
        /// Start the sims paused (`sim.start_paused`): each publishes tick 0 and steps
        /// nothing until `zenarm sim resume` or `zenarm sim step`.
        #[arg(long)]
        start_paused: bool,
    },
    /// Add, move, remove or sweep obstacles in a running sim.
    #[command(subcommand)]
    Obstacle(obstacle::ObstacleCommand),
    /// Pause, resume, step or reset a running sim, or choose the command source it
    /// follows (its `sim/control` queryable).
    Sim {
        /// What to ask of the sim.
        #[command(subcommand)]
        command: control::SimCommand,
        /// How long to wait for the sim's reply, s (a step's comes once its ticks are
        /// done).
        #[arg(long, default_value_t = 10.0, value_name = "S")]
        timeout: f64,
    },
    /// Scenarios: a task and moving obstacles, run end to end with metrics.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Solve a trajectory problem with the SQP optimizer (locally, no network).
    Plan {
        /// The report's problem: 15 waypoints 0.05 s apart on a circle of radius 0.25 m
        /// at z = 0.6 m around the base, from the all-zero pose (the only problem this
        /// command poses so far; the optimizer node takes any PlanRequest).
        #[arg(long)]
        report_problem: bool,
        /// The 5 cm sphere on the path at (0.25, 0, 0.6) instead of the report's.
        #[arg(long)]
        obstacle_on_path: bool,
        /// `report`: the report's penalty cost, bounds only; `default`: tracking and
        /// smoothness with hard velocity, acceleration and whole-arm clearance.
        #[arg(long, value_parser = ["report", "default"], default_value = "report")]
        objective: String,
        /// Keep q_0 fixed at the start (at rest) instead of the report's free q_0.
        #[arg(long)]
        fixed_start: bool,
        /// Safety distance of the default objective, m.
        #[arg(long, default_value_t = 0.05, value_name = "M")]
        safety: f64,
        /// Also write the JSON to this file.
        #[arg(long, value_name = "OUT")]
        json: Option<PathBuf>,
    },
    /// A Zenoh router for nodes and clients on several processes or machines.
    Router,
    /// Record a robot's traffic to an MCAP file that opens in Foxglove (and keeps the raw
    /// wire messages for `zenarm replay`).
    Record {
        /// The MCAP file to create (an existing file is not overwritten).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
    },
    /// Republish a recording's raw messages on Zenoh with their recorded timing.
    ///
    /// Messages that act on a robot (joint targets on cmd/*, obstacle updates on
    /// obstacles/*, flange goals on reactive/goal, hybrid plans on optimizer/trajectory)
    /// are held back, so that a replay onto a live robot's keys does not drive its arm:
    /// they go out with --with-commands, or when --robot NAME replays them under another
    /// robot's name than the recorded one.
    Replay {
        /// The MCAP recording (from `zenarm record` or `scenario run --record`).
        file: PathBuf,
        /// Playback speed factor (2 = twice as fast as recorded). With --robot, the
        /// messages go to that robot's keys instead of the recorded robot's.
        #[arg(long, default_value_t = 1.0, value_name = "X", conflicts_with = "fast")]
        speed: f64,
        /// As fast as possible, in recorded order.
        #[arg(long)]
        fast: bool,
        /// Wait at most this long for a subscriber before the first message, s.
        #[arg(long, default_value_t = 2.0, value_name = "S")]
        wait: f64,
        /// Also publish the messages that act on the robot (cmd/*, obstacles/*,
        /// reactive/goal, optimizer/trajectory) onto the recorded robot's keys: only for
        /// a robot that is meant to be driven by the recording.
        #[arg(long)]
        with_commands: bool,
    },
    /// Serve a running robot's traffic live to Foxglove over its WebSocket protocol.
    View {
        /// Port to listen on (0: chosen by the OS, printed).
        #[arg(long, default_value_t = 8765, value_name = "P")]
        port: u16,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1", value_name = "HOST")]
        host: String,
    },
    /// Live terminal view of a running sim.
    Watch {
        /// Print one frame and exit.
        #[arg(long)]
        once: bool,
        /// With --once: how long to wait for the sim, s.
        #[arg(long, default_value_t = 10.0, value_name = "S")]
        timeout: f64,
    },
}

/// Scenario commands.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Run scenario files over Zenoh (lockstep unless --realtime) and print the metrics:
    /// one JSON object for one file; for several (a suite), a JSON array of
    /// `{"file", "metrics"}` or `{"file", "error"}`, in the order given, each scenario on
    /// its own robot name on one in-process hub, up to --jobs at a time.
    Run {
        /// The scenarios (TOML, see config/scenarios/README.md).
        #[arg(required = true, num_args = 1..)]
        files: Vec<PathBuf>,
        /// The strategy that drives the arm: script, seed, qp, sqp, mpc or hybrid.
        #[arg(long, default_value = "script")]
        strategy: String,
        /// Also write the metrics to this file; with several scenarios, to this folder
        /// (created if missing), one `<file stem>.<strategy>.json` each.
        #[arg(long, value_name = "OUT")]
        json: Option<PathBuf>,
        /// With several scenarios: how many run at once (1 to 64; default 1).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Run against the wall clock at the sim's rate instead of in lockstep.
        #[arg(long)]
        realtime: bool,
        /// Record the run to this MCAP file (on the sim's clock).
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
        /// Write PNG figures of the run into this folder (created if missing).
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
    },
}

fn load_config(common: &CommonArgs) -> anyhow::Result<Config> {
    let mut config = Config::load_or_default(common.config.as_deref())?;
    if let Some(robot) = &common.robot {
        config.robot.name = robot.clone();
        config.validate()?;
    }
    Ok(config)
}

/// `zenarm scenario run` of one file: its metrics as one JSON object.
fn run_one_scenario(
    config: &Config,
    file: &Path,
    strategy: &str,
    json: Option<PathBuf>,
    realtime: bool,
    record: Option<PathBuf>,
    plots: Option<PathBuf>,
) -> anyhow::Result<ExitCode> {
    let scenario = zenarm_config::scenario::Scenario::load(file)?;
    let strategy: scenario::Strategy = strategy.parse()?;
    let options = scenario::RunOptions {
        realtime,
        record,
        ..scenario::RunOptions::default()
    };
    let (metrics, run) = scenario::run_with(config, &scenario, strategy, &options)?;
    // The metrics first: a plot that cannot be drawn must not lose a long run.
    let text = serde_json::to_string_pretty(&metrics)?;
    if let Some(path) = json {
        write_text(&path, &text)?;
    }
    println!("{text}");
    if let Some(dir) = plots {
        let robot = zenarm_model::Robot::from_config_unchecked(config)?;
        for path in plots::write_all(&dir, &scenario, strategy.name(), &robot, &run)? {
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `zenarm scenario run` of several files: every file is loaded (and the output names
/// checked) before any runs; a run that fails is reported in its place and the others
/// go on; the exit code is 1 when any failed.
fn run_scenario_suite(
    config: &Config,
    files: &[PathBuf],
    strategy: scenario::Strategy,
    json: Option<PathBuf>,
    jobs: usize,
    realtime: bool,
) -> anyhow::Result<ExitCode> {
    let scenarios = files
        .iter()
        .map(|f| zenarm_config::scenario::Scenario::load(f))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = &json {
        let mut names = std::collections::BTreeMap::new();
        for file in files {
            let name = suite_output_name(file, strategy);
            if let Some(first) = names.insert(name.clone(), file) {
                return Err(UsageError(format!(
                    "{} and {} would both write {}",
                    first.display(),
                    file.display(),
                    dir.join(&name).display()
                ))
                .into());
            }
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    }
    let results = scenario::run_suite(config, &scenarios, strategy, jobs, realtime)?;
    let mut failed = false;
    let mut report = Vec::with_capacity(files.len());
    for (file, result) in files.iter().zip(results) {
        let shown = file.display().to_string();
        match result {
            Ok(metrics) => {
                if let Some(dir) = &json {
                    let path = dir.join(suite_output_name(file, strategy));
                    write_text(&path, &serde_json::to_string_pretty(&metrics)?)?;
                }
                report.push(serde_json::json!({ "file": shown, "metrics": metrics }));
            }
            Err(e) => {
                failed = true;
                eprintln!("{shown}: {e:#}");
                report.push(serde_json::json!({ "file": shown, "error": format!("{e:#}") }));
            }
        }
    }
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// A suite run's metrics file in the --json folder: `<file stem>.<strategy>.json`.
fn suite_output_name(file: &Path, strategy: scenario::Strategy) -> String {
    let stem = file.file_stem().unwrap_or_default().to_string_lossy();
    format!("{stem}.{}.json", strategy.name())
}

/// Writes `text` and a newline to `path`, naming the path on failure.
fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, format!("{text}\n"))
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Kin(command) => kin::run(&cli.common, command),
        Command::Demo => {
            own_network_only(&cli.zenoh, "demo")?;
            let config = load_config(&cli.common)?;
            // Errors on stderr, the table on stdout; `RUST_LOG=warn` or more for the
            // nodes' warnings.
            zenarm_runtime::init_logging_with("error");
            print!("{}", demo::run(&config)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Up {
            only,
            mode,
            robots,
            start_paused,
        } => {
            let mut config = load_config(&cli.common)?;
            config.sim.start_paused |= start_paused;
            let nodes = up::select(only.as_deref())?;
            if let Some(list) = robots {
                config.robot.fleet = up::robots(&list)?;
            }
            let mode = mode.map(|m| {
                if m == "lockstep" {
                    TimeMode::Lockstep
                } else {
                    TimeMode::Realtime
                }
            });
            zenarm_runtime::init_logging();
            up::run(&config, &cli.zenoh, &nodes, mode)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Obstacle(command) => {
            let config = load_config(&cli.common)?;
            let zenoh_config = cli.zenoh.to_config(Role::Client)?;
            obstacle::run(
                || zenarm_runtime::open(zenoh_config),
                &config.robot.name,
                command,
            )?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Sim { command, timeout } => {
            let wait = positive_seconds("--timeout", timeout)?;
            let request = command.request()?;
            let config = load_config(&cli.common)?;
            let session = zenarm_runtime::open(cli.zenoh.to_config(Role::Client)?)?;
            let result = control::send(&session, &config.robot.name, &request, wait);
            let _ = zenoh::Wait::wait(session.close());
            println!("tick {}", result?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenario(ScenarioCommand::Run {
            files,
            strategy,
            json,
            jobs,
            realtime,
            record,
            plots,
        }) => {
            own_network_only(&cli.zenoh, "scenario run")?;
            if !(1..=64).contains(&jobs) {
                return Err(UsageError(format!("--jobs {jobs} is not in 1 to 64")).into());
            }
            let config = load_config(&cli.common)?;
            // The nodes' warnings (a failed re-plan, a rejected input) on stderr, the
            // metrics on stdout; `RUST_LOG` for more.
            zenarm_runtime::init_logging_with("warn");
            if let [file] = files.as_slice() {
                let file = file.clone();
                return run_one_scenario(&config, &file, &strategy, json, realtime, record, plots);
            }
            if record.is_some() || plots.is_some() {
                return Err(UsageError(
                    "--record and --plots take one scenario file at a time".into(),
                )
                .into());
            }
            let strategy: scenario::Strategy = strategy.parse()?;
            run_scenario_suite(&config, &files, strategy, json, jobs, realtime)
        }
        Command::Plan {
            report_problem,
            obstacle_on_path,
            objective,
            fixed_start,
            safety,
            json,
        } => {
            if !report_problem {
                return Err(UsageError(
                    "only --report-problem is posed so far (any PlanRequest goes to the optimizer \
                     node's optimizer/plan queryable: zenarm up --only optimizer)"
                        .into(),
                )
                .into());
            }
            if !(safety.is_finite() && safety >= 0.0) {
                return Err(UsageError(format!("--safety {safety} must be >= 0")).into());
            }
            let config = load_config(&cli.common)?;
            let robot = zenarm_model::Robot::from_config_unchecked(&config)?;
            let objective = if objective == "report" {
                zenarm_messages::PlanObjective::Report
            } else {
                zenarm_messages::PlanObjective::Constrained
            };
            let m = plan::report_problem(&robot, obstacle_on_path, objective, fixed_start, safety)?;
            let text = serde_json::to_string_pretty(&serde_json::Value::Object(m))?;
            if let Some(path) = json {
                std::fs::write(&path, format!("{text}\n"))
                    .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
            }
            println!("{text}");
            Ok(ExitCode::SUCCESS)
        }
        Command::Router => {
            zenarm_runtime::init_logging();
            router::run(&cli.zenoh)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Record { out, duration } => {
            let duration = duration
                .map(|d| positive_seconds("--duration", d))
                .transpose()?;
            let config = load_config(&cli.common)?;
            let zenoh_config = cli.zenoh.to_config(Role::Client)?;
            let stats = record::record(
                || zenarm_runtime::open(zenoh_config),
                &config,
                &out,
                duration,
            )?;
            print!("{}", record::summary(&stats));
            if stats.joint_states == 0 {
                eprintln!(
                    "warning: no joint state of robot {:?} was recorded: is its sim running and reachable?",
                    config.robot.name
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay {
            file,
            speed,
            fast,
            wait,
            with_commands,
        } => {
            if !(speed.is_finite() && speed > 0.0) {
                return Err(
                    UsageError(format!("--speed {speed} must be a positive factor")).into(),
                );
            }
            let Ok(wait) = Duration::try_from_secs_f64(wait) else {
                return Err(UsageError(format!("--wait {wait} must be >= 0 seconds")).into());
            };
            let pace = if fast {
                zenarm_recorder::replay::Pace::AsFastAsPossible
            } else {
                zenarm_recorder::replay::Pace::Speed(speed)
            };
            let zenoh_config = cli.zenoh.to_config(Role::Client)?;
            let replayed = record::replay(
                || zenarm_runtime::open(zenoh_config),
                &file,
                pace,
                wait,
                cli.common.robot.as_deref(),
                with_commands,
            )?;
            println!(
                "replayed {} messages on {} keys{}",
                replayed.stats.published,
                replayed.stats.keys,
                if replayed.held_back > 0 {
                    format!(" ({} held back: they act on the robot)", replayed.held_back)
                } else {
                    String::new()
                }
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::View { port, host } => {
            let config = load_config(&cli.common)?;
            zenarm_runtime::init_logging();
            let session = zenarm_runtime::open(cli.zenoh.to_config(Role::Client)?)?;
            let result = record::view(&session, &config, &host, port);
            let _ = zenoh::Wait::wait(session.close());
            result?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Watch { once, timeout } => {
            positive_seconds("--timeout", timeout)?;
            let config = load_config(&cli.common)?;
            let session = zenarm_runtime::open(cli.zenoh.to_config(Role::Client)?)?;
            let result = watch::run(
                &session,
                &config.robot.name,
                once,
                Duration::from_secs_f64(timeout),
            );
            let _ = zenoh::Wait::wait(session.close());
            result?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `command` runs every node on an in-process loopback network of its own: Zenoh options
/// would be ignored, so they are refused.
fn own_network_only(zenoh: &ZenohArgs, command: &str) -> anyhow::Result<()> {
    if zenoh.any_given() {
        anyhow::bail!(
            "`zenarm {command}` runs the sim and its controllers on an in-process loopback \
             network of its own; --zenoh-config, --connect, --listen and --zenoh-mode do not \
             apply to it (to run nodes on a network, use `zenarm up` and `zenarm router`)"
        );
    }
    Ok(())
}
