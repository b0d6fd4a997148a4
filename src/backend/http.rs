//! A Duet on the network: [`HttpGantry`] drives a board running RepRapFirmware 3 in
//! standalone mode through its HTTP API (`rr_connect`, `rr_gcode`, `rr_model`, `rr_reply`,
//! `rr_disconnect`), the way Duet Web Control does. The served simulator's camera and
//! operator, which a real Duet does not have, are reached from `server::client`.
//!
//! # How `send` knows a line has run
//!
//! `rr_gcode` only puts the text into the board's HTTP input buffer (256 bytes) and answers
//! `{"buff":N}` at once; the line runs when the HTTP channel gets to it, and may run for
//! minutes (G28, M400, G4). So after `rr_gcode`, [`HttpGantry`] polls
//! `rr_model?flags=d99fn` (the live values Duet Web Control polls too) until the HTTP
//! channel, `inputs[i]` with `name` `"HTTP"`, shows that the line is done:
//!
//! - `lineNumber` has reached the line: RRF counts every line a channel reads that has no
//!   `N` word (`StringParser::LineFinished`), so the first poll after the line was read
//!   shows the count one higher than before it was sent. Lines are sent without `N` for
//!   that reason (TCP needs no line numbers).
//! - `state` is `"idle"`: the channel is not `"executing"`, `"waiting"` (M400, G4, a move
//!   waiting for queue space) or `"reading"` (`GCodeBuffer::GetStateText`). A channel that
//!   is `"awaitingAcknowledgement"` (a blocking M291, should the firmware block on it) has
//!   done its part too: the rest is the operator's, whom the executor calls next.
//! - `inMacro` is false: G28 runs `homeall.g`, and while a macro runs, `lineNumber` counts
//!   the macro's lines and the channel is idle between them.
//!
//! The polls back off from 2 ms to 50 ms, but a `G4` is polled at its expected end and
//! then from 2 ms again: a spin held in 2 s slices would otherwise lose up to a poll
//! interval between two slices, with the centrifuge on (`cargo bench --bench link --
//! slicing`: 40.8 ms a slice before, 1.1 ms after).
//!
//! While it waits, each poll that shows `seqs.reply` moved fetches `rr_reply`. On the HTTP
//! channel RRF sends a reply for every command, an empty one included
//! (`GCodes::HandleReplyPreserveResult`: "DWC expects a reply from every code"), and an
//! error reads `Error: G1: insufficient axes homed`. The reply is judged as the USB
//! transport's (`super::interpret`): `Error:` is [`ErrorKind::Rejected`], as is a warning that a
//! command is not supported. How long to wait depends on the command ([`Timeouts`]): G28,
//! M400 and G4 (its dwell plus a margin) may take long, anything else should not. No answer
//! in time is [`ErrorKind::Timeout`], a refused or reset connection
//! [`ErrorKind::Disconnected`], and the board saying `halted` while the line has not run
//! [`ErrorKind::Fault`].
//!
//! This assumes nothing else sends G-code over HTTP while labrun runs (Duet Web Control may
//! watch): another client's lines would count in `lineNumber` too.
//!
//! # Sessions
//!
//! `rr_connect?password=…&sessionKey=yes` opens a session; its key goes back in the
//! `X-Session-Key` header of every request. RRF forgets a session after `sessionTimeout`
//! (8 s) without a request from it and answers 401. Before a line, if no request went out
//! for half that time, [`HttpGantry`] asks for `rr_model?key=seqs`, and on a 401 it logs in
//! again (once) before it sends anything: a line is never sent on a session that may be
//! gone. A second 401 in a row is [`ErrorKind::Disconnected`]. A 401 while a line runs means
//! the reply to it is lost (RRF drops replies when it has no session), so after logging in
//! again the line counts as timed out: the executor sends it again, which is safe for
//! labrun's absolute lines.
//!
//! # M112 over HTTP and over USB
//!
//! Over HTTP, M112 acts as soon as `rr_gcode` stores it: `NetworkGCodeInput::Put` scans
//! every character for an M112 at the start of a line (`CheckForUrgentCommand`), runs the
//! emergency stop from the network task and empties the HTTP input, so it does not wait
//! behind a G4, an M400 or a homing move that the HTTP channel is running, nor behind
//! lines still in the buffer, which are dropped. What it cannot do:
//!
//! - reach a board the network cannot: the very case in which a stop may be needed. It is
//!   no substitute for a hardware emergency stop.
//! - pass without a session: a 401 drops it. [`HttpGantry::emergency_stop`] logs in again
//!   first if needed, which costs a round trip.
//! - pass when the HTTP input has no room for it: `Put` refuses the whole request
//!   (`{"err":1}`) before it scans it, so M112 is sent alone, and again until it fits.
//! - answer: it is taken out of the input before the channel sees it, so it gets no reply
//!   and no line number. [`HttpGantry::emergency_stop`] watches `state.status` turn
//!   `"halted"` instead.
//! - be undone: the board needs M999 (a reset: the network and every session go away).
//!
//! Over USB the host writes M112 like any line. On a Duet 2 the USB input is scanned for it
//! too as it is read in (`BufferedStreamGCodeInput::Spin`), but only when that buffer has
//! 128 bytes free; on boards whose USB driver buffers itself (SAME5x, `StreamGCodeInput`)
//! M112 is read only when the USB channel gets to it, after the command it is running. And
//! labrun's serial transport writes one line and waits for its `ok`, so it has no way to
//! send M112 while a long command runs.

