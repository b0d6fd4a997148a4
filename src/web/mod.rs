//! `labrun serve`: one long-running process that owns one bench, runs queued protocols on it
//! one at a time, and serves the bench's web page and the JSON API the page uses
//! (`docs/openapi.yaml`).
//!
//! Threads: one accepts connections and hands each request to a thread of its own (at most
//! [`MAX_CLIENTS`] at once, so a flood of slow clients is refused, never queued); one, the
//! runner, owns the bench and runs the queue. They share `Shared` under one mutex, held
//! only to read or change a few fields, never across I/O. Live events go to each browser
//! through a bounded channel: a client that does not keep up is dropped, so no client can
//! stall a run.
//!
//! Security: the server listens on loopback unless told otherwise, and then needs a token
//! (given, or generated and printed at start) on every request that changes anything, as
//! `Authorization: Bearer TOKEN`. No cookie carries authority, and every change must be a
//! `POST` with a JSON body, which a page on another site cannot send without a CORS
//! preflight this server never answers. A protocol that comes in is checked as a file is
//! (size limits, the same diagnostics), and is always planned for the server's own machine,
//! so its text cannot make the server read a file. Run ids and frame numbers are looked up
//! among the runs that exist, never joined into a path.

mod api;
mod handle;
mod run;

pub use handle::{BenchHandle, HoldError, QueueError, Under};

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex};

use miette::Diagnostic;
use thiserror::Error;

use crate::driver::Compiled;

/// Requests served at once; one more is answered 503 at once.
pub const MAX_CLIENTS: usize = 64;
/// Events a browser may fall behind by before it is dropped.
pub const EVENT_BACKLOG: usize = 1024;

/// What stops `labrun serve` from starting.
#[derive(Debug, Error, Diagnostic)]
pub enum WebError {
    #[error("cannot listen on {addr}: {why}")]
    #[diagnostic(
        code(labrun::web::listen),
        help("is another labrun serve (or another server) on that port? pick one with --listen HOST:PORT")
    )]
    Listen { addr: String, why: String },
    #[error("the machine `{spec}` cannot be loaded")]
    #[diagnostic(code(labrun::web::machine))]
    Machine { spec: String },
    #[error("cannot start the server's {what} thread: {why}")]
    #[diagnostic(code(labrun::web::thread))]
    Thread { what: &'static str, why: String },
}

/// The bench a server owns.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum WebBench {
    /// The built-in simulator, one bench per run (`--sim`).
    #[default]
    Sim,
    /// A board over USB serial: a Duet, or `labrun sim serve`'s pty link (`--port`).
    Port(String),
    /// A Duet over its HTTP API (`--duet`).
    Duet(String),
}

/// How `labrun serve` runs.
#[derive(Debug, Clone)]
pub struct WebOptions {
    /// The bench: the built-in simulator or a board.
    pub bench: WebBench,
    /// With a board, its camera: `sim` (a served simulator's camera, and its operator's
    /// hands) or a V4L2 device (a person carries out the operator steps).
    pub camera: String,
    /// HOST:PORT to listen on.
    pub listen: String,
    /// The token every change must carry; needed off loopback.
    pub token: Option<String>,
    /// Where run folders go (the same as `labrun FILE --runs`).
    pub runs: PathBuf,
    /// Where the protocols a client may name by file name are (`protocols/`).
    pub protocols: PathBuf,
    /// The bench's machine: a built-in name or a machine file.
    pub machine: String,
    /// Seed of the simulated bench; each run adds its number.
    pub seed: u64,
    /// Run on the wall clock instead of fast-forward.
    pub realtime: bool,
}

/// A run waiting its turn.
pub(crate) struct Queued {
    pub ticket: u64,
    pub job: Job,
}

pub(crate) enum Job {
    /// A protocol to run: its file's name and its plan.
    Fresh {
        name: String,
        compiled: Box<Compiled>,
    },
    /// A run under `runs/` to carry on (`POST /api/runs/{id}/resume`), with what the
    /// operator settled (`TUBE=PLACE`, as `labrun resume --tube` takes it).
    Resume { id: String, settle: Vec<String> },
}

impl Queued {
    /// The run folder a resume carries on, by its id.
    pub(crate) fn resumes(&self) -> Option<&str> {
        match &self.job {
            Job::Resume { id, .. } => Some(id),
            Job::Fresh { .. } => None,
        }
    }
}

