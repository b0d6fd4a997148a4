//! The bench camera's view of the centrifuge, drawn from a [`Scene`], with its ground truth.
//!
//! A frame is the machine's camera (1280x720 BGR for the reference bench) looking straight
//! down on the bucket plane from its capture pose, displaced by the scene's pose error. Every
//! part lies on the bucket plane (no parallax) and is drawn analytically: each pixel maps to
//! the plane through the true camera (`PlaneCamera::to_plane`) and each part's edge is
//! anti-aliased by its exact signed distance (a 1 px box filter), so drawn centres match
//! the [`Truth`] to a small fraction of a pixel (the test checks < 0.1 px).
//!
//! Proportions, all from the machine's `bucket_radius` B and `hole_radius` h (mm):
//!
//! | part | radius | look |
//! |---|---|---|
//! | bench | everywhere | mid grey, blotchy and grainy, fixed to the world |
//! | centrifuge body | B + 4.5 h | off-white plastic, rounded darker edge, soft drop shadow |
//! | well lip / gap | rotor + 0.6 h / rotor + 0.35 h | chamfer darkening into a dark gap |
//! | rotor | B + 2.5 h | dark anodised disc, concentric brushing, sheen, light bevel |
//! | hub | 0.25 B | brushed steel, a groove at 0.78, a hex nut (apothem 0.36), axle hole |
//! | bucket cut-out | 1.7 h | dark gap between the swing bucket and the rotor |
//! | bucket collar | 1.6 h | light metal ring (darker outer edge, thin bright chamfer 1.0–1.05 h) |
//! | bucket hole | h | near black, lighter walls, a lit crescent on the far wall |
//! | pivot pins | 0.2 h, 1.85 h either side along the tangent | steel studs |
//! | tube cap | 0.95 h | coloured: darker skirt 0.62–0.95 h, lighter translucent face, plug ring, highlight |
//! | clear tube | 0.95 h | the hole seen through frosted plastic, bright rim 0.9–0.95 h, plug ring, highlight |
//!
//! Then the camera: lighting (`gain · (1 + gradient · (px − image centre) / 1000)`, a mild
//! fixed vignette, white balance), glare (additive white Gaussian spots, weighted by how glossy
//! the surface is: strong on caps and metal, weak in the matte holes), optical blur, sensor
//! noise (signal dependent, partly shared between channels), saturation at 255, and an
//! optional JPEG round trip. Lens distortion is not drawn.
//!
//! [`Conditions::Hard`] randomizes ([`random_conditions`]): exposure 0.35–1.8 (log-uniform;
//! half the frames within 0.7–1.4), gradients ±0.35 per 1000 px, white balance ±6 %, 0–2 glare
//! spots (70 % on a tube, clear tubes three times as likely, one per tube; else a broad veiling
//! reflection), noise σ 0–8, blur σ 0–1.5 (70 % of frames), JPEG 55–95 (half the frames),
//! camera offset ±3 mm per axis and height ±5 mm, 0–4 screws (body or hub), 0–2 stray round
//! objects of radius 4–12 mm (bench or body, clear of the rotor), and in 30 % of frames a dark
//! hole-sized recess in the rotor at 45–70 % of B, between two buckets. Every bucket stays
//! readable: glare spots never saturate the far half of a cap's skirt, and the matte holes
//! take little glare, so an empty hole stays dark and a cap still covers it.

use std::path::Path;

use nalgebra::{Point2, Rotation2, Vector2};
use opencv::core::{self, Mat, Scalar, Size, Vector, RNG};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::machine::{Fiducial, Machine, MarkLook};
use crate::vision::camera::PlaneCamera;
use crate::vision::eval::{FrameTruth, TruthBucket};
use crate::vision::{Context, VisionError, COLORS};

/// A bright Gaussian spot added to the frame (a reflection of a lamp or window).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Glare {
    pub center_px: [f64; 2],
    /// The Gaussian's sigma, px.
    pub radius_px: f64,
    /// Peak brightness added on a fully glossy surface, as a fraction of full scale (255).
    pub strength: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistractorKind {
    /// A screw head (a few mm).
    Screw,
    /// A stray round object lying on the bench or the centrifuge body (a cap, a washer, a coin).
    Round,
    /// A dark, bucket-hole-sized recess in the rotor, off the bucket circle.
    Recess,
}

/// Something in view that is not a bucket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distractor {
    pub kind: DistractorKind,
    /// Centre on the bucket plane, gantry frame, mm.
    pub at_mm: [f64; 2],
    pub radius_mm: f64,
    pub color_bgr: [u8; 3],
}

/// Everything that decides a frame. Rendering is a pure function of the machine and this.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Rotor angle, degrees (added to the machine's yaw).
    pub rotor_deg: f64,
    /// Tube colour per bucket index (a name of [`COLORS`]), `None` for an empty bucket.
    /// Missing entries are empty buckets; entries beyond the bucket count are ignored; an
    /// unknown colour name is drawn as a grey cap.
    pub tubes: Vec<Option<String>>,
    /// Exposure: 1 is nominal.
    pub gain: f64,
    /// Relative brightness change per 1000 px along u and v, from the image centre.
    pub gradient: [f64; 2],
    pub glare: Vec<Glare>,
    /// Sensor noise, 8-bit units, at mid grey.
    pub noise_sigma: f64,
    /// Optical blur, Gaussian sigma in px (0: none).
    pub blur_sigma: f64,
    /// JPEG round trip at this quality, as an MJPEG webcam stream does.
    pub jpeg_quality: Option<u8>,
    /// The camera's true position relative to its nominal capture pose, mm.
    pub camera_offset_mm: [f64; 2],
    /// The camera's true height error (positive: higher, so things look smaller), mm.
    pub height_error_mm: f64,
    pub distractors: Vec<Distractor>,
    /// Seeds the sensor noise and the surface textures.
    #[serde(default)]
    pub noise_seed: u64,
    /// Per-channel (B, G, R) white-balance factors.
    #[serde(default = "unit_balance")]
    pub white_balance: [f64; 3],
    /// How high the caps' tops stand above the bucket openings, mm; `None`: the machine's
    /// `tubes.cap_rise_mm`. The caps are drawn where the camera sees them, pushed away from
    /// the lens by parallax.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cap_rise_mm: Option<f64>,
}

fn unit_balance() -> [f64; 3] {
    [1.0, 1.0, 1.0]
}

impl Scene {
    /// A clean scene: nominal light and pose, no glare, no distractors, tiny noise.
    pub fn clean(rotor_deg: f64, tubes: Vec<Option<String>>) -> Self {
        Scene {
            rotor_deg,
            tubes,
            gain: 1.0,
            gradient: [0.0, 0.0],
            glare: Vec::new(),
            noise_sigma: 1.0,
            blur_sigma: 0.0,
            jpeg_quality: None,
            camera_offset_mm: [0.0, 0.0],
            height_error_mm: 0.0,
            distractors: Vec::new(),
            noise_seed: 0,
            white_balance: unit_balance(),
            cap_rise_mm: None,
        }
    }

    /// The same scene with every number rounded to 6 decimals, so that it survives a JSON
    /// round trip exactly (and reads well).
    pub fn rounded(mut self) -> Self {
        fn r(x: &mut f64) {
            *x = (*x * 1e6).round() / 1e6;
        }
        r(&mut self.rotor_deg);
        r(&mut self.gain);
        self.gradient.iter_mut().for_each(r);
        for g in &mut self.glare {
            g.center_px.iter_mut().for_each(r);
            r(&mut g.radius_px);
            r(&mut g.strength);
        }
        r(&mut self.noise_sigma);
        r(&mut self.blur_sigma);
        self.camera_offset_mm.iter_mut().for_each(r);
        r(&mut self.height_error_mm);
        for d in &mut self.distractors {
            d.at_mm.iter_mut().for_each(r);
            r(&mut d.radius_mm);
        }
        self.white_balance.iter_mut().for_each(r);
        self.cap_rise_mm.iter_mut().for_each(r);
        self
    }

    /// The tube in bucket `i`, if any.
    pub fn tube(&self, i: usize) -> Option<&str> {
        self.tubes.get(i).and_then(|t| t.as_deref())
    }

