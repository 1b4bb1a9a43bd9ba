//! The `[reactive]` section: the reactive controller node and its strategies.
//!
//! Every field has its unit in its name or its doc; `config/zenarm.toml` holds the same
//! defaults with comments. The formulation behind the `qp` parameters is documented in
//! `services/reactive/README.md`.

use serde::{Deserialize, Serialize};

use crate::scenario::Task;

/// Which controller the reactive node runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReactiveStrategy {
    /// The report's lift-IK controller, kept faithfully (defects included) for comparison.
    Seed,
    /// The constraint-based velocity QP (Clarabel): whole-arm clearance and joint limits.
    Qp,
    /// The hybrid's reactive layer: the same QP tracking the planner's current plan in
    /// joint space (`[reactive.hybrid]`), the flange task as a secondary term; without a
    /// valid plan, the task alone as `qp`.
    Hybrid,
}

impl ReactiveStrategy {
    /// The name used on the command line and in metrics.
    pub fn name(self) -> &'static str {
        match self {
            ReactiveStrategy::Seed => "seed",
            ReactiveStrategy::Qp => "qp",
            ReactiveStrategy::Hybrid => "hybrid",
        }
    }
}

/// The reactive controller node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReactiveConfig {
    /// `qp` (default), `seed` or `hybrid`.
    pub strategy: ReactiveStrategy,
    /// Command source name: targets go to `cmd/<source>`, status to `status/<source>`.
    pub source: String,
    /// What to track until a client sends a `FlangeGoal` (same format as a scenario's
    /// `[task]`). `None`: hold the flange where it is when the first state arrives.
    pub task: Option<Task>,
    /// Stop commanding when no JointState arrived for this long, s of wall time (the
    /// sim is gone); resume on the next state.
    pub state_timeout_s: f64,
    /// Spin this long for the next input before blocking, microseconds (0: block at
    /// once), but only while inputs come within twice this of each other: in lockstep the
    /// next state follows an answer within the sim's step, and a state that comes within
    /// the spin costs no thread wake-up; in realtime states are a period apart, and the
    /// node blocks at once. Default 200.
    pub spin_us: f64,
    /// The report's controller.
    pub seed: SeedConfig,
    /// The QP controller (also the hybrid's).
    pub qp: QpConfig,
    /// The hybrid's plan tracking (strategy `hybrid`).
    pub hybrid: HybridConfig,
}

impl Default for ReactiveConfig {
    fn default() -> Self {
        Self {
            strategy: ReactiveStrategy::Qp,
            source: "reactive".into(),
            task: None,
            state_timeout_s: 0.5,
            spin_us: 200.0,
            seed: SeedConfig::default(),
            qp: QpConfig::default(),
            hybrid: HybridConfig::default(),
        }
    }
}