/// The run under way.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Current {
    pub ticket: u64,
    /// The run folder's name under `runs/`: the run's id.
    pub id: String,
    pub protocol: String,
    pub steps: usize,
    /// The step under way (1-based) and its text; 0 before the first.
    pub step: usize,
    pub step_text: String,
    pub line: usize,
    pub lines: usize,
    /// Machine time, seconds.
    pub t: f64,
    /// The estimate's whole machine time, seconds.
    pub estimate_s: f64,
    /// The operator's request waiting for an answer.
    pub prompt: Option<String>,
    /// Frames read so far.
    pub frames: usize,
    pub stopping: bool,
    /// Held before its next step ([`handle::pause`]).
    pub paused: bool,
}

#[derive(Default)]
pub(crate) struct State {
    pub queue: std::collections::VecDeque<Queued>,
    pub current: Option<Current>,
    pub next_ticket: u64,
    /// Tickets cancelled after the runner took them off the queue but before their run was
    /// under way: each run is stopped as soon as it starts.
    pub doomed: std::collections::HashSet<u64>,
    /// Runs finished by this server: ticket and run id, with how each ended.
    pub done: Vec<(u64, String, String)>,
    /// The bench as the last run left it, for the deck view: its plan and state.
    pub deck: Option<(crate::plan::Plan, crate::draw::DeckState)>,
    pub shutting_down: bool,
}

/// What the request threads and the runner share.
pub(crate) struct Shared {
    pub opts: WebOptions,
    pub machine: crate::machine::Machine,
    pub state: Mutex<State>,
    /// Wakes the runner when a protocol is queued or the server shuts down.
    pub wake: Condvar,
    /// Set to stop the run under way safely.
    pub stop: Arc<AtomicBool>,
    /// Set to hold the run under way before its next step.
    pub pause: Arc<AtomicBool>,
    /// The operator's answer to the request waiting (one at a time).
    pub answer: Mutex<Option<SyncSender<()>>>,
    pub hub: Hub,
    pub clients: AtomicUsize,
    /// What the run list shows of each journal, by run id (see `api::summary`).
    pub summaries: Mutex<std::collections::HashMap<String, api::Summary>>,
}

impl Shared {
    pub(crate) fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The name of the thread that runs the queue's runs, one after the other.
pub const RUNNER_THREAD: &str = "labrun-runner";

/// The browsers watching: each has a bounded channel of events, each event's text made
/// once and shared.
#[derive(Default)]
pub(crate) struct Hub {
    clients: Mutex<Vec<SyncSender<Arc<str>>>>,
    /// In-process listeners ([`handle::BenchHandle::listen`]): called with every event.
    listeners: Mutex<Vec<Listener>>,
}

type Listener = Box<dyn Fn(&str, &serde_json::Value) + Send + Sync>;

impl Hub {
    /// A new watcher's events.
    pub(crate) fn subscribe(&self) -> Receiver<Arc<str>> {
        let (tx, rx) = std::sync::mpsc::sync_channel(EVENT_BACKLOG);
        self.clients
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(tx);
        rx
    }

    /// Sends an event (`kind`, with its JSON `data`) to every watcher; one that has gone or
    /// fallen behind is dropped. Each event carries `wall_ms`, the wall clock (ms since the
    /// Unix epoch) when it was published, right after the journal wrote its record: a
    /// watcher can tell how long it took to reach it.
    pub(crate) fn publish(&self, kind: &str, data: &serde_json::Value) {
        let mut data = data.clone();
        if let Some(o) = data.as_object_mut() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64() * 1000.0);
            o.insert(
                "wall_ms".into(),
                serde_json::json!((now * 1000.0).round() / 1000.0),
            );
        }
        for l in self
            .listeners
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
        {
            l(kind, &data);
        }
        let text: Arc<str> = format!("event: {kind}\ndata: {data}\n\n").into();
        let mut clients = self.clients.lock().unwrap_or_else(|e| e.into_inner());
        clients.retain(|c| match c.try_send(text.clone()) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
        });
    }

    pub(crate) fn listen(&self, f: Listener) {
        self.listeners
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(f);
    }

    pub(crate) fn watchers(&self) -> usize {
        self.clients.lock().unwrap_or_else(|e| e.into_inner()).len()
    }
}

