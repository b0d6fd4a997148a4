//! The binary: exit codes, bad input of every kind, output files, plain diagnostics.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::labrun;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A scratch directory of this test's own.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labrun-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

#[test]
fn valid_protocols_check_clean() {
    let o = labrun(&[
        "check",
        "protocols/dna_extraction.proto",
        "protocols/dna_extraction.yaml",
        "protocols/minimal.proto",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| l.starts_with("ok: "))
            .count(),
        3
    );
    // Each spins, and is told what the bench cannot see of a spin.
    assert_eq!(
        String::from_utf8_lossy(&o.stdout)
            .matches("is not noticed")
            .count(),
        3
    );
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(labrun(&[]).status.code(), Some(2));
    assert_eq!(
        labrun(&["--no-such-flag", "x.proto"]).status.code(),
        Some(2)
    );
    assert_eq!(labrun(&["check"]).status.code(), Some(2));
    assert_eq!(
        labrun(&["protocols/minimal.proto", "--rotor-angle", "north"])
            .status
            .code(),
        Some(2)
    );
    assert_eq!(labrun(&["--help"]).status.code(), Some(0));
}

#[test]
fn dry_run_and_gcode_agree_and_take_the_rotor_angle() {
    let a = labrun(&["protocols/minimal.proto", "--dry-run"]);
    let b = labrun(&["gcode", "protocols/minimal.proto"]);
    assert_eq!(a.status.code(), Some(0), "{}", stderr(&a));
    assert_eq!(a.stdout, b.stdout);
    let turned = labrun(&["gcode", "protocols/minimal.proto", "--rotor-angle", "-90"]);
    assert_eq!(turned.status.code(), Some(0));
    assert_ne!(
        turned.stdout, b.stdout,
        "the rotor angle moves the bucket targets"
    );
    // Bucket 1 at -90° on the benchtop rotor (centre 150,150, radius 40) is at (150, 110).
    assert!(String::from_utf8_lossy(&turned.stdout).contains("G1 X150 Y110 F9000 ; over bucket 1"));
}

