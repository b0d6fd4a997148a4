//! Every protocol runs end to end on the simulated bench with vision in the loop, seeded,
//! and ends with every tube where the plan says.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use labrun::driver::compile_file;
use labrun::exec::Executor;
use labrun::plan::StepAction;
use labrun::sim::render::Conditions;
use labrun::sim::SimBench;
use labrun::sim::{Config, Firmware, World, WorldConfig};

fn run(
    protocol: &str,
    seed: u64,
    conditions: Conditions,
) -> (
    labrun::exec::RunReport,
    Vec<(String, Option<labrun::plan::Place>)>,
    usize,
) {
    std::env::set_current_dir(common::root()).unwrap();
    let c = compile_file(std::path::Path::new(protocol), None)
        .unwrap_or_else(|d| panic!("{}", d.render(common::SNAPSHOT_STYLE)));
    let bench = SimBench::for_plan(&c.machine, &c.plan, conditions, seed);
    let operator = bench.operator(|_| {});
    let mut ex = Executor::new(&c.plan, &c.machine, bench.clone(), bench.clone(), operator);
    let report = ex.run().unwrap_or_else(|e| panic!("{protocol}: {e}"));
    let b = bench.0.borrow();
    let (ledger, expected) = common::world_and_protocol_ends(&c, &b);
    assert_eq!(
        ledger, expected,
        "{protocol}: the world's ledger differs from the plan's"
    );
    (report, ledger, b.world.faults().len())
}

#[test]
fn every_protocol_runs_on_the_simulator() {
    let all = common::protocols();
    assert!(all.len() >= 7, "{all:?}");
    for p in all {
        let p = common::rel(&p).to_string_lossy().into_owned();
        let (report, _, faults) = run(&p, 7, Conditions::Hard);
        assert_eq!(faults, 0, "{p}");
        // One accepted frame per detect, and no more than three frames for any.
        assert_eq!(report.rotor_angles_deg.len(), detects(&p), "{p}");
        assert!(report.captures <= 3 * detects(&p), "{p}");
        assert!(report.machine_time_s > 0.0);
    }
}

fn detects(protocol: &str) -> usize {
    let c = compile_file(std::path::Path::new(protocol), None).unwrap();
    c.plan
        .steps
        .iter()
        .filter(|s| matches!(s.action, StepAction::Detect { .. }))
        .count()
}

#[test]
fn a_failed_grip_is_caught_at_the_next_detect_and_the_run_stops() {
    std::env::set_current_dir(common::root()).unwrap();
    let c = compile_file(std::path::Path::new("protocols/minimal.proto"), None).unwrap();
    let fw = Firmware::with_config(&c.machine, Config::new(1));
    let mut world = World::from_plan(&c.machine, &c.plan, WorldConfig::new(1));
    world.fail_next_grip();
    let bench = SimBench::from(labrun::sim::Bench::new(
        c.machine.clone(),
        fw,
        world,
        Conditions::Clean,
        1,
    ));
    let mut ex = Executor::new(
        &c.plan,
        &c.machine,
        bench.clone(),
        bench.clone(),
        |_: &StepAction| Ok(()),
    );
    let err = ex.run().expect_err("the sample never reached its bucket");
    let text = err.to_string();
    assert!(
        text.contains("bucket 1 should hold `sample` but shows empty"),
        "{text}"
    );
    // The world still knows where every tube is.
    let b = bench.0.borrow();
    assert_eq!(b.world.ledger().len(), 2);
    assert!(b
        .world
        .faults()
        .iter()
        .any(|f| format!("{:?}", f.kind).contains("Grip")));
}
