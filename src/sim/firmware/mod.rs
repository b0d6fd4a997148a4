//! A simulated Duet 2 running RepRapFirmware 3.5, as labrun sees it over USB.
//!
//! [`Firmware::line`] takes one line as a host writes it and returns the [`Reply`] RRF would
//! write back, with the machine time at which it is sent. The formats follow the RRF 3.5
//! source (Duet3D/RepRapFirmware):
//!
//! - **Framing** (`GCodeBuffer`/`StringParser`): `N<n> … *<xor>` — the checksum is the XOR of
//!   every byte before the `*`; a wrong or unreadable checksum drops the line with no reply
//!   at all (no `Resend:`, unlike Marlin). Line numbers are not checked and `M110` does
//!   nothing. `;` starts a comment outside a quoted string (`""` is a quote inside one). A
//!   line over [`MAX_LINE`] bytes is refused with an `Error:`. Letters outside quotes are
//!   case-insensitive.
//! - **Replies** (`GCodes::HandleReplyPreserveResult`, Marlin compatibility, which RRF uses on
//!   USB): each command gets `ok\n`, after its reply text if it has one. Errors read
//!   `Error: G1: insufficient axes homed` (`GCodeException::GetMessage` prefixes the command),
//!   a line that is no command reads `Error: Bad command: …`, and an unknown G or M code reads
//!   `Warning: M123: Command is not supported` (`GCodes::HandleResult`, `warningNotSupported`:
//!   RRF warns rather than refuses; [`Config::strict_unknown`] makes it an `Error:`). An
//!   object-model reply ends in its own newline, so M409 reads `{…}\n\nok\n`
//!   (`RepRap::GetModelResponse` then `HandleReply(OutputBuffer)`).
//! - **M114** (`GCodes::HandleM114`): `X:0.000 Y:0.000 Z:0.000 A:0.000 E:0.000 Count 0 0 0 0
//!   Machine 0.000 0.000 0.000 0.000 Bed comp 0.000` — user position (of the last queued
//!   move), motor steps of the live position, machine position.
//! - **M115** (`GCodes2.cpp`, case 115): `FIRMWARE_NAME: RepRapFirmware for Duet 2
//!   WiFi/Ethernet FIRMWARE_VERSION: 3.5.1 ELECTRONICS: Duet Ethernet 1.02 or later
//!   FIRMWARE_DATE: …`.
//! - **M409** (`RepRap::GetModelResponse`): `{"key":K,"flags":F,"result":…}` over a subset of
//!   the object model (`boards`, `move` with `axes`, `seqs`, `state`), keys in alphabetical
//!   order as RRF's tables are; `move.axes[0].homed`, `move.axes[].homed` and `#move.axes`
//!   resolve as in RRF, an unknown key gives `null`. Flags are echoed, not interpreted.
//!
//! What the model does, and where it simplifies:
//!
//! - **Motion.** A G0/G1 is acknowledged as soon as it is queued. The queue holds
//!   [`QUEUE_MOVES`] moves; when it is full the `ok` waits for the oldest move to finish
//!   ([`Reply::waited`] says how long). Each move is a trapezoid (accelerate, cruise,
//!   decelerate) that **starts and ends at rest**: RRF blends consecutive moves, but labrun
//!   rises to safe Z, travels and descends as separate moves, and a host that waits for M400
//!   between picks sees close to this. XY moves use the `xy` feed and acceleration along the
//!   XY distance, Z and A their own; the requested `F` (sticky, mm/min, RRF's default 3000)
//!   caps each group's speed, and a combined move takes the slowest group's time.
//! - **Limits** (`GCodes::DoStraightMove`): with `M564 H1` (RRF's default) a move of an
//!   unhomed axis is refused with `insufficient axes homed`; with `M564 S1` (default) a
//!   target of a homed axis outside its limits is refused with `target position outside
//!   machine limits` and the position does not change. (RRF in FFF mode clips such a move to
//!   the limit instead; it refuses it only in CNC and laser mode. Refusing is the safer model
//!   for a gantry next to a centrifuge.)
//! - **Waiting.** `M400` and `G4` wait for the queue to empty (G4 then dwells); `G28` waits,
//!   then homes (moving to the endstops at half speed, plus a back-off and slow second touch
//!   per axis; X and Y together, then Z, then A). `M42` and `M280` are queued behind the
//!   moves already queued, as RRF's `GCodeQueue` does, so a gripper closes when the move down
//!   to the tube has ended: [`Firmware::events`] records when each took effect and where the
//!   arm really was.
//! - **Message boxes** (RRF 3.5: `GCodes::DoMessageBox`, `RepRap::SendAlert`, `MessageBox`).
//!   Where the box goes depends on the [`Channel`] the M291 came in on. Over HTTP it opens a
//!   box on the panels (`state.messageBox`, numbered by `seq`) that stays until `M292` (with
//!   `S` its `seq`, or none) or [`Firmware::acknowledge`] closes it, or its timeout ends
//!   (`T`; 0 is none); a new box replaces the one shown, where RRF queues it. Over USB RRF
//!   makes no box: it prints the title and the message on the channel, and a blocking one
//!   (`S2`, `S3`) stacks a machine state that no M292 can release, so the eleventh fails with
//!   `Push(): stack overflow on USB` (`MaxStackDepth` 10). Either way the `ok` comes at once
//!   and the channel keeps reading, so it is the host that must wait for its operator.
//! - **Noise.** Where the arm really ends up is the target plus Gaussian noise per moved axis
//!   ([`Config::noise_sigma`], seeded). The firmware cannot see it: M114 and M409 report the
//!   commanded position; [`Firmware::actual_position`] is for the simulated world.
//! - **M112** halts at once (motion stops where it is, axes become unhomed) and every later
//!   command except queries gets an `Error:` until **M999**, which resets the board after one
//!   second and sends no `ok` (on real hardware the USB port disappears and comes back:
//!   [`ReplyKind::Reset`]).
//!
//! Machine time is a clock the firmware advances: a line arrives at [`Firmware::clock`] (or
//! later, with [`Firmware::line_at`]) and its reply is sent at [`Reply::at`].

