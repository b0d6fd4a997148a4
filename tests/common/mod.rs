//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
#[cfg(feature = "sim-server")]
use std::process::{Command, Output};

use labrun::diag::{Diagnostics, Style};
use labrun::driver::compile_file;
use labrun::plan::Plan;

/// Snapshots render diagnostics without colour, at a fixed width.
pub const SNAPSHOT_STYLE: Style = Style::Plain { width: 80 };

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A path relative to the crate root, as the tests name files (never a machine's path).
pub fn rel(path: &Path) -> PathBuf {
    path.strip_prefix(root()).unwrap_or(path).to_path_buf()
}

/// The protocols every stage is snapshot-tested on: `protocols/*.proto` and `*.yaml`.
pub fn protocols() -> Vec<PathBuf> {
    protocols_in("protocols")
}

/// The `.proto`, `.yaml` and `.yml` files in a folder of the crate, sorted.
pub fn protocols_in(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
        .unwrap_or_else(|e| panic!("{dir}/: {e}"))
        .map(|e| e.expect("readable entry").path())
        .filter(|p| {
            p.is_file()
                && matches!(
                    p.extension().and_then(|e| e.to_str()),
                    Some("proto" | "yaml" | "yml")
                )
        })
        .collect();
    v.sort();
    v
}

/// The code a fixture expects, from its first line `# expect: labrun::…`. The line may
/// follow a byte-order mark, end in CR alone, or be UTF-16 (a fixture saved so on purpose).
pub fn expected_code(bytes: &[u8]) -> Option<String> {
    let text = if bytes.starts_with(&[0xFF, 0xFE]) {
        let units = bytes
            .chunks_exact(2)
            .map(|p| u16::from_le_bytes([p[0], p[1]]));
        char::decode_utf16(units)
            .map(|c| c.unwrap_or(char::REPLACEMENT_CHARACTER))
            .collect()
    } else {
        String::from_utf8_lossy(bytes).into_owned()
    };
    text.trim_start_matches('\u{FEFF}')
        .split(['\n', '\r'])
        .next()?
        .strip_prefix("# expect:")
        .map(|c| c.trim().to_owned())
}

/// Compiles a fixture (a path relative to the crate root, which must be the current
/// directory) that must be refused; its diagnostics, and them rendered as snapshots are.
pub fn refused(rel: &Path) -> (Diagnostics, String) {
    match compile_file(rel, None) {
        Ok(c) => panic!(
            "{} compiled ({} steps) but should not",
            rel.display(),
            c.plan.steps.len()
        ),
        Err(d) => {
            let rendered = d.render(SNAPSHOT_STYLE);
            assert!(!rendered.contains('\u{1b}'), "snapshots carry no colour");
            (d, rendered)
        }
    }
}

/// A plan with everything that depends on where the text stood removed, so that the two
/// front ends' plans compare equal when they mean the same.
pub fn without_positions(plan: &Plan) -> Plan {
    let mut p = plan.clone();
    for s in &mut p.steps {
        s.span = Default::default();
        s.line = 0;
    }
    for t in &mut p.tubes {
        t.span = Default::default();
    }
    for b in &mut p.blocks {
        b.span = Default::default();
    }
    p
}

#[cfg(feature = "sim-server")]
/// Runs the labrun binary from the crate root, without colour.
pub fn labrun(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labrun"))
        .args(args)
        .current_dir(root())
        .env("NO_COLOR", "1")
        .output()
        .expect("the labrun binary runs")
}

#[cfg(feature = "sim-server")]
/// Runs the labrun binary from the crate root, without colour: its exit code, stdout and
/// stderr.
pub fn labrun_in(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(root())
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .expect("the labrun binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[cfg(feature = "sim-server")]
/// The run folder (the one with a journal) under `runs`.
pub fn run_dir(runs: &Path) -> Option<PathBuf> {
    std::fs::read_dir(runs)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.join("journal.jsonl").is_file())
}

#[cfg(feature = "sim-server")]
/// A protocol run to its end on the in-process simulator: its folder and its journal, as
/// lines and as JSON records.
pub struct CleanRun {
    pub dir: PathBuf,
    pub lines: Vec<String>,
    pub records: Vec<serde_json::Value>,
}

#[cfg(feature = "sim-server")]
impl CleanRun {
    /// Runs `protocol` (a path from the crate root) with its run folder under `runs`.
    pub fn of(protocol: &str, runs: &Path) -> CleanRun {
        Self::on(protocol, None, runs)
    }

    /// The same on the machine `machine` (a machine YAML file) rather than the protocol's.
    pub fn on(protocol: &str, machine: Option<&Path>, runs: &Path) -> CleanRun {
        let mut args: Vec<&std::ffi::OsStr> =
            vec![protocol.as_ref(), "--runs".as_ref(), runs.as_os_str()];
        if let Some(m) = machine {
            args.extend(["--machine".as_ref(), m.as_os_str()]);
        }
        let (code, _, err) = labrun_in(&args);
        assert_eq!(code, 0, "{err}");
        let dir = run_dir(runs).expect("the run has a folder");
        let text = std::fs::read_to_string(dir.join("journal.jsonl")).unwrap();
        let lines: Vec<String> = text.lines().map(str::to_owned).collect();
        let records = lines
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        CleanRun {
            dir,
            lines,
            records,
        }
    }

    /// A run folder at `dir` whose journal is this run's cut off after record `cut`: what a
    /// SIGKILL there leaves, since every record is synced as it is written.
    pub fn cut(&self, dir: &Path, cut: usize) -> PathBuf {
        std::fs::create_dir_all(dir.join("frames")).unwrap();
        std::fs::copy(self.dir.join("plan.json"), dir.join("plan.json")).unwrap();
        let mut journal = self.lines[..=cut].join("\n");
        journal.push('\n');
        std::fs::write(dir.join("journal.jsonl"), journal).unwrap();
        dir.to_path_buf()
    }

    /// The ledger the run ended with.
    pub fn end_ledger(&self) -> serde_json::Value {
        let end = self.records.last().expect("the journal has records");
        assert_eq!(end["ev"], "end");
        end["ledger"].clone()
    }
}

#[cfg(feature = "sim-server")]
/// Sends SIGINT to a child process, as Ctrl-C at its terminal would.
pub fn interrupt(child: &std::process::Child) {
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("the child can be signalled");
}

#[cfg(feature = "sim-server")]
/// `protocol` compiled, and a simulated bench for it (hard conditions) to serve.
pub fn bench_for_protocol(
    protocol: &str,
    seed: u64,
) -> (
    labrun::driver::Compiled,
    std::sync::Arc<std::sync::Mutex<labrun::sim::Bench>>,
) {
    bench_in(protocol, seed, labrun::sim::render::Conditions::Hard)
}

#[cfg(feature = "sim-server")]
/// `protocol` compiled, and a simulated bench for it whose camera draws frames in
/// `conditions`.
pub fn bench_in(
    protocol: &str,
    seed: u64,
    conditions: labrun::sim::render::Conditions,
) -> (
    labrun::driver::Compiled,
    std::sync::Arc<std::sync::Mutex<labrun::sim::Bench>>,
) {
    bench_on(protocol, None, seed, conditions)
}

#[cfg(feature = "sim-server")]
/// The same on the machine `machine` (a machine YAML file) rather than the protocol's.
pub fn bench_on(
    protocol: &str,
    machine: Option<&Path>,
    seed: u64,
    conditions: labrun::sim::render::Conditions,
) -> (
    labrun::driver::Compiled,
    std::sync::Arc<std::sync::Mutex<labrun::sim::Bench>>,
) {
    let machine = machine.map(|m| m.to_str().expect("a UTF-8 path"));
    let c = labrun::driver::compile_file(&root().join(protocol), machine).expect("it compiles");
    let bench = std::sync::Arc::new(std::sync::Mutex::new(labrun::sim::Bench::for_plan(
        &c.machine, &c.plan, conditions, seed,
    )));
    (c, bench)
}

#[cfg(feature = "sim-server")]
/// A protocol's bench served on a pty at `link`, as `labrun sim serve` serves it
/// (fast-forward, no link faults): the compiled protocol, the bench (to look at its world)
/// and the server.
pub fn serve_protocol(
    protocol: &str,
    link: PathBuf,
    seed: u64,
    faults: labrun::sim::link::LinkFaults,
    marlin: bool,
) -> (
    labrun::driver::Compiled,
    std::sync::Arc<std::sync::Mutex<labrun::sim::Bench>>,
    labrun::server::pty::PtyServer,
) {
    let (c, bench) = bench_for_protocol(protocol, seed);
    let server = serve_bench(&c, &bench, link, seed, faults, marlin);
    (c, bench, server)
}

#[cfg(feature = "sim-server")]
/// `bench`, for the compiled protocol `c`, served on a pty at `link` as [`serve_protocol`]
/// serves it.
pub fn serve_bench(
    c: &labrun::driver::Compiled,
    bench: &std::sync::Arc<std::sync::Mutex<labrun::sim::Bench>>,
    link: PathBuf,
    seed: u64,
    faults: labrun::sim::link::LinkFaults,
    marlin: bool,
) -> labrun::server::pty::PtyServer {
    labrun::server::pty::serve(
        bench.clone(),
        labrun::server::pty::PtyOptions {
            link,
            faults,
            realtime: false,
            seed: seed + 4,
            plan: Some(c.plan.clone()),
            marlin,
        },
    )
    .expect("the pty server starts")
}

/// Each tube and its place.
pub type Places = Vec<(String, Option<labrun::plan::Place>)>;

#[cfg(feature = "sim-server")]
/// Where every tube is in a simulated world, as `(tube, place)`.
pub fn world_places(world: &labrun::sim::World) -> Places {
    world
        .ledger()
        .into_iter()
        .map(|(n, l)| (n, l.to_place()))
        .collect()
}

#[cfg(feature = "sim-server")]
/// Where the protocol says every tube ends, as `(tube, place)`.
pub fn protocol_ends(c: &labrun::driver::Compiled) -> Places {
    c.plan
        .final_locations
        .iter()
        .map(|(n, p)| (n.clone(), Some(p.clone())))
        .collect()
}

#[cfg(feature = "sim-server")]
/// Where every tube is in the simulated world, and where the protocol says it ends, as
/// `(tube, place)` lists to compare.
pub fn world_and_protocol_ends(
    c: &labrun::driver::Compiled,
    bench: &labrun::sim::Bench,
) -> (Places, Places) {
    (world_places(&bench.world), protocol_ends(c))
}

#[cfg(feature = "sim-server")]
/// Serial timeouts short enough for tests of a board that never answers.
pub fn fast_serial() -> labrun::backend::serial::SerialOptions {
    use std::time::Duration;
    labrun::backend::serial::SerialOptions {
        timeouts: labrun::backend::serial::Timeouts {
            base: Duration::from_millis(150),
            motion: Duration::from_millis(300),
            wait: Duration::from_secs(2),
        },
        reconnect: Duration::from_millis(300),
        ..labrun::backend::serial::SerialOptions::default()
    }
}

#[cfg(feature = "sim-server")]
pub mod stop;

/// Where a clean run of `plan` puts every tube: each tube and its place, as the ledger and
/// the page print them.
#[allow(dead_code)]
pub fn final_places(plan: &Plan) -> Vec<(String, String)> {
    plan.final_locations
        .iter()
        .map(|(t, p)| (t.clone(), p.to_string()))
        .collect()
}

/// The journal's index of the acknowledged grip on the first loaded tube: a run cut off
/// there left the tube in the gripper.
#[allow(dead_code)]
pub fn grip_on_first_load(records: &[serde_json::Value]) -> usize {
    let load = records
        .iter()
        .find(|r| r["ev"] == "step" && r["action"] == "load")
        .map(|r| r["step"].clone())
        .expect("the run loads a tube");
    records
        .iter()
        .position(|r| r["ev"] == "ack" && r["step"] == load && r["gcode"] == "M280 P0 S20")
        .expect("the load grips its tube")
}
