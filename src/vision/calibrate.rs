//! Calibration: the camera's intrinsics from chessboard views, the rotor's centre in the
//! gantry frame from points on the bucket circle, and writing either back into a machine file
//! without disturbing its comments or layout.
//!
//! - [`calibrate_chessboard`] follows OpenCV's classic sample: grayscale views,
//!   `findChessboardCorners` (adaptive threshold, normalised image), `cornerSubPix` (11x11,
//!   30 iterations or 0.001 px), `calibrateCamera` with `CALIB_FIX_ASPECT_RATIO`.
//! - [`register_rotor`] fits a circle (Kåsa's algebraic fit, refined by Gauss–Newton on the
//!   geometric distances) to gantry positions over the buckets at several rotor angles;
//!   [`register_rotor_from_pixels`] does the same from imaged bucket centres.
//! - [`write_intrinsics`] and [`write_rotor_center`] replace the values in place in the YAML
//!   text and check that the result still loads as a machine with the new values.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector, Point2, Vector3};
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc};
use serde::Serialize;

use super::camera::PlaneCamera;
use super::error::{Context, VisionError};
use crate::machine::load_machine;
use crate::yamlspan::{Seg, YamlIndex};

/// Views with a detected board that [`calibrate_chessboard`] needs at least.
pub const MIN_VIEWS: usize = 3;

/// The most inner corners along one side of a chessboard [`calibrate_chessboard`] accepts.
pub const MAX_CORNERS_PER_SIDE: i32 = 100;

/// Points on the bucket circle that [`register_rotor`] needs at least.
pub const MIN_ROTOR_POINTS: usize = 3;

/// A camera calibration: pinhole intrinsics and OpenCV's 5-coefficient distortion model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
    /// RMS reprojection error over every corner of every used view, px.
    pub rms: f64,
    /// Width and height of the views, px.
    pub image_size: [u32; 2],
    /// The views the calibration used, in the order given.
    pub used: Vec<String>,
    /// The views it skipped, each with the reason.
    pub rejected: Vec<(String, String)>,
}

/// A circle fitted to points on the bucket circle: the rotor axis in the gantry frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RotorFit {
    /// The circle's centre, mm (gantry frame when the points are).
    pub center: [f64; 2],
    pub radius: f64,
    /// RMS of the points' distances from the circle, mm.
    pub rms_mm: f64,
    /// How many points the fit used.
    pub points: usize,
}

// ---------------------------------------------------------------------------------------
// Chessboard calibration
// ---------------------------------------------------------------------------------------

/// One view's detected corners, or why it cannot be used.
enum View {
    Found(Vector<Point2f>),
    Rejected(String),
}

/// Calibrates the camera from views of a chessboard with `pattern` = (columns, rows) inner
/// corners and squares `square_mm` on a side.
///
/// Each image is read as grayscale; the board's corners are found with
/// `findChessboardCorners` (adaptive threshold and image normalisation) and refined with
/// `cornerSubPix` (11x11 window, 30 iterations or 0.001 px). An image that cannot be read,
/// whose size differs from the first image read, or in which the whole board is not found is
/// skipped and listed in [`Calibration::rejected`] with the reason; the others are listed in
/// [`Calibration::used`]. The intrinsics come from `calibrateCamera` with
/// `CALIB_FIX_ASPECT_RATIO` (fx = fy, as in OpenCV's reference run) and the 5-coefficient
/// distortion model.
///
/// Errors: [`VisionError::BadPattern`] for a pattern with fewer than 3 or more than
/// [`MAX_CORNERS_PER_SIDE`] corners on a side or a square size that is not a positive number, [`VisionError::TooFewViews`] when fewer than [`MIN_VIEWS`] views
/// show the board (the error lists every rejection), [`VisionError::OpenCv`] when the solver
/// fails.
pub fn calibrate_chessboard(
    images: &[PathBuf],
    pattern: (i32, i32),
    square_mm: f64,
) -> Result<Calibration, VisionError> {
    let (cols, rows) = pattern;
    if !(3..=MAX_CORNERS_PER_SIDE).contains(&cols) || !(3..=MAX_CORNERS_PER_SIDE).contains(&rows) {
        return Err(VisionError::BadPattern {
            why: format!(
                "{cols}x{rows} inner corners; each side needs 3 to {MAX_CORNERS_PER_SIDE}"
            ),
        });
    }
    if !(square_mm.is_finite() && square_mm > 0.0) {
        return Err(VisionError::BadPattern {
            why: format!("square size {square_mm} mm; it must be a positive length"),
        });
    }
    let board = board_points(cols, rows, square_mm as f32);

    let mut size: Option<Size> = None;
    let mut object_points: Vector<Vector<Point3f>> = Vector::new();
    let mut image_points: Vector<Vector<Point2f>> = Vector::new();
    let mut used = Vec::new();
    let mut rejected = Vec::new();
    for path in images {
        let name = path.display().to_string();
        match find_board(path, Size::new(cols, rows), &mut size) {
            View::Found(corners) => {
                object_points.push(board.clone());
                image_points.push(corners);
                used.push(name);
            }
            View::Rejected(why) => rejected.push((name, why)),
        }
    }

    let size = match size {
        Some(s) if used.len() >= MIN_VIEWS => s,
        _ => {
            let rejected = if rejected.is_empty() {
                String::new()
            } else {
                let list: Vec<String> = rejected
                    .iter()
                    .map(|(path, why)| format!("{path}: {why}"))
                    .collect();
                format!(" (skipped: {})", list.join("; "))
            };
            return Err(VisionError::TooFewViews {
                usable: used.len(),
                needed: MIN_VIEWS,
                rejected,
            });
        }
    };

    // With CALIB_FIX_ASPECT_RATIO (and no intrinsic guess) OpenCV keeps the ratio fx/fy of
    // the matrix it is given: the identity asks for square pixels.
    let mut camera = Mat::eye(3, 3, opencv::core::CV_64F)
        .and_then(|e| e.to_mat())
        .during("preparing the camera matrix")?;
    let mut dist = Mat::default();
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        f64::EPSILON,
    )
    .during("preparing the solver")?;
    let rms = calib3d::calibrate_camera(
        &object_points,
        &image_points,
        size,
        &mut camera,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        calib3d::CALIB_FIX_ASPECT_RATIO,
        criteria,
    )
    .during("calibrating the camera")?;

    let k = |r: i32, c: i32| {
        camera
            .at_2d::<f64>(r, c)
            .copied()
            .during("reading the camera matrix")
    };
    let (fx, fy, cx, cy) = (k(0, 0)?, k(1, 1)?, k(0, 2)?, k(1, 2)?);
    let coeffs = dist
        .data_typed::<f64>()
        .during("reading the distortion coefficients")?;
    let mut distortion = [0.0; 5];
    for (d, c) in distortion.iter_mut().zip(coeffs) {
        *d = *c;
    }
    let all = [fx, fy, cx, cy, rms];
    if !all.iter().chain(&distortion).all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(VisionError::OpenCv {
            during: "calibrating the camera",
            message: format!("the solver diverged (fx {fx}, fy {fy}, cx {cx}, cy {cy}, rms {rms})"),
        });
    }
    Ok(Calibration {
        fx,
        fy,
        cx,
        cy,
        distortion,
        rms,
        image_size: [size.width as u32, size.height as u32],
        used,
        rejected,
    })
}

