//! Characters that make a protocol read differently from how labrun reads it.
//!
//! - Invisible and direction-changing characters (a zero-width space, a right-to-left
//!   override, a line separator) are refused anywhere in a file, strings and comments
//!   included: they hide text or reorder it on screen ("Trojan Source").
//! - Names, keywords and numbers are ASCII. A non-ASCII character where they stand is
//!   refused, and one that looks like an ASCII letter (Cyrillic `а` in `sаmple`, a fullwidth
//!   `ｓ`, a no-break space) is named with the letter it imitates.

use super::{SyntaxCode, SyntaxError, MAX_NAME};
use crate::span::Span;

/// Why `c` may not appear anywhere in a file, if it may not; `prev` is the character before
/// it. Joiners and variation selectors are allowed after a non-ASCII character, where they
/// build emoji and scripts that need them, and refused after ASCII, where they only hide.
pub(crate) fn invisible(c: char, prev: Option<char>) -> Option<&'static str> {
    let after_ascii = prev.is_none_or(|p| p.is_ascii());
    Some(match c {
        '\u{202A}' => "LEFT-TO-RIGHT EMBEDDING",
        '\u{202B}' => "RIGHT-TO-LEFT EMBEDDING",
        '\u{202C}' => "POP DIRECTIONAL FORMATTING",
        '\u{202D}' => "LEFT-TO-RIGHT OVERRIDE",
        '\u{202E}' => "RIGHT-TO-LEFT OVERRIDE",
        '\u{2066}' => "LEFT-TO-RIGHT ISOLATE",
        '\u{2067}' => "RIGHT-TO-LEFT ISOLATE",
        '\u{2068}' => "FIRST STRONG ISOLATE",
        '\u{2069}' => "POP DIRECTIONAL ISOLATE",
        '\u{200E}' => "LEFT-TO-RIGHT MARK",
        '\u{200F}' => "RIGHT-TO-LEFT MARK",
        '\u{061C}' => "ARABIC LETTER MARK",
        '\u{2028}' => "LINE SEPARATOR",
        '\u{2029}' => "PARAGRAPH SEPARATOR",
        '\u{200B}' => "ZERO WIDTH SPACE",
        '\u{200C}' if after_ascii => "ZERO WIDTH NON-JOINER",
        '\u{200D}' if after_ascii => "ZERO WIDTH JOINER",
        '\u{FE00}'..='\u{FE0F}' | '\u{E0100}'..='\u{E01EF}' if after_ascii => "VARIATION SELECTOR",
        '\u{2060}' => "WORD JOINER",
        '\u{2061}'..='\u{2064}' => "INVISIBLE OPERATOR",
        '\u{206A}'..='\u{206F}' => "DEPRECATED FORMAT CHARACTER",
        '\u{FEFF}' => "ZERO WIDTH NO-BREAK SPACE (a byte-order mark)",
        '\u{00AD}' => "SOFT HYPHEN",
        '\u{034F}' => "COMBINING GRAPHEME JOINER",
        '\u{180E}' => "MONGOLIAN VOWEL SEPARATOR",
        '\u{115F}' | '\u{1160}' | '\u{3164}' | '\u{FFA0}' => "HANGUL FILLER",
        '\u{FFF9}'..='\u{FFFB}' => "INTERLINEAR ANNOTATION",
        '\u{E0000}'..='\u{E007F}' => "TAG CHARACTER",
        _ => return None,
    })
}

/// Whether `c` reorders the text around it on screen.
pub(crate) fn is_bidi(c: char) -> bool {
    matches!(
        c,
        '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}' | '\u{061C}'
    )
}

/// The diagnostic for an invisible character at byte `at`.
pub(crate) fn invisible_error(c: char, what: &str, at: usize) -> SyntaxError {
    let help = if is_bidi(c) {
        "it changes the order in which the text around it is shown, so the file does not read \
         as labrun reads it (the \"Trojan Source\" trick); delete it"
    } else if matches!(c, '\u{2028}' | '\u{2029}') {
        "an editor may show it as a line break, but it is not one, so what follows may belong to \
         a comment or a string; use a plain line break"
    } else {
        "it cannot be seen, so two names or texts that look the same can differ; delete it, or \
         write it as an escape (`\\u{…}`) inside a string if it is really meant"
    };
    SyntaxError::new(
        SyntaxCode::Invisible,
        Span::new(at, at + c.len_utf8()),
        format!(
            "the file holds an invisible character, U+{:04X} {what}",
            c as u32
        ),
    )
    .label("invisible character here")
    .help(help)
}

