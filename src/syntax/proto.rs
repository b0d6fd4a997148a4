//! The `.proto` front end: the pest grammar in `grammar/labrun.pest`, and the walk from its
//! parse tree to the syntax tree.

use pest::iterators::{Pair, Pairs};
use pest::Parser;
use pest_derive::Parser;

use super::ast::*;
use super::{chars, check_depth, SyntaxCode, SyntaxError, MAX_STRING};
use crate::span::{Span, Spanned};
use crate::units::Unit;

#[derive(Parser)]
#[grammar = "grammar/labrun.pest"]
pub struct ProtoParser;

type Result<T> = std::result::Result<T, SyntaxError>;

/// Parses a whole `.proto` file.
pub fn parse_proto(text: &str) -> std::result::Result<Protocol, Vec<SyntaxError>> {
    check_depth(text).map_err(|e| vec![e])?;
    chars::check_proto(text).map_err(|e| vec![e])?;
    guard_call_limit(text.len());
    let mut pairs = ProtoParser::parse(Rule::file, text)
        .map_err(|e| vec![from_pest(e, text, 0, "the end of the file")])?;
    let file = pairs
        .next()
        .ok_or_else(|| vec![internal(Span::new(0, 0))])?;
    let protocol = first(file.into_inner(), Span::new(0, 0)).map_err(|e| vec![e])?;
    let mut errors = Vec::new();
    let protocol = build_protocol(protocol, &mut errors);
    if errors.is_empty() {
        Ok(protocol)
    } else {
        Err(errors)
    }
}

/// Parses a fragment (a quantity, a location, …) with one of the `yaml_*` entry rules.
/// Spans are shifted by `offset`, the fragment's place in the file.
pub(super) fn parse_fragment<'a>(
    rule: Rule,
    text: &'a str,
    offset: usize,
) -> Result<Pair<'a, Rule>> {
    guard_call_limit(text.len());
    let mut pairs = ProtoParser::parse(rule, text)
        .map_err(|e| from_pest(e, text, offset, "the end of the value"))?;
    let entry = pairs
        .next()
        .ok_or_else(|| internal(Span::new(offset, offset)))?;
    first(entry.into_inner(), Span::new(offset, offset))
}

/// Bounds the parser's work, so that no input can make it run for long.
fn guard_call_limit(len: usize) {
    pest::set_call_limit(std::num::NonZeroUsize::new(
        len.saturating_mul(200).saturating_add(100_000),
    ));
}

fn internal(span: Span) -> SyntaxError {
    SyntaxError::new(
        SyntaxCode::Parse,
        span,
        "the parser met a shape it does not know",
    )
    .label("here")
    .help("this is a bug in labrun; please report it with this file")
}

fn first<'a>(mut pairs: Pairs<'a, Rule>, at: Span) -> Result<Pair<'a, Rule>> {
    pairs.next().ok_or_else(|| internal(at))
}

/// Children that carry meaning (the `{` and `}` rules only help error messages).
fn meaningful(p: &Pair<'_, Rule>) -> bool {
    !matches!(p.as_rule(), Rule::open | Rule::close)
}

type Children<'a> =
    std::iter::Peekable<std::iter::Filter<Pairs<'a, Rule>, fn(&Pair<'a, Rule>) -> bool>>;

/// A reader over a node's children that reports a shape mismatch instead of panicking.
struct Kids<'a> {
    iter: Children<'a>,
    span: Span,
}

impl<'a> Kids<'a> {
    fn of(pair: Pair<'a, Rule>) -> Self {
        let span = Span::from(pair.as_span());
        let keep: fn(&Pair<'a, Rule>) -> bool = meaningful;
        Kids {
            iter: pair.into_inner().filter(keep).peekable(),
            span,
        }
    }

    fn next(&mut self) -> Result<Pair<'a, Rule>> {
        self.iter.next().ok_or_else(|| internal(self.span))
    }

    /// The next child if it is of one of `rules`.
    fn next_if(&mut self, rules: &[Rule]) -> Option<Pair<'a, Rule>> {
        let rule = self.iter.peek()?.as_rule();
        if rules.contains(&rule) {
            self.iter.next()
        } else {
            None
        }
    }

    /// The next child that is not a keyword.
    fn value(&mut self) -> Result<Pair<'a, Rule>> {
        loop {
            let p = self.next()?;
            if !is_keyword(p.as_rule()) {
                return Ok(p);
            }
        }
    }
}

