//! The run folder and its journal: `runs/<time>-<protocol>/journal.jsonl`, one JSON object a
//! line, each synced to disk as it is written (see below). The folder also holds every frame
//! vision read, annotated, under `frames/`.
//!
//! Every line is one [`Record`], tagged by its `ev` field: `run` (what runs where, and the
//! journal's `format`), `step` (a step starts), `sent` and `ack` (every G-code line, before it
//! goes and once it is acknowledged), `nak` (a line that failed), `detect` (every frame: what
//! vision saw and the verdict), `done` (a step finished, with the ledger), `stop` (the run
//! stopped early: the error and the ledger, tubes in doubt marked), `end` (the run finished,
//! with the ledger), `operator` (the operator carried out a step: its message and who
//! answered, `auto` or `terminal`), `settle` (a person said where a tube in doubt is, with
//! `resume --tube`), `resume` (the run resumes: what it does first, see [`super::Resume`]). A step a resume carries on from its middle has a `step` record with
//! `from_line`, the first line it sends. Every record has `t`, seconds of machine time.
//!
//! Steps and lines count from 1 everywhere in the journal (`step`, `from_line`, the `resume`
//! record's `step` and `line`), as in every message and in `labrun status`.
//!
//! The same type is written here and read back by [`read`], strictly: a record with a field
//! missing or of the wrong type, or of a kind this labrun does not know, is refused with
//! `labrun::journal::bad_record` at its line; a journal of another [`FORMAT`] is refused
//! with `labrun::journal::version`. Only the last line may be cut short, and only by
//! missing its line end: see [`read`].
//!
//! Every record is synced to disk (`fdatasync`) as it is written, before the line it
//! announces goes out: a crash or a power cut loses nothing the journal was told. That costs
//! about 0.1–1 ms a record, some 1,200 records in a 20-minute DNA extraction.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

use miette::Diagnostic;
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;
use thiserror::Error;

use super::{Answerer, ExecError, Ledger, Observer, Part, RunReport};
use crate::backend::BackendError;
use crate::diag::{Code, Diagnostics, Source, StageError, Style};
use crate::plan::{PlanStep, StepAction};
use crate::span::Span;
use crate::vision::detect::annotate_verdict;
use crate::vision::{BucketVerdict, Detection};

/// The journal format this labrun writes and reads (the `run` record's `format`).
pub const FORMAT: u32 = 1;

/// The largest journal read back (a 20-minute run writes about 1 MB).
pub const MAX_JOURNAL_BYTES: u64 = 256 << 20;

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "ev", rename_all = "snake_case", deny_unknown_fields)]
pub enum Record {
    Run(RunRecord),
    Step(StepRecord),
    Sent {
        step: Part,
        gcode: String,
        t: f64,
    },
    Ack {
        step: Part,
        gcode: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reply: Option<String>,
        t: f64,
    },
    Nak {
        step: Part,
        gcode: String,
        kind: String,
        error: String,
        t: f64,
    },
    Detect(DetectRecord),
    Done {
        step: usize,
        ledger: Vec<Tube>,
        t: f64,
    },
    /// The operator carried out step `step` (a `kind` step), answering `message`.
    Operator {
        step: usize,
        kind: String,
        message: String,
        by: Answerer,
        t: f64,
    },
    Stop {
        #[serde(deserialize_with = "required")]
        code: Option<String>,
        error: String,
        ledger: Vec<Tube>,
        t: f64,
    },
    /// A person settled where a tube in doubt is (`labrun resume --tube TUBE=PLACE`): `said`
    /// is what they gave, `at` the place it names, `by` where they said it.
    Settle {
        tube: String,
        at: String,
        said: String,
        by: String,
        t: f64,
    },
    Resume(ResumeRecord),
    End {
        steps: usize,
        captures: usize,
        ledger: Vec<Tube>,
        t: f64,
    },
}

impl Record {
    /// Seconds of machine time when it was written.
    pub fn t(&self) -> f64 {
        match self {
            Record::Run(r) => r.t,
            Record::Step(r) => r.t,
            Record::Detect(r) => r.t,
            Record::Resume(r) => r.t,
            Record::Sent { t, .. }
            | Record::Ack { t, .. }
            | Record::Nak { t, .. }
            | Record::Done { t, .. }
            | Record::Operator { t, .. }
            | Record::Stop { t, .. }
            | Record::Settle { t, .. }
            | Record::End { t, .. } => *t,
        }
    }
}

