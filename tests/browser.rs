//! The bench page in a real browser: Debian's headless Chromium, driven over WebDriver by
//! Debian's chromedriver, against `labrun serve` on the simulated bench. Screenshots of each
//! page go to `target/tmp/browser/`.
#![cfg(feature = "sim-server")]

mod common;
#[path = "common/webdriver.rs"]
mod webdriver;

use labrun::web::{WebOptions, WebServer};
use serde_json::Value;
use webdriver::{Driver, Session};

fn server(runs: &std::path::Path) -> WebServer {
    WebServer::start(WebOptions {
        bench: labrun::web::WebBench::Sim,
        camera: "sim".into(),
        listen: "127.0.0.1:0".into(),
        token: None,
        runs: runs.to_path_buf(),
        protocols: common::root().join("protocols"),
        machine: "benchtop".into(),
        seed: 9,
        realtime: false,
    })
    .expect("the server starts")
}

fn screenshot(s: &Session, name: &str) {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser");
    std::fs::create_dir_all(&dir).unwrap();
    let png = s.screenshot();
    assert_eq!(&png[1..4], b"PNG", "a PNG screenshot");
    std::fs::write(dir.join(format!("{name}.png")), png).unwrap();
}

/// Opens the bench page and waits for its live connection.
fn open(s: &Session, server: &WebServer) {
    s.goto(&format!("{}/", server.url()));
    s.wait_for(
        "the live connection",
        20,
        "return document.getElementById('conn').textContent === 'live'",
    );
}

/// Starts `protocol` from the page's picker.
fn start_from_page(s: &Session, protocol: &str) {
    // What the last run left on the page is not this run's.
    s.eval(&format!(
        "delete document.getElementById('state').dataset.how; delete document.getElementById('step').dataset.n; document.getElementById('pick').value = {}; return true",
        Value::from(protocol)
    ));
    s.find("#go").click();
}

/// Whether the Stop button is disabled, and whether it is drawn red.
fn stop_look(s: &Session) -> (bool, bool) {
    serde_json::from_value(s.eval(
        "const b = document.getElementById('stop'); return [b.disabled, getComputedStyle(b).backgroundColor === 'rgb(192, 57, 43)']",
    ))
    .unwrap()
}

/// How much wider than the window the page is, in CSS pixels (0: no sideways scroll).
fn overflow_x(s: &Session) -> i64 {
    s.eval("return document.documentElement.scrollWidth - document.documentElement.clientWidth")
        .as_i64()
        .unwrap()
}

fn how_it_ended(s: &Session, secs: u64) -> String {
    s.wait_for(
        "the run to end",
        secs,
        "return document.getElementById('state').dataset.how || ''",
    )
    .as_str()
    .unwrap()
    .to_owned()
}

