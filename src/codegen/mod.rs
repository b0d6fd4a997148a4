//! Stage 3: plan to RepRapFirmware 3 G-code. Every line is absolute (G90 only, no relative
//! moves, no counters), so any line is safe to send twice: the serial link relies on this
//! when an `ok` is lost. Every target is checked against the soft limits before it is
//! written, and [`generate`] runs the whole program through the motion guard
//! ([`crate::guard`]), the check
//! a sender makes of each line before it goes to a board. User text (step names, pause
//! messages) passes through [`sanitize_text`], so it can never end a comment or a quoted
//! string. No I/O; never panics.

mod sanitize;

pub use sanitize::sanitize_text;

use miette::Severity;

use crate::guard;
use crate::rrf::OFF_AT_GLOBAL;

use crate::diag::{Code, StageError};
use crate::machine::{Machine, Speed};
use crate::plan::{Plan, PlanStep, SlotRef, StepAction};
use crate::span::Span;
use std::fmt::{self, Write as _};

pub use crate::rrf::MAX_LINE;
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
    /// A generated line the motion guard refuses (a machine file whose park is inside the
    /// keep-out, or a bug in labrun).
    Guard,
}

impl Code for CodegenCode {
    fn name(self) -> &'static str {
        match self {
            CodegenCode::OutOfReach => "labrun::codegen::out_of_reach",
            CodegenCode::LineTooLong => "labrun::codegen::line_too_long",
            CodegenCode::Guard => "labrun::codegen::guard",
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

/// One line of a program: the command (empty for a comment line) and the whole text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Line<'p> {
    pub code: &'p str,
    pub text: &'p str,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LineAt {
    start: usize,
    code_end: usize,
    end: usize,
}

/// The G-code of one plan step: a range of the program's lines.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepCode {
    /// Index into `Plan::steps`.
    pub step: usize,
    lines: std::ops::Range<usize>,
}

/// A generated program: one text, indexed by line and by plan step, so that a sender can
/// transmit one step at a time and a file gets the text as it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Program {
    text: String,
    lines: Vec<LineAt>,
    header: std::ops::Range<usize>,
    steps: Vec<StepCode>,
    footer: std::ops::Range<usize>,
}

impl Program {
    fn line(&self, i: usize) -> Line<'_> {
        let l = self.lines[i];
        Line {
            code: &self.text[l.start..l.code_end],
            text: &self.text[l.start..l.end],
        }
    }

    fn range(&self, r: std::ops::Range<usize>) -> impl Iterator<Item = Line<'_>> {
        r.map(move |i| self.line(i))
    }

    /// Every line, in order.
    pub fn lines(&self) -> impl Iterator<Item = Line<'_>> {
        self.range(0..self.lines.len())
    }

    pub fn header(&self) -> impl Iterator<Item = Line<'_>> {
        self.range(self.header.clone())
    }

    pub fn footer(&self) -> impl Iterator<Item = Line<'_>> {
        self.range(self.footer.clone())
    }

    pub fn steps(&self) -> &[StepCode] {
        &self.steps
    }

    /// The lines of one step.
    pub fn step_lines(&self, s: &StepCode) -> impl Iterator<Item = Line<'_>> {
        self.range(s.lines.clone())
    }

    /// The whole program as text, one line per command, each ending in a newline.
    pub fn text(&self) -> &str {
        &self.text
    }

    pub fn render(&self) -> String {
        self.text.clone()
    }

    /// The command lines only (what a sender transmits), without comment-only lines.
    pub fn commands(&self) -> impl Iterator<Item = &str> {
        self.lines().map(|l| l.code).filter(|c| !c.is_empty())
    }
}

/// Seconds of uptime after which the board's own fallback switches the centrifuge off, for
/// a spin of `total_s` (spin-up included) held in `slices` dwells: past its end, whole
/// seconds (`state.upTime` is whole seconds, so a deadline set at uptime u fires at u +
/// this or later), with a margin for the daemon's poll and for the host's turn between two
/// slices (`HOST_TURN_S` each: the centrifuge stays on while the host reads one slice's
/// reply and sends the next), so that it never cuts a spin the host is still running.
pub fn fallback_after_s(total_s: f64, slices: usize) -> u64 {
    const MARGIN_S: f64 = 2.0;
    // A slow Wi-Fi link takes a few round trips of tens of ms; the wired links measure
    // about 1 ms (`cargo bench --bench link -- slicing`).
    const HOST_TURN_S: f64 = 0.25;
    let s = (total_s.max(0.0) + MARGIN_S + HOST_TURN_S * slices as f64).ceil();
    if s.is_finite() {
        s.min(1e9) as u64
    } else {
        1_000_000_000
    }
}

