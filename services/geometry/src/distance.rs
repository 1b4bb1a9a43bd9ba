//! Signed distances between the robot's capsules and obstacles, from parry's queries.

use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::Capsule;
use zenarm_messages::CapsuleDistance;
use zenarm_model::PosedCapsule;

use crate::shape::{Part, from_na};

/// Signed distances beyond this are not computed exactly by parry's `contact` query (it
/// returns nothing past its prediction distance); they are reported as this value. The
/// arm's reach is under 1 m, so a 100 m margin is never hit by a real scene.
pub const FAR_M: f64 = 100.0;

/// The signed distance between a robot capsule and an obstacle made of `parts` posed at
/// `obstacle_pose`: the minimum over the parts, with the closest points (world frame) and
/// the unit normal from the robot towards the obstacle.
///
/// Past [`FAR_M`] (or with no parts) the distance is [`FAR_M`], the robot point the
/// capsule's `a`, the obstacle point the obstacle's origin and the normal +z.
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
        // A sphere, the common obstacle, in closed form (the closest point of the axis
        // segment to the centre, Ericson 5.1.2): what parry's capsule-ball contact
        // computes, without its dispatch. The centre on the axis has no normal of its
        // own; parry's query picks one.
        if let Some(ball) = part.shape.as_ball() {
            let centre = world.translation;
            let (a, b) = (from_na(&capsule.a), from_na(&capsule.b));
            let ab = b - a;
            let s = ((centre - a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
            let on_axis = a + ab * s;
            let offset = centre - on_axis;
            let length = offset.length();
            if length > 1e-12 {
                let dist = length - capsule.radius - ball.radius;
                if dist <= FAR_M && dist < best.distance_m {
                    let normal = offset / length;
                    best.distance_m = dist;
                    best.point_on_robot = (on_axis + normal * capsule.radius).into();
                    best.point_on_obstacle = (centre - normal * ball.radius).into();
                    best.normal = normal.into();
                }
                continue;
            }
        }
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
/// `obstacle_pose`, m; 0 when the point is inside (infinite with no parts).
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

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use zenarm_messages::{Primitive, Shape};

    use super::*;
    use crate::oracle;
    use crate::shape::{parts_of, pose_from_wire};

    fn capsule(a: [f64; 3], b: [f64; 3], radius: f64) -> PosedCapsule {
        PosedCapsule {
            link_index: 3,
            a: Vector3::from(a),
            b: Vector3::from(b),
            radius,
        }
    }

    fn at(p: [f64; 3]) -> Pose {
        pose_from_wire(&zenarm_messages::Pose::at(p))
    }

    fn sphere(radius_m: f64) -> Vec<Part> {
        parts_of(&Shape::Primitive(Primitive::Sphere { radius_m }))
    }

    #[test]
    fn a_sphere_beside_a_capsule_is_at_the_textbook_distance_with_its_witnesses() {
        // Capsule along x from 0 to 1 (r 0.1), sphere (r 0.2) above x = 0.4 at z = 0.5:
        // 0.5 - 0.1 - 0.2 = 0.2, witnesses (0.4, 0, 0.1) and (0.4, 0, 0.3), normal +z.
        let c = capsule([0.0; 3], [1.0, 0.0, 0.0], 0.1);
        let d = capsule_distance(&c, 7, &at([0.4, 0.0, 0.5]), &sphere(0.2));
        assert_eq!((d.link_index, d.capsule_index), (3, 7));
        assert!((d.distance_m - 0.2).abs() < 1e-12, "{}", d.distance_m);
        let close = |a: [f64; 3], b: [f64; 3]| (Vector3::from(a) - Vector3::from(b)).norm();
        assert!(close(d.point_on_robot, [0.4, 0.0, 0.1]) < 1e-12);
        assert!(close(d.point_on_obstacle, [0.4, 0.0, 0.3]) < 1e-12);
        assert!(close(d.normal, [0.0, 0.0, 1.0]) < 1e-12);
    }

    /// The closed form for spheres against parry's capsule-ball contact query, which it
    /// replaces: separated, touching, penetrating, past either end, and a degenerate
    /// (point) capsule; the centre on the axis goes to parry itself.
    #[test]
    fn the_closed_form_sphere_distance_is_parrys() {
        let mut checked = 0;
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for case in 0..2000 {
            let a = [next(), next(), next()];
            let b = if case % 50 == 0 {
                a
            } else {
                [
                    a[0] + next() * 0.4,
                    a[1] + next() * 0.4,
                    a[2] + next() * 0.4,
                ]
            };
            let c = capsule(a, b, 0.02 + 0.1 * next().abs());
            let centre = [next() * 0.8, next() * 0.8, next() * 0.8];
            let radius = 0.01 + 0.2 * next().abs();
            let fast = capsule_distance(&c, 0, &at(centre), &sphere(radius));
            let shape = Capsule::new(from_na(&c.a), from_na(&c.b), c.radius);
            let ball = parry3d_f64::shape::Ball::new(radius);
            let parry = query::contact(&Pose::IDENTITY, &shape, &at(centre), &ball, FAR_M)
                .expect("supported")
                .expect("within FAR_M");
            let close = |x: [f64; 3], y: parry3d_f64::math::Vector| {
                (Vector3::from(x) - Vector3::new(y.x, y.y, y.z)).norm()
            };
            assert!(
                (fast.distance_m - parry.dist).abs() < 1e-12,
                "{case}: distance"
            );
            assert!(
                close(fast.point_on_robot, parry.point1) < 1e-12,
                "{case}: robot point"
            );
            assert!(
                close(fast.point_on_obstacle, parry.point2) < 1e-12,
                "{case}: obstacle point"
            );
            assert!(close(fast.normal, parry.normal1) < 1e-12, "{case}: normal");
            checked += 1;
        }
        assert_eq!(checked, 2000);
        // The centre on the axis: a distance of minus both radii, and a unit normal.
        let c = capsule([0.0; 3], [1.0, 0.0, 0.0], 0.1);
        let on_axis = capsule_distance(&c, 0, &at([0.5, 0.0, 0.0]), &sphere(0.2));
        assert!(
            (on_axis.distance_m + 0.3).abs() < 1e-12,
            "{}",
            on_axis.distance_m
        );
        assert!((Vector3::from(on_axis.normal).norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn penetration_is_negative_and_matches_the_oracle() {
        let c = capsule([0.0, 0.0, 0.0], [0.0, 0.3, 0.4], 0.05);
        for centre in [[0.0, 0.1, 0.1], [0.05, -0.1, 0.0], [0.3, 0.4, 0.9]] {
            let d = capsule_distance(&c, 0, &at(centre), &sphere(0.1));
            let expected = oracle::capsule_sphere(&c, &Vector3::from(centre), 0.1);
            assert!(
                (d.distance_m - expected.distance_m).abs() < 1e-12,
                "{centre:?}: {} vs {}",
                d.distance_m,
                expected.distance_m
            );
        }
        let inside = capsule_distance(&c, 0, &at([0.0, 0.1, 0.1]), &sphere(0.1));
        assert!(inside.distance_m < 0.0);
    }

    #[test]
    fn the_nearest_part_wins_and_far_obstacles_report_far() {
        let c = capsule([0.0; 3], [1.0, 0.0, 0.0], 0.1);
        // A box 0.4 below the axis (top face at z = -0.3) and a sphere farther away.
        let mut parts = parts_of(&Shape::Primitive(Primitive::Box {
            size_m: [0.2, 0.2, 0.2],
        }));
        parts.extend(sphere(0.1));
        parts[1].local = at([0.5, 0.0, 2.0]);
        // (Box-capsule goes through parry's GJK: exact to about 1e-9, not to rounding.)
        let d = capsule_distance(&c, 0, &at([0.5, 0.0, -0.4]), &parts);
        assert!((d.distance_m - 0.2).abs() < 1e-9, "{}", d.distance_m);
        assert!((d.normal[2] + 1.0).abs() < 1e-9, "{:?}", d.normal);

        let far = capsule_distance(&c, 0, &at([500.0, 0.0, 0.0]), &sphere(0.1));
        assert_eq!(far.distance_m, FAR_M);
        assert_eq!(far.point_on_obstacle, [500.0, 0.0, 0.0]);
        assert_eq!(far.normal, [0.0, 0.0, 1.0]);
    }

    #[test]
    fn a_cylinder_stands_along_z() {
        // A cylinder (r 0.1, length 1) standing at x = 1: a capsule at height 0.4 meets
        // its side (x = 0.9); one at height 0.8 passes over its top (z = 0.5).
        let parts = parts_of(&Shape::Primitive(Primitive::Cylinder {
            radius_m: 0.1,
            length_m: 1.0,
        }));
        let side = capsule([0.0, -1.0, 0.4], [0.0, 1.0, 0.4], 0.05);
        let d = capsule_distance(&side, 0, &at([1.0, 0.0, 0.0]), &parts);
        assert!((d.distance_m - 0.85).abs() < 1e-9, "{}", d.distance_m);
        let over = capsule([1.0, -1.0, 0.8], [1.0, 1.0, 0.8], 0.05);
        let d = capsule_distance(&over, 0, &at([1.0, 0.0, 0.0]), &parts);
        assert!((d.distance_m - 0.25).abs() < 1e-9, "{}", d.distance_m);
    }

    #[test]
    fn point_distances_are_to_the_nearest_surface_and_zero_inside() {
        let parts = sphere(0.2);
        let pose = at([1.0, 0.0, 0.0]);
        assert!((point_distance(&[1.0, 0.5, 0.0], &pose, &parts) - 0.3).abs() < 1e-12);
        assert_eq!(point_distance(&[1.1, 0.0, 0.0], &pose, &parts), 0.0);
        assert_eq!(point_distance(&[0.0; 3], &pose, &[]), f64::INFINITY);
    }
}
