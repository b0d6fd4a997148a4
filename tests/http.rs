//! The Duet HTTP API, both sides: the simulator served by `labrun::server::http` on
//! 127.0.0.1, driven by `HttpGantry`, `HttpCamera` and `HttpOperator` under the real executor,
//! and the server's answers to sessions that end, refusals, a server that goes away and
//! requests that are garbage.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::cell::RefCell;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use labrun::backend::http::Timeouts;
use labrun::backend::{BackendError, ErrorKind, Gantry, HttpGantry};
use labrun::driver::{compile_file, Compiled};
use labrun::exec::{
    Answer, Answerer, ExecError, Executor, Ledger, Observer, Operator, Part, RunReport,
};
use labrun::plan::StepAction;
use labrun::server::client::{HttpCamera, HttpOperator};
use labrun::server::http::{serve, HttpOptions, HttpServer};
use labrun::sim::render::Conditions;
use labrun::sim::Bench;

fn compile(protocol: &str) -> Compiled {
    compile_file(&common::root().join(protocol), None)
        .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)))
}

fn bench_for(c: &Compiled, conditions: Conditions, seed: u64) -> Arc<Mutex<Bench>> {
    Arc::new(Mutex::new(Bench::for_plan(
        &c.machine, &c.plan, conditions, seed,
    )))
}

fn start(bench: &Arc<Mutex<Bench>>, opts: HttpOptions) -> HttpServer {
    serve("127.0.0.1:0", Arc::clone(bench), opts).expect("the server starts")
}

/// The server for `c`'s plan, fast-forward.
fn fast(c: &Compiled) -> HttpOptions {
    paced(c, f64::INFINITY)
}

/// The server for `c`'s plan, at `speed` machine seconds a wall second.
fn paced(c: &Compiled, speed: f64) -> HttpOptions {
    HttpOptions {
        plan: Some(c.plan.clone()),
        speed,
        ..HttpOptions::default()
    }
}

/// How many detects the plan has.
fn detects(c: &Compiled) -> usize {
    c.plan
        .steps
        .iter()
        .filter(|s| matches!(s.action, StepAction::Detect { .. }))
        .count()
}

/// Runs the executor over HTTP: the gantry, the camera and the operator all on the server.
fn run_over_http(c: &Compiled, server: &HttpServer) -> Result<RunReport, ExecError> {
    let url = server.url();
    let gantry = HttpGantry::connect(&url, "").expect("logged in");
    let camera = HttpCamera::new(&url).unwrap();
    let mut operator = HttpOperator::new(&url, &c.plan).unwrap();
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        gantry,
        camera,
        move |a: &StepAction| operator.step(a),
    );
    ex.run()
}

#[test]
fn the_minimal_protocol_runs_over_http() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Hard, 7);
    // Paced: rr_gcode only queues, and the gantry waits on the object model as on a board.
    let server = start(&bench, paced(&c, 10.0));
    let report = run_over_http(&c, &server).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        common::world_places(&bench.lock().unwrap().world),
        common::protocol_ends(&c)
    );
    let b = bench.lock().unwrap();
    assert!(b.world.faults().is_empty(), "{:?}", b.world.faults());
    assert_eq!(report.rotor_angles_deg.len(), detects(&c));
    assert_eq!(b.world.spins().len(), 1);
    // Every line went through the board's HTTP channel: nothing was refused or dropped.
    assert!(b.firmware.executed().len() > 50);
    assert!(b
        .firmware
        .executed()
        .iter()
        .all(|e| e.kind == labrun::sim::ReplyKind::Ok));
}

