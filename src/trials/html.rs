//! The trials as one self-contained page (`labrun trials --html OUT`): Tables I–III and the
//! run times, each with the paper's figures beside ours, and a bar chart per table. No
//! script, no font, no link: the file opens anywhere, offline. It is well-formed XHTML, so
//! an XML parser reads it back (the tests do).

use std::fmt::Write as _;

use super::report::{column, PaperExperiment, Results};
use super::report::{
    metrics, pct, tubes_word, Column, Failure, MoveSummary, PaperColumn, RunTimes,
};
use crate::draw::bars::{bar_chart, BarRow};
use crate::draw::esc;

const STYLE: &str = "body{font-family:sans-serif;margin:2em auto;max-width:980px;color:#222}\
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:0.6em 0}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f3f3f3}td.name,th.name{text-align:left}tr.paper td{color:#8a5a00;background:#fff8e8}\
p.note{color:#555;font-size:0.9em}details{margin:0.5em 0}code{font-size:0.9em}";

fn ratio(a: usize, of: usize) -> Option<f64> {
    (of > 0).then(|| a as f64 / of as f64)
}

fn percent(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

/// A chart of rates: a full bar is 100 %, or the largest rate where one is over (a bucket
/// detected that is not there counts in detection's actual, as in the paper's Table I).
fn rates(title: &str, rows: &[BarRow]) -> String {
    let max = rows
        .iter()
        .flat_map(|r| [Some(r.ours), r.paper])
        .flatten()
        .fold(1.0, f64::max);
    bar_chart(title, rows, max, percent)
}

/// A table in the paper's layout: a column per tube count, our row and the paper's under it.
fn table(out: &mut String, id: &str, ours: &[Column], paper: &[PaperColumn; 3], loc: bool) {
    let _ = write!(out, r#"<table id="{id}"><tr><th class="name">Metric</th>"#);
    for c in ours {
        let _ = write!(out, r#"<th colspan="2">{}</th>"#, esc(&tubes_word(c.tubes)));
    }
    out.push_str(r#"</tr><tr><th class="name"></th>"#);
    for _ in ours {
        out.push_str("<th>Actual</th><th>Desired</th>");
    }
    out.push_str(r#"</tr><tr><td class="name">trials</td>"#);
    for c in ours {
        let _ = write!(out, r#"<td colspan="2">{}</td>"#, c.trials);
    }
    out.push_str("</tr>\n");
    for (name, get, get_paper) in metrics(loc) {
        let _ = write!(
            out,
            r#"<tr class="ours" data-metric="{name}"><td class="name">{name}</td>"#
        );
        for c in ours {
            match get(c) {
                Some(p) => {
                    let _ = write!(out, "<td>{}</td><td>{}</td>", p.actual, p.desired);
                }
                None => out.push_str("<td></td><td></td>"),
            }
        }
        let _ = write!(
            out,
            r#"</tr><tr class="paper" data-metric="{name}"><td class="name">paper (20 trials)</td>"#
        );
        for c in ours {
            match column(paper, c.tubes).and_then(get_paper) {
                Some([a, d]) => {
                    let _ = write!(out, "<td>{a}</td><td>{d}</td>");
                }
                None => out.push_str("<td></td><td></td>"),
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
}

/// The rows of a table's chart: each metric's rate by tube count, ours and the paper's.
fn rate_rows(ours: &[Column], paper: &[PaperColumn; 3], loc: bool) -> Vec<BarRow> {
    let mut rows = Vec::new();
    for c in ours {
        let p = column(paper, c.tubes);
        for (name, get, get_paper) in metrics(loc) {
            let Some(ours) = get(c).and_then(|q| ratio(q.actual, q.desired)) else {
                continue;
            };
            rows.push(BarRow {
                label: format!("{}, {}", tubes_word(c.tubes), name.to_lowercase()),
                ours,
                paper: p.and_then(get_paper).and_then(|[a, d]| ratio(a, d)),
            });
        }
    }
    rows
}

fn failures(out: &mut String, list: &[Failure], total: usize) {
    if total == 0 {
        return;
    }
    let _ = write!(
        out,
        "<details><summary>{total} trial{} failed (the first {} listed)</summary><table><tr><th>trial</th><th>tubes</th><th class=\"name\">cause</th><th class=\"name\">detail</th></tr>",
        if total == 1 { "" } else { "s" },
        list.len().min(50)
    );
    for f in list.iter().take(50) {
        let _ = write!(
            out,
            r#"<tr><td>{}</td><td>{}</td><td class="name">{}</td><td class="name">{}</td></tr>"#,
            f.index,
            f.tubes,
            esc(&f.cause),
            esc(&f.detail)
        );
    }
    out.push_str("</table></details>\n");
}

fn breakdown(out: &mut String, s: &MoveSummary, paper: &PaperExperiment, what: &str) {
    let b = &s.breakdown;
    let p = paper.breakdown_pct;
    let n = s.trials;
    let rows = [
        ("Success", b.success, 0),
        ("Localization failure", b.localization.total(), 1),
        ("Identification failure", b.identification.total(), 2),
        ("Detection failure", b.detection.total(), 3),
        ("Hardware", b.hardware.total(), 4),
    ];
    let bars: Vec<BarRow> = rows
        .iter()
        .filter_map(|&(name, k, i)| {
            Some(BarRow {
                label: name.to_owned(),
                ours: ratio(k, n)?,
                paper: p.map(|p| p[i] / 100.0),
            })
        })
        .collect();
    out.push_str(&rates(&format!("{what}: outcomes, share of trials"), &bars));
    let _ = write!(
        out,
        r#"<table class="outcomes"><tr><th class="name">outcome</th><th>labrun</th><th>trials</th><th>stopped safely</th><th>wrong action</th><th>paper</th></tr>"#
    );
    let splits = [
        None,
        Some(b.localization),
        Some(b.identification),
        Some(b.detection),
        Some(b.hardware),
    ];
    for ((name, k, i), split) in rows.iter().zip(splits) {
        let (safe, wrong) = split.map_or((String::new(), String::new()), |s| {
            (s.safe_stop.to_string(), s.wrong_action.to_string())
        });
        let paper = p.map_or("—".to_owned(), |p| format!("{:.0} %", p[*i]));
        let _ = write!(
            out,
            r#"<tr><td class="name">{name}</td><td>{}</td><td>{k}</td><td>{safe}</td><td>{wrong}</td><td>{paper}</td></tr>"#,
            esc(&pct(*k, n))
        );
    }
    out.push_str("</table>\n");
}

fn run_times(
    out: &mut String,
    rows: &mut Vec<BarRow>,
    name: &str,
    ours: &RunTimes,
    paper: &PaperExperiment,
) {
    for r in &ours.by_tubes {
        let paper_s = column(&paper.table, r.tubes).map(|p| p.run_time_s);
        let cell = |v: Option<f64>, d: usize| v.map_or("—".to_owned(), |v| format!("{v:.d$}"));
        let timed = (r.trials > 0).then_some(());
        let _ = write!(
            out,
            r#"<tr><td class="name">{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>"#,
            r.tubes,
            r.trials,
            cell(timed.map(|_| r.mean_s), 3),
            cell(timed.map(|_| r.mean_machine_s), 3),
            cell(timed.map(|_| r.mean_vision_ms), 2),
            cell(paper_s, 3)
        );
        if r.trials > 0 {
            rows.push(BarRow {
                label: format!("{name}, {}", tubes_word(r.tubes)),
                ours: r.mean_s,
                paper: paper_s,
            });
        }
    }
    let _ = write!(
        out,
        r#"<tr><td class="name">{name}</td><td>avg</td><td>{}</td><td>{:.3}</td><td></td><td></td><td>{:.3}</td></tr>"#,
        ours.trials, ours.average_s, paper.average_run_time_s
    );
}

impl Results {
    /// The results as one self-contained XHTML page.
    pub fn render_html(&self) -> String {
        let mut out = String::new();
        out.push_str("<!DOCTYPE html>\n<html xmlns=\"http://www.w3.org/1999/xhtml\" lang=\"en\">\n<head><meta charset=\"utf-8\"/><title>labrun trials</title>");
        let _ = write!(out, "<style>{STYLE}</style></head>\n<body>\n");
        let head = self.render_text();
        let first = head.lines().next().unwrap_or_default();
        let _ = writeln!(
            out,
            "<h1>labrun trials: the paper's experiments on the simulated bench</h1>\n<p id=\"setup\">{}</p>",
            esc(first)
        );

        let d = &self.detect;
        let _ = writeln!(
            out,
            "<h2>Table I. Experiment 1: detection and identification ({} trials)</h2>",
            d.trials
        );
        table(
            &mut out,
            "table-1",
            &d.table,
            &self.paper.detect.table,
            false,
        );
        let _ = writeln!(
            out,
            "<p>Success (every bucket and its occupancy right): <b>{}</b> ({} of {}); the paper: {:.0} %. Every tube's colour right too: {} ({} of {}).</p>",
            esc(&pct(d.success, d.trials)),
            d.success,
            d.trials,
            100.0 * self.paper.detect.success_rate,
            esc(&pct(d.color_success, d.trials)),
            d.color_success,
            d.trials
        );
        let mut rows = rate_rows(&d.table, &self.paper.detect.table, false);
        if let Some(ours) = ratio(d.success, d.trials) {
            rows.push(BarRow {
                label: "success".to_owned(),
                ours,
                paper: Some(self.paper.detect.success_rate),
            });
        }
        out.push_str(&rates("Experiment 1: actual of desired", &rows));
        failures(&mut out, &d.failures, d.trials - d.color_success);

        for (title, id, s, paper, what) in [
            (
                "Table II. Experiment 2: removal",
                "table-2",
                &self.remove,
                &self.paper.remove,
                "Removal",
            ),
            (
                "Table III. Experiment 2: insertion",
                "table-3",
                &self.insert,
                &self.paper.insert,
                "Insertion",
            ),
        ] {
            let _ = writeln!(out, "<h2>{title} ({} trials)</h2>", s.trials);
            table(&mut out, id, &s.table, &paper.table, true);
            out.push_str("<p class=\"note\">Detection and identification: each trial's first frame; localization: moves lined up of moves made.</p>\n");
            out.push_str(&rates(
                &format!("{what}: actual of desired"),
                &rate_rows(&s.table, &paper.table, true),
            ));
            breakdown(&mut out, s, paper, what);
            failures(&mut out, &s.failures, s.trials - s.success);
        }

        out.push_str("<h2>Experiment 3: run time</h2>\n<p class=\"note\">Machine time on the firmware model's clock plus analysis time; an insertion or removal is timed when its run went to its end.</p>\n");
        out.push_str(r#"<table id="run-times"><tr><th class="name">experiment</th><th>tubes</th><th>timed</th><th>mean s</th><th>machine s</th><th>vision ms</th><th>paper s</th></tr>"#);
        let mut rows = Vec::new();
        run_times(
            &mut out,
            &mut rows,
            "Detection",
            &d.run_time,
            &self.paper.detect,
        );
        run_times(
            &mut out,
            &mut rows,
            "Insert",
            &self.insert.run_time,
            &self.paper.insert,
        );
        run_times(
            &mut out,
            &mut rows,
            "Removal",
            &self.remove.run_time,
            &self.paper.remove,
        );
        out.push_str("</table>\n");
        let max = rows
            .iter()
            .flat_map(|r| [Some(r.ours), r.paper])
            .flatten()
            .fold(0.0, f64::max);
        out.push_str(&bar_chart(
            "Experiment 3: mean run time, seconds",
            &rows,
            max,
            |v| format!("{v:.2} s"),
        ));
        out.push_str("</body>\n</html>\n");
        out
    }
}
