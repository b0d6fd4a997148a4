//! `labrun trials`: the paper's Experiments 1–3 in simulation, on the real stack.
//!
//! Each trial is drawn from its own RNG, derived from the seed, the kind of trial and its
//! index (so trial `i` is the same whether 5 or 5,000 trials run): how many tubes are in the
//! rotor and in which buckets, their colours (one of [`COLORS`], or none declared, which is
//! drawn clear), the rotor's true angle (uniform), the camera's conditions
//! ([`Conditions::Hard`]: light, glare, noise, blur, JPEG, pose error, distractors) and the
//! seeds of the gantry's repeatability noise and of the world.
//!
//! - **Detect** (Experiment 1): the gantry hovers over the centrifuge, the G-code codegen
//!   emits for a `detect` step moves the camera over the rotor and lets it settle, and the
//!   frame the simulated camera takes is analysed blind (no ledger to agree with), then
//!   scored against its ground truth ([`score`], [`match_buckets`]).
//! - **Insert** and **remove** (Experiment 2): a protocol is written for the trial and
//!   compiled (parse and plan, as `labrun check` does), and the real [`Executor`] runs it on
//!   a [`SimBench`] whose world holds the same tubes: detect, then load the sample from its
//!   rack slot into a bucket, or unload it from its bucket to a free slot. Tubes already in
//!   the rotor are loaded by a `set up by hand` step of the protocol, so that the planner's
//!   ledger knows them; the world starts with them in place and those steps are dropped from
//!   the plan (the paper's operator placed them by hand). Tubes in the rotor together have
//!   different looks (colour, or clear), as they must for the executor to tell them apart.
//!   The outcome is a success (the world shows every tube where the plan puts it, up to the
//!   rotor's symmetry, with no fault), a safe stop (the executor stopped with an
//!   [`ExecError`] and nothing went physically wrong) or a wrong action (a fault in the
//!   world, or a tube in the wrong place); a failure is put down to detection,
//!   identification, localization or hardware, as the paper does.
//!
//! Run time (Experiment 3) is machine time on the firmware model's clock plus the measured
//! analysis time of every frame. No I/O.

mod classify;
mod html;
mod report;
mod run;
mod setup;

pub use classify::*;
pub use run::*;
pub use setup::*;

pub use report::{
    Breakdown, Column, DetectCauses, DetectSummary, Failure, MoveSummary, Pair, Paper, PaperColumn,
    PaperExperiment, Results, RunTimes, Split, TimeRow,
};

use std::cell::RefCell;
use std::fmt;
use std::rc::Rc;

use miette::Diagnostic;
use opencv::core::Mat;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::Rng;
use serde::Serialize;
use thiserror::Error;

use crate::backend::{BackendError, Camera, Gantry};
use crate::codegen::{self, Options};
use crate::diag::Style;
use crate::exec::{ExecError, Executor, RunReport};
use crate::machine::{Machine, Preset};
use crate::plan::{Place, Plan, SlotRef, StepAction, COLORS};
use crate::sim::render::{frame_rng, Conditions};
use crate::sim::Family;
use crate::sim::{Bench, SimBench};
use crate::sim::{Config, Fault, FaultKind, Firmware, Location, Tolerances, World, WorldConfig};
use crate::syntax::Format;
use crate::vision::detect::{check_frame, Detector};
use crate::vision::eval::{match_buckets, score, FrameTruth};
use crate::vision::Detection;

/// The most trials of one kind a run takes.
pub const MAX_TRIALS: usize = 1_000_000;
/// The tube that is inserted or removed.
pub const SAMPLE: &str = "sample";
/// The protocol step that stands for what the operator did by hand before the trial.
pub const SET_UP_BY_HAND: &str = "set up by hand";
/// Every tube holds 1 mL (no spin, so balance plays no part).
const TUBE_UL: f64 = 1000.0;

/// The three kinds of trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Experiment 1: detection and identification.
    Detect,
    /// Experiment 2: insertion.
    Insert,
    /// Experiment 2: removal.
    Remove,
}

impl Kind {
    fn stream(self) -> usize {
        match self {
            Kind::Detect => 0,
            Kind::Insert => 1,
            Kind::Remove => 2,
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::Detect => "detect",
            Kind::Insert => "insert",
            Kind::Remove => "remove",
        })
    }
}

#[derive(Debug, Error, Diagnostic)]
pub enum TrialsError {
    #[error("the machine `{machine}` cannot host the trials: {why}")]
    #[diagnostic(
        code(labrun::trials::machine),
        help(
            "the trials need a rotor with buckets and a free rack slot for every tube of a trial"
        )
    )]
    Machine { machine: String, why: String },

    #[error("the protocol written for {kind} trial {index} does not compile:\n{why}")]
    #[diagnostic(
        code(labrun::trials::protocol),
        help("check the machine file: the trials load and unload tubes between its racks and its buckets")
    )]
    Protocol {
        kind: Kind,
        index: usize,
        why: String,
    },

    #[error("{kind} trial {index}: the simulated bench refused `{line}`: {why}")]
    #[diagnostic(
        code(labrun::trials::bench),
        help("check the machine file: its capture pose and rotor must lie inside the gantry's limits")
    )]
    Bench {
        kind: Kind,
        index: usize,
        line: String,
        why: String,
    },

    #[error("{kind} trial {index}: {why}")]
    #[diagnostic(
        code(labrun::trials::vision),
        help("this is a bug in labrun or a broken OpenCV install; please report it")
    )]
    Vision {
        kind: Kind,
        index: usize,
        why: String,
    },
}

/// How many trials of each kind to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    pub detect: usize,
    pub insert: usize,
    pub remove: usize,
}
