//! The run folder and its journal: `runs/<time>-<protocol>/journal.jsonl`, one JSON object a
//! line, each synced to disk as it is written (see below). The folder also holds every frame
//! vision read, annotated, under `frames/`.
//!
//! Records (`ev`): `run` (what runs where), `step` (a step starts), `sent` and `ack` (every
//! G-code line, before it goes and once it is acknowledged), `nak` (a line that failed),
//! `detect` (every frame: what vision saw and the verdict), `done` (a step finished, with the
//! ledger), `stop` (the run stopped early: the error and the ledger, tubes in doubt marked),
//! `end` (the run finished, with the ledger), `operator` (the operator carried out a step),
//! `resume` (the run resumes: what it does first, see [`super::resume`]). A step a resume
//! carries on from its middle has a `step` record with `from`, the first line it sends.
//! Every record has `t`, seconds of machine time.
//!
//! Every record is synced to disk (`fdatasync`) as it is written, before the line it
//! announces goes out: a crash or a power cut loses nothing the journal was told. That costs
//! about 0.1–1 ms a record, some 1,200 records in a 20-minute DNA extraction.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use serde_json::{json, Value};

use super::{ExecError, Ledger, Observer, Part, RunReport};
use crate::backend::BackendError;
use crate::plan::PlanStep;
use crate::vision::detect::annotate;
use crate::vision::Detection;

/// An open journal in its run folder.
pub struct Journal {
    dir: PathBuf,
    file: File,
}

impl Journal {
    /// Creates `<root>/<UTC time>-<protocol>/` (with a `-2`, `-3`, … suffix if it exists)
    /// and its journal, and writes the `run` record.
    pub fn create(root: &Path, protocol: &str, run: Value) -> io::Result<Journal> {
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
        let mut run = run;
        if let Value::Object(o) = &mut run {
            o.insert("ev".into(), "run".into());
            o.insert("t".into(), 0.0.into());
            o.insert("labrun".into(), env!("CARGO_PKG_VERSION").into());
        }
        j.write(&run)?;
        Ok(j)
    }

    /// Opens the journal of an existing run folder to append to it (a resume).
    pub fn open(dir: &Path) -> io::Result<Journal> {
        let file = OpenOptions::new()
            .append(true)
            .open(dir.join("journal.jsonl"))?;
        Ok(Journal {
            dir: dir.to_path_buf(),
            file,
        })
    }

