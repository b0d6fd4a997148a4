//! The simulated bench behind the Duet's HTTP API: what a Duet 2 Ethernet running
//! RepRapFirmware 3.5 in standalone mode answers, with the firmware model
//! (`crate::sim::Firmware`, through [`Bench::line_at`]) running the G-code. Built for the
//! HTTP backend (`crate::backend::http`) to run end to end without a board. It is the
//! host's test oracle, so it shares no code with the host: the input buffer, the session
//! timeout and the emergency-stop scan are its own, written from RRF's source.
//!
//! # What it follows
//!
//! From the RRF source (Duet3D/RepRapFirmware): `src/Networking/HttpResponder.cpp` and
//! `.h` (requests, sessions, rejections, `rr_reply`), `src/GCodes/GCodeInput.cpp` and `.h`
//! (the HTTP input buffer and its scan for M112), `src/GCodes/GCodes.cpp`
//! (`HandleReplyPreserveResult`: which replies HTTP gets), `src/GCodes/GCodeBuffer/
//! GCodeBuffer.cpp` and `StringParser.cpp` (the `inputs[]` object model, line counting),
//! and the repository's "HTTP requests" notes.
//!
//! - **`GET /rr_connect?password=P[&sessionKey=yes]`** answers `{"err":0,"sessionTimeout":
//!   8000,"boardType":"duetethernet102","apiLevel":1,"sessionKey":K}`; `{"err":1}` for a
//!   wrong password, `{"err":2}` when all 8 sessions are taken. With `sessionKey=yes` the
//!   key is a random non-zero number the client sends back as `X-Session-Key`; without it
//!   the session is the client's address (key 0). A session ends after
//!   [`HttpOptions::session_timeout`] without a request from it. With no password set, any
//!   `rr_` request without a valid session opens an address session by itself, as RRF does
//!   (a request with a stale key still gets 401).
//! - Every other `rr_` request without a session gets **401** `Not authorized`.
//! - **`GET /rr_gcode?gcode=TEXT`** puts TEXT into the 256-byte HTTP input buffer if its
//!   length plus one fits (else `{"err":1}`, and nothing of it is kept) and answers
//!   `{"buff":N}`, the room left; no `gcode` or an empty one only reports the room. TEXT may
//!   hold several lines (`\n`, `\r` or NUL between them); blank lines are dropped. An M112
//!   at the start of a line acts at once (below).
//! - The HTTP channel reads one line at a time from the buffer and runs it; its
//!   `lineNumber` counts every line read. When a line has run, its reply goes into the
//!   `rr_reply` buffer with no `ok` framing (`Error: G1: insufficient axes homed\n`, or
//!   just `\n` for a command with nothing to say: RRF replies to every HTTP command) and
//!   `seqs.reply` moves on. Replies are kept only while there is a session.
//! - **`GET /rr_reply`** answers the replies since the last `rr_reply`, as `text/plain`. As
//!   in RRF the buffer is shared: it is emptied when every session has read it, or when
//!   it is older than the session timeout.
//! - **`GET /rr_model?key=K&flags=F`** answers `{"key":K,"flags":F,"result":…}` over the
//!   firmware model's object model, with `seqs.reply` the HTTP reply count, `state.status`
//!   seen from the HTTP side (`busy` while the channel runs a line), and `inputs[]` (the
//!   HTTP channel first, with `lineNumber`, `state` and `inMacro`). Flags are echoed, not
//!   interpreted: the whole value of the key comes back.
//! - **`GET /rr_disconnect`** ends the session: `{"err":0}`.
//! - Other storage requests (`rr_files`, `rr_upload`, …) answer `{"err":1}`: the simulator
//!   has no SD card. An unknown `rr_` request gets 500 `Unknown request`, any other GET 404
//!   (no web files), OPTIONS 204, any other POST or method 500. A request whose line and
//!   headers, once decoded, pass 1460 bytes gets 500 `overflow`, a `%` escape that is not
//!   two upper-case hex digits 500 `bad escape`, a query key without `=` or with `%` 500
//!   `bad qualifier key`, more than 5 query keys 500 `too many keys in qualifier`, 30 or
//!   more headers 500 `too many header key-value pairs`. Rejections carry a small HTML page
//!   naming the reason, as RRF's do; only `rr_connect`, `rr_gcode` and `rr_disconnect`
//!   answer errors in JSON.
//!
//! # Breakpoints
//!
//! [`HttpServer::breakpoints`] stop the board at an exact moment, for tests that kill its
//! host there: after the HTTP channel has run a given line (its reply is held, and the
//! channel reads no more), or once the simulated operator has carried out a given request
//! (its answer is held). Released, the held reply or answer goes out.
//!
//! # M112
//!
//! As in RRF, an M112 at the start of a line in `rr_gcode`'s text stops the machine as the
//! request arrives: the lines still in the input buffer are dropped, the line the channel is
//! running is abandoned (it never replies), and the stop itself gets no reply and no line
//! number. In a paced run ([`HttpOptions::speed`]), the firmware model has already run the
//! abandoned line to its end (it runs each line whole), so the server goes back to the
//! firmware and world as they were when that line started, lets the queued motion run up to
//! now, and stops it there: the arm stops where it is at that moment.
//!
//! # Time
//!
//! With a finite [`HttpOptions::speed`], machine time runs at that many seconds per wall
//! second, so `rr_gcode` only queues and a client must wait and watch, as on a real board;
//! a line runs once the machine time reaches the end of the one before it. With
//! `f64::INFINITY` the server fast-forwards: each line runs as soon as it arrives, and the
//! clock moves only as the firmware model moves it, as in the in-process `SimBench`.
//!
//! # The simulator's own endpoints
//!
//! Served only with [`HttpOptions::sim_endpoints`], and needing no session (on a real
//! bench the camera and the person at it are not behind the Duet either):
//!
//! - **`GET /labrun/capture`** answers a PNG of [`Bench::capture_with_truth`]'s frame (the
//!   frame only). It takes the camera's machine time ([`crate::sim::CAPTURE_S`]).
//! - **`POST /labrun/operator`** with a JSON body `{"step": N}` or `{"step": N, "kind":
//!   "pause"}` carries out the operator's part of step N (from 1) of the plan the server
//!   was given in [`HttpOptions::plan`] ([`Bench::operator_step`]: the pause's OK, the fill,
//!   the place). `kind`, if given, must be that step's kind. Answers `{"err":0,"step":N,
//!   "kind":…}`, or an error status with `{"err":"why"}`: 400 a body that is not such JSON
//!   (or over 4096 bytes: 413), 404 no such step, 409 no plan, a step no operator does or a
//!   kind that differs, 422 the world refused (a place into a taken slot).

