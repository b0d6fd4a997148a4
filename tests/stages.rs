//! Every protocol in `protocols/` is snapshot-tested at each stage: the plan (text and
//! JSON) and the G-code. A new protocol file gets snapshots without new code.

mod common;

use common::{rel, root};
use labrun::codegen::Options;
use labrun::driver::{compile_file, gcode};

fn compile(path: &std::path::Path) -> labrun::driver::Compiled {
    let rel = rel(path);
    std::env::set_current_dir(root()).expect("crate root");
    compile_file(&rel, None).unwrap_or_else(|d| {
        panic!(
            "{} does not compile:\n{}",
            rel.display(),
            d.render(common::SNAPSHOT_STYLE)
        )
    })
}

#[test]
fn plans() {
    insta::glob!("../protocols", "*.{proto,yaml}", |path| {
        let c = compile(path);
        assert!(
            c.warnings.is_empty(),
            "{}:\n{}",
            path.display(),
            c.warnings.render(common::SNAPSHOT_STYLE)
        );
        insta::assert_snapshot!(c.plan.render_text(&c.machine));
    });
}

#[test]
fn plans_as_json() {
    insta::glob!("../protocols", "*.{proto,yaml}", |path| {
        let c = compile(path);
        insta::assert_json_snapshot!(c.plan);
    });
}

#[test]
fn gcode_previews() {
    insta::glob!("../protocols", "*.{proto,yaml}", |path| {
        let c = compile(path);
        let program = gcode(&c, Options::default()).expect("G-code");
        insta::assert_snapshot!(program.render());
    });
}

#[test]
fn every_protocol_is_covered() {
    // Every protocol has a reviewed snapshot at every stage, and every stage snapshot has its
    // protocol: a protocol the glob missed, or one removed without its snapshots, fails.
    let stages = ["plans", "plans_as_json", "gcode_previews"];
    let protocols: Vec<String> = common::protocols()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        protocols.iter().any(|p| p == "dna_extraction.proto") && protocols.len() >= 5,
        "protocols/ holds the dna extraction and at least four more: {protocols:?}"
    );
    let mut want: Vec<String> = stages
        .iter()
        .flat_map(|s| {
            protocols
                .iter()
                .map(move |p| format!("stages__{s}@{p}.snap"))
        })
        .collect();
    want.sort();
    let mut have: Vec<String> = std::fs::read_dir(root().join("tests/snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n.ends_with(".snap")
                && stages
                    .iter()
                    .any(|s| n.starts_with(&format!("stages__{s}@")))
        })
        .collect();
    have.sort();
    assert_eq!(
        have, want,
        "stage snapshots and protocols/ must match one to one"
    );
}

#[test]
fn yaml_twins_give_the_same_plan() {
    let mut twins = 0;
    for yaml in common::protocols()
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "yaml" || e == "yml"))
    {
        let proto = yaml.with_extension("proto");
        assert!(
            proto.exists(),
            "{} has no .proto twin",
            rel(&yaml).display()
        );
        let a = compile(&proto);
        let b = compile(&yaml);
        let (pa, pb) = (
            common::without_positions(&a.plan),
            common::without_positions(&b.plan),
        );
        assert_eq!(
            pa,
            pb,
            "{} and its twin lower to different plans",
            rel(&yaml).display()
        );
        // And so the G-code is the same, but for the protocol line numbers in comments.
        let strip = |s: String| {
            s.lines()
                .filter(|l| !l.starts_with(';'))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert_eq!(
            strip(gcode(&a, Options::default()).unwrap().render()),
            strip(gcode(&b, Options::default()).unwrap().render())
        );
        twins += 1;
    }
    assert!(twins >= 1, "the DNA extraction has a YAML twin");
}

#[test]
fn added_steps_are_marked_and_physics_is_respected() {
    use labrun::plan::{AddedReason, StepAction};
    for path in common::protocols() {
        let c = compile(&path);
        let steps = &c.plan.steps;
        let name = rel(&path).display().to_string();
        assert!(
            matches!(steps[0].action, StepAction::Home),
            "{name}: the plan starts by homing"
        );
        let mut rotor_known = false;
        let mut parked = false;
        for s in steps {
            match &s.action {
                StepAction::Detect { .. } => rotor_known = true,
                StepAction::Spin { .. } => {
                    assert!(
                        parked,
                        "{name} line {}: spins with the gantry over the rotor",
                        s.line
                    );
                    rotor_known = false;
                }
                StepAction::Pause { .. } => rotor_known = false,
                StepAction::Load { .. } | StepAction::Unload { .. } => {
                    assert!(
                        rotor_known,
                        "{name} line {}: touches the rotor without a fresh detect",
                        s.line
                    );
                }
                _ => {}
            }
            parked = match &s.action {
                StepAction::Park => true,
                StepAction::Spin { .. }
                | StepAction::Wait { .. }
                | StepAction::Pause { .. }
                | StepAction::Fill { .. }
                | StepAction::Place { .. } => parked,
                _ => false,
            };
            if let Some(reason) = s.added {
                let expected = match &s.action {
                    StepAction::Home => matches!(reason, AddedReason::HomeAtStart),
                    StepAction::AttachTool => matches!(reason, AddedReason::AttachTool),
                    StepAction::Detect { .. } => matches!(
                        reason,
                        AddedReason::RotorNotSeen
                            | AddedReason::RotorMovedBySpin
                            | AddedReason::RotorMovedByOperator
                            | AddedReason::VerifyBeforeSpin
                            | AddedReason::VerifyAtEnd
                    ),
                    StepAction::Park => matches!(
                        reason,
                        AddedReason::ClearBeforeSpin | AddedReason::ParkAtEnd
                    ),
                    _ => false,
                };
                assert!(expected, "{name}: {:?} added for {reason:?}", s.action);
            }
        }
        assert!(
            matches!(steps.last().map(|s| &s.action), Some(StepAction::Park)),
            "{name}: ends parked"
        );
    }
}
