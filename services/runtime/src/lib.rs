//! What every zenarm node shares: the Zenoh command-line options turned into a
//! `zenoh::Config`, the shutdown signal a node's `run` is handed, logging set-up, and
//! loopback helpers for tests (sessions listening on `tcp/127.0.0.1:0`, multicast off).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use zenoh::Wait;

/// The endpoint a zenarm node listens on, and clients connect to, when nothing else is
/// configured: one well-known loopback port, so `zenarm-sim` in one terminal and
/// `zenarm obstacle ...` in another find each other with no options. (Tests never use
/// it: they listen on port 0.)
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Which side of the default connection a binary takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Nodes (`zenarm-sim`, `zenarm up`): listen on [`DEFAULT_ENDPOINT`] by default.
    Node,
    /// Clients (`zenarm obstacle`, `zenarm watch`): a Zenoh client session that
    /// connects to [`DEFAULT_ENDPOINT`] (or `--connect`); opening fails at once when
    /// nothing listens there.
    Client,
}

/// Zenoh options shared by every zenarm binary (flattened into each command line).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh config file (JSON5; see config/zenoh/). Default: a peer with multicast
    /// scouting off; nodes listen on tcp/127.0.0.1:7447, clients connect to it.
    #[arg(long, value_name = "FILE", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoints to connect to (e.g. tcp/127.0.0.1:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub connect: Vec<String>,
    /// Endpoints to listen on (e.g. tcp/127.0.0.1:0); repeatable.
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// Zenoh session mode, overriding the default (nodes: peer, clients: client) or the
    /// config file: `client` to reach the others through a router (the deployment
    /// shape: peers linked only through a router do not exchange data here, since gossip
    /// scouting is off), `peer` or `router`.
    #[arg(long, value_name = "MODE", value_parser = ["peer", "client", "router"], global = true)]
    pub zenoh_mode: Option<String>,
}

impl ZenohArgs {
    /// Whether any option was given (a command that runs on its own in-process network
    /// refuses them rather than ignore them).
    pub fn any_given(&self) -> bool {
        self.zenoh_config.is_some()
            || !self.connect.is_empty()
            || !self.listen.is_empty()
            || self.zenoh_mode.is_some()
    }

    /// The Zenoh config these options describe for a binary of `role`.
    pub fn to_config(&self, role: Role) -> anyhow::Result<zenoh::Config> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("cannot load Zenoh config {}: {e}", path.display()))?,
            None => match role {
                Role::Node if self.listen.is_empty() => {
                    loopback_config("peer", &[DEFAULT_ENDPOINT], &[])?
                }
                Role::Client if self.connect.is_empty() => {
                    loopback_config("client", &[], &[DEFAULT_ENDPOINT])?
                }
                Role::Client => loopback_config("client", &[], &[])?,
                Role::Node => loopback_config("peer", &[], &[])?,
            },
        };
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            insert(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if let Some(mode) = &self.zenoh_mode {
            insert(&mut config, "mode", &format!("{mode:?}"))?;
            if mode == "client" && self.listen.is_empty() && self.zenoh_config.is_none() {
                // A client listens nowhere; it connects (default: the default endpoint).
                insert(&mut config, "listen/endpoints", "[]")?;
                if self.connect.is_empty() {
                    insert(
                        &mut config,
                        "connect/endpoints",
                        &json_list(&[DEFAULT_ENDPOINT]),
                    )?;
                }
            }
        }
        Ok(config)
    }
}

impl ZenohArgs {
    /// The config of an in-process hub for several nodes (`zenarm up`): where a node
    /// would listen and connect, but in router mode, so that the nodes (clients of the
    /// hub) and outside clients all reach each other through it.
    pub fn hub_config(&self) -> anyhow::Result<zenoh::Config> {
        let mut config = self.to_config(Role::Node)?;
        insert(&mut config, "mode", "\"router\"")?;
        Ok(config)
    }
}

fn json_list(items: &[impl AsRef<str>]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{:?}", s.as_ref())).collect();
    format!("[{}]", quoted.join(","))
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    config
        .insert_json5(key, value)
        .map_err(|e| anyhow::anyhow!("Zenoh config {key} = {value}: {e}"))
}

