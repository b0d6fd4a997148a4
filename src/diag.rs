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
        NamedSource::new(self.name.clone(), self.text.clone()).with_language("labrun")
    }
}

struct Entry {
    report: miette::Report,
    severity: Severity,
    order: (usize, usize),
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
        for p in problems {
            let severity = p.code.severity();
            let order = (source_no, p.span.start);
            let report = miette::Report::new(p).with_source_code(source.named());
            self.entries.push(Entry {
                report,
                severity,
                order,
            });
        }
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

/// Edit distance, for "did you mean" help.
pub fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let cost = usize::from(ca != *cb);
            cur[j + 1] = (prev[j] + cost).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The closest of `candidates` to `word`, if it is close enough to be a likely typo.
pub fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (levenshtein(&word.to_lowercase(), &c.to_lowercase()), c))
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
        assert_eq!(levenshtein("lysate", "lysate"), 0);
        assert_eq!(levenshtein("lysat", "lysate"), 1);
        assert_eq!(levenshtein("balnce", "balance"), 1);
        assert_eq!(closest("lysat", ["balance", "lysate"]), Some("lysate"));
        assert_eq!(closest("zzz", ["balance", "lysate"]), None);
    }
}
