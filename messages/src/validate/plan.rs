//! Checks of the optimizer's plan queryable: [`PlanRequest`] and [`Trajectory`] with its
//! solver statistics.

use super::control::obstacle_states;
use super::error::ValidationError;
use super::geometry::pose;
use super::rules::{
    Path, finite, finite_all, id, joints, max_len, non_empty, non_negative, positive,
    positive_count, same_len, text,
};
use crate::types::{
    IterationRecord, ObstacleTrack, PlanObstacles, PlanRequest, PlanTask, PlanWeights,
    PlannedTrajectory, SolverStats, TimedWaypoint, Trajectory,
};
use crate::{MAX_HISTORY, MAX_OBSTACLES, MAX_WAYPOINTS};

fn timed_waypoints(path: Path<'_>, waypoints: &[TimedWaypoint]) -> Result<(), ValidationError> {
    non_empty(path, waypoints.len())?;
    max_len(path, waypoints.len(), MAX_WAYPOINTS)?;
    let mut previous: Option<f64> = None;
    for (i, w) in waypoints.iter().enumerate() {
        let item = path.index(i);
        let time = item.field("time_s");
        non_negative(time, w.time_s)?;
        if let Some(previous) = previous
            && w.time_s <= previous
        {
            return Err(ValidationError::NotIncreasing {
                field: time.render(),
                previous: previous.to_string(),
                value: w.time_s.to_string(),
            });
        }
        previous = Some(w.time_s);
        finite_all(item.field("position"), &w.position)?;
    }
    Ok(())
}

fn plan_task(path: Path<'_>, task: &PlanTask) -> Result<(), ValidationError> {
    match task {
        PlanTask::Waypoints(waypoints) => timed_waypoints(path.field("waypoints"), waypoints),
        PlanTask::Circle {
            centre,
            radius_m,
            angular_speed_rad_s,
            normal,
            phase_rad,
        } => {
            finite_all(path.field("centre"), centre)?;
            positive(path.field("radius_m"), *radius_m)?;
            finite(path.field("angular_speed_rad_s"), *angular_speed_rad_s)?;
            let normal_path = path.field("normal");
            finite_all(normal_path, normal)?;
            if normal.iter().all(|&c| c == 0.0) {
                return Err(ValidationError::ZeroVector {
                    field: normal_path.render(),
                });
            }
            finite(path.field("phase_rad"), *phase_rad)
        }
    }
}

fn plan_weights(path: Path<'_>, w: &PlanWeights) -> Result<(), ValidationError> {
    non_negative(path.field("tracking"), w.tracking)?;
    non_negative(path.field("velocity"), w.velocity)?;
    non_negative(path.field("acceleration"), w.acceleration)?;
    non_negative(path.field("jerk"), w.jerk)
}

impl PlanRequest {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        joints(Path::root("start"), &self.start)?;
        plan_task(Path::root("task"), &self.task)?;
        let steps = Path::root("steps");
        positive_count(steps, self.steps)?;
        // Lossless on every platform zenarm runs on (usize >= 32 bits).
        let max_steps = MAX_WAYPOINTS - 1;
        if self.steps as usize > max_steps {
            return Err(ValidationError::OutOfRange {
                field: steps.render(),
                value: f64::from(self.steps),
                min: 1.0,
                max: max_steps as f64,
            });
        }
        positive(Path::root("dt_s"), self.dt_s)?;
        plan_weights(Path::root("weights"), &self.weights)?;
        non_negative(Path::root("safety_distance_m"), self.safety_distance_m)?;
        if let PlanObstacles::Given(obstacles) = &self.obstacles {
            obstacle_states(Path::root("obstacles"), obstacles)?;
        }
        positive_count(Path::root("max_iterations"), self.max_iterations)?;
        obstacle_tracks(Path::root("obstacle_tracks"), self)?;
        let scale = Path::root("limit_scale");
        positive(scale, self.limit_scale)?;
        if self.limit_scale > 1.0 {
            return Err(ValidationError::OutOfRange {
                field: scale.render(),
                value: self.limit_scale,
                min: 0.0,
                max: 1.0,
            });
        }
        non_negative(Path::root("joint_margin_rad"), self.joint_margin_rad)?;
        non_negative(Path::root("max_solve_s"), self.max_solve_s)
    }
}

