//! Finding circular edges: the hole finder's circle-and-edge stage.
//!
//! Nothing here knows what a bucket, a rim or a rotor looks like. It knows one thing: a hole
//! (or a cap over it) has a circular edge of a known radius, darker or brighter inside than
//! out. Two steps:
//! - **Votes** (`votes`): every strong gradient votes for the centres it could belong to,
//!   along its gradient line at each radius of the window, on both sides, as OpenCV's
//!   `HOUGH_GRADIENT` does; a circle's edge piles its votes on its centre, whatever colour
//!   and shape surround it. Peaks of the smoothed accumulator are candidate centres.
//! - **Refinement** ([`refine_circle`]): from a candidate centre, rays find the edge to
//!   sub-pixel precision (the gradient's peak along each ray, one polarity for all rays, so
//!   the hole's edge and a cap's edge inside it are never mixed), and a circle is fitted
//!   with the rays that met something else (a hinge tab, glare, a label) trimmed away.

use std::cell::RefCell;
use std::f64::consts::TAU;
use std::sync::OnceLock;

use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat, Rect, Size};
use opencv::imgproc;
use opencv::prelude::*;

use super::{Context, VisionError};

/// A circular edge found in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, px (x right, y down).
    pub center: [f64; 2],
    pub radius: f64,
    /// 0..1: the share of rays that met the edge where the circle says (after trimming).
    pub score: f64,
}

/// An 8-bit image's bytes, sampled without copies.
pub(crate) struct Plane<'a> {
    data: &'a [u8],
    pub(crate) width: usize,
    pub(crate) height: usize,
    channels: usize,
}

impl<'a> Plane<'a> {
    pub(crate) fn new(m: &'a Mat) -> Result<Self, VisionError> {
        if !m.is_continuous() || m.depth() != core::CV_8U {
            return Err(VisionError::OpenCv {
                during: "reading pixels",
                message: "the image is not a continuous 8-bit image".into(),
            });
        }
        Ok(Plane {
            data: m.data_bytes().during("reading pixels")?,
            width: m.cols().max(0) as usize,
            height: m.rows().max(0) as usize,
            channels: m.channels().max(1) as usize,
        })
    }

    pub(crate) fn inside(&self, p: Point2<f64>) -> bool {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x < self.width.saturating_sub(1) as f64
            && p.y < self.height.saturating_sub(1) as f64
    }

    /// Bilinear sample of channel `ch`; `None` outside the image.
    #[inline]
    pub(crate) fn at(&self, p: Point2<f64>, ch: usize) -> Option<f64> {
        self.inside(p).then(|| self.bilinear(p, ch))
    }

    /// Bilinear sample of channel `ch` at a point [`Plane::inside`] the image (elsewhere a
    /// meaningless value, or a panic: callers check first).
    ///
    /// This is the refinement's inner loop (a hundred thousand samples and more per frame).
    /// Inside the image the coordinates are non-negative and below `i32::MAX` (OpenCV's
    /// sizes are `i32`), so truncating to `i32` is `floor`, exactly, and much cheaper than
    /// calling `floor` or converting to and from `usize`.
    #[inline]
    fn bilinear(&self, p: Point2<f64>, ch: usize) -> f64 {
        let (x0, y0) = (p.x as i32, p.y as i32);
        let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
        let (c, row) = (self.channels, self.width * self.channels);
        let i = (y0 as usize * self.width + x0 as usize) * c + ch;
        let q = &self.data[i..=i + row + c];
        let (tl, tr, bl, br) = (q[0] as f64, q[c] as f64, q[row] as f64, q[row + c] as f64);
        let top = tl * (1.0 - fx) + tr * fx;
        let bottom = bl * (1.0 - fx) + br * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// Nearest sample of the first three channels (BGR).
    pub(crate) fn px(&self, p: Point2<f64>) -> Option<[u8; 3]> {
        if !self.inside(p) || self.channels < 3 {
            return None;
        }
        let i = (p.y.round() as usize * self.width + p.x.round() as usize) * self.channels;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }
}

/// Algebraic (Kåsa) least-squares circle through points.
pub(crate) fn fit_circle(points: &[Point2<f64>]) -> Option<(Point2<f64>, f64)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.x).sum::<f64>() / n,
        points.iter().map(|p| p.y).sum::<f64>() / n,
    );
    let (mut suu, mut svv, mut suv, mut suuu, mut svvv, mut suvv, mut svuu) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (u, v) = (p.x - mx, p.y - my);
        suu += u * u;
        svv += v * v;
        suv += u * v;
        suuu += u * u * u;
        svvv += v * v * v;
        suvv += u * v * v;
        svuu += v * u * u;
    }
    let det = suu * svv - suv * suv;
    if det.abs() < 1e-9 {
        return None;
    }
    let b1 = 0.5 * (suuu + suvv);
    let b2 = 0.5 * (svvv + svuu);
    let uc = (b1 * svv - b2 * suv) / det;
    let vc = (b2 * suu - b1 * suv) / det;
    let r = (uc * uc + vc * vc + (suu + svv) / n).sqrt();
    r.is_finite().then(|| (Point2::new(mx + uc, my + vc), r))
}

