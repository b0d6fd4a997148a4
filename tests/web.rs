//! `labrun serve` through its HTTP API, as a browser uses it: runs queued and watched over
//! Server-Sent Events, the operator answered, a safe stop, the token, path traversal, and
//! the whole hostile corpus posted as protocols.
#![cfg(feature = "sim-server")]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::Duration;

use labrun::web::{WebBench, WebOptions, WebServer};
use serde_json::{json, Value};

fn start(runs: &Path, token: Option<&str>) -> WebServer {
    start_on("127.0.0.1:0", runs, token)
}

/// The same, listening on `listen`.
fn start_on(listen: &str, runs: &Path, token: Option<&str>) -> WebServer {
    WebServer::start(options(WebBench::Sim, listen, runs, token)).expect("the server starts")
}

/// A server's options: on `bench` (its camera the simulator's), listening on `listen`.
fn options(bench: WebBench, listen: &str, runs: &Path, token: Option<&str>) -> WebOptions {
    WebOptions {
        bench,
        camera: "sim".into(),
        listen: listen.into(),
        token: token.map(str::to_owned),
        runs: runs.to_path_buf(),
        protocols: common::root().join("protocols"),
        machine: "benchtop".into(),
        seed: 5,
        realtime: false,
    }
}

/// Where a run's `ended` event says each tube is, as `(tube, place)`.
fn ledger_at(ended: &Value) -> Vec<(String, String)> {
    ended["ledger"]
        .as_array()
        .expect("a ledger")
        .iter()
        .map(|t| {
            (
                t["tube"].as_str().unwrap().into(),
                t["at"].as_str().unwrap().into(),
            )
        })
        .collect()
}

/// One HTTP request on a fresh connection: the status and the body.
fn request(
    s: &WebServer,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, Vec<u8>) {
    let addr = s.url().trim_start_matches("http://").to_owned();
    let mut c = TcpStream::connect(&addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    c.write_all(head.as_bytes()).unwrap();
    c.write_all(body).unwrap();
    let mut all = Vec::new();
    c.read_to_end(&mut all).unwrap();
    let split = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&all[..split]).into_owned();
    let status: u16 = head.split(' ').nth(1).unwrap().parse().unwrap();
    let mut body = all[split + 4..].to_vec();
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = unchunk(&body);
    }
    (status, body)
}

fn unchunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(eol) = b.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let n = usize::from_str_radix(String::from_utf8_lossy(&b[..eol]).trim(), 16).unwrap_or(0);
        if n == 0 {
            return out;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 2 + n + 2..];
    }
}

fn get(s: &WebServer, path: &str) -> (u16, Value) {
    let (status, body) = request(s, "GET", path, &[], b"");
    (status, serde_json::from_slice(&body).unwrap_or(Value::Null))
}

fn post(s: &WebServer, path: &str, body: &Value) -> (u16, Value) {
    let auth = s.token().map(|t| format!("Bearer {t}"));
    let mut headers = vec![("Content-Type", "application/json")];
    if let Some(a) = &auth {
        headers.push(("Authorization", a.as_str()));
    }
    let (status, body) = request(s, "POST", path, &headers, body.to_string().as_bytes());
    (status, serde_json::from_slice(&body).unwrap_or(Value::Null))
}

/// A browser's EventSource, read by hand: each event's name and data.
struct Watcher(BufReader<TcpStream>);

impl Watcher {
    fn open(s: &WebServer) -> Watcher {
        let addr = s.url().trim_start_matches("http://").to_owned();
        let mut c = TcpStream::connect(&addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
        write!(
            c,
            "GET /api/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
        )
        .unwrap();
        let mut r = BufReader::new(c);
        let mut line = String::new();
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            if line == "\r\n" {
                break;
            }
        }
        let mut w = Watcher(r);
        assert_eq!(w.next().0, "hello");
        w
    }

    fn next(&mut self) -> (String, Value) {
        let (mut name, mut data) = (String::new(), String::new());
        loop {
            let mut line = String::new();
            let n = self.0.read_line(&mut line).expect("an event in time");
            assert!(n > 0, "the event stream ended");
            let line = line.trim_end_matches(['\r', '\n']);
            if line.is_empty() {
                if !name.is_empty() {
                    return (name, serde_json::from_str(&data).unwrap());
                }
                continue;
            }
            if let Some(v) = line.strip_prefix("event: ") {
                name = v.to_owned();
            } else if let Some(v) = line.strip_prefix("data: ") {
                data = v.to_owned();
            }
        }
    }

