//! `zenarm up`: runs the chosen nodes in this process, for one robot or a fleet
//! (`--robots r1,r2,...` or `robot.fleet`), until Ctrl-C or SIGTERM; then each node
//! undeclares what it declared (its liveliness token among them). A node that ends before
//! that (an error, a panic) stops its robot's other nodes, and `up` exits non-zero with a
//! message naming it: a sim must not run on without its controller, unnoticed. The other
//! robots of a fleet run on; `up` ends when every robot has stopped.
//!
//! ```text
//! zenarm up                          # every node: sim, reactive and optimizer
//! zenarm up --only sim --mode lockstep
//! zenarm up --only reactive --connect tcp/192.168.1.10:7447   # a controller elsewhere
//! zenarm up --only sim,reactive --robots r1,r2,r3,r4          # four robots, one process
//! ```
//!
//! One node listens as a Zenoh peer on the endpoint (default `tcp/127.0.0.1:7447`).
//! Several nodes (of one robot or of many) share one Zenoh session, a router listening
//! there: outside clients reach every node through the one endpoint, and the nodes of the
//! process deliver to each other in-process, without a network hop or a thread of
//! Zenoh's between them. Each robot's nodes are still their own to the outside: their
//! keys under `zenarm/<robot>/`, their liveliness, their schedule. With `--zenoh-config
//! FILE`, every node opens its own session from that file instead (its own credentials
//! for an ACL router). In realtime the robots' sims tick on one stepping thread, one
//! wake-up per period for all (`sim.shared_thread`, default true).

use std::time::Duration;

use anyhow::Context;

use zenarm_config::{Config, TimeMode};
use zenarm_reactive::ReactiveNode;
use zenarm_runtime::{NodeSession, Role, Shutdown, ZenohArgs};
use zenarm_sim::SimNode;
use zenoh::Wait;

use crate::UsageError;

/// The nodes zenarm runs.
pub const NODES: [&str; 3] = ["sim", "reactive", "optimizer"];

/// Most robots one `zenarm up` runs.
pub const MAX_ROBOTS: usize = zenarm_config::MAX_FLEET;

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

/// The robots of a `--robots` list (comma-separated names, each a key segment, no
/// repeats, at most [`MAX_ROBOTS`]).
pub fn robots(list: &str) -> Result<Vec<String>, UsageError> {
    let mut names: Vec<String> = Vec::new();
    for name in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        zenarm_messages::validate_id(name)
            .map_err(|e| UsageError(format!("--robots: {name:?} is not a robot name: {e}")))?;
        if names.iter().any(|n| n == name) {
            return Err(UsageError(format!("--robots names {name:?} twice")));
        }
        names.push(name.to_owned());
    }
    if names.is_empty() {
        return Err(UsageError("--robots names no robot".into()));
    }
    if names.len() > MAX_ROBOTS {
        return Err(UsageError(format!(
            "--robots names {} robots; at most {MAX_ROBOTS}",
            names.len()
        )));
    }
    Ok(names)
}

/// Runs the nodes until a signal arrives, or until they end on their own (an error or a
/// panic: its robot's other nodes are stopped, and when no robot runs any more every
/// node is joined and the error names the node that ended first;
/// [`Running::supervise`]).
pub fn run(
    config: &Config,
    zenoh: &ZenohArgs,
    nodes: &[&str],
    mode: Option<TimeMode>,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals()?;
    start(config, zenoh, nodes, mode, &shutdown)?.supervise(&shutdown)
}

/// The nodes of a `zenarm up`, each on its thread, with their robots (and the
/// in-process hub, if any).
#[derive(Debug)]
pub struct Running {
    threads: Vec<Supervised>,
    /// Each robot and the signal that stops its nodes.
    robots: Vec<(String, Shutdown)>,
    hub: Option<zenoh::Session>,
    hub_endpoint: Option<String>,
}

/// A node thread under supervision.
#[derive(Debug)]
struct Supervised {
    /// Its robot; `None`: a node of the whole process (its end stops every robot).
    robot: Option<usize>,
    name: String,
    thread: NodeThread,
}

impl Supervised {
    /// "the sim node", or "robot r2's sim node" in a fleet.
    fn label(&self, robots: &[(String, Shutdown)]) -> String {
        match self.robot {
            Some(r) if robots.len() > 1 => format!("robot {}'s {} node", robots[r].0, self.name),
            _ => format!("the {} node", self.name),
        }
    }
}