/// The centre-vote accumulator of a region of an image.
pub(crate) struct Votes {
    /// The region's top-left corner in the image.
    pub(crate) origin: [i32; 2],
    /// Image px per accumulator cell.
    pub(crate) scale: f64,
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// Smoothed votes, normalised so that a perfect, sharp circle of the window's mean
    /// radius scores about 1 at its centre.
    pub(crate) acc: Vec<f32>,
}

impl Votes {
    /// The votes at an image point (bilinear); 0 outside the region.
    pub(crate) fn at(&self, p: Point2<f64>) -> f64 {
        let (x, y) = (
            (p.x - self.origin[0] as f64) / self.scale,
            (p.y - self.origin[1] as f64) / self.scale,
        );
        if x < 0.0 || y < 0.0 || x >= (self.width - 1) as f64 || y >= (self.height - 1) as f64 {
            return 0.0;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let a = &self.acc;
        let top = a[i] * (1.0 - fx) + a[i + 1] * fx;
        let bottom = a[i + self.width] * (1.0 - fx) + a[i + self.width + 1] * fx;
        (top * (1.0 - fy) + bottom * fy) as f64
    }

    /// The highest vote within `reach` px of `p` (on a 1 px grid), and where it is.
    pub(crate) fn max_near(&self, p: Point2<f64>, reach: f64) -> (f64, Point2<f64>) {
        let mut best = (self.at(p), p);
        let k = reach.ceil() as i32;
        for dy in -k..=k {
            for dx in -k..=k {
                let (dx, dy) = (dx as f64, dy as f64);
                if dx * dx + dy * dy > reach * reach {
                    continue;
                }
                let q = p + Vector2::new(dx, dy);
                let v = self.at(q);
                if v > best.0 {
                    best = (v, q);
                }
            }
        }
        best
    }

    /// Local maxima (3x3, strictly above `floor`), best first, at most `max`, each at least
    /// `min_dist` px from every better one; `keep` filters them by image position.
    pub(crate) fn peaks(
        &self,
        floor: f64,
        min_dist: f64,
        max: usize,
        keep: impl Fn(Point2<f64>) -> bool,
    ) -> Vec<(Point2<f64>, f64)> {
        let (w, h) = (self.width, self.height);
        let a = &self.acc;
        let mut cands: Vec<(Point2<f64>, f64)> = Vec::new();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let i = y * w + x;
                let v = a[i];
                if (v as f64) <= floor {
                    continue;
                }
                let neighbours = [
                    i - w - 1,
                    i - w,
                    i - w + 1,
                    i - 1,
                    i + 1,
                    i + w - 1,
                    i + w,
                    i + w + 1,
                ];
                // Ties go to the first in scan order, so a flat top gives one peak.
                if neighbours
                    .iter()
                    .enumerate()
                    .any(|(k, &j)| a[j] > v || (k < 4 && a[j] == v))
                {
                    continue;
                }
                // Sub-pixel position by a parabola through the neighbours on each axis.
                let sub = |l: f32, c: f32, r: f32| -> f64 {
                    let d = l - 2.0 * c + r;
                    if d.abs() < 1e-9 {
                        0.0
                    } else {
                        (0.5 * (l - r) / d).clamp(-0.5, 0.5) as f64
                    }
                };
                let p = Point2::new(
                    self.origin[0] as f64 + self.scale * (x as f64 + sub(a[i - 1], v, a[i + 1])),
                    self.origin[1] as f64 + self.scale * (y as f64 + sub(a[i - w], v, a[i + w])),
                );
                if keep(p) {
                    cands.push((p, v as f64));
                }
            }
        }
        cands.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut out: Vec<(Point2<f64>, f64)> = Vec::new();
        for c in cands {
            if out.len() >= max {
                break;
            }
            if out.iter().all(|o| (o.0 - c.0).norm() >= min_dist) {
                out.push(c);
            }
        }
        out
    }
}

