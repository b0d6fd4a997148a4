//! Makes user text safe inside a G-code comment or a quoted RRF string.

/// Maps user text to characters that cannot end a comment (`;` starts one, a newline ends the
/// line), start a checksum (`*`), end or escape a quoted string (`"`, `'`, `\`), or open an
/// RRF expression (`{`, `}`). Whitespace runs become one space; the result is ASCII and at
/// most `max` characters (cut with `...`).
pub fn sanitize_text(s: &str, max: usize) -> String {
    let mut out = String::with_capacity(s.len().min(max.saturating_add(3)));
    let mut space = false;
    for c in s.chars() {
        let mapped: &str = match c {
            c if c.is_whitespace() || c.is_control() => {
                space = true;
                continue;
            }
            'µ' | 'μ' => "u",
            '×' => "x",
            '°' => "deg",
            '–' | '—' => "-",
            '"' | '\'' | '‘' | '’' | '“' | '”' => "`",
            ';' => ",",
            '*' => "x",
            '\\' => "/",
            '{' | '[' => "(",
            '}' | ']' => ")",
            c if c.is_ascii_graphic() => {
                let mut buf = [0u8; 4];
                let s: &str = c.encode_utf8(&mut buf);
                push(&mut out, &mut space, s);
                continue;
            }
            _ => "?",
        };
        push(&mut out, &mut space, mapped);
    }
    if out.chars().count() > max {
        let cut: String = out.chars().take(max.saturating_sub(3)).collect();
        return format!("{}...", cut.trim_end());
    }
    out
}

fn push(out: &mut String, space: &mut bool, s: &str) {
    if *space && !out.is_empty() {
        out.push(' ');
    }
    *space = false;
    out.push_str(s);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_text_passes() {
        assert_eq!(
            sanitize_text("Move the supernatant to rack.B1", 200),
            "Move the supernatant to rack.B1"
        );
    }

    #[test]
    fn nothing_can_escape() {
        let nasty = "done\"\nG91\nG1 Z-50 ; *12 {var.x} \\ \r M112";
        let s = sanitize_text(nasty, 500);
        for bad in ['"', '\n', '\r', ';', '*', '{', '}', '\\', '\''] {
            assert!(!s.contains(bad), "{bad:?} survived in {s:?}");
        }
        assert_eq!(s, "done` G91 G1 Z-50 , x12 (var.x) / M112");
    }

    #[test]
    fn units_become_ascii_and_text_is_cut() {
        assert_eq!(
            sanitize_text("600 µL at 6708 ×g, 4 °C", 100),
            "600 uL at 6708 xg, 4 degC"
        );
        assert_eq!(sanitize_text("abcdefghij", 8), "abcde...");
        assert!(sanitize_text("日本語", 10).is_ascii());
    }
}
