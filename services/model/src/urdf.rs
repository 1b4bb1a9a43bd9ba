//! Building a [`Robot`] from a parsed URDF: the chain picked out of the link tree, and
//! every joint, inertial and collision capsule checked (finite numbers, physical ranges)
//! and converted, each failure a [`ModelError`] naming the element at fault.

use std::collections::{HashMap, HashSet};

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::error::ModelError;
use crate::inertia::{self, InertiaProblem, PrincipalInertia};
use crate::robot::{
    Capsule, ChainSpec, Inertial, Joint, JointDynamics, JointKind, JointLimits, Link, Robot,
};

fn finite3(
    element: &'static str,
    name: &str,
    field: &'static str,
    v: &[f64; 3],
) -> Result<Vector3<f64>, ModelError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(ModelError::NonFinite {
            element,
            name: name.to_owned(),
            field,
        })
    }
}

fn finite(
    element: &'static str,
    name: &str,
    field: &'static str,
    v: f64,
) -> Result<f64, ModelError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ModelError::NonFinite {
            element,
            name: name.to_owned(),
            field,
        })
    }
}

fn rpy_matrix(rpy: Vector3<f64>) -> Matrix3<f64> {
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z,
    // i.e. R = Rz(yaw) Ry(pitch) Rx(roll) — exactly nalgebra's `from_euler_angles`.
    Rotation3::from_euler_angles(rpy.x, rpy.y, rpy.z).into_inner()
}

pub(crate) fn build(urdf: &urdf_rs::Robot, spec: &ChainSpec) -> Result<Robot, ModelError> {
    if urdf.links.is_empty() {
        return Err(ModelError::NoLinks);
    }
    let mut link_by_name: HashMap<&str, &urdf_rs::Link> = HashMap::new();
    for link in &urdf.links {
        if link_by_name.insert(link.name.as_str(), link).is_some() {
            return Err(ModelError::DuplicateName {
                element: "link",
                name: link.name.clone(),
            });
        }
    }
    let mut joint_names = HashSet::new();
    // parent link -> child joints; child link -> its parent joint.
    let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    let mut parent_of: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for joint in &urdf.joints {
        if !joint_names.insert(joint.name.as_str()) {
            return Err(ModelError::DuplicateName {
                element: "joint",
                name: joint.name.clone(),
            });
        }
        for (role, link) in [("parent", &joint.parent.link), ("child", &joint.child.link)] {
            if !link_by_name.contains_key(link.as_str()) {
                return Err(ModelError::MissingLink {
                    joint: joint.name.clone(),
                    role,
                    link: link.clone(),
                });
            }
        }
        if parent_of.insert(joint.child.link.as_str(), joint).is_some() {
            return Err(ModelError::Loop {
                link: joint.child.link.clone(),
            });
        }
        children
            .entry(joint.parent.link.as_str())
            .or_default()
            .push(joint);
    }
    let roots: Vec<&str> = urdf
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|name| !parent_of.contains_key(name))
        .collect();
    let root = match roots.as_slice() {
        [root] => *root,
        // Every link has a parent: the joints close a cycle.
        [] => {
            return Err(ModelError::Loop {
                link: urdf.links[0].name.clone(),
            });
        }
        _ => {
            return Err(ModelError::MultipleRoots {
                roots: roots.iter().map(|s| s.to_string()).collect(),
            });
        }
    };

    // The chain as a list of joints from the root.
    let chain_joints: Vec<&urdf_rs::Joint> = match &spec.tip {
        Some(tip) => {
            if !link_by_name.contains_key(tip.as_str()) {
                return Err(ModelError::UnknownLink { link: tip.clone() });
            }
            let mut path = Vec::new();
            let mut link = tip.as_str();
            while let Some(joint) = parent_of.get(link) {
                path.push(*joint);
                link = joint.parent.link.as_str();
                if path.len() > urdf.joints.len() {
                    return Err(ModelError::Loop {
                        link: link.to_owned(),
                    });
                }
            }
            path.reverse();
            path
        }
        None => {
            let mut path = Vec::new();
            let mut link = root;
            while let Some(kids) = children.get(link) {
                match kids.as_slice() {
                    [joint] => {
                        path.push(*joint);
                        link = joint.child.link.as_str();
                    }
                    _ => {
                        return Err(ModelError::Branch {
                            link: link.to_owned(),
                            joints: kids.iter().map(|j| j.name.clone()).collect(),
                        });
                    }
                }
            }
            path
        }
    };

    let mut link_names = vec![root];
    link_names.extend(chain_joints.iter().map(|j| j.child.link.as_str()));

    let mut links = Vec::with_capacity(link_names.len());
    let mut capsules = Vec::new();
    for (index, name) in link_names.iter().enumerate() {
        let link = link_by_name[name];
        links.push(Link {
            name: link.name.clone(),
            inertial: build_inertial(link, spec.repair_inertia)?,
        });
        for collision in &link.collision {
            capsules.push(build_capsule(index, link, collision)?);
        }
    }

    let mut joints = Vec::with_capacity(chain_joints.len());
    let mut dof_joints = Vec::new();
    for (index, joint) in chain_joints.iter().enumerate() {
        let built = build_joint(joint)?;
        if built.kind != JointKind::Fixed {
            dof_joints.push(index);
        }
        joints.push(built);
    }

    let end_effector = match &spec.end_effector {
        Some(name) => link_names
            .iter()
            .position(|l| l == name)
            .ok_or_else(|| ModelError::UnknownLink { link: name.clone() })?,
        None => link_names.len() - 1,
    };

    Ok(Robot {
        name: urdf.name.clone(),
        links,
        joints,
        dof_joints,
        capsules,
        end_effector,
    })
}

