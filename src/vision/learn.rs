//! Learning a bench's look from its own frames (`labrun calibrate vision`), and writing it
//! into the machine file's `vision.bench`.
//!
//! The default preset's only priors are the machine file's geometry: the bucket count, the
//! bucket circle, the hole's radius and the camera. A real bench differs from its file: the
//! camera sits a few mm off where the file says, so the rotor axis images elsewhere, the
//! lens is not exactly at `capture_height`, so a hole images larger or smaller, and the
//! light tints every cap. [`learn_bench`] measures all three on frames of this bench:
//!
//! 1. Each frame is read by the default preset with nothing learned and a wide search
//!    ([`Detector::searching`]): the rotor within 35 % of the bucket circle's radius of
//!    where the file puts it, a hole 0.6 to 1.5 times its nominal size. A frame is used only
//!    if it is sharp (variance of the Laplacian over the rotor), the rotor is in view with
//!    every hole located by its own edge, and nothing contradicts the operator's labels.
//! 2. The rotor axis is the median of the frames' fitted axes (a one-bucket rotor: the
//!    circle through its hole at the frames' angles); a frame whose axis lies far from the
//!    others' is set aside, since the camera was not at the capture pose.
//! 3. The hole's radius is the median of the radii fitted on empty holes, the ones the
//!    operator says are empty (`--empty`, `--teach empty=...`) or, failing any, the ones
//!    read as empty with confidence.
//! 4. Each taught colour, `clear` included (a clear cap is tinted by the light), is the mean
//!    of the buckets taught with it as points of the chroma plane (hue as the angle, chroma
//!    as the radius). The default preset then names a cap by the nearest. Colours that lie
//!    too near each other for the camera to tell apart are refused, as are buckets taught
//!    one colour that disagree in hue.
//! 5. Where the machine file declares the rotor's mark (`centrifuge.fiducial`), its place
//!    and look as the camera sees them: the radius and angle within [`MARK_REACH`] of the
//!    declared ones, and whether it is darker or lighter than the face, that make it stand
//!    out most from every other place a turn of the rotor could put it, over all the frames.
//!    The search stays near the declaration, so another feature of the rotor is never
//!    taken for the mark and the operator's bucket 1 stays bucket 1. A mark that stands out
//!    in too few frames is refused.

use std::collections::BTreeMap;

use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;

use super::detect::{
    chroma_point, hue_distance, mark_contrast, Detector, Measured, LOW_CONFIDENCE, MARK_CONTRAST,
};
use super::holes::{gray_of, Plane};
use super::{Context, Method, VisionError};
use crate::machine::{BenchLook, Fiducial, Machine, MarkLook, TaughtColor};
use crate::yamlspan::{Seg, YamlIndex};

/// Below this variance of the Laplacian (8-bit gray, over the rotor) a frame is too blurred
/// to teach a hole's edge.
pub const MIN_SHARPNESS: f64 = 12.0;

/// A frame whose rotor axis lies further than this fraction of the bucket circle's radius
/// from the others' median is set aside.
const AXIS_OUTLIER: f64 = 0.04;

/// Two taught colours closer than this in the chroma plane (8-bit units at a bright level
/// of 200) cannot be told apart, however pale.
const MIN_COLOR_GAP: f64 = 12.0;

/// Buckets taught with one colour may spread this much in hue (degrees) and no more.
const MAX_HUE_SPREAD: f64 = 25.0;

/// Which bucket of a frame a label names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BucketRef {
    /// By number, 1-based, as `labrun detect` numbers them.
    Number(usize),
    /// By a pixel inside its hole.
    Pixel([f64; 2]),
}

/// What an operator says a bucket of a frame holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// Index into the frames given to [`learn_bench`].
    pub frame: usize,
    /// `None`: every bucket of the frame.
    pub bucket: Option<BucketRef>,
    /// A colour labrun names (`clear` included), or `None` for an empty bucket.
    pub color: Option<&'static str>,
}

