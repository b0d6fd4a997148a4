//! Any text as a machine file: a diagnostic (that renders) or a machine, never a panic. A
//! machine that loads gets `protocols/minimal.proto` compiled against it; a plan that
//! compiles must generate, its program must be safe to send, and the simulated board built
//! from the same machine must take every line of it with a plain `ok`.
#![no_main]

#[allow(dead_code)] // `compile` is for the protocol targets
mod common;

use std::sync::OnceLock;

use labrun::codegen::{generate, Options};
use labrun::diag::{Diagnostics, Source, Style};
use labrun::machine::load_machine;
use labrun::plan::lower;
use labrun::sim::{Firmware, ReplyKind};
use labrun::syntax::{self, ast, Format};
use libfuzzer_sys::fuzz_target;

const MINIMAL: &str = include_str!("../../protocols/minimal.proto");

fn minimal() -> &'static ast::Protocol {
    static AST: OnceLock<ast::Protocol> = OnceLock::new();
    AST.get_or_init(|| syntax::parse(MINIMAL, Format::Proto).expect("minimal.proto parses"))
}

fuzz_target!(|data: &[u8]| common::run(|| one(data)));

fn one(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let machine = match load_machine(text) {
        Ok(m) => m,
        Err(errs) => {
            let mut d = Diagnostics::new();
            d.extend(&Source::new("fuzz.yaml", text), errs);
            let _ = d.render(Style::Plain { width: 80 });
            return;
        }
    };
    let lowered = lower(minimal(), &machine, MINIMAL);
    if lowered.problems.iter().any(|p| p.is_error()) {
        return;
    }
    let Some(plan) = lowered.plan else {
        return;
    };
    let program = generate(&plan, &machine, Options::default())
        .expect("a plan that compiles against a machine that loads generates");
    common::assert_safe(program.text());
    let mut fw = Firmware::new(&machine, 0);
    for line in program.commands() {
        let r = fw.line(line);
        assert_eq!(
            r.kind,
            ReplyKind::Ok,
            "the simulated board refused {line:?}: {r:?}"
        );
    }
    assert!(fw.clock().is_finite());
}