#[test]
fn operator_steps_go_to_the_server() {
    // balance_demo has a pause, a place and a fill before its spin.
    let c = compile("protocols/balance_demo.proto");
    let bench = bench_for(&c, Conditions::Clean, 3);
    let server = start(&bench, fast(&c));
    run_over_http(&c, &server).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        common::world_places(&bench.lock().unwrap().world),
        common::protocol_ends(&c)
    );
    let b = bench.lock().unwrap();
    assert!(b.world.faults().is_empty(), "{:?}", b.world.faults());
    // The pause's message box was opened over HTTP and closed by the operator.
    assert!(!b.firmware.messages().is_empty());
    assert!(b.firmware.message_box().is_none());
}

#[test]
fn a_wrong_password_is_refused() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    let server = start(
        &bench,
        HttpOptions {
            password: "sesame".into(),
            ..HttpOptions::default()
        },
    );
    let e = HttpGantry::connect(&server.url(), "open")
        .err()
        .expect("refused");
    assert_eq!(e.kind, ErrorKind::Rejected, "{e}");
    assert!(e.message.contains("password"), "{e}");
    assert!(e.message.contains(&server.url()), "{e}");
    // Without a session nothing else is served.
    let r = ureq::get(&format!("{}/rr_model?key=seqs", server.url())).call();
    assert!(matches!(r, Err(ureq::Error::Status(401, _))), "{r:?}");
    let mut g = HttpGantry::connect(&server.url(), "sesame").unwrap();
    assert_eq!(g.board_type(), "duetethernet102");
    assert!(g.send("M115").unwrap().contains("RepRapFirmware"));
}

#[test]
fn an_expired_session_is_opened_again() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    let server = start(
        &bench,
        HttpOptions {
            password: "sesame".into(),
            session_timeout: Duration::from_secs(1),
            speed: f64::INFINITY,
            ..HttpOptions::default()
        },
    );
    let mut g = HttpGantry::connect(&server.url(), "sesame").unwrap();
    assert_eq!(g.session_timeout(), Duration::from_secs(1));
    g.send("G90").unwrap();
    let before = g.reconnects();
    // Long enough for the board to forget the session.
    std::thread::sleep(Duration::from_millis(1200));
    let reply = g.send("M114").unwrap();
    assert!(reply.starts_with("X:"), "{reply}");
    assert_eq!(g.reconnects(), before + 1);
    // The new session goes on as the old one did.
    g.send("G21").unwrap();
    assert!(g.send("M115").unwrap().contains("RepRapFirmware"));
    g.disconnect().unwrap();
}

#[test]
fn error_replies_are_rejections() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    let server = start(
        &bench,
        HttpOptions {
            speed: 20.0,
            ..HttpOptions::default()
        },
    );
    let mut g = HttpGantry::connect(&server.url(), "").unwrap();
    g.send("M564 S1 H1").unwrap();
    let e = g.send("G1 X10 F6000").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Rejected, "{e}");
    assert!(e.message.contains("insufficient axes homed"), "{e}");
    assert_eq!(e.line.as_deref(), Some("G1 X10 F6000"));
    // A command the board does not know is ignored with a warning: a refusal too.
    assert_eq!(g.send("M5555").unwrap_err().kind, ErrorKind::Rejected);
    // And the board goes on.
    assert_eq!(g.send("G28").unwrap(), "");
    assert_eq!(g.send("G1 X10 F6000").unwrap(), "");
    // Blank lines are nothing to send; line breaks and line numbers are refused here.
    assert_eq!(g.send("   ").unwrap(), "");
    assert_eq!(
        g.send("G1 X1\nG1 X2").unwrap_err().kind,
        ErrorKind::Rejected
    );
    assert_eq!(g.send("N5 G1 X1").unwrap_err().kind, ErrorKind::Rejected);
    let long = format!("M117 \"{}\"", "x".repeat(300));
    assert_eq!(g.send(&long).unwrap_err().kind, ErrorKind::Rejected);
}

