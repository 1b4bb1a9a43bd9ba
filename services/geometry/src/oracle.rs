//! The independent reference for tests: the analytic distance between a capsule (a
//! segment with a radius) and a sphere, written from the textbook without parry.
//!
//! The closest point of the segment `a + s (b - a)`, `s` in `[0, 1]`, to the centre `c`
//! is at `s = clamp((c - a).(b - a) / |b - a|^2, 0, 1)` (Ericson, *Real-Time Collision
//! Detection*, 5.1.2); the signed distance is `|c - p| - r_capsule - r_sphere`, negative
//! when they overlap. The sim's distances, the controllers fed with them and the scenario
//! metrics are all checked against this, so it must stay free of the code under test.

use nalgebra::Vector3;
use zenarm_model::PosedCapsule;

/// The analytic capsule-sphere answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleSphere {
    /// Signed distance between the surfaces, m (negative: they overlap).
    pub distance_m: f64,
    /// The closest point on the capsule's axis segment to the sphere's centre.
    pub on_axis: Vector3<f64>,
    /// Unit normal from the axis point towards the centre (not finite when the centre
    /// is on the axis).
    pub normal: Vector3<f64>,
    /// The witness point on the capsule's surface: `on_axis + r_capsule n`.
    pub point_on_capsule: Vector3<f64>,
    /// The witness point on the sphere's surface: `centre - r_sphere n`.
    pub point_on_sphere: Vector3<f64>,
}

/// The capsule-sphere distance and witnesses for a posed robot capsule and a sphere of
/// `radius` at `centre`. The segment's squared length is floored at 1e-18 so a
/// degenerate capsule (a point) still gives the point's distance.
pub fn capsule_sphere(capsule: &PosedCapsule, centre: &Vector3<f64>, radius: f64) -> CapsuleSphere {
    let ab = capsule.b - capsule.a;
    let s = ((centre - capsule.a).dot(&ab) / ab.norm_squared().max(1e-18)).clamp(0.0, 1.0);
    let on_axis = capsule.a + ab * s;
    let normal = (centre - on_axis).normalize();
    CapsuleSphere {
        distance_m: (centre - on_axis).norm() - capsule.radius - radius,
        on_axis,
        normal,
        point_on_capsule: on_axis + normal * capsule.radius,
        point_on_sphere: centre - normal * radius,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capsule(a: [f64; 3], b: [f64; 3], radius: f64) -> PosedCapsule {
        PosedCapsule {
            link_index: 0,
            a: Vector3::from(a),
            b: Vector3::from(b),
            radius,
        }
    }

    #[test]
    fn beside_the_segment_the_distance_is_perpendicular() {
        let c = capsule([0.0; 3], [2.0, 0.0, 0.0], 0.1);
        let r = capsule_sphere(&c, &Vector3::new(0.5, 0.0, 1.0), 0.3);
        assert!((r.distance_m - 0.6).abs() < 1e-15);
        assert_eq!(r.on_axis, Vector3::new(0.5, 0.0, 0.0));
        assert_eq!(r.normal, Vector3::z());
        assert!((r.point_on_capsule - Vector3::new(0.5, 0.0, 0.1)).norm() < 1e-15);
        assert!((r.point_on_sphere - Vector3::new(0.5, 0.0, 0.7)).norm() < 1e-15);
    }

    #[test]
    fn past_an_end_the_end_is_closest_and_overlap_is_negative() {
        let c = capsule([0.0; 3], [1.0, 0.0, 0.0], 0.1);
        // 3-4-5 from the end b.
        let r = capsule_sphere(&c, &Vector3::new(4.0, 4.0, 0.0), 1.0);
        assert!((r.distance_m - 3.9).abs() < 1e-15);
        assert_eq!(r.on_axis, Vector3::new(1.0, 0.0, 0.0));
        let inside = capsule_sphere(&c, &Vector3::new(-0.05, 0.0, 0.0), 0.1);
        assert!((inside.distance_m + 0.15).abs() < 1e-15);
    }

    #[test]
    fn a_point_capsule_is_a_sphere() {
        let c = capsule([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], 0.2);
        let r = capsule_sphere(&c, &Vector3::new(1.0, 1.0, 3.0), 0.3);
        assert!((r.distance_m - 1.5).abs() < 1e-15);
    }
}