/// What [`learn_bench`] learned and from what.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFit {
    pub look: BenchLook,
    /// The frames it learned from.
    pub used: Vec<String>,
    /// The frames it set aside, each with the reason.
    pub rejected: Vec<(String, String)>,
    /// How many empty holes the radius came from, and their spread (px, standard deviation).
    pub radius_from: usize,
    pub radius_sd: f64,
    /// The spread of the frames' rotor axes (px, RMS distance from the median).
    pub axis_rms: f64,
    /// The rotor's mark as the frames show it, where the machine file declares one.
    pub mark: Option<MarkFit>,
}

/// What `learn_mark` learned of the rotor's mark.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkFit {
    /// The declared mark with its radius, angle and look as learned (its size as declared).
    pub fiducial: Fiducial,
    /// The frames it was looked for on, and how many of them it stood out in: by at least
    /// half of `MARK_CONTRAST` more than at any other place a turn of the rotor could put
    /// it.
    pub frames: usize,
    pub stood_out: usize,
    /// Its mean contrast against its surround, 8-bit gray levels.
    pub contrast: f64,
}

/// A mark stands out in at least this share of the frames, or it is refused.
const MARK_SEEN: f64 = 0.8;

/// How far from the declared mark its place is looked for: mm along the radius, degrees
/// around the axis (a mark measured by hand is off by less).
pub const MARK_REACH: [f64; 2] = [6.0, 25.0];

/// One frame the detector could read.
struct Reading {
    name: String,
    axis: Point2<f64>,
    measured: Vec<Measured>,
    centers: Vec<Point2<f64>>,
    confidence: Vec<f64>,
}

