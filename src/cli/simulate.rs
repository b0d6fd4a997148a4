//! `labrun FILE`: the protocol on the simulated bench, with vision in the loop, a progress
//! bar per step, and a run folder with the journal and the annotated frames.

use std::collections::BTreeMap;
use std::io::{self, BufRead, IsTerminal};
use std::path::Path;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Mutex, OnceLock};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::{compile, OperatorArg, EXIT_ABORTED, EXIT_INPUT, EXIT_OK};
use crate::backend::{Gantry, Paced};
use crate::exec::journal::{operator_message, Backend, RunRecord};
use crate::exec::{
    Answer, Answerer, Executor, Journal, Ledger, Observer, Operator, Part, RunReport, Start,
};
use crate::plan::{PlanStep, StepAction};
use crate::sim::render::Conditions;
use crate::sim::{Injection, SimBench};
use crate::units::Duration;

/// How a simulated run goes.
pub(crate) struct SimOptions<'a> {
    pub machine: Option<&'a str>,
    pub seed: u64,
    /// Wait on the wall clock for machine time, instead of running fast-forward.
    pub realtime: bool,
    /// Where run folders go.
    pub runs: &'a Path,
    /// Faults to inject into the simulated bench.
    pub faults: &'a [Injection],
    /// Overrides the machine file's vision preset.
    pub preset: Option<crate::machine::Preset>,
    /// `--operator`, if given.
    pub operator: Option<OperatorArg>,
}

/// Who answers the operator steps: `--operator`, or by default a person at the terminal
/// only when one can answer (stdin is a terminal) and one is needed (`needs_person`: the
/// run is on real hardware, or on the wall clock); otherwise the simulated operator.
pub(crate) fn answerer(arg: Option<OperatorArg>, needs_person: bool) -> Answerer {
    match arg {
        Some(OperatorArg::Auto) => Answerer::Auto,
        Some(OperatorArg::Terminal) => Answerer::Terminal,
        None if needs_person && io::stdin().is_terminal() => Answerer::Terminal,
        None => Answerer::Auto,
    }
}

/// The operator the executor calls at a pause, fill or place: `by` answers (the simulated
/// operator at once, saying so; or a person, who presses Enter on stdin once it is done, or
/// presses OK in the board's own message box), then `hands` carries the step out (the
/// simulated world does what it says; nothing on a real bench, where the person did it).
/// Every line is printed above the progress bars.
pub(crate) fn operator<'a>(
    by: Answerer,
    progress: &Progress,
    hands: impl FnMut(&StepAction) -> Result<(), String> + 'a,
) -> impl Operator + 'a {
    CliOperator {
        by,
        multi: progress.multi.clone(),
        hands,
    }
}

struct CliOperator<H> {
    by: Answerer,
    multi: MultiProgress,
    hands: H,
}

impl<H: FnMut(&StepAction) -> Result<(), String>> Operator for CliOperator<H> {
    fn carry_out(
        &mut self,
        a: &StepAction,
        panel: &mut dyn FnMut() -> Result<bool, String>,
    ) -> Result<Answer, String> {
        let message = operator_message(a);
        let answer = match self.by {
            Answerer::Auto => {
                self.multi.suspend(|| {
                    super::say!(
                        "operator: {message} (answered by the simulated operator, --operator auto)"
                    );
                });
                Answer::Here
            }
            Answerer::Terminal | Answerer::Panel | Answerer::Web => {
                self.multi.suspend(|| {
                    super::say!("operator: {message}");
                    super::say!("operator: press Enter when it is done");
                });
                // At a terminal, an Enter pressed before the prompt (or after the panel
                // answered the last one) confirms nothing; piped answers count in order.
                let fresh = io::stdin().is_terminal();
                let answer = wait_for_enter(typed(), fresh, PANEL_POLL, panel)?;
                if answer == Answer::Panel {
                    self.multi
                        .suspend(|| super::say!("operator: answered on the board's panel"));
                }
                answer
            }
        };
        (self.hands)(a)?;
        Ok(answer)
    }
}

/// How often a prompt asks the board whether somebody answered on its panel.
const PANEL_POLL: std::time::Duration = std::time::Duration::from_millis(250);

/// What one read of standard input gave.
enum Typed {
    Line,
    End,
    Failed(String),
}

/// Standard input, line by line, read by one thread for the whole process: a prompt can
/// then wait for Enter and watch the board's panel at once. Started by the first prompt.
fn typed() -> &'static Mutex<Receiver<Typed>> {
    static TYPED: OnceLock<Mutex<Receiver<Typed>>> = OnceLock::new();
    TYPED.get_or_init(|| {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut input = io::stdin().lock();
            loop {
                let mut line = String::new();
                let typed = match input.read_line(&mut line) {
                    Ok(0) => Typed::End,
                    Ok(_) => Typed::Line,
                    Err(e) => Typed::Failed(e.to_string()),
                };
                let last = !matches!(typed, Typed::Line);
                if tx.send(typed).is_err() || last {
                    return;
                }
            }
        });
        Mutex::new(rx)
    })
}

