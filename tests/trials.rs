//! `labrun trials`: the paper's experiments on the simulated bench. Small runs only (a debug
//! build renders and analyses every frame); the 1000-trial figures come from the release
//! binary.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use labrun::machine::{builtin, load_machine, Machine, Preset};
use labrun::plan::StepAction;
use labrun::sim::Tolerances;
use labrun::trials::{
    setup, Cause, Counts, DetectResult, Kind, MoveResult, Outcome, Plant, Trials,
};

fn benchtop() -> Machine {
    load_machine(builtin("benchtop").expect("built in")).expect("loads")
}

fn trials(preset: Option<Preset>, seed: u64) -> Trials {
    Trials::new(&benchtop(), preset, seed).expect("the benchtop hosts the trials")
}

/// The same result without the wall-clock analysis times, which no seed can fix.
fn timeless_detect(mut r: DetectResult) -> DetectResult {
    r.vision_ms = 0.0;
    r
}

fn timeless_move(mut r: MoveResult) -> MoveResult {
    r.vision_ms = 0.0;
    r
}

fn kinds(t: &Trials, kind: Kind, index: usize) -> Vec<&'static str> {
    let s = t.setup(kind, index).unwrap();
    t.plan(&s)
        .unwrap()
        .steps
        .iter()
        .map(|s| s.action.kind())
        .collect()
}

#[test]
fn twenty_trials_of_each_kind_mostly_succeed_with_the_default_preset() {
    let r = trials(None, 11)
        .run(
            Counts {
                detect: 20,
                insert: 20,
                remove: 20,
            },
            |_, _, _| {},
        )
        .unwrap();
    assert_eq!(r.preset, Preset::Default);
    assert_eq!(r.detect.trials, 20);
    assert!(r.detect.success >= 18, "{:#?}", r.detect.failures);
    assert!(r.insert.success >= 18, "{:#?}", r.insert.failures);
    assert!(r.remove.success >= 18, "{:#?}", r.remove.failures);
    // The tables count what was there: two buckets a trial, and tubes by column.
    for (table, trials) in [
        (&r.detect.table, 20),
        (&r.insert.table, 20),
        (&r.remove.table, 20),
    ] {
        assert_eq!(table.iter().map(|c| c.trials).sum::<usize>(), trials);
        for c in table.iter() {
            assert_eq!(c.detection.desired, 2 * c.trials);
            assert_eq!(c.identification.desired, c.tubes * c.trials);
        }
    }
    // An insertion starts with at most one tube in the rotor, a removal with at least one.
    assert_eq!(r.insert.table[2].trials, 0);
    assert_eq!(r.remove.table[0].trials, 0);
    // Every trial is counted once in the breakdown.
    for s in [&r.insert, &r.remove] {
        let b = &s.breakdown;
        let failed = [b.localization, b.identification, b.detection, b.hardware]
            .iter()
            .map(|x| x.total())
            .sum::<usize>();
        assert_eq!(b.success + failed, s.trials);
        assert_eq!(s.safe_stops + s.wrong_actions, failed);
        assert!(s.run_time.trials >= s.success);
        // The detect and the move take seconds of machine time, not nothing.
        assert!(s.run_time.average_s > 5.0, "{:?}", s.run_time);
    }
    assert!(r.detect.run_time.average_s > 0.5, "{:?}", r.detect.run_time);
    the_page_shows_the_results(&r);
}

