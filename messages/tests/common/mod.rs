//! Helpers shared by the integration tests: a byte builder that writes the layout of
//! `messages/README.md` independently of the codec, one valid sample of every message,
//! and a decoder dispatching on a [`MessageKind`].

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use zenarm_messages::*;

/// Assembles expected frames from the primitives documented in `messages/README.md`
/// (all little endian), so golden tests state the layout rather than copy the encoder.
#[derive(Default, Clone)]
pub struct Bytes(pub Vec<u8>);

impl Bytes {
    /// A frame header: protocol version 3, then `kind`.
    pub fn header(kind: u16) -> Self {
        Self::default().u16(5).u16(kind)
    }
    pub fn raw(mut self, bytes: &[u8]) -> Self {
        self.0.extend_from_slice(bytes);
        self
    }
    pub fn u8(self, v: u8) -> Self {
        self.raw(&[v])
    }
    pub fn u16(self, v: u16) -> Self {
        self.raw(&v.to_le_bytes())
    }
    pub fn u32(self, v: u32) -> Self {
        self.raw(&v.to_le_bytes())
    }
    pub fn u64(self, v: u64) -> Self {
        self.raw(&v.to_le_bytes())
    }
    pub fn f64(self, v: f64) -> Self {
        self.raw(&v.to_bits().to_le_bytes())
    }
    /// bool: one byte, 0 or 1.
    pub fn bool(self, v: bool) -> Self {
        self.u8(u8::from(v))
    }
    /// Enum variant index: u32.
    pub fn variant(self, index: u32) -> Self {
        self.u32(index)
    }
    /// `Option::None`: tag 0.
    pub fn none(self) -> Self {
        self.u8(0)
    }
    /// `Option::Some`: tag 1, the value follows.
    pub fn some(self) -> Self {
        self.u8(1)
    }
    /// Sequence length prefix: u64.
    pub fn len(self, n: usize) -> Self {
        self.u64(n as u64)
    }
    /// String: u64 byte length, then UTF-8.
    pub fn str(self, s: &str) -> Self {
        self.len(s.len()).raw(s.as_bytes())
    }
    /// Fixed array `[f64; N]`: the elements, no prefix.
    pub fn array(mut self, values: &[f64]) -> Self {
        for &v in values {
            self = self.f64(v);
        }
        self
    }
    /// `Vec<f64>`: u64 count, then the elements.
    pub fn vec_f64(self, values: &[f64]) -> Self {
        self.len(values.len()).array(values)
    }
    /// Pose: position (3 f64), then quaternion x, y, z, w (4 f64).
    pub fn pose(self, position: [f64; 3], xyzw: [f64; 4]) -> Self {
        self.array(&position).array(&xyzw)
    }
    pub fn build(self) -> Vec<u8> {
        self.0
    }
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Decodes `bytes` as the message type of `kind`, discarding the value.
pub fn decode_as(kind: MessageKind, bytes: &[u8]) -> Result<(), DecodeError> {
    match kind {
        MessageKind::JointState => decode::<JointState>(bytes).map(drop),
        MessageKind::Distances => decode::<Distances>(bytes).map(drop),
        MessageKind::SimEvent => decode::<SimEvent>(bytes).map(drop),
        MessageKind::JointTarget => decode::<JointTarget>(bytes).map(drop),
        MessageKind::ObstacleUpdate => decode::<ObstacleUpdate>(bytes).map(drop),
        MessageKind::ControlRequest => decode::<ControlRequest>(bytes).map(drop),
        MessageKind::ControlReply => decode::<ControlReply>(bytes).map(drop),
        MessageKind::PlanRequest => decode::<PlanRequest>(bytes).map(drop),
        MessageKind::Trajectory => decode::<Trajectory>(bytes).map(drop),
        MessageKind::NodeStatus => decode::<NodeStatus>(bytes).map(drop),
        MessageKind::FlangeGoal => decode::<FlangeGoal>(bytes).map(drop),
        MessageKind::PlannedTrajectory => decode::<PlannedTrajectory>(bytes).map(drop),
        other => panic!("no test decoder for {other}"),
    }
}

/// Decodes and re-encodes `bytes` as the type of `kind`.
pub fn reencode(kind: MessageKind, bytes: &[u8]) -> Result<Vec<u8>, DecodeError> {
    match kind {
        MessageKind::JointState => decode::<JointState>(bytes).map(|m| encode(&m)),
        MessageKind::Distances => decode::<Distances>(bytes).map(|m| encode(&m)),
        MessageKind::SimEvent => decode::<SimEvent>(bytes).map(|m| encode(&m)),
        MessageKind::JointTarget => decode::<JointTarget>(bytes).map(|m| encode(&m)),
        MessageKind::ObstacleUpdate => decode::<ObstacleUpdate>(bytes).map(|m| encode(&m)),
        MessageKind::ControlRequest => decode::<ControlRequest>(bytes).map(|m| encode(&m)),
        MessageKind::ControlReply => decode::<ControlReply>(bytes).map(|m| encode(&m)),
        MessageKind::PlanRequest => decode::<PlanRequest>(bytes).map(|m| encode(&m)),
        MessageKind::Trajectory => decode::<Trajectory>(bytes).map(|m| encode(&m)),
        MessageKind::NodeStatus => decode::<NodeStatus>(bytes).map(|m| encode(&m)),
        MessageKind::FlangeGoal => decode::<FlangeGoal>(bytes).map(|m| encode(&m)),
        MessageKind::PlannedTrajectory => decode::<PlannedTrajectory>(bytes).map(|m| encode(&m)),
        other => panic!("no test decoder for {other}"),
    }
}

/// A deterministic xorshift64* generator, so random tests reproduce exactly.
pub struct XorShift(pub u64);

impl XorShift {
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }
}