/// `[reactive.hybrid]`: how the hybrid's reactive layer follows the planner's plans
/// (`PlannedTrajectory` on `optimizer/trajectory`); see `services/reactive/README.md`,
/// "hybrid". The QP's other terms, its dampers and its joint bounds are `[reactive.qp]`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HybridConfig {
    /// The planner's node name: its liveliness `alive/<planner>` is followed (no plan is
    /// used while it is not alive). Default `"hybrid-planner"`.
    pub planner: String,
    /// A plan is stale, and not followed, once the end of the tick being answered is
    /// more than this after the state it was planned from (`planned_at_tick`), s of sim
    /// time. Default 1.0 (the planner re-plans every 0.25 s by default).
    pub max_plan_age_s: f64,
    /// Gain K of the joint tracking term's position feedback, 1/s: the joint velocity
    /// target is the plan's velocity plus `K` times where the plan is at the end of the
    /// tick less where that velocity alone takes the reference. Default 10.
    pub position_gain_per_s: f64,
    /// Weight `w_j` of the joint tracking term `|x - x_plan|^2`, (s/rad)^2: the primary
    /// term while a plan is followed. Default 1.
    pub joint_weight: f64,
    /// Weight of the flange task term while a plan is followed (the same term as the
    /// `qp`'s, there weighted by `qp.tracking_weight`), (s/m)^2: secondary, two orders
    /// below the joint term. Default 0.01.
    pub task_weight: f64,
    /// `qp.relaxation_allowance` while a plan is followed, in [0, 1): the plan, made
    /// without a fast obstacle where it lands, may pull the arm into it, so the escape
    /// keeps more of its speed. Default 0.2 (kinematically, a plan holding the elbow
    /// where a dropped sphere lands: 61 mm of clearance with 0.2, 56 with 0.3, 27 with
    /// 0.5; the shipped dropping sphere's tracking 208 -> 73 mm).
    pub relaxation_allowance: f64,
    /// `qp.influence_band_m` while a plan is followed, m: the plan keeps its own
    /// clearance (`optimizer.hybrid.safety_distance_m`) and goes around a slow obstacle
    /// as planned, so its dampers engage nearer than the `qp`'s, which get the task alone
    /// round it. Default 0.15 (with the `qp`'s 0.2 the dropping sphere's tracking went
    /// 73 -> 94 mm, the unannounced sphere's 28 -> 39 mm; BENCHMARKS.md, session 15).
    pub influence_band_m: f64,
    /// `qp.fast_obstacle_braking_m_s2` in the hybrid's layer, plan or not, m/s^2. Default
    /// 0: no margin for obstacles seen fast. With the `qp`'s 4 a sphere that parks beside
    /// the circle and dashes on into the hand stops short of contact (-0.0 -> 30.9 mm on
    /// `checks/park-then-dash-at-hand`), but the arm goes round the unannounced sphere
    /// 0.1 m wider and is back on the task 1.28 s after it leaves (0.54 s without; the
    /// issue's figure is 1 s), and the plans, made without the margin, pull against it
    /// (BENCHMARKS.md, session 23).
    pub fast_obstacle_braking_m_s2: f64,
}

impl Default for HybridConfig {
    fn default() -> Self {
        Self {
            planner: "hybrid-planner".into(),
            max_plan_age_s: 1.0,
            position_gain_per_s: 10.0,
            joint_weight: 1.0,
            task_weight: 0.01,
            relaxation_allowance: 0.2,
            influence_band_m: 0.15,
            fast_obstacle_braking_m_s2: 0.0,
        }
    }
}

/// The report's controller: circular target, vertical lift `kappa / (d^2 + eps)` when
/// the minimum distance is inside the trigger distance, exponential filter, damped least
/// squares IK from the current configuration without joint limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeedConfig {
    /// Lift gain kappa, m^3 (the report's `lift_strength`).
    pub kappa_m3: f64,
    /// Regulariser of the lift's denominator, m^2.
    pub eps_m2: f64,
    /// Lift when the minimum distance over every capsule (base included) is below this,
    /// m. The report's `fol_r + avoid_dist` = 0.148 + 0.25: it counts the obstacle radius
    /// a second time, since the distance is already measured from the surface.
    pub trigger_distance_m: f64,
    /// Exponential filter weight of the previous target (the report's `beta`).
    pub beta: f64,
    /// Damping lambda of the least squares IK, m.
    pub ik_damping: f64,
    /// IK iterations per tick (PyBullet's `calculateInverseKinematics` default: 20).
    pub ik_iterations: u32,
    /// IK stops early within this residual, m (PyBullet's default: 1e-4).
    pub ik_tolerance_m: f64,
}

impl Default for SeedConfig {
    fn default() -> Self {
        Self {
            kappa_m3: 0.02,
            eps_m2: 1e-6,
            trigger_distance_m: 0.398,
            beta: 0.9,
            ik_damping: 0.05,
            ik_iterations: 20,
            ik_tolerance_m: 1e-4,
        }
    }
}