    /// The camera that took the frame: the capture pose displaced by the pose error.
    pub fn camera(&self, m: &Machine) -> PlaneCamera {
        PlaneCamera::at_capture(m).displaced(
            Vector2::new(self.camera_offset_mm[0], self.camera_offset_mm[1]),
            self.height_error_mm,
        )
    }
}

/// The ground truth of a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub rotor_center_px: [f64; 2],
    /// In bucket index order.
    pub buckets: Vec<TruthBucket>,
    pub scene: Scene,
}

/// How hard the randomized conditions are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Conditions {
    /// Everything randomized: light, glare, noise, blur, JPEG, pose error, distractors.
    Hard,
    /// Gain about 1, no glare, tiny noise, no blur or JPEG, no distractors, no pose error.
    Clean,
}

impl std::str::FromStr for Conditions {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "hard" => Ok(Conditions::Hard),
            "clean" => Ok(Conditions::Clean),
            _ => Err(format!("unknown conditions `{s}`: say `hard` or `clean`")),
        }
    }
}

impl std::fmt::Display for Conditions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Conditions::Hard => "hard",
            Conditions::Clean => "clean",
        })
    }
}

/// Sizes of the drawn parts, mm, derived from the machine (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proportions {
    pub hole: f64,
    pub collar: f64,
    pub cutout: f64,
    pub cap: f64,
    pub cap_face: f64,
    pub hub: f64,
    pub rotor: f64,
    pub well: f64,
    pub lip: f64,
    pub body: f64,
}

impl Proportions {
    pub fn of(m: &Machine) -> Self {
        let b = m.centrifuge.bucket_radius;
        let h = m.centrifuge.hole_radius;
        let rotor = b + 2.5 * h;
        Proportions {
            hole: h,
            collar: 1.6 * h,
            cutout: 1.7 * h,
            cap: 0.95 * h,
            cap_face: 0.62 * h,
            hub: 0.25 * b,
            rotor,
            well: rotor + 0.35 * h,
            lip: rotor + 0.6 * h,
            body: b + 4.5 * h,
        }
    }

    /// Every size `k` times as large.
    pub fn scaled(&self, k: f64) -> Self {
        Proportions {
            hole: k * self.hole,
            collar: k * self.collar,
            cutout: k * self.cutout,
            cap: k * self.cap,
            cap_face: k * self.cap_face,
            hub: k * self.hub,
            rotor: k * self.rotor,
            well: k * self.well,
            lip: k * self.lip,
            body: k * self.body,
        }
    }
}

/// Base cap colour (BGR) of a named tube colour; `None` for `clear`.
fn cap_color(name: &str) -> Option<[f32; 3]> {
    Some(match name {
        "red" => [38.0, 32.0, 196.0],
        "orange" => [28.0, 112.0, 220.0],
        "yellow" => [36.0, 188.0, 212.0],
        "green" => [64.0, 168.0, 44.0],
        "pink" => [168.0, 106.0, 226.0],
        "purple" => [160.0, 48.0, 118.0],
        "blue" => [196.0, 104.0, 28.0],
        "clear" => return None,
        _ => [128.0, 128.0, 128.0],
    })
}

// ---------------------------------------------------------------------------------------------
// Random scenes

/// A random scene: rotor angle, tubes, and conditions as `cond` says.
pub fn random_scene(m: &Machine, rng: &mut impl Rng, cond: Conditions) -> Scene {
    let rotor_deg = rng.gen_range(0.0..360.0);
    let n = m.centrifuge.buckets as usize;
    let tubes = (0..n)
        .map(|_| {
            rng.gen_bool(0.5).then(|| match cond {
                Conditions::Hard => random_color(rng).to_owned(),
                Conditions::Clean => PAPER_COLORS[rng.gen_range(0..PAPER_COLORS.len())].to_owned(),
            })
        })
        .collect();
    random_conditions(m, rng, cond, rotor_deg, tubes)
}

/// The colours the prototype's pipeline knows. A clean set uses only these, so that it
/// measures both presets under good conditions rather than the paper's known blind spots
/// (clear and blue tubes), which the hard set covers.
pub const PAPER_COLORS: &[&str] = &["red", "orange", "yellow", "green", "pink", "purple"];

/// A tube colour: every colour of [`COLORS`] alike, `clear` twice as often.
fn random_color(rng: &mut impl Rng) -> &'static str {
    let k = rng.gen_range(0..COLORS.len() + 1);
    COLORS.get(k).copied().unwrap_or("clear")
}

