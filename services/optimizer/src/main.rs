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
use zenarm_runtime::{Role, Shutdown, ZenohArgs};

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
    zenarm_runtime::init_logging();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let node = OptimizerNode::new(&config).context("cannot build the optimizer")?;
    let session = zenarm_runtime::open(args.zenoh.to_config(Role::Node)?)?;
    let shutdown = Shutdown::on_signals()?;
    node.run(&session, &shutdown)?;
    zenoh::Wait::wait(session.close()).map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
    Ok(())
}
