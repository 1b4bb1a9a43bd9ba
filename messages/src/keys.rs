//! Key expressions: one function per key of the system, all under `zenarm/<robot>`.
//!
//! Publishers use the exact keys; subscribers may use the `*_all` wildcards and recover
//! the variable segment with [`cmd_source`], [`obstacle_id`], [`alive_node`] or
//! [`last_segment`]. Every segment a caller supplies (robot name, command source,
//! obstacle id, node name) must be a valid id ([`crate::validate_id`]: 1 to 64 bytes of
//! `[A-Za-z0-9_.-]`), so a name can never smuggle a `/` or a wildcard into a key; the
//! functions return [`KeyError`] otherwise and never panic.
//!
//! | key | payload | publisher | subscribers |
//! |---|---|---|---|
//! | `zenarm/<robot>/sim/state` | [`JointState`](crate::JointState) | sim | controllers, clients |
//! | `zenarm/<robot>/sim/distances` | [`Distances`](crate::Distances) | sim | controllers, clients |
//! | `zenarm/<robot>/sim/events` | [`SimEvent`](crate::SimEvent) | sim | clients, tests |
//! | `zenarm/<robot>/cmd/<source>` | [`JointTarget`](crate::JointTarget) | reactive, optimizer | sim |
//! | `zenarm/<robot>/obstacles/<id>` | [`ObstacleUpdate`](crate::ObstacleUpdate) | obstacle clients | sim |
//! | `zenarm/<robot>/sim/control` | queryable [`ControlRequest`](crate::ControlRequest) -> [`ControlReply`](crate::ControlReply) | sim | CLI, scenarios |
//! | `zenarm/<robot>/sim/snapshot` | queryable (any query) -> [`ControlReply::Snapshot`](crate::ControlReply::Snapshot) | sim | optimizer, recorder, viewers |
//! | `zenarm/<robot>/optimizer/plan` | queryable [`PlanRequest`](crate::PlanRequest) -> [`Trajectory`](crate::Trajectory) | optimizer | CLI, scenarios |
//! | `zenarm/<robot>/optimizer/trajectory` | [`PlannedTrajectory`](crate::PlannedTrajectory) | optimizer (hybrid mode) | reactive (hybrid), clients |
//! | `zenarm/<robot>/alive/<node>` | liveliness token | every node | launcher, sim (lockstep) |
//! | `zenarm/<robot>/reactive/goal` | [`FlangeGoal`](crate::FlangeGoal) | clients | reactive |
//! | `zenarm/<robot>/status/<node>` | [`NodeStatus`](crate::NodeStatus) | sim, reactive, optimizer (every tick) | scenario runner, `zenarm watch`, tests |

use crate::validate::{IdError, validate_id};

/// First segment of every key.
pub const ROOT: &str = "zenarm";

/// A caller-supplied key segment is not a valid id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{segment} {value:?} cannot be a key segment: it {reason}")]
pub struct KeyError {
    /// Which segment: `"robot"`, `"source"`, `"obstacle id"` or `"node"`.
    pub segment: &'static str,
    /// The value given (at most 128 characters of it).
    pub value: String,
    /// What is wrong with it.
    pub reason: IdError,
}

fn checked<'a>(segment: &'static str, value: &'a str) -> Result<&'a str, KeyError> {
    validate_id(value)
        .map(|()| value)
        .map_err(|reason| KeyError {
            segment,
            value: value.chars().take(128).collect(),
            reason,
        })
}

/// `zenarm/<robot>/<rest>`.
fn robot_key(robot: &str, rest: &str) -> Result<String, KeyError> {
    Ok(format!("{ROOT}/{}/{rest}", checked("robot", robot)?))
}

/// `zenarm/<robot>/sim/state`. Payload [`JointState`](crate::JointState); published by
/// the sim every tick; subscribed to by the controllers (reactive, optimizer playback),
/// scenario drivers and clients.
pub fn state(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "sim/state")
}

/// `zenarm/<robot>/sim/distances`. Payload [`Distances`](crate::Distances); published by
/// the sim every tick, right after the state of the same tick; subscribed to by the
/// controllers and clients.
pub fn distances(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "sim/distances")
}

/// `zenarm/<robot>/sim/events`. Payload [`SimEvent`](crate::SimEvent); published by the
/// sim (rejected and clamped commands, watchdog, contacts, source switches, overruns,
/// lockstep misses, resets); subscribed to by clients, the CLI and tests.
pub fn events(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "sim/events")
}

/// `zenarm/<robot>/cmd/<source>`. Payload [`JointTarget`](crate::JointTarget); published
/// by a controller under its own source name (e.g. `reactive`, `optimizer`); subscribed
/// to by the sim through [`cmd_all`], which follows the active source only.
pub fn cmd(robot: &str, source: &str) -> Result<String, KeyError> {
    robot_key(robot, &format!("cmd/{}", checked("source", source)?))
}