use std::collections::VecDeque;
use std::io::{self, Read};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpStream};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use opencv::core::Vector;
use opencv::imgcodecs;
use opencv::prelude::*;
use serde_json::{json, Value};
use tiny_http::{Header, Method, Request, Response, StatusCode};

use crate::plan::{Plan, StepAction};
use crate::sim::bench::Bench;
use crate::sim::{Firmware, ReplyKind, World};

use super::Breakpoints;

/// `boardType` of a Duet 2 Ethernet v1.02, the board the firmware model is.
/// The HTTP channel's input buffer (`GCodeInputBufferSize` in `GCodeInput.h`).
const GCODE_INPUT_BUFFER_SIZE: usize = 256;
/// How long a session lives without a request (`HttpSessionTimeout`, 8 s).
const HTTP_SESSION_TIMEOUT: Duration = Duration::from_millis(8000);

pub const BOARD_TYPE: &str = "duetethernet102";
/// RRF's `ApiLevel` (1: the first with `rr_model`).
pub const API_LEVEL: u32 = 1;
/// HTTP sessions RRF keeps at once (`MaxHttpSessions`).
pub const MAX_SESSIONS: usize = 8;
/// Longest request line plus headers, decoded (`WebMessageLength`).
pub const MAX_MESSAGE: usize = 1460;
/// Query keys a request may have (`MaxQualKeys`).
const MAX_QUAL_KEYS: usize = 5;
/// Headers a request may have (`MaxHeaders`; the last slot stays free).
const MAX_HEADERS: usize = 30;
/// The most reply text kept for `rr_reply` (RRF is bounded by its output buffers).
const MAX_REPLY_BYTES: usize = 64 * 1024;
/// The longest body `POST /labrun/operator` reads.
const MAX_BODY: usize = 4096;
/// The input channels of a Duet 2 in `inputs[]`, in RRF's order (`GCodeChannel`); `None`
/// for those it does not have (no SBC, no second aux port).
const CHANNELS: [Option<&str>; 12] = [
    Some("HTTP"),
    Some("Telnet"),
    Some("File"),
    Some("USB"),
    Some("Aux"),
    Some("Trigger"),
    Some("Queue"),
    Some("LCD"),
    None,
    Some("Daemon"),
    None,
    Some("Autopause"),
];

/// How the server runs.
#[derive(Debug, Clone)]
pub struct HttpOptions {
    /// The board's password; empty: none (any password logs in).
    pub password: String,
    /// A session ends after this long without a request from it (RRF: 8 s).
    pub session_timeout: Duration,
    /// Serve `GET /labrun/capture` and `POST /labrun/operator`.
    pub sim_endpoints: bool,
    /// The plan whose operator steps `POST /labrun/operator` carries out.
    pub plan: Option<Plan>,
    /// Machine seconds per wall second; `f64::INFINITY` fast-forwards. Must be above 0.
    pub speed: f64,
}

impl Default for HttpOptions {
    fn default() -> Self {
        HttpOptions {
            password: String::new(),
            session_timeout: HTTP_SESSION_TIMEOUT,
            sim_endpoints: true,
            plan: None,
            speed: 1.0,
        }
    }
}

/// A running server. It stops (and its thread ends) on [`HttpServer::stop`] or when dropped;
/// after that, connections to its address are refused.
pub struct HttpServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    brk: Breakpoints,
    thread: Option<JoinHandle<()>>,
}

impl HttpServer {
    /// The address it listens on (the port the system chose, for `127.0.0.1:0`).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://` and [`HttpServer::local_addr`].
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The board's breakpoints ([`Breakpoints`]): at a line the HTTP channel has run, its
    /// reply is held and the channel reads no more; at an operator request (`POST
    /// /labrun/operator`) carried out, its answer is held.
    pub fn breakpoints(&self) -> &Breakpoints {
        &self.brk
    }

    /// Stops serving: the request being answered is finished, the listener closed.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
            wait_until_closed(self.addr);
        }
    }
}

impl Drop for HttpServer {
    fn drop(&mut self) {
        self.stop();
    }
}

