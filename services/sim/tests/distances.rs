//! Distances between the robot's capsules and obstacles: exact against analytic
//! sphere-capsule distances, signed inside, one entry per capsule, every shape kind.

use nalgebra::Vector3;
use zenarm_config::SimConfig;
use zenarm_messages::{Distances, Pose, Primitive, Shape, ShapePart};
use zenarm_model::{PANDA_READY, PosedCapsule, Robot};
use zenarm_sim::{World, WorldError, WorldSettings};

fn world() -> World {
    let robot = Robot::panda();
    let settings = WorldSettings::from_config(&SimConfig::default(), &robot).expect("settings");
    World::new(robot, settings, &PANDA_READY).expect("world")
}

fn sphere(r: f64) -> Shape {
    Shape::Primitive(Primitive::Sphere { radius_m: r })
}

/// Distance from a point to a segment, minus both radii: the textbook answer (the shared
/// oracle, independent of parry), with the closest point on the capsule's axis.
fn analytic(capsule: &PosedCapsule, centre: &Vector3<f64>, radius: f64) -> (f64, Vector3<f64>) {
    let r = zenarm_geometry::oracle::capsule_sphere(capsule, centre, radius);
    (r.distance_m, r.on_axis)
}

#[test]
fn sphere_capsule_distances_match_the_analytic_value() {
    let mut w = world();
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    let mut worst: f64 = 0.0;
    let mut penetrating = 0;
    // A grid of sphere centres around the arm, some inside capsules.
    for (i, x) in [-0.2, 0.1, 0.35, 0.6].iter().enumerate() {
        for y in [-0.3, 0.0, 0.25] {
            for z in [0.1, 0.4, 0.6, 0.9] {
                let centre = Vector3::new(*x, y, z);
                let radius = 0.05 + 0.02 * i as f64;
                w.set_obstacle("ball", Pose::at([*x, y, z]), Some(sphere(radius)))
                    .expect("set");
                w.distances_into(0.0, &mut out);
                assert_eq!(out.obstacles.len(), 1);
                let entry = &out.obstacles[0];
                assert_eq!(entry.capsules.len(), 10, "one entry per robot capsule");
                for (k, (d, capsule)) in entry.capsules.iter().zip(w.capsules()).enumerate() {
                    assert_eq!(d.capsule_index as usize, k);
                    assert_eq!(d.link_index as usize, capsule.link_index);
                    let (expected, on_axis) = analytic(capsule, &centre, radius);
                    let err = (d.distance_m - expected).abs();
                    worst = worst.max(err);
                    assert!(
                        err < 1e-9,
                        "capsule {k}, sphere at {centre:?}: {} vs {expected} ({err:e})",
                        d.distance_m
                    );
                    if expected < 0.0 {
                        penetrating += 1;
                    }
                    if (centre - on_axis).norm() > 1e-6 {
                        // The normal points from the robot to the obstacle; the points lie
                        // on each surface along it.
                        let n = Vector3::from(d.normal);
                        let expected_n = (centre - on_axis).normalize();
                        assert!(
                            (n - expected_n).norm() < 1e-7,
                            "normal {n:?} vs {expected_n:?}"
                        );
                        let on_robot = on_axis + expected_n * capsule.radius;
                        let on_obstacle = centre - expected_n * radius;
                        assert!((Vector3::from(d.point_on_robot) - on_robot).norm() < 1e-7);
                        assert!((Vector3::from(d.point_on_obstacle) - on_obstacle).norm() < 1e-7);
                    }
                }
                let min = entry
                    .capsules
                    .iter()
                    .map(|c| c.distance_m)
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(entry.capsules[entry.closest as usize].distance_m, min);
            }
        }
    }
    eprintln!(
        "worst sphere-capsule error {worst:e} m over 48 spheres, {penetrating} penetrating pairs"
    );
    assert!(penetrating > 0, "the grid must include penetrating cases");
}