/// An `Option` field that must be there (`null` for none): serde lets an `Option` be left
/// out unless it is read with a function of its own.
fn required<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Option<T>, D::Error> {
    Option::deserialize(d)
}

/// What runs where: the first record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The journal format, [`FORMAT`].
    pub format: u32,
    /// The labrun version that wrote it.
    pub labrun: String,
    /// The protocol's name, as `plan.json` has it.
    pub protocol: String,
    /// The protocol file as it was named, and where it was.
    pub file: String,
    #[serde(deserialize_with = "required")]
    pub file_abs: Option<String>,
    pub machine: String,
    /// `--machine`, if given.
    #[serde(deserialize_with = "required")]
    pub machine_arg: Option<String>,
    pub steps: usize,
    pub tubes: Vec<TubeStart>,
    #[serde(flatten)]
    pub backend: Backend,
    pub t: f64,
}

impl RunRecord {
    /// The record of a run of `plan` from the protocol `file` on `backend` (`format`,
    /// `labrun` and `t` are filled in by [`Journal::create`]).
    pub fn new(
        file: &Path,
        plan: &crate::plan::Plan,
        machine_arg: Option<&str>,
        backend: Backend,
    ) -> Self {
        RunRecord {
            format: FORMAT,
            labrun: env!("CARGO_PKG_VERSION").into(),
            protocol: plan.protocol.clone(),
            file: file.display().to_string(),
            // For `labrun resume` from another directory.
            file_abs: fs::canonicalize(file).ok().map(|p| p.display().to_string()),
            machine: plan.machine.clone(),
            machine_arg: machine_arg.map(str::to_owned),
            steps: plan.steps.len(),
            tubes: plan
                .tubes
                .iter()
                .map(|t| TubeStart {
                    tube: t.name.clone(),
                    start: t.start.as_ref().map(|s| s.to_string()),
                })
                .collect(),
            backend,
            t: 0.0,
        }
    }
}

/// The board the run drives (the `run` record's `backend` and what goes with it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "snake_case")]
pub enum Backend {
    /// The in-process simulator.
    Sim {
        seed: u64,
        conditions: String,
        preset: String,
        realtime: bool,
        faults: Vec<String>,
    },
    /// A board over USB serial (or `labrun sim serve`'s pty).
    Serial { port: String, camera: String },
    /// A Duet over its HTTP API.
    Http { duet: String, camera: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TubeStart {
    pub tube: String,
    #[serde(deserialize_with = "required")]
    pub start: Option<String>,
}

/// A step starts (or carries on from its line `from_line` after a resume). The plan step's
/// own fields (its block, why it was added, its tube, bucket, …) follow as `plan.json` has
/// them, in `detail`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// The step, from 1.
    pub step: usize,
    /// Its kind (`load`, `spin`, …).
    pub action: String,
    /// Its protocol line.
    pub line: usize,
    /// How many lines it sends (from `from_line` on).
    pub lines: usize,
    /// After a resume, the first of its G-code lines it sends, from 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_line: Option<usize>,
    pub t: f64,
    #[serde(flatten)]
    pub detail: serde_json::Map<String, Value>,
}

/// A frame vision read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectRecord {
    pub step: Part,
    pub capture: usize,
    /// The annotated frame, relative to the run folder, if it could be written.
    #[serde(deserialize_with = "required")]
    pub frame: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotor_center_px: Option<[f64; 2]>,
    /// What vision saw of each bucket, as vision writes it (nothing reads it back).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub buckets: Option<Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elapsed_ms: Option<f64>,
    /// The rotor angle the executor took from the frame…
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotor_deg: Option<f64>,
    /// …or why it did not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rejected: Option<String>,
    pub t: f64,
}

/// What a resumed run does first ([`super::Resume`]); `step` and `line` from 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResumeRecord {
    #[serde(deserialize_with = "required")]
    pub resend: Option<String>,
    pub spin_down: bool,
    pub header: bool,
    pub home: bool,
    pub attach_tool: bool,
    pub detect: bool,
    pub step: usize,
    pub line: usize,
    pub complete: bool,
    pub notes: Vec<String>,
    #[serde(deserialize_with = "required")]
    pub rotor_deg: Option<f64>,
    #[serde(deserialize_with = "required")]
    pub spun_from: Option<f64>,
    pub t: f64,
}