/// The velocity QP solved every tick; see `services/reactive/README.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpConfig {
    /// Proportional gain on the flange position error, 1/s.
    pub position_gain_per_s: f64,
    /// Cap on the proportional correction's speed, m/s.
    pub max_correction_m_s: f64,
    /// Weight of the flange velocity tracking term, (s/m)^2.
    pub tracking_weight: f64,
    /// Weight of the posture term (joint velocities towards `robot.home`), (s/rad)^2.
    pub posture_weight: f64,
    /// Gain of the posture pull, 1/s.
    pub posture_gain_per_s: f64,
    /// Weight of the joint velocity regulariser, (s/rad)^2. In the self-motion the task
    /// leaves free, only it and the posture term stop a joint velocity the dampers
    /// started: under the smoothing term such a velocity decays by about
    /// `(w_p + w_v) / w_s` a tick, a time constant of `w_s / ((w_p + w_v) rate)` (with
    /// the default posture and smoothing weights at 240 Hz: 1.25 s at 1e-3; 2.5 s at
    /// 1e-5, long enough for the arm to coast far from home and swing back, showing
    /// above 2 Hz).
    pub velocity_weight: f64,
    /// Weight of the change of joint velocity from the last command, (s/rad)^2: a
    /// smoothing term that spreads fast manoeuvres over more ticks.
    pub smoothing_weight: f64,
    /// No capsule may come closer to an obstacle than this, m. A scenario run replaces
    /// it with the scenario's `safety_distance_m` plus `safety_margin_m`.
    pub safety_distance_m: f64,
    /// Added to a scenario's safety distance, m: covers the drive's tracking lag and the
    /// one-tick delay between measuring and acting.
    pub safety_margin_m: f64,
    /// Capsule-obstacle pairs closer than the safety distance plus this get a
    /// constraint, m (the influence distance is `safety_distance_m + influence_band_m`).
    pub influence_band_m: f64,
    /// Velocity damper gain xi: the largest approach speed allowed at the influence
    /// distance, m/s (it falls linearly to 0 at the safety distance).
    pub damper_gain_m_s: f64,
    /// Deeper than `safety_distance_m - safety_margin_m` (in a scenario run: inside the
    /// scenario's own safety distance), a damper also demands the escape speed
    /// `sqrt(2 a (d_s - margin - d))` with this `a`, m/s^2: the fastest speed from which
    /// the point can still slow down to the dampers' own demand at that boundary, so the
    /// arm leaves in finite time instead of creeping out exponentially.
    pub escape_acceleration_m_s2: f64,
    /// When the dampers cannot all hold, a relaxed tick may leave this share of the
    /// violation reduction the joint bounds allow this tick unused (and at most the least
    /// violation itself), for the tick's cost; in [0, 1). 0: the least violation,
    /// escaping as fast as the limits permit, which drives every joint that helps even a
    /// little to its acceleration bound and throws the flange far off the task (0.63 m on
    /// a sphere dropped onto the elbow, kinematically; 0.07 m with 0.5). Default 0.5:
    /// the qp's cost pulls towards the task, not into the obstacle (the dropping sphere's
    /// tracking 177 -> 14 mm, its clearance 113 -> 96 mm). The hybrid's layer, whose plan
    /// may pull into an obstacle it was made without, has its own
    /// ([`HybridConfig::relaxation_allowance`]).
    pub relaxation_allowance: f64,
    /// Obstacle speeds estimated from the sim's witness points are clamped to this, m/s.
    pub max_obstacle_speed_m_s: f64,
    /// An obstacle seen moving faster than this (the larger of its normal speeds at its
    /// pairs, each the smaller of two ticks' estimates) gets a margin on top of the safety
    /// distance, m/s: it may move again at that speed, and the dampers see only how it
    /// moves now. Default 0.3 (the MPC's `optimizer.mpc_slow_obstacle_m_s`).
    pub fast_obstacle_slow_m_s: f64,
    /// The margin is the ground an arm that gives way at this rate loses before it moves
    /// as fast, `(v^2 - slow^2) / (2 braking)`, m/s^2 (0: no margin). Default 4.
    pub fast_obstacle_braking_m_s2: f64,
    /// The largest margin, m. Default 0.1.
    pub fast_obstacle_margin_cap_m: f64,
    /// The time constant over which a speed seen is forgotten, s (the remembered speed
    /// decays as `exp(-t / memory)`). Default 10.
    pub obstacle_speed_memory_s: f64,
    /// The fastest a margin grows, m/s. Default 0.25.
    pub fast_obstacle_margin_growth_m_s: f64,
    /// Most capsule-obstacle constraints per tick (the closest pairs are kept).
    pub max_constraints: u32,
    /// Stay this far inside every joint position limit, rad.
    pub joint_margin_rad: f64,
    /// A joint nears its position limit (less the margin) at most this many times its
    /// room per second, 1/s: an exponential approach with time constant one over it,
    /// instead of arriving at the braking speed `sqrt(2 a room)` and stopping at the full
    /// acceleration limit, which is a step in acceleration. 0: the braking bound alone.
    pub joint_limit_gain_per_s: f64,
    /// Fraction of the model's joint velocity limits the controller may command (the
    /// drive overshoots a command by a few percent in fast manoeuvres).
    pub velocity_scale: f64,
    /// Fraction of the model's joint acceleration limits the controller may use.
    pub acceleration_scale: f64,
    /// The integrated reference may lead the measured joints by at most this, rad.
    pub max_lead_rad: f64,
    /// Solver iteration cap per tick.
    pub max_iterations: u32,
    /// Solver tolerance (Clarabel's absolute and relative gap and feasibility).
    pub tolerance: f64,
}