/// Casts the centre votes of the circular edges with a radius in `radius` (px) inside
/// `region` of the 8-bit gray image; `keep` says which edge pixels may vote (image
/// coordinates), so a caller that knows where holes can be spends no time elsewhere.
/// Circles larger than 16 px vote at half resolution: candidates need no more, and
/// [`refine`] measures at full resolution.
pub(crate) fn votes(
    gray: &Mat,
    region: Rect,
    radius: [f64; 2],
    keep: impl Fn(f64, f64) -> bool,
) -> Result<Votes, VisionError> {
    let full = Rect::new(0, 0, gray.cols(), gray.rows());
    let region = region & full;
    let scale = if radius[0] >= 16.0 { 2.0 } else { 1.0 };
    let empty = |w: usize, h: usize| Votes {
        origin: [region.x, region.y],
        scale,
        width: w.max(2),
        height: h.max(2),
        acc: vec![0.0; w.max(2) * h.max(2)],
    };
    let diagonal = ((region.width as f64).powi(2) + (region.height as f64).powi(2)).sqrt();
    if region.width < 16
        || region.height < 16
        || radius[0].partial_cmp(&radius[1]) == Some(std::cmp::Ordering::Greater)
        || radius.iter().any(|r| r.is_nan())
        || radius[1] < 1.0
        || radius[0] > diagonal
    {
        return Ok(empty(0, 0));
    }
    let radius = [radius[0].max(1.0), radius[1].min(diagonal)];
    let sub = Mat::roi(gray, region).during("cutting the region")?;
    // Buffers reused from call to call (see [`VoteScratch`]); a `keep` that itself casts
    // votes gets fresh ones.
    VOTE_SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut scratch) => votes_with(&mut scratch, &sub, region, scale, radius, &keep),
        Err(_) => votes_with(
            &mut VoteScratch::default(),
            &sub,
            region,
            scale,
            radius,
            &keep,
        ),
    })
}

/// Buffers that [`votes`] reuses from one call (one frame) to the next on a thread. Buffers
/// of this size (a few hundred KB each) come fresh from the kernel on every call otherwise,
/// and faulting their pages in cost about as much as the arithmetic on them.
#[derive(Default)]
struct VoteScratch {
    smooth: Mat,
    gx: Mat,
    gy: Mat,
    blurred: Mat,
    /// Raw votes, before smoothing.
    raw: Vec<f32>,
    /// Candidate voters (index, gradient magnitude) and their magnitudes for the ranks.
    mags: Vec<(usize, f32)>,
    sorted: Vec<f32>,
}

thread_local! {
    static VOTE_SCRATCH: RefCell<VoteScratch> = RefCell::new(VoteScratch::default());
}

/// [`votes`] on the region `sub` (at `region` in the image), with its buffers in `s`.
fn votes_with(
    s: &mut VoteScratch,
    sub: &impl core::ToInputArray,
    region: Rect,
    scale: f64,
    radius: [f64; 2],
    keep: impl Fn(f64, f64) -> bool,
) -> Result<Votes, VisionError> {
    let VoteScratch {
        smooth,
        gx,
        gy,
        blurred,
        raw: acc,
        mags,
        sorted,
    } = s;
    if scale > 1.0 {
        imgproc::pyr_down(sub, smooth, Size::new(0, 0), core::BORDER_REPLICATE)
            .during("halving the region")?;
    } else {
        imgproc::gaussian_blur(
            sub,
            smooth,
            Size::new(0, 0),
            1.2,
            1.2,
            core::BORDER_REPLICATE,
        )
        .during("smoothing")?;
    }
    let (w, h) = (smooth.cols() as usize, smooth.rows() as usize);
    for (out, dx, dy) in [(&mut *gx, 1, 0), (&mut *gy, 0, 1)] {
        imgproc::sobel(
            &*smooth,
            out,
            core::CV_32F,
            dx,
            dy,
            3,
            0.125 * scale,
            0.0,
            core::BORDER_REPLICATE,
        )
        .during("gradients")?;
    }
    let gx = gx.data_typed::<f32>().during("reading gradients")?;
    let gy = gy.data_typed::<f32>().during("reading gradients")?;

    // Which pixels vote: gradients well above the region's typical texture and noise (8-bit
    // gray units per image px).
    // (Cell indices fit in i32, OpenCV's size type; converting through it is exact and
    // much cheaper than from usize.)
    let to_image = |x: usize, y: usize| {
        (
            region.x as f64 + scale * x as i32 as f64,
            region.y as f64 + scale * y as i32 as f64,
        )
    };
    mags.clear();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let m2 = gx[i] * gx[i] + gy[i] * gy[i];
            // sqrt is monotonic: at most 4 means a magnitude of at most 2.
            if m2 <= 4.0 {
                continue;
            }
            let m = m2.sqrt();
            if m > 2.0 {
                let (ix, iy) = to_image(x, y);
                if keep(ix, iy) {
                    mags.push((i, m));
                }
            }
        }
    }
    acc.clear();
    acc.resize(w * h, 0.0);
    if !mags.is_empty() {
        sorted.clear();
        sorted.extend(mags.iter().map(|m| m.1));
        let k80 = (sorted.len() * 4) / 5;
        let k98 = (sorted.len() * 49) / 50;
        let (_, &mut t80, _) = sorted.select_nth_unstable_by(k80, f32::total_cmp);
        let (_, &mut t98, _) = sorted.select_nth_unstable_by(k98, f32::total_cmp);
        let floor = t80.max(3.0);
        let cap = t98.max(floor + 1.0);
        let (r0, r1) = (radius[0].max(1.0) / scale, radius[1] / scale);
        // One vote per cell of radius, at most 64 (a window wider than that votes coarser).
        let steps = ((r1 - r0).ceil() as usize).clamp(1, 64);
        let radii: Vec<f32> = (0..=steps)
            .map(|s| (r0 + (r1 - r0) * s as f64 / steps as f64) as f32)
            .collect();
        for &(i, m) in mags.iter() {
            if m < floor {
                continue;
            }
            // A weight that saturates: one glare edge does not outvote a whole hole.
            let wgt = (m.min(cap) - floor * 0.5) / (cap - floor * 0.5);
            let (ux, uy) = (gx[i] / m, gy[i] / m);
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            for &r in &radii {
                for sign in [-1f32, 1.0] {
                    let cx = x + sign * r * ux;
                    let cy = y + sign * r * uy;
                    if cx < 0.0 || cy < 0.0 {
                        continue;
                    }
                    // Rounding the non-negative cell position (through i32, which is
                    // cheaper than straight to usize and the same below 2^31; beyond, both
                    // land outside the region).
                    let (ix, iy) = ((cx + 0.5) as i32 as usize, (cy + 0.5) as i32 as usize);
                    if ix < w && iy < h {
                        acc[iy * w + ix] += wgt;
                    }
                }
            }
        }
    }
    // Smooth (an edge's votes spread over a cell or two) and normalise: a sharp circle of
    // radius r has about 2πr/scale voting cells on each of two rows of an edge.
    let m = Mat::new_rows_cols_with_data(h as i32, w as i32, acc.as_slice())
        .during("the vote accumulator")?;
    let sigma = 1.5 / scale;
    imgproc::gaussian_blur(
        &m,
        blurred,
        Size::new(0, 0),
        sigma,
        sigma,
        core::BORDER_CONSTANT,
    )
    .during("smoothing the votes")?;
    let norm = (2.0 * TAU * 0.5 * (radius[0] + radius[1]) / scale) as f32 * 0.2 / scale as f32;
    let acc: Vec<f32> = blurred
        .data_typed::<f32>()
        .during("reading the votes")?
        .iter()
        .map(|v| v / norm)
        .collect();
    Ok(Votes {
        origin: [region.x, region.y],
        scale,
        width: w,
        height: h,
        acc,
    })
}

