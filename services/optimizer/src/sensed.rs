//! The obstacles as the sim reports them, and where they will be: what a planner that
//! sees the world only through the sim (`Snapshot`) knows of it.
//!
//! Each snapshot ([`SensedObstacles::observe`]) gives every obstacle's pose at a sim
//! time. An obstacle's velocity is the finite difference of its last two sightings,
//! `(p_now - p_before) / (t_now - t_before)`, its speed capped at [`MAX_SPEED_M_S`]; its
//! future is predicted at that constant velocity from its last sighting, its
//! orientation held ([`SensedObstacles::path`]; [`SensedObstacles::path_bounded`] stops a
//! fast one after a given travel). Constant velocity is exact for the
//! shipped obstacles between the ends of their motion (static or linear) and is what
//! the issue asks for; a turning obstacle is followed one snapshot late, and every
//! snapshot says how far the world departed from the prediction
//! ([`Change::max_deviation_m`]) so a planner can re-plan when it matters. With a
//! [`MarginRule`] each obstacle also carries an extra distance for a planner to keep
//! from it, from the fastest it has recently been seen moving
//! ([`SensedObstacles::margins`]).
//!
//! Pure: the caller supplies the sim time of each snapshot.

use std::collections::BTreeMap;

use nalgebra::{Rotation3, Vector3};

pub use zenarm_config::fast_obstacle::MarginRule;
use zenarm_geometry::pose_from_wire;
use zenarm_messages::{ObstacleState, Pose};

use crate::problem::Obstacle;

/// The largest speed an estimate takes, m/s. A sighting that implies more (a teleported
/// obstacle, a client that moved one in a jump, two snapshots a tick apart with a pose
/// update between them) is believed in direction but not in speed, so one bad sighting
/// cannot throw the prediction of a 1 s horizon further than 5 m (and the next sighting
/// corrects it). Faster than any obstacle the shipped scenarios move (0.1 m/s) or than
/// the arm can avoid.
pub const MAX_SPEED_M_S: f64 = 5.0;

/// The fastest turn a prediction follows, rad/s: an estimate above it (a corner in an
/// obstacle's path read as a turn) predicts a straight line.
pub const MAX_TURN_RATE_RAD_S: f64 = 2.0;

/// Two successive turn estimates agree when they differ by at most this share of the
/// larger (a steady turn, not a corner or noise).
const TURN_AGREEMENT: f64 = 0.2;

/// Below this speed an obstacle's heading, and so its turn, is not estimated, m/s.
const MIN_TURN_SPEED_M_S: f64 = 0.02;

/// What one snapshot changed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Change {
    /// Ids seen now and not in the previous snapshot, sorted.
    pub appeared: Vec<String>,
    /// Ids of the previous snapshot missing from this one, sorted.
    pub gone: Vec<String>,
    /// The largest distance between an obstacle's sensed position and where the previous
    /// estimate predicted it at this snapshot's time, m (0 for obstacles seen for the
    /// first time, and with none).
    pub max_deviation_m: f64,
}

impl Change {
    /// Whether an obstacle appeared or went.
    pub fn membership_changed(&self) -> bool {
        !self.appeared.is_empty() || !self.gone.is_empty()
    }
}

/// One obstacle's estimate.
#[derive(Debug, Clone)]
struct Track {
    /// As last sensed (its pose and shape).
    state: ObstacleState,
    /// The same as a problem's obstacle (its parts built once per sighting).
    obstacle: Obstacle,
    /// Sim time of the last sighting, s.
    seen_s: f64,
    /// Estimated velocity, m/s: the chord from the sighting before, so the heading
    /// half an interval back.
    velocity: [f64; 3],
    /// The time from the sighting before, s (`NAN` for a first sighting).
    interval_s: f64,
    /// The turn of the heading between the last two chords, rad/s about its axis
    /// (`None` when either was too slow to have one, or the interval was not positive).
    raw_turn: Option<Vector3<f64>>,
    /// The turn a prediction follows, rad/s: the last two raw turns when they agree and
    /// are under [`MAX_TURN_RATE_RAD_S`], else none (zero).
    turn: Vector3<f64>,
    /// The fastest it has been seen moving, decayed since ([`MarginRule`]), m/s, as of
    /// `seen_s`.
    recent_speed_m_s: f64,
    /// The extra distance a planner keeps from it, m ([`SensedObstacles::margins`]).
    margin_m: f64,
}

