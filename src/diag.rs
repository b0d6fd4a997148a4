//! The shape every stage's error shares, and the collection the driver reports.
//!
//! Each stage has its own error type, `StageError<ItsCode>`: the code enum says which check
//! fired, its `labrun::…` name and whether it is an error or a warning. The error itself holds
//! no source text; the driver attaches the source it came from when it builds a [`Diagnostics`].

use std::fmt;
use std::sync::Arc;

use miette::{
    Diagnostic, GraphicalReportHandler, GraphicalTheme, LabeledSpan, NamedSource, Severity,
};

use crate::span::Span;

/// A stage's diagnostic codes.
pub trait Code: Copy + fmt::Debug + Send + Sync + 'static {
    /// The stable name, `labrun::<stage>::<check>`.
    fn name(self) -> &'static str;
    fn severity(self) -> Severity {
        Severity::Error
    }
}

/// One problem found by a stage: a code, a message, a labelled span and help.
#[derive(Debug, Clone)]
pub struct StageError<C: Code> {
    pub code: C,
    pub message: String,
    pub span: Span,
    pub label: String,
    pub help: Option<String>,
    /// Further labelled places (e.g. where a tube was loaded the first time).
    pub related: Vec<(Span, String)>,
}

impl<C: Code> StageError<C> {
    pub fn new(code: C, span: Span, message: impl Into<String>) -> Self {
        StageError {
            code,
            message: message.into(),
            span,
            label: String::new(),
            help: None,
            related: Vec::new(),
        }
    }

    pub fn label(mut self, label: impl Into<String>) -> Self {
        self.label = label.into();
        self
    }

    pub fn help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    pub fn related(mut self, span: Span, label: impl Into<String>) -> Self {
        self.related.push((span, label.into()));
        self
    }

    /// The same problem in a text that starts `offset` bytes into the file.
    pub fn shifted(mut self, offset: usize) -> Self {
        self.span = self.span.shifted(offset);
        for (span, _) in &mut self.related {
            *span = span.shifted(offset);
        }
        self
    }

    pub fn is_error(&self) -> bool {
        self.code.severity() == Severity::Error
    }
}

impl<C: Code> fmt::Display for StageError<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl<C: Code> std::error::Error for StageError<C> {}

impl<C: Code> Diagnostic for StageError<C> {
    fn code<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        Some(Box::new(self.code.name()))
    }

    fn severity(&self) -> Option<Severity> {
        Some(self.code.severity())
    }

    fn help<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        self.help
            .as_ref()
            .map(|h| Box::new(h) as Box<dyn fmt::Display>)
    }

    fn labels(&self) -> Option<Box<dyn Iterator<Item = LabeledSpan> + '_>> {
        let label = (!self.label.is_empty()).then(|| self.label.clone());
        let primary = LabeledSpan::new_primary_with_span(label, self.span);
        let related = self
            .related
            .iter()
            .map(|(span, text)| LabeledSpan::new_with_span(Some(text.clone()), *span));
        Some(Box::new(std::iter::once(primary).chain(related)))
    }
}

/// A source text with the name it is reported under.
#[derive(Debug, Clone)]
pub struct Source {
    pub name: String,
    pub text: Arc<str>,
}

impl Source {
    pub fn new(name: impl Into<String>, text: impl Into<Arc<str>>) -> Self {
        Source {
            name: name.into(),
            text: text.into(),
        }
    }

    fn named(&self) -> NamedSource<Arc<str>> {
        NamedSource::new(shown(&self.name, MAX_SHOWN_TEXT), self.text.clone())
            .with_language("labrun")
    }
}

struct Entry {
    report: miette::Report,
    severity: Severity,
    order: (usize, usize),
    code: &'static str,
    /// The problem's spans in its source (the report may show them in a display copy).
    spans: Vec<Span>,
    source_len: usize,
}

