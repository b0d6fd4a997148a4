//! The simulated world around the firmware: where every tube truly is, the gripper tool, the
//! rotor's true angle and whether it turns, and a log of faults.
//!
//! The world is driven by what the board did: [`World::apply`] reads the firmware's
//! [`Event`]s recorded since the last call (port and servo changes with where the arm
//! *really* was, noise included), in time order, and works out their physical effect:
//!
//! - **Tool.** The magnet port switching on with the arm at the dock (within
//!   [`Tolerances::dock_mm`] in XY and Z) attaches the tool; switching off at the dock docks
//!   it, anywhere else drops it (and the tube it holds) where it is.
//! - **Pick.** The gripper servo turning to (nearer) `gripper_closed_deg` is a grip. It takes
//!   the nearest tube in a rack slot or a bucket only if the arm's actual XY is within
//!   [`Tolerances::removal_mm`] of the tube's true position (a slot's centre; for a bucket,
//!   [`Machine::bucket_xy`] at the world's true rotor angle) and its Z within
//!   [`Tolerances::height_mm`] of the grip height (the rack's or the centrifuge's `pick_z`).
//!   Anything else is a failed grip, logged as a [`Fault`] ("missed the tube … by X mm").
//! - **Place.** The servo opening with a tube held releases it: into the nearest bucket or
//!   rack slot if the arm is within [`Tolerances::insertion_mm`] of it at its `place_z`
//!   (± `height_mm`) and it is free; otherwise the tube is dropped where the arm is
//!   ([`Location::Dropped`], a fault). A tube is never lost track of.
//! - **Spin.** The centrifuge power port switching on is a spin. It is a fault if the rotor
//!   is unbalanced (by [`imbalance`], masses from the tubes' volumes and the machine's tube
//!   model, beyond `balance_tolerance_g`), if the arm is not clear of the rotor (actual XY
//!   inside the swung-out buckets' reach plus [`Tolerances::rotor_clearance_mm`], unless Z is
//!   at safe height or above), if a held tube is half-inserted in a bucket, or if a dropped
//!   tube lies loose on the rotor. The spin runs anyway (the world models what happens, the
//!   executor decides to stop). Power off starts the spin-down (`spin_down_s`); when it ends
//!   the rotor stands at a new random angle (seeded). While the rotor turns, every grip or
//!   release at a bucket and every event with the arm inside its reach is a fault.
//!
//! Removal needs tighter tolerance than insertion, as the paper found: the fingers must close
//! on a cap collar, while a tube held above a hole is guided in by its tapered tip. The
//! defaults (0.8 mm and 2.0 mm) are [`Tolerances::default`]; set them in [`WorldConfig`].
//!
//! Tube contents change only through the operator's steps ([`World::fill`],
//! [`World::place_by_operator`], or [`World::operator_step`] for a plan step). Fault
//! injection for tests: [`World::set_stuck_rotor`], [`World::fail_next_grip`],
//! [`World::set_spurious_bucket`] (the camera's scene gets a bucket-sized recess on the
//! bucket circle).
//!
//! Limitations: the arm is only looked at when an event happens (the world does not sweep
//! the path of every move), and a missed grip leaves the tube where it was. No I/O; nothing
//! here panics on any input.

use std::fmt;

use nalgebra::{Point2, Vector2};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::machine::Machine;
use crate::plan::{imbalance, Load, Place, Plan, SlotRef, StepAction};
use crate::sim::firmware::{Event, EventKind, Firmware};
use crate::sim::render::{Distractor, DistractorKind, Scene};

/// Time slack when deciding whether a spin-down has ended, s.
const TIME_EPS: f64 = 1e-6;

/// How close the arm must be, mm. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// A grip succeeds within this XY distance of the tube's true centre.
    pub removal_mm: f64,
    /// A release lands in a bucket or slot within this XY distance of its true centre.
    pub insertion_mm: f64,
    /// Grip and release heights: within this of `pick_z` / `place_z`.
    pub height_mm: f64,
    /// The magnet takes the tool within this of the dock, in XY and in Z.
    pub dock_mm: f64,
    /// The arm is clear of a turning rotor this far outside the swung-out buckets.
    pub rotor_clearance_mm: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            removal_mm: crate::machine::GRIP_TOLERANCE_MM,
            insertion_mm: 2.0,
            height_mm: 1.5,
            dock_mm: 2.0,
            rotor_clearance_mm: 10.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Seeds the rotor's angle after each spin (and at the start, if `rotor_deg` is `None`).
    pub seed: u64,
    /// The rotor's true angle at the start, degrees; `None`: random from the seed.
    pub rotor_deg: Option<f64>,
    pub tolerances: Tolerances,
}

impl WorldConfig {
    pub fn new(seed: u64) -> Self {
        WorldConfig {
            seed,
            rotor_deg: None,
            tolerances: Tolerances::default(),
        }
    }

    /// The same with the rotor starting at this angle.
    pub fn rotor_at(mut self, rotor_deg: f64) -> Self {
        self.rotor_deg = Some(rotor_deg);
        self
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig::new(0)
    }
}

/// Where a tube truly is: a plan [`Place`], or one of the places only a run can put it.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    OffBench,
    Slot(SlotRef),
    /// 0-based bucket index in the rotor frame.
    Bucket(usize),
    /// Held by the gripper.
    Gripper,
    /// Released (or let fall) away from any bucket or slot: where it landed, gantry frame,
    /// and whether that is on the rotor.
    Dropped {
        x: f64,
        y: f64,
        on_rotor: bool,
    },
}

impl Location {
    /// The plan's [`Place`] for this location; `None` in the gripper or dropped.
    pub fn to_place(&self) -> Option<Place> {
        match self {
            Location::OffBench => Some(Place::OffBench),
            Location::Slot(s) => Some(Place::Slot(s.clone())),
            Location::Bucket(b) => Some(Place::Bucket(*b)),
            Location::Gripper | Location::Dropped { .. } => None,
        }
    }
}