/// Which part of a `.proto` text a character is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Region {
    Code,
    /// Inside a string literal, quotes included.
    String,
    /// A `#` comment, to the end of its line.
    Comment,
}

/// The characters of a `.proto` text with their byte offsets and the region each is in,
/// following the grammar's rules for strings (`\` escapes the next character; a line break
/// ends an unclosed string) and comments (`#` to the end of the line).
pub(crate) fn regions(text: &str) -> impl Iterator<Item = (usize, char, Region)> + '_ {
    let mut state = Region::Code;
    let mut escaped = false;
    text.char_indices().map(move |(i, c)| {
        let here = match state {
            Region::Code => match c {
                '"' => {
                    state = Region::String;
                    Region::String
                }
                '#' => {
                    state = Region::Comment;
                    Region::Comment
                }
                _ => Region::Code,
            },
            // A line break ends a string, closed or not, as in the grammar.
            Region::String if matches!(c, '\n' | '\r') => {
                state = Region::Code;
                escaped = false;
                Region::Code
            }
            Region::String => {
                if escaped {
                    escaped = false;
                } else if c == '\\' {
                    escaped = true;
                } else if c == '"' {
                    state = Region::Code;
                }
                Region::String
            }
            Region::Comment => {
                if c == '\n' {
                    state = Region::Code;
                    Region::Code
                } else {
                    Region::Comment
                }
            }
        };
        (i, c, here)
    })
}

/// Non-ASCII characters the grammar knows: the micro sign and Greek mu of `µL`, and `×g`.
fn unit_char(c: char) -> bool {
    matches!(c, 'µ' | 'μ' | '×')
}

pub(crate) fn ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Checks the code of a `.proto` text (strings and comments aside): no name longer than
/// [`MAX_NAME`], and no non-ASCII character but those of units.
pub(crate) fn check_proto(text: &str) -> Result<(), SyntaxError> {
    check_code(
        text,
        0,
        regions(text)
            .filter(|&(i, c, r)| r == Region::Code && !(i == 0 && c == '\u{FEFF}'))
            .map(|(i, c, _)| (i, c)),
    )
}

/// Checks a YAML value or key written in the language's syntax (a name, a quantity, a
/// location) the way [`check_proto`] checks code. `offset` is where it starts in the file.
pub(crate) fn check_fragment(text: &str, offset: usize) -> Result<(), SyntaxError> {
    check_code(text, offset, text.char_indices())
}

fn check_code(
    text: &str,
    offset: usize,
    chars: impl Iterator<Item = (usize, char)>,
) -> Result<(), SyntaxError> {
    // The current run of name characters: where it started and whether it is a name (it
    // starts with a letter or `_`; a run that starts with a digit is a number).
    let mut run: Option<(usize, bool)> = None;
    for (i, c) in chars {
        if ident_char(c) {
            let (start, is_name) = *run.get_or_insert((i, !c.is_ascii_digit()));
            if is_name && i + 1 - start > MAX_NAME {
                let end = text[start..]
                    .find(|c: char| !ident_char(c))
                    .map_or(text.len(), |n| start + n);
                return Err(name_too_long(
                    Span::new(start, end).shifted(offset),
                    end - start,
                ));
            }
            continue;
        }
        run = None;
        if c.is_ascii() || unit_char(c) {
            continue;
        }
        return Err(non_ascii(text, i, c).shifted(offset));
    }
    Ok(())
}

fn name_too_long(span: Span, len: usize) -> SyntaxError {
    SyntaxError::new(
        SyntaxCode::TooLong,
        span,
        format!("a name of {len} characters; names are at most {MAX_NAME}"),
    )
    .label("too long")
    .help("choose a shorter name")
}