fn is_keyword(rule: Rule) -> bool {
    matches!(
        rule,
        Rule::kw_protocol
            | Rule::kw_machine
            | Rule::kw_let
            | Rule::kw_tube
            | Rule::kw_at
            | Rule::kw_color
            | Rule::kw_colour
            | Rule::kw_step
            | Rule::kw_repeat
            | Rule::kw_detect
            | Rule::kw_home
            | Rule::kw_load
            | Rule::kw_into
            | Rule::kw_unload
            | Rule::kw_to
            | Rule::kw_spin
            | Rule::kw_for
            | Rule::kw_wait
            | Rule::kw_pause
            | Rule::kw_fill
            | Rule::kw_place
            | Rule::kw_bucket
            | Rule::kw_any
            | Rule::kw_opposite
    )
}

fn build_protocol(pair: Pair<'_, Rule>, errors: &mut Vec<SyntaxError>) -> Protocol {
    let span = Span::from(pair.as_span());
    let mut kids = Kids::of(pair);
    let name = match kids.value().and_then(string) {
        Ok(n) => n,
        Err(e) => {
            errors.push(e);
            Spanned::new(String::new(), span)
        }
    };
    let mut items = Vec::new();
    while let Ok(item) = kids.next() {
        match build_item(item) {
            Ok(i) => items.push(i),
            Err(e) => errors.push(e),
        }
    }
    Protocol { name, items, span }
}

fn build_item(pair: Pair<'_, Rule>) -> Result<Item> {
    let span = Span::from(pair.as_span());
    Ok(match pair.as_rule() {
        Rule::machine_stmt => Item::Machine(string(Kids::of(pair).value()?)?),
        Rule::let_stmt => {
            let mut k = Kids::of(pair);
            let name = new_name(k.value()?)?;
            let value = literal(k.value()?)?;
            Item::Let(Let { name, value, span })
        }
        Rule::tube_stmt => {
            let mut k = Kids::of(pair);
            let name = new_name(k.value()?)?;
            let volume = arg(k.value()?)?;
            let at = match k.next_if(&[Rule::tube_at]) {
                Some(p) => Some(location(Kids::of(p).value()?)?),
                None => None,
            };
            let color = match k.next_if(&[Rule::tube_color]) {
                Some(p) => Some(ident(Kids::of(p).value()?)),
                None => None,
            };
            Item::Tube(Tube {
                name,
                volume,
                at,
                color,
                span,
            })
        }
        Rule::step_block => Item::Step(step(pair)?),
        Rule::repeat_steps => {
            let mut k = Kids::of(pair);
            let count = count(k.value()?)?;
            let mut body = Vec::new();
            while let Ok(p) = k.next() {
                body.push(build_item(p)?);
            }
            Item::Repeat(Repeat { count, body, span })
        }
        _ => return Err(internal(span)),
    })
}

fn step(pair: Pair<'_, Rule>) -> Result<Step> {
    let span = Span::from(pair.as_span());
    let mut k = Kids::of(pair);
    let name = string(k.value()?)?;
    let mut actions = Vec::new();
    while let Ok(p) = k.next() {
        actions.push(action(p)?);
    }
    Ok(Step {
        name,
        actions,
        span,
    })
}

fn action(pair: Pair<'_, Rule>) -> Result<Action> {
    let span = Span::from(pair.as_span());
    let rule = pair.as_rule();
    let mut k = Kids::of(pair);
    let kind = match rule {
        Rule::detect => ActionKind::Detect,
        Rule::home => ActionKind::Home,
        Rule::load => {
            let tube = ident(k.value()?);
            let bucket = bucket_spec(k.value()?)?;
            ActionKind::Load { tube, bucket }
        }
        Rule::unload => {
            let tube = ident(k.value()?);
            let to = match k.value() {
                Ok(p) => Some(location(p)?),
                Err(_) => None,
            };
            ActionKind::Unload { tube, to }
        }
        Rule::spin => {
            let speed = arg(k.value()?)?;
            let duration = arg(k.value()?)?;
            ActionKind::Spin { speed, duration }
        }
        Rule::wait => ActionKind::Wait {
            duration: arg(k.value()?)?,
        },
        Rule::pause => ActionKind::Pause {
            message: string(k.value()?)?,
        },
        Rule::fill => {
            let tube = ident(k.value()?);
            let volume = arg(k.value()?)?;
            ActionKind::Fill { tube, volume }
        }
        Rule::place => {
            let tube = ident(k.value()?);
            let at = location(k.value()?)?;
            ActionKind::Place { tube, at }
        }
        Rule::repeat_actions => {
            let count = count(k.value()?)?;
            let mut body = Vec::new();
            while let Ok(p) = k.next() {
                body.push(action(p)?);
            }
            ActionKind::Repeat(Repeat { count, body, span })
        }
        _ => return Err(internal(span)),
    };
    Ok(Action { kind, span })
}