impl From<Place> for Location {
    fn from(p: Place) -> Self {
        match p {
            Place::OffBench => Location::OffBench,
            Place::Slot(s) => Location::Slot(s),
            Place::Bucket(b) => Location::Bucket(b),
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::OffBench => f.write_str("off the bench"),
            Location::Slot(s) => write!(f, "{s}"),
            Location::Bucket(b) => write!(f, "bucket {}", b + 1),
            Location::Gripper => f.write_str("in the gripper"),
            Location::Dropped { x, y, on_rotor } => {
                write!(f, "dropped at ({x:.1}, {y:.1})")?;
                if *on_rotor {
                    f.write_str(" on the rotor")?;
                }
                Ok(())
            }
        }
    }
}

/// A tube as the world knows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Tube {
    pub name: String,
    pub volume_ul: f64,
    /// A colour name of [`crate::plan::COLORS`]; `None` is drawn clear.
    pub color: Option<String>,
    pub location: Location,
}

/// Where the gripper tool is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ToolState {
    Docked,
    Attached,
    /// The magnet let go away from the dock.
    Dropped {
        x: f64,
        y: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// The gripper closed but did not take a tube (off in XY, or at the wrong height).
    MissedGrip,
    /// A grip failed because [`World::fail_next_grip`] said so.
    InjectedGripFailure,
    /// The gripper was driven with no tool on the end-effector.
    NoTool,
    /// A grip or release at a bucket while the rotor turns.
    RotorTurning,
    /// A tube was released away from any free bucket or slot.
    DroppedTube,
    /// A tube was released into a bucket or slot that already holds one.
    Occupied,
    /// The centrifuge was switched on with an unbalanced rotor.
    Unbalanced,
    /// The arm was inside the reach of a turning (or starting) rotor.
    GantryNotClear,
    /// The centrifuge was switched on with a held tube in a bucket.
    HalfInserted,
    /// The centrifuge was switched on with a dropped tube on the rotor.
    LooseTube,
    /// The magnet was switched on away from the docked tool.
    MagnetMissedTool,
    /// The magnet let go of the tool away from the dock.
    ToolDropped,
}

/// Something that went physically wrong, when (machine time) and with which tube.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub at: f64,
    pub kind: FaultKind,
    pub tube: Option<String>,
    pub message: String,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at {:.1} s: {}", self.at, self.message)
    }
}

/// One spin: power on, power off (if it happened), and the duty cycle it ran at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spin {
    pub on_at: f64,
    pub off_at: Option<f64>,
    /// Port value, 0–1 (1 for an on/off centrifuge).
    pub duty: f64,
    /// When the rotor came to rest (power off plus `spin_down_s`), once it has.
    pub stopped_at: Option<f64>,
}

impl Spin {
    /// How long the centrifuge was powered (so far, at `now`, if it still is).
    pub fn powered_s(&self, now: f64) -> f64 {
        (self.off_at.unwrap_or(now) - self.on_at).max(0.0)
    }
}

/// An operator step the world could not carry out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("there is no tube `{0}`")]
    UnknownTube(String),
    #[error("there is no slot {0} on this bench")]
    NoSuchSlot(SlotRef),
    #[error("slot {slot} already holds `{holder}`")]
    SlotTaken { slot: SlotRef, holder: String },
    #[error("`{0}` is in the gripper")]
    InGripper(String),
    #[error("a tube named `{0}` already exists")]
    DuplicateTube(String),
    #[error("{0} µL is not a volume")]
    BadVolume(f64),
}

/// The simulated world. See the module documentation.
#[derive(Debug, Clone)]
pub struct World {
    machine: Machine,
    tol: Tolerances,
    rng: StdRng,
    tubes: Vec<Tube>,
    tool: ToolState,
    gripper_closed: bool,
    /// Index into `tubes` of the tube in the gripper.
    held: Option<usize>,
    rotor_deg: f64,
    powered: bool,
    /// While coasting after power off: when the rotor comes to rest.
    coasting_until: Option<f64>,
    spins: Vec<Spin>,
    /// A clearance fault was logged for the current spin (one per spin is enough).
    clearance_logged: bool,
    faults: Vec<Fault>,
    /// Events of the firmware already applied.
    next_event: usize,
    now: f64,
    stuck_rotor: bool,
    fail_next_grip: bool,
    spurious_bucket: bool,
}

impl World {
    /// An empty bench: no tubes, the tool docked, the gripper open, the rotor at rest.
    pub fn new(machine: &Machine, cfg: WorldConfig) -> Self {
        let mut rng = StdRng::seed_from_u64(cfg.seed);
        let rotor_deg = match cfg.rotor_deg {
            Some(d) if d.is_finite() => d.rem_euclid(360.0),
            _ => rng.gen_range(0.0..360.0),
        };
        World {
            machine: machine.clone(),
            tol: cfg.tolerances,
            rng,
            tubes: Vec::new(),
            tool: ToolState::Docked,
            gripper_closed: false,
            held: None,
            rotor_deg,
            powered: false,
            coasting_until: None,
            spins: Vec::new(),
            clearance_logged: false,
            faults: Vec::new(),
            next_event: 0,
            now: 0.0,
            stuck_rotor: false,
            fail_next_grip: false,
            spurious_bucket: false,
        }
    }

    /// The bench as a plan starts: every declared tube at its `at` slot (or off the bench),
    /// with its volume and colour.
    pub fn from_plan(machine: &Machine, plan: &Plan, cfg: WorldConfig) -> Self {
        let mut w = World::new(machine, cfg);
        for t in &plan.tubes {
            let location = t.start.clone().map_or(Location::OffBench, Location::Slot);
            // A plan's names are unique and its slots distinct; ignore the impossible.
            let _ = w.add_tube(&t.name, t.volume_ul.ul(), t.color.clone(), location);
        }
        w
    }

    /// Puts a tube on the bench (or declares it off the bench); not into the gripper.
    pub fn add_tube(
        &mut self,
        name: &str,
        volume_ul: f64,
        color: Option<String>,
        location: Location,
    ) -> Result<(), WorldError> {
        if self.tubes.iter().any(|t| t.name == name) {
            return Err(WorldError::DuplicateTube(name.to_owned()));
        }
        if !(volume_ul.is_finite() && volume_ul >= 0.0) {
            return Err(WorldError::BadVolume(volume_ul));
        }
        let location = match location {
            Location::Gripper => return Err(WorldError::InGripper(name.to_owned())),
            Location::Slot(s) => {
                self.check_slot_free(&s, None)?;
                Location::Slot(s)
            }
            other => other,
        };
        self.tubes.push(Tube {
            name: name.to_owned(),
            volume_ul,
            color,
            location,
        });
        Ok(())
    }