/// Default of [`QpConfig::joint_limit_gain_per_s`].
pub const JOINT_LIMIT_GAIN_PER_S: f64 = 8.0;

impl Default for QpConfig {
    fn default() -> Self {
        Self {
            position_gain_per_s: 5.0,
            max_correction_m_s: 0.4,
            tracking_weight: 1.0,
            posture_weight: 1e-3,
            posture_gain_per_s: 1.0,
            velocity_weight: 1e-3,
            smoothing_weight: 0.6,
            safety_distance_m: 0.05,
            safety_margin_m: 0.003,
            influence_band_m: 0.2,
            damper_gain_m_s: 0.5,
            escape_acceleration_m_s2: 1.0,
            relaxation_allowance: 0.5,
            max_obstacle_speed_m_s: 2.0,
            fast_obstacle_slow_m_s: 0.3,
            fast_obstacle_braking_m_s2: 4.0,
            fast_obstacle_margin_cap_m: 0.1,
            obstacle_speed_memory_s: 10.0,
            fast_obstacle_margin_growth_m_s: 0.25,
            max_constraints: 24,
            joint_margin_rad: 0.05,
            joint_limit_gain_per_s: JOINT_LIMIT_GAIN_PER_S,
            velocity_scale: 0.8,
            acceleration_scale: 0.5,
            max_lead_rad: 0.01,
            max_iterations: 50,
            tolerance: 1e-7,
        }
    }
}