/// Random conditions around a given rotor angle and set of tubes (for a simulated camera
/// that knows the world state).
pub fn random_conditions(
    m: &Machine,
    rng: &mut impl Rng,
    cond: Conditions,
    rotor_deg: f64,
    tubes: Vec<Option<String>>,
) -> Scene {
    let mut s = Scene::clean(rotor_deg, tubes);
    s.noise_seed = rng.gen();
    if cond == Conditions::Clean {
        s.gain = rng.gen_range(0.95..1.05);
        return s.rounded();
    }
    // Light: exposure log-uniform, half the time near nominal and half the time anywhere
    // from dim to over-bright; a gradient; white balance.
    let (lo, hi) = if rng.gen_bool(0.5) {
        (0.7f64, 1.4f64)
    } else {
        (0.35, 1.8)
    };
    s.gain = rng.gen_range(lo.ln()..hi.ln()).exp();
    s.gradient = [rng.gen_range(-0.35..0.35), rng.gen_range(-0.35..0.35)];
    for w in &mut s.white_balance {
        *w = rng.gen_range(0.94..1.06);
    }
    // Sensor and optics.
    s.noise_sigma = rng.gen_range(0.0..8.0);
    s.blur_sigma = if rng.gen_bool(0.7) {
        rng.gen_range(0.0..1.5)
    } else {
        0.0
    };
    s.jpeg_quality = rng.gen_bool(0.5).then(|| rng.gen_range(55..=95));
    // Pose error.
    s.camera_offset_mm = [rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0)];
    s.height_error_mm = rng.gen_range(-5.0..5.0);

    let cam = s.camera(m);
    let p = Proportions::of(m);
    let scale = cam.scale();
    let h_px = p.hole * scale;
    let (w, rows) = (cam.width as f64, cam.rows as f64);

    // Glare: 0–2 spots, usually on a tube (clear ones three times as likely).
    let spots = match rng.gen_range(0..10) {
        0..=3 => 0,
        4..=7 => 1,
        _ => 2,
    };
    // The most glare a cap's skirt takes without saturating at this exposure (its albedo is
    // at most about 55; gradients and white balance add up to 15 %).
    let limit = ((250.0 - 55.0 * 1.15 * s.gain) / 255.0).clamp(0.05, 0.4);
    let mut occupied: Vec<(usize, f64)> = (0..m.centrifuge.buckets as usize)
        .filter_map(|i| s.tube(i).map(|c| (i, if c == "clear" { 3.0 } else { 1.0 })))
        .collect();
    for _ in 0..spots {
        if !occupied.is_empty() && rng.gen_bool(0.7) {
            // One spot per tube at most.
            let total: f64 = occupied.iter().map(|o| o.1).sum();
            let mut pick = rng.gen_range(0.0..total);
            let mut k = 0;
            while k + 1 < occupied.len() && pick >= occupied[k].1 {
                pick -= occupied[k].1;
                k += 1;
            }
            let bucket = occupied.swap_remove(k).0;
            let c = cam.to_px(m.bucket_xy(bucket, rotor_deg));
            let off = rng.gen_range(0.0..0.35) * h_px;
            let dir = rng.gen_range(0.0..std::f64::consts::TAU);
            let strength: f64 = rng.gen_range(0.4..1.0);
            let mut radius = rng.gen_range(0.35..1.1) * h_px;
            // Wash out the cap's face but keep its skirt readable: the far half of the
            // skirt (at least 0.8 h from the spot's centre) stays below saturation, even
            // with a broad reflection on top.
            let reach = 0.8 * h_px;
            let limit = 0.7 * limit;
            if strength * (-(reach * reach) / (2.0 * radius * radius)).exp() > limit {
                radius = reach / (2.0 * (strength / limit).ln()).sqrt();
            }
            s.glare.push(Glare {
                center_px: [c.x + off * dir.cos(), c.y + off * dir.sin()],
                radius_px: radius,
                strength,
            });
        } else {
            // A broad veiling reflection somewhere over the centrifuge.
            let rc = cam.to_px(Point2::from(m.centrifuge.center));
            let r = rng.gen_range(0.0..p.body * scale);
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            s.glare.push(Glare {
                center_px: [rc.x + r * a.cos(), rc.y + r * a.sin()],
                radius_px: rng.gen_range(60.0..250.0),
                strength: rng.gen_range(0.12..0.4f64).min(0.5 * limit),
            });
        }
    }

    let center = Point2::from(m.centrifuge.center);
    let in_frame = |q: Point2<f64>, margin: f64| {
        let px = cam.to_px(q);
        px.x > margin && px.y > margin && px.x < w - margin && px.y < rows - margin
    };

    // Screws: on the centrifuge body or the hub.
    for _ in 0..rng.gen_range(0..=4) {
        let on_hub = rng.gen_bool(0.35);
        let (radius, at) = if on_hub {
            let r = rng.gen_range(1.0..1.6f64).min(0.15 * p.hub);
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            (r, center + Vector2::new(a.cos(), a.sin()) * 0.64 * p.hub)
        } else {
            let r = rng.gen_range(1.1..1.9f64);
            let lo = p.lip + r + 0.8;
            let hi = (p.body - r - 1.8).max(lo);
            let mut at = center;
            for _ in 0..30 {
                let d = rng.gen_range(lo..=hi);
                let a = rng.gen_range(0.0..std::f64::consts::TAU);
                at = center + Vector2::new(a.cos(), a.sin()) * d;
                if in_frame(at, 10.0) {
                    break;
                }
            }
            (r, at)
        };
        let color = if rng.gen_bool(0.6) {
            [172, 174, 178]
        } else {
            [44, 44, 48]
        };
        s.distractors.push(Distractor {
            kind: DistractorKind::Screw,
            at_mm: [at.x, at.y],
            radius_mm: radius,
            color_bgr: color,
        });
    }

    // Stray round objects on the bench or the body, clear of the rotor.
    let rounds = match rng.gen_range(0..10) {
        0..=4 => 0,
        5..=7 => 1,
        _ => 2,
    };
    for _ in 0..rounds {
        let r = rng.gen_range(4.0..12.0f64);
        for _ in 0..50 {
            let px = Point2::new(rng.gen_range(0.0..w), rng.gen_range(0.0..rows));
            let at = cam.to_plane(px);
            let clear_of_rotor = (at - center).norm() > p.lip + r + 0.5;
            let clear_of_others = s
                .distractors
                .iter()
                .all(|d| (Point2::from(d.at_mm) - at).norm() > d.radius_mm + r + 1.0);
            if clear_of_rotor && clear_of_others {
                let color = match rng.gen_range(0..4) {
                    0 | 1 => {
                        let g = rng.gen_range(22..60);
                        [g, g, g + 2]
                    }
                    2 => [205, 206, 204],
                    _ => {
                        let c = cap_color(random_color(rng)).unwrap_or([200.0, 200.0, 200.0]);
                        [c[0] as u8, c[1] as u8, c[2] as u8]
                    }
                };
                s.distractors.push(Distractor {
                    kind: DistractorKind::Round,
                    at_mm: [at.x, at.y],
                    radius_mm: r,
                    color_bgr: color,
                });
                break;
            }
        }
    }

    // A dark, hole-sized recess on the rotor, between the hub and the bucket circle and
    // between two buckets (a balancing or locating hole).
    if rng.gen_bool(0.3) {
        if let Some(at) = recess_spot(m, &p, rng, rotor_deg) {
            let r = p.hole * rng.gen_range(0.95..1.05);
            let g = rng.gen_range(12..22);
            s.distractors.push(Distractor {
                kind: DistractorKind::Recess,
                at_mm: [at.x, at.y],
                radius_mm: r,
                color_bgr: [g, g, g],
            });
        }
    }

    // The caps stand as high as the machine says, give or take how the tubes are seated.
    s.cap_rise_mm = Some((m.tubes.cap_rise_mm + rng.gen_range(-1.0..1.0)).max(0.0));
    s.rounded()
}