/// Waits for a line on `typed` (Enter), asking `panel` every `poll` whether somebody
/// answered on the board's panel instead. With `fresh`, lines typed before the prompt do
/// not count. The end of the input (EOF) is an error, never a hang, since nobody is left
/// to answer.
fn wait_for_enter(
    typed: &Mutex<Receiver<Typed>>,
    fresh: bool,
    poll: std::time::Duration,
    panel: &mut dyn FnMut() -> Result<bool, String>,
) -> Result<Answer, String> {
    let typed = typed.lock().unwrap_or_else(|e| e.into_inner());
    // Only whole lines are passed over: the end of the input must still be seen.
    let mut held = None;
    if fresh {
        held = loop {
            match typed.try_recv() {
                Ok(Typed::Line) => {}
                Ok(other) => break Some(other),
                Err(_) => break None,
            }
        };
    }
    loop {
        let next = match held.take() {
            Some(t) => Ok(t),
            None => typed.recv_timeout(poll),
        };
        match next {
            Ok(Typed::Line) => return Ok(Answer::Here),
            Ok(Typed::End) | Err(RecvTimeoutError::Disconnected) => return Err(
                "standard input ended (EOF) before anyone pressed Enter, so the step was not confirmed; with nobody at the keyboard, run with --operator auto on a simulated bench"
                    .into(),
            ),
            Ok(Typed::Failed(e)) => {
                return Err(format!("cannot read the answer from standard input: {e}"))
            }
            Err(RecvTimeoutError::Timeout) => {
                if panel()? {
                    return Ok(Answer::Panel);
                }
            }
        }
    }
}

pub(crate) fn run(file: &Path, o: &SimOptions<'_>) -> u8 {
    let mut c = match compile(file, o.machine) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if let Some(p) = o.preset {
        c.machine.vision.preset = p;
    }
    let backend = Backend::Sim {
        seed: o.seed,
        conditions: "hard".into(),
        preset: format!("{:?}", c.machine.vision.preset).to_lowercase(),
        realtime: o.realtime,
        faults: o.faults.iter().map(|f| format!("{f:?}")).collect(),
    };
    let journal = match run_folder(o.runs, file, &c, o.machine, backend) {
        Ok(j) => j,
        Err(code) => return code,
    };
    let dir = journal.dir().to_path_buf();
    let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, o.seed);
    for f in o.faults {
        bench.inject(f);
    }
    eprintln!(
        "labrun: running {} on the simulated bench `{}` (seed {}{})",
        file.display(),
        c.machine.name,
        o.seed,
        if o.realtime { ", real time" } else { "" }
    );
    eprintln!("labrun: run folder {}", dir.display());
    let by = answerer(o.operator, o.realtime);
    let code = on_bench(&c, &bench, journal, o.realtime, by, Start::Fresh);
    println!("run folder: {}", dir.display());
    code
}

/// Runs (or resumes) the plan on a simulated bench, with its simulated operator, fast-forward
/// or on the wall clock; prints how it ended and the faults the world saw; the exit code.
fn on_bench(
    c: &crate::driver::Compiled,
    bench: &SimBench,
    journal: Journal,
    realtime: bool,
    by: Answerer,
    start: Start<'_>,
) -> u8 {
    let progress = Progress::new(c.plan.steps.len());
    let operator = operator(by, &progress, bench.operator(|_| {}));
    let stop = super::stop_flag();
    let gantry: Box<dyn Gantry> = if realtime {
        Box::new(Paced::new(bench.clone()).until(stop.clone()))
    } else {
        Box::new(bench.clone())
    };
    let outcome = execute(
        c,
        gantry,
        bench.clone(),
        (operator, by),
        journal,
        progress,
        stop,
        start,
    );
    let code = finish(c, outcome);
    for f in bench.0.borrow().world.faults() {
        eprintln!("simulated fault at {:.1} s: {}", f.at, f.message);
    }
    code
}

/// `labrun resume` of a run on the in-process simulator. Its bench ended with its process, so
/// a new one is built as the journal left it: every tube where the ledger has it, with the
/// volume the operator last set, the tool on its dock, the rotor at rest at a new angle, and
/// a board just switched on. The run resumes on it as on a bench whose board lost power: it
/// homes, attaches the tool again, detects, and carries on.
pub(crate) fn resume_here(
    c: &crate::driver::Compiled,
    replay: &crate::exec::Replay,
    journal: Journal,
    operator: Option<OperatorArg>,
) -> u8 {
    let (bench, seed) = match crate::runfolder::sim_bench(c, replay) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    eprintln!(
        "labrun: the in-process simulator ended with the run; resuming on a simulated bench rebuilt as the journal left it (seed {seed})"
    );
    on_bench(
        c,
        &bench,
        journal,
        false,
        answerer(operator, false),
        Start::Resume(replay),
    )
}

