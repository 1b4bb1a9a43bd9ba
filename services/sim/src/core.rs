//! The sim node's logic without Zenoh: everything that arrives (joint targets, obstacle
//! updates, control requests) goes in as bytes or values, and each tick comes out as the
//! messages to publish. The node (`node.rs`) is a loop that feeds it from Zenoh and
//! paces it with a clock; tests drive it directly with scripted inputs.

use std::collections::{BTreeMap, BTreeSet};

use zenarm_config::{SimConfig, TimeMode};
use zenarm_messages::{
    CapsuleState, ControlReply, ControlRequest, Distances, JointState, NodeStatus, ObstacleAction,
    ObstacleState, ObstacleUpdate, Pose, SimEvent, SimEventKind, WorldSnapshot, decode,
    validate_id,
};
use zenarm_model::{JointLimits, Robot};

use crate::gate::{CommandGate, GateCounters};
use crate::world::{World, WorldError, WorldSettings};

/// Most obstacle updates buffered for future ticks; beyond it updates are refused.
pub const MAX_PENDING_UPDATES: usize = 10_000;

/// Most nodes whose liveliness the core remembers as gone.
pub const MAX_TRACKED_NODES: usize = 256;

/// Most keys whose rejections are counted one by one; beyond them every other key shares
/// one count (reported under the key `*`).
pub const MAX_LIMITED_KEYS: usize = 256;

/// A joint this far outside its limits is a broken physics state, not the drive's
/// overshoot, rad.
pub const INVALID_BEYOND_LIMITS_RAD: f64 = 0.5;

/// Rejections reported at most once per key per `window` ticks.
#[derive(Debug)]
struct RejectionLimiter {
    window: u64,
    /// Key: (tick of the last report, rejections since not reported).
    keys: BTreeMap<String, (u64, u64)>,
}

impl RejectionLimiter {
    fn new(window: u64) -> Self {
        Self {
            window,
            keys: BTreeMap::new(),
        }
    }

    /// Whether to report a rejection on `key` at `tick`: `Some(suppressed since the
    /// last report)` when it is, `None` when it is only counted.
    /// The key counted under: `key` itself while there is room for it, else `*`.
    fn slot<'k>(&self, key: &'k str) -> &'k str {
        if self.keys.contains_key(key) || self.keys.len() < MAX_LIMITED_KEYS {
            key
        } else {
            "*"
        }
    }

    fn admit(&mut self, key: &str, tick: u64) -> Option<u64> {
        let key = self.slot(key);
        match self.keys.get_mut(key) {
            Some((last, suppressed))
                if tick < last.saturating_add(self.window) && tick >= *last =>
            {
                *suppressed += 1;
                None
            }
            Some((last, suppressed)) => {
                *last = tick;
                Some(std::mem::take(suppressed))
            }
            None => {
                self.keys.insert(key.to_owned(), (tick, 0));
                Some(0)
            }
        }
    }

    /// Counts `n` rejections on `key` at `tick` as not reported (they are in the next
    /// `InputSuppressed` of the key).
    fn count(&mut self, key: &str, tick: u64, n: u64) {
        let key = self.slot(key);
        let entry = self.keys.entry(key.to_owned()).or_insert((tick, 0));
        entry.1 = entry.1.saturating_add(n);
    }

    /// At `tick`: reports the counts of keys whose window is over, and forgets keys
    /// with nothing left to report.
    fn expire(&mut self, tick: u64, events: &mut Vec<SimEventKind>) {
        if self.keys.is_empty() || !tick.is_multiple_of(self.window) {
            return;
        }
        let window = self.window;
        self.keys.retain(|key, (last, suppressed)| {
            if tick < last.saturating_add(window) && tick >= *last {
                return true;
            }
            if *suppressed > 0 {
                events.push(SimEventKind::InputSuppressed {
                    key: key.clone(),
                    suppressed: std::mem::take(suppressed),
                });
            }
            false
        });
    }
}

/// What to do with a control request.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlOutcome {
    /// Reply now.
    Reply(ControlReply),
    /// Reply `Done` once the sim has reached this tick (a `Step` request).
    ReplyAtTick(u64),
}

