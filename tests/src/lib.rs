//! Shared helpers for zenarm's integration tests: locating the repository, and running
//! nodes in-process on a loopback Zenoh network (sessions on `tcp/127.0.0.1:0`, multicast
//! off), with a timeout on every wait and an orderly teardown.

use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenarm_config::Config;
use zenarm_messages::{
    Message, ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape, decode, encode,
};
use zenarm_runtime::{LoopbackNet, Shutdown};
use zenarm_sim::SimNode;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// The repository root (the workspace folder).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// The wire bytes of an obstacle update putting a sphere at `position` (its shape set
/// to `radius` m, or kept with `None`), tagged for tick `apply_at_tick` (`None`: at once).
pub fn sphere_update(
    position: [f64; 3],
    apply_at_tick: Option<u64>,
    radius: Option<f64>,
) -> Vec<u8> {
    encode(&ObstacleUpdate {
        apply_at_tick,
        action: ObstacleAction::Set {
            pose: Pose::at(position),
            shape: radius.map(|r| Shape::Primitive(Primitive::Sphere { radius_m: r })),
        },
    })
}

/// A scratch folder of this test process, `<temp>/zenarm-<label>-<pid>`: emptied when
/// made, removed when dropped, kept when the test is panicking (for a look).
pub struct ScratchDir(PathBuf);