use std::time::{Duration, Instant};

use serde_json::Value;

use super::{interpret, BackendError, ErrorKind, Gantry};
use crate::rrf::{gcode, is_emergency_stop, INPUT_BUFFER};

/// RRF's session timeout when the board does not say (`HttpSessionTimeout`).
pub const DEFAULT_SESSION_TIMEOUT: Duration = Duration::from_secs(8);

/// Longest wait between two polls while a line runs.
const MAX_POLL_INTERVAL: Duration = Duration::from_millis(50);
/// The first wait, doubled after each poll up to [`MAX_POLL_INTERVAL`]; after a dwell's
/// expected end the doubling starts again from here.
const FIRST_POLL: Duration = Duration::from_millis(2);

/// When a `G4` sent now should end (its dwell from now; a wait for queued moves first
/// may make it later), or `None` for any other line.
fn dwell_end(line: &str) -> Option<Instant> {
    Instant::now().checked_add(gcode::dwell_of(line)?)
}

/// How long each kind of line may take before it counts as timed out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Timeouts {
    /// A line not named below. A move is done when it is queued, but may wait for room in
    /// the board's move queue. Default 30 s.
    pub line: Duration,
    /// G28: homing runs `homeall.g`, every axis to its endstop and back. Default 180 s.
    pub homing: Duration,
    /// M400: waits until every queued move has ended. Default 120 s.
    pub wait: Duration,
    /// G4 waits as M400 does, then dwells: it may take `wait` plus its dwell plus this.
    /// Default 30 s.
    pub dwell_margin: Duration,
    /// One HTTP request and its answer. Default 5 s.
    pub request: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            line: Duration::from_secs(30),
            homing: Duration::from_secs(180),
            wait: Duration::from_secs(120),
            dwell_margin: Duration::from_secs(30),
            request: Duration::from_secs(5),
        }
    }
}

impl Timeouts {
    /// How long `line` may take, from when it is sent until it has run.
    pub fn for_line(&self, line: &str) -> Duration {
        if let Some(d) = gcode::dwell_of(line) {
            return self
                .wait
                .saturating_add(d)
                .saturating_add(self.dwell_margin);
        }
        let code = gcode::strip_comment(line);
        match code.split_whitespace().next().and_then(gcode::command) {
            Some(('G', 28)) => self.homing,
            Some(('M', 400)) => self.wait,
            _ => self.line,
        }
    }
}

/// `d` from now, or as far as an `Instant` goes.
fn deadline_after(d: Duration) -> Instant {
    let now = Instant::now();
    now.checked_add(d)
        .unwrap_or_else(|| now + Duration::from_secs(365 * 24 * 3600))
}

/// Percent-encodes a query value. RRF decodes only upper-case hex digits (`%3B`, not `%3b`)
/// and turns `+` into a space, so everything but the unreserved characters is encoded.
pub(crate) fn encode(text: &str) -> String {
    use percent_encoding::{utf8_percent_encode, NON_ALPHANUMERIC};
    const UNRESERVED: &percent_encoding::AsciiSet = &NON_ALPHANUMERIC
        .remove(b'-')
        .remove(b'.')
        .remove(b'_')
        .remove(b'~');
    utf8_percent_encode(text, UNRESERVED).to_string()
}

