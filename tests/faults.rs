//! Faults injected into the simulated bench each end in a safe stop: exit code 3, the
//! safe-stop lines sent, no further harm done in the world, and a journal whose last record
//! says where every tube is, in agreement with where the simulated world has them.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use labrun::driver::compile_file;
use labrun::exec::{journal, Executor, Journal};
use labrun::machine::Preset;
use labrun::sim::render::Conditions;
use labrun::sim::FaultKind;
use labrun::sim::{Injection, SimBench};
use serde_json::Value;

struct Outcome {
    code: Option<String>,
    journal: Vec<Value>,
    /// The simulated world's truth: (tube, where).
    world: Vec<(String, String)>,
    world_faults: Vec<FaultKind>,
    spins: usize,
    rotor_deg: f64,
    buckets: usize,
}

/// The `run` record of a test's run on the in-process simulator.
fn test_run(protocol: &str, plan: &labrun::plan::Plan) -> journal::RunRecord {
    let backend = journal::Backend::Sim {
        seed: 0,
        conditions: "hard".into(),
        preset: "default".into(),
        realtime: false,
        faults: Vec::new(),
    };
    journal::RunRecord::new(Path::new(protocol), plan, None, backend)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("labrun-faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(protocol: &str, fault: &Injection, preset: Preset, seed: u64) -> Outcome {
    let mut c = compile_file(&common::root().join(protocol), None)
        .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)));
    c.machine.vision.preset = preset;
    let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, seed);
    bench.inject(fault);
    let runs = scratch(&format!("{fault:?}-{seed}").replace(['{', '}', ' ', ':'], ""));
    let j = Journal::create(&runs, protocol, test_run(protocol, &c.plan)).unwrap();
    let path = j.dir().join("journal.jsonl");
    let operator = bench.operator(|_| {});
    let mut ex =
        Executor::new(&c.plan, &c.machine, bench.clone(), bench.clone(), operator).observe(j);
    let code = ex.run().err().map(|e| {
        use miette::Diagnostic;
        e.code().map(|c| c.to_string()).unwrap_or_default()
    });
    drop(ex);
    let journal = journal::read(&path).unwrap().values();
    let b = bench.0.borrow();
    let out = Outcome {
        code,
        journal,
        world: b
            .world
            .ledger()
            .into_iter()
            .map(|(n, l)| (n, l.to_string()))
            .collect(),
        world_faults: b.world.faults().iter().map(|f| f.kind).collect(),
        spins: b.world.spins().len(),
        rotor_deg: b.world.true_rotor_deg(),
        buckets: c.machine.centrifuge.buckets as usize,
    };
    let _ = std::fs::remove_dir_all(runs);
    out
}

/// The journal's last record is the stop, and its ledger agrees with the world: a tube not in
/// doubt is where the journal says; one in doubt is where it says or where its doubt says
/// it may still be.
fn assert_journal_knows_every_tube(o: &Outcome, code: &str) {
    assert_eq!(o.code.as_deref(), Some(code), "{:?}", o.journal.last());
    let stop = o.journal.last().unwrap();
    assert_eq!(stop["ev"], "stop", "{stop}");
    assert_eq!(stop["code"], code);
    let ledger = stop["ledger"].as_array().unwrap();
    assert_eq!(ledger.len(), o.world.len(), "{stop}");
    // The executor numbers the buckets from its first detect (the rotor is symmetric); the
    // world numbers them from its own zero. The last angle vision read maps one to the other.
    let seen = o
        .journal
        .iter()
        .rev()
        .find_map(|r| r["rotor_deg"].as_f64())
        .unwrap_or(o.rotor_deg);
    let pitch = 360.0 / o.buckets as f64;
    let k = ((seen - o.rotor_deg) / pitch)
        .round()
        .rem_euclid(o.buckets as f64) as usize;
    let to_world = |text: &str| renumber(text, k, o.buckets);
    for (entry, (tube, truth)) in ledger.iter().zip(&o.world) {
        assert_eq!(entry["tube"], tube.as_str());
        let at = to_world(entry["at"].as_str().unwrap());
        let at = at.as_str();
        match entry["doubt"].as_str() {
            None => assert_eq!(at, truth, "{tube}: the journal says {at}, it is at {truth}"),
            Some(doubt) => assert!(
                at == truth
                    || (truth == "in the gripper" && at.starts_with("in the gripper ("))
                    || to_world(doubt).contains(&format!(" {truth}")),
                "{tube}: the journal says {at} ({doubt}), it is at {truth}"
            ),
        }
    }
    // The safe stop went out after the error: centrifuge off, up to safe Z.
    let safe: Vec<&str> = o
        .journal
        .iter()
        .filter(|r| r["ev"] == "ack" && r["step"] == "safe_stop")
        .filter_map(|r| r["gcode"].as_str())
        .collect();
    assert!(safe.contains(&"M42 P0 S0"), "{safe:?}");
    assert!(safe.iter().any(|l| l.starts_with("G1 Z160")), "{safe:?}");
}