/// A spin's time held as dwells of at most `slice_s` seconds, so that a host can switch the
/// centrifuge off within one of them: the fewest equal slices, in whole milliseconds, that
/// add up to `total_s` exactly (the first ones a millisecond longer where it does not
/// divide). Nothing for a spin of no time.
///
/// ```
/// use labrun::codegen::spin_slices;
/// assert_eq!(spin_slices(34.0, 2.0), vec![2.0; 17]);
/// assert_eq!(spin_slices(5.0, 2.0), vec![1.667, 1.667, 1.666]);
/// assert_eq!(spin_slices(1.5, 2.0), vec![1.5]);
/// ```
pub fn spin_slices(total_s: f64, slice_s: f64) -> Vec<f64> {
    let total_ms = (total_s * 1000.0).round();
    let slice_ms = (slice_s * 1000.0).round().max(1.0);
    if !(total_ms.is_finite() && total_ms > 0.0 && slice_ms.is_finite()) {
        return Vec::new();
    }
    // At most a day of spin (the planner's limit) in slices of at least 0.1 s: < 10^6.
    let n = (total_ms / slice_ms).ceil().clamp(1.0, 1e6) as u64;
    let total_ms = total_ms as u64;
    let (base, extra) = (total_ms / n, total_ms % n);
    (0..n)
        .map(|i| (base + u64::from(i < extra)) as f64 / 1000.0)
        .collect()
}

/// Generates the program for a plan: every line absolute and inside the soft limits, the
/// whole program checked by the motion guard.
///
/// ```
/// use labrun::codegen::{generate, Options};
/// use labrun::machine::{builtin, load_machine};
/// use labrun::syntax::Format;
///
/// let m = load_machine(builtin("benchtop").unwrap()).unwrap();
/// let text = std::fs::read_to_string("protocols/minimal.proto").unwrap();
/// let c = labrun::compile("minimal.proto", &text, Format::Proto, &m).unwrap();
/// let program = generate(&c.plan, &m, Options::default()).unwrap();
/// assert!(program.commands().any(|l| l.starts_with("M42 ")));
/// assert!(program.commands().all(|l| !l.starts_with("G91")));
/// ```
pub fn generate(plan: &Plan, m: &Machine, opts: Options) -> Result<Program, Vec<CodegenError>> {
    let mut g = Gen {
        m,
        opts,
        text: String::with_capacity(plan.steps.len() * 400 + 1024),
        lines: Vec::with_capacity(plan.steps.len() * 10 + 16),
        errors: Vec::new(),
        span: Span::default(),
        z_at: None,
    };
    g.header(plan);
    let header = 0..g.lines.len();
    let total = plan.steps.len();
    let mut steps = Vec::with_capacity(total);
    for (i, step) in plan.steps.iter().enumerate() {
        g.span = step.span;
        g.z_at = None;
        let first = g.lines.len();
        g.step(plan, i, total, step);
        steps.push(StepCode {
            step: i,
            lines: first..g.lines.len(),
        });
    }
    let first = g.lines.len();
    g.footer();
    let footer = first..g.lines.len();
    if !g.errors.is_empty() {
        return Err(g.errors);
    }
    let program = Program {
        text: g.text,
        lines: g.lines,
        header,
        steps,
        footer,
    };
    guard_program(&program, plan, m).map_err(|e| vec![e])?;
    Ok(program)
}

/// Runs a whole program through the motion guard, as a sender would line by line: a refusal
/// is reported at the plan step whose line it is.
fn guard_program(p: &Program, plan: &Plan, m: &Machine) -> Result<(), CodegenError> {
    let mut guard = guard::Guard::new(m);
    let steps = p.steps.iter().map(|s| {
        let span = plan.steps.get(s.step).map(|st| st.span).unwrap_or_default();
        (span, s.lines.clone())
    });
    let parts = std::iter::once((Span::default(), p.header.clone()))
        .chain(steps)
        .chain(std::iter::once((Span::default(), p.footer.clone())));
    for (span, lines) in parts {
        for line in p.range(lines) {
            if let Err(e) = guard.check(line.code) {
                let mut err = CodegenError::new(
                    CodegenCode::Guard,
                    span,
                    format!(
                        "the motion guard refuses the G-code `{}` written for this step ({}): {}",
                        line.code,
                        crate::diag::Code::name(e.code),
                        e.message
                    ),
                )
                .label("this step");
                err.help = Some(match e.help {
                    Some(h) => format!("{h}; check the machine file (a bug in labrun otherwise)"),
                    None => "check the machine file (a bug in labrun otherwise)".into(),
                });
                return Err(err);
            }
        }
    }
    Ok(())
}

