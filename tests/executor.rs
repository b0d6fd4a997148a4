//! The executor against a scripted gantry that expects exact traffic: every line, in order,
//! with the reply the script gives it. The camera renders clean frames of a rotor at a known
//! angle, so the bucket targets the executor sends must come from what vision measured.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::collections::VecDeque;

use labrun::backend::{BackendError, Camera, ErrorKind, Gantry};
use labrun::driver::compile_file;
use labrun::exec::{ExecError, Executor, Observer, Where};
use labrun::machine::Machine;
use labrun::plan::Place;
use labrun::sim::render::{render, Scene};
use labrun::vision::BucketVerdict;
use opencv::core::Mat;

/// What the script expects next.
#[derive(Debug, Clone)]
enum Expect {
    Line(&'static str),
    /// `G1 X.. Y.. F9000` to either bucket of the 2-bucket rotor (which one is bucket 1 is
    /// the executor's choice at its first detect, since the empty rotor is symmetric); the
    /// coordinates must be within 0.1 mm of one of them.
    Bucket,
}

#[derive(Debug, Clone)]
enum Answer {
    Ok,
    Fail(ErrorKind, &'static str),
}

struct Scripted {
    script: VecDeque<(Expect, Answer)>,
    /// Every line received, in order.
    log: Vec<String>,
    buckets: [(f64, f64); 2],
}

impl Scripted {
    fn new(m: &Machine, rotor_deg: f64, script: Vec<(Expect, Answer)>) -> Self {
        let b = |i| {
            let p = m.bucket_xy(i, rotor_deg);
            (p.x, p.y)
        };
        Scripted {
            script: script.into(),
            log: Vec::new(),
            buckets: [b(0), b(1)],
        }
    }
}

fn xy(line: &str) -> Option<(f64, f64)> {
    let mut words = line.split(' ');
    if words.next() != Some("G1") {
        return None;
    }
    let (mut x, mut y) = (None, None);
    for w in words {
        match w.split_at(1) {
            ("X", v) => x = v.parse().ok(),
            ("Y", v) => y = v.parse().ok(),
            ("F", "9000") => {}
            _ => return None,
        }
    }
    Some((x?, y?))
}

impl Gantry for Scripted {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        self.log.push(line.to_owned());
        let n = self.log.len();
        let Some((expect, answer)) = self.script.pop_front() else {
            panic!("line {n}: `{line}` sent after the script ended");
        };
        match expect {
            Expect::Line(want) => assert_eq!(line, want, "line {n}"),
            Expect::Bucket => {
                let (x, y) =
                    xy(line).unwrap_or_else(|| panic!("line {n}: `{line}` is not an XY move"));
                assert!(
                    self.buckets
                        .iter()
                        .any(|b| (b.0 - x).abs() < 0.1 && (b.1 - y).abs() < 0.1),
                    "line {n}: `{line}` is not over a bucket {:?}",
                    self.buckets
                );
            }
        }
        match answer {
            Answer::Ok => Ok(String::new()),
            Answer::Fail(kind, msg) => Err(BackendError::new(kind, msg).on_line(line)),
        }
    }

    fn clock(&self) -> f64 {
        self.log.len() as f64
    }
}

/// Clean frames of the rotor at one angle, with what the buckets hold.
struct Frames<'m> {
    m: &'m Machine,
    scenes: VecDeque<Scene>,
    last: Option<Scene>,
}

impl Camera for Frames<'_> {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let scene = self
            .scenes
            .pop_front()
            .or_else(|| self.last.clone())
            .expect("a scene");
        self.last = Some(scene.clone());
        render(self.m, &scene)
            .map(|(img, _)| img)
            .map_err(|e| BackendError::new(ErrorKind::Fault, e.to_string()))
    }
}

const ROTOR_DEG: f64 = 30.0;

fn ok(l: &'static str) -> (Expect, Answer) {
    (Expect::Line(l), Answer::Ok)
}

