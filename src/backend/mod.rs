//! The executor's view of the hardware: a [`Gantry`] that takes G-code lines one at a time
//! and acknowledges them, and a [`Camera`] that gives frames. Every failure carries an
//! [`ErrorKind`], and the executor decides from the kind whether to retry or stop safely.
//!
//! Backends: [`Recorder`] (a dry run that only writes lines down), [`serial::SerialGantry`]
//! (a Duet over USB serial), [`HttpGantry`] (a Duet over its HTTP API), [`FileCamera`]
//! (frames from image files) and [`DeviceCamera`] (a V4L2 device through OpenCV videoio).
//! The simulator's own backends implement the same traits beside it (`sim::host`, and the
//! served simulator's clients in `server::client`). Only this module touches video capture,
//! serial ports and the network on the host's side. What the board's words mean comes from
//! [`crate::rrf`]; nothing here imports the simulator.

mod camera;
#[cfg(feature = "hardware")]
pub mod http;
#[cfg(feature = "hardware")]
pub mod serial;

pub use camera::{Camera, DeviceCamera, FileCamera};
#[cfg(feature = "hardware")]
pub use http::HttpGantry;

use miette::Diagnostic;
use thiserror::Error;

use crate::rrf::{read_reply, Answer};

/// What went wrong, as far as the executor needs to know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// No acknowledgement in time: the line may or may not have been executed.
    Timeout,
    /// The link or device went away.
    Disconnected,
    /// The board refused the command (`Error:`), or ignored one it does not support.
    Rejected,
    /// The machine reports a fault (emergency stop, halted, a failed capture).
    Fault,
}

impl ErrorKind {
    /// Worth another try once the state is known: a timeout or a lost link. A refusal or a
    /// fault is not, since the same command would meet the same answer.
    pub fn retryable(self) -> bool {
        matches!(self, ErrorKind::Timeout | ErrorKind::Disconnected)
    }

    /// What happened, in a few words.
    pub fn describe(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "no answer from the board",
            ErrorKind::Disconnected => "the link to the board was lost",
            ErrorKind::Rejected => "the board refused a command",
            ErrorKind::Fault => "the machine reported a fault",
        }
    }

    fn code(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "labrun::backend::timeout",
            ErrorKind::Disconnected => "labrun::backend::disconnected",
            ErrorKind::Rejected => "labrun::backend::rejected",
            ErrorKind::Fault => "labrun::backend::fault",
        }
    }
}

/// A backend failure: its kind, what happened, and the line being sent, if any.
#[derive(Debug, Clone, Error)]
#[error("{message}")]
pub struct BackendError {
    pub kind: ErrorKind,
    pub message: String,
    pub line: Option<String>,
}

impl BackendError {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        BackendError {
            kind,
            message: message.into(),
            line: None,
        }
    }

    pub fn on_line(mut self, line: &str) -> Self {
        self.line = Some(line.to_owned());
        self
    }
}

impl Diagnostic for BackendError {
    fn code<'a>(&'a self) -> Option<Box<dyn std::fmt::Display + 'a>> {
        Some(Box::new(self.kind.code()))
    }

    fn help<'a>(&'a self) -> Option<Box<dyn std::fmt::Display + 'a>> {
        let help = match self.kind {
            ErrorKind::Timeout => "the line may not have run: query the machine's state before sending anything that moves it",
            ErrorKind::Disconnected => "check the cable or the device; the run can be resumed once it is back",
            ErrorKind::Rejected => "the firmware refused the command: check the machine file against the board's config.g",
            ErrorKind::Fault => "the machine stopped itself; see where every tube is before going on",
        };
        Some(Box::new(help))
    }
}

/// A gantry that takes G-code, one line at a time.
pub trait Gantry {
    /// Sends one line and waits for its acknowledgement; returns the reply text that came
    /// before the `ok` (empty for most commands).
    fn send(&mut self, line: &str) -> Result<String, BackendError>;

    /// Seconds of machine time since the link opened: simulated, or the wall clock.
    fn clock(&self) -> f64;

