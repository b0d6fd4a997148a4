//! A stop during a spin, on the wall clock: `labrun protocols/minimal.proto` runs against a
//! served board that keeps real time (the pty at `realtime`, the Duet HTTP API at speed 1),
//! gets SIGINT or SIGTERM at several points of its spin, and the centrifuge must be off
//! within `spin_slice_s` + 1 s of the signal. A spin held as one dwell would keep it on to
//! the dwell's end, up to 34 s here. The off must be the host's line, not the board's own
//! fallback, whose deadline is past the spin's end.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use labrun::server::http::HttpOptions;
use labrun::server::pty::PtyOptions;
use labrun::sim::link::LinkFaults;
use labrun::sim::render::Conditions;
use labrun::sim::Bench;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

const PROTOCOL: &str = "protocols/minimal.proto";

#[derive(Debug, Clone, Copy)]
enum Board {
    Pty,
    Http,
}

/// The centrifuge's power as the served board has it now.
fn power(bench: &Mutex<Bench>) -> f64 {
    let b = bench.lock().unwrap_or_else(|e| e.into_inner());
    let port = b.machine.ports.centrifuge_power.port;
    b.firmware.port(port).map_or(0.0, |p| p.value)
}

/// Waits until `cond` holds of the bench, polling every 5 ms; false after `limit`.
fn wait_for(bench: &Mutex<Bench>, limit: Duration, cond: impl Fn(f64) -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond(power(bench)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

/// Runs the protocol on `board`, stops it `after` the centrifuge went on with `signal`, and
/// gives how long the centrifuge stayed on after the signal.
fn stop_during_spin(
    k: u64,
    board: Board,
    after: Duration,
    signal: Signal,
) -> Result<Duration, String> {
    let tmp = tempfile::tempdir().unwrap();
    let link = std::env::temp_dir().join(format!("labrun-stop-{}-{k}", std::process::id()));
    let (c, bench) = common::bench_in(PROTOCOL, 300 + k, Conditions::Clean);
    let bench: Arc<Mutex<Bench>> = bench;
    let (pty, http) = match board {
        Board::Pty => {
            let opts = PtyOptions {
                link: link.clone(),
                faults: LinkFaults::default(),
                realtime: true,
                seed: 304 + k,
                plan: Some(c.plan.clone()),
                marlin: false,
            };
            let server = labrun::server::pty::serve(bench.clone(), opts).expect("pty");
            (Some(server), None)
        }
        Board::Http => {
            let opts = HttpOptions {
                plan: Some(c.plan.clone()),
                speed: 1.0,
                ..HttpOptions::default()
            };
            let server =
                labrun::server::http::serve("127.0.0.1:0", bench.clone(), opts).expect("http");
            (None, Some(server))
        }
    };
    let (flag, target) = match &http {
        Some(s) => ("--duet", s.url()),
        None => ("--port", link.to_string_lossy().into_owned()),
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args([PROTOCOL, flag, &target, "--runs"])
        .arg(tmp.path().join("runs"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let on = wait_for(&bench, Duration::from_secs(240), |p| p > 0.0);
    let on_at = Instant::now();
    if !on {
        let _ = child.kill();
        let _ = child.wait();
        return Err(format!("{board:?}: the centrifuge never went on"));
    }
    std::thread::sleep(after.saturating_sub(on_at.elapsed()));
    let signalled = Instant::now();
    kill(Pid::from_raw(child.id() as i32), signal).unwrap();
    let off = wait_for(&bench, Duration::from_secs(60), |p| p == 0.0);
    let latency = signalled.elapsed();
    let status = child.wait().unwrap();
    drop((pty, http));
    if !off {
        return Err(format!(
            "{board:?}: the centrifuge still on 60 s after {signal}"
        ));
    }
    if status.code() != Some(130) {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        return Err(format!("{board:?}: exit {status} after {signal}:\n{err}"));
    }
    // The host switched it off: the board executed the off line, the fallback never fired.
    let b = bench.lock().unwrap_or_else(|e| e.into_inner());
    let port = b.machine.ports.centrifuge_power.port;
    let host_off = b
        .firmware
        .executed()
        .iter()
        .any(|e| e.command.starts_with(&format!("M42 P{port} S0")) && e.at > 0.0);
    if !host_off {
        return Err(format!("{board:?}: no off line from the host"));
    }
    Ok(latency)
}

#[test]
fn a_stop_during_a_spin_switches_the_centrifuge_off_within_a_slice() {
    let c = labrun::driver::compile_file(&common::root().join(PROTOCOL), None).unwrap();
    let slice = c.machine.centrifuge.spin_slice_s;
    // Several points of the spin, into a slice and at its edge, on both boards and with
    // both signals; all at once, since each run waits on the wall clock.
    let points = [
        (Board::Pty, 0.3, Signal::SIGINT),
        (Board::Pty, 4.1, Signal::SIGTERM),
        (Board::Pty, 9.95, Signal::SIGINT),
        (Board::Http, 0.7, Signal::SIGTERM),
        (Board::Http, 5.0, Signal::SIGINT),
        (Board::Http, 8.5, Signal::SIGTERM),
    ];
    let runs: Vec<_> = points
        .iter()
        .enumerate()
        .map(|(k, &(board, after, signal))| {
            std::thread::spawn(move || {
                stop_during_spin(k as u64, board, Duration::from_secs_f64(after), signal)
                    .map(|l| (board, after, l))
            })
        })
        .collect();
    let mut report = Vec::new();
    let mut failed = Vec::new();
    for r in runs {
        match r.join().unwrap() {
            Ok((board, after, latency)) => {
                let s = latency.as_secs_f64();
                report.push(format!(
                    "{board:?} at {after} s: off {s:.2} s after the signal"
                ));
                if s > slice + 1.0 {
                    failed.push(format!("{board:?} at {after} s: {s:.2} s > {slice} + 1 s"));
                }
            }
            Err(e) => failed.push(e),
        }
    }
    assert!(
        failed.is_empty(),
        "{}\n(all: {})",
        failed.join("\n"),
        report.join("; ")
    );
}
