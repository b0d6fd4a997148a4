//! What every face of the server does to its one bench, the page's API and the SiLA 2
//! server ([`crate::sila`]) alike: queue a protocol, answer the operator's prompt, stop the
//! run under way, and follow the run's events. Each goes through the one queue, operator
//! channel and stop flag the runner reads, so no face has logic of its own.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;

use serde_json::json;

use super::{Job, Queued, Shared};
use crate::driver::Compiled;
use crate::syntax::Format;

/// Why a protocol was not queued.
#[derive(Debug)]
pub enum QueueError {
    /// Its text could not be kept beside the runs.
    Save(String),
    ShuttingDown,
}

/// Queues a checked protocol; one that came as text (`file` empty) is first kept under
/// `runs/uploads/`, so that `status` and `resume` find it as they find any run's file. Its
/// ticket, its protocol's name, and how many runs are ahead of it.
pub(crate) fn queue_protocol(
    shared: &Shared,
    name: &str,
    file: PathBuf,
    text: &[u8],
    compiled: Compiled,
) -> Result<(u64, String, usize), QueueError> {
    let file = if file.as_os_str().is_empty() {
        keep_upload(&shared.opts.runs.join("uploads"), name, text)
            .map_err(|e| QueueError::Save(format!("cannot keep the protocol's text: {e}")))?
    } else {
        file
    };
    let mut st = shared.lock();
    if st.shutting_down {
        return Err(QueueError::ShuttingDown);
    }
    st.next_ticket += 1;
    let ticket = st.next_ticket;
    let protocol = compiled.plan.protocol.clone();
    st.queue.push_back(Queued {
        ticket,
        job: Job::Fresh {
            name: file.to_string_lossy().into_owned(),
            compiled: Box::new(compiled),
        },
    });
    let ahead = st.queue.len() - 1 + usize::from(st.current.is_some());
    drop(st);
    shared.wake.notify_all();
    Ok((ticket, protocol, ahead))
}

/// Keeps a protocol's text as a new file in `dir`, named by the time and `name`. Texts that
/// come within the same second get `-2`, `-3`, … after the time: none replaces another.
fn keep_upload(dir: &Path, name: &str, text: &[u8]) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let stamp = crate::exec::journal::utc_stamp(std::time::SystemTime::now());
    for n in 1..=1000 {
        let path = if n == 1 {
            dir.join(format!("{stamp}-{name}"))
        } else {
            dir.join(format!("{stamp}-{n}-{name}"))
        };
        match std::fs::File::create_new(&path) {
            Ok(mut f) => {
                f.write_all(text)?;
                f.sync_all()?;
                return Ok(path);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other(
        "a thousand protocols came within one second",
    ))
}

/// Stops run `id` safely, if it is the one under way.
pub(crate) fn stop_run(shared: &Shared, id: &str) -> bool {
    let mut st = shared.lock();
    match st.current.as_mut() {
        Some(c) if c.id == id => {
            c.stopping = true;
            shared.stop.store(true, Ordering::SeqCst);
            drop(st);
            shared.hub.publish("stopping", &json!({"run": id}));
            true
        }
        _ => false,
    }
}

/// Why a run could not be paused or resumed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldError {
    /// That run is not the one under way.
    NotRunning,
    /// It is already paused (to pause), or not paused (to resume).
    State,
}

/// Holds run `id` before its next step (`pause`), or lets it go on (`!pause`).
pub(crate) fn hold(shared: &Shared, id: &str, pause: bool) -> Result<(), HoldError> {
    let mut st = shared.lock();
    let Some(c) = st.current.as_mut().filter(|c| c.id == id) else {
        return Err(HoldError::NotRunning);
    };
    if c.paused == pause {
        return Err(HoldError::State);
    }
    c.paused = pause;
    shared.pause.store(pause, Ordering::SeqCst);
    drop(st);
    shared.hub.publish(
        if pause { "paused" } else { "resumed" },
        &json!({"run": id}),
    );
    Ok(())
}

/// Answers the operator's prompt of run `id`, if that run is waiting on one.
pub(crate) fn answer(shared: &Shared, id: &str) -> bool {
    let running = shared
        .lock()
        .current
        .as_ref()
        .is_some_and(|c| c.id == id && c.prompt.is_some());
    let tx = shared
        .answer
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone();
    match tx {
        Some(tx) if running => tx.try_send(()).is_ok(),
        _ => false,
    }
}

/// A face's hold on the server's bench ([`super::WebServer::handle`]).
#[derive(Clone)]
pub struct BenchHandle(pub(super) Arc<Shared>);

/// What a face reads of the run under way.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Under {
    pub run: String,
    pub step: usize,
    pub steps: usize,
    pub step_text: String,
    pub prompt: Option<String>,
    pub paused: bool,
}

impl BenchHandle {
    pub fn machine(&self) -> &crate::machine::Machine {
        &self.0.machine
    }

