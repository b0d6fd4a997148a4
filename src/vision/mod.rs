//! Stage: camera frames to bucket poses and occupancy (OpenCV). `render` draws the bench
//! camera's view of a scene with its ground truth; `detect` finds the buckets and tells which
//! hold tubes, with two presets (`paper`, the prototype's pipeline; `default`, labrun's own);
//! `calibrate` fits camera intrinsics from chessboard views and registers the rotor in the
//! gantry frame; `camera` maps pixels to the bucket plane.

pub mod calibrate;
pub(crate) mod camera;
pub mod detect;
mod error;
pub mod eval;
pub mod holes;
pub mod learn;

pub use error::{Context, VisionError};

use serde::{Deserialize, Serialize};

/// Tube colours the renderer draws and the detectors name; `clear` is an uncoloured,
/// translucent tube.
pub const COLORS: &[&str] = crate::plan::COLORS;

/// One bucket as seen in a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BucketSeen {
    pub center_px: [f64; 2],
    pub radius_px: f64,
    pub occupied: bool,
    pub color: Option<String>,
    /// 0..1: how sure the detector is of this bucket's position and occupancy together.
    pub confidence: f64,
    /// The bucket's centre in the gantry frame.
    pub gantry_mm: [f64; 2],
}

/// What a run made of one bucket vision found in a frame: which of the rotor's buckets it
/// is (from 1), the tube the ledger expects there (`None`: empty), and whether what vision
/// read there agrees.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BucketVerdict {
    /// Its index in [`Detection::buckets`].
    pub found: usize,
    pub bucket: usize,
    pub expected: Option<String>,
    pub agrees: bool,
}

/// What a detector found in one frame (the JSON of `labrun detect --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub image: String,
    /// `None` when no rotor was found in the frame.
    pub rotor_center_px: Option<[f64; 2]>,
    pub buckets: Vec<BucketSeen>,
    /// Analysis time of the frame (decoding excluded).
    pub elapsed_ms: f64,
    /// Which path of the pipeline gave the answer.
    pub method: Method,
    /// Where the machine's rotor has a fiducial: how sure the reading of it is (0 to 1; never
    /// surer than the least sure bucket, since the rotor they place says where to look).
    /// From [`detect::LOW_CONFIDENCE`] up, `buckets` are in the rotor's own order, bucket 1
    /// first; below, or with no mark, in an order only the tubes' looks can settle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fiducial: Option<f64>,
}

/// The path of the pipeline that answered a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The `paper` preset: the prototype's pipeline.
    Paper,
    /// The default preset's own model: the holes on the bucket circle, fitted as one rotor.
    Holes,
    /// The default preset's model found no rotor it could trust, and the prototype's hole
    /// finding answered instead.
    PaperFallback,
}
