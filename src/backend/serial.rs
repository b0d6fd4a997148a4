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
//! **M112 over USB.** RRF reads USB one line at a time and runs each command to its end, so an
//! M112 sent while a G4 or M400 is running waits behind it; moves already queued are not
//! waited for (M112 stops them where they are). [`SerialGantry::emergency_stop`] sends M112
//! without waiting for its `ok` (numbered and checksummed, since the board drops lines that
//! are not); a host that needs the machine to stop at once must cut its power. Over the HTTP
//! API M112 acts at once.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use super::{BackendError, ErrorKind, Gantry};
use crate::sim::with_line_number;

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
        let code = super::gcode::strip_comment(cmd);
        let mut words = code.split_ascii_whitespace();
        match words.next().and_then(super::gcode::command) {
            Some(('G', 0 | 1)) => self.motion,
            Some(('G', 28) | ('M', 400)) => self.wait,
            Some(('G', 4)) => self.wait.saturating_add(super::gcode::dwell(words)),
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
    rx: Vec<u8>,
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
            rx: Vec::new(),
            opened: Instant::now(),
            position: [None; 4],
            counters: LinkCounters::default(),
        };
        g.drain(Duration::from_millis(50));
        let hello = g.send("M115")?;
        g.dialect = if hello.contains("RepRapFirmware") {
            Dialect::RepRapFirmware
        } else {
            Dialect::Marlin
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
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(_) => break,
            }
        }
        self.rx.clear();
    }

    /// Reads lines until `ok` (or a resend request) or the timeout. A reply line longer
    /// than 64 KiB is cut: a board never sends one, so it is garbage.
    fn read_answer(&mut self, timeout: Duration) -> Result<Answer, BackendError> {
        const MAX_REPLY: usize = 1 << 16;
        let end = Instant::now() + timeout;
        let mut text = String::new();
        let mut buf = [0u8; 1024];
        loop {
            while let Some(i) = self.rx.iter().position(|&b| b == b'\n') {
                let raw: Vec<u8> = self.rx.drain(..=i).collect();
                let line = String::from_utf8_lossy(&raw);
                let line = line.trim_end_matches(['\r', '\n']).trim_start();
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
                }
                if !line.is_empty() && text.len() < MAX_REPLY {
                    if !text.is_empty() {
                        text.push('\n');
                    }
                    text.push_str(line);
                }
            }
            if self.rx.len() > MAX_REPLY {
                self.rx.clear();
            }
            let now = Instant::now();
            if now >= end {
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!(
                        "serial port {}: no `ok` within {:.1} s",
                        self.path,
                        timeout.as_secs_f64()
                    ),
                ));
            }
            match self.port.read(&mut buf) {
                Ok(0) => return Err(self.lost("the port closed")),
                Ok(n) => self.rx.extend_from_slice(&buf[..n]),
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
                    self.rx.clear();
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

/// The user position from an M114 reply: `X:1.000 Y:2.000 Z:3.000 A:0.000 E:0.000 Count …`.
pub(crate) fn parse_m114(text: &str) -> Option<[f64; 4]> {
    let mut at = [None; 4];
    for w in text.split_ascii_whitespace() {
        if w.starts_with("Count") {
            break;
        }
        let Some((k, v)) = w.split_once(':') else {
            continue;
        };
        let i = match k {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            "A" => 3,
            _ => continue,
        };
        at[i] = v.parse::<f64>().ok();
    }
    Some([at[0]?, at[1]?, at[2]?, at[3].unwrap_or(0.0)])
}

/// The number in an M409 reply's `result`.
fn parse_model_number(text: &str) -> Option<f64> {
    let v: serde_json::Value = serde_json::from_str(text.trim()).ok()?;
    v.get("result")?.as_f64()
}

impl Gantry for SerialGantry {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let timeout = self.opts.timeouts.for_command(line);
        let mut n = self.next_n;
        self.next_n += 1;
        let mut attempts = 0;
        loop {
            attempts += 1;
            if attempts > self.opts.max_attempts {
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!(
                        "serial port {}: `{line}` was not acknowledged after {} attempts",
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
    fn replies_parse() {
        assert_eq!(
            parse_m114("X:1.500 Y:2.000 Z:160.000 A:0.000 E:0.000 Count 1 2 3 4 Machine 9 9 9 9"),
            Some([1.5, 2.0, 160.0, 0.0])
        );
        assert_eq!(parse_m114("garbage"), None);
        assert_eq!(
            parse_model_number("{\"key\":\"state.gpOut[0].pwm\",\"flags\":\"\",\"result\":1}"),
            Some(1.0)
        );
        assert_eq!(parse_model_number("{\"result\":null}"), None);
        assert_eq!(
            axis_targets(&["X10", "Z160", "F3000"]),
            [Some(10.0), None, Some(160.0), None]
        );
        assert_eq!(word_value(&["Xnan"], 'X'), None);
    }
}
