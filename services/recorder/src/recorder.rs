//! The recorder's core: one zenarm sample in, Foxglove channels out. No I/O of its own:
//! it logs on the channels of a Foxglove [`Context`], and whatever sinks the caller
//! attached to that context (an MCAP file, the WebSocket server, both) receive it.

use std::collections::BTreeMap;
use std::sync::Arc;

use foxglove::messages::{FrameTransforms, JointStates, Log, SceneUpdate, Timestamp};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use zenarm_messages::{
    Distances, JointState, JointTarget, MessageKind, NodeStatus, ObstacleUpdate, PROTOCOL_VERSION,
    SimEvent, SimEventKind, WorldSnapshot, decode, keys, peek_kind,
};
use zenarm_model::Robot;

use crate::scene::{ObstacleBook, RobotScene, timestamp};

/// Message encoding of the raw channels: the zenarm wire frame exactly as it travelled
/// (`[u16 LE protocol version][u16 LE kind][bincode body]`, `messages/README.md`).
pub const RAW_ENCODING: &str = "zenarm.wire";

/// Prefix of the raw channels' topics: `/raw/<zenoh key>`.
pub const RAW_PREFIX: &str = "/raw/";

/// Metadata key of a raw channel holding its Zenoh key expression.
pub const META_ZENOH_KEY: &str = "zenoh_key";

/// Metadata key of a raw channel holding the wire protocol version it was recorded with.
pub const META_PROTOCOL_VERSION: &str = "protocol_version";

/// Most distinct Zenoh keys a [`Recorder`] takes by default ([`Recorder::with_max_keys`]):
/// a robot's traffic has a few dozen (the sim's streams, a `cmd/` and `status/` key per
/// node, an `obstacles/<id>` key per obstacle, which the sim caps far below this), so
/// only a client publishing on ever new keys reaches it. Every key costs a raw channel and
/// entries in the per-key maps; beyond the cap a sample on a new key is counted
/// ([`RecordStats::dropped_samples`]) and dropped, with a warning, and the keys already
/// known are recorded as before.
pub const MAX_KEYS: usize = 4096;

/// The Foxglove topics the recorder writes (besides one raw channel per Zenoh key).
pub mod topics {
    /// `foxglove.FrameTransforms`: every link frame in the world, once per JointState.
    pub const TF: &str = "/tf";
    /// `foxglove.JointStates`: measured joint positions, velocities and torques, one per
    /// tick.
    pub const JOINT_STATES: &str = "/joint_states";
    /// `foxglove.SceneUpdate`: the robot's collision capsules, locked to the link frames.
    pub const COLLISION: &str = "/robot/collision";
    /// `foxglove.SceneUpdate`: the obstacles in the world frame.
    pub const OBSTACLES: &str = "/obstacles";
    /// JSON: minimum distance per tick, and per obstacle with its closest link.
    pub const DISTANCES: &str = "/distances";
    /// `foxglove.Log`: the sim's events.
    pub const EVENTS: &str = "/events";
    /// Prefix of `foxglove.JointStates` topics of joint targets: `/targets/<source>`.
    pub const TARGETS_PREFIX: &str = "/targets/";
    /// Prefix of JSON topics of node statuses: `/status/<node>`.
    pub const STATUS_PREFIX: &str = "/status/";
}

/// Which time a message is logged at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogClock {
    /// When the recorder received it (nanoseconds since the Unix epoch).
    Wall,
    /// `epoch_ns` plus the latest simulated time seen in the stream: a lockstep run,
    /// which goes faster than real time, is recorded on the sim's own clock, so that
    /// playback in Foxglove and `zenarm replay` run at the simulated rate.
    Sim {
        /// Log time of simulated time zero, ns since the Unix epoch.
        epoch_ns: u64,
    },
}

/// What the recorder has taken in.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Samples taken, per Zenoh key.
    pub samples: BTreeMap<String, u64>,
    /// Samples whose payload did not decode (recorded raw only).
    pub undecodable: u64,
    /// Zenoh DELETE samples taken (recorded raw as empty payloads).
    pub deletes: u64,
    /// JointStates taken (repeats of a tick included: a lockstep sim that waits re-sends
    /// its state).
    pub joint_states: u64,
    /// Tick of the newest JointState.
    pub last_state_tick: Option<u64>,
    /// Ticks between the first and the newest JointState whose state never arrived.
    /// A realtime sim publishes with Zenoh's dropping congestion control, so a subscriber
    /// that cannot keep up loses samples; a lockstep sim blocks instead, so a lockstep
    /// run's recording misses none.
    pub missed_ticks: u64,
    /// Newest tick seen per key, for the keys whose messages carry one (state, distances,
    /// events, targets, statuses).
    pub last_tick: BTreeMap<String, u64>,
    /// Samples dropped unrecorded because they came on a new key once the recorder knew
    /// as many keys as its cap ([`MAX_KEYS`] by default).
    pub dropped_samples: u64,
}

