//! Resuming a run from its journal (`labrun resume RUNDIR`, `labrun status RUNDIR`).
//!
//! [`Replay`] reads the journal back against the plan and rebuilds what the executor knew
//! when the run ended, however it ended (a crash, a power cut, a safe stop): the ledger line by
//! line from the gripper's acknowledged lines, the step under way and how many of its lines
//! the board acknowledged, the line that was in flight, whether the centrifuge may still be
//! on, the rotor angle vision last read, and whether the tool is on.
//!
//! [`Resume::decide`] turns that into what a resumed run does before it carries on:
//! - first the header again (units, absolute mode, the M950 ports, the centrifuge off) if
//!   the board may have reset, since a reset board has no ports and refuses `M42`;
//! - settle the line in flight by sending it again (every line is absolute), but only if the
//!   board kept its state and nothing has moved the arm since; a gripper line in flight whose
//!   outcome cannot be known stops the resume with the tube in doubt;
//! - switch the centrifuge off and let it coast, if it may have been left on;
//! - home again (and put the tool back on) if the board lost its position;
//! - a fresh detect, which must agree with the ledger;
//! - then carry on from the first unfinished step: a load or unload continues after its last
//!   acknowledged gripper line, so a tube that was picked is never picked again and one that
//!   was placed is never moved again; a spin that may have started runs again in full, from
//!   the park before it, since its time cannot be known.

use miette::Diagnostic;
use serde::Serialize;
use thiserror::Error;

use super::journal::{self, JournalCode, JournalError, Record, RunRecord};
use super::ledger::Transfer;
use super::{Ledger, Part, Where};
use crate::codegen::{self, Options};
use crate::machine::Machine;
use crate::plan::{Place, Plan, StepAction};
use crate::rrf::gcode;
use crate::span::Span;

impl From<JournalError> for ResumeError {
    fn from(e: JournalError) -> Self {
        ResumeError::Record(Box::new(e))
    }
}

/// Why a run cannot be resumed (or need not be).
#[derive(Debug, Error, Diagnostic)]
pub enum ResumeError {
    /// The journal cannot be read or trusted.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Record(#[from] Box<JournalError>),

    #[error("the run journal cannot be read: {why}")]
    #[diagnostic(
        code(labrun::resume::journal),
        help("give the run folder that `labrun` printed (it holds journal.jsonl and plan.json)")
    )]
    Journal { why: String },

    #[error("the protocol or machine changed since the run started: {why}")]
    #[diagnostic(
        code(labrun::resume::plan_changed),
        help("a run resumes only with the plan it started with; restore the protocol and machine files as they were")
    )]
    PlanChanged { why: String },

    #[error("the run finished; there is nothing to resume")]
    #[diagnostic(
        code(labrun::resume::finished),
        help("`labrun status RUNDIR` shows where every tube ended")
    )]
    Finished,

    #[error("`{tube}` is in doubt: {why}")]
    #[diagnostic(
        code(labrun::resume::in_doubt),
        help("look at the bench, then say where the tube is: `labrun resume RUNDIR --tube TUBE=PLACE`, with PLACE where it came from or where it was going (put it in one of them first); labrun will not guess")
    )]
    InDoubt { tube: String, why: String },

    #[error("`--tube {said}` cannot be settled: {why}")]
    #[diagnostic(
        code(labrun::resume::settle),
        help("give `--tube TUBE=PLACE` only for the tube the resume says is in doubt, with the place you see it in: where it came from or where it was going")
    )]
    Settle { said: String, why: String },

    #[error("this run used the in-process simulator, which ended with it")]
    #[diagnostic(
        code(labrun::resume::no_bench),
        help("serve the simulated bench with `labrun sim serve PROTOCOL --link PATH` and run with `--port PATH`; a run on it can be resumed")
    )]
    NoBench,

    #[error("the simulated bench cannot be rebuilt from the journal: {why}")]
    #[diagnostic(
        code(labrun::resume::rebuild),
        help("the journal puts the tubes where the bench cannot hold them; `labrun status RUNDIR` shows where it has each")
    )]
    Rebuild { why: String },

    #[error("the plan cannot be generated: {why}")]
    #[diagnostic(
        code(labrun::resume::codegen),
        help("this is a bug in labrun; please report it")
    )]
    Codegen { why: String },
}

/// Whether the centrifuge may be turning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Centrifuge {
    Off,
    /// Its power-on line went out and no power-off was acknowledged after it.
    MaybeOn,
    /// Switched off, and the rotor may not have coasted to a stop yet.
    Coasting,
}

