//! A stop during a spin, on the wall clock: `labrun protocols/minimal.proto` runs against a
//! served board that keeps real time (the pty at `realtime`, the Duet HTTP API at speed 1),
//! gets SIGINT or SIGTERM at several points of its spin, and the centrifuge must be off
//! within `spin_slice_s` + 1 s of the signal. A spin held as one dwell would keep it on to
//! the dwell's end, up to 34 s here. The off must be the host's line, not the board's own
//! fallback, whose deadline is past the spin's end. `labrun send` streaming a sliced spin
//! to the pty gets SIGINT (Ctrl-C) the same way.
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
    /// `labrun send` of [`SPIN_FILE`] over the pty.
    Send,
}

/// A file a user might stream with `labrun send`: home, park, a 20 s spin held in 2 s slices
/// with the board's own off armed, and the coast.
fn spin_file() -> String {
    let mut f = String::from(
        "G21\nG90\nG28\nG1 Z160 F3000\nG1 X280 Y20 F9000\nM950 P0 C\"fan2\"\nM400\nset global.labrun_off_at = state.upTime + 23\nM42 P0 S1\n",
    );
    f.push_str(&"G4 S2\n".repeat(10));
    f.push_str("M42 P0 S0\nG4 S12\n");
    f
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

/// What a stop did.
struct Outcome {
    /// From the signal until the centrifuge was off.
    latency: Duration,
    /// From the on until the off.
    on_for: Duration,
    /// The off was a line from the host (not the board's own fallback, nor a reset).
    host_off: bool,
    /// The host's exit code (`None`: killed by a signal).
    code: Option<i32>,
    stderr: String,
}

/// Runs the protocol on `board`, stops it `after` the centrifuge went on with `signal`, and
/// gives what happened; `Err` when the centrifuge never went on or stayed on 60 s after.
fn stop_during_spin(
    k: u64,
    board: Board,
    after: Duration,
    signal: Signal,
) -> Result<Outcome, String> {
    let tmp = tempfile::tempdir().unwrap();
    let link = std::env::temp_dir().join(format!("labrun-stop-{}-{k}", std::process::id()));
    let (c, bench) = common::bench_in(PROTOCOL, 300 + k, Conditions::Clean);
    let bench: Arc<Mutex<Bench>> = bench;
    let (pty, http) = match board {
        Board::Pty | Board::Send => {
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
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_labrun"));
    if let Board::Send = board {
        let file = tmp.path().join("spin.gcode");
        std::fs::write(&file, spin_file()).unwrap();
        cmd.arg("send").arg(file).args([flag, &target]);
    } else {
        cmd.args([PROTOCOL, flag, &target, "--runs"])
            .arg(tmp.path().join("runs"));
    }
    let mut child = cmd
        .current_dir(common::root())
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
    let (latency, on_for) = (signalled.elapsed(), on_at.elapsed());
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut stderr);
    }
    drop((pty, http));
    if !off {
        return Err(format!(
            "{board:?}: the centrifuge still on 60 s after {signal}"
        ));
    }
    // Whether the board executed an off line from the host, after the on.
    let b = bench.lock().unwrap_or_else(|e| e.into_inner());
    let port = b.machine.ports.centrifuge_power.port;
    let host_off = b
        .firmware
        .executed()
        .iter()
        .any(|e| e.command.starts_with(&format!("M42 P{port} S0")) && e.at > 0.0);
    Ok(Outcome {
        latency,
        on_for,
        host_off,
        code: status.code(),
        stderr,
    })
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
        (Board::Send, 1.0, Signal::SIGINT),
        (Board::Send, 7.9, Signal::SIGINT),
        // The host dies: the board's own off, at the deadline `spin_file` arms.
        (Board::Send, 2.0, Signal::SIGKILL),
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
    for (r, &(_, _, signal)) in runs.into_iter().zip(&points) {
        match r.join().unwrap() {
            Ok((board, after, o)) if signal == Signal::SIGKILL => {
                // Armed 23 s out just before the on, a 20 s spin: off 22 to 23 s after the
                // set (state.upTime counts whole seconds), at the daemon's next look
                // (every 0.5 s).
                let s = o.on_for.as_secs_f64();
                report.push(format!(
                    "{board:?} killed at {after} s: off {s:.2} s after the on"
                ));
                if o.host_off || !(21.5..=24.0).contains(&s) {
                    failed.push(format!(
                        "{board:?} killed at {after} s: off {s:.2} s after the on (host's off line: {})",
                        o.host_off
                    ));
                }
            }
            Ok((board, after, o)) => {
                let s = o.latency.as_secs_f64();
                report.push(format!(
                    "{board:?} at {after} s: off {s:.2} s after the signal"
                ));
                if o.code != Some(130) {
                    failed.push(format!(
                        "{board:?} at {after} s: exit {:?} after {signal}:\n{}",
                        o.code, o.stderr
                    ));
                } else if !o.host_off {
                    failed.push(format!("{board:?} at {after} s: no off line from the host"));
                } else if s > slice + 1.0 {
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
