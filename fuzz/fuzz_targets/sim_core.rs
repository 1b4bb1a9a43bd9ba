//! The sim core (`zenarm_sim::SimCore`, the node's logic without Zenoh) fed an arbitrary
//! sequence of what the node hands it: payloads on `cmd/<source>`, `obstacles/<id>`
//! (puts and deletes) and `status/<node>`, decoded control requests, liveliness changes,
//! and ticks (stepped as the node steps them: only while `may_step`, a lockstep miss
//! recorded when the participants did not answer).
//!
//! The input is read as a program by [`arbitrary::Unstructured`]: a config choice, then
//! up to [`MAX_OPS`] operations. Payloads are mostly well-formed frames with values near
//! and beyond the joint limits, some corrupted (cut, a byte flipped) or raw bytes, so
//! both the decoder's refusals and the gate's decisions are reached. At most
//! [`MAX_TICKS`] ticks per input and [`OBSTACLE_IDS`] (plus any id the input spells)
//! keep each run short.
//!
//! Invariants, after every operation:
//! - no panic;
//! - the published state, distances, status and every event pass the receivers'
//!   validation (finite numbers, lengths, ids), and events survive the wire;
//! - every joint is within its limits, up to [`LIMIT_TOLERANCE_RAD`] (0.5 rad);
//! - rejected input leaves the world as it was: a command the gate did not accept leaves
//!   the drive target; an obstacle payload that does not decode, on an invalid id, or
//!   refused by the world leaves every obstacle; a refused control request leaves the
//!   whole snapshot and the target; a status never changes the world; an input on one
//!   obstacle id never changes another.

#![no_main]

use std::collections::BTreeMap;
use std::sync::LazyLock;

use arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;
use zenarm_config::{SimConfig, TimeMode};
use zenarm_messages::{
    ControlReply, ControlRequest, JointTarget, Message, NodeStatus, ObstacleAction, ObstacleState,
    ObstacleUpdate, Pose, Primitive, Shape, ShapePart, SimEvent, decode, encode, validate_id,
};
use zenarm_model::{JointLimits, PANDA_READY, Robot};
use zenarm_sim::{ControlOutcome, INVALID_BEYOND_LIMITS_RAD, SimCore};

/// Operations per input.
const MAX_OPS: usize = 64;
/// Ticks stepped per input.
const MAX_TICKS: u32 = 50;
/// How far outside its limits a joint may be seen: the sim's own bound for a valid state
/// (`INVALID_BEYOND_LIMITS_RAD`, 0.5 rad), which `step` enforces before publishing.
/// Tighter does not hold: an obstacle put down overlapping the arm pushes it through its
/// limits (a 0.4 m sphere at the elbow: joint 5 at 0.36 rad past its limit after 4 ticks;
/// the multibody has no joint limits of its own). See README.md, "Findings".
const LIMIT_TOLERANCE_RAD: f64 = INVALID_BEYOND_LIMITS_RAD;

const SOURCES: [&str; 3] = ["reactive", "optimizer", "hybrid-planner"];
const OBSTACLE_IDS: [&str; 4] = ["ball", "tree", "wall", "o.3"];
const NODES: [&str; 4] = ["reactive", "optimizer", "hybrid-planner", "recorder"];

/// With `ZENARM_FUZZ_TRACE` set, every operation is printed before it runs (to read
/// what a crashing input does: `cargo fuzz run sim_core <file>`).
static TRACE: LazyLock<bool> = LazyLock::new(|| std::env::var_os("ZENARM_FUZZ_TRACE").is_some());

fn trace(line: impl FnOnce() -> String) {
    if *TRACE {
        eprintln!("sim_core: {}", line());
    }
}

static ROBOT: LazyLock<Robot> = LazyLock::new(Robot::panda);
static LIMITS: LazyLock<Vec<JointLimits>> = LazyLock::new(|| ROBOT.limits());