impl ReactiveConfig {
    /// Checks every range; on failure the dotted field (under `reactive.`) and why.
    pub fn check(&self) -> Result<(), (String, String)> {
        let field = |name: &str| format!("reactive.{name}");
        if !crate::is_key_segment(&self.source) {
            return Err((
                field("source"),
                format!("{:?} is not a key segment", self.source),
            ));
        }
        if let Some(task) = &self.task {
            task.check("reactive.task")?;
        }
        if !crate::is_key_segment(&self.hybrid.planner) {
            return Err((
                field("hybrid.planner"),
                format!("{:?} is not a key segment", self.hybrid.planner),
            ));
        }
        let h = &self.hybrid;
        let s = &self.seed;
        let q = &self.qp;
        let positive = [
            ("state_timeout_s", self.state_timeout_s),
            ("seed.kappa_m3", s.kappa_m3),
            ("seed.eps_m2", s.eps_m2),
            ("seed.ik_damping", s.ik_damping),
            ("seed.ik_tolerance_m", s.ik_tolerance_m),
            ("qp.max_correction_m_s", q.max_correction_m_s),
            ("qp.tracking_weight", q.tracking_weight),
            ("qp.influence_band_m", q.influence_band_m),
            ("hybrid.influence_band_m", h.influence_band_m),
            ("qp.damper_gain_m_s", q.damper_gain_m_s),
            ("qp.escape_acceleration_m_s2", q.escape_acceleration_m_s2),
            ("qp.max_lead_rad", q.max_lead_rad),
            ("qp.tolerance", q.tolerance),
            ("hybrid.max_plan_age_s", h.max_plan_age_s),
            ("hybrid.joint_weight", h.joint_weight),
        ];
        for (name, v) in positive {
            crate::positive(v).map_err(|m| (field(name), m))?;
        }
        let non_negative = [
            ("spin_us", self.spin_us),
            ("seed.trigger_distance_m", s.trigger_distance_m),
            ("qp.position_gain_per_s", q.position_gain_per_s),
            ("qp.posture_weight", q.posture_weight),
            ("qp.posture_gain_per_s", q.posture_gain_per_s),
            ("qp.velocity_weight", q.velocity_weight),
            ("qp.smoothing_weight", q.smoothing_weight),
            ("qp.safety_distance_m", q.safety_distance_m),
            ("qp.safety_margin_m", q.safety_margin_m),
            ("qp.max_obstacle_speed_m_s", q.max_obstacle_speed_m_s),
            ("qp.fast_obstacle_slow_m_s", q.fast_obstacle_slow_m_s),
            (
                "qp.fast_obstacle_braking_m_s2",
                q.fast_obstacle_braking_m_s2,
            ),
            (
                "qp.fast_obstacle_margin_cap_m",
                q.fast_obstacle_margin_cap_m,
            ),
            ("qp.obstacle_speed_memory_s", q.obstacle_speed_memory_s),
            (
                "qp.fast_obstacle_margin_growth_m_s",
                q.fast_obstacle_margin_growth_m_s,
            ),
            ("qp.joint_margin_rad", q.joint_margin_rad),
            ("qp.joint_limit_gain_per_s", q.joint_limit_gain_per_s),
            ("hybrid.position_gain_per_s", h.position_gain_per_s),
            ("hybrid.task_weight", h.task_weight),
            (
                "hybrid.fast_obstacle_braking_m_s2",
                h.fast_obstacle_braking_m_s2,
            ),
        ];
        for (name, v) in non_negative {
            crate::non_negative(v).map_err(|m| (field(name), m))?;
        }
        if self.spin_us > 100_000.0 {
            return Err((
                field("spin_us"),
                format!("{} us is above 0.1 s", self.spin_us),
            ));
        }
        for (name, v) in [
            ("seed.beta", s.beta),
            ("qp.relaxation_allowance", q.relaxation_allowance),
            ("hybrid.relaxation_allowance", h.relaxation_allowance),
            ("qp.velocity_scale", q.velocity_scale),
            ("qp.acceleration_scale", q.acceleration_scale),
        ] {
            let half_open = matches!(
                name,
                "seed.beta" | "qp.relaxation_allowance" | "hybrid.relaxation_allowance"
            );
            let ok = if half_open {
                (0.0..1.0).contains(&v)
            } else {
                v > 0.0 && v <= 1.0
            };
            if !ok {
                let range = if half_open { "[0, 1)" } else { "(0, 1]" };
                return Err((field(name), format!("{v} must be in {range}")));
            }
        }
        for (name, v) in [
            ("seed.ik_iterations", s.ik_iterations),
            ("qp.max_iterations", q.max_iterations),
            ("qp.max_constraints", q.max_constraints),
        ] {
            if v == 0 {
                return Err((field(name), "must be > 0".into()));
            }
        }
        Ok(())
    }
}
