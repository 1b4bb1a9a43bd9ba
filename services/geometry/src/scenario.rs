//! A scenario file's obstacle shapes (`zenarm_config::scenario::ShapeSpec`) as wire
//! shapes: what the scenario runner adds to the sim and plans with, and what the
//! optimizer's benches build their problems from.

use zenarm_config::scenario::{PrimitiveSpec, ShapeSpec};
use zenarm_messages::{Pose, Primitive, Shape, ShapePart};

fn primitive(p: &PrimitiveSpec) -> Primitive {
    match *p {
        PrimitiveSpec::Sphere { radius_m } => Primitive::Sphere { radius_m },
        PrimitiveSpec::Box { size_m } => Primitive::Box { size_m },
        PrimitiveSpec::Capsule { radius_m, length_m } => Primitive::Capsule { radius_m, length_m },
        PrimitiveSpec::Cylinder { radius_m, length_m } => {
            Primitive::Cylinder { radius_m, length_m }
        }
    }
}

/// The wire shape of a scenario shape.
pub fn wire_shape(shape: &ShapeSpec) -> Shape {
    match shape {
        ShapeSpec::Primitive(p) => Shape::Primitive(primitive(p)),
        ShapeSpec::Compound(c) => Shape::Compound(
            c.parts
                .iter()
                .map(|part| ShapePart {
                    offset: Pose::at(part.offset),
                    shape: primitive(&part.shape),
                })
                .collect(),
        ),
    }
}
