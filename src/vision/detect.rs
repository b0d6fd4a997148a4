//! Finding the buckets and telling which hold tubes.
//!
//! Two presets:
//! - `paper`: the prototype's pipeline, step for step, with its parameters (DESIGN.md): gray,
//!   median blur 9, CLAHE, masks for the rotor centre and beyond the rotor, Hough circles for
//!   the dark bucket holes, HSV masks for six colours, dilate, contours of 500..2000 px, and a
//!   bucket is occupied when a colour box's centre lies in its circle. Pixel to world by the
//!   angle from the known rotor centre and the known bucket radius.
//! - `default`: labrun's own. It uses what is known about the rotor: the rotor disc is found
//!   from its rim, the buckets lie on a circle of known radius at known angular spacing, so
//!   the rotor angle is searched for all buckets at once (a spurious circle off the bucket
//!   circle cannot become a bucket), each bucket is then located to sub-pixel precision from
//!   its rim edge, and the rotor centre, angle and scale are re-estimated from the buckets in
//!   every frame. Occupancy uses several cues, normalised so that lighting gain and additive
//!   glare cancel: how dark the hole is between the rim and the rotor, its chroma, and its
//!   texture. Each bucket gets a confidence; when it is low the detector says so.

use std::f64::consts::TAU;
use std::time::Instant;

use nalgebra::{Point2, Rotation2, Vector2};
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use super::camera::{Lens, PlaneCamera};
use super::holes::{self, Plane};
use super::{BucketSeen, BucketVerdict, Context, Detection, Method, VisionError};
use crate::machine::{Fiducial, Machine, MarkLook, Preset};

/// Below this confidence a bucket's reading should not be acted on: capture again.
pub const LOW_CONFIDENCE: f64 = 0.5;

/// The confidence of a reading one cue cannot settle: just below [`LOW_CONFIDENCE`].
const UNSURE: f64 = LOW_CONFIDENCE * 0.9;

/// The paper preset's mask beyond the rotor: the bucket circle plus this many hole radii.
const PAPER_ROTOR_MARGIN: f64 = 2.5;

/// Reads a camera frame, refusing what no bench camera gives.
pub fn load_image(path: &str, m: &Machine) -> Result<Mat, VisionError> {
    let unreadable = |why: &str| VisionError::Unreadable {
        path: path.to_owned(),
        why: why.to_owned(),
    };
    let meta = std::fs::metadata(path).map_err(|e| unreadable(&e.to_string()))?;
    if meta.is_dir() {
        return Err(unreadable("it is a directory"));
    }
    let img = imgcodecs::imread(path, imgcodecs::IMREAD_UNCHANGED).during("reading the image")?;
    if img.empty() {
        return Err(unreadable("not an image OpenCV can decode"));
    }
    check_frame(img, m)
}

/// Checks size and channels, and turns BGRA into BGR.
pub fn check_frame(img: Mat, m: &Machine) -> Result<Mat, VisionError> {
    let [want_w, want_h] = m.camera.resolution;
    if img.cols() != want_w as i32 || img.rows() != want_h as i32 {
        return Err(VisionError::WrongSize {
            width: img.cols(),
            height: img.rows(),
            want_w,
            want_h,
            machine: m.name.clone(),
        });
    }
    if img.depth() != core::CV_8U {
        return Err(VisionError::NotColor {
            channels: img.channels(),
        });
    }
    match img.channels() {
        3 => Ok(img),
        4 => {
            let mut bgr = Mat::default();
            imgproc::cvt_color(&img, &mut bgr, imgproc::COLOR_BGRA2BGR, 0)
                .during("dropping alpha")?;
            Ok(bgr)
        }
        channels => Err(VisionError::NotColor { channels }),
    }
}

/// A detector for one machine and preset.
pub struct Detector<'m> {
    m: &'m Machine,
    cam: PlaneCamera,
    preset: Preset,
    priors: Priors,
}

/// What the default preset assumes before it looks: from the machine file's geometry, or
/// from what `labrun calibrate vision` measured on this bench (`vision.bench`).
#[derive(Debug, Clone)]
struct Priors {
    /// Where the rotor axis images differs from where the geometry puts it (px).
    shift: Vector2<f64>,
    /// A hole's radius in the image (px).
    rh: f64,
    /// The hole radii searched, as fractions of `rh`.
    band: [f64; 2],
    /// How far from the expected rotor axis a fitted one may lie, as a fraction of the
    /// bucket circle's radius.
    tol: f64,
    /// What this bench's light does to the caps, where calibration taught it.
    palette: Option<Palette>,
    /// How far from a clear cap's colour (the origin of the chroma plane, or the tint
    /// taught) a cap counts as coloured.
    clear_chroma: f64,
}

impl Priors {
    /// From the machine file alone: the camera's height may be off by ±6 % and the rotor
    /// within 15 % of the bucket circle's radius; or, where calibration learned this bench,
    /// its hole radius, its rotor axis, and its caps' colours.
    fn of(m: &Machine, cam: &PlaneCamera) -> Priors {
        let nominal = Priors::nominal(m, cam);
        let Some(b) = &m.vision.bench else {
            return nominal;
        };
        let axis = Point2::new(m.centrifuge.center[0], m.centrifuge.center[1]);
        let learned = Point2::new(b.rotor_center_px[0], b.rotor_center_px[1]);
        let palette = (!b.colors.is_empty()).then(|| Palette::of(b));
        Priors {
            shift: learned - cam.to_px(axis),
            rh: b.hole_radius_px,
            clear_chroma: palette.as_ref().map_or(COLOR_CHROMA, |p| p.threshold(b)),
            palette,
            ..nominal
        }
    }

    /// From the machine file's geometry alone.
    fn nominal(m: &Machine, cam: &PlaneCamera) -> Priors {
        Priors {
            shift: Vector2::zeros(),
            rh: m.centrifuge.hole_radius * cam.scale(),
            band: [0.72, 1.25],
            tol: 0.15,
            palette: None,
            clear_chroma: COLOR_CHROMA,
        }
    }

    /// For `calibrate vision`: nothing learned yet, and a wider search for the rotor and
    /// the hole's size than a run allows.
    fn searching(m: &Machine, cam: &PlaneCamera) -> Priors {
        Priors {
            band: [0.6, 1.5],
            tol: 0.35,
            ..Priors::nominal(m, cam)
        }
    }
}

/// A colour's point in the chroma plane (hue as the angle, chroma as the radius).
pub(crate) fn chroma_point(hue_deg: f64, chroma: f64) -> Vector2<f64> {
    let h = hue_deg.to_radians();
    Vector2::new(h.cos(), h.sin()) * chroma
}

/// The cap colours of a bench whose colours were taught.
#[derive(Debug, Clone)]
struct Palette {
    /// A clear cap's colour under this light (a tint), or no colour at all.
    clear: Vector2<f64>,
    /// Every colour's hue (degrees): as taught, or the centre of its built-in range.
    hues: Vec<(&'static str, f64)>,
}

impl Palette {
    fn of(b: &crate::machine::BenchLook) -> Palette {
        Palette {
            clear: b
                .colors
                .get("clear")
                .map_or(Vector2::zeros(), |c| chroma_point(c.hue, c.chroma)),
            hues: HUES
                .iter()
                .map(|&(name, lo, hi)| {
                    let taught = b.colors.get(name).map(|c| c.hue);
                    (name, taught.unwrap_or(((lo + hi) / 2.0).rem_euclid(360.0)))
                })
                .collect(),
        }
    }

    /// How far a hole's colour lies from a clear cap's.
    fn colourfulness(&self, hue: f64, chroma: f64) -> f64 {
        (chroma_point(hue, chroma) - self.clear).norm()
    }

    /// The built-in level, or less where a taught colour lies nearer a clear cap's than a
    /// quarter above it.
    fn threshold(&self, b: &crate::machine::BenchLook) -> f64 {
        let palest = b
            .colors
            .iter()
            .filter(|(n, _)| n.as_str() != "clear")
            .map(|(_, c)| self.colourfulness(c.hue, c.chroma))
            .fold(f64::INFINITY, f64::min);
        COLOR_CHROMA.min(0.8 * palest)
    }

    /// The colour whose hue lies nearest `hue`, and how far `hue` is from the boundary
    /// halfway to the next nearest (degrees).
    fn nearest(&self, hue: f64) -> (&'static str, f64) {
        let mut by: Vec<(f64, &'static str)> = self
            .hues
            .iter()
            .map(|&(n, h)| (hue_distance(hue, h), n))
            .collect();
        by.sort_by(|a, b| a.0.total_cmp(&b.0));
        match by.as_slice() {
            [] => ("clear", 0.0),
            [(_, n)] => (n, 180.0),
            [(d0, n), (d1, _), ..] => (n, (d1 - d0) / 2.0),
        }
    }
}

/// How far apart two hues are on the colour wheel (degrees, 0 to 180).
pub(crate) fn hue_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

impl<'m> Detector<'m> {
    pub fn new(m: &'m Machine, preset: Preset) -> Self {
        let cam = PlaneCamera::at_capture(m);
        Detector {
            m,
            priors: Priors::of(m, &cam),
            cam,
            preset,
        }
    }

    /// The default preset, searching wider for the rotor and the holes' size and using
    /// nothing a calibration learned: the detector that `calibrate vision` learns with.
    pub fn searching(m: &'m Machine) -> Self {
        let cam = PlaneCamera::at_capture(m);
        Detector {
            m,
            priors: Priors::searching(m, &cam),
            cam,
            preset: Preset::Default,
        }
    }

    /// The same detector for a frame taken with the camera moved `offset_mm` (X, Y) off its
    /// capture pose: where it expects the rotor, and how it maps pixels to the gantry.
    pub fn from_viewpoint(&self, offset_mm: [f64; 2]) -> Self {
        Detector {
            m: self.m,
            cam: PlaneCamera::at_capture(self.m)
                .displaced(nalgebra::Vector2::new(offset_mm[0], offset_mm[1]), 0.0),
            preset: self.preset,
            priors: self.priors.clone(),
        }
    }

    /// Analyses one BGR frame (already checked with [`check_frame`]).
    pub fn detect(&self, img: &Mat, name: &str) -> Result<Detection, VisionError> {
        Ok(self.measure(img, name)?.0)
    }

    /// [`Detector::detect`], with what the default preset's own model measured of each
    /// bucket it located by its edge (none for the `paper` preset or its fallback).
    pub fn measure(
        &self,
        img: &Mat,
        name: &str,
    ) -> Result<(Detection, Vec<Option<Measured>>), VisionError> {
        let start = Instant::now();
        let ((rotor, buckets, method), measured, fiducial) = match self.preset {
            Preset::Paper => (self.paper(img)?, Vec::new(), None),
            Preset::Default => self.default(img)?,
        };
        let d = Detection {
            image: name.to_owned(),
            rotor_center_px: rotor.map(|c| [c.x, c.y]),
            buckets,
            elapsed_ms: start.elapsed().as_secs_f64() * 1000.0,
            method,
            fiducial,
        };
        Ok((d, measured))
    }

    /// Where the axis of a tube meets the bucket opening, from where the centre of its cap's
    /// top images: a point `cap_rise_mm` above the opening images `H / (H - rise)` times as
    /// far from the principal point as the point under it (H the lens's height).
    fn under_cap(&self, seen: Point2<f64>) -> Point2<f64> {
        let pp = Point2::new(self.cam.cx, self.cam.cy);
        pp + (seen - pp) / self.cam.parallax(self.m.tubes.cap_rise_mm)
    }

    /// Where the tube in an occupied hole stands (the centre of the hole's opening), from
    /// the circle `fit` found there. That circle is either the opening's own edge, seen round
    /// a cap narrower than the hole, or the top of a cap, which stands `cap_rise_mm` above the
    /// opening and so images pushed away from the principal point ([`Self::under_cap`]).
    /// Where enough of the opening's edge shows, near either, it settles the question; where
    /// none does, a cap hides it, and the circle is that cap's top.
    fn tube_axis(&self, g: &Plane<'_>, fit: &holes::Refined, rh: f64) -> Point2<f64> {
        let below = self.under_cap(fit.center);
        let seen = [fit.center, below]
            .into_iter()
            .filter_map(|s| holes::opening(g, s, rh))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match seen {
            Some((c, share)) if share >= OPENING_SEEN => c,
            _ => below,
        }
    }