/// Prints how a run ended and where every tube is; the exit code.
pub(crate) fn finish(c: &crate::driver::Compiled, outcome: Outcome) -> u8 {
    let Outcome {
        result,
        ledger,
        dir,
    } = outcome;
    let code = match result {
        Ok(report) => {
            summary(&c.plan.steps, &report);
            EXIT_OK
        }
        Err(e) => {
            let code = if matches!(e, crate::exec::ExecError::Interrupted { .. }) {
                super::EXIT_INTERRUPTED
            } else {
                EXIT_ABORTED
            };
            let interrupted = code == super::EXIT_INTERRUPTED;
            eprintln!("{:?}", miette::Report::new(e));
            eprintln!(
                "labrun: {}to carry on from where it stopped, check the bench, then: labrun resume {}",
                if interrupted { "stopped safely; " } else { "" },
                dir.display()
            );
            code
        }
    };
    println!("tubes:");
    for e in ledger.entries() {
        match &e.doubt {
            None => println!("  {:12} {}", e.tube, e.at),
            Some(d) => println!("  {:12} {} (in doubt: {d})", e.tube, e.at),
        }
    }
    code
}

/// Creates the run folder with its journal and plan.
pub(crate) fn run_folder(
    runs: &Path,
    file: &Path,
    c: &crate::driver::Compiled,
    machine_arg: Option<&str>,
    backend: Backend,
) -> Result<Journal, u8> {
    let record = RunRecord::new(file, &c.plan, machine_arg, backend);
    Journal::create(runs, &file.to_string_lossy(), record)
        .and_then(|j| {
            let plan = serde_json::to_vec_pretty(&c.plan).map_err(io::Error::other)?;
            std::fs::write(j.dir().join("plan.json"), plan)?;
            Ok(j)
        })
        .map_err(|e| {
            eprintln!(
                "labrun: cannot create a run folder in {}: {e}",
                runs.display()
            );
            EXIT_INPUT
        })
}

/// How a run ended, and where the executor believes every tube is.
pub(crate) struct Outcome {
    result: Result<RunReport, crate::exec::ExecError>,
    ledger: Ledger,
    /// The run folder, for the way to carry on after a stop.
    dir: std::path::PathBuf,
}

/// Runs the plan (or resumes it, as `start` says) with the journal and progress bars as
/// observers, stopping safely once `stop` is set (see [`super::stop_flag`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn execute<G: Gantry, C: crate::backend::Camera>(
    c: &crate::driver::Compiled,
    gantry: G,
    camera: C,
    (operator, by): (impl Operator, Answerer),
    journal: Journal,
    progress: Progress,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    start: Start<'_>,
) -> Outcome {
    let dir = journal.dir().to_path_buf();
    let mut ex = Executor::new(&c.plan, &c.machine, gantry, camera, operator)
        .answered_by(by)
        .observe(journal)
        .observe(progress)
        .interrupt_on(stop);
    let result = ex.start(start);
    Outcome {
        result,
        ledger: ex.ledger().clone(),
        dir,
    }
}

fn summary(steps: &[PlanStep], report: &RunReport) {
    let mut by_kind: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
    for (s, t) in report
        .step_times_s
        .iter()
        .filter_map(|(i, t)| Some((steps.get(*i)?, t)))
    {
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
    let mean_ms = report.vision_ms.iter().sum::<f64>() / report.vision_ms.len().max(1) as f64;
    println!(
        "vision: {} frames, {:.2} ms each on average",
        report.captures, mean_ms
    );
    if report.respins > 0 {
        println!(
            "spins run again because the rotor seemed not to have turned: {}",
            report.respins
        );
    }
    if report.resends > 0 {
        println!("lines sent again after a timeout: {}", report.resends);
    }
}

/// Two bars on stderr: the steps of the run, and the lines of the step under way. Hidden
/// when stderr is not a terminal.
pub(crate) struct Progress {
    steps: ProgressBar,
    step: ProgressBar,
    /// For lines printed above the bars (`suspend`).
    multi: MultiProgress,
}

impl Progress {
    pub(crate) fn new(steps: usize) -> Self {
        let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr());
        let style = |t: &str| {
            ProgressStyle::with_template(t).unwrap_or_else(|_| ProgressStyle::default_bar())
        };
        let all = multi.add(ProgressBar::new(steps as u64));
        all.set_style(style(
            "{prefix:>5} [{bar:32.cyan/blue}] {pos}/{len} steps  {elapsed} {msg}",
        ));
        all.set_prefix("run");
        let step = multi.add(ProgressBar::new(0));
        step.set_style(style(
            "{prefix:>5} [{bar:32.green/white}] {pos}/{len} lines  {msg}",
        ));
        Progress {
            steps: all,
            step,
            multi,
        }
    }
}

