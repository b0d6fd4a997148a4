//! Any bytes as a G-code file that `labrun send` checks: split into lines as it splits them,
//! each line through one motion guard for the built-in benchtop (fresh per input, so the model
//! carries from line to line: homing, the position, the rotor and its spin-down). Never a
//! panic, and the guard keeps its promises:
//!
//! - a refused line's span lies inside the line, on character boundaries, and the model is
//!   left as it was;
//! - every position the guard accepts lies inside the soft limits;
//! - while the rotor turns or coasts, neither the tool point nor the camera is ever inside
//!   the keep-out.
#![no_main]

use std::sync::OnceLock;

use labrun::guard::Guard;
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
        let before = (g.position(), g.rotor());
        match g.check(line) {
            Ok(()) => {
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
                assert_eq!((g.position(), g.rotor()), before, "{line:?} was refused");
            }
        }
    }
}
