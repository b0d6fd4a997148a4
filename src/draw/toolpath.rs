//! The dry run's moves over a top view of the deck: the gantry's travel area, the racks and
//! their slots, the rotor with its buckets at the dry run's angle, the keep-out the rotor
//! holds while it turns, the tool dock and the park. Moves are traced by the motion
//! [`Guard`], the same model that checks every line before it is sent, so the picture shows
//! where the line takes the tool point, homing included. Travel (both ends at or above the
//! safe Z) is drawn dashed and thin, work (a move that goes below it) solid and thick, and a
//! move in Z alone that goes down below the safe Z (into a slot, a bucket, the dock) a ring
//! where it goes down; each is coloured by its step, and carries the step's text as a
//! `<title>`.

use std::fmt::Write as _;

use super::deck::{base, View};
use super::{esc, num, open, step_colour, text};
use crate::codegen::Program;
use crate::guard::{Guard, GuardError};
use crate::machine::Machine;
use crate::plan::Plan;

/// One move of the tool point, X, Y, Z from and to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// The plan step the line belongs to; `None` for the program's header and footer.
    pub step: Option<usize>,
    pub from: [f64; 3],
    pub to: [f64; 3],
    /// Both ends at or above the safe Z.
    pub travel: bool,
}

impl Segment {
    /// Does the move change X or Y?
    pub fn moves_xy(&self) -> bool {
        (self.to[0] - self.from[0]).abs() > 1e-9 || (self.to[1] - self.from[1]).abs() > 1e-9
    }

    pub fn length(&self) -> f64 {
        let d: Vec<f64> = (0..3).map(|i| self.to[i] - self.from[i]).collect();
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }
}

/// Every move of a program, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Toolpath {
    pub segments: Vec<Segment>,
}

impl Toolpath {
    /// Traces `program` on machine `m` with the motion guard. A line the guard refuses is an
    /// error: a program that does not pass the guard would not run either.
    pub fn trace(m: &Machine, program: &Program) -> Result<Toolpath, GuardError> {
        let mut guard = Guard::new(m);
        let safe = m.gantry.safe_z - 1e-6;
        let mut segments = Vec::new();
        let mut walk = |step: Option<usize>, code: &str| -> Result<(), GuardError> {
            let before = guard.position();
            guard.check(code)?;
            let after = guard.position();
            let xyz = |p: [Option<f64>; 4]| -> Option<[f64; 3]> { Some([p[0]?, p[1]?, p[2]?]) };
            if let (Some(from), Some(to)) = (xyz(before), xyz(after)) {
                if from != to {
                    segments.push(Segment {
                        step,
                        from,
                        to,
                        travel: from[2] >= safe && to[2] >= safe,
                    });
                }
            }
            Ok(())
        };
        for l in program.header() {
            walk(None, l.code)?;
        }
        for s in program.steps() {
            for l in program.step_lines(s) {
                walk(Some(s.step), l.code)?;
            }
        }
        for l in program.footer() {
            walk(None, l.code)?;
        }
        Ok(Toolpath { segments })
    }

    /// Millimetres of travel and of work.
    pub fn lengths(&self) -> (f64, f64) {
        self.segments.iter().fold((0.0, 0.0), |(t, w), s| {
            if s.travel {
                (t + s.length(), w)
            } else {
                (t, w + s.length())
            }
        })
    }
}

const MARGIN: f64 = 30.0;
const DECK_W: f64 = 640.0;
const LIST_W: f64 = 330.0;
const HEADER: f64 = 48.0;

