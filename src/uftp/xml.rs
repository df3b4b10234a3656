//! XML for UFTP: parsing without DTDs (so no external entities and no entity expansion), typed
//! attribute access whose errors name the element and attribute, and a small writer that
//! produces the declaration plus 2-space indented elements the way UFTP peers do.

use chrono::{DateTime, FixedOffset, NaiveDate};

/// What is wrong with a document, naming where (`Element@Attribute`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{at}: {problem}")]
pub struct XmlError {
    pub at: String,
    pub problem: String,
}

impl XmlError {
    pub fn new(at: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            at: at.into(),
            problem: problem.into(),
        }
    }
}

/// Parses a document, refusing any DTD (UFTP has none; a DTD is how entity attacks arrive).
pub fn parse(text: &str) -> Result<roxmltree::Document<'_>, XmlError> {
    if text.contains("<!DOCTYPE") || text.contains("<!ENTITY") {
        return Err(XmlError::new(
            "document",
            "DTDs and entity declarations are not accepted",
        ));
    }
    let options = roxmltree::ParsingOptions {
        allow_dtd: false,
        ..Default::default()
    };
    roxmltree::Document::parse_with_options(text, options)
        .map_err(|e| XmlError::new("document", format!("not well-formed XML: {e}")))
}

/// An element with the path used in error messages.
#[derive(Clone)]
pub struct Node<'a, 'input> {
    pub node: roxmltree::Node<'a, 'input>,
    path: String,
}

impl<'a, 'input> Node<'a, 'input> {
    pub fn new(node: roxmltree::Node<'a, 'input>, path: &str) -> Self {
        Node {
            node,
            path: path.to_owned(),
        }
    }

    pub fn root(doc: &'a roxmltree::Document<'input>, path: &str) -> Self {
        Self::new(doc.root_element(), path)
    }

    pub fn name(&self) -> &'a str {
        self.node.tag_name().name()
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    fn at(&self, attr: &str) -> String {
        format!("{}@{attr}", self.path)
    }

    pub fn opt(&self, attr: &str) -> Option<&'a str> {
        self.node.attribute(attr)
    }

    pub fn req(&self, attr: &str) -> Result<&'a str, XmlError> {
        self.opt(attr)
            .ok_or_else(|| XmlError::new(self.at(attr), "required attribute is missing"))
    }

    fn checked(
        &self,
        attr: &str,
        value: &'a str,
        ok: bool,
        what: &str,
    ) -> Result<&'a str, XmlError> {
        if ok {
            Ok(value)
        } else {
            Err(XmlError::new(
                self.at(attr),
                format!("`{value}` is not {what}"),
            ))
        }
    }

    pub fn domain(&self, attr: &str) -> Result<&'a str, XmlError> {
        let v = self.req(attr)?;
        self.checked(
            attr,
            v,
            is_domain(v),
            "an Internet domain (lower case, dotted)",
        )
    }

    pub fn uuid(&self, attr: &str) -> Result<&'a str, XmlError> {
        let v = self.req(attr)?;
        self.checked(attr, v, is_uuid(v), "a UUID")
    }

    pub fn opt_uuid(&self, attr: &str) -> Result<Option<&'a str>, XmlError> {
        match self.opt(attr) {
            None => Ok(None),
            Some(v) => self.checked(attr, v, is_uuid(v), "a UUID").map(Some),
        }
    }

    pub fn integer(&self, attr: &str) -> Result<i64, XmlError> {
        let v = self.req(attr)?;
        v.trim()
            .parse()
            .map_err(|_| XmlError::new(self.at(attr), format!("`{v}` is not an integer")))
    }

    pub fn opt_integer(&self, attr: &str, default: i64) -> Result<i64, XmlError> {
        match self.opt(attr) {
            None => Ok(default),
            Some(_) => self.integer(attr),
        }
    }

    pub fn decimal(&self, attr: &str) -> Result<f64, XmlError> {
        let v = self.req(attr)?;
        let ok = !v.is_empty()
            && v.trim_start_matches(['-', '+'])
                .bytes()
                .all(|b| b.is_ascii_digit() || b == b'.');
        v.parse::<f64>()
            .ok()
            .filter(|x| ok && x.is_finite())
            .ok_or_else(|| XmlError::new(self.at(attr), format!("`{v}` is not a decimal")))
    }

    pub fn date_time(&self, attr: &str) -> Result<DateTime<FixedOffset>, XmlError> {
        let v = self.req(attr)?;
        DateTime::parse_from_rfc3339(v).map_err(|_| {
            XmlError::new(
                self.at(attr),
                format!("`{v}` is not a date-time with offset"),
            )
        })
    }

    pub fn date(&self, attr: &str) -> Result<NaiveDate, XmlError> {
        let v = self.req(attr)?;
        NaiveDate::parse_from_str(v, "%Y-%m-%d")
            .map_err(|_| XmlError::new(self.at(attr), format!("`{v}` is not a date")))
    }

    /// Child elements named `name`, with indexed paths (`FlexRequest/ISP[2]`).
    pub fn children(&self, name: &str) -> Vec<(String, roxmltree::Node<'a, 'input>)> {
        self.node
            .children()
            .filter(|c| c.is_element() && c.tag_name().name() == name)
            .enumerate()
            .map(|(i, c)| (format!("{}/{name}[{}]", self.path, i + 1), c))
            .collect()
    }
}