    /// Events until (and with) the first named `last`.
    fn until(&mut self, last: &str) -> Vec<(String, Value)> {
        let mut out = Vec::new();
        loop {
            let e = self.next();
            let done = e.0 == last;
            out.push(e);
            if done {
                return out;
            }
        }
    }
}

#[test]
fn a_queued_run_is_watched_step_by_step_and_ends_where_the_protocol_says() {
    let tmp = tempfile::tempdir().unwrap();
    let s = start(tmp.path(), None);
    let mut watchers: Vec<Watcher> = (0..10).map(|_| Watcher::open(&s)).collect();
    let mut quitter = Watcher::open(&s);
    let (status, queued) = post(&s, "/api/runs", &json!({"protocol": "minimal.proto"}));
    assert_eq!(status, 202, "{queued}");
    // A browser closing mid-run changes nothing.
    quitter.until("step");
    drop(quitter);
    let mut seen: Vec<Vec<(String, Value)>> = Vec::new();
    for w in &mut watchers {
        seen.push(w.until("ended"));
    }
    // Ten browsers, the same events in the same order.
    for other in &seen[1..] {
        assert_eq!(other, &seen[0]);
    }
    let events = &seen[0];
    let started = &events.iter().find(|e| e.0 == "started").unwrap().1;
    let id = started["run"].as_str().unwrap().to_owned();
    let c = labrun::driver::compile_file(&common::root().join("protocols/minimal.proto"), None)
        .unwrap();
    // Every step in order, each once.
    let steps: Vec<u64> = events
        .iter()
        .filter(|e| e.0 == "step")
        .map(|e| e.1["n"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, (1..=c.plan.steps.len() as u64).collect::<Vec<_>>());
    let ended = &events.last().unwrap().1;
    assert_eq!(ended["how"], "finished", "{ended}");
    // Every tube where the protocol puts it.
    let at = ledger_at(ended);
    let want = common::final_places(&c.plan);
    assert_eq!(at, want);
    // The run folder is a run folder as `labrun FILE` writes it, and the API shows it.
    let journal = labrun::exec::journal::read(&tmp.path().join(&id).join("journal.jsonl"))
        .unwrap()
        .values();
    assert_eq!(journal.last().unwrap()["ev"], "end");
    // The same run as `labrun FILE` with the server's seed: the same machine time, to the
    // millisecond (the first run of a server has its seed).
    let cli_runs = tempfile::tempdir().unwrap();
    let out = common::labrun(&[
        "protocols/minimal.proto",
        "--seed",
        "5",
        "--runs",
        cli_runs.path().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cli_dir = common::run_dir(cli_runs.path()).expect("the CLI's run folder");
    let cli = labrun::exec::journal::read(&cli_dir.join("journal.jsonl"))
        .unwrap()
        .values();
    assert_eq!(cli.last().unwrap()["ev"], "end");
    assert_eq!(cli.last().unwrap()["t"], journal.last().unwrap()["t"]);
    assert_eq!(cli.len(), journal.len(), "as many records");
    let (status, runs) = get(&s, "/api/runs");
    assert_eq!(status, 200);
    assert_eq!(runs["runs"][0]["id"], id.as_str());
    assert_eq!(runs["runs"][0]["state"], "finished");
    assert_eq!(runs["runs"][0]["records"], journal.len());
    // The list follows the journal on the disk: cut off halfway (as a crash leaves it), the
    // run is listed as cut off and offered for a resume; whole again, it is finished.
    let path = tmp.path().join(&id).join("journal.jsonl");
    let whole = std::fs::read_to_string(&path).unwrap();
    let half: String = whole
        .lines()
        .take(journal.len() / 2)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&path, &half).unwrap();
    let (_, runs) = get(&s, "/api/runs");
    assert_eq!(runs["runs"][0]["state"], "cut off", "{}", runs["runs"][0]);
    assert_eq!(runs["runs"][0]["records"], journal.len() / 2);
    let (_, bench) = get(&s, "/api/bench");
    assert_eq!(bench["interrupted"], json!([id.as_str()]));
    std::fs::write(&path, &whole).unwrap();
    let (_, runs) = get(&s, "/api/runs");
    assert_eq!(runs["runs"][0]["state"], "finished");
    assert_eq!(get(&s, "/api/bench").1["interrupted"], json!([]));
    let (status, detail) = get(&s, &format!("/api/runs/{id}"));
    assert_eq!(status, 200);
    assert_eq!(detail["records"].as_array().unwrap().len(), journal.len());
    let frames = events.iter().filter(|e| e.0 == "frame").count();
    assert!(frames >= 3, "{frames}");
    assert_eq!(detail["frames"], frames);
    let (status, jpeg) = request(&s, "GET", &format!("/api/runs/{id}/frames/0"), &[], b"");
    assert_eq!(status, 200);
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "a JPEG");
    let (status, _) = get(&s, &format!("/api/runs/{id}/frames/{frames}"));
    assert_eq!(status, 404);
    // The page itself.
    let (status, page) = request(&s, "GET", "/", &[], b"");
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&page).contains("EventSource(\"/api/events\")"));
    s.shutdown();
}

