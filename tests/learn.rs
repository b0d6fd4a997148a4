//! `labrun calibrate vision`: learning a bench's look from its own frames, on benches that
//! differ from their machine file as real ones do (a camera mounted off where the file says
//! and lower, a tinted light), and refusing frames and labels that cannot teach anything.
//!
//! Every bench here is rendered with a systematic error that the default preset does not
//! know of; each test checks first that the error matters (the uncalibrated preset gets the
//! held-out frames wrong), then that what was learned from a handful of other frames puts
//! it right.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use std::path::{Path, PathBuf};
use std::process::Command;

use labrun::machine::{builtin, load_machine, Machine, Preset};
use labrun::sim::render::{render, set_scene, Conditions, Scene, Truth};
use labrun::vision::detect::{Detector, LOW_CONFIDENCE};
use labrun::vision::learn::{learn_bench, write_bench, BucketRef, Label};
use labrun::vision::{Detection, VisionError, COLORS};
use opencv::core::{Mat, Size};
use opencv::imgproc;

fn benchtop() -> Machine {
    load_machine(builtin("benchtop").unwrap()).unwrap()
}

/// How a bench differs from its machine file.
#[derive(Clone, Copy)]
struct Bench {
    /// The camera's mounting error, mm, and how much lower its lens is than the file says.
    offset_mm: [f64; 2],
    lower_mm: f64,
    /// Per-channel (B, G, R) tint of its light.
    tint: [f64; 3],
}

/// A bench just as its machine file says.
const AS_FILED: Bench = Bench {
    offset_mm: [0.0, 0.0],
    lower_mm: 0.0,
    tint: [1.0; 3],
};

impl Bench {
    /// Frame `i` of this bench: the scene with the bench's errors, plus the gantry's own
    /// repeatability (±0.2 mm).
    fn dress(&self, mut s: Scene, i: usize) -> Scene {
        let j = (i as f64 * 0.7).sin() * 0.2;
        s.camera_offset_mm = [self.offset_mm[0] + j, self.offset_mm[1] - j];
        s.height_error_mm = -self.lower_mm;
        for (w, t) in s.white_balance.iter_mut().zip(self.tint) {
            *w *= t;
        }
        s
    }

    /// The teaching set: two frames of the empty rotor and four with every colour once,
    /// clean light, at six rotor angles; with the labels an operator would give, each
    /// bucket named by a pixel inside its hole.
    fn teaching(&self, m: &Machine) -> (Vec<(String, Mat)>, Vec<Label>, Vec<Truth>) {
        let (mut frames, mut labels, mut truths) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..6 {
            let tubes: Vec<Option<String>> = if i < 2 {
                vec![None, None]
            } else {
                (0..2)
                    .map(|k| Some(COLORS[(2 * (i - 2) + k) % COLORS.len()].to_owned()))
                    .collect()
            };
            let mut scene = Scene::clean(37.0 + 61.0 * i as f64, tubes.clone());
            scene.noise_seed = i as u64;
            let (img, truth) = render(m, &self.dress(scene, i)).unwrap();
            for (k, t) in tubes.iter().enumerate() {
                labels.push(Label {
                    frame: i,
                    bucket: Some(BucketRef::Pixel(truth.buckets[k].center_px)),
                    color: t
                        .as_deref()
                        .map(|c| *COLORS.iter().find(|n| **n == c).unwrap()),
                });
            }
            frames.push((format!("teach_{i}"), img));
            truths.push(truth);
        }
        (frames, labels, truths)
    }

    /// Held-out frames of this bench under the hard set's light, glare and noise.
    fn held_out(&self, m: &Machine, n: usize) -> Vec<(Mat, Truth)> {
        (0..n)
            .map(|i| {
                render(
                    m,
                    &self.dress(set_scene(m, 900, i, Conditions::Hard), i + 10),
                )
                .unwrap()
            })
            .collect()
    }
}

/// Right as `labrun eval` counts a scene: every bucket found within 8 px with its
/// occupancy and colour (here also: at a confidence to act on).
fn right(d: &Detection, t: &Truth) -> bool {
    d.buckets.len() == t.buckets.len()
        && t.buckets.iter().all(|tb| {
            d.buckets.iter().any(|b| {
                let off =
                    (b.center_px[0] - tb.center_px[0]).hypot(b.center_px[1] - tb.center_px[1]);
                off <= 8.0 && b.occupied == tb.occupied && (!tb.occupied || b.color == tb.color)
            })
        })
}

