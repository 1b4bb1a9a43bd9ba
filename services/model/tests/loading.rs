//! Loading URDFs: the Panda asset's numbers, other chains, and typed errors for every
//! malformed or unsupported description (never a panic).

use std::path::Path;

use zenarm_model::inertia::{InertiaProblem, PrincipalInertia};
use zenarm_model::{ChainSpec, JointKind, ModelError, Robot};

fn load(urdf: &str) -> Result<Robot, ModelError> {
    Robot::from_urdf_str(urdf, &ChainSpec::default())
}

const LINK: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn link(name: &str) -> String {
    format!(r#"<link name="{name}">{LINK}</link>"#)
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
           <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
           <limit lower="-1" upper="1" velocity="1" effort="10"/></joint>"#
    )
}

fn robot(body: &str) -> String {
    format!(r#"<?xml version="1.0"?><robot name="test">{body}</robot>"#)
}

#[test]
fn the_panda_asset_holds_the_published_numbers() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/panda/panda.urdf");
    let from_file = Robot::from_urdf_file(&path, &ChainSpec::default()).expect("asset loads");
    assert_eq!(
        from_file,
        Robot::panda(),
        "the file and the built-in copy agree"
    );
    let robot = Robot::panda();
    assert_eq!(robot.dof(), 7);
    assert_eq!(robot.links().len(), 9);
    assert_eq!(robot.links()[robot.end_effector()].name, "panda_link8");
    let limits = robot.limits();
    let expected = [
        (-2.8973, 2.8973, 2.175, 15.0, 7500.0, 87.0),
        (-1.7628, 1.7628, 2.175, 7.5, 3750.0, 87.0),
        (-2.8973, 2.8973, 2.175, 10.0, 5000.0, 87.0),
        (-3.0718, -0.0698, 2.175, 12.5, 6250.0, 87.0),
        (-2.8973, 2.8973, 2.61, 15.0, 7500.0, 12.0),
        (-0.0175, 3.7525, 2.61, 20.0, 10000.0, 12.0),
        (-2.8973, 2.8973, 2.61, 20.0, 10000.0, 12.0),
    ];
    for (l, (lo, up, v, a, j, e)) in limits.iter().zip(expected) {
        assert_eq!(
            (
                l.lower,
                l.upper,
                l.velocity,
                l.acceleration,
                l.jerk,
                l.effort
            ),
            (lo, up, v, a, j, e)
        );
    }
    for joint in robot.movable_joints() {
        assert_eq!(joint.dynamics.damping, 0.003);
        assert_eq!(joint.dynamics.friction, 0.2);
    }
    let total_mass: f64 = robot
        .links()
        .iter()
        .filter_map(|l| l.inertial)
        .map(|i| i.mass)
        .sum();
    assert!(
        (total_mass - 16.18253).abs() < 1e-9,
        "total mass {total_mass}"
    );
    assert!(
        robot.links()[8].inertial.is_none(),
        "the flange is massless"
    );
}

#[test]
fn a_generic_chain_with_prismatic_and_fixed_joints_loads() {
    let urdf = robot(&format!(
        "{}{}{}{}{}{}{}",
        link("base"),
        link("a"),
        link("b"),
        link("tool"),
        joint("slide", "prismatic", "base", "a"),
        joint("turn", "revolute", "a", "b"),
        joint("mount", "fixed", "b", "tool"),
    ));
    let robot = load(&urdf).expect("loads");
    assert_eq!(robot.dof(), 2);
    assert_eq!(robot.joints()[0].kind, JointKind::Prismatic);
    assert_eq!(robot.joints()[2].kind, JointKind::Fixed);
    // Prismatic along y by 0.3, then 0.1 up per joint origin: tool at (0, 0.3, 0.3).
    let frames = robot.forward_kinematics(&[0.3, 0.0]).expect("fk");
    let tool = frames[3].translation;
    assert!(
        (tool - nalgebra::Vector3::new(0.0, 0.3, 0.3)).norm() < 1e-12,
        "{tool}"
    );
    let jac = robot.flange_jacobian(&[0.3, 0.5]).expect("jacobian");
    assert_eq!(
        (jac[(1, 0)], jac[(3, 0)]),
        (1.0, 0.0),
        "prismatic column is [axis; 0]"
    );
}