/// Angles at which [`ring_coherence`] reads a circle's edge.
const RING_ANGLES: usize = 32;

/// How much a circle of radius `r` about `c` looks like an edge of one polarity: the sum of
/// the gray's radial steps across it (2 px wide, at [`RING_ANGLES`] angles) over the sum of
/// their sizes plus a noise allowance, so 0..1. A hole's rim, however faint against its
/// surround, keeps one sign all the way round and scores high; texture, noise and a
/// straight edge that grazes the circle cancel or cover a part of it only. It needs no
/// threshold on how strong an edge is, which is what a faint hole beside bright spokes
/// lacks. `None` where the circle leaves the image.
pub(crate) fn ring_coherence(g: &Plane<'_>, c: Point2<f64>, r: f64) -> Option<f64> {
    // Gray units: a step this small is as likely noise as edge.
    const NOISE: f64 = 3.0;
    static DIRS: OnceLock<[Vector2<f64>; RING_ANGLES]> = OnceLock::new();
    let dirs = DIRS.get_or_init(|| {
        std::array::from_fn(|k| {
            let a = TAU * (k as f64 + 0.5) / RING_ANGLES as f64;
            Vector2::new(a.cos(), a.sin())
        })
    });
    let (mut sum, mut size) = (0.0, 0.0);
    for u in dirs {
        let step = g.at(c + u * (r + 1.0), 0)? - g.at(c + u * (r - 1.0), 0)?;
        sum += step;
        size += step.abs();
    }
    Some(sum.abs() / (size + NOISE * RING_ANGLES as f64))
}

/// A refined circle with what the refinement saw.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Refined {
    pub(crate) center: Point2<f64>,
    pub(crate) radius: f64,
    /// Share of rays kept after trimming.
    pub(crate) quality: f64,
}

const RAYS: usize = 48;

/// The rays' unit directions: ray `k` at angle τ (k + ¼) / `RAYS`.
fn ray_dirs() -> &'static [Vector2<f64>; RAYS] {
    static DIRS: OnceLock<[Vector2<f64>; RAYS]> = OnceLock::new();
    DIRS.get_or_init(|| {
        std::array::from_fn(|k| {
            let a = TAU * (k as f64 + 0.25) / RAYS as f64;
            Vector2::new(a.cos(), a.sin())
        })
    })
}

/// The edges along `RAYS` rays from one centre: each ray's edges of each polarity (0:
/// rising, dark inside; 1: falling, bright inside), as the sub-pixel radius and strength of
/// each local peak of the outward derivative, nearest first. Kept flat in one buffer, and
/// reused from pass to pass, because [`refine`] runs many times per frame.
#[derive(Default)]
struct Rays {
    /// Per ray: `None` when it leaves the image, else the ends of its polarity-0 edges and
    /// of its polarity-1 edges in `edges` (polarity 0 starts where the previous ray ends).
    spans: Vec<Option<(usize, usize)>>,
    edges: Vec<(f64, f64)>,
    /// Scratch: the radii of a ray's samples, its profile and the profile's derivative.
    radii: Vec<f64>,
    prof: Vec<f64>,
    deriv: Vec<f64>,
}

