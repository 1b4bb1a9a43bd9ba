//! The scenario driver: what the runner publishes in answer to each tick, as a state
//! machine without Zenoh.
//!
//! Fed the JointState and Distances of tick N (once both are in), it returns the
//! obstacle updates for tick N+1 (each obstacle posed by its motion at `(N + 1) dt`,
//! tagged with N+1 in lockstep; with its shape at tick 0 in lockstep, and in realtime
//! until the sim's distances show it in the world) and, for the `script` strategy, the JointTarget
//! answering tick N from the script's waypoints. Every other strategy is answered by its
//! node; the driver plans nothing. The last tick is not answered: the run ends there.

use zenarm_config::scenario::{Scenario, Script};
use zenarm_messages::{Distances, JointState, JointTarget, ObstacleAction, ObstacleUpdate, Pose};

use zenarm_geometry::wire_shape;

/// Where the commands of a run come from.
pub enum Commands<'a> {
    /// A node answers the ticks (every strategy but `script`): the driver sends none.
    Node,
    /// The scenario's joint waypoints (the `script` strategy).
    Script(&'a Script),
}

/// What to publish in answer to one tick, in this order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TickOutput {
    /// Obstacle updates, each with the index of its obstacle in the scenario.
    pub obstacles: Vec<(usize, ObstacleUpdate)>,
    /// The command answering the tick, on `cmd/<strategy>`.
    pub command: Option<JointTarget>,
}

/// The per-tick driver of a scenario run.
pub struct Driver<'a> {
    scenario: &'a Scenario,
    dt: f64,
    last_tick: u64,
    lockstep: bool,
    commands: Commands<'a>,
}

impl<'a> Driver<'a> {
    /// A driver for `scenario` at tick period `dt` (s), answering with `commands`;
    /// `lockstep` tags the obstacle updates with the tick they apply to.
    pub fn new(scenario: &'a Scenario, dt: f64, lockstep: bool, commands: Commands<'a>) -> Self {
        Self {
            scenario,
            dt,
            last_tick: (scenario.duration_s / dt).round() as u64,
            lockstep,
            commands,
        }
    }