pub(super) fn ident(pair: Pair<'_, Rule>) -> Ident {
    // `name_ref` wraps an `ident`; both spell the name the same.
    Ident {
        name: pair.as_str().to_owned(),
        span: pair.as_span().into(),
    }
}

/// The words of the language, which cannot name anything.
pub const KEYWORDS: &[&str] = &[
    "protocol", "machine", "let", "tube", "at", "color", "colour", "step", "repeat", "detect",
    "home", "load", "into", "unload", "to", "spin", "for", "wait", "pause", "fill", "place",
    "bucket", "any", "opposite",
];

/// A name being declared: keywords are refused.
pub(super) fn new_name(pair: Pair<'_, Rule>) -> Result<Ident> {
    let id = ident(pair);
    if KEYWORDS.contains(&id.name.as_str()) {
        return Err(SyntaxError::new(
            SyntaxCode::Parse,
            id.span,
            format!("`{}` is a keyword and cannot be a name", id.name),
        )
        .label("reserved word")
        .help(format!("choose another name, such as `{}_1`", id.name)));
    }
    Ok(id)
}

pub(super) fn arg(pair: Pair<'_, Rule>) -> Result<Arg> {
    match pair.as_rule() {
        Rule::quantity => Ok(Arg::Quantity(quantity(pair)?)),
        Rule::name_ref | Rule::ident => Ok(Arg::Ref(ident(pair))),
        _ => Err(internal(pair.as_span().into())),
    }
}

pub(super) fn count(pair: Pair<'_, Rule>) -> Result<Count> {
    match pair.as_rule() {
        Rule::integer => Ok(Count::Literal(integer(pair)?)),
        Rule::name_ref | Rule::ident => Ok(Count::Ref(ident(pair))),
        _ => Err(internal(pair.as_span().into())),
    }
}

pub(super) fn literal(pair: Pair<'_, Rule>) -> Result<Literal> {
    let span: Span = pair.as_span().into();
    match pair.as_rule() {
        Rule::quantity => Ok(Literal::Quantity(quantity(pair)?)),
        Rule::number => Ok(Literal::Number(Spanned::new(number(pair)?, span))),
        _ => Err(internal(span)),
    }
}

pub(super) fn quantity(pair: Pair<'_, Rule>) -> Result<Quantity> {
    let span: Span = pair.as_span().into();
    let written = pair.as_str();
    let mut k = Kids::of(pair);
    let value = number(k.next()?)?;
    let unit_pair = k.next()?;
    let unit =
        Unit::parse(unit_pair.as_str()).ok_or_else(|| internal(unit_pair.as_span().into()))?;
    if !(value * unit.to_base()).is_finite() {
        let base = Unit::parse(match unit.dimension() {
            crate::units::Dimension::Volume => "uL",
            crate::units::Dimension::Duration => "s",
            _ => unit.symbol(),
        })
        .unwrap_or(unit);
        return Err(SyntaxError::new(
            SyntaxCode::Number,
            span,
            format!(
                "`{}` is too large to count in {}",
                shorten(written),
                base.symbol()
            ),
        )
        .label("out of range")
        .help("numbers must be finite; check the value and its unit"));
    }
    Ok(Quantity { value, unit, span })
}

fn number(pair: Pair<'_, Rule>) -> Result<f64> {
    let text = pair.as_str();
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(SyntaxError::new(
            SyntaxCode::Number,
            pair.as_span().into(),
            format!("`{}` is too large to be a number", shorten(text)),
        )
        .label("out of range")
        .help("numbers must be finite; write a smaller value with a larger unit")),
    }
}

