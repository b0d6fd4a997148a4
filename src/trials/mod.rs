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

mod report;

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
use crate::sim::SimBench;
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

/// Faults planted in every trial, for tests: a trial must put them down to the right cause.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plant {
    /// The world's tolerances instead of [`Tolerances::default`].
    pub tolerances: Option<Tolerances>,
    /// The gantry's repeatability noise instead of [`Config::new`]'s.
    pub noise_sigma: Option<[f64; 4]>,
    /// The first grip of the trial fails ([`World::fail_next_grip`]).
    pub fail_next_grip: bool,
    /// A bucket-like recess on the bucket circle ([`World::set_spurious_bucket`]).
    pub spurious_bucket: bool,
}

/// One tube of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialTube {
    pub name: String,
    /// A colour of [`COLORS`]; `None`: declared without one (drawn clear).
    pub color: Option<String>,
    /// The bucket (0-based) it is in when the trial starts; `None`: in its slot.
    pub bucket: Option<usize>,
    /// The rack slot it is declared at: where it starts when not in a bucket, else where the
    /// `set up by hand` step loads it from. `None` in a detect trial.
    pub slot: Option<SlotRef>,
}

/// What an insertion or removal does.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Load [`SAMPLE`] from its slot into this bucket (0-based).
    Insert { bucket: usize },
    /// Unload [`SAMPLE`] from its bucket to this slot.
    Remove { to: SlotRef },
}

/// Everything a trial was drawn with.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub kind: Kind,
    pub index: usize,
    /// The rotor's true angle, degrees.
    pub rotor_deg: f64,
    pub tubes: Vec<TrialTube>,
    pub op: Option<Op>,
    pub firmware_seed: u64,
    pub world_seed: u64,
    /// Seeds the simulated camera's conditions.
    pub camera_seed: u64,
}

impl Setup {
    /// Tubes in the rotor when the trial starts.
    pub fn tubes_present(&self) -> usize {
        self.tubes.iter().filter(|t| t.bucket.is_some()).count()
    }