impl ScratchDir {
    /// Makes the (empty) folder for `label`.
    pub fn new(label: &str) -> std::io::Result<Self> {
        let path = std::env::temp_dir().join(format!("zenarm-{label}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path)?;
        Ok(Self(path))
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// A path in the folder.
    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A file of the repository as text.
pub fn read_repo_file(relative: &str) -> std::io::Result<String> {
    std::fs::read_to_string(repo_root().join(relative))
}

/// The shell commands inside the first fenced code block that follows the heading
/// `heading` in a Markdown text, without trailing `# comments`.
pub fn commands_under_heading(markdown: &str, heading: &str) -> Vec<String> {
    let mut lines = markdown.lines().skip_while(|l| l.trim() != heading);
    let mut commands = Vec::new();
    let mut in_block = false;
    for line in lines.by_ref() {
        if line.starts_with("```") {
            if in_block {
                break;
            }
            in_block = true;
            continue;
        }
        if in_block {
            let command = line.split(" #").next().unwrap_or("").trim();
            if !command.is_empty() {
                commands.push(command.to_owned());
            }
        }
    }
    commands
}

/// A node running on its own thread with its own session; stopped and joined on drop.
pub struct RunningNode {
    shutdown: Shutdown,
    thread: Option<JoinHandle<Result<(), zenarm_sim::NodeError>>>,
}

impl RunningNode {
    /// Stops the node and returns what its `run` returned.
    pub fn stop(mut self) -> anyhow::Result<()> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> anyhow::Result<()> {
        self.shutdown.trigger();
        match self.thread.take() {
            Some(thread) => Ok(thread
                .join()
                .map_err(|_| anyhow::anyhow!("the node thread panicked"))??),
            None => Ok(()),
        }
    }
}

impl Drop for RunningNode {
    fn drop(&mut self) {
        let _ = self.stop_inner();
    }
}

/// Starts the sim node with `config` on a new session of `net`.
pub fn start_sim(net: &LoopbackNet, config: &Config) -> anyhow::Result<RunningNode> {
    zenarm_runtime::init_logging();
    let node = SimNode::new(config)?;
    let session = net.session()?;
    let shutdown = Shutdown::new();
    let thread = node.spawn(session, shutdown.clone())?;
    let running = RunningNode {
        shutdown,
        thread: Some(thread),
    };
    wait_alive(
        net.hub(),
        &config.robot.name,
        "sim",
        Duration::from_secs(10),
    )?;
    Ok(running)
}

/// An outside client's session on the hub of a running `zenarm up` (its
/// `hub_endpoint()`; `None` when it has none).
pub fn client_of(hub_endpoint: Option<&str>) -> anyhow::Result<zenoh::Session> {
    let endpoint = hub_endpoint.ok_or_else(|| anyhow::anyhow!("no hub endpoint"))?;
    zenarm_runtime::open(zenarm_runtime::loopback_config("client", &[], &[endpoint])?)
}

/// Waits until the liveliness token of `node` is visible from `session`.
pub fn wait_alive(
    session: &zenoh::Session,
    robot: &str,
    node: &str,
    timeout: Duration,
) -> anyhow::Result<()> {
    zenarm_runtime::wait_alive(
        session,
        &zenarm_messages::keys::alive(robot, node)?,
        timeout,
    )
}

/// A subscriber that decodes every sample as `M`.
pub struct Inbox<M> {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    _message: std::marker::PhantomData<M>,
}

impl<M: Message> Inbox<M> {
    /// Subscribes `session` to `key` (buffering up to 100k samples).
    pub fn new(session: &zenoh::Session, key: &str) -> anyhow::Result<Self> {
        let subscriber = session
            .declare_subscriber(key.to_owned())
            .with(zenoh::handlers::FifoChannel::new(100_000))
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe {key}: {e}"))?;
        Ok(Self {
            subscriber,
            _message: std::marker::PhantomData,
        })
    }

    /// The next message, waiting at most `timeout`. Undecodable samples are an error.
    pub fn next(&self, timeout: Duration) -> anyhow::Result<(String, M)> {
        let sample = self
            .subscriber
            .recv_timeout(timeout)
            .map_err(|e| anyhow::anyhow!("receive: {e}"))?
            .ok_or_else(|| anyhow::anyhow!("nothing received within {timeout:?}"))?;
        let message = decode::<M>(&sample.payload().to_bytes())?;
        Ok((sample.key_expr().as_str().to_owned(), message))
    }

    /// The next message satisfying `accept`, waiting at most `timeout` in all.
    pub fn next_matching(
        &self,
        timeout: Duration,
        mut accept: impl FnMut(&M) -> bool,
    ) -> anyhow::Result<M> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            anyhow::ensure!(!left.is_zero(), "no matching message within {timeout:?}");
            let (_, message) = self.next(left)?;
            if accept(&message) {
                return Ok(message);
            }
        }
    }

    /// Everything already received, without waiting.
    pub fn drain(&self) -> Vec<M> {
        let mut out = Vec::new();
        while let Ok(Some(sample)) = self.subscriber.try_recv() {
            if let Ok(message) = decode::<M>(&sample.payload().to_bytes()) {
                out.push(message);
            }
        }
        out
    }
}

/// The minimum distance to the first obstacle of each Distances message (ticks without
/// an obstacle are skipped).
pub fn first_obstacle_distances(stream: &[zenarm_messages::Distances]) -> Vec<f64> {
    stream
        .iter()
        .filter_map(|d| {
            d.obstacles
                .first()
                .and_then(|o| o.closest_capsule())
                .map(|c| c.distance_m)
        })
        .collect()
}

/// Sends a control request to the sim and decodes its reply.
pub fn control(
    session: &zenoh::Session,
    robot: &str,
    request: &zenarm_messages::ControlRequest,
) -> anyhow::Result<zenarm_messages::ControlReply> {
    control_bytes(session, robot, zenarm_messages::encode(request))
}

/// Sends raw bytes as a control request to the sim and decodes its reply.
pub fn control_bytes(
    session: &zenoh::Session,
    robot: &str,
    payload: Vec<u8>,
) -> anyhow::Result<zenarm_messages::ControlReply> {
    let key = zenarm_messages::keys::control(robot)?;
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(10))
        .wait()
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let reply = replies
        .recv_timeout(Duration::from_secs(10))
        .map_err(|e| anyhow::anyhow!("reply: {e}"))?
        .ok_or_else(|| anyhow::anyhow!("no reply to the control request"))?;
    let sample = reply
        .result()
        .map_err(|e| anyhow::anyhow!("error reply: {:?}", e.payload().try_to_string()))?;
    Ok(decode(&sample.payload().to_bytes())?)
}

/// Puts raw bytes on a key.
pub fn put(session: &zenoh::Session, key: &str, bytes: Vec<u8>) -> anyhow::Result<()> {
    session
        .put(key.to_owned(), bytes)
        .wait()
        .map_err(|e| anyhow::anyhow!("put {key}: {e}"))
}
