//! A YAML document tree that keeps what ROS needs and serde-style loaders drop: the line
//! of every node (for error messages) and whether a scalar was quoted (ROS types an unquoted
//! `3` as an integer but a quoted `'3'` as a string).

use std::collections::HashMap;

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::{Marker, TScalarStyle};

/// A YAML node with its 1-based source line.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// 1-based line where the node starts.
    pub line: usize,
    /// What the node holds.
    pub kind: Kind,
}

/// The shape of a node. Mapping keys are kept in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// `plain` is false for quoted and block scalars: their text is always a string.
    Scalar {
        /// The scalar's value, quotes and escapes resolved.
        text: String,
        /// Unquoted, non-block scalar: ROS infers its type from the text.
        plain: bool,
    },
    /// A sequence (`[a, b]` or `- a` items), in order.
    Seq(Vec<Node>),
    /// A mapping as `(key, value)` pairs.
    Map(Vec<(Node, Node)>),
}

/// A syntax error with its position.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SyntaxError {
    /// 1-based line of the error.
    pub line: usize,
    /// 1-based column of the error (1 for errors the tree builder finds).
    pub column: usize,
    /// What the parser found wrong.
    pub message: String,
}

impl Node {
    /// The scalar text, if this is a scalar.
    pub fn as_scalar(&self) -> Option<&str> {
        match &self.kind {
            Kind::Scalar { text, .. } => Some(text),
            _ => None,
        }
    }

    /// A short word for the node's shape, for "expected X, found Y" messages.
    pub fn shape(&self) -> &'static str {
        match self.kind {
            Kind::Scalar { .. } => "a scalar",
            Kind::Seq(_) => "a list",
            Kind::Map(_) => "a mapping",
        }
    }

    /// True for an empty plain scalar (`key:` with nothing after it) or `~`/`null`.
    pub fn is_null(&self) -> bool {
        matches!(&self.kind, Kind::Scalar { text, plain: true } if text.is_empty() || text == "~" || text == "null")
    }
}

/// Parses the first document of `text`; an empty text gives `None`.
pub fn parse(text: &str) -> Result<Option<Node>, SyntaxError> {
    let mut builder = Builder::default();
    let mut parser = Parser::new_from_str(text);
    parser.load(&mut builder, false).map_err(|e| SyntaxError {
        line: e.marker().line(),
        column: e.marker().col() + 1,
        message: e.info().to_string(),
    })?;
    if let Some(message) = builder.error {
        return Err(SyntaxError {
            line: builder.error_line,
            column: 1,
            message,
        });
    }
    Ok(builder.root)
}

/// Collects parser events into a [`Node`] tree, resolving aliases to copies of their anchors.
#[derive(Default)]
struct Builder {
    /// Open collections: the node being filled and its anchor id.
    stack: Vec<(Node, usize)>,
    /// A mapping key waiting for its value, one slot per open collection.
    pending_keys: Vec<Option<Node>>,
    anchors: HashMap<usize, Node>,
    root: Option<Node>,
    error: Option<String>,
    error_line: usize,
}

impl Builder {
    fn push_value(&mut self, node: Node, anchor: usize) {
        if anchor > 0 {
            self.anchors.insert(anchor, node.clone());
        }
        let Some((parent, _)) = self.stack.last_mut() else {
            if self.root.is_none() {
                self.root = Some(node);
            }
            return;
        };
        match &mut parent.kind {
            Kind::Seq(items) => items.push(node),
            Kind::Map(entries) => {
                if let Some(slot) = self.pending_keys.last_mut() {
                    match slot.take() {
                        Some(key) => entries.push((key, node)),
                        None => *slot = Some(node),
                    }
                }
            }
            Kind::Scalar { .. } => {}
        }
    }
}

impl MarkedEventReceiver for Builder {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        let line = mark.line();
        match ev {
            Event::Scalar(text, style, anchor, _tag) => {
                let plain = style == TScalarStyle::Plain;
                self.push_value(
                    Node {
                        line,
                        kind: Kind::Scalar { text, plain },
                    },
                    anchor,
                );
            }
            Event::SequenceStart(anchor, _) => {
                self.stack.push((
                    Node {
                        line,
                        kind: Kind::Seq(Vec::new()),
                    },
                    anchor,
                ));
                self.pending_keys.push(None);
            }
            Event::MappingStart(anchor, _) => {
                self.stack.push((
                    Node {
                        line,
                        kind: Kind::Map(Vec::new()),
                    },
                    anchor,
                ));
                self.pending_keys.push(None);
            }
            Event::SequenceEnd | Event::MappingEnd => {
                self.pending_keys.pop();
                if let Some((node, anchor)) = self.stack.pop() {
                    self.push_value(node, anchor);
                }
            }
            Event::Alias(id) => match self.anchors.get(&id).cloned() {
                Some(node) => self.push_value(node, 0),
                None if self.error.is_none() => {
                    self.error = Some(format!("alias to unknown anchor #{id}"));
                    self.error_line = line;
                }
                None => {}
            },
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_lines_and_quoting() {
        let root = parse("a: 3\nb: '3'\nc:\n  - x\n  - {d: true}\n")
            .unwrap()
            .unwrap();
        let Kind::Map(entries) = &root.kind else {
            panic!("not a map")
        };
        assert_eq!(entries.len(), 3);
        assert_eq!(entries[0].0.as_scalar(), Some("a"));
        assert_eq!(
            entries[0].1.kind,
            Kind::Scalar {
                text: "3".into(),
                plain: true
            }
        );
        assert_eq!(
            entries[1].1.kind,
            Kind::Scalar {
                text: "3".into(),
                plain: false
            }
        );
        assert_eq!(entries[1].1.line, 2);
        let Kind::Seq(items) = &entries[2].1.kind else {
            panic!("not a seq")
        };
        assert_eq!(items[1].line, 5);
        assert!(matches!(items[1].kind, Kind::Map(_)));
    }

    #[test]
    fn aliases_copy_anchors() {
        let root = parse("a: &x [1, 2]\nb: *x\n").unwrap().unwrap();
        let Kind::Map(entries) = &root.kind else {
            panic!("not a map")
        };
        assert_eq!(entries[0].1.kind, entries[1].1.kind);
    }

    #[test]
    fn syntax_error_has_line() {
        let err = parse("a: [1, 2\nb: 3\n").unwrap_err();
        assert!(err.line >= 1, "{err:?}");
        let err = parse("a: 1\n  b: 2\n").unwrap_err();
        assert_eq!(err.line, 2, "{err:?}");
    }

    #[test]
    fn empty_document() {
        assert_eq!(parse("").unwrap(), None);
        assert!(parse("a:\n").unwrap().is_some());
    }
}