/// The sim's state between ticks.
#[derive(Debug)]
pub struct SimCore {
    world: World,
    gate: CommandGate,
    config: SimConfig,
    start: Vec<f64>,
    paused: bool,
    /// Ticks still to step while paused (from `Step` requests).
    step_budget: u64,
    pending: BTreeMap<u64, Vec<(String, ObstacleUpdate)>>,
    pending_count: usize,
    answered_active: bool,
    answered_obstacles: BTreeSet<String>,
    answered_participants: BTreeSet<String>,
    /// Nodes whose liveliness token went away and has not come back (at most
    /// [`MAX_TRACKED_NODES`]): a gone participant is not waited for; a gone active source
    /// holds the arm, and lockstep time, until it is back.
    gone_nodes: BTreeSet<String>,
    /// Rejected input reported at most once per key per second of sim time.
    limiter: RejectionLimiter,
    /// The last joint positions that passed [`SimCore::step`]'s checks.
    last_valid_q: Vec<f64>,
    /// The robot's joint limits, for the check after every step.
    limits: Vec<JointLimits>,
    /// A state to inject after the next physics step (fault injection for tests).
    injected: Option<Vec<f64>>,
    contacts: BTreeSet<(String, u16)>,
    events: Vec<SimEventKind>,
    lockstep_misses: u64,
    state: JointState,
    distances: Distances,
}

