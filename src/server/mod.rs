//! `labrun sim serve`: the simulated bench served as a real Duet is reached, over a pty that
//! behaves as RepRapFirmware does over USB, and over the Duet's HTTP API on loopback. The
//! simulator proper (`crate::sim`) does no I/O; this is its I/O half. One [`Bench`] behind a
//! mutex is shared by every way in, so the camera renders what the gantry did.
//!
//! Both servers take [`Breakpoints`]: a served board can be stopped at an exact G-code line
//! or operator step, so that a test kills its host at a moment it chose rather than at one
//! timing happened to give.
//!
//! The host's clients of the served simulator's camera and operator are in [`client`].
//!
//! [`Bench`]: crate::sim::bench::Bench

pub mod client;
pub mod http;
pub mod pty;

use std::sync::{Arc, Mutex, MutexGuard};

/// Where a served board stops, and whether it has. Cloned handles share one breakpoint:
/// the server holds one, the test that set it another.
///
/// - [`Breakpoints::line`]: after the board has run the `nth` (from 1) line whose command
///   is `command` (as the firmware read it: no line number, checksum or comment), its reply
///   is held and nothing more is read, like a board whose host went quiet.
/// - [`Breakpoints::operator`]: the simulated operator carries out its `nth` (from 1)
///   request, a pause, fill or place, and its answer is held: the operator has done the
///   step, and the host has not heard so.
///
/// Nothing is dropped while stopped: [`Breakpoints::release`] sends what was held, and the
/// board reads on.
#[derive(Debug, Clone, Default)]
pub struct Breakpoints(Arc<Mutex<Breakpoint>>);

#[derive(Debug, Default)]
struct Breakpoint {
    at: Option<At>,
    /// Matching events still to come before the board stops.
    left: usize,
    /// The board has stopped there.
    hit: bool,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum At {
    Line(String),
    Operator,
}

impl Breakpoints {
    /// Stops after the `nth` line whose command is `command`. Replaces any breakpoint set
    /// before.
    pub fn line(&self, command: &str, nth: usize) {
        self.set(At::Line(command.to_owned()), nth);
    }

    /// Stops after the `nth` operator request has been carried out. Replaces any
    /// breakpoint set before.
    pub fn operator(&self, nth: usize) {
        self.set(At::Operator, nth);
    }

    fn set(&self, at: At, nth: usize) {
        *self.lock() = Breakpoint {
            at: Some(at),
            left: nth.max(1),
            hit: false,
        };
    }

    /// Whether the board has stopped at its breakpoint.
    pub fn hit(&self) -> bool {
        self.lock().hit
    }

    /// Clears the breakpoint: what was held goes out, and the board reads on.
    pub fn release(&self) {
        *self.lock() = Breakpoint::default();
    }

    /// The board has run `line` on `bench` (its firmware had run `ran` commands before);
    /// whether it stops now. A line the firmware dropped runs nothing and counts for nothing.
    pub(crate) fn after_line_on(&self, bench: &crate::sim::bench::Bench, ran: usize) -> bool {
        bench
            .firmware
            .executed()
            .get(ran)
            .is_some_and(|e| self.after_line(&e.command))
    }

    /// The board has run `command`; whether it stops now.
    pub(crate) fn after_line(&self, command: &str) -> bool {
        self.after(|at| matches!(at, At::Line(c) if c == command))
    }

    /// The operator has carried out a request; whether its answer is held now.
    pub(crate) fn after_operator(&self) -> bool {
        self.after(|at| *at == At::Operator)
    }

    fn after(&self, matches: impl Fn(&At) -> bool) -> bool {
        let mut b = self.lock();
        if !b.hit && b.at.as_ref().is_some_and(matches) {
            b.left = b.left.saturating_sub(1);
            b.hit = b.left == 0;
        }
        b.hit
    }

    fn lock(&self) -> MutexGuard<'_, Breakpoint> {
        // The breakpoint is plain data: a panic elsewhere cannot leave it inconsistent.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_breakpoint_stops_at_the_nth_line_of_its_command() {
        let b = Breakpoints::default();
        b.line("G4 S12", 2);
        assert!(!b.after_line("G4 S124"));
        assert!(!b.after_operator());
        assert!(!b.after_line("G4 S12"));
        assert!(!b.after_line("M400"));
        assert!(b.after_line("G4 S12"));
        // It stays stopped until released, for a clone too.
        assert!(b.clone().after_line("M400"));
        assert!(b.hit());
        b.release();
        assert!(!b.hit() && !b.after_line("G4 S12"));
    }

    #[test]
    fn an_operator_breakpoint_counts_operator_requests_only() {
        let b = Breakpoints::default();
        b.operator(2);
        assert!(!b.after_line("M291"));
        assert!(!b.after_operator());
        assert!(!b.hit());
        assert!(b.after_operator());
        assert!(b.hit());
        assert!(!Breakpoints::default().after_operator());
    }
}
