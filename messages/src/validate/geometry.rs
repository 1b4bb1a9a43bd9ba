//! Checks of poses and shapes, shared by the messages that carry them.

use super::error::ValidationError;
use super::rules::{Path, finite_all, max_len, positive};
use crate::MAX_SHAPE_SIZE_M;
use crate::types::{Pose, Primitive, Shape};
use crate::{MAX_COMPOUND_PARTS, MIN_QUATERNION_NORM};

pub(super) fn pose(path: Path<'_>, pose: &Pose) -> Result<(), ValidationError> {
    finite_all(path.field("position"), &pose.position)?;
    let quat = path.field("orientation_xyzw");
    finite_all(quat, &pose.orientation_xyzw)?;
    let norm = pose
        .orientation_xyzw
        .iter()
        .map(|c| c * c)
        .sum::<f64>()
        .sqrt();
    if norm > MIN_QUATERNION_NORM {
        Ok(())
    } else {
        Err(ValidationError::ZeroQuaternion {
            field: quat.render(),
            norm,
        })
    }
}

/// A shape size: finite, > 0 and at most [`MAX_SHAPE_SIZE_M`].
fn size(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    positive(path, value)?;
    if value <= MAX_SHAPE_SIZE_M {
        Ok(())
    } else {
        Err(ValidationError::OutOfRange {
            field: path.render(),
            value,
            min: 0.0,
            max: MAX_SHAPE_SIZE_M,
        })
    }
}

pub(super) fn primitive(path: Path<'_>, shape: &Primitive) -> Result<(), ValidationError> {
    match *shape {
        Primitive::Sphere { radius_m } => size(path.field("radius_m"), radius_m),
        Primitive::Box { size_m } => {
            let sizes = path.field("size_m");
            for (i, &edge) in size_m.iter().enumerate() {
                size(sizes.index(i), edge)?;
            }
            Ok(())
        }
        Primitive::Capsule { radius_m, length_m } | Primitive::Cylinder { radius_m, length_m } => {
            size(path.field("radius_m"), radius_m)?;
            size(path.field("length_m"), length_m)
        }
    }
}

pub(super) fn shape(path: Path<'_>, shape: &Shape) -> Result<(), ValidationError> {
    match shape {
        Shape::Primitive(p) => primitive(path, p),
        Shape::Compound(parts) => {
            if parts.is_empty() {
                return Err(ValidationError::EmptyCompound {
                    field: path.render(),
                });
            }
            max_len(path, parts.len(), MAX_COMPOUND_PARTS)?;
            for (i, part) in parts.iter().enumerate() {
                let part_path = path.index(i);
                self::pose(part_path.field("offset"), &part.offset)?;
                primitive(part_path.field("shape"), &part.shape)?;
            }
            Ok(())
        }
    }
}
