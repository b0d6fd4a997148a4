//! Any bytes as the YAML form: the same pipeline and checks as `proto`.
#![no_main]

mod common;

use labrun::syntax::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| common::run(|| common::compile(data, Format::Yaml)));