pub const IDENTITY: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

pub fn joint_state() -> JointState {
    JointState {
        tick: 240,
        sim_time_s: 1.0,
        q: vec![0.5, -1.0],
        qd: vec![0.0, 0.25],
        torque: vec![1.5, -2.0],
        flange: Pose::at([0.3, 0.0, 0.5]),
    }
}

pub fn sphere_update() -> ObstacleUpdate {
    ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at([0.5, 0.0, 0.25]),
            shape: Some(Shape::Primitive(Primitive::Sphere { radius_m: 0.1 })),
        },
    }
}

pub fn tree() -> Shape {
    Shape::Compound(vec![
        ShapePart {
            offset: Pose::at([0.0, 0.0, 0.25]),
            shape: Primitive::Cylinder {
                radius_m: 0.05,
                length_m: 0.5,
            },
        },
        ShapePart {
            offset: Pose {
                position: [0.0, 0.0, 0.6],
                orientation_xyzw: [0.0, 0.0, 1.0, 0.0],
            },
            shape: Primitive::Sphere { radius_m: 0.2 },
        },
    ])
}

pub fn capsule_distance() -> CapsuleDistance {
    CapsuleDistance {
        link_index: 3,
        capsule_index: 4,
        distance_m: 0.125,
        point_on_robot: [0.1, 0.2, 0.3],
        point_on_obstacle: [0.4, 0.5, 0.6],
        normal: [1.0, 0.0, 0.0],
    }
}

pub fn distances() -> Distances {
    Distances {
        tick: 5,
        sim_time_s: 0.5,
        obstacles: vec![ObstacleDistances {
            obstacle_id: "ball".into(),
            closest: 0,
            capsules: vec![capsule_distance()],
        }],
    }
}

pub fn joint_target() -> JointTarget {
    JointTarget {
        tick: 9,
        q: vec![0.5, 0.25],
        qd: Some(vec![-1.0, 2.0]),
    }
}

pub fn flange_goal() -> FlangeGoal {
    FlangeGoal {
        position: [0.5, 0.0, 0.25],
        velocity: [0.0, 0.125, -1.0],
    }
}

pub fn node_conditions() -> Vec<NodeCondition> {
    vec![
        NodeCondition::Nominal,
        NodeCondition::Fallback {
            detail: "qp infeasible".into(),
        },
        NodeCondition::Idle {
            detail: "no goal".into(),
        },
        NodeCondition::Degraded {
            detail: "no plan".into(),
        },
    ]
}

pub fn node_status(condition: NodeCondition) -> NodeStatus {
    NodeStatus {
        tick: 42,
        compute_us: 12.5,
        condition,
        solver_iterations: 8,
        active_constraints: 3,
        min_distance_m: Some(0.125),
        replans: 5,
        late_ticks: 2,
        wake_late_us: Some(37.5),
    }
}

pub fn sim_event(kind: SimEventKind) -> SimEvent {
    SimEvent {
        tick: 12,
        sim_time_s: 0.05,
        kind,
    }
}