#[test]
fn the_operator_answers_from_the_page_and_stop_is_a_safe_stop() {
    let tmp = tempfile::tempdir().unwrap();
    let s = start(tmp.path(), None);
    let mut w = Watcher::open(&s);
    assert_eq!(
        post(&s, "/api/runs/none/operator", &json!({})).0,
        409,
        "no request waits"
    );
    assert_eq!(
        post(&s, "/api/runs", &json!({"protocol": "balance_demo.proto"})).0,
        202
    );
    let before = w.until("prompt");
    let id = before.iter().find(|e| e.0 == "started").unwrap().1["run"]
        .as_str()
        .unwrap()
        .to_owned();
    let message = before.last().unwrap().1["message"]
        .as_str()
        .unwrap()
        .to_owned();
    let (_, bench) = get(&s, "/api/bench");
    assert_eq!(bench["current"]["prompt"], message.as_str());
    assert_eq!(
        post(&s, &format!("/api/runs/{id}/operator"), &json!({})).0,
        202
    );
    let (name, data) = w.next();
    assert_eq!(
        (name.as_str(), data["ok"].as_bool()),
        ("answered", Some(true))
    );
    // The journal says who answered.
    let after = w.until("step");
    assert!(after.iter().all(|e| e.0 != "ended"), "{after:?}");
    let journal = std::fs::read_to_string(tmp.path().join(&id).join("journal.jsonl")).unwrap();
    assert!(journal.contains("\"by\":\"web\""), "{journal}");
    // Stop: the run stops safely at its next line, and can be resumed.
    assert_eq!(post(&s, &format!("/api/runs/{id}/stop"), &json!({})).0, 202);
    let rest = w.until("ended");
    let ended = &rest.last().unwrap().1;
    assert_eq!(ended["how"], "stopped safely", "{ended}");
    assert!(rest.iter().any(|e| e.0 == "stopped"));
    assert_eq!(post(&s, &format!("/api/runs/{id}/stop"), &json!({})).0, 409);
    let out = common::labrun(&["status", tmp.path().join(&id).to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    s.shutdown();
}

/// Off loopback, a server given no token makes one (128 bits, as hex) and every change
/// needs it; reading does not.
#[test]
fn a_server_off_loopback_makes_a_token_and_every_change_needs_it() {
    let tmp = tempfile::tempdir().unwrap();
    let s = start_on("0.0.0.0:0", tmp.path(), None);
    let token = s.token().expect("a token, off loopback").to_owned();
    assert!(
        token.len() == 32 && token.bytes().all(|b| b.is_ascii_hexdigit()),
        "{token}"
    );
    let other = start_on("0.0.0.0:0", tmp.path(), None);
    assert_ne!(
        other.token(),
        Some(token.as_str()),
        "each server its own token"
    );
    other.shutdown();
    let body = json!({"protocol": "minimal.proto"}).to_string();
    let json_type = ("Content-Type", "application/json");
    let (status, _) = request(&s, "POST", "/api/runs", &[json_type], body.as_bytes());
    assert_eq!(status, 401, "no token");
    let bearer = format!("Bearer {token}");
    let (status, reply) = request(
        &s,
        "POST",
        "/api/runs",
        &[json_type, ("Authorization", bearer.as_str())],
        body.as_bytes(),
    );
    assert_eq!(status, 202, "{}", String::from_utf8_lossy(&reply));
    assert_eq!(get(&s, "/api/bench").0, 200, "reading needs no token");
    s.shutdown();
}

#[test]
fn changes_need_the_token_and_a_json_body_and_no_path_leaves_the_runs_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let token = "0123456789abcdef0123";
    let s = start(tmp.path(), Some(token));
    let body = json!({"protocol": "minimal.proto"}).to_string();
    let json_type = ("Content-Type", "application/json");
    let (status, _) = request(&s, "POST", "/api/runs", &[json_type], body.as_bytes());
    assert_eq!(status, 401, "no token");
    let wrong = ("Authorization", "Bearer 0123456789abcdef0124");
    let (status, _) = request(
        &s,
        "POST",
        "/api/runs",
        &[json_type, wrong],
        body.as_bytes(),
    );
    assert_eq!(status, 401, "a wrong token");
    let right = format!("Bearer {token}");
    let auth = ("Authorization", right.as_str());
    // A form post (what another site's page can send without asking) is refused.
    let form = ("Content-Type", "text/plain");
    let (status, _) = request(&s, "POST", "/api/runs", &[form, auth], body.as_bytes());
    assert_eq!(status, 415);
    let (status, reply) = request(&s, "POST", "/api/runs", &[json_type, auth], b"{not json");
    assert_eq!(status, 400);
    assert!(String::from_utf8_lossy(&reply).contains("labrun::web::json"));
    // Reading needs no token.
    assert_eq!(get(&s, "/api/bench").0, 200);
    // Ids and frame numbers are looked up, never joined into a path.
    std::fs::write(tmp.path().join("secret.txt"), "x").unwrap();
    for path in [
        "/api/runs/..",
        "/api/runs/..%2F..%2Fetc",
        "/api/runs/../frames/0",
        "/api/runs/%2e%2e/frames/0",
        "/api/runs/secret.txt",
        "/api/runs/x/frames/..%2F..%2Fsecret.txt",
    ] {
        let (status, _) = get(&s, path);
        assert!(status == 404 || status == 400, "{path}: {status}");
    }
    assert_eq!(get(&s, "/api/nothing").0, 404);
    let (status, reply) = post(&s, "/api/runs", &json!({"protocol": "../Cargo.toml"}));
    assert_eq!(status, 404, "{reply}");
    assert_eq!(reply["error"]["code"], "labrun::web::no_protocol");
    s.shutdown();
}

#[test]
fn every_hostile_protocol_posted_is_refused_with_its_code_and_the_server_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let s = start(tmp.path(), None);
    let files = common::protocols_in("protocols/hostile");
    assert!(files.len() >= 50);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let want = common::expected_code(&bytes).unwrap();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let (status, reply) = request(
            &s,
            "POST",
            &format!("/api/runs?name={name}"),
            &[("Content-Type", "application/octet-stream")],
            &bytes,
        );
        let reply: Value = serde_json::from_slice(&reply).unwrap();
        assert_eq!(status, 422, "{name}: {reply}");
        let codes: Vec<&str> = reply["error"]["codes"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect();
        assert!(
            codes.contains(&want.as_str()),
            "{name}: {codes:?}, not {want}"
        );
    }
    // Nothing was queued, and the server still answers.
    let (status, bench) = get(&s, "/api/bench");
    assert_eq!(status, 200);
    assert_eq!(bench["queued"], json!([]));
    assert!(bench["current"].is_null());
    s.shutdown();
}