/// A number in `[lo, hi]` mostly, sometimes one of the values that break code: the bounds
/// themselves, zero, infinities, NaN, huge or tiny, or any bit pattern.
fn real(u: &mut Unstructured<'_>, lo: f64, hi: f64) -> Result<f64> {
    Ok(match u.int_in_range(0..=19u8)? {
        0 => f64::from_bits(u.arbitrary()?),
        1 => lo,
        2 => hi,
        3 => {
            const SPECIAL: [f64; 9] = [
                0.0,
                -0.0,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MAX,
                -f64::MAX,
                f64::MIN_POSITIVE,
                1e-300,
            ];
            SPECIAL[usize::from(u.int_in_range(0..=8u8)?)]
        }
        _ => lo + (hi - lo) * f64::from(u.arbitrary::<u16>()?) / f64::from(u16::MAX),
    })
}

/// A string: mostly one of `known`, else whatever the input spells (any UTF-8, any
/// length up to 80 bytes: ids the validation must refuse).
fn name(u: &mut Unstructured<'_>, known: &[&str]) -> Result<String> {
    let pick = usize::from(u.arbitrary::<u8>()?);
    if pick < 224 {
        return Ok(known[pick % known.len()].to_owned());
    }
    let len = u.int_in_range(0..=80usize)?;
    let bytes = u.bytes(len.min(u.len()))?;
    Ok(String::from_utf8_lossy(bytes).into_owned())
}

/// `frame` as sent, or corrupted: cut short, one byte changed, or replaced by raw bytes.
fn corrupt(u: &mut Unstructured<'_>, mut frame: Vec<u8>) -> Result<Vec<u8>> {
    match u.int_in_range(0..=9u8)? {
        0 if !frame.is_empty() => {
            let cut = u.int_in_range(0..=frame.len() - 1)?;
            frame.truncate(cut);
        }
        1 if !frame.is_empty() => {
            let at = u.int_in_range(0..=frame.len() - 1)?;
            frame[at] = u.arbitrary()?;
        }
        2 => {
            let len = u.int_in_range(0..=64usize)?;
            frame = u.bytes(len.min(u.len()))?.to_vec();
        }
        _ => {}
    }
    Ok(frame)
}

fn joint_vector(u: &mut Unstructured<'_>, velocity: bool) -> Result<Vec<f64>> {
    let n = match u.int_in_range(0..=15u8)? {
        0 => usize::from(u.int_in_range(0..=9u8)?),
        1 => usize::from(u.int_in_range(0..=70u8)?),
        _ => LIMITS.len(),
    };
    (0..n)
        .map(|i| {
            let l = LIMITS.get(i).copied();
            match (velocity, l) {
                (true, _) | (false, None) => real(u, -3.0, 3.0),
                (false, Some(l)) => {
                    let span = l.upper - l.lower;
                    real(u, l.lower - 0.3 * span, l.upper + 0.3 * span)
                }
            }
        })
        .collect()
}

fn tick_near(u: &mut Unstructured<'_>, now: u64) -> Result<u64> {
    Ok(match u.int_in_range(0..=7u8)? {
        0 => u.arbitrary()?,
        1 => now.saturating_add(u.arbitrary::<u8>()?.into()),
        2 => now.saturating_sub(u.arbitrary::<u8>()?.into()),
        _ => now.saturating_add(u.int_in_range(0..=2)?),
    })
}

fn pose(u: &mut Unstructured<'_>) -> Result<Pose> {
    let position = [
        real(u, -1.0, 1.0)?,
        real(u, -1.0, 1.0)?,
        real(u, -0.2, 1.2)?,
    ];
    let orientation_xyzw = if u.arbitrary::<u8>()? < 160 {
        [0.0, 0.0, 0.0, 1.0]
    } else {
        [
            real(u, -1.0, 1.0)?,
            real(u, -1.0, 1.0)?,
            real(u, -1.0, 1.0)?,
            real(u, -1.0, 1.0)?,
        ]
    };
    Ok(Pose {
        position,
        orientation_xyzw,
    })
}

