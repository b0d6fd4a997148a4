//! The trials' figures in the paper's format: Table I (detection and identification),
//! Tables II and III (removal, insertion), the failure breakdowns and the run-time table,
//! each with the paper's own figures beside.

use std::fmt::Write as _;

use serde::Serialize;

use super::{Cause, DetectResult, Kind, MoveResult, Outcome, Reading};
use crate::machine::Preset;

/// Failures listed by trial, at most, per kind.
pub const MAX_LISTED: usize = 200;
/// Failures shown in the text output, per kind.
const SHOWN: usize = 10;

/// Actual against desired, as the paper's tables count them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Pair {
    pub actual: usize,
    pub desired: usize,
}

/// One column of a table: the trials with this many tubes in the rotor.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Column {
    pub tubes: usize,
    pub trials: usize,
    /// Buckets detected (spurious ones included) against buckets present.
    pub detection: Pair,
    /// Tubes found and read occupied against tubes present.
    pub identification: Pair,
    /// Moves whose gripper was lined up against moves made (insertion and removal only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localization: Option<Pair>,
}

/// Mean run time of the trials with this many tubes in the rotor.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimeRow {
    pub tubes: usize,
    /// Trials timed.
    pub trials: usize,
    /// Machine time plus analysis time.
    pub mean_s: f64,
    pub mean_machine_s: f64,
    pub mean_vision_ms: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunTimes {
    pub by_tubes: Vec<TimeRow>,
    /// Trials timed (an insertion or removal is timed when the run went to its end).
    pub trials: usize,
    /// Mean over every timed trial.
    pub average_s: f64,
}

/// One failed trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    pub index: usize,
    pub tubes: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outcome: Option<Outcome>,
    pub cause: String,
    pub detail: String,
}

/// Trials of a detect run with each problem.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DetectCauses {
    pub spurious_bucket: usize,
    pub missed_bucket: usize,
    pub no_rotor: usize,
    pub occupied_read_empty: usize,
    pub empty_read_occupied: usize,
    pub wrong_color: usize,
    /// Buckets read with low confidence (the executor would capture again).
    pub low_confidence_buckets: usize,
}

/// Experiment 1.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectSummary {
    pub trials: usize,
    /// Every bucket and its occupancy right.
    pub success: usize,
    pub success_rate: f64,
    /// And every tube's colour too.
    pub color_success: usize,
    pub color_success_rate: f64,
    pub table: Vec<Column>,
    pub causes: DetectCauses,
    pub run_time: RunTimes,
    /// The first `MAX_LISTED` trials that were not all right.
    pub failures: Vec<Failure>,
}

/// Failures of one cause: how many stopped safely and how many did the wrong thing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Split {
    pub safe_stop: usize,
    pub wrong_action: usize,
}

impl Split {
    pub fn total(&self) -> usize {
        self.safe_stop + self.wrong_action
    }

    fn add(&mut self, o: Outcome) {
        match o {
            Outcome::SafeStop => self.safe_stop += 1,
            Outcome::WrongAction => self.wrong_action += 1,
            Outcome::Success | Outcome::Refused => {}
        }
    }
}

/// The paper's pie chart: every trial by outcome and cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Breakdown {
    pub success: usize,
    pub localization: Split,
    pub identification: Split,
    pub detection: Split,
    pub hardware: Split,
}

/// Experiment 2, insertion or removal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MoveSummary {
    pub trials: usize,
    pub success: usize,
    pub success_rate: f64,
    pub breakdown: Breakdown,
    /// Failures where the executor stopped and nothing went physically wrong.
    pub safe_stops: usize,
    /// Failures with a fault in the world or a tube in the wrong place.
    pub wrong_actions: usize,
    /// Trials whose protocol `check` refused, so that they never ran (in neither count above).
    pub refused: usize,
    /// Frames captured in all.
    pub frames: usize,
    /// Trials where the executor captured more than one frame.
    pub recaptured: usize,
    /// By tubes in the rotor; detection and identification are of each trial's first frame.
    pub table: Vec<Column>,
    pub run_time: RunTimes,
    /// The first `MAX_LISTED` failed trials.
    pub failures: Vec<Failure>,
}