/// A place for a recess: 45–70 % of the bucket radius out, midway between two buckets
/// (± a fifth of the half spacing), clear of the hub and of every bucket's cut-out.
fn recess_spot(
    m: &Machine,
    p: &Proportions,
    rng: &mut impl Rng,
    rotor_deg: f64,
) -> Option<Point2<f64>> {
    let n = m.centrifuge.buckets.max(1) as usize;
    let b = m.centrifuge.bucket_radius;
    let half = std::f64::consts::PI / n as f64;
    let rot = Rotation2::new((m.centrifuge.yaw_deg + rotor_deg).to_radians());
    let center = Point2::from(m.centrifuge.center);
    for _ in 0..20 {
        let k = rng.gen_range(0..n);
        let a = m.bucket_angle(k) + half + rng.gen_range(-0.2..0.2) * half;
        let d = rng.gen_range(0.45..0.7) * b;
        let at = center + rot * Vector2::new(a.cos(), a.sin()) * d;
        let clear_hub = d - 1.2 * p.hole > p.hub + 0.3 * p.hole;
        let clear_buckets = (0..n).all(|i| {
            (m.bucket_xy(i, rotor_deg) - at).norm() > p.cutout + 1.2 * p.hole + 0.5 * p.hole
        });
        if clear_hub && clear_buckets {
            return Some(at);
        }
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Drawing

/// Direction towards the lamp, image frame (upper left).
const LIGHT: [f64; 2] = [-0.6, -0.8];

/// An RGB-ish pixel under construction: B, G, R albedo (0..255, may exceed) and gloss.
type Px = [f32; 4];

fn lerp(a: Px, b: Px, t: f32) -> Px {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
        a[3] + (b[3] - a[3]) * t,
    ]
}

fn px(c: [f32; 3], k: f32, add: f32, gloss: f32) -> Px {
    [c[0] * k + add, c[1] * k + add, c[2] * k + add, gloss]
}

fn grey(v: f32, gloss: f32) -> Px {
    [v, v, v, gloss]
}

/// Anti-aliasing coverage (a 1 px box filter) of a region whose signed distance is
/// `inside_mm` (positive inside), at `s` px per mm.
fn cover(inside_mm: f64, s: f64) -> f32 {
    (inside_mm * s + 0.5).clamp(0.0, 1.0) as f32
}

fn smoothstep(a: f64, b: f64, x: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A hash of a lattice point, uniform in [-1, 1).
fn hash(seed: u64, x: i64, y: i64) -> f32 {
    let h = splitmix(seed ^ splitmix((x as u64).wrapping_mul(0x1F1F_1F1F) ^ ((y as u64) << 32)));
    (h >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// One texture's lattice, hashed a cell at a time: the renderer visits a frame's pixels row
/// by row, and neighbouring pixels mostly fall in the cell (or on the point) the last one
/// did, so a lattice keeps the hashes of the last cell and the last point it met. The values
/// are exactly [`hash`]'s.
struct Lattice {
    seed: u64,
    /// The last cell and its corners' hashes: (x, y), (x+1, y), (x, y+1), (x+1, y+1).
    cell: Option<((i64, i64), [f32; 4])>,
    /// The last point asked for by [`Lattice::at`], and its hash.
    point: Option<((i64, i64), f32)>,
}

impl Lattice {
    fn new(seed: u64) -> Self {
        Lattice {
            seed,
            cell: None,
            point: None,
        }
    }

    /// [`hash`]`(seed, xi, yi)`.
    fn at(&mut self, xi: i64, yi: i64) -> f32 {
        match self.point {
            Some((p, h)) if p == (xi, yi) => h,
            _ => {
                let h = hash(self.seed, xi, yi);
                self.point = Some(((xi, yi), h));
                h
            }
        }
    }

    /// Smooth value noise in [-1, 1], one lattice cell per unit.
    fn noise(&mut self, x: f64, y: f64) -> f32 {
        let (xi, yi) = (ifloor(x), ifloor(y));
        let (xf, yf) = (xi as f64, yi as f64);
        let (tx, ty) = ((x - xf) as f32, (y - yf) as f32);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let [a, b, c, d] = match self.cell {
            Some((cell, k)) if cell == (xi, yi) => k,
            _ => {
                let s = self.seed;
                let k = [
                    hash(s, xi, yi),
                    hash(s, xi + 1, yi),
                    hash(s, xi, yi + 1),
                    hash(s, xi + 1, yi + 1),
                ];
                self.cell = Some(((xi, yi), k));
                k
            }
        };
        let top = a + (b - a) * sx;
        let bottom = c + (d - c) * sx;
        top + (bottom - top) * sy
    }
}

/// `x.floor() as i64`, exactly, without a call into libm: the target has no rounding
/// instruction, and the renderer floors at every pixel of every layer.
fn ifloor(x: f64) -> i64 {
    let t = x as i64;
    t - i64::from((t as f64) > x)
}

/// A radiance (0..255, unbounded) as its 8-bit sensor value: `x.round().clamp(0, 255)`,
/// exactly (half away from zero, as `round`), without a call into libm.
fn to_byte(x: f32) -> u8 {
    (f64::from(x) + 0.5).clamp(0.0, 255.0) as u8
}

/// Signed distance to a regular hexagon of apothem `r` (negative inside).
fn sd_hexagon(x: f64, y: f64, r: f64) -> f64 {
    let (kx, ky, kz) = (-0.866_025_403_784_438_6, 0.5, 0.577_350_269_189_625_8);
    let (mut x, mut y) = (x.abs(), y.abs());
    let dot = (kx * x + ky * y).min(0.0);
    x -= 2.0 * dot * kx;
    y -= 2.0 * dot * ky;
    x -= x.clamp(-kz * r, kz * r);
    y -= r;
    (x * x + y * y).sqrt() * y.signum()
}

/// The frame being drawn, and how its pixels map onto the bucket plane.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<Px>,
    cam: PlaneCamera,
    /// px per mm.
    s: f64,
}

impl Canvas {
    fn new(cam: PlaneCamera) -> Self {
        let (w, h) = (cam.width as usize, cam.rows as usize);
        Canvas {
            w,
            h,
            px: vec![[0.0; 4]; w * h],
            cam,
            s: cam.scale(),
        }
    }

    /// Calls `f` with each pixel within `extent` mm of `c` (its offset from `c` in mm on
    /// the plane, and the pixel); `extent = None` visits every pixel.
    fn apply(
        &mut self,
        c: Point2<f64>,
        extent: Option<f64>,
        mut f: impl FnMut(Vector2<f64>, &mut Px),
    ) {
        let (w, h) = (self.w as f64, self.h as f64);
        let (u0, u1, v0, v1) = match extent {
            None => (0, self.w - 1, 0, self.h - 1),
            Some(e) => {
                let cp = self.cam.to_px(c);
                let e = e * self.s + 2.0;
                if cp.x + e < 0.0 || cp.y + e < 0.0 || cp.x - e > w - 1.0 || cp.y - e > h - 1.0 {
                    return;
                }
                (
                    (cp.x - e).floor().max(0.0) as usize,
                    (cp.x + e).ceil().min(w - 1.0) as usize,
                    (cp.y - e).floor().max(0.0) as usize,
                    (cp.y + e).ceil().min(h - 1.0) as usize,
                )
            }
        };
        let cam = self.cam;
        let (kx, ky) = (cam.height / cam.fx, cam.height / cam.fy);
        for v in v0..=v1 {
            let y = cam.lens_xy.y + (v as f64 - cam.cy) * ky - c.y;
            let row = &mut self.px[v * self.w..(v + 1) * self.w];
            for (u, p) in row.iter_mut().enumerate().take(u1 + 1).skip(u0) {
                let x = cam.lens_xy.x + (u as f64 - cam.cx) * kx - c.x;
                f(Vector2::new(x, y), p);
            }
        }
    }
}

/// Composites concentric layers at distance `d` (mm): `radii` descending, layer 0 covering
/// everything; `mat(k)` gives layer k's pixel. Only visible layers are evaluated.
fn layered(s: f64, d: f64, radii: &[f64], mut mat: impl FnMut(usize) -> Px) -> Px {
    let full = |r: f64| (r - d) * s >= 0.5;
    let mut k = 0;
    while k + 1 < radii.len() && full(radii[k + 1]) {
        k += 1;
    }
    let mut out = mat(k);
    for &r in &radii[k + 1..] {
        k += 1;
        let a = cover(r - d, s);
        if a <= 0.0 {
            break;
        }
        out = lerp(out, mat(k), a);
    }
    out
}

/// Draws the frame's albedo and gloss (before the camera's effects).
fn draw(m: &Machine, scene: &Scene, cam: PlaneCamera) -> Canvas {
    let mut cv = Canvas::new(cam);
    let p = Proportions::of(m);
    let seed = scene.noise_seed;
    let center = Point2::from(m.centrifuge.center);
    let rotor_rad = (m.centrifuge.yaw_deg + scene.rotor_deg).to_radians();
    let light = Vector2::new(LIGHT[0], LIGHT[1]).normalize();
    draw_base(&mut cv, &p, seed, center, rotor_rad, light);

    for (i, d) in scene.distractors.iter().enumerate() {
        let seed = splitmix(seed ^ ((i as u64 + 1) * 0x51));
        match d.kind {
            DistractorKind::Screw => draw_screw(&mut cv, d, seed, light),
            DistractorKind::Round => draw_round(&mut cv, d, light),
            DistractorKind::Recess => draw_recess(&mut cv, d, &p, light),
        }
    }
    if let (Some(f), Some(at)) = (m.centrifuge.fiducial, m.fiducial_xy(scene.rotor_deg)) {
        draw_mark(&mut cv, at, &f);
    }
    let n = m.centrifuge.buckets as usize;
    for i in 0..n {
        let c = m.bucket_xy(i, scene.rotor_deg);
        draw_bucket(&mut cv, c, &p, seed ^ ((i as u64) << 8), light);
        let tangent =
            Rotation2::new(rotor_rad) * Vector2::new(-m.bucket_dir(i).y, m.bucket_dir(i).x);
        for side in [-1.0, 1.0] {
            let pin = c + tangent * side * 1.85 * p.hole;
            draw_stud(&mut cv, pin, 0.2 * p.hole, [150.0, 152.0, 156.0], light);
        }
        if let Some(color) = scene.tube(i) {
            let jitter = seed ^ 0xC0FFEE ^ ((i as u64) << 16);
            // The cap's top, `rise` above the opening, drawn where the camera's rays through
            // it meet the bucket plane: k times as far from the lens's foot, k times as big.
            let rise = scene.cap_rise_mm.unwrap_or(m.tubes.cap_rise_mm);
            let k = cam.parallax(rise);
            let top = cam.lens_xy + (c - cam.lens_xy) * k;
            let pk = p.scaled(k);
            match cap_color(color) {
                Some(c3) => draw_cap(&mut cv, top, &pk, c3, jitter, light),
                None => draw_clear(&mut cv, top, &pk, light),
            }
        }
    }
    cv
}

/// Bench, centrifuge body, well, rotor and hub: one pass over the frame.
fn draw_base(
    cv: &mut Canvas,
    p: &Proportions,
    seed: u64,
    center: Point2<f64>,
    rotor: f64,
    light: Vector2<f64>,
) {
    let s = cv.s;
    let radii = [f64::INFINITY, p.body, p.lip, p.well, p.rotor, p.hub];
    let bench = [118.0f32, 121.0, 124.0];
    let body = [203.0f32, 206.0, 209.0];
    let anodised = [50.0f32, 48.0, 47.0];
    let steel = [160.0f32, 162.0, 166.0];
    let (cr, sr) = (rotor.cos(), rotor.sin());
    let light_angle = light.y.atan2(light.x);
    let nut = 0.36 * p.hub;
    let axle = 0.1 * p.hub;
    let shadow = 3.5;
    let (mut grain, mut coarse, mut fine) = (
        Lattice::new(seed ^ 7),
        Lattice::new(seed ^ 1),
        Lattice::new(seed ^ 2),
    );
    let (mut body_tex, mut rings, mut spots, mut hub_rings) = (
        Lattice::new(seed ^ 3),
        Lattice::new(seed ^ 4),
        Lattice::new(seed ^ 5),
        Lattice::new(seed ^ 6),
    );
    cv.apply(center, None, |q, out| {
        let d = q.norm();
        let (wx, wy) = (center.x + q.x, center.y + q.y);
        let grain = grain.at(ifloor(wx * 5.0), ifloor(wy * 5.0));
        let mut v = layered(s, d, &radii, |k| match k {
            0 => {
                let tex = 7.0 * coarse.noise(wx / 9.0, wy / 9.0)
                    + 3.0 * fine.noise(wx / 2.0, wy / 2.0)
                    + 3.0 * grain;
                let sh = 1.0 - 0.45 * (1.0 - smoothstep(p.body, p.body + shadow, d)) as f32;
                px(bench, sh, tex * sh, 0.3)
            }
            1 => {
                let t = ((d - (p.body - 1.6)) / 1.6).clamp(0.0, 1.0);
                let facing = facing(q, d, light);
                let k = 1.0 - 0.42 * t * t + 0.12 * t * facing;
                let tex = 2.5 * body_tex.noise(wx / 6.0, wy / 6.0) + 1.2 * grain;
                px(body, k as f32, tex, 0.7)
            }
            2 => {
                let t = ((d - p.well) / (p.lip - p.well)).clamp(0.0, 1.0);
                px(body, (0.3 + 0.5 * t) as f32, grain, 0.5)
            }
            3 => grey(20.0 + 1.5 * grain, 0.15),
            4 => {
                // Rotor frame: brushing is concentric and turns with the rotor.
                let (rx, ry) = (cr * q.x + sr * q.y, -sr * q.x + cr * q.y);
                let ring = rings.at(ifloor(d * 4.0), 0);
                let spot = spots.noise(rx / 7.0, ry / 7.0);
                let phi = q.y.atan2(q.x);
                let sheen = 5.0 * (2.0 * (phi - light_angle)).cos() as f32;
                let bevel = smoothstep(p.rotor - 0.7, p.rotor, d) as f32;
                let facing = facing(q, d, light);
                let edge = bevel * (28.0 + 14.0 * facing as f32);
                px(
                    anodised,
                    1.0,
                    2.5 * ring + 2.0 * spot + 1.2 * grain + sheen + edge,
                    0.55,
                )
            }
            _ => {
                let ring = hub_rings.at(ifloor(d * 6.0), 1);
                let groove = (0.2 - (d - 0.78 * p.hub).abs()).max(-1.0);
                let g = 1.0 - 0.5 * cover(groove, s);
                let edge = 1.0 - 0.3 * smoothstep(p.hub - 0.4, p.hub, d) as f32;
                px(steel, g * edge, 4.0 * ring + 1.5 * grain, 0.9)
            }
        });
        if d < nut / 0.85 + 2.0 / s {
            let (rx, ry) = (cr * q.x + sr * q.y, -sr * q.x + cr * q.y);
            let a = cover(-sd_hexagon(rx, ry, nut), s);
            if a > 0.0 {
                let facet = ((ry.atan2(rx) + std::f64::consts::FRAC_PI_6)
                    / std::f64::consts::FRAC_PI_3)
                    .floor();
                let fa = facet * std::f64::consts::FRAC_PI_3 + rotor;
                let k = 0.78 + 0.22 * (fa - light_angle).cos();
                v = lerp(v, px([116.0, 118.0, 122.0], k as f32, 2.0 * grain, 0.9), a);
            }
            let a = cover(axle - d, s);
            if a > 0.0 {
                v = lerp(v, grey(30.0, 0.3), a);
            }
        }
        *out = v;
    });
}

/// A bucket: cut-out gap, collar with a bright chamfer, and the dark hole.
fn draw_bucket(cv: &mut Canvas, c: Point2<f64>, p: &Proportions, seed: u64, light: Vector2<f64>) {
    let h = p.hole;
    let radii = [f64::INFINITY, p.cutout, p.collar, 1.5 * h, 1.05 * h, h];
    let metal = [156.0f32, 159.0, 163.0];
    draw_rings(
        cv,
        c,
        p.cutout,
        light,
        &radii,
        |k, d, facing, _| match k {
            1 => grey(18.0, 0.15),
            2 => px(metal, 0.66 + 0.08 * facing, 0.0, 0.4),
            3 => {
                let ring = hash(seed, ifloor(d * 8.0), 2);
                px(metal, 1.0, 3.0 * ring + 6.0 * facing, 0.45)
            }
            4 => {
                let t = ((d - h) / (0.05 * h)) as f32;
                px(metal, 1.22 - 0.1 * t, 8.0 * facing, 0.6)
            }
            _ => {
                let r = (d / h).min(1.0);
                let wall = 14.0 * r.powi(24) as f32;
                let lit = 18.0 * smoothstep(0.9, 1.0, r) as f32 * (-facing).max(0.0);
                grey(14.0 + wall + lit, 0.12)
            }
        },
        |_, _, v| v,
    );
}

/// A small steel stud (a bucket's pivot pin).
fn draw_stud(cv: &mut Canvas, c: Point2<f64>, r: f64, color: [f32; 3], light: Vector2<f64>) {
    let s = cv.s;
    cv.apply(c, Some(r), |q, out| {
        let d = q.norm();
        let a = cover(r - d, s);
        if a > 0.0 {
            let dome = (q.x * light.x + q.y * light.y) / r;
            let k = 0.8 + 0.3 * dome as f32 - 0.2 * (d / r) as f32;
            *out = lerp(*out, px(color, k, 0.0, 0.9), a);
        }
    });
}

/// How far the point `q` (at `d` from the centre) faces the lamp: the cosine between its
/// outward direction and the light's; 0 at the centre.
fn facing(q: Vector2<f64>, d: f64, light: Vector2<f64>) -> f64 {
    if d > 0.0 {
        (q.x * light.x + q.y * light.y) / d
    } else {
        0.0
    }
}

/// A specular highlight: a small hot spot and a broad sheen around it, toward the lamp.
fn highlight(q: Vector2<f64>, hc: Vector2<f64>, core_r: f64, hot: f32, sheen: f32) -> f32 {
    let e = (q - hc).norm_squared();
    hot * (-e / (2.0 * core_r * core_r)).exp() as f32
        + sheen * (-e / (2.0 * 9.0 * core_r * core_r)).exp() as f32
}

/// A coloured tube's cap: darker skirt, lighter translucent face with the plug ring, and a
/// highlight.
fn draw_cap(
    cv: &mut Canvas,
    c: Point2<f64>,
    p: &Proportions,
    color: [f32; 3],
    seed: u64,
    light: Vector2<f64>,
) {
    let s = cv.s;
    let h = p.hole;
    let tint = [
        color[0] * (1.0 + 0.04 * hash(seed, 0, 0)),
        color[1] * (1.0 + 0.04 * hash(seed, 1, 0)),
        color[2] * (1.0 + 0.04 * hash(seed, 2, 0)),
    ];
    let radii = [f64::INFINITY, p.cap, p.cap_face];
    let glint = (0.08 * h, 130.0, 12.0);
    draw_round_cap(cv, c, p, light, radii, glint, |k, d, facing, _| match k {
        1 => px(tint, 0.17 + 0.03 * facing, 12.0, 1.0),
        _ => {
            let t = (d / p.cap_face) as f32;
            let plug = 0.03 * h - (d - 0.45 * h).abs();
            let ring = cover(plug, s);
            px(
                tint,
                (0.88 + 0.18 * (1.0 - t * t)) * (1.0 - 0.14 * ring),
                0.0,
                1.0,
            )
        }
    });
}

/// A clear tube: the dark hole shows through frosted plastic; a bright thin rim, a plug ring
/// and a highlight.
fn draw_clear(cv: &mut Canvas, c: Point2<f64>, p: &Proportions, light: Vector2<f64>) {
    let s = cv.s;
    let h = p.hole;
    let rim_in = 0.9 * h;
    let radii = [f64::INFINITY, p.cap, rim_in];
    let glint = (0.1 * h, 190.0, 30.0);
    draw_round_cap(
        cv,
        c,
        p,
        light,
        radii,
        glint,
        |k, d, facing, under| match k {
            1 => {
                let t = ((d - rim_in) / (p.cap - rim_in)) as f32;
                let peak = 1.0 - (2.0 * t - 1.0).powi(2);
                grey(150.0 + 70.0 * peak + 25.0 * facing, 1.2)
            }
            _ => {
                let frost = [128.0f32, 126.0, 122.0, 1.0];
                let t = (d / rim_in) as f32;
                let mut v = lerp(under, frost, 0.42);
                let centre = 10.0 * (1.0 - t * t);
                let plug = 0.025 * h - (d - 0.55 * h).abs();
                let ring = 40.0 * cover(plug, s);
                for x in &mut v[..3] {
                    *x += centre + ring;
                }
                v[3] = 1.0;
                v
            }
        },
    );
}

/// A round cap over the hole at `c`: [`draw_rings`] with the layers of `radii` (what lies
/// under it, then the cap's rings inward), and the lamp's highlight on the cap (`glint`: its
/// core radius, hot and sheen levels).
fn draw_round_cap(
    cv: &mut Canvas,
    c: Point2<f64>,
    p: &Proportions,
    light: Vector2<f64>,
    radii: [f64; 3],
    (core_r, hot, sheen): (f64, f32, f32),
    layer: impl Fn(usize, f64, f32, Px) -> Px,
) {
    let s = cv.s;
    let hc = light * 0.38 * p.hole;
    draw_rings(cv, c, p.cap, light, &radii, layer, |q, d, mut v| {
        let inside = cover(p.cap - d, s);
        let hl = inside * highlight(q, hc, core_r, hot, sheen);
        v[0] += hl;
        v[1] += hl;
        v[2] += hl;
        v
    });
}

/// Concentric rings at `c`, out to `reach`, seen from above: the layers of `radii` (what
/// lies under them and stays as it is, then each ring inward), each ring shaded by
/// `layer(k, d, facing, under)` (the layer, from 1, the distance from the centre, how far the
/// point faces the lamp, the pixel under them), then `finish(q, d, pixel)`.
fn draw_rings(
    cv: &mut Canvas,
    c: Point2<f64>,
    reach: f64,
    light: Vector2<f64>,
    radii: &[f64],
    layer: impl Fn(usize, f64, f32, Px) -> Px,
    finish: impl Fn(Vector2<f64>, f64, Px) -> Px,
) {
    let s = cv.s;
    cv.apply(c, Some(reach), |q, out| {
        let d = q.norm();
        let facing = facing(q, d, light) as f32;
        let under = *out;
        let v = layered(s, d, radii, |k| match k {
            0 => under,
            _ => layer(k, d, facing, under),
        });
        *out = finish(q, d, v);
    });
}

fn bgr(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// A screw head in a countersink, with a cross slot.
fn draw_screw(cv: &mut Canvas, d: &Distractor, seed: u64, light: Vector2<f64>) {
    let s = cv.s;
    let r = d.radius_mm;
    let color = bgr(d.color_bgr);
    let ang = (hash(seed, 3, 3) as f64 + 1.0) * std::f64::consts::PI;
    let (ca, sa) = (ang.cos(), ang.sin());
    let sink = r + 0.25;
    cv.apply(Point2::from(d.at_mm), Some(sink), |q, out| {
        let dist = q.norm();
        let a = cover(sink - dist, s);
        if a <= 0.0 {
            return;
        }
        let mut v = lerp(*out, px([out[0], out[1], out[2]], 0.45, 0.0, 0.3), a);
        let a = cover(r - dist, s);
        if a > 0.0 {
            let dome = (q.x * light.x + q.y * light.y) / r;
            let k = 0.8 + 0.25 * dome as f32 - 0.2 * (dist / r).powi(2) as f32;
            let mut head = px(color, k, 0.0, 0.9);
            let (along, across) = (ca * q.x + sa * q.y, -sa * q.x + ca * q.y);
            let slot = |l: f64, t: f64| {
                let inside = (0.12 * r - t.abs()).min(0.62 * r - l.abs());
                cover(inside, s)
            };
            let cut = slot(along, across).max(slot(across, along));
            head = lerp(head, px(color, 0.3, 0.0, 0.3), cut);
            let hl = highlight(q, light * 0.4 * r, 0.15 * r, 60.0, 0.0);
            for x in &mut head[..3] {
                *x += hl;
            }
            v = lerp(v, head, a);
        }
        *out = v;
    });
}

/// A stray round object lying on a surface: soft shadow, darker edge, a highlight.
fn draw_round(cv: &mut Canvas, d: &Distractor, light: Vector2<f64>) {
    let s = cv.s;
    let r = d.radius_mm;
    let color = bgr(d.color_bgr);
    let shadow_at = -light * (0.5 + 0.05 * r);
    cv.apply(Point2::from(d.at_mm), Some(r + 3.5), |q, out| {
        let dist = q.norm();
        let ds = (q - shadow_at).norm();
        let sh = 1.0 - 0.4 * (1.0 - smoothstep(r - 0.5, r + 2.0, ds)) as f32;
        let mut v = *out;
        for x in &mut v[..3] {
            *x *= sh;
        }
        let a = cover(r - dist, s);
        if a > 0.0 {
            // A flat lid, coin or cap lying top up: a rounded rim band and a raised lip ring.
            let facing = facing(q, dist, light);
            let band = cover(dist - 0.88 * r, s);
            let lip = cover(0.04 * r - (dist - 0.72 * r).abs(), s);
            let k = 0.95 + 0.05 * (q.x * light.x + q.y * light.y) / r;
            let k = k * (1.0 - band as f64 * (0.3 - 0.15 * facing)) * (1.0 - 0.12 * lip as f64);
            let mut top = px(color, k as f32, 0.0, 0.7);
            let hl = highlight(q, light * 0.55 * r, 0.06 * r, 45.0, 6.0);
            for x in &mut top[..3] {
                *x += hl;
            }
            v = lerp(v, top, a);
        }
        *out = v;
    });
}

/// A dark recess in the rotor with a machined chamfer: it looks much like a bucket hole.
/// The rotor's fiducial: a flat, matte disc (a sticker, or a shallow drilled spot).
fn draw_mark(cv: &mut Canvas, at: Point2<f64>, f: &Fiducial) {
    let s = cv.s;
    let color = match f.look {
        MarkLook::Dark => [14.0, 14.0, 16.0],
        MarkLook::Light => [222.0, 226.0, 228.0],
    };
    cv.apply(at, Some(f.size), |q, out| {
        let a = cover(f.size - q.norm(), s);
        if a > 0.0 {
            *out = lerp(*out, px(color, 1.0, 0.0, 0.15), a);
        }
    });
}

fn draw_recess(cv: &mut Canvas, d: &Distractor, p: &Proportions, light: Vector2<f64>) {
    let r = d.radius_mm;
    let chamfer = r + 0.12 * p.hole;
    let color = bgr(d.color_bgr);
    let radii = [f64::INFINITY, chamfer, r];
    draw_rings(
        cv,
        Point2::from(d.at_mm),
        chamfer,
        light,
        &radii,
        |k, dist, facing, _| match k {
            1 => grey(105.0 + 25.0 * facing, 0.8),
            _ => {
                let t = (dist / r).min(1.0);
                let wall = 12.0 * t.powi(24) as f32;
                let lit = 15.0 * smoothstep(0.9, 1.0, t) as f32 * (-facing).max(0.0);
                px(color, 1.0, wall + lit, 0.12)
            }
        },
        |_, _, v| v,
    );
}

// ---------------------------------------------------------------------------------------------
// The camera

fn blur_plane(plane: &mut [f32], w: usize, h: usize, sigma: f64) -> Result<(), VisionError> {
    let mut dst = Mat::default();
    {
        let src = Mat::new_rows_cols_with_data::<f32>(h as i32, w as i32, plane)
            .during("wrapping the frame")?;
        imgproc::gaussian_blur(
            &src,
            &mut dst,
            Size::new(0, 0),
            sigma,
            sigma,
            core::BORDER_REFLECT,
        )
        .during("blurring the frame")?;
    }
    plane.copy_from_slice(
        dst.data_typed::<f32>()
            .during("reading the blurred frame")?,
    );
    Ok(())
}

fn normal_plane(rng: &mut RNG, w: usize, h: usize) -> Result<Mat, VisionError> {
    let mut n =
        Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_32FC1, Scalar::all(0.0))
            .during("allocating the noise")?;
    rng.fill(
        &mut n,
        core::RNG_NORMAL,
        &Scalar::all(0.0),
        &Scalar::all(1.0),
        false,
    )
    .during("drawing the sensor noise")?;
    Ok(n)
}

/// Renders the frame the camera sees of `scene` (BGR, 8 bit, the machine's resolution) and
/// its ground truth. The same machine and scene always give the same bytes.
pub fn render(m: &Machine, scene: &Scene) -> Result<(Mat, Truth), VisionError> {
    let cam = scene.camera(m);
    let cv = draw(m, scene, cam);
    let (w, h) = (cv.w, cv.h);

    // Lighting and glare: radiance = albedo · light + glare · gloss (unbounded until the
    // sensor clips it).
    let mut planes = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
    let (mu, mv) = (w as f64 / 2.0, h as f64 / 2.0);
    let corner2 = mu * mu + mv * mv;
    let wb = scene.white_balance.map(|x| x as f32);
    // The terms of the light that depend on the column alone, computed once a frame (the
    // same operations in the same order: the same bits).
    let columns: Vec<(f64, f64)> = (0..w)
        .map(|u| {
            let du = u as f64 - mu;
            (scene.gradient[0] * du / 1000.0, du * du)
        })
        .collect();
    for v in 0..h {
        let dv = v as f64 - mv;
        let (row_gradient, dv2) = (scene.gradient[1] * dv / 1000.0, dv * dv);
        // The glare spots that reach this row (`e < 30` somewhere on it).
        let spots: Vec<&Glare> = scene
            .glare
            .iter()
            .filter(|g| {
                let gy = v as f64 - g.center_px[1];
                gy * gy / (2.0 * g.radius_px * g.radius_px).max(1e-6) < 30.0
            })
            .collect();
        for (u, &(col_gradient, du2)) in columns.iter().enumerate() {
            let light = scene.gain
                * (1.0 + col_gradient + row_gradient)
                * (1.0 - 0.16 * (du2 + dv2) / corner2);
            let light = light.max(0.02) as f32;
            let mut glare = 0.0;
            for g in &spots {
                let (gx, gy) = (u as f64 - g.center_px[0], v as f64 - g.center_px[1]);
                let e = (gx * gx + gy * gy) / (2.0 * g.radius_px * g.radius_px).max(1e-6);
                if e < 30.0 {
                    glare += g.strength * (-e).exp();
                }
            }
            let i = v * w + u;
            let p = cv.px[i];
            let add = (255.0 * glare) as f32 * p[3];
            for c in 0..3 {
                planes[c][i] = p[c] * light * wb[c] + add;
            }
        }
    }

    if scene.blur_sigma > 0.05 {
        for plane in &mut planes {
            blur_plane(plane, w, h, scene.blur_sigma)?;
        }
    }

    // Sensor: noise grows with the signal (shot noise) and is partly shared by the channels.
    let mut mat =
        Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC3, Scalar::all(0.0))
            .during("allocating the frame")?;
    {
        let bytes = mat.data_bytes_mut().during("writing the frame")?;
        if scene.noise_sigma > 0.0 {
            let mut rng =
                RNG::new(splitmix(scene.noise_seed ^ 0x5EED)).during("seeding the noise")?;
            let common = normal_plane(&mut rng, w, h)?;
            let own: Vec<Mat> = (0..3)
                .map(|_| normal_plane(&mut rng, w, h))
                .collect::<Result<_, _>>()?;
            let common = common.data_typed::<f32>().during("reading the noise")?;
            let own: Vec<&[f32]> = own
                .iter()
                .map(|n| n.data_typed::<f32>())
                .collect::<opencv::Result<_>>()
                .during("reading the noise")?;
            let sigma = scene.noise_sigma as f32;
            for i in 0..w * h {
                for c in 0..3 {
                    let x = planes[c][i];
                    let k = sigma * ((x.max(0.0) + 24.0) / 152.0).sqrt();
                    let x = x + k * (0.55 * common[i] + 0.85 * own[c][i]);
                    bytes[i * 3 + c] = to_byte(x);
                }
            }
        } else {
            for i in 0..w * h {
                for c in 0..3 {
                    bytes[i * 3 + c] = to_byte(planes[c][i]);
                }
            }
        }
    }

    if let Some(q) = scene.jpeg_quality {
        let mut buf = Vector::<u8>::new();
        let params =
            Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, q.clamp(1, 100) as i32]);
        imgcodecs::imencode(".jpg", &mat, &mut buf, &params)
            .during("encoding the frame as JPEG")?;
        mat =
            imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).during("decoding the JPEG frame")?;
    }

    Ok((mat, truth(m, scene, &cam)))
}

