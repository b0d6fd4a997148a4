//! The runner: takes queued protocols one at a time and runs each on the simulated bench,
//! exactly as `labrun FILE` does (the same run folder, journal and frames), with the web
//! page as its operator and a live observer that publishes every step, line and frame.

use std::io;
use std::sync::atomic::Ordering;
use std::sync::mpsc::RecvTimeoutError;
use std::sync::Arc;
use std::time::Duration;

use serde_json::json;

use super::{Current, Job, Queued, Shared, WebBench};
use crate::backend::{Camera, Gantry, Paced};
use crate::exec::journal::{operator_message, Backend};
use crate::exec::Journal;
use crate::exec::{
    Answer, Answerer, ExecError, Executor, Ledger, Observer, Operator, Part, RunReport, Start,
};
use crate::plan::{PlanStep, StepAction};
use crate::runfolder::{FolderError, RunFolder, Settled};
use crate::sim::render::Conditions;
use crate::sim::SimBench;

/// How often an operator's wait looks at the stop flag.
const OPERATOR_POLL: Duration = Duration::from_millis(100);

pub(super) fn runner(shared: &Arc<Shared>) {
    loop {
        let job = {
            let mut st = shared.lock();
            loop {
                if st.shutting_down {
                    return;
                }
                if let Some(job) = st.queue.pop_front() {
                    break job;
                }
                st = shared.wake.wait(st).unwrap_or_else(|e| e.into_inner());
            }
        };
        shared.stop.store(false, Ordering::SeqCst);
        shared.pause.store(false, Ordering::SeqCst);
        run_one(shared, job);
    }
}

/// The ledger as the page shows it: each tube and where it is.
fn ledger_json(l: &Ledger) -> serde_json::Value {
    l.entries()
        .iter()
        .map(|e| {
            json!({
                "tube": e.tube,
                "at": e.at.to_string(),
                "doubt": e.doubt.as_ref().map(|d| d.to_string()),
            })
        })
        .collect()
}

fn run_one(shared: &Arc<Shared>, job: Queued) {
    let ticket = job.ticket;
    match job.job {
        Job::Fresh { name, compiled } => fresh(shared, ticket, &name, *compiled),
        Job::Resume { id, settle } => resume(shared, ticket, &id, &settle),
    }
}

/// A run that could not start: said on the events and in the list of what was done.
fn refused(shared: &Shared, ticket: u64, run: &str, code: Option<String>, why: &str) {
    shared.hub.publish(
        "refused",
        &json!({"ticket": ticket, "run": run, "code": code, "why": why}),
    );
    shared
        .lock()
        .done
        .push((ticket, run.to_owned(), format!("refused: {why}")));
}

fn fresh(shared: &Arc<Shared>, ticket: u64, name: &str, c: crate::driver::Compiled) {
    let tubes = c
        .plan
        .tubes
        .iter()
        .map(|t| {
            let at = t
                .start
                .clone()
                .map_or(crate::plan::Place::OffBench, crate::plan::Place::Slot);
            (t.name.clone(), Some(at))
        })
        .collect();
    let camera = shared.opts.camera.clone();
    let (backend, seed) = match &shared.opts.bench {
        // The first run has the server's seed, as `labrun FILE --seed N` would.
        WebBench::Sim => {
            let seed = shared.opts.seed + ticket - 1;
            let backend = Backend::Sim {
                seed,
                conditions: "hard".into(),
                preset: format!("{:?}", c.machine.vision.preset).to_lowercase(),
                realtime: shared.opts.realtime,
                faults: Vec::new(),
            };
            (backend, seed)
        }
        WebBench::Port(port) => (
            Backend::Serial {
                port: port.clone(),
                camera,
            },
            0,
        ),
        WebBench::Duet(duet) => (
            Backend::Http {
                duet: duet.clone(),
                camera,
            },
            0,
        ),
    };
    // The folder is made only once the bench is there: a board that cannot be reached
    // leaves no run behind.
    let folder = || {
        crate::cli::simulate::run_folder(
            &shared.opts.runs,
            std::path::Path::new(name),
            &c,
            Some(&shared.opts.machine),
            backend.clone(),
        )
        .map_err(|e| format!("cannot create the run folder: {e}"))
    };
    let outcome = match &shared.opts.bench {
        WebBench::Sim => folder().map(|journal| {
            let bench = SimBench::for_plan(&c.machine, &c.plan, Conditions::Hard, seed);
            let gantry = sim_gantry(shared, &bench);
            let hands = bench.operator(|_| {});
            execute(
                shared,
                ticket,
                &c,
                gantry,
                bench,
                hands,
                journal,
                Start::Fresh,
                tubes,
            );
        }),
        _ => on_board(shared, ticket, &c, folder, Start::Fresh, tubes),
    };
    if let Err(why) = outcome {
        refused(shared, ticket, "", Some("labrun::web::bench".into()), &why);
    }
}

