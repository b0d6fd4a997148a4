//! A stop during a spin, on the wall clock: `labrun protocols/minimal.proto` runs against a
//! served board that keeps real time (the pty at `realtime`, the Duet HTTP API at speed 1),
//! gets SIGINT or SIGTERM at several points of its spin, and the centrifuge must be off
//! within `spin_slice_s` + 1 s of the signal. A spin held as one dwell would keep it on to
//! the dwell's end, up to 34 s here. The off must be the host's line, not the board's own
//! fallback, whose deadline is past the spin's end. `labrun send` streaming a sliced spin
//! to the pty gets SIGINT (Ctrl-C) the same way.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::time::Duration;

use common::stop::{stop_during_spin, Board, PROTOCOL};
use nix::sys::signal::Signal;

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
