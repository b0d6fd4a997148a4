//! The served simulator's camera and operator, from the host's side. A real bench has
//! neither: a Duet serves no camera, and nobody at a real bench answers a socket. These
//! exist so that a whole protocol can run across a pty or HTTP with vision and the
//! operator in the loop.
//!
//! - Over a pty, the side door (`labrun FILE --port P --camera sim`): [`SideDoorCamera`]
//!   renders the served bench's world, and [`side_door_operator`] carries out pause, fill
//!   and place steps there.
//! - Over HTTP, the simulator's own endpoints beside the Duet API (`server::http`):
//!   [`HttpCamera`] at `GET /labrun/capture`, [`HttpOperator`] at `POST /labrun/operator`.
//!
//! This is host code (it implements `backend`'s traits), kept beside the boards it talks
//! to; the boards themselves import nothing from the host.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use opencv::core::{Mat, MatTraitConst, Vector};
use opencv::imgcodecs;
use serde_json::Value;

use crate::backend::http::{agent, base_url, read_error, transport_error};
use crate::backend::{BackendError, Camera, ErrorKind};
use crate::plan::{Plan, StepAction};

/// The largest frame the side door accepts (a 1280x720 PNG is about 1–2 MB).
const MAX_FRAME_BYTES: usize = 32 << 20;

/// The longest frame the HTTP camera endpoint may send, bytes.
const MAX_HTTP_FRAME_BYTES: u64 = 64 << 20;

fn request(path: &Path, req: &str) -> Result<(String, Vec<u8>), BackendError> {
    let lost = |why: String| {
        BackendError::new(
            ErrorKind::Disconnected,
            format!("the simulator's side door {}: {why}", path.display()),
        )
    };
    let mut s = UnixStream::connect(path).map_err(|e| lost(e.to_string()))?;
    let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
    s.write_all(format!("{req}\n").as_bytes())
        .map_err(|e| lost(e.to_string()))?;
    let mut r = BufReader::new(s);
    let mut head = String::new();
    r.by_ref()
        .take(512)
        .read_line(&mut head)
        .map_err(|e| lost(e.to_string()))?;
    let head = head.trim_end().to_owned();
    if let Some(why) = head.strip_prefix("error ") {
        return Err(BackendError::new(
            ErrorKind::Fault,
            format!("the simulator refused `{req}`: {why}"),
        ));
    }
    let mut body = Vec::new();
    if let Some(n) = head.strip_prefix("png ") {
        let n: usize = n
            .parse()
            .ok()
            .filter(|&n| n <= MAX_FRAME_BYTES)
            .ok_or_else(|| lost(format!("a bad frame header `{head}`")))?;
        body.resize(n, 0);
        r.read_exact(&mut body).map_err(|e| lost(e.to_string()))?;
    }
    Ok((head, body))
}

/// Frames from the served simulator.
pub struct SideDoorCamera {
    path: PathBuf,
}

impl SideDoorCamera {
    pub fn new(path: impl Into<PathBuf>) -> Self {
        SideDoorCamera { path: path.into() }
    }
}

impl Camera for SideDoorCamera {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let (_, png) = request(&self.path, "capture")?;
        let buf = Vector::<u8>::from_slice(&png);
        let img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(|e| {
            BackendError::new(ErrorKind::Fault, format!("a bad frame: {}", e.message))
        })?;
        if img.empty() {
            return Err(BackendError::new(
                ErrorKind::Fault,
                "the simulator sent a frame that is not an image",
            ));
        }
        Ok(img)
    }
}

/// The served simulator's operator: carries out a pause, fill or place step there. The
/// step is named by its JSON, which the server matches against its own plan.
pub fn side_door_operator(
    path: impl Into<PathBuf>,
) -> impl FnMut(&StepAction) -> Result<(), String> {
    let path = path.into();
    move |a: &StepAction| {
        let json = serde_json::to_string(a).map_err(|e| e.to_string())?;
        request(&path, &format!("operator {json}"))
            .map(|_| ())
            .map_err(|e| e.message)
    }
}

/// The simulated bench's camera, served by `labrun::server::http` at `GET /labrun/capture`
/// (a PNG). A real Duet has no camera; this is for running the HTTP backend end to end on
/// the simulator.
pub struct HttpCamera {
    url: String,
    agent: ureq::Agent,
}

