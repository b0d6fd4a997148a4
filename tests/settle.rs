//! `labrun resume RUNDIR --tube TUBE=PLACE`: after the power went while the gripper held a
//! tube, resume refuses to guess; the operator looks and says where the tube is, the
//! journal records it, and the run carries on from there to where a clean run ends.
//!
//! Each run folder is a finished run's journal cut off just after the gripper closed on the
//! first tube: what a SIGKILL (or a power cut) leaves there, since every record is synced as
//! it is written. The in-process simulator ended with the run, so the resume builds a bench
//! as a board that lost power: not homed, its gripper's hold unknown.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::Path;

use serde_json::Value;

fn records(dir: &Path) -> Vec<Value> {
    labrun::exec::journal::read(&dir.join("journal.jsonl"))
        .unwrap()
        .values()
}

#[test]
fn a_tube_in_doubt_is_settled_by_the_operator_and_the_run_ends_as_a_clean_one() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = common::CleanRun::of("protocols/minimal.proto", &tmp.path().join("runs"));
    let end = clean.records.last().unwrap().clone();
    assert_eq!(end["ev"], "end");
    let cut = common::grip_on_first_load(&clean.records);
    for (k, place) in ["rack.A1", "bucket 1"].into_iter().enumerate() {
        let dir = clean.cut(&tmp.path().join(format!("cut{k}")), cut);
        // Without a word from the operator, the resume refuses.
        let (code, _, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains("labrun::resume::in_doubt"), "{err}");
        assert!(
            err.contains("--tube"),
            "the help says how to settle it: {err}"
        );
        // The operator put the tube back in its slot (or into its bucket) and says so.
        let said = format!("sample={place}");
        let (code, out, err) = common::labrun_in(&[
            "resume".as_ref(),
            dir.as_os_str(),
            "--tube".as_ref(),
            said.as_ref(),
        ]);
        assert_eq!(code, 0, "settled at {place}: {out}{err}");
        let after = records(&dir);
        let settle = after
            .iter()
            .find(|r| r["ev"] == "settle")
            .expect("the journal records the settlement");
        assert_eq!(settle["tube"], "sample");
        assert_eq!(settle["at"], place);
        assert_eq!(settle["said"], said);
        assert!(settle["by"].as_str().unwrap().contains("--tube"));
        let last = after.last().unwrap();
        assert_eq!(last["ev"], "end", "settled at {place}: {last}");
        assert_eq!(last["ledger"], end["ledger"], "settled at {place}");
        // The tube is picked again only if it went back to its slot.
        let grips = |rs: &[Value]| {
            rs.iter()
                .filter(|r| r["ev"] == "ack" && r["gcode"] == "M280 P0 S20")
                .count()
        };
        let extra = grips(&after) - grips(&clean.records);
        assert_eq!(extra, usize::from(place == "rack.A1"), "settled at {place}");
        // The folder reads back: status knows the run finished.
        let (code, out, err) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("state: finished"), "{out}");
    }
}