    /// How much larger than the holes' circle a circle through the tops of caps images: the
    /// scale parallax gives a cap a millimetre higher than the machine says (how a tube
    /// seats varies).
    fn cap_parallax(&self) -> f64 {
        self.cam.parallax(self.m.tubes.cap_rise_mm + 1.0) - 1.0
    }

    fn bucket_radius_px(&self) -> f64 {
        self.m.centrifuge.bucket_radius * self.cam.scale()
    }

    fn hole_radius_px(&self) -> f64 {
        self.m.centrifuge.hole_radius * self.cam.scale()
    }

    // ---- the paper's pipeline --------------------------------------------------------

    fn paper(&self, img: &Mat) -> Result<Answer, VisionError> {
        let p = &self.m.vision.paper;
        let mut gray = Mat::default();
        imgproc::cvt_color(img, &mut gray, imgproc::COLOR_BGR2GRAY, 0)
            .during("converting to gray")?;
        let mut blurred = Mat::default();
        imgproc::median_blur(&gray, &mut blurred, p.median_blur as i32 | 1)
            .during("median blur")?;
        let mut clahe = imgproc::create_clahe(
            p.clahe_clip,
            Size::new(p.clahe_tiles as i32, p.clahe_tiles as i32),
        )
        .during("creating CLAHE")?;
        let mut equalized = Mat::default();
        clahe.apply(&blurred, &mut equalized).during("CLAHE")?;
        // Masks: the rotor centre (its hub) and everything beyond the rotor.
        let center = self.cam.to_px(Point2::new(
            self.m.centrifuge.center[0],
            self.m.centrifuge.center[1],
        ));
        let rb = self.bucket_radius_px();
        let rh = self.hole_radius_px();
        let cpt = Point::new(center.x.round() as i32, center.y.round() as i32);
        let mut mask = Mat::zeros(img.rows(), img.cols(), core::CV_8UC1)
            .during("mask")?
            .to_mat()
            .during("mask")?;
        imgproc::circle(
            &mut mask,
            cpt,
            (rb + PAPER_ROTOR_MARGIN * rh).round() as i32,
            Scalar::all(255.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .during("mask")?;
        imgproc::circle(
            &mut mask,
            cpt,
            (rb * 0.35).round() as i32,
            Scalar::all(0.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .during("mask")?;
        let mut masked = Mat::default();
        core::bitwise_and(&equalized, &equalized, &mut masked, &mask).during("masking")?;
        let mut circles: Vector<core::Vec3f> = Vector::new();
        imgproc::hough_circles(
            &masked,
            &mut circles,
            imgproc::HOUGH_GRADIENT,
            p.hough_dp,
            p.hough_min_dist,
            p.canny_high,
            p.accumulator,
            p.radius_px[0] as i32,
            p.radius_px[1] as i32,
        )
        .during("Hough circles")?;
        // Colour boxes.
        let mut hsv = Mat::default();
        imgproc::cvt_color(img, &mut hsv, imgproc::COLOR_BGR2HSV, 0).during("converting to HSV")?;
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(p.dilate as i32, p.dilate as i32),
            Point::new(-1, -1),
        )
        .during("kernel")?;
        let mut boxes: Vec<(core::Rect, &'static str)> = Vec::new();
        for (name, ranges) in PAPER_HSV {
            let mut any = Mat::default();
            for (lo, hi) in ranges.iter() {
                let mut part = Mat::default();
                core::in_range(
                    &hsv,
                    &Scalar::new(lo[0], lo[1], lo[2], 0.0),
                    &Scalar::new(hi[0], hi[1], hi[2], 0.0),
                    &mut part,
                )
                .during("colour mask")?;
                if any.empty() {
                    any = part;
                } else {
                    let mut both = Mat::default();
                    core::bitwise_or(&any, &part, &mut both, &core::no_array())
                        .during("colour mask")?;
                    any = both;
                }
            }
            let mut dilated = Mat::default();
            imgproc::dilate(
                &any,
                &mut dilated,
                &kernel,
                Point::new(-1, -1),
                1,
                core::BORDER_CONSTANT,
                imgproc::morphology_default_border_value().during("dilate")?,
            )
            .during("dilate")?;
            let mut contours: Vector<Vector<Point>> = Vector::new();
            imgproc::find_contours(
                &dilated,
                &mut contours,
                imgproc::RETR_EXTERNAL,
                imgproc::CHAIN_APPROX_SIMPLE,
                Point::new(0, 0),
            )
            .during("contours")?;
            for c in contours.iter() {
                let area = imgproc::contour_area(&c, false).during("contour area")?;
                if area >= p.contour_area[0] && area <= p.contour_area[1] {
                    boxes.push((imgproc::bounding_rect(&c).during("bounding box")?, name));
                }
            }
        }
        let buckets = circles
            .iter()
            .map(|c| {
                let px = Point2::new(c[0] as f64, c[1] as f64);
                let r = c[2] as f64;
                let hit = boxes.iter().find(|(b, _)| {
                    let bc = Point2::new(
                        b.x as f64 + b.width as f64 / 2.0,
                        b.y as f64 + b.height as f64 / 2.0,
                    );
                    (bc - px).norm() <= r
                });
                BucketSeen {
                    center_px: [px.x, px.y],
                    radius_px: r,
                    occupied: hit.is_some(),
                    color: hit.map(|(_, n)| (*n).to_owned()),
                    confidence: 1.0,
                    gantry_mm: angle_radius_to_gantry(self.m, center, px),
                }
            })
            .collect();
        Ok((Some(center), buckets, Method::Paper))
    }

    // ---- labrun's pipeline -----------------------------------------------------------

    fn default(&self, img: &Mat) -> Result<Reading, VisionError> {
        let mut gray = Mat::default();
        imgproc::cvt_color(img, &mut gray, imgproc::COLOR_BGR2GRAY, 0)
            .during("converting to gray")?;
        if let Some(reading) = self.located(img, &gray, &gray)? {
            return Ok(reading);
        }
        // No rotor with enough votes in gray: a cap may have its surface's gray (a yellow cap
        // on a light grey rotor). Looked for again where any colour darkens, before the
        // paper's hole finding answers.
        let outline = edge_gray(img, &gray)?;
        match self.located(img, &gray, &outline)? {
            Some(reading) => Ok(reading),
            None => self.fallback(img).map(|a| (a, Vec::new(), None)),
        }
    }

    /// The default preset on a frame, its gray, and the image its holes' edges are looked
    /// for in (`edges`: the gray, or [`edge_gray`]'s); `None` where it finds no rotor it can
    /// trust.
    fn located(&self, img: &Mat, gray: &Mat, edges: &Mat) -> Result<Option<Reading>, VisionError> {
        let g = Plane::new(gray)?;
        let bgr = Plane::new(img)?;
        let e = Plane::new(edges)?;
        let n = self.m.centrifuge.buckets as usize;
        let pri = &self.priors;
        let rh = pri.rh;
        let rb = self.bucket_radius_px();
        let nominal = self.cam.to_px(Point2::new(
            self.m.centrifuge.center[0],
            self.m.centrifuge.center[1],
        )) + pri.shift;
        if n == 0 {
            return Ok(Some((
                (Some(nominal), Vec::new(), Method::Holes),
                Vec::new(),
                None,
            )));
        }
        // What the priors leave open: where the camera really was (the rotor centre within
        // `tol`), its height (the scale), and the look of everything.
        let tol = pri.tol * rb;
        let radius = [pri.band[0] * rh, pri.band[1] * rh];
        let scale_tol = SCALE_TOL + self.cap_parallax();
        let band = tol + scale_tol * rb;
        let reach = rb + band + 1.3 * radius[1];
        let region = core::Rect::new(
            (nominal.x - reach).floor() as i32,
            (nominal.y - reach).floor() as i32,
            (2.0 * reach).ceil() as i32,
            (2.0 * reach).ceil() as i32,
        );
        // 1. Centre votes from the edges near the bucket circle only.
        let edge_band = band + 1.3 * radius[1];
        let votes = holes::votes(edges, region, radius, |x, y| {
            let d = ((x - nominal.x).powi(2) + (y - nominal.y).powi(2)).sqrt();
            (d - rb).abs() <= edge_band
        })?;
        let on_circle = |p: Point2<f64>| ((p - nominal).norm() - rb).abs() <= band;
        let cands = votes.peaks(MIN_VOTES * 0.5, 0.5 * rh, 24, on_circle);

        // 2. The rotor: every pair of candidates that the bucket polygon can explain, and
        //    every single candidate about the nominal centre, scored by the votes at all
        //    the places that rotor puts its buckets; the best of them judged by their holes'
        //    own edges (step 3).
        let period = TAU / n as f64;
        // The rotor about the expected axis whose bucket 1 is the hole at `a`, at the
        // expected scale: its axis moved along the line to `a` so that the hole lies on
        // its bucket circle.
        let about_axis = |a: Point2<f64>| {
            let d = a - nominal;
            let center = if d.norm() > 1e-9 {
                a - d * (rb / d.norm())
            } else {
                nominal
            };
            RotorModel {
                center,
                radius: rb,
                theta: d.y.atan2(d.x),
            }
        };
        // Every rotor the bucket polygon allows with holes at `a` and `b` (any two of its
        // buckets), at a scale and an axis the priors allow.
        let through_pair = |a: Point2<f64>, b: Point2<f64>, out: &mut Vec<RotorModel>| {
            let chord = b - a;
            let len = chord.norm();
            if len < 1e-9 {
                return;
            }
            for k in 1..n {
                let half = std::f64::consts::PI * k as f64 / n as f64;
                let r = len / (2.0 * half.sin());
                if (r / rb - 1.0).abs() > scale_tol {
                    continue;
                }
                let u = chord / len;
                let c = Point2::from((a.coords + b.coords) / 2.0)
                    + Vector2::new(-u.y, u.x) * (r * half.cos());
                if (c - nominal).norm() > tol {
                    continue;
                }
                let d = a - c;
                out.push(RotorModel {
                    center: c,
                    radius: r,
                    theta: d.y.atan2(d.x),
                });
            }
        };
        let mut hyps: Vec<RotorModel> = Vec::new();
        for (a, _) in &cands {
            hyps.push(about_axis(*a));
            for (b, _) in &cands {
                if a != b {
                    through_pair(*a, *b, &mut hyps);
                }
            }
        }
        let support = |h: &RotorModel| -> f64 {
            (0..n)
                .map(|i| votes.max_near(h.position(i, n), 0.15 * rh).0)
                .sum::<f64>()
                / n as f64
        };
        let mut scored: Vec<(f64, RotorModel)> =
            hyps.into_iter().map(|h| (support(&h), h)).collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let Some(&(top_support, _)) = scored.first() else {
            return Ok(None);
        };
        if top_support < MIN_VOTES {
            return Ok(None);
        }

        // 3. Each hole to sub-pixel precision from its edge, then the rotor refitted.
        // From where the rotor puts the hole and from the votes' peak near it, the better:
        // most rays on one edge, at a radius near the hole's. A circle of the wrong size, or
        // one that not all rays agree on, is tried again from rings of starts a quarter and
        // an eighth of the hole's radius around it: glare on a cap pulls the votes' peak, and
        // so the rotor, a few px off the hole, and from there a cap's inner dome is the
        // nearer circle; from within a few px the true edge wins every ray.
        let fit_score =
            |f: &holes::Refined| f.quality * (-0.5 * ((f.radius / rh - 1.0) / 0.3).powi(2)).exp();
        // An edge every ray agrees on, of about the hole's size.
        let sharp = |f: &holes::Refined| (f.radius / rh - 1.0).abs() <= 0.2 && f.quality >= 0.95;
        let locate = |model: &RotorModel, thorough: bool| -> Vec<Option<holes::Refined>> {
            (0..n)
                .map(|i| {
                    let want = model.position(i, n);
                    let peak = votes.max_near(want, 0.35 * rh).1;
                    let try_from = |starts: &mut dyn Iterator<Item = Point2<f64>>| {
                        // The votes' peak is often the prediction itself: refine from each
                        // start once (the same start gives the same fit).
                        let mut tried: Vec<Point2<f64>> = Vec::with_capacity(16);
                        starts
                            .filter(|s| {
                                let new = !tried.contains(s);
                                tried.push(*s);
                                new
                            })
                            .filter_map(|start| holes::refine(&e, start, radius, Some(rh)))
                            .filter(|f| f.quality >= 0.4 && (f.center - want).norm() <= 0.35 * rh)
                            .max_by(|a, b| fit_score(a).total_cmp(&fit_score(b)))
                    };
                    let first = try_from(&mut [want, peak].into_iter());
                    if !thorough || first.as_ref().is_some_and(sharp) {
                        return first;
                    }
                    let around = first.as_ref().map_or(peak, |f| f.center);
                    let ring = (0..12).map(|k| {
                        let a = TAU * k as f64 / 6.0;
                        let r = if k < 6 { 0.25 } else { 0.12 };
                        around + Vector2::new(a.cos(), a.sin()) * (r * rh)
                    });
                    let second = try_from(&mut ring.chain(first.map(|f| f.center)));
                    match (first, second) {
                        (Some(a), Some(b)) => {
                            Some(if fit_score(&b) > fit_score(&a) { b } else { a })
                        }
                        (a, b) => a.or(b),
                    }
                })
                .collect()
        };
        // The best-voted rotors that put their buckets in different places, each refined
        // and judged by how sure its holes' own edges make it. Votes alone pick the wrong
        // rotor where a cap barely differs from its bucket in gray and a pin or a body's
        // corner votes more: that rotor pivots on the plainly seen hole with its centre
        // pulled off, and its other hole has no edge of a hole's size where it is put.
        // How far bucket `i` of `a` lies from the nearest bucket of `b`; two rotors are the
        // same where every bucket of one lies on a bucket of the other.
        let gap = |a: &RotorModel, i: usize, b: &RotorModel| {
            (0..n)
                .map(|k| (a.position(i, n) - b.position(k, n)).norm())
                .fold(f64::INFINITY, f64::min)
        };
        let within =
            |a: &RotorModel, b: &RotorModel, reach: f64| (0..n).all(|i| gap(a, i, b) <= reach);
        let same = |a: &RotorModel, b: &RotorModel| within(a, b, 0.35 * rh);
        // A rotor refined to its holes' own edges, and how well each hole's edge fits a
        // hole of the expected size where the rotor puts it.
        let verify = |h: &RotorModel, thorough: bool| {
            let mut model = RotorModel {
                theta: h.theta.rem_euclid(period),
                ..*h
            };
            let mut fits = locate(&model, thorough);
            let refit = fit_rotor(&fits, n, &model, tol, scale_tol + 0.02);
            // Thorough: the holes located again where the refitted rotor puts them, unless
            // it puts every one within `SETTLED_MOVE` of where they were looked for, from
            // where the same starts find the same edges.
            let moved = (0..n)
                .map(|i| (refit.position(i, n) - model.position(i, n)).norm())
                .fold(0.0, f64::max);
            model = refit;
            if thorough && moved > SETTLED_MOVE * rh {
                fits = locate(&model, true);
                model = fit_rotor(&fits, n, &model, tol, scale_tol + 0.02);
            }
            let sure: f64 = fits
                .iter()
                .enumerate()
                .filter_map(|(i, f)| {
                    let off = (f.as_ref()?.center - model.position(i, n)).norm();
                    Some(fit_score(f.as_ref()?) * (1.0 - off / (0.3 * rh)).clamp(0.0, 1.0))
                })
                .sum::<f64>();
            (sure, model, fits)
        };
        let mut voted: Vec<(f64, RotorModel)> = Vec::with_capacity(VERIFIED);
        for &(s, h) in &scored {
            if voted.len() == VERIFIED || s < VERIFIED_SHARE * top_support {
                break;
            }
            if !voted.iter().any(|(_, v)| same(v, &h)) {
                voted.push((s, h));
            }
        }
        // A rotor whose every hole has an edge all its rays agree on, of the hole's size,
        // where the rotor puts it, is settled: nothing else need be tried.
        let clear = |model: &RotorModel, fits: &[Option<holes::Refined>]| {
            fits.iter().enumerate().all(|(i, f)| {
                f.as_ref().is_some_and(|f| {
                    sharp(f) && (f.center - model.position(i, n)).norm() <= 0.1 * rh
                })
            })
        };
        let mut tried: Vec<RotorModel> = Vec::new();
        // The chosen rotor: how sure its holes' edges make it, its votes, and the rotor as
        // proposed.
        let mut chosen: Option<(f64, f64, RotorModel)> = None;
        let mut settled = false;
        let mut consider = |support: f64, h: RotorModel| {
            // Tried already only where every bucket lies within a quick refinement's reach
            // of the tried one's: a rotor through a hole the search found 8 px from a tried
            // rotor's guess is a new one, which that quick refinement missed.
            if tried.iter().any(|t| within(t, &h, 0.12 * rh)) {
                return false;
            }
            tried.push(h);
            let (sure, model, fits) = verify(&h, false);
            if chosen.as_ref().is_none_or(|c| sure > c.0 + SWITCH) {
                let settles = clear(&model, &fits);
                chosen = Some((sure, support, h));
                return settles;
            }
            false
        };
        for (support, h) in voted {
            settled = consider(support, h);
            if settled {
                break;
            }
        }
        // Beside them, rotors through each of the two most-voted holes whose other holes are
        // looked for by their own edges wherever the priors allow them: the rotor's axis
        // anywhere within `tol` of the expected one, at a scale they allow. A hole that
        // differs little from its bucket's body, or whose edges are weaker than the frame's
        // busiest (a white spoked rotor, a square body), gets too few votes to be a
        // candidate, even among the edges near it; the rays of [`holes::refine`] still find
        // its rim.
        // The rotors through `a` and the holes found for it, and the holes themselves.
        let search = |a: Point2<f64>| -> (Vec<RotorModel>, Vec<Point2<f64>>) {
            let mut found: Vec<RotorModel> = Vec::new();
            let mut holes_found: Vec<Point2<f64>> = Vec::new();
            let axis = about_axis(a);
            for i in 1..n {
                // Where a candidate lies near the partner's place and its own edge is a
                // hole's, that hole is the partner: no search. A candidate there whose edge
                // is no hole's (a screw beside it, a body's corner) does not end it.
                let p = axis.position(i, n);
                let near = cands
                    .iter()
                    .filter(|(c, _)| (c - p).norm() <= 0.35 * rh)
                    .filter_map(|(c, _)| holes::refine(&e, *c, radius, Some(rh)))
                    .find(|f| fit_score(f) >= SEARCH_FIT);
                if let Some(f) = near {
                    through_pair(a, f.center, &mut found);
                    holes_found.push(f.center);
                    continue;
                }
                let turn = Rotation2::new(TAU * i as f64 / n as f64);
                // Every axis the priors allow, on a grid fine enough that the partner hole
                // it implies moves `SEARCH_PITCH` hole radii from one to the next (the
                // partner moves 2 sin(π i / n) times as far as the axis), and at most
                // `SEARCH_STEPS` each way: a machine file's tiny hole must not make the
                // grid huge. Each partner is scored by its rim's coherence alone, which is
                // cheap; only the best few are refined.
                let gain = 2.0 * (std::f64::consts::PI * i as f64 / n as f64).sin();
                let step = (SEARCH_PITCH * rh / gain.max(1e-3)).max(tol / SEARCH_STEPS as f64);
                let k = ((tol / step).ceil() as i32).clamp(0, SEARCH_STEPS);
                // The partner that the axis at grid cell (gx, gy) implies, scored by its
                // rim; `None` for an axis or a scale the priors do not allow.
                let rim = |gx: i32, gy: i32| -> Option<(f64, Point2<f64>)> {
                    let c = nominal + Vector2::new(gx as f64, gy as f64) * step;
                    let r = (a - c).norm();
                    if (c - nominal).norm() > tol || (r / rb - 1.0).abs() > scale_tol {
                        return None;
                    }
                    let b = c + turn * (a - c);
                    let seen = rh * r / rb;
                    let score = [0.9, 1.0, 1.1]
                        .iter()
                        .filter_map(|f| holes::ring_coherence(&e, b, f * seen))
                        .fold(0.0, f64::max);
                    Some((score, b))
                };
                // Coarse to fine: every other cell first, then every cell next to the best
                // `SEARCH_COARSE` of them (partners half a hole radius apart), so most of
                // the grid is never scored. Every partner lies within one fine step each
                // way of a coarse cell's (0.14 hole radii, about 2 px), near enough for its
                // rim to score among the best there.
                let mut coarse: Vec<(f64, Point2<f64>, [i32; 2])> = Vec::new();
                for gy in (-k..=k).step_by(2) {
                    for gx in (-k..=k).step_by(2) {
                        if let Some((score, b)) = rim(gx, gy) {
                            coarse.push((score, b, [gx, gy]));
                        }
                    }
                }
                coarse.sort_by(|x, y| y.0.total_cmp(&x.0));
                let mut rims: Vec<(f64, Point2<f64>)> =
                    coarse.iter().map(|&(score, b, _)| (score, b)).collect();
                let best = spread(
                    coarse.iter().map(|&(_, b, cell)| (b, cell)),
                    SEARCH_COARSE,
                    0.5 * rh,
                );
                let mut scored: Vec<[i32; 2]> = Vec::new();
                for (_, [cx, cy]) in best {
                    for (dx, dy) in (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy))) {
                        let cell = [cx + dx, cy + dy];
                        if (dx, dy) == (0, 0)
                            || cell.iter().any(|v| v.abs() > k)
                            || scored.contains(&cell)
                        {
                            continue;
                        }
                        scored.push(cell);
                        rims.extend(rim(cell[0], cell[1]));
                    }
                }
                rims.sort_by(|x, y| y.0.total_cmp(&x.0));
                let peaks = spread(
                    rims.into_iter().map(|(_, b)| (b, ())),
                    SEARCH_PEAKS,
                    0.5 * rh,
                );
                let mut fits: Vec<holes::Refined> = peaks
                    .iter()
                    .filter_map(|(s, _)| holes::refine(&e, *s, radius, Some(rh)))
                    .filter(|f| fit_score(f) >= SEARCH_FIT)
                    .collect();
                fits.sort_by(|x, y| fit_score(y).total_cmp(&fit_score(x)));
                for (c, _) in spread(fits.iter().map(|f| (f.center, ())), 3, 0.35 * rh) {
                    through_pair(a, c, &mut found);
                    holes_found.push(c);
                }
            }
            (found, holes_found)
        };
        if !settled {
            // Searched one hole at a time: a settled rotor ends the search.
            let mut partners: Vec<Point2<f64>> = Vec::new();
            'pivots: for (a, _) in cands.iter().take(2) {
                let about = about_axis(*a);
                if consider(support(&about), about) {
                    settled = true;
                    break;
                }
                let (rotors, found) = search(*a);
                for h in rotors {
                    if consider(support(&h), h) {
                        settled = true;
                        break 'pivots;
                    }
                }
                partners.extend(found);
            }
            // A most-voted candidate may be no hole at all (a screw, a body's corner) and
            // still lead the search to a real one; two such holes, found from different
            // pivots, make a rotor of their own.
            if !settled {
                let mut pairs: Vec<RotorModel> = Vec::new();
                for (i, p) in partners.iter().enumerate() {
                    for q in &partners[i + 1..] {
                        through_pair(*p, *q, &mut pairs);
                    }
                }
                for h in pairs {
                    if consider(support(&h), h) {
                        break;
                    }
                }
            }
        }
        let Some((chosen_sure, best_support, proposed)) = chosen else {
            return Ok(None);
        };
        let (_, mut model, mut fits) = verify(&proposed, true);
        // The best rival: a rotor that puts every one of its buckets elsewhere. One that
        // shares a hole with the chosen one (pivoted about a plainly seen hole, its other
        // holes on a faint one's surroundings) is no rival rotor: where a faint hole lies is
        // that hole's own confidence, from its votes and its edge, below.
        let rival = scored
            .iter()
            .find(|(_, h)| (0..n).all(|i| gap(&model, i, h) > 0.35 * rh))
            .copied();
        // Nearly as many votes, or edges nearly as good, make the reading ambiguous; a rival
        // far behind on either is none.
        let margin = rival.map_or(1.0, |(votes, h)| {
            let by_votes = (1.0 - votes / best_support) / 0.3;
            if by_votes >= 1.0 {
                return 1.0;
            }
            let by_edges = (1.0 - verify(&h, false).0 / chosen_sure.max(1e-9)) / 0.3;
            by_votes.max(by_edges).clamp(0.0, 1.0)
        });
        // A rotor is seen only where its holes are: at least half of them located by their
        // own edges.
        if 2 * fits.iter().flatten().count() < n {
            return Ok(None);
        }
        // The rotor's fiducial, where it has one, says which hole is bucket 1.
        let fiducial = self.m.centrifuge.fiducial.map(|f| {
            let px_per_mm = model.radius / self.m.centrifuge.bucket_radius;
            let (k, sure) = read_mark(&g, &model, n, &f, px_per_mm);
            model.theta += k as f64 * period;
            fits.rotate_left(k);
            sure
        });

        // 4. Occupancy and colour of each bucket.
        let white = bright_level(&g, model.center, LIGHT_REACH * rb + radius[1]);
        // The votes this frame's noise and texture give a place on the bucket circle that
        // holds no hole: a faint hole (a clear tube over it) counts as seen when it stands
        // well above that, even below the absolute level a noisy frame needs.
        let background = {
            let mut v: Vec<f64> = (0..72)
                .map(|k| {
                    let a = model.theta + TAU * k as f64 / 72.0;
                    model.center + Vector2::new(a.cos(), a.sin()) * model.radius
                })
                .filter(|p| (0..n).all(|i| (p - model.position(i, n)).norm() > 1.3 * rh))
                .map(|p| votes.at(p))
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() * 3 / 4).copied().unwrap_or(f64::INFINITY)
        };
        let mut buckets = Vec::with_capacity(n);
        let mut measured = Vec::with_capacity(n);
        for (i, fit) in fits.iter().enumerate() {
            let want = model.position(i, n);
            let vote = votes.max_near(want, 0.15 * rh).0;
            let (at, geo_conf) = match fit {
                Some(f) => {
                    let off = (f.center - want).norm();
                    let q =
                        ((f.quality - FIT_SURE[0]) / (FIT_SURE[1] - FIT_SURE[0])).clamp(0.0, 1.0);
                    let v = ((vote - VOTE_SCALE) / VOTE_SCALE)
                        .max((vote / background.max(0.02) - 3.0) / 3.0)
                        .clamp(0.0, 1.0);
                    (
                        f.center,
                        (q.min(v) * (1.0 - off / (0.3 * rh))).clamp(0.0, 1.0),
                    )
                }
                None => (want, 0.2),
            };
            let white = white.max(local_light(&g, at, rh));
            let cues = occupancy(&bgr, &g, at, rh, white, pri);
            let confidence = geo_conf.min(cues.confidence).min(margin);
            let at = match fit {
                Some(f) if cues.occupied => self.tube_axis(&g, f, rh),
                _ => at,
            };
            measured.push(fit.as_ref().map(|f| Measured {
                radius_px: f.radius,
                quality: f.quality,
                occupied: cues.occupied,
                hue: cues.hue,
                chroma: cues.chroma,
            }));
            buckets.push(BucketSeen {
                center_px: [at.x, at.y],
                radius_px: rh,
                occupied: cues.occupied,
                color: cues.color.map(str::to_owned),
                confidence: (confidence * 1000.0).round() / 1000.0,
                gantry_mm: angle_radius_to_gantry(self.m, model.center, at),
            });
        }
        // The mark is read where the rotor model puts it: it is no surer than the least
        // sure of the holes that placed the model.
        let placed = buckets.iter().map(|b| b.confidence).fold(1.0, f64::min);
        let fiducial = fiducial.map(|s| s.min(placed));
        Ok(Some((
            (Some(model.center), buckets, Method::Holes),
            measured,
            fiducial,
        )))
    }

