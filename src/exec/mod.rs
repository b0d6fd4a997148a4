//! Running a plan on a gantry and a camera. Each step's G-code is generated just before it
//! is sent, with the rotor angle vision last measured; a detect captures a frame, finds the
//! buckets and works out which bucket is which from the tubes the ledger says they hold. If a
//! frame disagrees with the ledger, or vision is unsure, the executor captures again; if that
//! fails too it stops with a clear message. It never guesses.
//!
//! The executor keeps its own [`Ledger`] of where every tube is, line by line, and tells its
//! [`Observer`]s (the run [`Journal`], a progress bar) about every step, every line sent and
//! acknowledged, and every frame. When a run stops early it sends the safe-stop lines
//! (centrifuge off, up to safe Z) and reports the ledger with the tubes in doubt marked.
//!
//! Retries follow the backend's [`ErrorKind`]: a timeout is worth a resend, since every line
//! labrun sends is absolute and so safe to send twice; a refusal or a fault is not, since the
//! same line would meet the same answer. A lost link is the transport's to re-open.

pub mod journal;
mod ledger;
pub(crate) mod resume;

pub use journal::Journal;
pub use ledger::{Entry, Ledger, Transfer, Where};
pub use resume::{Replay, Resume, ResumeError};

use std::io;

use miette::Diagnostic;
use nalgebra::Point2;
use opencv::core::Mat;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

use crate::backend::{BackendError, Camera, ErrorKind, Gantry};
use crate::codegen::{self, Options};
use crate::guard::{Guard, GuardError};
use crate::machine::Machine;
use crate::plan::{Plan, PlanStep, StepAction};
use crate::vision::detect::{check_frame, Detector, LOW_CONFIDENCE};
use crate::vision::{BucketVerdict, Detection};

/// How many frames a detect may take before it gives up.
pub const MAX_CAPTURES: usize = 3;

/// Where the camera looks from for each capture of a detect, mm off its capture pose: a
/// second and third look come from either side, since glare on a tube and a reflection
/// that mimics a bucket move with the viewpoint while the rotor does not.
pub const VIEWPOINTS_MM: [[f64; 2]; MAX_CAPTURES] = [[0.0, 0.0], [8.0, 0.0], [-8.0, 0.0]];

/// How many times a line that timed out is sent again before the run stops.
pub const MAX_RESENDS: usize = 2;

/// After a spin, a rotor that stands within this many degrees of where it stood before (up
/// to its symmetry) did not turn. Vision reads the angle to about 0.03° (p95), and a rotor
/// that did turn stops this close by chance once in about 600 spins of a 2-bucket rotor.
pub const STILL_ROTOR_DEG: f64 = 0.15;

/// Which part of a run a line belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Header,
    /// A plan step, 1-based.
    Step(usize),
    Footer,
    SafeStop,
    /// What a resumed run does before it carries on (the `n`-th resume of the run).
    Resume(usize),
    /// The `M292` that closes an operator step's message box on the board's panels once
    /// the operator answered at labrun's side; the `operator` record after it names the
    /// step. Not a line of the step, so a resume does not count it as one.
    Panel,
}

impl Serialize for Part {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Part::Header => s.serialize_str("header"),
            Part::Step(n) => s.serialize_u64(*n as u64),
            Part::Footer => s.serialize_str("footer"),
            Part::SafeStop => s.serialize_str("safe_stop"),
            Part::Resume(_) => s.serialize_str("resume"),
            Part::Panel => s.serialize_str("panel"),
        }
    }
}

impl<'de> Deserialize<'de> for Part {
    /// As [`Part`] serialises: a step's number (from 1), or `header`, `footer`, `safe_stop`
    /// `resume` (which resume it was is not recorded: `Resume(0)`) or `panel`.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Part;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a step number from 1, or header, footer, safe_stop, resume or panel")
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> Result<Part, E> {
                match usize::try_from(n) {
                    Ok(n) if n >= 1 => Ok(Part::Step(n)),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Unsigned(n), &self)),
                }
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Part, E> {
                match s {
                    "header" => Ok(Part::Header),
                    "footer" => Ok(Part::Footer),
                    "safe_stop" => Ok(Part::SafeStop),
                    "resume" => Ok(Part::Resume(0)),
                    "panel" => Ok(Part::Panel),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(s), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Who answers the operator steps (`pause`, `fill`, `place`): `--operator`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Answerer {
    /// The simulated operator: it answers by itself at once (a simulation, or no person
    /// who could answer).
    Auto,
    /// A person at the keyboard, who presses Enter once the step is done.
    Terminal,
    /// A person at the bench, who closed the step's message box on the board's panel
    /// (Duet Web Control, PanelDue) before anyone answered at labrun's side.
    Panel,
    /// A person who pressed Continue on `labrun serve`'s bench page.
    Web,
}

impl std::fmt::Display for Answerer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Answerer::Auto => "auto",
            Answerer::Terminal => "terminal",
            Answerer::Panel => "panel",
            Answerer::Web => "web",
        })
    }
}

impl Part {
    fn step(self) -> usize {
        match self {
            Part::Step(n) => n,
            _ => 0,
        }
    }
}