fn integer(pair: Pair<'_, Rule>) -> Result<Spanned<u64>> {
    let span: Span = pair.as_span().into();
    pair.as_str()
        .parse::<u64>()
        .map(|v| Spanned::new(v, span))
        .map_err(|_| {
            SyntaxError::new(
                SyntaxCode::Number,
                span,
                format!("`{}` is too large for a count", shorten(pair.as_str())),
            )
            .label("out of range")
            .help(format!("counts go up to {}", u64::MAX))
        })
}

pub(super) fn shorten(text: &str) -> String {
    if text.chars().count() > 24 {
        format!("{}…", text.chars().take(24).collect::<String>())
    } else {
        text.to_owned()
    }
}

pub(super) fn location(pair: Pair<'_, Rule>) -> Result<Location> {
    let span: Span = pair.as_span().into();
    let mut k = Kids::of(pair);
    let rack = ident(k.next()?);
    let slot = k.next()?;
    Ok(Location {
        rack,
        slot: Spanned::new(slot.as_str().to_owned(), slot.as_span().into()),
        span,
    })
}

pub(super) fn bucket_spec(pair: Pair<'_, Rule>) -> Result<BucketSpec> {
    let span: Span = pair.as_span().into();
    let inner = Kids::of(pair).value()?;
    let kind = match inner.as_rule() {
        Rule::bucket_any => BucketKind::Any,
        Rule::bucket_opposite => BucketKind::Opposite(ident(Kids::of(inner).value()?)),
        Rule::integer => BucketKind::Number(integer(inner)?),
        _ => return Err(internal(span)),
    };
    Ok(BucketSpec { kind, span })
}

/// A string literal, unescaped. It may hold no control character but a tab (every string
/// ends up on one line of G-code, or in front of the operator), and at most [`MAX_STRING`]
/// characters.
fn string(pair: Pair<'_, Rule>) -> Result<Spanned<String>> {
    let span: Span = pair.as_span().into();
    let inner = first(pair.into_inner(), span)?;
    let raw = inner.as_str();
    let base = inner.as_span().start();
    let mut out = String::with_capacity(raw.len());
    let mut chars = raw.char_indices();
    while let Some((start, c)) = chars.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        let ch = match chars.next() {
            Some((_, 'n')) => '\n',
            Some((_, 't')) => '\t',
            Some((_, 'r')) => '\r',
            Some((_, '0')) => '\0',
            Some((_, '"')) => '"',
            Some((_, '\\')) => '\\',
            Some((i, 'u')) => {
                // The grammar guarantees `u{HEX}`.
                let rest = &raw[i + 1..];
                let close = rest.find('}').unwrap_or(rest.len());
                let hex = rest.get(1..close).unwrap_or("");
                let esc_span = Span::new(base + i - 1, base + i + 1 + close + 1);
                let ch = u32::from_str_radix(hex, 16)
                    .ok()
                    .and_then(char::from_u32)
                    .ok_or_else(|| {
                        SyntaxError::new(
                            SyntaxCode::Escape,
                            esc_span,
                            format!("`\\u{{{hex}}}` is not a Unicode character"),
                        )
                        .label("bad escape")
                        .help("use a code point from 0 to 10FFFF that is not a surrogate")
                    })?;
                for _ in 0..=close {
                    chars.next();
                }
                ch
            }
            _ => return Err(internal(span)),
        };
        if is_control(ch) {
            let end = chars.clone().next().map_or(raw.len(), |(j, _)| j);
            let escape = Span::new(base + start, base + end);
            return Err(control_error(ch, escape, &raw[start..end]));
        }
        out.push(ch);
    }
    if out.chars().count() > MAX_STRING {
        return Err(string_too_long(span, out.chars().count()));
    }
    Ok(Spanned::new(out, span))
}

/// A character no string may hold, even written as an escape: a control character other
/// than tab, a line or paragraph separator, or one that changes the direction of text (the
/// string reaches the operator's terminal as it is).
pub(super) fn is_control(c: char) -> bool {
    (c.is_control() && c != '\t') || matches!(c, '\u{2028}' | '\u{2029}') || chars::is_bidi(c)
}

