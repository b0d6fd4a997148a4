//! The command line. Thin: it parses arguments, calls the driver, prints, and maps outcomes
//! to the exit codes in DESIGN.md (0 ok, 1 protocol or input error, 2 usage, 3 run aborted,
//! 130 interrupted).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

/// Writes a line to stderr and ignores a closed stream: a run must not stop half way
/// because the terminal or the pipe it wrote to went away (`eprintln!` would panic).
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}
pub(crate) use say;

mod link;
mod resume;
mod serve;
pub(crate) mod simulate;
mod trials;
mod vision;

use crate::codegen;
use crate::diag::{Diagnostics, Style};
use crate::driver::{self, Compiled};

pub const EXIT_OK: u8 = 0;
pub const EXIT_INPUT: u8 = 1;
pub const EXIT_USAGE: u8 = 2;
pub const EXIT_ABORTED: u8 = 3;
pub const EXIT_INTERRUPTED: u8 = 130;

/// A flag that SIGINT and SIGTERM set, for a run to stop safely at its next line.
pub(crate) fn stop_flag() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, flag.clone());
    }
    flag
}

#[derive(Parser, Debug)]
#[command(
    name = "labrun",
    version,
    about = "Run lab protocols on a bench-top gantry that tends a centrifuge",
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args, Debug)]
struct RunArgs {
    /// The protocol to run (.proto, or .yaml/.yml).
    file: Option<PathBuf>,
    /// Print the G-code preview instead of running.
    #[arg(long)]
    dry_run: bool,
    /// Seed of the simulated bench (rotor angles, lighting, noise): the same seed, the same run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run on the wall clock (a spin takes as long as it says) instead of fast-forward.
    #[arg(long)]
    realtime: bool,
    /// Who answers the operator steps (pause, fill, place). `terminal`: a person, who
    /// presses Enter on stdin once the step is done, or closes a pause's box on the Duet's
    /// panel (the end of stdin stops the run safely).
    /// `auto`: the simulated operator answers at once, and says so (a simulated bench only).
    /// Default: `terminal` when stdin is a terminal and the run is on real hardware
    /// (`--camera DEVICE`) or `--realtime`; `auto` otherwise.
    #[arg(long, value_enum, value_name = "WHO")]
    operator: Option<OperatorArg>,
    /// The vision pipeline; the machine file's preset when not given.
    #[arg(long, value_enum, value_name = "P")]
    preset: Option<vision::PresetArg>,
    /// Inject a fault into the simulated bench (repeatable): grip, spurious-bucket,
    /// stuck-rotor, firmware-error[@N] (the N-th command is refused).
    #[arg(long, value_name = "KIND")]
    fault: Vec<crate::sim::Injection>,
    #[command(flatten)]
    board: BoardArgs,
    /// Where run folders (journal, annotated frames) are written.
    #[arg(long, value_name = "DIR", default_value = "runs")]
    runs: PathBuf,
    #[command(flatten)]
    gen: GenArgs,
}

/// The board to run on, instead of the built-in simulator.
#[derive(Args, Debug, Clone)]
pub(crate) struct BoardArgs {
    /// Run on a board over USB serial (a Duet, or `labrun sim serve`'s pty link) instead of
    /// the built-in simulator.
    #[arg(long, value_name = "PATH", conflicts_with = "duet")]
    pub(crate) port: Option<String>,
    /// Run on a Duet over its HTTP API (http://HOST, or `labrun sim serve --http`).
    #[arg(long, value_name = "URL")]
    pub(crate) duet: Option<String>,
    /// With --port or --duet: `sim` (the served simulator's camera, the default) or a V4L2
    /// device.
    #[arg(long, value_name = "sim|DEVICE")]
    pub(crate) camera: Option<String>,
}

/// `--operator`: who answers the operator steps.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum OperatorArg {
    /// The simulated operator answers by itself, at once, and says so.
    Auto,
    /// A person at the keyboard presses Enter once the step is done.
    Terminal,
}

/// `--machine` of a command that reads a protocol.
#[derive(Args, Debug, Clone)]
pub(crate) struct MachineArg {
    /// A built-in machine (benchtop, six_bucket) or a machine YAML file, instead of the
    /// one the protocol names.
    #[arg(long, value_name = "M")]
    pub(crate) machine: Option<String>,
}

/// `--machine` of a command that reads no protocol.
#[derive(Args, Debug, Clone)]
pub(crate) struct BenchArg {
    /// The bench: a built-in machine (benchtop, six_bucket) or a machine YAML file;
    /// benchtop when not given.
    #[arg(long, value_name = "M")]
    pub(crate) machine: Option<String>,
}