    // ----- the operator -----

    /// The operator puts a tube (from wherever it is, except the gripper) in a rack slot.
    pub fn place_by_operator(&mut self, tube: &str, at: &SlotRef) -> Result<(), WorldError> {
        let i = self.index(tube)?;
        if self.tubes[i].location == Location::Gripper {
            return Err(WorldError::InGripper(tube.to_owned()));
        }
        self.check_slot_free(at, Some(i))?;
        self.tubes[i].location = Location::Slot(at.clone());
        Ok(())
    }

    /// The operator changes a tube's contents.
    pub fn fill(&mut self, tube: &str, volume_ul: f64) -> Result<(), WorldError> {
        let i = self.index(tube)?;
        if !(volume_ul.is_finite() && volume_ul >= 0.0) {
            return Err(WorldError::BadVolume(volume_ul));
        }
        self.tubes[i].volume_ul = volume_ul;
        Ok(())
    }

    /// The operator turns the rotor by hand (during a pause).
    pub fn turn_rotor_by_operator(&mut self, rotor_deg: f64) {
        if rotor_deg.is_finite() && !self.is_turning() {
            self.rotor_deg = rotor_deg.rem_euclid(360.0);
        }
    }

    /// Carries out a plan step that the operator does (`Fill`, `Place`); `Ok(false)` for a
    /// step that is not the operator's (the gantry's steps act through the firmware).
    pub fn operator_step(&mut self, action: &StepAction) -> Result<bool, WorldError> {
        match action {
            StepAction::Fill { tube, volume_ul } => self.fill(tube, volume_ul.ul()).map(|_| true),
            StepAction::Place { tube, at } => self.place_by_operator(tube, at).map(|_| true),
            _ => Ok(false),
        }
    }

    // ----- fault injection -----

    /// A stuck rotor: its angle does not change after a spin.
    pub fn set_stuck_rotor(&mut self, stuck: bool) {
        self.stuck_rotor = stuck;
    }

    /// The next grip fails, wherever the arm is.
    pub fn fail_next_grip(&mut self) {
        self.fail_next_grip = true;
    }

    /// The camera's scene shows a bucket-like recess on the bucket circle between buckets.
    pub fn set_spurious_bucket(&mut self, on: bool) {
        self.spurious_bucket = on;
    }

    pub fn spurious_bucket(&self) -> bool {
        self.spurious_bucket
    }

    // ----- what the executor, the camera and tests read -----

    /// Where every tube is, in declaration order.
    pub fn ledger(&self) -> Vec<(String, Location)> {
        self.tubes
            .iter()
            .map(|t| (t.name.clone(), t.location.clone()))
            .collect()
    }

    pub fn tubes(&self) -> &[Tube] {
        &self.tubes
    }

    pub fn tube(&self, name: &str) -> Option<&Tube> {
        self.tubes.iter().find(|t| t.name == name)
    }

    /// The tube in bucket `i` (0-based).
    pub fn in_bucket(&self, i: usize) -> Option<&Tube> {
        self.tubes
            .iter()
            .find(|t| t.location == Location::Bucket(i))
    }

    /// The tube in the gripper.
    pub fn held(&self) -> Option<&Tube> {
        self.held.and_then(|i| self.tubes.get(i))
    }

    pub fn tool(&self) -> ToolState {
        self.tool
    }

    /// A person puts a tool that fell back on its dock, as `labrun resume` asks after a
    /// power loss ("if it fell off, put it back on the dock first"). A tool on the dock or on
    /// the arm is left as it is; `false` then.
    pub fn put_tool_back(&mut self) -> bool {
        let fell = matches!(self.tool, ToolState::Dropped { .. });
        if fell {
            self.tool = ToolState::Docked;
        }
        fell
    }

    pub fn gripper_closed(&self) -> bool {
        self.gripper_closed
    }

    /// The rotor's true angle, degrees in [0, 360) (added to the machine's yaw, as
    /// [`Machine::bucket_xy`] takes it). Only the camera (and tests) may read it.
    pub fn true_rotor_deg(&self) -> f64 {
        self.rotor_deg
    }

    /// The centrifuge is powered.
    pub fn is_powered(&self) -> bool {
        self.powered
    }

    /// The rotor turns: powered, or coasting to a stop.
    pub fn is_turning(&self) -> bool {
        self.powered || self.coasting_until.is_some()
    }

    pub fn spins(&self) -> &[Spin] {
        &self.spins
    }

    /// Every fault so far, in order.
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// The faults after the first `n` (an executor keeps `n` = how many it has seen).
    pub fn faults_since(&self, n: usize) -> &[Fault] {
        self.faults.get(n..).unwrap_or(&[])
    }

    /// Machine time the world has been brought up to.
    pub fn now(&self) -> f64 {
        self.now
    }

    pub fn tolerances(&self) -> &Tolerances {
        &self.tol
    }

    /// Tube mass from its volume and the machine's tube model, grams.
    pub fn mass_g(&self, tube: &Tube) -> f64 {
        let m = &self.machine.tubes;
        m.empty_mass_g + tube.volume_ul / 1000.0 * m.density_g_per_ml
    }

    /// The rotor's loads now, for [`imbalance`].
    pub fn loads(&self) -> Vec<Load> {
        self.tubes
            .iter()
            .filter_map(|t| match t.location {
                Location::Bucket(b) => Some(Load {
                    bucket: b,
                    mass_g: self.mass_g(t),
                }),
                _ => None,
            })
            .collect()
    }