/// Sees a run as it goes. `t` is machine time, seconds. An error stops the run (a journal
/// that cannot be written must not let the machine go on).
#[allow(unused_variables)]
pub trait Observer {
    /// Step `n` (1-based) starts; it will send `lines` lines.
    fn step_started(&mut self, n: usize, step: &PlanStep, lines: usize, t: f64) -> io::Result<()> {
        Ok(())
    }
    /// Step `n` carries on from its line `from` (0-based) after a resume; `lines` are left.
    fn step_resumed(
        &mut self,
        n: usize,
        step: &PlanStep,
        from: usize,
        lines: usize,
        t: f64,
    ) -> io::Result<()> {
        self.step_started(n, step, lines, t)
    }
    /// A run resumes from its journal, as `how` says.
    fn resumed(&mut self, how: &resume::Resume, t: f64) -> io::Result<()> {
        Ok(())
    }
    /// The operator (`by`) carried out step `n`, an operator step.
    fn operator_done(&mut self, n: usize, step: &PlanStep, by: Answerer, t: f64) -> io::Result<()> {
        Ok(())
    }
    fn sent(&mut self, part: Part, line: &str, t: f64) -> io::Result<()> {
        Ok(())
    }
    fn acked(&mut self, part: Part, line: &str, reply: &str, t: f64) -> io::Result<()> {
        Ok(())
    }
    fn failed(&mut self, part: Part, line: &str, e: &BackendError, t: f64) -> io::Result<()> {
        Ok(())
    }
    /// A frame was read: `d` is `None` if the frame was unusable; `verdict` is the rotor
    /// angle the executor took from it, or why it did not; `labels`, what it made of each
    /// bucket vision found (none where it could not tell which bucket is which).
    #[allow(clippy::too_many_arguments)]
    fn detection(
        &mut self,
        part: Part,
        capture: usize,
        frame: &Mat,
        d: Option<&Detection>,
        verdict: Result<f64, &str>,
        labels: &[BucketVerdict],
        t: f64,
    ) -> io::Result<()> {
        Ok(())
    }
    fn step_finished(&mut self, n: usize, t: f64, ledger: &Ledger) -> io::Result<()> {
        Ok(())
    }
    fn stopped(&mut self, e: &ExecError, t: f64, ledger: &Ledger) -> io::Result<()> {
        Ok(())
    }
    fn finished(&mut self, report: &RunReport, ledger: &Ledger) -> io::Result<()> {
        Ok(())
    }
}

fn notify(
    observers: &mut [Box<dyn Observer + '_>],
    mut f: impl FnMut(&mut dyn Observer) -> io::Result<()>,
) -> Result<(), ExecError> {
    for o in observers.iter_mut() {
        f(o.as_mut()).map_err(|e| ExecError::Journal { why: e.to_string() })?;
    }
    Ok(())
}

/// Where a run stopped, as its messages say it: "step 4 (line 8)", steps counting from 1 as
/// everywhere; step 0 is none of the plan's.
fn at(step: usize, line: usize) -> String {
    if step == 0 {
        "outside the plan's steps (the header, a resume's own lines or the footer)".into()
    } else {
        format!("step {step} (line {line})")
    }
}

#[derive(Debug, Error, Diagnostic)]
pub enum ExecError {
    #[error("{}: {}", at(*step, *line), source.kind.describe())]
    #[diagnostic(
        code(labrun::exec::backend),
        help("the run stopped safely; see where every tube is before going on")
    )]
    Backend {
        step: usize,
        line: usize,
        source: BackendError,
    },

    #[error("{}: vision could not read the rotor after {MAX_CAPTURES} frames: {why}", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::vision),
        help("check the rotor, the lighting and the camera; the journal says which tubes are in doubt")
    )]
    Vision {
        step: usize,
        line: usize,
        why: String,
    },

    #[error("{}: the rotor stands within {diff_deg:.2}° of where it stood before the spin: the centrifuge may not have turned", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::rotor_still),
        help("check that the centrifuge is powered and its rotor turns freely; the samples may not have been spun")
    )]
    RotorStill {
        step: usize,
        line: usize,
        diff_deg: f64,
    },

    #[error("{}: the board says the centrifuge's output (port {port}) is off {after_s:.1} s after labrun switched it on, and before labrun switched it off: the rotor ran short, or not at all", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::spin_power),
        help("check the centrifuge's power, and the port's M950 and daemon.g on the board; the samples may not have been spun for the time the protocol says, and `labrun resume` spins them again")
    )]
    SpinPower {
        step: usize,
        line: usize,
        port: u32,
        after_s: f64,
    },

    #[error("{}: {why}", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::codegen),
        help("this is a bug in labrun; please report it")
    )]
    Codegen {
        step: usize,
        line: usize,
        why: String,
    },

    #[error("{}: the operator step failed: {why}", at(*step, *line))]
    #[diagnostic(code(labrun::exec::operator), help("check the bench, then resume"))]
    Operator {
        step: usize,
        line: usize,
        why: String,
    },

    #[error("{}: interrupted; the machine was stopped safely", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::interrupted),
        help("the journal says where every tube is: `labrun status RUNDIR` shows it, and `labrun resume RUNDIR` carries the run on")
    )]
    Interrupted { step: usize, line: usize },

    #[error("{}: a line was refused before it was sent: {source}", at(*step, *line))]
    #[diagnostic(
        code(labrun::exec::guard),
        help("nothing was sent that would leave the soft limits or reach over a turning rotor; the run stopped safely")
    )]
    Guard {
        step: usize,
        line: usize,
        source: Box<GuardError>,
    },

    #[error(transparent)]
    #[diagnostic(transparent)]
    Resume(#[from] ResumeError),

    #[error("the run journal could not be written: {why}")]
    #[diagnostic(
        code(labrun::exec::journal),
        help("the run stopped, since a run that cannot be journalled cannot be resumed; free disk space or fix the run folder's permissions")
    )]
    Journal { why: String },
}

