//! The simulated world driven by the simulated firmware: dry-run G-code streamed through the
//! board, its events applied to the world, and the world's ledger against the plan.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use labrun::codegen::Options;
use labrun::driver::{compile_file, gcode, Compiled};
use labrun::machine::{builtin, load_machine};
use labrun::sim::{Config, FaultKind, Firmware, Location, ReplyKind, World, WorldConfig};

fn compile(name: &str) -> Compiled {
    let path = common::root().join("protocols").join(name);
    compile_file(&path, None).expect("the protocol compiles")
}

fn send(fw: &mut Firmware, line: &str) {
    let r = fw.line(line);
    assert_eq!(r.kind, ReplyKind::Ok, "{line}: {:?}", r.text);
    // The operator acknowledges every message at once.
    if fw.message_box().is_some() {
        fw.acknowledge();
    }
}

/// Streams a plan step by step, as an executor would: each step's G-code is generated with
/// the rotor angle `rotor(world)` (the true angle: what perfect vision would report), the
/// operator's steps are applied to the world, and the world reads the board's events after
/// every step. `hook` runs before each step with its index.
fn run(
    c: &Compiled,
    fw: &mut Firmware,
    w: &mut World,
    rotor: impl Fn(&World) -> f64,
    mut hook: impl FnMut(usize, &mut World),
) {
    let opts = |w: &World| Options {
        rotor_deg: rotor(w),
    };
    let first = gcode(c, opts(w)).expect("G-code");
    for l in first.header().filter(|l| !l.code.is_empty()) {
        send(fw, l.code);
    }
    w.apply(fw);
    for k in 0..first.steps().len() {
        hook(k, w);
        let program = gcode(c, opts(w)).expect("G-code");
        let step = &program.steps()[k];
        w.operator_step(&c.plan.steps[step.step].action)
            .expect("the operator's step");
        for l in program.step_lines(step).filter(|l| !l.code.is_empty()) {
            send(fw, l.code);
        }
        w.apply(fw);
    }
    for l in first.footer().filter(|l| !l.code.is_empty()) {
        send(fw, l.code);
    }
    w.apply(fw);
}

fn exact_run(c: &Compiled, seed: u64) -> World {
    let mut fw = Firmware::with_config(&c.machine, Config::exact(seed));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(seed));
    run(c, &mut fw, &mut w, World::true_rotor_deg, |_, _| {});
    w
}

fn kinds(w: &World) -> Vec<FaultKind> {
    w.faults().iter().map(|f| f.kind).collect()
}

#[test]
fn the_minimal_dry_run_ends_with_the_plans_final_locations() {
    let c = compile("minimal.proto");
    let w = exact_run(&c, 3);
    assert!(w.faults().is_empty(), "{:#?}", w.faults());
    assert_eq!(common::world_places(&w), common::protocol_ends(&c));
    assert_eq!(w.spins().len(), 1);
    let s = w.spins()[0];
    assert!((s.powered_s(0.0) - 34.0).abs() < 1e-6, "{s:?}");
    assert!(s.stopped_at.is_some());
    assert!(!w.is_turning());
    assert!(w.held().is_none());
}

#[test]
fn every_protocol_runs_clean_with_the_true_rotor_angle() {
    let mut ran = 0;
    for path in common::protocols() {
        if path.extension().is_some_and(|e| e != "proto") {
            continue;
        }
        let c = compile_file(&path, None).expect("the protocol compiles");
        let w = exact_run(&c, 11);
        let name = common::rel(&path);
        assert!(
            w.faults().is_empty(),
            "{}: {:#?}",
            name.display(),
            w.faults()
        );
        assert_eq!(
            common::world_places(&w),
            common::protocol_ends(&c),
            "{}",
            name.display()
        );
        assert!(!w.spins().is_empty(), "{}", name.display());
        ran += 1;
    }
    assert!(ran >= 4, "{ran} protocols");
}

#[test]
fn the_rotor_stands_somewhere_new_after_the_spin_unless_it_is_stuck() {
    let c = compile("minimal.proto");
    let mut angles = Vec::new();
    for stuck in [false, true] {
        let mut fw = Firmware::with_config(&c.machine, Config::exact(5));
        let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(5).rotor_at(30.0));
        w.set_stuck_rotor(stuck);
        run(&c, &mut fw, &mut w, World::true_rotor_deg, |_, _| {});
        assert!(w.faults().is_empty(), "{:#?}", w.faults());
        angles.push(w.true_rotor_deg());
    }
    assert_ne!(angles[0], 30.0);
    assert_eq!(angles[1], 30.0);
}

#[test]
fn a_rotor_angle_off_by_two_degrees_inserts_but_cannot_remove() {
    // 2° at the 40 mm bucket radius is 1.40 mm: inside the insertion tolerance (2.0 mm),
    // outside the removal tolerance (0.8 mm), as the paper found.
    let c = compile("minimal.proto");
    let mut fw = Firmware::with_config(&c.machine, Config::exact(2));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(2));
    run(&c, &mut fw, &mut w, |w| w.true_rotor_deg() + 2.0, |_, _| {});
    assert_eq!(kinds(&w), [FaultKind::MissedGrip, FaultKind::MissedGrip]);
    assert!(
        w.faults()[0].message.contains("by 1.40 mm"),
        "{}",
        w.faults()[0].message
    );
    assert_eq!(
        w.ledger(),
        [
            ("sample".to_owned(), Location::Bucket(0)),
            ("balance".to_owned(), Location::Bucket(1)),
        ]
    );
    // One degree (0.70 mm) still works.
    let mut fw = Firmware::with_config(&c.machine, Config::exact(2));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(2));
    run(&c, &mut fw, &mut w, |w| w.true_rotor_deg() + 1.0, |_, _| {});
    assert!(w.faults().is_empty(), "{:#?}", w.faults());
    assert_eq!(common::world_places(&w), common::protocol_ends(&c));
}