impl Track {
    /// The predicted position at time `t`: constant velocity from the last sighting, or
    /// with `turns`, a steady turn at [`Track::turn`] (a constant speed along a circular
    /// arc; a line when there is none).
    fn position_at(&self, t: f64, turns: bool) -> [f64; 3] {
        let since = t - self.seen_s;
        let p = self.state.pose.position;
        let v = self.velocity;
        // A non-finite time predicts nothing: the last sighting.
        if !since.is_finite() {
            return p;
        }
        let rate = self.turn.norm();
        if !turns || rate == 0.0 {
            return [
                p[0] + v[0] * since,
                p[1] + v[1] * since,
                p[2] + v[2] * since,
            ];
        }
        let axis = self.turn / rate;
        // The chord's heading is half an interval old: turned on to the sighting's.
        let v = Rotation3::from_scaled_axis(self.turn * (0.5 * self.interval_s)) * Vector3::from(v);
        let along = axis * axis.dot(&v);
        let across = v - along;
        let angle = rate * since;
        let d = along * since
            + across * (angle.sin() / rate)
            + axis.cross(&across) * ((1.0 - angle.cos()) / rate);
        [p[0] + d.x, p[1] + d.y, p[2] + d.z]
    }
}

/// The turn of the heading from chord `a` to chord `b`, whose midpoints are `dt_s`
/// apart, rad/s about its axis (`None` when either is slower than
/// [`MIN_TURN_SPEED_M_S`] or `dt_s` is not a positive time).
fn turn_between(a: [f64; 3], b: [f64; 3], dt_s: f64) -> Option<Vector3<f64>> {
    let (a, b) = (Vector3::from(a), Vector3::from(b));
    if !(dt_s > 0.0 && dt_s.is_finite())
        || a.norm() < MIN_TURN_SPEED_M_S
        || b.norm() < MIN_TURN_SPEED_M_S
    {
        return None;
    }
    let cross = a.cross(&b);
    let angle = cross.norm().atan2(a.dot(&b));
    if cross.norm() == 0.0 {
        return Some(Vector3::zeros());
    }
    Some(cross.normalize() * (angle / dt_s))
}

/// The turn a prediction follows, from the last two raw estimates: the newer when they
/// agree (within [`TURN_AGREEMENT`] of the larger) and it is under
/// [`MAX_TURN_RATE_RAD_S`], else zero.
fn steady_turn(previous: Option<Vector3<f64>>, now: Option<Vector3<f64>>) -> Vector3<f64> {
    match (previous, now) {
        (Some(a), Some(b))
            if b.norm() <= MAX_TURN_RATE_RAD_S
                && (b - a).norm() <= TURN_AGREEMENT * a.norm().max(b.norm()) =>
        {
            b
        }
        _ => Vector3::zeros(),
    }
}

/// The obstacles as last sensed, with their estimated velocities, by id.
#[derive(Debug, Default, Clone)]
pub struct SensedObstacles {
    tracks: BTreeMap<String, Track>,
    /// The margins' rule (`None`: every margin 0).
    margins: Option<MarginRule>,
    /// Whether predictions follow an obstacle's steady turn ([`SensedObstacles::with_turns`]).
    turns: bool,
}

impl SensedObstacles {
    /// Nothing sensed yet; no margins.
    pub fn new() -> Self {
        Self::default()
    }

    /// Nothing sensed yet; margins by `rule`.
    pub fn with_margins(rule: MarginRule) -> Self {
        Self {
            margins: Some(rule),
            ..Self::default()
        }
    }

    /// The same, predicting an obstacle that turns steadily along its arc (constant
    /// speed and turn rate, the turn estimated from its last three sightings, two
    /// estimates that agree) instead of along the tangent: the hybrid's 3 s plans, where
    /// a straight line put a sphere going round a 0.25 m circle 0.37 m from where it
    /// would be (BENCHMARKS.md, session 24). Without it, and for an obstacle without a
    /// steady turn, constant velocity.
    pub fn with_turns(self) -> Self {
        Self {
            turns: true,
            ..self
        }
    }

    /// Whether every obstacle sensed has been slower than `slow_m_s` of late: its
    /// remembered speed ([`MarginRule::memory_s`]) at most that (true with none sensed;
    /// without a rule, only the last estimate counts).
    pub fn slower_than(&self, slow_m_s: f64) -> bool {
        self.tracks.values().all(|t| {
            let [x, y, z] = t.velocity;
            t.recent_speed_m_s.max((x * x + y * y + z * z).sqrt()) <= slow_m_s
        })
    }

