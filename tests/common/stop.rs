//! Stops on the wall clock, shared by `tests/stop.rs` and the `stop` evaluation bench: a
//! host (`labrun FILE`, or `labrun send`) runs against a served board that keeps real time,
//! gets a signal a while after the centrifuge went on, and the centrifuge's power is watched
//! on the board until it is off.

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

pub const PROTOCOL: &str = "protocols/minimal.proto";

#[derive(Debug, Clone, Copy)]
pub enum Board {
    Pty,
    Http,
    /// `labrun send` of [`spin_file`] over the pty.
    Send,
}

/// A file a user might stream with `labrun send`: home, park, a 20 s spin held in 2 s slices
/// with the board's own off armed, and the coast.
pub fn spin_file() -> String {
    let mut f = String::from(
        "G21\nG90\nG28\nG1 Z160 F3000\nG1 X280 Y20 F9000\nM950 P0 C\"fan2\"\nM400\nset global.labrun_off_at = state.upTime + 23\nM42 P0 S1\n",
    );
    f.push_str(&"G4 S2\n".repeat(10));
    f.push_str("M42 P0 S0\nG4 S12\n");
    f
}

/// The centrifuge's power as the served board has it now.
pub fn power(bench: &Mutex<Bench>) -> f64 {
    let b = bench.lock().unwrap_or_else(|e| e.into_inner());
    let port = b.machine.ports.centrifuge_power.port;
    b.firmware.port(port).map_or(0.0, |p| p.value)
}

/// Waits until `cond` holds of the bench, polling every 5 ms; false after `limit`.
pub fn wait_for(bench: &Mutex<Bench>, limit: Duration, cond: impl Fn(f64) -> bool) -> bool {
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
pub struct Outcome {
    /// From the signal until the centrifuge was off.
    pub latency: Duration,
    /// From the on until the off.
    pub on_for: Duration,
    /// The off was a line from the host (not the board's own fallback, nor a reset).
    pub host_off: bool,
    /// The host's exit code (`None`: killed by a signal).
    pub code: Option<i32>,
    pub stderr: String,
}

/// Runs the protocol on `board`, stops it `after` the centrifuge went on with `signal`, and
/// gives what happened; `Err` when the centrifuge never went on or stayed on 60 s after.
pub fn stop_during_spin(
    k: u64,
    board: Board,
    after: Duration,
    signal: Signal,
) -> Result<Outcome, String> {
    let tmp = tempfile::tempdir().unwrap();
    let link = std::env::temp_dir().join(format!("labrun-stop-{}-{k}", std::process::id()));
    let (c, bench) = super::bench_in(PROTOCOL, 300 + k, Conditions::Clean);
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
        .current_dir(super::root())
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