/// One tube of a ledger, as a record carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tube {
    pub tube: String,
    pub at: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub doubt: Option<String>,
}

fn tubes(ledger: &Ledger) -> Vec<Tube> {
    ledger
        .entries()
        .iter()
        .map(|e| Tube {
            tube: e.tube.clone(),
            at: e.at.to_string(),
            doubt: e.doubt.clone(),
        })
        .collect()
}

/// A step's kind as the journal and `plan.json` name it (`attach_tool`, `load`, …).
pub fn action_tag(a: &StepAction) -> String {
    serde_json::to_value(a)
        .ok()
        .and_then(|v| v.get("action")?.as_str().map(str::to_owned))
        .unwrap_or_else(|| a.kind().to_owned())
}

/// What an operator step asks: a pause's message, or what a fill or place says to do.
pub fn operator_message(action: &StepAction) -> String {
    match action {
        StepAction::Pause { message } => message.clone(),
        other => other.to_string(),
    }
}

/// An open journal in its run folder.
pub struct Journal {
    dir: PathBuf,
    file: File,
}

impl Journal {
    /// Creates `<root>/<UTC time>-<protocol>/` (with a `-2`, `-3`, … suffix if it exists)
    /// and its journal, and writes the `run` record (with this labrun's version and
    /// [`FORMAT`], at time 0).
    pub fn create(root: &Path, protocol: &str, mut run: RunRecord) -> io::Result<Journal> {
        let stem = folder_name(protocol);
        let base = format!("{}-{stem}", utc_stamp(SystemTime::now()));
        fs::create_dir_all(root)?;
        let mut dir = root.join(&base);
        let mut n = 1;
        loop {
            match fs::create_dir(&dir) {
                Ok(()) => break,
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && n < 1000 => {
                    n += 1;
                    dir = root.join(format!("{base}-{n}"));
                }
                Err(e) => return Err(e),
            }
        }
        fs::create_dir(dir.join("frames"))?;
        let file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(dir.join("journal.jsonl"))?;
        let mut j = Journal { dir, file };
        run.format = FORMAT;
        run.labrun = env!("CARGO_PKG_VERSION").into();
        run.t = 0.0;
        j.write(&Record::Run(run))?;
        Ok(j)
    }

    /// Opens the journal of an existing run folder to append to it (a resume), after
    /// [`writable`] said it may. `whole` is how many bytes of it are whole lines
    /// ([`Read::whole_len`]): a last line a crash cut short is cut off first, so that the
    /// next record starts a line of its own.
    pub fn open(dir: &Path, whole: u64) -> io::Result<Journal> {
        writable(dir)?;
        let path = dir.join("journal.jsonl");
        let file = OpenOptions::new().append(true).open(&path)?;
        if file.metadata()?.len() > whole {
            file.set_len(whole)?;
            file.sync_all()?;
        }
        Ok(Journal {
            dir: dir.to_path_buf(),
            file,
        })
    }

    /// Records that a person settled where `tube` is, saying `said` where `by` says (see
    /// [`Record::Settle`]).
    pub fn settled(
        &mut self,
        tube: &str,
        at: &crate::plan::Place,
        said: &str,
        by: &str,
        t: f64,
    ) -> io::Result<()> {
        self.write(&Record::Settle {
            tube: tube.to_owned(),
            at: at.to_string(),
            said: said.to_owned(),
            by: by.to_owned(),
            t,
        })
    }

    /// The run folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn write(&mut self, r: &Record) -> io::Result<()> {
        let mut line = serde_json::to_vec(r).map_err(io::Error::other)?;
        line.push(b'\n');
        // One write per record: a crash leaves whole lines, or a last line without its line
        // end that a reader leaves out. On disk before anything else happens.
        self.file.write_all(&line)?;
        self.file.sync_data()
    }

    /// A `step` record (with `from_line` when a resume carries the step on from its
    /// middle), on disk before the step's first line goes out: after a crash the journal
    /// says which step was under way.
    fn step_record(
        &mut self,
        n: usize,
        step: &PlanStep,
        from: Option<usize>,
        lines: usize,
        t: f64,
    ) -> io::Result<()> {
        let mut detail = match serde_json::to_value(step).map_err(io::Error::other)? {
            Value::Object(o) => o,
            _ => serde_json::Map::new(),
        };
        for k in ["span", "action", "line"] {
            detail.remove(k);
        }
        self.write(&Record::Step(StepRecord {
            step: n,
            action: action_tag(&step.action),
            line: step.line,
            lines,
            from_line: from.map(|f| f + 1),
            t,
            detail,
        }))
    }

    fn frame_path(&self, part: Part, capture: usize) -> PathBuf {
        let name = match part {
            Part::Step(n) => format!("step{n:04}-{capture}.jpg"),
            Part::Resume(n) => format!("resume{n}-{capture}.jpg"),
            _ => format!("step0000-{capture}.jpg"),
        };
        self.dir.join("frames").join(name)
    }
}