/// The command lines of one plan step, generated for the rotor angle in `opts` (a live run
/// generates each step with the angle vision last saw).
pub fn step_commands(
    plan: &Plan,
    m: &Machine,
    opts: Options,
    i: usize,
) -> Result<Vec<String>, Vec<CodegenError>> {
    let Some(step) = plan.steps.get(i) else {
        return Ok(Vec::new());
    };
    commands(m, opts, step.span, |g| {
        g.step(plan, i, plan.steps.len(), step)
    })
}

/// The header's command lines (units, absolute mode, ports), sent once before the steps.
pub fn header_commands(plan: &Plan, m: &Machine) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| g.header(plan))
}

/// The footer's command lines (finish motion, centrifuge off), sent once after the steps.
pub fn footer_commands(m: &Machine) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| g.footer())
}

/// What the executor sends when a run stops early: the centrifuge off first, then up to safe
/// Z (out of the rotor and the racks, whatever the gripper holds), then a wait for motion to
/// stop. Each line is absolute, so it is safe whatever the machine was doing.
pub fn safe_stop_commands(m: &Machine) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| g.safe_stop())
}

/// The centrifuge off, then a wait for the rotor to coast to a stop: what a resumed run
/// sends first when the journal says the centrifuge may have been left on.
pub fn spin_down_commands(m: &Machine) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| {
        g.emit(
            format_args!("M42 P{} S0", g.m.ports.centrifuge_power.port),
            "centrifuge off",
        );
        g.emit(
            format_args!("G4 S{}", Num(g.m.centrifuge.spin_down_s)),
            "let the rotor coast to a stop",
        );
    })
}

/// The camera to its capture pose, as a detect step moves it (a resumed run's fresh detect).
pub fn detect_commands(m: &Machine) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| g.detect())
}

/// Moves the camera `dx`, `dy` mm off its capture pose, at capture height (above everything
/// on the bench), and lets it settle: another viewpoint when a frame was not good enough.
pub fn recapture_commands(m: &Machine, dx: f64, dy: f64) -> Result<Vec<String>, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| {
        g.recapture(dx, dy)
    })
}

/// The line that opens (`true`) or closes the gripper, as the steps send it.
pub fn gripper_command(m: &Machine, open: bool) -> Result<String, Vec<CodegenError>> {
    commands(m, Options::default(), Span::default(), |g| g.gripper(open))
        .map(|mut lines| lines.pop().unwrap_or_default())
}

/// Runs one part of the generator alone and returns its command lines.
fn commands(
    m: &Machine,
    opts: Options,
    span: Span,
    part: impl FnOnce(&mut Gen<'_>),
) -> Result<Vec<String>, Vec<CodegenError>> {
    let mut g = Gen {
        m,
        opts,
        text: String::with_capacity(1024),
        lines: Vec::with_capacity(24),
        errors: Vec::new(),
        span,
        z_at: None,
    };
    part(&mut g);
    if !g.errors.is_empty() {
        return Err(g.errors);
    }
    Ok(g.lines
        .iter()
        .filter(|l| l.code_end > l.start)
        .map(|l| g.text[l.start..l.code_end].to_owned())
        .collect())
}

/// A number as G-code writes it: at most 3 decimals, no trailing zeros, no allocation.
struct Num(f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        crate::units::write_trimmed(f, self.0)
    }
}

struct Gen<'a> {
    m: &'a Machine,
    opts: Options,
    text: String,
    lines: Vec<LineAt>,
    errors: Vec<CodegenError>,
    span: Span,
    /// The Z the last move went to in this step, to skip repeated rises to safe Z.
    z_at: Option<f64>,
}