/// A Zenoh config on loopback: `mode` ("peer", "client" or "router"), the given listen
/// and connect endpoints, multicast scouting and gossip off (nothing depends on the
/// network), no scouting delay at open (with the default 0.5 s, opens were seen to stall).
pub fn loopback_config(
    mode: &str,
    listen: &[&str],
    connect: &[&str],
) -> anyhow::Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    insert(&mut config, "mode", &format!("{mode:?}"))?;
    insert(&mut config, "listen/endpoints", &json_list(listen))?;
    insert(&mut config, "connect/endpoints", &json_list(connect))?;
    insert(&mut config, "scouting/multicast/enabled", "false")?;
    insert(&mut config, "scouting/gossip/enabled", "false")?;
    insert(&mut config, "scouting/delay", "0")?;
    Ok(config)
}

/// Opens a session (blocking; zenoh runs its own runtime threads).
///
/// Zenoh's receive limit (`transport/link/rx/max_message_size`, 1 GiB by default) is cut
/// to zenarm's largest message ([`zenarm_messages::MAX_MESSAGE_BYTES`]) unless the config
/// already sets a smaller one: a peer cannot make a zenarm node reassemble more.
pub fn open(mut config: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    limit_message_size(&mut config)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
}

/// The Zenoh config key of the receive limit.
pub const MAX_MESSAGE_SIZE_KEY: &str = "transport/link/rx/max_message_size";

/// Cuts the config's receive limit to [`zenarm_messages::MAX_MESSAGE_BYTES`] (a smaller
/// one is kept).
pub fn limit_message_size(config: &mut zenoh::Config) -> anyhow::Result<()> {
    let max = zenarm_messages::MAX_MESSAGE_BYTES;
    let current = config
        .get_json(MAX_MESSAGE_SIZE_KEY)
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok());
    if current.is_none_or(|c| c > max) {
        insert(config, MAX_MESSAGE_SIZE_KEY, &max.to_string())?;
    }
    Ok(())
}

/// The locators a session listens on, e.g. `tcp/127.0.0.1:40123`.
pub fn listening_endpoints(session: &zenoh::Session) -> Vec<String> {
    session
        .info()
        .locators()
        .wait()
        .iter()
        .map(|l| l.to_string())
        .collect()
}

/// A loopback test network: one router session listening on a port chosen by the OS, to
/// which every further session connects as a client (the deployment's star shape; peers
/// that listen nowhere were seen not to exchange data through the router).
#[derive(Debug)]
pub struct LoopbackNet {
    hub: zenoh::Session,
    endpoint: String,
}

impl LoopbackNet {
    /// Starts the hub session.
    pub fn new() -> anyhow::Result<Self> {
        let hub = open(loopback_config("router", &["tcp/127.0.0.1:0"], &[])?)?;
        let endpoint = listening_endpoints(&hub)
            .into_iter()
            .next()
            .context("the hub session reports no listening locator")?;
        Ok(Self { hub, endpoint })
    }

    /// The hub's endpoint, to connect other sessions (or processes) to.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// A config for a new client session connected to the hub.
    pub fn client_config(&self) -> anyhow::Result<zenoh::Config> {
        loopback_config("client", &[], &[&self.endpoint])
    }

    /// A new client session connected to the hub; waits (up to 5 s) until it sees it.
    pub fn session(&self) -> anyhow::Result<zenoh::Session> {
        let session = open(self.client_config()?)?;
        let deadline = Instant::now() + Duration::from_secs(5);
        while session.info().routers_zid().wait().next().is_none() {
            anyhow::ensure!(
                Instant::now() < deadline,
                "peer did not connect to {}",
                self.endpoint
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(session)
    }

    /// The hub session itself.
    pub fn hub(&self) -> &zenoh::Session {
        &self.hub
    }
}

/// Waits until a liveliness token on `key` is visible from `session`.
pub fn wait_alive(session: &zenoh::Session, key: &str, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        let replies = session
            .liveliness()
            .get(key)
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| anyhow::anyhow!("liveliness get {key}: {e}"))?;
        if let Ok(Some(reply)) = replies.recv_timeout(Duration::from_millis(600))
            && reply.result().is_ok()
        {
            return Ok(());
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "{key} did not come alive within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Declares a subscriber on `key` whose callback turns each payload into a `T` with
/// `convert` (dropping those it returns `None` for) and sends it into `tx`; the callback
/// does nothing else, so zenoh's threads are never held up. Keep the returned subscriber
/// alive as long as samples are wanted.
pub fn forward_samples<T: Send + 'static>(
    session: &zenoh::Session,
    key: String,
    tx: std::sync::mpsc::Sender<T>,
    convert: fn(&[u8]) -> Option<T>,
) -> Result<zenoh::pubsub::Subscriber<()>, NodeError> {
    let what = format!("subscribe to {key}");
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            if let Some(value) = convert(&sample.payload().to_bytes()) {
                let _ = tx.send(value);
            }
        })
        .wait()
        .map_err(NodeError::zenoh(what))
}

