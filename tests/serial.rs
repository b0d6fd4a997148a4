//! The serial transport against the simulated firmware served on a pty: a long stream over a
//! lossy link runs every line exactly once and in order; a silent board, an `Error:` and a
//! vanished port each end in a clear error; a whole protocol runs across the pty with vision
//! in the loop.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use labrun::backend::serial::{SerialGantry, SerialOptions};
use labrun::backend::{ErrorKind, Gantry};
use labrun::driver::compile_file;
use labrun::exec::Executor;
use labrun::server::client::{side_door_operator, SideDoorCamera};
use labrun::server::pty::{self, PtyOptions, PtyServer};
use labrun::sim::link::LinkFaults;
use labrun::sim::render::Conditions;
use labrun::sim::Bench;
use rand::{Rng, SeedableRng};

fn link_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("labrun-pty-{}-{name}", std::process::id()))
}

fn fast() -> SerialOptions {
    common::fast_serial()
}

fn served(
    name: &str,
    faults: LinkFaults,
) -> (labrun::driver::Compiled, Arc<Mutex<Bench>>, PtyServer) {
    served_as(name, faults, false)
}

fn served_as(
    name: &str,
    faults: LinkFaults,
    marlin: bool,
) -> (labrun::driver::Compiled, Arc<Mutex<Bench>>, PtyServer) {
    common::serve_protocol(
        "protocols/minimal.proto",
        link_path(name),
        5,
        faults,
        marlin,
    )
}

/// Commands the host sends to settle a lost `ok` or set the link up, not part of a stream.
fn is_link_traffic(cmd: &str) -> bool {
    ["M114", "M409", "M115", "M575", "M110"]
        .iter()
        .any(|q| cmd.starts_with(q))
}

#[test]
fn a_lossy_link_runs_every_line_exactly_once_and_in_order() {
    lossy_stream("lossy", false, 5000);
}

#[test]
fn a_marlin_board_asks_for_resends_and_still_every_line_runs_once() {
    lossy_stream("marlin", true, 2000);
}

fn lossy_stream(name: &str, marlin: bool, lines: usize) {
    let faults = LinkFaults {
        drop: 0.01,
        corrupt: 0.01,
        delay_ms: 0.0,
    };
    let (_c, bench, server) = served_as(name, faults, marlin);
    let mut g = SerialGantry::open(&server.link().to_string_lossy(), fast()).unwrap();
    let dialect = if marlin {
        labrun::backend::serial::Dialect::Marlin
    } else {
        labrun::backend::serial::Dialect::RepRapFirmware
    };
    assert_eq!(g.dialect(), dialect);
    let mut stream = vec![
        "G21".to_string(),
        "G90".into(),
        "M950 P0 C\"fan2\"".into(),
        "G28".into(),
    ];
    // Moves to targets that differ from the last, and a port that toggles: lines whose
    // effect the transport can see.
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut on = false;
    while stream.len() < lines {
        match stream.len() % 3 {
            0 => stream.push(format!(
                "G1 X{:.3} Y{:.3} F9000",
                rng.gen_range(1.0..299.0),
                rng.gen_range(1.0..299.0)
            )),
            1 => stream.push(format!("G1 Z{:.3} F3000", rng.gen_range(100.0..219.0))),
            _ => {
                on = !on;
                stream.push(format!("M42 P0 S{}", u8::from(on)));
            }
        }
    }
    for l in &stream {
        g.send(l).unwrap_or_else(|e| panic!("{l}: {e}"));
    }
    let stats = server.stop().unwrap();
    let b = bench.lock().unwrap();
    let executed: Vec<&str> = b
        .firmware
        .executed()
        .iter()
        .map(|e| e.command.as_str())
        .filter(|c| !is_link_traffic(c))
        .collect();
    assert!(
        stats.corrupted > 8 && stats.replies_dropped > 8,
        "{stats:?}"
    );
    if !marlin {
        // RRF drops a corrupted line in silence; Marlin asks for it again at once.
        assert!(
            g.counters.timeouts >= stats.corrupted,
            "{:?} {stats:?}",
            g.counters
        );
    } else {
        assert!(g.counters.resends >= stats.corrupted, "{:?}", g.counters);
    }
    if let Some(i) = executed.iter().zip(&stream).position(|(a, b)| a != b) {
        panic!(
            "line {i}: ran {:?}, the stream had {:?} ({:?})",
            &executed[i.saturating_sub(2)..(i + 3).min(executed.len())],
            &stream[i.saturating_sub(2)..(i + 3).min(stream.len())],
            g.counters
        );
    }
    assert_eq!(executed.len(), stream.len(), "{:?}", g.counters);
    for (i, (a, b)) in executed.iter().zip(&stream).enumerate() {
        assert_eq!(a, b, "line {i}");
    }
}