/// A string holds `c` (written as `written` at `span`).
pub(super) fn control_error(c: char, span: Span, written: &str) -> SyntaxError {
    let what = match c {
        '\n' => "a line break (LF)".to_owned(),
        '\r' => "a carriage return (CR)".to_owned(),
        '\u{85}' => "a line break (NEXT LINE, U+0085)".to_owned(),
        '\u{2028}' => "a line break (LINE SEPARATOR, U+2028)".to_owned(),
        '\u{2029}' => "a line break (PARAGRAPH SEPARATOR, U+2029)".to_owned(),
        '\0' => "a NUL character".to_owned(),
        '\u{1b}' => "an escape character (ESC, U+001B)".to_owned(),
        c if chars::is_bidi(c) => format!(
            "a direction-changing character ({}, U+{:04X})",
            chars::invisible(c, None).unwrap_or("BIDI CONTROL"),
            c as u32
        ),
        c => format!("the control character U+{:04X}", c as u32),
    };
    SyntaxError::new(
        SyntaxCode::Control,
        span,
        format!("`{}` puts {what} in a string", shorten(written)),
    )
    .label("control character")
    .help(
        "strings go onto one line of G-code and onto the operator's terminal, so they may not \
         hold line breaks or control characters; write the text on one line",
    )
}

pub(super) fn string_too_long(span: Span, len: usize) -> SyntaxError {
    SyntaxError::new(
        SyntaxCode::TooLong,
        span,
        format!("a string of {len} characters; strings are at most {MAX_STRING}"),
    )
    .label("too long")
    .help("the firmware shows 160 characters of a message; shorten it")
}

/// Turns a pest error into a diagnostic that names what was expected in words.
/// `end` names the end of the input ("the end of the file", or of a YAML value).
pub(super) fn from_pest(
    err: pest::error::Error<Rule>,
    text: &str,
    offset: usize,
    end: &str,
) -> SyntaxError {
    use pest::error::{ErrorVariant, InputLocation};
    let pos = match err.location {
        InputLocation::Pos(p) => p,
        InputLocation::Span((s, _)) => s,
    }
    .min(text.len());
    let found = found_at(text, pos);
    let span = Span::new(
        pos,
        pos + found.len().max(if pos < text.len() { 1 } else { 0 }),
    )
    .shifted(offset);
    let span = Span::new(span.start, span.end.min(offset + text.len()));
    let (expected, help) = match &err.variant {
        ErrorVariant::ParsingError { positives, .. } => {
            let (words, help) = describe(positives);
            (words.replace("the end of the file", end), help)
        }
        ErrorVariant::CustomError { message } => (message.clone(), None),
    };
    if let Some(e) = refine(text, pos, &err.variant) {
        return e.shifted(offset);
    }
    let found_text = if found.is_empty() {
        end.to_owned()
    } else if found == "\n" || found == "\r" {
        "the end of the line".to_owned()
    } else {
        format!("`{}`", shorten(&found))
    };
    if expected.contains("call limit") {
        return SyntaxError::new(
            SyntaxCode::Parse,
            span,
            "the protocol is too complex to parse",
        )
        .label("gave up here")
        .help("split the protocol into smaller files");
    }
    let mut e = SyntaxError::new(
        SyntaxCode::Parse,
        span,
        format!("expected {expected}, found {found_text}"),
    )
    .label(format!("expected {expected}"));
    // A misspelled keyword: say which one it resembles.
    let words: &[&str] = if expected.contains("an action") {
        &[
            "detect", "load", "unload", "spin", "wait", "pause", "home", "fill", "place", "repeat",
        ]
    } else if expected.contains("a statement") {
        &["machine", "let", "tube", "step", "repeat"]
    } else {
        &[]
    };
    // And the keywords the message names in backticks (`any`, `opposite TUBE`, `into`):
    // `bucket Any` is one of them in the wrong case, as `Step` is.
    let named: Vec<&str> = expected
        .split('`')
        .skip(1)
        .step_by(2)
        .filter_map(|w| w.split_whitespace().next())
        .filter(|w| w.chars().all(|c| c.is_ascii_lowercase()))
        .collect();
    let help = match crate::diag::did_you_mean(&found, words.iter().chain(&named).copied()) {
        Some(dym) if !found.is_empty() => Some(dym),
        _ => hyphenated_name(text, pos).or(help),
    };
    if let Some(h) = help {
        e = e.help(h);
    }
    // The input ended inside a block: point at the `{` that was never closed, not only at
    // the end.
    if found.is_empty() && expected.contains("`}`") {
        if let Some(open) = unclosed_brace(text) {
            e = e
                .related(Span::new(open, open + 1), "this `{` is never closed")
                .help("close the block that starts here with `}`");
        }
    }
    e
}