/// Whether a resume may append to the run folder `dir`: its journal, the folder and its
/// `frames/` must be writable, and not marked read-only (which even root respects here).
pub fn writable(dir: &Path) -> io::Result<()> {
    for p in [
        dir.to_path_buf(),
        dir.join("journal.jsonl"),
        dir.join("frames"),
    ] {
        let meta = fs::metadata(&p)?;
        if meta.permissions().readonly() {
            return Err(io::Error::new(
                io::ErrorKind::PermissionDenied,
                format!("{} is read-only", p.display()),
            ));
        }
    }
    Ok(())
}

impl Observer for Journal {
    fn step_started(&mut self, n: usize, step: &PlanStep, lines: usize, t: f64) -> io::Result<()> {
        self.step_record(n, step, None, lines, t)
    }

    fn step_resumed(
        &mut self,
        n: usize,
        step: &PlanStep,
        from: usize,
        lines: usize,
        t: f64,
    ) -> io::Result<()> {
        self.step_record(n, step, Some(from), lines, t)
    }

    fn resumed(&mut self, how: &super::Resume, t: f64) -> io::Result<()> {
        self.write(&Record::Resume(ResumeRecord {
            resend: how.resend.clone(),
            spin_down: how.spin_down,
            header: how.header,
            home: how.home,
            attach_tool: how.attach_tool,
            detect: how.detect,
            step: how.step + 1,
            line: how.line + 1,
            complete: how.complete,
            notes: how.notes.clone(),
            rotor_deg: how.rotor_deg,
            spun_from: how.spun_from,
            t,
        }))
    }

    fn operator_done(&mut self, n: usize, step: &PlanStep, by: Answerer, t: f64) -> io::Result<()> {
        self.write(&Record::Operator {
            step: n,
            kind: action_tag(&step.action),
            message: operator_message(&step.action),
            by,
            t,
        })
    }

    fn sent(&mut self, part: Part, line: &str, t: f64) -> io::Result<()> {
        self.write(&Record::Sent {
            step: part,
            gcode: line.to_owned(),
            t,
        })
    }

    fn acked(&mut self, part: Part, line: &str, reply: &str, t: f64) -> io::Result<()> {
        self.write(&Record::Ack {
            step: part,
            gcode: line.to_owned(),
            reply: (!reply.is_empty()).then(|| reply.to_owned()),
            t,
        })
    }

    fn failed(&mut self, part: Part, line: &str, e: &BackendError, t: f64) -> io::Result<()> {
        self.write(&Record::Nak {
            step: part,
            gcode: line.to_owned(),
            kind: format!("{:?}", e.kind).to_lowercase(),
            error: e.message.clone(),
            t,
        })
    }