/// `labrun trials --html`: the page, read back by an XML parser, holds the very counts of
/// the results beside the paper's, and each bar is as long as its value.
fn the_page_shows_the_results(r: &labrun::trials::Results) {
    let page = r.render_html();
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    let doc = roxmltree::Document::parse_with_options(&page, opts).expect("well-formed XHTML");
    assert!(doc.descendants().all(|n| n.tag_name().name() != "script"));
    let by_id = |id: &str| {
        doc.descendants()
            .find(|n| n.attribute("id") == Some(id))
            .unwrap_or_else(|| panic!("no #{id}"))
    };
    let cells = |row: roxmltree::Node| -> Vec<String> {
        row.children()
            .filter(|n| n.tag_name().name() == "td")
            .skip(1)
            .map(|n| n.text().unwrap_or("").to_owned())
            .collect()
    };
    let paper = labrun::trials::Paper::figures();
    for (id, table, paper) in [
        ("table-1", &r.detect.table, &paper.detect.table),
        ("table-2", &r.remove.table, &paper.remove.table),
        ("table-3", &r.insert.table, &paper.insert.table),
    ] {
        let t = by_id(id);
        let row = |class: &str, metric: &str| {
            t.children()
                .find(|n| {
                    n.attribute("class") == Some(class)
                        && n.attribute("data-metric") == Some(metric)
                })
                .unwrap_or_else(|| panic!("{id}: no {class} {metric} row"))
        };
        let ours: Vec<String> = table
            .iter()
            .flat_map(|c| {
                [
                    c.detection.actual.to_string(),
                    c.detection.desired.to_string(),
                ]
            })
            .collect();
        assert_eq!(cells(row("ours", "Detection")), ours, "{id}");
        let ours: Vec<String> = table
            .iter()
            .flat_map(|c| {
                [
                    c.identification.actual.to_string(),
                    c.identification.desired.to_string(),
                ]
            })
            .collect();
        assert_eq!(cells(row("ours", "Identification")), ours, "{id}");
        let theirs: Vec<String> = paper
            .iter()
            .flat_map(|c| [c.detection[0].to_string(), c.detection[1].to_string()])
            .collect();
        assert_eq!(cells(row("paper", "Detection")), theirs, "{id}");
    }
    // Every bar is as long as its value: one scale within a chart, and one scale across the
    // charts of rates, where a full bar is 100 %.
    let charts: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("bars"))
        .collect();
    assert_eq!(
        charts.len(),
        6,
        "two per experiment 2 table, one for 1, one for 3"
    );
    let mut rate_scales = Vec::new();
    for chart in charts {
        let bars: Vec<(f64, f64)> = chart
            .descendants()
            .filter(|n| n.attribute("class") == Some("bar"))
            .map(|n| {
                let f = |a: &str| n.attribute(a).unwrap().parse::<f64>().unwrap();
                (f("data-value"), f("width"))
            })
            .collect();
        let (v, w) = bars
            .iter()
            .copied()
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .expect("bars");
        assert!(v > 0.0);
        let k = w / v;
        for (value, width) in &bars {
            assert!(
                (width - value * k).abs() < 0.02,
                "{value} drawn {width}, scale {k}"
            );
        }
        if v <= 1.0 {
            rate_scales.push(k);
        }
    }
    assert!(rate_scales.len() >= 2, "{rate_scales:?}");
    assert!(
        rate_scales
            .iter()
            .all(|k| (k - rate_scales[0]).abs() < 0.05),
        "{rate_scales:?}"
    );
    // The success rates appear as the text does.
    let text = doc
        .root()
        .descendants()
        .filter_map(|n| n.text())
        .collect::<String>();
    assert!(text.contains(&format!("({} of {})", r.detect.success, r.detect.trials)));
}

#[test]
fn results_are_the_same_for_the_same_seed() {
    let (a, b) = (trials(None, 5), trials(None, 5));
    for i in 0..3 {
        assert_eq!(
            timeless_detect(a.detect(i).unwrap()),
            timeless_detect(b.detect(i).unwrap())
        );
        assert_eq!(
            timeless_move(a.insert(i).unwrap()),
            timeless_move(b.insert(i).unwrap())
        );
        assert_eq!(
            timeless_move(a.remove(i).unwrap()),
            timeless_move(b.remove(i).unwrap())
        );
    }
    // Another seed draws other trials.
    let m = benchtop();
    let differ = (0..10)
        .filter(|&i| {
            setup(&m, 5, Kind::Insert, i).unwrap() != setup(&m, 6, Kind::Insert, i).unwrap()
        })
        .count();
    assert_eq!(differ, 10);
}