#[test]
fn every_path_of_the_openapi_file_is_served() {
    let text = std::fs::read_to_string(common::root().join("docs/openapi.yaml")).unwrap();
    let doc: serde_yaml::Value = serde_yaml::from_str(&text).expect("the OpenAPI file parses");
    assert_eq!(doc["openapi"].as_str().map(|v| &v[..2]), Some("3."));
    let tmp = tempfile::tempdir().unwrap();
    let s = start(tmp.path(), None);
    let paths = doc["paths"].as_mapping().expect("paths");
    assert!(paths.len() >= 7);
    for (path, ops) in paths {
        let path = path.as_str().unwrap();
        let concrete = path.replace("{id}", "no-such-run").replace("{n}", "0");
        for (method, _) in ops.as_mapping().unwrap() {
            let method = method.as_str().unwrap().to_ascii_uppercase();
            if concrete == "/api/events" {
                drop(Watcher::open(&s));
                continue;
            }
            let (status, body) = match method.as_str() {
                "GET" => request(&s, "GET", &concrete, &[], b""),
                "POST" => request(
                    &s,
                    "POST",
                    &concrete,
                    &[("Content-Type", "application/json")],
                    b"{}",
                ),
                m => panic!("{path}: method {m} is not served"),
            };
            let body = String::from_utf8_lossy(&body);
            assert!(
                status != 405 && !body.contains("labrun::web::not_found"),
                "{method} {path}: {status} {body}"
            );
        }
    }
    s.shutdown();
}

