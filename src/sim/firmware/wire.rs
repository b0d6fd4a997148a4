//! The wire: a line as the board reads it (`GCodeBuffer`, `StringParser`): the line end,
//! the `N…*xor` framing, the comment, and the command with its parameters.

use super::*;

/// A parameter value as written.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Arg {
    /// A letter with nothing after it (`G28 X`).
    Empty,
    /// A number, as text.
    Number(String),
    /// A quoted string, unescaped.
    Str(String),
}

/// A parsed command: `G1`, `M950`, `T0`, … and its parameters (first occurrence wins).
#[derive(Debug, Clone)]
pub(super) struct Command {
    pub(super) letter: char,
    pub(super) number: Option<u32>,
    pub(super) fraction: Option<u32>,
    pub(super) params: Vec<(char, Arg)>,
}

impl Command {
    pub(super) fn name(&self) -> String {
        let mut s = String::new();
        s.push(self.letter);
        if let Some(n) = self.number {
            let _ = write!(s, "{n}");
        }
        if let Some(f) = self.fraction {
            let _ = write!(s, ".{f}");
        }
        s
    }

    pub(super) fn get(&self, c: char) -> Option<&Arg> {
        self.params.iter().find(|(l, _)| *l == c).map(|(_, v)| v)
    }

    pub(super) fn seen(&self, c: char) -> bool {
        self.get(c).is_some()
    }

    /// A finite number after `c`, if `c` is there.
    pub(super) fn num(&self, c: char) -> Result<Option<f64>, String> {
        match self.get(c) {
            None => Ok(None),
            Some(Arg::Number(t)) => match t.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                Ok(_) => Err(format!("parameter '{c}' out of range")),
                Err(_) => Err(format!("expected a number after '{c}'")),
            },
            Some(_) => Err(format!("expected a number after '{c}'")),
        }
    }

    pub(super) fn must_num(&self, c: char) -> Result<f64, String> {
        self.num(c)?
            .ok_or_else(|| format!("missing parameter '{c}'"))
    }

    /// A whole number in `0..=max` after `c`, if `c` is there.
    pub(super) fn uint(&self, c: char, max: u32) -> Result<Option<u32>, String> {
        match self.get(c) {
            None => Ok(None),
            Some(Arg::Number(t)) => {
                let digits = t.strip_prefix('+').unwrap_or(t);
                if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
                    return Err(format!("expected a non-negative integer after '{c}'"));
                }
                match digits.parse::<u64>() {
                    Ok(v) if v <= u64::from(max) => Ok(Some(v as u32)),
                    _ => Err(format!("parameter '{c}' too high")),
                }
            }
            Some(_) => Err(format!("expected a non-negative integer after '{c}'")),
        }
    }

    pub(super) fn must_uint(&self, c: char, max: u32) -> Result<u32, String> {
        self.uint(c, max)?
            .ok_or_else(|| format!("missing parameter '{c}'"))
    }

    /// A quoted string after `c`, if `c` is there.
    pub(super) fn string(&self, c: char) -> Result<Option<String>, String> {
        match self.get(c) {
            None => Ok(None),
            Some(Arg::Str(s)) => Ok(Some(s.clone())),
            Some(_) => Err(format!("expected a quoted string after '{c}'")),
        }
    }
}

/// The XOR checksum the board checks a line against (`StringParser`): every byte before
/// the `*`. The simulator's own, not the host's (`rrf::checksum`), so that a bug in either
/// shows as a dropped line in a test.
pub fn checksum(text: &str) -> u8 {
    xor(text.as_bytes())
}

pub(super) fn xor(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |a, b| a ^ b)
}

pub(super) fn strip_line_end(mut b: &[u8]) -> &[u8] {
    while let [rest @ .., b'\n' | b'\r'] = b {
        b = rest;
    }
    b
}

/// Splits off the line number, checks the checksum and strips the comment. `None`: the line
/// is dropped without a reply. Otherwise the line number and the trimmed command.
pub(super) fn frame(line: &[u8]) -> Option<(Option<u64>, &[u8])> {
    let mut in_quotes = false;
    let mut end = line.len();
    let mut star = None;
    for (i, &b) in line.iter().enumerate() {
        match b {
            b'"' => in_quotes = !in_quotes,
            b';' if !in_quotes => {
                end = i;
                break;
            }
            b'*' if !in_quotes => {
                star = Some(i);
                end = i;
                break;
            }
            _ => {}
        }
    }
    if let Some(s) = star {
        let expected = xor(&line[..s]);
        let after = &line[s + 1..];
        let digits = after.iter().take_while(|b| b.is_ascii_digit()).count();
        let tail = &after[digits..];
        let tail_ok = tail
            .iter()
            .position(|&b| b == b';')
            .map_or(tail, |p| &tail[..p])
            .iter()
            .all(|b| b.is_ascii_whitespace());
        let given = std::str::from_utf8(&after[..digits])
            .ok()
            .and_then(|d| d.parse::<u32>().ok());
        if digits == 0 || !tail_ok || given != Some(u32::from(expected)) {
            return None;
        }
    }
    let mut body = trim(&line[..end]);
    let mut number = None;
    if let [b'N' | b'n', rest @ ..] = body {
        let digits = rest.iter().take_while(|b| b.is_ascii_digit()).count();
        if digits > 0 {
            number = std::str::from_utf8(&rest[..digits])
                .ok()
                .and_then(|d| d.parse::<u64>().ok());
            body = trim(&rest[digits..]);
        }
    }
    Some((number, body))
}