/// `--machine` of `labrun calibrate`, which writes what it measured into the machine file.
#[derive(Args, Debug, Clone)]
pub(crate) struct CalibrateArg {
    /// The machine YAML file to update in place (benchtop when not given); a built-in
    /// machine (benchtop, six_bucket) is written with -o only.
    #[arg(long, value_name = "M")]
    pub(crate) machine: Option<String>,
}

#[derive(Args, Debug, Clone)]
struct GenArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// The rotor angle a dry run assumes (no vision in the loop), degrees.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    rotor_angle: f64,
    /// Write the G-code to this file instead of standard output.
    #[arg(short = 'o', long, value_name = "OUT")]
    output: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check protocols and report every problem, without running anything.
    Check {
        /// Protocol files: `.proto`, or the same protocol in YAML (`.yaml`, `.yml`).
        #[arg(required = true, value_name = "FILE")]
        files: Vec<PathBuf>,
        #[command(flatten)]
        machine: MachineArg,
    },
    /// Show the typed plan, with the steps the planner adds marked.
    Plan {
        /// A protocol file: `.proto`, or the same protocol in YAML (`.yaml`, `.yml`).
        file: PathBuf,
        /// Print the plan as JSON.
        #[arg(long)]
        json: bool,
        /// Also draw the plan's timeline against the estimate, as SVG, to this file.
        #[arg(long, value_name = "OUT")]
        svg: Option<PathBuf>,
        #[command(flatten)]
        machine: MachineArg,
    },
    /// Print the G-code preview (the same as `labrun FILE --dry-run`).
    Gcode {
        /// A protocol file: `.proto`, or the same protocol in YAML (`.yaml`, `.yml`).
        file: PathBuf,
        /// Also draw the toolpath (a top view of the deck with every move), as SVG, to this
        /// file.
        #[arg(long, value_name = "OUT")]
        svg: Option<PathBuf>,
        #[command(flatten)]
        gen: GenArgs,
    },
    #[command(flatten)]
    Vision(vision::VisionCommand),
    /// The simulator as a board: `labrun sim serve` answers on a pty as a Duet does over USB.
    Sim {
        #[command(subcommand)]
        command: SimCommand,
    },
    /// Carry on an interrupted run from its journal: settle the line in flight, home if the
    /// board lost its position, detect afresh, then go on from the first unfinished step.
    Resume(resume::ResumeArgs),
    /// Show where every tube is, as a run's journal says, and what a resume would do.
    Status(resume::StatusArgs),
    /// Stream a G-code file to a board over USB serial, as Printrun and OctoPrint do.
    Send(link::SendArgs),
    /// Reproduce the paper's experiments (detection, insertion, removal, run time) on the
    /// simulated bench.
    Trials(trials::TrialsArgs),
    /// Own one bench and serve its web page: queue protocols, watch the run, answer the
    /// operator, stop (Ctrl-C stops the run safely and the server).
    Serve(serve::ServeArgs),
}

#[derive(Subcommand, Debug)]
enum SimCommand {
    /// Serve the simulated bench on a pty (Ctrl-C stops).
    Serve(link::ServeArgs),
}

/// How diagnostics are drawn on this terminal: graphical when stderr is a terminal and
/// NO_COLOR is unset, plain otherwise.
pub fn style() -> Style {
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    if std::io::stderr().is_terminal() && !no_color {
        Style::Graphical { width: 100 }
    } else {
        Style::Plain { width: 100 }
    }
}

pub(crate) fn report(d: &Diagnostics) {
    if !d.is_empty() {
        eprint!("{}", d.render(style()));
    }
}

pub fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if let Some(code) = not_a_subcommand(&args) {
        return ExitCode::from(code);
    }
    let cli = match Cli::try_parse_from(&args) {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_USAGE } else { EXIT_OK };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    ExitCode::from(run(cli))
}