/// How a run's journal ends.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum Ending {
    /// It has an `end` record.
    Finished,
    /// It stopped early and said why (a safe stop).
    Stopped { code: Option<String>, error: String },
    /// It just ends: the process was killed or the power went.
    CutOff,
}

/// What the executor knew when the run ended, rebuilt from the journal.
#[derive(Debug, Clone)]
pub struct Replay {
    pub ledger: Ledger,
    /// The first step (0-based) that did not finish.
    pub next: usize,
    /// Whether step `next` started.
    pub started: bool,
    /// How many of step `next`'s lines the board acknowledged, in order.
    pub acked: usize,
    /// A line of step `next` that was sent and never acknowledged.
    pub in_flight: Option<String>,
    /// Something moved the arm after `in_flight` was sent (a safe stop, a resume).
    pub disturbed: bool,
    pub centrifuge: Centrifuge,
    /// The rotor angle vision last read.
    pub rotor_deg: Option<f64>,
    /// The rotor angle before the last spin, if no detect has checked since that it turned.
    pub spun_from: Option<f64>,
    /// A detect after the last spin found that the rotor had not turned: that spin is redone.
    pub respin: bool,
    /// How long the centrifuge had been on when the journal ends, by the dwells (the
    /// spin's slices, spin-up included) the board acknowledged since the last on: the rotor
    /// ran at least this long, and at most one slice more (one may have been in flight).
    /// 0 when it never went on.
    pub spun_s: f64,
    pub tool_attached: bool,
    pub header_done: bool,
    /// Step `next` is an operator step that the operator carried out.
    pub operator_done: bool,
    pub ending: Ending,
    /// Tubes the camera put in doubt, as the last `stop` record says.
    pub doubts: Vec<(String, String)>,
    /// Where a person said a tube in doubt is (`--tube TUBE=PLACE`: the tube and the
    /// place), since the camera last confirmed the rotor.
    pub settlements: Vec<(String, String)>,
    /// How many times the run was resumed before.
    pub resumes: usize,
    /// The record of the run: what ran where.
    pub run: RunRecord,
}

/// Lines whose meaning the replay must recognise.
struct Lines {
    grip_open: String,
    grip_close: String,
    centrifuge_port: u32,
    spin_down_s: f64,
}

impl Lines {
    fn new(m: &Machine) -> Self {
        Lines {
            grip_open: codegen::gripper_command(m, true).unwrap_or_default(),
            grip_close: codegen::gripper_command(m, false).unwrap_or_default(),
            centrifuge_port: m.ports.centrifuge_power.port,
            spin_down_s: m.centrifuge.spin_down_s,
        }
    }

    /// `Some(true)` for a centrifuge power-on line, `Some(false)` for power-off.
    fn centrifuge(&self, line: &str) -> Option<bool> {
        match gcode::port_write(line)? {
            (port, s) if port == self.centrifuge_port => Some(s > 0.0),
            _ => None,
        }
    }

    /// A G4's dwell, seconds (0 for any other line).
    fn dwell(&self, line: &str) -> f64 {
        gcode::dwell_of(line).map_or(0.0, |d| d.as_secs_f64())
    }

    /// A dwell long enough for the rotor to coast to a stop.
    fn coasts(&self, line: &str) -> bool {
        self.dwell(line) >= self.spin_down_s
    }
}

fn moves(line: &str) -> bool {
    matches!(
        line.split_whitespace().next().and_then(gcode::command),
        Some(('G', 0 | 1 | 28))
    )
}