impl Rays {
    /// Every ray's edges of each polarity, in ray order; `None` for a ray that left the
    /// image.
    fn all(&self) -> impl Iterator<Item = Option<[&[(f64, f64)]; 2]>> + '_ {
        let mut start = 0;
        self.spans.iter().map(move |s| {
            let (mid, end) = (*s)?;
            let out = [&self.edges[start..mid], &self.edges[mid..end]];
            start = end;
            Some(out)
        })
    }

    /// Finds the edges along the rays from `c` between radii `lo` and `hi`. With `focus`
    /// (polarity, radius, window) it finds only what [`fit_edges`] with those arguments
    /// looks at, the edges of that polarity within `window` of that radius, and samples
    /// only that stretch of each ray (a ray that leaves the image elsewhere still counts as
    /// leaving it).
    fn cast(
        &mut self,
        g: &Plane<'_>,
        c: Point2<f64>,
        lo: f64,
        hi: f64,
        focus: Option<(usize, f64, f64)>,
    ) {
        let n = ((hi - lo) * 2.0).ceil().max(2.0) as usize;
        let step = (hi - lo) / n as f64;
        // The profile's samples: one step before `lo` and one after `hi`, for the
        // derivative at the ends. The derivative has n + 1 values, d[t] at radius
        // lo + t·step; an edge at t lies within half a step of that radius.
        self.radii.clear();
        self.radii
            .extend((0..n + 3).map(|j| lo + (j as f64 - 1.0) * step));
        let bound = |x: f64| (x.max(0.0) as usize).min(n + 1);
        let (pols, t0, t1) = match focus {
            None => (0..2, 0, n + 1),
            Some((pol, want, window)) => (
                pol..pol + 1,
                bound(((want - window - lo) / step - 0.5).floor() - 1.0),
                bound(((want + window - lo) / step + 0.5).ceil() + 2.0),
            ),
        };
        self.prof.clear();
        self.prof.resize(n + 3, 0.0);
        self.deriv.clear();
        self.deriv.resize(n + 1, 0.0);
        self.spans.clear();
        self.edges.clear();
        // Every sample lies within hi + step of `c` along its ray and 1 px across it: when
        // a square a px wider than that is inside the image, so is every sample.
        let reach = Vector2::new(1.0, 1.0) * (hi + step + 2.0);
        let inside = g.inside(c - reach) && g.inside(c + reach);
        for dir in ray_dirs() {
            let span = self.cast_one(g, c, *dir, step, inside, pols.clone(), [t0, t1]);
            self.spans.push(span);
        }
    }

    /// One ray: appends its edges of polarities `pols` at derivative indices within
    /// `t`, and returns their span; `None` (appending nothing) when the ray leaves the
    /// image. `inside`: every sample of the ray is known to be inside.
    #[allow(clippy::too_many_arguments)]
    fn cast_one(
        &mut self,
        g: &Plane<'_>,
        c: Point2<f64>,
        dir: Vector2<f64>,
        step: f64,
        inside: bool,
        pols: std::ops::Range<usize>,
        t: [usize; 2],
    ) -> Option<(usize, usize)> {
        let tan = Vector2::new(-dir.y, dir.x);
        let len = self.deriv.len();
        // The derivative at t[0] - 1 ..= t[1] (for the neighbours of each peak), from the
        // profile at t[0] - 1 ..= t[1] + 2.
        let (d0, d1) = (t[0].saturating_sub(1), (t[1] + 1).min(len));
        let (s0, s1) = (d0, d1 + 2);
        if !inside {
            // Off the image anywhere, even where nothing is measured: the whole ray is
            // out, as it is without a focus.
            let out = |r: &f64| {
                let p = c + dir * *r;
                !(g.inside(p - tan) && g.inside(p) && g.inside(p + tan))
            };
            if self.radii.iter().any(out) {
                return None;
            }
        }
        for j in s0..s1 {
            let p = c + dir * self.radii[j];
            // Three samples across the ray, against noise.
            self.prof[j] = 0.25 * g.bilinear(p - tan, 0)
                + 0.5 * g.bilinear(p, 0)
                + 0.25 * g.bilinear(p + tan, 0);
        }
        for i in d0..d1 {
            self.deriv[i] = (self.prof[i + 2] - self.prof[i]) / (2.0 * step);
        }
        let d = &self.deriv;
        let lo = self.radii[1];
        let mut mid = self.edges.len();
        for pol in pols {
            let sign = if pol == 0 { 1.0 } else { -1.0 };
            for j in t[0]..t[1] {
                let v = sign * d[j];
                let l = if j > 0 { sign * d[j - 1] } else { f64::MIN };
                let r = if j + 1 < len {
                    sign * d[j + 1]
                } else {
                    f64::MIN
                };
                if v <= 1.0 || v < l || v <= r {
                    continue;
                }
                let off = if j > 0 && j + 1 < len {
                    let den = l - 2.0 * v + r;
                    if den.abs() > 1e-9 {
                        (0.5 * (l - r) / den).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                } else {
                    0.0
                };
                self.edges.push((lo + (j as f64 + off) * step, v));
            }
            if pol == 0 {
                mid = self.edges.len();
            }
        }
        Some((mid, self.edges.len()))
    }
}

