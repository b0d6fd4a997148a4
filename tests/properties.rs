//! Properties: the front ends and the planner never panic on any input, every protocol
//! that compiles produces G-code, and protocols valid by construction compile.

use labrun::codegen::Options;
use labrun::driver::{compile_bytes, gcode};
use labrun::syntax::Format;
use proptest::prelude::*;

fn run(bytes: &[u8], format: Format) {
    match compile_bytes("prop", bytes, format, std::path::Path::new(""), None) {
        Ok(c) => {
            gcode(&c, Options::default()).expect("a compiled plan always has G-code");
        }
        // Drawing the diagnostics must not panic either, whatever the text holds.
        Err(d) => {
            let shown = d.render(labrun::diag::Style::Plain { width: 80 });
            assert!(!shown.contains('\u{1b}'));
        }
    }
}

/// Words of the language, so that random sequences get deep into the grammar.
const WORDS: &[&str] = &[
    "protocol",
    "\"p\"",
    "{",
    "}",
    "machine",
    "\"benchtop\"",
    "let",
    "=",
    "tube",
    "a",
    "b",
    "at",
    "rack.A1",
    "rack.A2",
    "rack.Z9",
    "color",
    "red",
    "step",
    "\"s\"",
    "repeat",
    "3",
    "0",
    "detect",
    "home",
    "load",
    "into",
    "bucket",
    "any",
    "opposite",
    "1",
    "2",
    "unload",
    "to",
    "spin",
    "10000 rpm",
    "6708 xg",
    "for",
    "1 min",
    "-5 s",
    "0 s",
    "wait",
    "pause",
    "\"msg\"",
    "fill",
    "place",
    "1.5 mL",
    "600 uL",
    "1e999",
    "#",
    "\n",
    "\"",
    "\\",
    "µL",
    "×g",
];

fn soup() -> impl Strategy<Value = String> {
    prop::collection::vec(prop::sample::select(WORDS), 0..60).prop_map(|w| w.join(" "))
}

/// Well-formed protocols with random loads, spins and unloads on the benchtop machine.
fn shaped() -> impl Strategy<Value = String> {
    let action = prop_oneof![
        Just("detect".to_owned()),
        Just("home".to_owned()),
        (
            prop::sample::select(&["a", "b", "c"][..]),
            prop_oneof![
                Just("any".to_owned()),
                Just("opposite a".to_owned()),
                (0u8..4).prop_map(|n| n.to_string())
            ]
        )
            .prop_map(|(t, b)| format!("load {t} into bucket {b}")),
        prop::sample::select(&["a", "b", "c"][..]).prop_map(|t| format!("unload {t}")),
        (
            prop::sample::select(&["10000 rpm", "6708 xg", "5000 xg"][..]),
            1u32..300
        )
            .prop_map(|(s, d)| format!("spin {s} for {d} s")),
        (1u32..100).prop_map(|d| format!("wait {d} s")),
        Just("pause \"check\"".to_owned()),
        (prop::sample::select(&["a", "b", "c"][..]), 0u32..2500)
            .prop_map(|(t, v)| format!("fill {t} to {v} uL")),
    ];
    prop::collection::vec(action, 0..30).prop_map(|acts| {
        format!(
            "protocol \"p\" {{\n tube a 600 uL at rack.A1\n tube b 600 uL at rack.A2\n tube c 300 uL at rack.B1\n step \"s\" {{\n {}\n }}\n}}\n",
            acts.join("\n ")
        )
    })
}

/// Protocols valid by construction: rounds of two tubes of one volume and different colours
/// loaded opposite each other, spun, unloaded, then a wait, a pause, or a pause and both
/// refilled alike.
fn valid() -> impl Strategy<Value = String> {
    let after = prop_oneof![
        (1u32..100).prop_map(|d| format!("wait {d} s")),
        Just("pause \"check\"".to_owned()),
        (100u32..1500)
            .prop_map(|v| format!("pause \"refill\"\n fill a to {v} uL\n fill b to {v} uL")),
    ];
    let round = (
        prop::sample::select(&["1", "2", "any"][..]),
        // The benchtop centrifuge has one speed.
        prop::sample::select(&["10000 rpm", "6708 xg"][..]),
        1u32..300,
        after,
    )
        .prop_map(|(bucket, speed, secs, after)| {
            format!(
                "load a into bucket {bucket}\n load b into bucket opposite a\n spin {speed} for {secs} s\n unload a\n unload b\n {after}"
            )
        });
    (100u32..1500, prop::collection::vec(round, 1..6)).prop_map(|(volume, rounds)| {
        format!(
            "protocol \"p\" {{\n tube a {volume} uL at rack.A1 color red\n tube b {volume} uL at rack.A2 color blue\n step \"s\" {{\n {}\n }}\n}}\n",
            rounds.join("\n ")
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, .. ProptestConfig::default() })]

    #[test]
    fn valid_protocols_compile_and_generate(text in valid()) {
        let c = compile_bytes("prop", text.as_bytes(), Format::Proto, std::path::Path::new(""), None)
            .map_err(|d| TestCaseError::fail(format!("{text}\n{}", d.render(labrun::diag::Style::Plain { width: 80 }))))?;
        let program = gcode(&c, Options::default()).expect("a compiled plan always has G-code");
        prop_assert!(!program.render().is_empty());
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        run(&bytes, Format::Proto);
        run(&bytes, Format::Yaml);
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
        run(text.as_bytes(), Format::Proto);
        run(text.as_bytes(), Format::Yaml);
    }

    #[test]
    fn any_unicode_never_panics(text in any::<String>()) {
        run(text.as_bytes(), Format::Proto);
        run(text.as_bytes(), Format::Yaml);
    }

    #[test]
    fn word_soup_never_panics(text in soup()) {
        run(text.as_bytes(), Format::Proto);
    }

    #[test]
    fn shaped_protocols_never_panic_and_always_generate(text in shaped()) {
        run(text.as_bytes(), Format::Proto);
    }
}