#[test]
fn the_bench_page_follows_a_run_step_by_step_and_shows_where_every_tube_ends() {
    let tmp = tempfile::tempdir().unwrap();
    let server = server(tmp.path());
    let driver = Driver::start();
    let s = driver.session();
    open(&s, &server);
    let ms = s.eval(
        "const n = performance.getEntriesByType('navigation')[0]; return n.domContentLoadedEventEnd - n.startTime",
    );
    eprintln!("bench page: DOM ready {ms} ms after navigation (loopback)");
    // Every step number the page shows, as it shows it.
    s.eval(
        "window.seen = []; new MutationObserver(() => window.seen.push(Number(document.getElementById('step').dataset.n))).observe(document.getElementById('step'), {attributes: true, attributeFilter: ['data-n']}); return true",
    );
    screenshot(&s, "bench-idle");
    start_from_page(&s, "minimal.proto");
    assert_eq!(how_it_ended(&s, 120), "finished");
    // A run that ended has no time left, and its Stop is greyed out, not a red button that
    // does nothing.
    assert_eq!(s.find("#left").text(), "", "time left after the end");
    assert_eq!(
        stop_look(&s),
        (true, false),
        "(disabled, red) after the end"
    );
    let c = labrun::driver::compile_file(&common::root().join("protocols/minimal.proto"), None)
        .unwrap();
    let seen: Vec<u64> = serde_json::from_value(s.eval("return window.seen")).unwrap();
    let want: Vec<u64> = (1..=c.plan.steps.len() as u64).collect();
    assert_eq!(seen, want, "the steps advance one by one");
    // The tubes table says where the ledger put each tube: where the protocol says.
    let rows: Vec<Vec<String>> = serde_json::from_value(s.eval(
        "return [...document.querySelectorAll('#ledger tr')].slice(1).map(r => [...r.cells].map(c => c.textContent))",
    ))
    .unwrap();
    assert_eq!(rows, want_ledger(&c));
    // The deck view puts every tube where the ledger says, at the centre of its slot or
    // bucket as the same picture draws them.
    let placed = s.wait_for(
        "the deck view to show every tube where the ledger says",
        20,
        r#"const rows = Object.fromEntries([...document.querySelectorAll('#ledger tr')].slice(1).map(r => [r.cells[0].textContent, r.cells[1].textContent]));
        const tubes = [...document.querySelectorAll('#deck circle.tube')];
        if (tubes.length === 0 || tubes.length !== Object.keys(rows).length) return false;
        const places = [...document.querySelectorAll('#deck circle.slot, #deck circle.bucket')];
        for (const t of tubes) {
          if (rows[t.dataset.tube] !== t.dataset.at) return false;
          const p = places.find(c => c.querySelector('title').textContent === t.dataset.at);
          if (!p) return false;
          if (Math.hypot(p.cx.baseVal.value - t.cx.baseVal.value, p.cy.baseVal.value - t.cy.baseVal.value) > 0.5) return false;
        }
        return tubes.length"#,
    );
    assert_eq!(placed, c.plan.tubes.len());
    // The latest frame is shown, and loaded.
    s.wait_for(
        "the frame to load",
        20,
        "const i = document.getElementById('frame'); return i.complete && i.naturalWidth > 0",
    );
    screenshot(&s, "bench-finished");

    // The runs list has it; shown, its journal is a table of its steps, its ledger is where
    // the tubes ended, every frame of it loads, and its folder downloads as one archive.
    let id = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .find(|n| n.ends_with("-minimal"))
        .expect("the run folder");
    s.wait_for(
        "the run in the list",
        20,
        &format!(
            "const r = document.querySelector('#runs tr[data-run=' + JSON.stringify({}) + ']'); return r && r.cells[2].textContent === 'finished'",
            Value::from(id.as_str())
        ),
    );
    s.find("#runs .show").click();
    s.wait_for(
        "the run's details",
        20,
        "return document.getElementById('rundetail').style.display === 'block'",
    );
    let steps: Vec<Vec<String>> = serde_json::from_value(s.eval(
        "return [...document.querySelectorAll('#runsteps tr')].slice(1).map(r => [...r.cells].map(c => c.textContent))",
    ))
    .unwrap();
    assert_eq!(steps.len(), c.plan.steps.len(), "{steps:?}");
    for (row, step) in steps.iter().zip(&c.plan.steps) {
        assert_eq!(row[2], step.line.to_string(), "{row:?}");
        assert!(!row[4].contains("did not finish"), "{row:?}");
    }
    let ended: Vec<Vec<String>> = serde_json::from_value(s.eval(
        "return [...document.querySelectorAll('#runledger tr')].slice(1).map(r => [...r.cells].map(c => c.textContent))",
    ))
    .unwrap();
    assert_eq!(ended, want_ledger(&c));
    let journal = labrun::exec::journal::read(&tmp.path().join(&id).join("journal.jsonl"))
        .unwrap()
        .values();
    let frames = journal.iter().filter(|r| r["frame"].is_string()).count();
    assert!(frames >= 3);
    s.wait_for(
        "every frame of the run to load",
        30,
        &format!(
            "const f = [...document.querySelectorAll('#runframes img')]; return f.length === {frames} && f.every(i => i.complete && i.naturalWidth > 0)"
        ),
    );
    let archive = s.eval(
        "return fetch(document.getElementById('archive').href).then(async (r) => [r.status, r.headers.get('content-type'), (await r.arrayBuffer()).byteLength])",
    );
    assert_eq!(archive[0], 200, "{archive}");
    assert_eq!(archive[1], "application/x-tar", "{archive}");
    assert!(archive[2].as_u64().unwrap() > 10_000, "{archive}");
    screenshot(&s, "runs-detail");
}

