//! `labrun resume RUNDIR` (carry on an interrupted run) and `labrun status RUNDIR` (where
//! every tube is, as the journal says).

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::{json, Value};

use super::link::{on_board, Board};
use super::{EXIT_INPUT, EXIT_OK};
use crate::exec::journal::Backend;
use crate::exec::resume::{Centrifuge, Ending};
use crate::exec::{journal, Journal, Replay, ResumeError, Start, Where};
use crate::runfolder::{self, torn_note, FolderError, RunFolder};

#[derive(Args, Debug)]
pub(crate) struct ResumeArgs {
    /// The run folder (`runs/<time>-<protocol>/`).
    dir: PathBuf,
    /// The board and camera the run used, when not given.
    #[command(flatten)]
    board: super::BoardArgs,
    /// Who answers the operator steps (see `labrun --help`).
    #[arg(long, value_enum, value_name = "WHO")]
    operator: Option<super::OperatorArg>,
    /// Settle where a tube in doubt is, having looked at the bench: `TUBE=PLACE`, with PLACE
    /// where its move came from or where it was going, as `labrun status` prints them
    /// (`rack.A1`, `bucket 1`). The journal records it; the resume's detect checks the
    /// buckets.
    #[arg(long, value_name = "TUBE=PLACE")]
    tube: Vec<String>,
}

#[derive(Args, Debug)]
pub(crate) struct StatusArgs {
    /// The run folder (`runs/<time>-<protocol>/`).
    dir: PathBuf,
    /// Print the status as JSON.
    #[arg(long)]
    json: bool,
}

fn refuse(e: ResumeError) -> u8 {
    match e {
        ResumeError::Record(j) => eprint!("{}", j.render(super::style())),
        e => eprintln!("{:?}", miette::Report::new(e)),
    }
    EXIT_INPUT
}

/// The run folder read back ([`runfolder::load`]), or the exit code once what refused it
/// is printed.
fn load(dir: &Path) -> Result<RunFolder, u8> {
    match runfolder::load(dir) {
        Ok(f) => {
            super::report(&f.compiled.warnings);
            Ok(f)
        }
        Err(FolderError::Resume(e)) => Err(refuse(e)),
        Err(FolderError::Protocol(d)) => {
            super::report(&d);
            Err(EXIT_INPUT)
        }
    }
}

pub(crate) fn resume(a: ResumeArgs) -> u8 {
    let RunFolder {
        compiled: c,
        mut replay,
        journal: read,
    } = match load(&a.dir) {
        Ok(l) => l,
        Err(code) => return code,
    };
    if replay.ending == Ending::Finished && a.tube.is_empty() {
        eprintln!("labrun: {}", ResumeError::Finished);
        print_tubes(&replay);
        return EXIT_OK;
    }
    if replay.ending == Ending::Finished {
        return refuse(ResumeError::Finished);
    }
    // What the operator settled, checked against the journal before anything changes.
    let mut settled = Vec::with_capacity(a.tube.len());
    for said in &a.tube {
        match replay.settle(said) {
            Ok((tube, at)) => settled.push((tube, at, said)),
            Err(e) => return refuse(e),
        }
    }
    // Nothing is sent, and nothing in the folder changes, unless the resume can be
    // journalled.
    if let Err(e) = journal::writable(&a.dir) {
        return refuse_folder(e);
    }
    if let Some(n) = torn_note(&read) {
        eprintln!("labrun: {n}; it is cut off before the resume appends");
    }
    let mut journal = match Journal::open(&a.dir, read.whole_len()) {
        Ok(j) => j,
        Err(e) => return refuse_folder(e),
    };
    let t = read.lines.last().map_or(0.0, |l| l.record.t());
    for (tube, at, said) in &settled {
        if let Err(e) = journal.settled(tube, at, said, "the command line (resume --tube)", t) {
            return refuse_folder(e);
        }
        eprintln!("labrun: settled: `{tube}` is at {at}, as the command line says; the journal records it");
    }
    let run = &replay.run;
    let (recorded_camera, operator) = match &run.backend {
        Backend::Serial { camera, .. } | Backend::Http { camera, .. } => {
            (Some(camera.clone()), a.operator)
        }
        Backend::Sim { .. } => (None, a.operator),
    };
    let (port, duet) = match (&a.board.port, &a.board.duet) {
        (None, None) => match &run.backend {
            Backend::Serial { port, .. } => (Some(port.clone()), None),
            Backend::Http { duet, .. } => (None, Some(duet.clone())),
            Backend::Sim { .. } => {
                return super::simulate::resume_here(&c, &replay, journal, operator)
            }
        },
        _ => (a.board.port.clone(), a.board.duet.clone()),
    };
    let board = match (&port, &duet) {
        (Some(p), _) => Board::Port(p),
        (None, Some(u)) => Board::Duet(u),
        (None, None) => return refuse(ResumeError::NoBench),
    };
    let camera = a
        .board
        .camera
        .clone()
        .or(recorded_camera)
        .unwrap_or_else(|| "sim".into());
    eprintln!("labrun: resuming {}", a.dir.display());
    on_board(
        &c,
        board,
        &camera,
        journal,
        Start::Resume(&replay),
        operator,
    )
}