const DISTANCES_SCHEMA: &str = r#"{
  "title": "zenarm distances",
  "type": "object",
  "properties": {
    "tick": {"type": "integer"},
    "sim_time_s": {"type": "number"},
    "min_distance_m": {"type": ["number", "null"], "description": "smallest signed distance, robot capsules to obstacles"},
    "obstacles": {"type": "array", "items": {"type": "object", "properties": {
      "id": {"type": "string"},
      "distance_m": {"type": "number"},
      "closest_link": {"type": "string"}
    }}}
  }
}"#;

const STATUS_SCHEMA: &str = r#"{
  "title": "zenarm node status (messages/README.md, NodeStatus)",
  "type": "object",
  "properties": {
    "tick": {"type": "integer"},
    "compute_us": {"type": "number"},
    "condition": {},
    "solver_iterations": {"type": "integer"},
    "active_constraints": {"type": "integer"},
    "min_distance_m": {"type": ["number", "null"]},
    "replans": {"type": "integer"},
    "late_ticks": {"type": "integer"},
    "wake_late_us": {"type": ["number", "null"]}
  }
}"#;

/// Scene entities (capsules, every obstacle) are re-sent this often (log time), so that
/// a viewer that joins late or seeks in a recording sees them.
const SCENE_REFRESH_NS: u64 = 1_000_000_000;

/// Turns zenarm samples into Foxglove channels of one [`Context`].
pub struct Recorder {
    ctx: Arc<Context>,
    robot_name: String,
    scene: RobotScene,
    book: ObstacleBook,
    clock: LogClock,
    sim_time_ns: u64,
    last_refresh_ns: Option<u64>,
    /// Newest tick logged on the Foxglove state and distances channels (a repeat is
    /// kept raw only, so those channels hold one message per tick).
    state_tick: Option<u64>,
    distances_tick: Option<u64>,
    tf: Channel<FrameTransforms>,
    joint_states: Channel<JointStates>,
    collision: Channel<SceneUpdate>,
    obstacles: Channel<SceneUpdate>,
    events: Channel<Log>,
    distances: Arc<RawChannel>,
    targets: BTreeMap<String, Channel<JointStates>>,
    statuses: BTreeMap<String, Arc<RawChannel>>,
    raw: BTreeMap<String, Arc<RawChannel>>,
    stats: RecordStats,
    /// Most distinct keys taken ([`MAX_KEYS`] by default).
    max_keys: usize,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("robot_name", &self.robot_name)
            .field("clock", &self.clock)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// The recorder could not set up a channel.
#[derive(Debug, thiserror::Error)]
#[error("cannot create the Foxglove channel {topic}: {source}")]
pub struct ChannelError {
    topic: String,
    #[source]
    source: foxglove::FoxgloveError,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema_name: &str,
    schema: &'static str,
) -> Result<Arc<RawChannel>, ChannelError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(schema_name, "jsonschema", schema.as_bytes()))
        .build_raw()
        .map_err(|source| ChannelError {
            topic: topic.to_owned(),
            source,
        })
}

impl Recorder {
    /// A recorder of robot `robot_name` (the key segment), drawing its scene from
    /// `robot`, logging on `ctx`.
    pub fn new(
        ctx: &Arc<Context>,
        robot_name: &str,
        robot: Robot,
        clock: LogClock,
    ) -> Result<Self, ChannelError> {
        Ok(Self {
            ctx: ctx.clone(),
            robot_name: robot_name.to_owned(),
            scene: RobotScene::new(robot),
            book: ObstacleBook::default(),
            clock,
            sim_time_ns: 0,
            last_refresh_ns: None,
            state_tick: None,
            distances_tick: None,
            tf: ctx.channel_builder(topics::TF).build(),
            joint_states: ctx.channel_builder(topics::JOINT_STATES).build(),
            collision: ctx.channel_builder(topics::COLLISION).build(),
            obstacles: ctx.channel_builder(topics::OBSTACLES).build(),
            events: ctx.channel_builder(topics::EVENTS).build(),
            distances: json_channel(ctx, topics::DISTANCES, "zenarm.Distances", DISTANCES_SCHEMA)?,
            targets: BTreeMap::new(),
            statuses: BTreeMap::new(),
            raw: BTreeMap::new(),
            stats: RecordStats::default(),
            max_keys: MAX_KEYS,
        })
    }