    /// A clean camera scene of the rotor as it truly stands: the true angle and each
    /// bucket's tube colour (`clear` for a tube without one). Lighting, noise and pose
    /// errors are the caller's to add to the returned [`Scene`]; with the spurious-bucket
    /// fault on, it holds a dark bucket-sized recess on the bucket circle between buckets 1
    /// and 2 (the renderer draws it; only the vision code can be fooled by it).
    pub fn scene(&self) -> Scene {
        let n = self.machine.centrifuge.buckets as usize;
        let tubes = (0..n)
            .map(|i| {
                self.in_bucket(i)
                    .map(|t| t.color.clone().unwrap_or_else(|| "clear".to_owned()))
            })
            .collect();
        let mut scene = Scene::clean(self.rotor_deg, tubes);
        if self.spurious_bucket {
            let c = &self.machine.centrifuge;
            let half = std::f64::consts::PI / n.max(1) as f64;
            let a = (c.yaw_deg + self.rotor_deg).to_radians() + half;
            let at = Point2::from(c.center) + Vector2::new(a.cos(), a.sin()) * c.bucket_radius;
            scene.distractors.push(Distractor {
                kind: DistractorKind::Recess,
                at_mm: [at.x, at.y],
                radius_mm: c.hole_radius,
                color_bgr: [16, 16, 16],
            });
        }
        scene
    }

    // ----- driving the world -----

    /// Applies the firmware's events recorded since the last call, in time order, then
    /// brings the world up to the firmware's clock (a spin-down that has ended by then ends).
    /// Events the board has queued for later (a port switched after queued moves) take
    /// effect here too: they are decided, only their time is ahead.
    pub fn apply(&mut self, fw: &Firmware) {
        let events = fw.events();
        let start = self.next_event.min(events.len());
        self.next_event = events.len();
        self.apply_events(&events[start..]);
        self.advance_to(fw.clock());
    }

    /// Applies these events (stably sorted by time). For a host that reads events itself;
    /// do not mix with [`World::apply`] on the same events.
    pub fn apply_events(&mut self, events: &[Event]) {
        let mut order: Vec<&Event> = events.iter().collect();
        order.sort_by(|a, b| a.at.total_cmp(&b.at));
        for e in order {
            self.event(e);
        }
    }

    /// Lets time pass: a spin-down that ends by `t` ends, and the rotor stands at its new
    /// angle.
    pub fn advance_to(&mut self, t: f64) {
        if !t.is_finite() {
            return;
        }
        if let Some(end) = self.coasting_until {
            if !self.powered && t + TIME_EPS >= end {
                self.coasting_until = None;
                if let Some(s) = self.spins.last_mut() {
                    s.stopped_at = Some(end);
                }
                if !self.stuck_rotor {
                    self.rotor_deg = self.rng.gen_range(0.0..360.0);
                }
            }
        }
        if t > self.now {
            self.now = t;
        }
    }

    fn event(&mut self, e: &Event) {
        let t = e.at.max(self.now);
        self.advance_to(t);
        let p = e.actual;
        let ports = &self.machine.ports;
        let (power, magnet, servo) = (
            ports.centrifuge_power.port,
            ports.tool_magnet.port,
            ports.gripper_servo.servo,
        );
        let is_power_on = matches!(e.kind, EventKind::Port { port, value } if port == power && value > 0.0)
            && !self.powered;
        if self.is_turning() && !is_power_on {
            self.check_clear_while_turning(t, p);
        }
        match e.kind {
            EventKind::Port { port, value } if port == power => self.power(t, p, value),
            EventKind::Port { port, value } if port == magnet => self.magnet(t, p, value > 0.0),
            EventKind::Servo { servo: s, degrees } if s == servo => self.servo(t, p, degrees),
            EventKind::Reset => {
                // The board restarts: every output goes low.
                self.power(t, p, 0.0);
                self.magnet(t, p, false);
            }
            _ => {}
        }
    }

    // ----- the centrifuge -----

    fn power(&mut self, t: f64, p: [f64; 4], value: f64) {
        let on = value.is_finite() && value > 0.0;
        match (self.powered, on) {
            (false, true) => {
                self.check_before_spin(t, p);
                self.powered = true;
                self.coasting_until = None;
                self.spins.push(Spin {
                    on_at: t,
                    off_at: None,
                    duty: value.min(1.0),
                    stopped_at: None,
                });
            }
            (true, true) => {
                if let Some(s) = self.spins.last_mut() {
                    s.duty = value.min(1.0);
                }
            }
            (true, false) => {
                self.powered = false;
                self.coasting_until = Some(t + self.machine.centrifuge.spin_down_s.max(0.0));
                if let Some(s) = self.spins.last_mut() {
                    s.off_at = Some(t);
                }
                self.advance_to(t);
            }
            (false, false) => {}
        }
    }

    fn check_before_spin(&mut self, t: f64, p: [f64; 4]) {
        self.clearance_logged = false;
        let c = &self.machine.centrifuge;
        let s = imbalance(&self.machine, &self.loads()).norm();
        if s > c.balance_tolerance_g {
            let loaded: Vec<String> = (0..c.buckets as usize)
                .filter_map(|i| {
                    self.in_bucket(i).map(|tube| {
                        format!(
                            "bucket {} holds `{}` ({:.2} g)",
                            i + 1,
                            tube.name,
                            self.mass_g(tube)
                        )
                    })
                })
                .collect();
            let what = if loaded.is_empty() {
                String::new()
            } else {
                format!(": {}", loaded.join(", "))
            };
            let msg = format!(
                "the centrifuge started with the rotor unbalanced by {s:.2} g (tolerance {} g){what}",
                c.balance_tolerance_g
            );
            self.fault(t, FaultKind::Unbalanced, None, msg);
        }
        if let Some((i, tube)) = self.half_inserted(p) {
            let msg = format!(
                "the centrifuge started with `{tube}` half-inserted in bucket {}, still in the gripper",
                i + 1
            );
            self.fault(t, FaultKind::HalfInserted, Some(tube), msg);
        }
        if !self.is_clear(p) {
            let msg = format!(
                "the centrifuge started with the gantry over the rotor at ({:.1}, {:.1}, Z {:.1}): {:.1} mm from its axis, it must be beyond {:.1} mm or at Z {} or above",
                p[0],
                p[1],
                p[2],
                self.rotor_distance(p),
                self.clear_radius(),
                self.machine.gantry.safe_z
            );
            self.fault(t, FaultKind::GantryNotClear, None, msg);
            self.clearance_logged = true;
        }
        let loose: Vec<String> = self
            .tubes
            .iter()
            .filter(|t| matches!(t.location, Location::Dropped { on_rotor: true, .. }))
            .map(|t| t.name.clone())
            .collect();
        for name in loose {
            let msg = format!("the centrifuge started with `{name}` lying loose on the rotor");
            self.fault(t, FaultKind::LooseTube, Some(name), msg);
        }
    }