/// Everything `labrun trials` measured, with the paper's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Results {
    pub machine: String,
    pub preset: Preset,
    /// The renderer that drew the simulated camera's frames.
    pub family: crate::sim::Family,
    pub seed: u64,
    /// Every tube red: only the rotor's fiducial can tell them apart.
    pub identical_tubes: bool,
    pub buckets: usize,
    pub detect: DetectSummary,
    pub insert: MoveSummary,
    pub remove: MoveSummary,
    pub paper: Paper,
}

fn rate(n: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        n as f64 / of as f64
    }
}

/// Sums of run times by tubes in the rotor.
#[derive(Debug, Clone)]
struct TimeTally {
    /// (trials, machine s, vision ms) per tube count.
    rows: Vec<(usize, f64, f64)>,
}

impl TimeTally {
    fn new(n: usize) -> Self {
        TimeTally {
            rows: vec![(0, 0.0, 0.0); n + 1],
        }
    }

    fn add(&mut self, tubes: usize, machine_s: f64, vision_ms: f64) {
        if let Some(r) = self.rows.get_mut(tubes) {
            r.0 += 1;
            r.1 += machine_s;
            r.2 += vision_ms;
        }
    }

    fn finish(&self) -> RunTimes {
        let by_tubes: Vec<TimeRow> = self
            .rows
            .iter()
            .enumerate()
            .map(|(tubes, &(k, machine, vision))| {
                let per = |x: f64| if k == 0 { 0.0 } else { x / k as f64 };
                TimeRow {
                    tubes,
                    trials: k,
                    mean_s: per(machine + vision / 1000.0),
                    mean_machine_s: per(machine),
                    mean_vision_ms: per(vision),
                }
            })
            .collect();
        let trials: usize = self.rows.iter().map(|r| r.0).sum();
        let total: f64 = self.rows.iter().map(|r| r.1 + r.2 / 1000.0).sum();
        RunTimes {
            by_tubes,
            trials,
            average_s: if trials == 0 {
                0.0
            } else {
                total / trials as f64
            },
        }
    }
}

fn columns(n: usize, localization: bool) -> Vec<Column> {
    (0..=n)
        .map(|tubes| Column {
            tubes,
            localization: localization.then(Pair::default),
            ..Column::default()
        })
        .collect()
}

/// Adds one frame's reading (or none) to a column.
fn count_reading(c: &mut Column, buckets: usize, tubes: usize, r: Option<&Reading>) {
    c.trials += 1;
    c.detection.desired += buckets;
    c.identification.desired += tubes;
    if let Some(r) = r {
        c.detection.actual += r.detected;
        c.identification.actual += r.identified;
    }
}

/// Experiment 1, trial by trial.
#[derive(Debug, Clone)]
pub(super) struct DetectTally {
    trials: usize,
    success: usize,
    color_success: usize,
    table: Vec<Column>,
    causes: DetectCauses,
    times: TimeTally,
    failures: Vec<Failure>,
}

impl DetectTally {
    pub(super) fn new(n: usize) -> Self {
        DetectTally {
            trials: 0,
            success: 0,
            color_success: 0,
            table: columns(n, false),
            causes: DetectCauses::default(),
            times: TimeTally::new(n),
            failures: Vec::new(),
        }
    }

    pub(super) fn add(&mut self, r: &DetectResult) {
        let g = &r.reading;
        self.trials += 1;
        self.success += usize::from(g.right());
        self.color_success += usize::from(g.all_right());
        if let Some(c) = self.table.get_mut(r.tubes) {
            count_reading(c, r.buckets, r.tubes, Some(g));
        }
        let k = &mut self.causes;
        k.spurious_bucket += usize::from(g.spurious > 0);
        k.missed_bucket += usize::from(g.missed > 0 && !g.no_rotor);
        k.no_rotor += usize::from(g.no_rotor);
        k.occupied_read_empty += usize::from(g.false_empty > 0);
        k.empty_read_occupied += usize::from(g.false_occupied > 0);
        k.wrong_color += usize::from(g.wrong_color > 0);
        k.low_confidence_buckets += g.low_confidence;
        self.times.add(r.tubes, r.machine_s, r.vision_ms);
        if !g.all_right() && self.failures.len() < MAX_LISTED {
            self.failures.push(Failure {
                index: r.index,
                tubes: r.tubes,
                outcome: None,
                cause: g.causes().join(", "),
                detail: format!(
                    "{} of {} buckets found ({} spurious, {} missed); {} of {} tubes identified",
                    r.buckets.saturating_sub(g.missed),
                    r.buckets,
                    g.spurious,
                    g.missed,
                    g.identified,
                    r.tubes
                ),
            });
        }
    }