fn build_inertial(link: &urdf_rs::Link, repair: bool) -> Result<Option<Inertial>, ModelError> {
    let name = link.name.as_str();
    let inertial = &link.inertial;
    let mass = finite("link", name, "inertial mass", inertial.mass.value)?;
    if mass < 0.0 {
        return Err(ModelError::InvalidValue {
            element: "link",
            name: name.to_owned(),
            field: "inertial mass",
            value: mass,
            why: "mass must be >= 0",
        });
    }
    let i = &inertial.inertia;
    for (field, v) in [
        ("ixx", i.ixx),
        ("ixy", i.ixy),
        ("ixz", i.ixz),
        ("iyy", i.iyy),
        ("iyz", i.iyz),
        ("izz", i.izz),
    ] {
        finite("link", name, field, v)?;
    }
    let local = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    if mass == 0.0 {
        // A link without `<inertial>` reads as mass 0 and a zero tensor: massless. A zero
        // mass with a tensor is a mistake, not a massless link.
        if local.iter().all(|v| *v == 0.0) {
            return Ok(None);
        }
        return Err(ModelError::InvalidValue {
            element: "link",
            name: name.to_owned(),
            field: "inertial mass",
            value: mass,
            why: "mass must be > 0 for a link with an inertia tensor",
        });
    }
    let com = finite3("link", name, "inertial origin xyz", &inertial.origin.xyz)?;
    let rpy = finite3("link", name, "inertial origin rpy", &inertial.origin.rpy)?;
    let implausible = |problem| ModelError::ImplausibleInertia {
        link: name.to_owned(),
        moments: PrincipalInertia::of(&local).moments,
        problem,
    };
    let local = match inertia::check(&local) {
        Ok(()) => local,
        Err(InertiaProblem::TriangleInequality { .. }) if repair => {
            inertia::repair(&local).map_err(implausible)?
        }
        Err(problem) => return Err(implausible(problem)),
    };
    let r = rpy_matrix(rpy);
    Ok(Some(Inertial {
        mass,
        com,
        inertia: r * local * r.transpose(),
    }))
}