/// `labrun WORD …` where WORD names neither a subcommand nor a file, and looks like neither a
/// path nor a file name: a misspelt subcommand (`labrun chek FILE`). clap would take WORD
/// for the protocol to run and refuse what follows with "the subcommand 'FILE' cannot be
/// used with '[FILE]'"; this says what WORD is not, and what was likely meant. The exit
/// code, once that is printed.
fn not_a_subcommand(args: &[std::ffi::OsString]) -> Option<u8> {
    use clap::CommandFactory;
    let word = args.get(1)?.to_str()?;
    if word.starts_with('-') || word.contains(['/', '.', '\\']) || Path::new(word).exists() {
        return None;
    }
    let mut names: Vec<String> = Cli::command()
        .get_subcommands()
        .map(|c| c.get_name().to_owned())
        .collect();
    names.push("help".into());
    if names.iter().any(|n| n == word) {
        return None;
    }
    let hint = if word.to_lowercase().starts_with("machine") {
        format!(
            "the built-in machines are {}; give one, or a machine YAML file, with --machine",
            crate::machine::builtin_names().join(", ")
        )
    } else {
        crate::diag::did_you_mean(word, names.iter().map(String::as_str))
            .unwrap_or_else(|| format!("the subcommands are {}", names.join(", ")))
    };
    eprintln!(
        "error: `{word}` is neither a subcommand nor a protocol file: {hint}\n\nUsage: labrun [OPTIONS] [FILE]\n       labrun <COMMAND>\n\nFor more information, try '--help'."
    );
    Some(EXIT_USAGE)
}

fn run(cli: Cli) -> u8 {
    let drives_a_machine = match &cli.command {
        None => !cli.run.dry_run,
        Some(c) => matches!(
            c,
            Command::Resume(_) | Command::Send(_) | Command::Sim { .. } | Command::Serve(_)
        ),
    };
    if !drives_a_machine {
        // Commands that only print die quietly when their pipe closes (`labrun check F |
        // head`), as Unix tools do. Those that drive a machine keep SIGPIPE ignored, so a
        // closed pipe never kills a run before its safe stop.
        // SAFETY: setting a signal's disposition to its default, before any thread starts.
        let _ = unsafe {
            nix::sys::signal::signal(
                nix::sys::signal::Signal::SIGPIPE,
                nix::sys::signal::SigHandler::SigDfl,
            )
        };
    }
    match cli.command {
        Some(Command::Check { files, machine }) => check(&files, machine.machine.as_deref()),
        Some(Command::Plan {
            file,
            json,
            svg,
            machine,
        }) => plan(&file, json, svg.as_deref(), machine.machine.as_deref()),
        Some(Command::Gcode { file, svg, gen }) => gcode(&file, &gen, svg.as_deref()),
        Some(Command::Vision(v)) => vision::run(v),
        Some(Command::Sim {
            command: SimCommand::Serve(a),
        }) => link::serve(a),
        Some(Command::Send(a)) => link::send(a),
        Some(Command::Resume(a)) => resume::resume(a),
        Some(Command::Status(a)) => resume::status(a),
        Some(Command::Trials(a)) => trials::run(a),
        Some(Command::Serve(a)) => serve::run(a),
        None => {
            let Some(file) = cli.run.file else {
                eprintln!("labrun: give a protocol to run, or a command; see `labrun --help`");
                return EXIT_USAGE;
            };
            if cli.run.dry_run {
                gcode(&file, &cli.run.gen, None)
            } else if let Some(board) = cli.run.board.port.as_deref().map(link::Board::Port).or(cli
                .run
                .board
                .duet
                .as_deref()
                .map(link::Board::Duet))
            {
                link::run_on_board(
                    &file,
                    cli.run.gen.machine.machine.as_deref(),
                    board,
                    cli.run.board.camera.as_deref(),
                    &cli.run.runs,
                    cli.run.operator,
                )
            } else if cli.run.board.camera.is_some() {
                link::usage_camera_without_port()
            } else {
                simulate::run(
                    &file,
                    &simulate::SimOptions {
                        machine: cli.run.gen.machine.machine.as_deref(),
                        seed: cli.run.seed,
                        realtime: cli.run.realtime,
                        runs: &cli.run.runs,
                        faults: &cli.run.fault,
                        preset: cli.run.preset.map(Into::into),
                        operator: cli.run.operator,
                    },
                )
            }
        }
    }
}

pub(crate) fn compile(file: &Path, machine: Option<&str>) -> Result<Compiled, u8> {
    match driver::compile_file(file, machine) {
        Ok(c) => {
            report(&c.warnings);
            Ok(c)
        }
        Err(d) => {
            report(&d);
            Err(EXIT_INPUT)
        }
    }
}

/// What `check` says of every protocol that spins: what the bench can and cannot see of a
/// spin (ARCHITECTURE.md, "A spin that did not happen").
const SPIN_RESIDUAL_RISK: &str =
    "  note: each spin is checked by the board's own state of the centrifuge's output (on \
once the first slice is done, still on before the off line) and by the rotor's angle after it (a rotor \
that did not turn stops the run); a centrifuge that loses mains power part-way through a \
spin while its output stays on is not noticed, since the rotor still ends at a new angle";