#[test]
fn a_refused_command_stops_the_run_as_rejected() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 2);
    bench
        .lock()
        .unwrap()
        .firmware
        .refuse_command(12, "over temperature shutdown reported by driver(s) 1");
    let server = start(&bench, fast(&c));
    let e = run_over_http(&c, &server).unwrap_err();
    match &e {
        ExecError::Backend { source, .. } => {
            assert_eq!(source.kind, ErrorKind::Rejected, "{source}");
            assert!(source.message.contains("over temperature"), "{source}");
        }
        other => panic!("{other}"),
    }
    // The safe stop went out after it: the centrifuge is off.
    let b = bench.lock().unwrap();
    let last: Vec<&str> = b
        .firmware
        .executed()
        .iter()
        .rev()
        .take(4)
        .map(|e| e.command.as_str())
        .collect();
    assert!(last.contains(&"M42 P0 S0"), "{last:?}");
}

/// Stops the server after step `after`, and records how the safe stop fared.
struct PullThePlug {
    server: Rc<RefCell<Option<HttpServer>>>,
    after: usize,
    safe_stop: Rc<RefCell<Vec<ErrorKind>>>,
}

impl Observer for PullThePlug {
    fn step_finished(&mut self, n: usize, _t: f64, _ledger: &Ledger) -> std::io::Result<()> {
        if n == self.after {
            if let Some(mut s) = self.server.borrow_mut().take() {
                s.stop();
            }
        }
        Ok(())
    }

    fn failed(
        &mut self,
        part: Part,
        _line: &str,
        e: &BackendError,
        _t: f64,
    ) -> std::io::Result<()> {
        if part == Part::SafeStop {
            self.safe_stop.borrow_mut().push(e.kind);
        }
        Ok(())
    }
}

#[test]
fn a_server_that_goes_away_stops_the_run_safely() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 4);
    let server = start(&bench, fast(&c));
    let url = server.url();
    let server = Rc::new(RefCell::new(Some(server)));
    let safe_stop = Rc::new(RefCell::new(Vec::new()));
    let gantry = HttpGantry::connect(&url, "").unwrap();
    let camera = HttpCamera::new(&url).unwrap();
    let mut operator = HttpOperator::new(&url, &c.plan).unwrap();
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        gantry,
        camera,
        move |a: &StepAction| operator.step(a),
    )
    .observe(PullThePlug {
        server: Rc::clone(&server),
        after: 4,
        safe_stop: Rc::clone(&safe_stop),
    });
    let e = ex.run().unwrap_err();
    match &e {
        ExecError::Backend { step, source, .. } => {
            assert_eq!(source.kind, ErrorKind::Disconnected, "{source}");
            assert!(source.message.contains(&url), "{source}");
            assert_eq!(*step, 5);
        }
        other => panic!("{other}"),
    }
    // The safe stop was tried, met the same lost link, and gave up at once.
    assert_eq!(*safe_stop.borrow(), [ErrorKind::Disconnected]);
    assert!(server.borrow().is_none());
    // The executor still knows where every tube is: the sample in a bucket (step 4 loaded
    // it), the balance in its slot (step 5 was cut short before it took it), as in the
    // simulated world.
    let ledger = ex.ledger().clone();
    drop(ex);
    let b = bench.lock().unwrap();
    let world: Vec<(String, String)> = b
        .world
        .ledger()
        .into_iter()
        .map(|(n, l)| (n, l.to_string()))
        .collect();
    assert_eq!(ledger.entries().len(), world.len());
    for e in ledger.entries() {
        let truth = &world.iter().find(|(n, _)| *n == e.tube).unwrap().1;
        let at = e.at.to_string();
        match e.tube.as_str() {
            "sample" => {
                assert!(e.doubt.is_none(), "{e:?}");
                assert!(
                    at.starts_with("bucket") && truth.starts_with("bucket"),
                    "{at} / {truth}"
                );
            }
            _ => assert_eq!(&at, truth, "{e:?}"),
        }
    }
}