fn refuse_folder(e: std::io::Error) -> u8 {
    let e = journal::JournalError::ReadOnly { why: e.to_string() };
    eprint!("{}", e.render(super::style()));
    EXIT_INPUT
}

pub(crate) fn status(a: StatusArgs) -> u8 {
    let RunFolder {
        compiled: c,
        replay: r,
        journal: read,
    } = match load(&a.dir) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let steps = c.plan.steps.len();
    let step = c.plan.steps.get(r.next);
    let state = match &r.ending {
        Ending::Finished => "finished".to_owned(),
        Ending::Stopped { code, error } => format!(
            "stopped safely: {error}{}",
            code.as_ref().map_or(String::new(), |c| format!(" ({c})"))
        ),
        Ending::CutOff => "cut off (the process was killed, or the power went)".to_owned(),
    };
    let torn = torn_note(&read);
    // What a resume would do, if the board kept its state.
    let plan = crate::exec::Resume::decide(&r, &c.plan, &c.machine, true);
    if a.json {
        // Steps and lines count from 1, as in the text and in the journal.
        let v = json!({
            "protocol": c.plan.protocol,
            "steps": steps,
            "ending": r.ending,
            "next_step": (r.next < steps).then_some(r.next + 1),
            "started": r.started,
            "lines_acknowledged": r.acked,
            "in_flight": r.in_flight,
            "centrifuge": r.centrifuge,
            "rotor_deg": r.rotor_deg,
            "resumes": r.resumes,
            "torn_last_line": torn,
            "tubes": tubes_json(&r),
            "resume": match &plan {
                Ok(p) => json!(p),
                Err(e) => json!({"refused": e.to_string(), "code": miette::Diagnostic::code(e).map(|c| c.to_string())}),
            },
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return EXIT_OK;
    }
    println!("run: {} ({})", a.dir.display(), c.plan.protocol);
    println!("state: {state}");
    if let Some(t) = &torn {
        println!("journal: {t}");
    }
    if r.ending != Ending::Finished {
        match step {
            Some(s) if r.started => println!(
                "at: step {} of {steps}, {} (protocol line {}): {} of its G-code lines acknowledged{}",
                r.next + 1,
                s.action,
                s.line,
                r.acked,
                r.in_flight.as_ref().map_or(String::new(), |l| format!(
                    ", `{l}` sent and not acknowledged"
                ))
            ),
            Some(s) => println!(
                "next: step {} of {steps}, {} (protocol line {})",
                r.next + 1,
                s.action,
                s.line
            ),
            None => println!("every step finished; the footer was not sent"),
        }
        println!(
            "centrifuge: {}",
            match r.centrifuge {
                Centrifuge::Off => "off",
                Centrifuge::MaybeOn => "may still be on",
                Centrifuge::Coasting => "switched off, may still be coasting",
            }
        );
        if r.centrifuge == Centrifuge::MaybeOn {
            println!(
                "  on for at least {:.1} s of its spin (the slices the board acknowledged), at most one slice more",
                r.spun_s
            );
        }
    }
    if r.resumes > 0 {
        println!("resumed: {} time(s)", r.resumes);
    }
    print_tubes(&r);
    if r.ending != Ending::Finished {
        match plan {
            Ok(p) if p.step >= steps => println!(
                "resume: `labrun resume {}` sends the footer and closes the run",
                a.dir.display()
            ),
            Ok(p) => {
                println!(
                    "resume: `labrun resume {}` carries on at step {} of {steps}, from its G-code line {}, if the board is still homed (if not, it homes first)",
                    a.dir.display(),
                    p.step + 1,
                    p.line + 1,
                );
                if !p.notes.is_empty() {
                    println!("resume does first:");
                    for n in &p.notes {
                        println!("  - {n}");
                    }
                }
            }
            Err(e) => println!("resume: `labrun resume` would refuse: {e}"),
        }
    }
    EXIT_OK
}

fn print_tubes(r: &Replay) {
    println!("tubes:");
    for e in r.ledger.entries() {
        let doubt = r.doubts.iter().find(|(t, _)| *t == e.tube);
        match doubt {
            Some((_, d)) => println!("  {:12} {} (in doubt: {d})", e.tube, e.at),
            None => println!("  {:12} {}", e.tube, e.at),
        }
    }
}

fn tubes_json(r: &Replay) -> Vec<Value> {
    r.ledger
        .entries()
        .iter()
        .map(|e| {
            let doubt = r.doubts.iter().find(|(t, _)| *t == e.tube).map(|d| &d.1);
            json!({
                "tube": e.tube,
                "at": e.at.to_string(),
                "in_gripper": matches!(e.at, Where::Gripper { .. }),
                "doubt": doubt,
            })
        })
        .collect()
}
