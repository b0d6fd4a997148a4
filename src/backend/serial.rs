//! A Duet over USB serial (or anything that behaves like one: the simulator's pty), built on
//! `serialport`. Every line goes out as `N<n> <command>*<xor>` and the next waits for its
//! `ok`, with a timeout set by what the command does.
//!
//! **A lost `ok`.** RRF drops a line whose checksum is wrong without a word, and a reply can
//! be lost on the way back; both look like a timeout. Before sending again anything that
//! moves the machine or sets an output, the transport asks the board where it is (M114) or
//! what the output is (M409) and resends only if the line did not take effect. Lines whose
//! effect cannot be seen (G4, M400, G28, settings) are sent again: every labrun line is
//! absolute, so running one twice is harmless. Line numbers cannot settle it on RRF: the
//! board records a line's number before it checks the checksum (`StringParser::LineFinished`).
//!
//! **Dialects.** The M115 handshake tells RRF from Marlin-style firmware. Marlin checks line
//! numbers and asks for a line again with `Resend: N` (or `rs N`); the transport honours that.
//! RRF never sends `busy` and never asks for a resend.
//!
//! **Errors.** `Error:` is a refusal and stops the run; a port that fails or vanishes is
//! re-opened for up to [`SerialOptions::reconnect`], and the line in flight is then settled
//! as for a lost `ok`.
//!
//! **What the board says is not trusted.** Reply lines are split in bounded memory: a line
//! longer than [`MAX_REPLY_LINE`] is a fault (no Duet sends one) and the rest of it is dropped as
//! it comes. A line that is not text (invalid UTF-8, NULs, control bytes) is dropped and
//! counted, and a timeout says that garbage came. An answer's text is bounded, but a flood
//! of messages cannot push an `Error:` out of it. In RRF mode a `Resend:` is a fault (RRF
//! never sends one), and an M115 answer that names no firmware fails the handshake. An RRF
//! `ok` names no line, so an `ok` that comes for no command (or a second one for a command)
//! is told apart by time only: before each line goes out, whatever has already come is read
//! and dropped (an `Error:` among it, the board reporting by itself, is a fault). An extra
//! `ok` still on the wire when a line goes out would be taken for that line's; a board that
//! sends one is broken in a way no host can see.
//!
//! **M112 over USB.** RRF reads USB one line at a time and runs each command to its end, so an
//! M112 sent while a G4 or M400 is running waits behind it; moves already queued are not
//! waited for (M112 stops them where they are). [`SerialGantry::emergency_stop`] sends M112
//! without waiting for its `ok` (numbered and checksummed, since the board drops lines that
//! are not); a host that needs the machine to stop at once must cut its power. Over the HTTP
//! API M112 acts at once.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use super::{BackendError, ErrorKind, Gantry};
use crate::rrf::{gcode, parse_m114, parse_model_number, with_line_number};

/// How long to wait for each kind of command's `ok`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// Commands that answer at once (settings, queries, ports, servos).
    pub base: Duration,
    /// A move: its `ok` waits while the board's queue is full, up to one queued move.
    pub motion: Duration,
    /// G28, M400 and a G4 that may wait for the whole queue to drain first.
    pub wait: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            base: Duration::from_secs(2),
            motion: Duration::from_secs(15),
            wait: Duration::from_secs(300),
        }
    }
}