use std::collections::{BTreeMap, VecDeque};

use std::fmt::Write as _;

use rand::rngs::StdRng;

use rand::{Rng, SeedableRng};

use rand_distr::StandardNormal;

use serde_json::{json, Value};

use crate::machine::{Machine, Range};

mod commands;
mod meta;
mod model;
mod motion;
mod wire;

use commands::*;
use meta::OFF_AT;
pub(crate) use model::lookup;
pub use motion::trapezoid_time;
use motion::*;
pub use wire::checksum;
use wire::*;

/// RRF refuses longer lines (the line as sent, without its line ending).
pub const MAX_LINE: usize = 255;

/// Moves the planner queue holds before an `ok` has to wait (RRF on a Duet 2: about 40).
pub const QUEUE_MOVES: usize = 40;

/// The axes, in the order of every `[f64; 4]` here: X, Y, Z (mm) and A (degrees).
pub const AXIS_LETTERS: [char; 4] = ['X', 'Y', 'Z', 'A'];

pub const FIRMWARE_NAME: &str = "RepRapFirmware for Duet 2 WiFi/Ethernet";

pub const FIRMWARE_VERSION: &str = "3.5.1";

pub const FIRMWARE_DATE: &str = "2024-04-19 14:41:25";

pub const ELECTRONICS: &str = "Duet Ethernet 1.02 or later";

/// RRF's feed rate until a G-code sets one, mm/min.
const DEFAULT_FEED: f64 = 3000.0;

/// RRF's minimum movement speed (M203 I default 0.5 mm/s), mm/min.
const MIN_FEED: f64 = 30.0;

/// Output ports and servos a Duet 2 can create with M950.
const MAX_PORTS: u32 = 20;

/// How deep a channel's stack of machine states goes (RRF's `MaxStackDepth`).
const MAX_STACK_DEPTH: u32 = 10;

const MAX_SERVOS: u32 = 16;

/// Longest G4 RRF can time (its dwell is an int32 of milliseconds).
const MAX_DWELL_S: f64 = 2_147_483.0;

/// Homing: approach at this share of the axis feed, then back off and touch again slowly.
const HOMING_SPEED_SHARE: f64 = 0.5;

const HOMING_TOUCH_S: f64 = 0.5;

/// M999 waits this long before it resets (GCodes2.cpp, case 999).
const RESET_DELAY_S: f64 = 1.0;

/// Servo pulse widths RRF maps 0–180° onto, µs.
const SERVO_MIN_US: f64 = 544.0;

const SERVO_MAX_US: f64 = 2400.0;

/// Everything about the simulated board that the machine file does not say.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Seeds the repeatability noise.
    pub seed: u64,
    /// Standard deviation of where the arm ends up, per axis (mm, mm, mm, degrees); 0 is exact.
    pub noise_sigma: [f64; 4],
    /// Moves the planner queue holds.
    pub queue_moves: usize,
    /// Where G28 leaves each axis. Default: [`Machine::home_position`] (X and Y at their
    /// minimum, Z at its maximum: tool up, clear of everything; A at 0 or the nearest limit),
    /// which the motion guard assumes too.
    pub home: Option<[f64; 4]>,
    /// Where the arm physically is at power-on. Default: at home, where it was parked.
    pub start: Option<[f64; 4]>,
    /// Motor steps per mm (per degree for A), for M114's `Count`.
    pub steps_per_unit: [f64; 4],
    /// Refuse unknown G/M codes with `Error:` (RRF itself answers `Warning:`).
    pub strict_unknown: bool,
    /// The board is set up for labrun's spin fallback: `config.g` declares
    /// `global labrun_off_at = 0` and `sys/daemon.g` switches the centrifuge off once
    /// `state.upTime` reaches it (`examples/duet/`). Default on.
    pub spin_fallback: bool,
}