/// One problem as a caller can inspect it: its code, whether it is an error, and the spans
/// it labels in the source it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub code: &'static str,
    pub is_error: bool,
    pub spans: Vec<Span>,
    /// The length of the source the spans point into.
    pub source_len: usize,
    /// Which of the inputs the spans point into, in the order they were added (a protocol's
    /// own text is the first; a machine file it names comes after it).
    pub source: usize,
    /// What is wrong, in one sentence.
    pub message: String,
    /// How to mend it, where labrun knows.
    pub help: Option<String>,
    /// The problem as [`Diagnostics::render`] draws it, without the closing count.
    pub rendered: String,
}

impl Problem {
    /// Where the problem starts in `text` (the source its spans point into), as a line and
    /// a column in characters, both from 1; `None` when `text` is not that source.
    pub fn line_col(&self, text: &str) -> Option<(usize, usize)> {
        let at = self.spans.first()?.start;
        if text.len() != self.source_len || !text.is_char_boundary(at.min(text.len())) {
            return None;
        }
        let before = &text[..at.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let start = before.rfind('\n').map_or(0, |i| i + 1);
        Some((line, before[start..].chars().count() + 1))
    }
}

/// Every problem found in one input, errors and warnings kept apart.
#[derive(Default)]
pub struct Diagnostics {
    entries: Vec<Entry>,
    sources: usize,
}

impl fmt::Debug for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Diagnostics")
            .field("errors", &self.error_count())
            .field("warnings", &self.warning_count())
            .field("codes", &self.codes())
            .finish()
    }
}

impl Diagnostics {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds problems found in `source`; they are reported in source order.
    pub fn extend<C: Code>(
        &mut self,
        source: &Source,
        problems: impl IntoIterator<Item = StageError<C>>,
    ) {
        let source_no = self.sources;
        self.sources += 1;
        // A source with lines too long to show or characters that must not reach a
        // terminal is shown through a display copy made for each problem.
        let lines = display::needed(&source.text).then(|| display::line_starts(&source.text));
        for mut p in problems {
            let severity = p.code.severity();
            let order = (source_no, p.span.start);
            let spans: Vec<Span> = std::iter::once(p.span)
                .chain(p.related.iter().map(|(s, _)| *s))
                .collect();
            p.message = shown(&p.message, MAX_SHOWN_TEXT);
            p.label = shown(&p.label, MAX_SHOWN_TEXT);
            p.help = p.help.map(|h| shown(&h, MAX_SHOWN_TEXT));
            for (_, label) in &mut p.related {
                *label = shown(label, MAX_SHOWN_TEXT);
            }
            let code = p.code.name();
            let report = match &lines {
                None => miette::Report::new(p).with_source_code(source.named()),
                Some(lines) => {
                    let (text, map) = display::copy(&source.text, lines, &spans);
                    let column = p.span.start - lines[map.line(p.span.start)];
                    p.span = map.span(p.span);
                    for (span, _) in &mut p.related {
                        *span = map.span(*span);
                    }
                    let copy = display::Copy {
                        text,
                        primary: p.span.start,
                        column,
                    };
                    let named = NamedSource::new(shown(&source.name, MAX_SHOWN_TEXT), copy)
                        .with_language("labrun");
                    miette::Report::new(p).with_source_code(named)
                }
            };
            self.entries.push(Entry {
                report,
                severity,
                order,
                code,
                spans,
                source_len: source.text.len(),
            });
        }
    }

    /// Every problem, errors first, each group in source order (as [`Self::codes`]),
    /// rendered in `style`.
    pub fn problems_rendered(&self, style: Style) -> Vec<Problem> {
        let handler = style.handler();
        self.sorted()
            .iter()
            .map(|e| {
                let mut rendered = String::new();
                // Rendering into a String cannot fail.
                let _ = handler.render_report(&mut rendered, e.report.as_ref());
                Problem {
                    code: e.code,
                    is_error: e.severity == Severity::Error,
                    spans: e.spans.clone(),
                    source_len: e.source_len,
                    source: e.order.0,
                    message: e.report.to_string(),
                    help: e.report.help().map(|h| h.to_string()),
                    rendered,
                }
            })
            .collect()
    }

    /// [`Self::problems_rendered`], plain at 100 columns.
    pub fn problems(&self) -> Vec<Problem> {
        self.problems_rendered(Style::Plain { width: 100 })
    }