/// Asks the sim of robot `robot` for a snapshot of its world (a query on its read-only
/// `sim/snapshot` queryable, which needs no right to control the sim); `None` if no sim
/// answers one within `timeout`.
pub fn world_snapshot(
    session: &zenoh::Session,
    robot: &str,
    timeout: Duration,
) -> Option<zenarm_messages::WorldSnapshot> {
    use zenarm_messages::{ControlReply, ControlRequest, decode, encode, keys};
    let key = keys::snapshot(robot).ok()?;
    let payload = query_first(session, &key, encode(&ControlRequest::Snapshot), timeout).ok()??;
    match decode::<ControlReply>(&payload).ok()? {
        ControlReply::Snapshot(world) => Some(world),
        _ => None,
    }
}

/// Queries `key` with `payload` and returns the first reply's payload, waiting at most
/// `wait`: `None` when no reply came (nothing reachable serves the key, or what serves it
/// did not answer in time); an error when the query cannot be sent or the reply is an
/// error reply (its text, when it has one).
pub fn query_first(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    wait: Duration,
) -> anyhow::Result<Option<Vec<u8>>> {
    let replies = session
        .get(key.to_owned())
        .payload(payload)
        .timeout(wait)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot query {key}: {e}"))?;
    let Some(reply) = replies.recv_timeout(wait).ok().flatten() else {
        return Ok(None);
    };
    let sample = reply.result().map_err(|e| {
        let text = e
            .payload()
            .try_to_string()
            .map_or_else(|_| format!("{e:?}"), |t| t.into_owned());
        anyhow::anyhow!("{key} answered with an error: {text}")
    })?;
    Ok(Some(sample.payload().to_bytes().into_owned()))
}