const HEADER: [&str; 8] = [
    "G21",
    "G90",
    "M564 S1 H1",
    "M950 P0 C\"fan2\"",
    "M950 P1 C\"e1heat\"",
    "M950 S0 C\"exp.heater3\"",
    "M42 P0 S0",
    "set global.labrun_off_at = 0",
];
const HOME: [&str; 3] = ["G28", "G1 Z160 F3000", "G1 A0 F1800"];
const ATTACH: [&str; 6] = [
    "G1 Z160 F3000",
    "G1 X20 Y280 F9000",
    "G1 Z60 F3000",
    "M42 P1 S1",
    "G4 P300",
    "G1 Z160 F3000",
];
const DETECT: [&str; 4] = [
    "G1 Z160 F3000",
    "G1 X150 Y105 Z180 F9000",
    "M400",
    "G4 P250",
];

/// The whole traffic of `tests/data/protocols/load_unload.proto`, every line answered `ok`.
fn full_script() -> Vec<(Expect, Answer)> {
    let mut s: Vec<(Expect, Answer)> = Vec::new();
    s.extend(HEADER.map(ok));
    s.extend(HOME.map(ok));
    s.extend(ATTACH.map(ok));
    s.extend(DETECT.map(ok));
    // load s from rack.A1 into bucket 1
    s.extend(
        [
            "G1 Z160 F3000",
            "G1 X30 Y30 F9000",
            "M280 P0 S80",
            "G1 Z48 F3000",
            "M280 P0 S20",
            "G4 P300",
            "G1 Z160 F3000",
        ]
        .map(ok),
    );
    s.push((Expect::Bucket, Answer::Ok));
    s.extend(["G1 Z95 F3000", "M280 P0 S80", "G4 P300", "G1 Z160 F3000"].map(ok));
    // unload s from bucket 1 to rack.A1
    s.push(ok("G1 Z160 F3000"));
    s.push((Expect::Bucket, Answer::Ok));
    s.extend(
        [
            "M280 P0 S80",
            "G1 Z86 F3000",
            "M280 P0 S20",
            "G4 P300",
            "G1 Z160 F3000",
            "G1 X30 Y30 F9000",
            "G1 Z56 F3000",
            "M280 P0 S80",
            "G4 P300",
            "G1 Z160 F3000",
        ]
        .map(ok),
    );
    // the camera confirms the unload, then the gantry parks
    s.extend(DETECT.map(ok));
    s.extend(["G1 Z160 F3000", "G1 X280 Y20 F9000", "M400"].map(ok));
    s.extend(["M400", "M42 P0 S0"].map(ok));
    s
}

struct Run {
    result: Result<labrun::exec::RunReport, ExecError>,
    log: Vec<String>,
    left: usize,
    ledger: labrun::exec::Ledger,
    labels: Seen,
}

fn run(script: Vec<(Expect, Answer)>, scenes: Vec<Scene>) -> Run {
    let c = compile_file(
        &common::root().join("tests/data/protocols/load_unload.proto"),
        None,
    )
    .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)));
    let gantry = Scripted::new(&c.machine, ROTOR_DEG, script);
    let camera = Frames {
        m: &c.machine,
        scenes: scenes.into(),
        last: None,
    };
    let labels = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut ex = Executor::new(&c.plan, &c.machine, gantry, camera, |_: &_| Ok(()))
        .observe(Labels(labels.clone()));
    let result = ex.run();
    let g = ex.gantry();
    let (log, left, ledger) = (g.log.clone(), g.script.len(), ex.ledger().clone());
    drop(ex);
    let seen = std::mem::take(&mut *labels.lock().unwrap());
    Run {
        result,
        log,
        left,
        ledger,
        labels: seen,
    }
}

/// What the executor made of each frame's buckets, frame by frame, with its verdict.
type Seen = Vec<(Vec<BucketVerdict>, Result<f64, String>)>;

struct Labels(std::sync::Arc<std::sync::Mutex<Seen>>);

