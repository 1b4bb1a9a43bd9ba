//! `zenarm obstacle`: add, move, remove and sweep obstacles in a running sim, in place of
//! the study's GUI sliders.
//!
//! ```text
//! zenarm obstacle add ball --sphere 0.05 --at 0.5 0 0.5
//! zenarm obstacle move ball 0.5 0.1 0.5
//! zenarm obstacle sweep ball --from 0.6 -0.4 0.5 --to 0.6 0.4 0.5 --speed 0.1 --back-and-forth
//! zenarm obstacle remove ball
//! ```

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Subcommand};
use zenarm_messages::{
    Message, ObstacleAction, ObstacleState, ObstacleUpdate, Pose, Primitive, Shape, SimEvent,
    SimEventKind, decode, encode, keys, validate_id,
};
use zenarm_runtime::Shutdown;
use zenoh::Wait;

use crate::UsageError;

/// Obstacle commands.
#[derive(Debug, Subcommand)]
pub enum ObstacleCommand {
    /// Add an obstacle (or replace the shape of an existing one) at a position.
    #[command(allow_negative_numbers = true)]
    Add {
        /// Obstacle id ([A-Za-z0-9_.-], up to 64 bytes).
        id: String,
        /// The shape (exactly one).
        #[command(flatten)]
        shape: ShapeArgs,
        /// Position of the obstacle's centre, m (world frame).
        #[arg(long, value_names = ["X", "Y", "Z"], num_args = 3, required = true)]
        at: Vec<f64>,
    },
    /// Move an existing obstacle to X Y Z (m).
    #[command(allow_negative_numbers = true)]
    Move {
        /// Obstacle id.
        id: String,
        /// New position, m.
        #[arg(value_names = ["X", "Y", "Z"], num_args = 3, required = true)]
        position: Vec<f64>,
    },
    /// Remove an obstacle.
    Remove {
        /// Obstacle id.
        id: String,
    },
    /// Move an obstacle along a straight line at a steady speed, like someone dragging a
    /// slider: publishes a pose `--rate` times a second until the end (or, with
    /// `--back-and-forth`, until Ctrl-C).
    #[command(allow_negative_numbers = true)]
    Sweep {
        /// Obstacle id.
        id: String,
        /// Shape to give the obstacle at the start (needed if it does not exist yet).
        #[command(flatten)]
        shape: ShapeArgs,
        /// Start position, m.
        #[arg(long, value_names = ["X", "Y", "Z"], num_args = 3, required = true)]
        from: Vec<f64>,
        /// End position, m.
        #[arg(long, value_names = ["X", "Y", "Z"], num_args = 3, required = true)]
        to: Vec<f64>,
        /// Speed along the line, m/s.
        #[arg(long, value_name = "M_PER_S")]
        speed: f64,
        /// Go back and forth between the two ends until interrupted.
        #[arg(long)]
        back_and_forth: bool,
        /// Poses published per second.
        #[arg(long, default_value_t = 60.0, value_name = "HZ")]
        rate: f64,
    },
}

/// One primitive shape, from the command line.
#[derive(Debug, Args)]
#[group(multiple = false)]
pub struct ShapeArgs {
    /// A sphere of radius R (m).
    #[arg(long, value_name = "R")]
    sphere: Option<f64>,
    /// A box of full edge lengths X Y Z (m).
    #[arg(long = "box", value_names = ["X", "Y", "Z"], num_args = 3)]
    cuboid: Option<Vec<f64>>,
    /// A capsule along z: radius R, segment length L between the sphere centres (m).
    #[arg(long, value_names = ["R", "L"], num_args = 2)]
    capsule: Option<Vec<f64>>,
    /// A cylinder along z: radius R, height L (m).
    #[arg(long, value_names = ["R", "L"], num_args = 2)]
    cylinder: Option<Vec<f64>>,
}