    /// Each obstacle's extra distance for a planner to keep, m, in
    /// [`SensedObstacles::obstacles`] order ([`MarginRule`]; 0 without one, or for an
    /// obstacle never seen faster than its `slow_m_s`).
    pub fn margins(&self) -> Vec<f64> {
        self.tracks.values().map(|t| t.margin_m).collect()
    }

    /// A snapshot of the sim's obstacles at sim time `t` (s): new poses; each obstacle's
    /// velocity estimated by finite difference from its previous sighting (zero for one
    /// seen once, or when `dt <= 0`, as after a sim reset); returns what changed: ids that
    /// appeared or went, and the largest distance between an obstacle's sensed position
    /// and where the previous estimate predicted it at `t` (0 for new ones). An id listed
    /// twice in `world` counts once, its last entry.
    pub fn observe(&mut self, t: f64, world: &[ObstacleState]) -> Change {
        let mut previous = std::mem::take(&mut self.tracks);
        let mut change = Change::default();
        for state in world {
            let track = previous.get(&state.id);
            // The time from the sighting before (`NAN` for a first one).
            let dt = track.map_or(f64::NAN, |track| t - track.seen_s);
            let (velocity, deviation, recent, margin) = match track {
                Some(track) => {
                    let predicted = track.position_at(t, self.turns);
                    let deviation = distance(&predicted, &state.pose.position);
                    let velocity = if dt > 0.0 && dt.is_finite() {
                        let p0 = track.state.pose.position;
                        let p1 = state.pose.position;
                        capped([
                            (p1[0] - p0[0]) / dt,
                            (p1[1] - p0[1]) / dt,
                            (p1[2] - p0[2]) / dt,
                        ])
                    } else {
                        [0.0; 3]
                    };
                    let (recent, margin) = match &self.margins {
                        Some(rule) => rule.update(
                            track.recent_speed_m_s,
                            track.margin_m,
                            distance(&velocity, &[0.0; 3]),
                            dt,
                        ),
                        None => (0.0, 0.0),
                    };
                    (velocity, deviation, recent, margin)
                }
                None => {
                    if !self.tracks.contains_key(&state.id) {
                        change.appeared.push(state.id.clone());
                    }
                    ([0.0; 3], 0.0, 0.0, 0.0)
                }
            };
            let (raw_turn, turn) = match track {
                Some(track) => {
                    // The chords' midpoints are half of each interval apart.
                    let raw = turn_between(track.velocity, velocity, 0.5 * (dt + track.interval_s));
                    (raw, steady_turn(track.raw_turn, raw))
                }
                None => (None, Vector3::zeros()),
            };
            if deviation.is_finite() && deviation > change.max_deviation_m {
                change.max_deviation_m = deviation;
            }
            self.tracks.insert(
                state.id.clone(),
                Track {
                    state: state.clone(),
                    obstacle: Obstacle::from_state(state),
                    seen_s: t,
                    velocity,
                    interval_s: dt,
                    raw_turn,
                    turn,
                    recent_speed_m_s: recent,
                    margin_m: margin,
                },
            );
        }
        previous.retain(|id, _| !self.tracks.contains_key(id));
        change.gone = previous.into_keys().collect();
        change.appeared.sort();
        change
    }

    /// The obstacles at their last sensed poses, by id.
    pub fn obstacles(&self) -> Vec<Obstacle> {
        self.tracks.values().map(|t| t.obstacle.clone()).collect()
    }

    /// How many obstacles are sensed.
    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// Predicted poses at times `t0 + k dt`, `k = 0..=steps`, one `Vec` per `k` in
    /// [`SensedObstacles::obstacles`] order (constant velocity from the last sighting,
    /// orientation held), as [`crate::problem::Problem::obstacle_path`] takes them.
    pub fn path(&self, t0: f64, dt: f64, steps: usize) -> Vec<Vec<zenarm_geometry::Pose>> {
        self.path_bounded(t0, dt, steps, f64::INFINITY, f64::INFINITY)
    }

