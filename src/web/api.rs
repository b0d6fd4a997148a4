//! The JSON API and the page, request by request. Errors are JSON:
//! `{"error": {"code": "labrun::…", "message": "…", "diagnostics": "…"}}`, with the same
//! diagnostic codes as the command line.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use serde_json::{json, Value};
use tiny_http::{Header, Method, Request, Response, StatusCode};

use super::{Job, Queued, Shared, WebBench};
use crate::diag::Style;
use crate::syntax::{Format, MAX_SOURCE_BYTES};

/// The page, with everything it needs inside it.
const PAGE: &str = include_str!("page.html");
/// The largest request body read: a protocol at its size limit, quoted as JSON.
const MAX_BODY: usize = 2 * MAX_SOURCE_BYTES + 4096;
/// How long a request's body may take to arrive.
const BODY_TIMEOUT: Duration = Duration::from_secs(10);
/// How often a watcher with nothing to hear gets a comment, so a gone browser is noticed.
const KEEPALIVE: Duration = Duration::from_secs(10);

type Reply = Response<std::io::Cursor<Vec<u8>>>;

fn header(k: &str, v: &str) -> Header {
    Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("a valid header")
}

fn json_reply(status: u16, v: &Value) -> Reply {
    Response::from_string(v.to_string())
        .with_status_code(StatusCode(status))
        .with_header(header("Content-Type", "application/json"))
        .with_header(header("Cache-Control", "no-store"))
}

/// An error as JSON, with a diagnostic code.
pub(super) fn error(status: u16, code: &str, message: &str) -> Reply {
    json_reply(
        status,
        &json!({"error": {"code": code, "message": message}}),
    )
}

pub(super) fn handle(mut req: Request, shared: &Arc<Shared>) {
    let url = req.url().to_owned();
    let path = url.split(['?', '#']).next().unwrap_or("").to_owned();
    let parts: Vec<&str> = path.split('/').filter(|s| !s.is_empty()).collect();
    let method = req.method().clone();
    if method == Method::Post {
        if let Err(reply) = authorised(&req, shared) {
            let _ = req.respond(reply);
            return;
        }
    }
    let reply = match (&method, parts.as_slice()) {
        (Method::Get, []) => Response::from_string(PAGE)
            .with_header(header("Content-Type", "text/html; charset=utf-8"))
            .with_header(header(
                "Content-Security-Policy",
                "default-src 'self'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src 'self' data:; connect-src 'self'",
            )),
        (Method::Get, ["api", "bench"]) => json_reply(200, &bench(shared)),
        (Method::Get, ["api", "deck.svg"]) => deck(shared),
        (Method::Get, ["api", "events"]) => {
            events(req, shared);
            return;
        }
        (Method::Get, ["api", "runs"]) => json_reply(200, &runs(shared)),
        (Method::Post, ["api", action @ ("runs" | "check")]) => {
            let raw = req.headers().iter().any(|h| {
                h.field.equiv("Content-Type")
                    && h.value.as_str().starts_with("application/octet-stream")
            });
            type Handler = fn(&Shared, &Value, Option<Vec<u8>>) -> Reply;
            let go: Handler = if *action == "runs" { submit } else { check };
            match body(&mut req) {
                Ok(b) if raw => go(
                    shared,
                    &json!({"name": query(&url, "name").unwrap_or("protocol.proto")}),
                    Some(b),
                ),
                Ok(b) => match json_body(&b) {
                    Ok(v) => go(shared, &v, None),
                    Err(reply) => reply,
                },
                Err(reply) => reply,
            }
        }
        (Method::Get, ["api", "runs", id]) => match run_dir(shared, id) {
            Some(dir) => run_detail(shared, &dir, id),
            None => no_run(id),
        },
        (Method::Post, ["api", "runs", id, "stop"]) => stop(shared, id),
        (Method::Post, ["api", "runs", id, "operator"]) => operator(shared, id),
        (Method::Post, ["api", "runs", id, "resume"]) => match body(&mut req).and_then(|b| json_body(&b)) {
            Ok(v) => resume(shared, id, &v),
            Err(reply) => reply,
        },
        (Method::Get, ["api", "runs", id, "frames", n]) => frame(shared, id, n),
        (Method::Get, ["api", "runs", id, "archive"]) => archive(shared, id),
        (Method::Get | Method::Post, _) => {
            error(404, "labrun::web::not_found", "no such page or API")
        }
        _ => error(405, "labrun::web::method", "only GET and POST are served"),
    };
    let _ = req.respond(reply);
}