    /// The prototype's hole finding, for a frame where the default model found no rotor it
    /// could trust: its circles on the bucket circle, every one marked low-confidence, so a
    /// run captures again rather than act on them; no rotor when it finds none there.
    fn fallback(&self, img: &Mat) -> Result<Answer, VisionError> {
        let (center, mut buckets, _) = self.paper(img)?;
        let rb = self.bucket_radius_px();
        let Some(c) = center else {
            return Ok((None, Vec::new(), Method::PaperFallback));
        };
        buckets.retain(|b| {
            let d = (Point2::new(b.center_px[0], b.center_px[1]) - c).norm();
            (d / rb - 1.0).abs() < 0.15
        });
        if buckets.is_empty() {
            return Ok((None, Vec::new(), Method::PaperFallback));
        }
        for b in &mut buckets {
            b.confidence = UNSURE;
        }
        Ok((center, buckets, Method::PaperFallback))
    }
}

/// A detector's answer: the rotor centre, the buckets, and which path gave them.
type Answer = (Option<Point2<f64>>, Vec<BucketSeen>, Method);

/// The default preset's answer, what it measured of each located hole, and how sure its
/// reading of the rotor's fiducial is.
type Reading = (Answer, Vec<Option<Measured>>, Option<f64>);

/// How many of the best-voted rotors that differ are refined and judged by their holes'
/// edges, and the least share of the best one's votes one of them must have.
const VERIFIED: usize = 4;
const VERIFIED_SHARE: f64 = 0.5;
/// How much better its holes' edges must fit (summed over the holes, each from 0 to 1)
/// for a rotor with fewer votes to be chosen over one with more: one hole's poor fit
/// turned into a good one, not two poor fits' noise.
const SWITCH: f64 = 0.3;
/// The least fit score (its share of rays, lowered for a radius unlike the hole's) of a
/// hole's edge found by searching for it.
const SEARCH_FIT: f64 = 0.7;
/// The most grid steps each way from the expected axis that the partner search tries.
const SEARCH_STEPS: i32 = 32;
/// The partner search's pitch, in hole radii, and how many of its best rims it refines.
const SEARCH_PITCH: f64 = 0.1;
const SEARCH_PEAKS: usize = 3;
/// How many of the coarse grid's best partners the search looks about at full pitch.
const SEARCH_COARSE: usize = 12;
/// How far (hole radii) a thorough refit may move every hole's place and still count as
/// where the holes were looked for.
const SETTLED_MOVE: f64 = 0.1;

/// How far from the rotor axis, in bucket-circle radii, the scene's light surfaces are
/// looked for (the light level occupancy and colour are read against): out past the rotor to
/// the housing and the bench, since a dark rotor has no light surface of its own, and
/// against its own darkness an empty hole's lit wall looks like a cap. On the varied family
/// the rotor's reach alone (1.0) read 3 buckets wrong with full confidence and 1.6 one; from
/// 2.0 out, the labrun family named 5 caps' colours wrong instead of 1.
const LIGHT_REACH: f64 = 1.6;

/// Votes (see [`holes::votes`]) below which a place on the bucket circle holds no hole. An
/// even grey bench with sensor noise (σ 12) reaches about 0.27; holes on the frames of every
/// family reach 0.7 to 2 and more.
const MIN_VOTES: f64 = 0.35;

/// How far the bucket circle's image may be scaled from the machine file's: a camera 6 %
/// higher or lower than its `capture_height` says (15 mm at 250 mm). Caps over the holes
/// add their parallax ([`Detector::cap_parallax`]).
const SCALE_TOL: f64 = 0.06;

/// The share of rays that must meet an occupied hole's opening for [`Detector::tube_axis`]
/// to take it as seen.
const OPENING_SEEN: f64 = 0.35;

/// A hole's fit (the share of its rays whose edges it passes through) counts towards its
/// confidence from the first of these up, fully from the second. Of the fits on 500 frames
/// of the `labrun` and `varied` families, those below 0.6 lay more than 3 px off the hole in
/// 23 cases of 24, those from 0.6 to 0.75 in 9 of 22, and those above in none of 903; the
/// path-traced family was held out.
const FIT_SURE: [f64; 2] = [0.6, 0.75];

/// A hole's votes count towards its confidence from this level up, fully at twice it.
const VOTE_SCALE: f64 = 0.25;

/// The angle-plus-radius method: the direction from the rotor centre to the bucket (in
/// undistorted image coordinates, image axes along the gantry's), times the known bucket
/// radius, from the rotor axis in the gantry frame. It needs no camera height, so a height
/// error does not move it; it needs the rotor centre in the image, which is why the default
/// preset refits it in every frame.
pub fn angle_radius_to_gantry(m: &Machine, rotor_px: Point2<f64>, px: Point2<f64>) -> [f64; 2] {
    let lens = Lens::of(m);
    let (r, p) = (lens.undistort(rotor_px), lens.undistort(px));
    let a = (p.y - r.y).atan2(p.x - r.x);
    let c = &m.centrifuge;
    [
        c.center[0] + c.bucket_radius * a.cos(),
        c.center[1] + c.bucket_radius * a.sin(),
    ]
}

/// HSV ranges (OpenCV: H 0..180, S and V 0..255) of the paper preset's six colours.
type HsvRange = ([f64; 3], [f64; 3]);
const PAPER_HSV: &[(&str, &[HsvRange])] = &[
    (
        "red",
        &[
            ([0.0, 120.0, 70.0], [8.0, 255.0, 255.0]),
            ([172.0, 120.0, 70.0], [180.0, 255.0, 255.0]),
        ],
    ),
    ("orange", &[([9.0, 120.0, 70.0], [20.0, 255.0, 255.0])]),
    ("yellow", &[([21.0, 120.0, 70.0], [34.0, 255.0, 255.0])]),
    ("green", &[([35.0, 100.0, 50.0], [85.0, 255.0, 255.0])]),
    ("purple", &[([126.0, 80.0, 50.0], [150.0, 255.0, 255.0])]),
    ("pink", &[([151.0, 60.0, 100.0], [171.0, 255.0, 255.0])]),
];

/// The rotor as the buckets place it: centre, radius and angle, in pixels.
#[derive(Debug, Clone, Copy)]
struct RotorModel {
    center: Point2<f64>,
    radius: f64,
    theta: f64,
}

impl RotorModel {
    fn position(&self, i: usize, n: usize) -> Point2<f64> {
        let a = self.theta + TAU * i as f64 / n as f64;
        self.center + Vector2::new(a.cos(), a.sin()) * self.radius
    }
}

/// How far (8-bit gray levels) the rotor's fiducial must stand out from its surround, more
/// than at any other place a turn of the rotor could put it, to be read with certainty.
pub(crate) const MARK_CONTRAST: f64 = 24.0;

/// How much darker a round mark of radius `size` px centred at `c` is than its surround: the
/// mean gray of a ring from 1.6 to 2.4 mark radii less that of the disc within 0.6 (negative
/// for a light mark), less half the spread of gray within each (their standard deviations).
/// A mark is a plain disc on a plain face; print on a label is as dark on average but spread
/// from black to white, and must not pass for it (half: a plain face's own texture and glare
/// must not hide a real mark). `None` where part of it is off the frame.
pub(crate) fn mark_contrast(g: &Plane<'_>, c: Point2<f64>, size: f64) -> Option<f64> {
    // The mean and standard deviation of gray between `r0` and `r1` mark radii.
    let spread = |r0: f64, r1: f64| -> Option<(f64, f64)> {
        let (mut sum, mut sq, mut count) = (0.0, 0.0, 0.0);
        for j in 0..3 {
            let r = size * (r0 + (r1 - r0) * (j as f64 + 0.5) / 3.0);
            for k in 0..16 {
                let a = TAU * k as f64 / 16.0;
                let v = g.at(c + Vector2::new(a.cos(), a.sin()) * r, 0)?;
                sum += v;
                sq += v * v;
                count += 1.0;
            }
        }
        let mean = sum / count;
        Some((mean, (sq / count - mean * mean).max(0.0).sqrt()))
    };
    let (ring, ring_sd) = spread(1.6, 2.4)?;
    let (disc, disc_sd) = spread(0.0, 0.6)?;
    let contrast = ring - disc;
    Some(contrast - contrast.signum() * 0.5 * (ring_sd + disc_sd))
}

/// Which turn of the rotor (of n ≥ 1 buckets) by a multiple of 360/n degrees puts its fiducial `f` where the
/// frame shows it: k such that bucket 1 is at the model's position k, and how sure that is
/// (the mark's contrast against its surround, less the best other place's, over
/// [`MARK_CONTRAST`]).
fn read_mark(
    g: &Plane<'_>,
    model: &RotorModel,
    n: usize,
    f: &Fiducial,
    px_per_mm: f64,
) -> (usize, f64) {
    let size = f.size * px_per_mm;
    let contrast: Vec<f64> = (0..n)
        .map(|k| {
            let a = model.theta + TAU * k as f64 / n as f64 + f.angle_deg.to_radians();
            let c = model.center + Vector2::new(a.cos(), a.sin()) * (f.radius * px_per_mm);
            match f.look {
                MarkLook::Dark => mark_contrast(g, c, size).unwrap_or(0.0),
                MarkLook::Light => -mark_contrast(g, c, size).unwrap_or(0.0),
            }
        })
        .collect();
    let best = (0..contrast.len())
        .max_by(|&a, &b| contrast[a].total_cmp(&contrast[b]))
        .unwrap_or(0);
    let rival = (0..contrast.len())
        .filter(|&k| k != best)
        .map(|k| contrast[k])
        .fold(0.0f64, f64::max);
    let sure = ((contrast[best] - rival) / MARK_CONTRAST).clamp(0.0, 1.0);
    (best, (sure * 1000.0).round() / 1000.0)
}

/// From `ranked` (best first), up to `k` whose points lie at least `apart` px from every
/// one taken before them.
fn spread<T>(
    ranked: impl IntoIterator<Item = (Point2<f64>, T)>,
    k: usize,
    apart: f64,
) -> Vec<(Point2<f64>, T)> {
    let mut kept: Vec<(Point2<f64>, T)> = Vec::with_capacity(k);
    for (p, t) in ranked {
        if kept.len() == k {
            break;
        }
        if kept.iter().all(|(q, _)| (q - p).norm() >= apart) {
            kept.push((p, t));
        }
    }
    kept
}

/// Fits centre, radius and angle to the located holes (a similarity between the ideal
/// bucket polygon and the image, in complex numbers: p = a + b·q); keeps `prior` where the
/// holes cannot fix it (one hole: the prior's centre and the hole's angle), and where the
/// fit moves the centre more than `tol` from it or scales it more than `scale_tol`.
fn fit_rotor(
    fits: &[Option<holes::Refined>],
    n: usize,
    prior: &RotorModel,
    tol: f64,
    scale_tol: f64,
) -> RotorModel {
    let pairs: Vec<(Vector2<f64>, Point2<f64>)> = fits
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let a = TAU * i as f64 / n as f64;
            f.as_ref()
                .map(|f| (Vector2::new(a.cos(), a.sin()), f.center))
        })
        .collect();
    if pairs.len() == 1 {
        let (q, p) = pairs[0];
        let d = p - prior.center;
        return RotorModel {
            theta: d.y.atan2(d.x) - q.y.atan2(q.x),
            ..*prior
        };
    }
    if pairs.len() < 2 {
        return *prior;
    }
    let k = pairs.len() as f64;
    let qm: Vector2<f64> = pairs.iter().map(|(q, _)| *q).sum::<Vector2<f64>>() / k;
    let pm: Vector2<f64> = pairs.iter().map(|(_, p)| p.coords).sum::<Vector2<f64>>() / k;
    // b = Σ (p - p̄)·conj(q - q̄) / Σ |q - q̄|²
    let (mut re, mut im, mut den) = (0.0, 0.0, 0.0);
    for (q, p) in &pairs {
        let (dq, dp) = (q - qm, p.coords - pm);
        re += dp.x * dq.x + dp.y * dq.y;
        im += dp.y * dq.x - dp.x * dq.y;
        den += dq.norm_squared();
    }
    if den < 1e-12 {
        return *prior;
    }
    let (br, bi) = (re / den, im / den);
    // a = p̄ - b·q̄
    let a = Point2::new(
        pm.x - (br * qm.x - bi * qm.y),
        pm.y - (br * qm.y + bi * qm.x),
    );
    let radius = (br * br + bi * bi).sqrt();
    let model = RotorModel {
        center: a,
        radius,
        theta: bi.atan2(br),
    };
    if (model.center - prior.center).norm() > tol || (radius / prior.radius - 1.0).abs() > scale_tol
    {
        return *prior;
    }
    model
}