pub use crate::domain::{is_domain, is_uuid};

/// The XSD's TimeZoneType.
pub fn is_time_zone(s: &str) -> bool {
    let Some((area, rest)) = s.split_once('/') else {
        return false;
    };
    ["Africa", "America", "Australia", "Europe", "Pacific"].contains(&area)
        && rest.len() >= 3
        && rest
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'/')
}

/// An element to write.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    pub name: &'static str,
    pub attrs: Vec<(&'static str, String)>,
    pub children: Vec<Element>,
}

impl Element {
    pub fn new(name: &'static str) -> Self {
        Self {
            name,
            attrs: Vec::new(),
            children: Vec::new(),
        }
    }

    pub fn attr(mut self, name: &'static str, value: impl ToString) -> Self {
        self.attrs.push((name, value.to_string()));
        self
    }

    pub fn opt_attr(self, name: &'static str, value: Option<impl ToString>) -> Self {
        match value {
            Some(v) => self.attr(name, v),
            None => self,
        }
    }

    pub fn child(mut self, child: Element) -> Self {
        self.children.push(child);
        self
    }

    /// The document: declaration, then the element indented by 2 spaces per level.
    pub fn to_document(&self) -> String {
        let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        self.write(&mut out, 0);
        out
    }

    fn write(&self, out: &mut String, depth: usize) {
        out.push_str(&"  ".repeat(depth));
        out.push('<');
        out.push_str(self.name);
        for (k, v) in &self.attrs {
            out.push(' ');
            out.push_str(k);
            out.push_str("=\"");
            escape_into(out, v);
            out.push('"');
        }
        if self.children.is_empty() {
            out.push_str("/>\n");
            return;
        }
        out.push_str(">\n");
        for c in &self.children {
            c.write(out, depth + 1);
        }
        out.push_str(&"  ".repeat(depth));
        out.push_str("</");
        out.push_str(self.name);
        out.push_str(">\n");
    }
}

fn escape_into(out: &mut String, value: &str) {
    for c in value.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtds_are_refused_before_parsing() {
        let bomb = r#"<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;">]><TestMessage a="&lol2;"/>"#;
        let err = parse(bomb).unwrap_err();
        assert!(err.problem.contains("DTD"), "{err}");
        let external = r#"<?xml version="1.0"?><!DOCTYPE x SYSTEM "file:///etc/passwd"><x/>"#;
        assert!(parse(external).is_err());
    }

    #[test]
    fn written_documents_parse_back_with_escaped_values() {
        let e = Element::new("TestMessage")
            .attr("A", "x & <y> \"z\"")
            .child(Element::new("ISP").attr("Start", 1));
        let text = e.to_document();
        assert!(text.starts_with("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<TestMessage"));
        let doc = parse(&text).unwrap();
        let root = Node::root(&doc, "TestMessage");
        assert_eq!(root.req("A").unwrap(), "x & <y> \"z\"");
        assert_eq!(root.children("ISP").len(), 1);
    }

    #[test]
    fn attribute_errors_name_element_and_attribute() {
        let doc = parse(r#"<FlexRequest Revision="x"><ISP Start="1"/></FlexRequest>"#).unwrap();
        let root = Node::root(&doc, "FlexRequest");
        assert_eq!(
            root.integer("Revision").unwrap_err().to_string(),
            "FlexRequest@Revision: `x` is not an integer"
        );
        assert_eq!(
            root.req("Period").unwrap_err().to_string(),
            "FlexRequest@Period: required attribute is missing"
        );
        assert_eq!(root.children("ISP")[0].0, "FlexRequest/ISP[1]");
    }

    #[test]
    fn patterns_of_the_schema() {
        assert!(is_domain("dso.proof.test"));
        assert!(is_domain("a-b.example.se"));
        for bad in [
            "localhost",
            "DSO.test",
            "a..b",
            "-a.test",
            "a.b1",
            "a--b.test",
        ] {
            assert!(!is_domain(bad), "{bad}");
        }
        assert!(is_uuid("1d5f0a2b-0000-4000-8000-00000000e121"));
        assert!(!is_uuid("not-a-uuid"));
        assert!(is_time_zone("Europe/Stockholm"));
        assert!(!is_time_zone("UTC"));
    }
}
