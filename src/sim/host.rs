//! The simulator plugged into the host: the simulated firmware and bench behind the
//! host's own traits ([`Gantry`], [`Camera`]), for runs in process. This is the one place
//! where the test oracle and the code it tests meet. The firmware's reply reaches the
//! executor as a real board's does: as text, read by the host's own rules
//! ([`backend::interpret`]). Only silence and a reset, which a transport sees as a timeout
//! or a lost link, are taken from the model.

use std::cell::RefCell;
use std::rc::Rc;

use opencv::core::Mat;

use super::bench::{Bench, Injection};
use super::{Config, Firmware, Location, Reply, ReplyKind, World, WorldConfig, WorldError};
use crate::backend::{self, BackendError, Camera, ErrorKind, Gantry};
use crate::machine::Machine;
use crate::plan::{Plan, StepAction};
use crate::sim::render::Conditions;
use crate::vision::eval::FrameTruth;

impl From<Bench> for SimBench {
    fn from(bench: Bench) -> Self {
        SimBench(Rc::new(RefCell::new(bench)))
    }
}

/// The simulated firmware alone as a gantry, in process: no world, no camera.
pub struct SimGantry {
    pub firmware: Firmware,
}

impl SimGantry {
    pub fn new(firmware: Firmware) -> Self {
        SimGantry { firmware }
    }
}

impl Gantry for SimGantry {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let reply = self.firmware.line(line);
        answer(&reply, line)
    }

    fn clock(&self) -> f64 {
        self.firmware.clock()
    }
}

/// What the firmware's reply means to the host: silence is a timeout, a reset a lost link,
/// and anything it wrote is read as a real board's text is.
fn answer(reply: &Reply, line: &str) -> Result<String, BackendError> {
    match reply.kind {
        ReplyKind::Silent => Err(BackendError::new(
            ErrorKind::Timeout,
            format!("no answer to `{line}`"),
        )
        .on_line(line)),
        ReplyKind::Reset => {
            Err(BackendError::new(ErrorKind::Disconnected, "the board reset").on_line(line))
        }
        ReplyKind::Ok | ReplyKind::Warning | ReplyKind::Error => {
            backend::interpret(reply.message(), line)
        }
    }
}

fn camera_failed(e: crate::vision::VisionError) -> BackendError {
    BackendError::new(
        ErrorKind::Fault,
        format!("the simulated camera failed: {e}"),
    )
}

/// A shared handle on a [`Bench`]: clone it to have a gantry and a camera on the same bench.
#[derive(Clone)]
pub struct SimBench(pub Rc<RefCell<Bench>>);

impl SimBench {
    /// A bench set up for a plan: its machine, a firmware with the default noise, and the
    /// plan's tubes at their start slots, all seeded from `seed`.
    pub fn for_plan(machine: &Machine, plan: &Plan, conditions: Conditions, seed: u64) -> Self {
        SimBench::from(Bench::for_plan(machine, plan, conditions, seed))
    }

    /// The simulated operator: does what each pause, fill and place says, at once, and
    /// presses OK on the pause's message box. `on_pause` sees each message first.
    pub fn operator(
        &self,
        mut on_pause: impl FnMut(&str),
    ) -> impl FnMut(&StepAction) -> Result<(), String> {
        let bench = self.clone();
        move |a: &StepAction| {
            if let StepAction::Pause { message } = a {
                on_pause(message);
            }
            bench.0.borrow_mut().operator_step(a)
        }
    }

    /// A bench rebuilt as a run's journal left it, for resuming a run whose in-process
    /// simulator ended with it: every tube where `tubes` puts it (a place and a volume, µL),
    /// the tool on its dock, the rotor at rest at a new angle, and a board just switched on
    /// (nothing homed), all seeded from `seed`.
    pub fn rebuilt(
        machine: &Machine,
        plan: &Plan,
        tubes: &[(String, crate::plan::Place, f64)],
        conditions: Conditions,
        seed: u64,
    ) -> Result<Self, WorldError> {
        use crate::plan::Place;
        let mut world = World::new(machine, WorldConfig::new(seed));
        for (name, at, volume_ul) in tubes {
            let color = plan
                .tubes
                .iter()
                .find(|t| t.name == *name)
                .and_then(|t| t.color.clone());
            let at = match at {
                Place::OffBench => Location::OffBench,
                Place::Slot(s) => Location::Slot(s.clone()),
                Place::Bucket(b) => Location::Bucket(*b),
            };
            world.add_tube(name, *volume_ul, color, at)?;
        }
        let firmware = Firmware::with_config(machine, Config::new(seed));
        Ok(SimBench::from(Bench::new(
            machine.clone(),
            firmware,
            world,
            conditions,
            seed,
        )))
    }
}

impl Gantry for SimBench {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let mut b = self.0.borrow_mut();
        let now = b.firmware.clock();
        let reply = b.line_at(line, now);
        answer(&reply, line)
    }

    fn clock(&self) -> f64 {
        self.0.borrow().firmware.clock()
    }
}

impl Camera for SimBench {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        self.capture_with_truth().map(|(img, _)| img)
    }
}

impl SimBench {
    /// A frame with its ground truth; see [`Bench::capture_with_truth`].
    pub fn capture_with_truth(&self) -> Result<(Mat, FrameTruth), BackendError> {
        self.0
            .borrow_mut()
            .capture_with_truth()
            .map_err(camera_failed)
    }

    /// Injects a fault into the bench.
    pub fn inject(&self, i: &Injection) {
        self.0.borrow_mut().inject(i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn sim() -> SimGantry {
        let m = load_machine(builtin("benchtop").unwrap()).unwrap();
        SimGantry::new(Firmware::with_config(&m, Config::exact(1)))
    }

    #[test]
    fn replies_map_to_kinds_the_executor_can_act_on() {
        let mut g = sim();
        assert_eq!(g.send("G90").unwrap(), "");
        assert!(g.send("M115").unwrap().contains("RepRapFirmware"));
        // Moving before homing under M564 H1 is refused.
        g.send("M564 S1 H1").unwrap();
        let e = g.send("G1 X10 F6000").unwrap_err();
        assert_eq!(e.kind, ErrorKind::Rejected);
        assert!(!e.kind.retryable());
        // A command the board does not know.
        assert_eq!(g.send("M5555").unwrap_err().kind, ErrorKind::Rejected);
        // A corrupted line is dropped in silence: a timeout, worth a retry after a query.
        let e = g.send("N5 G28*1").unwrap_err();
        assert_eq!(e.kind, ErrorKind::Timeout);
        assert!(e.kind.retryable());
        // M999 resets the board: the link is lost.
        assert_eq!(g.send("M999").unwrap_err().kind, ErrorKind::Disconnected);
        assert!(g.clock() >= 0.0);
    }
}
