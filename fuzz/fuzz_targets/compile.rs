//! Any bytes, as a .proto and as YAML: the front ends, the planner and codegen must never
//! panic, and a plan that compiles must generate.
#![no_main]

use labrun::codegen::Options;
use labrun::driver::{compile_bytes, gcode};
use labrun::syntax::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for format in [Format::Proto, Format::Yaml] {
        if let Ok(c) = compile_bytes("fuzz", data, format, std::path::Path::new(""), None) {
            gcode(&c, Options::default()).expect("a compiled plan generates");
        }
    }
});
