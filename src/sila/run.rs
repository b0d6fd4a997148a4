//! `RunProtocol`, an observable command, and the `BenchState` property: each execution
//! followed from the server's own events ([`crate::web::BenchHandle::listen`]), the ones
//! the page's Server-Sent Events carry, so that a run looks the same from either face.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use serde_json::Value;
use tokio::sync::watch;

use super::pb::framework::{self, execution_info::CommandStatus};
use super::pb::protocol_runner::{
    run_protocol_intermediate_responses::ProgressStruct,
    run_protocol_responses::LedgerStruct,
    subscribe_bench_state_responses::{bench_state_struct, BenchStateStruct},
};
use super::status::string;

/// How many executions are kept once they have ended; the oldest beyond these are
/// forgotten, and their UUIDs then answer as unknown.
pub const KEPT_EXECUTIONS: usize = 256;

/// A tube and where the ledger has it, as the events carry it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Place {
    pub tube: String,
    pub at: String,
    pub doubt: String,
}

fn places(ledger: &Value) -> Vec<Place> {
    ledger
        .as_array()
        .map(|a| {
            a.iter()
                .map(|e| Place {
                    tube: e["tube"].as_str().unwrap_or_default().to_owned(),
                    at: e["at"].as_str().unwrap_or_default().to_owned(),
                    doubt: e["doubt"].as_str().unwrap_or_default().to_owned(),
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The defined execution error of `RunProtocol` for a labrun code: `labrun::plan::unknown_tube`
/// is `PlanUnknownTube` (`scripts/sila_codes.py` writes every code into the feature's
/// definition by the same rule).
pub fn code_error(code: &str) -> String {
    code.split("::")
        .skip(1)
        .flat_map(|p| p.split('_'))
        .map(|w| {
            let mut c = w.chars();
            c.next()
                .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
                .unwrap_or_default()
        })
        .collect()
}

/// How an execution ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    Finished {
        run: String,
        ledger: Vec<Place>,
    },
    /// A defined execution error of the feature, by its identifier, and its message.
    Failed {
        error: String,
        message: String,
    },
}

#[derive(Debug, Clone, Default)]
struct Exec {
    ticket: Option<u64>,
    run: String,
    steps: usize,
    estimate_s: f64,
    t: f64,
    done: usize,
    started: bool,
    /// The step under way: its number, kind and text.
    step: (usize, String, String),
    events: Vec<ProgressStruct>,
    end: Option<End>,
}

/// Where an execution is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum State {
    /// On the queue, by its ticket.
    Queued(u64),
    /// Under way: its ticket, and its run.
    Running(u64, String),
    Ended,
}

/// The bench as `BenchState` reports it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Now {
    pub run: String,
    pub step: usize,
    pub steps: usize,
    pub step_text: String,
    pub prompt: String,
    pub spinning: bool,
    pub ledger: Vec<Place>,
}

#[derive(Default)]
struct Runs {
    execs: HashMap<String, Exec>,
    by_ticket: HashMap<u64, String>,
    by_run: HashMap<String, String>,
    ended: VecDeque<String>,
    now: Now,
}

/// Every execution this server was asked for, and the bench now.
pub struct Tracker {
    runs: Mutex<Runs>,
    changed: watch::Sender<u64>,
}

/// What an execution's info stream sends: its status, the share of its steps done, and
/// the machine time left by the plan's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    pub status: CommandStatus,
    pub progress: f64,
    pub remaining_s: f64,
}

fn progress(
    kind: &str,
    n: usize,
    steps: usize,
    step: &(usize, String, String),
    t: f64,
    prompt: &str,
) -> ProgressStruct {
    ProgressStruct {
        kind: string(kind),
        step_number: Some(framework::Integer { value: n as i64 }),
        step_count: Some(framework::Integer {
            value: steps as i64,
        }),
        step_kind: string(step.1.clone()),
        step_text: string(step.2.clone()),
        machine_seconds: Some(framework::Real { value: t }),
        prompt: string(prompt),
    }
}

