//! What a board's reply says, read from its text (everything before its `ok`) as a
//! transport sees it.

/// One reply, read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer<'a> {
    /// The command ran; this is its answer (often empty).
    Done(&'a str),
    /// The board refused it: its `Error:` line, trimmed.
    Refused(&'a str),
    /// The board does not support it and went on without it: its `Warning:` line. labrun
    /// sends only commands it means, so the host treats this as a refusal too.
    Ignored(&'a str),
}

/// Reads a reply's text: an `Error:` line anywhere is a refusal; a warning that a command
/// is not supported is [`Answer::Ignored`]; anything else, other warnings included, is the
/// command's answer.
///
/// ```
/// use labrun::rrf::{read_reply, Answer};
///
/// assert_eq!(read_reply("X:1.000 Y:2.000"), Answer::Done("X:1.000 Y:2.000"));
/// assert_eq!(
///     read_reply("Error: G1: insufficient axes homed"),
///     Answer::Refused("Error: G1: insufficient axes homed")
/// );
/// ```
pub fn read_reply(text: &str) -> Answer<'_> {
    if let Some(e) = text.lines().find(|l| l.trim_start().starts_with("Error:")) {
        return Answer::Refused(e.trim());
    }
    if let Some(w) = text
        .lines()
        .find(|l| l.trim_start().starts_with("Warning:") && l.contains("not supported"))
    {
        return Answer::Ignored(w.trim());
    }
    Answer::Done(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_anywhere_refuse_and_unsupported_warnings_are_ignored_commands() {
        assert_eq!(read_reply(""), Answer::Done(""));
        assert_eq!(
            read_reply("X:1 Y:2\n  Error: G1: insufficient axes homed"),
            Answer::Refused("Error: G1: insufficient axes homed")
        );
        assert_eq!(
            read_reply("Warning: M5555: command is not supported"),
            Answer::Ignored("Warning: M5555: command is not supported")
        );
        assert_eq!(
            read_reply("Warning: heater 0 is off"),
            Answer::Done("Warning: heater 0 is off")
        );
    }
}