/// The board's inner corners in its own plane, row by row as `findChessboardCorners` lists
/// them, mm.
fn board_points(cols: i32, rows: i32, square: f32) -> Vector<Point3f> {
    (0..rows)
        .flat_map(|r| {
            (0..cols).map(move |c| Point3f::new(c as f32 * square, r as f32 * square, 0.0))
        })
        .collect()
}

/// Reads one view and finds the board in it. `size` is the size of the first image read; it
/// is set by the first readable image.
fn find_board(path: &Path, pattern: Size, size: &mut Option<Size>) -> View {
    let gray = match read_gray(path) {
        Ok(g) => g,
        Err(why) => return View::Rejected(why),
    };
    let this = Size::new(gray.cols(), gray.rows());
    match *size {
        None => *size = Some(this),
        Some(first) if first != this => {
            return View::Rejected(format!(
            "the image is {}x{}, the first one {}x{}; every view must come from one camera mode",
            this.width, this.height, first.width, first.height
        ))
        }
        Some(_) => {}
    }
    match corners(&gray, pattern) {
        Ok(Some(c)) => View::Found(c),
        Ok(None) => View::Rejected(format!(
            "no chessboard of {}x{} inner corners found (the whole board must be in view)",
            pattern.width, pattern.height
        )),
        Err(e) => View::Rejected(e.to_string()),
    }
}

/// The image at `path` as 8-bit grayscale, or why it cannot be read.
fn read_gray(path: &Path) -> Result<Mat, String> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Err("not a file".into()),
        Err(e) => return Err(e.to_string()),
    }
    let Some(name) = path.to_str() else {
        return Err("the path is not valid UTF-8, which OpenCV cannot open".into());
    };
    match imgcodecs::imread(name, imgcodecs::IMREAD_GRAYSCALE) {
        Ok(m) if !m.empty() => Ok(m),
        Ok(_) => Err("not an image OpenCV can decode".into()),
        Err(e) => Err(format!("OpenCV could not decode it: {}", e.message)),
    }
}

/// The board's inner corners refined to subpixel accuracy, or `None` when the whole board
/// is not found.
fn corners(gray: &Mat, pattern: Size) -> Result<Option<Vector<Point2f>>, VisionError> {
    let mut found: Vector<Point2f> = Vector::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    let ok = calib3d::find_chessboard_corners(gray, pattern, &mut found, flags)
        .during("finding chessboard corners")?;
    if !ok || found.len() != (pattern.width * pattern.height) as usize {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        0.001,
    )
    .during("preparing the corner refinement")?;
    imgproc::corner_sub_pix(
        gray,
        &mut found,
        Size::new(11, 11),
        Size::new(-1, -1),
        criteria,
    )
    .during("refining chessboard corners")?;
    Ok(Some(found))
}

// ---------------------------------------------------------------------------------------
// Rotor registration
// ---------------------------------------------------------------------------------------

/// Gauss–Newton refinements after the algebraic fit (it converges in two or three).
const GN_ITERATIONS: usize = 10;

/// Fits the circle through points on the bucket circle (for instance the gantry position
/// over each bucket at several rotor angles) and returns its centre, the rotor axis.
///
/// The points are centred and scaled, fitted with Kåsa's algebraic least squares
/// (x² + y² + Dx + Ey + F = 0, solved by SVD), then refined by Gauss–Newton on the geometric
/// distances |p − c| − r, which is the fit that is unbiased for noisy points on a short arc.
///
/// Errors ([`VisionError::RotorFit`]): fewer than [`MIN_ROTOR_POINTS`] points, a coordinate
/// that is not finite, all points at one place, or points on one line.
pub fn register_rotor(points_mm: &[[f64; 2]]) -> Result<RotorFit, VisionError> {
    fit_circle(points_mm, GN_ITERATIONS)
}