impl ExecError {
    /// The plan step (1-based) the run stopped at; 0 for the header, footer or journal.
    pub fn step(&self) -> usize {
        match self {
            ExecError::Backend { step, .. }
            | ExecError::Vision { step, .. }
            | ExecError::RotorStill { step, .. }
            | ExecError::SpinPower { step, .. }
            | ExecError::Codegen { step, .. }
            | ExecError::Operator { step, .. }
            | ExecError::Guard { step, .. }
            | ExecError::Interrupted { step, .. } => *step,
            ExecError::Journal { .. } | ExecError::Resume(_) => 0,
        }
    }
}

/// What a finished run measured.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    pub steps: usize,
    /// Machine time of each step carried out, seconds, with its plan index (0-based), from
    /// its first line sent to its last line acknowledged (motion still queued at that point
    /// counts in the next step). A step run twice (a spin again) is here twice.
    pub step_times_s: Vec<(usize, f64)>,
    /// Spins run again because the rotor seemed not to have turned.
    pub respins: usize,
    pub machine_time_s: f64,
    pub captures: usize,
    /// Analysis time of every frame, ms.
    pub vision_ms: Vec<f64>,
    /// The rotor angle each detect settled on.
    pub rotor_angles_deg: Vec<f64>,
    /// Lines sent again after a timeout.
    pub resends: usize,
}

/// Carries out a step only a person can do; `Err` with why it could not be done.
pub trait Operator {
    /// Carries out `action`'s operator part and returns once it is done, or says why it
    /// was not. `panel` asks the board whether somebody answered on its panel meanwhile
    /// (always `false` where the board shows no box, as over USB): an operator who waits
    /// for a person polls it now and then, and returns [`Answer::Panel`] once it says so.
    fn carry_out(
        &mut self,
        action: &StepAction,
        panel: &mut dyn FnMut() -> Result<bool, String>,
    ) -> Result<Answer, String>;
}

/// Where an operator step was answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// At labrun's side: labrun closes the board's message box (`M292`).
    Here,
    /// On the board's panel, which closed its box itself.
    Panel,
}

/// An operator that answers at labrun's side as soon as the closure returns: the simulated
/// operator, or a person who is asked some other way.
impl<F: FnMut(&StepAction) -> Result<(), String>> Operator for F {
    fn carry_out(
        &mut self,
        action: &StepAction,
        _panel: &mut dyn FnMut() -> Result<bool, String>,
    ) -> Result<Answer, String> {
        self(action).map(|()| Answer::Here)
    }
}

/// Runs plans. `operator` carries out what the machine cannot: `pause`, `fill` and `place`
/// steps (a person on a real bench; the simulated world in a simulation).
pub struct Executor<'a, G: Gantry, C: Camera> {
    plan: &'a Plan,
    m: &'a Machine,
    gantry: G,
    camera: C,
    detector: Detector<'a>,
    operator: Box<dyn Operator + 'a>,
    observers: Vec<Box<dyn Observer + 'a>>,
    ledger: Ledger,
    grip_open: String,
    grip_close: String,
    rotor_deg: f64,
    /// The rotor angle before the last spin, until a detect has checked that it turned.
    spun_from: Option<f64>,
    /// Where a person said a tube in doubt is (tube, place), until the camera confirms the
    /// rotor: a frame that contradicts it names it.
    settlements: Vec<(String, String)>,
    /// Set (by a signal handler) to stop the run safely before the next line.
    interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    pause: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Every line goes through it before it is sent: soft limits, the keep-out.
    guard: Guard,
    /// Who `operator` is, for the journal.
    answerer: Answerer,
}

impl<'a, G: Gantry, C: Camera> Executor<'a, G, C> {
    pub fn new(
        plan: &'a Plan,
        m: &'a Machine,
        gantry: G,
        camera: C,
        operator: impl Operator + 'a,
    ) -> Self {
        Executor {
            plan,
            m,
            gantry,
            camera,
            detector: Detector::new(m, m.vision.preset),
            operator: Box::new(operator),
            observers: Vec::new(),
            ledger: Ledger::new(plan),
            grip_open: codegen::gripper_command(m, true).unwrap_or_default(),
            grip_close: codegen::gripper_command(m, false).unwrap_or_default(),
            rotor_deg: 0.0,
            spun_from: None,
            settlements: Vec::new(),
            interrupt: None,
            pause: None,
            guard: Guard::new(m),
            answerer: Answerer::Auto,
        }
    }

    /// Says who the operator is (the journal records it with every operator step); the
    /// simulated operator, `Auto`, unless told.
    pub fn answered_by(mut self, by: Answerer) -> Self {
        self.answerer = by;
        self
    }

    /// Stops the run safely before the next line once `flag` is set (SIGINT, SIGTERM): the
    /// line under way finishes, then the safe stop goes out and the journal is closed.
    pub fn interrupt_on(mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.interrupt = Some(flag);
        self
    }

    /// Holds the run between two steps while `flag` is set: the step under way is finished
    /// (a spin runs to its end, no tube is left in the gripper), and the next waits until
    /// the flag is cleared. An interrupt still stops a held run.
    pub fn pause_on(mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.pause = Some(flag);
        self
    }

