//! The motion guard: an independent check of every G-code line before it goes to the board.
//!
//! Codegen keeps its own targets inside the soft limits and never moves while the rotor
//! turns; the guard checks the lines actually sent, whoever wrote them (codegen, the executor,
//! or any file streamed by `labrun send`), against a model of the machine that it updates as
//! if each accepted line ran:
//!
//! - **Position.** The commanded position of X, Y, Z and A, each known or unknown. `G0`/`G1`
//!   set the axes they name; `G28` puts the axes it homes (all when it names none) at
//!   [`Machine::home_position`], where the simulated firmware homes them. Every axis is
//!   unknown at first, and again after `M112`, `M999`, `M18`/`M84` and
//!   [`Guard::assume_spinning_down`]; [`Guard::set_position`] makes X, Y and Z known (from an
//!   `M114`).
//! - **Soft limits.** Every move's target, with the current position for the axes it does
//!   not name, must lie inside `gantry.axes` (`labrun::guard::soft_limit`).
//! - **Absolute moves only.** `G91`, `M83` and `G92` are refused (`labrun::guard::relative`):
//!   labrun only sends absolute lines, and a file that changes how coordinates are read
//!   cannot be checked. So is `G20` (inches).
//! - **The rotor.** The centrifuge's power port (`M42 P<centrifuge_power.port> S…`, on when
//!   S > 0) is [`Rotor::Spinning`]; switching it off starts [`Rotor::SpinningDown`], which
//!   ends once the G-code has dwelt (`G4 S…`/`G4 P…`) at least `centrifuge.spin_down_s` in
//!   total since the off. Only G4 counts: moves, `M400` and operator waits are not counted,
//!   which keeps the keep-out in force for at least the spin-down, never less. An off while
//!   spinning down starts the count again (after a restart the board may still have been
//!   powering the rotor). `M950` re-creating the centrifuge's port, `M112` and `M999` switch
//!   it off too.
//! - **A spin the host can stop, and the board can end alone.** The centrifuge goes on only
//!   after labrun's deadline line (`set global.labrun_off_at = state.upTime + N`) has armed
//!   the board's own off, N s from then (`labrun::guard::off_deadline`); the off disarms it,
//!   so every spin arms its own. While the centrifuge is on, no dwell is longer than
//!   `centrifuge.spin_slice_s` (`labrun::guard::long_dwell`), so a stop acts within a slice,
//!   and the dwells since the on stay at least 1 s short of N (the board's `state.upTime`
//!   counts whole seconds), so the deadline never cuts a spin short. Only G4 is counted.
//! - **The keep-out.** A vertical cylinder of [`Machine::keep_out_radius`] over the rotor
//!   axis, from the deck to the top of travel. While the rotor spins or spins down, a move
//!   whose straight-line path (in X/Y) takes the tool point or the camera (at its offset,
//!   [`Machine::keep_out`]) inside it is refused (`labrun::guard::keep_out`), and so is
//!   homing X or Y (the homing moves' path is the firmware's). Switching the centrifuge on
//!   with either of them inside it is refused too.
//!   Where the check needs a position the guard does not know, the line is refused
//!   (`labrun::guard::unknown_position`).
//! - **Only what it understands.** A line is read as RRF reads it: a `;` comment, an
//!   `N…` line number and a `*` checksum (a wrong one is refused: the board would drop the
//!   line), then one G or M command and its parameters, spaced or not. Commands the model does
//!   not cover — arcs, probing, macros (`M98`), tool changes, workplace offsets, expressions
//!   in braces, a second command on the line — are refused (`labrun::guard::unsupported`),
//!   since the guard cannot tell whether they move the arm or power the centrifuge; so is a
//!   line it cannot read (`labrun::guard::unreadable`).
//!
//! A refused line leaves the model as it was. Spans in a [`GuardError`] are byte ranges of the
//! line given to [`Guard::check`]; shift them to where the line sits in its file. No I/O;
//! never panics.

use miette::Severity;

use crate::diag::{Code, StageError};
use crate::machine::{KeepOut, Machine, Range};
use crate::rrf::{checksum, gcode, OFF_AT_GLOBAL};
use crate::span::Span;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuardCode {
    /// A move target outside the gantry's soft limits.
    SoftLimit,
    /// A move into the keep-out volume, or the centrifuge switched on with the arm inside it.
    KeepOut,
    /// A line that makes coordinates relative or redefines them (G91, M83, G92).
    Relative,
    /// A check that needs a position the guard does not know.
    UnknownPosition,
    /// A command the guard does not model, so cannot check.
    Unsupported,
    /// A line the guard cannot read: bad number, bad checksum, unterminated string.
    Unreadable,
    /// The centrifuge switched on with no deadline armed for the board's own off, or a
    /// dwell that runs past it.
    OffDeadline,
    /// A dwell longer than `centrifuge.spin_slice_s` while the centrifuge is on.
    LongDwell,
}

impl Code for GuardCode {
    fn name(self) -> &'static str {
        match self {
            GuardCode::SoftLimit => "labrun::guard::soft_limit",
            GuardCode::KeepOut => "labrun::guard::keep_out",
            GuardCode::Relative => "labrun::guard::relative",
            GuardCode::UnknownPosition => "labrun::guard::unknown_position",
            GuardCode::Unsupported => "labrun::guard::unsupported",
            GuardCode::Unreadable => "labrun::guard::unreadable",
            GuardCode::OffDeadline => "labrun::guard::off_deadline",
            GuardCode::LongDwell => "labrun::guard::long_dwell",
        }
    }
    fn severity(self) -> Severity {
        Severity::Error
    }
}

/// A refused line: its code, a message, the span of the offending part of the line, help.
pub type GuardError = StageError<GuardCode>;

/// Dwell counted as the whole spin-down when it falls short by no more than this: labrun
/// writes G-code numbers to the millisecond, as G4 P counts.
pub const DWELL_TOLERANCE_S: f64 = 0.001;
/// RRF's longest dwell (an int32 of milliseconds); it refuses a longer G4.
const MAX_DWELL_S: f64 = 2_147_483.0;
/// The axes, in the order of every position here.
const AXES: [char; 4] = ['X', 'Y', 'Z', 'A'];

/// The rotor as the guard models it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rotor {
    /// At rest: the keep-out is not in force.
    Still,
    /// Powered.
    Spinning,
    /// Switched off, and the G-code has dwelt `dwelt_s` since, less than `spin_down_s`.
    SpinningDown { dwelt_s: f64 },
}