/// The circle fit of [`register_rotor`] with at most `refinements` Gauss–Newton steps after
/// the algebraic fit.
fn fit_circle(points_mm: &[[f64; 2]], refinements: usize) -> Result<RotorFit, VisionError> {
    let fail = |why: String| Err(VisionError::RotorFit { why });
    let n = points_mm.len();
    if n < MIN_ROTOR_POINTS {
        return fail(format!(
            "{n} point(s); a circle needs at least {MIN_ROTOR_POINTS}"
        ));
    }
    if let Some(i) = points_mm
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return fail(format!("point {} is not a finite position", i + 1));
    }

    // Centre on the mean and scale to unit RMS spread: the fit is then well conditioned
    // whatever the units and the offset of the gantry frame.
    let mean = points_mm
        .iter()
        .fold([0.0, 0.0], |m, p| [m[0] + p[0], m[1] + p[1]]);
    let mean = [mean[0] / n as f64, mean[1] / n as f64];
    let spread = (points_mm
        .iter()
        .map(|p| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if !spread.is_finite() {
        return fail("the points are too far apart to fit".into());
    }
    if spread <= 1e-9 * (1.0 + mean[0].abs().max(mean[1].abs())) {
        return fail("all points are at one place".into());
    }
    let q: Vec<[f64; 2]> = points_mm
        .iter()
        .map(|p| [(p[0] - mean[0]) / spread, (p[1] - mean[1]) / spread])
        .collect();

    // Kåsa: [x y 1]·[D E F]ᵀ = −(x² + y²).
    let a = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => q[i][0],
        1 => q[i][1],
        _ => 1.0,
    });
    let b = DVector::from_fn(n, |i, _| -(q[i][0].powi(2) + q[i][1].powi(2)));
    let svd = a.svd(true, true);
    let sv = &svd.singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    if !smin.is_finite() || smin <= 1e-9 * smax {
        return fail("the points lie on one line; spread them around the circle".into());
    }
    let def = svd
        .solve(&b, 0.0)
        .map_err(|e| VisionError::RotorFit { why: e.to_string() })?;
    let (mut cx, mut cy) = (-def[0] / 2.0, -def[1] / 2.0);
    let r2 = cx * cx + cy * cy - def[2];
    if !(r2 > 0.0 && r2.is_finite()) {
        return fail("the points do not lie on a circle".into());
    }
    let mut r = r2.sqrt();

    let cost = |cx: f64, cy: f64, r: f64| -> f64 {
        q.iter()
            .map(|p| ((p[0] - cx).hypot(p[1] - cy) - r).powi(2))
            .sum()
    };
    let mut current = cost(cx, cy, r);
    for _ in 0..refinements {
        let mut jac = DMatrix::zeros(n, 3);
        let mut res = DVector::zeros(n);
        for (i, p) in q.iter().enumerate() {
            let (dx, dy) = (p[0] - cx, p[1] - cy);
            let d = dx.hypot(dy);
            if d > 0.0 {
                jac[(i, 0)] = -dx / d;
                jac[(i, 1)] = -dy / d;
            }
            jac[(i, 2)] = -1.0;
            res[i] = -(d - r);
        }
        let Ok(step) = jac.svd(true, true).solve(&res, 1e-12) else {
            break;
        };
        let step = Vector3::new(step[0], step[1], step[2]);
        let (ncx, ncy, nr) = (cx + step.x, cy + step.y, r + step.z);
        let next = cost(ncx, ncy, nr);
        if !(next.is_finite() && nr > 0.0 && next <= current) {
            break;
        }
        (cx, cy, r, current) = (ncx, ncy, nr, next);
        if step.norm() < 1e-14 {
            break;
        }
    }

    let center = [mean[0] + cx * spread, mean[1] + cy * spread];
    let radius = r * spread;
    let rms_mm = (current / n as f64).sqrt() * spread;
    if !(center[0].is_finite() && center[1].is_finite() && radius.is_finite()) {
        return fail("the points lie on one line; spread them around the circle".into());
    }
    Ok(RotorFit {
        center,
        radius,
        rms_mm,
        points: n,
    })
}

/// [`register_rotor`] from bucket centres seen in images taken by `cam`: each pixel is
/// mapped to the bucket plane with `PlaneCamera::to_plane` first, so the centre comes out
/// in the gantry frame.
pub fn register_rotor_from_pixels(
    px: &[[f64; 2]],
    cam: &PlaneCamera,
) -> Result<RotorFit, VisionError> {
    let mm: Vec<[f64; 2]> = px
        .iter()
        .map(|p| {
            let q = cam.to_plane(Point2::new(p[0], p[1]));
            [q.x, q.y]
        })
        .collect();
    register_rotor(&mm)
}

// ---------------------------------------------------------------------------------------
// Writing into a machine file
// ---------------------------------------------------------------------------------------

/// One value to replace: its byte range in the text and the new text.
struct Edit {
    start: usize,
    end: usize,
    text: String,
}

