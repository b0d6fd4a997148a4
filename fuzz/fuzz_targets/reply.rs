//! Any bytes as a board's reply, on the host's side: the first line is the line labrun sent,
//! the rest what the board wrote before its `ok` (decoded as the serial transport decodes
//! it). Reading a reply never panics: `rrf::read_reply` and the executor's `interpret`
//! (serial, HTTP and the in-process simulator all read replies through them), and the M114
//! and M409 readers that settle a lost `ok`.
#![no_main]

#[allow(dead_code)] // only `run` here
mod common;

use labrun::backend::serial::Timeouts;
use labrun::backend::{interpret, ErrorKind};
use labrun::rrf::{parse_m114, parse_model_number, read_reply, Answer};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| common::run(|| one(data)));

fn one(data: &[u8]) {
    let all = String::from_utf8_lossy(data);
    let (line, text) = all.split_once('\n').unwrap_or(("G1 X10", &all));
    let answer = read_reply(text);
    match interpret(text, line) {
        Ok(t) => {
            assert_eq!(t, text, "an answer is passed on as it came");
            assert_eq!(answer, Answer::Done(text));
        }
        Err(e) => {
            assert_eq!(e.kind, ErrorKind::Rejected, "{e:?}");
            assert!(matches!(answer, Answer::Refused(_) | Answer::Ignored(_)));
        }
    }
    if let Answer::Refused(l) | Answer::Ignored(l) = answer {
        assert!(text.lines().any(|t| t.trim() == l), "{l:?} is a line of the reply");
    }
    if let Some(at) = parse_m114(text) {
        assert!(at.iter().all(|v| v.is_finite()), "{at:?}");
    }
    let _ = parse_model_number(text);
    let _ = Timeouts::default().for_command(line);
}
