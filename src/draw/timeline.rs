//! The plan's steps against the estimate, as a Gantt chart: one lane per `step` block as it
//! runs (a block inside `repeat 3` has three lanes) and one for the steps the planner adds
//! outside any block; each step a bar from its estimated start to its end, coloured by kind;
//! the planner's steps hatched with a dashed outline; an operator's step, which the estimate
//! does not time, a marker. Every bar carries a `<title>` (its tooltip in a browser) with the
//! step's number, action, source line, times and, for an added step, why it was added.

use std::fmt::Write as _;

use super::{clock, esc, kind_colour, num, open, text};
use crate::plan::{Plan, StepAction};

/// One step's place in the estimate: the plan step it times, when it starts and how long it
/// takes, seconds of machine time from the start of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTime {
    pub step: usize,
    pub start_s: f64,
    pub dur_s: f64,
}

const WIDTH: f64 = 1000.0;
const LABEL_W: f64 = 190.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 56.0;
const LANE_H: f64 = 26.0;
const BAR_H: f64 = 16.0;

/// Is this a step the operator does and the estimate does not time?
fn operators(a: &StepAction) -> bool {
    matches!(
        a,
        StepAction::Pause { .. } | StepAction::Fill { .. } | StepAction::Place { .. }
    )
}

/// A tick interval, seconds, that puts between 4 and 12 ticks on `total_s`.
fn tick_s(total_s: f64) -> f64 {
    const STEPS: [f64; 12] = [
        10.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 900.0, 1800.0, 3600.0, 7200.0, 14400.0,
    ];
    STEPS
        .into_iter()
        .find(|t| total_s / t <= 12.0)
        .unwrap_or(28800.0)
}

