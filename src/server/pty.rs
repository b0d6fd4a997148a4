//! The simulated board on a pty, as RRF is over USB: it reads the host's bytes, splits them
//! into lines, runs each on the bench's firmware model and writes the reply (`ok` and any
//! text before it). A line whose checksum is wrong gets no reply at all, as on a real Duet.
//! The [`Link`] adds the faults asked for (replies lost, lines corrupted, latency).
//!
//! Time: by default the board answers at once and its clock jumps (fast-forward); with
//! `realtime` it holds each reply until the wall clock reaches the machine time at which
//! RRF would send it, so that a G4 S10 takes ten seconds.
//!
//! Beside the pty, a Unix socket at `<link>.sim` is the simulator's own side door (a real
//! bench has none): `capture` returns a camera frame of the bench as a PNG, and `operator
//! {json}` carries out the operator step of the server's plan that reads the same (a pause's
//! OK, a fill, a place), so that a run over the pty keeps the simulated world in step with
//! what the operator does.
//!
//! [`PtyServer::breakpoints`] stop the board at an exact line (it runs the line, then holds
//! its reply and reads nothing more until released, like a board whose host went quiet) or
//! an exact operator request (carried out on the side door, its answer held). The crash
//! test kills a host there, so that where the kill lands does not depend on timing.

use std::collections::VecDeque;
use std::fs;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use opencv::core::Vector;
use opencv::imgcodecs;

use crate::plan::Plan;
use crate::sim::bench::Bench;
use crate::sim::link::{Link, LinkFaults, LinkStats};
use crate::sim::marlin::Marlin;
use crate::sim::ReplyKind;

use super::Breakpoints;

/// How the pty server runs.
#[derive(Debug, Clone)]
pub struct PtyOptions {
    /// A symlink to the pty's device is made here (like socat's `link=`).
    pub link: PathBuf,
    pub faults: LinkFaults,
    /// Hold each reply until the wall clock reaches its machine time.
    pub realtime: bool,
    /// Seed of the link's faults.
    pub seed: u64,
    /// The protocol's plan, for the side door's `operator` requests.
    pub plan: Option<Plan>,
    /// Answer as Marlin-style firmware does: line numbers checked, `Resend:` asked for.
    pub marlin: bool,
}

/// A running pty server; stops (and removes its link) when dropped.
pub struct PtyServer {
    link: PathBuf,
    device: PathBuf,
    stop: Arc<AtomicBool>,
    brk: Breakpoints,
    thread: Option<JoinHandle<io::Result<LinkStats>>>,
}

impl PtyServer {
    /// The symlink hosts open.
    pub fn link(&self) -> &Path {
        &self.link
    }

    /// The pty device the link points at.
    pub fn device(&self) -> &Path {
        &self.device
    }

    /// The side door's socket.
    pub fn side_door(&self) -> PathBuf {
        side_door(&self.link)
    }

    /// Stops the server and returns what its link did.
    pub fn stop(mut self) -> io::Result<LinkStats> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> io::Result<LinkStats> {
        self.stop.store(true, Ordering::SeqCst);
        let r = match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| io::Error::other("the pty server thread panicked"))?,
            None => Ok(LinkStats::default()),
        };
        let _ = fs::remove_file(&self.link);
        let _ = fs::remove_file(side_door(&self.link));
        r
    }

    /// The board's breakpoints ([`Breakpoints`]): set one, see whether the board stopped
    /// there, release it.
    pub fn breakpoints(&self) -> &Breakpoints {
        &self.brk
    }

    /// Whether the server is still running (it stops by itself only on an I/O error).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The side door's socket for a link path.
pub fn side_door(link: &Path) -> PathBuf {
    let mut s = link.as_os_str().to_owned();
    s.push(".sim");
    PathBuf::from(s)
}