/// The ground truth of `scene`: bucket centres through the true camera pose.
pub fn truth(m: &Machine, scene: &Scene, cam: &PlaneCamera) -> Truth {
    let c = cam.to_px(Point2::from(m.centrifuge.center));
    let radius_px = m.centrifuge.hole_radius * cam.scale();
    let buckets = (0..m.centrifuge.buckets as usize)
        .map(|i| {
            let b = cam.to_px(m.bucket_xy(i, scene.rotor_deg));
            let color = scene.tube(i).map(str::to_owned);
            TruthBucket {
                center_px: [b.x, b.y],
                radius_px,
                occupied: color.is_some(),
                color,
            }
        })
        .collect();
    Truth {
        rotor_center_px: [c.x, c.y],
        buckets,
        scene: scene.clone(),
    }
}

// ---------------------------------------------------------------------------------------------
// Sets of frames

/// The RNG of frame `i` of the set with `seed`.
pub fn frame_rng(seed: u64, i: usize) -> StdRng {
    StdRng::seed_from_u64(splitmix(
        splitmix(seed) ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407),
    ))
}

/// The scene of frame `i` of the set with `seed` (so any frame can be regenerated alone).
pub fn set_scene(m: &Machine, seed: u64, i: usize, cond: Conditions) -> Scene {
    random_scene(m, &mut frame_rng(seed, i), cond)
}