#[test]
fn a_settlement_that_cannot_be_true_is_refused_and_the_folder_is_left_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = common::CleanRun::of("protocols/minimal.proto", &tmp.path().join("runs"));
    let cut = common::grip_on_first_load(&clean.records);
    let dir = clean.cut(&tmp.path().join("cut"), cut);
    let before = std::fs::read(dir.join("journal.jsonl")).unwrap();
    for (said, why) in [
        ("sample=rack.B3", "neither rack.A1"),
        ("sample=bucket 2", "neither rack.A1"),
        ("nosuch=rack.A1", "no tube `nosuch`"),
        ("balance=rack.A2", "`sample` was"),
        ("sample", "TUBE=PLACE"),
        ("=rack.A1", "TUBE=PLACE"),
    ] {
        let (code, _, err) = common::labrun_in(&[
            "resume".as_ref(),
            dir.as_os_str(),
            "--tube".as_ref(),
            said.as_ref(),
        ]);
        assert_eq!(code, 1, "{said}: {err}");
        assert!(err.contains("labrun::resume::settle"), "{said}: {err}");
        // The diagnostic as one line of words: miette wraps it to the terminal.
        let words: Vec<&str> = err.split_whitespace().filter(|w| *w != "|").collect();
        assert!(words.join(" ").contains(why), "{said}: {err}");
        assert_eq!(
            std::fs::read(dir.join("journal.jsonl")).unwrap(),
            before,
            "{said}: the journal changed"
        );
    }
    // A finished run has nothing to settle.
    let (code, _, err) = common::labrun_in(&[
        "resume".as_ref(),
        clean.dir.as_os_str(),
        "--tube".as_ref(),
        "sample=rack.A1".as_ref(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("labrun::resume::finished"), "{err}");
}

/// On a served bench the world outlives the host, so the camera can contradict the operator.
/// A run on the pty is killed with the gripper just closed on its first tube, and the board
/// then restarts (M999: every output low, the magnet lets the tool go). The resume refuses
/// to guess; told that the tube went into bucket 1, it looks, sees bucket 1 empty, and stops
/// before it grips anything. The journal records who said what.
#[test]
fn a_settlement_the_camera_contradicts_is_refused() {
    use labrun::sim::render::Conditions;
    let tmp = tempfile::tempdir().unwrap();
    let protocol = "protocols/minimal.proto";
    let link = tmp.path().join("link");
    let (c, bench) = common::bench_in(protocol, 7, Conditions::Clean);
    let server = common::serve_bench(
        &c,
        &bench,
        link.clone(),
        7,
        labrun::sim::link::LinkFaults::default(),
        false,
    );
    let brk = server.breakpoints().clone();
    brk.line("M280 P0 S20", 1);
    let runs = tmp.path().join("runs");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args([protocol, "--port", link.to_str().unwrap(), "--runs"])
        .arg(&runs)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !brk.hit() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended first");
        assert!(start.elapsed().as_secs() < 120, "the run never gripped");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    brk.release();
    let dir = common::run_dir(&runs).unwrap();
    {
        let mut b = bench.lock().unwrap();
        let t = b.firmware.clock();
        // The run asked for checksummed lines (M575), so the reset is framed as a host
        // frames it.
        b.line_at(&labrun::rrf::with_line_number(1, "M999"), t);
        assert_eq!(b.firmware.resets(), 1);
    }
    let held = |b: &labrun::sim::Bench| {
        b.world
            .ledger()
            .into_iter()
            .find(|(t, _)| t == "sample")
            .map(|(_, at)| at)
    };
    let sample_before = held(&bench.lock().unwrap());
    assert_ne!(sample_before, Some(labrun::sim::Location::Bucket(0)));

    let (code, _, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
    assert!(code != 0, "{err}");
    assert!(err.contains("labrun::resume::in_doubt"), "{err}");
    // The power went with the tool on the arm: it fell. The person settling the tube puts it
    // back on its dock first, as the resume asks.
    let faults = {
        let mut b = bench.lock().unwrap();
        assert!(b.world.put_tool_back(), "the tool fell with the power");
        b.world.faults().len()
    };
    let (code, out, err) = common::labrun_in(&[
        "resume".as_ref(),
        dir.as_os_str(),
        "--tube".as_ref(),
        "sample=bucket 1".as_ref(),
    ]);
    assert!(err.contains("put it back on the dock first"), "{err}");
    assert_ne!(
        code, 0,
        "a settlement the camera contradicts ran on:\n{out}{err}"
    );
    assert!(err.contains("bucket 1"), "{err}");
    // The stop names the settlement the frame contradicts.
    assert!(
        err.contains("`--tube sample=bucket 1`") && err.contains("contradicts"),
        "{err}"
    );
    let after = records(&dir);
    let settle = after
        .iter()
        .position(|r| r["ev"] == "settle")
        .expect("the journal records who said what");
    assert_eq!(after[settle]["at"], "bucket 1");
    // Nothing was gripped after the settlement, the world saw no new fault, and the tube is
    // where the restart left it.
    assert!(
        !after[settle..]
            .iter()
            .any(|r| r["ev"] == "sent" && r["gcode"] == "M280 P0 S20"),
        "the gripper closed after a settlement the camera contradicts"
    );
    // With the tool back on its dock, the resume attached it and touched nothing else: the
    // world saw no fault at all.
    let b = bench.lock().unwrap();
    let new = b.world.faults_since(faults);
    assert!(new.is_empty(), "{new:?}");
    assert_eq!(held(&b), sample_before);
    drop(b);
    drop(server);
}