/// The simulated bench as the run's gantry: on the wall clock if the server is.
fn sim_gantry(shared: &Shared, bench: &SimBench) -> Box<dyn Gantry> {
    if shared.opts.realtime {
        Box::new(Paced::new(bench.clone()).until(shared.stop.clone()))
    } else {
        Box::new(bench.clone())
    }
}

/// Runs on the server's board, with its camera: a served simulator's camera and operator
/// (`--camera sim`), or a device, where a person carries out what the page asks. The run
/// folder (`folder`) is made once the board answers.
fn on_board(
    shared: &Arc<Shared>,
    ticket: u64,
    c: &crate::driver::Compiled,
    folder: impl FnOnce() -> Result<Journal, String>,
    start: Start<'_>,
    tubes: Vec<(String, Option<crate::plan::Place>)>,
) -> Result<(), String> {
    use crate::backend::serial::{SerialGantry, SerialOptions};
    use crate::backend::{DeviceCamera, HttpGantry};
    use crate::server::client::{side_door_operator, HttpCamera, HttpOperator, SideDoorCamera};
    let unreachable = |e: crate::backend::BackendError| format!("the board cannot be reached: {e}");
    let gantry: Box<dyn Gantry> = match &shared.opts.bench {
        WebBench::Port(port) => {
            Box::new(SerialGantry::open(port, SerialOptions::default()).map_err(unreachable)?)
        }
        WebBench::Duet(url) => Box::new(HttpGantry::connect(url, "").map_err(unreachable)?),
        WebBench::Sim => return Err("the simulated bench is not a board".into()),
    };
    // One run on the board's gantry with camera `cam` and hands `hands`.
    macro_rules! run_with {
        ($cam:expr, $hands:expr) => {
            execute(
                shared,
                ticket,
                c,
                gantry,
                $cam,
                $hands,
                folder()?,
                start,
                tubes,
            )
        };
    }
    let camera = shared.opts.camera.as_str();
    let no_camera = |e: crate::backend::BackendError| format!("the camera cannot be opened: {e}");
    if camera != "sim" {
        let [w, h] = c.machine.camera.resolution;
        let cam = DeviceCamera::open(camera, w, h).map_err(no_camera)?;
        // A person at the bench carries out each step the page asks for.
        run_with!(cam, |_: &StepAction| Ok(()));
        return Ok(());
    }
    match &shared.opts.bench {
        WebBench::Port(port) => {
            let door = crate::server::pty::side_door(std::path::Path::new(port));
            run_with!(SideDoorCamera::new(&door), side_door_operator(&door));
        }
        WebBench::Duet(url) => {
            let cam = HttpCamera::new(url).map_err(no_camera)?;
            let mut op = HttpOperator::new(url, &c.plan).map_err(no_camera)?;
            run_with!(cam, move |a: &StepAction| op.step(a));
        }
        WebBench::Sim => {}
    }
    Ok(())
}

/// Carries on run `id` under `runs/` on a simulated bench rebuilt as its journal left it,
/// as `labrun resume` does, with what the operator settled recorded first. The request was
/// checked when it was queued; it is checked again here, since a run ahead of it in the
/// queue may have changed the folder.
fn resume(shared: &Arc<Shared>, ticket: u64, id: &str, settle: &[String]) {
    let dir = shared.opts.runs.join(id);
    let (folder, settled, bench) = match prepare(&dir, settle, &shared.opts.bench) {
        Ok(p) => p,
        Err(e) => {
            let (code, why) = refusal(&e);
            return refused(shared, ticket, id, code, &why);
        }
    };
    // The journal, with what the operator settled, once the bench is there.
    let read = &folder.journal;
    let journal = || -> Result<Journal, String> {
        let mut journal = Journal::open(&dir, read.whole_len())
            .map_err(|e| format!("the run folder cannot be written: {e}"))?;
        let t = read.lines.last().map_or(0.0, |l| l.record.t());
        for (tube, at, said) in &settled {
            journal
                .settled(tube, at, said, "the web page (Resume)", t)
                .map_err(|e| format!("the settlement cannot be journalled: {e}"))?;
        }
        Ok(journal)
    };
    let tubes = ledger_places(&folder.replay.ledger);
    let start = Start::Resume(&folder.replay);
    let c = &folder.compiled;
    let outcome = match bench {
        Some(bench) => journal().map(|journal| {
            let gantry = sim_gantry(shared, &bench);
            let hands = bench.operator(|_| {});
            execute(
                shared, ticket, c, gantry, bench, hands, journal, start, tubes,
            );
        }),
        None => on_board(shared, ticket, c, journal, start, tubes),
    };
    if let Err(why) = outcome {
        refused(shared, ticket, id, Some("labrun::web::bench".into()), &why);
    }
}

