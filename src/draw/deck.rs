//! The deck from above: the gantry's travel area, the racks and their slots, the rotor with
//! its buckets at an angle, the keep-out, the tool dock and the park. The toolpath draws its
//! moves over it; the bench page's deck view ([`deck()`]) draws the tubes where the ledger
//! has them, the gantry where it is, and the keep-out while the rotor turns.

use std::fmt::Write as _;

use super::{esc, num, text};
use crate::machine::Machine;
use crate::plan::{Place, Plan};

/// How the gantry frame (mm, X right, Y up) maps onto the picture (px, Y down).
#[derive(Debug, Clone, Copy)]
pub(crate) struct View {
    x0: f64,
    y1: f64,
    k: f64,
    left: f64,
    top: f64,
    pub w: f64,
    pub h: f64,
}

impl View {
    /// The whole travel area of `m`, `width` px wide, its top-left corner at (left, top).
    pub(crate) fn new(m: &Machine, left: f64, top: f64, width: f64) -> View {
        let ax = &m.gantry.axes;
        let k = width / (ax.x.max - ax.x.min).max(1.0);
        View {
            x0: ax.x.min,
            y1: ax.y.max,
            k,
            left,
            top,
            w: width,
            h: (ax.y.max - ax.y.min).max(1.0) * k,
        }
    }

    pub(crate) fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x0) * self.k
    }

    pub(crate) fn py(&self, y: f64) -> f64 {
        self.top + (self.y1 - y) * self.k
    }

    /// A length, mm, in px.
    pub(crate) fn len(&self, mm: f64) -> f64 {
        mm * self.k
    }
}

/// The name a slot goes by: `rack.A1`.
fn slot_name(rack: &str, row: u32, col: u32) -> String {
    format!(
        "{rack}.{}{}",
        char::from_u32('A' as u32 + row).unwrap_or('?'),
        col + 1
    )
}

/// Draws the deck: the travel area, racks, rotor and buckets at `rotor_deg`, the dock and
/// the park; the keep-out always (`turning` is `None`: a plan's picture, where it holds
/// whenever the rotor turns) or only while the rotor turns (`Some`).
pub(crate) fn base(out: &mut String, m: &Machine, v: &View, rotor_deg: f64, turning: Option<bool>) {
    let ax = &m.gantry.axes;
    let _ = writeln!(
        out,
        r##"<rect class="deck" x="{}" y="{}" width="{}" height="{}" fill="#fbfbf8" stroke="#888888"/>"##,
        num(v.px(ax.x.min)),
        num(v.py(ax.y.max)),
        num(v.w),
        num(v.h)
    );
    text(
        out,
        v.px(ax.x.min),
        v.py(ax.y.min) + 16.0,
        "start",
        r##" fill="#666666" font-size="10""##,
        &format!(
            "X {}..{} mm, Y {}..{} mm",
            num(ax.x.min),
            num(ax.x.max),
            num(ax.y.min),
            num(ax.y.max)
        ),
    );
    for r in &m.racks {
        let slot_r = v.len(0.36 * r.pitch[0].abs().min(r.pitch[1].abs()).max(2.0));
        for row in 0..r.rows {
            for col in 0..r.columns {
                let p = r.slot_xy(row, col);
                let _ = writeln!(
                    out,
                    r##"<circle class="slot" cx="{}" cy="{}" r="{}" fill="#ffffff" stroke="#aaaaaa"><title>{}</title></circle>"##,
                    num(v.px(p.x)),
                    num(v.py(p.y)),
                    num(slot_r),
                    esc(&slot_name(&r.name, row, col))
                );
            }
        }
        let a1 = r.slot_xy(0, 0);
        text(
            out,
            v.px(a1.x) - slot_r,
            v.py(a1.y) + slot_r + 13.0,
            "start",
            r##" fill="#555555""##,
            &format!("{} (A1 here)", r.name),
        );
    }
    let c = &m.centrifuge;
    let (cx, cy) = (v.px(c.center[0]), v.py(c.center[1]));
    let keep_out = m.keep_out_radius();
    // A plan's picture shows where the keep-out holds; the deck view, that it holds now.
    let keep = match turning {
        None => Some((
            r#"fill-opacity="0.06" stroke-dasharray="6 4""#,
            format!(
                "keep-out while the rotor turns: {} mm about the axis",
                num(keep_out)
            ),
            "keep-out while the rotor turns",
            r##" fill="#d55e00""##,
        )),
        Some(true) => Some((
            r#"fill-opacity="0.18" stroke-width="2""#,
            format!(
                "the rotor turns: nothing may enter {} mm about the axis",
                num(keep_out)
            ),
            "the rotor turns: keep out",
            r##" fill="#d55e00" font-weight="bold""##,
        )),
        Some(false) => None,
    };
    if let Some((style, title, label, label_style)) = keep {
        let _ = writeln!(
            out,
            r##"<circle class="keep-out" cx="{}" cy="{}" r="{}" fill="#d55e00" stroke="#d55e00" {style}><title>{}</title></circle>"##,
            num(cx),
            num(cy),
            num(v.len(keep_out)),
            esc(&title)
        );
        text(
            out,
            cx,
            cy + v.len(keep_out) + 14.0,
            "middle",
            label_style,
            label,
        );
    }
    let _ = writeln!(
        out,
        r##"<circle class="rotor" cx="{}" cy="{}" r="{}" fill="#eeeeee" stroke="#666666"/>"##,
        num(cx),
        num(cy),
        num(v.len(c.bucket_radius + c.hole_radius * 1.7))
    );
    for i in 0..c.buckets as usize {
        let b = m.bucket_xy(i, rotor_deg);
        let _ = writeln!(
            out,
            r##"<circle class="bucket" cx="{}" cy="{}" r="{}" fill="#ffffff" stroke="#333333"><title>bucket {}</title></circle>"##,
            num(v.px(b.x)),
            num(v.py(b.y)),
            num(v.len(c.hole_radius)),
            i + 1
        );
        text(
            out,
            v.px(b.x),
            v.py(b.y) + 4.0,
            "middle",
            r#" font-size="10""#,
            &(i + 1).to_string(),
        );
    }
    let d = m.tool.dock;
    let _ = writeln!(
        out,
        r##"<rect class="dock" x="{}" y="{}" width="12" height="12" fill="#cc79a7" fill-opacity="0.4" stroke="#cc79a7"><title>tool dock</title></rect>"##,
        num(v.px(d[0]) - 6.0),
        num(v.py(d[1]) - 6.0)
    );
    text(
        out,
        v.px(d[0]) + 10.0,
        v.py(d[1]) + 4.0,
        "start",
        "",
        "dock",
    );
    let p = m.gantry.park;
    let _ = writeln!(
        out,
        r##"<path class="park" d="M{x} {y} m-6 -6 l12 12 m0 -12 l-12 12" stroke="#333333" stroke-width="2"><title>park</title></path>"##,
        x = num(v.px(p[0])),
        y = num(v.py(p[1]))
    );
    text(out, v.px(p[0]) - 10.0, v.py(p[1]) - 8.0, "end", "", "park");
}