impl ShapeArgs {
    fn shape(&self) -> Option<Shape> {
        let primitive = if let Some(r) = self.sphere {
            Primitive::Sphere { radius_m: r }
        } else if let Some(s) = &self.cuboid {
            Primitive::Box {
                size_m: [s[0], s[1], s[2]],
            }
        } else if let Some(v) = &self.capsule {
            Primitive::Capsule {
                radius_m: v[0],
                length_m: v[1],
            }
        } else if let Some(v) = &self.cylinder {
            Primitive::Cylinder {
                radius_m: v[0],
                length_m: v[1],
            }
        } else {
            return None;
        };
        Some(Shape::Primitive(primitive))
    }
}

fn point(v: &[f64]) -> [f64; 3] {
    [v[0], v[1], v[2]]
}

/// How long a one-shot command waits for a sim to be listening.
const WAIT_FOR_SIM: Duration = Duration::from_secs(5);
/// How long a one-shot command waits for the sim's world to show its update.
const WAIT_FOR_APPLIED: Duration = Duration::from_secs(5);
/// How often an update the sim's world does not show yet is sent again (an update is
/// the whole state of its obstacle, so sending it twice is harmless).
const RESEND_EVERY: Duration = Duration::from_millis(500);
/// How long each look at the sim's world (a snapshot query) may take.
const SNAPSHOT_WAIT: Duration = Duration::from_millis(500);