/// The toolpath picture of `program` (generated from `plan` for machine `m`, with the rotor
/// taken to stand at `rotor_deg`), as SVG.
pub fn toolpath(
    plan: &Plan,
    m: &Machine,
    program: &Program,
    rotor_deg: f64,
) -> Result<String, GuardError> {
    let path = Toolpath::trace(m, program)?;
    let v = View::new(m, MARGIN, HEADER + MARGIN, DECK_W);
    let deck_h = v.h;
    let (px, py) = (|x: f64| v.px(x), |y: f64| v.py(y));

    let mut steps: Vec<usize> = path.segments.iter().filter_map(|s| s.step).collect();
    steps.dedup();
    let list_h = 18.0 * (steps.len() + 5) as f64;
    let height = HEADER + (2.0 * MARGIN + deck_h).max(list_h) + 40.0;
    let width = 2.0 * MARGIN + DECK_W + LIST_W;

    let mut out = String::new();
    let (travel, work) = path.lengths();
    open(
        &mut out,
        [width, height],
        &format!("Toolpath of \"{}\" on {}", plan.protocol, m.name),
        &format!("{}: toolpath of the dry run, from above", plan.protocol),
        &format!(
            "{} moves: {:.0} mm of travel at safe Z (dashed), {:.0} mm of work in Z or below safe Z (rings, solid); rotor at {} deg",
            path.segments.len(),
            travel,
            work,
            num(rotor_deg)
        ),
    );

    base(&mut out, m, &v, rotor_deg, None);

    // The moves, one group per run of segments in the same step.
    let mut i = 0;
    while i < path.segments.len() {
        let step = path.segments[i].step;
        let mut j = i;
        while j < path.segments.len() && path.segments[j].step == step {
            j += 1;
        }
        let (colour, title) = match step {
            Some(n) => (
                step_colour(n),
                format!(
                    "step {}: {} (line {})",
                    n + 1,
                    plan.steps[n].action,
                    plan.steps[n].line
                ),
            ),
            None => ("#333333", "the program's start or end".to_owned()),
        };
        let _ = write!(
            out,
            r#"<g class="moves" data-step="{}"><title>{}</title>"#,
            step.map_or(0, |n| n + 1),
            esc(&title)
        );
        for s in &path.segments[i..j] {
            if s.moves_xy() {
                let style = if s.travel {
                    r#" stroke-width="1.2" stroke-dasharray="5 3" stroke-opacity="0.8""#
                } else {
                    r#" stroke-width="3""#
                };
                let _ = write!(
                    out,
                    r#"<line class="{}" x1="{}" y1="{}" x2="{}" y2="{}" stroke="{colour}"{style}/>"#,
                    if s.travel { "travel" } else { "work" },
                    num(px(s.from[0])),
                    num(py(s.from[1])),
                    num(px(s.to[0])),
                    num(py(s.to[1]))
                );
            } else if s.to[2] < s.from[2] && !s.travel {
                let _ = write!(
                    out,
                    r#"<circle class="plunge" cx="{}" cy="{}" r="4" fill="none" stroke="{colour}" stroke-width="2"/>"#,
                    num(px(s.to[0])),
                    num(py(s.to[1]))
                );
            }
        }
        out.push_str("</g>\n");
        i = j;
    }

    // The list of steps that move, with their colours.
    let lx = 2.0 * MARGIN + DECK_W;
    let mut y = HEADER + MARGIN;
    text(
        &mut out,
        lx,
        y,
        "start",
        r#" font-weight="bold""#,
        "steps that move",
    );
    for n in &steps {
        y += 18.0;
        let _ = writeln!(
            out,
            r#"<rect x="{}" y="{}" width="14" height="4" fill="{}"/>"#,
            num(lx),
            num(y - 6.0),
            step_colour(*n)
        );
        let label = format!("{} {}", n + 1, plan.steps[*n].action);
        let label: String = if label.chars().count() > 48 {
            label.chars().take(47).chain(['…']).collect()
        } else {
            label
        };
        text(
            &mut out,
            lx + 20.0,
            y,
            "start",
            r#" font-size="11""#,
            &label,
        );
    }
    y += 12.0;
    let keys = [
        (
            r##"<line x1="0" y1="0" x2="24" y2="0" stroke="#333333" stroke-dasharray="5 3"/>"##,
            "travel at safe Z",
        ),
        (
            r##"<line x1="0" y1="0" x2="24" y2="0" stroke="#333333" stroke-width="3"/>"##,
            "work below safe Z",
        ),
        (
            r##"<circle cx="12" cy="0" r="4" fill="none" stroke="#333333" stroke-width="2"/>"##,
            "down below safe Z",
        ),
    ];
    for (mark, what) in keys {
        y += 18.0;
        let _ = writeln!(
            out,
            r#"<g transform="translate({} {})">{mark}</g>"#,
            num(lx),
            num(y - 4.0)
        );
        text(&mut out, lx + 30.0, y, "start", "", what);
    }
    out.push_str("</svg>\n");
    Ok(out)
}