/// Learns this bench's look from `frames` (name and BGR image, already checked), with
/// `labels` naming what some of their buckets hold.
///
/// Errors: [`VisionError::Learn`] when no frame can teach the geometry (each frame's reason
/// is listed), and [`VisionError::Labels`] for labels that contradict each other or the
/// frame they name.
pub fn learn_bench(
    m: &Machine,
    frames: &[(String, Mat)],
    labels: &[Label],
) -> Result<BenchFit, VisionError> {
    let n = m.centrifuge.buckets as usize;
    let detector = Detector::searching(m);
    let mut rejected: Vec<(String, String)> = Vec::new();
    let mut readings: Vec<(usize, Reading)> = Vec::new();
    for (i, (name, img)) in frames.iter().enumerate() {
        match read_frame(m, &detector, name, img, n)? {
            Ok(r) => readings.push((i, r)),
            Err(why) => rejected.push((name.clone(), why)),
        }
    }
    let bad_label = |why: String| VisionError::Labels { why };
    for l in labels {
        let Some((name, _)) = frames.get(l.frame) else {
            return Err(bad_label(format!(
                "label for frame {} of {}",
                l.frame + 1,
                frames.len()
            )));
        };
        if let Some(BucketRef::Number(b)) = l.bucket {
            if b == 0 || b > n {
                return Err(bad_label(format!(
                    "{name}: bucket {b} does not exist; the rotor has {n} (numbered from 1, as `labrun detect` numbers them)"
                )));
            }
        }
    }

    // 2. The rotor axis.
    let rb = m.centrifuge.bucket_radius * detector_scale(m);
    if readings.is_empty() {
        return Err(VisionError::Learn {
            why: "no frame showed the rotor sharply with every hole located".into(),
            frames: rejected,
        });
    }
    let axis = if n == 1 {
        let pts: Vec<[f64; 2]> = readings
            .iter()
            .map(|(_, r)| [r.centers[0].x, r.centers[0].y])
            .collect();
        let fit = super::calibrate::register_rotor(&pts).map_err(|e| VisionError::Learn {
            why: format!(
                "a one-bucket rotor's axis is the circle through its hole at several angles: {e}"
            ),
            frames: rejected.clone(),
        })?;
        Point2::new(fit.center[0], fit.center[1])
    } else {
        median_point(readings.iter().map(|(_, r)| r.axis))
    };
    if n > 1 {
        readings.retain(|(_, r)| {
            let off = (r.axis - axis).norm();
            let keep = off <= AXIS_OUTLIER * rb;
            if !keep {
                rejected.push((
                    r.name.clone(),
                    format!(
                        "its rotor axis lies {off:.1} px from the other frames' (at most {:.1}): the camera was not at the capture pose, or the rotor was misread",
                        AXIS_OUTLIER * rb
                    ),
                ));
            }
            keep
        });
    }
    let axis_rms = (readings
        .iter()
        .map(|(_, r)| (r.axis - axis).norm_squared())
        .sum::<f64>()
        / readings.len().max(1) as f64)
        .sqrt();

    // Each label on the bucket it names, in a frame that was used.
    let mut said: BTreeMap<(usize, usize), Option<&'static str>> = BTreeMap::new();
    for l in labels {
        let name = &frames[l.frame].0;
        // A frame set aside (its reason is in `rejected`) teaches nothing, labels included.
        let Some((_, r)) = readings.iter().find(|(i, _)| *i == l.frame) else {
            continue;
        };
        let buckets: Vec<usize> = match l.bucket {
            None => (0..n).collect(),
            Some(BucketRef::Number(b)) => vec![b - 1],
            Some(BucketRef::Pixel(p)) => {
                let p = Point2::new(p[0], p[1]);
                let near = (0..n).find(|&k| (r.centers[k] - p).norm() <= r.measured[k].radius_px);
                match near {
                    Some(k) => vec![k],
                    None => {
                        return Err(bad_label(format!(
                            "{name}: no bucket hole at ({:.0}, {:.0}) px; the holes are at {}",
                            p.x,
                            p.y,
                            r.centers
                                .iter()
                                .map(|c| format!("({:.0}, {:.0})", c.x, c.y))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )))
                    }
                }
            }
        };
        for k in buckets {
            if let Some(before) = said.insert((l.frame, k), l.color) {
                if before != l.color {
                    return Err(bad_label(format!(
                        "{name}: bucket {} is labelled both {} and {}",
                        k + 1,
                        describe(before),
                        describe(l.color)
                    )));
                }
            }
        }
    }

    // 3. The hole's radius, from empty holes.
    let reading = |f: usize| readings.iter().find(|(i, _)| *i == f).map(|(_, r)| r);
    let mut radii: Vec<f64> = said
        .iter()
        .filter(|(_, c)| c.is_none())
        .filter_map(|(&(f, k), _)| reading(f).map(|r| r.measured[k].radius_px))
        .collect();
    if radii.is_empty() {
        radii = readings
            .iter()
            .flat_map(|(f, r)| {
                (0..n)
                    .filter(|&k| !said.contains_key(&(*f, k)))
                    .filter(|&k| !r.measured[k].occupied && r.confidence[k] >= LOW_CONFIDENCE)
                    .map(|k| r.measured[k].radius_px)
                    .collect::<Vec<_>>()
            })
            .collect();
    }
    if radii.is_empty() {
        return Err(VisionError::Learn {
            why: "no frame showed an empty hole, and a hole's size is measured on its own edge: give a frame of the empty rotor (`--empty FRAME`)".into(),
            frames: rejected,
        });
    }
    let hole_radius_px = median(&mut radii);
    let radius_sd = (radii
        .iter()
        .map(|r| (r - hole_radius_px).powi(2))
        .sum::<f64>()
        / radii.len() as f64)
        .sqrt();

    // 4. Colours, `clear` among them: each the mean of its buckets as points of the chroma
    //    plane.
    let mut taught: BTreeMap<&'static str, Vec<(String, Measured)>> = BTreeMap::new();
    for (&(f, k), &color) in &said {
        if let (Some(r), Some(c)) = (reading(f), color) {
            taught
                .entry(c)
                .or_default()
                .push((r.name.clone(), r.measured[k]));
        }
    }
    let mut colors = BTreeMap::new();
    for (name, samples) in &taught {
        let mean = samples
            .iter()
            .map(|(_, s)| chroma_point(s.hue, s.chroma))
            .sum::<Vector2<f64>>()
            / samples.len() as f64;
        let (hue, chroma) = (
            mean.y.atan2(mean.x).to_degrees().rem_euclid(360.0),
            mean.norm(),
        );
        if *name != "clear" {
            let (worst, far) = samples
                .iter()
                .map(|(f, s)| (f, hue_distance(s.hue, hue)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("a taught colour has samples");
            if far > MAX_HUE_SPREAD {
                return Err(bad_label(format!(
                    "the buckets taught `{name}` disagree: the one in {worst} is {far:.0}° of hue from the others' mean {hue:.0}° (a wrong label, or a different cap)"
                )));
            }
        }
        colors.insert(
            (*name).to_owned(),
            TaughtColor {
                hue: ((hue * 10.0).round() / 10.0) % 360.0,
                chroma: (chroma * 10.0).round() / 10.0,
                samples: samples.len() as u32,
            },
        );
    }
    // Colours the camera cannot tell apart under this light: too near in the chroma plane
    // for sensor noise and glare (a quarter of the more chromatic one's chroma, and at
    // least `MIN_COLOR_GAP`).
    let names: Vec<(&String, &TaughtColor)> = colors.iter().collect();
    for (i, (a, ca)) in names.iter().enumerate() {
        for (b, cb) in &names[i + 1..] {
            let gap = (chroma_point(ca.hue, ca.chroma) - chroma_point(cb.hue, cb.chroma)).norm();
            let need = (0.25 * ca.chroma.max(cb.chroma)).max(MIN_COLOR_GAP);
            if gap < need {
                return Err(bad_label(format!(
                    "`{a}` (hue {:.0}°, chroma {:.0}) and `{b}` (hue {:.0}°, chroma {:.0}) look alike on this bench: {gap:.0} apart in the chroma plane, at least {need:.0} needed, so the camera cannot tell these caps apart",
                    ca.hue, ca.chroma, cb.hue, cb.chroma
                )));
            }
        }
    }

    // 5. The rotor's mark.
    let mark = match m.centrifuge.fiducial {
        Some(declared) => {
            let seen: Vec<(&Mat, &Reading)> =
                readings.iter().map(|(i, r)| (&frames[*i].1, r)).collect();
            Some(
                learn_mark(m, &declared, &seen).map_err(|why| VisionError::Learn {
                    why,
                    frames: rejected.clone(),
                })?,
            )
        }
        None => None,
    };

    Ok(BenchFit {
        look: BenchLook {
            frames: readings.len() as u32,
            hole_radius_px: (hole_radius_px * 100.0).round() / 100.0,
            rotor_center_px: [
                (axis.x * 100.0).round() / 100.0,
                (axis.y * 100.0).round() / 100.0,
            ],
            colors,
        },
        used: readings.into_iter().map(|(_, r)| r.name).collect(),
        rejected,
        radius_from: radii.len(),
        radius_sd,
        axis_rms,
        mark,
    })
}

/// One frame as the mark is looked for in it: its gray plane's owner, its rotor axis, the
/// angle of its first located hole (rad) and its px per mm on the bucket circle.
struct MarkFrame {
    gray: Mat,
    axis: Point2<f64>,
    theta: f64,
    px_per_mm: f64,
}

/// Learns where `declared`, the machine file's mark, stands on the rotor and how it looks,
/// from frames the rotor was read in (each with its reading): see the module
/// documentation. `Err` says why the mark cannot be learned.
fn learn_mark(
    m: &Machine,
    declared: &Fiducial,
    frames: &[(&Mat, &Reading)],
) -> Result<MarkFit, String> {
    let c = &m.centrifuge;
    let n = c.buckets.max(1) as usize;
    let mut seen = Vec::with_capacity(frames.len());
    for (img, r) in frames {
        let gray = gray_of(img).map_err(|e| e.to_string())?;
        // The rotor's angle: the mean of each hole's angle less its place in the polygon.
        let dir: Vector2<f64> = r
            .centers
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = p - r.axis;
                let a = d.y.atan2(d.x) - std::f64::consts::TAU * i as f64 / n as f64;
                Vector2::new(a.cos(), a.sin())
            })
            .sum();
        let radius_px =
            r.centers.iter().map(|p| (p - r.axis).norm()).sum::<f64>() / r.centers.len() as f64;
        seen.push(MarkFrame {
            gray,
            axis: r.axis,
            theta: dir.y.atan2(dir.x),
            px_per_mm: radius_px / c.bucket_radius,
        });
    }
    let planes: Vec<Plane<'_>> = seen
        .iter()
        .map(|f| Plane::new(&f.gray))
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    let period = 360.0 / n as f64;
    // Each frame's contrast (dark positive) at radius `r` mm and angle `psi` degrees from its
    // first hole, at every turn of the rotor.
    let at = |k: usize, r: f64, psi: f64| -> Vec<f64> {
        let f = &seen[k];
        (0..n)
            .map(|turn| {
                let a = f.theta + (psi + period * turn as f64).to_radians();
                let p = f.axis + Vector2::new(a.cos(), a.sin()) * (r * f.px_per_mm);
                mark_contrast(&planes[k], p, declared.size * f.px_per_mm).unwrap_or(0.0)
            })
            .collect()
    };
    // How well a mark at (r, psi) of `look` stands out: the mean over the frames of its
    // contrast at the turn that shows it best less the best other turn's, its mean contrast
    // there, and how many frames it stands out in.
    let score = |r: f64, psi: f64, look: MarkLook| -> (f64, f64, usize) {
        let sign = if look == MarkLook::Dark { 1.0 } else { -1.0 };
        let (mut margin, mut contrast, mut out) = (0.0, 0.0, 0);
        for k in 0..seen.len() {
            let mut v: Vec<f64> = at(k, r, psi).into_iter().map(|x| sign * x).collect();
            v.sort_by(|a, b| b.total_cmp(a));
            let rival = v.get(1).copied().unwrap_or(0.0).max(0.0);
            margin += v[0] - rival;
            contrast += v[0];
            out += usize::from(v[0] - rival >= 0.5 * MARK_CONTRAST);
        }
        let frames = seen.len().max(1) as f64;
        (margin / frames, contrast / frames, out)
    };
    type Best = Option<(f64, f64, usize, f64, f64, MarkLook)>;
    let consider = |r: f64, psi: f64, best: &mut Best| {
        let f = Fiducial {
            radius: r,
            angle_deg: psi,
            ..*declared
        };
        if !(m.mark_on_face(&f) && m.mark_clear_of_buckets(&f)) {
            return;
        }
        for look in [MarkLook::Dark, MarkLook::Light] {
            let (margin, contrast, out) = score(r, psi, look);
            if best.as_ref().is_none_or(|b| margin > b.0) {
                *best = Some((margin, contrast, out, r, psi, look));
            }
        }
    };
    // Every mm and 2 degrees within reach of the declared place, then every 0.1 mm and 0.2
    // degrees around the best.
    let mut best: Best = None;
    // Within less than half a turn, so that a turn of the rotor cannot alias the angle.
    let [dr, da] = [MARK_REACH[0], MARK_REACH[1].min(0.45 * period)];
    for i in -(dr as i32)..=(dr as i32) {
        for j in -(da as i32 / 2)..=(da as i32 / 2) {
            let r = declared.radius + i as f64;
            consider(r, declared.angle_deg + 2.0 * j as f64, &mut best);
        }
    }
    let Some((_, _, _, r0, a0, _)) = best else {
        return Err(format!(
            "centrifuge.fiducial: a mark of {} mm fits nowhere on the rotor's face within {dr} mm and {da} degrees of where the machine file puts it",
            declared.size
        ));
    };
    for i in -10..=10 {
        for j in -10..=10 {
            consider(r0 + 0.1 * i as f64, a0 + 0.2 * j as f64, &mut best);
        }
    }
    let (_, contrast, stood_out, r, angle, look) = best.expect("a place was found above");
    if (stood_out as f64) < MARK_SEEN * seen.len() as f64 {
        return Err(format!(
            "centrifuge.fiducial: no mark of {} mm stands out within {dr} mm and {da} degrees of where the machine file puts it, in enough frames (at best in {stood_out} of {}, at a mean contrast of {contrast:.0} gray levels; {:.0} % of the frames needed): check its place, its size and that it is in view, or remove it from the machine file",
            declared.size,
            seen.len(),
            100.0 * MARK_SEEN
        ));
    }
    Ok(MarkFit {
        fiducial: Fiducial {
            radius: (r * 10.0).round() / 10.0,
            angle_deg: (angle * 10.0).round() / 10.0,
            size: declared.size,
            look,
        },
        frames: seen.len(),
        stood_out,
        contrast,
    })
}

