//! The simulated bench as a backend: one shared bench (firmware model and world) seen both
//! as the gantry and as the camera, so that what the camera renders is what the gantry did.

use std::cell::RefCell;
use std::rc::Rc;

use opencv::core::Mat;
use rand::rngs::StdRng;
use rand::SeedableRng;

use super::{classify, BackendError, Camera, ErrorKind, Gantry};
use crate::machine::Machine;
use crate::plan::{Plan, StepAction};
use crate::sim::Reply;
use crate::sim::{varied, Family};
use crate::sim::{Config, Firmware, World, WorldConfig};
use crate::vision::eval::FrameTruth;
use crate::vision::render::{random_conditions, render, Conditions};

/// The simulated bench: the board, the world it moves, and the camera's conditions.
pub struct Bench {
    pub machine: Machine,
    pub firmware: Firmware,
    pub world: World,
    pub conditions: Conditions,
    /// The renderer that draws the camera's frames.
    pub family: Family,
    rng: StdRng,
}

/// A shared handle on a [`Bench`]: clone it to have a gantry and a camera on the same bench.
#[derive(Clone)]
pub struct SimBench(pub Rc<RefCell<Bench>>);

impl SimBench {
    /// A bench set up for a plan: its machine, a firmware with the default noise, and the
    /// plan's tubes at their start slots, all seeded from `seed`.
    pub fn for_plan(machine: &Machine, plan: &Plan, conditions: Conditions, seed: u64) -> Self {
        SimBench(Rc::new(RefCell::new(Bench::for_plan(
            machine, plan, conditions, seed,
        ))))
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
    ) -> Result<Self, crate::sim::WorldError> {
        use crate::plan::Place;
        use crate::sim::Location;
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
        Ok(SimBench::new(
            machine.clone(),
            firmware,
            world,
            conditions,
            seed,
        ))
    }

    pub fn new(
        machine: Machine,
        firmware: Firmware,
        world: World,
        conditions: Conditions,
        seed: u64,
    ) -> Self {
        SimBench(Rc::new(RefCell::new(Bench::new(
            machine, firmware, world, conditions, seed,
        ))))
    }
}

impl Bench {
    /// A bench set up for a plan: its machine, a firmware with the default noise, and the
    /// plan's tubes at their start slots, all seeded from `seed`.
    pub fn for_plan(machine: &Machine, plan: &Plan, conditions: Conditions, seed: u64) -> Self {
        let firmware = Firmware::with_config(machine, Config::new(seed));
        let world = World::from_plan(machine, plan, WorldConfig::new(seed));
        Bench::new(machine.clone(), firmware, world, conditions, seed)
    }

