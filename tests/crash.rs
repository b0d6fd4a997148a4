//! The crash test: `labrun protocols/dna_extraction.proto --port LINK` is killed with SIGKILL
//! at many points of its run on the pty simulator, then `labrun resume RUNDIR` carries it on.
//! After every resume each tube must be where the protocol says it ends, in the simulated
//! world itself, with no tube lost or duplicated and nothing the world counts as a fault (a
//! grip that closes on nothing, a tube dropped, a spin with the arm over the rotor). The same
//! simulated bench serves both processes, as a board would stay powered while its host dies.
//! The exact kill points (breakpoints on the board: every kind of step, every spin) are run
//! over the pty and over the Duet HTTP API alike; the tests at the end cut in-process runs,
//! whose board loses power with them.
//!
//! The served benches' cameras draw clean frames, in the camera's 640×360 mode
//! ([`quarter_camera`]): what is tested here is the kill and the resume. Vision under hard
//! light is measured on its own (`labrun eval`, `labrun trials`); on a hard bench a
//! glare-pulled fit, read at 0.58, once sent a gripper 1.6 mm wide of a tube, which a crash
//! test would then report as a resume that lost it.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use labrun::codegen::{self, Options, Program};
use labrun::driver::Compiled;
use labrun::server::http::HttpOptions;
use labrun::sim::link::LinkFaults;
use labrun::sim::render::Conditions;

const PROTOCOL: &str = "protocols/dna_extraction.proto";

/// Every kind of step the protocol has, as the journal names them.
const KINDS: [&str; 11] = [
    "home",
    "attach_tool",
    "detect",
    "load",
    "park",
    "spin",
    "unload",
    "pause",
    "place",
    "fill",
    "wait",
];

/// How many evenly spread points the run is killed at, beside the aimed ones.
const POINTS: usize = 24;

/// The protocol's machine with its camera in its 640×360 mode (the C270 has one), written
/// as a machine file in `dir`: the bench as it is, with a quarter of the pixels to draw and
/// to read. These tests run about a hundred whole protocols, each of about twenty detects,
/// and drawing the simulated frames is most of their time; vision at the full resolution
/// is measured by `labrun eval` and `labrun trials`.
fn quarter_camera(protocol: &str, dir: &Path) -> PathBuf {
    let c = labrun::driver::compile_file(&common::root().join(protocol), None).unwrap();
    let mut m = c.machine;
    m.name = format!("{}-640x360", m.name);
    let cam = &mut m.camera;
    let k = 640.0 / f64::from(cam.resolution[0]);
    cam.resolution = [640, (f64::from(cam.resolution[1]) * k).round() as u32];
    (cam.fx, cam.fy, cam.cx, cam.cy) = (k * cam.fx, k * cam.fy, k * cam.cx, k * cam.cy);
    let path = dir.join("machine-640x360.yaml");
    std::fs::write(&path, serde_yaml::to_string(&m).unwrap()).unwrap();
    path
}

/// The protocol compiled on the machine in `machine`, and its dry-run program: the lines a
/// run sends at least (a detect that looks again sends more).
fn dna(machine: &Path) -> (Compiled, Program) {
    let c = labrun::driver::compile_file(
        &common::root().join(PROTOCOL),
        Some(machine.to_str().unwrap()),
    )
    .unwrap();
    let program = codegen::generate(&c.plan, &c.machine, Options::default()).unwrap();
    (c, program)
}