impl Replay {
    /// Replays a journal read back ([`journal::read`]) against the plan it ran. A journal of
    /// another protocol, or whose records do not follow each other as a run writes them, is
    /// refused with a diagnostic at its line.
    pub fn from_journal(plan: &Plan, m: &Machine, j: &journal::Read) -> Result<Self, ResumeError> {
        let run = &j.run;
        let first = j.lines.first().map_or(Span::new(0, 0), |l| l.span);
        let key = |k: &str| j.lines.first().map_or(first, |l| j.key_span(l, k));
        if run.protocol != plan.protocol {
            return Err(j
                .problem(
                    JournalCode::OtherProtocol,
                    key("protocol"),
                    format!(
                        "the journal is of the protocol `{}`, but the run's plan is of `{}`",
                        run.protocol, plan.protocol
                    ),
                    format!("`{}`", run.protocol),
                    "a journal resumes only with the plan.json and protocol of its own run folder; put it back in its folder",
                )
                .into());
        }
        if run.steps != plan.steps.len() {
            return Err(ResumeError::PlanChanged {
                why: format!(
                    "the run had {} steps, the plan now has {}",
                    run.steps,
                    plan.steps.len()
                ),
            });
        }
        let tubes: Vec<&str> = plan.tubes.iter().map(|t| t.name.as_str()).collect();
        let journalled: Vec<&str> = run.tubes.iter().map(|t| t.tube.as_str()).collect();
        if tubes != journalled {
            return Err(j
                .problem(
                    JournalCode::OtherProtocol,
                    key("tubes"),
                    format!(
                        "the journal's tubes ({}) are not the plan's ({})",
                        journalled.join(", "),
                        tubes.join(", ")
                    ),
                    "these tubes",
                    "a journal resumes only with the plan.json and protocol of its own run folder",
                )
                .into());
        }
        let lines = Lines::new(m);
        let mut r = Replay {
            ledger: Ledger::new(plan),
            next: 0,
            started: false,
            acked: 0,
            in_flight: None,
            disturbed: false,
            centrifuge: Centrifuge::Off,
            rotor_deg: None,
            spun_from: None,
            respin: false,
            spun_s: 0.0,
            tool_attached: false,
            header_done: false,
            operator_done: false,
            ending: Ending::CutOff,
            doubts: Vec::new(),
            settlements: Vec::new(),
            resumes: 0,
            run: run.clone(),
        };
        // The step under way (1-based), if one is.
        let mut cur: Option<usize> = None;
        for line in j.lines.iter().skip(1) {
            let bad = |key: &str, why: String| -> ResumeError {
                j.problem(
                    JournalCode::Order,
                    j.key_span(line, key),
                    format!("line {} of the journal: {why}", line.no),
                    why.clone(),
                    "the journal was changed, or belongs with another plan; labrun will not guess",
                )
                .into()
            };
            match &line.record {
                Record::Step(s) => {
                    let n = s.step;
                    let Some(step) = n.checked_sub(1).and_then(|i| plan.steps.get(i)) else {
                        return Err(bad(
                            "step",
                            format!(
                                "a step record for step {n}, and the plan has {} steps",
                                plan.steps.len()
                            ),
                        ));
                    };
                    if journal::action_tag(&step.action) != s.action {
                        return Err(bad(
                            "action",
                            format!(
                                "step {n} is a `{}` in the journal and a `{}` in the plan",
                                s.action,
                                journal::action_tag(&step.action)
                            ),
                        ));
                    }
                    let from = match s.from_line {
                        None => 0,
                        Some(0) => {
                            return Err(bad("from_line", "`from_line` counts from 1".into()))
                        }
                        Some(f) => f - 1,
                    };
                    if from == 0 {
                        r.ledger.step_started(&step.action);
                    }
                    cur = Some(n);
                    r.next = n - 1;
                    r.started = true;
                    r.acked = from;
                    r.in_flight = None;
                    r.disturbed = false;
                    r.operator_done = false;
                    r.header_done = true;
                    r.ending = Ending::CutOff;
                }
                Record::Sent { step, gcode, .. } => {
                    if lines.centrifuge(gcode) == Some(true) {
                        r.centrifuge = Centrifuge::MaybeOn;
                        // A spin starts: the next detect checks that it turned.
                        r.spun_from = r.rotor_deg;
                        r.spun_s = 0.0;
                    }
                    if cur.is_some() && step_of(*step) == cur {
                        r.in_flight = Some(gcode.clone());
                    } else if moves(gcode) {
                        r.disturbed = true;
                    }
                }
                Record::Ack { step, gcode, .. } => {
                    match lines.centrifuge(gcode) {
                        Some(false) if r.centrifuge == Centrifuge::MaybeOn => {
                            r.centrifuge = Centrifuge::Coasting;
                        }
                        _ if r.centrifuge == Centrifuge::Coasting && lines.coasts(gcode) => {
                            r.centrifuge = Centrifuge::Off;
                        }
                        _ if r.centrifuge == Centrifuge::MaybeOn => {
                            r.spun_s += lines.dwell(gcode);
                        }
                        _ => {}
                    }
                    if cur.is_some() && step_of(*step) == cur {
                        if r.in_flight.as_deref() == Some(gcode.as_str()) {
                            r.acked += 1;
                            r.in_flight = None;
                        }
                        if *gcode == lines.grip_close {
                            r.ledger.gripper(false);
                        } else if *gcode == lines.grip_open {
                            r.ledger.gripper(true);
                        }
                    }
                    if *step == Part::Header {
                        r.header_done = true;
                    }
                }
                Record::Detect(d) => {
                    if let Some(a) = d.rotor_deg {
                        r.rotor_deg = Some(a);
                        r.spun_from = None;
                    }
                }
                Record::Operator { step, .. } if Some(*step) == cur => {
                    r.operator_done = true;
                    // A tube the operator put in place is there, whether or not the
                    // step's `done` was written after.
                    let action = &plan.steps[step - 1].action;
                    if matches!(action, StepAction::Place { .. }) {
                        r.ledger.step_finished(action);
                    }
                }
                Record::Operator { step, .. } => {
                    return Err(bad(
                        "step",
                        format!("an `operator` record for step {step}, which is not under way"),
                    ))
                }
                Record::Done { step: n, .. } => {
                    if Some(*n) != cur {
                        return Err(bad(
                            "step",
                            format!("a `done` record for step {n}, which had not started"),
                        ));
                    }
                    let action = &plan.steps[n - 1].action;
                    r.ledger.step_finished(action);
                    match action {
                        StepAction::Spin { .. } => r.spun_from = r.rotor_deg,
                        StepAction::AttachTool => r.tool_attached = true,
                        _ => {}
                    }
                    if !matches!(action, StepAction::Detect { .. } | StepAction::Spin { .. }) {
                        r.respin = false;
                    }
                    if matches!(action, StepAction::Detect { .. }) {
                        // The camera confirmed the rotor: what a person said is seen now.
                        r.settlements.clear();
                    }
                    cur = None;
                    r.next = *n;
                    r.started = false;
                    r.acked = 0;
                    r.in_flight = None;
                    r.operator_done = false;
                }
                Record::Stop {
                    code,
                    error,
                    ledger,
                    ..
                } => {
                    if code.as_deref() == Some("labrun::exec::rotor_still") {
                        r.respin = true;
                    }
                    r.doubts = ledger
                        .iter()
                        .filter_map(|e| Some((e.tube.clone(), e.doubt.clone()?)))
                        .collect();
                    r.ending = Ending::Stopped {
                        code: code.clone(),
                        error: error.clone(),
                    };
                    // The safe stop raised the arm.
                    r.disturbed = true;
                }
                Record::Settle { tube, at, .. } => {
                    let place = r
                        .ledger
                        .transfer_ends()
                        .and_then(|(_, from, to)| {
                            [from, to].into_iter().find(|p| p.to_string() == *at).cloned()
                        })
                        .ok_or_else(|| {
                            bad("at", format!("`{tube}` was settled at {at}, which is neither end of a move under way"))
                        })?;
                    r.settled(tube, &place).map_err(|why| bad("tube", why))?;
                }
                Record::Resume(_) => {
                    r.resumes += 1;
                    r.ending = Ending::CutOff;
                    r.doubts.clear();
                }
                Record::End { .. } => r.ending = Ending::Finished,
                Record::Nak { .. } | Record::Run(_) => {}
            }
        }
        Ok(r)
    }
}

