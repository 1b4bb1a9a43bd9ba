//! The field path errors are reported with, and the rules every message's checks are
//! built from (finite, positive, lengths, ids, text, joint vectors).

use std::fmt;

use super::error::ValidationError;
use super::validate_id;
use crate::{MAX_ID_BYTES, MAX_JOINTS, MAX_TEXT_BYTES};

/// One step of a field path.
#[derive(Clone, Copy)]
pub(super) enum Segment {
    Field(&'static str),
    Index(usize),
}

/// A field path kept on the stack as a linked list of borrowed segments; rendered to a
/// `String` only when an error is reported.
#[derive(Clone, Copy)]
pub(super) struct Path<'a> {
    parent: Option<&'a Path<'a>>,
    segment: Segment,
}

impl<'a> Path<'a> {
    pub(super) fn root(name: &'static str) -> Path<'static> {
        Path {
            parent: None,
            segment: Segment::Field(name),
        }
    }

    pub(super) fn field(&'a self, name: &'static str) -> Path<'a> {
        Path {
            parent: Some(self),
            segment: Segment::Field(name),
        }
    }

    pub(super) fn index(&'a self, index: usize) -> Path<'a> {
        Path {
            parent: Some(self),
            segment: Segment::Index(index),
        }
    }

    pub(super) fn render(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Path<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(parent) = self.parent {
            parent.fmt(f)?;
        }
        match self.segment {
            // The message root's fields are written without a leading dot.
            Segment::Field(name) if self.parent.is_none() => f.write_str(name),
            Segment::Field(name) => write!(f, ".{name}"),
            Segment::Index(index) => write!(f, "[{index}]"),
        }
    }
}

pub(super) fn finite(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite {
            field: path.render(),
            value,
        })
    }
}

pub(super) fn finite_all(path: Path<'_>, values: &[f64]) -> Result<(), ValidationError> {
    for (i, &value) in values.iter().enumerate() {
        finite(path.index(i), value)?;
    }
    Ok(())
}

pub(super) fn positive(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    finite(path, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ValidationError::NotPositive {
            field: path.render(),
            value,
        })
    }
}

pub(super) fn non_negative(path: Path<'_>, value: f64) -> Result<(), ValidationError> {
    finite(path, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(ValidationError::Negative {
            field: path.render(),
            value,
        })
    }
}

pub(super) fn positive_count(path: Path<'_>, value: u32) -> Result<(), ValidationError> {
    if value > 0 {
        Ok(())
    } else {
        Err(ValidationError::NotPositive {
            field: path.render(),
            value: f64::from(value),
        })
    }
}

pub(super) fn max_len(path: Path<'_>, len: usize, max: usize) -> Result<(), ValidationError> {
    if len <= max {
        Ok(())
    } else {
        Err(ValidationError::TooLong {
            field: path.render(),
            len,
            max,
        })
    }
}

pub(super) fn non_empty(path: Path<'_>, len: usize) -> Result<(), ValidationError> {
    if len > 0 {
        Ok(())
    } else {
        Err(ValidationError::Empty {
            field: path.render(),
        })
    }
}

pub(super) fn same_len(path: Path<'_>, expected: usize, got: usize) -> Result<(), ValidationError> {
    if expected == got {
        Ok(())
    } else {
        Err(ValidationError::WrongLength {
            field: path.render(),
            expected,
            got,
        })
    }
}

pub(super) fn id(path: Path<'_>, value: &str) -> Result<(), ValidationError> {
    validate_id(value).map_err(|reason| ValidationError::BadId {
        field: path.render(),
        // Quote at most a bounded prefix of a hostile id in the error.
        id: value.chars().take(MAX_ID_BYTES * 2).collect(),
        reason,
    })
}

pub(super) fn text(path: Path<'_>, value: &str) -> Result<(), ValidationError> {
    max_len(path, value.len(), MAX_TEXT_BYTES)
}

/// Ids of a list that must be sorted by id without duplicates.
pub(super) fn sorted_ids<'s>(
    path: Path<'_>,
    ids: impl Iterator<Item = &'s str>,
) -> Result<(), ValidationError> {
    let mut previous: Option<&str> = None;
    for (i, current) in ids.enumerate() {
        if let Some(previous) = previous
            && previous >= current
        {
            return Err(ValidationError::NotIncreasing {
                field: path.index(i).field("id").render(),
                previous: previous.to_owned(),
                value: current.to_owned(),
            });
        }
        previous = Some(current);
    }
    Ok(())
}

pub(super) fn joints(path: Path<'_>, q: &[f64]) -> Result<(), ValidationError> {
    non_empty(path, q.len())?;
    max_len(path, q.len(), MAX_JOINTS)?;
    finite_all(path, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_renders_fields_and_indices() {
        let root = Path::root("obstacles");
        let item = root.index(2);
        let capsules = item.field("capsules");
        let c = capsules.index(0);
        let normal = c.field("normal");
        assert_eq!(
            normal.index(1).render(),
            "obstacles[2].capsules[0].normal[1]"
        );
    }
}