fn describe(c: Option<&str>) -> String {
    c.map_or("empty".into(), |c| format!("`{c}`"))
}

/// px per mm at the capture pose.
fn detector_scale(m: &Machine) -> f64 {
    super::camera::PlaneCamera::at_capture(m).scale()
}

/// Reads one frame for learning, or says why it cannot teach anything.
fn read_frame(
    m: &Machine,
    detector: &Detector<'_>,
    name: &str,
    img: &Mat,
    n: usize,
) -> Result<Result<Reading, String>, VisionError> {
    let sharp = sharpness(m, img)?;
    if sharp < MIN_SHARPNESS {
        return Ok(Err(format!(
            "blurred: the variance of its Laplacian over the rotor is {sharp:.1}, below {MIN_SHARPNESS} (focus the camera, or let the gantry settle before capturing)"
        )));
    }
    let (d, measured) = detector.measure(img, name)?;
    let Some(axis) = d.rotor_center_px else {
        return Ok(Err(
            "the rotor is not in view: no bucket holes on a circle of the machine's bucket radius near where the machine file puts the rotor".into(),
        ));
    };
    if d.method != Method::Holes {
        return Ok(Err(
            "its holes could not be fitted as one rotor: the rotor is not in view, or not at the machine file's bucket radius".into(),
        ));
    }
    let located: Vec<Measured> = measured.iter().flatten().copied().collect();
    if located.len() < n || d.buckets.len() < n {
        return Ok(Err(format!(
            "only {} of its {n} holes were located by their own edges",
            located.len()
        )));
    }
    Ok(Ok(Reading {
        name: name.to_owned(),
        axis: Point2::new(axis[0], axis[1]),
        centers: d
            .buckets
            .iter()
            .map(|b| Point2::new(b.center_px[0], b.center_px[1]))
            .collect(),
        confidence: d.buckets.iter().map(|b| b.confidence).collect(),
        measured: located,
    }))
}