#[test]
fn a_protocol_is_checked_without_running_it_as_the_command_line_checks_it() {
    let tmp = tempfile::tempdir().unwrap();
    let s = start(tmp.path(), None);
    let text = std::fs::read_to_string(common::root().join("protocols/minimal.proto")).unwrap();
    let (status, reply) = post(
        &s,
        "/api/check",
        &json!({"text": text, "format": "proto", "name": "minimal"}),
    );
    assert_eq!(status, 200, "{reply}");
    let c = labrun::driver::compile_file(&common::root().join("protocols/minimal.proto"), None)
        .unwrap();
    let program = labrun::driver::gcode(&c, labrun::codegen::Options::default()).unwrap();
    assert_eq!(reply["gcode"], program.render().as_str());
    assert_eq!(reply["plan"], c.plan.render_text(&c.machine).as_str());
    assert_eq!(
        reply["added"],
        c.plan.steps.iter().filter(|s| s.is_added()).count()
    );
    for picture in ["timeline_svg", "toolpath_svg"] {
        let svg = reply[picture].as_str().expect(picture);
        roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("{picture}: {e}"));
    }
    // Nothing ran, nothing was queued, no run folder was made.
    let (_, bench) = get(&s, "/api/bench");
    assert_eq!(bench["queued"], json!([]));
    assert!(bench["done"].as_array().unwrap().is_empty());
    assert!(!tmp.path().join("uploads").exists());
    // An invalid one: its diagnostics, with the label, as `labrun check` prints them.
    let (status, reply) = post(
        &s,
        "/api/check",
        &json!({"text": "protocol \"x\" {\n  tube a 1 mL at rack.Z9\n}\n"}),
    );
    assert_eq!(status, 422);
    assert_eq!(reply["error"]["code"], "labrun::plan::unknown_location");
    assert!(reply["error"]["diagnostics"]
        .as_str()
        .unwrap()
        .contains("no such slot"));
    s.shutdown();
}

/// Halfway through the first spin's acknowledged lines: the centrifuge may still be on.
fn inside_first_spin(records: &[Value]) -> usize {
    let spin = records
        .iter()
        .find(|r| r["ev"] == "step" && r["action"] == "spin")
        .map(|r| r["step"].clone())
        .expect("the run spins");
    let acks: Vec<usize> = (0..records.len())
        .filter(|&i| records[i]["ev"] == "ack" && records[i]["step"] == spin)
        .collect();
    assert!(acks.len() >= 4, "{acks:?}");
    acks[acks.len() / 2]
}

