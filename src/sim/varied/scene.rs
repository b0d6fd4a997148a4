//! What decides a varied frame, and how a random one is drawn up: the bench, the housing,
//! the rotor and its hub, the bucket bodies and their holes, the tubes, the distractors, the
//! light and the camera's pose error. Lengths are mm on the bucket-opening plane, colours
//! linear-light RGB reflectances.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::raster::{dir, grey, hsv, len, lerp, sd_box, sd_circle, sd_segment, sub, Rgb, P};
use crate::machine::Machine;

/// Everything that decides a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariedScene {
    /// Rotor angle, degrees (added to the machine's yaw).
    pub rotor_deg: f64,
    /// One entry per bucket index: the tube in it, `None` when the bucket is empty. Missing
    /// entries are empty buckets; entries beyond the machine's bucket count are ignored.
    pub tubes: Vec<Option<Tube>>,
    pub bench: Bench,
    pub housing: Housing,
    pub rotor: Rotor,
    pub hub: Hub,
    pub body: Body,
    pub hole: HoleLook,
    pub light: Light,
    /// The camera's true position relative to its nominal capture pose (over the rotor
    /// axis), mm.
    pub camera_offset_mm: [f64; 2],
    /// The camera's true height error (positive: higher, so things look smaller), mm.
    pub height_error_mm: f64,
    pub distractors: Vec<Distractor>,
    /// Seeds the sensor noise and the surface textures.
    pub noise_seed: u64,
}