impl Gen<'_> {
    /// Writes one line straight into the program text.
    fn emit(&mut self, code: fmt::Arguments<'_>, comment: &str) {
        let start = self.text.len();
        let _ = self.text.write_fmt(code);
        let code_end = self.text.len();
        if !comment.is_empty() {
            self.text
                .push_str(if code_end == start { "; " } else { " ; " });
            self.text.push_str(comment);
        }
        let end = self.text.len();
        if end - start > MAX_LINE {
            self.text.truncate(start);
            let e = CodegenError::new(
                CodegenCode::LineTooLong,
                self.span,
                format!(
                    "a G-code line of {} characters; the firmware takes at most {MAX_LINE}",
                    end - start
                ),
            )
            .label("from this step")
            .help("shorten the step name or message");
            self.errors.push(e);
            return;
        }
        self.text.push('\n');
        self.lines.push(LineAt {
            start,
            code_end,
            end,
        });
    }

    fn comment(&mut self, text: &str) {
        self.emit(format_args!(""), text);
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
                Num(v),
                range.min,
                range.max
            ),
        )
        .label("this step")
        .help(format!(
            "at a rotor angle of {}°, a target falls outside the gantry; check the machine file",
            Num(self.opts.rotor_deg)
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
            self.emit(
                format_args!("G1 Z{} F{}", Num(z), Num(self.m.gantry.feed.z)),
                comment,
            );
        }
    }

    /// Rise to safe Z, then move in X/Y.
    fn travel(&mut self, x: f64, y: f64, comment: &str) {
        self.z(self.m.gantry.safe_z, "safe Z");
        let (x_ok, y_ok) = (self.reach("X", x), self.reach("Y", y));
        if x_ok && y_ok {
            self.emit(
                format_args!("G1 X{} Y{} F{}", Num(x), Num(y), Num(self.m.gantry.feed.xy)),
                comment,
            );
        }
    }

    /// Rise to safe Z, then move in X/Y while rising on to `z` (at or above safe Z).
    fn travel_rising(&mut self, x: f64, y: f64, z: f64, comment: &str) {
        self.z(self.m.gantry.safe_z, "safe Z");
        let ok = [self.reach("X", x), self.reach("Y", y), self.reach("Z", z)];
        if ok.iter().all(|&ok| ok) {
            self.z_at = Some(z);
            self.emit(
                format_args!(
                    "G1 X{} Y{} Z{} F{}",
                    Num(x),
                    Num(y),
                    Num(z),
                    Num(self.m.gantry.feed.xy)
                ),
                comment,
            );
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
            format_args!("M280 P{} S{}", self.m.ports.gripper_servo.servo, Num(deg)),
            what,
        );
    }

    fn settle(&mut self, ms: u32, what: &str) {
        self.emit(format_args!("G4 P{ms}"), what);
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
            Num(self.opts.rotor_deg)
        ));
        self.comment("every line is absolute: safe to send twice");
        self.emit(format_args!("G21"), "units: millimetres");
        self.emit(format_args!("G90"), "absolute positioning");
        self.emit(
            format_args!("M564 S1 H1"),
            "keep moves inside the axis limits, refuse moves before homing",
        );
        let power = &p.centrifuge_power;
        match power.pwm_hz {
            Some(hz) => self.emit(
                format_args!("M950 P{} C\"{}\" Q{hz}", power.port, power.pin),
                "centrifuge power (PWM)",
            ),
            None => self.emit(
                format_args!("M950 P{} C\"{}\"", power.port, power.pin),
                "centrifuge power",
            ),
        }
        self.emit(
            format_args!("M950 P{} C\"{}\"", p.tool_magnet.port, p.tool_magnet.pin),
            "tool electromagnet",
        );
        self.emit(
            format_args!(
                "M950 S{} C\"{}\"",
                p.gripper_servo.servo, p.gripper_servo.pin
            ),
            "gripper servo",
        );
        self.emit(format_args!("M42 P{} S0", power.port), "centrifuge off");
        self.emit(
            format_args!("set global.{OFF_AT_GLOBAL} = 0"),
            "no spin deadline (config.g declares it; daemon.g acts on it)",
        );
    }

    fn footer(&mut self) {
        self.comment("end of protocol");
        self.emit(format_args!("M400"), "wait for motion to finish");
        self.emit(
            format_args!("M42 P{} S0", self.m.ports.centrifuge_power.port),
            "centrifuge off",
        );
    }

    /// The camera to its capture pose, settled, for the host to capture a frame.
    fn detect(&mut self) {
        let m = self.m;
        let [x, y, z] = m.capture_pose();
        if z >= m.gantry.safe_z {
            // Climbing from safe Z to capture height while travelling never goes below safe
            // Z, so both happen in one move.
            self.travel_rising(x, y, z, "camera over the rotor axis, up to capture height");
        } else {
            self.travel(x, y, "camera over the rotor axis");
            self.z(z, "capture height");
        }
        self.emit(format_args!("M400"), "wait for motion to stop");
        self.settle(m.camera.settle_ms, "let vibrations die down");
        self.comment("the host captures a frame here and finds the buckets");
    }

    fn recapture(&mut self, dx: f64, dy: f64) {
        let [x, y, _] = self.m.capture_pose();
        let (x, y) = (x + dx, y + dy);
        let (x_ok, y_ok) = (self.reach("X", x), self.reach("Y", y));
        if x_ok && y_ok {
            self.emit(
                format_args!("G1 X{} Y{} F{}", Num(x), Num(y), Num(self.m.gantry.feed.xy)),
                "camera to another viewpoint",
            );
        }
        self.emit(format_args!("M400"), "wait for motion to stop");
        self.settle(self.m.camera.settle_ms, "let vibrations die down");
    }

    fn safe_stop(&mut self) {
        self.comment("safe stop");
        self.emit(
            format_args!("M42 P{} S0", self.m.ports.centrifuge_power.port),
            "centrifuge off",
        );
        self.z(self.m.gantry.safe_z, "up to safe Z");
        self.emit(format_args!("M400"), "wait for motion to stop");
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
                self.emit(format_args!("G28"), "home all axes");
                self.z_at = None;
                self.z(safe, "safe Z");
                if self.reach("A", m.tool.a_vertical_deg) {
                    self.emit(
                        format_args!(
                            "G1 A{} F{}",
                            Num(m.tool.a_vertical_deg),
                            Num(m.gantry.feed.a)
                        ),
                        "end-effector vertical",
                    );
                }
            }
            StepAction::AttachTool => {
                let d = m.tool.dock;
                self.travel(d[0], d[1], "over the tool dock");
                self.z(d[2], "onto the tool");
                self.emit(
                    format_args!("M42 P{} S1", m.ports.tool_magnet.port),
                    "magnet on",
                );
                self.settle(m.tool.settle_ms, "let the magnet take hold");
                self.z(safe, "lift the tool");
            }
            StepAction::Detect { .. } => self.detect(),
            StepAction::Park => {
                self.travel(
                    m.gantry.park[0],
                    m.gantry.park[1],
                    "park clear of the rotor",
                );
                self.emit(format_args!("M400"), "wait for motion to stop");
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
                    Speed::FixedRpm(_) => 1.0,
                    Speed::VariableRpm { max, .. } => (rpm.0 / max).clamp(0.0, 1.0),
                };
                self.emit(
                    format_args!("M400"),
                    "the gantry is parked: wait for it to stop",
                );
                let total = c.spin_up_s + duration_s.0;
                let slices = spin_slices(total, c.spin_slice_s);
                self.emit(
                    format_args!(
                        "set global.{OFF_AT_GLOBAL} = state.upTime + {}",
                        fallback_after_s(total, slices.len())
                    ),
                    "should the host go, the board's daemon.g switches it off then",
                );
                self.emit(
                    format_args!("M42 P{port} S{}", Num(duty)),
                    &format!("centrifuge on, {} rpm", Num(rpm.0.round())),
                );
                let n = slices.len();
                for (i, s) in slices.into_iter().enumerate() {
                    let what = if i == 0 {
                        format!(
                            "spin up {} s, then spin {}: slice 1 of {n}",
                            Num(c.spin_up_s),
                            duration_s.human()
                        )
                    } else {
                        format!("slice {} of {n}", i + 1)
                    };
                    self.emit(format_args!("G4 S{}", Num(s)), &what);
                }
                self.emit(format_args!("M42 P{port} S0"), "centrifuge off");
                self.emit(
                    format_args!("G4 S{}", Num(c.spin_down_s)),
                    "let the rotor coast to a stop",
                );
            }
            StepAction::Wait { duration_s } => {
                self.emit(format_args!("M400"), "finish motion");
                self.emit(
                    format_args!("G4 S{}", Num(duration_s.0)),
                    &format!("wait {}", duration_s.human()),
                );
            }
            StepAction::Pause { message } => {
                self.emit(format_args!("M400"), "finish motion");
                // S1 T0: a box with a Close button that stays until it is closed, and that
                // holds no channel. labrun waits for its operator itself, and closes the box
                // (M292) when the operator answers at its side. A blocking S2 would stack a
                // machine state on the channel until an M292 for its box, and over USB RRF
                // makes no box for an M292 to close (RepRap::SendAlert), so every pause
                // would leave one behind until the stack overflows.
                self.emit(
                    format_args!(
                        "M291 P\"{}\" R\"labrun: operator\" S1 T0",
                        sanitize_text(message, MAX_MESSAGE)
                    ),
                    "show the operator's prompt, and wait for the operator",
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
