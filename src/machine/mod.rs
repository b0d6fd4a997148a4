//! The machine model: everything labrun knows about a bench, read from a machine file
//! (YAML). The reference bench ships built in as `benchtop`. Lengths are mm, angles degrees,
//! feed rates mm/min, accelerations mm/s², times as their field names say.

mod load;

pub use load::{builtin, builtin_names, load_machine, MachineCode, MachineError};

use std::collections::BTreeMap;

use nalgebra::{Isometry2, Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::units::{Length, Rcf, Rpm, Volume};

/// The default keep-out radius's margin beyond the outer edge of a swung-out tube's hole
/// (`swing_radius + hole_radius`): room for the gripper's fingers and a tube held in them,
/// and twice the clearance the simulated world asks of the arm.
pub const KEEP_OUT_MARGIN_MM: f64 = 20.0;

/// How far off a tube's centre the gripper may close and still take it, mm: its fingers
/// close on the cap's collar within this XY distance. The simulated world grips within it;
/// vision's evaluation counts a position it would act on that is further off as misplaced.
pub const GRIP_TOLERANCE_MM: f64 = 0.8;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Machine {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub gantry: Gantry,
    pub ports: Ports,
    pub tool: Tool,
    pub centrifuge: Centrifuge,
    pub racks: Vec<Rack>,
    pub camera: Camera,
    #[serde(default)]
    pub vision: Vision,
    pub tubes: TubeModel,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    pub fn contains(&self, v: f64) -> bool {
        v >= self.min - 1e-9 && v <= self.max + 1e-9
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    pub x: Range,
    pub y: Range,
    pub z: Range,
    /// The end-effector's rotation about the gantry X axis, degrees.
    pub a: Range,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerAxis {
    pub xy: f64,
    pub z: f64,
    pub a: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gantry {
    /// Soft limits.
    pub axes: Axes,
    /// Travel height: clears the centrifuge and the racks with a tube in the gripper.
    pub safe_z: f64,
    /// Where the gantry waits, at safe Z, while the rotor spins.
    pub park: [f64; 2],
    /// Feed rates, mm/min (A: deg/min).
    pub feed: PerAxis,
    /// Accelerations, mm/s² (A: deg/s²).
    pub accel: PerAxis,
}

/// An RRF GPIO output port: `M950 P<port> C"<pin>"`, switched with `M42 P<port> S…`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputPort {
    pub port: u32,
    pub pin: String,
    /// PWM frequency for `M950 … Q<hz>`; only for ports driven with a duty cycle.
    #[serde(default)]
    pub pwm_hz: Option<u32>,
}

/// An RRF servo: `M950 S<servo> C"<pin>"`, driven with `M280 P<servo> S<deg>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoPort {
    pub servo: u32,
    pub pin: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ports {
    /// The relay (or PWM speed input) that powers the centrifuge.
    pub centrifuge_power: OutputPort,
    /// The electromagnet that holds the tool on the end-effector.
    pub tool_magnet: OutputPort,
    /// The gripper's servo.
    pub gripper_servo: ServoPort,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tool {
    /// Where the gripper tool is docked: x, y, and the Z at which the magnet meets it.
    pub dock: [f64; 3],
    pub gripper_open_deg: f64,
    pub gripper_closed_deg: f64,
    /// Time for the gripper (or magnet) to settle after it is switched.
    pub settle_ms: u32,
    /// The A-axis angle that holds a tube vertical.
    #[serde(default)]
    pub a_vertical_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SpeedFile", into = "SpeedFile")]
pub enum Speed {
    /// An on/off centrifuge: it spins at one speed only.
    FixedRpm(f64),
    /// A centrifuge whose speed follows a PWM duty cycle (duty = rpm / max).
    VariableRpm { min: f64, max: f64 },
}

/// `speed:` as written: `{fixed_rpm: N}` or `{variable_rpm: {min: LOW, max: HIGH}}`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpeedFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fixed_rpm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    variable_rpm: Option<Range>,
}

impl TryFrom<SpeedFile> for Speed {
    type Error = &'static str;
    fn try_from(f: SpeedFile) -> Result<Self, Self::Error> {
        match (f.fixed_rpm, f.variable_rpm) {
            (Some(rpm), None) => Ok(Speed::FixedRpm(rpm)),
            (None, Some(r)) => Ok(Speed::VariableRpm {
                min: r.min,
                max: r.max,
            }),
            _ => Err("give either `fixed_rpm: N` or `variable_rpm: {min: LOW, max: HIGH}`"),
        }
    }
}

impl From<Speed> for SpeedFile {
    fn from(s: Speed) -> Self {
        match s {
            Speed::FixedRpm(rpm) => SpeedFile {
                fixed_rpm: Some(rpm),
                variable_rpm: None,
            },
            Speed::VariableRpm { min, max } => SpeedFile {
                fixed_rpm: None,
                variable_rpm: Some(Range { min, max }),
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Centrifuge {
    pub model: String,
    /// The rotor axis in the gantry frame.
    pub center: [f64; 2],
    /// Angle of the rotor frame's x axis in the gantry frame, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    pub buckets: u32,
    /// Bucket centre from the rotor axis at rest (buckets hang vertically).
    pub bucket_radius: f64,
    /// Radius of the tube's centre of mass when the buckets swing out; sets the RCF.
    pub swing_radius: f64,
    /// Radius of the hole a tube sits in.
    pub hole_radius: f64,
    /// Height of the bucket openings above the bed.
    pub top_z: f64,
    pub bucket_capacity_ul: f64,
    /// Gripper height at which a tube is released into a bucket.
    pub place_z: f64,
    /// Gripper height at which a tube in a bucket is grasped.
    pub pick_z: f64,
    pub speed: Speed,
    /// Time from power-on to full speed, and from power-off to a stop.
    pub spin_up_s: f64,
    pub spin_down_s: f64,
    /// The longest dwell while the centrifuge is on: a spin is held as dwells of at most
    /// this, so that a stop can switch it off within one of them (RRF runs a dwell to its
    /// end before it reads the next line). Default [`DEFAULT_SPIN_SLICE_S`].
    #[serde(default = "default_spin_slice_s")]
    pub spin_slice_s: f64,
    /// Largest tolerated imbalance, as an equivalent mass at the swing radius.
    pub balance_tolerance_g: f64,
    /// Radius of the keep-out cylinder over the rotor axis, from the deck to the top of
    /// travel: no move may enter it while the rotor turns (see [`Machine::keep_out_radius`]).
    /// Default: the swing radius plus the hole radius plus [`KEEP_OUT_MARGIN_MM`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_out_radius: Option<f64>,
    /// A mark on the rotor that tells its buckets apart: without one, a rotor of n buckets
    /// looks the same turned by a multiple of 360/n degrees, and only the tubes' looks say
    /// which bucket is which.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fiducial: Option<Fiducial>,
}

/// The default longest dwell while the centrifuge is on, seconds.
pub const DEFAULT_SPIN_SLICE_S: f64 = 2.0;

fn default_spin_slice_s() -> f64 {
    DEFAULT_SPIN_SLICE_S
}

/// A round mark on the rotor's top face: a coloured sticker, a drilled hole or a notch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fiducial {
    /// Its centre's distance from the rotor axis, mm.
    pub radius: f64,
    /// Its centre's angle from bucket 1, degrees, in the sense the buckets are numbered.
    pub angle_deg: f64,
    /// Its own radius, mm.
    pub size: f64,
    /// Darker than the rotor (a hole, a notch, a black sticker) or lighter (a white one).
    pub look: MarkLook,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkLook {
    Dark,
    Light,
}

impl MarkLook {
    /// As the machine file spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            MarkLook::Dark => "dark",
            MarkLook::Light => "light",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rack {
    pub name: String,
    /// Centre of slot A1 in the gantry frame.
    pub a1: [f64; 2],
    /// Distance between columns (along x) and between rows (along y).
    pub pitch: [f64; 2],
    pub rows: u32,
    pub columns: u32,
    pub pick_z: f64,
    pub place_z: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub resolution: [u32; 2],
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    #[serde(default)]
    pub distortion: [f64; 5],
    /// The lens relative to the tool point, mm: x, y, z.
    pub offset: [f64; 3],
    /// Lens height above the bucket openings when a frame is captured.
    pub capture_height: f64,
    /// Time for vibrations to die down before a capture.
    pub settle_ms: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// labrun's own pipeline.
    #[default]
    Default,
    /// The published prototype's pipeline, step for step.
    Paper,
}

/// The paper's vision parameters (its `paper` preset); see DESIGN.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PaperVision {
    pub median_blur: u32,
    pub clahe_clip: f64,
    pub clahe_tiles: u32,
    pub hough_dp: f64,
    pub hough_min_dist: f64,
    pub canny_high: f64,
    pub accumulator: f64,
    pub radius_px: [u32; 2],
    pub dilate: u32,
    pub contour_area: [f64; 2],
}

impl Default for PaperVision {
    fn default() -> Self {
        PaperVision {
            median_blur: 9,
            clahe_clip: 5.0,
            clahe_tiles: 8,
            hough_dp: 1.5,
            hough_min_dist: 200.0,
            canny_high: 120.0,
            accumulator: 20.0,
            radius_px: [30, 35],
            dilate: 5,
            contour_area: [500.0, 2000.0],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vision {
    pub preset: Preset,
    pub paper: PaperVision,
    /// What `labrun calibrate vision` measured on this bench; the default preset uses it
    /// in place of what it would otherwise derive from the geometry above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bench: Option<BenchLook>,
}

/// This bench's look, learned from its own frames (`labrun calibrate vision`). Every value
/// is as the camera sees it at the capture pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchLook {
    /// How many frames taught it.
    pub frames: u32,
    /// A bucket hole's radius in the image (px).
    pub hole_radius_px: f64,
    /// The rotor axis in the image (px).
    pub rotor_center_px: [f64; 2],
    /// Cap colours under this bench's light, by name (`clear` too: a clear cap tinted by
    /// the light).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub colors: BTreeMap<String, TaughtColor>,
}

/// One cap colour as this bench's camera and light show it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaughtColor {
    /// Hue of the cap's most chromatic third, degrees (0 red, 120 green, 240 blue), and
    /// its chroma, 8-bit units at a bright level of 200: the mean of the taught buckets' as
    /// points of the chroma plane.
    pub hue: f64,
    pub chroma: f64,
    /// How many taught buckets it was measured on.
    pub samples: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TubeModel {
    /// Mass of an empty tube with its cap.
    pub empty_mass_g: f64,
    /// Density of the contents, used to turn volumes into masses.
    pub density_g_per_ml: f64,
    /// How high a seated tube's cap top stands above the bucket opening, mm (its rim rests
    /// on the opening). The camera sees the top of the cap, pushed away from the image's
    /// centre by parallax; vision undoes that with this height.
    #[serde(default = "default_cap_rise")]
    pub cap_rise_mm: f64,
}

/// A closed 1.5 mL flip-cap microtube: its lid's top stands about 4 mm above the rim.
fn default_cap_rise() -> f64 {
    4.0
}

/// The keep-out cylinder over the rotor axis ([`Machine::keep_out_radius`], from the deck to
/// the top of travel) and what the gantry carries that may reach into it: the tool point and
/// the camera's lens, each with its X/Y offset from the tool point (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeepOut {
    pub center: [f64; 2],
    pub radius: f64,
    pub carried: [(&'static str, [f64; 2]); 2],
}

impl KeepOut {
    /// As the tool point goes straight from `a` to `b` (X/Y), the carried part that comes
    /// closest to the rotor axis, with that distance, if it comes inside the cylinder.
    pub fn intrusion(&self, a: [f64; 2], b: [f64; 2]) -> Option<(&'static str, f64)> {
        self.carried
            .iter()
            .map(|&(part, o)| {
                let shift = |p: [f64; 2]| [p[0] + o[0], p[1] + o[1]];
                (part, self.path_distance(shift(a), shift(b)))
            })
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .filter(|&(_, d)| d < self.radius)
    }

    /// The least distance from the rotor axis to the segment `a`–`b` (X/Y).
    fn path_distance(&self, a: [f64; 2], b: [f64; 2]) -> f64 {
        let c = self.center;
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 {
            (((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (a[0] + t * dx - c[0]).hypot(a[1] + t * dy - c[1])
    }
}

impl Machine {
    pub fn swing_radius(&self) -> Length {
        Length(self.centrifuge.swing_radius)
    }

    pub fn bucket_capacity(&self) -> Volume {
        Volume(self.centrifuge.bucket_capacity_ul)
    }

    /// The rotor frame in the gantry frame, for a rotor standing at `rotor_deg`.
    fn rotor_frame(&self, rotor_deg: f64) -> Isometry2<f64> {
        let c = &self.centrifuge;
        Isometry2::new(
            Vector2::new(c.center[0], c.center[1]),
            (c.yaw_deg + rotor_deg).to_radians(),
        )
    }

    /// Angle of bucket `i` (0-based) in the rotor frame, radians.
    pub fn bucket_angle(&self, i: usize) -> f64 {
        std::f64::consts::TAU * i as f64 / self.centrifuge.buckets.max(1) as f64
    }

    /// Bucket `i` (0-based) in the rotor frame, as a unit vector.
    pub fn bucket_dir(&self, i: usize) -> Vector2<f64> {
        let a = self.bucket_angle(i);
        Vector2::new(a.cos(), a.sin())
    }

    /// Where bucket `i` (0-based) is in the gantry frame when the rotor stands at `rotor_deg`.
    pub fn bucket_xy(&self, i: usize, rotor_deg: f64) -> Point2<f64> {
        let local = Point2::from(self.bucket_dir(i) * self.centrifuge.bucket_radius);
        self.rotor_frame(rotor_deg) * local
    }

    /// Where the rotor's fiducial is in the gantry frame when the rotor stands at
    /// `rotor_deg`, if it has one.
    pub fn fiducial_xy(&self, rotor_deg: f64) -> Option<Point2<f64>> {
        let f = self.centrifuge.fiducial?;
        let a = f.angle_deg.to_radians();
        let local = Point2::new(a.cos(), a.sin()) * f.radius;
        Some(self.rotor_frame(rotor_deg) * local)
    }

    /// Whether mark `f` lies on the rotor's face: inside the bucket circle's outer edge.
    pub fn mark_on_face(&self, f: &Fiducial) -> bool {
        let c = &self.centrifuge;
        f.radius >= 0.0 && f.radius + f.size <= c.bucket_radius + c.hole_radius
    }

    /// Whether mark `f` is clear of every bucket's collar (1.7 hole radii, as vision's
    /// search treats it).
    pub fn mark_clear_of_buckets(&self, f: &Fiducial) -> bool {
        let c = &self.centrifuge;
        let a = f.angle_deg.to_radians();
        let at = Vector2::new(a.cos(), a.sin()) * f.radius;
        (0..c.buckets as usize).all(|i| {
            (self.bucket_dir(i) * c.bucket_radius - at).norm() >= 1.7 * c.hole_radius + f.size
        })
    }

    /// The bucket across the rotor from `i`, when the bucket count is even.
    pub fn opposite(&self, i: usize) -> Option<usize> {
        let n = self.centrifuge.buckets as usize;
        (n % 2 == 0 && n > 0).then(|| (i + n / 2) % n)
    }

    /// Radius of the keep-out cylinder over the rotor axis (mm): the machine file's
    /// `centrifuge.keep_out_radius`, or by default `swing_radius + hole_radius +`
    /// [`KEEP_OUT_MARGIN_MM`] (85.5 mm on `benchtop`). While the rotor turns, and until the
    /// G-code has dwelt its `spin_down_s` after it is switched off, no move may enter it.
    pub fn keep_out_radius(&self) -> f64 {
        let c = &self.centrifuge;
        c.keep_out_radius
            .unwrap_or(c.swing_radius + c.hole_radius + KEEP_OUT_MARGIN_MM)
    }

    /// The keep-out cylinder and what the gantry carries into it.
    pub fn keep_out(&self) -> KeepOut {
        let o = self.camera.offset;
        KeepOut {
            center: self.centrifuge.center,
            radius: self.keep_out_radius(),
            carried: [("tool point", [0.0, 0.0]), ("camera", [o[0], o[1]])],
        }
    }

    /// With the tool point at (x, y), the carried part closest to the rotor axis if it is
    /// inside the keep-out cylinder (at any height), and its distance from the axis.
    pub fn in_keep_out(&self, x: f64, y: f64) -> Option<(&'static str, f64)> {
        self.keep_out().intrusion([x, y], [x, y])
    }

    /// Where G28 leaves each axis (X, Y, Z, A), as the simulated firmware homes: X and Y at
    /// their minimum, Z at its maximum (tool up, clear of everything), A at 0 or its nearest
    /// limit.
    pub fn home_position(&self) -> [f64; 4] {
        let a = &self.gantry.axes;
        let a0 = if a.a.min.is_nan() || a.a.max.is_nan() || a.a.min > a.a.max {
            0.0
        } else {
            0f64.clamp(a.a.min, a.a.max)
        };
        [a.x.min, a.y.min, a.z.max, a0]
    }

    /// Where the tool point goes so that the camera looks straight down on the rotor axis.
    pub fn capture_pose(&self) -> [f64; 3] {
        let cam = &self.camera;
        [
            self.centrifuge.center[0] - cam.offset[0],
            self.centrifuge.center[1] - cam.offset[1],
            self.centrifuge.top_z + cam.capture_height - cam.offset[2],
        ]
    }

    pub fn rack(&self, name: &str) -> Option<&Rack> {
        self.racks.iter().find(|r| r.name == name)
    }

    /// The speeds this centrifuge can make, in words.
    pub fn speed_range_text(&self) -> String {
        let r = self.swing_radius();
        match self.centrifuge.speed {
            Speed::FixedRpm(rpm) => format!(
                "it spins only at {} ({} at its {} swing radius)",
                Rpm(rpm),
                Rcf(Rpm(rpm).to_rcf(r).0.round()),
                r
            ),
            Speed::VariableRpm { min, max } => format!(
                "it spins from {} to {} ({} to {} at its {} swing radius)",
                Rpm(min),
                Rpm(max),
                Rcf(Rpm(min).to_rcf(r).0.round()),
                Rcf(Rpm(max).to_rcf(r).0.round()),
                r
            ),
        }
    }
}

impl Rack {
    /// Parses a slot name (`A1`: row letter, 1-based column) into 0-based (row, column).
    pub fn slot(&self, name: &str) -> Option<(u32, u32)> {
        let mut chars = name.chars();
        let row = chars.next()?.to_ascii_uppercase();
        if !row.is_ascii_uppercase() {
            return None;
        }
        let row = row as u32 - 'A' as u32;
        let col: u32 = chars.as_str().parse().ok()?;
        // `then`, not `then_some`: `col - 1` must not be worked out for column 0.
        (row < self.rows && col >= 1 && col <= self.columns).then(|| (row, col - 1))
    }

    pub fn slot_xy(&self, row: u32, col: u32) -> Point2<f64> {
        Point2::new(
            self.a1[0] + self.pitch[0] * col as f64,
            self.a1[1] + self.pitch[1] * row as f64,
        )
    }

    /// "rows A–D, columns 1–6".
    pub fn extent_text(&self) -> String {
        let last = char::from_u32('A' as u32 + self.rows.saturating_sub(1)).unwrap_or('?');
        format!("rows A–{last}, columns 1–{}", self.columns)
    }
}
