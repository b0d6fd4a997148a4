//! Stage 2: syntax tree to plan. The planner resolves names, types every quantity, checks
//! everything DESIGN.md lists, follows the bench's state through the protocol, and adds the
//! steps physics demands (homing, tool attach, a fresh detect whenever the rotor may have
//! moved, parking clear of the rotor before a spin). No I/O; never panics.

mod balance;
mod bench;
mod error;
mod lower;
mod render;

pub use balance::{imbalance, suggest_balance, BalanceFix, Load};
pub use error::{PlanCode, PlanError};
pub use lower::{lower, Lowered, COLORS, MAX_PLAN_STEPS};

use std::fmt;

use serde::{Serialize, Serializer};

use crate::span::Span;
use crate::units::{Duration, Rcf, Rpm, Volume};

/// A typed, resolved, checked protocol, ready for any backend.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub protocol: String,
    pub machine: String,
    pub tubes: Vec<TubeInfo>,
    /// The `step` blocks as they run (a block inside `repeat 3` appears three times).
    pub blocks: Vec<Block>,
    pub steps: Vec<PlanStep>,
    /// Where every tube is when the plan ends.
    pub final_locations: Vec<(String, Place)>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TubeInfo {
    pub name: String,
    pub volume_ul: Volume,
    /// One of the colours vision tells apart. `None`, declared without one: the tube looks
    /// clear (an uncapped or natural polypropylene tube), and is expected to read as clear.
    pub color: Option<String>,
    pub start: Option<SlotRef>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Block {
    pub name: String,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanStep {
    /// The block this step runs in; `None` for steps the planner adds outside any block.
    pub block: Option<usize>,
    #[serde(flatten)]
    pub action: StepAction,
    /// The source the step came from; for an added step, the statement that demanded it.
    pub span: Span,
    /// 1-based source line of `span`, for people and run-time errors.
    pub line: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub added: Option<AddedReason>,
}

impl PlanStep {
    pub fn is_added(&self) -> bool {
        self.added.is_some()
    }
}

/// Why the planner added a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AddedReason {
    /// The gantry's position is unknown until it homes.
    HomeAtStart,
    /// The gripper attaches by electromagnet before the first pick.
    AttachTool,
    /// The rotor's angle has not been seen yet.
    RotorNotSeen,
    /// The rotor stops at an unpredictable angle after every spin.
    RotorMovedBySpin,
    /// The operator may have turned the rotor during a pause.
    RotorMovedByOperator,
    /// Tubes went into or out of buckets: the camera confirms them before the rotor spins.
    VerifyBeforeSpin,
    /// Tubes went into or out of buckets: the camera confirms them before the run ends.
    VerifyAtEnd,
    /// The gantry must be clear of the rotor before it spins.
    ClearBeforeSpin,
    /// The run ends with the gantry clear of the centrifuge.
    ParkAtEnd,
}

impl fmt::Display for AddedReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AddedReason::HomeAtStart => "the gantry's position is unknown until it homes",
            AddedReason::AttachTool => {
                "the gripper attaches by electromagnet before the first pick"
            }
            AddedReason::RotorNotSeen => "the rotor's angle has not been seen yet",
            AddedReason::RotorMovedBySpin => {
                "the rotor stops at an unpredictable angle after a spin"
            }
            AddedReason::RotorMovedByOperator => {
                "the operator may have turned the rotor during the pause"
            }
            AddedReason::VerifyBeforeSpin => {
                "the camera confirms every load and unload before the rotor spins"
            }
            AddedReason::VerifyAtEnd => {
                "the camera confirms every load and unload before the run ends"
            }
            AddedReason::ClearBeforeSpin => "the gantry must be clear of the rotor before it spins",
            AddedReason::ParkAtEnd => "the run ends with the gantry clear of the centrifuge",
        })
    }
}

/// A rack slot, written `rack.A1`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SlotRef {
    pub rack: String,
    /// 0-based.
    pub row: u32,
    /// 0-based.
    pub col: u32,
}

impl fmt::Display for SlotRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let row = char::from_u32('A' as u32 + self.row).unwrap_or('?');
        write!(f, "{}.{}{}", self.rack, row, self.col + 1)
    }
}