#[test]
fn m112_over_http_does_not_wait_for_the_running_command() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    // Real time: the 100 s move below is far from done whatever the test does.
    let server = start(&bench, HttpOptions::default());
    let timeouts = Timeouts {
        wait: Duration::from_millis(100),
        ..Timeouts::default()
    };
    let mut g = HttpGantry::connect_with(&server.url(), "", timeouts).unwrap();
    g.send("M564 S1 H0").unwrap();
    g.send("G1 X100 F60").unwrap();
    // The move takes 100 s: M400 is still running when its timeout ends.
    let e = g.send("M400").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(e.message.contains("waiting"), "{e}");
    // M112 goes past the running M400 and stops the arm where it is.
    g.send("M112").unwrap();
    {
        let b = bench.lock().unwrap();
        assert!(b.firmware.is_halted());
        let x = b.firmware.actual_position()[0];
        assert!(x < 50.0, "the arm went on to X{x}");
    }
    // Until M999 the board refuses to move.
    assert_eq!(
        g.send("G1 X10 F6000").unwrap_err().kind,
        ErrorKind::Rejected
    );
}

/// Sends raw bytes and returns what came back (perhaps nothing: a closed connection).
fn raw(server: &HttpServer, bytes: &[u8]) -> String {
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let _ = s.write_all(bytes);
    let _ = s.shutdown(std::net::Shutdown::Write);
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    String::from_utf8_lossy(&out).into_owned()
}