    fn check_clear_while_turning(&mut self, t: f64, p: [f64; 4]) {
        if !self.clearance_logged && !self.is_clear(p) {
            self.clearance_logged = true;
            let msg = format!(
                "the gantry was over the turning rotor at ({:.1}, {:.1}, Z {:.1})",
                p[0], p[1], p[2]
            );
            self.fault(t, FaultKind::GantryNotClear, None, msg);
        }
    }

    /// Radius the swung-out buckets sweep, plus the clearance margin.
    fn clear_radius(&self) -> f64 {
        let c = &self.machine.centrifuge;
        let reach = (c.swing_radius + c.hole_radius).max(self.rotor_radius());
        reach + self.tol.rotor_clearance_mm
    }

    /// The rotor disc's radius at rest, as the renderer draws it.
    fn rotor_radius(&self) -> f64 {
        let c = &self.machine.centrifuge;
        c.bucket_radius + 2.5 * c.hole_radius
    }

    fn rotor_distance(&self, p: [f64; 4]) -> f64 {
        let c = self.machine.centrifuge.center;
        (p[0] - c[0]).hypot(p[1] - c[1])
    }

    fn is_clear(&self, p: [f64; 4]) -> bool {
        let finite = p.iter().all(|v| v.is_finite());
        finite
            && (self.rotor_distance(p) > self.clear_radius()
                || p[2] >= self.machine.gantry.safe_z - self.tol.height_mm)
    }

    /// A held tube down in a bucket: over its hole, at or below the release height.
    fn half_inserted(&self, p: [f64; 4]) -> Option<(usize, String)> {
        let tube = self.held()?.name.clone();
        let c = &self.machine.centrifuge;
        if p[2] > c.place_z + self.tol.height_mm {
            return None;
        }
        (0..c.buckets as usize)
            .find(|&i| xy_distance(p, self.machine.bucket_xy(i, self.rotor_deg)) <= c.hole_radius)
            .map(|i| (i, tube))
    }

    // ----- the tool and the gripper -----

    fn magnet(&mut self, t: f64, p: [f64; 4], on: bool) {
        let dock = self.machine.tool.dock;
        let dxy = xy_distance(p, Point2::new(dock[0], dock[1]));
        let dz = (p[2] - dock[2]).abs();
        let at_dock = dxy <= self.tol.dock_mm && dz <= self.tol.dock_mm;
        match (self.tool, on) {
            (ToolState::Docked, true) => {
                if at_dock {
                    self.tool = ToolState::Attached;
                } else {
                    let msg = format!(
                        "the magnet switched on {dxy:.2} mm (Z {dz:.2} mm) from the docked tool: the tool stays on its dock"
                    );
                    self.fault(t, FaultKind::MagnetMissedTool, None, msg);
                }
            }
            (ToolState::Dropped { x, y }, true) => {
                let msg = format!(
                    "the magnet switched on, but the tool lies dropped at ({x:.1}, {y:.1})"
                );
                self.fault(t, FaultKind::MagnetMissedTool, None, msg);
            }
            (ToolState::Attached, false) => {
                if at_dock {
                    self.tool = ToolState::Docked;
                    if let Some(name) = self.held().map(|x| x.name.clone()) {
                        let msg =
                            format!("dropped the tube `{name}`: the tool was docked holding it");
                        self.fault(t, FaultKind::DroppedTube, Some(name), msg);
                        self.drop_held(p);
                    }
                } else {
                    self.tool = ToolState::Dropped { x: p[0], y: p[1] };
                    let msg = format!(
                        "the magnet let go of the tool at ({:.1}, {:.1}, Z {:.1}), away from its dock",
                        p[0], p[1], p[2]
                    );
                    self.fault(t, FaultKind::ToolDropped, None, msg);
                    self.drop_held(p);
                }
                self.gripper_closed = false;
            }
            _ => {}
        }
    }

    fn servo(&mut self, t: f64, p: [f64; 4], degrees: f64) {
        let tool = &self.machine.tool;
        let closed =
            (degrees - tool.gripper_closed_deg).abs() < (degrees - tool.gripper_open_deg).abs();
        if closed == self.gripper_closed {
            return;
        }
        if self.tool != ToolState::Attached {
            if closed {
                self.fault(
                    t,
                    FaultKind::NoTool,
                    None,
                    "the gripper closed with no tool on the end-effector".to_owned(),
                );
            }
            return;
        }
        self.gripper_closed = closed;
        if closed {
            self.grip(t, p);
        } else {
            self.release(t, p);
        }
    }