#[test]
fn a_run_that_ended_early_is_resumed_from_the_page_and_a_tube_in_doubt_is_settled_first() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = common::CleanRun::of("protocols/minimal.proto", &tmp.path().join("clean"));
    let end = clean.end_ledger();
    let runs = tmp.path().join("runs");
    let grip = clean.cut(
        &runs.join("a-grip"),
        common::grip_on_first_load(&clean.records),
    );
    clean.cut(&runs.join("b-spin"), inside_first_spin(&clean.records));
    let journal = |id: &str| std::fs::read(runs.join(id).join("journal.jsonl")).unwrap();
    let s = start(&runs, None);
    let (_, bench) = get(&s, "/api/bench");
    assert_eq!(bench["interrupted"], json!(["b-spin", "a-grip"]), "{bench}");

    // The power went with the gripper closed on `sample`: the page is told which tube, and
    // the two places it may be, and that a resume refuses until someone says which.
    let (status, detail) = get(&s, "/api/runs/a-grip");
    assert_eq!(status, 200);
    let resume = &detail["resume"];
    assert_eq!(
        resume["moving"],
        json!({"tube": "sample", "from": "rack.A1", "to": "bucket 1"}),
        "{resume}"
    );
    assert_eq!(
        resume["refused"]["code"], "labrun::resume::in_doubt",
        "{resume}"
    );
    let before = journal("a-grip");
    for (body, status, code) in [
        (json!({}), 409, "labrun::resume::in_doubt"),
        (
            json!({"tubes": {"sample": "rack.B3"}}),
            409,
            "labrun::resume::settle",
        ),
        (
            json!({"tubes": {"balance": "rack.A2"}}),
            409,
            "labrun::resume::settle",
        ),
        (json!({"tubes": {"sample": 1}}), 400, "labrun::web::body"),
        (
            json!({"tubes": ["sample=rack.A1"]}),
            400,
            "labrun::web::body",
        ),
    ] {
        let (got, reply) = post(&s, "/api/runs/a-grip/resume", &body);
        assert_eq!(got, status, "{body}: {reply}");
        assert_eq!(reply["error"]["code"], code, "{body}: {reply}");
        assert_eq!(journal("a-grip"), before, "{body}: the journal changed");
    }
    assert_eq!(post(&s, "/api/runs/no-such-run/resume", &json!({})).0, 404);

    // Settled in its bucket, the run carries on from there and ends as the clean run did;
    // the journal records who said so.
    let mut w = Watcher::open(&s);
    let (status, queued) = post(
        &s,
        "/api/runs/a-grip/resume",
        &json!({"tubes": {"sample": "bucket 1"}}),
    );
    assert_eq!(status, 202, "{queued}");
    let events = w.until("ended");
    let started = &events.iter().find(|e| e.0 == "started").unwrap().1;
    assert_eq!(started["run"], "a-grip");
    assert_eq!(started["resumed"], true);
    let ended = &events.last().unwrap().1;
    assert_eq!(ended["how"], "finished", "{ended}");
    let records = labrun::exec::journal::read(&runs.join("a-grip").join("journal.jsonl"))
        .unwrap()
        .values();
    let settle = records
        .iter()
        .find(|r| r["ev"] == "settle")
        .expect("the settlement is journalled");
    assert_eq!(settle["tube"], "sample");
    assert_eq!(settle["at"], "bucket 1");
    assert_eq!(settle["by"], "the web page (Resume)");
    let last = records.last().unwrap();
    assert_eq!(last["ev"], "end", "{last}");
    assert_eq!(last["ledger"], end);
    // The tube went into its bucket before the power went: it is not picked again.
    let grips = |rs: &[Value]| {
        rs.iter()
            .filter(|r| r["ev"] == "ack" && r["gcode"] == "M280 P0 S20")
            .count()
    };
    assert_eq!(grips(&records), grips(&clean.records));

    // Cut off inside a spin, nothing is in doubt: Resume alone carries it on.
    let (_, detail) = get(&s, "/api/runs/b-spin");
    assert_eq!(detail["resume"]["refused"], Value::Null, "{detail}");
    let (status, queued) = post(&s, "/api/runs/b-spin/resume", &json!({}));
    assert_eq!(status, 202, "{queued}");
    let ended = w.until("ended").pop().unwrap().1;
    assert_eq!(ended["run"], "b-spin");
    assert_eq!(ended["how"], "finished", "{ended}");
    let records = labrun::exec::journal::read(&runs.join("b-spin").join("journal.jsonl"))
        .unwrap()
        .values();
    assert_eq!(records.last().unwrap()["ledger"], end);

    // Both finished: nothing is offered, and a resume is refused as the command line
    // refuses it.
    assert_eq!(get(&s, "/api/bench").1["interrupted"], json!([]));
    assert_eq!(get(&s, "/api/runs/a-grip").1["resume"], Value::Null);
    let (status, reply) = post(&s, "/api/runs/a-grip/resume", &json!({}));
    assert_eq!(status, 409);
    assert_eq!(reply["error"]["code"], "labrun::resume::finished");
    assert!(grip.join("journal.jsonl").is_file());
    s.shutdown();
}

