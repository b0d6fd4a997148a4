//! The pictures (`labrun plan --svg`, `labrun gcode --svg`) for every protocol in
//! `protocols/`: each is read back by an XML parser nobody here wrote (roxmltree), and what
//! it draws is checked against the plan, the estimate and the G-code, read here on their own.

mod common;

use std::collections::BTreeMap;
use std::fmt::Write as _;

use common::{rel, root};
use labrun::codegen::Options;
use labrun::draw::{toolpath, Toolpath};
use labrun::driver::{compile_file, gcode, Compiled};
use labrun::machine::{builtin, load_machine};
use labrun::syntax::Format;

fn compile(path: &std::path::Path) -> Compiled {
    compile_file(&root().join(rel(path)), None)
        .unwrap_or_else(|d| panic!("{}:\n{}", path.display(), d.render(common::SNAPSHOT_STYLE)))
}

/// Where each line of the program leaves the tool point, read from the G-code's own words:
/// `G28` homes (X, Y at their minimum, Z at its maximum), `G0`/`G1` go to the absolute X, Y,
/// Z they name. Only the lines that change the position are listed.
fn positions_from_gcode(c: &Compiled, commands: &[&str]) -> Vec<[f64; 3]> {
    let ax = &c.machine.gantry.axes;
    let mut pos: Option<[f64; 3]> = None;
    let mut out = Vec::new();
    for line in commands {
        let mut words = line.split_whitespace();
        let before = pos;
        match words.next() {
            Some("G28") => pos = Some([ax.x.min, ax.y.min, ax.z.max]),
            Some("G0" | "G1") => {
                if let Some(p) = pos.as_mut() {
                    for w in words {
                        let (axis, v) = w.split_at(1);
                        let i = match axis {
                            "X" => 0,
                            "Y" => 1,
                            "Z" => 2,
                            _ => continue,
                        };
                        p[i] = v.parse().expect("a number");
                    }
                }
            }
            _ => {}
        }
        if let (Some(b), Some(p)) = (before, pos) {
            if b != p {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn every_protocols_toolpath_follows_its_gcode_and_is_drawn_whole() {
    insta::glob!("../protocols", "*.{proto,yaml}", |path| {
        let c = compile(path);
        let program = gcode(&c, Options::default()).expect("G-code");
        let commands: Vec<&str> = program.commands().collect();
        let traced = Toolpath::trace(&c.machine, &program).expect("the guard passes it");

        // The trace goes where the G-code says, move by move.
        let want = positions_from_gcode(&c, &commands);
        let got: Vec<[f64; 3]> = traced.segments.iter().map(|s| s.to).collect();
        assert_eq!(got, want, "{}", path.display());
        for w in traced.segments.windows(2) {
            assert_eq!(w[0].to, w[1].from);
        }
        // Nothing moves sideways below the safe Z (a tube dragged through a rack), and every
        // move stays inside the axis limits.
        let ax = &c.machine.gantry.axes;
        for s in &traced.segments {
            assert!(s.travel || !s.moves_xy(), "{s:?}");
            for p in [s.from, s.to] {
                assert!(ax.x.contains(p[0]) && ax.y.contains(p[1]) && ax.z.contains(p[2]));
            }
        }

        // The picture: well-formed, and one mark per move that shows from above.
        let svg = toolpath(&c.plan, &c.machine, &program, 0.0).expect("drawn");
        let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
        let class = |n: &roxmltree::Node, k: &str| n.attribute("class") == Some(k);
        let count = |k: &str| doc.descendants().filter(|n| class(n, k)).count();
        let shown = traced
            .segments
            .iter()
            .filter(|s| s.moves_xy() || (s.to[2] < s.from[2] && !s.travel))
            .count();
        assert_eq!(count("travel") + count("work") + count("plunge"), shown);
        assert_eq!(count("bucket"), c.machine.centrifuge.buckets as usize);
        let slots: u32 = c.machine.racks.iter().map(|r| r.rows * r.columns).sum();
        assert_eq!(count("slot"), slots as usize);
        // Each group of moves is titled with its step.
        for g in doc.descendants().filter(|n| class(n, "moves")) {
            let n: usize = g.attribute("data-step").unwrap().parse().unwrap();
            let title = g.first_element_child().unwrap().text().unwrap();
            if n > 0 {
                let step = &c.plan.steps[n - 1];
                assert!(
                    title.contains(&step.action.to_string()),
                    "{title} / {}",
                    step.action
                );
            }
        }
        // Every mark lies on the deck.
        let deck = doc.descendants().find(|n| class(n, "deck")).unwrap();
        let f = |n: &roxmltree::Node, a: &str| n.attribute(a).unwrap().parse::<f64>().unwrap();
        let (dx, dy, dw, dh) = (
            f(&deck, "x"),
            f(&deck, "y"),
            f(&deck, "width"),
            f(&deck, "height"),
        );
        let on_deck = |x: f64, y: f64| {
            x >= dx - 0.01 && x <= dx + dw + 0.01 && y >= dy - 0.01 && y <= dy + dh + 0.01
        };
        for n in doc
            .descendants()
            .filter(|n| class(n, "travel") || class(n, "work"))
        {
            assert!(on_deck(f(&n, "x1"), f(&n, "y1")) && on_deck(f(&n, "x2"), f(&n, "y2")));
        }

        // What the snapshot keeps: moves and millimetres of travel and of work, by kind of
        // step.
        let mut by_kind: BTreeMap<&str, [(usize, f64); 2]> = BTreeMap::new();
        for s in &traced.segments {
            let kind = s
                .step
                .map_or("(start, end)", |n| c.plan.steps[n].action.kind());
            let e = &mut by_kind.entry(kind).or_default()[usize::from(!s.travel)];
            e.0 += 1;
            e.1 += s.length();
        }
        let (travel, work) = traced.lengths();
        let mut summary = format!(
            "{} moves: {travel:.1} mm of travel, {work:.1} mm of work\n",
            traced.segments.len()
        );
        for (kind, [(tn, tl), (wn, wl)]) in by_kind {
            let _ = writeln!(
                summary,
                "{kind:>12}: travel {tn:3} moves {tl:7.1} mm, work {wn:3} moves {wl:7.1} mm"
            );
        }
        insta::assert_snapshot!(summary);
    });
}

#[test]
fn a_name_full_of_markup_is_drawn_as_text() {
    let src = r#"protocol "<script>alert('x')</script> & \"more\"" {
  tube sample 1 mL at rack.A1 color red
  tube balance 1 mL at rack.A2
  step "<b>spin</b>" {
    load sample into bucket 1
    load balance into bucket 2
    spin 10000 rpm for 30 s
    unload sample
    unload balance
  }
}
"#;
    let machine = load_machine(builtin("benchtop").unwrap()).unwrap();
    let c = labrun::compile("markup.proto", src, Format::Proto, &machine).expect("compiles");
    let program = gcode(&c, Options::default()).expect("G-code");
    let svg = toolpath(&c.plan, &c.machine, &program, 0.0).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("well-formed");
    assert!(doc
        .descendants()
        .all(|n| n.tag_name().name() != "script" && n.tag_name().name() != "b"));
    let title = doc.root_element().first_element_child().unwrap();
    assert_eq!(
        title.text(),
        Some("Toolpath of \"<script>alert('x')</script> & \"more\"\" on benchtop")
    );
}

#[cfg(feature = "vision")]
mod timeline {
    use super::*;
    use labrun::draw::timeline;
    use labrun::plan::StepAction;
    use labrun::sim::estimate::estimate;

    #[test]
    fn every_protocols_timeline_has_each_step_once_in_order_and_marks_the_added() {
        for path in common::protocols() {
            let c = compile(&path);
            let e = estimate(&c.plan, &c.machine).expect("timed");
            let svg = timeline(&c.plan, &e.steps, e.total_s);
            let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
            let steps: Vec<roxmltree::Node> = doc
                .descendants()
                .filter(|n| n.attribute("class") == Some("step"))
                .collect();
            assert_eq!(steps.len(), c.plan.steps.len(), "{}", path.display());
            let lanes = doc
                .descendants()
                .filter(|n| n.attribute("class") == Some("lane"))
                .count();
            let mut want_lanes: Vec<Option<usize>> = Vec::new();
            for s in &c.plan.steps {
                if !want_lanes.contains(&s.block) {
                    want_lanes.push(s.block);
                }
            }
            assert_eq!(lanes, want_lanes.len());
            let band = doc
                .descendants()
                .find(|n| n.attribute("fill") == Some("#f3f3f3"))
                .expect("the first lane's band");
            let g = |a: &str| band.attribute(a).unwrap().parse::<f64>().unwrap();
            let (x0, cw) = (g("x"), g("width"));
            for (i, (g, step)) in steps.iter().zip(&c.plan.steps).enumerate() {
                assert_eq!(g.attribute("data-step"), Some((i + 1).to_string().as_str()));
                assert_eq!(g.attribute("data-kind"), Some(step.action.kind()));
                assert_eq!(g.attribute("data-added").is_some(), step.is_added());
                let title = g.first_element_child().unwrap().text().unwrap();
                assert!(title.contains(&step.action.to_string()), "{title}");
                let operator = matches!(
                    step.action,
                    StepAction::Pause { .. } | StepAction::Fill { .. } | StepAction::Place { .. }
                );
                let shape = g
                    .children()
                    .find(|n| n.is_element() && n.tag_name().name() != "title");
                let shape = shape.unwrap();
                if operator {
                    assert_eq!(shape.tag_name().name(), "path", "{title}");
                    continue;
                }
                assert_eq!(shape.tag_name().name(), "rect", "{title}");
                // Each bar spans its step's estimated start and duration on the chart (the
                // lanes' shaded band gives the chart's left edge and width).
                let f = |a: &str| shape.attribute(a).unwrap().parse::<f64>().unwrap();
                let (x, w) = (f("x"), f("width"));
                let t = e.steps[i];
                assert_eq!(t.step, i);
                let want_x = x0 + cw * t.start_s / e.total_s;
                let want_w = (cw * t.dur_s / e.total_s).max(1.5);
                assert!((x - want_x).abs() < 0.02, "{title}: x {x}, not {want_x}");
                assert!(
                    (w - want_w).abs() < 0.02,
                    "{title}: width {w}, not {want_w}"
                );
                // An added step has its hatched overlay.
                let hatched = g
                    .children()
                    .filter(|n| n.attribute("fill") == Some("url(#added)"))
                    .count();
                assert_eq!(hatched, usize::from(step.is_added()), "{title}");
            }
        }
    }
}

#[cfg(feature = "sim-server")]
#[test]
fn the_command_line_writes_both_pictures_and_prints_what_it_printed_before() {
    let tmp = tempfile::tempdir().unwrap();
    let plan_svg = tmp.path().join("timeline.svg");
    let gcode_svg = tmp.path().join("toolpath.svg");
    let p = "protocols/minimal.proto";
    let plain = common::labrun(&["plan", p]);
    let with = common::labrun(&["plan", p, "--svg", plan_svg.to_str().unwrap()]);
    assert!(
        with.status.success(),
        "{}",
        String::from_utf8_lossy(&with.stderr)
    );
    assert_eq!(with.stdout, plain.stdout);
    let plain = common::labrun(&["gcode", p]);
    let with = common::labrun(&["gcode", p, "--svg", gcode_svg.to_str().unwrap()]);
    assert!(
        with.status.success(),
        "{}",
        String::from_utf8_lossy(&with.stderr)
    );
    assert_eq!(with.stdout, plain.stdout);
    for f in [&plan_svg, &gcode_svg] {
        let text = std::fs::read_to_string(f).unwrap();
        roxmltree::Document::parse(&text).expect("well-formed SVG");
    }
    // A folder that does not exist is an error that names it, not a panic.
    let out = common::labrun(&["gcode", p, "--svg", "no/such/dir/x.svg"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/dir/x.svg"));
}