impl Config {
    /// The defaults, with this seed: σ = 0.05 per axis, a 40-move queue.
    pub fn new(seed: u64) -> Self {
        Config {
            seed,
            noise_sigma: [0.05; 4],
            queue_moves: QUEUE_MOVES,
            home: None,
            start: None,
            steps_per_unit: [80.0, 80.0, 400.0, 10.0],
            strict_unknown: false,
            spin_fallback: true,
        }
    }

    /// The same, without noise: the arm ends exactly where it is sent.
    pub fn exact(seed: u64) -> Self {
        Config {
            noise_sigma: [0.0; 4],
            ..Config::new(seed)
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config::new(0)
    }
}

/// What kind of answer a line got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyKind {
    /// No response at all: the line was dropped (bad checksum).
    Silent,
    /// `ok`, perhaps after some reply text.
    Ok,
    /// `Warning: …` then `ok`.
    Warning,
    /// `Error: …` then `ok`.
    Error,
    /// M999: the board resets and sends nothing; over USB the port disappears and comes back.
    Reset,
}

/// The firmware's answer to one line.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub kind: ReplyKind,
    /// Exactly what the board writes to USB, e.g. `"Error: G1: insufficient axes homed\nok\n"`;
    /// empty when it sends nothing.
    pub text: String,
    /// Machine time at which the reply is sent, seconds.
    pub at: f64,
    /// How long the command held its reply back after the line arrived: a full queue, M400
    /// waiting for motion, a dwell, homing.
    pub waited: f64,
}

impl Reply {
    pub fn is_silent(&self) -> bool {
        self.kind == ReplyKind::Silent
    }

    pub fn is_error(&self) -> bool {
        self.kind == ReplyKind::Error
    }

    pub fn is_warning(&self) -> bool {
        self.kind == ReplyKind::Warning
    }

    /// The reply text before the final `ok`, without surrounding blank lines.
    pub fn message(&self) -> &str {
        let t = self.text.strip_suffix("ok\n").unwrap_or(&self.text);
        t.trim_matches('\n')
    }
}

/// One line the firmware read and acted on (it passed its checksum and length checks).
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    /// The `N` it was sent with, if any.
    pub line_number: Option<u64>,
    /// The command as sent, without line number, checksum or comment.
    pub command: String,
    pub kind: ReplyKind,
    /// When its reply was sent.
    pub at: f64,
}

/// A GPIO output port created with `M950 P<n> C"<pin>"`.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputPort {
    pub port: u32,
    pub pin: String,
    pub pwm_hz: Option<u32>,
    /// The last value M42 set, 0..1. (It takes effect when the moves queued before the M42
    /// have ended: [`Firmware::events`] has the time.)
    pub value: f64,
}

/// A servo created with `M950 S<n> C"<pin>"`.
#[derive(Debug, Clone, PartialEq)]
pub struct Servo {
    pub servo: u32,
    pub pin: String,
    /// The last angle M280 set, degrees (in effect once the moves before it have ended).
    pub degrees: Option<f64>,
}

/// Where a board's lines come in, as far as M291 is concerned (see the module
/// documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// USB (and the in-process bench): an M291 prints its message and makes no box.
    Usb,
    /// HTTP, Duet Web Control's: an M291 opens a box on the panels.
    Http,
}

/// A message box opened with M291.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageBox {
    pub seq: u32,
    pub message: String,
    pub title: String,
    /// M291 `S`: 2 and above block until acknowledged.
    pub mode: u32,
    pub timeout: f64,
    pub opened_at: f64,
    pub closed_at: Option<f64>,
    pub cancelled: bool,
}

impl MessageBox {
    pub fn is_blocking(&self) -> bool {
        self.mode >= 2
    }
}

/// Something the board did to the outside world.
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// M42: an output port took this value.
    Port {
        port: u32,
        value: f64,
    },
    /// M280: a servo turned to this angle.
    Servo {
        servo: u32,
        degrees: f64,
    },
    /// G28 finished homing these axes.
    Homed {
        axes: [bool; 4],
    },
    /// M291 opened a message box.
    MessageOpened {
        seq: u32,
    },
    /// M292 (or [`Firmware::acknowledge`]) closed one.
    MessageClosed {
        seq: u32,
        cancelled: bool,
    },
    EmergencyStop,
    Reset,
}

/// An event, when it took effect and where the arm was then: as the firmware believes
/// (`commanded`) and really (`actual`).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub at: f64,
    pub kind: EventKind,
    pub commanded: [f64; 4],
    pub actual: [f64; 4],
}

/// The simulated board. See the module documentation.
#[derive(Debug, Clone)]
pub struct Firmware {
    cfg: Config,
    limits: [Range; 4],
    /// Top speed per axis, mm/min (X and Y both take the xy feed).
    feed: [f64; 4],
    /// Acceleration per axis, mm/s² (deg/s² for A).
    accel: [f64; 4],
    home: [f64; 4],
    rng: StdRng,