/// Variance of the Laplacian of the gray frame over the square that holds the rotor.
pub fn sharpness(m: &Machine, img: &Mat) -> Result<f64, VisionError> {
    let cam = super::camera::PlaneCamera::at_capture(m);
    let c = cam.to_px(Point2::new(m.centrifuge.center[0], m.centrifuge.center[1]));
    let reach = (m.centrifuge.bucket_radius + 2.0 * m.centrifuge.hole_radius) * cam.scale();
    let (w, h) = (img.cols(), img.rows());
    let x0 = ((c.x - reach).floor() as i32).clamp(0, w - 1);
    let y0 = ((c.y - reach).floor() as i32).clamp(0, h - 1);
    let x1 = ((c.x + reach).ceil() as i32).clamp(x0 + 1, w);
    let y1 = ((c.y + reach).ceil() as i32).clamp(y0 + 1, h);
    let roi = Mat::roi(img, core::Rect::new(x0, y0, x1 - x0, y1 - y0)).during("cropping")?;
    let mut gray = Mat::default();
    imgproc::cvt_color(&roi, &mut gray, imgproc::COLOR_BGR2GRAY, 0).during("converting to gray")?;
    let mut lap = Mat::default();
    imgproc::laplacian(
        &gray,
        &mut lap,
        core::CV_64F,
        1,
        1.0,
        0.0,
        core::BORDER_DEFAULT,
    )
    .during("Laplacian")?;
    let (mut mean, mut sd) = (Mat::default(), Mat::default());
    core::mean_std_dev(&lap, &mut mean, &mut sd, &core::no_array()).during("Laplacian variance")?;
    let s = *sd.at::<f64>(0).during("Laplacian variance")?;
    Ok(s * s)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

fn median_point(points: impl Iterator<Item = Point2<f64>>) -> Point2<f64> {
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = points.map(|p| (p.x, p.y)).unzip();
    Point2::new(median(&mut xs), median(&mut ys))
}

// ---------------------------------------------------------------------------------------
// Writing into a machine file
// ---------------------------------------------------------------------------------------

/// Returns `machine_yaml` with `vision.bench` set to `look`: the section is replaced whole
/// where it stands, or added at the end of `vision` (and `vision` at the end of the file
/// when there is none). Every other byte is unchanged; the result must load and give back
/// `look`.
///
/// Errors ([`VisionError::MachineEdit`]): `vision` or `vision.bench` in flow style, or a
/// result that does not load or reads back differently.
pub fn write_bench(machine_yaml: &str, look: &BenchLook) -> Result<String, VisionError> {
    let bad = |why: &str| VisionError::MachineEdit {
        field: "vision.bench".into(),
        why: why.into(),
    };
    let idx = YamlIndex::new(machine_yaml);
    let lines = line_starts(machine_yaml);
    let line_of = |at: usize| lines.partition_point(|&s| s <= at) - 1;
    let vision = idx.span(&[Seg::Key("vision")]);
    let has_vision = machine_yaml.get(vision.start..vision.end) == Some("vision");
    let out = if !has_vision {
        let mut out = machine_yaml.to_owned();
        if !out.is_empty() && !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str("\nvision:\n");
        out.push_str(&bench_block(look, 2));
        out
    } else {
        let vl = line_of(vision.start);
        let v_indent = indent(line_text(machine_yaml, &lines, vl));
        let after_key = line_text(machine_yaml, &lines, vl)
            .split_once(':')
            .map_or("", |(_, rest)| rest);
        if !super::calibrate::strip_comment(after_key).is_empty() {
            return Err(bad(
                "`vision` is written in flow style; write it as a block",
            ));
        }
        let end = block_end(machine_yaml, &lines, vl, v_indent);
        let child = (vl + 1..end)
            .map(|l| line_text(machine_yaml, &lines, l))
            .find(|t| !t.trim().is_empty() && !t.trim_start().starts_with('#'))
            .map_or(v_indent + 2, indent);
        let bench = idx.span(&[Seg::Key("vision"), Seg::Key("bench")]);
        let has_bench = machine_yaml.get(bench.start..bench.end) == Some("bench");
        let (from, to) = if has_bench {
            let bl = line_of(bench.start);
            let b_indent = indent(line_text(machine_yaml, &lines, bl));
            (
                lines[bl],
                offset_of(
                    machine_yaml,
                    &lines,
                    block_end(machine_yaml, &lines, bl, b_indent),
                ),
            )
        } else {
            // After the last line of `vision`'s block that is not blank or a comment.
            let last = (vl..end)
                .rev()
                .find(|&l| {
                    let t = line_text(machine_yaml, &lines, l).trim();
                    !t.is_empty() && !t.starts_with('#')
                })
                .unwrap_or(vl);
            let at = offset_of(machine_yaml, &lines, last + 1);
            (at, at)
        };
        let mut out = String::with_capacity(machine_yaml.len() + 512);
        out.push_str(&machine_yaml[..from]);
        if !out.is_empty() && !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str(&bench_block(look, child));
        out.push_str(&machine_yaml[to..]);
        out
    };
    let m = super::calibrate::loads(&out, "vision.bench")?;
    if m.vision.bench.as_ref() != Some(look) {
        return Err(bad(
            "the edited file does not read back with what was learned (a duplicate key or an anchor?)",
        ));
    }
    Ok(out)
}

/// The `bench:` section, at `indent` spaces.
fn bench_block(look: &BenchLook, indent: usize) -> String {
    let p = " ".repeat(indent);
    let q = " ".repeat(indent + 2);
    let mut s = format!(
        "{p}bench:                      # learned by `labrun calibrate vision` from {} frames; run it again rather than edit\n",
        look.frames
    );
    s += &format!("{q}frames: {}\n", look.frames);
    s += &format!("{q}hole_radius_px: {}\n", look.hole_radius_px);
    s += &format!(
        "{q}rotor_center_px: [{}, {}]\n",
        look.rotor_center_px[0], look.rotor_center_px[1]
    );
    if !look.colors.is_empty() {
        s += &format!("{q}colors:                   # cap hue (degrees) and chroma under this bench's light\n");
        for (name, c) in &look.colors {
            s += &format!(
                "{q}  {name}: {{hue: {}, chroma: {}, samples: {}}}\n",
                c.hue, c.chroma, c.samples
            );
        }
    }
    s
}

fn line_starts(text: &str) -> Vec<usize> {
    std::iter::once(0)
        .chain(text.match_indices('\n').map(|(i, _)| i + 1))
        .filter(|&i| i <= text.len())
        .collect()
}

fn line_text<'t>(text: &'t str, lines: &[usize], l: usize) -> &'t str {
    let start = lines.get(l).copied().unwrap_or(text.len());
    let end = lines.get(l + 1).copied().unwrap_or(text.len());
    text[start..end].trim_end_matches(['\n', '\r'])
}

