//! Any bytes as a board's reply, on the host's side: the first line is the line labrun sent,
//! the rest what the board wrote before its `ok` (decoded as the serial transport decodes
//! it). Reading a reply never panics: `interpret` (serial and HTTP), `classify` (the
//! in-process simulator) for every kind of reply, and the M114 and M409 readers that settle
//! a lost `ok`.
#![no_main]

#[allow(dead_code)] // only `run` here
mod common;

use labrun::backend::serial::{parse_m114, parse_model_number, Timeouts};
use labrun::backend::{classify, interpret, ErrorKind};
use labrun::sim::{Reply, ReplyKind};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| common::run(|| one(data)));

fn one(data: &[u8]) {
    let all = String::from_utf8_lossy(data);
    let (line, text) = all.split_once('\n').unwrap_or(("G1 X10", &all));
    match interpret(text, line) {
        Ok(t) => assert_eq!(t, text, "an answer is passed on as it came"),
        Err(e) => assert_eq!(e.kind, ErrorKind::Rejected, "{e:?}"),
    }
    for kind in [
        ReplyKind::Silent,
        ReplyKind::Ok,
        ReplyKind::Warning,
        ReplyKind::Error,
        ReplyKind::Reset,
    ] {
        let reply = Reply {
            kind,
            text: text.to_owned(),
            at: 0.0,
            waited: 0.0,
        };
        let want = match kind {
            ReplyKind::Ok | ReplyKind::Warning => None,
            ReplyKind::Error => Some(ErrorKind::Rejected),
            ReplyKind::Silent => Some(ErrorKind::Timeout),
            ReplyKind::Reset => Some(ErrorKind::Disconnected),
        };
        match classify(&reply, line) {
            Ok(_) => assert!(want.is_none(), "{kind:?} taken for an answer"),
            Err(e) => assert!(
                want.is_none_or(|k| k == e.kind) && e.kind != ErrorKind::Fault,
                "{kind:?} read as {e:?}"
            ),
        }
    }
    let _ = parse_m114(text);
    let _ = parse_model_number(text);
    let _ = Timeouts::default().for_command(line);
}