/// A change needs a JSON body (so another site's page cannot send it without a preflight)
/// and, where the server has one, the token.
fn authorised(req: &Request, shared: &Shared) -> Result<(), Reply> {
    let get = |name: &'static str| {
        req.headers()
            .iter()
            .find(|h| h.field.equiv(name))
            .map(|h| h.value.as_str().to_owned())
    };
    // Neither is a type a form on another site can send without a preflight.
    let typed = get("Content-Type").is_some_and(|v| {
        matches!(
            v.split(';').next().unwrap_or("").trim(),
            "application/json" | "application/octet-stream"
        )
    });
    if !typed {
        return Err(error(
            415,
            "labrun::web::content_type",
            "a change is a POST with Content-Type: application/json (or application/octet-stream for a protocol file's bytes)",
        ));
    }
    if let Some(token) = &shared.opts.token {
        let given = get("Authorization");
        let ok = given
            .as_deref()
            .and_then(|v| v.strip_prefix("Bearer "))
            .is_some_and(|t| constant_time_eq(t.trim().as_bytes(), token.as_bytes()));
        if !ok {
            return Err(error(
                401,
                "labrun::web::token",
                "this server needs its token: Authorization: Bearer TOKEN",
            ));
        }
    }
    Ok(())
}

/// Compares without stopping at the first difference, so the time taken says nothing of
/// how much of a guess was right.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The request's body, at most [`MAX_BODY`] bytes.
fn body(req: &mut Request) -> Result<Vec<u8>, Reply> {
    if req.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(error(
            413,
            "labrun::syntax::too_large",
            "the request is larger than a protocol may be",
        ));
    }
    let started = std::time::Instant::now();
    let mut bytes = Vec::new();
    let mut reader = req.as_reader().take(MAX_BODY as u64 + 1);
    let mut buf = [0u8; 8192];
    loop {
        if started.elapsed() > BODY_TIMEOUT {
            return Err(error(
                408,
                "labrun::web::slow",
                "the request's body took too long",
            ));
        }
        match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => bytes.extend_from_slice(&buf[..n]),
            Err(e) => {
                return Err(error(
                    400,
                    "labrun::web::body",
                    &format!("cannot read the body: {e}"),
                ))
            }
        }
    }
    if bytes.len() > MAX_BODY {
        return Err(error(
            413,
            "labrun::syntax::too_large",
            "the request is larger than a protocol may be",
        ));
    }
    Ok(bytes)
}

fn json_body(bytes: &[u8]) -> Result<Value, Reply> {
    serde_json::from_slice(bytes).map_err(|e| {
        error(
            400,
            "labrun::web::json",
            &format!("the body is not the JSON this API takes: {e}"),
        )
    })
}

/// A query parameter's value (`?name=…`), undecoded: only the characters a file name keeps
/// are used from it.
fn query<'a>(url: &'a str, key: &str) -> Option<&'a str> {
    url.split_once('?')?
        .1
        .split('&')
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
}