impl Observer for Labels {
    fn detection(
        &mut self,
        _part: labrun::exec::Part,
        _capture: usize,
        _frame: &Mat,
        _d: Option<&labrun::vision::Detection>,
        verdict: Result<f64, &str>,
        labels: &[BucketVerdict],
        _t: f64,
    ) -> std::io::Result<()> {
        self.0
            .lock()
            .unwrap()
            .push((labels.to_vec(), verdict.map_err(str::to_owned)));
        Ok(())
    }
}

fn empty() -> Scene {
    Scene::clean(ROTOR_DEG, vec![None, None])
}

#[test]
fn a_run_sends_exactly_the_plans_lines_with_the_buckets_vision_found() {
    let r = run(full_script(), vec![empty()]);
    let report = r.result.unwrap();
    assert_eq!(r.left, 0, "lines the executor never sent");
    assert_eq!(report.captures, 2);
    // Each frame's buckets, as its annotation labels them: both of the rotor's, each once,
    // what the ledger expects there, and agreeing.
    assert_eq!(r.labels.len(), 2);
    for (labels, verdict) in &r.labels {
        assert!(verdict.is_ok(), "{verdict:?}");
        let mut buckets: Vec<usize> = labels.iter().map(|l| l.bucket).collect();
        buckets.sort();
        assert_eq!(buckets, [1, 2], "{labels:?}");
        let mut found: Vec<usize> = labels.iter().map(|l| l.found).collect();
        found.sort();
        assert_eq!(found, [0, 1], "{labels:?}");
        assert!(labels.iter().all(|l| l.agrees), "{labels:?}");
    }
    assert!(r.labels[0].0.iter().all(|l| l.expected.is_none()));
    assert_eq!(report.resends, 0);
    // The load and the unload went to the same bucket.
    let moves: Vec<&String> = r
        .log
        .iter()
        .filter(|l| xy(l).is_some() && l.contains('.'))
        .collect();
    assert_eq!(moves.len(), 2, "{moves:?}");
    assert_eq!(moves[0], moves[1]);
    // The angle vision measured, to 0.1°.
    let a = report.rotor_angles_deg[0];
    let d = (a - ROTOR_DEG).rem_euclid(180.0);
    assert!(d.min(180.0 - d) < 0.1, "{a}");
    let s = r.ledger.get("s").unwrap();
    assert_eq!(s.at, Where::Place(Place::Slot(slot_a1())));
    assert!(s.doubt.is_none());
}

fn slot_a1() -> labrun::plan::SlotRef {
    labrun::plan::SlotRef {
        rack: "rack".into(),
        row: 0,
        col: 0,
    }
}

#[test]
fn a_timeout_is_sent_again_once_and_the_run_goes_on() {
    let mut script = full_script();
    // The first move of the load times out once: the same line goes again.
    let i = HEADER.len() + HOME.len() + ATTACH.len() + DETECT.len() + 1;
    assert!(matches!(script[i].0, Expect::Line("G1 X30 Y30 F9000")));
    script[i].1 = Answer::Fail(ErrorKind::Timeout, "no answer");
    script.insert(i + 1, ok("G1 X30 Y30 F9000"));
    let r = run(script, vec![empty()]);
    assert_eq!(r.result.unwrap().resends, 1);
    assert_eq!(r.left, 0);
    assert_eq!(r.log[i], r.log[i + 1]);
}

#[test]
fn three_timeouts_stop_the_run_and_the_safe_stop_goes_out() {
    let mut script = full_script();
    let i = HEADER.len() + HOME.len() + ATTACH.len() + DETECT.len() + 1;
    script.truncate(i);
    for _ in 0..3 {
        script.push((
            Expect::Line("G1 X30 Y30 F9000"),
            Answer::Fail(ErrorKind::Timeout, "no answer"),
        ));
    }
    script.extend(["M42 P0 S0", "G1 Z160 F3000", "M400"].map(ok));
    let r = run(script, vec![empty()]);
    let e = r.result.unwrap_err();
    assert!(matches!(e, ExecError::Backend { step: 4, .. }), "{e}");
    assert_eq!(r.left, 0);
    // The tube never left its slot.
    assert_eq!(r.ledger.get("s").unwrap().at.to_string(), "rack.A1");
}