/// Tracks sorted by obstacle id without duplicates, each of an obstacle the request gives
/// (not checkable for obstacles "from the sim"), with samples at finite, non-negative,
/// strictly increasing times and valid poses.
fn obstacle_tracks(path: Path<'_>, request: &PlanRequest) -> Result<(), ValidationError> {
    let tracks = &request.obstacle_tracks;
    max_len(path, tracks.len(), MAX_OBSTACLES)?;
    let mut previous: Option<&str> = None;
    for (i, track) in tracks.iter().enumerate() {
        let item = path.index(i);
        let id_path = item.field("obstacle_id");
        id(id_path, &track.obstacle_id)?;
        if let Some(previous) = previous
            && previous >= track.obstacle_id.as_str()
        {
            return Err(ValidationError::NotIncreasing {
                field: id_path.render(),
                previous: previous.to_owned(),
                value: track.obstacle_id.clone(),
            });
        }
        previous = Some(&track.obstacle_id);
        if let PlanObstacles::Given(obstacles) = &request.obstacles
            && !obstacles.iter().any(|o| o.id == track.obstacle_id)
        {
            return Err(ValidationError::UnknownObstacle {
                field: id_path.render(),
                id: track.obstacle_id.clone(),
            });
        }
        track_samples(item.field("samples"), track)?;
    }
    Ok(())
}

fn track_samples(path: Path<'_>, track: &ObstacleTrack) -> Result<(), ValidationError> {
    non_empty(path, track.samples.len())?;
    max_len(path, track.samples.len(), MAX_WAYPOINTS)?;
    let mut previous: Option<f64> = None;
    for (i, sample) in track.samples.iter().enumerate() {
        let item = path.index(i);
        let time = item.field("time_s");
        non_negative(time, sample.time_s)?;
        if let Some(previous) = previous
            && sample.time_s <= previous
        {
            return Err(ValidationError::NotIncreasing {
                field: time.render(),
                previous: previous.to_string(),
                value: sample.time_s.to_string(),
            });
        }
        previous = Some(sample.time_s);
        pose(item.field("pose"), &sample.pose)?;
    }
    Ok(())
}

impl PlannedTrajectory {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        finite(Path::root("start_time_s"), self.start_time_s)?;
        positive(Path::root("dt_s"), self.dt_s)?;
        let positions = Path::root("positions");
        let knots = self.positions.len();
        if knots < 2 {
            return Err(ValidationError::OutOfRange {
                field: positions.render(),
                value: knots as f64,
                min: 2.0,
                max: MAX_WAYPOINTS as f64,
            });
        }
        max_len(positions, knots, MAX_WAYPOINTS)?;
        let velocities = Path::root("velocities");
        same_len(velocities, knots, self.velocities.len())?;
        let joints_per_knot = self.positions[0].len();
        for (i, (q, qd)) in self.positions.iter().zip(&self.velocities).enumerate() {
            let item = positions.index(i);
            same_len(item, joints_per_knot, q.len())?;
            joints(item, q)?;
            let item = velocities.index(i);
            same_len(item, joints_per_knot, qd.len())?;
            joints(item, qd)?;
        }
        finite(Path::root("min_clearance_m"), self.min_clearance_m)
    }
}

fn iteration_record(path: Path<'_>, r: &IterationRecord) -> Result<(), ValidationError> {
    finite(path.field("cost"), r.cost)?;
    finite(path.field("tracking_cost"), r.tracking_cost)?;
    finite(path.field("smoothness_cost"), r.smoothness_cost)?;
    finite(path.field("clearance_cost"), r.clearance_cost)?;
    finite(path.field("max_violation"), r.max_violation)?;
    finite(path.field("step_norm"), r.step_norm)?;
    finite(path.field("trust_radius"), r.trust_radius)
}

fn solver_stats(path: Path<'_>, s: &SolverStats) -> Result<(), ValidationError> {
    non_negative(path.field("solve_time_s"), s.solve_time_s)?;
    finite(path.field("final_cost"), s.final_cost)?;
    finite(path.field("min_clearance_m"), s.min_clearance_m)?;
    let history = path.field("history");
    max_len(history, s.history.len(), MAX_HISTORY)?;
    for (i, r) in s.history.iter().enumerate() {
        iteration_record(history.index(i), r)?;
    }
    text(path.field("detail"), &s.detail)
}

impl Trajectory {
    pub(crate) fn check(&self) -> Result<(), ValidationError> {
        positive(Path::root("dt_s"), self.dt_s)?;
        let waypoints = Path::root("waypoints");
        // Empty is allowed: a failed solve has no plan, only stats.
        max_len(waypoints, self.waypoints.len(), MAX_WAYPOINTS)?;
        if let Some(first) = self.waypoints.first() {
            for (i, q) in self.waypoints.iter().enumerate() {
                let item = waypoints.index(i);
                same_len(item, first.len(), q.len())?;
                joints(item, q)?;
            }
        }
        solver_stats(Path::root("stats"), &self.stats)
    }
}