    now: f64,
    boot_at: f64,
    /// Global variables (`global`, `set global.…`), by name.
    globals: BTreeMap<String, f64>,
    /// The centrifuge's power port, which `daemon.g` switches off.
    daemon_port: u32,
    /// When `daemon.g` last looked, machine time.
    daemon_looked: f64,

    /// Commanded and actual position at the end of the last queued move.
    user: [f64; 4],
    actual: [f64; 4],
    /// The same at the end of the last completed move.
    done_cmd: [f64; 4],
    done_act: [f64; 4],
    queue: VecDeque<Segment>,
    queued_moves: u64,
    completed_moves: u64,

    homed: [bool; 4],
    relative: bool,
    inches: bool,
    /// Sticky requested feed, mm/min.
    feed_rate: f64,
    limit_axes: bool,
    no_moves_before_homing: bool,
    halted: bool,

    ports: BTreeMap<u32, OutputPort>,
    servos: BTreeMap<u32, Servo>,
    message_box: Option<MessageBox>,
    messages: Vec<MessageBox>,
    next_msg_seq: u32,
    channel: Channel,
    /// [`Firmware::fallback_early`]'s fault.
    early_off: Option<f64>,
    /// Machine states a blocking M291 over USB stacked (see the module documentation).
    stacked_waits: u32,

    counts: BTreeMap<String, u64>,
    executed: Vec<Executed>,
    dropped: u64,
    too_long: u64,
    resets: u64,
    events: Vec<Event>,
    seq_reply: u32,
    seq_state: u32,
    seq_move: u32,
    /// An injected fault: the n-th command from now is refused with this message.
    refuse: Option<(u64, String)>,
    /// `M575 P0 S1`: a USB line without a line number and checksum is dropped.
    checksum_required: bool,
}

impl Firmware {
    /// A board for this machine, powered on, with the default [`Config`] and this noise seed.
    pub fn new(machine: &Machine, seed: u64) -> Self {
        Firmware::with_config(machine, Config::new(seed))
    }

    pub fn with_config(machine: &Machine, cfg: Config) -> Self {
        let g = &machine.gantry;
        let limits = [g.axes.x, g.axes.y, g.axes.z, g.axes.a];
        let feed = [g.feed.xy, g.feed.xy, g.feed.z, g.feed.a].map(positive);
        let accel = [g.accel.xy, g.accel.xy, g.accel.z, g.accel.a].map(positive);
        let home = cfg.home.unwrap_or_else(|| machine.home_position());
        let start = cfg.start.unwrap_or(home);
        let mut fw = Firmware {
            rng: StdRng::seed_from_u64(cfg.seed),
            cfg,
            limits,
            feed,
            accel,
            home,
            now: 0.0,
            boot_at: 0.0,
            globals: BTreeMap::new(),
            daemon_port: machine.ports.centrifuge_power.port,
            daemon_looked: 0.0,
            user: [0.0; 4],
            actual: start,
            done_cmd: [0.0; 4],
            done_act: start,
            queue: VecDeque::new(),
            queued_moves: 0,
            completed_moves: 0,
            homed: [false; 4],
            relative: false,
            inches: false,
            feed_rate: DEFAULT_FEED,
            limit_axes: true,
            no_moves_before_homing: true,
            halted: false,
            ports: BTreeMap::new(),
            servos: BTreeMap::new(),
            message_box: None,
            messages: Vec::new(),
            next_msg_seq: 1,
            channel: Channel::Usb,
            early_off: None,
            stacked_waits: 0,
            counts: BTreeMap::new(),
            executed: Vec::new(),
            dropped: 0,
            too_long: 0,
            resets: 0,
            events: Vec::new(),
            seq_reply: 0,
            seq_state: 0,
            seq_move: 0,
            refuse: None,
            checksum_required: false,
        };
        fw.power_on_state();
        fw
    }

    /// The state after power-on or M999: RRF assumes every axis at 0 (limited to its range)
    /// and none homed; the arm physically stays where it is.
    fn power_on_state(&mut self) {
        let assumed: [f64; 4] = std::array::from_fn(|i| clamp_to(&self.limits[i], 0.0));
        self.user = assumed;
        self.done_cmd = assumed;
        self.queue.clear();
        self.homed = [false; 4];
        self.relative = false;
        self.inches = false;
        self.feed_rate = DEFAULT_FEED;
        self.limit_axes = true;
        self.no_moves_before_homing = true;
        self.halted = false;
        self.ports.clear();
        self.servos.clear();
        self.close_message_box(false);
        self.stacked_waits = 0;
        // config.g runs again: its globals are declared afresh.
        self.globals.clear();
        if self.cfg.spin_fallback {
            self.globals.insert(OFF_AT.to_owned(), 0.0);
        }
    }

    // ----- the host's side -----

    /// One line as it arrives over USB, now.
    pub fn line(&mut self, raw: &str) -> Reply {
        self.line_at(raw, self.now)
    }