    /// The message box the board shows on its panels (Duet Web Control, PanelDue):
    /// `state.messageBox.seq`, or `None` when it shows none. RRF makes a box for an M291
    /// that came over HTTP or from a file, and none for one that came over USB, which only
    /// prints the message (`RepRap::SendAlert`). The executor asks while an operator step
    /// waits, to see whether somebody answered on the panel; the question is not a step's
    /// line and is not journalled. By default it is `M409 K"state.messageBox"`; a reply
    /// that does not say is an error of kind [`ErrorKind::Rejected`].
    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        ask(
            self,
            MESSAGE_BOX_QUERY,
            "names no message box",
            crate::rrf::parse_message_box,
        )
    }

    /// The value the board's output `port` has now (`state.gpOut[port].pwm`, 0 to 1): 0
    /// where the port is not configured (a board that reset has none). `None` where the
    /// gantry cannot say (a dry run). By default `M409 K"state.gpOut"` (the whole array:
    /// RRF's keys take `[]`, not an index); a reply that says nothing readable is an error
    /// of kind [`ErrorKind::Rejected`].
    fn output(&mut self, port: u32) -> Result<Option<f64>, BackendError> {
        let what = format!("gives no value for port {port}");
        ask(self, "M409 K\"state.gpOut\"", &what, |r| {
            crate::rrf::parse_output(r, port)
        })
        .map(Some)
    }
}

/// Sends the query `line` and reads its reply with `parse`; a reply it cannot read is
/// [`ErrorKind::Rejected`]: "the board's answer to `line` {what}". A blank reply is no
/// answer (over HTTP, `M409 K"state.gpOut"` once came back blank in 176 resumed runs of the
/// crash test, and the run stopped): the query changes nothing on the board, so it is
/// asked again, up to [`ASKS`] times in all.
fn ask<G: Gantry + ?Sized, T>(
    g: &mut G,
    line: &str,
    what: &str,
    parse: impl Fn(&str) -> Option<T>,
) -> Result<T, BackendError> {
    let mut reply = g.send(line)?;
    for _ in 1..ASKS {
        if !reply.trim().is_empty() {
            break;
        }
        reply = g.send(line)?;
    }
    parse(&reply).ok_or_else(|| {
        BackendError::new(
            ErrorKind::Rejected,
            format!(
                "the board's answer to `{line}` {what}: `{}`",
                crate::diag::shown(reply.trim(), 200)
            ),
        )
        .on_line(line)
    })
}

/// How many times [`ask`] sends a query whose reply is blank.
const ASKS: usize = 3;

/// The object-model query for the message box a board shows.
pub const MESSAGE_BOX_QUERY: &str = "M409 K\"state.messageBox\"";

impl<G: Gantry + ?Sized> Gantry for Box<G> {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        (**self).send(line)
    }

    fn clock(&self) -> f64 {
        (**self).clock()
    }

    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        (**self).message_box()
    }

    fn output(&mut self, port: u32) -> Result<Option<f64>, BackendError> {
        (**self).output(port)
    }
}

/// A gantry paced to the wall clock: after each line, it waits until as much real time has
/// passed as machine time has (`labrun FILE --realtime`). A simulated run is fast-forward
/// without it.
pub struct Paced<G: Gantry> {
    inner: G,
    start: std::time::Instant,
    t0: f64,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl<G: Gantry> Paced<G> {
    pub fn new(inner: G) -> Self {
        let t0 = inner.clock();
        Paced {
            inner,
            start: std::time::Instant::now(),
            t0,
            stop: None,
        }
    }

    /// Stops waiting on the wall clock as soon as `stop` is set (a signal), so that the run
    /// can stop safely at once instead of after a long dwell.
    pub fn until(mut self, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.stop = Some(stop);
        self
    }
}

impl<G: Gantry> Gantry for Paced<G> {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let reply = self.inner.send(line);
        let due = self.inner.clock() - self.t0;
        loop {
            let ahead = due - self.start.elapsed().as_secs_f64();
            let stopped = self
                .stop
                .as_ref()
                .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst));
            if !(ahead > 0.0 && ahead.is_finite()) || stopped {
                break;
            }
            std::thread::sleep(std::time::Duration::from_secs_f64(ahead.min(0.05)));
        }
        reply
    }

    fn clock(&self) -> f64 {
        self.inner.clock()
    }

    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        self.inner.message_box()
    }

    fn output(&mut self, port: u32) -> Result<Option<f64>, BackendError> {
        self.inner.output(port)
    }
}

