//! The serial transport against a hostile board: a scripted fake on a pty that answers each
//! line the host sends with whatever bytes a scenario wants (garbage, a line with no end, a
//! megabyte line, an `ok` for nothing, invalid UTF-8, NULs, `Error:` alone, a lone CR, a
//! flood of messages, a resend RRF never asks for). Each ends in a clear `BackendError` of
//! the right kind, or a correct success, within a bounded time and in bounded memory.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use std::io;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use labrun::backend::serial::{Dialect, SerialGantry, SerialOptions};
use labrun::backend::{BackendError, ErrorKind, Gantry};
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use rand::{Rng, SeedableRng};

/// Longer than any scenario may take, on a loaded machine.
const BOUND: Duration = Duration::from_secs(20);

const HELLO: &[u8] =
    b"FIRMWARE_NAME: RepRapFirmware for Duet 2 WiFi/Ethernet FIRMWARE_VERSION: 3.5.1\nok\n";

fn fast() -> SerialOptions {
    common::fast_serial()
}

/// How the fake board answers one command (the line without its number and checksum).
type Script = Box<dyn FnMut(&str) -> Vec<u8> + Send>;

/// A scripted board on a pty. It answers M115 as RRF and everything else with `ok`, unless
/// the scenario's script says otherwise; it records every command it was sent.
struct Board {
    device: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    seen: Arc<Mutex<Vec<String>>>,
    // The board's end of the pty, kept open so that bytes written before the host opens
    // it wait there, as a board's would.
    _slave: OwnedFd,
}