/// Returns `machine_yaml` with the camera's `resolution`, `fx`, `fy`, `cx`, `cy` and
/// `distortion` set to the calibration's values. Only the bytes of those values change:
/// comments, spacing, key order and every other line stay as they were, and a flow sequence
/// (`[0, 0, 0, 0, 0]`) stays one while a block sequence keeps one item a line.
///
/// The focal lengths and principal point are written to 0.001 px, the distortion
/// coefficients to 1e-8. The result is loaded with [`load_machine`] and must give back the
/// values written.
///
/// Errors ([`VisionError::MachineEdit`]): a value that cannot be found in block style (a
/// flow-style `camera: {...}`, a missing `distortion`, a value that is not a plain number),
/// or a result that does not load (for instance a principal point outside the new
/// resolution because the file describes a different camera).
pub fn write_intrinsics(machine_yaml: &str, cal: &Calibration) -> Result<String, VisionError> {
    let idx = YamlIndex::new(machine_yaml);
    let intr = |v: f64| fmt_num(v, 3);
    let [w, h] = cal.image_size;
    let mut edits = Vec::new();
    edits.extend(sequence_edit(
        machine_yaml,
        &idx,
        &["camera", "resolution"],
        &[w.to_string(), h.to_string()],
    )?);
    for (key, v) in [
        ("fx", cal.fx),
        ("fy", cal.fy),
        ("cx", cal.cx),
        ("cy", cal.cy),
    ] {
        edits.push(scalar_edit(machine_yaml, &idx, &["camera", key], intr(v)?)?);
    }
    let dist = cal
        .distortion
        .iter()
        .map(|&d| fmt_num(d, 8))
        .collect::<Result<Vec<_>, _>>()?;
    edits.extend(sequence_edit(
        machine_yaml,
        &idx,
        &["camera", "distortion"],
        &dist,
    )?);
    let out = apply(machine_yaml, edits);

    let m = loads(&out, "camera")?;
    let c = &m.camera;
    let back = |s: &str| s.parse::<f64>().unwrap_or(f64::NAN);
    let want_dist: Vec<f64> = dist.iter().map(|s| back(s)).collect();
    let ok = c.resolution == cal.image_size
        && c.fx == back(&intr(cal.fx)?)
        && c.fy == back(&intr(cal.fy)?)
        && c.cx == back(&intr(cal.cx)?)
        && c.cy == back(&intr(cal.cy)?)
        && c.distortion.as_slice() == want_dist.as_slice();
    if !ok {
        return Err(VisionError::MachineEdit {
            field: "camera".into(),
            why: "the edited file does not read back with the new values (a duplicate key or an anchor?)"
                .into(),
        });
    }
    Ok(out)
}

/// Returns `machine_yaml` with `centrifuge.center` set to `center` (written to 0.001 mm),
/// every other byte unchanged; the result must load with [`load_machine`] and give back the
/// new centre.
///
/// Errors ([`VisionError::MachineEdit`]): no block-style `centrifuge.center` with two plain
/// numbers, a centre that is not finite, or a result that does not load (for instance a
/// bucket circle the gantry cannot reach around the new centre).
pub fn write_rotor_center(machine_yaml: &str, center: [f64; 2]) -> Result<String, VisionError> {
    let idx = YamlIndex::new(machine_yaml);
    let new = [fmt_num(center[0], 3)?, fmt_num(center[1], 3)?];
    let edits = sequence_edit(machine_yaml, &idx, &["centrifuge", "center"], &new)?;
    let out = apply(machine_yaml, edits);
    let m = loads(&out, "centrifuge.center")?;
    let want = [new[0].parse::<f64>(), new[1].parse::<f64>()];
    if want != [Ok(m.centrifuge.center[0]), Ok(m.centrifuge.center[1])] {
        return Err(VisionError::MachineEdit {
            field: "centrifuge.center".into(),
            why: "the edited file does not read back with the new centre (a duplicate key or an anchor?)"
                .into(),
        });
    }
    Ok(out)
}

/// Returns `machine_yaml` with `centrifuge.fiducial` set to `f`: a flow mapping (`{radius:
/// 22, ...}`) is rewritten whole where it stands, a block one has its `radius`, `angle_deg`,
/// `size` and `look` values replaced. Every other byte is unchanged; the result must load
/// and give back `f`.
///
/// Errors ([`VisionError::MachineEdit`]): no `centrifuge.fiducial` to edit, a value that is
/// not a plain number or word where one is replaced, or a result that does not load or
/// reads back differently.
pub fn write_fiducial(
    machine_yaml: &str,
    f: &crate::machine::Fiducial,
) -> Result<String, VisionError> {
    let field = "centrifuge.fiducial";
    let idx = YamlIndex::new(machine_yaml);
    let look = f.look.as_str();
    let (radius, angle, size) = (
        fmt_num(f.radius, 2)?,
        fmt_num(f.angle_deg, 2)?,
        fmt_num(f.size, 2)?,
    );
    let (start, end, _) = locate(machine_yaml, &idx, &["centrifuge", "fiducial"])?;
    let old = &machine_yaml[start..end];
    let edits = if old.starts_with('{') && old.ends_with('}') {
        vec![Edit {
            start,
            end,
            text: format!("{{radius: {radius}, angle_deg: {angle}, size: {size}, look: {look}}}"),
        }]
    } else {
        let at = |key: &'static str| ["centrifuge", "fiducial", key];
        let (ls, le, _) = locate(machine_yaml, &idx, &at("look"))?;
        let word = machine_yaml[ls..le].trim_matches(['"', '\'']);
        if word != "dark" && word != "light" {
            return Err(VisionError::MachineEdit {
                field: format!("{field}.look"),
                why: format!("`{}` is not `dark` or `light`", &machine_yaml[ls..le]),
            });
        }
        vec![
            scalar_edit(machine_yaml, &idx, &at("radius"), radius.clone())?,
            scalar_edit(machine_yaml, &idx, &at("angle_deg"), angle.clone())?,
            scalar_edit(machine_yaml, &idx, &at("size"), size.clone())?,
            Edit {
                start: ls,
                end: le,
                text: look.to_owned(),
            },
        ]
    };
    let out = apply(machine_yaml, edits);
    let m = loads(&out, field)?;
    let back = m.centrifuge.fiducial;
    let same = back.is_some_and(|b| {
        b.look == f.look
            && [b.radius, b.angle_deg, b.size]
                .iter()
                .zip([&radius, &angle, &size])
                .all(|(v, t)| t.parse::<f64>() == Ok(*v))
    });
    if !same {
        return Err(VisionError::MachineEdit {
            field: field.into(),
            why: "the edited file does not read back with the learned mark (a duplicate key or an anchor?)".into(),
        });
    }
    Ok(out)
}