/// A running `labrun serve`.
pub struct WebServer {
    addr: SocketAddr,
    token: Option<String>,
    shared: Arc<Shared>,
    server: Arc<tiny_http::Server>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

/// A token nobody can guess: 128 bits from the system's random source.
fn new_token() -> String {
    use rand::RngCore;
    let mut bytes = [0u8; 16];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl WebServer {
    /// Starts the server: it listens, and its runner waits for protocols.
    pub fn start(mut opts: WebOptions) -> Result<WebServer, WebError> {
        let machine = crate::driver::resolve_machine(
            &opts.machine,
            Path::new(""),
            None,
            &crate::diag::Source::new("--machine", ""),
        )
        .map_err(|_| WebError::Machine {
            spec: opts.machine.clone(),
        })?;
        let server = tiny_http::Server::http(&opts.listen).map_err(|e| WebError::Listen {
            addr: opts.listen.clone(),
            why: e.to_string(),
        })?;
        let addr = match server.server_addr() {
            tiny_http::ListenAddr::IP(a) => a,
            #[allow(unreachable_patterns)]
            _ => {
                return Err(WebError::Listen {
                    addr: opts.listen.clone(),
                    why: "not an IP address".into(),
                })
            }
        };
        if !is_loopback(&addr) && opts.token.is_none() {
            opts.token = Some(new_token());
        }
        let token = opts.token.clone();
        let shared = Arc::new(Shared {
            opts,
            machine,
            state: Mutex::new(State::default()),
            wake: Condvar::new(),
            stop: Arc::new(AtomicBool::new(false)),
            pause: Arc::new(AtomicBool::new(false)),
            answer: Mutex::new(None),
            hub: Hub::default(),
            clients: AtomicUsize::new(0),
            summaries: Mutex::default(),
        });
        let server = Arc::new(server);
        let mut threads = Vec::new();
        {
            let shared = shared.clone();
            // Named, so that its CPU time can be told from the serving threads'
            // (`benches/web.rs`).
            let runner = std::thread::Builder::new()
                .name(RUNNER_THREAD.into())
                .spawn(move || run::runner(&shared))
                .map_err(|e| WebError::Thread {
                    what: "runner",
                    why: e.to_string(),
                })?;
            threads.push(runner);
        }
        {
            let shared = shared.clone();
            let server = server.clone();
            threads.push(std::thread::spawn(move || accept(&server, &shared)));
        }
        Ok(WebServer {
            addr,
            token,
            shared,
            server,
            threads,
        })
    }

    /// The bench this server owns, for its other faces ([`crate::sila`]).
    pub fn handle(&self) -> BenchHandle {
        BenchHandle(self.shared.clone())
    }

    /// `http://HOST:PORT`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The runs under `runs/` that ended early and can be resumed from the page, newest
    /// first (as `GET /api/bench` lists them).
    pub fn interrupted(&self) -> Vec<String> {
        api::interrupted(&self.shared)
    }

    /// The token changes must carry, if one is needed.
    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Stops the run under way safely (as SIGINT does) and the server with it, and waits
    /// for both.
    pub fn shutdown(mut self) {
        self.stop_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }

    fn stop_all(&self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.lock().shutting_down = true;
        self.shared.wake.notify_all();
        self.server.unblock();
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.stop_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Accepts requests until the server is unblocked, each on a thread of its own.
fn accept(server: &tiny_http::Server, shared: &Arc<Shared>) {
    for req in server.incoming_requests() {
        if shared.lock().shutting_down {
            let _ = req.respond(tiny_http::Response::empty(503));
            break;
        }
        if shared.clients.fetch_add(1, Ordering::SeqCst) >= MAX_CLIENTS {
            shared.clients.fetch_sub(1, Ordering::SeqCst);
            let _ = req.respond(api::error(
                503,
                "labrun::web::busy",
                "too many clients at once",
            ));
            continue;
        }
        let shared = shared.clone();
        std::thread::spawn(move || {
            api::handle(req, &shared);
            shared.clients.fetch_sub(1, Ordering::SeqCst);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_watcher_that_falls_behind_is_dropped_and_the_others_still_hear() {
        let hub = Hub::default();
        let slow = hub.subscribe();
        let fast = hub.subscribe();
        let data = serde_json::json!({"n": 1});
        for _ in 0..EVENT_BACKLOG {
            hub.publish("x", &data);
            let got = fast.recv().unwrap();
            assert!(
                got.starts_with("event: x\ndata: {\"n\":1,\"wall_ms\":"),
                "{got}"
            );
        }
        assert_eq!(hub.watchers(), 2);
        // The slow one's channel is full: the next event drops it, not the run.
        hub.publish("x", &data);
        assert_eq!(hub.watchers(), 1);
        assert!(fast.recv().is_ok());
        drop(slow);
        drop(fast);
        hub.publish("x", &data);
        assert_eq!(hub.watchers(), 0);
    }

    #[test]
    fn off_loopback_a_token_is_made_and_it_cannot_be_guessed() {
        let a = new_token();
        let b = new_token();
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert!(is_loopback(&"127.0.0.1:1".parse().unwrap()));
        assert!(is_loopback(&"[::1]:1".parse().unwrap()));
        assert!(!is_loopback(&"0.0.0.0:1".parse().unwrap()));
    }
}