impl Replay {
    /// Applies a person's word on where a tube in doubt is: `said` is `TUBE=PLACE`, PLACE the
    /// move's source or destination as `labrun status` prints them (`rack.A1`, `bucket 1`).
    /// Returns the tube and the place, for the journal.
    pub fn settle(&mut self, said: &str) -> Result<(String, Place), ResumeError> {
        let refuse = |why: String| ResumeError::Settle {
            said: said.to_owned(),
            why,
        };
        let (tube, at) = said
            .split_once('=')
            .map(|(t, p)| (t.trim(), p.trim()))
            .filter(|(t, p)| !t.is_empty() && !p.is_empty())
            .ok_or_else(|| refuse("it is not of the form TUBE=PLACE".into()))?;
        if self.ledger.get(tube).is_none() {
            return Err(refuse(format!("the protocol has no tube `{tube}`")));
        }
        let squash = |s: &str| s.to_lowercase().replace(char::is_whitespace, "");
        let Some((moving, from, to)) = self.ledger.transfer_ends() else {
            return Err(refuse(format!(
                "no tube was on its way anywhere when the run ended: the journal knows where `{tube}` is"
            )));
        };
        if moving != tube {
            return Err(refuse(format!(
                "`{tube}` was not being moved when the run ended, so the journal knows where it is; `{moving}` was"
            )));
        }
        let place = [from, to]
            .into_iter()
            .find(|p| squash(&p.to_string()) == squash(at))
            .cloned()
            .ok_or_else(|| {
                refuse(format!(
                    "`{at}` is neither {from}, where it came from, nor {to}, where it was going: put it in one of them and say which"
                ))
            })?;
        self.settled(tube, &place).map_err(refuse)?;
        Ok((tube.to_owned(), place))
    }