fn offset_of(text: &str, lines: &[usize], l: usize) -> usize {
    lines.get(l).copied().unwrap_or(text.len())
}

fn indent(line: &str) -> usize {
    line.len() - line.trim_start_matches(' ').len()
}

/// The line after the block that the key on line `l` (indented `at`) opens: the first
/// later line that is neither blank, a comment, nor indented deeper.
fn block_end(text: &str, lines: &[usize], l: usize, at: usize) -> usize {
    let mut end = l + 1;
    let mut k = l + 1;
    while k < lines.len() {
        let t = line_text(text, lines, k);
        if t.trim().is_empty() || t.trim_start().starts_with('#') {
            k += 1;
            continue;
        }
        if indent(t) <= at {
            break;
        }
        k += 1;
        end = k;
    }
    end
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn look() -> BenchLook {
        let mut colors = BTreeMap::new();
        colors.insert(
            "blue".to_owned(),
            TaughtColor {
                hue: 214.5,
                chroma: 120.0,
                samples: 2,
            },
        );
        BenchLook {
            frames: 5,
            hole_radius_px: 32.75,
            rotor_center_px: [601.25, 383.5],
            colors,
        }
    }

    fn benchtop() -> &'static str {
        builtin("benchtop").unwrap()
    }

    #[test]
    fn the_section_is_added_at_the_end_of_vision_and_nothing_else_changes() {
        let out = write_bench(benchtop(), &look()).unwrap();
        let added: Vec<&str> = out
            .lines()
            .filter(|l| !benchtop().lines().any(|b| b == *l))
            .collect();
        assert_eq!(added.len(), 6, "{added:#?}");
        assert!(added[0].starts_with("  bench:"));
        assert!(out.contains("preset: default             # or `paper`: the prototype's pipeline and parameters\n  bench:"));
        let m = load_machine(&out).unwrap();
        assert_eq!(m.vision.bench, Some(look()));
        assert_eq!(
            m.vision.preset,
            load_machine(benchtop()).unwrap().vision.preset
        );
    }

    #[test]
    fn a_second_lesson_replaces_the_first_in_place() {
        let once = write_bench(benchtop(), &look()).unwrap();
        let mut other = look();
        other.hole_radius_px = 30.5;
        other.colors.clear();
        let twice = write_bench(&once, &other).unwrap();
        assert_eq!(twice.matches("\n  bench:").count(), 1, "{twice}");
        assert!(!twice.contains("colors:"), "{twice}");
        assert_eq!(load_machine(&twice).unwrap().vision.bench, Some(other));
        // Back again: the same text as the first time.
        assert_eq!(write_bench(&twice, &look()).unwrap(), once);
    }

    #[test]
    fn a_file_without_vision_gets_one_and_flow_style_is_refused() {
        let without: String = {
            let mut skip = false;
            benchtop()
                .lines()
                .filter(|l| {
                    if l.starts_with("vision:") {
                        skip = true;
                        return false;
                    }
                    if skip && !l.starts_with(' ') && !l.is_empty() {
                        skip = false;
                    }
                    !skip
                })
                .map(|l| format!("{l}\n"))
                .collect()
        };
        assert!(!without.contains("vision:"));
        let out = write_bench(&without, &look()).unwrap();
        assert_eq!(load_machine(&out).unwrap().vision.bench, Some(look()));

        let flow = benchtop().replace(
            "vision:\n  preset: default             # or `paper`: the prototype's pipeline and parameters",
            "vision: {preset: default}",
        );
        assert!(flow.contains("vision: {preset: default}"));
        match write_bench(&flow, &look()) {
            Err(VisionError::MachineEdit { why, .. }) => {
                assert!(why.contains("flow style"), "{why}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_learned_section_that_makes_no_sense_does_not_load() {
        let mut bad = look();
        bad.rotor_center_px = [2000.0, 100.0];
        assert!(write_bench(benchtop(), &bad).is_err());
        let mut bad = look();
        bad.colors.insert(
            "magenta".into(),
            TaughtColor {
                hue: 300.0,
                chroma: 90.0,
                samples: 1,
            },
        );
        assert!(write_bench(benchtop(), &bad).is_err());
    }
}