    /// As [`SensedObstacles::path`], but an obstacle sensed faster than `slow_m_s` is
    /// predicted only until it has travelled `travel_m` from its last sighting, and held
    /// there after: a drop or a dash extrapolated over a whole horizon sweeps the
    /// obstacle through the arm's workspace (and leaves the planner no feasible plan),
    /// while where it stops is for the next sightings to show.
    pub fn path_bounded(
        &self,
        t0: f64,
        dt: f64,
        steps: usize,
        slow_m_s: f64,
        travel_m: f64,
    ) -> Vec<Vec<zenarm_geometry::Pose>> {
        let until = self.stop_times(slow_m_s, travel_m);
        (0..=steps)
            .map(|k| {
                let t = t0 + k as f64 * dt;
                self.tracks
                    .values()
                    .zip(&until)
                    .map(|(track, until)| {
                        pose_from_wire(&Pose {
                            position: track.position_at(t.min(*until), self.turns),
                            orientation_xyzw: track.state.pose.orientation_xyzw,
                        })
                    })
                    .collect()
            })
            .collect()
    }

    /// Sim time each obstacle's bounded prediction stops at ([`SensedObstacles::path_bounded`]:
    /// its last sighting plus `travel_m` at its speed when faster than `slow_m_s`, else
    /// never), in [`SensedObstacles::obstacles`] order.
    pub fn stop_times(&self, slow_m_s: f64, travel_m: f64) -> Vec<f64> {
        self.tracks
            .values()
            .map(|track| {
                let [x, y, z] = track.velocity;
                let speed = (x * x + y * y + z * z).sqrt();
                if speed > slow_m_s {
                    track.seen_s + travel_m / speed
                } else {
                    f64::INFINITY
                }
            })
            .collect()
    }

    /// Each obstacle's predicted position at its own time `times[i]` (constant velocity
    /// from its last sighting), in [`SensedObstacles::obstacles`] order (as many as both
    /// have).
    pub fn positions_at(&self, times: &[f64]) -> Vec<[f64; 3]> {
        self.tracks
            .values()
            .zip(times)
            .map(|(track, t)| track.position_at(*t, self.turns))
            .collect()
    }

    /// The estimated velocity of obstacle `id`, m/s (`None`: not sensed).
    pub fn velocity(&self, id: &str) -> Option<[f64; 3]> {
        self.tracks.get(id).map(|t| t.velocity)
    }

    /// Forgets everything (the next snapshot's obstacles all appear, at rest).
    pub fn reset(&mut self) {
        self.tracks.clear();
    }
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// `v` with its speed capped at [`MAX_SPEED_M_S`] (direction kept; a non-finite
/// estimate is zero).
fn capped(v: [f64; 3]) -> [f64; 3] {
    let speed = distance(&v, &[0.0; 3]);
    if !speed.is_finite() {
        return [0.0; 3];
    }
    if speed <= MAX_SPEED_M_S {
        return v;
    }
    let s = MAX_SPEED_M_S / speed;
    [v[0] * s, v[1] * s, v[2] * s]
}

#[cfg(test)]
mod tests {
    use super::*;
    use zenarm_messages::{Primitive, Shape};

    fn ball(id: &str, p: [f64; 3]) -> ObstacleState {
        ObstacleState {
            id: id.into(),
            pose: Pose::at(p),
            shape: Shape::Primitive(Primitive::Sphere { radius_m: 0.05 }),
        }
    }

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        distance(&a, &b) <= tol
    }

    fn translation(p: &zenarm_geometry::Pose) -> [f64; 3] {
        let t = p.translation;
        [t.x, t.y, t.z]
    }

    /// A fast obstacle (1.2 m/s down: a drop) is predicted only `travel_m` on from its
    /// last sighting and held there; a slow one (0.1 m/s) at its velocity all the way;
    /// unbounded, the drop goes on through the whole horizon (`path`).
    #[test]
    fn a_fast_obstacle_is_predicted_only_its_travel_on() {
        let mut s = SensedObstacles::new();
        s.observe(
            1.0,
            &[ball("drop", [0.1, 0.0, 1.0]), ball("slow", [0.4, 0.0, 0.5])],
        );
        s.observe(
            1.05,
            &[
                ball("drop", [0.1, 0.0, 0.94]),
                ball("slow", [0.4, 0.005, 0.5]),
            ],
        );
        // Knots every 0.05 s over 1 s from the sighting; ids in order: drop, slow.
        let bounded = s.path_bounded(1.05, 0.05, 20, 0.3, 0.25);
        let full = s.path(1.05, 0.05, 20);
        assert_eq!(
            full,
            s.path_bounded(1.05, 0.05, 20, f64::INFINITY, f64::INFINITY)
        );
        for (k, (b, f)) in bounded.iter().zip(&full).enumerate() {
            let t = 0.05 * k as f64;
            // The drop: down at 1.2 m/s until it has fallen 0.25 m (t = 0.208 s), held.
            let fallen = (1.2 * t).min(0.25);
            assert!(
                close(translation(&b[0]), [0.1, 0.0, 0.94 - fallen], 1e-12),
                "{k}"
            );
            assert!(
                close(translation(&f[0]), [0.1, 0.0, 0.94 - 1.2 * t], 1e-12),
                "{k}"
            );
            // The slow one: the same either way.
            assert!(
                close(translation(&b[1]), [0.4, 0.005 + 0.1 * t, 0.5], 1e-12),
                "{k}"
            );
            assert_eq!(b[1], f[1]);
        }
    }

