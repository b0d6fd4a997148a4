//! Stop latency during a spin, as an evaluation (`cargo bench --bench stop`): 50 stops at
//! random points of `protocols/minimal.proto`'s spin (34 s powered) on each served board
//! that keeps real time, the pty (serial) and the Duet HTTP API (speed 1), with SIGINT or
//! SIGTERM at random. Each figure is from the signal until the board has the centrifuge
//! off; the target is `spin_slice_s` + 1 s at p100, by the host's off line.
//!
//! Not a criterion bench: each stop takes tens of seconds of real time, eight run at once.
//! Without `--bench` (as `cargo test --all-targets` runs it) it only says so: `tests/stop.rs`
//! walks the same path at fixed points on every test run.

#[path = "../tests/common/mod.rs"]
mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use common::stop::{stop_during_spin, Board, PROTOCOL};
use nix::sys::signal::Signal;
use rand::{Rng, SeedableRng};

/// Stops per board.
const STOPS: usize = 50;
/// Runs at once (each mostly waits on the wall clock).
const AT_ONCE: usize = 8;

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        println!("stop: give --bench (as `cargo bench --bench stop` does) for the evaluation");
        return;
    }
    let c = labrun::driver::compile_file(&common::root().join(PROTOCOL), None).expect("compiles");
    let slice = c.machine.centrifuge.spin_slice_s;
    let powered = c.machine.centrifuge.spin_up_s
        + c.plan
            .steps
            .iter()
            .find_map(|s| match &s.action {
                labrun::plan::StepAction::Spin { duration_s, .. } => Some(duration_s.0),
                _ => None,
            })
            .expect("the protocol spins");
    // The points, fixed by a seed: a board, a moment of the spin, a signal.
    let mut rng = rand::rngs::StdRng::seed_from_u64(2026);
    let points: Vec<(Board, f64, Signal)> = [Board::Pty, Board::Http]
        .into_iter()
        .flat_map(|b| std::iter::repeat_n(b, STOPS))
        .map(|b| {
            let sig = if rng.gen_bool(0.5) {
                Signal::SIGINT
            } else {
                Signal::SIGTERM
            };
            (b, rng.gen_range(0.0..powered), sig)
        })
        .collect();
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..AT_ONCE {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(board, after, sig)) = points.get(k) else {
                    break;
                };
                let r =
                    stop_during_spin(1000 + k as u64, board, Duration::from_secs_f64(after), sig);
                results.lock().unwrap().push((board, after, sig, r));
            });
        }
    });
    let results = results.into_inner().unwrap();
    for board in [Board::Pty, Board::Http] {
        let mut lat = Vec::new();
        let mut bad = Vec::new();
        for (b, after, sig, r) in &results {
            if std::mem::discriminant(b) != std::mem::discriminant(&board) {
                continue;
            }
            match r {
                Ok(o) if o.code == Some(130) && o.host_off => lat.push(o.latency.as_secs_f64()),
                Ok(o) => bad.push(format!(
                    "at {after:.2} s, {sig}: exit {:?}, host's off line {}",
                    o.code, o.host_off
                )),
                Err(e) => bad.push(format!("at {after:.2} s, {sig}: {e}")),
            }
        }
        lat.sort_by(f64::total_cmp);
        let q = |p: f64| lat[((p * (lat.len() - 1) as f64).round() as usize).min(lat.len() - 1)];
        if lat.is_empty() {
            println!("{board:?}: no stop measured");
        } else {
            println!(
                "{board:?}: {} stops, off after the signal p50 {:.2} s, p95 {:.2} s, p100 {:.2} s (target {:.1} s); over the target: {}",
                lat.len(),
                q(0.5),
                q(0.95),
                q(1.0),
                slice + 1.0,
                lat.iter().filter(|&&l| l > slice + 1.0).count()
            );
        }
        for b in &bad {
            println!("{board:?}: failed {b}");
        }
    }
}