/// `text` with every `bucket N` renumbered by `k` places, of `n`.
fn renumber(text: &str, k: usize, n: usize) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("bucket ") {
        out.push_str(&rest[..i + 7]);
        rest = &rest[i + 7..];
        let digits = rest.chars().take_while(char::is_ascii_digit).count();
        match rest[..digits].parse::<usize>() {
            Ok(b) if b >= 1 => out.push_str(&((b - 1 + k) % n + 1).to_string()),
            _ => out.push_str(&rest[..digits]),
        }
        rest = &rest[digits..];
    }
    out.push_str(rest);
    out
}

#[test]
fn renumbering_follows_the_rotor() {
    assert_eq!(
        renumber("bucket 1 and bucket 2", 1, 2),
        "bucket 2 and bucket 1"
    );
    assert_eq!(renumber("rack.A1", 1, 2), "rack.A1");
    assert_eq!(renumber("bucket 6", 2, 6), "bucket 2");
}

#[test]
fn a_failed_grip_stops_the_run_before_the_spin() {
    let o = run(
        "protocols/minimal.proto",
        &Injection::Grip,
        Preset::Default,
        1,
    );
    assert_journal_knows_every_tube(&o, "labrun::exec::vision");
    assert_eq!(o.world_faults, [FaultKind::InjectedGripFailure]);
    assert_eq!(o.spins, 0, "an unbalanced rotor must never spin");
    let stop = o.journal.last().unwrap();
    let sample = &stop["ledger"][0];
    assert!(
        sample["doubt"]
            .as_str()
            .unwrap()
            .contains("may still be at rack.A1"),
        "{sample}"
    );
}

#[test]
fn a_failed_grip_on_removal_is_caught_before_the_run_ends() {
    // An observer arms the world's fault as the spin starts, so the grip that fails is
    // the first unload's: the tube stays in its bucket while the ledger moves it to the rack.
    let c = compile_file(&common::root().join("protocols/minimal.proto"), None).unwrap();
    let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, 4);
    let arm = bench.clone();
    // Arm the fault once the spin has started: the next grip is the first unload's.
    struct ArmOnSpin(SimBench);
    impl labrun::exec::Observer for ArmOnSpin {
        fn step_started(
            &mut self,
            _n: usize,
            step: &labrun::plan::PlanStep,
            _lines: usize,
            _t: f64,
        ) -> std::io::Result<()> {
            if step.action.kind() == "spin" {
                self.0 .0.borrow_mut().world.fail_next_grip();
            }
            Ok(())
        }
    }
    let runs = scratch("removal");
    let j = Journal::create(&runs, "minimal", test_run("minimal", &c.plan)).unwrap();
    let path = j.dir().join("journal.jsonl");
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        bench.clone(),
        bench.clone(),
        bench.operator(|_| {}),
    )
    .observe(j)
    .observe(ArmOnSpin(arm));
    let err = ex.run().expect_err("the sample is still in its bucket");
    assert!(
        err.to_string().contains("bucket 1 should be empty"),
        "{err}"
    );
    drop(ex);
    let journal = journal::read(&path).unwrap().values();
    let stop = journal.last().unwrap();
    let sample = &stop["ledger"][0];
    assert_eq!(sample["at"], "rack.A1");
    assert!(
        sample["doubt"]
            .as_str()
            .unwrap()
            .contains("still in bucket 1"),
        "{sample}"
    );
    let truth = bench
        .0
        .borrow()
        .world
        .tube("sample")
        .unwrap()
        .location
        .to_string();
    assert!(truth.starts_with("bucket "), "{truth}");
    let _ = std::fs::remove_dir_all(runs);
}