    fn detection(
        &mut self,
        part: Part,
        capture: usize,
        frame: &Mat,
        d: Option<&Detection>,
        verdict: Result<f64, &str>,
        labels: &[BucketVerdict],
        t: f64,
    ) -> io::Result<()> {
        let path = self.frame_path(part, capture);
        let written = match d {
            Some(d) => annotate_verdict(frame, d, labels, verdict).ok(),
            None => Some(frame.clone()),
        }
        .and_then(|img| {
            let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]);
            imgcodecs::imwrite(&path.to_string_lossy(), &img, &params)
                .ok()
                .filter(|ok| *ok)
        })
        .is_some();
        let frame = written
            .then(|| {
                path.file_name()
                    .map(|f| format!("frames/{}", f.to_string_lossy()))
            })
            .flatten();
        let buckets = match d {
            Some(d) => Some(serde_json::to_value(&d.buckets).map_err(io::Error::other)?),
            None => None,
        };
        self.write(&Record::Detect(DetectRecord {
            step: part,
            capture,
            frame,
            rotor_center_px: d.and_then(|d| d.rotor_center_px),
            buckets,
            elapsed_ms: d.map(|d| d.elapsed_ms),
            rotor_deg: verdict.ok(),
            rejected: verdict.err().map(str::to_owned),
            t,
        }))
    }

    fn step_finished(&mut self, n: usize, t: f64, ledger: &Ledger) -> io::Result<()> {
        self.write(&Record::Done {
            step: n,
            ledger: tubes(ledger),
            t,
        })
    }

    fn stopped(&mut self, e: &ExecError, t: f64, ledger: &Ledger) -> io::Result<()> {
        self.write(&Record::Stop {
            code: e.code().map(|c| c.to_string()),
            error: e.to_string(),
            ledger: tubes(ledger),
            t,
        })?;
        self.file.sync_all()
    }

    fn finished(&mut self, r: &RunReport, ledger: &Ledger) -> io::Result<()> {
        self.write(&Record::End {
            steps: r.steps,
            captures: r.captures,
            ledger: tubes(ledger),
            t: r.machine_time_s,
        })?;
        self.file.sync_all()
    }
}

/// A protocol's file stem, safe as part of a folder name.
fn folder_name(protocol: &str) -> String {
    let stem = Path::new(protocol)
        .file_stem()
        .map_or_else(|| "protocol".into(), |s| s.to_string_lossy().into_owned());
    let clean: String = stem
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if clean.is_empty() {
        "protocol".into()
    } else {
        clean
    }
}

/// `20261213T161500Z`: UTC, sortable, no characters a file system minds.
pub fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Days since 1970-01-01 to a proleptic Gregorian date (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// The journal's diagnostic codes (`labrun::journal::*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JournalCode {
    /// A line that is not a record this labrun writes: a field missing or wrong, a kind
    /// it does not know, or not the `run` record first.
    BadRecord,
    /// A line before the last that is not whole JSON (or not UTF-8).
    Torn,
    /// The `run` record has another `format`, or none.
    Version,
    /// The journal and the run folder's `plan.json` are of different protocols.
    OtherProtocol,
    /// The records do not follow each other as a run writes them.
    Order,
}

impl Code for JournalCode {
    fn name(self) -> &'static str {
        match self {
            JournalCode::BadRecord => "labrun::journal::bad_record",
            JournalCode::Torn => "labrun::journal::torn",
            JournalCode::Version => "labrun::journal::version",
            JournalCode::OtherProtocol => "labrun::journal::other_protocol",
            JournalCode::Order => "labrun::journal::order",
        }
    }
}

/// A journal that cannot be read, or not trusted: a diagnostic with its code.
#[derive(Debug, Error, Diagnostic)]
pub enum JournalError {
    /// A problem at a line of the journal, drawn with that line.
    #[error("{}", .0.codes().first().cloned().unwrap_or_default())]
    At(Diagnostics),

    #[error("the run journal {path} cannot be read: {why}")]
    #[diagnostic(
        code(labrun::journal::unreadable),
        help("give the run folder that `labrun` printed (it holds journal.jsonl and plan.json)")
    )]
    Unreadable { path: String, why: String },

    #[error("the run journal {path} holds no whole record")]
    #[diagnostic(
        code(labrun::journal::empty),
        help("the run was stopped before it wrote its first record; there is nothing to resume")
    )]
    Empty { path: String },

    #[error("the run folder cannot be written: {why}")]
    #[diagnostic(
        code(labrun::journal::read_only),
        help("a resume appends to the journal and writes frames; make the folder and its journal.jsonl writable, or copy the folder; nothing was changed and nothing was sent")
    )]
    ReadOnly { why: String },
}

impl JournalError {
    /// Its `labrun::journal::*` code.
    pub fn code_name(&self) -> String {
        match self {
            JournalError::At(d) => d.codes().first().cloned().unwrap_or_default(),
            other => other.code().map(|c| c.to_string()).unwrap_or_default(),
        }
    }

    /// Drawn as the project's other diagnostics are.
    pub fn render(&self, style: Style) -> String {
        match self {
            JournalError::At(d) => d.render(style),
            other => {
                let (theme, width) = match style {
                    Style::Graphical { width } => (miette::GraphicalTheme::unicode(), width),
                    Style::Plain { width } => (miette::GraphicalTheme::unicode_nocolor(), width),
                };
                let mut out = String::new();
                let _ = miette::GraphicalReportHandler::new_themed(theme)
                    .with_width(width)
                    .with_links(false)
                    .render_report(&mut out, other);
                out
            }
        }
    }
}

