//! Any bytes as a G-code file that `labrun send` checks: split into lines as it splits them,
//! each line through one motion guard for the built-in benchtop (fresh per input, so the model
//! carries from line to line: homing, the position, the rotor and its spin-down). Never a
//! panic, and the guard keeps its promises:
//!
//! - a refused line's span lies inside the line, on character boundaries, and the model is
//!   left as it was;
//! - every position the guard accepts lies inside the soft limits;
//! - while the rotor turns or coasts, neither the tool point nor the camera is ever inside
//!   the keep-out;
//! - the centrifuge never goes on without the board's own off armed, and no dwell the guard
//!   accepts while it is on is longer than `centrifuge.spin_slice_s`.
#![no_main]

use std::sync::OnceLock;

use labrun::guard::{Guard, Rotor};
use labrun::machine::{builtin, load_machine, Machine};
use libfuzzer_sys::fuzz_target;

fn bench() -> &'static Machine {
    static M: OnceLock<Machine> = OnceLock::new();
    M.get_or_init(|| load_machine(builtin("benchtop").expect("built in")).expect("valid"))
}

fuzz_target!(|data: &[u8]| one(data));

fn one(data: &[u8]) {
    let m = bench();
    let a = &m.gantry.axes;
    let limits = [a.x, a.y, a.z, a.a];
    let mut g = Guard::new(m);
    let text = String::from_utf8_lossy(data);
    for line in text.lines() {
        let before = (g.position(), g.rotor(), g.off_deadline());
        match g.check(line) {
            Ok(()) => {
                if g.rotor() == Rotor::Spinning && before.1 != Rotor::Spinning {
                    assert!(before.2.is_some(), "{line:?} switched the centrifuge on unarmed");
                }
                if before.1 == Rotor::Spinning {
                    assert!(
                        dwell_s(line) <= m.centrifuge.spin_slice_s + 0.001,
                        "{line:?}: a dwell longer than a slice while the centrifuge is on"
                    );
                }
                for (v, r) in g.position().into_iter().zip(limits) {
                    if let Some(v) = v {
                        assert!(r.contains(v), "{line:?} left an axis at {v}, outside {r:?}");
                    }
                }
                if let [Some(x), Some(y), ..] = g.position() {
                    if g.keep_out_in_force() {
                        assert_eq!(
                            m.in_keep_out(x, y),
                            None,
                            "{line:?} left the arm at ({x}, {y}) while {:?}",
                            g.rotor()
                        );
                    }
                }
            }
            Err(e) => {
                assert!(
                    e.span.start <= e.span.end
                        && line.is_char_boundary(e.span.start)
                        && line.is_char_boundary(e.span.end),
                    "{line:?}: span {:?}",
                    e.span
                );
                assert_eq!(
                    (g.position(), g.rotor(), g.off_deadline()),
                    before,
                    "{line:?} was refused"
                );
            }
        }
    }
}

/// A G4's dwell as RRF reads it (S seconds, else P ms), from the line's own words; 0 for any
/// other line. Independent of the guard's reader: only plain `G4 S…`/`G4 P…` lines, the
/// others are 0 (the guard refuses what it cannot read, so a missed one only weakens this).
fn dwell_s(line: &str) -> f64 {
    let code = line.split(';').next().unwrap_or("");
    let mut words = code.split_ascii_whitespace();
    if !words.next().is_some_and(|w| w.eq_ignore_ascii_case("G4")) {
        return 0.0;
    }
    let (mut s, mut p) = (None, None);
    for w in words {
        let (k, v) = w.split_at(w.chars().next().map_or(0, char::len_utf8));
        match (k.to_ascii_uppercase().as_str(), v.parse::<f64>()) {
            ("S", Ok(v)) => s = Some(v),
            ("P", Ok(v)) => p = Some(v.trunc() / 1000.0),
            _ => {}
        }
    }
    s.or(p).unwrap_or(0.0)
}