/// Writes `n` frames into `dir` (created if missing): `frame_0000.png` with
/// `frame_0000.json`, its [`Truth`] as pretty JSON.
pub fn write_set(
    m: &Machine,
    seed: u64,
    n: usize,
    dir: &Path,
    cond: Conditions,
) -> Result<(), VisionError> {
    let write_err = |path: &Path, why: String| VisionError::Write {
        path: path.display().to_string(),
        why,
    };
    std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e.to_string()))?;
    for i in 0..n {
        let scene = set_scene(m, seed, i, cond);
        let (img, truth) = render(m, &scene)?;
        let png = dir.join(format!("frame_{i:04}.png"));
        let ok = imgcodecs::imwrite(&png.to_string_lossy(), &img, &Vector::new())
            .during("writing a PNG")?;
        if !ok {
            return Err(write_err(&png, "OpenCV could not write the PNG".to_owned()));
        }
        let json = dir.join(format!("frame_{i:04}.json"));
        let text =
            serde_json::to_string_pretty(&truth).map_err(|e| write_err(&json, e.to_string()))?;
        std::fs::write(&json, text + "\n").map_err(|e| write_err(&json, e.to_string()))?;
    }
    Ok(())
}

impl From<&Truth> for FrameTruth {
    fn from(t: &Truth) -> Self {
        FrameTruth::new(
            "labrun",
            t.rotor_center_px,
            t.buckets.clone(),
            t.scene.rotor_deg,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn benchtop() -> Machine {
        load_machine(builtin("benchtop").unwrap()).unwrap()
    }

    fn six_bucket() -> Machine {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/machines/six_bucket.yaml"
        ))
        .unwrap();
        load_machine(&text).unwrap()
    }

