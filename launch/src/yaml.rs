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

/// Deepest nesting of sequences and mappings accepted. yaml-rust2's own loader recurses once
/// per level, and 20 000 nested block sequences (`- - - ... x`, 40 kB) overflowed the stack
/// (found by fuzzing, issue 17); the tree's drop, clone and walks recurse too. ROS files
/// nest a handful deep.
pub const MAX_DEPTH: usize = 256;

/// Parses the first document of `text`; an empty text gives `None`.
///
/// Events are pulled one at a time (yaml-rust2's own loader recurses once per nesting
/// level), the nesting is limited to [`MAX_DEPTH`], and alias expansion to about twice as
/// many nodes as the text has bytes, so a billion-laughs file of anchors referring to
/// anchors is an error, not gigabytes of copies.
pub fn parse(text: &str) -> Result<Option<Node>, SyntaxError> {
    let mut builder = Builder {
        budget: text.len().saturating_mul(2).saturating_add(1024),
        ..Builder::default()
    };
    let mut parser = Parser::new_from_str(text);
    loop {
        let (event, mark) = parser.next_token().map_err(|e| SyntaxError {
            line: e.marker().line(),
            column: e.marker().col() + 1,
            message: e.info().to_string(),
        })?;
        let end = matches!(event, Event::DocumentEnd | Event::StreamEnd);
        builder.on_event(event, mark);
        if end || builder.fatal {
            break;
        }
    }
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
    /// Open collections: the node being filled, its anchor id and its size in nodes so far.
    stack: Vec<(Node, usize, usize)>,
    /// A mapping key waiting for its value, one slot per open collection.
    pending_keys: Vec<Option<Node>>,
    /// Anchored nodes and their sizes in nodes.
    anchors: HashMap<usize, (Node, usize)>,
    root: Option<Node>,
    error: Option<String>,
    error_line: usize,
    /// Nodes built so far (alias copies included) and how many may be.
    nodes: usize,
    budget: usize,
    /// The error ends the parse (too deep, too many nodes).
    fatal: bool,
}

impl Builder {
    fn fail(&mut self, message: String, line: usize, fatal: bool) {
        if self.error.is_none() {
            self.error = Some(message);
            self.error_line = line;
        }
        self.fatal |= fatal;
    }

    /// Counts `size` more nodes; false (and a fatal error) past the budget.
    fn count(&mut self, size: usize, line: usize) -> bool {
        self.nodes = self.nodes.saturating_add(size);
        if self.nodes > self.budget {
            let budget = self.budget;
            self.fail(
                format!("aliases expand the document past {budget} nodes"),
                line,
                true,
            );
            return false;
        }
        true
    }

    fn open(&mut self, node: Node, anchor: usize) {
        if self.stack.len() >= MAX_DEPTH {
            let line = node.line;
            self.fail(format!("nested deeper than {MAX_DEPTH} levels"), line, true);
            return;
        }
        if self.count(1, node.line) {
            self.stack.push((node, anchor, 1));
            self.pending_keys.push(None);
        }
    }

    fn push_value(&mut self, node: Node, anchor: usize, size: usize) {
        if anchor > 0 {
            self.anchors.insert(anchor, (node.clone(), size));
        }
        let Some((parent, _, parent_size)) = self.stack.last_mut() else {
            if self.root.is_none() {
                self.root = Some(node);
            }
            return;
        };
        *parent_size = parent_size.saturating_add(size);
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
                if self.count(1, line) {
                    let kind = Kind::Scalar { text, plain };
                    self.push_value(Node { line, kind }, anchor, 1);
                }
            }
            Event::SequenceStart(anchor, _) => {
                let kind = Kind::Seq(Vec::new());
                self.open(Node { line, kind }, anchor);
            }
            Event::MappingStart(anchor, _) => {
                let kind = Kind::Map(Vec::new());
                self.open(Node { line, kind }, anchor);
            }
            Event::SequenceEnd | Event::MappingEnd => {
                self.pending_keys.pop();
                if let Some((node, anchor, size)) = self.stack.pop() {
                    self.push_value(node, anchor, size);
                }
            }
            Event::Alias(id) => match self.anchors.get(&id).map(|(_, size)| *size) {
                Some(size) => {
                    if self.count(size, line) {
                        let node = self.anchors[&id].0.clone();
                        self.push_value(node, 0, size);
                    }
                }
                None => self.fail(format!("alias to unknown anchor #{id}"), line, false),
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

    /// Found by fuzzing (issue 17): 20 000 nested block sequences (`- - - ... x`, 40 kB)
    /// overflowed the stack in yaml-rust2's recursive loader; now a syntax error. (Flow
    /// nesting, `[[[`, stops at yaml-rust2's own limit of 255.)
    #[test]
    fn deep_nesting_is_an_error() {
        let block = "- ".repeat(20_000) + "x\n";
        let err = parse(&block).unwrap_err();
        assert!(err.message.contains("nested deeper than 256"), "{err:?}");
        let flow = format!("a: {}1{}\n", "[".repeat(20_000), "]".repeat(20_000));
        assert!(parse(&flow).is_err());
        let ok = "- ".repeat(200) + "x\n";
        assert!(parse(&ok).unwrap().is_some());
    }

    /// Found by review while fuzzing (issue 17): aliases were copied without bound, so a
    /// billion-laughs file of 10 anchors each listing the previous one 10 times asked for
    /// 10^10 nodes; now an error once the copies pass twice the text's size.
    #[test]
    fn alias_expansion_is_bounded() {
        let mut text = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..10 {
            let refs = vec![format!("*a{}", i - 1); 10].join(", ");
            text.push_str(&format!("a{i}: &a{i} [{refs}]\n"));
        }
        let err = parse(&text).unwrap_err();
        assert!(err.message.contains("aliases expand"), "{err:?}");
        // A few real aliases still resolve.
        let root = parse("a: &p {x: 1}\nb: *p\nc: *p\n").unwrap().unwrap();
        let Kind::Map(entries) = &root.kind else {
            panic!("not a map")
        };
        assert_eq!(entries[1].1, entries[2].1);
    }

    #[test]
    fn empty_document() {
        assert_eq!(parse("").unwrap(), None);
        assert!(parse("a:\n").unwrap().is_some());
    }
}
