//! The links to a board: `labrun sim serve` (the simulated bench on a pty), `labrun FILE
//! --port PATH` (a protocol over USB serial), and `labrun send FILE.gcode --port PATH`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::simulate::{answerer, execute, finish, run_folder, Progress};
use super::{
    compile, stop_flag, MachineArg, EXIT_ABORTED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE,
};
use crate::backend::serial::{SerialGantry, SerialOptions};
use crate::backend::{DeviceCamera, Gantry};
use crate::exec::journal::Backend;
use crate::exec::{Answerer, Start};
use crate::plan::StepAction;
use crate::server::client::{side_door_operator, HttpCamera, HttpOperator, SideDoorCamera};
use crate::server::pty::{self, PtyOptions};
use crate::sim::link::LinkFaults;
use crate::sim::render::Conditions;
use crate::sim::{Bench, Injection};

/// The largest G-code file `labrun send` reads.
const MAX_GCODE_BYTES: u64 = 64 << 20;

#[derive(Args, Debug)]
pub(crate) struct ServeArgs {
    /// The protocol whose tubes the simulated bench starts with (and whose operator steps
    /// its side door can carry out).
    protocol: Option<PathBuf>,
    #[command(flatten)]
    machine: MachineArg,
    /// Where to put the symlink to the pty hosts open.
    #[arg(long, value_name = "PATH", default_value = "labrun-sim.tty")]
    link: PathBuf,
    /// Link faults: drop=P (replies lost), corrupt=P (lines corrupted), delay=MS.
    #[arg(long, value_name = "SPEC", default_value = "")]
    fault: LinkFaults,
    /// Hold each reply until the wall clock reaches its machine time.
    #[arg(long)]
    realtime: bool,
    /// Answer as Marlin-style firmware does on the pty (line numbers checked, `Resend:`).
    #[arg(long)]
    marlin: bool,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Lighting and camera conditions of the simulated frames: hard or clean.
    #[arg(long, default_value = "hard")]
    conditions: Conditions,
    /// Inject a bench fault (as `labrun FILE --fault`).
    #[arg(long = "bench-fault", value_name = "KIND")]
    bench_fault: Vec<Injection>,
    /// Also serve the Duet HTTP API (rr_connect, rr_gcode, rr_reply, rr_model, …) here, e.g.
    /// 127.0.0.1:8080.
    #[arg(long, value_name = "ADDR")]
    http: Option<String>,
}

pub(crate) fn serve(a: ServeArgs) -> u8 {
    let (machine, plan) = match &a.protocol {
        Some(p) => match compile(p, a.machine.machine.as_deref()) {
            Ok(c) => (c.machine, Some(c.plan)),
            Err(code) => return code,
        },
        None => {
            let name = a.machine.machine.as_deref().unwrap_or("benchtop");
            let text = match crate::machine::builtin(name) {
                Some(t) => t.to_owned(),
                None => match std::fs::read_to_string(name) {
                    Ok(t) => t,
                    Err(e) => {
                        eprintln!("labrun: cannot read the machine file {name}: {e}");
                        return EXIT_INPUT;
                    }
                },
            };
            match crate::machine::load_machine(&text) {
                Ok(m) => (m, None),
                Err(errors) => {
                    for e in errors {
                        eprintln!("labrun: {name}: {}", e.message);
                    }
                    return EXIT_INPUT;
                }
            }
        }
    };
    let empty = crate::plan::Plan {
        protocol: String::new(),
        machine: machine.name.clone(),
        tubes: Vec::new(),
        blocks: Vec::new(),
        steps: Vec::new(),
        final_locations: Vec::new(),
    };
    let mut bench = Bench::for_plan(
        &machine,
        plan.as_ref().unwrap_or(&empty),
        a.conditions,
        a.seed,
    );
    for f in &a.bench_fault {
        bench.inject(f);
    }
    let bench = Arc::new(Mutex::new(bench));
    let http = match &a.http {
        None => None,
        Some(addr) => match crate::server::http::serve(
            addr,
            bench.clone(),
            crate::server::http::HttpOptions {
                plan: plan.clone(),
                speed: if a.realtime { 1.0 } else { f64::INFINITY },
                ..crate::server::http::HttpOptions::default()
            },
        ) {
            Ok(h) => Some(h),
            Err(e) => {
                eprintln!("labrun: cannot serve HTTP on {addr}: {e}");
                return EXIT_INPUT;
            }
        },
    };
    let server = match pty::serve(
        bench,
        PtyOptions {
            link: a.link.clone(),
            faults: a.fault,
            realtime: a.realtime,
            seed: a.seed,
            plan,
            marlin: a.marlin,
        },
    ) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("labrun: cannot serve on {}: {e}", a.link.display());
            return EXIT_INPUT;
        }
    };
    eprintln!(
        "labrun: the simulated `{}` answers on {} (pty {}), link faults {}{}",
        machine.name,
        server.link().display(),
        server.device().display(),
        a.fault,
        if a.realtime { ", real time" } else { "" }
    );
    if let Some(h) = &http {
        eprintln!("labrun: and the Duet HTTP API on {}", h.url());
    }
    eprintln!(
        "labrun: simulator side door (camera, operator): {}; Ctrl-C stops",
        server.side_door().display()
    );
    let stop = stop_flag();
    while !stop.load(Ordering::SeqCst) && server.is_running() {
        std::thread::sleep(Duration::from_millis(50));
    }
    match server.stop() {
        Ok(stats) => {
            eprintln!(
                "labrun: served {} lines ({} corrupted, {} replies dropped, {} overlong)",
                stats.lines, stats.corrupted, stats.replies_dropped, stats.overlong
            );
            EXIT_OK
        }
        Err(e) => {
            eprintln!("labrun: the pty server failed: {e}");
            EXIT_ABORTED
        }
    }
}