/// The innermost `{` of `text` that no `}` closes, outside strings and comments.
fn unclosed_brace(text: &str) -> Option<usize> {
    use super::chars::Region;
    let mut open = Vec::new();
    for (i, c, region) in super::chars::regions(text) {
        match (region, c) {
            (Region::Code, '{') => open.push(i),
            (Region::Code, '}') => {
                open.pop();
            }
            _ => {}
        }
    }
    open.pop()
}

/// A word with a `-` in it (`sample-1`) on the line before `pos`: names are letters, digits
/// and `_`, so the parser read `sample` as the name and `-1` as a number, and went wrong
/// later in the line ("expected a unit, found `1`"). The help that says so.
fn hyphenated_name(text: &str, pos: usize) -> Option<String> {
    let line_start = text[..pos].rfind('\n').map_or(0, |i| i + 1);
    let line = &text[line_start..pos];
    let is_word = super::chars::ident_char;
    let word = line.split(|c: char| c.is_whitespace()).find(|w| {
        let b = w.as_bytes();
        w.starts_with(|c: char| c.is_ascii_alphabetic())
            && (1..b.len().saturating_sub(1))
                .any(|i| b[i] == b'-' && is_word(b[i - 1] as char) && is_word(b[i + 1] as char))
            && w.chars().all(|c| is_word(c) || c == '-')
    })?;
    Some(format!(
        "names are letters, digits and `_`, so `{word}` is not one name: write `{}`",
        word.replace('-', "_")
    ))
}

/// Errors pest reports at the start of a token that went wrong further in: a string that is
/// not closed, a bad escape, a number with a unit that is not one.
fn refine(
    text: &str,
    pos: usize,
    variant: &pest::error::ErrorVariant<Rule>,
) -> Option<SyntaxError> {
    let rest = text.get(pos..)?;
    if let Some(e) = not_a_number(text, pos) {
        return Some(e);
    }
    if rest.starts_with('"') {
        let mut chars = rest.char_indices().skip(1);
        while let Some((i, c)) = chars.next() {
            match c {
                '"' => return None,
                '\\' => match chars.next() {
                    Some((_, '"' | '\\' | 'n' | 't' | 'r' | '0' | 'u')) => {}
                    Some((j, bad)) if bad != '\n' => {
                        let span = Span::new(pos + i, pos + j + bad.len_utf8());
                        return Some(
                            SyntaxError::new(SyntaxCode::Escape, span, format!("`\\{bad}` is not an escape"))
                                .label("unknown escape")
                                .help("the escapes are \\\" \\\\ \\n \\t \\r \\0 and \\u{HEX}; write a plain `'` as it is"),
                        );
                    }
                    _ => break,
                },
                '\n' | '\r' => break,
                _ => {}
            }
        }
        let line_end = rest.find(['\n', '\r']).unwrap_or(rest.len());
        return Some(
            SyntaxError::new(
                SyntaxCode::Parse,
                Span::new(pos, pos + line_end),
                "this string is not closed",
            )
            .label("no closing `\"` on this line")
            .help("close it with `\"`; a line break inside a string is written \\n"),
        );
    }
    let wants_quantity = matches!(variant, pest::error::ErrorVariant::ParsingError { positives, .. }
        if positives.iter().any(|r| matches!(r, Rule::quantity | Rule::unit | Rule::number)));
    if wants_quantity {
        let num_len = rest
            .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
            .unwrap_or(rest.len());
        let after = &rest[num_len..];
        let gap = after.len() - after.trim_start_matches([' ', '\t']).len();
        let word: String = after[gap..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == 'µ' || *c == '×')
            .collect();
        if num_len > 0 && !word.is_empty() && Unit::parse(&word).is_none() {
            let start = pos + num_len + gap;
            let span = Span::new(start, start + word.len());
            let help = match unit_alias(&word) {
                Some(u) => format!("write `{u}`"),
                None => "units are µL (uL), mL, ms, s, min, h, rpm, ×g (xg) and mm".to_owned(),
            };
            return Some(
                SyntaxError::new(
                    SyntaxCode::Parse,
                    span,
                    format!("`{}` is not a unit", shorten(&word)),
                )
                .label("unknown unit")
                .help(help),
            );
        }
    }
    None
}