/// What a board's reply text (everything before its `ok`) means to the executor, for a
/// transport that sees only text ([`read_reply`]): a refusal or an ignored command is
/// [`ErrorKind::Rejected`]; anything else is the command's answer. Public for the `reply`
/// fuzz target.
#[doc(hidden)]
pub fn interpret(text: &str, line: &str) -> Result<String, BackendError> {
    match read_reply(text) {
        Answer::Done(answer) => Ok(answer.to_owned()),
        Answer::Refused(e) => {
            let why = match e {
                "Error:" => "(it gave no reason: `Error:` alone)".to_owned(),
                e => crate::diag::shown(e, 400),
            };
            Err(BackendError::new(
                ErrorKind::Rejected,
                format!("the board refused `{line}`: {why}"),
            )
            .on_line(line))
        }
        Answer::Ignored(w) => Err(BackendError::new(
            ErrorKind::Rejected,
            format!("the board ignored `{line}`: {}", crate::diag::shown(w, 400)),
        )
        .on_line(line)),
    }
}

/// A dry-run gantry: every line is acknowledged and written down; nothing moves.
#[derive(Debug, Default)]
pub struct Recorder {
    pub lines: Vec<String>,
}

impl Gantry for Recorder {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        self.lines.push(line.to_owned());
        Ok(String::new())
    }

    fn clock(&self) -> f64 {
        0.0
    }

    /// A dry run shows no box, and asks nothing.
    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        Ok(None)
    }

    /// A dry run cannot say, and asks nothing.
    fn output(&mut self, _port: u32) -> Result<Option<f64>, BackendError> {
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_read_into_kinds_the_executor_can_act_on() {
        assert_eq!(interpret("X:1 Y:2", "M114").unwrap(), "X:1 Y:2");
        let e = interpret("Error: G1: insufficient axes homed", "G1 X10").unwrap_err();
        assert_eq!(e.kind, ErrorKind::Rejected);
        assert_eq!(e.line.as_deref(), Some("G1 X10"));
        assert!(
            e.message.contains("insufficient axes homed"),
            "{}",
            e.message
        );
        let e = interpret("Warning: M5555: command is not supported", "M5555").unwrap_err();
        assert_eq!(e.kind, ErrorKind::Rejected);
        assert!(e.message.contains("ignored"), "{}", e.message);
        assert!(interpret("Error:", "M42 P0 S1")
            .unwrap_err()
            .message
            .contains("no reason"));
    }

    /// Answers each line with the next of its replies, counting the lines.
    struct Replies(Vec<&'static str>, usize);

    impl Gantry for Replies {
        fn send(&mut self, _line: &str) -> Result<String, BackendError> {
            self.1 += 1;
            Ok(self.0.get(self.1 - 1).copied().unwrap_or("").to_owned())
        }

        fn clock(&self) -> f64 {
            0.0
        }
    }

    #[test]
    fn a_blank_reply_to_a_query_is_asked_again_and_an_unreadable_one_is_refused() {
        let on = r#"{"key":"state.gpOut","flags":"","result":[{"pwm":1.0}]}"#;
        let mut g = Replies(vec!["", " ", on], 0);
        assert_eq!(g.output(0).unwrap(), Some(1.0));
        assert_eq!(g.1, 3);
        // Blank every time: asked three times, then refused.
        let mut g = Replies(vec![], 0);
        let e = g.output(0).unwrap_err();
        assert_eq!((e.kind, g.1), (ErrorKind::Rejected, 3));
        // Something that is not the answer is refused at once.
        let mut g = Replies(vec!["ok?", on], 0);
        assert_eq!(g.output(0).unwrap_err().kind, ErrorKind::Rejected);
        assert_eq!(g.1, 1);
    }

    #[test]
    fn the_recorder_keeps_every_line() {
        let mut r = Recorder::default();
        r.send("G28").unwrap();
        r.send("G1 Z160 F1200").unwrap();
        assert_eq!(r.lines, ["G28", "G1 Z160 F1200"]);
    }
}