#[test]
fn an_error_reply_is_a_refusal() {
    let (_c, _bench, server) = served("error", LinkFaults::default());
    let mut g = SerialGantry::open(&server.link().to_string_lossy(), fast()).unwrap();
    g.send("M564 S1 H1").unwrap();
    let e = g.send("G1 X10 F6000").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Rejected);
    assert!(e.message.contains("insufficient axes homed"), "{e}");
}

#[test]
fn a_board_that_never_answers_is_a_timeout_not_a_hang() {
    let faults = LinkFaults {
        drop: 1.0,
        ..LinkFaults::default()
    };
    let (_c, _bench, server) = served("silent", faults);
    let e = SerialGantry::open(&server.link().to_string_lossy(), fast())
        .err()
        .expect("no board answered");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
}

#[test]
fn a_port_that_vanishes_mid_stream_is_a_lost_link() {
    let (_c, _bench, server) = served("vanish", LinkFaults::default());
    let mut g = SerialGantry::open(&server.link().to_string_lossy(), fast()).unwrap();
    g.send("G90").unwrap();
    drop(server);
    let e = (0..10)
        .find_map(|_| g.send("G90").err())
        .expect("the port is gone");
    assert_eq!(e.kind, ErrorKind::Disconnected, "{e}");
}

#[test]
fn a_protocol_runs_end_to_end_across_the_pty() {
    let (c, bench, server) = served("e2e", LinkFaults::default());
    let g = SerialGantry::open(&server.link().to_string_lossy(), SerialOptions::default()).unwrap();
    let door = server.side_door();
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        g,
        SideDoorCamera::new(&door),
        side_door_operator(&door),
    );
    let report = ex.run().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.steps, c.plan.steps.len());
    let b = bench.lock().unwrap();
    let (ledger, want) = common::world_and_protocol_ends(&c, &b);
    assert_eq!(ledger, want);
    assert!(b.world.faults().is_empty(), "{:?}", b.world.faults());
}

#[test]
fn the_command_line_serves_runs_and_streams_across_a_pty() {
    let link = link_path("cli");
    let link_s = link.to_string_lossy().into_owned();
    let mut server = std::process::Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(["sim", "serve", "protocols/minimal.proto", "--link", &link_s])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The link appears once the server is up.
    let up = (0..200).any(|_| {
        std::thread::sleep(Duration::from_millis(25));
        link.exists()
    });
    assert!(up, "the server did not come up");
    let runs = std::env::temp_dir().join(format!("labrun-pty-runs-{}", std::process::id()));
    let runs_s = runs.to_string_lossy().into_owned();
    let run = common::labrun(&[
        "protocols/minimal.proto",
        "--port",
        &link_s,
        "--runs",
        &runs_s,
    ]);
    let out = String::from_utf8_lossy(&run.stdout);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}\n{out}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(out.contains("sample       rack.A1"), "{out}");
    // A dry-run preview streams as it is.
    let gcode = runs.join("minimal.gcode");
    let g = common::labrun(&[
        "gcode",
        "protocols/minimal.proto",
        "-o",
        &gcode.to_string_lossy(),
    ]);
    assert_eq!(g.status.code(), Some(0));
    let sent = common::labrun(&["send", &gcode.to_string_lossy(), "--port", &link_s]);
    let out = String::from_utf8_lossy(&sent.stdout);
    assert_eq!(
        sent.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&sent.stderr)
    );
    assert!(out.starts_with("sent "), "{out}");
    // A port that is not there is a clear error, not a hang.
    let none = common::labrun(&[
        "send",
        &gcode.to_string_lossy(),
        "--port",
        "/dev/labrun-none",
    ]);
    assert_eq!(none.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&none.stderr).contains("cannot open serial port"));
    common::interrupt(&server);
    let status = server.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    assert!(!link.exists(), "the server removes its link");
    let _ = std::fs::remove_dir_all(runs);
}

