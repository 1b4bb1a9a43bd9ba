//! `zenarm-reactive`: the reactive controller node on its own.
//!
//! ```text
//! zenarm-reactive [--config config/zenarm.toml] [--strategy qp|seed|hybrid] [--connect tcp/127.0.0.1:7447]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use zenarm_config::{Config, ReactiveStrategy};
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::ZenohArgs;

/// The zenarm reactive controller: answers every sim tick with a joint target.
#[derive(Debug, Parser)]
#[command(name = "zenarm-reactive", version)]
struct Args {
    /// zenarm config file (default: built-in defaults, see config/zenarm.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override `reactive.strategy`.
    #[arg(long, value_parser = ["qp", "seed", "hybrid"])]
    strategy: Option<String>,
    /// Override `reactive.source` (the `cmd/<source>` key it publishes on).
    #[arg(long)]
    source: Option<String>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    zenarm_runtime::node_main(|| run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut config = Config::load_or_default(args.config.as_deref())?;
    match args.strategy.as_deref() {
        Some("seed") => config.reactive.strategy = ReactiveStrategy::Seed,
        Some("hybrid") => config.reactive.strategy = ReactiveStrategy::Hybrid,
        Some(_) => config.reactive.strategy = ReactiveStrategy::Qp,
        None => {}
    }
    if let Some(source) = args.source {
        config.reactive.source = source;
    }
    config.validate()?;
    let node = ReactiveNode::new(&config).context("cannot build the reactive controller")?;
    zenarm_runtime::run_until_signalled(&args.zenoh, |session, shutdown| {
        Ok(node.run(session, shutdown)?)
    })
}
