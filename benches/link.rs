//! The serial link, measured over the simulator's pty (`cargo bench --bench link`):
//!
//! 1. Lines per second streamed to the pty simulator when it answers at once.
//! 2. The share of an insertion and of a removal spent on the link rather than on motion:
//!    the simulator answers on the wall clock (as a board does), with a USB reply latency
//!    added to every `ok`, and each step's wall time is set against its motion time alone.
//!
//! Not a criterion bench: one insertion takes seconds of real time. It prints its figures.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use labrun::backend::serial::{SerialGantry, SerialOptions};
use labrun::backend::Gantry;
use labrun::codegen::{self, Options};
use labrun::driver::{compile_file, Compiled};
use labrun::server::pty::{self, PtyOptions, PtyServer};
use labrun::sim::link::LinkFaults;
use labrun::sim::render::Conditions;
use labrun::sim::Bench;
use labrun::sim::{Config, Firmware};

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --all-targets` runs this too, without it,
    // and gets a short smoke run that checks the bench still works.
    let full = std::env::args().any(|a| a == "--bench");
    if !full {
        println!("smoke run (give --bench, as `cargo bench` does, for the figures)");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let c = compile_file(&root.join("tests/data/protocols/load_unload.proto"), None)
        .expect("the bench protocol compiles");
    let link = std::env::temp_dir().join(format!("labrun-bench-{}", std::process::id()));

    // 1. Throughput.
    let (server, mut g) = connect(&c, &link, LinkFaults::default(), false, 1);
    for l in ["G21", "G90", "G28"] {
        g.send(l).expect("sends");
    }
    let n = if full { 20_000 } else { 500 };
    let start = Instant::now();
    for i in 0..n {
        let x = 10.0 + (i % 280) as f64 + 0.001 * (i / 280) as f64;
        g.send(&format!("G1 X{x:.3} F9000")).expect("sends");
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "throughput: {n} lines in {s:.2} s = {:.0} lines/s ({:.0} µs a line, round trip)",
        n as f64 / s,
        1e6 * s / n as f64
    );
    drop(g);
    drop(server);

    // 2. Link share of an insertion and a removal.
    let delays: &[f64] = if full { &[1.0, 4.0] } else { &[1.0] };
    for &delay_ms in delays {
        let faults = LinkFaults {
            delay_ms,
            ..LinkFaults::default()
        };
        let (server, mut g) = connect(&c, &link, faults, true, 2);
        let mut fw = Firmware::with_config(&c.machine, Config::exact(0));
        let header = codegen::header_commands(&c.plan, &c.machine).expect("header");
        let step = |i: usize| {
            let mut l =
                codegen::step_commands(&c.plan, &c.machine, Options::default(), i).expect("step");
            l.push("M400".into());
            l
        };
        let run = |lines: &[String], g: &mut SerialGantry, fw: &mut Firmware| {
            let t0 = fw.clock();
            for l in lines {
                fw.line(l);
            }
            let motion = fw.clock() - t0;
            let start = Instant::now();
            for l in lines {
                g.send(l).expect("sends");
            }
            (start.elapsed().as_secs_f64(), motion)
        };
        run(&header, &mut g, &mut fw);
        for i in 0..c.plan.steps.len() {
            let kind = c.plan.steps[i].action.kind();
            if !full && kind == "load" {
                break;
            }
            let lines = step(i);
            let (wall, motion) = run(&lines, &mut g, &mut fw);
            if matches!(kind, "load" | "unload" | "detect") {
                let what = match kind {
                    "load" => "insertion",
                    "unload" => "removal",
                    _ => "detect (no capture)",
                };
                println!(
                    "reply latency {delay_ms} ms: {what:20} {:2} lines, wall {wall:6.3} s, motion {motion:6.3} s, on the link {:5.2}%",
                    lines.len(),
                    100.0 * (wall - motion).max(0.0) / wall
                );
            }
        }
        drop(g);
        drop(server);
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A simulated bench served on a pty at `link`, and the serial transport connected to it.
fn connect(
    c: &Compiled,
    link: &std::path::Path,
    faults: LinkFaults,
    realtime: bool,
    seed: u64,
) -> (PtyServer, SerialGantry) {
    let bench = Arc::new(Mutex::new(Bench::for_plan(
        &c.machine,
        &c.plan,
        Conditions::Clean,
        seed,
    )));
    let server = pty::serve(
        bench,
        PtyOptions {
            link: link.to_path_buf(),
            faults,
            realtime,
            seed,
            plan: None,
            marlin: false,
        },
    )
    .expect("serves");
    let g = SerialGantry::open(&link.to_string_lossy(), SerialOptions::default()).expect("opens");
    (server, g)
}
