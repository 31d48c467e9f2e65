//! Maps a key path (`skin.cell[3].link`) to a line and column of the source text, so that
//! semantic errors found on typed values point at the offending place.

use toml_edit::{Document, Item, Value};

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    Key(&'static str),
    Index(usize),
}

/// Renders a path as `a.b[3].c`.
pub fn render(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// 1-based line and column of byte offset `pos` in `text`.
pub fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = &text.as_bytes()[..pos];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1);
    let column = text[line_start..pos].chars().count() + 1;
    (line, column)
}

/// The deepest span of `path` that exists in the document: a missing key is reported at its
/// parent table.
pub fn span_of(doc: &Document<&str>, path: &[Seg]) -> Option<usize> {
    enum Node<'a> {
        Item(&'a Item),
        Value(&'a Value),
        Table(&'a toml_edit::Table),
    }
    let mut node = Node::Table(doc.as_table());
    let mut best = None;
    for seg in path {
        let next = match (&node, seg) {
            (Node::Table(t), Seg::Key(k)) => t.get_key_value(k).map(|(key, item)| {
                best = key.span().map(|s| s.start).or(best);
                Node::Item(item)
            }),
            (Node::Item(Item::Table(t)), Seg::Key(k)) => t.get_key_value(k).map(|(key, item)| {
                best = key.span().map(|s| s.start).or(best);
                Node::Item(item)
            }),
            (Node::Item(Item::Value(Value::InlineTable(t))) | Node::Value(Value::InlineTable(t)), Seg::Key(k)) => {
                t.get_key_value(k).map(|(key, v)| {
                    best = key.span().map(|s| s.start).or(best);
                    Node::Item(v)
                })
            }
            (Node::Item(Item::ArrayOfTables(a)), Seg::Index(i)) => a.get(*i).map(|t| {
                best = t.span().map(|s| s.start).or(best);
                Node::Table(t)
            }),
            (Node::Item(Item::Value(Value::Array(a))) | Node::Value(Value::Array(a)), Seg::Index(i)) => {
                a.get(*i).map(|v| {
                    best = v.span().map(|s| s.start).or(best);
                    Node::Value(v)
                })
            }
            _ => None,
        };
        match next {
            Some(n) => node = n,
            None => break,
        }
    }
    best
}
