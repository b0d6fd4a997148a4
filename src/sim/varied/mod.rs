//! The second scene family, `varied`: the bench camera's top-down view of the centrifuge
//! rotor drawn by a renderer of its own, sharing nothing with `sim::render`, so that the
//! vision pipeline meets looks it was never tuned for.
//!
//! Each scene draws its geometry and materials afresh: bucket bodies round, rectangular
//! (along the rotor's radius), an open frame, or none at all (the hole straight in the
//! rotor), in metal, anodised colours or black or white plastic; a disc, bar or spoked rotor
//! with a hub of screws, a nut or a knob; a housing in white, grey, blue, green or dark
//! plastic on a bench of laminate, wood, steel, epoxy, a bench pad or a cutting mat. Holes are
//! cones ray-cast from the true camera, so their walls show on the side away from the lens.
//! Tubes are 0.5, 1.5 or 2 mL with flip or screw caps, coloured or clear (the hole showing
//! through, a tinted meniscus, rim highlights). Hard scenes add the light (exposure, gradient,
//! vignette, white balance, glare), sensor noise, blur, a JPEG round trip, distractors and a
//! camera pose error; easy ones keep nominal light and the nominal pose.
//!
//! Everything lies on the bucket-opening plane and is seen through the pinhole
//! `u = cx + fx (x − lens_x) / h`, `v = cy + fy (y − lens_y) / h`, with pixel centres at
//! integer coordinates; every edge is anti-aliased from its signed distance, so a hole's
//! centre in the frame is where the truth says to a small fraction of a pixel.

mod draw;
mod post;
pub(crate) mod raster;
pub(crate) mod scene;

use std::path::Path;

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

pub use scene::{
    Bench, BenchKind, Body, BodyKind, CapStyle, Distractor, Finish, Glare, HoleLook, Housing,
    HousingShape, Hub, HubKind, Light, Liquid, Material, Rotor, RotorKind, ScrewHead, Tube,
    VariedScene, TUBE_COLORS,
};

use crate::machine::Machine;
use crate::vision::{Context, VisionError};

/// The `family` every truth file of this renderer names.
pub const FAMILY: &str = "varied";

/// Largest frame side the renderer draws, px.
const MAX_SIDE: u32 = 8192;

/// One bucket as the camera really sees it: the one truth record every family writes.
pub use crate::vision::eval::TruthBucket;

/// The ground truth of a frame (the JSON beside each image of a set).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    /// Always [`FAMILY`].
    pub family: String,
    /// The rotor axis in the image, through the true camera pose.
    pub rotor_center_px: [f64; 2],
    /// Bucket i stands at yaw + rotor_deg + 360 i / n.
    pub rotor_deg: f64,
    /// In bucket index order, one per bucket of the machine.
    pub buckets: Vec<TruthBucket>,
    pub scene: VariedScene,
}

/// A random scene: geometry, materials and (when `hard`) light, pose error and distractors,
/// with the rotor at `rotor_deg` and `tubes[i]` the colour name in bucket i (`None`: empty).
pub fn random_scene(
    m: &Machine,
    rng: &mut impl Rng,
    hard: bool,
    rotor_deg: f64,
    tubes: Vec<Option<String>>,
) -> VariedScene {
    exact_in_json(scene::random_scene_impl(m, rng, hard, rotor_deg, tubes))
}