/// Where the protocol puts every tube, as the page's tables show it.
fn want_ledger(c: &labrun::Compiled) -> Vec<Vec<String>> {
    common::final_places(&c.plan)
        .into_iter()
        .map(|(t, p)| vec![t, p])
        .collect()
}

#[test]
fn the_operator_answers_each_request_with_a_click_and_stop_is_a_safe_stop() {
    let tmp = tempfile::tempdir().unwrap();
    let server = server(tmp.path());
    let driver = Driver::start();
    let s = driver.session();
    open(&s, &server);
    start_from_page(&s, "balance_demo.proto");
    // Pause, place, fill: each shown as a dialog until Continue is clicked.
    let mut messages = Vec::new();
    for k in 0..3 {
        s.wait_for(
            "the operator's dialog",
            60,
            &format!(
                "const p = document.getElementById('prompt'); return p.style.display === 'block' && Number(p.dataset.n) === {}",
                k + 1
            ),
        );
        messages.push(s.find("#message").text());
        if k == 0 {
            screenshot(&s, "bench-operator");
            // A narrow window, with the dialog up and the log's long lines: nothing may
            // push the page sideways.
            s.resize(700, 900);
            assert_eq!(overflow_x(&s), 0, "the page scrolls sideways at 700 px");
            screenshot(&s, "bench-operator-narrow");
            s.resize(1280, 1100);
        }
        s.find("#continue").click();
    }
    assert!(messages[0].contains("Fill an empty tube"), "{messages:?}");
    assert_eq!(how_it_ended(&s, 120), "finished");

    // A long run, stopped from the page once it is under way.
    start_from_page(&s, "dna_extraction.proto");
    s.wait_for(
        "the third step",
        60,
        "return Number(document.getElementById('step').dataset.n || 0) >= 3",
    );
    assert_eq!(stop_look(&s), (false, true), "(disabled, red) during a run");
    s.find("#stop").click();
    assert_eq!(how_it_ended(&s, 120), "stopped safely");
    let log = s.find("#log").text();
    assert!(log.contains("stopping safely"), "{log}");
    screenshot(&s, "bench-stopped");
}

#[test]
fn an_invalid_protocol_shows_its_diagnostic_with_the_label() {
    let tmp = tempfile::tempdir().unwrap();
    let server = server(tmp.path());
    let driver = Driver::start();
    let s = driver.session();
    open(&s, &server);
    s.find("#text")
        .send_keys("protocol \"bad\" {\n  tube a 1 mL at rack.Z9\n}\n");
    s.find("#gotext").click();
    let diag = s.wait_for(
        "the diagnostic",
        20,
        "return document.getElementById('diag').textContent",
    );
    let diag = diag.as_str().unwrap();
    assert!(diag.contains("labrun::plan::unknown_location"), "{diag}");
    assert!(diag.contains("no such slot"), "the label: {diag}");
    screenshot(&s, "protocol-invalid");
    // A good one, checked: its plan, its timeline and toolpath, its G-code.
    let text = std::fs::read_to_string(common::root().join("protocols/minimal.proto")).unwrap();
    s.eval(&format!(
        "document.getElementById('text').value = {}; return true",
        Value::from(text)
    ));
    s.find("#checktext").click();
    s.wait_for(
        "the plan and its pictures",
        20,
        "return document.querySelector('#timeline svg') && document.querySelector('#toolpath svg') && document.getElementById('checked').style.display === 'block'",
    );
    let bars = s.eval("return document.querySelectorAll('#timeline g.step').length");
    let c = labrun::driver::compile_file(&common::root().join("protocols/minimal.proto"), None)
        .unwrap();
    assert_eq!(bars, c.plan.steps.len());
    let gcode = s.eval("return document.getElementById('gcode').textContent");
    assert!(gcode.as_str().unwrap().starts_with("; labrun"), "{gcode}");
    s.eval("document.getElementById('checked').scrollIntoView(); return true");
    screenshot(&s, "protocol-checked");
    // The G-code preview open, its long lines, the pictures: all inside a narrow window.
    s.eval("document.querySelector('#checked details').open = true; return true");
    s.resize(700, 900);
    assert_eq!(
        overflow_x(&s),
        0,
        "the checked protocol scrolls the page sideways at 700 px"
    );
}

