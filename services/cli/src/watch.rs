//! `zenarm watch`: a live terminal view of a running sim: joint positions, flange
//! position, minimum distance per obstacle and the closest link, active source, tick
//! rate, recent events.
//!
//! ```text
//! zenarm watch            # refreshes ten times a second until Ctrl-C
//! zenarm watch --once     # one plain-text frame, for scripts
//! ```

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use zenarm_messages::{Distances, JointState, SimEvent, WorldSnapshot, decode, keys};
use zenarm_runtime::Shutdown;

enum Seen {
    State(JointState),
    Distances(Distances),
    Event(SimEvent),
}

/// What the view shows, accumulated from the streams.
#[derive(Debug, Default)]
pub struct View {
    state: Option<JointState>,
    distances: Option<Distances>,
    events: VecDeque<SimEvent>,
    snapshot: Option<WorldSnapshot>,
    tick_times: VecDeque<Instant>,
}

impl View {
    /// The frame as text.
    pub fn render(&self, robot: &str) -> String {
        let mut out = String::new();
        let link_name = |index: u16| {
            self.snapshot
                .as_ref()
                .and_then(|s| s.link_names.get(usize::from(index)).cloned())
                .unwrap_or_else(|| format!("link {index}"))
        };
        let rate = match (self.tick_times.front(), self.tick_times.back()) {
            (Some(a), Some(b)) if self.tick_times.len() > 1 && b > a => {
                (self.tick_times.len() - 1) as f64 / b.duration_since(*a).as_secs_f64()
            }
            _ => 0.0,
        };
        let _ = writeln!(out, "zenarm watch: robot {robot}");
        match &self.snapshot {
            Some(s) => {
                let _ = writeln!(
                    out,
                    "active source: {}   mode: {}{}",
                    s.active_source,
                    if s.lockstep { "lockstep" } else { "realtime" },
                    if s.paused { "   PAUSED" } else { "" }
                );
            }
            None => {
                let _ = writeln!(out, "active source: (no answer from the sim's control)");
            }
        }
        match &self.state {
            Some(s) => {
                let _ = writeln!(
                    out,
                    "tick {}   sim time {:.3} s   tick rate {:.1} Hz",
                    s.tick, s.sim_time_s, rate
                );
                let q: Vec<String> = s.q.iter().map(|v| format!("{v:+.4}")).collect();
                let _ = writeln!(out, "q (rad):   {}", q.join(" "));
                let qd: Vec<String> = s.qd.iter().map(|v| format!("{v:+.4}")).collect();
                let _ = writeln!(out, "qd (rad/s): {}", qd.join(" "));
                let [x, y, z] = s.flange.position;
                let _ = writeln!(out, "flange (m): {x:+.4} {y:+.4} {z:+.4}");
            }
            None => {
                let _ = writeln!(out, "no joint state received yet");
            }
        }
        match &self.distances {
            Some(d) if !d.obstacles.is_empty() => {
                let _ = writeln!(out, "obstacles (minimum distance, closest link):");
                for o in &d.obstacles {
                    if let Some(c) = o.closest_capsule() {
                        let _ = writeln!(
                            out,
                            "  {:<16} {:+.4} m  {}",
                            o.obstacle_id,
                            c.distance_m,
                            link_name(c.link_index)
                        );
                    }
                }
            }
            _ => {
                let _ = writeln!(out, "obstacles: none");
            }
        }
        let _ = writeln!(out, "recent events:");
        for e in self.events.iter().rev() {
            let _ = writeln!(out, "  tick {:>8}  {:?}", e.tick, e.kind);
        }
        out
    }

    fn take(&mut self, seen: Seen) {
        match seen {
            Seen::State(s) => {
                let now = Instant::now();
                self.tick_times.push_back(now);
                while self
                    .tick_times
                    .front()
                    .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(1))
                {
                    self.tick_times.pop_front();
                }
                self.state = Some(s);
            }
            Seen::Distances(d) => self.distances = Some(d),
            Seen::Event(e) => {
                self.events.push_back(e);
                if self.events.len() > 8 {
                    self.events.pop_front();
                }
            }
        }
    }
}

fn snapshot(session: &zenoh::Session, robot: &str) -> Option<WorldSnapshot> {
    zenarm_runtime::world_snapshot(session, robot, Duration::from_secs(2))
}

/// Runs the view until Ctrl-C, or prints one frame with `once` (after the first joint
/// state and distances arrive, waiting at most `timeout`).
pub fn run(
    session: &zenoh::Session,
    robot: &str,
    once: bool,
    timeout: Duration,
) -> anyhow::Result<()> {
    let (tx, rx) = channel::<Seen>();
    let forward = zenarm_runtime::forward_samples::<Seen>;
    let _state = forward(session, keys::state(robot)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::State)
    })?;
    let _distances = forward(session, keys::distances(robot)?, tx.clone(), |b| {
        decode(b).ok().map(Seen::Distances)
    })?;
    let _events = forward(session, keys::events(robot)?, tx, |b| {
        decode(b).ok().map(Seen::Event)
    })?;
    let mut view = View {
        snapshot: snapshot(session, robot),
        ..View::default()
    };
    if once {
        let deadline = Instant::now() + timeout;
        while view.state.is_none() || view.distances.is_none() {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(seen) => view.take(seen),
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {
                    anyhow::bail!(
                        "no joint state and distances from robot {robot:?} within {timeout:?}: is its sim running and reachable?"
                    )
                }
            }
        }
        print!("{}", view.render(robot));
        return Ok(());
    }
    let shutdown = Shutdown::on_signals()?;
    let mut next_frame = Instant::now();
    let mut next_snapshot = Instant::now() + Duration::from_secs(1);
    while !shutdown.is_triggered() {
        match rx.recv_timeout(next_frame.saturating_duration_since(Instant::now())) {
            Ok(seen) => view.take(seen),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let now = Instant::now();
        if now >= next_snapshot {
            view.snapshot = snapshot(session, robot).or(view.snapshot.take());
            next_snapshot = now + Duration::from_secs(1);
        }
        if now >= next_frame {
            // Clear the screen and home the cursor, then draw.
            print!("\x1b[2J\x1b[H{}", view.render(robot));
            next_frame = now + Duration::from_millis(100);
        }
    }
    Ok(())
}