/// The motion guard for one machine. See the module documentation.
#[derive(Debug, Clone)]
pub struct Guard {
    limits: [Range; 4],
    home: [f64; 4],
    keep_out: KeepOut,
    port: u32,
    /// The centrifuge's pin, without `!`/`^`, lower case.
    pin: String,
    spin_down_s: f64,
    spin_slice_s: f64,
    pos: [Option<f64>; 4],
    rotor: Rotor,
    /// The board's own off, armed by labrun's deadline line: N s after it.
    deadline_s: Option<f64>,
    /// Dwelt since the centrifuge went on.
    on_dwelt_s: f64,
}

/// What a line holds: a command, or labrun's deadline line (`Some(N)`: N s from now; `None`:
/// disarmed).
#[derive(Debug, Clone)]
enum Line {
    Command(Command),
    Deadline(Option<u32>),
}

/// A parameter value as written.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Value {
    /// A letter with nothing after it (`G28 X`).
    Empty,
    Num(f64),
    /// A quoted string (its contents do not matter here).
    Str,
}

#[derive(Debug, Clone, Copy)]
struct Word {
    letter: char,
    value: Value,
    span: Span,
}

/// One command as read from a line: `G1`, `M42`, … with its parameters.
#[derive(Debug, Clone)]
struct Command {
    letter: char,
    number: u32,
    /// The command word (`G1`).
    span: Span,
    /// The whole command, without line number, checksum or comment.
    all: Span,
    words: Vec<Word>,
    /// The centrifuge-pin check needs the text of `C"…"`.
    pin: Option<String>,
}

impl Command {
    fn name(&self) -> String {
        format!("{}{}", self.letter, self.number)
    }

    fn get(&self, c: char) -> Option<&Word> {
        self.words.iter().find(|w| w.letter == c)
    }