fn bench(shared: &Shared) -> Value {
    // Read from the disk before the lock is taken: nothing holds it across I/O.
    let protocols = protocol_names(&shared.opts.protocols);
    let interrupted = interrupted(shared);
    let st = shared.lock();
    json!({
        "bench": match &shared.opts.bench {
            WebBench::Sim => "sim",
            WebBench::Port(_) => "port",
            WebBench::Duet(_) => "duet",
        },
        "board": match &shared.opts.bench {
            WebBench::Sim => None,
            WebBench::Port(p) | WebBench::Duet(p) => Some(p),
        },
        "camera": (shared.opts.bench != WebBench::Sim).then_some(&shared.opts.camera),
        "machine": shared.machine.name,
        "seed": shared.opts.seed,
        "realtime": shared.opts.realtime,
        "token_needed": shared.opts.token.is_some(),
        "current": st.current,
        "queued": st.queue.iter().map(|q| match &q.job {
            Job::Fresh { compiled, .. } => json!({"ticket": q.ticket, "protocol": compiled.plan.protocol}),
            Job::Resume { id, .. } => json!({"ticket": q.ticket, "resume": id}),
        }).collect::<Vec<_>>(),
        "done": st.done.iter().map(|(t, id, how)| json!({"ticket": t, "run": id, "how": how})).collect::<Vec<_>>(),
        "watchers": shared.hub.watchers(),
        "protocols": protocols,
        "interrupted": interrupted,
    })
}

/// The deck view: the bench as the run under way (or the last) believes it to be.
fn deck(shared: &Shared) -> Reply {
    let svg = match &shared.lock().deck {
        Some((plan, st)) => crate::draw::deck(&shared.machine, plan, st),
        None => {
            let plan = crate::plan::Plan {
                protocol: String::new(),
                machine: shared.machine.name.clone(),
                tubes: Vec::new(),
                blocks: Vec::new(),
                steps: Vec::new(),
                final_locations: Vec::new(),
            };
            crate::draw::deck(&shared.machine, &plan, &Default::default())
        }
    };
    Response::from_string(svg)
        .with_header(header("Content-Type", "image/svg+xml"))
        .with_header(header("Cache-Control", "no-store"))
}

/// The protocol files a client may name: `protocols/*.proto`, `*.yaml`, `*.yml`.
pub(super) fn protocol_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_owned))
        .filter(|n| {
            matches!(
                Path::new(n).extension().and_then(|e| e.to_str()),
                Some("proto" | "yaml" | "yml")
            )
        })
        .collect();
    names.sort();
    names
}

/// The run folders under `runs/`, newest first.
fn run_ids(shared: &Shared) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(&shared.opts.runs)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().join("journal.jsonl").is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_owned))
        .collect();
    ids.sort();
    ids.reverse();
    ids
}

/// The folder of run `id`, if `id` names one: looked up among the folders that exist, so no
/// `..` or `/` can reach anything else.
fn run_dir(shared: &Shared, id: &str) -> Option<PathBuf> {
    run_ids(shared)
        .into_iter()
        .find(|r| r == id)
        .map(|r| shared.opts.runs.join(r))
}

fn no_run(id: &str) -> Reply {
    error(
        404,
        "labrun::web::no_run",
        &format!("no run `{}` under the runs folder", id.escape_debug()),
    )
}

/// A journal's records, as far as they can be read.
fn records(dir: &Path) -> Vec<Value> {
    crate::exec::journal::read(&dir.join("journal.jsonl"))
        .map(|r| r.values())
        .unwrap_or_default()
}

/// How a run's journal ends: `finished`, `stopped` (a safe stop) or `cut off` (the process
/// ended mid-run: a resume can carry it on).
fn ending(records: &[Value]) -> &'static str {
    match records.last().and_then(|r| r["ev"].as_str()) {
        Some("end") => "finished",
        Some("stop") => "stopped",
        _ => "cut off",
    }
}

/// What the run list shows of a journal: its first record, how many records it holds and
/// how it ends. Kept by run id with the journal's length and modification time, and read
/// again only when either changes: a finished run's journal is read once, not at every
/// request for the list or the page.
#[derive(Debug, Clone)]
pub(crate) struct Summary {
    stamp: (u64, Option<std::time::SystemTime>),
    first: Value,
    records: usize,
    ending: &'static str,
}