/// The board a protocol runs on: a serial port (or the simulator's pty link), or a Duet's
/// HTTP API.
pub(crate) enum Board<'a> {
    Port(&'a str),
    Duet(&'a str),
}

fn aborted(e: crate::backend::BackendError) -> u8 {
    eprintln!("{:?}", miette::Report::new(e));
    EXIT_ABORTED
}

/// `labrun FILE --port PATH | --duet URL [--camera sim|DEVICE]`.
pub(crate) fn run_on_board(
    file: &Path,
    machine: Option<&str>,
    board: Board<'_>,
    camera: Option<&str>,
    runs: &Path,
    operator: Option<super::OperatorArg>,
) -> u8 {
    let c = match compile(file, machine) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let camera = camera.unwrap_or("sim");
    let backend = match board {
        Board::Port(port) => Backend::Serial {
            port: port.into(),
            camera: camera.into(),
        },
        Board::Duet(url) => Backend::Http {
            duet: url.into(),
            camera: camera.into(),
        },
    };
    let journal = match run_folder(runs, file, &c, machine, backend) {
        Ok(j) => j,
        Err(code) => return code,
    };
    let dir = journal.dir().to_path_buf();
    eprintln!("labrun: running {}", file.display());
    let code = on_board(&c, board, camera, journal, Start::Fresh, operator);
    println!("run folder: {}", dir.display());
    code
}

/// Connects to the board and runs (or resumes) the plan on it, journalled in `journal`.
pub(crate) fn on_board(
    c: &crate::driver::Compiled,
    board: Board<'_>,
    camera: &str,
    journal: crate::exec::Journal,
    start: Start<'_>,
    operator: Option<super::OperatorArg>,
) -> u8 {
    // On a real bench (a camera device) a person answers the operator steps: the simulated
    // operator would confirm a pause nobody saw. Refused before the board is opened.
    if camera != "sim" && answerer(operator, true) == Answerer::Auto {
        eprintln!(
            "labrun: --operator auto answers operator steps by itself, which only a simulated bench can do; with --camera {camera} a person must answer at the terminal (--operator terminal, stdin a terminal)"
        );
        return EXIT_USAGE;
    }
    let running = |on: String| {
        eprintln!("labrun: on {on}; run folder {}", journal.dir().display());
    };
    match board {
        Board::Port(port) => match SerialGantry::open(port, SerialOptions::default()) {
            Ok(g) => {
                running(format!("{port} ({:?})", g.dialect()));
                drive(
                    c,
                    g,
                    camera,
                    SimDoor::Pty(pty::side_door(Path::new(port))),
                    journal,
                    start,
                    operator,
                )
            }
            Err(e) => aborted(e),
        },
        Board::Duet(url) => match crate::backend::HttpGantry::connect(url, "") {
            Ok(g) => {
                running(url.to_owned());
                drive(c, g, camera, SimDoor::Http(url), journal, start, operator)
            }
            Err(e) => aborted(e),
        },
    }
}

/// Where a served simulator's camera and operator are reached, for `--camera sim`.
enum SimDoor<'a> {
    Pty(PathBuf),
    Http(&'a str),
}

/// Runs the plan on `gantry` with the camera asked for: the served simulator's (and its
/// operator), or a device (and a person at the terminal).
fn drive<G: Gantry>(
    c: &crate::driver::Compiled,
    gantry: G,
    camera: &str,
    door: SimDoor<'_>,
    journal: crate::exec::Journal,
    start: Start<'_>,
    operator: Option<super::OperatorArg>,
) -> u8 {
    let progress = Progress::new(c.plan.steps.len());
    let stop = stop_flag();
    if camera != "sim" {
        // A real bench: a person answers (checked in `on_board`).
        let by = answerer(operator, true);
        let [w, h] = c.machine.camera.resolution;
        return match DeviceCamera::open(camera, w, h) {
            Ok(cam) => {
                let op = super::simulate::operator(by, &progress, |_: &StepAction| Ok(()));
                finish(
                    c,
                    execute(c, gantry, cam, (op, by), journal, progress, stop, start),
                )
            }
            Err(e) => aborted(e),
        };
    }
    let by = answerer(operator, false);
    let outcome = match door {
        SimDoor::Pty(door) => execute(
            c,
            gantry,
            SideDoorCamera::new(&door),
            (
                super::simulate::operator(by, &progress, side_door_operator(&door)),
                by,
            ),
            journal,
            progress,
            stop,
            start,
        ),
        SimDoor::Http(url) => {
            let sim = HttpCamera::new(url)
                .and_then(|cam| HttpOperator::new(url, &c.plan).map(|op| (cam, op)));
            let (cam, mut op) = match sim {
                Ok(x) => x,
                Err(e) => return aborted(e),
            };
            let hands = move |a: &StepAction| op.step(a);
            let operator = super::simulate::operator(by, &progress, hands);
            execute(
                c,
                gantry,
                cam,
                (operator, by),
                journal,
                progress,
                stop,
                start,
            )
        }
    };
    finish(c, outcome)
}

#[derive(Args, Debug)]
pub(crate) struct SendArgs {
    /// The G-code file to stream (a `--dry-run` preview, or any RRF G-code).
    file: PathBuf,
    /// The serial port (or the simulator's pty link).
    #[arg(long, value_name = "PATH")]
    port: String,
    /// The machine whose soft limits and keep-out every line is checked against: a built-in
    /// machine (benchtop, six_bucket) or a machine YAML file.
    #[arg(long, value_name = "M", default_value = "benchtop")]
    machine: String,
}

/// The command part of a G-code line: no comment, no surrounding space.
fn code_of(line: &str) -> &str {
    crate::rrf::gcode::strip_comment(line).trim()
}

pub(crate) fn send(a: SendArgs) -> u8 {
    let text = match std::fs::File::open(&a.file).and_then(|f| {
        let mut s = String::new();
        f.take(MAX_GCODE_BYTES + 1).read_to_string(&mut s)?;
        Ok(s)
    }) {
        Ok(t) if t.len() as u64 > MAX_GCODE_BYTES => {
            eprintln!(
                "labrun: {} is larger than {} MiB",
                a.file.display(),
                MAX_GCODE_BYTES >> 20
            );
            return EXIT_INPUT;
        }
        Ok(t) => t,
        Err(e) => {
            eprintln!("labrun: cannot read {}: {e}", a.file.display());
            return EXIT_INPUT;
        }
    };
    // Each line with the byte offset it starts at, for a diagnostic that points into the file.
    let mut offset = 0;
    let numbered: Vec<(usize, &str)> = text
        .split_inclusive('\n')
        .map(|raw| {
            let at = offset;
            offset += raw.len();
            (at, raw.trim_end_matches(['\n', '\r']))
        })
        .collect();
    let lines: Vec<&str> = numbered
        .iter()
        .map(|(_, l)| code_of(l))
        .filter(|l| !l.is_empty())
        .collect();
    if let Some(l) = lines.iter().find(|l| l.len() > crate::rrf::MAX_LINE) {
        eprintln!(
            "labrun: a line of {} characters is longer than RRF takes ({}): {}…",
            l.len(),
            crate::rrf::MAX_LINE,
            &l[..40.min(l.len())]
        );
        return EXIT_INPUT;
    }
    // Every line goes through the motion guard before anything is sent, so that a file with a
    // line the guard refuses is refused whole: never cut off half-way with a tube in the
    // gripper. The guard reads only the lines, so this is the check each would meet before
    // it was sent.
    let machine = match crate::driver::resolve_machine(
        &a.machine,
        Path::new(""),
        None,
        &crate::diag::Source::new("--machine", ""),
    ) {
        Ok(m) => m,
        Err(d) => {
            super::report(&d);
            return EXIT_INPUT;
        }
    };
    let mut guard = crate::guard::Guard::new(&machine);
    for &(at, raw) in &numbered {
        if let Err(e) = guard.check(raw) {
            let mut d = crate::diag::Diagnostics::new();
            let source = crate::diag::Source::new(a.file.display().to_string(), text.as_str());
            let line = crate::span::LineIndex::new(&text).line(at);
            d.push(&source, e.shifted(at));
            super::report(&d);
            eprintln!(
                "labrun: nothing sent: line {line} of {} is refused by the motion guard (machine `{}`)",
                a.file.display(),
                machine.name
            );
            return EXIT_INPUT;
        }
    }
    let mut g = match SerialGantry::open(&a.port, SerialOptions::default()) {
        Ok(g) => g,
        Err(e) => return aborted(e),
    };
    let stop = stop_flag();
    let bar = ProgressBar::with_draw_target(Some(lines.len() as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("[{bar:40.cyan/blue}] {pos}/{len} lines {per_sec} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    // The guard again, line by line as each is sent, for what the board is doing now: a stop
    // during a spin switches the centrifuge off first (the file holds a spin in slices, so
    // the line in flight ends within one).
    let mut live = crate::guard::Guard::new(&machine);
    for l in &lines {
        if stop.load(Ordering::SeqCst) {
            bar.abandon_with_message("interrupted");
            let off = if live.rotor() == crate::guard::Rotor::Spinning {
                let line = format!("M42 P{} S0", machine.ports.centrifuge_power.port);
                match g.send(&line) {
                    Ok(_) => format!("switched the centrifuge off ({line}), then "),
                    Err(e) => format!("could not switch the centrifuge off ({e}); "),
                }
            } else {
                String::new()
            };
            // M112 over USB waits behind the command the board is running; queued moves
            // stop where they are.
            let _ = g.emergency_stop();
            eprintln!(
                "labrun: stopped after {} of {} lines; {off}sent M112 (emergency stop: the board halts and must be reset with M999)",
                bar.position(),
                lines.len()
            );
            return EXIT_INTERRUPTED;
        }
        // It passed the check above, from the same start.
        let _ = live.check(l);
        if let Err(e) = g.send(l) {
            bar.abandon();
            eprintln!("{:?}", miette::Report::new(e));
            eprintln!(
                "labrun: stopped after {} of {} lines",
                bar.position(),
                lines.len()
            );
            return EXIT_ABORTED;
        }
        bar.inc(1);
    }
    bar.finish();
    let s = start.elapsed().as_secs_f64();
    println!(
        "sent {} lines in {:.2} s ({:.0} lines/s); {} resent, {} lost oks settled by a query",
        lines.len(),
        s,
        lines.len() as f64 / s.max(1e-9),
        g.counters.resends,
        g.counters.settled_by_query
    );
    EXIT_OK
}

/// `--camera` without `--port` or `--duet` makes no sense.
pub(crate) fn usage_camera_without_port() -> u8 {
    eprintln!("labrun: --camera needs --port or --duet (a simulated run renders its own frames)");
    EXIT_USAGE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_go_and_quoted_semicolons_stay() {
        assert_eq!(code_of("G1 Z160 F3000 ; safe Z"), "G1 Z160 F3000");
        assert_eq!(code_of("; only a comment"), "");
        assert_eq!(code_of("M291 P\"a; b\" S2 ; wait"), "M291 P\"a; b\" S2");
        assert_eq!(code_of("   "), "");
    }
}
