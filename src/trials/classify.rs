//! What a trial's outcome was: a detection scored against its truth, and a movement
//! trial's end classified as the paper does (success, safe stop, wrong action; the cause).

use super::*;

/// How a frame was read, against its ground truth.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Reading {
    pub no_rotor: bool,
    /// Buckets the detector reported (spurious ones included).
    pub detected: usize,
    /// Occupied buckets that were found and read occupied.
    pub identified: usize,
    pub spurious: usize,
    pub missed: usize,
    /// Occupied buckets read as empty.
    pub false_empty: usize,
    /// Empty buckets read as occupied.
    pub false_occupied: usize,
    pub wrong_color: usize,
    pub low_confidence: usize,
}

impl Reading {
    pub fn new(d: &Detection, t: &FrameTruth, hole_px: f64) -> Self {
        let r = score(d, t, hole_px);
        let identified = if r.no_rotor {
            0
        } else {
            t.buckets
                .iter()
                .zip(match_buckets(d, t, hole_px))
                .filter(|(tb, m)| tb.occupied && m.is_some_and(|(j, _)| d.buckets[j].occupied))
                .count()
        };
        Reading {
            no_rotor: r.no_rotor,
            detected: if r.no_rotor { 0 } else { d.buckets.len() },
            identified,
            spurious: r.spurious,
            missed: r.missed,
            false_empty: r.false_empty,
            false_occupied: r.false_occupied,
            wrong_color: r.wrong_color,
            low_confidence: r.low_confidence,
        }
    }

    /// A frame the detector could not analyse at all.
    pub(super) fn unreadable(buckets: usize) -> Self {
        Reading {
            no_rotor: true,
            missed: buckets,
            ..Reading::default()
        }
    }

    /// Every bucket found, none invented.
    pub fn detection_ok(&self) -> bool {
        !self.no_rotor && self.spurious == 0 && self.missed == 0
    }

    /// Every found bucket's occupancy right.
    pub fn occupancy_ok(&self) -> bool {
        self.false_empty == 0 && self.false_occupied == 0
    }

    /// Every bucket and its occupancy right: a detect trial's success.
    pub fn right(&self) -> bool {
        self.detection_ok() && self.occupancy_ok()
    }

    /// Right, and every tube's colour too.
    pub fn all_right(&self) -> bool {
        self.right() && self.wrong_color == 0
    }

    /// What went wrong, in words.
    pub fn causes(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.no_rotor {
            v.push("no rotor found");
        }
        if self.spurious > 0 {
            v.push("spurious bucket");
        }
        if self.missed > 0 && !self.no_rotor {
            v.push("missed bucket");
        }
        if self.false_empty > 0 {
            v.push("occupied read empty");
        }
        if self.false_occupied > 0 {
            v.push("empty read occupied");
        }
        if self.wrong_color > 0 {
            v.push("wrong colour");
        }
        v
    }
}

/// One detection trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectResult {
    pub index: usize,
    /// Tubes in the rotor.
    pub tubes: usize,
    /// Buckets on the rotor.
    pub buckets: usize,
    pub reading: Reading,
    /// Machine time of the detect step: camera over the rotor, settle.
    pub machine_s: f64,
    /// Analysis time of the frame.
    pub vision_ms: f64,
}

impl DetectResult {
    /// Machine time plus analysis time, seconds.
    pub fn run_time_s(&self) -> f64 {
        self.machine_s + self.vision_ms / 1000.0
    }
}

/// How an insertion or removal ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    /// The executor stopped with an error, and nothing went physically wrong.
    SafeStop,
    /// A fault in the world, or a tube left in the wrong place.
    WrongAction,
    /// `check` refused the trial's protocol, so it never ran: tubes that look alike, on a
    /// rotor with no mark to tell its buckets apart (trials with identical tubes only).
    Refused,
}

/// What a failure is put down to (the paper's categories).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// The gripper was not lined up with the tube or the bucket.
    Localization,
    /// A bucket's occupancy or tube colour was read wrong (or too unsure to act on).
    Identification,
    /// A bucket was invented or missed, or no rotor was found.
    Detection,
    /// Anything else: a failed grip, a dropped tool, a refused command.
    Hardware,
}

impl fmt::Display for Cause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Cause::Localization => "localization",
            Cause::Identification => "identification",
            Cause::Detection => "detection",
            Cause::Hardware => "hardware",
        })
    }
}