/// How often [`Running::supervise`] looks at the node threads.
const SUPERVISE_POLL: Duration = Duration::from_millis(20);

/// The robots `config` runs: `robot.fleet`, or else the one robot `robot.name`.
pub fn fleet(config: &Config) -> Vec<String> {
    if config.robot.fleet.is_empty() {
        vec![config.robot.name.clone()]
    } else {
        config.robot.fleet.clone()
    }
}

/// Starts `nodes` for every robot of `config` ([`fleet`]), each node on a thread of its
/// own (the realtime sims of several robots on one: `sim.shared_thread`), all stopped by
/// `shutdown` (through [`Running::supervise`]). When one cannot be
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
    let robots = fleet(&config);
    let hub = if nodes.len() * robots.len() > 1 && zenoh.zenoh_config.is_none() {
        Some(zenarm_runtime::open(zenoh.hub_config()?)?)
    } else {
        None
    };
    let hub_endpoint = hub
        .as_ref()
        .and_then(|h| zenarm_runtime::listening_endpoints(h).into_iter().next());
    let mut running = Running {
        threads: Vec::new(),
        robots: robots
            .iter()
            .map(|r| (r.clone(), Shutdown::new()))
            .collect(),
        hub,
        hub_endpoint,
    };
    // Realtime sims of several robots tick on one stepping thread (`sim.shared_thread`).
    let shared_sims = nodes.contains(&"sim")
        && robots.len() > 1
        && config.sim.mode == TimeMode::Realtime
        && config.sim.shared_thread;
    if shared_sims && let Err(e) = running.start_shared_sims(&config, zenoh) {
        shutdown.trigger();
        let _ = running.join_all(&[]);
        return Err(e.context("cannot start the robots' sims"));
    }
    for (r, robot) in robots.iter().enumerate() {
        let mut config = config.clone();
        config.robot.name = robot.clone();
        let robot_shutdown = running.robots[r].1.clone();
        for &name in nodes {
            if shared_sims && name == "sim" {
                continue;
            }
            match running.start_one(&config, zenoh, name, &robot_shutdown) {
                Ok(thread) => running.threads.push(Supervised {
                    robot: Some(r),
                    name: name.to_owned(),
                    thread,
                }),
                Err(e) => {
                    shutdown.trigger();
                    // The start error is the one to report; the others stop on the signal.
                    let _ = running.join_all(&[]);
                    let context = if robots.len() > 1 {
                        format!("cannot start robot {robot}'s {name} node")
                    } else {
                        format!("cannot start the {name} node")
                    };
                    return Err(e.context(context));
                }
            }
        }
    }
    Ok(running)
}

impl Running {
    /// A session for one node: the hub's, or one of its own.
    fn session(&self, zenoh: &ZenohArgs) -> anyhow::Result<NodeSession> {
        Ok(match &self.hub {
            Some(hub) => NodeSession::shared(hub),
            None => NodeSession::Own(zenarm_runtime::open(zenoh.to_config(Role::Node)?)?),
        })
    }

    /// Starts every robot's sim on one stepping thread ([`SimNode::spawn_shared`]), each
    /// supervised as its robot's sim node.
    fn start_shared_sims(&mut self, config: &Config, zenoh: &ZenohArgs) -> anyhow::Result<()> {
        let mut members = Vec::new();
        for (robot, robot_shutdown) in &self.robots {
            let mut config = config.clone();
            config.robot.name = robot.clone();
            let node = SimNode::new(&config)
                .map_err(anyhow::Error::from)
                .with_context(|| format!("robot {robot}'s sim"))?;
            members.push((node, self.session(zenoh)?, robot_shutdown.clone()));
        }
        for (r, handle) in SimNode::spawn_shared(members)?.into_iter().enumerate() {
            self.threads.push(Supervised {
                robot: Some(r),
                name: "sim".to_owned(),
                thread: handle.join_result(),
            });
        }
        Ok(())
    }