/// A number written in a way labrun does not read, at or just before `pos`: `NaN`, `inf`,
/// `Infinity` (also YAML's `.nan` and `-.inf`), hexadecimal, binary and octal (`0x10`), and
/// digits grouped with `_` or `,` (`1_000`).
fn not_a_number(text: &str, pos: usize) -> Option<SyntaxError> {
    let bytes = text.as_bytes();
    let is_word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let word_end = |from: usize| {
        (from..bytes.len())
            .find(|&i| !is_word(bytes[i]))
            .unwrap_or(bytes.len())
    };
    // A non-finite word at `from`: an optional sign and `.`, then nan, inf or infinity.
    let nonfinite = |from: usize| -> Option<Span> {
        let mut i = from;
        if matches!(bytes.get(i), Some(b'+' | b'-')) {
            i += 1;
        }
        if bytes.get(i) == Some(&b'.') {
            i += 1;
        }
        let end = word_end(i);
        let word = text.get(i..end)?.to_ascii_lowercase();
        matches!(word.as_str(), "nan" | "inf" | "infinity").then(|| Span::new(from, end))
    };
    let start_of_word_before = |at: usize| -> Option<usize> {
        let mut i = at;
        while i > 0 && matches!(bytes[i - 1], b' ' | b'\t') {
            i -= 1;
        }
        let end = i;
        while i > 0 && is_word(bytes[i - 1]) {
            i -= 1;
        }
        if i == end {
            return None;
        }
        if i > 0 && bytes[i - 1] == b'.' {
            i -= 1;
        }
        if i > 0 && matches!(bytes[i - 1], b'+' | b'-') {
            i -= 1;
        }
        Some(i)
    };
    let found_unit = Unit::parse(&text[pos..word_end(pos)]).is_some();
    let bad = nonfinite(pos).or_else(|| {
        start_of_word_before(pos)
            .filter(|_| found_unit)
            .and_then(nonfinite)
    });
    if let Some(span) = bad {
        let word = &text[span.start..span.end];
        return Some(
            SyntaxError::new(
                SyntaxCode::Number,
                span,
                format!("`{}` is not a number labrun can use", shorten(word)),
            )
            .label("not a finite number")
            .help("quantities are finite numbers with a unit, such as `30 s` or `600 uL`"),
        );
    }
    // `0x10`: the error is at the `x`, after a lone `0`.
    let radix = match bytes.get(pos) {
        Some(b'x' | b'X') => Some((16, "hexadecimal")),
        Some(b'b' | b'B') => Some((2, "binary")),
        Some(b'o' | b'O') => Some((8, "octal")),
        _ => None,
    };
    if let Some((radix, name)) = radix {
        let zero = pos.checked_sub(1).filter(|&z| bytes[z] == b'0')?;
        if zero == 0 || !is_word(bytes[zero - 1]) {
            let end = word_end(pos + 1);
            let start = if zero > 0 && matches!(bytes[zero - 1], b'+' | b'-') {
                zero - 1
            } else {
                zero
            };
            let digits = &text[pos + 1..end];
            let help = match u64::from_str_radix(digits, radix) {
                Ok(v) => format!("labrun reads decimal numbers only: write `{v}`"),
                Err(_) => "labrun reads decimal numbers only".to_owned(),
            };
            return Some(
                SyntaxError::new(
                    SyntaxCode::Number,
                    Span::new(start, end),
                    format!("`{}` is a {name} number", shorten(&text[start..end])),
                )
                .label("not decimal")
                .help(help),
            );
        }
    }
    // `1_000` and `1,000`: a separator right after a digit.
    let sep = *bytes.get(pos)?;
    let grouped = match sep {
        b'_' => true,
        b',' => bytes
            .get(pos + 1..pos + 4)
            .is_some_and(|d| d.iter().all(u8::is_ascii_digit)),
        _ => false,
    };
    if grouped && pos > 0 && bytes[pos - 1].is_ascii_digit() {
        let mut start = pos;
        while start > 0 && bytes[start - 1].is_ascii_digit() {
            start -= 1;
        }
        let mut end = pos;
        while end < bytes.len() && (bytes[end].is_ascii_digit() || bytes[end] == sep) {
            end += 1;
        }
        let written = &text[start..end];
        let plain: String = written.chars().filter(char::is_ascii_digit).collect();
        return Some(
            SyntaxError::new(
                SyntaxCode::Number,
                Span::new(start, end),
                format!(
                    "`{}` groups its digits with `{}`",
                    shorten(written),
                    sep as char
                ),
            )
            .label("digit separator")
            .help(format!(
                "numbers have no digit separators: write `{}`",
                shorten(&plain)
            )),
        );
    }
    None
}