#[test]
fn a_run_folder_downloads_as_one_archive_of_its_own_files_and_nothing_else() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = common::CleanRun::of("protocols/minimal.proto", &tmp.path().join("runs"));
    let id = clean
        .dir
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    // A link in the folder to a file outside it, and one to a folder outside it: neither
    // may carry anything out.
    let outside = tmp.path().join("secret.txt");
    std::fs::write(&outside, "not the run's").unwrap();
    std::os::unix::fs::symlink(&outside, clean.dir.join("link.txt")).unwrap();
    std::os::unix::fs::symlink(tmp.path(), clean.dir.join("up")).unwrap();
    let s = start(&tmp.path().join("runs"), None);
    let (status, body) = request(&s, "GET", &format!("/api/runs/{id}/archive"), &[], b"");
    assert_eq!(status, 200);
    let mut got: Vec<(String, Vec<u8>)> = Vec::new();
    let mut ar = tar::Archive::new(body.as_slice());
    for e in ar.entries().unwrap() {
        let mut e = e.unwrap();
        assert_eq!(e.header().entry_type(), tar::EntryType::Regular);
        let path = e.path().unwrap().to_string_lossy().into_owned();
        let mut bytes = Vec::new();
        e.read_to_end(&mut bytes).unwrap();
        got.push((path, bytes));
    }
    // Exactly the folder's regular files, under the run's name, byte for byte.
    let mut want: Vec<(String, Vec<u8>)> = Vec::new();
    for sub in ["", "frames"] {
        for e in std::fs::read_dir(clean.dir.join(sub)).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                let rel = std::path::Path::new(sub).join(e.file_name());
                want.push((
                    format!("{id}/{}", rel.display()),
                    std::fs::read(e.path()).unwrap(),
                ));
            }
        }
    }
    got.sort();
    want.sort();
    let names = |v: &[(String, Vec<u8>)]| v.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&got), names(&want));
    assert!(got.iter().any(|f| f.0.ends_with("/journal.jsonl")));
    assert!(got.iter().filter(|f| f.0.contains("/frames/")).count() >= 3);
    assert_eq!(got, want);
    assert_eq!(
        request(&s, "GET", "/api/runs/no-such-run/archive", &[], b"").0,
        404
    );
    s.shutdown();
}

/// A board for `labrun serve --port PATH` or `--duet URL`: the simulated bench served on a
/// pty or over HTTP, as `labrun sim serve` serves it.
enum Board {
    Pty(labrun::server::pty::PtyServer),
    Http(labrun::server::http::HttpServer),
}

impl Board {
    fn web_bench(&self) -> labrun::web::WebBench {
        match self {
            Board::Pty(s) => WebBench::Port(s.link().to_string_lossy().into_owned()),
            Board::Http(s) => WebBench::Duet(s.url()),
        }
    }
}