fn build_capsule(
    link_index: usize,
    link: &urdf_rs::Link,
    collision: &urdf_rs::Collision,
) -> Result<Capsule, ModelError> {
    let name = collision.name.as_deref().unwrap_or(&link.name);
    let centre = finite3("collision", name, "origin xyz", &collision.origin.xyz)?;
    let rotation = rpy_matrix(finite3(
        "collision",
        name,
        "origin rpy",
        &collision.origin.rpy,
    )?);
    let positive = |field: &'static str, v: f64, allow_zero: bool| -> Result<f64, ModelError> {
        let v = finite("collision", name, field, v)?;
        if v > 0.0 || (allow_zero && v == 0.0) {
            Ok(v)
        } else {
            Err(ModelError::InvalidValue {
                element: "collision",
                name: name.to_owned(),
                field,
                value: v,
                why: if allow_zero {
                    "must be >= 0"
                } else {
                    "must be > 0"
                },
            })
        }
    };
    // Each supported geometry becomes the smallest capsule along its local z that
    // contains it: a capsule is itself, a sphere is a zero-length capsule, a cylinder of
    // radius r and length l is enclosed by the capsule (r, l).
    let (radius, length) = match &collision.geometry {
        urdf_rs::Geometry::Capsule { radius, length } => (
            positive("radius", *radius, false)?,
            positive("length", *length, true)?,
        ),
        urdf_rs::Geometry::Sphere { radius } => (positive("radius", *radius, false)?, 0.0),
        urdf_rs::Geometry::Cylinder { radius, length } => (
            positive("radius", *radius, false)?,
            positive("length", *length, true)?,
        ),
        urdf_rs::Geometry::Box { .. } => {
            return Err(ModelError::UnsupportedGeometry {
                link: link.name.clone(),
                geometry: "box",
            });
        }
        urdf_rs::Geometry::Mesh { .. } => {
            return Err(ModelError::UnsupportedGeometry {
                link: link.name.clone(),
                geometry: "mesh",
            });
        }
    };
    let half = rotation * Vector3::new(0.0, 0.0, length / 2.0);
    Ok(Capsule {
        link_index,
        a: centre - half,
        b: centre + half,
        radius,
    })
}

fn build_joint(joint: &urdf_rs::Joint) -> Result<Joint, ModelError> {
    let name = joint.name.as_str();
    let kind = match joint.joint_type {
        urdf_rs::JointType::Fixed => JointKind::Fixed,
        urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        ref other => {
            return Err(ModelError::UnsupportedJoint {
                joint: name.to_owned(),
                kind: format!("{other:?}").to_lowercase(),
            });
        }
    };
    let origin_translation = finite3("joint", name, "origin xyz", &joint.origin.xyz)?;
    let origin_rotation = rpy_matrix(finite3("joint", name, "origin rpy", &joint.origin.rpy)?);
    let axis_raw = finite3("joint", name, "axis xyz", &joint.axis.xyz)?;
    let norm = axis_raw.norm();
    let axis = if kind == JointKind::Fixed {
        Vector3::z()
    } else if norm > 1e-12 {
        axis_raw / norm
    } else {
        return Err(ModelError::InvalidValue {
            element: "joint",
            name: name.to_owned(),
            field: "axis xyz",
            value: norm,
            why: "axis must be non-zero",
        });
    };
    let invalid = |field: &'static str, value: f64, why: &'static str| ModelError::InvalidValue {
        element: "joint",
        name: name.to_owned(),
        field,
        value,
        why,
    };
    let limits = if kind == JointKind::Fixed {
        None
    } else {
        let l = &joint.limit;
        let (lower, upper) = if joint.joint_type == urdf_rs::JointType::Continuous {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            let lower = finite("joint", name, "limit lower", l.lower)?;
            let upper = finite("joint", name, "limit upper", l.upper)?;
            if lower > upper {
                return Err(invalid("limit lower", lower, "lower must not exceed upper"));
            }
            (lower, upper)
        };
        let velocity = finite("joint", name, "limit velocity", l.velocity)?;
        if velocity <= 0.0 {
            return Err(invalid("limit velocity", velocity, "must be > 0"));
        }
        let effort = finite("joint", name, "limit effort", l.effort)?;
        if effort < 0.0 {
            return Err(invalid("limit effort", effort, "must be >= 0"));
        }
        for (field, v) in [
            ("limit acceleration", l.acceleration),
            ("limit jerk", l.jerk),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(invalid(field, v, "must be > 0"));
            }
        }
        Some(JointLimits {
            lower,
            upper,
            velocity,
            effort,
            acceleration: l.acceleration,
            jerk: l.jerk,
        })
    };
    let dynamics = match &joint.dynamics {
        Some(d) => {
            let damping = finite("joint", name, "dynamics damping", d.damping)?;
            let friction = finite("joint", name, "dynamics friction", d.friction)?;
            if damping < 0.0 {
                return Err(invalid("dynamics damping", damping, "must be >= 0"));
            }
            if friction < 0.0 {
                return Err(invalid("dynamics friction", friction, "must be >= 0"));
            }
            JointDynamics { damping, friction }
        }
        None => JointDynamics::default(),
    };
    Ok(Joint {
        name: name.to_owned(),
        kind,
        origin_rotation,
        origin_translation,
        axis,
        limits,
        dynamics,
    })
}