fn check(files: &[PathBuf], machine: Option<&str>) -> u8 {
    let mut failed = 0;
    for f in files {
        match compile(f, machine) {
            Ok(c) => {
                let added = c.plan.steps.iter().filter(|s| s.is_added()).count();
                println!(
                    "ok: {} ({} steps, {added} added by the planner; {})",
                    f.display(),
                    c.plan.steps.len(),
                    c.warnings.summary()
                );
                if c.plan
                    .steps
                    .iter()
                    .any(|s| matches!(s.action, crate::plan::StepAction::Spin { .. }))
                {
                    println!("{SPIN_RESIDUAL_RISK}");
                }
            }
            Err(_) => failed += 1,
        }
    }
    if failed > 0 {
        eprintln!("labrun: {failed} of {} protocols have errors", files.len());
        EXIT_INPUT
    } else {
        EXIT_OK
    }
}

fn plan(file: &Path, json: bool, svg: Option<&Path>, machine: Option<&str>) -> u8 {
    let c = match compile(file, machine) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if let Some(out) = svg {
        let Some(e) = crate::sim::estimate::estimate(&c.plan, &c.machine) else {
            eprintln!("labrun: cannot draw the timeline: the plan's G-code cannot be timed");
            return EXIT_INPUT;
        };
        let code = emit(
            &crate::draw::timeline(&c.plan, &e.steps, e.total_s),
            Some(out),
        );
        if code != EXIT_OK {
            return code;
        }
    }
    let text = if json {
        match serde_json::to_string_pretty(&c.plan) {
            Ok(s) => s + "\n",
            Err(e) => {
                eprintln!("labrun: cannot write the plan as JSON: {e}");
                return EXIT_INPUT;
            }
        }
    } else {
        let mut text = c.plan.render_text(&c.machine);
        if let Some(e) = crate::sim::estimate::estimate(&c.plan, &c.machine) {
            let human = |s: f64| {
                if s < 120.0 {
                    format!("{s:.0} s")
                } else {
                    format!("{:.1} min", s / 60.0)
                }
            };
            text.push_str(&format!(
                "estimated machine time: {} (operator pauses not counted)\n",
                human(e.total_s)
            ));
            for (((kind, n, s), parts), max) in e.by_kind.iter().zip(&e.parts).zip(&e.max_s) {
                let each = |t: f64| t / *n as f64;
                let detail = if parts.len() > 1 {
                    let list: Vec<String> = parts
                        .iter()
                        .map(|(p, t)| format!("{} {:.2} s", p.name(), each(*t)))
                        .collect();
                    format!("  (max {max:.1} s) each: {}", list.join(", "))
                } else {
                    String::new()
                };
                text.push_str(&format!(
                    "  {kind:8} {n:4} × {:6.1} s = {}{detail}\n",
                    each(*s),
                    human(*s)
                ));
            }
        }
        text
    };
    emit(&text, None)
}

fn gcode(file: &Path, gen: &GenArgs, svg: Option<&Path>) -> u8 {
    if !gen.rotor_angle.is_finite() {
        eprintln!("labrun: --rotor-angle must be a finite number of degrees");
        return EXIT_USAGE;
    }
    let c = match compile(file, gen.machine.machine.as_deref()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    match driver::gcode(
        &c,
        codegen::Options {
            rotor_deg: gen.rotor_angle,
        },
    ) {
        Ok(p) => {
            if let Some(out) = svg {
                let picture = crate::draw::toolpath(&c.plan, &c.machine, &p, gen.rotor_angle);
                let code = match picture {
                    Ok(picture) => emit(&picture, Some(out)),
                    Err(e) => {
                        eprintln!("labrun: cannot draw the toolpath: {e}");
                        EXIT_INPUT
                    }
                };
                if code != EXIT_OK {
                    return code;
                }
            }
            emit(&p.render(), gen.output.as_deref())
        }
        Err(d) => {
            report(&d);
            EXIT_INPUT
        }
    }
}

/// Writes to standard output, or atomically to a file (a temporary file renamed over it,
/// so a failed write never leaves half a program behind).
pub(crate) fn emit(text: &str, out: Option<&Path>) -> u8 {
    let result = match out {
        None => {
            let mut stdout = std::io::stdout().lock();
            match stdout
                .write_all(text.as_bytes())
                .and_then(|_| stdout.flush())
            {
                // A closed pipe (`| head`) is not an error of ours.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
                r => r,
            }
        }
        Some(path) => write_atomic(path, text.as_bytes()),
    };
    match result {
        Ok(()) => EXIT_OK,
        Err(e) => {
            let what = out.map_or("standard output".to_owned(), |p| p.display().to_string());
            eprintln!("labrun: cannot write {what}: {e}");
            EXIT_INPUT
        }
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}