/// tiny_http closes its listener on its own accept thread, just after its server is
/// dropped: wait for that, so that a client sees a refused connection from now on.
fn wait_until_closed(addr: SocketAddr) {
    let ip = match addr.ip() {
        IpAddr::V4(a) if a.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(a) if a.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        ip => ip,
    };
    let target = SocketAddr::new(ip, addr.port());
    for _ in 0..400 {
        match TcpStream::connect_timeout(&target, Duration::from_millis(50)) {
            Ok(s) => {
                drop(s);
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(_) => return,
        }
    }
}

/// Serves the bench at `addr` (`127.0.0.1:0` for any free port) on a thread of its own.
pub fn serve(addr: &str, bench: Arc<Mutex<Bench>>, opts: HttpOptions) -> io::Result<HttpServer> {
    if opts.speed.is_nan() || opts.speed <= 0.0 {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("speed {} is no speed: machine seconds per wall second, above 0 (inf: fast-forward)", opts.speed),
        ));
    }
    let server = tiny_http::Server::http(addr)
        .map_err(|e| io::Error::other(format!("cannot listen on {addr}: {e}")))?;
    let local = server.server_addr().to_ip().ok_or_else(|| {
        io::Error::other(format!("listening on {addr}, but not on an IP address"))
    })?;
    // Every line comes in on the board's HTTP channel: an M291 opens a box on the panels.
    lock(&bench).firmware.set_channel(crate::sim::Channel::Http);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let brk = Breakpoints::default();
    let mut sim = Sim::new(bench, opts, brk.clone());
    let thread = std::thread::Builder::new()
        .name("labrun-http".to_owned())
        .spawn(move || {
            while !flag.load(Ordering::SeqCst) {
                match server.recv_timeout(Duration::from_millis(20)) {
                    Ok(Some(rq)) => {
                        // A bug must not take the board off the network: the request gets
                        // tiny_http's 500 and the next one is served.
                        let _ = catch_unwind(AssertUnwindSafe(|| sim.handle(rq)));
                    }
                    Ok(None) => sim.answer_held(),
                    Err(_) => break,
                }
            }
        })?;
    Ok(HttpServer {
        addr: local,
        stop,
        brk,
        thread: Some(thread),
    })
}

/// A request that is answered.
enum Out {
    Json(u16, String),
    Text(String),
    Png(Vec<u8>),
    /// RRF's `RejectMessage`: a status and the reason, on a small HTML page.
    Reject(u16, String),
    NoContent,
}

impl Out {
    fn reject(code: u16, why: &str) -> Out {
        Out::Reject(code, why.to_owned())
    }

    /// An error of the simulator's own endpoints: `{"err": why}`.
    fn sim_error(code: u16, why: &str) -> Out {
        Out::Json(code, json!({ "err": why }).to_string())
    }

    fn response(self) -> Response<io::Cursor<Vec<u8>>> {
        let (code, content_type, body) = match self {
            Out::Json(code, s) => (code, "application/json", s.into_bytes()),
            Out::Text(s) => (200, "text/plain", s.into_bytes()),
            Out::Png(b) => (200, "image/png", b),
            Out::Reject(code, why) => (
                code,
                "text/html",
                format!(
                    "<html><body><p>Your Duet rejected the HTTP request: {}</p></body></html>\n",
                    why.replace('&', "&amp;").replace('<', "&lt;")
                )
                .into_bytes(),
            ),
            Out::NoContent => (204, "text/plain", Vec::new()),
        };
        let mut r = Response::from_data(body).with_status_code(StatusCode(code));
        for (k, v) in [
            ("Content-Type", content_type),
            ("Cache-Control", "no-cache, no-store, must-revalidate"),
            ("Pragma", "no-cache"),
            ("Expires", "0"),
        ] {
            if let Ok(h) = Header::from_bytes(k.as_bytes(), v.as_bytes()) {
                r.add_header(h);
            }
        }
        r
    }
}

/// A request target as RRF parses it: the path and the query's key/value pairs, decoded.
#[derive(Debug, Clone, PartialEq)]
struct Target {
    path: String,
    query: Vec<(String, String)>,
    /// Bytes of path and query once decoded, for the size limit.
    decoded_len: usize,
}

impl Target {
    /// A query value by key, the key in any case (`StringEqualsIgnoreCase`).
    fn get(&self, key: &str) -> Option<&str> {
        self.query
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }
}

/// Parses a request target (`HttpResponder::CharFromClient`). `Err` is RRF's reason.
fn parse_target(raw: &str) -> Result<Target, &'static str> {
    let mut raw = raw;
    if let Some(rest) = raw.strip_prefix("http://") {
        // An absolute URI, from a proxy.
        match rest.find('/') {
            Some(i) => raw = &rest[i..],
            None => return Err("invalid absolute URI"),
        }
    }
    let (path, query) = match raw.split_once('?') {
        Some((p, q)) => (p, Some(q)),
        None => (raw, None),
    };
    let path = decode(path, false)?;
    let mut decoded_len = path.len();
    let mut pairs = Vec::new();
    if let Some(q) = query.filter(|q| !q.is_empty()) {
        for pair in q.split('&') {
            if pairs.len() == MAX_QUAL_KEYS {
                return Err("too many keys in qualifier");
            }
            let Some((k, v)) = pair.split_once('=') else {
                return Err("bad qualifier key");
            };
            if k.contains('%') {
                return Err("bad qualifier key");
            }
            let v = decode(v, true)?;
            decoded_len += k.len() + v.len() + 2;
            pairs.push((k.to_owned(), v));
        }
    }
    Ok(Target {
        path,
        query: pairs,
        decoded_len,
    })
}