/// `zenarm/<robot>/cmd/*`: wildcard over every [`cmd`] key, for the sim's subscriber;
/// recover the source with [`cmd_source`].
pub fn cmd_all(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "cmd/*")
}

/// `zenarm/<robot>/obstacles/<id>`. Payload [`ObstacleUpdate`](crate::ObstacleUpdate);
/// published by obstacle clients (CLI, Python, scenario drivers); subscribed to by the
/// sim through [`obstacles_all`]. The key's last segment is the obstacle's id.
pub fn obstacle(robot: &str, id: &str) -> Result<String, KeyError> {
    robot_key(robot, &format!("obstacles/{}", checked("obstacle id", id)?))
}

/// `zenarm/<robot>/obstacles/*`: wildcard over every [`obstacle`] key, for the sim's
/// subscriber; recover the id with [`obstacle_id`].
pub fn obstacles_all(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "obstacles/*")
}

/// `zenarm/<robot>/sim/control`. Queryable declared by the sim: query payload
/// [`ControlRequest`](crate::ControlRequest), reply [`ControlReply`](crate::ControlReply);
/// queried by the CLI, scenario drivers and tests (operators: it resets, pauses, steps
/// and switches sources).
pub fn control(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "sim/control")
}

/// `zenarm/<robot>/sim/snapshot`. Read-only queryable declared by the sim: any query
/// (the payload is ignored) is answered with
/// [`ControlReply::Snapshot`](crate::ControlReply::Snapshot), the world now; queried by
/// the optimizer's planners, recorders and viewers, which thus need no access to
/// [`control`].
pub fn snapshot(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "sim/snapshot")
}

/// `zenarm/<robot>/optimizer/plan`. Queryable declared by the optimizer: query payload
/// [`PlanRequest`](crate::PlanRequest), reply [`Trajectory`](crate::Trajectory); queried
/// by the CLI, scenario drivers and tests.
pub fn plan(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "optimizer/plan")
}

/// `zenarm/<robot>/optimizer/trajectory`. Payload
/// [`PlannedTrajectory`](crate::PlannedTrajectory); published by the optimizer in hybrid
/// mode whenever it has a new plan; subscribed to by the reactive node in hybrid mode,
/// recorders and clients.
pub fn trajectory(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "optimizer/trajectory")
}

/// `zenarm/<robot>/alive/<node>`. Liveliness token (no payload) declared by every node
/// under its node name; watched by the launcher and by the sim (lockstep participants)
/// through [`alive_all`].
pub fn alive(robot: &str, node: &str) -> Result<String, KeyError> {
    robot_key(robot, &format!("alive/{}", checked("node", node)?))
}

/// `zenarm/<robot>/alive/*`: wildcard over every [`alive`] token; recover the node name
/// with [`alive_node`].
pub fn alive_all(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "alive/*")
}

/// `zenarm/<robot>/reactive/goal`: [`FlangeGoal`](crate::FlangeGoal)s for the reactive
/// controller, published by clients and subscribed to by the reactive node.
pub fn reactive_goal(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "reactive/goal")
}

/// `zenarm/<robot>/status/<node>`: [`NodeStatus`](crate::NodeStatus), published by a
/// node every tick it works (the sim, each controller under its source name).
pub fn status(robot: &str, node: &str) -> Result<String, KeyError> {
    robot_key(robot, &format!("status/{}", checked("node", node)?))
}

/// `zenarm/<robot>/status/*`: wildcard over every [`status`] key; recover the node name
/// with [`last_segment`].
pub fn status_all(robot: &str) -> Result<String, KeyError> {
    robot_key(robot, "status/*")
}

/// The last `/`-separated segment of `key`, if it is a valid id; `None` otherwise (empty
/// segment, wildcard, illegal characters, too long).
///
/// ```
/// use zenarm_messages::keys::last_segment;
/// assert_eq!(last_segment("zenarm/panda/cmd/reactive"), Some("reactive"));
/// assert_eq!(last_segment("zenarm/panda/cmd/*"), None);
/// assert_eq!(last_segment("zenarm/panda/cmd/"), None);
/// ```
pub fn last_segment(key: &str) -> Option<&str> {
    let segment = key.rsplit('/').next()?;
    validate_id(segment).ok().map(|()| segment)
}

/// The `<tail>` of `zenarm/<robot>/<middle>/<tail>` if `key` has exactly that shape and
/// `tail` is a valid id.
fn tail_of<'k>(robot: &str, middle: &str, key: &'k str) -> Option<&'k str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let rest = rest.strip_prefix(robot)?.strip_prefix('/')?;
    let tail = rest.strip_prefix(middle)?.strip_prefix('/')?;
    validate_id(tail).ok().map(|()| tail)
}