    fn start_one(
        &self,
        config: &Config,
        zenoh: &ZenohArgs,
        name: &str,
        shutdown: &Shutdown,
    ) -> anyhow::Result<NodeThread> {
        let session = || self.session(zenoh);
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

    /// Adds a node thread to supervise with the others, a node of the whole process:
    /// its end stops every robot.
    pub fn add(&mut self, name: &str, thread: NodeThread) {
        self.threads.push(Supervised {
            robot: None,
            name: name.to_owned(),
            thread,
        });
    }

    /// Adds a node thread to supervise as one of `robot`'s nodes: its end stops that
    /// robot's nodes only (with several robots).
    pub fn add_to(&mut self, robot: &str, name: &str, thread: NodeThread) -> anyhow::Result<()> {
        let r = self
            .robots
            .iter()
            .position(|(n, _)| n == robot)
            .ok_or_else(|| anyhow::anyhow!("no robot {robot:?} runs here"))?;
        self.threads.push(Supervised {
            robot: Some(r),
            name: name.to_owned(),
            thread,
        });
        Ok(())
    }

    /// The signal that stops `robot`'s nodes, for a node of the caller's own added with
    /// [`Running::add_to`].
    pub fn robot_shutdown(&self, robot: &str) -> Option<Shutdown> {
        self.robots
            .iter()
            .find(|(n, _)| n == robot)
            .map(|(_, s)| s.clone())
    }

    /// The in-process hub's endpoint, where outside clients reach the nodes (None: one
    /// node, or `--zenoh-config`).
    pub fn hub_endpoint(&self) -> Option<&str> {
        self.hub_endpoint.as_deref()
    }

    /// The in-process hub session every node shares (None: one node, or
    /// `--zenoh-config`), for a caller's own in-process clients.
    pub fn hub(&self) -> Option<&zenoh::Session> {
        self.hub.as_ref()
    }

    /// Waits until `shutdown` is triggered or no robot runs any more. A node that ends
    /// while no shutdown was asked for (an error, a panic, or even a clean return: a node
    /// runs until told to stop) stops its robot's other nodes (with one robot, or a node
    /// of the whole process: every node); the other robots run on. Then every thread is
    /// joined, the hub closed, and the result is the error of the node that ended first,
    /// naming it (every other failure is printed). After a requested shutdown: Ok, unless
    /// a node failed on the way out.
    pub fn supervise(self, shutdown: &Shutdown) -> anyhow::Result<()> {
        let mut ended: Vec<usize> = Vec::new();
        let mut stopped = vec![false; self.robots.len()];
        while !shutdown.is_triggered() {
            for (i, node) in self.threads.iter().enumerate() {
                if !node.thread.is_finished() || ended.contains(&i) {
                    continue;
                }
                match node.robot {
                    Some(r) if self.robots.len() > 1 => {
                        if !stopped[r] {
                            eprintln!(
                                "{} ended: stopping robot {}'s nodes (the other robots run on)",
                                node.label(&self.robots),
                                self.robots[r].0
                            );
                            stopped[r] = true;
                            self.robots[r].1.trigger();
                            ended.push(i);
                        }
                    }
                    _ => {
                        eprintln!("{} ended: stopping all nodes", node.label(&self.robots));
                        ended.push(i);
                        shutdown.trigger();
                    }
                }
            }
            if stopped.iter().all(|s| *s) {
                shutdown.trigger();
            }
            if !shutdown.is_triggered() {
                std::thread::sleep(SUPERVISE_POLL);
            }
        }
        self.join_all(&ended)
    }

    /// Stops every robot's nodes, joins every thread, then closes the hub. The error of
    /// the first of `ended` (the nodes that ended unasked) comes first; else the first
    /// failure.
    fn join_all(self, ended: &[usize]) -> anyhow::Result<()> {
        for (_, robot_shutdown) in &self.robots {
            robot_shutdown.trigger();
        }
        let mut failures: Vec<(usize, anyhow::Error)> = Vec::new();
        for (i, node) in self.threads.into_iter().enumerate() {
            let label = node.label(&self.robots);
            let outcome = match node.thread.join() {
                Ok(Ok(())) if ended.contains(&i) => Err(anyhow::anyhow!(
                    "{label} stopped although no shutdown was asked for"
                )),
                Ok(Ok(())) => Ok(()),
                Ok(Err(e)) => Err(e.context(format!("{label} failed"))),
                Err(panic) => Err(anyhow::anyhow!(
                    "{label} panicked: {}",
                    panic_message(&*panic)
                )),
            };
            if let Err(e) = outcome {
                failures.push((i, e));
            }
        }
        if let Some(hub) = self.hub {
            let _ = hub.close().wait();
        }
        // The node that ended first leads; every other failure is printed.
        let lead = ended
            .first()
            .and_then(|first| failures.iter().position(|(i, _)| i == first))
            .unwrap_or(0);
        if failures.is_empty() {
            return Ok(());
        }
        let (_, error) = failures.remove(lead);
        for (_, other) in &failures {
            eprintln!("error: {other:#}");
        }
        Err(error)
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