/// The edges that most rays agree on: up to `k` (polarity, radius px, weight) piles of the
/// rays' edges, weighted by strength and by `prior` (a radius to expect), best first, each
/// at least 2 px from a better one of its polarity.
fn consensus(
    rays: &Rays,
    lo: f64,
    hi: f64,
    prior: Option<f64>,
    k: usize,
) -> Vec<(usize, f64, f64)> {
    let bins = ((hi - lo) / 0.5).ceil() as usize + 1;
    let mut piles: Vec<(usize, f64, f64)> = Vec::new();
    let mut own = vec![0.0f64; bins];
    for pol in 0..2 {
        let mut h = vec![0.0; bins];
        for r in rays.all().flatten() {
            // Each ray counts once per bin: its strongest edge there.
            own.fill(0.0);
            for &(rad, v) in r[pol] {
                let b = (((rad - lo) / 0.5).round().max(0.0) as usize).min(bins - 1);
                own[b] = own[b].max(v.sqrt());
            }
            for (x, o) in h.iter_mut().zip(&own) {
                *x += o;
            }
        }
        // Smooth over ±1 px: an edge's radius wobbles with the centre's error.
        let sm: Vec<f64> = (0..bins)
            .map(|b| {
                let r = lo + b as f64 * 0.5;
                let w = prior.map_or(1.0, |p| (-0.5 * ((r - p) / (0.3 * p)).powi(2)).exp());
                w * h[b.saturating_sub(2)..(b + 3).min(bins)]
                    .iter()
                    .sum::<f64>()
            })
            .collect();
        // A pile at the window's bound is the slope of an edge outside it: not a peak.
        for b in 1..bins.saturating_sub(1) {
            let (l, r) = (sm[b - 1], sm[b + 1]);
            if sm[b] > 0.0 && sm[b] >= l && sm[b] > r {
                piles.push((pol, lo + b as f64 * 0.5, sm[b]));
            }
        }
    }
    piles.sort_by(|a, b| b.2.total_cmp(&a.2));
    let mut out: Vec<(usize, f64, f64)> = Vec::new();
    for p in piles {
        if out.len() >= k {
            break;
        }
        if out.iter().all(|o| o.0 != p.0 || (o.1 - p.1).abs() >= 2.0) {
            out.push(p);
        }
    }
    out
}

/// Where along each ray from the rays' origin an edge is looked for: at one radius, or
/// where the ray crosses a circle already fitted (from an origin off its centre, the
/// edge's radius differs from ray to ray).
#[derive(Debug, Clone, Copy)]
enum Expect {
    Radius(f64),
    Circle(Point2<f64>, f64),
}

impl Expect {
    /// How far along the ray from `c` in direction `dir` (a unit vector).
    fn along(self, c: Point2<f64>, dir: &Vector2<f64>) -> Option<f64> {
        match self {
            Expect::Radius(r) => Some(r),
            Expect::Circle(fc, fr) => {
                // |c + t·dir − fc| = fr, the crossing ahead of c.
                let d = c - fc;
                let b = dir.dot(&d);
                let disc = b * b - (d.norm_squared() - fr * fr);
                let t = -b + disc.max(0.0).sqrt();
                (disc >= 0.0 && t > 0.0).then_some(t)
            }
        }
    }
}

/// Each ray's edge of polarity `pol` nearest where `want` expects it along the ray from
/// `c`, if one lies within `window` px of that: the edge's point and strength.
fn nearest_edges(
    rays: &Rays,
    c: Point2<f64>,
    pol: usize,
    want: Expect,
    window: f64,
) -> Vec<(Point2<f64>, f64)> {
    rays.all()
        .zip(ray_dirs())
        .filter_map(|(r, dir)| {
            let want = want.along(c, dir)?;
            let &(rad, v) = r?[pol]
                .iter()
                .filter(|(rad, _)| (rad - want).abs() <= window)
                .min_by(|a, b| (a.0 - want).abs().total_cmp(&(b.0 - want).abs()))?;
            Some((c + dir * rad, v))
        })
        .collect()
}