    /// The margins of a [`MarginRule`]: a sphere moving at 1 m/s grows its margin at the
    /// rule's rate up to the cap ((1 - 0.09) / 8 = 0.114 m is over 0.1), keeps it parked
    /// while the remembered speed decays (10 s), and loses it once that is under the slow
    /// speed; one at 0.1 m/s never has one, nor does any without a rule.
    #[test]
    fn a_fast_obstacle_keeps_a_margin_that_grows_and_fades() {
        let rule = MarginRule {
            slow_m_s: 0.3,
            braking_m_s2: 4.0,
            cap_m: 0.1,
            memory_s: 10.0,
            growth_m_s: 0.25,
        };
        let mut s = SensedObstacles::with_margins(rule);
        let mut plain = SensedObstacles::new();
        let world = |t: f64, y: f64| {
            [
                ball("fast", [0.4, y, 0.5]),
                ball("slow", [0.4, 0.1 * t, 0.2]),
            ]
        };
        // Moving on until 2 s, at 1 m/s along y, seen every 0.05 s.
        for k in 0..=40 {
            let t = 0.05 * f64::from(k);
            s.observe(t, &world(t, t));
            plain.observe(t, &world(t, t));
            let m = s.margins();
            assert_eq!(m[1], 0.0, "{t}: the slow one");
            let expected = (0.0125 * f64::from(k)).min(0.1);
            assert!(
                (m[0] - expected).abs() < 1e-9,
                "{t}: {} vs {expected}",
                m[0]
            );
            assert_eq!(plain.margins(), vec![0.0, 0.0]);
        }
        // Parked from 2 s: the remembered speed decays from 1 m/s.
        let margin_at = |s: &mut SensedObstacles, t: f64| {
            s.observe(t, &world(t, 2.0));
            s.margins()[0]
        };
        let after = |t: f64| {
            let v = (-(t - 2.0) / 10.0_f64).exp();
            ((v * v - 0.09) / 8.0).clamp(0.0, 0.1)
        };
        assert!(after(3.0) < 0.1 && after(10.0) > 0.0);
        for t in [2.05, 3.0, 5.0, 10.0] {
            let m = margin_at(&mut s, t);
            assert!((m - after(t)).abs() < 1e-9, "{t}: {m} vs {}", after(t));
        }
        assert_eq!(margin_at(&mut s, 20.0), 0.0, "forgotten after 18 s parked");
    }

    /// `slower_than`: true with nothing sensed and for obstacles never seen faster; false
    /// once one has moved fast, while its remembered speed is above the slow speed (10 s
    /// memory: 1 m/s falls under 0.3 m/s 12 s after), without a rule only while it moves.
    #[test]
    fn a_world_is_slow_until_an_obstacle_moves_fast_and_for_a_while_after() {
        let rule = MarginRule {
            slow_m_s: 0.3,
            braking_m_s2: 0.0,
            cap_m: 0.0,
            memory_s: 10.0,
            growth_m_s: 0.0,
        };
        let mut s = SensedObstacles::with_margins(rule);
        let mut plain = SensedObstacles::new();
        assert!(s.slower_than(0.3) && plain.slower_than(0.3));
        for (t, y) in [(0.0, 0.0), (0.05, 0.0025), (0.1, 0.005)] {
            s.observe(t, &[ball("ball", [0.4, y, 0.5])]);
            plain.observe(t, &[ball("ball", [0.4, y, 0.5])]);
        }
        assert!(s.slower_than(0.3) && plain.slower_than(0.3), "0.05 m/s");
        for (t, y) in [(0.15, 0.055), (0.2, 0.105)] {
            s.observe(t, &[ball("ball", [0.4, y, 0.5])]);
            plain.observe(t, &[ball("ball", [0.4, y, 0.5])]);
        }
        assert!(!s.slower_than(0.3) && !plain.slower_than(0.3), "1 m/s");
        for t in [0.25, 5.0, 12.0] {
            s.observe(t, &[ball("ball", [0.4, 0.105, 0.5])]);
            plain.observe(t, &[ball("ball", [0.4, 0.105, 0.5])]);
            assert!(plain.slower_than(0.3), "{t}: parked");
            assert!(!s.slower_than(0.3), "{t}: remembered");
        }
        s.observe(12.5, &[ball("ball", [0.4, 0.105, 0.5])]);
        assert!(s.slower_than(0.3), "forgotten: exp(-12.3 / 10) < 0.3");
        assert!(!s.slower_than(0.2), "not under 0.2 m/s yet");
    }

