//! What the host reads in a G-code line: its command, a G4's dwell, and the line without
//! its comment.

use std::time::Duration;

/// The command of a first word: `G28` is `('G', 28)`, `g04` is `('G', 4)`.
pub fn command(word: &str) -> Option<(char, u32)> {
    let mut chars = word.chars();
    let letter = chars.next()?.to_ascii_uppercase();
    let digits = chars.as_str();
    if !matches!(letter, 'G' | 'M') || digits.is_empty() {
        return None;
    }
    digits.parse().ok().map(|n| (letter, n))
}

/// G4's dwell: `S` seconds, else `P` milliseconds (RRF's rule); at most RRF's longest.
pub fn dwell<'a>(words: impl Iterator<Item = &'a str>) -> Duration {
    let (mut s, mut p) = (None, None);
    for w in words {
        let mut chars = w.chars();
        let letter = chars.next().map(|c| c.to_ascii_uppercase());
        let value = chars.as_str().parse::<f64>().ok().filter(|v| v.is_finite());
        match letter {
            Some('S') if s.is_none() => s = value,
            Some('P') if p.is_none() => p = value.map(|ms| ms / 1000.0),
            _ => {}
        }
    }
    let secs = s.or(p).unwrap_or(0.0).clamp(0.0, 2_147_483.0);
    Duration::try_from_secs_f64(secs).unwrap_or_default()
}

/// The port and value of an `M42 P<port> S<value>` line, as labrun writes it (its
/// comment aside); `None` for any other line.
pub fn port_write(line: &str) -> Option<(u32, f64)> {
    let mut words = strip_comment(line).split_whitespace();
    if command(words.next()?) != Some(('M', 42)) {
        return None;
    }
    let port = words.next()?.strip_prefix(['P', 'p'])?.parse().ok()?;
    let value: f64 = words.next()?.strip_prefix(['S', 's'])?.parse().ok()?;
    value.is_finite().then_some((port, value))
}

/// The dwell of a `G4` line (its comment aside); `None` for any other line.
pub fn dwell_of(line: &str) -> Option<Duration> {
    let mut words = strip_comment(line).split_whitespace();
    (words.next().and_then(command) == Some(('G', 4))).then(|| dwell(words))
}

/// The line without its comment (a `;` outside a quoted string).
pub fn strip_comment(line: &str) -> &str {
    let mut quoted = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => quoted = !quoted,
            ';' if !quoted => return &line[..i],
            _ => {}
        }
    }
    line
}