/// The circle through the rays' edges of polarity `pol` nearest where `want` expects them
/// (within `window` px) along the rays from `c`: fitted, with the outliers trimmed; the kept
/// share of rays.
fn fit_edges(
    rays: &Rays,
    c: Point2<f64>,
    pol: usize,
    want: Expect,
    window: f64,
) -> Option<(Point2<f64>, f64, f64)> {
    let pts = nearest_edges(rays, c, pol, want, window);
    if pts.len() < RAYS / 3 {
        return None;
    }
    let mut strengths: Vec<f64> = pts.iter().map(|p| p.1).collect();
    strengths.sort_by(f64::total_cmp);
    let med = strengths[strengths.len() / 2];
    let strong: Vec<Point2<f64>> = pts
        .iter()
        .filter(|p| p.1 >= 0.3 * med)
        .map(|p| p.0)
        .collect();
    let (mut fc, mut fr) = fit_circle(&strong)?;
    let mut kept = strong.len();
    for tol in [2.0, 1.2, 0.8] {
        let k: Vec<Point2<f64>> = strong
            .iter()
            .copied()
            .filter(|p| ((p - fc).norm() - fr).abs() < tol)
            .collect();
        if k.len() < RAYS / 4 {
            break;
        }
        (fc, fr) = fit_circle(&k)?;
        kept = k.len();
    }
    Some((fc, fr, kept as f64 / RAYS as f64))
}

/// The circle fitted to the edge most rays agree on, where a radius is expected
/// (`prior`). With none, the piles of the best one's polarity that hold at least
/// `OUTER_SHARE` of its weight are each fitted, and the circle that best parts the disc inside
/// it from the ring just outside ([`contrast`], times the fit's share of rays) wins: what lies
/// inside an object (a coin's relief, a cap's dome, a hole's inner wall) may pile up as high
/// as its boundary, but only the boundary has the ground on its other side.
fn fit_best(
    g: &Plane<'_>,
    rays: &Rays,
    c: Point2<f64>,
    (lo, hi): (f64, f64),
    prior: Option<f64>,
    window: f64,
) -> Option<(usize, Point2<f64>, f64)> {
    let piles = consensus(rays, lo, hi, prior, if prior.is_some() { 1 } else { 8 });
    let &(pol, want, w) = piles.first()?;
    if prior.is_some() {
        let (fc, fr, _) = fit_edges(rays, c, pol, Expect::Radius(want), window)?;
        return Some((pol, fc, fr));
    }
    // A pile's circle, followed round its edge from where the circle puts it on each ray:
    // from a start a few px off the centre, one edge spreads over several radii, and the
    // edges at the pile's radius alone are partly another's.
    let follow = |(mut fc, mut fr, mut q): (Point2<f64>, f64, f64)| {
        for _ in 0..2 {
            match fit_edges(rays, c, pol, Expect::Circle(fc, fr), window) {
                Some(f) if f.1 >= lo && f.1 <= hi => (fc, fr, q) = f,
                _ => break,
            }
        }
        (fc, fr, q)
    };
    // Each pile's circle as fitted and as followed round, whichever parts inside from
    // outside better: following moves a boundary's circle onto it, and nothing onto a
    // circle no boundary is on.
    let fits: Vec<(Point2<f64>, f64, f64)> = piles
        .iter()
        .filter(|p| p.0 == pol && p.2 >= OUTER_SHARE * w)
        .filter_map(|&(_, r, _)| fit_edges(rays, c, pol, Expect::Radius(r), window))
        .flat_map(|plain| [plain, follow(plain)])
        .filter_map(|(fc, fr, q)| Some((fc, fr, q * contrast(g, fc, fr)?)))
        .collect();
    fits.into_iter()
        .max_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(fc, fr, _)| (pol, fc, fr))
}

/// See [`fit_best`]: the piles worth a fit, as a share of the best one's weight.
const OUTER_SHARE: f64 = 0.35;

/// How far the circle (`c`, `r`) parts the disc inside it (five radii, 5/9 to 9/9 of
/// r − 1.5 px) from the ring just outside (r + 1.5 to r + 3.5 px): the difference of their
/// mean levels, over the rays' samples that lie in the image; `None` when too few do.
fn contrast(g: &Plane<'_>, c: Point2<f64>, r: f64) -> Option<f64> {
    let (mut inside, mut outside) = ((0.0, 0usize), (0.0, 0usize));
    for dir in ray_dirs() {
        for k in 5..10 {
            if let Some(v) = g.at(c + dir * ((r - 1.5).max(0.0) * k as f64 / 9.0), 0) {
                inside = (inside.0 + v, inside.1 + 1);
            }
        }
        for d in [1.5, 2.5, 3.5] {
            if let Some(v) = g.at(c + dir * (r + d), 0) {
                outside = (outside.0 + v, outside.1 + 1);
            }
        }
    }
    (inside.1 >= RAYS && outside.1 >= RAYS)
        .then(|| (inside.0 / inside.1 as f64 - outside.0 / outside.1 as f64).abs())
}