impl Serialize for SlotRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Where a tube is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Place {
    /// Not on the bench (declared without `at`, not yet placed by the operator).
    OffBench,
    Slot(SlotRef),
    /// 0-based bucket index in the rotor frame.
    Bucket(usize),
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Place::OffBench => f.write_str("off the bench"),
            Place::Slot(s) => write!(f, "{s}"),
            Place::Bucket(b) => write!(f, "bucket {}", b + 1),
        }
    }
}

impl Serialize for Place {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// 1-based in text and JSON, 0-based in code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BucketNo(pub usize);

impl Serialize for BucketNo {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(self.0 as u64 + 1)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum StepAction {
    Home,
    AttachTool,
    /// Capture a frame and find the buckets; `expect` is what the ledger says each bucket
    /// holds, for the executor to check the frame against.
    Detect {
        expect: Vec<Option<String>>,
    },
    Park,
    Load {
        tube: String,
        from: SlotRef,
        bucket: BucketNo,
    },
    Unload {
        tube: String,
        bucket: BucketNo,
        to: SlotRef,
    },
    Spin {
        rpm: Rpm,
        rcf: Rcf,
        duration_s: Duration,
    },
    Wait {
        duration_s: Duration,
    },
    Pause {
        message: String,
    },
    /// The operator changed a tube's contents (declared after a pause; no motion).
    Fill {
        tube: String,
        volume_ul: Volume,
    },
    /// The operator put a tube in a rack slot (declared after a pause; no motion).
    Place {
        tube: String,
        at: SlotRef,
    },
}

impl StepAction {
    /// The kind of step, as one word (`load`, `spin`, …), for summaries.
    pub fn kind(&self) -> &'static str {
        match self {
            StepAction::Home => "home",
            StepAction::AttachTool => "attach",
            StepAction::Detect { .. } => "detect",
            StepAction::Park => "park",
            StepAction::Load { .. } => "load",
            StepAction::Unload { .. } => "unload",
            StepAction::Spin { .. } => "spin",
            StepAction::Wait { .. } => "wait",
            StepAction::Pause { .. } => "pause",
            StepAction::Fill { .. } => "fill",
            StepAction::Place { .. } => "place",
        }
    }

    /// Does this step move the gantry?
    pub fn moves(&self) -> bool {
        !matches!(
            self,
            StepAction::Wait { .. }
                | StepAction::Pause { .. }
                | StepAction::Fill { .. }
                | StepAction::Place { .. }
                | StepAction::Spin { .. }
        )
    }
}

impl fmt::Display for StepAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepAction::Home => f.write_str("home all axes"),
            StepAction::AttachTool => f.write_str("attach the gripper"),
            StepAction::Detect { expect } => {
                let held: Vec<String> = expect
                    .iter()
                    .enumerate()
                    .filter_map(|(i, t)| t.as_ref().map(|t| format!("{t} in {}", i + 1)))
                    .collect();
                if held.is_empty() {
                    f.write_str("detect buckets (expect all empty)")
                } else {
                    write!(f, "detect buckets (expect {})", held.join(", "))
                }
            }
            StepAction::Park => f.write_str("park clear of the rotor"),
            StepAction::Load { tube, from, bucket } => {
                write!(f, "load {tube} from {from} into bucket {}", bucket.0 + 1)
            }
            StepAction::Unload { tube, bucket, to } => {
                write!(f, "unload {tube} from bucket {} to {to}", bucket.0 + 1)
            }
            StepAction::Spin {
                rpm,
                rcf,
                duration_s,
            } => {
                write!(
                    f,
                    "spin {} ({}) for {}",
                    Rpm(rpm.0.round()),
                    Rcf(rcf.0.round()),
                    duration_s.human()
                )
            }
            StepAction::Wait { duration_s } => write!(f, "wait {}", duration_s.human()),
            StepAction::Pause { message } => write!(f, "pause: {}", message.escape_debug()),
            StepAction::Fill { tube, volume_ul } => {
                write!(f, "operator fills {tube} to {volume_ul}")
            }
            StepAction::Place { tube, at } => write!(f, "operator places {tube} at {at}"),
        }
    }
}
