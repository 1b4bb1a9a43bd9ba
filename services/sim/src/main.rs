//! `zenarm-sim`: the sim node on its own.
//!
//! ```text
//! zenarm-sim [--config config/zenarm.toml] [--mode lockstep] [--connect tcp/127.0.0.1:7447]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use zenarm_config::{Config, TimeMode};
use zenarm_runtime::ZenohArgs;
use zenarm_sim::SimNode;

/// The zenarm sim node: steps the robot and publishes its state and distances.
#[derive(Debug, Parser)]
#[command(name = "zenarm-sim", version)]
struct Args {
    /// zenarm config file (default: built-in defaults, see config/zenarm.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override `sim.mode`.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    mode: Option<String>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    zenarm_runtime::node_main(|| run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut config = Config::load_or_default(args.config.as_deref())?;
    match args.mode.as_deref() {
        Some("lockstep") => config.sim.mode = TimeMode::Lockstep,
        Some(_) => config.sim.mode = TimeMode::Realtime,
        None => {}
    }
    let node = SimNode::new(&config).context("cannot build the sim")?;
    zenarm_runtime::run_until_signalled(&args.zenoh, |session, shutdown| {
        Ok(node.run(session, shutdown)?)
    })
}