    /// Seen once: at rest, appeared, no deviation; seen again 0.05 s later 5 mm further
    /// along y: 0.1 m/s along y, and the deviation is the 5 mm the rest estimate missed.
    #[test]
    fn velocity_is_the_finite_difference_of_two_sightings() {
        let mut s = SensedObstacles::new();
        let c = s.observe(1.0, &[ball("ball", [0.45, -0.4, 0.5])]);
        assert_eq!(c.appeared, vec!["ball".to_owned()]);
        assert!(c.gone.is_empty());
        assert_eq!(c.max_deviation_m, 0.0);
        assert_eq!(s.velocity("ball"), Some([0.0; 3]));
        let c = s.observe(1.05, &[ball("ball", [0.45, -0.395, 0.5])]);
        assert!(!c.membership_changed());
        assert!((c.max_deviation_m - 0.005).abs() < 1e-12, "{c:?}");
        let v = s.velocity("ball").expect("sensed");
        assert!(close(v, [0.0, 0.1, 0.0], 1e-9), "{v:?}");
        // The next sighting on the line: predicted exactly.
        let c = s.observe(1.10, &[ball("ball", [0.45, -0.39, 0.5])]);
        assert!(c.max_deviation_m < 1e-12, "{c:?}");
    }

    /// The path: one Vec per time t0 + k dt, obstacles by id; constant velocity from the
    /// last sighting (before it too), orientation held.
    #[test]
    fn the_path_extrapolates_at_constant_velocity_in_id_order() {
        let mut s = SensedObstacles::new();
        let mut turned = ball("b-box", [1.0, 0.0, 0.0]);
        turned.pose.orientation_xyzw = [0.0, 0.0, 1.0, 0.0];
        s.observe(0.0, &[ball("z-ball", [0.0, 0.0, 0.0]), turned.clone()]);
        turned.pose.position = [1.0, 0.0, 0.1];
        s.observe(0.5, &[turned, ball("z-ball", [0.1, 0.0, 0.0])]);
        let ids: Vec<String> = s.obstacles().into_iter().map(|o| o.id).collect();
        assert_eq!(ids, vec!["b-box".to_owned(), "z-ball".to_owned()]);
        let path = s.path(0.25, 0.25, 4);
        assert_eq!(path.len(), 5);
        // k = 0 is t = 0.25, before the last sighting at 0.5: extrapolated back.
        let expect_ball = [0.05, 0.1, 0.15, 0.2, 0.25];
        let expect_box = [0.05, 0.1, 0.15, 0.2, 0.25];
        for (k, poses) in path.iter().enumerate() {
            assert_eq!(poses.len(), 2);
            assert!(close(
                translation(&poses[0]),
                [1.0, 0.0, expect_box[k]],
                1e-12
            ));
            assert!(close(
                translation(&poses[1]),
                [expect_ball[k], 0.0, 0.0],
                1e-12
            ));
            // Held orientation: the box is turned half a turn about z.
            let x = poses[0].rotation * zenarm_geometry::parry::math::Vector::new(1.0, 0.0, 0.0);
            assert!((x.x + 1.0).abs() < 1e-12, "{x:?}");
        }
        // The obstacles themselves are at their last sensed poses.
        let o = s.obstacles();
        assert!(close(
            translation(&o[1].geometry.pose),
            [0.1, 0.0, 0.0],
            1e-12
        ));
    }