/// Rounds every number of a scene to 1e-9 so that it survives its truth file's JSON bit for
/// bit (serde_json reads short decimals exactly), and the file draws the very same frame.
fn exact_in_json(s: VariedScene) -> VariedScene {
    fn round(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Number(n) if n.is_f64() => {
                if let Some(x) = n.as_f64() {
                    if x.abs() < 1e6 {
                        let q = (x * 1e9).round() / 1e9;
                        if let Some(r) = serde_json::Number::from_f64(q) {
                            *n = r;
                        }
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(round),
            serde_json::Value::Object(o) => o.values_mut().for_each(round),
            _ => {}
        }
    }
    let Ok(mut v) = serde_json::to_value(&s) else {
        return s;
    };
    round(&mut v);
    serde_json::from_value(v).unwrap_or(s)
}

/// Frame `i` of the set `seed`: a random rotor angle in [0, 360), each bucket empty or a
/// random colour with probability 1/2. Deterministic in (`seed`, `i`).
pub fn set_scene(m: &Machine, seed: u64, i: usize, hard: bool) -> VariedScene {
    let mut rng = StdRng::seed_from_u64(raster::mix64(
        raster::mix64(seed ^ 0x7661_7269_6564) ^ i as u64,
    ));
    let rotor_deg = rng.gen_range(0.0..360.0);
    let tubes = (0..m.centrifuge.buckets.min(64))
        .map(|_| {
            rng.gen_bool(0.5)
                .then(|| TUBE_COLORS[rng.gen_range(0..TUBE_COLORS.len())].to_string())
        })
        .collect();
    random_scene(m, &mut rng, hard, rotor_deg, tubes)
}

fn bad(what: &'static str, message: String) -> VisionError {
    VisionError::OpenCv {
        during: what,
        message,
    }
}

/// Where the lens really is and how high: the nominal capture pose over the rotor axis plus
/// the scene's pose error.
fn true_pose(m: &Machine, s: &VariedScene) -> ([f64; 2], f64) {
    let c = m.centrifuge.center;
    (
        [c[0] + s.camera_offset_mm[0], c[1] + s.camera_offset_mm[1]],
        m.camera.capture_height + s.height_error_mm,
    )
}

/// The truth of a scene: where the rotor axis and the holes image through the true pose.
pub fn truth(m: &Machine, s: &VariedScene) -> FrameTruth {
    let cam = &m.camera;
    let (lens, h) = true_pose(m, s);
    let project = |p: [f64; 2]| {
        [
            cam.cx + cam.fx * (p[0] - lens[0]) / h,
            cam.cy + cam.fy * (p[1] - lens[1]) / h,
        ]
    };
    let radius_px = m.centrifuge.hole_radius * 0.5 * (cam.fx + cam.fy) / h;
    let buckets = scene::bucket_poses(m, s.rotor_deg)
        .into_iter()
        .enumerate()
        .map(|(i, (c, _))| {
            let tube = s.tubes.get(i).and_then(|t| t.as_ref());
            TruthBucket {
                center_px: project(c),
                radius_px,
                occupied: tube.is_some(),
                color: tube.map(|t| t.color.clone()),
            }
        })
        .collect();
    FrameTruth {
        family: FAMILY.to_string(),
        rotor_center_px: project(m.centrifuge.center),
        rotor_deg: s.rotor_deg,
        buckets,
        scene: s.clone(),
    }
}

/// Draws a scene: a BGR 8-bit frame at the machine's resolution (the same bytes every time
/// for the same scene) and its truth.
pub fn render(m: &Machine, scene: &VariedScene) -> Result<(Mat, FrameTruth), VisionError> {
    let cam = &m.camera;
    let [w, h] = cam.resolution;
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(bad(
            "checking the camera",
            format!("cannot draw a {w}x{h} frame: each side must be 1 to {MAX_SIDE} px"),
        ));
    }
    let (lens, height) = true_pose(m, scene);
    let finite = [cam.fx, cam.fy, cam.cx, cam.cy, lens[0], lens[1], height]
        .iter()
        .all(|x| x.is_finite());
    if !finite || cam.fx <= 0.0 || cam.fy <= 0.0 || height < 1.0 {
        return Err(bad(
            "checking the camera",
            format!(
                "cannot project with fx {}, fy {}, lens at {:?} and {} mm over the buckets",
                cam.fx, cam.fy, lens, height
            ),
        ));
    }
    let c = &m.centrifuge;
    let sizes = [
        c.center[0],
        c.center[1],
        c.bucket_radius,
        c.hole_radius,
        c.yaw_deg,
    ];
    if !sizes.iter().all(|x| x.is_finite()) || c.hole_radius <= 0.0 || c.buckets > 64 {
        return Err(bad(
            "checking the centrifuge",
            "the rotor's centre, radii, yaw and bucket count must be finite, with 1 to 64 buckets"
                .to_string(),
        ));
    }
    if !scene.rotor_deg.is_finite() {
        return Err(bad(
            "checking the scene",
            format!("the rotor angle {} is not a number", scene.rotor_deg),
        ));
    }
    let mut cv = raster::Canvas::new(
        w as usize,
        h as usize,
        lens,
        height,
        [cam.fx, cam.fy, cam.cx, cam.cy],
    );
    draw::draw(m, scene, &mut cv)?;
    let img = post::develop(cv, &scene.light, scene.noise_seed)?;
    Ok((img, truth(m, scene)))
}

/// Renders `n` frames of the set `seed` into `dir`: `frame_0000.png` and `frame_0000.json`
/// (its [`FrameTruth`]), and so on.
pub fn write_set(
    m: &Machine,
    seed: u64,
    n: usize,
    dir: &Path,
    hard: bool,
) -> Result<(), VisionError> {
    std::fs::create_dir_all(dir).map_err(|e| VisionError::Write {
        path: dir.display().to_string(),
        why: e.to_string(),
    })?;
    for i in 0..n {
        let scene = set_scene(m, seed, i, hard);
        let (img, truth) = render(m, &scene)?;
        let png = dir.join(format!("frame_{i:04}.png"));
        let ok = imgcodecs::imwrite(&png.to_string_lossy(), &img, &Vector::new())
            .during("writing a frame")?;
        if !ok {
            return Err(VisionError::Write {
                path: png.display().to_string(),
                why: "OpenCV could not write the PNG".to_string(),
            });
        }
        let json = dir.join(format!("frame_{i:04}.json"));
        let text = serde_json::to_string_pretty(&truth).map_err(|e| VisionError::Write {
            path: json.display().to_string(),
            why: e.to_string(),
        })?;
        std::fs::write(&json, text).map_err(|e| VisionError::Write {
            path: json.display().to_string(),
            why: e.to_string(),
        })?;
    }
    Ok(())
}

impl From<&FrameTruth> for crate::vision::eval::FrameTruth {
    fn from(t: &FrameTruth) -> Self {
        crate::vision::eval::FrameTruth::new(
            &t.family,
            t.rotor_center_px,
            t.buckets.clone(),
            t.rotor_deg,
        )
    }
}