/// The `<source>` of a received `zenarm/<robot>/cmd/<source>` key; `None` if the key is
/// for another robot, has another shape or the source is not a valid id.
///
/// ```
/// use zenarm_messages::keys::cmd_source;
/// assert_eq!(cmd_source("panda", "zenarm/panda/cmd/optimizer"), Some("optimizer"));
/// assert_eq!(cmd_source("panda", "zenarm/ur5/cmd/optimizer"), None);
/// ```
pub fn cmd_source<'k>(robot: &str, key: &'k str) -> Option<&'k str> {
    tail_of(robot, "cmd", key)
}

/// The `<id>` of a received `zenarm/<robot>/obstacles/<id>` key; `None` as for
/// [`cmd_source`].
pub fn obstacle_id<'k>(robot: &str, key: &'k str) -> Option<&'k str> {
    tail_of(robot, "obstacles", key)
}

/// The `<node>` of a received `zenarm/<robot>/alive/<node>` liveliness key; `None` as for
/// [`cmd_source`].
pub fn alive_node<'k>(robot: &str, key: &'k str) -> Option<&'k str> {
    tail_of(robot, "alive", key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_match_the_design_table() {
        let r = "panda";
        assert_eq!(state(r).unwrap(), "zenarm/panda/sim/state");
        assert_eq!(distances(r).unwrap(), "zenarm/panda/sim/distances");
        assert_eq!(events(r).unwrap(), "zenarm/panda/sim/events");
        assert_eq!(cmd(r, "reactive").unwrap(), "zenarm/panda/cmd/reactive");
        assert_eq!(cmd_all(r).unwrap(), "zenarm/panda/cmd/*");
        assert_eq!(
            obstacle(r, "tree-1").unwrap(),
            "zenarm/panda/obstacles/tree-1"
        );
        assert_eq!(obstacles_all(r).unwrap(), "zenarm/panda/obstacles/*");
        assert_eq!(control(r).unwrap(), "zenarm/panda/sim/control");
        assert_eq!(plan(r).unwrap(), "zenarm/panda/optimizer/plan");
        assert_eq!(trajectory(r).unwrap(), "zenarm/panda/optimizer/trajectory");
        assert_eq!(alive(r, "sim").unwrap(), "zenarm/panda/alive/sim");
        assert_eq!(snapshot(r).unwrap(), "zenarm/panda/sim/snapshot");
        assert_eq!(alive_all(r).unwrap(), "zenarm/panda/alive/*");
        assert_eq!(reactive_goal(r).unwrap(), "zenarm/panda/reactive/goal");
        assert_eq!(status(r, "sim").unwrap(), "zenarm/panda/status/sim");
        assert_eq!(status_all(r).unwrap(), "zenarm/panda/status/*");
        assert!(status(r, "a/b").is_err());
    }

    #[test]
    fn bad_segments_are_errors_not_keys() {
        let err = state("pan/da").unwrap_err();
        assert_eq!(err.segment, "robot");
        assert_eq!(err.reason, IdError::BadChar { ch: '/', index: 3 });
        assert_eq!(
            err.to_string(),
            "robot \"pan/da\" cannot be a key segment: it has '/' at byte 3; only A-Z a-z 0-9 \
             _ - . are allowed"
        );
        assert_eq!(cmd_all("").unwrap_err().reason, IdError::Empty);
        assert_eq!(cmd("panda", "*").unwrap_err().segment, "source");
        assert_eq!(obstacle("panda", "**").unwrap_err().segment, "obstacle id");
        assert_eq!(alive("panda", "a$b").unwrap_err().segment, "node");
        let long = "x".repeat(1000);
        let err = obstacle("panda", &long).unwrap_err();
        assert_eq!(err.value.len(), 128);
        assert!(matches!(err.reason, IdError::TooLong { len: 1000, .. }));
    }

    #[test]
    fn segments_are_recovered_from_received_keys() {
        assert_eq!(last_segment("zenarm/panda/obstacles/box_2"), Some("box_2"));
        assert_eq!(last_segment("box_2"), Some("box_2"));
        assert_eq!(last_segment(""), None);
        assert_eq!(last_segment("zenarm/panda/alive/**"), None);
        assert_eq!(
            cmd_source("panda", &cmd("panda", "mpc").unwrap()),
            Some("mpc")
        );
        assert_eq!(
            obstacle_id("panda", &obstacle("panda", "t.1").unwrap()),
            Some("t.1")
        );
        assert_eq!(
            alive_node("panda", &alive("panda", "sim").unwrap()),
            Some("sim")
        );
        // Wrong robot, wrong middle, extra segments, robot name as a prefix only.
        assert_eq!(cmd_source("panda", "zenarm/panda2/cmd/x"), None);
        assert_eq!(cmd_source("panda", "zenarm/panda/obstacles/x"), None);
        assert_eq!(cmd_source("panda", "zenarm/panda/cmd/a/b"), None);
        assert_eq!(obstacle_id("panda", "zenarm/panda/obstacles/"), None);
        assert_eq!(alive_node("panda", "other/panda/alive/sim"), None);
    }
}