#[test]
fn output_file_is_written_whole() {
    let dir = scratch("out");
    let out = dir.join("dna.gcode");
    let o = labrun(&[
        "gcode",
        "protocols/dna_extraction.proto",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("; labrun"));
    assert!(text.trim_end().ends_with("centrifuge off"));
    assert!(!dir.join("dna.gcode.tmp").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn plan_json_is_json() {
    let o = labrun(&["plan", "protocols/dna_extraction.proto", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["protocol"], "DNA extraction, spin column");
    let steps = v["steps"].as_array().unwrap();
    assert!(steps.iter().any(|s| s["added"] == "rotor_moved_by_spin"));
    assert!(steps.iter().all(|s| s["line"].as_u64().unwrap() > 0));
}

#[test]
fn errors_exit_1_with_plain_coded_diagnostics() {
    let o = labrun(&["check", "protocols/invalid/unbalanced.proto"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("labrun::plan::unbalanced"), "{e}");
    assert!(!e.contains('\u{1b}'), "NO_COLOR output has no escapes");
}

#[test]
fn missing_files_and_machines_are_diagnosed() {
    let o = labrun(&["check", "no/such/file.proto"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("labrun::input::read"));
    let o = labrun(&[
        "check",
        "protocols/minimal.proto",
        "--machine",
        "no_such_machine",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("labrun::machine::unknown"));
    let o = labrun(&["check", "protocols"]);
    assert_eq!(o.status.code(), Some(1), "a directory is not a protocol");
}

#[test]
fn the_six_bucket_machine_can_be_chosen_on_the_command_line() {
    let o = labrun(&[
        "plan",
        "protocols/minimal.proto",
        "--machine",
        "examples/machines/six_bucket.yaml",
    ]);
    // Buckets 1 and 2 are adjacent on six: the spin is unbalanced there.
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("labrun::plan::unbalanced"));
    // Built in by its name, it is the same machine as its file.
    let by_name = labrun(&["plan", "protocols/minimal.proto", "--machine", "six_bucket"]);
    assert_eq!(by_name.status.code(), Some(1), "{}", stderr(&by_name));
    assert_eq!(stderr(&by_name), stderr(&o));
    let by_name = labrun(&[
        "plan",
        "protocols/balance_demo.proto",
        "--machine",
        "six_bucket",
    ]);
    let by_file = labrun(&[
        "plan",
        "protocols/balance_demo.proto",
        "--machine",
        "examples/machines/six_bucket.yaml",
    ]);
    assert_eq!(by_name.stdout, by_file.stdout);
    assert_eq!(by_name.status.code(), by_file.status.code());
}

#[test]
fn a_misspelt_subcommand_is_named_with_what_was_meant() {
    let o = labrun(&["chek", "protocols/minimal.proto"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o)
            .contains("`chek` is neither a subcommand nor a protocol file: did you mean `check`?"),
        "{}",
        stderr(&o)
    );
    // Asked for the machines, it names the built-in ones.
    let o = labrun(&["machines"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("benchtop, six_bucket"),
        "{}",
        stderr(&o)
    );
    // A word like no subcommand lists them all; a file that is not there is still a file.
    let o = labrun(&["frobnicate"]);
    assert!(stderr(&o).contains("check, plan, gcode"), "{}", stderr(&o));
    let o = labrun(&["no/such.proto"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("labrun::input::read"), "{}", stderr(&o));
}

#[test]
fn every_argument_says_what_it_is_and_machine_help_fits_its_command() {
    let help = |args: &[&str]| String::from_utf8_lossy(&labrun(args).stdout).into_owned();
    for cmd in ["check", "plan", "gcode"] {
        let h = help(&[cmd, "--help"]);
        let file = h
            .lines()
            .find(|l| l.trim_start().starts_with("<FILE"))
            .unwrap_or("");
        assert!(file.to_lowercase().contains("protocol file"), "{cmd}: {h}");
        assert!(
            h.contains("instead of the one the protocol names"),
            "{cmd}: {h}"
        );
    }
    for cmd in [
        &["render"][..],
        &["detect"],
        &["eval"],
        &["trials"],
        &["serve"],
    ] {
        let h = help(&[cmd, &["--help"]].concat());
        assert!(
            !h.contains("protocol names"),
            "{cmd:?} takes no protocol: {h}"
        );
        assert!(h.contains("benchtop when not given"), "{cmd:?}: {h}");
    }
    let h = help(&["calibrate", "vision", "--help"]);
    assert!(h.contains("to update in place"), "{h}");
    let h = help(&["render", "--help"]);
    assert!(
        h.contains("--seed <SEED>  The seed") || h.contains("The seed every scene"),
        "{h}"
    );
    assert!(h.contains("How many frames"), "{h}");
    let h = help(&["eval", "--help"]);
    assert!(h.contains("One JSON report per set"), "{h}");
}

/// Bad input of every kind: a diagnostic and exit 1, never a panic, a hang or a crash.
#[test]
fn hostile_files_get_diagnostics() {
    let dir = scratch("hostile");
    let mut nested = String::from("protocol \"deep\" {\n step \"s\" {\n");
    nested.push_str(&"repeat 2 {\n".repeat(10_000));
    nested.push_str(&"}\n".repeat(10_002));
    nested.push('}');
    let big = "# padding\n".repeat(1_100_000);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty.proto", vec![], "labrun::syntax::parse"),
        ("binary.proto", (0u8..=255).cycle().take(4096).collect(), "labrun::syntax::"),
        ("latin1.proto", b"protocol \"caf\xe9\" { }".to_vec(), "labrun::syntax::encoding"),
        ("big.proto", big.into_bytes(), "labrun::syntax::too_large"),
        ("nested.proto", nested.into_bytes(), "labrun::syntax::too_deep"),
        (
            "billion.proto",
            b"protocol \"p\" { tube a 1 mL at rack.A1\n step \"s\" { repeat 1000000000 { detect } } }".to_vec(),
            "labrun::plan::too_large",
        ),
        ("huge_count.proto", b"protocol \"p\" { step \"s\" { repeat 99999999999999999999999 { detect } } }".to_vec(), "labrun::syntax::number"),
        ("yaml_bomb.yaml", b"a: &a [1,2]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: [*c,*c,*c,*c,*c,*c,*c,*c,*c]\n".to_vec(), "labrun::syntax::"),
        ("deep.yaml", format!("{}{}", "[".repeat(10_000), "]".repeat(10_000)).into_bytes(), "labrun::syntax::too_deep"),
    ];
    for (name, bytes, code) in cases {
        let path = write(&dir, name, &bytes);
        let o = labrun(&["check", &path]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {e}");
        assert!(e.contains(code), "{name}: expected {code} in\n{e}");
        assert!(!e.contains("panicked"), "{name} panicked: {e}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_main_job_runs_on_the_simulated_bench() {
    let runs = scratch("runs");
    let runs_arg = runs.to_string_lossy().into_owned();
    let o = labrun(&[
        "protocols/minimal.proto",
        "--seed",
        "3",
        "--runs",
        &runs_arg,
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{}\n{out}", stderr(&o));
    assert!(out.contains("ran 13 steps"), "{out}");
    assert!(
        out.contains("sample       rack.A1") && out.contains("balance      rack.A2"),
        "{out}"
    );
    assert!(out.contains("vision: "), "{out}");
    // One run folder, named for the time and the protocol, with the journal and the frames.
    let dirs: Vec<_> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    let name = dirs[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.ends_with("Z-minimal"), "{name}");
    let journal = labrun::exec::journal::read(&dirs[0].join("journal.jsonl"))
        .unwrap()
        .values();
    assert_eq!(journal[0]["ev"], "run");
    let end = journal.last().unwrap();
    assert_eq!(end["ev"], "end", "{end}");
    assert_eq!(end["ledger"][0]["tube"], "sample");
    assert_eq!(end["ledger"][0]["at"], "rack.A1");
    // Every line sent was acknowledged, in order.
    let sent: Vec<_> = journal.iter().filter(|r| r["ev"] == "sent").collect();
    let acked: Vec<_> = journal.iter().filter(|r| r["ev"] == "ack").collect();
    assert_eq!(sent.len(), acked.len());
    assert!(sent
        .iter()
        .zip(&acked)
        .all(|(s, a)| s["gcode"] == a["gcode"]));
    // Every frame vision read is there, annotated.
    let frames: Vec<_> = journal.iter().filter(|r| r["ev"] == "detect").collect();
    assert!(frames.len() >= 3, "{}", frames.len());
    for f in frames {
        let p = dirs[0].join(f["frame"].as_str().unwrap());
        assert!(
            std::fs::metadata(&p).unwrap().len() > 10_000,
            "{}",
            p.display()
        );
    }
    let _ = std::fs::remove_dir_all(runs);
}

#[test]
fn plan_shows_a_run_time_estimate() {
    let o = labrun(&["plan", "protocols/dna_extraction.proto"]);
    assert_eq!(o.status.code(), Some(0));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("estimated machine time: "), "{out}");
    assert!(
        out.lines()
            .any(|l| l.trim_start().starts_with("spin") && l.contains(" 7 ×")),
        "{out}"
    );
}

#[test]
fn send_refuses_a_file_the_motion_guard_refuses_before_opening_the_port() {
    let dir = scratch("send-guard");
    // Homed and parked, then the centrifuge on and a move straight over the rotor.
    let hostile = write(
        &dir,
        "over_the_rotor.gcode",
        b"G21\nG90\nG28\nG1 Z160 F3000\nG1 X280 Y20 F9000\nset global.labrun_off_at = state.upTime + 40\nM42 P0 S1\nG1 X150 Y150 ; over the rotor\n",
    );
    // The port does not exist: a file that got as far as opening it would exit 3.
    let o = labrun(&["send", &hostile, "--port", "/dev/labrun-none"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("labrun::guard::keep_out"), "{err}");
    assert!(err.contains("over_the_rotor.gcode:8:"), "{err}");
    assert!(!err.contains("cannot open serial port"), "{err}");
    // A spin no stop could cut (one 30 s dwell), and one the board could not end alone (no
    // deadline armed for its own off).
    for (name, text, code, line) in [
        (
            "one_dwell.gcode",
            "G28\nG1 Z160\nG1 X280 Y20\nset global.labrun_off_at = state.upTime + 40\nM42 P0 S1\nG4 S30\nM42 P0 S0\n",
            "labrun::guard::long_dwell",
            6,
        ),
        (
            "no_deadline.gcode",
            "G28\nG1 Z160\nG1 X280 Y20\nM42 P0 S1\nG4 S2\nM42 P0 S0\n",
            "labrun::guard::off_deadline",
            4,
        ),
    ] {
        let f = write(&dir, name, text.as_bytes());
        let o = labrun(&["send", &f, "--port", "/dev/labrun-none"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert!(err.contains(code), "{name}: {err}");
        assert!(err.contains(&format!("{name}:{line}:")), "{name}: {err}");
    }
    // Beyond a soft limit of the machine chosen: 350 is inside six_bucket's X, not benchtop's.
    let far = write(&dir, "far.gcode", b"G90\nG28\nG1 X350 Y20\n");
    let o = labrun(&["send", &far, "--port", "/dev/labrun-none"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("labrun::guard::soft_limit"));
    let o = labrun(&[
        "send",
        &far,
        "--port",
        "/dev/labrun-none",
        "--machine",
        "examples/machines/six_bucket.yaml",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    // A machine that does not exist is an input error too.
    let o = labrun(&[
        "send",
        &far,
        "--port",
        "/dev/labrun-none",
        "--machine",
        "nope",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("labrun::machine::unknown"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `labrun ARGS` with `stdin` as its standard input.
fn labrun_with_stdin(args: &[&str], stdin: &[u8]) -> Output {
    use std::io::Write;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    input.write_all(stdin).unwrap();
    drop(input);
    child.wait_with_output().unwrap()
}

/// `protocols/balance_demo.proto` with `--operator terminal`, `stdin` typed at it, its runs
/// in a fresh scratch folder `name`: the output and the folder.
fn balance_demo_at_the_terminal(name: &str, stdin: &[u8]) -> (Output, PathBuf) {
    let runs = scratch(name);
    let _ = std::fs::remove_dir_all(&runs);
    let runs_arg = runs.display().to_string();
    let o = labrun_with_stdin(
        &[
            "protocols/balance_demo.proto",
            "--operator",
            "terminal",
            "--runs",
            &runs_arg,
        ],
        stdin,
    );
    (o, runs)
}

/// The operator records of the one run folder under `runs`: (kind, message, who answered).
fn operator_records(runs: &Path) -> Vec<(String, String, String)> {
    let dir = common::run_dir(runs).expect("the run has a folder");
    labrun::exec::journal::read(&dir.join("journal.jsonl"))
        .unwrap()
        .values()
        .into_iter()
        .filter(|r| r["ev"] == "operator")
        .map(|r| {
            let s = |k: &str| r[k].as_str().unwrap_or_default().to_owned();
            (s("kind"), s("message"), s("by"))
        })
        .collect()
}

#[test]
fn the_operator_is_chosen_and_says_who_answered() {
    // Not a terminal: the simulated operator answers, and says so.
    let runs = scratch("operator-auto");
    let _ = std::fs::remove_dir_all(&runs);
    let runs_arg = runs.display().to_string();
    let o = labrun_with_stdin(&["protocols/balance_demo.proto", "--runs", &runs_arg], b"");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("operator: Fill an empty tube with 450 uL water and put it in rack.D6. (answered by the simulated operator, --operator auto)"),
        "{err}"
    );
    let ops = operator_records(&runs);
    assert_eq!(ops.len(), 3, "{ops:?}");
    assert_eq!(ops[0].0, "pause");
    assert!(ops[0].1.starts_with("Fill an empty tube"), "{ops:?}");
    assert!(ops.iter().all(|o| o.2 == "auto"), "{ops:?}");
    let _ = std::fs::remove_dir_all(&runs);

    // A person presses Enter at each of the three operator steps.
    let (o, runs) = balance_demo_at_the_terminal("operator-terminal", b"\n\n\n");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(
        err.matches("press Enter when it is done").count(),
        3,
        "{err}"
    );
    let ops = operator_records(&runs);
    assert!(
        ops.len() == 3 && ops.iter().all(|o| o.2 == "terminal"),
        "{ops:?}"
    );
    let _ = std::fs::remove_dir_all(&runs);

    // Standard input ends before the second step is confirmed: a clear error, no hang, and
    // the run stops safely with a journal that says why.
    let start = std::time::Instant::now();
    let (o, runs) = balance_demo_at_the_terminal("operator-eof", b"\n");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(start.elapsed() < std::time::Duration::from_secs(60));
    assert!(err.contains("labrun::exec::operator"), "{err}");
    assert!(err.contains("standard input ended (EOF)"), "{err}");
    assert_eq!(operator_records(&runs).len(), 1);
    let _ = std::fs::remove_dir_all(&runs);

    // On a real bench nobody may leave the operator steps to the simulated operator.
    let o = labrun(&[
        "protocols/minimal.proto",
        "--port",
        "/nonexistent/tty",
        "--camera",
        "/dev/video99",
        "--operator",
        "auto",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("a person must answer"),
        "{}",
        stderr(&o)
    );

    // And --help says what the choice is.
    let help = String::from_utf8_lossy(&labrun(&["--help"]).stdout).into_owned();
    assert!(
        help.contains("--operator <WHO>") && help.contains("terminal"),
        "{help}"
    );
}

/// The grammar README's first protocol and the plan it shows for it: the plan is what
/// `labrun plan` prints for that protocol today (up to the estimate, which the README
/// leaves out), so the document cannot drift from the planner again.
#[test]
fn the_grammar_readmes_example_plan_is_the_planners() {
    let readme = std::fs::read_to_string(common::root().join("grammar/README.md")).unwrap();
    let block = |after: &str, fence: &str| -> String {
        let at = readme.find(after).expect(after);
        let start = at + readme[at..].find(fence).expect(fence) + fence.len();
        let end = start + readme[start..].find("```").expect("the block's end");
        readme[start..end].trim_start_matches('\n').to_owned()
    };
    let protocol = block("## A first protocol", "```proto");
    let shown = block("The first protocol above becomes this plan", "```text");
    let dir = scratch("readme-plan");
    let file = write(&dir, "first.proto", protocol.as_bytes());
    let o = labrun(&["plan", &file]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let planned = out
        .split("estimated machine time")
        .next()
        .unwrap_or_default();
    assert_eq!(
        shown, planned,
        "grammar/README.md's example plan is out of date"
    );
}