/// Loads the edited text as a machine, or says why it does not load.
pub(super) fn loads(text: &str, field: &str) -> Result<crate::machine::Machine, VisionError> {
    load_machine(text).map_err(|errors| {
        let why: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        VisionError::MachineEdit {
            field: field.into(),
            why: format!("the edited file no longer loads: {}", why.join("; ")),
        }
    })
}

/// A number as YAML text with at most `decimals` decimals, without trailing zeros.
fn fmt_num(v: f64, decimals: usize) -> Result<String, VisionError> {
    if !v.is_finite() {
        return Err(VisionError::MachineEdit {
            field: "value".into(),
            why: format!("{v} is not a number a machine file can hold"),
        });
    }
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    Ok(if s == "-0" { "0".into() } else { s.into() })
}

/// Replaces the edits' ranges, last first so the earlier offsets stay valid.
fn apply(text: &str, mut edits: Vec<Edit>) -> String {
    edits.sort_by_key(|e| std::cmp::Reverse(e.start));
    let mut out = text.to_owned();
    for e in edits {
        out.replace_range(e.start..e.end, &e.text);
    }
    out
}

/// Where the value at `path` stands, with the trailing comment cut off: its byte range and
/// whether it starts on the key's line. An error when the path is not there in block style.
fn locate(
    text: &str,
    idx: &YamlIndex<'_>,
    path: &[&str],
) -> Result<(usize, usize, bool), VisionError> {
    let field = path.join(".");
    let segs: Vec<Seg<'_>> = path.iter().map(|k| Seg::Key(k)).collect();
    let key = idx.span(&segs);
    let last = path.last().copied().unwrap_or_default();
    let key_text = text.get(key.start..key.end).unwrap_or("");
    if key.is_empty() || key_text.trim_matches(['"', '\'']) != last {
        return Err(VisionError::MachineEdit {
            field,
            why: "not found in block style: the key is missing, or its section is written in flow style \
                  (`camera: {fx: ...}`), which cannot be edited in place"
                .into(),
        });
    }
    let value = idx.value_span(&segs);
    if value == key || value.start < key.end {
        return Err(VisionError::MachineEdit {
            field,
            why: "the key has no value on one line".into(),
        });
    }
    let raw = &text[value.start..value.end];
    let raw = strip_comment(raw);
    let same_line = !text[key.end..value.start].contains('\n');
    Ok((value.start, value.start + raw.len(), same_line))
}

/// `s` up to a `#` that starts a comment (one at the start or after white space), trimmed.
pub(super) fn strip_comment(s: &str) -> &str {
    let mut prev_space = true;
    for (i, ch) in s.char_indices() {
        if ch == '#' && prev_space {
            return s[..i].trim_end();
        }
        prev_space = ch.is_whitespace();
    }
    s.trim_end()
}

/// True when `s` is a plain YAML number that serde reads as one.
fn is_number(s: &str) -> bool {
    !s.is_empty() && s.parse::<f64>().is_ok_and(f64::is_finite) && !s.starts_with('+')
}

/// The edit that sets the scalar at `path` to `new`.
fn scalar_edit(
    text: &str,
    idx: &YamlIndex<'_>,
    path: &[&str],
    new: String,
) -> Result<Edit, VisionError> {
    let (start, end, _) = locate(text, idx, path)?;
    let old = &text[start..end];
    if !is_number(old) {
        return Err(VisionError::MachineEdit {
            field: path.join("."),
            why: format!("`{old}` is not a plain number"),
        });
    }
    Ok(Edit {
        start,
        end,
        text: new,
    })
}

