//! Wire shapes and poses in parry's terms.
//!
//! An obstacle is a list of convex [`Part`]s, each a parry shape at a pose in the
//! obstacle frame. The wire's convention (capsules and cylinders along local z) is folded
//! into each part's pose, so a part's shape is always parry's own.

use nalgebra::Vector3;
use parry3d_f64::math::{Rotation, Vector};
use parry3d_f64::shape::SharedShape;
use zenarm_messages::{Primitive, Shape};

/// The rigid pose type of the geometry (parry's, the one rapier uses too).
pub use parry3d_f64::math::Pose;

/// One convex part of an obstacle, in the obstacle's frame.
#[derive(Debug, Clone)]
pub struct Part {
    /// Pose of the part in the obstacle frame (parry's axis conventions folded in).
    pub local: Pose,
    /// The parry shape.
    pub shape: SharedShape,
}

/// The primitives of a wire shape, each with its offset in the obstacle frame (`None`
/// for a lone primitive, which sits at the obstacle's origin), in wire conventions.
///
/// This is the one reading of "which primitive where" in a [`Shape`]: [`parts_of`] turns
/// it into parry parts, the recorder into scene primitives.
pub fn primitives(
    shape: &Shape,
) -> impl Iterator<Item = (Option<&zenarm_messages::Pose>, &Primitive)> + '_ {
    let (single, compound) = match shape {
        Shape::Primitive(p) => (Some((None, p)), None),
        Shape::Compound(parts) => (
            None,
            Some(parts.iter().map(|p| (Some(&p.offset), &p.shape))),
        ),
    };
    single.into_iter().chain(compound.into_iter().flatten())
}

/// An obstacle's parts, built from its wire shape.
pub fn parts_of(shape: &Shape) -> Vec<Part> {
    primitives(shape)
        .map(|(offset, p)| part(offset.map_or(Pose::IDENTITY, pose_from_wire), p))
        .collect()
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
            local: offset * cylinder_axis(),
            shape: SharedShape::cylinder(length_m / 2.0, radius_m),
        },
    }
}

/// The rotation that takes parry's cylinder axis (+y) onto the wire's (+z): a quarter
/// turn about x.
pub fn cylinder_axis() -> Pose {
    Pose::from_rotation(Rotation::from_rotation_x(std::f64::consts::FRAC_PI_2))
}

/// A wire pose as a parry pose (the quaternion is normalised; validation has already
/// rejected zero quaternions and non-finite numbers).
pub fn pose_from_wire(pose: &zenarm_messages::Pose) -> Pose {
    let [x, y, z, w] = pose.orientation_xyzw;
    let [px, py, pz] = pose.position;
    Pose::from_translation(Vector::new(px, py, pz))
        * Pose::from_rotation(Rotation::from_xyzw(x, y, z, w).normalize())
}

/// A parry vector as an nalgebra one.
pub fn to_na(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// An nalgebra vector as a parry one.
pub fn from_na(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use zenarm_messages::ShapePart;

    fn close(a: Vector, b: [f64; 3], tol: f64) -> bool {
        (a - Vector::from(b)).length() <= tol
    }

    #[test]
    fn a_wire_pose_becomes_the_same_rigid_motion() {
        // A quarter turn about z (not normalised on the wire: twice the unit quaternion)
        // at (1, 2, 3): x goes to y, then the translation.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let wire = zenarm_messages::Pose {
            position: [1.0, 2.0, 3.0],
            orientation_xyzw: [0.0, 0.0, 2.0 * h, 2.0 * h],
        };
        let pose = pose_from_wire(&wire);
        assert!(close(pose * Vector::X, [1.0, 3.0, 3.0], 1e-15));
        assert!(close(pose * Vector::ZERO, [1.0, 2.0, 3.0], 0.0));
    }

    #[test]
    fn a_cylinder_part_runs_along_the_wires_z() {
        let parts = parts_of(&Shape::Primitive(Primitive::Cylinder {
            radius_m: 0.1,
            length_m: 0.6,
        }));
        assert_eq!(parts.len(), 1);
        let cylinder = parts[0].shape.as_cylinder().expect("a cylinder");
        assert_eq!((cylinder.half_height, cylinder.radius), (0.3, 0.1));
        // parry's +y end of the axis lands on +z in the obstacle frame.
        let top = parts[0].local * Vector::new(0.0, cylinder.half_height, 0.0);
        assert!(close(top, [0.0, 0.0, 0.3], 1e-15), "{top:?}");
    }

    #[test]
    fn box_and_capsule_sizes_are_halved_into_parrys_terms() {
        let cube = parts_of(&Shape::Primitive(Primitive::Box {
            size_m: [0.2, 0.4, 0.6],
        }));
        let half = cube[0].shape.as_cuboid().expect("a cuboid").half_extents;
        assert!(close(half, [0.1, 0.2, 0.3], 0.0));
        let capsule = parts_of(&Shape::Primitive(Primitive::Capsule {
            radius_m: 0.05,
            length_m: 0.5,
        }));
        let c = capsule[0].shape.as_capsule().expect("a capsule");
        assert_eq!(c.radius, 0.05);
        assert!(close(c.segment.a, [0.0, 0.0, -0.25], 0.0));
        assert!(close(c.segment.b, [0.0, 0.0, 0.25], 0.0));
    }

    #[test]
    fn a_compound_keeps_its_parts_in_order_at_their_offsets() {
        // The report's tree: a trunk cylinder under a foliage sphere.
        let shape = Shape::Compound(vec![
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
        ]);
        let listed: Vec<_> = primitives(&shape).collect();
        assert_eq!(listed.len(), 2);
        assert_eq!(listed[1].0.map(|p| p.position), Some([0.0, 0.0, 0.5]));
        let parts = parts_of(&shape);
        assert_eq!(parts.len(), 2);
        assert!(parts[0].shape.as_cylinder().is_some());
        assert_eq!(parts[1].shape.as_ball().map(|b| b.radius), Some(0.15));
        assert!(close(parts[1].local * Vector::ZERO, [0.0, 0.0, 0.5], 0.0));
        let single = Shape::Primitive(Primitive::Sphere { radius_m: 1.0 });
        assert_eq!(
            primitives(&single)
                .map(|(o, _)| o.is_none())
                .collect::<Vec<_>>(),
            [true]
        );
    }

    #[test]
    fn vectors_convert_both_ways_unchanged() {
        let v = Vector3::new(0.1, -2.5, 1e-300);
        assert_eq!(to_na(from_na(&v)), v);
    }
}
