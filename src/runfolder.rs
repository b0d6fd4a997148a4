//! A run folder read back, for `labrun status`, `labrun resume` and `labrun serve`'s Resume:
//! the journal read (every record typed, a torn last line left out), the protocol recompiled
//! and its plan checked against the folder's `plan.json`, and the journal replayed against
//! it. For a run on the in-process simulator, which ended with the run, also the simulated
//! bench rebuilt as the journal left it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::diag::Diagnostics;
use crate::driver::Compiled;
use crate::exec::journal::{self, Backend, JournalCode};
use crate::exec::{Replay, ResumeError, Where};
use crate::plan::StepAction;
use crate::sim::render::Conditions;
use crate::sim::SimBench;

/// A run folder read back.
pub struct RunFolder {
    pub compiled: Compiled,
    pub replay: Replay,
    pub journal: journal::Read,
}

/// Why a run folder cannot be read back.
#[derive(Debug)]
pub enum FolderError {
    /// The journal, the folder or the replay refused it.
    Resume(ResumeError),
    /// The run's protocol no longer compiles.
    Protocol(Diagnostics),
}

impl From<ResumeError> for FolderError {
    fn from(e: ResumeError) -> Self {
        FolderError::Resume(e)
    }
}

/// Reads run folder `dir` back (see the module's doc).
pub fn load(dir: &Path) -> Result<RunFolder, FolderError> {
    let read = journal::read(&dir.join("journal.jsonl")).map_err(ResumeError::from)?;
    let run = &read.run;
    // The run folder's plan, as the run started it.
    let recorded: Option<Value> = std::fs::read(dir.join("plan.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    if let Some(protocol) = recorded
        .as_ref()
        .and_then(|p| p["protocol"].as_str())
        .filter(|p| *p != run.protocol)
    {
        let line = &read.lines[0];
        return Err(ResumeError::from(read.problem(
            JournalCode::OtherProtocol,
            read.key_span(line, "protocol"),
            format!(
                "the journal is of the protocol `{}`, but the run folder's plan.json is of `{protocol}`",
                run.protocol
            ),
            format!("`{}`", run.protocol),
            "a journal resumes only in its own run folder, beside the plan.json its run wrote; put it back where it came from",
        ))
        .into());
    }
    // The protocol as it was named, or where it was, if the run started elsewhere.
    let file = std::iter::once(&run.file)
        .chain(run.file_abs.as_ref())
        .map(PathBuf::from)
        .find(|p| p.is_file())
        .ok_or_else(|| ResumeError::Journal {
            why: format!("its protocol {} is not there any more", run.file),
        })?;
    let c = crate::driver::compile_file(&file, run.machine_arg.as_deref())
        .map_err(FolderError::Protocol)?;
    let now = serde_json::to_value(&c.plan).ok();
    if recorded.is_none() || recorded != now {
        return Err(ResumeError::PlanChanged {
            why: format!(
                "the plan compiled from {} differs from the run's plan.json",
                file.display()
            ),
        }
        .into());
    }
    let replay = Replay::from_journal(&c.plan, &c.machine, &read)?;
    Ok(RunFolder {
        compiled: c,
        replay,
        journal: read,
    })
}

/// What `status` and `resume` say of a last line a crash cut short.
pub fn torn_note(j: &journal::Read) -> Option<String> {
    j.torn.map(|s| {
        format!(
            "the journal's last line (line {}, {} bytes) was cut short by the crash: it was never finished, so what it announced never happened; it is left out",
            j.lines.len() + 1,
            s.len()
        )
    })
}

/// The simulated bench a run on the in-process simulator resumes on, and its seed: every
/// tube where the journal (and any settlement) has it, with the volume the operator last
/// set, on a board just switched on. Refused where the journal leaves a tube in the
/// gripper (the simulator that held it ended with the run: a person must say where it is)
/// and for a run on a board, which resumes on that board.
pub fn sim_bench(c: &Compiled, replay: &Replay) -> Result<(SimBench, u64), ResumeError> {
    // Fills the operator made before the journal ends.
    let done = replay.next + usize::from(replay.operator_done);
    let mut volume: BTreeMap<&str, f64> = c
        .plan
        .tubes
        .iter()
        .map(|t| (t.name.as_str(), t.volume_ul.ul()))
        .collect();
    for s in c.plan.steps.iter().take(done) {
        if let StepAction::Fill { tube, volume_ul } = &s.action {
            volume.insert(tube.as_str(), volume_ul.ul());
        }
    }
    let mut tubes = Vec::new();
    for e in replay.ledger.entries() {
        match &e.at {
            Where::Place(p) => tubes.push((
                e.tube.clone(),
                p.clone(),
                volume.get(e.tube.as_str()).copied().unwrap_or(0.0),
            )),
            Where::Gripper { .. } => {
                return Err(ResumeError::InDoubt {
                    tube: e.tube.clone(),
                    why: "the simulated bench ended while the gripper held it".into(),
                })
            }
        }
    }
    let Backend::Sim { seed, .. } = replay.run.backend else {
        return Err(ResumeError::NoBench);
    };
    let seed = seed + 1 + replay.resumes as u64;
    let bench = SimBench::rebuilt(&c.machine, &c.plan, &tubes, Conditions::Hard, seed)
        .map_err(|e| ResumeError::Rebuild { why: e.to_string() })?;
    Ok((bench, seed))
}

/// What the operator settled: the tube, the place, and the words they gave for it.
pub type Settled = Vec<(String, crate::plan::Place, String)>;

/// Reads run folder `dir` back for a resume and applies what the operator settled (each
/// `TUBE=PLACE`, as `labrun resume --tube` takes it); refused for a finished run. What the
/// board's state makes of it is for the executor to decide once it has asked the board.
pub fn prepare_resume(dir: &Path, settle: &[String]) -> Result<(RunFolder, Settled), FolderError> {
    let mut folder = load(dir)?;
    if folder.replay.ending == crate::exec::resume::Ending::Finished {
        return Err(ResumeError::Finished.into());
    }
    let mut settled = Vec::with_capacity(settle.len());
    for said in settle {
        let (tube, at) = folder.replay.settle(said)?;
        settled.push((tube, at, said.clone()));
    }
    Ok((folder, settled))
}

/// A resume of a run on the in-process simulator, made ready and checked: nothing is
/// written until it is carried out.
pub struct SimResume {
    pub folder: RunFolder,
    pub settled: Settled,
    pub bench: SimBench,
    pub seed: u64,
}

/// [`prepare_resume`], for a run on the in-process simulator: also checks that the resume
/// can be carried out on a bench that was just switched on, and rebuilds the simulated
/// bench for it. Refused, with the
/// same codes as `labrun resume`, where that would refuse.
pub fn prepare_sim_resume(dir: &Path, settle: &[String]) -> Result<SimResume, FolderError> {
    let (folder, settled) = prepare_resume(dir, settle)?;
    if !matches!(folder.replay.run.backend, Backend::Sim { .. }) {
        return Err(ResumeError::NoBench.into());
    }
    let c = &folder.compiled;
    crate::exec::Resume::decide(&folder.replay, &c.plan, &c.machine, false)?;
    let (bench, seed) = sim_bench(c, &folder.replay)?;
    Ok(SimResume {
        folder,
        settled,
        bench,
        seed,
    })
}
