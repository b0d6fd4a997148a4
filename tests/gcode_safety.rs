//! The G-code every protocol produces is checked line by line by a small independent reader
//! of RRF G-code: only known commands, absolute positioning only (so any line is safe to send
//! twice), every target inside the soft limits at any rotor angle, no line over 255
//! characters, and no user text that escapes its comment or string.

mod common;

use labrun::codegen::Options;
use labrun::driver::{compile_bytes, compile_file, gcode};
use labrun::machine::Machine;
use labrun::syntax::Format;

/// Commands labrun may emit. Anything that changes a mode (G91, M83), a counter (G92, M110)
/// or the board's state in a way a repeat would compound is absent.
const ALLOWED: &[&str] = &[
    "G1", "G4", "G21", "G28", "G90", "M42", "M280", "M291", "M400", "M564", "M950", "set",
];

/// Splits a line into its command and its comment, honouring RRF quoted strings ("" is an
/// escaped quote inside one).
fn split(line: &str) -> (String, Option<String>) {
    let mut code = String::new();
    let mut in_str = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if in_str && chars.peek() == Some(&'"') => {
                code.push_str("\"\"");
                chars.next();
            }
            '"' => {
                in_str = !in_str;
                code.push(c);
            }
            ';' if !in_str => return (code.trim().to_owned(), Some(chars.collect())),
            _ => code.push(c),
        }
    }
    assert!(!in_str, "unterminated string in {line:?}");
    (code.trim().to_owned(), None)
}

fn check_program(text: &str, m: &Machine, what: &str) {
    let axes = &m.gantry.axes;
    let mut absolute = false;
    let power = format!("P{}", m.ports.centrifuge_power.port);
    // The board's fallback deadline (seconds from when it was set), and the time dwelt
    // since the centrifuge went on, while it is on.
    let mut deadline: Option<f64> = None;
    let mut on_for: Option<f64> = None;
    let mut armed: Option<f64> = None;
    for (n, line) in text.lines().enumerate() {
        let at = format!("{what}:{}: {line:?}", n + 1);
        assert!(line.len() <= 255, "{at}: longer than RRF accepts");
        assert!(!line.contains('*'), "{at}: `*` would start a checksum");
        assert!(line.is_ascii(), "{at}: not ASCII");
        let (code, _comment) = split(line);
        if code.is_empty() {
            continue;
        }
        let word = code.split_whitespace().next().unwrap();
        assert!(
            ALLOWED.contains(&word),
            "{at}: `{word}` is not a command labrun may send"
        );
        match word {
            "G90" => absolute = true,
            "G1" => {
                assert!(absolute, "{at}: a move before G90");
                for field in code.split_whitespace().skip(1) {
                    let (axis, value) = field.split_at(1);
                    let v: f64 = value
                        .parse()
                        .unwrap_or_else(|_| panic!("{at}: bad number in {field}"));
                    let range = match axis {
                        "X" => axes.x,
                        "Y" => axes.y,
                        "Z" => axes.z,
                        "A" => axes.a,
                        "F" => {
                            assert!(v > 0.0, "{at}: feed rate");
                            continue;
                        }
                        _ => panic!("{at}: unexpected word {field}"),
                    };
                    assert!(
                        range.contains(v),
                        "{at}: {axis}{v} outside {}..{}",
                        range.min,
                        range.max
                    );
                }
            }
            "set" => {
                // The one meta-command: the board's own deadline for the centrifuge, a
                // whole number of seconds of uptime from now, or none. No braces, quotes or
                // other variables, so nothing a user wrote can reach it.
                let words: Vec<&str> = code.split_whitespace().collect();
                let ok = match words.as_slice() {
                    ["set", "global.labrun_off_at", "=", "0"] => true,
                    ["set", "global.labrun_off_at", "=", "state.upTime", "+", n] => {
                        deadline = n.parse::<u32>().ok().map(f64::from);
                        deadline.is_some_and(|n| n > 0.0)
                    }
                    _ => false,
                };
                assert!(ok, "{at}: a `set` labrun does not send");
            }
            "M42" if code.split_whitespace().nth(1) == Some(power.as_str()) => {
                let on = !code.ends_with(" S0");
                if on {
                    // The board switches it off on its own should the host go: armed first.
                    armed = deadline.take();
                    assert!(armed.is_some(), "{at}: the centrifuge on, no deadline set");
                    on_for = Some(0.0);
                } else if let (Some(t), Some(d)) = (on_for.take(), armed.take()) {
                    // The deadline is past the spin (upTime counts whole seconds, so it may
                    // fire up to a second early), so the fallback never cuts a spin short.
                    assert!(t + 1.0 < d, "{at}: a {t} s spin, the fallback after {d} s");
                }
            }
            "G4" => {
                if let Some(t) = on_for.as_mut() {
                    let s: f64 = code
                        .split_whitespace()
                        .find_map(|w| w.strip_prefix('S'))
                        .and_then(|v| v.parse().ok())
                        .unwrap_or_else(|| panic!("{at}: a dwell while spinning not in seconds"));
                    assert!(
                        s <= m.centrifuge.spin_slice_s + 1e-9,
                        "{at}: a dwell of {s} s while the centrifuge is on, longer than a slice"
                    );
                    *t += s;
                }
            }
            "M291" => {
                // One P"…" and one R"…", whose contents hold no quote at all.
                let quotes = code.matches('"').count();
                assert_eq!(quotes, 4, "{at}: a message broke out of its string");
            }
            _ => {}
        }
    }
    assert!(absolute, "{what}: never sets G90");
}

