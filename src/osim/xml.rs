//! A small element tree over xml-rs's event reader: what the OpenSim import walks.

use crate::{Result, bail};

/// What `::` stands for while xml-rs reads: characters XML allows inside a name.
const NESTED: &str = "-.-";

/// One XML element: its tag, `name` attribute, child elements and text.
#[derive(Debug, Clone, Default)]
pub struct Element {
    pub tag: String,
    pub name: Option<String>,
    pub children: Vec<Element>,
    pub text: String,
    /// 1-based line of its start tag, for messages.
    pub line: u64,
}

impl Element {
    /// Parse a whole document; its root element. OpenSim names nested classes with `::`
    /// (`<ElasticFoundationForce::ContactParametersSet>`), which XML namespaces forbid in a
    /// tag; they are read as written.
    pub fn parse(text: &str) -> Result<Element> {
        let text = text.replace("::", NESTED);
        use xml::common::Position;
        use xml::reader::{EventReader, ParserConfig, XmlEvent};
        let config = ParserConfig::new()
            .trim_whitespace(true)
            .ignore_comments(true);
        let mut reader = EventReader::new_with_config(text.as_bytes(), config);
        let mut stack: Vec<Element> = Vec::new();
        let mut root = None;
        loop {
            let event = reader.next().map_err(|e| {
                crate::Error::invalid(format!(
                    "line {}: not well-formed XML: {}",
                    e.position().row + 1,
                    e.msg()
                ))
            })?;
            match event {
                XmlEvent::StartElement {
                    name, attributes, ..
                } => {
                    let line = reader.position().row + 1;
                    let tag = match &name.prefix {
                        Some(p) => format!("{p}:{}", name.local_name),
                        None => name.local_name.clone(),
                    }
                    .replace(NESTED, "::");
                    stack.push(Element {
                        tag,
                        name: attributes
                            .iter()
                            .find(|a| a.name.local_name == "name")
                            .map(|a| a.value.replace(NESTED, "::")),
                        line,
                        ..Element::default()
                    });
                }
                XmlEvent::Characters(t) | XmlEvent::CData(t) => {
                    if let Some(top) = stack.last_mut() {
                        top.text.push_str(&t.replace(NESTED, "::"));
                    }
                }
                XmlEvent::EndElement { .. } => {
                    let done = stack.pop().expect("xml-rs pairs the tags");
                    match stack.last_mut() {
                        Some(parent) => parent.children.push(done),
                        None => root = Some(done),
                    }
                }
                XmlEvent::EndDocument => break,
                _ => {}
            }
        }
        root.ok_or_else(|| crate::Error::invalid("no root element"))
    }

    /// The first child with tag `tag`.
    pub fn child(&self, tag: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.tag == tag)
    }

    /// Every element below this one (depth first, this one excluded).
    pub fn descendants(&self) -> Vec<&Element> {
        let mut out = Vec::new();
        let mut todo: Vec<&Element> = self.children.iter().rev().collect();
        while let Some(e) = todo.pop() {
            out.push(e);
            todo.extend(e.children.iter().rev());
        }
        out
    }

    /// `<TAG name="NAME">`, for messages.
    pub fn describe(&self) -> String {
        match &self.name {
            Some(n) => format!("<{} name=\"{n}\"> (line {})", self.tag, self.line),
            None => format!("<{}> (line {})", self.tag, self.line),
        }
    }

    /// The trimmed text of child `tag`, if present.
    pub fn text_of(&self, tag: &str) -> Option<&str> {
        self.child(tag).map(|c| c.text.trim())
    }

    /// Child `tag` as one number; `None` when absent, an error naming the element when not a
    /// finite number.
    pub fn number(&self, tag: &str) -> Result<Option<f64>> {
        let Some(t) = self.text_of(tag) else {
            return Ok(None);
        };
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => bail!("{}: <{tag}> '{t}' is not a number", self.describe()),
        }
    }

    /// Child `tag` as three numbers, `default` when absent.
    pub fn vec3(&self, tag: &str, default: [f64; 3]) -> Result<[f64; 3]> {
        let Some(t) = self.text_of(tag) else {
            return Ok(default);
        };
        let v: Vec<f64> = t
            .split_whitespace()
            .map(|s| s.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .unwrap_or_default();
        match v[..] {
            [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([x, y, z]),
            _ => bail!("{}: <{tag}> '{t}' is not three numbers", self.describe()),
        }
    }
}
