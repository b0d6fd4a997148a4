//! The simulated bench: the board, the world it moves and the camera that watches it, in
//! one place, so that what the camera renders is what the gantry did. The in-process
//! backend ([`super::host`]) and both served boards (`server`) drive a [`Bench`].

use opencv::core::Mat;
use rand::rngs::StdRng;
use rand::SeedableRng;

use super::{varied, Config, Family, Firmware, Reply, World, WorldConfig};
use crate::machine::Machine;
use crate::plan::{Plan, StepAction};
use crate::sim::render::{random_conditions, render, Conditions};
use crate::vision::eval::FrameTruth;
use crate::vision::VisionError;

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

    /// What the simulated operator does at a pause, fill or place step: changes the world
    /// as the step says (nothing, for a pause). It answers at the host's side, so the host
    /// closes a pause's message box, as it would for a person at its terminal.
    pub fn operator_step(&mut self, action: &StepAction) -> Result<(), String> {
        self.world
            .operator_step(action)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// A frame of the bench as it is now, with its ground truth (for measuring vision in
    /// the loop; the executor only ever sees the frame). The capture takes machine time;
    /// the world catches up with the board first, so the frame shows the bench as it is
    /// when the shutter opens, seen from where the arm really is.
    pub fn capture_with_truth(&mut self) -> Result<(Mat, FrameTruth), VisionError> {
        self.world.apply(&self.firmware);
        self.firmware.advance(super::CAPTURE_S);
        let actual = self.firmware.actual_position();
        let clean = self.world.scene();
        // The camera rides on the gantry.
        let pose = self.machine.capture_pose();
        let off = [
            actual[0] - pose[0],
            actual[1] - pose[1],
            actual[2] - pose[2],
        ];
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
                let (img, truth) = render(&self.machine, &scene)?;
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
                let (img, truth) = varied::render(&self.machine, &scene)?;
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
            Injection::EarlyOff { after_s } => self.firmware.fallback_early(*after_s as f64),
            Injection::FirmwareError { nth } => self
                .firmware
                .refuse_command(*nth, "over temperature shutdown reported by driver(s) 1"),
        }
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
    /// The board's spin fallback switches the centrifuge off `after_s` seconds into each
    /// spin, before the host does.
    EarlyOff { after_s: u64 },
}

impl Injection {
    pub const KINDS: &'static str =
        "grip, spurious-bucket, stuck-rotor, firmware-error[@N], early-off[@S]";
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
        // `@N`, from 1 to `max`; `default` without one.
        let count = |arg: Option<&str>, default: u64, max: u64, what: &str| match arg {
            None => Ok(default),
            Some(a) => a
                .parse::<u64>()
                .ok()
                .filter(|n| (1..=max).contains(n))
                .ok_or_else(|| format!("`{a}` is not {what}")),
        };
        match kind {
            "grip" => no_arg(Injection::Grip),
            "spurious-bucket" => no_arg(Injection::SpuriousBucket),
            "stuck-rotor" => no_arg(Injection::StuckRotor),
            "early-off" => {
                let after_s = count(arg, 5, 86_400, "a number of seconds from 1")?;
                Ok(Injection::EarlyOff { after_s })
            }
            "firmware-error" => {
                let nth = count(arg, 60, 10_000_000, "a command number from 1")?;
                Ok(Injection::FirmwareError { nth })
            }
            _ => Err(format!(
                "`{s}` is not a fault; the faults are {}",
                Self::KINDS
            )),
        }
    }
}

// A bench can be served from another thread (the pty and HTTP servers share one).
const _: fn() = || {
    fn is_send<T: Send>() {}
    is_send::<Bench>();
};