#[test]
fn a_stuck_rotor_stops_the_run_at_the_detect_after_the_spin() {
    let o = run(
        "protocols/minimal.proto",
        &Injection::StuckRotor,
        Preset::Default,
        1,
    );
    assert_journal_knows_every_tube(&o, "labrun::exec::rotor_still");
    assert!(o.world_faults.is_empty(), "{:?}", o.world_faults);
    // It spun again before it gave up, and nothing was unloaded from a rotor that did not
    // spin.
    assert_eq!(o.spins, 2);
    assert!(o.world.iter().all(|(_, at)| at.starts_with("bucket")));
}

#[test]
fn a_spin_the_board_cut_short_stops_the_run_before_the_rotor_is_trusted() {
    // The board's own fallback switches the centrifuge off 4 s into a 30 s spin. The rotor
    // turned, so it stands somewhere new, and the angle check alone would pass it.
    let o = run(
        "protocols/minimal.proto",
        &Injection::EarlyOff { after_s: 4 },
        Preset::Default,
        1,
    );
    assert_eq!(o.code.as_deref(), Some("labrun::exec::spin_power"));
    assert!(o.world_faults.is_empty(), "{:?}", o.world_faults);
    assert_eq!(o.spins, 1);
    // The rotor turned where no camera saw it, so the journal's bucket numbers (the
    // rotor's own) agree with the world's up to a turn of the rotor.
    let stop = o.journal.last().unwrap();
    let said: Vec<(String, String)> = stop["ledger"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["tube"].as_str().unwrap().to_owned(),
                e["at"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert!(
        (0..o.buckets).any(|k| said
            .iter()
            .zip(&o.world)
            .all(|((t, at), (w, truth))| t == w && renumber(at, k, o.buckets) == *truth)),
        "{said:?} against {:?}",
        o.world
    );
    // It stopped in the spin step, before the spin's off line went out.
    let stop = o.journal.last().unwrap();
    assert!(
        stop["error"].as_str().unwrap().contains("(port 0) is off"),
        "{stop}"
    );
    let last_step = o.journal.iter().rev().find(|r| r["ev"] == "step").unwrap();
    assert_eq!(last_step["action"], "spin", "{last_step}");
    let step = last_step["step"].clone();
    let acked: Vec<&str> = o
        .journal
        .iter()
        .filter(|r| r["ev"] == "ack" && r["step"] == step)
        .map(|r| r["gcode"].as_str().unwrap())
        .collect();
    assert!(
        acked.iter().any(|l| l.starts_with("M42 P0 S1")),
        "{acked:?}"
    );
    assert!(!acked.contains(&"M42 P0 S0"), "{acked:?}");
    // Nothing was unloaded from a rotor that did not spin its time.
    assert!(o.world.iter().all(|(_, at)| at.starts_with("bucket")));
}

#[test]
fn a_rotor_that_seems_still_once_is_spun_again_and_the_run_goes_on() {
    // The rotor sticks for the first spin only, as a rotor that turned and stopped where it
    // started would look: the executor spins again, and the run finishes.
    let c = compile_file(&common::root().join("protocols/minimal.proto"), None).unwrap();
    let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, 2);
    bench.inject(&Injection::StuckRotor);
    struct FreeAfterFirstSpin(SimBench);
    impl labrun::exec::Observer for FreeAfterFirstSpin {
        fn step_finished(
            &mut self,
            _n: usize,
            _t: f64,
            _ledger: &labrun::exec::Ledger,
        ) -> std::io::Result<()> {
            let mut b = self.0 .0.borrow_mut();
            if !b.world.spins().is_empty() {
                b.world.set_stuck_rotor(false);
            }
            Ok(())
        }
    }
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        bench.clone(),
        bench.clone(),
        bench.operator(|_| {}),
    )
    .observe(FreeAfterFirstSpin(bench.clone()));
    let report = ex.run().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.respins, 1);
    drop(ex);
    let b = bench.0.borrow();
    assert_eq!(b.world.spins().len(), 2);
    let (world, want) = common::world_and_protocol_ends(&c, &b);
    assert_eq!(world, want);
    assert!(b.world.faults().is_empty(), "{:?}", b.world.faults());
}