/// Run `id`'s summary, from the cache while its journal is unchanged.
fn summary(shared: &Shared, id: &str) -> Summary {
    let journal = shared.opts.runs.join(id).join("journal.jsonl");
    let stamp = std::fs::metadata(&journal).map_or((0, None), |m| (m.len(), m.modified().ok()));
    let cached = shared
        .summaries
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(id)
        .filter(|s| s.stamp == stamp && stamp.1.is_some())
        .cloned();
    if let Some(s) = cached {
        return s;
    }
    // Read with no lock held.
    let recs = records(&shared.opts.runs.join(id));
    let s = Summary {
        stamp,
        first: recs.first().cloned().unwrap_or(Value::Null),
        records: recs.len(),
        ending: ending(&recs),
    };
    shared
        .summaries
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(id.to_owned(), s.clone());
    s
}

fn runs(shared: &Shared) -> Value {
    let current = shared.lock().current.as_ref().map(|c| c.id.clone());
    let ids = run_ids(shared);
    let list: Vec<Value> = ids
        .iter()
        .take(200)
        .map(|id| {
            let s = summary(shared, id);
            let state = if current.as_deref() == Some(id.as_str()) {
                "running"
            } else {
                s.ending
            };
            json!({
                "id": id,
                "protocol": s.first["protocol"],
                "backend": s.first["backend"],
                "steps": s.first["steps"],
                "records": s.records,
                "state": state,
            })
        })
        .collect();
    // Forget the runs whose folders are gone.
    shared
        .summaries
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|id, _| ids.contains(id));
    json!({ "runs": list })
}

/// Runs among the 50 newest that were cut off or stopped early (not the one under way,
/// nor one a resume is queued for): a resume can carry them on.
pub(super) fn interrupted(shared: &Shared) -> Vec<String> {
    let busy = busy_runs(shared);
    run_ids(shared)
        .into_iter()
        .take(50)
        .filter(|id| !busy.contains(id))
        .filter(|id| summary(shared, id).ending != "finished")
        .collect()
}

/// The run under way and the runs a resume is queued for.
fn busy_runs(shared: &Shared) -> Vec<String> {
    let st = shared.lock();
    st.current
        .iter()
        .map(|c| c.id.clone())
        .chain(
            st.queue
                .iter()
                .filter_map(|q| q.resumes().map(str::to_owned)),
        )
        .collect()
}

fn run_detail(shared: &Shared, dir: &Path, id: &str) -> Reply {
    let recs = records(dir);
    let frames: Vec<&Value> = recs.iter().filter(|r| r["frame"].is_string()).collect();
    let state = ending(&recs);
    let resume = (state != "finished" && !busy_runs(shared).iter().any(|b| b == id))
        .then(|| resume_info(shared, dir));
    json_reply(
        200,
        &json!({
            "id": id,
            "state": state,
            "frames": frames.len(),
            "records": recs,
            "resume": resume,
        }),
    )
}

/// What a resume of the run in `dir` would meet: the tube that was being moved when it
/// ended, with where it came from and where it was going (the two places the operator may
/// settle it at), and what would refuse the resume as things stand (`null` if nothing):
/// `labrun::resume::in_doubt` until the operator says where that tube is.
fn resume_info(shared: &Shared, dir: &Path) -> Value {
    let folder = crate::runfolder::load(dir);
    let moving = folder.as_ref().ok().and_then(|f| {
        let (tube, from, to) = f.replay.ledger.transfer_ends()?;
        Some(json!({"tube": tube, "from": from.to_string(), "to": to.to_string()}))
    });
    let refused = match folder {
        Err(e) => Some(e.into()),
        Ok(_) => check_resume(shared, dir, &[]).err(),
    }
    .map(|e| {
        let (code, message) = super::run::refusal(&e);
        json!({"code": code, "message": message})
    });
    json!({"moving": moving, "refused": refused})
}