/// Opens a pty, links it at `opts.link` and serves `bench` on it from a thread.
pub fn serve(bench: Arc<Mutex<Bench>>, opts: PtyOptions) -> io::Result<PtyServer> {
    let pty = openpty(None, None).map_err(io::Error::from)?;
    // Raw on the board's side too: no echo, no line discipline between the host's bytes and
    // the board.
    let mut t = tcgetattr(pty.slave.as_fd()).map_err(io::Error::from)?;
    cfmakeraw(&mut t);
    tcsetattr(pty.slave.as_fd(), SetArg::TCSANOW, &t).map_err(io::Error::from)?;
    let flags = fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).map_err(io::Error::from)?;
    fcntl(
        pty.master.as_raw_fd(),
        FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
    )
    .map_err(io::Error::from)?;
    let device = nix::unistd::ttyname(pty.slave.as_fd()).map_err(io::Error::from)?;
    make_link(&device, &opts.link)?;
    let door_path = side_door(&opts.link);
    let _ = fs::remove_file(&door_path);
    let door = UnixListener::bind(&door_path)?;
    door.set_nonblocking(true)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let brk = Breakpoints::default();
    let held = brk.clone();
    let link = opts.link.clone();
    let thread = std::thread::Builder::new()
        .name("labrun-pty".into())
        .spawn(move || {
            // The slave stays open here so that the master never sees a hang-up between
            // hosts.
            let _slave = pty.slave;
            run(&pty.master, &door, &bench, &opts, &flag, &held)
        })?;
    Ok(PtyServer {
        link,
        device,
        stop,
        brk,
        thread: Some(thread),
    })
}

fn make_link(device: &Path, link: &Path) -> io::Result<()> {
    match fs::symlink_metadata(link) {
        Ok(m) if m.file_type().is_symlink() => fs::remove_file(link)?,
        Ok(_) => {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!(
                    "{} exists and is not a symlink; not replacing it",
                    link.display()
                ),
            ))
        }
        Err(_) => {}
    }
    std::os::unix::fs::symlink(device, link)
}