/// Why this server will not resume a run: what refuses the run folder's resume anywhere,
/// or that the run was made on another bench than the server's.
pub(super) enum Refusal {
    Folder(FolderError),
    OtherBench,
}

impl From<FolderError> for Refusal {
    fn from(e: FolderError) -> Self {
        Refusal::Folder(e)
    }
}

/// The run in `dir` made ready to resume on `bench` with what the operator settled, checked
/// as `labrun resume` checks it (and, on the simulator, the simulated bench rebuilt for
/// it). Only a run made on this same bench resumes on it: the simulator's on the simulator,
/// a board's on that port or URL.
pub(super) fn prepare(
    dir: &std::path::Path,
    settle: &[String],
    bench: &WebBench,
) -> Result<(RunFolder, Settled, Option<SimBench>), Refusal> {
    if *bench == WebBench::Sim {
        return match crate::runfolder::prepare_sim_resume(dir, settle) {
            Ok(p) => Ok((p.folder, p.settled, Some(p.bench))),
            Err(FolderError::Resume(crate::exec::ResumeError::NoBench)) => Err(Refusal::OtherBench),
            Err(e) => Err(e.into()),
        };
    }
    let (folder, settled) = crate::runfolder::prepare_resume(dir, settle)?;
    let same = match (&folder.replay.run.backend, bench) {
        (Backend::Serial { port, .. }, WebBench::Port(p)) => port == p,
        (Backend::Http { duet, .. }, WebBench::Duet(u)) => duet == u,
        _ => false,
    };
    if !same {
        return Err(Refusal::OtherBench);
    }
    Ok((folder, settled, None))
}

/// The code and the words of what refused a resume.
pub(super) fn refusal(e: &Refusal) -> (Option<String>, String) {
    match e {
        Refusal::Folder(FolderError::Resume(e)) => (
            miette::Diagnostic::code(e).map(|c| c.to_string()),
            e.to_string(),
        ),
        Refusal::Folder(FolderError::Protocol(d)) => (
            d.codes().first().cloned(),
            format!("the run's protocol no longer compiles: {}", d.summary()),
        ),
        Refusal::OtherBench => (
            Some("labrun::web::resume_board".into()),
            "the run was made on another bench than this server's: `labrun resume RUNDIR` carries it on where it ran".into(),
        ),
    }
}