/// Whether the run in `dir` can be resumed on this server's bench, with `settle`: the checks
/// the runner makes again when it carries the resume out.
fn check_resume(shared: &Shared, dir: &Path, settle: &[String]) -> Result<(), super::run::Refusal> {
    super::run::prepare(dir, settle, &shared.opts.bench).map(drop)
}

/// `POST /api/runs/{id}/resume` with `{"tubes": {TUBE: PLACE, …}}` (optional): what the
/// operator settled, checked as `labrun resume --tube TUBE=PLACE` checks it, and the resume
/// queued. Refused, with `labrun resume`'s codes, where it would refuse; nothing in the
/// folder changes until the runner carries it out.
fn resume(shared: &Shared, id: &str, body: &Value) -> Reply {
    let Some(dir) = run_dir(shared, id) else {
        return no_run(id);
    };
    let settle: Vec<String> = match body.get("tubes") {
        None | Some(Value::Null) => Vec::new(),
        Some(Value::Object(m)) => {
            let mut out = Vec::with_capacity(m.len());
            for (tube, place) in m {
                let Some(place) = place.as_str() else {
                    return error(
                        400,
                        "labrun::web::body",
                        &format!(
                            "`tubes.{}` is a place's name, a string",
                            tube.escape_debug()
                        ),
                    );
                };
                out.push(format!("{tube}={place}"));
            }
            out
        }
        Some(_) => {
            return error(
                400,
                "labrun::web::body",
                "`tubes` is an object: each tube in doubt and the place it is at",
            )
        }
    };
    if busy_runs(shared).iter().any(|b| b == id) {
        return error(
            409,
            "labrun::web::busy",
            &format!("run `{}` is under way or already queued", id.escape_debug()),
        );
    }
    if let Err(e) = check_resume(shared, &dir, &settle) {
        let (code, message) = super::run::refusal(&e);
        return error(409, code.as_deref().unwrap_or("labrun::resume"), &message);
    }
    let mut st = shared.lock();
    if st.shutting_down {
        return error(503, "labrun::web::shutting_down", "the server is stopping");
    }
    // Checked again under the lock: two presses of Resume queue one resume.
    if st.current.as_ref().is_some_and(|c| c.id == id)
        || st.queue.iter().any(|q| q.resumes() == Some(id))
    {
        return error(
            409,
            "labrun::web::busy",
            &format!("run `{}` is under way or already queued", id.escape_debug()),
        );
    }
    st.next_ticket += 1;
    let ticket = st.next_ticket;
    st.queue.push_back(Queued {
        ticket,
        job: Job::Resume {
            id: id.to_owned(),
            settle: settle.clone(),
        },
    });
    let ahead = st.queue.len() - 1 + usize::from(st.current.is_some());
    drop(st);
    shared.wake.notify_all();
    json_reply(
        202,
        &json!({"ticket": ticket, "run": id, "settled": settle, "ahead": ahead}),
    )
}

/// Frame `n` (0-based, in the journal's order) of run `id`: the file the journal names,
/// which lies in the run's own `frames/`.
fn frame(shared: &Shared, id: &str, n: &str) -> Reply {
    let Some(dir) = run_dir(shared, id) else {
        return no_run(id);
    };
    let Ok(n) = n.parse::<usize>() else {
        return error(400, "labrun::web::frame", "a frame is a number from 0");
    };
    let recs = records(&dir);
    let Some(name) = recs
        .iter()
        .filter_map(|r| r["frame"].as_str())
        .nth(n)
        .and_then(|f| f.strip_prefix("frames/"))
        .filter(|f| !f.contains(['/', '\\']) && !f.starts_with('.'))
    else {
        return error(404, "labrun::web::frame", "no such frame in this run");
    };
    match std::fs::read(dir.join("frames").join(name)) {
        Ok(bytes) => Response::from_data(bytes)
            .with_header(header("Content-Type", "image/jpeg"))
            .with_header(header("Cache-Control", "max-age=3600")),
        Err(e) => error(
            404,
            "labrun::web::frame",
            &format!("the frame cannot be read: {e}"),
        ),
    }
}