    /// `tube` is at `place` (an end of the move under way), as a person said: the ledger
    /// takes it, and the gripper line in doubt is settled with it.
    fn settled(&mut self, tube: &str, place: &Place) -> Result<(), String> {
        self.ledger.settle(tube, place)?;
        self.settlements.push((tube.to_owned(), place.to_string()));
        self.in_flight = None;
        self.doubts.retain(|(t, _)| t != tube);
        Ok(())
    }
}

/// The plan step (1-based) a line belongs to, if it is a step's.
fn step_of(p: Part) -> Option<usize> {
    match p {
        Part::Step(n) => Some(n),
        _ => None,
    }
}

/// What a resumed run does, in order, before it carries on with the plan.
#[derive(Debug, Clone, Serialize)]
pub struct Resume {
    /// The line in flight, sent again first (a line of step `resend_step`, 1-based).
    pub resend: Option<String>,
    #[serde(skip)]
    pub resend_step: usize,
    /// Centrifuge off and a wait for the rotor to coast to a stop.
    pub spin_down: bool,
    /// The header (units, absolute mode, ports) again.
    pub header: bool,
    /// Home again (the board lost its position), and put the tool back on if it was on.
    pub home: bool,
    pub attach_tool: bool,
    /// A fresh detect before carrying on (not needed when the next step is a detect).
    pub detect: bool,
    /// Where the run carries on: this step (0-based) from this line (0-based) of its G-code.
    /// Serialised 1-based, as the journal, `labrun status` and every message count them.
    #[serde(serialize_with = "one_based")]
    pub step: usize,
    #[serde(serialize_with = "one_based")]
    pub line: usize,
    /// Step `step` is complete but for its `done`: only the ledger and the journal move on.
    pub complete: bool,
    /// What a person should know about how the run resumes.
    pub notes: Vec<String>,
    #[serde(skip)]
    pub ledger: Ledger,
    pub rotor_deg: Option<f64>,
    pub spun_from: Option<f64>,
    /// [`Replay::settlements`]: a frame that contradicts one names it.
    #[serde(skip)]
    pub settlements: Vec<(String, String)>,
}

fn one_based<S: serde::Serializer>(n: &usize, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u64(*n as u64 + 1)
}