#[test]
fn trial_i_is_the_same_however_many_trials_run() {
    // The paper's preset fails often enough for the failure lists to say which trial is which.
    let t = trials(Some(Preset::Paper), 3);
    let few = t
        .run(
            Counts {
                detect: 4,
                insert: 0,
                remove: 4,
            },
            |_, _, _| {},
        )
        .unwrap();
    let more = t
        .run(
            Counts {
                detect: 8,
                insert: 0,
                remove: 8,
            },
            |_, _, _| {},
        )
        .unwrap();
    assert!(!few.detect.failures.is_empty() || !few.remove.failures.is_empty());
    for (a, b) in [
        (&few.detect.failures, &more.detect.failures),
        (&few.remove.failures, &more.remove.failures),
    ] {
        let b: Vec<_> = b.iter().filter(|f| f.index < 4).cloned().collect();
        assert_eq!(*a, b);
    }
}

#[test]
fn the_executor_starts_from_the_bench_the_operator_set_up() {
    let t = trials(None, 1);
    let m = benchtop();
    let mut seen = [false; 3];
    for i in 0..40 {
        let ins = t.setup(Kind::Insert, i).unwrap();
        let rem = t.setup(Kind::Remove, i).unwrap();
        assert!(ins.tubes_present() <= 1 && (1..=2).contains(&rem.tubes_present()));
        // Tubes in the rotor together look different.
        let looks: Vec<&str> = rem
            .tubes
            .iter()
            .map(|x| x.color.as_deref().unwrap_or("clear"))
            .collect();
        assert!(looks.len() < 2 || looks[0] != looks[1], "{looks:?}");
        // The set-up steps are dropped: the run detects, does the one move, and the camera
        // confirms it before the end.
        let k = kinds(&t, Kind::Insert, i);
        if ins.tubes_present() == 0 {
            seen[0] = true;
            assert_eq!(k, ["home", "detect", "attach", "load", "detect", "park"]);
        } else {
            seen[1] = true;
            assert_eq!(k, ["home", "attach", "detect", "load", "detect", "park"]);
        }
        assert_eq!(
            kinds(&t, Kind::Remove, i),
            ["home", "attach", "detect", "unload", "detect", "park"]
        );
        // The detect expects what the world holds.
        let plan = t.plan(&rem).unwrap();
        let expect = plan
            .steps
            .iter()
            .find_map(|s| match &s.action {
                StepAction::Detect { expect } => Some(expect.clone()),
                _ => None,
            })
            .unwrap();
        for (b, want) in expect.iter().enumerate() {
            let held = rem.tubes.iter().find(|x| x.bucket == Some(b));
            assert_eq!(want.as_deref(), held.map(|x| x.name.as_str()));
        }
        let d = setup(&m, 1, Kind::Detect, i).unwrap();
        if d.tubes_present() == 2 {
            seen[2] = true;
        }
    }
    assert_eq!(seen, [true; 3]);
}

#[test]
fn a_failed_grip_is_a_hardware_fault_and_a_wrong_action() {
    let t = trials(None, 2).with_plant(Plant {
        fail_next_grip: true,
        ..Plant::default()
    });
    let mut moved = 0;
    for r in [t.insert(0), t.insert(1), t.remove(0), t.remove(1)] {
        let r = r.unwrap();
        if r.attempted {
            moved += 1;
            assert_eq!(r.outcome, Outcome::WrongAction, "{r:?}");
            assert_eq!(r.cause, Some(Cause::Hardware), "{r:?}");
            assert!(r.detail.contains("injected"), "{}", r.detail);
        }
    }
    assert!(moved >= 3);
}