/// The bench as the run believes it to be, for the deck view.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeckState {
    /// The rotor angle the last detect settled on.
    pub rotor_deg: f64,
    /// Each tube and where the ledger has it; `None` in the gripper.
    pub tubes: Vec<(String, Option<Place>)>,
    /// The tool point (X, Y), where the guard knows it.
    pub tool: Option<[f64; 2]>,
    /// The rotor turns (or may still be spinning down): the keep-out holds.
    pub turning: bool,
}

/// A tube's colour as the page draws it.
fn css_colour(colour: Option<&str>) -> &'static str {
    match colour {
        Some("red") => "#d62728",
        Some("green") => "#2ca02c",
        Some("blue") => "#1f77b4",
        Some("yellow") => "#f0d000",
        Some("orange") => "#ff7f0e",
        Some("purple") => "#7b3fa0",
        Some("pink") => "#f78fb3",
        _ => "#dddddd",
    }
}

/// The deck view: the deck, every tube where `st` has it, and the tool point.
pub fn deck(m: &Machine, plan: &Plan, st: &DeckState) -> String {
    const WIDTH: f64 = 480.0;
    let v = View::new(m, 10.0, 10.0, WIDTH - 20.0);
    let height = v.h + 40.0;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" id="deck-view" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="11"><title>the deck, from above</title>"#,
        w = num(WIDTH),
        h = num(height)
    );
    base(&mut out, m, &v, st.rotor_deg, Some(st.turning));
    let tube_r = v.len(m.centrifuge.hole_radius * 0.75);
    let mut off = 0;
    for (name, at) in &st.tubes {
        let colour = plan
            .tubes
            .iter()
            .find(|t| t.name == *name)
            .and_then(|t| t.color.as_deref());
        let (xy, label) = match at {
            Some(Place::Slot(s)) => match m.rack(&s.rack) {
                Some(r) => {
                    let p = r.slot_xy(s.row, s.col);
                    (Some((v.px(p.x), v.py(p.y))), s.to_string())
                }
                None => (None, s.to_string()),
            },
            Some(Place::Bucket(b)) => {
                let p = m.bucket_xy(*b, st.rotor_deg);
                (Some((v.px(p.x), v.py(p.y))), format!("bucket {}", b + 1))
            }
            Some(Place::OffBench) => (None, "off the bench".to_owned()),
            None => (
                st.tool.map(|t| (v.px(t[0]), v.py(t[1]))),
                "the gripper".to_owned(),
            ),
        };
        let (x, y) = xy.unwrap_or_else(|| {
            // Off the bench: a row under the deck.
            off += 1;
            (10.0 + 2.5 * tube_r * off as f64, v.h + 28.0)
        });
        let _ = writeln!(
            out,
            r##"<circle class="tube" data-tube="{}" data-at="{}" cx="{}" cy="{}" r="{}" fill="{}" stroke="#222222"><title>{}: {}</title></circle>"##,
            esc(name),
            esc(&label),
            num(x),
            num(y),
            num(tube_r),
            css_colour(colour),
            esc(name),
            esc(&label)
        );
    }
    if let Some([x, y]) = st.tool {
        let _ = writeln!(
            out,
            r##"<g class="tool" data-x="{}" data-y="{}"><title>the tool point: X {} Y {}</title><circle cx="{cx}" cy="{cy}" r="7" fill="none" stroke="#0072b2" stroke-width="2"/><path d="M{cx} {cy} m-11 0 h22 m-11 -11 v22" stroke="#0072b2" stroke-width="1.5"/></g>"##,
            num(x),
            num(y),
            num(x),
            num(y),
            cx = num(v.px(x)),
            cy = num(v.py(y))
        );
    }
    out.push_str("</svg>\n");
    out
}
