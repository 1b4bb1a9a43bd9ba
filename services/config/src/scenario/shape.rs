//! Obstacle shapes as a scenario writes them: a primitive, or a compound of offset
//! primitives.

use serde::{Deserialize, Serialize};

use super::{Failure, finite3};

/// A primitive shape (capsules and cylinders along local z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PrimitiveSpec {
    /// A ball.
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// A box.
    Box {
        /// Full edge lengths, m.
        size_m: [f64; 3],
    },
    /// A capsule along z.
    Capsule {
        /// Radius, m.
        radius_m: f64,
        /// Segment length between the sphere centres, m.
        length_m: f64,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius, m.
        radius_m: f64,
        /// Height, m.
        length_m: f64,
    },
}

/// One part of a compound shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// The part's shape.
    pub shape: PrimitiveSpec,
    /// Its position in the obstacle frame, m.
    pub offset: [f64; 3],
}

/// An obstacle's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ShapeSpec {
    /// One primitive.
    Primitive(PrimitiveSpec),
    /// Several primitives (`kind = "compound"`).
    Compound(CompoundSpec),
}

/// A compound shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompoundSpec {
    /// Must be `"compound"`.
    pub kind: CompoundKind,
    /// The parts.
    pub parts: Vec<PartSpec>,
}

/// The tag of a compound shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CompoundKind {
    /// `"compound"`.
    Compound,
}

/// Largest radius, length or box edge of an obstacle, m: the wire's limit
/// (`zenarm_messages::MAX_SHAPE_SIZE_M`), so that every shape a scenario accepts can be
/// sent to the sim.
pub const MAX_SHAPE_SIZE_M: f64 = 1000.0;

/// Checks an obstacle's shape; `field` names one of the obstacle's fields.
pub(super) fn check(shape: &ShapeSpec, field: impl Fn(&str) -> String) -> Result<(), Failure> {
    let check_primitive = |p: &PrimitiveSpec, name: String| -> Result<(), Failure> {
        let sizes: Vec<f64> = match p {
            PrimitiveSpec::Sphere { radius_m } => vec![*radius_m],
            PrimitiveSpec::Box { size_m } => size_m.to_vec(),
            PrimitiveSpec::Capsule { radius_m, length_m }
            | PrimitiveSpec::Cylinder { radius_m, length_m } => vec![*radius_m, *length_m],
        };
        if sizes
            .iter()
            .all(|s| s.is_finite() && *s > 0.0 && *s <= MAX_SHAPE_SIZE_M)
        {
            Ok(())
        } else {
            Err((
                name,
                format!("sizes must be finite, > 0 and at most {MAX_SHAPE_SIZE_M} m"),
            ))
        }
    };
    match shape {
        ShapeSpec::Primitive(p) => check_primitive(p, field("shape"))?,
        ShapeSpec::Compound(c) => {
            if c.parts.is_empty() || c.parts.len() > 16 {
                return Err((field("shape.parts"), "needs 1 to 16 parts".into()));
            }
            for (k, part) in c.parts.iter().enumerate() {
                check_primitive(&part.shape, field(&format!("shape.parts[{k}].shape")))?;
                finite3(field(&format!("shape.parts[{k}].offset")), &part.offset)?;
            }
        }
    }
    Ok(())
}
