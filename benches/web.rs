//! `labrun serve` against `labrun FILE`, as an evaluation (`cargo bench --bench web`): the
//! DNA extraction run both ways on the simulated bench (fast-forward, the same seed), with
//! ten watchers on the event stream. It reports
//!
//! - the machine time of each (the same run: the same figure),
//! - the CPU time of each process for the run, and what the server adds (target ≤ 2 %),
//! - from a journal record to its event reaching a watcher, p50 / p95 / max (target ≤ 100 ms
//!   at p95), over every event of the run,
//! - how long the bench page takes to load (target ≤ 1 s on loopback).
//!
//! Not a criterion bench: each figure comes from whole runs. Without `--bench` (as `cargo
//! test --all-targets` runs it) it only says so: `tests/web.rs` checks the same run's machine
//! time on every test run.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const PROTOCOL: &str = "protocols/dna_extraction.proto";
const WATCHERS: usize = 10;
const SEED: &str = "3";

/// User plus system CPU seconds of process `pid` (`self` for this one), and of its waited-for
/// children, from `/proc`.
fn cpu_s(pid: &str) -> (f64, f64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("/proc");
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')').expect("a stat line") + 2..];
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    // utime, stime, cutime, cstime are fields 14–17, so 11–14 after the name and state.
    let tick = 100.0;
    ((f[11] + f[12]) / tick, (f[13] + f[14]) / tick)
}

/// User plus system CPU seconds of process `pid`'s thread named `name`, from `/proc`.
fn thread_cpu_s(pid: &str, name: &str) -> Option<f64> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .ok()?
        .flatten()
        .find_map(|t| {
            let comm = std::fs::read_to_string(t.path().join("comm")).ok()?;
            if comm.trim_end() != name {
                return None;
            }
            let tid = t.file_name().to_string_lossy().into_owned();
            Some(cpu_s(&format!("{pid}/task/{tid}")).0)
        })
}

fn now_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        * 1000.0
}