#[test]
fn every_protocol_is_safe_at_every_rotor_angle() {
    std::env::set_current_dir(common::root()).unwrap();
    for path in common::protocols() {
        let rel = common::rel(&path);
        let c = compile_file(&rel, None).expect("compiles");
        for deg in (0..360).step_by(15) {
            let program = gcode(
                &c,
                Options {
                    rotor_deg: deg as f64,
                },
            )
            .expect("G-code");
            check_program(
                &program.render(),
                &c.machine,
                &format!("{} at {deg}°", rel.display()),
            );
        }
    }
}

/// `text` inside double quotes: `"` and `\\` escaped, and every character that is not
/// printable ASCII written with `code` (both the language and YAML read the result back
/// as `text`).
fn escaped(text: &str, code: impl Fn(char) -> String) -> String {
    text.chars()
        .map(|c| match c {
            '"' | '\\' => format!("\\{c}"),
            ' '..='~' => c.to_string(),
            c => code(c),
        })
        .collect()
}

/// A protocol whose name, step name and pause message are all `text` (escaped as the
/// language's strings are).
fn with_strings(text: &str) -> Vec<u8> {
    let esc = escaped(text, |c| format!("\\u{{{:x}}}", c as u32));
    format!(
        "protocol \"{esc}\" {{\n  tube s 1 mL at rack.A1 color red\n  tube b 1 mL at rack.A2 color blue\n  step \"{esc}\" {{\n    pause \"{esc}\"\n    load s into bucket 1\n    load b into bucket 2\n    spin 10000 rpm for 10 s\n    unload s\n    unload b\n  }}\n}}\n"
    )
    .into_bytes()
}

/// The same in YAML, as double-quoted scalars.
fn with_yaml_strings(text: &str) -> Vec<u8> {
    let q = format!("\"{}\"", escaped(text, |c| format!("\\U{:08x}", c as u32)));
    format!(
        "protocol: {q}\ntubes:\n  - {{name: s, volume: 1 mL, at: rack.A1, color: red}}\n  - {{name: b, volume: 1 mL, at: rack.A2, color: blue}}\nsteps:\n  - step: {q}\n    do:\n      - pause: {q}\n      - load: s\n        into: bucket 1\n      - load: b\n        into: bucket 2\n      - spin: 10000 rpm\n        for: 10 s\n      - unload: s\n      - unload: b\n"
    )
    .into_bytes()
}

fn compile_text(
    name: &str,
    bytes: &[u8],
) -> Result<labrun::driver::Compiled, labrun::diag::Diagnostics> {
    compile_bytes(
        name,
        bytes,
        Format::from_path(name),
        std::path::Path::new(""),
        None,
    )
}

/// Text that could mean something to RRF is made safe on its way into G-code: in a comment
/// or an M291 string it cannot end the line, start a comment or a checksum, close the
/// string, or open an expression.
#[test]
fn user_strings_cannot_inject_gcode() {
    let hostile = [
        "ok ; M112",
        "a*57",
        "x\" R\"y\" S0 ; G91",
        "{global.x}\\",
        "M112",
        "G91 G92 Z0 M83",
        "\\nM112",
        "{var.y} ; G1 Z-100 ; \"",
        "'quoted' `ticked` [bracket]",
        "end\tG91",
        "\u{200B}zero width, escaped",
        "\u{FEFF}no-break, escaped",
    ];
    for h in hostile {
        for (name, bytes) in [
            ("hostile.proto", with_strings(h)),
            ("hostile.yaml", with_yaml_strings(h)),
        ] {
            let c = compile_text(name, &bytes)
                .unwrap_or_else(|d| panic!("{name} {h:?}: {}", d.render(common::SNAPSHOT_STYLE)));
            let program = gcode(&c, Options::default()).unwrap().render();
            check_program(&program, &c.machine, &format!("{name} {h:?}"));
            for line in program.lines() {
                let (code, _) = split(line);
                assert!(
                    !code.starts_with("G91")
                        && !code.starts_with("G92")
                        && !code.starts_with("M83")
                        && !code.starts_with("M112"),
                    "{h:?} injected {line:?}"
                );
                assert!(!code.contains('{'), "{h:?}: an expression in {line:?}");
            }
        }
    }
}

/// A line break, a control character or a direction-changing one in any string is refused
/// outright, even written as an escape: it would end the G-code line, or act on the
/// operator's terminal, wherever the text went.
#[test]
fn line_breaks_and_control_characters_in_strings_are_refused() {
    let hostile = [
        "done\"\nG91\nG1 Z-100",
        "line\rG92 Z0",
        "\u{2028}G91\u{2029}",
        "ok\u{85}M112",
        "ok\0M112",
        "\u{1b}[2J\u{1b}]0;title\u{7}",
        "\u{202E}reversed",
    ];
    for h in hostile {
        for (name, bytes) in [
            ("hostile.proto", with_strings(h)),
            ("hostile.yaml", with_yaml_strings(h)),
        ] {
            let d = compile_text(name, &bytes).expect_err(h);
            assert_eq!(
                d.codes()[0],
                "labrun::syntax::control",
                "{name} {h:?}: {}",
                d.render(common::SNAPSHOT_STYLE)
            );
        }
    }
}

#[test]
fn the_checker_catches_what_it_should() {
    let m = labrun::machine::load_machine(labrun::machine::builtin("benchtop").unwrap()).unwrap();
    let bad = [
        "G90\nG91\n",
        "G90\nG1 X999\n",
        "G1 X10\n",
        "G90\nM291 P\"a\"\"\" R\"b\" S2\n",
        "G90\nG92 Z0\n",
    ];
    for text in bad {
        let caught = std::panic::catch_unwind(|| check_program(text, &m, "sample"));
        assert!(caught.is_err(), "{text:?} passed the checker");
    }
}