impl SimCore {
    /// Builds the world from the config: the robot at `sim.start` (or `robot.home`).
    pub fn new(robot: Robot, config: &SimConfig, home: &[f64]) -> Result<Self, WorldError> {
        let start = if config.start.is_empty() {
            home.to_vec()
        } else {
            config.start.clone()
        };
        let settings = WorldSettings::from_config(config, &robot)?;
        let limits = robot.limits();
        let world = World::new(robot, settings, &start)?;
        let n = world.q().len();
        let mut core = Self {
            gate: CommandGate::new(
                &config.default_source,
                limits.clone(),
                config.watchdog_s,
                config.stale_command_ticks,
            ),
            world,
            config: config.clone(),
            start,
            paused: config.start_paused,
            step_budget: 0,
            pending: BTreeMap::new(),
            pending_count: 0,
            answered_active: false,
            answered_obstacles: BTreeSet::new(),
            answered_participants: BTreeSet::new(),
            gone_nodes: BTreeSet::new(),
            limiter: RejectionLimiter::new((config.rate_hz.round() as u64).max(1)),
            last_valid_q: Vec::new(),
            limits,
            injected: None,
            contacts: BTreeSet::new(),
            events: Vec::new(),
            lockstep_misses: 0,
            state: JointState {
                tick: 0,
                sim_time_s: 0.0,
                q: vec![0.0; n],
                qd: vec![0.0; n],
                torque: vec![0.0; n],
                flange: Pose::default(),
            },
            distances: Distances {
                tick: 0,
                sim_time_s: 0.0,
                obstacles: Vec::new(),
            },
        };
        core.refresh_outputs();
        core.last_valid_q = core.world.q().to_vec();
        Ok(core)
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The gate's counters.
    pub fn gate_counters(&self) -> GateCounters {
        self.gate.counters()
    }

    /// Lockstep misses so far.
    pub fn lockstep_misses(&self) -> u64 {
        self.lockstep_misses
    }

    /// Current tick.
    pub fn tick(&self) -> u64 {
        self.world.tick()
    }

    /// Sim time of the current tick, s.
    pub fn sim_time_s(&self) -> f64 {
        self.world.tick() as f64 * self.world.settings().dt
    }

    /// The time mode.
    pub fn mode(&self) -> TimeMode {
        self.config.mode
    }

    /// The joint state of the current tick.
    pub fn state(&self) -> &JointState {
        &self.state
    }

    /// The distances of the current tick.
    pub fn distances(&self) -> &Distances {
        &self.distances
    }

    /// Events produced since the last call, stamped with the current tick.
    pub fn take_events(&mut self) -> Vec<SimEvent> {
        let tick = self.tick();
        let sim_time_s = self.sim_time_s();
        self.events
            .drain(..)
            .map(|kind| SimEvent {
                tick,
                sim_time_s,
                kind,
            })
            .collect()
    }

    /// Records an event produced outside the core (overruns, misses seen by the clock).
    pub fn push_event(&mut self, kind: SimEventKind) {
        self.events.push(kind);
    }

    /// A payload received on `cmd/<source>`.
    pub fn handle_command(&mut self, source: &str, payload: &[u8]) {
        let now = self.sim_time_s();
        let mut events = Vec::new();
        let accepted = self
            .gate
            .offer(source, payload, now, self.tick(), &mut events);
        // Rejections are reported at most once per key a second; clamps (of targets the
        // active source sent, and the sim applied) one by one, as the run's record of what
        // the arm was told.
        for kind in events {
            match kind {
                SimEventKind::CommandRejected { .. } => {
                    self.report_rejection(&format!("cmd/{source}"), kind);
                }
                other => self.events.push(other),
            }
        }
        if let Some(target) = accepted {
            self.world.set_target(&target.q, target.qd.as_deref());
            if target.tick == self.tick() {
                self.answered_active = true;
            }
        }
    }

    /// `n` more undecodable payloads on `cmd/<source>` than were handed to
    /// [`Self::handle_command`] (the node's inbox coalesces a flood of them): counted as
    /// rejections on that key, reported with the others in `InputSuppressed`.
    pub fn count_rejected_commands(&mut self, source: &str, n: u64) {
        if n == 0 {
            return;
        }
        self.gate.count_rejected(n);
        self.limiter.count(&format!("cmd/{source}"), self.tick(), n);
    }

    /// A payload received on `status/<node>` from a lockstep participant
    /// (`sim.lockstep.participants`): a status for the current tick counts as its answer.
    /// Anything else (another node, another tick, bytes that do not decode) is ignored:
    /// a status is a report, not an input of the world.
    pub fn handle_status(&mut self, node: &str, payload: &[u8]) {
        if !self.config.lockstep.participants.iter().any(|p| p == node) {
            return;
        }
        if let Ok(status) = decode::<NodeStatus>(payload)
            && status.tick == self.tick()
        {
            self.answered_participants.insert(node.to_owned());
        }
    }

    /// A node's liveliness token (`alive/<node>`) went away (`alive` false) or came
    /// (back).
    /// - A lockstep participant (`sim.lockstep.participants`) that is gone is not waited
    ///   for (it answers no tick, and the arm does not depend on it), so a run goes on at
    ///   full speed without it; once its token is back it is waited for again.
    /// - The active command source gone: the arm holds where it is at once (not only after
    ///   the watchdog), and in lockstep time holds too ([`Self::active_source_gone`]: the
    ///   node stops counting misses) until the token is back and the source answers.
    ///
    /// Both are reported (`ParticipantGone` / `ParticipantBack`). Other nodes are only
    /// remembered (at most [`MAX_TRACKED_NODES`]), in case one becomes the active source.
    pub fn liveliness(&mut self, node: &str, alive: bool) {
        let watched = node == self.gate.active_source()
            || self.config.lockstep.participants.iter().any(|p| p == node);
        let changed = if alive {
            self.gone_nodes.remove(node)
        } else if self.gone_nodes.contains(node) {
            false
        } else if watched || self.gone_nodes.len() < MAX_TRACKED_NODES {
            self.gone_nodes.insert(node.to_owned())
        } else {
            false
        };
        if !(changed && watched) {
            return;
        }
        let participant = node.to_owned();
        if alive {
            self.events
                .push(SimEventKind::ParticipantBack { participant });
        } else {
            if node == self.gate.active_source() {
                self.world.hold();
            }
            self.events
                .push(SimEventKind::ParticipantGone { participant });
        }
    }

    /// Whether the active command source's liveliness token has gone (and not come back).
    pub fn active_source_gone(&self) -> bool {
        self.gone_nodes.contains(self.gate.active_source())
    }

    /// A payload received on `obstacles/<key_segment>` (`None` payload: a Zenoh delete,
    /// which removes the obstacle).
    pub fn handle_obstacle(&mut self, key_segment: &str, payload: Option<&[u8]>) {
        if let Err(e) = validate_id(key_segment) {
            self.reject_obstacle(key_segment, format!("invalid obstacle id: {e}"));
            return;
        }
        let update = match payload {
            None => ObstacleUpdate {
                apply_at_tick: None,
                action: ObstacleAction::Remove,
            },
            Some(bytes) => match decode::<ObstacleUpdate>(bytes) {
                Ok(update) => update,
                Err(e) => {
                    self.reject_obstacle(key_segment, e.to_string());
                    return;
                }
            },
        };
        let next = self.tick().saturating_add(1);
        if update.apply_at_tick == Some(next)
            && self
                .config
                .lockstep
                .obstacles
                .iter()
                .any(|id| id == key_segment)
        {
            self.answered_obstacles.insert(key_segment.to_owned());
        }
        // An update tagged for a tick waits for that tick's step, the next one's
        // included: what the sim reports of tick N (a `Snapshot` asked while it waits in
        // lockstep) is tick N's world whether or not the driver's updates for N+1 have
        // arrived yet, so lockstep runs that query it are deterministic.
        match update.apply_at_tick {
            Some(at) if at >= next => {
                if self.pending_count >= MAX_PENDING_UPDATES {
                    self.reject_obstacle(
                        key_segment,
                        format!(
                            "more than {MAX_PENDING_UPDATES} updates are waiting for future ticks"
                        ),
                    );
                    return;
                }
                self.pending_count += 1;
                self.pending
                    .entry(at)
                    .or_default()
                    .push((key_segment.to_owned(), update));
            }
            _ => self.apply_obstacle(key_segment, update),
        }
    }

    fn reject_obstacle(&mut self, id: &str, detail: String) {
        // Quote at most MAX_TEXT_BYTES of the key, cut on a character boundary
        // (String::truncate panics inside a multi-byte character).
        let mut cut = id.len().min(zenarm_messages::MAX_TEXT_BYTES);
        while !id.is_char_boundary(cut) {
            cut -= 1;
        }
        let obstacle_id = id[..cut].to_owned();
        let key = format!("obstacles/{obstacle_id}");
        self.report_rejection(
            &key,
            SimEventKind::ObstacleRejected {
                obstacle_id,
                detail,
            },
        );
    }

    /// Reports a rejection of input on `key`: at once when it is the first on that key
    /// for a second of sim time, preceded by the count of those not reported since; else
    /// only counted ([`SimEventKind::InputSuppressed`] says how many, at the next report
    /// or when the second is over).
    fn report_rejection(&mut self, key: &str, kind: SimEventKind) {
        let tick = self.tick();
        if let Some(suppressed) = self.limiter.admit(key, tick) {
            if suppressed > 0 {
                self.events.push(SimEventKind::InputSuppressed {
                    key: key.to_owned(),
                    suppressed,
                });
            }
            self.events.push(kind);
        }
    }

    fn apply_obstacle(&mut self, id: &str, update: ObstacleUpdate) {
        match update.action {
            ObstacleAction::Remove => {
                self.world.remove_obstacle(id);
            }
            ObstacleAction::Set { pose, shape } => {
                let limit = zenarm_messages::MAX_OBSTACLES;
                if !self.world.has_obstacle(id) && self.world.obstacle_count() >= limit {
                    self.reject_obstacle(id, format!("the world already holds {limit} obstacles"));
                    return;
                }
                if let Some(shape) = &shape {
                    let budget = self.config.max_obstacle_parts;
                    let parts = shape.part_count();
                    let after = self.world.obstacle_parts() - self.world.parts_of(id) + parts;
                    if after > budget {
                        self.reject_obstacle(
                            id,
                            format!(
                                "{parts} more obstacle parts would make {after}, above the \
                                 budget of {budget} (sim.max_obstacle_parts)"
                            ),
                        );
                        return;
                    }
                }
                if let Err(e) = self.world.set_obstacle(id, pose, shape) {
                    self.reject_obstacle(id, e.to_string());
                }
            }
        }
    }

    /// A control request; `Step` is answered once its ticks are done.
    pub fn handle_control(&mut self, request: ControlRequest) -> ControlOutcome {
        let done = |tick| ControlOutcome::Reply(ControlReply::Done { tick });
        match request {
            ControlRequest::Reset { q } => {
                let q = q.unwrap_or_else(|| self.start.clone());
                match self.world.reset(&q) {
                    Ok(()) => {
                        self.gate.reset_time();
                        self.pending.clear();
                        self.pending_count = 0;
                        self.contacts.clear();
                        self.answered_active = false;
                        self.answered_obstacles.clear();
                        self.answered_participants.clear();
                        self.events.push(SimEventKind::Reset);
                        self.refresh_outputs();
                        done(0)
                    }
                    Err(e) => ControlOutcome::Reply(ControlReply::Refused {
                        detail: e.to_string(),
                    }),
                }
            }
            ControlRequest::Pause => {
                self.paused = true;
                self.step_budget = 0;
                done(self.tick())
            }
            ControlRequest::Resume => {
                self.paused = false;
                self.step_budget = 0;
                done(self.tick())
            }
            ControlRequest::Step { ticks } => {
                if !self.paused {
                    return ControlOutcome::Reply(ControlReply::Refused {
                        detail: "step needs the sim to be paused first".into(),
                    });
                }
                self.step_budget = self.step_budget.saturating_add(u64::from(ticks));
                ControlOutcome::ReplyAtTick(self.tick().saturating_add(self.step_budget))
            }
            ControlRequest::SelectSource { source } => {
                if let Err(e) = validate_id(&source) {
                    return ControlOutcome::Reply(ControlReply::Refused {
                        detail: format!("invalid source: {e}"),
                    });
                }
                if let Some(event) = self.gate.select_source(&source) {
                    self.world.hold();
                    self.events.push(event);
                }
                done(self.tick())
            }
            ControlRequest::Snapshot => {
                ControlOutcome::Reply(ControlReply::Snapshot(self.snapshot()))
            }
            _ => ControlOutcome::Reply(ControlReply::Refused {
                detail: "unsupported control request".into(),
            }),
        }
    }

    /// The whole world as a message.
    pub fn snapshot(&self) -> WorldSnapshot {
        let robot = self.world.robot();
        WorldSnapshot {
            tick: self.tick(),
            sim_time_s: self.sim_time_s(),
            dt_s: self.world.settings().dt,
            paused: self.paused,
            lockstep: self.config.mode == TimeMode::Lockstep,
            active_source: self.gate.active_source().to_owned(),
            link_names: robot.links().iter().map(|l| l.name.clone()).collect(),
            q: self.world.q().to_vec(),
            capsules: self
                .world
                .capsules()
                .iter()
                .map(|c| CapsuleState {
                    link_index: c.link_index as u16,
                    a: c.a.into(),
                    b: c.b.into(),
                    radius_m: c.radius,
                })
                .collect(),
            obstacles: self
                .world
                .obstacles()
                .map(|(id, pose, shape)| ObstacleState {
                    id: id.to_owned(),
                    pose: *pose,
                    shape: shape.clone(),
                })
                .collect(),
        }
    }

    /// Whether time may advance now: not paused (or paused with `Step` ticks left).
    pub fn may_step(&self) -> bool {
        !self.paused || self.step_budget > 0
    }

    /// Lockstep: whether every participant has answered the current tick.
    pub fn lockstep_answered(&self) -> bool {
        let lockstep = &self.config.lockstep;
        (!lockstep.wait_for_active_source || self.answered_active)
            && lockstep
                .obstacles
                .iter()
                .all(|id| self.answered_obstacles.contains(id))
            && lockstep.participants.iter().all(|node| {
                self.answered_participants.contains(node) || self.gone_nodes.contains(node)
            })
    }

    /// Lockstep: the participants that have not answered the current tick, for a miss.
    pub fn record_lockstep_miss(&mut self) {
        let lockstep = &self.config.lockstep;
        let mut missing: Vec<String> = Vec::new();
        if lockstep.wait_for_active_source && !self.answered_active {
            missing.push(format!("cmd/{}", self.gate.active_source()));
        }
        missing.extend(
            lockstep
                .obstacles
                .iter()
                .filter(|id| !self.answered_obstacles.contains(*id))
                .map(|id| format!("obstacles/{id}")),
        );
        missing.extend(
            lockstep
                .participants
                .iter()
                .filter(|node| {
                    !self.answered_participants.contains(*node) && !self.gone_nodes.contains(*node)
                })
                .map(|node| format!("status/{node}")),
        );
        self.lockstep_misses += 1;
        self.events.push(SimEventKind::LockstepMiss {
            participant: missing.join(","),
            total: self.lockstep_misses,
        });
    }

    /// Steps one tick: obstacle updates due now, the watchdog, physics; then the outputs
    /// of the new tick ([`Self::state`], [`Self::distances`], events).
    pub fn step(&mut self) {
        let next = self.tick().saturating_add(1);
        let due: Vec<u64> = self.pending.range(..=next).map(|(t, _)| *t).collect();
        for t in due {
            for (id, update) in self.pending.remove(&t).unwrap_or_default() {
                self.pending_count -= 1;
                self.apply_obstacle(&id, update);
            }
        }
        if self
            .gate
            .check_watchdog(self.sim_time_s(), &mut self.events)
        {
            self.world.hold();
        }
        self.world.step();
        if let Some(q) = self.injected.take() {
            self.world.inject_joint_state_for_tests(&q);
        }
        if let Some(detail) = self.invalid_state() {
            // Never publish it: back to the last valid state, at rest, holding.
            let q = self.last_valid_q.clone();
            if let Err(e) = self.world.restore(&q) {
                tracing::error!("cannot restore the last valid state: {e}");
            }
            self.events.push(SimEventKind::StateInvalid { detail });
        }
        self.last_valid_q.copy_from_slice(self.world.q());
        self.limiter.expire(self.world.tick(), &mut self.events);
        if self.paused {
            self.step_budget = self.step_budget.saturating_sub(1);
        }
        self.answered_active = false;
        self.answered_obstacles.clear();
        self.answered_participants.clear();
        self.refresh_outputs();
        self.update_contacts();
    }

    /// Fault injection for tests: after the next physics step the joint state reads `q`
    /// (e.g. NaN), as if the physics had produced it.
    #[doc(hidden)]
    pub fn inject_state_after_next_step_for_tests(&mut self, q: Vec<f64>) {
        self.injected = Some(q);
    }

    /// What is wrong with the world's state, if anything: a non-finite joint position,
    /// velocity or torque, or a position outside the joint limits by more than the
    /// physics' own tolerance.
    fn invalid_state(&self) -> Option<String> {
        let w = &self.world;
        for (name, values) in [("q", w.q()), ("qd", w.qd()), ("torque", w.torque())] {
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Some(format!("{name}[{i}] is {v}"));
            }
        }
        for (i, (q, l)) in w.q().iter().zip(&self.limits).enumerate() {
            if *q < l.lower - INVALID_BEYOND_LIMITS_RAD || *q > l.upper + INVALID_BEYOND_LIMITS_RAD
            {
                return Some(format!(
                    "q[{i}] = {q} rad is outside its limits [{}, {}] by more than {INVALID_BEYOND_LIMITS_RAD} rad",
                    l.lower, l.upper
                ));
            }
        }
        None
    }