/// One record read back, with where it stands in the journal.
#[derive(Debug, Clone)]
pub struct Line {
    /// Its line, from 1.
    pub no: usize,
    /// Its bytes in the journal (without the line end).
    pub span: Span,
    pub record: Record,
}

/// A journal read back.
#[derive(Debug, Clone)]
pub struct Read {
    /// The journal's file name as it is reported.
    pub name: String,
    pub text: Arc<str>,
    /// Every whole record, in order; the first is the `run` record.
    pub lines: Vec<Line>,
    /// A last line without its line end, left out (see [`read`]).
    pub torn: Option<Span>,
    pub run: RunRecord,
}

impl Read {
    /// Every record as JSON, as it was written (for tests and tools that look at a field).
    pub fn values(&self) -> Vec<Value> {
        self.lines
            .iter()
            .map(|l| serde_json::to_value(&l.record).unwrap_or_default())
            .collect()
    }

    /// How many bytes of the journal are whole lines.
    pub fn whole_len(&self) -> u64 {
        self.torn.map_or(self.text.len(), |s| s.start) as u64
    }

    /// A problem at `span` of the journal, as a diagnostic drawn with its line.
    pub fn problem(
        &self,
        code: JournalCode,
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
        help: impl Into<String>,
    ) -> JournalError {
        problem(&self.name, &self.text, code, span, message, label, help)
    }

    /// The span of `"key":` in line `line`, or the whole line.
    pub fn key_span(&self, line: &Line, key: &str) -> Span {
        key_span(&self.text, line.span, key)
    }
}

fn problem(
    name: &str,
    text: &Arc<str>,
    code: JournalCode,
    span: Span,
    message: impl Into<String>,
    label: impl Into<String>,
    help: impl Into<String>,
) -> JournalError {
    let mut d = Diagnostics::new();
    d.push(
        &Source::new(name, text.clone()),
        StageError::new(code, span, message).label(label).help(help),
    );
    JournalError::At(d)
}

fn key_span(text: &str, line: Span, key: &str) -> Span {
    let l = &text[line.start..line.end];
    let pat = format!("\"{key}\":");
    match l.find(&pat) {
        Some(i) => {
            let start = line.start + i;
            // The key and its value, up to the next comma or brace at the top level is more
            // than a label needs: the key is enough to point at.
            Span::new(start, start + pat.len() - 1)
        }
        None => line,
    }
}

/// Reads the journal at `path` back, strictly.
///
/// - The first line must be the `run` record, with `"format": 1` ([`FORMAT`]); another
///   format, or none, is `labrun::journal::version`.
/// - Every line must be one whole [`Record`]: a field missing or of the wrong type, an
///   unknown field or kind, is `labrun::journal::bad_record` at its line; a line that is not
///   whole JSON (or not UTF-8) is `labrun::journal::torn`.
/// - One exception, the normal result of `kill -9` or a power cut during a write: a **last
///   line without its line end** is left out, whether or not it parses. Each record is
///   written with its line end in one write and synced before the line it announces goes
///   out, so a record without its line end was never finished: what it announces did not
///   happen. `labrun status` says it was left out, and `labrun resume` cuts it off before it
///   appends. A torn line anywhere else (a line that ends with a line end but is not whole
///   JSON) is refused: only a crash during the last write can make one, and that would be
///   the last line.
pub fn read(path: &Path) -> Result<Read, JournalError> {
    let name = path.display().to_string();
    let unreadable = |why: String| JournalError::Unreadable {
        path: name.clone(),
        why,
    };
    let len = fs::metadata(path)
        .map_err(|e| unreadable(e.to_string()))?
        .len();
    if len > MAX_JOURNAL_BYTES {
        return Err(unreadable(format!(
            "it is {len} bytes, more than the {MAX_JOURNAL_BYTES} a journal may have"
        )));
    }
    let bytes = fs::read(path).map_err(|e| unreadable(e.to_string()))?;
    parse(&name, &bytes)
}