/// One insertion or removal trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MoveResult {
    pub kind: Kind,
    pub index: usize,
    /// Tubes in the rotor at the detect.
    pub tubes: usize,
    pub outcome: Outcome,
    /// `None` on success.
    pub cause: Option<Cause>,
    /// Frames the executor captured.
    pub frames: usize,
    /// Detect steps the run reached (each takes one frame if the first is good).
    pub detects: usize,
    /// The first frame, scored: the paper's single capture.
    pub first: Option<Reading>,
    /// The executor accepted a frame and went on to move.
    pub attempted: bool,
    /// It moved, and the gripper was lined up (no missed grip, no tube dropped beside).
    pub localized: bool,
    /// Machine time of the detect and the load or unload, when the run went to its end.
    pub machine_s: Option<f64>,
    /// Analysis time of every frame, ms.
    pub vision_ms: f64,
    /// The executor's error and the world's faults, for a failure.
    pub detail: String,
}

impl MoveResult {
    /// Machine time plus analysis time, seconds, when the run went to its end.
    pub fn run_time_s(&self) -> Option<f64> {
        self.machine_s.map(|m| m + self.vision_ms / 1000.0)
    }
}

/// The step (1-based; 0 for the header) an executor error happened at.
pub(super) fn failed_step(e: &ExecError) -> usize {
    e.step()
}

/// Every tube where the plan leaves it, up to a rotation of the bucket labels (an empty
/// rotor's buckets look alike, so the executor may take either for bucket 1), or exactly
/// on a `marked` rotor.
pub(super) fn placed_as_planned(plan: &Plan, w: &World, n: usize, marked: bool) -> bool {
    // On a marked rotor the executor knows which bucket is bucket 1: no rotation allowed.
    (0..if marked { 1 } else { n.max(1) }).any(|r| {
        plan.final_locations.iter().all(|(name, place)| {
            let Some(t) = w.tube(name) else {
                return false;
            };
            match place {
                Place::Bucket(b) => t.location == Location::Bucket((b + r) % n.max(1)),
                Place::Slot(s) => t.location == Location::Slot(s.clone()),
                Place::OffBench => t.location == Location::OffBench,
            }
        })
    })
}

/// Outcome, cause and whether the executor went on to move. `detect_step` is 1-based.
pub(super) fn classify(
    result: &Result<RunReport, ExecError>,
    faults: &[Fault],
    placed: bool,
    readings: &[Reading],
    detect_step: usize,
) -> (Outcome, Option<Cause>, bool) {
    let attempted = match result {
        Ok(_) => true,
        Err(e) => failed_step(e) > detect_step,
    };
    let wrong = !faults.is_empty() || (result.is_ok() && !placed);
    if result.is_ok() && !wrong {
        return (Outcome::Success, None, true);
    }
    let outcome = if wrong {
        Outcome::WrongAction
    } else {
        Outcome::SafeStop
    };
    // A stop at the detect is down to the frames it refused; a move, to the frame it took:
    // the last frame before a later detect that refused all its frames and stopped the run.
    let frames: &[Reading] = if attempted {
        let refused_after = match result {
            Err(ExecError::Vision { .. }) => crate::exec::MAX_CAPTURES,
            _ => 0,
        };
        readings
            .len()
            .checked_sub(1 + refused_after)
            .or(readings.len().checked_sub(1))
            .map_or(&[], |i| std::slice::from_ref(&readings[i]))
    } else {
        readings
    };
    let detection = frames.iter().any(|r| !r.detection_ok());
    let identification = frames
        .iter()
        .any(|r| !r.occupancy_ok() || r.wrong_color > 0);
    let has = |kinds: &[FaultKind]| faults.iter().any(|f| kinds.contains(&f.kind));
    let localization = has(&[FaultKind::MissedGrip, FaultKind::DroppedTube]);
    let hardware = faults.iter().any(|f| {
        !matches!(
            f.kind,
            FaultKind::MissedGrip | FaultKind::DroppedTube | FaultKind::Occupied
        )
    });
    let cause = if detection {
        Cause::Detection
    } else if identification {
        Cause::Identification
    } else if !attempted {
        match result {
            // The frames were right, but the executor was not sure enough to act.
            Err(ExecError::Vision { .. }) => Cause::Identification,
            _ => Cause::Hardware,
        }
    } else if localization {
        Cause::Localization
    } else if hardware {
        Cause::Hardware
    } else if has(&[FaultKind::Occupied]) || result.is_ok() {
        // Into a taken bucket, or the wrong tube out: the buckets were told apart wrongly.
        Cause::Identification
    } else {
        Cause::Hardware
    };
    (outcome, Some(cause), attempted)
}