    pub fn push<C: Code>(&mut self, source: &Source, problem: StageError<C>) {
        self.extend(source, [problem]);
    }

    /// Adds every entry of `other`, after this one's.
    pub fn append(&mut self, other: Diagnostics) {
        let base = self.sources;
        self.sources += other.sources;
        self.entries.extend(other.entries.into_iter().map(|mut e| {
            e.order.0 += base;
            e
        }));
    }

    pub fn error_count(&self) -> usize {
        self.entries
            .iter()
            .filter(|e| e.severity == Severity::Error)
            .count()
    }

    pub fn warning_count(&self) -> usize {
        self.entries.len() - self.error_count()
    }

    pub fn has_errors(&self) -> bool {
        self.error_count() > 0
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The codes, errors first, each group in source order.
    pub fn codes(&self) -> Vec<String> {
        self.sorted()
            .iter()
            .filter_map(|e| e.report.code().map(|c| c.to_string()))
            .collect()
    }

    fn sorted(&self) -> Vec<&Entry> {
        let mut v: Vec<&Entry> = self.entries.iter().collect();
        v.sort_by_key(|e| (e.severity != Severity::Error, e.order));
        v
    }

    /// Renders errors first, then warnings, then a one-line count.
    pub fn render(&self, style: Style) -> String {
        let handler = style.handler();
        let mut out = String::new();
        for e in self.sorted() {
            // Rendering into a String cannot fail.
            let _ = handler.render_report(&mut out, e.report.as_ref());
        }
        if !self.entries.is_empty() {
            out.push_str(&self.summary());
            out.push('\n');
        }
        out
    }

    /// "2 errors, 1 warning".
    pub fn summary(&self) -> String {
        let plural = |n: usize, word: &str| format!("{n} {word}{}", if n == 1 { "" } else { "s" });
        format!(
            "{}, {}",
            plural(self.error_count(), "error"),
            plural(self.warning_count(), "warning")
        )
    }
}

/// How diagnostics are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Colour and Unicode, for a terminal.
    Graphical { width: usize },
    /// No colour, for files, pipes, NO_COLOR and snapshots.
    Plain { width: usize },
}

impl Style {
    fn handler(self) -> GraphicalReportHandler {
        let (theme, width) = match self {
            Style::Graphical { width } => (GraphicalTheme::unicode(), width),
            Style::Plain { width } => (GraphicalTheme::unicode_nocolor(), width),
        };
        GraphicalReportHandler::new_themed(theme)
            .with_width(width)
            .with_links(false)
            .without_syntax_highlighting()
    }
}

/// The longest message, label, help or file name shown; the rest is cut with `…`.
const MAX_SHOWN_TEXT: usize = 400;

/// Text as it may be shown on a terminal: a control character (other than a line break or
/// tab) or an invisible one is written `<U+XXXX>`, and the text is cut at `max` characters.
pub fn shown(text: &str, max: usize) -> String {
    let mut out = String::with_capacity(text.len().min(max.saturating_add(8)));
    let mut prev = None;
    for (n, c) in text.chars().enumerate() {
        if n == max {
            out.push('…');
            break;
        }
        if c != '\n' && (c == '\r' || display::escaped(c, prev)) {
            out.push_str(&format!("<U+{:04X}>", c as u32));
        } else {
            out.push(c);
        }
        prev = Some(c);
    }
    out
}

/// The display copy of a source: what miette is given to draw a problem's lines, so that a
/// line of a megabyte or a right-to-left override cannot reach the terminal as it is.
mod display {
    use miette::{MietteError, MietteSpanContents, SourceCode, SourceSpan, SpanContents};

    use crate::span::Span;

    /// Lines longer than this (in characters) are shown as a window around their label.
    pub const MAX_LINE: usize = 160;
    /// Lines shown above and below the labelled ones (miette shows one).
    const CONTEXT: usize = 2;