/// `%XX` with upper-case hex digits only (RRF's rule), and `+` as a space in query values.
fn decode(s: &str, plus: bool) -> Result<String, &'static str> {
    let hex = |b: u8| match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    };
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' => {
                let hi = bytes.get(i + 1).copied().and_then(hex);
                let lo = bytes.get(i + 2).copied().and_then(hex);
                match (hi, lo) {
                    (Some(h), Some(l)) => out.push(h << 4 | l),
                    _ => return Err("bad escape"),
                }
                i += 3;
            }
            b'+' if plus => {
                out.push(b' ');
                i += 1;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    Ok(String::from_utf8_lossy(&out).into_owned())
}

/// A session key as RRF reads one (`StrToU32`): the leading digits, else 0.
fn session_key(value: &str) -> u32 {
    let v = value.trim_start();
    let digits = v.bytes().take_while(u8::is_ascii_digit).count();
    v[..digits].parse().unwrap_or(0)
}

/// Has machine time `now` reached `t`? Fast-forward (`None`) has always reached it.
fn reached(t: f64, now: Option<f64>) -> bool {
    now.is_none_or(|n| t <= n)
}

fn round3(v: f64) -> f64 {
    let r = (v * 1000.0).round() / 1000.0;
    if r.is_finite() {
        r
    } else {
        v
    }
}

fn lock(bench: &Mutex<Bench>) -> MutexGuard<'_, Bench> {
    bench
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Machine time.
enum Clock {
    /// Each line runs as soon as it arrives; the firmware model moves the clock.
    Fast,
    /// `speed` machine seconds per wall second from (`wall0`, `machine0`).
    Paced {
        speed: f64,
        wall0: Instant,
        machine0: f64,
    },
}

impl Clock {
    fn now(&self) -> Option<f64> {
        match self {
            Clock::Fast => None,
            Clock::Paced {
                speed,
                wall0,
                machine0,
            } => Some(machine0 + wall0.elapsed().as_secs_f64() * speed),
        }
    }

    /// Machine time jumped to `t` (the camera took its time): go on from there.
    fn catch_up(&mut self, t: f64) {
        let Some(now) = self.now() else { return };
        if let Clock::Paced { machine0, .. } = self {
            if t > now && t.is_finite() {
                *machine0 += t - now;
            }
        }
    }
}

struct Session {
    key: u32,
    ip: IpAddr,
    last: Instant,
}

/// A line in the HTTP input buffer, not read yet.
struct Queued {
    text: String,
    /// Machine time it arrived (fast-forward: the firmware's clock then).
    at: f64,
    bytes: usize,
}

/// The server's state: the sessions, the HTTP input and channel, the reply buffer.
struct Sim {
    bench: Arc<Mutex<Bench>>,
    opts: HttpOptions,
    clock: Clock,
    sessions: Vec<Session>,
    /// The `rr_reply` buffer, how many sessions have read it, and when it was last added to.
    reply: String,
    served: usize,
    reply_since: Instant,
    /// `seqs.reply` (RRF's is 16 bits).
    seq: u16,
    input: VecDeque<Queued>,
    input_bytes: usize,
    /// Machine time at which the HTTP channel is done with the line it read last.
    busy_until: f64,
    line_number: i64,
    /// Replies of lines that have run in the model but whose machine time has not come yet.
    pending: VecDeque<(f64, String)>,
    /// The firmware and world as they were when the running line started, for an M112 that
    /// cuts it short.
    before: Option<(Firmware, World)>,
    brk: Breakpoints,
    /// The reply of the line the board stopped after, at a line breakpoint.
    held_reply: Option<(f64, String)>,
    /// The operator carried out the request being answered.
    operated: bool,
    /// An operator request answered but not yet told so, at an operator breakpoint.
    held_request: Option<(Request, Out)>,
}

impl Sim {
    fn new(bench: Arc<Mutex<Bench>>, opts: HttpOptions, brk: Breakpoints) -> Sim {
        let start = lock(&bench).firmware.clock();
        let clock = if opts.speed.is_finite() {
            Clock::Paced {
                speed: opts.speed,
                wall0: Instant::now(),
                machine0: start,
            }
        } else {
            Clock::Fast
        };
        Sim {
            bench,
            opts,
            clock,
            sessions: Vec::new(),
            reply: String::new(),
            served: 0,
            reply_since: Instant::now(),
            seq: 0,
            input: VecDeque::new(),
            input_bytes: 0,
            busy_until: start,
            line_number: 0,
            pending: VecDeque::new(),
            before: None,
            brk,
            held_reply: None,
            operated: false,
            held_request: None,
        }
    }

    fn handle(&mut self, mut rq: Request) {
        self.answer_held();
        let out = self.respond(&mut rq);
        if std::mem::take(&mut self.operated) && self.brk.after_operator() {
            self.held_request = Some((rq, out));
            return;
        }
        let _ = rq.respond(out.response());
    }

    /// Once the breakpoint is released, what it held goes out: an operator request's answer
    /// now, a line's reply at its time.
    fn answer_held(&mut self) {
        if self.brk.hit() {
            return;
        }
        if let Some((rq, out)) = self.held_request.take() {
            let _ = rq.respond(out.response());
        }
        if let Some(reply) = self.held_reply.take() {
            self.pending.push_back(reply);
        }
    }

