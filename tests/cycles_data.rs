//! The committed path-traced frames (tests/data/cycles, drawn by Blender's Cycles through
//! scripts/cycles/render_bench.py) and their truth agree with the bench's reference
//! geometry: this checks the data, not any detector.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use std::path::{Path, PathBuf};

use opencv::core::MatTraitConst;
use opencv::imgcodecs;
use serde_json::Value;

const COLORS: [&str; 8] = [
    "red", "orange", "yellow", "green", "blue", "purple", "pink", "clear",
];

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cycles")
}

fn pair(v: &Value, what: &str) -> Result<[f64; 2], String> {
    match v.as_array().map(|a| a.as_slice()) {
        Some([a, b]) => match (a.as_f64(), b.as_f64()) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() => Ok([a, b]),
            _ => Err(format!("{what}: not two finite numbers")),
        },
        _ => Err(format!("{what}: not a pair")),
    }
}

fn angle_deg(from: [f64; 2], to: [f64; 2]) -> f64 {
    (to[1] - from[1])
        .atan2(to[0] - from[0])
        .to_degrees()
        .rem_euclid(360.0)
}

/// Difference of two angles, degrees, in [0, 180].
fn angle_apart(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// Checks one frame's truth against the reference geometry of the bench: the rotor centre
/// near the image centre, two buckets 40 mm (227 px) from it, 180 degrees apart, where
/// `rotor_deg` puts them, and a consistent occupancy and colour.
fn check_truth(t: &Value) -> Result<(), String> {
    if t["family"] != "cycles" {
        return Err(format!("family is {}, not \"cycles\"", t["family"]));
    }
    let rc = pair(&t["rotor_center_px"], "rotor_center_px")?;
    let off = (rc[0] - 640.0).hypot(rc[1] - 360.0);
    if off > 25.0 {
        return Err(format!(
            "rotor centre {rc:?} is {off:.1} px from (640, 360)"
        ));
    }
    let rotor_deg = t["rotor_deg"].as_f64().ok_or("rotor_deg is not a number")?;
    let buckets = t["buckets"].as_array().ok_or("buckets is not a list")?;
    if buckets.len() != 2 {
        return Err(format!("{} buckets, not 2", buckets.len()));
    }
    let mut angles = Vec::new();
    for (i, b) in buckets.iter().enumerate() {
        let c = pair(&b["center_px"], "center_px")?;
        let r = (c[0] - rc[0]).hypot(c[1] - rc[1]);
        if (r - 227.0).abs() > 12.0 {
            return Err(format!(
                "bucket {i} is {r:.1} px from the rotor centre, not 227±12"
            ));
        }
        let a = angle_deg(rc, c);
        let want = rotor_deg + 180.0 * i as f64;
        if angle_apart(a, want) > 1.0 {
            return Err(format!(
                "bucket {i} stands at {a:.2}°, rotor_deg says {want:.2}°"
            ));
        }
        angles.push(a);
        let radius = b["radius_px"].as_f64().ok_or("radius_px is not a number")?;
        if (radius - 31.24).abs() > 1.0 {
            return Err(format!("bucket {i} hole radius {radius} px"));
        }
        let occupied = b["occupied"].as_bool().ok_or("occupied is not a boolean")?;
        match (occupied, &b["color"]) {
            (false, Value::Null) => {}
            (true, Value::String(s)) if COLORS.contains(&s.as_str()) => {}
            (o, c) => return Err(format!("bucket {i}: occupied {o} with colour {c}")),
        }
    }
    let apart = angle_apart(angles[0], angles[1]);
    if (apart - 180.0).abs() > 1.0 {
        return Err(format!("buckets are {apart:.2}° apart, not 180±1"));
    }
    Ok(())
}

fn frames() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir())
        .expect("tests/data/cycles is there")
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    v.sort();
    v
}