impl Timeouts {
    /// The timeout for one command. A G4's dwell is added to the wait.
    pub fn for_command(&self, cmd: &str) -> Duration {
        let code = gcode::strip_comment(cmd);
        let mut words = code.split_ascii_whitespace();
        match words.next().and_then(gcode::command) {
            Some(('G', 0 | 1)) => self.motion,
            Some(('G', 28) | ('M', 400)) => self.wait,
            Some(('G', 4)) => self.wait.saturating_add(gcode::dwell(words)),
            _ => self.base,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct SerialOptions {
    pub baud: u32,
    pub timeouts: Timeouts,
    /// How long to keep trying to re-open a port that went away.
    pub reconnect: Duration,
    /// How many times one line may be sent before the transport gives up.
    pub max_attempts: u32,
}

impl Default for SerialOptions {
    fn default() -> Self {
        SerialOptions {
            baud: 115_200,
            timeouts: Timeouts::default(),
            reconnect: Duration::from_secs(10),
            max_attempts: 5,
        }
    }
}

/// Which firmware answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    RepRapFirmware,
    /// Marlin and firmware like it: line numbers are checked and resends are asked for.
    Marlin,
}

/// The status query that probes a long command; its answer names its key.
const PROBE: &str = "M409 K\"state.status\"";
const PROBE_KEY: &str = "\"key\":\"state.status\"";

/// What the link did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Status queries sent behind a command whose `ok` was slow.
    pub probes: u64,
    pub lines: u64,
    pub resends: u64,
    pub timeouts: u64,
    /// Lost `ok`s settled by asking the board, without a resend.
    pub settled_by_query: u64,
    pub reconnects: u64,
    /// Lines that came when no line was waiting for them (an `ok` with no command, a late
    /// answer), read and dropped before the next line went out.
    pub stale: u64,
    /// Reply lines that were not text (invalid UTF-8, control bytes), dropped.
    pub garbage_lines: u64,
}

/// The longest reply line accepted. RRF's longest (an M409 of the whole object model over
/// USB) is a few kilobytes; a longer one is not a Duet talking, and is not buffered.
pub const MAX_REPLY_LINE: usize = 64 * 1024;

/// The bytes from the board, split into lines as they come, in bounded memory: a line that
/// grows past [`MAX_REPLY_LINE`] is reported once and dropped up to its end. A line ends at LF or
/// CR (RRF ends its lines with LF; CR LF gives an empty line, which is ignored).
#[derive(Debug, Default)]
struct LineBuffer {
    /// Bytes not yet split into lines: at most [`MAX_REPLY_LINE`] and one read.
    buf: Vec<u8>,
    /// The line under way is too long and is being dropped up to its end.
    skipping: bool,
}

impl LineBuffer {
    fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next line, or word that one was too long; `None` until a whole line is there.
    fn next(&mut self) -> Option<Piece> {
        loop {
            let Some(i) = self.buf.iter().position(|&b| matches!(b, b'\n' | b'\r')) else {
                if self.skipping {
                    self.buf.clear();
                } else if self.buf.len() > MAX_REPLY_LINE {
                    self.buf.clear();
                    self.skipping = true;
                    return Some(Piece::Overlong);
                }
                return None;
            };
            let mut raw: Vec<u8> = self.buf.drain(..=i).collect();
            raw.pop();
            if std::mem::take(&mut self.skipping) {
                continue;
            }
            return Some(Piece::Line(raw));
        }
    }

    /// Drops what is buffered: a partial line belongs to nothing once the board is asked
    /// again. A line being dropped for its length stays dropped up to its end.
    fn clear(&mut self) {
        self.buf.clear();
    }