/// Gray less half the chroma (the brightest channel less the darkest), saturated to 8 bits:
/// an image in which any coloured cap stands out from a grey or white surface, and grey
/// things look as in gray.
fn edge_gray(bgr: &Mat, gray: &Mat) -> Result<Mat, VisionError> {
    let mut ch = core::Vector::<Mat>::new();
    core::split(bgr, &mut ch).during("splitting the channels")?;
    let (b, gr, r) = (
        ch.get(0).during("splitting the channels")?,
        ch.get(1).during("splitting the channels")?,
        ch.get(2).during("splitting the channels")?,
    );
    let (mut hi, mut lo, mut t) = (Mat::default(), Mat::default(), Mat::default());
    core::max(&b, &gr, &mut t).during("the chroma")?;
    core::max(&t, &r, &mut hi).during("the chroma")?;
    core::min(&b, &gr, &mut t).during("the chroma")?;
    core::min(&t, &r, &mut lo).during("the chroma")?;
    let mut chroma = Mat::default();
    core::subtract(&hi, &lo, &mut chroma, &core::no_array(), -1).during("the chroma")?;
    let mut out = Mat::default();
    core::add_weighted(gray, 1.0, &chroma, -0.5, 0.0, &mut out, -1).during("the outline image")?;
    Ok(out)
}

