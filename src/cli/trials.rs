//! `labrun trials`: the paper's Experiments 1–3 on the simulated bench.

use std::io::IsTerminal;
use std::path::Path;

use clap::Args;

use super::vision::{FamilyArg, PresetArg};
use super::{emit, report, BenchArg, EXIT_INPUT};
use crate::diag::Source;
use crate::driver::resolve_machine;
use crate::trials::{Counts, Kind, Trials, MAX_TRIALS};

#[derive(Args, Debug)]
pub(crate) struct TrialsArgs {
    /// Detection and identification trials (Experiment 1).
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = count)]
    detect: usize,
    /// Insertion trials (Experiment 2).
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = count)]
    insert: usize,
    /// Removal trials (Experiment 2).
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = count)]
    remove: usize,
    /// The vision pipeline; the machine file's preset when not given.
    #[arg(long, value_enum)]
    preset: Option<PresetArg>,
    /// Which renderer draws the simulated camera's frames.
    #[arg(long, value_enum, default_value_t = FamilyArg::Labrun)]
    family: FamilyArg,
    /// Seed of the trials: the same seed, the same trials.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The tubes' looks: each tube in the rotor unlike the others, or every tube red, so
    /// that only the rotor's fiducial (`centrifuge.fiducial`) can tell them apart.
    #[arg(long, value_enum, default_value_t = TubesArg::Distinct)]
    tubes: TubesArg,
    /// Print the results as one JSON object.
    #[arg(long)]
    json: bool,
    /// Also write the results as one self-contained web page (Tables I–III beside the
    /// paper's figures, with bar charts) to this file.
    #[arg(long, value_name = "OUT")]
    html: Option<std::path::PathBuf>,
    #[command(flatten)]
    machine: BenchArg,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum TubesArg {
    /// Each tube in the rotor looks unlike the others (colour, or clear).
    Distinct,
    /// Every tube red.
    Identical,
}

fn count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= MAX_TRIALS => Ok(n),
        Ok(_) => Err(format!("at most {MAX_TRIALS} trials of a kind")),
        Err(_) => Err("a whole number of trials".to_owned()),
    }
}

pub(crate) fn run(a: TrialsArgs) -> u8 {
    let spec = a.machine.machine.as_deref().unwrap_or("benchtop");
    let machine = match resolve_machine(spec, Path::new(""), None, &Source::new("--machine", "")) {
        Ok(m) => m,
        Err(d) => {
            report(&d);
            return EXIT_INPUT;
        }
    };
    let counts = Counts {
        detect: a.detect,
        insert: a.insert,
        remove: a.remove,
    };
    let trials = match Trials::new(&machine, a.preset.map(Into::into), a.seed) {
        Ok(t) => t
            .with_family(a.family.into())
            .with_identical_tubes(a.tubes == TubesArg::Identical),
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    let tty = std::io::stderr().is_terminal();
    let progress = |kind: Kind, done: usize, total: usize| {
        if tty && (done % 100 == 0 || done == total) {
            eprintln!("labrun trials: {kind} {done} of {total}");
        }
    };
    let results = match trials.run(counts, progress) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    if let Some(out) = &a.html {
        let code = emit(&results.render_html(), Some(out));
        if code != super::EXIT_OK {
            return code;
        }
    }
    let text = if a.json {
        match serde_json::to_string_pretty(&results) {
            Ok(s) => s + "\n",
            Err(e) => {
                eprintln!("labrun: cannot write the results as JSON: {e}");
                return EXIT_INPUT;
            }
        }
    } else {
        results.render_text()
    };
    emit(&text, None)
}