#[test]
fn a_port_that_comes_back_is_opened_again_and_the_line_goes_through() {
    let (c, bench, server) = served("back", LinkFaults::default());
    let link = server.link().to_path_buf();
    let opts = SerialOptions {
        reconnect: Duration::from_secs(5),
        ..fast()
    };
    let mut g = SerialGantry::open(&link.to_string_lossy(), opts).unwrap();
    g.send("G90").unwrap();
    drop(server);
    // The board comes back on the same link a moment later (a USB cable re-plugged).
    let again = {
        let (bench, plan, link) = (bench.clone(), c.plan.clone(), link.clone());
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            pty::serve(
                bench,
                PtyOptions {
                    link,
                    faults: LinkFaults::default(),
                    realtime: false,
                    seed: 1,
                    plan: Some(plan),
                    marlin: false,
                },
            )
            .unwrap()
        })
    };
    let reply = g.send("M115").unwrap();
    assert!(reply.contains("RepRapFirmware"), "{reply}");
    assert_eq!(g.counters.reconnects, 1);
    drop(again.join().unwrap());
}

#[test]
fn ctrl_c_in_send_stops_the_stream_and_sends_m112() {
    let c = compile_file(&common::root().join("protocols/minimal.proto"), None).unwrap();
    let bench = Arc::new(Mutex::new(Bench::for_plan(
        &c.machine,
        &c.plan,
        Conditions::Clean,
        5,
    )));
    // On the wall clock, so that the stream takes long enough to interrupt.
    let server = pty::serve(
        bench.clone(),
        PtyOptions {
            link: link_path("ctrlc"),
            faults: LinkFaults::default(),
            realtime: true,
            seed: 1,
            plan: None,
            marlin: false,
        },
    )
    .unwrap();
    let file = std::env::temp_dir().join(format!("labrun-ctrlc-{}.gcode", std::process::id()));
    let mut text = String::from("G21\nG90\nG28\n");
    for i in 0..200 {
        text.push_str(&format!("G1 X{} F9000\nG4 P100\n", 10 + i % 2 * 100));
    }
    std::fs::write(&file, text).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_labrun"))
        .args(["send", &file.to_string_lossy(), "--port"])
        .arg(server.link())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the board has homed and is moving, then interrupt.
    let moving = (0..400).any(|_| {
        std::thread::sleep(Duration::from_millis(25));
        bench.lock().unwrap().firmware.count("G1") > 2
    });
    assert!(moving, "the stream never started");
    common::interrupt(&child);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("M112"), "{err}");
    // The board got the M112 (after the command it was running) and halted.
    let halted = (0..200).any(|_| {
        std::thread::sleep(Duration::from_millis(10));
        bench.lock().unwrap().firmware.is_halted()
    });
    let tail: Vec<String> = {
        let b = bench.lock().unwrap();
        let ex = b.firmware.executed();
        ex[ex.len().saturating_sub(4)..]
            .iter()
            .map(|e| format!("{} @{:.2}", e.command, e.at))
            .collect()
    };
    assert!(halted, "{tail:?}");
    assert!(bench.lock().unwrap().firmware.count("G1") < 200);
    drop(server);
    let _ = std::fs::remove_file(file);
}