#[test]
fn an_error_reply_stops_the_run_with_the_tube_in_the_gripper() {
    let mut script = full_script();
    // The lift after the grip is refused.
    let i = HEADER.len() + HOME.len() + ATTACH.len() + DETECT.len() + 6;
    assert!(matches!(script[i].0, Expect::Line("G1 Z160 F3000")));
    script.truncate(i);
    script.push((
        Expect::Line("G1 Z160 F3000"),
        Answer::Fail(ErrorKind::Rejected, "Error: G1: insufficient axes homed"),
    ));
    script.extend(["M42 P0 S0", "G1 Z160 F3000", "M400"].map(ok));
    let r = run(script, vec![empty()]);
    let e = r.result.unwrap_err();
    match &e {
        ExecError::Backend { step, source, .. } => {
            assert_eq!(*step, 4);
            assert_eq!(source.kind, ErrorKind::Rejected);
        }
        other => panic!("{other}"),
    }
    assert_eq!(r.left, 0, "the safe stop was not sent");
    let s = r.ledger.get("s").unwrap();
    assert!(matches!(s.at, Where::Gripper { .. }), "{s:?}");
    assert!(s.doubt.is_some());
}

#[test]
fn a_lost_link_stops_at_once() {
    let mut script = full_script();
    script.truncate(HEADER.len() + 1);
    script.push((
        Expect::Line("G1 Z160 F3000"),
        Answer::Fail(ErrorKind::Disconnected, "the port went away"),
    ));
    // The safe stop tries its first line, which cannot go either, and gives up.
    script.push((
        Expect::Line("M42 P0 S0"),
        Answer::Fail(ErrorKind::Disconnected, "the port went away"),
    ));
    let r = run(script, vec![empty()]);
    assert!(r.result.is_err());
    assert_eq!(r.left, 0);
    assert_eq!(r.log.len(), HEADER.len() + 3);
}

#[test]
fn a_frame_that_disagrees_three_times_stops_before_any_pick() {
    let mut script: Vec<(Expect, Answer)> = Vec::new();
    script.extend(HEADER.map(ok));
    script.extend(HOME.map(ok));
    script.extend(ATTACH.map(ok));
    script.extend(DETECT.map(ok));
    // The second and third looks come from either side of the capture pose.
    script.extend(["G1 X158 Y105 F9000", "M400", "G4 P250"].map(ok));
    script.extend(["G1 X142 Y105 F9000", "M400", "G4 P250"].map(ok));
    script.extend(["M42 P0 S0", "G1 Z160 F3000", "M400"].map(ok));
    // A tube the ledger knows nothing about sits in a bucket, in each of the three looks,
    // each taken from where the camera went.
    let stray = |dx: f64| Scene {
        camera_offset_mm: [dx, 0.0],
        ..Scene::clean(ROTOR_DEG, vec![Some("red".into()), None])
    };
    let r = run(script, vec![stray(0.0), stray(8.0), stray(-8.0)]);
    let e = r.result.unwrap_err();
    // Each of the three frames is labelled with the bucket that should be empty and is not.
    assert_eq!(r.labels.len(), 3);
    for (labels, verdict) in &r.labels {
        assert!(verdict.is_err());
        assert_eq!(labels.len(), 2, "{labels:?}");
        let wrong: Vec<&BucketVerdict> = labels.iter().filter(|l| !l.agrees).collect();
        assert_eq!(wrong.len(), 1, "{labels:?}");
        assert_eq!(wrong[0].expected, None);
    }
    assert!(
        e.to_string()
            .contains("should be empty but shows a red tube"),
        "{e}"
    );
    assert_eq!(r.left, 0);
}