pub fn obstacle_state() -> ObstacleState {
    ObstacleState {
        id: "tree".into(),
        pose: Pose::at([0.6, 0.1, 0.0]),
        shape: tree(),
    }
}

pub fn world_snapshot() -> WorldSnapshot {
    WorldSnapshot {
        tick: 100,
        sim_time_s: 0.5,
        dt_s: 0.005,
        paused: true,
        lockstep: false,
        active_source: "reactive".into(),
        link_names: vec!["base".into(), "link1".into()],
        q: vec![0.1],
        capsules: vec![CapsuleState {
            link_index: 1,
            a: [0.0, 0.0, 0.1],
            b: [0.0, 0.0, 0.3],
            radius_m: 0.06,
        }],
        obstacles: vec![obstacle_state()],
    }
}

pub fn plan_weights() -> PlanWeights {
    PlanWeights {
        tracking: 100.0,
        velocity: 1.0,
        acceleration: 0.5,
        jerk: 0.0,
    }
}

pub fn plan_request() -> PlanRequest {
    PlanRequest {
        start: vec![0.0, 0.5],
        free_start: false,
        task: PlanTask::Waypoints(vec![
            TimedWaypoint {
                time_s: 0.0,
                position: [0.5, 0.0, 0.5],
            },
            TimedWaypoint {
                time_s: 1.0,
                position: [0.5, 0.25, 0.5],
            },
        ]),
        steps: 50,
        dt_s: 0.02,
        weights: plan_weights(),
        safety_distance_m: 0.05,
        obstacles: PlanObstacles::FromSim,
        objective: PlanObjective::Constrained,
        max_iterations: 30,
        obstacle_tracks: Vec::new(),
        limit_scale: 0.75,
        joint_margin_rad: 0.02,
        max_solve_s: 2.5,
    }
}

/// A track of the `tree` obstacle ([`obstacle_state`]): two samples.
pub fn tree_track() -> ObstacleTrack {
    ObstacleTrack {
        obstacle_id: "tree".into(),
        samples: vec![
            TimedPose {
                time_s: 0.0,
                pose: Pose::at([0.6, 0.1, 0.0]),
            },
            TimedPose {
                time_s: 0.5,
                pose: Pose::at([0.6, -0.1, 0.0]),
            },
        ],
    }
}

/// A two-knot plan of a two-joint arm.
pub fn planned_trajectory(status: SolveStatus) -> PlannedTrajectory {
    PlannedTrajectory {
        sequence: 3,
        planned_at_tick: 240,
        start_time_s: 1.25,
        dt_s: 0.125,
        positions: vec![vec![0.0, 0.5], vec![0.25, 0.5]],
        velocities: vec![vec![0.0, 0.0], vec![1.0, -0.5]],
        status,
        min_clearance_m: 0.0625,
    }
}

pub fn circle_task() -> PlanTask {
    PlanTask::Circle {
        centre: [0.5, 0.0, 0.4],
        radius_m: 0.15,
        angular_speed_rad_s: 1.5,
        normal: [0.0, 0.0, 1.0],
        phase_rad: -0.5,
    }
}

pub fn iteration_record() -> IterationRecord {
    IterationRecord {
        cost: 10.0,
        tracking_cost: 6.0,
        smoothness_cost: 3.0,
        clearance_cost: 1.0,
        max_violation: 0.001,
        step_norm: 0.25,
        trust_radius: 0.5,
    }
}

pub fn trajectory(status: SolveStatus) -> Trajectory {
    Trajectory {
        dt_s: 0.02,
        waypoints: vec![vec![0.0, 0.5], vec![0.125, 0.5]],
        stats: SolverStats {
            status,
            iterations: 7,
            banded_fallbacks: 3,
            solve_time_s: 0.75,
            final_cost: 2.5,
            min_clearance_m: 0.0625,
            history: vec![iteration_record()],
            detail: "ok".into(),
        },
    }
}

