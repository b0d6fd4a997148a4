//! `labrun FILE`: the protocol on the simulated bench, with vision in the loop.

use std::collections::BTreeMap;
use std::path::Path;

use super::{compile, EXIT_ABORTED, EXIT_OK};
use crate::backend::SimBench;
use crate::exec::Executor;
use crate::units::Duration;
use crate::vision::render::Conditions;

pub(crate) fn run(file: &Path, machine: Option<&str>, seed: u64) -> u8 {
    let c = match compile(file, machine) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, seed);
    let operator = bench.operator(|message| eprintln!("operator: {message}"));
    eprintln!(
        "labrun: running {} on the simulated bench `{}` (seed {seed})",
        file.display(),
        c.machine.name
    );
    let mut ex = Executor::new(&c.plan, &c.machine, bench.clone(), bench.clone(), operator);
    let result = ex.run();
    let b = bench.0.borrow();
    let code = match result {
        Ok(report) => {
            let mut by_kind: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
            for (s, t) in c.plan.steps.iter().zip(&report.step_times_s) {
                let e = by_kind.entry(s.action.kind()).or_default();
                e.0 += 1;
                e.1 += t;
            }
            println!(
                "ran {} steps in {} of machine time",
                report.steps,
                Duration(report.machine_time_s.round()).human()
            );
            for (k, (n, t)) in &by_kind {
                println!("  {k:10} {n:3} × {:6.1} s = {:7.1} s", t / *n as f64, t);
            }
            let mean_ms =
                report.vision_ms.iter().sum::<f64>() / report.vision_ms.len().max(1) as f64;
            println!(
                "vision: {} frames, {:.2} ms each on average",
                report.captures, mean_ms
            );
            EXIT_OK
        }
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            EXIT_ABORTED
        }
    };
    println!("tubes:");
    for (name, at) in b.world.ledger() {
        println!("  {name:12} {at}");
    }
    for f in b.world.faults() {
        eprintln!("fault at {:.1} s: {}", f.at, f.message);
    }
    code
}
