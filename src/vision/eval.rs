//! Accuracy over a rendered set: every frame's detection against its ground truth.

use std::path::{Path, PathBuf};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use super::camera::{Lens, PlaneCamera, PlaneMap};
use super::detect::{angle_radius_to_gantry, load_image, Detector, LOW_CONFIDENCE};
use super::{Detection, Method, VisionError};
use crate::machine::{Machine, Preset};

/// A frame's ground truth as any scene family writes it (labrun's renderer, the varied
/// renderer, the path-traced set): the rotor centre, the buckets in index order, and the
/// rotor angle, at the top level or inside `scene`.
#[derive(Debug, Clone, Deserialize)]
pub struct FrameTruth {
    #[serde(default)]
    pub family: Option<String>,
    pub rotor_center_px: [f64; 2],
    pub buckets: Vec<TruthBucket>,
    #[serde(default)]
    pub rotor_deg: Option<f64>,
    #[serde(default)]
    scene: Option<SceneAngle>,
}

#[derive(Debug, Clone, Deserialize)]
struct SceneAngle {
    #[serde(default)]
    rotor_deg: Option<f64>,
}

/// One bucket as it truly is in the frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthBucket {
    /// The bucket centre projected through the true camera pose.
    pub center_px: [f64; 2],
    /// The hole's radius, px.
    pub radius_px: f64,
    pub occupied: bool,
    pub color: Option<String>,
}

impl FrameTruth {
    /// The truth of a frame a renderer drew: its family, rotor centre, buckets in index
    /// order, and rotor angle.
    pub fn new(
        family: &str,
        rotor_center_px: [f64; 2],
        buckets: Vec<TruthBucket>,
        rotor_deg: f64,
    ) -> Self {
        FrameTruth {
            family: Some(family.to_owned()),
            rotor_center_px,
            buckets,
            rotor_deg: Some(rotor_deg),
            scene: None,
        }
    }

    /// The rotor angle, degrees, where the truth gives it.
    pub fn rotor_deg(&self) -> Option<f64> {
        self.rotor_deg
            .or_else(|| self.scene.as_ref().and_then(|s| s.rotor_deg))
    }
}

/// Confidence bins of the reliability table: [0, 0.1), [0.1, 0.2), …, [0.9, 1].
pub const RELIABILITY_BINS: usize = 10;

/// How one frame went.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FrameResult {
    pub image: String,
    pub no_rotor: bool,
    pub spurious: usize,
    pub missed: usize,
    pub false_empty: usize,
    pub false_occupied: usize,
    pub wrong_color: usize,
    /// A wrong reading that the detector itself flagged as low-confidence.
    pub flagged_wrong: usize,
    /// Buckets flagged low-confidence (right or wrong).
    pub low_confidence: usize,
    /// A wrong reading given with a confidence of at least [`LOW_CONFIDENCE`]: what a run
    /// would act on.
    pub confident_wrong: usize,
    /// A bucket given with a confidence of at least [`LOW_CONFIDENCE`] whose reported gantry
    /// position is further from the truth than the removal tolerance
    /// ([`crate::machine::GRIP_TOLERANCE_MM`]): a run would reach for it and miss.
    pub confident_misplaced: usize,
    /// Each matched bucket's confidence, and whether its reading was right.
    pub readings: Vec<(f64, bool)>,
    pub method: Option<Method>,
    pub center_errors_px: Vec<f64>,
    /// Gantry-frame error of each found bucket, mm, by pixel-to-gantry method: the reported
    /// one (angle from the refitted rotor centre), the paper's (angle from the rotor centre
    /// the nominal camera pose gives), and the calibrated plane homography.
    pub gantry_errors_mm: [Vec<f64>; 3],
    pub elapsed_ms: f64,
    /// What went wrong, a line each, as [`FrameFailure::problems`] lists it.
    pub problems: Vec<String>,
}