    /// The tube a grip at `p` aims at: the nearest in a slot or a bucket, its XY distance
    /// and its grip height.
    fn nearest_tube(&self, p: [f64; 4]) -> Option<(usize, f64, f64)> {
        self.tubes
            .iter()
            .enumerate()
            .filter_map(|(i, tube)| {
                let (xy, z) = match &tube.location {
                    Location::Slot(s) => {
                        let r = self.machine.rack(&s.rack)?;
                        (r.slot_xy(s.row, s.col), r.pick_z)
                    }
                    Location::Bucket(b) => (
                        self.machine.bucket_xy(*b, self.rotor_deg),
                        self.machine.centrifuge.pick_z,
                    ),
                    _ => return None,
                };
                Some((i, xy_distance(p, xy), z))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    fn grip(&mut self, t: f64, p: [f64; 4]) {
        let nearest = self.nearest_tube(p);
        if self.fail_next_grip {
            self.fail_next_grip = false;
            let tube = nearest.map(|(i, _, _)| self.tubes[i].name.clone());
            let msg = match &tube {
                Some(name) => format!("the grip on `{name}` failed (injected fault)"),
                None => "the grip failed (injected fault)".to_owned(),
            };
            self.fault(t, FaultKind::InjectedGripFailure, tube, msg);
            return;
        }
        let Some((i, dxy, pick_z)) = nearest else {
            let msg = format!(
                "the gripper closed on nothing at ({:.1}, {:.1}, Z {:.1}): no tube is in a slot or bucket",
                p[0], p[1], p[2]
            );
            self.fault(t, FaultKind::MissedGrip, None, msg);
            return;
        };
        let name = self.tubes[i].name.clone();
        let place = self.tubes[i].location.clone();
        let in_bucket = matches!(place, Location::Bucket(_));
        if in_bucket && self.is_turning() {
            let msg = format!("the gripper reached for `{name}` in {place} while the rotor turns");
            self.fault(t, FaultKind::RotorTurning, Some(name), msg);
            return;
        }
        let dz = p[2] - pick_z;
        if dxy > self.tol.removal_mm {
            let msg = format!(
                "missed the tube `{name}` in {place} by {dxy:.2} mm (removal needs {:.2} mm)",
                self.tol.removal_mm
            );
            self.fault(t, FaultKind::MissedGrip, Some(name), msg);
        } else if dz.abs() > self.tol.height_mm || !dz.is_finite() {
            let msg = format!(
                "missed the tube `{name}` in {place}: the gripper closed at Z {:.2}, {dz:+.2} mm from its grip height {pick_z}",
                p[2]
            );
            self.fault(t, FaultKind::MissedGrip, Some(name), msg);
        } else {
            self.tubes[i].location = Location::Gripper;
            self.held = Some(i);
        }
    }

    fn release(&mut self, t: f64, p: [f64; 4]) {
        let Some(h) = self.held else {
            return;
        };
        let name = self.tubes[h].name.clone();
        // The nearest bucket or slot, its distance and release height.
        let c = &self.machine.centrifuge;
        let buckets = (0..c.buckets as usize).map(|i| {
            (
                Location::Bucket(i),
                xy_distance(p, self.machine.bucket_xy(i, self.rotor_deg)),
                c.place_z,
            )
        });
        let slots = self.machine.racks.iter().flat_map(|r| {
            (0..r.rows).flat_map(move |row| {
                (0..r.columns).map(move |col| {
                    (
                        Location::Slot(SlotRef {
                            rack: r.name.clone(),
                            row,
                            col,
                        }),
                        xy_distance(p, r.slot_xy(row, col)),
                        r.place_z,
                    )
                })
            })
        });
        let target = buckets.chain(slots).min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((target, dxy, place_z)) = target else {
            self.drop_held(p);
            return;
        };
        let dz = p[2] - place_z;
        let why = if dxy > self.tol.insertion_mm {
            Some(format!(
                "{dxy:.2} mm from {target} (insertion needs {:.2} mm)",
                self.tol.insertion_mm
            ))
        } else if !dz.is_finite() || dz.abs() > self.tol.height_mm {
            Some(format!(
                "at Z {:.2}, {dz:+.2} mm from {target}'s release height {place_z}",
                p[2]
            ))
        } else {
            None
        };
        if let Some(why) = why {
            let msg = format!("dropped the tube `{name}`: released {why}");
            self.fault(t, FaultKind::DroppedTube, Some(name), msg);
            self.drop_held(p);
            return;
        }
        if matches!(target, Location::Bucket(_)) && self.is_turning() {
            let msg = format!("dropped the tube `{name}` onto the turning rotor over {target}");
            self.fault(t, FaultKind::RotorTurning, Some(name), msg);
            self.drop_held(p);
            return;
        }
        if let Some(other) = self.tubes.iter().find(|x| x.location == target) {
            let msg = format!(
                "dropped the tube `{name}`: {target} already holds `{}`",
                other.name
            );
            self.fault(t, FaultKind::Occupied, Some(name), msg);
            self.drop_held(p);
            return;
        }
        self.tubes[h].location = target;
        self.held = None;
    }

    /// The held tube falls where the arm is.
    fn drop_held(&mut self, p: [f64; 4]) {
        if let Some(h) = self.held.take() {
            let (x, y) = if p[0].is_finite() && p[1].is_finite() {
                (p[0], p[1])
            } else {
                (f64::NAN, f64::NAN)
            };
            let on_rotor = self.rotor_distance(p) <= self.rotor_radius();
            self.tubes[h].location = Location::Dropped { x, y, on_rotor };
        }
    }

    // ----- helpers -----

    fn fault(&mut self, at: f64, kind: FaultKind, tube: Option<String>, message: String) {
        self.faults.push(Fault {
            at,
            kind,
            tube,
            message,
        });
    }

    fn index(&self, tube: &str) -> Result<usize, WorldError> {
        self.tubes
            .iter()
            .position(|t| t.name == tube)
            .ok_or_else(|| WorldError::UnknownTube(tube.to_owned()))
    }

    /// The slot exists and holds no tube (other than `except`).
    fn check_slot_free(&self, s: &SlotRef, except: Option<usize>) -> Result<(), WorldError> {
        let exists = self
            .machine
            .rack(&s.rack)
            .is_some_and(|r| s.row < r.rows && s.col < r.columns);
        if !exists {
            return Err(WorldError::NoSuchSlot(s.clone()));
        }
        let holder = self
            .tubes
            .iter()
            .enumerate()
            .find(|(i, t)| Some(*i) != except && t.location == Location::Slot(s.clone()));
        match holder {
            Some((_, t)) => Err(WorldError::SlotTaken {
                slot: s.clone(),
                holder: t.name.clone(),
            }),
            None => Ok(()),
        }
    }
}

fn xy_distance(p: [f64; 4], q: Point2<f64>) -> f64 {
    let d = (p[0] - q.x).hypot(p[1] - q.y);
    if d.is_finite() {
        d
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn machine() -> Machine {
        load_machine(builtin("benchtop").unwrap()).unwrap()
    }

    fn slot(col: u32) -> SlotRef {
        SlotRef {
            rack: "rack".into(),
            row: 0,
            col,
        }
    }

    /// A bench with two 1 mL tubes in A1 and A2, the rotor at 0°, the tool attached.
    fn bench() -> (Machine, World) {
        let m = machine();
        let mut w = World::new(&m, WorldConfig::new(1).rotor_at(0.0));
        w.add_tube("a", 1000.0, Some("red".into()), Location::Slot(slot(0)))
            .unwrap();
        w.add_tube("b", 1000.0, None, Location::Slot(slot(1)))
            .unwrap();
        let d = m.tool.dock;
        w.apply_events(&[port(
            0.0,
            m.ports.tool_magnet.port,
            1.0,
            [d[0], d[1], d[2], 0.0],
        )]);
        assert_eq!(w.tool(), ToolState::Attached);
        (m, w)
    }

    fn port(at: f64, port: u32, value: f64, p: [f64; 4]) -> Event {
        Event {
            at,
            kind: EventKind::Port { port, value },
            commanded: p,
            actual: p,
        }
    }

    fn servo(m: &Machine, at: f64, closed: bool, p: [f64; 4]) -> Event {
        let degrees = if closed {
            m.tool.gripper_closed_deg
        } else {
            m.tool.gripper_open_deg
        };
        Event {
            at,
            kind: EventKind::Servo {
                servo: m.ports.gripper_servo.servo,
                degrees,
            },
            commanded: p,
            actual: p,
        }
    }

    fn slot_at(m: &Machine, col: u32, z: f64, dx: f64) -> [f64; 4] {
        let q = m.rack("rack").unwrap().slot_xy(0, col);
        [q.x + dx, q.y, z, 0.0]
    }

    fn bucket_at(m: &Machine, w: &World, i: usize, z: f64, dx: f64) -> [f64; 4] {
        let q = m.bucket_xy(i, w.true_rotor_deg());
        [q.x + dx, q.y, z, 0.0]
    }

    /// Picks tube in slot `col` and releases it over bucket `i`, off by `dx` each time.
    fn load(m: &Machine, w: &mut World, col: u32, i: usize, dx_pick: f64, dx_place: f64) {
        let t = w.now();
        let pick = slot_at(m, col, m.racks[0].pick_z, dx_pick);
        let place = bucket_at(m, w, i, m.centrifuge.place_z, dx_place);
        w.apply_events(&[
            servo(m, t + 1.0, true, pick),
            servo(m, t + 2.0, false, place),
        ]);
    }

    #[test]
    fn a_pick_within_the_removal_tolerance_and_a_place_within_insertion_succeed() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.7, 1.9);
        assert!(w.faults().is_empty(), "{:?}", w.faults());
        assert_eq!(w.tube("a").unwrap().location, Location::Bucket(0));
        assert!(w.held().is_none());
    }

    #[test]
    fn removal_needs_tighter_tolerance_than_insertion() {
        let (m, mut w) = bench();
        // 0.9 mm would insert, but it does not grip.
        load(&m, &mut w, 0, 0, 0.9, 0.0);
        assert_eq!(w.faults().len(), 1);
        assert_eq!(w.faults()[0].kind, FaultKind::MissedGrip);
        assert!(
            w.faults()[0]
                .message
                .contains("missed the tube `a` in rack.A1 by 0.90 mm"),
            "{}",
            w.faults()[0].message
        );
        assert_eq!(w.tube("a").unwrap().location, Location::Slot(slot(0)));
    }

    #[test]
    fn a_release_outside_the_insertion_tolerance_drops_the_tube_where_it_is() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 2.5);
        assert_eq!(w.faults()[0].kind, FaultKind::DroppedTube);
        match w.tube("a").unwrap().location {
            Location::Dropped { x, on_rotor, .. } => {
                assert!((x - (m.bucket_xy(0, 0.0).x + 2.5)).abs() < 1e-9);
                assert!(on_rotor);
            }
            ref other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_grip_at_the_wrong_height_misses() {
        let (m, mut w) = bench();
        let p = slot_at(&m, 0, m.racks[0].pick_z + 3.0, 0.0);
        w.apply_events(&[servo(&m, 1.0, true, p)]);
        assert_eq!(w.faults()[0].kind, FaultKind::MissedGrip);
        assert!(w.faults()[0].message.contains("grip height"));
        assert!(w.held().is_none());
    }

    #[test]
    fn the_magnet_takes_the_tool_only_at_the_dock() {
        let m = machine();
        let mut w = World::new(&m, WorldConfig::new(1));
        let d = m.tool.dock;
        w.apply_events(&[port(
            0.0,
            m.ports.tool_magnet.port,
            1.0,
            [d[0] + 3.0, d[1], d[2], 0.0],
        )]);
        assert_eq!(w.tool(), ToolState::Docked);
        assert_eq!(w.faults()[0].kind, FaultKind::MagnetMissedTool);
        // Without the tool, the gripper does nothing.
        w.apply_events(&[servo(&m, 1.0, true, slot_at(&m, 0, 48.0, 0.0))]);
        assert_eq!(w.faults()[1].kind, FaultKind::NoTool);
    }

    #[test]
    fn an_occupied_bucket_refuses_a_second_tube() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        load(&m, &mut w, 1, 0, 0.0, 0.0);
        assert_eq!(w.faults()[0].kind, FaultKind::Occupied);
        assert!(matches!(
            w.tube("b").unwrap().location,
            Location::Dropped { .. }
        ));
    }

    fn power(m: &Machine, at: f64, on: bool) -> Event {
        let park = m.gantry.park;
        port(
            at,
            m.ports.centrifuge_power.port,
            if on { 1.0 } else { 0.0 },
            [park[0], park[1], m.gantry.safe_z, 0.0],
        )
    }

    #[test]
    fn a_balanced_spin_is_clean_and_leaves_the_rotor_at_a_new_angle() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        load(&m, &mut w, 1, 1, 0.0, 0.0);
        let before = w.true_rotor_deg();
        w.apply_events(&[power(&m, 10.0, true), power(&m, 40.0, false)]);
        assert!(w.faults().is_empty(), "{:?}", w.faults());
        assert!(w.is_turning());
        // Still coasting: a grip at a bucket is refused.
        let p = bucket_at(&m, &w, 0, m.centrifuge.pick_z, 0.0);
        w.apply_events(&[servo(&m, 45.0, true, p), servo(&m, 46.0, false, p)]);
        let kinds: Vec<FaultKind> = w.faults().iter().map(|f| f.kind).collect();
        assert_eq!(
            kinds,
            [FaultKind::GantryNotClear, FaultKind::RotorTurning],
            "{:?}",
            w.faults()
        );
        assert_eq!(w.tube("a").unwrap().location, Location::Bucket(0));
        w.advance_to(40.0 + m.centrifuge.spin_down_s);
        assert!(!w.is_turning());
        assert_ne!(w.true_rotor_deg(), before);
        let s = w.spins()[0];
        assert_eq!(s.powered_s(100.0), 30.0);
        assert_eq!(s.stopped_at, Some(52.0));
    }