    /// One line that arrives at machine time `arrival` (earlier times count as now: the board
    /// reads one line at a time).
    pub fn line_at(&mut self, raw: &str, arrival: f64) -> Reply {
        self.advance_to(arrival);
        let arrived = self.now;
        let bytes = strip_line_end(raw.as_bytes());
        if bytes.len() > MAX_LINE {
            self.too_long += 1;
            let text = format!(
                "Error: Command too long: {} characters, at most {MAX_LINE}\nok\n",
                bytes.len()
            );
            return self.reply(ReplyKind::Error, text, arrived);
        }
        let framed = frame(bytes)
            .filter(|(n, _)| !self.checksum_required || (n.is_some() && has_checksum(bytes)));
        let Some((line_number, body)) = framed else {
            self.dropped += 1;
            return Reply {
                kind: ReplyKind::Silent,
                text: String::new(),
                at: self.now,
                waited: 0.0,
            };
        };
        if body.is_empty() {
            return self.reply(ReplyKind::Ok, "ok\n".to_owned(), arrived);
        }
        let command_text = String::from_utf8_lossy(body).into_owned();
        let outcome = match self.meta(&command_text) {
            Some(outcome) => outcome,
            None => self.command(body),
        };
        self.run_daemon(self.now);
        self.retire(self.now);
        let (kind, text) = match outcome {
            Outcome::Ok(t) if t.is_empty() => (ReplyKind::Ok, "ok\n".to_owned()),
            Outcome::Ok(t) => (ReplyKind::Ok, format!("{t}\nok\n")),
            Outcome::Warning(t) => (ReplyKind::Warning, format!("Warning: {t}\nok\n")),
            Outcome::Error(t) => (ReplyKind::Error, format!("Error: {t}\nok\n")),
            Outcome::Reset => (ReplyKind::Reset, String::new()),
        };
        self.executed.push(Executed {
            line_number,
            command: command_text,
            kind,
            at: self.now,
        });
        self.reply(kind, text, arrived)
    }

    /// A G, M or T command: parsed, counted, refused if a refusal was planted, else run.
    fn command(&mut self, body: &[u8]) -> Outcome {
        match parse(body) {
            Ok(cmd) => {
                *self.counts.entry(cmd.name()).or_insert(0) += 1;
                match self.refuse.take() {
                    Some((n, msg)) if n <= 1 => Outcome::Error(msg),
                    Some((n, msg)) => {
                        self.refuse = Some((n - 1, msg));
                        self.dispatch(&cmd)
                    }
                    None => self.dispatch(&cmd),
                }
            }
            Err(msg) => Outcome::Error(msg),
        }
    }

    fn reply(&mut self, kind: ReplyKind, text: String, arrived: f64) -> Reply {
        if text != "ok\n" && !text.is_empty() {
            self.seq_reply = self.seq_reply.wrapping_add(1);
        }
        Reply {
            kind,
            text,
            at: self.now,
            waited: self.now - arrived,
        }
    }

    /// Fault injection: the `nth` command from now (1 = the next) is refused with
    /// `Error: {message}` and not executed, as when a driver reports a fault.
    pub fn refuse_command(&mut self, nth: u64, message: impl Into<String>) {
        self.refuse = Some((nth.max(1), message.into()));
    }

    /// Lets machine time pass with no line arriving (the host thinks, the camera captures).
    pub fn advance_to(&mut self, t: f64) {
        if t.is_finite() && t > self.now {
            self.run_daemon(t);
            self.now = t;
        }
        self.retire(self.now);
        self.time_out_message_box();
    }

    /// Says which channel the lines come in on (by default USB): the HTTP server serves
    /// its board on HTTP.
    pub fn set_channel(&mut self, channel: Channel) {
        self.channel = channel;
    }

    pub fn advance(&mut self, dt: f64) {
        self.advance_to(self.now + dt);
    }

    /// The operator presses OK (or Close) on the box the panels show, on a PanelDue: an
    /// M292 that comes in on none of the host's channels.
    pub fn acknowledge(&mut self) {
        self.close_message_box(false);
    }

    // ----- what tests and the simulated world read -----

    /// Machine time so far: when the last reply was sent (or the clock was advanced to).
    pub fn clock(&self) -> f64 {
        self.now
    }

    /// When the queued motion will have finished (at least [`Firmware::clock`]).
    pub fn motion_end(&self) -> f64 {
        self.queue.back().map_or(self.now, |s| s.end.max(self.now))
    }

    /// Moves queued and not yet finished.
    pub fn queue_len(&self) -> usize {
        self.queue.iter().filter(|s| s.end > self.now).count()
    }

    /// Where the firmware believes the arm goes: the end of the last queued move (M114's
    /// user position).
    pub fn commanded_position(&self) -> [f64; 4] {
        self.user
    }

    /// Where the arm really ends up once the queued moves are done: commanded plus noise.
    pub fn actual_position(&self) -> [f64; 4] {
        self.actual
    }