fn status(r: Result<ureq::Response, ureq::Error>) -> (u16, String) {
    match r {
        Ok(r) => (r.status(), r.into_string().unwrap()),
        Err(ureq::Error::Status(code, r)) => (code, r.into_string().unwrap_or_default()),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn garbage_and_oversized_requests_get_errors() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    let server = start(
        &bench,
        HttpOptions {
            password: "sesame".into(),
            plan: Some(c.plan.clone()),
            speed: f64::INFINITY,
            ..HttpOptions::default()
        },
    );
    let url = server.url();
    let get = |path: &str| status(ureq::get(&format!("{url}{path}")).call());

    // Not HTTP at all: an answer of 400, or (for bytes that are not ASCII) a closed
    // connection.
    assert!(raw(&server, b"GARBAGE\r\n\r\n").starts_with("HTTP/1.1 400"));
    let r = raw(&server, b"\x00\xff\xfe garbage\r\n\r\n");
    assert!(r.is_empty() || r.starts_with("HTTP/1.1 400"), "{r}");
    raw(
        &server,
        b"GET /rr_connect?password=sesame HTTP/1.1\r\nX-\xffbad: \xfe\r\n\r\n",
    );
    raw(&server, &[0u8; 4096]);
    // A megabyte of request line.
    let huge = format!(
        "GET /rr_gcode?gcode={} HTTP/1.1\r\n\r\n",
        "G".repeat(1 << 20)
    );
    assert!(raw(&server, huge.as_bytes()).starts_with("HTTP/1.1 500"));

    // RRF's own rejections.
    assert_eq!(get("/rr_model?key=seqs").0, 401);
    assert_eq!(get("/rr_connect").0, 401, "rr_connect needs a password");
    assert_eq!(get(&format!("/rr_gcode?gcode={}", "G".repeat(3000))).0, 500);
    assert_eq!(get("/rr_gcode?gcode=%zz").0, 500);
    assert_eq!(
        get("/rr_gcode?gcode=%3b").0,
        500,
        "RRF decodes upper-case hex only"
    );
    assert_eq!(get("/rr_gcode?gcode").0, 500);
    assert_eq!(get("/rr_model?a=1&b=2&c=3&d=4&e=5&f=6").0, 500);
    assert_eq!(get("/index.html").0, 404);
    let mut many = ureq::get(&format!("{url}/rr_reply"));
    for i in 0..40 {
        many = many.set(&format!("X-Header-{i}"), "1");
    }
    assert_eq!(status(many.call()).0, 500);
    assert_eq!(
        status(ureq::request("DELETE", &format!("{url}/rr_reply")).call()).0,
        500
    );

    // Logged in: unknown requests and oversized G-code.
    let (code, body) = get("/rr_connect?password=sesame&sessionKey=yes");
    assert_eq!(code, 200);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["err"], 0);
    assert_eq!(v["sessionTimeout"], 8000);
    assert_eq!(v["apiLevel"], 1);
    let key = v["sessionKey"].as_u64().unwrap().to_string();
    let with_key = |path: &str| {
        status(
            ureq::get(&format!("{url}{path}"))
                .set("X-Session-Key", &key)
                .call(),
        )
    };
    assert_eq!(with_key("/rr_nonsense").0, 500);
    assert_eq!(
        with_key("/rr_model?key=no.such[thing").1,
        r#"{"key":"no.such[thing","flags":"","result":null}"#
    );
    let (code, body) = with_key(&format!("/rr_gcode?gcode=M117%20{}", "x".repeat(300)));
    assert_eq!(
        (code, body.as_str()),
        (200, r#"{"err":1}"#),
        "longer than the input buffer"
    );
    assert_eq!(with_key("/rr_gcode").1, r#"{"buff":255}"#);
    assert_eq!(with_key("/rr_gcode?gcode=M115").1, r#"{"buff":250}"#);
    assert!(with_key("/rr_reply")
        .1
        .starts_with("FIRMWARE_NAME: RepRapFirmware"));
    assert_eq!(with_key("/rr_reply").1, "", "read once");
    assert_eq!(
        with_key("/rr_model?key=%23inputs").1,
        r##"{"key":"#inputs","flags":"","result":12}"##
    );

    // The simulator's endpoints.
    let post = |body: &str| {
        status(
            ureq::post(&format!("{url}/labrun/operator"))
                .set("Content-Type", "application/json")
                .send_string(body),
        )
    };
    assert_eq!(post("not json").0, 400);
    assert_eq!(post(r#"{"step": "one"}"#).0, 400);
    assert_eq!(post(r#"{"step": 0}"#).0, 400);
    assert_eq!(post(r#"{"step": 99999999999999}"#).0, 404);
    let (code, body) = post(r#"{"step": 1}"#);
    assert_eq!(code, 409, "step 1 homes: no operator does that");
    assert!(body.contains("home"), "{body}");
    assert_eq!(
        post(&format!(
            "{{\"step\": 1, \"pad\": \"{}\"}}",
            "x".repeat(5000)
        ))
        .0,
        413
    );
    assert_eq!(
        status(ureq::post(&format!("{url}/labrun/capture")).send_string("")).0,
        500
    );

    // After all that the board still works.
    let mut g = HttpGantry::connect(&url, "sesame").unwrap();
    assert!(g.send("M115").unwrap().contains("RepRapFirmware"));
    let mut camera = HttpCamera::new(&url).unwrap();
    use labrun::backend::Camera;
    let frame = camera.capture().unwrap();
    use opencv::prelude::MatTraitConst;
    assert_eq!((frame.cols(), frame.rows()), (1280, 720));
}

#[test]
fn the_simulator_endpoints_can_be_left_out() {
    let c = compile("protocols/minimal.proto");
    let bench = bench_for(&c, Conditions::Clean, 1);
    let server = start(
        &bench,
        HttpOptions {
            sim_endpoints: false,
            ..HttpOptions::default()
        },
    );
    let mut camera = HttpCamera::new(&server.url()).unwrap();
    use labrun::backend::Camera;
    let e = camera.capture().unwrap_err();
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    let op = HttpOperator::new(&server.url(), &c.plan).unwrap();
    assert!(op.post(1, "pause").is_err());
}

/// Watches the board's panel as the executor goes: at the end of every pause step, whether
/// a box was still shown; every line labrun sent; and who answered each operator step.
#[derive(Default)]
struct Panel {
    shown_after_pause: Vec<bool>,
    sent: Vec<String>,
    answered_by: Vec<Answerer>,
}

struct WatchPanel {
    bench: Arc<Mutex<Bench>>,
    plan: labrun::plan::Plan,
    seen: Rc<RefCell<Panel>>,
}

impl Observer for WatchPanel {
    fn step_finished(&mut self, n: usize, _t: f64, _ledger: &Ledger) -> std::io::Result<()> {
        if matches!(self.plan.steps[n - 1].action, StepAction::Pause { .. }) {
            let shown = self.bench.lock().unwrap().firmware.message_box().is_some();
            self.seen.borrow_mut().shown_after_pause.push(shown);
        }
        Ok(())
    }

    fn sent(&mut self, _part: Part, line: &str, _t: f64) -> std::io::Result<()> {
        self.seen.borrow_mut().sent.push(line.to_owned());
        Ok(())
    }

    fn operator_done(
        &mut self,
        _n: usize,
        _step: &labrun::plan::PlanStep,
        by: Answerer,
        _t: f64,
    ) -> std::io::Result<()> {
        self.seen.borrow_mut().answered_by.push(by);
        Ok(())
    }
}

fn pauses(c: &Compiled) -> usize {
    c.plan
        .steps
        .iter()
        .filter(|s| matches!(s.action, StepAction::Pause { .. }))
        .count()
}

#[test]
fn a_pause_answered_at_labruns_side_closes_the_box_on_the_panel() {
    let c = compile("protocols/repeat_wash.proto");
    assert!(pauses(&c) >= 1);
    let bench = bench_for(&c, Conditions::Clean, 5);
    let server = start(&bench, fast(&c));
    let url = server.url();
    let seen = Rc::new(RefCell::new(Panel::default()));
    let mut operator = HttpOperator::new(&url, &c.plan).unwrap();
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        HttpGantry::connect(&url, "").unwrap(),
        HttpCamera::new(&url).unwrap(),
        move |a: &StepAction| operator.step(a),
    )
    .observe(WatchPanel {
        bench: Arc::clone(&bench),
        plan: c.plan.clone(),
        seen: Rc::clone(&seen),
    });
    ex.run().unwrap_or_else(|e| panic!("{e}"));
    let seen = seen.borrow();
    // No stale prompt: each pause's box was gone before the run went on.
    assert_eq!(seen.shown_after_pause, vec![false; pauses(&c)]);
    let b = bench.lock().unwrap();
    let boxes = b.firmware.messages();
    assert_eq!(boxes.len(), pauses(&c));
    for m in boxes {
        assert!(m.closed_at.is_some() && !m.cancelled, "{m:?}");
        // labrun closed it, naming its own box.
        let close = format!("M292 P0 S{}", m.seq);
        assert_eq!(
            seen.sent.iter().filter(|l| **l == close).count(),
            1,
            "{close}"
        );
    }
    assert!(seen.answered_by.iter().all(|&by| by == Answerer::Auto));
}

/// A person at the bench who presses OK in Duet Web Control: a client of its own that polls
/// `state.messageBox` and sends `M292 P0 S<seq>` on the board's HTTP channel, as DWC does.
fn press_ok_in_dwc(url: String, done: Arc<std::sync::atomic::AtomicBool>) -> usize {
    let agent = ureq::AgentBuilder::new()
        .timeout(Duration::from_secs(5))
        .build();
    let login: serde_json::Value = agent
        .get(&format!("{url}/rr_connect?password=&sessionKey=yes"))
        .call()
        .unwrap()
        .into_string()
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap();
    let key = login["sessionKey"].as_u64().unwrap().to_string();
    let get = |path: &str| -> serde_json::Value {
        agent
            .get(&format!("{url}{path}"))
            .set("X-Session-Key", &key)
            .call()
            .unwrap()
            .into_string()
            .map(|t| serde_json::from_str(&t).unwrap())
            .unwrap()
    };
    let mut pressed = 0;
    while !done.load(std::sync::atomic::Ordering::SeqCst) {
        let v = get("/rr_model?key=state.messageBox&flags=d99vn");
        if let Some(seq) = v["result"]["seq"].as_u64() {
            // A person takes a moment to read the prompt.
            std::thread::sleep(Duration::from_millis(300));
            get(&format!("/rr_gcode?gcode=M292%20P0%20S{seq}"));
            pressed += 1;
            while get("/rr_model?key=state.messageBox&flags=d99vn")["result"]["seq"].as_u64()
                == Some(seq)
            {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    pressed
}

/// A person who answers pauses only on the board's panel (waits until the panel says so);
/// the simulated world's part of a fill or a place is the served operator's.
struct AtTheBench(HttpOperator);

impl Operator for AtTheBench {
    fn carry_out(
        &mut self,
        action: &StepAction,
        panel: &mut dyn FnMut() -> Result<bool, String>,
    ) -> Result<Answer, String> {
        if !matches!(action, StepAction::Pause { .. }) {
            return self.0.step(action).map(|()| Answer::Here);
        }
        let until = std::time::Instant::now() + Duration::from_secs(30);
        while std::time::Instant::now() < until {
            if panel()? {
                return Ok(Answer::Panel);
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        Err("nobody answered on the panel in 30 s".into())
    }
}

#[test]
fn a_pause_answered_on_the_panel_lets_the_run_go_on() {
    let c = compile("protocols/balance_demo.proto");
    let bench = bench_for(&c, Conditions::Clean, 6);
    // Paced, so that the lines after the panel's M292 are judged on a board that takes
    // time over them.
    let server = start(&bench, paced(&c, 10.0));
    let url = server.url();
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let dwc = {
        let (url, done) = (url.clone(), Arc::clone(&done));
        std::thread::spawn(move || press_ok_in_dwc(url, done))
    };
    let seen = Rc::new(RefCell::new(Panel::default()));
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        HttpGantry::connect(&url, "").unwrap(),
        HttpCamera::new(&url).unwrap(),
        AtTheBench(HttpOperator::new(&url, &c.plan).unwrap()),
    )
    .answered_by(labrun::exec::Answerer::Terminal)
    .observe(WatchPanel {
        bench: Arc::clone(&bench),
        plan: c.plan.clone(),
        seen: Rc::clone(&seen),
    });
    let result = ex.run();
    done.store(true, std::sync::atomic::Ordering::SeqCst);
    let pressed = dwc.join().unwrap();
    let report = result.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(pressed, pauses(&c));
    let seen = seen.borrow();
    let by_panel = seen
        .answered_by
        .iter()
        .filter(|&&by| by == Answerer::Panel)
        .count();
    assert_eq!(by_panel, pauses(&c), "{:?}", seen.answered_by);
    // labrun closed nothing itself: the panel did.
    assert!(!seen.sent.iter().any(|l| l.starts_with("M292")));
    // The run went on as it should after every press: every tube where the protocol says,
    // and every line labrun sent was run by the board, once, in order.
    let b = bench.lock().unwrap();
    assert_eq!(common::world_places(&b.world), common::protocol_ends(&c));
    assert!(b.world.faults().is_empty(), "{:?}", b.world.faults());
    assert_eq!(report.rotor_angles_deg.len(), detects(&c));
    let ran: Vec<&str> = b
        .firmware
        .executed()
        .iter()
        .map(|e| e.command.as_str())
        // Less DWC's presses, and the executor's object-model queries (not journalled).
        .filter(|l| !l.starts_with("M292") && !l.starts_with("M409"))
        .collect();
    let sent: Vec<&str> = seen.sent.iter().map(String::as_str).collect();
    assert_eq!(ran, sent);
}