    pub fn new(
        machine: Machine,
        firmware: Firmware,
        world: World,
        conditions: Conditions,
        seed: u64,
    ) -> Self {
        Bench {
            machine,
            firmware,
            world,
            conditions,
            family: Family::default(),
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// One line to the board, arriving at machine time `arrival` (now, if earlier); the
    /// world follows what the board did.
    pub fn line_at(&mut self, line: &str, arrival: f64) -> Reply {
        let reply = self.firmware.line_at(line, arrival);
        self.world.apply(&self.firmware);
        reply
    }

    /// What the simulated operator does at a pause, fill or place step: presses OK on the
    /// pause's message box, or changes the world as the step says.
    pub fn operator_step(&mut self, action: &StepAction) -> Result<(), String> {
        if let StepAction::Pause { .. } = action {
            self.firmware.acknowledge();
        }
        self.world
            .operator_step(action)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// A frame of the bench as it is now, with its ground truth (for measuring vision in
    /// the loop; the executor only ever sees the frame). The capture takes machine time;
    /// the world catches up with the board first, so the frame shows the bench as it is
    /// when the shutter opens, seen from where the arm really is.
    pub fn capture_with_truth(&mut self) -> Result<(Mat, FrameTruth), BackendError> {
        self.world.apply(&self.firmware);
        self.firmware.advance(crate::sim::CAPTURE_S);
        let actual = self.firmware.actual_position();
        let clean = self.world.scene();
        // The camera rides on the gantry.
        let pose = self.machine.capture_pose();
        let off = [
            actual[0] - pose[0],
            actual[1] - pose[1],
            actual[2] - pose[2],
        ];
        let failed = |e: crate::vision::VisionError| {
            BackendError::new(
                ErrorKind::Fault,
                format!("the simulated camera failed: {e}"),
            )
        };
        match self.family {
            Family::Labrun => {
                let mut scene = random_conditions(
                    &self.machine,
                    &mut self.rng,
                    self.conditions,
                    clean.rotor_deg,
                    clean.tubes.clone(),
                );
                scene.distractors.extend(clean.distractors);
                scene.camera_offset_mm[0] += off[0];
                scene.camera_offset_mm[1] += off[1];
                scene.height_error_mm += off[2];
                let (img, truth) = render(&self.machine, &scene).map_err(failed)?;
                Ok((img, FrameTruth::from(&truth)))
            }
            // A bench of its own look in every frame. The world's distractors (a planted
            // spurious recess) are the first renderer's and are not drawn here.
            Family::Varied => {
                let mut scene = varied::random_scene(
                    &self.machine,
                    &mut self.rng,
                    self.conditions == Conditions::Hard,
                    clean.rotor_deg,
                    clean.tubes.clone(),
                );
                scene.camera_offset_mm[0] += off[0];
                scene.camera_offset_mm[1] += off[1];
                scene.height_error_mm += off[2];
                let (img, truth) = varied::render(&self.machine, &scene).map_err(failed)?;
                Ok((img, FrameTruth::from(&truth)))
            }
        }
    }

    /// Injects a fault into the bench.
    pub fn inject(&mut self, i: &Injection) {
        match i {
            Injection::Grip => self.world.fail_next_grip(),
            Injection::SpuriousBucket => self.world.set_spurious_bucket(true),
            Injection::StuckRotor => self.world.set_stuck_rotor(true),
            Injection::FirmwareError { nth } => self
                .firmware
                .refuse_command(*nth, "over temperature shutdown reported by driver(s) 1"),
        }
    }
}

impl Gantry for SimBench {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let mut b = self.0.borrow_mut();
        let now = b.firmware.clock();
        let reply = b.line_at(line, now);
        classify(&reply, line)
    }

    fn clock(&self) -> f64 {
        self.0.borrow().firmware.clock()
    }
}

impl Camera for SimBench {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        self.0.borrow_mut().capture_with_truth().map(|(img, _)| img)
    }
}

/// A fault to inject into a simulated run (`labrun FILE --fault KIND`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Injection {
    /// The first grip closes on nothing.
    Grip,
    /// The camera sees a bucket-like recess on the bucket circle.
    SpuriousBucket,
    /// The rotor does not turn when the centrifuge is switched on.
    StuckRotor,
    /// The board refuses the n-th command with a driver fault.
    FirmwareError { nth: u64 },
}

impl Injection {
    pub const KINDS: &'static str = "grip, spurious-bucket, stuck-rotor, firmware-error[@N]";
}

impl std::str::FromStr for Injection {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, arg) = match s.split_once('@') {
            Some((k, a)) => (k, Some(a)),
            None => (s, None),
        };
        let no_arg = |i: Injection| match arg {
            None => Ok(i),
            Some(_) => Err(format!("`{kind}` takes no `@N`")),
        };
        match kind {
            "grip" => no_arg(Injection::Grip),
            "spurious-bucket" => no_arg(Injection::SpuriousBucket),
            "stuck-rotor" => no_arg(Injection::StuckRotor),
            "firmware-error" => {
                let nth = match arg {
                    None => 60,
                    Some(a) => a
                        .parse::<u64>()
                        .ok()
                        .filter(|n| (1..=10_000_000).contains(n))
                        .ok_or_else(|| format!("`{a}` is not a command number from 1"))?,
                };
                Ok(Injection::FirmwareError { nth })
            }
            _ => Err(format!(
                "`{s}` is not a fault; the faults are {}",
                Self::KINDS
            )),
        }
    }
}

impl SimBench {
    /// A frame with its ground truth; see [`Bench::capture_with_truth`].
    pub fn capture_with_truth(&self) -> Result<(Mat, FrameTruth), BackendError> {
        self.0.borrow_mut().capture_with_truth()
    }

    /// Injects a fault into the bench.
    pub fn inject(&self, i: &Injection) {
        self.0.borrow_mut().inject(i);
    }
}

// A bench can be served from another thread (the pty and HTTP servers share one).
const _: fn() = || {
    fn is_send<T: Send>() {}
    is_send::<Bench>();
};