fn run(
    master: &OwnedFd,
    door: &UnixListener,
    bench: &Mutex<Bench>,
    opts: &PtyOptions,
    stop: &AtomicBool,
    brk: &Breakpoints,
) -> io::Result<LinkStats> {
    let mut link = Link::new(opts.faults, opts.seed);
    let delay = Duration::from_secs_f64(opts.faults.delay_ms / 1000.0);
    let start = Instant::now();
    let t0 = lock(bench).firmware.clock();
    let mut outgoing: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    // Whole lines read but not yet run (a host that does not wait for `ok` sends several).
    let mut incoming: VecDeque<Vec<u8>> = VecDeque::new();
    let mut buf = vec![0u8; 4096];
    let mut marlin = Marlin::default();
    // An operator request's answer held at a breakpoint.
    let mut held_answer: Option<(UnixStream, Vec<u8>)> = None;
    while !stop.load(Ordering::SeqCst) {
        let held = brk.hit();
        let wait_ms = outgoing.front().map_or(5, |(due, _)| {
            due.saturating_duration_since(Instant::now())
                .as_millis()
                .min(5) as u8
        });
        let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(wait_ms)) {
            Ok(_) | Err(nix::errno::Errno::EINTR) => {}
            Err(e) => return Err(e.into()),
        }
        // A board's clock runs whether or not a host talks to it: its daemon.g switches the
        // centrifuge off at the deadline of a spin whose host went silent.
        if opts.realtime && !held {
            let mut b = lock(bench);
            let now = t0 + start.elapsed().as_secs_f64();
            if b.firmware.clock() < now {
                b.firmware.advance_to(now);
                let Bench {
                    firmware, world, ..
                } = &mut *b;
                world.apply(firmware);
            }
        }
        // A board reads one line at a time: while a reply is still to be sent, the next
        // line waits in the pty's buffer.
        if outgoing.is_empty() && incoming.is_empty() && !held {
            match nix::unistd::read(master.as_raw_fd(), &mut buf) {
                Ok(0) => {}
                Ok(n) => incoming.extend(link.feed(&buf[..n])),
                Err(nix::errno::Errno::EAGAIN) | Err(nix::errno::Errno::EINTR) => {}
                // EIO: no host has the pty open (we hold the slave, so this is transient).
                Err(nix::errno::Errno::EIO) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) => return Err(e.into()),
            }
        }
        while !brk.hit() {
            let Some(line) = incoming.pop_front() else {
                break;
            };
            let text = String::from_utf8_lossy(&line);
            let text = if opts.marlin {
                match marlin.check(&text) {
                    Ok(body) => body,
                    Err(answer) => {
                        if link.deliver() {
                            outgoing.push_back((Instant::now() + delay, answer.into_bytes()));
                        }
                        continue;
                    }
                }
            } else {
                text.into_owned()
            };
            let mut b = lock(bench);
            let arrival = if opts.realtime {
                t0 + start.elapsed().as_secs_f64()
            } else {
                b.firmware.clock()
            };
            let ran = b.firmware.executed().len();
            let reply = b.line_at(&text, arrival);
            brk.after_line_on(&b, ran);
            drop(b);
            if reply.kind == ReplyKind::Silent || !link.deliver() {
                continue;
            }
            let at = if opts.realtime {
                start + Duration::from_secs_f64((reply.at - t0).max(0.0))
            } else {
                Instant::now()
            };
            let text = if opts.marlin {
                Marlin::reply(&reply.text)
            } else {
                reply.text
            };
            outgoing.push_back((at + delay, text.into_bytes()));
        }
        while !brk.hit()
            && outgoing
                .front()
                .is_some_and(|(due, _)| *due <= Instant::now())
        {
            if let Some((_, bytes)) = outgoing.pop_front() {
                write_all(master, &bytes, stop)?;
            }
        }
        if !brk.hit() {
            if let Some((mut conn, answer)) = held_answer.take() {
                let _ = conn.write_all(&answer);
            }
        }
        if held_answer.is_some() {
            continue;
        }
        match door.accept() {
            Ok((conn, _)) => {
                if let Some((mut conn, answer, operated)) =
                    side_door_request(conn, bench, opts.plan.as_ref())
                {
                    if operated && brk.after_operator() {
                        held_answer = Some((conn, answer));
                    } else {
                        let _ = conn.write_all(&answer);
                    }
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e),
        }
    }
    Ok(link.stats)
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the bench cannot leave it half-updated in a way that matters to
    // a simulation; carry on with it.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn write_all(fd: &OwnedFd, mut bytes: &[u8], stop: &AtomicBool) -> io::Result<()> {
    while !bytes.is_empty() && !stop.load(Ordering::SeqCst) {
        match nix::unistd::write(fd, bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(nix::errno::Errno::EAGAIN) | Err(nix::errno::Errno::EINTR) => {
                let mut fds = [PollFd::new(fd.as_fd(), PollFlags::POLLOUT)];
                let _ = poll(&mut fds, PollTimeout::from(5u8));
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

/// One request on the side door: `capture`, or `operator N`. Returns the connection, the
/// answer to write on it, and whether the operator carried out a step; `None` if no request
/// could be read.
fn side_door_request(
    conn: UnixStream,
    bench: &Mutex<Bench>,
    plan: Option<&Plan>,
) -> Option<(UnixStream, Vec<u8>, bool)> {
    let _ = conn.set_nonblocking(false);
    let _ = conn.set_read_timeout(Some(Duration::from_secs(2)));
    let mut reader = BufReader::new(conn.take(64 * 1024));
    let mut req = String::new();
    if reader.read_line(&mut req).is_err() {
        return None;
    }
    let conn = reader.into_inner().into_inner();
    let mut operated = false;
    let answer: Vec<u8> = match req.trim().split_once(' ').unwrap_or((req.trim(), "")) {
        ("capture", _) => match lock(bench).capture_with_truth() {
            Ok((img, _)) => {
                let mut png = Vector::<u8>::new();
                match imgcodecs::imencode(".png", &img, &mut png, &Vector::new()) {
                    Ok(true) => {
                        let mut out = format!("png {}\n", png.len()).into_bytes();
                        out.extend_from_slice(png.as_slice());
                        out
                    }
                    _ => b"error the frame could not be encoded\n".to_vec(),
                }
            }
            Err(e) => format!(
                "error the simulated camera failed: {}\n",
                e.to_string().replace('\n', " ")
            )
            .into_bytes(),
        },
        ("operator", json) => {
            // The step is named by its JSON; the server carries out its own plan's step
            // that reads the same, so nothing the host sends is trusted beyond a match.
            let wanted: Option<serde_json::Value> = serde_json::from_str(json).ok();
            let step = plan.and_then(|p| {
                p.steps
                    .iter()
                    .find(|s| wanted.is_some() && serde_json::to_value(&s.action).ok() == wanted)
            });
            match step {
                Some(s) => match lock(bench).operator_step(&s.action) {
                    Ok(()) => {
                        operated = true;
                        b"ok\n".to_vec()
                    }
                    Err(e) => format!("error {}\n", e.replace('\n', " ")).into_bytes(),
                },
                None => b"error no such operator step in this server's plan\n".to_vec(),
            }
        }
        (other, _) => format!("error unknown request `{}`\n", other.escape_debug()).into_bytes(),
    };
    Some((conn, answer, operated))
}
