//! `zenarm up`: runs the chosen nodes in this process, each on its own Zenoh session,
//! until Ctrl-C or SIGTERM; then each node undeclares its liveliness token and closes its
//! session. A node that ends before that (an error, a panic) stops every other node, and
//! `up` exits non-zero with a message naming it: the sim must not run on without its
//! controller, unnoticed.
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

use std::time::Duration;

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

/// Runs the nodes until a signal arrives, or until one of them ends on its own (an
/// error or a panic): then every other node is stopped and joined, and the error names
/// the node that ended ([`Running::supervise`]).
pub fn run(
    config: &Config,
    zenoh: &ZenohArgs,
    nodes: &[&str],
    mode: Option<TimeMode>,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals()?;
    start(config, zenoh, nodes, mode, &shutdown)?.supervise(&shutdown)
}

/// The nodes of a `zenarm up`, each on its thread (and the in-process hub, if any).
#[derive(Debug)]
pub struct Running {
    threads: Vec<(String, NodeThread)>,
    hub: Option<zenoh::Session>,
    hub_endpoint: Option<String>,
}

/// How often [`Running::supervise`] looks at the node threads.
const SUPERVISE_POLL: Duration = Duration::from_millis(20);

/// Starts `nodes` on threads of their own, stopped by `shutdown`. When one cannot be
/// started, the ones already running are stopped and joined before the error returns.
pub fn start(
    config: &Config,
    zenoh: &ZenohArgs,
    nodes: &[&str],
    mode: Option<TimeMode>,
    shutdown: &Shutdown,
) -> anyhow::Result<Running> {
    let mut config = config.clone();
    if let Some(mode) = mode {
        config.sim.mode = mode;
    }
    let hub = if nodes.len() > 1 && zenoh.zenoh_config.is_none() {
        Some(zenarm_runtime::open(zenoh.hub_config()?)?)
    } else {
        None
    };
    let hub_endpoint = hub
        .as_ref()
        .and_then(|h| zenarm_runtime::listening_endpoints(h).into_iter().next());
    let mut running = Running {
        threads: Vec::new(),
        hub,
        hub_endpoint,
    };
    for &name in nodes {
        match running.start_one(&config, zenoh, name, shutdown) {
            Ok(thread) => running.add(name, thread),
            Err(e) => {
                shutdown.trigger();
                // The start error is the one to report; the others stop on the signal.
                let _ = running.join_all(None);
                return Err(e.context(format!("cannot start the {name} node")));
            }
        }
    }
    Ok(running)
}

impl Running {
    fn start_one(
        &self,
        config: &Config,
        zenoh: &ZenohArgs,
        name: &str,
        shutdown: &Shutdown,
    ) -> anyhow::Result<NodeThread> {
        let session = || -> anyhow::Result<zenoh::Session> {
            let config = match &self.hub_endpoint {
                Some(endpoint) => zenarm_runtime::loopback_config("client", &[], &[endpoint])?,
                None => zenoh.to_config(Role::Node)?,
            };
            zenarm_runtime::open(config)
        };
        Ok(match name {
            "sim" => SimNode::new(config)?
                .spawn(session()?, shutdown.clone())?
                .join_result(),
            "reactive" => ReactiveNode::new(config)?
                .spawn(session()?, shutdown.clone())?
                .join_result(),
            "optimizer" => zenarm_optimizer::OptimizerNode::new(config)?
                .spawn(session()?, shutdown.clone())?
                .join_result(),
            other => anyhow::bail!("node {other} cannot be started"),
        })
    }

    /// Adds a node thread to supervise with the others (a node of the caller's own).
    pub fn add(&mut self, name: &str, thread: NodeThread) {
        self.threads.push((name.to_owned(), thread));
    }

    /// The in-process hub's endpoint, where outside clients reach the nodes (None: one
    /// node, or `--zenoh-config`).
    pub fn hub_endpoint(&self) -> Option<&str> {
        self.hub_endpoint.as_deref()
    }

    /// Waits until `shutdown` is triggered or a node thread ends, whichever comes first.
    /// A node that ends while no shutdown was asked for (an error, a panic, or even a
    /// clean return: a node runs until told to stop) triggers the shutdown of all the
    /// others; every thread is joined, the hub closed, and the result is the error of the
    /// node that ended first, naming it. After a requested shutdown: Ok, unless a node
    /// failed on the way out.
    pub fn supervise(self, shutdown: &Shutdown) -> anyhow::Result<()> {
        let first = loop {
            if shutdown.is_triggered() {
                break None;
            }
            if let Some(i) = self.threads.iter().position(|(_, t)| t.is_finished()) {
                eprintln!("the {} node ended: stopping all nodes", self.threads[i].0);
                shutdown.trigger();
                break Some(i);
            }
            std::thread::sleep(SUPERVISE_POLL);
        };
        self.join_all(first)
    }

    /// Joins every thread (after the shutdown signal), then closes the hub. The error of
    /// `first` (the node that ended unasked) comes first; else the first failure.
    fn join_all(self, first: Option<usize>) -> anyhow::Result<()> {
        let mut failure = None;
        let mut others = None;
        for (i, (name, thread)) in self.threads.into_iter().enumerate() {
            let outcome = match thread.join() {
                Ok(Ok(())) if Some(i) == first => Err(anyhow::anyhow!(
                    "the {name} node stopped although no shutdown was asked for"
                )),
                Ok(Ok(())) => Ok(()),
                Ok(Err(e)) => Err(e.context(format!("the {name} node failed"))),
                Err(panic) => Err(anyhow::anyhow!(
                    "the {name} node panicked: {}",
                    panic_message(&*panic)
                )),
            };
            if let Err(e) = outcome {
                if Some(i) == first {
                    failure = Some(e);
                } else {
                    eprintln!("error: {e:#}");
                    others.get_or_insert(e);
                }
            }
        }
        if let Some(hub) = self.hub {
            let _ = hub.close().wait();
        }
        match failure.or(others) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// The text of a panic's payload (`panic!("...")` gives a `&str` or a `String`).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".to_owned()
    }
}

/// A node thread whose result is an `anyhow` error, whatever the node's error type.
pub type NodeThread = std::thread::JoinHandle<anyhow::Result<()>>;

/// Turns a node's thread into a [`NodeThread`].
pub trait JoinResult {
    /// The thread, its error made an `anyhow::Error` (a panic stays a panic, for
    /// [`Running::supervise`] to report with its message).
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
            Err(panic) => std::panic::resume_unwind(panic),
        })
    }
}