/// The unit a common misspelling means.
fn unit_alias(word: &str) -> Option<&'static str> {
    Some(match word.to_ascii_lowercase().as_str() {
        "sec" | "secs" | "second" | "seconds" => "s",
        "m" | "mins" | "minute" | "minutes" => "min",
        "hr" | "hrs" | "hour" | "hours" => "h",
        "msec" | "millisecond" | "milliseconds" => "ms",
        "l" | "ul" | "microlitre" | "microliter" | "microlitres" | "microliters" => "uL",
        "millilitre" | "milliliter" | "millilitres" | "milliliters" => "mL",
        "g" | "xg" | "rcf" => "xg",
        "rpms" | "rev" => "rpm",
        _ => return None,
    })
}

/// The token at `pos`: a word, or one character.
fn found_at(text: &str, pos: usize) -> String {
    let rest = text.get(pos..).unwrap_or("");
    let word: String = rest
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .take(40)
        .collect();
    if word.is_empty() {
        rest.chars().next().map(String::from).unwrap_or_default()
    } else {
        word
    }
}

fn describe(positives: &[Rule]) -> (String, Option<String>) {
    const ACTIONS: &[Rule] = &[
        Rule::detect,
        Rule::home,
        Rule::load,
        Rule::unload,
        Rule::spin,
        Rule::wait,
        Rule::pause,
        Rule::fill,
        Rule::place,
        Rule::repeat_actions,
        Rule::kw_detect,
        Rule::kw_home,
        Rule::kw_load,
        Rule::kw_unload,
        Rule::kw_spin,
        Rule::kw_wait,
        Rule::kw_pause,
        Rule::kw_fill,
        Rule::kw_place,
    ];
    const ITEMS: &[Rule] = &[
        Rule::machine_stmt,
        Rule::let_stmt,
        Rule::tube_stmt,
        Rule::step_block,
        Rule::repeat_steps,
        Rule::kw_machine,
        Rule::kw_let,
        Rule::kw_tube,
        Rule::kw_step,
    ];
    let mut words: Vec<String> = Vec::new();
    let mut help = None;
    let mut push = |w: &str| {
        if !words.iter().any(|x| x == w) {
            words.push(w.to_owned());
        }
    };
    for rule in positives {
        if ACTIONS.contains(rule) {
            push("an action");
            help = Some(
                "actions are detect, load, unload, spin, wait, pause, home, fill, place and repeat"
                    .to_owned(),
            );
            continue;
        }
        if ITEMS.contains(rule) {
            push("a statement");
            help.get_or_insert_with(|| {
                "statements are machine, let, tube, step and repeat".to_owned()
            });
            continue;
        }
        let w = match rule {
            Rule::close => "`}`",
            Rule::open => "`{`",
            Rule::string | Rule::string_inner => "a string in double quotes",
            Rule::ident | Rule::name_ref => "a name",
            Rule::quantity | Rule::number => "a quantity with a unit",
            Rule::unit => "a unit",
            Rule::integer => "a whole number",
            Rule::location => "a location such as `rack.A1`",
            Rule::slot => "a slot such as `A1`",
            Rule::bucket_spec | Rule::kw_bucket => "`bucket`",
            Rule::bucket_any | Rule::bucket_opposite | Rule::kw_any | Rule::kw_opposite => {
                "`any`, `opposite TUBE` or a bucket number"
            }
            Rule::tube_at | Rule::kw_at => "`at`",
            Rule::tube_color | Rule::kw_color | Rule::kw_colour => "`color`",
            Rule::kw_into => "`into`",
            Rule::kw_to => "`to`",
            Rule::kw_for => "`for`",
            Rule::kw_protocol | Rule::protocol => "`protocol \"name\" {`",
            Rule::kw_repeat => "`repeat`",
            Rule::EOI => "the end of the file",
            _ => "something else",
        };
        push(w);
        if matches!(rule, Rule::unit | Rule::quantity | Rule::number) {
            help = Some("units are µL (uL), mL, ms, s, min, h, rpm, ×g (xg) and mm".to_owned());
        }
    }
    if words.is_empty() {
        words.push("valid syntax".to_owned());
    }
    let text = match words.len() {
        1 => words[0].clone(),
        n => format!("{} or {}", words[..n - 1].join(", "), words[n - 1]),
    };
    (text, help)
}