#[test]
fn a_tip_picks_one_chain_out_of_a_tree() {
    let urdf = robot(&format!(
        "{}{}{}{}{}{}{}",
        link("base"),
        link("a"),
        link("left"),
        link("right"),
        joint("j1", "revolute", "base", "a"),
        joint("jl", "revolute", "a", "left"),
        joint("jr", "revolute", "a", "right"),
    ));
    match load(&urdf) {
        Err(ModelError::Branch { link, joints }) => {
            assert_eq!(link, "a");
            assert_eq!(joints.len(), 2);
        }
        other => panic!("expected a branch error, got {other:?}"),
    }
    let spec = ChainSpec {
        tip: Some("right".into()),
        ..ChainSpec::default()
    };
    let robot = Robot::from_urdf_str(&urdf, &spec).expect("tip chooses the chain");
    assert_eq!(
        robot
            .links()
            .iter()
            .map(|l| l.name.as_str())
            .collect::<Vec<_>>(),
        ["base", "a", "right"]
    );
}

#[test]
fn malformed_descriptions_give_typed_errors_that_name_the_element() {
    let two = format!("{}{}", link("base"), link("a"));
    type Case = (&'static str, String, fn(&ModelError) -> bool);
    let cases: Vec<Case> = vec![
        ("not xml", "<robot".to_owned(), |e| matches!(e, ModelError::Parse(_))),
        (
            "unknown joint type",
            robot(&(two.clone() + &joint("j", "bendy", "base", "a"))),
            |e| matches!(e, ModelError::Parse(_)),
        ),
        (
            // The urdf fuzz target's find: RustyXML's printer inside urdf-rs panicked on
            // an empty-prefix attribute under a default namespace.
            "attribute with an empty namespace prefix",
            robot(&(two.clone() + &joint("j", "revolute", "base", "a").replace(
                r#"<limit lower="-1""#,
                r#"<limit xmlns="0.1" :elocity="0.5" lower="-1""#,
            ))),
            |e| matches!(e, ModelError::Parse(why) if why.contains(":elocity")),
        ),
        (
            "declaration of the reserved prefix xmlns",
            robot(&two).replace(r#"name="test""#, r#"name="test" xmlns:xmlns="x""#),
            |e| matches!(e, ModelError::Parse(why) if why.contains("reserved prefix")),
        ),
        (
            "floating joint",
            robot(&(two.clone() + &joint("j", "floating", "base", "a"))),
            |e| matches!(e, ModelError::UnsupportedJoint { joint, .. } if joint == "j"),
        ),
        (
            "missing link",
            robot(&(link("base") + &joint("j", "revolute", "base", "ghost"))),
            |e| matches!(e, ModelError::MissingLink { link, role: "child", .. } if link == "ghost"),
        ),
        (
            "loop",
            robot(&(two.clone() + &joint("j1", "revolute", "base", "a") + &joint("j2", "revolute", "a", "base"))),
            |e| matches!(e, ModelError::Loop { .. }),
        ),
        (
            "two parents",
            robot(&(format!("{two}{}", link("b")) + &joint("j1", "revolute", "base", "a") + &joint("j2", "revolute", "b", "a"))),
            |e| matches!(e, ModelError::Loop { link } if link == "a"),
        ),
        (
            "two roots",
            robot(&(format!("{two}{}", link("b")) + &joint("j1", "revolute", "base", "a"))),
            |e| matches!(e, ModelError::MultipleRoots { roots } if roots.len() == 2),
        ),
        (
            "duplicate link",
            robot(&(two.clone() + &link("a"))),
            |e| matches!(e, ModelError::DuplicateName { element: "link", name } if name == "a"),
        ),
        (
            "non-finite origin",
            robot(&(two.clone() + &joint("j", "revolute", "base", "a").replace("0 0 0.1", "0 NaN 0.1"))),
            |e| matches!(e, ModelError::NonFinite { element: "joint", name, field: "origin xyz" } if name == "j"),
        ),
        (
            "inverted limits",
            robot(&(two.clone() + &joint("j", "revolute", "base", "a").replace("lower=\"-1\"", "lower=\"2\""))),
            |e| matches!(e, ModelError::InvalidValue { name, field: "limit lower", .. } if name == "j"),
        ),
        (
            "zero axis",
            robot(&(two.clone() + &joint("j", "revolute", "base", "a").replace("0 1 0", "0 0 0"))),
            |e| matches!(e, ModelError::InvalidValue { field: "axis xyz", .. }),
        ),
        (
            "negative mass",
            robot(&(two.replace("value=\"1\"", "value=\"-1\"") + &joint("j", "revolute", "base", "a"))),
            |e| matches!(e, ModelError::InvalidValue { element: "link", field: "inertial mass", .. }),
        ),
        (
            "mesh collision",
            robot(&(link("base").replace(
                "</link>",
                r#"<collision><geometry><mesh filename="arm.stl"/></geometry></collision></link>"#,
            ) + &link("a") + &joint("j", "revolute", "base", "a"))),
            |e| matches!(e, ModelError::UnsupportedGeometry { link, geometry: "mesh" } if link == "base"),
        ),
        (
            "negative capsule radius",
            robot(&(link("base").replace(
                "</link>",
                r#"<collision name="c"><geometry><capsule radius="-0.1" length="0.2"/></geometry></collision></link>"#,
            ) + &link("a") + &joint("j", "revolute", "base", "a"))),
            |e| matches!(e, ModelError::InvalidValue { element: "collision", name, field: "radius", .. } if name == "c"),
        ),
        ("no links", robot(""), |e| matches!(e, ModelError::NoLinks | ModelError::Parse(_))),
    ];
    for (what, urdf, expected) in cases {
        match load(&urdf) {
            Ok(_) => panic!("{what}: loaded, expected an error"),
            Err(e) => {
                assert!(expected(&e), "{what}: unexpected error {e:?}");
                assert!(!e.to_string().is_empty());
            }
        }
    }
}

#[test]
fn the_limits_sidecar_is_strict() {
    let dir = std::env::temp_dir().join(format!("zenarm-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let urdf = dir.join("two.urdf");
    std::fs::write(
        &urdf,
        robot(&(link("base") + &link("a") + &joint("j", "revolute", "base", "a"))),
    )
    .expect("write");
    let sidecar = zenarm_model::sidecar_path(&urdf);
    assert_eq!(
        sidecar.file_name().and_then(|s| s.to_str()),
        Some("two.limits.toml")
    );

    std::fs::write(
        &sidecar,
        "[joints.j]\nmax_acceleration = 3.0\nmax_jerk = 30.0\n",
    )
    .expect("write");
    let loaded = Robot::from_urdf_file(&urdf, &ChainSpec::default()).expect("loads");
    assert_eq!(
        (loaded.limits()[0].acceleration, loaded.limits()[0].jerk),
        (3.0, 30.0)
    );

    for bad in [
        "[joints.nope]\nmax_acceleration = 3.0\n",
        "[joints.j]\nmax_acceleration = -3.0\n",
        "[joints.j]\nmax_accel = 3.0\n",
        "[joints.j]\nmax_jerk = nan\n",
    ] {
        std::fs::write(&sidecar, bad).expect("write");
        match Robot::from_urdf_file(&urdf, &ChainSpec::default()) {
            Err(ModelError::Limits { path, detail }) => {
                assert_eq!(path, sidecar);
                assert!(!detail.is_empty());
            }
            other => panic!("{bad:?}: expected a limits error, got {other:?}"),
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn missing_files_are_io_errors() {
    let missing = Path::new("/nonexistent/zenarm/robot.urdf");
    assert!(matches!(
        Robot::from_urdf_file(missing, &ChainSpec::default()),
        Err(ModelError::Io { path, .. }) if path == missing
    ));
}

#[test]
fn the_config_chooses_the_robot_and_its_home_must_fit() {
    use zenarm_config::Config;
    let default = Robot::from_config(&Config::default()).expect("built-in Panda");
    assert_eq!(default, Robot::panda());
    let mut config = Config::default();
    config.robot.end_effector = Some("panda_link7".into());
    assert_eq!(Robot::from_config(&config).expect("ok").end_effector(), 7);
    config.robot.end_effector = Some("panda_hand".into());
    assert!(matches!(
        Robot::from_config(&config),
        Err(ModelError::UnknownLink { .. })
    ));
    let mut config = Config::default();
    config.robot.home = vec![0.0; 6];
    assert!(matches!(
        Robot::from_config(&config),
        Err(ModelError::ConfigMismatch {
            field: "robot.home",
            ..
        })
    ));
}

/// The inertia tensor of `panda_link4` as the asset had it before the repair: principal
/// moments 0.00368, 0.00796 and 0.01274 kg m^2 (the two smaller sum to less than the
/// largest).
const OLD_LINK4_INERTIA: &str = r#"ixx="0.00784585566" ixy="-0.00339591957" ixz="0.00158704074" iyy="0.00649543136" iyz="-0.00181477884" izz="0.01003079917""#;

/// [`OLD_LINK4_INERTIA`] as a matrix.
fn old_link4_tensor() -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(
        0.00784585566,
        -0.00339591957,
        0.00158704074,
        -0.00339591957,
        0.00649543136,
        -0.00181477884,
        0.00158704074,
        -0.00181477884,
        0.01003079917,
    )
}

fn one_link_with_inertia(mass: &str, inertia: &str) -> String {
    robot(&format!(
        r#"<link name="base"/><link name="arm"><inertial><origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/>
           <mass value="{mass}"/><inertia {inertia}/></inertial></link>{}"#,
        joint("j", "revolute", "base", "arm")
    ))
}

#[test]
fn an_inertia_no_rigid_body_can_have_is_refused_with_the_link_named() {
    let urdf = one_link_with_inertia("2.2037", OLD_LINK4_INERTIA);
    match load(&urdf) {
        Err(ModelError::ImplausibleInertia {
            link,
            moments,
            problem: InertiaProblem::TriangleInequality { .. },
        }) => {
            assert_eq!(link, "arm");
            assert!(moments[0] + moments[1] < moments[2], "{moments:?}");
            assert!((moments[2] - 0.01274).abs() < 1e-5, "{moments:?}");
        }
        other => panic!("expected the link's implausible inertia, got {other:?}"),
    }
    // Not positive definite; a zero mass with a tensor; a negative mass.
    let indefinite = r#"ixx="-0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02""#;
    assert!(matches!(
        load(&one_link_with_inertia("1", indefinite)),
        Err(ModelError::ImplausibleInertia { problem: InertiaProblem::NotPositiveDefinite, ref link, .. }) if link == "arm"
    ));
    let fine = r#"ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01""#;
    assert!(matches!(
        load(&one_link_with_inertia("0", fine)),
        Err(ModelError::InvalidValue { field: "inertial mass", ref name, .. }) if name == "arm"
    ));
    assert!(matches!(
        load(&one_link_with_inertia("-1", fine)),
        Err(ModelError::InvalidValue {
            field: "inertial mass",
            ..
        })
    ));
}

#[test]
fn the_repair_is_opt_in_and_keeps_mass_centre_and_axes() {
    let urdf = one_link_with_inertia("2.2037", OLD_LINK4_INERTIA);
    let spec = ChainSpec {
        repair_inertia: true,
        ..ChainSpec::default()
    };
    let robot = Robot::from_urdf_str(&urdf, &spec).expect("repaired");
    let inertial = robot.links()[1].inertial.expect("arm has mass");
    assert_eq!(inertial.mass, 2.2037);
    assert_eq!(inertial.com, nalgebra::Vector3::new(0.1, 0.2, 0.3));
    assert_eq!(zenarm_model::inertia::check(&inertial.inertia), Ok(()));
    let before = PrincipalInertia::of(&{
        let r = nalgebra::Rotation3::from_euler_angles(0.1, 0.2, 0.3).into_inner();
        let i = old_link4_tensor();
        r * i * r.transpose()
    });
    let after = PrincipalInertia::of(&inertial.inertia);
    let deficit = before.moments[2] - before.moments[0] - before.moments[1];
    assert!(deficit > 1e-3, "the old tensor's deficit {deficit}");
    assert!((after.moments[0] - before.moments[0] - deficit / 2.0).abs() < 1e-12);
    assert!((after.moments[1] - before.moments[1] - deficit / 2.0).abs() < 1e-12);
    assert!((after.moments[2] - before.moments[2]).abs() < 1e-12);
    for i in 0..3 {
        let dot = before.axes.column(i).dot(&after.axes.column(i)).abs();
        assert!((dot - 1.0).abs() < 1e-9, "axis {i} moved");
    }
}

#[test]
fn every_shipped_inertial_is_a_rigid_bodys_without_repair() {
    let robot = Robot::panda();
    for link in robot.links() {
        if let Some(inertial) = link.inertial {
            assert_eq!(
                zenarm_model::inertia::check(&inertial.inertia),
                Ok(()),
                "{}: {:?}",
                link.name,
                PrincipalInertia::of(&inertial.inertia).moments
            );
            // And strictly, as MuJoCo's compiler checks (no tolerance).
            let [a, b, c] = PrincipalInertia::of(&inertial.inertia).moments;
            assert!(a + b >= c, "{}: {a} + {b} < {c}", link.name);
        }
    }
}

/// Prints the repaired local tensor of the old link 4 as written into the asset: the least
/// repair, then rounded to the file's 11 decimals so that the inequality still holds,
/// strictly as MuJoCo checks it (no tolerance) with 1e-10 kg m^2 to spare for another
/// program's eigen-decomposition: each smaller moment raised by a further 1e-11 kg m^2
/// until the rounded tensor has that margin.
#[test]
#[ignore = "prints the repaired link-4 tensor written into assets/panda/panda.urdf"]
fn print_the_repaired_link4_tensor() {
    let i = old_link4_tensor();
    let least = zenarm_model::inertia::repair(&i).expect("repairable");
    let mut principal = PrincipalInertia::of(&least);
    for extra in 0..100 {
        let r = principal.tensor();
        let rounded = r.map(|v| (v * 1e11).round() / 1e11);
        let [a, b, c] = PrincipalInertia::of(&rounded).moments;
        if a + b - c >= 1e-10 {
            println!(
                "extra {extra}e-11: ixx=\"{:.11}\" ixy=\"{:.11}\" ixz=\"{:.11}\" iyy=\"{:.11}\" iyz=\"{:.11}\" izz=\"{:.11}\"",
                rounded[(0, 0)],
                rounded[(0, 1)],
                rounded[(0, 2)],
                rounded[(1, 1)],
                rounded[(1, 2)],
                rounded[(2, 2)]
            );
            println!("moments {:?}, margin {:e}", [a, b, c], a + b - c);
            return;
        }
        principal.moments[0] += 1e-11;
        principal.moments[1] += 1e-11;
    }
    panic!("no rounding passed");
}
