//! Stage 3: plan to RepRapFirmware 3 G-code. Every line is absolute (G90 only, no relative
//! moves, no counters), so any line is safe to send twice: the serial link relies on this
//! when an `ok` is lost. Every target is checked against the soft limits before it is
//! written. User text (step names, pause messages) passes through [`sanitize_text`], so it
//! can never end a comment or a quoted string. No I/O; never panics.

mod sanitize;

pub use sanitize::sanitize_text;

use miette::Severity;

use crate::diag::{Code, StageError};
use crate::machine::{Machine, Speed};
use crate::plan::{Plan, PlanStep, SlotRef, StepAction};
use crate::span::Span;
use crate::units::trim;

/// RepRapFirmware refuses longer commands.
pub const MAX_LINE: usize = 255;
/// Longest user text kept in a comment.
const MAX_TEXT: usize = 120;
/// Longest operator message kept in an `M291` (the line must stay under [`MAX_LINE`]).
pub const MAX_MESSAGE: usize = 160;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CodegenCode {
    /// A move target outside the soft limits (at the rotor angle used).
    OutOfReach,
    /// A line longer than the firmware accepts.
    LineTooLong,
}

impl Code for CodegenCode {
    fn name(self) -> &'static str {
        match self {
            CodegenCode::OutOfReach => "labrun::codegen::out_of_reach",
            CodegenCode::LineTooLong => "labrun::codegen::line_too_long",
        }
    }
    fn severity(self) -> Severity {
        Severity::Error
    }
}

pub type CodegenError = StageError<CodegenCode>;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Where the rotor is taken to stand, degrees. A dry run has no vision, so it uses the
    /// nominal angle; a live run asks vision and generates each step with what it saw.
    pub rotor_deg: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { rotor_deg: 0.0 }
    }
}

/// One line: a command (possibly empty) and a comment (possibly empty).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Line {
    pub code: String,
    pub comment: String,
}

impl Line {
    fn text(&self) -> String {
        match (self.code.is_empty(), self.comment.is_empty()) {
            (false, false) => format!("{} ; {}", self.code, self.comment),
            (false, true) => self.code.clone(),
            (true, _) => format!("; {}", self.comment),
        }
    }
}

/// The G-code of one plan step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepCode {
    /// Index into `Plan::steps`.
    pub step: usize,
    pub lines: Vec<Line>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Program {
    pub header: Vec<Line>,
    pub steps: Vec<StepCode>,
    pub footer: Vec<Line>,
}

impl Program {
    /// The whole program as text, one line per command.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let all = self
            .header
            .iter()
            .chain(self.steps.iter().flat_map(|s| &s.lines))
            .chain(&self.footer);
        for l in all {
            out.push_str(&l.text());
            out.push('\n');
        }
        out
    }

    /// The command lines only (what a sender transmits), without comment-only lines.
    pub fn commands(&self) -> impl Iterator<Item = &str> {
        self.header
            .iter()
            .chain(self.steps.iter().flat_map(|s| &s.lines))
            .chain(&self.footer)
            .filter(|l| !l.code.is_empty())
            .map(|l| l.code.as_str())
    }
}

/// Generates the program for a plan.
pub fn generate(plan: &Plan, m: &Machine, opts: Options) -> Result<Program, Vec<CodegenError>> {
    let mut g = Gen {
        m,
        opts,
        lines: Vec::new(),
        errors: Vec::new(),
        span: Span::default(),
        z_at: None,
    };
    g.header(plan);
    let header = std::mem::take(&mut g.lines);
    let total = plan.steps.len();
    let mut steps = Vec::with_capacity(total);
    for (i, step) in plan.steps.iter().enumerate() {
        g.span = step.span;
        g.z_at = None;
        g.step(plan, i, total, step);
        steps.push(StepCode {
            step: i,
            lines: std::mem::take(&mut g.lines),
        });
    }
    g.footer();
    let footer = std::mem::take(&mut g.lines);
    if g.errors.is_empty() {
        Ok(Program {
            header,
            steps,
            footer,
        })
    } else {
        Err(g.errors)
    }
}

struct Gen<'a> {
    m: &'a Machine,
    opts: Options,
    lines: Vec<Line>,
    errors: Vec<CodegenError>,
    span: Span,
    /// The Z the last move went to in this step, to skip repeated rises to safe Z.
    z_at: Option<f64>,
}