    fn respond(&mut self, rq: &mut Request) -> Out {
        let ip = rq
            .remote_addr()
            .map_or(IpAddr::V4(Ipv4Addr::LOCALHOST), |a| a.ip());
        if rq.headers().len() >= MAX_HEADERS {
            return Out::reject(500, "too many header key-value pairs");
        }
        let target = match parse_target(rq.url()) {
            Ok(t) => t,
            Err(why) => return Out::reject(500, why),
        };
        let method = rq.method().clone();
        let headers_len: usize = rq
            .headers()
            .iter()
            .map(|h| h.field.as_str().as_str().len() + h.value.as_str().len() + 2)
            .sum();
        if method.as_str().len() + target.decoded_len + 20 + headers_len > MAX_MESSAGE {
            return Out::reject(500, "overflow");
        }
        let key = rq
            .headers()
            .iter()
            .find(|h| h.field.equiv("X-Session-Key"))
            .map_or(0, |h| session_key(h.value.as_str()));
        let body = if method == Method::Post && self.opts.sim_endpoints {
            let mut buf = Vec::new();
            match rq
                .as_reader()
                .take(MAX_BODY as u64 + 1)
                .read_to_end(&mut buf)
            {
                Ok(_) => Some(buf),
                Err(_) => None,
            }
        } else {
            None
        };

        let bench = Arc::clone(&self.bench);
        let mut b = lock(&bench);
        let now = self.tick(&mut b);
        let path = target.path.as_str();
        let rr = path.strip_prefix('/').unwrap_or(path).strip_prefix("rr_");
        match method {
            Method::Get if self.opts.sim_endpoints && path == "/labrun/capture" => {
                self.capture(&mut b)
            }
            Method::Post if self.opts.sim_endpoints && path == "/labrun/operator" => {
                self.operator(body, &mut b)
            }
            Method::Get => match rr {
                Some(request) => self.rr(request, &target, ip, key, &mut b, now),
                None => Out::reject(404, "page not found: the simulator serves no web files"),
            },
            Method::Options => Out::NoContent,
            Method::Post if self.check_auth(ip, key) => {
                if rr.is_some_and(|r| r.eq_ignore_ascii_case("upload")) {
                    Out::reject(500, "could not create file")
                } else {
                    Out::reject(500, "only rr_upload is supported for POST requests")
                }
            }
            _ => Out::reject(500, "Unknown message type or not authenticated"),
        }
    }

    /// An `rr_` request (`HttpResponder::SendJsonResponse` and `GetJsonResponse`).
    fn rr(
        &mut self,
        request: &str,
        target: &Target,
        ip: IpAddr,
        key: u32,
        b: &mut Bench,
        now: Option<f64>,
    ) -> Out {
        let connect = request.eq_ignore_ascii_case("connect");
        if !connect && self.opts.password.is_empty() && !self.check_auth(ip, key) {
            self.authenticate(ip, false);
        }
        let authenticated = self.check_auth(ip, key);
        if authenticated && request.eq_ignore_ascii_case("reply") {
            return self.rr_reply();
        }
        if connect {
            if let Some(password) = target.get("password") {
                return self.connect(password, target.get("sessionKey"), ip);
            }
        }
        if !authenticated {
            return Out::reject(401, "Not authorized");
        }
        match request.to_ascii_lowercase().as_str() {
            "model" => self.model_response(target, b, now),
            "disconnect" => {
                let before = self.sessions.len();
                self.sessions.retain(|s| !(s.ip == ip && s.key == key));
                let err = u8::from(self.sessions.len() == before);
                Out::Json(200, format!("{{\"err\":{err}}}"))
            }
            "gcode" => self.gcode(target.get("gcode").unwrap_or(""), b, now),
            "fileinfo" | "upload" | "delete" | "filelist" | "files" | "move" | "mkdir"
            | "thumbnail" | "download" => Out::Json(200, "{\"err\":1}".to_owned()),
            _ => Out::reject(500, "Unknown request"),
        }
    }

    fn connect(&mut self, password: &str, with_key: Option<&str>, ip: IpAddr) -> Out {
        if !self.opts.password.is_empty() && password != self.opts.password {
            return Out::Json(200, "{\"err\":1}".to_owned());
        }
        let with_key = with_key.is_some_and(|v| v.eq_ignore_ascii_case("yes"));
        match self.authenticate(ip, with_key) {
            None => Out::Json(200, "{\"err\":2}".to_owned()),
            Some(key) => Out::Json(
                200,
                format!(
                    "{{\"err\":0,\"sessionTimeout\":{},\"boardType\":\"{BOARD_TYPE}\",\"apiLevel\":{API_LEVEL},\"sessionKey\":{key}}}",
                    self.opts.session_timeout.as_millis()
                ),
            ),
        }
    }

    /// Opens a session; `None` when all are taken. An address session (key 0) that exists
    /// already is only refreshed.
    fn authenticate(&mut self, ip: IpAddr, with_key: bool) -> Option<u32> {
        if !with_key {
            if let Some(s) = self.sessions.iter_mut().find(|s| s.ip == ip && s.key == 0) {
                s.last = Instant::now();
                return Some(0);
            }
        }
        if self.sessions.len() >= MAX_SESSIONS {
            return None;
        }
        let key = if with_key {
            loop {
                let k: u32 = rand::random();
                if k != 0 && !self.sessions.iter().any(|s| s.key == k) {
                    break k;
                }
            }
        } else {
            0
        };
        self.sessions.push(Session {
            key,
            ip,
            last: Instant::now(),
        });
        Some(key)
    }