/// Waits until `publisher` has at least one matching subscriber.
pub fn wait_matched(
    publisher: &zenoh::pubsub::Publisher<'_>,
    timeout: Duration,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        let matched = publisher
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false);
        if matched {
            return Ok(());
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "nothing subscribes to {} (waited {timeout:?})",
            publisher.key_expr()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A shutdown signal: cheap to clone, set once, polled by node loops.
#[derive(Debug, Clone, Default)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// A signal not yet set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks every holder to stop.
    pub fn trigger(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether stopping was asked for.
    pub fn is_triggered(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl Shutdown {
    /// A signal that is triggered by Ctrl-C (SIGINT) or SIGTERM, for binaries.
    pub fn on_signals() -> anyhow::Result<Self> {
        let shutdown = Self::new();
        let trigger = shutdown.clone();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .build()
            .context("cannot start the signal watcher")?;
        std::thread::Builder::new()
            .name("zenarm-signals".into())
            .spawn(move || {
                runtime.block_on(async {
                    #[cfg(unix)]
                    {
                        use tokio::signal::unix::{SignalKind, signal};
                        let Ok(mut term) = signal(SignalKind::terminate()) else {
                            let _ = tokio::signal::ctrl_c().await;
                            return;
                        };
                        tokio::select! {
                            _ = tokio::signal::ctrl_c() => {}
                            _ = term.recv() => {}
                        }
                    }
                    #[cfg(not(unix))]
                    let _ = tokio::signal::ctrl_c().await;
                });
                tracing::info!("shutdown requested");
                trigger.trigger();
            })
            .context("cannot start the signal watcher")?;
        Ok(shutdown)
    }
}

/// Why a node could not start or went down: one error type for every node (sim,
/// reactive, optimizer), each variant keeping its cause as its `source`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// The robot model could not be loaded.
    #[error(transparent)]
    Model(#[from] zenarm_model::ModelError),
    /// The node's own state could not be built from the config (the sim's world, say).
    #[error("cannot build the {node} node")]
    Build {
        /// The node.
        node: &'static str,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A key expression could not be formed (a bad robot or source name).
    #[error("bad key expression")]
    Key(#[from] zenarm_messages::keys::KeyError),
    /// Zenoh refused an operation: a declaration, a put, closing the session.
    #[error("zenoh: cannot {what}")]
    Zenoh {
        /// What the node was doing ("declare a publisher on zenarm/panda/sim/state").
        what: String,
        /// Zenoh's error.
        #[source]
        source: zenoh::Error,
    },
}

impl NodeError {
    /// The error for a Zenoh call that failed while the node tried to do `what`, for
    /// `map_err`: `.map_err(NodeError::zenoh("declare the liveliness token"))`.
    pub fn zenoh(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> Self {
        let what = what.into();
        move |source| Self::Zenoh { what, source }
    }
}

/// The Zenoh session a node runs on: its own (closed when the node ends), or one it
/// shares with other nodes of the process (left open: several robots' nodes on one
/// session deliver to each other in-process, without a network hop).
#[derive(Debug, Clone)]
pub enum NodeSession {
    /// The node's own session, closed when the node ends.
    Own(zenoh::Session),
    /// A session shared with other nodes; the node only undeclares what it declared.
    Shared(zenoh::Session),
}

impl NodeSession {
    /// `session`, shared with other nodes (a clone of the handle).
    pub fn shared(session: &zenoh::Session) -> Self {
        Self::Shared(session.clone())
    }

    /// The session the node runs on.
    pub fn session(&self) -> &zenoh::Session {
        match self {
            Self::Own(s) | Self::Shared(s) => s,
        }
    }

    /// Ends the node's hold on the session: closes it if it is the node's own (a shared
    /// one stays open).
    pub fn close(self) -> Result<(), NodeError> {
        match self {
            Self::Own(s) => s
                .close()
                .wait()
                .map_err(NodeError::zenoh("close the session")),
            Self::Shared(_) => Ok(()),
        }
    }
}

impl From<zenoh::Session> for NodeSession {
    fn from(session: zenoh::Session) -> Self {
        Self::Own(session)
    }
}

/// Runs a node on a thread of its own named `name`: `run(&session, &shutdown)` until the
/// signal, then closes `session` if it is the node's own; the thread returns what `run`
/// returned, or else the close error. One lifecycle for every node (sim, reactive,
/// optimizer).
pub fn spawn_node(
    name: &str,
    session: impl Into<NodeSession>,
    shutdown: Shutdown,
    run: impl FnOnce(&zenoh::Session, &Shutdown) -> Result<(), NodeError> + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<Result<(), NodeError>>> {
    let session = session.into();
    std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            let result = run(session.session(), &shutdown);
            result.and(session.close())
        })
}

/// A node binary's `main`: logging ([`init_logging`]), then `run`; an error is printed
/// with its causes and the process exits with status 1.
pub fn node_main(run: impl FnOnce() -> anyhow::Result<()>) -> std::process::ExitCode {
    init_logging();
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Opens the Zenoh session a node binary was asked for (`zenoh`, as a peer node), runs
/// `node` on it until SIGINT or SIGTERM, then closes the session.
pub fn run_until_signalled(
    zenoh: &ZenohArgs,
    node: impl FnOnce(&zenoh::Session, &Shutdown) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let session = open(zenoh.to_config(Role::Node)?)?;
    let shutdown = Shutdown::on_signals()?;
    node(&session, &shutdown)?;
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
    Ok(())
}

/// Logging to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_logging() {
    init_logging_with("info");
}

/// Logging to stderr, filtered by `RUST_LOG` (default `default`, an `EnvFilter`
/// directive such as `warn`).
pub fn init_logging_with(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::SpinReceiver;
    use std::sync::mpsc::channel;
    use std::time::Duration;

    #[test]
    fn a_spin_receiver_stops_spinning_when_inputs_are_far_apart_and_queued_ones_change_nothing() {
        let (tx, rx) = channel::<u32>();
        let mut r = SpinReceiver::new(Duration::from_micros(100));
        assert!(r.is_spinning());
        // An input 20 ms away (realtime's period apart): no spin for the next one.
        let sender = tx.clone();
        let later = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            sender.send(1).ok();
        });
        assert_eq!(r.recv(&rx, Duration::from_secs(10)), Ok(1));
        later.join().ok();
        assert!(!r.is_spinning());
        // Inputs already queued (a state's distances right behind it) change nothing.
        tx.send(2).ok();
        assert_eq!(r.recv(&rx, Duration::from_secs(10)), Ok(2));
        assert!(!r.is_spinning());
        // An input that comes within twice the spin (here a spin of 1 s): spinning again.
        let mut r = SpinReceiver::new(Duration::from_secs(1));
        let sender = tx.clone();
        let soon = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(1));
            sender.send(3).ok();
        });
        assert_eq!(r.recv(&rx, Duration::from_secs(10)), Ok(3));
        soon.join().ok();
        assert!(r.is_spinning());
        // No spin configured: never.
        let mut r = SpinReceiver::new(Duration::ZERO);
        tx.send(4).ok();
        assert_eq!(r.recv(&rx, Duration::from_secs(10)), Ok(4));
        assert!(!r.is_spinning());
        drop(tx);
        assert!(r.recv(&rx, Duration::from_millis(10)).is_err());
    }

    use super::*;

    fn get(config: &zenoh::Config) -> anyhow::Result<String> {
        config
            .get_json(MAX_MESSAGE_SIZE_KEY)
            .map_err(|e| anyhow::anyhow!("{e}"))
    }

    #[test]
    fn the_receive_limit_is_cut_to_zenarms_largest_message() -> anyhow::Result<()> {
        let max = zenarm_messages::MAX_MESSAGE_BYTES;
        let mut config = loopback_config("peer", &[], &[])?;
        assert_eq!(
            get(&config)?.trim(),
            (1usize << 30).to_string(),
            "Zenoh's default"
        );
        limit_message_size(&mut config)?;
        assert_eq!(get(&config)?.trim(), max.to_string());
        // A smaller limit set by the user stays.
        insert(&mut config, MAX_MESSAGE_SIZE_KEY, "100000")?;
        limit_message_size(&mut config)?;
        assert_eq!(get(&config)?.trim(), "100000");
        Ok(())
    }
}