    /// The protocol the executor runs for an insertion or removal.
    pub fn protocol(&self) -> String {
        let mut t = format!(
            "# Written by labrun trials.\nprotocol \"labrun trials: {} {}\" {{\n",
            self.kind, self.index
        );
        for tube in &self.tubes {
            let at = tube
                .slot
                .as_ref()
                .map(|s| format!(" at {s}"))
                .unwrap_or_default();
            let color = tube
                .color
                .as_ref()
                .map(|c| format!(" color {c}"))
                .unwrap_or_default();
            t.push_str(&format!("  tube {} 1 mL{at}{color}\n", tube.name));
        }
        let held: Vec<(&str, usize)> = self
            .tubes
            .iter()
            .filter_map(|t| t.bucket.map(|b| (t.name.as_str(), b)))
            .collect();
        if !held.is_empty() {
            t.push_str(&format!("  step \"{SET_UP_BY_HAND}\" {{\n"));
            for (name, b) in held {
                t.push_str(&format!("    load {name} into bucket {}\n", b + 1));
            }
            t.push_str("  }\n");
        }
        t.push_str(&format!("  step \"{}\" {{\n    detect\n", self.kind));
        match &self.op {
            Some(Op::Insert { bucket }) => {
                t.push_str(&format!("    load {SAMPLE} into bucket {}\n", bucket + 1));
            }
            Some(Op::Remove { to }) => t.push_str(&format!("    unload {SAMPLE} to {to}\n")),
            None => {}
        }
        t.push_str("  }\n}\n");
        t
    }
}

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
    fn unreadable(buckets: usize) -> Self {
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

/// The RNG of trial `index` of `kind` for `seed`: independent of how many trials run.
pub fn trial_rng(seed: u64, kind: Kind, index: usize) -> StdRng {
    let stream: u64 = frame_rng(seed, kind.stream()).gen();
    frame_rng(stream, index)
}

/// Draws a tube colour. With `distinct`, a look (`None` looks clear) not in `taken` while
/// one is left.
fn draw_color(rng: &mut StdRng, taken: &mut Vec<&'static str>, distinct: bool) -> Option<String> {
    let options: Vec<Option<&'static str>> =
        COLORS.iter().map(|c| Some(*c)).chain([None]).collect();
    let look = |o: &Option<&'static str>| o.unwrap_or("clear");
    let free: Vec<Option<&'static str>> = options
        .iter()
        .copied()
        .filter(|o| !distinct || !taken.contains(&look(o)))
        .collect();
    let pool = if free.is_empty() { &options } else { &free };
    let pick = pool[rng.gen_range(0..pool.len())];
    taken.push(look(&pick));
    pick.map(str::to_owned)
}

/// Draws trial `index` of `kind`: see the module documentation.
pub fn setup(m: &Machine, seed: u64, kind: Kind, index: usize) -> Result<Setup, TrialsError> {
    setup_with(m, seed, kind, index, false)
}

/// [`setup`], and with `identical` every tube red: the same trial, but only the rotor's
/// fiducial, where it has one, can tell the tubes apart.
pub fn setup_with(
    m: &Machine,
    seed: u64,
    kind: Kind,
    index: usize,
    identical: bool,
) -> Result<Setup, TrialsError> {
    let n = m.centrifuge.buckets as usize;
    let unfit = |why: String| TrialsError::Machine {
        machine: m.name.clone(),
        why,
    };
    if n == 0 {
        return Err(unfit("its rotor has no buckets".into()));
    }
    let mut rng = trial_rng(seed, kind, index);
    let mut buckets: Vec<usize> = (0..n).collect();
    buckets.shuffle(&mut rng);
    let mut slots: Vec<SlotRef> = m
        .racks
        .iter()
        .flat_map(|r| {
            (0..r.rows).flat_map(move |row| {
                (0..r.columns).map(move |col| SlotRef {
                    rack: r.name.clone(),
                    row,
                    col,
                })
            })
        })
        .collect();
    slots.shuffle(&mut rng);
    let present = match kind {
        Kind::Detect => rng.gen_range(0..=n),
        Kind::Insert => rng.gen_range(0..n),
        Kind::Remove => rng.gen_range(1..=n),
    };
    if kind != Kind::Detect && slots.len() < present + 1 {
        return Err(unfit(format!(
            "a trial with {present} tube(s) in the rotor needs {} rack slots, it has {}",
            present + 1,
            slots.len()
        )));
    }
    let target = match kind {
        Kind::Remove => rng.gen_range(0..present),
        _ => present,
    };
    let distinct = kind != Kind::Detect;
    let mut taken = Vec::new();
    let mut tubes: Vec<TrialTube> = (0..present)
        .map(|k| TrialTube {
            name: if kind == Kind::Remove && k == target {
                SAMPLE.to_owned()
            } else {
                format!("held{}", k + 1)
            },
            color: draw_color(&mut rng, &mut taken, distinct),
            bucket: Some(buckets[k]),
            slot: (kind != Kind::Detect).then(|| slots[k].clone()),
        })
        .collect();
    let op = match kind {
        Kind::Detect => None,
        Kind::Insert => {
            tubes.push(TrialTube {
                name: SAMPLE.to_owned(),
                color: draw_color(&mut rng, &mut taken, distinct),
                bucket: None,
                slot: Some(slots[present].clone()),
            });
            Some(Op::Insert {
                bucket: buckets[present],
            })
        }
        Kind::Remove => Some(Op::Remove {
            to: slots[present].clone(),
        }),
    };
    if identical {
        for t in &mut tubes {
            t.color = Some("red".to_owned());
        }
    }
    Ok(Setup {
        kind,
        index,
        rotor_deg: rng.gen_range(0.0..360.0),
        tubes,
        op,
        firmware_seed: rng.gen(),
        world_seed: rng.gen(),
        camera_seed: rng.gen(),
    })
}

/// The trials for one machine, preset and seed.
pub struct Trials {
    machine: Machine,
    seed: u64,
    plant: Plant,
    /// Header, homing and the move to hover over the centrifuge, before a detect trial.
    start_lines: Vec<String>,
    /// The detect step, as codegen emits it.
    detect_lines: Vec<String>,
    /// Hole radius in pixels at the nominal capture pose, for matching buckets.
    hole_px: f64,
    /// The renderer that draws the simulated camera's frames.
    family: Family,
    /// Every tube red ([`setup_with`]).
    identical: bool,
}

impl Trials {
    /// `preset` overrides the machine's vision preset.
    pub fn new(machine: &Machine, preset: Option<Preset>, seed: u64) -> Result<Self, TrialsError> {
        let mut m = machine.clone();
        if let Some(p) = preset {
            m.vision.preset = p;
        }
        // The detect step comes from a one-step protocol, compiled like any other.
        let text =
            "protocol \"labrun trials: detect\" {\n  step \"detect\" {\n    detect\n  }\n}\n";
        let plan = compile(&m, text, Kind::Detect, 0)?;
        let protocol_err = |why: String| TrialsError::Protocol {
            kind: Kind::Detect,
            index: 0,
            why,
        };
        let codegen_err = |e: Vec<codegen::CodegenError>| {
            protocol_err(e.first().map_or_else(String::new, |e| e.message.clone()))
        };
        let at = |want: fn(&StepAction) -> bool| plan.steps.iter().position(|s| want(&s.action));
        let (Some(home), Some(detect)) = (
            at(|a| matches!(a, StepAction::Home)),
            at(|a| matches!(a, StepAction::Detect { .. })),
        ) else {
            return Err(protocol_err(
                "the plan has no home or no detect step".into(),
            ));
        };
        let opts = Options::default();
        let mut start_lines = codegen::header_commands(&plan, &m).map_err(codegen_err)?;
        start_lines.extend(codegen::step_commands(&plan, &m, opts, home).map_err(codegen_err)?);
        // The paper's trials start with the gantry hovering over the centrifuge.
        let g = &m.gantry;
        let c = m.centrifuge.center;
        start_lines.push(format!("G1 Z{} F{}", g.safe_z, g.feed.z));
        start_lines.push(format!("G1 X{} Y{} F{}", c[0], c[1], g.feed.xy));
        start_lines.push("M400".to_owned());
        let detect_lines = codegen::step_commands(&plan, &m, opts, detect).map_err(codegen_err)?;
        let hole_px = m.centrifuge.hole_radius * m.camera.fx / m.camera.capture_height;
        Ok(Trials {
            machine: m,
            seed,
            plant: Plant::default(),
            start_lines,
            detect_lines,
            hole_px,
            family: Family::default(),
            identical: false,
        })
    }

    /// Draws the simulated camera's frames with this scene family's renderer.
    pub fn with_family(mut self, family: Family) -> Self {
        self.family = family;
        self
    }

    /// Every tube of every trial red, so that only the rotor's fiducial, where the machine
    /// has one, tells them apart; without one, `check` refuses the trials with two or more
    /// tubes in the rotor ([`Outcome::Refused`]).
    pub fn with_identical_tubes(mut self, identical: bool) -> Self {
        self.identical = identical;
        self
    }

    /// Plants these faults in every trial.
    pub fn with_plant(mut self, plant: Plant) -> Self {
        self.plant = plant;
        self
    }

    /// The machine, with the preset the trials use.
    pub fn machine(&self) -> &Machine {
        &self.machine
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn setup(&self, kind: Kind, index: usize) -> Result<Setup, TrialsError> {
        setup_with(&self.machine, self.seed, kind, index, self.identical)
    }

    /// Runs `counts` trials of each kind; `progress` sees (kind, done, total) after each.
    pub fn run(
        &self,
        counts: Counts,
        mut progress: impl FnMut(Kind, usize, usize),
    ) -> Result<Results, TrialsError> {
        let n = self.machine.centrifuge.buckets as usize;
        let mut detect = report::DetectTally::new(n);
        for i in 0..counts.detect.min(MAX_TRIALS) {
            detect.add(&self.detect(i)?);
            progress(Kind::Detect, i + 1, counts.detect);
        }
        let mut insert = report::MoveTally::new(Kind::Insert, n);
        for i in 0..counts.insert.min(MAX_TRIALS) {
            insert.add(&self.insert(i)?);
            progress(Kind::Insert, i + 1, counts.insert);
        }
        let mut remove = report::MoveTally::new(Kind::Remove, n);
        for i in 0..counts.remove.min(MAX_TRIALS) {
            remove.add(&self.remove(i)?);
            progress(Kind::Remove, i + 1, counts.remove);
        }
        Ok(Results {
            machine: self.machine.name.clone(),
            preset: self.machine.vision.preset,
            family: self.family,
            identical_tubes: self.identical,
            seed: self.seed,
            buckets: n,
            detect: detect.finish(),
            insert: insert.finish(),
            remove: remove.finish(),
            paper: Paper::figures(),
        })
    }

    fn firmware(&self, s: &Setup) -> Firmware {
        let mut cfg = Config::new(s.firmware_seed);
        if let Some(sigma) = self.plant.noise_sigma {
            cfg.noise_sigma = sigma;
        }
        Firmware::with_config(&self.machine, cfg)
    }

    fn world(&self, s: &Setup) -> Result<World, TrialsError> {
        let mut cfg = WorldConfig::new(s.world_seed).rotor_at(s.rotor_deg);
        if let Some(t) = self.plant.tolerances {
            cfg.tolerances = t;
        }
        let mut w = World::new(&self.machine, cfg);
        for t in &s.tubes {
            let at = match (t.bucket, &t.slot) {
                (Some(b), _) => Location::Bucket(b),
                (None, Some(slot)) => Location::Slot(slot.clone()),
                (None, None) => Location::OffBench,
            };
            w.add_tube(&t.name, TUBE_UL, t.color.clone(), at)
                .map_err(|e| TrialsError::Machine {
                    machine: self.machine.name.clone(),
                    why: e.to_string(),
                })?;
        }
        if self.plant.fail_next_grip {
            w.fail_next_grip();
        }
        w.set_spurious_bucket(self.plant.spurious_bucket);
        Ok(w)
    }

    fn bench(&self, s: &Setup) -> Result<SimBench, TrialsError> {
        let bench = SimBench::new(
            self.machine.clone(),
            self.firmware(s),
            self.world(s)?,
            Conditions::Hard,
            s.camera_seed,
        );
        bench.0.borrow_mut().family = self.family;
        Ok(bench)
    }

    /// Detection trial `index` (Experiment 1).
    pub fn detect(&self, index: usize) -> Result<DetectResult, TrialsError> {
        let m = &self.machine;
        let kind = Kind::Detect;
        let s = self.setup(kind, index)?;
        let mut bench = self.bench(&s)?;
        let send = |bench: &mut SimBench, line: &str| {
            bench
                .send(line)
                .map(|_| ())
                .map_err(|e| TrialsError::Bench {
                    kind,
                    index,
                    line: line.to_owned(),
                    why: e.to_string(),
                })
        };
        for l in &self.start_lines {
            send(&mut bench, l)?;
        }
        let start = bench.clock();
        for l in &self.detect_lines {
            send(&mut bench, l)?;
        }
        let vision_err = |why: String| TrialsError::Vision { kind, index, why };
        let (img, truth) = bench
            .capture_with_truth()
            .map_err(|e| vision_err(e.to_string()))?;
        // The step's machine time: its motion, settle and the capture itself.
        let done = {
            let b = bench.0.borrow();
            b.firmware.motion_end().max(b.firmware.clock())
        };
        let img = check_frame(img, m).map_err(|e| vision_err(e.to_string()))?;
        let d = Detector::new(m, m.vision.preset)
            .detect(&img, "capture")
            .map_err(|e| vision_err(e.to_string()))?;
        Ok(DetectResult {
            index,
            tubes: s.tubes_present(),
            buckets: m.centrifuge.buckets as usize,
            reading: Reading::new(&d, &truth, self.hole_px),
            machine_s: done - start,
            vision_ms: d.elapsed_ms,
        })
    }

    /// Insertion trial `index` (Experiment 2).
    pub fn insert(&self, index: usize) -> Result<MoveResult, TrialsError> {
        self.movement(Kind::Insert, index)
    }

    /// Removal trial `index` (Experiment 2).
    pub fn remove(&self, index: usize) -> Result<MoveResult, TrialsError> {
        self.movement(Kind::Remove, index)
    }

    /// The plan the executor runs for an insertion or removal: the trial's protocol,
    /// compiled, without the steps of `set up by hand` (the world starts as they leave it)
    /// other than homing and attaching the tool.
    pub fn plan(&self, s: &Setup) -> Result<Plan, TrialsError> {
        let mut plan = compile(&self.machine, &s.protocol(), s.kind, s.index)?;
        if let Some(b) = plan.blocks.iter().position(|b| b.name == SET_UP_BY_HAND) {
            plan.steps.retain(|st| {
                st.block != Some(b)
                    || matches!(st.action, StepAction::Home | StepAction::AttachTool)
            });
        }
        Ok(plan)
    }

    fn movement(&self, kind: Kind, index: usize) -> Result<MoveResult, TrialsError> {
        let m = &self.machine;
        let n = m.centrifuge.buckets as usize;
        let s = self.setup(kind, index)?;
        let plan = match self.plan(&s) {
            Ok(plan) => plan,
            Err(TrialsError::Protocol { why, .. }) if self.identical => {
                return Ok(MoveResult {
                    kind,
                    index,
                    tubes: s.tubes_present(),
                    outcome: Outcome::Refused,
                    cause: None,
                    frames: 0,
                    detects: 0,
                    first: None,
                    attempted: false,
                    localized: false,
                    machine_s: None,
                    vision_ms: 0.0,
                    detail: why,
                })
            }
            Err(e) => return Err(e),
        };
        let bad_plan = |why: &str| TrialsError::Protocol {
            kind,
            index,
            why: why.to_owned(),
        };
        let detect_at = plan
            .steps
            .iter()
            .position(|st| matches!(st.action, StepAction::Detect { .. }))
            .ok_or_else(|| bad_plan("the plan has no detect step"))?;
        // The detect must expect what the world holds, or the trial measures nothing.
        let in_world: Vec<Option<String>> = (0..n)
            .map(|b| {
                s.tubes
                    .iter()
                    .find(|t| t.bucket == Some(b))
                    .map(|t| t.name.clone())
            })
            .collect();
        match &plan.steps[detect_at].action {
            StepAction::Detect { expect } if *expect == in_world => {}
            _ => {
                return Err(bad_plan(
                    "the plan's ledger at the detect differs from the bench",
                ))
            }
        }
        // The load or unload; with an empty rotor the tool is attached in between.
        let op_at = plan
            .steps
            .iter()
            .enumerate()
            .skip(detect_at + 1)
            .find(|(_, st)| !matches!(st.action, StepAction::AttachTool))
            .filter(|(_, st)| {
                matches!(
                    st.action,
                    StepAction::Load { .. } | StepAction::Unload { .. }
                )
            })
            .map(|(i, _)| i)
            .ok_or_else(|| bad_plan("the detect is not followed by the load or unload"))?;

        let bench = self.bench(&s)?;
        let log = Rc::new(RefCell::new(Vec::new()));
        let readings = Rc::new(RefCell::new(Vec::new()));
        let gantry = Timed {
            bench: bench.clone(),
            log: log.clone(),
        };
        let camera = Tap {
            bench: bench.clone(),
            detector: Detector::new(m, m.vision.preset),
            hole_px: self.hole_px,
            buckets: n,
            readings: readings.clone(),
        };
        let result = {
            let operator = bench.operator(|_| {});
            Executor::new(&plan, m, gantry, camera, operator).run()
        };

        let b = bench.0.borrow();
        let faults = b.world.faults();
        let placed = placed_as_planned(&plan, &b.world, n, m.centrifuge.fiducial.is_some());
        let readings = readings.borrow();
        let (outcome, cause, attempted) =
            classify(&result, faults, placed, &readings, detect_at + 1);
        let localized = attempted
            && !faults
                .iter()
                .any(|f| matches!(f.kind, FaultKind::MissedGrip | FaultKind::DroppedTube));
        let (machine_s, vision_ms) = match &result {
            Ok(report) => (
                op_time(&plan, m, report, &log.borrow(), detect_at, op_at),
                report.vision_ms.iter().sum(),
            ),
            Err(_) => (None, 0.0),
        };
        let mut detail: Vec<String> = Vec::new();
        if outcome != Outcome::Success {
            if let Err(e) = &result {
                detail.push(e.to_string());
            }
            detail.extend(faults.iter().map(|f| f.to_string()));
            let frames: Vec<String> = readings
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let causes = r.causes();
                    let read = if causes.is_empty() {
                        "read right".to_owned()
                    } else {
                        causes.join(", ")
                    };
                    format!("frame {}: {read}", k + 1)
                })
                .collect();
            if !frames.is_empty() {
                detail.push(frames.join(", "));
            }
            if faults.is_empty() && result.is_ok() {
                let ledger: Vec<String> = b
                    .world
                    .ledger()
                    .iter()
                    .map(|(name, at)| format!("{name} {at}"))
                    .collect();
                detail.push(format!("tubes left at: {}", ledger.join(", ")));
            }
        }
        let reached = match &result {
            Ok(_) => plan.steps.len(),
            Err(e) => failed_step(e).min(plan.steps.len()),
        };
        let detects = plan.steps[..reached]
            .iter()
            .filter(|st| matches!(st.action, StepAction::Detect { .. }))
            .count();
        Ok(MoveResult {
            kind,
            index,
            tubes: s.tubes_present(),
            outcome,
            cause,
            frames: readings.len(),
            detects,
            first: readings.first().cloned(),
            attempted,
            localized,
            machine_s,
            vision_ms,
            detail: detail.join("; "),
        })
    }
}