fn read_truth(jpg: &Path) -> Value {
    let text = std::fs::read_to_string(jpg.with_extension("json"))
        .unwrap_or_else(|e| panic!("{}: no truth beside it: {e}", jpg.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", jpg.display()))
}

#[test]
fn every_frame_has_a_truth_that_fits_the_bench() {
    let frames = frames();
    assert!(frames.len() >= 24, "{} frames", frames.len());
    let mut occupied = 0;
    let mut empty = 0;
    for jpg in &frames {
        let t = read_truth(jpg);
        if let Err(e) = check_truth(&t) {
            panic!("{}: {e}", jpg.display());
        }
        for b in t["buckets"].as_array().unwrap() {
            if b["occupied"].as_bool().unwrap() {
                occupied += 1;
            } else {
                empty += 1;
            }
        }
    }
    // Both kinds of bucket are in the set, or it tests half a detector.
    assert!(
        occupied >= 5 && empty >= 5,
        "{occupied} occupied, {empty} empty"
    );
}

#[test]
fn every_truth_has_its_frame() {
    for e in std::fs::read_dir(dir()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|e| e == "json") {
            assert!(
                p.with_extension("jpg").exists(),
                "{}: no frame",
                p.display()
            );
        }
    }
}

#[test]
fn the_frames_are_1280_by_720_bgr() {
    for jpg in frames() {
        let img = imgcodecs::imread(jpg.to_str().unwrap(), imgcodecs::IMREAD_UNCHANGED).unwrap();
        assert_eq!(
            (img.cols(), img.rows(), img.channels()),
            (1280, 720, 3),
            "{}",
            jpg.display()
        );
    }
}

#[test]
fn a_wrong_truth_is_caught() {
    let jpg = frames().into_iter().next().expect("a frame");
    let good = read_truth(&jpg);
    assert_eq!(check_truth(&good), Ok(()));
    let spoil = |f: &dyn Fn(&mut Value)| {
        let mut t = good.clone();
        f(&mut t);
        check_truth(&t)
    };
    // A bucket pulled in towards the rotor centre by 15 px.
    let pulled = spoil(&|t| {
        let rc = pair(&t["rotor_center_px"], "").unwrap();
        let c = pair(&t["buckets"][1]["center_px"], "").unwrap();
        let r = (c[0] - rc[0]).hypot(c[1] - rc[1]);
        let k = (r - 15.0) / r;
        t["buckets"][1]["center_px"] =
            serde_json::json!([rc[0] + k * (c[0] - rc[0]), rc[1] + k * (c[1] - rc[1])]);
    });
    assert!(pulled.is_err());
    // The rotor angle off by 2 degrees, the frame mirrored, a colour labrun has not.
    assert!(spoil(&|t| t["rotor_deg"] = (t["rotor_deg"].as_f64().unwrap() + 2.0).into()).is_err());
    assert!(
        spoil(&|t| {
            for b in t["buckets"].as_array_mut().unwrap() {
                let c = pair(&b["center_px"], "").unwrap();
                b["center_px"] = serde_json::json!([c[0], 720.0 - c[1]]);
            }
            t["rotor_center_px"][1] = (720.0 - t["rotor_center_px"][1].as_f64().unwrap()).into();
        })
        .is_err_and(|e| e.contains("rotor_deg") || e.contains("apart"))
            || angle_apart(good["rotor_deg"].as_f64().unwrap(), 0.0) < 1.0
            || angle_apart(good["rotor_deg"].as_f64().unwrap(), 180.0) < 1.0
    );
    assert!(spoil(&|t| {
        t["buckets"][0]["occupied"] = true.into();
        t["buckets"][0]["color"] = "teal".into();
    })
    .is_err());
    assert!(spoil(&|t| t["rotor_center_px"] = serde_json::json!([700.0, 360.0])).is_err());
    assert!(spoil(&|t| t["family"] = "varied".into()).is_err());
    assert!(spoil(&|t| t["buckets"] = serde_json::json!([])).is_err());
    assert!(spoil(&|t| t["rotor_center_px"] = serde_json::json!(["a", 1])).is_err());
}