    /// Whether a character is shown as `<U+XXXX>`: a control character other than a tab or a
    /// line end, or an invisible or direction-changing one.
    pub fn escaped(c: char, prev: Option<char>) -> bool {
        (c.is_control() && !matches!(c, '\t' | '\n' | '\r'))
            || crate::syntax::invisible(c, prev).is_some()
    }

    /// Whether a text needs a display copy: a character to escape, a lone CR, or a long line.
    pub fn needed(text: &str) -> bool {
        let mut prev = None;
        let mut line = 0usize;
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            if escaped(c, prev) || (c == '\r' && chars.peek() != Some(&'\n')) {
                return true;
            }
            line = if c == '\n' { 0 } else { line + 1 };
            if line > MAX_LINE {
                return true;
            }
            prev = Some(c);
        }
        false
    }

    /// The byte offset where each line starts.
    pub fn line_starts(text: &str) -> Vec<usize> {
        std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect()
    }

    /// How one line of the source is shown.
    #[derive(Clone, Copy, Default)]
    struct Shown {
        /// Where the line starts in the copy.
        out: usize,
        /// The part of the line shown, as byte offsets into the source.
        from: usize,
        to: usize,
        /// Whether `…` stands before it.
        cut: bool,
    }

    /// Maps offsets in the source to offsets in its display copy.
    pub struct Map<'a> {
        text: &'a str,
        lines: &'a [usize],
        shown: Vec<Option<Shown>>,
        out_starts: Vec<usize>,
    }

    /// A display copy as miette reads it. The header's `line:column` is the one of the
    /// problem in the source, not in the copy (where a long line starts later and escapes
    /// are wider than what they stand for).
    pub struct Copy {
        pub text: String,
        /// Where the problem's primary span starts in the copy.
        pub primary: usize,
        /// Its column in the source, in bytes from the start of its line, as miette counts.
        pub column: usize,
    }

    impl SourceCode for Copy {
        fn read_span<'a>(
            &'a self,
            span: &SourceSpan,
            before: usize,
            after: usize,
        ) -> Result<Box<dyn SpanContents<'a> + 'a>, MietteError> {
            let inner = self.text.read_span(span, before, after)?;
            if before == 0 && after == 0 && span.offset() == self.primary {
                return Ok(Box::new(MietteSpanContents::new(
                    inner.data(),
                    *inner.span(),
                    inner.line(),
                    self.column,
                    inner.line_count(),
                )));
            }
            Ok(inner)
        }
    }

    impl Map<'_> {
        /// The line `o` is on.
        pub fn line(&self, o: usize) -> usize {
            let o = o.min(self.text.len());
            self.lines.partition_point(|&s| s <= o).saturating_sub(1)
        }

        pub fn offset(&self, o: usize) -> usize {
            let o = floor_boundary(self.text, o);
            let l = self.line(o);
            let Some(sh) = self.shown.get(l).copied().flatten() else {
                return self.out_starts.get(l).copied().unwrap_or(0);
            };
            if o < sh.from {
                return sh.out;
            }
            let prefix = if sh.cut { '…'.len_utf8() } else { 0 };
            let end = o.min(sh.to);
            let mut prev = self.text[..sh.from].chars().next_back();
            let mut n = sh.out + prefix;
            for c in self.text[sh.from..end].chars() {
                n += width(c, prev);
                prev = Some(c);
            }
            n
        }

        pub fn span(&self, s: Span) -> Span {
            let start = self.offset(s.start);
            Span::new(start, self.offset(s.end).max(start))
        }
    }

    /// `o`, clamped to the text and moved back to the start of the character it is in.
    fn floor_boundary(text: &str, o: usize) -> usize {
        let mut o = o.min(text.len());
        while !text.is_char_boundary(o) {
            o -= 1;
        }
        o
    }

    fn width(c: char, prev: Option<char>) -> usize {
        if escaped(c, prev) || c == '\r' {
            format!("<U+{:04X}>", c as u32).len()
        } else {
            c.len_utf8()
        }
    }

    /// The display copy for a problem with these spans, and the map into it. Lines far from
    /// every span are left empty (so that line numbers stay right), long lines are cut to a
    /// window around the first span on them, and characters to escape are written out.
    pub fn copy<'a>(text: &'a str, lines: &'a [usize], spans: &[Span]) -> (String, Map<'a>) {
        let line_of = |o: usize| {
            lines
                .partition_point(|&s| s <= o.min(text.len()))
                .saturating_sub(1)
        };
        let lo = spans.iter().map(|s| line_of(s.start)).min().unwrap_or(0);
        let hi = spans.iter().map(|s| line_of(s.end)).max().unwrap_or(0);
        let (lo, hi) = (lo.saturating_sub(CONTEXT), hi + CONTEXT);
        let mut out = String::new();
        let mut shown = vec![None; lines.len()];
        let mut out_starts = Vec::with_capacity(lines.len());
        for (l, &start) in lines.iter().enumerate() {
            let end = lines.get(l + 1).map_or(text.len(), |&n| n - 1);
            let line = text[start..end]
                .strip_suffix('\r')
                .unwrap_or(&text[start..end]);
            out_starts.push(out.len());
            if l >= lo && l <= hi {
                let anchor = spans
                    .iter()
                    .map(|s| floor_boundary(text, s.start))
                    .filter(|&o| o >= start && o <= end)
                    .min()
                    .unwrap_or(start);
                let (from, to) = window(line, start, anchor);
                let sh = Shown {
                    out: out.len(),
                    from,
                    to,
                    cut: from > start,
                };
                if sh.cut {
                    out.push('…');
                }
                let mut prev = text[..from].chars().next_back();
                for c in text[from..to].chars() {
                    if escaped(c, prev) || c == '\r' {
                        out.push_str(&format!("<U+{:04X}>", c as u32));
                    } else {
                        out.push(c);
                    }
                    prev = Some(c);
                }
                if to < start + line.len() {
                    out.push('…');
                }
                shown[l] = Some(sh);
            }
            if l + 1 < lines.len() {
                out.push('\n');
            }
        }
        (
            out,
            Map {
                text,
                lines,
                shown,
                out_starts,
            },
        )
    }

    /// The byte range of `line` (which starts at `start` in the source) to show: all of it,
    /// or [`MAX_LINE`] characters from a little before `anchor`.
    fn window(line: &str, start: usize, anchor: usize) -> (usize, usize) {
        if line.chars().count() <= MAX_LINE {
            return (start, start + line.len());
        }
        let at = anchor.saturating_sub(start).min(line.len());
        let before = line[..at].chars().count().saturating_sub(MAX_LINE / 4);
        let from = line
            .char_indices()
            .nth(before)
            .map_or(line.len(), |(i, _)| i);
        let to = line[from..]
            .char_indices()
            .nth(MAX_LINE)
            .map_or(line.len(), |(i, _)| from + i);
        (start + from, start + to)
    }
}