/// The timeline of `plan` as SVG. `times` holds the steps the estimate timed (in any order;
/// a step it does not list is drawn at the end of the one before, taking no time), and
/// `total_s` the whole run's estimated machine time.
pub fn timeline(plan: &Plan, times: &[StepTime], total_s: f64) -> String {
    let total_s = if total_s.is_finite() && total_s > 0.0 {
        total_s
    } else {
        times
            .iter()
            .map(|t| t.start_s + t.dur_s)
            .fold(1.0, f64::max)
    };
    // The lanes, in order of first appearance: a block index, or `None` for the planner's.
    let mut lanes: Vec<Option<usize>> = Vec::new();
    for s in &plan.steps {
        if !lanes.contains(&s.block) {
            lanes.push(s.block);
        }
    }
    let lane_of = |b: Option<usize>| lanes.iter().position(|l| *l == b).unwrap_or(0);
    let mut kinds: Vec<&'static str> = Vec::new();
    for s in &plan.steps {
        if !kinds.contains(&s.action.kind()) {
            kinds.push(s.action.kind());
        }
    }

    let chart_w = WIDTH - LABEL_W - RIGHT;
    let x_of = |t: f64| LABEL_W + chart_w * (t / total_s).clamp(0.0, 1.0);
    let chart_h = LANE_H * lanes.len() as f64;
    let axis_y = TOP + chart_h;
    let legend_y = axis_y + 56.0;
    let height = legend_y + 18.0 * (1 + kinds.len().div_ceil(6)) as f64 + 8.0;

    let mut out = String::new();
    open(
        &mut out,
        [WIDTH, height],
        &format!("Timeline of \"{}\"", plan.protocol),
        &format!("{}: {} steps", plan.protocol, plan.steps.len()),
        &format!(
            "estimated machine time {} (operator steps not timed); {} added by the planner, hatched",
            clock(total_s),
            plan.steps.iter().filter(|s| s.is_added()).count()
        ),
    );
    let _ = writeln!(
        out,
        r##"<defs><pattern id="added" width="6" height="6" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="6" height="6" fill="#ffffff" fill-opacity="0.55"/><line x1="0" y1="0" x2="0" y2="6" stroke="#ffffff" stroke-width="3"/></pattern></defs>"##
    );

    // Lanes and their labels.
    let mut seen: Vec<&str> = Vec::new();
    for (i, lane) in lanes.iter().enumerate() {
        let y = TOP + LANE_H * i as f64;
        if i % 2 == 0 {
            let _ = writeln!(
                out,
                r##"<rect x="{}" y="{}" width="{}" height="{}" fill="#f3f3f3"/>"##,
                num(LABEL_W),
                num(y),
                num(chart_w),
                num(LANE_H)
            );
        }
        let label = match lane.and_then(|b| plan.blocks.get(b)) {
            Some(b) => {
                let n = seen.iter().filter(|s| **s == b.name).count();
                seen.push(&b.name);
                if n == 0 {
                    format!("step \"{}\"", b.name)
                } else {
                    format!("step \"{}\" ({})", b.name, n + 1)
                }
            }
            None => "added by the planner".to_owned(),
        };
        let _ = writeln!(
            out,
            r#"<text class="lane" x="{}" y="{}" text-anchor="end">{}</text>"#,
            num(LABEL_W - 8.0),
            num(y + LANE_H / 2.0 + 4.0),
            esc(&label)
        );
    }

    // Ticks.
    let tick = tick_s(total_s);
    let mut t = 0.0;
    while t <= total_s + 1e-9 {
        let x = x_of(t);
        let _ = writeln!(
            out,
            r##"<line x1="{x}" y1="{}" x2="{x}" y2="{}" stroke="#cccccc"/>"##,
            num(TOP),
            num(axis_y + 4.0),
            x = num(x)
        );
        text(&mut out, x, axis_y + 18.0, "middle", "", &clock(t));
        t += tick;
    }
    text(
        &mut out,
        LABEL_W + chart_w / 2.0,
        axis_y + 33.0,
        "middle",
        r##" fill="#444444""##,
        "machine time (m:ss)",
    );

    // The bars.
    let mut at = 0.0;
    for (i, s) in plan.steps.iter().enumerate() {
        let (start, dur) = match times.iter().find(|t| t.step == i) {
            Some(t) => (t.start_s, t.dur_s.max(0.0)),
            None => (at, 0.0),
        };
        at = start + dur;
        let lane = lane_of(s.block);
        let y = TOP + LANE_H * lane as f64 + (LANE_H - BAR_H) / 2.0;
        let colour = kind_colour(s.action.kind());
        let mut title = format!(
            "step {}: {} (line {}), {} to {}",
            i + 1,
            s.action,
            s.line,
            clock(start),
            clock(start + dur)
        );
        if operators(&s.action) {
            title.push_str(", the operator's (not timed)");
        }
        if let Some(r) = s.added {
            let _ = write!(title, " [added: {r}]");
        }
        let _ = write!(
            out,
            r#"<g class="step" data-step="{}" data-kind="{}"{}><title>{}</title>"#,
            i + 1,
            s.action.kind(),
            if s.is_added() {
                r#" data-added="true""#
            } else {
                ""
            },
            esc(&title)
        );
        let x = x_of(start);
        if operators(&s.action) {
            // A marker: the operator's time is not the machine's.
            let _ = write!(
                out,
                r##"<path d="M{} {} l-6 -9 h12 z" fill="{colour}" stroke="#333333"/>"##,
                num(x),
                num(y + BAR_H)
            );
        } else {
            let w = (x_of(start + dur) - x).max(1.5);
            let _ = write!(
                out,
                r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{colour}"/>"#,
                num(x),
                num(y),
                num(w),
                num(BAR_H)
            );
            if s.is_added() {
                let _ = write!(
                    out,
                    r##"<rect x="{}" y="{}" width="{}" height="{}" fill="url(#added)" stroke="#333333" stroke-dasharray="3 2"/>"##,
                    num(x),
                    num(y),
                    num(w),
                    num(BAR_H)
                );
            }
        }
        out.push_str("</g>\n");
    }

    // The legend.
    for (k, kind) in kinds.iter().enumerate() {
        let (col, row) = (k % 6, k / 6);
        let x = LABEL_W + 120.0 * col as f64;
        let y = legend_y + 18.0 * row as f64;
        let _ = writeln!(
            out,
            r##"<rect x="{}" y="{}" width="12" height="12" fill="{}" stroke="#333333" stroke-width="0.5"/>"##,
            num(x),
            num(y - 10.0),
            kind_colour(kind)
        );
        text(&mut out, x + 17.0, y, "start", "", kind);
    }
    out.push_str("</svg>\n");
    out
}