/// Runs a plan on `gantry` with `camera` from `start`, journalled to `journal`, with the
/// page as the operator (and `hands` doing what it asks once it is answered), and publishes
/// it as it goes; `tubes`: where the deck view first puts them.
#[allow(clippy::too_many_arguments)]
fn execute<C: Camera, H: FnMut(&StepAction) -> Result<(), String>>(
    shared: &Arc<Shared>,
    ticket: u64,
    c: &crate::driver::Compiled,
    gantry: Box<dyn Gantry>,
    camera: C,
    hands: H,
    journal: Journal,
    start: Start<'_>,
    tubes: Vec<(String, Option<crate::plan::Place>)>,
) {
    let id = journal
        .dir()
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let estimate_s = crate::sim::estimate::estimate(&c.plan, &c.machine).map_or(0.0, |e| e.total_s);
    let resumed = matches!(start, Start::Resume(_));
    shared.lock().deck = Some((
        c.plan.clone(),
        crate::draw::DeckState {
            tubes,
            ..Default::default()
        },
    ));
    let mut st = shared.lock();
    // Cancelled while it was being made ready: it stops at once, safely.
    let doomed = st.doomed.remove(&ticket);
    if doomed {
        shared.stop.store(true, Ordering::SeqCst);
    }
    st.current = Some(Current {
        ticket,
        id: id.clone(),
        protocol: c.plan.protocol.clone(),
        steps: c.plan.steps.len(),
        step: 0,
        step_text: String::new(),
        line: 0,
        lines: 0,
        t: 0.0,
        estimate_s,
        prompt: None,
        frames: 0,
        stopping: doomed,
        paused: false,
    });
    drop(st);
    shared.hub.publish(
        "started",
        &json!({"ticket": ticket, "run": id, "protocol": c.plan.protocol, "steps": c.plan.steps.len(), "estimate_s": estimate_s, "resumed": resumed}),
    );

    let operator = WebOperator {
        shared: shared.clone(),
        run: id.clone(),
        hands,
    };
    let live = Live {
        shared: shared.clone(),
        run: id.clone(),
        guard: crate::guard::Guard::new(&c.machine),
    };
    let mut ex = Executor::new(&c.plan, &c.machine, gantry, camera, operator)
        .answered_by(Answerer::Web)
        .observe(journal)
        .observe(live)
        .interrupt_on(shared.stop.clone())
        .pause_on(shared.pause.clone());
    let result = ex.start(start);
    let ledger = ledger_json(ex.ledger());
    drop(ex);
    // A stop asked for from the page ends in the executor's safe stop, whether it came
    // between two lines or while the operator's answer was awaited.
    let asked = shared.stop.load(Ordering::SeqCst);
    let how = match &result {
        Ok(_) => "finished".to_owned(),
        Err(ExecError::Interrupted { .. }) => "stopped safely".to_owned(),
        Err(ExecError::Operator { .. }) if asked => "stopped safely".to_owned(),
        Err(e) => format!("stopped: {e}"),
    };
    // The labrun code the run stopped with, as its journal records it.
    let code = result
        .as_ref()
        .err()
        .and_then(|e| miette::Diagnostic::code(e).map(|c| c.to_string()));
    {
        let mut st = shared.lock();
        st.current = None;
        st.done.push((ticket, id.clone(), how.clone()));
    }
    shared.hub.publish(
        "ended",
        &json!({"ticket": ticket, "run": id, "how": how, "ok": result.is_ok(), "code": code, "ledger": ledger, "resumed": resumed}),
    );
}

/// The web page as the operator: the request is shown on the page (and published), and the
/// step is carried out once somebody presses Continue (`POST /api/runs/{id}/operator`). A
/// stop while it waits ends the wait, and the run stops safely.
struct WebOperator<H> {
    shared: Arc<Shared>,
    run: String,
    hands: H,
}

impl<H: FnMut(&StepAction) -> Result<(), String>> Operator for WebOperator<H> {
    fn carry_out(
        &mut self,
        a: &StepAction,
        panel: &mut dyn FnMut() -> Result<bool, String>,
    ) -> Result<Answer, String> {
        let message = operator_message(a);
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        *self.shared.answer.lock().unwrap_or_else(|e| e.into_inner()) = Some(tx);
        if let Some(cur) = self.shared.lock().current.as_mut() {
            cur.prompt = Some(message.clone());
        }
        self.shared
            .hub
            .publish("prompt", &json!({"run": self.run, "message": message}));
        let answer = loop {
            match rx.recv_timeout(OPERATOR_POLL) {
                Ok(()) => break Ok(Answer::Here),
                Err(RecvTimeoutError::Disconnected) => {
                    break Err("the operator's channel closed".to_owned())
                }
                Err(RecvTimeoutError::Timeout) => {
                    if self.shared.stop.load(Ordering::SeqCst) {
                        break Err(
                            "the run was stopped from the web page while it waited for the operator"
                                .to_owned(),
                        );
                    }
                    match panel() {
                        Ok(true) => break Ok(Answer::Panel),
                        Ok(false) => {}
                        Err(e) => break Err(e),
                    }
                }
            }
        };
        *self.shared.answer.lock().unwrap_or_else(|e| e.into_inner()) = None;
        if let Some(cur) = self.shared.lock().current.as_mut() {
            cur.prompt = None;
        }
        self.shared
            .hub
            .publish("answered", &json!({"run": self.run, "ok": answer.is_ok()}));
        let answer = answer?;
        (self.hands)(a)?;
        Ok(answer)
    }
}