    /// The built-in name or file the machine was given by.
    pub fn machine_name(&self) -> &str {
        &self.0.opts.machine
    }

    /// Whether the bench is the built-in simulator.
    pub fn simulated(&self) -> bool {
        self.0.opts.bench == super::WebBench::Sim
    }

    /// A protocol's text checked and planned for this bench, as a file is.
    pub fn check(
        &self,
        name: &str,
        bytes: &[u8],
        format: Format,
    ) -> Result<Compiled, crate::diag::Diagnostics> {
        crate::driver::compile_for_bench(name, bytes, format, &self.0.machine, &self.0.opts.machine)
    }

    /// The protocol file named `name` in the bench's protocols folder: its path and bytes;
    /// `None` for a name that is not one of them (no path reaches anything else).
    pub fn protocol(&self, name: &str) -> Option<std::io::Result<(PathBuf, Vec<u8>)>> {
        let dir: &Path = &self.0.opts.protocols;
        let n = super::api::protocol_names(dir)
            .into_iter()
            .find(|n| n == name)?;
        let file = dir.join(n);
        Some(std::fs::read(&file).map(|b| (file, b)))
    }

    /// Queues a checked protocol, as the page does (a text is kept under `runs/uploads/`):
    /// the ticket the run's events carry.
    pub fn queue(
        &self,
        name: &str,
        file: PathBuf,
        text: &[u8],
        compiled: Compiled,
    ) -> Result<u64, QueueError> {
        queue_protocol(&self.0, name, file, text, compiled).map(|(t, _, _)| t)
    }

    pub fn answer(&self, run: &str) -> bool {
        answer(&self.0, run)
    }

    pub fn stop(&self, run: &str) -> bool {
        stop_run(&self.0, run)
    }

    /// Stops the run under way safely, and empties the queue behind it: what `CancelAll`
    /// asks. The runs taken off the queue, by ticket.
    pub fn stop_all(&self) -> Vec<u64> {
        let mut st = self.0.lock();
        let dropped: Vec<u64> = st.queue.drain(..).map(|q| q.ticket).collect();
        let current = st.current.as_ref().map(|c| c.id.clone());
        drop(st);
        for t in &dropped {
            self.0.hub.publish(
                "refused",
                &json!({"ticket": t, "run": "", "code": "labrun::web::cancelled", "why": "cancelled before it started"}),
            );
        }
        if let Some(id) = current {
            stop_run(&self.0, &id);
        }
        dropped
    }

    /// Cancels the run of `ticket`: taken off the queue if it is still there, stopped
    /// safely if it is under way, or stopped as soon as it starts if the runner has taken it
    /// but not begun. False once it has ended.
    pub fn cancel(&self, ticket: u64) -> bool {
        let mut st = self.0.lock();
        if st.done.iter().any(|d| d.0 == ticket) {
            return false;
        }
        let before = st.queue.len();
        st.queue.retain(|q| q.ticket != ticket);
        if st.queue.len() < before {
            drop(st);
            self.0.hub.publish(
                "refused",
                &json!({"ticket": ticket, "run": "", "code": "labrun::web::cancelled", "why": "cancelled before it started"}),
            );
            return true;
        }
        match st.current.as_ref().filter(|c| c.ticket == ticket) {
            Some(c) => {
                let id = c.id.clone();
                drop(st);
                stop_run(&self.0, &id)
            }
            None => {
                st.doomed.insert(ticket);
                true
            }
        }
    }

    /// Pauses run `run` before its next step (`pause`), or lets it go on.
    pub fn hold(&self, run: &str, pause: bool) -> Result<(), HoldError> {
        hold(&self.0, run, pause)
    }

    /// The run under way, if any.
    pub fn under_way(&self) -> Option<Under> {
        self.0.lock().current.as_ref().map(|c| Under {
            run: c.id.clone(),
            step: c.step,
            steps: c.steps,
            step_text: c.step_text.clone(),
            prompt: c.prompt.clone(),
            paused: c.paused,
        })
    }

    /// Calls `f` with every event the server publishes (its kind and data, as the page's
    /// Server-Sent Events carry them), on the publishing thread, in order, none dropped. `f`
    /// must be quick and must not call back into the server.
    pub fn listen(&self, f: impl Fn(&str, &serde_json::Value) + Send + Sync + 'static) {
        self.0.hub.listen(Box::new(f));
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn texts_uploaded_within_one_second_are_each_kept() {
        let dir = tempfile::tempdir().unwrap();
        let paths: Vec<_> = (0..3)
            .map(|i| super::keep_upload(dir.path(), "p.proto", format!("{i}").as_bytes()).unwrap())
            .collect();
        for (i, p) in paths.iter().enumerate() {
            assert_eq!(std::fs::read_to_string(p).unwrap(), i.to_string());
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
    }
}