/// Reads a journal's bytes back, as [`read`] does; `name` is the file it is reported as.
pub fn parse(name: &str, bytes: &[u8]) -> Result<Read, JournalError> {
    let text: Arc<str> = String::from_utf8_lossy(bytes).into();
    let whole = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1);
    // Offsets of the lossy text match the bytes' up to the first byte that is not UTF-8,
    // and a line with one is refused, so every span below is right where it matters.
    let torn = (whole < bytes.len()).then(|| {
        let start = text.len() - String::from_utf8_lossy(&bytes[whole..]).len();
        Span::new(start, text.len())
    });
    let mut lines = Vec::new();
    let mut offset = 0;
    let mut run = None;
    for (i, raw) in bytes[..whole].split_inclusive(|b| *b == b'\n').enumerate() {
        let no = i + 1;
        let body = &raw[..raw.len() - 1];
        let span = Span::new(offset, offset + String::from_utf8_lossy(body).len());
        offset = span.end + 1;
        let at = |code, msg: String, label: &str, help: &str| {
            problem(name, &text, code, span, msg, label, help)
        };
        let Ok(line) = std::str::from_utf8(body) else {
            return Err(at(
                JournalCode::Torn,
                format!("line {no} of the journal is not UTF-8 text"),
                "not a record",
                "labrun writes UTF-8 JSON; this journal was changed or damaged after it was written",
            ));
        };
        if no == 1 {
            run = Some(run_record(name, &text, span, line)?);
        }
        match serde_json::from_str::<Record>(line) {
            Ok(Record::Run(_)) if no > 1 => {
                return Err(problem(
                    name,
                    &text,
                    JournalCode::BadRecord,
                    key_span(&text, span, "ev"),
                    format!("line {no} of the journal is a second `run` record"),
                    "a second `run` record",
                    "a journal holds one run; two journals may have been joined",
                ))
            }
            Ok(record) => lines.push(Line { no, span, record }),
            Err(e) if e.is_data() => {
                let msg = e.to_string();
                // serde_json's position is of the whole line; the message says what is wrong.
                let what = msg.split(" at line ").next().unwrap_or(&msg).to_owned();
                let label_span = value_span(&text, span, &what)
                    .unwrap_or_else(|| key_span(&text, span, field_named(&what).unwrap_or("ev")));
                return Err(problem(
                    name,
                    &text,
                    JournalCode::BadRecord,
                    label_span,
                    format!("line {no} of the journal is not a record of journal format {FORMAT}: {what}"),
                    what.clone(),
                    "the journal was changed, damaged, or written by another program; labrun will not guess what it meant",
                ));
            }
            Err(e) => {
                let msg = e.to_string();
                let what = msg.split(" at line ").next().unwrap_or(&msg).to_owned();
                return Err(at(
                    JournalCode::Torn,
                    format!("line {no} of the journal is not a whole JSON record: {what}"),
                    "cut off, or not JSON",
                    "only the last line may be cut short (by a crash during its write); a torn line before it means the journal was damaged or edited",
                ));
            }
        }
    }
    let Some(run) = run else {
        return Err(JournalError::Empty { path: name.into() });
    };
    Ok(Read {
        name: name.into(),
        text,
        lines,
        torn,
        run,
    })
}

/// Where in line `line` the value a serde message quotes stands: "invalid type: string
/// \"two\", expected usize", "invalid type: integer `17`, expected a string".
fn value_span(text: &str, line: Span, msg: &str) -> Option<Span> {
    let rest = msg
        .strip_prefix("invalid type: ")
        .or_else(|| msg.strip_prefix("invalid value: "))?;
    let needle = if let Some(q) = rest.strip_prefix("string \"") {
        format!(":\"{}\"", q.split('"').next()?)
    } else {
        format!(":{}", rest.split('`').nth(1)?)
    };
    let l = &text[line.start..line.end];
    let i = l.find(&needle)? + 1;
    // Only where the value is unique on the line, or the label could point at another.
    (l.matches(&needle).count() == 1)
        .then(|| Span::new(line.start + i, line.start + i + needle.len() - 1))
}

/// The field a serde message names: "missing field `gcode`", "unknown field `x`, expected …".
fn field_named(msg: &str) -> Option<&str> {
    let rest = msg
        .strip_prefix("missing field `")
        .or_else(|| msg.strip_prefix("unknown field `"))
        .or_else(|| msg.strip_prefix("duplicate field `"))?;
    rest.split('`').next()
}