#[test]
fn every_shape_kind_is_measured_and_compound_takes_the_nearest_part() {
    let mut w = world();
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    // Containment: a shape inside another is never nearer to any capsule (to 1e-7 m:
    // GJK between curved convex shapes converges to ~1e-8 m). Checked at
    // poses around the arm, upright and tilted, which also pins the axis conventions
    // (wire capsules and cylinders run along local z; parry's cylinders along y).
    let ball = |r: f64| Shape::Primitive(Primitive::Sphere { radius_m: r });
    let cuboid = Shape::Primitive(Primitive::Box {
        size_m: [0.2, 0.2, 0.2],
    });
    let long_capsule = Shape::Primitive(Primitive::Capsule {
        radius_m: 0.1,
        length_m: 0.4,
    });
    let cylinder = Shape::Primitive(Primitive::Cylinder {
        radius_m: 0.1,
        length_m: 0.4,
    });
    let short_capsule = Shape::Primitive(Primitive::Capsule {
        radius_m: 0.1,
        length_m: 0.2,
    });
    let chains = [
        vec![ball(0.1), cuboid, ball(3f64.sqrt() * 0.1 + 1e-12)],
        vec![short_capsule, cylinder, long_capsule],
    ];
    let tilt = std::f64::consts::FRAC_PI_4;
    let poses = [
        Pose::at([0.6, 0.0, 0.5]),
        Pose::at([0.3, 0.35, 0.3]),
        Pose {
            position: [0.55, -0.1, 0.7],
            orientation_xyzw: [(tilt / 2.0).sin(), 0.0, 0.0, (tilt / 2.0).cos()],
        },
        Pose {
            position: [0.2, -0.4, 0.5],
            orientation_xyzw: [0.0, (tilt / 2.0).sin(), 0.0, (tilt / 2.0).cos()],
        },
    ];
    let mut checked = 0;
    for pose in poses {
        for chain in &chains {
            let mut previous: Option<Vec<f64>> = None;
            for shape in chain {
                w.set_obstacle("o", pose, Some(shape.clone())).expect("set");
                w.distances_into(0.0, &mut out);
                let d: Vec<f64> = out.obstacles[0]
                    .capsules
                    .iter()
                    .map(|c| c.distance_m)
                    .collect();
                if let Some(inner) = &previous {
                    for (k, (outer, inner)) in d.iter().zip(inner).enumerate() {
                        assert!(
                            outer <= &(inner + 1e-7),
                            "{shape:?} at {pose:?}, capsule {k}: {outer} > {inner}"
                        );
                        checked += 1;
                    }
                }
                previous = Some(d);
            }
        }
    }
    assert_eq!(checked, 4 * 2 * 2 * 10);
    // A cylinder lying along the wire's z: its end cap, not its side, faces a capsule
    // straight below it. Upright above the flange the gap to a cylinder of half-height
    // 0.2 is 0.1 m larger than to the capsule of the same outer size... only if parry's
    // y-axis cylinder was rotated onto z; rotated wrongly, the two would differ by less.
    let flange = w.frames()[8].translation;
    let above = Pose::at([flange.x, flange.y, flange.z + 0.6]);
    let gap = |w: &mut World, shape: &Shape, out: &mut Distances| {
        w.set_obstacle("o", above, Some(shape.clone()))
            .expect("set");
        w.distances_into(0.0, out);
        out.obstacles[0].capsules[8].distance_m
    };
    let pill = Shape::Primitive(Primitive::Capsule {
        radius_m: 0.05,
        length_m: 0.3,
    });
    let can = Shape::Primitive(Primitive::Cylinder {
        radius_m: 0.05,
        length_m: 0.4,
    });
    let (to_pill, to_can) = (gap(&mut w, &pill, &mut out), gap(&mut w, &can, &mut out));
    // Both reach 0.2 m below their centre; the pill's bottom is round, so a point on the
    // link7 capsule (index 8) off the axis is nearer to the can's flat bottom edge.
    assert!(
        (to_pill - to_can).abs() < 0.05 && to_can <= to_pill + 1e-9,
        "pill {to_pill} vs can {to_can}"
    );

    // The report's tree: a trunk cylinder under a foliage sphere, far away; then move
    // the obstacle so the foliage is what comes nearest.
    let tree = Shape::Compound(vec![
        ShapePart {
            offset: Pose::at([0.0, 0.0, 0.2]),
            shape: Primitive::Cylinder {
                radius_m: 0.03,
                length_m: 0.4,
            },
        },
        ShapePart {
            offset: Pose::at([0.0, 0.0, 0.5]),
            shape: Primitive::Sphere { radius_m: 0.12 },
        },
    ]);
    w.set_obstacle("o", Pose::at([0.5, 0.4, 0.0]), Some(tree))
        .expect("tree");
    w.distances_into(0.0, &mut out);
    let with_tree = out.obstacles[0].capsules.clone();
    let foliage_centre = Vector3::new(0.5, 0.4, 0.5);
    for (d, capsule) in with_tree.iter().zip(w.capsules()) {
        let (to_foliage, _) = analytic(capsule, &foliage_centre, 0.12);
        assert!(
            d.distance_m <= to_foliage + 1e-9,
            "compound distance is the nearest part's"
        );
    }
}