    /// Is there a session for this address and key? Refreshes it if so.
    fn check_auth(&mut self, ip: IpAddr, key: u32) -> bool {
        match self
            .sessions
            .iter_mut()
            .find(|s| s.ip == ip && s.key == key)
        {
            Some(s) => {
                s.last = Instant::now();
                true
            }
            None => false,
        }
    }

    /// Ends the sessions that have timed out, and drops replies no one will read
    /// (`HttpResponder::CheckSessions`).
    fn expire_sessions(&mut self) {
        let timeout = self.opts.session_timeout;
        let before = self.sessions.len();
        self.sessions.retain(|s| s.last.elapsed() <= timeout);
        let gone = before - self.sessions.len();
        if gone > 0 {
            self.served += gone;
            if self.sessions.is_empty() || self.served >= self.sessions.len() {
                self.reply.clear();
            }
            self.served = 0;
        } else if !self.reply.is_empty() && self.reply_since.elapsed() > timeout {
            self.reply.clear();
        }
    }

    fn rr_reply(&mut self) -> Out {
        let text = self.reply.clone();
        if !self.reply.is_empty() {
            self.served += 1;
            if self.served >= self.sessions.len() {
                self.reply.clear();
                self.served = 0;
            }
        }
        Out::Text(text)
    }

    /// Lets machine time pass up to now: sessions expire, the HTTP channel reads and runs
    /// what it can, replies whose time has come are sent. Returns machine time (`None`:
    /// fast-forward).
    fn tick(&mut self, b: &mut Bench) -> Option<f64> {
        self.expire_sessions();
        let now = self.clock.now();
        self.run_input(b, now);
        while self
            .pending
            .front()
            .is_some_and(|(at, _)| reached(*at, now))
        {
            if let Some((_, text)) = self.pending.pop_front() {
                self.send_reply(&text);
            }
        }
        if let Some(n) = now {
            if reached(self.busy_until, now) {
                self.before = None;
            }
            if b.firmware.clock() < n {
                b.firmware.advance_to(n);
                b.world.apply(&b.firmware);
            }
        }
        now
    }

    /// The HTTP channel reads and runs lines, one after another, while machine time allows.
    fn run_input(&mut self, b: &mut Bench, now: Option<f64>) {
        self.answer_held();
        while let Some(front) = self.input.front() {
            if self.brk.hit() {
                break;
            }
            let start = self.busy_until.max(front.at);
            if !reached(start, now) {
                break;
            }
            let Some(q) = self.input.pop_front() else {
                break;
            };
            self.input_bytes = self.input_bytes.saturating_sub(q.bytes);
            let before = now.map(|_| (b.firmware.clone(), b.world.clone()));
            let ran = b.firmware.executed().len();
            let r = b.line_at(&q.text, start);
            let stopped = self.brk.after_line_on(b, ran);
            self.line_number += 1;
            self.busy_until = r.at.max(start);
            match r.kind {
                // A line with a bad checksum is dropped without a word.
                ReplyKind::Silent => {}
                ReplyKind::Reset => {
                    self.reboot();
                    return;
                }
                ReplyKind::Ok | ReplyKind::Warning | ReplyKind::Error => {
                    let reply = (r.at, format!("{}\n", r.message()));
                    if stopped {
                        self.held_reply = Some(reply);
                    } else {
                        self.pending.push_back(reply);
                    }
                }
            }
            self.before = if reached(self.busy_until, now) {
                None
            } else {
                before
            };
        }
    }

    /// M999: the board restarts, and with it the network: every session, the input and the
    /// replies are gone.
    fn reboot(&mut self) {
        self.sessions.clear();
        self.reply.clear();
        self.served = 0;
        self.seq = 0;
        self.input.clear();
        self.input_bytes = 0;
        self.pending.clear();
        self.line_number = 0;
        self.before = None;
        self.held_reply = None;
    }

    /// A reply for the HTTP clients (`HttpResponder::HandleGCodeReply`): kept only if there
    /// is a session.
    fn send_reply(&mut self, text: &str) {
        if self.sessions.is_empty() || self.reply.len() + text.len() > MAX_REPLY_BYTES {
            return;
        }
        self.reply.push_str(text);
        self.served = 0;
        self.seq = self.seq.wrapping_add(1);
        self.reply_since = Instant::now();
    }

    /// Room left in the HTTP input buffer.
    fn room(&self) -> usize {
        (GCODE_INPUT_BUFFER_SIZE - 1).saturating_sub(self.input_bytes)
    }

    fn gcode(&mut self, text: &str, b: &mut Bench, now: Option<f64>) -> Out {
        if !text.is_empty() {
            // `NetworkGCodeInput::Put`: all of it or nothing.
            if text.len() + 1 > self.room() {
                return Out::Json(200, "{\"err\":1}".to_owned());
            }
            let at = now.unwrap_or_else(|| b.firmware.clock());
            for raw in text.split(['\n', '\r', '\0']) {
                let line = raw.trim_start_matches(|c: char| c <= ' ');
                if line.is_empty() {
                    continue;
                }
                if urgent_stop(raw) {
                    self.emergency_stop(b, now);
                    continue;
                }
                let bytes = line.len() + 1;
                self.input_bytes += bytes;
                self.input.push_back(Queued {
                    text: line.to_owned(),
                    at,
                    bytes,
                });
            }
        }
        let room = self.room();
        self.tick(b);
        Out::Json(200, format!("{{\"buff\":{room}}}"))
    }