fn http(addr: &str, method: &str, path: &str, body: &str) -> (u16, String) {
    let mut c = TcpStream::connect(addr).unwrap();
    write!(
        c,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut all = String::new();
    c.read_to_string(&mut all).unwrap();
    let status = all.split(' ').nth(1).unwrap_or("0").parse().unwrap_or(0);
    let body = all.split("\r\n\r\n").nth(1).unwrap_or("").to_owned();
    (status, body)
}

/// A watcher: every event's latency (ms) and the `ended` event's data. The operator among
/// them (`answers`) presses Continue at each request, as a person at the page would.
fn watch(addr: String, answers: bool) -> std::thread::JoinHandle<(Vec<f64>, String)> {
    let mut c = TcpStream::connect(&addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(600))).unwrap();
    write!(c, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    std::thread::spawn(move || {
        let mut r = BufReader::new(c);
        let (mut lat, mut event) = (Vec::new(), String::new());
        loop {
            let mut line = String::new();
            if r.read_line(&mut line).unwrap_or(0) == 0 {
                return (lat, String::new());
            }
            if let Some(e) = line.strip_prefix("event: ") {
                event = e.trim().to_owned();
            } else if let Some(d) = line.strip_prefix("data: ") {
                let v: serde_json::Value = serde_json::from_str(d).unwrap();
                if let Some(sent) = v["wall_ms"].as_f64() {
                    lat.push(now_ms() - sent);
                }
                if event == "ended" {
                    return (lat, d.to_owned());
                }
                if answers && event == "prompt" {
                    let run = v["run"].as_str().unwrap_or_default();
                    let (status, _) =
                        http(&addr, "POST", &format!("/api/runs/{run}/operator"), "{}");
                    assert_eq!(status, 202, "the operator's answer");
                }
            }
        }
    })
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The `end` record's machine time in the one run folder under `runs`.
fn end_t(runs: &std::path::Path) -> f64 {
    let dir = std::fs::read_dir(runs)
        .unwrap()
        .flatten()
        .find(|e| e.path().join("journal.jsonl").is_file())
        .expect("a run folder")
        .path();
    let text = std::fs::read_to_string(dir.join("journal.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["ev"], "end", "the run finished");
    last["t"].as_f64().unwrap()
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        println!("web: give --bench (as `cargo bench --bench web` does) for the evaluation");
        return;
    }
    let bin = env!("CARGO_BIN_EXE_labrun");
    let root = env!("CARGO_MANIFEST_DIR");
    let tmp = std::env::temp_dir().join(format!("labrun-web-bench-{}", std::process::id()));
    let (plain_runs, served_runs) = (tmp.join("plain"), tmp.join("served"));

    // `labrun FILE`.
    let before = cpu_s("self").1;
    let out = Command::new(bin)
        .current_dir(root)
        .args([PROTOCOL, "--seed", SEED, "--runs"])
        .arg(&plain_runs)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(out.success());
    let plain_cpu = cpu_s("self").1 - before;
    let plain_t = end_t(&plain_runs);

    // `labrun serve`, on a port of its own.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let mut server = Command::new(bin)
        .current_dir(root)
        .args(["serve", "--seed", SEED, "--listen", &addr, "--runs"])
        .arg(&served_runs)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = server.id().to_string();
    let started = Instant::now();
    let page_ms = loop {
        let t0 = Instant::now();
        if let Ok(mut c) = TcpStream::connect(&addr) {
            write!(
                c,
                "GET / HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
            )
            .unwrap();
            let mut page = String::new();
            c.read_to_string(&mut page).unwrap();
            assert!(page.contains("labrun bench"));
            break t0.elapsed().as_secs_f64() * 1000.0;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the server came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let watchers: Vec<_> = (0..WATCHERS).map(|k| watch(addr.clone(), k == 0)).collect();
    std::thread::sleep(Duration::from_millis(200));
    let serve_before = cpu_s(&pid).0;
    let (status, _) = http(
        &addr,
        "POST",
        "/api/runs",
        r#"{"protocol": "dna_extraction.proto"}"#,
    );
    assert_eq!(status, 202);
    let mut lat = Vec::new();
    for w in watchers {
        let (l, ended) = w.join().unwrap();
        assert!(ended.contains("\"how\":\"finished\""), "{ended}");
        lat.extend(l);
    }
    let served_cpu = cpu_s(&pid).0 - serve_before;
    // The same moment's split, within the one process: the runner's thread (the run, with
    // its journal and the events it publishes) against every other thread (HTTP, the event
    // streams). Unlike two processes run one after the other, this split does not move
    // with the machine's speed.
    let runner_cpu = thread_cpu_s(&pid, labrun::web::RUNNER_THREAD).expect("the runner thread");
    let _ = server.kill();
    let _ = server.wait();
    let served_t = end_t(&served_runs);
    let _ = std::fs::remove_dir_all(&tmp);

    println!("web: {PROTOCOL}, seed {SEED}, fast-forward, {WATCHERS} watchers");
    println!("  machine time: labrun FILE {plain_t:.1} s, labrun serve {served_t:.1} s");
    println!(
        "  CPU time: labrun FILE {plain_cpu:.2} s (the whole process), labrun serve {served_cpu:.2} s (the run), {:+.1} %",
        100.0 * (served_cpu - plain_cpu) / plain_cpu
    );
    println!(
        "  within labrun serve: the runner thread {runner_cpu:.2} s, the serving threads {:.2} s, {:.1} % of the runner's",
        served_cpu - runner_cpu,
        100.0 * (served_cpu - runner_cpu) / runner_cpu
    );
    println!(
        "  journal record to watcher: {} events, p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        lat.len(),
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.95),
        pct(&mut lat, 1.0)
    );
    println!("  the bench page over loopback: {page_ms:.1} ms");
}