/// Scenes right, and buckets wrong at a confidence to act on.
fn score(m: &Machine, frames: &[(Mat, Truth)]) -> (usize, usize) {
    let d = Detector::new(m, Preset::Default);
    let (mut ok, mut confidently_wrong) = (0, 0);
    for (img, t) in frames {
        let got = d.detect(img, "held-out").unwrap();
        ok += right(&got, t) as usize;
        for b in &got.buckets {
            let near = t.buckets.iter().any(|tb| {
                let off =
                    (b.center_px[0] - tb.center_px[0]).hypot(b.center_px[1] - tb.center_px[1]);
                off <= 8.0 && b.occupied == tb.occupied && (!tb.occupied || b.color == tb.color)
            });
            confidently_wrong += (!near && b.confidence >= LOW_CONFIDENCE) as usize;
        }
    }
    (ok, confidently_wrong)
}

/// Learns `bench` from its teaching set and returns the machine file as written, loaded.
fn learned(m: &Machine, bench: &Bench) -> (Machine, labrun::vision::learn::BenchFit, Vec<Truth>) {
    let (frames, labels, truths) = bench.teaching(m);
    let fit =
        learn_bench(m, &frames, &labels).unwrap_or_else(|e| panic!("{:?}", miette::Report::new(e)));
    let text = write_bench(builtin("benchtop").unwrap(), &fit.look).unwrap();
    (load_machine(&text).unwrap(), fit, truths)
}

#[test]
fn a_camera_mounted_off_and_low_is_learned_and_the_bench_is_then_read_right() {
    let m = benchtop();
    // 7.6 mm off (43 px): beyond the 15 % of the bucket circle the preset searches around
    // where the file puts the rotor. 12 mm low: holes 5 % larger.
    let bench = Bench {
        offset_mm: [6.5, -4.0],
        lower_mm: 12.0,
        tint: [1.0; 3],
    };
    let (mc, fit, truths) = learned(&m, &bench);
    assert!(fit.rejected.is_empty(), "{:?}", fit.rejected);
    assert_eq!(fit.used.len(), 6);
    let axis = truths.iter().fold([0.0, 0.0], |a, t| {
        [
            a[0] + t.rotor_center_px[0] / 6.0,
            a[1] + t.rotor_center_px[1] / 6.0,
        ]
    });
    let look = mc.vision.bench.as_ref().unwrap();
    let err = (look.rotor_center_px[0] - axis[0]).hypot(look.rotor_center_px[1] - axis[1]);
    // The gantry's ±0.2 mm between frames is ±1.1 px; the median of six comes within 1.
    assert!(
        err < 1.0,
        "rotor axis {:?} against the frames' mean {axis:?}",
        look.rotor_center_px
    );
    let want_r = truths[0].buckets[0].radius_px;
    assert!(
        (look.hole_radius_px - want_r).abs() < 0.4,
        "hole radius {} against {want_r}",
        look.hole_radius_px
    );
    assert!((want_r / (m.centrifuge.hole_radius * 1420.0 / 250.0) - 1.0).abs() > 0.04);

    let held = bench.held_out(&m, 24);
    let (before, _) = score(&m, &held);
    let (after, wrong) = score(&mc, &held);
    assert!(
        before <= 12,
        "the error should matter: {before}/24 right before calibration"
    );
    assert!(after >= 23, "{after}/24 right after calibration");
    assert_eq!(wrong, 0, "confidently wrong buckets after calibration");
}

#[test]
fn caps_under_a_cool_light_are_named_as_taught() {
    let m = benchtop();
    // A cool white LED: clear caps look blue, pink looks purple to the built-in hues.
    let bench = Bench {
        offset_mm: [0.0, 0.0],
        lower_mm: 0.0,
        tint: [1.2, 1.0, 0.82],
    };
    let (mc, fit, _) = learned(&m, &bench);
    let look = mc.vision.bench.as_ref().unwrap();
    assert_eq!(
        look.colors.len(),
        COLORS.len(),
        "every colour was taught: {:?}",
        look.colors
    );
    let clear = look.colors["clear"];
    assert!(clear.chroma > 30.0, "a clear cap is tinted: {clear:?}");
    assert_eq!(fit.used.len(), 6);

    let held = bench.held_out(&m, 40);
    let (before, _) = score(&m, &held);
    let (after, wrong) = score(&mc, &held);
    assert!(
        before <= 34,
        "the tint should matter: {before}/40 right before calibration"
    );
    assert!(after >= 38, "{after}/40 right after calibration");
    assert_eq!(wrong, 0, "confidently wrong buckets after calibration");
}