fn primitive(u: &mut Unstructured<'_>) -> Result<Primitive> {
    Ok(match u.int_in_range(0..=3u8)? {
        0 => Primitive::Sphere {
            radius_m: real(u, 0.0, 0.4)?,
        },
        1 => Primitive::Box {
            size_m: [real(u, 0.0, 0.6)?, real(u, 0.0, 0.6)?, real(u, 0.0, 0.6)?],
        },
        2 => Primitive::Capsule {
            radius_m: real(u, 0.0, 0.3)?,
            length_m: real(u, 0.0, 0.6)?,
        },
        _ => Primitive::Cylinder {
            radius_m: real(u, 0.0, 0.3)?,
            length_m: real(u, 0.0, 0.6)?,
        },
    })
}

fn shape(u: &mut Unstructured<'_>) -> Result<Shape> {
    if u.arbitrary::<u8>()? < 192 {
        return Ok(Shape::Primitive(primitive(u)?));
    }
    // Up to 18 parts: two beyond the wire's limit of 16.
    let parts = u.int_in_range(0..=18usize)?;
    let parts = (0..parts)
        .map(|_| {
            Ok(ShapePart {
                offset: pose(u)?,
                shape: primitive(u)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Shape::Compound(parts))
}

fn obstacle_update(u: &mut Unstructured<'_>, now: u64) -> Result<ObstacleUpdate> {
    let apply_at_tick = if u.arbitrary()? {
        Some(tick_near(u, now)?)
    } else {
        None
    };
    let action = if u.arbitrary::<u8>()? < 40 {
        ObstacleAction::Remove
    } else {
        ObstacleAction::Set {
            pose: pose(u)?,
            shape: if u.arbitrary::<u8>()? < 96 {
                None
            } else {
                Some(shape(u)?)
            },
        }
    };
    Ok(ObstacleUpdate {
        apply_at_tick,
        action,
    })
}

fn control_request(u: &mut Unstructured<'_>) -> Result<ControlRequest> {
    Ok(match u.int_in_range(0..=5u8)? {
        0 => ControlRequest::Reset {
            q: if u.arbitrary()? {
                Some(joint_vector(u, false)?)
            } else {
                None
            },
        },
        1 => ControlRequest::Pause,
        2 => ControlRequest::Resume,
        3 => ControlRequest::Step {
            ticks: match u.int_in_range(0..=3u8)? {
                0 => u.arbitrary()?,
                _ => u.int_in_range(0..=10)?,
            },
        },
        4 => ControlRequest::SelectSource {
            source: name(u, &SOURCES)?,
        },
        _ => ControlRequest::Snapshot,
    })
}

fn config(u: &mut Unstructured<'_>) -> Result<SimConfig> {
    let mut config = SimConfig::default();
    let choice: u8 = u.arbitrary()?;
    if choice & 1 != 0 {
        config.mode = TimeMode::Lockstep;
    }
    if choice & 2 != 0 {
        config.lockstep.obstacles = vec!["ball".into()];
    }
    if choice & 4 != 0 {
        config.lockstep.participants = vec!["hybrid-planner".into()];
    }
    if choice & 8 != 0 {
        config.lockstep.wait_for_active_source = false;
    }
    config.stale_command_ticks = [48, 0, 1, u64::MAX][usize::from(choice >> 4 & 3)];
    Ok(config)
}

fn obstacles(core: &SimCore) -> BTreeMap<String, ObstacleState> {
    core.snapshot()
        .obstacles
        .into_iter()
        .map(|o| (o.id.clone(), o))
        .collect()
}

fn target(core: &SimCore) -> (Vec<f64>, Vec<f64>) {
    let (q, qd) = core.world().target();
    (q.to_vec(), qd.to_vec())
}

fn valid<M: Message + std::fmt::Debug>(what: &str, msg: &M) {
    if let Err(e) = msg.validate() {
        panic!("the sim would publish an invalid {what}: {e}: {msg:?}");
    }
}

/// What the node publishes after an input or a tick: all of it must be valid.
fn check_outputs(core: &mut SimCore) {
    let state = core.state();
    valid("JointState", state);
    for (i, (q, l)) in state.q.iter().zip(LIMITS.iter()).enumerate() {
        assert!(
            *q >= l.lower - LIMIT_TOLERANCE_RAD && *q <= l.upper + LIMIT_TOLERANCE_RAD,
            "tick {}: q[{i}] = {q} is outside [{}, {}] by more than {LIMIT_TOLERANCE_RAD} rad",
            state.tick,
            l.lower,
            l.upper
        );
    }
    valid("Distances", core.distances());
    let status = NodeStatus {
        min_distance_m: core.distances().min_distance(),
        ..NodeStatus::nominal(core.tick())
    };
    valid("NodeStatus", &status);
    for event in core.take_events() {
        valid("SimEvent", &event);
        let back = decode::<SimEvent>(&encode(&event));
        assert_eq!(
            back.as_ref(),
            Ok(&event),
            "an event does not survive the wire"
        );
    }
}

fn command(u: &mut Unstructured<'_>, core: &mut SimCore) -> Result<()> {
    let source = name(u, &SOURCES)?;
    let msg = JointTarget {
        tick: tick_near(u, core.tick())?,
        q: joint_vector(u, false)?,
        qd: if u.arbitrary()? {
            Some(joint_vector(u, true)?)
        } else {
            None
        },
    };
    let payload = corrupt(u, encode(&msg))?;
    let (before, world) = (target(core), obstacles(core));
    let counters = core.gate_counters();
    trace(|| format!("command {source:?} {:?}", decode::<JointTarget>(&payload)));
    core.handle_command(&source, &payload);
    let after = core.gate_counters();
    assert_eq!(obstacles(core), world, "a command changed the obstacles");
    if after.accepted == counters.accepted {
        assert_eq!(target(core), before, "a refused command changed the target");
    } else {
        let (q, _) = target(core);
        for (v, l) in q.iter().zip(LIMITS.iter()) {
            assert!(
                l.contains(*v),
                "an accepted target {q:?} is outside the limits"
            );
        }
    }
    Ok(())
}

fn obstacle(u: &mut Unstructured<'_>, core: &mut SimCore) -> Result<()> {
    let id = name(u, &OBSTACLE_IDS)?;
    let payload = if u.arbitrary::<u8>()? < 24 {
        None // a Zenoh delete
    } else {
        let update = obstacle_update(u, core.tick())?;
        Some(corrupt(u, encode(&update))?)
    };
    let before = obstacles(core);
    let drive = target(core);
    trace(|| {
        let update = payload.as_deref().map(decode::<ObstacleUpdate>);
        format!("obstacle {id:?} {update:?}")
    });
    core.handle_obstacle(&id, payload.as_deref());
    let mut after = obstacles(core);
    assert_eq!(
        target(core),
        drive,
        "an obstacle update changed the drive target"
    );
    let mine = (before.get(&id).cloned(), after.remove(&id));
    let mut others = before.clone();
    others.remove(&id);
    assert_eq!(after, others, "an update on {id:?} changed other obstacles");
    let update = match &payload {
        _ if validate_id(&id).is_err() => None,
        None => Some(ObstacleUpdate {
            apply_at_tick: None,
            action: ObstacleAction::Remove,
        }),
        Some(bytes) => decode::<ObstacleUpdate>(bytes).ok(),
    };
    let Some(update) = update else {
        assert_eq!(mine.1, mine.0, "a refused obstacle update changed {id:?}");
        return Ok(());
    };
    let next = core.tick().saturating_add(1);
    match (update.apply_at_tick, update.action) {
        (Some(at), _) if at >= next => {
            assert_eq!(mine.1, mine.0, "an update for tick {at} applied at once");
        }
        (_, ObstacleAction::Remove) => assert_eq!(mine.1, None, "{id:?} was not removed"),
        (_, ObstacleAction::Set { pose, shape }) => {
            let expected = shape
                .or_else(|| mine.0.as_ref().map(|o| o.shape.clone()))
                .map(|shape| ObstacleState {
                    id: id.clone(),
                    pose,
                    shape,
                });
            assert!(
                mine.1 == expected || mine.1 == mine.0,
                "{id:?} became {:?}, neither as it was ({:?}) nor as set ({expected:?})",
                mine.1,
                mine.0
            );
        }
    }
    Ok(())
}

fn control(u: &mut Unstructured<'_>, core: &mut SimCore) -> Result<()> {
    let request = control_request(u)?;
    let payload = corrupt(u, encode(&request))?;
    let Ok(request) = decode::<ControlRequest>(&payload) else {
        return Ok(()); // the node refuses it before the core sees it
    };
    let (before, drive) = (core.snapshot(), target(core));
    trace(|| format!("control {request:?}"));
    match core.handle_control(request) {
        ControlOutcome::Reply(ControlReply::Refused { detail }) => {
            assert_eq!(
                core.snapshot(),
                before,
                "a refused request changed the world: {detail}"
            );
            assert_eq!(
                target(core),
                drive,
                "a refused request changed the target: {detail}"
            );
        }
        ControlOutcome::Reply(reply) => valid("ControlReply", &reply),
        ControlOutcome::ReplyAtTick(_) => {}
    }
    Ok(())
}

fn status(u: &mut Unstructured<'_>, core: &mut SimCore) -> Result<()> {
    let node = name(u, &NODES)?;
    let msg = NodeStatus::nominal(tick_near(u, core.tick())?);
    let payload = corrupt(u, encode(&msg))?;
    let (before, drive) = (core.snapshot(), target(core));
    trace(|| format!("status {node:?} {:?}", decode::<NodeStatus>(&payload)));
    core.handle_status(&node, &payload);
    assert_eq!(core.snapshot(), before, "a status changed the world");
    assert_eq!(target(core), drive, "a status changed the target");
    Ok(())
}

fn liveliness(u: &mut Unstructured<'_>, core: &mut SimCore) -> Result<()> {
    let node = name(u, &NODES)?;
    let alive = u.arbitrary()?;
    let before = core.snapshot();
    let drive = target(core);
    trace(|| format!("liveliness {node:?} {alive}"));
    core.liveliness(&node, alive);
    assert_eq!(
        core.snapshot(),
        before,
        "a liveliness change changed the world"
    );
    let held = (core.world().q().to_vec(), vec![0.0; LIMITS.len()]);
    let now = target(core);
    assert!(
        now == drive || now == held,
        "liveliness set the target to {now:?}"
    );
    Ok(())
}

/// Up to `ticks` ticks, as the node steps them.
fn step(core: &mut SimCore, ticks: u32, stepped: &mut u32) {
    for _ in 0..ticks {
        if *stepped >= MAX_TICKS || !core.may_step() {
            return;
        }
        if core.mode() == TimeMode::Lockstep && !core.lockstep_answered() {
            if core.active_source_gone() {
                return; // time holds until the source is back
            }
            core.record_lockstep_miss();
        }
        trace(|| format!("step to tick {}", core.tick() + 1));
        core.step();
        *stepped += 1;
        check_outputs(core);
    }
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let config = config(u)?;
    trace(|| format!("config {config:?}"));
    let mut core = match SimCore::new(ROBOT.clone(), &config, &PANDA_READY) {
        Ok(core) => core,
        Err(e) => panic!("the default world does not build: {e}"),
    };
    check_outputs(&mut core);
    let mut stepped = 0;
    for _ in 0..MAX_OPS {
        if u.is_empty() {
            break;
        }
        match u.int_in_range(0..=9u8)? {
            0 | 1 => command(u, &mut core)?,
            2 | 3 => obstacle(u, &mut core)?,
            4 => control(u, &mut core)?,
            5 => status(u, &mut core)?,
            6 => liveliness(u, &mut core)?,
            _ => {
                let ticks = u.int_in_range(1..=12)?;
                step(&mut core, ticks, &mut stepped);
            }
        }
        check_outputs(&mut core);
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