/// The edits that set the number sequence at `path` (flow `[a, b]` or one `- a` item a
/// line) to `new`; the sequence must already hold as many plain numbers.
fn sequence_edit(
    text: &str,
    idx: &YamlIndex<'_>,
    path: &[&str],
    new: &[String],
) -> Result<Vec<Edit>, VisionError> {
    let field = path.join(".");
    let bad = |why: String| VisionError::MachineEdit {
        field: field.clone(),
        why,
    };
    let (start, end, same_line) = locate(text, idx, path)?;
    let old = &text[start..end];

    if let Some(inner) = old.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
        let items: Vec<&str> = inner.split(',').map(str::trim).collect();
        if items.len() != new.len() || !items.iter().all(|s| is_number(s)) {
            return Err(bad(format!(
                "`{old}` is not a list of {} plain numbers",
                new.len()
            )));
        }
        return Ok(vec![Edit {
            start,
            end,
            text: format!("[{}]", new.join(", ")),
        }]);
    }

    let is_item = old == "-" || old.starts_with("- ");
    if same_line || !is_item {
        return Err(bad(format!(
            "`{old}` is not a list of {} numbers, `[a, b, ...]` or one `- a` a line",
            new.len()
        )));
    }
    let mut segs: Vec<Seg<'_>> = path.iter().map(|k| Seg::Key(k)).collect();
    let mut edits = Vec::with_capacity(new.len());
    for (i, value) in new.iter().enumerate() {
        segs.push(Seg::Index(i));
        let item = idx.span(&segs);
        let v = idx.value_span(&segs);
        segs.pop();
        let item_text = text.get(item.start..item.end).unwrap_or("");
        if !item_text.starts_with('-') || v == item {
            return Err(bad(format!("the list has fewer than {} items", new.len())));
        }
        let raw = strip_comment(&text[v.start..v.end]);
        if !is_number(raw) {
            return Err(bad(format!("item {} `{raw}` is not a plain number", i + 1)));
        }
        edits.push(Edit {
            start: v.start,
            end: v.start + raw.len(),
            text: value.clone(),
        });
    }
    segs.push(Seg::Index(new.len()));
    let extra = idx.span(&segs);
    if text
        .get(extra.start..extra.end)
        .is_some_and(|t| t.starts_with('-'))
    {
        return Err(bad(format!("the list has more than {} items", new.len())));
    }
    Ok(edits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::builtin;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// The built-in benchtop with `mark` (lines indented under `centrifuge`) after its
    /// keep-out radius.
    fn with_mark(mark: &str) -> String {
        let text = builtin("benchtop").unwrap();
        let at = text.find("  keep_out_radius:").unwrap();
        let end = at + text[at..].find('\n').unwrap() + 1;
        format!("{}{mark}{}", &text[..end], &text[end..])
    }

    #[test]
    fn the_learned_mark_is_written_in_place_in_flow_or_block_style() {
        use crate::machine::{Fiducial, MarkLook};
        let learned = Fiducial {
            radius: 21.46,
            angle_deg: -1.8,
            size: 2.5,
            look: MarkLook::Light,
        };
        for mark in [
            "  fiducial: {radius: 19, angle_deg: 12, size: 2.5, look: dark}  # a sticker\n",
            "  fiducial:\n    radius: 19     # by ruler\n    angle_deg: 12\n    size: 2.5\n    look: \"dark\"\n",
        ] {
            let text = with_mark(mark);
            let out = write_fiducial(&text, &learned).unwrap();
            let m = load_machine(&out).unwrap();
            assert_eq!(m.centrifuge.fiducial, Some(learned), "{out}");
            // Only the mark's lines changed, and comments stay.
            let changed: Vec<(&str, &str)> = text
                .lines()
                .zip(out.lines())
                .filter(|(a, b)| a != b)
                .collect();
            assert!(!changed.is_empty() && changed.len() <= 4, "{changed:?}");
            assert!(changed.iter().all(|(a, _)| mark.contains(a)), "{changed:?}");
            assert!(out.contains("# a sticker") || out.contains("# by ruler"), "{out}");
            assert_eq!(text.lines().count(), out.lines().count());
        }
        let err = write_fiducial(builtin("benchtop").unwrap(), &learned).unwrap_err();
        assert!(err.to_string().contains("centrifuge.fiducial"), "{err}");
    }

    fn on_circle(c: [f64; 2], r: f64, degs: &[f64]) -> Vec<[f64; 2]> {
        degs.iter()
            .map(|d| {
                let t = d.to_radians();
                [c[0] + r * t.cos(), c[1] + r * t.sin()]
            })
            .collect()
    }

    #[test]
    fn exact_points_give_the_circle_exactly() {
        let pts = on_circle(
            [150.0, 150.0],
            40.0,
            &[0.0, 180.0, 37.0, 217.0, 95.0, 275.0],
        );
        let fit = register_rotor(&pts).unwrap();
        assert!((fit.center[0] - 150.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.center[1] - 150.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.radius - 40.0).abs() < 1e-9, "{fit:?}");
        assert!(fit.rms_mm < 1e-9);
        assert_eq!(fit.points, 6);

        // Three points define the circle; far from the origin and on a short arc too.
        let pts = on_circle([1234.5, -876.0], 40.0, &[10.0, 40.0, 70.0]);
        let fit = register_rotor(&pts).unwrap();
        assert!((fit.center[0] - 1234.5).abs() < 1e-7 && (fit.center[1] + 876.0).abs() < 1e-7);
        assert!((fit.radius - 40.0).abs() < 1e-7);
    }

    #[test]
    fn noisy_points_recover_the_centre() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.2).unwrap(); // the gantry's jog repeatability, mm
        let truth = [152.3, 147.8];
        let degs: Vec<f64> = (0..12).map(|_| rng.gen_range(0.0..360.0)).collect();
        let pts: Vec<[f64; 2]> = on_circle(truth, 40.0, &degs)
            .into_iter()
            .map(|p| [p[0] + noise.sample(&mut rng), p[1] + noise.sample(&mut rng)])
            .collect();
        let fit = register_rotor(&pts).unwrap();
        let err = (fit.center[0] - truth[0]).hypot(fit.center[1] - truth[1]);
        assert!(err < 0.2, "centre off by {err} mm: {fit:?}");
        assert!((fit.radius - 40.0).abs() < 0.2, "{fit:?}");
        assert!(fit.rms_mm > 0.05 && fit.rms_mm < 0.4, "{fit:?}");
    }

    #[test]
    fn gauss_newton_improves_on_the_algebraic_fit_on_a_short_arc() {
        // Kåsa alone is biased towards small circles on a partial arc with noise; over many
        // trials the refined fit is closer on average, and never worse in RMS distance.
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let degs: Vec<f64> = (0..10).map(|i| i as f64 * 9.0).collect();
        let (mut err_kasa, mut err_gn) = (0.0, 0.0);
        for _ in 0..50 {
            let pts: Vec<[f64; 2]> = on_circle([0.0, 0.0], 40.0, &degs)
                .into_iter()
                .map(|p| [p[0] + noise.sample(&mut rng), p[1] + noise.sample(&mut rng)])
                .collect();
            let kasa = fit_circle(&pts, 0).unwrap();
            let gn = register_rotor(&pts).unwrap();
            assert!(gn.rms_mm <= kasa.rms_mm + 1e-12, "{gn:?} {kasa:?}");
            err_kasa += (kasa.radius - 40.0).abs();
            err_gn += (gn.radius - 40.0).abs();
        }
        assert!(
            err_gn < err_kasa,
            "mean radius error: refined {err_gn}, Kåsa {err_kasa}"
        );
    }

    #[test]
    fn degenerate_points_are_refused() {
        let is_fit_error =
            |r: Result<RotorFit, VisionError>| matches!(r, Err(VisionError::RotorFit { .. }));
        assert!(is_fit_error(register_rotor(&[])));
        assert!(is_fit_error(register_rotor(&[[0.0, 0.0], [1.0, 1.0]])));
        assert!(is_fit_error(register_rotor(&[
            [0.0, 0.0],
            [1.0, 1.0],
            [2.0, 2.0]
        ])));
        assert!(is_fit_error(register_rotor(&[
            [150.0, 110.0],
            [150.0, 130.0],
            [150.0, 190.0],
            [150.0, 150.0]
        ])));
        assert!(is_fit_error(register_rotor(&[[5.0, 5.0]; 4])));
        assert!(is_fit_error(register_rotor(&[
            [0.0, 0.0],
            [1.0, 0.0],
            [f64::NAN, 1.0]
        ])));
        assert!(is_fit_error(register_rotor(&[
            [0.0, 0.0],
            [1.0, 0.0],
            [f64::INFINITY, 1.0]
        ])));
        // Two distinct places, one repeated: still a line.
        assert!(is_fit_error(register_rotor(&[
            [0.0, 0.0],
            [3.0, 4.0],
            [0.0, 0.0]
        ])));
        let e = register_rotor(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).unwrap_err();
        assert!(e.to_string().contains("one line"), "{e}");
    }

    #[test]
    fn pixels_are_mapped_to_the_gantry_frame() {
        let m = load_machine(builtin("benchtop").unwrap()).unwrap();
        let cam = PlaneCamera::at_capture(&m);
        let truth = [151.5, 148.0];
        let px: Vec<[f64; 2]> = on_circle(truth, 40.0, &[0.0, 180.0, 60.0, 240.0])
            .into_iter()
            .map(|p| {
                let q = cam.to_px(Point2::new(p[0], p[1]));
                [q.x, q.y]
            })
            .collect();
        let fit = register_rotor_from_pixels(&px, &cam).unwrap();
        assert!((fit.center[0] - truth[0]).abs() < 1e-6, "{fit:?}");
        assert!((fit.center[1] - truth[1]).abs() < 1e-6, "{fit:?}");
        assert!((fit.radius - 40.0).abs() < 1e-6);
    }

    fn cal() -> Calibration {
        Calibration {
            fx: 1398.123456,
            fy: 1398.123456,
            cx: 641.5,
            cy: 355.25,
            distortion: [-0.26637261, -0.0385889, 0.00178319, -0.00028122, 0.23839153],
            rms: 0.4,
            image_size: [1280, 720],
            used: vec![],
            rejected: vec![],
        }
    }

    /// The lines that differ between two texts of the same line count.
    fn changed_lines<'a>(a: &'a str, b: &'a str) -> Vec<(&'a str, &'a str)> {
        assert_eq!(a.lines().count(), b.lines().count());
        a.lines().zip(b.lines()).filter(|(x, y)| x != y).collect()
    }

    #[test]
    fn intrinsics_are_written_in_place() {
        let yaml = builtin("benchtop").unwrap();
        let out = write_intrinsics(yaml, &cal()).unwrap();
        let m = load_machine(&out).unwrap();
        assert_eq!(m.camera.fx, 1398.123);
        assert_eq!(m.camera.cx, 641.5);
        assert_eq!(m.camera.cy, 355.25);
        assert_eq!(m.camera.resolution, [1280, 720]);
        assert_eq!(m.camera.distortion, cal().distortion);
        let changed = changed_lines(yaml, &out);
        assert_eq!(
            changed,
            vec![
                ("  fx: 1420", "  fx: 1398.123"),
                ("  fy: 1420", "  fy: 1398.123"),
                ("  cx: 640", "  cx: 641.5"),
                ("  cy: 360", "  cy: 355.25"),
                (
                    "  distortion: [0, 0, 0, 0, 0]",
                    "  distortion: [-0.26637261, -0.0385889, 0.00178319, -0.00028122, 0.23839153]"
                ),
            ]
        );
        // Everything else, comments included, is byte for byte the same.
        let m0 = load_machine(yaml).unwrap();
        assert_eq!(m.gantry, m0.gantry);
        assert_eq!(m.centrifuge, m0.centrifuge);
    }

    #[test]
    fn comments_and_block_lists_survive() {
        let yaml = builtin("benchtop").unwrap().replace(
            "  resolution: [1280, 720]\n",
            "  resolution:   # the C270's 720p mode\n    - 1280   # width\n    - 720\n",
        );
        let yaml = yaml.replace("  cx: 640\n", "  cx: 640   # principal point\n");
        let mut c = cal();
        c.image_size = [1280, 720];
        c.cx = 600.0;
        let out = write_intrinsics(&yaml, &c).unwrap();
        assert!(out
            .contains("  resolution:   # the C270's 720p mode\n    - 1280   # width\n    - 720\n"));
        assert!(out.contains("  cx: 600   # principal point\n"), "{out}");
        assert_eq!(load_machine(&out).unwrap().camera.cx, 600.0);
    }

    #[test]
    fn a_result_that_does_not_load_is_refused() {
        // A 640x480 calibration with cx 641.5 puts the principal point outside the image.
        let mut c = cal();
        c.image_size = [640, 480];
        let e = write_intrinsics(builtin("benchtop").unwrap(), &c).unwrap_err();
        assert!(matches!(e, VisionError::MachineEdit { .. }), "{e}");
        assert!(e.to_string().contains("no longer loads"), "{e}");
    }

    #[test]
    fn flow_style_and_missing_values_are_refused() {
        let yaml = builtin("benchtop").unwrap();
        let start = yaml.find("camera:").unwrap();
        let end = yaml[start..].find("\n\n").unwrap() + start;
        let flow = format!(
            "{}camera: {{resolution: [1280, 720], fx: 1420, fy: 1420, cx: 640, cy: 360, distortion: [0, 0, 0, 0, 0], offset: [0, 45, 150], capture_height: 250, settle_ms: 250}}{}",
            &yaml[..start],
            &yaml[end..]
        );
        load_machine(&flow).expect("the flow-style file is a valid machine");
        let e = write_intrinsics(&flow, &cal()).unwrap_err();
        assert!(matches!(e, VisionError::MachineEdit { .. }), "{e}");

        let no_dist = yaml.replace("  distortion: [0, 0, 0, 0, 0]\n", "");
        load_machine(&no_dist).expect("distortion is optional");
        let e = write_intrinsics(&no_dist, &cal()).unwrap_err();
        assert!(e.to_string().contains("camera.distortion"), "{e}");

        let short = yaml.replace("[0, 0, 0, 0, 0]", "[0, 0, 0]");
        assert!(write_intrinsics(&short, &cal()).is_err());
        let quoted = yaml.replace("  fx: 1420", "  fx: \"1420\"");
        assert!(write_intrinsics(&quoted, &cal()).is_err());
        assert!(write_intrinsics("", &cal()).is_err());
        assert!(write_intrinsics("camera: [\n", &cal()).is_err());
    }

    #[test]
    fn rotor_centre_is_written_in_place() {
        let yaml = builtin("benchtop").unwrap();
        let out = write_rotor_center(yaml, [151.23456, 148.5]).unwrap();
        assert_eq!(
            changed_lines(yaml, &out),
            vec![(
                "  center: [150, 150]          # rotor axis in the gantry frame",
                "  center: [151.235, 148.5]          # rotor axis in the gantry frame"
            )]
        );
        assert_eq!(
            load_machine(&out).unwrap().centrifuge.center,
            [151.235, 148.5]
        );

        // Out of the gantry's reach: the edited file would not load.
        assert!(write_rotor_center(yaml, [10.0, 150.0]).is_err());
        assert!(write_rotor_center(yaml, [f64::NAN, 150.0]).is_err());
        let block = yaml.replace("  center: [150, 150]", "  center:\n    - 150\n    - 150");
        let out = write_rotor_center(&block, [149.0, 151.0]).unwrap();
        assert!(
            out.contains("  center:\n    - 149\n    - 151          # rotor axis"),
            "{out}"
        );
        let three = yaml.replace(
            "  center: [150, 150]",
            "  center:\n    - 150\n    - 150\n    - 1",
        );
        assert!(write_rotor_center(&three, [149.0, 151.0]).is_err());
    }

    #[test]
    fn numbers_are_written_short() {
        assert_eq!(fmt_num(535.9157339, 3).unwrap(), "535.916");
        assert_eq!(fmt_num(640.0, 3).unwrap(), "640");
        assert_eq!(fmt_num(-0.0000000001, 8).unwrap(), "0");
        assert_eq!(fmt_num(-0.00028122100441, 8).unwrap(), "-0.00028122");
        assert!(fmt_num(f64::INFINITY, 3).is_err());
        assert_eq!(strip_comment("[1, 2]   # a # b"), "[1, 2]");
        assert_eq!(strip_comment("a#b"), "a#b");
    }
}