    /// Whether a line has begun and not ended.
    fn partial(&self) -> bool {
        !self.buf.is_empty() || self.skipping
    }
}

/// What the byte stream from the board holds next.
#[derive(Debug, PartialEq, Eq)]
enum Piece {
    /// A line, without its line end.
    Line(Vec<u8>),
    /// A line grew past [`MAX_REPLY_LINE`]; the rest of it is dropped as it comes.
    Overlong,
}

/// A reply line as text, or `None` if it is not text: invalid UTF-8, or a control byte
/// other than a tab (a NUL-filled line, line noise, a wrong baud rate).
fn text_line(raw: &[u8]) -> Option<&str> {
    let line = std::str::from_utf8(raw).ok()?;
    (!line.chars().any(|c| c.is_control() && c != '\t')).then_some(line)
}

/// How one attempt at a line ended.
enum Answer {
    /// `ok`, with the text that came before it.
    Ok(String),
    /// Marlin asks for line `n` again.
    Resend(u64),
}

/// Whether a line whose `ok` never came took effect.
#[derive(Debug, PartialEq, Eq)]
enum Effect {
    Done,
    NotDone,
    /// Its effect cannot be seen; it is safe to send again.
    Unknown,
}

pub struct SerialGantry {
    path: String,
    port: Box<dyn serialport::SerialPort>,
    opts: SerialOptions,
    dialect: Dialect,
    next_n: u64,
    rx: LineBuffer,
    /// Bytes of garbage (lines that are not text) since the current line was sent.
    garbage: usize,
    opened: Instant,
    /// The last commanded position the board confirmed (X, Y, Z, A), where known.
    position: [Option<f64>; 4],
    pub counters: LinkCounters,
}

fn open_port(path: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, BackendError> {
    serialport::new(path, baud)
        .timeout(Duration::from_millis(20))
        .open()
        .map_err(|e| {
            BackendError::new(
                ErrorKind::Disconnected,
                format!("cannot open serial port {path}: {e}"),
            )
        })
}

impl SerialGantry {
    /// Opens the port, reads what the board says first, and asks it who it is (M115).
    pub fn open(path: &str, opts: SerialOptions) -> Result<Self, BackendError> {
        let port = open_port(path, opts.baud)?;
        let mut g = SerialGantry {
            path: path.to_owned(),
            port,
            opts,
            dialect: Dialect::RepRapFirmware,
            next_n: 1,
            rx: LineBuffer::default(),
            garbage: 0,
            opened: Instant::now(),
            position: [None; 4],
            counters: LinkCounters::default(),
        };
        g.drain(Duration::from_millis(50));
        let hello = g.send("M115")?;
        g.dialect = if hello.contains("RepRapFirmware") {
            Dialect::RepRapFirmware
        } else if hello.contains("FIRMWARE_NAME") || hello.contains("Marlin") {
            Dialect::Marlin
        } else {
            // An answer that names no firmware: a stale `ok`, or not a printer board at all.
            return Err(BackendError::new(
                ErrorKind::Fault,
                format!(
                    "serial port {path}: the answer to M115 names no firmware labrun knows ({:?})",
                    crate::diag::shown(&hello, 80)
                ),
            )
            .on_line("M115"));
        };
        if g.dialect == Dialect::RepRapFirmware {
            // From here on the board drops any line without a line number and checksum,
            // so a corrupted `N` or `*` cannot make it run a garbled line
            // (`M575 P0 S1`: USB channel, checksum required).
            g.send("M575 P0 S1")?;
        }
        if g.dialect == Dialect::Marlin {
            // Marlin numbers lines from the last M110.
            g.write_raw("M110 N0")?;
            g.read_answer(g.opts.timeouts.base)?;
            g.next_n = 1;
        }
        Ok(g)
    }

    pub fn dialect(&self) -> Dialect {
        self.dialect
    }

    /// M112 now, without waiting for its `ok` (see the module documentation for what it can
    /// and cannot do over USB). It carries a line number and checksum like every line: the
    /// board was told to drop lines without them (M575 P0 S1).
    pub fn emergency_stop(&mut self) -> Result<(), BackendError> {
        let n = self.next_n;
        self.next_n += 1;
        self.write_raw(&with_line_number(n, "M112"))
    }

    fn lost(&self, why: impl std::fmt::Display) -> BackendError {
        BackendError::new(
            ErrorKind::Disconnected,
            format!("serial port {}: {why}", self.path),
        )
    }

    fn write_raw(&mut self, text: &str) -> Result<(), BackendError> {
        let mut bytes = Vec::with_capacity(text.len() + 1);
        bytes.extend_from_slice(text.as_bytes());
        bytes.push(b'\n');
        self.port
            .write_all(&bytes)
            .and_then(|_| self.port.flush())
            .map_err(|e| self.lost(e))
    }

    /// Reads and throws away whatever arrives for `quiet` (a boot banner, a late `ok`).
    fn drain(&mut self, quiet: Duration) {
        let end = Instant::now() + quiet;
        let mut buf = [0u8; 1024];
        while Instant::now() < end {
            match self.port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    self.rx.push(&buf[..n]);
                    while self.rx.next().is_some() {}
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(_) => break,
            }
        }
        self.rx.clear();
    }

    /// Before a line goes out: reads what has already come and no line is waiting for, and
    /// drops it, so that an `ok` the board sent for no command (or twice for one) is not
    /// taken for the next line's. An `Error:` among it is the board reporting a fault by
    /// itself, which stops the run. What is still on the wire when the line goes out cannot
    /// be told from its answer (an RRF `ok` names no line): the board must not send it.
    fn discard_stale(&mut self) -> Result<(), BackendError> {
        let mut buf = [0u8; 4096];
        // Bounded: a board that floods the link forever is caught by the line's own timeout.
        for _ in 0..64 {
            while let Some(piece) = self.rx.next() {
                let Piece::Line(raw) = piece else { continue };
                let Some(line) = text_line(&raw).map(str::trim) else {
                    continue;
                };
                if line.is_empty() {
                    continue;
                }
                self.counters.stale += 1;
                if line.starts_with("Error:") && self.dialect == Dialect::RepRapFirmware {
                    return Err(BackendError::new(
                        ErrorKind::Fault,
                        format!(
                            "serial port {}: the board reported, unasked: {}",
                            self.path,
                            crate::diag::shown(line, 200)
                        ),
                    ));
                }
            }
            if !matches!(self.port.bytes_to_read(), Ok(n) if n > 0) {
                break;
            }
            match self.port.read(&mut buf) {
                Ok(n) if n > 0 => self.rx.push(&buf[..n]),
                _ => break,
            }
        }
        // A partial line left over belongs to nothing either.
        self.rx.clear();
        self.garbage = 0;
        Ok(())
    }

    /// Reads lines until `ok` (or a resend request) or the timeout. The answer's text is
    /// bounded ([`MAX_REPLY_LINE`]; past that, only a few `Error:` lines and warnings that a
    /// command is not supported are kept, so a flood of messages cannot hide a refusal); a
    /// line longer than [`MAX_REPLY_LINE`] is a fault, and lines that are not text are dropped and
    /// counted.
    fn read_answer(&mut self, timeout: Duration) -> Result<Answer, BackendError> {
        let end = Instant::now() + timeout;
        let mut text = String::new();
        let mut kept_past = 0;
        let mut buf = [0u8; 4096];
        loop {
            while let Some(piece) = self.rx.next() {
                let raw = match piece {
                    Piece::Line(raw) => raw,
                    Piece::Overlong => {
                        return Err(BackendError::new(
                            ErrorKind::Fault,
                            format!(
                                "serial port {}: the board sent a line longer than {} KiB; a Duet never does (is this the right port?)",
                                self.path,
                                MAX_REPLY_LINE / 1024
                            ),
                        ))
                    }
                };
                let Some(line) = text_line(&raw) else {
                    self.garbage += raw.len();
                    self.counters.garbage_lines += 1;
                    continue;
                };
                let line = line.trim();
                if line == "ok" || line.starts_with("ok ") {
                    return Ok(Answer::Ok(text));
                }
                let resend = line
                    .strip_prefix("Resend:")
                    .or_else(|| line.strip_prefix("rs "))
                    .and_then(|n| n.trim().parse::<u64>().ok());
                if let Some(n) = resend {
                    if self.dialect == Dialect::Marlin {
                        // Marlin follows a resend request with its own `ok`: read it.
                        let _ = self.read_ok_after_resend(end);
                        return Ok(Answer::Resend(n));
                    }
                    return Err(BackendError::new(
                        ErrorKind::Fault,
                        format!(
                            "serial port {}: the board asked for line {n} again (`{}`), but RepRapFirmware never asks for resends: is it another firmware?",
                            self.path,
                            crate::diag::shown(line, 80)
                        ),
                    ));
                }
                // Past the bound, only what makes the answer a refusal is kept, and only so
                // much of it.
                let refusal = line.starts_with("Error:")
                    || (line.starts_with("Warning:") && line.contains("not supported"));
                let keep = text.len() + line.len() < MAX_REPLY_LINE || (refusal && kept_past < 16);
                if !line.is_empty() && keep {
                    if text.len() + line.len() >= MAX_REPLY_LINE {
                        kept_past += 1;
                    }
                    if !text.is_empty() {
                        text.push('\n');
                    }
                    text.push_str(line);
                }
            }
            let now = Instant::now();
            if now >= end {
                let mut why = format!("no `ok` within {:.1} s", timeout.as_secs_f64());
                if self.garbage > 0 {
                    why.push_str(&format!(
                        "; {} bytes came that are not text (a wrong baud rate, or a noisy cable?)",
                        self.garbage
                    ));
                }
                if self.rx.partial() {
                    why.push_str("; a line the board began never ended");
                }
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!("serial port {}: {why}", self.path),
                ));
            }
            match self.port.read(&mut buf) {
                Ok(0) => return Err(self.lost("the port closed")),
                Ok(n) => self.rx.push(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.lost(e)),
            }
        }
    }

    /// Waits for a line's `ok`. A command that may take long (a move behind a full queue,
    /// M400, G4, G28) is probed: after the base timeout a status query goes out behind it.
    /// RRF reads one line at a time, so the query's answer comes only once the command has
    /// finished; if it comes without the command's own `ok` before it, that `ok` was lost
    /// (or the line never arrived), and the caller settles which. So a lost `ok` costs the
    /// base timeout, not the longest a command could take.
    fn wait_answer(&mut self, timeout: Duration) -> Result<Answer, BackendError> {
        let base = self.opts.timeouts.base;
        if timeout <= base || self.dialect != Dialect::RepRapFirmware {
            return self.read_answer(timeout);
        }
        match self.read_answer(base) {
            Err(e) if e.kind == ErrorKind::Timeout => {}
            other => return other,
        }
        self.counters.probes += 1;
        let n = self.next_n;
        self.next_n += 1;
        self.write_raw(&with_line_number(n, PROBE))?;
        let rest = timeout.saturating_sub(base);
        match self.read_answer(rest)? {
            Answer::Ok(text) if text.contains(PROBE_KEY) => Err(BackendError::new(
                ErrorKind::Timeout,
                format!("serial port {}: the `ok` was lost", self.path),
            )),
            Answer::Ok(text) => {
                // The command's own (late) `ok`; the probe's follows.
                let _ = self.read_answer(base);
                Ok(Answer::Ok(text))
            }
            other => Ok(other),
        }
    }

    fn read_ok_after_resend(&mut self, end: Instant) -> Result<(), BackendError> {
        let left = end.saturating_duration_since(Instant::now());
        match self.read_answer(left.min(self.opts.timeouts.base))? {
            Answer::Ok(_) | Answer::Resend(_) => Ok(()),
        }
    }

    /// Re-opens the port after it went away, for up to `opts.reconnect`.
    fn reconnect(&mut self) -> Result<(), BackendError> {
        let end = Instant::now() + self.opts.reconnect;
        let mut last = String::new();
        while Instant::now() < end {
            match open_port(&self.path, self.opts.baud) {
                Ok(p) => {
                    self.port = p;
                    self.rx = LineBuffer::default();
                    self.counters.reconnects += 1;
                    if self.dialect == Dialect::RepRapFirmware {
                        // A board that reset has forgotten that checksums are required.
                        let _ = self.query("M575 P0 S1");
                    }
                    return Ok(());
                }
                Err(e) => last = e.message,
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(self.lost(format!(
            "gone, and not back within {:.0} s ({last})",
            self.opts.reconnect.as_secs_f64()
        )))
    }

    /// One query, sent as carefully as any line, its answer's text.
    fn query(&mut self, cmd: &str) -> Option<String> {
        self.discard_stale().ok()?;
        for _ in 0..3 {
            let n = self.next_n;
            self.next_n += 1;
            if self.write_raw(&with_line_number(n, cmd)).is_err() {
                return None;
            }
            match self.read_answer(self.opts.timeouts.base) {
                Ok(Answer::Ok(text)) => return Some(text),
                Ok(Answer::Resend(_)) => continue,
                Err(e) if e.kind == ErrorKind::Timeout => continue,
                Err(_) => return None,
            }
        }
        None
    }

    /// Did a line whose `ok` never came take effect? Asks the board.
    fn effect(&mut self, cmd: &str) -> Effect {
        let words: Vec<&str> = cmd.split_ascii_whitespace().collect();
        match words.first().map(|w| w.to_ascii_uppercase()).as_deref() {
            Some("G0" | "G1") => {
                let targets = axis_targets(&words[1..]);
                if targets.iter().all(Option::is_none) {
                    return Effect::Unknown;
                }
                let Some(at) = self.query("M114").and_then(|t| parse_m114(&t)) else {
                    return Effect::Unknown;
                };
                let reached = targets
                    .iter()
                    .zip(at)
                    .all(|(t, a)| t.is_none_or(|t| (t - a).abs() < 5e-4));
                if reached {
                    Effect::Done
                } else {
                    Effect::NotDone
                }
            }
            Some("M42") => {
                let p = word_value(&words[1..], 'P');
                let s = word_value(&words[1..], 'S');
                let (Some(p), Some(s)) = (p, s) else {
                    return Effect::Unknown;
                };
                let key = format!("M409 K\"state.gpOut[{}].pwm\"", p as u32);
                let Some(v) = self.query(&key).and_then(|t| parse_model_number(&t)) else {
                    return Effect::Unknown;
                };
                let want = if s > 1.0 { s / 255.0 } else { s };
                if (v - want).abs() < 1e-3 {
                    Effect::Done
                } else {
                    Effect::NotDone
                }
            }
            _ => Effect::Unknown,
        }
    }

    fn note_position(&mut self, cmd: &str) {
        let words: Vec<&str> = cmd.split_ascii_whitespace().collect();
        if matches!(
            words.first().map(|w| w.to_ascii_uppercase()).as_deref(),
            Some("G0" | "G1")
        ) {
            for (slot, t) in self.position.iter_mut().zip(axis_targets(&words[1..])) {
                if t.is_some() {
                    *slot = t;
                }
            }
        }
    }
}

/// X, Y, Z, A targets named in a move's words.
fn axis_targets(words: &[&str]) -> [Option<f64>; 4] {
    let mut t = [None; 4];
    for (i, letter) in ['X', 'Y', 'Z', 'A'].into_iter().enumerate() {
        t[i] = word_value(words, letter);
    }
    t
}

fn word_value(words: &[&str], letter: char) -> Option<f64> {
    words.iter().find_map(|w| {
        let mut c = w.chars();
        let first = c.next()?;
        (first.eq_ignore_ascii_case(&letter))
            .then(|| c.as_str().parse::<f64>().ok())
            .flatten()
            .filter(|v| v.is_finite())
    })
}

impl Gantry for SerialGantry {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let timeout = self.opts.timeouts.for_command(line);
        self.discard_stale().map_err(|e| e.on_line(line))?;
        let mut n = self.next_n;
        self.next_n += 1;
        let mut attempts = 0;
        let mut last = String::new();
        loop {
            attempts += 1;
            if attempts > self.opts.max_attempts {
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!(
                        "serial port {}: `{line}` was not acknowledged after {} attempts ({last})",
                        self.path, self.opts.max_attempts
                    ),
                )
                .on_line(line));
            }
            if attempts > 1 {
                self.counters.resends += 1;
            }
            self.counters.lines += 1;
            let sent = self.write_raw(&with_line_number(n, line));
            let answer = match sent {
                Ok(()) => self.wait_answer(timeout),
                Err(e) => Err(e),
            };
            match answer {
                Ok(Answer::Ok(text)) => {
                    self.note_position(line);
                    return super::interpret(&text, line);
                }
                Ok(Answer::Resend(k)) => {
                    // One line is in flight: Marlin asks for it (it did not take it), or for
                    // the one after (it took it already, and its `ok` was lost).
                    if k == n + 1 {
                        self.counters.settled_by_query += 1;
                        self.note_position(line);
                        return Ok(String::new());
                    }
                    if k != n {
                        return Err(BackendError::new(
                            ErrorKind::Fault,
                            format!("the board asked for line {k}, but line {n} was the last sent"),
                        )
                        .on_line(line));
                    }
                }
                Err(e) if e.kind == ErrorKind::Timeout && self.dialect == Dialect::Marlin => {
                    // Marlin checks line numbers, so the same line again settles it: run if
                    // it never arrived, `Resend:` the next if it did.
                    self.counters.timeouts += 1;
                    last = e.message;
                    self.drain(Duration::from_millis(20));
                }
                Err(e) if e.kind == ErrorKind::Disconnected => {
                    self.reconnect().map_err(|e| e.on_line(line))?;
                    if self.effect(line) == Effect::Done {
                        self.counters.settled_by_query += 1;
                        self.note_position(line);
                        return Ok(String::new());
                    }
                }
                Err(e) if e.kind == ErrorKind::Timeout => {
                    self.counters.timeouts += 1;
                    last = e.message;
                    // A late `ok` must not be taken for the query's.
                    self.drain(Duration::from_millis(20));
                    match self.effect(line) {
                        Effect::Done => {
                            self.counters.settled_by_query += 1;
                            self.note_position(line);
                            return Ok(String::new());
                        }
                        Effect::NotDone | Effect::Unknown => {}
                    }
                    // A resend: RRF does not care about the number; Marlin wants the next.
                    if self.dialect == Dialect::RepRapFirmware {
                        n = self.next_n;
                        self.next_n += 1;
                    }
                }
                Err(e) => return Err(e.on_line(line)),
            }
        }
    }

    fn clock(&self) -> f64 {
        self.opened.elapsed().as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeouts_follow_the_command() {
        let t = Timeouts {
            base: Duration::from_secs(1),
            motion: Duration::from_secs(5),
            wait: Duration::from_secs(60),
        };
        assert_eq!(t.for_command("M42 P0 S1"), Duration::from_secs(1));
        assert_eq!(t.for_command("G1 X10 F6000"), Duration::from_secs(5));
        assert_eq!(t.for_command("g28"), Duration::from_secs(60));
        assert_eq!(t.for_command("G4 S124"), Duration::from_secs(184));
        assert_eq!(t.for_command("G4 P250"), Duration::from_millis(60_250));
        assert_eq!(t.for_command("G4 S-5"), Duration::from_secs(60));
        assert_eq!(t.for_command("G4 Snan"), Duration::from_secs(60));
    }

    #[test]
    fn reply_lines_are_bounded() {
        let mut b = LineBuffer::default();
        b.push(b"ok\r\nX:1\n\xff\n");
        assert_eq!(b.next(), Some(Piece::Line(b"ok".to_vec())));
        assert_eq!(b.next(), Some(Piece::Line(Vec::new())));
        assert_eq!(b.next(), Some(Piece::Line(b"X:1".to_vec())));
        assert_eq!(b.next(), Some(Piece::Line(vec![0xff])));
        assert_eq!(b.next(), None);
        // A megabyte without a line end, a kilobyte at a time: reported once, never held.
        let chunk = [b'x'; 1024];
        let mut overlong = 0;
        for _ in 0..1024 {
            b.push(&chunk);
            while let Some(p) = b.next() {
                assert_eq!(p, Piece::Overlong);
                overlong += 1;
            }
            assert!(b.buf.len() <= MAX_REPLY_LINE + chunk.len());
        }
        assert_eq!(overlong, 1);
        assert!(b.partial());
        // Its end, and the next line, which is not glued to it.
        b.push(b"xxxx\nok\n");
        assert_eq!(b.next(), Some(Piece::Line(b"ok".to_vec())));
        assert!(!b.partial());
        assert_eq!(text_line(b"ok"), Some("ok"));
        assert_eq!(text_line(b"\0\0ok"), None);
        assert_eq!(text_line(b"\xffok"), None);
        assert_eq!(text_line(b"echo:\tbusy"), Some("echo:\tbusy"));
    }

    #[test]
    fn axis_targets_are_read_from_a_move() {
        assert_eq!(
            axis_targets(&["X10", "Z160", "F3000"]),
            [Some(10.0), None, Some(160.0), None]
        );
        assert_eq!(word_value(&["Xnan"], 'X'), None);
    }
}
