//! The journal as `resume` and `status` read it back: every bad journal in
//! `tests/bad_journals/` is refused with the code its name starts with
//! (`<check>__<what>.jsonl` is `labrun::journal::<check>`), and its diagnostic is
//! snapshot-tested, plain at 80 columns; `ok__*.jsonl` must be read. Then the same through
//! `labrun resume` and `labrun status` on a real run folder: a refused journal, a read-only
//! folder and a journal from another protocol leave the folder as it was; a last line a crash
//! cut short is left out, and cut off before the resume appends.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::path::{Path, PathBuf};

use labrun::driver::compile_file;
use labrun::exec::journal::{self, Record};
use labrun::exec::{Replay, ResumeError};

fn minimal() -> labrun::driver::Compiled {
    compile_file(&common::root().join("protocols/minimal.proto"), None).unwrap()
}

fn fixtures() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(common::root().join("tests/bad_journals"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .collect();
    v.sort();
    assert!(v.len() >= 10, "{v:?}");
    v
}

/// The journal read and replayed against the minimal protocol's plan, as `resume` does.
fn check(name: &str, bytes: &[u8]) -> Result<(journal::Read, Replay), journal::JournalError> {
    let c = minimal();
    let read = journal::parse(name, bytes)?;
    match Replay::from_journal(&c.plan, &c.machine, &read) {
        Ok(r) => Ok((read, r)),
        Err(ResumeError::Record(e)) => Err(*e),
        Err(e) => panic!("{name}: refused without a journal diagnostic: {e}"),
    }
}

#[test]
fn every_bad_journal_is_refused_with_its_code_at_its_line() {
    for path in fixtures() {
        let file = path.file_name().unwrap().to_string_lossy().into_owned();
        let stem = file.trim_end_matches(".jsonl");
        let (want, _) = stem.split_once("__").expect("<check>__<what>.jsonl");
        let bytes = std::fs::read(&path).unwrap();
        let name = format!("bad_journals/{file}");
        match (want, check(&name, &bytes)) {
            ("ok", Ok((read, _))) => assert!(read.torn.is_some(), "{file}"),
            ("ok", Err(e)) => panic!("{file}: {}", e.render(common::SNAPSHOT_STYLE)),
            (_, Ok(_)) => panic!("{file} was accepted"),
            (want, Err(e)) => {
                let rendered = e.render(common::SNAPSHOT_STYLE);
                assert_eq!(
                    e.code_name(),
                    format!("labrun::journal::{want}"),
                    "{rendered}"
                );
                assert!(rendered.contains(&name), "names the journal: {rendered}");
                assert!(
                    rendered.lines().all(|l| l.chars().count() <= 200),
                    "bounded: {rendered}"
                );
                insta::assert_snapshot!(format!("bad_journal__{stem}"), rendered);
            }
        }
    }
}

#[test]
fn the_diagnostic_points_at_the_bad_line() {
    let path = common::root().join("tests/bad_journals/bad_record__missing_field.jsonl");
    let text = std::fs::read_to_string(&path).unwrap();
    let line = text
        .lines()
        .position(|l| l.contains("\"ack\"") && !l.contains("gcode"))
        .unwrap()
        + 1;
    let e = check("j", text.as_bytes()).unwrap_err();
    let rendered = e.render(common::SNAPSHOT_STYLE);
    assert!(
        rendered.contains(&format!("line {line} of the journal")),
        "{rendered}"
    );
    assert!(rendered.contains(&format!("[j:{line}:")), "{rendered}");
    assert!(rendered.contains("missing field `gcode`"), "{rendered}");
}

#[test]
fn what_the_journal_writes_it_reads_back_the_same() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = finished_run(tmp.path(), "protocols/balance_demo.proto");
    let text = std::fs::read_to_string(dir.join("journal.jsonl")).unwrap();
    let read = journal::read(&dir.join("journal.jsonl")).unwrap();
    assert_eq!(read.lines.len(), text.lines().count());
    assert!(read.torn.is_none());
    assert_eq!(read.run.format, journal::FORMAT);
    // Every record is written back as it was: nothing read is lost or defaulted.
    for (l, original) in read.lines.iter().zip(text.lines()) {
        let again = serde_json::to_value(&l.record).unwrap();
        let was: serde_json::Value = serde_json::from_str(original).unwrap();
        assert_eq!(again, was, "line {}", l.no);
    }
    // The operator steps say what was asked and who answered.
    let ops: Vec<_> = read
        .lines
        .iter()
        .filter_map(|l| match &l.record {
            Record::Operator {
                kind, message, by, ..
            } => Some((kind.clone(), message.clone(), *by)),
            _ => None,
        })
        .collect();
    assert_eq!(ops.len(), 3, "{ops:?}");
    assert_eq!(ops[0].0, "pause");
    assert!(ops[0].1.starts_with("Fill an empty tube"), "{ops:?}");
    assert!(ops.iter().all(|o| o.2 == labrun::exec::Answerer::Auto));
}

