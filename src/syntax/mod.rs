//! Stage 1: text to syntax tree. Two front ends, one tree: the labrun language (`.proto`,
//! a pest grammar) and the same protocol written as YAML. No I/O; never panics.

pub mod ast;
mod proto;
mod yaml;

pub use proto::{parse_proto, ProtoParser, Rule};
pub use yaml::parse_yaml;

use miette::Severity;

use crate::diag::{Code, StageError};
use crate::span::Span;

/// The largest protocol accepted, in bytes. A 10,000-step protocol is about 300 kB.
pub const MAX_SOURCE_BYTES: usize = 4 * 1024 * 1024;
/// The deepest nesting of `{` blocks accepted (the protocol block counts as one).
pub const MAX_DEPTH: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SyntaxCode {
    /// The text does not follow the grammar.
    Parse,
    /// Not UTF-8, or holds NUL or other control bytes.
    Encoding,
    /// Larger than [`MAX_SOURCE_BYTES`].
    TooLarge,
    /// Nested deeper than [`MAX_DEPTH`].
    TooDeep,
    /// A number that does not fit (overflow, infinity).
    Number,
    /// A bad escape in a string.
    Escape,
    /// The YAML itself is malformed.
    Yaml,
    /// A YAML key the schema does not have.
    YamlKey,
    /// A YAML value of the wrong type or form.
    YamlValue,
}

impl Code for SyntaxCode {
    fn name(self) -> &'static str {
        match self {
            SyntaxCode::Parse => "labrun::syntax::parse",
            SyntaxCode::Encoding => "labrun::syntax::encoding",
            SyntaxCode::TooLarge => "labrun::syntax::too_large",
            SyntaxCode::TooDeep => "labrun::syntax::too_deep",
            SyntaxCode::Number => "labrun::syntax::number",
            SyntaxCode::Escape => "labrun::syntax::escape",
            SyntaxCode::Yaml => "labrun::syntax::yaml",
            SyntaxCode::YamlKey => "labrun::syntax::yaml_key",
            SyntaxCode::YamlValue => "labrun::syntax::yaml_value",
        }
    }

    fn severity(self) -> Severity {
        Severity::Error
    }
}

pub type SyntaxError = StageError<SyntaxCode>;

/// Which front end reads a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Proto,
    Yaml,
}

impl Format {
    /// `.yaml` and `.yml` are YAML; everything else is the labrun language.
    pub fn from_path(path: &str) -> Format {
        let lower = path.to_ascii_lowercase();
        if lower.ends_with(".yaml") || lower.ends_with(".yml") {
            Format::Yaml
        } else {
            Format::Proto
        }
    }
}

/// Decodes raw bytes into source text, refusing what no protocol can be: too large, not
/// UTF-8, binary. On refusal the returned text is still safe to show (lossy UTF-8).
pub fn decode(bytes: &[u8]) -> (String, Option<SyntaxError>) {
    if bytes.len() > MAX_SOURCE_BYTES {
        let shown = String::from_utf8_lossy(&bytes[..256.min(bytes.len())]).into_owned();
        let err = SyntaxError::new(
            SyntaxCode::TooLarge,
            Span::new(0, 0),
            format!(
                "the file is {:.1} MiB; protocols are limited to {} MiB",
                bytes.len() as f64 / (1024.0 * 1024.0),
                MAX_SOURCE_BYTES / (1024 * 1024)
            ),
        )
        .label("this file")
        .help("split the protocol, or use `repeat` for repeated steps");
        return (shown, Some(err));
    }
    match std::str::from_utf8(bytes) {
        Ok(text) => {
            let err = text
                .char_indices()
                .find(|(_, c)| c.is_control() && !matches!(c, '\n' | '\r' | '\t'))
                .map(|(i, c)| {
                    SyntaxError::new(
                        SyntaxCode::Encoding,
                        Span::new(i, i + c.len_utf8()),
                        format!(
                            "the file holds a control character (U+{:04X}); is it binary?",
                            c as u32
                        ),
                    )
                    .label("here")
                    .help("a protocol is plain UTF-8 text")
                });
            (text.to_owned(), err)
        }
        Err(e) => {
            let at = e.valid_up_to();
            let text = String::from_utf8_lossy(bytes).into_owned();
            let bad_len = e.error_len().unwrap_or(1);
            let err = SyntaxError::new(
                SyntaxCode::Encoding,
                Span::new(at, at + 3.min(text.len() - at)),
                format!("the file is not valid UTF-8 (byte {at}, {bad_len} bad byte(s))"),
            )
            .label("invalid UTF-8 here")
            .help("save the protocol as UTF-8 text");
            (text, Some(err))
        }
    }
}

/// Refuses nesting deeper than [`MAX_DEPTH`] before the recursive parser sees it, so that
/// 10,000 nested braces give a diagnostic instead of a stack overflow.
fn check_depth(text: &str) -> Result<(), SyntaxError> {
    let bytes = text.as_bytes();
    let mut depth = 0usize;
    let mut i = 0;
    let mut in_string = false;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            match b {
                b'\\' => i += 1,
                b'"' | b'\n' => in_string = false,
                _ => {}
            }
        } else {
            match b {
                b'"' => in_string = true,
                b'#' => {
                    while i < bytes.len() && bytes[i] != b'\n' {
                        i += 1;
                    }
                }
                b'{' => {
                    depth += 1;
                    if depth > MAX_DEPTH {
                        return Err(SyntaxError::new(
                            SyntaxCode::TooDeep,
                            Span::new(i, i + 1),
                            format!("blocks are nested more than {MAX_DEPTH} deep"),
                        )
                        .label("too deep")
                        .help("flatten the nested `repeat` blocks: `repeat 4 { repeat 5 { … } }` is `repeat 20 { … }`"));
                    }
                }
                b'}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        i += 1;
    }
    Ok(())
}

/// Parses a source text in the given format.
pub fn parse(text: &str, format: Format) -> Result<ast::Protocol, Vec<SyntaxError>> {
    match format {
        Format::Proto => parse_proto(text),
        Format::Yaml => parse_yaml(text),
    }
}