/// The most a run folder's archive may hold: a long run's frames are a few MB.
const MAX_ARCHIVE: u64 = 512 * 1024 * 1024;

/// `GET /api/runs/{id}/archive`: run folder `id` as one tar file, named by the run: its
/// journal, plan and frames, and anything else it holds, as regular files only (no link in
/// the folder can reach outside it). A journal still being written is read as far as it
/// is.
fn archive(shared: &Shared, id: &str) -> Reply {
    let Some(dir) = run_dir(shared, id) else {
        return no_run(id);
    };
    let fail = |e: std::io::Error| {
        error(
            500,
            "labrun::web::archive",
            &format!("the run folder cannot be archived: {e}"),
        )
    };
    let files = match folder_files(&dir, MAX_ARCHIVE) {
        Ok(f) => f,
        Err(e) => return fail(e),
    };
    let mut tar = tar::Builder::new(Vec::new());
    tar.mode(tar::HeaderMode::Deterministic);
    for rel in &files {
        let Ok(bytes) = std::fs::read(dir.join(rel)) else {
            continue;
        };
        let mut h = tar::Header::new_ustar();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_entry_type(tar::EntryType::Regular);
        if let Err(e) = tar.append_data(&mut h, Path::new(id).join(rel), bytes.as_slice()) {
            return fail(e);
        }
    }
    match tar.into_inner() {
        Ok(bytes) => Response::from_data(bytes)
            .with_header(header("Content-Type", "application/x-tar"))
            .with_header(header(
                "Content-Disposition",
                &format!("attachment; filename=\"{}.tar\"", file_stem(id)),
            )),
        Err(e) => fail(e),
    }
}