    /// A sighting implying 100 m/s is believed in direction, capped in speed.
    #[test]
    fn speed_is_capped() {
        let mut s = SensedObstacles::new();
        s.observe(0.0, &[ball("ball", [0.0, 0.0, 0.0])]);
        s.observe(0.01, &[ball("ball", [0.0, 0.0, -1.0])]);
        let v = s.velocity("ball").expect("sensed");
        assert!(close(v, [0.0, 0.0, -MAX_SPEED_M_S], 1e-9), "{v:?}");
        let path = s.path(0.01, 0.1, 10);
        assert!(close(
            translation(&path[10][0]),
            [0.0, 0.0, -1.0 - MAX_SPEED_M_S],
            1e-9
        ));
    }

    /// The same time again, or time backwards (a sim reset): zero velocity, and the
    /// deviation is measured from the prediction at that time.
    #[test]
    fn no_velocity_without_time_between_sightings() {
        let mut s = SensedObstacles::new();
        s.observe(2.0, &[ball("ball", [0.0, 0.0, 0.0])]);
        s.observe(2.1, &[ball("ball", [0.01, 0.0, 0.0])]);
        let c = s.observe(2.1, &[ball("ball", [0.01, 0.0, 0.0])]);
        assert_eq!(c.max_deviation_m, 0.0);
        assert_eq!(s.velocity("ball"), Some([0.0; 3]));
        s.observe(2.2, &[ball("ball", [0.02, 0.0, 0.0])]);
        // Back to t = 0: predicted at x = -0.2 (0.1 m/s for 2.2 s back from 0.02).
        let c = s.observe(0.0, &[ball("ball", [0.0, 0.0, 0.0])]);
        assert!((c.max_deviation_m - 0.2).abs() < 1e-9, "{c:?}");
        assert_eq!(s.velocity("ball"), Some([0.0; 3]));
    }

    /// Appeared and gone are reported sorted, a gone obstacle leaves the estimate, one
    /// that comes back starts at rest; `reset` forgets all of them.
    #[test]
    fn appearing_and_going_are_reported() {
        let mut s = SensedObstacles::new();
        s.observe(0.0, &[ball("c", [0.0; 3]), ball("a", [1.0, 0.0, 0.0])]);
        let c = s.observe(
            0.1,
            &[ball("c", [0.01, 0.0, 0.0]), ball("b", [2.0, 0.0, 0.0])],
        );
        assert_eq!(c.appeared, vec!["b".to_owned()]);
        assert_eq!(c.gone, vec!["a".to_owned()]);
        assert!(c.membership_changed());
        assert_eq!(s.len(), 2);
        assert_eq!(s.velocity("a"), None);
        let c = s.observe(0.2, &[ball("a", [1.0, 0.0, 0.0])]);
        assert_eq!(c.appeared, vec!["a".to_owned()]);
        assert_eq!(c.gone, vec!["b".to_owned(), "c".to_owned()]);
        assert_eq!(c.max_deviation_m, 0.0);
        assert_eq!(s.velocity("a"), Some([0.0; 3]));
        s.reset();
        assert!(s.is_empty());
        assert!(s.obstacles().is_empty());
        assert_eq!(
            s.path(0.0, 0.1, 2),
            vec![Vec::new(), Vec::new(), Vec::new()]
        );
        let c = s.observe(0.3, &[]);
        assert_eq!(c, Change::default());
    }

    /// An id listed twice counts once (its last entry), reported as appeared once.
    #[test]
    fn a_repeated_id_counts_once() {
        let mut s = SensedObstacles::new();
        let c = s.observe(0.0, &[ball("a", [0.0; 3]), ball("a", [1.0, 0.0, 0.0])]);
        assert_eq!(c.appeared, vec!["a".to_owned()]);
        assert_eq!(s.len(), 1);
        assert!(close(
            translation(&s.obstacles()[0].geometry.pose),
            [1.0, 0.0, 0.0],
            1e-12
        ));
    }

    /// Sightings every 0.05 s of a sphere on a horizontal circle (radius `r` about `c`,
    /// `w` rad/s), from `t0` to `t1`.
    fn circling(s: &mut SensedObstacles, c: [f64; 3], r: f64, w: f64, t0: f64, t1: f64) {
        let at = |t: f64| [c[0] + r * (w * t).cos(), c[1] + r * (w * t).sin(), c[2]];
        let mut t = t0;
        while t <= t1 + 1e-9 {
            s.observe(t, &[ball("a", at(t))]);
            t += 0.05;
        }
    }