    /// Takes at most `max_keys` distinct Zenoh keys instead of [`MAX_KEYS`].
    pub fn with_max_keys(mut self, max_keys: usize) -> Self {
        self.max_keys = max_keys;
        self
    }

    /// Counts `key`'s sample, or, when `key` is new and the cap is reached, counts it as
    /// dropped (warning at the first drop and at every power of two after) and says no.
    fn admit(&mut self, key: &str) -> bool {
        if let Some(n) = self.stats.samples.get_mut(key) {
            *n += 1;
            return true;
        }
        if self.stats.samples.len() < self.max_keys {
            self.stats.samples.insert(key.to_owned(), 1);
            return true;
        }
        self.stats.dropped_samples += 1;
        if self.stats.dropped_samples.is_power_of_two() {
            tracing::warn!(
                key,
                dropped = self.stats.dropped_samples,
                cap = self.max_keys,
                "the recorder knows as many keys as it takes: samples on new keys are dropped"
            );
        }
        false
    }

    /// What has been taken in so far.
    pub fn stats(&self) -> &RecordStats {
        &self.stats
    }

    /// Starts the obstacle book from a sim's snapshot (a recorder that joins a running
    /// sim has not seen the obstacles' shapes go by).
    pub fn seed(&mut self, snapshot: &WorldSnapshot, received_ns: u64) {
        for o in &snapshot.obstacles {
            let update = ObstacleUpdate {
                apply_at_tick: None,
                action: zenarm_messages::ObstacleAction::Set {
                    pose: o.pose,
                    shape: Some(o.shape.clone()),
                },
            };
            self.book.apply(&o.id, &update, timestamp(received_ns));
        }
        let stamp = timestamp(self.log_time(received_ns));
        self.obstacles
            .log_with_meta(&self.book.all(stamp), meta(stamp));
    }

    fn log_time(&self, received_ns: u64) -> u64 {
        match self.clock {
            LogClock::Wall => received_ns,
            LogClock::Sim { epoch_ns } => epoch_ns.saturating_add(self.sim_time_ns),
        }
    }

    fn advance_sim_time(&mut self, sim_time_s: f64) {
        if sim_time_s.is_finite() && sim_time_s >= 0.0 {
            let ns = (sim_time_s * 1e9).round() as u64;
            self.sim_time_ns = self.sim_time_ns.max(ns);
        }
    }

    /// Takes one sample: `payload` received on Zenoh key `key` at `received_ns` (ns since
    /// the Unix epoch). The payload always goes to the key's raw channel, byte for byte;
    /// if it decodes, it also goes to the Foxglove channels its kind feeds.
    /// A sample on a new key once the recorder knows its cap of keys is only counted
    /// ([`RecordStats::dropped_samples`]).
    pub fn ingest(&mut self, key: &str, payload: &[u8], received_ns: u64) {
        if !self.admit(key) {
            return;
        }
        // Advance the sim clock first, so that a message is logged at its own tick's time.
        let decoded = match peek_kind(payload) {
            Ok(kind) => self.decode_and_advance(kind, payload),
            Err(_) => {
                self.stats.undecodable += 1;
                None
            }
        };
        if let Some(tick) = decoded.as_ref().and_then(Decoded::tick) {
            let last = self.stats.last_tick.entry(key.to_owned()).or_insert(tick);
            *last = (*last).max(tick);
        }
        let log_time = self.log_time(received_ns);
        self.log_raw(key, payload, log_time);
        let stamp = timestamp(log_time);
        match decoded {
            Some(Decoded::State(s)) => {
                self.stats.joint_states += 1;
                self.stats.last_state_tick =
                    Some(self.stats.last_state_tick.map_or(s.tick, |t| t.max(s.tick)));
                if self.state_tick.is_none_or(|t| s.tick > t) {
                    if let Some(t) = self.state_tick {
                        // s.tick > t: the gap is at least 0 and never overflows.
                        let gap = s.tick - t - 1;
                        self.stats.missed_ticks = self.stats.missed_ticks.saturating_add(gap);
                    }
                    self.state_tick = Some(s.tick);
                    self.state(&s, stamp);
                }
            }
            Some(Decoded::Distances(d)) if self.distances_tick.is_none_or(|t| d.tick > t) => {
                self.distances_tick = Some(d.tick);
                self.distances(&d, stamp);
            }
            Some(Decoded::Event(e)) => self.event(&e, stamp),
            Some(Decoded::Target(t)) => {
                if let Some(source) = keys::cmd_source(&self.robot_name, key) {
                    self.target(source, &t, stamp);
                }
            }
            Some(Decoded::Obstacle(u)) => {
                if let Some(id) = keys::obstacle_id(&self.robot_name, key)
                    && let Some(update) = self.book.apply(id, &u, stamp)
                {
                    self.obstacles.log_with_meta(&update, meta(stamp));
                }
            }
            Some(Decoded::Status(s)) => {
                if let Some(node) = keys::last_segment(key) {
                    self.status(node, &s, stamp);
                }
            }
            Some(Decoded::Distances(_)) | None => {}
        }
    }