/// `http://host[:port]` from what the user typed (`host`, `host:port`, with or without the
/// scheme and a trailing slash).
pub(crate) fn base_url(url: &str) -> Result<String, BackendError> {
    let url = url.trim().trim_end_matches('/');
    if url.is_empty() {
        return Err(BackendError::new(
            ErrorKind::Rejected,
            "no board address given",
        ));
    }
    if url.starts_with("https://") {
        return Err(BackendError::new(
            ErrorKind::Rejected,
            format!("`{url}`: a Duet serves plain HTTP; use http://"),
        ));
    }
    let bare = url.strip_prefix("http://").unwrap_or(url);
    if bare.is_empty() || bare.contains(['/', '?', '#', ' ']) {
        return Err(BackendError::new(
            ErrorKind::Rejected,
            format!("`{url}` is not a board address (host or host:port)"),
        ));
    }
    Ok(format!("http://{bare}"))
}

pub(crate) fn agent(timeout: Duration) -> ureq::Agent {
    ureq::AgentBuilder::new()
        .timeout_connect(timeout)
        .timeout_read(timeout)
        .timeout_write(timeout)
        // RRF closes every connection after its answer, and a pooled connection to a
        // server that went away would only hang.
        .max_idle_connections(0)
        .redirects(0)
        .build()
}

/// A failure below HTTP: a timeout is [`ErrorKind::Timeout`], anything else (refused, reset,
/// no route) [`ErrorKind::Disconnected`].
pub(crate) fn transport_error(what: &str, t: &ureq::Transport) -> BackendError {
    let mut timed_out = false;
    let mut source = std::error::Error::source(t);
    while let Some(e) = source {
        if let Some(io) = e.downcast_ref::<std::io::Error>() {
            timed_out |= matches!(
                io.kind(),
                std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
            );
        }
        source = e.source();
    }
    let kind = if timed_out {
        ErrorKind::Timeout
    } else {
        ErrorKind::Disconnected
    };
    BackendError::new(kind, format!("{what} failed: {t}"))
}

pub(crate) fn read_error(what: &str, e: &std::io::Error) -> BackendError {
    let kind = if matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
    ) {
        ErrorKind::Timeout
    } else {
        ErrorKind::Disconnected
    };
    BackendError::new(kind, format!("{what}: reading the answer failed: {e}"))
}

/// Why a request to the board did not give an answer to use.
enum Fail {
    /// 401: no session, or it has expired.
    Unauthorized,
    /// 503: the board is short of output buffers; nothing happened, try again.
    Busy,
    /// Any other failure, with its kind and message.
    Other(BackendError),
}

/// The board is out of buffers: wait a poll interval and try again, until `deadline`.
fn wait_while_busy(deadline: Instant, what: &str) -> Result<(), BackendError> {
    if Instant::now() >= deadline {
        return Err(Fail::Busy.into_error(what));
    }
    std::thread::sleep(MAX_POLL_INTERVAL);
    Ok(())
}

impl Fail {
    fn into_error(self, what: &str) -> BackendError {
        match self {
            Fail::Unauthorized => BackendError::new(
                ErrorKind::Disconnected,
                format!("{what}: the board refused the session (401)"),
            ),
            Fail::Busy => BackendError::new(
                ErrorKind::Timeout,
                format!("{what}: the board is out of buffers (503)"),
            ),
            Fail::Other(e) => e,
        }
    }
}

/// What one poll of the live object model says.
#[derive(Debug, Clone)]
struct Status {
    reply_seq: u64,
    /// `state.status`: `idle`, `busy`, `halted`, …
    status: String,
    line_number: i64,
    /// The HTTP channel's `state`.
    state: String,
    in_macro: bool,
}

impl Status {
    /// Has the HTTP channel read line `target` and finished everything it read?
    ///
    /// A channel that awaits the acknowledgement of a blocking message box (M291 S2 or S3,
    /// if the firmware blocks on it) has done all it can: the rest is the operator's, whom
    /// the executor calls once the line is acknowledged.
    fn done(&self, target: i64) -> bool {
        self.line_number >= target
            && matches!(self.state.as_str(), "idle" | "awaitingAcknowledgement")
            && !self.in_macro
    }
}

/// A 401 on a session just opened again.
fn refused_again(what: &str) -> BackendError {
    BackendError::new(
        ErrorKind::Disconnected,
        format!("{what}: the board refused a session it had just opened (401)"),
    )
}

