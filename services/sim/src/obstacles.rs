//! Obstacle geometry: wire shapes turned into parry shapes, and the signed distances
//! between every robot capsule and every obstacle.
//!
//! A primitive's frame convention is the wire's (capsules and cylinders along local z);
//! parry's cylinders run along y, so a cylinder part carries a fixed rotation.

use nalgebra::Vector3;
use rapier3d_f64::parry::query;
use rapier3d_f64::parry::shape::Capsule;
/// The rigid pose type of the geometry (rapier's, re-exported for crates that share it).
pub use rapier3d_f64::prelude::Pose;
use rapier3d_f64::prelude::{Rotation, SharedShape, Vector};
use zenarm_messages::{CapsuleDistance, Primitive, Shape};
use zenarm_model::PosedCapsule;

/// Signed distances beyond this are not computed exactly by parry's `contact` query (it
/// returns nothing past its prediction distance); they are reported as this value. The
/// arm's reach is under 1 m, so a 100 m margin is never hit by a real scene.
pub const FAR_M: f64 = 100.0;

/// One convex part of an obstacle, in the obstacle's frame.
#[derive(Debug, Clone)]
pub struct Part {
    /// Pose of the part in the obstacle frame (parry's axis conventions folded in).
    pub local: Pose,
    /// The parry shape.
    pub shape: SharedShape,
}

/// An obstacle's parts, built from its wire shape.
pub fn parts_of(shape: &Shape) -> Vec<Part> {
    match shape {
        Shape::Primitive(p) => vec![part(Pose::IDENTITY, p)],
        Shape::Compound(parts) => parts
            .iter()
            .map(|p| part(pose_from_wire(&p.offset), &p.shape))
            .collect(),
    }
}

fn part(offset: Pose, primitive: &Primitive) -> Part {
    match *primitive {
        Primitive::Sphere { radius_m } => Part {
            local: offset,
            shape: SharedShape::ball(radius_m),
        },
        Primitive::Box { size_m } => Part {
            local: offset,
            shape: SharedShape::cuboid(size_m[0] / 2.0, size_m[1] / 2.0, size_m[2] / 2.0),
        },
        Primitive::Capsule { radius_m, length_m } => Part {
            local: offset,
            shape: SharedShape::capsule_z(length_m / 2.0, radius_m),
        },
        Primitive::Cylinder { radius_m, length_m } => Part {
            // parry's cylinder axis is +y; rotate it onto the wire's +z.
            local: offset
                * Pose::from_rotation(Rotation::from_rotation_x(std::f64::consts::FRAC_PI_2)),
            shape: SharedShape::cylinder(length_m / 2.0, radius_m),
        },
    }
}

/// A wire pose as a rapier pose (the quaternion is normalised; validation has already
/// rejected zero quaternions and non-finite numbers).
pub fn pose_from_wire(pose: &zenarm_messages::Pose) -> Pose {
    let [x, y, z, w] = pose.orientation_xyzw;
    let [px, py, pz] = pose.position;
    Pose::from_translation(Vector::new(px, py, pz))
        * Pose::from_rotation(Rotation::from_xyzw(x, y, z, w).normalize())
}

pub(crate) fn to_na(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

pub(crate) fn from_na(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// The signed distance between a robot capsule and an obstacle made of `parts` posed at
/// `obstacle_pose`: the minimum over the parts, with the closest points (world frame) and
/// the unit normal from the robot towards the obstacle.
pub fn capsule_distance(
    capsule: &PosedCapsule,
    capsule_index: u16,
    obstacle_pose: &Pose,
    parts: &[Part],
) -> CapsuleDistance {
    let shape = Capsule::new(from_na(&capsule.a), from_na(&capsule.b), capsule.radius);
    let mut best = CapsuleDistance {
        link_index: capsule.link_index as u16,
        capsule_index,
        distance_m: FAR_M,
        point_on_robot: capsule.a.into(),
        point_on_obstacle: (obstacle_pose.translation).into(),
        normal: [0.0, 0.0, 1.0],
    };
    for part in parts {
        let world = *obstacle_pose * part.local;
        // `contact` gives the signed distance (negative inside), both points and the
        // normal in one query, for separated and penetrating shapes alike.
        if let Ok(Some(c)) =
            query::contact(&Pose::IDENTITY, &shape, &world, part.shape.as_ref(), FAR_M)
            && c.dist < best.distance_m
        {
            best.distance_m = c.dist;
            best.point_on_robot = c.point1.into();
            best.point_on_obstacle = c.point2.into();
            best.normal = c.normal1.into();
        }
    }
    best
}

/// Distance from the point `p` (world frame) to the nearest part of an obstacle posed at
/// `obstacle_pose`, m; 0 when the point is inside.
pub fn point_distance(p: &[f64; 3], obstacle_pose: &Pose, parts: &[Part]) -> f64 {
    let point = Vector::new(p[0], p[1], p[2]);
    parts
        .iter()
        .map(|part| {
            let world = *obstacle_pose * part.local;
            part.shape.as_ref().distance_to_point(&world, point, true)
        })
        .fold(f64::INFINITY, f64::min)
}
