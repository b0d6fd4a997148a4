//! The rotor's fiducial (`centrifuge.fiducial`): both renderers draw it, vision reads which
//! bucket is bucket 1 from it, `check` then accepts tubes that look alike, and such a
//! protocol runs on the simulated bench.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::Path;

use common::{labrun_in, root};
use labrun::machine::{builtin, load_machine, Machine};
use labrun::sim::render::{self, Conditions};
use labrun::vision::detect::{Detector, LOW_CONFIDENCE};
use labrun::vision::eval::FrameTruth;
use labrun::vision::Detection;
use rand::rngs::StdRng;
use rand::SeedableRng;

/// A light sticker on bucket 1's arm, inside the bucket circle, for either rotor.
const MARK: &str = "  fiducial: {radius: 22, angle_deg: 0, size: 2.5, look: light}\n";
const MARK_SIX: &str = "  fiducial: {radius: 30, angle_deg: 0, size: 2.5, look: light}\n";
const DARK: &str = "  fiducial: {radius: 22, angle_deg: 90, size: 2.5, look: dark}\n";

/// The machine's YAML with the mark added after its `keep_out_radius` line.
fn marked_text(text: &str, mark: &str) -> String {
    let at = text
        .find("  keep_out_radius:")
        .expect("a keep_out_radius line");
    let end = at + text[at..].find('\n').unwrap() + 1;
    format!("{}{mark}{}", &text[..end], &text[end..])
}

fn benchtop_marked() -> String {
    marked_text(builtin("benchtop").unwrap(), MARK)
}

fn six_marked() -> String {
    let text = std::fs::read_to_string(root().join("examples/machines/six_bucket.yaml")).unwrap();
    marked_text(&text, MARK_SIX)
}

/// How often vision read the mark right, wrong and not at all on frames whose buckets it
/// located confidently (each within 8 px of a bucket of the truth); a frame whose buckets
/// it could not place says nothing of the mark.
#[derive(Debug, Default)]
struct Reads {
    right: usize,
    wrong: usize,
    unsure: usize,
}

fn tally(r: &mut Reads, det: &Detection, truth: &FrameTruth) {
    let near = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) <= 8.0;
    let placed = det.buckets.len() == truth.buckets.len()
        && det.buckets.iter().all(|b| {
            b.confidence >= LOW_CONFIDENCE
                && truth.buckets.iter().any(|t| near(b.center_px, t.center_px))
        });
    if !placed {
        return;
    }
    match det.fiducial {
        Some(s) if s >= LOW_CONFIDENCE => {
            let in_order = det
                .buckets
                .iter()
                .zip(&truth.buckets)
                .all(|(b, t)| near(b.center_px, t.center_px));
            if in_order {
                r.right += 1;
            } else {
                r.wrong += 1;
            }
        }
        _ => r.unsure += 1,
    }
}

/// Hard frames of both families, every tube red: only the mark can tell the buckets apart.
fn read_frames(m: &Machine, seed: u64, n: usize) -> [Reads; 2] {
    let d = Detector::new(m, labrun::machine::Preset::Default);
    let mut rng = StdRng::seed_from_u64(seed);
    let buckets = m.centrifuge.buckets as usize;
    let mut out = [Reads::default(), Reads::default()];
    for i in 0..n {
        let rotor_deg = rand::Rng::gen_range(&mut rng, 0.0..360.0);
        let tubes: Vec<Option<String>> = (0..buckets)
            .map(|k| ((i + k) % 3 != 0).then(|| "red".to_owned()))
            .collect();
        let scene =
            render::random_conditions(m, &mut rng, Conditions::Hard, rotor_deg, tubes.clone());
        let (img, truth) = render::render(m, &scene).unwrap();
        let det = d.detect(&img, "labrun").unwrap();
        tally(&mut out[0], &det, &FrameTruth::from(&truth));
        let scene = labrun::sim::varied::random_scene(m, &mut rng, true, rotor_deg, tubes);
        let (img, truth) = labrun::sim::varied::render(m, &scene).unwrap();
        let det = d.detect(&img, "varied").unwrap();
        tally(&mut out[1], &det, &FrameTruth::from(&truth));
    }
    out
}

