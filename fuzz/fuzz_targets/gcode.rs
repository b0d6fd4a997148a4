//! Any bytes as what a host writes to the simulated board over USB: split into lines as the
//! link does (`\n`, `\r`, NUL), each line to the firmware model of the built-in benchtop
//! (fresh per input, so state carries from line to line: homing, limits, modes, the queue,
//! M112/M999), and the simulated world following its events, with the DNA-extraction tubes
//! in the rack. Never a panic or a hang; the clock stays finite and never goes back; every
//! reply is one RRF could send.
#![no_main]

#[allow(dead_code)] // only `run` here
mod common;

use std::sync::OnceLock;

use labrun::driver::{compile_bytes, Compiled};
use labrun::sim::link::{Link, LinkFaults};
use labrun::sim::{Firmware, ReplyKind, World, WorldConfig};
use labrun::syntax::Format;
use libfuzzer_sys::fuzz_target;

const DNA: &str = include_str!("../../protocols/dna_extraction.proto");

fn dna() -> &'static Compiled {
    static C: OnceLock<Compiled> = OnceLock::new();
    C.get_or_init(|| {
        compile_bytes("dna", DNA.as_bytes(), Format::Proto, "".as_ref(), None)
            .expect("dna_extraction.proto compiles")
    })
}

fuzz_target!(|data: &[u8]| common::run(|| one(data)));

fn one(data: &[u8]) {
    let c = dna();
    let mut fw = Firmware::new(&c.machine, 1);
    let mut world = World::from_plan(&c.machine, &c.plan, WorldConfig::new(1));
    let mut link = Link::new(LinkFaults::default(), 1);
    let mut last = fw.clock();
    for line in link.feed(data) {
        let text = String::from_utf8_lossy(&line);
        let r = fw.line(&text);
        world.apply(&fw);
        let now = fw.clock();
        assert!(
            now.is_finite() && now >= last,
            "the clock went from {last} to {now}"
        );
        assert!(r.at >= last && r.waited >= 0.0, "{r:?} after {last}");
        last = now;
        match r.kind {
            ReplyKind::Silent | ReplyKind::Reset => assert!(r.text.is_empty(), "{r:?}"),
            ReplyKind::Ok => assert!(r.text.ends_with("ok\n"), "{r:?}"),
            ReplyKind::Warning => assert!(r.text.starts_with("Warning: "), "{r:?}"),
            ReplyKind::Error => assert!(r.text.starts_with("Error: "), "{r:?}"),
        }
    }
    // What the world and the tests read once the host stops.
    let _ = fw.object_model();
    let _ = fw.position_at(fw.motion_end());
    fw.advance_to(fw.motion_end() + 1000.0);
    world.apply(&fw);
    let _ = world.scene();
    let _ = world.ledger();
}