    /// Commanded and actual position at machine time `t` (moves are interpolated linearly).
    pub fn position_at(&self, t: f64) -> ([f64; 4], [f64; 4]) {
        let (mut c, mut a) = (self.done_cmd, self.done_act);
        for s in &self.queue {
            if t >= s.end {
                c = s.to_cmd;
                a = s.to_act;
                continue;
            }
            if t <= s.start || s.end <= s.start {
                break;
            }
            let f = (t - s.start) / (s.end - s.start);
            for i in 0..4 {
                c[i] = s.from_cmd[i] + (s.to_cmd[i] - s.from_cmd[i]) * f;
                a[i] = s.from_act[i] + (s.to_act[i] - s.from_act[i]) * f;
            }
            break;
        }
        (c, a)
    }

    pub fn homed(&self) -> [bool; 4] {
        self.homed
    }

    pub fn is_relative(&self) -> bool {
        self.relative
    }

    /// After M112, until M999.
    pub fn is_halted(&self) -> bool {
        self.halted
    }

    pub fn port(&self, port: u32) -> Option<&OutputPort> {
        self.ports.get(&port)
    }

    pub fn ports(&self) -> impl Iterator<Item = &OutputPort> {
        self.ports.values()
    }

    pub fn servo(&self, servo: u32) -> Option<&Servo> {
        self.servos.get(&servo)
    }

    pub fn servos(&self) -> impl Iterator<Item = &Servo> {
        self.servos.values()
    }

    /// The open blocking message box, if any.
    pub fn message_box(&self) -> Option<&MessageBox> {
        self.message_box.as_ref()
    }

    /// Every message box M291 opened, in order, with when it was closed.
    pub fn messages(&self) -> &[MessageBox] {
        &self.messages
    }

    /// How many times a command (`"G1"`, `"M400"`, …) was executed, refused or not.
    pub fn count(&self, command: &str) -> u64 {
        self.counts.get(command).copied().unwrap_or(0)
    }

    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    /// Every line the firmware read and acted on, in order.
    pub fn executed(&self) -> &[Executed] {
        &self.executed
    }

    /// Lines dropped for a bad checksum.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Lines refused for being longer than [`MAX_LINE`].
    pub fn refused_too_long(&self) -> u64 {
        self.too_long
    }

    /// How many times M999 reset the board.
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Port and servo changes, homing, message boxes, stops and resets, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn bench() -> Machine {
        load_machine(builtin("benchtop").expect("built in")).expect("valid")
    }

    fn exact() -> Firmware {
        Firmware::with_config(&bench(), Config::exact(1))
    }

    /// A board that has run labrun's header and homed.
    fn ready() -> Firmware {
        let mut fw = exact();
        for l in ["G21", "G90", "M564 S1 H1", "G28"] {
            assert_eq!(fw.line(l).text, "ok\n", "{l}");
        }
        fw
    }

    const EPS: f64 = 1e-9;

    #[test]
    fn checksums_frame_lines() {
        let mut fw = ready();
        // The checksum worked out apart from this code: the XOR of `N7 G1 X10 F6000`.
        let good = "N7 G1 X10 F6000*54";
        assert_eq!(checksum("N7 G1 X10 F6000"), 54);
        let r = fw.line(good);
        assert_eq!(r.text, "ok\n");
        assert_eq!(fw.executed().last().unwrap().line_number, Some(7));
        assert_eq!(fw.executed().last().unwrap().command, "G1 X10 F6000");

        // A wrong checksum is dropped in silence and does nothing.
        let cs = checksum("N8 G1 X20");
        let bad = format!("N8 G1 X20*{}", cs ^ 1);
        let r = fw.line(&bad);
        assert!(r.is_silent());
        assert_eq!(r.text, "");
        assert_eq!(fw.dropped(), 1);
        assert_eq!(fw.commanded_position()[0], 10.0);
        // Nor is a checksum that is no number, or one with junk after it.
        assert!(fw.line("N9 G1 X30*").is_silent());
        assert!(fw
            .line(&format!("N9 G1 X30*{}x", checksum("N9 G1 X30")))
            .is_silent());
        assert_eq!(fw.dropped(), 3);
        // No checksum at all is fine; line numbers are not checked; M110 does nothing.
        assert_eq!(fw.line("N3 G1 X40").text, "ok\n");
        assert_eq!(fw.line("M110 N100").text, "ok\n");
        assert_eq!(fw.commanded_position()[0], 40.0);
        // A `*` inside a string or a comment is no checksum.
        assert_eq!(fw.line("G1 X41 ; a*b").text, "ok\n");
        assert_eq!(fw.commanded_position()[0], 41.0);
    }

