//! The hostile corpus, `protocols/hostile/`: inputs written to break labrun (numbers that
//! overflow or are not numbers, negative and zero quantities everywhere, 10^6 and 10^12
//! repeats, nesting at and past the limit, look-alike and invisible characters, G-code and
//! terminal escapes in every string a user writes, files that are not UTF-8 text). Each
//! must be refused with a diagnostic: an error first whose code the file's first line names
//! (`# expect: labrun::…`), every problem coded and labelled inside the source, drawn
//! plain and bounded, in bounded time, and without G-code. The rendered diagnostics
//! are snapshot-tested (plain, 80 columns). Files too large to commit are made here.

mod common;

use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use common::{expected_code, refused, rel, root};
use labrun::diag::Diagnostics;
use labrun::driver::compile_bytes;
use labrun::syntax::Format;

/// Longer than any input may take to be refused (a debug build, on a loaded machine).
const PATIENCE: Duration = Duration::from_secs(60);

/// Runs `f` on its own thread and fails the test if it does not finish in time, so that a
/// hang is reported as one instead of stalling the suite.
fn in_time<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(PATIENCE)
        .unwrap_or_else(|_| panic!("{what}: no answer within {PATIENCE:?} (a hang or a panic)"))
}

/// What every refusal must be: an error, every problem coded and labelled within its
/// source, and a rendering with no colour or control character that stays small.
fn check_refusal(what: &str, d: &Diagnostics, rendered: &str) {
    assert!(d.has_errors(), "{what}: no error:\n{rendered}");
    for p in d.problems() {
        assert!(p.code.starts_with("labrun::"), "{what}: code {}", p.code);
        assert!(!p.spans.is_empty(), "{what}: {} has no label", p.code);
        for s in &p.spans {
            assert!(
                s.start <= s.end && s.end <= p.source_len,
                "{what}: {} labels {s:?}, outside its source of {} bytes",
                p.code,
                p.source_len
            );
        }
    }
    assert_eq!(
        labrun::diag::shown(rendered, usize::MAX),
        rendered,
        "{what}: the rendering holds a control or invisible character"
    );
    assert!(
        rendered.len() < 16 * 1024,
        "{what}: {} bytes of diagnostics",
        rendered.len()
    );
}

#[test]
fn hostile_protocols() {
    std::env::set_current_dir(root()).expect("crate root");
    insta::glob!("../protocols/hostile", "*.{proto,yaml}", |path| {
        let rel = rel(path);
        let name = rel.display().to_string();
        let bytes = std::fs::read(path).expect("fixture");
        let code =
            expected_code(&bytes).unwrap_or_else(|| panic!("{name} lacks its `# expect:` line"));
        let (d, rendered) = in_time(&name, move || refused(&rel));
        assert_eq!(d.codes()[0], code, "{name}:\n{rendered}");
        check_refusal(&name, &d, &rendered);
        insta::assert_snapshot!(rendered);
    });
}

#[test]
fn the_hostile_corpus_has_at_least_50_protocols() {
    let files = common::protocols_in("protocols/hostile");
    assert!(files.len() >= 50, "only {} hostile protocols", files.len());
    // Small enough to commit: the large inputs are made by the tests below.
    for f in &files {
        let len = std::fs::metadata(f).unwrap().len();
        assert!(len < 8 * 1024, "{}: {len} bytes", rel(f).display());
    }
}

/// Every file of the corpus through the binary: `check` and `gcode` exit 1 with the
/// expected code on stderr (not 101, a panic), and `gcode` writes no G-code.
#[test]
#[cfg(feature = "sim-server")]
fn the_command_line_refuses_every_hostile_protocol() {
    // Two at a time: each is a process of its own, and most of its time is start-up.
    let files = common::protocols_in("protocols/hostile");
    let (even, odd): (Vec<_>, Vec<_>) = files.iter().enumerate().partition(|(i, _)| i % 2 == 0);
    std::thread::scope(|s| {
        for half in [even, odd] {
            s.spawn(move || {
                for (_, path) in half {
                    refused_by_the_command_line(path);
                }
            });
        }
    });
}

