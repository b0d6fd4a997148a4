//! Finds where a value sits in a block-style YAML text, by path (`steps[2].do[0]`).
//!
//! serde_yaml reports positions for its errors but not for the values it returns, so the
//! YAML front ends use this to point diagnostics and plan steps at the right line. It reads
//! indentation only; for flow style (`{a: 1}`) it stops at the enclosing line, which is
//! still the right line to show.

use crate::span::Span;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

struct Line {
    start: usize,
    end: usize,
    indent: usize,
}

/// A run of lines; the first line's content begins at column `col`.
#[derive(Clone, Copy)]
struct Region {
    lo: usize,
    hi: usize,
    col: usize,
}

pub struct YamlIndex<'s> {
    src: &'s str,
    lines: Vec<Line>,
}

impl<'s> YamlIndex<'s> {
    pub fn new(src: &'s str) -> Self {
        let mut lines = Vec::new();
        let mut start = 0;
        for piece in src.split_inclusive('\n') {
            let end = start + piece.trim_end_matches(['\n', '\r']).len();
            let text = &src[start..end];
            let indent = text.len() - text.trim_start_matches(' ').len();
            lines.push(Line { start, end, indent });
            start += piece.len();
        }
        YamlIndex { src, lines }
    }

    fn text(&self, i: usize, col: usize) -> &'s str {
        let l = &self.lines[i];
        self.src
            .get(l.start + col.min(l.end - l.start)..l.end)
            .unwrap_or("")
    }

    fn blank(&self, i: usize) -> bool {
        let t = self.text(i, 0).trim_start();
        t.is_empty() || t.starts_with('#') || t == "---"
    }

    /// The first line of a region with content, and the column where that content stands.
    fn content_col(&self, r: Region) -> Option<(usize, usize)> {
        (r.lo..r.hi).find_map(|i| {
            let from = if i == r.lo { r.col } else { 0 };
            let t = self.text(i, from);
            let content = t.trim_start();
            let empty = content.is_empty() || content.starts_with('#') || self.blank(i);
            (!empty).then(|| (i, from + t.len() - content.len()))
        })
    }

    fn whole(&self) -> Region {
        Region {
            lo: 0,
            hi: self.lines.len(),
            col: 0,
        }
    }

    /// The lines after `i` that belong to a node at column `col` (deeper indentation, or
    /// list items at the same column when `dash_continues`).
    fn extent(&self, i: usize, hi: usize, col: usize, dash_continues: bool) -> usize {
        let mut j = i + 1;
        while j < hi {
            if !self.blank(j) {
                let ind = self.lines[j].indent;
                let dash = self.text(j, ind).starts_with('-');
                if ind < col || (ind == col && !(dash_continues && dash)) {
                    break;
                }
            }
            j += 1;
        }
        j
    }

    fn key(&self, r: Region, key: &str) -> Option<(Span, Region)> {
        let (first, col) = self.content_col(r)?;
        for i in first..r.hi {
            if self.blank(i) {
                continue;
            }
            let at = if i == first {
                col
            } else {
                self.lines[i].indent
            };
            if at != col {
                continue;
            }
            let t = self.text(i, at);
            let k = t
                .strip_prefix('"')
                .and_then(|t| t.strip_prefix(key))
                .and_then(|t| t.strip_prefix('"'));
            let k = k.or_else(|| t.strip_prefix(key));
            if let Some(rest) = k {
                if rest.starts_with(':') && rest[1..].chars().next().is_none_or(char::is_whitespace)
                {
                    let key_len = t.len() - rest.len();
                    let key_span =
                        Span::new(self.lines[i].start + at, self.lines[i].start + at + key_len);
                    let after = at + key_len + 1;
                    let inline = !self.text(i, after).trim().is_empty()
                        && !self.text(i, after).trim().starts_with('#');
                    let value = if inline {
                        Region {
                            lo: i,
                            hi: i + 1,
                            col: after,
                        }
                    } else {
                        let hi = self.extent(i, r.hi, col, true);
                        Region {
                            lo: i + 1,
                            hi,
                            col: 0,
                        }
                    };
                    return Some((key_span, value));
                }
            }
        }
        None
    }

    fn index(&self, r: Region, n: usize) -> Option<(Span, Region)> {
        let (first, col) = self.content_col(r)?;
        let mut seen = 0;
        for i in first..r.hi {
            if self.blank(i) {
                continue;
            }
            let at = if i == first {
                col
            } else {
                self.lines[i].indent
            };
            if at != col || !self.text(i, at).starts_with('-') {
                continue;
            }
            if seen == n {
                let hi = self.extent(i, r.hi, col, false);
                let span = Span::new(self.lines[i].start + at, self.lines[i].end);
                return Some((
                    span,
                    Region {
                        lo: i,
                        hi,
                        col: col + 1,
                    },
                ));
            }
            seen += 1;
        }
        None
    }

    /// Follows `path` as far as it goes: the span and region of the deepest node found, and
    /// whether the whole path was found.
    fn walk(&self, path: &[Seg<'_>]) -> (Span, Region, bool) {
        let mut region = self.whole();
        let mut span = Span::new(0, 0);
        for seg in path {
            let found = match seg {
                Seg::Key(k) => self.key(region, k),
                Seg::Index(n) => self.index(region, *n),
            };
            match found {
                Some((s, r)) => {
                    span = s;
                    region = r;
                }
                None => return (span, region, false),
            }
        }
        (span, region, true)
    }

    /// The span of the node at `path`: its key for a mapping entry, its line for a list
    /// item. Falls back to the deepest part of the path that was found.
    pub fn span(&self, path: &[Seg<'_>]) -> Span {
        self.walk(path).0
    }

    /// The span of the scalar value at `path` when it is written on one line; otherwise the
    /// span of its key.
    pub fn value_span(&self, path: &[Seg<'_>]) -> Span {
        let (span, region, complete) = self.walk(path);
        if !complete {
            return span;
        }
        match self.content_col(region) {
            Some((i, col)) if i == region.lo || region.hi == i + 1 => {
                let t = self.text(i, col).trim_end();
                let start = self.lines[i].start + col;
                Span::new(start, start + t.len())
            }
            _ => span,
        }
    }

    /// Where the character `c` of the scalar at `path` is written, when its value sits on
    /// one line: the character itself, or the escape of a double-quoted scalar that stands
    /// for it (`"\e"`, `"\x1b"`, `"\u200B"`). Otherwise the span of the value or its key.
    pub fn char_span(&self, path: &[Seg<'_>], c: char) -> Span {
        let value = self.value_span(path);
        let raw = self.src.get(value.start..value.end).unwrap_or("");
        if let Some(i) = raw.find(c) {
            return Span::new(value.start + i, value.start + i + c.len_utf8());
        }
        if raw.starts_with('"') {
            // Each escape from its backslash; a broken one is skipped by its backslash alone.
            let mut from = 1;
            while let Some(k) = raw[from..].find('\\') {
                let i = from + k;
                let escape = yaml_escape(&raw[i + 1..]);
                if let Some((len, Some(d))) = escape {
                    if d == c {
                        return Span::new(value.start + i, value.start + i + 1 + len);
                    }
                }
                from = i + 1 + escape.map_or(0, |(len, _)| len);
            }
        }
        value
    }
}

/// A YAML double-quoted escape (the text after its `\\`): how many bytes it takes, and the
/// character it stands for (`None` for a line break folded away).
fn yaml_escape(after: &str) -> Option<(usize, Option<char>)> {
    let e = after.chars().next()?;
    let simple = match e {
        '0' => '\0',
        'a' => '\u{7}',
        'b' => '\u{8}',
        't' | '\t' => '\t',
        'n' => '\n',
        'v' => '\u{b}',
        'f' => '\u{c}',
        'r' => '\r',
        'e' => '\u{1b}',
        ' ' | '"' | '/' | '\\' => e,
        'N' => '\u{85}',
        '_' => '\u{a0}',
        'L' => '\u{2028}',
        'P' => '\u{2029}',
        'x' | 'u' | 'U' => {
            let digits = match e {
                'x' => 2,
                'u' => 4,
                _ => 8,
            };
            let hex = after.get(1..1 + digits)?;
            let code = u32::from_str_radix(hex, 16).ok()?;
            return Some((1 + digits, char::from_u32(code)));
        }
        _ => return Some((e.len_utf8(), None)),
    };
    Some((1, Some(simple)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "name: x\ngantry:\n  safe_z: 120\n  axes:\n    X: {min: 0, max: 300}\nsteps:\n  - step: one\n    do:\n      - detect\n      - load: a\n        into: bucket any\n  - step: two\n    do: [home]\nlist:\n- a\n- b\n";

    fn at(s: &str, span: Span) -> &str {
        &s[span.start..span.end]
    }

    #[test]
    fn finds_nested_keys() {
        let y = YamlIndex::new(DOC);
        assert_eq!(
            at(DOC, y.span(&[Seg::Key("gantry"), Seg::Key("safe_z")])),
            "safe_z"
        );
        assert_eq!(
            at(DOC, y.value_span(&[Seg::Key("gantry"), Seg::Key("safe_z")])),
            "120"
        );
        assert_eq!(
            at(
                DOC,
                y.span(&[Seg::Key("gantry"), Seg::Key("axes"), Seg::Key("X")])
            ),
            "X"
        );
    }

    #[test]
    fn finds_list_items() {
        let y = YamlIndex::new(DOC);
        let p = [
            Seg::Key("steps"),
            Seg::Index(0),
            Seg::Key("do"),
            Seg::Index(1),
        ];
        assert_eq!(at(DOC, y.span(&p)), "- load: a");
        let p = [
            Seg::Key("steps"),
            Seg::Index(0),
            Seg::Key("do"),
            Seg::Index(1),
            Seg::Key("into"),
        ];
        assert_eq!(at(DOC, y.value_span(&p)), "bucket any");
        let p = [Seg::Key("steps"), Seg::Index(1), Seg::Key("step")];
        assert_eq!(at(DOC, y.value_span(&p)), "two");
        assert_eq!(at(DOC, y.span(&[Seg::Key("list"), Seg::Index(1)])), "- b");
    }

    #[test]
    fn falls_back_to_the_deepest_match() {
        let y = YamlIndex::new(DOC);
        let p = [
            Seg::Key("steps"),
            Seg::Index(1),
            Seg::Key("do"),
            Seg::Index(0),
        ];
        assert_eq!(at(DOC, y.span(&p)), "do");
        assert_eq!(y.span(&[Seg::Key("nope")]), Span::new(0, 0));
    }

    #[test]
    fn finds_a_character_or_the_escape_that_stands_for_it() {
        let doc = "a: \"x\\\\e\\e]0\"\nb: \"\\u200Bz\\x1B\"\nc: pla\u{200B}in\nd: \"\\U0001F600\"\ne: 'none'\n";
        let y = YamlIndex::new(doc);
        let k = |key| [Seg::Key(key)];
        // `\\e` is a backslash and an `e`; the escape is the second one.
        assert_eq!(at(doc, y.char_span(&k("a"), '\u{1b}')), "\\e");
        assert_eq!(y.char_span(&k("a"), '\u{1b}').start, 8);
        assert_eq!(at(doc, y.char_span(&k("b"), '\u{200b}')), "\\u200B");
        assert_eq!(at(doc, y.char_span(&k("b"), '\u{1b}')), "\\x1B");
        assert_eq!(at(doc, y.char_span(&k("c"), '\u{200b}')), "\u{200b}");
        assert_eq!(at(doc, y.char_span(&k("d"), '😀')), "\\U0001F600");
        // Not there: the whole value.
        assert_eq!(at(doc, y.char_span(&k("e"), '\u{1b}')), "'none'");
    }
}
