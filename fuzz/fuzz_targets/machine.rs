//! Any text as a machine file: a diagnostic or a machine, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = labrun::machine::load_machine(text);
    }
});