#[cfg(feature = "sim-server")]
fn refused_by_the_command_line(path: &std::path::Path) {
    let rel = rel(path);
    let file = rel.to_string_lossy().into_owned();
    let code = expected_code(&std::fs::read(path).unwrap()).unwrap();
    for cmd in ["check", "gcode"] {
        let o = common::labrun(&[cmd, &file]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{cmd} {file}:\n{err}");
        assert!(err.contains(&code), "{cmd} {file}: no {code} in\n{err}");
        assert!(!err.contains("panicked"), "{cmd} {file}:\n{err}");
        if cmd == "gcode" {
            assert!(o.stdout.is_empty(), "{file}: G-code was written");
        }
    }
}

/// Compiles generated text as a file of the given name would be.
fn compile(name: &str, bytes: Vec<u8>) -> (Diagnostics, String) {
    let what = name.to_owned();
    let d = in_time(name, move || {
        let format = Format::from_path(&what);
        match compile_bytes(&what, &bytes, format, Path::new(""), None) {
            Ok(_) => panic!("{what} compiled"),
            Err(d) => d,
        }
    });
    let rendered = d.render(common::SNAPSHOT_STYLE);
    check_refusal(name, &d, &rendered);
    (d, rendered)
}

/// The generated inputs, by name.
fn regenerate(name: &str) -> Vec<u8> {
    let step = |body: &str| format!("protocol \"big\" {{\n  step \"s\" {{\n{body}\n  }}\n}}\n");
    match name {
        // 5 MB of well-formed steps: past the 4 MiB limit.
        "five_megabytes.proto" => {
            let mut t = String::from("protocol \"big\" {\n");
            while t.len() < 5_000_000 {
                t.push_str("  step \"s\" { wait 1 s }\n");
            }
            t.push_str("}\n");
            t.into_bytes()
        }
        // A tube named with 100,000 letters, then used.
        "long_identifier.proto" => {
            let name = "a".repeat(100_000);
            format!("protocol \"p\" {{\n  tube {name} 1 mL at rack.A1\n  step \"s\" {{ unload {name} }}\n}}\n")
                .into_bytes()
        }
        // A line of 300,000 characters with the mistake at its end (miette panicked on a
        // label that far right).
        "long_line.proto" => {
            step(&format!("    wait 1 s{}wait -1 s", " ".repeat(300_000))).into_bytes()
        }
        // A pause message of 200,000 characters.
        "long_string.proto" => step(&format!("    pause \"{}\"", "x".repeat(200_000))).into_bytes(),
        // A comment of 1 MB, then a mistake on the next line.
        "long_comment.proto" => {
            step(&format!("    # {}\n    wait 0 s", "#".repeat(1_000_000))).into_bytes()
        }
        // The YAML form: a tube name of 100,000 letters.
        "long_identifier.yaml" => format!(
            "protocol: p\ntubes:\n  - name: {}\n    volume: 1 mL\n",
            "b".repeat(100_000)
        )
        .into_bytes(),
        other => panic!("no generated input {other}"),
    }
}

#[test]
fn a_five_megabyte_protocol_is_refused_unread() {
    let (d, _) = compile("five_megabytes.proto", regenerate("five_megabytes.proto"));
    assert_eq!(d.codes(), ["labrun::syntax::too_large"]);
    // And from a file, which the driver reads only up to the limit.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("five_megabytes.proto");
    std::fs::write(&path, regenerate("five_megabytes.proto")).unwrap();
    let d = labrun::driver::compile_file(&path, None).expect_err("too large");
    assert_eq!(d.codes(), ["labrun::syntax::too_large"]);
}

#[test]
fn an_identifier_of_100k_characters_is_refused_briefly() {
    for name in ["long_identifier.proto", "long_identifier.yaml"] {
        let (d, rendered) = compile(name, regenerate(name));
        assert_eq!(
            d.codes()[0],
            "labrun::syntax::too_long",
            "{name}:\n{rendered}"
        );
        assert!(rendered.contains("100000 characters"), "{rendered}");
    }
}

#[test]
fn overlong_lines_are_shown_as_a_window() {
    let (d, rendered) = compile("long_line.proto", regenerate("long_line.proto"));
    assert_eq!(d.codes(), ["labrun::plan::duration"], "{rendered}");
    assert!(rendered.contains("wait -1 s"), "{rendered}");
    assert!(rendered.contains('…'), "{rendered}");
    let (d, rendered) = compile("long_string.proto", regenerate("long_string.proto"));
    assert_eq!(d.codes(), ["labrun::syntax::too_long"], "{rendered}");
    let (d, rendered) = compile("long_comment.proto", regenerate("long_comment.proto"));
    assert_eq!(d.codes(), ["labrun::plan::duration"], "{rendered}");
}

/// Just under the limits is fine: 32 levels of nesting, a repeat of 200,000 steps.
#[test]
fn just_under_the_limits_compiles() {
    let nested = |open: &str, close: &str, n: usize| {
        format!(
            "protocol \"deep\" {{\n  step \"deep\" {{\n    {} wait 1 s {}\n  }}\n}}\n",
            open.repeat(n),
            close.repeat(n)
        )
    };
    let text = nested("repeat 1 { ", "} ", 30);
    let c = compile_bytes(
        "deep.proto",
        text.as_bytes(),
        Format::Proto,
        Path::new(""),
        None,
    )
    .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)));
    assert!(c.plan.steps.len() >= 2);
    let mut yaml = String::from("protocol: deep\nsteps:\n  - step: deep\n    do:\n");
    let mut indent = "      ".to_owned();
    for _ in 0..30 {
        yaml.push_str(&format!("{indent}- repeat: 1\n{indent}  do:\n"));
        indent.push_str("    ");
    }
    yaml.push_str(&format!("{indent}- wait: 1 s\n"));
    compile_bytes(
        "deep.yaml",
        yaml.as_bytes(),
        Format::Yaml,
        Path::new(""),
        None,
    )
    .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)));
    let wide = "protocol \"wide\" {\n  step \"s\" {\n    repeat 199990 { wait 1 s }\n  }\n}\n";
    let c = in_time("wide", move || {
        compile_bytes(
            "wide.proto",
            wide.as_bytes(),
            Format::Proto,
            Path::new(""),
            None,
        )
        .map(|c| c.plan.steps.len())
        .map_err(|d| d.render(common::SNAPSHOT_STYLE))
    });
    assert!(c.unwrap() > 199_990);
}