    /// Waits while the run is paused and not interrupted.
    fn hold(&self) {
        let paused = || {
            self.pause
                .as_ref()
                .is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst))
        };
        while paused() && !self.interrupted() {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    fn interrupted(&self) -> bool {
        self.interrupt
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst))
    }

    /// Adds an observer (the journal, a progress bar).
    pub fn observe(mut self, o: impl Observer + 'a) -> Self {
        self.observers.push(Box::new(o));
        self
    }

    /// Where the executor believes every tube is.
    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    pub fn gantry(&self) -> &G {
        &self.gantry
    }

    /// Runs the whole plan: header, every step, footer. If it stops early it sends the
    /// safe-stop lines, and its observers get the error and the ledger.
    pub fn run(&mut self) -> Result<RunReport, ExecError> {
        let mut report = RunReport::default();
        let result = self.run_steps(&mut report);
        self.conclude(result, report)
    }

    /// Reports how a run ended to the observers: the report, or the safe stop and the error.
    fn conclude(
        &mut self,
        result: Result<(), ExecError>,
        mut report: RunReport,
    ) -> Result<RunReport, ExecError> {
        match result {
            Ok(()) => {
                report.machine_time_s = self.gantry.clock();
                notify(&mut self.observers, |o| o.finished(&report, &self.ledger))?;
                Ok(report)
            }
            Err(e) => {
                self.safe_stop();
                let t = self.gantry.clock();
                // The first error is the one to report; a journal failure on top of it
                // cannot be written down anyway.
                let _ = notify(&mut self.observers, |o| o.stopped(&e, t, &self.ledger));
                Err(e)
            }
        }
    }

    fn run_steps(&mut self, report: &mut RunReport) -> Result<(), ExecError> {
        let codegen_error = |e: Vec<codegen::CodegenError>| ExecError::Codegen {
            step: 0,
            line: 0,
            why: e.first().map_or_else(String::new, |e| e.message.clone()),
        };
        let header = codegen::header_commands(self.plan, self.m).map_err(codegen_error)?;
        self.send_all(&header, Part::Header, report)?;
        self.steps_from(0, 0, report)?;
        let footer = codegen::footer_commands(self.m).map_err(codegen_error)?;
        self.send_all(&footer, Part::Footer, report)
    }

    /// Runs the plan's steps from step `first` (0-based), that one from its line `from`.
    fn steps_from(
        &mut self,
        first: usize,
        from: usize,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        let mut i = first;
        let mut from = from;
        // The spin already run again, so that a rotor still once more stops the run.
        let mut respun: Option<usize> = None;
        while i < self.plan.steps.len() {
            self.hold();
            let step = &self.plan.steps[i];
            let start = self.gantry.clock();
            if from == 0 {
                self.ledger.step_started(&step.action);
            }
            match self.step(i, from, report) {
                Ok(()) => {}
                Err(e @ ExecError::RotorStill { .. }) if respun.is_none() => {
                    // A rotor that turned stops where it started once in a few hundred
                    // spins; one that did not turn will not turn the second time either.
                    // So the spin runs again, from the park before it, before the run stops.
                    let Some(spin) = self.plan.steps[..i]
                        .iter()
                        .rposition(|s| matches!(s.action, StepAction::Spin { .. }))
                    else {
                        self.ledger.step_aborted();
                        return Err(e);
                    };
                    self.ledger.step_finished(&step.action);
                    respun = Some(spin);
                    report.respins += 1;
                    i = match spin.checked_sub(1) {
                        Some(p) if matches!(self.plan.steps[p].action, StepAction::Park) => p,
                        _ => spin,
                    };
                    from = 0;
                    continue;
                }
                Err(e) => {
                    self.ledger.step_aborted();
                    return Err(e);
                }
            }
            self.ledger.step_finished(&step.action);
            let t = self.gantry.clock();
            report.step_times_s.push((i, t - start));
            report.steps += 1;
            notify(&mut self.observers, |o| {
                o.step_finished(i + 1, t, &self.ledger)
            })?;
            if respun.is_some_and(|s| i > s && matches!(step.action, StepAction::Detect { .. })) {
                respun = None;
            }
            i += 1;
            from = 0;
        }
        Ok(())
    }

    /// Runs the plan from the start, or resumes it from its journal's replay.
    pub fn start(&mut self, how: Start<'_>) -> Result<RunReport, ExecError> {
        let Start::Resume(replay) = how else {
            return self.run();
        };
        let n = replay.resumes + 1;
        let decided = self
            .homed(n)
            .and_then(|homed| Ok(Resume::decide(replay, self.plan, self.m, homed)?));
        match decided {
            Ok(r) => self.resume(&r, n),
            Err(e) => {
                // Nothing moves while the bench is in doubt, but a centrifuge that may have
                // been left on is switched off.
                if replay.centrifuge != resume::Centrifuge::Off {
                    if let Ok(lines) = codegen::spin_down_commands(self.m) {
                        let mut report = RunReport::default();
                        let _ = self.send_all(&lines, Part::Resume(n), &mut report);
                    }
                }
                Err(e)
            }
        }
    }

    /// Asks the board whether every axis is homed (`M409 K"move.axes[].homed"`): if so, it
    /// kept its state since the journal ended. `false` if it says no or cannot say.
    pub fn homed(&mut self, resume: usize) -> Result<bool, ExecError> {
        let mut report = RunReport::default();
        let reply = self.send_line(
            "M409 K\"move.axes[].homed\"",
            Part::Resume(resume),
            &mut report,
        )?;
        let v = crate::rrf::m409_result(&reply, "move.axes[].homed").unwrap_or_default();
        Ok(v.as_array()
            .is_some_and(|a| !a.is_empty() && a.iter().all(|h| h.as_bool() == Some(true))))
    }

    /// Resumes a run as `r` says (see [`Resume`]): the line in flight settled, the centrifuge
    /// off, the board homed again if need be, a fresh detect that must agree with the ledger,
    /// then the plan from where it stopped, and the footer. Stops safely like [`Self::run`].
    pub fn resume(&mut self, r: &resume::Resume, n: usize) -> Result<RunReport, ExecError> {
        let mut report = RunReport::default();
        self.ledger = r.ledger.clone();
        self.rotor_deg = r.rotor_deg.unwrap_or(0.0);
        self.spun_from = r.spun_from;
        self.settlements = r.settlements.clone();
        let result = self.resume_steps(r, n, &mut report);
        self.conclude(result, report)
    }

    fn resume_steps(
        &mut self,
        r: &resume::Resume,
        n: usize,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        let part = Part::Resume(n);
        let line = self.line_of(r.step + 1);
        let codegen_error = |step: usize| {
            move |e: Vec<codegen::CodegenError>| ExecError::Codegen {
                step,
                line,
                why: e.first().map_or_else(String::new, |e| e.message.clone()),
            }
        };
        let t = self.gantry.clock();
        notify(&mut self.observers, |o| o.resumed(r, t))?;
        // The guard starts from what the journal says: the rotor may still be turning, and
        // the arm is where the board says it is.
        if r.spin_down {
            self.guard.assume_spinning_down();
        }
        // A board that may have reset has no ports: the header configures them before any
        // port or motion line (its last line is the centrifuge's off).
        if r.header {
            let lines = codegen::header_commands(self.plan, self.m).map_err(codegen_error(0))?;
            self.send_all(&lines, part, report)?;
        }
        if !r.home {
            let reply = self.send_line("M114", part, report)?;
            if let Some([x, y, z, _]) = crate::rrf::parse_m114(&reply) {
                self.guard.set_position([x, y, z]);
            }
        }
        if let Some(l) = &r.resend {
            // The arm has not moved since this line went out: it goes again, as its step's.
            self.send_line(l, Part::Step(r.resend_step), report)?;
        }
        if r.spin_down {
            let lines = codegen::spin_down_commands(self.m).map_err(codegen_error(0))?;
            self.send_all(&lines, part, report)?;
        }
        let again =
            |want: fn(&StepAction) -> bool| self.plan.steps.iter().position(|s| want(&s.action));
        let mut setup = Vec::new();
        if r.home {
            setup.extend(again(|a| matches!(a, StepAction::Home)));
        }
        if r.attach_tool {
            setup.extend(again(|a| matches!(a, StepAction::AttachTool)));
        }
        for i in setup {
            let lines = codegen::step_commands(self.plan, self.m, Options::default(), i)
                .map_err(codegen_error(i + 1))?;
            self.send_all(&lines, part, report)?;
        }
        if r.detect {
            let expect = self.ledger.buckets(self.m.centrifuge.buckets as usize);
            let lines = codegen::detect_commands(self.m).map_err(codegen_error(0))?;
            self.send_all(&lines, part, report)?;
            self.detect(&expect, part, line, report)?;
        }
        let mut first = r.step;
        if r.complete && first < self.plan.steps.len() {
            self.ledger.step_finished(&self.plan.steps[first].action);
            let t = self.gantry.clock();
            notify(&mut self.observers, |o| {
                o.step_finished(first + 1, t, &self.ledger)
            })?;
            first += 1;
        }
        let from = if r.complete { 0 } else { r.line };
        self.steps_from(first, from, report)?;
        let footer = codegen::footer_commands(self.m).map_err(codegen_error(0))?;
        self.send_all(&footer, Part::Footer, report)
    }

    /// Centrifuge off and up to safe Z, whatever failed; each line's own failure is only
    /// journalled, since there is nothing safer left to do.
    fn safe_stop(&mut self) {
        let Ok(lines) = codegen::safe_stop_commands(self.m) else {
            return;
        };
        for l in &lines {
            if self.guard.check(l).is_err() {
                // A rise the guard cannot clear (the arm's place unknown while the rotor may
                // turn) is left out; the centrifuge off always passes.
                continue;
            }
            let t = self.gantry.clock();
            let _ = notify(&mut self.observers, |o| o.sent(Part::SafeStop, l, t));
            match self.gantry.send(l) {
                Ok(reply) => {
                    let t = self.gantry.clock();
                    let _ = notify(&mut self.observers, |o| {
                        o.acked(Part::SafeStop, l, &reply, t)
                    });
                }
                Err(e) => {
                    let t = self.gantry.clock();
                    let _ = notify(&mut self.observers, |o| o.failed(Part::SafeStop, l, &e, t));
                    if e.kind == ErrorKind::Disconnected {
                        return;
                    }
                }
            }
        }
    }

    fn send_all(
        &mut self,
        lines: &[String],
        part: Part,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        for l in lines {
            self.send_line(l, part, report)?;
        }
        Ok(())
    }

    /// Sends one line and waits for its acknowledgement; a timeout is sent again (the line
    /// is absolute, so running it twice is harmless), anything else stops the run.
    fn send_line(
        &mut self,
        l: &str,
        part: Part,
        report: &mut RunReport,
    ) -> Result<String, ExecError> {
        if self.interrupted() {
            let step = part.step();
            return Err(ExecError::Interrupted {
                step,
                line: self.line_of(step),
            });
        }
        if let Err(source) = self.guard.check(l) {
            let step = part.step();
            return Err(ExecError::Guard {
                step,
                line: self.line_of(step),
                source: Box::new(source),
            });
        }
        let mut resends = 0;
        loop {
            let t = self.gantry.clock();
            notify(&mut self.observers, |o| o.sent(part, l, t))?;
            match self.gantry.send(l) {
                Ok(reply) => {
                    let t = self.gantry.clock();
                    notify(&mut self.observers, |o| o.acked(part, l, &reply, t))?;
                    if matches!(part, Part::Step(_)) {
                        if l == self.grip_close {
                            self.ledger.gripper(false);
                        } else if l == self.grip_open {
                            self.ledger.gripper(true);
                        }
                    }
                    return Ok(reply);
                }
                Err(e) => {
                    let t = self.gantry.clock();
                    notify(&mut self.observers, |o| o.failed(part, l, &e, t))?;
                    if e.kind == ErrorKind::Timeout && resends < MAX_RESENDS {
                        resends += 1;
                        report.resends += 1;
                        continue;
                    }
                    let step = part.step();
                    let line = self.line_of(step);
                    return Err(ExecError::Backend {
                        step,
                        line,
                        source: e,
                    });
                }
            }
        }
    }

    fn line_of(&self, step: usize) -> usize {
        step.checked_sub(1)
            .and_then(|i| self.plan.steps.get(i))
            .map_or(0, |s| s.line)
    }

    fn step(&mut self, i: usize, from: usize, report: &mut RunReport) -> Result<(), ExecError> {
        let step = &self.plan.steps[i];
        let (n, line) = (i + 1, step.line);
        let lines = codegen::step_commands(
            self.plan,
            self.m,
            Options {
                rotor_deg: self.rotor_deg,
            },
            i,
        )
        .map_err(|e| ExecError::Codegen {
            step: n,
            line,
            why: e.first().map_or_else(String::new, |e| e.message.clone()),
        })?;
        let t = self.gantry.clock();
        let from = from.min(lines.len());
        if from == 0 {
            notify(&mut self.observers, |o| {
                o.step_started(n, step, lines.len(), t)
            })?;
        } else {
            notify(&mut self.observers, |o| {
                o.step_resumed(n, step, from, lines.len() - from, t)
            })?;
        }
        if matches!(step.action, StepAction::Spin { .. }) {
            self.send_spin(&lines[from..], n, line, report)?;
        } else {
            self.send_all(&lines[from..], Part::Step(n), report)?;
        }
        if from > 0 {
            // What follows a step's lines happened, or was settled, before the resume.
            return Ok(());
        }
        match &step.action {
            StepAction::Detect { expect } => {
                let expect = expect.clone();
                self.detect(&expect, Part::Step(n), line, report)?;
            }
            StepAction::Spin { .. } => self.spun_from = Some(self.rotor_deg),
            action @ (StepAction::Pause { .. }
            | StepAction::Fill { .. }
            | StepAction::Place { .. }) => {
                let by = self.operator_step(action, n, line, report)?;
                let t = self.gantry.clock();
                notify(&mut self.observers, |o| o.operator_done(n, step, by, t))?;
            }
            _ => {}
        }
        Ok(())
    }

    /// A spin's lines (step `n`), with the board asked after the first dwell after the
    /// centrifuge's on line and right before its off line whether the centrifuge's output
    /// is on
    /// ([`Gantry::output`]): a spin the board did not power, or stopped powering before its
    /// end (its own fallback, a reset, a port set up wrong), stops the run before the rotor
    /// is trusted. A centrifuge whose mains failed behind a relay that is on is not seen
    /// here; only the angle check after the spin can see it, and only if the rotor never
    /// turned (ARCHITECTURE.md, the spin's residual risk).
    fn send_spin(
        &mut self,
        lines: &[String],
        n: usize,
        line: usize,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        let port = self.m.ports.centrifuge_power.port;
        let mut on_since = None;
        let mut first_dwell = false;
        for l in lines {
            let switch = crate::rrf::gcode::port_write(l)
                .filter(|&(p, _)| p == port)
                .map(|(_, v)| v > 0.0);
            if let (Some(false), Some(t0)) = (switch, on_since) {
                self.expect_power(n, line, port, t0)?;
            }
            self.send_line(l, Part::Step(n), report)?;
            if switch == Some(true) {
                on_since = Some(self.gantry.clock());
                first_dwell = true;
            } else if let (true, Some(_), Some(t0)) =
                (first_dwell, crate::rrf::gcode::dwell_of(l), on_since)
            {
                // M42 waits behind the moves queued before it (RRF's GCodeQueue); a G4
                // waits for them all, so once the first slice is done the port is set.
                first_dwell = false;
                self.expect_power(n, line, port, t0)?;
            }
        }
        Ok(())
    }

    /// The centrifuge's output must be on (since `since`, machine time).
    fn expect_power(
        &mut self,
        n: usize,
        line: usize,
        port: u32,
        since: f64,
    ) -> Result<(), ExecError> {
        let value = self
            .gantry
            .output(port)
            .map_err(|source| ExecError::Backend {
                step: n,
                line,
                source,
            })?;
        match value {
            Some(v) if v <= 0.0 => Err(ExecError::SpinPower {
                step: n,
                line,
                port,
                after_s: (self.gantry.clock() - since).max(0.0),
            }),
            _ => Ok(()),
        }
    }

    /// Has the operator carry out step `n`'s `action`. A pause's `M291` has gone out: if the
    /// board shows its box on a panel, the operator may answer there, and an answer at
    /// labrun's side closes it (`M292 P0 S<seq>`, the box's own number, so that no other
    /// box is closed), so the panel never shows a stale prompt. Returns who answered.
    fn operator_step(
        &mut self,
        action: &StepAction,
        n: usize,
        line: usize,
        report: &mut RunReport,
    ) -> Result<Answerer, ExecError> {
        let failed = |why: String| ExecError::Operator { step: n, line, why };
        let ask = |g: &mut G| {
            g.message_box()
                .map_err(|e| format!("cannot ask the board for its message box: {e}"))
        };
        let shown = match action {
            StepAction::Pause { .. } => ask(&mut self.gantry).map_err(failed)?,
            _ => None,
        };
        let gantry = &mut self.gantry;
        let mut panel = || match shown {
            None => Ok(false),
            Some(seq) => ask(gantry).map(|b| b != Some(seq)),
        };
        match self
            .operator
            .carry_out(action, &mut panel)
            .map_err(failed)?
        {
            Answer::Panel => Ok(Answerer::Panel),
            Answer::Here => {
                if let Some(seq) = shown {
                    self.send_line(&format!("M292 P0 S{seq}"), Part::Panel, report)?;
                }
                Ok(self.answerer)
            }
        }
    }

    /// Captures until a frame agrees with the ledger, and takes the rotor angle from it.
    fn detect(
        &mut self,
        expect: &[Option<String>],
        part: Part,
        line: usize,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        let step = part.step();
        let n = self.m.centrifuge.buckets as usize;
        let mut why = String::new();
        let mut seen: Vec<Option<bool>> = vec![None; n];
        for (capture, [dx, dy]) in (1..=MAX_CAPTURES).zip(VIEWPOINTS_MM) {
            if capture > 1 {
                // Another viewpoint; if the machine cannot reach it, the same one again.
                if let Ok(lines) = codegen::recapture_commands(self.m, dx, dy) {
                    self.send_all(&lines, part, report)?;
                }
            }
            report.captures += 1;
            let frame = self.camera.capture().map_err(|source| ExecError::Backend {
                step,
                line,
                source,
            })?;
            let t = self.gantry.clock();
            let frame = match check_frame(frame, self.m) {
                Ok(f) => f,
                Err(e) => {
                    why = e.to_string();
                    let w = why.as_str();
                    notify(&mut self.observers, |o| {
                        o.detection(part, capture, &Mat::default(), None, Err(w), &[], t)
                    })?;
                    continue;
                }
            };
            let d = self
                .detector
                .from_viewpoint([dx, dy])
                .detect(&frame, "capture")
                .map_err(|e| ExecError::Vision {
                    step,
                    line,
                    why: e.to_string(),
                })?;
            report.vision_ms.push(d.elapsed_ms);
            let verdict = self.rotor_angle(&d, expect);
            let shown = verdict.as_ref().map(|a| a.0).map_err(|f| f.why.as_str());
            let assignment = match &verdict {
                Ok((_, a)) => a.as_slice(),
                Err(f) => f.assignment.as_slice(),
            };
            let labels: Vec<BucketVerdict> = assignment
                .iter()
                .zip(expect)
                .enumerate()
                .map(|(i, (&j, tube))| BucketVerdict {
                    found: j,
                    bucket: i + 1,
                    expected: tube.clone(),
                    agrees: self.agrees(tube.as_deref(), &d.buckets[j]),
                })
                .collect();
            notify(&mut self.observers, |o| {
                o.detection(part, capture, &frame, Some(&d), shown, &labels, t)
            })?;
            match verdict.map(|(angle, _)| angle) {
                Ok(angle) => {
                    self.ledger.confirmed();
                    self.settlements.clear();
                    if let Some(before) = self.spun_from.take() {
                        let period = 360.0 / n as f64;
                        let diff = (angle - before).rem_euclid(period);
                        let diff = diff.min(period - diff);
                        if diff < STILL_ROTOR_DEG {
                            return Err(ExecError::RotorStill {
                                step,
                                line,
                                diff_deg: diff,
                            });
                        }
                    }
                    self.rotor_deg = angle;
                    report.rotor_angles_deg.push(angle);
                    return Ok(());
                }
                Err(f) => {
                    why = f.why;
                    if f.seen.iter().any(Option::is_some) || seen.iter().all(Option::is_none) {
                        seen = f.seen;
                    }
                }
            }
        }
        self.ledger.disputed(&seen, &why);
        Err(ExecError::Vision { step, line, why })
    }

    /// The rotor angle that makes the detected buckets agree with the ledger, if exactly one
    /// does (up to the rotor's symmetry, which the tubes' looks can break, and its
    /// fiducial, where vision read it: then the buckets come in the rotor's own order).
    /// Whether vision's reading `b` agrees with the ledger's `tube` there (`None`: empty):
    /// occupied or not, and of the tube's colour where it has one.
    fn agrees(&self, tube: Option<&str>, b: &crate::vision::BucketSeen) -> bool {
        match tube {
            None => !b.occupied,
            Some(t) => {
                b.occupied
                    && self
                        .colour_of(t)
                        .is_none_or(|c| b.color.as_deref() == Some(c.as_str()))
            }
        }
    }

    /// How tube `tube` looks to the camera: its colour; a tube declared without one looks
    /// clear (see `plan::TubeInfo::color`). `None` for a tube the plan does not know.
    fn colour_of(&self, tube: &str) -> Option<String> {
        self.plan
            .tubes
            .iter()
            .find(|t| t.name == tube)
            .map(|t| t.color.clone().unwrap_or_else(|| "clear".to_owned()))
    }

    /// The rotor angle a frame shows, with which of the frame's buckets is each of the
    /// rotor's (by index), or why the frame cannot be used.
    fn rotor_angle(
        &self,
        d: &Detection,
        expect: &[Option<String>],
    ) -> Result<(f64, Vec<usize>), Disagreement> {
        let n = self.m.centrifuge.buckets as usize;
        let unread = |why: String| Disagreement {
            why,
            seen: vec![None; n],
            assignment: Vec::new(),
        };
        if d.rotor_center_px.is_none() {
            return Err(unread("no rotor found".into()));
        }
        if d.buckets.len() != n {
            return Err(unread(format!(
                "{} buckets found, the rotor has {n}",
                d.buckets.len()
            )));
        }
        if let Some(b) = d.buckets.iter().find(|b| b.confidence < LOW_CONFIDENCE) {
            return Err(unread(format!(
                "a bucket read with low confidence ({:.2})",
                b.confidence
            )));
        }
        let c = self.m.centrifuge.center;
        let yaw = self.m.centrifuge.yaw_deg;
        let angle_of = |g: [f64; 2]| (g[1] - c[1]).atan2(g[0] - c[0]).to_degrees() - yaw;
        let phi0 = angle_of(d.buckets[0].gantry_mm);
        let mut fits = Vec::new();
        // The labelling that agrees with the ledger on most buckets, for the message.
        let mut best: Option<(usize, Vec<usize>)> = None;
        let marked = d.fiducial.is_some_and(|s| s >= LOW_CONFIDENCE);
        for r in 0..if marked { 1 } else { n } {
            let theta = phi0 - 360.0 * r as f64 / n as f64;
            // Which detection is bucket i, for this labelling?
            let mut assignment = Vec::with_capacity(n);
            for i in 0..n {
                let want = self.m.bucket_xy(i, theta);
                let j = (0..n)
                    .min_by(|&a, &b| {
                        dist(d.buckets[a].gantry_mm, want)
                            .total_cmp(&dist(d.buckets[b].gantry_mm, want))
                    })
                    .unwrap_or(0);
                assignment.push(j);
            }
            let agreeing = expect
                .iter()
                .enumerate()
                .filter(|(i, tube)| self.agrees(tube.as_deref(), &d.buckets[assignment[*i]]))
                .count();
            if agreeing == expect.len() {
                // The mean angle over all buckets, each less its place on the rotor.
                let (s, co) = (0..n).fold((0.0, 0.0), |(s, co), i| {
                    let a = (angle_of(d.buckets[assignment[i]].gantry_mm)
                        - 360.0 * i as f64 / n as f64)
                        .to_radians();
                    (s + a.sin(), co + a.cos())
                });
                fits.push((
                    s.atan2(co).to_degrees().rem_euclid(360.0),
                    assignment.clone(),
                ));
            }
            if best.as_ref().is_none_or(|(k, _)| agreeing > *k) {
                best = Some((agreeing, assignment));
            }
        }
        match fits.as_slice() {
            [] => {
                let assignment = best.map(|(_, a)| a).unwrap_or_default();
                let seen: Vec<Option<bool>> = (0..n)
                    .map(|i| assignment.get(i).map(|&j| d.buckets[j].occupied))
                    .collect();
                let wrong: Vec<String> = expect
                    .iter()
                    .enumerate()
                    .filter_map(|(i, t)| {
                        let b = &d.buckets[*assignment.get(i)?];
                        let looks = if b.occupied {
                            b.color
                                .as_deref()
                                .map_or("a clear tube".to_string(), |c| format!("a {c} tube"))
                        } else {
                            "empty".to_string()
                        };
                        (!self.agrees(t.as_deref(), b)).then(|| match t {
                            Some(t) => {
                                let said = self
                                    .settlements
                                    .iter()
                                    .find(|(tube, _)| tube == t)
                                    .map_or(String::new(), |(tube, at)| {
                                        format!(
                                            ", where a person said it is (`--tube {tube}={at}`): the camera contradicts that"
                                        )
                                    });
                                format!(
                                    "bucket {} should hold `{t}` but shows {looks}{said}",
                                    i + 1
                                )
                            }
                            None => format!("bucket {} should be empty but shows {looks}", i + 1),
                        })
                    })
                    .collect();
                Err(Disagreement {
                    why: format!("the frame disagrees with the ledger: {}", wrong.join("; ")),
                    seen,
                    assignment,
                })
            }
            [(angle, a)] => Ok((*angle, a.clone())),
            [(angle, first), rest @ ..] => {
                // Several labellings fit: harmless only if they put every tube in the same place.
                let same = rest.iter().all(|(_, a)| {
                    expect
                        .iter()
                        .enumerate()
                        .all(|(i, t)| t.is_none() || a[i] == first[i])
                });
                if same || expect.iter().all(Option::is_none) {
                    Ok((*angle, first.clone()))
                } else {
                    Err(unread(if let Some(sure) = d.fiducial {
                        format!(
                            "the tubes look alike and the rotor's mark was not read (sure {sure:.2}), so the frame cannot tell which bucket holds which"
                        )
                    } else {
                        "the tubes look alike, so the frame cannot tell which bucket holds which"
                            .into()
                    }))
                }
            }
        }
    }
}

