//! `labrun resume RUNDIR` (carry on an interrupted run) and `labrun status RUNDIR` (where
//! every tube is, as the journal says).

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::{json, Value};

use super::link::{on_board, Board};
use super::{compile, EXIT_ABORTED, EXIT_INPUT, EXIT_OK};
use crate::driver::Compiled;
use crate::exec::resume::{Centrifuge, Ending};
use crate::exec::{journal, Journal, Replay, ResumeError, Start, Where};

#[derive(Args, Debug)]
pub(crate) struct ResumeArgs {
    /// The run folder (`runs/<time>-<protocol>/`).
    dir: PathBuf,
    /// The board and camera the run used, when not given.
    #[command(flatten)]
    board: super::BoardArgs,
}

#[derive(Args, Debug)]
pub(crate) struct StatusArgs {
    /// The run folder (`runs/<time>-<protocol>/`).
    dir: PathBuf,
    /// Print the status as JSON.
    #[arg(long)]
    json: bool,
}

/// A run folder read back: the plan recompiled and checked against `plan.json`, and the
/// journal replayed against it.
struct Loaded {
    c: Compiled,
    replay: Replay,
}

fn refuse(e: ResumeError) -> u8 {
    eprintln!("{:?}", miette::Report::new(e));
    EXIT_INPUT
}

fn load(dir: &Path) -> Result<Loaded, u8> {
    let records = journal::read(&dir.join("journal.jsonl")).map_err(|e| {
        refuse(ResumeError::Journal {
            why: format!("{}: {e}", dir.join("journal.jsonl").display()),
        })
    })?;
    let run = records.first().cloned().unwrap_or_default();
    // The protocol as it was named, or where it was, if the run started elsewhere.
    let file = [&run["file"], &run["file_abs"]]
        .into_iter()
        .filter_map(Value::as_str)
        .map(PathBuf::from)
        .find(|p| p.is_file())
        .ok_or_else(|| {
            refuse(ResumeError::Journal {
                why: format!(
                    "its protocol {} is not there any more",
                    run["file"].as_str().unwrap_or("(none recorded)")
                ),
            })
        })?;
    let c = compile(&file, run["machine_arg"].as_str())?;
    let recorded: Option<Value> = std::fs::read(dir.join("plan.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let now = serde_json::to_value(&c.plan).ok();
    if recorded.is_none() || recorded != now {
        return Err(refuse(ResumeError::PlanChanged {
            why: format!(
                "the plan compiled from {} differs from the run's plan.json",
                file.display()
            ),
        }));
    }
    let replay = Replay::from_records(&c.plan, &c.machine, &records).map_err(refuse)?;
    Ok(Loaded { c, replay })
}

pub(crate) fn resume(a: ResumeArgs) -> u8 {
    let Loaded { c, replay } = match load(&a.dir) {
        Ok(l) => l,
        Err(code) => return code,
    };
    if replay.ending == Ending::Finished {
        eprintln!("labrun: {}", ResumeError::Finished);
        print_tubes(&replay);
        return EXIT_OK;
    }
    let journal = match Journal::open(&a.dir) {
        Ok(j) => j,
        Err(e) => {
            eprintln!(
                "labrun: cannot append to the journal in {}: {e}",
                a.dir.display()
            );
            return EXIT_ABORTED;
        }
    };
    let run = &replay.run;
    let recorded = |k: &str| run[k].as_str().map(str::to_owned);
    let (port, duet) = match (&a.board.port, &a.board.duet) {
        (None, None) => match run["backend"].as_str() {
            Some("serial") => (recorded("port"), None),
            Some("http") => (None, recorded("duet")),
            Some("sim") => return super::simulate::resume_here(&c, &replay, journal),
            _ => return refuse(ResumeError::NoBench),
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
        .or_else(|| recorded("camera"))
        .unwrap_or_else(|| "sim".into());
    eprintln!("labrun: resuming {}", a.dir.display());
    on_board(&c, board, &camera, journal, Start::Resume(&replay))
}

pub(crate) fn status(a: StatusArgs) -> u8 {
    let Loaded { c, replay: r } = match load(&a.dir) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let step = c.plan.steps.get(r.next);
    let state = match &r.ending {
        Ending::Finished => "finished".to_owned(),
        Ending::Stopped { code, error } => format!(
            "stopped safely: {error}{}",
            code.as_ref().map_or(String::new(), |c| format!(" ({c})"))
        ),
        Ending::CutOff => "cut off (the process was killed, or the power went)".to_owned(),
    };
    // What a resume would do, if the board kept its state.
    let plan = crate::exec::Resume::decide(&r, &c.plan, &c.machine, true);
    if a.json {
        let v = json!({
            "protocol": c.plan.protocol,
            "steps": c.plan.steps.len(),
            "ending": r.ending,
            "next_step": (r.next < c.plan.steps.len()).then_some(r.next + 1),
            "started": r.started,
            "lines_acknowledged": r.acked,
            "in_flight": r.in_flight,
            "centrifuge": r.centrifuge,
            "rotor_deg": r.rotor_deg,
            "resumes": r.resumes,
            "tubes": tubes_json(&r),
            "resume": match &plan {
                Ok(p) => json!(p),
                Err(e) => json!({"refused": e.to_string()}),
            },
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return EXIT_OK;
    }
    println!("run: {} ({})", a.dir.display(), c.plan.protocol);
    println!("state: {state}");
    if r.ending != Ending::Finished {
        match step {
            Some(s) if r.started => println!(
                "at: step {}/{}, {} (line {}): {} of its lines acknowledged{}",
                r.next + 1,
                c.plan.steps.len(),
                s.action,
                s.line,
                r.acked,
                r.in_flight.as_ref().map_or(String::new(), |l| format!(
                    ", `{l}` sent and not acknowledged"
                ))
            ),
            Some(s) => println!(
                "next: step {}/{}, {} (line {})",
                r.next + 1,
                c.plan.steps.len(),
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
    }
    if r.resumes > 0 {
        println!("resumed: {} time(s)", r.resumes);
    }
    print_tubes(&r);
    if r.ending != Ending::Finished {
        match plan {
            Ok(p) => {
                println!(
                    "`labrun resume {}` carries on at step {}, line {} (steps and lines count from 1){}",
                    a.dir.display(),
                    p.step + 1,
                    p.line + 1,
                    if p.notes.is_empty() {
                        "."
                    } else {
                        "; first:"
                    }
                );
                for n in &p.notes {
                    println!("  - {n}");
                }
            }
            Err(e) => println!("`labrun resume` would refuse: {e}"),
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
