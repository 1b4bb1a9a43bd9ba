//! Pure conversions from zenarm's wire messages to Foxglove's published schemas: link
//! frames as transforms, collision capsules and obstacles as scene primitives, joint
//! vectors as `foxglove.JointStates`. No I/O: the [`crate::Recorder`] logs what these
//! build.

use std::collections::BTreeMap;

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    JointState as FgJoint, JointStates, Pose as FgPose, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, SpherePrimitive, Timestamp, Vector3 as FgVector3,
};
use nalgebra::{UnitQuaternion, Vector3};
use zenarm_geometry::primitives;
use zenarm_messages::{ObstacleAction, ObstacleUpdate, Pose, Primitive, Shape};
use zenarm_model::{Frame, Robot};

/// The fixed frame every link frame and obstacle is expressed in.
pub const WORLD_FRAME: &str = "world";

const ROBOT_COLOR: Color = Color {
    r: 0.85,
    g: 0.85,
    b: 0.88,
    a: 0.6,
};
const OBSTACLE_COLOR: Color = Color {
    r: 0.9,
    g: 0.3,
    b: 0.2,
    a: 0.7,
};

/// A Foxglove timestamp for `nanos` since the Unix epoch.
pub fn timestamp(nanos: u64) -> Timestamp {
    let sec = u32::try_from(nanos / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (nanos % 1_000_000_000) as u32)
}

fn vector(v: &Vector3<f64>) -> FgVector3 {
    FgVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion([x, y, z, w]: [f64; 4]) -> Quaternion {
    Quaternion { x, y, z, w }
}

/// The robot's geometry for the scene: link names, frames and collision capsules.
#[derive(Debug, Clone)]
pub struct RobotScene {
    robot: Robot,
    joint_names: Vec<String>,
    frames: Vec<Frame>,
}

impl RobotScene {
    /// The scene of `robot`.
    pub fn new(robot: Robot) -> Self {
        let joint_names = robot.movable_joints().map(|j| j.name.clone()).collect();
        Self {
            robot,
            joint_names,
            frames: Vec::new(),
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Every link's world frame for joint values `q` as one `FrameTransforms` (each link
    /// a child of [`WORLD_FRAME`]), or `None` if `q` does not fit the robot.
    pub fn transforms(&mut self, q: &[f64], stamp: Timestamp) -> Option<FrameTransforms> {
        self.robot
            .forward_kinematics_into(q, &mut self.frames)
            .ok()?;
        let transforms = self
            .robot
            .links()
            .iter()
            .zip(&self.frames)
            .map(|(link, frame)| FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: WORLD_FRAME.to_owned(),
                child_frame_id: link.name.clone(),
                translation: Some(vector(&frame.translation)),
                rotation: Some(quaternion(frame.quaternion_xyzw())),
            })
            .collect();
        Some(FrameTransforms { transforms })
    }

    /// Joint values as `foxglove.JointStates` (named by the robot's movable joints;
    /// `position`, and `velocity` and `effort` where given).
    pub fn joint_states(
        &self,
        q: &[f64],
        qd: Option<&[f64]>,
        effort: Option<&[f64]>,
        stamp: Timestamp,
    ) -> JointStates {
        let joints = q
            .iter()
            .enumerate()
            .map(|(i, &position)| FgJoint {
                name: self
                    .joint_names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("joint{}", i + 1)),
                position: Some(position),
                velocity: qd.and_then(|v| v.get(i).copied()),
                acceleration: None,
                effort: effort.and_then(|v| v.get(i).copied()),
            })
            .collect();
        JointStates {
            timestamp: Some(stamp),
            joints,
        }
    }

    /// The collision capsules, one entity per link, each in its link's frame and locked
    /// to it (a cylinder between two spheres per capsule): publish once in a while and
    /// the capsules follow `/tf`.
    pub fn collision_entities(&self, stamp: Timestamp) -> SceneUpdate {
        let mut by_link: BTreeMap<usize, SceneEntity> = BTreeMap::new();
        for capsule in self.robot.capsules() {
            let link = &self.robot.links()[capsule.link_index].name;
            let entity = by_link
                .entry(capsule.link_index)
                .or_insert_with(|| SceneEntity {
                    timestamp: Some(stamp),
                    frame_id: link.clone(),
                    id: format!("capsules/{link}"),
                    frame_locked: true,
                    ..SceneEntity::default()
                });
            push_capsule(entity, &capsule.a, &capsule.b, capsule.radius, ROBOT_COLOR);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities: by_link.into_values().collect(),
        }
    }
}

fn push_capsule(
    entity: &mut SceneEntity,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    radius: f64,
    color: Color,
) {
    let axis = b - a;
    let length = axis.norm();
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &axis)
        .or_else(|| {
            // Antiparallel to z (or degenerate): a half turn about x.
            (length > 0.0)
                .then(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
        })
        .unwrap_or_else(UnitQuaternion::identity);
    let q = rotation.quaternion();
    let mid = (a + b) / 2.0;
    entity.cylinders.push(CylinderPrimitive {
        pose: Some(FgPose {
            position: Some(vector(&mid)),
            orientation: Some(quaternion([q.i, q.j, q.k, q.w])),
        }),
        size: Some(FgVector3 {
            x: 2.0 * radius,
            y: 2.0 * radius,
            z: length,
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    });
    for end in [a, b] {
        entity.spheres.push(sphere(end, radius, color));
    }
}

fn sphere(centre: &Vector3<f64>, radius: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(FgPose {
            position: Some(vector(centre)),
            orientation: Some(quaternion([0.0, 0.0, 0.0, 1.0])),
        }),
        size: Some(FgVector3 {
            x: 2.0 * radius,
            y: 2.0 * radius,
            z: 2.0 * radius,
        }),
        color: Some(color),
    }
}

/// The obstacles as the updates on the wire left them: shape and pose by id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObstacleBook {
    obstacles: BTreeMap<String, (Pose, Shape)>,
}

impl ObstacleBook {
    /// Applies an update for obstacle `id`; returns the scene change to publish (`None`
    /// if the update changes nothing the scene can show, e.g. a move of an obstacle whose
    /// shape was never seen).
    pub fn apply(
        &mut self,
        id: &str,
        update: &ObstacleUpdate,
        stamp: Timestamp,
    ) -> Option<SceneUpdate> {
        match &update.action {
            ObstacleAction::Set { pose, shape } => {
                let shape = match (shape, self.obstacles.get(id)) {
                    (Some(shape), _) => shape.clone(),
                    (None, Some((_, known))) => known.clone(),
                    (None, None) => return None,
                };
                self.obstacles.insert(id.to_owned(), (*pose, shape));
                let (pose, shape) = &self.obstacles[id];
                Some(SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![obstacle_entity(id, pose, shape, stamp)],
                })
            }
            ObstacleAction::Remove => {
                self.obstacles.remove(id)?;
                Some(SceneUpdate {
                    deletions: vec![SceneEntityDeletion {
                        timestamp: Some(stamp),
                        r#type: 0, // MATCHING_ID
                        id: obstacle_entity_id(id),
                    }],
                    entities: Vec::new(),
                })
            }
        }
    }

    /// Every known obstacle as one scene update (for new viewers and periodic refresh).
    pub fn all(&self, stamp: Timestamp) -> SceneUpdate {
        SceneUpdate {
            deletions: Vec::new(),
            entities: self
                .obstacles
                .iter()
                .map(|(id, (pose, shape))| obstacle_entity(id, pose, shape, stamp))
                .collect(),
        }
    }

    /// Number of known obstacles.
    pub fn len(&self) -> usize {
        self.obstacles.len()
    }

    /// No obstacle known.
    pub fn is_empty(&self) -> bool {
        self.obstacles.is_empty()
    }
}