/// Parses and plans a protocol for the machine, as `labrun check` does.
fn compile(m: &Machine, text: &str, kind: Kind, index: usize) -> Result<Plan, TrialsError> {
    crate::driver::compile(&format!("<{kind} trial {index}>"), text, Format::Proto, m)
        .map(|c| c.plan)
        .map_err(|d| TrialsError::Protocol {
            kind,
            index,
            why: d.render(Style::Plain { width: 100 }),
        })
}

/// The step (1-based; 0 for the header) an executor error happened at.
fn failed_step(e: &ExecError) -> usize {
    e.step()
}

/// Every tube where the plan leaves it, up to a rotation of the bucket labels (an empty
/// rotor's buckets look alike, so the executor may take either for bucket 1), or exactly
/// on a `marked` rotor.
fn placed_as_planned(plan: &Plan, w: &World, n: usize, marked: bool) -> bool {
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
fn classify(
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

/// Machine time of the detect step and of the load or unload step, from the timed log of
/// every line sent: each step from when the motion before it has ended (and its first line
/// is sent) to when its own motion has ended. `None` if the log does not line up with the
/// plan's G-code.
fn op_time(
    plan: &Plan,
    m: &Machine,
    report: &RunReport,
    log: &[Sent],
    detect_at: usize,
    op_at: usize,
) -> Option<f64> {
    let seen = report.rotor_angles_deg.last().copied().unwrap_or(0.0);
    // Walk the log as the executor sent it: the header, then each step's lines in order. A
    // detect that looked again sent more lines after its own (the camera to another
    // viewpoint): they are its time too, up to the next step's first line (a fixed line,
    // such as the rise to safe Z, in every step that follows a detect).
    let mut at = codegen::header_commands(plan, m).ok()?.len();
    let mut ranges: Vec<std::ops::Range<usize>> = Vec::with_capacity(plan.steps.len());
    let mut steps = Vec::with_capacity(plan.steps.len());
    for i in 0..plan.steps.len() {
        // The executor generates each step with the angle vision last measured.
        let rotor_deg = if i <= detect_at { 0.0 } else { seen };
        steps.push(codegen::step_commands(plan, m, Options { rotor_deg }, i).ok()?);
    }
    let footer = codegen::footer_commands(m).ok()?;
    for (i, lines) in steps.iter().enumerate() {
        // The same commands (a move's coordinates are where vision found each bucket, not
        // where the dry run puts it).
        let own = log.get(at..at + lines.len())?;
        let word = |l: &str| l.split_whitespace().next().map(str::to_owned);
        if own.iter().zip(lines).any(|(s, l)| word(&s.line) != word(l)) {
            return None;
        }
        let mut end = at + lines.len();
        if matches!(plan.steps[i].action, StepAction::Detect { .. }) {
            let next = steps.get(i + 1).unwrap_or(&footer).first();
            while end < log.len() && next.is_some_and(|n| log[end].line != *n) {
                end += 1;
            }
        }
        ranges.push(at..end);
        at = end;
    }
    if at + footer.len() != log.len() {
        return None;
    }
    let own = |i: usize| -> Option<f64> {
        let r = ranges.get(i)?;
        let before = r
            .start
            .checked_sub(1)
            .and_then(|k| log.get(k))
            .map_or(0.0, |l| l.done);
        let begin = log.get(r.start)?.before.max(before);
        let done = log.get(r.end.checked_sub(1)?)?.done;
        Some(done - begin)
    };
    Some(own(detect_at)? + own(op_at)?)
}

/// The bench as the gantry, logging for every line the clock before it and when the
/// motion queued so far ends after it.
struct Timed {
    bench: SimBench,
    log: Rc<RefCell<Vec<Sent>>>,
}

/// A line the gantry sent: the line, the clock before it, and when the motion queued so far
/// ends after it.
struct Sent {
    line: String,
    before: f64,
    done: f64,
}

impl Gantry for Timed {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let before = self.bench.clock();
        let reply = self.bench.send(line);
        let done = {
            let b = self.bench.0.borrow();
            b.firmware.motion_end().max(b.firmware.clock())
        };
        self.log.borrow_mut().push(Sent {
            line: line.to_owned(),
            before,
            done,
        });
        reply
    }

    fn clock(&self) -> f64 {
        self.bench.clock()
    }
}

/// The bench as the camera, scoring every frame it gives against the frame's truth (with
/// the executor's own detector and preset, so the reading is the executor's).
struct Tap<'m> {
    bench: SimBench,
    detector: Detector<'m>,
    hole_px: f64,
    buckets: usize,
    readings: Rc<RefCell<Vec<Reading>>>,
}

impl Camera for Tap<'_> {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let (img, truth) = self.bench.capture_with_truth()?;
        // Read from where the executor put the camera (it looks again from either side).
        let offset = {
            let b = self.bench.0.borrow();
            let (at, pose) = (b.firmware.commanded_position(), b.machine.capture_pose());
            [at[0] - pose[0], at[1] - pose[1]]
        };
        let reading = match self.detector.from_viewpoint(offset).detect(&img, "capture") {
            Ok(d) => Reading::new(&d, &truth, self.hole_px),
            Err(_) => Reading::unreadable(self.buckets),
        };
        self.readings.borrow_mut().push(reading);
        Ok(img)
    }
}