    /// M112 as the HTTP input sees it arrive (`RegularGCodeInput::CheckForUrgentCommand`):
    /// the input is emptied, the running line abandoned, the machine stopped now.
    fn emergency_stop(&mut self, b: &mut Bench, now: Option<f64>) {
        self.input.clear();
        self.input_bytes = 0;
        if let Some(n) = now {
            if !reached(self.busy_until, now) {
                if let Some((fw, world)) = self.before.take() {
                    b.firmware = fw;
                    b.world = world;
                    b.firmware.advance_to(n);
                    b.world.apply(&b.firmware);
                }
                self.pending.clear();
            }
        }
        self.before = None;
        let at = now.unwrap_or_else(|| b.firmware.clock());
        let r = b.line_at("M112", at);
        self.busy_until = r.at;
    }

    fn model_response(&self, target: &Target, b: &Bench, now: Option<f64>) -> Out {
        let key = target.get("key").unwrap_or_default();
        let flags = target.get("flags").unwrap_or_default();
        let model = self.model(b, now);
        let (count, path) = match key.strip_prefix('#') {
            Some(p) => (true, p),
            None => (false, key),
        };
        let mut result = crate::sim::firmware::lookup(&model, path);
        if count {
            result = match result {
                Value::Array(a) => json!(a.len()),
                _ => Value::Null,
            };
        }
        Out::Json(
            200,
            format!(
                "{{\"key\":{},\"flags\":{},\"result\":{result}}}",
                Value::String(key.to_owned()),
                Value::String(flags.to_owned())
            ),
        )
    }

    /// The firmware's object model as the HTTP side sees it.
    fn model(&self, b: &Bench, now: Option<f64>) -> Value {
        let fw = &b.firmware;
        let mut m = fw.object_model();
        let t = now.unwrap_or_else(|| fw.clock());
        // Stopped at a line breakpoint, the channel is still running that line.
        let held = self.held_reply.is_some();
        let channel_busy = !reached(self.busy_until, now) || !self.input.is_empty() || held;
        let status = if fw.is_halted() {
            "halted"
        } else if channel_busy || fw.motion_end() > t || fw.message_box().is_some() {
            "busy"
        } else {
            "idle"
        };
        if let Some(state) = m.get_mut("state").and_then(Value::as_object_mut) {
            state.insert("status".to_owned(), json!(status));
        }
        if let Some(seqs) = m.get_mut("seqs").and_then(Value::as_object_mut) {
            seqs.insert("reply".to_owned(), json!(self.seq));
        }
        if t < fw.clock() {
            // The model has run ahead to the end of the running line; the arm is where it
            // is now.
            let (live, _) = fw.position_at(t);
            if let Some(axes) = m.pointer_mut("/move/axes").and_then(Value::as_array_mut) {
                for (axis, v) in axes.iter_mut().zip(live) {
                    if let Some(a) = axis.as_object_mut() {
                        a.insert("machinePosition".to_owned(), json!(round3(v)));
                    }
                }
            }
        }
        let state = if reached(self.busy_until, now) && !held {
            "idle"
        } else {
            "waiting"
        };
        let inputs: Vec<Value> = CHANNELS
            .iter()
            .enumerate()
            .map(|(i, name)| match name {
                None => Value::Null,
                Some(name) => json!({
                    "axesRelative": i == 0 && fw.is_relative(),
                    "compatibility": if *name == "USB" { "Marlin" } else { "RepRapFirmware" },
                    "inMacro": false,
                    "lineNumber": if i == 0 { self.line_number - i64::from(held) } else { 0 },
                    "name": name,
                    "stackDepth": 0,
                    "state": if i == 0 { state } else { "idle" },
                }),
            })
            .collect();
        if let Some(root) = m.as_object_mut() {
            root.insert("inputs".to_owned(), Value::Array(inputs));
        }
        m
    }

    fn capture(&mut self, b: &mut Bench) -> Out {
        let frame = match b.capture_with_truth() {
            Ok((frame, _truth)) => frame,
            Err(e) => return Out::sim_error(500, &format!("the simulated camera failed: {e}")),
        };
        self.clock.catch_up(b.firmware.clock());
        let mut png = Vector::<u8>::new();
        match imgcodecs::imencode(".png", &frame, &mut png, &Vector::new()) {
            Ok(true) => Out::Png(png.to_vec()),
            Ok(false) => Out::sim_error(500, "the frame could not be encoded as PNG"),
            Err(e) => Out::sim_error(
                500,
                &format!("the frame could not be encoded as PNG: {}", e.message),
            ),
        }
    }