/// One valid frame of every message kind, several per kind, covering every enum variant.
pub fn samples() -> Vec<(MessageKind, Vec<u8>)> {
    let mut out = vec![
        (MessageKind::JointState, encode(&joint_state())),
        (MessageKind::Distances, encode(&distances())),
        (MessageKind::JointTarget, encode(&joint_target())),
        (MessageKind::ObstacleUpdate, encode(&sphere_update())),
        (MessageKind::PlanRequest, encode(&plan_request())),
        (MessageKind::FlangeGoal, encode(&flange_goal())),
    ];
    for condition in node_conditions() {
        out.push((MessageKind::NodeStatus, encode(&node_status(condition))));
    }
    for kind in sim_event_kinds() {
        out.push((MessageKind::SimEvent, encode(&sim_event(kind))));
    }
    out.push((
        MessageKind::ObstacleUpdate,
        encode(&ObstacleUpdate {
            apply_at_tick: Some(77),
            action: ObstacleAction::Set {
                pose: Pose::default(),
                shape: Some(tree()),
            },
        }),
    ));
    for request in [
        ControlRequest::Reset {
            q: Some(vec![0.0, 1.0]),
        },
        ControlRequest::SelectSource {
            source: "optimizer".into(),
        },
        ControlRequest::Step { ticks: 3 },
    ] {
        out.push((MessageKind::ControlRequest, encode(&request)));
    }
    for reply in [
        ControlReply::Done { tick: 4 },
        ControlReply::Snapshot(world_snapshot()),
        ControlReply::Refused {
            detail: "no".into(),
        },
    ] {
        out.push((MessageKind::ControlReply, encode(&reply)));
    }
    out.push((
        MessageKind::PlanRequest,
        encode(&PlanRequest {
            free_start: true,
            task: circle_task(),
            obstacles: PlanObstacles::Given(vec![obstacle_state()]),
            objective: PlanObjective::Report,
            ..plan_request()
        }),
    ));
    out.push((
        MessageKind::PlanRequest,
        encode(&PlanRequest {
            obstacles: PlanObstacles::Given(vec![obstacle_state()]),
            obstacle_tracks: vec![tree_track()],
            ..plan_request()
        }),
    ));
    out.push((
        MessageKind::Trajectory,
        encode(&trajectory(SolveStatus::Converged)),
    ));
    out.push((
        MessageKind::PlannedTrajectory,
        encode(&planned_trajectory(SolveStatus::Converged)),
    ));
    out
}

/// Every [`SimEventKind`] variant, with small valid values.
pub fn sim_event_kinds() -> Vec<SimEventKind> {
    vec![
        SimEventKind::CommandRejected {
            source: "mpc".into(),
            reason: RejectReason::Undecodable {
                detail: "bad".into(),
            },
        },
        SimEventKind::CommandRejected {
            source: "mpc".into(),
            reason: RejectReason::NonFinite,
        },
        SimEventKind::CommandRejected {
            source: "mpc".into(),
            reason: RejectReason::WrongLength {
                expected: 7,
                got: 6,
            },
        },
        SimEventKind::CommandRejected {
            source: "mpc".into(),
            reason: RejectReason::InactiveSource,
        },
        SimEventKind::CommandRejected {
            source: "mpc".into(),
            reason: RejectReason::Stale {
                tick: 7,
                sim_tick: 30,
            },
        },
        SimEventKind::CommandClamped {
            source: "qp".into(),
            joints_mask: 0b101,
        },
        SimEventKind::WatchdogHold {
            source: "qp".into(),
            silent_s: 0.25,
        },
        SimEventKind::WatchdogResume {
            source: "qp".into(),
        },
        SimEventKind::SourceSwitched {
            from: "qp".into(),
            to: "mpc".into(),
        },
        SimEventKind::ObstacleRejected {
            obstacle_id: "b".into(),
            detail: "no shape".into(),
        },
        SimEventKind::ContactBegin {
            obstacle_id: "b".into(),
            link_index: 5,
        },
        SimEventKind::ContactEnd {
            obstacle_id: "b".into(),
            link_index: 5,
        },
        SimEventKind::Overrun {
            total: 3,
            late_s: 0.001,
        },
        SimEventKind::LockstepMiss {
            participant: "cmd/reactive,status/hybrid-planner".into(),
            total: 2,
        },
        SimEventKind::Reset,
        SimEventKind::InputSuppressed {
            key: "cmd/reactive".into(),
            suppressed: 41,
        },
        SimEventKind::InputDropped {
            queue: "obstacles".into(),
            total: 9,
        },
        SimEventKind::ParticipantGone {
            participant: "reactive".into(),
        },
        SimEventKind::ParticipantBack {
            participant: "reactive".into(),
        },
        SimEventKind::StateInvalid {
            detail: "q[2] is NaN".into(),
        },
    ]
}