/// How a surface's texture and sheen look.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Finish {
    /// Machined metal with fine streaks (circular on a rotor, straight elsewhere).
    Brushed,
    /// Bead-blasted metal: a fine even grain.
    Blasted,
    /// Anodised aluminium: a coloured, slightly mottled grain.
    Anodised,
    /// Moulded plastic: smooth, faint mottling.
    Plastic,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub rgb: Rgb,
    pub finish: Finish,
    /// 0..1: how much glare the surface takes.
    pub gloss: f64,
    /// Strength of the texture, as a fraction of the brightness.
    pub grain: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BenchKind {
    Laminate,
    Wood,
    Steel,
    Epoxy,
    Pad,
    CuttingMat,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bench {
    pub kind: BenchKind,
    pub rgb: Rgb,
    /// A second colour (wood grain, speckles, grid lines).
    pub rgb2: Rgb,
    /// Scale of the pattern, mm.
    pub scale_mm: f64,
    /// Direction of the grain or grid, degrees.
    pub angle_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HousingShape {
    Round,
    /// A rounded square of side 2 × outer radius.
    Square {
        corner_mm: f64,
    },
}

/// The centrifuge's housing: a top surface around the rotor's well.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Housing {
    pub shape: HousingShape,
    pub outer_mm: f64,
    /// Radius of the well the rotor turns in.
    pub well_mm: f64,
    pub material: Material,
    /// A rubber gasket ring at the well's edge: its colour and width.
    pub gasket: Option<(Rgb, f64)>,
    /// The well's floor, far below the rotor.
    pub well_rgb: Rgb,
    /// How far the housing's shadow falls on the bench, relative to the light's shadow length.
    pub height_mm: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RotorKind {
    /// A solid disc, with `lightening` round holes between the buckets and, with `cutouts`,
    /// a slot around each bucket body that shows the well below.
    Disc { lightening: u32, cutouts: bool },
    /// One arm per bucket (two buckets: a bar), `half_width_mm` wide each side.
    Bar {
        half_width_mm: f64,
        round_ends: bool,
    },
    /// An outer rim joined to the hub by spokes; a pad carries each bucket.
    Spoked {
        spokes: u32,
        spoke_mm: f64,
        rim_mm: f64,
    },
}

impl RotorKind {
    pub fn name(&self) -> &'static str {
        match self {
            RotorKind::Disc { .. } => "disc",
            RotorKind::Bar { .. } => "bar",
            RotorKind::Spoked { .. } => "spoked",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rotor {
    pub kind: RotorKind,
    pub radius_mm: f64,
    pub material: Material,
    /// Width of the rounded edge, mm.
    pub bevel_mm: f64,
    /// Radius of the pad around each bucket (bar ends, spoked pads, bodiless holes), mm.
    pub pad_mm: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HubKind {
    /// A flat hub with `count` socket screws on a circle.
    Screws {
        count: u32,
        circle_mm: f64,
        head_mm: f64,
    },
    /// A hex nut on a threaded stud.
    Nut { across_mm: f64 },
    /// A round knurled knob.
    Knob { ridges: u32 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hub {
    pub kind: HubKind,
    pub radius_mm: f64,
    pub material: Material,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyKind {
    Round {
        radius_mm: f64,
    },
    /// Oriented along the rotor's radius: `half_mm` = [radial, tangential].
    Rect {
        half_mm: [f64; 2],
        corner_mm: f64,
    },
    /// An open frame: an outline (ring or square) joined by struts to a collar round the hole.
    Frame {
        square: bool,
        half_mm: f64,
        bar_mm: f64,
        collar_mm: f64,
        struts: u32,
        strut_deg: f64,
    },
    /// No body: the hole goes straight into the rotor.
    None,
}

impl BodyKind {
    pub fn name(&self) -> &'static str {
        match self {
            BodyKind::Round { .. } => "round",
            BodyKind::Rect { .. } => "rect",
            BodyKind::Frame { .. } => "frame",
            BodyKind::None => "none",
        }
    }

    /// The body's reach from the bucket centre along the rotor's radius and across it.
    pub fn extent(&self) -> [f64; 2] {
        match *self {
            BodyKind::Round { radius_mm } => [radius_mm, radius_mm],
            BodyKind::Rect { half_mm, .. } => half_mm,
            BodyKind::Frame { half_mm, .. } => [half_mm, half_mm],
            BodyKind::None => [0.0, 0.0],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub kind: BodyKind,
    pub material: Material,
    /// Trunnion pins on the body's sides (a swing bucket's pivots).
    pub pins: bool,
}

/// How the holes look inside: a cone seen from above.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleLook {
    pub depth_mm: f64,
    /// Radius lost per mm of depth.
    pub taper: f64,
    /// The wall's brightness at the top, relative to the surface around the hole.
    pub wall: f64,
    /// Depth over which the wall's light falls by 1/e, mm.
    pub falloff_mm: f64,
    /// The floor's reflectance (it is always kept darker than the wall's top).
    pub floor: f64,
    /// A machined chamfer round the opening: its width (mm) and brightness factor.
    pub chamfer: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CapStyle {
    /// A flip cap: a lid with a tab sticking out at `tab_deg` and a recessed centre.
    Flip {
        tab_deg: f64,
        tab_len_mm: f64,
        tab_w_mm: f64,
        ring: f64,
    },
    /// A screw cap with ridges on its skirt.
    Screw { ridges: u32, skirt: f64 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Liquid {
    /// The liquid's faint tint.
    pub rgb: Rgb,
    /// The meniscus ring's radius, relative to the hole.
    pub meniscus: f64,
    pub strength: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tube {
    /// The colour name labrun knows (`clear` for an uncoloured tube).
    pub color: String,
    /// 0.5, 1.5 or 2.0.
    pub ml: f64,
    pub cap_mm: f64,
    pub style: CapStyle,
    pub rgb: Rgb,
    /// 1: opaque; a clear tube lets most of the hole through.
    pub opacity: f64,
    pub gloss: f64,
    pub liquid: Option<Liquid>,
    /// How high the cap's top stands above the opening, mm.
    #[serde(default)]
    pub rise_mm: f64,
}

impl Tube {
    pub fn is_clear(&self) -> bool {
        self.color == "clear"
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Glare {
    pub center_mm: P,
    pub radius_mm: f64,
    /// Peak linear light added on a fully glossy surface.
    pub strength: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Exposure: 1 is nominal.
    pub gain: f64,
    /// Relative brightness change per 1000 px along u and v, from the image centre.
    pub gradient: [f64; 2],
    /// Brightness lost in the frame's corners.
    pub vignette: f64,
    /// Per-channel (R, G, B) white-balance factors.
    pub white_balance: [f64; 3],
    /// Direction towards the main light, degrees in the image plane.
    pub light_deg: f64,
    /// The room's light over the bench: brightest at `lamp_mm` from the rotor axis, falling
    /// off over `lamp_spread_mm`, by up to `lamp` of the brightness; plus a faint mottle.
    pub lamp_mm: [f64; 2],
    pub lamp_spread_mm: f64,
    pub lamp: f64,
    /// How far shadows fall per mm of height, mm.
    pub shadow_mm: f64,
    pub shadow_soft_mm: f64,
    pub shadow_strength: f64,
    pub glare: Vec<Glare>,
    /// Sensor noise, 8-bit units, at mid grey.
    pub noise_sigma: f64,
    /// Optical blur, Gaussian sigma in px (0: none).
    pub blur_sigma: f64,
    /// JPEG round trip at this quality, as an MJPEG webcam stream does.
    pub jpeg_quality: Option<u8>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScrewHead {
    Hex,
    Phillips,
}

/// Something on the bench that is none of the machine's business.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Distractor {
    Screw {
        center_mm: P,
        head_mm: f64,
        head: ScrewHead,
        angle_deg: f64,
        material: Material,
    },
    Label {
        center_mm: P,
        half_mm: P,
        angle_deg: f64,
        paper: Rgb,
        ink: Rgb,
        lines: Vec<String>,
        handwritten: bool,
    },
    Tape {
        center_mm: P,
        half_mm: P,
        angle_deg: f64,
        rgb: Rgb,
        opacity: f64,
        gloss: f64,
    },
    /// A fingerprint (ridges `ridge_mm` apart) or a plain smudge (`ridge_mm` 0).
    Smudge {
        center_mm: P,
        half_mm: P,
        angle_deg: f64,
        ridge_mm: f64,
        strength: f64,
    },
    Washer {
        center_mm: P,
        outer_mm: f64,
        inner_mm: f64,
        material: Material,
    },
    /// A tube cap lying loose, upside down or not.
    Cap {
        center_mm: P,
        radius_mm: f64,
        rgb: Rgb,
        tab_deg: f64,
    },
}

impl Distractor {
    /// A centre and a radius that holds the whole footprint, mm.
    pub fn bounds(&self) -> (P, f64) {
        match self {
            Distractor::Screw {
                center_mm, head_mm, ..
            } => (*center_mm, *head_mm),
            Distractor::Label {
                center_mm, half_mm, ..
            }
            | Distractor::Tape {
                center_mm, half_mm, ..
            }
            | Distractor::Smudge {
                center_mm, half_mm, ..
            } => (*center_mm, len(*half_mm) + 1.0),
            Distractor::Washer {
                center_mm,
                outer_mm,
                ..
            } => (*center_mm, *outer_mm),
            Distractor::Cap {
                center_mm,
                radius_mm,
                ..
            } => (*center_mm, radius_mm + 4.0),
        }
    }

    /// Signed distance from `q` to the distractor's footprint, mm.
    pub fn distance(&self, q: P) -> f64 {
        match self {
            Distractor::Screw {
                center_mm, head_mm, ..
            } => sd_circle(sub(q, *center_mm), *head_mm),
            Distractor::Label {
                center_mm,
                half_mm,
                angle_deg,
                ..
            }
            | Distractor::Tape {
                center_mm,
                half_mm,
                angle_deg,
                ..
            }
            | Distractor::Smudge {
                center_mm,
                half_mm,
                angle_deg,
                ..
            } => sd_box(
                super::raster::local(q, *center_mm, dir(*angle_deg)),
                *half_mm,
                0.0,
            ),
            Distractor::Washer {
                center_mm,
                outer_mm,
                ..
            } => sd_circle(sub(q, *center_mm), *outer_mm),
            Distractor::Cap {
                center_mm,
                radius_mm,
                tab_deg,
                ..
            } => {
                let d = sub(q, *center_mm);
                let t = dir(*tab_deg);
                sd_circle(d, *radius_mm).min(sd_segment(
                    d,
                    [0.0, 0.0],
                    [t[0] * (radius_mm + 2.5), t[1] * (radius_mm + 2.5)],
                    1.5,
                ))
            }
        }
    }
}

// ---- colours ---------------------------------------------------------------------------

/// The tube colours labrun names.
pub const TUBE_COLORS: &[&str] = &[
    "red", "orange", "yellow", "green", "blue", "purple", "pink", "clear",
];

/// A cap colour of the named hue, its saturation and brightness varied but still plainly
/// that colour; `None` for a name the renderer does not know.
pub fn cap_rgb(name: &str, rng: &mut impl Rng) -> Option<Rgb> {
    let (h, s, v) = match name {
        "red" => (
            rng.gen_range(-6.0..5.0),
            rng.gen_range(0.78..0.95),
            rng.gen_range(0.62..0.92),
        ),
        "orange" => (
            rng.gen_range(19.0..30.0),
            rng.gen_range(0.85..1.0),
            rng.gen_range(0.88..1.0),
        ),
        "yellow" => (
            rng.gen_range(49.0..58.0),
            rng.gen_range(0.72..0.95),
            rng.gen_range(0.86..1.0),
        ),
        "green" => (
            rng.gen_range(105.0..145.0),
            rng.gen_range(0.6..0.9),
            rng.gen_range(0.5..0.82),
        ),
        "blue" => (
            rng.gen_range(202.0..224.0),
            rng.gen_range(0.65..0.95),
            rng.gen_range(0.55..0.9),
        ),
        "purple" => (
            rng.gen_range(266.0..288.0),
            rng.gen_range(0.45..0.75),
            rng.gen_range(0.5..0.78),
        ),
        "pink" => (
            rng.gen_range(322.0..342.0),
            rng.gen_range(0.35..0.6),
            rng.gen_range(0.88..1.0),
        ),
        "clear" => return Some(grey(0.80)),
        _ => return None,
    };
    Some(hsv(h, s, v))
}

fn pick<T: Copy>(rng: &mut impl Rng, xs: &[T]) -> T {
    xs[rng.gen_range(0..xs.len())]
}

fn metal(rng: &mut impl Rng, bright: f64) -> Material {
    let v = bright * rng.gen_range(0.8..1.1);
    let tint = rng.gen_range(-0.03..0.03);
    Material {
        rgb: [v * (1.0 + tint), v, v * (1.0 - tint)],
        finish: if rng.gen_bool(0.6) {
            Finish::Brushed
        } else {
            Finish::Blasted
        },
        gloss: rng.gen_range(0.5..0.9),
        grain: rng.gen_range(0.05..0.14),
    }
}

fn anodised(rng: &mut impl Rng) -> Material {
    let (h, s, v) = pick(
        rng,
        &[
            (355.0, 0.65, 0.55),
            (215.0, 0.7, 0.55),
            (45.0, 0.6, 0.7),
            (280.0, 0.5, 0.45),
            (150.0, 0.55, 0.45),
            (190.0, 0.3, 0.5),
            (0.0, 0.0, 0.16),
        ],
    );
    Material {
        rgb: hsv(
            h + rng.gen_range(-6.0..6.0),
            (s * rng.gen_range(0.8..1.15_f64)).min(1.0),
            v * rng.gen_range(0.85..1.15),
        ),
        finish: Finish::Anodised,
        gloss: rng.gen_range(0.35..0.65),
        grain: rng.gen_range(0.04..0.1),
    }
}

fn plastic(rng: &mut impl Rng, v: f64, gloss: f64) -> Material {
    let warm = rng.gen_range(-0.03..0.04);
    Material {
        rgb: [v * (1.0 + warm), v, v * (1.0 - warm)],
        finish: Finish::Plastic,
        gloss: gloss * rng.gen_range(0.7..1.3),
        grain: rng.gen_range(0.015..0.05),
    }
}

fn body_material(rng: &mut impl Rng) -> Material {
    match rng.gen_range(0..4) {
        0 => metal(rng, 0.42),
        1 => anodised(rng),
        2 => {
            let v = rng.gen_range(0.022..0.05);
            plastic(rng, v, 0.5)
        }
        _ => {
            let v = rng.gen_range(0.5..0.72);
            plastic(rng, v, 0.3)
        }
    }
}

fn rotor_material(rng: &mut impl Rng) -> Material {
    match rng.gen_range(0..5) {
        0 | 1 => metal(rng, 0.45),
        2 => anodised(rng),
        3 => {
            let v = rng.gen_range(0.025..0.06);
            plastic(rng, v, 0.45)
        }
        _ => {
            let v = rng.gen_range(0.3..0.65);
            plastic(rng, v, 0.3)
        }
    }
}

fn housing_material(rng: &mut impl Rng) -> Material {
    let rgb = match rng.gen_range(0..5) {
        0 => grey(rng.gen_range(0.55..0.78)),
        1 => grey(rng.gen_range(0.16..0.36)),
        2 => hsv(
            rng.gen_range(200.0..222.0),
            rng.gen_range(0.35..0.7),
            rng.gen_range(0.5..0.82),
        ),
        3 => hsv(
            rng.gen_range(115.0..165.0),
            rng.gen_range(0.3..0.6),
            rng.gen_range(0.42..0.72),
        ),
        _ => grey(rng.gen_range(0.018..0.05)),
    };
    Material {
        rgb,
        finish: Finish::Plastic,
        gloss: rng.gen_range(0.15..0.5),
        grain: rng.gen_range(0.01..0.04),
    }
}

fn bench(rng: &mut impl Rng) -> Bench {
    let kind = pick(
        rng,
        &[
            BenchKind::Laminate,
            BenchKind::Wood,
            BenchKind::Steel,
            BenchKind::Epoxy,
            BenchKind::Pad,
            BenchKind::CuttingMat,
        ],
    );
    let (rgb, rgb2, scale) = match kind {
        BenchKind::Laminate => {
            let v = rng.gen_range(0.35..0.7);
            (grey(v), grey(v * 0.6), rng.gen_range(0.3..0.8))
        }
        BenchKind::Wood => {
            let a = hsv(
                rng.gen_range(22.0..36.0),
                rng.gen_range(0.35..0.6),
                rng.gen_range(0.5..0.8),
            );
            (a, lerp(a, grey(0.0), 0.45), rng.gen_range(1.5..4.0))
        }
        BenchKind::Steel => {
            let v = rng.gen_range(0.35..0.55);
            (grey(v), grey(v * 0.8), rng.gen_range(0.2..0.5))
        }
        BenchKind::Epoxy => {
            let v = rng.gen_range(0.015..0.04);
            (grey(v), grey(v * 2.0), rng.gen_range(0.2..0.6))
        }
        BenchKind::Pad => {
            let a = if rng.gen_bool(0.5) {
                grey(rng.gen_range(0.6..0.8))
            } else {
                hsv(
                    rng.gen_range(195.0..215.0),
                    rng.gen_range(0.2..0.45),
                    rng.gen_range(0.65..0.85),
                )
            };
            (a, mul3(a, 0.85), rng.gen_range(0.3..0.7))
        }
        BenchKind::CuttingMat => {
            let a = hsv(
                rng.gen_range(140.0..170.0),
                rng.gen_range(0.45..0.7),
                rng.gen_range(0.3..0.5),
            );
            (a, grey(rng.gen_range(0.5..0.7)), pick(rng, &[10.0, 12.7]))
        }
    };
    Bench {
        kind,
        rgb,
        rgb2,
        scale_mm: scale,
        angle_deg: rng.gen_range(-20.0..20.0),
    }
}

fn mul3(c: Rgb, k: f64) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

fn tube(rng: &mut impl Rng, name: &str, hr: f64) -> Tube {
    let size = rng.gen_range(0..3);
    let ml = [0.5, 1.5, 2.0][size];
    let cap = hr
        * match size {
            0 => rng.gen_range(0.75..0.86),
            1 => rng.gen_range(0.86..1.0),
            _ => rng.gen_range(0.96..1.1),
        };
    let style = if rng.gen_bool(0.7) {
        CapStyle::Flip {
            tab_deg: rng.gen_range(0.0..360.0),
            tab_len_mm: rng.gen_range(1.4..2.8),
            tab_w_mm: rng.gen_range(2.4..4.0),
            ring: rng.gen_range(0.55..0.8),
        }
    } else {
        CapStyle::Screw {
            ridges: rng.gen_range(24..48),
            skirt: rng.gen_range(0.12..0.22),
        }
    };
    let clear = name == "clear";
    let rgb = cap_rgb(name, rng).unwrap_or(grey(0.3));
    let liquid = (clear && rng.gen_bool(0.6)).then(|| Liquid {
        rgb: hsv(
            rng.gen_range(0.0..360.0),
            rng.gen_range(0.0..0.25),
            rng.gen_range(0.7..1.0),
        ),
        meniscus: rng.gen_range(0.55..0.85),
        strength: rng.gen_range(0.25..0.6),
    });
    Tube {
        color: name.to_string(),
        ml,
        cap_mm: cap,
        style,
        rgb,
        opacity: if clear {
            rng.gen_range(0.25..0.5)
        } else {
            rng.gen_range(0.88..1.0)
        },
        gloss: if clear {
            rng.gen_range(0.7..1.0)
        } else {
            rng.gen_range(0.3..0.7)
        },
        liquid,
        rise_mm: 0.0,
    }
}

/// Where the buckets stand, gantry mm: centre and unit radial direction.
pub fn bucket_poses(m: &Machine, rotor_deg: f64) -> Vec<(P, P)> {
    let c = &m.centrifuge;
    let n = c.buckets.max(1);
    (0..c.buckets)
        .map(|i| {
            let d = dir(c.yaw_deg + rotor_deg + 360.0 * i as f64 / n as f64);
            (
                [
                    c.center[0] + c.bucket_radius * d[0],
                    c.center[1] + c.bucket_radius * d[1],
                ],
                d,
            )
        })
        .collect()
}

const LABEL_TEXT: &[&str] = &[
    "miniPCR",
    "GYRO",
    "10,000 RPM",
    "CAUTION",
    "DO NOT OPEN",
    "WHILE SPINNING",
    "SN 04-1172",
    "LOT 2291B",
    "PCR mix 4C",
    "RNase free",
    "BALANCE!",
    "Cal. due 03/25",
    "A.R. 14/2",
    "max 2 mL",
    "Lab 3.12",
    "property of",
    "BIOLAB",
];

pub fn random_scene_impl(
    m: &Machine,
    rng: &mut impl Rng,
    hard: bool,
    rotor_deg: f64,
    tubes: Vec<Option<String>>,
) -> VariedScene {
    let hr = m.centrifuge.hole_radius.abs();
    let br = m.centrifuge.bucket_radius.abs();

    // Bodies (one kind for every bucket, as on a real rotor).
    let body_kind = match rng.gen_range(0..4) {
        0 => BodyKind::Round {
            radius_mm: hr * rng.gen_range(1.2..2.2),
        },
        1 => {
            let a = hr * rng.gen_range(1.2..2.2);
            let b = if rng.gen_bool(0.4) {
                a
            } else {
                hr * rng.gen_range(1.2..2.2)
            };
            BodyKind::Rect {
                half_mm: [a, b],
                corner_mm: hr * rng.gen_range(0.05..0.5),
            }
        }
        2 => {
            let half = hr * rng.gen_range(1.5..2.2);
            BodyKind::Frame {
                square: rng.gen_bool(0.5),
                half_mm: half,
                bar_mm: hr * rng.gen_range(0.15..0.3),
                collar_mm: hr * rng.gen_range(0.18..0.35),
                struts: pick(rng, &[2, 3, 4, 4, 6]),
                strut_deg: {
                    let free = rng.gen_range(0.0..90.0);
                    pick(rng, &[0.0, 45.0, free])
                },
            }
        }
        _ => BodyKind::None,
    };
    let body = Body {
        kind: body_kind,
        material: body_material(rng),
        pins: !matches!(body_kind, BodyKind::None) && rng.gen_bool(0.5),
    };
    let ext = body.kind.extent();
    let pad = if matches!(body_kind, BodyKind::None) {
        hr * rng.gen_range(1.35..2.2)
    } else {
        ext[0].max(ext[1]) * rng.gen_range(0.9..1.15)
    };

    // The rotor reaches past the buckets by a random margin.
    let reach = br + ext[0].max(pad);
    let radius = reach + hr * rng.gen_range(0.2..2.0);
    let kind = match rng.gen_range(0..3) {
        0 => RotorKind::Disc {
            lightening: if rng.gen_bool(0.4) {
                m.centrifuge.buckets
            } else {
                0
            },
            cutouts: !matches!(body_kind, BodyKind::None) && rng.gen_bool(0.4),
        },
        1 => RotorKind::Bar {
            half_width_mm: ext[1].max(pad) * rng.gen_range(1.0..1.35),
            round_ends: rng.gen_bool(0.5),
        },
        _ => RotorKind::Spoked {
            spokes: m.centrifuge.buckets.max(1) * rng.gen_range(1..4),
            spoke_mm: rng.gen_range(1.2..2.6),
            rim_mm: rng.gen_range(1.8..4.5),
        },
    };
    let rotor = Rotor {
        kind,
        radius_mm: radius,
        material: rotor_material(rng),
        bevel_mm: rng.gen_range(0.4..1.6),
        pad_mm: pad,
    };

    let hub_r = (br * rng.gen_range(0.12..0.3))
        .min(br - ext[0].max(pad) - 1.0)
        .max(1.0);
    let hub = Hub {
        kind: match rng.gen_range(0..3) {
            0 => HubKind::Screws {
                count: rng.gen_range(0..7),
                circle_mm: hub_r * rng.gen_range(0.5..0.7),
                head_mm: (hub_r * 0.22).clamp(0.8, 2.2),
            },
            1 => HubKind::Nut {
                across_mm: hub_r * rng.gen_range(0.7..1.1),
            },
            _ => HubKind::Knob {
                ridges: if rng.gen_bool(0.6) {
                    rng.gen_range(16..36)
                } else {
                    0
                },
            },
        },
        radius_mm: hub_r,
        material: match rng.gen_range(0..3) {
            0 => metal(rng, 0.5),
            1 => plastic(rng, 0.03, 0.5),
            _ => rotor.material.clone(),
        },
    };

    let well = radius + rng.gen_range(1.5..6.0);
    let housing = Housing {
        shape: if rng.gen_bool(0.5) {
            HousingShape::Round
        } else {
            HousingShape::Square {
                corner_mm: rng.gen_range(8.0..30.0),
            }
        },
        outer_mm: well + rng.gen_range(8.0..40.0),
        well_mm: well,
        material: housing_material(rng),
        gasket: rng
            .gen_bool(0.35)
            .then(|| (grey(rng.gen_range(0.015..0.04)), rng.gen_range(0.8..2.0))),
        well_rgb: grey(rng.gen_range(0.01..0.06)),
        height_mm: rng.gen_range(4.0..15.0),
    };

    let hole = HoleLook {
        depth_mm: rng.gen_range(6.0..22.0),
        taper: rng.gen_range(0.0..0.2),
        wall: rng.gen_range(0.15..0.6),
        falloff_mm: rng.gen_range(1.5..8.0),
        floor: rng.gen_range(0.002..0.03),
        chamfer: rng
            .gen_bool(0.5)
            .then(|| (rng.gen_range(0.15..0.5), rng.gen_range(1.05..1.5))),
    };

    let tubes: Vec<Option<Tube>> = tubes
        .into_iter()
        .map(|t| t.map(|name| tube(rng, &name, hr)))
        .collect();

    // Light.
    let light_deg = rng.gen_range(0.0..360.0);
    let mut light = if hard {
        Light {
            gain: rng.gen_range(0.5..1.6),
            gradient: [rng.gen_range(-0.35..0.35), rng.gen_range(-0.35..0.35)],
            vignette: rng.gen_range(0.0..0.4),
            white_balance: [
                1.0 + rng.gen_range(-0.04..0.04),
                1.0 + rng.gen_range(-0.04..0.04),
                1.0 + rng.gen_range(-0.04..0.04),
            ],
            light_deg,
            lamp_mm: lamp_at(rng, light_deg),
            lamp_spread_mm: rng.gen_range(60.0..200.0),
            lamp: rng.gen_range(0.1..0.45),
            shadow_mm: rng.gen_range(0.15..1.2),
            shadow_soft_mm: rng.gen_range(0.3..2.0),
            shadow_strength: rng.gen_range(0.1..0.55),
            glare: Vec::new(),
            noise_sigma: rng.gen_range(1.0..6.0),
            blur_sigma: rng.gen_range(0.0..1.3),
            jpeg_quality: rng.gen_bool(0.5).then(|| rng.gen_range(45..93)),
        }
    } else {
        Light {
            gain: 1.0,
            gradient: [0.0, 0.0],
            vignette: rng.gen_range(0.0..0.12),
            white_balance: [1.0; 3],
            light_deg,
            lamp_mm: lamp_at(rng, light_deg),
            lamp_spread_mm: rng.gen_range(90.0..200.0),
            lamp: rng.gen_range(0.04..0.15),
            shadow_mm: rng.gen_range(0.2..0.6),
            shadow_soft_mm: rng.gen_range(0.6..1.5),
            shadow_strength: rng.gen_range(0.12..0.3),
            glare: Vec::new(),
            noise_sigma: rng.gen_range(0.5..1.2),
            blur_sigma: rng.gen_range(0.25..0.6),
            jpeg_quality: None,
        }
    };

    let (camera_offset_mm, height_error_mm) = if hard {
        (
            [rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0)],
            rng.gen_range(-5.0..5.0),
        )
    } else {
        ([0.0, 0.0], 0.0)
    };

    let poses = bucket_poses(m, rotor_deg);
    let center = m.centrifuge.center;
    let mut distractors = Vec::new();
    if hard {
        // Glare: on caps (clear ones most of all), on metal.
        for (i, (c, _)) in poses.iter().enumerate() {
            if let Some(Some(t)) = tubes.get(i) {
                let p = if t.is_clear() { 0.6 } else { 0.2 };
                if rng.gen_bool(p) {
                    let o = dir(rng.gen_range(0.0..360.0));
                    let k = t.cap_mm * rng.gen_range(0.1..0.7);
                    light.glare.push(Glare {
                        center_mm: [c[0] + o[0] * k, c[1] + o[1] * k],
                        radius_mm: t.cap_mm * rng.gen_range(0.15..0.5),
                        strength: rng.gen_range(0.3..1.5),
                    });
                }
            }
        }
        if rng.gen_bool(0.35) {
            let o = dir(rng.gen_range(0.0..360.0));
            let r = radius * rng.gen_range(0.2..0.95);
            light.glare.push(Glare {
                center_mm: [center[0] + o[0] * r, center[1] + o[1] * r],
                radius_mm: rng.gen_range(2.0..12.0),
                strength: rng.gen_range(0.2..1.0),
            });
        }

        let view = [
            m.camera.resolution[0] as f64 * m.camera.capture_height / m.camera.fx.abs().max(1e-9),
            m.camera.resolution[1] as f64 * m.camera.capture_height / m.camera.fy.abs().max(1e-9),
        ];
        let n = rng.gen_range(1..7);
        for _ in 0..n {
            for _try in 0..30 {
                let d = distractor(rng, center, radius, &housing, hub_r, view);
                let clear_of_holes = poses.iter().all(|(c, _)| d.distance(*c) > hr * 1.4 + 0.5);
                // Nothing hangs across the open well: it lies on the housing (or the bench),
                // or wholly on the rotor.
                let (at, bound) = d.bounds();
                let supported = d.distance(center) > housing.well_mm + 1.0
                    || len(sub(at, center)) + bound < radius - 1.0;
                if clear_of_holes && supported {
                    distractors.push(d);
                    break;
                }
            }
        }
    }

    // The caps stand as high as the machine says, give or take how the tubes are seated.
    let mut tubes = tubes;
    for t in tubes.iter_mut().flatten() {
        t.rise_mm = (m.tubes.cap_rise_mm + rng.gen_range(-1.0..1.0)).max(0.0);
    }
    VariedScene {
        rotor_deg,
        tubes,
        bench: bench(rng),
        housing,
        rotor,
        hub,
        body,
        hole,
        light,
        camera_offset_mm,
        height_error_mm,
        distractors,
        noise_seed: rng.gen(),
    }
}

/// Where the room's lamp is brightest on the bench: off towards the light.
fn lamp_at(rng: &mut impl Rng, light_deg: f64) -> [f64; 2] {
    let d = dir(light_deg + rng.gen_range(-30.0..30.0));
    let r = rng.gen_range(20.0..120.0);
    [d[0] * r, d[1] * r]
}

/// A point at a random angle between radii `r0` and `r1` about `c`, inside the view.
fn spot(rng: &mut impl Rng, c: P, r0: f64, r1: f64, view: P) -> P {
    let (r0, r1) = (r0.min(r1), r0.max(r1) + 1e-6);
    for _ in 0..20 {
        let a = dir(rng.gen_range(0.0..360.0));
        let r = rng.gen_range(r0..r1);
        let p = [c[0] + a[0] * r, c[1] + a[1] * r];
        if (p[0] - c[0]).abs() < view[0] * 0.48 && (p[1] - c[1]).abs() < view[1] * 0.48 {
            return p;
        }
    }
    let a = dir(rng.gen_range(0.0..360.0));
    [c[0] + a[0] * r0, c[1] + a[1] * r0]
}

fn distractor(
    rng: &mut impl Rng,
    c: P,
    rotor: f64,
    housing: &Housing,
    hub: f64,
    view: P,
) -> Distractor {
    // Where: on the housing, on the rotor (between hub and rim), or on the bench beyond.
    let on_housing =
        |rng: &mut _| spot(rng, c, housing.well_mm + 3.0, housing.outer_mm - 3.0, view);
    let on_rotor = |rng: &mut _| spot(rng, c, hub + 3.0, rotor - 3.0, view);
    let anywhere = |rng: &mut _| spot(rng, c, housing.well_mm + 4.0, housing.outer_mm + 30.0, view);
    match rng.gen_range(0..6) {
        0 => Distractor::Screw {
            center_mm: if rng.gen_bool(0.6) {
                on_housing(rng)
            } else {
                on_rotor(rng)
            },
            head_mm: rng.gen_range(1.4..3.0),
            head: if rng.gen_bool(0.5) {
                ScrewHead::Hex
            } else {
                ScrewHead::Phillips
            },
            angle_deg: rng.gen_range(0.0..360.0),
            material: if rng.gen_bool(0.7) {
                metal(rng, 0.5)
            } else {
                plastic(rng, 0.03, 0.5)
            },
        },
        1 => {
            let lines = (0..rng.gen_range(1..4))
                .map(|_| pick(rng, LABEL_TEXT).to_string())
                .collect();
            Distractor::Label {
                center_mm: if rng.gen_bool(0.6) {
                    on_housing(rng)
                } else {
                    on_rotor(rng)
                },
                half_mm: [rng.gen_range(5.0..14.0), rng.gen_range(2.5..6.0)],
                angle_deg: rng.gen_range(0.0..360.0),
                paper: pick(
                    rng,
                    &[grey(0.8), [0.85, 0.8, 0.45], grey(0.5), [0.7, 0.75, 0.8]],
                ),
                ink: pick(rng, &[grey(0.02), [0.02, 0.03, 0.12], [0.3, 0.02, 0.02]]),
                lines,
                handwritten: rng.gen_bool(0.3),
            }
        }
        2 => {
            let (rgb, opacity, gloss) = pick(
                rng,
                &[
                    ([0.75, 0.65, 0.42], 0.95, 0.2),
                    ([0.12, 0.3, 0.7], 0.97, 0.2),
                    ([0.9, 0.9, 0.9], 0.25, 0.9),
                    ([0.8, 0.75, 0.1], 0.95, 0.3),
                    ([0.7, 0.7, 0.7], 0.9, 0.2),
                ],
            );
            Distractor::Tape {
                center_mm: anywhere(rng),
                half_mm: [rng.gen_range(8.0..25.0), rng.gen_range(3.0..9.5)],
                angle_deg: rng.gen_range(0.0..360.0),
                rgb,
                opacity,
                gloss,
            }
        }
        3 => Distractor::Smudge {
            center_mm: if rng.gen_bool(0.5) {
                on_rotor(rng)
            } else {
                on_housing(rng)
            },
            half_mm: [rng.gen_range(3.0..6.0), rng.gen_range(4.0..7.5)],
            angle_deg: rng.gen_range(0.0..360.0),
            ridge_mm: if rng.gen_bool(0.6) {
                rng.gen_range(0.4..0.6)
            } else {
                0.0
            },
            strength: rng.gen_range(0.04..0.15),
        },
        4 => {
            let outer = rng.gen_range(3.0..7.0);
            Distractor::Washer {
                center_mm: on_housing(rng),
                outer_mm: outer,
                inner_mm: outer * rng.gen_range(0.35..0.55),
                material: metal(rng, 0.5),
            }
        }
        _ => {
            let name = pick(rng, TUBE_COLORS);
            Distractor::Cap {
                center_mm: on_housing(rng),
                radius_mm: rng.gen_range(4.0..6.0),
                rgb: cap_rgb(name, rng).unwrap_or(grey(0.8)),
                tab_deg: rng.gen_range(0.0..360.0),
            }
        }
    }
}
