//! Stage 1: text to syntax tree. Two front ends, one tree: the labrun language (`.proto`,
//! a pest grammar) and the same protocol written as YAML. No I/O; never panics.

pub mod ast;
pub(crate) mod chars;
mod proto;
mod yaml;

pub(crate) use chars::invisible;
pub use proto::parse_proto;
pub(crate) use proto::Rule;
pub use yaml::parse_yaml;

use miette::Severity;

use crate::diag::{Code, StageError};
use crate::span::Span;

/// The largest protocol accepted, in bytes. A 10,000-step protocol is about 300 kB.
pub const MAX_SOURCE_BYTES: usize = 4 * 1024 * 1024;
/// The deepest nesting of `{` blocks accepted (the protocol block counts as one).
pub const MAX_DEPTH: usize = 32;
/// The longest name (of a tube, a constant, a rack), in characters.
pub const MAX_NAME: usize = 64;
/// The longest string (a protocol or step name, a pause message), in characters. The
/// firmware shows 160 characters of a message; this only bounds what is carried around.
pub const MAX_STRING: usize = 1000;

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
    /// A string that holds a line break or another control character.
    Control,
    /// An invisible or direction-changing character anywhere in the file.
    Invisible,
    /// A non-ASCII character in a name that looks like an ASCII one.
    Confusable,
    /// Any other non-ASCII character in a name, keyword or number.
    NonAscii,
    /// A name or string longer than [`MAX_NAME`] or [`MAX_STRING`].
    TooLong,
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
            SyntaxCode::Control => "labrun::syntax::control",
            SyntaxCode::Invisible => "labrun::syntax::invisible",
            SyntaxCode::Confusable => "labrun::syntax::confusable",
            SyntaxCode::NonAscii => "labrun::syntax::non_ascii",
            SyntaxCode::TooLong => "labrun::syntax::too_long",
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
/// UTF-8 (UTF-16 named as such), binary, a carriage return that ends no line, or an
/// invisible or direction-changing character. On refusal the returned text is still safe
/// to show (lossy UTF-8).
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
        Ok(text) => (text.to_owned(), check_text(text)),
        Err(e) => {
            let at = e.valid_up_to();
            let bad_len = e.error_len().unwrap_or(1);
            let utf16 = bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]);
            // A UTF-16 file is shown as the text it holds, so that the reader recognises it.
            let text = match utf16 {
                true => {
                    let le = bytes[0] == 0xFF;
                    let units = bytes.chunks_exact(2).map(|p| {
                        let pair = [p[0], p[1]];
                        if le {
                            u16::from_le_bytes(pair)
                        } else {
                            u16::from_be_bytes(pair)
                        }
                    });
                    char::decode_utf16(units)
                        .map(|c| c.unwrap_or(char::REPLACEMENT_CHARACTER))
                        .collect()
                }
                false => String::from_utf8_lossy(bytes).into_owned(),
            };
            let at = if utf16 { 0 } else { at };
            let (message, help) = if utf16 {
                (
                    "the file is UTF-16 (it starts with a UTF-16 byte-order mark), not UTF-8"
                        .to_owned(),
                    "save the protocol as UTF-8 text (in most editors: \"Save with encoding\" → UTF-8)",
                )
            } else {
                (
                    format!("the file is not valid UTF-8 (byte {at}, {bad_len} bad byte(s))"),
                    "save the protocol as UTF-8 text",
                )
            };
            let err = SyntaxError::new(
                SyntaxCode::Encoding,
                Span::new(at, at + 3.min(text.len() - at)),
                message,
            )
            .label(if utf16 {
                "UTF-16 byte-order mark"
            } else {
                "invalid UTF-8 here"
            })
            .help(help);
            (text, Some(err))
        }
    }
}

/// The first character of a decoded text that no protocol may hold.
fn check_text(text: &str) -> Option<SyntaxError> {
    let mut prev = None;
    let mut chars = text.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        if c.is_control() && !matches!(c, '\n' | '\r' | '\t') {
            return Some(
                SyntaxError::new(
                    SyntaxCode::Encoding,
                    Span::new(i, i + c.len_utf8()),
                    format!(
                        "the file holds a control character (U+{:04X}); is it binary?",
                        c as u32
                    ),
                )
                .label("here")
                .help("a protocol is plain UTF-8 text"),
            );
        }
        if c == '\r' && chars.peek().is_none_or(|&(_, n)| n != '\n') {
            return Some(
                SyntaxError::new(
                    SyntaxCode::Encoding,
                    Span::new(i, i + 1),
                    if text.contains('\n') {
                        "a carriage return (CR) that is not part of a CRLF line end"
                    } else {
                        "the file ends its lines with a carriage return (CR) alone"
                    },
                )
                .label("lone CR")
                .help(
                    "end lines with LF or CRLF; an editor may show a lone CR as a line break, \
                     but labrun does not, so the text after it would belong to the line before \
                     (a comment would swallow it)",
                ),
            );
        }
        // A byte-order mark is allowed as the first character only.
        if !(i == 0 && c == '\u{FEFF}') {
            if let Some(what) = chars::invisible(c, prev) {
                return Some(chars::invisible_error(c, what, i));
            }
        }
        prev = Some(c);
    }
    None
}

/// Refuses nesting deeper than [`MAX_DEPTH`] before the recursive parser sees it, so that
/// 10,000 nested braces give a diagnostic instead of a stack overflow.
fn check_depth(text: &str) -> Result<(), SyntaxError> {
    let mut depth = 0usize;
    for (i, c, region) in chars::regions(text) {
        if region != chars::Region::Code {
            continue;
        }
        match c {
            '{' => {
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
            '}' => depth = depth.saturating_sub(1),
            _ => {}
        }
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