/// A Duet running RepRapFirmware 3, over its HTTP API. See the module documentation.
pub struct HttpGantry {
    base: String,
    password: String,
    agent: ureq::Agent,
    timeouts: Timeouts,
    session_key: Option<u32>,
    session_timeout: Duration,
    board_type: String,
    /// Index of the HTTP channel in `inputs`.
    http_input: usize,
    /// Whether the live report (`flags=d99fn`) carries `inputs`; if not, each poll asks for
    /// `inputs` as well.
    live_inputs: bool,
    started: Instant,
    last_request: Instant,
    /// The HTTP channel's `lineNumber` when it last finished a line.
    line_number: i64,
    /// `seqs.reply` as last polled, and when `rr_reply` was last read.
    reply_seq: u64,
    fetched_seq: u64,
    reconnects: usize,
}

impl HttpGantry {
    /// Logs in to the board at `url` (`http://host[:port]`, or just the host) with its
    /// password (empty if it has none), with the default [`Timeouts`].
    pub fn connect(url: &str, password: &str) -> Result<HttpGantry, BackendError> {
        HttpGantry::connect_with(url, password, Timeouts::default())
    }

    /// The same with these timeouts.
    pub fn connect_with(
        url: &str,
        password: &str,
        timeouts: Timeouts,
    ) -> Result<HttpGantry, BackendError> {
        let base = base_url(url)?;
        let now = Instant::now();
        let mut g = HttpGantry {
            base,
            password: password.to_owned(),
            agent: agent(timeouts.request),
            timeouts,
            session_key: None,
            session_timeout: DEFAULT_SESSION_TIMEOUT,
            board_type: String::new(),
            http_input: 0,
            live_inputs: true,
            started: now,
            last_request: now,
            line_number: 0,
            reply_seq: 0,
            fetched_seq: 0,
            reconnects: 0,
        };
        g.login()?;
        g.find_http_input()?;
        g.rebase()?;
        // Whatever the board said before this session is not an answer to anything sent.
        let _ = g.fetch_reply();
        g.fetched_seq = g.reply_seq;
        g.started = Instant::now();
        Ok(g)
    }

    /// The board's `boardType`, as `rr_connect` gave it (`duetethernet102`, …).
    pub fn board_type(&self) -> &str {
        &self.board_type
    }

    /// The session timeout the board announced.
    pub fn session_timeout(&self) -> Duration {
        self.session_timeout
    }

    /// How many times the session was opened again after the board forgot it.
    pub fn reconnects(&self) -> usize {
        self.reconnects
    }

    /// The URL of the board, `http://host[:port]`.
    pub fn url(&self) -> &str {
        &self.base
    }

    /// Ends the session (`rr_disconnect`). RRF would forget it after its timeout anyway.
    pub fn disconnect(mut self) -> Result<(), BackendError> {
        let what = format!("GET {}/rr_disconnect", self.base);
        let v = self
            .get_json("/rr_disconnect")
            .map_err(|f| f.into_error(&what))?;
        match v["err"].as_i64() {
            Some(0) => Ok(()),
            _ => Err(BackendError::new(
                ErrorKind::Disconnected,
                format!("{what}: the board did not know the session: {v}"),
            )),
        }
    }