/// Takes a node's inputs from its channel, spinning up to `spin` for each before it
/// blocks, but only while the inputs it had to wait for came within twice `spin`
/// (lockstep, where the next input follows an answer within the other node's step): an
/// input that comes within the spin costs no thread wake-up. When they come further apart
/// (realtime, a period between states) it blocks at once, and spins again after a short
/// wait. Inputs already queued (a state's distances right behind it) change nothing.
#[derive(Debug, Clone)]
pub struct SpinReceiver {
    spin: Duration,
    spinning: bool,
}

impl SpinReceiver {
    /// Spinning up to `spin` (zero: never).
    pub fn new(spin: Duration) -> Self {
        Self {
            spin,
            spinning: !spin.is_zero(),
        }
    }

    /// Whether the next wait starts with a spin.
    pub fn is_spinning(&self) -> bool {
        self.spinning
    }

    /// The next input, or the channel's timeout or disconnection after `timeout`.
    pub fn recv<T>(
        &mut self,
        rx: &std::sync::mpsc::Receiver<T>,
        timeout: Duration,
    ) -> Result<T, std::sync::mpsc::RecvTimeoutError> {
        use std::sync::mpsc::{RecvTimeoutError, TryRecvError};
        match rx.try_recv() {
            Ok(input) => return Ok(input),
            Err(TryRecvError::Disconnected) => return Err(RecvTimeoutError::Disconnected),
            Err(TryRecvError::Empty) => {}
        }
        let waiting = Instant::now();
        let received = (|| {
            if self.spinning {
                let until = waiting + self.spin;
                loop {
                    match rx.try_recv() {
                        Ok(input) => return Ok(input),
                        Err(TryRecvError::Disconnected) => {
                            return Err(RecvTimeoutError::Disconnected);
                        }
                        Err(TryRecvError::Empty) if Instant::now() >= until => break,
                        Err(TryRecvError::Empty) => std::hint::spin_loop(),
                    }
                }
            }
            rx.recv_timeout(timeout.saturating_sub(waiting.elapsed()))
        })();
        self.spinning = !self.spin.is_zero() && waiting.elapsed() <= 2 * self.spin;
        received
    }
}