    fn refresh_outputs(&mut self) {
        let sim_time_s = self.sim_time_s();
        let world = &self.world;
        self.state.tick = world.tick();
        self.state.sim_time_s = sim_time_s;
        self.state.q.copy_from_slice(world.q());
        self.state.qd.copy_from_slice(world.qd());
        self.state.torque.copy_from_slice(world.torque());
        let flange = &world.frames()[world.robot().end_effector()];
        self.state.flange = Pose {
            position: flange.translation.into(),
            orientation_xyzw: flange.quaternion_xyzw(),
        };
        world.distances_into(sim_time_s, &mut self.distances);
    }

    fn update_contacts(&mut self) {
        let mut now = BTreeSet::new();
        for obstacle in &self.distances.obstacles {
            for c in obstacle.capsules.iter().filter(|c| c.distance_m < 0.0) {
                now.insert((obstacle.obstacle_id.clone(), c.link_index));
            }
        }
        if now == self.contacts {
            return;
        }
        for (obstacle_id, link_index) in now.difference(&self.contacts) {
            self.events.push(SimEventKind::ContactBegin {
                obstacle_id: obstacle_id.clone(),
                link_index: *link_index,
            });
        }
        for (obstacle_id, link_index) in self.contacts.difference(&now) {
            self.events.push(SimEventKind::ContactEnd {
                obstacle_id: obstacle_id.clone(),
                link_index: *link_index,
            });
        }
        self.contacts = now;
    }
}