/// Whether a line carries a `*` checksum outside quotes (RRF reads one only after `N`).
pub(super) fn has_checksum(line: &[u8]) -> bool {
    let mut in_quotes = false;
    for &b in line {
        match b {
            b'"' => in_quotes = !in_quotes,
            b';' if !in_quotes => return false,
            b'*' if !in_quotes => return true,
            _ => {}
        }
    }
    false
}

pub(super) fn trim(mut b: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = b {
        if first.is_ascii_whitespace() {
            b = rest;
        } else {
            break;
        }
    }
    while let [rest @ .., last] = b {
        if last.is_ascii_whitespace() {
            b = rest;
        } else {
            break;
        }
    }
    b
}

pub(super) fn bad_command(body: &[u8]) -> String {
    let shown: String = String::from_utf8_lossy(body)
        .chars()
        .map(|c| if c.is_control() { '?' } else { c })
        .take(MAX_LINE)
        .collect();
    format!("Bad command: {shown}")
}

/// Parses one command. `Err` is the whole error message (after `Error: `).
pub(super) fn parse(body: &[u8]) -> Result<Command, String> {
    let mut i = 0;
    let letter = match body.first() {
        Some(b) if matches!(b.to_ascii_uppercase(), b'G' | b'M' | b'T') => {
            b.to_ascii_uppercase() as char
        }
        _ => return Err(bad_command(body)),
    };
    i += 1;
    let digits = body[i..].iter().take_while(|b| b.is_ascii_digit()).count();
    let number = if digits > 0 {
        let n = std::str::from_utf8(&body[i..i + digits])
            .ok()
            .and_then(|d| d.parse::<u32>().ok())
            .filter(|&n| n < 100_000)
            .ok_or_else(|| bad_command(body))?;
        i += digits;
        Some(n)
    } else if letter == 'T' {
        None
    } else {
        return Err(bad_command(body));
    };
    let mut fraction = None;
    if body.get(i) == Some(&b'.') {
        let d = body[i + 1..]
            .iter()
            .take_while(|b| b.is_ascii_digit())
            .count();
        if d == 0 {
            return Err(bad_command(body));
        }
        fraction = std::str::from_utf8(&body[i + 1..i + 1 + d])
            .ok()
            .and_then(|d| d.parse::<u32>().ok())
            .filter(|&f| f < 100);
        if fraction.is_none() {
            return Err(bad_command(body));
        }
        i += 1 + d;
    }
    let mut cmd = Command {
        letter,
        number,
        fraction,
        params: Vec::new(),
    };
    let name = cmd.name();
    // Parameters: a letter, then a number, a quoted string, or nothing.
    while i < body.len() {
        let b = body[i];
        if b.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if !b.is_ascii_alphabetic() {
            return Err(format!(
                "{name}: unexpected character '{}' at column {}",
                if b.is_ascii_graphic() { b as char } else { '?' },
                i + 1
            ));
        }
        let c = b.to_ascii_uppercase() as char;
        i += 1;
        let value = match body.get(i) {
            Some(b'"') => {
                let mut s = Vec::new();
                i += 1;
                loop {
                    match body.get(i) {
                        None => return Err(format!("{name}: unterminated string")),
                        Some(b'"') if body.get(i + 1) == Some(&b'"') => {
                            s.push(b'"');
                            i += 2;
                        }
                        Some(b'"') => {
                            i += 1;
                            break;
                        }
                        Some(&ch) => {
                            s.push(ch);
                            i += 1;
                        }
                    }
                }
                Arg::Str(String::from_utf8_lossy(&s).into_owned())
            }
            Some(b'{') => {
                return Err(format!(
                    "{name}: expressions are not supported by the simulator"
                ))
            }
            Some(b) if b.is_ascii_digit() || matches!(b, b'+' | b'-' | b'.') => {
                let n = body[i..]
                    .iter()
                    .take_while(|b| b.is_ascii_digit() || matches!(b, b'+' | b'-' | b'.'))
                    .count();
                let t = String::from_utf8_lossy(&body[i..i + n]).into_owned();
                i += n;
                Arg::Number(t)
            }
            _ => Arg::Empty,
        };
        if !cmd.params.iter().any(|(l, _)| *l == c) {
            cmd.params.push((c, value));
        }
    }
    Ok(cmd)
}
