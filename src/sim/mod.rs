//! The simulated bench (DESIGN.md, "Simulator"): one model that both the in-process backend
//! and the pty-served firmware use.
//!
//! [`Firmware`] is the Duet 2 running RepRapFirmware 3.5 as labrun drives it over
//! USB. It reads one line at a time and answers as RRF does (`ok`, `Error: …`, `Warning: …`,
//! M114, M115, M409 JSON), enforces the soft limits and the homing rule, times every move as a
//! trapezoid from the machine file's feed rates and accelerations on a simulated clock, and
//! adds a little repeatability noise to where the arm really ends up. [`World`] is the bench
//! around it (tubes, tool, rotor, faults), driven by the firmware's output events and the
//! arm's actual positions. [`estimate`] times a plan on the firmware model. The camera is
//! the renderer's, wired to the world in [`SimBench`]. No I/O happens here and
//! nothing in it panics on any input.

/// Machine time one capture takes: the camera driver reads three frames (two may be stale in
/// its buffer after a move, as `backend::DeviceCamera` does) at the C270's 30 frames/s.
pub const CAPTURE_S: f64 = 3.0 / 30.0;

/// Which renderer draws the simulated camera's frames: two scene families that share no
/// drawing code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// labrun's first renderer (`sim::render`): one bench's look, every sensor effect.
    #[default]
    Labrun,
    /// The second ([`varied`]): bucket bodies, rotors, housings, caps and light drawn
    /// afresh for every frame.
    Varied,
}

pub(crate) mod bench;
pub mod estimate;
pub(crate) mod firmware;
pub(crate) mod host;
pub mod link;
pub(crate) mod marlin;
pub mod render;
pub mod varied;
pub(crate) mod world;

pub use bench::{Bench, Injection};
pub use host::{SimBench, SimGantry};

pub use firmware::{
    checksum, trapezoid_time, Channel, Config, Event, EventKind, Executed, Firmware, MessageBox,
    OutputPort, Reply, ReplyKind, Servo, AXIS_LETTERS, MAX_LINE, QUEUE_MOVES,
};
pub use world::{
    Fault, FaultKind, Location, Spin, Tolerances, ToolState, Tube, World, WorldConfig, WorldError,
};