fn obstacle_entity_id(id: &str) -> String {
    format!("obstacles/{id}")
}

/// One obstacle as a scene entity in the world frame: every part of its shape at its
/// offset (wire convention: capsules and cylinders along local z, as Foxglove's, so no
/// axis rotation is needed here, unlike parry's cylinders in the geometry crate). Poses
/// are composed in nalgebra, as the scene's transforms are.
pub fn obstacle_entity(id: &str, pose: &Pose, shape: &Shape, stamp: Timestamp) -> SceneEntity {
    let mut entity = SceneEntity {
        timestamp: Some(stamp),
        frame_id: WORLD_FRAME.to_owned(),
        id: obstacle_entity_id(id),
        ..SceneEntity::default()
    };
    let origin = isometry(pose);
    // The geometry crate's reading of the shape (the one the sim's parts come from): a
    // lone primitive at the obstacle's origin, a compound's parts at their offsets.
    for (offset, &primitive) in primitives(shape) {
        let iso = offset.map_or(origin, |offset| origin * isometry(offset));
        let centre = iso.translation.vector;
        let r = iso.rotation.quaternion();
        let pose = FgPose {
            position: Some(vector(&centre)),
            orientation: Some(quaternion([r.i, r.j, r.k, r.w])),
        };
        match primitive {
            Primitive::Sphere { radius_m } => {
                entity
                    .spheres
                    .push(sphere(&centre, radius_m, OBSTACLE_COLOR));
            }
            Primitive::Box { size_m } => entity.cubes.push(CubePrimitive {
                pose: Some(pose),
                size: Some(vector(&Vector3::from(size_m))),
                color: Some(OBSTACLE_COLOR),
            }),
            Primitive::Cylinder { radius_m, length_m } => {
                entity.cylinders.push(CylinderPrimitive {
                    pose: Some(pose),
                    size: Some(FgVector3 {
                        x: 2.0 * radius_m,
                        y: 2.0 * radius_m,
                        z: length_m,
                    }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(OBSTACLE_COLOR),
                });
            }
            Primitive::Capsule { radius_m, length_m } => {
                let half = iso.rotation * Vector3::new(0.0, 0.0, length_m / 2.0);
                push_capsule(
                    &mut entity,
                    &(centre - half),
                    &(centre + half),
                    radius_m,
                    OBSTACLE_COLOR,
                );
            }
        }
    }
    entity
}

fn isometry(p: &Pose) -> nalgebra::Isometry3<f64> {
    let [x, y, z, w] = p.orientation_xyzw;
    let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    nalgebra::Isometry3::from_parts(Vector3::from(p.position).into(), rotation)
}