/// A protocol file chosen with the page's file input: a bad one shows the diagnostic
/// `labrun check` gives it, a YAML one is checked as YAML, and a good one runs to its end.
#[test]
fn a_protocol_file_is_uploaded_checked_and_run_from_the_page() {
    let tmp = tempfile::tempdir().unwrap();
    let server = server(tmp.path());
    let driver = Driver::start();
    let s = driver.session();
    open(&s, &server);
    // Nothing chosen: said so, nothing sent.
    s.find("#gofile").click();
    assert!(s.find("#diag").text().contains("choose a file"));
    let bad = common::root().join("protocols/invalid/slot_occupied.proto");
    let codes = labrun::driver::compile_file(&bad, None)
        .unwrap_err()
        .codes();
    s.find("#upload").send_keys(bad.to_str().unwrap());
    s.eval("document.getElementById('diag').textContent = ''; return true");
    s.find("#gofile").click();
    let diag = s.wait_for(
        "the diagnostic",
        20,
        "return document.getElementById('diag').textContent",
    );
    assert!(
        diag.as_str().unwrap().contains(&codes[0]),
        "{diag} {codes:?}"
    );
    // The file input keeps what it was given; a fresh one takes the next file.
    s.eval("document.getElementById('upload').value = ''; return true");
    let yaml = common::root().join("protocols/dna_extraction.yaml");
    s.find("#upload").send_keys(yaml.to_str().unwrap());
    s.find("#checkfile").click();
    s.wait_for(
        "the YAML protocol's plan",
        20,
        "return document.getElementById('checked').style.display === 'block'",
    );
    let c = labrun::driver::compile_file(&yaml, None).unwrap();
    let bars = s.eval("return document.querySelectorAll('#timeline g.step').length");
    assert_eq!(bars, c.plan.steps.len());
    s.eval("document.getElementById('upload').value = ''; return true");
    s.find("#upload").send_keys(
        common::root()
            .join("protocols/minimal.proto")
            .to_str()
            .unwrap(),
    );
    s.find("#gofile").click();
    assert_eq!(how_it_ended(&s, 120), "finished");
    // Kept beside the runs, as a posted text is, so status and resume find it.
    let kept: Vec<String> = std::fs::read_dir(tmp.path().join("uploads"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        kept.iter().any(|k| k.ends_with("-minimal.proto")),
        "{kept:?}"
    );
}

/// `labrun serve` as a process: started on a free port, its URL read from what it prints.
struct Served {
    child: std::process::Child,
    url: String,
    /// What it printed after its URL, line by line, until it was read.
    said: Vec<String>,
}

fn serve(runs: &std::path::Path, realtime: bool) -> Served {
    use std::io::BufRead;
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_labrun"));
    cmd.current_dir(common::root())
        .args(["serve", "--listen", "127.0.0.1:0", "--seed", "9", "--runs"])
        .arg(runs)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null());
    if realtime {
        cmd.arg("--realtime");
    }
    let mut child = cmd.spawn().unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let url = line
        .trim()
        .strip_prefix("labrun serve: ")
        .unwrap_or_else(|| panic!("{line}"))
        .trim_end_matches('/')
        .to_owned();
    // The lines about runs to resume come at once after the URL; the rest is not read.
    let mut said = Vec::new();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in out.lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    while let Ok(l) = rx.recv_timeout(std::time::Duration::from_millis(500)) {
        said.push(l);
    }
    Served { child, url, said }
}

