//! Lines as the host frames them, and the board's limits on what it takes.

/// RepRapFirmware refuses a longer command (the line as sent, without its line ending).
pub const MAX_LINE: usize = 255;

/// RRF's network input buffer (`GCodeInputBufferSize`): `rr_gcode` takes a text only if its
/// length plus one fits into what is free of it.
pub const INPUT_BUFFER: usize = 256;

/// The board's global variable that holds when it must switch the centrifuge off on its
/// own, in seconds of `state.upTime` (0: no deadline). `config.g` declares it and
/// `sys/daemon.g` watches it (`examples/duet/`); labrun's header sets it to 0, and every spin
/// sets it to the spin's end before the centrifuge goes on, so that a host that dies
/// mid-spin leaves a board that still switches the centrifuge off at the end.
pub const OFF_AT_GLOBAL: &str = "labrun_off_at";

/// The XOR checksum a RepRap host computes over a line up to its `*`.
pub fn checksum(text: &str) -> u8 {
    text.bytes().fold(0, |a, b| a ^ b)
}

/// A command framed as a careful host sends it: `N<n> <command>*<checksum>`.
///
/// ```
/// assert_eq!(labrun::rrf::with_line_number(3, "T0"), "N3 T0*57");
/// ```
pub fn with_line_number(n: u64, command: &str) -> String {
    let body = format!("N{n} {command}");
    let cs = checksum(&body);
    format!("{body}*{cs}")
}

/// Is this line an M112 as RRF's input scan sees one: after leading blanks, `M112` (either
/// case of M), then the end, a blank, a control character or `;`. The board acts on such a
/// line the moment it arrives, ahead of everything queued (`CheckForUrgentCommand`).
pub fn is_emergency_stop(line: &str) -> bool {
    let b = line.trim_start_matches(|c: char| c <= ' ').as_bytes();
    b.len() >= 4
        && b[0].eq_ignore_ascii_case(&b'M')
        && &b[1..4] == b"112"
        && b.get(4).is_none_or(|&c| c <= b' ' || c == b';')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_carry_the_number_and_the_xor_of_everything_before_the_star() {
        // 'N' ^ '3' ^ ' ' ^ 'T' ^ '0' = 0x4E ^ 0x33 ^ 0x20 ^ 0x54 ^ 0x30 = 0x39 = 57.
        assert_eq!(with_line_number(3, "T0"), "N3 T0*57");
        assert_eq!(checksum(""), 0);
    }

    #[test]
    fn emergency_stops_are_recognised_as_the_board_scans_them() {
        for l in ["M112", "  m112", "M112 ; stop", "M112;", "\tM112\r"] {
            assert!(is_emergency_stop(l), "{l:?}");
        }
        for l in ["M1120", "G1 M112", "M11", "", "M 112", "N5 M112*9"] {
            assert!(!is_emergency_stop(l), "{l:?}");
        }
    }
}
