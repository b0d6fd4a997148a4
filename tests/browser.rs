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
    let want: Vec<Vec<String>> = c
        .plan
        .final_locations
        .iter()
        .map(|(t, p)| vec![t.clone(), p.to_string()])
        .collect();
    assert_eq!(rows, want);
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