impl Gen<'_> {
    fn emit(&mut self, code: String, comment: &str) {
        let line = Line {
            code,
            comment: comment.to_owned(),
        };
        if line.text().len() > MAX_LINE {
            let e = CodegenError::new(
                CodegenCode::LineTooLong,
                self.span,
                format!(
                    "a G-code line of {} characters; the firmware takes at most {MAX_LINE}",
                    line.text().len()
                ),
            )
            .label("from this step")
            .help("shorten the step name or message");
            self.errors.push(e);
            return;
        }
        self.lines.push(line);
    }

    fn comment(&mut self, text: &str) {
        self.emit(String::new(), text);
    }

    fn reach(&mut self, axis: &str, v: f64) -> bool {
        let a = &self.m.gantry.axes;
        let range = match axis {
            "X" => a.x,
            "Y" => a.y,
            "Z" => a.z,
            _ => a.a,
        };
        if range.contains(v) && v.is_finite() {
            return true;
        }
        let e = CodegenError::new(
            CodegenCode::OutOfReach,
            self.span,
            format!(
                "this step would move {axis} to {}, outside its limits {}..{}",
                trim(v),
                range.min,
                range.max
            ),
        )
        .label("this step")
        .help(format!(
            "at a rotor angle of {}°, a target falls outside the gantry; check the machine file",
            trim(self.opts.rotor_deg)
        ));
        self.errors.push(e);
        false
    }

    fn z(&mut self, z: f64, comment: &str) {
        if self.z_at == Some(z) {
            return;
        }
        if self.reach("Z", z) {
            self.z_at = Some(z);
            let f = trim(self.m.gantry.feed.z);
            self.emit(format!("G1 Z{} F{f}", trim(z)), comment);
        }
    }

    /// Rise to safe Z, then move in X/Y.
    fn travel(&mut self, x: f64, y: f64, comment: &str) {
        self.z(self.m.gantry.safe_z, "safe Z");
        if self.reach("X", x) & self.reach("Y", y) {
            let f = trim(self.m.gantry.feed.xy);
            self.emit(format!("G1 X{} Y{} F{f}", trim(x), trim(y)), comment);
        }
    }

    fn gripper(&mut self, open: bool) {
        let t = &self.m.tool;
        let (deg, what) = if open {
            (t.gripper_open_deg, "open gripper")
        } else {
            (t.gripper_closed_deg, "close gripper")
        };
        self.emit(
            format!("M280 P{} S{}", self.m.ports.gripper_servo.servo, trim(deg)),
            what,
        );
    }

    fn settle(&mut self, ms: u32, what: &str) {
        self.emit(format!("G4 P{ms}"), what);
    }

    fn header(&mut self, plan: &Plan) {
        let m = self.m;
        let p = &m.ports;
        self.comment(&format!(
            "labrun {} G-code preview (dry run)",
            env!("CARGO_PKG_VERSION")
        ));
        self.comment(&format!(
            "protocol: {}",
            sanitize_text(&plan.protocol, MAX_TEXT)
        ));
        self.comment(&format!(
            "machine: {} ({})",
            sanitize_text(&m.name, MAX_TEXT),
            sanitize_text(&m.centrifuge.model, MAX_TEXT)
        ));
        self.comment(&format!(
            "no vision in a dry run: the rotor is taken to stand at {} deg; a live run moves to the buckets vision finds",
            trim(self.opts.rotor_deg)
        ));
        self.comment("every line is absolute: safe to send twice");
        self.emit("G21".into(), "units: millimetres");
        self.emit("G90".into(), "absolute positioning");
        self.emit(
            "M564 S1 H1".into(),
            "keep moves inside the axis limits, refuse moves before homing",
        );
        let q = p
            .centrifuge_power
            .pwm_hz
            .map(|hz| format!(" Q{hz}"))
            .unwrap_or_default();
        self.emit(
            format!(
                "M950 P{} C\"{}\"{q}",
                p.centrifuge_power.port, p.centrifuge_power.pin
            ),
            "centrifuge power",
        );
        self.emit(
            format!("M950 P{} C\"{}\"", p.tool_magnet.port, p.tool_magnet.pin),
            "tool electromagnet",
        );
        self.emit(
            format!(
                "M950 S{} C\"{}\"",
                p.gripper_servo.servo, p.gripper_servo.pin
            ),
            "gripper servo",
        );
        self.emit(
            format!("M42 P{} S0", p.centrifuge_power.port),
            "centrifuge off",
        );
    }

    fn footer(&mut self) {
        self.comment("end of protocol");
        self.emit("M400".into(), "wait for motion to finish");
        self.emit(
            format!("M42 P{} S0", self.m.ports.centrifuge_power.port),
            "centrifuge off",
        );
    }

    fn slot_xy(&self, s: &SlotRef) -> Option<(f64, f64, f64, f64)> {
        let rack = self.m.rack(&s.rack)?;
        let p = rack.slot_xy(s.row, s.col);
        Some((p.x, p.y, rack.pick_z, rack.place_z))
    }

    fn step(&mut self, plan: &Plan, i: usize, total: usize, step: &PlanStep) {
        let block = step
            .block
            .and_then(|b| plan.blocks.get(b))
            .map(|b| format!(" [{}]", sanitize_text(&b.name, 60)))
            .unwrap_or_default();
        let what = sanitize_text(&step.action.to_string(), MAX_TEXT);
        let head = match step.added {
            Some(reason) => format!(
                "step {}/{total}{block} added: {what}, because {reason} (line {})",
                i + 1,
                step.line
            ),
            None => format!("step {}/{total}{block} {what} (line {})", i + 1, step.line),
        };
        self.comment(&head);
        let m = self.m;
        let safe = m.gantry.safe_z;
        let c = &m.centrifuge;
        match &step.action {
            StepAction::Home => {
                self.emit("G28".into(), "home all axes");
                self.z_at = None;
                self.z(safe, "safe Z");
                if self.reach("A", m.tool.a_vertical_deg) {
                    self.emit(
                        format!(
                            "G1 A{} F{}",
                            trim(m.tool.a_vertical_deg),
                            trim(m.gantry.feed.a)
                        ),
                        "end-effector vertical",
                    );
                }
            }
            StepAction::AttachTool => {
                let d = m.tool.dock;
                self.travel(d[0], d[1], "over the tool dock");
                self.z(d[2], "onto the tool");
                self.emit(format!("M42 P{} S1", m.ports.tool_magnet.port), "magnet on");
                self.settle(m.tool.settle_ms, "let the magnet take hold");
                self.z(safe, "lift the tool");
            }
            StepAction::Detect { .. } => {
                let [x, y, z] = m.capture_pose();
                self.travel(x, y, "camera over the rotor axis");
                self.z(z, "capture height");
                self.emit("M400".into(), "wait for motion to stop");
                self.settle(m.camera.settle_ms, "let vibrations die down");
                self.comment("the host captures a frame here and finds the buckets");
            }
            StepAction::Park => {
                self.travel(
                    m.gantry.park[0],
                    m.gantry.park[1],
                    "park clear of the rotor",
                );
                self.emit("M400".into(), "wait for motion to stop");
            }
            StepAction::Load { from, bucket, .. } => {
                if let Some((x, y, pick_z, _)) = self.slot_xy(from) {
                    self.travel(x, y, &format!("over {from}"));
                    self.gripper(true);
                    self.z(pick_z, "down to the tube");
                    self.gripper(false);
                    self.settle(m.tool.settle_ms, "grip");
                    self.z(safe, "lift the tube");
                }
                let b = m.bucket_xy(bucket.0, self.opts.rotor_deg);
                self.travel(b.x, b.y, &format!("over bucket {}", bucket.0 + 1));
                self.z(c.place_z, "into the bucket");
                self.gripper(true);
                self.settle(m.tool.settle_ms, "release");
                self.z(safe, "clear of the bucket");
            }
            StepAction::Unload { bucket, to, .. } => {
                let b = m.bucket_xy(bucket.0, self.opts.rotor_deg);
                self.travel(b.x, b.y, &format!("over bucket {}", bucket.0 + 1));
                self.gripper(true);
                self.z(c.pick_z, "down to the tube");
                self.gripper(false);
                self.settle(m.tool.settle_ms, "grip");
                self.z(safe, "lift the tube out");
                if let Some((x, y, _, place_z)) = self.slot_xy(to) {
                    self.travel(x, y, &format!("over {to}"));
                    self.z(place_z, "into the slot");
                    self.gripper(true);
                    self.settle(m.tool.settle_ms, "release");
                    self.z(safe, "clear of the rack");
                }
            }
            StepAction::Spin {
                rpm, duration_s, ..
            } => {
                let port = m.ports.centrifuge_power.port;
                let duty = match c.speed {
                    Speed::FixedRpm(_) => "1".to_owned(),
                    Speed::VariableRpm { max, .. } => trim((rpm.0 / max).clamp(0.0, 1.0)),
                };
                self.emit("M400".into(), "the gantry is parked: wait for it to stop");
                self.emit(
                    format!("M42 P{port} S{duty}"),
                    &format!("centrifuge on, {} rpm", trim(rpm.0.round())),
                );
                self.emit(
                    format!("G4 S{}", trim(c.spin_up_s + duration_s.0)),
                    &format!(
                        "spin up {} s, then spin {}",
                        trim(c.spin_up_s),
                        duration_s.human()
                    ),
                );
                self.emit(format!("M42 P{port} S0"), "centrifuge off");
                self.emit(
                    format!("G4 S{}", trim(c.spin_down_s)),
                    "let the rotor coast to a stop",
                );
            }
            StepAction::Wait { duration_s } => {
                self.emit("M400".into(), "finish motion");
                self.emit(
                    format!("G4 S{}", trim(duration_s.0)),
                    &format!("wait {}", duration_s.human()),
                );
            }
            StepAction::Pause { message } => {
                self.emit("M400".into(), "finish motion");
                self.emit(
                    format!(
                        "M291 P\"{}\" R\"labrun: operator\" S2",
                        sanitize_text(message, MAX_MESSAGE)
                    ),
                    "wait for the operator",
                );
            }
            StepAction::Fill { tube, volume_ul } => {
                self.comment(&sanitize_text(
                    &format!("operator: {tube} now holds {volume_ul}"),
                    MAX_TEXT,
                ));
            }
            StepAction::Place { tube, at } => {
                self.comment(&sanitize_text(
                    &format!("operator: {tube} is now at {at}"),
                    MAX_TEXT,
                ));
            }
        }
    }
}
