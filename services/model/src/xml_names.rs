//! A check of the XML names in a URDF before urdf-rs sees it.
//!
//! urdf-rs re-serialises the document through RustyXML, whose printer panics
//! ("No namespace prefix bound") on names the XML Namespaces rules forbid but its parser
//! lets through: an attribute with an empty prefix (`:a`) under a default namespace, or
//! a declaration of the reserved prefix `xmlns` (found by the `urdf` fuzz target). A URDF
//! never needs such names, so they are refused here with the line they are on, and the
//! loader never panics on them. The rules checked are those of Namespaces in XML 1.0
//! for a qualified name: at most one colon, a non-empty prefix and local part around it,
//! no element in the `xmlns` prefix, and no declaration of the prefixes `xml` or `xmlns`.

use quick_xml::Reader;
use quick_xml::events::Event;
use quick_xml::name::QName;

use crate::error::ModelError;

/// Checks every element and attribute name of `text`; malformed XML is refused too.
pub(crate) fn check(text: &str) -> Result<(), ModelError> {
    let mut reader = Reader::from_str(text);
    loop {
        let at = reader.buffer_position();
        let event = reader
            .read_event()
            .map_err(|e| refused(text, reader.error_position(), &e.to_string()))?;
        match event {
            Event::Start(tag) | Event::Empty(tag) => {
                element_name(tag.name()).map_err(|why| refused(text, at, &why))?;
                for attribute in tag.attributes() {
                    let attribute = attribute.map_err(|e| refused(text, at, &e.to_string()))?;
                    attribute_name(attribute.key).map_err(|why| refused(text, at, &why))?;
                }
            }
            Event::End(tag) => element_name(tag.name()).map_err(|why| refused(text, at, &why))?,
            Event::Eof => return Ok(()),
            _ => {}
        }
    }
}

/// A qualified name split at its colon; an error names what is wrong with it.
fn split(name: QName<'_>) -> Result<(Option<&[u8]>, &[u8]), String> {
    let bytes = name.into_inner();
    let shown = String::from_utf8_lossy(bytes);
    let mut parts = bytes.split(|&b| b == b':');
    let first = parts.next().unwrap_or_default();
    match (parts.next(), parts.next()) {
        (None, _) => Ok((None, first)),
        (Some(local), None) if !first.is_empty() && !local.is_empty() => Ok((Some(first), local)),
        (Some(_), None) => Err(format!(
            "the name {shown:?} has an empty prefix or local part"
        )),
        (Some(_), Some(_)) => Err(format!("the name {shown:?} has more than one colon")),
    }
}

fn element_name(name: QName<'_>) -> Result<(), String> {
    match split(name)? {
        (Some(b"xmlns"), _) => Err(format!(
            "the element {:?} is in the reserved prefix xmlns",
            String::from_utf8_lossy(name.as_ref())
        )),
        _ => Ok(()),
    }
}

fn attribute_name(name: QName<'_>) -> Result<(), String> {
    match split(name)? {
        (Some(b"xmlns"), local @ (b"xml" | b"xmlns")) => Err(format!(
            "the reserved prefix {:?} cannot be declared",
            String::from_utf8_lossy(local)
        )),
        _ => Ok(()),
    }
}

fn refused(text: &str, at: u64, why: &str) -> ModelError {
    let at = usize::try_from(at).unwrap_or(usize::MAX).min(text.len());
    let line = 1 + text.as_bytes()[..at]
        .iter()
        .filter(|&&b| b == b'\n')
        .count();
    ModelError::Parse(format!("line {line}: {why}"))
}

#[cfg(test)]
mod tests {
    use super::check;

    #[test]
    fn ordinary_and_namespaced_urdf_names_pass() {
        for ok in [
            r#"<robot name="r"><link name="a"/></robot>"#,
            r#"<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r"><xacro:property name="p" value="1"/><link name="a" xacro:x="1"/></robot>"#,
            r#"<?xml version="1.0"?><!-- c --><robot xmlns="x" name="r"><link name="a"><![CDATA[<:a/>]]></link></robot>"#,
            r#"<robot name="r"><limit xml:lang="en"/></robot>"#,
        ] {
            assert!(check(ok).is_ok(), "{ok}: {:?}", check(ok));
        }
    }

    /// The inputs that made RustyXML's printer panic inside urdf-rs (the first is the
    /// fuzzer's find, reduced), and their relatives.
    #[test]
    fn names_that_break_the_namespace_rules_are_refused_with_their_line() {
        for (bad, line) in [
            (
                "<robot>\n<limit lower=\"-0.1\" xmlns=\"0.1\" :elocity=\"0.5\"/></robot>",
                2,
            ),
            (r#"<robot xmlns="d"><:limit :a="1"/></robot>"#, 1),
            (r#"<robot xmlns:xmlns="x"><limit xmlns:a="1"/></robot>"#, 1),
            (r#"<robot xmlns:xml="x"><limit xml:a="1"/></robot>"#, 1),
            (r#"<robot xmlns:="x"><limit/></robot>"#, 1),
            (r#"<robot xmlns:a:b="x"><limit a:b:c="1"/></robot>"#, 1),
            (r#"<robot><xmlns:l/></robot>"#, 1),
            ("<robot>\n\n<l/></robot:>", 3),
            ("<robot><l a=\"1\" a=\"2\"/></robot>", 1),
            ("<robot><l></robot>", 1),
        ] {
            let error = check(bad).expect_err(bad).to_string();
            assert!(
                error.starts_with(&format!("URDF parse error: line {line}: ")),
                "{bad}: {error}"
            );
        }
    }
}