#[test]
fn a_gripper_out_of_line_is_a_localization_failure() {
    let tight = Tolerances {
        removal_mm: 0.01,
        ..Tolerances::default()
    };
    let t = trials(None, 4).with_plant(Plant {
        tolerances: Some(tight),
        ..Plant::default()
    });
    let mut moved = 0;
    for i in 0..3 {
        let r = t.remove(i).unwrap();
        if r.attempted {
            moved += 1;
            assert_eq!(r.outcome, Outcome::WrongAction, "{r:?}");
            assert_eq!(r.cause, Some(Cause::Localization), "{r:?}");
            assert!(!r.localized);
            assert!(
                r.detail.contains("missed the tube `sample`"),
                "{}",
                r.detail
            );
        }
    }
    assert!(moved >= 2);
    // The same trials succeed with the world's own tolerances.
    let t = trials(None, 4);
    assert!((0..3).any(|i| t.remove(i).unwrap().outcome == Outcome::Success));
}

#[test]
fn the_paper_preset_takes_a_spurious_bucket_and_the_executor_stops_safely() {
    let t = trials(Some(Preset::Paper), 9).with_plant(Plant {
        spurious_bucket: true,
        ..Plant::default()
    });
    let spurious = (0..4)
        .filter(|&i| t.detect(i).unwrap().reading.spurious > 0)
        .count();
    assert!(
        spurious >= 3,
        "{spurious} of 4 frames with a spurious bucket"
    );
    let mut stops = 0;
    for i in 0..3 {
        let r = t.insert(i).unwrap();
        if r.cause == Some(Cause::Detection) {
            assert_eq!(r.outcome, Outcome::SafeStop, "{r:?}");
            assert!(!r.attempted);
            assert!(r.detail.contains("spurious bucket"), "{}", r.detail);
            stops += 1;
        }
    }
    assert!(stops >= 2);
}

use common::labrun;