    /// Refuses every parameter but `allowed`.
    fn only(&self, allowed: &[char]) -> Result<(), GuardError> {
        match self.words.iter().find(|w| !allowed.contains(&w.letter)) {
            None => Ok(()),
            Some(w) => Err(GuardError::new(
                GuardCode::Unsupported,
                w.span,
                format!(
                    "{} with a `{}` parameter: the guard does not know what it does",
                    self.name(),
                    w.letter
                ),
            )
            .label("not checked")
            .help(format!(
                "the guard reads {} with {} only; it refuses what it cannot check",
                self.name(),
                allowed
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        }
    }

    /// The number after `c`, if `c` is there.
    fn num(&self, c: char) -> Result<Option<(f64, Span)>, GuardError> {
        match self.get(c) {
            None => Ok(None),
            Some(Word {
                value: Value::Num(v),
                span,
                ..
            }) => Ok(Some((*v, *span))),
            Some(w) => Err(unreadable(
                w.span,
                format!("{}: `{c}` needs a number", self.name()),
            )),
        }
    }
}

fn unreadable(span: Span, message: String) -> GuardError {
    GuardError::new(GuardCode::Unreadable, span, message)
        .label("cannot read this")
        .help("the guard refuses a line it cannot read as RepRapFirmware would")
}

fn unsupported(span: Span, message: String, help: &str) -> GuardError {
    GuardError::new(GuardCode::Unsupported, span, message)
        .label("not checked")
        .help(help.to_owned())
}

/// A number as messages show it: at most 3 decimals.
fn n3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// The bare name of a pin: no `!`/`^` prefix, lower case.
fn bare_pin(pin: &str) -> String {
    pin.trim_start_matches(['!', '^']).to_ascii_lowercase()
}

impl Guard {
    /// A guard for machine `m`: the rotor still (a board powers up with its outputs off),
    /// and the arm's position unknown until the line that homes or moves each axis.
    pub fn new(m: &Machine) -> Guard {
        let a = &m.gantry.axes;
        let c = &m.centrifuge;
        Guard {
            limits: [a.x, a.y, a.z, a.a],
            home: m.home_position(),
            keep_out: m.keep_out(),
            port: m.ports.centrifuge_power.port,
            pin: bare_pin(&m.ports.centrifuge_power.pin),
            spin_down_s: c.spin_down_s,
            spin_slice_s: c.spin_slice_s,
            pos: [None; 4],
            rotor: Rotor::Still,
            deadline_s: None,
            on_dwelt_s: 0.0,
        }
    }

    /// Checks one line before it is sent, as it will be sent: with or without an `N…*cs`
    /// frame and a comment. On `Ok` the model is updated as if the line ran; on `Err` it is
    /// left as it was, and the line must not be sent. A blank or comment-only line is `Ok`.
    ///
    /// ```
    /// use labrun::guard::{Guard, GuardCode};
    /// use labrun::machine::{builtin, load_machine};
    ///
    /// let m = load_machine(builtin("benchtop").unwrap()).unwrap();
    /// let mut guard = Guard::new(&m);
    /// guard.check("G28").unwrap();
    /// guard.check("G1 Z160 F3000").unwrap();
    /// guard.check("G1 X280 Y20 F9000 ; to the park").unwrap();
    /// // A target beyond a soft limit is refused.
    /// assert_eq!(guard.check("G1 X-5").unwrap_err().code, GuardCode::SoftLimit);
    /// // The centrifuge on (port 0 in the benchtop machine file), then a move over it.
    /// guard.check("M950 P0 C\"fan2\"").unwrap();
    /// // Not before the board's own off is armed: 40 s from now.
    /// assert_eq!(guard.check("M42 P0 S1").unwrap_err().code, GuardCode::OffDeadline);
    /// guard.check("set global.labrun_off_at = state.upTime + 40").unwrap();
    /// guard.check("M42 P0 S1").unwrap();
    /// // A dwell while it turns is a slice at most (2 s here), so a stop acts promptly.
    /// assert_eq!(guard.check("G4 S30").unwrap_err().code, GuardCode::LongDwell);
    /// guard.check("G4 S2").unwrap();
    /// let [x, y] = m.centrifuge.center;
    /// let e = guard.check(&format!("G1 X{x} Y{y}")).unwrap_err();
    /// assert_eq!(e.code, GuardCode::KeepOut);
    /// // Relative moves are never safe to send twice.
    /// assert_eq!(guard.check("G91").unwrap_err().code, GuardCode::Relative);
    /// ```
    pub fn check(&mut self, line: &str) -> Result<(), GuardError> {
        match read(line)? {
            None => Ok(()),
            Some(Line::Command(cmd)) => self.apply(&cmd),
            Some(Line::Deadline(n)) => {
                self.deadline_s = n.map(f64::from);
                Ok(())
            }
        }
    }

    /// After a host restart (a resume): the centrifuge may still be turning, so its spin-down
    /// starts now (the next off, if any, starts it again), and where the arm is is unknown.
    /// Until [`Guard::set_position`] (from an `M114`) or the spin-down's dwell, every move and
    /// the centrifuge's power-on are refused; the off (`M42 P<port> S0`) and a `G4` are not.
    pub fn assume_spinning_down(&mut self) {
        self.rotor = Rotor::SpinningDown { dwelt_s: 0.0 };
        self.pos = [None; 4];
        self.deadline_s = None;
    }

    /// Where the arm is (X, Y, Z, mm), e.g. from `M114` on resume. A coordinate that is not a
    /// finite number leaves that axis unknown. An unknown A stays unknown: it plays no part in
    /// the keep-out.
    pub fn set_position(&mut self, xyz: [f64; 3]) {
        for (i, v) in xyz.into_iter().enumerate() {
            self.pos[i] = v.is_finite().then_some(v);
        }
    }

    /// The rotor as the guard believes it to be.
    pub fn rotor(&self) -> Rotor {
        self.rotor
    }

    /// The board's own off as the guard knows it: armed for N s after labrun's deadline line,
    /// or none. The centrifuge goes on only while one is armed; its off spends it.
    pub fn off_deadline(&self) -> Option<f64> {
        self.deadline_s
    }

    /// The commanded position (X, Y, Z, A) as the guard knows it.
    pub fn position(&self) -> [Option<f64>; 4] {
        self.pos
    }

    /// Whether the keep-out is in force: the rotor spins, or may still be spinning down.
    pub fn keep_out_in_force(&self) -> bool {
        self.rotor != Rotor::Still
    }

    /// The radius of the keep-out cylinder, mm.
    pub fn keep_out_radius(&self) -> f64 {
        self.keep_out.radius
    }

    fn apply(&mut self, cmd: &Command) -> Result<(), GuardError> {
        let relative = |what: &str| -> Result<(), GuardError> {
            Err(GuardError::new(
                GuardCode::Relative,
                cmd.span,
                format!("{} {what}", cmd.name()),
            )
            .label("not an absolute line")
            .help("labrun sends absolute lines only (G90, no G91, M83 or G92), so that any line is safe to send twice; the guard cannot check a file that changes how coordinates are read"))
        };
        match (cmd.letter, cmd.number) {
            ('G', 0 | 1) => self.motion(cmd),
            ('G', 4) => self.dwell(cmd),
            ('G', 28) => self.home(cmd),
            ('G', 91) => relative("makes moves relative"),
            ('M', 83) => relative("makes extruder moves relative"),
            ('G', 92) => relative("redefines the current position"),
            ('G', 20) => Err(unsupported(
                cmd.span,
                "G20 makes coordinates inches".into(),
                "labrun sends millimetres (G21) only; the guard cannot check a file in inches",
            )),
            ('M', 42) => self.port(cmd),
            ('M', 950) => self.create(cmd),
            ('M', 112 | 999) => {
                self.off();
                self.pos = [None; 4];
                Ok(())
            }
            ('M', 18 | 84) => {
                // Idle motors can be pushed: the position is lost.
                self.pos = [None; 4];
                Ok(())
            }
            ('G', 21 | 90)
            | (
                'M',
                17 | 82 | 110 | 114 | 115 | 122 | 280 | 291 | 292 | 400 | 409 | 564 | 575,
            ) => Ok(()),
            _ => Err(unsupported(
                cmd.span,
                format!(
                    "{}: a command the guard does not model, so it cannot tell whether it moves the arm or powers the centrifuge",
                    cmd.name()
                ),
                "the guard passes G0, G1, G4, G21, G28, G90, M17, M18, M42, M82, M84, M110, M112, M114, M115, M122, M280, M291, M292, M400, M409, M564, M575, M950 and M999; labrun sends nothing else",
            )),
        }
    }

    fn motion(&mut self, cmd: &Command) -> Result<(), GuardError> {
        cmd.only(&['X', 'Y', 'Z', 'A', 'F'])?;
        cmd.num('F')?;
        let mut target = self.pos;
        let mut spans = [None; 4];
        for (i, axis) in AXES.into_iter().enumerate() {
            if let Some((v, span)) = cmd.num(axis)? {
                target[i] = Some(v);
                spans[i] = Some(span);
            }
        }
        if spans.iter().all(Option::is_none) {
            return Ok(()); // a feed rate only
        }
        for i in 0..4 {
            let (Some(v), r) = (target[i], self.limits[i]) else {
                continue;
            };
            if r.contains(v) {
                continue;
            }
            let axis = AXES[i];
            let (side, limit) = if v < r.min {
                ("below its minimum", r.min)
            } else {
                ("beyond its maximum", r.max)
            };
            let named = spans[i].is_some();
            let message = if named {
                format!("this move takes {axis} to {}, {side} of {limit}", n3(v))
            } else {
                format!(
                    "this move leaves {axis} at {}, {side} of {limit}, where the arm is said to be",
                    n3(v)
                )
            };
            return Err(GuardError::new(
                GuardCode::SoftLimit,
                spans[i].unwrap_or(cmd.span),
                message,
            )
            .label(format!("outside {axis} {}..{}", r.min, r.max))
            .help("the soft limits are the machine file's gantry.axes; no target outside them is sent"));
        }
        if self.keep_out_in_force() {
            let (Some(x0), Some(y0)) = (self.pos[0], self.pos[1]) else {
                return Err(self.unknown(cmd.all, "to check this move's path"));
            };
            let (x1, y1) = (target[0].unwrap_or(x0), target[1].unwrap_or(y0));
            if let Some((part, d)) = self.keep_out.intrusion([x0, y0], [x1, y1]) {
                let span = match (spans[0], spans[1]) {
                    (Some(a), Some(b)) => a.join(b),
                    (Some(a), None) | (None, Some(a)) => a,
                    _ => cmd.all,
                };
                let what = if part == "tool point" {
                    String::new()
                } else {
                    format!(" takes the {part}, which")
                };
                let message = format!(
                    "this move from ({}, {}) to ({}, {}){what} passes {} mm from the rotor axis, inside the keep-out radius of {} mm, while {}",
                    n3(x0),
                    n3(y0),
                    n3(x1),
                    n3(y1),
                    n3(d),
                    n3(self.keep_out.radius),
                    self.rotor_words()
                );
                return Err(GuardError::new(GuardCode::KeepOut, span, message)
                    .label("into the keep-out")
                    .help(self.wait_help()));
            }
        }
        self.pos = target;
        Ok(())
    }

    fn dwell(&mut self, cmd: &Command) -> Result<(), GuardError> {
        cmd.only(&['S', 'P'])?;
        // RRF's rule: S seconds, else P milliseconds (truncated).
        let (secs, span) = match (cmd.num('S')?, cmd.num('P')?) {
            (Some((s, span)), _) => (s, span),
            (None, Some((p, span))) => (p.trunc() / 1000.0, span),
            (None, None) => (0.0, cmd.span),
        };
        if secs > MAX_DWELL_S {
            return Err(unsupported(
                span,
                format!(
                    "a dwell of {} s, longer than RepRapFirmware can time",
                    n3(secs)
                ),
                "the board refuses a G4 over 2,147,483 s, so the guard could not count it",
            ));
        }
        if self.rotor == Rotor::Spinning {
            self.spinning_dwell(secs.max(0.0), span)?;
        }
        if let Rotor::SpinningDown { dwelt_s } = self.rotor {
            let dwelt_s = dwelt_s + secs.max(0.0);
            self.rotor = if dwelt_s + DWELL_TOLERANCE_S >= self.spin_down_s {
                Rotor::Still
            } else {
                Rotor::SpinningDown { dwelt_s }
            };
        }
        Ok(())
    }

    /// A dwell of `secs` while the centrifuge is on: a slice at most, and short of the
    /// board's deadline.
    fn spinning_dwell(&mut self, secs: f64, span: Span) -> Result<(), GuardError> {
        if secs > self.spin_slice_s + DWELL_TOLERANCE_S {
            return Err(GuardError::new(
                GuardCode::LongDwell,
                span,
                format!(
                    "a dwell of {} s while the centrifuge is on, longer than a slice ({} s)",
                    n3(secs),
                    n3(self.spin_slice_s)
                ),
            )
            .label("one dwell")
            .help("the board reads no line during a dwell, so a stop waits for its end; hold a spin in dwells of at most centrifuge.spin_slice_s, as labrun's own G-code does"));
        }
        let dwelt = self.on_dwelt_s + secs;
        if let Some(n) = self.deadline_s {
            if dwelt > n - 1.0 + DWELL_TOLERANCE_S {
                return Err(GuardError::new(
                    GuardCode::OffDeadline,
                    span,
                    format!(
                        "this dwell takes the spin to {} s, past the board's own off, armed for {} s after the deadline line (less up to 1 s, as state.upTime counts whole seconds)",
                        n3(dwelt),
                        n3(n)
                    ),
                )
                .label("past the deadline")
                .help("arm the deadline (set global.labrun_off_at = state.upTime + N) with N at least the spin's whole time plus 2 s"));
            }
        }
        self.on_dwelt_s = dwelt;
        Ok(())
    }

    fn home(&mut self, cmd: &Command) -> Result<(), GuardError> {
        cmd.only(&AXES)?;
        let mut axes: [bool; 4] = std::array::from_fn(|i| cmd.get(AXES[i]).is_some());
        if !axes.contains(&true) {
            axes = [true; 4];
        }
        if self.keep_out_in_force() {
            if axes[0] || axes[1] {
                return Err(GuardError::new(
                    GuardCode::KeepOut,
                    cmd.all,
                    format!(
                        "homing X or Y while {}: the homing moves' path is the firmware's, and may cross the keep-out",
                        self.rotor_words()
                    ),
                )
                .label("homes X/Y")
                .help(self.wait_help()));
            }
            let (Some(x), Some(y)) = (self.pos[0], self.pos[1]) else {
                return Err(self.unknown(cmd.all, "to check where homing Z leaves the arm"));
            };
            if let Some((part, _)) = self.keep_out.intrusion([x, y], [x, y]) {
                return Err(GuardError::new(
                    GuardCode::KeepOut,
                    cmd.all,
                    format!(
                        "homing with the {part} inside the keep-out while {}",
                        self.rotor_words()
                    ),
                )
                .label("inside the keep-out")
                .help(self.wait_help()));
            }
        }
        for i in (0..4).filter(|&i| axes[i]) {
            self.pos[i] = Some(self.home[i]);
        }
        Ok(())
    }

    fn port(&mut self, cmd: &Command) -> Result<(), GuardError> {
        cmd.only(&['P', 'S'])?;
        let Some((p, p_span)) = cmd.num('P')? else {
            return Err(unreadable(cmd.span, "M42 without a port (P)".into()));
        };
        if p != self.port as f64 {
            return Ok(()); // not the centrifuge
        }
        let Some((s, s_span)) = cmd.num('S')? else {
            return Err(unreadable(
                cmd.all,
                "M42 on the centrifuge's port without a value (S)".into(),
            ));
        };
        if !(0.0..=255.0).contains(&s) {
            return Err(unreadable(
                s_span,
                format!("M42 S{}: out of RepRapFirmware's range 0..255", n3(s)),
            ));
        }
        if s == 0.0 {
            self.off();
            return Ok(());
        }
        if self.rotor != Rotor::Spinning {
            let span = p_span.join(s_span);
            if self.deadline_s.is_none() {
                return Err(GuardError::new(
                    GuardCode::OffDeadline,
                    span,
                    "switching the centrifuge on with no deadline armed for the board's own off: if the host died now, nothing would switch it off".to_owned(),
                )
                .label("centrifuge on")
                .help(format!("send `set global.{OFF_AT_GLOBAL} = state.upTime + N` (N: the spin's whole time plus 2 s, whole seconds) just before the on; the board's daemon.g switches the centrifuge off at that time (examples/duet/)")));
            }
            let (Some(x), Some(y)) = (self.pos[0], self.pos[1]) else {
                return Err(self.unknown(span, "to switch the centrifuge on"));
            };
            if let Some((part, d)) = self.keep_out.intrusion([x, y], [x, y]) {
                let whose = if part == "tool point" {
                    String::new()
                } else {
                    format!(" and the {part}")
                };
                return Err(GuardError::new(
                    GuardCode::KeepOut,
                    span,
                    format!(
                        "switching the centrifuge on with the tool point at ({}, {}){whose} {} mm from the rotor axis, inside the keep-out radius of {} mm",
                        n3(x),
                        n3(y),
                        n3(d),
                        n3(self.keep_out.radius)
                    ),
                )
                .label("centrifuge on")
                .help("park clear of the rotor (the machine file's gantry.park) before a spin"));
            }
        }
        if self.rotor != Rotor::Spinning {
            self.on_dwelt_s = 0.0;
        }
        self.rotor = Rotor::Spinning;
        Ok(())
    }

    fn create(&mut self, cmd: &Command) -> Result<(), GuardError> {
        let ours = matches!(cmd.num('P'), Ok(Some((p, _))) if p == self.port as f64);
        if let Some(pin) = &cmd.pin {
            if ours {
                // The port is re-created (or freed): its output starts off.
                self.off();
            } else if bare_pin(pin) == self.pin {
                return Err(unsupported(
                    cmd.all,
                    format!(
                        "M950 puts the centrifuge's pin `{}` on another port or device, which the guard would not follow",
                        self.pin
                    ),
                    "the centrifuge's power is M950/M42 on the machine file's ports.centrifuge_power.port only",
                ));
            }
        }
        Ok(())
    }

    /// The centrifuge switched off: the spin-down starts (again), and the deadline is spent
    /// (the next spin arms its own).
    fn off(&mut self) {
        self.deadline_s = None;
        if self.rotor != Rotor::Still {
            self.rotor = if self.spin_down_s <= DWELL_TOLERANCE_S {
                Rotor::Still
            } else {
                Rotor::SpinningDown { dwelt_s: 0.0 }
            };
        }
    }

    fn rotor_words(&self) -> String {
        match self.rotor {
            Rotor::Still => "the rotor is still".into(),
            Rotor::Spinning => "the centrifuge is on".into(),
            Rotor::SpinningDown { dwelt_s } => format!(
                "the rotor may still be spinning down ({} of its {} s dwelt since the off)",
                n3(dwelt_s),
                n3(self.spin_down_s)
            ),
        }
    }

    fn wait_help(&self) -> String {
        format!(
            "switch the centrifuge off and dwell its spin-down (G4 S{}) before moving over the rotor",
            n3(self.spin_down_s)
        )
    }

    fn unknown(&self, span: Span, what: &str) -> GuardError {
        GuardError::new(
            GuardCode::UnknownPosition,
            span,
            format!(
                "the guard does not know where the arm is in X/Y, which it must {what} while {}",
                self.rotor_words()
            ),
        )
        .label("position unknown")
        .help(format!(
            "home (G28) or move to an absolute X and Y before the spin, or query the position (M114) after a restart; dwelling the spin-down (G4 S{}) lifts the keep-out",
            n3(self.spin_down_s)
        ))
    }
}

/// labrun's one meta-command: the board's own deadline for switching the centrifuge off
/// (`set global.labrun_off_at = state.upTime + N`, or `= 0` for none). It moves nothing and
/// switches nothing; only the board's `daemon.g` acts on it, by switching the centrifuge
/// off. Any other `set`, and any expression beyond these two, stays refused.
/// `Some(Some(N))` for `+ N`, `Some(None)` for `= 0`, `None` for any other line.
fn off_deadline(code: &str) -> Option<Option<u32>> {
    let words: Vec<&str> = code.split_ascii_whitespace().collect();
    let ours = |g: &str| g.strip_prefix("global.") == Some(OFF_AT_GLOBAL);
    match words.as_slice() {
        ["set", g, "=", "0"] if ours(g) => Some(None),
        ["set", g, "=", "state.upTime", "+", n]
            if ours(g) && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) =>
        {
            Some(Some(n.parse().ok()?))
        }
        _ => None,
    }
}

/// Reads a line as RRF does: comment, checksum and line number off, then one command.
/// `None`: nothing to run (blank, or a comment).
fn read(line: &str) -> Result<Option<Line>, GuardError> {
    let code = gcode::strip_comment(line);
    let bytes = code.as_bytes();
    // A `*` outside quotes ends the command and starts the checksum.
    let mut quoted = false;
    let mut end = bytes.len();
    for (i, &b) in bytes.iter().enumerate() {
        match b {
            b'"' => quoted = !quoted,
            b'*' if !quoted => {
                end = i;
                break;
            }
            _ => {}
        }
    }
    if end < bytes.len() {
        let expected = checksum(&code[..end]);
        let after = &code[end + 1..];
        let digits = after.bytes().take_while(u8::is_ascii_digit).count();
        let ok = digits > 0
            && after[digits..].trim().is_empty()
            && after[..digits].parse::<u32>().ok() == Some(u32::from(expected));
        if !ok {
            return Err(unreadable(
                Span::new(end, code.trim_end().len().max(end + 1)),
                format!("a bad checksum (the line's is {expected}): the board would drop the line"),
            ));
        }
    }
    let skip_space = |mut i: usize| {
        while i < end && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        i
    };
    let mut i = skip_space(0);
    if i < end && bytes[i].eq_ignore_ascii_case(&b'N') {
        let digits = bytes[i + 1..end]
            .iter()
            .take_while(|b| b.is_ascii_digit())
            .count();
        if digits > 0 {
            i = skip_space(i + 1 + digits);
        }
    }
    if i >= end {
        return Ok(None);
    }
    let start = i;
    let all = Span::new(start, code[..end].trim_end().len());
    let letter = bytes[i].to_ascii_uppercase();
    let digits = bytes[i + 1..end]
        .iter()
        .take_while(|b| b.is_ascii_digit())
        .count();
    let word_end = i + 1 + digits;
    let span = Span::new(start, word_end);
    if matches!(letter, b'G' | b'M') && digits == 0 {
        return Err(unreadable(
            Span::new(start, start + 1),
            format!("{} without a command number", letter as char),
        ));
    }
    if !matches!(letter, b'G' | b'M') {
        if let Some(n) = off_deadline(&code[start..end]) {
            return Ok(Some(Line::Deadline(n)));
        }
        return Err(if letter.is_ascii_alphabetic() {
            let word: String = code[start..end]
                .chars()
                .take_while(|c| c.is_alphanumeric())
                .take(16)
                .collect();
            unsupported(
                Span::new(start, start + word.len()),
                format!("`{word}`: not a G or M command, so the guard cannot check it"),
                "tool changes (T), meta-commands (if, set, echo, …) and other RRF words are refused: they may run macros that move the arm",
            )
        } else {
            let len = code[start..].chars().next().map_or(1, char::len_utf8);
            unreadable(
                Span::new(start, start + len),
                "a line that does not start with a G or M command".into(),
            )
        });
    }
    let Some((letter, number)) = gcode::command(&code[start..word_end]) else {
        return Err(unreadable(span, "a command number too large".into()));
    };
    if bytes.get(word_end) == Some(&b'.') {
        return Err(unsupported(
            Span::new(
                start,
                (word_end + 1..end)
                    .find(|&j| !bytes[j].is_ascii_digit())
                    .unwrap_or(end),
            ),
            format!("{letter}{number}.… : a sub-command the guard does not model"),
            "labrun sends no dotted commands (G38.2, G59.1, …)",
        ));
    }
    let mut cmd = Command {
        letter,
        number,
        span,
        all,
        words: Vec::new(),
        pin: None,
    };
    let name = cmd.name();
    i = word_end;
    while i < end {
        let b = bytes[i];
        if b.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if !b.is_ascii_alphabetic() {
            let len = code[i..end].chars().next().map_or(1, char::len_utf8);
            return Err(unreadable(
                Span::new(i, i + len),
                format!("{name}: an unexpected character"),
            ));
        }
        let c = b.to_ascii_uppercase() as char;
        let at = i;
        i += 1;
        let value = match bytes.get(i).filter(|_| i < end) {
            Some(b'"') => {
                let mut s = String::new();
                let mut j = i + 1;
                loop {
                    match bytes.get(j).filter(|_| j < end) {
                        None => {
                            return Err(unreadable(
                                Span::new(at, end),
                                format!("{name}: an unterminated string"),
                            ))
                        }
                        Some(b'"') if bytes.get(j + 1) == Some(&b'"') => {
                            s.push('"');
                            j += 2;
                        }
                        Some(b'"') => {
                            j += 1;
                            break;
                        }
                        Some(_) => {
                            let ch = code[j..].chars().next().unwrap_or('?');
                            s.push(ch);
                            j += ch.len_utf8();
                        }
                    }
                }
                i = j;
                if c == 'C' {
                    cmd.pin = Some(s);
                }
                Value::Str
            }
            Some(b'{') => {
                return Err(unsupported(
                    Span::new(at, end),
                    format!("{name}: an expression in braces, which only the board can work out"),
                    "labrun sends plain numbers only",
                ))
            }
            Some(b) if b.is_ascii_digit() || matches!(b, b'+' | b'-' | b'.') => {
                let n = bytes[i..end]
                    .iter()
                    .take_while(|b| b.is_ascii_digit() || matches!(b, b'+' | b'-' | b'.'))
                    .count();
                let t = &code[i..i + n];
                i += n;
                match t.parse::<f64>() {
                    Ok(v) if v.is_finite() => Value::Num(v),
                    _ => {
                        return Err(unreadable(
                            Span::new(at, i),
                            format!("{name}: `{t}` is not a number"),
                        ))
                    }
                }
            }
            _ => Value::Empty,
        };
        let span = Span::new(at, i);
        let second_command =
            matches!(c, 'G' | 'M') || (c == 'T' && !(letter == 'M' && number == 291));
        if second_command {
            return Err(unsupported(
                Span::new(at, end),
                format!("{name} is followed by `{c}`, which RepRapFirmware may read as a second command"),
                "labrun sends one command per line",
            ));
        }
        if cmd.words.iter().any(|w| w.letter == c) {
            return Err(unreadable(span, format!("{name}: `{c}` appears twice")));
        }
        cmd.words.push(Word {
            letter: c,
            value,
            span,
        });
    }
    Ok(Some(Line::Command(cmd)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn bench() -> Machine {
        load_machine(builtin("benchtop").expect("built in")).expect("valid")
    }

    /// A guard that has homed and stands at the park position, at safe Z.
    fn parked() -> Guard {
        let mut g = Guard::new(&bench());
        for l in [
            "G21",
            "G90",
            "M564 S1 H1",
            "G28",
            "G1 Z160 F3000",
            "G1 X280 Y20 F9000",
        ] {
            g.check(l).unwrap_or_else(|e| panic!("{l}: {e}"));
        }
        g
    }

    /// labrun's deadline line: the board's own off armed 60 s from now.
    const ARM: &str = "set global.labrun_off_at = state.upTime + 60";

    fn code(r: Result<(), GuardError>) -> Option<GuardCode> {
        r.err().map(|e| e.code)
    }

    #[test]
    fn the_default_keep_out_is_the_swept_radius_plus_the_margin() {
        let m = bench();
        assert_eq!(m.keep_out_radius(), 60.0 + 5.5 + 20.0);
        assert_eq!(m.in_keep_out(m.gantry.park[0], m.gantry.park[1]), None);
        assert_eq!(m.in_keep_out(150.0, 150.0), Some(("tool point", 0.0)));
        // The camera hangs 45 mm towards +Y of the tool point.
        assert_eq!(m.in_keep_out(150.0, 20.0), Some(("camera", 85.0)));
    }

    #[test]
    fn the_camera_is_kept_out_as_well_as_the_tool_point() {
        let mut g = parked();
        g.check("M400").unwrap();
        g.check(ARM).unwrap();
        g.check("M42 P0 S1").unwrap();
        // Along Y = 20 the tool point stays 130 mm from the axis at (150, 150), but the
        // camera, at Y = 65, comes within 85 mm: inside the 85.5 mm keep-out.
        let e = g.check("G1 X20 Y20").unwrap_err();
        assert_eq!(e.code, GuardCode::KeepOut);
        assert!(
            e.message.contains("takes the camera, which passes 85 mm"),
            "{}",
            e.message
        );
        // Ending 2 mm further off, the camera passes 86 mm from the axis: clear.
        g.check("G1 X20 Y18").unwrap();
        // With the camera over the rotor the centrifuge stays off.
        g.check("M42 P0 S0").unwrap();
        g.check("G4 S12").unwrap();
        g.check("G1 X150 Y20").unwrap();
        g.check(ARM).unwrap();
        let e = g.check("M42 P0 S1").unwrap_err();
        assert_eq!(e.code, GuardCode::KeepOut);
        assert!(e.message.contains("and the camera 85 mm"), "{}", e.message);
    }

    #[test]
    fn homing_puts_the_axes_where_the_firmware_homes_them() {
        let mut g = Guard::new(&bench());
        assert_eq!(g.position(), [None; 4]);
        g.check("G28 Z").unwrap();
        assert_eq!(g.position(), [None, None, Some(220.0), None]);
        g.check("G28").unwrap();
        assert_eq!(g.position(), [Some(0.0), Some(0.0), Some(220.0), Some(0.0)]);
    }

    #[test]
    fn soft_limits_name_the_axis_and_the_limit() {
        let mut g = parked();
        let e = g.check("G1 X300.5 F9000").unwrap_err();
        assert_eq!(e.code, GuardCode::SoftLimit);
        assert!(e.message.contains("X to 300.5"), "{}", e.message);
        assert!(e.message.contains("maximum of 300"), "{}", e.message);
        assert_eq!(&"G1 X300.5 F9000"[e.span.start..e.span.end], "X300.5");
        let e = g.check("G1 Z-1").unwrap_err();
        assert!(e.message.contains("minimum of 0"), "{}", e.message);
        for l in [
            "G1 Y301",
            "G1 Y-0.1",
            "G1 Z221",
            "G1 A91",
            "G1 A-90.5",
            "G0 X-3",
        ] {
            assert_eq!(code(g.check(l)), Some(GuardCode::SoftLimit), "{l}");
        }
        // A refused line leaves the model as it was.
        assert_eq!(g.position()[0], Some(280.0));
        g.check("G1 X300 Y0 Z0 A90").unwrap();
    }

    #[test]
    fn a_spin_keeps_the_arm_out_until_the_spin_down_is_dwelt() {
        let mut g = parked();
        g.check("M400").unwrap();
        g.check(ARM).unwrap();
        g.check("M42 P0 S1").unwrap();
        assert_eq!(g.rotor(), Rotor::Spinning);
        assert_eq!(code(g.check("G1 X150 Y150")), Some(GuardCode::KeepOut));
        for _ in 0..17 {
            g.check("G4 S2").unwrap();
        }
        assert_eq!(code(g.check("G1 X150 Y150")), Some(GuardCode::KeepOut));
        g.check("M42 P0 S0").unwrap();
        assert_eq!(g.rotor(), Rotor::SpinningDown { dwelt_s: 0.0 });
        assert_eq!(code(g.check("G1 X150 Y150")), Some(GuardCode::KeepOut));
        g.check("G4 P11000").unwrap();
        assert_eq!(code(g.check("G1 X150 Y150")), Some(GuardCode::KeepOut));
        // Moves that stay clear are fine meanwhile.
        g.check("G1 X280 Y280").unwrap();
        g.check("G1 Z100").unwrap();
        g.check("G4 S1").unwrap();
        assert_eq!(g.rotor(), Rotor::Still);
        g.check("G1 X150 Y150").unwrap();
    }

    #[test]
    fn a_spin_needs_the_boards_own_off_and_is_held_in_slices() {
        let mut g = parked();
        // No deadline: refused, and the model is left as it was.
        let e = g.check("M42 P0 S1").unwrap_err();
        assert_eq!(e.code, GuardCode::OffDeadline);
        assert_eq!(&"M42 P0 S1"[e.span.start..e.span.end], "P0 S1");
        assert_eq!(g.rotor(), Rotor::Still);
        // Armed and then disarmed (labrun's header): still none.
        g.check("set global.labrun_off_at = state.upTime + 7")
            .unwrap();
        g.check("set global.labrun_off_at = 0").unwrap();
        assert_eq!(code(g.check("M42 P0 S1")), Some(GuardCode::OffDeadline));
        // Armed 7 s out: 6 s of dwells fit (upTime counts whole seconds), 6.5 do not.
        g.check("N12 set global.labrun_off_at = state.upTime + 7 ; deadline")
            .unwrap();
        g.check("M42 P0 S1").unwrap();
        assert_eq!(code(g.check("G4 S2.5")), Some(GuardCode::LongDwell));
        assert_eq!(code(g.check("G4 P2500")), Some(GuardCode::LongDwell));
        for l in ["G4 S2", "G4 P2000", "G4 S1.5"] {
            g.check(l).unwrap();
        }
        let e = g.check("G4 S1").unwrap_err();
        assert_eq!(e.code, GuardCode::OffDeadline);
        assert!(e.message.contains("to 6.5 s"), "{}", e.message);
        g.check("G4 S0.5").unwrap();
        // A second on while it turns (a duty change) needs no new deadline.
        g.check("M42 P0 S0.5").unwrap();
        // The off spends the deadline: the coast may be one long dwell, the next spin arms
        // its own.
        g.check("M42 P0 S0").unwrap();
        g.check("G4 S12").unwrap();
        assert_eq!(g.rotor(), Rotor::Still);
        assert_eq!(code(g.check("M42 P0 S1")), Some(GuardCode::OffDeadline));
        // A deadline beyond what the board's integers hold is not labrun's line.
        assert_eq!(
            code(g.check("set global.labrun_off_at = state.upTime + 99999999999")),
            Some(GuardCode::Unsupported)
        );
    }

    #[test]
    fn a_path_that_crosses_the_cylinder_is_refused_though_both_ends_are_outside() {
        let mut g = parked();
        g.check("G1 X20 Y20").unwrap();
        g.check(ARM).unwrap();
        g.check("M42 P0 S1").unwrap();
        // (20, 20) to (280, 280) passes over the axis at (150, 150).
        let e = g.check("G1 X280 Y280").unwrap_err();
        assert_eq!(e.code, GuardCode::KeepOut);
        assert!(e.message.contains("passes 0 mm"), "{}", e.message);
        // Round the edge: (20, 20) to (20, 280), 130 mm from the axis at the closest.
        g.check("G1 X20 Y280").unwrap();
    }

    #[test]
    fn the_centrifuge_goes_on_only_with_the_arm_clear() {
        let mut g = Guard::new(&bench());
        g.check(ARM).unwrap();
        assert_eq!(code(g.check("M42 P0 S1")), Some(GuardCode::UnknownPosition));
        g.check("G28").unwrap();
        g.check("G1 X150 Y120").unwrap();
        let e = g.check("M42 P0 S1 ; on").unwrap_err();
        assert_eq!(e.code, GuardCode::KeepOut);
        assert_eq!(&"M42 P0 S1 ; on"[e.span.start..e.span.end], "P0 S1");
        // Another port is not the centrifuge; a duty cycle is on.
        g.check("M42 P1 S1").unwrap();
        g.check("G1 X280 Y20").unwrap();
        g.check("M42 P0 S0.5").unwrap();
        assert_eq!(g.rotor(), Rotor::Spinning);
    }

    #[test]
    fn relative_and_unknown_commands_are_refused() {
        let mut g = parked();
        for (l, c) in [
            ("G91", GuardCode::Relative),
            ("g91", GuardCode::Relative),
            ("M83", GuardCode::Relative),
            ("G92 Z0", GuardCode::Relative),
            ("G20", GuardCode::Unsupported),
            ("G2 X10 Y10 I5 J5", GuardCode::Unsupported),
            ("M98 P\"homeall.g\"", GuardCode::Unsupported),
            ("T0", GuardCode::Unsupported),
            ("echo \"hi\"", GuardCode::Unsupported),
            ("G38.2 Z0", GuardCode::Unsupported),
            ("G1 X{move.axes[0].max}", GuardCode::Unsupported),
            ("G1 X10 H2", GuardCode::Unsupported),
            ("G1 X10 E5", GuardCode::Unsupported),
            ("G90 G91", GuardCode::Unsupported),
            ("G1 X10 G91", GuardCode::Unsupported),
            ("M950 P3 C\"fan2\"", GuardCode::Unsupported),
            ("G1 X1.2.3", GuardCode::Unreadable),
            ("G1 Xnan", GuardCode::Unreadable),
            ("G1 Xinf", GuardCode::Unsupported),
            ("G1 X10 X400", GuardCode::Unreadable),
            ("G1 X", GuardCode::Unreadable),
            ("M291 P\"unterminated", GuardCode::Unreadable),
            ("#G1 X10", GuardCode::Unreadable),
            ("G1 X10*0", GuardCode::Unreadable),
            ("G4 S3000000", GuardCode::Unsupported),
            ("G X10", GuardCode::Unreadable),
            ("M", GuardCode::Unreadable),
            ("é", GuardCode::Unreadable),
            ("G1 X10 ü", GuardCode::Unreadable),
            ("G1 X99999999999999999999999", GuardCode::SoftLimit),
            ("G99999999999", GuardCode::Unreadable),
        ] {
            assert_eq!(code(g.check(l)), Some(c), "{l}");
        }
    }

    #[test]
    fn framing_comments_and_spacing_are_read_as_rrf_reads_them() {
        let mut g = parked();
        g.check("").unwrap();
        g.check("   ; a comment").unwrap();
        let framed = crate::rrf::with_line_number(7, "G1 X100 Y40");
        g.check(&framed).unwrap();
        assert_eq!(g.position()[0], Some(100.0));
        g.check("n8 g1x110y40f9000 ; lower case, unspaced").unwrap();
        assert_eq!(g.position()[..2], [Some(110.0), Some(40.0)]);
        assert_eq!(code(g.check("G1X999")), Some(GuardCode::SoftLimit));
        // Quoted text is not read as parameters.
        g.check("M291 P\"G91 ; M42 P0 S1\" R\"labrun\" S2 T10")
            .unwrap();
        g.check("M950 P0 C\"fan2\"").unwrap();
        g.check("M950 S0 C\"exp.heater3\"").unwrap();
        assert_eq!(g.rotor(), Rotor::Still);
    }

    #[test]
    fn a_restart_assumes_the_rotor_spins_down_and_the_arm_is_lost() {
        let mut g = parked();
        g.assume_spinning_down();
        assert!(g.keep_out_in_force());
        assert_eq!(code(g.check("G1 Z160")), Some(GuardCode::UnknownPosition));
        assert_eq!(
            code(g.check("G1 X280 Y20 Z160")),
            Some(GuardCode::UnknownPosition)
        );
        assert_eq!(code(g.check("G28")), Some(GuardCode::KeepOut));
        // The off and a dwell are always allowed.
        g.check("M42 P0 S0").unwrap();
        g.set_position([280.0, 20.0, 150.0]);
        g.check("G1 Z160").unwrap();
        assert_eq!(code(g.check("G1 X150 Y150")), Some(GuardCode::KeepOut));
        g.check("G4 S12").unwrap();
        g.check("G1 X150 Y150").unwrap();
    }

    #[test]
    fn an_emergency_stop_starts_the_spin_down_and_loses_the_position() {
        let mut g = parked();
        g.check(ARM).unwrap();
        g.check("M42 P0 S1").unwrap();
        g.check("M112").unwrap();
        assert_eq!(g.rotor(), Rotor::SpinningDown { dwelt_s: 0.0 });
        assert_eq!(g.position(), [None; 4]);
        g.check("M999").unwrap();
        g.check("G4 S12").unwrap();
        assert_eq!(g.rotor(), Rotor::Still);
        g.check("G28").unwrap();
    }

    proptest::proptest! {
        /// Any line is a verdict, never a panic, and a refusal's span lies on the line, on
        /// character boundaries (miette slices the source there).
        #[test]
        fn any_line_is_a_verdict_with_a_span_on_the_line(
            line in "[GMNTXYZASPF0-9 .+*;\"{}éa-z-]{0,40}|\\PC{0,40}"
        ) {
            let mut g = parked();
            g.check(ARM).unwrap();
            g.check("M42 P0 S1").unwrap();
            if let Err(e) = g.check(&line) {
                proptest::prop_assert!(e.span.start <= e.span.end && e.span.end <= line.len());
                proptest::prop_assert!(line.is_char_boundary(e.span.start));
                proptest::prop_assert!(line.is_char_boundary(e.span.end));
            }
        }
    }

    #[test]
    fn homing_z_alone_is_fine_outside_the_keep_out_while_spinning() {
        let mut g = parked();
        g.check(ARM).unwrap();
        g.check("M42 P0 S1").unwrap();
        g.check("G28 Z").unwrap();
        assert_eq!(code(g.check("G28 X")), Some(GuardCode::KeepOut));
        assert_eq!(code(g.check("G28")), Some(GuardCode::KeepOut));
    }
}
