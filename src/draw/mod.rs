//! Pictures of a plan, as self-contained SVG text: the [`timeline()`] of its steps against the
//! estimate (`labrun plan FILE --svg OUT`) and the [`toolpath()`] of its dry run over a top
//! view of the deck (`labrun gcode FILE --svg OUT`); and the [`bars`] that set labrun's
//! trials beside the paper's (`labrun trials --html OUT`).
//!
//! Drawing is part of the compile core: it reads a plan, a machine and a program, and needs
//! no I/O and no runtime crate. Every string that came from a protocol or a machine file is
//! escaped ([`esc`]), so a tube named `<script>` is drawn as text and never read as markup.

pub mod bars;
pub mod deck;
pub mod timeline;
pub mod toolpath;

pub use deck::{deck, DeckState};
pub use timeline::{timeline, StepTime};
pub use toolpath::{toolpath, Segment, Toolpath};

use std::fmt::Write as _;

/// `s` as SVG or HTML text or attribute content: `& < > " '` escaped, and control characters
/// other than tab and newline dropped (XML 1.0 cannot carry them at all).
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            '\t' | '\n' => out.push(c),
            c if c.is_control() => {}
            c => out.push(c),
        }
    }
    out
}

/// A colour for each kind of step ([`crate::plan::StepAction::kind`]), the same in every
/// picture: Okabe and Ito's palette, which people with the common colour-vision deficiencies
/// tell apart.
pub fn kind_colour(kind: &str) -> &'static str {
    match kind {
        "home" => "#999999",
        "attach" => "#cc79a7",
        "detect" => "#56b4e9",
        "park" => "#7f7f7f",
        "load" => "#009e73",
        "unload" => "#d55e00",
        "spin" => "#0072b2",
        "wait" => "#e69f00",
        "pause" | "fill" | "place" => "#f0e442",
        _ => "#000000",
    }
}

/// Distinct colours for steps told apart one by one (the toolpath colours moves by step).
const STEP_COLOURS: [&str; 10] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#8c564b", "#7f7f7f",
    "#bcbd22", "#17becf",
];

/// The colour of the step at `i` in a picture that tells steps apart.
pub fn step_colour(i: usize) -> &'static str {
    STEP_COLOURS[i % STEP_COLOURS.len()]
}

/// A number for an SVG attribute: two decimals at most, no `-0`.
pub(crate) fn num(v: f64) -> String {
    let r = (v * 100.0).round() / 100.0;
    let r = if r == 0.0 { 0.0 } else { r };
    let s = format!("{r:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// The document's opening: the `svg` element with its size and view box, its title, a white
/// ground, and the picture's heading with a line under it.
pub(crate) fn open(out: &mut String, [w, h]: [f64; 2], title: &str, heading: &str, sub: &str) {
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#,
        w = num(w),
        h = num(h)
    );
    let _ = writeln!(out, "<title>{}</title>", esc(title));
    let _ = writeln!(
        out,
        r##"<rect x="0" y="0" width="{}" height="{}" fill="#ffffff"/>"##,
        num(w),
        num(h)
    );
    text(
        out,
        12.0,
        22.0,
        "start",
        r#" font-size="15" font-weight="bold""#,
        heading,
    );
    text(out, 12.0, 40.0, "start", r##" fill="#444444""##, sub);
}

/// Text at (x, y), escaped; `anchor` is `start`, `middle` or `end`.
pub(crate) fn text(out: &mut String, x: f64, y: f64, anchor: &str, extra: &str, s: &str) {
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" text-anchor="{anchor}"{extra}>{}</text>"#,
        num(x),
        num(y),
        esc(s)
    );
}

/// Minutes and seconds, as a person reads a clock: `m:ss`.
pub(crate) fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}", s / 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markup_in_a_name_is_escaped_and_control_characters_are_dropped() {
        assert_eq!(
            esc("<script>alert('x') & \"y\"</script>\u{1b}[31m"),
            "&lt;script&gt;alert(&#39;x&#39;) &amp; &quot;y&quot;&lt;/script&gt;[31m"
        );
    }

    #[test]
    fn numbers_are_short_and_never_negative_zero() {
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(12.0), "12");
        assert_eq!(num(1.256), "1.26");
        assert_eq!(num(-3.5), "-3.5");
        assert_eq!(clock(125.4), "2:05");
    }
}