/// The diagnostic for a non-ASCII character at byte `at` of code.
fn non_ascii(text: &str, at: usize, c: char) -> SyntaxError {
    let span = Span::new(at, at + c.len_utf8());
    let code = |c: char| format!("U+{:04X}", c as u32);
    if c.is_whitespace() {
        return SyntaxError::new(
            SyntaxCode::Confusable,
            span,
            format!(
                "{} ({}) looks like a space but is not one",
                code(c),
                space_name(c)
            ),
        )
        .label("not a plain space")
        .help("labrun separates words with plain spaces, tabs and line breaks; retype the space");
    }
    // The word around the character: everything that is not ASCII punctuation or space.
    let in_word = |c: char| ident_char(c) || (!c.is_ascii() && !c.is_whitespace());
    let start = text[..at]
        .char_indices()
        .rev()
        .take_while(|&(_, c)| in_word(c))
        .last()
        .map_or(at, |(i, _)| i);
    let end = text[at..]
        .char_indices()
        .find(|&(_, c)| !in_word(c))
        .map_or(text.len(), |(i, _)| at + i);
    let word = &text[start..end];
    let shown = super::proto::shorten(word);
    if let Some(skeleton) = skeleton(word, lookalike) {
        let (script, ascii) = lookalike(c).unwrap_or(("", c));
        let reads = if super::proto::KEYWORDS.contains(&skeleton.as_str()) {
            format!("it reads as the keyword `{skeleton}`, but is not ASCII; retype it in ASCII letters")
        } else {
            format!("retype it in ASCII: `{}`", super::proto::shorten(&skeleton))
        };
        return SyntaxError::new(
            SyntaxCode::Confusable,
            span,
            format!(
                "`{shown}` holds {} (a {script} `{c}`), which looks like the ASCII `{ascii}`",
                code(c)
            ),
        )
        .label(format!("not the ASCII `{ascii}`"))
        .help(reads);
    }
    let what = if is_combining(c) {
        format!(
            "the combining mark {} (an accent on the character before it)",
            code(c)
        )
    } else {
        format!("`{c}` ({})", code(c))
    };
    let rule = "names, keywords and numbers are ASCII letters, digits and `_`";
    let help = match unaccented(word) {
        Some(s) => format!("{rule}: write `{}`", super::proto::shorten(&s)),
        None => format!("{rule}; non-ASCII text belongs in a string"),
    };
    let message = if word.chars().count() == 1 {
        format!("{what} is not ASCII")
    } else {
        format!("`{shown}` holds {what}, which is not ASCII")
    };
    SyntaxError::new(SyntaxCode::NonAscii, span, message)
        .label("not ASCII")
        .help(help)
}

