//! Camera calibration against OpenCV's own sample set (`tests/data/opencv-chessboard/`, see
//! its README.md for origin and licence), and the calibration's behaviour on bad input.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use std::path::{Path, PathBuf};
use std::time::Instant;

use labrun::machine::{builtin, load_machine};
use labrun::vision::calibrate::{calibrate_chessboard, write_intrinsics, Calibration};
use labrun::vision::VisionError;
use opencv::core::{Mat, Scalar, Size, Vector, CV_8UC1};
use opencv::{imgcodecs, imgproc};

/// OpenCV's reference result for the 13 views (`left_intrinsics.yml`).
const REF_FX: f64 = 535.916;
const REF_CX: f64 = 342.283;
const REF_CY: f64 = 235.571;
const REF_RMS: f64 = 0.392_591; // avg_reprojection_error 3.9259098975581364e-01

const PATTERN: (i32, i32) = (9, 6);
const SQUARE_MM: f64 = 25.0;

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opencv-chessboard")
}

/// The 13 views, in the order of `calibration.yml`.
fn views() -> Vec<PathBuf> {
    let list = std::fs::read_to_string(data().join("calibration.yml")).unwrap();
    let v: Vec<PathBuf> = list
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- "))
        .map(|name| data().join(name))
        .collect();
    assert_eq!(v.len(), 13, "calibration.yml lists the 13 views");
    v
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("calibrate-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn within(got: f64, want: f64, rel: f64) -> bool {
    ((got - want) / want).abs() <= rel
}

#[test]
fn matches_opencvs_reference_calibration() {
    let t = Instant::now();
    let cal = calibrate_chessboard(&views(), PATTERN, SQUARE_MM).unwrap();
    let took = t.elapsed();
    eprintln!(
        "calibration of {} views in {:.2} s: fx {:.3} fy {:.3} cx {:.3} cy {:.3} \
         distortion [k1 {:.5}, k2 {:.5}, p1 {:.5}, p2 {:.5}, k3 {:.5}] rms {:.4} px \
         (reference fx = fy {REF_FX}, cx {REF_CX}, cy {REF_CY}, rms {REF_RMS})",
        cal.used.len(),
        took.as_secs_f64(),
        cal.fx,
        cal.fy,
        cal.cx,
        cal.cy,
        cal.distortion[0],
        cal.distortion[1],
        cal.distortion[2],
        cal.distortion[3],
        cal.distortion[4],
        cal.rms,
    );
    assert_eq!(
        cal.used.len(),
        13,
        "every view is usable: {:?}",
        cal.rejected
    );
    assert!(cal.rejected.is_empty());
    assert_eq!(cal.image_size, [640, 480]);
    assert!(within(cal.fx, REF_FX, 0.005), "fx {}", cal.fx);
    assert!(within(cal.fy, REF_FX, 0.005), "fy {}", cal.fy);
    assert!(
        (cal.fx - cal.fy).abs() < 1e-9,
        "FIX_ASPECT_RATIO keeps fx = fy"
    );
    assert!(within(cal.cx, REF_CX, 0.005), "cx {}", cal.cx);
    assert!(within(cal.cy, REF_CY, 0.005), "cy {}", cal.cy);
    assert!((cal.rms - REF_RMS).abs() <= 0.05, "rms {}", cal.rms);
    // The radial terms have the reference's signs (a barrel-distorted lens).
    assert!(
        cal.distortion[0] < -0.2 && cal.distortion[4] > 0.0,
        "{:?}",
        cal.distortion
    );

    let json = serde_json::to_value(&cal).unwrap();
    assert_eq!(json["image_size"], serde_json::json!([640, 480]));

    // Into a machine file: a 640x480 camera's file.
    let yaml = builtin("benchtop").unwrap();
    let out = write_intrinsics(yaml, &cal).unwrap();
    let m = load_machine(&out).unwrap();
    assert_eq!(m.camera.resolution, [640, 480]);
    assert!((m.camera.fx - cal.fx).abs() < 0.001);
    assert!((m.camera.cx - cal.cx).abs() < 0.001);
    assert!((m.camera.cy - cal.cy).abs() < 0.001);
    for (got, want) in m.camera.distortion.iter().zip(cal.distortion) {
        assert!((got - want).abs() < 1e-8);
    }
    assert_eq!(
        yaml.lines().filter(|l| l.contains('#')).collect::<Vec<_>>(),
        out.lines().filter(|l| l.contains('#')).collect::<Vec<_>>(),
        "every comment is kept"
    );
}

#[test]
fn unreadable_files_are_rejected_with_the_reason() {
    let dir = scratch("unreadable");
    let junk = dir.join("junk.jpg");
    std::fs::write(&junk, b"this is not a JPEG").unwrap();
    let missing = dir.join("missing.png");
    let mut images = vec![junk.clone(), missing.clone(), dir.clone()];
    images.extend(views().into_iter().take(4));

    let cal = calibrate_chessboard(&images, PATTERN, SQUARE_MM).unwrap();
    assert_eq!(cal.used.len(), 4);
    let why = |p: &Path| {
        cal.rejected
            .iter()
            .find(|(path, _)| path == &p.display().to_string())
            .map(|(_, why)| why.clone())
            .unwrap_or_else(|| panic!("{} is rejected", p.display()))
    };
    assert!(why(&junk).contains("decode"), "{}", why(&junk));
    assert!(why(&missing).contains("No such file"), "{}", why(&missing));
    assert!(why(&dir).contains("not a file"), "{}", why(&dir));

    // Nothing readable at all: an error that lists every reason.
    let e = calibrate_chessboard(&[junk, missing], PATTERN, SQUARE_MM).unwrap_err();
    assert!(
        matches!(e, VisionError::TooFewViews { usable: 0, .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("junk.jpg") && msg.contains("missing.png"),
        "{msg}"
    );
    assert!(calibrate_chessboard(&[], PATTERN, SQUARE_MM).is_err());
}

#[test]
fn a_view_without_a_board_is_rejected() {
    let dir = scratch("grey");
    let grey = dir.join("grey.png");
    let flat = Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(128.0)).unwrap();
    assert!(imgcodecs::imwrite(grey.to_str().unwrap(), &flat, &Vector::new()).unwrap());

    let mut images = vec![grey.clone()];
    images.extend(views().into_iter().take(3));
    let cal = calibrate_chessboard(&images, PATTERN, SQUARE_MM).unwrap();
    assert_eq!(cal.used.len(), 3);
    assert_eq!(cal.rejected.len(), 1);
    assert!(
        cal.rejected[0].1.contains("no chessboard"),
        "{:?}",
        cal.rejected
    );

    // Only grey views: no calibration.
    let e = calibrate_chessboard(&[grey.clone(), grey], PATTERN, SQUARE_MM).unwrap_err();
    assert!(
        matches!(e, VisionError::TooFewViews { usable: 0, .. }),
        "{e}"
    );

    // The wrong pattern finds no board either.
    let e = calibrate_chessboard(&views()[..3], (7, 7), SQUARE_MM).unwrap_err();
    assert!(matches!(e, VisionError::TooFewViews { .. }), "{e}");
}

#[test]
fn views_of_another_size_are_rejected() {
    let dir = scratch("sizes");
    let full =
        imgcodecs::imread(views()[0].to_str().unwrap(), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    let mut half = Mat::default();
    imgproc::resize(
        &full,
        &mut half,
        Size::new(320, 240),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )
    .unwrap();
    let small = dir.join("left01-320x240.png");
    assert!(imgcodecs::imwrite(small.to_str().unwrap(), &half, &Vector::new()).unwrap());

    let mut images: Vec<PathBuf> = views().into_iter().take(4).collect();
    images.insert(2, small.clone());
    let cal: Calibration = calibrate_chessboard(&images, PATTERN, SQUARE_MM).unwrap();
    assert_eq!(cal.used.len(), 4);
    assert_eq!(cal.image_size, [640, 480]);
    assert_eq!(cal.rejected.len(), 1);
    assert_eq!(cal.rejected[0].0, small.display().to_string());
    assert!(cal.rejected[0].1.contains("320x240"), "{:?}", cal.rejected);

    // Two good views are not enough.
    let e = calibrate_chessboard(&views()[..2], PATTERN, SQUARE_MM).unwrap_err();
    assert!(
        matches!(
            e,
            VisionError::TooFewViews {
                usable: 2,
                needed: 3,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_bad_pattern_is_refused() {
    for (pattern, square) in [
        ((2, 6), 25.0),
        ((9, 0), 25.0),
        ((9, 100_000), 25.0),
        ((i32::MAX, i32::MAX), 25.0),
        ((9, 6), 0.0),
        ((9, 6), f64::NAN),
    ] {
        let e = calibrate_chessboard(&views(), pattern, square).unwrap_err();
        assert!(matches!(e, VisionError::BadPattern { .. }), "{e}");
    }
}