/// A publisher on `obstacles/<id>` that has seen the sim's subscriber.
struct ObstaclePublisher<'s> {
    session: &'s zenoh::Session,
    robot: String,
    id: String,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl<'s> ObstaclePublisher<'s> {
    /// For an `id` [`check`] accepted.
    fn new(session: &'s zenoh::Session, robot: &str, id: &str) -> anyhow::Result<Self> {
        let key = keys::obstacle(robot, id)?;
        let publisher = session
            .declare_publisher(key.clone())
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish on {key}: {e}"))?;
        // Never sleep a fixed time: wait until the sim's subscriber is matched.
        zenarm_runtime::wait_matched(&publisher, WAIT_FOR_SIM).map_err(|_| {
            anyhow::anyhow!(
                "no sim subscribes to {key} (waited {WAIT_FOR_SIM:?}): is a sim for robot {robot:?} running and reachable?"
            )
        })?;
        Ok(Self {
            session,
            robot: robot.to_owned(),
            id: id.to_owned(),
            publisher,
        })
    }

    fn send(&self, update: &ObstacleUpdate) -> anyhow::Result<()> {
        update
            .validate()
            .map_err(|e| UsageError(format!("invalid obstacle: {e}")))?;
        self.publisher
            .put(encode(update))
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish the obstacle update: {e}"))
    }

    /// Sends `update` and returns once the sim's world shows it (its snapshot, which
    /// every role may query), sending it again while it does not: a published sample is
    /// not acknowledged, and one lost on the way (a router's hiccup, a link's) would
    /// otherwise be reported as done. Fails with the sim's reason if it refuses the
    /// update (its `ObstacleRejected` event), or when the world still does not show it
    /// after [`WAIT_FOR_APPLIED`] (another client changing the same obstacle meanwhile
    /// is one way: the error says what the world holds).
    fn send_applied(&self, update: &ObstacleUpdate) -> anyhow::Result<()> {
        let (refusals, refused) = std::sync::mpsc::channel::<String>();
        let id = self.id.clone();
        let _events = self
            .session
            .declare_subscriber(keys::events(&self.robot)?)
            .callback(move |sample| {
                if let Ok(SimEvent {
                    kind:
                        SimEventKind::ObstacleRejected {
                            obstacle_id,
                            detail,
                        },
                    ..
                }) = decode::<SimEvent>(&sample.payload().to_bytes())
                    && obstacle_id == id
                {
                    let _ = refusals.send(detail);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to the sim's events: {e}"))?;
        let deadline = Instant::now() + WAIT_FOR_APPLIED;
        let mut resend_at = Instant::now();
        let mut last_seen = None;
        loop {
            if Instant::now() >= resend_at {
                self.send(update)?;
                resend_at = Instant::now() + RESEND_EVERY;
            }
            let world = zenarm_runtime::world_snapshot(self.session, &self.robot, SNAPSHOT_WAIT);
            if let Ok(detail) = refused.try_recv() {
                anyhow::bail!(
                    "the sim refused the update of obstacle {:?}: {detail}",
                    self.id
                );
            }
            if let Some(world) = world {
                let now = world.obstacles.into_iter().find(|o| o.id == self.id);
                if shows(now.as_ref(), &update.action) {
                    return Ok(());
                }
                last_seen = Some(now);
            }
            if Instant::now() >= deadline {
                let seen = match last_seen {
                    None => "no sim answered a snapshot query".to_owned(),
                    Some(None) => "its world has no such obstacle".to_owned(),
                    Some(Some(o)) => {
                        format!("its world has it at {:?} ({:?})", o.pose.position, o.shape)
                    }
                };
                anyhow::bail!(
                    "the sim did not apply the update of obstacle {:?} within \
                     {WAIT_FOR_APPLIED:?}: {seen}",
                    self.id
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Whether an obstacle as the sim's world holds it (`None`: absent) shows `action`.
fn shows(now: Option<&ObstacleState>, action: &ObstacleAction) -> bool {
    match (action, now) {
        (ObstacleAction::Remove, now) => now.is_none(),
        (ObstacleAction::Set { .. }, None) => false,
        (ObstacleAction::Set { pose, shape }, Some(o)) => {
            let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(a, b)| (a - b).abs() <= 1e-9);
            close(&o.pose.position, &pose.position)
                && close(&o.pose.orientation_xyzw, &pose.orientation_xyzw)
                && shape.as_ref().is_none_or(|s| *s == o.shape)
        }
    }
}

fn set(pose: [f64; 3], shape: Option<Shape>) -> ObstacleUpdate {
    ObstacleUpdate {
        apply_at_tick: None,
        action: ObstacleAction::Set {
            pose: Pose::at(pose),
            shape,
        },
    }
}

/// An obstacle command checked: what it will send.
enum Checked {
    /// One update, returned once the sim's world shows it.
    Apply { id: String, update: ObstacleUpdate },
    /// A sweep: its first pose (and shape), then a pose every `period`.
    Sweep {
        id: String,
        first: ObstacleUpdate,
        sweep: Sweep,
        period: Duration,
        back_and_forth: bool,
    },
}

/// Checks `command` without the network: a usage error for anything the sim would
/// refuse by the wire's rules (an id, a shape, a number).
fn check(command: ObstacleCommand) -> Result<Checked, UsageError> {
    let id_ok =
        |id: &str| validate_id(id).map_err(|e| UsageError(format!("obstacle id {id:?}: {e}")));
    match command {
        ObstacleCommand::Add { id, shape, at } => {
            id_ok(&id)?;
            let shape = shape.shape().ok_or_else(|| {
                UsageError(
                    "give the shape: --sphere R, --box X Y Z, --capsule R L or --cylinder R L"
                        .into(),
                )
            })?;
            let update = set(point(&at), Some(shape));
            update
                .validate()
                .map_err(|e| UsageError(format!("invalid obstacle: {e}")))?;
            Ok(Checked::Apply { id, update })
        }
        ObstacleCommand::Move { id, position } => {
            id_ok(&id)?;
            let update = set(point(&position), None);
            update
                .validate()
                .map_err(|e| UsageError(format!("invalid position: {e}")))?;
            Ok(Checked::Apply { id, update })
        }
        ObstacleCommand::Remove { id } => {
            id_ok(&id)?;
            Ok(Checked::Apply {
                id,
                update: ObstacleUpdate {
                    apply_at_tick: None,
                    action: ObstacleAction::Remove,
                },
            })
        }
        ObstacleCommand::Sweep {
            id,
            shape,
            from,
            to,
            speed,
            back_and_forth,
            rate,
        } => {
            id_ok(&id)?;
            if !(speed.is_finite() && speed > 0.0) {
                return Err(UsageError(format!(
                    "--speed {speed} must be a positive number of m/s"
                )));
            }
            if !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
                return Err(UsageError(format!(
                    "--rate {rate} must be in (0, 10000] Hz"
                )));
            }
            let sweep = Sweep::new(point(&from), point(&to), speed, back_and_forth);
            let first = set(sweep.at(0.0), shape.shape());
            first
                .validate()
                .map_err(|e| UsageError(format!("invalid sweep: {e}")))?;
            set(sweep.at(sweep.duration_s().min(1.0)), None)
                .validate()
                .map_err(|e| UsageError(format!("invalid sweep: {e}")))?;
            Ok(Checked::Sweep {
                id,
                first,
                sweep,
                period: Duration::from_secs_f64(1.0 / rate),
                back_and_forth,
            })
        }
    }
}

/// Runs an obstacle command for robot `robot` on the session `open` gives, and closes
/// it. The command is checked first: a usage error comes before any network.
pub fn run(
    open: impl FnOnce() -> anyhow::Result<zenoh::Session>,
    robot: &str,
    command: ObstacleCommand,
) -> anyhow::Result<()> {
    let checked = check(command)?;
    let session = open()?;
    let result = perform(&session, robot, checked);
    let _ = session.close().wait();
    result
}

fn perform(session: &zenoh::Session, robot: &str, checked: Checked) -> anyhow::Result<()> {
    match checked {
        Checked::Apply { id, update } => {
            ObstaclePublisher::new(session, robot, &id)?.send_applied(&update)
        }
        Checked::Sweep {
            id,
            first,
            sweep,
            period,
            back_and_forth,
        } => {
            let publisher = ObstaclePublisher::new(session, robot, &id)?;
            let shutdown = Shutdown::on_signals()?;
            // The first pose (and the shape) surely arrives; the stream of poses after
            // it is a stream: a lost one is replaced by the next.
            publisher.send_applied(&first)?;
            let start = Instant::now();
            let mut k: u32 = 1;
            loop {
                let due = start + period * k;
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                if shutdown.is_triggered() {
                    break;
                }
                let t = due.duration_since(start).as_secs_f64();
                publisher.send(&set(sweep.at(t), None))?;
                if !back_and_forth && t >= sweep.duration_s() {
                    break;
                }
                k = k.checked_add(1).context("sweep ran too long")?;
            }
            Ok(())
        }
    }
}

/// A straight-line sweep at constant speed, optionally back and forth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sweep {
    from: [f64; 3],
    to: [f64; 3],
    duration_s: f64,
    back_and_forth: bool,
}

impl Sweep {
    /// A sweep from `from` to `to` at `speed` m/s.
    pub fn new(from: [f64; 3], to: [f64; 3], speed: f64, back_and_forth: bool) -> Self {
        let length = (0..3)
            .map(|i| (to[i] - from[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        Self {
            from,
            to,
            duration_s: length / speed,
            back_and_forth,
        }
    }

    /// Time to go from one end to the other, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Position at time `t` s after the start.
    pub fn at(&self, t: f64) -> [f64; 3] {
        let s = if self.duration_s <= 0.0 {
            1.0
        } else if self.back_and_forth {
            // Triangle wave: 0 -> 1 -> 0 with period 2 * duration.
            let phase = (t / self.duration_s).rem_euclid(2.0);
            if phase <= 1.0 { phase } else { 2.0 - phase }
        } else {
            (t / self.duration_s).min(1.0)
        };
        std::array::from_fn(|i| self.from[i] + (self.to[i] - self.from[i]) * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_moves_at_its_speed_and_turns_at_the_ends() {
        let s = Sweep::new([0.0, 0.0, 0.5], [0.0, 0.2, 0.5], 0.1, true);
        assert!((s.duration_s() - 2.0).abs() < 1e-12);
        assert_eq!(s.at(0.0), [0.0, 0.0, 0.5]);
        assert!((s.at(1.0)[1] - 0.1).abs() < 1e-12);
        assert!((s.at(2.0)[1] - 0.2).abs() < 1e-12);
        assert!((s.at(3.0)[1] - 0.1).abs() < 1e-12, "on its way back");
        assert!(s.at(4.0)[1].abs() < 1e-12);
        let once = Sweep::new([0.0, 0.0, 0.5], [0.0, 0.2, 0.5], 0.1, false);
        assert_eq!(once.at(10.0), [0.0, 0.2, 0.5], "stops at the end");
    }
}