#[test]
fn obstacles_are_added_moved_reshaped_and_removed() {
    let mut w = world();
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    assert_eq!(
        w.set_obstacle("new", Pose::at([1.0, 0.0, 0.0]), None),
        Err(WorldError::MissingShape { id: "new".into() })
    );
    w.set_obstacle("b", Pose::at([1.0, 0.0, 0.5]), Some(sphere(0.1)))
        .expect("add");
    w.set_obstacle("a", Pose::at([0.0, 1.0, 0.5]), Some(sphere(0.1)))
        .expect("add");
    w.distances_into(0.0, &mut out);
    let ids: Vec<&str> = out
        .obstacles
        .iter()
        .map(|o| o.obstacle_id.as_str())
        .collect();
    assert_eq!(ids, ["a", "b"], "sorted by id");
    let before = out.obstacles[1].capsules[9].distance_m;
    w.set_obstacle("b", Pose::at([0.9, 0.0, 0.5]), None)
        .expect("move");
    w.distances_into(0.0, &mut out);
    let after = out.obstacles[1].capsules[9].distance_m;
    assert!(
        before - after > 0.05,
        "moving closer shrinks the distance ({before} -> {after})"
    );
    w.set_obstacle("b", Pose::at([0.9, 0.0, 0.5]), Some(sphere(0.2)))
        .expect("reshape");
    w.distances_into(0.0, &mut out);
    assert!((after - out.obstacles[1].capsules[9].distance_m - 0.1).abs() < 1e-9);
    assert!(w.remove_obstacle("a"));
    assert!(!w.remove_obstacle("a"));
    w.distances_into(0.0, &mut out);
    assert_eq!(out.obstacles.len(), 1);
    assert_eq!(out.obstacles[0].obstacle_id, "b");
    // Obstacles survive a reset.
    w.reset(&PANDA_READY).expect("reset");
    assert!(w.has_obstacle("b"));
}

#[test]
fn an_obstacle_pushed_into_the_arm_really_hits_it() {
    let mut w = world();
    // A box swept through the space in front of the flange: the arm is pushed away
    // from its held pose and the distance goes negative while they touch.
    let flange = w.frames()[8].translation;
    let mut out = Distances {
        tick: 0,
        sim_time_s: 0.0,
        obstacles: Vec::new(),
    };
    let mut deepest: f64 = 0.0;
    let mut largest_deflection: f64 = 0.0;
    for tick in 0..480 {
        // Approach at 0.24 m/s until the wall centre is 2 cm past the flange, then hold.
        let x = (flange.x + 0.3 - 0.001 * tick as f64).max(flange.x - 0.02);
        w.set_obstacle(
            "wall",
            Pose::at([x, flange.y, flange.z]),
            Some(Shape::Primitive(Primitive::Box {
                size_m: [0.1, 0.4, 0.4],
            })),
        )
        .expect("set");
        w.step();
        w.distances_into(0.0, &mut out);
        let d = &out.obstacles[0];
        deepest = deepest.min(d.capsules[d.closest as usize].distance_m);
        let deflection = w
            .q()
            .iter()
            .zip(PANDA_READY)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        largest_deflection = largest_deflection.max(deflection);
    }
    eprintln!(
        "deepest penetration {deepest:e} m, largest joint deflection {largest_deflection:.3} rad"
    );
    assert!(largest_deflection > 0.05, "the wall must push the arm");
    assert!(deepest < 0.0, "contact is reported as a negative distance");
    // rapier's contacts are soft constraints and the held arm pushes back with up to its
    // torque caps: a few centimetres of penetration remain (seen: 4.4 cm).
    assert!(deepest > -0.06, "penetration stays bounded ({deepest})");
}