/// Publishes the run as it goes, and keeps the bench's view of it current: the step, the
/// deck (where the guard's model puts the tool, and whether the keep-out holds, from the
/// lines the board acknowledged).
struct Live {
    shared: Arc<Shared>,
    run: String,
    guard: crate::guard::Guard,
}

impl Live {
    fn update(&self, f: impl FnOnce(&mut Current)) {
        if let Some(cur) = self.shared.lock().current.as_mut() {
            f(cur);
        }
    }

    fn deck(&self, f: impl FnOnce(&mut crate::draw::DeckState)) {
        if let Some((_, d)) = self.shared.lock().deck.as_mut() {
            f(d);
        }
    }
}

/// Where the ledger has each tube, as the deck view draws it (`None`: in the gripper).
fn ledger_places(l: &Ledger) -> Vec<(String, Option<crate::plan::Place>)> {
    l.entries()
        .iter()
        .map(|e| {
            let at = match &e.at {
                crate::exec::Where::Place(p) => Some(p.clone()),
                crate::exec::Where::Gripper { .. } => None,
            };
            (e.tube.clone(), at)
        })
        .collect()
}

impl Observer for Live {
    fn step_started(&mut self, n: usize, step: &PlanStep, lines: usize, t: f64) -> io::Result<()> {
        let text = step.action.to_string();
        self.update(|c| {
            c.step = n;
            c.step_text = text.clone();
            c.line = 0;
            c.lines = lines;
            c.t = t;
        });
        self.shared.hub.publish(
            "step",
            &json!({"run": self.run, "n": n, "kind": step.action.kind(), "text": text, "line": step.line, "lines": lines, "added": step.is_added(), "t": t}),
        );
        Ok(())
    }

    fn acked(&mut self, part: Part, line: &str, _reply: &str, t: f64) -> io::Result<()> {
        // The executor's own guard passed the line before it went; this one only follows.
        if self.guard.check(line).is_ok() {
            let p = self.guard.position();
            let tool = p[0].zip(p[1]).map(|(x, y)| [x, y]);
            let turning = self.guard.keep_out_in_force();
            self.deck(|d| {
                d.tool = tool;
                d.turning = turning;
            });
        }
        let step = matches!(part, Part::Step(_));
        self.update(|c| {
            if step {
                c.line += 1;
            }
            c.t = t;
        });
        self.shared
            .hub
            .publish("line", &json!({"run": self.run, "line": line, "t": t}));
        Ok(())
    }

    fn detection(
        &mut self,
        _part: Part,
        _capture: usize,
        _frame: &opencv::core::Mat,
        d: Option<&crate::vision::Detection>,
        verdict: Result<f64, &str>,
        labels: &[crate::vision::BucketVerdict],
        t: f64,
    ) -> io::Result<()> {
        let mut n = 0;
        self.update(|c| {
            n = c.frames;
            c.frames += 1;
        });
        if let Ok(deg) = verdict {
            self.deck(|d| d.rotor_deg = deg);
        }
        self.shared.hub.publish(
            "frame",
            &json!({"run": self.run, "frame": n, "buckets": d.map(|d| d.buckets.len()), "rotor_deg": verdict.as_ref().ok(), "why": verdict.err(), "expected": labels, "t": t}),
        );
        Ok(())
    }

    fn step_finished(&mut self, n: usize, t: f64, ledger: &Ledger) -> io::Result<()> {
        let places = ledger_places(ledger);
        self.deck(|d| d.tubes = places);
        self.shared.hub.publish(
            "done",
            &json!({"run": self.run, "n": n, "t": t, "ledger": ledger_json(ledger)}),
        );
        Ok(())
    }

    fn stopped(&mut self, e: &ExecError, t: f64, ledger: &Ledger) -> io::Result<()> {
        let places = ledger_places(ledger);
        self.deck(|d| d.tubes = places);
        self.shared.hub.publish(
            "stopped",
            &json!({"run": self.run, "why": e.to_string(), "t": t, "ledger": ledger_json(ledger)}),
        );
        Ok(())
    }

    fn finished(&mut self, report: &RunReport, ledger: &Ledger) -> io::Result<()> {
        self.shared.hub.publish(
            "finished",
            &json!({"run": self.run, "machine_s": report.machine_time_s, "ledger": ledger_json(ledger)}),
        );
        Ok(())
    }
}