/// Whether the run has reached the point to kill it at: its journal shows `at` lines sent
/// and a line that contains every part of `marker` (parts joined by ` && `). The journal is
/// read as it grows, each call reading only what was appended since the last: a run is
/// polled every millisecond, and its journal grows to hundreds of kilobytes.
fn reached(at: usize, marker: &str) -> impl FnMut(&Path) -> bool + '_ {
    use std::io::{Read, Seek, SeekFrom};
    let (mut offset, mut pending, mut sent, mut marked) = (0u64, Vec::new(), 0, false);
    move |journal| {
        let Ok(mut f) = std::fs::File::open(journal) else {
            return false;
        };
        let mut fresh = Vec::new();
        if f.seek(SeekFrom::Start(offset)).is_err() || f.read_to_end(&mut fresh).is_err() {
            return false;
        }
        offset += fresh.len() as u64;
        pending.extend_from_slice(&fresh);
        while let Some(end) = pending.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = pending.drain(..=end).collect();
            let line = String::from_utf8_lossy(&line);
            sent += line.matches("\"ev\":\"sent\"").count();
            marked |= marker.split(" && ").all(|m| line.contains(m));
        }
        sent >= at && marked
    }
}

/// Runs `labrun ARGS --runs RUNS` and kills it with SIGKILL as soon as `ready` says so of
/// its journal; the run folder.
fn kill_when(
    args: &[&str],
    runs: &Path,
    what: &str,
    mut ready: impl FnMut(&Path) -> bool,
) -> Result<PathBuf, String> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(args)
        .arg("--runs")
        .arg(runs)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let mut dir = None;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Err(format!("the run ended ({status}) before {what}"));
        }
        if dir.is_none() {
            dir = common::run_dir(runs);
        }
        if let Some(d) = &dir {
            if ready(&d.join("journal.jsonl")) {
                child.kill().unwrap(); // SIGKILL
                child.wait().unwrap();
                return Ok(d.clone());
            }
        }
        if start.elapsed() > Duration::from_secs(600) {
            let _ = child.kill();
            return Err(format!("the run never reached {what}"));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The served board a run is killed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Board {
    /// `--port`: the pty simulator, as a Duet over USB.
    Pty,
    /// `--duet`: the Duet HTTP API.
    Http,
}

/// Where a run is killed.
#[derive(Debug, Clone)]
enum Point {
    /// Once its journal shows this many lines sent: where exactly depends on timing, so
    /// these also land between a line's reply and its journal record.
    Lines(usize),
    /// With the board stopped just after running the `nth` line whose command is this, in
    /// a step of this kind: the line is in flight, its reply not yet read. Exact.
    Break(String, usize, String),
    /// With the simulated operator's `nth` request carried out, in a step of this kind, and
    /// its answer not yet back: the operator has done the step, the host does not know it.
    /// Exact.
    Operator(usize, String),
}

/// Where a killed run ended: the last step record's number and kind, and the last record
/// with how many records the journal holds (kills after two slices of one spin end after
/// the same `ack G4 S2`, but not alike).
type Ended = (u64, String, String);

/// Where a journal ends.
fn where_it_ended(journal: &Path) -> Ended {
    let records = labrun::exec::journal::read(journal)
        .expect("the journal reads back")
        .values();
    let step =
        records
            .iter()
            .rev()
            .find(|r| r["ev"] == "step")
            .map_or((0, "header".to_owned()), |r| {
                let kind = r["action"].as_str().unwrap_or("").to_owned();
                (r["step"].as_u64().unwrap_or(0), kind)
            });
    let last = records
        .last()
        .map(|r| format!("{} {} (record {})", r["ev"], r["gcode"], records.len()))
        .unwrap_or_default();
    (step.0, step.1, last)
}

/// Whether a kill at a breakpoint landed where it was aimed: with the line in flight (sent,
/// not acknowledged; over HTTP the host may have queued more after it) in a step of its
/// kind, or with the operator's step begun and its end not journaled.
fn landed(journal: &Path, point: &Point) -> Result<(), String> {
    let records = labrun::exec::journal::read(journal)
        .expect("the journal reads back")
        .values();
    let kind_at = |j: usize| {
        records[..=j]
            .iter()
            .rev()
            .find(|r| r["ev"] == "step")
            .map(|r| r["action"].clone())
    };
    match point {
        Point::Lines(_) => Ok(()),
        Point::Break(command, _, kind) => {
            let j = records
                .iter()
                .rposition(|r| r["gcode"] == command.as_str())
                .ok_or("the line was never sent")?;
            if records[j]["ev"] != "sent" || kind_at(j) != Some(kind.as_str().into()) {
                return Err(format!("its last record is {}", records[j]));
            }
            Ok(())
        }
        Point::Operator(_, kind) => {
            let s = records
                .iter()
                .rposition(|r| r["ev"] == "step")
                .ok_or("no step began")?;
            let ended = records[s..]
                .iter()
                .any(|r| r["ev"] == "operator" || r["ev"] == "done");
            if records[s]["action"] != kind.as_str() || ended {
                return Err(format!("the last step is {}", records[s]));
            }
            Ok(())
        }
    }
}

/// Kills the run at `point`, resumes it, and checks the world. Returns where the kill
/// landed, or what went wrong.
fn kill_and_resume(k: usize, point: &Point, board: Board) -> Result<Ended, String> {
    let tmp = tempfile::tempdir().unwrap();
    let link = std::env::temp_dir().join(format!("labrun-crash-{}-{k}", std::process::id()));
    let seed = 100 + k as u64;
    let machine = quarter_camera(PROTOCOL, tmp.path());
    // The board: the pty simulator, or the same kind of bench served by the Duet HTTP API
    // (fast-forward).
    let (c, bench) = common::bench_on(PROTOCOL, Some(&machine), seed, Conditions::Clean);
    let (pty, http) = match board {
        Board::Pty => {
            let server =
                common::serve_bench(&c, &bench, link.clone(), seed, LinkFaults::default(), false);
            (Some(server), None)
        }
        Board::Http => {
            let opts = HttpOptions {
                plan: Some(c.plan.clone()),
                speed: f64::INFINITY,
                ..HttpOptions::default()
            };
            let server = labrun::server::http::serve("127.0.0.1:0", bench.clone(), opts)
                .expect("the HTTP server starts");
            (None, Some(server))
        }
    };
    let (flag, target) = match &http {
        Some(server) => ("--duet", server.url()),
        None => ("--port", link.to_string_lossy().into_owned()),
    };
    let brk = match (&pty, &http) {
        (Some(server), _) => server.breakpoints().clone(),
        (_, Some(server)) => server.breakpoints().clone(),
        _ => unreachable!("one board serves the run"),
    };
    let runs = tmp.path().join("runs");
    let machine_arg = machine.to_str().unwrap();
    let args = [PROTOCOL, "--machine", machine_arg, flag, &target];
    let killed = match point {
        Point::Lines(at) => kill_when(
            &args,
            &runs,
            &format!("{at} lines were sent"),
            reached(*at, ""),
        ),
        Point::Break(..) | Point::Operator(..) => {
            let what = match point {
                Point::Break(command, nth, _) => {
                    brk.line(command, *nth);
                    format!("the board ran `{command}` {nth} times")
                }
                Point::Operator(nth, _) => {
                    brk.operator(*nth);
                    format!("the operator carried out request {nth}")
                }
                Point::Lines(_) => unreachable!(),
            };
            let killed = kill_when(&args, &runs, &what, |_| brk.hit());
            brk.release();
            killed
        }
    };
    let dir = killed.map_err(|e| format!("point {k} ({point:?}): {e}"))?;
    let ended = where_it_ended(&dir.join("journal.jsonl"));
    landed(&dir.join("journal.jsonl"), point)
        .map_err(|e| format!("point {k} ({point:?}) did not land as aimed: {e}"))?;
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .arg("resume")
        .arg(&dir)
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let said = format!(
        "point {k} (killed at {point:?}, in step {} {}, after `{}`):\n{}\n{}",
        ended.0,
        ended.1,
        ended.2,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !out.status.success() {
        return Err(format!("the resume failed: {said}"));
    }
    let b = bench.lock().unwrap();
    let (world, want) = common::world_and_protocol_ends(&c, &b);
    if world != want {
        return Err(format!(
            "tubes not where the protocol says: {world:?}, not {want:?}: {said}"
        ));
    }
    if !b.world.faults().is_empty() {
        return Err(format!(
            "the world saw faults: {:?}\n{said}",
            b.world.faults()
        ));
    }
    // None lost, none duplicated: every tube in one place, no two in the same.
    let places: BTreeSet<String> = world.iter().map(|(_, p)| format!("{p:?}")).collect();
    if places.len() != world.len() {
        return Err(format!("two tubes in one place: {said}"));
    }
    // The journal ends with the run finished.
    let records = labrun::exec::journal::read(&dir.join("journal.jsonl"))
        .unwrap()
        .values();
    if records.last().map(|r| &r["ev"]) != Some(&"end".into()) {
        return Err(format!("the journal does not end with `end`: {said}"));
    }
    drop(b);
    drop(pty);
    drop(http);
    Ok(ended)
}

/// Kills the run at every point on boards of one kind, two at a time (each point has its
/// own bench, link and run folder), and checks that every kill landed where it was aimed
/// and every run resumed to the protocol's end. Returns where the kills landed.
fn kill_everywhere(points: &[Point], board: Board, first: usize) -> Vec<Ended> {
    let mut results: Vec<(usize, Result<Ended, String>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..2)
            .map(|w| {
                let mine: Vec<_> = points
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| k % 2 == w)
                    .collect();
                s.spawn(move || {
                    mine.into_iter()
                        .map(|(k, point)| (k, kill_and_resume(first + k, point, board)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("a kill point panicked"))
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    let failed: Vec<&String> = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().err())
        .collect();
    assert!(
        failed.is_empty(),
        "{board:?}: {} of {} kill points failed:\n\n{}",
        failed.len(),
        points.len(),
        failed
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n\n")
    );
    let ended: Vec<Ended> = results.into_iter().filter_map(|(_, r)| r.ok()).collect();
    let mut by_kind: std::collections::BTreeMap<&str, usize> = Default::default();
    for e in &ended {
        *by_kind.entry(e.1.as_str()).or_default() += 1;
    }
    eprintln!("{board:?}: kills by the kind of step they landed in: {by_kind:?}");
    ended
}

#[test]
fn a_run_killed_at_any_point_resumes_and_every_tube_ends_where_the_protocol_says() {
    let tmp = tempfile::tempdir().unwrap();
    let (c, program) = dna(&quarter_camera(PROTOCOL, tmp.path()));
    let total = program.commands().count();
    let mut points: Vec<Point> = (0..POINTS)
        .map(|k| Point::Lines(1 + k * (total - 2) / (POINTS - 1)))
        .collect();
    points.extend(breaks(&c.plan, &program, Aim::FirstMiddleLast));
    let ended = kill_everywhere(&points, Board::Pty, 0);
    // Kills aimed at lines close together, or at a line an evenly spread point also reached,
    // can leave journals that end alike.
    let distinct: BTreeSet<_> = ended.iter().collect();
    assert!(
        distinct.len() >= 50,
        "only {} distinct kill points of {}: {ended:?}",
        distinct.len(),
        points.len()
    );
    let kinds: BTreeSet<&str> = ended.iter().map(|e| e.1.as_str()).collect();
    for kind in KINDS {
        assert!(
            kinds.contains(kind),
            "no kill landed in a {kind} step: {kinds:?}"
        );
    }
}

/// The same over the Duet HTTP API (`--duet URL`): every aimed point (the first step of
/// each kind at its middle line only: the pty board walks its first and last), and a few
/// evenly spread. This covers the resume's transport (the homed query and M114 through `rr_gcode`
/// and `rr_reply`, and a resume that finds the run's own `--duet`), on a board that kept
/// power as the pty's did.
#[test]
fn a_run_over_http_killed_and_resumed_ends_where_the_protocol_says() {
    const HTTP_POINTS: usize = 6;
    let tmp = tempfile::tempdir().unwrap();
    let (c, program) = dna(&quarter_camera(PROTOCOL, tmp.path()));
    let total = program.commands().count();
    let mut points: Vec<Point> = (0..HTTP_POINTS)
        .map(|i| Point::Lines((2 * i + 1) * total / (2 * HTTP_POINTS)))
        .collect();
    points.extend(breaks(&c.plan, &program, Aim::Middle));
    // Over HTTP the host queues lines ahead, so kills at lines close together can leave
    // journals that end alike: each landing was checked instead.
    let ended = kill_everywhere(&points, Board::Http, 1000);
    assert_eq!(ended.len(), points.len());
}

/// Exact kill points, as breakpoints on the board:
///
/// - the first step of every kind stopped at its first, middle and last line (with
///   [`Aim::Middle`], its middle line only), and, for an
///   operator step (pause, fill, place), with the operator's part done and the host not
///   told;
/// - each spin of the protocol stopped at one of its lines in turn (the centrifuge switched
///   on, the spin's dwell, switched off, the coast), so that kills land with the rotor about
///   to spin, spinning and coasting;
/// - the first, a middle and the last detect, as the camera moves over the rotor.
///
/// A line's count in the program is its count in the run as long as nothing the camera
/// sees adds lines before it (a look again from a side): the kill's landing is checked, so
/// a count that drifted fails rather than passes unaimed.
fn breaks(plan: &labrun::plan::Plan, program: &Program, aim: Aim) -> Vec<Point> {
    use labrun::plan::StepAction;
    let detects = program
        .steps()
        .iter()
        .filter(|s| matches!(plan.steps[s.step].action, StepAction::Detect { .. }))
        .count();
    let aimed_detects = [0, detects / 2, detects.saturating_sub(1)];
    let mut seen: std::collections::HashMap<&str, usize> = Default::default();
    for line in program.header() {
        *seen.entry(line.code).or_default() += 1;
    }
    let mut kinds = BTreeSet::new();
    let (mut points, mut spins, mut detect, mut operator) = (Vec::new(), 0, 0, 0);
    for step in program.steps() {
        let action = &plan.steps[step.step].action;
        let kind = serde_json::to_value(action).unwrap()["action"]
            .as_str()
            .unwrap()
            .to_owned();
        let lines: Vec<&str> = program
            .step_lines(step)
            .map(|l| l.code)
            .filter(|c| !c.is_empty())
            .collect();
        let first_of_kind = kinds.insert(kind.clone());
        // Indices into `lines` to stop at.
        let mut aimed: BTreeSet<usize> = BTreeSet::new();
        if first_of_kind && !lines.is_empty() {
            aimed.insert(lines.len() / 2);
            if aim == Aim::FirstMiddleLast {
                aimed.extend([0, lines.len() - 1]);
            }
        }
        match action {
            StepAction::Spin { .. } => {
                let targets: Vec<usize> =
                    (0..lines.len()).filter(|&i| lines[i] != "M400").collect();
                spins += 1;
                aimed.insert(targets[(spins - 1) % targets.len()]);
            }
            StepAction::Detect { .. } => {
                detect += 1;
                if aimed_detects.contains(&(detect - 1)) {
                    aimed.extend(lines.iter().position(|c| c.starts_with("G1 X")));
                }
            }
            _ => {}
        }
        for (i, code) in lines.iter().enumerate() {
            let n = seen.entry(code).or_default();
            *n += 1;
            if aimed.contains(&i) {
                points.push(Point::Break((*code).to_owned(), *n, kind.clone()));
            }
        }
        if matches!(
            action,
            StepAction::Pause { .. } | StepAction::Fill { .. } | StepAction::Place { .. }
        ) {
            operator += 1;
            if first_of_kind {
                points.push(Point::Operator(operator, kind));
            }
        }
    }
    for kind in KINDS {
        assert!(kinds.contains(kind), "the protocol has no `{kind}` step");
    }
    assert!(spins >= 4, "too few spins to aim at: {points:?}");
    points
}

/// Which lines of the first step of each kind [`breaks`] aims at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Aim {
    FirstMiddleLast,
    Middle,
}

/// Kills an in-process simulated run of `protocol` once its journal shows `at` lines sent
/// and contains `marker`. The run goes on the wall clock (`--realtime`), so that the state
/// the kill is aimed at (a move under way, a tube in the gripper) lasts hundreds of
/// milliseconds, not the few a fast-forward run takes: a late poll still finds it.
fn killed_sim_run(protocol: &str, runs: &Path, at: usize, marker: &str) -> PathBuf {
    kill_when(
        &[protocol, "--realtime"],
        runs,
        "it was killed",
        reached(at, marker),
    )
    .expect("the run is killed")
}

#[test]
fn status_says_where_every_tube_is_and_resume_refuses_what_it_cannot_do() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    // A run on the in-process simulator, killed while the tool is being attached.
    let dir = killed_sim_run("protocols/minimal.proto", &runs, 12, "");
    let (code, out, err) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("state: cut off"), "{out}");
    assert!(out.contains("sample") && out.contains("balance"), "{out}");
    let (code, json, err) =
        common::labrun_in(&["status".as_ref(), dir.as_os_str(), "--json".as_ref()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["ending"]["state"], "cut_off");
    assert_eq!(v["tubes"].as_array().unwrap().len(), 2);
    // Steps count from 1 in the JSON as in the text, and the text says how to carry on
    // and ends on no dangling line.
    assert_eq!(v["resume"]["step"], v["next_step"], "{json}");
    assert!(v["resume"]["line"].as_u64().unwrap() >= 1, "{json}");
    assert!(
        out.contains(&format!(
            "`labrun resume {}` carries on at step {} of {}, from its G-code line {},",
            dir.display(),
            v["next_step"],
            v["steps"],
            v["resume"]["line"]
        )),
        "{out}"
    );
    assert!(!out.trim_end().ends_with(':'), "{out}");
    // Its bench ended with the process: a new one is built as the journal left it, and the
    // run carries on there, homing first.
    let (code, out, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(err.contains("it homes again"), "{err}");
    let records = labrun::exec::journal::read(&dir.join("journal.jsonl"))
        .unwrap()
        .values();
    let end = records.last().unwrap();
    assert_eq!(end["ev"], "end");
    assert_eq!(end["ledger"][0]["at"], "rack.A1");
    assert_eq!(end["ledger"][1]["at"], "rack.A2");
    // Killed while the gripper held a tube: a rebuilt bench (a board just switched on)
    // cannot know whether the gripper still holds it, so the resume refuses.
    let held = killed_sim_run(
        "protocols/minimal.proto",
        &tmp.path().join("runs-held"),
        0,
        r#""ev":"ack" && "gcode":"M280 P0 S20""#,
    );
    let (code, _, err) = common::labrun_in(&["resume".as_ref(), held.as_os_str()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("labrun::resume::in_doubt"), "{err}");
    // A protocol that changed since is refused.
    let copy = tmp.path().join("minimal.proto");
    let text = std::fs::read_to_string(common::root().join("protocols/minimal.proto")).unwrap();
    std::fs::write(&copy, &text).unwrap();
    let dir2 = killed_sim_run(copy.to_str().unwrap(), &tmp.path().join("runs2"), 12, "");
    std::fs::write(&copy, text.replace("for 30 s", "for 40 s")).unwrap();
    let (code, _, err) = common::labrun_in(&["status".as_ref(), dir2.as_os_str()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("labrun::resume::plan_changed"), "{err}");
    // A journal that is not one.
    std::fs::write(dir2.join("journal.jsonl"), "not json\n{}\n").unwrap();
    let (code, _, err) = common::labrun_in(&["resume".as_ref(), dir2.as_os_str()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("labrun::journal::torn"), "{err}");
}

/// `labrun protocols/minimal.proto` run to its end on the in-process simulator; its folder.
fn finished_minimal_run(runs: &Path) -> PathBuf {
    let (code, _, err) = common::labrun_in(&[
        "protocols/minimal.proto".as_ref(),
        "--runs".as_ref(),
        runs.as_os_str(),
    ]);
    assert_eq!(code, 0, "{err}");
    common::run_dir(runs).unwrap()
}

#[test]
fn a_finished_run_has_nothing_to_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = finished_minimal_run(&tmp.path().join("runs"));
    let (code, out, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("nothing to resume"), "{err}");
    assert!(out.contains("sample") && out.contains("rack.A1"), "{out}");
    let (_, out, _) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
    assert!(out.contains("state: finished"), "{out}");
}

/// A run on the in-process simulator, cut off at every record of its spin: the centrifuge's
/// on line sent and not acknowledged, acknowledged, the spin's dwell under way and done, the
/// off line and the coast. A SIGKILL leaves exactly such a journal, since every record is
/// synced as it is written, so each cut is made by truncating a finished run's journal: the
/// moment is aimed, not timed. Each resumes on a bench rebuilt as a board that lost power
/// (no ports, not homed), which must be configured before its centrifuge can be switched
/// off, and must end with every tube where the clean run left it.
#[test]
fn an_in_process_run_cut_off_anywhere_in_a_spin_resumes_on_a_board_that_lost_power() {
    let tmp = tempfile::tempdir().unwrap();
    let minimal = "protocols/minimal.proto";
    let machine = quarter_camera(minimal, tmp.path());
    let clean = common::CleanRun::on(minimal, Some(&machine), &tmp.path().join("runs"));
    let records = &clean.records;
    let end_ledger = clean.end_ledger();
    let on = "M42 P0 S1";
    let spin = records
        .iter()
        .find(|r| r["ev"] == "sent" && r["gcode"] == on)
        .map(|r| r["step"].clone())
        .expect("the run switches the centrifuge on");
    let cuts: Vec<usize> = records
        .iter()
        .enumerate()
        .filter(|(_, r)| r["step"] == spin && (r["ev"] == "sent" || r["ev"] == "ack"))
        .map(|(i, _)| i)
        .collect();
    assert!(cuts.len() >= 8, "{cuts:?}");
    let resume = |k: usize, cut: usize| -> Result<(), String> {
        let dir = clean.cut(&tmp.path().join(format!("cut{k}")), cut);
        let at = format!("{} {}", records[cut]["ev"], records[cut]["gcode"]);
        let (code, out, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
        if code != 0 {
            return Err(format!("cut after `{at}`: exit {code}\n{out}{err}"));
        }
        let after = labrun::exec::journal::read(&dir.join("journal.jsonl"))
            .unwrap()
            .values();
        let end = after.last().unwrap();
        if end["ev"] != "end" || end["ledger"] != end_ledger {
            return Err(format!("cut after `{at}`: ended with {end}"));
        }
        // Once the on line has gone out, the resume must switch the centrifuge off, and a
        // board that lost power only after configuring its ports.
        let sent: Vec<&str> = after[cut + 1..]
            .iter()
            .filter(|r| r["ev"] == "sent")
            .filter_map(|r| r["gcode"].as_str())
            .collect();
        let first_off = sent.iter().position(|l| *l == "M42 P0 S0");
        let port = sent.iter().position(|l| l.starts_with("M950 P0"));
        if !matches!((port, first_off), (Some(p), Some(o)) if p < o) {
            return Err(format!(
                "cut after `{at}`: the resume sent {sent:?} (the port must be configured before the off line)"
            ));
        }
        Ok(())
    };
    let failures = two_at_a_time(&cuts, |k, &cut| resume(k, cut));
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// Calls `f(k, item)` on every item, two at a time (one a core), and gathers the errors in
/// the items' order.
fn two_at_a_time<T: Sync>(
    items: &[T],
    f: impl Fn(usize, &T) -> Result<(), String> + Sync,
) -> Vec<String> {
    let run = |parity: usize| {
        items
            .iter()
            .enumerate()
            .filter(|(k, _)| k % 2 == parity)
            .filter_map(|(k, item)| f(k, item).err().map(|e| (k, e)))
            .collect::<Vec<_>>()
    };
    let mut failures: Vec<(usize, String)> = std::thread::scope(|s| {
        let odd = s.spawn(|| run(1));
        let mut even = run(0);
        even.extend(odd.join().expect("a resume panicked"));
        even
    });
    failures.sort_by_key(|(k, _)| *k);
    failures.into_iter().map(|(_, e)| e).collect()
}

/// DNA extraction on the in-process simulator, cut off in the first step of every kind it
/// has (home, attach_tool, detect, load, park, spin, unload, pause, place, fill, wait): just
/// after the step's start, halfway through its records, and with every line acknowledged
/// but its `done` not written. Like the spin test above, each cut is a finished run's
/// journal truncated there, which is what a SIGKILL leaves. Each resumes on a bench rebuilt
/// as a board that lost power. Where the cut leaves a tube in the gripper the resume must
/// refuse, and then the operator settles it back at its source (`--tube`); nowhere else may
/// it refuse. Every run must end with every tube where the clean run left it.
#[test]
fn an_in_process_run_cut_off_in_every_kind_of_step_resumes_on_a_board_that_lost_power() {
    let tmp = tempfile::tempdir().unwrap();
    let machine = quarter_camera(PROTOCOL, tmp.path());
    let clean = common::CleanRun::on(PROTOCOL, Some(&machine), &tmp.path().join("runs"));
    let records = &clean.records;
    let end_ledger = clean.end_ledger();
    // The first step of each kind: its record's index, its `done`'s, and the record.
    let mut kinds = BTreeSet::new();
    let mut cuts = Vec::new();
    for (s, r) in records.iter().enumerate() {
        if r["ev"] != "step" || !kinds.insert(r["action"].as_str().unwrap().to_owned()) {
            continue;
        }
        let done = s + records[s..]
            .iter()
            .position(|d| d["ev"] == "done" && d["step"] == r["step"])
            .expect("the clean run finished the step");
        let mut at = vec![s, (s + done) / 2, done - 1];
        at.dedup();
        cuts.extend(at.into_iter().map(|c| (c, r.clone())));
    }
    for kind in KINDS {
        assert!(kinds.contains(kind), "the protocol has no `{kind}` step");
    }
    let resume = |k: usize, cut: usize, step: &serde_json::Value| -> Result<(), String> {
        let dir = clean.cut(&tmp.path().join(format!("cut{k}")), cut);
        let at = format!(
            "cut in step {} (`{}`) after `{} {}`",
            step["step"], step["action"], records[cut]["ev"], records[cut]["gcode"]
        );
        let (mut code, mut out, mut err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
        if code == 1 && err.contains("labrun::resume::in_doubt") {
            let source = match step["action"].as_str() {
                Some("load") => step["from"].as_str().unwrap().to_owned(),
                Some("unload") => format!("bucket {}", step["bucket"]),
                _ => return Err(format!("{at}: a tube in doubt outside a transfer\n{err}")),
            };
            let said = format!("{}={source}", step["tube"].as_str().unwrap());
            (code, out, err) = common::labrun_in(&[
                "resume".as_ref(),
                dir.as_os_str(),
                "--tube".as_ref(),
                said.as_ref(),
            ]);
        }
        if code != 0 {
            return Err(format!("{at}: exit {code}\n{out}{err}"));
        }
        let after = labrun::exec::journal::read(&dir.join("journal.jsonl"))
            .unwrap()
            .values();
        let end = after.last().unwrap();
        if end["ev"] != "end" || end["ledger"] != end_ledger {
            return Err(format!("{at}: ended with {end}"));
        }
        Ok(())
    };
    let failures = two_at_a_time(&cuts, |k, (cut, step)| resume(k, *cut, step));
    assert!(cuts.len() >= 30, "{} cuts", cuts.len());
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
