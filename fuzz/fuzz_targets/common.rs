//! What the targets share: the pipeline on one input and the checks every generated program
//! must pass (the compile targets).

use std::path::Path;

use labrun::codegen::{Options, MAX_LINE};
use labrun::diag::Style;
use labrun::driver::{compile_bytes, gcode};
use labrun::syntax::Format;

/// Runs one input. (A single place for what every target does around an input.)
pub fn run(f: impl FnOnce()) {
    f();
}

/// Any bytes through decode, parse, plan and codegen as `labrun gcode` runs them: a plan that
/// compiles must generate, and its program must be safe to send; every diagnostic must render.
pub fn compile(data: &[u8], format: Format) {
    match compile_bytes("fuzz", data, format, Path::new(""), None) {
        Ok(c) => {
            let program = gcode(&c, Options::default()).expect("a compiled plan generates");
            assert_safe(program.text());
            let _ = c.warnings.render(Style::Plain { width: 80 });
        }
        Err(d) => {
            let _ = d.render(Style::Plain { width: 80 });
        }
    }
}

/// Panics unless every line of a generated program is one RRF reads as labrun means it: at
/// most `MAX_LINE` bytes, ASCII, no `*` (a checksum), and absolute: no `G91`, `G92` or `M83`
/// anywhere outside a quoted string or comment (a line may end at `\n` or `\r`).
pub fn assert_safe(text: &str) {
    for line in text.split(['\n', '\r']) {
        assert!(
            line.len() <= MAX_LINE,
            "a line over {MAX_LINE} bytes: {line:?}"
        );
        assert!(line.is_ascii(), "a line that is not ASCII: {line:?}");
        assert!(
            !line.contains('*'),
            "a `*` would start a checksum: {line:?}"
        );
        // The code outside quoted strings, up to a comment.
        let mut code = String::new();
        let mut quoted = false;
        for c in line.chars() {
            match c {
                '"' => {
                    quoted = !quoted;
                    code.push(' ');
                }
                ';' if !quoted => break,
                _ if quoted => {}
                _ => code.push(c),
            }
        }
        for word in code.split_ascii_whitespace() {
            let mut chars = word.chars();
            let letter = chars.next().map(|c| c.to_ascii_uppercase());
            let digits: String = chars.take_while(char::is_ascii_digit).collect();
            let number = digits.parse::<u32>().ok();
            let relative = matches!(
                (letter, number),
                (Some('G'), Some(91 | 92)) | (Some('M'), Some(83))
            );
            assert!(
                !relative,
                "a relative or counter command `{word}`: {line:?}"
            );
        }
    }
}