impl HttpCamera {
    /// The camera of the simulator at `url` (`http://host:port`).
    pub fn new(url: &str) -> Result<HttpCamera, BackendError> {
        Ok(HttpCamera {
            url: format!("{}/labrun/capture", base_url(url)?),
            agent: agent(Duration::from_secs(30)),
        })
    }
}

impl Camera for HttpCamera {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let what = format!("GET {}", self.url);
        let resp = match self.agent.get(&self.url).call() {
            Ok(r) => r,
            Err(ureq::Error::Status(code, r)) => {
                let why = refusal(r).unwrap_or_else(|| "no simulated camera there".to_owned());
                return Err(BackendError::new(
                    ErrorKind::Fault,
                    format!("{what}: the server answered {code}: {why}"),
                ));
            }
            Err(ureq::Error::Transport(t)) => return Err(transport_error(&what, &t)),
        };
        let mut bytes = Vec::new();
        resp.into_reader()
            .take(MAX_HTTP_FRAME_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| read_error(&what, &e))?;
        if bytes.len() as u64 > MAX_HTTP_FRAME_BYTES {
            return Err(BackendError::new(
                ErrorKind::Fault,
                format!(
                    "{what}: the frame is larger than {} MiB",
                    MAX_HTTP_FRAME_BYTES >> 20
                ),
            ));
        }
        let buf = Vector::<u8>::from_slice(&bytes);
        let img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(|e| {
            BackendError::new(
                ErrorKind::Fault,
                format!("{what}: the frame does not decode: {}", e.message),
            )
        })?;
        if img.empty() {
            return Err(BackendError::new(
                ErrorKind::Fault,
                format!("{what}: the answer ({} bytes) is not an image", bytes.len()),
            ));
        }
        Ok(img)
    }
}

/// The simulated operator, served by `labrun::server::http` at `POST /labrun/operator`: for
/// each pause, fill and place step the executor hands it, it posts `{"step": N, "kind":
/// "pause"}` (N counts the plan's steps from 1), and the server does what that step of its
/// plan says to the simulated world (and presses OK on a pause's message box).
pub struct HttpOperator {
    url: String,
    agent: ureq::Agent,
    steps: Vec<StepAction>,
    next: usize,
}

impl HttpOperator {
    /// The operator of the simulator at `url`, for `plan` (the plan the server was given).
    pub fn new(url: &str, plan: &Plan) -> Result<HttpOperator, BackendError> {
        Ok(HttpOperator {
            url: format!("{}/labrun/operator", base_url(url)?),
            agent: agent(Duration::from_secs(10)),
            steps: plan.steps.iter().map(|s| s.action.clone()).collect(),
            next: 0,
        })
    }

    /// Carries out `action`, the operator's part of the next plan step that has it (the
    /// executor hands them over in order). For [`crate::exec::Executor::new`]'s operator.
    pub fn step(&mut self, action: &StepAction) -> Result<(), String> {
        let Some(i) = (self.next..self.steps.len()).find(|&i| self.steps[i] == *action) else {
            return Err(format!(
                "no step from step {} on does `{}` in the plan",
                self.next + 1,
                action.kind()
            ));
        };
        self.next = i + 1;
        self.post(i + 1, action.kind())
    }

    /// Posts step `step` (from 1) of the server's plan, which must be a `kind` step.
    pub fn post(&self, step: usize, kind: &str) -> Result<(), String> {
        let body = serde_json::json!({ "step": step, "kind": kind }).to_string();
        let what = format!("POST {} (step {step}, {kind})", self.url);
        match self
            .agent
            .post(&self.url)
            .set("Content-Type", "application/json")
            .send_string(&body)
        {
            Ok(_) => Ok(()),
            Err(ureq::Error::Status(code, r)) => {
                let why = refusal(r).unwrap_or_default();
                Err(format!("{what}: the server answered {code}: {why}"))
            }
            Err(ureq::Error::Transport(t)) => Err(format!("{what} failed: {t}")),
        }
    }
}

/// The reason a served simulator gave for refusing a request: its JSON body's `err`.
fn refusal(r: ureq::Response) -> Option<String> {
    let body = r.into_string().ok()?;
    let v: Value = serde_json::from_str(&body).ok()?;
    v["err"].as_str().map(str::to_owned)
}