    #[test]
    fn comments_empty_and_long_lines() {
        let mut fw = exact();
        assert_eq!(fw.line("").text, "ok\n");
        assert_eq!(fw.line("   ; only a comment").text, "ok\n");
        assert_eq!(fw.line("G90 ; absolute\r\n").text, "ok\n");
        assert!(fw.executed().len() == 1, "empty lines are no commands");
        let long = format!("G4 P1 ;{}", "x".repeat(MAX_LINE));
        let r = fw.line(&long);
        assert!(r.is_error(), "{r:?}");
        assert!(r.text.starts_with("Error: ") && r.text.ends_with("\nok\n"));
        assert_eq!(fw.refused_too_long(), 1);
        assert_eq!(fw.count("G4"), 0);
        // Exactly 255 is accepted.
        let edge = format!("G4 P1 ;{}", "x".repeat(MAX_LINE - 7));
        assert_eq!(edge.len(), MAX_LINE);
        assert_eq!(fw.line(&edge).text, "ok\n");
    }

    #[test]
    fn lower_case_and_quotes() {
        let mut fw = ready();
        assert_eq!(fw.line("g1 x12 y13 f6000").text, "ok\n");
        assert_eq!(&fw.commanded_position()[..2], &[12.0, 13.0]);
        assert_eq!(fw.line("M950 P3 C\"out9\"").text, "ok\n");
        assert_eq!(
            fw.line("M291 P\"say \"\"hi\"\"; now\" S1 T0").text,
            "say \"hi\"; now\nok\n"
        );
    }

    #[test]
    fn trapezoid_matches_hand_values() {
        // Long: 300 mm at 100 mm/s, 1500 mm/s²: 300/100 + 100/1500.
        assert!((trapezoid_time(300.0, 100.0, 1500.0) - (3.0 + 1.0 / 15.0)).abs() < EPS);
        // Short: 2 mm never reaches 100 mm/s (needs 6.67 mm): 2·√(2/1500).
        assert!((trapezoid_time(2.0, 100.0, 1500.0) - 2.0 * (2.0f64 / 1500.0).sqrt()).abs() < EPS);
        // The two agree at the boundary d = v²/a.
        let d = 100.0 * 100.0 / 1500.0;
        assert!((trapezoid_time(d, 100.0, 1500.0) - 2.0 * 100.0 / 1500.0).abs() < EPS);
        assert_eq!(trapezoid_time(0.0, 100.0, 1500.0), 0.0);
        assert_eq!(trapezoid_time(f64::NAN, 100.0, 1500.0), 0.0);
        assert!(trapezoid_time(1.0, 0.0, 0.0).is_finite());
    }

    #[test]
    fn unknown_and_bad_commands() {
        let mut fw = exact();
        let r = fw.line("M5555");
        assert_eq!(r.text, "Warning: M5555: Command is not supported\nok\n");
        let r = fw.line("hello");
        assert_eq!(r.text, "Error: Bad command: hello\nok\n");
        let r = fw.line("G1 X1#");
        assert!(r.is_error(), "{r:?}");
        let mut strict = Firmware::with_config(
            &bench(),
            Config {
                strict_unknown: true,
                ..Config::exact(0)
            },
        );
        assert!(strict.line("G77").is_error());
    }

    #[test]
    fn object_model_lookup() {
        let fw = ready();
        let m = fw.object_model();
        assert_eq!(lookup(&m, "move.axes[0].homed"), json!(true));
        assert_eq!(
            lookup(&m, "move.axes[].letter"),
            json!(["X", "Y", "Z", "A"])
        );
        assert_eq!(lookup(&m, "move.axes[9]"), Value::Null);
        assert_eq!(lookup(&m, "no.such.key"), Value::Null);
        assert_eq!(lookup(&m, "move.axes[x"), Value::Null);
        assert_eq!(lookup(&m, "state.status"), json!("idle"));
    }
    #[test]
    fn framing_splits_number_checksum_and_comment() {
        let f = |s: &str| {
            frame(s.as_bytes()).map(|(n, b)| (n, String::from_utf8_lossy(b).into_owned()))
        };
        assert_eq!(f("  G1 X1 ; hi"), Some((None, "G1 X1".to_owned())));
        assert_eq!(f("N12 M400"), Some((Some(12), "M400".to_owned())));
        let body = "N5 M291 P\"a*b;c\" S2";
        let line = format!("{body}*{} ; trailing", checksum(body));
        assert_eq!(f(&line), Some((Some(5), "M291 P\"a*b;c\" S2".to_owned())));
        assert_eq!(f(&format!("{body}*{}", checksum(body) ^ 4)), None);
        assert_eq!(f("N5 G1*abc"), None);
        assert_eq!(f("Nope"), Some((None, "Nope".to_owned())));
        assert_eq!(
            f("N99999999999999999999999 G4"),
            Some((None, "G4".to_owned()))
        );
    }