    fn operator(&mut self, body: Option<Vec<u8>>, b: &mut Bench) -> Out {
        let Some(body) = body else {
            return Out::sim_error(400, "the body could not be read");
        };
        if body.len() > MAX_BODY {
            return Out::sim_error(413, &format!("the body is longer than {MAX_BODY} bytes"));
        }
        let v: Value = match serde_json::from_slice(&body) {
            Ok(v) => v,
            Err(e) => {
                return Out::sim_error(
                    400,
                    &format!("the body is not JSON ({e}); send {{\"step\": N}}"),
                )
            }
        };
        let Some(step) = v.get("step").and_then(Value::as_u64).filter(|&n| n >= 1) else {
            return Out::sim_error(400, "`step` must be a plan step number, from 1");
        };
        let kind = match v.get("kind") {
            None => None,
            Some(Value::String(k)) => Some(k.as_str()),
            Some(_) => return Out::sim_error(400, "`kind` must be a string"),
        };
        let Some(plan) = &self.opts.plan else {
            return Out::sim_error(409, "the server was started without a plan");
        };
        let n = plan.steps.len();
        let Some(s) = usize::try_from(step - 1)
            .ok()
            .and_then(|i| plan.steps.get(i))
        else {
            return Out::sim_error(404, &format!("there is no step {step}: the plan has {n}"));
        };
        let action: &StepAction = &s.action;
        if !matches!(
            action,
            StepAction::Pause { .. } | StepAction::Fill { .. } | StepAction::Place { .. }
        ) {
            return Out::sim_error(
                409,
                &format!(
                    "step {step} is a {} step: no operator does it",
                    action.kind()
                ),
            );
        }
        if let Some(k) = kind {
            if k != action.kind() {
                return Out::sim_error(
                    409,
                    &format!("step {step} is a {} step, not {k}", action.kind()),
                );
            }
        }
        match b.operator_step(action) {
            Ok(()) => {
                self.operated = true;
                Out::Json(
                    200,
                    json!({ "err": 0, "step": step, "kind": action.kind() }).to_string(),
                )
            }
            Err(why) => Out::sim_error(422, &why),
        }
    }
}

/// Whether the board's urgent-command scan stops the machine on this line, as
/// `RegularGCodeInput::CheckForUrgentCommand` does: a state machine fed one character at a
/// time, the line's terminating NUL included. It skips blanks before the first word, and
/// fires on `M112` (either case of M) followed by a blank, a control character or `;`.
fn urgent_stop(line: &str) -> bool {
    #[derive(Clone, Copy, PartialEq)]
    enum State {
        Idle,
        Code,
        M,
        M1,
        M11,
        M112,
    }
    let mut state = State::Idle;
    for c in line.bytes().chain(std::iter::once(0)) {
        state = match state {
            State::Idle if c <= b' ' => State::Idle,
            State::Idle if c == b'M' || c == b'm' => State::M,
            State::Idle | State::Code => State::Code,
            State::M if c == b'1' => State::M1,
            State::M1 if c == b'1' => State::M11,
            State::M11 if c == b'2' => State::M112,
            State::M112 if c <= b' ' || c == b';' => return true,
            State::M | State::M1 | State::M11 | State::M112 => State::Code,
        };
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_urgent_scan_stops_on_m112_as_the_board_does() {
        for l in ["M112", "m112", "  M112", "M112 ; stop", "M112;", "\tM112\t"] {
            assert!(urgent_stop(l), "{l:?}");
        }
        for l in [
            "M1120", "M11", "G112", "M 112", "; M112", "M112X", "N1 M112",
        ] {
            assert!(!urgent_stop(l), "{l:?}");
        }
    }

    #[test]
    fn targets_parse_as_rrf_parses_them() {
        let t = parse_target("/rr_gcode?gcode=G1%20X10+Y2").unwrap();
        assert_eq!(t.path, "/rr_gcode");
        assert_eq!(t.get("GCODE"), Some("G1 X10 Y2"));
        assert_eq!(parse_target("/rr_model?").unwrap().query, vec![]);
        let t = parse_target("http://duet.local/rr_reply").unwrap();
        assert_eq!(t.path, "/rr_reply");
        assert_eq!(
            parse_target("http://duet.local"),
            Err("invalid absolute URI")
        );
        assert_eq!(parse_target("/rr_gcode?gcode=%3b"), Err("bad escape"));
        assert_eq!(parse_target("/rr_gcode?gcode=%4"), Err("bad escape"));
        assert_eq!(parse_target("/rr_gcode?gcode"), Err("bad qualifier key"));
        assert_eq!(parse_target("/rr_gcode?a=1&"), Err("bad qualifier key"));
        assert_eq!(parse_target("/rr_gcode?a%41=1"), Err("bad qualifier key"));
        assert!(parse_target("/x?a=1&b=2&c=3&d=4&e=5").is_ok());
        assert_eq!(
            parse_target("/x?a=1&b=2&c=3&d=4&e=5&f=6"),
            Err("too many keys in qualifier")
        );
    }

    #[test]
    fn keys_and_lookups() {
        assert_eq!(session_key("123"), 123);
        assert_eq!(session_key(" 42abc"), 42);
        assert_eq!(session_key("abc"), 0);
        assert_eq!(session_key("99999999999"), 0);
        let v = json!({"a": {"b": [1, {"c": 2}]}});
        assert_eq!(crate::sim::firmware::lookup(&v, "a.b[1].c"), json!(2));
        assert_eq!(
            crate::sim::firmware::lookup(&v, "a.b[].c"),
            json!([null, 2])
        );
        assert_eq!(crate::sim::firmware::lookup(&v, "a.x"), Value::Null);
        assert_eq!(crate::sim::firmware::lookup(&v, "a.b[9"), Value::Null);
        assert_eq!(crate::sim::firmware::lookup(&v, ""), v);
    }
}