    fn gray_at(img: &Mat, u: i32, v: i32) -> f64 {
        let p = img.at_2d::<core::Vec3b>(v, u).unwrap();
        (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
    }

    /// Mean grey level within `r` px of `c`.
    fn mean_within(img: &Mat, c: [f64; 2], r: f64) -> f64 {
        let (mut sum, mut n) = (0.0, 0.0);
        for v in (c[1] - r).floor() as i32..=(c[1] + r).ceil() as i32 {
            for u in (c[0] - r).floor() as i32..=(c[0] + r).ceil() as i32 {
                if ((u as f64 - c[0]).powi(2) + (v as f64 - c[1]).powi(2)).sqrt() <= r {
                    sum += gray_at(img, u, v);
                    n += 1.0;
                }
            }
        }
        sum / n
    }

    #[test]
    fn the_same_scene_renders_byte_identically() {
        let m = benchtop();
        let scene = set_scene(&m, 7, 3, Conditions::Hard);
        let (a, ta) = render(&m, &scene).unwrap();
        let (b, tb) = render(&m, &scene).unwrap();
        assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
        assert_eq!(ta, tb);
        assert_eq!((a.cols(), a.rows(), a.channels()), (1280, 720, 3));
    }

    #[test]
    fn clean_truth_follows_the_geometry_and_the_drawing() {
        let m = benchtop();
        let scene = Scene::clean(30.0, vec![None, None]);
        let (img, t) = render(&m, &scene).unwrap();
        let scale = PlaneCamera::at_capture(&m).scale();
        assert!(
            (t.rotor_center_px[0] - 640.0).abs() < 1e-9
                && (t.rotor_center_px[1] - 360.0).abs() < 1e-9
        );
        for (i, b) in t.buckets.iter().enumerate() {
            let (du, dv) = (
                b.center_px[0] - t.rotor_center_px[0],
                b.center_px[1] - t.rotor_center_px[1],
            );
            assert!(((du * du + dv * dv).sqrt() - 40.0 * scale).abs() < 1e-6);
            let want = 30.0 + 180.0 * i as f64;
            let got = dv.atan2(du).to_degrees().rem_euclid(360.0);
            assert!((got - want).abs() < 1e-6, "bucket {i}: {got}° want {want}°");
            assert!((b.radius_px - 5.5 * scale).abs() < 1e-9);
            // The drawn hole (dark pixels) is centred on the truth to well under 0.5 px.
            let r = b.radius_px + 3.0;
            let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
            for v in (b.center_px[1] - r) as i32..=(b.center_px[1] + r) as i32 {
                for u in (b.center_px[0] - r) as i32..=(b.center_px[0] + r) as i32 {
                    if gray_at(&img, u, v) < 110.0 {
                        su += u as f64;
                        sv += v as f64;
                        n += 1.0;
                    }
                }
            }
            let (cu, cvv) = (su / n, sv / n);
            let err = ((cu - b.center_px[0]).powi(2) + (cvv - b.center_px[1]).powi(2)).sqrt();
            assert!(err < 0.1, "bucket {i}: drawn centre off by {err} px");
            let area = std::f64::consts::PI * b.radius_px * b.radius_px;
            assert!(
                (n - area).abs() / area < 0.03,
                "hole area {n} px, want {area}"
            );
        }
    }

    #[test]
    fn an_occupied_hole_is_not_dark_and_an_empty_one_is() {
        let m = benchtop();
        for color in ["clear", "red", "purple", "green"] {
            let scene = Scene::clean(75.0, vec![Some(color.to_owned()), None]);
            let (img, t) = render(&m, &scene).unwrap();
            let r = 0.6 * t.buckets[0].radius_px;
            let full = mean_within(&img, t.buckets[0].center_px, r);
            let empty = mean_within(&img, t.buckets[1].center_px, r);
            assert!(full > 45.0, "{color}: occupied hole mean {full}");
            assert!(empty < 30.0, "{color}: empty hole mean {empty}");
            assert!(t.buckets[0].occupied && !t.buckets[1].occupied);
        }
    }

    #[test]
    fn write_set_writes_pairs_that_load_back() {
        let m = benchtop();
        let dir = std::env::temp_dir().join(format!("labrun-render-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        write_set(&m, 11, 2, &dir, Conditions::Hard).unwrap();
        for i in 0..2 {
            let img = imgcodecs::imread(
                &dir.join(format!("frame_{i:04}.png")).to_string_lossy(),
                imgcodecs::IMREAD_COLOR,
            )
            .unwrap();
            assert_eq!((img.cols(), img.rows()), (1280, 720));
            let text = std::fs::read_to_string(dir.join(format!("frame_{i:04}.json"))).unwrap();
            let truth: Truth = serde_json::from_str(&text).unwrap();
            let scene = set_scene(&m, 11, i, Conditions::Hard);
            assert_eq!(truth.scene, scene);
            if i == 0 {
                // The frame regenerates from its JSON, byte for byte.
                let (again, _) = render(&m, &truth.scene).unwrap();
                assert_eq!(again.data_bytes().unwrap(), img.data_bytes().unwrap());
            }
            assert_eq!(truth.buckets.len(), 2);
        }
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 4);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_six_bucket_machine_renders_six_buckets() {
        let m = six_bucket();
        let scene = Scene::clean(10.0, vec![None; 6]);
        let (img, t) = render(&m, &scene).unwrap();
        assert_eq!(t.buckets.len(), 6);
        for b in &t.buckets {
            assert!(mean_within(&img, b.center_px, 0.6 * b.radius_px) < 30.0);
            // The collar around the hole is light.
            let u = (b.center_px[0] + 1.3 * b.radius_px).round() as i32;
            assert!(gray_at(&img, u, b.center_px[1].round() as i32) > 100.0);
        }
    }

    #[test]
    fn random_scenes_cover_every_colour_and_the_hard_cases() {
        let m = benchtop();
        let mut counts = std::collections::HashMap::new();
        let (mut recess, mut glare_on_clear, mut occupied, mut total) = (0, 0, 0, 0);
        for i in 0..600 {
            let s = set_scene(&m, 1, i, Conditions::Hard);
            let cam = s.camera(&m);
            for (k, t) in s.tubes.iter().enumerate() {
                total += 1;
                if let Some(c) = t {
                    occupied += 1;
                    *counts.entry(c.clone()).or_insert(0) += 1;
                    let b = cam.to_px(m.bucket_xy(k, s.rotor_deg));
                    if c == "clear"
                        && s.glare
                            .iter()
                            .any(|g| (g.center_px[0] - b.x).hypot(g.center_px[1] - b.y) < 20.0)
                    {
                        glare_on_clear += 1;
                    }
                }
            }
            if s.distractors
                .iter()
                .any(|d| d.kind == DistractorKind::Recess)
            {
                recess += 1;
            }
            assert!((0.35..=1.8).contains(&s.gain) && s.glare.len() <= 2);
            assert!(
                s.camera_offset_mm.iter().all(|o| o.abs() <= 3.0) && s.height_error_mm.abs() <= 5.0
            );
        }
        for c in COLORS {
            assert!(
                counts.get(*c).copied().unwrap_or(0) > 40,
                "{c}: {:?}",
                counts.get(*c)
            );
        }
        assert!((0.4..0.6).contains(&(occupied as f64 / total as f64)));
        assert!(
            (130..230).contains(&recess),
            "{recess} recesses in 600 frames"
        );
        assert!(glare_on_clear > 30, "{glare_on_clear}");
        let clean = set_scene(&m, 1, 0, Conditions::Clean);
        assert!(
            clean.glare.is_empty() && clean.distractors.is_empty() && clean.jpeg_quality.is_none()
        );
    }
}