#[test]
fn a_wrong_rotor_angle_drops_tubes_but_never_loses_one() {
    // The dry run's nominal angle (0°) against a rotor standing at 90°.
    let c = compile("minimal.proto");
    let program = gcode(&c, Options { rotor_deg: 0.0 }).expect("G-code");
    let mut fw = Firmware::with_config(&c.machine, Config::exact(1));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(1).rotor_at(90.0));
    for l in program.commands() {
        send(&mut fw, l);
    }
    w.apply(&fw);
    let k = kinds(&w);
    assert!(k.contains(&FaultKind::DroppedTube), "{k:?}");
    assert!(k.contains(&FaultKind::LooseTube), "{k:?}");
    assert!(k.contains(&FaultKind::MissedGrip), "{k:?}");
    let ledger = w.ledger();
    assert_eq!(ledger.len(), 2);
    for (name, at) in &ledger {
        assert!(
            matches!(at, Location::Dropped { on_rotor: true, .. }),
            "{name}: {at}"
        );
    }
    assert!(w.held().is_none());
}

#[test]
fn an_unbalanced_load_then_power_on_is_a_fault() {
    let c = compile("minimal.proto");
    let spin = c
        .plan
        .steps
        .iter()
        .position(|s| matches!(s.action, labrun::plan::StepAction::Spin { .. }))
        .expect("a spin step");
    let mut fw = Firmware::with_config(&c.machine, Config::exact(4));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(4));
    // Someone tops up the balance tube behind the planner's back.
    run(&c, &mut fw, &mut w, World::true_rotor_deg, |k, w| {
        if k == spin {
            w.fill("balance", 1500.0).expect("fill");
        }
    });
    assert_eq!(kinds(&w), [FaultKind::Unbalanced]);
    assert!(
        w.faults()[0].message.contains("unbalanced by 0.50 g"),
        "{}",
        w.faults()[0].message
    );
    // The world still knows where everything is.
    assert_eq!(common::world_places(&w), common::protocol_ends(&c));
}

#[test]
fn power_on_with_the_gantry_over_the_rotor_is_a_fault() {
    let m = load_machine(builtin("benchtop").unwrap()).unwrap();
    let mut fw = Firmware::with_config(&m, Config::exact(0));
    let mut w = World::new(&m, WorldConfig::new(0));
    for l in [
        "M950 P0 C\"fan2\"",
        "G28",
        "G1 Z160 F1200",
        "G1 X150 Y150 F6000",
        "G1 Z100 F1200",
        "M42 P0 S1",
        "G4 S5",
        "M42 P0 S0",
    ] {
        send(&mut fw, l);
    }
    w.apply(&fw);
    assert_eq!(kinds(&w), [FaultKind::GantryNotClear]);
    assert!(
        w.faults()[0].message.contains("over the rotor"),
        "{}",
        w.faults()[0].message
    );
    // The same at safe height is clear.
    let mut fw = Firmware::with_config(&m, Config::exact(0));
    let mut w = World::new(&m, WorldConfig::new(0));
    for l in [
        "M950 P0 C\"fan2\"",
        "G28",
        "G1 Z160 F1200",
        "G1 X150 Y150 F6000",
        "M42 P0 S1",
    ] {
        send(&mut fw, l);
    }
    w.apply(&fw);
    assert!(w.faults().is_empty(), "{:#?}", w.faults());
    assert!(w.is_powered());
}

#[test]
fn the_firmwares_noise_within_tolerance_still_succeeds() {
    let c = compile("minimal.proto");
    for seed in 0..5 {
        let mut fw = Firmware::with_config(&c.machine, Config::new(seed));
        let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(seed));
        run(&c, &mut fw, &mut w, World::true_rotor_deg, |_, _| {});
        assert!(w.faults().is_empty(), "seed {seed}: {:#?}", w.faults());
        assert_eq!(
            common::world_places(&w),
            common::protocol_ends(&c),
            "seed {seed}"
        );
    }
}

#[test]
fn noise_beyond_tolerance_faults_without_losing_a_tube() {
    let c = compile("minimal.proto");
    let mut cfg = Config::new(9);
    cfg.noise_sigma = [1.5, 1.5, 0.05, 0.05];
    let mut fw = Firmware::with_config(&c.machine, cfg);
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(9));
    run(&c, &mut fw, &mut w, World::true_rotor_deg, |_, _| {});
    assert!(!w.faults().is_empty());
    assert_eq!(w.ledger().len(), 2);
}

#[test]
fn an_injected_grip_failure_leaves_the_tube_in_its_slot() {
    let c = compile("minimal.proto");
    let mut fw = Firmware::with_config(&c.machine, Config::exact(6));
    let mut w = World::from_plan(&c.machine, &c.plan, WorldConfig::new(6));
    w.fail_next_grip();
    run(&c, &mut fw, &mut w, World::true_rotor_deg, |_, _| {});
    let k = kinds(&w);
    assert_eq!(k[0], FaultKind::InjectedGripFailure);
    // The sample never left A1; the unload then finds bucket 1 empty and misses.
    assert_eq!(w.tube("sample").unwrap().location.to_string(), "rack.A1");
    assert!(k.contains(&FaultKind::Unbalanced), "{k:?}");
}
