//! Any bytes as a `.proto`: parse, plan and codegen never panic, a plan that compiles
//! generates, and every line it generates is absolute (no G91, G92, M83) and fits RRF.
#![no_main]

mod common;

use labrun::syntax::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| common::run(|| common::compile(data, Format::Proto)));