/// Refines the circle near `guess` with a radius in `radius`: rays from the current centre
/// find the edges, the radius and polarity most rays agree on is chosen, each ray's edge
/// nearest it is kept, a circle is fitted and the outliers trimmed; three passes.
pub(crate) fn refine(
    g: &Plane<'_>,
    guess: Point2<f64>,
    radius: [f64; 2],
    prior: Option<f64>,
) -> Option<Refined> {
    let diagonal = ((g.width * g.width + g.height * g.height) as f64).sqrt();
    let (lo, hi) = (radius[0].max(1.0), radius[1].min(diagonal));
    if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
        return None;
    }
    // Twice: the pile of edges most rays agree on (near the expected radius), fitted; the
    // second time from the first's centre, where the circle's edge piles up sharply.
    let window = (0.05 * hi).max(1.5);
    let mut c = guess;
    let (mut pol, mut r) = (0, 0.0);
    let mut rays = Rays::default();
    for _ in 0..2 {
        rays.cast(g, c, lo, hi, None);
        let (p, fc, fr) = fit_best(g, &rays, c, (lo, hi), prior, window)?;
        if fr < lo || fr > hi || (fc - guess).norm() > hi {
            return None;
        }
        (pol, c, r) = (p, fc, fr);
    }
    // Then once more on the same edge, tightly.
    rays.cast(g, c, lo, hi, Some((pol, r, 1.0)));
    let (c, r, q) = fit_edges(&rays, c, pol, Expect::Radius(r), 1.0)?;
    if r < lo || r > hi || (c - guess).norm() > hi {
        return None;
    }
    Some(Refined {
        center: c,
        radius: r,
        quality: q,
    })
}

/// The opening of a hole of the known image radius `r` near `start`: the centre of the
/// circle of exactly that radius through the rising edges (dark inside) that most rays meet,
/// fitted with the outliers trimmed, and the share of rays that met it. What stands over the
/// hole may hide part of its edge (a cap overhanging one side); the radius being known, the
/// part still seen places the centre.
pub(crate) fn opening(g: &Plane<'_>, start: Point2<f64>, r: f64) -> Option<(Point2<f64>, f64)> {
    let mut c = start;
    let mut rays = Rays::default();
    let mut share = 0.0;
    for tol in [2.5, 1.5, 1.0, 0.8] {
        rays.cast(g, c, (r - tol).max(1.0), r + tol, Some((0, r, tol)));
        let pts = nearest_edges(&rays, c, 0, Expect::Radius(r), tol);
        if pts.len() < RAYS / 4 {
            return None;
        }
        // Gauss-Newton for the centre of a circle of radius r.
        for _ in 0..5 {
            let (mut jtj, mut jte) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::zeros());
            for (p, _) in &pts {
                let d = p - c;
                let n = d.norm().max(1e-9);
                let u = d / n;
                jtj += u * u.transpose();
                jte += u * (n - r);
            }
            c += jtj.try_inverse()? * jte;
        }
        share = pts.len() as f64 / RAYS as f64;
    }
    (c - start).norm().le(&r).then_some((c, share))
}

pub(crate) fn gray_of(image: &Mat) -> Result<Mat, VisionError> {
    if image.channels() == 1 {
        return Ok(image.clone());
    }
    let mut gray = Mat::default();
    let code = if image.channels() == 4 {
        imgproc::COLOR_BGRA2GRAY
    } else {
        imgproc::COLOR_BGR2GRAY
    };
    imgproc::cvt_color(image, &mut gray, code, 0).during("converting to gray")?;
    Ok(gray)
}

fn check_gray(image: &Mat) -> Result<(), VisionError> {
    if image.depth() != core::CV_8U || image.empty() {
        return Err(VisionError::OpenCv {
            during: "finding circles",
            message: "the image is empty or not 8-bit".into(),
        });
    }
    Ok(())
}

/// Circular edges with a radius in `radius` anywhere in an 8-bit image (gray or BGR), best
/// first, at most `max`, centres at least `radius[0]` apart. Either polarity.
pub fn find_circles(image: &Mat, radius: [f64; 2], max: usize) -> Result<Vec<Circle>, VisionError> {
    check_gray(image)?;
    let gray = gray_of(image)?;
    let v = votes(
        &gray,
        Rect::new(0, 0, gray.cols(), gray.rows()),
        radius,
        |_, _| true,
    )?;
    let g = Plane::new(&gray)?;
    let mut out: Vec<Circle> = Vec::new();
    for (p, _) in v.peaks(0.1, radius[0], max * 3, |_| true) {
        if let Some(r) = refine(&g, p, radius, None) {
            let center = [r.center.x, r.center.y];
            let dup = out
                .iter()
                .any(|o| (Point2::new(o.center[0], o.center[1]) - r.center).norm() < radius[0]);
            if !dup && r.quality >= 0.4 {
                out.push(Circle {
                    center,
                    radius: r.radius,
                    score: r.quality,
                });
            }
        }
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out.truncate(max);
    Ok(out)
}

/// Sub-pixel centre and radius of the circular edge near `guess`, its radius within
/// `radius`; `None` when no such edge is there.
pub fn refine_circle(
    image: &Mat,
    guess: [f64; 2],
    radius: [f64; 2],
) -> Result<Option<Circle>, VisionError> {
    check_gray(image)?;
    let gray = gray_of(image)?;
    let g = Plane::new(&gray)?;
    Ok(refine(&g, Point2::new(guess[0], guess[1]), radius, None)
        .filter(|r| r.quality >= 0.4)
        .map(|r| Circle {
            center: [r.center.x, r.center.y],
            radius: r.radius,
            score: r.quality,
        }))
}