    /// Takes a Zenoh DELETE on `key`: recorded raw as an empty payload (a wire frame is
    /// never empty, so replay can tell), and on an obstacle's key the obstacle leaves the
    /// scene (the sim treats such a delete as a removal).
    pub fn ingest_delete(&mut self, key: &str, received_ns: u64) {
        if !self.admit(key) {
            return;
        }
        self.stats.deletes += 1;
        let log_time = self.log_time(received_ns);
        self.log_raw(key, &[], log_time);
        let stamp = timestamp(log_time);
        if let Some(id) = keys::obstacle_id(&self.robot_name, key) {
            let removal = ObstacleUpdate {
                apply_at_tick: None,
                action: zenarm_messages::ObstacleAction::Remove,
            };
            if let Some(update) = self.book.apply(id, &removal, stamp) {
                self.obstacles.log_with_meta(&update, meta(stamp));
            }
        }
    }

    fn decode_and_advance(&mut self, kind: MessageKind, payload: &[u8]) -> Option<Decoded> {
        let decoded = match kind {
            MessageKind::JointState => decode(payload).ok().map(Decoded::State),
            MessageKind::Distances => decode(payload).ok().map(Decoded::Distances),
            MessageKind::SimEvent => decode(payload).ok().map(Decoded::Event),
            MessageKind::JointTarget => decode(payload).ok().map(Decoded::Target),
            MessageKind::ObstacleUpdate => decode(payload).ok().map(Decoded::Obstacle),
            MessageKind::NodeStatus => decode(payload).ok().map(Decoded::Status),
            _ => return None,
        };
        match &decoded {
            Some(Decoded::State(s)) => self.advance_sim_time(s.sim_time_s),
            Some(Decoded::Distances(d)) => self.advance_sim_time(d.sim_time_s),
            Some(Decoded::Event(e)) => self.advance_sim_time(e.sim_time_s),
            Some(_) => {}
            None => self.stats.undecodable += 1,
        }
        decoded
    }

    fn log_raw(&mut self, key: &str, payload: &[u8], log_time: u64) {
        if !self.raw.contains_key(key) {
            let topic = format!("{RAW_PREFIX}{key}");
            // The version the frames on this key were made with (the first frame's
            // header), not this build's.
            let version = match payload {
                [a, b, ..] => u16::from_le_bytes([*a, *b]),
                _ => PROTOCOL_VERSION,
            };
            match self
                .ctx
                .channel_builder(topic.as_str())
                .message_encoding(RAW_ENCODING)
                .add_metadata(META_ZENOH_KEY, key)
                .add_metadata(META_PROTOCOL_VERSION, &version.to_string())
                .build_raw()
            {
                Ok(channel) => {
                    self.raw.insert(key.to_owned(), channel);
                }
                Err(e) => {
                    tracing::warn!("cannot record {key}: {e}");
                    return;
                }
            }
        }
        if let Some(channel) = self.raw.get(key) {
            channel.log_with_meta(
                payload,
                PartialMetadata {
                    log_time: Some(log_time),
                },
            );
        }
    }