    /// Emergency stop: sends M112 alone and waits until the board reports `halted`. See the
    /// module documentation for what this can and cannot do over HTTP.
    pub fn emergency_stop(&mut self) -> Result<(), BackendError> {
        let deadline = deadline_after(self.timeouts.line);
        self.keep_alive()?;
        self.queue_line("M112", deadline)?;
        let what = format!("M112 to {}", self.base);
        let mut delay = Duration::from_millis(2);
        loop {
            let s = self.poll_once(&what)?;
            if s.status == "halted" {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!(
                        "{what}: the board did not report `halted` in time (it says `{}`)",
                        s.status
                    ),
                ));
            }
            std::thread::sleep(delay);
            delay = (delay * 2).min(MAX_POLL_INTERVAL);
        }
    }

    fn send_line(&mut self, line: &str) -> Result<String, BackendError> {
        let line = line.trim_end_matches(['\r', '\n']);
        if line.contains(['\n', '\r', '\0']) {
            return Err(BackendError::new(
                ErrorKind::Rejected,
                format!("{line:?} holds a line break: the gantry takes one line at a time"),
            ));
        }
        let body = line.trim_start_matches(|c: char| c <= ' ');
        if body.is_empty() {
            // RRF drops blank input without counting it: nothing to send, nothing to wait for.
            return Ok(String::new());
        }
        if line.len() + 1 > INPUT_BUFFER {
            return Err(BackendError::new(
                ErrorKind::Rejected,
                format!(
                    "`{line}` is {} bytes: RRF's HTTP input takes at most {}",
                    line.len(),
                    INPUT_BUFFER - 2
                ),
            ));
        }
        if body.starts_with(['N', 'n']) && body[1..].starts_with(|c: char| c.is_ascii_digit()) {
            return Err(BackendError::new(
                ErrorKind::Rejected,
                format!("`{line}`: no line numbers over HTTP; the board counts the HTTP channel's lines, and labrun watches that count"),
            ));
        }
        if is_emergency_stop(body) {
            return self.emergency_stop().map(|()| String::new());
        }

        let deadline = deadline_after(self.timeouts.for_line(body));
        self.keep_alive()?;
        if self.fetched_seq != self.reply_seq {
            // Something was said since the last line ran that is no answer to this one.
            let _ = self.fetch_reply();
            self.fetched_seq = self.reply_seq;
        }
        let target = self.queue_line(line, deadline)?;
        // A dwell ends when it says: the polls meet its end, so that a spin held in slices
        // loses no more than a round trip between two of them.
        let mut due = dwell_end(body);
        let what = format!("`{line}` on {}", self.base);
        let mut text = String::new();
        let mut delay = FIRST_POLL;
        loop {
            let s = match self.poll() {
                Ok(s) => s,
                Err(Fail::Unauthorized) => return Err(self.lost_session(&what)),
                Err(Fail::Busy) => {
                    wait_while_busy(deadline, &what)?;
                    continue;
                }
                Err(Fail::Other(e)) => return Err(e),
            };
            if s.line_number < self.line_number {
                return Err(BackendError::new(
                    ErrorKind::Disconnected,
                    format!(
                        "{what}: the board reset (its HTTP line count went back from {} to {})",
                        self.line_number, s.line_number
                    ),
                ));
            }
            if s.reply_seq != self.fetched_seq {
                match self.fetch_reply() {
                    Ok(t) => {
                        text.push_str(&t);
                        self.fetched_seq = s.reply_seq;
                    }
                    Err(Fail::Unauthorized) => return Err(self.lost_session(&what)),
                    // Out of buffers: the reply stays on the board for the next poll.
                    Err(Fail::Busy) => {
                        wait_while_busy(deadline, &what)?;
                        continue;
                    }
                    Err(Fail::Other(e)) => return Err(e),
                }
            }
            if s.done(target) {
                self.line_number = s.line_number;
                break;
            }
            if s.status == "halted" {
                return Err(BackendError::new(
                    ErrorKind::Fault,
                    format!("{what}: the board is halted (emergency stop) and did not run the line; reset it with M999"),
                ));
            }
            if Instant::now() >= deadline {
                return Err(BackendError::new(
                    ErrorKind::Timeout,
                    format!(
                        "{what}: not done after {:.1} s (the HTTP channel is `{}` at line {}, waiting for line {target})",
                        self.timeouts.for_line(body).as_secs_f64(),
                        s.state,
                        s.line_number
                    ),
                ));
            }
            match due.map(|t| t.saturating_duration_since(Instant::now())) {
                Some(left) if !left.is_zero() => std::thread::sleep(left.min(MAX_POLL_INTERVAL)),
                _ => {
                    due = None;
                    std::thread::sleep(delay);
                    delay = (delay * 2).min(MAX_POLL_INTERVAL);
                }
            }
        }
        interpret(text.trim_matches('\n'), line).map_err(|mut e| {
            e.message = format!("{} (the board at {})", e.message, self.base);
            e
        })
    }

    /// The session went away while a line ran: log in again so the next line can go, and
    /// count this one as timed out, since its reply is lost.
    fn lost_session(&mut self, what: &str) -> BackendError {
        match self.relogin() {
            Ok(()) => BackendError::new(
                ErrorKind::Timeout,
                format!("{what}: the board ended the session while the line ran, so its reply is lost and it may or may not have run; logged in again"),
            ),
            Err(e) => e,
        }
    }

    /// Before a line: if the session may be near its end, ask for `seqs` to keep it, or to
    /// learn that it is gone and open a new one.
    fn keep_alive(&mut self) -> Result<(), BackendError> {
        if self.last_request.elapsed() < self.session_timeout / 2 {
            return Ok(());
        }
        let what = format!("GET {}/rr_model?key=seqs", self.base);
        match self.get_json("/rr_model?key=seqs&flags=d99vn") {
            Ok(v) => {
                if let Some(seq) = v["result"]["reply"].as_u64() {
                    self.reply_seq = seq;
                }
                Ok(())
            }
            Err(Fail::Unauthorized) => self.relogin(),
            Err(Fail::Busy) => Ok(()),
            Err(Fail::Other(e)) => Err(BackendError::new(e.kind, format!("{what}: {}", e.message))),
        }
    }

    /// Opens a new session after a 401 (once: a second 401 is a lost link), and reads where
    /// the HTTP channel stands.
    fn relogin(&mut self) -> Result<(), BackendError> {
        self.login()?;
        self.reconnects += 1;
        self.rebase()
    }

    /// `rr_connect`.
    fn login(&mut self) -> Result<(), BackendError> {
        self.session_key = None;
        let path = format!(
            "/rr_connect?password={}&sessionKey=yes",
            encode(&self.password)
        );
        let what = format!("GET {}/rr_connect", self.base);
        let v = self.get_json(&path).map_err(|f| match f {
            Fail::Unauthorized => BackendError::new(
                ErrorKind::Disconnected,
                format!("{what}: the board refused to log in (401)"),
            ),
            f => f.into_error(&what),
        })?;
        match v["err"].as_i64() {
            Some(0) => {}
            Some(1) => {
                return Err(BackendError::new(
                    ErrorKind::Rejected,
                    format!("{what}: the board refused the password"),
                ))
            }
            Some(2) => {
                return Err(BackendError::new(
                    ErrorKind::Disconnected,
                    format!("{what}: the board has no free HTTP session; close another client (Duet Web Control) or wait for its session to time out"),
                ))
            }
            _ => {
                return Err(BackendError::new(
                    ErrorKind::Disconnected,
                    format!("{what}: `{v}` is no rr_connect answer: is this a Duet?"),
                ))
            }
        }
        if v["apiLevel"].as_u64().unwrap_or(0) < 1 {
            return Err(BackendError::new(
                ErrorKind::Rejected,
                format!("{what}: the board has no rr_model (apiLevel {}): labrun needs a RepRapFirmware 3 with apiLevel 1 or above", v["apiLevel"]),
            ));
        }
        self.session_key = v["sessionKey"]
            .as_u64()
            .filter(|&k| k != 0)
            .and_then(|k| u32::try_from(k).ok());
        self.session_timeout = v["sessionTimeout"]
            .as_u64()
            .filter(|&ms| ms > 0)
            .map_or(DEFAULT_SESSION_TIMEOUT, Duration::from_millis);
        self.board_type = v["boardType"].as_str().unwrap_or_default().to_owned();
        Ok(())
    }

    /// Finds the HTTP channel in `inputs` (it is the first in every RRF 3 build).
    fn find_http_input(&mut self) -> Result<(), BackendError> {
        let what = format!("GET {}/rr_model?key=inputs", self.base);
        let v = self
            .get_json("/rr_model?key=inputs&flags=d99vn")
            .map_err(|f| f.into_error(&what))?;
        let found = v["result"].as_array().and_then(|inputs| {
            inputs
                .iter()
                .position(|i| i["name"].as_str() == Some("HTTP"))
        });
        match found {
            Some(i) => {
                self.http_input = i;
                Ok(())
            }
            None => Err(BackendError::new(
                ErrorKind::Rejected,
                format!("{what}: the board's object model has no HTTP input channel in `inputs`, which labrun watches to know when a line has run"),
            )),
        }
    }

    /// Reads where the HTTP channel stands now: the count the next line is measured from.
    fn rebase(&mut self) -> Result<(), BackendError> {
        let what = format!("GET {}/rr_model", self.base);
        let s = self.poll_once(&what)?;
        self.line_number = s.line_number;
        self.reply_seq = s.reply_seq;
        Ok(())
    }

    /// `rr_gcode`: puts the line into the board's HTTP input, and returns the HTTP channel's
    /// line count at which it will have been read. A 401 logs in again (once) and resends:
    /// RRF checks the session before it touches the input, so nothing was queued.
    fn queue_line(&mut self, line: &str, deadline: Instant) -> Result<i64, BackendError> {
        let path = format!("/rr_gcode?gcode={}", encode(line));
        let what = format!("`{line}` to {}/rr_gcode", self.base);
        let mut logged_in_again = false;
        loop {
            match self.get_json(&path) {
                Ok(v) if v.get("buff").is_some() => return Ok(self.line_number + 1),
                Ok(v) if v["err"].as_i64() == Some(1) => {
                    // No room in the input for it yet: the board is still reading earlier text.
                    if Instant::now() >= deadline {
                        return Err(BackendError::new(
                            ErrorKind::Timeout,
                            format!("{what}: the board's HTTP input had no room for it in time"),
                        ));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Ok(v) => {
                    return Err(BackendError::new(
                        ErrorKind::Disconnected,
                        format!("{what}: `{v}` is no rr_gcode answer"),
                    ))
                }
                Err(Fail::Unauthorized) if !logged_in_again => {
                    logged_in_again = true;
                    self.relogin()?;
                }
                Err(Fail::Unauthorized) => return Err(refused_again(&what)),
                Err(Fail::Busy) => wait_while_busy(deadline, &what)?,
                Err(Fail::Other(e)) => return Err(e),
            }
        }
    }

    /// One poll, with every failure an error.
    fn poll_once(&mut self, what: &str) -> Result<Status, BackendError> {
        self.poll().map_err(|f| f.into_error(what))
    }

    /// The live object model: `seqs.reply`, `state.status` and the HTTP channel.
    fn poll(&mut self) -> Result<Status, Fail> {
        let v = self.get_json("/rr_model?flags=d99fn")?;
        let r = &v["result"];
        let mut input = r["inputs"]
            .get(self.http_input)
            .cloned()
            .unwrap_or(Value::Null);
        if !input.is_object() || input.get("lineNumber").is_none() {
            self.live_inputs = false;
        }
        if !self.live_inputs {
            let v = self.get_json("/rr_model?key=inputs&flags=d99vn")?;
            input = v["result"]
                .get(self.http_input)
                .cloned()
                .unwrap_or(Value::Null);
        }
        let bad = |what: &str| {
            Fail::Other(BackendError::new(
                ErrorKind::Disconnected,
                format!(
                    "GET {}/rr_model: the answer has no {what}: is this RepRapFirmware 3?",
                    self.base
                ),
            ))
        };
        let reply_seq = r["seqs"]["reply"]
            .as_u64()
            .ok_or_else(|| bad("`seqs.reply`"))?;
        let status = r["state"]["status"]
            .as_str()
            .ok_or_else(|| bad("`state.status`"))?
            .to_owned();
        let line_number = input["lineNumber"]
            .as_i64()
            .ok_or_else(|| bad("`lineNumber` of the HTTP input"))?;
        let state = input["state"]
            .as_str()
            .ok_or_else(|| bad("`state` of the HTTP input"))?
            .to_owned();
        let in_macro = input["inMacro"].as_bool().unwrap_or(false);
        self.reply_seq = reply_seq;
        Ok(Status {
            reply_seq,
            status,
            line_number,
            state,
            in_macro,
        })
    }

    /// `rr_reply`: what the board said since the last time.
    fn fetch_reply(&mut self) -> Result<String, Fail> {
        let resp = self.get("/rr_reply")?;
        let what = format!("GET {}/rr_reply", self.base);
        resp.into_string()
            .map_err(|e| Fail::Other(read_error(&what, &e)))
    }

    fn get_json(&mut self, path: &str) -> Result<Value, Fail> {
        let resp = self.get(path)?;
        let what = format!("GET {}{}", self.base, path);
        let text = resp
            .into_string()
            .map_err(|e| Fail::Other(read_error(&what, &e)))?;
        serde_json::from_str(&text).map_err(|e| {
            Fail::Other(BackendError::new(
                ErrorKind::Disconnected,
                format!("{what}: the answer is not JSON ({e}): is this a Duet?"),
            ))
        })
    }

    fn get(&mut self, path: &str) -> Result<ureq::Response, Fail> {
        let url = format!("{}{}", self.base, path);
        let mut rq = self.agent.get(&url);
        if let Some(k) = self.session_key {
            rq = rq.set("X-Session-Key", &k.to_string());
        }
        let result = rq.call();
        self.last_request = Instant::now();
        match result {
            Ok(r) => Ok(r),
            Err(ureq::Error::Status(401, _)) => Err(Fail::Unauthorized),
            Err(ureq::Error::Status(503, _)) => Err(Fail::Busy),
            Err(ureq::Error::Status(code, r)) => Err(Fail::Other(BackendError::new(
                ErrorKind::Disconnected,
                format!("GET {url}: the board answered {code} {}", r.status_text()),
            ))),
            Err(ureq::Error::Transport(t)) => Err(Fail::Other(transport_error(
                &format!("GET {}", self.base),
                &t,
            ))),
        }
    }
}

impl Gantry for HttpGantry {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        self.send_line(line).map_err(|e| match e.line {
            Some(_) => e,
            None => e.on_line(line),
        })
    }

    /// Wall-clock seconds since the session opened.
    fn clock(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// `rr_model?key=state.messageBox`, as Duet Web Control reads it: no G-code, so the HTTP
    /// channel's line count does not move. Somebody who answers in Duet Web Control sends
    /// `M292` on the same channel, and that line counts; labrun sends nothing while it waits
    /// for an answer, so a count that moved since its last line is theirs, and is taken
    /// over here: the next line of labrun's is then judged by its own count.
    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        let what = format!("GET {}/rr_model?key=state.messageBox", self.base);
        let mut logged_in_again = false;
        let v = loop {
            match self.get_json("/rr_model?key=state.messageBox&flags=d99vn") {
                Ok(v) => break v,
                Err(Fail::Unauthorized) if !logged_in_again => {
                    logged_in_again = true;
                    self.relogin()?;
                }
                Err(Fail::Unauthorized) => return Err(refused_again(&what)),
                Err(Fail::Busy) => {
                    wait_while_busy(Instant::now() + self.timeouts.for_line("M409"), &what)?
                }
                Err(Fail::Other(e)) => return Err(e),
            }
        };
        let shown = match &v["result"] {
            Value::Null => None,
            b => Some(b["seq"].as_u64().ok_or_else(|| {
                BackendError::new(
                    ErrorKind::Disconnected,
                    format!("{what}: the box has no `seq`: is this RepRapFirmware 3.5?"),
                )
            })?),
        };
        let s = self.poll_once(&what)?;
        if s.line_number > self.line_number && s.done(s.line_number) {
            self.line_number = s.line_number;
            if s.reply_seq != self.fetched_seq {
                // The other client's reply (an empty one for M292) is not labrun's.
                if self.fetch_reply().is_ok() {
                    self.fetched_seq = s.reply_seq;
                }
            }
        }
        Ok(shown)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeouts_follow_the_command() {
        let t = Timeouts::default();
        assert_eq!(t.for_line("G28"), t.homing);
        assert_eq!(t.for_line("g28 X"), t.homing);
        assert_eq!(t.for_line("M400 ; wait"), t.wait);
        assert_eq!(
            t.for_line("G4 S34"),
            t.wait + Duration::from_secs(34) + t.dwell_margin
        );
        assert_eq!(
            t.for_line("G4 P300"),
            t.wait + Duration::from_millis(300) + t.dwell_margin
        );
        assert_eq!(
            t.for_line("G4 S1e30"),
            t.wait + Duration::from_secs(2_147_483) + t.dwell_margin
        );
        assert_eq!(t.for_line("G1 X10 F6000"), t.line);
        assert_eq!(t.for_line("M4000"), t.line);
        assert_eq!(t.for_line(""), t.line);
        assert_eq!(t.for_line("; G28"), t.line);
    }

    #[test]
    fn encoding_uses_upper_case_hex() {
        assert_eq!(encode("G1 X10"), "G1%20X10");
        assert_eq!(encode("M291 P\"a;b\" S2"), "M291%20P%22a%3Bb%22%20S2");
        assert_eq!(encode("+&=%?"), "%2B%26%3D%25%3F");
        assert_eq!(encode("é"), "%C3%A9");
    }

    #[test]
    fn board_addresses() {
        assert_eq!(base_url("10.0.0.2").unwrap(), "http://10.0.0.2");
        assert_eq!(
            base_url("http://duet.local:8080/").unwrap(),
            "http://duet.local:8080"
        );
        assert!(base_url("https://duet.local").is_err());
        assert!(base_url("").is_err());
        assert!(base_url("http://duet/rr_connect").is_err());
    }

    #[test]
    fn a_dwell_is_due_when_it_says_and_nothing_else_is() {
        let now = Instant::now();
        let left = |l: &str| dwell_end(l).map(|t| t.duration_since(now).as_secs_f64());
        for (line, want) in [
            ("G4 S2", 2.0),
            ("G4 P1500 ; slice", 1.5),
            ("g4 s0.25", 0.25),
        ] {
            let got = left(line).unwrap();
            assert!((want..want + 0.5).contains(&got), "{line}: {got}");
        }
        for line in ["G1 X10", "M400", "G40", "; G4 S2", ""] {
            assert_eq!(left(line), None, "{line}");
        }
    }
}
