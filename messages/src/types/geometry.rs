//! Poses and shapes: the geometry the other messages carry (obstacle updates, world
//! snapshots, plan requests).

use serde::{Deserialize, Serialize};

/// A rigid pose: position in metres and unit quaternion `x, y, z, w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation as a quaternion `x, y, z, w`; must not be zero (normalised on use).
    pub orientation_xyzw: [f64; 4],
}

impl Pose {
    /// The identity orientation at `position`.
    pub fn at(position: [f64; 3]) -> Self {
        Self {
            position,
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self::at([0.0; 3])
    }
}

/// A primitive collision shape, in its own frame (capsules and cylinders along local z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Primitive {
    /// A ball.
    Sphere {
        /// Radius, metres (> 0).
        radius_m: f64,
    },
    /// A box, centred on its frame.
    Box {
        /// Full edge lengths along x, y, z, metres (each > 0).
        size_m: [f64; 3],
    },
    /// A capsule along local z, centred on its frame.
    Capsule {
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Length of the segment between the two sphere centres, metres (> 0).
        length_m: f64,
    },
    /// A cylinder along local z, centred on its frame.
    Cylinder {
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Full height, metres (> 0).
        length_m: f64,
    },
}

/// One part of a compound shape: a primitive placed relative to the obstacle's frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShapePart {
    /// Pose of the part in the obstacle's frame.
    pub offset: Pose,
    /// The part's shape.
    pub shape: Primitive,
}

/// An obstacle's shape: one primitive, or a compound of primitives (e.g. the report's
/// "tree": a trunk cylinder under a foliage sphere).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A single primitive centred on the obstacle's frame.
    Primitive(Primitive),
    /// Several primitives, each offset in the obstacle's frame (at least one, at most
    /// [`crate::MAX_COMPOUND_PARTS`]).
    Compound(Vec<ShapePart>),
}

impl Shape {
    /// Its primitives: 1, or a compound's parts.
    pub fn part_count(&self) -> usize {
        match self {
            Shape::Primitive(_) => 1,
            Shape::Compound(parts) => parts.len(),
        }
    }
}