#[test]
fn vision_tells_bucket_1_by_the_rotors_mark_on_both_rotors_and_both_families() {
    // (machine, seed, frames, share of the placed frames the mark must be read on). A dark
    // mark between the buckets is not always on anything: the varied family's bar and
    // spoked rotors have no face there, and a dark mark over the dark well cannot be seen.
    // Vision must then say it is unsure, never guess. Glare whitens a red cap towards pink,
    // and then its colour is unsure and its frame is not placed: the dark mark's case, read
    // on fewer frames, gets more of them.
    let cases = [
        ("benchtop", benchtop_marked(), 5, 32, 0.9),
        ("six_bucket", six_marked(), 6, 32, 0.9),
        (
            "benchtop, a dark mark between the buckets",
            marked_text(builtin("benchtop").unwrap(), DARK),
            7,
            40,
            0.6,
        ),
    ];
    // The machines' frames are drawn and read at once, a thread each: each has its own
    // seed, so the reads are the same as one after another.
    let reads: Vec<[Reads; 2]> = std::thread::scope(|s| {
        let runs: Vec<_> = cases
            .iter()
            .map(|(_, text, seed, frames, _)| {
                s.spawn(move || read_frames(&load_machine(text).unwrap(), *seed, *frames))
            })
            .collect();
        runs.into_iter()
            .map(|r| r.join().expect("frames read"))
            .collect()
    });
    for ((name, _, _, _, needed), reads) in cases.iter().zip(&reads) {
        for (family, r) in ["labrun", "varied"].iter().zip(reads) {
            let placed = r.right + r.wrong + r.unsure;
            eprintln!("{name}, {family}: {r:?}");
            assert!(
                placed >= 12,
                "{name}, {family}: too few frames placed to judge: {r:?}"
            );
            assert_eq!(r.wrong, 0, "{name}, {family}: the mark misread: {r:?}");
            assert!(
                r.right as f64 >= needed * placed as f64,
                "{name}, {family}: the mark read on too few frames: {r:?}"
            );
        }
    }
}

#[test]
fn without_a_mark_the_detection_says_nothing_of_one() {
    let m = load_machine(builtin("benchtop").unwrap()).unwrap();
    let scene = render::Scene::clean(40.0, vec![Some("red".into()), Some("red".into())]);
    let (img, _) = render::render(&m, &scene).unwrap();
    let det = Detector::new(&m, labrun::machine::Preset::Default)
        .detect(&img, "unmarked")
        .unwrap();
    assert_eq!(det.fiducial, None);
}

/// Writes the machine text to a scratch file and returns its path.
fn machine_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fiducial");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.yaml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn tubes_that_look_alike_check_and_run_on_a_marked_rotor() {
    for (name, text, protocol) in [
        (
            "benchtop_marked",
            benchtop_marked(),
            "protocols/invalid/look_alike.proto",
        ),
        (
            "six_marked",
            six_marked(),
            "protocols/invalid/look_alike_six_fold.proto",
        ),
    ] {
        let machine = machine_file(name, &text);
        let (code, _, err) = labrun_in(&[
            "check".as_ref(),
            protocol.as_ref(),
            "--machine".as_ref(),
            machine.as_os_str(),
        ]);
        assert_eq!(code, 0, "{protocol} on {name}: {err}");
        let runs = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fiducial-runs-{name}"));
        let _ = std::fs::remove_dir_all(&runs);
        let (code, out, err) = labrun_in(&[
            protocol.as_ref(),
            "--machine".as_ref(),
            machine.as_os_str(),
            "--runs".as_ref(),
            runs.as_os_str(),
        ]);
        assert_eq!(code, 0, "{protocol} on {name}:\n{out}\n{err}");
    }
}

/// Hard frames of one bench (the first renderer's look) drawn with the mark of `m`, its
/// buckets holding red tubes or none. One bench: the camera stands where the gantry puts it
/// every time, so the pose error is the same in every frame.
fn bench_frames(m: &Machine, seed: u64, n: usize) -> Vec<(opencv::core::Mat, FrameTruth)> {
    let mut rng = StdRng::seed_from_u64(seed);
    let buckets = m.centrifuge.buckets as usize;
    (0..n)
        .map(|i| {
            let rotor_deg = rand::Rng::gen_range(&mut rng, 0.0..360.0);
            let tubes: Vec<Option<String>> = (0..buckets)
                .map(|k| ((i + k) % 3 != 0).then(|| "red".to_owned()))
                .collect();
            let mut scene =
                render::random_conditions(m, &mut rng, Conditions::Hard, rotor_deg, tubes);
            scene.camera_offset_mm = [0.8, -0.5];
            scene.height_error_mm = 1.0;
            let (img, truth) = render::render(m, &scene).unwrap();
            (img, FrameTruth::from(&truth))
        })
        .collect()
}

/// How the mark is read on `frames` by the default preset with machine `m`.
fn reads_on(m: &Machine, frames: &[(opencv::core::Mat, FrameTruth)]) -> Reads {
    let d = Detector::new(m, labrun::machine::Preset::Default);
    let mut r = Reads::default();
    for (img, truth) in frames {
        tally(&mut r, &d.detect(img, "bench").unwrap(), truth);
    }
    r
}