    /// The scenario it drives.
    pub fn scenario(&self) -> &'a Scenario {
        self.scenario
    }

    /// The run's last tick, `round(duration_s / dt)`.
    pub fn last_tick(&self) -> u64 {
        self.last_tick
    }

    /// Whether the driver answers the ticks with commands of its own.
    pub fn commands(&self) -> bool {
        !matches!(self.commands, Commands::Node)
    }

    /// What to publish in answer to `state`, `distances` the sim's of the same tick
    /// (nothing at or past the last tick).
    pub fn tick(&mut self, state: &JointState, distances: &Distances) -> TickOutput {
        let tick = state.tick;
        if tick >= self.last_tick {
            return TickOutput::default();
        }
        let dt = self.dt;
        let t_next = tick.saturating_add(1) as f64 * dt;
        let obstacles = &self.scenario.obstacles;
        let mut out = TickOutput::default();
        // One update per obstacle and tick. In lockstep the first carries the shape and
        // is tick 0's, tagged for tick 1 like every later one: the one the sim counts as
        // the tick's answer is the pose the tick needs, and the world the sim reports of
        // tick 0 (to a planner's Snapshot) is the same in every run, without the
        // obstacles. In realtime (untagged) every update carries the shape until the
        // sim's distances show the obstacle in its world: a realtime sim keeps the latest
        // update per obstacle key a tick, so a single shaped update can be overwritten by
        // the next, shapeless one before the sim applies it (the sim then rejects every
        // pose, "does not exist yet": realtime runs had no obstacles at all).
        let lockstep = self.lockstep;
        out.obstacles
            .extend(obstacles.iter().enumerate().map(|(i, o)| {
                let shaped = if lockstep {
                    tick == 0
                } else {
                    !distances.obstacles.iter().any(|d| d.obstacle_id == o.id)
                };
                let update = ObstacleUpdate {
                    apply_at_tick: lockstep.then_some(tick.saturating_add(1)),
                    action: ObstacleAction::Set {
                        pose: Pose::at(o.motion.position(t_next)),
                        shape: shaped.then(|| wire_shape(&o.shape)),
                    },
                };
                (i, update)
            }));
        let target = match &self.commands {
            Commands::Node => None,
            Commands::Script(script) => {
                let q = script.q(t_next);
                let q_now = script.q(tick as f64 * dt);
                let qd = q.iter().zip(&q_now).map(|(a, b)| (a - b) / dt).collect();
                Some((q, qd))
            }
        };
        out.command = target.map(|(q, qd)| JointTarget {
            tick,
            q,
            qd: Some(qd),
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 240.0;

    fn scenario() -> Scenario {
        Scenario::from_toml_str(
            include_str!("../../../../config/scenarios/front-circle-sweeping-sphere.toml"),
            std::path::Path::new("front-circle-sweeping-sphere.toml"),
        )
        .expect("the shipped scenario parses")
    }

    fn state(s: &Scenario, tick: u64) -> JointState {
        JointState {
            tick,
            sim_time_s: tick as f64 * DT,
            q: s.start.clone(),
            qd: vec![0.0; s.start.len()],
            torque: vec![0.0; s.start.len()],
            flange: Pose::at([0.0; 3]),
        }
    }

    /// The sim's distances of `tick` without obstacles.
    fn empty(tick: u64) -> Distances {
        Distances {
            tick,
            sim_time_s: tick as f64 * DT,
            obstacles: Vec::new(),
        }
    }

    /// The sim's distances of `tick` with the ball in its world.
    fn with_ball(tick: u64) -> Distances {
        Distances {
            obstacles: vec![zenarm_messages::ObstacleDistances {
                obstacle_id: "ball".into(),
                closest: 0,
                capsules: Vec::new(),
            }],
            ..empty(tick)
        }
    }

    fn set(pose: [f64; 3], shape: bool, s: &Scenario, at: Option<u64>) -> ObstacleUpdate {
        ObstacleUpdate {
            apply_at_tick: at,
            action: ObstacleAction::Set {
                pose: Pose::at(pose),
                shape: shape.then(|| wire_shape(&s.obstacles[0].shape)),
            },
        }
    }

    #[test]
    fn the_script_answers_each_tick_with_its_next_waypoint_and_the_ball_moves_ahead() {
        let s = scenario();
        let script = s.script.as_ref().expect("a script");
        let mut driver = Driver::new(&s, DT, true, Commands::Script(script));
        let last = driver.last_tick();
        assert_eq!(last, (s.duration_s * 240.0).round() as u64);
        assert!(driver.commands());
        let motion = &s.obstacles[0].motion;

        // Tick 0 (lockstep): the ball posed for tick 1, with its shape.
        let out = driver.tick(&state(&s, 0), &empty(0));
        assert_eq!(
            out.obstacles,
            [(0, set(motion.position(DT), true, &s, Some(1)))]
        );
        let qd: Vec<f64> = script
            .q(DT)
            .iter()
            .zip(script.q(0.0))
            .map(|(a, b)| (a - b) / DT)
            .collect();
        assert_eq!(
            out.command,
            Some(JointTarget {
                tick: 0,
                q: script.q(DT),
                qd: Some(qd),
            })
        );

        // A later tick: one update for the next tick, the command answering this one.
        let out = driver.tick(&state(&s, 600), &with_ball(600));
        let t = 601.0 * DT;
        assert_eq!(
            out.obstacles,
            [(0, set(motion.position(t), false, &s, Some(601)))]
        );
        let target = out.command.expect("a command");
        assert_eq!((target.tick, target.q), (600, script.q(t)));

        // The last tick ends the run: nothing to answer.
        assert_eq!(
            driver.tick(&state(&s, last), &with_ball(last)),
            TickOutput::default()
        );
    }

    #[test]
    fn a_node_strategy_gets_the_obstacles_only_and_realtime_updates_are_untagged() {
        let s = scenario();
        let mut driver = Driver::new(&s, DT, false, Commands::Node);
        assert!(!driver.commands());
        // Until the sim's distances show the ball, every update carries its shape (one
        // update per obstacle: a realtime sim keeps the latest per key a tick); then only
        // the pose.
        for tick in [0, 1, 2] {
            let out = driver.tick(&state(&s, tick), &empty(tick));
            let pose = s.obstacles[0].motion.position((tick + 1) as f64 * DT);
            assert_eq!(
                out.obstacles,
                [(0, set(pose, true, &s, None))],
                "tick {tick}"
            );
            assert_eq!(out.command, None);
        }
        let out = driver.tick(&state(&s, 3), &with_ball(3));
        let pose = s.obstacles[0].motion.position(4.0 * DT);
        assert_eq!(out.obstacles, [(0, set(pose, false, &s, None))]);
        assert_eq!(out.command, None);
    }
}