impl Tracker {
    pub fn new() -> Arc<Tracker> {
        Arc::new(Tracker {
            runs: Mutex::default(),
            changed: watch::channel(0).0,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Runs> {
        self.runs.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn bump(&self) {
        self.changed.send_modify(|v| *v = v.wrapping_add(1));
    }

    /// A receiver woken at every change.
    pub fn watch(&self) -> watch::Receiver<u64> {
        self.changed.subscribe()
    }

    /// A new execution, waiting; `queue` puts it on the bench's queue with the tracker held,
    /// so that none of its run's events can come before the tracker knows its ticket.
    pub fn begin<E>(&self, uuid: &str, queue: impl FnOnce() -> Result<u64, E>) -> Result<(), E> {
        let mut runs = self.lock();
        let ticket = queue()?;
        runs.execs.insert(
            uuid.to_owned(),
            Exec {
                ticket: Some(ticket),
                ..Exec::default()
            },
        );
        runs.by_ticket.insert(ticket, uuid.to_owned());
        drop(runs);
        self.bump();
        Ok(())
    }

    /// An execution that ended before it reached the bench (an invalid protocol, say).
    pub fn refuse(&self, uuid: &str, error: String, message: String) {
        let mut runs = self.lock();
        runs.execs.insert(
            uuid.to_owned(),
            Exec {
                end: Some(End::Failed { error, message }),
                ..Exec::default()
            },
        );
        Self::ended(&mut runs, uuid);
        drop(runs);
        self.bump();
    }

    fn ended(runs: &mut Runs, uuid: &str) {
        runs.ended.push_back(uuid.to_owned());
        while runs.ended.len() > KEPT_EXECUTIONS {
            if let Some(old) = runs.ended.pop_front() {
                if let Some(e) = runs.execs.remove(&old) {
                    if let Some(t) = e.ticket {
                        runs.by_ticket.remove(&t);
                    }
                    runs.by_run.remove(&e.run);
                }
            }
        }
    }

    /// One of the server's events.
    pub fn on_event(&self, kind: &str, data: &Value) {
        let mut runs = self.lock();
        let runs = &mut *runs;
        let run = data["run"].as_str().unwrap_or_default();
        let by_ticket = data["ticket"]
            .as_u64()
            .and_then(|t| runs.by_ticket.get(&t).cloned());
        let uuid = by_ticket.or_else(|| runs.by_run.get(run).cloned());
        let t = data["t"].as_f64();
        match kind {
            "started" => {
                runs.now = Now {
                    run: run.to_owned(),
                    steps: data["steps"].as_u64().unwrap_or(0) as usize,
                    ledger: std::mem::take(&mut runs.now.ledger),
                    ..Now::default()
                };
            }
            "step" => {
                runs.now.step = data["n"].as_u64().unwrap_or(0) as usize;
                runs.now.step_text = data["text"].as_str().unwrap_or_default().to_owned();
                runs.now.spinning = data["kind"] == "spin";
            }
            "done" | "stopped" | "finished" => {
                runs.now.ledger = places(&data["ledger"]);
                runs.now.spinning = false;
            }
            "prompt" => runs.now.prompt = data["message"].as_str().unwrap_or_default().to_owned(),
            "answered" => runs.now.prompt.clear(),
            "ended" => {
                runs.now = Now {
                    ledger: places(&data["ledger"]),
                    ..Now::default()
                };
            }
            _ => {}
        }
        if let Some(uuid) = uuid {
            if let Some(e) = runs.execs.get_mut(&uuid) {
                if let Some(t) = t {
                    e.t = t;
                }
                match kind {
                    "started" => {
                        e.started = true;
                        e.run = run.to_owned();
                        e.steps = data["steps"].as_u64().unwrap_or(0) as usize;
                        e.estimate_s = data["estimate_s"].as_f64().unwrap_or(0.0);
                        runs.by_run.insert(run.to_owned(), uuid.clone());
                    }
                    "step" => {
                        e.step = (
                            data["n"].as_u64().unwrap_or(0) as usize,
                            data["kind"].as_str().unwrap_or_default().to_owned(),
                            data["text"].as_str().unwrap_or_default().to_owned(),
                        );
                    }
                    "done" => {
                        e.done = data["n"].as_u64().unwrap_or(0) as usize;
                        let p = progress("step", e.done, e.steps, &e.step, e.t, "");
                        e.events.push(p);
                    }
                    "prompt" => {
                        let message = data["message"].as_str().unwrap_or_default();
                        let p = progress("prompt", e.step.0, e.steps, &e.step, e.t, message);
                        e.events.push(p);
                    }
                    "answered" => {
                        let p = progress("answered", e.step.0, e.steps, &e.step, e.t, "");
                        e.events.push(p);
                    }
                    "ended" => {
                        e.end = Some(if data["ok"] == true {
                            End::Finished {
                                run: run.to_owned(),
                                ledger: places(&data["ledger"]),
                            }
                        } else {
                            let code = data["code"].as_str();
                            End::Failed {
                                error: code.map_or_else(|| "RunStopped".to_owned(), code_error),
                                message: format!(
                                    "{}run {run} {}",
                                    code.map(|c| format!("{c}: ")).unwrap_or_default(),
                                    data["how"].as_str().unwrap_or("stopped")
                                ),
                            }
                        });
                    }
                    "refused" => {
                        let code = data["code"].as_str().unwrap_or("labrun::web::bench");
                        let why = data["why"].as_str().unwrap_or_default();
                        e.end = Some(End::Failed {
                            error: code_error(code),
                            message: format!("{code}: {why}"),
                        });
                    }
                    _ => {}
                }
                if e.end.is_some() && matches!(kind, "ended" | "refused") {
                    Self::ended(runs, &uuid);
                }
            }
        }
        self.bump();
    }

    /// An execution's info, or `None` for a UUID this server does not know.
    pub fn info(&self, uuid: &str) -> Option<Info> {
        let runs = self.lock();
        let e = runs.execs.get(uuid)?;
        let status = match &e.end {
            Some(End::Finished { .. }) => CommandStatus::FinishedSuccessfully,
            Some(End::Failed { .. }) => CommandStatus::FinishedWithError,
            None if e.started => CommandStatus::Running,
            None => CommandStatus::Waiting,
        };
        let progress = match &e.end {
            Some(End::Finished { .. }) => 1.0,
            _ if e.steps > 0 => e.done as f64 / e.steps as f64,
            _ => 0.0,
        };
        let remaining_s = if e.end.is_some() {
            0.0
        } else {
            (e.estimate_s - e.t).max(0.0)
        };
        Some(Info {
            status,
            progress,
            remaining_s,
        })
    }

    /// An execution's intermediate responses from the `from`th on, and whether it has
    /// ended; `None` for an unknown UUID.
    pub fn events(&self, uuid: &str, from: usize) -> Option<(Vec<ProgressStruct>, bool)> {
        let runs = self.lock();
        let e = runs.execs.get(uuid)?;
        Some((
            e.events.get(from..).map(<[_]>::to_vec).unwrap_or_default(),
            e.end.is_some(),
        ))
    }

    /// How an execution ended: `Some(None)` while it is still going.
    pub fn end(&self, uuid: &str) -> Option<Option<End>> {
        let runs = self.lock();
        Some(runs.execs.get(uuid)?.end.clone())
    }

    /// Where an execution is: `None` for an unknown UUID.
    pub fn state(&self, uuid: &str) -> Option<State> {
        let runs = self.lock();
        let e = runs.execs.get(uuid)?;
        Some(match (&e.end, e.started) {
            (Some(_), _) => State::Ended,
            (None, true) => State::Running(e.ticket.unwrap_or(0), e.run.clone()),
            (None, false) => State::Queued(e.ticket.unwrap_or(0)),
        })
    }

    pub fn now(&self) -> Now {
        self.lock().now.clone()
    }
}

pub fn ledger(places: &[Place]) -> Vec<LedgerStruct> {
    places
        .iter()
        .map(|p| LedgerStruct {
            tube: string(p.tube.clone()),
            location: string(p.at.clone()),
            in_doubt: string(p.doubt.clone()),
        })
        .collect()
}

pub fn bench_state(now: &Now) -> BenchStateStruct {
    BenchStateStruct {
        run_id: string(now.run.clone()),
        step_number: Some(framework::Integer {
            value: now.step as i64,
        }),
        step_count: Some(framework::Integer {
            value: now.steps as i64,
        }),
        step_text: string(now.step_text.clone()),
        prompt: string(now.prompt.clone()),
        centrifuge: string(if now.spinning { "spinning" } else { "at rest" }),
        ledger: now
            .ledger
            .iter()
            .map(|p| bench_state_struct::LedgerStruct {
                tube: string(p.tube.clone()),
                location: string(p.at.clone()),
                in_doubt: string(p.doubt.clone()),
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn an_execution_follows_its_runs_events_and_not_another_runs() {
        let t = Tracker::new();
        t.begin::<()>("u1", || Ok(7)).unwrap();
        assert_eq!(t.info("u1").unwrap().status, CommandStatus::Waiting);
        // Another run's events (ticket 6) leave it alone.
        t.on_event(
            "started",
            &json!({"ticket": 6, "run": "other", "steps": 3, "estimate_s": 9.0}),
        );
        t.on_event(
            "done",
            &json!({"run": "other", "n": 1, "t": 1.0, "ledger": []}),
        );
        assert_eq!(t.events("u1", 0).unwrap().0.len(), 0);
        t.on_event(
            "started",
            &json!({"ticket": 7, "run": "r7", "steps": 2, "estimate_s": 10.0}),
        );
        t.on_event(
            "step",
            &json!({"run": "r7", "n": 1, "kind": "load", "text": "load a", "t": 0.0}),
        );
        t.on_event(
            "done",
            &json!({"run": "r7", "n": 1, "t": 4.0, "ledger": [{"tube": "a", "at": "bucket 1"}]}),
        );
        let i = t.info("u1").unwrap();
        assert_eq!(
            (i.status, i.progress, i.remaining_s),
            (CommandStatus::Running, 0.5, 6.0)
        );
        assert_eq!(t.now().ledger[0].at, "bucket 1");
        t.on_event("prompt", &json!({"run": "r7", "message": "Close the lid"}));
        assert_eq!(t.now().prompt, "Close the lid");
        t.on_event(
            "ended",
            &json!({"ticket": 7, "run": "r7", "ok": true, "how": "finished", "ledger": []}),
        );
        let (events, ended) = t.events("u1", 0).unwrap();
        assert!(ended);
        assert_eq!(events.len(), 2);
        assert_eq!(events[1].prompt.as_ref().unwrap().value, "Close the lid");
        assert!(matches!(t.end("u1"), Some(Some(End::Finished { .. }))));
        assert_eq!(
            t.info("u1").unwrap().status,
            CommandStatus::FinishedSuccessfully
        );
        assert!(t.info("nope").is_none());
    }

    #[test]
    fn a_code_is_named_as_its_defined_error() {
        assert_eq!(code_error("labrun::plan::unknown_tube"), "PlanUnknownTube");
        assert_eq!(code_error("labrun::exec::interrupted"), "ExecInterrupted");
        assert_eq!(code_error("labrun::web::resume_board"), "WebResumeBoard");
    }

    #[test]
    fn only_the_newest_ended_executions_are_kept() {
        let t = Tracker::new();
        for i in 0..KEPT_EXECUTIONS + 3 {
            t.refuse(&format!("u{i}"), "InvalidProtocol".into(), String::new());
        }
        assert!(t.info("u0").is_none());
        assert!(t.info("u2").is_none());
        assert!(t.info("u3").is_some());
    }
}