    pub(super) fn finish(self) -> DetectSummary {
        DetectSummary {
            trials: self.trials,
            success: self.success,
            success_rate: rate(self.success, self.trials),
            color_success: self.color_success,
            color_success_rate: rate(self.color_success, self.trials),
            table: self.table,
            causes: self.causes,
            run_time: self.times.finish(),
            failures: self.failures,
        }
    }
}

/// Experiment 2, trial by trial.
#[derive(Debug, Clone)]
pub(super) struct MoveTally {
    kind: Kind,
    buckets: usize,
    trials: usize,
    breakdown: Breakdown,
    frames: usize,
    recaptured: usize,
    table: Vec<Column>,
    times: TimeTally,
    failures: Vec<Failure>,
    refused: usize,
}

impl MoveTally {
    pub(super) fn new(kind: Kind, n: usize) -> Self {
        MoveTally {
            kind,
            buckets: n,
            trials: 0,
            breakdown: Breakdown::default(),
            frames: 0,
            recaptured: 0,
            table: columns(n, true),
            times: TimeTally::new(n),
            failures: Vec::new(),
            refused: 0,
        }
    }

    pub(super) fn add(&mut self, r: &MoveResult) {
        debug_assert_eq!(r.kind, self.kind);
        self.trials += 1;
        if r.outcome == Outcome::Refused {
            self.refused += 1;
            return;
        }
        self.frames += r.frames;
        self.recaptured += usize::from(r.frames > r.detects);
        let b = &mut self.breakdown;
        match r.cause {
            None => b.success += 1,
            Some(Cause::Localization) => b.localization.add(r.outcome),
            Some(Cause::Identification) => b.identification.add(r.outcome),
            Some(Cause::Detection) => b.detection.add(r.outcome),
            Some(Cause::Hardware) => b.hardware.add(r.outcome),
        }
        if let Some(c) = self.table.get_mut(r.tubes) {
            count_reading(c, self.buckets, r.tubes, r.first.as_ref());
            if let Some(l) = &mut c.localization {
                l.desired += usize::from(r.attempted);
                l.actual += usize::from(r.localized);
            }
        }
        if let Some(machine_s) = r.machine_s {
            self.times.add(r.tubes, machine_s, r.vision_ms);
        }
        if let (Some(cause), true) = (r.cause, self.failures.len() < MAX_LISTED) {
            self.failures.push(Failure {
                index: r.index,
                tubes: r.tubes,
                outcome: Some(r.outcome),
                cause: cause.to_string(),
                detail: r.detail.clone(),
            });
        }
    }