/// The issue's own scenario: `labrun serve` killed (SIGKILL) while the gripper holds the
/// first tube, started again; the page offers the run, asks where the tube is, and the run
/// ends with every tube where the protocol puts it.
#[test]
fn a_server_killed_mid_run_offers_the_run_again_and_it_is_resumed_from_the_page() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let driver = Driver::start();
    let s = driver.session();
    // On the wall clock, so that the kill lands between the grip and the release, which
    // are seconds apart; aimed by the journal, not by a timer.
    let mut first = serve(&runs, true);
    s.goto(&format!("{}/", first.url));
    s.wait_for(
        "the live connection",
        20,
        "return document.getElementById('conn').textContent === 'live'",
    );
    start_from_page(&s, "minimal.proto");
    let started = std::time::Instant::now();
    let gripped = loop {
        assert!(started.elapsed().as_secs() < 120, "the run never gripped");
        if let Some(dir) = common::run_dir(&runs) {
            let text = std::fs::read_to_string(dir.join("journal.jsonl")).unwrap_or_default();
            if text
                .lines()
                .any(|l| l.contains("\"ev\":\"ack\"") && l.contains("M280 P0 S20"))
            {
                break dir;
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    let id = gripped.file_name().unwrap().to_string_lossy().into_owned();

    let mut second = serve(&runs, false);
    assert!(
        second
            .said
            .iter()
            .any(|l| l.contains(&id) && l.contains("resume")),
        "{:?}",
        second.said
    );
    s.goto(&format!("{}/", second.url));
    s.wait_for(
        "the run offered for a resume",
        20,
        &format!(
            "return [...document.querySelectorAll('#resumable p')].some((p) => p.dataset.run === {})",
            Value::from(id.as_str())
        ),
    );
    screenshot(&s, "bench-resume-offered");
    s.find("#resumable .resume").click();
    s.wait_for(
        "the question where the tube is",
        20,
        "return document.getElementById('settle').style.display === 'block'",
    );
    let places: Vec<String> = serde_json::from_value(
        s.eval("return [...document.querySelectorAll('input[name=settleat]')].map((r) => r.value)"),
    )
    .unwrap();
    assert_eq!(places, ["rack.A1", "bucket 1"]);
    assert!(s.find("#settlemsg").text().contains("sample"));
    // Resume with nothing chosen asks again, and nothing is sent.
    s.find("#settlego").click();
    assert!(s.find("#settleerr").text().contains("where the tube is"));
    screenshot(&s, "bench-settle");
    // The operator put the tube back in its slot.
    s.eval(
        "document.querySelector('input[name=settleat][value=\"rack.A1\"]').click(); return true",
    );
    s.find("#settlego").click();
    assert_eq!(how_it_ended(&s, 120), "finished");
    let c = labrun::driver::compile_file(&common::root().join("protocols/minimal.proto"), None)
        .unwrap();
    let rows: Vec<(String, String)> = serde_json::from_value(s.eval(
        "return [...document.querySelectorAll('#ledger tr')].slice(1).map((r) => [r.cells[0].textContent, r.cells[1].textContent])",
    ))
    .unwrap();
    let want = common::final_places(&c.plan);
    assert_eq!(rows, want);
    let journal = labrun::exec::journal::read(&gripped.join("journal.jsonl"))
        .unwrap()
        .values();
    let settle = journal
        .iter()
        .find(|r| r["ev"] == "settle")
        .expect("journalled");
    assert_eq!(settle["at"], "rack.A1");
    assert_eq!(journal.last().unwrap()["ev"], "end");
    assert_eq!(
        s.eval("return document.querySelectorAll('#resumable p').length"),
        0
    );
    second.child.kill().unwrap();
    second.child.wait().unwrap();
}
