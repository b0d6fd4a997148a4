//! Meta-commands as RRF 3.5 takes them on the USB channel (`StringParser::
//! ProcessConditionalGCode`): `global`, `set`, `var` and `echo` on a line of their own. The
//! block commands (`if`, `while`, …) are only read from files, so a host's `if` line is a bad
//! command. Expressions are a small subset of RRF's: numbers, `state.upTime`, globals, `+`
//! and `-`, optionally in braces; anything else is refused as the simulator's limit.
//!
//! And `sys/daemon.g`, the board's own loop, as `examples/duet/daemon.g` writes it: every
//! half second it switches the centrifuge off once `state.upTime` reaches a non-zero
//! `global.labrun_off_at`, and sets the global back to 0. It runs beside the USB channel,
//! dwell or not (`GCodes::Spin` gives the daemon channel its turn).

use super::*;

/// The global `daemon.g` watches (the host's name for it is `rrf::OFF_AT_GLOBAL`; this is
/// the board's own copy, as config.g spells it).
pub(super) const OFF_AT: &str = "labrun_off_at";

/// How often `daemon.g`'s loop looks (its `G4 S0.5`).
const DAEMON_PERIOD_S: f64 = 0.5;

impl Firmware {
    /// The meta-command on this line, run, or `None` if the line is no meta-command.
    pub(super) fn meta(&mut self, line: &str) -> Option<Outcome> {
        let line = line.trim();
        let (keyword, rest) = line.split_once(|c: char| c.is_ascii_whitespace())?;
        let err = |m: String| Some(Outcome::Error(format!("meta command: {m}")));
        match keyword {
            "global" => {
                let (name, expr) = assignment(rest)?;
                if self.globals.contains_key(name) {
                    return err(format!("variable '{name}' already exists"));
                }
                Some(self.assign(name, expr))
            }
            "set" => {
                let (target, expr) = assignment(rest)?;
                let Some(name) = target.strip_prefix("global.") else {
                    return err("expected a global or local variable".to_owned());
                };
                if !self.globals.contains_key(name) {
                    return err(format!("unknown variable '{name}'"));
                }
                let out = self.assign(name, expr);
                if let (OFF_AT, Some(after)) = (name, self.early_off) {
                    // An injected fault: the deadline comes early.
                    if self.globals.get(OFF_AT).is_some_and(|&d| d > 0.0) {
                        let early = self.up_time(self.now) + after;
                        self.globals.insert(OFF_AT.to_owned(), early);
                    }
                }
                Some(out)
            }
            "echo" => match self.eval(rest) {
                Ok(v) => Some(Outcome::Ok(format!("{v}"))),
                Err(e) => err(e),
            },
            "var" => err("local variables are not modelled by the simulator".to_owned()),
            _ => None,
        }
    }

    /// Gives global `name` the value of `expr`.
    fn assign(&mut self, name: &str, expr: &str) -> Outcome {
        match self.eval(expr) {
            Ok(v) => {
                self.globals.insert(name.to_owned(), v);
                Outcome::Ok(String::new())
            }
            Err(e) => Outcome::Error(format!("meta command: {e}")),
        }
    }

    /// An injected fault: every spin fallback deadline the host sets comes `after_s`
    /// seconds after it is set, whatever the host asked (a `daemon.g` or `config.g` that
    /// is wrong), so the board switches the centrifuge off early.
    pub fn fallback_early(&mut self, after_s: f64) {
        self.early_off = Some(after_s);
    }

    /// A global's value, if it is declared.
    pub fn global(&self, name: &str) -> Option<f64> {
        self.globals.get(name).copied()
    }

    /// Whole seconds since the board started (`state.upTime`).
    pub(super) fn up_time(&self, t: f64) -> f64 {
        (t - self.boot_at).max(0.0).floor()
    }

    fn eval(&self, expr: &str) -> Result<f64, String> {
        let e = expr.trim();
        let e = e
            .strip_prefix('{')
            .and_then(|e| e.strip_suffix('}'))
            .unwrap_or(e)
            .trim();
        let mut total = 0.0;
        let mut sign = 1.0;
        let mut expect_term = true;
        for word in e.split_ascii_whitespace() {
            if expect_term {
                let v = match word {
                    "state.upTime" => self.up_time(self.now),
                    w if w.starts_with("global.") => self
                        .globals
                        .get(&w["global.".len()..])
                        .copied()
                        .ok_or_else(|| format!("unknown variable '{}'", &w["global.".len()..]))?,
                    w => w
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            format!("expression `{e}` is beyond what the simulator evaluates")
                        })?,
                };
                total += sign * v;
                expect_term = false;
            } else {
                sign = match word {
                    "+" => 1.0,
                    "-" => -1.0,
                    _ => return Err(format!("expected an operator in `{e}`")),
                };
                expect_term = true;
            }
        }
        if expect_term {
            return Err(format!("an incomplete expression `{e}`"));
        }
        Ok(total)
    }

    /// Runs `daemon.g`'s loop up to machine time `until`: at each of its looks, if the
    /// deadline has come, the centrifuge goes off then.
    pub(super) fn run_daemon(&mut self, until: f64) {
        if !self.cfg.spin_fallback {
            return;
        }
        let deadline = self.globals.get(OFF_AT).copied().unwrap_or(0.0);
        if deadline > 0.0 && !self.halted {
            // The daemon starts a second after boot and looks every half second: its first
            // look since the last one at which upTime has reached the deadline.
            let first = self.boot_at + 1.0;
            let from = self.daemon_looked.max(self.boot_at + deadline);
            let look = first + ((from - first) / DAEMON_PERIOD_S).ceil().max(0.0) * DAEMON_PERIOD_S;
            if look <= until && look.is_finite() {
                self.daemon_switches_off(look);
            }
        }
        self.daemon_looked = until.max(self.daemon_looked);
    }

    /// What `daemon.g` does when the deadline has come: the centrifuge off, at `at`.
    fn daemon_switches_off(&mut self, at: f64) {
        let port = self.daemon_port;
        if let Some(p) = self.ports.get_mut(&port).filter(|p| p.value != 0.0) {
            p.value = 0.0;
            self.seq_state = self.seq_state.wrapping_add(1);
            self.event(at, EventKind::Port { port, value: 0.0 });
        }
        self.globals.insert(OFF_AT.to_owned(), 0.0);
    }
}

/// `NAME = EXPR`.
fn assignment(rest: &str) -> Option<(&str, &str)> {
    let (name, expr) = rest.split_once('=')?;
    let name = name.trim();
    (!name.is_empty() && !expr.trim().is_empty()).then_some((name, expr))
}