#[test]
fn a_spurious_bucket_stops_the_papers_pipeline_and_never_misleads_labruns() {
    let o = run(
        "protocols/minimal.proto",
        &Injection::SpuriousBucket,
        Preset::Paper,
        1,
    );
    assert_journal_knows_every_tube(&o, "labrun::exec::vision");
    assert!(o.world_faults.is_empty(), "{:?}", o.world_faults);
    // The default preset either sees through the recess or stops; it never acts on it.
    for seed in 1..=3 {
        let o = run(
            "protocols/minimal.proto",
            &Injection::SpuriousBucket,
            Preset::Default,
            seed,
        );
        assert!(
            o.world_faults.is_empty(),
            "seed {seed}: {:?}",
            o.world_faults
        );
        match &o.code {
            None => assert!(
                o.world.iter().all(|(_, at)| at.starts_with("rack.")),
                "{:?}",
                o.world
            ),
            Some(code) => assert_journal_knows_every_tube(&o, code),
        }
    }
}

#[test]
fn a_firmware_error_stops_the_run_where_it_happened() {
    // The 40th command is in the first load (after the header, home, attach and detect).
    let o = run(
        "protocols/minimal.proto",
        &Injection::FirmwareError { nth: 40 },
        Preset::Default,
        1,
    );
    assert_journal_knows_every_tube(&o, "labrun::exec::backend");
    let nak = o.journal.iter().find(|r| r["ev"] == "nak").unwrap();
    assert_eq!(nak["kind"], "rejected");
    assert!(nak["error"].as_str().unwrap().contains("over temperature"));
    assert!(o.world_faults.is_empty(), "{:?}", o.world_faults);
}

#[test]
fn every_fault_exits_3_from_the_command_line_with_a_journal() {
    let runs = scratch("cli");
    for (fault, extra) in [
        ("grip", None),
        ("stuck-rotor", None),
        ("early-off@4", None),
        ("firmware-error@40", None),
        ("spurious-bucket", Some("paper")),
    ] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_labrun"));
        cmd.current_dir(common::root())
            .args(["protocols/minimal.proto", "--fault", fault, "--runs"])
            .arg(&runs);
        if let Some(p) = extra {
            cmd.args(["--preset", p]);
        }
        let o = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{fault}: {err}");
        assert!(err.contains("labrun::exec::"), "{fault}: {err}");
        let out = String::from_utf8_lossy(&o.stdout);
        let dir = out
            .lines()
            .find_map(|l| l.strip_prefix("run folder: "))
            .unwrap_or_else(|| panic!("{fault}: {out}"));
        let j = journal::read(&Path::new(dir).join("journal.jsonl"))
            .unwrap()
            .values();
        let stop = j.last().unwrap();
        assert_eq!(stop["ev"], "stop", "{fault}");
        assert_eq!(stop["ledger"].as_array().unwrap().len(), 2, "{fault}");
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(["protocols/minimal.proto", "--fault", "gremlins"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a fault"));
    let _ = std::fs::remove_dir_all(runs);
}

#[test]
fn sigint_stops_a_run_safely_with_exit_130_and_a_closed_journal() {
    let runs = scratch("sigint");
    let child = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(["protocols/minimal.proto", "--realtime", "--runs"])
        .arg(&runs)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupt once the run is under way (its journal has a step in it).
    let started = (0..400).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(25));
        std::fs::read_dir(&runs)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| e.ok())
            .and_then(|e| std::fs::read_to_string(e.path().join("journal.jsonl")).ok())
            .is_some_and(|j| j.contains("\"ev\":\"step\""))
    });
    assert!(started, "the run never started");
    common::interrupt(&child);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("labrun::exec::interrupted"), "{err}");
    let dir = std::fs::read_dir(&runs)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    // The message says how to carry on, with the real run folder.
    let resume = format!("labrun resume {}", dir.display());
    assert!(
        err.lines()
            .any(|l| l.contains("stopped safely") && l.ends_with(&resume)),
        "{resume}: {err}"
    );
    let j = journal::read(&dir.join("journal.jsonl")).unwrap().values();
    let stop = j.last().unwrap();
    assert_eq!(stop["ev"], "stop");
    assert_eq!(stop["code"], "labrun::exec::interrupted");
    assert_eq!(stop["ledger"].as_array().unwrap().len(), 2);
    let safe: Vec<&str> = j
        .iter()
        .filter(|r| r["ev"] == "ack" && r["step"] == "safe_stop")
        .filter_map(|r| r["gcode"].as_str())
        .collect();
    assert!(safe.contains(&"M42 P0 S0"), "{safe:?}");
    let _ = std::fs::remove_dir_all(runs);
}
