//! An obstacle posed in the world with its parts.

use zenarm_messages::{CapsuleDistance, ObstacleState, Shape};
use zenarm_model::PosedCapsule;

use crate::distance::{capsule_distance, point_distance};
use crate::shape::{Part, Pose, parts_of, pose_from_wire};

/// An obstacle posed in the world: its pose and its convex parts (in its own frame), as
/// built from the wire's pose and shape. What the sim measures every tick, the planners
/// plan around and the scenario metrics check against.
#[derive(Debug, Clone)]
pub struct PosedObstacle {
    /// World pose of the obstacle frame.
    pub pose: Pose,
    /// Its parts, in the obstacle frame.
    pub parts: Vec<Part>,
}

impl PosedObstacle {
    /// The obstacle of wire shape `shape` at wire pose `pose`.
    pub fn new(pose: &zenarm_messages::Pose, shape: &Shape) -> Self {
        Self {
            pose: pose_from_wire(pose),
            parts: parts_of(shape),
        }
    }

    /// The obstacle of a world snapshot's (or a plan request's) [`ObstacleState`].
    pub fn from_state(state: &ObstacleState) -> Self {
        Self::new(&state.pose, &state.shape)
    }

    /// Moves the obstacle to the wire pose `pose` (its parts unchanged).
    pub fn set_pose(&mut self, pose: &zenarm_messages::Pose) {
        self.pose = pose_from_wire(pose);
    }

    /// The signed distance from a robot capsule (index `capsule_index` in the robot's
    /// list) to this obstacle, with witness points and normal: [`capsule_distance`].
    pub fn capsule_distance(&self, capsule: &PosedCapsule, capsule_index: u16) -> CapsuleDistance {
        capsule_distance(capsule, capsule_index, &self.pose, &self.parts)
    }

    /// Distance from the point `p` (world frame) to this obstacle, m; 0 inside:
    /// [`point_distance`].
    pub fn point_distance(&self, p: &[f64; 3]) -> f64 {
        point_distance(p, &self.pose, &self.parts)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use zenarm_messages::{Primitive, ShapePart};

    use super::*;

    #[test]
    fn a_posed_compound_measures_from_its_nearest_part_and_follows_its_pose() {
        // A tree at (1, 0, 0): trunk cylinder (r 0.05, 0.4 long, centred 0.2 up) under a
        // foliage sphere (r 0.15, 0.5 up).
        let state = ObstacleState {
            id: "tree".into(),
            pose: zenarm_messages::Pose::at([1.0, 0.0, 0.0]),
            shape: Shape::Compound(vec![
                ShapePart {
                    offset: zenarm_messages::Pose::at([0.0, 0.0, 0.2]),
                    shape: Primitive::Cylinder {
                        radius_m: 0.05,
                        length_m: 0.4,
                    },
                },
                ShapePart {
                    offset: zenarm_messages::Pose::at([0.0, 0.0, 0.5]),
                    shape: Primitive::Sphere { radius_m: 0.15 },
                },
            ]),
        };
        let mut tree = PosedObstacle::from_state(&state);
        assert_eq!(tree.parts.len(), 2);
        // Beside the foliage: 1 - 0.15 from x = 0 at the sphere's height.
        assert!((tree.point_distance(&[0.0, 0.0, 0.5]) - 0.85).abs() < 1e-12);
        // Level with the trunk's foot: 1 - 0.05 (the foliage is sqrt(1.25) - 0.15 away).
        assert!((tree.point_distance(&[0.0, 0.0, 0.0]) - 0.95).abs() < 1e-9);
        let capsule = PosedCapsule {
            link_index: 2,
            a: Vector3::new(0.0, -0.5, 0.5),
            b: Vector3::new(0.0, 0.5, 0.5),
            radius: 0.05,
        };
        let d = tree.capsule_distance(&capsule, 4);
        assert!((d.distance_m - 0.8).abs() < 1e-12, "{}", d.distance_m);
        assert_eq!((d.link_index, d.capsule_index), (2, 4));

        tree.set_pose(&zenarm_messages::Pose::at([0.5, 0.0, 0.0]));
        assert!((tree.capsule_distance(&capsule, 4).distance_m - 0.3).abs() < 1e-12);
    }
}