/// The closest of `candidates` to `word`, if it is close enough to be a likely typo.
pub fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    /// Longer words are not typos of anything labrun knows (and the distance is quadratic).
    const LONGEST: usize = 64;
    let len = word.chars().count();
    if len > LONGEST {
        return None;
    }
    let limit = (len / 3).max(1);
    candidates
        .into_iter()
        .filter(|c| c.chars().count().abs_diff(len) <= limit)
        .map(|c| {
            (
                // Two letters swapped (`laod`, `tueb`) count as one edit, as a typist makes
                // them.
                strsim::osa_distance(&word.to_lowercase(), &c.to_lowercase()),
                c,
            )
        })
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// ", did you mean `x`?" or nothing.
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    closest(word, candidates).map(|c| format!("did you mean `{c}`?"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance() {
        assert_eq!(closest("lysate", ["balance", "lysate"]), Some("lysate"));
        assert_eq!(closest("Balnce", ["balance", "lysate"]), Some("balance"));
        assert_eq!(closest("lysat", ["balance", "lysate"]), Some("lysate"));
        assert_eq!(closest("zzz", ["balance", "lysate"]), None);
        assert_eq!(closest("laod", ["load", "unload"]), Some("load"));
        assert_eq!(closest("tueb", ["tube", "step"]), Some("tube"));
    }
}