#[test]
fn frames_that_cannot_teach_are_set_aside_with_their_reason() {
    let m = benchtop();
    let bench = AS_FILED;
    let (mut frames, labels, _) = bench.teaching(&m);
    // Blurred: the camera out of focus.
    let mut blurred = Mat::default();
    imgproc::gaussian_blur(
        &frames[2].1,
        &mut blurred,
        Size::new(0, 0),
        6.0,
        6.0,
        opencv::core::BORDER_DEFAULT,
    )
    .unwrap();
    frames.push(("blurred".into(), blurred));
    // The rotor not in view: the camera 60 mm off the capture pose.
    let mut away = Scene::clean(10.0, vec![None, None]);
    away.camera_offset_mm = [60.0, 0.0];
    frames.push(("away".into(), render(&m, &away).unwrap().0));
    let fit = learn_bench(&m, &frames, &labels).unwrap();
    let why = |name: &str| {
        fit.rejected
            .iter()
            .find(|(f, _)| f == name)
            .map(|(_, w)| w.clone())
            .unwrap_or_else(|| panic!("{name} was used: {:?}", fit.used))
    };
    assert!(why("blurred").starts_with("blurred"), "{}", why("blurred"));
    assert!(why("away").contains("not in view"), "{}", why("away"));
    assert_eq!(fit.used.len(), 6, "the good frames still teach");

    // Only frames that teach nothing: an error that names each.
    let bad = vec![frames[6].clone(), frames[7].clone()];
    match learn_bench(&m, &bad, &[]) {
        Err(e @ VisionError::Learn { .. }) => {
            let text = format!("{e}");
            assert!(
                text.contains("blurred: ") && text.contains("away: "),
                "{text}"
            );
        }
        other => panic!("expected labrun::vision::learn, got {other:?}"),
    }
}