impl FrameResult {
    /// Every bucket found, none invented, every occupancy and colour right.
    pub fn all_right(&self) -> bool {
        !self.no_rotor
            && self.spurious
                + self.missed
                + self.false_empty
                + self.false_occupied
                + self.wrong_color
                == 0
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Quantiles {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

fn quantiles(mut v: Vec<f64>) -> Quantiles {
    if v.is_empty() {
        return Quantiles {
            p50: 0.0,
            p95: 0.0,
            max: 0.0,
        };
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Quantiles {
        p50: q(0.5),
        p95: q(0.95),
        max: v[v.len() - 1],
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct GantryErrors {
    pub reported: Quantiles,
    pub angle_from_nominal_centre: Quantiles,
    pub plane_homography: Quantiles,
}

/// The figures of one preset over one set.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub preset: Preset,
    /// The scene family: the truth files' `family`, or the folder's name.
    pub family: String,
    pub frames: usize,
    pub all_right: usize,
    pub all_right_rate: f64,
    pub frames_with_spurious: usize,
    pub frames_with_missed: usize,
    pub frames_no_rotor: usize,
    pub spurious_buckets: usize,
    pub missed_buckets: usize,
    pub false_empty: usize,
    pub false_occupied: usize,
    pub wrong_color: usize,
    /// Wrong readings the detector flagged as low-confidence (it said so rather than guess).
    pub flagged_wrong: usize,
    pub low_confidence_buckets: usize,
    /// Wrong readings (and invented buckets) given with a confidence of at least
    /// [`LOW_CONFIDENCE`]: what a run would have acted on. It must be 0.
    pub confidently_wrong: usize,
    /// Buckets a run would act on and reach for more than the removal tolerance off. It must
    /// be 0.
    pub confidently_misplaced: usize,
    /// Confidence against accuracy, in [`RELIABILITY_BINS`] bins.
    pub reliability: Vec<ReliabilityBin>,
    /// How many frames each path of the pipeline answered.
    pub methods: Vec<(Method, usize)>,
    pub center_error_px: Quantiles,
    /// Gantry error, mm: as reported, by the paper's angle-from-nominal-centre method, and by
    /// the plane homography calibrated at the nominal capture pose.
    pub gantry_error_mm: GantryErrors,
    pub elapsed_ms: Quantiles,
    /// The frames that were not all right, for a look: every one a run would have acted on
    /// wrongly (a confident error), then the others, up to [`MAX_FAILURES`] in all.
    pub failures: Vec<FrameFailure>,
}

/// How many failed frames a report lists.
pub const MAX_FAILURES: usize = 50;

/// A frame that was not all right.
#[derive(Debug, Clone, Serialize)]
pub struct FrameFailure {
    pub image: String,
    /// Whether a run would have acted on something wrong here: a wrong reading or an
    /// invented bucket at a confidence of at least [`LOW_CONFIDENCE`], or a bucket reached
    /// for more than the removal tolerance off.
    pub confident: bool,
    /// Each bucket that went wrong, numbered from 1 as the machine file numbers them
    /// ("bucket 2: red read as empty at 0.91"), or "no rotor found".
    pub problems: Vec<String>,
}

/// A bucket's contents as a failure line names them: its colour, "a tube" with none, or
/// "empty".
fn contents(occupied: bool, color: &Option<String>) -> String {
    match (occupied, color) {
        (false, _) => "empty".into(),
        (true, Some(c)) => c.clone(),
        (true, None) => "a tube".into(),
    }
}

/// Compares a detection with its ground truth.
pub fn score(d: &Detection, t: &FrameTruth, hole_px: f64) -> FrameResult {
    let mut r = FrameResult {
        image: d.image.clone(),
        elapsed_ms: d.elapsed_ms,
        method: Some(d.method),
        ..Default::default()
    };
    if d.rotor_center_px.is_none() {
        r.no_rotor = true;
        r.missed = t.buckets.len();
        r.problems.push("no rotor found".into());
        return r;
    }
    let matches = match_buckets(d, t, hole_px);
    for (k, (tb, m)) in t.buckets.iter().zip(&matches).enumerate() {
        match *m {
            Some((i, dist)) => {
                let b = &d.buckets[i];
                r.center_errors_px.push(dist);
                let wrong = match (tb.occupied, b.occupied) {
                    (true, false) => {
                        r.false_empty += 1;
                        true
                    }
                    (false, true) => {
                        r.false_occupied += 1;
                        true
                    }
                    (true, true) if tb.color != b.color => {
                        r.wrong_color += 1;
                        true
                    }
                    _ => false,
                };
                r.readings.push((b.confidence, !wrong));
                if b.confidence < LOW_CONFIDENCE {
                    r.low_confidence += 1;
                    if wrong {
                        r.flagged_wrong += 1;
                    }
                } else if wrong {
                    r.confident_wrong += 1;
                }
                if wrong {
                    r.problems.push(format!(
                        "bucket {}: {} read as {} at {:.2}{}",
                        k + 1,
                        contents(tb.occupied, &tb.color),
                        contents(b.occupied, &b.color),
                        b.confidence,
                        if b.confidence < LOW_CONFIDENCE {
                            " (flagged)"
                        } else {
                            ""
                        }
                    ));
                }
            }
            _ => {
                r.missed += 1;
                r.problems.push(format!("bucket {}: missed", k + 1));
            }
        }
    }
    r.spurious = d.buckets.len() - matches.iter().flatten().count();
    // An invented bucket is wrong too, and confidently so unless flagged.
    for (i, b) in d.buckets.iter().enumerate() {
        if !matches.iter().flatten().any(|(j, _)| *j == i) {
            r.readings.push((b.confidence, false));
            if b.confidence >= LOW_CONFIDENCE {
                r.confident_wrong += 1;
            }
            r.problems.push(format!(
                "a bucket invented at ({:.0}, {:.0}) px at {:.2}",
                b.center_px[0], b.center_px[1], b.confidence
            ));
        }
    }
    r
}

/// Pairs each true bucket with the nearest unclaimed detection within half a hole radius
/// (at least 6 px): its index and distance, or `None` when it was missed.
pub fn match_buckets(d: &Detection, t: &FrameTruth, hole_px: f64) -> Vec<Option<(usize, f64)>> {
    let tol = (0.5 * hole_px).max(6.0);
    let mut used = vec![false; d.buckets.len()];
    t.buckets
        .iter()
        .map(|tb| {
            let tp = Point2::new(tb.center_px[0], tb.center_px[1]);
            let best = d
                .buckets
                .iter()
                .enumerate()
                .filter(|(i, _)| !used[*i])
                .map(|(i, b)| (i, (Point2::new(b.center_px[0], b.center_px[1]) - tp).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, dist)| *dist <= tol);
            if let Some((i, _)) = best {
                used[i] = true;
            }
            best
        })
        .collect()
}

/// The frames of a set: `*.png`, `*.jpg` or `*.jpeg` with a `*.json` truth beside each.
pub fn frames(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>, VisionError> {
    let entries = std::fs::read_dir(dir).map_err(|e| VisionError::Unreadable {
        path: dir.display().to_string(),
        why: e.to_string(),
    })?;
    let mut v: Vec<(PathBuf, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .map(|p| {
            let j = p.with_extension("json");
            (p, j)
        })
        .filter(|(_, j)| j.exists())
        .collect();
    v.sort();
    Ok(v)
}

/// Runs a preset over every frame of a rendered set.
pub fn evaluate(m: &Machine, preset: Preset, dir: &Path) -> Result<Report, VisionError> {
    let detector = Detector::new(m, preset);
    let hole_px = m.centrifuge.hole_radius * m.camera.fx / m.camera.capture_height;
    let plane = calibrated_plane(m)?;
    let mut results = Vec::new();
    let mut family: Option<String> = None;
    for (png, json) in frames(dir)? {
        let name = png.display().to_string();
        let text = std::fs::read_to_string(&json).map_err(|e| VisionError::Unreadable {
            path: json.display().to_string(),
            why: e.to_string(),
        })?;
        let truth: FrameTruth =
            serde_json::from_str(&text).map_err(|e| VisionError::Unreadable {
                path: json.display().to_string(),
                why: e.to_string(),
            })?;
        let img = load_image(&name, m)?;
        let d = detector.detect(&img, &name)?;
        let mut r = score(&d, &truth, hole_px);
        let misplaced;
        (r.gantry_errors_mm, misplaced) = gantry_errors(m, &d, &truth, &plane, hole_px);
        r.confident_misplaced = misplaced.len();
        r.problems.extend(misplaced);
        if family.is_none() {
            family = truth.family.clone();
        }
        results.push(r);
    }
    let family = family.unwrap_or_else(|| {
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    Ok(summarize(preset, family, results))
}

/// The plane homography as a calibration at the bucket height would give it: fitted to a
/// 9x6 grid of 10 mm squares on the bucket plane, imaged at the nominal capture pose.
pub fn calibrated_plane(m: &Machine) -> Result<PlaneMap, VisionError> {
    let cam = PlaneCamera::at_capture(m);
    let c = m.centrifuge.center;
    let pairs: Vec<(Point2<f64>, Point2<f64>)> = (0..9)
        .flat_map(|i| {
            (0..6).map(move |j| {
                Point2::new(c[0] - 40.0 + 10.0 * i as f64, c[1] - 25.0 + 10.0 * j as f64)
            })
        })
        .map(|w| (cam.to_px(w), w))
        .collect();
    PlaneMap::fit(Lens::of(m), &pairs)
        .map(|(map, _)| map)
        .ok_or(VisionError::OpenCv {
            during: "fitting the plane homography",
            message: "degenerate calibration grid".into(),
        })
}

/// Gantry errors of the matched buckets, by the three methods (see [`FrameResult`]), and
/// how many of them a run would act on and reach for further off than the removal
/// tolerance.
/// Each found bucket's gantry error by the three methods, and a line for each bucket a run
/// would reach for more than the removal tolerance off.
fn gantry_errors(
    m: &Machine,
    d: &Detection,
    t: &FrameTruth,
    plane: &PlaneMap,
    hole_px: f64,
) -> ([Vec<f64>; 3], Vec<String>) {
    let mut out: [Vec<f64>; 3] = Default::default();
    let mut misplaced = Vec::new();
    let nominal = PlaneCamera::at_capture(m)
        .to_px(Point2::new(m.centrifuge.center[0], m.centrifuge.center[1]));
    let Some(rotor_deg) = t.rotor_deg() else {
        return (out, misplaced);
    };
    for (i, found) in match_buckets(d, t, hole_px).into_iter().enumerate() {
        let Some((j, _)) = found else { continue };
        let b = &d.buckets[j];
        let truth = m.bucket_xy(i, rotor_deg);
        let px = Point2::new(b.center_px[0], b.center_px[1]);
        let err = |g: [f64; 2]| (Point2::new(g[0], g[1]) - truth).norm();
        let reported = err(b.gantry_mm);
        if b.confidence >= LOW_CONFIDENCE && reported > crate::machine::GRIP_TOLERANCE_MM {
            misplaced.push(format!(
                "bucket {}: {reported:.2} mm off at {:.2}",
                i + 1,
                b.confidence
            ));
        }
        out[0].push(reported);
        out[1].push(err(angle_radius_to_gantry(m, nominal, px)));
        let p = plane.to_plane(px);
        out[2].push(err([p.x, p.y]));
    }
    (out, misplaced)
}

/// One bin of the reliability table.
#[derive(Debug, Clone, Serialize)]
pub struct ReliabilityBin {
    /// The bin's confidence range, [lo, hi).
    pub confidence: [f64; 2],
    pub buckets: usize,
    pub right: usize,
    /// `right / buckets`; 0 for an empty bin.
    pub accuracy: f64,
}

fn reliability(results: &[FrameResult]) -> Vec<ReliabilityBin> {
    let mut bins: Vec<ReliabilityBin> = (0..RELIABILITY_BINS)
        .map(|k| ReliabilityBin {
            confidence: [
                k as f64 / RELIABILITY_BINS as f64,
                (k + 1) as f64 / RELIABILITY_BINS as f64,
            ],
            buckets: 0,
            right: 0,
            accuracy: 0.0,
        })
        .collect();
    for (c, right) in results.iter().flat_map(|r| r.readings.iter()) {
        let k = ((c.clamp(0.0, 1.0) * RELIABILITY_BINS as f64) as usize).min(RELIABILITY_BINS - 1);
        bins[k].buckets += 1;
        bins[k].right += usize::from(*right);
    }
    for b in &mut bins {
        b.accuracy = if b.buckets == 0 {
            0.0
        } else {
            b.right as f64 / b.buckets as f64
        };
    }
    bins
}

fn summarize(preset: Preset, family: String, results: Vec<FrameResult>) -> Report {
    let frames = results.len();
    let mut methods: Vec<(Method, usize)> = Vec::new();
    for m in results.iter().filter_map(|r| r.method) {
        match methods.iter_mut().find(|(k, _)| *k == m) {
            Some((_, n)) => *n += 1,
            None => methods.push((m, 1)),
        }
    }
    let all_right = results.iter().filter(|r| r.all_right()).count();
    let sum = |f: fn(&FrameResult) -> usize| results.iter().map(f).sum::<usize>();
    Report {
        preset,
        family,
        frames,
        all_right,
        all_right_rate: if frames == 0 {
            0.0
        } else {
            all_right as f64 / frames as f64
        },
        frames_with_spurious: results.iter().filter(|r| r.spurious > 0).count(),
        frames_with_missed: results
            .iter()
            .filter(|r| r.missed > 0 && !r.no_rotor)
            .count(),
        frames_no_rotor: results.iter().filter(|r| r.no_rotor).count(),
        spurious_buckets: sum(|r| r.spurious),
        missed_buckets: sum(|r| r.missed),
        false_empty: sum(|r| r.false_empty),
        false_occupied: sum(|r| r.false_occupied),
        wrong_color: sum(|r| r.wrong_color),
        flagged_wrong: sum(|r| r.flagged_wrong),
        low_confidence_buckets: sum(|r| r.low_confidence),
        confidently_wrong: sum(|r| r.confident_wrong),
        confidently_misplaced: sum(|r| r.confident_misplaced),
        reliability: reliability(&results),
        methods,
        center_error_px: quantiles(
            results
                .iter()
                .flat_map(|r| r.center_errors_px.iter().copied())
                .collect(),
        ),
        gantry_error_mm: GantryErrors {
            reported: quantiles(
                results
                    .iter()
                    .flat_map(|r| r.gantry_errors_mm[0].iter().copied())
                    .collect(),
            ),
            angle_from_nominal_centre: quantiles(
                results
                    .iter()
                    .flat_map(|r| r.gantry_errors_mm[1].iter().copied())
                    .collect(),
            ),
            plane_homography: quantiles(
                results
                    .iter()
                    .flat_map(|r| r.gantry_errors_mm[2].iter().copied())
                    .collect(),
            ),
        },
        elapsed_ms: quantiles(results.iter().map(|r| r.elapsed_ms).collect()),
        failures: failures(&results),
    }
}

/// The frames to list: every confident error first, then the other failures, in the
/// frames' order within each, up to [`MAX_FAILURES`].
fn failures(results: &[FrameResult]) -> Vec<FrameFailure> {
    let mut list: Vec<FrameFailure> = results
        .iter()
        .filter(|r| !r.all_right() || r.confident_misplaced > 0)
        .map(|r| FrameFailure {
            image: r.image.clone(),
            confident: r.confident_wrong + r.confident_misplaced > 0,
            problems: r.problems.clone(),
        })
        .collect();
    list.sort_by_key(|f| !f.confident);
    list.truncate(MAX_FAILURES);
    list
}

impl Report {
    pub fn render_text(&self) -> String {
        let pct = |n: usize| {
            if self.frames == 0 {
                0.0
            } else {
                100.0 * n as f64 / self.frames as f64
            }
        };
        format!(
            "{} preset {:?}: {} frames\n  all buckets and occupancies right: {} ({:.2}%)\n  frames with a spurious bucket: {} ({:.2}%), with a missed bucket: {}, no rotor found: {}\n  occupancy: {} occupied read as empty, {} empty read as occupied; wrong colour: {}\n  low-confidence buckets: {} (of which wrong: {}); confidently wrong: {}; confidently misplaced (over {} mm off): {}\n  centre error px: p50 {:.2}, p95 {:.2}, max {:.2}\n  gantry error mm (p50 / p95 / max): reported {:.3} / {:.3} / {:.3}; paper's angle from the nominal centre {:.3} / {:.3} / {:.3}; plane homography {:.3} / {:.3} / {:.3}\n  analysis ms per frame: p50 {:.2}, p95 {:.2}, max {:.2}\n",
            self.family,
            self.preset,
            self.frames,
            self.all_right,
            100.0 * self.all_right_rate,
            self.frames_with_spurious,
            pct(self.frames_with_spurious),
            self.frames_with_missed,
            self.frames_no_rotor,
            self.false_empty,
            self.false_occupied,
            self.wrong_color,
            self.low_confidence_buckets,
            self.flagged_wrong,
            self.confidently_wrong,
            crate::machine::GRIP_TOLERANCE_MM,
            self.confidently_misplaced,
            self.center_error_px.p50,
            self.center_error_px.p95,
            self.center_error_px.max,
            self.gantry_error_mm.reported.p50,
            self.gantry_error_mm.reported.p95,
            self.gantry_error_mm.reported.max,
            self.gantry_error_mm.angle_from_nominal_centre.p50,
            self.gantry_error_mm.angle_from_nominal_centre.p95,
            self.gantry_error_mm.angle_from_nominal_centre.max,
            self.gantry_error_mm.plane_homography.p50,
            self.gantry_error_mm.plane_homography.p95,
            self.gantry_error_mm.plane_homography.max,
            self.elapsed_ms.p50,
            self.elapsed_ms.p95,
            self.elapsed_ms.max,
        ) + &self.render_extra()
    }

    /// The paths that answered and the reliability table.
    fn render_extra(&self) -> String {
        let methods: Vec<String> = self
            .methods
            .iter()
            .map(|(m, n)| {
                format!(
                    "{} {n}",
                    serde_json::to_value(m)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_owned))
                        .unwrap_or_default()
                )
            })
            .collect();
        let mut out = format!(
            "  answered by: {}\n  reliability (confidence: buckets, accuracy):",
            methods.join(", ")
        );
        for b in self.reliability.iter().filter(|b| b.buckets > 0) {
            out += &format!(
                " [{:.1}, {:.1}): {}, {:.1}%;",
                b.confidence[0],
                b.confidence[1],
                b.buckets,
                100.0 * b.accuracy
            );
        }
        out.pop();
        out.push('\n');
        // The frames themselves: every confident error, then a few of the rest.
        const OTHERS: usize = 10;
        let name = |f: &FrameFailure| {
            Path::new(&f.image)
                .file_name()
                .map_or(f.image.clone(), |n| n.to_string_lossy().into_owned())
        };
        let (sure, unsure): (Vec<&FrameFailure>, Vec<&FrameFailure>) =
            self.failures.iter().partition(|f| f.confident);
        if !sure.is_empty() {
            out += "  frames a run would act on wrongly:\n";
        }
        for f in &sure {
            out += &format!("    {}: {}\n", name(f), f.problems.join("; "));
        }
        let failed = self.frames - self.all_right;
        let shown = unsure.len().min(OTHERS);
        if shown > 0 {
            out += "  frames not all right, where vision said it was unsure or missed a bucket:\n";
        }
        for f in &unsure[..shown] {
            out += &format!("    {}: {}\n", name(f), f.problems.join("; "));
        }
        let listed = sure.len() + shown;
        if failed > listed {
            out += &format!(
                "    and {} more not all right (`--json` lists up to {MAX_FAILURES})\n",
                failed.saturating_sub(listed)
            );
        }
        out
    }
}
