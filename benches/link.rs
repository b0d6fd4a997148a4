//! The serial link, measured over the simulator's pty (`cargo bench --bench link`):
//!
//! 1. Lines per second streamed to the pty simulator when it answers at once.
//! 2. The share of an insertion and of a removal spent on the link rather than on motion:
//!    the simulator answers on the wall clock (as a board does), with a USB reply latency
//!    added to every `ok`, and each step's wall time is set against its motion time alone.
//! 3. What holding a spin in slices costs on the wall clock: `protocols/minimal.proto` up to
//!    and through its spin (30 s, 34 s powered), with `spin_slice_s` at the default 2 s and
//!    at 60 s (one slice), over the pty at 1 ms reply latency and over the Duet HTTP API at
//!    speed 1. The spin's extra wall time per extra slice, times the extra slices of the DNA
//!    extraction, is that protocol's cost, set against its estimated time.
//!
//! Not a criterion bench: one insertion takes seconds of real time. It prints its figures.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use labrun::backend::http::HttpGantry;
use labrun::backend::serial::{SerialGantry, SerialOptions};
use labrun::backend::Gantry;
use labrun::codegen::{self, Options};
use labrun::driver::{compile_file, Compiled};
use labrun::server::http::HttpOptions;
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
    // `cargo bench --bench link -- slicing`: part 3 alone.
    if full && std::env::args().any(|a| a == "slicing") {
        let link = std::env::temp_dir().join(format!("labrun-bench-{}", std::process::id()));
        slicing_cost(root, &link);
        return;
    }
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

    // 3. The cost of slicing a spin.
    if full {
        slicing_cost(root, &link);
    }
}

/// Part 3: see the module documentation.
fn slicing_cost(root: &std::path::Path, link: &std::path::Path) {
    let minimal = || compile_file(&root.join("protocols/minimal.proto"), None).expect("compiles");
    let dna = compile_file(&root.join("protocols/dna_extraction.proto"), None).expect("compiles");
    let slices = |c: &Compiled, slice_s: f64| -> usize {
        let mut m = c.machine.clone();
        m.centrifuge.spin_slice_s = slice_s;
        let program = codegen::generate(&c.plan, &m, Options::default()).expect("generates");
        program.lines().filter(|l| !l.code.is_empty()).count()
    };
    let extra_dna = slices(&dna, 2.0) - slices(&dna, 60.0);
    let dna_s = labrun::sim::estimate::estimate(&dna.plan, &dna.machine)
        .expect("estimates")
        .total_s;
    for link_kind in ["pty, 1 ms reply latency", "HTTP, speed 1"] {
        let mut cost = Vec::new();
        for slice_s in [60.0, 2.0] {
            let mut c = minimal();
            c.machine.centrifuge.spin_slice_s = slice_s;
            let bench = Arc::new(Mutex::new(Bench::for_plan(
                &c.machine,
                &c.plan,
                Conditions::Clean,
                3,
            )));
            let (wall, powered, lines) = if link_kind.starts_with("pty") {
                let faults = LinkFaults {
                    delay_ms: 1.0,
                    ..LinkFaults::default()
                };
                let (server, mut g) = connect(&c, link, faults, true, 3);
                let r = spin_wall(&c, &mut g);
                drop(g);
                drop(server);
                r
            } else {
                let opts = HttpOptions {
                    speed: 1.0,
                    ..HttpOptions::default()
                };
                let server =
                    labrun::server::http::serve("127.0.0.1:0", bench, opts).expect("serves");
                let mut g = HttpGantry::connect(&server.url(), "").expect("connects");
                spin_wall(&c, &mut g)
            };
            println!(
                "slicing, {link_kind}: spin_slice_s {slice_s:4}: {lines:2} lines, wall {wall:6.3} s for {powered} s powered"
            );
            cost.push((wall, lines));
        }
        let per_line = (cost[1].0 - cost[0].0) / (cost[1].1 - cost[0].1) as f64;
        println!(
            "slicing, {link_kind}: {:.1} ms a slice; DNA extraction: {extra_dna} more lines, {:.2} s on {:.0} s = {:.3}%",
            1e3 * per_line,
            per_line * extra_dna as f64,
            dna_s,
            100.0 * per_line * extra_dna as f64 / dna_s
        );
    }
}

/// Sends `c`'s header and steps through its first spin on `g`: the spin step's wall time,
/// its powered time (spin-up and spin, from the plan), and its line count.
fn spin_wall(c: &Compiled, g: &mut dyn Gantry) -> (f64, f64, usize) {
    let send = |g: &mut dyn Gantry, lines: &[String]| {
        for l in lines {
            g.send(l).expect("sends");
        }
    };
    send(
        g,
        &codegen::header_commands(&c.plan, &c.machine).expect("header"),
    );
    for (i, step) in c.plan.steps.iter().enumerate() {
        let mut lines =
            codegen::step_commands(&c.plan, &c.machine, Options::default(), i).expect("step");
        lines.push("M400".into());
        if step.action.kind() != "spin" {
            send(g, &lines);
            continue;
        }
        let powered = c.machine.centrifuge.spin_up_s
            + match &step.action {
                labrun::plan::StepAction::Spin { duration_s, .. } => duration_s.0,
                _ => 0.0,
            };
        let start = Instant::now();
        send(g, &lines);
        return (start.elapsed().as_secs_f64(), powered, lines.len());
    }
    panic!("the protocol has no spin");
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
