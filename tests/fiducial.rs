//! The rotor's fiducial (`centrifuge.fiducial`): both renderers draw it, vision reads which
//! bucket is bucket 1 from it, `check` then accepts tubes that look alike, and such a
//! protocol runs on the simulated bench.

mod common;

use std::path::Path;

use common::{labrun_in, root};
use labrun::machine::{builtin, load_machine, Machine};
use labrun::vision::detect::{Detector, LOW_CONFIDENCE};
use labrun::vision::eval::FrameTruth;
use labrun::vision::render::{self, Conditions};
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
    // (machine, seed, share of the placed frames the mark must be read on). A dark mark
    // between the buckets is not always on anything: the varied family's bar and spoked
    // rotors have no face there, and a dark mark over the dark well cannot be seen. Vision
    // must then say it is unsure, never guess.
    for (name, text, seed, needed) in [
        ("benchtop", benchtop_marked(), 5, 0.9),
        ("six_bucket", six_marked(), 6, 0.9),
        (
            "benchtop, a dark mark between the buckets",
            marked_text(builtin("benchtop").unwrap(), DARK),
            7,
            0.6,
        ),
    ] {
        let m = load_machine(&text).unwrap();
        let reads = read_frames(&m, seed, 32);
        for (family, r) in ["labrun", "varied"].iter().zip(&reads) {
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