/// How a run starts: from its first step, or from where its journal ends.
#[derive(Clone, Copy)]
pub enum Start<'r> {
    Fresh,
    Resume(&'r Replay),
}

/// Why a frame was not taken, and what it showed of each bucket (`None`: not read).
struct Disagreement {
    why: String,
    seen: Vec<Option<bool>>,
    /// Which of the frame's buckets is each of the rotor's, in the labelling that agrees
    /// best (empty where the frame could not be labelled).
    assignment: Vec<usize>,
}

fn dist(a: [f64; 2], b: Point2<f64>) -> f64 {
    ((a[0] - b.x).powi(2) + (a[1] - b.y).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_outside_the_plan_steps_is_never_called_step_0() {
        let e = ExecError::Interrupted { step: 0, line: 0 };
        assert!(!e.to_string().contains("step 0"), "{e}");
        assert!(e.to_string().starts_with("outside the plan's steps"), "{e}");
        let e = ExecError::Interrupted { step: 3, line: 9 };
        assert!(e.to_string().starts_with("step 3 (line 9): "), "{e}");
    }

    #[test]
    fn parts_read_back_as_they_are_written() {
        for p in [Part::Header, Part::Step(7), Part::Footer, Part::SafeStop] {
            let v = serde_json::to_value(p).unwrap();
            assert_eq!(serde_json::from_value::<Part>(v).unwrap(), p);
        }
        assert!(
            serde_json::from_value::<Part>(0.into()).is_err(),
            "steps count from 1"
        );
        assert!(serde_json::from_value::<Part>("heder".into()).is_err());
    }
}