impl Board {
    /// A board that first writes `greeting` (before anyone asks), then answers by `script`.
    fn new(
        greeting: &[u8],
        mut script: impl FnMut(&str) -> Option<Vec<u8>> + Send + 'static,
    ) -> Board {
        let pty = openpty(None, None).expect("a pty");
        let mut t = tcgetattr(pty.slave.as_fd()).unwrap();
        cfmakeraw(&mut t);
        tcsetattr(pty.slave.as_fd(), SetArg::TCSANOW, &t).unwrap();
        let flags = fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).unwrap();
        fcntl(
            pty.master.as_raw_fd(),
            FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
        )
        .unwrap();
        let device =
            std::fs::read_link(format!("/proc/self/fd/{}", pty.slave.as_raw_fd())).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let master = pty.master;
        let greeting = greeting.to_vec();
        let (flag, log) = (stop.clone(), seen.clone());
        let mut script: Script = Box::new(move |cmd| {
            script(cmd).unwrap_or_else(|| match cmd {
                "M115" => HELLO.to_vec(),
                _ => b"ok\n".to_vec(),
            })
        });
        let thread = std::thread::spawn(move || {
            let _ = write_all(&master, &greeting, &flag);
            let mut line = Vec::new();
            let mut buf = [0u8; 4096];
            while !flag.load(Ordering::SeqCst) {
                let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
                if poll(&mut fds, PollTimeout::from(10u8)).unwrap_or(0) == 0 {
                    continue;
                }
                let n = match nix::unistd::read(master.as_raw_fd(), &mut buf) {
                    Ok(0) => break,
                    Ok(n) => n,
                    Err(nix::errno::Errno::EAGAIN) => continue,
                    // EIO: the host closed its end.
                    Err(_) => {
                        std::thread::sleep(Duration::from_millis(5));
                        continue;
                    }
                };
                for &b in &buf[..n] {
                    if b != b'\n' {
                        line.push(b);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).into_owned();
                    line.clear();
                    let cmd = command(&text);
                    log.lock().unwrap().push(cmd.clone());
                    let reply = script(&cmd);
                    if write_all(&master, &reply, &flag).is_err() {
                        return;
                    }
                }
            }
        });
        Board {
            device,
            stop,
            thread: Some(thread),
            seen,
            _slave: pty.slave,
        }
    }

    fn open(&self) -> Result<SerialGantry, BackendError> {
        SerialGantry::open(&self.device.to_string_lossy(), fast())
    }

    fn seen(&self) -> Vec<String> {
        self.seen.lock().unwrap().clone()
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `N12 G90*34` → `G90`.
fn command(line: &str) -> String {
    let body = line.split('*').next().unwrap_or("");
    let body = match body.strip_prefix('N') {
        Some(rest) => rest.split_once(' ').map_or("", |(_, c)| c),
        None => body,
    };
    body.trim().to_owned()
}

/// Writes everything, waiting while the host has not read what came before; gives up when
/// the test is over.
fn write_all(fd: &OwnedFd, mut bytes: &[u8], stop: &AtomicBool) -> io::Result<()> {
    while !bytes.is_empty() {
        if stop.load(Ordering::SeqCst) {
            return Err(io::Error::other("stopped"));
        }
        match nix::unistd::write(fd, bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(nix::errno::Errno::EAGAIN) => {
                let mut fds = [PollFd::new(fd.as_fd(), PollFlags::POLLOUT)];
                let _ = poll(&mut fds, PollTimeout::from(10u8));
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

/// Runs a scenario and checks that it ends in time.
fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let t0 = Instant::now();
    let r = f();
    assert!(t0.elapsed() < BOUND, "{what} took {:?}", t0.elapsed());
    r
}

/// A board that answers `cmd` with `reply` (every time) and everything else normally.
fn answering(cmd: &'static str, reply: Vec<u8>) -> Board {
    Board::new(b"", move |c| (c == cmd).then(|| reply.clone()))
}

fn send_err(board: &Board, line: &str) -> BackendError {
    let mut g = board.open().expect("the handshake works");
    match timed(line, || g.send(line)) {
        Ok(text) => panic!("{line} was acknowledged ({} bytes of reply)", text.len()),
        Err(e) => e,
    }
}

#[test]
fn a_sane_board_works() {
    let board = Board::new(b"", |_| None);
    let mut g = board.open().unwrap();
    assert_eq!(g.dialect(), Dialect::RepRapFirmware);
    assert_eq!(g.send("G90").unwrap(), "");
    assert_eq!(board.seen(), ["M115", "M575 P0 S1", "G90"]);
}

#[test]
fn binary_garbage_instead_of_ok_is_a_timeout_that_says_so() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(6);
    // Random bytes, with no `o` so that no line of them can read `ok`.
    let garbage: Vec<u8> = (0..4096)
        .map(|_| rng.gen::<u8>())
        .map(|b| if b == b'o' { b'x' } else { b })
        .collect();
    let board = answering("G90", garbage);
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(e.message.contains("not text"), "{e}");
    // Garbage before a real `ok` is dropped, and the `ok` counts.
    let board = answering("G90", b"\xff\xfe\x00\x1b[2J\x07\nok\n".to_vec());
    let mut g = board.open().unwrap();
    assert_eq!(timed("G90", || g.send("G90")).unwrap(), "");
    assert_eq!(g.counters.garbage_lines, 1);
}

#[test]
fn a_reply_without_a_line_end_times_out() {
    let board = answering("G90", b"ok".to_vec());
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(e.message.contains("never ended"), "{e}");
}

#[test]
fn a_megabyte_line_is_a_fault_not_a_megabyte_of_memory() {
    // No line end at all.
    let board = answering("G90", vec![b'x'; 1 << 20]);
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    assert!(e.message.contains("longer than 64 KiB"), "{e}");
    // With its line end (and an `ok` after it): a fault all the same, and what is left of
    // it is dropped, so that the next line is answered as it should be.
    let mut line = vec![b'y'; 1 << 20];
    line.extend_from_slice(b"\nok\n");
    let mut first = true;
    let board = Board::new(b"", move |c| {
        (c == "G90" && std::mem::take(&mut first)).then(|| line.clone())
    });
    let mut g = board.open().unwrap();
    let e = timed("G90", || g.send("G90")).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    assert_eq!(timed("G21", || g.send("G21")).unwrap(), "");
}

#[test]
fn an_ok_for_no_command_is_not_taken_for_the_first_commands() {
    // The board says `ok` three times before anyone asked anything.
    let board = Board::new(b"ok\nok\nok\n", |_| None);
    let g = timed("open", || board.open()).unwrap();
    // Had a stray `ok` been taken for M115's, its answer would name no firmware.
    assert_eq!(g.dialect(), Dialect::RepRapFirmware);
}

#[test]
fn an_extra_ok_between_commands_is_not_taken_for_the_next_ones() {
    // M575 is acknowledged twice; G90 is never acknowledged at all. The host must not take
    // the second `ok` for G90's: it drops what came before it sent G90, and times out.
    let board = Board::new(b"", |c| match c {
        "M575 P0 S1" => Some(b"ok\nok\n".to_vec()),
        "G90" => Some(Vec::new()),
        _ => None,
    });
    let mut g = board.open().unwrap();
    let e = timed("G90", || g.send("G90")).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(g.counters.stale >= 1, "{:?}", g.counters);
    // The next line, answered, goes through.
    assert_eq!(timed("G21", || g.send("G21")).unwrap(), "");
    // And an extra `ok` that comes late, after the next line's own: dropped before the line
    // after.
    let board = Board::new(b"", |c| match c {
        "G21" => Some(b"ok\nok\n".to_vec()),
        "M564 S1 H1" => Some(Vec::new()),
        _ => None,
    });
    let mut g = board.open().unwrap();
    g.send("G90").unwrap();
    g.send("G21").unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let e = timed("M564", || g.send("M564 S1 H1")).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
}

#[test]
fn a_stray_error_between_commands_is_a_fault() {
    let board = Board::new(b"", |c| match c {
        "G90" => Some(b"ok\nError: Driver 0 reports over temperature\n".to_vec()),
        _ => None,
    });
    let mut g = board.open().unwrap();
    g.send("G90").unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let e = timed("G21", || g.send("G21")).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    assert!(e.message.contains("over temperature"), "{e}");
}

#[test]
fn invalid_utf8_and_nuls_are_not_text() {
    let board = answering("G90", b"\xc3\x28\xa0\xa1 bad\n".to_vec());
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(e.message.contains("not text"), "{e}");
    let mut nuls = vec![0u8; 4096];
    nuls.push(b'\n');
    let board = answering("G90", nuls);
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(e.message.contains("not text"), "{e}");
    // A NUL-filled reply to M115 is no firmware: the handshake fails clearly.
    let mut hello = vec![0u8; 64];
    hello.extend_from_slice(b"\nok\n");
    let board = answering("M115", hello);
    let e = timed("open", || board.open())
        .err()
        .expect("no firmware named");
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    assert!(e.message.contains("names no firmware"), "{e}");
}

#[test]
fn an_error_without_text_is_a_refusal() {
    let board = answering("G90", b"Error:\nok\n".to_vec());
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Rejected, "{e}");
    assert!(e.message.contains("no reason"), "{e}");
}

#[test]
fn a_reply_of_only_a_carriage_return_times_out() {
    let board = answering("G90", b"\r".to_vec());
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    // `ok` ended by CR alone is an `ok`.
    let board = answering("G90", b"ok\r".to_vec());
    let mut g = board.open().unwrap();
    assert_eq!(timed("G90", || g.send("G90")).unwrap(), "");
}

#[test]
fn a_flood_of_messages_before_ok_is_bounded_and_hides_no_error() {
    let mut flood = Vec::new();
    for i in 0..20_000 {
        flood.extend_from_slice(if i % 2 == 0 {
            b"echo: busy: processing\n".as_slice()
        } else {
            b"Warning: VIN under-voltage event\n".as_slice()
        });
    }
    let mut with_ok = flood.clone();
    with_ok.extend_from_slice(b"ok\n");
    let board = answering("M400", with_ok);
    let mut g = board.open().unwrap();
    let text = timed("M400", || g.send("M400")).unwrap();
    assert!(
        text.starts_with("echo: busy"),
        "{}",
        &text[..80.min(text.len())]
    );
    assert!(text.len() <= 3 * 64 * 1024, "{} bytes kept", text.len());
    // An `Error:` after 500 kB of messages still counts.
    let mut buried = flood;
    buried.extend_from_slice(b"Error: G0/G1: insufficient axes homed\nok\n");
    let board = answering("G1 X10 F6000", buried);
    let e = send_err(&board, "G1 X10 F6000");
    assert_eq!(e.kind, ErrorKind::Rejected, "{e}");
    assert!(e.message.contains("insufficient axes homed"), "{e}");
}

#[test]
fn a_resend_request_from_rrf_is_a_fault() {
    let board = answering("G90", b"Resend: 999999\nok\n".to_vec());
    let e = send_err(&board, "G90");
    assert_eq!(e.kind, ErrorKind::Fault, "{e}");
    assert!(e.message.contains("999999"), "{e}");
}