/// The first line: the `run` record, in this labrun's format.
fn run_record(
    name: &str,
    text: &Arc<str>,
    span: Span,
    line: &str,
) -> Result<RunRecord, JournalError> {
    let at = |code, s: Span, msg: String, label: String, help: &str| {
        problem(name, text, code, s, msg, label, help)
    };
    let v: Value = serde_json::from_str(line).map_err(|e| {
        let msg = e.to_string();
        at(
            JournalCode::Torn,
            span,
            format!(
                "the journal's first line is not a whole JSON record: {}",
                msg.split(" at line ").next().unwrap_or(&msg)
            ),
            "cut off, or not JSON".into(),
            "this is not a labrun journal, or it was damaged",
        )
    })?;
    if v.get("ev").and_then(Value::as_str) != Some("run") {
        return Err(at(
            JournalCode::BadRecord,
            key_span(text, span, "ev"),
            "the journal does not start with a `run` record".into(),
            "expected `\"ev\": \"run\"`".into(),
            "this is not a labrun journal, or its start is missing",
        ));
    }
    match v.get("format") {
        Some(f) if f.as_u64() == Some(u64::from(FORMAT)) => {}
        Some(f) => {
            return Err(at(
                JournalCode::Version,
                key_span(text, span, "format"),
                format!("the journal is of format {f}; this labrun reads journal format {FORMAT} only"),
                format!("format {f}, expected {FORMAT}"),
                "resume or inspect the run with the labrun that wrote it; a journal of another format is never guessed at",
            ));
        }
        None => {
            return Err(at(
                JournalCode::Version,
                key_span(text, span, "ev"),
                format!("the journal records no format (it was written before labrun recorded one); this labrun reads journal format {FORMAT} only"),
                format!("no `format`, expected `\"format\": {FORMAT}`"),
                "resume or inspect the run with the labrun that wrote it; a journal of another format is never guessed at",
            ));
        }
    }
    match serde_json::from_value::<Record>(v) {
        Ok(Record::Run(r)) => Ok(r),
        Ok(_) => Err(at(
            JournalCode::BadRecord,
            span,
            "the journal does not start with a `run` record".into(),
            "expected a `run` record".into(),
            "this is not a labrun journal, or its start is missing",
        )),
        Err(e) => {
            let what = e.to_string();
            let s = key_span(text, span, field_named(&what).unwrap_or("ev"));
            Err(at(
                JournalCode::BadRecord,
                s,
                format!("line 1 of the journal is not a `run` record of journal format {FORMAT}: {what}"),
                what.clone(),
                "the journal was changed, damaged, or written by another program; labrun will not guess what it meant",
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_are_utc_and_sortable() {
        let t = UNIX_EPOCH + std::time::Duration::from_secs(1_796_919_300);
        assert_eq!(utc_stamp(t), "20261210T161500Z");
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101T000000Z");
        // 2024-02-29, a leap day.
        let leap = UNIX_EPOCH + std::time::Duration::from_secs(1_709_164_800);
        assert_eq!(utc_stamp(leap), "20240229T000000Z");
    }

    /// The run record of a fixture journal, with its line end.
    fn run_line() -> String {
        let text = include_str!("../../tests/bad_journals/ok__torn_last_line.jsonl");
        format!("{}\n", text.lines().next().unwrap())
    }

    #[test]
    fn a_torn_last_line_may_cut_a_character_in_two_and_a_middle_line_may_not() {
        let mut bytes = run_line().into_bytes();
        bytes.extend_from_slice(b"{\"ev\":\"sent\",\"step\":1,\"gcode\":\"M291 P\"\xc3");
        let read = parse("j", &bytes).unwrap();
        assert_eq!(read.lines.len(), 1);
        assert_eq!(read.whole_len(), run_line().len() as u64);
        let mut bytes = run_line().into_bytes();
        bytes.extend_from_slice(b"{\"ev\":\"sent\",\"step\":1,\"gcode\":\"\xc3\",\"t\":0.0}\n");
        bytes.extend_from_slice(run_line().as_bytes());
        let e = parse("j", &bytes).unwrap_err();
        assert_eq!(e.code_name(), "labrun::journal::torn");
    }

    #[test]
    fn folder_names_keep_only_safe_characters() {
        assert_eq!(
            folder_name("protocols/dna_extraction.proto"),
            "dna_extraction"
        );
        assert_eq!(folder_name("a b/../c;rm -rf.yaml"), "c_rm_-rf");
        assert_eq!(folder_name(""), "protocol");
    }
}