    #[test]
    fn parsing_reads_letters_numbers_and_strings() {
        let c = parse(b"g1 x10.5y-2 Z+3 F6000 X99").expect("parses");
        assert_eq!(c.name(), "G1");
        assert_eq!(c.num('X'), Ok(Some(10.5)), "the first X wins");
        assert_eq!(c.num('Y'), Ok(Some(-2.0)));
        assert_eq!(c.num('Z'), Ok(Some(3.0)));
        assert_eq!(c.uint('F', 100_000), Ok(Some(6000)));
        let c = parse(b"M950 S0 C\"exp.heater3\"").expect("parses");
        assert_eq!(c.string('C'), Ok(Some("exp.heater3".to_owned())));
        assert!(c.num('C').is_err());
        let c = parse(b"G28 X Z").expect("parses");
        assert!(c.seen('X') && c.seen('Z') && !c.seen('Y'));
        assert!(c.num('X').is_err(), "X has no number");
        assert_eq!(parse(b"G29.1").map(|c| c.name()), Ok("G29.1".to_owned()));
        assert!(parse(b"X10").is_err());
        assert!(parse(b"G").is_err());
        assert!(parse(b"M291 P\"open").is_err());
        assert!(parse(b"G1 X{2*3}").is_err());
    }

    #[test]
    fn positions_interpolate_while_moving() {
        let mut fw = ready();
        let t0 = fw.clock();
        assert_eq!(fw.line("G1 X300 F6000").text, "ok\n");
        let accel = load_machine(builtin("benchtop").unwrap())
            .unwrap()
            .gantry
            .accel
            .xy;
        let t = trapezoid_time(300.0, 100.0, accel);
        let (c, a) = fw.position_at(t0 + t / 2.0);
        assert!((c[0] - 150.0).abs() < 1e-9 && (a[0] - 150.0).abs() < 1e-9);
        assert_eq!(fw.position_at(t0 + t + 1.0).0[0], 300.0);
        assert_eq!(fw.position_at(t0).0[0], 0.0);
        assert_eq!(
            fw.commanded_position()[0],
            300.0,
            "M114 reports the queued end"
        );
    }

    #[test]
    fn over_http_a_message_box_shows_until_it_is_closed() {
        let mut fw = ready();
        fw.set_channel(Channel::Http);
        let r = fw.line("M291 P\"Put the column in rack.B1\" R\"labrun: operator\" S1 T0");
        assert_eq!(
            r.text, "ok\n",
            "RRF answers at once; the host waits for its operator"
        );
        let b = fw.message_box().expect("open").clone();
        assert!(!b.is_blocking());
        assert_eq!(b.title, "labrun: operator");
        // The channel keeps reading, and a box with T0 never times out.
        assert_eq!(fw.line("G1 X10 F6000").text, "ok\n");
        fw.advance(3600.0);
        assert_eq!(fw.object_model()["state"]["messageBox"]["seq"], b.seq);
        // An M292 for another box is ignored, as RRF ignores a late one (issue 730).
        assert_eq!(fw.line(&format!("M292 P0 S{}", b.seq + 1)).text, "ok\n");
        assert!(fw.message_box().is_some());
        assert_eq!(fw.line(&format!("M292 P0 S{}", b.seq)).text, "ok\n");
        assert!(fw.message_box().is_none());
        assert!(fw.object_model()["state"]["messageBox"].is_null());
        // A timeout closes a box by itself; P1 cancels one.
        fw.line("M291 P\"brief\" S1 T2");
        fw.advance(1.0);
        assert!(fw.message_box().is_some());
        fw.advance(1.5);
        assert!(fw.message_box().is_none());
        assert_eq!(fw.line("M291 P\"again\" S3").text, "ok\n");
        assert!(fw.message_box().unwrap().is_blocking());
        assert_eq!(fw.line("M292 P1").text, "ok\n");
        assert!(fw.messages().last().unwrap().cancelled);
        // A press on a PanelDue closes whatever is shown.
        fw.line("M291 P\"panel\" S2");
        fw.acknowledge();
        assert!(fw.message_box().is_none());
        assert_eq!(fw.line("M292").text, "ok\n", "nothing open: nothing to do");
        assert!(
            fw.line("M291 P\"x\" S0 T0").is_error(),
            "a box that cannot be dismissed"
        );
    }

    #[test]
    fn over_usb_a_message_box_is_only_printed_and_a_blocking_one_stacks() {
        let mut fw = ready();
        let r = fw.line("M291 P\"Put the column in rack.B1\" R\"labrun: operator\" S2");
        assert_eq!(
            r.text,
            "- labrun: operator -\nPut the column in rack.B1\nSend M292 to continue\nok\n"
        );
        assert!(fw.message_box().is_none() && fw.messages().is_empty());
        assert!(fw.object_model()["state"]["messageBox"].is_null());
        // No box, so no M292 releases the state the blocking M291 stacked.
        for _ in 0..20 {
            assert_eq!(fw.line("M292 P0").text, "ok\n");
        }
        for i in 2..=MAX_STACK_DEPTH {
            assert!(!fw.line("M291 P\"again\" S2").is_error(), "{i}");
        }
        let r = fw.line("M291 P\"one too many\" S2");
        assert!(r.text.contains("stack overflow on USB"), "{}", r.text);
        // A box that blocks nothing stacks nothing.
        assert_eq!(fw.line("M291 P\"fine\" S1 T0").text, "fine\nok\n");
    }
}
