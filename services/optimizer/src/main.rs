//! `zenarm-optimizer`: the optimizer node on its own.
//!
//! ```text
//! zenarm-optimizer [--config config/zenarm.toml] [--connect tcp/127.0.0.1:7447]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use zenarm_config::Config;
use zenarm_optimizer::OptimizerNode;
use zenarm_runtime::ZenohArgs;

/// The zenarm optimizer: answers plan requests and plays plans back on cmd/optimizer.
#[derive(Debug, Parser)]
#[command(name = "zenarm-optimizer", version)]
struct Args {
    /// zenarm config file (default: built-in defaults, see config/zenarm.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    zenarm_runtime::node_main(|| run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let node = OptimizerNode::new(&config).context("cannot build the optimizer")?;
    zenarm_runtime::run_until_signalled(&args.zenoh, |session, shutdown| {
        Ok(node.run(session, shutdown)?)
    })
}