/// `calibrate vision` learns the mark: on each rotor the machine file puts it a few mm and
/// degrees from where it is, and on one calls a light sticker dark. Read with the file as
/// written the mark is missed on some frames; learned from sixteen frames, and written back, it is read on
/// held-out frames as well as with the truth. The learned place is where this camera's
/// model sees the mark, which the lens's distortion and the pose error move a little from
/// where it is drawn.
#[test]
fn calibrate_vision_learns_where_the_mark_stands_and_how_it_looks() {
    use labrun::vision::{calibrate::write_fiducial, learn::learn_bench};
    let six = std::fs::read_to_string(root().join("examples/machines/six_bucket.yaml")).unwrap();
    for (name, plain, mark, said_mark, seed) in [
        (
            "benchtop",
            builtin("benchtop").unwrap(),
            MARK,
            "  fiducial: {radius: 19, angle_deg: 12, size: 2.5, look: light}\n",
            31,
        ),
        (
            "six_bucket",
            six.as_str(),
            MARK_SIX,
            "  fiducial:\n    radius: 27.5\n    angle_deg: -9\n    size: 2.5\n    look: dark\n",
            32,
        ),
    ] {
        let truth_m = load_machine(&marked_text(plain, mark)).unwrap();
        let said_text = marked_text(plain, said_mark);
        let said = load_machine(&said_text).unwrap();
        let teach: Vec<(String, opencv::core::Mat)> = bench_frames(&truth_m, seed, 16)
            .into_iter()
            .enumerate()
            .map(|(i, (img, _))| (format!("frame{i}"), img))
            .collect();
        let held = bench_frames(&truth_m, seed + 100, 24);
        let before = reads_on(&said, &held);
        let fit = learn_bench(&said, &teach, &[]).unwrap();
        let mark = fit.mark.clone().expect("a declared mark is learned");
        let want = truth_m.centrifuge.fiducial.unwrap();
        eprintln!(
            "{name}: learned {mark:?}; read before: {before:?}; set aside: {:?}",
            fit.rejected
        );
        assert_eq!(mark.fiducial.look, want.look, "{name}");
        // Within half the mark's radius of where it is drawn (vision's disc is 0.6 of it).
        let at = |f: &labrun::machine::Fiducial| {
            let a = f.angle_deg.to_radians();
            nalgebra::Vector2::new(a.cos(), a.sin()) * f.radius
        };
        let off = (at(&mark.fiducial) - at(&want)).norm();
        assert!(off <= 0.5 * want.size, "{name}: learned {off:.2} mm off");
        let learned = load_machine(&write_fiducial(&said_text, &mark.fiducial).unwrap()).unwrap();
        assert_eq!(learned.centrifuge.fiducial, Some(mark.fiducial), "{name}");
        let after = reads_on(&learned, &held);
        let with_truth = reads_on(&truth_m, &held);
        eprintln!("{name}: read after: {after:?}, with the truth: {with_truth:?}");
        assert!(
            before.wrong > 0 || before.right < with_truth.right,
            "{name}: the file's error did not matter: {before:?}, {with_truth:?}"
        );
        assert_eq!(after.wrong, 0, "{name}: {after:?}");
        assert!(
            after.right >= with_truth.right.saturating_sub(1),
            "{name}: {after:?}, {with_truth:?}"
        );
    }
}

/// A mark the machine file declares and the frames do not show is refused, with the
/// reason.
#[test]
fn calibrate_vision_refuses_a_mark_the_frames_do_not_show() {
    use labrun::vision::learn::learn_bench;
    let plain = load_machine(builtin("benchtop").unwrap()).unwrap();
    let said = load_machine(&benchtop_marked()).unwrap();
    let teach: Vec<(String, opencv::core::Mat)> = bench_frames(&plain, 33, 8)
        .into_iter()
        .enumerate()
        .map(|(i, (img, _))| (format!("frame{i}"), img))
        .collect();
    let err = learn_bench(&said, &teach, &[]).unwrap_err().to_string();
    assert!(err.contains("no mark of 2.5 mm stands out"), "{err}");
}

/// Through the binary: `labrun calibrate vision` says what it learned of the mark and writes
/// it into the machine file, whose every other line stays as it was.
#[test]
fn the_cli_writes_the_learned_mark_into_the_machine_file() {
    let plain = builtin("benchtop").unwrap();
    let truth_m = load_machine(&marked_text(plain, MARK)).unwrap();
    let said = marked_text(
        plain,
        "  fiducial: {radius: 19, angle_deg: 12, size: 2.5, look: light}\n",
    );
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fiducial-cli");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let machine = dir.join("bench.yaml");
    std::fs::write(&machine, &said).unwrap();
    let mut args: Vec<std::ffi::OsString> = vec!["calibrate".into(), "vision".into()];
    for (i, (img, _)) in bench_frames(&truth_m, 34, 12).iter().enumerate() {
        let path = dir.join(format!("frame{i}.png"));
        opencv::imgcodecs::imwrite(path.to_str().unwrap(), img, &opencv::core::Vector::new())
            .unwrap();
        args.push(path.into());
    }
    args.push("--machine".into());
    args.push(machine.clone().into());
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let (code, _, err) = labrun_in(&refs);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("the rotor's mark:"), "{err}");
    let text = std::fs::read_to_string(&machine).unwrap();
    let m = load_machine(&text).unwrap();
    let f = m.centrifuge.fiducial.unwrap();
    assert!(
        (f.radius - 19.0).abs() > 1.0 || (f.angle_deg - 12.0).abs() > 5.0,
        "{f:?}"
    );
    for line in said.lines().filter(|l| !l.starts_with("  fiducial:")) {
        assert!(text.lines().any(|l| l == line), "lost {line:?}:\n{text}");
    }
}