/// The regular files of a run folder and of its folders one level down (`frames/`),
/// relative to it, in name order; symbolic links are skipped. Refused past `max` bytes.
fn folder_files(dir: &Path, max: u64) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut total = 0u64;
    // Folders still to list, relative to `dir`, with their depth.
    let mut todo = vec![(PathBuf::new(), 0)];
    while let Some((rel, depth)) = todo.pop() {
        let mut entries: Vec<_> = std::fs::read_dir(dir.join(&rel))?.flatten().collect();
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            // The entry itself, not what a link points at.
            let kind = e.file_type()?;
            let name = rel.join(e.file_name());
            if kind.is_file() {
                total += e.metadata()?.len();
                if total > max {
                    return Err(std::io::Error::other("it is larger than an archive may be"));
                }
                out.push(name);
            } else if kind.is_dir() && depth == 0 {
                todo.push((name, depth + 1));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// A protocol as a request gives it: `{"protocol": NAME}` for a file in `protocols/`, or
/// `{"text": TEXT, "format": "proto"|"yaml", "name": NAME}` for a protocol's text, or a
/// file's own bytes (`application/octet-stream`, `?name=NAME.proto`). Its name (which gives
/// the format), its file if it is one of `protocols/`, and its bytes.
fn incoming(
    shared: &Shared,
    body: &Value,
    raw: Option<Vec<u8>>,
) -> Result<(String, PathBuf, Vec<u8>), Reply> {
    if let Some(bytes) = raw {
        let name = body["name"].as_str().unwrap_or("protocol.proto");
        let (stem, ext) = name.rsplit_once('.').unwrap_or((name, "proto"));
        let format = if matches!(ext, "yaml" | "yml") {
            "yaml"
        } else {
            "proto"
        };
        return Ok((
            format!("{}.{format}", file_stem(stem)),
            PathBuf::new(),
            bytes,
        ));
    }
    if let Some(p) = body["protocol"].as_str() {
        let Some(n) = protocol_names(&shared.opts.protocols)
            .into_iter()
            .find(|n| n == p)
        else {
            return Err(error(
                404,
                "labrun::web::no_protocol",
                &format!("no protocol `{}` in the protocols folder", p.escape_debug()),
            ));
        };
        let file = shared.opts.protocols.join(&n);
        return match std::fs::read(&file) {
            Ok(bytes) => Ok((n, file, bytes)),
            Err(e) => Err(error(
                500,
                "labrun::web::read",
                &format!("cannot read the protocol: {e}"),
            )),
        };
    }
    let Some(t) = body["text"].as_str() else {
        return Err(error(
            400,
            "labrun::web::json",
            "give {\"protocol\": NAME} or {\"text\": TEXT, \"format\": \"proto\"|\"yaml\"}",
        ));
    };
    let format = match body["format"].as_str().unwrap_or("proto") {
        "proto" => "proto",
        "yaml" | "yml" => "yaml",
        other => {
            return Err(error(
                400,
                "labrun::web::format",
                &format!("`{}` is not a format: proto or yaml", other.escape_debug()),
            ))
        }
    };
    Ok((
        format!(
            "{}.{format}",
            file_stem(body["name"].as_str().unwrap_or("protocol"))
        ),
        PathBuf::new(),
        t.as_bytes().to_vec(),
    ))
}

/// Diagnostics as the 422 a refused protocol gets.
fn refused(d: &crate::diag::Diagnostics) -> Reply {
    json_reply(
        422,
        &json!({"error": {
            "code": d.codes().first().cloned().unwrap_or_else(|| "labrun::syntax".into()),
            "message": "the protocol has errors",
            "codes": d.codes(),
            "diagnostics": d.render(Style::Plain { width: 100 }),
        }}),
    )
}

/// The request's protocol ([`incoming`]'s name, file and bytes) checked as a file is and planned
/// for the server's machine, or its diagnostics as a 422.
fn checked(
    shared: &Shared,
    body: &Value,
    raw: Option<Vec<u8>>,
) -> Result<(String, PathBuf, Vec<u8>, crate::driver::Compiled), Reply> {
    let (name, file, text) = incoming(shared, body, raw)?;
    let c = crate::driver::compile_for_bench(
        &name,
        &text,
        Format::from_path(&name),
        &shared.machine,
        &shared.opts.machine,
    )
    .map_err(|d| refused(&d))?;
    Ok((name, file, text, c))
}

/// `POST /api/check`: what `labrun check`, `plan` and `gcode` say of a protocol, without
/// running it: the plan (added steps marked), the estimate, the G-code preview, and the
/// timeline and toolpath pictures.
fn check(shared: &Shared, body: &Value, raw: Option<Vec<u8>>) -> Reply {
    let c = match checked(shared, body, raw) {
        Ok((_, _, _, c)) => c,
        Err(reply) => return reply,
    };
    // The G-code as `labrun gcode` makes it, diagnostics and all.
    let program = match crate::driver::gcode(&c, Default::default()) {
        Ok(p) => p,
        Err(d) => return refused(&d),
    };
    let estimate = crate::sim::estimate::estimate(&c.plan, &c.machine);
    let timeline = estimate
        .as_ref()
        .map(|e| crate::draw::timeline(&c.plan, &e.steps, e.total_s));
    let toolpath = crate::draw::toolpath(&c.plan, &c.machine, &program, 0.0).ok();
    json_reply(
        200,
        &json!({
            "protocol": c.plan.protocol,
            "warnings": c.warnings.codes(),
            "diagnostics": c.warnings.render(Style::Plain { width: 100 }),
            "plan": c.plan.render_text(&c.machine),
            "steps": c.plan.steps.len(),
            "added": c.plan.steps.iter().filter(|s| s.is_added()).count(),
            "estimate_s": estimate.as_ref().map(|e| e.total_s),
            "gcode": program.render(),
            "timeline_svg": timeline,
            "toolpath_svg": toolpath,
        }),
    )
}

/// `POST /api/runs`: a protocol (`incoming`) checked as a file is, planned for the
/// server's machine, saved under `runs/uploads/` if it came as text (so that `status` and
/// `resume` find it as they find any run's file), and queued.
fn submit(shared: &Shared, body: &Value, raw: Option<Vec<u8>>) -> Reply {
    let (name, file, text, compiled) = match checked(shared, body, raw) {
        Ok(c) => c,
        Err(reply) => return reply,
    };
    match super::handle::queue_protocol(shared, &name, file, &text, compiled) {
        Ok((ticket, protocol, ahead)) => json_reply(
            202,
            &json!({"ticket": ticket, "protocol": protocol, "ahead": ahead}),
        ),
        Err(super::handle::QueueError::Save(why)) => error(500, "labrun::web::save", &why),
        Err(super::handle::QueueError::ShuttingDown) => {
            error(503, "labrun::web::shutting_down", "the server is stopping")
        }
    }
}

/// A name a client gave, as a file name's stem: letters, digits, `_` and `-`, at most 40.
fn file_stem(name: &str) -> String {
    let stem: String = name
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'))
        .take(40)
        .collect();
    if stem.is_empty() {
        "protocol".into()
    } else {
        stem
    }
}

fn stop(shared: &Shared, id: &str) -> Reply {
    if super::handle::stop_run(shared, id) {
        json_reply(202, &json!({"run": id, "stopping": true}))
    } else {
        error(
            409,
            "labrun::web::not_running",
            &format!("run `{}` is not under way", id.escape_debug()),
        )
    }
}

fn operator(shared: &Shared, id: &str) -> Reply {
    if super::handle::answer(shared, id) {
        json_reply(202, &json!({"run": id, "answered": true}))
    } else {
        error(
            409,
            "labrun::web::no_prompt",
            "no operator request is waiting in that run",
        )
    }
}

/// `GET /api/events`: Server-Sent Events, one per journal-worthy moment of the run, until
/// the browser goes. Written straight to the connection: an event, and every other that
/// comes within `EVENT_GATHER` of it, in one write. A fast-forward run publishes hundreds
/// a second; waking each watcher's thread for each of them cost the server 6 % of the
/// run's CPU time with ten watchers (`benches/web.rs`).
fn events(req: Request, shared: &Arc<Shared>) {
    let rx = shared.hub.subscribe();
    let hello = json!({"bench": bench(shared)});
    let mut w = req.into_writer();
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: close\r\nX-Accel-Buffering: no\r\n\r\n";
    if w.write_all(head.as_bytes())
        .and_then(|_| write!(w, "event: hello\ndata: {hello}\n\n"))
        .and_then(|_| w.flush())
        .is_err()
    {
        return;
    }
    let mut out = String::new();
    loop {
        out.clear();
        match rx.recv_timeout(KEEPALIVE) {
            Ok(m) => out.push_str(&m),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => out.push_str(": keep-alive\n\n"),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
        }
        if !out.starts_with(':') {
            std::thread::sleep(EVENT_GATHER);
        }
        while out.len() < EVENT_BATCH {
            match rx.try_recv() {
                Ok(m) => out.push_str(&m),
                Err(_) => break,
            }
        }
        if shared.lock().shutting_down {
            return;
        }
        if w.write_all(out.as_bytes()).and_then(|_| w.flush()).is_err() {
            return;
        }
    }
}

/// At most about this many bytes of queued events go out in one write.
const EVENT_BATCH: usize = 64 * 1024;

/// How long a watcher's thread gathers events after the first before it writes them: well
/// inside the 100 ms an event may take to reach the page, and long enough that a burst
/// wakes it once. `EVENT_BACKLOG` holds far more than a run publishes in that time.
const EVENT_GATHER: Duration = Duration::from_millis(20);