#[test]
fn labels_that_contradict_each_other_or_their_frame_are_refused() {
    let m = benchtop();
    let bench = AS_FILED;
    let (frames, labels, truths) = bench.teaching(&m);
    let refused = |labels: &[Label]| match learn_bench(&m, &frames, labels) {
        Err(VisionError::Labels { why }) => why,
        other => panic!("expected labrun::vision::labels, got {other:?}"),
    };
    let on = |frame: usize, k: usize, color: Option<&'static str>| Label {
        frame,
        bucket: Some(BucketRef::Pixel(truths[frame].buckets[k].center_px)),
        color,
    };
    // One bucket, two colours.
    let mut two = labels.clone();
    two.push(on(2, 0, Some("blue")));
    let why = refused(&two);
    assert!(why.contains("labelled both"), "{why}");
    // A bucket the rotor does not have.
    let mut third = labels.clone();
    third.push(Label {
        frame: 0,
        bucket: Some(BucketRef::Number(3)),
        color: None,
    });
    assert!(refused(&third).contains("bucket 3 does not exist"));
    // A pixel on no hole.
    let mut nowhere = labels.clone();
    nowhere.push(Label {
        frame: 0,
        bucket: Some(BucketRef::Pixel([640.0, 360.0])),
        color: None,
    });
    assert!(refused(&nowhere).contains("no bucket hole at (640, 360)"));
    // Two names for one cap colour: the teaching set's red cap taught `orange` (and the
    // orange cap not taught), and a red cap in one more frame taught `red`.
    let (f, k) = (2..6)
        .flat_map(|f| (0..2).map(move |k| (f, k)))
        .find(|&(f, k)| truths[f].buckets[k].color.as_deref() == Some("red"))
        .unwrap();
    let mut alike: Vec<Label> = labels
        .iter()
        .filter(|l| l.color != Some("orange") && l.color != Some("red"))
        .cloned()
        .collect();
    alike.push(on(f, k, Some("orange")));
    let mut more = frames.clone();
    let (img, t) = render(&m, &Scene::clean(200.0, vec![Some("red".into()), None])).unwrap();
    more.push(("another_red".into(), img));
    alike.push(Label {
        frame: more.len() - 1,
        bucket: Some(BucketRef::Pixel(t.buckets[0].center_px)),
        color: Some("red"),
    });
    match learn_bench(&m, &more, &alike) {
        Err(VisionError::Labels { why }) => assert!(why.contains("look alike"), "{why}"),
        other => panic!("expected labrun::vision::labels, got {other:?}"),
    }
    // One colour taught on caps that disagree: `green` on the green cap and on a blue one.
    let (fb, kb) = (2..6)
        .flat_map(|f| (0..2).map(move |k| (f, k)))
        .find(|&(f, k)| truths[f].buckets[k].color.as_deref() == Some("blue"))
        .unwrap();
    let mut mixed: Vec<Label> = labels
        .iter()
        .filter(|l| l.color != Some("blue"))
        .cloned()
        .collect();
    mixed.push(on(fb, kb, Some("green")));
    let why = refused(&mixed);
    assert!(why.contains("taught `green` disagree"), "{why}");
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("learn-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_cli_writes_what_it_learned_into_the_machine_file_and_detect_uses_it() {
    let m = benchtop();
    let bench = Bench {
        offset_mm: [6.5, -4.0],
        lower_mm: 12.0,
        tint: [1.2, 1.0, 0.82],
    };
    let dir = scratch("cli");
    let (frames, _, truths) = bench.teaching(&m);
    let mut args: Vec<String> = vec!["calibrate".into(), "vision".into()];
    for (i, ((name, img), t)) in frames.iter().zip(&truths).enumerate() {
        let path = dir.join(format!("{name}.png"));
        opencv::imgcodecs::imwrite(path.to_str().unwrap(), img, &opencv::core::Vector::new())
            .unwrap();
        if i < 2 {
            args.push("--empty".into());
            args.push(path.display().to_string());
            continue;
        }
        for b in &t.buckets {
            args.push("--teach".into());
            args.push(format!(
                "{}={}:{:.0},{:.0}",
                b.color.as_deref().unwrap(),
                path.display(),
                b.center_px[0],
                b.center_px[1]
            ));
        }
    }
    let machine = dir.join("bench.yaml");
    std::fs::write(&machine, builtin("benchtop").unwrap()).unwrap();
    args.push("--machine".into());
    args.push(machine.display().to_string());
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .args(&args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("learned from 6 of 6 frames"), "{err}");
    let text = std::fs::read_to_string(&machine).unwrap();
    let before = builtin("benchtop").unwrap();
    // Every line of the file as it was is still there, in order: only `vision.bench` is new.
    let mut rest = text.lines();
    for line in before.lines() {
        assert!(rest.any(|l| l == line), "lost {line:?}:\n{text}");
    }
    assert!(text.contains("\n  bench:"), "{text}");

    // `detect` reads a held-out frame of this bench with what was learned.
    let (img, truth) = &bench.held_out(&m, 3)[2];
    let frame = dir.join("held.png");
    opencv::imgcodecs::imwrite(frame.to_str().unwrap(), img, &opencv::core::Vector::new()).unwrap();
    let detect = |machine: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
            .args(["detect", "--json", "--machine", machine])
            .arg(&frame)
            .output()
            .unwrap();
        assert!(out.status.success());
        serde_json::from_slice::<Detection>(&out.stdout).unwrap()
    };
    assert!(right(&detect(machine.to_str().unwrap()), truth));
    assert!(!right(&detect("benchtop"), truth));

    // Learning again replaces the section rather than adding a second.
    let again = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let twice = std::fs::read_to_string(&machine).unwrap();
    assert_eq!(
        twice, text,
        "the same frames teach the same, written in the same place"
    );
}

#[test]
fn bad_teach_arguments_are_usage_errors() {
    for bad in [
        "blue",
        "blue=frame.png",
        "magenta=frame.png:1",
        "blue=frame.png:x",
        "blue=frame.png:1,nan",
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
            .args([
                "calibrate",
                "vision",
                "--teach",
                bad,
                "--machine",
                "benchtop",
                "-o",
                "/dev/null",
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--teach takes COLOUR=FRAME:BUCKET"));
    }
}