/// A bright reference level of the scene around the rotor: the 90th percentile of gray on
/// rings inside `reach` of `c` (the bench's lightest surfaces under this frame's light).
fn bright_level(g: &Plane<'_>, c: Point2<f64>, reach: f64) -> f64 {
    let rings = (1..=8).map(|ring| (ring, reach * ring as f64 / 8.0));
    ring_percentile(g, c, rings, 64, 1).map_or(128.0, |x| x.max(16.0))
}

/// The 90th percentile of gray on circles round `c`: `rings` gives each circle's index and
/// radius, and each is sampled at `per_ring` angles, odd-indexed ones half a step round;
/// `None` where fewer than `least` samples fall on the image.
fn ring_percentile(
    g: &Plane<'_>,
    c: Point2<f64>,
    rings: impl Iterator<Item = (usize, f64)>,
    per_ring: usize,
    least: usize,
) -> Option<f64> {
    let mut v = Vec::with_capacity(8 * per_ring);
    for (ring, r) in rings {
        for k in 0..per_ring {
            let a = TAU * (k as f64 + 0.5 * ring as f64) / per_ring as f64;
            if let Some(x) = g.at(c + Vector2::new(a.cos(), a.sin()) * r, 0) {
                v.push(x);
            }
        }
    }
    if v.len() < least.max(1) {
        return None;
    }
    let k = v.len() * 9 / 10;
    Some(*v.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The light level beside a hole: the 90th percentile of gray on rings from 1.2 to 2.5
/// hole radii round it. A dark scene's few light surfaces (a white bucket frame round the
/// hole) are too few to reach the scene's level, but where they are beside a hole they say
/// how bright that hole's lit parts would be.
fn local_light(g: &Plane<'_>, c: Point2<f64>, rh: f64) -> f64 {
    let rings = (0..6).map(|ring| (ring, rh * (1.2 + 1.3 * ring as f64 / 5.0)));
    ring_percentile(g, c, rings, 48, 48).unwrap_or(0.0)
}

/// Median gray on a circle of radius `r` around `c` (32 samples); `None` if off the image.
fn ring_median(g: &Plane<'_>, c: Point2<f64>, r: f64) -> Option<f64> {
    let mut v = [0.0; 32];
    for (k, slot) in v.iter_mut().enumerate() {
        let a = TAU * k as f64 / 32.0;
        *slot = g.at(c + Vector2::new(a.cos(), a.sin()) * r, 0)?;
    }
    v.sort_by(f64::total_cmp);
    Some(0.5 * (v[15] + v[16]))
}

struct Cues {
    occupied: bool,
    color: Option<&'static str>,
    confidence: f64,
    /// Hue (degrees) and chroma of the hole's most chromatic third.
    hue: f64,
    chroma: f64,
}

/// What the default preset measured of one bucket it located by its edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The fitted hole's radius (px) and the share of rays on its edge (0..1).
    pub radius_px: f64,
    pub quality: f64,
    /// Whether it read the bucket as holding a tube.
    pub occupied: bool,
    /// Hue (degrees) and chroma (8-bit units at a bright level of 200) of the most
    /// chromatic third of the hole: a cap's colour under this frame's light.
    pub hue: f64,
    pub chroma: f64,
}

/// Chroma (8-bit units, at a bright level of 200) above which a cap counts as coloured.
const COLOR_CHROMA: f64 = 26.0;

/// Hue ranges (degrees) of the colours where no palette was learned; anything without
/// enough chroma is `clear`. The purple/pink edge lies midway between the hues two
/// independent renderers give those caps (purple up to 293°, pink from 317°). Pink is red
/// with white in it: a cap in red's range is pink when it is pale (below).
const HUES: &[(&str, f64, f64)] = &[
    ("red", -20.0, 15.0),
    ("orange", 15.0, 40.0),
    ("yellow", 40.0, 70.0),
    ("green", 70.0, 170.0),
    ("blue", 170.0, 255.0),
    ("purple", 255.0, 305.0),
    ("pink", 305.0, 340.0),
];

/// Without a palette, a hue this many degrees inside its range is read with full
/// confidence. A cap's hue moves by 10–25° between renderers and cameras, more than any
/// margin can absorb (that is what `calibrate vision --teach` is for); 12° cost a tenth of
/// the varied family's insertion trials and caught no more wrong colours than 8°.
const HUE_MARGIN: f64 = 8.0;

/// Saturation (chroma over the brightest channel) of a cap's most chromatic third that
/// tells pink (0.34–0.60 on both renderers) from red (0.65–0.93), and the distance from it
/// at which the reading is sure. Glare whitens a red cap too, so a pale cap in red's range
/// that shows a highlight stays red, and is not read with confidence.
const PINK_SATURATION: f64 = 0.625;
const PINK_BAND: f64 = 0.12;

/// A coloured reading whose centre is this unsaturated took its colour from the hole's
/// wall or the bucket around it, not from a cap: an empty hole in a green bucket.
const CAP_SATURATION: f64 = 0.12;

/// The least share of a cap's chroma (its hole's most chromatic third's) that its centre,
/// inside 0.6 of the hole's radius, shows. On the labrun and varied families coloured caps
/// show 0.70–0.96 of it at their centre (5th percentile to median); empty holes in coloured
/// bodies mostly below 0.45.
const CENTRE_CHROMA: f64 = 0.7;

/// Share of a hole's centre brighter than its surround (a highlight), and the texture,
/// either of which a clear cap must show to be read with confidence unless even its darkest
/// tenth is lit like the scene's light surfaces (`CLEAR_LIT` of them): otherwise a lit,
/// grey recess and a clear cap look the same. On the labrun and varied families, clear
/// caps with neither cue had their darkest tenth at 0.67–0.92 of the light surfaces, empty
/// holes read as clear at 0.35–0.56 (one at 0.73).
const CLEAR_HIGHLIGHT: f64 = 0.03;
const CLEAR_TEXTURE: f64 = 0.1;
const CLEAR_LIT: f64 = 0.65;
/// How far above its median (a share of the scene's light level) the surface just outside
/// a hole may shine before a highlight in the hole may be glare: a diffuse surface's light
/// varies far less than that over a ring, a lamp's reflection far more.
const GLARE_BESIDE: f64 = 0.25;

/// Reads a hole found at `c`. A hole is a recess: darker than whatever surrounds it and
/// than the scene's light surfaces, grey and flat. A tube's cap, coloured or clear, lifts
/// it towards the light, adds colour, texture or a highlight. Every cue is a ratio to this
/// frame's own levels, so exposure cancels; clipped pixels are left out of colour.
fn occupancy(
    bgr: &Plane<'_>,
    g: &Plane<'_>,
    c: Point2<f64>,
    rh: f64,
    white: f64,
    pri: &Priors,
) -> Cues {
    let around = ring_median(g, c, 1.45 * rh)
        .or_else(|| ring_median(g, c, 1.25 * rh))
        .unwrap_or(white);
    let mut grays = Vec::with_capacity(160);
    // Where each of `grays` was sampled (px from `c`).
    let mut at: Vec<(f64, f64)> = Vec::with_capacity(160);
    let mut saturation = Vec::with_capacity(160);
    let mut chroma_hue: Vec<(f64, f64, f64)> = Vec::with_capacity(240);
    let mut inner_chroma: Vec<f64> = Vec::with_capacity(160);
    // The same, of the samples with a clipped channel.
    let (mut clipped_hue, mut clipped_centre) = (Vec::new(), Vec::new());
    let step = (rh / 8.0).max(1.0);
    let (inner, reach) = (rh * 0.6, rh * 0.9);
    let mut y = -reach;
    while y <= reach {
        let mut x = -reach;
        while x <= reach {
            let d2 = x * x + y * y;
            if d2 <= reach * reach {
                if let Some([b, gr, r]) = bgr.px(c + Vector2::new(x, y)) {
                    let clipped = b.max(gr).max(r) >= 250;
                    let (b, gr, r) = (b as f64, gr as f64, r as f64);
                    if d2 <= inner * inner {
                        grays.push(0.114 * b + 0.587 * gr + 0.299 * r);
                        at.push((x, y));
                    }
                    let max = b.max(gr).max(r);
                    let min = b.min(gr).min(r);
                    let chroma = max - min;
                    if !clipped && d2 <= inner * inner && max > 20.0 {
                        saturation.push(chroma / max);
                    }
                    let hue = if chroma < 1e-9 {
                        0.0
                    } else if max == r {
                        60.0 * (((gr - b) / chroma).rem_euclid(6.0))
                    } else if max == gr {
                        60.0 * ((b - r) / chroma + 2.0)
                    } else {
                        60.0 * ((r - gr) / chroma + 4.0)
                    };
                    let sample = (chroma, hue, if max > 0.0 { chroma / max } else { 0.0 });
                    let (all, centre) = if clipped {
                        (&mut clipped_hue, &mut clipped_centre)
                    } else {
                        (&mut chroma_hue, &mut inner_chroma)
                    };
                    all.push(sample);
                    if d2 <= inner * inner {
                        centre.push(chroma);
                    }
                }
            }
            x += step;
        }
        y += step;
    }
    // Most of the centre clipped: glare or a light too bright for the camera, where how
    // pale the cap is cannot be told.
    let centre_clipped = 2 * clipped_centre.len() > clipped_centre.len() + inner_chroma.len();
    // A bright yellow or orange cap can clip a channel all over: its colour is then read
    // from the clipped samples, which understate its chroma rather than invent any.
    if chroma_hue.len() < 10 {
        chroma_hue.append(&mut clipped_hue);
        inner_chroma.append(&mut clipped_centre);
    }
    if grays.len() < 10 || chroma_hue.len() < 10 {
        return Cues {
            occupied: false,
            color: None,
            confidence: 0.0,
            hue: 0.0,
            chroma: 0.0,
        };
    }
    // The hole's texture: what a plane through its grays leaves over. A smooth slope of
    // light across it (glare, a lamp's falloff) is no texture; a cap's ridges, a liquid's
    // meniscus and a clear cap's dome are.
    let sd = planar_residual(&at, &grays);
    grays.sort_by(f64::total_cmp);
    let median = grays[grays.len() / 2];
    let white = white.max(40.0);
    // How light the hole is against its surround, and how light the darkest tenth of it
    // (an empty hole's floor, whatever light its walls catch) against the scene's light
    // surfaces.
    let lift_local = median / around.max(8.0);
    let floor = grays[grays.len() / 10] / white;
    let texture = sd / white;
    // A highlight: part of the hole brighter than its surround (a cap's gloss; an empty
    // hole's walls are matt and in shadow).
    let specular = grays
        .iter()
        .filter(|v| **v > around.max(0.5 * white))
        .count() as f64
        / grays.len() as f64;
    chroma_hue.sort_by(|a, b| b.0.total_cmp(&a.0));
    let top = &chroma_hue[..chroma_hue.len().div_ceil(3)];
    let chroma = top.iter().map(|(c, _, _)| c).sum::<f64>() / top.len() as f64 * 200.0 / white;
    // A cap's colour shows at its centre: there its chroma is most of its most chromatic
    // third's. Colour only round the rim is the hole's wall or the bucket's collar showing
    // (an empty hole in a green body). Where glare clips the centre, it cannot tell.
    let chroma = if inner_chroma.len() >= 20 {
        let centre = inner_chroma.iter().sum::<f64>() / inner_chroma.len() as f64 * 200.0 / white;
        chroma.min(centre / CENTRE_CHROMA)
    } else {
        chroma
    };
    // An empty hole is a recess: its floor lies in shadow, well below the scene's light
    // surfaces, and the hole is darker than its surround. A cap, clear or coloured, sits at
    // the top in the light, often with a highlight. Colour counts only where the hole is
    // lit enough for its colour to be more than noise or a tinted wall.
    // Circular mean of the most chromatic third's hues.
    let (s, co) = top.iter().fold((0.0, 0.0), |(s, co), (_, h, _)| {
        let r = h.to_radians();
        (s + r.sin(), co + r.cos())
    });
    let hue = s.atan2(co).to_degrees().rem_euclid(360.0);
    // How far from a clear cap's colour: no colour, or this bench's tint where taught.
    let colourful = pri
        .palette
        .as_ref()
        .map_or(chroma, |p| p.colourfulness(hue, chroma));
    let colored = (colourful / pri.clear_chroma).ln() / 0.5;
    let light = ((floor - 0.3) / 0.08).min((lift_local - 0.45) / 0.1)
        + 2.0 * (texture - 0.05).max(0.0)
        + 2.0 * specular.min(0.3);
    let evidence = light.max((colored - 0.8).min((floor - 0.12) / 0.06));
    // The saturation of the centre's more saturated third; `None` where too little of it is
    // unclipped and lit to tell.
    let centre_saturation = (saturation.len() >= 20).then(|| {
        let k = saturation.len() * 2 / 3;
        *saturation.select_nth_unstable_by(k, f64::total_cmp).1
    });
    // The saturation of the same third: how pale the cap is.
    let top_sat = top.iter().map(|t| t.2).sum::<f64>() / top.len() as f64;
    let occupied = evidence > 0.0;
    let mut confidence = evidence.abs().clamp(0.0, 1.0);
    // Glare beside the hole: the surface just outside it shines far above its own median
    // there. It may lie across the hole too, whitening a cap (or lighting an empty hole)
    // as its surround, so that no part of the hole stands out as a highlight. Only a cap's
    // reading uses it.
    let glare = occupied && {
        let rings = (0..3).map(|ring| (ring, rh * (1.3 + 0.15 * ring as f64)));
        ring_percentile(g, c, rings, 48, 48)
            .is_some_and(|p90| p90 - around > GLARE_BESIDE * around.max(0.25 * white))
    };
    let color = occupied.then(|| {
        // Near the line between clear and coloured, be less sure.
        confidence = confidence.min(colored.abs().clamp(0.0, 1.0));
        if colourful < pri.clear_chroma {
            let plain = specular < CLEAR_HIGHLIGHT && texture < CLEAR_TEXTURE && floor < CLEAR_LIT;
            // A highlight in the hole where glare lies beside it is as likely that glare
            // across an empty hole as a clear cap's gloss.
            if plain || (specular >= CLEAR_HIGHLIGHT && glare) {
                confidence = confidence.min(UNSURE);
            }
            return "clear";
        }
        if centre_saturation.is_some_and(|s| s < CAP_SATURATION) {
            confidence = confidence.min(UNSURE);
        }
        let (name, sure) = match &pri.palette {
            Some(palette) => {
                let (name, edge) = palette.nearest(hue);
                (name, edge / 6.0)
            }
            None => name_hue(
                hue,
                top_sat,
                specular > CLEAR_HIGHLIGHT,
                glare || centre_clipped,
            ),
        };
        // Near a boundary between two colours, be less sure.
        confidence = confidence.min(sure.clamp(0.0, 1.0));
        name
    });
    Cues {
        occupied,
        color,
        confidence,
        hue,
        chroma,
    }
}

/// The standard deviation of `v` about the plane through it fitted by least squares over
/// the points `at` (its spread, where a plane cannot be fitted).
fn planar_residual(at: &[(f64, f64)], v: &[f64]) -> f64 {
    let n = v.len().max(1) as f64;
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    for (&(x, y), &g) in at.iter().zip(v) {
        let row = nalgebra::Vector3::new(1.0, x, y);
        ata += row * row.transpose();
        atb += row * g;
    }
    let fit = ata.try_inverse().map(|inv| inv * atb);
    let mean = v.iter().sum::<f64>() / n;
    let residual = |(&(x, y), &g): (&(f64, f64), &f64)| match fit {
        Some(p) => g - (p[0] + p[1] * x + p[2] * y),
        None => g - mean,
    };
    (at.iter().zip(v).map(|p| residual(p).powi(2)).sum::<f64>() / n).sqrt()
}

/// Names a cap's hue (degrees) where no palette was learned, from [`HUES`]; in red's range,
/// a saturation below [`PINK_SATURATION`] makes it pink. Also returns how sure the name
/// is: 1 from [`HUE_MARGIN`] inside its range and [`PINK_BAND`] from the pink line.
fn name_hue(hue: f64, saturation: f64, highlight: bool, washed: bool) -> (&'static str, f64) {
    let h = if hue >= 340.0 { hue - 360.0 } else { hue };
    let (name, lo, hi) = HUES
        .iter()
        .find(|(_, lo, hi)| h >= *lo && h < *hi)
        .copied()
        .unwrap_or(HUES[0]);
    let sure = (h - lo).min(hi - h) / HUE_MARGIN;
    if name != "red" {
        return (name, sure);
    }
    let pale = (PINK_SATURATION - saturation) / PINK_BAND;
    match (pale > 0.0, highlight) {
        (false, _) => ("red", sure.min(-pale)),
        // Pale where glare beside the hole or a clipped centre may have washed a red cap
        // out as pale: pink as read, but unsure.
        (true, false) if washed => ("pink", pale.min(UNSURE)),
        (true, false) => ("pink", pale),
        // Pale, but with a highlight that whitens a red cap as much: unsure either way.
        (true, true) => ("red", sure.min(UNSURE)),
    }
}

/// Draws what was found, like the paper's figure: circles, centres, labels, confidence.
pub fn annotate(img: &Mat, d: &Detection) -> Result<Mat, VisionError> {
    draw_detection(img, d, true)
}

/// [`annotate`]'s drawing; `numbered`: each bucket's label starts with its place in the
/// detection's list (left out where a run labels the buckets by the rotor's numbers).
fn draw_detection(img: &Mat, d: &Detection, numbered: bool) -> Result<Mat, VisionError> {
    let mut out = img.clone();
    let green = Scalar::new(60.0, 220.0, 60.0, 0.0);
    let red = Scalar::new(40.0, 40.0, 240.0, 0.0);
    let amber = Scalar::new(0.0, 190.0, 255.0, 0.0);
    if let Some([x, y]) = d.rotor_center_px {
        let p = Point::new(x.round() as i32, y.round() as i32);
        imgproc::draw_marker(
            &mut out,
            p,
            amber,
            imgproc::MARKER_CROSS,
            24,
            2,
            imgproc::LINE_AA,
        )
        .during("annotating")?;
    } else {
        imgproc::put_text(
            &mut out,
            "no rotor found",
            Point::new(20, 40),
            imgproc::FONT_HERSHEY_SIMPLEX,
            1.0,
            red,
            2,
            imgproc::LINE_AA,
            false,
        )
        .during("annotating")?;
    }
    for (i, b) in d.buckets.iter().enumerate() {
        let p = Point::new(b.center_px[0].round() as i32, b.center_px[1].round() as i32);
        let color = if b.confidence < LOW_CONFIDENCE {
            amber
        } else if b.occupied {
            red
        } else {
            green
        };
        imgproc::circle(
            &mut out,
            p,
            b.radius_px.round() as i32,
            color,
            2,
            imgproc::LINE_AA,
            0,
        )
        .during("annotating")?;
        imgproc::draw_marker(
            &mut out,
            p,
            color,
            imgproc::MARKER_CROSS,
            10,
            1,
            imgproc::LINE_AA,
        )
        .during("annotating")?;
        let r = (b.radius_px * 1.7).round() as i32;
        imgproc::rectangle(
            &mut out,
            core::Rect::new(p.x - r, p.y - r, 2 * r, 2 * r),
            color,
            1,
            imgproc::LINE_AA,
            0,
        )
        .during("annotating")?;
        let number = if numbered {
            format!("{} ", i + 1)
        } else {
            String::new()
        };
        let label = format!(
            "{number}{} {:.2}",
            if b.occupied {
                b.color.as_deref().unwrap_or("tube")
            } else {
                "empty"
            },
            b.confidence
        );
        imgproc::put_text(
            &mut out,
            &label,
            Point::new(p.x - r, p.y - r - 6),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.6,
            color,
            2,
            imgproc::LINE_AA,
            false,
        )
        .during("annotating")?;
    }
    Ok(out)
}

/// Text the frame's font can draw (printable ASCII; anything else as `?`), cut at `max`
/// characters with `...`.
fn drawable(text: &str, max: usize) -> String {
    let mut out: String = text
        .chars()
        .take(max)
        .map(|c| {
            if c == ' ' || c.is_ascii_graphic() {
                c
            } else {
                '?'
            }
        })
        .collect();
    if text.chars().count() > max {
        out.push_str("...");
    }
    out
}

/// [`annotate`], with what the run made of the frame: under each bucket, its number on the
/// rotor and the tube the ledger expects there, green where vision's reading agrees and red
/// where it does not; across the top, the verdict (the rotor angle taken from the frame, or
/// why the frame was not used).
pub fn annotate_verdict(
    img: &Mat,
    d: &Detection,
    labels: &[BucketVerdict],
    verdict: Result<f64, &str>,
) -> Result<Mat, VisionError> {
    let mut out = draw_detection(img, d, labels.is_empty())?;
    let green = Scalar::new(60.0, 220.0, 60.0, 0.0);
    let red = Scalar::new(40.0, 40.0, 240.0, 0.0);
    let ink = Scalar::new(20.0, 20.0, 20.0, 0.0);
    // Text on a dark box, legible over any bench.
    let boxed = |out: &mut Mat, text: &str, at: Point, scale: f64, color: Scalar| {
        let mut base = 0;
        let size = imgproc::get_text_size(text, imgproc::FONT_HERSHEY_SIMPLEX, scale, 2, &mut base)
            .during("annotating")?;
        imgproc::rectangle(
            out,
            core::Rect::new(
                at.x - 4,
                at.y - size.height - 6,
                size.width + 8,
                size.height + base + 10,
            ),
            ink,
            -1,
            imgproc::LINE_8,
            0,
        )
        .during("annotating")?;
        imgproc::put_text(
            out,
            text,
            at,
            imgproc::FONT_HERSHEY_SIMPLEX,
            scale,
            color,
            2,
            imgproc::LINE_AA,
            false,
        )
        .during("annotating")
    };
    for l in labels {
        let Some(b) = d.buckets.get(l.found) else {
            continue;
        };
        let r = (b.radius_px * 1.7).round() as i32;
        let at = Point::new(
            b.center_px[0].round() as i32 - r,
            b.center_px[1].round() as i32 + r + 24,
        );
        let text = format!(
            "bucket {}: {} {}",
            l.bucket,
            drawable(l.expected.as_deref().unwrap_or("empty"), 40),
            if l.agrees {
                "as expected"
            } else {
                "NOT as expected"
            }
        );
        boxed(&mut out, &text, at, 0.6, if l.agrees { green } else { red })?;
    }
    let (banner, color) = match verdict {
        Ok(deg) => (
            format!("rotor at {deg:.1} deg: agrees with the ledger"),
            green,
        ),
        Err(why) => (format!("not used: {}", drawable(why, 110)), red),
    };
    boxed(&mut out, &banner, Point::new(16, 34), 0.7, color)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How many pixels of `img` inside `r` are mostly green, and how many mostly red.
    fn greens_and_reds(img: &Mat, r: core::Rect) -> (usize, usize) {
        let (mut g, mut red) = (0, 0);
        for y in r.y..r.y + r.height {
            for x in r.x..r.x + r.width {
                let p = img.at_2d::<core::Vec3b>(y, x).unwrap();
                let (b, gr, rd) = (p[0] as i32, p[1] as i32, p[2] as i32);
                if gr > 150 && gr > rd + 80 && gr > b + 80 {
                    g += 1;
                }
                if rd > 150 && rd > gr + 80 && rd > b + 80 {
                    red += 1;
                }
            }
        }
        (g, red)
    }

    #[test]
    fn a_run_frame_names_each_bucket_with_its_expected_tube_and_the_verdict() {
        let img =
            Mat::new_rows_cols_with_default(720, 1280, core::CV_8UC3, Scalar::all(128.0)).unwrap();
        let bucket = |x: f64, occupied: bool| BucketSeen {
            center_px: [x, 360.0],
            radius_px: 31.0,
            occupied,
            color: occupied.then(|| "red".to_owned()),
            confidence: 0.97,
            gantry_mm: [0.0, 0.0],
        };
        let d = Detection {
            image: "frame".into(),
            rotor_center_px: Some([640.0, 360.0]),
            buckets: vec![bucket(413.0, true), bucket(867.0, true)],
            elapsed_ms: 1.0,
            method: Method::Holes,
            fiducial: None,
        };
        let labels = [
            BucketVerdict {
                found: 0,
                bucket: 1,
                expected: Some("sample".into()),
                agrees: true,
            },
            BucketVerdict {
                found: 1,
                bucket: 2,
                expected: None,
                agrees: false,
            },
        ];
        let under = |x: i32| core::Rect::new(x - 53, 360 + 53 + 4, 300, 26);
        let banner = core::Rect::new(12, 8, 500, 32);
        let out = annotate_verdict(&img, &d, &labels, Err("the frame disagrees")).unwrap();
        let (g, r) = greens_and_reds(&out, under(413));
        assert!(g > 100 && r == 0, "bucket 1 agrees: green {g}, red {r}");
        let (g, r) = greens_and_reds(&out, under(867));
        assert!(r > 100 && g == 0, "bucket 2 does not: green {g}, red {r}");
        let (g, r) = greens_and_reds(&out, banner);
        assert!(
            r > 100 && g == 0,
            "the frame was not used: green {g}, red {r}"
        );
        // Taken: the banner says so in green; and without labels, only the banner is added.
        let out = annotate_verdict(&img, &d, &[], Ok(42.0)).unwrap();
        let (g, r) = greens_and_reds(&out, banner);
        assert!(g > 100 && r == 0, "the frame was used: green {g}, red {r}");
        assert_eq!(greens_and_reds(&out, under(413)), (0, 0));
        // Text the font cannot draw is drawn as `?`, and a long reason is cut.
        assert_eq!(drawable("a\u{e9}b\n", 10), "a?b?");
        assert_eq!(drawable("abcdef", 3), "abc...");
    }

    fn priors() -> Priors {
        Priors {
            shift: Vector2::zeros(),
            rh: 31.0,
            band: [0.72, 1.25],
            tol: 0.15,
            palette: None,
            clear_chroma: COLOR_CHROMA,
        }
    }

    /// Reads a 200×200 frame of a flat surround of `around` (gray) with `paint` drawn on it
    /// around the centre, as the default preset reads a hole found there.
    fn read(around: f64, paint: impl Fn(&mut Mat)) -> Cues {
        let mut img =
            Mat::new_rows_cols_with_default(200, 200, core::CV_8UC3, Scalar::all(around)).unwrap();
        paint(&mut img);
        let mut gray = Mat::default();
        imgproc::cvt_color(&img, &mut gray, imgproc::COLOR_BGR2GRAY, 0).unwrap();
        let (g, bgr) = (Plane::new(&gray).unwrap(), Plane::new(&img).unwrap());
        occupancy(&bgr, &g, Point2::new(100.0, 100.0), 31.0, 200.0, &priors())
    }

    /// Fails unless `cues` read an empty hole, or a cap too unsure for a run to act on.
    fn assert_no_sure_cap(cues: &Cues, what: &str) {
        assert!(
            !cues.occupied || cues.confidence < LOW_CONFIDENCE,
            "{what} read as a sure {:?} cap at {}",
            cues.color,
            cues.confidence
        );
    }

    fn disc(img: &mut Mat, r: i32, bgr: [f64; 3]) {
        let c = Scalar::new(bgr[0], bgr[1], bgr[2], 0.0);
        imgproc::circle(img, Point::new(100, 100), r, c, -1, imgproc::LINE_8, 0).unwrap();
    }

    /// A benchtop frame: a bucket top of gray `top` with the hole (dark) at `hole`, and a cap
    /// of radius `cap` (mm) and colour `bgr` whose top stands `rise` mm above the opening,
    /// drawn where the camera sees it; with where the cap's top images.
    fn capped(
        m: &Machine,
        hole: Point2<f64>,
        top: f64,
        (cap, bgr): (f64, [f64; 3]),
        rise: f64,
    ) -> (Mat, Point2<f64>) {
        let cam = PlaneCamera::at_capture(m);
        let pp = Point2::new(cam.cx, cam.cy);
        let mut img =
            Mat::new_rows_cols_with_default(720, 1280, core::CV_8UC3, Scalar::all(top)).unwrap();
        let k = cam.parallax(rise);
        let seen = pp + (hole - pp) * k;
        // Sub-pixel centres and radii: 4 fractional bits.
        let draw = |img: &mut Mat, c: Point2<f64>, r: f64, bgr: [f64; 3]| {
            let at = Point::new((c.x * 16.0).round() as i32, (c.y * 16.0).round() as i32);
            let colour = Scalar::new(bgr[0], bgr[1], bgr[2], 0.0);
            let r = (r * 16.0).round() as i32;
            imgproc::circle(img, at, r, colour, -1, imgproc::LINE_AA, 4).unwrap();
        };
        draw(
            &mut img,
            hole,
            m.centrifuge.hole_radius * cam.scale(),
            [25.0; 3],
        );
        draw(&mut img, seen, cap * cam.scale() * k, bgr);
        (img, seen)
    }

    /// What [`Detector::tube_axis`] makes of a cap's top found exactly.
    fn axis(m: &Machine, img: &Mat, seen: Point2<f64>, cap: f64) -> Point2<f64> {
        let d = Detector::new(m, Preset::Default);
        let mut gray = Mat::default();
        imgproc::cvt_color(img, &mut gray, imgproc::COLOR_BGR2GRAY, 0).unwrap();
        let g = Plane::new(&gray).unwrap();
        let fit = holes::Refined {
            center: seen,
            radius: cap * d.cam.scale() * d.cam.parallax(m.tubes.cap_rise_mm),
            quality: 1.0,
        };
        d.tube_axis(&g, &fit, d.hole_radius_px())
    }

    #[test]
    fn a_tube_stands_under_its_caps_top_not_where_the_top_images() {
        let m = crate::machine::load_machine(crate::machine::builtin("benchtop").unwrap()).unwrap();
        let hole = Point2::new(640.0 - 227.0, 380.0);
        let rise = m.tubes.cap_rise_mm;
        let yellow = [40.0, 210.0, 230.0];
        // A cap wider than the hole, at the machine's rise: the opening is hidden, and the
        // top is pushed about 3.7 px out by parallax.
        let (img, seen) = capped(&m, hole, 110.0, (6.2, yellow), rise);
        assert!((seen - hole).norm() > 3.0, "{}", (seen - hole).norm());
        let got = axis(&m, &img, seen, 6.2);
        assert!((got - hole).norm() < 0.3, "{got} for {hole}");
        // A cap narrower than the hole, twice as high as the machine says: the opening shows
        // round it and places the tube, whatever the cap's rise (within a px: where the cap
        // overhangs the opening, the dark gap between them narrows to nothing, and its edge
        // blurs inward). The top's image is 7.5 px out, and the machine's rise would leave
        // half of that.
        let (img, seen) = capped(&m, hole, 190.0, (4.4, yellow), 2.0 * rise);
        let got = axis(&m, &img, seen, 4.4);
        assert!((got - hole).norm() < 1.0, "{got} for {hole}");
        // The known weakness: a wide cap darker than the bucket has an edge that is dark
        // inside, like the opening's, and part of it passes for the opening. Still nearer
        // than the top's image.
        let purple = [200.0, 60.0, 170.0];
        let (img, seen) = capped(&m, hole, 190.0, (6.2, purple), rise);
        let got = axis(&m, &img, seen, 6.2);
        assert!((got - hole).norm() < 1.5, "{got} for {hole}");
    }

    #[test]
    fn a_grey_disc_is_a_clear_cap_only_with_a_highlight_or_the_light_to_show_it() {
        // Flat and grey, as bright as a lit recess can be: clear, but not to act on.
        let flat = read(150.0, |img| disc(img, 31, [110.0; 3]));
        assert!(
            flat.occupied && flat.color == Some("clear"),
            "{:?}",
            flat.color
        );
        assert!(flat.confidence < LOW_CONFIDENCE, "{}", flat.confidence);
        // The same disc with a cap's highlight on it.
        let glossy = read(150.0, |img| {
            disc(img, 31, [110.0; 3]);
            disc(img, 8, [235.0; 3]);
        });
        assert!(glossy.occupied && glossy.color == Some("clear"));
        assert!(glossy.confidence >= LOW_CONFIDENCE, "{}", glossy.confidence);
        // Flat, but lit to its darkest part like the scene's light surfaces: a cap.
        let bright = read(150.0, |img| disc(img, 31, [145.0; 3]));
        assert!(bright.occupied && bright.color == Some("clear"));
        assert!(bright.confidence >= LOW_CONFIDENCE, "{}", bright.confidence);
    }

    #[test]
    fn colour_on_a_holes_wall_around_a_grey_centre_is_not_a_cap() {
        let green = [40.0, 170.0, 60.0];
        // A green wall (an empty hole in a green bucket) around a grey floor in shadow: an
        // empty hole, and never a green cap.
        let wall = read(110.0, |img| {
            disc(img, 28, green);
            disc(img, 18, [45.0; 3]);
        });
        assert_no_sure_cap(&wall, "a green wall round a shadowed floor");
        // Lit like the scene's light surfaces, the grey centre is what a clear cap looks
        // like; the green round it is still the wall's, not the cap's.
        let lit = read(110.0, |img| {
            disc(img, 28, green);
            disc(img, 18, [120.0; 3]);
        });
        assert_ne!(lit.color, Some("green"), "{}", lit.confidence);
        // A green cap, colour to its centre.
        let cap = read(110.0, |img| disc(img, 28, green));
        assert_eq!(cap.color, Some("green"));
        assert!(cap.confidence >= LOW_CONFIDENCE, "{}", cap.confidence);
    }

    #[test]
    fn a_faint_rim_is_coherent_and_noise_and_a_straight_edge_are_not() {
        let mut rng = 7u64;
        let mut noise = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 33) % 9) as f64 - 4.0
        };
        let mut img =
            Mat::new_rows_cols_with_default(200, 200, core::CV_8UC1, Scalar::all(90.0)).unwrap();
        // A hole only 8 gray levels darker than its body, on noise of ±4, beside a bright
        // edge (a spoke) running down the frame.
        disc(&mut img, 31, [82.0; 3]);
        imgproc::rectangle(
            &mut img,
            core::Rect::new(150, 0, 50, 200),
            Scalar::all(230.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        for y in 0..200 {
            for x in 0..200 {
                let v = img.at_2d_mut::<u8>(y, x).unwrap();
                *v = (*v as f64 + noise()).clamp(0.0, 255.0) as u8;
            }
        }
        let g = Plane::new(&img).unwrap();
        let at = |x: f64, y: f64| holes::ring_coherence(&g, Point2::new(x, y), 31.0).unwrap();
        let rim = at(100.0, 100.0);
        assert!(rim > 0.5, "{rim}");
        // A circle that only grazes the spoke's edge, and one on plain noise.
        assert!(
            at(150.0 - 31.0 * 0.7, 40.0) < 0.3,
            "{}",
            at(150.0 - 31.0 * 0.7, 40.0)
        );
        assert!(at(45.0, 160.0) < 0.3, "{}", at(45.0, 160.0));
        // Off the frame: nothing to say.
        assert!(holes::ring_coherence(&g, Point2::new(10.0, 10.0), 31.0).is_none());
    }

    #[test]
    fn a_yellow_cap_of_its_surfaces_gray_stands_out_where_colour_darkens() {
        // Yellow (BGR 30, 200, 230) has the gray of a light grey surface near 190.
        let mut img =
            Mat::new_rows_cols_with_default(200, 200, core::CV_8UC3, Scalar::all(190.0)).unwrap();
        disc(&mut img, 31, [30.0, 200.0, 230.0]);
        let mut gray = Mat::default();
        imgproc::cvt_color(&img, &mut gray, imgproc::COLOR_BGR2GRAY, 0).unwrap();
        let out = edge_gray(&img, &gray).unwrap();
        let (inside, outside) = (
            *out.at_2d::<u8>(100, 100).unwrap() as f64,
            *out.at_2d::<u8>(100, 160).unwrap() as f64,
        );
        let plain = (*gray.at_2d::<u8>(100, 100).unwrap() as f64 - 190.0).abs();
        assert!(
            plain < 5.0,
            "in gray the cap is {plain} levels off its surface"
        );
        assert!(outside == 190.0, "grey keeps its gray: {outside}");
        assert!(
            outside - inside > 80.0,
            "{inside} inside, {outside} outside"
        );
    }

    #[test]
    fn a_cap_clipped_in_a_channel_all_over_is_still_a_coloured_cap() {
        // A bright yellow cap whose red channel is clipped everywhere on it.
        let cap = read(150.0, |img| disc(img, 31, [40.0, 235.0, 255.0]));
        assert!(cap.occupied, "{:?}", cap.color);
        assert_eq!(cap.color, Some("yellow"));
    }

    #[test]
    fn a_white_frame_round_a_hole_sets_the_light_in_a_dark_scene() {
        // A black scene; round the hole (r 31) a white square frame 8 px wide, from 1.3 to
        // 1.55 hole radii out: a small share of the scene, a large one of the hole's side.
        let mut img =
            Mat::new_rows_cols_with_default(200, 200, core::CV_8UC1, Scalar::all(25.0)).unwrap();
        for (half, gray) in [(48, 230.0), (40, 25.0)] {
            let r = core::Rect::new(100 - half, 100 - half, 2 * half, 2 * half);
            imgproc::rectangle(&mut img, r, Scalar::all(gray), -1, imgproc::LINE_8, 0).unwrap();
        }
        disc(&mut img, 31, [60.0; 3]);
        let g = Plane::new(&img).unwrap();
        let light = local_light(&g, Point2::new(100.0, 100.0), 31.0);
        assert!(light > 200.0, "{light}");
        // Beside a hole with nothing light round it, the level stays the scene's.
        assert!(local_light(&g, Point2::new(30.0, 170.0), 8.0) < 30.0);
    }

    #[test]
    fn a_slope_of_light_is_no_texture_and_ridges_are() {
        let at: Vec<(f64, f64)> = (-8..=8)
            .flat_map(|y| (-8..=8).map(move |x| (x as f64, y as f64)))
            .collect();
        // Glare falling off across the hole: 6 gray levels a px.
        let slope: Vec<f64> = at.iter().map(|(x, y)| 90.0 + 6.0 * x - 2.0 * y).collect();
        assert!(planar_residual(&at, &slope) < 1e-6);
        // The same slope with ridges of ±10 on it.
        let ridged: Vec<f64> = at
            .iter()
            .zip(&slope)
            .map(|((x, _), v)| {
                v + if (*x as i64).rem_euclid(2) == 0 {
                    10.0
                } else {
                    -10.0
                }
            })
            .collect();
        let r = planar_residual(&at, &ridged);
        assert!((r - 10.0).abs() < 0.5, "{r}");
        // Too few points for a plane: the plain spread.
        assert!((planar_residual(&[(0.0, 0.0), (1.0, 0.0)], &[4.0, 8.0]) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn glare_beside_a_hole_or_a_clipped_centre_leaves_its_reading_unsure() {
        // A lamp's reflection lying across an empty hole and out over the surface beside it.
        let glare = |img: &mut Mat| {
            let white = Scalar::all(255.0);
            imgproc::circle(img, Point::new(115, 100), 36, white, -1, imgproc::LINE_8, 0).unwrap();
        };
        let empty = read(120.0, |img| {
            disc(img, 31, [25.0; 3]);
            glare(img);
        });
        assert_no_sure_cap(&empty, "glare across an empty hole");
        // A clear cap's own gloss, the surface beside it plain: a sure clear cap.
        let gloss = read(120.0, |img| {
            disc(img, 31, [170.0; 3]);
            let white = Scalar::all(255.0);
            imgproc::circle(img, Point::new(108, 96), 8, white, -1, imgproc::LINE_8, 0).unwrap();
        });
        assert_eq!(gloss.color, Some("clear"));
        assert!(gloss.confidence >= LOW_CONFIDENCE, "{}", gloss.confidence);
        // A pale cap clipped in red all over its centre: a red one washed out is as pale.
        let washed = read(235.0, |img| disc(img, 31, [200.0, 200.0, 255.0]));
        assert_eq!(washed.color, Some("pink"));
        assert!(washed.confidence < LOW_CONFIDENCE, "{}", washed.confidence);
    }

    #[test]
    fn pink_is_told_from_red_by_paleness_and_a_highlight_leaves_it_unsure() {
        // Saturated, well inside red's hues: red, sure.
        let (name, sure) = name_hue(2.0, 0.85, false, false);
        assert_eq!(name, "red");
        assert!(sure >= 1.0);
        // The same hue, pale: pink, sure (a renderer's tone curve turns pink's hue to red's).
        let (name, sure) = name_hue(2.0, 0.4, false, false);
        assert_eq!(name, "pink");
        assert!(sure >= 1.0);
        // Pale with a highlight: glare whitens red as much; unsure.
        let (name, sure) = name_hue(2.0, 0.4, true, false);
        assert_eq!(name, "red");
        assert!(sure < LOW_CONFIDENCE);
        // Pale where it may be washed out (glare beside it, a clipped centre), with no
        // highlight: pink as read, unsure; saturated red stays sure, as washing out never
        // saturates.
        let (name, sure) = name_hue(2.0, 0.4, false, true);
        assert_eq!(name, "pink");
        assert!(sure < LOW_CONFIDENCE);
        let (name, sure) = name_hue(2.0, 0.85, false, true);
        assert_eq!(name, "red");
        assert!(sure >= 1.0);
        // Near the line between the two, unsure.
        assert!(name_hue(2.0, 0.6, false, false).1 < LOW_CONFIDENCE);
        // Pink's own hues are pink however saturated.
        assert_eq!(name_hue(330.0, 0.9, false, false).0, "pink");
        // Purple's edge with pink lies at 305 degrees, unsure close to it.
        assert_eq!(
            name_hue(290.0, 0.6, false, false),
            ("purple", 15.0 / HUE_MARGIN)
        );
        let (name, sure) = name_hue(307.0, 0.6, false, false);
        assert_eq!(name, "pink");
        assert!(sure < LOW_CONFIDENCE);
    }
}