    fn state(&mut self, s: &JointState, stamp: Timestamp) {
        let log_ns = stamp.total_nanos();
        let refresh = self
            .last_refresh_ns
            .is_none_or(|last| log_ns.saturating_sub(last) >= SCENE_REFRESH_NS);
        if refresh {
            self.last_refresh_ns = Some(log_ns);
            self.collision
                .log_with_meta(&self.scene.collision_entities(stamp), meta(stamp));
            if !self.book.is_empty() {
                self.obstacles
                    .log_with_meta(&self.book.all(stamp), meta(stamp));
            }
        }
        if let Some(tf) = self.scene.transforms(&s.q, stamp) {
            self.tf.log_with_meta(&tf, meta(stamp));
        }
        let joints = self
            .scene
            .joint_states(&s.q, Some(&s.qd), Some(&s.torque), stamp);
        self.joint_states.log_with_meta(&joints, meta(stamp));
    }

    fn distances(&mut self, d: &Distances, stamp: Timestamp) {
        let links = self.scene.robot().links();
        let obstacles: Vec<serde_json::Value> = d
            .obstacles
            .iter()
            .filter_map(|o| {
                let c = o.closest_capsule()?;
                let link = links
                    .get(usize::from(c.link_index))
                    .map_or_else(|| format!("link {}", c.link_index), |l| l.name.clone());
                Some(serde_json::json!({
                    "id": o.obstacle_id,
                    "distance_m": c.distance_m,
                    "closest_link": link,
                }))
            })
            .collect();
        let body = serde_json::json!({
            "tick": d.tick,
            "sim_time_s": d.sim_time_s,
            "min_distance_m": d.min_distance(),
            "obstacles": obstacles,
        });
        self.distances
            .log_with_meta(body.to_string().as_bytes(), meta(stamp));
    }

    fn event(&mut self, e: &SimEvent, stamp: Timestamp) {
        // foxglove.LogLevel: 2 INFO, 3 WARNING.
        let level = match e.kind {
            SimEventKind::CommandRejected { .. }
            | SimEventKind::ObstacleRejected { .. }
            | SimEventKind::ContactBegin { .. }
            | SimEventKind::Overrun { .. }
            | SimEventKind::LockstepMiss { .. }
            | SimEventKind::WatchdogHold { .. } => 3,
            _ => 2,
        };
        let log = Log {
            timestamp: Some(stamp),
            level,
            message: format!("tick {}: {:?}", e.tick, e.kind),
            name: "sim".to_owned(),
            file: String::new(),
            line: 0,
        };
        self.events.log_with_meta(&log, meta(stamp));
    }

    fn target(&mut self, source: &str, t: &JointTarget, stamp: Timestamp) {
        let channel = self.targets.entry(source.to_owned()).or_insert_with(|| {
            self.ctx
                .channel_builder(format!("{}{source}", topics::TARGETS_PREFIX))
                .build()
        });
        channel.log_with_meta(
            &self.scene.joint_states(&t.q, t.qd.as_deref(), None, stamp),
            meta(stamp),
        );
    }

    fn status(&mut self, node: &str, s: &NodeStatus, stamp: Timestamp) {
        if !self.statuses.contains_key(node) {
            let topic = format!("{}{node}", topics::STATUS_PREFIX);
            match json_channel(&self.ctx, &topic, "zenarm.NodeStatus", STATUS_SCHEMA) {
                Ok(c) => {
                    self.statuses.insert(node.to_owned(), c);
                }
                Err(e) => {
                    tracing::warn!("{e}");
                    return;
                }
            }
        }
        if let (Some(channel), Ok(body)) = (self.statuses.get(node), serde_json::to_vec(s)) {
            channel.log_with_meta(&body, meta(stamp));
        }
    }
}

enum Decoded {
    State(JointState),
    Distances(Distances),
    Event(SimEvent),
    Target(JointTarget),
    Obstacle(ObstacleUpdate),
    Status(NodeStatus),
}

impl Decoded {
    fn tick(&self) -> Option<u64> {
        match self {
            Decoded::State(s) => Some(s.tick),
            Decoded::Distances(d) => Some(d.tick),
            Decoded::Event(e) => Some(e.tick),
            Decoded::Target(t) => Some(t.tick),
            Decoded::Status(s) => Some(s.tick),
            Decoded::Obstacle(_) => None,
        }
    }
}

fn meta(stamp: Timestamp) -> PartialMetadata {
    PartialMetadata {
        log_time: Some(stamp.total_nanos()),
    }
}

/// Now, in nanoseconds since the Unix epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}