    /// The run folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn write(&mut self, v: &Value) -> io::Result<()> {
        let mut line = serde_json::to_vec(v).map_err(io::Error::other)?;
        line.push(b'\n');
        // One write per record: a crash leaves whole lines, or a last partial line that a
        // reader can tell apart because it does not parse. On disk before anything else
        // happens.
        self.file.write_all(&line)?;
        self.file.sync_data()
    }

    /// A `step` record (with `from` when a resume carries the step on from its middle), on
    /// disk before the step's first line goes out: after a crash the journal says which step
    /// was under way.
    fn step_record(
        &mut self,
        n: usize,
        step: &PlanStep,
        from: Option<usize>,
        lines: usize,
        t: f64,
    ) -> io::Result<()> {
        let mut v = serde_json::to_value(step).map_err(io::Error::other)?;
        if let Value::Object(o) = &mut v {
            o.remove("span");
            o.insert("ev".into(), "step".into());
            o.insert("step".into(), n.into());
            if let Some(from) = from {
                o.insert("from".into(), from.into());
            }
            o.insert("lines".into(), lines.into());
            o.insert("t".into(), t.into());
        }
        self.write(&v)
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
        let mut v = serde_json::to_value(how).map_err(io::Error::other)?;
        if let Value::Object(o) = &mut v {
            o.insert("ev".into(), "resume".into());
            o.insert("t".into(), t.into());
        }
        self.write(&v)
    }

    fn operator_done(&mut self, n: usize, t: f64) -> io::Result<()> {
        self.write(&json!({"ev": "operator", "step": n, "t": t}))
    }

    fn sent(&mut self, part: Part, line: &str, t: f64) -> io::Result<()> {
        self.write(&json!({"ev": "sent", "step": part, "gcode": line, "t": t}))
    }

    fn acked(&mut self, part: Part, line: &str, reply: &str, t: f64) -> io::Result<()> {
        let mut v = json!({"ev": "ack", "step": part, "gcode": line, "t": t});
        if !reply.is_empty() {
            v["reply"] = reply.into();
        }
        self.write(&v)
    }

    fn failed(&mut self, part: Part, line: &str, e: &BackendError, t: f64) -> io::Result<()> {
        self.write(&json!({
            "ev": "nak", "step": part, "gcode": line, "t": t,
            "kind": format!("{:?}", e.kind).to_lowercase(), "error": e.message,
        }))
    }

    fn detection(
        &mut self,
        part: Part,
        capture: usize,
        frame: &Mat,
        d: Option<&Detection>,
        verdict: Result<f64, &str>,
        t: f64,
    ) -> io::Result<()> {
        let path = self.frame_path(part, capture);
        let written = match d {
            Some(d) => annotate(frame, d).ok(),
            None => Some(frame.clone()),
        }
        .and_then(|img| {
            let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]);
            imgcodecs::imwrite(&path.to_string_lossy(), &img, &params)
                .ok()
                .filter(|ok| *ok)
        })
        .is_some();
        let mut v = json!({
            "ev": "detect", "step": part, "capture": capture, "t": t,
            "frame": written.then(|| format!("frames/{}", path.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned()))),
        });
        if let Some(d) = d {
            v["rotor_center_px"] = json!(d.rotor_center_px);
            v["buckets"] = serde_json::to_value(&d.buckets).map_err(io::Error::other)?;
            v["elapsed_ms"] = d.elapsed_ms.into();
        }
        match verdict {
            Ok(angle) => v["rotor_deg"] = angle.into(),
            Err(why) => v["rejected"] = why.into(),
        }
        self.write(&v)
    }

    fn step_finished(&mut self, n: usize, t: f64, ledger: &Ledger) -> io::Result<()> {
        self.write(&json!({"ev": "done", "step": n, "t": t, "ledger": ledger.entries()}))
    }

    fn stopped(&mut self, e: &ExecError, t: f64, ledger: &Ledger) -> io::Result<()> {
        use miette::Diagnostic;
        self.write(&json!({
            "ev": "stop", "t": t,
            "code": e.code().map(|c| c.to_string()),
            "error": e.to_string(),
            "ledger": ledger.entries(),
        }))?;
        self.file.sync_all()
    }

    fn finished(&mut self, r: &RunReport, ledger: &Ledger) -> io::Result<()> {
        self.write(&json!({
            "ev": "end", "t": r.machine_time_s, "steps": r.steps,
            "captures": r.captures, "ledger": ledger.entries(),
        }))?;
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

/// Reads a journal back: every whole record, in order. A last line cut short by a crash is
/// left out; any other line that does not parse is an error.
pub fn read(path: &Path) -> io::Result<Vec<Value>> {
    let text = fs::read_to_string(path)?;
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, l) in lines.iter().enumerate() {
        match serde_json::from_str(l) {
            Ok(v) => out.push(v),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!("{}: line {}: {e}", path.display(), i + 1),
                ))
            }
        }
    }
    Ok(out)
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

    #[test]
    fn folder_names_keep_only_safe_characters() {
        assert_eq!(
            folder_name("protocols/dna_extraction.proto"),
            "dna_extraction"
        );
        assert_eq!(folder_name("a b/../c;rm -rf.yaml"), "c_rm_-rf");
        assert_eq!(folder_name(""), "protocol");
    }

    #[test]
    fn a_cut_last_line_is_left_out_but_a_bad_middle_line_is_an_error() {
        let dir = std::env::temp_dir().join(format!("labrun-journal-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("j.jsonl");
        fs::write(&p, "{\"ev\":\"run\"}\n{\"ev\":\"st").unwrap();
        assert_eq!(read(&p).unwrap().len(), 1);
        fs::write(&p, "{\"ev\":\"run\"}\nnot json\n{\"ev\":\"end\"}\n").unwrap();
        assert!(read(&p).is_err());
        fs::remove_dir_all(&dir).unwrap();
    }
}