impl Resume {
    /// What to do, given the replay and whether the board is still homed (it kept its state:
    /// the arm is where the acknowledged lines left it).
    pub fn decide(r: &Replay, plan: &Plan, m: &Machine, homed: bool) -> Result<Self, ResumeError> {
        if r.ending == Ending::Finished {
            return Err(ResumeError::Finished);
        }
        let lines = Lines::new(m);
        let mut ledger = r.ledger.clone();
        let mut notes = Vec::new();
        let mut out = Resume {
            resend: None,
            resend_step: r.next + 1,
            spin_down: r.centrifuge != Centrifuge::Off,
            header: !r.header_done || !homed,
            home: !homed,
            attach_tool: !homed && r.tool_attached,
            detect: true,
            step: r.next,
            line: 0,
            complete: false,
            notes: Vec::new(),
            ledger: r.ledger.clone(),
            rotor_deg: r.rotor_deg,
            spun_from: r.spun_from,
            settlements: r.settlements.clone(),
        };
        if out.spin_down {
            notes.push(format!(
                "the centrifuge may still be on: it is switched off, and the rotor gets {} s to coast to a stop",
                m.centrifuge.spin_down_s
            ));
        }
        if !homed {
            notes
                .push("the board is not homed (it was reset or lost power): it homes again".into());
            if out.attach_tool {
                notes.push(
                    "the tool is attached again at its dock; if it fell off, put it back on the dock first"
                        .into(),
                );
            }
        }
        let Some(step) = plan.steps.get(r.next) else {
            // Every step finished; only the footer is left.
            out.detect = false;
            out.notes = notes;
            return Ok(out);
        };
        let code = codegen::step_commands(
            plan,
            m,
            Options {
                rotor_deg: r.rotor_deg.unwrap_or(0.0),
            },
            r.next,
        )
        .map_err(|e| ResumeError::Codegen {
            why: e.first().map_or_else(String::new, |e| e.message.clone()),
        })?;
        let mut acked = r.acked;
        let is_spin = matches!(step.action, StepAction::Spin { .. });
        // The line in flight: did it run?
        if let Some(l) = r.in_flight.as_deref().filter(|_| r.started) {
            let gripper = *l == lines.grip_close || *l == lines.grip_open;
            if homed && !r.disturbed && !is_spin {
                out.resend = Some(l.to_owned());
                acked += 1;
                if *l == lines.grip_close {
                    ledger.gripper(false);
                } else if *l == lines.grip_open {
                    ledger.gripper(true);
                }
                notes.push(format!(
                    "`{l}` was sent but never acknowledged: it is sent again (every line is absolute)"
                ));
            } else if gripper {
                // The pre-pick opening of a load that has not gripped yet is harmless.
                let harmless = *l == lines.grip_open
                    && ledger
                        .transfer()
                        .is_none_or(|(_, t)| t == Transfer::Approaching);
                if !harmless {
                    let tube = ledger
                        .transfer()
                        .map_or_else(|| "a tube".to_owned(), |(t, _)| t.to_owned());
                    return Err(ResumeError::InDoubt {
                        tube,
                        why: format!(
                            "the gripper line `{l}` was sent but never acknowledged, and {}: the gripper may or may not hold it",
                            if homed { "the arm has moved since" } else { "the board has restarted since" }
                        ),
                    });
                }
            }
        }
        if !homed {
            if let Some(e) = ledger
                .entries()
                .iter()
                .find(|e| matches!(e.at, Where::Gripper { .. }))
            {
                return Err(ResumeError::InDoubt {
                    tube: e.tube.clone(),
                    why: "the board restarted while the gripper held it (it is not homed): the gripper may have let go".into(),
                });
            }
        }
        // Where to carry on.
        let done = code.len();
        let park_before = |k: usize| {
            if k > 0 && matches!(plan.steps[k - 1].action, StepAction::Park) {
                k - 1
            } else {
                k
            }
        };
        if r.respin {
            // The rotor did not turn: the spin before this detect is redone.
            if let Some(k) = plan.steps[..=r.next]
                .iter()
                .rposition(|s| matches!(s.action, StepAction::Spin { .. }))
            {
                out.step = park_before(k);
                out.spun_from = None;
                notes.push(format!(
                    "the rotor did not turn in the spin at line {}: it runs again",
                    plan.steps[k].line
                ));
            }
        } else if !r.started {
            if is_spin {
                out.step = park_before(r.next);
            }
        } else {
            match &step.action {
                StepAction::Detect { .. } => out.detect = false,
                StepAction::Spin { .. } => {
                    let off = code
                        .iter()
                        .position(|l| lines.centrifuge(l) == Some(false))
                        .unwrap_or(done);
                    if acked > off {
                        // It spun and was switched off; the coast is the spin-down above.
                        out.line = done;
                        out.complete = true;
                        out.spin_down = true;
                        notes.push(format!(
                            "the spin at line {} had finished and was coasting to a stop",
                            step.line
                        ));
                    } else {
                        out.step = park_before(r.next);
                        out.spun_from = None;
                        let on = code
                            .iter()
                            .position(|l| lines.centrifuge(l) == Some(true))
                            .unwrap_or(done);
                        if acked > on || r.centrifuge != Centrifuge::Off {
                            notes.push(format!(
                                "the spin at line {} was cut short; it runs again in full, from the park before it",
                                step.line
                            ));
                        }
                    }
                }
                StepAction::Load { .. } | StepAction::Unload { .. } => {
                    let close = code.iter().position(|l| *l == lines.grip_close);
                    let release = close.and_then(|c| {
                        code[c..]
                            .iter()
                            .position(|l| *l == lines.grip_open)
                            .map(|o| c + o)
                    });
                    out.line = match ledger.transfer().map(|(_, t)| t) {
                        Some(Transfer::Holding) => close.map_or(0, |c| c + 1),
                        Some(Transfer::Released) => release.map_or(done, |o| o + 1),
                        _ => 0,
                    };
                    if out.line > 0 {
                        notes.push(format!(
                            "the {} at line {} carries on after its last gripper line; it is not repeated",
                            step.action.kind(),
                            step.line
                        ));
                    }
                }
                StepAction::Pause { .. } | StepAction::Fill { .. } | StepAction::Place { .. }
                    if r.operator_done =>
                {
                    out.line = done;
                    out.complete = true;
                }
                _ => {}
            }
        }
        out.ledger = ledger;
        out.notes = notes;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::compile_bytes;
    use crate::exec::journal::{Backend, DetectRecord, StepRecord};

    fn minimal() -> crate::driver::Compiled {
        let text = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/protocols/minimal.proto"
        ))
        .unwrap();
        compile_bytes(
            "minimal.proto",
            &text,
            crate::syntax::Format::Proto,
            std::path::Path::new(""),
            None,
        )
        .unwrap()
    }

    /// A journal of the header and steps `1..=upto` done, then step `upto+1` with its first
    /// `acked` lines acknowledged and, if `in_flight`, the next one sent.
    fn journal(
        c: &crate::driver::Compiled,
        upto: usize,
        acked: usize,
        in_flight: bool,
    ) -> Vec<Record> {
        let (plan, m) = (&c.plan, &c.machine);
        let backend = Backend::Sim {
            seed: 1,
            conditions: "hard".into(),
            preset: "default".into(),
            realtime: false,
            faults: Vec::new(),
        };
        let run = RunRecord::new(std::path::Path::new("minimal.proto"), plan, None, backend);
        let mut out = vec![Record::Run(run)];
        let sent = |step, l: &String| Record::Sent {
            step,
            gcode: l.clone(),
            t: 0.0,
        };
        let ack = |step, l: &String| Record::Ack {
            step,
            gcode: l.clone(),
            reply: None,
            t: 0.0,
        };
        for l in codegen::header_commands(plan, m).unwrap() {
            out.push(sent(Part::Header, &l));
            out.push(ack(Part::Header, &l));
        }
        for i in 0..=upto.min(plan.steps.len() - 1) {
            let code = codegen::step_commands(plan, m, Options::default(), i).unwrap();
            out.push(Record::Step(StepRecord {
                step: i + 1,
                action: journal::action_tag(&plan.steps[i].action),
                line: plan.steps[i].line,
                lines: code.len(),
                from_line: None,
                t: 0.0,
                detail: Default::default(),
            }));
            let (n, fly) = if i < upto {
                (code.len(), false)
            } else {
                (acked, in_flight)
            };
            for l in &code[..n] {
                out.push(sent(Part::Step(i + 1), l));
                out.push(ack(Part::Step(i + 1), l));
            }
            if fly {
                out.push(sent(Part::Step(i + 1), &code[n]));
            }
            if matches!(plan.steps[i].action, StepAction::Detect { .. }) && i < upto {
                out.push(Record::Detect(DetectRecord {
                    step: Part::Step(i + 1),
                    capture: 0,
                    frame: None,
                    rotor_center_px: None,
                    buckets: None,
                    elapsed_ms: None,
                    rotor_deg: Some(30.0),
                    rejected: None,
                    t: 0.0,
                }));
            }
            if i < upto {
                out.push(Record::Done {
                    step: i + 1,
                    ledger: Vec::new(),
                    t: 0.0,
                });
            }
        }
        out
    }

    /// The records written as a journal and read back, strictly, as `resume` reads them.
    fn replay(c: &crate::driver::Compiled, records: &[Record]) -> Result<Replay, ResumeError> {
        let mut text = String::new();
        for r in records {
            text.push_str(&serde_json::to_string(r).unwrap());
            text.push('\n');
        }
        let read = journal::parse("journal.jsonl", text.as_bytes()).unwrap();
        Replay::from_journal(&c.plan, &c.machine, &read)
    }

    fn step_of(c: &crate::driver::Compiled, kind: &str, nth: usize) -> usize {
        c.plan
            .steps
            .iter()
            .enumerate()
            .filter(|(_, s)| s.action.kind() == kind)
            .nth(nth)
            .unwrap()
            .0
    }

    #[test]
    fn a_load_cut_off_while_holding_carries_on_after_the_grip() {
        let c = minimal();
        let k = step_of(&c, "load", 0);
        // Lines: safe Z, over the slot, open, down, close, grip dwell, lift, …
        let r = replay(&c, &journal(&c, k, 5, false)).unwrap();
        assert_eq!((r.next, r.acked, r.in_flight.as_deref()), (k, 5, None));
        assert!(matches!(
            r.ledger.get("sample").unwrap().at,
            Where::Gripper { .. }
        ));
        let d = Resume::decide(&r, &c.plan, &c.machine, true).unwrap();
        assert_eq!((d.step, d.line, d.resend.as_deref()), (k, 5, None));
        assert!(d.detect && !d.home && !d.spin_down);
        // Not homed: the gripper may have let go.
        assert!(matches!(
            Resume::decide(&r, &c.plan, &c.machine, false),
            Err(ResumeError::InDoubt { .. })
        ));
    }

    #[test]
    fn a_grip_in_flight_is_sent_again_only_if_nothing_moved() {
        let c = minimal();
        let k = step_of(&c, "load", 0);
        let mut j = journal(&c, k, 4, true);
        let r = replay(&c, &j).unwrap();
        assert_eq!(r.in_flight.as_deref(), Some("M280 P0 S20"));
        let d = Resume::decide(&r, &c.plan, &c.machine, true).unwrap();
        assert_eq!(d.resend.as_deref(), Some("M280 P0 S20"));
        assert_eq!(d.line, 5, "carries on after the grip");
        // After a safe stop moved the arm, nobody knows whether it gripped.
        j.push(Record::Sent {
            step: Part::SafeStop,
            gcode: "G1 Z160 F3000".into(),
            t: 0.0,
        });
        j.push(Record::Stop {
            code: Some("labrun::exec::interrupted".into()),
            error: String::new(),
            ledger: Vec::new(),
            t: 0.0,
        });
        let r = replay(&c, &j).unwrap();
        assert!(matches!(
            Resume::decide(&r, &c.plan, &c.machine, true),
            Err(ResumeError::InDoubt { .. })
        ));
    }

    #[test]
    fn a_released_tube_is_never_moved_again() {
        let c = minimal();
        let k = step_of(&c, "unload", 0);
        // …, into the slot, open (index 9) acknowledged.
        let r = replay(&c, &journal(&c, k, 10, false)).unwrap();
        let d = Resume::decide(&r, &c.plan, &c.machine, true).unwrap();
        assert_eq!((d.step, d.line), (k, 10));
        assert_eq!(d.ledger.get("sample").unwrap().at.to_string(), "rack.A1");
    }

    #[test]
    fn a_spin_cut_short_runs_again_from_its_park() {
        let c = minimal();
        let k = step_of(&c, "spin", 0);
        let lines = codegen::step_commands(&c.plan, &c.machine, Options::default(), k).unwrap();
        let on = lines.iter().position(|l| l == "M42 P0 S1").unwrap();
        let off = lines.iter().position(|l| l == "M42 P0 S0").unwrap();
        assert!(off > on + 2, "the spin is held in slices: {lines:?}");
        // M400, the fallback's deadline and the on acknowledged, the first slice in flight;
        // then halfway through the slices.
        for acked in [on + 1, (on + off) / 2] {
            let r = replay(&c, &journal(&c, k, acked, true)).unwrap();
            assert_eq!(r.centrifuge, Centrifuge::MaybeOn);
            // It knows how long the rotor ran: every acknowledged slice.
            let slices = (acked - on - 1) as f64;
            assert!(
                (r.spun_s - 2.0 * slices).abs() < 1e-9,
                "{} after {acked}",
                r.spun_s
            );
            let d = Resume::decide(&r, &c.plan, &c.machine, true).unwrap();
            assert!(d.spin_down && d.resend.is_none());
            assert_eq!((d.step, d.line), (k - 1, 0));
            assert_eq!(c.plan.steps[k - 1].action.kind(), "park");
        }
        // Switched off and coasting: the spin is done; the detect checks that it turned.
        let r = replay(&c, &journal(&c, k, off + 1, true)).unwrap();
        assert_eq!(r.centrifuge, Centrifuge::Coasting);
        let d = Resume::decide(&r, &c.plan, &c.machine, true).unwrap();
        assert!(d.spin_down && d.detect);
        assert_eq!(d.step, k);
        assert_eq!(d.spun_from, Some(30.0));
    }

    #[test]
    fn a_finished_run_is_not_resumed_and_a_changed_plan_is_refused() {
        let c = minimal();
        let mut j = journal(&c, c.plan.steps.len(), 0, false);
        let r = replay(&c, &j).unwrap();
        assert_eq!(r.next, c.plan.steps.len());
        j.push(Record::End {
            steps: 0,
            captures: 0,
            ledger: Vec::new(),
            t: 0.0,
        });
        let r = replay(&c, &j).unwrap();
        assert!(matches!(
            Resume::decide(&r, &c.plan, &c.machine, true),
            Err(ResumeError::Finished)
        ));
        if let Record::Run(run) = &mut j[0] {
            run.steps = 3;
        }
        assert!(matches!(
            replay(&c, &j),
            Err(ResumeError::PlanChanged { .. })
        ));
    }
}