impl Observer for Progress {
    fn step_started(&mut self, n: usize, step: &PlanStep, lines: usize, t: f64) -> io::Result<()> {
        self.steps.set_message(format!("machine time {}", clock(t)));
        self.step.reset();
        self.step.set_length(lines as u64);
        self.step.set_prefix(format!("{n}"));
        self.step.set_message(step.action.kind());
        Ok(())
    }

    fn resumed(&mut self, how: &crate::exec::Resume, _t: f64) -> io::Result<()> {
        self.steps.set_position(how.step as u64);
        self.multi.suspend(|| {
            super::say!(
                "labrun: resuming at step {} from its line {}",
                how.step + 1,
                how.line + 1
            );
            for n in &how.notes {
                super::say!("  - {n}");
            }
        });
        Ok(())
    }

    fn acked(&mut self, part: Part, line: &str, _reply: &str, t: f64) -> io::Result<()> {
        if let Part::Step(_) = part {
            self.step.inc(1);
            self.step.set_message(format!("{line}  (t {})", clock(t)));
        }
        Ok(())
    }

    fn step_finished(&mut self, _n: usize, _t: f64, _ledger: &Ledger) -> io::Result<()> {
        self.steps.inc(1);
        Ok(())
    }

    fn stopped(&mut self, _e: &crate::exec::ExecError, _t: f64, _l: &Ledger) -> io::Result<()> {
        self.step.abandon();
        self.steps.abandon();
        Ok(())
    }

    fn finished(&mut self, _r: &RunReport, _l: &Ledger) -> io::Result<()> {
        self.step.finish_and_clear();
        self.steps.finish();
        Ok(())
    }
}

fn clock(t: f64) -> String {
    let t = t.max(0.0) as u64;
    format!("{}:{:02}:{:02}", t / 3600, t / 60 % 60, t % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    const POLL: std::time::Duration = std::time::Duration::from_millis(5);

    fn typed(lines: Vec<Typed>) -> (mpsc::Sender<Typed>, Mutex<Receiver<Typed>>) {
        let (tx, rx) = mpsc::channel();
        for l in lines {
            tx.send(l).unwrap();
        }
        (tx, Mutex::new(rx))
    }

    #[test]
    fn enter_answers_and_the_end_of_input_is_an_error() {
        let never = &mut || Ok(false);
        let (_tx, rx) = typed(vec![Typed::Line]);
        assert_eq!(wait_for_enter(&rx, false, POLL, never), Ok(Answer::Here));
        let (_tx, rx) = typed(vec![Typed::End]);
        let e = wait_for_enter(&rx, false, POLL, never).unwrap_err();
        assert!(e.contains("standard input ended (EOF)"), "{e}");
        let (tx, rx) = typed(vec![]);
        drop(tx);
        assert!(
            wait_for_enter(&rx, false, POLL, never).is_err(),
            "no reader: no hang"
        );
        let (_tx, rx) = typed(vec![Typed::Failed("broken pipe".into())]);
        let e = wait_for_enter(&rx, false, POLL, never).unwrap_err();
        assert!(e.contains("broken pipe"), "{e}");
    }

    #[test]
    fn the_panel_answers_while_nobody_types() {
        let (_tx, rx) = typed(vec![]);
        let mut asked = 0;
        let mut panel = || {
            asked += 1;
            Ok(asked == 3)
        };
        assert_eq!(
            wait_for_enter(&rx, false, POLL, &mut panel),
            Ok(Answer::Panel)
        );
        assert_eq!(asked, 3);
        let mut broken = || Err("cannot ask the board".to_owned());
        assert_eq!(
            wait_for_enter(&rx, false, POLL, &mut broken),
            Err("cannot ask the board".to_owned())
        );
    }

    #[test]
    fn at_a_terminal_an_enter_from_before_the_prompt_confirms_nothing() {
        let (_tx, rx) = typed(vec![Typed::Line, Typed::Line]);
        let mut asked = 0;
        let mut panel = || {
            asked += 1;
            Ok(true)
        };
        assert_eq!(
            wait_for_enter(&rx, true, POLL, &mut panel),
            Ok(Answer::Panel)
        );
        // Piped answers count in order.
        let (_tx, rx) = typed(vec![Typed::Line]);
        assert_eq!(
            wait_for_enter(&rx, false, POLL, &mut || Ok(true)),
            Ok(Answer::Here)
        );
        // The end of the input is seen even after lines that do not count.
        let (_tx, rx) = typed(vec![Typed::Line, Typed::End]);
        assert!(wait_for_enter(&rx, true, POLL, &mut || Ok(false)).is_err());
    }
}
