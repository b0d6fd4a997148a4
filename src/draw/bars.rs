//! A horizontal bar chart that sets labrun's figure beside the paper's, row by row: the
//! trials page (`labrun trials --html`) draws one per table.

use std::fmt::Write as _;

use super::{esc, num, text};

/// One row: labrun's value and, where it has one, the paper's.
#[derive(Debug, Clone, PartialEq)]
pub struct BarRow {
    pub label: String,
    pub ours: f64,
    pub paper: Option<f64>,
}

/// labrun's bars, and the paper's.
pub const OURS: &str = "#0072b2";
pub const PAPER: &str = "#e69f00";

const WIDTH: f64 = 640.0;
const LABEL_W: f64 = 200.0;
const VALUE_W: f64 = 70.0;
const BAR_H: f64 = 11.0;
const ROW_H: f64 = 2.0 * BAR_H + 10.0;

/// The chart as an inline `<svg>` element. `max` is the value a full bar stands for (1 for
/// rates, the largest value otherwise); `fmt` writes a value as its label.
pub fn bar_chart(title: &str, rows: &[BarRow], max: f64, fmt: impl Fn(f64) -> String) -> String {
    let max = if max.is_finite() && max > 0.0 {
        max
    } else {
        1.0
    };
    let height = 30.0 + ROW_H * rows.len() as f64 + 24.0;
    let bar_w = WIDTH - LABEL_W - VALUE_W;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="bars" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12" role="img"><title>{}</title>"#,
        esc(title),
        w = num(WIDTH),
        h = num(height)
    );
    text(
        &mut out,
        0.0,
        16.0,
        "start",
        r#" font-weight="bold""#,
        title,
    );
    for (i, r) in rows.iter().enumerate() {
        let y = 30.0 + ROW_H * i as f64;
        text(
            &mut out,
            LABEL_W - 8.0,
            y + BAR_H + 4.0,
            "end",
            "",
            &r.label,
        );
        let series = [("labrun", OURS, Some(r.ours)), ("paper", PAPER, r.paper)];
        for (k, (who, colour, v)) in series.into_iter().enumerate() {
            let Some(v) = v.filter(|v| v.is_finite()) else {
                continue;
            };
            let by = y + BAR_H * k as f64;
            let w = bar_w * (v / max).clamp(0.0, 1.0);
            let _ = writeln!(
                out,
                r#"<rect class="bar" data-series="{who}" data-value="{}" x="{}" y="{}" width="{}" height="{}" fill="{colour}"><title>{}: {}</title></rect>"#,
                v,
                num(LABEL_W),
                num(by),
                num(w),
                num(BAR_H - 1.0),
                esc(&format!("{} ({who})", r.label)),
                esc(&fmt(v))
            );
            text(
                &mut out,
                LABEL_W + w + 4.0,
                by + BAR_H - 2.0,
                "start",
                r#" font-size="10""#,
                &fmt(v),
            );
        }
    }
    let ly = 30.0 + ROW_H * rows.len() as f64 + 10.0;
    for (k, (who, colour)) in [("labrun", OURS), ("the paper", PAPER)].iter().enumerate() {
        let x = LABEL_W + 110.0 * k as f64;
        let _ = writeln!(
            out,
            r#"<rect x="{}" y="{}" width="12" height="10" fill="{colour}"/>"#,
            num(x),
            num(ly)
        );
        text(&mut out, x + 16.0, ly + 9.0, "start", "", who);
    }
    out.push_str("</svg>\n");
    out
}