    /// A sphere going round a 0.25 m circle at 0.6 rad/s (0.15 m/s): with turns, the
    /// prediction up to 3 s on is where it will be, within 5 mm; along the tangent it
    /// is 0.37 m off 3 s on. The same horizontal circle, and a vertical one by points.
    #[test]
    fn a_steadily_turning_obstacle_is_predicted_along_its_arc() {
        let (c, r, w) = ([0.35, 0.0, 0.55], 0.25, 0.6);
        let truth = |t: f64| [c[0] + r * (w * t).cos(), c[1] + r * (w * t).sin(), c[2]];
        let mut turning = SensedObstacles::new().with_turns();
        let mut straight = SensedObstacles::new();
        circling(&mut turning, c, r, w, 0.0, 1.0);
        circling(&mut straight, c, r, w, 0.0, 1.0);
        for dt in [0.5, 1.0, 2.0, 3.0] {
            let t = 1.0 + dt;
            let p = turning.positions_at(&[t])[0];
            assert!(
                close(p, truth(t), 5e-3),
                "{dt} s on: {p:?} vs {:?}",
                truth(t)
            );
        }
        let q = straight.positions_at(&[4.0])[0];
        assert!(distance(&q, &truth(4.0)) > 0.35, "{q:?}");
        // The path the planner reads follows the arc too.
        let path = turning.path(1.0, 0.5, 4);
        for (k, poses) in path.iter().enumerate() {
            let t = 1.0 + 0.5 * k as f64;
            assert!(close(translation(&poses[0]), truth(t), 5e-3), "knot {k}");
        }
        // About a horizontal axis (the x-z plane), the other way round.
        let mut vertical = SensedObstacles::new().with_turns();
        let at = |t: f64| {
            [
                0.5 + 0.18 * (-0.7 * t).cos(),
                0.1,
                0.5 + 0.18 * (-0.7 * t).sin(),
            ]
        };
        for k in 0..=20 {
            let t = 0.05 * k as f64;
            vertical.observe(t, &[ball("a", at(t))]);
        }
        let p = vertical.positions_at(&[3.0])[0];
        assert!(close(p, at(3.0), 5e-3), "{p:?} vs {:?}", at(3.0));
    }

    /// A straight line is predicted along it with turns or without; a corner (one
    /// heading change, then straight again) makes no turn: two estimates must agree; a
    /// turn faster than [`MAX_TURN_RATE_RAD_S`] makes none either.
    #[test]
    fn lines_corners_and_fast_spins_are_predicted_straight() {
        let mut line = SensedObstacles::new().with_turns();
        for k in 0..10 {
            let t = 0.05 * k as f64;
            line.observe(t, &[ball("a", [0.1 * t, 0.2 * t, 0.5])]);
        }
        assert!(close(
            line.positions_at(&[2.45])[0],
            [0.245, 0.49, 0.5],
            1e-12
        ));

        // Along +x, a right-angle corner at 0.5 s, then along +y.
        let corner = |t: f64| {
            if t <= 0.5 {
                [0.1 * t, 0.0, 0.5]
            } else {
                [0.05, 0.1 * (t - 0.5), 0.5]
            }
        };
        let mut s = SensedObstacles::new().with_turns();
        for k in 0..=12 {
            let t = 0.05 * k as f64;
            s.observe(t, &[ball("a", corner(t))]);
            // Right after the corner's one estimate, and on: straight along +y.
            let p = s.positions_at(&[t + 1.0])[0];
            if t >= 0.55 {
                let v = s.velocity("a").unwrap();
                let line = [corner(t)[0] + v[0], corner(t)[1] + v[1], 0.5];
                assert!(close(p, line, 1e-12), "{t}: {p:?} vs {line:?}");
            }
        }

        // 3 rad/s round a 5 cm circle: faster than the turns followed.
        let mut spin = SensedObstacles::new().with_turns();
        let mut plain = SensedObstacles::new();
        circling(&mut spin, [0.0, 0.0, 0.5], 0.05, 3.0, 0.0, 0.5);
        circling(&mut plain, [0.0, 0.0, 0.5], 0.05, 3.0, 0.0, 0.5);
        assert_eq!(spin.positions_at(&[1.5]), plain.positions_at(&[1.5]));
    }
}