#[test]
fn the_json_output_holds_every_table() {
    let o = labrun(&[
        "trials", "--detect", "2", "--insert", "2", "--remove", "2", "--seed", "3", "--json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["preset"], "default");
    assert_eq!(v["seed"], 3);
    for kind in ["detect", "insert", "remove"] {
        let k = &v[kind];
        assert_eq!(k["trials"], 2, "{kind}");
        let rate = k["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate));
        let table = k["table"].as_array().unwrap();
        assert_eq!(table.len(), 3);
        assert!(table[0]["detection"]["desired"].is_u64());
        assert_eq!(k["run_time"]["by_tubes"].as_array().unwrap().len(), 3);
        assert!(k["run_time"]["average_s"].as_f64().unwrap() > 0.0);
        assert!(v["paper"][kind]["average_run_time_s"].as_f64().unwrap() > 10.0);
    }
    assert!(v["insert"]["breakdown"]["localization"]["safe_stop"].is_u64());
    assert!(v["remove"]["table"][1]["localization"]["actual"].is_u64());
    assert!(v["detect"]["causes"]["spurious_bucket"].is_u64());
}

#[test]
fn the_text_output_has_the_papers_tables_and_bad_input_is_refused() {
    let o = labrun(&["trials", "--detect", "1", "--insert", "0", "--remove", "1"]);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8_lossy(&o.stdout);
    for want in [
        "Table I.",
        "Table II.",
        "Table III.",
        "Experiment 3: run time",
        "Localization failure",
        "Safe stop",
        "paper (20 trials)",
        "129.166",
    ] {
        assert!(text.contains(want), "no {want:?} in\n{text}");
    }
    // Not a terminal: no progress on stderr.
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(labrun(&["trials", "--detect", "-1"]).status.code(), Some(2));
    assert_eq!(labrun(&["trials", "--detect", "x"]).status.code(), Some(2));
    assert_eq!(
        labrun(&["trials", "--remove", "2000000"]).status.code(),
        Some(2)
    );
    assert_eq!(
        labrun(&["trials", "--preset", "best"]).status.code(),
        Some(2)
    );
    let o = labrun(&["trials", "--detect", "1", "--machine", "no_such_machine"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("labrun::machine::unknown"));
}

#[test]
fn the_simulated_camera_can_draw_with_the_second_renderer() {
    let t = trials(None, 5).with_family(labrun::sim::Family::Varied);
    let r = t
        .run(
            Counts {
                detect: 6,
                insert: 3,
                remove: 3,
            },
            |_, _, _| {},
        )
        .unwrap();
    assert_eq!(r.family, labrun::sim::Family::Varied);
    assert!(r.render_text().contains("camera frames drawn by `varied`"));
    assert!(r.insert.trials == 3 && r.remove.trials == 3);
}

#[test]
fn a_simulated_bench_draws_its_frames_with_the_family_it_is_given() {
    use labrun::sim::render::Conditions;
    use opencv::prelude::*;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let c = labrun::driver::compile_file(&root.join("protocols/minimal.proto"), None)
        .unwrap_or_else(|_| panic!("minimal.proto compiles"));
    for (family, name) in [
        (labrun::sim::Family::Labrun, "labrun"),
        (labrun::sim::Family::Varied, "varied"),
    ] {
        let bench = labrun::sim::SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, 3);
        bench.0.borrow_mut().family = family;
        let (img, truth) = bench.capture_with_truth().unwrap();
        assert_eq!(truth.family.as_deref(), Some(name));
        assert_eq!((img.cols(), img.rows()), (1280, 720));
    }
}

/// The benchtop with a light sticker on bucket 1's arm.
fn benchtop_marked() -> Machine {
    let text = builtin("benchtop").unwrap().replace(
        "  keep_out_radius: 85.5\n",
        "  keep_out_radius: 85.5\n  fiducial: {radius: 22, angle_deg: 0, size: 2.5, look: light}\n",
    );
    load_machine(&text).unwrap()
}

#[test]
fn identical_tubes_are_refused_on_a_plain_rotor_and_run_on_a_marked_one() {
    let counts = Counts {
        detect: 0,
        insert: 6,
        remove: 6,
    };
    // Every tube red. On the plain rotor, check refuses every trial with two tubes in the
    // rotor at once; the rest run, and none does the wrong thing.
    let plain = Trials::new(&benchtop(), None, 3)
        .unwrap()
        .with_identical_tubes(true);
    for i in 0..6 {
        let s = plain.setup(Kind::Remove, i).unwrap();
        assert!(s.tubes.iter().all(|t| t.color.as_deref() == Some("red")));
    }
    let r = plain.run(counts, |_, _, _| {}).unwrap();
    for (s, kind) in [(&r.insert, Kind::Insert), (&r.remove, Kind::Remove)] {
        let two = (0..6)
            .filter(|&i| {
                let setup = plain.setup(kind, i).unwrap();
                setup.tubes_present() + usize::from(kind == Kind::Insert) >= 2
            })
            .count();
        assert!(two > 0, "{kind}: no trial had two tubes to refuse");
        assert_eq!(s.refused, two, "{kind}: {s:?}");
        assert_eq!(s.wrong_actions, 0, "{kind}");
        assert_eq!(s.success + s.safe_stops + s.refused, s.trials, "{kind}");
    }
    // The same trials on a marked rotor all run, and every tube ends in its own bucket
    // (exactly: on a marked rotor no turn of the bucket labels is allowed).
    let marked = Trials::new(&benchtop_marked(), None, 3)
        .unwrap()
        .with_identical_tubes(true);
    let r = marked.run(counts, |_, _, _| {}).unwrap();
    for (s, kind) in [(&r.insert, "insert"), (&r.remove, "remove")] {
        assert_eq!(s.refused, 0, "{kind}: {s:?}");
        assert_eq!(s.wrong_actions, 0, "{kind}: {s:?}");
        assert!(s.success >= 5, "{kind}: {s:?}");
    }
    assert!(r.identical_tubes);
    assert!(r.render_text().contains("every tube red"));
}