    #[test]
    fn a_stuck_rotor_keeps_its_angle() {
        let (m, mut w) = bench();
        w.set_stuck_rotor(true);
        let before = w.true_rotor_deg();
        w.apply_events(&[power(&m, 10.0, true), power(&m, 20.0, false)]);
        w.advance_to(1000.0);
        assert_eq!(w.true_rotor_deg(), before);
        assert_eq!(w.spins().len(), 1);
    }

    #[test]
    fn one_tube_alone_is_an_unbalanced_spin() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        w.apply_events(&[power(&m, 10.0, true)]);
        assert_eq!(w.faults().len(), 1);
        assert_eq!(w.faults()[0].kind, FaultKind::Unbalanced);
        assert!(
            w.faults()[0].message.contains("by 2.00 g"),
            "{}",
            w.faults()[0].message
        );
    }

    #[test]
    fn a_fill_can_unbalance_the_rotor() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        load(&m, &mut w, 1, 1, 0.0, 0.0);
        w.fill("b", 800.0).unwrap();
        w.apply_events(&[power(&m, 10.0, true)]);
        assert_eq!(w.faults()[0].kind, FaultKind::Unbalanced);
    }

    #[test]
    fn spinning_with_a_tube_half_inserted_is_a_fault() {
        let (m, mut w) = bench();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        load(&m, &mut w, 1, 1, 0.0, 0.0);
        // Take `a` back up to the grip height, but do not lift it out.
        let p = bucket_at(&m, &w, 0, m.centrifuge.pick_z, 0.0);
        w.apply_events(&[servo(&m, 10.0, true, p)]);
        assert_eq!(w.held().unwrap().name, "a");
        let mut on = power(&m, 11.0, true);
        on.actual = p;
        w.apply_events(&[on]);
        let kinds: Vec<FaultKind> = w.faults().iter().map(|f| f.kind).collect();
        assert!(kinds.contains(&FaultKind::HalfInserted), "{kinds:?}");
        assert!(kinds.contains(&FaultKind::GantryNotClear), "{kinds:?}");
        assert!(kinds.contains(&FaultKind::Unbalanced), "{kinds:?}");
    }

    #[test]
    fn an_injected_grip_failure_fails_the_next_grip_only() {
        let (m, mut w) = bench();
        w.fail_next_grip();
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        assert_eq!(w.faults()[0].kind, FaultKind::InjectedGripFailure);
        assert_eq!(w.faults()[0].tube.as_deref(), Some("a"));
        load(&m, &mut w, 0, 0, 0.0, 0.0);
        assert_eq!(w.faults().len(), 1);
        assert_eq!(w.tube("a").unwrap().location, Location::Bucket(0));
    }

    #[test]
    fn the_scene_shows_the_true_rotor_and_tubes_and_the_spurious_bucket() {
        let (m, mut w) = bench();
        load(&m, &mut w, 1, 1, 0.0, 0.0);
        let s = w.scene();
        assert_eq!(s.rotor_deg, w.true_rotor_deg());
        assert_eq!(s.tubes, vec![None, Some("clear".to_owned())]);
        assert!(s.distractors.is_empty());
        w.set_spurious_bucket(true);
        let s = w.scene();
        assert_eq!(s.distractors.len(), 1);
        let d = &s.distractors[0];
        let c = m.centrifuge.center;
        let r = (d.at_mm[0] - c[0]).hypot(d.at_mm[1] - c[1]);
        assert!((r - m.centrifuge.bucket_radius).abs() < 1e-9);
    }

    #[test]
    fn operator_steps_check_their_tube_and_slot() {
        let (_, mut w) = bench();
        assert!(matches!(
            w.place_by_operator("a", &slot(1)),
            Err(WorldError::SlotTaken { .. })
        ));
        assert!(matches!(
            w.place_by_operator("nobody", &slot(3)),
            Err(WorldError::UnknownTube(_))
        ));
        assert!(matches!(
            w.place_by_operator("a", &slot(99)),
            Err(WorldError::NoSuchSlot(_))
        ));
        assert!(matches!(
            w.fill("a", f64::NAN),
            Err(WorldError::BadVolume(_))
        ));
        w.place_by_operator("a", &slot(3)).unwrap();
        assert_eq!(w.tube("a").unwrap().location, Location::Slot(slot(3)));
        w.fill("a", 250.0).unwrap();
        assert_eq!(w.mass_g(w.tube("a").unwrap()), 1.25);
    }

    #[test]
    fn hostile_events_do_not_panic_or_lose_a_tube() {
        let (m, mut w) = bench();
        let nan = [f64::NAN; 4];
        let inf = [f64::INFINITY, 0.0, -1e300, 0.0];
        let mut evs = Vec::new();
        for (k, p) in [nan, inf, slot_at(&m, 0, 48.0, 0.0)]
            .into_iter()
            .enumerate()
        {
            let t = k as f64;
            evs.push(servo(&m, t, true, p));
            evs.push(port(t, m.ports.centrifuge_power.port, f64::NAN, p));
            evs.push(port(t, m.ports.centrifuge_power.port, 1.0, p));
            evs.push(servo(&m, f64::NAN, false, p));
            evs.push(port(t, m.ports.tool_magnet.port, 0.0, p));
            evs.push(port(t, m.ports.centrifuge_power.port, 0.0, p));
        }
        w.apply_events(&evs);
        w.advance_to(f64::INFINITY);
        w.advance_to(1e9);
        assert_eq!(w.ledger().len(), 2);
        assert!(w.held().is_none() || w.tool() == ToolState::Attached);
    }
}