type Map = fn(char) -> Option<(&'static str, char)>;

/// The word with each look-alike replaced by the ASCII character it imitates, if it has
/// any and every non-ASCII character in it is one.
pub(crate) fn ascii_skeleton(word: &str) -> Option<String> {
    if word.is_ascii() {
        return None;
    }
    skeleton(word, lookalike)
}

/// The word with every non-ASCII character replaced by `map`, if `map` knows them all.
fn skeleton(word: &str, map: Map) -> Option<String> {
    spelled(word, map, false)
}

/// The word in plain ASCII letters: accents taken off, combining marks dropped.
fn unaccented(word: &str) -> Option<String> {
    spelled(word, plain_letter, true)
}

fn spelled(word: &str, map: Map, drop_marks: bool) -> Option<String> {
    let mut out = String::with_capacity(word.len());
    for c in word.chars() {
        if c.is_ascii() {
            out.push(c);
        } else if let Some((_, a)) = map(c) {
            out.push(a);
        } else if !(drop_marks && is_combining(c)) {
            return None;
        }
    }
    (!out.is_empty()).then_some(out)
}

fn is_combining(c: char) -> bool {
    matches!(c,
        '\u{0300}'..='\u{036F}' | '\u{1AB0}'..='\u{1AFF}' | '\u{1DC0}'..='\u{1DFF}'
        | '\u{20D0}'..='\u{20FF}' | '\u{FE20}'..='\u{FE2F}')
}

/// A Latin letter with an accent, as the letter without it.
fn plain_letter(c: char) -> Option<(&'static str, char)> {
    const FROM: &str = "ÀÁÂÃÄÅÇÈÉÊËÌÍÎÏÑÒÓÔÕÖØÙÚÛÜÝàáâãäåçèéêëìíîïñòóôõöøùúûüýÿ";
    const TO: &str = "AAAAAACEEEEIIIINOOOOOOUUUUYaaaaaaceeeeiiiinoooooouuuuyy";
    let i = FROM.chars().position(|f| f == c)?;
    TO.chars().nth(i).map(|t| ("accented", t))
}

/// The ASCII character `c` is easily taken for, and the script `c` is from.
pub(crate) fn lookalike(c: char) -> Option<(&'static str, char)> {
    const CYRILLIC: &[(char, char)] = &[
        ('а', 'a'),
        ('е', 'e'),
        ('о', 'o'),
        ('р', 'p'),
        ('с', 'c'),
        ('у', 'y'),
        ('х', 'x'),
        ('ѕ', 's'),
        ('і', 'i'),
        ('ј', 'j'),
        ('һ', 'h'),
        ('ԁ', 'd'),
        ('ԛ', 'q'),
        ('ԝ', 'w'),
        ('ӏ', 'l'),
        ('А', 'A'),
        ('В', 'B'),
        ('Е', 'E'),
        ('К', 'K'),
        ('М', 'M'),
        ('Н', 'H'),
        ('О', 'O'),
        ('Р', 'P'),
        ('С', 'C'),
        ('Т', 'T'),
        ('Х', 'X'),
        ('У', 'Y'),
        ('Ѕ', 'S'),
        ('І', 'I'),
        ('Ј', 'J'),
        ('Ԛ', 'Q'),
        ('Ԝ', 'W'),
    ];
    const GREEK: &[(char, char)] = &[
        ('ο', 'o'),
        ('α', 'a'),
        ('ν', 'v'),
        ('ρ', 'p'),
        ('ι', 'i'),
        ('κ', 'k'),
        ('υ', 'u'),
        ('χ', 'x'),
        ('γ', 'y'),
        ('Α', 'A'),
        ('Β', 'B'),
        ('Ε', 'E'),
        ('Ζ', 'Z'),
        ('Η', 'H'),
        ('Ι', 'I'),
        ('Κ', 'K'),
        ('Μ', 'M'),
        ('Ν', 'N'),
        ('Ο', 'O'),
        ('Ρ', 'P'),
        ('Τ', 'T'),
        ('Υ', 'Y'),
        ('Χ', 'X'),
    ];
    const OTHER: &[(char, char, &str)] = &[
        ('ı', 'i', "dotless"),
        ('ȷ', 'j', "dotless"),
        ('ɑ', 'a', "Latin alpha"),
        ('ɡ', 'g', "script"),
        ('ℓ', 'l', "script"),
        ('ℎ', 'h', "Planck constant"),
        ('K', 'K', "Kelvin sign"),
        ('Ⅰ', 'I', "Roman numeral"),
        ('ⅰ', 'i', "Roman numeral"),
        ('Ⅴ', 'V', "Roman numeral"),
        ('ⅴ', 'v', "Roman numeral"),
        ('Ⅹ', 'X', "Roman numeral"),
        ('ⅹ', 'x', "Roman numeral"),
        ('օ', 'o', "Armenian"),
        ('հ', 'h', "Armenian"),
        ('ս', 'u', "Armenian"),
        ('‐', '-', "hyphen"),
        ('‑', '-', "non-breaking hyphen"),
        ('−', '-', "minus sign"),
        ('–', '-', "en dash"),
        ('—', '-', "em dash"),
        ('．', '.', "fullwidth"),
        ('“', '"', "curly quote"),
        ('”', '"', "curly quote"),
        ('„', '"', "low quote"),
        ('＂', '"', "fullwidth"),
    ];
    if let Some(&(_, a)) = CYRILLIC.iter().find(|(k, _)| *k == c) {
        return Some(("Cyrillic", a));
    }
    if let Some(&(_, a)) = GREEK.iter().find(|(k, _)| *k == c) {
        return Some(("Greek", a));
    }
    if let Some(&(_, a, s)) = OTHER.iter().find(|(k, _, _)| *k == c) {
        return Some((s, a));
    }
    let u = c as u32;
    match u {
        // Fullwidth ASCII: U+FF01..U+FF5E are U+0021..U+007E.
        0xFF01..=0xFF5E => char::from_u32(u - 0xFEE0).map(|a| ("fullwidth", a)),
        // Mathematical letters: runs of A–Z, a–z in bold, italic, script, …
        0x1D400..=0x1D6A3 => {
            let k = (u - 0x1D400) % 52;
            let a = if k < 26 {
                b'A' + k as u8
            } else {
                b'a' + (k - 26) as u8
            };
            Some(("mathematical", a as char))
        }
        // Mathematical digits: runs of 0–9.
        0x1D7CE..=0x1D7FF => Some(("mathematical", (b'0' + ((u - 0x1D7CE) % 10) as u8) as char)),
        _ => None,
    }
}

fn space_name(c: char) -> &'static str {
    match c {
        '\u{00A0}' => "NO-BREAK SPACE",
        '\u{202F}' => "NARROW NO-BREAK SPACE",
        '\u{3000}' => "IDEOGRAPHIC SPACE",
        '\u{1680}' => "OGHAM SPACE MARK",
        '\u{205F}' => "MEDIUM MATHEMATICAL SPACE",
        '\u{2000}'..='\u{200A}' => "a typographic space",
        '\u{0085}' => "NEXT LINE",
        _ => "a space character",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_follow_strings_and_comments() {
        let text = "a \"b\\\"#\" # c \"\nd";
        let r: String = regions(text)
            .map(|(_, _, r)| match r {
                Region::Code => 'c',
                Region::String => 's',
                Region::Comment => '#',
            })
            .collect();
        assert_eq!(r, "ccssssssc#####cc");
    }

    #[test]
    fn lookalikes_are_named() {
        assert_eq!(lookalike('а'), Some(("Cyrillic", 'a')));
        assert_eq!(lookalike('ｓ'), Some(("fullwidth", 's')));
        assert_eq!(lookalike('𝐬'), Some(("mathematical", 's')));
        assert_eq!(lookalike('𝟏'), Some(("mathematical", '1')));
        assert_eq!(lookalike('ж'), None);
        assert_eq!(skeleton("sаmple", lookalike).as_deref(), Some("sample"));
        assert_eq!(unaccented("sample\u{301}").as_deref(), Some("sample"));
        assert_eq!(skeleton("sample\u{301}", lookalike), None);
        assert_eq!(unaccented("samplé").as_deref(), Some("sample"));
    }

    #[test]
    fn code_is_ascii_and_names_are_short() {
        assert!(check_proto("tube a 1 µL # café\n pause \"café\"").is_ok());
        let e = check_proto("tube sаmple 1 mL").unwrap_err();
        assert_eq!(e.code, SyntaxCode::Confusable);
        assert_eq!(e.span, Span::new(6, 8));
        let e = check_proto("tube samplé 1 mL").unwrap_err();
        assert_eq!(e.code, SyntaxCode::NonAscii);
        let long = format!("tube {} 1 mL", "a".repeat(MAX_NAME + 1));
        let e = check_proto(&long).unwrap_err();
        assert_eq!(e.code, SyntaxCode::TooLong);
        assert_eq!(e.span, Span::new(5, 5 + MAX_NAME + 1));
        assert!(check_proto(&format!("x {}", "1".repeat(500))).is_ok());
        assert_eq!(
            check_proto("a\u{a0}b").unwrap_err().code,
            SyntaxCode::Confusable
        );
    }

    #[test]
    fn invisible_characters() {
        assert!(invisible('\u{202E}', None).is_some());
        assert!(invisible('\u{200D}', Some('a')).is_some());
        assert!(invisible('\u{200D}', Some('👩')).is_none());
        assert!(invisible('\u{FE0F}', Some('⚠')).is_none());
        assert!(invisible('é', Some('a')).is_none());
    }
}
