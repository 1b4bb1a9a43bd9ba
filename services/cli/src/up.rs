//! `zenarm up`: runs the chosen nodes in this process, each on its own Zenoh session,
//! until Ctrl-C or SIGTERM; then each node undeclares its liveliness token and closes its
//! session.
//!
//! ```text
//! zenarm up                          # every node: sim, reactive and optimizer
//! zenarm up --only sim --mode lockstep
//! zenarm up --only reactive --connect tcp/192.168.1.10:7447   # a controller elsewhere
//! ```
//!
//! One node listens as a Zenoh peer on the endpoint (default `tcp/127.0.0.1:7447`).
//! Several nodes share one in-process Zenoh router listening there, each node a client
//! session of it, so outside clients reach every node through the one endpoint. With
//! `--zenoh-config FILE`, every node opens its own session from that file instead.

use zenarm_config::{Config, TimeMode};
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{Role, Shutdown, ZenohArgs};
use zenarm_sim::SimNode;
use zenoh::Wait;

use crate::UsageError;

/// The nodes zenarm runs.
pub const NODES: [&str; 3] = ["sim", "reactive", "optimizer"];

/// Which nodes to run: `only` is a comma-separated list (None: all of them).
pub fn select(only: Option<&str>) -> Result<Vec<&'static str>, UsageError> {
    let Some(list) = only else {
        return Ok(NODES.to_vec());
    };
    let mut chosen = Vec::new();
    for name in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        match NODES.iter().find(|n| **n == name) {
            Some(n) => {
                if !chosen.contains(n) {
                    chosen.push(*n);
                }
            }
            None => {
                return Err(UsageError(format!(
                    "unknown node {name:?}; the nodes are {}",
                    NODES.join(", ")
                )));
            }
        }
    }
    if chosen.is_empty() {
        return Err(UsageError("--only names no node".into()));
    }
    Ok(chosen)
}

/// Runs the nodes until a signal arrives.
pub fn run(
    config: &Config,
    zenoh: &ZenohArgs,
    nodes: &[&str],
    mode: Option<TimeMode>,
) -> anyhow::Result<()> {
    let mut config = config.clone();
    if let Some(mode) = mode {
        config.sim.mode = mode;
    }
    let shutdown = Shutdown::on_signals()?;
    let hub = if nodes.len() > 1 && zenoh.zenoh_config.is_none() {
        Some(zenarm_runtime::open(zenoh.hub_config()?)?)
    } else {
        None
    };
    let hub_endpoint = hub
        .as_ref()
        .and_then(|h| zenarm_runtime::listening_endpoints(h).into_iter().next());
    let session = || -> anyhow::Result<zenoh::Session> {
        let config = match &hub_endpoint {
            Some(endpoint) => zenarm_runtime::loopback_config("client", &[], &[endpoint])?,
            None => zenoh.to_config(Role::Node)?,
        };
        zenarm_runtime::open(config)
    };
    let mut threads = Vec::new();
    for &name in nodes {
        match name {
            "sim" => {
                let node = SimNode::new(&config)?;
                let handle = node.spawn(session()?, shutdown.clone())?;
                threads.push((name, handle.join_result()));
            }
            "reactive" => {
                let node = ReactiveNode::new(&config)?;
                let handle = node.spawn(session()?, shutdown.clone())?;
                threads.push((name, handle.join_result()));
            }
            "optimizer" => {
                let node = zenarm_optimizer::OptimizerNode::new(&config)?;
                let handle = node.spawn(session()?, shutdown.clone())?;
                threads.push((name, handle.join_result()));
            }
            other => anyhow::bail!("node {other} cannot be started"),
        }
    }
    let mut failure = None;
    for (name, thread) in threads {
        match thread.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                shutdown.trigger();
                failure.get_or_insert(e.context(format!("the {name} node failed")));
            }
            Err(_) => {
                shutdown.trigger();
                failure.get_or_insert(anyhow::anyhow!("the {name} node panicked"));
            }
        }
    }
    if let Some(hub) = hub {
        let _ = hub.close().wait();
    }
    failure.map_or(Ok(()), Err)
}

/// A node thread whose result is an `anyhow` error, whatever the node's error type.
type NodeThread = std::thread::JoinHandle<anyhow::Result<()>>;

trait JoinResult {
    fn join_result(self) -> NodeThread;
}

impl<E: std::error::Error + Send + Sync + 'static> JoinResult
    for std::thread::JoinHandle<Result<(), E>>
{
    /// Wraps the thread so its error becomes an `anyhow::Error` (one list of threads for
    /// every node type).
    fn join_result(self) -> NodeThread {
        std::thread::spawn(move || match self.join() {
            Ok(result) => result.map_err(anyhow::Error::from),
            Err(_) => Err(anyhow::anyhow!("panicked")),
        })
    }
}