    pub(super) fn finish(self) -> MoveSummary {
        let b = self.breakdown;
        let splits = [b.localization, b.identification, b.detection, b.hardware];
        MoveSummary {
            trials: self.trials,
            success: b.success,
            success_rate: rate(b.success, self.trials),
            breakdown: b,
            safe_stops: splits.iter().map(|s| s.safe_stop).sum(),
            wrong_actions: splits.iter().map(|s| s.wrong_action).sum(),
            refused: self.refused,
            frames: self.frames,
            recaptured: self.recaptured,
            table: self.table,
            run_time: self.times.finish(),
            failures: self.failures,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The paper's figures (Logan, Undieh, Goli, arXiv 2408.01576: Tables I–III, Figures 6–7, and
// the run-time table), for comparison.

/// One column of one of the paper's tables, [actual, desired] per row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperColumn {
    pub tubes: usize,
    pub detection: [usize; 2],
    pub identification: [usize; 2],
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localization: Option<[usize; 2]>,
    /// Run time, seconds.
    pub run_time_s: f64,
}

/// One of the paper's experiments.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PaperExperiment {
    pub trials: usize,
    pub success_rate: f64,
    pub table: [PaperColumn; 3],
    /// Percent of trials: success, localization, identification, detection, hardware
    /// (the pie charts; none for Experiment 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub breakdown_pct: Option<[f64; 5]>,
    pub average_run_time_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paper {
    pub detect: PaperExperiment,
    pub insert: PaperExperiment,
    pub remove: PaperExperiment,
}

const fn col(
    tubes: usize,
    detection: [usize; 2],
    identification: [usize; 2],
    localization: Option<[usize; 2]>,
    run_time_s: f64,
) -> PaperColumn {
    PaperColumn {
        tubes,
        detection,
        identification,
        localization,
        run_time_s,
    }
}

impl Paper {
    pub fn figures() -> Self {
        Paper {
            detect: PaperExperiment {
                trials: 20,
                success_rate: 0.95,
                table: [
                    col(0, [16, 16], [0, 0], None, 8.260),
                    col(1, [17, 16], [8, 8], None, 11.301),
                    col(2, [8, 8], [8, 8], None, 11.551),
                ],
                breakdown_pct: None,
                average_run_time_s: 10.135,
            },
            insert: PaperExperiment {
                trials: 20,
                success_rate: 0.75,
                table: [
                    col(0, [20, 20], [0, 0], Some([21, 22]), 179.293),
                    col(1, [8, 8], [2, 4], Some([4, 4]), 115.180),
                    col(2, [10, 10], [8, 10], Some([0, 0]), 30.628),
                ],
                breakdown_pct: Some([75.0, 5.0, 20.0, 0.0, 0.0]),
                average_run_time_s: 129.166,
            },
            remove: PaperExperiment {
                trials: 20,
                success_rate: 0.60,
                table: [
                    col(0, [10, 10], [0, 0], Some([0, 0]), 22.016),
                    col(1, [17, 16], [7, 8], Some([7, 8]), 141.778),
                    col(2, [14, 14], [14, 14], Some([8, 14]), 311.582),
                ],
                breakdown_pct: Some([60.0, 15.0, 5.0, 5.0, 15.0]),
                average_run_time_s: 172.098,
            },
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Text

pub(super) fn pct(n: usize, of: usize) -> String {
    if of == 0 {
        "—".to_owned()
    } else {
        format!("{:.2} %", 100.0 * n as f64 / of as f64)
    }
}

pub(super) fn tubes_word(n: usize) -> String {
    format!("{n} tube{}", if n == 1 { "" } else { "s" })
}

/// The paper's column for trials with `tubes` tubes in the rotor.
pub(super) fn column(paper: &[PaperColumn; 3], tubes: usize) -> Option<&PaperColumn> {
    paper.iter().find(|p| p.tubes == tubes)
}

/// A metric of a table: its name, and how to read it from one of our columns and from one
/// of the paper's.
pub(super) type Metric = (
    &'static str,
    fn(&Column) -> Option<Pair>,
    fn(&PaperColumn) -> Option<[usize; 2]>,
);

/// The metrics of a table: detection and identification, and localization for a table of
/// moves.
pub(super) fn metrics(localization: bool) -> Vec<Metric> {
    let mut rows: Vec<Metric> = vec![
        ("Detection", |c| Some(c.detection), |p| Some(p.detection)),
        (
            "Identification",
            |c| Some(c.identification),
            |p| Some(p.identification),
        ),
    ];
    if localization {
        rows.push(("Localization", |c| c.localization, |p| p.localization));
    }
    rows
}

/// A table in the paper's layout, with the paper's row under each of ours.
fn table(out: &mut String, ours: &[Column], paper: &[PaperColumn; 3], localization: bool) {
    let w = 17;
    let _ = write!(out, "  {:<22}", "");
    for c in ours {
        let _ = write!(out, "{:^w$}", tubes_word(c.tubes));
    }
    out.push('\n');
    let _ = write!(out, "  {:<22}", "Metric");
    for _ in ours {
        let _ = write!(out, "{:>8} {:>8}", "Actual", "Desired");
    }
    out.push('\n');
    let _ = write!(out, "  {:<22}", "trials");
    for c in ours {
        let _ = write!(out, "{:>17}", c.trials);
    }
    out.push('\n');
    for (name, get, get_paper) in metrics(localization) {
        let _ = write!(out, "  {name:<22}");
        for c in ours {
            match get(c) {
                Some(p) => {
                    let _ = write!(out, "{:>8} {:>8}", p.actual, p.desired);
                }
                None => {
                    let _ = write!(out, "{:>17}", "");
                }
            }
        }
        out.push('\n');
        let _ = write!(out, "  {:<22}", "  paper (20 trials)");
        for c in ours {
            match column(paper, c.tubes).and_then(get_paper) {
                Some([a, d]) => {
                    let _ = write!(out, "{a:>8} {d:>8}");
                }
                None => {
                    let _ = write!(out, "{:>17}", "—");
                }
            }
        }
        out.push('\n');
    }
}

fn run_times(out: &mut String, name: &str, ours: &RunTimes, paper: &PaperExperiment, what: &str) {
    let _ = writeln!(
        out,
        "  {name:<10} {:>6} {:>7} {:>10} {:>11} {:>11}   {:>9}",
        "tubes", "timed", "mean s", "machine s", "vision ms", "paper s"
    );
    for r in &ours.by_tubes {
        let paper_s = column(&paper.table, r.tubes)
            .map_or("—".to_owned(), |p| format!("{:.3}", p.run_time_s));
        if r.trials == 0 {
            let _ = writeln!(
                out,
                "  {:<10} {:>6} {:>7} {:>10} {:>11} {:>11}   {paper_s:>9}",
                "", r.tubes, 0, "—", "—", "—"
            );
            continue;
        }
        let _ = writeln!(
            out,
            "  {:<10} {:>6} {:>7} {:>10.3} {:>11.3} {:>11.2}   {paper_s:>9}",
            "", r.tubes, r.trials, r.mean_s, r.mean_machine_s, r.mean_vision_ms
        );
    }
    let _ = writeln!(
        out,
        "  {:<10} {:>6} {:>7} {:>10.3} {:>11} {:>11}   {:>9.3}",
        "", "avg", ours.trials, ours.average_s, "", "", paper.average_run_time_s
    );
    if !what.is_empty() {
        let _ = writeln!(out, "  ({what})");
    }
}

fn failures(out: &mut String, list: &[Failure], total: usize) {
    if total == 0 {
        return;
    }
    let _ = writeln!(
        out,
        "  failed trials (first {} of {total}):",
        list.len().min(SHOWN)
    );
    for f in list.iter().take(SHOWN) {
        let outcome = match f.outcome {
            Some(Outcome::SafeStop) => " (stopped safely)",
            Some(Outcome::WrongAction) => " (wrong action)",
            _ => "",
        };
        let _ = writeln!(
            out,
            "    #{:<6} {}: {}{outcome}: {}",
            f.index,
            tubes_word(f.tubes),
            f.cause,
            f.detail
        );
    }
}

fn breakdown(out: &mut String, s: &MoveSummary, paper: &PaperExperiment) {
    let b = &s.breakdown;
    let p = paper.breakdown_pct.unwrap_or([0.0; 5]);
    let _ = writeln!(
        out,
        "  {:<26} {:>9} {:>7}   {:>14} {:>12}   {:>6}",
        "outcome", "labrun", "trials", "stopped safely", "wrong action", "paper"
    );
    let _ = writeln!(
        out,
        "  {:<26} {:>9} {:>7}   {:>14} {:>12}   {:>5.0}%",
        "Success",
        pct(b.success, s.trials),
        b.success,
        "",
        "",
        p[0]
    );
    let rows = [
        ("Localization failure", b.localization, p[1]),
        ("Identification failure", b.identification, p[2]),
        ("Detection failure", b.detection, p[3]),
        ("Hardware", b.hardware, p[4]),
    ];
    for (name, split, paper) in rows {
        let _ = writeln!(
            out,
            "  {name:<26} {:>9} {:>7}   {:>14} {:>12}   {paper:>5.0}%",
            pct(split.total(), s.trials),
            split.total(),
            split.safe_stop,
            split.wrong_action
        );
    }
    let totals = [
        ("Safe stop (all causes)", s.safe_stops, ""),
        ("Wrong action (all causes)", s.wrong_actions, ""),
        (
            "Refused by check",
            s.refused,
            "   (tubes that look alike on a rotor with no mark: never run)",
        ),
    ];
    for (name, count, note) in totals {
        // The refused row only where trials were refused (with identical tubes).
        if count > 0 || note.is_empty() {
            let _ = writeln!(
                out,
                "  {name:<26} {:>9} {count:>7}{note}",
                pct(count, s.trials)
            );
        }
    }
    let _ = writeln!(
        out,
        "  frames captured: {} (in {} trials the executor captured again after a frame it would not act on)",
        s.frames, s.recaptured
    );
}

impl Results {
    /// The tables as text, the paper's figures beside.
    pub fn render_text(&self) -> String {
        let mut out = String::new();
        let preset = match self.preset {
            Preset::Default => "default",
            Preset::Paper => "paper",
        };
        let family = match self.family {
            crate::sim::Family::Labrun => "labrun",
            crate::sim::Family::Varied => "varied",
        };
        let _ = writeln!(
            out,
            "labrun trials on the simulated bench `{}` ({} buckets), vision preset `{preset}`, camera frames drawn by `{family}`, seed {}{}\n",
            self.machine,
            self.buckets,
            self.seed,
            if self.identical_tubes {
                ", every tube red"
            } else {
                ""
            }
        );

        let d = &self.detect;
        let _ = writeln!(
            out,
            "Table I. Experiment 1: detection and identification ({} trials)",
            d.trials
        );
        table(&mut out, &d.table, &self.paper.detect.table, false);
        let _ = writeln!(
            out,
            "  success (every bucket and its occupancy right): {} ({} of {})   paper: {:.0} %",
            pct(d.success, d.trials),
            d.success,
            d.trials,
            100.0 * self.paper.detect.success_rate
        );
        let _ = writeln!(
            out,
            "  and every tube's colour right too:              {} ({} of {})",
            pct(d.color_success, d.trials),
            d.color_success,
            d.trials
        );
        let k = &d.causes;
        let _ = writeln!(
            out,
            "  trials with: a spurious bucket {}, a missed bucket {}, no rotor {}, an occupied bucket read empty {}, an empty bucket read occupied {}, a wrong colour {}; low-confidence buckets {}",
            k.spurious_bucket,
            k.missed_bucket,
            k.no_rotor,
            k.occupied_read_empty,
            k.empty_read_occupied,
            k.wrong_color,
            k.low_confidence_buckets
        );
        failures(&mut out, &d.failures, d.trials - d.color_success);
        out.push('\n');

        for (title, s, paper) in [
            (
                "Table II. Experiment 2: removal",
                &self.remove,
                &self.paper.remove,
            ),
            (
                "Table III. Experiment 2: insertion",
                &self.insert,
                &self.paper.insert,
            ),
        ] {
            let _ = writeln!(out, "{title} ({} trials)", s.trials);
            table(&mut out, &s.table, &paper.table, true);
            let _ = writeln!(
                out,
                "  (detection and identification: each trial's first frame; localization: moves lined up of moves made)"
            );
            breakdown(&mut out, s, paper);
            failures(&mut out, &s.failures, s.trials - s.success);
            out.push('\n');
        }

        let _ = writeln!(
            out,
            "Experiment 3: run time (machine time on the firmware model's clock plus analysis time)"
        );
        run_times(
            &mut out,
            "Detection",
            &d.run_time,
            &self.paper.detect,
            "camera from hovering over the centrifuge to the capture pose, settle, analyse",
        );
        run_times(
            &mut out,
            "Insert",
            &self.insert.run_time,
            &self.paper.insert,
            "the detect step, then the load step: pick from the rack, insert, lift clear; runs that went to their end",
        );
        run_times(
            &mut out,
            "Removal",
            &self.remove.run_time,
            &self.paper.remove,
            "the detect step, then the unload step: remove, place in the rack, lift clear; runs that went to their end",
        );
        out
    }
}