fn finished_run(tmp: &Path, protocol: &str) -> PathBuf {
    let runs = tmp.join("runs");
    let (code, _, err) =
        common::labrun_in(&[protocol.as_ref(), "--runs".as_ref(), runs.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    common::run_dir(&runs).expect("the run has a folder")
}

/// A run of the minimal protocol stopped by a refused line before its first load, with no
/// tube in the gripper.
fn stopped_run(tmp: &Path) -> PathBuf {
    let runs = tmp.join("runs");
    let (code, _, err) = common::labrun_in(&[
        "protocols/minimal.proto".as_ref(),
        "--fault".as_ref(),
        "firmware-error@15".as_ref(),
        "--runs".as_ref(),
        runs.as_os_str(),
    ]);
    assert_eq!(code, 3, "{err}");
    common::run_dir(&runs).expect("the run has a folder")
}

/// Every file of a run folder, for checking that a refusal changed nothing.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = Vec::new();
    for e in walk(dir) {
        let bytes = std::fs::read(&e).unwrap();
        v.push((e, bytes));
    }
    v.sort();
    v
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn a_refused_resume_changes_nothing_in_the_run_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = stopped_run(tmp.path());
    let journal = dir.join("journal.jsonl");
    let good = std::fs::read_to_string(&journal).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let mut cases: Vec<(&str, String)> = Vec::new();
    // A torn line in the middle.
    let mut torn = lines.clone();
    let half = &lines[5][..lines[5].len() / 2];
    torn[5] = half;
    cases.push(("labrun::journal::torn", torn.join("\n") + "\n"));
    // No format: a journal from before the format was recorded.
    cases.push((
        "labrun::journal::version",
        good.replacen("\"format\":1,", "", 1),
    ));
    // From another protocol.
    cases.push((
        "labrun::journal::other_protocol",
        good.replacen(
            "\"protocol\":\"minimal spin\"",
            "\"protocol\":\"dna extraction\"",
            1,
        ),
    ));
    for (code, text) in cases {
        std::fs::write(&journal, &text).unwrap();
        let before = snapshot(&dir);
        for cmd in ["resume", "status"] {
            let (exit, out, err) = common::labrun_in(&[cmd.as_ref(), dir.as_os_str()]);
            assert_eq!(exit, 1, "{cmd} {code}: {out}{err}");
            assert!(err.contains(code), "{cmd} {code}: {err}");
            assert_eq!(
                snapshot(&dir),
                before,
                "{cmd} {code} changed the run folder"
            );
        }
    }
    // A read-only run folder: refused before anything is sent or written.
    std::fs::write(&journal, &good).unwrap();
    let mut perm = std::fs::metadata(&journal).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&journal, perm).unwrap();
    let before = snapshot(&dir);
    let (exit, out, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
    assert_eq!(exit, 1, "{out}{err}");
    assert!(err.contains("labrun::journal::read_only"), "{err}");
    assert!(!err.contains("resuming"), "{err}");
    assert_eq!(snapshot(&dir), before);
    // `status` only reads: a read-only folder is fine.
    let (exit, _, err) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
    assert_eq!(exit, 0, "{err}");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&journal, std::fs::Permissions::from_mode(0o644)).unwrap();
}

#[test]
fn a_last_line_cut_short_by_a_crash_is_left_out_and_cut_off_before_the_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = stopped_run(tmp.path());
    let journal = dir.join("journal.jsonl");
    let good = std::fs::read_to_string(&journal).unwrap();
    let whole = good.lines().count();
    std::fs::write(&journal, format!("{good}{{\"ev\":\"sent\",\"step\":4,\"gc")).unwrap();
    let (exit, out, _) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
    assert_eq!(exit, 0);
    assert!(
        out.contains(&format!("last line (line {}", whole + 1)),
        "{out}"
    );
    let (exit, out, err) = common::labrun_in(&["resume".as_ref(), dir.as_os_str()]);
    assert_eq!(exit, 0, "{out}{err}");
    let after = std::fs::read_to_string(&journal).unwrap();
    assert!(after.starts_with(&good), "the whole lines are kept");
    assert!(!after.contains("\"gc{"), "the torn bytes are gone");
    let read = journal::read(&journal).unwrap();
    assert!(read.torn.is_none());
    assert!(matches!(
        read.lines.last().unwrap().record,
        Record::End { .. }
    ));
}

#[test]
fn status_counts_from_1_in_text_and_json_and_ends_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = stopped_run(tmp.path());
    let (exit, text, err) = common::labrun_in(&["status".as_ref(), dir.as_os_str()]);
    assert_eq!(exit, 0, "{err}");
    let (_, json, _) = common::labrun_in(&["status".as_ref(), dir.as_os_str(), "--json".as_ref()]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let (step, line) = (&v["resume"]["step"], &v["resume"]["line"]);
    assert!(
        step.as_u64().unwrap() >= 1 && line.as_u64().unwrap() >= 1,
        "{json}"
    );
    let said = format!(
        "at step {step} of {}, from its G-code line {line},",
        v["steps"]
    );
    assert!(text.contains(&said), "{said}\n{text}");
    assert!(
        text.contains(&format!("step {} of {}", v["next_step"], v["steps"])),
        "{text}"
    );
    let last = text.lines().last().unwrap();
    assert!(
        !last.trim_end().ends_with(':'),
        "a dangling last line: {text}"
    );
}