#[test]
fn a_server_on_a_board_runs_there_and_resumes_only_that_boards_runs() {
    use labrun::sim::render::Conditions;
    for http in [false, true] {
        let tmp = tempfile::tempdir().unwrap();
        let runs = tmp.path().join("runs");
        // A run cut off on the in-process simulator: not this board's to resume.
        let sim = common::CleanRun::of("protocols/minimal.proto", &tmp.path().join("sim"));
        sim.cut(
            &runs.join("a-sim"),
            common::grip_on_first_load(&sim.records),
        );
        let link = tmp.path().join("ttyDuet");
        let (c, bench) = common::bench_in("protocols/minimal.proto", 7, Conditions::Clean);
        let board = if http {
            let opts = labrun::server::http::HttpOptions {
                plan: Some(c.plan.clone()),
                speed: f64::INFINITY,
                ..Default::default()
            };
            Board::Http(labrun::server::http::serve("127.0.0.1:0", bench.clone(), opts).unwrap())
        } else {
            let faults = labrun::sim::link::LinkFaults::default();
            Board::Pty(common::serve_bench(
                &c,
                &bench,
                link.clone(),
                7,
                faults,
                false,
            ))
        };
        let on = board.web_bench();
        let s = WebServer::start(options(on.clone(), "127.0.0.1:0", &runs, None))
            .expect("the server starts");
        let (_, info) = get(&s, "/api/bench");
        let (kind, target) = match &on {
            WebBench::Port(p) => ("port", p.clone()),
            WebBench::Duet(u) => ("duet", u.clone()),
            WebBench::Sim => unreachable!("a board serves"),
        };
        assert_eq!(info["bench"], kind, "{info}");
        assert_eq!(info["board"], target.as_str(), "{info}");
        assert_eq!(info["camera"], "sim", "{info}");
        let (status, reply) = post(
            &s,
            "/api/runs/a-sim/resume",
            &json!({"tubes": {"sample": "bucket 1"}}),
        );
        assert_eq!(status, 409, "{reply}");
        assert_eq!(
            reply["error"]["code"], "labrun::web::resume_board",
            "{reply}"
        );

        // The run goes to the board: its tubes end where the protocol says, on the board's
        // own bench, and the journal names the board.
        let mut w = Watcher::open(&s);
        let (status, queued) = post(&s, "/api/runs", &json!({"protocol": "minimal.proto"}));
        assert_eq!(status, 202, "{queued}");
        let events = w.until("ended");
        let ended = &events.last().unwrap().1;
        assert_eq!(ended["how"], "finished", "{kind}: {ended}");
        assert_eq!(ledger_at(ended), common::final_places(&c.plan), "{kind}");
        let world = common::world_places(&bench.lock().unwrap().world);
        assert_eq!(
            world,
            common::protocol_ends(&c),
            "{kind}: the board's bench"
        );
        assert!(
            events.iter().any(|e| e.0 == "frame"),
            "{kind}: the board's camera"
        );
        let id = events.iter().find(|e| e.0 == "started").unwrap().1["run"]
            .as_str()
            .unwrap()
            .to_owned();
        let records = labrun::exec::journal::read(&runs.join(&id).join("journal.jsonl"))
            .unwrap()
            .values();
        let run = &records[0];
        assert_eq!(
            run["backend"],
            if http { "http" } else { "serial" },
            "{run}"
        );

        // Cut off after its last step, before its end: this board resumes it, and the tubes
        // stay where they are.
        let lines: Vec<String> = std::fs::read_to_string(runs.join(&id).join("journal.jsonl"))
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect();
        let cut = runs.join("z-cut");
        std::fs::create_dir_all(cut.join("frames")).unwrap();
        std::fs::copy(runs.join(&id).join("plan.json"), cut.join("plan.json")).unwrap();
        std::fs::write(
            cut.join("journal.jsonl"),
            lines[..lines.len() - 1].join("\n") + "\n",
        )
        .unwrap();
        let (status, queued) = post(&s, "/api/runs/z-cut/resume", &json!({}));
        assert_eq!(status, 202, "{kind}: {queued}");
        let ended = w.until("ended").pop().unwrap().1;
        assert_eq!(ended["run"], "z-cut");
        assert_eq!(ended["how"], "finished", "{kind}: {ended}");
        let world = common::world_places(&bench.lock().unwrap().world);
        assert_eq!(world, common::protocol_ends(&c), "{kind}: after the resume");
        s.shutdown();
        drop(board);
    }
}

#[test]
fn a_board_that_is_not_there_refuses_the_run_and_leaves_no_run_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let nothing = WebBench::Port(tmp.path().join("ttyNone").to_string_lossy().into());
    let s = WebServer::start(options(nothing, "127.0.0.1:0", &runs, None))
        .expect("the server starts without its board");
    let mut w = Watcher::open(&s);
    let (status, queued) = post(&s, "/api/runs", &json!({"protocol": "minimal.proto"}));
    assert_eq!(status, 202, "{queued}");
    let refused = w.until("refused").pop().unwrap().1;
    assert_eq!(refused["code"], "labrun::web::bench", "{refused}");
    assert!(
        refused["why"].as_str().unwrap().contains("ttyNone"),
        "{refused}"
    );
    let left = std::fs::read_dir(&runs).map_or(0, |d| d.count());
    assert_eq!(left, 0, "a run folder was left behind");
    // The server goes on.
    assert_eq!(get(&s, "/api/bench").0, 200);
    s.shutdown();
}
